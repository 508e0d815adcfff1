"""``supervisor tune --sim`` with processes (supervisor.tune_procs), natively: the pieces.

python-can's ``virtual`` bus and the project's ``vbus`` do not cross processes, so the whole
path runs only over vcan0 (``tests/test_vcan_tune.py``, in the VM). Here: the children's argv
checked by the real ``plant-sim`` and ``local-unit`` parsers, the readiness wait on a scripted
bus and clock, a child that exits at once (a one-line error naming it, the other child stopped),
real children that never meet (each on its own ``virtual`` bus) stopped cleanly, and the CLI's
choice of threads or processes by the bus.
"""
import contextlib
import json
import sys

import can
import pytest

from contract import frames as fr
from fieldbus.can_bus import open_bus
from local_unit import cli as unit_cli
from plant_sim import cli as plant_cli
from plant_sim.model_args import plant_model
from supervisor import tune_procs
from supervisor.cli import main
from supervisor.spec import DesignSpec
from supervisor.tune_procs import ChildError, Children, commands, proc_rig, wait_ready

NODE = 3
BASE = DesignSpec(y_range=(-1.0, 4.0), u_range=(-1.0, 2.0), node=NODE)


def plant(tmp_path, dt=0.05) -> str:
    p = tmp_path / "plant.toml"
    p.write_text(f'kind = "sopdt"\ngain = 1.5\ndelay = 0.1\nT1 = 0.5\nT2 = 0.2\ndt = {dt!r}\n')
    return str(p)


def _argv(tmp_path):
    gs, key = tmp_path / "gs.json", tmp_path / "key"
    gs.write_text("{}")                 # the parsers only check that the files exist
    key.write_text("00" * 32)
    return commands(plant(tmp_path), gs, key, node=NODE, bus=("socketcan", "vcan0"), port=17447, period_s=0.05,
                    noise=0.002, seed=7)


def test_the_childrens_argv_is_what_the_real_plant_sim_and_local_unit_accept(tmp_path):
    cmds = _argv(tmp_path)
    assert set(cmds) == {"plant-sim", "local-unit"}
    assert cmds["plant-sim"][:3] == [sys.executable, "-m", "plant_sim.cli"]
    assert cmds["local-unit"][:3] == [sys.executable, "-m", "local_unit.cli"]
    p = plant_cli.build_parser().parse_args(cmds["plant-sim"][3:])
    plant_cli.check_args(p)
    model = plant_model(p)
    assert (p.model, p.period, p.noise, p.seed) == (plant(tmp_path), 0.05, 0.002, 7)
    assert model.dt_s == 0.05 and p.steps > 10 ** 8           # real time at the plant's dt, until stopped
    assert (p.interface, p.channel) == ("socketcan", "vcan0") and p.gainset == [str(tmp_path / "gs.json")]
    u = unit_cli.build_parser().parse_args(cmds["local-unit"][3:])
    unit_cli.check_args(u)
    assert (u.node, u.setpoint, u.max_samples) == (NODE, 0.0, None)
    assert (u.interface, u.channel, u.zenoh_port, u.no_zenoh) == ("socketcan", "vcan0", 17447, False)
    assert u.key_file == str(tmp_path / "key") and not u.allow_unsigned


class ScriptedBus:
    """recv() hands out the scripted frames (None: a quiet poll), then nothing."""

    def __init__(self, ids):
        self.frames = [None if i is None else can.Message(arbitration_id=i, data=b"\x00") for i in ids]

    def recv(self, timeout=None):
        return self.frames.pop(0) if self.frames else None


class Clock:
    def __init__(self, step=0.1):
        self.t, self.step = 0.0, step

    def __call__(self):
        self.t += self.step
        return self.t


class Running:
    """Children that never end (check() passes)."""

    def check(self):
        pass


HB, DAC = fr.HEARTBEAT_BASE + NODE, fr.DAC_BASE + NODE


def test_ready_once_the_unit_heartbeats_closes_samples_and_answers_its_state():
    asked = []
    answers = iter([False, True])

    def state_ok():
        asked.append(len(bus.frames))
        return next(answers)

    bus = ScriptedBus([HB, fr.SYNC_ID, DAC, fr.SYNC_ID, DAC + 1, DAC, DAC, None, None, None, None, None, None])
    wait_ready(Running(), bus, NODE, state_ok, timeout_s=60, clock=Clock())
    assert len(asked) == 2                      # not asked before 3 DAC frames of this node; again when refused
    assert asked[0] == 6                        # 7 frames read: the third DAC frame of node 3 is the 7th


@pytest.mark.parametrize("ids, name, found", [
    ([], "local-unit", "local-unit (node 3) sent no heartbeat on the bus within 5 s"),
    ([HB, HB], "plant-sim", "plant-sim's samples were not answered by node 3"),
    ([HB, DAC, DAC, DAC], "local-unit", "local-unit (node 3) runs on the bus but its state does not answer"),
])
def test_not_up_in_time_names_the_child_and_what_was_missing(ids, name, found):
    with pytest.raises(ChildError, match=r"^tune --sim: " + found.replace("(", r"\(").replace(")", r"\)")) as exc:
        wait_ready(Running(), ScriptedBus(ids), NODE, lambda: False, timeout_s=5, clock=Clock())
    assert exc.value.name == name and exc.value.returncode is None


