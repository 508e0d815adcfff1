"""A running loop for the Zenoh rows: plant, unit and monitor threads on a virtual bus, the unit's Zenoh link.

:class:`LiveLoop` runs the paper's loop in real time (SYNC every ``period_s``) with the unit's
:class:`local_unit.zenoh_link.ZenohLink` on the default arrangement at a given loopback port,
with an HMAC key and a store; :meth:`LiveLoop.relink` closes the link and opens it on another
port while the loop runs on.
"""
from __future__ import annotations

import os
import threading
import time
import uuid

import can

from contract import gainset as gsmod
from fieldbus.zenoh_session import open_session
from local_unit.node import run as run_unit
from local_unit.store import Store
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink

from .harness import design, plant_io
from .soak import Canary, Monitor, SoakPlant

KEY = bytes(range(1, 33))
STEPS_MAX = 10 ** 7


def signed(doc: dict, key: bytes | None = KEY, **changes) -> dict:
    """``doc`` with ``changes``, sealed (and signed with ``key``)."""
    return gsmod.seal({**{k: v for k, v in doc.items() if k not in ("checksum", "signature")}, **changes}, key)


class LiveLoop:
    """The loop and its link (a context manager); ``unit``, ``store_path``, ``monitor``, ``plant``."""

    def __init__(self, folder: str, port: int, period_s: float = 0.05, version: int = 1):
        self.res = design()
        self.store_path = os.path.join(folder, "store.json")
        self.doc = signed(self.res.doc, version=version)
        Store(self.store_path).save(self.doc)
        self.unit = Unit(gsmod.parse(self.doc, key=KEY), setpoint=1.0)
        self.port, self.period = port, period_s
        self.stop = threading.Event()
        channel = f"faults-live-{uuid.uuid4().hex[:8]}"
        self.buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
        self.monitor = Monitor(self.buses[2], (self.unit.node,))
        self.plant = SoakPlant(self.buses[1], {self.unit.node: plant_io(self.res)})
        self.plant.missed = []
        self.monitor.trim = lambda: [t.clear() for t in self.plant.trace.values()]
        self.session = self.link = None
        self.canary = Canary()

    def __enter__(self):
        self.canary.__enter__()
        self.relink(self.port)
        self.threads = [threading.Thread(target=run_unit, args=(self.buses[0], self.unit), kwargs={"stop": self.stop},
                                         daemon=True),
                        threading.Thread(target=self.monitor.loop, args=(self.stop,), daemon=True),
                        threading.Thread(target=self.plant.realtime, args=(STEPS_MAX, self.period),
                                         kwargs={"stop": self.stop}, daemon=True)]
        for t in self.threads[:2]:
            t.start()
        deadline = time.monotonic() + 30
        while self.unit.node not in self.monitor.booted and time.monotonic() < deadline:
            time.sleep(0.01)
        self.threads[2].start()
        self.wait_samples(3)
        return self

    def relink(self, port: int) -> None:
        """(Re)open the unit's Zenoh session and link on ``port`` (the loop keeps running)."""
        self.unlink()
        self.port = port
        self.session = open_session(port=port)
        self.link = ZenohLink(self.unit, self.session, key=KEY, store=Store(self.store_path),
                              log=open(os.devnull, "w"))

    def unlink(self) -> None:
        if self.link is not None:
            self.link.close()
        if self.session is not None:
            self.session.close()
        self.link = self.session = None

    def wait_samples(self, n: int, timeout_s: float = 30.0) -> bool:
        """Wait until ``n`` more samples have closed; False if they did not within ``timeout_s``."""
        goal, deadline = self.unit.last_sample + n, time.monotonic() + timeout_s
        while self.unit.last_sample < goal:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def store_bytes(self) -> bytes:
        with open(self.store_path, "rb") as fh:
            return fh.read()

    def __exit__(self, *exc):
        self.canary.__exit__()
        self.stop.set()
        for t in getattr(self, "threads", []):
            t.join(5.0)
        self.unlink()
        for b in self.buses:
            b.shutdown()
