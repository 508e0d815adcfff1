"""What the rig's bus said, checked: each loop's trace against its integer simulation, and the timing.

Pure functions of a finished :class:`supervisor.rig_nodes.Recorder` (decoded frames by
absolute sample, bus timestamps) and of the schedule that actually ran: the gain sets and
set-points the unit acked, at the samples it applied them (:class:`supervisor.live.ChangeLog`).

- :func:`compare`: the loop's DAC counts against :func:`supervisor.intsim.simulate_integer`
  with those switches, and the version each DAC frame carried (16 bits on the wire, widened
  to the full version by the acked schedule, :func:`widen`) against the simulation's;
  ``first_difference`` says where they part.
- :func:`step_metrics`: the step-response metrics of a trace recorded from the bus;
- :func:`timing`: ``sync_period_s``, ``response_s`` (SYNC(l) to that loop's DAC(l)) and
  ``deadline_misses`` (a DAC after SYNC(l+1), after ``deadline_s``, or never).
"""
from __future__ import annotations

import math

import numpy as np

from plant_sim.plant import schedule_at, step_schedule

from .intsim import simulate_integer
from .simulate import metrics


def widen(v16: int, l: int, timeline) -> int | None:
    """The full version whose low 16 bits are ``v16`` at sample ``l``, given [(from sample, version)].

    The version in force at ``l`` by the timeline if it matches; else the latest matching one
    applied by then; else any matching one; None when none matches.
    """
    if v16 is None:
        return None
    matching = [(at, v) for at, v in timeline if v & 0xFFFF == v16]
    in_force = [v for at, v in sorted(timeline) if at <= l][-1:] or [None]
    if in_force[0] is not None and in_force[0] & 0xFFFF == v16:
        return in_force[0]
    before = [v for at, v in sorted(matching) if at <= l]
    return before[-1] if before else (matching[0][1] if matching else None)


def simulate(gs, plant, adc, dac, steps: int, setpoint, switches=()) -> dict:
    """The integer simulation of one loop (:func:`supervisor.intsim.simulate_integer`)."""
    return simulate_integer(gs, plant.A, plant.B, plant.C, adc, dac, steps, setpoint=setpoint, switches=switches)


def _first_difference(node, got, sim_dac, versions, sim_versions) -> str | None:
    for l, (g, s, v, sv) in enumerate(zip(got, sim_dac, versions, sim_versions)):
        if g is None:
            return f"node {node} sample {l}: no DAC frame on the bus"
        if g[0] != int(s):
            return f"node {node} sample {l}: DAC {g[0]} on the bus, {int(s)} in the integer simulation"
        if v != int(sv):
            return (f"node {node} sample {l}: the unit ran version {v if v is not None else 'unknown'}, "
                    f"the acked schedule says {int(sv)}")
    return None


def compare(rec, node: int, gs, plant, adc, dac, steps: int, setpoint, switches=(), sim=None) -> dict:
    """The node's trace in engineering units and its agreement with simulate_integer.

    ``setpoint`` a number or a schedule [(sample, y0)]; ``switches`` [(sample, GainSet)];
    ``sim`` the simulation if already run for the same set, schedule and switches.
    """
    sim = simulate(gs, plant, adc, dac, steps, setpoint, switches) if sim is None else sim
    got = [rec.dac[node].get(l) for l in range(steps)]
    ys = [rec.adc[node].get(l) for l in range(steps)]
    timeline = [(0, gs.version)] + [(l, g.version) for l, g in switches]
    v16 = rec.dac_version[node]
    versions = [widen(v16.get(l), l, timeline) for l in range(steps)]
    diffs = [abs(g[0] - int(s)) for g, s in zip(got, sim["dac"]) if g is not None]
    first = _first_difference(node, got, sim["dac"], versions, sim["version"])
    if first is None and None in ys:
        first = f"node {node} sample {ys.index(None)}: no ADC frame on the bus"
    schedule = step_schedule(setpoint, "setpoint")
    faulty = np.cumsum([bool(g and g[1]) for g in got]).tolist()
    return {"y0": [float(schedule_at(schedule, l)) for l in range(steps)], "version": versions,
            "y": [adc.to_value(v) if v is not None else None for v in ys],
            "u": [dac.to_value(g[0]) if g is not None else None for g in got],
            "faulty_samples": faulty, "samples_recorded": sum(g is not None for g in got),
            "exact": bool(first is None and diffs), "max_du_counts": max(diffs) if diffs else None,
            "first_difference": first}


def _finite(d: dict) -> dict:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in d.items()}


def step_metrics(y0, y, u, dt_s: float) -> dict:
    """Step-response metrics of the bus trace (supervisor.simulate.metrics)."""
    u = np.asarray(u, float)
    res = {"y0": np.asarray(y0, float), "y": np.asarray(y, float), "du": np.diff(u, prepend=0.0),
           "t_s": np.arange(len(u)) * dt_s}
    return _finite({k: int(v) if isinstance(v, (int, np.integer)) else float(v)
                    for k, v in metrics(res, dt_s=dt_s).items()})


def spread(values) -> dict | None:
    """{p50, p99, max} of ``values`` (s), None when there are none."""
    if not len(values):
        return None
    a = np.asarray(values, float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def timing(rec, nodes, steps: int, period_s: float | None = None, deadline_s: float | None = None) -> dict:
    """Sample period and response times from bus timestamps, and the deadline misses.

    A loop misses sample l when its DAC(l) comes after SYNC(l+1) (for the last sample: after
    SYNC(l) + ``period_s``), after SYNC(l) + ``deadline_s``, or not at all.
    """
    syncs = [rec.sync_t.get(l) for l in range(steps)]
    periods = [b - a for a, b in zip(syncs, syncs[1:]) if a is not None and b is not None]
    responses, misses = [], 0
    for n in nodes:
        times = rec.dac_t[n]
        for l in range(steps):
            t, s = times.get(l), syncs[l]
            if t is None or s is None:
                misses += 1
                continue
            responses.append(t - s)
            nxt = syncs[l + 1] if l + 1 < steps else (s + period_s if period_s else None)
            if (nxt is not None and t > nxt) or (deadline_s is not None and t - s > deadline_s):
                misses += 1
    return {"sync_period_s": spread(periods), "response_s": spread(responses), "deadline_misses": misses,
            "deadline_s": deadline_s, "loop_samples": steps * len(nodes)}


def loop_samples_per_s(rec, nodes, steps: int) -> float | None:
    """Loop-samples per second on the bus: every loop's samples over first SYNC to last DAC (bus time)."""
    first = rec.sync_t.get(0)
    last = max((t for n in nodes for t in rec.dac_t[n].values()), default=None)
    if first is None or last is None or last <= first:
        return None
    return sum(len(rec.dac_t[n]) for n in nodes) / (last - first)
