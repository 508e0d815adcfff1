"""The local unit's control loop: velocity form of (2.14) with the observer (3.4), integers only.

Per sample l, with the ADC count ``adc`` of y(l) and the DAC count applied over the
last sample (``dac_prev``, relative to ``dac_zero``), all in the Q-formats of the gain set:

    x0(l)   = A xhat(l-1) + B u(l-1)                      prediction       (3.4)
    xhat(l) = x0(l) + F (y(l) - C x0(l))                  current estimate (3.4)
    du(l)   = K1 (y0 - y(l)) - sum_i K(i+1) (xhat_i(l) - xhat_i(l-1))      (2.12)
    u(l)    = sat(u(l-1) + du(l))                         velocity form    (2.13)

Q-formats: y, x0, xhat, y0 are ADC counts in Q sX (int32); u is DAC counts in Q sU
(int32); every sum of products is an int64 accumulator shifted once and saturated.
Storing the saturated u is the anti-windup: the integral never runs past the limits.

The instance struct (``LoopQ31``) holds coefficients and state as a C struct would;
``init`` / ``reset`` / ``step`` are the verbs (``arm_pid_init_q31`` shape): the caller owns
the struct and ``init(s, gs)`` fills it; ``hold``, ``coast``, ``switch`` and ``resume``
serve the unit's fault, gain-set and restart paths, ``track`` and ``limit`` its manual mode. No intermediate of any of them can
leave int64 for a gain set that :func:`contract.gainset.parse` accepts: the bounds are
derived operation by operation in :mod:`contract.bounds`.
"""
from __future__ import annotations

from array import array

from contract.gainset import N_MAX, GainSet
from contract.scaling import SETPOINT_SHIFT

from .fixed import align, clamp, mac, rshift_round, sat32


class LoopQ31:
    """Coefficients and state of one loop (int32 arrays sized for ``N_MAX``, like a C struct).

    ``Q s`` means the integer stands for ``value * 2**s``; ``Q0`` plain counts.
    """

    __slots__ = ("n", "A", "sA", "B", "sB", "C", "sC", "F", "sF", "K", "sK", "sX", "sU",
                 "adc_zero", "dac_zero", "u_min_q", "u_max_q", "u_safe",
                 "xhat", "x0", "u_q", "dac_prev", "y0_q", "version")

    def __init__(self):
        self.n = 0                                    # plant order 1..N_MAX (plain integer)
        self.A = array("i", [0] * (N_MAX * N_MAX))    # model A, row-major with row stride N_MAX, Q sA
        self.sA = 0                                   # binary point of A, 0..30
        self.B = array("i", [0] * N_MAX)              # model B, state counts per DAC count, Q sB
        self.sB = 0                                   # binary point of B, 0..30
        self.C = array("i", [0] * N_MAX)              # model C, ADC counts per state count, Q sC
        self.sC = 0                                   # binary point of C, 0..30
        self.F = array("i", [0] * N_MAX)              # observer gain f of (3.4), Q sF
        self.sF = 0                                   # binary point of F, 0..30
        self.K = array("i", [0] * (N_MAX + 1))        # K1 (DAC per ADC count), K2.. (per state count), Q sK
        self.sK = 0                                   # binary point of K, 0..30
        self.sX = 0                                   # Q-format of y, x0, xhat and y0 (ADC counts), 0..24
        self.sU = 0                                   # Q-format of u (DAC counts), 0..24
        self.adc_zero = 0                             # ADC count that stands for y = 0, Q0
        self.dac_zero = 0                             # DAC count that stands for u = 0, Q0
        self.u_min_q = 0                              # lower output limit, DAC counts from dac_zero, Q sU
        self.u_max_q = 0                              # upper output limit, DAC counts from dac_zero, Q sU
        self.u_safe = 0                               # safe output, absolute DAC counts, Q0
        self.xhat = array("i", [0] * N_MAX)           # estimate xhat(l-1), then xhat(l), of (3.4), Q sX
        self.x0 = array("i", [0] * N_MAX)             # scratch: the prediction x0(l) of (3.4), Q sX
        self.u_q = 0                                  # u(l-1) saturated, the anti-windup accumulator (2.13), Q sU
        self.dac_prev = 0                             # u(l-1) as DAC counts from dac_zero, Q0
        self.y0_q = 0                                 # set-point y0, ADC counts from adc_zero, Q sX
        self.version = 0                              # version of the loaded gain set (plain integer)


def _load_coefficients(s: LoopQ31, gs: GainSet) -> None:
    n = gs.n
    s.n = n
    for i in range(n):
        for j in range(n):
            s.A[i * N_MAX + j] = gs.A[i * n + j]
    for i in range(n):
        s.B[i], s.C[i], s.F[i] = gs.B[i], gs.C[i], gs.F[i]
    for i in range(n + 1):
        s.K[i] = gs.K[i]
    s.sA, s.sB, s.sC, s.sF, s.sK, s.sX, s.sU = gs.sA, gs.sB, gs.sC, gs.sF, gs.sK, gs.sX, gs.sU
    s.adc_zero, s.dac_zero = gs.adc_zero, gs.dac_zero
    s.u_min_q = (gs.u_min - gs.dac_zero) << gs.sU
    s.u_max_q = (gs.u_max - gs.dac_zero) << gs.sU
    s.u_safe = gs.u_safe
    s.version = gs.version


