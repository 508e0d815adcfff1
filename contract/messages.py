"""The Zenoh messages of the supervisor <-> unit link (contract ``modal-pid/zenoh/1``), as data.

Both ends read this module: the supervisor builds a push with :func:`encode_push` and
reads acks with :meth:`Ack.from_json`; the unit parses a push with :func:`decode_push`
and answers with :meth:`Ack.to_json`. The key each message travels on: :mod:`contract.keys`.

Payloads (JSON, UTF-8; a key in ``[...]`` is present only in some messages):

==============  ================================================================================
message         payload
==============  ================================================================================
gainset push    {"request": id, "apply_at": sample|null, "gainset": <gain-set document>}
setpoint push   {"request": id, "apply_at": sample|null, "y0": float, ["node": int, "issued_ms": int],
                ["signature": str]}
mode push       {"request": id, "apply_at": sample|null, "node": int, "mode": "manual"|"auto",
                ["u": float, "lease_s": float], "issued_ms": int, ["signature": str]}
ack             {"request": id|null, "kind": "gainset"|"setpoint"|"mode", "ok": bool,
                "version": int|null, "reason": str|null, "message": str|null,
                "sample": int|null, ["stored": bool|null], ["y0": float],
                ["control": str, "u": float]}
telemetry       {"node", "sample", "y0", "y", "u", "adc", "dac", "mode", "control", "version",
                "faults": {kind: count}, "time_unix_s"}
state           {"node", "version", "gainset": <document>, "mode", "control", "sample", "y0",
                "faults", "pending", "lease_samples", "lease_expired", "sample_time_unix_s",
                "time_unix_s"}
==============  ================================================================================

Request ids are 1-64 characters of ``[A-Za-z0-9_.:-]`` (the supervisor sends a uuid4 hex,
:func:`new_request`). ``apply_at`` is the absolute sample number whose computation first
uses the new value (null: the next sample boundary); one already passed is refused as
``late``, one more than ``APPLY_AT_HORIZON`` samples past the unit's last closed sample
as ``ahead``.

Bounds of a push, checked on its raw bytes before it is parsed (:func:`decode_push`); a
payload beyond them is refused as ``malformed`` and acked with its salvaged request id:

====================  ========  ====================================================
bound                 value     why
====================  ========  ====================================================
``MAX_PUSH_BYTES``    66560     one gain set (``MAX_DOC_BYTES``) and 1 KiB of envelope
``MAX_PUSH_DEPTH``    17        the envelope is one level around the document
``APPLY_AT_HORIZON``  32768     the reach of the 16-bit sample number of the CAN frames
                                (``SAMPLE_WINDOW``): a staged item is due within it
====================  ========  ====================================================

Acks: ``ok: true`` is sent only once the loop applied the item at a sample boundary
(``sample`` is that sample; ``version`` the gain set in force). A gain set's ok-ack goes
out after the unit's store was written and carries ``stored`` (true/false; null without
a store, or when the supervisor confirmed a lost ack by the state query); a set-point's
carries ``y0``, the value in force. ``ok: false`` is sent at once with ``reason``, a code
of :class:`Reason` on the wire, and ``message``, one line of text. A payload too broken
to name its request is acked with the request id recovered from its text, or ``null``.

Mode push (manual mode, issue 11): ``"manual"`` makes the unit drive the output ``u``
(engineering units, converted with the gain set's DAC scaling and clamped to its output
limits) while its observer keeps running on y and u; ``"auto"`` returns to the loop, whose
velocity form continues from the output in force (bumpless both ways). ``lease_s`` (in
(0, ``MAX_LEASE_S``]) starts when the request is applied; every manual request renews it; when
it runs out the unit keeps its output and its control state becomes ``"hold"`` until an
explicit auto or manual. A mode's ok-ack carries ``control``, the state applied, and ``u``,
the output in force (after clamping).

Control pushes (set-points and modes) are signed and replay-protected the same way.
``node`` is the unit's node; ``issued_ms`` the sender's UTC clock in ms, above every push of
that kind the unit accepted before (its replay floor, else ``replay``), at most
``VERSION_AHEAD_MS`` past the unit's clock (else ``ahead``) and at most
``CONTROL_MAX_AGE_MS`` behind it (else ``late``). ``signature`` is
``"hmac-sha256:" + hex(HMAC-SHA256(key, canonical(push - {request, signature})))`` with the
key of the gain sets (:func:`sign_push`): it covers every field but the request id, ``apply_at``
included. A unit with a key takes only pushes signed with it, one without a key none unless it
allows unsigned pushes (``signature``). The supervisor always sends ``node`` and ``issued_ms``;
a mode push must carry them, a set-point only when it is signed (an unsigned one without them,
to a unit that allows unsigned pushes, has no replay floor). The kinds' required fields differ
(``y0``, ``mode``), so a signed push of one kind never passes as the other.

Telemetry: the newest sample at most every ``telemetry_period_s`` (default 0.1 s); ``y``
and ``u`` in engineering units (``y`` null in a held sample), ``faults`` only the
non-zero counters, ``time_unix_s`` the unit's clock when sent. ``mode``: 0 normal,
1 hold, 2 safe (the fault state); ``control`` one of :data:`CONTROLS` (``"auto"``, ``"manual"``,
``"hold"``: a manual lease ran out, or the safe output ended a manual request). State: ``sample_time_unix_s`` is when the unit's link last saw a new
sample (null before the first), so a reader can age a unit whose loop has stopped.

Standard library only, so the local unit may import it.
"""
from __future__ import annotations

