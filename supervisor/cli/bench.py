"""``supervisor bench``: design, then run the rig (plant, unit and a recorder on a CAN bus) and check the trace.

The rig is :mod:`supervisor.rig`: ``--loops N`` loops (nodes 1..N) share one bus and one
plant I/O node. On SocketCAN ``plant-sim`` and each ``local-unit`` run as separate OS
processes while this process records every frame; on an in-process bus (the project's
``vbus``, python-can's ``virtual``) or with ``--inprocess`` they run as threads of one process.
Each loop's DAC counts and versions on the bus are compared with its own
:func:`supervisor.intsim.simulate_integer` under the changes the unit acked (including a push
from another shell): ``exact``, ``max_du_counts``, ``first_difference``. ``timing`` comes from
the bus timestamps, ``bus_load`` from :mod:`supervisor.busload` (refused above 100 %, a warning
above 70 %). Exit status: 0 exact, 1 ran but not exact, 2 error (``error: ...`` on stderr).
"""
from __future__ import annotations

import dataclasses
import math
import sys

from contract import gainset as gsmod
from fieldbus.can_bus import BusConfigError
from fieldbus.cliargs import add_zenoh_args
from plant_sim.zoh import MAX_DELAY_SAMPLES

from .. import busload, rig
from .common import USER_ERRORS, add_design_args, add_rig_bus_args, error, json_text, spec_from_args, \
    subcommand_main, zenoh_from_args


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run the designed loop on CAN (plant-sim + local-unit) and check it",
                              description=__doc__.splitlines()[0])
    add_design_args(p)
    g = p.add_argument_group("bench")
    g.add_argument("--steps", type=int, default=60, help="samples (default 60)")
    g.add_argument("--setpoint", type=float, default=1.0, metavar="Y0", help="set-point step at 0 (default 1)")
    g.add_argument("--period", type=float, default=None, metavar="SECONDS", help="real time (default: lockstep)")
    g.add_argument("--loops", type=int, default=1, metavar="N",
                   help="loops on the bus, nodes --node .. --node+N-1, one plant I/O node for all (default 1)")
    g.add_argument("--deadline", type=float, default=None, metavar="S",
                   help="a DAC frame later than S after its SYNC is a deadline miss (default: the next SYNC)")
    g.add_argument("--bitrate", type=int, default=busload.DEFAULT_BITRATE, metavar="BIT/S",
                   help=f"bus bit rate for the load figure (default {busload.DEFAULT_BITRATE})")
    g.add_argument("--rt-priority", type=int, default=None, metavar="P",
                   help="run the loops under SCHED_FIFO priority P (1..99) where the OS allows it")
    add_rig_bus_args(g)
    g.add_argument("--trace", metavar="FILE.csv", default=None, help="write sample,y0,y,u,faults")
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.add_argument("--log", metavar="FILE", default=None, help="log every frame on the bus (can.Logger)")
    g.add_argument("--inprocess", action="store_true", help="run plant, unit and recorder in this one process")
    g.add_argument("--firmware", metavar="ELF", default=None,
                   help="run the unit as this M0 image (firmware/build/unit-m0.elf) in QEMU, bridged over SLCAN")
    g.add_argument("--timeout", type=float, default=None, metavar="S", help="give up after S seconds")
    g.add_argument("--plant", metavar="PATH.toml", default=None,
                   help="simulate this plant instead of the design model (a model-mismatch bench): A, B, C, dt or "
                        f"kind = \"sopdt\", any dead time up to {MAX_DELAY_SAMPLES} samples, the design's dt; 'exact' "
                        "checks against the integer simulation on it")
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
                        zenoh=zenoh_from_args(args), pushes=pushes, setpoints=setpoints, loops=args.loops,
                        response_deadline_s=args.deadline, bitrate=args.bitrate, rt_priority=args.rt_priority,
                        firmware=args.firmware, plant=args.plant)
    if cfg.bus[0] in rig.IN_PROCESS_BUSES:
        print(rig.bus_note(cfg, args.interface is None), file=sys.stderr)
    return cfg


def _ms(spread) -> str:
    return "-" if spread is None else f"p50 {spread['p50'] * 1e3:.3g} ms, p99 {spread['p99'] * 1e3:.3g} ms, " \
                                      f"max {spread['max'] * 1e3:.3g} ms"


def change_line(c: dict, with_node: bool = False) -> str:
    """One line for a change of the report (the rig's own or another supervisor's)."""
    what = f"gain set v{c['version']}" if c["kind"] == "gainset" else f"set-point {c['y0']:g}"
    who = f"node {c['node']}: " if with_node else ""
    if c.get("external"):
        return who + (f"{what} from another supervisor applied at sample {c['applied_at']}" if c["ok"]
                      else f"{c['kind']} from another supervisor REJECTED ({c['reason']}: {c['message']})")
    return who + f"{what} for sample {c['sample']}: " + (f"applied at sample {c['applied_at']}" if c["ok"]
                                                         else f"REJECTED ({c['reason']}: {c['message']})")


def print_summary(report: dict) -> None:
    faults = {k: v for k, v in report["faults"].items() if v}
    bus, t = report["bus"], report["timing"]
    print(f"bench: {report['processes']} process(es) on {bus['interface']} {bus['channel']}, node {report['node']}, "
          f"{report['samples_recorded']}/{report['steps']} samples ({report['mode']})")
    if report["plant"].get("path"):
        print(f"plant: {report['plant']['path']} ({report['plant']['kind']}), not the design model")
    print(f"exact vs simulate_integer: {report['exact']} (max |du| {report['max_du_counts']} counts)")
    if report["first_difference"]:
        print(f"first difference: {report['first_difference']}")
    print("metrics: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                  for k, v in report["metrics"].items()))
    print(f"faults: {faults or 'none'}")
    if len(report["loops"]) > 1:
        for lp in report["loops"]:
            bad = {k: v for k, v in lp["faults"].items() if v}
            print(f"  node {lp['node']:>3}: exact {lp['exact']}, max |du| {lp['max_du_counts']}, faults {bad or 'none'}")
        rate = report["aggregate"]["loop_samples_per_s"]
        print(f"loops: {len(report['loops'])}" + (f", {rate:.0f} loop-samples/s on the bus" if rate else ""))
    print(f"timing: SYNC period {_ms(t['sync_period_s'])}; response {_ms(t['response_s'])}; "
          f"deadline misses {t['deadline_misses']} ({', '.join(t['policy'])})")
    print(busload.BusLoad(**report["bus_load"]).describe())
    for c in report["changes"]:
        print(change_line(c, len(report["loops"]) > 1))


def run(args) -> int:
    from ..pipeline import build            # scipy: imported when a design is run
    try:
        cfg = config_from_args(args)
        spec = spec_from_args(args)
        if cfg.pushes and spec.version is None:
            spec = dataclasses.replace(spec, version=1)   # the bench's own first set: older than any designed before
        res = build(spec)
        warning = busload.check(rig.bus_load(res, cfg))
        if warning:
            print(warning, file=sys.stderr)
        report = rig.run(res, cfg)
        if args.trace:
            rig.write_trace(args.trace, report)
    except USER_ERRORS + (BusConfigError, RuntimeError, ValueError) as exc:
        return error(exc)
    if args.json:
        print(json_text(report))
    else:
        print_summary(report)
    return 0 if report["exact"] else 1


def main(argv=None) -> int:
    return subcommand_main("bench", argv)
