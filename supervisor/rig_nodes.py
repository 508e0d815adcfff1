"""The rig's nodes on one CAN bus: the recorder, and the unit(s) and plant node as threads or processes.

:func:`run_inprocess` runs every node as a thread of this process (python-can's ``virtual``
bus works only so); :func:`run_processes` starts ``local-unit`` and ``plant-sim`` as OS
processes (``sys.executable -m ...``) and stops them cleanly, whatever happens. Both take a
:class:`supervisor.rig.RigConfig` and return a :class:`RigRun`; :mod:`supervisor.rig` checks it.
"""
from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from contract import frames as fr
from contract.errors import FrameError
from fieldbus.can_bus import log_listeners, open_bus
from fieldbus.keyfile import read_key_file
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from local_unit.zenoh_link import open_link
from plant_sim.node import PlantNode

START_TIMEOUT_S = 120.0     # a child's start-up (python ~20x slower inside the test VM)
STOP_TIMEOUT_S = 10.0


class Recorder:
    """Every valid ADC/DAC frame of ``nodes`` on the bus, by sample (first frame of a sample wins)."""

    def __init__(self, bus, nodes, steps: int, listeners=(), progress=None):
        self.bus, self.steps, self.listeners, self.progress = bus, steps, list(listeners), progress
        self.adc = {n: {} for n in nodes}
        self.dac = {n: {} for n in nodes}
        self.heartbeats = set()

    @classmethod
    def open(cls, stack, bus_cfg, nodes, steps: int, log=None, progress=None) -> "Recorder":
        """A recorder on its own bus (and a ``can.Logger`` for ``log``), closed by ``stack``."""
        return cls(stack.enter_context(open_bus(*bus_cfg)), nodes, steps, log_listeners(stack, log), progress)

    def poll(self, timeout: float) -> None:
        msg = self.bus.recv(timeout)
        if msg is None:
            return
        for listener in self.listeners:
            listener.on_message_received(msg)
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        try:
            frame = fr.decode(msg.arbitration_id, bytes(msg.data))
        except FrameError:
            return
        if isinstance(frame, fr.Heartbeat):
            self.heartbeats.add(frame.node)
        elif isinstance(frame, fr.Adc) and frame.node in self.adc:
            self.adc[frame.node].setdefault(frame.sample, frame.value)
        elif isinstance(frame, fr.Dac) and frame.node in self.dac:
            self.dac[frame.node].setdefault(frame.sample, (frame.value, bool(frame.held or frame.safe)))
            if self.progress is not None:
                self.progress(min(len(d) for d in self.dac.values()), self.steps)

    def done(self) -> bool:
        return all(len([s for s in d if s < self.steps]) >= self.steps for d in self.dac.values())

    def until(self, cond, deadline: float) -> bool:
        while not cond():
            if time.monotonic() > deadline:
                return False
            self.poll(0.05)
        return True


@dataclass
class RigRun:
    """What one run left: the recorder, each unit's fault counters, the plant node's counters."""

    recorder: Recorder
    faults: dict = field(default_factory=dict)
    plant_stats: dict = field(default_factory=dict)


def run_inprocess(gainsets: dict, plants: dict, cfg: RigConfig, *, before_plant=None, progress=None) -> RigRun:
    """Threads: one unit per node of ``gainsets``, one plant node serving ``plants``, and the recorder.

    ``before_plant()`` runs once the units are up and before the first SYNC (live changes are staged there).
    """
    stop = threading.Event()
    with contextlib.ExitStack() as stack:
        rec = Recorder.open(stack, cfg.bus, list(gainsets), cfg.steps, cfg.log, progress)
        units = {n: Unit(gs, n, setpoint=cfg.setpoint) for n, gs in gainsets.items()}
        if cfg.zenoh is not None:
            key = read_key_file(cfg.key_file) if cfg.key_file else None
            for u in units.values():
                stack.enter_context(open_link(u, config_path=cfg.zenoh[0], port=cfg.zenoh[1], key=key))
        unit_buses = {n: stack.enter_context(open_bus(*cfg.bus)) for n in units}
        pnode = PlantNode(stack.enter_context(open_bus(*cfg.bus)), plants)
        threads = [threading.Thread(target=run_unit, args=(unit_buses[n], u), daemon=True,
                                    kwargs=dict(stop=stop, max_samples=cfg.steps)) for n, u in units.items()]
        drive = (lambda: pnode.realtime(cfg.steps, cfg.period_s, stop=stop)) if cfg.period_s else \
            (lambda: pnode.lockstep(cfg.steps, stop=stop))
        threads.append(threading.Thread(target=drive, daemon=True))
        try:
            for t in threads[:-1]:
                t.start()
            if before_plant is not None:
                before_plant()
            threads[-1].start()
            rec.until(rec.done, time.monotonic() + cfg.deadline_s)
            threads[-1].join(cfg.deadline_s)
        finally:
            stop.set()
            for t in threads:
                t.join(STOP_TIMEOUT_S)
    return RigRun(rec, {n: dict(u.faults) for n, u in units.items()}, pnode.stats)


