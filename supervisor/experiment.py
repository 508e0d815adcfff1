"""The tuning experiment (issue 11, part 2): an open-loop step or a relay through the unit's manual mode.

:func:`run` drives one experiment with what it is handed: a ``link`` (the unit's mode pushes
and state, :class:`supervisor.experiment_io.ZenohModeLink`) and a ``source`` of closed samples
(:class:`supervisor.experiment_io.CanSource`: y and the u applied, per sample, from the CAN
traffic). Time is the unit's sample count times its period ``dt`` (so a simulated plant may
run faster than real time); only "no sample for ``sample_timeout_s``" is wall time, measured
by the source.

Sequence: the prior output ``u_prior`` is, for a unit in auto, the mean of its output over the
``baseline_samples`` samples before anything is pushed (the instant's output is the loop's answer
to the noise; the mean is the level around which y rests), for a unit in manual its output. Manual
first at the output in force (``u_start``: bumpless), at once moved to ``u_prior`` (then ``u_prior``
is that output as the unit applied it, on its DAC's grid), and held there
until y is at rest (:func:`at_rest`: over the window W of the last max(``baseline_samples``, a third
of the samples since the hold), the least-squares drift within ``REST_SE`` = 3 standard errors of a
drift on noise, sigma sqrt(12 / W), the window's mean within 3 standard errors, sigma sqrt(2 / W),
of the W samples' before it, each at least one ADC count, and the std within ``STEADY_SPREAD``
sigmas plus a count; the noise sigma from first differences, :func:`noise_sigma`; the record keeps
the window as its baseline), then

- **step**: manual at ``u_prior + step_size`` until y has settled or ``max_time_s``; with no
  ``step_size`` (``None``), :func:`default_step`: ``DEFAULT_STEP_FRACTION`` of the unit's output
  limits ``u_limits``; with the plant's ``action`` (the sign of its gain in the unit's running set)
  in the direction that moves y toward the side with the more room (to ``y_limits``, else the
  ADC's ends ``y_range``), unless u has less than half the step's room that way; without it toward
  the limit farther from ``u_prior`` (up at the middle within ``DEFAULT_STEP_MIDDLE`` of the span,
  at least one DAC count, ``u_resolution``); with
  ``step_back``, then manual at ``u_prior`` again until y has settled back (from the level it had
  reached) or another ``max_time_s``: a second step in the record, which identification fits with
  the first. Once settled (and back), the caller's ``enough`` judges the record (``supervisor tune``: is
  the identified step response's 1 sigma band within ``--step-sigma``?), in a worker thread while the
  samples go on being recorded and checked; while it says no, the step (and the step back) again,
  ``max_steps`` steps in all, each only after the last one settled (a record that did not settle ends
  there, as ``max-time``); a record judged enough ends where it was judged;
- **relay**: manual at ``u_prior +- relay_amplitude``, starting high; the plant's sign is read from
  y's first departure from the baseline by ``max(relay_hysteresis, SIGN_BAND sigma)`` (upward: K > 0),
  then, with e = sign (y - baseline), low once e > ``relay_hysteresis`` and high once
  e < -``relay_hysteresis`` (:class:`Relay`), for ``relay_cycles`` full cycles after the first switch,
  or ``max_time_s``. Its response is its oscillation (:func:`relay_check`): the peak-to-peak of the
  least-squares sinusoid at the relay's mean period (:func:`oscillation`), judged as a step's |dy| is;
  fewer than two switches is ``no-response`` (never a step record).

Settled (:func:`settled`): over the window W of the last ``SETTLE_FRACTION`` of the samples since
the step (at least ``MIN_WINDOW``, and no more than the samples before it), the least-squares drift
of y across the window is within ``SETTLE_BAND`` of the response |dy| (mean of the window minus the
baseline), or within 3 standard errors of a drift estimate on noise of the baseline's sigma
(sigma sqrt(12 / W)), whichever is larger; the response is significant (|dy| >= 10 sigma); and
the record since the step is at least ``SETTLE_T63`` times as long as y took to first reach 63 %
of dy (for a first-order lag with dead time, 4 (tau + T) leaves under 2 % of the way to go, so the
fit sees the final value rather than extrapolating to it).

Every ending puts the output back: manual at ``u_prior`` and, if the unit was in auto before,
auto (its velocity form continues from ``u_prior``). Bad experiments raise
:class:`ExperimentError` (``reason``): ``y-limits`` (y left ``y_limits``, checked every sample),
``saturated`` (y at the ADC's first or last count, ``y_range`` within half a count, checked every
sample: past it the measurement says nothing), ``no-response`` (|dy| < 3 sigma at the end: a dead
plant, or too small a step; a relay that switched fewer than twice), ``noise``
(3 sigma <= |dy| < 10 sigma: too noisy to identify), ``silent`` (no sample, or no ack, in time),
``refused`` (the unit refused a mode push), ``unsteady`` (y never comes to rest at the prior output).
An unstable plant ends at ``y_limits``, at the ADC's end (``saturated``) or unsettled at
``max_time_s``; identification then refuses a response that does not settle.
"""
from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .experiment_record import (HEADER, METHODS, ExperimentError, Sample, Settings, Trace, relay_check,
                                response_check)
