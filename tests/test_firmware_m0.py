"""The firmware's builds: the Cortex-M0 image in QEMU and the sanitised host build against local_unit,
no floating point in the image, and the unit's flash and RAM within the paper's chip."""
import json
import random
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from contract.scaling import SETPOINT_SHIFT, setpoint_q
from local_unit.fixed import align

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwcases  # noqa: E402
import fwharness as fw  # noqa: E402

FLOAT_OR_HEAP = re.compile(r"\b(__aeabi_[fd]\w*|__aeabi_[il]2[fd]|__\w+[sd]f[23]|__float\w+|__fix\w+|"
                           r"malloc|calloc|realloc|free|_sbrk)\b")


@pytest.fixture(scope="module")
def m0():
    fw.need(fw.M0_TOOLS)
    fw.make("m0")
    fw.make("m0", n_max=8)
    return fw.build_dir(4) / "m0"


@pytest.fixture(scope="module")
def cases():
    return fwcases.random_cases(120, seed=21)


def test_m0_images_link_no_float_helper_and_no_heap(m0):
    for elf in [*m0.glob("*.elf"), *(fw.build_dir(8) / "m0").glob("*.elf")]:
        symbols = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
        # the loop's or the unit's code is there (LTO may inline loop_step into unit_close, its one caller)
        assert re.search(r"\b(loop_step|app_on_frame|unit_close)\b", symbols), elf
        assert FLOAT_OR_HEAP.findall(symbols) == [], elf


def test_the_unit_core_enables_no_interrupt_only_the_sleeping_link_does(m0):
    """The vector table has 4 entries (startup.c): an interrupt taken would fetch a vector from code. The core
    never writes NVIC_ISER (0xE000E100); unit.elf's SLCAN link does, with PRIMASK set (cpsid) so it only wakes WFI."""
    def dis(elf):
        return subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)], capture_output=True, text=True,
                              check=True).stdout
    core, unit = dis(m0 / "core.elf"), dis(m0 / "unit.elf")
    assert "e000e100" not in core and "cpsie" not in core
    assert "e000e100" in unit and "cpsid" in unit and "cpsie" not in unit


def _paper_script(samples=200):
    """The paper's disk design (r = 0.2, alpha = 0.8) in a closed loop around its model (3.2)."""
    from loophelpers import A, B, C, paper_gainset
    gs = paper_gainset("r02")
    sc = fwcases.Script()
    sc.gainset(0, gs)
    sc.init(0)
    sc.setpoint(align(setpoint_q(1.0, gs.y_lsb, SETPOINT_SHIFT), SETPOINT_SHIFT, gs.sX))
    x, rng = np.zeros(3), random.Random(8)
    for l in range(samples):
        y = float(C @ x) + (0.3 if l >= 120 else 0.0)                # a load step at l = 120
        adc = min(max(gs.adc_zero + round(y / gs.y_lsb) + rng.randint(-1, 1), 0), (1 << gs.adc_bits) - 1)
        (dac,) = sc.steps([adc])
        x = A @ x + B * (dac - gs.dac_zero) * gs.u_lsb
        if l % 50 == 0:
            sc.state()
    return sc


def test_qemu_m0_runs_the_paper_disk_design_count_for_count_with_local_unit_over_200_samples(m0):
    sc = _paper_script()
    replies = fw.run_selftest(fw.qemu_argv(m0 / "selftest.elf"), sc.text())
    assert sc.mismatches(replies) == []
    dacs = [int(r) for line, r in zip(sc.lines, replies) if line.startswith("Y")]
    assert len(dacs) == 200 and len(set(dacs)) > 20          # the output moves: a real run, not a constant


def _random_script(cases, rng, n_max):
    """Random designs with outages (coast), holds, set-point changes and switches between two sets."""
    sc = fwcases.Script()
    usable = [c for c in cases if c.gs.n <= n_max]
    for a, b in zip(usable[0::2], usable[1::2]):
        sc.gainset(0, a.gs)
        sc.gainset(1, b.gs)
        sc.init(0)
        slot = 0
        sc.setpoint(rng.randint(-(1 << 20), 1 << 20))
        for _ in range(12):
            roll = rng.random()
            if roll < 0.15:
                sc.coast()
            elif roll < 0.25:
                sc.hold(rng.randint(-5000, 70000))
            elif roll < 0.35:
                slot = 1 - slot
                sc.switch(slot)
            else:
                gs = sc.slots[slot]
                sc.steps([rng.choice([rng.randint(0, (1 << gs.adc_bits) - 1), rng.randint(-(1 << 31), (1 << 31) - 1)])
                          for _ in range(rng.randint(1, 6))])
        sc.state()
    return sc


def test_qemu_m0_matches_local_unit_on_random_designs_with_outages_and_switches(m0, cases):
    sc = _random_script(cases, random.Random(9), 4)
    replies = fw.run_selftest(fw.qemu_argv(m0 / "selftest.elf"), sc.text(), timeout=120)
    assert sc.mismatches(replies) == []


def test_host_build_under_asan_and_ubsan_matches_local_unit_and_reports_nothing(cases):
    fw.need(fw.HOST_TOOLS)
    fw.make("host-asan", n_max=8)
    exe = fw.build_dir(8) / "asan" / "selftest"
    sc = _random_script(cases, random.Random(10), 8)
    res = subprocess.run([str(exe)], input=sc.text().encode(), capture_output=True, timeout=120)
    assert res.returncode == 0 and res.stderr == b"", res.stderr.decode()[:2000]
    assert sc.mismatches(res.stdout.decode().splitlines()[1:]) == []


