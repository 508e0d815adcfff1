"""The frame contract as an oracle: what the unit must do with each frame, written from docs/protocol.md.

Nothing here calls the unit's code or ``contract.frames``/``contract.e2e``: the CRC is computed
bit by bit, the frames are packed by hand, and :class:`ExpectedUnit` is the sample state machine
the issue asks for (forward-only samples, the sample checked before the alive counter: a frame
of a past sample is ``late``, only a copy of the last frame taken is ``repeated``; an E2E
window that follows the outage, the CRC checked before reserved bits, a sensor fault counted
once). Its faults are counted by the names of the unit's JSON counters.

Frames (CiA 301/401 ids, node 1..127, little-endian): SYNC 0x080 (2 bytes, sample u16);
ADC 0x280+node (8 bytes: crc, counter | status, value u16, sample u16, applied u16), status
bit 4 overrange, bit 5 sensor fault, bit 6 "applied" valid (the DAC count the I/O node applies,
else bytes 6-7 are zero), bit 7 reserved; DAC 0x300+node (8 bytes: crc,
counter | status, value u16, sample u16, version u16), status bit 4 safe, bit 5 held;
EMCY 0x080+node (8 bytes: code u16, register, faults u16, sample u16, mode); heartbeat
0x700+node (1 byte). E2E: CRC-8 SAE J1850 over (data id low, data id high, bytes 1..7),
data id 0xD000 | cob id.
"""
from __future__ import annotations

import struct
from collections import Counter

from .model import FloatLoop

SYNC_ID, EMCY_BASE, ADC_BASE, DAC_BASE, HB_BASE = 0x080, 0x080, 0x280, 0x300, 0x700
DLC = {"sync": 2, "emcy": 8, "adc": 8, "dac": 8, "heartbeat": 1}
WINDOW = 0x8000                 # a sample number this far ahead of the last closed one is a past one
ADC_RESERVED = 0x80             # the status bit the ADC frame keeps reserved
ADC_APPLIED = 0x40              # bytes 6-7 carry the applied DAC count (zero without this bit)
NORMAL, HOLD, SAFE = 0, 1, 2
EMCY_SAFE, EMCY_RECOVERED = 0xFF10, 0x0000


def _remote_kind() -> str:
    """The counter a remote frame on an id the unit reads goes under: ``remote`` if the unit's JSON
    counters name one (the names are the contract, ``local_unit.faults.FAULT_KINDS``), else ``field``
    (a frame outside the contract)."""
    from local_unit.faults import FAULT_KINDS
    return "remote" if "remote" in FAULT_KINDS else "field"


REMOTE_KIND = _remote_kind()


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850, bit by bit (poly 0x1D, init 0xFF, xor-out 0xFF); 0x4B for b"123456789"."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(cob_id: int, data: bytes) -> int:
    did = 0xD000 | cob_id
    return crc8_j1850(bytes((did & 0xFF, did >> 8)) + bytes(data[1:]))


def pdo(cob_id: int, counter: int, status: int, value: int, sample: int, extra: int = 0) -> bytes:
    """A protected 8-byte PDO with its CRC computed here."""
    body = bytearray(struct.pack("<BBHHH", 0, (status & 0xF0) | (counter & 0x0F), value & 0xFFFF,
                                 sample & 0xFFFF, extra & 0xFFFF))
    body[0] = e2e_crc(cob_id, body)
    return bytes(body)


def sync(sample: int) -> tuple[int, bytes]:
    return SYNC_ID, struct.pack("<H", sample & 0xFFFF)


def classify_id(cob_id: int) -> tuple[str | None, int]:
    """(kind, node) of a standard id of the contract; (None, 0) for any other id."""
    if cob_id == SYNC_ID:
        return "sync", 0
    for kind, base in (("emcy", EMCY_BASE), ("adc", ADC_BASE), ("dac", DAC_BASE), ("heartbeat", HB_BASE)):
        if 1 <= cob_id - base <= 127:
            return kind, cob_id - base
    return None, 0


def read_output(cob_id: int, data: bytes) -> tuple | None:
    """An output frame of the unit as data: ('dac', value, sample16, mode, version, counter, crc_ok),
    ('emcy', code, mode), ('heartbeat',) or None for anything else."""
    kind, _ = classify_id(cob_id)
    if kind == "dac" and len(data) == 8:
        _, cs, value, sample, version = struct.unpack("<BBHHH", data)
        mode = SAFE if cs & 0x10 else HOLD if cs & 0x20 else NORMAL
        return "dac", value, sample, mode, version, cs & 0x0F, data[0] == e2e_crc(cob_id, data)
    if kind == "emcy" and len(data) == 8:
        code, _, _, _, mode = struct.unpack("<HBHHB", data)
        return "emcy", code, mode
    if kind == "heartbeat":
        return ("heartbeat",)
    return None


