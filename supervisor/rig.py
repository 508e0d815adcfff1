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
from dataclasses import replace

from contract import gainset as gsmod
from fieldbus import keyfile
from fieldbus.can_bus import resolve_bus_config
from fieldbus.zenoh_session import open_session
from plant_sim.plant import LinearPlant, PlantIO

from . import busload, firmware_rig
from .model_file import describe_toml, load_toml
from .live import ChangeLog, LiveSchedule
from .rig_check import compare, loop_samples_per_s, simulate, step_metrics, timing
from .rig_config import IN_PROCESS_BUSES, NO_VCAN, VIRTUAL_IN_PROCESS, RigConfig, bus_note, choose_bus
from .rig_nodes import Recorder, RigRun, run_inprocess, run_processes
from .rollout import retarget

__all__ = ["IN_PROCESS_BUSES", "NO_VCAN", "VIRTUAL_IN_PROCESS", "Recorder", "RigConfig", "RigRun", "bus_load",
           "bus_note", "check_pushes", "check_setpoints", "choose_bus", "compare", "nodes_of", "retarget", "run", "run_inprocess",
           "run_processes", "step_metrics", "write_trace"]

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
