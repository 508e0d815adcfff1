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
    OK = "ok"                        # counter advanced by one
    OK_SOME_LOST = "some_lost"       # counter advanced by 2..max_delta: accepted, losses counted
    REPEATED = "repeated"            # same counter again: rejected
    WRONG_SEQUENCE = "wrong_sequence"  # counter jumped further than max_delta: rejected
    WRONG_CRC = "wrong_crc"          # CRC mismatch: rejected

    @property
    def accepted(self) -> bool:
        return self in (E2EStatus.INITIAL, E2EStatus.OK, E2EStatus.OK_SOME_LOST)


class E2EReceiver:
    """The receiving side's check of one protected data id.

    A WRONG_SEQUENCE frame resynchronises the counter (the next in-sequence frame is OK),
    as the profiles' ``SyncCounter`` does with a window of one frame.
    """

    def __init__(self, data_id: int, max_delta: int = 3):
        if not 1 <= max_delta <= 14:
            raise ValueError(f"max_delta: expected 1..14, found {max_delta}")
        self.data_id = data_id
        self.max_delta = max_delta
        self.last = None
        self.lost = 0

    def check(self, data: bytes) -> E2EStatus:
        """Classify one received frame payload (counter state advances on accepted and resynced frames)."""
        if len(data) < 2 or data[0] != frame_crc(self.data_id, data):
            return E2EStatus.WRONG_CRC
        ctr = data[1] & 0x0F
        if self.last is None:
            self.last = ctr
            return E2EStatus.INITIAL
        delta = (ctr - self.last) & 0x0F
        if delta == 0:
            return E2EStatus.REPEATED
        self.last = ctr
        if delta == 1:
            return E2EStatus.OK
        if delta <= self.max_delta:
            self.lost = min(self.lost + delta - 1, LOST_MAX)
            return E2EStatus.OK_SOME_LOST
        return E2EStatus.WRONG_SEQUENCE
