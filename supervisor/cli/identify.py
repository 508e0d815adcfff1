"""``supervisor identify``: fit a FOPDT/SOPDT model (3.1) to a trace CSV and write it for ``design``.

The trace is what ``bench --trace`` and ``demo`` write (``sample,y0,y,u,faults``); the sample
time comes from a ``t_s`` column if there is one, else from ``--dt``. Exit status: 0 identified,
2 error (``error: ...`` on stderr). Method: ``docs/identify.md``.
"""
from __future__ import annotations

import argparse
import csv
import math

from ..identify import KINDS, IdentifyError, identify, write_toml
from ..tuner import TuneSpec
from .common import USER_ERRORS, error, json_text, subcommand_main

T_COLUMN = "t_s"


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("identify", help="fit a FOPDT/SOPDT model to a trace CSV",
                       description="Fit K e^-tau s / ((T1 s + 1)(T2 s + 1)) (exact ZOH, fractional dead time) "
                                   "to the u and y columns of a trace CSV by least squares; report the "
                                   "parameters with 1-sigma, the fit and the residual whiteness.")
    p.add_argument("trace", metavar="TRACE.csv", help="trace with a header row (bench --trace, demo)")
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help=f"sample time, s (needed unless the CSV has a {T_COLUMN} column)")
    p.add_argument("--structure", choices=KINDS + ("auto",), default="auto",
                   help="model structure; auto picks by AIC (default auto)")
    p.add_argument("--u-column", default="u", metavar="NAME", help="input column (default u)")
    p.add_argument("--y-column", default="y", metavar="NAME", help="output column (default y)")
    p.add_argument("--starts", type=int, default=4, metavar="N", help="optimiser starts per structure (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the perturbed starts (default 0)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("-o", "--output", metavar="MODEL.toml", help="write the model (kind = \"sopdt\") here")
    p.add_argument("--plot", metavar="FIG.png", help="write a PNG of the data and the fit")
    p.set_defaults(func=run)
    return p


def _number(cell, path: str, line: int, col: str) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError):
        raise IdentifyError(f"{path}: line {line}: {col}: expected a number, found {cell!r}") from None


def read_trace(path: str, u_column: str = "u", y_column: str = "y") -> tuple[list | None, list, list]:
    """(t or None, u, y) from a CSV with a header row; ``t`` from the ``t_s`` column if present.

    A file that is not UTF-8 text, or that the csv module cannot split, is an :class:`IdentifyError`
    naming the file and what was found (one line).
    """
    try:
        return _read_columns(path, u_column, y_column)
    except UnicodeDecodeError as exc:
        raise IdentifyError(f"{path}: expected a UTF-8 text CSV, found byte 0x{exc.object[exc.start]:02x} at "
                            f"offset {exc.start} that is not UTF-8") from None
    except csv.Error as exc:
        raise IdentifyError(f"{path}: expected a CSV with a header row, found {exc}") from None


def _read_columns(path: str, u_column: str, y_column: str) -> tuple[list | None, list, list]:
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        names = reader.fieldnames or []
        for col in (u_column, y_column):
            if col not in names:
                raise IdentifyError(f"{path}: expected a column {col!r}, found columns {names}")
        cols = [c for c in (T_COLUMN, u_column, y_column) if c in names]
        data = {c: [] for c in cols}
        for line, row in enumerate(reader, start=2):
            for c in cols:
                data[c].append(_number(row[c], path, line, c))
    return data.get(T_COLUMN), data[u_column], data[y_column]


def _sample_time(t, dt, path: str):
    """The ``t_s`` column, or ``--dt``; both given must agree."""
    if t is None and dt is None:
        raise IdentifyError(f"{path}: expected a {T_COLUMN} column or --dt S, found neither")
    if t is not None and dt is not None and len(t) > 1 and not math.isclose((t[-1] - t[0]) / (len(t) - 1), dt,
                                                                            rel_tol=1e-3):
        raise IdentifyError(f"--dt {dt:g} disagrees with the {T_COLUMN} column of {path} "
                            f"(steps of {(t[-1] - t[0]) / (len(t) - 1):g} s)")
    return t if t is not None else dt


PINNED = TuneSpec().step_sigma_pct / 100.0       # tune's default: the record pins the step response


def _pct(share) -> str:
    return "inf" if share is None else f"{100 * share:.2g}"


def _human(rep: dict, path: str) -> str:
    m, s = rep["model"], rep["sigma"]
    w = rep["whiteness"]
    lines = [f"{m['kind']} from {path}: {rep['n_samples']} samples, dt = {m['dt']:g} s",
             f"  gain  K   = {m['gain']:.5g} +- {s['gain']:.2g}",
             f"  delay tau = {m['delay']:.4g} +- {s['delay']:.2g} s",
             f"  T1        = {m['T1']:.4g} +- {s['T1']:.2g} s"]
    if m["kind"] == "sopdt":
        lines.append(f"  T2        = {m['T2']:.4g} +- {s['T2']:.2g} s")
    lines += [f"  tau + T1 + T2 = {m['delay'] + m['T1'] + m['T2']:.4g} +- {s['residence']:.2g} s",
              f"  unit-step response within +- {_pct(s.get('step'))} % of the gain (1 sigma, at its widest sample)"
              + ("" if (s.get("step") or 0.0) <= PINNED else
                 f"; wider than the {100 * PINNED:g} % at which supervisor tune stops stepping: another step "
                 "in the record would narrow it"),
              f"fit {rep['fit_pct']:.2f} % (NRMSE); residual whiteness: {w['inside_pct']:.0f} % of {w['lags']} "
              f"autocorrelations inside +-1.96/sqrt(N), Ljung-Box p = {w['ljung_box_p']:.3g}",
              "AIC: " + ", ".join(f"{k} {c['aic']:.2f}" for k, c in rep["candidates"].items())]
    return "\n".join(lines)


def run(args) -> int:
    try:
        t, u, y = read_trace(args.trace, args.u_column, args.y_column)
        t_or_dt = _sample_time(t, args.dt, args.trace)
        res = identify(t_or_dt, u, y, structure=args.structure, starts=args.starts, seed=args.seed)
        if args.output:
            write_toml(res, args.output, source=args.trace)
        if args.plot:
            from ..plot import plot_fit             # matplotlib: imported only for a figure
            times = t if t is not None else [l * res.dt for l in range(len(y))]
            plot_fit(args.plot, times, u, y, res.predict(u), f"{res.kind}: fit {res.fit_pct:.1f} %")
    except USER_ERRORS as exc:
        return error(exc)
    rep = res.to_dict()
    if args.json:
        print(json_text(rep))
    else:
        print(_human(rep, args.trace))
        for what, p in (("model", args.output), ("figure", args.plot)):
            if p:
                print(f"wrote {what} {p}")
    return 0


def main(argv=None) -> int:
    return subcommand_main("identify", argv)
