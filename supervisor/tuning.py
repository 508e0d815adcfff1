"""Design from an identified model: the disk from a (settling, overshoot) spec, then a robust check.

:func:`disk_from_spec` maps a settling time S (2 % band) and an overshoot P to the disk
|z - alpha| < r of (2.6); :func:`design_from_fit` designs, quantises and verifies with
:func:`supervisor.pipeline.build` on the identified FOPDT/SOPDT model (3.1), then checks the fixed
design at the corners of the +-n_sigma box of the identified parameters
(:mod:`supervisor.tuning_robust`). The rule and its derivation: ``docs/tuning.md``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from contract.errors import ContractError

from .errors import SupervisorError
from .pipeline import FIDELITY_STEPS, Result, build, step_for
from .simulate import metrics, simulate
from .spec import DesignSpec, ModelSpec
from .tuning_robust import Robust, robust_check

__all__ = ["TuningError", "Tuned", "Robust", "disk_from_spec", "damping_from_overshoot", "design_from_fit",
           "predict", "spec_misses", "SETTLE_C", "SETTLE_MIN_SAMPLES", "SPEC_OVERSHOOT_PCT", "SPEC_SETTLING"]

#: |z| <= exp(-SETTLE_C dt / S) at the disk's right edge: 4 (= ln 50, rounded) settles one pole within
#: 2 % in S; 5.5 is calibrated for the n + 1 poles the design clusters in the disk (``docs/tuning.md``).
SETTLE_C = 5.5
SETTLE_MIN_SAMPLES = 2      #: a settling time shorter than this many periods is refused
SPEC_OVERSHOOT_PCT = 1.0    #: a design meets (S, P) if its overshoot is at most P + this many points
SPEC_SETTLING = 1.2         #: and its 2 % settling time at most this times S (issue 11's acceptance)
PREDICT_SPANS = 3.0         #: the prediction runs this many settling times (at least FIDELITY_STEPS samples)
_BISECT = 60                #: bisection steps of the largest disk (r to 2^-60 of the unit circle)
_RIM_POINTS = 2881          #: points of the disk's upper rim checked against the damping spiral


class TuningError(SupervisorError, ValueError):
    """A design from an identified model is refused; ``reason`` is spec, design or robust.

    ``robust`` (a :class:`Robust`) and ``tuned`` (the :class:`Tuned` that failed the check) are
    set when ``reason == "robust"``, and when the prediction misses the spec (``"spec"``), so a
    caller can still report the worst corner and the predicted metrics.
    """

    def __init__(self, message: str, reason: str = "spec", robust=None, tuned=None):
        super().__init__(message)
        self.reason, self.robust, self.tuned = reason, robust, tuned


@dataclass(frozen=True)
class Tuned:
    """A design from an identified model.

    Attributes
    ----------
    spec : DesignSpec
        The spec built: ``base`` with the identified model (``kind = "sopdt"``) and the disk.
    result : supervisor.pipeline.Result
        The verified, sealed integer gain set and everything :func:`~supervisor.pipeline.build` made.
    robust : Robust
        The check at the corners of the +-n_sigma box.
    predicted : dict
        The nominal design's step metrics, the keys of ``supervisor design --json``'s ``metrics``.
    design : dict
        ``K`` (K1 first), ``r``, ``alpha``, ``poles`` ([re, im] pairs), JSON-able.
    """

    spec: DesignSpec
    result: Result
    robust: Robust
    predicted: dict
    design: dict


def _finite(value, name: str, lo: float, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not (lo < value < hi):
        bound = f"{lo:g} < {name} < {hi:g}" if math.isfinite(hi) else f"{name} > {lo:g}"
        raise TuningError(f"tune: {name}: expected a finite number, {bound}, found {value!r}")
    return float(value)


def damping_from_overshoot(overshoot_pct: float) -> float:
    """zeta of the second-order pair with overshoot P: zeta = -ln(P/100) / sqrt(pi^2 + ln^2(P/100))."""
    lnp = math.log(_finite(overshoot_pct, "overshoot_pct", 0.0, 100.0) / 100.0)
    return -lnp / math.sqrt(math.pi ** 2 + lnp ** 2)


def _inside(r: float, alpha: float, rho: float, slope: float) -> bool:
    """True if the disk |z - alpha| <= r lies in |z| <= rho and in the damping spiral |z| <= e^(-slope |arg z|)."""
    z = alpha + r * np.exp(1j * np.linspace(0.0, math.pi, _RIM_POINTS))    # the real axis is a symmetry
    bound = np.minimum(rho, np.exp(-slope * np.abs(np.angle(z))))
    return bool(np.all(np.abs(z) <= bound * (1.0 + 1e-12)))


def disk_from_spec(settling_s: float, overshoot_pct: float, period_s: float) -> tuple[float, float]:
    """The disk (r, alpha) of (2.6) for a 2 % settling time S and an overshoot P.

    The dominant pair of a second-order response with damping zeta and decay sigma = zeta w_n
    has overshoot P = 100 exp(-pi zeta / sqrt(1 - zeta^2)), so zeta follows from P
    (:func:`damping_from_overshoot`), and settles within 2 % in about 4 / sigma. Sampled every T,
    a pole s maps to z = e^(s T):

    * settling: |z| <= rho = exp(-SETTLE_C T / S) (SETTLE_C = 5.5 rather than 4: the design puts
      all n + 1 poles in the disk, not a lone pair; calibrated in ``tests/test_tuning.py``);
    * damping: zeta' >= zeta  <=>  |z| <= exp(-|arg z| zeta / sqrt(1 - zeta^2)) (a log spiral).

    The disk is the largest one centred on the real axis whose rightmost point is rho
    (alpha + r = rho) and that lies inside both regions: r by bisection on the rim.

    Parameters
    ----------
    settling_s : float
        S in seconds, at least ``SETTLE_MIN_SAMPLES`` periods.
    overshoot_pct : float
        P in percent, 0 < P < 100.
    period_s : float
        The sample period T, seconds.

    Returns
    -------
    (r, alpha) : (float, float)
        With r > 0 and |alpha| + r <= 1.

    Raises
    ------
    TuningError
        A value that is not finite or out of range (one line naming it).
    """
    period = _finite(period_s, "period_s", 0.0)
    settling = _finite(settling_s, "settling_s", 0.0)
    if settling < SETTLE_MIN_SAMPLES * period:
        raise TuningError(f"tune: settling_s: expected at least {SETTLE_MIN_SAMPLES} sample periods "
                          f"({SETTLE_MIN_SAMPLES * period:g} s), found {settling:g} s")
    zeta = damping_from_overshoot(overshoot_pct)
    rho, slope = math.exp(-SETTLE_C * period / settling), zeta / math.sqrt(1.0 - zeta * zeta)
    lo, hi = 0.0, 0.5 * (1.0 + rho)             # |alpha| + r = 2 r - rho <= 1 when alpha < 0
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _inside(mid, rho - mid, rho, slope) else (lo, mid)
    return lo, rho - lo


def _pairs(settling_s, overshoot_pct, r, alpha, base: DesignSpec, period: float) -> tuple[float, float]:
    """The disk: from (settling, overshoot), or (r, alpha), or the base spec's; one of the pairs at most."""
    spec_pair, disk_pair = (settling_s, overshoot_pct), (r, alpha)
    for names, pair in ((("settling_s", "overshoot_pct"), spec_pair), (("r", "alpha"), disk_pair)):
        if (pair[0] is None) != (pair[1] is None):
            given, missing = (names[0], names[1]) if pair[1] is None else (names[1], names[0])
            raise TuningError(f"tune: expected {names[0]} and {names[1]} together, found {given} without {missing}")
    if None not in spec_pair and None not in disk_pair:
        raise TuningError("tune: expected either (settling_s, overshoot_pct) or (r, alpha), found both")
    if None not in spec_pair:
        return disk_from_spec(settling_s, overshoot_pct, period)
    if None not in disk_pair:
        return r, alpha                          # DesignSpec checks them (a one-line ModelError)
    return base.r, base.alpha


