"""The chip's integer loop against the float law it implements."""
import dataclasses

import numpy as np

from contract import gainset
from local_unit import loop
from supervisor.quantise import quantise
from supervisor.simulate import FloatController

from conftest import PAPER_A, PAPER_B, PAPER_C, PAPER_F


def _gs(converters, K, u_lim=(-2.0, 2.0), version=1, **kw):
    adc, dac = converters
    return gainset.parse(quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac,
                                  u_min=u_lim[0], u_max=u_lim[1], version=version, **kw))


K_PAPER = np.array([0.58540, 0.0, 0.58540, 0.31732])


def test_integer_step_tracks_the_float_law_on_the_same_measurements(converters):
    adc, dac = converters
    gs = _gs(converters, K_PAPER)
    s = loop.init(gs)
    loop.set_setpoint(s, round(1.0 / adc.lsb * (1 << gs.sX)))
    ctrl = FloatController(K_PAPER, PAPER_A, PAPER_B, PAPER_C, PAPER_F, -2.0, 2.0)
    rng = np.random.default_rng(1)
    u_prev = 0.0
    for _ in range(80):
        counts = adc.to_counts(float(rng.uniform(-0.5, 1.5)))
        d = loop.step(s, counts)
        u = ctrl.step(adc.to_value(counts), 1.0, u_prev)
        assert abs(d - dac.to_counts(u)) <= 1
        u_prev = dac.to_value(d)
        ctrl.u = dac.to_value(s.u_q / (1 << s.sU) + dac.zero)   # keep both on the same accumulator


def test_stored_clamped_output_does_not_wind_up(converters):
    adc, dac = converters
    gs = _gs(converters, K_PAPER, u_lim=(-0.2, 0.2))
    s = loop.init(gs)
    loop.set_setpoint(s, round(1.0 / adc.lsb * (1 << gs.sX)))
    hi = dac.to_counts(0.2)
    outs = [loop.step(s, adc.to_counts(0.0)) for _ in range(50)]   # error stays +1 for 50 samples
    assert max(outs) == hi and outs[-1] == hi
    # the error reverses: the very next sample leaves the limit (an unclamped integral would need ~50)
    assert loop.step(s, adc.to_counts(2.0)) < hi


def test_switch_to_the_same_gains_changes_nothing(converters):
    adc, _ = converters
    a = _gs(converters, K_PAPER, version=1)
    b = dataclasses.replace(a, version=2)
    s1, s2 = loop.init(a), loop.init(a)
    for s in (s1, s2):
        loop.set_setpoint(s, round(1.0 / adc.lsb * (1 << a.sX)))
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
    s = loop.init(a)
    loop.set_setpoint(s, round(1.0 / adc.lsb * (1 << a.sX)))
    for c in (0, 100, 300):
        loop.step(s, adc.zero + c)
    before = s.dac_prev
    b = dataclasses.replace(a, sX=a.sX - 2, version=2)
    loop.switch(s, b)
    assert s.dac_prev == before
    assert s.y0_q == round(1.0 / adc.lsb * (1 << b.sX))


def test_coast_holds_the_output_and_runs_the_model(converters):
    gs = _gs(converters, K_PAPER)
    s = loop.init(gs)
    loop.hold(s, 2500)
    before = list(s.xhat[:3])
    loop.coast(s)
    assert s.dac_prev + s.dac_zero == 2500
    assert list(s.xhat[:3]) != before          # B u moved the open-loop estimate
    assert all(isinstance(v, int) for v in s.xhat)
