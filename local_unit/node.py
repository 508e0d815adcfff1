"""The CAN edge of the local unit: frames from the bus into :class:`~local_unit.unit.Unit`, its answers out.

Everything with time or I/O lives here, never in the loop: the clock and the bus are
passed in, so a test steps :meth:`Node.step_once` with a fake clock and a virtual bus
and never sleeps. Bad frames never stop the node; every fault is counted in
``unit.faults`` (``bus_error`` for error frames, ``send_error`` for frames the bus
would not take: those are dropped, not retried, so a stale output is never sent late).

Bus opening goes through python-can's own configuration (:func:`open_bus`); the
multicast UDP interface is refused because it leaves the loopback host.
"""
from __future__ import annotations

import contextlib
import signal
import threading
import time

import can

from contract import frames as fr

POLL_S = 0.05             # longest single bus.recv wait, so ``stop`` is seen promptly
REFUSED_INTERFACES = ("udp_multicast",)
NODE_DAC_LO, NODE_DAC_HI = fr.DAC_BASE + fr.NODE_MIN, fr.DAC_BASE + fr.NODE_MAX


class BusConfigError(ValueError):
    """A bus configuration this project will not open (one-line message)."""


def resolve_bus_config(interface=None, channel=None, **kw) -> dict:
    """python-can's configuration (flags first, then ``CAN_*`` env vars and config file), checked."""
    given = {k: v for k, v in dict(kw, interface=interface, channel=channel).items() if v is not None}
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
        Further ``can.Bus`` arguments (e.g. ``receive_own_messages``).

    Raises
    ------
    BusConfigError
        For ``udp_multicast``, or when python-can has no interface configured.
    """
    config = resolve_bus_config(interface, channel, **kw)
    try:
        return can.Bus(**config)
    except (can.CanInterfaceNotImplementedError, can.CanInitializationError, OSError, ValueError) as exc:
        raise BusConfigError(f"bus: cannot open interface {config.get('interface')!r} channel "
                             f"{config.get('channel')!r} ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                             + _hint(config, exc)) from None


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



@contextlib.contextmanager
def stop_on_signals(stop: threading.Event):
    """Within the block, SIGTERM and SIGINT set ``stop`` (a clean shutdown); main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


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


class Node:
    """One unit on one bus: receive, dispatch, send, time out, heartbeat.

    Parameters
    ----------
    bus : can.BusABC
    unit : local_unit.unit.Unit
    clock : callable
        Monotonic seconds (passed in; tests use a fake).
    adc_timeout_s : float
        After SYNC opens a sample, how long to wait for a valid ADC before ``unit.expire()``.
    heartbeat_s : float
        Heartbeat period; a boot-up heartbeat goes out first.
    listeners : sequence of can.Listener
        Given every received and every sent message (e.g. a ``can.Logger``).
    """

    def __init__(self, bus, unit, *, clock=time.monotonic, adc_timeout_s: float = 0.5,
                 heartbeat_s: float = 1.0, listeners=()):
        if not adc_timeout_s > 0 or not heartbeat_s > 0:
            raise ValueError(f"node timings: expected adc_timeout_s > 0 and heartbeat_s > 0, "
                             f"found {adc_timeout_s!r}, {heartbeat_s!r}")
        self.bus, self.unit, self.clock = bus, unit, clock
        self.adc_timeout_s, self.heartbeat_s = adc_timeout_s, heartbeat_s
        self.listeners = list(listeners)
        self.samples = 0              # samples closed (one DAC frame each)
        self.sent = 0
        self.deadline = None          # clock time at which the open sample expires
        self._deadline_for = None     # the sample that deadline belongs to
        self.next_heartbeat = None

    # -- output ----------------------------------------------------------------------------
    def send(self, frames) -> None:
        """Send (id, data) pairs; a frame the bus refuses is dropped and counted, never raised."""
        for arbitration_id, data in frames:
            if NODE_DAC_LO <= arbitration_id <= NODE_DAC_HI:
                self.samples += 1
            msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False,
                              timestamp=time.time())
            try:
                self.bus.send(msg, timeout=0.0)
            except (can.CanError, OSError, BufferError):
                self.unit.faults["send_error"] += 1
                continue
            self.sent += 1
            self._tell(msg)

    def _tell(self, msg) -> None:
        for listener in self.listeners:
            listener.on_message_received(msg)

    # -- input -----------------------------------------------------------------------------
    def handle(self, msg) -> None:
        """One received message: error frames counted, remote frames skipped, data frames to the unit."""
        self._tell(msg)
        if msg.is_error_frame:
            self.unit.faults["bus_error"] += 1
            return
        if msg.is_remote_frame:
            return
        if msg.is_extended_id:
            self.unit.faults["unknown_id"] += 1
            return
        self.send(self.unit.on_frame(msg.arbitration_id, bytes(msg.data)))
        self._track_deadline()

    def _track_deadline(self) -> None:
        opened = self.unit.open_sample
        if opened is None:
            self.deadline = self._deadline_for = None
        elif opened != self._deadline_for:
            self._deadline_for = opened
            self.deadline = self.clock() + self.adc_timeout_s

    def poll(self) -> None:
        """Time-driven duties at the current clock: sample deadline and heartbeat."""
        now = self.clock()
        if self.next_heartbeat is None:
            self.send([fr.encode(fr.Heartbeat(node=self.unit.node, state=fr.NMT_BOOTUP))])
            self.next_heartbeat = now
        if now >= self.next_heartbeat:
            self.send([self.unit.heartbeat()])
            self.next_heartbeat = now + self.heartbeat_s
        if self.deadline is not None and now >= self.deadline:
            self.send(self.unit.expire())
            self._track_deadline()

    def wait_s(self) -> float:
        """How long the next ``bus.recv`` may block without missing a duty."""
        now = self.clock()
        due = [t for t in (self.deadline, self.next_heartbeat) if t is not None]
        return max(0.0, min([POLL_S] + [t - now for t in due]))

    def step_once(self, timeout: float | None = 0.0) -> bool:
        """Duties, then at most one received message (waiting up to ``timeout``; None: :meth:`wait_s`).

        Returns True if a message was handled.
        """
        self.poll()
        try:
            msg = self.bus.recv(self.wait_s() if timeout is None else timeout)
        except (can.CanError, OSError):
            self.unit.faults["bus_error"] += 1
            return False
        if msg is None:
            self.poll()
            return False
        self.handle(msg)
        self.poll()
        return True


def run(bus, unit, *, clock=time.monotonic, stop: threading.Event, adc_timeout_s: float = 0.5,
        heartbeat_s: float = 1.0, max_samples: int | None = None, listeners=()) -> Node:
    """Serve ``unit`` on ``bus`` until ``stop`` is set or ``max_samples`` samples have closed.

    Returns the :class:`Node` (its ``samples``/``sent`` counters; faults are in ``unit.faults``).
    """
    node = Node(bus, unit, clock=clock, adc_timeout_s=adc_timeout_s, heartbeat_s=heartbeat_s,
                listeners=listeners)
    while not stop.is_set() and (max_samples is None or node.samples < max_samples):
        node.step_once(None)
    return node
