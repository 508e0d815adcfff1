"""supervisor.gateway: staged items down to the C unit (host build) as SDO downloads, its acks back as records."""
import collections
import io
import sys
import time
from pathlib import Path

import can
import pytest

from contract import frames as fr, sdo
from contract.reasons import Reason
from contract.scaling import setpoint_q
from local_unit.staged import AckRecord, Staged, StageKind
from loophelpers import paper_gainset
from supervisor.gateway import ChipProxy, Gateway

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwharness as fw  # noqa: E402
import fwsdo  # noqa: E402


class ChipBus:
    """A python-can-like bus whose other end is a host C unit (``fwsdo.HostUnit``), or nothing (``unit`` None)."""

    def __init__(self, unit):
        self.unit, self.queue, self.sent = unit, collections.deque(), []

    def set_filters(self, filters):
        self.filters = filters

    def send(self, msg, timeout=None):
        self.sent.append((msg.arbitration_id, bytes(msg.data)))
        if self.unit is not None:
            self.queue.extend(self.unit.sdo(msg.arbitration_id, bytes(msg.data)))

    def recv(self, timeout=None):
        if not self.queue:
            return None
        cob, data = self.queue.popleft()
        return can.Message(arbitration_id=cob, data=data, is_extended_id=False)

    def sample(self, l: int, adc: int) -> None:
        """SYNC(l) and ADC(l) to the unit; the ADC frame and what the unit answers on the bus."""
        adc_frame = fr.encode(fr.Adc(node=1, value=adc, sample=l, counter=l))
        self.queue.extend(self.unit.frame(*fr.encode(fr.Sync(l))))
        self.queue.append(adc_frame)
        self.queue.extend(self.unit.frame(*adc_frame))


@pytest.fixture(scope="module")
def lib():
    fw.need(fw.HOST_TOOLS)
    lib = fwsdo.attach(fw.load(4))
    if not fwsdo.acks_applied(lib):
        pytest.skip("firmware/src/app.c acks nothing yet (the interim app, before the state machine)")
    return lib


def _drain(gw, rounds: int = 200) -> list:
    out = []
    for _ in range(rounds):
        gw.poll(0)
        while (rec := gw.proxy.acks.pop()) is not None:
            out.append(rec)
    return out


@pytest.fixture
def started(lib):
    """A gateway whose chip took the start set-point and set (both acked)."""
    gs = paper_gainset("r1")
    bus = ChipBus(fwsdo.HostUnit(lib))
    proxy = ChipProxy(gs, setpoint=1.0)
    gw = Gateway(bus, proxy, log=io.StringIO())
    proxy.stage(Staged(StageKind.SETPOINT, 1.0, None, "y0"))
    proxy.stage(Staged(StageKind.GAINSET, gs, None, "gs"))
    assert [(r.token, r.ok) for r in _drain(gw)] == [("y0", True), ("gs", True)]
    return gw, bus


def test_a_staged_set_is_acked_with_the_sample_the_chip_applied_it_at(started):
    gw, bus = started
    new = paper_gainset("r02", version=2)
    gw.proxy.stage(Staged(StageKind.GAINSET, new, 3, "push"))
    assert _drain(gw) == [] and gw.proxy.not_on_chip() == 0        # on the chip, waiting for sample 3
    got = []
    for l in range(6):
        bus.sample(l, 2048)
        got += _drain(gw)
    assert got == [AckRecord("push", True, Reason.NONE, 2, 3)]
    assert gw.proxy.gs is new and gw.proxy.last_sample == 5 and gw.proxy.records[-1].version == 2


def test_a_setpoint_is_acked_with_its_q16_and_becomes_the_proxys(started):
    gw, bus = started
    gw.proxy.stage(Staged(StageKind.SETPOINT, 0.5, 1, "sp"))
    _drain(gw)
    got = []
    for l in range(3):
        bus.sample(l, 2048)
        got += _drain(gw)
    q16 = setpoint_q(0.5, paper_gainset("r1").y_lsb)
    assert [(r.token, r.ok, r.sample, r.value) for r in got] == [("sp", True, 1, q16)]
    assert (gw.proxy.y0, gw.proxy.y0_q16) == (0.5, q16)


def test_a_mode_push_is_refused_the_firmware_has_no_manual_mode(started):
    gw, _ = started
    gw.proxy.stage(Staged(StageKind.MODE, None, None, "mode"))
    assert [(r.token, r.ok, r.reason) for r in _drain(gw)] == [("mode", False, Reason.REJECTED)]
    assert "no manual mode" in gw.log.getvalue()


