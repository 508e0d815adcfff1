"""Random closed loops with faults of every kind, through a :class:`fwunit.Twin` (the C unit and
``local_unit.unit.Unit`` side by side): the bulk byte-exactness of ``tests/test_firmware_unit.py``.

    python3 fwscenario.py LIB COUNT SEED      (from firmware/tools, the project on PYTHONPATH)

runs :func:`run` on a host library (the ASan build, say) and prints what the runs did as JSON;
exit status 1 with the first difference on stderr.
"""
from __future__ import annotations

import dataclasses
import struct

from contract import frames as fr
from contract.e2e import protect
from local_unit.faults import FAULT_KINDS, Fault

from fwunit import Mismatch, Twin

def _adc_payload(node, value, s16, ctr, status=0, applied=None) -> bytes:
    """An ADC payload with any status bits and bytes 6-7 (reserved ones included), CRC-valid."""
    cob = fr.ADC_BASE + node
    extra = applied if applied is not None else 0
    data = bytearray(struct.pack("<BBHHH", 0, status & 0xF0, value & 0xFFFF, s16 & 0xFFFF, extra & 0xFFFF))
    return bytes(protect(fr.data_id(cob), data, ctr))


def _noise(rng, node) -> tuple:
    """A frame the unit must ignore or count: other nodes, other kinds, unknown and extended ids."""
    other = rng.choice([n for n in (1, 2, 126, 127, node % 127 + 1) if n != node])
    arb = rng.choice([fr.ADC_BASE + other, fr.DAC_BASE + node, fr.EMCY_BASE + node, fr.HEARTBEAT_BASE + node,
                      0x000, 0x07F, 0x100, 0x280, 0x380 + node, 0x7FF, 0x800, 0x1FFFFFFF, rng.getrandbits(11)])
    return arb, bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))


class _IoNode:
    """The plant's I/O node and the SYNC producer, as the unit sees them on the bus."""

    def __init__(self, rng, case, twin):
        self.rng, self.case, self.twin, self.node = rng, case, twin, case.gs.node
        gs = case.gs
        self.l = rng.randrange(0, 1 << 16) if rng.random() < 0.7 else rng.randrange(0, 8)
        self.ctr = rng.randrange(16)
        self.report = rng.random() < 0.7                 # bytes 6-7 carry the applied DAC count
        self.applied = gs.dac_zero if rng.random() < 0.4 else rng.randint(gs.u_min, gs.u_max)
        self.x = [0.0] * case.model.A.shape[0]
        self.sent = []                                   # ADC payloads sent (for replays)

    def measure(self) -> int:
        m, adc = self.case.model, self.case.adc
        y = float(m.C.reshape(-1) @ self.x)
        return adc.to_counts(y + self.rng.gauss(0.0, adc.lsb))

    def advance(self) -> None:
        m, dac = self.case.model, self.case.dac
        if self.twin.last_dac is not None:
            self.applied = self.twin.last_dac
        self.x = m.A @ self.x + m.B.reshape(-1) * dac.to_value(self.applied)
        self.l += 1
        self.ctr = (self.ctr + 1) & 0x0F

    def adc(self, value=None, s16=None, ctr=None, status=0, applied=...) -> bytes:
        applied = (self.applied if self.report else None) if applied is ... else applied
        data = _adc_payload(self.node, self.measure() if value is None else value,
                            self.l if s16 is None else s16, self.ctr if ctr is None else ctr,
                            status | (0x40 if applied is not None else 0), applied)
        self.sent.append(data)
        return data


def _send_adc(rng, io, twin, fault_limit) -> int:
    """This sample's ADC frame, or a fault in its place; returns the outage length that starts (0: none)."""
    node, arb = io.node, fr.ADC_BASE + io.node
    roll = rng.random()
    if roll < 0.05:
        return rng.randint(1, fault_limit + 3)                          # an outage begins
    if roll < 0.09:
        twin.frame(arb, io.adc(status=rng.choice([0x10, 0x20, 0x30])))  # overrange / sensor fault
    elif roll < 0.11 and io.case.adc.bits < 16:
        twin.frame(arb, io.adc(value=rng.randint(io.case.adc.max_count + 1, 0xFFFF)))    # beyond the ADC
    elif roll < 0.15:                                                   # a bit flip, then the good frame
        bad = bytearray(io.adc())
        bad[rng.randrange(8)] ^= 1 << rng.randrange(8)
        twin.frame(arb, bytes(bad))
        twin.frame(arb, io.adc())
    elif roll < 0.17:
        twin.frame(arb, io.adc()[:rng.randint(0, 7)])                   # wrong length
    elif roll < 0.19:                                                   # reserved bits, CRC-valid
        twin.frame(arb, _adc_payload(node, io.measure(), io.l, io.ctr, rng.choice([0x80, 0x00]),
                                     rng.randint(1, 0xFFFF)))
    elif roll < 0.22:                                                   # a counter jump
        io.ctr = (io.ctr + rng.randint(2, 15)) & 0x0F
        twin.frame(arb, io.adc())
    elif roll < 0.25 and io.sent:                                       # a replay of an old frame
        twin.frame(arb, rng.choice(io.sent[-20:]))
        twin.frame(arb, io.adc())
    elif roll < 0.28:                                                   # the frame twice
        data = io.adc()
        twin.frame(arb, data)
        twin.frame(arb, data)
    elif roll < 0.31:                                                   # a wrong sample number first
        twin.frame(arb, io.adc(s16=(io.l + rng.choice([-300, -2, -1, 1, 2, 0x8000])) & 0xFFFF,
                               ctr=(io.ctr + 1) & 0x0F))
        twin.frame(arb, io.adc())
    else:
        twin.frame(arb, io.adc())
    return 0


