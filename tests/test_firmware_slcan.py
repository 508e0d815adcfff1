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
