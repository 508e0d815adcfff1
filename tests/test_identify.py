"""System identification (supervisor.identify) on data from known FOPDT/SOPDT plants."""
from __future__ import annotations

import json
import math
try:                                   # Python >= 3.11
    import tomllib
except ImportError:                    # Python 3.10
    import tomli as tomllib

import numpy as np
import pytest

from contract.scaling import Converter
from plant_sim.plant import LinearPlant
from supervisor.errors import ModelError
from supervisor.identify import Identified, IdentifyError, identify, write_toml
from supervisor.identify_fit import unit_response
from supervisor.model_file import load_toml
from supervisor.models import sopdt_model

SPAN = (-2.0, 4.0)
ADC = Converter.from_range(12, *SPAN)


def random_plant(rng, kind: str):
    """(gain, delay, T1, T2, dt) in sensible ranges: a fractional delay of 0..6 samples, T1 of 5..25 samples."""
    dt = float(rng.choice([0.1, 0.5, 1.0]))
    T1 = rng.uniform(8.0, 25.0) * dt if kind == "fopdt" else rng.uniform(5.0, 15.0) * dt
    T2 = rng.uniform(0.15, 0.6) * T1 if kind == "sopdt" else 0.0
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 3.0)), rng.uniform(0.0, 6.0) * dt, T1, T2, dt


def step_response(model, n: int, u=None) -> np.ndarray:
    """y(0..n-1) of ``model`` from rest under u (default a unit step at 0), stepped as the plant simulator does."""
    plant = LinearPlant(model.A, model.B, model.C)
    out = np.zeros(n)
    for l in range(n):
        out[l] = plant.output()
        plant.step(1.0 if u is None else u[l])
    return out


def record(rng, plant, noise_frac: float = 0.005, quantise: bool = True, back: bool = False):
    """(t, u, y): the true plant from steady state at u0, a step of u at a random sample moving y by
    20..50 % of the ADC span, Gaussian noise of ``noise_frac`` of the span, quantised to ADC counts.
    ``back``: once y has settled, u steps back to u0 and the record goes on as long again."""
    gain, delay, T1, T2, dt = plant
    span = SPAN[1] - SPAN[0]
    dy = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.5) * span
    y_start = rng.uniform(SPAN[0] + 0.3 - min(dy, 0.0), SPAN[1] - 0.3 - max(dy, 0.0))
    u0, k0 = rng.uniform(-0.5, 0.5), int(rng.integers(3, 20))
    settled = k0 + math.ceil((delay + 6.0 * (T1 + T2)) / dt) + 5
    n = 2 * settled - k0 if back else settled
    u = np.full(n, u0)
    u[k0:settled] += dy / gain
    model = sopdt_model(gain, delay, T1, T2, dt)
    y = y_start + step_response(model, n, u - u0)          # from rest in deviations = steady state at u0
    y = y + rng.normal(0.0, noise_frac * span, n)
    if quantise:
        y = np.array([ADC.to_value(ADC.to_counts(v)) for v in y])
    return np.arange(n) * dt, u, y


def _identified(kind: str, seed: int, structure: str = "auto", starts: int = 4, back: bool = False):
    rng = np.random.default_rng(seed)
    plant = random_plant(rng, kind)
    t, u, y = record(rng, plant, back=back)
    return plant, (t, u, y), identify(t, u, y, structure=structure, starts=starts)


def _residence(p) -> float:
    return p[1] + p[2] + p[3]


@pytest.mark.parametrize("delay", [0.0, 0.3, 1.0, 2.7])
@pytest.mark.parametrize("T2", [0.0, 0.8])
def test_fitted_response_is_the_sopdt_model_stepped_as_a_state_space(delay, T2):
    """predict() (a transfer function of sopdt_model's matrices) against stepping the state space itself."""
    rng = np.random.default_rng(7)
    u = 0.4 + np.repeat(rng.uniform(-1.0, 1.0, 8), 5)
    ident = Identified(kind="sopdt", gain=-1.7, delay=delay, T1=2.0, T2=T2, dt=0.5, sigma={}, fit_pct=0.0,
                       aic=0.0, whiteness=1.0, ljung_box_p=1.0, whiteness_lags=1, n_samples=len(u),
                       y_offset=0.25, u_offset=0.4)
    expected = 0.25 + step_response(sopdt_model(-1.7, delay, 2.0, T2, 0.5), len(u), u - 0.4)
    assert np.allclose(ident.predict(u), expected, atol=1e-12)


