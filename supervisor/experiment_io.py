"""The experiment's edges: the unit's mode pushes over Zenoh, and its samples from the CAN traffic.

:class:`ZenohModeLink` is what :func:`supervisor.experiment.run` (and ``supervisor tune``)
calls to reach the unit: signed manual / auto pushes (:func:`supervisor.manual.set_mode`), its
state, gain-set pushes and signed set-points (:mod:`supervisor.link`). :class:`CanSource` turns the
bus traffic of one node into closed samples: y(l) from ADC(l), and the u the plant held over
sample l from the ``applied`` count of ADC(l + 1) (the truth even when a DAC frame came late),
else from DAC(l). The bus is opened by the caller and passed in; so is the clock.
"""
from __future__ import annotations

import collections
import time

from contract import frames as fr
from contract.errors import FrameError
from fieldbus.can_bus import id_filters

from . import link
from .experiment import Sample
from .manual import set_mode

HISTORY = 64              # samples kept waiting for their next ADC frame


class ZenohModeLink:
    """One unit over Zenoh: ``manual``, ``auto``, ``state``, ``push``, ``setpoint`` (each waits for the ack)."""

    def __init__(self, session, node: int, key: bytes | None = None, timeout_s: float = 5.0):
        self.session, self.node, self.key, self.timeout_s = session, node, key, timeout_s

    def manual(self, u: float, lease_s: float) -> dict:
        return set_mode(self.session, self.node, "manual", u=u, lease_s=lease_s, key=self.key,
                        timeout_s=self.timeout_s)

    def auto(self) -> dict:
        return set_mode(self.session, self.node, "auto", key=self.key, timeout_s=self.timeout_s)

    def state(self) -> dict:
        st = link.query_state(self.session, self.node, timeout_s=min(2.0, self.timeout_s)).get(self.node)
        if st is None:
            raise link.LinkError(f"no unit answered on node {self.node}: no state; " + link.no_unit_hint(self.node))
        return st

    def push(self, doc: dict) -> dict:
        return link.push(self.session, self.node, doc, timeout_s=self.timeout_s)

    def setpoint(self, y0: float) -> dict:
        return link.set_setpoint(self.session, self.node, y0, timeout_s=self.timeout_s, key=self.key)


class CanSource:
    """Closed samples of ``node`` from a bus (python-can), as :class:`supervisor.experiment.Sample`.

    Parameters
    ----------
    bus : can.BusABC
        Opened by the caller; its filters are set to the node's ADC and DAC ids.
    node : int
    adc, dac : contract.scaling.Converter
        The unit's converters (its gain set's), which turn counts into engineering units.
    clock : callable
        Monotonic seconds, for :meth:`next`'s timeout.
    near : int or None
        The unit's last sample (its state query's ``sample``), so that the 16-bit sample numbers
        of the frames extend to the unit's own numbers; None: a unit with fewer than 2**16 samples.
    """

    def __init__(self, bus, node: int, adc, dac, clock=time.monotonic, near: int | None = None):
        self.bus, self.node, self.adc, self.dac, self.clock = bus, fr.check_node(node), adc, dac, clock
        if hasattr(bus, "set_filters"):
            bus.set_filters(id_filters(fr.ADC_BASE + node, fr.DAC_BASE + node))
        self._y = collections.OrderedDict()      # sample -> y (None: no valid measurement)
        self._dac = {}                           # sample -> DAC count the unit sent
        start = -1 if near is None else max(-1, near - fr.SAMPLE_WINDOW // 2)
        self._last = {"adc": start, "dac": start}    # 16-bit sample numbers extended, per frame kind
        self._ready = collections.deque()

    def next(self, timeout_s: float) -> Sample | None:
        """The next closed sample, or None when none closed within ``timeout_s``."""
        deadline = self.clock() + timeout_s
        while not self._ready:
            left = deadline - self.clock()
            if left <= 0:
                return None
            msg = self.bus.recv(min(left, 0.05))
            if msg is not None:
                self.on_message(msg)
        return self._ready.popleft()

    def flush(self) -> None:
        """Forget the samples queued so far (and the frames waiting on the bus)."""
        while self.bus.recv(0.0) is not None:
            pass
        self._ready.clear()

    def _extend(self, kind: str, s16: int) -> int:
        l = fr.extend_sample(self._last[kind], s16)
        self._last[kind] = l
        return l

    def on_message(self, msg) -> None:
        """One frame: an ADC frame closes the sample before it; a DAC frame is kept as the fallback u."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        try:
            frame = fr.decode(msg.arbitration_id, bytes(msg.data))
        except FrameError:
            return
        if isinstance(frame, fr.Dac) and frame.node == self.node:
            self._dac[self._extend("dac", frame.sample)] = frame.value
        elif isinstance(frame, fr.Adc) and frame.node == self.node:
            l = self._extend("adc", frame.sample)
            prev = self._y.pop(l - 1, "none")
            applied = frame.applied if frame.applied is not None else self._dac.get(l - 1)
            if prev != "none" and applied is not None:
                self._ready.append(Sample(l - 1, prev, self.dac.to_value(applied)))
            good = not (frame.sensor_fault or frame.overrange)
            self._y[l] = self.adc.to_value(frame.value) if good else None
            while len(self._y) > HISTORY:
                self._y.popitem(last=False)
            for old in [k for k in self._dac if k < l - HISTORY]:
                del self._dac[old]


def tune_over(session, bus, node: int, key, spec, wrap=None) -> tuple:
    """:func:`supervisor.tuner.tune_design` on a unit reached over ``session`` (modes and the push, signed with
    ``key``) whose samples are read off ``bus``; ``wrap(link)``, when given, is the link used (a benchmark
    times its push). Returns (report, :class:`supervisor.tuning.Tuned`)."""
    from .tuner import tune_design, unit_base
    mlink = ZenohModeLink(session, node, key, spec.timeout_s)
    state = mlink.state()
    _, adc, dac, _ = unit_base(state, spec)
    source = CanSource(bus, node, adc, dac, near=state.get("sample"))
    return tune_design(wrap(mlink) if wrap else mlink, source, spec, key=key)
