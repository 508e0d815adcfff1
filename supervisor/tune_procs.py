"""``supervisor tune --sim`` over a bus between processes: ``plant-sim`` and ``local-unit`` as OS processes.

:func:`proc_rig` is :func:`supervisor.tune_sim.sim_rig` with processes, for a bus that crosses
them (SocketCAN ``vcan0``, inside ``scripts/vcan-vm.sh`` where this kernel has none). It starts,
at once (a Python process takes ~60 s to start inside the test VM):

* ``plant-sim --gainset FACTORY --model PATH.toml --period DT`` (real time: plant-sim holds u
  over its model's ``dt``, so the SYNC period is the plant's ``dt``; the converters come from the
  factory set, the model from the file, which only the plant reads);
* ``local-unit --gainset FACTORY --key-file KEY`` with its Zenoh link on a free loopback port,
  from :func:`supervisor.tune_sim.factory_set` (the threads' start set), at rest at set-point 0;

then waits until they are up (:func:`wait_ready`: the unit's heartbeat and its DAC frames on the
bus, so the plant sends SYNC and ADC, and its state answering over Zenoh; never a fixed sleep),
and yields a :class:`ProcRig` that ``supervisor tune`` runs the tuner on
(:func:`supervisor.tuner.tune`), the same code as with threads. On exit, on error too, both
children get SIGTERM (:func:`supervisor.rig_nodes.stop_child`), end cleanly and print their
summaries; :meth:`Children.stop` may be called twice. A child that ends before it is up is a
:class:`ChildError` naming it, with the last line of its stderr. The gain set and the run's key
live in a temporary directory removed on exit.
"""
from __future__ import annotations

import contextlib
import dataclasses
import os
import subprocess
import sys
import tempfile
import time

from contract import gainset as gsmod
from fieldbus.can_bus import open_bus
from fieldbus.keyfile import generate, read_key_file
from fieldbus.zenoh_session import open_session
from plant_sim.model_args import check_period

from . import link
from .model_file import load_toml
from .rig_nodes import Recorder, stop_child, zenoh_flags
from .spec import DesignSpec
from .tune_sim import FOREVER, action_of, factory_set, free_port

START_TIMEOUT_S = 180.0     # both children up (each ~60 s in the VM, started at once on its few CPUs)
READY_SAMPLES = 3           # DAC frames of the unit seen before it counts as running
QUERY_EVERY_S = 0.5         # the unit's state is asked at most this often while waiting
QUERY_TIMEOUT_S = 2.0       # one state query's wait (the bound ZenohModeLink.state puts on it; slow in the VM)
TAIL = 300                  # characters of a child's stderr quoted in an error


class ChildError(link.LinkError):
    """A child process ended, or was not up in time: ``name`` (``plant-sim`` or ``local-unit``), ``returncode``."""

    def __init__(self, message: str, *, name: str, returncode: int | None = None):
        super().__init__(message)
        self.name, self.returncode = name, returncode


def commands(plant_path, gainset_path, key_path, *, node: int, bus: tuple, port: int, period_s: float,
             noise: float = 0.0, seed: int = 0) -> dict:
    """``{"plant-sim": argv, "local-unit": argv}`` of the two children (``bus`` = (interface, channel))."""
    flags = ["-i", bus[0], "-c", bus[1]]
    return {
        "plant-sim": [sys.executable, "-m", "plant_sim.cli", "--gainset", str(gainset_path), "--model",
                      str(plant_path), "--steps", str(FOREVER), "--period", repr(float(period_s)),
                      "--noise", repr(float(noise)), "--seed", str(seed), *flags],
        "local-unit": [sys.executable, "-m", "local_unit.cli", "--gainset", str(gainset_path), "--node", str(node),
                       "--setpoint", "0.0", *flags, *zenoh_flags((None, port)), "--key-file", str(key_path)],
    }


