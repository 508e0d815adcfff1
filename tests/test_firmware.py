"""The C loop core (firmware/src/fixed.c, loop.c, host build) against local_unit, count for count."""
import ctypes as ct
import dataclasses
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from contract.scaling import setpoint_q
from local_unit import fixed, loop
from supervisor.models import dc_gain

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwcases  # noqa: E402
import fwharness as fw  # noqa: E402

I32 = (fixed.INT32_MIN, fixed.INT32_MAX)
I64 = (fixed.INT64_MIN, fixed.INT64_MAX)


@pytest.fixture(scope="module")
def lib8():
    fw.need(fw.HOST_TOOLS)
    return fw.load(8)


@pytest.fixture(scope="module")
def lib4():
    fw.need(fw.HOST_TOOLS)
    return fw.load(4)


@pytest.fixture(scope="module")
def cases():
    return fwcases.random_cases(1000, seed=12)


def _edge_values(rng, lo, hi, count):
    edges = [lo, lo + 1, -(1 << 40), -(1 << 31) - 1, -3, -2, -1, 0, 1, 2, 3, (1 << 31), 1 << 40, hi - 1, hi]
    small = [rng.choice([-1, 1]) * rng.getrandbits(rng.randint(1, hi.bit_length() - 1)) for _ in range(count)]
    return [v for v in edges if lo <= v <= hi] + [rng.randint(lo, hi) for _ in range(count)] + small


def test_sat32_and_the_saturating_adds_match_python_at_the_edges(lib8):
    rng = random.Random(1)
    vals = _edge_values(rng, *I64, 300)
    for v in vals:
        assert lib8.fx_sat32(v) == fixed.sat32(v)
    for a, b in zip(vals, reversed(vals)):
        assert lib8.fx_add64(a, b) == fixed.sat64(a + b)
        assert lib8.fx_sub64(a, b) == fixed.sat64(a - b)


def test_mul_is_the_exact_product_of_two_int32(lib8):
    rng = random.Random(7)
    ops = _edge_values(rng, *I32, 2000)
    for a in ops:
        b = rng.choice(ops)
        assert lib8.fx_mul(a, b) == a * b
    assert lib8.fx_mul(fixed.INT32_MIN, fixed.INT32_MIN) == 1 << 62


def test_mac_and_msub_saturate_the_int64_accumulator_as_python_does(lib8):
    rng = random.Random(2)
    accs = _edge_values(rng, *I64, 200)
    ops = _edge_values(rng, *I32, 200)
    for acc in accs:
        a, b = rng.choice(ops), rng.choice(ops)
        assert lib8.fx_mac(acc, a, b) == fixed.mac(acc, a, b)
        assert lib8.fx_msub(acc, a, b) == fixed.mac(acc, -a, b)


def test_rshift_round_matches_python_for_every_shift_and_sign(lib8):
    rng = random.Random(3)
    vals = _edge_values(rng, *I64, 40)
    for s in range(-70, 71):
        for v in vals:
            assert lib8.fx_rshift_round(v, s) == fixed.rshift_round(v, s), (v, s)


def test_align_and_clamp_match_python(lib8):
    rng = random.Random(4)
    for v in _edge_values(rng, *I64, 300):
        f, t = rng.randint(0, 40), rng.randint(0, 40)
        assert lib8.fx_align(v, f, t) == fixed.align(v, f, t)
        lo, hi = sorted(rng.randint(*I64) for _ in range(2))
        assert lib8.fx_clamp(v, lo, hi) == fixed.clamp(v, lo, hi)


def _state(lib, S, n_max):
    return (S.u_q, S.dac_prev, S.y0_q, list(S.xhat)[:n_max])


def _py_state(s, n_max):
    return (s.u_q, s.dac_prev, s.y0_q, list(s.xhat)[:n_max])


def _adc(rng, case, y):
    """The ADC count of y, with noise; now and then out of range or a wild int32."""
    roll = rng.random()
    if roll < 0.02:
        return rng.randint(*I32)
    if roll < 0.05:
        return rng.choice([-1, -(1 << 16), case.adc.max_count + 1, 1 << 20])
    return case.adc.to_counts(y + rng.gauss(0.0, case.adc.lsb))


def _reachable_setpoint(rng, case):
    """y0 in the loop's Q sX: the steady-state output for an input inside the limits."""
    u = case.dac.to_value(rng.randint(case.gs.u_min, case.gs.u_max))
    y0 = min(max(dc_gain(case.model) * u, case.adc.lo), case.adc.hi)
    return setpoint_q(y0, case.gs.y_lsb, case.gs.sX)


