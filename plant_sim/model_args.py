"""``plant-sim --model``: the simulated plant set by flags or a TOML file, independently of any gain set.

``--model sopdt --gain G --delay D --T1 T1 --T2 T2 --dt DT`` or ``--model PATH.toml`` (either
form of :func:`supervisor.model_file.load_toml`) replaces the gain set's ``design.plant_model``.
The file is read by :mod:`plant_sim.model_file` (the one reader of the format, which the supervisor's
``load_toml`` uses too) as a *plant*: a dead time of any length (:mod:`plant_sim.zoh`), so a plant
can be one the unit could not be designed for. plant_sim never imports the supervisor.
Without ``--gainset`` the converters come from ``--adc-bits/--y-range/--dac-bits/--u-range``
(the defaults of ``supervisor design``) and the node ids from ``--nodes`` (default 1).
"""
from __future__ import annotations

import argparse
import math
from typing import NamedTuple

import numpy as np

from contract.errors import ContractError
from contract.scaling import Converter

from . import model_file
from .zoh import MAX_DELAY_SAMPLES, sopdt_matrices

__all__ = ["PlantModel", "add_model_args", "check_model_flags", "check_period", "plant_model", "converters",
           "describe", "SOPDT_FLAGS", "CONVERTER_FLAGS"]

SOPDT_FLAGS = (("gain", 1.0, "static gain K"), ("delay", 0.3, "dead time tau, s"),
               ("T1", 1.5, "first time constant, s"), ("T2", 1.2, "second time constant, s; 0 = first order"),
               ("dt", 1.0, "sample period, s"))     #: supervisor's --model sopdt flags and defaults (ModelSpec)
CONVERTER_FLAGS = ("adc_bits", "y_range", "dac_bits", "u_range")
_CONVERTER_DEFAULTS = {"adc_bits": 12, "y_range": (-2.0, 4.0), "dac_bits": 12, "u_range": (-2.0, 2.0)}


class PlantModel(NamedTuple):
    """The plant of ``--model``: x(l+1) = A x + B u, y = C x, sampled every ``dt_s``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt_s: float
    name: str


def add_model_args(p: argparse.ArgumentParser) -> None:
    """``--model`` with its sopdt parameters, and the converters for a run without ``--gainset``."""
    g = p.add_argument_group("plant model (instead of the gain set's design.plant_model)")
    g.add_argument("--model", default=None, metavar="sopdt|PATH.toml",
                   help="'sopdt' (K e^-tau s/((T1 s+1)(T2 s+1)), exact ZOH, from the flags below) or a PATH.toml "
                        f"(A, B, C, dt or kind = \"sopdt\"); any dead time up to {MAX_DELAY_SAMPLES} samples")
    for key, default, text in SOPDT_FLAGS:
        g.add_argument(f"--{key}", type=float, default=None, help=f"sopdt: {text} (default {default:g})")
    g = p.add_argument_group("converters (with --model and no --gainset; else the gain set's io)")
    d = _CONVERTER_DEFAULTS
    g.add_argument("--adc-bits", type=int, default=None, help=f"ADC resolution, bits (default {d['adc_bits']})")
    g.add_argument("--y-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="ADC span in engineering units (default {:g} {:g})".format(*d["y_range"]))
    g.add_argument("--dac-bits", type=int, default=None, help=f"DAC resolution, bits (default {d['dac_bits']})")
    g.add_argument("--u-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="DAC span in engineering units (default {:g} {:g})".format(*d["u_range"]))


def _given(args, keys) -> list:
    return ["--" + k.replace("_", "-") for k in keys if getattr(args, k, None) is not None]


def check_model_flags(args) -> None:
    """The sopdt flags only with ``--model sopdt``; the converter flags only with ``--model`` and no ``--gainset``."""
    stray = _given(args, [k for k, _, _ in SOPDT_FLAGS])
    if stray and args.model != "sopdt":
        raise ContractError(f"{stray[0]}: expected only with --model sopdt, found "
                            + (f"--model {args.model}" if args.model else "no --model"))
    conv = _given(args, CONVERTER_FLAGS)
    if conv and (args.model is None or args.gainset):
        raise ContractError(f"{conv[0]}: expected only with --model and no --gainset (the gain set's io rules), "
                            f"found {'--gainset' if args.gainset else 'no --model'}")
    if not args.gainset and args.model is None:
        raise ContractError("plant-sim: expected --gainset FILE or --model sopdt|PATH.toml, found neither")


def plant_model(args) -> PlantModel | None:
    """The :class:`PlantModel` of ``--model`` (None without it); ``ValueError`` naming the culprit."""
    if args.model is None:
        return None
    try:
        if args.model == "sopdt":
            v = _sopdt_values(args)
            return PlantModel(*sopdt_matrices(*v.values()), v["dt"], "sopdt (flags)")
        return PlantModel(*model_file.plant_matrices(args.model))
    except ValueError as exc:
        raise ValueError(f"--model: {exc}") from None


def _sopdt_values(args) -> dict:
    return {k: (getattr(args, k) if getattr(args, k) is not None else d) for k, d, _ in SOPDT_FLAGS}


def converters(args) -> tuple[Converter, Converter]:
    """(ADC, DAC) from the converter flags (or their defaults)."""
    v = {k: getattr(args, k) if getattr(args, k) is not None else d for k, d in _CONVERTER_DEFAULTS.items()}
    try:
        return Converter.from_range(int(v["adc_bits"]), *v["y_range"]), \
            Converter.from_range(int(v["dac_bits"]), *v["u_range"])
    except (TypeError, ValueError) as exc:
        raise ContractError(f"plant-sim: converters: {exc}") from None


def describe(args, model) -> dict:
    """The plant of the run, for the summary line: ``source`` and, with ``--model``, kind, path, params."""
    if model is None:
        return {"source": "gainset", "which": args.plant_model}
    if args.model == "sopdt":
        return {"source": "flags", "kind": "sopdt", "path": None, "params": _sopdt_values(args)}
    return {"source": "file", **model_file.describe(args.model)}


def check_period(period, model) -> None:
    """A real-time ``--period`` must be the model's dt (the ZOH model holds u over dt, not over another period)."""
    if period is not None and model is not None and not math.isclose(period, model.dt_s, rel_tol=1e-9):
        raise ContractError(f"--period: expected the plant model's dt = {model.dt_s:g} s, found {period:g} s")
