"""``supervisor``: the PC side's command line (one module per subcommand, like cantools)."""
from __future__ import annotations

import argparse
import importlib
import sys

from fieldbus.cliargs import error, stdout_gone

SUBCOMMANDS = ("design", "plot", "bench", "demo", "push", "setpoint", "manual", "auto", "status", "watch", "router",
               "identify", "tune", "keygen", "replay", "gateway")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="supervisor",
        description="Level 1 of the two-level optimal PID with a modal (pole-disk) constraint: "
                    "design, quantise, publish and watch gain sets.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMANDS:
        importlib.import_module(f"supervisor.cli.{name}").add_subparser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()                 # here, so a reader gone away (| head) is a BrokenPipeError caught below
        return code
    except KeyboardInterrupt:
        return error("interrupted", 130)
    except BrokenPipeError:
        return stdout_gone()


if __name__ == "__main__":
    sys.exit(main())
