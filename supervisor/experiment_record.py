"""The tuning experiment's settings, its record and the checks on a recorded response.

:mod:`supervisor.experiment` runs the experiment (and documents it); this module holds its plain
data: :class:`Settings` (checked at construction), :class:`Sample`, :class:`Trace` (with the CSV rows
``--trace`` writes, :data:`HEADER`), :class:`ExperimentError`, and the response checks
:func:`response_check` (a step) and :func:`relay_check` (a relay), which raise it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .errors import SupervisorError
from .experiment_rules import DETECTABLE, MIN_WINDOW, SIGNIFICANT, Relay, oscillation

__all__ = ["METHODS", "ExperimentError", "Sample", "Settings", "Trace", "HEADER", "response_check", "relay_check"]

METHODS = ("step", "relay")


class ExperimentError(SupervisorError, RuntimeError):
    """The experiment failed or was aborted (the unit back at its prior output); ``reason`` says why."""

    def __init__(self, message: str, reason: str = "aborted", trace=None):
        super().__init__(message)
        self.reason, self.trace = reason, trace


class Sample(NamedTuple):
    """One closed sample: its number, y (engineering units; None without a valid measurement), u applied."""
    sample: int
    y: float | None
    u: float


def _positive(name, v, integer=False):
    ok = not isinstance(v, bool) and isinstance(v, (int,) if integer else (int, float)) and math.isfinite(v) and v > 0
    if not ok:
        raise ValueError(f"experiment: {name}: expected {'an integer' if integer else 'a number'} > 0, found {v!r}")


@dataclass(frozen=True)
class Settings:
    """One experiment (engineering units; ``dt`` the unit's sample period, s)."""
    dt: float
    method: str = "step"
    step_size: float | None = 0.0      # None: default_step(u_prior, u_limits)
    relay_amplitude: float = 0.0
    relay_hysteresis: float = 0.0
    y_limits: tuple | None = None
    max_time_s: float = 300.0
    u_limits: tuple | None = None      # the unit's output limits (engineering units): the default step
    step_back: bool = False            # step: then back to u_prior, recorded until settled again
    max_steps: int = 1                 # step back: at most this many steps (each with its step back) while
                                       # run()'s ``enough`` says the record does not pin the model yet
    baseline_samples: int = 20
    relay_cycles: int = 4
    lease_s: float = 10.0
    y_resolution: float = 0.0          # the ADC's lsb: the least noise sigma assumed
    y_range: tuple | None = None       # the ADC's first and last count (engineering units): y there is saturated
    u_resolution: float = 0.0          # the DAC's lsb: the default step's tolerance at the middle of u_limits
    action: float | None = None        # the sign of the plant's gain as the unit's set models it: the default
                                       # step goes where y has the more room (None: by u's room)
    sample_timeout_s: float = 5.0

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"experiment: method: expected one of {', '.join(METHODS)}, found {self.method!r}")
        for name in ("dt", "max_time_s", "lease_s", "sample_timeout_s"):
            _positive(name, getattr(self, name))
        for name in ("baseline_samples", "relay_cycles", "max_steps"):
            _positive(name, getattr(self, name), integer=True)
        if self.step_back and self.method != "step":
            raise ValueError(f"experiment: step back: expected with the step method only, found {self.method!r}")
        if self.max_steps > 1 and not self.step_back:
            raise ValueError(f"experiment: max steps: expected 1 without the step back (each step after the first "
                             f"starts from the prior output), found {self.max_steps!r}")
        if self.method == "step" and self.step_size is None:
            if not (self.u_limits is not None and len(self.u_limits) == 2 and self.u_limits[0] < self.u_limits[1]):
                raise ValueError(f"experiment: step size: expected one, or the unit's output limits LO < HI for the "
                                 f"default, found {self.u_limits!r}")
        elif self.method == "step" and not (math.isfinite(self.step_size) and self.step_size != 0):
            raise ValueError(f"experiment: step size: expected a finite number other than 0, found {self.step_size!r}")
        if self.method == "relay":
            _positive("relay amplitude", self.relay_amplitude)
            if not (math.isfinite(self.relay_hysteresis) and self.relay_hysteresis >= 0):
                raise ValueError(f"experiment: relay hysteresis: expected a number >= 0, found {self.relay_hysteresis!r}")
        for name in ("y_limits", "y_range"):
            v = getattr(self, name)
            if v is not None and not (len(v) == 2 and v[0] < v[1]):
                raise ValueError(f"experiment: {name.replace('_', ' ')}: expected LO < HI, found {v!r}")

    @property
    def max_samples(self) -> int:
        return max(1, int(math.ceil(self.max_time_s / self.dt)))