def _run_pair(lib, case, other, rng, steps=40):
    """One gain set driven through a closed loop with faults; the same calls on C and Python, compared."""
    n_max = lib.n_max
    cgs, cother = lib.gainset(case.gs), lib.gainset(other.gs)
    S = lib.Loop()
    assert lib.loop_init(ct.byref(S), ct.byref(cgs), 1) == 0
    s = loop.LoopQ31()
    loop.init(s, case.gs)
    A, B, C = case.model.A, case.model.B.reshape(-1), case.model.C.reshape(-1)
    x = np.zeros(A.shape[0])
    running = case
    y0_q = _reachable_setpoint(rng, case)
    lib.loop_set_setpoint(ct.byref(S), y0_q)
    loop.set_setpoint(s, y0_q)
    for l in range(steps):
        roll = rng.random()
        if roll < 0.08:                                   # an outage or a rejected frame: coast
            lib.loop_coast(ct.byref(S))
            loop.coast(s)
            dac_c = dac_p = s.dac_prev + s.dac_zero
        elif roll < 0.11:                                 # safe output / an arbitrary held count
            d = rng.choice([running.gs.u_safe, rng.randint(running.gs.u_min, running.gs.u_max),
                            rng.randint(-(1 << 20), 1 << 20)])
            lib.loop_hold(ct.byref(S), d)
            loop.hold(s, d)
            dac_c = dac_p = s.dac_prev + s.dac_zero
        elif roll < 0.13:
            d = rng.randint(0, running.dac.max_count)
            lib.loop_reset(ct.byref(S), d)
            loop.reset(s, d)
            dac_c = dac_p = s.dac_prev + s.dac_zero
        elif roll < 0.16:
            y0 = rng.randint(-(1 << 40), 1 << 40) if rng.random() < 0.1 else _reachable_setpoint(rng, running)
            lib.loop_set_setpoint(ct.byref(S), y0)
            loop.set_setpoint(s, y0)
            dac_c = dac_p = None
        elif roll < 0.19:                                 # a new gain set at a sample boundary
            running = other if running is case else case
            assert lib.loop_switch(ct.byref(S), ct.byref(cother if running is other else cgs)) == 0
            loop.switch(s, running.gs)
            dac_c = dac_p = None
        else:
            adc = _adc(rng, running, float(C @ x))
            dac_c = lib.loop_step(ct.byref(S), adc)
            dac_p = loop.step(s, adc)
        assert dac_c == dac_p, (l, running.gs.n)
        assert _state(lib, S, n_max) == _py_state(s, n_max), (l, running.gs.n)
        x = A @ x + B * running.dac.to_value(s.dac_prev + s.dac_zero)     # the plant of the first set
    return steps


def test_loop_matches_local_unit_count_for_count_on_1000_random_designs_with_faults(lib8, cases):
    rng = random.Random(5)
    assert len(cases) == 1000 and {c.gs.n for c in cases} == set(range(1, 9))
    total = sum(_run_pair(lib8, case, cases[(i + 1) % len(cases)], rng) for i, case in enumerate(cases))
    assert total == 40 * 1000


def test_n_max_4_build_matches_for_small_plants_and_refuses_larger_ones(lib4, cases):
    rng = random.Random(6)
    small = [c for c in cases if c.gs.n <= 4][:60]
    for i, case in enumerate(small):
        _run_pair(lib4, case, small[(i + 1) % len(small)], rng, steps=30)
    big = next(c for c in cases if c.gs.n > 4)
    S = lib4.Loop()
    g = lib4.Gainset()
    g.n = big.gs.n
    assert lib4.loop_init(ct.byref(S), ct.byref(g), 1) == -1
    with pytest.raises(fw.FirmwareError, match="at most N_MAX = 4"):
        lib4.gainset(big.gs)


def test_load_setpoint_matches_python_for_every_sx_and_any_int64(lib8, cases):
    """sat32(align(y0_q16, 16, sX)) (local_unit.loop.load_setpoint) for any int64, where Python's sat64 acts
    too (moved up by 8 bits, or rounded at INT64_MAX): loop.c's plain shift and saturation give the same."""
    rng = random.Random(13)
    cg = lib8.gainset(cases[0].gs)
    S, P = lib8.Loop(), loop.LoopQ31()
    values = _edge_values(rng, *I64, 300)
    for sX in range(25):
        cg.sX = P.sX = sX
        assert lib8.loop_init(ct.byref(S), ct.byref(cg), 1) == 0
        for y in values:
            lib8.loop_load_setpoint(ct.byref(S), y)
            loop.load_setpoint(P, y)
            assert S.y0_q == P.y0_q, (sX, y)


