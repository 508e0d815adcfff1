"""``supervisor demo --tune``: the tuning phase that runs before the demo's phases.

The demo's plant (the design model of the flags, the paper's (3.2) by default) is written to
``OUT/plant.toml``, which only the simulated plant reads. :func:`supervisor.tune_sim.sim_rig`
starts that plant and a unit with a factory set; :func:`supervisor.tune_sim.tune_on` runs the
step experiment, identifies a FOPDT/SOPDT, designs with the disk from ``--tune-settling`` and
``--tune-overshoot`` (``docs/tuning.md``), checks it at the corners of the identified box, pushes
it and measures a closed-loop step. The demo then runs its usual phases on the same plant file,
with the tuned set in place of the r = 1, alpha = 0 design until the disk design is pushed.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..models import Model, dc_gain, sopdt_model


@dataclasses.dataclass
class TunePhase:
    """What the tuning phase gives the demo: the tuner's report (plus ``plant`` and ``true``), the
    tuned design (:class:`supervisor.tuning.Tuned`) and the plant file."""
    report: dict
    tuned: object
    plant_path: str


def add_args(g) -> None:
    g.add_argument("--tune", action="store_true",
                   help="first tune a unit against the demo's plant (a file only the plant reads), then run the "
                        "phases with the tuned set in place of the r=1 alpha=0 design")
    g.add_argument("--tune-step", type=float, default=0.5, metavar="DU", help="--tune: step of u (default 0.5)")
    g.add_argument("--tune-settling", type=float, default=15.0, metavar="S",
                   help="--tune: settling time spec, s (default 15)")
    g.add_argument("--tune-overshoot", type=float, default=5.0, metavar="PCT",
                   help="--tune: overshoot spec, %% (default 5)")


def step_response(model: Model, n: int) -> np.ndarray:
    """y(0..n-1) of ``model`` (1.1) from rest under a unit step of u at sample 0."""
    x, B, ys = np.zeros(model.n), np.asarray(model.B, float).ravel(), np.empty(n)
    C = np.asarray(model.C, float).ravel()
    for k in range(n):
        ys[k] = C @ x
        x = model.A @ x + B
    return ys


def versus_true(identified: dict, plant: Model, n: int = 200) -> dict:
    """The identified model against the plant: DC gains, and the largest gap of their unit-step
    responses over ``n`` samples in % of the plant's final value (the issue's 3 % measure)."""
    m = identified["model"]
    ident = sopdt_model(m["gain"], m["delay"], m["T1"], m["T2"], m["dt"])
    true, fit = step_response(plant, n), step_response(ident, n)
    return {"gain": dc_gain(plant), "identified_gain": m["gain"],
            "step_gap_pct": float(100.0 * np.max(np.abs(fit - true)) / abs(true[-1]))}


def run_phase(args, spec) -> TunePhase:
    """Tune against ``spec``'s model as the plant (``args.out``/plant.toml); the tuner's exceptions propagate."""
    from ..tune_sim import sim_rig, tune_on, write_state_space_toml
    from ..tuner import TuneSpec
    plant = spec.model.load()
    path = os.path.join(args.out, "plant.toml")
    write_state_space_toml(path, plant)
    tspec = TuneSpec(step_size=args.tune_step, settling_s=args.tune_settling, overshoot_pct=args.tune_overshoot,
                     q=spec.q, h=spec.h)
    with sim_rig(path, spec, period_s=0.005) as r:
        report, tuned = tune_on(r, tspec)
    report = {**report, "plant": path, "true": versus_true(report["identified"], plant)}
    return TunePhase(report, tuned, path)


def lines(phase: TunePhase) -> list[str]:
    """What the demo prints about the tuning phase."""
    rep = phase.report
    m, t, d = rep["identified"]["model"], rep["true"], rep["design"]
    out = [f"tune: plant {rep['plant']} (the tuner is not told it); identified {m['kind']}: gain {m['gain']:.4g} "
           f"(true {t['gain']:.4g}), delay {m['delay']:.3g} s, T1 {m['T1']:.3g} s, T2 {m['T2']:.3g} s, fit "
           f"{rep['identified']['fit_pct']:.1f} %; step responses within {t['step_gap_pct']:.2f} % of the true one",
           f"tune: design r = {d['r']:.4g}, alpha = {d['alpha']:.4g}; robust at the corners: "
           f"{'yes' if rep['robust']['ok'] else 'no'}; pushed version {rep['version']}"]
    for what in ("predicted", "measured"):
        v = rep.get(what) or {}
        out.append(f"tune: {what:9} overshoot {_num(v.get('overshoot_pct'))} %, settling "
                   f"{_num(v.get('settling_time_s'))} s, rise {_num(v.get('rise_time_s'))} s")
    out.append("tune: the phases below run on the same plant file, with the tuned set until the disk design's push")
    return out


def _num(v) -> str:
    return "-" if v is None else f"{v:.3g}"
