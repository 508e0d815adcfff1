"""The unit's CAN edge (local_unit.node): fake clock, python-can virtual bus, no sleeps."""
import threading

import can
import pytest

from contract import frames as fr
from fieldbus.can_bus import BusConfigError, open_bus, open_logger, resolve_bus_config
from local_unit.node import Node, run
from local_unit.unit import Unit
from loophelpers import paper_gainset


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class RefusingBus:
    """A bus whose send always fails, as a full TX buffer or bus-off does."""

    def __init__(self, inner, exc):
        self.inner, self.exc = inner, exc

    def send(self, msg, timeout=None):
        raise self.exc

    def recv(self, timeout=None):
        return self.inner.recv(timeout)


def _msg(frame):
    i, d = fr.encode(frame)
    return can.Message(arbitration_id=i, data=d, is_extended_id=False)


def _drain(bus):
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def _make(buses, clock=None, **kw):
    unit_bus, peer = buses
    unit = Unit(paper_gainset("r1"), setpoint=1.0)
    return Node(unit_bus, unit, clock=clock or FakeClock(), **kw), unit, peer


def test_first_poll_sends_boot_up_then_operational_heartbeat(buses):
    clock = FakeClock()
    node, unit, peer = _make(buses, clock, heartbeat_s=1.0)
    node.step_once(0)
    states = [m.data[0] for m in _drain(peer) if m.arbitration_id == 0x701]
    assert states == [fr.NMT_BOOTUP, fr.NMT_OPERATIONAL]
    clock.t += 0.5
    node.step_once(0)
    assert _drain(peer) == []
    clock.t += 0.5
    node.step_once(0)
    assert [m.data[0] for m in _drain(peer)] == [fr.NMT_OPERATIONAL]


def test_sync_then_adc_answers_with_dac_for_that_sample(buses):
    node, unit, peer = _make(buses)
    peer.send(_msg(fr.Sync(sample=0)))
    peer.send(_msg(fr.Adc(node=1, value=unit.gs.adc_zero, sample=0)))
    while node.step_once(0):
        pass
    sent = _drain(peer)
    dacs = [fr.decode(m.arbitration_id, m.data) for m in sent if m.arbitration_id == 0x301]
    assert len(dacs) == 1 and dacs[0].sample == 0 and not dacs[0].held
    assert not any(m.is_extended_id for m in sent)
    assert node.samples == 1


def test_no_adc_within_the_timeout_expires_the_sample_by_the_passed_clock(buses):
    clock = FakeClock()
    node, unit, peer = _make(buses, clock, adc_timeout_s=0.5)
    peer.send(_msg(fr.Sync(sample=0)))
    node.step_once(0)
    _drain(peer)
    clock.t += 0.49
    node.step_once(0)
    assert unit.faults["timeout"] == 0 and _drain(peer) == []
    clock.t += 0.02
    node.step_once(0)
    dacs = [fr.decode(m.arbitration_id, m.data) for m in _drain(peer) if m.arbitration_id == 0x301]
    assert unit.faults["timeout"] == 1 and len(dacs) == 1 and dacs[0].held
    assert node.deadline is None


def test_error_remote_and_extended_frames_are_each_counted_under_their_kind(buses):
    node, unit, peer = _make(buses)
    peer.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
    peer.send(can.Message(is_remote_frame=True, arbitration_id=0x281, dlc=8, is_extended_id=False))
    peer.send(can.Message(is_remote_frame=True, arbitration_id=0x701, dlc=0, is_extended_id=False))
    peer.send(can.Message(is_remote_frame=True, arbitration_id=0x281, dlc=8, is_extended_id=True))
    peer.send(can.Message(arbitration_id=0x281, data=bytes(8), is_extended_id=True))
    while node.step_once(0):
        pass
    assert unit.fault_counts() == {"bus_error": 1, "remote": 3, "unknown_id": 1}


