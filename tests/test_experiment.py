"""The tuning experiment (supervisor.experiment): step and relay through manual mode, and every abort path.

A fake unit stands in for the link and the sample source: a first-order plant stepped one
sample per ``next()``, whose mode pushes apply at the next sample as the real unit's do.
Every abort must leave it at its prior output, back in auto.
"""
import math

import numpy as np
import pytest

from supervisor import experiment as ex
from supervisor.experiment import ExperimentError, Relay, Sample, Settings, run, settled
from supervisor.experiment_rules import at_rest, oscillation


class FakeUnit:
    """Link and source in one: y(l+1) = a y(l) + (1 - a) K u(l) + noise; a push applies from the next sample."""

    def __init__(self, gain=2.0, tau_samples=10.0, u0=0.5, noise=0.0, seed=0, silent_after=None, refuse=False,
                 x0=None, auto_noise=0.0, y_range=None):
        self.a, self.gain, self.noise = math.exp(-1.0 / tau_samples), gain, noise
        self.u, self.x, self.l = u0, gain * u0 if x0 is None else x0, 0
        self.u0, self.auto_noise, self.y_range = u0, auto_noise, y_range     # auto: u0 + noise; y clipped (the ADC)
        self.sent = []                                  # every sample sent
        self.control = "auto"
        self.rng = np.random.default_rng(seed)
        self.silent_after, self.refuse = silent_after, refuse
        self.log = []                                  # (sample, mode, u) of every push applied

    # link
    def _push(self, mode, u):
        if self.refuse:
            return {"ok": False, "reason": "signature", "message": "mode: no key"}
        if self.silent_after is not None and self.l >= self.silent_after:
            raise OSError("no ack within the timeout")
        self.control = mode                 # the ack comes once applied: from sample l on
        if mode == "manual":
            self.u = u
        self.log.append((self.l, mode, u))
        return {"ok": True, "sample": self.l, "control": mode}

    def manual(self, u, lease_s):
        return self._push("manual", u)

    def auto(self):
        return self._push("auto", None)

    def state(self):
        return {"control": self.control}

    # source
    def next(self, timeout_s):
        if self.silent_after is not None and self.l >= self.silent_after:
            return None
        y = self.x + (self.rng.normal(0.0, self.noise) if self.noise else 0.0)
        if self.y_range is not None:
            y = min(max(y, self.y_range[0]), self.y_range[1])
        if self.control == "auto" and self.auto_noise:
            self.u = self.u0 + self.rng.normal(0.0, self.auto_noise)
        smp = Sample(self.l, y, self.u)
        self.sent.append(smp)
        self.x = self.a * self.x + (1 - self.a) * self.gain * self.u
        self.l += 1
        return smp


def settings(**kw):
    return Settings(**{"dt": 0.1, "step_size": 0.25, "max_time_s": 60.0, "y_resolution": 1e-3, **kw})


def test_a_step_experiment_records_a_flat_baseline_then_the_step_until_y_settles():
    unit = FakeUnit()
    trace = run(unit, unit, settings())
    u, y = np.array(trace.u), np.array(trace.y)
    assert trace.settled and trace.ended == "settled" and trace.u_prior == 0.5
    assert np.all(u[:20] == 0.5) and np.all(u[20:] == 0.75)
    # settled by the criterion means the first-order response has done most of its way
    assert abs(y[-1] - 2.0 * 0.75) < 0.05 * 0.5
    assert len(trace.samples) < 20 + 200
    assert (unit.control, unit.u) == ("auto", 0.5)            # back at the prior output, in auto


@pytest.mark.parametrize("u0, limits, du", [(0.5, (0.0, 2.0), 0.4),      # below the middle: up, a fifth of 2
                                             (1.5, (0.0, 2.0), -0.4),    # above it: down
                                             (1.9, (-2.0, 2.0), -0.8),
                                             (0.1, (0.0, 0.4), 0.08)])
def test_with_no_step_size_the_step_is_a_fifth_of_the_output_limits_toward_the_farther_one(u0, limits, du):
    unit = FakeUnit(u0=u0)
    trace = run(unit, unit, settings(step_size=None, u_limits=limits))
    steps = [u for _, mode, u in unit.log if mode == "manual" and u != u0]
    assert trace.u_prior == u0 and steps and steps[0] == pytest.approx(u0 + du)


