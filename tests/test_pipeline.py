"""Design -> quantise -> verify, for the paper's two cases and beyond."""
import dataclasses

import numpy as np
import pytest

import supervisor.quantise as quantise_mod
from supervisor.errors import QuantisationError
from supervisor.pipeline import Result, build, verify_document
from supervisor.spec import DesignSpec, ModelSpec


def test_paper_cases_verify_with_integer_loop_within_one_count(paper_unconstrained, paper_disk):
    for res, (r, alpha) in ((paper_unconstrained, (1, 0)), (paper_disk, (0.2, 0.8))):
        assert res.max_du_counts <= 1
        assert np.all(np.abs(res.quantised_poles - alpha) < r)
        assert verify_document(res.doc) == []


def test_integer_and_float_runs_agree_to_one_dac_count_over_the_step(paper_disk):
    dac = paper_disk.dac
    fl = np.array([dac.to_counts(u) for u in paper_disk.float_run["u"]])
    assert np.max(np.abs(fl - paper_disk.int_run["dac"])) <= 1
    assert abs(paper_disk.int_run["y"][-1] - 1.0) < 0.01


def test_coarse_quantisation_is_refused_with_the_reason(monkeypatch):
    monkeypatch.setattr(quantise_mod, "SHIFT_CAP", 3)
    with pytest.raises(QuantisationError, match="design refused: .*(outside the disk|DAC counts)"):
        build(DesignSpec(r=0.2, alpha=0.8))


def test_verify_document_reports_a_tampered_design(paper_disk):
    import copy

    from contract import gainset
    doc = copy.deepcopy(paper_disk.doc)
    doc["K"]["q"] = [q // 8 for q in doc["K"]["q"]]     # a hand-edited set, re-sealed
    problems = verify_document(gainset.seal(doc))
    assert problems and any("outside the disk" in p or "DAC counts" in p for p in problems)


def test_sopdt_and_toml_models_go_through_the_pipeline(tmp_path):
    res = build(DesignSpec(model=ModelSpec(kind="sopdt"), r=0.5, alpha=0.4))
    assert res.model.n == 3 and res.max_du_counts <= 1
    p = tmp_path / "m.toml"
    p.write_text("A = [[0.9, 0.0], [0.1, 0.8]]\nB = [1.0, 0.0]\nC = [0.0, 1.0]\ndt = 0.5\n")
    res = build(DesignSpec(model=ModelSpec.parse(str(p)), r=0.6, alpha=0.3))
    assert res.gainset.n == 2 and np.all(res.design.in_disk)


def test_build_returns_named_fields_and_the_spec_it_was_given(paper_disk):
    names = {f.name for f in dataclasses.fields(Result)}
    assert {"spec", "model", "plant", "design", "gainset", "doc", "adc", "dac", "u_min", "u_max"} <= names
    assert paper_disk.spec == DesignSpec(r=0.2, alpha=0.8, version=2)
    assert (paper_disk.design.r, paper_disk.design.alpha) == (0.2, 0.8)
    assert paper_disk.gainset.version == 2 and paper_disk.gainset.node == 1


def test_a_variant_made_with_replace_changes_only_what_it_names(paper_unconstrained):
    spec = DesignSpec(version=1, u_limits=(-1.5, 1.5))
    disk = build(dataclasses.replace(spec, r=0.2, alpha=0.8, version=2))
    assert disk.spec.u_limits == (-1.5, 1.5) and (disk.u_min, disk.u_max) == (-1.5, 1.5)
    assert np.all(np.abs(disk.design.poles - 0.8) < 0.2)
    assert not np.allclose(disk.design.K, paper_unconstrained.design.K)


def test_the_spec_sets_the_converters_node_and_limits_of_the_gain_set():
    res = build(DesignSpec(adc_bits=10, y_range=(-1.0, 3.0), dac_bits=14, u_range=(-3.0, 3.0), node=9, version=4))
    io = res.doc["io"]
    assert res.doc["node"] == 9 and res.doc["version"] == 4
    assert io["adc"]["bits"] == 10 and io["dac"]["bits"] == 14
    assert res.adc.lo == pytest.approx(-1.0, abs=res.adc.lsb) and res.dac.hi == pytest.approx(3.0, abs=res.dac.lsb)
    assert (res.u_min, res.u_max) == (res.dac.lo, res.dac.hi)     # no u_limits: the DAC span
