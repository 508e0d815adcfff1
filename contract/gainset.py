"""The gain-set document: what the supervisor writes and the local unit runs.

Schema ``modal-pid/gainset/1`` (JSON, UTF-8). Every coefficient is an int32
``q`` with a binary point ``shift`` (value = q / 2**shift) chosen by the
supervisor; the README's "The gain-set document" has the full table. Integrity:

    checksum  = "sha256:"      + hex(SHA-256(canonical(doc - {checksum, signature})))
    signature = "hmac-sha256:" + hex(HMAC-SHA256(key, canonical(doc - {signature})))

``canonical`` is ``json.dumps(sort_keys=True, separators=(",", ":"), ensure_ascii=True)``,
so the signature covers the version and the checksum.

Bounds, checked on the raw bytes before any JSON is parsed (:func:`loads`), wherever a
document enters: a file (``local-unit --gainset``, the unit's store, ``supervisor push``),
or a Zenoh push (:func:`contract.messages.decode_push`, one level and 1 KiB more for its
envelope). A document beyond them is refused as ``malformed``, naming the bound:

====================  ==========  ====================================================
bound                 value       why
====================  ==========  ====================================================
``MAX_DOC_BYTES``     65536       a real n = 8 set is about 7 KiB with its design record
``MAX_DEPTH``         16          a real set nests 5 deep (``design.model.A`` rows)
``VERSION_AHEAD_MS``  86400000    a unit refuses a version more than a day (in ms) past
                                  its own UTC clock in ms (versions default to UTC ms),
                                  so no single push sets the replay floor out of reach
====================  ==========  ====================================================
"""
from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import re
from dataclasses import dataclass

from . import bounds
from .errors import GainSetError
from .reasons import Reason

SCHEMA = "modal-pid/gainset/1"
N_MAX = 8                 # largest plant order the chip's arrays hold
SHIFT_MAX = 30            # a Q-format beyond this cannot hold a useful int32
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
VERSION_MAX = (1 << 63) - 1
MAX_DOC_BYTES = 64 * 1024        # largest document, bytes of UTF-8 JSON
MAX_DEPTH = 16                   # deepest nesting of arrays and objects (the document itself is 1)
VERSION_AHEAD_MS = 86_400_000    # a unit refuses a version this far ahead of its UTC clock in ms

_TOKEN = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]', re.S)     # a whole string, or a bracket


@dataclass(frozen=True)
class GainSet:
    """The integer content of a gain set, as the chip stores it (tuples of ints, row-major A)."""

    node: int
    version: int
    n: int
    A: tuple            # n*n, row-major, Q sA
    sA: int
    B: tuple            # n, Q sB (state counts per DAC count)
    sB: int
    C: tuple            # n, Q sC
    sC: int
    F: tuple            # n, Q sF (observer gain)
    sF: int
    K: tuple            # n+1, Q sK: K1 integral (DAC counts per ADC count), K2.. (per state count)
    sK: int
    sX: int             # Q-format of the state estimate (ADC counts * 2**sX)
    sU: int             # Q-format of the output accumulator (DAC counts * 2**sU)
    adc_bits: int
    adc_zero: int
    dac_bits: int
    dac_zero: int
    u_min: int          # output limits, DAC counts (absolute)
    u_max: int
    u_safe: int         # safe output, DAC counts (absolute)
    y_lsb: float        # engineering units per ADC count (edge conversion only, never in the loop)
    u_lsb: float        # engineering units per DAC count (edge conversion only)
    checksum: str
    doc: dict           # the whole parsed document, for traceability and the queryable

    @property
    def io(self) -> tuple:
        """(adc_bits, adc_zero, dac_bits, dac_zero): what a new set must share with the running one."""
        return self.adc_bits, self.adc_zero, self.dac_bits, self.dac_zero

    def describe_io(self) -> str:
        return f"adc {self.adc_bits} bits zero {self.adc_zero}, dac {self.dac_bits} bits zero {self.dac_zero}"