def test_the_default_step_stops_at_the_limit_when_the_prior_output_sits_near_it():
    assert ex.default_step(0.95, (0.0, 1.0)) == pytest.approx(-0.2)
    assert ex.default_step(0.45, (0.0, 1.0)) == pytest.approx(0.2)
    assert ex.default_step(-1.0, (-1.0, 1.0)) == pytest.approx(0.4)
    assert ex.default_step(0.9, (0.0, 1.0)) < 0 and ex.default_step(0.5, (0.0, 1.0)) > 0


def test_a_step_back_records_the_return_to_the_prior_output_until_y_settles_again():
    unit = FakeUnit()
    trace = run(unit, unit, settings(step_back=True))
    u, y = np.array(trace.u), np.array(trace.y)
    up = np.flatnonzero(u == 0.75)
    assert trace.settled and trace.ended == "settled" and len(up) > 20
    assert np.all(u[:20] == 0.5) and np.all(u[up[0]:up[-1] + 1] == 0.75) and np.all(u[up[-1] + 1:] == 0.5)
    assert abs(y[up[-1]] - 1.5) < 0.05 * 0.5                 # the step settled before the step back
    assert abs(y[-1] - 1.0) < 0.05 * 0.5 and len(u) - up[-1] > 20    # and y came back, recorded
    assert (unit.control, unit.u) == ("auto", 0.5)


def test_a_dead_plant_with_a_step_back_is_still_no_response():
    unit = FakeUnit(gain=0.0)
    with pytest.raises(ExperimentError, match="expected y to respond") as exc:
        run(unit, unit, settings(step_back=True, max_time_s=5.0))
    assert exc.value.reason == "no-response" and unit.u == 0.5


def test_the_trace_rows_carry_the_bench_columns_and_a_uniform_time():
    unit = FakeUnit()
    trace = run(unit, unit, settings())
    rows = trace.rows(y0=1.0)
    assert ex.HEADER == ["sample", "y0", "y", "u", "faults", "t_s"]
    assert [r[5] for r in rows[:3]] == [0.0, 0.1, 0.2] and rows[0][1] == 1.0 and rows[-1][4] == 0


def test_y_leaving_its_limits_aborts_and_puts_the_output_back():
    unit = FakeUnit()
    with pytest.raises(ExperimentError, match=r"left the y limits \[0, 1.2\]") as exc:
        run(unit, unit, settings(y_limits=(0.0, 1.2)))
    assert exc.value.reason == "y-limits"
    assert max(s.y for s in exc.value.trace.samples) > 1.2
    assert (unit.control, unit.u) == ("auto", 0.5)
    assert [m for _, m, _ in unit.log][-2:] == ["manual", "auto"] and unit.log[-2][2] == 0.5


def test_a_dead_plant_is_no_response_at_max_time_and_the_output_goes_back():
    unit = FakeUnit(gain=0.0, noise=1e-3)
    with pytest.raises(ExperimentError, match="expected y to respond to the step") as exc:
        run(unit, unit, settings(max_time_s=10.0))
    assert exc.value.reason == "no-response" and (unit.control, unit.u) == ("auto", 0.5)


def test_a_response_lost_in_the_noise_is_refused_as_too_noisy():
    unit = FakeUnit(gain=2.0, noise=0.01)
    with pytest.raises(ExperimentError, match="too noisy to identify") as exc:
        run(unit, unit, settings(step_size=0.03, max_time_s=20.0))
    assert exc.value.reason == "noise" and unit.u == 0.5


def test_a_unit_that_stops_answering_ends_the_experiment_with_silent():
    unit = FakeUnit(silent_after=40)
    with pytest.raises(ExperimentError, match="the unit stopped answering") as exc:
        run(unit, unit, settings(sample_timeout_s=0.01))
    assert exc.value.reason == "silent"


def test_a_refused_mode_push_is_reported_with_the_units_reason():
    unit = FakeUnit(refuse=True)
    with pytest.raises(ExperimentError, match="the unit refused manual: signature") as exc:
        run(unit, unit, settings())
    assert exc.value.reason == "refused" and unit.u == 0.5


def test_a_unit_in_manual_before_stays_in_manual_at_its_prior_output():
    unit = FakeUnit()
    unit.control = "manual"
    run(unit, unit, settings())
    assert (unit.control, unit.u) == ("manual", 0.5)


