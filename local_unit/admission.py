"""What a push must pass before the unit's link stages it, as pure rules (no Zenoh, no clock of its own).

:class:`local_unit.zenoh_link.ZenohLink` calls these with its plain state; each refusal is a
:class:`contract.messages.MessageError` with its reason and one line of prose. The rules,
chosen so that no single push can lock the unit out of later ones:

- **clock bound** (``ahead``): a version at most ``VERSION_AHEAD_MS`` (one day) past the
  unit's UTC clock in ms (:mod:`contract.gainset`; versions default to UTC ms), so no push
  can raise the replay floor out of reach of the versions the supervisor will write;
- **replay** (``replay``): a version above the *replay floor*, the highest version the
  unit ever applied (its active version, or its store's floor,
  :meth:`local_unit.store.Store.floor`), and above every staged set due no later than it
  (those apply first, and the loop would refuse it then). A staged set due *later* does
  not block a lower version: both apply in turn;
- **supersede**: once a set is staged, every staged set of a lower version due no sooner
  is refused at once (``replay``, "superseded"), as the loop would refuse it at its sample;
- **horizon** (``ahead``): ``apply_at`` at most ``APPLY_AT_HORIZON`` samples past the
  last closed sample (:mod:`contract.messages`), so a staged item is due within that many
  samples of a running loop: staged items expire by being applied or refused;
- **room** (``rejected``): no more items pending than the unit's stage box holds, so the
  link's table of pending requests is as bounded as the box (and no ack record is dropped).

A staged set is identified by ``(version, due)``; ``due`` is the boundary it applies at
(:func:`due`).
"""
from __future__ import annotations

from contract.gainset import VERSION_AHEAD_MS
from contract.messages import APPLY_AT_HORIZON, MessageError, Reason, describe


def due(apply_at, last_sample: int) -> int:
    """The sample boundary an item with ``apply_at`` applies at (None, or one not yet reached: the next)."""
    return last_sample + 1 if apply_at is None else max(apply_at, last_sample + 1)


def check_version(version: int, due_at: int, *, now_ms: int, active: int, floor: int, staged=()) -> None:
    """The clock bound and replay for a set of ``version`` due at ``due_at``.

    ``active`` and ``floor``: the unit's active version and replay floor; ``staged``:
    ``(version, due)`` of the gain sets already staged.
    """
    limit = now_ms + VERSION_AHEAD_MS
    if version > limit:
        raise MessageError(f"gain set: expected a version <= {limit} (a day past this unit's clock in ms), "
                           f"found {version}", Reason.AHEAD)
    floor = max(floor, active)
    if version <= floor:
        raise MessageError(describe(Reason.REPLAY, active, version) if floor == active else
                           f"gain set: version {version} is not newer than the replay floor {floor} (the highest "
                           f"version this unit applied; active version {active})", Reason.REPLAY)
    for v, d in staged:
        if d <= due_at and version <= v:
            raise MessageError(f"gain set: version {version} is not newer than the staged version {v} "
                               f"(due at sample {d})", Reason.REPLAY)


def check_staging(apply_at, last_sample: int, pending: int, room: int, kind: str) -> None:
    """Late, beyond the horizon, or no room left (``pending`` items of ``room``)."""
    if apply_at is not None and apply_at <= last_sample:
        raise MessageError(describe(Reason.LATE, last_sample, apply_at), Reason.LATE)
    if apply_at is not None and apply_at > last_sample + APPLY_AT_HORIZON:
        raise MessageError(f"apply_at {apply_at} is beyond the staging horizon (expected <= "
                           f"{last_sample + APPLY_AT_HORIZON}: last sample {last_sample} + {APPLY_AT_HORIZON})",
                           Reason.AHEAD)
    if pending >= room:
        raise MessageError(f"{kind}: the unit already holds {pending} staged items, its most; "
                           "try again once one has applied", Reason.REJECTED)


def superseded(version: int, due_at: int, staged: dict) -> list:
    """The keys of ``staged`` (key -> ``(version, due)``) a set of ``version`` due at ``due_at`` supersedes."""
    return [k for k, (v, d) in staged.items() if v < version and d >= due_at]


def superseded_line(old: tuple, new: tuple) -> str:
    """The refusal of a superseded set: ``old`` and ``new`` are ``(version, due)``."""
    return (f"gain set: staged version {old[0]} (due at sample {old[1]}) superseded by version {new[0]} "
            f"(due at sample {new[1]})")
