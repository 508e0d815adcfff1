"""``supervisor demo``: the paper's experiment end to end, on CAN, with a live push over Zenoh.

Designs the paper's two cases (r = 1, alpha = 0 and r = 0.2, alpha = 0.8), runs plant-sim and
local-unit on the best bus available (SocketCAN vcan0 when it is up, else the project's
in-process vbus), steps the set-point to 1, pushes the disk design over Zenoh, steps
the set-point again, and ends with a metrics table per phase, the trace, the bus log and a
figure. The bus trace is checked against the supervisor's integer simulation (``exact``).
``--tune`` first tunes a unit against the same plant, which only the plant reads
(:mod:`supervisor.cli.demo_tune`), and runs the phases with the tuned set in place of the
r = 1, alpha = 0 design.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import replace

import numpy as np

from fieldbus.cliargs import add_zenoh_args

from .. import busload, rig
from . import demo_tune
from .bench import change_line
from .common import USER_ERRORS, add_design_args, add_rig_bus_args, error, spec_from_args, subcommand_main, \
    zenoh_from_args

PHASES = ("step to {y1:g} at 0, design r=1 alpha=0", "push r=0.2 alpha=0.8 at {push}, set-point held",
          "step to {y2:g} at {step2}, design r=0.2 alpha=0.8")
COLUMNS = (("rise_time_s", "rise [s]"), ("settling_time_s", "settling 2 % [s]"), ("overshoot_pct", "overshoot [%]"),
           ("oscillations", "oscillations"), ("J", "J"), ("faults", "faults"))


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="the paper's experiment end to end (CAN + a live Zenoh push)",
                       description=__doc__.splitlines()[0])
    g = p.add_argument_group("demo")
    g.add_argument("--out", default="demo-out", metavar="DIR", help="trace, bus log, table, figure (default demo-out)")
    g.add_argument("--steps", type=int, default=100, help="samples (default 100)")
    g.add_argument("--push-at", type=int, default=30, metavar="SAMPLE", help="push the disk design here (default 30)")
    g.add_argument("--second-step-at", type=int, default=40, metavar="SAMPLE", help="second step (default 40)")
    g.add_argument("--setpoints", type=float, nargs=2, default=(1.0, 1.5), metavar=("Y1", "Y2"),
                   help="the two set-points (default 1 1.5)")
    g.add_argument("--real-time", action="store_true", help="real time (default: lockstep, as fast as the bus)")
    g.add_argument("--period", type=float, default=0.05, metavar="S", help="real-time sample period (default 0.05)")
    add_rig_bus_args(g)
    g.add_argument("--firmware", metavar="ELF", default=None,
                   help="run the unit as this M0 image (firmware/build/unit-m0.elf) in QEMU, bridged over SLCAN")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    demo_tune.add_args(g)
    add_zenoh_args(g, no_zenoh=True)
    add_design_args(p)
    p.set_defaults(func=run)
    return p


class Progress:
    """A progress bar on stderr (a line per quarter when stderr is not a terminal)."""

    def __init__(self, enabled: bool, width: int = 40):
        self.enabled, self.width, self.tty, self.last = enabled, width, sys.stderr.isatty(), -1

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or done == self.last:
            return
        self.last = done
        if self.tty:
            n = self.width * done // max(total, 1)
            sys.stderr.write(f"\r  [{'#' * n}{'.' * (self.width - n)}] {done}/{total} samples")
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif done * 4 // max(total, 1) != (done - 1) * 4 // max(total, 1):
            print(f"  {done}/{total} samples", file=sys.stderr, flush=True)


def _trace(report: dict) -> dict:
    u = np.array([np.nan if v is None else v for v in report["u"]])
    return {"y": np.array([np.nan if v is None else v for v in report["y"]]), "y0": np.array(report["y0"]),
            "du": np.diff(u, prepend=0.0), "t_s": np.arange(len(u), dtype=float)}


def phase_table(report: dict, bounds, dt_s: float) -> list[dict]:
    """Metrics per phase [start, stop) of the bus trace (``supervisor.simulate.phase_metrics``)."""
    from ..simulate import phase_metrics
    tr, rows = _trace(report), []
    faulty = report["faulty_samples"]
    for name, (start, stop) in bounds:
        m = phase_metrics(tr, start, stop, dt_s=dt_s)
        m["faults"] = int(faulty[stop - 1] - (faulty[start - 1] if start else 0))
        rows.append({"phase": name, "samples": [start, stop], **m})
    return rows


def _jsonable(v):
    """NaN -> null, +-inf -> "inf"/"-inf" (strict JSON), recursively."""
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else ("never" if math.isinf(v) else f"{v:.3g}")
    return str(v)


def markdown_table(rows) -> str:
    head = "| phase | " + " | ".join(h for _, h in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]
    lines += ["| " + r["phase"] + " | " + " | ".join(_fmt(r[k]) for k, _ in COLUMNS) + " |" for r in rows]
    return "\n".join(lines)


def _designs(args, spec):
    """(first design, disk design, the tuning phase or None, the plant file or None)."""
    from ..pipeline import build            # scipy: imported when a design is run
    if not args.tune:
        return build(replace(spec, r=1.0, alpha=0.0, version=1)), build(replace(spec, r=0.2, alpha=0.8, version=2)), \
            None, None
    phase = demo_tune.run_phase(args, spec)
    for line in demo_tune.lines(phase):
        print(line)
    first = phase.tuned.result
    return first, build(replace(spec, r=0.2, alpha=0.8, version=first.gainset.version + 1)), phase, phase.plant_path


def run(args) -> int:
    from ..plot import plot_demo
    from ..experiment import ExperimentError
    from ..tuner import TuneError
    if not 0 < args.push_at <= args.second_step_at < args.steps:
        return error(f"demo: expected 0 < --push-at <= --second-step-at < --steps, found "
                     f"{args.push_at}, {args.second_step_at}, {args.steps}")
    y1, y2 = args.setpoints
    try:
        os.makedirs(args.out, exist_ok=True)
        spec = spec_from_args(args)
        free, disk, tuned, plant = _designs(args, spec)
        cfg = rig.RigConfig(steps=args.steps, bus=rig.choose_bus(args.interface, args.channel), setpoint=y1,
                            period_s=args.period if args.real_time else None, log=os.path.join(args.out, "bus.asc"),
                            zenoh=zenoh_from_args(args), pushes=[(args.push_at, disk.doc)],
                            setpoints=[(args.second_step_at, y2)], firmware=args.firmware, plant=plant)
        print(f"demo: bus {cfg.bus[0]} {cfg.bus[1]} ({rig.bus_note(cfg, args.interface is None)})", file=sys.stderr)
        load = rig.bus_load(free, cfg)
        warning = busload.check(load)
        print(f"demo: {load.describe()}", file=sys.stderr)
        if warning:
            print(warning, file=sys.stderr)
        report = rig.run(free, cfg, progress=Progress(not args.no_progress))
    except USER_ERRORS + (RuntimeError, ValueError, ExperimentError, TuneError) as exc:
        return error(exc)
    dt = float(free.model.dt_s)
    first = f"tuned r={free.design.r:.3g} alpha={free.design.alpha:.3g}" if tuned else "r=1 alpha=0"
    names = [p.replace("r=1 alpha=0", first).format(y1=y1, y2=y2, push=args.push_at, step2=args.second_step_at)
             for p in PHASES]
    bounds = [(0, args.push_at), (args.push_at, args.second_step_at), (args.second_step_at, args.steps)]
    rows = phase_table(report, [(n, b) for n, b in zip(names, bounds) if b[0] < b[1]], dt)
    rig.write_trace(os.path.join(args.out, "trace.csv"), report)
    plot_demo(os.path.join(args.out, "demo.png"), report, [free.design, disk.design],
              [free.observer_poles, disk.observer_poles], [c["applied_at"] for c in report["changes"]
                                                            if c["kind"] == "gainset" and c["ok"]], dt,
              title="paper model (3.2): set-point steps, disk design pushed over Zenoh mid-run"
              + (" (first: the tuned set)" if tuned else ""))
    table = markdown_table(rows)
    summary = {"bus": report["bus"], "processes": report["processes"], "mode": report["mode"],
               "exact": report["exact"], "max_du_counts": report["max_du_counts"], "changes": report["changes"],
               "first_difference": report["first_difference"], "phases": rows, "faults": report["faults"],
               "timing": report["timing"], "bus_load": report["bus_load"],
               "K": {first: free.design.K.tolist(), "r=0.2 alpha=0.8": disk.design.K.tolist()}}
    if tuned:
        summary["tune"] = tuned.report
    if "firmware" in report:           # --firmware: the image's flash and RAM, as bench --json reports them
        summary["firmware"] = report["firmware"]
    with open(os.path.join(args.out, "metrics.md"), "w") as fh:
        fh.write(table + "\n")
    with open(os.path.join(args.out, "report.json"), "w") as fh:
        json.dump(_jsonable(summary), fh, indent=2)
    print(table)
    for c in report["changes"]:
        print(change_line(c))
    print(f"bus trace vs integer simulation: exact = {report['exact']} (max |du| {report['max_du_counts']} counts); "
          f"{report['processes']} process(es), {report['mode']}")
    print(f"wrote {args.out}/trace.csv, bus.asc, metrics.md, report.json, demo.png")
    return 0 if report["exact"] else 1


def main(argv=None) -> int:
    return subcommand_main("demo", argv)
