"""``supervisor demo``: the paper's experiment end to end (virtual bus here, Zenoh on loopback)."""
import csv
import json

from supervisor.cli import main


def test_demo_runs_both_phases_pushes_at_the_sample_and_writes_its_outputs(capsys, tmp_path):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--steps", "100", "--push-at", "25", "--second-step-at", "35",
               "--no-progress"])
    stdout, stderr = capsys.readouterr()
    assert rc == 0, stderr
    assert "vbus" in stderr and "no SocketCAN vcan0" in stderr         # it says which bus it chose
    report = json.loads((out / "report.json").read_text())
    assert report["exact"] is True and report["max_du_counts"] == 0
    assert [(c["kind"], c["applied_at"]) for c in report["changes"]] == [("gainset", 25), ("setpoint", 35)]
    first, switch, second = report["phases"]
    assert [p["samples"] for p in report["phases"]] == [[0, 25], [25, 35], [35, 100]]
    assert abs(first["steady_state_error"]) < 0.01 and abs(second["steady_state_error"]) < 0.01
    assert first["settling_time_s"] < second["settling_time_s"]         # the disk design is the slower one here
    assert switch["faults"] == 0 and switch["rise_time_s"] is None      # no step in that phase (NaN -> null)
    rows = list(csv.reader((out / "trace.csv").open()))
    assert rows[0] == ["sample", "y0", "y", "u", "faults"] and len(rows) == 101
    assert float(rows[36][1]) == 1.5 and float(rows[35][1]) == 1.0
    assert (out / "demo.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "bus.asc").read_text().count(" 281 ") == 100          # every ADC frame of node 1 logged
    assert "| step to 1 at 0, design r=1 alpha=0 |" in stdout and (out / "metrics.md").read_text().count("\n") == 5


def test_demo_refuses_a_schedule_outside_the_run(capsys):
    assert main(["demo", "--steps", "20", "--push-at", "30"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: demo: expected 0 < --push-at") and err.count("\n") == 1


def test_demo_tune_tunes_against_a_plant_file_then_runs_the_phases_with_the_tuned_set(capsys, tmp_path):
    import numpy as np

    from supervisor.model_file import load_toml
    from supervisor.models import paper_model
    out, S, P = tmp_path / "demo", 15.0, 5.0
    rc = main(["demo", "--tune", "--tune-settling", str(S), "--tune-overshoot", str(P), "--out", str(out),
               "--no-progress"])
    stdout, stderr = capsys.readouterr()
    assert rc == 0, stderr
    ref = paper_model()                                          # the plant file is the paper's (3.2), as printed
    plant = load_toml(out / "plant.toml")
    assert np.array_equal(plant.A, ref.A) and np.array_equal(plant.B, ref.B) and np.array_equal(plant.C, ref.C)
    report = json.loads((out / "report.json").read_text())
    tune = report["tune"]
    true_gain = 1.0 * (0.968 + 0.264 + 0.235 / (1 - 0.632))     # C (I - A)^-1 B of (3.2) by hand
    assert abs(tune["true"]["gain"] - true_gain) < 1e-9
    assert abs(tune["identified"]["model"]["gain"] / true_gain - 1) <= 0.03
    assert tune["pushed"] is True and tune["robust"]["ok"] is True
    assert tune["measured"]["overshoot_pct"] <= P + 1 and tune["measured"]["settling_time_s"] <= 1.2 * S
    first = report["phases"][0]
    assert "tuned" in first["phase"] and first["overshoot_pct"] <= P + 1 and first["settling_time_s"] <= 1.2 * S
    assert report["exact"] is True
    gainsets = [c for c in report["changes"] if c["kind"] == "gainset"]
    assert [c["applied_at"] for c in gainsets] == [30] and all(c["ok"] for c in gainsets)
    assert "identified" in stdout and "(true 1.871)" in stdout and "measured" in stdout


def test_demo_tune_refuses_a_spec_the_tuner_refuses_with_one_line(capsys, tmp_path):
    rc = main(["demo", "--tune", "--tune-settling", "1", "--out", str(tmp_path / "d"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "error: tune: settling_s: expected at least 2 sample periods" in err
    assert not (tmp_path / "d" / "report.json").exists()