def test_back_to_auto_false_leaves_the_unit_in_manual_at_the_prior_output():
    unit = FakeUnit()
    trace = run(unit, unit, settings(), back_to_auto=False)
    assert (unit.control, unit.u, trace.was_auto) == ("manual", 0.5, True)


def test_the_relay_switches_on_y_around_the_baseline_and_ends_after_its_cycles():
    unit = FakeUnit(tau_samples=5.0)
    trace = run(unit, unit, settings(method="relay", relay_amplitude=0.2, relay_hysteresis=0.02, relay_cycles=3))
    us = sorted(set(trace.u[20:]))
    assert us == [pytest.approx(0.3), pytest.approx(0.7)]
    switches = int(np.count_nonzero(np.diff(trace.u[20:]) != 0))
    assert switches == 2 * 3 and trace.settled and unit.u == 0.5      # the 7th crossing closes cycle 3


def test_relay_rule_needs_the_hysteresis_crossed_before_it_switches():
    r = Relay(0.0, 1.0, 0.1, ref=2.0)
    assert [r.next_u(y) for y in (2.05, 2.11, 1.95, 1.89, 2.0)] == [1.0, -1.0, -1.0, 1.0, 1.0]
    assert r.switches == 2


def test_settled_needs_a_significant_response_and_a_flat_window():
    k = np.arange(200)
    rising = 1.0 - np.exp(-k / 20.0)
    assert settled(rising, 0.0, 1e-3)                         # 10 time constants: flat
    assert not settled(rising[:40], 0.0, 1e-3)                # 2 time constants: still rising
    assert not settled(np.zeros(200), 0.0, 1e-3)              # nothing happened (dead time, dead plant)


@pytest.mark.parametrize("kw, found", [({"method": "ramp"}, "method: expected one of step, relay"),
                                       ({"step_size": 0.0}, "step size: expected a finite number other than 0"),
                                       ({"step_size": None}, "step size: expected one, or the unit's output limits"),
                                       ({"step_size": None, "u_limits": (1.0, 1.0)}, "output limits LO < HI"),
                                       ({"method": "relay"}, "relay amplitude: expected a number > 0"),
                                       ({"y_limits": (2.0, 1.0)}, "y limits: expected LO < HI"),
                                       ({"y_range": (4.0, -2.0)}, "y range: expected LO < HI"),
                                       ({"method": "relay", "relay_amplitude": 0.1, "step_back": True},
                                        "step back: expected with the step method only"),
                                       ({"dt": 0.0}, "dt: expected a number > 0"),
                                       ({"max_steps": 0, "step_back": True}, "max_steps: expected an integer > 0"),
                                       ({"max_steps": 2}, "max steps: expected 1 without the step back")])
def test_bad_settings_are_refused_with_one_line(kw, found):
    with pytest.raises(ValueError, match=found.replace("(", r"\(")):
        settings(**kw)


class LateUnit(FakeUnit):
    """A unit whose mode pushes apply ``delay`` samples after they arrive (at a later sample boundary)."""

    def __init__(self, delay=3, **kw):
        super().__init__(**kw)
        self.delay, self.pending = delay, []

    def _push(self, mode, u):
        if self.refuse or (self.silent_after is not None and self.l >= self.silent_after):
            return super()._push(mode, u)
        at = self.l + self.delay
        self.pending.append((at, mode, u))
        self.log.append((at, mode, u))
        return {"ok": True, "sample": at, "control": mode}

    def next(self, timeout_s):
        while self.pending and self.pending[0][0] <= self.l:
            _, self.control, u = self.pending.pop(0)
            self.u = u if self.control == "manual" else self.u
        return super().next(timeout_s)


def test_the_samples_between_a_step_push_and_its_sample_are_recorded_so_the_trace_has_no_gap(tmp_path):
    from supervisor.identify import identify
    unit = LateUnit(delay=3)
    trace = run(unit, unit, settings())
    samples = [s.sample for s in trace.samples]
    assert samples == list(range(samples[0], samples[0] + len(samples)))     # one row per sample, none skipped
    u = np.array(trace.u)
    k = int(np.argmax(u > 0.5))                                             # the first sample at the stepped output
    assert k >= 20 + 2 and np.all(u[:k] == 0.5) and np.all(u[k:] == 0.75)   # the gap's samples are at u_prior
    rows = trace.rows(y0=1.0)
    fit = identify([r[5] for r in rows], [r[3] for r in rows], [r[2] for r in rows], structure="fopdt")
    assert abs(fit.gain - 2.0) < 0.02 * 2.0


