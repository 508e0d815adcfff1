"""How much latency the local unit adds on CAN, and how many lockstep samples per second one bus carries.

    python bench/bench_can_latency.py [--rounds N] [--steps N] [-i IFACE -c CHANNEL]

Latency: the median round trip ADC frame out -> DAC frame back through a
:class:`local_unit.node.Node` (thread, own bus), as a ratio to the median round trip of a
bare python-can echo (thread, own bus: receive, send the same data back) over the same bus
in the same run, so the number does not depend on how fast this machine is. Throughput:
``plant_sim.node.PlantNode.lockstep`` against 1, 4 and 16 units on one bus. Bus: socketcan
vcan0 if it exists, else python-can's virtual bus (all threads of this process).
"""
from __future__ import annotations

import argparse
import os
import statistics
import threading
import time
import uuid

import can
import numpy as np

from contract import frames as fr
from contract import gainset
from contract.scaling import Converter
from local_unit.node import open_bus
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from plant_sim.node import PlantNode
from plant_sim.plant import LinearPlant, PlantIO
from supervisor.quantise import quantise

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]])
B = np.array([0.968, 0.264, 0.235])
C = np.array([1.0, 0.0, 0.0])
ADC = Converter.from_range(12, -2.0, 4.0)
DAC = Converter.from_range(12, -2.0, 2.0)
ECHO_ID = 0x7F0


def paper_gainset(node: int) -> gainset.GainSet:
    """The paper's r = 1 design (K printed in DIGEST.md) for ``node``."""
    return gainset.parse(quantise(A, B, C, [0.58540, 0.0, 0.58540, 0.31732], [1.0, 0.632, 0.632 ** 2],
                                  adc=ADC, dac=DAC, u_min=-2.0, u_max=2.0, node=node, version=1))


def _echo(bus, stop):
    while not stop.is_set():
        msg = bus.recv(0.05)
        if msg is not None and msg.arbitration_id != ECHO_ID + 1:
            bus.send(can.Message(arbitration_id=ECHO_ID + 1, data=msg.data, is_extended_id=False))


def _round_trips(bus, frames, reply_id, rounds):
    times = []
    for k in range(rounds):
        arbitration_id, data = frames(k)
        t0 = time.perf_counter()
        bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
        while True:
            msg = bus.recv(5.0)
            if msg is None:
                raise RuntimeError(f"no reply 0x{reply_id:03X} within 5 s (round {k})")
            if msg.arbitration_id == reply_id:
                break
        times.append(time.perf_counter() - t0)
    return statistics.median(times[rounds // 10:])        # the first tenth is warm-up


def _serve(cfg, target, make_args, body):
    """Run ``target(bus, *make_args(), stop=...)`` in a thread on its own bus while ``body(driver bus)`` runs."""
    stop = threading.Event()
    with open_bus(*cfg) as drv, open_bus(*cfg) as bus:
        t = threading.Thread(target=lambda: target(bus, *make_args(), stop=stop), daemon=True)
        t.start()
        try:
            return body(drv)
        finally:
            stop.set()
            t.join(5)


def latency(cfg, rounds: int) -> dict:
    """Median round trips (s) of a bare echo (measured before and after) and of the unit; their ratio."""
    def echo_once():
        return _serve(cfg, lambda bus, stop: _echo(bus, stop), tuple,
                      lambda drv: _round_trips(drv, lambda k: (ECHO_ID, bytes(8)), ECHO_ID + 1, rounds))

    def adc(k):
        return fr.encode(fr.Adc(node=1, value=2000 + (k & 7), sample=k & 0xFFFF, counter=k))

    before = echo_once()
    unit = _serve(cfg, run_unit, lambda: (Unit(paper_gainset(1), setpoint=1.0),),
                  lambda drv: _round_trips(drv, adc, fr.DAC_BASE + 1, rounds))
    echo = (before + echo_once()) / 2
    return {"echo_s": echo, "unit_s": unit, "ratio": unit / echo, "added_ratio": (unit - echo) / echo}


def throughput(cfg, loops: int, steps: int) -> dict:
    """Lockstep samples per second with ``loops`` units (nodes 1..loops) on one bus, and what was lost."""
    stop = threading.Event()
    buses = [open_bus(*cfg) for _ in range(loops + 1)]
    units = [Unit(paper_gainset(n), setpoint=1.0) for n in range(1, loops + 1)]
    threads = [threading.Thread(target=run_unit, args=(b, u), kwargs={"stop": stop, "max_samples": steps},
                                daemon=True) for b, u in zip(buses[1:], units)]
    try:
        for t in threads:
            t.start()
        pn = PlantNode(buses[0], {n: PlantIO(LinearPlant(A, B, C), ADC, DAC) for n in range(1, loops + 1)})
        t0 = time.perf_counter()
        stats = pn.lockstep(steps, dac_timeout_s=5.0)
        elapsed = time.perf_counter() - t0
    finally:
        stop.set()
        for t in threads:
            t.join(5)
        for b in buses:
            b.shutdown()
    unit_faults = {k: sum(u.faults[k] for u in units) for k in units[0].faults}
    return {"rate": steps / elapsed, "missing": stats["missing"],
            "faults": {k: v for k, v in unit_faults.items() if v}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=500, help="latency round trips each (default 500)")
    p.add_argument("--steps", type=int, default=300, help="lockstep samples per run (default 300)")
    p.add_argument("-i", "--interface", default=None)
    p.add_argument("-c", "--channel", default=None)
    args = p.parse_args(argv)
    iface = args.interface or ("socketcan" if os.path.exists("/sys/class/net/vcan0") else "virtual")
    cfg = (iface, args.channel or ("vcan0" if iface == "socketcan" else f"latency-{uuid.uuid4().hex[:8]}"))
    lat = latency(cfg, args.rounds)
    print(f"bus: {cfg[0]} {cfg[1]}")
    print(f"{'round trip (median)':<34} {'us':>9} {'x echo':>7}")
    print(f"{'bare python-can echo':<34} {lat['echo_s'] * 1e6:>9.1f} {1.0:>7.2f}")
    print(f"{'local unit, ADC in -> DAC out':<34} {lat['unit_s'] * 1e6:>9.1f} {lat['ratio']:>7.2f}")
    print(f"{'added by the unit (unit - echo)':<34} {(lat['unit_s'] - lat['echo_s']) * 1e6:>9.1f} "
          f"{lat['added_ratio']:>7.2f}")
    print(f"\n{'loops on one bus':<18} {'samples/s':>10} {'loop-samples/s':>15} {'DAC missing':>12}  unit faults")
    for loops in (1, 4, 16):
        r = throughput(cfg, loops, args.steps)
        print(f"{loops:<18} {r['rate']:>10.0f} {r['rate'] * loops:>15.0f} {r['missing']:>12}  {r['faults'] or '-'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
