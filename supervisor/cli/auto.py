"""``supervisor auto``: return a unit from manual mode (or its lease's hold) to its loop, bumplessly.

The loop's velocity form continues from the output in force. Signed like ``supervisor
manual``. Exit status: 0 once applied; 1 when rejected or no unit answered; 2 for a bad flag.
"""
from __future__ import annotations

import argparse
import sys

from .common import subcommand_main
from .manual import add_mode_args, send


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("auto", help="return a unit to automatic control (bumpless)",
                       description="Publish 'auto' to node N and wait until its loop took the output over again.")
    add_mode_args(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    return send(args, "auto")


def main(argv=None) -> int:
    return subcommand_main("auto", argv)


if __name__ == "__main__":
    sys.exit(main())