def canonical(doc: dict) -> bytes:
    """The canonical byte form that checksum and signature are computed over."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode("ascii")


def compute_checksum(doc: dict) -> str:
    body = {k: v for k, v in doc.items() if k not in ("checksum", "signature")}
    return "sha256:" + hashlib.sha256(canonical(body)).hexdigest()


def compute_signature(doc: dict, key: bytes) -> str:
    body = {k: v for k, v in doc.items() if k != "signature"}
    return "hmac-sha256:" + hmac.new(key, canonical(body), hashlib.sha256).hexdigest()


def seal(doc: dict, key: bytes | None = None) -> dict:
    """Return ``doc`` with its checksum (and, given a key, its signature) filled in."""
    out = {k: v for k, v in doc.items() if k not in ("checksum", "signature")}
    out["checksum"] = compute_checksum(out)
    if key is not None:
        out["signature"] = compute_signature(out, key)
    return out


def dumps(doc: dict) -> str:
    """Human-readable JSON of a sealed document (the file format)."""
    return json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"


def bounded_text(raw, max_bytes: int = MAX_DOC_BYTES, max_depth: int = MAX_DEPTH) -> str:
    """``raw`` (UTF-8 bytes or str) as text, once it is within the size and nesting bounds.

    A scan, not a parse: brackets inside strings (escapes included) do not count, so
    :func:`json.loads` of the result can never recurse deeper than ``max_depth``.

    Raises
    ------
    ValueError
        One line without a prefix: "expected at most N bytes, found M", "expected JSON
        nested at most D deep, found more (at character i)" or "expected UTF-8, ...".
    """
    size = len(raw) if not isinstance(raw, str) else len(raw.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        raise ValueError(f"expected at most {max_bytes} bytes, found {size}")
    try:
        text = raw if isinstance(raw, str) else bytes(raw).decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"expected UTF-8 JSON, found {exc.reason} at byte {exc.start}") from None
    depth = 0
    for m in _TOKEN.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            if depth > max_depth:
                raise ValueError(f"expected JSON nested at most {max_depth} deep, found more (at character "
                                 f"{m.start()})")
        elif c in "]}":
            depth -= 1
    return text


def _within(raw, max_bytes: int = MAX_DOC_BYTES, max_depth: int = MAX_DEPTH) -> str:
    """:func:`bounded_text`, its refusal a :class:`GainSetError` (``Reason.MALFORMED``)."""
    try:
        return bounded_text(raw, max_bytes, max_depth)
    except ValueError as exc:
        raise GainSetError(f"gain set: {exc}"[:200], reason=Reason.MALFORMED) from None


def loads(raw, max_bytes: int = MAX_DOC_BYTES, max_depth: int = MAX_DEPTH):
    """:func:`json.loads` of a gain-set document, once it is within its bounds (:func:`bounded_text`).

    Raises
    ------
    GainSetError
        ``Reason.MALFORMED``: beyond a bound, not UTF-8, or not JSON (one line).
    """
    text = _within(raw, max_bytes, max_depth)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise GainSetError(f"gain set: expected a JSON object, found invalid JSON ({exc})"[:200],
                           reason=Reason.MALFORMED) from None


def _int(doc, key, lo, hi, where=None):
    v = doc.get(key) if isinstance(doc, dict) else None
    name = f"{where}.{key}" if where else key
    if isinstance(v, bool) or not isinstance(v, int):
        raise GainSetError(f"gain set: expected integer '{name}', found {type(v).__name__} {v!r}"[:200],
                           reason=Reason.MALFORMED)
    if not lo <= v <= hi:
        raise GainSetError(f"gain set: '{name}' must be in [{lo}, {hi}], found {v}", reason=Reason.OVERFLOW)
    return v


def _coeffs(doc, key, length, rows=None):
    """Read a {"q": [...], "shift": s} block; ``rows`` means a rows x length matrix, flattened."""
    blk = doc.get(key)
    if not isinstance(blk, dict):
        raise GainSetError(f"gain set: expected object '{key}' with 'q' and 'shift', found {type(blk).__name__}",
                           reason=Reason.MALFORMED)
    shift = _int(blk, "shift", 0, SHIFT_MAX, key)
    q = blk.get("q")
    flat = q
    if rows is not None:
        if not isinstance(q, list) or len(q) != rows or not all(isinstance(r, list) for r in q):
            raise GainSetError(f"gain set: '{key}.q' must be {rows} rows, found {_shape(q)}", reason=Reason.DIMENSIONS)
        flat = [v for r in q for v in r]
        if any(len(r) != length for r in q):
            raise GainSetError(f"gain set: '{key}.q' must be {rows}x{length}, found {_shape(q)}", reason=Reason.DIMENSIONS)
        length = rows * length
    if not isinstance(flat, list) or len(flat) != length:
        raise GainSetError(f"gain set: '{key}.q' must have {length} entries, found {_shape(q)}", reason=Reason.DIMENSIONS)
    for v in flat:
        if isinstance(v, bool) or not isinstance(v, int):
            raise GainSetError(f"gain set: '{key}.q' must hold integers, found {v!r}"[:200], reason=Reason.MALFORMED)
        if not INT32_MIN <= v <= INT32_MAX:
            raise GainSetError(f"gain set: '{key}.q' entry {v} does not fit int32", reason=Reason.OVERFLOW)
    return tuple(flat), shift


def _shape(q):
    if isinstance(q, list):
        return f"{len(q)}x{len(q[0])}" if q and isinstance(q[0], list) else f"{len(q)} entries"
    return type(q).__name__


def _check_accumulators(**gain_set) -> None:
    """Refuse a set for which an intermediate of the loop can leave int64 (or an int32 negation), naming it.

    The bounds, for any int32 state and any converter count in range, are derived term by
    term in :mod:`contract.bounds`, mirroring ``local_unit.loop``.
    """
    term = bounds.first_overflow(**gain_set)
    if term is not None:
        kind = "int64" if term.limit == bounds.INT64_MAX else "int32"
        raise GainSetError(f"gain set: {term.name} can reach 2^{math.log2(term.bound):.1f}, beyond {kind}",
                           reason=Reason.OVERFLOW)


def parse(raw, *, node: int | None = None, key: bytes | None = None,
          active_version: int | None = None) -> GainSet:
    """Parse and check a gain set; raise :class:`GainSetError` (with ``.reason``) on the first fault.

    ``raw`` is bytes/str (a payload or file) or an already-decoded dict. Checks, in order:
    the bounds (:data:`MAX_DOC_BYTES`, :data:`MAX_DEPTH`, before any parsing; a dict by its
    canonical form), malformed, schema, checksum, signature (only when ``key`` is given), node, dimensions,
    overflow (int32 values, int64 accumulators, Q-formats), replay (``version <= active_version``).
    """
    if isinstance(raw, (bytes, bytearray, memoryview, str)):
        doc = loads(raw)
    else:
        doc = raw
        try:
            _within(canonical(doc))     # a decoded document is held to the same bounds
        except RecursionError:
            raise GainSetError(f"gain set: expected JSON nested at most {MAX_DEPTH} deep, found more",
                               reason=Reason.MALFORMED) from None
        except GainSetError:
            raise
        except (TypeError, ValueError) as exc:
            raise GainSetError(f"gain set: cannot be canonicalised ({exc})"[:200], reason=Reason.MALFORMED) from None
    if not isinstance(doc, dict):
        raise GainSetError(f"gain set: expected a JSON object, found {type(doc).__name__}", reason=Reason.MALFORMED)
    if doc.get("schema") != SCHEMA:
        raise GainSetError(f"gain set: expected schema '{SCHEMA}', found {doc.get('schema')!r}"[:200], reason=Reason.SCHEMA)
    try:
        expected = compute_checksum(doc)
    except (TypeError, ValueError) as exc:
        raise GainSetError(f"gain set: cannot be canonicalised ({exc})"[:200], reason=Reason.MALFORMED) from None
    found = doc.get("checksum")
    if not isinstance(found, str) or not hmac.compare_digest(found, expected):
        raise GainSetError(f"gain set: checksum mismatch, expected {expected[:19]}..., found {str(found)[:19]}...",
                           reason=Reason.CHECKSUM)
    if key is not None:
        sig = doc.get("signature")
        if not isinstance(sig, str):
            raise GainSetError("gain set: expected an 'hmac-sha256:' signature, found none", reason=Reason.SIGNATURE)
        if not hmac.compare_digest(sig.encode(), compute_signature(doc, key).encode()):
            raise GainSetError("gain set: signature does not match the unit's key", reason=Reason.SIGNATURE)
    doc_node = _int(doc, "node", 1, 127)
    if node is not None and doc_node != node:
        raise GainSetError(f"gain set: for node {doc_node}, this unit is node {node}", reason=Reason.NODE)
    version = _int(doc, "version", 1, VERSION_MAX)
    n = doc.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= N_MAX:
        raise GainSetError(f"gain set: expected 'n' in 1..{N_MAX}, found {n!r}"[:200], reason=Reason.DIMENSIONS)
    A, sA = _coeffs(doc, "A", n, rows=n)
    B, sB = _coeffs(doc, "B", n)
    C, sC = _coeffs(doc, "C", n)
    F, sF = _coeffs(doc, "F", n)
    K, sK = _coeffs(doc, "K", n + 1)
    q = doc.get("q_format")
    if not isinstance(q, dict):
        raise GainSetError("gain set: expected object 'q_format' with 'x' and 'u'", reason=Reason.MALFORMED)
    sX = _int(q, "x", 0, 24, "q_format")
    sU = _int(q, "u", 0, 24, "q_format")
    io = doc.get("io")
    if not isinstance(io, dict) or not isinstance(io.get("adc"), dict) or not isinstance(io.get("dac"), dict):
        raise GainSetError("gain set: expected object 'io' with 'adc' and 'dac'", reason=Reason.MALFORMED)
    adc_bits = _int(io["adc"], "bits", 2, 16, "io.adc")
    dac_bits = _int(io["dac"], "bits", 2, 16, "io.dac")
    adc_zero = _int(io["adc"], "zero", 0, (1 << adc_bits) - 1, "io.adc")
    dac_max = (1 << dac_bits) - 1
    dac_zero = _int(io["dac"], "zero", 0, dac_max, "io.dac")
    u_min = _int(io, "u_min_counts", 0, dac_max, "io")
    u_max = _int(io, "u_max_counts", u_min, dac_max, "io")
    u_safe = _int(io, "u_safe_counts", u_min, u_max, "io")
    lsbs = []
    for side in ("adc", "dac"):
        v = io[side].get("lsb")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise GainSetError(f"gain set: expected 'io.{side}.lsb' > 0, found {v!r}"[:200], reason=Reason.MALFORMED)
        lsbs.append(float(v))
    # the loop's own int32 quantities must have headroom in their Q-formats
    if ((1 << adc_bits) << sX) > INT32_MAX >> 1:
        raise GainSetError(f"gain set: q_format.x = {sX} leaves no int32 headroom for {adc_bits}-bit ADC counts",
                           reason=Reason.OVERFLOW)
    if ((1 << dac_bits) << sU) > INT32_MAX >> 1:
        raise GainSetError(f"gain set: q_format.u = {sU} leaves no int32 headroom for {dac_bits}-bit DAC counts",
                           reason=Reason.OVERFLOW)
    _check_accumulators(n=n, A=A, sA=sA, B=B, sB=sB, C=C, sC=sC, F=F, sF=sF, K=K, sK=sK, sX=sX, sU=sU,
                        adc_bits=adc_bits, adc_zero=adc_zero, dac_bits=dac_bits, dac_zero=dac_zero)
    if sK + sX < sU:
        raise GainSetError(f"gain set: K.shift + q_format.x = {sK + sX} must be >= q_format.u = {sU}",
                           reason=Reason.OVERFLOW)
    if active_version is not None and version <= active_version:
        raise GainSetError(f"gain set: version {version} is not newer than the active version {active_version}",
                           reason=Reason.REPLAY)
    return GainSet(node=doc_node, version=version, n=n, A=A, sA=sA, B=B, sB=sB, C=C, sC=sC, F=F, sF=sF,
                   K=K, sK=sK, sX=sX, sU=sU, adc_bits=adc_bits, adc_zero=adc_zero, dac_bits=dac_bits,
                   dac_zero=dac_zero, u_min=u_min, u_max=u_max, u_safe=u_safe, y_lsb=lsbs[0], u_lsb=lsbs[1],
                   checksum=doc["checksum"], doc=doc)


def read_file(path) -> bytes:
    """The bytes of a gain-set file; one larger than :data:`MAX_DOC_BYTES` is refused by its size, unread.

    Raises
    ------
    GainSetError
        Naming the file: ``Reason.MISSING`` (cannot be read) or ``Reason.MALFORMED`` (too large).
    """
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size <= MAX_DOC_BYTES:
                return fh.read(MAX_DOC_BYTES + 1)      # a pipe has no size: the scan bounds it
    except OSError as exc:
        raise GainSetError(f"gain set {path}: cannot be read ({exc.strerror})", reason=Reason.MISSING) from None
    raise GainSetError(f"{path}: gain set: expected at most {MAX_DOC_BYTES} bytes, found {size}",
                       reason=Reason.MALFORMED)


def load(path, **checks) -> GainSet:
    """Read (:func:`read_file`) and :func:`parse` a gain-set file; errors name the file."""
    raw = read_file(path)
    try:
        return parse(raw, **checks)
    except GainSetError as exc:
        raise GainSetError(f"{path}: {exc}", reason=exc.reason) from None