@dataclass
class Trace:
    """What the experiment recorded: every sample from the baseline on, and how it ended."""
    dt: float
    samples: list = field(default_factory=list)     # [Sample]
    u_prior: float = 0.0            # the output held (the auto output's mean over the samples before)
    u_start: float = 0.0            # the output in force when the experiment began (manual there first: bumpless)
    started: int = 0                # the unit's sample at which the experiment began (its length: to the last)
    y_base: float = 0.0
    noise: float = 0.0
    settled: bool = False
    ended: str = ""
    was_auto: bool = True
    dy: float = 0.0                 # the response: y at the step's end (before any step back) less y_base;
                                    # a relay's: the oscillation's peak-to-peak
    steps: int = 0                  # steps made (each with its step back, if any)

    @property
    def u(self) -> list:
        return [s.u for s in self.samples]

    @property
    def y(self) -> list:
        return [s.y for s in self.samples]

    def rows(self, y0=None) -> list:
        """CSV rows as ``bench --trace`` writes them (``sample, y0, y, u, faults``) plus ``t_s``."""
        first = self.samples[0].sample if self.samples else 0
        bad = 0
        out = []
        for s in self.samples:
            bad += s.y is None
            out.append([s.sample, "" if y0 is None else y0, "" if s.y is None else s.y, s.u, bad,
                        round((s.sample - first) * self.dt, 9)])
        return out


HEADER = ["sample", "y0", "y", "u", "faults", "t_s"]


def _judge(trace: Trace, dy: float, what: str, flag: str) -> None:
    sigma = trace.noise
    if abs(dy) < DETECTABLE * sigma:
        raise ExperimentError(f"experiment: expected y to respond to the {what}, found a change of {dy:.4g} "
                              f"(noise sigma {sigma:.3g}) after {len(trace.samples) * trace.dt:g} s: a dead plant, "
                              f"or a {what} too small? ({flag})", "no-response", trace)
    if abs(dy) < SIGNIFICANT * sigma:
        raise ExperimentError(f"experiment: expected a response of at least {SIGNIFICANT:g} noise sigmas, found "
                              f"{abs(dy) / sigma:.1f} (change {dy:.4g}, sigma {sigma:.3g}): too noisy to identify; "
                              f"use a larger {flag}", "noise", trace)


def response_check(trace: Trace) -> None:
    """After a step: ``trace.dy`` measured; :class:`ExperimentError` for no response or one lost in the noise."""
    after = [s.y for s in trace.samples[-max(MIN_WINDOW, len(trace.samples) // 5):]]
    trace.dy = float(np.mean(after)) - trace.y_base
    _judge(trace, trace.dy, "step", "--step-size")


def relay_check(trace: Trace, relay: Relay, start: int) -> None:
    """After a relay (its samples from ``start`` on): ``trace.dy`` is the oscillation's peak-to-peak
    (:func:`oscillation`), judged as a step's response is; a relay that switched fewer than twice is
    ``no-response``."""
    if relay.switches < 2:
        ys = np.asarray(trace.y[start:], float) - trace.y_base
        raise ExperimentError(f"experiment: expected y to oscillate under the relay, found {relay.switches} "
                              f"switch(es) in {len(ys) * trace.dt:g} s (y within {np.min(ys):.4g}..{np.max(ys):.4g} "
                              f"of the baseline, band +-{relay.band:.3g}): a dead plant, or a relay too small? "
                              "(--relay-amplitude)", "no-response", trace)
    trace.dy = oscillation(trace.y[start:], relay.at)
    _judge(trace, trace.dy, "relay", "--relay-amplitude")
