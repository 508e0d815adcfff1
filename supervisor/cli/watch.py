"""``supervisor watch``: live telemetry of the units, with a small text plot of y and u.

The units are one table, a row per node (any number of them): sample, version, mode (as in
``supervisor status``: ``manual`` or ``m-hold`` for a unit in manual mode), y,
u, y0, telemetry age and sparklines of y and u. On a terminal the table is redrawn in
place; without one (a pipe, a test) it is printed again, after a ``t=...`` line, whenever a
row changed, with ASCII sparklines. A unit whose newest telemetry is older than ``--stale``
seconds, or that is alive with none at all, is marked ``STALE`` (a frozen unit stays alive
until its lease runs out: :func:`supervisor.link.open_view`). Exit status: 0 when telemetry
was seen, 1 when none came within ``--duration``, 2 for a bad flag.
"""
from __future__ import annotations

import argparse
import sys
import time

from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from .common import add_zenoh_group, error, subcommand_main
from .status import check_node, check_seconds, mode_label

MAX_WIDTH = 400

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


def table(cache: link.TelemetryCache, nodes, width: int, stale_s: float, charset: str, alive=()) -> list[str]:
    """The view: a header and one row per node (values, age and the y and u sparklines)."""
    w = max(width, 1)
    lines = [f"{'node':>4}  {'sample':>8}  {'version':>14}  {'mode':6}  {'y':>9}  {'u':>9}  {'y0':>9}  "
             f"{'age':>12}  {'y':{w + 2}}  u"]
    for n in nodes:
        tel, age = cache.latest.get(n), cache.age_s(n)
        if tel is None:
            flag = "STALE none" if n in alive else "no telemetry"
            lines.append(f"{n:>4}  {'-':>8}  {'-':>14}  {'-':6}  {'-':>9}  {'-':>9}  {'-':>9}  {flag:>12}")
            continue
        pts = cache.series(n)
        flag = f"STALE {age:.1f} s" if age is not None and age > stale_s else f"{age:.2f} s"
        lines.append(f"{n:>4}  {tel.get('sample')!s:>8}  {tel.get('version')!s:>14}  "
                     f"{mode_label(tel)!s:6}  {_fmt(tel.get('y')):>9}  "
                     f"{_fmt(tel.get('u')):>9}  {_fmt(tel.get('y0')):>9}  {flag:>12}  "
                     f"[{sparkline([p[1] for p in pts], width, charset):{w}}]  "
                     f"[{sparkline([p[2] for p in pts], width, charset)}]")
    return lines


def watch(session, node=None, duration=None, period=0.5, width=40, stale_s=1.0, out=None, tty=None,
          ascii_only=False) -> int:
    """Run the view; returns how many units' telemetry was seen."""
    out = out or sys.stdout
    tty = out.isatty() if tty is None else tty
    charset = BLOCKS if tty and not ascii_only else ASCII
    cache = link.TelemetryCache(session, "*" if node is None else node, history=max(width, 2))
    watcher = link.AliveWatcher(session)
    seen, last = 0, None
    try:
        start = time.monotonic()
        while duration is None or time.monotonic() - start < duration:
            time.sleep(min(period, max(0.0, duration - (time.monotonic() - start))) if duration else period)
            alive = set(watcher.alive)
            nodes = [node] if node is not None else sorted(set(cache.nodes()) | alive)
            lines = table(cache, nodes, width, stale_s, charset, alive)
            seen = sum(len(cache.series(n)) > 0 for n in nodes)
            if tty:
                out.write("\x1b[H\x1b[2J" + ("\n".join(lines) if nodes else "waiting for telemetry...") + "\n")
            else:
                state = [((cache.latest.get(n) or {}).get("sample"), "STALE" in line) for n, line in zip(nodes, lines[1:])]
                if nodes and (state != last or any(st for _, st in state)):
                    out.write(f"t={time.monotonic() - start:.2f}s\n" + "\n".join(lines) + "\n")
                    last = state
            out.flush()
    finally:
        watcher.close()
        cache.close()
    return seen


def run(args) -> int:
    bad = check_seconds("--period", args.period) or check_seconds("--stale", args.stale) or check_node(args.node) \
        or (None if args.duration is None else check_seconds("--duration", args.duration))
    if not bad and not 2 <= args.width <= MAX_WIDTH:
        bad = f"--width: expected 2..{MAX_WIDTH} points, found {args.width}"
    if bad:
        return error(bad)
    try:
        with link.open_view(args.zenoh_config, args.zenoh_port) as session:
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
