"""The chip's integer loop against the float law it implements."""
import dataclasses
from fractions import Fraction

import numpy as np

from contract import gainset
from contract.gainset import N_MAX
from contract.scaling import SETPOINT_SHIFT
from local_unit import loop
from supervisor.quantise import quantise
from supervisor.simulate import FloatController

from conftest import PAPER_A, PAPER_B, PAPER_C, PAPER_F


def _gs(converters, K, u_lim=(-2.0, 2.0), version=1, **kw):
    adc, dac = converters
    return gainset.parse(quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac,
                                  u_min=u_lim[0], u_max=u_lim[1], version=version, **kw))


K_PAPER = np.array([0.58540, 0.0, 0.58540, 0.31732])


def _loop(gs, y0=1.0, adc_lsb=None):
    s = loop.LoopQ31()
    loop.init(s, gs)
    loop.load_setpoint(s, round(y0 / adc_lsb * (1 << SETPOINT_SHIFT)))
    return s


def test_integer_step_tracks_the_float_law_on_the_same_measurements_without_resync(converters):
    adc, dac = converters
    gs = _gs(converters, K_PAPER)
    s = _loop(gs, 1.0, adc.lsb)
    ctrl = FloatController(K_PAPER, PAPER_A, PAPER_B, PAPER_C, PAPER_F, -2.0, 2.0)
    rng = np.random.default_rng(2)
    u_prev, clamped = 0.0, 0
    for _ in range(400):
        counts = adc.to_counts(float(rng.uniform(0.7, 1.3)))
        d = loop.step(s, counts)
        u = ctrl.step(adc.to_value(counts), 1.0, u_prev)     # the float law keeps its own accumulator
        assert abs(d - dac.to_counts(u)) <= 1
        u_prev = dac.to_value(d)                              # both drive the same plant input
        clamped += ctrl.u in (-2.0, 2.0)
    assert clamped <= 5      # the outputs stayed inside the limits: the accumulators were free to drift


def test_init_fills_the_callers_struct_and_resets_only_when_told(converters):
    gs = _gs(converters, K_PAPER)
    s = loop.LoopQ31()
    assert loop.init(s, gs) is None
    assert (s.n, s.version, list(s.K[:4])) == (3, 1, list(gs.K))
    assert s.u_q == 0 and s.dac_prev == 0 and list(s.xhat) == [0] * N_MAX
    loop.step(s, gs.adc_zero + 400)
    kept = (list(s.xhat), s.u_q)
    loop.init(s, dataclasses.replace(gs, version=2), reset_state=False)
    assert (list(s.xhat), s.u_q, s.version) == (*kept, 2)
    loop.init(s, gs)
    assert list(s.xhat) == [0] * N_MAX and s.u_q == 0 and s.version == 1


def test_load_setpoint_realigns_q16_to_the_loops_q_format_rounding_half_up(converters):
    gs = _gs(converters, K_PAPER)
    s = loop.LoopQ31()
    loop.init(s, dataclasses.replace(gs, sX=16))
    loop.load_setpoint(s, 74565)
    assert s.y0_q == 74565                          # Q16 -> Q16: unchanged
    loop.init(s, dataclasses.replace(gs, sX=14))
    loop.load_setpoint(s, 74565)
    assert s.y0_q == 18641                          # 74565 / 4 = 18641.25 -> 18641
    loop.load_setpoint(s, 74566)
    assert s.y0_q == 18642                          # 18641.5 rounds half up
    loop.init(s, dataclasses.replace(gs, sX=18))
    loop.load_setpoint(s, -3)
    assert s.y0_q == -12                            # a left shift is exact


def test_stored_clamped_output_does_not_wind_up(converters):
    adc, dac = converters
    gs = _gs(converters, K_PAPER, u_lim=(-0.2, 0.2))
    s = _loop(gs, 1.0, adc.lsb)
    hi = dac.to_counts(0.2)
    outs = [loop.step(s, adc.to_counts(0.0)) for _ in range(50)]   # error stays +1 for 50 samples
    assert max(outs) == hi and outs[-1] == hi
    # the error reverses: the very next sample leaves the limit (an unclamped integral would need ~50)
    assert loop.step(s, adc.to_counts(2.0)) < hi