def _py(code: str) -> list:
    return [sys.executable, "-c", code]


def test_a_child_that_exits_at_once_is_a_one_line_error_naming_it_and_the_other_is_stopped(tmp_path):
    kids = Children(str(tmp_path))
    try:
        kids.start({"plant-sim": _py("import sys; print('warming up', file=sys.stderr); "
                                     "print('error: --model: no such file', file=sys.stderr); sys.exit(2)"),
                    "local-unit": _py("import time; time.sleep(120)")})
        with open_bus("vbus", "tune-procs-exit") as bus, \
                pytest.raises(ChildError, match=r"^tune --sim: plant-sim exited with status 2 before it was up: "
                                                r"error: --model: no such file$") as exc:
            wait_ready(kids, bus, NODE, lambda: False, timeout_s=60)
        assert exc.value.name == "plant-sim" and exc.value.returncode == 2 and "\n" not in str(exc.value)
        assert kids.procs["local-unit"].poll() is None          # still running until stopped
    finally:
        first = kids.stop()
    assert first["plant-sim"][0] == 2 and first["local-unit"][0] == -15     # SIGTERM, not a kill
    assert kids.stop() == first and not kids.procs                        # safe twice


def test_children_that_never_meet_on_a_bus_are_a_timeout_error_and_are_stopped_cleanly(tmp_path, monkeypatch):
    """Real plant-sim and local-unit from :func:`proc_rig`, each on its own ``virtual`` bus (which does not
    cross processes): they run, never see each other, and are terminated after the wait, ending cleanly."""
    stopped = []
    real_stop = Children.stop

    def spy(self):
        stopped.append(real_stop(self))
        return stopped[-1]

    monkeypatch.setattr(Children, "stop", spy)
    with pytest.raises(ChildError, match=r"local-unit \(node 3\) sent no heartbeat on the bus within 12 s"):
        with proc_rig(plant(tmp_path), BASE, ("virtual", "tune-procs-apart"), timeout_s=12):
            pytest.fail("the rig came up without a shared bus")
    outs = stopped[0]
    assert set(outs) == {"plant-sim", "local-unit"}
    for name, key in (("plant-sim", "plant_sim"), ("local-unit", "local_unit")):
        code, out = outs[name]
        assert code == 0, (name, code)                        # SIGTERM handled: the summary line printed
        assert key in json.loads(out.strip().splitlines()[-1])


def test_a_sim_period_other_than_the_plants_dt_is_refused_before_any_child_starts(tmp_path, monkeypatch):
    monkeypatch.setattr(Children, "start", lambda self, cmds: pytest.fail("a child was started"))
    with pytest.raises(ValueError, match=r"^--sim-period: expected the plant model's dt = 0.05 s, found 0.01 s"):
        with proc_rig(plant(tmp_path), BASE, ("socketcan", "vcan0"), period_s=0.01):
            pass


TUNE = ["tune", "--sim", "--step-size", "0.5", "--settling", "2", "--overshoot", "5"]


@pytest.mark.parametrize("argv, found", [
    (["-i", "virtual"], "-i/--interface: expected vbus (threads) or a bus between processes such as socketcan"),
    (["-i", "socketcan"], "-c/--channel: expected a channel for --sim -i socketcan (e.g. vcan0), found none"),
])
def test_tune_sim_refuses_a_bus_it_cannot_run_on_with_one_line(tmp_path, argv, found, capsys):
    assert main([*TUNE, "--plant", plant(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert found in err and err.count("\n") == 1


def test_tune_sim_on_a_bus_between_processes_runs_the_process_rig(tmp_path, monkeypatch, capsys):
    """The hook: ``-i socketcan -c vcan0`` goes to :func:`proc_rig` (the plant's dt as the period unless
    --sim-period says), whose failure to come up is exit 1 with its one line."""
    calls = []

    @contextlib.contextmanager
    def fake_rig(path, base, bus, *, period_s, noise, seed):
        calls.append((path, base.node, bus, period_s, noise, seed))
        raise ChildError("tune --sim: local-unit exited with status 2 before it was up: error: bus", name="local-unit")
        yield

    monkeypatch.setattr(tune_procs, "proc_rig", fake_rig)
    path = plant(tmp_path)
    assert main([*TUNE, "--plant", path, "-i", "socketcan", "-c", "vcan0", "--noise", "0.001"]) == 1
    assert capsys.readouterr().err == "error: tune --sim: local-unit exited with status 2 before it was up: " \
                                      "error: bus\n"
    assert main([*TUNE, "--plant", path, "-i", "socketcan", "-c", "vcan0", "--sim-period", "0.05", "--node", "4",
                 "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["pushed"] is False and "local-unit exited" in rep["error"]
    assert calls == [(path, 1, ("socketcan", "vcan0"), None, 0.001, 0), (path, 4, ("socketcan", "vcan0"), 0.05, 0.0, 0)]
