"""What a mode push (manual / auto, :mod:`contract.messages`) must pass before the unit's link stages it.

Pure rules with the link's plain state, no Zenoh and no clock of its own; each refusal is a
:class:`contract.messages.MessageError` with its reason and one line of prose:

- **signature** (``signature``): with a key, the push must carry its HMAC
  (:func:`contract.messages.mode_signed`); without one, every push is refused unless the link
  allows unsigned pushes (as for gain sets);
- **node** (``node``): the push names this unit's node (the signature covers it);
- **replay** (``replay``): ``issued_ms`` above every mode push the link accepted before;
- **clock** (``ahead`` / ``late``): ``issued_ms`` at most ``VERSION_AHEAD_MS`` past the unit's
  UTC clock and at most ``MODE_MAX_AGE_MS`` behind it.

The lease in seconds becomes samples here (:func:`lease_samples`), with the unit's sample
period: the link's ``sample_period_s`` if given, else the period its gain set was designed
for (``design.model.dt`` of the document).
"""
from __future__ import annotations

import math

from contract.gainset import VERSION_AHEAD_MS
from contract.messages import MODE_MAX_AGE_MS, MessageError, Reason, mode_signed

from .fixed import INT32_MAX

NO_KEY = ("mode: this unit has no key and refuses every mode push; give it the supervisor's key "
          "(supervisor keygen, then --key-file or the default key file) or start it with --allow-unsigned")


def check(env: dict, *, node: int, key: bytes | None, allow_unsigned: bool, floor_ms: int, now_ms: int) -> None:
    """Refuse a decoded mode push ``env`` that this unit must not stage (see the module's rules)."""
    if key is not None and not mode_signed(env, key):
        found = "none" if env.get("signature") is None else "another key's"
        raise MessageError(f"mode: expected the signature of this unit's key, found {found}", Reason.SIGNATURE)
    if key is None and not allow_unsigned:
        raise MessageError(NO_KEY, Reason.SIGNATURE)
    if env["node"] != node:
        raise MessageError(f"mode: for node {env['node']}, this unit is node {node}", Reason.NODE)
    issued = env["issued_ms"]
    if issued <= floor_ms:
        raise MessageError(f"mode: issued_ms {issued} is not newer than the last mode push accepted "
                           f"({floor_ms})", Reason.REPLAY)
    if issued > now_ms + VERSION_AHEAD_MS:
        raise MessageError(f"mode: expected issued_ms <= {now_ms + VERSION_AHEAD_MS} (a day past this unit's "
                           f"clock in ms), found {issued}", Reason.AHEAD)
    if issued < now_ms - MODE_MAX_AGE_MS:
        raise MessageError(f"mode: expected issued_ms >= {now_ms - MODE_MAX_AGE_MS} (at most "
                           f"{MODE_MAX_AGE_MS // 1000} s before this unit's clock), found {issued}", Reason.LATE)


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
