"""The local unit's sample state machine: frames in, frames out, no I/O of its own.

A sample l opens with SYNC(l) and closes either with a valid ADC(l) frame (the loop
steps and DAC(l) goes out) or with ``expire()`` at its deadline (no valid frame: the
output is held, the model coasts). After ``fault_limit`` consecutive faulty samples
the unit drives its safe output and says so in an EMCY frame; the first good sample
after that resumes the velocity form from the safe output (bumpless) and clears it.

Gain sets and set-points staged from another thread (Zenoh) wait in ``inbox`` and are
applied only at a sample boundary, before the sample that first uses them.
"""
from __future__ import annotations

import collections
import queue
import threading
from dataclasses import dataclass, field

from contract import frames as fr
from contract.e2e import E2EReceiver, E2EStatus
from contract.errors import FrameError
from contract.gainset import GainSet
from contract.scaling import SETPOINT_SHIFT, setpoint_q

from . import loop
from .fixed import align

FAULT_KINDS = ("timeout", "crc", "repeated", "wrong_sequence", "length", "field", "unknown_id", "late",
               "sensor", "lost", "bus_error", "send_error", "rejected_gainset")


@dataclass
class Staged:
    """A gain set or set-point waiting for its sample boundary (``apply_at`` None: the next one)."""
    kind: str                      # "gainset" | "setpoint"
    value: object                  # GainSet | float (engineering units)
    apply_at: int | None = None
    token: object = None           # echoed in the ack (request id)


@dataclass
class Record:
    """What one sample did, for telemetry and traces."""
    sample: int
    y0: float
    adc: int | None
    dac: int
    mode: int
    version: int
    faults: dict = field(default_factory=dict)


