"""The gateway: today's Zenoh link of a unit, for a C unit (``firmware/``) on the CAN bus.

A firmware unit has no Zenoh of its own. The gateway gives it the Python unit's link
unchanged: :class:`local_unit.zenoh_link.ZenohLink` (validation, HMAC, the version and replay
floor, admission, ack after apply) serves a :class:`ChipProxy` instead of a
:class:`local_unit.unit.Unit`. The proxy holds what the link reads of a unit, kept from the
bus: the running set (the last one the chip acked as applied), the last sample (its DAC
frames), its stage box and ack queue. :class:`Gateway` moves every item the link stages down
to the chip as an SDO download (:mod:`contract.sdo`) of its image
(:mod:`contract.gainset_image`), one transfer at a time, and turns the chip's acks into the
ack records the link publishes: an ``ok`` ack only once the chip says it applied the item at
its boundary, with that sample. So ``supervisor push`` and ``supervisor setpoint`` to a
firmware unit work as to a Python unit.

A transfer the chip aborts, or that gets no answer within ``timeout_s``, is refused
(``rejected``, the abort code named); an image the chip refuses is refused with its reason.
The chip's fault counters do not travel on the bus: the proxy's are empty. The firmware has
no manual mode (``local_unit/manual.py``): a mode push that passes the link's own checks
(signature, node, issue time) is refused at once, ``rejected`` with :func:`no_mode_line`, and is
never staged.

The link's state answer counts as ``pending`` only what the chip holds (:class:`GatewayLink`).
A chip starts with no gain set (or the one built in): :func:`start_set` sends the set-point
and the set the gateway starts from, before the link opens. ``supervisor gateway``
(:mod:`supervisor.cli.gateway`) is the command line; the rig's firmware unit
(:mod:`supervisor.firmware_rig`) uses the same pieces in process.
"""
from __future__ import annotations

import sys
import threading
from array import array
import time

import can

from contract import frames as fr, gainset_image as gi, sdo
from contract.errors import FrameError
from contract.reasons import Reason
from contract.scaling import setpoint_q
from fieldbus.can_bus import id_filters
from local_unit.manual import Manual
from local_unit.rings import AckQueue, RecordRing, StageBox
from local_unit.staged import AckRecord, Staged, StageKind
from local_unit.unit import ACK_CAPACITY, Unit
from local_unit.zenoh_link import ZenohLink

CHIP_STAGE_MAX = 2        # firmware/include/app.h: APP_STAGE_MAX (items the chip holds for their boundary)
TIMEOUT_S = 2.0           # longest wait for one answer of the chip during a transfer
START_TIMEOUT_S = 10.0    # the start set and set-point acked by the chip
POLL_S = 0.02
_NO_FAULTS = array("i")   # the records' fault counters: none travel on the bus


class ChipProxy:
    """What :class:`~local_unit.zenoh_link.ZenohLink` reads of a unit, for a chip on the bus.

    ``stage`` and the record view are :class:`local_unit.unit.Unit`'s own (the same set-point
    conversion and full-box refusal); the rest is kept by :class:`Gateway` from the bus.
    """

    stage = Unit.stage
    _record = Unit._record

    def __init__(self, gs, node: int | None = None, setpoint: float = 0.0):
        self.node = fr.check_node(gs.node if node is None else node)
        self.gs = gs
        self.y0 = float(setpoint)
        self.y0_q16 = setpoint_q(self.y0, gs.y_lsb)
        self.mode = fr.MODE_NORMAL
        self.last_sample = -1
        self.faults: dict = {}
        self.rejected = 0
        self.in_transfer = 0           # 1 while an item is between the stage box and the chip
        self._lock = threading.Lock()
        self.manual = Manual()         # the firmware has no manual mode: always auto, no lease
        self.inbox = StageBox(CHIP_STAGE_MAX)
        self.acks = AckQueue(ACK_CAPACITY)
        self.records = RecordRing(1, 0, self._record)

    def count_rejected(self) -> None:
        with self._lock:
            self.rejected += 1

    def not_on_chip(self) -> int:
        """Items staged with the gateway that the chip does not hold yet (waiting, or going down)."""
        return self.in_transfer + len(self.inbox)


def no_mode_line(mode) -> str:
    """The refusal of a mode push (``manual`` or ``auto``) to a firmware unit."""
    return f"{mode} mode: expected a Python unit, found the firmware unit (its C loop has no manual mode yet)"


