"""``supervisor design`` and ``supervisor plot`` as a user runs them (in process)."""
import json

import numpy as np
import pytest
import scipy.linalg

from contract import gainset
from supervisor.cli import main


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_design_json_has_the_contract_keys_and_matches_an_independent_dare(capsys):
    rc, out, _ = _run(capsys, "design", "--model", "paper", "--r", "1", "--alpha", "0", "--json")
    assert rc == 0
    rep = json.loads(out)
    for key in ("model", "K", "poles", "in_disk", "observer_poles", "metrics", "solver", "iterations"):
        assert key in rep
    A, B, C = (np.array(rep["model"][k], float) for k in ("A", "B", "C"))
    A, B, C = A, B.reshape(-1, 1), C.reshape(1, -1)
    Abar = np.block([[np.ones((1, 1)), C @ A], [np.zeros((3, 1)), A]])
    Bbar = np.vstack([C @ B, B])
    Q = np.diag([1.0, 0, 0, 0])
    P = scipy.linalg.solve_discrete_are(Abar, Bbar, Q, np.array([[1.0]]))
    K = np.linalg.solve(1.0 + Bbar.T @ P @ Bbar, Bbar.T @ P @ Abar).ravel()
    assert np.allclose(rep["K"], K, atol=1e-6)
    assert all(rep["in_disk"]) and all(len(p) == 2 for p in rep["poles"])


