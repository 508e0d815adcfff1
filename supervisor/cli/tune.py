"""``supervisor tune``: tune a unit from its plant: experiment, identify, design with the disk, check, push.

The pipeline is :func:`supervisor.tuner.tune` (the experiment: :mod:`supervisor.experiment`);
the samples are recorded from the CAN bus (``-i/-c``), the unit is driven over Zenoh (mode
pushes and the gain set signed with ``--key-file``, else the default key file). ``--sim
--plant PATH.toml`` runs the same code against a plant I/O node and a unit started here
(:mod:`supervisor.tune_sim`: threads over the in-process bus, a Zenoh peer on a free loopback
port; with ``-i socketcan -c vcan0``, any bus between processes, :mod:`supervisor.tune_procs`:
``plant-sim`` and ``local-unit`` as OS processes); only the plant reads the TOML file. Exit status: 0 tuned (or ``--dry-run`` designed);
1 when the experiment, the identification, the design, its robust check or the push failed (the
unit back at its prior output, nothing pushed); 2 for a bad flag.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

from contract.messages import MAX_LEASE_S
from fieldbus.cliargs import add_bus_args
from fieldbus.zenoh_session import ZenohLinkError

from .. import link
from ..experiment import METHODS, ExperimentError
from ..identify import KINDS
from .common import D, USER_ERRORS, add_zenoh_group, error, json_text, open_zenoh, subcommand_main
from .status import check_node

SIM_PERIOD_S = 0.01       # --sim with threads: wall seconds per sample (the plant's dt is its model time)


def add_subparser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("tune", help="tune a unit from an experiment on its plant (identify, design, push)",
                       description="Run a step (or relay) experiment through the unit's manual mode, identify a "
                                   "FOPDT/SOPDT model, design the optimal PID with the disk from the spec, check "
                                   "it at the corners of the identified uncertainty, push it and measure a "
                                   "closed-loop set-point step.")
    p.add_argument("--node", type=int, default=None, help="node id 1..127 (--sim: default 1)")
    g = p.add_argument_group("experiment")
    g.add_argument("--method", choices=METHODS, default="step",
                   help="open-loop step (default), or a relay for plants that must stay near their operating point")
    g.add_argument("--step-size", type=float, default=None, metavar="DU",
                   help="step of u, engineering units (default: 20 %% of the unit's output limits, in the "
                        "direction that moves y toward its larger room by the plant's action in the unit's set, "
                        "else toward the farther limit)")
    back = g.add_mutually_exclusive_group()
    back.add_argument("--step-back", dest="step_back", action="store_const", const=True, default=None,
                      help="after the step has settled, step back to the prior output and record that too (the "
                           "default with --method step: a second step for the fit, about a third of the misses "
                           "on noisy data, for twice the time)")
    back.add_argument("--no-step-back", dest="step_back", action="store_const", const=False,
                      help="record the step alone (the output still goes back, unrecorded): half the experiment")
    g.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="with the step back: repeat the step and the step back until the identified step response "
                        "is pinned (--step-sigma), N steps at most (default 3; 1: one step)")
    g.add_argument("--step-sigma", type=float, default=None, metavar="PCT",
                   help="pinned: the identified unit-step response's 1 sigma band, at its widest, at most PCT %% of "
                        "the gain (default 0.75: the 3 %% bound is 4 sigma)")
    g.add_argument("--relay-amplitude", type=float, default=None, metavar="A", help="relay: u_prior +- A")
    g.add_argument("--relay-hysteresis", type=float, default=None, metavar="H",
                   help="relay: switch when y crosses its baseline +- H (default 0)")
    g.add_argument("--y-limits", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="hard limits on y: leaving them aborts, the output goes back")
    g.add_argument("--max-time", type=float, default=300.0, metavar="S",
                   help="each phase of the experiment (the rest at the prior output, each step, each step back, "
                        "the relay) ends after S seconds of plant time if y has not settled (default 300)")
    g.add_argument("--lease", type=float, default=10.0, metavar="S",
                   help="manual-mode lease, s of wall time (default 10; --sim with threads: scaled to the plant's "
                        "faster time)")
    g.add_argument("--trace", metavar="TRACE.csv", default=None, help="write the experiment's samples here")
    g = p.add_argument_group("design")
    g.add_argument("--settling", type=float, default=None, metavar="S", help="2 %% settling time, s (with --overshoot)")
    g.add_argument("--overshoot", type=float, default=None, metavar="PCT", help="overshoot, %% (with --settling)")
    g.add_argument("--r", type=float, default=None, help="disk radius (with --alpha; instead of the spec)")
    g.add_argument("--alpha", type=float, default=None, help="disk centre (with --r)")
    g.add_argument("--n-sigma", type=float, default=2.0, metavar="N", help="robust check box, sigmas (default 2)")
    g.add_argument("--structure", choices=KINDS + ("auto",), default="auto", help="model structure (default auto)")
    g.add_argument("--q", type=float, default=D.q, help=f"weight q (default {D.q:g})")
    g.add_argument("--h", type=float, default=D.h, help=f"weight h (default {D.h:g})")
    g.add_argument("--dry-run", action="store_true", help="stop before the push")
    g.add_argument("--cl-step", type=float, default=None, metavar="DY",
                   help="closed-loop check: set-point step (default: the experiment's response)")
    g.add_argument("--cl-time", type=float, default=None, metavar="S",
                   help="closed-loop check: seconds recorded (default: 3 x the settling time)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S", help="seconds to wait for an ack (default 5)")
    p.add_argument("--key-file", metavar="FILE", default=None,
                   help="sign with the HMAC key in FILE (default: the default key file when it exists)")
    g = p.add_argument_group("simulation")
    g.add_argument("--sim", action="store_true", help="run against a plant node and a unit started here")
    g.add_argument("--plant", metavar="PATH.toml", default=None, help="--sim: the plant model (only the plant reads it)")
    g.add_argument("--sim-period", type=float, default=None, metavar="S",
                   help=f"--sim: wall seconds per sample (default {SIM_PERIOD_S:g}; with -i socketcan, processes in "
                        "real time: the plant's dt)")
    g.add_argument("--noise", type=float, default=0.0, metavar="STD", help="--sim: measurement noise std")
    g.add_argument("--seed", type=int, default=0, help="--sim: noise seed (default 0)")
    g.add_argument("--y-range", type=float, nargs=2, default=D.y_range, metavar=("LO", "HI"),
                   help="--sim: the unit's ADC span (default {:g} {:g})".format(*D.y_range))
    g.add_argument("--u-range", type=float, nargs=2, default=D.u_range, metavar=("LO", "HI"),
                   help="--sim: the unit's DAC span (default {:g} {:g})".format(*D.u_range))
    add_bus_args(p.add_argument_group("CAN bus (where the samples are recorded)"))
    add_zenoh_group(p)
    p.set_defaults(func=run)
    return p


def check(args) -> str | None:
    """The first bad flag's one-line error, or None."""
    if args.node is None and not args.sim:
        return "--node: expected a node id 1..127 (or --sim), found none"
    if args.method == "step" and args.step_size is not None and (not math.isfinite(args.step_size)
                                                                 or args.step_size == 0):
        return f"--step-size: expected a finite number other than 0 for --method step, found {args.step_size}"
    if args.step_back is True and args.method != "step":
        return f"--step-back: expected with --method step only, found --method {args.method}"
    for flag, v in (("--max-steps", args.max_steps), ("--step-sigma", args.step_sigma)):
        if v is not None and (args.method != "step" or args.step_back is False):
            return (f"{flag}: expected with --method step and its step back, found "
                    f"{'--no-step-back' if args.method == 'step' else '--method ' + args.method}")
    if args.max_steps is not None and args.max_steps < 1:
        return f"--max-steps: expected an integer >= 1, found {args.max_steps}"
    if args.step_sigma is not None and not (math.isfinite(args.step_sigma) and args.step_sigma > 0):
        return f"--step-sigma: expected a percentage > 0, found {args.step_sigma}"
    if args.method == "relay" and not (args.relay_amplitude or 0) > 0:
        return f"--relay-amplitude: expected a number > 0 for --method relay, found {args.relay_amplitude}"
    for flag, v in (("--relay-amplitude", args.relay_amplitude), ("--relay-hysteresis", args.relay_hysteresis)):
        if v is not None and args.method != "relay":
            return f"{flag}: expected with --method relay only, found --method {args.method}"
    if not 0 < args.lease <= MAX_LEASE_S:
        return f"--lease: expected seconds in (0, {MAX_LEASE_S:g}], found {args.lease}"
    return check_design(args) or check_trace(args.trace) or check_sim(args) or check_node(args.node)


