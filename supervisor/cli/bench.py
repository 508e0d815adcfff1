"""``supervisor bench``: design, then run plant, unit and a recorder on a CAN bus, and check the trace.

The gain set goes to a temp dir; ``plant-sim`` and ``local-unit`` run as separate OS
processes (``sys.executable -m ...``) on SocketCAN, while this process records every
ADC/DAC frame. python-can's ``virtual`` bus is in-process only, so on it (or with
``--inprocess``) the three run as threads of one process. The DAC counts on the bus are
compared with :func:`supervisor.intsim.simulate_integer`: ``exact`` and ``max_du_counts``.
Exit status: 0 exact, 1 ran but not exact, 2 error (``error: ...`` on stderr).
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
import uuid

import numpy as np

from contract import frames as fr
from contract import gainset as gsmod
from contract.errors import FrameError
from fieldbus.can_bus import BusConfigError, log_listeners, open_bus
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO

from ..intsim import simulate_integer
from .common import USER_ERRORS, add_design_args, error, subcommand_main

START_TIMEOUT_S = 120.0     # a child's start-up (python ~20x slower inside the test VM)
STOP_TIMEOUT_S = 10.0
NO_VCAN = "no SocketCAN vcan0: running plant, unit and bench in one process over python-can's virtual bus"


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run the designed loop on CAN (plant-sim + local-unit) and check it",
                              description=__doc__.splitlines()[0])
    add_design_args(p)
    g = p.add_argument_group("bench")
    g.add_argument("--steps", type=int, default=60, help="samples (default 60)")
    g.add_argument("--setpoint", type=float, default=1.0, metavar="Y0", help="set-point step at 0 (default 1)")
    g.add_argument("--period", type=float, default=None, metavar="SECONDS", help="real time (default: lockstep)")
    g.add_argument("-i", "--interface", default=None, help="python-can interface (default: socketcan if vcan0, else virtual)")
    g.add_argument("-c", "--channel", default=None, help="python-can channel (default: vcan0)")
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
    add_zenoh_args(g)
    p.set_defaults(func=run)


def add_zenoh_args(g) -> None:
    g.add_argument("--no-zenoh", action="store_true", help="run the unit without its supervisor link")
    g.add_argument("--zenoh-config", metavar="FILE", default=None, help="Zenoh's own JSON5 config for every process")
    g.add_argument("--zenoh-port", metavar="N", type=int, default=None,
                   help="well-known loopback port of the default Zenoh config (default 7447)")


def choose_bus(interface, channel) -> tuple[str, str]:
    """(interface, channel): flags; else socketcan vcan0 if it exists; else a fresh virtual channel."""
    if interface is None:
        interface = "socketcan" if channel or os.path.exists("/sys/class/net/vcan0") else "virtual"
    if channel is None:
        channel = "vcan0" if interface == "socketcan" else f"bench-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    return interface, channel


class Recorder:
    """Every valid ADC/DAC frame of ``nodes`` on the bus, by sample (first frame of a sample wins)."""

    def __init__(self, bus, nodes, steps: int, listeners=(), progress=None):
        self.bus, self.steps, self.listeners, self.progress = bus, steps, list(listeners), progress
        self.adc = {n: {} for n in nodes}
        self.dac = {n: {} for n in nodes}
        self.heartbeats = set()

    @classmethod
    def open(cls, stack, bus_cfg, nodes, steps: int, log=None, progress=None) -> "Recorder":
        """A recorder on its own bus (and a ``can.Logger`` for ``log``), closed by ``stack``."""
        return cls(stack.enter_context(open_bus(*bus_cfg)), nodes, steps, log_listeners(stack, log), progress)

    def poll(self, timeout: float) -> None:
        msg = self.bus.recv(timeout)
        if msg is None:
            return
        for listener in self.listeners:
            listener.on_message_received(msg)
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        try:
            frame = fr.decode(msg.arbitration_id, bytes(msg.data))
        except FrameError:
            return
        if isinstance(frame, fr.Heartbeat):
            self.heartbeats.add(frame.node)
        elif isinstance(frame, fr.Adc) and frame.node in self.adc:
            self.adc[frame.node].setdefault(frame.sample, frame.value)
        elif isinstance(frame, fr.Dac) and frame.node in self.dac:
            self.dac[frame.node].setdefault(frame.sample, (frame.value, bool(frame.held or frame.safe)))
            if self.progress is not None:
                self.progress(min(len(d) for d in self.dac.values()), self.steps)

    def done(self) -> bool:
        return all(len([s for s in d if s < self.steps]) >= self.steps for d in self.dac.values())

    def until(self, cond, deadline: float) -> bool:
        while not cond():
            if time.monotonic() > deadline:
                return False
            self.poll(0.05)
        return True


def run_inprocess(gainsets: dict, plants: dict, bus_cfg, steps, setpoint, period=None, log=None, timeout=60.0,
                  zenoh=None, before_plant=None, progress=None):
    """Threads: one unit per node, one plant node, and the recorder; returns (recorder, faults, plant stats).

    ``zenoh`` (config path, port) gives every unit its Zenoh link; ``before_plant()`` runs once the
    units are up and before the first SYNC (the bench stages its pushes there).
    """
    stop = threading.Event()
    with contextlib.ExitStack() as stack:
        rec = Recorder.open(stack, bus_cfg, list(gainsets), steps, log, progress)
        units = {n: Unit(gs, n, setpoint=setpoint) for n, gs in gainsets.items()}
        if zenoh is not None:
            from fieldbus.zenoh_session import open_session
            from local_unit.zenoh_link import ZenohLink
            for u in units.values():
                stack.enter_context(ZenohLink(u, stack.enter_context(open_session(*zenoh))))
        unit_buses = {n: stack.enter_context(open_bus(*bus_cfg)) for n in units}
        pnode = PlantNode(stack.enter_context(open_bus(*bus_cfg)), plants)
        threads = [threading.Thread(target=run_unit, args=(unit_buses[n], u), daemon=True,
                                    kwargs=dict(stop=stop, max_samples=steps)) for n, u in units.items()]
        drive = (lambda: pnode.realtime(steps, period, stop=stop)) if period else \
            (lambda: pnode.lockstep(steps, stop=stop))
        threads.append(threading.Thread(target=drive, daemon=True))
        try:
            for t in threads[:-1]:
                t.start()
            if before_plant is not None:
                before_plant()
            threads[-1].start()
            rec.until(rec.done, time.monotonic() + timeout)
            threads[-1].join(timeout)
        finally:
            stop.set()
            for t in threads:
                t.join(STOP_TIMEOUT_S)
    return rec, {n: dict(u.faults) for n, u in units.items()}, pnode.stats


def _stop(proc, grace_s: float = 0.0) -> tuple[str, str]:
    """Give a child ``grace_s`` to end, then terminate it, then kill it. Returns (stdout, stderr)."""
    for action, wait_s in ((None, grace_s), (proc.terminate, STOP_TIMEOUT_S), (proc.kill, STOP_TIMEOUT_S)):
        if action is not None and proc.poll() is None:
            action()
        try:
            return proc.communicate(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
    return "", ""


def _last_json(text: str, key: str) -> dict:
    for line in reversed((text or "").splitlines()):
        with contextlib.suppress(ValueError):
            obj = json.loads(line)
            if isinstance(obj, dict) and key in obj:
                return obj[key]
    return {}


def zenoh_flags(zenoh) -> list:
    """local-unit flags for ``zenoh`` = (config path, port), or None for no link."""
    if zenoh is None:
        return ["--no-zenoh"]
    config, port = zenoh
    return (["--zenoh-config", str(config)] if config else []) + (["--zenoh-port", str(port)] if port else [])


def run_processes(path, node, bus_cfg, steps, setpoint, period=None, log=None, timeout=120.0,
                  zenoh=None, before_plant=None, progress=None):
    """plant-sim and local-unit as OS processes; this process records. Returns (recorder, faults, plant stats)."""
    iface = ["-i", bus_cfg[0], "-c", bus_cfg[1]]
    procs, grace_s = {}, 0.0
    with contextlib.ExitStack() as stack:
        rec = Recorder.open(stack, bus_cfg, [node], steps, log, progress)
        try:
            procs["unit"] = subprocess.Popen(
                [sys.executable, "-m", "local_unit.cli", "--gainset", str(path), "--node", str(node),
                 "--setpoint", repr(setpoint), "--max-samples", str(steps), *iface, *zenoh_flags(zenoh)],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            if not rec.until(lambda: node in rec.heartbeats or procs["unit"].poll() is not None,
                             time.monotonic() + START_TIMEOUT_S) or procs["unit"].poll() is not None:
                raise RuntimeError(f"local-unit did not start: {_stop(procs.pop('unit'))[1].strip()[-300:]}")
            if before_plant is not None:
                before_plant()
            cmd = [sys.executable, "-m", "plant_sim.cli", "--gainset", str(path), "--nodes", str(node),
                   "--steps", str(steps), *iface] + (["--period", repr(period)] if period else [])
            procs["plant"] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            rec.until(lambda: rec.done() or procs["plant"].poll() is not None, time.monotonic() + timeout)
            rec.until(rec.done, time.monotonic() + 1.0)   # frames still queued after the plant ended
            grace_s = STOP_TIMEOUT_S                       # both end by themselves after --steps samples
        finally:
            outs = {name: _stop(p, grace_s) for name, p in procs.items()}
    faults = _last_json(outs.get("unit", ("", ""))[0], "local_unit").get("faults", {})
    stats = _last_json(outs.get("plant", ("", ""))[0], "plant_sim").get("stats", {})
    for name in ("unit", "plant"):
        if name in outs and procs[name].returncode not in (0, -15):
            print(f"bench: {name} exited {procs[name].returncode}: {outs[name][1].strip()[-300:]}", file=sys.stderr)
    return rec, {node: faults}, stats


def _finite(d: dict) -> dict:
    return {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in d.items()}


def step_metrics(y0, y, u, dt_s: float) -> dict:
    """Step-response metrics of the bus trace (supervisor.simulate.metrics)."""
    from ..simulate import metrics
    u = np.asarray(u, float)
    res = {"y0": np.asarray(y0, float), "y": np.asarray(y, float), "du": np.diff(u, prepend=0.0),
           "t_s": np.arange(len(u)) * dt_s}
    return _finite({k: int(v) if isinstance(v, (int, np.integer)) else float(v)
                    for k, v in metrics(res, dt_s=dt_s).items()})


def compare(rec: Recorder, node: int, gs, plant, adc, dac, steps: int, setpoint, switches=()) -> dict:
    """The node's trace in engineering units and its agreement with simulate_integer.

    ``setpoint`` a number or a schedule [(sample, y0)]; ``switches`` [(sample, GainSet)].
    """
    sim = simulate_integer(gs, plant.A, plant.B, plant.C, adc, dac, steps, setpoint=setpoint, switches=switches)
    got = [rec.dac[node].get(l & 0xFFFF) for l in range(steps)]
    ys = [rec.adc[node].get(l & 0xFFFF) for l in range(steps)]
    diffs = [abs(g[0] - int(s)) for g, s in zip(got, sim["dac"]) if g is not None]
    complete = all(g is not None for g in got) and all(v is not None for v in ys)
    faulty = np.cumsum([bool(g and g[1]) for g in got]).tolist()
    return {"y0": [float(v) for v in sim["y0"]], "version": [int(v) for v in sim["version"]],
            "y": [adc.to_value(v) if v is not None else None for v in ys],
            "u": [dac.to_value(g[0]) if g is not None else None for g in got],
            "faulty_samples": faulty, "samples_recorded": sum(g is not None for g in got),
            "exact": bool(complete and diffs and max(diffs) == 0),
            "max_du_counts": max(diffs) if diffs else None}


def check_pushes(gs, pushes) -> list:
    """Parse the pushed documents against the running set: [(sample, GainSet)] or a GainSetError."""
    out, version = [], gs.version
    for l, doc in sorted(pushes, key=lambda p: p[0]):
        new = gsmod.parse(doc, node=gs.node, active_version=version)
        out.append((l, new))
        version = new.version
    return out


def bench(res, *, steps, setpoint, bus_cfg, inprocess, period=None, log=None, timeout=None, workdir=None,
          pushes=(), setpoints=(), zenoh=None, progress=None) -> dict:
    """Run the bench for a pipeline result ``res``; returns the JSON-able report.

    ``pushes`` [(sample, doc)] and ``setpoints`` [(sample, y0)] go over Zenoh (``zenoh`` =
    (config path, port); None runs the unit without its link, allowed only with no pushes).
    """
    from ..live import LiveSchedule
    gs, node = res.gainset, res.gainset.node
    timeout = timeout or max(60.0, 5.0 * steps * (period or 0.05))
    switches = check_pushes(gs, pushes)
    live = LiveSchedule(node, pushes, setpoints, zenoh) if (pushes or setpoints) else None
    if live is not None and zenoh is None:
        raise ValueError("bench: --push-at/--setpoint-at need the Zenoh link (drop --no-zenoh)")
    with contextlib.ExitStack() as stack:
        before = stack.enter_context(live).stage if live is not None else None
        if inprocess:
            plant = PlantIO(LinearPlant(res.plant.A, res.plant.B, res.plant.C), res.adc, res.dac)
            rec, faults, stats = run_inprocess({node: gs}, {node: plant}, bus_cfg, steps, setpoint, period, log,
                                               timeout, zenoh, before, progress)
        else:
            tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-", dir=workdir))
            path = os.path.join(tmp, f"gainset-{node}.json")
            with open(path, "w") as fh:
                fh.write(gsmod.dumps(res.doc))
            rec, faults, stats = run_processes(path, node, bus_cfg, steps, setpoint, period, log, timeout,
                                               zenoh, before, progress)
        changes = live.results() if live is not None else []
    out = {"bus": {"interface": bus_cfg[0], "channel": bus_cfg[1]}, "processes": 1 if inprocess else 3,
           "node": node, "steps": steps, "mode": "realtime" if period else "lockstep", "period_s": period,
           "changes": changes}
    schedule = [(0, setpoint)] + [(int(l), float(y)) for l, y in setpoints]
    out.update(compare(rec, node, gs, res.plant, res.adc, res.dac, steps, schedule, switches))
    out["exact"] = out["exact"] and all(c["ok"] and c["applied_at"] == c["sample"] for c in changes)
    full = None not in out["y"] and None not in out["u"]
    out["metrics"] = step_metrics(out["y0"], out["y"], out["u"], float(res.model.dt_s)) if full else {}
    out["faults"] = faults.get(node, {})
    out["plant"] = stats
    return out


def write_trace(path, report: dict) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sample", "y0", "y", "u", "faults"])
        for l, row in enumerate(zip(report["y0"], report["y"], report["u"], report["faulty_samples"])):
            w.writerow([l, *row])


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


def load_doc(path: str) -> dict:
    """A gain-set file as a dict (checked in full by check_pushes and by the unit)."""
    return gsmod.load(path).doc


def run(args) -> int:
    if args.steps < 1:
        return error(f"--steps: expected an integer >= 1, found {args.steps}")
    try:
        from ..pipeline import build
    except ModuleNotFoundError as exc:
        return error(f"bench: expected supervisor.pipeline (the design pipeline), found none ({exc})")
    try:
        if args.push_at and args.version is None:
            args.version = 1        # the bench's own first set: older than any set designed before
        res = build(args)
        bus_cfg = choose_bus(args.interface, args.channel)
        inprocess = args.inprocess or bus_cfg[0] == "virtual"
        if bus_cfg[0] == "virtual":
            print(NO_VCAN if args.interface is None else
                  "python-can's virtual bus is in-process only: running plant, unit and bench in one process",
                  file=sys.stderr)
        pushes = [(parse_sample(l, "--push-at"), load_doc(path)) for l, path in args.push_at]
        setpoints = [(parse_sample(l, "--setpoint-at"), parse_float(y, "--setpoint-at")) for l, y in args.setpoint_at]
        zenoh = None if args.no_zenoh else (args.zenoh_config, args.zenoh_port)
        report = bench(res, steps=args.steps, setpoint=args.setpoint, bus_cfg=bus_cfg, inprocess=inprocess,
                       period=args.period, log=args.log, timeout=args.timeout, pushes=pushes, setpoints=setpoints,
                       zenoh=zenoh)
        if args.trace:
            write_trace(args.trace, report)
    except USER_ERRORS + (BusConfigError, RuntimeError, ValueError) as exc:
        return error(exc)
    if args.json:
        print(json.dumps(report))
    else:
        faults = {k: v for k, v in report["faults"].items() if v}
        print(f"bench: {report['processes']} process(es) on {bus_cfg[0]} {bus_cfg[1]}, node {report['node']}, "
              f"{report['samples_recorded']}/{args.steps} samples ({report['mode']})")
        print(f"exact vs simulate_integer: {report['exact']} (max |du| {report['max_du_counts']} counts)")
        print("metrics: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                      for k, v in report["metrics"].items()))
        print(f"faults: {faults or 'none'}")
        for c in report["changes"]:
            what = f"gain set v{c['version']}" if c["kind"] == "gainset" else f"set-point {c['y0']:g}"
            print(f"{what} for sample {c['sample']}: " + (f"applied at sample {c['applied_at']}" if c["ok"]
                                                          else f"REJECTED ({c['reason']}: {c['message']})"))
    return 0 if report["exact"] else 1


def main(argv=None) -> int:
    return subcommand_main("bench", argv)