@pytest.mark.parametrize("delay, T2", [(4.7, 0.8), (9.0, 0.0), (13.1, 1.2)])
def test_a_fitted_dead_time_may_exceed_what_the_unit_holds_and_stays_the_exact_zoh_response(delay, T2):
    """Dead times of 9 to 26 samples (sopdt_model stops at 6 or 7) against an RK4 run of the continuous plant."""
    from test_models import continuous_response
    u = np.repeat(np.random.default_rng(2).uniform(-1.0, 1.0, 8), 5)
    ident = Identified(kind="sopdt", gain=1.3, delay=delay, T1=2.0, T2=T2, dt=0.5, sigma={}, fit_pct=0.0,
                       aic=0.0, whiteness=1.0, ljung_box_p=1.0, whiteness_lags=1, n_samples=len(u),
                       y_offset=0.0, u_offset=0.0)
    assert np.allclose(ident.predict(u), continuous_response(u, 1.3, delay, 2.0, T2, 0.5), atol=1e-9)
    with pytest.raises(ModelError, match="delay_s: expected a dead time of at most"):
        ident.model()


@pytest.mark.parametrize("kind, seed", [(k, s) for k in ("fopdt", "sopdt") for s in range(8)])
def test_gain_step_response_and_residence_time_are_within_what_the_data_can_show(kind, seed):
    plant, (t, u, y), ident = _identified(kind, seed)
    n = len(y)
    assert ident.gain == pytest.approx(plant[0], rel=0.03)
    true_step = step_response(sopdt_model(*plant), n)
    ident_step = ident.predict(ident.u_offset + np.ones(n)) - ident.y_offset   # a fitted dead time may exceed
    assert np.max(np.abs(ident_step - true_step)) <= 0.03 * abs(plant[0])      # what model() (the unit) holds
    assert ident.delay + ident.T1 + ident.T2 == pytest.approx(_residence(plant), rel=0.05)
    assert ident.T1 >= ident.T2 >= 0.0 and ident.delay >= 0.0


@pytest.mark.parametrize("kind, seed", [("fopdt", 224), ("fopdt", 242), ("sopdt", 210), ("sopdt", 285)])
def test_a_step_and_the_step_back_are_identified_within_what_the_data_can_show(kind, seed):
    """The starts' 28 %/63 % times are read on the response to the step, up to the step back: with the record's
    end (the baseline again) as the final value, every start of these seeds ended in a fit of 28..42 % (refused)."""
    plant, (t, u, y), ident = _identified(kind, seed, back=True)
    assert np.count_nonzero(np.diff(u)) == 2 and y[-1] == pytest.approx(y[0], abs=0.2)
    true_step = step_response(sopdt_model(*plant), len(y))
    ident_step = ident.predict(ident.u_offset + np.ones(len(y))) - ident.y_offset
    assert ident.gain == pytest.approx(plant[0], rel=0.03)
    assert np.max(np.abs(ident_step - true_step)) <= 0.03 * abs(plant[0])
    assert ident.delay + ident.T1 + ident.T2 == pytest.approx(_residence(plant), rel=0.05)


def _covered(plant, ident, n: int) -> dict:
    """Per parameter: the truth within 3 sigma; ``step``: the true unit-step response within 3 sigma["step"]
    (a share of |gain|) of the identified one at every one of the record's ``n`` samples."""
    truth = dict(zip(("gain", "delay", "T1", "T2"), plant[:4]), residence=_residence(plant))
    est = {"gain": ident.gain, "delay": ident.delay, "T1": ident.T1, "T2": ident.T2,
           "residence": ident.delay + ident.T1 + ident.T2}
    out = {k: abs(est[k] - truth[k]) <= 3.0 * ident.sigma[k] for k in truth}
    true_step = plant[0] * unit_response(plant[4], np.ones(n), *plant[1:4])
    fitted = ident.gain * unit_response(ident.dt, np.ones(n), ident.delay, ident.T1, ident.T2)
    out["step"] = float(np.max(np.abs(fitted - true_step))) <= 3.0 * ident.sigma["step"] * abs(ident.gain)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fopdt", "sopdt"])