def check_design(args) -> str | None:
    """The design flags' first one-line error (before any experiment runs), or None."""
    from ..riccati import check_disk
    for (a, b), (va, vb) in ((("--settling", "--overshoot"), (args.settling, args.overshoot)),
                             (("--r", "--alpha"), (args.r, args.alpha))):
        if (va is None) != (vb is None):
            given, missing = (a, b) if vb is None else (b, a)
            return f"{given}: expected with {missing} (the two together), found {given} alone"
    if args.r is not None and args.settling is not None:
        return "--r/--alpha: expected either --settling/--overshoot or --r/--alpha, found both"
    if args.r is not None:
        try:
            check_disk(args.r, args.alpha)
        except ValueError as exc:
            return f"--r/--alpha: {exc}"
    if not (math.isfinite(args.n_sigma) and args.n_sigma >= 0):
        return f"--n-sigma: expected a finite number of sigmas >= 0, found {args.n_sigma}"
    for flag, v in (("--q", args.q), ("--h", args.h)):
        if not (math.isfinite(v) and v > 0):
            return f"{flag}: expected a finite weight > 0, found {v}"
    for flag, v, what in (("--cl-step", args.cl_step, "a set-point step"), ("--cl-time", args.cl_time, "seconds"),
                          ("--max-time", args.max_time, "seconds")):
        if v is not None and not (math.isfinite(v) and v > 0):
            return f"{flag}: expected {what} > 0, found {v}"
    return None


