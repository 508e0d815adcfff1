"""The unit's store under kill -9 (fault campaign row 8): always the old or the new set, never corrupt,
the replay floor never behind the set, and no temp file left once the unit has started again.

A child process saves gain sets of rising versions through :class:`local_unit.store.Store`
as fast as it can and says so on stdout ("saving V" before a save, "saved V" after it);
the test kills it with SIGKILL at a random moment, then reads the store as a restarting
unit does (:func:`local_unit.store.startup_gainset`).
"""
import io
import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import pytest

from contract import gainset
from local_unit.store import Store, startup_gainset
from zenoh_helpers import make_doc

ROOT = pathlib.Path(__file__).resolve().parents[1]
TRIES = 60
CHILD = r"""
import json, os, sys
from contract import gainset
from local_unit.store import Store
base, store, v = json.load(open(sys.argv[1])), Store(sys.argv[2]), int(sys.argv[3])
say = lambda line: os.write(1, (line + "\n").encode())    # one write per line: a kill cannot split it
say("ready")
while True:
    v += 1
    doc = gainset.seal(dict(base, version=v))
    say(f"saving {v}")
    store.save(doc)
    say(f"saved {v}")
"""


def _kill_while_saving(base: str, path: pathlib.Path, start: int, saves: int, delay_s: float) -> list:
    """Run the saver from version ``start`` + 1 and SIGKILL it ``delay_s`` after it says it begins its
    ``saves``-th save (so that every run completes ``saves`` - 1 saves, however slow the machine, and the
    kill lands in or near a save); its stdout lines."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-c", CHILD, base, str(path), str(start)], stdout=subprocess.PIPE,
                         env=env, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        out = []
        while sum(line.startswith("saving ") for line in out) < saves:
            out.append(p.stdout.readline().strip())
            assert out[-1], "the saver stopped before it was killed"
        time.sleep(delay_s)
        os.kill(p.pid, signal.SIGKILL)
        rest = p.stdout.read()
        out += rest.split("\n")[:-1]        # whole lines only (what follows the last newline is not one)
    finally:
        p.kill()
        p.wait()
        p.stdout.close()
    assert p.returncode == -signal.SIGKILL
    return out


def _last(lines: list, word: str, default: int) -> int:
    found = [int(l.split()[1]) for l in lines if l.startswith(word + " ")]
    return found[-1] if found else default


@pytest.mark.slow
def test_kill_9_during_saves_leaves_the_old_or_the_new_set_and_no_temp_file(tmp_path):
    base, path = tmp_path / "base.json", tmp_path / "store.json"
    base.write_text(json.dumps(make_doc(1)))
    Store(path).save(gainset.seal(dict(make_doc(1), version=1)))
    rng = random.Random(9)
    stored, floor, begun = 1, 1, 1                # the set in the store, its floor, the highest version begun
    mid_write = 0                                 # kills that caught a temp file
    for _ in range(TRIES):
        lines = _kill_while_saving(str(base), path, begun, rng.randint(2, 4), rng.uniform(0.0, 0.01))
        done, begun = _last(lines, "saved", stored), _last(lines, "saving", begun)
        mid_write += any(p.name.endswith(".tmp") for p in tmp_path.iterdir())
        log = io.StringIO()
        gs = startup_gainset(None, str(path), node=1, log=log)     # as the unit starts again
        assert gs.version in (done, begun), (done, begun, gs.version)
        assert gs.checksum == gainset.seal(dict(json.loads(base.read_text()), version=gs.version))["checksum"]
        old_floor, floor = floor, Store(path).read_floor()
        assert gs.version <= floor and floor in (max(old_floor, done), begun), (gs.version, floor, done, begun)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["base.json", "store.json", "store.json.floor"]
        assert "ignored" not in log.getvalue()
        stored = gs.version
    assert stored > TRIES and mid_write >= 3, (stored, mid_write)   # it saved, and kills landed mid-write
