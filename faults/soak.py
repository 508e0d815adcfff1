"""Row 10, soak: four loops on one bus in real time (10 minutes in the full run), a benchmark figure.

Four units (nodes 1-4, the paper's design) and one plant I/O node serving their four plants
run as threads on python-can's virtual bus, SYNC every 50 ms. A monitor on the bus checks that
each sample brings one normal DAC frame per node, fits the SYNC times to a line (the period's
drift) and takes the DAC latency. Memory is the process RSS after the warm-up and at the end
(the harness keeps its own records bounded, so what grows is the nodes'): tracemalloc would
slow every thread several times and make the loops late (the unit's memory under tracemalloc
is a test, ``tests/test_unit.py``). A sample the plant missed is explained by the host when its
SYNC itself went out more than half a period late (the simulated I/O node's thread was not run
in time), or when :class:`Canary` saw the whole process stopped in that period (a thread that
wakes every 5 ms: more than 20 ms of wall time with less than a third of it on the process's
CPU clock means the host did not run the process; a slow unit would burn CPU time instead);
any other miss is not explained. Green when no unit counted a fault, every DAC that came was
normal, no miss is unexplained, the period drifted less than 0.1 %, and the RSS grew by less
than 1 MiB after the warm-up.
"""
from __future__ import annotations

import os
import statistics
import threading
import time
import uuid

import can

from contract import frames as fr
from local_unit.node import run as run_unit
from local_unit.unit import Unit
from plant_sim.node import PlantNode

from .harness import Background, design, plant_io
from .record import Result, Tally

NODES = (1, 2, 3, 4)
PERIOD_S = 0.05
GROWTH_LIMIT_KIB = 1024
DRIFT_LIMIT = 1e-3
START_TIMEOUT_S = 30.0


class SoakPlant(PlantNode):
    """The plant I/O node, noting (sample, wall time at its close) when a DAC frame was missing (at most 1000)."""

    missed: list

    def close(self) -> None:
        if any(n not in self._got for n in self.plants) and len(self.missed) < 1000:
            self.missed.append((self.sample, time.time()))
        super().close()


class Canary(Background):
    """A thread waking every 5 ms; ``stalls`` [(wall time, seconds)] when the host did not run the process."""

    def __init__(self):
        self.stalls: list = []
        super().__init__()

    def _loop(self) -> None:
        wall, cpu = time.time(), time.process_time()
        while not self.stop.wait(0.005):
            w, c = time.time(), time.process_time()
            if w - wall > 0.02 and c - cpu < (w - wall) / 3 and len(self.stalls) < 1000:
                self.stalls.append((wall, w - wall))
            wall, cpu = w, c

    def explain(self, missed, late_syncs: dict, period_s: float) -> tuple[list, list]:
        """(explained, unexplained) samples of ``missed`` [(sample, close time)]."""
        yes, no = [], []
        for l, t in missed:
            host = any(s < t and s + d > t - period_s for s, d in self.stalls)
            (yes if l in late_syncs or host else no).append(l)
        return yes, no


def rss_kib() -> int:
    try:
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))
    except (OSError, StopIteration, ValueError):
        return -1


class Monitor:
    """Reads the bus: per node the DAC frames (normal or not), SYNC times fitted to a line, latencies."""

    def __init__(self, bus, nodes):
        self.bus, self.nodes = bus, set(nodes)
        self.dacs = dict.fromkeys(nodes, 0)
        self.booted = set()
        self.abnormal = 0
        self.n = 0
        self.sx = self.sy = self.sxx = self.sxy = 0.0
        self.t0 = None
        self.sync_at = None
        self.late_syncs = {}                # sample -> seconds behind the schedule, for SYNCs > half a period late
        self.latency = []                   # a bounded reservoir (the last 2000)
        self.max_latency = 0.0
        self.trim = None                    # called now and then: keeps the harness's records bounded

    def _sync(self, t: float) -> None:
        if self.t0 is None:
            self.t0 = t
        k, y = float(self.n), t - self.t0
        if y - k * PERIOD_S > PERIOD_S / 2 and len(self.late_syncs) < 1000:
            self.late_syncs[self.n] = y - k * PERIOD_S
        self.n += 1
        self.sx, self.sy, self.sxx, self.sxy = self.sx + k, self.sy + y, self.sxx + k * k, self.sxy + k * y
        self.sync_at = t

    def period(self) -> float:
        n = self.n
        den = n * self.sxx - self.sx ** 2
        return (n * self.sxy - self.sx * self.sy) / den if n > 2 and den else float("nan")

    def loop(self, stop: threading.Event) -> None:
        while not stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None or msg.is_error_frame:
                continue
            if msg.arbitration_id == fr.SYNC_ID:
                self._sync(msg.timestamp)
                continue
            if self.trim is not None and self.n % 100 == 0:
                self.trim()
            kind, node = fr.kind_of(msg.arbitration_id) if msg.arbitration_id < 0x800 else (None, 0)
            if kind == "heartbeat":
                self.booted.add(node)
            elif kind == "dac" and node in self.nodes:
                d = fr.decode(msg.arbitration_id, bytes(msg.data))
                self.dacs[node] += 1
                self.abnormal += d.held or d.safe
                if self.sync_at is not None:
                    lat = msg.timestamp - self.sync_at
                    self.max_latency = max(self.max_latency, lat)
                    self.latency.append(lat)
                    if len(self.latency) > 4000:
                        del self.latency[:2000]