def _strict(text: str):
    """``text`` parsed as RFC 8259 JSON: NaN, Infinity and -Infinity are refused."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_design_json_is_strict_json_with_a_settling_time_never_reached_as_null(capsys):
    """A weight q of 0.001 on the error: the paper loop creeps, not inside the 2 % band within the simulated step."""
    rc, out, _ = _run(capsys, "design", "--q", "0.001", "--json")
    assert rc == 0
    m = _strict(out)["metrics"]
    assert m["settling_time_s"] is None and m["rise_time_s"] > 0


def test_design_writes_a_gain_set_that_parses_and_is_signed_with_a_key_file(capsys, tmp_path):
    key = tmp_path / "key.hex"
    key.write_text("ab" * 32 + "\n")
    out_file = tmp_path / "g.json"
    rc, out, _ = _run(capsys, "design", "--r", "0.2", "--alpha", "0.8", "-o", str(out_file),
                      "--key-file", str(key), "--node", "5", "--version", "12")
    assert rc == 0 and "wrote" in out
    gs = gainset.load(out_file, key=bytes.fromhex("ab" * 32), node=5)
    assert gs.version == 12
    assert "(3.2) as printed" in out and "ZOH model of (3.1)" in out


def test_design_iterate_reports_the_trap_and_the_fallback(capsys):
    rc, out, _ = _run(capsys, "design", "--r", "0.2", "--alpha", "0.8", "--solver", "iterate", "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["solver_requested"] == "iterate" and rep["solver"] == "schur"
    assert any("outside the disk" in n for n in rep["notes"])
    assert all(abs(complex(*p) - 0.8) < 0.2 for p in rep["poles"])


@pytest.mark.parametrize("argv, match", [
    (["--r", "0"], "expected a radius r > 0, found 0.0"),
    (["--r", "-0.5"], "expected a radius r > 0"),
    (["--r", "0.5", "--alpha", "0.7"], "inside the unit circle"),
    (["--r", "1.5"], "inside the unit circle"),
    (["--q", "nan"], "q: expected a finite number > 0, found nan"),
    (["--h", "0"], "h: expected a finite number > 0"),
    (["--model", "sopdt", "--T1", "-1"], "T1"),
    (["--model", "nosuch"], "expected 'paper', 'sopdt' or a PATH.toml"),
    (["--node", "0"], "node id: expected an integer 1..127, found 0"),
])
def test_each_bad_input_gives_one_error_line_and_exit_2(capsys, argv, match):
    rc, out, err = _run(capsys, "design", *argv)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert match in lines[0]


@pytest.mark.parametrize("text, match", [
    ("A = [[1.0, 2.0]]\nB = [1.0]\nC = [1.0]\ndt = 1\n", "A"),                       # non-square
    ("A = [[0.5, 0.0], [0.0, 0.5]]\nB = [1.0, 0.0]\nC = [1.0, 1.0]\ndt = 1\n", "controllable"),
    ("A = [[1.0]]\nB = [1.0]\nC = [1.0]\ndt = 1\n", "z = 1"),
    ("A = [[0.5, 0.0], [0.0, 0.5]]\nB = [[1.0, 0.0], [0.0, 1.0]]\nC = [1.0, 0.0]\ndt = 1\n", "B"),
    ("A = [[0.5]]\nB = [0.0]\nC = [1.0]\ndt = 1\n", "controllable"),
    ("A = [[0.5]]\nB = [1.0]\nC = [1.0]\n", "dt"),
    ("A = [[0.5]\n", "TOML"),
])
def test_bad_model_files_are_named_in_the_error(capsys, tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    rc, _, err = _run(capsys, "design", "--model", str(p))
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert match in err


def test_plot_writes_a_png_of_both_paper_cases(capsys, tmp_path):
    png = tmp_path / "fig.png"
    rc, out, _ = _run(capsys, "plot", "-o", str(png))
    assert rc == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000


def _design_flags(*argv):
    import argparse

    from supervisor.cli.common import add_design_args, spec_from_args
    p = argparse.ArgumentParser()
    add_design_args(p)
    return spec_from_args(p.parse_args(list(argv)))


def test_no_flags_give_the_default_spec():
    from supervisor.spec import DesignSpec
    assert _design_flags() == DesignSpec()


def test_every_design_flag_lands_in_its_spec_field():
    from supervisor.spec import DesignSpec, ModelSpec
    spec = _design_flags("--model", "sopdt", "--gain", "2", "--delay", "0.1", "--T1", "3", "--T2", "0", "--dt", "0.5",
                         "--q", "2", "--h", "3", "--r", "0.5", "--alpha", "0.4", "--solver", "iterate", "--tol", "1e-9",
                         "--max-iter", "50", "--observer", "kalman", "--damping", "0.5", "--node", "7", "--version", "9",
                         "--adc-bits", "10", "--y-range", "-1", "3", "--dac-bits", "14", "--u-range", "-3", "3",
                         "--u-limits", "-1", "1", "--u-safe", "0.5")
    assert spec == DesignSpec(model=ModelSpec(kind="sopdt", gain=2.0, delay_s=0.1, T1_s=3.0, T2_s=0.0, dt_s=0.5),
                              q=2.0, h=3.0, r=0.5, alpha=0.4, solver="iterate", tol=1e-9, max_iter=50,
                              observer="kalman", damping=0.5, node=7, version=9, adc_bits=10, y_range=(-1.0, 3.0),
                              dac_bits=14, u_range=(-3.0, 3.0), u_limits=(-1.0, 1.0), u_safe=0.5)


# --- the design core at its edges (reliability issue, item 8) -------------------------------------------

def _run_strict(capsys, *argv):
    """As _run, with every Python warning turned into an error: nothing may reach stderr but the error line."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return _run(capsys, *argv)


@pytest.mark.parametrize("argv", [["--model", "sopdt", "--r", "0.05", "--alpha", "-0.8"],
                                  ["--model", "paper", "--r", "0.05", "--alpha", "0.95"]])
def test_small_valid_disks_are_designed_with_every_pole_inside(capsys, argv):
    rc, out, err = _run_strict(capsys, "design", *argv, "--json")
    assert rc == 0 and err == ""
    rep = json.loads(out)
    A, B, C = (np.array(rep["model"][k], float) for k in ("A", "B", "C"))
    n = A.shape[0]
    Abar = np.block([[np.ones((1, 1)), C[None, :] @ A], [np.zeros((n, 1)), A]])
    Bbar = np.concatenate([[C @ B], B])[:, None]
    poles = np.linalg.eigvals(Abar - Bbar @ np.array(rep["K"])[None, :])
    r, alpha = float(argv[3]), float(argv[5])
    assert np.all(np.abs(poles - alpha) < r)


