"""The firmware's loop_step: on the emulated Cortex-M0 (QEMU-counted instructions and cycles) and on the host.

Rows, each a ratio to a baseline measured in the same run:

- M0 ``loop_step`` cycles for n = 8 against n = 3 (the count of one step grows with n^2 + n);
- M0 ``loop_step`` instructions for n = 3 against the same step's cycles (the cycles per instruction);
- the host build's ``loop_step`` through ctypes against ``local_unit.loop.step`` per sample
  (same gain set, same inputs, timed in alternating blocks);
- lockstep samples per second of the rig (``supervisor bench``) with the unit as ``unit.elf``
  in QEMU, on the bus through SLCAN (``--firmware``), against the same rig with the Python unit
  (in process on the project's vbus, no Zenoh); skipped while the app acks nothing (interim).

Run: ``python -m bench.bench_firmware``. Needs the toolchain (``scripts/install.sh --apt``).
"""
from __future__ import annotations

import ctypes as ct
import statistics
import sys
import time
from pathlib import Path

from bench.common import print_table, row
from local_unit import loop

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "firmware" / "tools"))
import fwcases  # noqa: E402
import fwharness as fw  # noqa: E402
import icount  # noqa: E402


def _m0_rows(steps: int) -> list[dict]:
    fw.make("m0", n_max=8)
    elf = fw.build_dir(8) / "m0" / "selftest.elf"
    cases = fwcases.random_cases(400, seed=3)
    n3, n8 = (icount.count_step(elf, next(c.gs for c in cases if c.gs.n == n), steps=steps) for n in (3, 8))
    return [row("M0 loop_step n=8, cycles (QEMU count, 16 MHz M0 timings)", n8["cycles"], n3["cycles"],
                "the same for n=3", unit="cycles"),
            row("M0 loop_step n=3, cycles per instruction", n3["cycles"], n3["instructions"],
                "its instruction count", unit="cycles")]


def _host_row(samples: int, blocks: int) -> dict:
    lib = fw.load(8)
    gs = next(c.gs for c in fwcases.random_cases(50, seed=3) if c.gs.n == 3)
    cgs, S = lib.gainset(gs), lib.Loop()
    lib.loop_init(ct.byref(S), ct.byref(cgs), 1)
    s = loop.init(gs)
    counts = [gs.adc_zero + (l * 37) % 200 for l in range(samples)]
    size = max(1, samples // blocks)
    t_c, t_py, ref = [], [], ct.byref(S)
    for b in range(0, samples, size):
        chunk = counts[b:b + size]
        t0 = time.perf_counter()
        for c in chunk:
            lib.loop_step(ref, c)
        t_c.append((time.perf_counter() - t0) / len(chunk))
        t0 = time.perf_counter()
        for c in chunk:
            loop.step(s, c)
        t_py.append((time.perf_counter() - t0) / len(chunk))
    return row("host C loop_step via ctypes, n=3 (per sample)", statistics.median(t_c), statistics.median(t_py),
               "local_unit loop.step (Python)")


def _bus_rows(samples: int) -> list[dict]:
    import fwsdo
    from supervisor import rig
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec
    if not fwsdo.acks_applied(fwsdo.attach(fw.load(4))):
        print("bench_firmware: the app acks nothing yet (interim app.c): no bus row", file=sys.stderr)
        return []
    fw.make("m0")
    res, rate = build(DesignSpec()), {}
    for name, elf in (("firmware", str(fw.build_dir() / "m0" / "unit.elf")), ("python", None)):
        cfg = rig.RigConfig(steps=samples, bus=rig.choose_bus("vbus", None), firmware=elf)
        report = rig.run(res, cfg)
        if not report["exact"]:
            raise RuntimeError(f"bench_firmware: the {name} unit's trace is not exact: {report['first_difference']}")
        rate[name] = report["aggregate"]["loop_samples_per_s"]
    return [row("lockstep samples/s, the unit as unit.elf in QEMU over SLCAN", rate["firmware"], rate["python"],
                "the Python unit in process (vbus)", unit="1/s")]


def rows(steps: int = 20, samples: int = 20000, blocks: int = 20, bus_samples: int = 300) -> list[dict]:
    """``steps`` traced M0 steps per n, ``samples`` host samples in ``blocks`` blocks, ``bus_samples`` rig samples."""
    if fw.missing():
        print(f"bench_firmware: toolchain missing ({', '.join(fw.missing())}): no rows", file=sys.stderr)
        return []
    return [*_m0_rows(steps), _host_row(samples, blocks), *_bus_rows(bus_samples)]


def main(argv=None) -> int:
    print_table(rows())
    return 0


if __name__ == "__main__":
    sys.exit(main())