def test_the_truth_lies_within_3_sigma_in_95_percent_of_seeded_plants(kind):
    """Delay and the smaller lag trade off on noisy data, so sigma is what the test holds them to."""
    seeds = range(100, 160)
    hits = {k: 0 for k in ("gain", "delay", "T1", "T2", "residence", "step")}
    for seed in seeds:
        plant, (_, _, y), ident = _identified(kind, seed, structure=kind, starts=2)
        for k, ok in _covered(plant, ident, len(y)).items():
            hits[k] += ok
    assert all(h >= 0.95 * len(seeds) for h in hits.values()), hits


def test_auto_picks_the_fopdt_for_first_order_data():
    kinds = [_identified("fopdt", seed)[2].kind for seed in range(20, 30)]
    assert kinds.count("fopdt") >= 9, kinds


def test_auto_picks_the_sopdt_for_clear_second_order_data():
    for seed in range(3):
        rng = np.random.default_rng(seed)
        t, u, y = record(rng, (1.5, 0.4, 4.0, 2.5, 0.25), noise_frac=0.001)
        ident = identify(t, u, y)
        assert ident.kind == "sopdt", ident.candidates
        assert ident.candidates["sopdt"]["aic"] < ident.candidates["fopdt"]["aic"]


def test_a_forced_fopdt_has_no_second_lag_and_its_residual_is_not_white_on_second_order_data():
    rng = np.random.default_rng(4)
    t, u, y = record(rng, (1.5, 0.4, 4.0, 2.5, 0.25), noise_frac=0.001)
    forced, right = identify(t, u, y, structure="fopdt"), identify(t, u, y, structure="sopdt")
    assert forced.kind == "fopdt" and forced.T2 == 0.0 and forced.sigma["T2"] == 0.0
    assert forced.ljung_box_p < 1e-3 and forced.whiteness < 0.8
    assert right.ljung_box_p > 1e-3 and right.whiteness >= 0.8


def test_a_record_that_starts_from_rest_with_the_first_input_at_sample_0_is_fitted_with_u0():
    """Like a bench trace: the plant at rest under u = 0, u(0) already the controller's first output."""
    plant = (0.8, 0.6, 3.0, 1.0, 0.5)
    rng = np.random.default_rng(5)
    u = np.clip(1.2 + 0.6 * np.sin(np.arange(90) / 4.0) + rng.normal(0.0, 0.2, 90), -2.0, 2.0)
    y = step_response(sopdt_model(*plant), len(u), u) + rng.normal(0.0, 0.01, len(u))
    ident = identify(plant[4], u, y)
    assert ident.u0_fitted and ident.u_offset == pytest.approx(0.0, abs=3 * 0.05)
    assert ident.gain == pytest.approx(0.8, rel=0.03)


def test_times_and_dt_give_the_same_model_and_offsets_are_the_starting_steady_state():
    rng = np.random.default_rng(6)
    plant = random_plant(rng, "sopdt")
    t, u, y = record(rng, plant)
    a, b = identify(t + 100.0, u, y), identify(plant[4], u, y)
    assert (a.kind, a.gain, a.delay, a.T1, a.T2) == pytest.approx((b.kind, b.gain, b.delay, b.T1, b.T2))
    assert a.dt == pytest.approx(plant[4])
    assert not a.u0_fitted and a.u_offset == u[0]
    assert abs(a.y_offset - np.mean(y[:3])) < 0.1


def _step_data(n=60, k0=10):
    u = np.zeros(n)
    u[k0:] = 1.0
    return u


