"""The rig's nodes on one CAN bus: the recorder, and the unit(s) and plant node as threads or processes.

:func:`run_inprocess` runs every node as a thread of this process (the in-process buses,
the project's ``vbus`` and python-can's ``virtual``, work only so); :func:`run_processes` starts ``local-unit`` and ``plant-sim`` as OS
processes (``sys.executable -m ...``) and stops them cleanly, whatever happens. Both take a
:class:`supervisor.rig.RigConfig` and return a :class:`RigRun`; :mod:`supervisor.rig` checks it.
"""
from __future__ import annotations

import contextlib
import gc
import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from contract import frames as fr
from contract.errors import FrameError
from fieldbus.can_bus import log_listeners, open_bus
from fieldbus.keyfile import read_key_file
from local_unit.node import run as run_unit
from local_unit.node import serve as serve_units
from local_unit.unit import Unit
from local_unit.zenoh_link import open_link
from plant_sim.node import PlantNode

if TYPE_CHECKING:                     # the rig's config, imported only for the annotations
    from .rig import RigConfig

START_TIMEOUT_S = 120.0     # the children's start-up, per 4 units (python ~20x slower inside the test VM)
STOP_TIMEOUT_S = 10.0
RECORDER_BUS_KW = {"vbus": {"rx_queue_size": 1 << 22}}   # the recorder must hold a whole run if it falls behind


class Recorder:
    """Every frame on the bus, kept raw while the loops run and decoded by :meth:`finish`.

    During the run :meth:`poll` only appends the received message and counts DAC frames and
    heartbeats by id (no decoding, little allocation: the loops share this process's CPU).
    :meth:`finish` decodes the valid frames of ``nodes`` by absolute sample number (16-bit
    numbers extended forward, :func:`contract.frames.extend_sample`; the first frame of a
    sample wins): ``adc[n][l]`` count, ``dac[n][l]`` (count, held or safe), ``dac_version[n][l]``
    (the low 16 bits of the version the unit ran), ``dac_t[n][l]`` and ``sync_t[l]`` (bus
    timestamps, ``msg.timestamp``, s).
    """

    def __init__(self, bus, nodes, steps: int, listeners=(), progress=None):
        self.bus, self.steps, self.listeners, self.progress = bus, steps, list(listeners), progress
        self.nodes = list(nodes)
        self.frames: list = []
        self.counts = dict.fromkeys(self.nodes, 0)      # DAC frames seen per node (live)
        self.heartbeats = set()
        self.adc = {n: {} for n in self.nodes}
        self.dac = {n: {} for n in self.nodes}
        self.dac_version = {n: {} for n in self.nodes}
        self.dac_t = {n: {} for n in self.nodes}
        self.sync_t = {}
        self._first = self.nodes[0] if self.nodes else None

    @classmethod
    def open(cls, stack, bus_cfg, nodes, steps: int, log=None, progress=None) -> "Recorder":
        """A recorder on its own bus (and a ``can.Logger`` for ``log``), closed by ``stack``."""
        bus = stack.enter_context(open_bus(*bus_cfg, **RECORDER_BUS_KW.get(bus_cfg[0], {})))
        return cls(bus, nodes, steps, log_listeners(stack, log), progress)

    def poll(self, timeout: float) -> bool:
        """Take at most one frame (waiting up to ``timeout``); False when none came."""
        msg = self.bus.recv(timeout)
        if msg is None:
            return False
        for listener in self.listeners:
            listener.on_message_received(msg)
        self.frames.append(msg)
        n = msg.arbitration_id - fr.DAC_BASE
        if n in self.counts:
            self.counts[n] += 1
            if n == self._first and self.progress is not None:
                self.progress(min(self.counts.values()), self.steps)
        elif fr.HEARTBEAT_BASE < msg.arbitration_id <= fr.HEARTBEAT_BASE + fr.NODE_MAX:
            self.heartbeats.add(msg.arbitration_id - fr.HEARTBEAT_BASE)
        return True

    def done(self) -> bool:
        return all(c >= self.steps for c in self.counts.values())

    def until(self, cond, deadline: float) -> bool:
        while not cond():
            if time.monotonic() > deadline:
                return False
            self.poll(0.05)
        return True

    def drain(self, quiet_s: float = 0.2) -> None:
        """Take what is still queued: until no frame has come for ``quiet_s``."""
        while self.poll(quiet_s):
            pass

    def finish(self) -> "Recorder":
        """Decode the frames kept (see the class text); returns self."""
        last: dict = {}
        for msg in self.frames:
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                continue
            try:
                frame = fr.decode(msg.arbitration_id, bytes(msg.data))
            except FrameError:
                continue
            if isinstance(frame, fr.Sync):
                self.sync_t.setdefault(_extend(last, "sync", frame.sample), msg.timestamp)
            elif isinstance(frame, fr.Adc) and frame.node in self.adc:
                self.adc[frame.node].setdefault(_extend(last, ("adc", frame.node), frame.sample), frame.value)
            elif isinstance(frame, fr.Dac) and frame.node in self.dac:
                l = _extend(last, ("dac", frame.node), frame.sample)
                if l not in self.dac[frame.node]:
                    self.dac[frame.node][l] = (frame.value, bool(frame.held or frame.safe))
                    self.dac_version[frame.node][l] = frame.version
                    self.dac_t[frame.node][l] = msg.timestamp
        self.frames = []
        return self


