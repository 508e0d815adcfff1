"""Row 6, a process killed in the middle of a push: the pushing supervisor, or the Zenoh peer holding the port.

The loop runs with its Zenoh link (:class:`faults.live.LiveLoop`). Per case a child process
(``python -m faults.child push``) pushes the next signed version; the row kills it with SIGKILL
a random 0-60 ms after it says the put went out (between the put and the ack), or before it
got that far (every other case), or kills the
peer that holds the well-known port (``python -m faults.child hold``, started before the unit's
link so that it owns the port) at that moment. After each kill: the unit runs either its old
set or exactly the pushed one (same checksum), the store holds the set the unit runs, the loop
goes on (samples keep closing), and, after a holder was killed, a new push through the same
port succeeds (the processes left re-form the mesh by themselves).
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

from local_unit.store import Store

from .harness import child_env, free_port
from .live import KEY, LiveLoop, signed
from .record import Result, Tally


def _spawn(args: list, ready: str | None):
    """Start a child; with ``ready``, wait for the line it prints when it is (never for a fixed time)."""
    proc = subprocess.Popen([sys.executable, "-m", "faults.child", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=child_env())
    if ready is None:
        return proc
    line = proc.stdout.readline()
    if not line.startswith(ready):
        proc.kill()
        raise RuntimeError(f"faults.child {args[0]} did not say {ready!r}: {proc.stderr.read()[-300:]}")
    return proc


def _kill(proc) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    for f in (proc.stdout, proc.stderr):
        f.close()


def _write(folder: str, doc: dict) -> str:
    path = os.path.join(folder, f"push-v{doc['version']}.json")
    with open(path, "w") as fh:
        json.dump(doc, fh)
    return path


def _consistent(loop: LiveLoop, old: dict, new: dict, tally: Tally, label: str) -> None:
    """The unit runs the old or exactly the new set, the store follows it, and samples keep closing."""
    time.sleep(0.3)
    gs = loop.unit.gs
    if gs.version not in (old["version"], new["version"]):
        tally.fail(f"{label}: the unit runs version {gs.version}, neither old nor new")
    elif gs.checksum != (new if gs.version == new["version"] else old)["checksum"]:
        tally.fail(f"{label}: the unit runs a set that is not the one pushed (checksum differs)")
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:          # the ok-ack and the store write follow the switch
        try:
            stored = Store(loop.store_path).load(key=KEY).version
        except Exception:
            stored = None
        if stored == gs.version:
            break
        time.sleep(0.05)
    else:
        tally.fail(f"{label}: the store holds version {stored}, the unit runs {gs.version}")
    if not loop.wait_samples(5, 10.0):
        tally.fail(f"{label}: the loop stopped")


def _push_ok(folder: str, port: int, doc: dict, tally: Tally, label: str) -> bool:
    proc = _spawn(["push", "--port", str(port), "--doc", _write(folder, doc)], "sent")
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        out = ""
    _kill(proc)
    ok = proc.returncode == 0 and '"ok": true' in out
    if not ok:
        tally.fail(f"{label}: a push after the kill did not succeed")
    return ok


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    tally, rng = Tally(), random.Random(6)
    pusher_kills, holder_kills = (3, 2) if quick else (16, 6)
    applied = 0
    with tempfile.TemporaryDirectory(prefix="faults-midpush-") as tmp, LiveLoop(tmp, free_port()) as loop:
        version, to_put = loop.unit.gs.version, None
        for k in range(pusher_kills):
            old = loop.unit.gs.doc
            new = signed(loop.res.doc, version=version + 1)
            early = to_put is not None and k % 2 == 1      # every other one: killed before its put
            start = time.monotonic()
            proc = _spawn(["push", "--port", str(loop.port), "--doc", _write(tmp, new)], None if early else "sent")
            if to_put is None:
                to_put = time.monotonic() - start
            time.sleep(rng.uniform(0.2, 0.9) * to_put if early else rng.uniform(0.0, 0.06))
            _kill(proc)
            _consistent(loop, old, new, tally, "pusher killed")
            applied += loop.unit.gs.version == new["version"]
            version = max(version + 1, loop.unit.gs.version)
        for k in range(holder_kills):
            port = free_port()
            holder = _spawn(["hold", "--port", str(port)], "ready")
            loop.relink(port)
            old = loop.unit.gs.doc
            new = signed(loop.res.doc, version=version + 1)
            proc = _spawn(["push", "--port", str(port), "--doc", _write(tmp, new)], "sent")
            time.sleep(rng.uniform(0.0, 0.06))
            _kill(holder)
            _consistent(loop, old, new, tally, "port holder killed")
            _kill(proc)
            applied += loop.unit.gs.version == new["version"]
            version = max(version + 1, loop.unit.gs.version)
            nxt = signed(loop.res.doc, version=version + 1)
            if _push_ok(tmp, port, nxt, tally, "port holder killed"):
                version += 1
    cases = pusher_kills + holder_kills
    notes = [f"{pusher_kills} pushing processes (every other one before its put) and {holder_kills} port holders "
             f"killed 0-60 ms after the put; "
             f"{applied} of the {cases} sets were applied all the same, the rest not at all"] + tally.lines()
    return Result(6, "supervisor / port holder killed mid-push", cases, tally.failures,
                  "nothing" if not tally.failures else f"{tally.failures} cases left the unit or its store wrong",
                  notes=notes, seconds=time.perf_counter() - t0)