class ExpectedUnit:
    """What one unit must count and send, frame by frame (see the module text).

    ``on_frame`` / ``expire`` return ``(faults, out)``: a Counter of fault names and the
    expected output as ``[('emcy', code, mode), ('dac', count, sample16, mode)]``; the DAC
    counts come from :class:`~faults.model.FloatLoop`.
    """

    def __init__(self, gs, setpoint: float = 0.0, fault_limit: int = 3, dac: int | None = None):
        self.node, self.fault_limit = gs.node, fault_limit
        self.adc_id = ADC_BASE + gs.node
        self.adc_max = (1 << gs.adc_bits) - 1
        self.model = FloatLoop(gs, setpoint, dac)
        self.last, self.open = -1, None
        self.ctr, self.ctr_sample = None, None      # the alive counter last accepted, and its sample
        self.consecutive, self.mode = 0, NORMAL

    def adopt(self, unit) -> None:
        """Take over the unit's state after a difference was counted, so one fault is counted once.

        Reads the sample state (``last_sample``, ``open_sample``, ``mode``, ``consecutive``, the ADC
        receiver's counter) and the loop struct (``xhat``, ``u_q``, ``dac_prev``) of
        :class:`local_unit.unit.Unit`; what a unit does not have is left as it is.
        """
        self.last = getattr(unit, "last_sample", self.last)
        self.open = getattr(unit, "open_sample", self.open)
        self.mode = getattr(unit, "mode", self.mode)
        self.consecutive = getattr(unit, "consecutive", self.consecutive)
        rx = getattr(unit, "adc_rx", None)
        if rx is not None and getattr(rx, "last", None) is not None:
            taken = getattr(unit, "_adc_sample", None)          # the sample of the frame whose counter it holds
            self.ctr, self.ctr_sample = rx.last, self.last if taken is None else taken
        s, m, gs = getattr(unit, "s", None), self.model, unit.gs
        if s is not None:
            m.xhat = [s.xhat[i] / 2 ** gs.sX for i in range(m.n)]
            m.u = s.u_q / 2 ** gs.sU
            m.applied = s.dac_prev

    def forward(self, s16: int) -> int:
        return self.last + 1 + ((s16 - self.last - 1) & 0xFFFF)

    def past(self, n: int) -> bool:
        return self.last >= 0 and n - self.last > WINDOW

    @property
    def gap(self) -> int | None:
        """Samples from the last accepted ADC frame to the open sample (None: no such frame)."""
        return None if self.ctr_sample is None or self.open is None else self.open - self.ctr_sample

    def on_message(self, cob_id: int, data: bytes, *, extended=False, remote=False, error=False):
        """Any frame off the bus (the node's view: error, remote and extended frames too)."""
        if error:
            return Counter(bus_error=1), []
        if extended:
            return Counter(unknown_id=1), []
        kind, node = classify_id(cob_id)
        if remote:
            return (Counter({REMOTE_KIND: 1}) if kind == "sync" or cob_id == self.adc_id else Counter()), []
        return self.on_frame(cob_id, data)

    def on_frame(self, cob_id: int, data: bytes):
        """A standard data frame (the unit's frame interface)."""
        kind, node = classify_id(cob_id)
        if kind is None:
            return Counter(unknown_id=1), []
        if kind != "sync" and cob_id != self.adc_id:
            return Counter(), []
        if len(data) != DLC[kind]:
            return Counter(length=1), []
        if kind == "sync":
            return self._sync(struct.unpack("<H", data)[0])
        return self._adc(data)

    def _sync(self, s16: int):
        if self.open is not None and s16 == self.open & 0xFFFF:
            return Counter(), []
        if self.past(self.forward(s16)):
            return Counter(late=1), []
        faults, out = self.expire() if self.open is not None else (Counter(), [])
        self.open = self.forward(s16)
        return faults, out

    def _adc(self, data: bytes):
        if data[0] != e2e_crc(self.adc_id, data):
            return Counter(crc=1), []
        _, cs, value, s16, applied = struct.unpack("<BBHHH", data)
        status, ctr = cs & 0xF0, cs & 0x0F
        if status & ADC_RESERVED or (applied and not status & ADC_APPLIED):
            return Counter(field=1), []
        n = self.forward(s16) if self.open is None else self.open
        if (self.open is None and self.past(n)) or (self.open is not None and s16 != self.open & 0xFFFF):
            again = self.ctr_sample is not None and (s16, ctr) == (self.ctr_sample & 0xFFFF, self.ctr)
            return Counter(repeated=1) if again else Counter(late=1), []   # a copy of the last frame taken
        if self.ctr is not None:
            delta = (ctr - self.ctr) & 0x0F
            if delta == 0:
                return Counter(repeated=1), []
            if delta > max(3, n - self.ctr_sample):
                self.ctr = ctr                      # resynchronised: the next in-sequence frame is fine
                return Counter(wrong_sequence=1), []
        self.ctr, self.ctr_sample, self.open = ctr, n, n
        if status & 0x30 or value > self.adc_max:
            return Counter(sensor=1), self._close_faulty()
        return Counter(), self._step(value)

    def expire(self):
        """The open sample's deadline passed."""
        if self.open is None:
            return Counter(), []
        return Counter(timeout=1), self._close_faulty()

    def _close_faulty(self) -> list:
        out, l = [], self.open
        self.consecutive = min(self.consecutive + 1, self.fault_limit)
        if self.consecutive >= self.fault_limit:
            if self.mode != SAFE:
                out.append(("emcy", EMCY_SAFE, SAFE))
            self.mode = SAFE
        else:
            self.mode = HOLD
        dac = self.model.fault(self.mode == SAFE)
        out.append(("dac", dac, l & 0xFFFF, self.mode))
        self.last, self.open = l, None
        return out

    def _step(self, value: int) -> list:
        out, l = [], self.open
        if self.mode == SAFE:
            out.append(("emcy", EMCY_RECOVERED, NORMAL))
        self.mode, self.consecutive = NORMAL, 0
        out.append(("dac", self.model.step(value), l & 0xFFFF, NORMAL))
        self.last, self.open = l, None
        return out
