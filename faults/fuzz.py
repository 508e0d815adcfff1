"""Row 1, CAN fuzz: hostile frames of every kind around a running loop, judged frame by frame.

A simulated I/O node sends SYNC(l) and ADC(l) for the paper's plant; around them (and in place
of them) go random ids, other nodes' traffic, wrong lengths, bit flips, random payloads,
CRC-valid frames with reserved bits set or out-of-range values, sensor faults, replays of past
ADC and SYNC frames, repeated and jumping alive counters, late and missing frames, lost SYNCs,
and (over the bus) extended, remote and error frames. Each frame goes to the unit's frame
interface and, in a second run, over python-can's virtual bus to a node with a fake clock;
after every frame and deadline :class:`faults.oracle.ExpectedUnit` says what must have been
counted and sent, and :class:`faults.judge.Judge` compares (counter kinds, EMCY, one DAC frame
per sample, the DAC inside its limits and on the float law, no bump after a recovery).
Seeded, so a run is repeatable.
"""
from __future__ import annotations

import random
import time
from collections import Counter

from local_unit.unit import Unit

from . import oracle as o
from .harness import BusTarget, DirectTarget, design, plant_io
from .judge import Judge
from .record import Result

PRE = ("random_id", "other_node", "length", "bitflip", "garbage", "field", "replay_adc", "dup_sync")
BUS_ONLY = ("remote", "error", "extended")
POST = ("replay_sync", "replay_adc", "random_id", "other_node")
MAIN = {"genuine": 62, "drop": 6, "sensor": 5, "sensor_then_genuine": 4, "jump": 5, "repeat": 4, "late": 5,
        "nosync": 4, "sync_closes": 3, "outage": 2}
SETPOINT, FAULT_LIMIT = 1.0, 3