# --- the relay: judged by its oscillation, for either sign of the gain ---

def test_a_relay_on_a_noisy_plant_is_judged_by_its_oscillation_not_by_its_mean_level():
    unit = FakeUnit(tau_samples=5.0, noise=0.01, seed=4)
    trace = run(unit, unit, settings(method="relay", relay_amplitude=0.2, relay_hysteresis=0.05, relay_cycles=4))
    assert trace.settled and (unit.control, unit.u) == ("auto", 0.5)
    ys = np.array(trace.y[20:])
    # the oscillation's peak-to-peak: between the noisy range of y and a good part of it (a sinusoid fits a triangle)
    assert 0.6 * np.ptp(ys) < trace.dy < np.ptp(ys)


def test_a_relay_on_a_plant_of_negative_gain_mirrors_its_rule_and_completes_its_cycles():
    unit = FakeUnit(gain=-2.0, tau_samples=5.0, noise=0.005, seed=1)
    trace = run(unit, unit, settings(method="relay", relay_amplitude=0.2, relay_hysteresis=0.05, relay_cycles=3))
    u, y = np.array(trace.u[20:]), np.array(trace.y[20:])
    switches = np.flatnonzero(np.diff(u) != 0)
    assert len(switches) == 2 * 3 and trace.settled and (unit.control, unit.u) == ("auto", 0.5)
    # K < 0: u went low when y was far below the baseline, high when far above it (y[k], the last sample before the switch, made it)
    for k in switches:
        assert (y[k] - trace.y_base) * (u[k + 1] - u[k]) > 0


def test_a_relay_that_never_switches_ends_with_no_response_and_is_never_a_step():
    unit = FakeUnit(gain=2.0, noise=0.005)            # y moves by 0.4 at most: never past the hysteresis 0.5
    with pytest.raises(ExperimentError, match="expected y to oscillate under the relay, found 0 switch") as exc:
        run(unit, unit, settings(method="relay", relay_amplitude=0.2, relay_hysteresis=0.5, max_time_s=10.0))
    assert exc.value.reason == "no-response" and (unit.control, unit.u) == ("auto", 0.5)


def test_the_relay_rule_reads_the_sign_from_the_first_departure_and_mirrors_the_switching():
    r = Relay(0.0, 1.0, 0.1, ref=2.0, band=0.2)
    # inside the band: no sign yet; out below it: K < 0, so low at once; back up past ref + h: high
    assert [r.next_u(y) for y in (1.85, 1.75, 1.95, 2.15, 1.95)] == [1.0, -1.0, -1.0, 1.0, 1.0]
    assert (r.sign, r.switches, r.at) == (-1, 2, [1, 3])


def test_the_oscillation_is_the_peak_to_peak_of_the_fitted_sinusoid_at_the_relays_period():
    k = np.arange(200)
    rng = np.random.default_rng(0)
    clean = 3.0 + 0.4 * np.sin(2 * np.pi * k / 25.0 + 0.3)
    at = [5, 17, 30, 42, 55, 67, 80]                                                   # half-cycles of 12.5
    assert oscillation(clean, at) == pytest.approx(0.8, rel=1e-9)
    # on noise of 0.05 the peak-to-peak's standard error is 2 * 0.05 sqrt(2 / 195) = 0.01: within 4 of them
    assert oscillation(clean + rng.normal(0.0, 0.05, len(k)), at) == pytest.approx(0.8, abs=0.04)
    assert oscillation(clean, [5]) == 0.0


# --- the baseline at rest ---

def test_the_baseline_waits_until_y_is_at_rest_at_the_held_output_not_merely_drifting_slowly():
    # y starts 0.3 (30 noise sigmas) off the held output's level and settles with a 10-sample lag
    unit = FakeUnit(x0=2.0 * 0.5 + 0.3, noise=0.01, seed=2)
    trace = run(unit, unit, settings())
    # the equilibrium at the held output is gain * u_prior = 1.0: the baseline's mean is there, within 1 sigma
    assert abs(trace.y_base - 1.0) < 0.01 and trace.u_prior == 0.5


