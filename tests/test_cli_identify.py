"""``supervisor identify`` as a user runs it (in process), on traces in the bench's CSV format."""
import csv
import json
try:                                   # Python >= 3.11
    import tomllib
except ImportError:                    # Python 3.10
    import tomli as tomllib

import numpy as np
import pytest

from supervisor.cli import main
from supervisor.rig import write_trace
from supervisor.model_file import load_toml
from supervisor.models import sopdt_model
from test_identify import record

PLANT = (1.5, 0.4, 4.0, 2.5, 0.25)


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def data():
    return record(np.random.default_rng(11), PLANT)


@pytest.fixture
def trace(tmp_path, data):
    """The trace as ``bench --trace`` writes it: sample,y0,y,u,faults (no time column)."""
    _, u, y = data
    path = tmp_path / "trace.csv"
    write_trace(path, {"y0": [0.0] * len(y), "y": list(y), "u": list(u), "faulty_samples": [0] * len(y)})
    return path


def _write(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def test_json_has_the_model_fit_and_sigma_keys_and_finds_the_plant(capsys, trace):
    rc, out, _ = _run(capsys, "identify", trace, "--dt", PLANT[4], "--json")
    assert rc == 0
    rep = json.loads(out)
    assert set(rep["model"]) >= {"kind", "gain", "delay", "T1", "T2", "dt"}
    assert set(rep["sigma"]) >= {"gain", "delay", "T1", "T2"} and "fit_pct" in rep
    m = rep["model"]
    assert m["kind"] == "sopdt" and m["dt"] == PLANT[4]
    assert m["gain"] == pytest.approx(PLANT[0], rel=0.03)
    assert m["delay"] + m["T1"] + m["T2"] == pytest.approx(sum(PLANT[1:4]), rel=0.05)


def test_a_t_s_column_gives_the_sample_time_without_dt(capsys, tmp_path, data):
    t, u, y = data
    path = _write(tmp_path / "t.csv", ["t_s", "u", "y"], zip(t, u, y))
    rc, out, _ = _run(capsys, "identify", path, "--json", "--structure", "fopdt")
    rep = json.loads(out)
    assert rc == 0 and rep["model"]["dt"] == pytest.approx(PLANT[4]) and rep["model"]["kind"] == "fopdt"
    assert rep["model"]["T2"] == 0.0


def test_output_writes_a_model_file_that_reads_back_as_the_reported_model(capsys, tmp_path, trace):
    model = tmp_path / "m.toml"
    rc, out, _ = _run(capsys, "identify", trace, "--dt", PLANT[4], "--json", "-o", model)
    rep = json.loads(out)
    with open(model, "rb") as fh:
        doc = tomllib.load(fh)
    assert rc == 0 and {k: doc[k] for k in rep["model"]} == {**rep["model"], "kind": "sopdt"}
    m = load_toml(model)
    assert m.dt_s == PLANT[4] and m.n >= 2


def test_design_takes_the_model_file_identify_writes(capsys, tmp_path, trace):
    """``identify -o`` then ``design --model`` designs for exactly sopdt_model of the reported parameters."""
    model = tmp_path / "plant.toml"
    rc, out, _ = _run(capsys, "identify", trace, "--dt", PLANT[4], "--json", "-o", model)
    m = json.loads(out)["model"]
    rc_design, out, err = _run(capsys, "design", "--model", model, "--json")
    assert rc == 0 and rc_design == 0, err
    rep = json.loads(out)
    expected = sopdt_model(m["gain"], m["delay"], m["T1"], m["T2"], m["dt"])
    for key in ("A", "B", "C"):
        assert np.array_equal(np.array(rep["model"][key]).reshape(getattr(expected, key).shape),
                              getattr(expected, key))
    assert rep["model"]["dt"] == PLANT[4] and rep["model"]["name"] == f"identified {m['kind']}"
    assert str(model) in rep["model"]["note"] and all(rep["in_disk"])


def test_design_refuses_an_identified_dead_time_longer_than_the_unit_holds_naming_the_file(capsys, tmp_path, trace):
    """A FOPDT forced onto this plant takes most of T2 = 2.5 s into its dead time: over 7 samples of 0.25 s."""
    model = tmp_path / "fo.toml"
    rc, out, _ = _run(capsys, "identify", trace, "--dt", PLANT[4], "--structure", "fopdt", "--json", "-o", model)
    assert rc == 0 and json.loads(out)["model"]["delay"] > 7 * PLANT[4]
    rc, out, err = _run(capsys, "design", "--model", model)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert err.startswith(f"error: {model}: sopdt: delay_s: expected a dead time of at most 7 samples")


def test_plot_writes_a_png_and_the_human_report_names_the_fit(capsys, tmp_path, trace):
    fig = tmp_path / "fit.png"
    rc, out, _ = _run(capsys, "identify", trace, "--dt", PLANT[4], "--plot", fig)
    assert rc == 0 and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fit" in out and "gain" in out and "+-" in out and f"wrote figure {fig}" in out


def test_other_column_names_are_taken_by_flag(capsys, tmp_path, data):
    t, u, y = data
    path = _write(tmp_path / "c.csv", ["time", "dac", "adc"], zip(t, u, y))
    rc, out, _ = _run(capsys, "identify", path, "--dt", PLANT[4], "--u-column", "dac", "--y-column", "adc", "--json")
    assert rc == 0 and json.loads(out)["model"]["gain"] == pytest.approx(PLANT[0], rel=0.03)


@pytest.mark.parametrize("make, flags, match", [
    (lambda p, d: _write(p, ["u", "y"], zip(d[1], d[2])), [], "expected a t_s column or --dt S, found neither"),
    (lambda p, d: _write(p, ["u", "out"], zip(d[1], d[2])), ["--dt", "1"], "expected a column 'y', found columns"),
    (lambda p, d: _write(p, ["u", "y"], [(1, 2), (3, "")]), ["--dt", "1"], "line 3: y: expected a number, found ''"),
    (lambda p, d: _write(p, ["t_s", "u", "y"], zip(d[0], d[1], d[2])), ["--dt", "1"], "--dt 1 disagrees with the t_s"),
    (lambda p, d: _write(p, ["u", "y"], [(1.0, 2.0)] * 30), ["--dt", "1"], "expected an input that moves"),
    (lambda p, d: p, ["--dt", "1"], "No such file"),
    (lambda p, d: p.write_bytes(b"\xff\xfe\x00garbage") and p, ["--dt", "1"],
     "expected a UTF-8 text CSV, found byte 0xff at offset 0"),
])
def test_bad_input_is_one_error_line_and_exit_2(capsys, tmp_path, data, make, flags, match):
    path = make(tmp_path / "bad.csv", data)
    rc, out, err = _run(capsys, "identify", path, *flags)
    assert rc == 2 and out == ""
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert match in err


def test_a_closed_loop_trace_from_the_design_pipeline_is_identified(capsys, tmp_path):
    """A bench-like trace: the designed loop on the ZOH plant, from rest, through the ADC and DAC."""
    from supervisor.pipeline import build
    from supervisor.simulate import simulate
    from supervisor.spec import DesignSpec, ModelSpec
    res = build(DesignSpec(model=ModelSpec(kind="sopdt", gain=1.0, delay_s=0.3, T1_s=1.5, T2_s=1.2, dt_s=0.25),
                           version=1))
    run = simulate(res.model, res.design.K, res.f, 120, setpoint=[(0, 1.0), (60, 2.0)], u_min=res.u_min,
                   u_max=res.u_max, adc=res.adc, dac=res.dac, plant_model=res.plant, noise_std=0.01, seed=3)
    path = tmp_path / "loop.csv"
    write_trace(path, {"y0": list(run["y0"]), "y": list(run["y_meas"]), "u": list(run["u"]),
                       "faulty_samples": [0] * 120})
    rc, out, _ = _run(capsys, "identify", path, "--dt", "0.25", "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["offsets"]["u_fitted"]
    assert rep["model"]["gain"] == pytest.approx(1.0, rel=0.03)
    m = rep["model"]
    assert m["delay"] + m["T1"] + m["T2"] == pytest.approx(3.0, rel=0.05)


@pytest.mark.parametrize("noise, wide", [(0.0005, False), (0.02, True)])
def test_the_human_report_gives_the_step_response_band_and_says_when_it_is_wider_than_tune_stops_at(
        capsys, tmp_path, noise, wide):
    _, u, y = record(np.random.default_rng(11), PLANT, noise_frac=noise)
    path = tmp_path / "t.csv"
    write_trace(path, {"y0": [0.0] * len(y), "y": list(y), "u": list(u), "faulty_samples": [0] * len(y)})
    rc, out, _ = _run(capsys, "identify", path, "--dt", PLANT[4])
    _, js, _ = _run(capsys, "identify", path, "--dt", PLANT[4], "--json")
    band = json.loads(js)["sigma"]["step"]
    line = next(ln for ln in out.splitlines() if "unit-step response within +-" in ln)
    assert rc == 0 and f"+- {100 * band:.2g} %" in line and (band > 0.0075) is wide
    assert ("wider than the 0.75 % at which supervisor tune stops stepping" in line) is wide
