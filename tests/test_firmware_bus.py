"""The M0 unit on the rig's bus in QEMU: bench and demo --firmware, pushes through the gateway, SDO refusals."""
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from contract import frames as fr, gainset, gainset_image as gi, sdo
from contract.reasons import Reason
from loophelpers import paper_doc, paper_gainset
from ports import free_port
from supervisor.cli import main as supervisor_main

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "firmware" / "tools"))
import fwharness as fw  # noqa: E402
import fwsdo  # noqa: E402

TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def elf():
    """The default build's unit.elf (N_MAX = 4), once the app acks what it applies."""
    fw.need(fw.M0_TOOLS)
    pytest.importorskip("serial", reason="python-can's slcan needs pyserial")
    if not fwsdo.acks_applied(fwsdo.attach(fw.load(4))):
        pytest.skip("firmware/src/app.c acks nothing yet (the interim app, before the state machine)")
    fw.make("m0")
    return fw.build_dir() / "m0" / "unit.elf"


def _run(argv, capsys) -> tuple[int, str]:
    rc = supervisor_main(argv)
    return rc, capsys.readouterr().out


def fw_size_json() -> dict:
    """``make size``'s JSON: the core's and the unit image's flash and RAM (an independent measure)."""
    made = subprocess.run(["make", "-s", "-C", str(fw.FIRMWARE), "size", "SIZE_FLAGS=--json"], capture_output=True,
                          text=True, timeout=120)                   # exit 1 above the budget: read it all the same
    return json.loads(made.stdout.strip().splitlines()[-1])


def test_bench_on_the_firmware_is_exact_and_reports_the_footprint_make_size_gives(elf, capsys):
    elf = fw.build_dir() / "unit-m0.elf"                # the path: a link to m0/unit.elf
    assert elf.is_symlink() and elf.resolve() == (fw.build_dir() / "m0" / "unit.elf").resolve()
    rc, out = _run(["bench", "--firmware", str(elf), "--json", "--no-zenoh", "--steps", "40",
                    "--timeout", str(TIMEOUT_S)], capsys)
    report = json.loads(out)
    assert rc == 0 and report["exact"] is True and report["samples_recorded"] == 40
    size = fw_size_json()
    assert report["firmware"]["elf"] == str(elf)
    assert report["firmware"]["flash_bytes"] == size["core"]["flash"]
    assert report["firmware"]["ram_bytes"] == size["core"]["ram"]
    assert report["firmware"]["with_link"] == {"flash_bytes": size["unit"]["flash"], "ram_bytes": size["unit"]["ram"]}


def test_a_push_through_the_gateway_switches_the_firmware_at_the_asked_sample(elf, tmp_path, capsys):
    path = tmp_path / "disk.json"
    path.write_text(gainset.dumps(gainset.seal(paper_doc("r02", version=2))))
    rc, out = _run(["bench", "--firmware", str(elf), "--json", "--steps", "30", "--push-at", "12", str(path), "--zenoh-port", str(free_port()), "--timeout", str(TIMEOUT_S)],
                   capsys)
    report = json.loads(out)
    assert [(c["kind"], c["ok"], c["sample"], c["applied_at"]) for c in report["changes"]] == [
        ("gainset", True, 12, 12)]
    assert rc == 0 and report["exact"] is True


def test_demo_phases_are_exact_under_qemu(elf, tmp_path, capsys):
    out_dir = tmp_path / "demo"
    rc, out = _run(["demo", "--firmware", str(elf), "--out", str(out_dir), "--no-progress",
                    "--zenoh-port", str(free_port())], capsys)
    summary = json.loads((out_dir / "report.json").read_text())
    assert rc == 0 and summary["exact"] is True, summary["first_difference"]
    assert [(c["kind"], c["applied_at"]) for c in summary["changes"]] == [("gainset", 30), ("setpoint", 40)]
    size = fw_size_json()                            # the footprint of the image, as bench --firmware --json has it
    assert summary["firmware"]["elf"] == str(elf)
    assert (summary["firmware"]["flash_bytes"], summary["firmware"]["ram_bytes"]) == (size["core"]["flash"],
                                                                                      size["core"]["ram"])


@contextlib.contextmanager
def _chip(elf):
    import can
    proc, port = fw.start_qemu_tcp(elf)
    bus = None
    try:
        bus = can.Bus(interface="slcan", channel=f"socket://127.0.0.1:{port}", bitrate=500000, sleep_after_open=0)
        boot, state = bus.recv(timeout=10), bus.recv(timeout=10)          # boot-up, then pre-operational
        assert [(m.arbitration_id, bytes(m.data)) for m in (boot, state) if m is not None] == [
            fr.encode(fr.Heartbeat(1, fr.NMT_BOOTUP)), fr.encode(fr.Heartbeat(1, fr.NMT_PREOPERATIONAL))]
        yield bus
    finally:
        if bus is not None:
            bus.shutdown()
        fw.stop(proc)


def _download(bus, image: bytes) -> list:
    """``image`` to node 1 over ``bus`` with the contract's client; the acks that came with it."""
    import can
    client, acks = sdo.Download(1, image), []
    frame, deadline = client.first(), time.monotonic() + 10
    while frame is not None or not acks:
        if frame is not None:
            cob, data = sdo.encode(frame)
            bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        msg = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
        assert msg is not None, "no answer of the unit"
        got = sdo.decode(msg.arbitration_id, bytes(msg.data)) if sdo.is_sdo(msg.arbitration_id) else None
        frame = client.on_frame(got) if got is not None else None
        if isinstance(got, sdo.StagedAck):
            acks.append(got)
        assert client.abort is None
    return acks


