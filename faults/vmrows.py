"""Rows 3, 4 and 5: processes and SocketCAN, in the VM (``scripts/vcan-vm.sh``) or wherever vcan0 is up.

3. The plant I/O node (``plant-sim``) killed with SIGKILL, then started again: the unit, running
   on, must serve the new process within ``fault_limit + 2`` of its samples, on the float law.
4. The unit (``local-unit --store``) killed with SIGKILL, then started again: it must run the
   stored set, and resume without a bump (its first DAC within 2 % of the span of the value the
   I/O node was applying, which the I/O node reports in its ADC frame).
5. vcan0 set down for 2 s and up again while the loop runs and junk frames load the bus: no
   thread dies, the failures are counted (``bus_error``/``send_error``), and the loop recovers by
   itself within 10 samples, on the float law.

Python in the VM is about 20 times slower and a process takes a minute to start, so the child
processes are forked from a server that has imported them already (``multiprocessing``'s
forkserver): a restart takes a fork, and the state is still read by the new process itself.
Everything waits for readiness (samples seen on the bus), never for a fixed time.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import tempfile
import threading
import time

from contract import gainset as gsmod
from fieldbus.can_bus import open_bus
from local_unit.node import run as run_unit
from local_unit.store import Store
from local_unit.unit import Unit

from .harness import ROOT
from .oracle import NORMAL
from .record import Result, Tally
from .trace import BusTrace, follow, mode_of

CHANNEL = "vcan0"
PERIOD_S = 0.1
GAINSET = os.path.join(ROOT, "tests", "fixtures", "demo-replay", "gainset-v1.json")
KEY = bytes(range(2, 34))
READY_S = 600.0                 # a first start in the VM (imports over 9p) may take minutes
_ctx = None


def vcan_up() -> bool:
    return os.path.exists(f"/sys/class/net/{CHANNEL}")


def _cli(module: str, argv: list, out: str) -> None:
    """A forked child: run ``module``'s ``main(argv)`` with stdout/stderr to ``out``."""
    fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    import importlib
    sys.exit(importlib.import_module(module).main(argv))


def spawner():
    """The forkserver context, its server preloading the two CLIs (started once, early)."""
    global _ctx
    if _ctx is None:
        _ctx = multiprocessing.get_context("forkserver")
        _ctx.set_forkserver_preload(["local_unit.cli", "plant_sim.cli", "faults.vmrows"])
        from multiprocessing import forkserver
        forkserver.ensure_running()
    return _ctx


def spawn(module: str, argv: list, out: str):
    p = spawner().Process(target=_cli, args=(module, argv, out), daemon=True)
    p.start()
    return p