class Children:
    """Child processes started together and stopped together (:meth:`stop` is safe twice).

    Each child's stderr goes to a file in ``errdir`` (read for :meth:`check`'s error; a file
    never fills up and blocks the child as an unread pipe would); stdout (the summary line
    printed at the end) is a pipe, read by :meth:`stop`. ``popen`` is :class:`subprocess.Popen`
    or a test double.
    """

    def __init__(self, errdir, popen=subprocess.Popen):
        self.errdir, self.popen = errdir, popen
        self.procs: dict = {}
        self.outputs: dict = {}          # name -> (returncode, stdout) once stopped

    def start(self, cmds: dict) -> None:
        for name, argv in cmds.items():
            with open(self._err_path(name), "w") as err:
                self.procs[name] = self.popen(argv, stdout=subprocess.PIPE, stderr=err, text=True)

    def _err_path(self, name: str) -> str:
        return os.path.join(self.errdir, f"{name}.stderr")

    def stderr_tail(self, name: str) -> str:
        """The last non-empty line of ``name``'s stderr (at most ``TAIL`` characters), or ''."""
        try:
            with open(self._err_path(name), errors="replace") as fh:
                lines = [ln.strip() for ln in fh.read().splitlines() if ln.strip()]
        except OSError:
            return ""
        return lines[-1][-TAIL:] if lines else ""

    def check(self) -> None:
        """Raise :class:`ChildError` for the first child that has ended."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                tail = self.stderr_tail(name)
                raise ChildError(f"tune --sim: {name} exited with status {code} before it was up"
                                 + (f": {tail}" if tail else " (no message)"), name=name, returncode=code)

    def stop(self) -> dict:
        """SIGTERM every child still running (then kill, :func:`~supervisor.rig_nodes.stop_child`);
        returns ``{name: (returncode, stdout)}`` of all stopped so far."""
        while self.procs:
            name, proc = self.procs.popitem()
            out, _ = stop_child(proc)
            self.outputs[name] = (proc.returncode, out)
        return dict(self.outputs)


def wait_ready(children: Children, bus, node: int, state_ok, *, timeout_s: float = START_TIMEOUT_S,
               clock=time.monotonic) -> None:
    """Until the unit runs: its heartbeat and ``READY_SAMPLES`` DAC frames on ``bus`` (so the plant sends
    SYNC and ADC), then ``state_ok()`` true (its state answers over Zenoh).

    A child that ends meanwhile is a :class:`ChildError` at once; after ``timeout_s`` (of
    ``clock``) a :class:`ChildError` names the child that is not up and what was missing.
    """
    rec = Recorder(bus, [node], READY_SAMPLES)
    deadline, asked = clock() + timeout_s, None
    while clock() < deadline:
        children.check()
        rec.poll(0.05)
        if rec.done() and (asked is None or clock() - asked >= QUERY_EVERY_S):
            asked = clock()
            if state_ok():
                return
    children.check()
    raise ChildError(_not_up(rec, node, timeout_s), name="local-unit" if rec.done() or
                     node not in rec.heartbeats else "plant-sim")


def _not_up(rec: Recorder, node: int, timeout_s: float) -> str:
    if node not in rec.heartbeats:
        what = f"local-unit (node {node}) sent no heartbeat on the bus"
    elif not rec.done():
        what = f"plant-sim's samples were not answered by node {node} (no SYNC/ADC from plant-sim on the bus?)"
    else:
        what = f"local-unit (node {node}) runs on the bus but its state does not answer over Zenoh"
    return f"tune --sim: {what} within {timeout_s:g} s"


@dataclasses.dataclass
class ProcRig:
    """What :func:`proc_rig` yields: the supervisor's session, its bus, the key, the node, the children."""
    session: object
    bus: object
    key: bytes
    node: int
    children: Children


@contextlib.contextmanager
def proc_rig(plant_path, base: DesignSpec, bus: tuple, *, period_s: float | None = None, noise: float = 0.0,
             seed: int = 0, port: int | None = None, timeout_s: float = START_TIMEOUT_S):
    """Start plant-sim and local-unit on ``bus`` (interface, channel); yield a :class:`ProcRig`; stop them on exit.

    ``period_s``: the SYNC period, the plant's ``dt`` (None: that ``dt``; another value is refused,
    :func:`plant_sim.model_args.check_period`, ``ValueError``).
    """
    model = load_toml(plant_path, any_delay=True)    # for its dt only; the matrices stay with the plant
    period_s = float(model.dt_s) if period_s is None else period_s
    try:
        check_period(period_s, model)
    except ValueError as exc:                        # the user's flag is --sim-period, plant-sim's --period
        raise ValueError(f"--sim-period: {str(exc).partition(': ')[2]} (processes run the plant in real time)") \
            from None
    gs = factory_set(base, float(model.dt_s), action_of(model))   # commissioned: the plant's action only
    port = port or free_port()
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(tempfile.TemporaryDirectory(prefix="tune-sim-"))
        key_path = generate(os.path.join(tmp, "key"))
        gs_path = os.path.join(tmp, "factory.json")
        with open(gs_path, "w") as fh:
            fh.write(gsmod.dumps(gs.doc))
        session = stack.enter_context(open_session(port=port))     # binds the port first: the children join it
        rec_bus = stack.enter_context(open_bus(*bus))
        children = Children(tmp)
        stack.callback(children.stop)
        children.start(commands(plant_path, gs_path, key_path, node=base.node, bus=bus, port=port,
                                period_s=period_s, noise=noise, seed=seed))
        wait_ready(children, rec_bus, base.node,
                   lambda: bool(link.query_state(session, base.node, timeout_s=QUERY_TIMEOUT_S).get(base.node)),
                   timeout_s=timeout_s)
        yield ProcRig(session, rec_bus, read_key_file(key_path), base.node, children)