class Unit:
    def __init__(self, gs: GainSet, node: int | None = None, *, fault_limit: int = 3, setpoint: float = 0.0,
                 max_delta: int = 3):
        self.node = fr.check_node(gs.node if node is None else node)
        if not isinstance(fault_limit, int) or fault_limit < 1:
            raise ValueError(f"fault_limit: expected an integer >= 1, found {fault_limit!r}")
        self.gs = gs
        self.fault_limit = fault_limit
        self.s = loop.init(gs)
        self.y0, self.y0_q16 = self._convert(setpoint)
        self._load_setpoint()
        self.adc_rx = E2EReceiver(fr.data_id(fr.ADC_BASE + self.node), max_delta)
        self.faults = dict.fromkeys(FAULT_KINDS, 0)
        self.consecutive = 0
        self.mode = fr.MODE_NORMAL
        self.open_sample = None        # sample number awaiting its ADC frame
        self.last_sample = -1          # last sample closed
        self.dac_counter = 0
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._reject_lock = threading.Lock()
        self.pending: list[Staged] = []
        self.acks = collections.deque()                  # (token, ok, version or reason, sample)
        self.records = collections.deque(maxlen=4096)    # telemetry ring buffer

    # -- staging (any thread) -------------------------------------------------------------
    def _convert(self, y0) -> tuple:
        """(y0, y0 in ADC counts Q16): the one float -> integer step, done at the edge."""
        return float(y0), setpoint_q(float(y0), self.gs.y_lsb, SETPOINT_SHIFT)

    def count_rejected(self) -> None:
        """Count a refused gain set; safe from any thread (the link's and the loop's)."""
        with self._reject_lock:
            self.faults["rejected_gainset"] += 1

    def stage(self, item: Staged) -> None:
        """Queue a gain set or set-point for its sample boundary (set-points converted here, not in the loop)."""
        if item.kind == "setpoint":
            item.value = self._convert(item.value)
        self.inbox.put(item)

    def _load_setpoint(self) -> None:
        loop.set_setpoint(self.s, align(self.y0_q16, SETPOINT_SHIFT, self.s.sX))

    # -- sample boundary ------------------------------------------------------------------
    def _boundary(self, l: int) -> None:
        while True:
            try:
                self.pending.append(self.inbox.get_nowait())
            except queue.Empty:
                break
        keep = []
        for item in self.pending:
            if item.apply_at is not None and item.apply_at > l:
                keep.append(item)
            elif item.kind == "gainset":
                self._apply_gainset(item, l)
            else:
                self.y0, self.y0_q16 = item.value
                self._load_setpoint()
                self.acks.append((item.token, True, self.y0, l))
        self.pending = keep

    def _apply_gainset(self, item: Staged, l: int) -> None:
        gs = item.value
        reason = None
        if gs.node != self.node:
            reason = f"gain set: for node {gs.node}, this unit is node {self.node}"
        elif gs.version <= self.gs.version:
            reason = f"gain set: version {gs.version} is not newer than the active version {self.gs.version}"
        elif (gs.adc_bits, gs.adc_zero, gs.dac_bits, gs.dac_zero) != (self.gs.adc_bits, self.gs.adc_zero,
                                                                      self.gs.dac_bits, self.gs.dac_zero):
            reason = "gain set: converter scaling differs from the running set (a gain file from another I/O setup)"
        if reason:
            self.count_rejected()
            self.acks.append((item.token, False, reason, l))
            return
        loop.switch(self.s, gs)
        self.gs = gs
        self._load_setpoint()
        self.acks.append((item.token, True, gs.version, l))

    # -- frames ---------------------------------------------------------------------------
    def _extend(self, s16: int) -> int:
        """The absolute sample number nearest the expected one with these low 16 bits."""
        expected = self.last_sample + 1
        l = (expected & ~0xFFFF) | s16
        if l - expected > 0x8000:
            l -= 0x10000
        elif expected - l > 0x8000:
            l += 0x10000
        return max(l, 0)

    def on_sync(self, sample: int) -> list:
        """SYNC(sample): close a sample still open (its ADC never came) and open this one."""
        out = []
        if self.open_sample is not None:
            out += self.expire()
        self.open_sample = self._extend(sample)
        return out

    def on_frame(self, arbitration_id: int, data: bytes) -> list:
        """Any received frame; returns the frames to send. Never raises on bad input."""
        try:
            kind, node = fr.kind_of(arbitration_id)
        except FrameError:
            self.faults["unknown_id"] += 1
            return []
        if kind == "sync":
            try:
                return self.on_sync(fr.decode(arbitration_id, data).sample)
            except FrameError as exc:
                self.faults[exc.kind if exc.kind in self.faults else "field"] += 1
                return []
        if kind != "adc" or node != self.node:
            return []                  # another node's or another kind of traffic: not ours
        try:
            frame = fr.decode(arbitration_id, data, check_crc=False)
        except FrameError as exc:
            self.faults[exc.kind] += 1
            return []
        status = self.adc_rx.check(data)
        if status is E2EStatus.WRONG_CRC:
            self.faults["crc"] += 1
            return []
        if status is E2EStatus.REPEATED:
            self.faults["repeated"] += 1
            return []
        if status is E2EStatus.WRONG_SEQUENCE:
            self.faults["wrong_sequence"] += 1
            return []
        if status is E2EStatus.OK_SOME_LOST:
            self.faults["lost"] = self.adc_rx.lost
        if self.open_sample is None:
            self.open_sample = self._extend(frame.sample)   # no SYNC seen (e.g. SYNC lost): the frame opens it
        if frame.sample != self.open_sample & 0xFFFF:
            self.faults["late"] += 1
            return []
        if frame.sensor_fault or frame.overrange or frame.value > (1 << self.gs.adc_bits) - 1:
            self.faults["sensor"] += 1
            return self.expire()
        return self._step(frame.value)

    def _step(self, adc: int) -> list:
        l = self.open_sample
        self._boundary(l)
        out = []
        if self.mode == fr.MODE_SAFE:
            out.append(self._emcy(fr.EMCY_NO_ERROR))
        self.mode = fr.MODE_NORMAL
        self.consecutive = 0
        dac = loop.step(self.s, adc)
        out.append(self._dac(dac, l))
        self._close(l, adc, dac)
        return out

    def expire(self) -> list:
        """The open sample's deadline passed with no valid ADC frame: hold (or go safe)."""
        l = self.open_sample
        if l is None:
            return []
        self._boundary(l)
        self.faults["timeout"] += 1
        self.consecutive += 1
        out = []
        if self.consecutive >= self.fault_limit:
            if self.mode != fr.MODE_SAFE:
                loop.hold(self.s, self.s.u_safe)
                out.append(self._emcy(fr.EMCY_SAFE_OUTPUT, mode=fr.MODE_SAFE))
            self.mode = fr.MODE_SAFE
        else:
            self.mode = fr.MODE_HOLD
        loop.coast(self.s)
        dac = self.s.dac_prev + self.s.dac_zero
        out.append(self._dac(dac, l))
        self._close(l, None, dac)
        return out

    def _close(self, l, adc, dac):
        self.open_sample = None
        self.last_sample = l
        self.records.append(Record(l, self.y0, adc, dac, self.mode, self.gs.version, dict(self.faults)))

    def _dac(self, dac: int, l: int) -> tuple:
        frame = fr.Dac(node=self.node, value=dac, sample=l & 0xFFFF, counter=self.dac_counter,
                       safe=self.mode == fr.MODE_SAFE, held=self.mode == fr.MODE_HOLD,
                       saturated=self.s.u_q in (self.s.u_min_q, self.s.u_max_q), version=self.gs.version & 0xFFFF)
        self.dac_counter = (self.dac_counter + 1) & 0x0F
        return fr.encode(frame)

    def _emcy(self, code: int, mode: int | None = None) -> tuple:
        return fr.encode(fr.Emergency(node=self.node, code=code, register=0x11 if code else 0,
                                      faults=sum(self.faults.values()), sample=(self.open_sample or 0) & 0xFFFF,
                                      mode=self.mode if mode is None else mode))

    def heartbeat(self) -> tuple:
        return fr.encode(fr.Heartbeat(node=self.node, state=fr.NMT_OPERATIONAL))