@pytest.mark.parametrize("exc", [can.CanOperationError("No buffer space available"), OSError(105, "ENOBUFS")])
def test_send_errors_are_counted_and_survived(buses, exc):
    unit_bus, peer = buses
    unit = Unit(paper_gainset("r1"), setpoint=1.0)
    node = Node(RefusingBus(unit_bus, exc), unit, clock=FakeClock())
    for l in range(3):
        peer.send(_msg(fr.Sync(sample=l)))
        peer.send(_msg(fr.Adc(node=1, value=2000, sample=l, counter=l)))
    while node.step_once(0):
        pass
    assert unit.last_sample == 2 and node.sent == 0
    assert unit.faults["send_error"] == 3 + 2       # 3 DAC frames + boot-up + first heartbeat


def test_listeners_get_received_and_sent_messages(buses, tmp_path):
    path = tmp_path / "unit.csv"
    logger = open_logger(path)
    node, unit, peer = _make(buses, listeners=[logger])
    peer.send(_msg(fr.Sync(sample=0)))
    peer.send(_msg(fr.Adc(node=1, value=2000, sample=0)))
    while node.step_once(0):
        pass
    logger.stop()
    ids = {int(line.split(",")[1], 16) for line in path.read_text().splitlines()[1:]}
    assert {0x080, 0x281, 0x301, 0x701} <= ids     # SYNC, ADC in; DAC, heartbeat out


@pytest.mark.parametrize("suffix", [".asc", ".log", ".blf"])
def test_open_logger_picks_the_format_by_suffix(tmp_path, suffix):
    logger = open_logger(tmp_path / f"x{suffix}")
    logger.on_message_received(_msg(fr.Sync(sample=1)))
    logger.stop()
    assert (tmp_path / f"x{suffix}").stat().st_size > 0


def test_run_stops_after_max_samples(buses):
    unit_bus, peer = buses
    unit = Unit(paper_gainset("r1"), setpoint=1.0)
    for l in range(5):
        peer.send(_msg(fr.Sync(sample=l)))
        peer.send(_msg(fr.Adc(node=1, value=2000, sample=l, counter=l)))
    node = run(unit_bus, unit, stop=threading.Event(), max_samples=3)
    assert node.samples == 3 and unit.last_sample == 2


def test_run_stops_when_stop_is_set(buses):
    stop = threading.Event()
    unit_bus, _ = buses
    unit = Unit(paper_gainset("r1"))
    t = threading.Thread(target=run, args=(unit_bus, unit), kwargs={"stop": stop})
    t.start()
    stop.set()
    t.join(5)
    assert not t.is_alive()


def test_open_bus_refuses_udp_multicast():
    with pytest.raises(BusConfigError, match="interface 'udp_multicast' is refused"):
        open_bus("udp_multicast", "239.74.163.2")


def test_open_bus_refuses_udp_multicast_from_python_can_env(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_CHANNEL", "239.74.163.2")
    with pytest.raises(BusConfigError, match="udp_multicast"):
        open_bus()


def test_open_bus_uses_python_can_env_when_no_flags(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert resolve_bus_config()["channel"] == "from-env"
    with open_bus() as bus:
        assert bus.channel_info.startswith("Virtual") or bus is not None


def test_open_bus_names_a_bad_interface_in_one_line():
    with pytest.raises(BusConfigError, match="bus: cannot open interface 'nosuch'"):
        open_bus("nosuch", "x")


@pytest.mark.parametrize("exc, hint", [
    (OSError(97, "Address family not supported by protocol"), "this kernel has no SocketCAN"),
    (OSError(19, "No such device"), "sudo modprobe vcan && sudo ip link add dev vcan0 type vcan"),
    (OSError(100, "Network is down"), "sudo ip link set up vcan0"),
])
def test_a_socketcan_bus_that_will_not_open_says_what_to_do(exc, hint):
    from fieldbus.can_bus import _hint
    assert hint in _hint({"interface": "socketcan", "channel": "vcan0"}, exc)
    assert _hint({"interface": "virtual", "channel": "x"}, exc) == ""
