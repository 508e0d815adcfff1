"""Compare what a unit did with what the oracle says it must do, one frame or deadline at a time."""
from __future__ import annotations

from collections import Counter

from .oracle import NORMAL, read_output
from .record import Tally

IGNORED_COUNTERS = ("lost",)    # a running total of lost frames, not a kind a frame is counted under
MODE_NAMES = {0: "normal", 1: "held", 2: "safe"}


def fault_delta(before: dict, after: dict) -> Counter:
    """The fault counters that moved between two ``dict(unit.faults)`` readings (``lost`` left out)."""
    return Counter({k: after[k] - before.get(k, 0) for k in after
                    if k not in IGNORED_COUNTERS and after[k] != before.get(k, 0)})


def _name(c: Counter) -> str:
    return "+".join(f"{k}" if n == 1 else f"{k}x{n}" for k, n in sorted(c.items())) or "nothing"


class Judge:
    """Checks a unit's answers against the oracle's and keeps the failures by cause.

    Parameters
    ----------
    gs : GainSet
        The running set (output limits, version).
    tol : int
        DAC counts the unit may differ from the float law (rounding).
    """

    def __init__(self, gs, tol: int = 1):
        self.gs, self.tol, self.tally = gs, tol, Tally()
        self.dac_counter = None
        self.dacs_per_sample = Counter()
        self.max_dev = 0
        self.recoveries = 0
        self.held = 0
        self._after_fault = NORMAL  # the mode of the sample before (a recovery follows HOLD or SAFE)
        self.twice = 0
        self.max_bump = 0
        self.kinds = Counter()      # failures by category: miscounted, accepted, lost, limits, bump, law, emcy

    def check(self, label: str, expected: tuple, delta: Counter, frames) -> bool:
        """One frame's (or deadline's) outcome: counters ``delta``, the (id, data) ``frames`` sent.

        Returns True when it differs from ``expected`` (each cause is kept in :attr:`tally`).
        """
        before = self.tally.failures
        self._check(label, expected, delta, frames)
        return self.tally.failures != before

    def _check(self, label: str, expected: tuple, delta: Counter, frames) -> None:
        exp_faults, exp_out = expected
        if delta != exp_faults:
            self.kinds["miscounted"] += 1
            self.tally.fail(f"{label}: counted {_name(delta)}, expected {_name(exp_faults)}")
        outs = [o for o in (read_output(i, bytes(d)) for i, d in frames) if o is not None and o[0] != "heartbeat"]
        got_emcy = [o[1:] for o in outs if o[0] == "emcy"]
        want_emcy = [o[1:] for o in exp_out if o[0] == "emcy"]
        if got_emcy != want_emcy:
            self.kinds["emcy"] += 1
            self.tally.fail(f"{label}: EMCY {got_emcy or 'none'}, expected {want_emcy or 'none'}")
        got = [o for o in outs if o[0] == "dac"]
        want = [o for o in exp_out if o[0] == "dac"]
        for o in got:
            self._dac_frame(label, o)
        if len(got) != len(want):
            what = "stepped on it (wrongly accepted)" if len(got) > len(want) else "sent no DAC frame (sample lost)"
            self.kinds["accepted" if len(got) > len(want) else "lost"] += 1
            self.tally.fail(f"{label}: {what}")
            return
        for g, w in zip(got, want):
            self._compare_dac(label, g, w)

    def _dac_frame(self, label: str, o: tuple) -> None:
        _, value, sample, mode, version, counter, crc_ok = o
        self.dacs_per_sample[sample] += 1
        if not crc_ok:
            self.tally.fail("a DAC frame with a wrong CRC")
        if self.dac_counter is not None and counter != (self.dac_counter + 1) & 0x0F:
            self.tally.fail("DAC alive counter skipped")
        self.dac_counter = counter
        if not self.gs.u_min <= value <= self.gs.u_max:
            self.kinds["limits"] += 1
            self.tally.fail(f"DAC outside the limits [{self.gs.u_min}, {self.gs.u_max}]")
        if version != self.gs.version & 0xFFFF:
            self.tally.fail(f"DAC frame carries version {version}, expected {self.gs.version & 0xFFFF}")

    def _compare_dac(self, label: str, g: tuple, w: tuple) -> None:
        _, value, sample, mode = g[:4]
        _, want_value, want_sample, want_mode = w
        if sample != want_sample:
            self.tally.fail(f"{label}: DAC for sample {sample}, expected {want_sample}")
        if mode != want_mode:
            self.kinds["mode"] += 1
            self.tally.fail(f"{label}: DAC {MODE_NAMES[mode]}, expected {MODE_NAMES[want_mode]}")
        dev = abs(value - want_value)
        self.max_dev = max(self.max_dev, dev)
        if want_mode == NORMAL and self._after_fault != NORMAL:
            self.recoveries += 1
            if dev > self.tol:
                self.kinds["bump"] += 1
                self.max_bump = max(self.max_bump, dev)
                self.tally.fail(f"bump after recovery from the {MODE_NAMES[self._after_fault]} output "
                                f"(off the float law by > {self.tol} counts)")
        elif dev > self.tol:
            self.kinds["law"] += 1
            self.tally.fail(f"{label}: DAC off the float law by > {self.tol} counts")
        self.held += want_mode != NORMAL
        self._after_fault = want_mode

    def summary(self) -> str:
        """The failures by category, in one line."""
        k = self.kinds
        return (f"{k['accepted']} wrongly accepted, {k['miscounted']} counted under a wrong kind, {k['lost']} lost, "
                f"{k['emcy'] + k['mode']} wrong EMCY/mode, {k['limits']} DAC outside its limits, "
                f"{k['bump']} bumps in {self.recoveries} recoveries (largest {self.max_bump} counts), "
                f"max |DAC - float law| {self.max_dev} counts")

    def finish(self) -> None:
        self.twice = sum(1 for n in self.dacs_per_sample.values() if n > 1)
        if self.twice:
            self.tally.fail("a sample number with more than one DAC frame", self.twice)
