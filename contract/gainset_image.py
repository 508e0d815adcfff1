"""The gain-set image: the integers of a :class:`contract.gainset.GainSet` as the chip receives them.

A gain set goes down to a C unit (``firmware/``) over CAN as a segmented SDO download
(:mod:`contract.sdo`) of this image: little-endian, the fields of :data:`LAYOUT` in order,
the arrays' lengths set by the plant order ``n`` (which comes early). The image is the chip's
staging buffer byte for byte (``gainset_t`` in ``firmware/include/gainset.h``: the receiver head,
the bytes, a reserved byte that keeps the version on its 8-byte boundary, the version, the
int32 scalars, then the coefficients packed for ``n`` as here: the vectors first, so that each
starts at a multiple of ``n``, then ``A``), so the receiver writes image
byte k at byte k of the buffer, with no table of places and no second buffer. The fields marked
"receiver" (format, flags, ``apply_at``, the reserved byte, the CRC) are read by the receiver,
never by the loop; it checks the image itself before it stages it.
``firmware/include/gsimage.h`` (the size and the compile-time checks that every offset of
``gainset_t`` is the image's) and the layout table of ``docs/protocol.md`` are generated from
:data:`LAYOUT`; nothing else spells it out.

What is not in the image: the document's floats (``io.*.lsb``, converter scaling for the
edges, never in the loop), the SHA-256 checksum, the signature and the design record. The
gateway checks those (``contract.gainset.parse`` with the unit's key) before it sends an
image; the image's own integrity is the CRC-32 (``zlib.crc32``: polynomial 0x04C11DB7
reflected, init and xor-out 0xFFFFFFFF) over every byte before it.

A set-point goes down the same way, as the image of :data:`SETPOINT_LAYOUT` (the same
receiver head and CRC around ``y0_q16``, the integer form the Python unit stages,
``contract.scaling.setpoint_q`` with the running set's ``io.adc.lsb``).

How a receiver checks an image, in order (:func:`decode`, then :func:`verdict`):

==========  ==============================================================================
reason      check
==========  ==============================================================================
malformed   length ``size(0)`` to ``size(N_MAX)`` (a set-point: ``SETPOINT_SIZE``); the SDO
            initiate refuses another
checksum    the CRC-32 field matches the bytes before it
malformed   ``format`` is :data:`FORMAT`, reserved ``flags`` bits are 0, length is ``size(n)``,
            the reserved byte is 0
(parse)     a gain set's integers as ``contract.gainset.parse`` checks a document's: node range
            (overflow), the unit's node (node), version, ``n`` (dimensions), shifts,
            converters, limits, headroom and the int64 bounds of :mod:`contract.bounds`
            (overflow); a unit built with a smaller ``N_MAX`` refuses a larger ``n``
            (dimensions)
==========  ==============================================================================

Format 1 (until 2026-12) packed the fields with no reserved byte and the version before the
int32 scalars, and the chip placed them with a table of runs; format 2 is its own buffer's
layout. A receiver refuses the other format (malformed).
"""
from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

from . import gainset as gsmod
from .errors import GainSetError
from .reasons import Reason

FORMAT = 2                    # image format (byte 0); a receiver refuses another (1: before 2026-12)
FLAG_APPLY_AT = 0x01          # flags bit 0: apply_at holds the boundary; the other bits are reserved (0)
N_MAX = gsmod.N_MAX           # the largest n an image can carry (a unit may hold fewer)

COUNTS = {"1": lambda n: 1, "n": lambda n: n, "n*n": lambda n: n * n, "n+1": lambda n: n + 1}


class Field(NamedTuple):
    """One field of the image: ``name`` (a GainSet attribute when ``member``), ``code`` (a
    :mod:`struct` code, little-endian), ``count`` (a key of :data:`COUNTS`), ``member`` (a
    GainSet integer the loop uses; else the receiver's: the head, the reserved byte, the CRC),
    ``note``."""
    name: str
    code: str
    count: str
    member: bool
    note: str

    @property
    def width(self) -> int:
        return struct.calcsize("<" + self.code)


def _u8(name, note):
    return Field(name, "B", "1", True, note)


def _i32(name, note, count="1"):
    return Field(name, "i", count, True, note)


