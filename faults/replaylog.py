"""Row 11, field-log replay (``supervisor replay``): recorded logs replay exactly, and a change is found where it is.

Cases: the committed demo log (``tests/fixtures/demo-replay``) as ``.asc``, and rewritten as
``.blf`` and ``.log``; a fresh lockstep run of the rig, logged; the log of a fuzz run (row 1's
hostile frames, error, remote and extended frames, lost and late ADC frames, deadlines) whose
replay must give every DAC frame and the same fault counters as the live unit; and copies of
the demo log with one DAC or ADC value changed at a random sample, each of which must be
reported as the first difference at exactly that sample.
"""
from __future__ import annotations

import os
import random
import tempfile
import time

import can

from contract import frames as fr
from local_unit.unit import Unit
from supervisor import replay as rp
from supervisor import rig

from .fuzz import FAULT_LIMIT, SETPOINT, Fuzz
from .harness import ROOT, BusTarget, design
from .record import Result, Tally

FIXTURE = os.path.join(ROOT, "tests", "fixtures", "demo-replay")
SCHEDULE = {"setpoint": 1.0, "setpoints": [(40, 1.5)]}


def write_log(path: str, messages) -> str:
    with can.Logger(path) as logger:
        for m in messages:
            logger(m)
    return path


class LoggingTarget(BusTarget):
    """A :class:`BusTarget` that keeps every frame in and out, stamped with its fake clock, as a log."""

    def __init__(self, unit):
        super().__init__(unit)
        self.log = []
        self.own = {fr.DAC_BASE + unit.node, fr.EMCY_BASE + unit.node, fr.HEARTBEAT_BASE + unit.node}

    def _keep(self, cob, data, **flags):
        remote = flags.get("remote", False)
        self.log.append(can.Message(timestamp=self.clock.t, arbitration_id=cob, data=b"" if remote else data,
                                    is_extended_id=flags.get("extended", False), is_remote_frame=remote,
                                    is_error_frame=flags.get("error", False), dlc=len(data) if remote else None))

    def send(self, cob_id, data, **flags):
        if flags.get("extended") or flags.get("error") or cob_id not in self.own:
            self._keep(cob_id, data, **flags)      # a frame on the unit's own output ids would read as its output
        delta, frames = super().send(cob_id, data, **flags)
        for cob, d in frames:
            self._keep(cob, d)
        return delta, frames

    def deadline(self):
        delta, frames = super().deadline()
        for cob, d in frames:
            self._keep(cob, d)
        return delta, frames


def _check(tally: Tally, label: str, report: dict, sample=None) -> None:
    d = report["first_difference"]
    if sample is None and not report["exact"]:
        tally.fail(f"{label}: replay departs at sample {d['sample']}")
    elif sample is not None and (d is None or d["sample"] != sample):
        tally.fail(f"{label}: changed at sample {sample}, reported at {None if d is None else d['sample']}")


def _tampered(messages, kind: str, sample: int, rng: random.Random) -> list:
    out = []
    for m in messages:
        if fr.kind_of(m.arbitration_id)[0] == kind and m.data[4] | m.data[5] << 8 == sample:
            f = fr.decode(m.arbitration_id, bytes(m.data))
            step = rng.choice([-1, 1]) * (rng.randint(1, 40) if kind == "dac" else 200)
            f = type(f)(**{**f.__dict__, "value": min(max(f.value + step, 0), 4095)})
            m = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=fr.encode(f)[1],
                            is_extended_id=False)
        out.append(m)
    return out


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    tally, rng, cases = Tally(), random.Random(11), 0
    sets = rp.load_gainsets([FIXTURE])
    fixture = rp.read_log(os.path.join(FIXTURE, "bus.asc"))
    with tempfile.TemporaryDirectory(prefix="faults-replay-") as tmp:
        for suffix in (".asc", ".blf", ".log"):
            log = write_log(os.path.join(tmp, "demo" + suffix), fixture)
            _check(tally, f"demo log as {suffix}", rp.replay_file(log, [FIXTURE], **SCHEDULE))
            cases += 1
        res = design()
        path = os.path.join(tmp, "rig.asc")
        rig.run(res, rig.RigConfig(steps=80, bus=rig.choose_bus("virtual", None), setpoint=1.0, log=path))
        _check(tally, "a fresh rig run", rp.replay(rp.read_log(path), [res.gainset], setpoint=1.0))
        target = LoggingTarget(Unit(res.gainset, setpoint=SETPOINT, fault_limit=FAULT_LIMIT))
        fz = Fuzz(target, res, seed=11)
        for l in range(300 if quick else 1500):
            fz.sample(l)
        target.close()
        path = write_log(os.path.join(tmp, "fuzz.asc"), target.log)
        report = rp.replay(rp.read_log(path), [res.gainset], setpoint=SETPOINT, fault_limit=FAULT_LIMIT)
        _check(tally, "a fuzz run's log", report)
        if report["faults"] != target.unit.fault_counts():
            tally.fail(f"a fuzz run's log: replayed faults {report['faults']}, live {target.unit.fault_counts()}")
        cases += 2
        for k in range(10 if quick else 40):
            kind, sample = rng.choice(["dac", "adc"]), rng.randint(5, 55)
            report = rp.replay(_tampered(fixture, kind, sample, rng), sets, **SCHEDULE)
            _check(tally, f"{kind} value changed", report, sample)
            cases += 1
    notes = [f"demo log (.asc, .blf, .log), a rig run, a fuzz run's log ({len(target.log)} frames, faults "
             f"{sum(target.unit.fault_counts().values())}), {k + 1} logs with one value changed"] + tally.lines()
    return Result(11, "field-log replay", cases, tally.failures,
                  "nothing" if not tally.failures else f"{tally.failures} logs replayed wrongly",
                  notes=notes, seconds=time.perf_counter() - t0)
