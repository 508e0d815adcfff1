"""One design from a :class:`~supervisor.spec.DesignSpec` to a verified, sealed integer gain set.

model -> (2.2)/(2.6)/(2.10) design -> observer (3.4) -> float simulation ->
quantisation -> verification of the quantised design (poles still in the disk,
integer loop within one DAC count of the float loop) -> gain-set document.
A design that fails a check is refused with the reason (:class:`QuantisationError`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from contract import gainset
from contract.errors import GainSetError
from contract.scaling import Converter

from .design import Design, closed_loop_poles, design, poles_in_disk
from .diagnose import divergence_causes, response_warnings, rounding_gain
from .augment import augment
from .errors import ModelError, QuantisationError
from .intsim import simulate_integer
from .models import Model, dc_gain, is_paper_model, paper_model, sopdt_model
from .observer import observer_gain, observer_poles, paper_observer_gain
from .quantise import dequantised_K, precision_problems, quantise
from .simulate import metrics, simulate
from .spec import DesignSpec

FIDELITY_STEPS = 60
FIDELITY_COUNTS = 1


def model_from_dict(d: dict, name: str = "model") -> Model:
    """A Model from a gain set's ``design.model`` record (keys A, B, C, dt)."""
    try:
        return Model(np.array(d["A"], float), np.array(d["B"], float).reshape(-1, 1),
                     np.array(d["C"], float).reshape(1, -1), float(d["dt"]), name=name)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"gain set design.model: expected A, B, C, dt, found {exc}") from None


def observer_for(model: Model, method: str, damping: float = 0.632) -> tuple[np.ndarray, str]:
    """The observer gain f and a label; 'paper' means f = [1, s, s^2] on the paper's model.

    f = [1, s, s^2] of (3.4) is picked only for the paper's model (3.2) itself
    (:func:`~supervisor.models.is_paper_model`: not by name alone). Any other model
    asked for 'paper' gets the dead-beat gain of :func:`~supervisor.observer.observer_gain`.
    """
    if method == "paper":
        if is_paper_model(model):
            return paper_observer_gain(damping), f"paper f = [1, s, s^2], s = {damping:g}"
        method = "deadbeat"
    return observer_gain(model.A, model.C, method=method), method


def zoh_comparison() -> str:
    """Both models of the paper's plant side by side: (3.2) as printed and the exact ZOH of (3.1)."""
    p, z = paper_model(), sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    fmt = lambda m: ", ".join(f"{v.real:.4f}" for v in sorted(np.linalg.eigvals(m.A), key=lambda v: -v.real))
    return (f"(3.2) as printed has eigenvalues {fmt(p)} and DC gain {dc_gain(p):.4f}; the exact ZOH model of "
            f"(3.1) (K=1, tau=0.3, T1=1.5, T2=1.2, dt=1; --model sopdt) has {fmt(z)} and DC gain {dc_gain(z):.4f}")


def step_for(adc: Converter) -> float:
    """The set-point step of the design check: 1, or half the ADC's top when that is below 1.5."""
    return 1.0 if adc.hi > 1.5 else 0.5 * adc.hi


@dataclass
class Result:
    """Everything :func:`build` made from one :class:`~supervisor.spec.DesignSpec`.

    ``model`` is the model designed for and ``plant`` the one simulated (the same model
    here; a gain set records both, ``design.model`` and ``design.plant_model``).
    """

    spec: DesignSpec
    model: Model
    plant: Model
    design: Design
    f: np.ndarray
    observer: str
    observer_poles: np.ndarray
    adc: Converter
    dac: Converter
    u_min: float
    u_max: float
    doc: dict
    gainset: gainset.GainSet
    float_run: dict
    int_run: dict
    max_du_counts: int
    quantised_poles: np.ndarray
    notes: list = field(default_factory=list)

    def report(self) -> dict:
        """The JSON object of ``supervisor design --json`` (keys are a contract)."""
        m = metrics(self.float_run, self.design.q, self.design.h, self.model.dt_s)
        return {
            "model": {**self.model.as_dict(), "name": self.model.name, "note": self.model.note},
            "K": self.design.K.tolist(),
            "poles": [[float(p.real), float(p.imag)] for p in self.design.poles],
            "in_disk": [bool(b) for b in self.design.in_disk],
            "disk": {"r": self.design.r, "alpha": self.design.alpha},
            "observer": self.observer,
            "f": self.f.tolist(),
            "observer_poles": [[float(p.real), float(p.imag)] for p in self.observer_poles],
            "metrics": {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in m.items()},
            "solver": self.design.solver,
            "solver_requested": self.design.solver_requested,
            "iterations": self.design.iterations,
            "notes": list(self.design.notes) + list(self.notes),
            "quantised": {"poles": [[float(p.real), float(p.imag)] for p in self.quantised_poles],
                          "max_du_counts": int(self.max_du_counts), "version": self.gainset.version,
                          "q_format": self.doc["q_format"], "checksum": self.doc["checksum"]},
        }