def test_switch_to_the_same_gains_changes_nothing(converters):
    adc, _ = converters
    a = _gs(converters, K_PAPER, version=1)
    b = dataclasses.replace(a, version=2)
    s1, s2 = _loop(a, 1.0, adc.lsb), _loop(a, 1.0, adc.lsb)
    ys = [adc.to_counts(v) for v in np.linspace(0, 1.2, 30)]
    out1, out2 = [], []
    for l, c in enumerate(ys):
        if l == 10:
            loop.switch(s2, b)
        out1.append(loop.step(s1, c))
        out2.append(loop.step(s2, c))
    assert out1 == out2 and s2.version == 2


def test_switch_keeps_the_output_when_the_q_format_changes(converters):
    adc, _ = converters
    a = _gs(converters, K_PAPER)
    s = _loop(a, 1.0, adc.lsb)
    for c in (0, 100, 300):
        loop.step(s, adc.zero + c)
    before = s.dac_prev
    b = dataclasses.replace(a, sX=a.sX - 2, version=2)
    loop.switch(s, b)
    assert s.dac_prev == before
    assert s.y0_q == round(1.0 / adc.lsb * (1 << b.sX))


def test_coast_holds_the_output_and_runs_the_model_open_loop(converters):
    gs = _gs(converters, K_PAPER)
    s = loop.LoopQ31()
    loop.init(s, gs)
    loop.hold(s, 2500)
    u_rel = 2500 - gs.dac_zero
    for _ in range(3):
        before = list(s.xhat[:3])
        loop.coast(s)
        assert s.dac_prev + s.dac_zero == 2500
        # x0 = A xhat + B u of (3.4), exactly in rationals, then back to Q sX: the integers within one LSB
        for i in range(3):
            exact = (sum(Fraction(gs.A[3 * i + j], 1 << gs.sA) * before[j] for j in range(3))
                     + Fraction(gs.B[i] * u_rel, 1 << gs.sB) * (1 << gs.sX))
            assert abs(s.xhat[i] - exact) <= 1
    assert s.xhat[0] != 0                              # B u moved the open-loop estimate


def _plant_loop(res, plant, n, x=None, s=None, y0=1.0):
    """Run the integer loop of ``res`` (a pipeline Result) on ``plant`` (its model, states x) for n samples
    at the set-point y0; (DAC counts, x, s)."""
    from supervisor.models import sopdt_model  # noqa: F401  (the plants below)
    adc, dac = res.adc, res.dac
    if s is None:
        s = loop.LoopQ31()
        loop.init(s, res.gainset)
        loop.set_setpoint(s, round(y0 / adc.lsb * (1 << s.sX)) if False else 0)
        loop.load_setpoint(s, round((y0 - adc.to_value(res.gainset.adc_zero)) / adc.lsb * (1 << 16)))
    x = np.zeros(plant.A.shape[0]) if x is None else x
    out = []
    for _ in range(n):
        y = float(np.ravel(plant.C @ x)[0])
        d = loop.step(s, adc.to_counts(y))
        out.append(d)
        x = plant.A @ x + plant.B.ravel() * dac.to_value(d)
    return out, x, s


def test_a_switch_to_a_set_of_another_model_at_rest_is_bumpless():
    """A FOPDT plant held at y0 = 1 by a set designed for an SOPDT stand-in (other states, other n), then
    switched to a set designed for its FOPDT: the estimate is re-made at the new model's rest (it was kept
    across the same n, or zeroed: the output jumped)."""
    import dataclasses as dc
    from supervisor.models import sopdt_model
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec, ModelSpec
    base = DesignSpec(y_range=(-2.0, 4.0), u_range=(-2.0, 2.0), node=1)
    plant = sopdt_model(2.2, 0.35, 1.6, 0.0, 0.1)
    for stand_in in (dict(gain=2.0, delay_s=0.2, T1_s=1.2, T2_s=0.4), dict(gain=1.0, delay_s=0.0, T1_s=1.0, T2_s=0.3)):
        old = build(dc.replace(base, model=ModelSpec(kind="sopdt", dt_s=0.1, **stand_in), q=1e-3, version=1))
        new = build(dc.replace(base, model=ModelSpec(kind="sopdt", dt_s=0.1, gain=2.2, delay_s=0.35, T1_s=1.6,
                                                     T2_s=0.0), r=0.176, alpha=0.736, version=2))
        before, x, s = _plant_loop(old, plant, 600)
        rest = float(np.mean(before[-50:]))
        assert max(abs(d - rest) for d in before[-50:]) <= 4                  # at rest, within its ripple
        loop.switch(s, new.gainset)
        after, _, _ = _plant_loop(new, plant, 40, x=x, s=s)
        assert max(abs(d - rest) for d in after) <= 6, (stand_in, after[:10])