def test_host_build_under_ubsan_stays_silent_on_hostile_gain_sets():
    """Unchecked gain sets (extreme shifts and coefficients, huge limits): no undefined behaviour, whatever comes out."""
    fw.need(fw.HOST_TOOLS)
    fw.make("host-asan", n_max=8)
    rng = random.Random(11)
    lines = []
    for i in range(300):
        n, slot = rng.randint(1, 8), i % 2
        q = lambda: rng.choice([-(1 << 31), (1 << 31) - 1, 0, -1, rng.randint(-(1 << 31), (1 << 31) - 1)])
        head = [slot, 1, n] + [rng.choice([0, 1, 30, 31, 63, 64, 255]) for _ in range(7)] + [16, 16] + \
               [rng.choice([0, 65535, -(1 << 31), (1 << 31) - 1]) for _ in range(5)] + [1]
        lines.append("G " + " ".join(map(str, head + [q() for _ in range(n * n + 4 * n + 1)])))
        lines.append(f"I {slot} 1" if i < 2 or rng.random() < 0.3 else f"W {slot}")   # switches change n
        lines.append("Y " + " ".join(str(q()) for _ in range(5)))
        lines += ["O", f"H {q()}", f"R {q()}", f"P {rng.randint(-(1 << 62), 1 << 62)}", "Y 0 1 2", "S"]
    exe = fw.build_dir(8) / "asan" / "selftest"
    res = subprocess.run([str(exe)], input=("\n".join(lines + ["X 0", ""])).encode(), capture_output=True, timeout=120)
    assert res.returncode == 0 and res.stderr == b"", res.stderr.decode()[:2000]
    assert "err" not in res.stdout.decode()


def _size(n_max, **variables):
    out = fw.make("size", n_max=n_max, SIZE_FLAGS="--json", **variables)
    return json.loads(out.strip().splitlines()[-1])


def test_make_size_puts_the_unit_core_within_4_kib_flash_and_1_kib_ram_at_n_max_4(m0):
    rep = _size(4, BUDGET="")
    core = rep["core"]
    assert core["flash"] <= 4096 and core["ram"] <= 1024, rep


def test_make_size_counts_the_stack_in_ram_and_lists_the_slcan_link_apart(m0):
    rep = _size(4, BUDGET="")
    core, unit = rep["core"], rep["unit"]
    assert core["ram"] == core["static_ram"] + core["stack"] and core["stack"] > 100
    path = [f.split()[0] for f in core["stack_path"]]
    symbols = subprocess.run(["arm-none-eabi-nm", str(m0 / "core.elf")], capture_output=True, text=True,
                             check=True).stdout.split()
    assert path[0] == "Reset_Handler" and len(path) >= 3 and all(f in symbols for f in path), path
    assert rep["slcan_link"]["flash"] == unit["flash"] - core["flash"] > 0       # the link is listed apart


def test_make_size_grows_the_ram_with_n_max_and_applies_no_budget_at_8(m0):
    four, eight = _size(4, BUDGET=""), _size(8)                # the growth, whether or not 4 is in budget
    # from N_MAX = 4 to 8, each of the two gain-set buffers grows by A 4*(64 - 16) + B, C, F 3*4*4
    # + K 4*4 = 256 B and the loop's xhat and x0 by 2*4*4 = 32 B (all int32, no padding added)
    assert eight["core"]["static_ram"] - four["core"]["static_ram"] == 2 * 256 + 32
    assert eight["budget"] == {"flash": None, "ram": None} and eight["over"] is False


def test_qemu_trace_counts_one_int64_product_per_multiply_of_the_loop(m0):
    """Per step the loop forms n^2 + n (prediction) + n (C x0) + n (F innov) + n + 1 (K) products;
    each is one fx_mul (16 x 16 partial products), so MULS per product is the same for n = 3 and 8."""
    import icount
    cases = fwcases.random_cases(400, seed=3)
    elf = fw.build_dir(8) / "m0" / "selftest.elf"
    per_product = []
    for n in (3, 8):
        r = icount.count_step(elf, next(c.gs for c in cases if c.gs.n == n), steps=8)
        assert r["instructions"] < r["cycles"] < 3 * r["instructions"]
        per_product.append(r["muls"] / (n * n + 4 * n + 1))
    assert per_product[0] == per_product[1] and per_product[0] == int(per_product[0]) > 0


def test_stack_bound_of_make_size_holds_against_a_painted_stack_in_qemu(m0):
    """The selftest image's stack bound (same method as the unit's) is not exceeded when it runs."""
    import size
    objs = fw.make("print-SELFTEST_OBJS").split()
    bound = size.measure(m0 / "selftest.elf", [fw.FIRMWARE / o for o in objs], "arm-none-eabi-size",
                         "arm-none-eabi-objdump")
    sc = _paper_script(samples=20)
    script = sc.text().replace("X 0\n", "A 20 2100\nM\nX 0\n")
    used = int(fw.run_selftest(fw.qemu_argv(m0 / "selftest.elf"), script)[-1])
    assert 0 < used <= bound["stack"] - bound["exception_bytes"]
