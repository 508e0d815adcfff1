"""The test rig: a plant I/O node, the unit(s) and a recorder on one CAN bus, checked against the model.

:func:`run` takes a design (:class:`supervisor.pipeline.Result`) and a :class:`RigConfig`.
On SocketCAN ``plant-sim`` and ``local-unit`` run as separate OS processes
(``sys.executable -m ...``, :func:`run_processes`) while this process records every
ADC/DAC frame; python-can's ``virtual`` bus is in-process only, so on it (or when asked)
the three run as threads of one process (:func:`run_inprocess`). The DAC counts on the
bus are compared with :func:`supervisor.intsim.simulate_integer` (:func:`compare`):
``exact`` and ``max_du_counts``. Gain sets and set-points can be staged over Zenoh for
exact samples (:class:`supervisor.live.LiveSchedule`). ``supervisor bench`` and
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

import numpy as np

from contract import gainset as gsmod
from fieldbus import keyfile
from fieldbus.can_bus import resolve_bus_config
from plant_sim.plant import LinearPlant, PlantIO

from .intsim import simulate_integer
from .live import LiveSchedule
from .rig_nodes import Recorder, RigRun, run_inprocess, run_processes
from .simulate import metrics

__all__ = ["NO_VCAN", "VIRTUAL_IN_PROCESS", "Recorder", "RigConfig", "RigRun", "bus_note", "check_pushes",
           "choose_bus", "compare", "run", "run_inprocess", "run_processes", "step_metrics", "write_trace"]

NO_VCAN = "no SocketCAN vcan0: running plant, unit and recorder in one process over python-can's virtual bus"
VIRTUAL_IN_PROCESS = "python-can's virtual bus is in-process only: running plant, unit and recorder in one process"


def choose_bus(interface, channel) -> tuple[str, str]:
    """(interface, channel): as given; else socketcan vcan0 if it exists; else a fresh virtual channel."""
    if interface is None:
        interface = "socketcan" if channel or os.path.exists("/sys/class/net/vcan0") else "virtual"
    if channel is None:
        channel = "vcan0" if interface == "socketcan" else f"rig-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    return interface, channel


def bus_note(cfg: "RigConfig", chosen: bool) -> str:
    """How the rig will run on ``cfg.bus``; ``chosen``: the interface was picked by :func:`choose_bus`."""
    if cfg.bus[0] == "virtual":
        return NO_VCAN if chosen else VIRTUAL_IN_PROCESS
    return "plant, unit and recorder in one process" if cfg.in_process else \
        "plant-sim and local-unit as separate processes"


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
        Threads of this process even on SocketCAN (``virtual`` always runs in process).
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

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"rig: steps: expected an integer >= 1, found {self.steps!r}")
        if (self.pushes or self.setpoints) and self.zenoh is None:
            raise ValueError("rig: live changes (pushes, set-points) need the Zenoh link (drop --no-zenoh)")
        object.__setattr__(self, "bus", tuple(self.bus))
        object.__setattr__(self, "pushes", tuple(tuple(p) for p in self.pushes))
        object.__setattr__(self, "setpoints", tuple(tuple(s) for s in self.setpoints))

    @property
    def in_process(self) -> bool:
        return self.inprocess or self.bus[0] == "virtual"

    @property
    def deadline_s(self) -> float:
        return self.timeout_s or max(60.0, 5.0 * self.steps * (self.period_s or 0.05))


def _finite(d: dict) -> dict:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in d.items()}


def step_metrics(y0, y, u, dt_s: float) -> dict:
    """Step-response metrics of the bus trace (supervisor.simulate.metrics)."""
    u = np.asarray(u, float)
    res = {"y0": np.asarray(y0, float), "y": np.asarray(y, float), "du": np.diff(u, prepend=0.0),
           "t_s": np.arange(len(u)) * dt_s}
    return _finite({k: int(v) if isinstance(v, (int, np.integer)) else float(v)
                    for k, v in metrics(res, dt_s=dt_s).items()})


def compare(rec: Recorder, node: int, gs, plant, adc, dac, steps: int, setpoint, switches=()) -> dict:
    """The node's trace in engineering units and its agreement with simulate_integer.

    ``setpoint`` a number or a schedule [(sample, y0)]; ``switches`` [(sample, GainSet)].
    """
    sim = simulate_integer(gs, plant.A, plant.B, plant.C, adc, dac, steps, setpoint=setpoint, switches=switches)
    got = [rec.dac[node].get(l & 0xFFFF) for l in range(steps)]
    ys = [rec.adc[node].get(l & 0xFFFF) for l in range(steps)]
    diffs = [abs(g[0] - int(s)) for g, s in zip(got, sim["dac"]) if g is not None]
    complete = all(g is not None for g in got) and all(v is not None for v in ys)
    faulty = np.cumsum([bool(g and g[1]) for g in got]).tolist()
    return {"y0": [float(v) for v in sim["y0"]], "version": [int(v) for v in sim["version"]],
            "y": [adc.to_value(v) if v is not None else None for v in ys],
            "u": [dac.to_value(g[0]) if g is not None else None for g in got],
            "faulty_samples": faulty, "samples_recorded": sum(g is not None for g in got),
            "exact": bool(complete and diffs and max(diffs) == 0),
            "max_du_counts": max(diffs) if diffs else None}


def check_pushes(gs, pushes) -> list:
    """Parse the pushed documents against the running set: [(sample, GainSet)] or a GainSetError."""
    out, version = [], gs.version
    for l, doc in sorted(pushes, key=lambda p: p[0]):
        new = gsmod.parse(doc, node=gs.node, active_version=version)
        out.append((l, new))
        version = new.version
    return out


def _run_loop(stack, res, cfg: RigConfig, before, progress) -> RigRun:
    """One loop (the design ``res``) on the bus, in process or as processes."""
    gs, node = res.gainset, res.gainset.node
    if cfg.in_process:
        plant = PlantIO(LinearPlant(res.plant.A, res.plant.B, res.plant.C), res.adc, res.dac)
        return run_inprocess({node: gs}, {node: plant}, cfg, before_plant=before, progress=progress)
    tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="rig-", dir=cfg.workdir))
    path = os.path.join(tmp, f"gainset-{node}.json")
    with open(path, "w") as fh:
        fh.write(gsmod.dumps(res.doc))
    return run_processes({node: path}, cfg, before_plant=before, progress=progress)


def run(res, cfg: RigConfig, *, progress=None) -> dict:
    """Run the rig for a design ``res`` (:class:`supervisor.pipeline.Result`); returns the JSON-able report.

    ``progress(done, total)`` is called as DAC frames come in (e.g. a progress bar).
    """
    gs, node = res.gainset, res.gainset.node
    if cfg.zenoh is not None:         # the units' key (made if none exists) signs every push
        resolve_bus_config(*cfg.bus)  # a bus refused outright makes no key
        cfg = replace(cfg, key_file=cfg.key_file or str(keyfile.ensure_default_key()))
        key = keyfile.read_key_file(cfg.key_file)
        cfg = replace(cfg, pushes=tuple((l, gsmod.seal(doc, key)) for l, doc in cfg.pushes))
    switches = check_pushes(gs, cfg.pushes)
    live = LiveSchedule(node, cfg.pushes, cfg.setpoints, cfg.zenoh) if (cfg.pushes or cfg.setpoints) else None
    with contextlib.ExitStack() as stack:
        before = stack.enter_context(live).stage if live is not None else None
        got = _run_loop(stack, res, cfg, before, progress)
        changes = live.results() if live is not None else []
    out = {"bus": {"interface": cfg.bus[0], "channel": cfg.bus[1]}, "processes": 1 if cfg.in_process else 3,
           "node": node, "steps": cfg.steps, "mode": "realtime" if cfg.period_s else "lockstep",
           "period_s": cfg.period_s, "changes": changes}
    schedule = [(0, cfg.setpoint)] + [(int(l), float(y)) for l, y in cfg.setpoints]
    out.update(compare(got.recorder, node, gs, res.plant, res.adc, res.dac, cfg.steps, schedule, switches))
    out["exact"] = out["exact"] and all(c["ok"] and c["applied_at"] == c["sample"] for c in changes)
    full = None not in out["y"] and None not in out["u"]
    out["metrics"] = step_metrics(out["y0"], out["y"], out["u"], float(res.model.dt_s)) if full else {}
    out["faults"] = got.faults.get(node, {})
    out["plant"] = got.plant_stats
    return out


def write_trace(path, report: dict) -> None:
    """The report's trace as CSV: sample, y0, y, u, faults (cumulative faulty samples)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sample", "y0", "y", "u", "faults"])
        for l, row in enumerate(zip(report["y0"], report["y"], report["u"], report["faulty_samples"])):
            w.writerow([l, *row])
