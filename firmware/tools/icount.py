"""Instructions and cycles of ``loop_step`` on the Cortex-M0, counted in QEMU.

    python3 tools/icount.py [--elf build/m0/selftest.elf] (run from firmware/, needs the project on sys.path)

QEMU runs ``selftest.elf`` one instruction per translation block (``-singlestep``) and logs
every block it executes (``-d exec,nochain``): one log line per executed instruction, with its
address. The ``B count adc`` command of ``selftest.h`` calls ``loop_step`` ``count`` times
between the markers ``bench_begin`` and ``bench_end``; the instructions between the markers,
less those of the driving loop itself, divided by ``count``, are the instructions per step.

Cycles follow the Cortex-M0 instruction timings (ARM DDI 0432C, table 3-1) with zero flash
wait states and the single-cycle multiplier: 1 for ALU and MULS, 2 for a load or store,
1 + N for LDM/STM/PUSH/POP of N registers (+3 when POP loads pc), 3 for a taken branch and
1 for one not taken (taken = the next logged address is not the next instruction), 4 for BL,
3 for BX/BLX. A part with the small (32-cycle) multiplier adds 31 cycles per MULS; the count
of MULS is reported so that can be applied.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import fwcases
import fwharness as fw

_TRACE = re.compile(r"Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/")
_INSN = re.compile(r"^\s*([0-9a-f]+):\s+(?:[0-9a-f]{4}(?: [0-9a-f]{4})?\s+)?([a-z][\w.]*)\s*(.*)$")


def instructions(elf, objdump: str = "arm-none-eabi-objdump") -> tuple[dict, dict]:
    """(address -> (mnemonic, operands, size in bytes), function name -> (start, end)) of an image."""
    text = subprocess.run([objdump, "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    insns, funcs, name = {}, {}, None
    for line in text.splitlines():
        head = re.match(r"^([0-9a-f]+) <([^>]+)>:$", line)
        if head:
            name = head.group(2)
            funcs[name] = [int(head.group(1), 16), int(head.group(1), 16)]
            continue
        m = _INSN.match(line)
        if m and name:
            addr = int(m.group(1), 16)
            size = 4 if re.match(r"^\s*[0-9a-f]+:\s+[0-9a-f]{4} [0-9a-f]{4}\s", line) else 2
            insns[addr] = (m.group(2), m.group(3), size)
            funcs[name][1] = addr + size
    return insns, {k: tuple(v) for k, v in funcs.items()}


def cycles_of(mnemonic: str, operands: str, taken: bool) -> int:
    """Cortex-M0 cycles of one executed instruction (see the module docstring)."""
    op = mnemonic.split(".")[0]
    if op in ("push", "pop", "ldmia", "stmia", "ldm", "stm"):
        n = operands.count(",") + 1
        return 1 + n + (3 if op == "pop" and "pc" in operands else 0)
    if op.startswith(("ldr", "str")):
        return 2
    if op == "bl":
        return 4
    if op in ("bx", "blx"):
        return 3
    if op == "b" or (op.startswith("b") and len(op) == 3 and op not in ("bic",)):
        return 3 if taken else 1
    return 1


def trace_counts(log: str, insns: dict, funcs: dict,
                 exclude=("selftest_run", "command", "run_bench", "run_frames")) -> dict:
    """Instructions, cycles and MULS between the bench markers of one trace, the driver excluded."""
    begin, end = funcs["bench_begin"][0], funcs["bench_end"][0]
    skip = [funcs[f] for f in exclude if f in funcs]
    pcs, on = [], False
    for line in log.splitlines():
        m = _TRACE.match(line)
        if not m:
            continue
        pc = int(m.group(1), 16)
        if pc == begin:
            on = True
        elif pc == end:
            break
        elif on:
            pcs.append(pc)
    n_insn = n_cyc = n_mul = 0
    for i, pc in enumerate(pcs):
        if any(lo <= pc < hi for lo, hi in skip) or pc not in insns:
            continue
        mnem, ops, size = insns[pc]
        taken = i + 1 < len(pcs) and pcs[i + 1] != pc + size
        n_insn += 1
        n_cyc += cycles_of(mnem, ops, taken)
        n_mul += mnem.startswith("muls")
    return {"instructions": n_insn, "cycles": n_cyc, "muls": n_mul}


def count_step(elf, gs, steps: int = 20, adc: int | None = None, timeout: float = 120,
               command: str = "B") -> dict:
    """Per-step instructions, cycles and MULS of ``loop_step`` for the contract GainSet ``gs`` in QEMU;
    with ``command="A"`` of the whole sample: an ADC frame through ``app_on_frame`` to its DAC frame."""
    adc = gs.adc_zero + 37 if adc is None else adc
    script = "\n".join([fw.gainset_line(0, gs), "I 0 1", "P 65536", "Y " + " ".join([str(adc)] * 5),
                        f"{command} {steps} {adc}", "X 0", ""])
    insns, funcs = instructions(elf)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "trace.log"
        fw.run_selftest(fw.qemu_argv(elf, "-singlestep", "-d", "exec,nochain", "-D", str(log)), script, timeout)
        total = trace_counts(log.read_text(), insns, funcs)
    return {k: v / steps for k, v in total.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="icount.py", description=__doc__.splitlines()[0])
    p.add_argument("--elf", default=str(fw.build_dir(8) / "m0" / "selftest.elf"),
                   help="a selftest image built with N_MAX >= 8 (make m0 N_MAX=8)")
    p.add_argument("--mhz", type=float, default=16.0)
    args = p.parse_args(argv)
    cases = fwcases.random_cases(400, seed=3)
    for n in (3, 8):
        gs = next(c.gs for c in cases if c.gs.n == n)
        for what, cmd in (("loop_step", "B"), ("ADC frame -> DAC frame", "A")):
            r = count_step(args.elf, gs, command=cmd)
            print(f"n = {n}, {what}: {r['instructions']:.0f} instructions, {r['cycles']:.0f} cycles "
                  f"({r['muls']:.0f} MULS): {r['cycles'] / args.mhz:.0f} us at {args.mhz:g} MHz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