def _stage(rng, twin, case, targets) -> None:
    u = twin.unit
    at = None if rng.random() < 0.4 else max(u.last_sample, 0) + rng.randint(-1, 6)
    roll = rng.random()
    if roll < 0.5:
        y0 = rng.uniform(case.adc.lo, case.adc.hi)
        twin.stage_setpoint(y0, at)
        return
    gs = rng.choice(targets)
    version = u.gs.version + rng.randint(1, 5)
    if roll < 0.6:
        gs = dataclasses.replace(gs, version=max(1, u.gs.version - rng.randint(0, 2)))     # replay
    elif roll < 0.67:
        gs = dataclasses.replace(gs, node=gs.node % 127 + 1, version=version)             # another node
    elif roll < 0.74:
        gs = dataclasses.replace(gs, adc_zero=(gs.adc_zero + 1) % (1 << gs.adc_bits), version=version)  # io
    else:
        gs = dataclasses.replace(gs, version=version)
    twin.stage_gainset(gs, at)


def scenario(lib, case, targets, rng, samples: int = 50) -> Twin:
    """``samples`` samples of a closed loop around ``case`` through a new :class:`Twin`: SYNC lost or
    repeated, producer restarts, outages, sensor faults, bit flips, wrong lengths and ids, replays,
    duplicates, late frames, wrong sample numbers, counter jumps, reserved bits, faults the CAN edge
    counts, staged gain sets (``targets``, and refused ones) and set-points; raises
    :class:`Mismatch` at the first difference."""
    fault_limit = rng.randint(1, 6)
    lo, hi = case.adc.lo, case.adc.hi
    twin = Twin(lib, case.gs, fault_limit=fault_limit, setpoint=rng.uniform(lo, hi) * rng.random())
    io = _IoNode(rng, case, twin)
    outage = 0
    for _ in range(samples):
        sync = struct.pack("<H", io.l & 0xFFFF)
        if rng.random() < 0.03:                                   # the producer restarts
            io.l = rng.randrange(0, 50)
            sync = struct.pack("<H", io.l)
        roll = rng.random()
        if roll < 0.02:                                           # a SYNC of the wrong length
            twin.frame(fr.SYNC_ID, (sync * 4)[:rng.choice([0, 1, 3, 5, 8])])
        elif roll < 0.05:
            twin.frame(fr.SYNC_ID, bytes([sync[0] ^ (1 << rng.randrange(8)), sync[1]]))   # a flipped SYNC
        elif roll > 0.06:                                         # else: SYNC lost
            twin.frame(fr.SYNC_ID, sync)
            if rng.random() < 0.03:
                twin.frame(fr.SYNC_ID, sync)
        if rng.random() < 0.12:
            _stage(rng, twin, case, targets)
        if rng.random() < 0.1:
            twin.frame(*_noise(rng, io.node))
        late = not outage and rng.random() < 0.04                # the ADC frame comes after the deadline
        if outage:
            outage -= 1
        elif not late:
            outage = _send_adc(rng, io, twin, fault_limit)
        if rng.random() < 0.9:
            twin.expire()                                         # the deadline (a no-op once closed)
        if late:
            twin.frame(fr.ADC_BASE + io.node, io.adc())
        if rng.random() < 0.02:                                   # what the CAN edge counts
            twin.count(rng.choice([Fault.BUS_ERROR, Fault.REMOTE, Fault.SEND_ERROR, Fault.UNKNOWN_ID]))
        if rng.random() < 0.5:
            twin.take_acks()
        io.advance()
    twin.take_acks()
    return twin


def run(lib, count: int, seed: int, samples: int = 40) -> dict:
    """``count`` random gain sets of the design pipeline (``fwcases.random_cases``), each with a
    switch target (``fwcases.switch_target``) and a :func:`scenario`; what they did, summed."""
    import random

    import numpy as np

    import fwcases
    cases = [c for c in fwcases.random_cases(count, seed=seed) if c.gs.n <= lib.n_max]
    nrng, rng = np.random.default_rng(seed), random.Random(seed)
    seen = {"gain sets": 0, "calls": 0, "frames": {}, "faults": dict.fromkeys(FAULT_KINDS, 0), "acks": {}}
    for i, case in enumerate(cases):
        target = fwcases.switch_target(case, cases[(i + 1) % len(cases)], nrng, case.gs.version + 1, lib.n_max)
        twin = scenario(lib, case, [case.gs] + ([target] if target else []), rng, samples)
        seen["gain sets"] += 1
        seen["calls"] += twin.calls
        for k, v in twin.seen.items():
            bucket = seen["acks" if k[0] == "ack" else "frames"]
            bucket[k[1]] = bucket.get(k[1], 0) + v
        for k, v in zip(FAULT_KINDS, twin.app.faults):
            seen["faults"][k] += v
    return seen


def main(argv=None) -> int:
    """``python fwscenario.py LIB COUNT SEED``: :func:`run` on the library LIB (e.g. the ASan build); 0 if exact."""
    import json
    import sys

    import fwharness
    lib_path, count, seed = (argv if argv is not None else sys.argv[1:])[:3]
    try:
        seen = run(fwharness.Lib(lib_path), int(count), int(seed))
    except Mismatch as exc:
        print(f"fwscenario: mismatch: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(seen))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