def test_in_auto_the_held_output_is_the_mean_of_the_loops_output_reached_bumplessly():
    unit = FakeUnit(auto_noise=0.1, seed=3)
    trace = run(unit, unit, settings())
    before = [s.u for s in unit.sent if s.sample < unit.log[0][0]]
    assert len(before) == 20 and trace.u_start == before[-1] and trace.u_prior == pytest.approx(np.mean(before))
    # manual first at the output in force (bumpless), then at the mean; the record is held at the mean
    assert [u for _, m, u in unit.log[:2]] == [before[-1], trace.u_prior]
    assert np.all(np.array(trace.u[:20]) == trace.u_prior) and (unit.control, unit.u) == ("auto", trace.u_prior)


def test_at_rest_needs_the_window_flat_and_its_mean_where_the_previous_windows_was():
    rng = np.random.default_rng(5)
    noise = rng.normal(0.0, 0.01, 600)
    assert at_rest(noise[:40], 20).ok                             # flat from the start: two windows of 20
    assert not at_rest(noise[:39], 20).ok                         # one window is not yet a comparison
    tail = 1.0 + 0.05 * np.exp(-np.arange(600) / 60.0) + noise    # 5 sigmas left, slow: each window hardly drifts
    assert not at_rest(tail[:120], 20).ok and not at_rest(tail[:300], 20).ok   # still 1 sigma on the way at 200
    assert at_rest(tail, 20).ok and at_rest(tail, 20).window == 200   # a third of the samples since the hold


# --- the ADC's range ---

def test_y_at_the_adcs_last_count_is_saturated_and_aborts_with_the_output_back():
    unit = FakeUnit(y_range=(-2.0, 4.0))
    with pytest.raises(ExperimentError, match=r"at the ADC's last count \(its range \[-2, 4\]\)") as exc:
        run(unit, unit, settings(step_size=1.8, y_range=(-2.0, 4.0)))     # y heads for 2 * 2.3 = 4.6
    assert exc.value.reason == "saturated" and max(exc.value.trace.y) == 4.0
    assert (unit.control, unit.u) == ("auto", 0.5)


def test_y_at_the_adcs_first_count_is_saturated_too():
    unit = FakeUnit(u0=-0.5, y_range=(-2.0, 4.0))
    with pytest.raises(ExperimentError, match="at the ADC's first count") as exc:
        run(unit, unit, settings(step_size=-1.0, y_range=(-2.0, 4.0)))
    assert exc.value.reason == "saturated" and unit.u == -0.5


# --- the default step's direction ---

def test_the_default_step_goes_up_from_the_middle_of_quantised_limits():
    lsb = 4.0 / 4095                                              # a 12-bit DAC over -2..2: u_max = 2 - 1 count
    limits = (-2.0, 2.0 - lsb)                                    # middle -0.0005, off the DAC's grid
    assert ex.default_step(0.0, limits, lsb) == pytest.approx(0.2 * (4.0 - lsb))
    assert ex.default_step(2 * lsb, limits, lsb) > 0             # a held mean a few counts above: still up
    assert ex.default_step(0.039, limits, lsb) > 0 and ex.default_step(0.041, limits, lsb) < 0   # 1 % of 4: 0.04
    unit = FakeUnit(u0=0.0)
    run(unit, unit, settings(step_size=None, u_limits=limits, u_resolution=lsb))
    assert [u for _, m, u in unit.log if m == "manual" and u != 0.0][0] > 0


def test_a_max_time_shorter_than_two_rest_windows_still_judges_the_baseline_on_two_windows():
    """--max-time of 15 samples: the rest rule compares two windows of 20, so the baseline runs 40 at least
    (it ended 'unsteady' with a drift and a shift of nan, from one window not full)."""
    unit = FakeUnit(u0=0.0)
    trace = run(unit, unit, settings(max_time_s=1.5))          # at rest from the start: no ExperimentError
    assert math.isfinite(trace.noise) and math.isfinite(trace.y_base) and trace.ended in ("settled", "max-time")


def _step_starts(trace) -> list:
    """The indices where u leaves u_prior (each step of the record)."""
    u = np.array(trace.u)
    return [int(i) + 1 for i in np.flatnonzero((u[1:] != trace.u_prior) & (u[:-1] == trace.u_prior))]


