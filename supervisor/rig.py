"""The test rig: a plant I/O node, the unit(s) and a recorder on one CAN bus, checked against the model.

:func:`run` takes a design (:class:`supervisor.pipeline.Result`) and a :class:`RigConfig`,
and runs ``loops`` loops of it (nodes ``node .. node + loops - 1``, one plant I/O node serving
them all). On SocketCAN ``plant-sim`` and each ``local-unit`` run as separate OS processes
(``sys.executable -m ...``, :func:`run_processes`) while this process records every frame;
in-process buses (python-can's ``virtual``, the project's ``vbus``; or when asked) run them as
threads of one process (:func:`run_inprocess`). Every loop's DAC counts and versions on the bus
are compared with its own :func:`supervisor.intsim.simulate_integer` under the schedule that
actually ran (:mod:`supervisor.rig_check`): the changes the rig staged over Zenoh for exact
samples (:class:`supervisor.live.LiveSchedule`) and any another supervisor made meanwhile, as
the units acked them (:class:`supervisor.live.ChangeLog`). Timing comes from the bus
timestamps, the bus load from :mod:`supervisor.busload`. ``supervisor bench`` and
``supervisor demo`` are its command lines.
"""
from __future__ import annotations

import contextlib
import csv
import math
import os
import tempfile
import uuid
from dataclasses import dataclass, replace

from contract import gainset as gsmod
from fieldbus import keyfile
from fieldbus.can_bus import resolve_bus_config
from fieldbus.zenoh_session import open_session
from plant_sim.plant import LinearPlant, PlantIO

from . import busload, firmware_rig
from .model_file import describe_toml, load_toml
from .live import ChangeLog, LiveSchedule
from .rig_check import compare, loop_samples_per_s, simulate, step_metrics, timing
from .rig_nodes import Recorder, RigRun, run_inprocess, run_processes
from .rollout import retarget

__all__ = ["IN_PROCESS_BUSES", "NO_VCAN", "VIRTUAL_IN_PROCESS", "Recorder", "RigConfig", "RigRun", "bus_load",
           "bus_note", "check_pushes", "check_setpoints", "choose_bus", "compare", "nodes_of", "retarget", "run", "run_inprocess",
           "run_processes", "step_metrics", "write_trace"]

IN_PROCESS_BUSES = ("vbus", "virtual")
NO_VCAN = ("no SocketCAN vcan0: running plant, unit(s) and recorder in one process over the project's in-process "
           "bus (vbus: frames routed by id)")
VIRTUAL_IN_PROCESS = "python-can's virtual bus is in-process only: running plant, unit(s) and recorder in one process"


def choose_bus(interface, channel) -> tuple[str, str]:
    """(interface, channel): as given; else socketcan vcan0 if it exists; else a fresh vbus channel."""
    if interface is None:
        interface = "socketcan" if channel or os.path.exists("/sys/class/net/vcan0") else "vbus"
    if channel is None:
        channel = "vcan0" if interface == "socketcan" else f"rig-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    return interface, channel


def bus_note(cfg: "RigConfig", chosen: bool) -> str:
    """How the rig will run on ``cfg.bus``; ``chosen``: the interface was picked by :func:`choose_bus`."""
    if cfg.bus[0] in IN_PROCESS_BUSES:
        return NO_VCAN if chosen else (VIRTUAL_IN_PROCESS if cfg.bus[0] == "virtual" else
                                       "the project's vbus is in-process only: one process")
    return "plant, unit(s) and recorder in one process" if cfg.in_process else \
        "plant-sim and local-unit as separate processes"


def _seconds(name: str, v, zero_is_none: bool = False):
    """``v`` as seconds > 0 (None stays None; 0 too if ``zero_is_none``), else ValueError naming ``name``."""
    if v is None or (zero_is_none and v == 0):
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"rig: {name}: expected seconds > 0, found {v!r}")
    return float(v)


