"""``supervisor bench --plant PATH.toml``: a design run against a plant other than its model, still exact."""
from __future__ import annotations

import json

import pytest

from supervisor import rig
from supervisor.cli import main as supervisor_main
from supervisor.intsim import simulate_integer
from supervisor.models import sopdt_model
from supervisor.pipeline import build
from supervisor.rig_nodes import _commands
from supervisor.spec import DesignSpec, ModelSpec

DESIGN = ["--model", "sopdt", "--gain", "1", "--delay", "0.3", "--T1", "1.5", "--T2", "1.2", "--dt", "1",
          "--r", "0.5", "--alpha", "0.4"]
TRUE = {"gain": 1.4, "delay": 1.6, "T1": 2.5, "T2": 0.7, "dt": 1.0}


def plant_file(tmp_path, **over):
    p = {**TRUE, **over}
    path = tmp_path / "true.toml"
    path.write_text('kind = "sopdt"\n' + "".join(f"{k} = {v!r}\n" for k, v in p.items()))
    return str(path)


def bench(capsys, *flags):
    rc = supervisor_main(["bench", "--json", "--version", "1", "--no-zenoh", "-i", "vbus", "--steps", "40", *DESIGN,
                          *flags])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if out.out.strip() else None), out.err


def test_a_mismatched_plant_runs_exact_against_the_integer_simulation_on_that_plant(tmp_path, capsys):
    rc, report, _ = bench(capsys, "--plant", plant_file(tmp_path))
    assert rc == 0 and report["exact"] is True and report["max_du_counts"] == 0
    assert report["plant"]["path"].endswith("true.toml") and report["plant"]["kind"] == "sopdt"
    assert report["plant"]["params"] == TRUE and report["plant"]["samples"] == 40
    res = build(DesignSpec(model=ModelSpec(kind="sopdt", gain=1.0, delay_s=0.3, T1_s=1.5, T2_s=1.2, dt_s=1.0),
                           r=0.5, alpha=0.4, version=1))
    true = sopdt_model(*TRUE.values())                                # the plant, built here from its numbers
    on_true = simulate_integer(res.gainset, true.A, true.B, true.C, res.adc, res.dac, 40)
    on_model = simulate_integer(res.gainset, res.model.A, res.model.B, res.model.C, res.adc, res.dac, 40)
    assert report["u"] == [res.dac.to_value(int(c)) for c in on_true["dac"]]
    assert on_true["dac"].tolist() != on_model["dac"].tolist()      # the mismatch is real: another trace


def test_without_plant_the_report_names_the_design_model(capsys):
    rc, report, _ = bench(capsys)
    assert rc == 0 and report["exact"] is True
    assert report["plant"]["path"] is None and report["plant"]["kind"] == "design model"
    assert report["plant"]["params"]["dt"] == 1.0 and report["plant"]["samples"] == 40


def test_a_plant_with_a_dead_time_the_unit_could_not_hold_is_benched(tmp_path, capsys):
    rc, report, _ = bench(capsys, "--plant", plant_file(tmp_path, delay=9.5))
    assert report["exact"] is True and report["plant"]["params"]["delay"] == 9.5


@pytest.mark.parametrize("make, text", [
    (lambda p: str(p / "none.toml"), "none.toml: expected a readable TOML file"),
    (lambda p: plant_file(p, dt=0.5), r"rig: plant .*true.toml: expected the design's dt = 1 s, found dt = 0.5 s"),
    (lambda p: plant_file(p, T1=-1.0), r"true.toml: sopdt: expected delay_s >= 0, T1_s > 0"),
])
def test_a_bad_plant_file_is_one_error_line(tmp_path, capsys, make, text):
    import re
    rc, _, err = bench(capsys, "--plant", make(tmp_path))
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert rc == 2 and len(lines) == 1 and re.search(text, lines[0]), err


def test_as_processes_the_plant_sim_command_gets_the_plant_file():
    cfg = rig.RigConfig(steps=5, bus=("socketcan", "vcan0"), plant="/x/true.toml")
    _, plant_cmd = _commands({1: "/x/gs.json"}, cfg)
    assert plant_cmd[plant_cmd.index("--model") + 1] == "/x/true.toml"
    _, plain = _commands({1: "/x/gs.json"}, rig.RigConfig(steps=5, bus=("socketcan", "vcan0")))
    assert "--model" not in plain