def test_the_step_and_step_back_repeat_while_enough_says_the_record_does_not_pin_the_model_yet():
    unit, seen = FakeUnit(noise=0.002), []

    def enough(trace):                          # pinned from the third step on
        seen.append((len(trace.samples), trace.steps, trace.u[-1]))
        return trace.steps >= 3
    trace = run(unit, unit, settings(step_back=True, max_steps=5), enough=enough)
    starts = _step_starts(trace)
    assert trace.steps == 3 and len(starts) == 3 and trace.settled and trace.ended == "settled"
    assert [s for _, s, _ in seen] == [1, 2, 3]                   # asked after each settled step back
    assert all(u == trace.u_prior for _, _, u in seen)            # back at the prior output each time
    assert seen[-1][0] == len(trace.samples)                      # the record ends where it was judged pinned
    assert [n for n, _, _ in seen] == sorted(n for n, _, _ in seen)
    u = np.array(trace.u)
    for a in starts:                                              # the same step each time, and y back each time
        assert u[a] == pytest.approx(0.75)
    y = np.array(trace.y)
    assert abs(y[-1] - 1.0) < 0.05 and abs(y[starts[1] - 1] - 1.0) < 0.05
    assert (unit.control, unit.u) == ("auto", 0.5)


def test_repeated_steps_stop_at_max_steps_when_never_pinned_and_without_a_judge_there_is_one():
    unit = FakeUnit()
    calls = []
    trace = run(unit, unit, settings(step_back=True, max_steps=2), enough=lambda t: calls.append(t.steps) or False)
    assert trace.steps == 2 and len(_step_starts(trace)) == 2 and calls == [1, 2]   # asked after the last too
    unit = FakeUnit()
    trace = run(unit, unit, settings(step_back=True, max_steps=4))
    assert trace.steps == 1 and len(_step_starts(trace)) == 1


def test_a_step_back_that_does_not_settle_ends_the_repeats_at_max_time():
    unit = FakeUnit(tau_samples=400.0)               # far slower than the max time allows
    calls = []
    trace = run(unit, unit, settings(step_back=True, max_steps=3, max_time_s=30.0, step_size=1.0),
                enough=lambda t: calls.append(t.steps) or False)
    assert trace.steps == 1 and not trace.settled and trace.ended == "max-time" and calls == []


def test_a_judge_that_fails_counts_as_not_pinned_and_y_leaving_its_limits_while_it_judges_still_aborts():
    unit = FakeUnit()
    trace = run(unit, unit, settings(step_back=True, max_steps=2), enough=lambda t: 1 / 0)
    assert trace.steps == 2 and (unit.control, unit.u) == ("auto", 0.5)
    import threading
    release = threading.Event()
    unit = FakeUnit(silent_after=None)

    def slow(trace):                             # y is pushed out of its limits while this one judges
        unit.x = 9.0
        release.wait(5.0)
        return True
    with pytest.raises(ExperimentError, match="left the y limits") as exc:
        run(unit, unit, settings(step_back=True, max_steps=2, y_limits=(-5.0, 5.0)), enough=slow)
    release.set()
    assert exc.value.reason == "y-limits" and (unit.control, unit.u) == ("auto", 0.5)


@pytest.mark.parametrize("u0, action, room, du", [(0.0, -1.0, (2.0, 4.0), -0.8),    # y up: u down (reverse)
                                                  (0.0, 1.0, (2.0, 4.0), 0.8),      # y up: u up (direct)
                                                  (0.0, 1.0, (4.0, 2.0), -0.8),     # y down
                                                  (-1.9, -1.0, (2.0, 4.0), 0.8),    # u has no room down: up
                                                  (1.5, 1.0, (1.0, 3.0), 0.5),      # up, to the limit
                                                  (1.5, None, (1.0, 3.0), -0.8)])   # no action: by u's room
def test_with_the_plants_action_the_default_step_moves_y_toward_its_larger_room(u0, action, room, du):
    assert ex.default_step(u0, (-2.0, 2.0), 0.0, action, room) == pytest.approx(du)


def test_a_step_experiment_with_the_action_and_the_adc_range_steps_where_y_has_room():
    unit = FakeUnit(gain=-2.0, u0=0.0)                    # y rests at 0; the ADC -1..3: up has the room
    run(unit, unit, settings(step_size=None, u_limits=(-1.0, 1.0), action=-1.0, y_range=(-1.0, 3.0)))
    steps = [u for _, mode, u in unit.log if mode == "manual" and u != 0.0]
    assert steps and steps[0] == pytest.approx(-0.4)      # u down: y up by 0.8
