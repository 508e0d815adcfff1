"""Exceptions of the wire contracts (like ``can/exceptions.py``): all subclass ValueError."""


class ContractError(ValueError):
    """Something on the wire or in a contract document is not as the contract says."""


class FrameError(ContractError):
    """A CAN frame that does not decode: wrong id, length, CRC or field value."""


class GainSetError(ContractError):
    """A gain-set document that is malformed, inconsistent, unsafe or not authentic."""
