"""``supervisor tune --sim``: a plant I/O node and a unit started here, for a user without hardware and the tests.

:func:`sim_rig` runs, as threads of this process on one channel of the project's in-process
bus (``vbus``, :mod:`fieldbus.vbus`): the plant I/O node (:class:`plant_sim.node.PlantNode`, in
real time, one SYNC every ``period_s`` of wall time; the plant's own ``dt`` is its model time; or,
with ``period_s=None``, in lockstep: the next SYNC as soon as the unit's DAC frame is in),
and a local unit (:func:`local_unit.node.run`) with its Zenoh link on a free loopback port. The
plant model is a TOML file that only the plant reads (:func:`supervisor.model_file.load_toml`);
the tuner meets the plant only through the bus and the unit. The unit starts from a factory gain
set designed for a placeholder SOPDT of the plant's action (the sign of its DC gain, as a PID's
direct/reverse action is commissioned: :func:`action_of`) at the plant's sample period (the rig's SYNC period, which a
real unit's set also records), at rest at set-point 0.

:func:`tune_on` runs the tuner on such a rig (``supervisor demo --tune`` too); :func:`write_state_space_toml`
writes a design model as the plant file. Processes over vcan0 (``plant-sim --model`` and ``local-unit`` as OS
processes) are not done here yet.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import secrets
import socket
import threading
import time
import uuid

from fieldbus.can_bus import open_bus
from fieldbus.zenoh_session import open_session
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from local_unit.zenoh_link import open_link
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO

from .model_file import load_toml
from .spec import DesignSpec, ModelSpec

FOREVER = 10 ** 9         # samples the plant node is told to run (the rig stops it)
FACTORY_Q = 1e-3          # the start set's weight on (y0 - y)^2: a slow integral action
RX_QUEUE = 1 << 20        # the recorder's bus holds this many frames unread (identification takes a while)


def free_port() -> int:
    """A loopback TCP port nothing is bound to now (the OS picks it; the rig binds it at once)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def factory_set(base: DesignSpec, dt: float, action: float = 1.0):
    """The unit's start set: a slow design (q = ``FACTORY_Q``) for a placeholder SOPDT at the rig's period ``dt``
    (version 1), gentle enough to hold most lag plants near the set-point before they are tuned. ``action``:
    the sign of the placeholder's gain, as a PID's direct/reverse action is commissioned (a reverse-acting
    plant under a direct-acting set is positive feedback: its output drifts before any experiment)."""
    from .pipeline import build
    model = ModelSpec(kind="sopdt", dt_s=dt, gain=-1.0 if action < 0 else 1.0)
    spec = dataclasses.replace(base, model=model, q=FACTORY_Q, h=1.0, r=1.0, alpha=0.0, observer="deadbeat",
                               version=1)
    return build(spec).gainset


def action_of(model) -> float:
    """The plant's direct (+1) or reverse (-1) action: the sign of its DC gain (+1 if it has none)."""
    from .errors import ModelError
    from .models import dc_gain
    try:
        return -1.0 if dc_gain(model) < 0 else 1.0
    except ModelError:                  # a pole at z = 1 (an integrator): no DC gain to take the sign of
        return 1.0


def _wait_up(session, unit, node: int, timeout_s: float = 20.0) -> None:
    """Until the unit closes samples and its state queryable answers (RuntimeError after ``timeout_s``)."""
    from . import link
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if unit.last_sample >= 3 and link.query_state(session, node, timeout_s=0.5).get(node):
            return
        time.sleep(0.02)
    raise link.LinkError(f"tune --sim: the simulated unit did not come up within {timeout_s:g} s")


def _plant_thread(pnode: PlantNode, period_s: float | None, stop: threading.Event) -> threading.Thread:
    """The plant node's thread: real time every ``period_s``, or lockstep when it is None."""
    if period_s is None:
        return threading.Thread(target=pnode.lockstep, args=(FOREVER,), kwargs={"stop": stop}, daemon=True)
    return threading.Thread(target=pnode.realtime, args=(FOREVER, period_s), kwargs={"stop": stop}, daemon=True)


@dataclasses.dataclass
class SimRig:
    """What :func:`sim_rig` yields: the supervisor's session, a bus for the recorder, the key, the unit, and
    where a supervisor outside the rig reaches them (the vbus ``channel``, the Zenoh ``port``), the plant's ``dt_s``."""
    session: object
    bus: object
    key: bytes
    unit: Unit
    node: int
    channel: str = ""
    port: int = 0
    dt_s: float = 0.0          # the plant's sample period (its model time per SYNC)


@contextlib.contextmanager
def sim_rig(plant_path, base: DesignSpec, *, period_s: float | None = 0.01, noise: float = 0.0, seed: int = 0,
            port: int | None = None):
    """Start plant, unit and link (threads); yield a :class:`SimRig`; stop them all on exit.

    ``period_s``: wall seconds per sample, or None for lockstep (as fast as the unit answers).
    """
    model = load_toml(plant_path, any_delay=True)    # the plant's model (any dead time): handed to the plant only
    gs = factory_set(base, float(model.dt_s), action_of(model))   # commissioned: the plant's action only
    key, channel, port = secrets.token_bytes(32), f"tune-{uuid.uuid4().hex[:12]}", port or free_port()
    stop = threading.Event()
    with contextlib.ExitStack() as stack:
        unit = Unit(gs, base.node, setpoint=0.0)
        stack.enter_context(open_link(unit, port=port, key=key))
        session = stack.enter_context(open_session(port=port))
        rec_bus = stack.enter_context(open_bus("vbus", channel, rx_queue_size=RX_QUEUE))
        unit_bus = stack.enter_context(open_bus("vbus", channel))
        plant = PlantIO(LinearPlant(model.A, model.B, model.C), base.adc, base.dac, noise_std=noise, seed=seed)
        pnode = PlantNode(stack.enter_context(open_bus("vbus", channel)), {base.node: plant})
        threads = [threading.Thread(target=run_unit, args=(unit_bus, unit), kwargs={"stop": stop}, daemon=True),
                   _plant_thread(pnode, period_s, stop)]
        stack.callback(lambda: [t.join(5.0) for t in threads])
        stack.callback(stop.set)
        for t in threads:
            t.start()
        _wait_up(session, unit, base.node)
        yield SimRig(session, rec_bus, key, unit, base.node, channel, port, float(model.dt_s))


def tune_on(rig: SimRig, spec, wrap=None) -> tuple:
    """:func:`supervisor.tuner.tune_design` on ``rig``: the samples from its bus, the modes and the push over its
    Zenoh session signed with its key (``wrap(link)``, when given, is the link used: a benchmark times its
    push). Returns (report, :class:`supervisor.tuning.Tuned`)."""
    from .experiment_io import tune_over
    return tune_over(rig.session, rig.bus, rig.node, rig.key, spec, wrap)


def write_state_space_toml(path, model) -> None:
    """Write ``model`` (A, B, C, dt, name) in the state-space form that :func:`supervisor.model_file.load_toml`
    reads back (numbers with ``repr``: bit for bit)."""
    def vec(v) -> str:
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"
    rows = ", ".join(vec(r) for r in model.A)
    with open(path, "w") as fh:
        fh.write(f"name = {json.dumps(model.name)}\ndt = {float(model.dt_s)!r}\nA = [{rows}]\n"
                 f"B = {vec(model.B.ravel())}\nC = {vec(model.C.ravel())}\n")
