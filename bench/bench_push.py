"""Push-to-ack latency of a gain set over Zenoh vs a bare Zenoh put/subscribe round trip.

    python -m bench.bench_push [--pushes N] [--period S] [--port P]

A unit runs in a thread, stepped every ``--period`` seconds by a fake driver (SYNC + ADC
frames from the simulated plant), with its :class:`local_unit.zenoh_link.ZenohLink` on
one loopback session; the supervisor pushes N gain sets (rising versions) from a second
session with :func:`supervisor.link.push` and times each until its ack (which the unit
sends only after its loop applied the set at a sample boundary). Baseline, same run,
same two sessions, one before each push: a bare put on a ping key answered by a put on
a pong key from the other session's subscriber callback. Medians and p99, and their
ratios, are printed; nothing is asserted. The ack includes up to one sample period of waiting for the next
boundary (half a period on average: pushes are de-phased from the sample clock by a
random pause), so the ratio depends on ``--period``. Zenoh listens on a free loopback port
(never the default 7447) unless ``--port`` is given.

Fan-out (:func:`fanout`): 16 units in threads, one push to all of them at once
(:func:`supervisor.rollout.push_many`, until every ack) against one push to a single unit,
alternating in the same run.

:func:`rows` gives the medians and p99s as rows of :func:`bench.common.row` for ``python -m bench``.
"""
from __future__ import annotations

import argparse
import contextlib
import queue
import random
import socket
import statistics
import sys
import threading
import time

import numpy as np

from bench.common import machine, row
from contract import frames as fr
from contract import gainset
from contract.scaling import Converter
from fieldbus.zenoh_session import open_session
from local_unit.unit import Unit
from local_unit.zenoh_link import ZenohLink
from plant_sim.plant import LinearPlant, PlantIO
from supervisor import link
from supervisor.quantise import quantise

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.632]])
B = np.array([0.968, 0.264, 0.235])
C = np.array([1.0, 0.0, 0.0])
ADC, DAC = Converter.from_range(12, -2.0, 4.0), Converter.from_range(12, -2.0, 2.0)


def paper_doc(version: int) -> dict:
    return quantise(A, B, C, [0.58540, 0.0, 0.58540, 0.31732], [1.0, 0.632, 0.632 ** 2], adc=ADC, dac=DAC,
                    u_min=-2.0, u_max=2.0, node=1, version=version)


def drive(unit: Unit, period_s: float, stop: threading.Event) -> None:
    """The fake CAN driver: one sample every ``period_s`` on the simulated plant."""
    io, l, nxt = PlantIO(LinearPlant(A, B, C), ADC, DAC), 0, time.monotonic()
    while not stop.is_set():
        unit.on_sync(l)
        out = unit.on_frame(*fr.encode(fr.Adc(node=unit.node, value=io.sample(l), sample=l & 0xFFFF, counter=l & 0xF)))
        io.apply(l, fr.decode(*out[-1]).value)
        l += 1
        nxt += period_s
        stop.wait(max(0.0, nxt - time.monotonic()))


class BareEcho:
    """put ping from ``a``; ``b``'s subscriber puts pong; ``a`` waits for it (a context manager)."""

    def __init__(self, a, b, match_timeout_s: float = 10.0):
        self.got: queue.Queue = queue.Queue()
        self.pong = b.declare_publisher("bench/pong")
        self.echo = b.declare_subscriber("bench/ping", lambda s: self.pong.put(s.payload.to_bytes()))
        self.back = a.declare_subscriber("bench/pong", lambda s: self.got.put(time.perf_counter()))
        self.ping = a.declare_publisher("bench/ping")
        deadline = time.monotonic() + match_timeout_s
        while not (self.ping.matching_status.matching and self.pong.matching_status.matching):
            if time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"bare round trip: the two Zenoh sessions did not match within "
                                   f"{match_timeout_s:g} s")
            time.sleep(0.005)

    def round_trip(self) -> float:
        t0 = time.perf_counter()
        self.ping.put(b"x" * 1500)              # about a gain set's envelope size
        return self.got.get(timeout=5) - t0

    def close(self) -> None:
        for e in (self.echo, self.back, self.ping, self.pong):   # the echo callback uses pong: undeclare it first
            e.undeclare()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def bare_round_trips(a, b, n: int) -> list[float]:
    """``n`` bare round trips in a row (see :class:`BareEcho`)."""
    with BareEcho(a, b) as echo:
        return [echo.round_trip() for _ in range(n)]


def stats(times: list[float]) -> tuple[float, float]:
    ts = sorted(times)
    return statistics.median(ts), ts[min(len(ts) - 1, int(0.99 * len(ts)))]


def run(pushes: int = 200, period_s: float = 0.001, port: int | None = None) -> list[tuple]:
    port = _free_port() if port is None else port
    base = paper_doc(1)
    docs = [gainset.seal(dict(base, version=v)) for v in range(2, pushes + 2)]
    unit, stop = Unit(gainset.parse(base), setpoint=1.0), threading.Event()
    with open_session(port=port) as us, ZenohLink(unit, us, allow_unsigned=True), open_session(port=port) as sup:
        t = threading.Thread(target=drive, args=(unit, period_s, stop), daemon=True)
        t.start()
        try:
            bare, total, put_to_ack = [], [], []
            rng = random.Random(0)
            with BareEcho(sup, us) as echo:
                for _ in range(10):                       # warm-up
                    echo.round_trip()
                for doc in docs:                          # interleaved: one bare round trip per push
                    bare.append(echo.round_trip())
                    time.sleep(rng.uniform(0.0, period_s))  # de-phase from the sample clock (pushes right
                    t0 = time.perf_counter()              # after an ack would always wait a whole period)
                    ack = link.push(sup, 1, doc, timeout_s=5.0)
                    total.append(time.perf_counter() - t0)
                    if not ack.get("ok"):
                        raise RuntimeError(f"push of version {doc['version']} rejected: {ack.get('reason')}")
                    put_to_ack.append(ack["latency_s"])
        finally:
            stop.set()
            t.join(5)
    b_med, b_p99 = stats(bare)
    rows = [("bare Zenoh put -> subscriber -> put round trip", *stats(bare))]
    for name, ts in (("gain set put -> applied ack (ack latency)", put_to_ack),
                     ("supervisor.link.push() call, declare to ack", total)):
        med, p99 = stats(ts)
        rows.append((name, med, p99, med / b_med, p99 / b_p99))
    return rows


