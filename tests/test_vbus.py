"""fieldbus.vbus: the project's in-process bus routes each frame to the bus objects that filter for it."""
import threading
import uuid

import can
import pytest

from fieldbus import vbus
from fieldbus.can_bus import id_filters, open_bus


@pytest.fixture
def channel():
    return f"test-vbus-{uuid.uuid4().hex}"


def _msg(i, data=b"\x01\x02", **kw):
    return can.Message(arbitration_id=i, data=data, is_extended_id=False, **kw)


def _drain(bus):
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def test_a_frame_goes_only_to_the_buses_whose_filters_accept_it(channel):
    with vbus.VBus(channel) as tx, vbus.VBus(channel, can_filters=id_filters(0x281)) as a, \
            vbus.VBus(channel, can_filters=id_filters(0x282, 0x080)) as b, vbus.VBus(channel) as everything:
        for i in (0x080, 0x281, 0x282, 0x283):
            tx.send(_msg(i))
        assert [m.arbitration_id for m in _drain(a)] == [0x281]
        assert [m.arbitration_id for m in _drain(b)] == [0x080, 0x282]
        assert [m.arbitration_id for m in _drain(everything)] == [0x080, 0x281, 0x282, 0x283]
        assert _drain(tx) == []                       # not its own frames


def test_a_received_frame_is_a_copy_stamped_at_send(channel):
    with vbus.VBus(channel) as tx, vbus.VBus(channel) as rx:
        sent = _msg(0x301, bytes(range(8)), timestamp=1.0)
        tx.send(sent)
        sent.data[0] = 0xFF                            # the sender reusing its message changes nothing received
        got = rx.recv(1.0)
    assert got is not sent and bytes(got.data) == bytes(range(8)) and got.dlc == 8
    assert got.is_rx and got.channel == channel and got.timestamp > 1.0 and not got.is_extended_id


def test_changing_filters_changes_the_route_at_once(channel):
    with vbus.VBus(channel) as tx, vbus.VBus(channel, can_filters=id_filters(0x281)) as rx:
        tx.send(_msg(0x282))
        rx.set_filters(id_filters(0x282))
        tx.send(_msg(0x282))
        rx.set_filters(None)
        tx.send(_msg(0x7FF))
        assert [m.arbitration_id for m in _drain(rx)] == [0x282, 0x7FF]


def test_extended_frames_need_an_extended_filter_and_error_frames_reach_everyone(channel):
    with vbus.VBus(channel) as tx, vbus.VBus(channel, can_filters=id_filters(0x281)) as rx:
        tx.send(can.Message(arbitration_id=0x281, data=b"", is_extended_id=True))
        tx.send(can.Message(is_error_frame=True, arbitration_id=0x20000004, data=bytes(8)))
        got = _drain(rx)
    assert [m.is_error_frame for m in got] == [True]      # as SocketCAN: the error mask is not the id filter


def test_receive_own_messages_when_asked(channel):
    with vbus.VBus(channel, receive_own_messages=True, can_filters=id_filters(0x100)) as bus:
        bus.send(_msg(0x100))
        bus.send(_msg(0x101))
        assert [m.arbitration_id for m in _drain(bus)] == [0x100]


def test_a_full_receive_queue_drops_and_counts_instead_of_blocking_the_sender(channel):
    with vbus.VBus(channel) as tx, vbus.VBus(channel, rx_queue_size=3) as slow:
        for k in range(5):
            tx.send(_msg(0x100, bytes([k])))
        assert [m.data[0] for m in _drain(slow)] == [0, 1, 2] and slow.overruns == 2


def test_recv_waits_for_a_frame_from_another_thread(channel):
    with vbus.VBus(channel) as tx, vbus.VBus(channel) as rx:
        assert rx.recv(0) is None and rx.recv(0.01) is None
        t = threading.Timer(0.05, lambda: tx.send(_msg(0x123)))
        t.start()
        got = rx.recv(5.0)
        t.join()
    assert got.arbitration_id == 0x123


def test_a_closed_bus_refuses_and_leaves_the_channel(channel):
    tx, rx = vbus.VBus(channel), vbus.VBus(channel)
    rx.shutdown()
    tx.send(_msg(0x100))                               # nobody left to receive: fine
    with pytest.raises(can.CanOperationError, match="closed bus"):
        rx.recv(0)
    tx.shutdown()
    with pytest.raises(can.CanOperationError, match="closed bus"):
        tx.send(_msg(0x100))
    assert channel not in vbus._channels


def test_open_bus_opens_vbus_with_filters_and_channels_are_separate_from_virtual(channel):
    with open_bus("vbus", channel) as a, open_bus("vbus", channel, can_filters=id_filters(0x281)) as b, \
            open_bus("virtual", channel) as v:
        assert isinstance(a, vbus.VBus) and "vbus" in a.channel_info
        a.send(_msg(0x281))
        a.send(_msg(0x282))
        assert [m.arbitration_id for m in _drain(b)] == [0x281] and v.recv(0) is None


def test_a_bad_queue_size_is_refused_by_name(channel):
    with pytest.raises(ValueError, match="vbus: rx_queue_size: expected an integer >= 1, found 0"):
        vbus.VBus(channel, rx_queue_size=0)
