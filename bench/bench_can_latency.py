"""How much latency the local unit adds on CAN, and how many lockstep loop-samples per second one bus carries.

    python -m bench.bench_can_latency [--rounds N] [--steps N] [--cycles N] [-i IFACE -c CHANNEL]

Latency: the median round trip ADC frame out -> DAC frame back through a
:class:`local_unit.node.Node` (thread, own bus), as a ratio to the median round trip of a
bare python-can echo (thread, own bus: receive, send the same data back) over the same bus
in the same run (the two alternate in blocks), so the number does not depend on how fast
this machine is. Throughput: ``plant_sim.node.PlantNode.lockstep`` against 1, 4 and 16 units
on one bus (every node with its acceptance filters), in cycles interleaved with 1-loop runs and
echo blocks (:func:`measure`). Bus: socketcan vcan0 if it exists, else the project's in-process
``vbus`` (all threads of this process); python-can's ``virtual`` bus is measured beside it,
because it copies every frame to every bus object before filtering, so there more loops carry
fewer loop-samples per second in all.

:func:`rows` gives the same figures as rows of :func:`bench.common.row` for ``python -m bench``:
the latency against the bare echo, the 1-loop sample rate against the bare echo's round-trip
rate, and the 4- and 16-loop loop-sample rates against the 1-loop rate on the same bus (all
measured in one run; each row's ``ratio`` is the median of the ratios of adjacent blocks, so it
may differ a little from ``value / baseline``, which are medians of the blocks themselves).
"""
from __future__ import annotations

import argparse
import os
import sys
import statistics
import threading
import time
import uuid

import can
import numpy as np

if not __package__:                  # run as a script (python bench/bench_can_latency.py): find the bench package
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from bench.common import print_table, row  # noqa: E402
from contract import frames as fr
from contract import gainset
from contract.scaling import Converter
from fieldbus.can_bus import open_bus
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
    """The paper's r = 1 design (K in docs/paper.md) for ``node``."""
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


