"""``supervisor design``: the optimal PID with the modal constraint, verified and quantised."""
from __future__ import annotations

import argparse

from contract import gainset
from fieldbus.keyfile import load_key

from .common import USER_ERRORS, add_design_args, error, json_text, spec_from_args, subcommand_main


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("design", help="design, verify and quantise a gain set",
                       description="Solve the Riccati equation (2.10) for the augmented system (2.2) "
                                   "transformed by (2.6), check every pole is in |z - alpha| < r, "
                                   "quantise and verify the integer gain set.")
    add_design_args(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("-o", "--output", metavar="GAINSET.json", help="write the gain set document here")
    p.add_argument("--key-file", metavar="FILE",
                   help="sign the gain set with the HMAC key in FILE (default: the default key file when it exists)")
    p.add_argument("--plot", metavar="FIG.png", help="also write the response and z-plane figure")
    p.set_defaults(func=run)
    return p


def _human(rep: dict) -> str:
    lines = [f"model: {rep['model']['name']}  n = {len(rep['model']['A'])}  dt = {rep['model']['dt']} s"]
    if rep["model"].get("note"):
        lines.append(f"  note: {rep['model']['note']}")
    d = rep["disk"]
    lines.append(f"disk: |z - {d['alpha']:g}| < {d['r']:g}    solver: {rep['solver']}"
                 + (f" (asked: {rep['solver_requested']})" if rep["solver"] != rep["solver_requested"] else "")
                 + (f", {rep['iterations']} iterations" if rep["iterations"] else ""))
    lines.append("K = [" + ", ".join(f"{k:.5f}" for k in rep["K"]) + "]  (K1 integral first)")
    lines.append("poles:          " + ", ".join(_z(p) for p in rep["poles"])
                 + ("   all in the disk" if all(rep["in_disk"]) else "   NOT ALL IN THE DISK"))
    lines.append(f"observer ({rep['observer']}): " + ", ".join(_z(p) for p in rep["observer_poles"]))
    m = rep["metrics"]
    lines.append(f"unit step: rise {m['rise_time_s']:.2f} s, settling (2 %) {m['settling_time_s']:.2f} s, "
                 f"overshoot {m['overshoot_pct']:.2f} %, oscillations {m['oscillations']}, "
                 f"steady-state error {m['steady_state_error']:.2g}, J = {m['J']:.4f}")
    q = rep["quantised"]
    lines.append(f"integer set: version {q['version']}, Q x{q['q_format']['x']} u{q['q_format']['u']}, "
                 f"|u_int - u_float| <= {q['max_du_counts']} DAC count(s)")
    lines += [f"  - {n}" for n in rep["notes"]]
    return "\n".join(lines)


def _z(p) -> str:
    re, im = p
    return f"{re:.4f}" if abs(im) < 1e-12 else f"{re:.4f}{im:+.4f}j"


def run(args) -> int:
    from ..pipeline import build
    try:
        key = load_key(args.key_file)          # --key-file wins over the default key file
        res = build(spec_from_args(args), key=key)
        if args.output:
            with open(args.output, "w") as fh:
                fh.write(gainset.dumps(res.doc))
        if args.plot:
            from ..plot import plot_designs
            plot_designs(args.plot, [res.float_run], [res.design], [res.observer_poles])
    except USER_ERRORS as exc:
        return error(exc)
    rep = res.report()
    if args.output:
        rep["gainset"] = args.output
    if args.json:
        print(json_text(rep))
    else:
        print(_human(rep))
        if args.output:
            print(f"wrote {args.output}")
    return 0


def main(argv=None) -> int:
    return subcommand_main("design", argv)
