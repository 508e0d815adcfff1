"""The project's in-process CAN bus: each frame goes only to the bus objects whose filters accept it.

python-can's ``virtual`` bus gives every bus object on a channel a deep copy of every frame
and only then applies its software filters, so with N loops on one channel each frame is
copied N + 1 times and every node decodes traffic that is not its own: the total rate falls
as loops are added (``python -m bench.bench_can_latency`` measures it). :class:`VBus`
behaves like SocketCAN with kernel filters instead: a frame is built once for the receivers
and dispatched by arbitration id to the buses that filter for it (:meth:`can.BusABC.set_filters`
semantics; the route of an id is worked out once and cached until a bus joins, leaves or
changes its filters). Error frames go to every bus, as SocketCAN's error mask is separate
from its id filters. It is a :class:`can.BusABC`, so the unit and plant code do not change;
:func:`fieldbus.can_bus.open_bus` opens it for ``interface="vbus"``. In-process only, like
``virtual``: a bus object in another process never sees it.
"""
from __future__ import annotations

import queue
import threading
import time

import can

INTERFACE = "vbus"
RX_QUEUE_SIZE = 4096          # frames a bus object holds unread; further ones are dropped (``overruns``)

_channels: dict = {}
_channels_lock = threading.Lock()


class _Channel:
    """The bus objects on one channel and the cached route (receivers) of each frame kind seen."""

    def __init__(self):
        self.buses: list = []
        self.routes: dict = {}

    def invalidate(self) -> None:
        self.routes = {}          # one assignment: a concurrent send sees the old or the new dict

    def route(self, msg) -> tuple:
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_error_frame)
        receivers = self.routes.get(key)
        if receivers is None:
            with _channels_lock:
                receivers = tuple(b for b in self.buses if b.accepts(msg))
                self.routes[key] = receivers
        return receivers


class VBus(can.BusABC):
    """One node's connection to an in-process channel (python-can's interface contract).

    Parameters
    ----------
    channel : hashable
        Buses on the same channel (in this process) see each other's frames.
    can_filters : list of dict or None
        ``[{"can_id", "can_mask", "extended"}]``, as :meth:`can.BusABC.set_filters`; None: every frame.
    receive_own_messages : bool
        Also receive the frames this bus object sends (when its filters accept them).
    rx_queue_size : int
        Unread frames held before further ones are dropped and counted in ``overruns``.
    """

    def __init__(self, channel="vbus-0", can_filters=None, receive_own_messages: bool = False,
                 rx_queue_size: int = RX_QUEUE_SIZE, **kwargs):
        if isinstance(rx_queue_size, bool) or not isinstance(rx_queue_size, int) or rx_queue_size < 1:
            raise ValueError(f"vbus: rx_queue_size: expected an integer >= 1, found {rx_queue_size!r}")
        self._channel = None
        self.channel_id = channel
        self.channel_info = f"project in-process bus (vbus) channel {channel}"
        self.receive_own_messages = receive_own_messages
        self.rx_queue_size = rx_queue_size
        self.overruns = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        with _channels_lock:
            self._channel = _channels.setdefault(channel, _Channel())
            self._channel.buses.append(self)
            self._channel.invalidate()
        self._open = True

    # -- filters ---------------------------------------------------------------------------
    def _apply_filters(self, filters) -> None:
        """python-can's hook: the filters are this bus's routing, so every cached route is dropped."""
        if self._channel is not None:
            self._channel.invalidate()

    def accepts(self, msg) -> bool:
        """Would this bus object receive ``msg``? (error frames: always; else its filters)."""
        return msg.is_error_frame or self._matches_filters(msg)

    # -- traffic ---------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other bus object (and this one if asked) whose filters accept it; never blocks."""
        if not self._open:
            raise can.CanOperationError("vbus: cannot send on a closed bus")
        out = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id,
                          is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                          is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                          data=bytes(msg.data), is_fd=msg.is_fd, is_rx=True, bitrate_switch=msg.bitrate_switch,
                          error_state_indicator=msg.error_state_indicator)
        for bus in self._channel.route(out):
            if bus is not self or self.receive_own_messages:
                bus._put(out)

    def _put(self, msg) -> None:
        if self._queue.qsize() >= self.rx_queue_size:
            self.overruns += 1
            return
        self._queue.put(msg)

    def _recv_internal(self, timeout):
        if not self._open:
            raise can.CanOperationError("vbus: cannot receive on a closed bus")
        try:
            if timeout is not None and timeout <= 0:
                return self._queue.get_nowait(), True
            return self._queue.get(timeout=timeout), True
        except queue.Empty:
            return None, True

    def recv(self, timeout: float | None = None):
        """The next frame for this bus object, or None after ``timeout`` s (None: wait for ever)."""
        return self._recv_internal(timeout)[0]

    def shutdown(self) -> None:
        super().shutdown()
        if getattr(self, "_open", False):
            self._open = False
            with _channels_lock:
                self._channel.buses.remove(self)
                self._channel.invalidate()
                if not self._channel.buses:
                    _channels.pop(self.channel_id, None)
