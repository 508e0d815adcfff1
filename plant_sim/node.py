"""The plant's I/O node on CAN: one or more simulated plants (one per node id) on one bus.

Per sample l it is the SYNC producer (unless told another node is), sends ADC(l) of
every plant (``PlantIO.sample(l)``, E2E counter +1 mod 16 per node, and the DAC count it
applies, the zero count until a first DAC frame came, so a restarted unit resumes from
it), takes DAC(l) of every node and holds it over the sample (``PlantIO.apply(l, dac)``). These are the
calls :func:`supervisor.intsim.simulate_integer` makes, in the same order, so the
numbers are bit-identical.

Lockstep (:meth:`PlantNode.lockstep`): the next sample starts once every DAC(l) is in,
or after ``dac_timeout_s`` (a missing DAC holds the previous value, counted ``missing``).
Real time (:meth:`PlantNode.realtime`): SYNC every ``period_s`` by the passed-in clock;
a DAC(l) that has not come by SYNC(l+1) is ``missing`` (previous value held) and, if it
comes after all, ``late`` (dropped). With no late frame both modes give the same samples.
"""
from __future__ import annotations

import time

import can

from contract import frames as fr
from contract.e2e import E2EReceiver
from contract.errors import FrameError
from fieldbus.can_bus import id_filters, tell

POLL_S = 0.05
STAT_KINDS = ("samples", "missing", "late", "bad_frame", "send_error", "bus_error", "slipped")