RECEIVER_HEAD = (          # first in every image: read by the receiver, never by the loop
    Field("format", "B", "1", False, f"image format, {FORMAT}"),
    Field("flags", "B", "1", False, "bit 0: apply_at holds the boundary (else the next one); bits 1..7: 0"),
    Field("apply_at", "H", "1", False, "the sample (mod 65536) that is the first computed with it"),
)
TRAILER = Field("crc32", "I", "1", False, "CRC-32 (zlib.crc32) of every byte before it")
RESERVED = Field("reserved", "B", "1", False, "0 (the version on its 8-byte boundary)")

LAYOUT = RECEIVER_HEAD + (
    _u8("node", "node id 1..127"), _u8("n", "plant order"),
    _u8("sA", "shift of A"), _u8("sB", "shift of B"), _u8("sC", "shift of C"), _u8("sF", "shift of F"),
    _u8("sK", "shift of K"), _u8("sX", "q_format.x"), _u8("sU", "q_format.u"),
    _u8("adc_bits", "io.adc.bits"), _u8("dac_bits", "io.dac.bits"),
    RESERVED,
    Field("version", "Q", "1", True, "gain-set version 1..2^63 - 1"),
    _i32("adc_zero", "io.adc.zero"), _i32("dac_zero", "io.dac.zero"), _i32("u_min", "io.u_min_counts"),
    _i32("u_max", "io.u_max_counts"), _i32("u_safe", "io.u_safe_counts"),
    _i32("B", "B.q", "n"), _i32("C", "C.q", "n"), _i32("F", "F.q", "n"), _i32("K", "K.q", "n+1"),
    _i32("A", "A.q, row-major", "n*n"),
    TRAILER,
)
SETPOINT_LAYOUT = RECEIVER_HEAD + (
    Field("y0_q16", "q", "1", False, "set-point, ADC counts from adc_zero in Q16 (contract.scaling.setpoint_q)"),
    TRAILER,
)

HEAD = sum(f.width for f in LAYOUT if f.count == "1" and f.name != "crc32")   # bytes before the coefficients


def size(n: int, layout=LAYOUT) -> int:
    """Bytes of the image of a set of order ``n`` (of ``layout``)."""
    return sum(f.width * COUNTS[f.count](n) for f in layout)


SIZE_MIN, SIZE_MAX = size(0), size(N_MAX)
SETPOINT_SIZE = size(0, SETPOINT_LAYOUT)


def offsets(n: int, layout=LAYOUT) -> dict:
    """``{name: byte offset}`` of every field in the image of order ``n`` (of ``layout``)."""
    out, at = {}, 0
    for f in layout:
        out[f.name] = at
        at += f.width * COUNTS[f.count](n)
    return out


def _head(apply_at) -> dict:
    return {"format": FORMAT, "flags": 0 if apply_at is None else FLAG_APPLY_AT,
            "apply_at": 0 if apply_at is None else apply_at & 0xFFFF, "reserved": 0}


def _pack(layout, values: dict, n: int) -> bytes:
    out = bytearray()
    for f in layout[:-1]:
        v = values[f.name]
        items = tuple(v) if f.count != "1" else (v,)
        if len(items) != COUNTS[f.count](n):
            raise GainSetError(f"gain-set image: expected {COUNTS[f.count](n)} entries of {f.name!r} for "
                               f"n = {n}, found {len(items)}", reason=Reason.DIMENSIONS)
        try:
            out += struct.pack(f"<{len(items)}{f.code}", *items)
        except struct.error as exc:
            raise GainSetError(f"gain-set image: {f.name!r} does not fit {f.code!r} ({exc})",
                               reason=Reason.MALFORMED) from None
    return bytes(out + struct.pack("<I", zlib.crc32(out)))


def _unpack(layout, data: bytes, n: int) -> dict:
    out, at = {}, 0
    for f in layout:
        k = COUNTS[f.count](n)
        items = struct.unpack_from(f"<{k}{f.code}", data, at)
        out[f.name] = items if f.count != "1" else items[0]
        at += f.width * k
    if not out["flags"] & FLAG_APPLY_AT:
        out["apply_at"] = None
    return out


def _check(data: bytes, lo: int, hi: int) -> None:
    """Length in lo..hi, then the CRC-32, then format and flags (the receiver's order)."""
    if not lo <= len(data) <= hi:
        raise GainSetError(f"gain-set image: expected {lo}..{hi} bytes, found {len(data)}", reason=Reason.MALFORMED)
    found, want = struct.unpack_from("<I", data, len(data) - 4)[0], zlib.crc32(data[:-4])
    if found != want:
        raise GainSetError(f"gain-set image: CRC-32 0x{found:08X} does not match 0x{want:08X}",
                           reason=Reason.CHECKSUM)
    if data[0] != FORMAT or data[1] & ~FLAG_APPLY_AT:
        raise GainSetError(f"gain-set image: expected format {FORMAT} and flags 0 or 1, found {data[0]} and "
                           f"{data[1]}", reason=Reason.MALFORMED)


