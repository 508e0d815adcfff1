"""The Zenoh messages of the supervisor <-> unit link (contract ``modal-pid/zenoh/1``), as data.

Both ends read this module: the supervisor builds a push with :func:`encode_push` and
reads acks with :meth:`Ack.from_json`; the unit parses a push with :func:`decode_push`
and answers with :meth:`Ack.to_json`. Keys are in :mod:`contract.keys`.

Reason codes are a closed set (:class:`Reason`, an ``IntEnum`` as a chip would keep
them); on the wire an ack carries the code's lower-case name (``"replay"``). The unit's
loop returns codes only; the one line of prose in ``message`` is made at the edge
(:func:`describe`). Standard library only, so the local unit may import it.
"""
from __future__ import annotations

import json
import re
import uuid
from dataclasses import asdict, dataclass
from enum import IntEnum

from .errors import ContractError

REQUEST_RE = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
_SALVAGE_RE = re.compile(rb'"request"\s*:\s*"([A-Za-z0-9_.:-]{1,64})"')
KINDS = ("gainset", "setpoint")


class Reason(IntEnum):
    """Why a push was refused (0 means it was not). Wire form: :attr:`wire`."""
    NONE = 0
    MALFORMED = 1       # not an envelope, not JSON, bad request id or apply_at, bad y0
    SCHEMA = 2          # the gain set's schema is not modal-pid/gainset/1
    CHECKSUM = 3
    SIGNATURE = 4       # unsigned where a key is set, or signed with another key
    NODE = 5            # made for another node
    DIMENSIONS = 6      # n or a coefficient block of the wrong size
    OVERFLOW = 7        # an integer or an accumulator outside its range
    REPLAY = 8          # version not newer than the active (or a staged) one
    IO = 9              # converter scaling differs from the running set
    LATE = 10           # apply_at has already passed
    RANGE = 11          # set-point outside the ADC span
    MISSING = 12        # a gain-set file that cannot be read
    REJECTED = 13       # any other refusal

    @property
    def wire(self) -> str | None:
        """The code as it travels in JSON (``None`` for :attr:`NONE`)."""
        return None if self is Reason.NONE else self.name.lower()

    @classmethod
    def from_wire(cls, text) -> "Reason":
        if text is None:
            return cls.NONE
        try:
            return cls[str(text).upper()]
        except KeyError:
            return cls.REJECTED


_DESCRIPTIONS = {
    Reason.NODE: "gain set: for node {found}, this unit is node {expected}",
    Reason.REPLAY: "gain set: version {found} is not newer than version {expected} (active or staged)",
    Reason.IO: "gain set: converter scaling differs from the running set (a gain file from another I/O setup)",
    Reason.LATE: "apply_at {found} has passed (last sample {expected})",
    Reason.RANGE: "setpoint: expected y0 in the ADC span {expected}, found {found}",
}


def describe(reason: Reason, expected=None, found=None) -> str:
    """One line of prose for a code the loop returned (the edge's job, never the loop's)."""
    return _DESCRIPTIONS.get(reason, "{name}").format(name=reason.wire, expected=expected, found=found)


class MessageError(ContractError):
    """A push that is not a valid envelope (``reason`` a :class:`Reason`, ``request`` if one was found)."""

    def __init__(self, message: str, reason: Reason = Reason.MALFORMED, request: str | None = None):
        super().__init__(message)
        self.reason, self.request = reason, request


def new_request() -> str:
    """A fresh request id (uuid4 hex, inside :data:`REQUEST_RE`)."""
    return uuid.uuid4().hex


def encode_push(request: str, apply_at: int | None, body: dict) -> str:
    """The JSON text of a push: ``{"request", "apply_at", **body}`` (body: ``gainset`` or ``y0``)."""
    return json.dumps(dict({"request": request, "apply_at": apply_at}, **body), allow_nan=False)


def decode_push(raw: bytes, kind: str) -> tuple[str, dict]:
    """``(request, envelope)`` of a push payload; raise :class:`MessageError` if it is not one.

    The request id is recovered even from a truncated payload, so its sender gets the ack.
    """
    m = _SALVAGE_RE.search(raw[:4096])
    salvaged = m.group(1).decode("ascii") if m else None
    try:
        env = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise MessageError(f"{kind}: expected a JSON envelope, found invalid JSON ({exc})"[:200],
                           request=salvaged) from None
    if not isinstance(env, dict):
        raise MessageError(f"{kind}: expected a JSON object envelope, found {type(env).__name__}", request=salvaged)
    req = env.get("request")
    if not isinstance(req, str) or not REQUEST_RE.match(req):
        raise MessageError(f"{kind}: expected a 'request' id (1-64 of [A-Za-z0-9_.:-]), found {req!r}"[:200])
    at = env.get("apply_at")
    if at is not None and (isinstance(at, bool) or not isinstance(at, int) or at < 0):
        raise MessageError(f"{kind}: expected 'apply_at' a sample number >= 0 or null, found {at!r}"[:200],
                           request=req)
    return req, env


@dataclass(frozen=True)
class Ack:
    """The unit's answer to one push (``ok`` True only once the loop applied it at ``sample``)."""
    request: str | None
    kind: str
    ok: bool
    version: int | None = None
    reason: Reason = Reason.NONE
    message: str | None = None
    sample: int | None = None
    stored: bool | None = None      # gain sets: the store was written (None: no store)
    y0: float | None = None         # set-points: the value in force

    def to_dict(self) -> dict:
        d = asdict(self)
        d["reason"] = self.reason.wire
        if self.kind != "gainset":
            d.pop("stored")
        if self.kind != "setpoint":
            d.pop("y0")
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), allow_nan=False)

    @classmethod
    def from_json(cls, raw) -> "Ack | None":
        """An ack from its JSON text or dict; None if it is not one."""
        try:
            d = json.loads(raw) if isinstance(raw, (bytes, str)) else dict(raw)
            return cls(request=d.get("request"), kind=str(d["kind"]), ok=d["ok"] is True, version=d.get("version"),
                       reason=Reason.from_wire(d.get("reason")), message=d.get("message"), sample=d.get("sample"),
                       stored=d.get("stored"), y0=d.get("y0"))
        except (ValueError, UnicodeDecodeError, KeyError, TypeError):
            return None
