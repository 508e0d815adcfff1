"""Test support for the Zenoh link: paper gain sets, a fake CAN driver (and ``free_port``, from ``ports``).

Also runnable as a unit process for the multi-process tests::

    python tests/zenoh_helpers.py [--port P] --node N --gainset FILE [--period S] [--store F] [--key-file F]

It prints ``ready <zid>`` once its link is up, steps the unit on the simulated plant
every ``--period`` seconds, and on SIGTERM prints ``samples N max_step_s T`` and exits.
Without ``--key-file`` its link accepts unsigned sets (a test double, not ``local-unit``).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from loophelpers import ADC, DAC, A, B, C, F, K_R1, model_dict, paper_K  # noqa: E402
from ports import free_port  # noqa: E402,F401  (re-exported: the tests import it from here)

from contract import frames as fr  # noqa: E402
from contract import gainset  # noqa: E402

NODE = 1


def make_doc(version: int, node: int = NODE, design: str = "r1", key: bytes | None = None) -> dict:
    """A sealed paper gain set with the full design record, so level-1 verification passes."""
    from supervisor.quantise import quantise
    r, alpha = (1.0, 0.0) if design == "r1" else (0.2, 0.8)
    K = K_R1 if design == "r1" else paper_K(r, alpha)
    return quantise(A, B, C, K, F, adc=ADC, dac=DAC, u_min=-2.0, u_max=2.0, node=node, version=version, key=key,
                    design={"model": model_dict(), "K": list(map(float, K)), "f": list(map(float, F)),
                            "r": r, "alpha": alpha})


def make_gs(version: int, node: int = NODE, design: str = "r1", key: bytes | None = None):
    return gainset.parse(make_doc(version, node, design, key))


def step(unit, io, l: int) -> int:
    """Feed sample l by hand (SYNC, then the plant's ADC frame) and apply the DAC; return the DAC count."""
    unit.on_sync(l)
    frames = unit.on_frame(*fr.encode(fr.Adc(node=unit.node, value=io.sample(l), sample=l & 0xFFFF,
                                             counter=l & 0xF)))
    dac = fr.decode(*frames[-1]).value
    io.apply(l, dac)
    return dac


def plant_io():
    from plant_sim.plant import LinearPlant, PlantIO
    return PlantIO(LinearPlant(A, B, C), ADC, DAC)


class Driver:
    """A fake CAN driver: steps ``unit`` on the simulated plant every ``period_s`` in a thread."""

    def __init__(self, unit, period_s: float = 0.005):
        self.unit, self.period, self.io = unit, period_s, plant_io()
        self.samples, self.max_step_s = 0, 0.0
        self._stop, self.running = threading.Event(), threading.Event()
        self.running.set()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        nxt = time.monotonic()
        while not self._stop.is_set():
            if not self.running.is_set():          # paused by the test (``running.clear()``)
                self.running.wait(0.05)
                nxt = time.monotonic()
                continue
            t0 = time.perf_counter()
            step(self.unit, self.io, self.samples)
            self.max_step_s = max(self.max_step_s, time.perf_counter() - t0)
            self.samples += 1
            nxt += self.period
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5)


def wait_until(pred, timeout_s: float = 5.0, what: str = "condition"):
    """Poll ``pred()`` until truthy (returned) or raise AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


def main(argv=None) -> int:
    from fieldbus.zenoh_session import open_session
    from fieldbus.keyfile import read_key_file
    from local_unit.store import Store, startup_gainset
    from local_unit.unit import Unit
    from local_unit.zenoh_link import ZenohLink
    p = argparse.ArgumentParser()
    p.add_argument("--port", type=int, default=None, help="default: the default config's 7447")
    p.add_argument("--node", type=int, default=NODE)
    p.add_argument("--gainset", required=True)
    p.add_argument("--period", type=float, default=0.01)
    p.add_argument("--store", default=None)
    p.add_argument("--key-file", default=None)
    args = p.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    key = read_key_file(args.key_file) if args.key_file else None
    unit = Unit(startup_gainset(args.gainset, args.store, node=args.node, key=key), args.node, setpoint=1.0)
    with open_session(port=args.port) as session, \
            ZenohLink(unit, session, key=key, store=Store(args.store) if args.store else None,
                      allow_unsigned=key is None), \
            Driver(unit, args.period) as drv:
        print(f"ready {session.zid()}", flush=True)
        stop.wait()
    print(f"samples {drv.samples} max_step_s {drv.max_step_s:.6f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
