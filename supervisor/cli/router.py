"""``supervisor router``: a Zenoh router for one site or cell, so units on other hosts reach the supervisor.

Units and supervisors on other hosts connect to it as clients (``--zenoh-config`` with
the output of ``--print-client-config``); they need a route to the router only, not to
each other. It runs until SIGTERM/SIGINT. Exit status: 0 after a clean stop, 2 for a bad
flag or an endpoint it cannot listen on.
"""
from __future__ import annotations

import argparse
import sys
import threading

from fieldbus.signals import stop_on_signals
from fieldbus.zenoh_session import (ZenohLinkError, client_config, default_port, config_json5,
                                    open_config, router_config)

from .common import error, subcommand_main


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("router", help="run a Zenoh router for units on other hosts",
                       description="Run a Zenoh router (multicast off) that units and supervisors on other hosts "
                                   "join as clients.")
    p.add_argument("--listen", action="append", default=None, metavar="tcp/HOST:PORT",
                   help="endpoint to listen on (repeatable; default tcp/127.0.0.1:PORT, PORT from --zenoh-port)")
    p.add_argument("--zenoh-port", type=int, default=None, metavar="N",
                   help="port of the default listen endpoint (default 7447 or $MODAL_PID_ZENOH_PORT)")
    p.add_argument("--print-client-config", action="store_true",
                   help="print the JSON5 config a unit or supervisor uses to join this router, and exit")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    try:
        listen = args.listen or [f"tcp/127.0.0.1:{default_port() if args.zenoh_port is None else args.zenoh_port}"]
        conf = router_config(listen)
        if args.print_client_config:
            sys.stdout.write(config_json5(client_config(listen)))
            return 0
        stop = threading.Event()
        with stop_on_signals(stop), open_config(conf):
            print(f"router: listening on {', '.join(listen)}", flush=True)
            stop.wait()
    except ZenohLinkError as exc:
        return error(exc)
    return 0


def main(argv=None) -> int:
    return subcommand_main("router", argv)


if __name__ == "__main__":
    sys.exit(main())
