"""Run the fault campaign and print one table: row, cases, failures, what was lost, verdict.

    python -m faults [--quick] [--json | --markdown] [--rows 1,2,...] [--vm] [--json-out FILE]

Rows 3-5 (processes on SocketCAN) run here when vcan0 is up (inside the VM, or natively), through
``scripts/vcan-vm.sh`` with ``--vm``, and are skipped otherwise. Exit status 0 only when every
row that ran is green; 2 for flags that cannot be used.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time

from .harness import ROOT
from .record import ERROR, SKIP, Result, machine, markdown_table, text_table

# row -> (module, title); the rows of VM_ROWS need SocketCAN vcan0 and OS processes
ROWS = {1: ("fuzz", "CAN fuzz"), 2: ("outage", "ADC outage"), 3: ("vmrows", "plant I/O node killed, restarted"),
        4: ("vmrows", "unit killed, restarted from its store"), 5: ("vmrows", "vcan0 down, then up, under load"),
        6: ("midpush", "killed mid-push"), 7: ("badsets", "bad gain sets over Zenoh, and a flood"),
        8: ("persist", "persistence under kill -9"), 9: ("txfull", "transmit queue full"),
        10: ("soak", "soak: 4 loops in real time"), 11: ("replaylog", "field-log replay"),
        12: ("firmware_rows", "C unit (host build): CAN fuzz and ADC outage")}
VM_ROWS = (3, 4, 5)


def parse_rows(text: str) -> list:
    try:
        rows = sorted({int(t) for t in text.split(",") if t.strip()})
    except ValueError:
        rows = []
    if not rows or any(r not in ROWS for r in rows):
        raise ValueError(f"--rows: expected row numbers 1..{len(ROWS)} separated by commas, found {text!r}")
    return rows


def run_one(row: int, quick: bool) -> Result:
    """Run one row here; an exception becomes an ERROR result naming it."""
    module, title = ROWS[row]
    t0 = time.perf_counter()
    try:
        mod = importlib.import_module(f"faults.{module}")
        res = mod.run_row(row, quick) if row in VM_ROWS else mod.run(quick)
    except Exception as exc:                    # a row that cannot run is reported, the others go on
        res = Result(row, title, verdict=ERROR, notes=[f"{type(exc).__name__}: {exc}"[:300]])
    res.seconds = time.perf_counter() - t0
    if row in VM_ROWS:
        res.where = "vm" if os.environ.get("VCAN_VM") else "native (vcan0)"
    return res


def run_in_vm(rows: list, quick: bool, log=sys.stderr) -> list:
    """Run ``rows`` inside the VM of scripts/vcan-vm.sh; their results, or ERROR results saying why not."""
    with tempfile.TemporaryDirectory(prefix="faults-vm-", dir=ROOT) as tmp:
        out = os.path.join(tmp, "vm.json")
        cmd = [os.path.join(ROOT, "scripts", "vcan-vm.sh"), "--rwdir", tmp, "--", sys.executable, "-m", "faults",
               "--rows", ",".join(map(str, rows)), "--json-out", out] + (["--quick"] if quick else [])
        env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
        env["VCAN_VM_TIMEOUT"] = env.get("VCAN_VM_TIMEOUT", "1800")
        proc = subprocess.run(cmd, cwd=ROOT, env=env, stdout=log, stderr=log)
        if os.path.exists(out):
            with open(out) as fh:
                return [Result.from_dict(d) for d in json.load(fh)]
    why = f"scripts/vcan-vm.sh exited {proc.returncode} without results (its stderr says why)"
    return [Result(r, ROWS[r][1], verdict=ERROR, notes=[why], where="vm") for r in rows]


def campaign(rows: list, quick: bool, vm: bool, log=sys.stderr) -> list:
    from .vmrows import vcan_up
    results, in_vm = [], []
    for row in rows:
        if row in VM_ROWS and not vcan_up():
            if vm:
                in_vm.append(row)
            else:
                results.append(Result(row, ROWS[row][1], verdict=SKIP, where="-",
                                      notes=["needs SocketCAN vcan0 and processes: --vm runs it in a VM"]))
            continue
        res = run_one(row, quick)
        print(f"faults: row {row} {res.verdict} in {res.seconds:.1f} s", file=log, flush=True)
        results.append(res)
    if in_vm:
        print(f"faults: rows {in_vm} in the VM (scripts/vcan-vm.sh) ...", file=log, flush=True)
        results += run_in_vm(in_vm, quick, log)
    return sorted(results, key=lambda r: r.row)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m faults", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer cases and a 10 s soak (the CI run)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the results as a JSON list")
    out.add_argument("--markdown", action="store_true", help="print a Markdown table (docs/reliability.md)")
    p.add_argument("--rows", default=None, metavar="1,2,...", help="run these rows only (default: all)")
    p.add_argument("--vm", action="store_true", help="run rows 3-5 inside the VM of scripts/vcan-vm.sh")
    p.add_argument("--json-out", metavar="FILE", default=None, help="also write the results as JSON to FILE")
    args = p.parse_args(argv)
    try:
        rows = parse_rows(args.rows) if args.rows is not None else list(ROWS)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"faults: {machine()}{' (quick)' if args.quick else ''}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    results = campaign(rows, args.quick, args.vm)
    print(f"faults: all took {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    if args.json_out:
        with open(args.json_out, "w") as fh:
            json.dump([r.to_dict() for r in results], fh, indent=1)
    if args.json:
        print(json.dumps([r.to_dict() for r in results], indent=1))
    elif args.markdown:
        print(f"Machine: {machine()}.\n\n" + markdown_table(results))
    else:
        print(f"machine: {machine()}\n" + text_table(results))
    ran = [r for r in results if r.verdict != SKIP]
    return 0 if ran and all(r.green for r in ran) else 1


if __name__ == "__main__":
    sys.exit(main())
