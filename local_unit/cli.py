"""``local-unit``: run one loop of the chip on a CAN bus (python-can), or print its RAM footprint.

On exit (``--max-samples`` reached, SIGTERM/SIGINT) it prints one JSON line on stdout,
``{"local_unit": {"node", "samples", "sent", "mode", "version", "last_sample", "faults"}}``,
which the rig (``supervisor bench``, :mod:`supervisor.rig`) reads. Errors: ``error: ...`` (one line) on stderr, exit 2.

A link to the supervisor (Zenoh) plugs in through :func:`add_link_args` and
:func:`start_link`: the link is started before the loop runs and closed after it,
through the same :class:`contextlib.ExitStack` as the bus and the log. This module is
the only one that reads the parsed flags; the rest of the unit takes plain values.

The link's key is ``--key-file``, else the default key file (:func:`fieldbus.keyfile.load_key`).
With a key the unit accepts only gain sets, set-points and manual / auto mode pushes signed
with it; without one it refuses every push, unless started with ``--allow-unsigned``
(``docs/security.md``). The start set
(``--gainset``, from the unit's own disk) need not be signed; a ``--store`` set must be,
when there is a key. Flag values that could hang or break the unit are refused first
(:func:`check_args`).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import threading

from contract.errors import ContractError
from contract.frames import check_node
from fieldbus.can_bus import BusConfigError, log_listeners, open_bus
from fieldbus.cliargs import add_bus_args, add_zenoh_args, error
from fieldbus.cliinput import input_file, integer, name, number, output_file, seconds
from fieldbus.keyfile import default_path, load_key
from fieldbus.signals import stop_on_signals

from . import footprint, payloads
from .node import run
from .store import reset_replay_floor, startup_gainset
from .unit import Unit
from .zenoh_link import open_link


def add_link_args(parser: argparse.ArgumentParser) -> None:
    """Hook: flags of the supervisor link (Zenoh)."""
    g = parser.add_argument_group("supervisor link (Zenoh, loopback only)")
    add_zenoh_args(g, no_zenoh=True)
    g.add_argument("--key-file", metavar="FILE", default=None,
                   help="HMAC key (hex digits or raw bytes, >= 16 bytes): accept only gain sets, set-points and "
                        "mode pushes signed with it (default: the default key file, see supervisor keygen)")
    g.add_argument("--allow-unsigned", action="store_true",
                   help="run without a key and accept unsigned gain sets, set-points and mode pushes from anyone "
                        "on the Zenoh network (without a key and without this flag, every push is refused)")
    g.add_argument("--store", metavar="FILE", default=None,
                   help="persist the last applied gain set here and restart from it")
    g.add_argument("--telemetry-period", metavar="S", type=float, default=0.1,
                   help="shortest interval between telemetry messages, s (default 0.1)")


def start_link(args, unit: Unit, stack: contextlib.ExitStack, key: bytes | None = None):
    """Hook: start the supervisor link for ``unit`` and register its close on ``stack``; None: no link."""
    if args.no_zenoh:
        return None
    if key is None and not args.allow_unsigned:
        print(f"local-unit: no key (--key-file, or {default_path()}): every pushed gain set, set-point and mode "
              "will be refused; run `supervisor keygen` or start with --allow-unsigned", file=sys.stderr, flush=True)
    return stack.enter_context(open_link(unit, config_path=args.zenoh_config, port=args.zenoh_port, key=key,
                                         store_path=args.store, telemetry_period_s=args.telemetry_period,
                                         allow_unsigned=args.allow_unsigned))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="local-unit",
                                description="The local unit (level 2): the integer PID loop on CAN.")
    p.add_argument("--gainset", metavar="FILE", help="gain-set JSON file (schema modal-pid/gainset/1)")
    p.add_argument("--node", type=int, default=None, help="node id 1..127 (default: the gain set's; a set for another node is refused)")
    p.add_argument("--setpoint", type=float, default=0.0, metavar="Y0",
                   help="set-point in engineering units, converted once at start (default 0)")
    p.add_argument("--fault-limit", type=int, default=3, metavar="N",
                   help="consecutive faulty samples before the safe output (default 3)")
    p.add_argument("--adc-timeout", type=float, default=0.5, metavar="S",
                   help="seconds after SYNC to wait for a valid ADC frame (default 0.5)")
    p.add_argument("--heartbeat", type=float, default=1.0, metavar="S", help="heartbeat period, s (default 1)")
    add_bus_args(p)
    p.add_argument("--log", metavar="FILE", default=None,
                   help="log received and sent frames with can.Logger (.asc, .blf, .log, .csv)")
    p.add_argument("--max-samples", type=int, default=None, metavar="N", help="exit after N samples")
    p.add_argument("--footprint", action="store_true", help="print the chip's RAM footprint table and exit")
    p.add_argument("--reset-replay-floor", metavar="STORE", default=None,
                   help="with the unit stopped: move STORE's set to STORE.reset, drop its replay floor, and exit "
                        "(the escape hatch against a version no later push can beat)")
    add_link_args(p)
    return p


def check_args(args) -> None:
    """Refuse flag values the unit cannot use (``ValueError``, one line) before anything starts."""
    if args.max_samples is not None:
        integer(args.max_samples, "--max-samples", 1)
    for flag, value in (("--adc-timeout", args.adc_timeout), ("--heartbeat", args.heartbeat),
                        ("--telemetry-period", args.telemetry_period)):
        seconds(value, flag)
    number(args.setpoint, "--setpoint")
    if args.node is not None:
        check_node(args.node)
    name(args.interface, "-i/--interface")
    name(args.channel, "-c/--channel")
    input_file(args.gainset, "--gainset")
    input_file(args.zenoh_config, "--zenoh-config")
    output_file(args.store, "--store")
    output_file(args.log, "--log")
    if args.allow_unsigned and args.key_file:
        raise ValueError(f"--allow-unsigned: expected no --key-file (a unit with a key accepts only sets signed "
                         f"with it), found --key-file {args.key_file}")


def check_setpoint(gs, y0: float) -> float:
    """``y0`` if it lies in the gain set's ADC span: the bound the link puts on a pushed set-point too."""
    span = payloads.adc(gs)
    if not span.lo <= y0 <= span.hi:
        raise ValueError(f"--setpoint: expected a value in the gain set's ADC span [{span.lo:.6g}, {span.hi:.6g}], "
                         f"found {y0!r}")
    return y0