def _extend(last: dict, key, s16: int) -> int:
    """The absolute sample of a 16-bit number, forward from the last one of ``key`` (a repeat maps back)."""
    prev = last.get(key, -1)
    l = fr.extend_sample(prev, s16)
    if prev >= 0 and l - prev > fr.SAMPLE_WINDOW:
        return l - 0x10000
    last[key] = l
    return l


@dataclass
class RigRun:
    """What one run left: the recorder, each unit's fault counters, the plant node's counters, how it ran."""

    recorder: Recorder
    faults: dict = field(default_factory=dict)
    plant_stats: dict = field(default_factory=dict)
    hot_path: dict = field(default_factory=dict)


def _collections() -> int:
    return sum(s["collections"] for s in gc.get_stats())


@contextlib.contextmanager
def quiet_gc(counts: dict | None = None):
    """Collect, freeze what survives start-up, and pause the cycle collector for the block.

    Reference counting still frees the loops' garbage (frames, tuples: no cycles); the collector
    runs again, as it was, after the block. ``counts["gc_collections"]``: the collections made
    during the block (0 unless some code called ``gc.collect()``).
    """
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    before = _collections()
    try:
        yield
    finally:
        if counts is not None:
            counts["gc_collections"] = _collections() - before
        if was:
            gc.enable()
        gc.unfreeze()


def realtime_policy(priority, pid: int = 0) -> str:
    """Give thread ``pid`` (0: the calling one; a child's pid: its main thread, which runs its loop)
    SCHED_FIFO ``priority`` if asked and allowed; returns what it runs under."""
    if not priority:
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, OSError, ValueError) as exc:
        return f"SCHED_OTHER (SCHED_FIFO {priority} refused: {getattr(exc, 'strerror', None) or exc})"
    return f"SCHED_FIFO {int(priority)}"


def _thread(target, policy: list, priority, *args, **kw) -> threading.Thread:
    def body():
        policy.append(realtime_policy(priority))
        target(*args, **kw)
    return threading.Thread(target=body, daemon=True)


def python_units(stack, gainsets: dict, cfg: RigConfig, stop, policy) -> tuple[list, callable]:
    """The units of :func:`run_inprocess`: a :class:`Unit` per node (and its Zenoh link) on a thread each.

    Returns (threads not started, a callable giving ``{node: fault counters}`` after the run).
    """
    units = {n: Unit(gs, n, setpoint=cfg.setpoint) for n, gs in gainsets.items()}
    if cfg.zenoh is not None:
        key = read_key_file(cfg.key_file) if cfg.key_file else None
        for u in units.values():
            stack.enter_context(open_link(u, config_path=cfg.zenoh[0], port=cfg.zenoh[1], key=key))
    if cfg.dispatcher:                        # one thread serves every unit: fewer lock hand-offs per sample
        threads = [_thread(serve_units, policy, cfg.rt_priority, stack.enter_context(open_bus(*cfg.bus)),
                           list(units.values()), stop=stop, max_samples=cfg.steps)]
    else:
        threads = [_thread(run_unit, policy, cfg.rt_priority, stack.enter_context(open_bus(*cfg.bus)), u,
                           stop=stop, max_samples=cfg.steps) for u in units.values()]
    return threads, lambda: {n: dict(u.faults) for n, u in units.items()}