def check_trace(path) -> str | None:
    """``--trace``: None unless the file could not be written (a missing or read-only directory, a directory)."""
    if path is None:
        return None
    where = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        return f"--trace: expected a file to write, found the directory {path}"
    if not os.path.isdir(where):
        return f"--trace: expected an existing directory for {path}, found no directory {where}"
    if not os.access(where, os.W_OK | os.X_OK):
        return f"--trace: expected a writable directory for {path}, found {where} not writable"
    return None


def check_sim(args) -> str | None:
    """The simulation flags' first one-line error, or None."""
    if args.sim_period is not None and not (math.isfinite(args.sim_period) and args.sim_period > 0):
        return f"--sim-period: expected seconds > 0, found {args.sim_period}"
    if args.seed < 0:
        return f"--seed: expected an integer >= 0, found {args.seed}"
    if not (math.isfinite(args.noise) and args.noise >= 0):
        return f"--noise: expected a finite standard deviation >= 0, found {args.noise}"
    if args.sim and not args.plant:
        return "--plant: expected a PATH.toml with --sim, found none"
    if args.plant and not args.sim:
        return "--plant: expected with --sim only (a real plant is tuned through its unit)"
    if args.interface == "virtual" and args.sim:
        return ("-i/--interface: expected vbus (threads) or a bus between processes such as socketcan (--sim), "
                "found 'virtual' (python-can's virtual bus does not cross processes)")
    if args.sim and args.interface not in (None, "vbus") and not args.channel:
        return f"-c/--channel: expected a channel for --sim -i {args.interface} (e.g. vcan0), found none"
    return None


def spec_of(args):
    from ..tuner import TuneSpec
    d = TuneSpec()
    return TuneSpec(method=args.method, step_size=args.step_size, step_back=args.step_back,
                    max_steps=d.max_steps if args.max_steps is None else args.max_steps,
                    step_sigma_pct=d.step_sigma_pct if args.step_sigma is None else args.step_sigma,
                    relay_amplitude=args.relay_amplitude or 0.0, relay_hysteresis=args.relay_hysteresis or 0.0,
                    y_limits=tuple(args.y_limits) if args.y_limits else None, max_time_s=args.max_time,
                    settling_s=args.settling, overshoot_pct=args.overshoot, r=args.r, alpha=args.alpha,
                    n_sigma=args.n_sigma, structure=args.structure, q=args.q, h=args.h, dry_run=args.dry_run,
                    cl_step=args.cl_step, cl_time_s=args.cl_time, trace_path=args.trace, lease_s=args.lease,
                    timeout_s=args.timeout)


def _run_on(session, bus, node: int, key, spec) -> dict:
    from ..experiment_io import tune_over
    return tune_over(session, bus, node, key, spec)[0]


def sim_lease(spec, dt_s: float, period_s: float):
    """``spec`` with its lease in the simulated unit's time: the unit counts the lease in samples of the
    plant's ``dt_s``, which the threads close every ``period_s`` of wall time, while the supervisor's silences
    (identifying, designing) are wall time. So ``--lease`` stays wall seconds: times dt_s / period_s."""
    import dataclasses
    return dataclasses.replace(spec, lease_s=min(MAX_LEASE_S, spec.lease_s * max(1.0, dt_s / period_s)))


def tune_sim(args, spec) -> dict:
    """``--sim``: the same tuning against the threads of :mod:`supervisor.tune_sim` (no ``-i``, or vbus),
    or the processes of :mod:`supervisor.tune_procs` (a bus between processes: ``-i socketcan -c vcan0``)."""
    from ..spec import DesignSpec
    base = DesignSpec(y_range=tuple(args.y_range), u_range=tuple(args.u_range), node=args.node or 1)
    threads = args.interface in (None, "vbus")
    period = (SIM_PERIOD_S if args.sim_period is None else args.sim_period) if threads else None
    if threads:
        from ..tune_sim import sim_rig
        rig = sim_rig(args.plant, base, period_s=period, noise=args.noise, seed=args.seed)
    else:
        from ..tune_procs import proc_rig
        rig = proc_rig(args.plant, base, (args.interface, args.channel), period_s=args.sim_period, noise=args.noise,
                       seed=args.seed)
    with rig as r:
        return _run_on(r.session, r.bus, r.node, r.key, sim_lease(spec, r.dt_s, period) if threads else spec)


