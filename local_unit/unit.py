"""The local unit's sample state machine: frames in, frames out, no I/O of its own.

A sample l opens with SYNC(l) and closes once, with one DAC frame: on a valid ADC(l) the
loop steps; at ``expire()`` (its deadline) or on a sensor-fault ADC(l) the output is held
and the model coasts. After ``fault_limit`` consecutive faulty samples the unit drives
its safe output (EMCY 0xFF10); the first good sample resumes the velocity form from it
(bumpless) with EMCY 0x0000 in mode normal.

Sample numbers only move forward: a SYNC or ADC frame not ahead of the open (or last)
sample by less than ``SAMPLE_WINDOW`` (:func:`contract.frames.sample_ahead`) is counted
``late`` and dropped, so it never steps a sample again nor moves a staged ``apply_at``;
``RESYNC_SYNCS`` such SYNCs in sequence (a restarted producer) are followed, forward. An
ADC frame is checked by identifier, length, CRC, reserved fields, sample number (``late``, or
``repeated`` for a copy of the last frame taken), then E2E counter; only a frame for its sample takes
the counter, whose window follows the outage (:class:`contract.e2e.E2EReceiver`, ``span`` = samples since the last one).
With no sample history (started, or restarted from its store) the unit takes u(l-1)
from the first valid ADC frame's applied DAC (:func:`loop.hold`), not the zero count.

Gain sets, set-points and modes staged from another thread (Zenoh) wait in ``inbox`` and are
applied only at a sample boundary, before the sample that first uses them. A manual mode
(:mod:`local_unit.manual`) drives a given output with the observer running, until auto, and
holds it once its lease runs out; ADC loss in manual holds and goes safe as in auto. Each one
applied or refused leaves an :class:`AckRecord` (codes, never prose) in ``acks``; a
refused gain set is also an EMCY 0xFF20 at the next boundary.

State is fixed in size: fault counters in an int32 array indexed by :class:`Fault`, a
bounded ack queue, a preallocated ring of records, a box of ``STAGE_CAPACITY`` staged items.
"""
from __future__ import annotations

import dataclasses
import threading

from contract import frames as fr
from contract.e2e import E2EReceiver, E2EStatus
from contract.errors import FrameError
from contract.gainset import GainSet
from contract.reasons import Reason
from contract.scaling import setpoint_q, setpoint_value

from . import loop, payloads
from .faults import FAULT_KINDS, Fault, FaultCounts, bump, new_counters
from .fixed import INT32_MAX
from .manual import Manual
from .rings import AckQueue, RecordRing, StageBox
from .staged import AckRecord, Control, Record, Staged, StageKind, refusal

__all__ = ["Unit", "Staged", "StageKind", "Control", "AckRecord", "Record", "Fault", "FAULT_KINDS"]

STAGE_CAPACITY = 8        # staged items waiting for their boundary (a full box refuses the next)
ACK_CAPACITY = 8          # ack records the link has not popped yet
RECORD_CAPACITY = 4096    # closed samples kept for telemetry and traces
FAULT_LIMIT_MAX = 255     # consecutive faulty samples are counted in a byte
RESYNC_SYNCS = 3          # past SYNCs in sequence after which a restarted producer is followed
_MODE_BITS = 2            # a record's mode byte: the fault mode, the Control code above it

_FRAME_FAULT = {"id": Fault.UNKNOWN_ID, "length": Fault.LENGTH, "crc": Fault.CRC, "field": Fault.FIELD}
_E2E_FAULT = {E2EStatus.WRONG_CRC: Fault.CRC, E2EStatus.REPEATED: Fault.REPEATED,
              E2EStatus.WRONG_SEQUENCE: Fault.WRONG_SEQUENCE}


