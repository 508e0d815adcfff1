"""The gain-set document: what the supervisor writes and the local unit runs.

Schema ``modal-pid/gainset/1`` (JSON, UTF-8). Every coefficient is an int32
``q`` with a binary point ``shift`` (value = q / 2**shift) chosen by the
supervisor; ``docs/protocol.md`` has the full table of keys. Integrity:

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
import os
from dataclasses import dataclass

from .errors import GainSetError
from .gainset_fields import check_accumulators, check_headroom, read_coeffs, read_int, read_io
from .jsondoc import bounded_text
from .reasons import Reason

SCHEMA = "modal-pid/gainset/1"
N_MAX = 8                 # largest plant order the chip's arrays hold
VERSION_MAX = (1 << 63) - 1
MAX_DOC_BYTES = 64 * 1024        # largest document, bytes of UTF-8 JSON
MAX_DEPTH = 16                   # deepest nesting of arrays and objects (the document itself is 1)
VERSION_AHEAD_MS = 86_400_000    # a unit refuses a version this far ahead of its UTC clock in ms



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


def parse(raw, *, node: int | None = None, key: bytes | None = None,
          active_version: int | None = None) -> GainSet:
    """Parse and check a gain set; raise :class:`GainSetError` (with ``.reason``) on the first fault.

    ``raw`` is bytes/str (a payload or file) or an already-decoded dict. Checks, in order:
    the bounds (:data:`MAX_DOC_BYTES`, :data:`MAX_DEPTH`, before any parsing; a dict by its
    canonical form), malformed, schema, checksum, signature (only when ``key`` is given), node, dimensions,
    overflow (int32 values, int64 accumulators, Q-formats), replay (``version <= active_version``).
    """
    doc = _document(raw)
    _check_authentic(doc, key)
    doc_node = read_int(doc, "node", 1, 127)
    if node is not None and doc_node != node:
        raise GainSetError(f"gain set: for node {doc_node}, this unit is node {node}", reason=Reason.NODE)
    version = read_int(doc, "version", 1, VERSION_MAX)
    n = doc.get("n")
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= N_MAX:
        raise GainSetError(f"gain set: expected 'n' in 1..{N_MAX}, found {n!r}"[:200], reason=Reason.DIMENSIONS)
    A, sA = read_coeffs(doc, "A", n, rows=n)
    B, sB = read_coeffs(doc, "B", n)
    C, sC = read_coeffs(doc, "C", n)
    F, sF = read_coeffs(doc, "F", n)
    K, sK = read_coeffs(doc, "K", n + 1)
    q = doc.get("q_format")
    if not isinstance(q, dict):
        raise GainSetError("gain set: expected object 'q_format' with 'x' and 'u'", reason=Reason.MALFORMED)
    sX, sU = read_int(q, "x", 0, 24, "q_format"), read_int(q, "u", 0, 24, "q_format")
    io = read_io(doc)
    check_headroom(sX, sU, sK, io["adc_bits"], io["dac_bits"])
    check_accumulators(n=n, A=A, sA=sA, B=B, sB=sB, C=C, sC=sC, F=F, sF=sF, K=K, sK=sK, sX=sX, sU=sU,
                        adc_bits=io["adc_bits"], adc_zero=io["adc_zero"], dac_bits=io["dac_bits"],
                        dac_zero=io["dac_zero"])
    if active_version is not None and version <= active_version:
        raise GainSetError(f"gain set: version {version} is not newer than the active version {active_version}",
                           reason=Reason.REPLAY)
    return GainSet(node=doc_node, version=version, n=n, A=A, sA=sA, B=B, sB=sB, C=C, sC=sC, F=F, sF=sF,
                   K=K, sK=sK, sX=sX, sU=sU, **io, checksum=doc["checksum"], doc=doc)


def _document(raw) -> dict:
    """The document of ``raw`` (bytes/str, or a decoded dict held to the same bounds by its canonical form)."""
    if isinstance(raw, (bytes, bytearray, memoryview, str)):
        doc = loads(raw)
    else:
        doc = raw
        try:
            _within(canonical(doc))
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
        raise GainSetError(f"gain set: expected schema '{SCHEMA}', found {doc.get('schema')!r}"[:200],
                           reason=Reason.SCHEMA)
    return doc


def _check_authentic(doc: dict, key: bytes | None) -> None:
    """The checksum always; the HMAC signature when the unit has a ``key``."""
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
