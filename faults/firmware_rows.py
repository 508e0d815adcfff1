"""Rows 1 (CAN fuzz) and 2 (ADC outage) against the C unit: the firmware's host build, through ctypes.

The rows' own streams, oracle and judge run unchanged (:func:`faults.fuzz.run_target`,
:func:`faults.outage.one_case`, :class:`faults.oracle.ExpectedUnit`, :class:`faults.judge.Judge`);
only the unit differs. :class:`CTarget` gives each frame and deadline to the C state machine
(``app_on_frame`` / ``app_expire`` of ``firmware/include/app.h``, the host library built by
``firmware/tools/fwharness.py``) and answers as :class:`faults.harness.DirectTarget` does; its
``unit`` (:class:`CUnit`) shows the C state under the names the oracle reads. The C unit has a
frame interface, not a bus: error, remote and extended frames are the CAN link's to count, so
only the frame-interface kinds are sent.

``python -m faults`` shows this as one row (``run``) once it is registered in ``faults.__main__.ROWS``.
"""
from __future__ import annotations

import ctypes as ct
import sys
import time
from types import SimpleNamespace

from local_unit.faults import FAULT_KINDS

from . import outage
from .fuzz import FAULT_LIMIT, SETPOINT, run_target
from .harness import ROOT, design
from .judge import fault_delta
from .record import SKIP, Result, Tally

ROW, TITLE = 12, "C unit (firmware host build): CAN fuzz and ADC outage"
_NONE = 0xFF                    # e2e.h: E2E_NONE, no counter accepted yet


def tools():
    """``firmware/tools`` on ``sys.path``; the harness module (``fwharness``)."""
    path = f"{ROOT}/firmware/tools"
    if path not in sys.path:
        sys.path.insert(0, path)
    import fwharness
    return fwharness


def load(n_max: int = 4):
    """The host library (built incrementally), or None with the reason when gcc or make is missing."""
    fw = tools()
    gone = fw.missing(fw.HOST_TOOLS)
    if gone:
        return None, f"firmware host build needs {', '.join(gone)}"
    return fw.load(n_max), ""


class CUnit:
    """A C ``app_t`` for one gain set, read under the names of :class:`local_unit.unit.Unit`."""

    def __init__(self, lib, gs, setpoint_q16: int, fault_limit: int):
        self.lib, self.gs = lib, gs
        self._gs = lib.gainset(gs)                  # the C unit points at it while it runs
        self.app = lib.App()
        rc = lib.app_init(ct.byref(self.app), gs.node, ct.byref(self._gs), setpoint_q16, fault_limit)
        if rc:
            raise ValueError(f"app_init: expected 0, found {rc} (node {gs.node}, fault limit {fault_limit})")
        self.out = (lib.CanFrame * tools().APP_OUT_MAX)()

    @property
    def faults(self) -> dict:
        return dict(zip(FAULT_KINDS, self.app.faults))

    @property
    def last_sample(self) -> int:
        return self.app.last_sample if self.app.started else -1

    @property
    def open_sample(self):
        return self.app.open_sample if self.app.is_open else None

    @property
    def mode(self) -> int:
        return self.app.mode

    @property
    def consecutive(self) -> int:
        return self.app.consecutive

    @property
    def adc_rx(self):
        last = self.app.adc_last
        return SimpleNamespace(last=None if last == _NONE else last)

    @property
    def s(self):
        S = self.app.loop
        return SimpleNamespace(xhat=list(S.xhat), u_q=S.u_q, dac_prev=S.dac_prev)

    def frames(self, n: int) -> list:
        return [(f.id, bytes(f.data[:f.len])) for f in self.out[:n]]