def fanout(units: int = 16, rounds: int = 20, period_s: float = 0.001, port: int | None = None) -> dict:
    """Median time of one push to ``units`` units at once (:func:`supervisor.rollout.push_many`) and of
    one push to a single unit (:func:`supervisor.link.push`), alternating, in the same run.

    The units are threads of this process, their links on one Zenoh session, each stepped every
    ``period_s`` by a fake driver; the supervisor pushes from a second session. Each push is acked
    once the loop applied it at its next sample boundary.
    """
    from supervisor import rollout
    port = _free_port() if port is None else port
    nodes = list(range(1, units + 1))
    docs = {n: dict(paper_doc(1), node=n) for n in nodes}
    made = {n: Unit(gainset.parse(gainset.seal(docs[n])), setpoint=1.0) for n in nodes}
    stop, single, many = threading.Event(), [], []
    with open_session(port=port) as us, contextlib.ExitStack() as stack, open_session(port=port) as sup:
        for u in made.values():
            stack.enter_context(ZenohLink(u, us, allow_unsigned=True))
        threads = [threading.Thread(target=drive, args=(u, period_s, stop), daemon=True) for u in made.values()]
        for t in threads:
            t.start()
        try:
            version = 2
            for k in range(rounds + 2):               # the first two of each are warm-up
                t0 = time.perf_counter()
                ack = link.push(sup, 1, gainset.seal(dict(docs[1], version=version)), timeout_s=10.0)
                single.append(time.perf_counter() - t0)
                version += 1
                batch = {n: gainset.seal(dict(docs[n], version=version)) for n in nodes}
                t0 = time.perf_counter()
                acks = rollout.push_many(sup, batch, timeout_s=10.0)
                many.append(time.perf_counter() - t0)
                version += 1
                bad = [n for n, a in acks.items() if not a.get("ok")] + ([] if ack.get("ok") else [1])
                if bad:
                    raise RuntimeError(f"fan-out push refused by node(s) {bad}")
        finally:
            stop.set()
            for t in threads:
                t.join(5)
    single, many = single[2:], many[2:]
    return {"units": units, "single_s": statistics.median(single), "many_s": statistics.median(many),
            "ratio": statistics.median(m / s for m, s in zip(many, single))}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fanout_rows(units: int = 16, rounds: int = 20) -> list[dict]:
    """The fan-out row for ``python -m bench``: a push to ``units`` units over a push to one (same run)."""
    f = fanout(units, rounds)
    return [dict(row(f"gain set pushed to {units} units at once, until every ack (median)", f["many_s"],
                     f["single_s"], "gain set pushed to 1 unit, same run (median)"), ratio=f["ratio"])]


def rows(pushes: int = 1000, period_s: float = 0.001, port: int | None = None, fanout_units: int = 16,
         fanout_rounds: int = 20) -> list[dict]:
    """Median and p99 of the applied ack and of the whole push() call, each over the bare round trip's;
    then the fan-out row (:func:`fanout_rows`)."""
    (_, b_med, b_p99), *measured = run(pushes, period_s, port)
    names = {"gain set put -> applied ack (ack latency)": "gain set push -> applied ack",
             "supervisor.link.push() call, declare to ack": "supervisor.link.push() call"}
    out = []
    for name, med, p99, _, _ in measured:
        out.append(row(f"{names[name]}, median", med, b_med, "bare Zenoh round trip, median"))
        out.append(row(f"{names[name]}, p99", p99, b_p99, "bare Zenoh round trip, p99"))
    return out + fanout_rows(fanout_units, fanout_rounds)


def print_rows(rows, pushes: int, period_s: float, file=None) -> None:
    print(f"machine: {machine()}; {pushes} pushes, unit stepped every {period_s * 1e3:g} ms", file=file)
    print(f"{'measurement':48s} {'median':>10s} {'p99':>10s} {'x bare med':>11s} {'x bare p99':>11s}", file=file)
    for r in rows:
        ratio = f"{r[3]:11.1f} {r[4]:11.1f}" if len(r) > 3 else f"{'1.0':>11s} {'1.0':>11s}"
        print(f"{r[0]:48s} {r[1] * 1e3:8.3f}ms {r[2] * 1e3:8.3f}ms {ratio}", file=file)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench_push", description=__doc__.splitlines()[0])
    p.add_argument("--pushes", type=int, default=200)
    p.add_argument("--period", type=float, default=0.001, metavar="S", help="sample period of the fake driver")
    p.add_argument("--port", type=int, default=None, help="loopback port (default: a free one)")
    p.add_argument("--fanout", type=int, default=16, metavar="N", help="units of the fan-out test (default 16)")
    args = p.parse_args(argv)
    print_rows(run(args.pushes, args.period, args.port), args.pushes, args.period)
    f = fanout(args.fanout, 20, args.period)
    print(f"push to {f['units']} units at once {f['many_s'] * 1e3:.2f} ms, to one {f['single_s'] * 1e3:.2f} ms: "
          f"x {f['ratio']:.2f} (median of same-run ratios)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
