"""``supervisor replay``: run the unit's integer loop over a recorded CAN log and compare every DAC frame.

The log (``.asc``, ``.blf``, ``.log``, ...: python-can's ``LogReader``) must start before the
unit's first sample. The bus does not carry the gain sets or the set-points: give every gain
set the unit ran (``--gainset``, repeatable, or a folder of them; the DAC frames' version says
which ran when) and the set-point schedule (``--setpoint``, ``--setpoint-at``). Exit status: 0
when every DAC frame is replayed exactly, 1 at the first difference (printed), 2 for input
that cannot be used (``error: ...`` on stderr).
"""
from __future__ import annotations

import argparse
import json

from .. import replay as rp
from .bench import parse_float, parse_sample
from .common import USER_ERRORS, error, subcommand_main


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("replay", help="replay a recorded CAN log through the unit's loop, DAC by DAC",
                       description=__doc__.splitlines()[0])
    p.add_argument("log", metavar="BUS.log", help="python-can log file (.asc, .blf, .log, .csv)")
    p.add_argument("--gainset", action="append", required=True, metavar="G.json",
                   help="a gain set the unit ran, or a folder of them (repeatable)")
    p.add_argument("--node", type=int, default=None, help="node id 1..127 (default: the gain sets')")
    p.add_argument("--setpoint", type=float, default=0.0, metavar="Y0", help="set-point at the start (default 0)")
    p.add_argument("--setpoint-at", nargs=2, action="append", default=[], metavar=("SAMPLE", "Y0"),
                   help="the set-point from SAMPLE on (repeatable)")
    p.add_argument("--fault-limit", type=int, default=3, metavar="N",
                   help="the unit's --fault-limit (default 3)")
    p.add_argument("--adc-timeout", type=float, default=0.5, metavar="S",
                   help="the unit's --adc-timeout, s (default 0.5)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def _frame(row) -> str:
    if row is None:
        return "none"
    mode = "safe" if row["safe"] else "held" if row["held"] else "normal"
    return f"DAC {row['value']} {mode} v{row['version']}" + ("" if row["crc_ok"] else " (wrong CRC)")


def run(args) -> int:
    try:
        setpoints = [(parse_sample(l, "--setpoint-at"), parse_float(y, "--setpoint-at")) for l, y in args.setpoint_at]
        parse_float(str(args.setpoint), "--setpoint")
        if not args.adc_timeout > 0 or args.adc_timeout == float("inf"):
            raise ValueError(f"--adc-timeout: expected finite seconds > 0, found {args.adc_timeout}")
        report = rp.replay_file(args.log, args.gainset, args.node, setpoint=args.setpoint, setpoints=setpoints,
                                adc_timeout_s=args.adc_timeout, fault_limit=args.fault_limit)
    except USER_ERRORS + (ValueError,) as exc:
        return error(exc)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"replay: {report['log']}, node {report['node']}: {report['dac_recorded']} DAC frames recorded, "
              f"{report['dac_replayed']} replayed, {report['matched']} the same")
        d = report["first_difference"]
        if d is None:
            print("exact: every DAC frame replayed as recorded")
        else:
            print(f"first difference at sample {d['sample']} (DAC frame {d['index']}): recorded "
                  f"{_frame(d['recorded'])}, replayed {_frame(d['replayed'])}")
    return 0 if report["exact"] else 1


def main(argv=None) -> int:
    return subcommand_main("replay", argv)
