"""supervisor.spec: a design as a frozen value; bad fields are refused by name."""
import dataclasses

import numpy as np
import pytest

from contract.errors import FrameError
from supervisor.errors import ModelError
from supervisor.spec import DesignSpec, ModelSpec


def test_a_spec_is_frozen_and_a_variant_is_a_new_value():
    spec = DesignSpec()
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.r = 0.2
    disk = dataclasses.replace(spec, r=0.2, alpha=0.8)
    assert (spec.r, spec.alpha) == (1.0, 0.0) and (disk.r, disk.alpha) == (0.2, 0.8)
    assert disk == DesignSpec(r=0.2, alpha=0.8) and disk != spec


def test_numbers_and_ranges_are_normalised_so_equal_specs_compare_equal():
    a = DesignSpec(r=1, y_range=[-2, 4], u_limits=[-1, 1], version=3)
    b = DesignSpec(r=1.0, y_range=(-2.0, 4.0), u_limits=(-1.0, 1.0), version=3)
    assert a == b and isinstance(a.r, float) and a.y_range == (-2.0, 4.0) and isinstance(a.u_limits, tuple)


@pytest.mark.parametrize("field, value, match", [
    ("r", "0.2", "design spec: r: expected a number, found '0.2'"),
    ("q", True, "design spec: q: expected a number, found True"),
    ("max_iter", 2.5, "design spec: max_iter: expected an integer, found 2.5"),
    ("version", "7", "design spec: version: expected an integer or None, found '7'"),
    ("y_range", (1.0,), r"design spec: y_range: expected two numbers \(lo, hi\)"),
    ("u_limits", "ab", r"design spec: u_limits: expected two numbers \(lo, hi\) or None"),
    ("solver", 3, "design spec: solver: expected a string, found 3"),
    ("model", "paper", "design spec: model: expected a ModelSpec, found 'paper'"),
])
def test_a_bad_field_is_named_in_a_one_line_error(field, value, match):
    with pytest.raises(ModelError, match=match):
        DesignSpec(**{field: value})


def test_replace_checks_the_new_value_too():
    with pytest.raises(ModelError, match="design spec: alpha: expected a number"):
        dataclasses.replace(DesignSpec(), alpha=None)


def test_the_node_id_is_checked_when_the_spec_is_made():
    with pytest.raises(FrameError, match="node id: expected an integer 1..127, found 0"):
        DesignSpec(node=0)
    assert DesignSpec(node=127).node == 127


def test_converters_and_output_limits_come_from_the_spec():
    spec = DesignSpec(adc_bits=10, y_range=(-1.0, 3.0), dac_bits=8, u_range=(-2.0, 2.0))
    assert spec.adc.bits == 10 and spec.adc.lo == pytest.approx(-1.0, abs=spec.adc.lsb)
    assert spec.adc.hi == pytest.approx(3.0, abs=spec.adc.lsb)
    assert spec.output_limits() == (spec.dac.lo, spec.dac.hi)
    assert dataclasses.replace(spec, u_limits=(-0.5, 0.5)).output_limits() == (-0.5, 0.5)


def test_model_text_maps_to_a_kind():
    assert ModelSpec.parse("paper") == ModelSpec()
    assert ModelSpec.parse("sopdt", T1_s=2.0) == ModelSpec(kind="sopdt", T1_s=2.0)
    assert ModelSpec.parse("plant.toml") == ModelSpec(kind="path", path="plant.toml")
    with pytest.raises(ModelError, match="model: expected 'paper', 'sopdt' or a PATH.toml, found 'nosuch'"):
        ModelSpec.parse("nosuch")


def test_an_existing_file_is_a_model_path_whatever_its_suffix(tmp_path):
    p = tmp_path / "plant.txt"
    p.write_text("A = [[0.5]]\nB = [1.0]\nC = [1.0]\ndt = 0.1\n")
    m = ModelSpec.parse(str(p)).load()
    assert m.A.tolist() == [[0.5]] and m.dt_s == 0.1


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "file"}, r"model: kind: expected one of \('paper', 'sopdt', 'path'\), found 'file'"),
    ({"kind": "path"}, "model: path: expected a file name for kind 'path'"),
    ({"kind": "paper", "path": "x.toml"}, "model: path: expected a file name for kind 'path' \\(and only then\\)"),
    ({"kind": "sopdt", "T1_s": "1.5"}, "model: T1_s: expected a number, found '1.5'"),
])
def test_a_bad_model_spec_names_the_field(kwargs, match):
    with pytest.raises(ModelError, match=match):
        ModelSpec(**kwargs)


def test_sopdt_parameters_reach_the_model():
    fast, slow = ModelSpec(kind="sopdt", T1_s=0.5, T2_s=0.0).load(), ModelSpec(kind="sopdt", T1_s=3.0, T2_s=0.0).load()
    # first order plus dead time: the plant pole is e^(-dt/T1) (exact ZOH)
    assert np.max(np.abs(np.linalg.eigvals(fast.A))) == pytest.approx(np.exp(-1.0 / 0.5))
    assert np.max(np.abs(np.linalg.eigvals(slow.A))) == pytest.approx(np.exp(-1.0 / 3.0))


def test_the_paper_model_is_the_papers_32():
    m = ModelSpec().load()
    assert m.A.tolist() == [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]]
    assert m.B.ravel().tolist() == [0.968, 0.264, 0.235]