@dataclass(frozen=True)
class RigConfig:
    """How to run the rig (plain values).

    Parameters
    ----------
    steps : int
        Samples to run (>= 1).
    bus : (str, str)
        python-can (interface, channel), e.g. from :func:`choose_bus`.
    setpoint : float
        The set-point from sample 0.
    inprocess : bool
        Threads of this process even on SocketCAN (``vbus`` and ``virtual`` always run in process).
    period_s : float or None
        Real time, one SYNC every ``period_s``; None (or 0): lockstep.
    log : str or None
        A ``can.Logger`` file for every frame on the bus.
    timeout_s : float or None
        Give up after this long (None: from ``steps`` and ``period_s``).
    workdir : str or None
        Where the gain-set file for the child processes goes (a temporary directory inside it).
    zenoh : (str or None, int or None) or None
        (config path, port) of every unit's Zenoh link, e.g. (None, None) for the default
        arrangement; None (the default): the units run without it.
    pushes : tuple of (int, dict)
        (sample, gain-set document): staged over Zenoh so that sample is the first computed with it.
    setpoints : tuple of (int, float)
        (sample, y0): the set-point from that sample on, over Zenoh.
    key_file : str or None
        The units' HMAC key, which also signs ``pushes``; None: the default key file
        (:func:`fieldbus.keyfile.ensure_default_key` makes it if there is none).
    loops : int
        Loops on the bus (1..127): nodes ``node .. node + loops - 1`` of the design's node.
    response_deadline_s : float or None
        A DAC later than this after its SYNC is a deadline miss (besides one after the next SYNC).
    bitrate : int
        Bus bit rate for the load figure (:mod:`supervisor.busload`).
    rt_priority : int or None
        SCHED_FIFO priority (1..99) for the loop threads or processes, where the OS allows it.
    firmware : str or None
        An M0 image (``unit.elf``) to run as the unit, in QEMU (:mod:`supervisor.firmware_rig`):
        one loop, in process; the report gains ``firmware`` (:func:`~supervisor.firmware_rig.footprint`).
    plant : str or None
        A model file (``supervisor.model_file.load_toml``, any dead time) the plant node simulates
        instead of the design's model: a model-mismatch bench. Its dt must be the design's. The
        exactness check simulates the design on this plant.
    slip : bool
        Real time: after a stall the plant node moves its SYNC grid instead of sending the SYNCs
        it owes back to back (:meth:`plant_sim.node.PlantNode.realtime`; in-process runs).
    dispatcher : bool
        In-process runs: one thread serves every unit (:func:`local_unit.node.serve`) instead of
        one thread per unit (fewer hand-offs of the interpreter lock per sample).
    """

    steps: int
    bus: tuple
    setpoint: float = 1.0
    inprocess: bool = False
    period_s: float | None = None
    log: str | None = None
    timeout_s: float | None = None
    workdir: str | None = None
    zenoh: tuple | None = None
    pushes: tuple = ()
    setpoints: tuple = ()
    key_file: str | None = None
    loops: int = 1
    response_deadline_s: float | None = None
    bitrate: int = busload.DEFAULT_BITRATE
    rt_priority: int | None = None
    firmware: str | None = None
    plant: str | None = None
    slip: bool = False
    dispatcher: bool = False

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"rig: steps: expected an integer >= 1, found {self.steps!r}")
        if isinstance(self.loops, bool) or not isinstance(self.loops, int) or not 1 <= self.loops <= 127:
            raise ValueError(f"rig: loops: expected an integer 1..127, found {self.loops!r}")
        if self.rt_priority is not None and not (isinstance(self.rt_priority, int) and 1 <= self.rt_priority <= 99):
            raise ValueError(f"rig: real-time priority: expected an integer 1..99, found {self.rt_priority!r}")
        object.__setattr__(self, "period_s", _seconds("period", self.period_s, zero_is_none=True))
        object.__setattr__(self, "timeout_s", _seconds("timeout", self.timeout_s))
        object.__setattr__(self, "response_deadline_s", _seconds("deadline", self.response_deadline_s))
        if self.firmware is not None and self.loops != 1:
            raise ValueError(f"rig: --firmware runs one unit in QEMU: expected --loops 1, found {self.loops}")
        if (self.pushes or self.setpoints) and self.zenoh is None:
            raise ValueError("rig: live changes (pushes, set-points) need the Zenoh link (drop --no-zenoh)")
        object.__setattr__(self, "bus", tuple(self.bus))
        object.__setattr__(self, "pushes", tuple(tuple(p) for p in self.pushes))
        object.__setattr__(self, "setpoints", tuple(tuple(s) for s in self.setpoints))

    @property
    def in_process(self) -> bool:
        return self.inprocess or self.bus[0] in IN_PROCESS_BUSES or self.firmware is not None

    @property
    def deadline_s(self) -> float:
        return self.timeout_s or max(60.0, 5.0 * self.steps * (self.period_s or 0.05))


def check_pushes(gs, pushes) -> list:
    """Parse the pushed documents against the running set: [(sample, GainSet)] or a GainSetError."""
    out, version = [], gs.version
    for l, doc in sorted(pushes, key=lambda p: p[0]):
        new = gsmod.parse(doc, node=gs.node, active_version=version)
        out.append((l, new))
        version = new.version
    return out


def nodes_of(res, cfg: RigConfig) -> list:
    """The rig's nodes: the design's node and the ``cfg.loops - 1`` after it."""
    first = res.gainset.node
    if first + cfg.loops - 1 > 127:
        raise ValueError(f"rig: loops: {cfg.loops} loops from node {first}: expected node ids up to 127, "
                         f"found {first + cfg.loops - 1}")
    return list(range(first, first + cfg.loops))