def init(s: LoopQ31, gs: GainSet, reset_state: bool = True) -> None:
    """Fill the caller's struct ``s`` with the gain set ``gs``, as ``arm_pid_init_q31(S, resetStateFlag)``.

    With ``reset_state`` the loop starts at rest (xhat = 0, u at the zero count); without it the
    state is left as it is (use :func:`switch` to change gains bumplessly while running).
    The set-point is not touched (:func:`load_setpoint`).
    """
    _load_coefficients(s, gs)
    if reset_state:
        reset(s)


def reset(s: LoopQ31, dac: int | None = None) -> None:
    """Zero the estimate; put the output at ``dac`` (absolute DAC counts, default the zero count)."""
    for i in range(N_MAX):
        s.xhat[i] = 0
    hold(s, s.dac_zero if dac is None else dac)


def hold(s: LoopQ31, dac: int) -> None:
    """Make ``dac`` (absolute counts) the current output; velocity form resumes from it (bumpless)."""
    s.u_q = _held_q(s, dac)
    s.dac_prev = rshift_round(s.u_q, s.sU)


def _held_q(s: LoopQ31, dac: int) -> int:
    """``dac`` (absolute counts) as the output state u in Q sU, clamped to the limits."""
    return clamp((dac - s.dac_zero) << s.sU, s.u_min_q, s.u_max_q)


def set_setpoint(s: LoopQ31, y0_q: int) -> None:
    """Set y0: ADC counts relative to ``adc_zero``, already in the loop's Q sX."""
    s.y0_q = sat32(y0_q)


def load_setpoint(s: LoopQ31, y0_q16: int) -> None:
    """Set y0 from the form set-points travel in: ADC counts from ``adc_zero``, Q ``SETPOINT_SHIFT``.

    ``contract.scaling.setpoint_q`` makes that integer at the edge (the one float step); this
    re-aligns it to the loop's Q sX, rounding half up.
    """
    set_setpoint(s, align(y0_q16, SETPOINT_SHIFT, s.sX))


def same_model(s: LoopQ31, gs: GainSet) -> bool:
    """Whether ``gs`` models the plant in the running set's states: the same order n, Q-formats of A, B, C
    and integers of A, B, C (its F, K, limits, set-point and sX may differ)."""
    n = gs.n
    if n != s.n or (gs.sA, gs.sB, gs.sC) != (s.sA, s.sB, s.sC):
        return False
    return (all(s.A[i * N_MAX + j] == gs.A[i * n + j] for i in range(n) for j in range(n))
            and all(s.B[i] == gs.B[i] and s.C[i] == gs.C[i] for i in range(n)))


def switch(s: LoopQ31, gs: GainSet) -> None:
    """Load a new gain set between two samples, bumplessly.

    The output u(l-1) is kept (re-expressed in the new Q-formats), so the next sample moves u
    only by the new gains' own increment. The estimate is kept too (re-expressed) when the new set
    models the plant in the same states (:func:`same_model`); otherwise the old estimate means
    nothing in the new model's states (another model's second lag would read as a dead-time
    register), and the estimate becomes the new observer's rest for the output held and the old
    estimate's output y = C xhat (:func:`_settle`, as :func:`resume` does for a measurement).
    """
    u_abs_q = s.u_q + (s.dac_zero << s.sU)
    old_sX, old_sU = s.sX, s.sU
    y0_abs = s.y0_q + (s.adc_zero << old_sX)
    same = same_model(s, gs)
    y_est = 0 if same else _output(s, s.xhat)                         # Q old sX, from adc_zero
    _load_coefficients(s, gs)
    u_rel = align(u_abs_q, old_sU, s.sU) - (s.dac_zero << s.sU)
    s.u_q = clamp(u_rel, s.u_min_q, s.u_max_q)
    s.dac_prev = rshift_round(s.u_q, s.sU)
    s.y0_q = sat32(align(y0_abs, old_sX, s.sX) - (s.adc_zero << s.sX))
    if same:
        for i in range(gs.n):
            s.xhat[i] = sat32(align(s.xhat[i], old_sX, s.sX))
    else:
        for i in range(N_MAX):
            s.xhat[i] = 0
        _settle(s, sat32(align(y_est, old_sX, s.sX)), SETTLE_PASSES * gs.n)   # refusal() keeps adc_zero