def _stop(proc, grace_s: float = 0.0) -> tuple[str, str]:
    """Give a child ``grace_s`` to end, then terminate it, then kill it. Returns (stdout, stderr)."""
    for action, wait_s in ((None, grace_s), (proc.terminate, STOP_TIMEOUT_S), (proc.kill, STOP_TIMEOUT_S)):
        if action is not None and proc.poll() is None:
            action()
        try:
            return proc.communicate(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
    return "", ""


def _last_json(text: str, key: str) -> dict:
    for line in reversed((text or "").splitlines()):
        with contextlib.suppress(ValueError):
            obj = json.loads(line)
            if isinstance(obj, dict) and key in obj:
                return obj[key]
    return {}


def zenoh_flags(zenoh) -> list:
    """local-unit flags for ``zenoh`` = (config path, port), or None for no link."""
    if zenoh is None:
        return ["--no-zenoh"]
    config, port = zenoh
    return (["--zenoh-config", str(config)] if config else []) + (["--zenoh-port", str(port)] if port else [])


def _commands(paths: dict, cfg: RigConfig) -> tuple[dict, list]:
    """The local-unit command of each node and the one plant-sim command serving them all."""
    bus = ["-i", cfg.bus[0], "-c", cfg.bus[1]]
    units = {n: [sys.executable, "-m", "local_unit.cli", "--gainset", str(p), "--node", str(n),
                 "--setpoint", repr(cfg.setpoint), "--max-samples", str(cfg.steps), *bus, *zenoh_flags(cfg.zenoh),
                 *(["--key-file", cfg.key_file] if cfg.key_file else [])]
             for n, p in paths.items()}
    plant = [sys.executable, "-m", "plant_sim.cli", *[a for p in paths.values() for a in ("--gainset", str(p))],
             "--nodes", ",".join(map(str, paths)), "--steps", str(cfg.steps), *bus]
    return units, plant + (["--period", repr(cfg.period_s)] if cfg.period_s else [])


def run_processes(paths: dict, cfg: RigConfig, *, before_plant=None, progress=None) -> RigRun:
    """A local-unit process per node of ``paths`` (node -> gain-set file) and one plant-sim; this process records."""
    unit_cmds, plant_cmd = _commands(paths, cfg)
    procs, grace_s = {}, 0.0
    with contextlib.ExitStack() as stack:
        rec = Recorder.open(stack, cfg.bus, list(paths), cfg.steps, cfg.log, progress)
        try:
            for n, cmd in unit_cmds.items():
                procs[n] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            rec.until(lambda: rec.heartbeats >= set(paths) or any(procs[n].poll() is not None for n in paths),
                      time.monotonic() + START_TIMEOUT_S)
            for n in paths:
                if n not in rec.heartbeats or procs[n].poll() is not None:
                    raise RuntimeError(f"local-unit did not start (node {n}): {_stop(procs.pop(n))[1].strip()[-300:]}")
            if before_plant is not None:
                before_plant()
            procs["plant"] = subprocess.Popen(plant_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            rec.until(lambda: rec.done() or procs["plant"].poll() is not None, time.monotonic() + cfg.deadline_s)
            rec.until(rec.done, time.monotonic() + 1.0)   # frames still queued after the plant ended
            grace_s = STOP_TIMEOUT_S                       # all end by themselves after --steps samples
        finally:
            outs = {name: _stop(p, grace_s) for name, p in procs.items()}
    for name, (_, err) in outs.items():
        if procs[name].returncode not in (0, -15):
            who = "plant-sim" if name == "plant" else f"local-unit node {name}"
            print(f"rig: {who} exited {procs[name].returncode}: {err.strip()[-300:]}", file=sys.stderr)
    faults = {n: _last_json(outs.get(n, ("", ""))[0], "local_unit").get("faults", {}) for n in paths}
    return RigRun(rec, faults, _last_json(outs.get("plant", ("", ""))[0], "plant_sim").get("stats", {}))
