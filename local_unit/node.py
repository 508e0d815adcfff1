"""The CAN edge of the local unit: frames from the bus into :class:`~local_unit.unit.Unit`, its answers out.

Everything with time or I/O lives here, never in the loop: the clock and the bus are
passed in, so a test steps :meth:`Node.step_once` with a fake clock and a virtual bus
and never sleeps. Bad frames never stop the node; every fault is counted by
``unit.count``: ``bus_error`` for error frames, ``remote`` for remote (RTR) frames,
``unknown_id`` for extended identifiers (the contract has only 11-bit ones),
``send_error`` for frames the bus would not take (dropped, not retried, so a stale
output is never sent late).

Opening the bus and logging it are the PC side's business (:mod:`fieldbus.can_bus`); :func:`run`
sets the unit's acceptance filters on it (:func:`unit_filters`: SYNC and its own ADC id; kernel
filters on SocketCAN), so the node never wakes for another loop's frames.
"""
from __future__ import annotations

import threading
import time

import can

from contract import frames as fr
from fieldbus.can_bus import id_filters, tell

from .faults import Fault

POLL_S = 0.05             # longest single bus.recv wait, so ``stop`` is seen promptly
NODE_DAC_LO, NODE_DAC_HI = fr.DAC_BASE + fr.NODE_MIN, fr.DAC_BASE + fr.NODE_MAX


def unit_filters(node: int) -> list:
    """python-can ``can_filters`` of the unit of ``node``: SYNC and its own ADC frame, nothing else."""
    return id_filters(fr.SYNC_ID, fr.ADC_BASE + fr.check_node(node))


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
                self.unit.count(Fault.SEND_ERROR)
                continue
            self.sent += 1
            tell(self.listeners, msg)

    # -- input -----------------------------------------------------------------------------
    def handle(self, msg) -> None:
        """One received message: error, remote and extended frames counted, 11-bit data frames to the unit."""
        tell(self.listeners, msg)
        self.take(msg)

    def take(self, msg) -> None:
        """:meth:`handle` without telling the listeners (:func:`serve` tells them once for all its nodes)."""
        if msg.is_error_frame:
            self.unit.count(Fault.BUS_ERROR)
            return
        if msg.is_remote_frame:
            self.unit.count(Fault.REMOTE)
            return
        if msg.is_extended_id:
            self.unit.count(Fault.UNKNOWN_ID)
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

    def due(self) -> float:
        """The clock time of the next duty (sample deadline or heartbeat); ``inf`` before the first poll."""
        due = [t for t in (self.deadline, self.next_heartbeat) if t is not None]
        return min(due) if self.next_heartbeat is not None else float("inf")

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
            self.unit.count(Fault.BUS_ERROR)
            return False
        if msg is None:
            self.poll()
            return False
        self.handle(msg)
        self.poll()
        return True


def run(bus, unit, *, clock=time.monotonic, stop: threading.Event, adc_timeout_s: float = 0.5,
        heartbeat_s: float = 1.0, max_samples: int | None = None, listeners=(), filters: bool = True) -> Node:
    """Serve ``unit`` on ``bus`` until ``stop`` is set or ``max_samples`` samples have closed.

    With ``filters`` (the default) the bus first gets :func:`unit_filters` (a bus without
    ``set_filters``, e.g. a test double, is left as it is). Returns the :class:`Node` (its
    ``samples``/``sent`` counters; faults are in ``unit.faults``).
    """
    if filters and hasattr(bus, "set_filters"):
        bus.set_filters(unit_filters(unit.node))
    node = Node(bus, unit, clock=clock, adc_timeout_s=adc_timeout_s, heartbeat_s=heartbeat_s,
                listeners=listeners)
    while not stop.is_set() and (max_samples is None or node.samples < max_samples):
        node.step_once(None)
    return node


def serve(bus, units, *, clock=time.monotonic, stop: threading.Event, adc_timeout_s: float = 0.5,
          heartbeat_s: float = 1.0, max_samples: int | None = None, listeners=(), filters: bool = True) -> list:
    """Serve several ``units`` on one ``bus`` from one thread (a dispatcher) until ``stop`` or ``max_samples``.

    Each unit keeps its own :class:`Node` (deadline, heartbeat, counters); a received frame
    goes to the node(s) it is for: SYNC to every node, ADC(n) to node n, anything else (an
    error frame, an extended or remote frame) to every node, as each would have seen it on a
    bus object of its own. A node that has closed ``max_samples`` samples stops taking frames;
    the call returns when all have (or at ``stop``), with the nodes in the order of ``units``.
    With ``filters`` the bus accepts SYNC and the ADC ids of the units (what :func:`unit_filters`
    gives each, SYNC once). Listeners hear every received frame once and every sent one.
    """
    nodes = [Node(bus, u, clock=clock, adc_timeout_s=adc_timeout_s, heartbeat_s=heartbeat_s, listeners=listeners)
             for u in units]
    by_id = {fr.ADC_BASE + n.unit.node: n for n in nodes}
    if len(by_id) != len(nodes):
        raise ValueError(f"serve: expected one unit per node id, found node ids {[n.unit.node for n in nodes]}")
    if filters and hasattr(bus, "set_filters"):
        bus.set_filters(id_filters(fr.SYNC_ID, *by_id))
    active = list(nodes)
    while active and not stop.is_set():
        for n in active:
            n.poll()
        try:
            msg = bus.recv(max(0.0, min(POLL_S, min(n.due() for n in active) - clock())))
        except (can.CanError, OSError):
            for n in active:
                n.unit.count(Fault.BUS_ERROR)
            continue
        if msg is not None:
            tell(listeners, msg)
            own = by_id.get(msg.arbitration_id) if not (msg.is_error_frame or msg.is_extended_id) else None
            for n in ((own,) if own is not None else active):
                if own is None or own in active:
                    n.take(msg)
        if max_samples is not None:
            active = [n for n in active if n.samples < max_samples]
    return nodes