def check_setpoints(res, cfg: RigConfig) -> None:
    """Every set-point of the run inside the ADC span (what a unit accepts), else ValueError naming it."""
    lo, hi = res.adc.lo, res.adc.hi
    for l, y0 in [(0, cfg.setpoint), *cfg.setpoints]:
        if not (isinstance(y0, (int, float)) and math.isfinite(y0) and lo <= y0 <= hi):
            raise ValueError(f"rig: set-point for sample {l}: expected a value in the ADC span [{lo:g}, {hi:g}], "
                             f"found {y0!r}")


def bus_load(res, cfg: RigConfig) -> busload.BusLoad:
    """The worst-case load of ``cfg.loops`` loops at the run's period (lockstep: the model's dt)."""
    return busload.bus_load(cfg.loops, cfg.period_s or float(res.model.dt_s), cfg.bitrate)


def plant_for(res, cfg: RigConfig):
    """(the Result with ``plant`` = the plant run and checked, the report's ``plant`` description).

    ``cfg.plant``: that file's model (a dead time of any length), refused unless its dt is the
    design's; else the design's own model.
    """
    if cfg.plant is None:
        return res, {"path": None, "kind": "design model", "name": res.plant.name,
                     "params": res.plant.as_dict()}
    plant = load_toml(cfg.plant, any_delay=True)
    if not math.isclose(plant.dt_s, res.model.dt_s, rel_tol=1e-9):
        raise ValueError(f"rig: plant {cfg.plant}: expected the design's dt = {res.model.dt_s:g} s, "
                         f"found dt = {plant.dt_s:g} s")
    return replace(res, plant=plant), describe_toml(cfg.plant)


def _run_loops(stack, docs: dict, res, cfg: RigConfig, before, progress) -> RigRun:
    """Every loop of ``docs`` (node -> gain-set document) on the bus, in process or as processes."""
    if cfg.in_process:
        plants = {n: PlantIO(LinearPlant(res.plant.A, res.plant.B, res.plant.C), res.adc, res.dac) for n in docs}
        extra = {"units": firmware_rig.units} if cfg.firmware is not None else {}
        return run_inprocess({n: gsmod.parse(d) for n, d in docs.items()}, plants, cfg, before_plant=before,
                             progress=progress, **extra)
    tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="rig-", dir=cfg.workdir))
    paths = {}
    for n, doc in docs.items():
        paths[n] = os.path.join(tmp, f"gainset-{n}.json")
        with open(paths[n], "w") as fh:
            fh.write(gsmod.dumps(doc))
    return run_processes(paths, cfg, before_plant=before, progress=progress)


def _observed(log, node: int, cfg: RigConfig) -> tuple[list, list, str | None]:
    """(set-point schedule, [(sample, GainSet)], what could not be known) as ``node`` acked them."""
    schedule = [(0, float(cfg.setpoint))]
    if log is None:
        return schedule, [], None
    sets, setpoints = log.applied(node)
    switches, problem = [], None
    for l, version, doc in sets:
        if doc is None:
            problem = problem or (f"node {node}: gain set v{version} applied at sample {l} by another supervisor "
                                  "could not be fetched from the unit's state query")
        else:
            switches.append((l, gsmod.parse(doc)))
    return schedule + [(int(l), float(y0)) for l, y0 in setpoints], switches, problem


def _sim_key(gs, schedule, switches) -> tuple:
    def body(g):
        return gsmod.canonical({k: v for k, v in g.doc.items() if k not in ("node", "checksum", "signature")})
    return body(gs), tuple(schedule), tuple((l, body(g)) for l, g in switches)


def _check_loops(rec, sets: dict, res, cfg: RigConfig, log) -> dict:
    """Each node's :func:`compare` under the schedule it acked (loops alike are simulated once)."""
    out, sims = {}, {}
    dt = float(res.model.dt_s)
    for n, gs in sets.items():
        schedule, switches, problem = _observed(log, n, cfg)
        key = _sim_key(gs, schedule, switches)
        if key not in sims:
            sims[key] = simulate(gs, res.plant, res.adc, res.dac, cfg.steps, schedule, switches)
        c = compare(rec, n, gs, res.plant, res.adc, res.dac, cfg.steps, schedule, switches, sims[key])
        if problem:
            c.update(exact=False, first_difference=problem)
        full = None not in c["y"] and None not in c["u"]
        c["metrics"] = step_metrics(c["y0"], c["y"], c["u"], dt) if full else {}
        out[n] = c
    return out


