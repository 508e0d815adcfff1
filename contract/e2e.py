"""End-to-end protection of the PDOs, after AUTOSAR E2E profiles 1/11 (DataIDMode "both").

Byte 0 of a protected frame is the CRC, the low nibble of byte 1 an alive counter
0..15 (wrapping). The CRC is CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF,
no reflection; check value 0x4B for b"123456789") over

    data_id & 0xFF, data_id >> 8, data[1], ..., data[len-1]

The 16-bit data id is never sent: a frame that lands on the wrong identifier, or is
built for another node, fails its CRC. :class:`E2EReceiver` tells apart what the
profiles call OK, REPEATED, OK_SOME_LOST, WRONG_SEQUENCE and WRONG_CRC.
"""
from __future__ import annotations

from enum import Enum

_POLY = 0x1D
LOST_MAX = (1 << 31) - 1      # the receiver's lost-frame count saturates here (an int32 on the chip)


def _table():
    t = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ _POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        t.append(c)
    return bytes(t)


_TABLE = _table()


def crc8_j1850(data: bytes, crc: int = 0xFF) -> int:
    """CRC-8 SAE J1850 of ``data`` (init 0xFF, xor-out 0xFF)."""
    for b in data:
        crc = _TABLE[crc ^ b]
    return crc ^ 0xFF


def frame_crc(data_id: int, data: bytes) -> int:
    """The E2E CRC of a frame: over the data id (low, high) and every byte but byte 0."""
    return crc8_j1850(bytes((data_id & 0xFF, (data_id >> 8) & 0xFF)) + bytes(data[1:]))


def protect(data_id: int, data: bytearray, counter: int) -> bytearray:
    """Write ``counter`` (mod 16) into byte 1's low nibble and the CRC into byte 0."""
    data[1] = (data[1] & 0xF0) | (counter & 0x0F)
    data[0] = frame_crc(data_id, data)
    return data


class E2EStatus(str, Enum):
    INITIAL = "initial"              # first frame seen: accepted
    OK = "ok"                        # counter advanced by one: accepted
    OK_SOME_LOST = "some_lost"       # counter advanced within the window, frames lost: accepted, losses counted
    REPEATED = "repeated"            # same counter again: rejected
    WRONG_SEQUENCE = "wrong_sequence"  # counter jumped beyond the window: rejected
    WRONG_CRC = "wrong_crc"          # CRC mismatch: rejected

    @property
    def accepted(self) -> bool:
        return self in (E2EStatus.INITIAL, E2EStatus.OK, E2EStatus.OK_SOME_LOST)


COUNTER_SPAN = 16             # a 4-bit counter tells at most 15 lost frames apart


class E2EReceiver:
    """The receiving side's check of one protected data id.

    ``span`` is how many frames the sender has sent since the last accepted one, as far
    as the receiver knows (1 by default; the unit passes the samples since the last
    accepted frame, so a frame after k missed samples has ``span`` = k + 1). The window
    of accepted counter jumps follows it: a jump ``delta`` = (counter - last) mod 16 is

    * REPEATED if it is 0 and the window is under 16,
    * accepted if 1 <= delta <= max(``max_delta``, ``span``), or always once that
      window reaches 16 (the counter can no longer tell): ``span`` - 1 frames lost when
      the counter agrees with the span (delta = span mod 16, or span >= 16), else
      delta - 1,
    * WRONG_SEQUENCE beyond it.

    :meth:`classify` looks without changing anything; :meth:`accept` takes an accepted
    frame's counter. :meth:`check` does both, and a WRONG_SEQUENCE frame resynchronises
    the counter (the next in-sequence frame is OK), as the profiles' ``SyncCounter``
    does with a window of one frame. A receiver that must check more than the counter
    before it takes a frame (the unit: its sample number) classifies first, accepts after.
    """

    def __init__(self, data_id: int, max_delta: int = 3):
        if isinstance(max_delta, bool) or not isinstance(max_delta, int) or not 1 <= max_delta <= 14:
            raise ValueError(f"max_delta: expected 1..14, found {max_delta!r}")
        self.data_id = data_id
        self.max_delta = max_delta
        self.last = None
        self.lost = 0

    @staticmethod
    def _span(span) -> int:
        if isinstance(span, bool) or not isinstance(span, int) or span < 1:
            raise ValueError(f"span: expected an integer >= 1, found {span!r}")
        return span

    def classify(self, data: bytes, span: int = 1) -> E2EStatus:
        """The status of one received payload if ``span`` frames were due; the state does not change."""
        span = self._span(span)
        if len(data) < 2 or data[0] != frame_crc(self.data_id, data):
            return E2EStatus.WRONG_CRC
        if self.last is None:
            return E2EStatus.INITIAL
        delta = ((data[1] & 0x0F) - self.last) & 0x0F
        window = max(self.max_delta, span)
        if window < COUNTER_SPAN:
            if delta == 0:
                return E2EStatus.REPEATED
            if delta > window:
                return E2EStatus.WRONG_SEQUENCE
        return E2EStatus.OK if self._lost(delta, span) == 0 else E2EStatus.OK_SOME_LOST

    @staticmethod
    def _lost(delta: int, span: int) -> int:
        return span - 1 if span >= COUNTER_SPAN or delta == span else delta - 1

    def accept(self, data: bytes, span: int = 1) -> None:
        """Take the counter of a payload :meth:`classify` accepted (same ``span``), counting the frames lost."""
        span = self._span(span)
        ctr = data[1] & 0x0F
        if self.last is not None:
            self.lost = min(self.lost + self._lost((ctr - self.last) & 0x0F, span), LOST_MAX)
        self.last = ctr

    def resync(self, data: bytes) -> None:
        """Take the counter of a WRONG_SEQUENCE payload, losing nothing: the next in-sequence frame is OK."""
        self.last = data[1] & 0x0F

    def reset(self) -> None:
        """Forget the counter (a sender that restarted): the next frame is INITIAL. ``lost`` is kept."""
        self.last = None

    def check(self, data: bytes, span: int = 1) -> E2EStatus:
        """Classify one payload and take its counter if accepted (resynchronise if WRONG_SEQUENCE)."""
        status = self.classify(data, span)
        if status.accepted:
            self.accept(data, span)
        elif status is E2EStatus.WRONG_SEQUENCE:
            self.resync(data)
        return status