def unit_key(args) -> bytes | None:
    """The unit's HMAC key: ``--key-file``, else the default key file; None with ``--allow-unsigned``."""
    if not args.allow_unsigned:
        return load_key(args.key_file)
    if os.path.lexists(default_path()):
        print(f"local-unit: --allow-unsigned: the default key {default_path()} is not used; "
              "any well-formed gain set is accepted", file=sys.stderr, flush=True)
    return None


def load_gainset(args, key: bytes | None = None):
    """The gain set to start from: the newer of ``--gainset`` and ``--store`` (see local_unit.store)."""
    if not args.gainset and not args.store:
        raise ContractError("local-unit: expected --gainset FILE, found none")
    return startup_gainset(args.gainset, args.store, node=args.node, key=key)


def summary(unit: Unit, node) -> dict:
    return {"local_unit": {"node": unit.node, "samples": node.samples if node else 0,
                           "sent": node.sent if node else 0, "mode": unit.mode, "version": unit.gs.version,
                           "last_sample": unit.last_sample, "faults": dict(unit.faults)}}


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.footprint:
        print(footprint.report())
        return 0
    if args.reset_replay_floor is not None:
        try:
            reset_replay_floor(args.reset_replay_floor)
        except OSError as exc:
            return error(f"--reset-replay-floor {args.reset_replay_floor}: {exc.strerror or exc}")
        return 0
    stop, node = threading.Event(), None
    try:
        check_args(args)
        key = unit_key(args)
        gs = load_gainset(args, key)
        unit = Unit(gs, args.node, fault_limit=args.fault_limit, setpoint=check_setpoint(gs, args.setpoint))
        with contextlib.ExitStack() as stack:
            stack.enter_context(stop_on_signals(stop))     # first: a SIGTERM from here on ends cleanly
            bus = stack.enter_context(open_bus(args.interface, args.channel))
            listeners = log_listeners(stack, args.log)
            start_link(args, unit, stack, key)
            node = run(bus, unit, stop=stop, adc_timeout_s=args.adc_timeout, heartbeat_s=args.heartbeat,
                       max_samples=args.max_samples, listeners=listeners)
    except (ContractError, BusConfigError, OSError, ValueError) as exc:
        return error(exc)
    print(json.dumps(summary(unit, node)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
