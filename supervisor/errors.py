"""Exceptions of the supervisor's design core.

Every error the design core raises is a :class:`SupervisorError`, so a caller
(the CLI) can catch one class and print its one-line message. Each subclass
also derives from the built-in it refines (``ValueError`` for bad input,
``RuntimeError`` for a design that cannot be met), like ``can/exceptions.py``.
"""
from __future__ import annotations

__all__ = [
    "SupervisorError",
    "ModelError",
    "SolvabilityError",
    "DiskError",
    "DesignError",
    "QuantisationError",
]


class SupervisorError(Exception):
    """Base of every error raised by the supervisor."""


class ModelError(SupervisorError, ValueError):
    """A plant model (file, shapes or numbers) or a design weight is not as expected."""


class SolvabilityError(SupervisorError, ValueError):
    """A solvability condition of the augmented problem (2.2) fails; the message names it."""


class DiskError(SupervisorError, ValueError):
    """The modal disk |z - alpha| < r is invalid: r <= 0, non-finite, or not inside the unit circle."""


class DesignError(SupervisorError, RuntimeError):
    """No gain could be found whose closed-loop poles all lie in the disk."""


class QuantisationError(SupervisorError, ValueError):
    """Gains or signals cannot be represented in the local unit's fixed-point format."""
