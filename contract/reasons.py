"""The refusal codes of the contract: one closed set for gain sets, set-points and their acks.

Standard library only, so the local unit may import it; :mod:`contract.errors` and
:mod:`contract.messages` both read it.
"""
from __future__ import annotations

from enum import IntEnum


class Reason(IntEnum):
    """Why a push was refused, a closed set of codes as a chip keeps them (0: it was not).

    On the wire an ack carries the code's lower-case name (:attr:`wire`):

    ==========  ========  =====================================================================
    wire        kinds     meaning
    ==========  ========  =====================================================================
    null        both      not refused (code 0, ``NONE``)
    malformed   both      not a JSON envelope, a bad request id or apply_at, a request already
                          pending, a set-point not a finite number, a document that does not parse
    schema      gainset   the document's schema is not ``modal-pid/gainset/1``
    checksum    gainset   the checksum does not match the content
    signature   gainset   unsigned where the unit has a key, or signed with another key
    node        gainset   made for another node
    dimensions  gainset   ``n`` or a coefficient block of the wrong size
    overflow    gainset   an integer or an accumulator outside its range
    replay      gainset   version not newer than the replay floor (the highest version applied),
                          or than a staged set due no later; or a staged set superseded
    io          gainset   converter scaling differs from the running set
    late        both      ``apply_at`` has already passed
    range       setpoint  ``y0`` outside the ADC span
    missing     file      a gain-set file that cannot be read (at start-up, not on the wire)
    rejected    both      any other refusal (and a code this version does not know)
    ahead       both      ``apply_at`` beyond the staging horizon, or a version too far ahead of
                          the unit's clock (see ``local_unit.admission``)
    ==========  ========  =====================================================================

    :class:`contract.errors.GainSetError` carries one of these as its ``reason`` (``schema`` to
    ``replay``, ``malformed``, ``missing``).
    """
    NONE = 0            # not refused
    MALFORMED = 1       # not an envelope or document that parses
    SCHEMA = 2          # another schema
    CHECKSUM = 3        # the checksum does not match the content
    SIGNATURE = 4       # unsigned where a key is set, or another key
    NODE = 5            # for another node
    DIMENSIONS = 6      # n or a block of the wrong size
    OVERFLOW = 7        # a value or an accumulator out of range
    REPLAY = 8          # not newer than the replay floor or a staged set due first; or superseded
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
