"""Canary rollouts (``supervisor push --canary K --soak S``): a canary that refuses or faults stops the rest."""
import contextlib
import io
import threading
import time

from contract import frames as fr
from fieldbus.zenoh_session import open_session
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from supervisor import rollout
from supervisor.cli import main
from zenoh_helpers import free_port, make_doc, make_gs, plant_io, step, wait_until

BAD = 3          # the version that makes the faulty canary lose its ADC frames


class Stepper:
    """Steps a unit every 5 ms; with ``faults_on`` the version after which its ADC frames stop coming."""

    def __init__(self, unit, faults_on=None):
        self.unit, self.faults_on, self.io = unit, faults_on, plant_io()
        self.changed_at = {}                  # version -> monotonic time it was first seen running
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        l = 0
        while not self._stop.wait(0.005):
            self.changed_at.setdefault(self.unit.gs.version, time.monotonic())
            if self.unit.gs.version == self.faults_on:
                self.unit.on_sync(l & 0xFFFF)     # SYNC, then no ADC: the sample times out
                self.unit.expire()
            else:
                step(self.unit, self.io, l)
            l += 1

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)


@contextlib.contextmanager
def units(port, versions: dict, faulty=()):
    with contextlib.ExitStack() as stack:
        s = stack.enter_context(open_session(port=port))
        out = {}
        for n, v in versions.items():
            u = Unit(make_gs(v, node=n), setpoint=1.0)
            stack.enter_context(ZenohLink(u, s, telemetry_period_s=0.05, log=io.StringIO(), allow_unsigned=True))
            out[n] = (u, stack.enter_context(Stepper(u, BAD if n in faulty else None)))
        yield out


def _push(tmp_path, port, version, *flags):
    from contract import gainset
    path = tmp_path / f"v{version}.json"
    path.write_text(gainset.dumps(make_doc(version)))
    return main(["push", str(path), "--zenoh-port", str(port), *flags])


def test_a_canary_that_refuses_stops_the_rollout_and_the_rest_are_untouched(tmp_path, capsys):
    port = free_port()
    with units(port, {1: 5, 2: 1, 3: 1, 4: 1}) as us:
        rc = _push(tmp_path, port, 3, "--node", "1-4", "--canary", "1", "--soak", "0.5")
        out, err = capsys.readouterr()
        versions = {n: u.gs.version for n, (u, _) in us.items()}
    assert rc == 1 and "node 1 did not apply the gain set: replay" in out
    assert err.count("\n") == 1 and "stopped at the canary push; applied: none; not pushed: 2, 3, 4" in err
    assert versions == {1: 5, 2: 1, 3: 1, 4: 1}


def test_a_canary_that_faults_in_its_soak_stops_the_rollout_and_the_rest_are_untouched(tmp_path, capsys):
    port = free_port()
    with units(port, {1: 1, 2: 1, 3: 1, 4: 1}, faulty={2}) as us:
        rc = _push(tmp_path, port, BAD, "--node", "1-4", "--canary", "2", "--soak", "1")
        out, err = capsys.readouterr()
        versions = {n: u.gs.version for n, (u, _) in us.items()}
    assert rc == 1 and "node 1 applied gain set version 3" in out and "node 2 applied gain set version 3" in out
    assert "node 2 failed the soak: faults during the soak: timeout +" in out
    assert "stopped after the canary soak; applied: 1; not pushed: 3, 4" in err and err.count("\n") == 1
    assert versions == {1: BAD, 2: BAD, 3: 1, 4: 1}


def test_healthy_canaries_soak_before_the_rest_is_pushed(tmp_path, capsys):
    port = free_port()
    with units(port, {1: 1, 2: 1, 3: 1}) as us:
        rc = _push(tmp_path, port, 4, "--node", "1-3", "--canary", "1", "--soak", "0.6")
        wait_until(lambda: all(4 in us[n][1].changed_at for n in us), 5, "every stepper to run version 4")
        canary_at = us[1][1].changed_at[4]
        rest_at = min(us[n][1].changed_at[4] for n in (2, 3))
    assert rc == 0 and "all 3 nodes applied the gain set" in capsys.readouterr().out
    assert rest_at - canary_at >= 0.6


def test_soak_problem_reads_the_canarys_telemetry():
    ok = {"version": 4, "mode": fr.MODE_NORMAL, "faults": {"timeout": 2}}
    assert rollout.soak_problem(ok, ok, 4, 0.1) is None                      # old faults, none new
    assert rollout.soak_problem(ok, dict(ok, faults={"timeout": 5, "crc": 1}), 4, 0.1) == \
        "faults during the soak: crc +1, timeout +3"
    assert rollout.soak_problem(ok, dict(ok, version=3), 4, 0.1) == "runs version 3, not 4"
    assert rollout.soak_problem(ok, dict(ok, mode=fr.MODE_HOLD), 4, 0.1).startswith("in mode 1")
    assert rollout.soak_problem(ok, ok, 4, 2.5) == "telemetry stopped (2.5 s old at the end of the soak)"
    assert rollout.soak_problem(None, None, 4, None) == "no telemetry during the soak"


class FakeCache:
    def __init__(self, clock):
        self.latest, self.clock, self.at = {}, clock, {}

    def age_s(self, n):
        return None if n not in self.at else self.clock() - self.at[n]


def test_soak_fails_a_node_as_soon_as_its_faults_grow_and_keeps_watching_the_others():
    # telemetry every 0.5 s of a 1.5 s soak; node 2 reports a timeout at 0.5 s and looks clean again
    # later (a counter that went back: only the moment it grew must count)
    now = [0.0]
    cache = FakeCache(lambda: now[0])
    node2 = {0.5: {"timeout": 1}}

    def tick(dt):
        now[0] += 0.5
        for n in (1, 2):
            cache.latest[n] = {"version": 7, "mode": 0, "faults": node2.get(now[0], {}) if n == 2 else {}}
            cache.at[n] = now[0]
    now[0] = -0.5
    tick(0)
    got = rollout.soak(cache, {1: 7, 2: 7}, 1.5, clock=lambda: now[0], sleep=tick)
    assert got == {1: None, 2: "faults during the soak: timeout +1"} and now[0] >= 1.5
