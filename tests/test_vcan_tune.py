"""SocketCAN vcan0: ``supervisor tune --sim`` with plant-sim and local-unit as OS processes (supervisor.tune_procs).

The plant is a TOML file only the plant-sim process reads; the tuner (this process) records the
samples from vcan0 and drives the local-unit process over Zenoh on loopback. Run inside the VM
(the kernel here has no CAN); one run costs the children's start-up (~60 s each in the VM, in
parallel) plus ~25 s of real time at the plant's dt = 0.05 s:
    scripts/vcan-vm.sh --native-if-possible --rwdir .vcan-out -- python -m pytest -q -m vcan \\
        -p no:cacheprovider --basetemp=.vcan-out/tmp tests/test_vcan_tune.py
"""
import json
import os

import pytest

from contract import frames as fr
from supervisor.cli import main
from supervisor.tune_procs import Children

# inside the VM (VCAN_VM=1) a missing vcan0 must fail, never skip
pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(not os.path.exists("/sys/class/net/vcan0") and not os.environ.get("VCAN_VM"),
                                 reason="needs SocketCAN vcan0")]
TRUTH = {"gain": 1.5, "delay": 0.1, "T1": 0.5, "T2": 0.2, "dt": 0.05}      # a fast plant: few seconds of real time


def test_tune_sim_with_processes_over_vcan0_identifies_pushes_and_meets_the_spec(tmp_path, monkeypatch, capsys):
    path = tmp_path / "plant.toml"
    path.write_text('kind = "sopdt"\n' + "".join(f"{k} = {v!r}\n" for k, v in TRUTH.items()))
    stopped = []
    real_stop = Children.stop
    monkeypatch.setattr(Children, "stop", lambda self: stopped.append(real_stop(self)) or stopped[-1])
    S, P = 2.0, 5.0
    code = main(["tune", "--sim", "--plant", str(path), "-i", "socketcan", "-c", "vcan0", "--step-size", "0.5",
                 "--settling", str(S), "--overshoot", str(P), "--y-range", "-1", "4", "--u-range", "-1", "2",
                 "--noise", "0.002", "--seed", "3", "--max-time", "20", "--cl-time", "3", "--timeout", "20",
                 "--lease", "30", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.out + captured.err
    rep = json.loads(captured.out)
    model = rep["identified"]["model"]
    assert abs(model["gain"] / TRUTH["gain"] - 1) <= 0.03, model
    residence = TRUTH["delay"] + TRUTH["T1"] + TRUTH["T2"]
    assert abs((model["delay"] + model["T1"] + model["T2"]) / residence - 1) <= 0.05, model
    assert rep["pushed"] is True and rep["robust"]["ok"] is True
    m = rep["measured"]
    assert m["overshoot_pct"] <= P + 1.0 and m["settling_time_s"] <= 1.2 * S, m
    # the children were processes: stopped once, cleanly, the unit running the pushed set
    outs = stopped[0]
    assert {name: code for name, (code, _) in outs.items()} == {"plant-sim": 0, "local-unit": 0}, outs
    unit = json.loads(outs["local-unit"][1].strip().splitlines()[-1])["local_unit"]
    plant = json.loads(outs["plant-sim"][1].strip().splitlines()[-1])["plant_sim"]
    assert unit["version"] == rep["version"] and unit["mode"] == fr.MODE_NORMAL, unit     # not safe
    assert plant["mode"] == "realtime" and plant["plant"]["source"] == "file", plant
    print(f"tune over vcan0: {rep['experiment']}, identified {model}, measured {m}, unit faults {unit['faults']}, "
          f"plant stats {plant['stats']}")