def latency(cfg, rounds: int, blocks: int = 10) -> dict:
    """Median round trips (s) of a bare echo and of the unit, and their ratio.

    The two alternate in ``blocks`` blocks of ``rounds // blocks`` round trips (echo, unit, echo,
    ..., unit, echo: a fresh thread, bus and unit each), so a change of machine load during the run
    (this machine flips between a fast and a slow mode) hits both alike. ``ratio`` is the median
    over the unit blocks of the unit's block median over the mean of the two echo blocks around it;
    ``echo_s`` and ``unit_s`` are the medians of the block medians.
    """
    per = max(10, rounds // blocks)

    def echo_block():
        return _serve(cfg, lambda bus, stop: _echo(bus, stop), tuple,
                      lambda drv: _round_trips(drv, lambda k: (ECHO_ID, bytes(8)), ECHO_ID + 1, per))

    def adc(k):
        return fr.encode(fr.Adc(node=1, value=2000 + (k & 7), sample=k & 0xFFFF, counter=k))

    def unit_block():
        return _serve(cfg, run_unit, lambda: (Unit(paper_gainset(1), setpoint=1.0),),
                      lambda drv: _round_trips(drv, adc, fr.DAC_BASE + 1, per))

    echoes, units = [echo_block()], []
    for _ in range(max(1, blocks)):
        units.append(unit_block())
        echoes.append(echo_block())
    ratios = [u / ((e0 + e1) / 2) for u, e0, e1 in zip(units, echoes, echoes[1:])]
    ratio = statistics.median(ratios)
    return {"echo_s": statistics.median(echoes), "unit_s": statistics.median(units),
            "ratio": ratio, "added_ratio": ratio - 1.0, "ratios": ratios}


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
    return {"rate": steps / elapsed, "loop_rate": steps * loops / elapsed, "missing": stats["missing"],
            "faults": {k: v for k, v in unit_faults.items() if v}}


LOOPS = (1, 4, 16)


def default_bus(interface=None, channel=None) -> tuple[str, str]:
    """socketcan vcan0 when it exists, else a fresh channel of the project's vbus."""
    iface = interface or ("socketcan" if os.path.exists("/sys/class/net/vcan0") else "vbus")
    return iface, channel or ("vcan0" if iface == "socketcan" else f"latency-{uuid.uuid4().hex[:8]}")


def _merge(runs: list[dict]) -> dict:
    faults: dict = {}
    for r in runs:
        for k, v in r["faults"].items():
            faults[k] = faults.get(k, 0) + v
    return {"rate": statistics.median(r["rate"] for r in runs), "loop_rate": statistics.median(r["loop_rate"] for r in runs),
            "missing": sum(r["missing"] for r in runs), "faults": faults}


def measure(cfg, rounds: int = 2000, steps: int = 300, cycles: int = 3, loops=LOOPS) -> dict:
    """Latency (:func:`latency`) and lockstep throughput on bus ``cfg``, every figure against a same-run baseline.

    Throughput runs in ``cycles`` cycles of (a bare echo block, 1 loop, 4 loops, 16 loops) and a last
    (echo block, 1 loop), each lockstep run ``steps`` samples: the 1-loop rate is compared with the
    round-trip rate of the echo block just before it, each other rate with the mean of the 1-loop rates
    just before and after it; the ratios are the medians over the cycles.
    """
    lat = latency(cfg, rounds)
    per = max(10, rounds // 10)
    runs: dict = {n: [] for n in loops}
    ones, echoes = [], []

    def one():
        echoes.append(_serve(cfg, lambda bus, stop: _echo(bus, stop), tuple,
                             lambda drv: _round_trips(drv, lambda k: (ECHO_ID, bytes(8)), ECHO_ID + 1, per)))
        ones.append(throughput(cfg, 1, steps))

    for _ in range(max(1, cycles)):
        one()
        for n in loops:
            if n != 1:
                runs[n].append(throughput(cfg, n, steps))
    one()
    runs[1] = ones
    ratios = {1: statistics.median(r["rate"] * e for r, e in zip(ones, echoes))}
    for n in loops:
        if n != 1:
            ratios[n] = statistics.median(r["loop_rate"] / ((a["rate"] + b["rate"]) / 2)
                                          for r, a, b in zip(runs[n], ones, ones[1:]))
    return {"bus": cfg, "latency": lat, "echo_block_s": echoes, "throughput": {n: _merge(runs[n]) for n in loops},
            "throughput_ratio": ratios}


def scaling(cfg, steps: int, cycles: int, loops: int = 16) -> dict:
    """Lockstep loop-samples/s of ``loops`` loops over the 1-loop rate on bus ``cfg``, interleaved
    (1, N, 1, N, ..., 1): the ratio is the median over the N-loop runs of N's over the mean of its neighbours."""
    ones, many = [throughput(cfg, 1, steps)], []
    for _ in range(max(1, cycles)):
        many.append(throughput(cfg, loops, steps))
        ones.append(throughput(cfg, 1, steps))
    ratio = statistics.median(r["loop_rate"] / ((a["rate"] + b["rate"]) / 2) for r, a, b in zip(many, ones, ones[1:]))
    return {"bus": cfg, "loops": loops, "one": _merge(ones), "many": _merge(many), "ratio": ratio}


def rows_from(m: dict, virtual: dict | None = None) -> list[dict]:
    """The rows of :func:`bench.common.row`; ``ratio`` is the median of the same-run ratios (see :func:`measure`).

    ``virtual``: a :func:`scaling` on python-can's virtual bus, shown beside the project's bus.
    """
    lat, thr, ratios = m["latency"], m["throughput"], m["throughput_ratio"]
    bus = m["bus"][0]
    out = [dict(row("local unit ADC in -> DAC out round trip (median)", lat["unit_s"], lat["echo_s"],
                    "bare python-can echo round trip, same bus"), ratio=lat["ratio"])]
    one = thr[1]["rate"]
    out.append(dict(row("lockstep samples/s, 1 loop on one bus", one, 1.0 / statistics.median(m["echo_block_s"]),
                        "bare echo round trips/s, same bus", unit="1/s"), ratio=ratios[1]))
    for n, r in thr.items():
        if n != 1:
            out.append(dict(row(f"lockstep loop-samples/s, {n} loops on one bus ({bus})", r["loop_rate"], one,
                                "lockstep samples/s with 1 loop, same bus", unit="1/s"), ratio=ratios[n]))
    if virtual is not None:
        out.append(dict(row(f"lockstep loop-samples/s, {virtual['loops']} loops on python-can's virtual bus",
                            virtual["many"]["loop_rate"], virtual["one"]["rate"],
                            "lockstep samples/s with 1 loop, same bus", unit="1/s"), ratio=virtual["ratio"]))
    for n, r in thr.items():
        if r["missing"] or r["faults"]:
            print(f"warning: lockstep with {n} loops: {r['missing']} DAC frames missing, unit faults "
                  f"{r['faults'] or '-'} (the rate is suspect)", file=sys.stderr)
    return out


def rows(rounds: int = 2000, steps: int = 300, cycles: int = 3, interface=None, channel=None) -> list[dict]:
    """The rows for ``python -m bench`` (the default bus, and python-can's virtual bus for comparison)."""
    m = measure(default_bus(interface, channel), rounds, steps, cycles)
    return rows_from(m, scaling(default_bus("virtual"), steps, cycles))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench_can_latency", description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=2000, help="latency round trips each, in 10 blocks (default 2000)")
    p.add_argument("--steps", type=int, default=300, help="lockstep samples per run (default 300)")
    p.add_argument("--cycles", type=int, default=3, help="lockstep cycles of 1, 4, 16 loops (default 3)")
    p.add_argument("-i", "--interface", default=None)
    p.add_argument("-c", "--channel", default=None)
    args = p.parse_args(argv)
    m = measure(default_bus(args.interface, args.channel), args.rounds, args.steps, args.cycles)
    virtual = scaling(default_bus("virtual"), args.steps, args.cycles)
    lat = m["latency"]
    print(f"bus: {m['bus'][0]} {m['bus'][1]} (and python-can's virtual bus for the loop scaling)")
    print(f"{'round trip (median of blocks)':<34} {'us':>9} {'x echo':>7}")
    print(f"{'bare python-can echo':<34} {lat['echo_s'] * 1e6:>9.1f} {1.0:>7.2f}")
    print(f"{'local unit, ADC in -> DAC out':<34} {lat['unit_s'] * 1e6:>9.1f} {lat['ratio']:>7.2f}")
    print(f"{'added by the unit (unit - echo)':<34} {(lat['unit_s'] - lat['echo_s']) * 1e6:>9.1f} "
          f"{lat['added_ratio']:>7.2f}")
    print(f"unit/echo per block: {' '.join(f'{r:.2f}' for r in lat['ratios'])}")
    print(f"\n{'loops on one bus':<18} {'samples/s':>10} {'loop-samples/s':>15} {'DAC missing':>12}  unit faults")
    for loops, r in m["throughput"].items():
        print(f"{loops:<18} {r['rate']:>10.0f} {r['loop_rate']:>15.0f} {r['missing']:>12}  {r['faults'] or '-'}")
    for name, r in (("1 (virtual)", virtual["one"]), (f"{virtual['loops']} (virtual)", virtual["many"])):
        print(f"{name:<18} {r['rate']:>10.0f} {r['loop_rate']:>15.0f} {r['missing']:>12}  {r['faults'] or '-'}")
    print()
    print_table(rows_from(m, virtual))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
