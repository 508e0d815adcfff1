"""Run every benchmark and print one table of same-run ratios.

    python -m bench [--quick] [--json | --markdown]

Rows: a full design vs a bare scipy DARE (``bench_design``), the local unit's integer step vs
the float reference step (``bench_step``), ADC-in to DAC-out latency vs a bare python-can echo
on the same bus and lockstep loop-samples per second for 4 and 16 loops on one bus vs 1 loop,
on the project's vbus and on python-can's virtual bus (``bench_can_latency``), the shortest
real-time period with no deadline miss for 1, 4 and 16 loops (``bench_realtime``: minutes, as it
runs real time), push-to-ack vs a bare Zenoh round trip, median and p99, and a push to 16 units
at once vs a push to one (``bench_push``, on a free loopback port), identification vs a bare
``least_squares`` (``bench_identify``), and the firmware's step on the emulated M0 and on the host,
and the rig with the unit as firmware in QEMU vs the Python unit (``bench_firmware``), and
``supervisor tune --sim``'s tune-to-push wall time in lockstep vs the identification alone
(``bench_tune``). Every figure is a ratio to a baseline measured in
the same run, so the table does not depend on how fast the machine is; the machine is named
anyway. ``--quick`` takes fewer repeats (a smoke test: the ratios are noisier). The time each
benchmark took goes to stderr.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from bench import bench_can_latency, bench_design, bench_firmware, bench_identify, bench_push, bench_realtime, \
    bench_step, bench_tune
from bench.common import machine, markdown_table, print_table

# (module, keyword arguments for its rows()): full run, --quick run
PLAN = [
    (bench_design, {"repeat": 30}, {"repeat": 5}),
    (bench_step, {"samples": 40000}, {"samples": 4000}),
    (bench_can_latency, {"rounds": 2000, "steps": 300, "cycles": 5}, {"rounds": 200, "steps": 40, "cycles": 1}),
    (bench_realtime, {"samples": 10_000, "max_tries": 6}, {"samples": 100, "max_tries": 6, "lockstep_samples": 200}),
    (bench_identify, {"repeat": 10}, {"repeat": 2}),
    (bench_firmware, {"steps": 20, "samples": 20000, "blocks": 20, "bus_samples": 300},
     {"steps": 5, "samples": 2000, "blocks": 4, "bus_samples": 60}),
    (bench_push, {"pushes": 1000}, {"pushes": 100, "fanout_rounds": 4}),   # Zenoh last: its sessions leave threads
    (bench_tune, {"repeat": 5}, {"repeat": 2}),                            # Zenoh too: after the push latencies
]


def run_all(quick: bool = False, log=sys.stderr) -> list[dict]:
    rows = []
    for module, full, fast in PLAN:
        name = module.__name__.rsplit(".", 1)[-1]
        t0 = time.perf_counter()
        rows.extend(module.rows(**(fast if quick else full)))
        print(f"bench: {name} took {time.perf_counter() - t0:.1f} s", file=log, flush=True)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats (a smoke test, about a minute)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the rows as a JSON list")
    out.add_argument("--markdown", action="store_true", help="print a Markdown table (for docs/performance.md)")
    args = p.parse_args(argv)
    print(f"bench: {machine()}{' (quick)' if args.quick else ''}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    rows = run_all(args.quick)
    print(f"bench: all took {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
    elif args.markdown:
        print(markdown_table(rows), end="")
    else:
        print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
