"""The C unit's sample state machine (firmware/src/app.c, unit_stage.c) against local_unit.unit.Unit,
frame for frame: every frame sent byte for byte, the fault counters, the mode, the sample numbers,
the loop state and the acks after every call (firmware/tools/fwunit.py, fwscenario.py)."""
import ctypes as ct
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from contract import frames as fr
from local_unit.unit import Fault

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwharness as fw  # noqa: E402
import fwscenario  # noqa: E402
import fwunit  # noqa: E402

TOOLS = Path(fw.__file__).resolve().parent


@pytest.fixture(scope="module")
def lib8():
    fw.need(fw.HOST_TOOLS)
    return fw.load(8)


@pytest.fixture(scope="module")
def lib4():
    fw.need(fw.HOST_TOOLS)
    return fw.load(4)


@pytest.fixture(scope="module")
def paper():
    from loophelpers import paper_gainset
    return paper_gainset("r02")


def _covers_every_path(seen):
    """The run went through every path the twin is meant to compare (else it proves little)."""
    c_kinds = list(seen["faults"])[:fw.APP_FAULTS]      # the C unit has no manual mode (no lease counter)
    assert all(seen["faults"][k] for k in c_kinds), seen["faults"]
    assert {"dac", "dac held", "dac safe", "emcy 0xFF10", "emcy 0x0000", "emcy 0xFF20"} <= set(seen["frames"])
    assert {"gainset none", "gainset replay", "gainset node", "gainset io", "setpoint none"} <= set(seen["acks"])
    assert "gainset rejected" in seen["acks"] or "setpoint rejected" in seen["acks"]      # a full stage box


@pytest.mark.slow
def test_c_unit_is_byte_exact_with_local_unit_on_1000_random_gain_sets_with_faults(lib8):
    seen = fwscenario.run(lib8, 1000, seed=21)
    assert seen["gain sets"] == 1000 and seen["calls"] > 100_000
    _covers_every_path(seen)


def test_n_max_4_build_is_byte_exact_for_plants_up_to_order_4(lib4):
    seen = fwscenario.run(lib4, 200, seed=22)
    assert seen["gain sets"] >= 60
    assert seen["frames"]["dac"] > 1000 and seen["acks"]["gainset none"] > 10


def _asan_run(*args, timeout=600):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout,
                          env=fw.asan_env(TOOLS), cwd=Path(fw.FIRMWARE).parent)


@pytest.mark.slow
def test_asan_build_is_byte_exact_and_silent():
    fw.need(fw.HOST_TOOLS)
    fw.make("host-asan", n_max=8)
    res = _asan_run(str(TOOLS / "fwscenario.py"), str(fw.build_dir(8) / "asan" / "libunit.so"), "150", "23")
    assert res.returncode == 0 and "Sanitizer" not in res.stderr and "runtime error" not in res.stderr, \
        res.stderr[-3000:]
    seen = json.loads(res.stdout)
    assert seen["gain sets"] == 150 and seen["frames"]["dac"] > 1000


def test_asan_harness_reports_an_out_of_bounds_read():
    """The sanitizer is live in the harness: a read past a ctypes buffer aborts with a report."""
    fw.need(fw.HOST_TOOLS)
    fw.make("host-asan", n_max=8)
    code = (f"import ctypes as ct, fwharness as fw; lib = fw.Lib({str(fw.build_dir(8) / 'asan' / 'libunit.so')!r}); "
            "lib.e2e_crc8(ct.create_string_buffer(4), 64, 0xFF)")
    res = _asan_run("-c", code, timeout=60)
    assert res.returncode != 0 and "heap-buffer-overflow" in res.stderr


def test_twin_reports_the_first_call_where_the_c_unit_differs(lib8, paper):
    twin = fwunit.Twin(lib8, paper, fault_limit=3)
    twin.frame(fr.SYNC_ID, struct.pack("<H", 7))
    twin.app.dac_counter = 5                                    # the C side's DAC counter off by some
    with pytest.raises(fwunit.Mismatch, match=r"call \d+ expire: frames: Python \[301#"):
        twin.expire()


def _frames(lib, app, arb, data):
    out = (lib.CanFrame * fw.APP_OUT_MAX)()
    n = lib.app_on_frame(ct.byref(app), ct.byref(lib.CanFrame(arb, len(data), (ct.c_uint8 * 8)(*data))), out)
    return [(f.id, bytes(f.data[:f.len])) for f in out[:n]]


def _adc(gs, value, sample, counter, **kw):
    return fr.encode(fr.Adc(node=gs.node, value=value, sample=sample, counter=counter, **kw))


def test_a_sample_closed_at_its_deadline_is_never_stepped_again(lib8, paper):
    """Issue 9, defect 1 (a): ADC(l) after the deadline, before SYNC(l+1), is late: no second DAC frame."""
    app, cgs = lib8.App(), lib8.gainset(paper)
    assert lib8.app_init(ct.byref(app), paper.node, ct.byref(cgs), 0, 3) == 0
    assert _frames(lib8, app, fr.SYNC_ID, struct.pack("<H", 5)) == []
    out = (lib8.CanFrame * fw.APP_OUT_MAX)()
    assert lib8.app_expire(ct.byref(app), out) == 1 and out[0].id == fr.DAC_BASE + paper.node
    assert _frames(lib8, app, *_adc(paper, paper.adc_zero, 5, 0)) == []
    assert app.faults[Fault.LATE] == 1 and app.faults[Fault.TIMEOUT] == 1 and app.last_sample == 5
    assert lib8.app_expire(ct.byref(app), out) == 0                         # nothing open: nothing sent