def test_a_set_the_chip_has_no_buffer_for_is_refused_with_its_abort_named(started):
    gw, _ = started
    gw.proxy.stage(Staged(StageKind.GAINSET, paper_gainset("r02", version=2), 50, "first"))
    gw.proxy.stage(Staged(StageKind.GAINSET, paper_gainset("r02", version=3), 60, "second"))
    got = _drain(gw)
    assert [(r.token, r.ok, r.reason, r.value) for r in got] == [("second", False, Reason.REJECTED, 3)]
    assert "SDO abort 0x08000022" in gw.log.getvalue() and gw.counts["aborted"] == 1


def test_a_silent_unit_times_the_transfer_out_and_is_told_so():
    now = [0.0]
    bus = ChipBus(None)
    gw = Gateway(bus, ChipProxy(paper_gainset()), timeout_s=1.0, clock=lambda: now[0], log=io.StringIO())
    gw.proxy.stage(Staged(StageKind.GAINSET, paper_gainset(version=2), None, "lost"))
    gw.poll(0)
    assert bus.sent == [sdo.encode(sdo.Initiate(1, 136))]           # the paper's n = 3: 52 + 16 n + 4 n^2 bytes
    now[0] = 1.5
    gw.poll(0)
    assert bus.sent[-1] == sdo.encode(sdo.Abort(1, sdo.ABORT_TIMEOUT, to_unit=True))
    assert [(r.token, r.ok, r.reason) for r in _drain(gw, 1)] == [("lost", False, Reason.REJECTED)]
    assert gw.proxy.not_on_chip() == 0


class _IdleBus(ChipBus):
    """No chip, and a receive that waits its timeout as a bus does (a gateway thread must not spin)."""

    def recv(self, timeout=None):
        time.sleep(timeout or 0)
        return None


@pytest.fixture
def gateway_link(tmp_path):
    """A GatewayLink over a proxy served by a gateway thread (a bus with no chip: a mode push must never need
    one), a supervisor session, a key file."""
    import threading
    from fieldbus.zenoh_session import open_session
    from linkhelpers import KEY
    from ports import free_port
    from supervisor.gateway import GatewayLink
    port = free_port()
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    key_file.chmod(0o600)
    log, proxy, stop = io.StringIO(), ChipProxy(paper_gainset()), threading.Event()
    thread = threading.Thread(target=Gateway(_IdleBus(None), proxy, log=log).run, args=(stop,), daemon=True)
    thread.start()
    try:
        with open_session(port=port) as us, GatewayLink(proxy, us, key=KEY, log=log), open_session(port=port) as sup:
            yield type("Env", (), {"sup": sup, "port": port, "key_file": key_file, "log": log, "key": KEY})
    finally:
        stop.set()
        thread.join(2.0)


MODE_LINE = "manual mode: expected a Python unit, found the firmware unit (its C loop has no manual mode yet)"


def test_a_mode_push_to_the_firmware_unit_is_refused_saying_why(gateway_link):
    from supervisor.manual import set_mode
    ack = set_mode(gateway_link.sup, 1, "manual", u=0.5, lease_s=3.0, key=gateway_link.key, timeout_s=5.0)
    assert (ack["ok"], ack["reason"]) == (False, "rejected")
    assert ack["message"] == MODE_LINE
    auto = set_mode(gateway_link.sup, 1, "auto", key=gateway_link.key, timeout_s=5.0)
    assert (auto["ok"], auto["message"]) == (False, MODE_LINE.replace("manual mode", "auto mode", 1))


def test_an_unsigned_mode_push_to_the_firmware_unit_is_refused_for_its_signature_first(gateway_link):
    from supervisor.manual import set_mode
    ack = set_mode(gateway_link.sup, 1, "manual", u=0.5, key=None, timeout_s=5.0)
    assert (ack["ok"], ack["reason"]) == (False, "signature")


def test_supervisor_manual_to_the_firmware_unit_is_one_clear_error_line(gateway_link, capsys):
    from supervisor.cli import main
    argv = ["--node", "1", "--key-file", str(gateway_link.key_file), "--zenoh-port", str(gateway_link.port)]
    assert main(["manual", "--u", "0.5", *argv]) == 1
    assert capsys.readouterr().err == f"error: node 1 rejected manual: rejected ({MODE_LINE})\n"
