"""``supervisor manual``: make a unit drive a given output (manual mode), and wait until its loop applied it.

The unit clamps the output to its gain set's limits and keeps its observer running, so
``supervisor auto`` returns to the loop without a bump. The request is leased: once
``--lease`` seconds pass with no new manual request the unit holds its output (control
``hold``) until an explicit auto or manual. Mode pushes are signed with the HMAC key
(``--key-file``, else the default key file). Exit status: 0 once applied; 1 when rejected
or no unit answered; 2 for a bad flag.
"""
from __future__ import annotations

import argparse
import math
import sys

from contract.messages import MAX_LEASE_S, MessageError
from fieldbus.keyfile import load_key
from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from ..manual import DEFAULT_LEASE_S, set_mode
from .common import add_zenoh_group, error, open_zenoh, subcommand_main
from .push import MAX_WAIT_S, report
from .status import check_node


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("manual", help="drive a unit's output by hand (manual mode, leased)",
                       description="Publish a manual output to node N and wait until its loop applied it; the "
                                   "unit holds it once the lease runs out.")
    p.add_argument("--u", type=float, required=True, metavar="VALUE",
                   help="output u, engineering units (clamped to the gain set's limits)")
    p.add_argument("--lease", type=float, default=DEFAULT_LEASE_S, metavar="S",
                   help=f"seconds until the unit holds its output unless renewed (default {DEFAULT_LEASE_S:g})")
    add_mode_args(p)
    p.set_defaults(func=run)
    return p


def add_mode_args(p: argparse.ArgumentParser) -> None:
    """The flags ``manual`` and ``auto`` share: node, timeout, key file, Zenoh."""
    p.add_argument("--node", type=int, required=True, help="node id 1..127")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds to wait for the ack (default 5)")
    p.add_argument("--key-file", metavar="FILE", default=None,
                   help="sign with the HMAC key in FILE (default: the default key file when it exists)")
    add_zenoh_group(p)


def send(args, mode: str, u=None, lease_s: float = DEFAULT_LEASE_S) -> int:
    """Check the shared flags, send the mode push and report its ack (the exit status)."""
    bad = check_node(args.node)
    if bad:
        return error(bad)
    if not 0 < args.timeout <= MAX_WAIT_S:
        return error(f"--timeout: expected seconds in (0, {MAX_WAIT_S:g}], found {args.timeout}")
    try:
        key = load_key(args.key_file)
        with open_zenoh(args) as session:
            ack = set_mode(session, args.node, mode, u=u, lease_s=lease_s, key=key, timeout_s=args.timeout)
    except (ZenohLinkError, link.LinkError, MessageError) as exc:
        return error(exc, 1)
    except OSError as exc:
        return error(exc)
    if not ack.get("ok"):
        return report(args.node, mode, ack)
    where = f" at sample {ack['sample']}" if ack.get("sample") is not None else ""
    print(f"node {args.node} applied {ack.get('control') or mode}, u = {ack.get('u')}{where}")
    return 0


def run(args) -> int:
    if not math.isfinite(args.u):
        return error(f"--u: expected a finite number, found {args.u}")
    if not 0 < args.lease <= MAX_LEASE_S:
        return error(f"--lease: expected seconds in (0, {MAX_LEASE_S:g}], found {args.lease}")
    return send(args, "manual", args.u, args.lease)


def main(argv=None) -> int:
    return subcommand_main("manual", argv)


if __name__ == "__main__":
    sys.exit(main())