class GatewayLink(ZenohLink):
    """:class:`~local_unit.zenoh_link.ZenohLink` whose state answer counts as ``pending`` only the
    items the chip holds: a rig waits for that before its plant starts (:class:`supervisor.live.LiveSchedule`),
    and an item still on its way down would miss its ``apply_at``. A mode push is refused
    (:meth:`_refusal`): the chip has no manual mode."""

    def _refusal(self, kind: str, env: dict) -> str | None:
        """A mode push, once past the link's own checks (:func:`local_unit.mode_push.check`): refused."""
        return no_mode_line(env.get("mode")) if kind == "mode" else None

    def state(self) -> dict:
        st = super().state()
        st["pending"] = max(0, st["pending"] - self.unit.not_on_chip())
        return st


def _nearest(last: int, s16: int) -> int:
    """The sample nearest ``last`` whose low 16 bits are ``s16`` (an ack's sample, just past or at hand)."""
    d = (s16 - last) & 0xFFFF
    return last + d if d < 0x8000 else last + d - 0x10000


class Gateway:
    """Serve one chip on ``bus`` through ``proxy``: downloads out, DAC frames and acks in.

    Parameters
    ----------
    bus : can.BusABC
        A bus the chip's frames reach (its acceptance filters are set here); used by this
        gateway's thread only (:meth:`run`), or by the caller driving :meth:`poll`.
    proxy : ChipProxy
    timeout_s : float
        Longest wait for one answer of the chip within a transfer.
    clock : callable
        Monotonic seconds (the transfer timeout).
    log : file or None
        Where refusals are reported, one line each (default stderr).
    """

    def __init__(self, bus, proxy: ChipProxy, *, timeout_s: float = TIMEOUT_S, clock=time.monotonic, log=None):
        self.bus, self.proxy, self.timeout_s, self.clock = bus, proxy, float(timeout_s), clock
        self.log = log or sys.stderr
        n = proxy.node
        bus.set_filters(id_filters(fr.ADC_BASE + n, fr.DAC_BASE + n, sdo.RESPONSE_BASE + n))
        self._transfer = None          # (item, sdo.Download, deadline) under way
        self._on_chip: list = []       # items downloaded and staged, waiting for their boundary
        self._adc: dict = {}           # sample -> ADC count of the open sample (for the records)
        self.counts = {"downloads": 0, "aborted": 0, "refused": 0}

    # -- the loop -------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """:meth:`poll` until ``stop`` is set."""
        while not stop.is_set():
            self.poll(POLL_S)

    def poll(self, timeout: float) -> None:
        """Start a transfer if one is waiting, take at most one frame, time out a silent chip."""
        if self._transfer is None:
            self._start()
        msg = self.bus.recv(timeout)
        if msg is not None and not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id):
            self.on_frame(msg.arbitration_id, bytes(msg.data))
        if self._transfer is not None and self.clock() > self._transfer[2]:
            item, dl, _ = self._transfer
            self._send(sdo.Abort(self.proxy.node, sdo.ABORT_TIMEOUT, to_unit=True))
            self._refuse(item, Reason.REJECTED, f"no answer of the unit within {self.timeout_s:g} s "
                                                f"(SDO abort 0x{sdo.ABORT_TIMEOUT:08X})")

    def idle(self) -> bool:
        """Nothing waiting, nothing under way, nothing staged on the chip."""
        return self._transfer is None and not len(self.proxy.inbox) and not self._on_chip

    def _start(self) -> None:
        self.proxy.in_transfer = 1                         # first: the item never looks as if on the chip
        item = self.proxy.inbox.take_due(1 << 62)          # the oldest, whatever its apply_at
        if item is None:
            self.proxy.in_transfer = 0
            return
        if item.kind is StageKind.MODE:
            self.proxy.in_transfer = 0
            self._refuse(item, Reason.REJECTED, no_mode_line("manual" if item.value is not None else "auto"))
            return
        if item.kind is StageKind.GAINSET:
            image, index = gi.encode(item.value, item.apply_at), sdo.INDEX
        else:
            image, index = gi.encode_setpoint(item.q16, item.apply_at), sdo.SETPOINT_INDEX
        dl = sdo.Download(self.proxy.node, image, index)
        self._transfer = (item, dl, self.clock() + self.timeout_s)
        self.counts["downloads"] += 1
        self._send(dl.first())

    def _send(self, frame) -> None:
        cob, data = sdo.encode(frame)
        self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False), timeout=0.1)

    # -- frames ---------------------------------------------------------------------------
    def on_frame(self, arbitration_id: int, data: bytes) -> None:
        """A frame of the chip's node: its ADC and DAC frames (samples, records), its SDO answers."""
        n = self.proxy.node
        try:
            if arbitration_id == sdo.RESPONSE_BASE + n:
                self._on_sdo(sdo.decode(arbitration_id, data))
            elif arbitration_id == fr.DAC_BASE + n:
                self._on_dac(fr.decode(arbitration_id, data))
            elif arbitration_id == fr.ADC_BASE + n:
                adc = fr.decode(arbitration_id, data)
                self._adc = {adc.sample: adc.value}
        except FrameError:
            return

    def _on_dac(self, dac: fr.Dac) -> None:
        p = self.proxy
        l = fr.sample_ahead(p.last_sample, dac.sample)
        if l is None:
            return
        p.mode = fr.MODE_SAFE if dac.safe else fr.MODE_HOLD if dac.held else fr.MODE_NORMAL
        adc = -1 if dac.held or dac.safe else self._adc.get(dac.sample, -1)
        p.records.write(l, p.y0_q16, adc, dac.value, p.mode, p.gs.version, _NO_FAULTS)
        p.last_sample = l

    def _on_sdo(self, frame) -> None:
        if isinstance(frame, sdo.StagedAck):
            self._on_ack(frame)
            return
        if self._transfer is None:
            return
        item, dl, _ = self._transfer
        nxt = dl.on_frame(frame)
        if nxt is not None:
            self._send(nxt)
        if dl.abort is not None:
            self.counts["aborted"] += 1
            self._refuse(item, Reason.REJECTED, f"the unit aborted the download: SDO abort 0x{dl.abort:08X} "
                                                f"({sdo.ABORT_CODES.get(dl.abort, 'unknown code')})")
        elif dl.done:
            self._on_chip.append(item)
            self._transfer = None
            self.proxy.in_transfer = 0
        else:
            self._transfer = (item, dl, self.clock() + self.timeout_s)

    def _on_ack(self, ack: sdo.StagedAck) -> None:
        kind = StageKind.SETPOINT if ack.setpoint else StageKind.GAINSET
        match = next((it for it in self._on_chip if it.kind is kind and self._value(it) == ack.value), None)
        if match is None:
            return
        self._on_chip.remove(match)
        p = self.proxy
        l = _nearest(max(p.last_sample, 0), ack.sample) if ack.boundary else p.last_sample
        if ack.reason:
            self._refuse(match, Reason(ack.reason) if ack.reason in Reason._value2member_map_ else Reason.REJECTED,
                         None, sample=l)
        elif kind is StageKind.GAINSET:
            p.gs = match.value                     # before the record: the link reads the unit's set then
            p.acks.push(AckRecord(match.token, True, Reason.NONE, match.value.version, l))
        else:
            p.y0, p.y0_q16 = match.value, match.q16
            p.acks.push(AckRecord(match.token, True, Reason.NONE, match.q16, l))

    @staticmethod
    def _value(item: Staged) -> int:
        return (item.value.version if item.kind is StageKind.GAINSET else item.q16) & 0xFFFFFFFF

    def _refuse(self, item: Staged, reason: Reason, why: str | None, sample: int | None = None) -> None:
        """The item refused: its ack record (a gain set counted), one line on the log."""
        if self._transfer is not None and self._transfer[0] is item:
            self._transfer = None
            self.proxy.in_transfer = 0
        p = self.proxy
        if item.kind is StageKind.GAINSET:
            p.count_rejected()
        self.counts["refused"] += 1
        found = item.value.version if item.kind is StageKind.GAINSET else 0
        if why:
            print(f"gateway: node {p.node}: {item.kind.name.lower()} (request {item.token}): {why}", file=self.log,
                  flush=True)
        p.acks.push(AckRecord(item.token, False, reason, found, p.last_sample if sample is None else sample))


