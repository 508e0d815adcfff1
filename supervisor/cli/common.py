"""Flags that several subcommands share, and their one mapping to values (a DesignSpec, Zenoh settings)."""
from __future__ import annotations

import argparse
import sys

from contract.errors import ContractError
from fieldbus.cliargs import add_bus_args, add_zenoh_args, error, json_text
from fieldbus.zenoh_session import open_session

from ..errors import SupervisorError
from ..spec import DesignSpec, ModelSpec

__all__ = ["USER_ERRORS", "add_design_args", "add_model_args", "add_rig_bus_args", "add_zenoh_group", "error", "json_text",
           "open_zenoh", "spec_from_args", "subcommand_main", "zenoh_from_args"]

D, M = DesignSpec(), ModelSpec()      # the defaults, named once (in supervisor.spec)
USER_ERRORS = (SupervisorError, ContractError, OSError)


def subcommand_main(name: str, argv=None) -> int:
    """``main(argv)`` of one subcommand module: the ``supervisor`` dispatcher with ``name`` first."""
    from . import main
    return main([name, *(sys.argv[1:] if argv is None else argv)])


def add_model_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("plant model")
    g.add_argument("--model", default=M.kind,
                   help="'paper' (the paper's (3.2)), 'sopdt' (K e^-tau s/((T1 s+1)(T2 s+1)), exact ZOH) "
                        f"or a PATH.toml with A, B, C, dt (default: {M.kind})")
    g.add_argument("--gain", type=float, default=M.gain, help=f"sopdt: static gain K (default {M.gain:g})")
    g.add_argument("--delay", type=float, default=M.delay_s, help=f"sopdt: dead time tau, s (default {M.delay_s:g})")
    g.add_argument("--T1", type=float, default=M.T1_s, help=f"sopdt: first time constant, s (default {M.T1_s:g})")
    g.add_argument("--T2", type=float, default=M.T2_s,
                   help=f"sopdt: second time constant, s; 0 = first order (default {M.T2_s:g})")
    g.add_argument("--dt", type=float, default=M.dt_s, help=f"sopdt: sample period, s (default {M.dt_s:g})")


def add_design_args(p: argparse.ArgumentParser) -> None:
    """Every field of a :class:`~supervisor.spec.DesignSpec` as a flag (read back by :func:`spec_from_args`)."""
    add_model_args(p)
    g = p.add_argument_group("design (2.3), (2.6)")
    g.add_argument("--q", type=float, default=D.q, help=f"weight q on (y0 - y)^2 (default {D.q:g})")
    g.add_argument("--h", type=float, default=D.h, help=f"weight h on du^2 (default {D.h:g})")
    g.add_argument("--r", type=float, default=D.r, help=f"disk radius r (default {D.r:g}: no modal constraint)")
    g.add_argument("--alpha", type=float, default=D.alpha,
                   help=f"disk centre alpha on the real axis (default {D.alpha:g})")
    g.add_argument("--solver", choices=("schur", "iterate"), default=D.solver,
                   help="Riccati solver: scipy's Schur DARE or the paper's recursion (2.10) from P = 0")
    g.add_argument("--tol", type=float, default=D.tol, help=f"iterate: convergence tolerance (default {D.tol:g})")
    g.add_argument("--max-iter", type=int, default=D.max_iter, help=f"iterate: iteration cap (default {D.max_iter})")
    g.add_argument("--observer", default=D.observer,
                   help="observer gain: 'paper' (f = [1, s, s^2], s = --damping; paper model only), "
                        "'deadbeat', 'kalman' (default: paper for the paper model, deadbeat otherwise)")
    g.add_argument("--damping", type=float, default=D.damping,
                   help=f"paper observer: damping s (default {D.damping:g})")
    g = p.add_argument_group("converters and limits (integer gain set)")
    g.add_argument("--node", type=int, default=D.node, help=f"node id 1..127 (default {D.node})")
    g.add_argument("--version", type=int, default=D.version, help="gain-set version (default: UTC time in ms)")
    g.add_argument("--adc-bits", type=int, default=D.adc_bits, help=f"ADC resolution, bits (default {D.adc_bits})")
    g.add_argument("--y-range", type=float, nargs=2, default=D.y_range, metavar=("LO", "HI"),
                   help="ADC span in engineering units (default {:g} {:g})".format(*D.y_range))
    g.add_argument("--dac-bits", type=int, default=D.dac_bits, help=f"DAC resolution, bits (default {D.dac_bits})")
    g.add_argument("--u-range", type=float, nargs=2, default=D.u_range, metavar=("LO", "HI"),
                   help="DAC span in engineering units (default {:g} {:g})".format(*D.u_range))
    g.add_argument("--u-limits", type=float, nargs=2, default=D.u_limits, metavar=("MIN", "MAX"),
                   help="output limits (default: the DAC span)")
    g.add_argument("--u-safe", type=float, default=D.u_safe,
                   help=f"safe output after repeated faults (default {D.u_safe:g})")


def spec_from_args(args) -> DesignSpec:
    """The flags of :func:`add_design_args` as a DesignSpec (raises ModelError/FrameError naming the field)."""
    model = ModelSpec.parse(args.model, gain=args.gain, delay_s=args.delay, T1_s=args.T1, T2_s=args.T2,
                            dt_s=args.dt)
    return DesignSpec(model=model, q=args.q, h=args.h, r=args.r, alpha=args.alpha, solver=args.solver,
                      tol=args.tol, max_iter=args.max_iter, observer=args.observer, damping=args.damping,
                      adc_bits=args.adc_bits, y_range=args.y_range, dac_bits=args.dac_bits, u_range=args.u_range,
                      u_limits=args.u_limits, u_safe=args.u_safe, node=args.node, version=args.version)


def add_rig_bus_args(g) -> None:
    """``-i/-c`` for the subcommands that run the rig (:func:`supervisor.rig.choose_bus` picks the defaults)."""
    add_bus_args(g, interface_default="socketcan if vcan0 is up, else vbus (the project's in-process bus)",
                 channel_default="vcan0 on socketcan, a fresh channel in process")


def add_zenoh_group(p: argparse.ArgumentParser) -> None:
    """The Zenoh flags in their own help group (push, setpoint, status, watch)."""
    add_zenoh_args(p.add_argument_group("Zenoh (loopback only)"))


def zenoh_from_args(args):
    """(config path, port) of the Zenoh flags, or None with ``--no-zenoh``."""
    return None if args.no_zenoh else (args.zenoh_config, args.zenoh_port)


def open_zenoh(args):
    """A Zenoh session as the flags say; refuses a port held by a program that is not Zenoh."""
    return open_session(args.zenoh_config, args.zenoh_port, strict=True)
