"""Row 8, persistence under kill -9: a process saving gain sets to the unit's store, killed mid-write.

Each try starts ``python -m faults.child store`` (the unit's own :class:`local_unit.store.Store`
saving signed gain sets of rising versions, round and round), waits for it to be ready, kills
it with SIGKILL after a random delay, then restarts the way a unit does
(:func:`local_unit.store.startup_gainset` with the configured file and the store). Every try
must find the old or a new set (a version that was written, never a corrupt file), and no
temporary file may be left beside the store after the restart.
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

from contract import gainset as gsmod
from local_unit.store import startup_gainset

from .harness import child_env, design
from .record import Result, Tally

KEY = bytes(range(32))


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


def run(quick: bool = False) -> Result:
    t0 = time.perf_counter()
    res, tally, rng = design(), Tally(), random.Random(8)
    tries = 12 if quick else 60
    versions = list(range(2, 10))
    with tempfile.TemporaryDirectory(prefix="faults-store-") as tmp:
        configured = os.path.join(tmp, "configured.json")
        with open(configured, "w") as fh:
            fh.write(gsmod.dumps(gsmod.seal(dict(res.doc, version=1))))
        folder = os.path.join(tmp, "unit")
        os.mkdir(folder)
        store = os.path.join(folder, "store.json")
        docs = os.path.join(tmp, "docs.json")
        with open(docs, "w") as fh:
            json.dump(_docs(res, versions), fh)
        cmd = [sys.executable, "-m", "faults.child", "store", "--path", store, "--docs", docs]
        found, bad = {}, 0
        for k in range(tries):
            before = tally.failures
            proc = _start(cmd, "the store writer")
            time.sleep(rng.uniform(0.0, 0.25))
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(30)
            proc.stdout.close()
            proc.stderr.close()
            try:
                gs = startup_gainset(configured, store, key=KEY, log=open(os.devnull, "w"))
            except Exception as exc:
                tally.fail(f"the restart failed: {type(exc).__name__}: {exc}"[:120])
                bad += 1
                continue
            found[gs.version] = found.get(gs.version, 0) + 1
            if gs.version not in versions:
                tally.fail("the restart ran neither the old nor a written set" if gs.version != 1 else
                           "the stored set was lost (the restart fell back to the configured file)")
            left = [f for f in os.listdir(folder) if f != "store.json"]
            if left:
                tally.fail("temporary files left beside the store after the restart")
                for f in left:
                    os.unlink(os.path.join(folder, f))      # count each try's own, not the ones before
            bad += tally.failures != before
    notes = [f"{tries} kills of a process saving signed sets v2-v9 in a loop (random delay 0-250 ms); "
             f"versions found after the restart: {dict(sorted(found.items()))}"] + tally.lines()
    return Result(8, "persistence under kill -9", tries, bad,
                  "nothing" if not bad else f"{bad} tries left a bad store or temp files",
                  notes=notes, seconds=time.perf_counter() - t0)
