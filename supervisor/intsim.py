"""Integer simulation of the local unit on the simulated plant: the bus run without the bus.

It calls the very code the two processes run (``local_unit.loop`` for the chip,
``plant_sim.plant.PlantIO`` for the plant and its converters) in the same order,
so a lockstep run over CAN must give the same DAC count every sample. The loop starts
at rest here, as a fresh unit on the bus does: the I/O node's first ADC frame reports
its zero count as the applied DAC, and a unit takes over from rest at that count (a
unit restarted mid-run resumes from the count reported, ``local_unit.loop.resume``).
"""
from __future__ import annotations

import numpy as np

from contract.gainset import GainSet
from contract.scaling import setpoint_q
from local_unit import loop
from plant_sim.plant import LinearPlant, PlantIO, schedule_at, step_schedule


def simulate_integer(gs: GainSet, plant_A, plant_B, plant_C, adc, dac, steps: int, setpoint=1.0,
                     switches=(), noise_std: float = 0.0, seed: int = 0, disturbance=None) -> dict:
    """Run ``steps`` samples; ``setpoint`` a number (a step at sample 0) or [(sample, y0), ...];
    ``switches`` [(sample, GainSet)]: the set is first used to compute that sample.

    Returns arrays: sample, y0, adc, dac (counts), y, u (engineering), version.
    """
    schedule = step_schedule(setpoint, "setpoint")
    io = PlantIO(LinearPlant(plant_A, plant_B, plant_C), adc, dac, noise_std, seed, disturbance)
    s = loop.LoopQ31()
    loop.init(s, gs)
    pending = sorted(switches, key=lambda p: p[0])
    active = gs
    out = {k: [] for k in ("sample", "y0", "adc", "dac", "y", "u", "version")}
    y0_prev = None
    for l in range(steps):
        while pending and pending[0][0] <= l:
            active = pending.pop(0)[1]
            loop.switch(s, active)
            y0_prev = None            # re-express the set-point in the new Q-format
        y0 = schedule_at(schedule, l)
        if y0 != y0_prev:       # as local_unit.unit does: Q16 at the edge, re-aligned to Q sX by the loop
            loop.load_setpoint(s, setpoint_q(y0, active.y_lsb))
            y0_prev = y0
        counts = io.sample(l)
        u_counts = loop.step(s, counts)
        io.apply(l, u_counts)
        for k, v in (("sample", l), ("y0", y0), ("adc", counts), ("dac", u_counts),
                     ("y", adc.to_value(counts)), ("u", dac.to_value(u_counts)), ("version", s.version)):
            out[k].append(v)
    return {k: np.array(v) for k, v in out.items()}