def _soak(seconds: float, steps: int) -> tuple:
    """Run the four loops for ``steps`` samples; (units, monitor, plant, RSS after the warm-up, RSS at the end)."""
    channel, stop = f"faults-soak-{uuid.uuid4().hex[:8]}", threading.Event()
    sets = {n: design(node=n) for n in NODES}
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(len(NODES) + 2)]
    marks, canary = [], Canary().__enter__()
    try:
        units = {n: Unit(res.gainset, setpoint=1.0) for n, res in sets.items()}
        mon = Monitor(buses[-1], NODES)
        pnode = SoakPlant(buses[-2], {n: plant_io(res) for n, res in sets.items()})
        pnode.missed = []
        mon.trim = lambda: [t.clear() for t in pnode.trace.values()]
        threads = [threading.Thread(target=run_unit, args=(buses[i], units[n]), kwargs={"stop": stop}, daemon=True)
                   for i, n in enumerate(NODES)]
        threads.append(threading.Thread(target=mon.loop, args=(stop,), daemon=True))
        for t in threads:
            t.start()
        deadline = time.monotonic() + START_TIMEOUT_S
        while mon.booted < set(NODES) and time.monotonic() < deadline:
            time.sleep(0.01)                    # every unit is up (its boot-up heartbeat) before the first SYNC
        warm = threading.Timer(min(30.0, seconds / 5), lambda: marks.append(rss_kib()))
        warm.start()
        pnode.realtime(steps, PERIOD_S)
        time.sleep(0.2)
        warm.join()
        mon.trim()
        end = rss_kib()
        stop.set()
        for t in threads:
            t.join(5.0)
    finally:
        stop.set()
        canary.__exit__()
        for b in buses:
            b.shutdown()
    return units, mon, pnode, canary, marks[0] if marks else end, end


def run(quick: bool = False, seconds: float | None = None) -> Result:
    t0, tally = time.perf_counter(), Tally()
    seconds = seconds or (10.0 if quick else 600.0)
    steps = int(seconds / PERIOD_S)
    load = os.getloadavg()[0]
    units, mon, pnode, canary, start, end = _soak(seconds, steps)
    growth = end - start
    drift = (mon.period() - PERIOD_S) / PERIOD_S
    missing = sum(steps - c for c in mon.dacs.values())
    faults = {n: u.fault_counts() for n, u in units.items() if u.fault_counts()}
    explained, unexplained = canary.explain(pnode.missed, mon.late_syncs, PERIOD_S)
    plant_bad = {k: v for k, v in pnode.stats.items() if k not in ("samples", "missing", "late") and v}
    for bad, what in ((missing, "DAC frames that never came"), (mon.abnormal, "DAC frames held or safe"),
                      (len(unexplained), f"samples the plant missed with its SYNC on time (first {unexplained[:5]})")):
        if bad:
            tally.fail(what, bad)
    if faults:
        tally.fail(f"unit faults {faults}")
    if plant_bad:
        tally.fail(f"plant node counted {plant_bad}")
    if not abs(drift) < DRIFT_LIMIT:
        tally.fail(f"the sample period drifted by {drift * 1e6:.0f} ppm")
    if growth >= GROWTH_LIMIT_KIB:
        tally.fail(f"the RSS grew by {growth} KiB after the warm-up")
    lat = sorted(mon.latency) or [float("nan")]
    behind = max(mon.late_syncs.values(), default=0.0)
    notes = [f"{len(NODES)} loops x {steps} samples at {PERIOD_S * 1e3:.0f} ms ({seconds:.0f} s real time; host load "
             f"average {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end)",
             f"process RSS {start} KiB after the warm-up, {end} KiB at the end ({growth:+d} KiB)",
             f"period {mon.period() * 1e3:.4f} ms fitted over {mon.n} SYNCs (drift {drift * 1e6:+.0f} ppm); "
             f"DAC latency after SYNC median {statistics.median(lat) * 1e3:.2f} ms, max {mon.max_latency * 1e3:.2f} ms",
             f"samples the plant missed: {len(pnode.missed)}, {len(explained)} explained by the host: a SYNC more than "
             f"half a period late ({len(mon.late_syncs)} such SYNCs, the latest {behind * 1e3:.0f} ms behind) or the "
             f"process not run ({len(canary.stalls)} stalls, the longest "
             f"{max((d for _, d in canary.stalls), default=0) * 1e3:.0f} ms)"]
    lost = (f"{len(unexplained)} samples missed" if unexplained else
            f"{len(pnode.missed)} samples missed by the plant (host load)" if pnode.missed else "nothing")
    return Result(10, "soak: 4 loops in real time", steps * len(NODES), tally.failures, lost,
                  notes=notes + tally.lines(), seconds=time.perf_counter() - t0)
