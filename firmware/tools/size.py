"""Flash and RAM of the M0 images, the stack measured on its worst path (``make size``).

    python3 tools/size.py --core core.elf --core-objs "A.o ..." --unit unit.elf --unit-objs "..." [--n-max N]
                          [--budget-flash B --budget-ram B] [--json]

flash = .text (vectors, code, constants) + .ARM.exidx + .data (its initial values);
RAM = .data + .bss + the worst-case stack. The stack bound: every function of ours has its
frame from ``-fstack-usage`` and its callees from ``-fcallgraph-info=su`` (the ``.ci`` files
beside the objects, or for ``-flto`` objects the link's, ``<image>.ltrans0.ltrans.ci``); a function without them (libgcc's ``__aeabi_lmul`` and shifts) has its
frame read off the image's disassembly (the bytes its ``push``/``sub sp`` instructions take)
and its callees from its ``bl``/``b`` targets. The bound is the deepest path from
``Reset_Handler``, plus one exception entry (8 words) and the deepest handler. A dynamic or
unbounded frame, an indirect call or recursion is an error: no bound is printed for it.

``core.elf`` is the unit with an empty CAN link (the slot of a real part's CAN controller
driver); ``unit.elf`` is the same unit with the SLCAN link over the UART. The difference is
listed as the SLCAN link. With a budget given, exceeding it at the core is exit status 1.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

EXCEPTION_FRAME = 32          # r0-r3, r12, lr, pc, xpsr stacked on exception entry (ARMv6-M)
_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_FRAME = re.compile(r"\\n(\d+) bytes \((\w+(?:,\w+)*)\)")


class SizeError(RuntimeError):
    """A size or stack bound that cannot be given."""


def _run(argv) -> str:
    try:
        return subprocess.run(argv, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SizeError(f"{argv[0]}: {exc}") from None


def is_lto(obj) -> bool:
    """An object holding GCC's link-time IR (``-flto``): its code, and its stack usage, are made at the link."""
    try:
        return b".gnu.lto_" in Path(obj).read_bytes()
    except OSError as exc:
        raise SizeError(f"{obj}: cannot read ({exc.strerror})") from None


def callgraph_files(elf: Path, objs) -> list:
    """The ``.ci`` files behind an image: beside each object compiled to code, and, when objects were
    compiled with ``-flto``, the link's own (``<image>.ltrans<k>.ltrans.ci``, ``-fcallgraph-info`` at the link)."""
    files, lto = [], False
    for obj in objs:
        if is_lto(obj):
            lto = True
        else:
            files.append(Path(obj).with_suffix(".ci"))
    if lto:
        ltrans = sorted(elf.parent.glob(elf.name + ".ltrans*.ltrans.ci"))
        if not ltrans:
            raise SizeError(f"{elf}: linked from -flto objects but no {elf.name}.ltrans*.ltrans.ci beside it: "
                            "link with -fstack-usage -fcallgraph-info=su")
        files += ltrans
    return files


def read_callgraph(files) -> tuple[dict, dict]:
    """Frames (name -> bytes) and callees (name -> set) from ``.ci`` files (``-fcallgraph-info=su``)."""
    frames, calls = {}, {}
    for ci in files:
        try:
            text = Path(ci).read_text()
        except OSError as exc:
            raise SizeError(f"{ci}: no call graph ({exc.strerror}): build with -fcallgraph-info=su") from None
        for title, label in _NODE.findall(text):
            m = _FRAME.search(label)
            if m:
                if m.group(2) != "static":
                    raise SizeError(f"{title}: stack frame is {m.group(2)} ({Path(ci).name}): expected static")
                frames[title] = int(m.group(1))
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return frames, calls


def disassembly(objdump: str, elf: Path) -> dict:
    """name -> (frame bytes from push/sub sp, callees) for every function of the image."""
    out, name = {}, None
    for line in _run([objdump, "-d", "--no-show-raw-insn", str(elf)]).splitlines():
        head = re.match(r"^[0-9a-f]+ <([^>]+)>:$", line)
        if head:
            name = head.group(1)
            out[name] = [0, set()]
            continue
        if name is None or "\t" not in line:
            continue
        insn = line.split("\t", 1)[1].strip()
        if insn.startswith("push"):
            out[name][0] += 4 * (insn.count(",") + 1)
        elif m := re.match(r"sub\s+sp, #(\d+)", insn):
            out[name][0] += int(m.group(1))
        elif m := re.match(r"(?:bl|b|b\.n|b\.w)\s+[0-9a-f]+ <([^>+]+)>", insn):
            if m.group(1) != name:
                out[name][1].add(m.group(1))
        elif re.match(r"(?:blx|bx)\s+r\d", insn) and not insn.startswith("bx\tlr"):
            out[name][1].add("__indirect_call")
    return {k: (v[0], v[1]) for k, v in out.items()}


