"""Row 9, a transmit queue that is full: every refused frame counted as ``send_error``, never raised,
and the loop never waits for it.

Two ways a send is refused: the ``ENOBUFS`` python-can's SocketCAN interface raises when the
socket's queue is full (:class:`RefusingBus` raises it, as ``CanOperationError`` with that errno,
for a random share of the sends), and python-can's own virtual bus when a receiver's bounded queue
is full (a listener that never reads). In both the unit is served by a
:class:`local_unit.node.Node` with a fake clock; the row checks that each refused frame is counted
once, that no exception leaves the node, that every sample still closes with its DAC computed,
and that every send was made with a zero timeout (so it cannot block).
"""
from __future__ import annotations

import errno
import random
import time
import uuid

import can

from local_unit.node import Node
from local_unit.unit import Unit

from . import oracle as o
from .harness import FakeClock, design, plant_io
from .record import Result, Tally


class RefusingBus:
    """A bus proxy whose ``send`` raises ENOBUFS for a share of the frames; it records every timeout asked."""

    def __init__(self, bus, share: float, rng: random.Random):
        self.bus, self.share, self.rng = bus, share, rng
        self.refused, self.timeouts = 0, []

    def send(self, msg, timeout=None):
        self.timeouts.append(timeout)
        if self.rng.random() < self.share:
            self.refused += 1
            raise can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)
        self.bus.send(msg, timeout)

    def recv(self, timeout=None):
        return self.bus.recv(timeout)


class CountingBus(RefusingBus):
    """Counts the virtual bus's own refusals (a full receiver queue) without adding any."""

    def send(self, msg, timeout=None):
        self.timeouts.append(timeout)
        try:
            self.bus.send(msg, timeout)
        except can.CanError:
            self.refused += 1
            raise


def _drive(res, wrap, samples: int, tally: Tally, label: str) -> tuple[int, float]:
    """Run ``samples`` samples with the node's bus wrapped by ``wrap(bus)``; returns (sends, max step s)."""
    channel = f"faults-tx-{uuid.uuid4().hex[:8]}"
    gs, io, clock = res.gainset, plant_io(res), FakeClock()
    unit = Unit(gs, setpoint=1.0)
    tx, node_bus = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    bus = wrap(node_bus, channel)
    node = Node(bus, unit, clock=clock, adc_timeout_s=0.5, heartbeat_s=0.5)
    applied, ctr, worst = gs.dac_zero, 0, 0.0
    try:
        for l in range(samples):
            value = io.sample(l)
            for frame in (o.sync(l), (o.ADC_BASE + gs.node, o.pdo(o.ADC_BASE + gs.node, ctr, 0, value, l))):
                try:
                    tx.send(can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False), timeout=0.0)
                except can.CanError:
                    pass                            # the full listener refuses this side's frames too
                t0 = time.perf_counter()
                try:
                    node.step_once(timeout=5.0)
                except Exception as exc:
                    tally.fail(f"{label}: escaped {type(exc).__name__}: {exc}"[:120])
                worst = max(worst, time.perf_counter() - t0)
            ctr = (ctr + 1) & 0x0F
            clock.t += 0.6
            node.poll()
            while (msg := tx.recv(0)) is not None:
                out = o.read_output(msg.arbitration_id, bytes(msg.data))
                if out and out[0] == "dac":
                    applied = out[1]
            io.apply(l, applied)
        if unit.last_sample != samples - 1 or unit.faults["timeout"]:
            tally.fail(f"{label}: the loop stopped closing samples (last {unit.last_sample}, "
                       f"timeouts {unit.faults['timeout']})")
        if unit.faults["send_error"] != bus.refused:
            tally.fail(f"{label}: {bus.refused} frames refused, {unit.faults['send_error']} counted as send_error")
        waits = [t for t in bus.timeouts if t != 0.0]
        if waits:
            tally.fail(f"{label}: {len(waits)} sends allowed to wait (timeout {waits[0]!r})")
    finally:
        tx.shutdown()
        node_bus.shutdown()
        if hasattr(bus, "stuck"):
            bus.stuck.shutdown()
    return len(bus.timeouts), worst


def _full_queue(node_bus, channel):
    bus = CountingBus(node_bus, 0.0, random.Random(0))
    bus.stuck = can.Bus(interface="virtual", channel=channel, rx_queue_size=4)   # never read
    return bus


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    res, tally = design(), Tally()
    samples = 300 if quick else 3000
    sends_a, worst_a = _drive(res, lambda b, c: RefusingBus(b, 0.3, random.Random(9)), samples, tally, "ENOBUFS")
    sends_b, worst_b = _drive(res, _full_queue, samples, tally, "full virtual queue")
    notes = [f"ENOBUFS on 30 % of the sends: {sends_a} sends; a full virtual receiver queue: {sends_b} sends",
             f"longest node step with sends refused: {worst_a * 1e3:.2f} ms (ENOBUFS), "
             f"{worst_b * 1e3:.2f} ms (full queue)"]
    return Result(9, "transmit queue full (ENOBUFS, full virtual queue)", sends_a + sends_b, tally.failures,
                  "the refused frames only (dropped, never retried)", notes=notes + tally.lines(),
                  seconds=time.perf_counter() - t0)
