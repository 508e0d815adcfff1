"""What the in-process rows drive: the paper's designs, and a unit behind its frame interface or a bus.

Both targets answer ``send(cob_id, data, ...)`` and ``deadline()`` with ``(fault delta, frames
sent)``, so a row can feed the same stream to the unit's frame interface
(:class:`DirectTarget`) and to a :class:`local_unit.node.Node` over python-can's virtual bus with a
fake clock (:class:`BusTarget`), and judge both alike (:mod:`faults.judge`).
"""
from __future__ import annotations

import functools
import os
import random
import threading
import socket
import uuid

import can

from local_unit.node import Node
from local_unit.unit import Unit

from .judge import fault_delta


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Background:
    """A context manager running ``self._loop()`` on a daemon thread until ``self.stop`` is set at exit."""

    join_s = 2.0            # how long the exit waits for the loop to notice the stop

    def __init__(self):
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(self.join_s)

    def _loop(self) -> None:
        raise NotImplementedError


def child_env() -> dict:
    """The environment of a child process: this tree first on its path (``-m faults.child``, ``-m local_unit.cli``)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def free_port(rng=random) -> int:
    """A loopback port nothing holds, below the kernel's ephemeral range (as ``tests/ports.py`` picks them)."""
    for _ in range(200):
        port = rng.randint(20000, 32000)
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        if port != 7447:
            return port
    raise RuntimeError("faults: expected a free loopback port in 20000..32000, found none in 200 tries")


@functools.lru_cache(maxsize=None)
def design(r: float = 1.0, alpha: float = 0.0, version: int = 1, node: int = 1):
    """The paper model's design with disk (r, alpha) (:class:`supervisor.pipeline.Result`), built once."""
    from supervisor import pipeline
    from supervisor.spec import DesignSpec
    return pipeline.build(DesignSpec(r=r, alpha=alpha, version=version, node=node))


def plant_io(res):
    """The simulated plant of a design behind its converters (a fresh one each call)."""
    from plant_sim.plant import LinearPlant, PlantIO
    return PlantIO(LinearPlant(res.plant.A, res.plant.B, res.plant.C), res.adc, res.dac)


class DirectTarget:
    """A :class:`Unit` fed through ``on_frame`` / ``expire`` (standard data frames only)."""

    bus_kinds = False

    def __init__(self, unit: Unit):
        self.unit = unit

    def _run(self, fn):
        before = dict(self.unit.faults)
        frames = fn()
        return fault_delta(before, dict(self.unit.faults)), frames

    def send(self, cob_id: int, data: bytes, **flags):
        return self._run(lambda: self.unit.on_frame(cob_id, data))

    def deadline(self):
        return self._run(self.unit.expire)

    def close(self):
        pass


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class BusTarget:
    """A :class:`Node` serving ``unit`` on a fresh virtual channel; this side sends and reads back."""

    bus_kinds = True

    def __init__(self, unit: Unit, adc_timeout_s: float = 0.5):
        channel = f"faults-{uuid.uuid4().hex[:8]}"
        self.unit, self.clock = unit, FakeClock()
        self.tx = can.Bus(interface="virtual", channel=channel)
        self.node_bus = can.Bus(interface="virtual", channel=channel)
        self.node = Node(self.node_bus, unit, clock=self.clock, adc_timeout_s=adc_timeout_s, heartbeat_s=3600.0)
        self.timeout = adc_timeout_s
        self.node.poll()                        # the boot-up heartbeat
        self._drain()

    def _drain(self) -> list:
        out = []
        while (msg := self.tx.recv(0)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out

    def send(self, cob_id: int, data: bytes, *, extended=False, remote=False, error=False):
        before = dict(self.unit.faults)
        msg = can.Message(arbitration_id=cob_id, data=b"" if remote else data, is_extended_id=extended,
                          is_remote_frame=remote, is_error_frame=error, dlc=len(data) if remote else None)
        self.tx.send(msg)
        if not self.node.step_once(timeout=5.0):
            raise RuntimeError("the node did not take a frame sent on the virtual bus")
        return fault_delta(before, dict(self.unit.faults)), self._drain()

    def deadline(self):
        before = dict(self.unit.faults)
        self.clock.t += 2 * self.timeout
        self.node.poll()
        return fault_delta(before, dict(self.unit.faults)), self._drain()

    def close(self):
        self.tx.shutdown()
        self.node_bus.shutdown()