import hmac
import json
import math
import re
import uuid
from dataclasses import dataclass

from .errors import ContractError
from .frames import SAMPLE_WINDOW
from .gainset import MAX_DEPTH, MAX_DOC_BYTES, compute_signature
from .jsondoc import bounded_text
from .reasons import Reason

MAX_PUSH_BYTES = MAX_DOC_BYTES + 1024       # a push envelope: one gain set and 1 KiB of envelope
MAX_PUSH_DEPTH = MAX_DEPTH + 1              # the envelope is one level around the document
APPLY_AT_HORIZON = SAMPLE_WINDOW            # apply_at at most this many samples past the last closed one
REQUEST_RE = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
_SALVAGE_RE = re.compile(rb'"request"\s*:\s*"([A-Za-z0-9_.:-]{1,64})"')
KINDS = ("gainset", "setpoint", "mode")
MODES = ("manual", "auto")                  # what a mode push asks for
CONTROLS = ("auto", "manual", "hold")       # the unit's control state by its code (0, 1, 2)
MAX_LEASE_S = 3600.0                        # a manual lease is at most an hour
CONTROL_MAX_AGE_MS = 600_000                # a control push issued more than 10 min before the unit's clock is late
MODE_MAX_AGE_MS = CONTROL_MAX_AGE_MS        # the name of manual mode (issue 11)


_DESCRIPTIONS = {
    Reason.NODE: "gain set: for node {found}, this unit is node {expected}",
    Reason.REPLAY: "gain set: version {found} is not newer than the active version {expected}",
    Reason.IO: "gain set: converter scaling differs from the running set (expected {expected}, found {found})",
    Reason.LATE: "apply_at {found} has passed (last sample {expected})",
    Reason.RANGE: "setpoint: expected y0 in the ADC span {expected}, found {found}",
}


def describe(reason: Reason, expected=None, found=None) -> str:
    """One line of prose for a refusal code (the edge's job, never the loop's).

    Parameters
    ----------
    reason : Reason
    expected, found
        What the unit expected and what it found (a node id, a version, a span, ...).
    """
    template = _DESCRIPTIONS.get(reason)
    if template is None:
        template = "{name}" if expected is None and found is None else "{name}: expected {expected}, found {found}"
    return template.format(name=reason.wire or "ok", expected=expected, found=found)


class MessageError(ContractError):
    """A push refused before it is staged: ``reason`` a :class:`Reason`, ``request`` if one was found."""

    def __init__(self, message: str, reason: Reason = Reason.MALFORMED, request: str | None = None):
        super().__init__(message)
        self.reason, self.request = reason, request


def new_request() -> str:
    """A fresh request id (uuid4 hex, inside :data:`REQUEST_RE`)."""
    return uuid.uuid4().hex


