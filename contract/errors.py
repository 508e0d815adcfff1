"""Exceptions of the wire contracts (like ``can/exceptions.py``): all subclass ValueError.

Fields are passed to the constructor, as python-can's ``CanError(message, error_code=...)``.
"""
from .reasons import Reason


class ContractError(ValueError):
    """Something on the wire or in a contract document is not as the contract says."""


class FrameError(ContractError):
    """A CAN frame that does not decode or encode.

    Parameters
    ----------
    message : str
        One line naming what was expected and what was found.
    kind : str
        Which check failed: ``'id'`` (not an identifier of this contract), ``'length'``,
        ``'crc'`` or ``'field'`` (a value or reserved bit outside the contract).
    """

    def __init__(self, message: str, kind: str = "field"):
        super().__init__(message)
        self.kind = kind


class GainSetError(ContractError):
    """A gain-set document that is malformed, inconsistent, unsafe or not authentic.

    Parameters
    ----------
    message : str
        One line naming what was expected and what was found.
    reason : contract.reasons.Reason
        The refusal code (``Reason.MALFORMED``, ``Reason.CHECKSUM``, ``Reason.REPLAY``, ...); an
        ack carries it on the wire as ``reason.wire``.
    """

    def __init__(self, message: str, reason: Reason = Reason.MALFORMED):
        super().__init__(message)
        self.reason = reason
