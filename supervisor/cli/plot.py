"""``supervisor plot``: y and u against time, and the z-plane, for one or more disks."""
from __future__ import annotations

import argparse
from dataclasses import replace

from .common import USER_ERRORS, add_design_args, error, spec_from_args, subcommand_main

PAPER_DISKS = ((1.0, 0.0), (0.2, 0.8))


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("plot", help="write a PNG of the responses and the z-plane",
                       description="Design for each --disk R ALPHA (default: the paper's two cases, "
                                   "r=1 alpha=0 and r=0.2 alpha=0.8) and plot y, u and the poles.")
    add_design_args(p)
    p.add_argument("--disk", type=float, nargs=2, action="append", metavar=("R", "ALPHA"),
                   help="a disk to design for (repeatable)")
    p.add_argument("--steps", type=int, default=40, help="samples to simulate (default 40)")
    p.add_argument("-o", "--output", default="design.png", metavar="FIG.png", help="PNG file (default design.png)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..pipeline import build
    from ..plot import plot_designs
    from ..simulate import simulate
    runs, designs, obs = [], [], []
    try:
        spec = spec_from_args(args)
        for r, alpha in args.disk or PAPER_DISKS:
            res = build(replace(spec, r=r, alpha=alpha))
            runs.append(simulate(res.model, res.design.K, res.f, args.steps, setpoint=1.0, u_min=res.u_min,
                                 u_max=res.u_max, adc=res.adc, dac=res.dac, plant_model=res.plant))
            designs.append(res.design)
            obs.append(res.observer_poles)
        plot_designs(args.output, runs, designs, obs, title=f"model {res.model.name}: unit set-point step")
    except USER_ERRORS as exc:
        return error(exc)
    print(f"wrote {args.output}")
    return 0


def main(argv=None) -> int:
    return subcommand_main("plot", argv)
