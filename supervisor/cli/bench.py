"""``supervisor bench``: design, then run the rig (plant, unit and a recorder on a CAN bus) and check the trace.

The rig is :mod:`supervisor.rig`: on SocketCAN ``plant-sim`` and ``local-unit`` run as
separate OS processes while this process records every ADC/DAC frame; on python-can's
``virtual`` bus (or with ``--inprocess``) the three run as threads of one process. The
DAC counts on the bus are compared with :func:`supervisor.intsim.simulate_integer`:
``exact`` and ``max_du_counts``. Exit status: 0 exact, 1 ran but not exact, 2 error
(``error: ...`` on stderr).
"""
from __future__ import annotations

import dataclasses
import json
import math
import sys

from contract import gainset as gsmod
from fieldbus.can_bus import BusConfigError
from fieldbus.cliargs import add_zenoh_args

from .. import rig
from .common import USER_ERRORS, add_design_args, add_rig_bus_args, error, spec_from_args, subcommand_main, \
    zenoh_from_args


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run the designed loop on CAN (plant-sim + local-unit) and check it",
                              description=__doc__.splitlines()[0])
    add_design_args(p)
    g = p.add_argument_group("bench")
    g.add_argument("--steps", type=int, default=60, help="samples (default 60)")
    g.add_argument("--setpoint", type=float, default=1.0, metavar="Y0", help="set-point step at 0 (default 1)")
    g.add_argument("--period", type=float, default=None, metavar="SECONDS", help="real time (default: lockstep)")
    add_rig_bus_args(g)
    g.add_argument("--trace", metavar="FILE.csv", default=None, help="write sample,y0,y,u,faults")
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.add_argument("--log", metavar="FILE", default=None, help="log every frame on the bus (can.Logger)")
    g.add_argument("--inprocess", action="store_true", help="run plant, unit and recorder in this one process")
    g.add_argument("--timeout", type=float, default=None, metavar="S", help="give up after S seconds")
    g = p.add_argument_group("live changes over Zenoh (applied at exactly that sample boundary)")
    g.add_argument("--push-at", nargs=2, action="append", default=[], metavar=("SAMPLE", "GAINSET.json"),
                   help="push this gain set so that SAMPLE is the first sample computed with it (repeatable)")
    g.add_argument("--setpoint-at", nargs=2, action="append", default=[], metavar=("SAMPLE", "Y0"),
                   help="change the set-point to Y0 from sample SAMPLE on, over Zenoh (repeatable)")
    add_zenoh_args(g, no_zenoh=True)
    p.set_defaults(func=run)


def parse_sample(text: str, flag: str) -> int:
    try:
        l = int(text)
    except ValueError:
        l = -1
    if l < 0:
        raise ValueError(f"{flag}: expected a sample number >= 0, found {text!r}")
    return l


def parse_float(text: str, flag: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise ValueError(f"{flag}: expected a finite number, found {text!r}")
    return v


def config_from_args(args) -> rig.RigConfig:
    """The rig flags as a RigConfig (the ``--push-at`` files are read here)."""
    pushes = [(parse_sample(l, "--push-at"), gsmod.load(path).doc) for l, path in args.push_at]
    setpoints = [(parse_sample(l, "--setpoint-at"), parse_float(y, "--setpoint-at")) for l, y in args.setpoint_at]
    cfg = rig.RigConfig(steps=args.steps, bus=rig.choose_bus(args.interface, args.channel), setpoint=args.setpoint,
                        inprocess=args.inprocess, period_s=args.period, log=args.log, timeout_s=args.timeout,
                        zenoh=zenoh_from_args(args), pushes=pushes, setpoints=setpoints)
    if cfg.bus[0] == "virtual":
        print(rig.bus_note(cfg, args.interface is None), file=sys.stderr)
    return cfg


def print_summary(report: dict) -> None:
    faults = {k: v for k, v in report["faults"].items() if v}
    bus = report["bus"]
    print(f"bench: {report['processes']} process(es) on {bus['interface']} {bus['channel']}, node {report['node']}, "
          f"{report['samples_recorded']}/{report['steps']} samples ({report['mode']})")
    print(f"exact vs simulate_integer: {report['exact']} (max |du| {report['max_du_counts']} counts)")
    print("metrics: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                  for k, v in report["metrics"].items()))
    print(f"faults: {faults or 'none'}")
    for c in report["changes"]:
        what = f"gain set v{c['version']}" if c["kind"] == "gainset" else f"set-point {c['y0']:g}"
        print(f"{what} for sample {c['sample']}: " + (f"applied at sample {c['applied_at']}" if c["ok"]
                                                      else f"REJECTED ({c['reason']}: {c['message']})"))


def run(args) -> int:
    from ..pipeline import build            # scipy: imported when a design is run
    try:
        cfg = config_from_args(args)
        spec = spec_from_args(args)
        if cfg.pushes and spec.version is None:
            spec = dataclasses.replace(spec, version=1)   # the bench's own first set: older than any designed before
        report = rig.run(build(spec), cfg)
        if args.trace:
            rig.write_trace(args.trace, report)
    except USER_ERRORS + (BusConfigError, RuntimeError, ValueError) as exc:
        return error(exc)
    if args.json:
        print(json.dumps(report))
    else:
        print_summary(report)
    return 0 if report["exact"] else 1


def main(argv=None) -> int:
    return subcommand_main("bench", argv)