@pytest.mark.parametrize("gain", ["1e5", "1e-9"])
def test_controllability_is_not_judged_by_the_plant_gain(capsys, gain):
    rc, out, err = _run_strict(capsys, "design", "--model", "sopdt", "--gain", gain)
    assert "controllable" not in err
    assert rc == 0 or "design refused: integer loop differs" in err


@pytest.mark.parametrize("argv, match", [
    (["--damping", "nan"], "damping: expected a finite number 0 < s < 1, found nan"),
    (["--solver", "iterate", "--max-iter", "0"], "max_iter: expected an integer >= 1, found 0"),
    (["--model", "sopdt", "--delay", "1e6"], "delay_s: expected a dead time of at most 6 samples"),
    (["--model", "sopdt", "--dt", "1e-6"], "delay_s: expected a dead time of at most 6 samples"),
    (["--model", "sopdt", "--delay", "2000"], "delay_s: expected a dead time of at most 6 samples"),
    (["--u-safe", "9"], "u_safe: expected a finite value inside the DAC span"),
    (["--u-safe", "nan"], "u_safe: expected a finite value inside the DAC span"),
    (["--u-limits", "-5", "5"], "u_min: expected a finite value inside the DAC span"),
    (["--q", "1e-12", "--h", "1e12"], r"K is held to \d+\.\d% only \(more than 1%: at Q28"),
    (["--model", "sopdt", "--gain", "1e-300"], "riccati schur: expected a stabilising solution"),
    (["--model", "sopdt", "--T1", "1e-300"], "sopdt: expected a finite discretisation"),
])
def test_each_edge_input_gives_one_error_line_and_nothing_else(capsys, argv, match):
    import re
    rc, out, err = _run_strict(capsys, "design", *argv)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert re.search(match, lines[0])


def test_a_model_file_that_is_not_utf8_gives_one_error_line(capsys, tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "r\xe9servoir"\nA = [[0.5]]\nB = [1.0]\nC = [1.0]\ndt = 1\n'.encode("latin-1"))
    rc, _, err = _run_strict(capsys, "design", "--model", str(p))
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith(f"error: {p}: expected a UTF-8 TOML file")


def test_a_two_state_model_named_paper_gets_a_dead_beat_observer_not_the_papers(capsys, tmp_path):
    p = tmp_path / "paper2.toml"
    p.write_text('name = "paper, two states"\nA = [[0.5, 0.2], [0.0, 0.3]]\nB = [1.0, 1.0]\nC = [1.0, 0.0]\ndt = 1\n')
    rc, out, err = _run_strict(capsys, "design", "--model", str(p), "--json")
    assert rc == 0 and err == ""
    rep = json.loads(out)
    assert rep["observer"] == "deadbeat" and len(rep["f"]) == 2
    assert np.allclose(np.array(rep["observer_poles"], float), 0.0, atol=1e-6)


def test_a_refused_design_names_the_saturation_that_the_wider_limits_remove(capsys):
    import re
    base = ["design", "--model", "sopdt", "--r", "0.1", "--alpha", "0.85"]
    rc, _, err = _run_strict(capsys, *base, "--u-limits", "-0.2", "0.2")
    assert rc == 2
    found = re.search(r"integer loop differs from the float loop by \d+ DAC counts .*: "
                      r"the design saturates the DAC for (\d+) of 60 samples", err)
    assert found and int(found.group(1)) > 0
    rc, out, err = _run_strict(capsys, *base)          # the same design within the DAC span: no saturation, verified
    assert rc == 0 and err == ""
