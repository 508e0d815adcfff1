"""Model files (supervisor.model_file): the A/B/C/dt form and the kind = "sopdt" form, read and written."""
import numpy as np
import pytest

from supervisor.errors import ModelError
from supervisor.model_file import load_toml, model_from_sopdt_toml, toml_number, write_sopdt_toml
from supervisor.models import paper_model, sopdt_model


GOOD = """
name = "paper"
dt = 1.0
A = [[0, 1, 0], [0, 0, 1], [0, 0, 0.632]]
B = [0.968, 0.264, 0.235]
C = [1, 0, 0]
"""


def test_load_toml_reads_the_paper_model(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(GOOD)
    m = load_toml(p)
    ref = paper_model()
    np.testing.assert_array_equal(m.A, ref.A)
    np.testing.assert_array_equal(m.B, ref.B)
    np.testing.assert_array_equal(m.C, ref.C)
    assert m.dt_s == 1.0 and m.name == "paper"


def test_load_toml_accepts_nested_column_and_row(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text("dt = 0.5\nA = [[0.5]]\nB = [[2.0]]\nC = [[1.0]]\n")
    m = load_toml(p)
    assert m.B.shape == (1, 1) and m.dt_s == 0.5 and m.name == str(p)


@pytest.mark.parametrize("text, match", [
    (GOOD.replace("dt = 1.0", ""), "expected key 'dt'"),
    (GOOD.replace("C = [1, 0, 0]", ""), "expected key 'C'"),
    (GOOD.replace("B = [0.968, 0.264, 0.235]", "B = [0.968, 0.264]"), r"B: expected shape \(3, 1\)"),
    (GOOD.replace("[0, 0, 1]", '[0, "zero", 1]'), r"A\[1\]\[1\]: expected a number, found 'zero'"),
    (GOOD.replace("[0, 0, 1]", "[0, 1]"), "A: expected rows of equal length"),
    (GOOD.replace("A = [[0, 1, 0], [0, 0, 1], [0, 0, 0.632]]", "A = [[0, 1, 0], [0, 0, 1]]"),
     "A: expected a square matrix"),
    (GOOD.replace("dt = 1.0", "dt = true"), "dt: expected a number, found True"),
    (GOOD.replace("dt = 1.0", "dt = -1.0"), "dt: expected a finite number of seconds > 0"),
    (GOOD.replace("C = [1, 0, 0]", "C = [1, 0, 0"), "TOML syntax error"),
    (GOOD.replace("[0, 0, 1]", "[0, nan, 1]"), r"A\[1\]\[1\]: expected a finite number, found nan"),
    (GOOD.replace("C = [1, 0, 0]", "C = [1, -inf, 0]"), r"C\[1\]: expected a finite number, found -inf"),
    (GOOD + "foo = 1\n", "expected keys A, B, C, dt \\(and name; or kind = \"sopdt\"\\), found unknown key 'foo'"),
])
def test_load_toml_bad_files_name_the_file_and_the_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ModelError, match=match) as info:
        load_toml(p)
    assert str(p) in str(info.value)


def test_load_toml_missing_file(tmp_path):
    with pytest.raises(ModelError, match="expected a readable TOML file"):
        load_toml(tmp_path / "nope.toml")


def test_load_toml_refuses_a_file_that_is_not_utf8(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(GOOD.replace('name = "paper"', 'name = "caf\xe9"').encode("latin-1"))
    with pytest.raises(ModelError, match=r"expected a UTF-8 TOML file, found byte 0xe9 at offset \d+") as info:
        load_toml(p)
    assert str(p) in str(info.value)


def test_models_fall_back_to_tomli_where_tomllib_is_missing(monkeypatch, tmp_path):
    """Python 3.10 has no tomllib; pyproject's tomli (the same parser) must be used instead."""
    import importlib.util
    import sys
    import types
    try:
        import tomllib as real
    except ImportError:                  # on Python 3.10 itself
        real = pytest.importorskip("tomli")
    import supervisor.model_file as model_file
    fake = types.ModuleType("tomli")
    fake.load, fake.TOMLDecodeError = real.load, real.TOMLDecodeError
    monkeypatch.setitem(sys.modules, "tomllib", None)              # `import tomllib` raises ImportError
    monkeypatch.setitem(sys.modules, "tomli", fake)
    spec = importlib.util.spec_from_file_location("supervisor._model_file_py310", model_file.__file__)
    py310 = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, py310)             # a fresh copy; supervisor.model_file is untouched
    spec.loader.exec_module(py310)
    assert py310.tomllib is fake
    p = tmp_path / "m.toml"
    p.write_text(GOOD)
    np.testing.assert_array_equal(py310.load_toml(p).A, paper_model().A)


SOPDT = {"kind": "sopdt", "gain": 1.5, "delay": 0.3, "T1": 2.0, "T2": 0.5, "dt": 0.25}


def _sopdt_text(**change) -> str:
    doc = {k: v for k, v in {**SOPDT, **change}.items() if v is not None}
    def value(v):
        return f'"{v}"' if isinstance(v, str) else str(v).lower() if isinstance(v, bool) else repr(v)
    return "".join(f"{k} = {value(v)}\n" for k, v in doc.items())


def _same_matrices(a, b) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("A", "B", "C")) and a.dt_s == b.dt_s


