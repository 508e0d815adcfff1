"""What the unit is given to stage and what it answers: staged items, ack records, sample records.

:class:`Staged` goes in (``Unit.stage``); :class:`AckRecord` comes out of ``Unit.acks``, one per
staged item applied or refused, as codes (:class:`contract.messages.Reason`), never prose;
:class:`Record` is what reading ``Unit.records`` gives for one closed sample.
"""
from __future__ import annotations

import dataclasses
from enum import IntEnum
from typing import NamedTuple

from contract.messages import Reason, describe


class StageKind(IntEnum):
    """What a staged item carries."""
    GAINSET = 1
    SETPOINT = 2


@dataclasses.dataclass
class Staged:
    """A gain set or set-point waiting for its sample boundary (``apply_at`` None: the next one).

    ``kind`` is a :class:`StageKind` (the names ``"gainset"``/``"setpoint"`` are still taken
    until ``local_unit/zenoh_link.py`` passes the enum). ``value`` is the :class:`GainSet`
    or the set-point in engineering units; :meth:`Unit.stage` fills ``q16``, the set-point's
    integer form (ADC counts from zero, Q16), so the loop never converts.
    """
    kind: StageKind
    value: object
    apply_at: int | None = None
    token: object = None           # echoed in the ack (the request id)
    q16: int = 0

    def __post_init__(self):
        kind = self.kind
        try:
            self.kind = StageKind[kind.upper()] if isinstance(kind, str) else StageKind(kind)
        except (KeyError, ValueError):
            raise ValueError(f"staged kind: expected StageKind.GAINSET or StageKind.SETPOINT, found {kind!r}") from None


class AckRecord(NamedTuple):
    """The loop's answer to one staged item, in codes (the prose is the edge's, ``describe``).

    token
        The staged item's ``token`` (the request id).
    ok
        True: applied at ``sample``; False: refused.
    reason
        :class:`contract.messages.Reason`: ``NONE`` when applied; ``NODE``, ``REPLAY`` or
        ``IO`` refused at the boundary; ``REJECTED`` when the staging queue was full.
    value
        Applied gain set: its version. Applied set-point: its integer form, ADC counts from
        zero in Q16 (``contract.scaling.setpoint_q``). Refused: the offending value (the
        set's node id or version), 0 if none.
    sample
        The sample boundary it was applied or refused at (``last_sample`` for a full queue).
    """
    token: object
    ok: bool
    reason: Reason
    value: int
    sample: int


class Record(NamedTuple):
    """What one sample did, as telemetry and traces read it (built from a ring slot on reading)."""
    sample: int
    y0: float                      # the set-point in force, engineering units
    adc: int | None                # None: no valid measurement (held or safe)
    dac: int
    mode: int
    version: int
    faults: dict                   # every counter by name when the sample closed



def legacy_ack(record: AckRecord, extra) -> tuple:
    """``(token, ok, value, sample)`` as the old ack deque held it (for ``AckQueue.popleft``).

    ``value``: the version, the set-point in engineering units (``extra``), or for a refusal
    its prose, made here at the edge from the codes. Remove with ``popleft``.
    """
    if record.ok:
        return record.token, True, record.value if extra is None else extra, record.sample
    return record.token, False, describe(record.reason, expected=extra, found=record.value), record.sample
