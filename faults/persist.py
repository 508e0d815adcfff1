"""Row 8, persistence under kill -9: a process saving gain sets to the unit's store, killed mid-write.

Each try starts ``python -m faults.child store`` (the unit's own :class:`local_unit.store.Store`
saving signed gain sets of rising versions, round and round), waits for it to be ready, kills
it with SIGKILL after a random delay, then restarts the way a unit does
(:func:`local_unit.store.startup_gainset` with the configured file and the store). Every try
must find the old or a new set (a version that was written, never a corrupt file), a replay
floor file that is intact and not below that version, and no temporary file left beside the
store (the set and its ``.floor`` file) after the restart.
"""
from __future__ import annotations

import io
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

from contract import gainset as gsmod
from local_unit.store import FLOOR_SUFFIX, Store, startup_gainset

from .harness import child_env, design
from .record import Result, Tally

KEY = bytes(range(32))
STORE_FILES = ("store.json", "store.json" + FLOOR_SUFFIX)   # the stored set and its replay floor (local_unit.store)


def _docs(res, versions) -> list:
    base = dict(res.doc)
    return [gsmod.seal(dict(base, version=v), KEY) for v in versions]


def _start(cmd, what: str):
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
    line = proc.stdout.readline()            # wait for readiness, never for a fixed time
    if not line.startswith("ready"):
        proc.kill()
        raise RuntimeError(f"{what} did not start: {proc.stderr.read()[-300:]}")
    return proc


def leftovers(folder: str) -> list:
    """The files beside the store in ``folder`` that are neither the set nor its replay floor (sorted)."""
    return sorted(f for f in os.listdir(folder) if f not in STORE_FILES)


def _restart(configured: str, store: str, versions: list, tally: Tally) -> tuple:
    """Restart the way a unit does and judge what it finds: (version run or None, stale temps it removed)."""
    log = io.StringIO()
    try:
        gs = startup_gainset(configured, store, key=KEY, log=log)
    except Exception as exc:
        tally.fail(f"the restart failed: {type(exc).__name__}: {exc}"[:120])
        return None, 0
    if gs.version not in versions:
        tally.fail("the restart ran neither the old nor a written set" if gs.version != 1 else
                   "the stored set was lost (the restart fell back to the configured file)")
    try:
        if Store(store).read_floor() < gs.version:
            tally.fail("the replay floor is below the version the restart runs")
    except ValueError as exc:
        tally.fail(f"the replay floor file is damaged: {exc}"[:120])
    left = leftovers(os.path.dirname(store))
    if left:
        tally.fail(f"temporary files left beside the store after the restart: {', '.join(left)}"[:120])
        for f in left:
            os.unlink(os.path.join(os.path.dirname(store), f))     # count each try's own, not the ones before
    return gs.version, "stale temp file" in log.getvalue()


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    res, tally, rng = design(), Tally(), random.Random(8)
    tries = 12 if quick else 60
    versions = list(range(2, 10))
    with tempfile.TemporaryDirectory(prefix="faults-store-") as tmp:
        configured = os.path.join(tmp, "configured.json")
        with open(configured, "w") as fh:
            fh.write(gsmod.dumps(gsmod.seal(dict(res.doc, version=1))))
        os.mkdir(os.path.join(tmp, "unit"))
        store = os.path.join(tmp, "unit", STORE_FILES[0])
        docs = os.path.join(tmp, "docs.json")
        with open(docs, "w") as fh:
            json.dump(_docs(res, versions), fh)
        cmd = [sys.executable, "-m", "faults.child", "store", "--path", store, "--docs", docs]
        found, bad, cleaned = {}, 0, 0
        for _ in range(tries):
            before = tally.failures
            proc = _start(cmd, "the store writer")
            time.sleep(rng.uniform(0.0, 0.25))
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(30)
            proc.stdout.close()
            proc.stderr.close()
            version, removed = _restart(configured, store, versions, tally)
            if version is not None:
                found[version] = found.get(version, 0) + 1
            cleaned += removed
            bad += tally.failures != before
    notes = [f"{tries} kills of a process saving signed sets v2-v9 in a loop (random delay 0-250 ms); "
             f"versions found after the restart: {dict(sorted(found.items()))}; the restart removed the "
             f"temp file of a write the kill cut short after {cleaned} of them"] + tally.lines()
    return Result(8, "persistence under kill -9", tries, bad,
                  "nothing" if not bad else f"{bad} tries left a bad store or temp files",
                  notes=notes, seconds=time.perf_counter() - t0)
