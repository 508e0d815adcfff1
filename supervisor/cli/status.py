"""``supervisor status``: which units are alive, what they run, and how fresh their telemetry is.

Liveliness tokens say whether a unit's Zenoh session is up, but Zenoh drops a frozen
peer only when its lease runs out, so status also ages the telemetry itself and marks
a unit ``stale`` when its newest sample is older than ``--stale`` seconds (or none came).
It looks through whatever holds the well-known port (:func:`supervisor.link.open_view`), so
even a fresh ``status`` sees a frozen unit as ``stale`` until its lease runs out. Any number
of units make one table, one row per node. The ``mode`` column is the fault state (``normal``,
``hold``, ``safe``), or, in a normal state, ``manual`` for a unit in manual mode and ``m-hold``
for one whose manual lease ran out (``control`` in ``--json``). Exit status: 0 when at least one unit is listed
and all are ``ok``; 1 otherwise; 2 for a bad flag.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from .common import add_zenoh_group, error, subcommand_main

MODES = {0: "normal", 1: "hold", 2: "safe"}
CONTROL_LABELS = {"manual": "manual", "hold": "m-hold"}     # the mode column of a normal unit not in auto


def mode_label(src: dict):
    """The mode column of a telemetry or state payload: the fault state, else a manual control state."""
    mode = MODES.get(src.get("mode"), src.get("mode"))
    return CONTROL_LABELS.get(src.get("control"), mode) if mode == "normal" else mode
MAX_S = 3600.0            # --wait, --stale (and watch's times): at most an hour


def check_seconds(flag: str, v, lo_ok: bool = False) -> str | None:
    """None if ``v`` is finite seconds in (0, MAX_S] ([0, MAX_S] with ``lo_ok``), else the error line."""
    if (lo_ok and v == 0) or 0 < v <= MAX_S:
        return None
    return f"{flag}: expected seconds in {'[' if lo_ok else '('}0, {MAX_S:g}], found {v}"


def check_node(v) -> str | None:
    return None if v is None or 1 <= v <= 127 else f"--node: expected 1..127, found {v}"


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("status", help="units alive, active versions, faults, telemetry age",
                       description="List the units on the Zenoh link: liveliness, active gain-set version, "
                                   "mode, faults, last sample and the age of their telemetry.")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--wait", type=float, default=1.0, metavar="S",
                   help="listen this long for telemetry (default 1; ends early once every live unit spoke)")
    p.add_argument("--node", type=int, default=None, help="report this node even if it is gone")
    p.add_argument("--stale", type=float, default=1.0, metavar="S",
                   help="telemetry older than this marks a unit stale (default 1)")
    add_zenoh_group(p)
    p.set_defaults(func=run)
    return p


def collect(session, wait_s: float, node=None, stale_s: float = 1.0, watcher=None, cache=None) -> list[dict]:
    """One status row per unit seen (liveliness, telemetry or state), or only for ``node`` if given.

    ``watcher`` (:class:`~supervisor.link.AliveWatcher`) and ``cache``
    (:class:`~supervisor.link.TelemetryCache`) may be long-lived ones to reuse (then they
    are not closed): telemetry ages across calls, as in a monitoring loop.
    """
    own_w, own_c = watcher is None, cache is None
    watcher = watcher or link.AliveWatcher(session)
    cache = cache or link.TelemetryCache(session)
    try:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            alive = watcher.alive if node is None else {node}
            if alive and all(n in cache.latest and cache.age_s(n) < stale_s for n in alive):
                break
            time.sleep(0.01)
        alive = set(watcher.alive) | link.units_alive(session, timeout_s=0.5)
        states = link.query_state(session, "*" if node is None else node, timeout_s=min(1.0, max(wait_s, 0.2)))
        seen = {node} if node is not None else alive | set(cache.nodes()) | set(states)
        return [row(n, n in alive, cache.latest.get(n), cache.age_s(n), states.get(n), stale_s) for n in sorted(seen)]
    finally:
        if own_w:
            watcher.close()
        if own_c:
            cache.close()


def row(n: int, alive: bool, tel, tel_age, state, stale_s: float) -> dict:
    age = tel_age
    if age is None and state and state.get("sample_time_unix_s") is not None:
        age = max(0.0, time.time() - state["sample_time_unix_s"])
    src = tel or state or {}
    status = "gone" if not alive else ("ok" if age is not None and age <= stale_s else "stale")
    return {"node": n, "alive": alive, "status": status, "version": src.get("version"),
            "mode": mode_label(src), "control": src.get("control"), "sample": src.get("sample"),
            "y0": src.get("y0"), "y": (tel or {}).get("y"), "u": (tel or {}).get("u"),
            "faults": {k: v for k, v in (src.get("faults") or {}).items() if v},
            "telemetry_age_s": None if age is None else round(age, 3), "answered_query": state is not None}


def table(rows: list[dict], wait_s: float) -> str:
    if not rows:
        return f"no units answered within {wait_s:g} s"
    lines = [f"{'node':>4}  {'status':6}  {'alive':5}  {'version':>14}  {'mode':6}  {'sample':>8}  "
             f"{'telemetry age':>13}  faults"]
    for r in rows:
        age = f"{r['telemetry_age_s']:.2f} s" if r["telemetry_age_s"] is not None else f"none in {wait_s:g} s"
        faults = " ".join(f"{k}={v}" for k, v in sorted(r["faults"].items())) or "-"
        lines.append(f"{r['node']:>4}  {r['status']:6}  {'yes' if r['alive'] else 'no':5}  {r['version']!s:>14}  "
                     f"{r['mode']!s:6}  {r['sample']!s:>8}  {age:>13}  {faults}")
    return "\n".join(lines)


def run(args) -> int:
    bad = check_seconds("--wait", args.wait, lo_ok=True) or check_seconds("--stale", args.stale) or \
        check_node(args.node)
    if bad:
        return error(bad)
    try:
        with link.open_view(args.zenoh_config, args.zenoh_port) as session:
            rows = collect(session, args.wait, args.node, args.stale)
    except (ZenohLinkError, link.LinkError) as exc:
        return error(exc, 1)
    if args.json:
        print(json.dumps({"units": rows, "wait_s": args.wait, "stale_s": args.stale}))
    else:
        print(table(rows, args.wait))
    return 0 if rows and all(r["status"] == "ok" for r in rows) else 1


def main(argv=None) -> int:
    return subcommand_main("status", argv)


if __name__ == "__main__":
    sys.exit(main())
