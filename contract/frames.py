"""CAN frames of one control loop, as data with a strict symmetric codec.

Identifiers follow CANopen (CiA 301 / CiA 401) for a loop with node id 1..127:

=========  ============  =========  ===  ==============================================
frame      id            direction  DLC  payload (little-endian)
=========  ============  =========  ===  ==============================================
SYNC       0x080         producer   2    sample u16
EMCY       0x080 + node  unit       8    code u16, register u8, faults u16, sample u16, mode u8
ADC        0x280 + node  plant->u   8    crc u8, counter u4 | status u4, value u16, sample u16, applied u16
           (TPDO2)                       status: bit4 overrange, bit5 sensor fault, bit6 applied valid
DAC        0x300 + node  unit->pl   8    crc u8, counter u4 | status u4, value u16, sample u16, version u16
           (RPDO2)                       status: bit4 safe output, bit5 held, bit6 saturated
HEARTBEAT  0x700 + node  unit       1    NMT state u8 (0 boot-up, 4 stopped, 5 operational, 0x7F pre-op)
=========  ============  =========  ===  ==============================================

ADC and DAC are E2E protected (see :mod:`contract.e2e`) with data id
``0xD000 | cob_id``. ``applied`` is the DAC count the I/O node is applying while it
samples (the value it holds from the last DAC frame, the zero count at its start), valid
when status bit 6 is set and 0 otherwise: a unit with no sample history resumes from it.
Bit 7 of the status nibble is reserved (0). The CRC is checked before the reserved fields,
so a bit-flipped frame is a CRC fault. The DBC file ``pid_loop.dbc`` beside this module describes the
same bits for DBC tools; a test keeps the two in agreement.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from .e2e import frame_crc, protect
from .errors import FrameError

SYNC_ID = 0x080
EMCY_BASE = 0x080
ADC_BASE = 0x280        # TPDO2 of the I/O node
DAC_BASE = 0x300        # RPDO2 of the I/O node
HEARTBEAT_BASE = 0x700
DATA_ID_BASE = 0xD000
NODE_MIN, NODE_MAX = 1, 127
SAMPLE_WINDOW = 0x8000    # a 16-bit sample number this far or further ahead of the last one is a past sample

NMT_BOOTUP, NMT_STOPPED, NMT_OPERATIONAL, NMT_PREOPERATIONAL = 0x00, 0x04, 0x05, 0x7F

# emergency codes the unit sends (CiA 301: 0x0000 error reset, 0xFFxx manufacturer-specific)
EMCY_NO_ERROR = 0x0000         # the first good sample after the safe output: recovered
EMCY_SAFE_OUTPUT = 0xFF10      # N consecutive faulty samples: the unit drives its safe output
EMCY_GAINSET_REJECTED = 0xFF20  # a gain set was refused (by the link or at the sample boundary) since the last sample

MODE_NORMAL, MODE_HOLD, MODE_SAFE = 0, 1, 2


def check_node(node) -> int:
    """``node`` if it is a node id 1..127, else :class:`FrameError`."""
    if isinstance(node, bool) or not isinstance(node, int) or not NODE_MIN <= node <= NODE_MAX:
        raise FrameError(f"node id: expected an integer {NODE_MIN}..{NODE_MAX}, found {node!r}")
    return node


def data_id(cob_id: int) -> int:
    """The E2E data id of a protected frame on ``cob_id`` (never sent; see :mod:`contract.e2e`)."""
    return DATA_ID_BASE | cob_id


def extend_sample(last: int, s16: int) -> int:
    """The absolute sample number a frame's 16-bit one stands for, counting forward from ``last``.

    ``last`` is the last sample closed (-1 before any). The result is the first number after
    it whose low 16 bits are ``s16``, so a sample number only ever moves forward:

        extend_sample(last, s16) = last + 1 + ((s16 - last - 1) mod 2**16)

    Before any sample it is ``s16`` itself (a node may join a running bus). A frame of a sample
    already past maps almost 2**16 ahead; :func:`sample_ahead` tells it apart.
    """
    return last + 1 + ((s16 - last - 1) & 0xFFFF)


def sample_ahead(last: int, s16: int) -> int | None:
    """``extend_sample(last, s16)`` if that is less than ``SAMPLE_WINDOW`` ahead of ``last``, else None.

    None means a past sample (or one exactly half the 16-bit range away, which is as
    likely past as ahead): a receiver drops it rather than let it move its sample number.
    Before any sample (``last`` < 0) every number is ahead.
    """
    l = extend_sample(last, s16)
    return l if last < 0 or l - last < SAMPLE_WINDOW else None


@dataclass(frozen=True)
class Sync:
    sample: int


@dataclass(frozen=True)
class Adc:
    node: int
    value: int
    sample: int
    counter: int = 0
    overrange: bool = False
    sensor_fault: bool = False
    applied: int | None = None     # the DAC count the I/O node applies (None: not reported, bit 6 clear)


@dataclass(frozen=True)
class Dac:
    node: int
    value: int
    sample: int
    counter: int = 0
    safe: bool = False
    held: bool = False
    saturated: bool = False
    version: int = 0


@dataclass(frozen=True)
class Heartbeat:
    node: int
    state: int = NMT_OPERATIONAL


@dataclass(frozen=True)
class Emergency:
    node: int
    code: int
    register: int = 0
    faults: int = 0
    sample: int = 0
    mode: int = MODE_NORMAL


_PDO = struct.Struct("<BBHHH")
_EMCY = struct.Struct("<HBHHB")


def _u16(name, v):
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFF:
        raise FrameError(f"{name}: expected an integer 0..65535, found {v!r}")
    return v


def encode(frame) -> tuple[int, bytes]:
    """Frame -> (arbitration id, data bytes). ADC/DAC get their counter and CRC here."""
    if isinstance(frame, Sync):
        return SYNC_ID, struct.pack("<H", _u16("sync sample", frame.sample))
    node = check_node(frame.node)
    if isinstance(frame, Adc):
        applied = None if frame.applied is None else _u16("adc applied dac", frame.applied)
        status = (0x10 if frame.overrange else 0) | (0x20 if frame.sensor_fault else 0) | \
            (0 if applied is None else 0x40)
        cob = ADC_BASE + node
        data = bytearray(_PDO.pack(0, status, _u16("adc value", frame.value), frame.sample & 0xFFFF, applied or 0))
        return cob, bytes(protect(data_id(cob), data, frame.counter))
    if isinstance(frame, Dac):
        status = (0x10 if frame.safe else 0) | (0x20 if frame.held else 0) | (0x40 if frame.saturated else 0)
        cob = DAC_BASE + node
        data = bytearray(_PDO.pack(0, status, _u16("dac value", frame.value), frame.sample & 0xFFFF,
                                   frame.version & 0xFFFF))
        return cob, bytes(protect(data_id(cob), data, frame.counter))
    if isinstance(frame, Heartbeat):
        if not 0 <= frame.state <= 0x7F:
            raise FrameError(f"heartbeat state: expected 0..127, found {frame.state!r}")
        return HEARTBEAT_BASE + node, bytes((frame.state,))
    if isinstance(frame, Emergency):
        return EMCY_BASE + node, _EMCY.pack(_u16("emcy code", frame.code), frame.register & 0xFF,
                                            min(frame.faults, 0xFFFF), frame.sample & 0xFFFF, frame.mode & 0xFF)
    raise FrameError(f"encode: expected Sync, Adc, Dac, Heartbeat or Emergency, found {type(frame).__name__}")


def kind_of(arbitration_id: int) -> tuple[str, int]:
    """('sync'|'emcy'|'adc'|'dac'|'heartbeat', node) for an id of this contract, else FrameError."""
    if arbitration_id == SYNC_ID:
        return "sync", 0
    for kind, base in (("emcy", EMCY_BASE), ("adc", ADC_BASE), ("dac", DAC_BASE), ("heartbeat", HEARTBEAT_BASE)):
        if NODE_MIN <= arbitration_id - base <= NODE_MAX:
            return kind, arbitration_id - base
    raise FrameError(f"unknown CAN id 0x{arbitration_id:03X}: not a frame of this contract", kind="id")


_DLC = {"sync": 2, "emcy": 8, "adc": 8, "dac": 8, "heartbeat": 1}


def decode(arbitration_id: int, data: bytes, *, check_crc: bool = True):
    """(arbitration id, data) -> frame. Raise :class:`FrameError` with ``.kind`` in
    {'id', 'length', 'crc', 'field'} when the frame is not what the contract says."""
    kind, node = kind_of(arbitration_id)
    data = bytes(data)
    if len(data) != _DLC[kind]:
        raise FrameError(f"{kind.upper()} frame 0x{arbitration_id:03X}: expected {_DLC[kind]} data bytes, "
                         f"found {len(data)}", kind="length")
    if kind == "sync":
        return Sync(sample=struct.unpack("<H", data)[0])
    if kind == "heartbeat":
        return Heartbeat(node=node, state=data[0])
    if kind == "emcy":
        code, reg, faults, sample, mode = _EMCY.unpack(data)
        return Emergency(node=node, code=code, register=reg, faults=faults, sample=sample, mode=mode)
    if check_crc and data[0] != frame_crc(data_id(arbitration_id), data):
        raise FrameError(f"{kind.upper()} frame 0x{arbitration_id:03X}: CRC 0x{data[0]:02X} does not match "
                         f"0x{frame_crc(data_id(arbitration_id), data):02X}", kind="crc")
    _, ctr_status, value, sample, extra = _PDO.unpack(data)
    ctr, status = ctr_status & 0x0F, ctr_status & 0xF0
    if kind == "adc":
        if status & 0x80 or (extra and not status & 0x40):
            raise FrameError(f"ADC frame 0x{arbitration_id:03X}: reserved bits set "
                             f"(status 0x{status:02X}, bytes 6-7 0x{extra:04X} with no applied DAC)", kind="field")
        return Adc(node=node, value=value, sample=sample, counter=ctr, overrange=bool(status & 0x10),
                   sensor_fault=bool(status & 0x20), applied=extra if status & 0x40 else None)
    if status & 0x80:
        raise FrameError(f"DAC frame 0x{arbitration_id:03X}: reserved status bit 7 set", kind="field")
    return Dac(node=node, value=value, sample=sample, counter=ctr, safe=bool(status & 0x10),
               held=bool(status & 0x20), saturated=bool(status & 0x40), version=extra)