def _until(cond, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _normal_since(trace: BusTrace, t: float) -> list:
    return [f for ts, f in trace.dacs() if ts > t and mode_of(f) == NORMAL]


def _plants(path: str) -> dict:
    from plant_sim.cli import build_plants
    return build_plants(argparse.Namespace(gainset=[path], nodes=None, plant_model="true", noise=0.0, seed=0,
                                           disturbance=[]))


class Guarded(threading.Thread):
    """A thread that keeps what escaped its target (``error``)."""

    def __init__(self, target, *args, **kw):
        super().__init__(daemon=True)
        self.fn, self.args, self.kw, self.error = target, args, kw, None

    def run(self):
        try:
            self.fn(*self.args, **self.kw)
        except BaseException as exc:          # noqa: BLE001 - the row reports it
            self.error = exc


def _limits_and_law(tally: Tally, gs, events, restarts=()) -> dict:
    law = follow(gs, 1.0, events, tol=2, restarts=restarts)
    if law["outside"]:
        tally.fail("DAC frames outside the limits", law["outside"])
    return law


def _served_after(tr: BusTrace, t: float):
    """(SYNCs after ``t`` before the first normal DAC after ``t``, that DAC's time and frame or None)."""
    first = next(((ts, f) for ts, f in tr.dacs() if ts > t and mode_of(f) == NORMAL), None)
    waited = sum(1 for ts, k, _ in tr.snapshot() if k == "sync" and ts > t and (first is None or ts < first[0]))
    return waited, first


def row3(quick: bool, tmp: str) -> Result:
    tally, gs, cycles = Tally(), gsmod.load(GAINSET), 1 if quick else 3
    plant_argv = ["--gainset", GAINSET, "--steps", "100000", "--period", str(PERIOD_S), "-i", "socketcan",
                  "-c", CHANNEL]
    waits = []
    with open_bus("socketcan", CHANNEL) as ub, open_bus("socketcan", CHANNEL) as rb, BusTrace(rb, gs.node) as tr:
        unit, stop = Unit(gs, setpoint=1.0), threading.Event()
        th = Guarded(run_unit, ub, unit, stop=stop, adc_timeout_s=PERIOD_S / 2)
        th.start()
        t_start = 0.0
        for c in range(cycles + 1):
            plant = spawn("plant_sim.cli", plant_argv, os.path.join(tmp, f"plant{c}.out"))
            served = _until(lambda: len(_normal_since(tr, t_start)) >= 20, READY_S)
            if c:
                waits.append(_served_after(tr, t_start)[0] if served else None)
            elif not served:
                raise RuntimeError("row 3: the loop never ran 20 samples with the first plant-sim")
            plant.kill()
            _until(lambda: not [e for e in tr.snapshot() if e[0] > time.monotonic() - 5 * PERIOD_S], 60)
            t_start = time.monotonic()
        stop.set()
        th.join(10)
    if th.error is not None or th.is_alive():
        tally.fail(f"the unit's thread {'died: ' + repr(th.error) if th.error else 'did not stop'}")
    for w in waits:
        if w is None or w > unit.fault_limit + 2:
            tally.fail(f"the unit served a restarted plant-sim only after {w} of its samples (limit "
                       f"{unit.fault_limit + 2})")
    law = _limits_and_law(tally, gs, tr.snapshot())
    notes = [f"plant-sim killed and started again {cycles} times; the unit stepped the new process's first "
             f"sample after {waits} of its SYNCs; unit faults {unit.fault_counts()}",
             f"DAC frames on the float law: {law['dacs'] - len(law['off'])} of {law['dacs']} "
             f"(max {law['max_dev']} counts)"]
    return Result(3, "plant I/O node killed, restarted", cycles, tally.failures,
                  f"{sum(w or 0 for w in waits)} samples of the restarted plants", notes=notes + tally.lines(),
                  where="vm")


def row4(quick: bool, tmp: str) -> Result:
    tally, gs, cycles = Tally(), gsmod.load(GAINSET), 1 if quick else 3
    key_file, store, conf = (os.path.join(tmp, f) for f in ("key", "store.json", "gainset-v1.json"))
    with open(key_file, "w") as fh:
        fh.write(KEY.hex())
    os.chmod(key_file, 0o600)
    with open(conf, "w") as fh:
        fh.write(gsmod.dumps(gsmod.seal(gs.doc, KEY)))       # the configured file, signed as well
    Store(store).save(gsmod.seal(dict(gs.doc, version=2), KEY))
    argv = ["--gainset", conf, "--store", store, "--key-file", key_file, "--no-zenoh", "--setpoint", "1",
            "--adc-timeout", str(PERIOD_S / 2), "-i", "socketcan", "-c", CHANNEL]
    limit, restarts, bumps = int(0.02 * ((1 << gs.dac_bits) - 1)), [], []
    with open_bus("socketcan", CHANNEL) as pb, open_bus("socketcan", CHANNEL) as rb, BusTrace(rb, gs.node) as tr:
        from plant_sim.node import PlantNode
        pnode, stop = PlantNode(pb, _plants(GAINSET)), threading.Event()
        plant = Guarded(pnode.realtime, 10 ** 6, PERIOD_S, stop=stop)
        t_start = 0.0
        for c in range(cycles + 1):
            unit = spawn("local_unit.cli", argv, os.path.join(tmp, f"unit{c}.out"))
            if not c:
                plant.start()
            if not _until(lambda: len(_normal_since(tr, t_start)) >= 20, READY_S):
                tally.fail(f"local-unit start {c} did not run 20 samples")
            if c:
                first = next(((t, f) for t, f in tr.dacs() if t > t_start), None)
                bumps.append((restarts[-1][1], first[1].value if first else None, first[1].version if first else None))
            unit.kill()
            missing = pnode.stats["missing"]
            _until(lambda: pnode.stats["missing"] >= missing + 3, 60)
            t_start = time.monotonic()
            restarts.append((t_start, pnode.held[gs.node]))
        stop.set()
        plant.join(10)
    for held, first, version in bumps:
        if version != 2:
            tally.fail(f"the restarted unit ran version {version}, the store holds 2")
        if first is None or abs(first - held) > limit:
            tally.fail(f"a bump at the restart: the I/O node applied DAC {held}, the restarted unit sent {first}")
    law = _limits_and_law(tally, gs, tr.snapshot(), restarts=restarts[:-1])
    notes = [f"local-unit killed {cycles} times and started again from its store (v2); (DAC the I/O node applied, "
             f"the restarted unit's first DAC, its version): {bumps}; a bump is more than {limit} counts (2 %)",
             f"on the float law, taking over from the applied DAC at each restart: {law['dacs'] - len(law['off'])} of "
             f"{law['dacs']} DAC frames (max {law['max_dev']} counts)"]
    return Result(4, "unit killed (SIGKILL), restarted from its store", cycles, tally.failures,
                  f"{pnode.stats['missing']} samples without a DAC while it was down", notes=notes + tally.lines(),
                  where="vm")


def _junk(bus, stop: threading.Event) -> None:
    import can
    k = 0
    while not stop.is_set():
        try:
            bus.send(can.Message(arbitration_id=0x123 + k % 16, data=bytes([k & 0xFF] * 8), is_extended_id=False),
                     timeout=0.0)
        except Exception:
            pass
        k += 1
        time.sleep(0.01)


def row5(quick: bool, tmp: str) -> Result:
    from plant_sim.node import PlantNode
    tally, gs, cycles = Tally(), gsmod.load(GAINSET), 1 if quick else 3
    waits, counted = [], []
    with open_bus("socketcan", CHANNEL) as ub, open_bus("socketcan", CHANNEL) as pb, \
            open_bus("socketcan", CHANNEL) as jb, open_bus("socketcan", CHANNEL) as rb, BusTrace(rb, gs.node) as tr:
        unit, stop = Unit(gs, setpoint=1.0), threading.Event()
        pnode = PlantNode(pb, _plants(GAINSET))
        threads = [Guarded(run_unit, ub, unit, stop=stop, adc_timeout_s=PERIOD_S / 2),
                   Guarded(pnode.realtime, 10 ** 6, PERIOD_S, stop=stop), Guarded(_junk, jb, stop)]
        for t in threads:
            t.start()
        t_up = 0.0
        for c in range(cycles):
            if not _until(lambda: len(_normal_since(tr, t_up)) >= 20, READY_S):
                tally.fail("the loop did not run 20 samples" + (" after the link came up" if c else ""))
            if c:
                waits.append(_served_after(tr, t_up)[0])
            errors = unit.faults["bus_error"] + unit.faults["send_error"]
            subprocess.run(["ip", "link", "set", CHANNEL, "down"], check=True)
            time.sleep(2.0)                  # the outage itself: 20 sample periods
            subprocess.run(["ip", "link", "set", CHANNEL, "up"], check=True)
            t_up = time.monotonic()
            counted.append(unit.faults["bus_error"] + unit.faults["send_error"] - errors)
        recovered = _until(lambda: len(_normal_since(tr, t_up)) >= 20, 120)
        waits.append(_served_after(tr, t_up)[0] if recovered else None)
        stop.set()
        for t in threads:
            t.join(10)
    dead = [repr(t.error) for t in threads if t.error is not None]
    if dead:
        tally.fail(f"threads died: {dead}")
    if not all(counted):
        tally.fail(f"an outage was not counted (bus_error + send_error per outage: {counted})")
    for w in waits:
        if w is None or w > 10:
            tally.fail(f"the loop recovered only after {w} samples")
    law = _limits_and_law(tally, gs, tr.snapshot())
    notes = [f"vcan0 down for 2 s, {cycles} times, under a 100 frame/s junk load: the unit counted {counted} bus/send "
             f"errors; the plant node {pnode.stats['send_error']} send and {pnode.stats['bus_error']} bus errors; "
             f"the first normal sample came {waits} SYNCs after the link was up",
             f"DAC frames on the float law: {law['dacs'] - len(law['off'])} of {law['dacs']} (max {law['max_dev']} "
             f"counts; the recorder misses frames while the link is down); unit faults {unit.fault_counts()}"]
    return Result(5, "vcan0 down, then up, under load", cycles, tally.failures,
                  f"{pnode.stats['missing']} samples while the link was down", notes=notes + tally.lines(),
                  where="vm")


ROWS = {3: row3, 4: row4, 5: row5}


def run_row(row: int, quick: bool = False) -> Result:
    t0 = time.perf_counter()
    spawner()
    with tempfile.TemporaryDirectory(prefix=f"faults-row{row}-") as tmp:
        res = ROWS[row](quick, tmp)
    res.seconds = time.perf_counter() - t0
    return res
