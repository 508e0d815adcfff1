"""What a control push (set-point or mode, :mod:`contract.messages`) must pass before the unit's link stages it.

Pure rules with the link's plain state, no Zenoh and no clock of its own; each refusal is a
:class:`contract.messages.MessageError` with its reason and one line of prose. Set-points and
modes (manual / auto) share one scheme (:func:`check`):

- **signature** (``signature``): with a key, the push must carry its HMAC
  (:func:`contract.messages.push_signed`); without one, every push is refused unless the link
  allows unsigned pushes (as for gain sets);
- **node** (``node``): the push names this unit's node (the signature covers it);
- **replay** (``replay``): ``issued_ms`` above every push of its kind the link accepted before
  (the link keeps one floor per kind);
- **clock** (``ahead`` / ``late``): ``issued_ms`` at most ``VERSION_AHEAD_MS`` past the unit's
  UTC clock and at most ``CONTROL_MAX_AGE_MS`` behind it.

A signed push always names its node and issue time (the contract refuses one that does not);
an unsigned set-point, which a unit that allows unsigned pushes takes, may omit them, and
then has no replay floor. What the checked push stages is :func:`item`: a set-point inside
the ADC span of the running set (else ``range``), or a mode whose lease in seconds becomes
samples (:func:`lease_samples`) with the unit's sample period: the link's ``sample_period_s``
if given, else the period its gain set was designed for (``design.model.dt`` of the document).
"""
from __future__ import annotations

import math

from contract.gainset import VERSION_AHEAD_MS
from contract.messages import CONTROL_MAX_AGE_MS, MessageError, Reason, describe, push_signed

from . import payloads
from .fixed import INT32_MAX
from .staged import Staged, StageKind

_WHAT = {"setpoint": "set-point", "mode": "mode"}


def no_key(kind: str) -> str:
    """The refusal line of a unit without a key that does not allow unsigned pushes."""
    return (f"{kind}: this unit has no key and refuses every {_WHAT[kind]} push; give it the supervisor's key "
            "(supervisor keygen, then --key-file or the default key file) or start it with --allow-unsigned")



def check(env: dict, kind: str = "mode", *, node: int, key: bytes | None, allow_unsigned: bool, floor_ms: int,
          now_ms: int) -> None:
    """Refuse a decoded control push ``env`` of ``kind`` that this unit must not stage (see the module's rules)."""
    if key is not None and not push_signed(env, key):
        found = "none" if env.get("signature") is None else "another key's"
        raise MessageError(f"{kind}: expected the signature of this unit's key, found {found}", Reason.SIGNATURE)
    if key is None and not allow_unsigned:
        raise MessageError(no_key(kind), Reason.SIGNATURE)
    if env.get("node", node) != node:
        raise MessageError(f"{kind}: for node {env['node']}, this unit is node {node}", Reason.NODE)
    issued = env.get("issued_ms")
    if issued is None:
        return
    if issued <= floor_ms:
        raise MessageError(f"{kind}: issued_ms {issued} is not newer than the last {_WHAT[kind]} push accepted "
                           f"({floor_ms})", Reason.REPLAY)
    if issued > now_ms + VERSION_AHEAD_MS:
        raise MessageError(f"{kind}: expected issued_ms <= {now_ms + VERSION_AHEAD_MS} (a day past this unit's "
                           f"clock in ms), found {issued}", Reason.AHEAD)
    if issued < now_ms - CONTROL_MAX_AGE_MS:
        raise MessageError(f"{kind}: expected issued_ms >= {now_ms - CONTROL_MAX_AGE_MS} (at most "
                           f"{CONTROL_MAX_AGE_MS // 1000} s before this unit's clock), found {issued}", Reason.LATE)


def item(env: dict, kind: str, request: str, gs, sample_period_s: float | None = None) -> Staged:
    """The item a checked control push stages for the running set ``gs`` (``range``, ``rejected`` if it cannot).

    A set-point: ``y0`` inside the set's ADC span. A mode: ``u`` (None for auto) and the
    lease in samples (:func:`lease_samples`; 0 for auto).
    """
    at = env.get("apply_at")
    if kind == "setpoint":
        y0, span = float(env["y0"]), payloads.adc(gs)
        if not span.lo <= y0 <= span.hi:
            raise MessageError(describe(Reason.RANGE, f"[{span.lo:.6g}, {span.hi:.6g}]", repr(env["y0"])),
                               Reason.RANGE)
        return Staged(StageKind.SETPOINT, y0, at, request)
    if env["mode"] != "manual":
        return Staged(StageKind.MODE, None, at, request, lease=0)
    lease = lease_samples(env["lease_s"], period_s(gs, sample_period_s))
    return Staged(StageKind.MODE, float(env["u"]), at, request, lease=lease)


def period_s(gs, sample_period_s: float | None = None) -> float | None:
    """The unit's sample period: ``sample_period_s``, else its gain set's design period, else None."""
    if sample_period_s is not None:
        return sample_period_s
    model = (gs.doc.get("design") or {}).get("model") or {}
    dt = model.get("dt") if isinstance(model, dict) else None
    return float(dt) if isinstance(dt, (int, float)) and not isinstance(dt, bool) and dt > 0 else None


def lease_samples(lease_s: float, period: float | None) -> int:
    """The lease as whole samples (rounded up, at least one); MessageError when the period is unknown."""
    if period is None:
        raise MessageError("mode: this unit does not know its sample period (no design.model.dt in its gain set); "
                           "a manual lease cannot be counted", Reason.REJECTED)
    return int(min(max(1, math.ceil(lease_s / period - 1e-9)), INT32_MAX))
