"""The CAN edge shared by every PC-side process: open a bus, log it, fan frames out to listeners.

Bus opening goes through python-can's own configuration (:func:`open_bus`); the
multicast UDP interface is refused because it leaves the loopback host, and ``vbus`` is
the project's own in-process bus (:mod:`fieldbus.vbus`: frames dispatched by id, like
kernel filters). A refused or unopenable bus raises :class:`BusConfigError` with a one-line
message and a hint. :func:`id_filters` makes the acceptance filters a node asks for.
"""
from __future__ import annotations

import can

from . import vbus

REFUSED_INTERFACES = ("udp_multicast",)
STD_MASK = 0x7FF


class BusConfigError(ValueError):
    """A bus configuration this project will not open (one-line message)."""


def resolve_bus_config(interface=None, channel=None, **kw) -> dict:
    """python-can's configuration (flags first, then ``CAN_*`` env vars and config file), checked."""
    given = {k: v for k, v in dict(kw, interface=interface, channel=channel).items() if v is not None}
    if given.get("interface") == vbus.INTERFACE:
        return given
    try:
        config = can.util.load_config(config=given)
    except can.CanInterfaceNotImplementedError as exc:
        raise BusConfigError(f"bus: cannot open interface {given.get('interface')!r} ({exc})") from None
    iface = config.get("interface")
    if iface in REFUSED_INTERFACES:
        raise BusConfigError(f"bus: interface '{iface}' is refused (it leaves loopback); "
                             f"expected socketcan (vcan0) or virtual")
    return config


def open_bus(interface=None, channel=None, **kw) -> can.BusABC:
    """Open a python-can bus; use it as a context manager (``with open_bus(...) as bus:``).

    Parameters
    ----------
    interface, channel : str or None
        As python-can's ``-i``/``-c``; None falls back to python-can's env vars / config file.
    **kw
        Further ``can.Bus`` arguments (e.g. ``receive_own_messages``, ``can_filters``).

    Raises
    ------
    BusConfigError
        For ``udp_multicast``, or when python-can has no interface configured.
    """
    config = resolve_bus_config(interface, channel, **kw)
    try:
        if config.get("interface") == vbus.INTERFACE:
            return vbus.VBus(**{k: v for k, v in config.items() if k != "interface"})
        return can.Bus(**config)
    except (can.CanInterfaceNotImplementedError, can.CanInitializationError, OSError, ValueError) as exc:
        raise BusConfigError(f"bus: cannot open interface {config.get('interface')!r} channel "
                             f"{config.get('channel')!r} ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                             + _hint(config, exc)) from None


def id_filters(*ids) -> list:
    """python-can ``can_filters`` accepting exactly these standard (11-bit) identifiers.

    On SocketCAN these become kernel filters (the process never wakes for other frames); on
    ``vbus`` they are its routing; on python-can's ``virtual`` bus they are applied after the copy.
    """
    return [{"can_id": i, "can_mask": STD_MASK, "extended": False} for i in ids]


VCAN_UP = "sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0"


def _hint(config, exc) -> str:
    """What to do about a SocketCAN bus that will not open (appended to the one-line error)."""
    if config.get("interface") != "socketcan":
        return ""
    errno_ = getattr(exc, "errno", None) or getattr(getattr(exc, "__cause__", None), "errno", None)
    text = str(exc)
    ch = config.get("channel")
    if errno_ == 97 or "Address family not supported" in text:
        return ("; this kernel has no SocketCAN: run inside scripts/vcan-vm.sh, "
                "or leave out -i/-c to use python-can's in-process virtual bus")
    if errno_ == 19 or "No such device" in text:
        return f"; there is no CAN interface {ch!r}: bring one up with `{VCAN_UP}` (needs root)"
    if errno_ == 100 or "Network is down" in text:
        return f"; {ch!r} is down: `sudo ip link set up {ch}`"
    return ""



def log_listeners(stack, path) -> list:
    """[a ``can.Logger`` for ``path``] stopped when ``stack`` closes, or [] without a path."""
    if not path:
        return []
    logger = open_logger(path)
    stack.callback(logger.stop)
    return [logger]


def open_logger(path):
    """``can.Logger(path)``: .asc, .blf, .log, .csv, ... chosen by suffix (a listener with ``stop()``)."""
    return can.Logger(str(path))


def tell(listeners, msg) -> None:
    """Give ``msg`` to every listener (a ``can.Logger``, a recorder): the one fan-out of every node."""
    for listener in listeners:
        listener.on_message_received(msg)