from .experiment_rules import (DETECTABLE, MIN_WINDOW, SETTLE_BAND, SETTLE_FRACTION, SETTLE_T63, SIGN_BAND, SIGNIFICANT,
                               STEADY_SPREAD, Relay, at_rest, default_step, drift, noise_sigma, settled)

__all__ = ["METHODS", "ExperimentError", "Sample", "Settings", "Trace", "HEADER", "Relay", "run", "settled",
           "noise_sigma", "drift", "response_check", "relay_check", "at_rest", "DETECTABLE", "MIN_WINDOW", "SETTLE_BAND", "SETTLE_FRACTION",
           "SETTLE_T63", "SIGNIFICANT", "STEADY_SPREAD"]

class _Run:
    """One experiment in progress: the pushes, the record, the checks made on every sample."""

    def __init__(self, link, source, s: Settings):
        self.link, self.source, self.s = link, source, s
        self.trace = Trace(dt=s.dt)
        self.u_now, self.pushed_at, self.last = None, 0, -1
        self.renew_every = max(1, int(s.lease_s / s.dt) // 3)

    def next(self) -> Sample:
        smp = self.source.next(self.s.sample_timeout_s)
        if smp is None:
            raise ExperimentError(f"experiment: the unit stopped answering: no sample for {self.s.sample_timeout_s:g} s",
                                  "silent", self.trace)
        self.last = smp.sample
        return smp

    def push(self, mode: str, u=None) -> int:
        """A mode push; returns the sample it applied at (ExperimentError if refused or unanswered)."""
        try:
            ack = self.link.manual(u, self.s.lease_s) if mode == "manual" else self.link.auto()
        except OSError as exc:                  # supervisor.link.LinkError and Zenoh's own
            raise ExperimentError(f"experiment: the unit stopped answering: {exc}", "silent", self.trace) from None
        if not ack.get("ok"):
            raise ExperimentError(f"experiment: the unit refused {mode}: {ack.get('reason')} ({ack.get('message')})",
                                  "refused", self.trace)
        self.u_now, self.pushed_at = u, ack.get("sample") if ack.get("sample") is not None else self.last + 1
        return self.pushed_at

    def until(self, sample: int) -> None:
        """Skip the samples closed before ``sample`` (the push applies there)."""
        while self.last < sample - 1:
            self.next()

    def take_until(self, sample: int) -> None:
        """Record the samples closed before ``sample`` (still at the output before the push): no gap in the trace."""
        while self.last < sample - 1:
            self.take()

    def take(self) -> Sample:
        """The next sample, recorded and checked: a measurement, the y limits, the lease renewed."""
        smp = self.next()
        self.trace.samples.append(smp)
        if smp.y is None:
            raise ExperimentError(f"experiment: no valid measurement at sample {smp.sample} (the unit held its "
                                  "output): sensor or bus fault", "sensor", self.trace)
        lim, adc, half = self.s.y_limits, self.s.y_range, self.s.y_resolution / 2.0
        if lim is not None and not lim[0] <= smp.y <= lim[1]:
            raise ExperimentError(f"experiment: y = {smp.y:.6g} left the y limits [{lim[0]:g}, {lim[1]:g}] at "
                                  f"sample {smp.sample}: aborted, output back at {self.trace.u_prior:.6g}",
                                  "y-limits", self.trace)
        if adc is not None and not adc[0] + half < smp.y < adc[1] - half:
            raise ExperimentError(f"experiment: y = {smp.y:.6g} at the ADC's {'first' if smp.y <= adc[0] + half else 'last'} "
                                  f"count (its range [{adc[0]:g}, {adc[1]:g}]) at sample {smp.sample}: saturated, the "
                                  f"measurement says no more; aborted, output back at {self.trace.u_prior:.6g} "
                                  f"({self._saturation_hint()})", "saturated", self.trace)
        if self.u_now is not None and smp.sample - self.pushed_at >= self.renew_every:
            self.push("manual", self.u_now)         # renew the lease
        return smp

    def _saturation_hint(self) -> str:
        """What to change when y reached the ADC's end: nothing was excited yet, or the relay, or the step."""
        if self.u_now is None or self.u_now == self.trace.u_prior:
            return "before any excitation: y is not at rest inside the ADC's range at the prior output"
        if self.s.method == "relay":
            return "a smaller --relay-amplitude"
        return "a smaller --step-size, or one of the other sign"

    def prior(self, was_auto: bool) -> None:
        """``u_start`` (the output in force) and ``u_prior``: in auto, the mean of the output over the next
        ``baseline_samples`` (the loop's level, around which y rests; the instant's is noise-driven)."""
        t = self.trace
        us = [self.next() for _ in range(self.s.baseline_samples if was_auto else 1)]
        t.started, us = us[0].sample, [smp.u for smp in us]
        t.u_start = us[-1]
        t.u_prior = us[-1] if min(us) == max(us) else float(np.mean(us))

    def baseline(self) -> None:
        """Manual at the output in force (bumpless), then held at ``u_prior`` (from then on: as the unit
        applied it) until y is at rest (:func:`at_rest`); the record keeps the rest window as its baseline."""
        t, n = self.trace, self.s.baseline_samples
        at = self.push("manual", t.u_start)
        if t.u_prior != t.u_start:
            at = self.push("manual", t.u_prior)
        self.until(at)
        t.u_prior = self.take().u               # the output as applied (the mean on the DAC's grid)
        for _ in range(n + max(self.s.max_samples, n)):     # two windows at least: at_rest compares them
            self.take()
            rest = at_rest(t.y, n, self.s.y_resolution)
            if rest.ok:
                t.samples = t.samples[-rest.window:]
                t.y_base, t.noise = float(np.mean(t.y)), rest.sigma
                return
        raise ExperimentError(f"experiment: expected y to come to rest at the prior output, found a drift of "
                              f"{rest.drift:.4g} (at most {rest.bound:.3g}) and a shift of {rest.shift:.4g} over "
                              f"the last {rest.window} samples after {self.s.max_time_s:g} s", "unsteady", self.trace)

    def settle(self, u: float, y_from: float) -> bool:
        """Manual at ``u``, recorded until y has settled (from the level ``y_from``) or ``max_time_s``."""
        self.take_until(self.push("manual", u))
        start = len(self.trace.samples)
        while len(self.trace.samples) - start < self.s.max_samples:
            self.take()
            if settled(self.trace.y[start:], y_from, self.trace.noise):
                return True
        return False

    def _y_room(self) -> tuple | None:
        """How far y may go (down, up) from its baseline: to the y limits, else the ADC's ends; None if neither."""
        bounds = self.s.y_limits or self.s.y_range
        if bounds is None:
            return None
        return self.trace.y_base - bounds[0], bounds[1] - self.trace.y_base

    def step(self, enough=None) -> None:
        """The step (checked for a response), with ``step_back`` the step back to ``u_prior``; once settled,
        ``enough`` is asked (:meth:`judge`), and while it says no and fewer than ``max_steps`` were made, the same
        step (and step back) again."""
        t = self.trace
        du = self.s.step_size
        if du is None:
            du = default_step(t.u_prior, self.s.u_limits, self.s.u_resolution, self.s.action, self._y_room())
        t.settled, t.steps = self.settle(t.u_prior + du, t.y_base), 1
        response_check(t)
        while True:
            if self.s.step_back:                 # from the level response_check measured
                t.settled = self.settle(t.u_prior, t.y_base + t.dy) and t.settled
            if enough is None or not t.settled or self.judge(enough) or t.steps >= self.s.max_steps:
                return
            t.settled, t.steps = self.settle(t.u_prior + du, t.y_base), t.steps + 1

    def judge(self, enough) -> bool:
        """``enough`` on a copy of the record, in a worker thread, while the samples go on being recorded and
        checked (y limits, the lease renewed: a fit may take seconds); if it says the record pins the model,
        the record ends where it was judged (the samples since are y at rest at the last output)."""
        t = self.trace
        judged = dataclasses.replace(t, samples=list(t.samples))
        pool = ThreadPoolExecutor(1)
        try:
            verdict = pool.submit(enough, judged)
            for _ in range(self.s.max_samples):
                if verdict.done():
                    break
                self.take()             # an abort here restores at once: the fit is not waited for
            try:
                ok = bool(verdict.result())
            except Exception:           # noqa: BLE001 - a judge that fails has not judged: the step goes on
                ok = False
        finally:
            pool.shutdown(wait=False)
        if ok:
            del t.samples[len(judged.samples):]
        return ok

    def relay(self) -> None:
        """The relay until ``relay_cycles`` cycles or ``max_time_s``, then :func:`relay_check`."""
        t, s = self.trace, self.s
        relay = Relay(t.u_prior, s.relay_amplitude, s.relay_hysteresis, t.y_base, band=SIGN_BAND * t.noise)
        self.take_until(self.push("manual", relay.u))
        start = len(t.samples)
        while len(t.samples) - start < s.max_samples:
            u = relay.next_u(self.take().y)
            if relay.switches > 2 * s.relay_cycles:
                t.settled = True
                break
            if u != self.u_now:
                self.push("manual", u)
        relay_check(t, relay, start)

    def restore(self, was_auto: bool) -> str | None:
        """Manual at the prior output, then auto if the unit was in auto; None, or what failed."""
        try:
            self.push("manual", self.trace.u_prior)
            self.u_now = None
            if was_auto:
                self.push("auto")
        except ExperimentError as exc:
            return str(exc)
        return None


def run(link, source, s: Settings, *, back_to_auto: bool = True, enough=None) -> Trace:
    """Run the experiment ``s`` through ``link`` on the samples of ``source``; the unit ends at its prior output.

    ``link``: ``manual(u, lease_s)`` and ``auto()`` return the unit's ack (a dict, ``ok``),
    ``state()`` its state (``control``); ``source.next(timeout_s)`` the next :class:`Sample`
    or None. Raises :class:`ExperimentError` (see the module text), always after the restore.
    ``back_to_auto=False``: a successful experiment leaves the unit in manual at the prior output
    (``supervisor tune`` returns it to auto once the new gain set is in; ``trace.was_auto``).
    ``enough(trace) -> bool``: after each settled step (and step back), whether the record already pins the
    model (``supervisor tune``: the identified step response's sigma, :class:`supervisor.tuner.Pinned`), asked
    in a worker thread on a copy of the record; while it says no, the step (and the step back) repeat,
    ``max_steps`` in all (see the module text).
    """
    r = _Run(link, source, s)
    try:
        was_auto = (link.state() or {}).get("control", "auto") == "auto"
    except OSError as exc:
        raise ExperimentError(f"experiment: the unit stopped answering: {exc}", "silent") from None
    r.trace.was_auto = was_auto
    r.prior(was_auto)
    try:
        r.baseline()
        if s.method == "step":
            r.step(enough)              # checks the response itself, before any step back
        else:
            r.relay()                   # checks its oscillation
        r.trace.ended = "settled" if r.trace.settled else "max-time"
    except ExperimentError as exc:
        failed = r.restore(was_auto)
        if failed and exc.reason != "silent":
            raise ExperimentError(f"{exc}; and the output could not be put back ({failed})", exc.reason,
                                  r.trace) from None
        raise
    failed = r.restore(was_auto and back_to_auto)
    if failed:
        raise ExperimentError(f"experiment: done, but the output could not be put back ({failed})", "silent", r.trace)
    return r.trace