@pytest.mark.parametrize("gain, delay, T1, T2, dt", [(1.5, 0.3, 2.0, 0.5, 0.25), (-0.8, 0.0, 3.0, 0.0, 0.5),
                                                    (2.0, 1.1, 1.0, 1.0, 0.5), (1.0, 6.0, 1.5, 1.2, 1.0)])
def test_a_sopdt_file_loads_to_exactly_the_sopdt_models_matrices(tmp_path, gain, delay, T1, T2, dt):
    p = tmp_path / "plant.toml"
    p.write_text(f'kind = "sopdt"\nname = "oven"\ngain = {gain}\ndelay = {delay}\nT1 = {T1}\nT2 = {T2}\ndt = {dt}\n')
    m = load_toml(p)
    assert _same_matrices(m, sopdt_model(gain, delay, T1, T2, dt))
    assert m.name == "oven" and str(p) in m.note


def test_a_sopdt_file_with_integer_values_and_no_name_is_named_after_the_file(tmp_path):
    p = tmp_path / "plant.toml"
    p.write_text('kind = "sopdt"\ngain = 2\ndelay = 0\nT1 = 3\nT2 = 0\ndt = 1\n')
    m = load_toml(p)
    assert m.name == str(p) and _same_matrices(m, sopdt_model(2.0, 0.0, 3.0, 0.0, 1.0)) and m.n == 1


@pytest.mark.parametrize("change, match", [
    ({"kind": "ss"}, "kind: expected \"sopdt\", found 'ss'"),
    ({"T1": None}, "expected keys kind, gain, delay, T1, T2, dt .and name., found no 'T1'"),
    ({"A": "[[1]]"}, "found unknown key 'A'"),
    ({"delay": True}, "delay: expected a number, found True"),
    ({"dt": "0.25"}, "dt: expected a number, found '0.25'"),
    ({"T2": -0.5}, "sopdt: expected delay_s >= 0, T1_s > 0"),
    ({"gain": 0}, "sopdt: gain: expected K != 0"),
    ({"delay": 2.0}, "delay_s: expected a dead time of at most 6 samples"),
    ({"name": 3}, "name: expected a string, found 3"),
])
def test_a_bad_sopdt_file_is_one_line_naming_the_file_and_the_key(tmp_path, change, match):
    p = tmp_path / "bad.toml"
    p.write_text(_sopdt_text(**change))
    with pytest.raises(ModelError, match=match) as info:
        load_toml(p)
    assert str(info.value).startswith(f"{p}: ") and "\n" not in str(info.value)


def test_a_state_space_file_missing_a_key_names_the_sopdt_form_too(tmp_path):
    p = tmp_path / "half.toml"
    p.write_text("gain = 1.5\ndelay = 0.3\nT1 = 2.0\nT2 = 0.5\ndt = 0.25\n")
    with pytest.raises(ModelError, match=f"{p}: expected key 'A' \\(or kind = \"sopdt\"\\), found keys"):
        load_toml(p)


@pytest.mark.parametrize("change, match", [
    ({"kind": "abc"}, "m.toml: kind: expected \"sopdt\", found 'abc'"),
    ({"T2": None}, "m.toml: expected keys kind, gain, delay, T1, T2, dt .and name., found no 'T2'"),
    ({"tau": 0.3}, "found unknown key 'tau'"),
    ({"gain": "1.5"}, "m.toml: gain: expected a number, found '1.5'"),
    ({"T1": 0.0}, "m.toml: sopdt: expected delay_s >= 0, T1_s > 0"),
    ({"gain": 0.0}, "m.toml: sopdt: gain: expected K != 0"),
    ({"name": 3}, "m.toml: name: expected a string, found 3"),
])
def test_a_bad_sopdt_model_file_is_refused_naming_the_key(change, match):
    doc = {k: v for k, v in {**SOPDT, **change}.items() if v is not None}
    with pytest.raises(ModelError, match=match):
        model_from_sopdt_toml(doc, "m.toml")


def test_a_sopdt_model_file_gives_the_exact_zoh_model_with_its_name():
    model = model_from_sopdt_toml({**SOPDT, "name": "oven"}, "m.toml")
    direct = sopdt_model(1.5, 0.3, 2.0, 0.5, 0.25)
    assert model.name == "oven" and "m.toml" in model.note
    assert np.array_equal(model.A, direct.A) and np.array_equal(model.B, direct.B)


def test_write_sopdt_toml_reads_back_bit_for_bit_with_its_name_and_comments(tmp_path):
    p = tmp_path / "w.toml"
    values = (0.1 + 0.2, 1.0 / 3.0, 2.0 ** 0.5, 0.0, 0.25)           # not exact in decimal: repr must carry them
    name = 'the "oven"\\ \u00e9\u2603\t\x7f'
    write_sopdt_toml(p, *values, name=name, comments=["first", "two\nlines"])
    m = load_toml(p)
    assert m.name == name and _same_matrices(m, sopdt_model(*values))
    assert p.read_text(encoding="utf-8").splitlines()[:3] == ["# first", "# two", "# lines"]


def test_toml_number_takes_integers_and_floats_but_not_booleans_or_strings():
    assert toml_number(3, "k", "f.toml") == 3.0 and isinstance(toml_number(3, "k", "f.toml"), float)
    for bad in (True, "3", None, [3]):
        with pytest.raises(ModelError, match="f.toml: k: expected a number, found"):
            toml_number(bad, "k", "f.toml")
