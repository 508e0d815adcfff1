"""``supervisor tune``'s pipeline (issue 11): experiment -> identify -> design with the disk -> robust check
-> quantise and verify -> push -> closed-loop set-point step, measured against predicted.

:func:`tune` takes a ``link`` and a ``source`` (:mod:`supervisor.experiment_io`, or fakes) and
a :class:`TuneSpec`; the unit's own gain set says its converters, limits, node and sample period
(:func:`unit_base`), so the new set shares its converters. The experiment
(:func:`supervisor.experiment.run`) leaves the unit in manual at its prior output while the
model is identified (:func:`supervisor.identify.identify`) and the design is made and checked at
the corners of the identified box (:func:`supervisor.tuning.design_from_fit`); then the set is
pushed and the unit returned to auto (bumpless: from the prior output, with the new gains). Any
failure before the push returns the unit to auto with its old set and pushes nothing
(``--dry-run`` stops there too). The closed-loop check (:mod:`supervisor.closed_loop`) steps the
set-point by ``cl_step`` (default: the experiment's response), records ``cl_time_s`` (default: three
times the predicted settling time), reports the metrics of :func:`supervisor.simulate.phase_metrics`
(the keys of ``supervisor design``'s) on y smoothed against the measurement noise, and puts the
set-point back.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass

import numpy as np

from contract.scaling import Converter
from fieldbus.cliargs import finite_or_null

from . import experiment as ex
from .closed_loop import ClosedLoopError, cl_step_of, closed_loop
from .errors import SupervisorError
from .spec import DesignSpec


MAX_HANDOVER = 1000      #: samples at most that the hand-over waits for the observer


class TuneError(SupervisorError, RuntimeError):
    """A tuning step failed after the experiment (the unit back at its prior output); ``report`` so far.

    ``reason``: ``identify``, ``spec``, ``design`` or ``robust`` (the design was refused), ``trace`` (the
    ``--trace`` file could not be written), ``push`` (not answered or refused), ``auto`` (pushed, auto
    refused), ``closed-loop`` (the check could not run) or ``unit`` (its state does not say its set).
    """

    def __init__(self, message: str, report: dict | None = None, reason: str | None = None):
        super().__init__(message)
        self.report, self.reason = report or {}, reason


@dataclass(frozen=True)
class TuneSpec:
    """What ``supervisor tune`` was asked (engineering units, seconds)."""
    method: str = "step"
    step_size: float | None = 0.0      # None: the experiment's default step (experiment.default_step)
    step_back: bool | None = None      # record the step back to u_prior too; None: the method's default
    max_steps: int = 3                 # with the step back: steps at most, while the model is not pinned
    step_sigma_pct: float = 0.75       # pinned: the identified step response's 1 sigma at most this % of |gain|
    relay_amplitude: float = 0.0
    relay_hysteresis: float = 0.0
    y_limits: tuple | None = None
    max_time_s: float = 300.0
    settling_s: float | None = None
    overshoot_pct: float | None = None
    r: float | None = None
    alpha: float | None = None
    n_sigma: float = 2.0
    structure: str = "auto"
    q: float = 1.0
    h: float = 1.0
    dry_run: bool = False
    cl_step: float | None = None
    cl_time_s: float | None = None
    trace_path: str | None = None
    lease_s: float = 10.0
    timeout_s: float = 5.0


def unit_base(state: dict, spec: TuneSpec) -> tuple:
    """(DesignSpec base, ADC, DAC, sample period) of the unit's running gain set (its state query)."""
    doc = state.get("gainset") or {}
    try:
        io = doc["io"]
        adc, dac = Converter(**io["adc"]), Converter(**io["dac"])
        dt = float(doc["design"]["model"]["dt"])
        limits = (dac.to_value(io["u_min_counts"]), dac.to_value(io["u_max_counts"]))
        base = DesignSpec(q=spec.q, h=spec.h, adc_bits=adc.bits, y_range=(adc.lo, adc.hi), dac_bits=dac.bits,
                          u_range=(dac.lo, dac.hi), u_limits=limits, u_safe=dac.to_value(io["u_safe_counts"]),
                          node=int(state["node"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise TuneError(f"tune: the unit's gain set does not say its converters and period ({exc})",
                        reason="unit") from None
    return base, adc, dac, dt


def step_back_of(spec: TuneSpec) -> bool:
    """Whether the experiment records the step back: as asked, else for the step method (a second transition
    of the same plant: about a third of the identification misses on noisy data, ``docs/tuning.md``)."""
    return spec.method == "step" if spec.step_back is None else bool(spec.step_back)


def action_of_set(doc: dict) -> float | None:
    """The sign of the DC gain of the model a gain-set document was designed for (+1 direct, -1 reverse
    acting), or None when the document does not say (the default step then goes by u's room)."""
    from .models import dc_gain
    from .pipeline import model_from_dict
    try:
        g = dc_gain(model_from_dict(doc["design"]["model"]))
    except (KeyError, TypeError, ValueError, SupervisorError):
        return None
    return None if not (math.isfinite(g) and g) else math.copysign(1.0, g)


def settings(spec: TuneSpec, dt: float, adc: Converter, u_limits: tuple | None = None,
             dac: Converter | None = None, action: float | None = None) -> ex.Settings:
    """The experiment's settings: the spec's, with the unit's period, ADC (its resolution and range: y at
    its first or last count is ``saturated``) and DAC resolution (the default step's middle)."""
    return ex.Settings(dt=dt, method=spec.method, step_size=spec.step_size, relay_amplitude=spec.relay_amplitude,
                       relay_hysteresis=spec.relay_hysteresis, y_limits=spec.y_limits, max_time_s=spec.max_time_s,
                       u_limits=u_limits, step_back=step_back_of(spec),
                       max_steps=spec.max_steps if step_back_of(spec) else 1, lease_s=spec.lease_s, y_resolution=adc.lsb,
                       y_range=(adc.lo, adc.hi), u_resolution=dac.lsb if dac is not None else 0.0,
                       sample_timeout_s=spec.timeout_s, action=action)


def observer_samples(result, settle: float = 1e-3) -> int:
    """Samples for the new set's observer (3.4) to forget the estimate it starts from: its error e(l) =
    (I - F C) A e(l-1) shrinks by ``settle`` in ln(settle) / ln(rho) samples (rho: the observer poles'
    largest modulus, ``result.observer_poles``), plus the plant order n; n for a dead-beat observer."""
    n = len(result.observer_poles)
    rho = float(np.max(np.abs(result.observer_poles))) if n else 0.0
    if rho < 1e-9:
        return n
    return n + min(MAX_HANDOVER, math.ceil(math.log(settle) / math.log(min(rho, 1.0 - 1e-9))))


def hand_over(link, source, ack: dict, samples: int, u_prior: float, spec: TuneSpec) -> dict:
    """Keep the unit in manual at ``u_prior`` for ``samples`` samples after the new set applied (``ack``'s
    sample): the observer runs on y and u there (manual mode's tracking), so its estimate rests on the new
    model's own samples when auto comes. (The switch settles the estimate of another model's set at its
    rest, ``local_unit.loop.switch``; before that fix auto at once after the push kicked the output into a
    limit cycle.) Returns ``{at, samples}``."""
    at = int(ack.get("sample") or 0)
    try:
        link.manual(u_prior, spec.lease_s)          # the lease for the wait
    except OSError as exc:
        raise TuneError(f"tune: pushed, but the unit stopped answering: {exc}", reason="silent") from None
    source.flush()
    while True:
        smp = source.next(spec.timeout_s)
        if smp is None:
            raise TuneError(f"tune: pushed, but no sample for {spec.timeout_s:g} s before auto", reason="silent")
        if smp.sample >= at + samples:
            return {"at": at, "samples": samples}


class Pinned:
    """The experiment's ``enough``: the record pins the model once the identified unit-step response's 1 sigma
    (:func:`supervisor.identify_fit.step_sigma`, at its worst sample) is at most ``step_sigma_pct`` % of |gain|.

    Over seeded plants at the issue's hardest noise the step error stayed within 4 sigma of that band
    (``docs/tuning.md``, "Repeated steps"), so the default 0.75 % holds the 3 % bound. The last fit (or its
    error) is kept, so the tuner does not fit the same record twice (:meth:`fit`); a record that cannot be
    identified yet is not pinned.
    """

    def __init__(self, dt: float, structure: str, step_sigma_pct: float):
        self.dt, self.structure, self.limit = dt, structure, step_sigma_pct / 100.0
        self._n, self._fit = -1, None          # the record length last fitted, and its Identified or error

    def __call__(self, trace: ex.Trace) -> bool:
        try:
            return self.fit(trace).sigma["step"] <= self.limit
        except SupervisorError:
            return False

    def fit(self, trace: ex.Trace):
        """The :class:`~supervisor.identify.Identified` fit of the whole record, or its ``IdentifyError``
        raised; kept from the last call if no sample came since."""
        from .identify import identify
        if self._n != len(trace.samples):
            try:
                self._fit = identify(self.dt, trace.u, trace.y, structure=self.structure)
            except SupervisorError as exc:
                self._fit = exc
            self._n = len(trace.samples)
        if isinstance(self._fit, Exception):
            raise self._fit
        return self._fit


def write_trace(path, trace: ex.Trace, y0=None) -> None:
    """The experiment as the CSV ``bench --trace`` writes (plus ``t_s``), which ``supervisor identify`` reads."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(ex.HEADER)
        w.writerows(trace.rows(y0))


def _back(link, trace, report, message, reason, dry_run: bool = False):
    """Return the unit to auto (its old set) after a failure past the experiment, and raise; with ``dry_run``
    the experiment put it back already."""
    if trace.was_auto and not dry_run:
        try:
            link.auto()
        except OSError as exc:
            message += f"; and the unit could not be returned to auto ({exc})"
    raise TuneError(message, report, reason)


def _designed(report: dict, tuned) -> None:
    """The design, its robust check, version and prediction into ``report``."""
    report.update(design=tuned.design, robust=tuned.robust.to_dict(), version=tuned.result.gainset.version,
                  predicted=finite_or_null(dict(tuned.predicted)))


def tune(link, source, spec: TuneSpec, key: bytes | None = None) -> dict:
    """Run the whole tuning of the module text; returns the JSON-able report (:func:`tune_design`'s first item)."""
    return tune_design(link, source, spec, key)[0]


def tune_design(link, source, spec: TuneSpec, key: bytes | None = None) -> tuple:
    """Run the whole tuning of the module text; returns (the JSON-able report, the
    :class:`supervisor.tuning.Tuned` design that was pushed, or designed with ``dry_run``).

    Raises
    ------
    supervisor.experiment.ExperimentError
        The experiment failed (the unit back at its prior output, nothing pushed).
    TuneError
        Identification, design, robustness or the push failed (nothing pushed, unless the push
        itself was refused), or the closed-loop check could not run; ``report`` holds what was done.
    """
    from .tuning import design_from_fit, disk_from_spec, spec_misses
    state = link.state()
    base, adc, dac, dt = unit_base(state, spec)
    if spec.settling_s is not None and spec.overshoot_pct is not None:
        disk_from_spec(spec.settling_s, spec.overshoot_pct, dt)    # a spec this period cannot meet: before the experiment
    try:
        pinned = Pinned(dt, spec.structure, spec.step_sigma_pct)
        action = action_of_set(state.get("gainset") or {})
        trace = ex.run(link, source, settings(spec, dt, adc, base.u_limits, dac, action), back_to_auto=spec.dry_run,
                       enough=pinned)
    except ex.ExperimentError as exc:            # what was recorded up to the failure, to diagnose it
        if spec.trace_path and getattr(exc, "trace", None) is not None:
            try:
                write_trace(spec.trace_path, exc.trace, state.get("y0"))
            except OSError as wexc:
                exc.args = (f"{exc}; and the trace could not be written ({wexc})",)
        raise
    report = {"node": base.node, "experiment": {"method": spec.method, "samples": len(trace.samples),
                                                "ended": trace.ended, "u_prior": trace.u_prior,
                                                "step_back": step_back_of(spec), "steps": trace.steps,
                                                "noise_sigma": trace.noise},
              "pushed": False, "version": None, "measured": None}
    if spec.trace_path:
        try:
            write_trace(spec.trace_path, trace, state.get("y0"))
        except OSError as exc:                  # the unit is in manual (or back in auto with --dry-run)
            _back(link, trace, report, f"tune: --trace {spec.trace_path}: cannot be written ({exc})", "trace",
                  spec.dry_run)
    try:
        ident = pinned.fit(trace)
        report["identified"] = ident.to_dict()
        report["experiment"]["pinned"] = ident.sigma["step"] <= pinned.limit
        tuned = design_from_fit(ident, base, settling_s=spec.settling_s, overshoot_pct=spec.overshoot_pct, r=spec.r,
                                alpha=spec.alpha, n_sigma=spec.n_sigma, key=key, step=cl_step_of(spec, trace))
    except SupervisorError as exc:
        reason = getattr(exc, "reason", None) if "identified" in report else "identify"
        if getattr(exc, "tuned", None) is not None:         # refused as not robust, or missing the spec
            _designed(report, exc.tuned)
        _back(link, trace, report, str(exc), reason, spec.dry_run)
    _designed(report, tuned)
    if spec.dry_run:
        return report, tuned
    try:
        ack = link.push(tuned.result.doc)
    except OSError as exc:
        _back(link, trace, report, f"tune: the push was not answered: {exc}", "push")
    if not ack.get("ok"):
        _back(link, trace, report, f"tune: node {base.node} refused the tuned set: {ack.get('reason')} "
                                   f"({ack.get('message')})", "push")
    report["pushed"] = True
    if not trace.was_auto:
        report["note"] = "the unit was not in auto before: left in manual at its prior output, no closed-loop step"
        return report, tuned
    try:
        report["handover"] = hand_over(link, source, ack, observer_samples(tuned.result), trace.u_prior, spec)
    except TuneError as exc:                   # pushed: the report says so
        raise TuneError(str(exc), report, exc.reason) from None
    ack = link.auto()
    if not ack.get("ok"):
        raise TuneError(f"tune: pushed, but node {base.node} refused auto: {ack.get('reason')} ({ack.get('message')})",
                        report, "auto")
    source.flush()
    try:
        report["measured"] = closed_loop(link, source, spec, state, trace, tuned.predicted, dt, adc)
    except ClosedLoopError as exc:             # pushed: the report says so
        raise TuneError(str(exc), report, exc.reason) from None
    if spec.settling_s is not None and spec.overshoot_pct is not None:
        misses = spec_misses(report["measured"], spec.settling_s, spec.overshoot_pct)
        # a miss measured through more noise than the 2 % band allows says nothing: not met, not missed (None)
        met = True if not misses else (None if report["measured"].get("noise_limited") else False)
        report["spec_met"], report["spec_misses"] = met, misses
    return report, tuned