def predict(s: LoopQ31) -> None:
    """x0 = A xhat + B u(l-1), in Q sX (the prediction half of (3.4))."""
    n, sA, sX = s.n, s.sA, s.sX
    for i in range(n):
        acc = 0
        row = i * N_MAX
        for j in range(n):
            acc = mac(acc, s.A[row + j], s.xhat[j])                 # Q(sA + sX)
        acc = acc + align(s.B[i] * s.dac_prev, s.sB, sA + sX)      # Q(sA + sX)
        s.x0[i] = sat32(rshift_round(acc, sA))                     # Q sX


def coast(s: LoopQ31) -> None:
    """A sample with no valid measurement: run the model open loop, output held."""
    predict(s)
    for i in range(s.n):
        s.xhat[i] = s.x0[i]


def _output(s: LoopQ31, x) -> int:
    """C x in Q sX (``x`` in Q sX)."""
    acc = 0
    for j in range(s.n):
        acc = mac(acc, s.C[j], x[j])                                # Q(sC + sX)
    return rshift_round(acc, s.sC)


def _innovation(s: LoopQ31, yq: int) -> int:
    """Predict x0 (3.4) and return y - C x0 in Q sX (``yq``: y in Q sX)."""
    predict(s)
    return sat32(yq - _output(s, s.x0))                             # Q sX


def _corrected(s: LoopQ31, i: int, innov: int) -> int:
    """xhat_i(l) = x0_i + f_i (y - C x0) of (3.4), Q sX."""
    return sat32(s.x0[i] + rshift_round(s.F[i] * innov, s.sF))


def _measured(s: LoopQ31, adc: int) -> int:
    """The ADC count as y in Q sX, from ``adc_zero``."""
    return sat32((adc - s.adc_zero) << s.sX)


def step(s: LoopQ31, adc: int) -> int:
    """One sample: ADC count of y(l) in, DAC count of u(l) out (absolute counts)."""
    n, sX = s.n, s.sX
    yq = _measured(s, adc)                                          # Q sX
    innov = _innovation(s, yq)
    du = mac(0, s.K[0], sat32(s.y0_q - yq))                         # Q(sK + sX)
    for i in range(n):
        x_new = _corrected(s, i, innov)                             # Q sX
        du = mac(du, -s.K[i + 1], sat32(x_new - s.xhat[i]))
        s.xhat[i] = x_new
    s.u_q = clamp(s.u_q + rshift_round(du, s.sK + sX - s.sU), s.u_min_q, s.u_max_q)  # Q sU
    s.dac_prev = rshift_round(s.u_q, s.sU)
    return s.dac_prev + s.dac_zero


def limit(s: LoopQ31, dac: int) -> int:
    """``dac`` (absolute counts) clamped to the output limits: the count :func:`hold` would apply."""
    return rshift_round(_held_q(s, dac), s.sU) + s.dac_zero


def track(s: LoopQ31, adc: int, dac: int) -> int:
    """One manual sample: the observer (3.4) on y(l) and u(l-1), then u(l) = ``dac``, clamped.

    The estimate moves exactly as in :func:`step`, and the output becomes the velocity form's
    state u(l) (:func:`hold`), so the first :func:`step` after it moves u from ``dac`` only by
    its own increment du(l) of (2.12): the return to automatic is bumpless. Returns the DAC
    count applied (absolute).
    """
    innov = _innovation(s, _measured(s, adc))
    for i in range(s.n):
        s.xhat[i] = _corrected(s, i, innov)
    hold(s, dac)
    return s.dac_prev + s.dac_zero


RESUME_ITERATIONS = 4 * N_MAX     # observer passes of :func:`resume` (a dead-beat observer needs n)


def resume(s: LoopQ31, adc: int, dac: int) -> None:
    """Take over a running plant bumplessly: u(l-1) = ``dac``, and an estimate that fits it.

    ``dac`` (absolute counts) is what the plant is applying and ``adc`` the newest ADC
    count. After :func:`hold`, the observer (3.4) is run ``RESUME_ITERATIONS`` times on
    that one measurement with u held, from the current estimate: it converges to the
    estimate at which the observer stands still, xhat = x0 + f (y - C x0) with
    x0 = A xhat + B u (the plant's steady state for (u, y); exact after n passes for a
    dead-beat f, at the observer poles' rate otherwise). The next :func:`step` then moves
    u only by K1 (y0 - y) plus what the new measurement changes, instead of by the jump
    of the estimate from zero. The output u is not changed.
    """
    hold(s, dac)
    _settle(s, _measured(s, adc), RESUME_ITERATIONS)


SETTLE_PASSES = 4          #: :func:`switch` to another model: this many observer passes per state (4 n)


def _settle(s: LoopQ31, yq: int, passes: int) -> None:
    """``passes`` passes of the observer (3.4) on the one output ``yq`` (Q sX) with u(l-1) held, from the
    current estimate (:func:`resume`, :func:`switch`)."""
    for _ in range(passes):
        innov = _innovation(s, yq)
        for i in range(s.n):
            s.xhat[i] = _corrected(s, i, innov)