def _model_spec(identified) -> ModelSpec:
    try:
        return ModelSpec(kind="sopdt", gain=identified.gain, delay_s=identified.delay, T1_s=identified.T1,
                         T2_s=identified.T2, dt_s=identified.dt)
    except (AttributeError, SupervisorError) as exc:
        raise TuningError(f"tune: identified: expected numbers gain, delay, T1, T2, dt (an Identified), "
                          f"found {exc}") from None


def predict(result: Result, settling_s=None, step=None, converters: bool = True) -> dict:
    """The nominal design's set-point step through the unit's converters and limits: the metrics of
    ``supervisor design --json`` over ``PREDICT_SPANS`` settling times (``settling_s``, else the disk's:
    ln 0.02 / ln(alpha + r) periods), at least ``FIDELITY_STEPS`` samples. ``step``: the set-point step
    (default the design check's), e.g. the one the closed-loop check will make. ``converters=False``:
    the same step without the ADC's and DAC's quantisation (the limits stay)."""
    d, dt = result.design, result.model.dt_s
    rho = d.alpha + d.r
    settle = settling_s or (math.log(0.02) / math.log(rho) * dt if 0.0 < rho < 1.0 else 0.0)
    steps = max(FIDELITY_STEPS, math.ceil(PREDICT_SPANS * settle / dt))
    io = {"adc": result.adc, "dac": result.dac} if converters else {}
    run = simulate(result.model, d.K, result.f, steps, setpoint=step or step_for(result.adc), u_min=result.u_min,
                   u_max=result.u_max, plant_model=result.model, **io)
    m = metrics(run, d.q, d.h, dt)
    return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in m.items()}


