"""The gain-set download to a C unit: a CiA 301 SDO segmented download, frames as data.

The PC (the gateway, SDO client) writes a gain-set image (:mod:`contract.gainset_image`) into
object ``0x2000`` sub 1 of the unit (SDO server) node 1..127, a set-point image into ``0x2001``
sub 1. Every frame has 8 data bytes:

==============  ==========  =======================================================================
frame           id          bytes (little-endian)
==============  ==========  =======================================================================
Initiate        0x600+node  ``0x21`` (ccs 1, size given), index u16, subindex u8, image size u32
Segment         0x600+node  ``0x00 | t<<4 | (7-len)<<1 | last``, then len (0..7) bytes, rest 0
Abort           both        ``0x80``, index u16, subindex u8, abort code u32
InitiateOk      0x580+node  ``0x60`` (scs 3), index u16, subindex u8, 0 0 0 0
SegmentOk       0x580+node  ``0x20 | t<<4`` (scs 1), 0 x 7
StagedAck       0x580+node  ``0xE0 | setpoint<<1 | boundary``, reason u8, sample u16, value u32
                            (the version's or y0_q16's low 32 bits)
==============  ==========  =======================================================================

The toggle bit ``t`` starts at 0 and alternates with every segment; the server answers each
one with its toggle. After the last segment the server checks the image itself (the order of
:func:`contract.gainset_image.verdict`) and stages it: a refusal is a ``StagedAck`` with
``boundary`` 0 at once, with its reason (:class:`contract.reasons.Reason`, sample 0); a staged
item is acked with ``boundary`` 1 once its boundary came: reason 0 and the sample first computed
with it, or the reason it was refused there (or at once when the unit's stage box is full, with
its last sample). Command specifier 7 (``0xE0``..``0xFF``) is left unused by CiA 301; this
contract uses it for the ack. A transfer error is an Abort (:data:`ABORT_CODES`); a new
Initiate abandons a transfer under way. Codes are CiA 301's; a size outside the object's
images is ``ABORT_LENGTH`` (until 2026-12 the server told a size above the largest image,
``0x06070012``, from one below the smallest, ``0x06070013``).

A unit with no gain set running has no boundary to wait for: it applies the first set at once
and takes a set-point as its start value at once (both acked with ``boundary`` 1; the sample
of a unit that has run none is 0xFFFF, -1 mod 2^16). The SDO frames are not in
``pid_loop.dbc``, which holds the loop's PDOs, EMCY and heartbeat.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from .errors import FrameError
from .frames import check_node

REQUEST_BASE = 0x600      # client -> server (the unit receives)
RESPONSE_BASE = 0x580     # server -> client (the unit sends)
INDEX, SUBINDEX = 0x2000, 0x01        # the gain-set image object (manufacturer-specific range)
SETPOINT_INDEX = 0x2001               # the set-point image object (sub 1)
SEGMENT_BYTES = 7

CMD_INITIATE = 0x21       # ccs 1, e 0, s 1: segmented, size indicated
CMD_INITIATE_OK = 0x60    # scs 3
CMD_SEGMENT_OK = 0x20     # scs 1 (| toggle << 4)
CMD_ABORT = 0x80
CMD_ACK = 0xE0            # cs 7: this contract's ack (| 2: of a set-point; | 1: at its boundary)

ABORT_TOGGLE = 0x05030000       # toggle bit not alternated
ABORT_TIMEOUT = 0x05040000      # SDO protocol timed out (the client gave up waiting)
ABORT_COMMAND = 0x05040001      # command specifier not valid, unknown, or no transfer under way
ABORT_NO_OBJECT = 0x06020000    # object does not exist (another index or subindex)
ABORT_LENGTH = 0x06070010       # the size announced is no image's of the object, or the segments do not add up to it
ABORT_STATE = 0x08000022        # not now: no staging buffer free (sets staged and not yet applied)
ABORT_CODES = {ABORT_TOGGLE: "toggle bit not alternated", ABORT_TIMEOUT: "SDO protocol timed out",
               ABORT_COMMAND: "command specifier not valid", ABORT_NO_OBJECT: "object does not exist",
               ABORT_LENGTH: "length does not match", ABORT_STATE: "no staging buffer free"}


@dataclass(frozen=True)
class Initiate:
    node: int
    size: int
    index: int = INDEX
    subindex: int = SUBINDEX


@dataclass(frozen=True)
class Segment:
    node: int
    toggle: int
    data: bytes
    last: bool = False


@dataclass(frozen=True)
class Abort:
    node: int
    code: int
    to_unit: bool = False         # True: client -> server (0x600 + node)
    index: int = INDEX
    subindex: int = SUBINDEX


@dataclass(frozen=True)
class InitiateOk:
    node: int
    index: int = INDEX
    subindex: int = SUBINDEX


@dataclass(frozen=True)
class SegmentOk:
    node: int
    toggle: int


@dataclass(frozen=True)
class StagedAck:
    node: int
    reason: int                   # contract.reasons.Reason value, 0: applied
    sample: int                   # mod 65536
    value: int                    # low 32 bits of the version (or of a set-point's y0_q16)
    boundary: bool = True         # False: refused when it was staged; True: applied or refused at its boundary
    setpoint: bool = False        # the ack of a set-point image


_MUX = struct.Struct("<BHBI")     # command, index, subindex, u32
_ACK = struct.Struct("<BBHI")


def encode(frame) -> tuple[int, bytes]:
    """Frame -> (arbitration id, 8 data bytes); :class:`FrameError` for a value outside its field."""
    node = check_node(frame.node)
    try:
        if isinstance(frame, Initiate):
            return REQUEST_BASE + node, _MUX.pack(CMD_INITIATE, frame.index, frame.subindex, frame.size)
        if isinstance(frame, Segment):
            data = bytes(frame.data)
            if len(data) > SEGMENT_BYTES or frame.toggle not in (0, 1):
                raise FrameError(f"SDO segment: expected 0..7 bytes and toggle 0/1, found {len(data)} and "
                                 f"{frame.toggle!r}")
            cmd = frame.toggle << 4 | (SEGMENT_BYTES - len(data)) << 1 | int(bool(frame.last))
            return REQUEST_BASE + node, bytes((cmd,)) + data.ljust(SEGMENT_BYTES, b"\0")
        if isinstance(frame, Abort):
            base = REQUEST_BASE if frame.to_unit else RESPONSE_BASE
            return base + node, _MUX.pack(CMD_ABORT, frame.index, frame.subindex, frame.code)
        if isinstance(frame, InitiateOk):
            return RESPONSE_BASE + node, _MUX.pack(CMD_INITIATE_OK, frame.index, frame.subindex, 0)
        if isinstance(frame, SegmentOk):
            if frame.toggle not in (0, 1):
                raise FrameError(f"SDO segment response: expected toggle 0/1, found {frame.toggle!r}")
            return RESPONSE_BASE + node, bytes((CMD_SEGMENT_OK | frame.toggle << 4,)) + bytes(7)
        if isinstance(frame, StagedAck):
            cmd = CMD_ACK | int(bool(frame.setpoint)) << 1 | int(bool(frame.boundary))
            return RESPONSE_BASE + node, _ACK.pack(cmd, frame.reason, frame.sample, frame.value & 0xFFFFFFFF)
    except struct.error as exc:
        raise FrameError(f"SDO {type(frame).__name__}: a field out of range ({exc})") from None
    raise FrameError(f"SDO encode: expected an SDO frame of this module, found {type(frame).__name__}")


def is_sdo(arbitration_id: int) -> bool:
    """True for an SDO request or response id of a node 1..127."""
    return any(1 <= arbitration_id - base <= 127 for base in (REQUEST_BASE, RESPONSE_BASE))


def decode(arbitration_id: int, data) -> object:
    """(arbitration id, data) -> frame; :class:`FrameError` (``.kind`` id, length or field) otherwise."""
    data = bytes(data)
    request = 1 <= arbitration_id - REQUEST_BASE <= 127
    if not request and not 1 <= arbitration_id - RESPONSE_BASE <= 127:
        raise FrameError(f"CAN id 0x{arbitration_id:03X}: not an SDO of this contract", kind="id")
    node = arbitration_id - (REQUEST_BASE if request else RESPONSE_BASE)
    if len(data) != 8:
        raise FrameError(f"SDO 0x{arbitration_id:03X}: expected 8 data bytes, found {len(data)}", kind="length")
    cmd = data[0]
    if cmd == CMD_ABORT:
        _, index, sub, code = _MUX.unpack(data)
        return Abort(node, code, request, index, sub)
    frame = _decode_request(node, cmd, data) if request else _decode_response(node, cmd, data)
    if frame is None:
        raise FrameError(f"SDO 0x{arbitration_id:03X}: command 0x{cmd:02X} or reserved bytes not of this "
                         f"contract ({data.hex()})", kind="field")
    return frame


def _decode_request(node: int, cmd: int, data: bytes):
    if cmd == CMD_INITIATE:
        _, index, sub, size = _MUX.unpack(data)
        return Initiate(node, size, index, sub)
    if cmd & 0xE0 == 0:
        k = SEGMENT_BYTES - (cmd >> 1 & 7)
        if not any(data[1 + k:]):
            return Segment(node, cmd >> 4 & 1, data[1:1 + k], bool(cmd & 1))
    return None


def _decode_response(node: int, cmd: int, data: bytes):
    if cmd == CMD_INITIATE_OK and not any(data[4:]):
        _, index, sub, _ = _MUX.unpack(data)
        return InitiateOk(node, index, sub)
    if cmd & 0xEF == CMD_SEGMENT_OK and not any(data[1:]):
        return SegmentOk(node, cmd >> 4 & 1)
    if cmd & 0xFC == CMD_ACK:
        _, reason, sample, value = _ACK.unpack(data)
        return StagedAck(node, reason, sample, value, bool(cmd & 1), bool(cmd & 2))
    return None


def segments(node: int, image: bytes) -> list:
    """The :class:`Segment` s that carry ``image`` (7 bytes each, toggles alternating, the last flagged)."""
    chunks = [image[i:i + SEGMENT_BYTES] for i in range(0, len(image), SEGMENT_BYTES)] or [b""]
    return [Segment(node, i & 1, c, i == len(chunks) - 1) for i, c in enumerate(chunks)]


class Download:
    """The client side of one download as a pure state machine (no bus, no clock).

    ``first()`` is the Initiate; give every response of the unit to :meth:`on_frame`, which
    returns the next frame to send or None. ``done`` turns True after the last segment's
    response; ``abort`` holds an abort code (the unit's, or the client's own for an answer
    out of sequence, which :meth:`on_frame` then returns as the Abort to send).
    """

    def __init__(self, node: int, image: bytes, index: int = INDEX):
        self.node = check_node(node)
        self.index = index
        self.image = bytes(image)
        self._segs = segments(node, self.image)
        self._next = -1               # -1: waiting for InitiateOk; i: waiting for segment i's response
        self.done, self.abort = False, None

    def first(self) -> Initiate:
        return Initiate(self.node, len(self.image), self.index)

    def on_frame(self, frame):
        """The unit's response ``frame``; the next frame to send (a Segment or an Abort), or None."""
        if self.done or self.abort is not None or getattr(frame, "node", None) != self.node:
            return None
        if isinstance(frame, Abort) and not frame.to_unit:
            self.abort = frame.code
            return None
        if isinstance(frame, InitiateOk) and self._next == -1 and (frame.index, frame.subindex) == (self.index,
                                                                                                  SUBINDEX):
            self._next = 0
            return self._segs[0]
        if isinstance(frame, SegmentOk) and self._next >= 0 and frame.toggle == self._segs[self._next].toggle:
            self._next += 1
            if self._next == len(self._segs):
                self.done = True
                return None
            return self._segs[self._next]
        if isinstance(frame, StagedAck):
            return None               # an ack of an earlier set: not part of this transfer
        self.abort = ABORT_TOGGLE if isinstance(frame, SegmentOk) else ABORT_COMMAND
        return Abort(self.node, self.abort, to_unit=True)
