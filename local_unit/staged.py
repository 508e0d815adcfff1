"""What the unit is given to stage and what it answers: staged items, ack records, sample records.

:class:`Staged` goes in (``Unit.stage``); :class:`AckRecord` comes out of ``Unit.acks``, one per
staged item applied or refused, as codes (:class:`contract.messages.Reason`), never prose;
:class:`Record` is what reading ``Unit.records`` gives for one closed sample.
:func:`refusal` is the boundary's check of a staged gain set against the running one.
"""
from __future__ import annotations

import dataclasses
from enum import IntEnum
from typing import NamedTuple

from contract.reasons import Reason


class StageKind(IntEnum):
    """What a staged item carries."""
    GAINSET = 1
    SETPOINT = 2
    MODE = 3                       # manual output or automatic (issue 11)


class Control(IntEnum):
    """Who sets the output: the loop, a manual request, or nobody any more (its code indexes
    :data:`contract.messages.CONTROLS`).

    ``HOLD``: the lease of a manual request ran out (or the safe output ended it); the output
    stays where it is, the observer runs, until an explicit auto or manual request.
    """
    AUTO = 0
    MANUAL = 1
    HOLD = 2


@dataclasses.dataclass
class Staged:
    """A gain set, set-point or mode waiting for its sample boundary (``apply_at`` None: the next one).

    ``kind`` is a :class:`StageKind`. ``value`` is the :class:`GainSet`, the set-point in
    engineering units, or a mode's manual output in engineering units (None: automatic);
    :meth:`Unit.stage` fills ``q16``, the set-point's integer form (ADC counts from zero,
    Q16), and ``dac``, the manual output's DAC count, so the loop never converts. ``lease``:
    the samples a manual output is leased for (the link computes it from seconds).
    """
    kind: StageKind
    value: object
    apply_at: int | None = None
    token: object = None           # echoed in the ack (the request id)
    q16: int = 0
    dac: int = 0
    lease: int = 0

    def __post_init__(self):
        if not isinstance(self.kind, StageKind):
            raise ValueError(f"staged kind: expected StageKind.GAINSET, SETPOINT or MODE, found {self.kind!r}")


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
        zero in Q16 (``contract.scaling.setpoint_q``). Applied mode: the DAC count in force
        (a manual output after clamping; the loop's last output for auto). Refused: the offending value (the
        set's node id or version), 0 if none.
    sample
        The sample boundary it was applied or refused at (``last_sample`` for a full queue).
    """
    token: object
    ok: bool
    reason: Reason
    value: int
    sample: int


def refusal(gs, node: int, active) -> tuple:
    """(Reason, offending value) for a gain set ``gs`` staged on unit ``node`` running ``active``.

    ``Reason.NONE`` if it may run; else the first of: another node's (its node id), not newer
    than the active version (its version), other converters (0).
    """
    if gs.node != node:
        return Reason.NODE, gs.node
    if gs.version <= active.version:
        return Reason.REPLAY, gs.version
    if gs.io != active.io:
        return Reason.IO, 0
    return Reason.NONE, 0


class Record(NamedTuple):
    """What one sample did, as telemetry and traces read it (built from a ring slot on reading)."""
    sample: int
    y0: float                      # the set-point in force, engineering units
    adc: int | None                # None: no valid measurement (held or safe)
    dac: int
    mode: int                      # the fault state: MODE_NORMAL / HOLD / SAFE
    version: int
    faults: dict                   # every counter by name when the sample closed
    control: int = 0               # :class:`Control` in force during the sample