class GatewayError(RuntimeError):
    """The chip did not take the set (or set-point) the gateway starts from."""


def start_set(proxy: ChipProxy, *, timeout_s: float = START_TIMEOUT_S) -> None:
    """Stage the proxy's set-point, then its set, for a :class:`Gateway` thread to send; wait for both acks.

    The chip takes a set-point before any set runs as its start value, and a first set at
    once (no boundary to wait for). Call before a link drains ``proxy.acks``.
    """
    proxy.stage(Staged(StageKind.SETPOINT, proxy.y0, None, "start-setpoint"))
    proxy.stage(Staged(StageKind.GAINSET, proxy.gs, None, "start-gainset"))
    want, got = {"start-setpoint", "start-gainset"}, {}
    deadline = time.monotonic() + timeout_s
    while want - set(got) and time.monotonic() < deadline:
        rec = proxy.acks.pop()
        if rec is None:
            time.sleep(0.005)
        else:
            got[rec.token] = rec
    bad = [r for r in got.values() if not r.ok]
    if want - set(got) or bad:
        why = f"refused ({bad[0].reason.wire})" if bad else f"no ack within {timeout_s:g} s"
        raise GatewayError(f"gateway: node {proxy.node} did not take its start set v{proxy.gs.version} and "
                           f"set-point {proxy.y0:g}: {why}")