class CTarget:
    """:class:`faults.harness.DirectTarget` for the C unit: ``send`` and ``deadline`` give (fault delta, frames)."""

    bus_kinds = False

    def __init__(self, unit: CUnit):
        self.unit = unit

    def _run(self, call) -> tuple:
        before = self.unit.faults
        frames = self.unit.frames(call())
        return fault_delta(before, self.unit.faults), frames

    def send(self, cob_id: int, data: bytes, **flags):
        u = self.unit
        data = bytes(data)
        frame = u.lib.CanFrame(cob_id, len(data), (ct.c_uint8 * 8)(*data))
        return self._run(lambda: u.lib.app_on_frame(ct.byref(u.app), ct.byref(frame), u.out))

    def deadline(self):
        u = self.unit
        return self._run(lambda: u.lib.app_expire(ct.byref(u.app), u.out))

    def close(self):
        pass


def c_target(lib, unit) -> CTarget:
    """A :class:`CTarget` with the gain set, set-point and fault limit of the Python ``unit``."""
    return CTarget(CUnit(lib, unit.gs, unit.y0_q16, unit.fault_limit))


def run_fuzz(lib, quick: bool = False) -> tuple:
    """Row 1's stream on the C unit: (frames, failures, faulty samples, notes)."""
    from local_unit.unit import Unit
    res = design()
    samples = 600 if quick else 3000
    fz = run_target(c_target(lib, Unit(res.gainset, setpoint=SETPOINT, fault_limit=FAULT_LIMIT)), res, samples,
                    seed=3)
    frames = sum(fz.kinds.values())
    notes = [f"C fuzz: {frames} frames over {samples} samples, {len(fz.kinds)} kinds, {fz.bad} handled wrongly: "
             f"{fz.exceptions} escaped exceptions, {fz.judge.summary()}"] + \
            [f"C fuzz: {line}" for line in fz.judge.tally.lines()]
    return frames, fz.bad + fz.judge.twice, fz.judge.held, notes


def run_outage(lib, quick: bool = False) -> tuple:
    """Row 2's cases on the C unit: (cases, failures, samples lost after the outages, notes).

    :func:`faults.outage.one_case` builds its target as ``BusTarget(Unit(...))``; for the length
    of this call that name gives the C target with the same unit's parameters instead.
    """
    res = design()
    limits = outage.LIMITS_QUICK if quick else outage.LIMITS_FULL
    cases = failures = lost = 0
    tally = Tally()
    saved = outage.BusTarget
    outage.BusTarget = lambda unit: c_target(lib, unit)
    try:
        for limit in limits:
            for k in range(1, limit + 6):
                for kind in ("lost", "sensor"):
                    judge, lost_after = outage.one_case(res, limit, k, kind)
                    cases += 1
                    lost += lost_after
                    if judge.tally.failures or judge.twice:
                        failures += 1
                        for cause, n in judge.tally.causes.items():
                            tally.fail(f"N={limit}, {kind}: {cause}", n)
    finally:
        outage.BusTarget = saved
    notes = [f"C outage: fault limits N = {', '.join(map(str, limits))}; outages of 1 ... N+5 samples, frames "
             "lost or flagged sensor fault"] + [f"C outage: {line}" for line in tally.lines()]
    return cases, failures, lost, notes


def run(quick: bool = False) -> Result:
    """Both rows on the C unit, as one campaign row (skipped without a host compiler)."""
    t0 = time.perf_counter()
    lib, why = load()
    if lib is None:
        return Result(ROW, TITLE, verdict=SKIP, notes=[why])
    frames, f_fail, held, f_notes = run_fuzz(lib, quick)
    cases, o_fail, lost, o_notes = run_outage(lib, quick)
    failures = f_fail + o_fail
    what = f"{held} faulty samples in the fuzz" + (", all expected by the oracle" if not f_fail else "")
    what += f"; {lost} samples lost after the outages ended" if lost else "; no sample beyond an outage"
    return Result(ROW, TITLE, frames + cases, failures, what, notes=[*f_notes, *o_notes],
                  seconds=time.perf_counter() - t0)
