"""Flags and steps that several subcommands share: the model, the design, the converters."""
from __future__ import annotations

import argparse
import sys

from contract.errors import ContractError
from contract.scaling import Converter

from ..errors import SupervisorError


def error(message: str, code: int = 2) -> int:
    """Print ``error: message`` (one line) on stderr and return the exit code."""
    print(f"error: {str(message).splitlines()[0] if message else 'failed'}", file=sys.stderr)
    return code


def subcommand_main(name: str, argv=None) -> int:
    """``main(argv)`` of one subcommand module: the ``supervisor`` dispatcher with ``name`` first."""
    from . import main
    return main([name, *(sys.argv[1:] if argv is None else argv)])


def add_model_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant model")
    g.add_argument("--model", default="paper",
                   help="'paper' (the paper's (3.2)), 'sopdt' (K e^-tau s/((T1 s+1)(T2 s+1)), exact ZOH) "
                        "or a PATH.toml with A, B, C, dt (default: paper)")
    g.add_argument("--gain", type=float, default=1.0, help="sopdt: static gain K (default 1)")
    g.add_argument("--delay", type=float, default=0.3, help="sopdt: dead time tau, s (default 0.3)")
    g.add_argument("--T1", type=float, default=1.5, help="sopdt: first time constant, s (default 1.5)")
    g.add_argument("--T2", type=float, default=1.2, help="sopdt: second time constant, s; 0 = first order (default 1.2)")
    g.add_argument("--dt", type=float, default=1.0, help="sopdt: sample period, s (default 1)")


def add_design_args(p: argparse.ArgumentParser) -> None:
    add_model_args(p)
    g = p.add_argument_group("design (2.3), (2.6)")
    g.add_argument("--q", type=float, default=1.0, help="weight q on (y0 - y)^2 (default 1)")
    g.add_argument("--h", type=float, default=1.0, help="weight h on du^2 (default 1)")
    g.add_argument("--r", type=float, default=1.0, help="disk radius r (default 1: no modal constraint)")
    g.add_argument("--alpha", type=float, default=0.0, help="disk centre alpha on the real axis (default 0)")
    g.add_argument("--solver", choices=("schur", "iterate"), default="schur",
                   help="Riccati solver: scipy's Schur DARE or the paper's recursion (2.10) from P = 0")
    g.add_argument("--tol", type=float, default=1e-12, help="iterate: convergence tolerance (default 1e-12)")
    g.add_argument("--max-iter", type=int, default=10000, help="iterate: iteration cap (default 10000)")
    g.add_argument("--observer", default="paper",
                   help="observer gain: 'paper' (f = [1, s, s^2], s = --damping; paper model only), "
                        "'deadbeat', 'kalman' (default: paper for the paper model, deadbeat otherwise)")
    g.add_argument("--damping", type=float, default=0.632, help="paper observer: damping s (default 0.632)")
    g = p.add_argument_group("converters and limits (integer gain set)")
    g.add_argument("--node", type=int, default=1, help="node id 1..127 (default 1)")
    g.add_argument("--version", type=int, default=None, help="gain-set version (default: UTC time in ms)")
    g.add_argument("--adc-bits", type=int, default=12, help="ADC resolution, bits (default 12)")
    g.add_argument("--y-range", type=float, nargs=2, default=(-2.0, 4.0), metavar=("LO", "HI"),
                   help="ADC span in engineering units (default -2 4)")
    g.add_argument("--dac-bits", type=int, default=12, help="DAC resolution, bits (default 12)")
    g.add_argument("--u-range", type=float, nargs=2, default=(-2.0, 2.0), metavar=("LO", "HI"),
                   help="DAC span in engineering units (default -2 2)")
    g.add_argument("--u-limits", type=float, nargs=2, default=None, metavar=("MIN", "MAX"),
                   help="output limits (default: the DAC span)")
    g.add_argument("--u-safe", type=float, default=0.0, help="safe output after repeated faults (default 0)")


def converters(args) -> tuple[Converter, Converter]:
    return (Converter.from_range(args.adc_bits, *args.y_range), Converter.from_range(args.dac_bits, *args.u_range))


USER_ERRORS = (SupervisorError, ContractError, OSError)
