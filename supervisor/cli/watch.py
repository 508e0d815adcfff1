"""``supervisor watch``: live telemetry of the units, with a small text plot of y and u.

On a terminal the view is redrawn in place; without one (a pipe, a test) it prints
plain lines, one per unit and refresh, with ASCII sparklines. A unit whose newest
telemetry is older than ``--stale`` seconds is marked ``STALE``. Exit status: 0 when
telemetry was seen, 1 when none came within ``--duration``.
"""
from __future__ import annotations

import argparse
import sys
import time

from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from .common import add_zenoh_group, error, open_zenoh, subcommand_main
from .status import MODES

BLOCKS = "▁▂▃▄▅▆▇█"
ASCII = "_.-:=+*#%@"


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("watch", help="live view of unit telemetry (y, u sparklines)",
                       description="Follow the units' telemetry: values, gain-set version, mode, age, "
                                   "and sparklines of y and u.")
    p.add_argument("--node", type=int, default=None, help="only this node (default: all)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--period", type=float, default=0.5, metavar="S", help="refresh period (default 0.5)")
    p.add_argument("--width", type=int, default=40, metavar="N", help="points per sparkline (default 40)")
    p.add_argument("--stale", type=float, default=1.0, metavar="S", help="mark telemetry older than S stale (default 1)")
    p.add_argument("--ascii", action="store_true", help="ASCII sparklines even on a terminal")
    add_zenoh_group(p)
    p.set_defaults(func=run)
    return p


def sparkline(values, width: int = 40, charset: str = BLOCKS) -> str:
    """The last ``width`` values as one character each, scaled min..max (None: a blank)."""
    vals = list(values)[-width:]
    nums = [v for v in vals if isinstance(v, (int, float))]
    if not nums:
        return ""
    lo, hi = min(nums), max(nums)
    top = len(charset) - 1
    out = []
    for v in vals:
        if not isinstance(v, (int, float)):
            out.append(" ")
        else:
            out.append(charset[0 if hi == lo else round((v - lo) / (hi - lo) * top)])
    return "".join(out)


def _fmt(v) -> str:
    return f"{v:+.4g}" if isinstance(v, (int, float)) else "-"


def render(cache: link.TelemetryCache, nodes, width: int, stale_s: float, charset: str) -> list[str]:
    """One line per node: values, age, and the y and u sparklines."""
    lines = []
    for n in nodes:
        tel, age = cache.latest.get(n), cache.age_s(n)
        if tel is None:
            lines.append(f"node {n}: no telemetry yet")
            continue
        pts = cache.series(n)
        flag = f"STALE {age:.1f} s" if age is not None and age > stale_s else f"age {age:.2f} s"
        lines.append(f"node {n} sample {tel.get('sample')} v{tel.get('version')} "
                     f"{MODES.get(tel.get('mode'), tel.get('mode'))} y={_fmt(tel.get('y'))} "
                     f"u={_fmt(tel.get('u'))} y0={_fmt(tel.get('y0'))} {flag} "
                     f"y[{sparkline([p[1] for p in pts], width, charset)}] "
                     f"u[{sparkline([p[2] for p in pts], width, charset)}]")
    return lines


def watch(session, node=None, duration=None, period=0.5, width=40, stale_s=1.0, out=None, tty=None,
          ascii_only=False) -> int:
    """Run the view; returns how many telemetry messages were seen."""
    out = out or sys.stdout
    tty = out.isatty() if tty is None else tty
    charset = BLOCKS if tty and not ascii_only else ASCII
    cache = link.TelemetryCache(session, "*" if node is None else node, history=max(width, 2))
    seen = 0
    try:
        start = time.monotonic()
        last = {}
        while duration is None or time.monotonic() - start < duration:
            time.sleep(min(period, max(0.0, duration - (time.monotonic() - start))) if duration else period)
            nodes = [node] if node is not None else cache.nodes()
            lines = render(cache, nodes, width, stale_s, charset)
            seen = sum(len(cache.series(n)) > 0 for n in nodes)
            if tty:
                out.write("\x1b[H\x1b[2J" + ("\n".join(lines) or "waiting for telemetry...") + "\n")
            else:
                for n, line in zip(nodes, lines):
                    stamp = (cache.latest.get(n) or {}).get("sample")
                    if stamp != last.get(n) or "STALE" in line:
                        out.write(f"t={time.monotonic() - start:.2f}s {line}\n")
                        last[n] = stamp
            out.flush()
    finally:
        cache.close()
    return seen


def run(args) -> int:
    if not args.period > 0 or args.width < 2:
        return error(f"--period/--width: expected > 0 and >= 2, found {args.period}, {args.width}")
    try:
        with open_zenoh(args) as session:
            seen = watch(session, args.node, args.duration, args.period, args.width, args.stale,
                         ascii_only=args.ascii)
    except (ZenohLinkError, link.LinkError) as exc:
        return error(exc, 1)
    except KeyboardInterrupt:
        return 0
    if not seen:
        who = f"node {args.node}" if args.node is not None else "any unit"
        return error(f"no telemetry from {who} within {args.duration:g} s; is the unit running with the same "
                     "Zenoh settings?", 1)
    return 0


def main(argv=None) -> int:
    return subcommand_main("watch", argv)


if __name__ == "__main__":
    sys.exit(main())
