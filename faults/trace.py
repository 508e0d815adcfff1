"""What a loop did on a real bus, read off the bus, and judged against the float law (:mod:`faults.model`).

:class:`BusTrace` records one node's SYNC, ADC and DAC frames as they arrive (a thread on its own
bus). :func:`follow` walks the recorded samples: a normal DAC frame must be the float law's step on
that sample's ADC count, a held or safe one its fault step, all within ``tol`` counts; a restart
(the unit process started anew) starts the law again, taking over from the DAC count the I/O node
reports applying (:meth:`faults.model.FloatLoop.resume`).
"""
from __future__ import annotations

import threading
import time

from contract import frames as fr
from contract.errors import FrameError

from .harness import Background
from .model import FloatLoop
from .oracle import HOLD, NORMAL, SAFE


class BusTrace(Background):
    """Frames of ``node`` on ``bus``: ``events`` [(t, 'sync'|'adc'|'dac'|'emcy', frame)] in arrival order."""

    join_s = 5.0

    def __init__(self, bus, node: int):
        self.bus, self.node = bus, node
        self.events: list = []
        self.lock = threading.Lock()
        super().__init__()

    def _loop(self) -> None:
        while not self.stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except Exception:           # the interface went down: the row counts that elsewhere
                time.sleep(0.01)
                continue
            if msg is None or msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                continue
            try:
                frame = fr.decode(msg.arbitration_id, bytes(msg.data))
            except FrameError:
                continue
            kind = type(frame).__name__.lower()
            if kind == "sync" or getattr(frame, "node", None) == self.node:
                with self.lock:
                    self.events.append((time.monotonic(), kind, frame))

    def snapshot(self) -> list:
        with self.lock:
            return list(self.events)

    def dacs(self) -> list:
        return [(t, f) for t, k, f in self.snapshot() if k == "dac"]


def mode_of(dac) -> int:
    return SAFE if dac.safe else HOLD if dac.held else NORMAL


def follow(gs, setpoint: float, events, tol: int = 1, restarts=()) -> dict:
    """Judge the DAC frames of ``events`` against the float law; ``restarts`` [(t, dac count applied)].

    A unit with no sample history (at the start, and after each restart) takes over at its first
    good sample from the DAC count that sample's ADC frame says the I/O node applies
    (:meth:`~faults.model.FloatLoop.resume`), or from rest when the frame reports none or the zero
    count. Returns ``{"dacs", "off": [(index, got, want, mode)], "max_dev", "outside"}``
    (``outside``: frames beyond the limits).
    """
    law, adc, fresh = FloatLoop(gs, setpoint), {}, True
    pending = sorted(restarts)
    out = {"dacs": 0, "off": [], "max_dev": 0, "outside": 0}
    for t, kind, f in events:
        while pending and pending[0][0] <= t:
            law, fresh = FloatLoop(gs, setpoint, pending.pop(0)[1]), True
            adc.clear()
        if kind == "adc":
            adc[f.sample] = None if f.sensor_fault or f.overrange else f
        elif kind == "dac":
            mode = mode_of(f)
            a = adc.get(f.sample)
            if mode == NORMAL and a is None:
                continue                    # a step on an ADC frame this recorder did not see: cannot judge
            if mode == NORMAL and fresh:
                if a.applied is not None and a.applied != gs.dac_zero:
                    law.resume(a.value, a.applied)
                fresh = False
            want = law.step(a.value) if mode == NORMAL else law.fault(mode == SAFE)
            dev = abs(f.value - want)
            out["dacs"] += 1
            out["max_dev"] = max(out["max_dev"], dev)
            out["outside"] += not gs.u_min <= f.value <= gs.u_max
            if dev > tol:
                out["off"].append((out["dacs"] - 1, f.value, want, mode))
                law.u, law.applied = f.value - gs.dac_zero, f.value - gs.dac_zero   # judge the next on its own
    return out