def worst_path(root: str, frames: dict, calls: dict, disasm: dict) -> tuple[int, list]:
    """(bytes, path) of the deepest stack from ``root``."""
    memo = {}

    def frame_of(fn):
        if fn in frames:
            return frames[fn], calls.get(fn, set())
        bare = fn.split(":")[-1]
        if bare in disasm:
            return disasm[bare]
        raise SizeError(f"{fn}: no stack information (neither a .ci entry nor code in the image)")

    def walk(fn, stack):
        if fn == "__indirect_call":
            raise SizeError(f"indirect call in {' > '.join(stack)}: the stack cannot be bounded")
        if fn in stack:
            raise SizeError(f"recursion {' > '.join(stack + [fn])}: the stack cannot be bounded")
        if fn not in memo:
            own, callees = frame_of(fn)
            best = (0, [])
            for c in sorted(callees):
                best = max(best, walk(c, stack + [fn]), key=lambda t: t[0])
            memo[fn] = (own + best[0], [f"{fn.split(':')[-1]} {own}"] + best[1])
        return memo[fn]

    return walk(root, [])


def sections(size_tool: str, elf: Path) -> dict:
    """Section name -> size (``size -A``)."""
    out = {}
    for line in _run([size_tool, "-A", str(elf)]).splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            out[parts[0]] = int(parts[1])
    return out


def measure(elf: Path, objs, size_tool: str, objdump: str) -> dict:
    """flash, static RAM, stack bound and its path for one image linked from objs."""
    sec = sections(size_tool, elf)
    frames, calls = read_callgraph(callgraph_files(elf, objs))
    dis = disassembly(objdump, elf)
    stack, path = worst_path("Reset_Handler", frames, calls, dis)
    handlers = [worst_path(h, frames, calls, dis) for h in ("Default_Handler",) if h in dis or h in frames]
    exc = EXCEPTION_FRAME + max((h[0] for h in handlers), default=0)
    flash = sec.get(".text", 0) + sec.get(".ARM.exidx", 0) + sec.get(".data", 0)
    static = sec.get(".data", 0) + sec.get(".bss", 0)
    return {"image": elf.name, "flash": flash, "static_ram": static, "stack": stack + exc,
            "ram": static + stack + exc, "stack_path": path, "exception_bytes": exc}


def _row(label, m) -> str:
    return (f"{label:34s} {m['flash']:6d} B flash  {m['ram']:5d} B RAM "
            f"(static {m['static_ram']} + stack {m['stack']})")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="size.py", description=__doc__.splitlines()[0])
    p.add_argument("--core", required=True, type=Path, help="the unit without a CAN link (core.elf)")
    p.add_argument("--core-objs", required=True, help="its objects, space-separated (.ci files beside them)")
    p.add_argument("--unit", required=True, type=Path, help="the unit with the SLCAN link (unit.elf)")
    p.add_argument("--unit-objs", required=True, help="its objects, space-separated")
    p.add_argument("--n-max", type=int, default=4)
    p.add_argument("--size", default="arm-none-eabi-size")
    p.add_argument("--objdump", default="arm-none-eabi-objdump")
    p.add_argument("--budget-flash", type=int)
    p.add_argument("--budget-ram", type=int)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = p.parse_args(argv)
    try:
        core = measure(args.core, args.core_objs.split(), args.size, args.objdump)
        unit = measure(args.unit, args.unit_objs.split(), args.size, args.objdump)
    except SizeError as exc:
        print(f"size.py: error: {exc}", file=sys.stderr)
        return 2
    link = {k: unit[k] - core[k] for k in ("flash", "static_ram", "stack", "ram")}
    over = (args.budget_flash is not None and core["flash"] > args.budget_flash) or \
           (args.budget_ram is not None and core["ram"] > args.budget_ram)
    if args.json:
        print(json.dumps({"n_max": args.n_max, "core": core, "unit": unit, "slcan_link": link,
                          "budget": {"flash": args.budget_flash, "ram": args.budget_ram}, "over": over}))
    else:
        print(f"M0 images, N_MAX = {args.n_max} (arm-none-eabi-gcc -mcpu=cortex-m0 -mthumb -Os)")
        print(_row("unit core (core.elf, no CAN link)", core))
        print(_row("unit + SLCAN link (unit.elf)", unit))
        print(f"{'SLCAN link alone (excluded)':34s} {link['flash']:+6d} B flash  {link['ram']:+5d} B RAM")
        print(f"worst stack path (bytes per frame): {' > '.join(core['stack_path'])}, "
              f"+ {core['exception_bytes']} for an exception entry")
        if args.budget_flash is not None or args.budget_ram is not None:
            print(f"budget {args.budget_flash} B flash / {args.budget_ram} B RAM: "
                  f"{'OVER' if over else 'within'} (core)")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