def _variant(gs, **changes):
    return type("G", (), dict(vars(gs), **changes))


def test_hostile_images_over_the_bus_are_refused_with_their_reason(elf):
    gs = paper_gainset("r02")
    flipped = bytearray(gi.encode(gs))
    flipped[20] ^= 0x04
    cases = [(bytes(flipped), Reason.CHECKSUM), (gi.encode(_variant(gs, node=2)), Reason.NODE),
             (gi.encode(_variant(gs, A=(-(1 << 31),) * 9)), Reason.OVERFLOW),
             (gi.encode(_variant(gs, sX=25)), Reason.OVERFLOW),
             (gi.encode(_variant(gs, n=5, A=(0,) * 25, B=(0,) * 5, C=(0,) * 5, F=(0,) * 5, K=(0,) * 6)),
              Reason.DIMENSIONS)]
    with _chip(elf) as bus:
        for image, reason in cases:
            assert gi.verdict(image, node=1, n_max=4) is reason
            assert _download(bus, image) == [sdo.StagedAck(1, reason, 0, gs.version, boundary=False)]
        assert _download(bus, gi.encode(gs)) == [sdo.StagedAck(1, 0, 0xFFFF, gs.version, boundary=True)]


def test_gateway_command_starts_the_unit_and_answers_for_it_on_zenoh(elf, tmp_path):
    from fieldbus.zenoh_session import open_session
    from supervisor.link import query_state
    path = tmp_path / "start.json"
    path.write_text(gainset.dumps(gainset.seal(paper_doc("r1"))))
    zport = free_port()
    proc, port = fw.start_qemu_tcp(elf)
    gw = subprocess.Popen([sys.executable, "-m", "supervisor.cli.gateway", "--gainset", str(path), "--allow-unsigned",
                           "-i", "slcan", "-c", f"socket://127.0.0.1:{port}", "--zenoh-port", str(zport)],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        state, deadline = None, time.monotonic() + TIMEOUT_S
        with open_session(None, zport) as session:
            while state is None and time.monotonic() < deadline and gw.poll() is None:
                state = query_state(session, 1, timeout_s=1.0).get(1)
        assert state is not None, gw.stderr.read() if gw.poll() is not None else "no state answer"
        assert (state["node"], state["version"], state["pending"]) == (1, 1, 0)
        gw.send_signal(signal.SIGTERM)
        out, err = gw.communicate(timeout=20)
        summary = json.loads(out.strip().splitlines()[-1])["gateway"]
        assert gw.returncode == 0, err
        assert (summary["node"], summary["version"], summary["downloads"], summary["refused"]) == (1, 1, 2, 0)
    finally:
        if gw.poll() is None:
            gw.kill()
            gw.communicate()
        fw.stop(proc)


def test_a_sample_without_its_adc_frame_closes_at_the_deadline_as_the_python_unit_and_remote_frames_count(elf):
    """SYNC without ADC: the M0 unit's own deadline (TIMER0) closes the sample, held, then safe after three,
    frame for frame as local_unit.unit.Unit.expire; a remote frame counts in the EMCY's fault total."""
    import can
    from contract.scaling import setpoint_q
    from local_unit.faults import Fault
    from local_unit.unit import Unit
    gs = paper_gainset("r02")
    twin = Unit(gs, setpoint=1.0)
    with _chip(elf) as bus:
        _download_setpoint(bus, setpoint_q(1.0, gs.y_lsb))
        _download(bus, gi.encode(gs))

        def send(frame):
            cob, data = fr.encode(frame)
            bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

        def chip_frames(k):
            got = []
            for _ in range(k):
                msg = bus.recv(timeout=5)
                assert msg is not None, f"no frame from the unit after {got}"
                got.append((msg.arbitration_id, bytes(msg.data)))
            return got

        send(fr.Sync(0))
        adc = fr.Adc(node=1, value=gs.adc_zero + 100, sample=0)
        send(adc)
        want = twin.on_frame(*fr.encode(fr.Sync(0))) + twin.on_frame(*fr.encode(adc))
        assert chip_frames(len(want)) == want
        bus.send(can.Message(arbitration_id=fr.ADC_BASE + 1, is_remote_frame=True, dlc=8, is_extended_id=False))
        twin.count(Fault.REMOTE)
        for l in (1, 2, 3):
            send(fr.Sync(l))
            want = twin.on_frame(*fr.encode(fr.Sync(l))) + twin.expire()
            assert chip_frames(len(want)) == want, l
    assert twin.mode == fr.MODE_SAFE


def _download_setpoint(bus, y0_q16: int) -> None:
    import can
    client = sdo.Download(1, gi.encode_setpoint(y0_q16), sdo.SETPOINT_INDEX)
    frame = client.first()
    while not client.done:
        cob, data = sdo.encode(frame)
        bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        msg = bus.recv(timeout=10)
        assert msg is not None
        frame = client.on_frame(sdo.decode(msg.arbitration_id, bytes(msg.data))) or frame
    ack = bus.recv(timeout=10)
    assert ack is not None and sdo.decode(ack.arbitration_id, bytes(ack.data)).setpoint