class Stream:
    """The I/O node's side of one fuzz run: genuine frames, their history, the hostile ones."""

    def __init__(self, rng: random.Random, node: int, adc_max: int):
        self.rng, self.node, self.adc_max = rng, node, adc_max
        self.adc_id = o.ADC_BASE + node
        self.ctr = rng.randrange(16)
        self.history: list[bytes] = []

    def adc(self, l: int, value: int, status: int = 0, ctr: int | None = None) -> bytes:
        return o.pdo(self.adc_id, self.ctr if ctr is None else ctr, status, value, l)

    def genuine(self, l: int, value: int) -> bytes:
        data = self.adc(l, value)
        self.ctr = (self.ctr + 1) & 0x0F
        self.history.append(data)
        return data

    def hostile(self, kind: str, l: int, value: int) -> tuple | None:
        """(cob_id, data, flags) of one hostile frame, or None when none of that kind fits here."""
        r = self.rng
        if kind == "random_id":
            ids = [c for c in (r.randrange(0x800) for _ in range(8)) if o.classify_id(c)[0] is None]
            cob = r.choice(ids or [0x7FF])
            return cob, r.randbytes(r.randrange(9)), {}
        if kind == "other_node":
            base, dlc = r.choice([(o.ADC_BASE, 8), (o.DAC_BASE, 8), (o.EMCY_BASE, 8), (o.HB_BASE, 1)])
            others = [n for n in (r.randrange(1, 128) for _ in range(4)) if n != self.node]
            other = r.choice(others or [self.node % 127 + 1])
            own = base != o.ADC_BASE and r.random() < 0.3
            return base + (self.node if own else other), r.randbytes(dlc), {}
        if kind == "length":
            cob, right = r.choice([(o.SYNC_ID, 2), (self.adc_id, 8)])
            return cob, r.randbytes(r.choice([n for n in range(9) if n != right])), {}
        if kind == "bitflip":
            data = bytearray(self.adc(l, value))
            for bit in r.sample(range(64), r.randint(1, 3)):
                data[bit // 8] ^= 1 << (bit % 8)
            return (self.adc_id, bytes(data), {}) if data[0] != o.e2e_crc(self.adc_id, data) else None
        if kind == "garbage":
            data = r.randbytes(8)
            return (self.adc_id, data, {}) if data[0] != o.e2e_crc(self.adc_id, data) else None
        if kind == "field":                         # the reserved bit, or bytes 6-7 set without bit 6
            if r.random() < 0.5:
                return self.adc_id, o.pdo(self.adc_id, self.ctr, r.choice([0, 0x10, 0x20]), value, l,
                                          r.randrange(1, 1 << 16)), {}
            return self.adc_id, self.adc(l, value, status=0x80 | r.choice([0, 0x10, 0x20, 0x40])), {}
        if kind == "replay_adc":
            old = [d for d in self.history[-40:] if int.from_bytes(d[4:6], "little") != l & 0xFFFF]
            return (self.adc_id, r.choice(old), {}) if old else None
        if kind == "dup_sync":
            return (*o.sync(l), {})
        if kind == "replay_sync":
            return (*o.sync(max(0, l - r.randrange(41))), {})
        if kind == "remote":
            return r.choice([o.SYNC_ID, self.adc_id]), bytes(r.choice([0, 2, 8])), {"remote": True}
        if kind == "error":
            return r.randrange(0x800), b"", {"error": True}
        if kind == "extended":
            return r.choice([self.adc_id, o.SYNC_ID, r.randrange(1 << 29)]), r.randbytes(8), {"extended": True}
        raise ValueError(f"fuzz: unknown frame kind {kind!r}")


class Fuzz:
    """One fuzz run against one target; ``kinds`` counts the frames sent by kind."""

    def __init__(self, target, res, seed: int):
        self.target, self.gs = target, res.gainset
        self.rng = random.Random(seed)
        self.io = plant_io(res)
        self.exp = o.ExpectedUnit(self.gs, SETPOINT, FAULT_LIMIT)
        self.judge = Judge(self.gs)
        self.stream = Stream(self.rng, self.gs.node, (1 << self.gs.adc_bits) - 1)
        self.kinds: Counter = Counter()
        self.exceptions = 0
        self.bad = 0                                # frames (and deadlines) handled otherwise than the oracle says
        self.applied = self.gs.dac_zero
        self.outage = 0
        self.skip_deadline = False

    def feed(self, kind: str, cob: int, data: bytes, flags: dict) -> None:
        self.kinds[kind] += 1
        expected = self.exp.on_message(cob, data, **flags) if self.target.bus_kinds else self.exp.on_frame(cob, data)
        try:
            delta, frames = self.target.send(cob, data, **flags)
        except Exception as exc:                    # an escaped exception is the worst failure
            self.exceptions += 1
            self.bad += 1
            self.judge.tally.fail(f"{kind}: escaped {type(exc).__name__}: {exc}"[:120])
            return
        self._outcome(kind, expected, delta, frames)

    def deadline(self) -> None:
        expected = self.exp.expire()
        try:
            delta, frames = self.target.deadline()
        except Exception as exc:
            self.exceptions += 1
            self.bad += 1
            self.judge.tally.fail(f"deadline: escaped {type(exc).__name__}: {exc}"[:120])
            return
        self._outcome("deadline", expected, delta, frames)

    def _outcome(self, kind, expected, delta, frames) -> None:
        if self.judge.check(kind, expected, delta, frames):
            self.bad += 1
            self.exp.adopt(self.target.unit)        # count a difference once, not its aftermath
        for cob, data in frames:
            out = o.read_output(cob, bytes(data))
            if out and out[0] == "dac":
                self.applied = out[1]

    def injections(self, pool, l: int, value: int) -> None:
        for _ in range(self.rng.choice((0, 0, 1, 1, 2, 3))):
            kind = self.rng.choice(pool + (BUS_ONLY if self.target.bus_kinds else ()))
            frame = self.stream.hostile(kind, l, value)
            if frame is not None:
                self.feed(kind, *frame)

    def sample(self, l: int) -> None:
        value = self.io.sample(l)
        main = "drop" if self.outage else self.rng.choices(list(MAIN), weights=list(MAIN.values()))[0]
        if main == "outage":
            self.outage, main = self.rng.randint(2, 6), "drop"
        self.outage = max(0, self.outage - 1)
        if main == "nosync" and self.exp.open is not None:
            main = "genuine"
        if main in ("jump", "repeat") and self.exp.ctr_sample != l - 1:
            main = "genuine"
        if main != "nosync":
            self.feed("sync", *o.sync(l), {})
        self.skip_deadline = False
        self.injections(PRE, l, value)
        self._main(main, l, value)
        if main == "sync_closes" and self.exp.open is not None:
            self.skip_deadline = True               # the next SYNC closes the sample
        else:
            self.deadline()
            self.injections(POST, l, value)
        self.io.apply(l, self.applied)

    def _main(self, main: str, l: int, value: int) -> None:
        s = self.stream
        if main in ("genuine", "nosync", "sync_closes"):
            self.feed(main if main != "sync_closes" else "genuine", s.adc_id, s.genuine(l, value), {})
        elif main == "drop":
            s.genuine(l, value)                     # the frame is sent and lost on the way
        elif main in ("sensor", "sensor_then_genuine"):
            status, v = self.rng.choice([(0x20, value), (0x10, value), (0, self.rng.randrange(s.adc_max + 1, 1 << 16))])
            self.feed("sensor", s.adc_id, s.adc(l, v, status), {})
            s.ctr = (s.ctr + 1) & 0x0F
            if main == "sensor_then_genuine":
                self.feed("genuine after a sensor fault", s.adc_id, s.genuine(l, value), {})
        elif main == "jump":
            s.ctr = (s.ctr + self.rng.randint(4, 14)) & 0x0F
            self.feed("counter jump", s.adc_id, s.genuine(l, value), {})
        elif main == "repeat":
            self.feed("repeated counter", s.adc_id, s.adc(l, value, ctr=(s.ctr - 1) & 0x0F), {})
            s.ctr = (s.ctr + 1) & 0x0F
        elif main == "late":
            data = s.genuine(l, value)
            self.deadline()
            self.feed("late ADC (after its deadline)", s.adc_id, data, {})


def run_target(target, res, samples: int, seed: int) -> Fuzz:
    fz = Fuzz(target, res, seed)
    try:
        for l in range(samples):
            fz.sample(l)
        fz.judge.finish()
    finally:
        target.close()
    return fz


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    res = design()
    samples = 600 if quick else 3000
    runs = [("frame interface", run_target(DirectTarget(Unit(res.gainset, setpoint=SETPOINT, fault_limit=FAULT_LIMIT)),
                                           res, samples, seed=1)),
            ("virtual bus", run_target(BusTarget(Unit(res.gainset, setpoint=SETPOINT, fault_limit=FAULT_LIMIT)),
                                       res, samples, seed=2))]
    frames = sum(sum(fz.kinds.values()) for _, fz in runs)
    failures = sum(fz.bad + fz.judge.twice for _, fz in runs)
    held = sum(fz.judge.held for _, fz in runs)
    notes = []
    for name, fz in runs:
        notes.append(f"{name}: {sum(fz.kinds.values())} frames over {samples} samples, {len(fz.kinds)} kinds, "
                     f"{fz.bad} handled wrongly: {fz.exceptions} escaped exceptions, {fz.judge.summary()}")
        notes += [f"{name}: {line}" for line in fz.judge.tally.lines()]
    kinds = sum((fz.kinds for _, fz in runs), Counter())
    notes.append("kinds: " + ", ".join(f"{k} {n}" for k, n in kinds.most_common()))
    return Result(1, "CAN fuzz (frame interface + virtual bus)", frames, failures,
                  f"{held} faulty samples, all expected by the oracle" if not failures else f"{held} faulty samples",
                  notes=notes, seconds=time.perf_counter() - t0)
