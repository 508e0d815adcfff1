"""The refusal codes of the contract: one closed set for gain sets, set-points, modes and their acks.

Standard library only, so the local unit may import it; :mod:`contract.errors` and
:mod:`contract.messages` both read it.
"""
from __future__ import annotations

from enum import IntEnum


class Reason(IntEnum):
    """Why a push was refused, a closed set of codes as a chip keeps them (0: it was not).

    On the wire an ack carries the code's lower-case name (:attr:`wire`):

    ==========  ==========  =================================================================
    wire        kinds       meaning
    ==========  ==========  =================================================================
    null        all         not refused (code 0, ``NONE``)
    malformed   all         not a JSON envelope, a bad request id or apply_at, a request
                            already pending, a set-point not a finite number, a bad mode
                            field, a document that does not parse
    schema      gainset     the document's schema is not ``modal-pid/gainset/1``
    checksum    gainset     the checksum does not match the content
    signature   all         unsigned where the unit has a key (or where it has none and does
                            not allow unsigned pushes), or signed with another key
    node        all         made for another node (a set-point's ``node`` when it has one)
    dimensions  gainset     ``n`` or a coefficient block of the wrong size
    overflow    gainset     an integer or an accumulator outside its range
    replay      all         gainset: version not newer than the replay floor (the highest
                            version applied), or than a staged set due no later; or a staged
                            set superseded. setpoint, mode: ``issued_ms`` not above the last
                            one of that kind the unit accepted
    io          gainset     converter scaling differs from the running set
    late        all         ``apply_at`` has already passed; setpoint, mode: ``issued_ms``
                            more than ``CONTROL_MAX_AGE_MS`` behind the unit's clock
    range       setpoint    ``y0`` outside the ADC span
    missing     file        a gain-set file that cannot be read (at start-up, not on the wire)
    rejected    all         any other refusal (a full stage box; a mode lease the unit cannot
                            count) and a code this version does not know
    ahead       all         ``apply_at`` beyond the staging horizon; a version, or a control
                            push's ``issued_ms``, too far ahead of the unit's clock (see
                            ``local_unit.admission``)
    ==========  ==========  =================================================================

    "all" is the three kinds of push: ``gainset``, ``setpoint`` and ``mode``.

    :class:`contract.errors.GainSetError` carries one of these as its ``reason`` (``schema`` to
    ``replay``, ``malformed``, ``missing``).
    """
    NONE = 0            # not refused
    MALFORMED = 1       # not an envelope or document that parses
    SCHEMA = 2          # another schema
    CHECKSUM = 3        # the checksum does not match the content
    SIGNATURE = 4       # unsigned where a key is set (or none is and unsigned is not allowed), or another key
    NODE = 5            # for another node
    DIMENSIONS = 6      # n or a block of the wrong size
    OVERFLOW = 7        # a value or an accumulator out of range
    REPLAY = 8          # not above the replay floor (a version, an issued_ms) or a staged set due first; superseded
    IO = 9              # converter scaling differs from the running set
    LATE = 10           # apply_at has passed
    RANGE = 11          # set-point outside the ADC span
    MISSING = 12        # a gain-set file that cannot be read
    REJECTED = 13       # any other refusal
    AHEAD = 14          # apply_at beyond the staging horizon, or a version beyond the clock bound

    @property
    def wire(self) -> str | None:
        """The code as it travels in JSON (``None`` for :attr:`NONE`)."""
        return None if self is Reason.NONE else self.name.lower()

    @classmethod
    def from_wire(cls, text) -> "Reason":
        """The code of a wire name (``None``: :attr:`NONE`; a name not known: :attr:`REJECTED`)."""
        if text is None:
            return cls.NONE
        try:
            return cls[str(text).upper()]
        except KeyError:
            return cls.REJECTED