def run_inprocess(gainsets: dict, plants: dict, cfg: RigConfig, *, before_plant=None, progress=None,
                  units=python_units) -> RigRun:
    """Threads: one unit per node of ``gainsets``, one plant node serving ``plants``, and the recorder.

    ``units`` starts the units (:func:`python_units`; the firmware's: :mod:`supervisor.firmware_rig`).
    ``before_plant()`` runs once the units are up and before the first SYNC (live changes are
    staged there); then the heap is frozen (``gc.freeze``) and the cycle collector paused until
    the loops end (:func:`quiet_gc`): the frames the recorder keeps would otherwise make each
    full collection longer as the run goes on, a pause in every thread of this process.
    """
    stop, policy, hot = threading.Event(), [], {}
    with contextlib.ExitStack() as stack:
        if cfg.rt_priority:                       # the recorder (this thread) too, back to its policy after
            stack.callback(os.sched_setscheduler, 0, os.sched_getscheduler(0), os.sched_getparam(0))
            policy.append(realtime_policy(cfg.rt_priority))
        rec = Recorder.open(stack, cfg.bus, list(gainsets), cfg.steps, cfg.log, progress)
        threads, faults = units(stack, gainsets, cfg, stop, policy)
        pnode = PlantNode(stack.enter_context(open_bus(*cfg.bus)), plants)
        drive = (lambda: pnode.realtime(cfg.steps, cfg.period_s, stop=stop, slip=cfg.slip)) if cfg.period_s else \
            (lambda: pnode.lockstep(cfg.steps, stop=stop))
        threads.append(_thread(drive, policy, cfg.rt_priority))
        try:
            for t in threads[:-1]:
                t.start()
            if before_plant is not None:
                before_plant()
            stack.enter_context(quiet_gc(hot))
            threads[-1].start()
            rec.until(lambda: rec.done() or not threads[-1].is_alive(), time.monotonic() + cfg.deadline_s)
            threads[-1].join(cfg.deadline_s)
            rec.drain()
        finally:
            stop.set()
            for t in threads:
                if t.ident is not None:           # a failure before the plant started leaves it unstarted
                    t.join(STOP_TIMEOUT_S)
    hot.update(threads=len(threads), gc_frozen=True, policy=sorted(set(policy)), dispatcher=cfg.dispatcher)
    return RigRun(rec, faults(), pnode.stats, hot)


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


stop_child = _stop      # public: supervisor.tune_procs stops its children with it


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
             "--nodes", ",".join(map(str, paths)), "--steps", str(cfg.steps), *bus,
             *(["--model", str(cfg.plant)] if cfg.plant else [])]
    return units, plant + (["--period", repr(cfg.period_s)] if cfg.period_s else [])


def run_processes(paths: dict, cfg: RigConfig, *, before_plant=None, progress=None) -> RigRun:
    """A local-unit process per node of ``paths`` (node -> gain-set file) and one plant-sim; this process records."""
    unit_cmds, plant_cmd = _commands(paths, cfg)
    procs, grace_s, policy, hot = {}, 0.0, [], {}
    with contextlib.ExitStack() as stack:
        rec = Recorder.open(stack, cfg.bus, list(paths), cfg.steps, cfg.log, progress)
        try:
            for n, cmd in unit_cmds.items():
                procs[n] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            rec.until(lambda: rec.heartbeats >= set(paths) or any(procs[n].poll() is not None for n in paths),
                      time.monotonic() + START_TIMEOUT_S * max(1.0, len(paths) / 4))
            for n in paths:
                if n not in rec.heartbeats or procs[n].poll() is not None:
                    raise RuntimeError(f"local-unit did not start (node {n}): {_stop(procs.pop(n))[1].strip()[-300:]}")
            if before_plant is not None:
                before_plant()
            procs["plant"] = subprocess.Popen(plant_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            policy = sorted({realtime_policy(cfg.rt_priority, p.pid) for p in procs.values()})
            stack.enter_context(quiet_gc(hot))            # the recorder's own pauses
            rec.until(lambda: rec.done() or procs["plant"].poll() is not None, time.monotonic() + cfg.deadline_s)
            rec.until(rec.done, time.monotonic() + 1.0)   # frames still queued after the plant ended
            rec.drain()
            grace_s = STOP_TIMEOUT_S                       # all end by themselves after --steps samples
        finally:
            outs = {name: _stop(p, grace_s) for name, p in procs.items()}
    for name, (_, err) in outs.items():
        if procs[name].returncode not in (0, -15):
            who = "plant-sim" if name == "plant" else f"local-unit node {name}"
            print(f"rig: {who} exited {procs[name].returncode}: {err.strip()[-300:]}", file=sys.stderr)
    faults = {n: _last_json(outs.get(n, ("", ""))[0], "local_unit").get("faults", {}) for n in paths}
    hot.update(processes=len(procs), gc_frozen=True, policy=policy)
    return RigRun(rec, faults, _last_json(outs.get("plant", ("", ""))[0], "plant_sim").get("stats", {}), hot)