@pytest.mark.parametrize("t_or_dt, u, y, match", [
    (0.5, np.r_[0.0, np.ones(18)], np.ones(19), "expected at least 20 samples, found 19"),
    (0.5, np.zeros(30), np.ones(29), "expected u and y of equal length, found 30 and 29"),
    (0.5, np.ones(30), np.linspace(0, 1, 30), "expected an input that moves"),
    (0.5, _step_data(), np.where(np.arange(60) == 3, np.nan, 0.1), "y: expected finite numbers, found nan at sample 3"),
    (0.5, np.where(np.arange(60) == 5, np.inf, 1.0), np.arange(60.0), "u: expected finite numbers, found inf"),
    (0.0, _step_data(), np.arange(60.0), "expected a finite sample time dt > 0, found 0.0"),
    (np.r_[0.0, 0.5, 1.5, np.arange(3, 60) * 0.5], _step_data(), np.arange(60.0), "expected uniformly spaced times"),
    (np.arange(10.0), _step_data(), np.arange(60.0), "expected one time per sample"),
    (0.5, _step_data(), np.full(60, 0.3), "expected a response to u, found y = 0.3 at every sample"),
])
def test_bad_data_is_refused_with_a_one_line_error(t_or_dt, u, y, match):
    with pytest.raises(IdentifyError, match=match):
        identify(t_or_dt, u, y)


def test_a_dead_plant_is_refused():
    y = 0.5 + np.random.default_rng(1).normal(0.0, 0.03, 120)
    with pytest.raises(IdentifyError, match="expected a response to u, found none: gain .* within 3 sigma") as exc:
        identify(0.5, _step_data(120), y)
    assert exc.value.reason == "response"


@pytest.mark.parametrize("shape", ["exponential", "ramp"])
def test_a_diverging_or_integrating_response_is_refused(shape):
    k = np.arange(120.0)
    after = np.maximum(k - 12, 0.0)
    rise = 0.01 * np.expm1(after / 25.0) if shape == "exponential" else 0.05 * after
    y = 0.2 + rise + np.random.default_rng(1).normal(0.0, 0.03, 120)
    with pytest.raises(IdentifyError, match="expected a response that settles, found a lag T1 = .* record"):
        identify(0.5, _step_data(120), y)


def test_a_response_no_lag_model_fits_is_refused_below_the_fit_threshold():
    k = np.arange(200.0)
    t = np.maximum(k - 10, 0.0) * 0.5
    y = np.where(k > 10, 1.0 - np.exp(-t / 30.0) * np.cos(0.6 * t), 0.0) + np.random.default_rng(1).normal(0, 0.01, 200)
    with pytest.raises(IdentifyError, match="expected a stable FOPDT/SOPDT to fit at least 50 %, found"):
        identify(0.5, _step_data(200), y)


@pytest.mark.parametrize("kw, match", [({"structure": "third"}, "structure: expected one of fopdt, sopdt, auto"),
                                        ({"starts": 0}, "starts: expected an integer >= 1, found 0")])
def test_bad_options_are_refused(kw, match):
    with pytest.raises(IdentifyError, match=match):
        identify(0.5, _step_data(), np.arange(60.0), **kw)


def test_to_dict_is_json_with_the_model_fit_and_sigma_keys():
    _, _, ident = _identified("sopdt", 3)
    doc = json.loads(json.dumps(ident.to_dict()))
    assert set(doc["model"]) == {"kind", "gain", "delay", "T1", "T2", "dt"}
    assert {"gain", "delay", "T1", "T2"} <= set(doc["sigma"])
    assert doc["model"]["gain"] == ident.gain and doc["fit_pct"] == ident.fit_pct
    assert 0.0 <= doc["whiteness"]["inside_pct"] <= 100.0


@pytest.mark.parametrize("kind", ["fopdt", "sopdt"])
def test_the_toml_written_reads_back_as_the_same_model(tmp_path, kind):
    _, _, ident = _identified(kind, 2, structure=kind)
    path = tmp_path / "model.toml"
    write_toml(ident, path, source="trace.csv")
    with open(path, "rb") as fh:
        doc = tomllib.load(fh)
    assert doc["kind"] == "sopdt" and (doc["gain"], doc["delay"], doc["T1"], doc["T2"], doc["dt"]) == \
        (ident.gain, ident.delay, ident.T1, ident.T2, ident.dt)
    model, direct = load_toml(path), ident.model()
    for key in ("A", "B", "C"):
        assert np.array_equal(getattr(model, key), getattr(direct, key))
    assert model.dt_s == ident.dt and "fit" in path.read_text().splitlines()[0]

