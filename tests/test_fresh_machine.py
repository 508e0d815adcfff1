"""The README's install step on a clean virtual environment, then the commands run from outside the repo.

``scripts/install.sh --venv DIR`` (a non-editable install of the repo directory) into a fresh
venv under a temporary directory; every command then runs with that directory as its working
directory and without PYTHONPATH, so it only works if the installed package (with its package
data, e.g. ``contract/pid_loop.dbc``) is complete. pip's cache is reused (the install script does
not pass ``--no-cache-dir``); about 20 s on a 2-core machine with a warm cache.

To add another command, one line in a test: ``run_in_fresh_venv(["supervisor", "demo", ...])``.
"""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

from ports import free_port

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
INSTALL_TIMEOUT_S = 600
RUN_TIMEOUT_S = 120

_FRESH: dict = {}          # "venv", "work": filled by the module fixture ``fresh_venv``


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP", "PYTHONSAFEPATH")}
    venv_bin = _FRESH.get("venv")
    if venv_bin is not None:
        env["PATH"] = str(venv_bin / "bin") + os.pathsep + env.get("PATH", "")
    return env


def fresh_dir() -> Path:
    """The working directory of :func:`run_in_fresh_venv` (outside the repo; a good place for ``--out``)."""
    return _FRESH["work"]


def run_in_fresh_venv(args, timeout: float = RUN_TIMEOUT_S, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``<venv>/bin/<args[0]> args[1:]`` in :func:`fresh_dir`, outside the repo, without PYTHONPATH.

    With ``check`` (default) assert exit status 0, showing stdout and stderr when it is not.
    Needs the ``fresh_venv`` fixture (every test of this module has it).
    """
    venv = _FRESH.get("venv")
    assert venv is not None, "run_in_fresh_venv needs the fresh_venv fixture"
    exe = venv / "bin" / args[0]
    assert exe.exists(), f"{exe} was not installed"
    out = subprocess.run([str(exe), *map(str, args[1:])], cwd=_FRESH["work"], env=_clean_env(),
                         capture_output=True, text=True, timeout=timeout)
    if check:
        assert out.returncode == 0, (f"{' '.join(map(str, args))}: exit {out.returncode}\n"
                                     f"stdout:\n{out.stdout[-4000:]}\nstderr:\n{out.stderr[-4000:]}")
    return out


@pytest.fixture(scope="module", autouse=True)
def fresh_venv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fresh")
    venv, work = tmp / "venv", tmp / "work"
    work.mkdir()
    out = subprocess.run(["bash", str(ROOT / "scripts" / "install.sh"), "--venv", str(venv)], cwd=work,
                         env=_clean_env(), capture_output=True, text=True, timeout=INSTALL_TIMEOUT_S)
    assert out.returncode == 0, f"install.sh: exit {out.returncode}\n{out.stdout[-4000:]}\n{out.stderr[-4000:]}"
    assert "install: ready in" in out.stderr
    _FRESH.update(venv=venv, work=work)
    yield _FRESH
    _FRESH.clear()


def test_the_package_comes_from_the_venv_with_its_data():
    out = run_in_fresh_venv(["python", "-c", (
        "import json, cantools, contract, local_unit, plant_sim, supervisor\n"
        "from fieldbus.dbc import DBC_PATH\n"
        "db = cantools.database.load_file(str(DBC_PATH))\n"
        "print(json.dumps({'files': [m.__file__ for m in (contract, local_unit, plant_sim, supervisor)],"
        " 'dbc': str(DBC_PATH), 'messages': len(db.messages),"
        " 'adc1': db.get_message_by_frame_id(0x281).name, 'dac127': db.get_message_by_frame_id(0x37F).name}))")])
    info = json.loads(out.stdout)
    site = str(_FRESH["venv"])
    assert all(f.startswith(site) for f in info["files"]), info["files"]
    assert not any(f.startswith(str(ROOT)) for f in info["files"] + [info["dbc"]])
    assert info["dbc"].startswith(site) and info["messages"] == 1 + 4 * 127
    assert (info["adc1"], info["dac127"]) == ("ADC_001", "DAC_127")


@pytest.mark.parametrize("command, words", [
    ("supervisor", ["usage: supervisor", "design", "push"]),
    ("local-unit", ["usage: local-unit", "--gainset", "--zenoh-port"]),
    ("plant-sim", ["usage: plant-sim", "--gainset", "--steps"]),
])
def test_help(command, words):
    out = run_in_fresh_venv([command, "--help"])
    for w in words:
        assert w in out.stdout, (w, out.stdout)


def test_design_the_papers_disk_case():
    out = run_in_fresh_venv(["supervisor", "design", "--json", "--model", "paper", "--r", "0.2", "--alpha", "0.8"])
    d = json.loads(out.stdout)
    assert d["K"] == pytest.approx([0.00486, -4.84239, -3.98182, 18.43768], abs=5e-5)
    assert d["disk"] == {"r": 0.2, "alpha": 0.8} and all(d["in_disk"])
    assert all(abs(complex(*p) - 0.8) < 0.2 for p in d["poles"] + d["quantised"]["poles"])
    assert d["quantised"]["max_du_counts"] == 0 and d["quantised"]["checksum"].startswith("sha256:")


def test_the_readme_demo_runs_from_the_fresh_venv():
    out_dir = fresh_dir() / "demo"
    out = run_in_fresh_venv(["supervisor", "demo", "--out", out_dir, "--zenoh-port", free_port(), "--no-progress"])
    assert "exact = True" in out.stdout and "applied at sample 30" in out.stdout
    for name in ("trace.csv", "bus.asc", "metrics.md", "report.json", "demo.png"):
        assert (out_dir / name).stat().st_size > 0, name