class PlantNode:
    """Plants behind their converters on one bus.

    Parameters
    ----------
    bus : can.BusABC
    plants : dict of int -> plant_sim.plant.PlantIO
        One plant per node id.
    clock : callable
        Monotonic seconds (real-time mode and timeouts).
    listeners : sequence of can.Listener
        Given every received and sent message (e.g. a ``can.Logger``).
    filters : bool
        Set :meth:`acceptance_filters` on ``bus`` (its DAC ids and SYNC; kernel filters on SocketCAN).
    """

    def __init__(self, bus, plants: dict, *, clock=time.monotonic, listeners=(), filters: bool = True):
        if not plants:
            raise ValueError("plant node: expected at least one plant, found none")
        self.bus, self.clock = bus, clock
        self.plants = {fr.check_node(n): io for n, io in sorted(plants.items())}
        self.listeners = list(listeners)
        self.counter = dict.fromkeys(self.plants, 0)
        self.held = {n: io.dac.to_counts(0.0) for n, io in self.plants.items()}
        self.rx = {n: E2EReceiver(fr.data_id(fr.DAC_BASE + n)) for n in self.plants}
        self.stats = dict.fromkeys(STAT_KINDS, 0)
        self.trace = {n: [] for n in self.plants}      # per node: (sample, adc, dac) applied
        self.sample = None                             # the open sample
        self._adc = {}
        self._got = {}
        if filters and hasattr(bus, "set_filters"):      # a test double may have none
            bus.set_filters(self.acceptance_filters())

    def acceptance_filters(self) -> list:
        """python-can ``can_filters``: the DAC frame of every plant, and SYNC (for :meth:`follow`)."""
        return id_filters(fr.SYNC_ID, *(fr.DAC_BASE + n for n in self.plants))

    # -- bus -------------------------------------------------------------------------------
    def _send(self, arbitration_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, timestamp=time.time())
        try:
            self.bus.send(msg, timeout=0.1)
        except (can.CanError, OSError, BufferError):
            self.stats["send_error"] += 1
            return
        tell(self.listeners, msg)

    def _recv(self, timeout: float):
        try:
            msg = self.bus.recv(max(0.0, timeout))
        except (can.CanError, OSError):
            self.stats["bus_error"] += 1
            return None
        if msg is not None:
            tell(self.listeners, msg)
            if msg.is_error_frame:
                self.stats["bus_error"] += 1
                return None
        return msg

    # -- one sample ------------------------------------------------------------------------
    def open(self, l: int, send_sync: bool = True) -> None:
        """Start sample ``l``: SYNC(l) (if producing), then ADC(l) of every plant."""
        self.sample, self._got = l, {}
        if send_sync:
            self._send(*fr.encode(fr.Sync(sample=l & 0xFFFF)))
        for n, io in self.plants.items():
            self._adc[n] = io.sample(l)
            self._send(*fr.encode(fr.Adc(node=n, value=self._adc[n], sample=l & 0xFFFF, counter=self.counter[n],
                                         applied=self.held[n])))
            self.counter[n] = (self.counter[n] + 1) & 0x0F

    def on_message(self, msg) -> None:
        """Take a DAC frame for the open sample; anything else is not this node's business."""
        if msg.is_remote_frame or msg.is_extended_id:
            return
        try:
            kind, n = fr.kind_of(msg.arbitration_id)
        except FrameError:
            return
        if kind != "dac" or n not in self.plants:
            return
        data = bytes(msg.data)
        try:
            frame = fr.decode(msg.arbitration_id, data)
        except FrameError:
            self.stats["bad_frame"] += 1
            return
        if not self.rx[n].check(data).accepted:
            self.stats["bad_frame"] += 1
            return
        if self.sample is not None and frame.sample == self.sample & 0xFFFF and n not in self._got:
            self._got[n] = frame.value
        else:
            self.stats["late"] += 1

    @property
    def complete(self) -> bool:
        return len(self._got) == len(self.plants)

    def close(self) -> None:
        """End the open sample: every plant holds its DAC(l), or the previous value if none came."""
        l = self.sample
        for n, io in self.plants.items():
            if n in self._got:
                self.held[n] = self._got[n]
            else:
                self.stats["missing"] += 1
            io.apply(l, self.held[n])
            self.trace[n].append((l, self._adc[n], self.held[n]))
        self.stats["samples"] += 1
        self.sample = None

    # -- modes -----------------------------------------------------------------------------
    def _collect(self, until: float, stop) -> None:
        while not self.complete and not (stop is not None and stop.is_set()):
            left = until - self.clock()
            if left <= 0:
                return
            msg = self._recv(min(left, POLL_S))
            if msg is not None:
                self.on_message(msg)

    def lockstep(self, steps: int, *, dac_timeout_s: float = 1.0, stop=None, first: int = 0) -> dict:
        """Produce SYNC and run ``steps`` samples, each as soon as every DAC of the last is in."""
        for l in range(first, first + steps):
            if stop is not None and stop.is_set():
                break
            self.open(l)
            self._collect(self.clock() + dac_timeout_s, stop)
            self.close()
        return self.stats

    def realtime(self, steps: int, period_s: float, *, stop=None, first: int = 0, slip: bool = False) -> dict:
        """SYNC every ``period_s`` (by ``clock``); DAC(l) counts only if it comes before SYNC(l+1).

        ``slip`` False: the SYNCs keep to the grid ``t0 + k * period_s``; after the node was held
        up past a whole slot (a stall of the host), it sends the SYNCs it owes back to back, and
        each of those samples gets no time for its DAC frames. ``slip`` True: a sample opened a
        whole period or more behind its slot (one that would get no time) moves the grid to now
        instead (counted ``slipped``: the schedule failed there once), so it and the samples
        after it get a full period. Later by less than a period, the grid stays in both modes.
        """
        if not period_s > 0:
            raise ValueError(f"period: expected seconds > 0, found {period_s!r}")
        t0, k0 = self.clock(), 0
        for k in range(steps):
            if stop is not None and stop.is_set():
                break
            if slip and self.clock() - (t0 + (k - k0) * period_s) >= period_s:
                t0, k0 = self.clock(), k
                self.stats["slipped"] += 1
            self.open(first + k)
            end = t0 + (k - k0 + 1) * period_s
            self._collect(end, stop)
            while (left := end - self.clock()) > 0 and not (stop is not None and stop.is_set()):
                msg = self._recv(min(left, POLL_S))     # the rest of the period: late frames land here
                if msg is not None:
                    self.on_message(msg)
            self.close()
        return self.stats

    def follow(self, steps: int, *, dac_timeout_s: float = 1.0, stop=None, idle_timeout_s: float = 10.0) -> dict:
        """Another node produces SYNC: each SYNC opens a sample (:func:`contract.frames.extend_sample`).

        A sample closes when every DAC is in, at the next SYNC, or after ``dac_timeout_s``;
        the run ends after ``steps`` samples or ``idle_timeout_s`` without a SYNC.
        """
        deadline, last_sync, prev = None, self.clock(), None
        while self.stats["samples"] < steps and not (stop is not None and stop.is_set()):
            if self.sample is not None and self.clock() >= deadline:
                self.close()
            wait = POLL_S if self.sample is None else min(POLL_S, deadline - self.clock())
            msg = self._recv(wait)
            if msg is None:
                if self.sample is None and self.clock() - last_sync > idle_timeout_s:
                    break
                continue
            if msg.arbitration_id == fr.SYNC_ID and not msg.is_extended_id and len(msg.data) == 2:
                if self.sample is not None:
                    self.close()
                s16 = fr.decode(fr.SYNC_ID, bytes(msg.data)).sample
                prev = fr.extend_sample(-1 if prev is None else prev, s16)
                last_sync = self.clock()
                self.open(prev, send_sync=False)
                deadline = last_sync + dac_timeout_s
                continue
            self.on_message(msg)
            if self.sample is not None and self.complete:
                self.close()
        if self.sample is not None:
            self.close()
        return self.stats