def tune_unit(args, spec) -> dict:
    from fieldbus.can_bus import open_bus
    from fieldbus.keyfile import load_key
    key = load_key(args.key_file)
    with open_zenoh(args) as session, open_bus(args.interface, args.channel) as bus:     # a python-can bus: shutdown
        return _run_on(session, bus, args.node, key, spec)


def _num(v) -> str:
    """A metric for the human report: 4 significant digits, or "none" (never reached within the run)."""
    return "none" if v is None else f"{v:.4g}"


def _human(rep: dict) -> str:
    i = (rep.get("identified") or {}).get("model", {})
    e = rep["experiment"]
    lines = [f"node {rep['node']}: {e['method']} experiment, {e['samples']} samples ({e['ended']}"
             + (f", {e['steps']} steps" if e.get("steps", 1) > 1 else "") + ")",
             f"identified {i.get('kind')}: gain {i.get('gain', math.nan):.4g}, delay {i.get('delay', math.nan):.4g} s, "
             f"T1 {i.get('T1', math.nan):.4g} s, T2 {i.get('T2', math.nan):.4g} s "
             f"(fit {rep['identified']['fit_pct']:.1f} %; step response 1 sigma "
             f"{100 * rep['identified']['sigma'].get('step', math.nan):.2g} % of the gain)",
             f"design: r = {rep['design']['r']:.4g}, alpha = {rep['design']['alpha']:.4g}; robust: "
             f"{'yes' if rep['robust']['ok'] else 'no'} (worst margin {rep['robust']['worst_margin']:.3g})"]
    lines.append(f"pushed version {rep['version']}" if rep["pushed"] else "not pushed (--dry-run)")
    for what in ("predicted", "measured"):
        m = rep.get(what)
        if m:
            lines.append(f"{what:9}: overshoot {_num(m.get('overshoot_pct'))} %, settling "
                         f"{_num(m.get('settling_time_s'))} s, rise {_num(m.get('rise_time_s'))} s")
    if "spec_met" in rep:
        lines.append("measured step meets the spec" if rep["spec_met"] else
                     "measured step misses the spec: " + "; ".join(rep["spec_misses"]) if rep["spec_met"] is False else
                     "measured step cannot verify the spec (noise-limited): as measured " + "; ".join(rep["spec_misses"]))
    return "\n".join(lines)


def run(args) -> int:
    bad = check(args)
    if bad:
        return error(bad)
    from ..tuner import TuneError
    try:
        spec = spec_of(args)
        rep = tune_sim(args, spec) if args.sim else tune_unit(args, spec)
    except (ExperimentError, TuneError, ZenohLinkError, link.LinkError) as exc:
        return _failed(args, exc)
    except (ValueError, *USER_ERRORS) as exc:        # flags, files or settings refused before anything ran
        return error(exc)
    print(json_text(rep) if args.json else _human(rep))
    if rep["experiment"].get("pinned") is False and rep["experiment"]["step_back"]:
        e, sig = rep["experiment"], 100 * rep["identified"]["sigma"]["step"]
        print(f"warning: node {rep['node']}: after {e['steps']} step(s) the identified step response is known to "
              f"1 sigma = {sig:.2g} % of the gain, not the {spec.step_sigma_pct:g} % asked (--step-sigma): a larger "
              f"--step-size or --max-steps", file=sys.stderr)
    if "spec_met" in rep and rep["spec_met"] is None:
        m = rep["measured"]
        print(f"warning: node {rep['node']}: the measured step cannot verify the spec: the noise (sigma "
              f"{rep['experiment']['noise_sigma']:.3g}) is too large for the 2 % band of a step of "
              f"{abs(m['step'][1] - m['step'][0]):.4g}, even smoothed over {m['smoothing_samples']} samples; as "
              f"measured: {'; '.join(rep['spec_misses'])}; a larger --cl-step (version {rep['version']} stays "
              "pushed)", file=sys.stderr)
    if rep.get("spec_met") is False:               # pushed and running; the JSON has it too
        print(f"warning: node {rep['node']}: the measured step misses the spec: {'; '.join(rep['spec_misses'])} "
              f"(version {rep['version']} stays pushed)", file=sys.stderr)
    return 0


def _failed(args, exc) -> int:
    reason = getattr(exc, "reason", None) or ("silent" if isinstance(exc, (ZenohLinkError, link.LinkError))
                                              else None)
    if args.json:
        print(json_text({"error": str(exc), "reason": reason, "pushed": False,
                         **(getattr(exc, "report", None) or {})}))
    return error(exc, 1)


def main(argv=None) -> int:
    return subcommand_main("tune", argv)


if __name__ == "__main__":
    sys.exit(main())
