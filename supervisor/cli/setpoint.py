"""``supervisor setpoint``: change a unit's set-point and wait until its loop applied it.

Set-point pushes are signed with the HMAC key (``--key-file``, else the default key file), as
mode pushes are; a unit with a key refuses an unsigned one. Exit status: 0 once applied; 1 when
rejected or no unit answered; 2 for a bad flag or an unusable key file.
"""
from __future__ import annotations

import argparse
import math
import sys

from fieldbus.keyfile import load_key
from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from .common import add_zenoh_group, error, open_zenoh, subcommand_main
from .push import MAX_WAIT_S, report


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("setpoint", help="set a unit's set-point y0 (engineering units)",
                       description="Publish a set-point to node N, signed with the HMAC key (--key-file, else the "
                                   "default key file), and wait until its loop applied it.")
    p.add_argument("value", type=float, metavar="VALUE", help="set-point y0, engineering units")
    p.add_argument("--node", type=int, required=True, help="node id 1..127")
    p.add_argument("--apply-at", type=int, default=None, metavar="SAMPLE",
                   help="apply at this sample (default: the next sample boundary)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds to wait for the ack (default 5)")
    p.add_argument("--key-file", metavar="FILE", default=None,
                   help="sign with the HMAC key in FILE (default: the default key file when it exists)")
    add_zenoh_group(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    if not 1 <= args.node <= 127:
        return error(f"--node: expected 1..127, found {args.node}")
    if not math.isfinite(args.value):
        return error(f"VALUE: expected a finite number, found {args.value}")
    if args.apply_at is not None and args.apply_at < 0:
        return error(f"--apply-at: expected a sample number >= 0, found {args.apply_at}")
    if not 0 < args.timeout <= MAX_WAIT_S:
        return error(f"--timeout: expected seconds in (0, {MAX_WAIT_S:g}], found {args.timeout}")
    try:
        key = load_key(args.key_file)           # --key-file wins over the default key file
    except OSError as exc:
        return error(exc)
    try:
        with open_zenoh(args) as session:
            ack = link.set_setpoint(session, args.node, args.value, apply_at=args.apply_at, timeout_s=args.timeout,
                                    key=key)
    except (ZenohLinkError, link.LinkError) as exc:
        return error(exc, 1)
    return report(args.node, "set-point", ack, args.apply_at)


def main(argv=None) -> int:
    return subcommand_main("setpoint", argv)


if __name__ == "__main__":
    sys.exit(main())