def test_an_outage_of_fault_limit_samples_drives_the_safe_output_then_recovers_in_mode_normal(lib8, paper):
    app, cgs = lib8.App(), lib8.gainset(paper)
    lib8.app_init(ct.byref(app), paper.node, ct.byref(cgs), 0, 2)
    out = (lib8.CanFrame * fw.APP_OUT_MAX)()
    for l in (0, 1):
        _frames(lib8, app, fr.SYNC_ID, struct.pack("<H", l))
        n = lib8.app_expire(ct.byref(app), out)
    assert n == 2 and struct.unpack("<HBHHB", bytes(out[0].data)) == (0xFF10, 0x11, 2, 1, fr.MODE_SAFE)
    dac = fr.decode(out[1].id, bytes(out[1].data))
    assert dac.safe and dac.value == paper.u_safe
    sent = _frames(lib8, app, *_adc(paper, paper.adc_zero, 2, 0))
    assert [i for i, _ in sent] == [fr.EMCY_BASE + paper.node, fr.DAC_BASE + paper.node]
    assert struct.unpack("<HBHHB", sent[0][1])[::4] == (0x0000, fr.MODE_NORMAL) and app.mode == fr.MODE_NORMAL


def test_a_pre_operational_unit_counts_bad_frames_and_runs_its_first_gain_set_at_once(lib8, paper):
    app = lib8.App()
    assert lib8.app_init(ct.byref(app), paper.node, None, 0, 3) == 0
    hb = lib8.CanFrame()
    lib8.app_heartbeat(ct.byref(app), 0, ct.byref(hb))
    assert bytes(hb.data[:1]) == bytes([fr.NMT_PREOPERATIONAL])
    assert _frames(lib8, app, fr.SYNC_ID, struct.pack("<H", 1)) == []
    assert _frames(lib8, app, fr.SYNC_ID, b"\x01") == [] and app.faults[Fault.LENGTH] == 1
    staging = lib8.app_staging(ct.byref(app))
    ct.memmove(staging, ct.byref(lib8.gainset(paper)), ct.sizeof(lib8.Gainset))
    assert lib8.app_stage(ct.byref(app), staging, 0, 0) == 0
    lib8.app_heartbeat(ct.byref(app), 0, ct.byref(hb))
    assert bytes(hb.data[:1]) == bytes([fr.NMT_OPERATIONAL])
    ack = lib8.Ack()
    assert lib8.app_take_ack(ct.byref(app), ct.byref(ack)) == 1 and (ack.reason, ack.value) == (0, paper.version)
    assert len(_frames(lib8, app, *_adc(paper, paper.adc_zero, 2, 0))) == 1


def test_the_staging_buffer_is_never_the_running_or_a_staged_set(lib8, paper):
    app = lib8.App()
    lib8.app_init(ct.byref(app), paper.node, None, 0, 3)
    first = lib8.app_staging(ct.byref(app))
    ct.memmove(first, ct.byref(lib8.gainset(paper)), ct.sizeof(lib8.Gainset))
    lib8.app_stage(ct.byref(app), first, 0, 0)                              # runs at once
    second = lib8.app_staging(ct.byref(app))
    assert ct.addressof(second.contents) != ct.addressof(first.contents)
    ct.memmove(second, ct.byref(lib8.gainset(paper)), ct.sizeof(lib8.Gainset))
    second.contents.version = paper.version + 1
    assert lib8.app_stage(ct.byref(app), second, 100, 1) == 0              # staged, waiting
    assert not lib8.app_staging(ct.byref(app))                              # both buffers taken


def test_the_staging_buffer_skips_a_staged_set_and_not_a_staged_setpoint(lib8, paper):
    app, running = lib8.App(), lib8.gainset(paper)
    lib8.app_init(ct.byref(app), paper.node, ct.byref(running), 0, 3)     # the caller's set runs
    first = lib8.app_staging(ct.byref(app))
    assert ct.addressof(first.contents) == ct.addressof(app.buf[0])
    ct.memmove(first, ct.byref(lib8.gainset(paper)), ct.sizeof(lib8.Gainset))
    first.contents.version = paper.version + 1
    assert lib8.app_stage(ct.byref(app), first, 100, 1) == 0               # staged, waiting
    assert lib8.app_stage_setpoint(ct.byref(app), 0, 100, 1) == 0          # a set-point takes no buffer
    assert ct.addressof(lib8.app_staging(ct.byref(app)).contents) == ct.addressof(app.buf[1])


@pytest.mark.parametrize("node, limit", [(0, 3), (128, 3), (1, 0)])
def test_app_init_refuses_a_node_or_a_fault_limit_out_of_range(lib8, paper, node, limit):
    app, cgs = lib8.App(), lib8.gainset(paper)
    assert lib8.app_init(ct.byref(app), node, ct.byref(cgs), 0, limit) == -1
    assert not app.loop.gs


def test_fwscenario_main_exits_1_with_the_mismatch_on_stderr(lib8, capsys, monkeypatch):
    def differ(*_a, **_k):
        raise fwunit.Mismatch("call 3 expire: frames differ")
    monkeypatch.setattr(fwscenario, "run", differ)
    assert fwscenario.main([str(lib8.path), "1", "1"]) == 1
    assert capsys.readouterr().err.strip() == "fwscenario: mismatch: call 3 expire: frames differ"


def test_asan_env_preloads_the_sanitizer_runtime():
    fw.need(fw.HOST_TOOLS)
    env = fw.asan_env(TOOLS)
    assert "libasan" in env["LD_PRELOAD"] and os.path.exists(env["LD_PRELOAD"])
    assert env["PYTHONMALLOC"] == "malloc" and str(TOOLS) in env["PYTHONPATH"]