def test_resume_after_hold_is_local_unit_resume(lib8, cases):
    """loop_hold then loop_resume (the unit's take-over) leaves the state local_unit.loop.resume does."""
    rng = random.Random(14)
    for case in cases[:40]:
        gs = case.gs
        cg = lib8.gainset(gs)
        S, P = lib8.Loop(), loop.LoopQ31()
        assert lib8.loop_init(ct.byref(S), ct.byref(cg), 1) == 0
        loop.init(P, gs)
        adc, dac = rng.randint(0, case.adc.max_count), rng.randint(gs.u_min, gs.u_max)
        lib8.loop_hold(ct.byref(S), dac)
        lib8.loop_resume(ct.byref(S), adc)
        loop.resume(P, adc, dac)
        assert _state(lib8, S, 8) == _py_state(P, 8), gs.n


def _other_q_formats(gs, rng):
    """gs with another sX and sU that pass contract.gainset's checks (headroom, the int64 bounds), or gs."""
    from contract import bounds
    keys = ("n", "A", "sA", "B", "sB", "C", "sC", "F", "sF", "K", "sK", "sX", "sU", "adc_bits", "adc_zero",
            "dac_bits", "dac_zero")
    for _ in range(50):
        g = dataclasses.replace(gs, sX=rng.randint(0, 29 - gs.adc_bits), sU=rng.randint(0, 29 - gs.dac_bits))
        if g.sK + g.sX >= g.sU and bounds.first_overflow(**{k: getattr(g, k) for k in keys}) is None:
            return g
    return gs


def test_loop_apply_then_the_set_point_is_local_unit_init_or_switch_then_load_setpoint(lib8, cases):
    """loop_apply (from no set: init at rest; then the switch with no y0 re-expressed, the same zeros) and the
    set-point loaded after it, as Unit._apply_gainset does: the state of local_unit.loop's init, or switch,
    then load_setpoint."""
    rng, nrng, done = random.Random(15), np.random.default_rng(15), 0
    for i, case in enumerate(cases[:60]):
        target = fwcases.switch_target(case, cases[(i + 7) % len(cases)], nrng, case.gs.version + 1)
        if target is None:
            continue
        target = _other_q_formats(target, rng) if i % 2 else target      # the pipeline keeps sX and sU
        cg, ct_ = lib8.gainset(case.gs), lib8.gainset(target)
        S, P = lib8.Loop(), loop.LoopQ31()
        S.u_q, S.xhat[0] = 5, 7                             # loop_apply from no set starts at rest
        lib8.loop_apply(ct.byref(S), ct.byref(cg))
        loop.init(P, case.gs)
        y0_q16 = rng.randint(-(1 << 24), 1 << 24)
        lib8.loop_load_setpoint(ct.byref(S), y0_q16)
        loop.load_setpoint(P, y0_q16)
        assert _state(lib8, S, 8) == _py_state(P, 8)
        for _ in range(5):
            adc = rng.randint(0, case.adc.max_count)
            assert lib8.loop_step(ct.byref(S), adc) == loop.step(P, adc)
        lib8.loop_apply(ct.byref(S), ct.byref(ct_))
        lib8.loop_load_setpoint(ct.byref(S), y0_q16)
        loop.switch(P, target)
        loop.load_setpoint(P, y0_q16)
        assert _state(lib8, S, 8) == _py_state(P, 8), (case.gs.n, target.n)
        done += 1
    assert done >= 40


def test_switch_to_another_model_settles_the_estimate_as_the_python_unit_does_and_keeps_the_output(lib8, cases):
    """Another plant order (another model): the estimate is the new observer's rest for the output held and
    the old estimate's C xhat (local_unit.loop.switch), the same integers as the Python twin's."""
    from local_unit import loop as pyloop
    a = next(c for c in cases if c.gs.n == 3)
    b = next(c for c in cases if c.gs.n == 5)
    ga, gb = lib8.gainset(a.gs), lib8.gainset(b.gs)
    S, P = lib8.Loop(), pyloop.LoopQ31()
    lib8.loop_init(ct.byref(S), ct.byref(ga), 1)
    pyloop.init(P, a.gs)
    for adc in (a.gs.adc_zero + 40, a.gs.adc_zero + 80, a.gs.adc_zero + 120):
        assert lib8.loop_step(ct.byref(S), adc) == pyloop.step(P, adc)
    u_abs = S.dac_prev + a.gs.dac_zero
    lib8.loop_switch(ct.byref(S), ct.byref(gb))
    pyloop.switch(P, b.gs)
    assert list(S.xhat)[:5] == list(P.xhat)[:5] and any(S.xhat) and list(S.xhat)[5:] == [0] * 3
    # bumpless: the absolute output carries over, re-rounded once into the new Q-format (at most one count)
    assert abs(S.dac_prev + b.gs.dac_zero - min(max(u_abs, b.gs.u_min), b.gs.u_max)) <= 1
