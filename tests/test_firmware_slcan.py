"""The M0 unit on a bus: QEMU's nRF51 UART as an SLCAN adapter, opened by python-can's "slcan" interface."""
import json
import sys
from pathlib import Path

import pytest

from contract import frames as fr
from contract.scaling import SETPOINT_SHIFT, setpoint_q
from local_unit import loop
from local_unit.fixed import align

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwharness as fw  # noqa: E402


@pytest.fixture
def unit_on_tcp(tmp_path):
    """unit.elf with the paper's disk design built in, in QEMU, its UART a TCP server; (port, gain set)."""
    fw.need(fw.M0_TOOLS)
    from loophelpers import paper_doc, paper_gainset
    gs = paper_gainset("r02")
    doc_path = tmp_path / "gainset.json"
    doc_path.write_text(json.dumps(paper_doc("r02")))
    y0_q16 = setpoint_q(1.0, gs.y_lsb, SETPOINT_SHIFT)
    y0_q = align(y0_q16, SETPOINT_SHIFT, gs.sX)
    fw.make("m0", build=tmp_path / "build", GAINSET=doc_path, SETPOINT_Q=y0_q16)
    proc, port = fw.start_qemu_tcp(tmp_path / "build" / "m0" / "unit.elf")
    try:
        yield port, gs, y0_q
    finally:
        fw.stop(proc)


def test_python_can_slcan_opens_the_m0_unit_and_gets_local_unit_dac_frames_back(unit_on_tcp):
    import can
    port, gs, y0_q = unit_on_tcp
    bus = can.Bus(interface="slcan", channel=f"socket://127.0.0.1:{port}", bitrate=500000, sleep_after_open=0)
    try:
        assert bus.get_version(timeout=10) == (1, 1)
        boot, state = bus.recv(timeout=10), bus.recv(timeout=10)            # sent when the channel opened
        assert (boot.arbitration_id, bytes(boot.data)) == fr.encode(fr.Heartbeat(node=gs.node, state=fr.NMT_BOOTUP))
        assert (state.arbitration_id, bytes(state.data)) == fr.encode(fr.Heartbeat(node=gs.node))
        s = loop.LoopQ31()
        loop.init(s, gs)
        loop.set_setpoint(s, y0_q)
        for l in range(30):
            adc = gs.adc_zero + 10 * l
            cob, data = fr.encode(fr.Adc(node=gs.node, value=adc, sample=l, counter=l))
            bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
            got = bus.recv(timeout=10)
            assert got is not None, f"no DAC frame for sample {l}"
            dac = loop.step(s, adc)
            want = fr.encode(fr.Dac(node=gs.node, value=dac, sample=l, counter=l, version=gs.version,
                                    saturated=s.u_q in (s.u_min_q, s.u_max_q)))
            assert (got.arbitration_id, bytes(got.data)) == want, l
        bad = bytearray(fr.encode(fr.Adc(node=gs.node, value=1, sample=30, counter=30))[1])
        bad[0] ^= 0xFF                                                        # a wrong CRC: no answer ...
        bus.send(can.Message(arbitration_id=fr.ADC_BASE + gs.node, data=bad, is_extended_id=False))
        cob, data = fr.encode(fr.Adc(node=gs.node, value=gs.adc_zero, sample=31, counter=31))
        bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        got = bus.recv(timeout=10)                                            # ... the next answer is sample 31's
        assert got is not None and fr.decode(got.arbitration_id, bytes(got.data)).sample == 31
    finally:
        bus.shutdown()


def test_a_built_in_gain_set_the_chips_check_refuses_leaves_the_m0_unit_pre_operational(tmp_path):
    """GAINSET= is copied into the image as it is; the unit runs it only once its own check (sdo_check) passed,
    as a downloaded one: a set whose du chain leaves int64 boots pre-operational and answers no ADC frame."""
    import can
    fw.need(fw.M0_TOOLS)
    from loophelpers import paper_doc
    doc = paper_doc("r02")
    from contract import gainset
    doc["K"]["q"] = [(1 << 31) - 1] * len(doc["K"]["q"])       # sum |K_i| W past 2^63: contract.bounds refuses it
    doc = gainset.seal(doc)
    with pytest.raises(gainset.GainSetError, match="beyond int64"):
        gainset.parse(doc)
    (tmp_path / "gainset.json").write_text(json.dumps(doc))
    fw.make("m0", build=tmp_path / "build", GAINSET=tmp_path / "gainset.json", SETPOINT_Q=0)
    proc, port = fw.start_qemu_tcp(tmp_path / "build" / "m0" / "unit.elf")
    try:
        bus = can.Bus(interface="slcan", channel=f"socket://127.0.0.1:{port}", bitrate=500000, sleep_after_open=0)
        try:
            boot, state = bus.recv(timeout=10), bus.recv(timeout=10)
            assert (boot.arbitration_id, bytes(boot.data)) == fr.encode(fr.Heartbeat(node=1, state=fr.NMT_BOOTUP))
            assert (state.arbitration_id, bytes(state.data)) == fr.encode(
                fr.Heartbeat(node=1, state=fr.NMT_PREOPERATIONAL))
            for msg in (fr.Sync(sample=0), fr.Adc(node=1, value=100, sample=0, counter=0)):
                cob, data = fr.encode(msg)
                bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
            assert bus.recv(timeout=3) is None                                  # no loop to run: no DAC frame
        finally:
            bus.shutdown()
    finally:
        fw.stop(proc)