def encode(gs, apply_at: int | None = None) -> bytes:
    """The image of GainSet ``gs`` (any object with its integer attributes) to apply at ``apply_at``.

    ``apply_at`` (a sample number, None: the next boundary) travels mod 65536.

    Raises
    ------
    GainSetError
        ``Reason.MALFORMED``: a value that does not fit its field (names it).
    """
    values = _head(apply_at)
    values.update({f.name: getattr(gs, f.name) for f in LAYOUT if f.member})
    return _pack(LAYOUT, values, gs.n)


def decode(data) -> dict:
    """``{name: value}`` of an image (arrays as tuples; ``apply_at`` None when its flag is clear).

    Raises
    ------
    GainSetError
        ``Reason.MALFORMED`` (length, format, flags) or ``Reason.CHECKSUM`` (the CRC-32),
        in the order of the module's table.
    """
    data = bytes(data)
    _check(data, SIZE_MIN, SIZE_MAX)
    n = data[offsets(0)["n"]]
    if len(data) != size(n):
        raise GainSetError(f"gain-set image: expected {size(n)} bytes for n = {n}, found {len(data)}",
                           reason=Reason.MALFORMED)
    fields = _unpack(LAYOUT, data, n)
    if fields["reserved"]:
        raise GainSetError(f"gain-set image: expected the reserved byte 0, found {fields['reserved']}",
                           reason=Reason.MALFORMED)
    return fields


def encode_setpoint(y0_q16: int, apply_at: int | None = None) -> bytes:
    """The set-point image (:data:`SETPOINT_LAYOUT`): ``y0_q16`` from ``apply_at`` on (None: the next boundary)."""
    return _pack(SETPOINT_LAYOUT, dict(_head(apply_at), y0_q16=y0_q16), 0)


def decode_setpoint(data) -> dict:
    """``{name: value}`` of a set-point image; :class:`GainSetError` as :func:`decode`."""
    data = bytes(data)
    _check(data, SETPOINT_SIZE, SETPOINT_SIZE)
    return _unpack(SETPOINT_LAYOUT, data, 0)


def document(fields: dict) -> dict:
    """A sealed gain-set document holding the integers of decoded ``fields`` (scaling 1 per count).

    For :func:`verdict`: ``contract.gainset.parse`` of it checks the integers as it checks any document.
    """
    n = fields["n"]

    def block(name, rows=None):
        q = list(fields[name])
        if rows is not None:
            q = [q[i * n:(i + 1) * n] for i in range(rows)]
        return {"q": q, "shift": fields["s" + name]}

    doc = {"schema": gsmod.SCHEMA, "node": fields["node"], "version": fields["version"], "n": n,
           "A": block("A", rows=n), "B": block("B"), "C": block("C"), "F": block("F"), "K": block("K"),
           "q_format": {"x": fields["sX"], "u": fields["sU"]},
           "io": {"adc": {"bits": fields["adc_bits"], "zero": fields["adc_zero"], "lsb": 1.0},
                  "dac": {"bits": fields["dac_bits"], "zero": fields["dac_zero"], "lsb": 1.0},
                  "u_min_counts": fields["u_min"], "u_max_counts": fields["u_max"],
                  "u_safe_counts": fields["u_safe"]}}
    return gsmod.seal(doc)


def verdict(data, node: int, n_max: int = N_MAX) -> Reason:
    """What a unit of ``node`` holding at most ``n_max`` states answers to image ``data`` (NONE: it may stage it).

    :func:`decode`, then ``contract.gainset.parse`` of :func:`document`. A unit checks ``n``
    against its own ``n_max`` where ``parse`` checks it against :data:`N_MAX` (after the node
    and the version): an ``n`` beyond ``n_max`` is given to ``parse`` as one beyond ``N_MAX``.
    """
    try:
        fields = decode(data)
        if fields["n"] > n_max:
            fields = dict(fields, n=N_MAX + 1)
        gsmod.parse(document(fields), node=node)
    except GainSetError as exc:
        return exc.reason
    return Reason.NONE
