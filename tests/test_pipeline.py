"""Design -> quantise -> verify, for the paper's two cases and beyond."""
import numpy as np
import pytest

import supervisor.quantise as quantise_mod
from supervisor.errors import QuantisationError
from supervisor.pipeline import build, verify_document

from conftest import design_args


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
        build(design_args("--r", "0.2", "--alpha", "0.8"))


def test_verify_document_reports_a_tampered_design(paper_disk):
    import copy

    from contract import gainset
    doc = copy.deepcopy(paper_disk.doc)
    doc["K"]["q"] = [q // 8 for q in doc["K"]["q"]]     # a hand-edited set, re-sealed
    problems = verify_document(gainset.seal(doc))
    assert problems and any("outside the disk" in p or "DAC counts" in p for p in problems)


def test_sopdt_and_toml_models_go_through_the_pipeline(tmp_path):
    res = build(design_args("--model", "sopdt", "--r", "0.5", "--alpha", "0.4"))
    assert res.model.n == 3 and res.max_du_counts <= 1
    p = tmp_path / "m.toml"
    p.write_text("A = [[0.9, 0.0], [0.1, 0.8]]\nB = [1.0, 0.0]\nC = [0.0, 1.0]\ndt = 0.5\n")
    res = build(design_args("--model", str(p), "--r", "0.6", "--alpha", "0.3"))
    assert res.gainset.n == 2 and np.all(res.design.in_disk)
