"""The shortest real-time sample period with no deadline miss, for 1, 4 and 16 loops on one bus.

    python -m bench.bench_realtime [--samples N] [--loops 1,4,16] [--rt-priority P] [-i IFACE -c CHANNEL]

Each try is a real-time run of the rig (:func:`supervisor.rig.run`: the paper's r = 1 design,
one plant I/O node, N units, no Zenoh) of ``--samples`` samples; a deadline miss is a DAC frame
after the next SYNC, or none, by the bus timestamps (``timing.deadline_misses``). The search
starts at twice the lockstep sample time of the same loops and halves the period while a run
is miss-free, doubles it after a miss, then bisects (geometrically) until the last miss-free
period is within 25 % of the last missed one, in runs of 1,000 samples; the period found is then
confirmed with the full ``--samples`` (raised by 25 % after a miss). Bus: the project's in-process
``vbus`` (threads of this process) unless ``-i/-c`` say otherwise; with SocketCAN the units and
the plant run as processes. The loops run under SCHED_FIFO (``--rt-priority``, default 10; 0 for
none) where the OS allows it, and every try says which policy it got: on a shared machine the
other processes otherwise set the pace.

:func:`rows` gives, for ``python -m bench``, the 1-loop shortest period over the 1-loop lockstep
sample time, and the 4- and 16-loop ones over the 1-loop one, all measured in the same run.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import uuid

from bench.common import print_table, row

LOOPS = (1, 4, 16)
CLOSE = 1.25              # stop when the last miss-free period is within this factor of the last miss
RT_PRIORITY = 10          # SCHED_FIFO where allowed: on a shared machine other processes otherwise set the pace


def _design():
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec
    return build(DesignSpec(r=1.0, alpha=0.0, version=1))


def _bus(interface=None, channel=None) -> tuple:
    iface = interface or "vbus"
    return iface, channel or ("vcan0" if iface == "socketcan" else f"realtime-{uuid.uuid4().hex[:8]}")


def steal_s() -> float | None:
    """CPU time the hypervisor took from this (virtual) machine so far, all CPUs (Linux ``/proc/stat``)."""
    try:
        with open("/proc/stat") as fh:
            fields = fh.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def run_once(res, loops: int, samples: int, period_s, bus, rt_priority=None) -> dict:
    """One rig run; ``period_s`` None: lockstep. Returns its timing, aggregate and the steal time meanwhile."""
    from supervisor import rig
    cfg = rig.RigConfig(steps=samples, bus=_bus(*bus), loops=loops, period_s=period_s, rt_priority=rt_priority,
                        timeout_s=max(120.0, 20.0 * samples * (period_s or 0.001)))
    before = steal_s()
    report = rig.run(res, cfg)
    after = steal_s()
    return {"misses": report["timing"]["deadline_misses"], "timing": report["timing"],
            "loop_samples_per_s": report["aggregate"]["loop_samples_per_s"], "exact": report["exact"],
            "steal_s": None if before is None or after is None else after - before}


def lockstep_sample_s(res, loops: int, samples: int, bus, rt_priority=None) -> float:
    """Seconds per lockstep sample of ``loops`` loops (bus timestamps)."""
    got = run_once(res, loops, samples, None, bus, rt_priority)
    return loops / got["loop_samples_per_s"]


def _try(res, loops, samples, p, bus, rt_priority, tries, log) -> int:
    got = run_once(res, loops, samples, p, bus, rt_priority)
    sync = got["timing"]["sync_period_s"]
    tries.append({"period_s": p, "samples": samples, "misses": got["misses"], "policy": got["timing"]["policy"],
                  "sync_period_max_s": sync["max"], "steal_s": got["steal_s"]})
    steal = "" if got["steal_s"] is None else f", {got['steal_s'] * 1e3:.0f} ms stolen by the host"
    print(f"bench_realtime: {loops} loop(s) at {p * 1e3:.3g} ms, {samples} samples: {got['misses']} misses "
          f"(SYNC period p99 {sync['p99'] * 1e3:.3g} ms, max {sync['max'] * 1e3:.3g} ms{steal}; "
          f"{', '.join(got['timing']['policy'])})", file=log, flush=True)
    return got["misses"]


def shortest_period(res, loops: int, samples: int, start_s: float, bus, rt_priority=None, max_tries: int = 8,
                    log=sys.stderr, bracket_samples: int = 1000, confirm_budget_s: float = 900.0) -> dict:
    """Search the shortest miss-free period (see the module text); returns it, the last miss and the tries.

    The period is bracketed with runs of ``bracket_samples`` samples, then confirmed with ``samples``
    samples, raised by 25 % after each confirmation run that missed, while the confirmation runs
    stay within ``confirm_budget_s`` of real time in all.
    """
    ok, bad, p, tries = None, None, start_s, []
    short = min(samples, bracket_samples)
    for _ in range(max_tries):
        if _try(res, loops, short, p, bus, rt_priority, tries, log) == 0:
            ok = p
        else:
            bad = p
        if ok is not None and bad is not None and ok / bad <= CLOSE:
            break
        p = math.sqrt(ok * bad) if ok is not None and bad is not None else (p / 2 if bad is None else p * 2)
    spent, confirmed = 0.0, samples <= short
    while ok is not None and not confirmed and spent + samples * ok <= confirm_budget_s:
        spent += samples * ok
        if _try(res, loops, samples, ok, bus, rt_priority, tries, log) == 0:
            confirmed = True
        else:
            bad, ok = ok, ok * CLOSE
    ok = ok if confirmed else None
    return {"loops": loops, "samples": samples, "period_s": ok, "missed_at_s": bad, "tries": tries,
            "policy": sorted({q for t in tries for q in t["policy"]})}


def measure(samples: int = 10_000, loops=LOOPS, bus=(None, None), rt_priority=RT_PRIORITY,
            lockstep_samples: int = 2000, max_tries: int = 8, confirm_budget_s: float = 900.0) -> dict:
    """Shortest miss-free periods for each of ``loops`` and the 1-loop lockstep sample time, one run."""
    res = _design()
    base = lockstep_sample_s(res, 1, lockstep_samples, bus, rt_priority)
    out = {}
    for n in loops:
        start = 2.0 * lockstep_sample_s(res, n, max(200, lockstep_samples // n), bus, rt_priority)
        out[n] = shortest_period(res, n, samples, start, bus, rt_priority, max_tries,
                                 confirm_budget_s=confirm_budget_s)
    return {"lockstep_sample_s": base, "shortest": out, "samples": samples, "bus": _bus(*bus)[0]}


def rows_from(m: dict) -> list[dict]:
    """1 loop against its lockstep sample time; 4 and 16 loops against 1 loop (same run)."""
    sh, n = m["shortest"], m["samples"]
    out = []
    one = sh.get(1, {}).get("period_s")
    for loops, r in sh.items():
        if r["period_s"] is None:
            print(f"warning: bench_realtime: no miss-free period found for {loops} loop(s) in {len(r['tries'])} tries",
                  file=sys.stderr)
            continue
        name = f"shortest miss-free real-time period, {loops} loop{'s' if loops > 1 else ''} on one bus"
        how = f"{n} samples, {m['bus']}, {'/'.join(r['policy'])}"
        if loops == 1:
            out.append(row(name, r["period_s"], m["lockstep_sample_s"], f"lockstep sample time, 1 loop ({how})"))
        elif one:
            out.append(row(name, r["period_s"], one, f"the same with 1 loop ({how})"))
    return out


def rows(samples: int = 10_000, max_tries: int = 8, lockstep_samples: int = 2000,
         confirm_budget_s: float = 900.0) -> list[dict]:
    """The rows for ``python -m bench``."""
    return rows_from(measure(samples, max_tries=max_tries, lockstep_samples=lockstep_samples,
                             confirm_budget_s=confirm_budget_s))


__all__ = ["measure", "rows", "rows_from", "run_once", "shortest_period"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench_realtime", description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=10_000, help="samples per real-time try (default 10000)")
    p.add_argument("--loops", default="1,4,16", help="loop counts (default 1,4,16)")
    p.add_argument("--rt-priority", type=int, default=RT_PRIORITY, metavar="P",
                   help=f"SCHED_FIFO priority where allowed, 0: none (default {RT_PRIORITY})")
    p.add_argument("--max-tries", type=int, default=8, help="bracketing runs per loop count at most (default 8)")
    p.add_argument("--budget", type=float, default=900.0, metavar="S",
                   help="real time for the confirmation runs per loop count at most (default 900)")
    p.add_argument("-i", "--interface", default=None)
    p.add_argument("-c", "--channel", default=None)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    m = measure(args.samples, [int(x) for x in args.loops.split(",")], (args.interface, args.channel),
                args.rt_priority or None, max_tries=args.max_tries, confirm_budget_s=args.budget)
    print(f"bus {m['bus']}, {args.samples} samples per try, lockstep sample time (1 loop) "
          f"{m['lockstep_sample_s'] * 1e6:.0f} us; took {time.perf_counter() - t0:.0f} s")
    print(f"{'loops':>5}  {'shortest miss-free':>18}  {'missed at':>10}  policy")
    m = dict(m)
    for n, r in m["shortest"].items():
        ok = f"{r['period_s'] * 1e3:.3g} ms" if r["period_s"] else "none"
        bad = f"{r['missed_at_s'] * 1e3:.3g} ms" if r["missed_at_s"] else "-"
        print(f"{n:>5}  {ok:>18}  {bad:>10}  {', '.join(r['policy'])}")
    print()
    print_table(rows_from(m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
