"""The unit's manual mode (issue 11) as a chip keeps it: who sets the output, the manual count, its lease.

A mode item staged by the link (:class:`~local_unit.staged.Staged` of ``StageKind.MODE``)
is applied at a sample boundary (:meth:`Manual.apply`). While the control state is not
``AUTO`` every sample with a valid measurement runs the observer on y and u and drives the
manual count (:func:`local_unit.loop.track`), so the velocity form's state is the output
applied and ``auto`` continues from it without a bump. The lease counts the samples left of
a manual request; when it runs out the output stays and the state becomes ``HOLD`` (the unit
counts the lapse as ``Fault.LEASE``; :meth:`Manual.tick` says when). The safe output ends a
manual request the same way (:meth:`Manual.on_safe`): once y returns the unit holds the safe
output until an explicit auto or manual request.

Integers only; state fixed in size (three fields: ``Chip.unit`` of :mod:`local_unit.footprint`).
"""
from __future__ import annotations

from . import loop
from .staged import Control, Staged


class Manual:
    """Control state (:class:`Control`), the manual DAC count (absolute) and the lease left."""

    __slots__ = ("control", "dac", "lease")

    def __init__(self):
        self.control = Control.AUTO
        self.dac = 0              # the manual output, absolute DAC counts (clamped to the limits)
        self.lease = 0            # samples left of the manual request's lease

    @property
    def auto(self) -> bool:
        return self.control == Control.AUTO

    def apply(self, s: loop.LoopQ31, item: Staged) -> int:
        """Apply a mode item at a boundary; returns the DAC count it puts in force (for the ack).

        Auto: the loop's last output, which its velocity form continues from. Manual: the
        item's count clamped to the limits (:func:`local_unit.loop.limit`), leased for
        ``item.lease`` samples from this one; a manual request renews a running lease.
        """
        if item.value is None:
            self.control, self.lease = Control.AUTO, 0
            return s.dac_prev + s.dac_zero
        self.control, self.dac, self.lease = Control.MANUAL, loop.limit(s, item.dac), max(1, item.lease)
        return self.dac

    def output(self, s: loop.LoopQ31, adc: int) -> int:
        """A sample with a valid ADC count while not in auto: observer on, output the manual count."""
        return loop.track(s, adc, self.dac)

    def on_safe(self, dac: int) -> None:
        """The unit went to its safe output ``dac``: a manual request ends in ``HOLD`` at it."""
        if self.control != Control.AUTO:
            self.control, self.dac, self.lease = Control.HOLD, dac, 0

    def tick(self) -> bool:
        """One sample closed: the lease loses a sample; True when it ran out just now (state ``HOLD``)."""
        if self.control != Control.MANUAL:
            return False
        self.lease -= 1
        if self.lease > 0:
            return False
        self.control = Control.HOLD
        return True