def _stage_all(lives):
    for live in lives:
        live.stage()


def run(res, cfg: RigConfig, *, progress=None) -> dict:
    """Run the rig for a design ``res`` (:class:`supervisor.pipeline.Result`); returns the JSON-able report.

    ``progress(done, total)`` is called as DAC frames come in (e.g. a progress bar).
    """
    res, plant = plant_for(res, cfg)  # a plant file refused makes no key either
    key = None
    if cfg.firmware is not None:
        firmware_rig.check_elf(cfg.firmware)
    if cfg.zenoh is not None:         # the units' key (made if none exists) signs every push
        resolve_bus_config(*cfg.bus)  # a bus refused outright makes no key
        cfg = replace(cfg, key_file=cfg.key_file or str(keyfile.ensure_default_key()))
        key = keyfile.read_key_file(cfg.key_file)
    nodes = nodes_of(res, cfg)
    check_setpoints(res, cfg)
    docs = {n: retarget(res.doc, n) for n in nodes}
    sets = {n: gsmod.parse(d) for n, d in docs.items()}
    pushes = {n: [(l, gsmod.seal(retarget(d, n, key), key)) for l, d in cfg.pushes] for n in nodes}
    for n in nodes:
        check_pushes(sets[n], pushes[n])          # a set the unit would refuse: refused before the run
    load = bus_load(res, cfg)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(open_session(*cfg.zenoh)) if cfg.zenoh is not None else None
        log = stack.enter_context(ChangeLog(session, nodes)) if session is not None else None
        lives = [stack.enter_context(LiveSchedule(n, pushes[n], cfg.setpoints, session, log, key=key)) for n in nodes
                 if cfg.pushes or cfg.setpoints]
        got = _run_loops(stack, docs, res, cfg, (lambda: _stage_all(lives)) if lives else None, progress)
        own = [c for live in lives for c in live.results()]
        if log is not None:
            log.close()
    loops = _check_loops(got.recorder.finish(), sets, res, cfg, log)
    return _report(res, cfg, nodes, got, loops, own, log, load, plant)


def _report(res, cfg, nodes, got: RigRun, loops: dict, own: list, log, load, plant: dict) -> dict:
    first = loops[nodes[0]]
    external = [c for n in nodes for c in log.external(n)] if log is not None else []
    out = {"bus": {"interface": cfg.bus[0], "channel": cfg.bus[1]},
           "processes": 1 if cfg.in_process else len(nodes) + 2, "node": nodes[0], "steps": cfg.steps,
           "mode": "realtime" if cfg.period_s else "lockstep", "period_s": cfg.period_s,
           "changes": own + sorted(external, key=lambda c: (c["sample"] or 0, c["node"]))}
    out.update({k: v for k, v in first.items() if k != "metrics"})
    refused = [c for c in own if not (c["ok"] and c["applied_at"] == c["sample"])]
    diffs = [c["max_du_counts"] for c in loops.values() if c["max_du_counts"] is not None]
    out["exact"] = all(c["exact"] for c in loops.values()) and not refused
    out["max_du_counts"] = max(diffs) if len(diffs) == len(loops) else None
    out["first_difference"] = next((c["first_difference"] for c in loops.values() if c["first_difference"]), None) \
        or (f"node {refused[0]['node']}: {refused[0]['kind']} for sample {refused[0]['sample']} "
            f"applied at {refused[0]['applied_at']} ({refused[0]['reason']})" if refused else None)
    out["metrics"] = first["metrics"]
    out["faults"] = got.faults.get(nodes[0], {})
    out["plant"] = {**got.plant_stats, **plant}       # the node's counters, and which plant it simulated
    out["loops"] = [{"node": n, "exact": c["exact"], "max_du_counts": c["max_du_counts"], "metrics": c["metrics"],
                     "faults": got.faults.get(n, {}), "samples_recorded": c["samples_recorded"],
                     "first_difference": c["first_difference"]} for n, c in loops.items()]
    rec = got.recorder
    out["aggregate"] = {"loops": len(nodes), "loop_samples_per_s": loop_samples_per_s(rec, nodes, cfg.steps)}
    out["timing"] = dict(timing(rec, nodes, cfg.steps, cfg.period_s, cfg.response_deadline_s), **got.hot_path)
    out["bus_load"] = load.as_dict()
    if cfg.firmware is not None:
        out["firmware"] = firmware_rig.footprint(cfg.firmware)
    return out

def write_trace(path, report: dict) -> None:
    """The report's trace as CSV: sample, y0, y, u, faults (cumulative faulty samples)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sample", "y0", "y", "u", "faults"])
        for l, row in enumerate(zip(report["y0"], report["y"], report["u"], report["faulty_samples"])):
            w.writerow([l, *row])
