"""The shortest real-time sample period with no deadline miss, for 1, 4 and 16 loops on one bus.

    python -m bench.bench_realtime [--samples N] [--loops 1,4,16] [--rt-priority P] [-i IFACE -c CHANNEL]
    python -m bench.bench_realtime --compare MS [--loops 16] [--samples N] [--rounds R]
    python -m bench.bench_realtime --grid MS,MS,... [--loops 1,4,16] [--samples N] [-i IFACE -c CHANNEL]

Each try is a real-time run of the rig (:func:`supervisor.rig.run`: the paper's r = 1 design,
one plant I/O node, N units, no Zenoh) of ``--samples`` samples; it fails on a deadline miss (a
DAC frame after the next SYNC, or none, by the bus timestamps: ``timing.deadline_misses``) or a
slip (a SYNC a whole period late, the plant node itself held up: ``plant.slipped``). The search
starts at twice the lockstep sample time of the same loops and halves the period while a run
is miss-free, doubles it after a miss, then bisects (geometrically) until the last miss-free
period is within 25 % of the last missed one, in runs of 1,000 samples; the period found is then
confirmed with the full ``--samples`` (raised by 25 % after a miss). Bus: the project's in-process
``vbus`` (threads of this process) unless ``-i/-c`` say otherwise; with SocketCAN the units and
the plant run as processes. The loops run under SCHED_FIFO (``--rt-priority``, default 10; 0 for
none) where the OS allows it, and every try says which policy it got: on a shared machine the
other processes otherwise set the pace. In process, one thread serves every unit
(``RigConfig.dispatcher``) and the plant node moves its SYNC grid after a stall instead of
sending the SYNCs it owes back to back (``RigConfig.slip``); ``--thread-per-unit`` and
``--catch-up`` give the rig's defaults instead. Every try prints the CPU time the hypervisor
took meanwhile (``steal``, ``/proc/stat``) and the load average.

``--compare MS`` runs, at that one period and interleaved (``--rounds`` times), the rig's
default arrangement, then with the dispatcher, then with the dispatcher and slip, and prints
the misses and the p99 response of each: what each change buys, in one run. ``--grid`` tries
only the periods given, shortest first, one run of ``--samples`` each, and stops at the first
miss-free one (for the VM, where every try starts its processes again and Python is ~20 times
slower: coarse periods, fewer samples). With SocketCAN the units and the plant run as
processes: the dispatcher and slip are in-process knobs and do not apply there.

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


FAST = {"dispatcher": True, "slip": True}         # the rig's real-time knobs this bench uses by default
VARIANTS = (("thread per unit, catch-up", {}), ("dispatcher, catch-up", {"dispatcher": True}),
            ("dispatcher, slip", FAST))


def run_once(res, loops: int, samples: int, period_s, bus, rt_priority=None, knobs=None) -> dict:
    """One rig run; ``period_s`` None: lockstep; ``knobs``: RigConfig fields (default :data:`FAST`).

    Returns its timing, aggregate, the steal time meanwhile and the 1-minute load average after.
    """
    from supervisor import rig
    cfg = rig.RigConfig(steps=samples, bus=_bus(*bus), loops=loops, period_s=period_s, rt_priority=rt_priority,
                        timeout_s=max(120.0, 20.0 * samples * (period_s or 0.001)),
                        **(FAST if knobs is None else knobs))
    before = steal_s()
    report = rig.run(res, cfg)
    after = steal_s()
    return {"misses": report["timing"]["deadline_misses"], "timing": report["timing"],
            "loop_samples_per_s": report["aggregate"]["loop_samples_per_s"], "exact": report["exact"],
            "steal_s": None if before is None or after is None else after - before,
            "load": os.getloadavg()[0], "slipped": report["plant"].get("slipped", 0)}


def lockstep_sample_s(res, loops: int, samples: int, bus, rt_priority=None, knobs=None) -> float:
    """Seconds per lockstep sample of ``loops`` loops (bus timestamps)."""
    got = run_once(res, loops, samples, None, bus, rt_priority, knobs)
    return loops / got["loop_samples_per_s"]


def _describe(got: dict) -> str:
    sync, resp = got["timing"]["sync_period_s"], got["timing"]["response_s"]
    steal = "" if got["steal_s"] is None else f", {got['steal_s'] * 1e3:.0f} ms stolen by the host"
    return (f"{got['misses']} misses (response p99 {resp['p99'] * 1e3:.3g} ms; SYNC period p99 "
            f"{sync['p99'] * 1e3:.3g} ms, max {sync['max'] * 1e3:.3g} ms; {got['slipped']} slips{steal}; "
            f"load {got['load']:.2f}; {', '.join(got['timing']['policy'])})")


def _try(res, loops, samples, p, bus, rt_priority, tries, log, knobs=None) -> int:
    """One try, noted in ``tries``; returns its failures: deadline misses plus slips."""
    got = run_once(res, loops, samples, p, bus, rt_priority, knobs)
    sync = got["timing"]["sync_period_s"]
    tries.append({"period_s": p, "samples": samples, "misses": got["misses"], "slipped": got["slipped"],
                  "policy": got["timing"]["policy"],
                  "sync_period_max_s": sync["max"], "response_p99_s": got["timing"]["response_s"]["p99"],
                  "steal_s": got["steal_s"], "load": got["load"]})
    print(f"bench_realtime: {loops} loop(s) at {p * 1e3:.3g} ms, {samples} samples: {_describe(got)}",
          file=log, flush=True)
    return got["misses"] + got["slipped"]


def shortest_period(res, loops: int, samples: int, start_s: float, bus, rt_priority=None, max_tries: int = 8,
                    log=sys.stderr, bracket_samples: int = 1000, confirm_budget_s: float = 900.0,
                    knobs=None) -> dict:
    """Search the shortest miss-free period (see the module text); returns it, the last miss and the tries.

    The period is bracketed with runs of ``bracket_samples`` samples, then confirmed with ``samples``
    samples, raised by 25 % after each confirmation run that missed, while the confirmation runs
    stay within ``confirm_budget_s`` of real time in all.
    """
    ok, bad, p, tries = None, None, start_s, []
    short = min(samples, bracket_samples)
    for _ in range(max_tries):
        if _try(res, loops, short, p, bus, rt_priority, tries, log, knobs) == 0:
            ok = p
        else:
            bad = p
        if ok is not None and bad is not None and ok / bad <= CLOSE:
            break
        p = math.sqrt(ok * bad) if ok is not None and bad is not None else (p / 2 if bad is None else p * 2)
    bracket, spent, confirmed = ok, 0.0, samples <= short
    while ok is not None and not confirmed and spent + samples * ok <= confirm_budget_s:
        spent += samples * ok
        if _try(res, loops, samples, ok, bus, rt_priority, tries, log, knobs) == 0:
            confirmed = True
        else:
            bad, ok = ok, ok * CLOSE
    ok = ok if confirmed else None
    return {"loops": loops, "samples": samples, "period_s": ok, "missed_at_s": bad, "tries": tries,
            "bracket_samples": short, "bracket_period_s": bracket,
            "policy": sorted({q for t in tries for q in t["policy"]})}


def measure(samples: int = 10_000, loops=LOOPS, bus=(None, None), rt_priority=RT_PRIORITY,
            lockstep_samples: int = 2000, max_tries: int = 8, confirm_budget_s: float = 900.0, knobs=None) -> dict:
    """Shortest miss-free periods for each of ``loops`` and the 1-loop lockstep sample time, one run."""
    res = _design()
    base = lockstep_sample_s(res, 1, lockstep_samples, bus, rt_priority, knobs)
    out, steal0, t0 = {}, steal_s(), time.perf_counter()
    for n in loops:
        start = 2.0 * lockstep_sample_s(res, n, max(200, lockstep_samples // n), bus, rt_priority, knobs)
        out[n] = shortest_period(res, n, samples, start, bus, rt_priority, max_tries,
                                 confirm_budget_s=confirm_budget_s, knobs=knobs)
    steal1 = steal_s()
    return {"lockstep_sample_s": base, "shortest": out, "samples": samples, "bus": _bus(*bus)[0],
            "knobs": dict(FAST if knobs is None else knobs), "seconds": time.perf_counter() - t0,
            "steal_s": None if steal0 is None or steal1 is None else steal1 - steal0}


def grid(periods_s, loops=LOOPS, samples: int = 1000, bus=(None, None), rt_priority=RT_PRIORITY,
         knobs=None, log=sys.stderr) -> dict:
    """For each of ``loops``: the first of ``periods_s`` (tried shortest first) with no miss in ``samples``."""
    res, out = _design(), {}
    for n in loops:
        tries, found = [], None
        for p in sorted(periods_s):
            if _try(res, n, samples, p, bus, rt_priority, tries, log, knobs) == 0:
                found = p
                break
        out[n] = {"loops": n, "samples": samples, "period_s": found, "tries": tries,
                  "policy": sorted({q for t in tries for q in t["policy"]})}
    return out


def compare(period_s: float, loops: int = 16, samples: int = 3000, rounds: int = 2, bus=(None, None),
            rt_priority=RT_PRIORITY, variants=VARIANTS, log=sys.stderr) -> list[dict]:
    """Each of ``variants`` (name, RigConfig knobs) at one period, interleaved ``rounds`` times.

    Returns one entry per run: the variant, misses, p50/p99 response, steal and load.
    """
    res, out = _design(), []
    for r in range(rounds):
        for name, knobs in variants:
            got = run_once(res, loops, samples, period_s, bus, rt_priority, knobs)
            resp = got["timing"]["response_s"]
            out.append({"variant": name, "round": r, "misses": got["misses"], "slipped": got["slipped"],
                        "response_p50_s": resp["p50"],
                        "response_p99_s": resp["p99"], "steal_s": got["steal_s"], "load": got["load"]})
            print(f"bench_realtime: {name}, {loops} loop(s) at {period_s * 1e3:.3g} ms, {samples} samples: "
                  f"{_describe(got)}", file=log, flush=True)
    return out


def _level(r: dict, full: bool) -> tuple:
    """(period, samples) of a search result: the confirmed one if ``full``, else the bracketing one."""
    return (r["period_s"], r["samples"]) if full else (r.get("bracket_period_s"), r.get("bracket_samples"))


def rows_from(m: dict) -> list[dict]:
    """1 loop against its lockstep sample time; 4 and 16 loops against 1 loop (same run).

    Where some loop count has no period miss-free over all the samples, every row gives the
    bracketing figures (1,000 samples) instead, and says so: the ratios compare like with like.
    """
    sh = m["shortest"]
    full = all(r["period_s"] is not None for r in sh.values())
    out = []
    one = _level(sh[1], full)[0] if 1 in sh else None
    for loops, r in sh.items():
        period, n = _level(r, full)
        if period is None:
            print(f"warning: bench_realtime: no miss-free period found for {loops} loop(s) in {len(r['tries'])} tries",
                  file=sys.stderr)
            continue
        name = f"shortest miss-free real-time period, {loops} loop{'s' if loops > 1 else ''} on one bus"
        short = "" if full else f"; none over {m['samples']} samples for some loop count"
        how = f"{n} samples{short}, {m['bus']}, {'/'.join(r['policy'])}"
        if loops == 1:
            out.append(row(name, period, m["lockstep_sample_s"], f"lockstep sample time, 1 loop ({how})"))
        elif one:
            out.append(row(name, period, one, f"the same with 1 loop ({how})"))
    return out


def rows(samples: int = 10_000, max_tries: int = 8, lockstep_samples: int = 2000,
         confirm_budget_s: float = 900.0) -> list[dict]:
    """The rows for ``python -m bench``."""
    return rows_from(measure(samples, max_tries=max_tries, lockstep_samples=lockstep_samples,
                             confirm_budget_s=confirm_budget_s))


__all__ = ["FAST", "VARIANTS", "compare", "grid", "measure", "rows", "rows_from", "run_once", "shortest_period"]


def _print_search(m: dict, samples: int) -> None:
    steal = "" if m["steal_s"] is None else f", {m['steal_s']:.1f} s stolen by the host"
    print(f"bus {m['bus']} ({', '.join(f'{k}={v}' for k, v in m['knobs'].items()) or 'rig defaults'}), "
          f"{samples} samples per try, lockstep sample time (1 loop) {m['lockstep_sample_s'] * 1e6:.0f} us; "
          f"took {m['seconds']:.0f} s{steal}; load {os.getloadavg()[0]:.2f}")
    print(f"{'loops':>5}  {'shortest miss-free':>18}  {'missed at':>10}  policy")
    for n, r in m["shortest"].items():
        ok = f"{r['period_s'] * 1e3:.3g} ms" if r["period_s"] else "none"
        bad = f"{r['missed_at_s'] * 1e3:.3g} ms" if r["missed_at_s"] else "-"
        print(f"{n:>5}  {ok:>18}  {bad:>10}  {', '.join(r['policy'])}")
    print()
    print_table(rows_from(m))


def _joined(values, fmt: str) -> str:
    return "/".join("-" if v is None else format(v, fmt) for v in values)


def _print_compare(runs: list) -> None:
    print(f"{'arrangement':<28} {'misses':>14} {'slips':>8} {'response p99, ms':>24} {'host steal, ms':>18}")
    for name, _ in VARIANTS:
        mine = [r for r in runs if r["variant"] == name]
        if mine:
            print(f"{name:<28} {_joined((r['misses'] for r in mine), 'd'):>14} "
                  f"{_joined((r['slipped'] for r in mine), 'd'):>8} "
                  f"{_joined((r['response_p99_s'] * 1e3 for r in mine), '.2f'):>24} "
                  f"{_joined((None if r['steal_s'] is None else r['steal_s'] * 1e3 for r in mine), '.0f'):>18}")


def _print_grid(out: dict) -> None:
    print(f"{'loops':>5}  {'samples':>7}  {'first miss-free':>15}  tries (period: misses)")
    for n, r in out.items():
        ok = f"{r['period_s'] * 1e3:.4g} ms" if r["period_s"] else "none"
        tries = ", ".join(f"{t['period_s'] * 1e3:.4g} ms: {t['misses']}" + (f"+{t['slipped']} slips" if t["slipped"]
                          else "") for t in r["tries"])
        print(f"{n:>5}  {r['samples']:>7}  {ok:>15}  {tries}; {', '.join(r['policy'])}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench_realtime", description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=None, help="samples per real-time try (default 10000; "
                   "--compare: 3000)")
    p.add_argument("--loops", default=None, help="loop counts (default 1,4,16; --compare: 16)")
    p.add_argument("--rt-priority", type=int, default=RT_PRIORITY, metavar="P",
                   help=f"SCHED_FIFO priority where allowed, 0: none (default {RT_PRIORITY})")
    p.add_argument("--max-tries", type=int, default=8, help="bracketing runs per loop count at most (default 8)")
    p.add_argument("--budget", type=float, default=900.0, metavar="S",
                   help="real time for the confirmation runs per loop count at most (default 900)")
    p.add_argument("--thread-per-unit", action="store_true", help="a thread per unit (the rig's default)")
    p.add_argument("--catch-up", action="store_true", help="owed SYNCs back to back after a stall (the rig's default)")
    p.add_argument("--compare", type=float, default=None, metavar="MS",
                   help="compare the arrangements at this period instead of searching")
    p.add_argument("--rounds", type=int, default=2, help="--compare: rounds of interleaved runs (default 2)")
    p.add_argument("--grid", default=None, metavar="MS,MS,...",
                   help="try only these periods, shortest first, one run each (default --samples 1000)")
    p.add_argument("-i", "--interface", default=None)
    p.add_argument("-c", "--channel", default=None)
    args = p.parse_args(argv)
    bus, prio = (args.interface, args.channel), args.rt_priority or None
    if args.compare is not None:
        _print_compare(compare(args.compare / 1e3, int(args.loops or 16), args.samples or 3000, args.rounds, bus, prio))
        return 0
    knobs = {"dispatcher": not args.thread_per_unit, "slip": not args.catch_up}
    if args.grid is not None:
        _print_grid(grid([float(x) / 1e3 for x in args.grid.split(",")], [int(x) for x in (args.loops or "1,4,16")
                         .split(",")], args.samples or 1000, bus, prio, knobs))
        return 0
    samples = args.samples or 10_000
    m = measure(samples, [int(x) for x in (args.loops or "1,4,16").split(",")], bus, prio,
                max_tries=args.max_tries, confirm_budget_s=args.budget, knobs=knobs)
    _print_search(m, samples)
    return 0


if __name__ == "__main__":
    sys.exit(main())