def _check_envelope(kind: str, env: dict) -> str:
    """The request id of a push envelope of ``kind``; :class:`MessageError` (malformed) if it is not one."""
    if kind not in KINDS:
        raise ValueError(f"push kind: expected one of {KINDS}, found {kind!r}")
    req = env.get("request")
    if not isinstance(req, str) or not REQUEST_RE.match(req):
        raise MessageError(f"{kind}: expected a 'request' id (1-64 of [A-Za-z0-9_.:-]), found {req!r}"[:200])
    at = env.get("apply_at")
    if at is not None and (isinstance(at, bool) or not isinstance(at, int) or at < 0):
        raise MessageError(f"{kind}: expected 'apply_at' a sample number >= 0 or null, found {at!r}"[:200],
                           request=req)
    if kind == "setpoint":
        y0 = env.get("y0")
        if not _finite(y0):
            raise MessageError(f"setpoint: expected a finite number 'y0', found {y0!r}"[:200], request=req)
        _check_issue(env, req, kind, required="signature" in env)
    elif kind == "mode":
        _check_issue(env, req, kind, required=True)
        _check_mode(env, req)
    return req


def _finite(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _check_issue(env: dict, req: str, kind: str, required: bool) -> None:
    """``node`` and ``issued_ms`` (integers >= 0; checked when present unless ``required``) and ``signature``."""
    for key in ("node", "issued_ms"):
        v = env.get(key)
        if (required or key in env) and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
            raise MessageError(f"{kind}: expected an integer >= 0 {key!r}, found {v!r}"[:200], request=req)
    if not isinstance(env.get("signature", ""), str):
        raise MessageError(f"{kind}: expected a string 'signature', found {env.get('signature')!r}"[:200],
                           request=req)


def _check_mode(env: dict, req: str) -> None:
    """The fields of a mode push but the issue fields (:class:`MessageError`, malformed, naming the first bad one)."""
    def bad(what, key):
        return MessageError(f"mode: expected {what} {key!r}, found {env.get(key)!r}"[:200], request=req)
    if env.get("mode") not in MODES:
        raise bad("'manual' or 'auto' as", "mode")
    if env["mode"] == "auto":
        if "u" in env or "lease_s" in env:
            raise MessageError("mode: expected no 'u' or 'lease_s' with 'auto', found "
                               f"{ {k: env[k] for k in ('u', 'lease_s') if k in env} }"[:200], request=req)
        return
    if not _finite(env.get("u")):
        raise bad("a finite number", "u")
    lease = env.get("lease_s")
    if not _finite(lease) or not 0 < lease <= MAX_LEASE_S:
        raise bad(f"seconds in (0, {MAX_LEASE_S:g}] as", "lease_s")


def mode_body(node: int, mode: str, issued_ms: int, u: float | None = None, lease_s: float | None = None) -> dict:
    """The body of a mode push (:func:`encode_push` adds request and apply_at; :func:`sign_push` signs it)."""
    body = {"node": node, "mode": mode, "issued_ms": issued_ms}
    if mode == "manual":
        body.update(u=u, lease_s=lease_s)
    return body


def setpoint_body(node: int, y0: float, issued_ms: int) -> dict:
    """The body of a set-point push as the supervisor sends it (:func:`sign_push` signs it)."""
    return {"node": node, "y0": y0, "issued_ms": issued_ms}


def sign_push(body: dict, apply_at: int | None, key: bytes) -> dict:
    """A control push's ``body`` with its ``signature``: HMAC-SHA256 with ``key`` over the push without request id.

    ``apply_at`` is the one :func:`encode_push` will be given: the signature covers it.
    """
    core = {k: v for k, v in body.items() if k != "signature"}
    return dict(core, signature=compute_signature(dict(core, apply_at=apply_at), key))


def push_signed(env: dict, key: bytes) -> bool:
    """True if the control push ``env`` (as decoded) carries the signature of ``key`` (compared in constant time)."""
    found = env.get("signature")
    expected = compute_signature({k: v for k, v in env.items() if k != "request"}, key)
    return isinstance(found, str) and hmac.compare_digest(found.encode(), expected.encode())


sign_mode, mode_signed = sign_push, push_signed     # the names of manual mode (issue 11)


def encode_push(request: str, apply_at: int | None, body: dict) -> str:
    """The JSON text of a push ``{"request", "apply_at", **body}`` (body: ``{"gainset": doc}``, a set-point's or a mode's).

    Raises
    ------
    MessageError
        What :func:`decode_push` would refuse: a bad request id, ``apply_at``, ``y0`` or mode field.
    """
    env = dict({"request": request, "apply_at": apply_at}, **body)
    _check_envelope("mode" if "mode" in body else "setpoint" if "y0" in body else "gainset", env)
    return json.dumps(env, allow_nan=False)


def decode_push(raw: bytes, kind: str) -> tuple[str, dict]:
    """``(request, envelope)`` of a push payload of ``kind`` (one of :data:`KINDS`); raise :class:`MessageError` if it is not one.

    The payload's size and nesting are bounded first (:data:`MAX_PUSH_BYTES`,
    :data:`MAX_PUSH_DEPTH`: :func:`contract.jsondoc.bounded_text`), before it is parsed.
    The request id is recovered even from a truncated or refused payload
    (``MessageError.request``), so its sender gets the ack. The gain-set document itself is not checked here
    (:func:`contract.gainset.parse` is).
    """
    m = _SALVAGE_RE.search(raw[:4096])
    salvaged = m.group(1).decode("ascii") if m else None
    try:
        text = bounded_text(raw, MAX_PUSH_BYTES, MAX_PUSH_DEPTH)
    except ValueError as exc:
        raise MessageError(f"{kind}: {exc}"[:200], request=salvaged) from None
    try:
        env = json.loads(text)
    except ValueError as exc:
        raise MessageError(f"{kind}: expected a JSON envelope, found invalid JSON ({exc})"[:200],
                           request=salvaged) from None
    if not isinstance(env, dict):
        raise MessageError(f"{kind}: expected a JSON object envelope, found {type(env).__name__}", request=salvaged)
    return _check_envelope(kind, env), env


def _opt(d: dict, key: str, types: tuple):
    """``d[key]`` if absent/None or of ``types`` (never a bool for a number); TypeError otherwise."""
    v = d.get(key)
    if v is not None and (not isinstance(v, types) or (isinstance(v, bool) and bool not in types)):
        raise TypeError(f"ack '{key}': expected {types}, found {v!r}")
    return v


@dataclass(frozen=True)
class Ack:
    """The unit's answer to one push (``ok`` True only once the loop applied it at ``sample``).

    ``stored`` travels only in a gain set's ok-ack, ``y0`` only in a set-point's, ``control``
    and ``u`` only in a mode's (:meth:`to_dict`); :meth:`from_json` reads them the same way, so the two are symmetric.
    """
    request: str | None
    kind: str
    ok: bool
    version: int | None = None
    reason: Reason = Reason.NONE
    message: str | None = None
    sample: int | None = None
    stored: bool | None = None      # gain sets: the store was written (None: no store)
    y0: float | None = None         # set-points: the value in force
    control: str | None = None      # modes: the control state applied (one of CONTROLS)
    u: float | None = None          # modes: the output in force, engineering units

    def to_dict(self) -> dict:
        """The ack as its JSON object (``reason`` as its wire name)."""
        d = {"request": self.request, "kind": self.kind, "ok": self.ok, "version": self.version,
             "reason": self.reason.wire, "message": self.message, "sample": self.sample}
        if self.ok and self.kind == "gainset":
            d["stored"] = self.stored
        elif self.ok and self.kind == "setpoint":
            d["y0"] = self.y0
        elif self.ok and self.kind == "mode":
            d["control"], d["u"] = self.control, self.u
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False)

    @classmethod
    def from_json(cls, raw) -> "Ack | None":
        """An ack from its JSON text (bytes or str) or dict; None if it is not one."""
        try:
            d = json.loads(bounded_text(raw, MAX_PUSH_BYTES, MAX_PUSH_DEPTH)) \
                if isinstance(raw, (bytes, bytearray, str)) else dict(raw)
            kind, ok = d["kind"], d["ok"]
            if kind not in KINDS or not isinstance(ok, bool):
                return None
            y0 = _opt(d, "y0", (int, float)) if ok and kind == "setpoint" else None
            u = _opt(d, "u", (int, float)) if ok and kind == "mode" else None
            return cls(request=_opt(d, "request", (str,)), kind=kind, ok=ok, version=_opt(d, "version", (int,)),
                       reason=Reason.from_wire(_opt(d, "reason", (str,))), message=_opt(d, "message", (str,)),
                       sample=_opt(d, "sample", (int,)),
                       stored=_opt(d, "stored", (bool,)) if ok and kind == "gainset" else None,
                       y0=None if y0 is None else float(y0),
                       control=_opt(d, "control", (str,)) if ok and kind == "mode" else None,
                       u=None if u is None else float(u))
        except (ValueError, UnicodeDecodeError, KeyError, TypeError):
            return None
