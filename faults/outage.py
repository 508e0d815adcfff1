"""Row 2, ADC outages: 1 ... N+5 samples without a valid ADC frame, for several fault limits N.

Each case runs the paper's loop to a steady state over python-can's virtual bus (a node with a
fake clock, so deadlines are exact), then loses k ADC frames in a row (or receives k frames
flagged sensor fault), then sends good frames again. The oracle (:mod:`faults.oracle`) says what
must happen: the output held for the first N-1 faulty samples, the safe output with one EMCY
0xFF10 from the N-th, and at the first good frame a recovery (EMCY 0x0000 in normal mode when it
was safe) that resumes the velocity form from the output in force (bumpless: on the float law of
:mod:`faults.model`), with no further sample lost and each faulty sample counted once.
"""
from __future__ import annotations

import random
import time

from local_unit.unit import Unit

from . import oracle as o
from .fuzz import SETPOINT, Stream
from .harness import BusTarget, design, plant_io
from .judge import Judge
from .record import Result, Tally

LIMITS_FULL, LIMITS_QUICK = (1, 2, 3, 4, 6, 8), (1, 3, 5)
WARMUP, AFTER = 40, 12


def one_case(res, limit: int, k: int, kind: str) -> tuple[Judge, int]:
    """Run one outage; returns the judge and the samples lost after the outage ended."""
    gs = res.gainset
    target = BusTarget(Unit(gs, setpoint=SETPOINT, fault_limit=limit))
    exp = o.ExpectedUnit(gs, SETPOINT, limit)
    judge, io = Judge(gs), plant_io(res)
    stream = Stream(random.Random(limit * 100 + k), gs.node, (1 << gs.adc_bits) - 1)
    applied, lost_after = gs.dac_zero, 0

    def feed(label, cob, data, deadline=False):
        nonlocal applied
        expected = exp.expire() if deadline else exp.on_frame(cob, data)
        delta, frames = target.deadline() if deadline else target.send(cob, data)
        if judge.check(label, expected, delta, frames):
            exp.adopt(target.unit)
        dacs = [out for out in (o.read_output(i, bytes(d)) for i, d in frames) if out and out[0] == "dac"]
        if dacs:
            applied = dacs[-1][1]
        return dacs

    try:
        for l in range(WARMUP + k + AFTER):
            value = io.sample(l)
            feed("sync", *o.sync(l))
            faulty = WARMUP <= l < WARMUP + k
            if faulty and kind == "sensor":
                feed("sensor-fault ADC", stream.adc_id, stream.adc(l, value, status=0x20))
                stream.ctr = (stream.ctr + 1) & 0x0F
            elif faulty:
                stream.genuine(l, value)                # sent, and lost on the way
            else:
                label = "first ADC after the outage" if l == WARMUP + k else "ADC"
                dacs = feed(label, stream.adc_id, stream.genuine(l, value))
                lost_after += l >= WARMUP + k and not (dacs and dacs[-1][3] == o.NORMAL)
            feed("deadline", 0, b"", deadline=True)
            io.apply(l, applied)
        judge.finish()
    finally:
        target.close()
    return judge, lost_after


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    res = design()
    cases = failures = lost = 0
    tally = Tally()
    for limit in LIMITS_QUICK if quick else LIMITS_FULL:
        for k in range(1, limit + 6):
            for kind in ("lost", "sensor"):
                judge, lost_after = one_case(res, limit, k, kind)
                cases += 1
                lost += lost_after
                if judge.tally.failures or judge.twice:
                    failures += 1
                    for cause, n in judge.tally.causes.items():
                        tally.fail(f"N={limit}, {kind}: {cause}" if quick else f"{kind}: {cause}", n)
    limits = LIMITS_QUICK if quick else LIMITS_FULL
    notes = [f"fault limits N = {', '.join(map(str, limits))}; outages of 1 ... N+5 samples, frames lost or "
             f"flagged sensor fault; {WARMUP} samples before, {AFTER} after"] + tally.lines()
    return Result(2, "ADC outage 1 ... N+5 samples", cases, failures,
                  f"{lost} samples lost after the outages ended" if lost else "no sample beyond the outage",
                  notes=notes, seconds=time.perf_counter() - t0)