def design_record(d: Design, model: Model, plant: Model, f, observer: str, obs_poles) -> dict:
    """The ``design`` section of a gain set: inputs and outcome, for traceability."""
    return {"model": {**model.as_dict(), "name": model.name}, "plant_model": {**plant.as_dict(), "name": plant.name},
            "q": d.q, "h": d.h, "r": d.r, "alpha": d.alpha, "solver": d.solver, "iterations": d.iterations,
            "K": d.K.tolist(), "poles": [[float(p.real), float(p.imag)] for p in d.poles],
            "observer": observer, "f": np.asarray(f).tolist(),
            "observer_poles": [[float(p.real), float(p.imag)] for p in obs_poles], "notes": list(d.notes)}


def verify(gs: gainset.GainSet, model: Model, plant: Model, K, f, r: float, alpha: float,
           adc: Converter, dac: Converter, u_min: float, u_max: float, steps: int = FIDELITY_STEPS):
    """Check a quantised set; returns (problems, quantised poles, float run, int run, max |du| counts).

    Problems: a quantised pole outside the disk; a coefficient set held worse than
    ``quantise.PRECISION`` (:func:`~supervisor.quantise.precision_problems`); an integer
    loop more than FIDELITY_COUNTS from the float loop, with its cause
    (:func:`~supervisor.diagnose.divergence_causes`: saturation, amplified rounding, overshoot).
    """
    problems = []
    Abar, Bbar = augment(model.A, model.B, model.C)
    qpoles = closed_loop_poles(Abar, Bbar, dequantised_K(gs))
    inside = poles_in_disk(qpoles, r, alpha)
    if not inside.all():
        worst = qpoles[np.argmax(np.abs(qpoles - alpha))]
        problems.append(f"quantised gains put pole {worst:.4g} outside the disk |z - {alpha:g}| < {r:g}")
    problems += precision_problems(gs, model.A, model.B, model.C, K, f)
    y0 = step_for(adc)
    fl = simulate(model, K, f, steps, setpoint=y0, u_min=u_min, u_max=u_max, adc=adc, dac=dac, plant_model=plant)
    it = simulate_integer(gs, plant.A, plant.B, plant.C, adc, dac, steps, setpoint=y0)
    du = int(np.max(np.abs(np.array([dac.to_counts(u) for u in fl["u"]]) - it["dac"])))
    if du > FIDELITY_COUNTS:
        gain = rounding_gain(model, plant, K, f, adc.lsb, dac.lsb, steps)
        problems.append(f"integer loop differs from the float loop by {du} DAC counts "
                        f"(at most {FIDELITY_COUNTS} allowed) over a {steps}-sample step: "
                        + divergence_causes(fl, gain, u_min, u_max, dac.lsb, FIDELITY_COUNTS))
    return problems, qpoles, fl, it, du


def build(spec: DesignSpec, key: bytes | None = None) -> Result:
    """Design, quantise and verify ``spec``; raise a SupervisorError (or ContractError) if anything fails.

    ``key``: the HMAC key that signs the gain set (None: unsigned).
    """
    model = spec.model.load()
    d = design(model, q=spec.q, h=spec.h, r=spec.r, alpha=spec.alpha, solver=spec.solver,
               tol=spec.tol, max_iter=spec.max_iter)
    f, obs = observer_for(model, spec.observer, spec.damping)
    opoles = observer_poles(model.A, model.C, f)
    adc, dac = spec.adc, spec.dac
    u_min, u_max = spec.output_limits()
    doc = quantise(model.A, model.B, model.C, d.K, f, adc=adc, dac=dac, u_min=u_min, u_max=u_max,
                   u_safe=spec.u_safe, node=spec.node, version=spec.version,
                   design=design_record(d, model, model, f, obs, opoles), key=key)
    try:
        gs = gainset.parse(doc)
    except GainSetError as exc:          # e.g. an accumulator bound of contract.bounds the shifts cannot meet
        raise QuantisationError(f"design refused: the quantised gain set breaks the contract: {exc}") from None
    problems, qpoles, fl, it, du = verify(gs, model, model, d.K, f, d.r, d.alpha, adc, dac, u_min, u_max)
    if problems:
        raise QuantisationError("design refused: " + "; ".join(problems))
    return Result(spec=spec, model=model, plant=model, design=d, f=f, observer=obs, observer_poles=opoles,
                  adc=adc, dac=dac, u_min=u_min, u_max=u_max, doc=doc, gainset=gs, float_run=fl, int_run=it,
                  max_du_counts=du, quantised_poles=qpoles,
                  notes=([zoh_comparison()] if is_paper_model(model) else [])
                  + response_warnings(fl, u_min, u_max, dac.lsb))


def verify_document(doc: dict) -> list[str]:
    """Level 1's verification of a gain-set document (for ``push``): [] when it passes."""
    try:
        gs = gainset.parse(doc)
        des = doc.get("design") or {}
        model = model_from_dict(des["model"], des["model"].get("name", "model"))
        plant = model_from_dict(des.get("plant_model", des["model"]), "plant")
        io = doc["io"]
        adc, dac = Converter(**io["adc"]), Converter(**io["dac"])
        problems, *_ = verify(gs, model, plant, des["K"], des["f"], float(des["r"]), float(des["alpha"]), adc, dac,
                              dac.to_value(io["u_min_counts"]), dac.to_value(io["u_max_counts"]))
        return problems
    except (KeyError, TypeError, ValueError) as exc:
        return [f"cannot verify: {type(exc).__name__}: {exc}"[:200]]
