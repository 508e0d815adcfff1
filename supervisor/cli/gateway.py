"""``supervisor gateway``: the Zenoh link of a firmware unit (C, ``firmware/``) on a CAN bus.

The unit in C has no Zenoh; this process joins its bus (``-i``/``-c``: SocketCAN, an SLCAN
adapter such as ``-i slcan -c socket://127.0.0.1:PORT`` for QEMU, ...), sends it the start
set and set-point over CAN (an SDO download, ``contract/sdo.py``), then serves node N on
Zenoh exactly as ``local-unit`` does (the same link flags, key, store and checks): a pushed
set goes down to the unit and is acked once the unit says it applied it, at that sample
(:mod:`supervisor.gateway`). Stops on SIGTERM/SIGINT and prints one JSON line,
``{"gateway": {"node", "version", "last_sample", "downloads", "aborted", "refused"}}``.
Errors: ``error: ...`` on stderr, exit 2.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading

from contract.errors import ContractError
from fieldbus.can_bus import BusConfigError, open_bus
from fieldbus.cliargs import add_bus_args, error
from fieldbus.signals import stop_on_signals
from fieldbus.zenoh_session import open_session
from local_unit.cli import add_link_args, check_args, check_setpoint, load_gainset, unit_key
from local_unit.store import Store

from ..gateway import ChipProxy, Gateway, GatewayError, GatewayLink, start_set

DESCRIPTION = ("The Zenoh link of a firmware unit on CAN: its start set, then every accepted push, sent down as "
               "an SDO download and acked once the unit applied it.")


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--gainset", metavar="FILE", help="the gain set the unit starts with (sent down over CAN)")
    p.add_argument("--node", type=int, default=None,
                   help="node id 1..127 of the unit (default: the gain set's; a set for another node is refused)")
    p.add_argument("--setpoint", type=float, default=0.0, metavar="Y0",
                   help="start set-point in engineering units (default 0)")
    add_bus_args(p)
    p.add_argument("--timeout", type=float, default=2.0, metavar="S",
                   help="longest wait for one answer of the unit during a download, s (default 2)")
    add_link_args(p)
    p.set_defaults(func=run, log=None, max_samples=None, adc_timeout=0.5, heartbeat=1.0)
    return p


def add_subparser(sub) -> argparse.ArgumentParser:
    return add_arguments(sub.add_parser("gateway", help="the Zenoh link of a firmware unit on CAN (SDO downloads)",
                                        description=DESCRIPTION))


def run(args) -> int:
    stop = threading.Event()
    try:
        check_args(args)
        if not args.timeout > 0:
            raise ValueError(f"--timeout: expected seconds > 0, found {args.timeout!r}")
        key = unit_key(args)
        gs = load_gainset(args, key)
        proxy = ChipProxy(gs, args.node, setpoint=check_setpoint(gs, args.setpoint))
        with contextlib.ExitStack() as stack:
            stack.enter_context(stop_on_signals(stop))
            gateway = Gateway(stack.enter_context(open_bus(args.interface, args.channel)), proxy,
                              timeout_s=args.timeout)
            thread = threading.Thread(target=gateway.run, args=(stop,), name="gateway", daemon=True)
            thread.start()
            stack.callback(thread.join, 2.0)
            stack.callback(stop.set)
            start_set(proxy)
            if not args.no_zenoh:
                if key is None and not args.allow_unsigned:
                    print("gateway: no key (--key-file, or the default key file): every pushed gain set will be "
                          "refused; run `supervisor keygen` or start with --allow-unsigned", file=sys.stderr)
                session = stack.enter_context(open_session(args.zenoh_config, args.zenoh_port))
                stack.enter_context(GatewayLink(proxy, session, key=key, allow_unsigned=args.allow_unsigned,
                                                store=Store(args.store) if args.store else None,
                                                telemetry_period_s=args.telemetry_period))
            stop.wait()
    except (ContractError, BusConfigError, GatewayError, OSError, ValueError) as exc:
        return error(exc)
    print(json.dumps({"gateway": {"node": proxy.node, "version": proxy.gs.version, "last_sample": proxy.last_sample,
                                  **gateway.counts}}), flush=True)
    return 0


def main(argv=None) -> int:
    args = add_arguments(argparse.ArgumentParser(prog="supervisor gateway", description=DESCRIPTION))\
        .parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