def spec_misses(m: dict, settling_s: float, overshoot_pct: float) -> list[str]:
    """What of the spec (S, P) the metrics ``m`` miss: overshoot above P + SPEC_OVERSHOOT_PCT, or a 2 %
    settling time above SPEC_SETTLING S; a metric that is None or not finite (never settled) misses."""
    out = []
    for key, limit, unit in (("overshoot_pct", overshoot_pct + SPEC_OVERSHOOT_PCT, " %"),
                             ("settling_time_s", SPEC_SETTLING * settling_s, " s")):
        v = m.get(key)
        if v is None or not v <= limit:
            shown = "none within the run" if v is None or v == math.inf else f"{v:.4g}{unit}"
            out.append(f"{key.split('_')[0]} {shown} (at most {limit:g}{unit})")
    return out


def _hint(tuned: Tuned, settling_s: float, step) -> str:
    """What to ask for instead. A settling time missed through the converters but met without them is their
    ripple left outside the 2 % band by a slow spec's small integral gain: a faster one; else a longer one;
    an overshoot missed alone: a larger one."""
    m = tuned.predicted
    settle = m.get("settling_time_s")
    if settle is not None and settle <= SPEC_SETTLING * settling_s:
        return "ask for a larger --overshoot"
    ideal = predict(tuned.result, settling_s, step, converters=False)["settling_time_s"]
    if ideal <= SPEC_SETTLING * settling_s:
        return ("ask for a faster --settling (this slow design's small integral gain leaves the converters' ripple "
                "outside the 2 % band; without them it settles in time) or a larger --overshoot")
    return "ask for a longer --settling or a larger --overshoot"


def design_from_fit(identified, base: DesignSpec, *, settling_s=None, overshoot_pct=None, r=None, alpha=None,
                    n_sigma: float = 2.0, key: bytes | None = None, step=None) -> Tuned:
    """Design for an identified model (3.1) and check the design at the corners of its uncertainty.

    Parameters
    ----------
    identified : supervisor.identify.Identified
        kind, gain, delay, T1, T2, dt and ``sigma`` (1 sigma of gain, delay, T1, T2).
    base : DesignSpec
        Weights, observer, converters, limits, node, version; its model and (unless no disk is
        given) its r, alpha are replaced.
    settling_s, overshoot_pct : float, optional
        The spec; the disk is :func:`disk_from_spec` (S, P, identified.dt).
    r, alpha : float, optional
        The disk directly. Neither pair: ``base.r``, ``base.alpha``.
    n_sigma : float
        Half-width of the box in sigmas (default 2).
    key : bytes, optional
        The HMAC key that signs the gain set.
    step : float, optional
        The set-point step of the prediction (:func:`predict`).

    Returns
    -------
    Tuned

    Raises
    ------
    TuningError
        ``reason="spec"``: both pairs, half a pair, or a value out of range; ``"design"``: the
        model cannot be designed for, quantised or verified (the pipeline's message); ``"robust"``:
        a corner has a closed-loop pole on or outside the unit circle (``robust``, ``tuned`` set);
        ``"spec"`` too when the nominal design's predicted step (:func:`predict`, through the unit's
        converters) misses (S, P) by :func:`spec_misses` (``tuned`` set): nothing worth pushing.
    """
    if isinstance(n_sigma, bool) or not isinstance(n_sigma, (int, float)) or not 0 <= n_sigma < math.inf:
        raise TuningError(f"tune: n_sigma: expected a finite number >= 0, found {n_sigma!r}")
    model = _model_spec(identified)
    disk = _pairs(settling_s, overshoot_pct, r, alpha, base, model.dt_s)
    try:
        spec = dataclasses.replace(base, model=model, r=disk[0], alpha=disk[1])
        result = build(spec, key=key)
    except (SupervisorError, ContractError) as exc:
        raise TuningError(f"tune: cannot design for the identified {getattr(identified, 'kind', 'model')}: {exc}",
                          "design") from exc
    robust = robust_check(result, identified, n_sigma)
    d = result.design
    tuned = Tuned(spec=spec, result=result, robust=robust, predicted=predict(result, settling_s, step),
                  design={"K": d.K.tolist(), "r": d.r, "alpha": d.alpha,
                          "poles": [[float(p.real), float(p.imag)] for p in d.poles]})
    if not robust.ok:
        c = robust.worst_corner
        raise TuningError(f"tune: not robust: at the {n_sigma:g} sigma corner gain {c['gain']:.4g}, delay "
                          f"{c['delay']:.4g} s, T1 {c['T1']:.4g} s, T2 {c['T2']:.4g} s a closed-loop pole has "
                          f"|z| = {1.0 - robust.worst_margin:.4g} >= 1", "robust", robust=robust, tuned=tuned)
    misses = spec_misses(tuned.predicted, settling_s, overshoot_pct) if settling_s and overshoot_pct else []
    if misses:
        raise TuningError(f"tune: the design for the identified model misses the spec through the unit's "
                          f"converters: predicted {', '.join(misses)}; {_hint(tuned, settling_s, step)}",
                          "spec", robust=robust, tuned=tuned)
    return tuned