class Unit:
    """One loop's chip: give it frames (:meth:`on_frame`), deadlines (:meth:`expire`), staged items.

    Public state read by the edges: ``node``, ``gs`` (the active :class:`GainSet`), ``mode``,
    ``last_sample``, ``open_sample``, ``y0`` (set-point in force, engineering units), ``y0_q16``,
    ``manual`` (:class:`~local_unit.manual.Manual`: ``control``, the manual count, the lease),
    ``faults`` (counters by name), ``acks`` (:class:`~local_unit.rings.AckQueue` of
    :class:`AckRecord`), ``records`` (:class:`~local_unit.rings.RecordRing` of :class:`Record`),
    ``inbox`` (:class:`~local_unit.rings.StageBox` of the staged items not yet applied).
    """

    def __init__(self, gs: GainSet, node: int | None = None, *, fault_limit: int = 3, setpoint: float = 0.0,
                 max_delta: int = 3, records: int = RECORD_CAPACITY, acks: int = ACK_CAPACITY):
        self.node = fr.check_node(gs.node if node is None else node)
        if isinstance(fault_limit, bool) or not isinstance(fault_limit, int) or not 1 <= fault_limit <= FAULT_LIMIT_MAX:
            bound = f"<= {FAULT_LIMIT_MAX}" if isinstance(fault_limit, int) and fault_limit > 1 else ">= 1"
            raise ValueError(f"fault_limit: expected an integer {bound}, found {fault_limit!r}")
        self.gs = gs
        self.fault_limit = fault_limit
        self.s = loop.LoopQ31()
        loop.init(self.s, gs)
        self.y0 = float(setpoint)
        self.y0_q16 = setpoint_q(self.y0, gs.y_lsb)
        loop.load_setpoint(self.s, self.y0_q16)
        self.adc_rx = E2EReceiver(fr.data_id(fr.ADC_BASE + self.node), max_delta)
        self._faults = new_counters()
        self.faults = FaultCounts(self._faults)
        self._rejected_seen = 0        # rejected_gainset count already told in an EMCY
        self._reject_lock = threading.Lock()
        self.consecutive = 0
        self.mode = fr.MODE_NORMAL
        self.manual = Manual()
        self.open_sample = None        # sample number awaiting its ADC frame
        self.last_sample = -1          # last sample closed
        self._adc_sample = None        # sample of the last accepted ADC frame (the E2E span counts from it)
        self._fresh = True             # no ADC frame taken yet: the first one gives u(l-1)
        self._resync_s16, self._resync_run = 0, 0   # past SYNCs in sequence (a restarted producer)
        self.dac_counter = 0
        self.inbox = StageBox(STAGE_CAPACITY)
        self.acks = AckQueue(acks)
        self.records = RecordRing(records, len(Fault), self._record)

    # -- counters (count: the loop's thread; count_rejected: any) and reading (any thread) ---
    def count(self, fault: Fault) -> None:
        """Count one ``fault`` (the CAN edge counts bus and send errors here)."""
        bump(self._faults, fault)

    def count_rejected(self) -> None:
        """Count a refused gain set; safe from any thread (the link's and the loop's)."""
        with self._reject_lock:
            bump(self._faults, Fault.REJECTED_GAINSET)

    def fault_counts(self) -> dict:
        """``{name: count}`` of the fault counters that are not zero."""
        return self.faults.nonzero()

    def latest(self) -> Record | None:
        """The newest sample's record, or None before the first sample closed."""
        return self.records.latest()

    @property
    def control(self) -> Control:
        """Who sets the output now (:class:`Control`)."""
        return self.manual.control

    def _record(self, sample, setpoint, adc, dac, mode, version, faults) -> Record:
        y0 = self.y0 if setpoint == self.y0_q16 else setpoint_value(setpoint, self.gs.y_lsb)
        return Record(sample, y0, None if adc < 0 else adc, dac, mode & ((1 << _MODE_BITS) - 1), version,
                      dict(zip(FAULT_KINDS, faults)), mode >> _MODE_BITS)

    # -- staging (any thread) -------------------------------------------------------------
    def stage(self, item: Staged) -> None:
        """Queue a gain set, set-point or mode for its sample boundary.

        A set-point becomes its integer form here (:func:`contract.scaling.setpoint_q`), a
        manual output its DAC count (the gain set's DAC converter), never in the loop. With ``STAGE_CAPACITY`` items already waiting the item is refused at once:
        an :class:`AckRecord` with ``Reason.REJECTED`` (a gain set is also counted).
        """
        if item.kind is StageKind.SETPOINT:
            y0 = float(item.value)
            item = dataclasses.replace(item, value=y0, q16=setpoint_q(y0, self.gs.y_lsb))
        elif item.kind is StageKind.MODE and item.value is not None:
            item = dataclasses.replace(item, dac=payloads.dac(self.gs).to_counts(item.value))
        if not self.inbox.put(item):
            if item.kind is StageKind.GAINSET:
                self.count_rejected()
            self.acks.push(AckRecord(item.token, False, Reason.REJECTED, 0, self.last_sample))

    # -- sample boundary ------------------------------------------------------------------
    def _boundary(self, l: int) -> list:
        """Apply what is due at sample ``l``; an EMCY 0xFF20 if a gain set was refused since the last one."""
        item = self.inbox.take_due(l)
        while item is not None:
            if item.kind is StageKind.GAINSET:
                self._apply_gainset(item, l)
            elif item.kind is StageKind.MODE:
                self.acks.push(AckRecord(item.token, True, Reason.NONE, self.manual.apply(self.s, item), l))
            else:
                self._apply_setpoint(item, l)
            item = self.inbox.take_due(l)
        rejected = self._faults[Fault.REJECTED_GAINSET]
        if rejected == self._rejected_seen:
            return []
        self._rejected_seen = rejected
        return [self._emcy(fr.EMCY_GAINSET_REJECTED)]

    def _apply_gainset(self, item: Staged, l: int) -> None:
        gs = item.value
        reason, found = refusal(gs, self.node, self.gs)
        if reason is not Reason.NONE:
            self.count_rejected()
            self.acks.push(AckRecord(item.token, False, reason, found, l))
            return
        loop.switch(self.s, gs)
        self.gs = gs
        loop.load_setpoint(self.s, self.y0_q16)
        self.acks.push(AckRecord(item.token, True, Reason.NONE, gs.version, l))

    def _apply_setpoint(self, item: Staged, l: int) -> None:
        self.y0, self.y0_q16 = item.value, item.q16
        loop.load_setpoint(self.s, self.y0_q16)
        self.acks.push(AckRecord(item.token, True, Reason.NONE, self.y0_q16, l))

    # -- frames ---------------------------------------------------------------------------
    def _producer_restarted(self, s16: int) -> bool:
        """Count a past SYNC; True once ``RESYNC_SYNCS`` of them came in sequence."""
        in_sequence = self._resync_run > 0 and s16 == (self._resync_s16 + 1) & 0xFFFF
        self._resync_run = self._resync_run + 1 if in_sequence else 1
        self._resync_s16 = s16
        return self._resync_run >= RESYNC_SYNCS

    def on_sync(self, sample: int) -> list:
        """SYNC(sample): close a sample still open (its ADC never came) and open this one.

        The open sample's SYNC again changes nothing; a past sample's is counted ``late``, unless
        ``RESYNC_SYNCS`` came in sequence (a restarted producer): that one opens a sample, forward.
        """
        opened = self.open_sample
        if opened is not None and sample == opened & 0xFFFF:
            return []
        ref = self.last_sample if opened is None else opened
        l = fr.sample_ahead(ref, sample)
        if l is None:
            if not self._producer_restarted(sample):
                self.count(Fault.LATE)
                return []
            l = fr.extend_sample(ref, sample)
            self.adc_rx.reset()                        # a restarted I/O node's counter starts over too
            self._adc_sample = None
        self._resync_run = 0
        out = self.expire() if opened is not None else []
        self.open_sample = l
        return out

    def on_frame(self, arbitration_id: int, data: bytes) -> list:
        """Any received frame; returns the frames to send. Never raises on bad input."""
        try:
            kind, node = fr.kind_of(arbitration_id)
        except FrameError:
            self.count(Fault.UNKNOWN_ID)
            return []
        if kind != "sync" and (kind != "adc" or node != self.node):
            return []                  # another node's or another kind of traffic: not ours
        try:
            frame = fr.decode(arbitration_id, data)     # the CRC before the reserved fields
        except FrameError as exc:
            self.count(_FRAME_FAULT[exc.kind])
            return []
        if kind == "sync":
            return self.on_sync(frame.sample)
        return self._on_adc(frame, data)

    def _sample_of(self, s16: int) -> int | None:
        """The sample an ADC frame closes: the open one, or the next (SYNC lost); None: another, past."""
        if self.open_sample is not None:
            return self.open_sample if s16 == self.open_sample & 0xFFFF else None
        return fr.sample_ahead(self.last_sample, s16)

    def _on_adc(self, frame: fr.Adc, data: bytes) -> list:
        """An ADC frame of this node with a good CRC: E2E counter and sample number, then step or hold."""
        l = self._sample_of(frame.sample)
        if l is None:                  # a past sample's: late; a copy of the last frame taken: repeated
            last = self._adc_sample
            again = last is not None and frame.sample == last & 0xFFFF and frame.counter == self.adc_rx.last
            self.count(Fault.REPEATED if again else Fault.LATE)
            return []
        span = 1 if self._adc_sample is None else l - self._adc_sample
        status = self.adc_rx.classify(data, span)
        fault = _E2E_FAULT.get(status)
        if fault is not None:
            if status is E2EStatus.WRONG_SEQUENCE:
                self.adc_rx.resync(data)
            self.count(fault)
            return []
        self.adc_rx.accept(data, span)
        self._faults[Fault.LOST] = min(self.adc_rx.lost, INT32_MAX)
        self._adc_sample, self.open_sample, self._resync_run = l, l, 0
        good = not (frame.sensor_fault or frame.overrange or frame.value > (1 << self.gs.adc_bits) - 1)
        if self._fresh:
            self._take_over(frame, good)
        return self._step(frame.value) if good else self._faulty(Fault.SENSOR)

    def _take_over(self, frame: fr.Adc, good: bool) -> None:
        """No sample history yet: start from the DAC count the I/O node applies (bumpless restart).

        None, or the zero count (held before any DAC frame): from rest, as a fresh start always was.
        Otherwise :func:`loop.resume`; with no valid measurement yet, the output only (:func:`loop.hold`).
        """
        if frame.applied is None or frame.applied == self.gs.dac_zero:
            self._fresh = False
        elif good:
            loop.resume(self.s, frame.value, frame.applied)
            self._fresh = False
        else:
            loop.hold(self.s, frame.applied)

    def _step(self, adc: int) -> list:
        l = self.open_sample
        out = self._boundary(l)
        if self.mode == fr.MODE_SAFE:
            out.append(self._emcy(fr.EMCY_NO_ERROR, mode=fr.MODE_NORMAL))
        self.mode = fr.MODE_NORMAL
        self.consecutive = 0
        dac = loop.step(self.s, adc) if self.manual.auto else self.manual.output(self.s, adc)
        out.append(self._dac(dac, l))
        self._close(l, adc, dac)
        return out

    def expire(self) -> list:
        """The open sample's deadline passed with no valid ADC frame: hold (or go safe)."""
        return self._faulty(Fault.TIMEOUT)

    def _faulty(self, fault: Fault) -> list:
        """Close the open sample with no valid measurement (counted once, as ``fault``): hold or go safe."""
        l = self.open_sample
        if l is None:
            return []
        out = self._boundary(l)
        self.count(fault)
        loop.coast(self.s)             # x(l) from u(l-1), the output the plant had, before any safe output
        if self.consecutive < self.fault_limit:
            self.consecutive += 1
        if self.consecutive >= self.fault_limit:
            if self.mode != fr.MODE_SAFE:
                loop.hold(self.s, self.s.u_safe)
                self.manual.on_safe(self.s.dac_prev + self.s.dac_zero)
                out.append(self._emcy(fr.EMCY_SAFE_OUTPUT, mode=fr.MODE_SAFE))
            self.mode = fr.MODE_SAFE
        else:
            self.mode = fr.MODE_HOLD
        dac = self.s.dac_prev + self.s.dac_zero
        out.append(self._dac(dac, l))
        self._close(l, None, dac)
        return out

    def _close(self, l: int, adc: int | None, dac: int) -> None:
        self.open_sample = None
        self.last_sample = l
        mode = self.mode | (self.manual.control << _MODE_BITS)
        self.records.write(l, self.y0_q16, -1 if adc is None else adc, dac, mode, self.gs.version, self._faults)
        if self.manual.tick():
            self.count(Fault.LEASE)

    def _dac(self, dac: int, l: int) -> tuple:
        s = self.s
        frame = fr.Dac(node=self.node, value=dac, sample=l & 0xFFFF, counter=self.dac_counter,
                       safe=self.mode == fr.MODE_SAFE, held=self.mode == fr.MODE_HOLD,
                       saturated=s.u_q == s.u_min_q or s.u_q == s.u_max_q, version=self.gs.version & 0xFFFF)
        self.dac_counter = (self.dac_counter + 1) & 0x0F
        return fr.encode(frame)

    def _emcy(self, code: int, mode: int | None = None) -> tuple:
        return fr.encode(fr.Emergency(node=self.node, code=code, register=0x11 if code else 0,
                                      faults=sum(self._faults), sample=(self.open_sample or 0) & 0xFFFF,
                                      mode=self.mode if mode is None else mode))

    def heartbeat(self) -> tuple:
        return fr.encode(fr.Heartbeat(node=self.node, state=fr.NMT_OPERATIONAL))
