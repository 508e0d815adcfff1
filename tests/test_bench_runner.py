"""``python -m bench``: every benchmark runs and gives a finite positive same-run ratio (no absolute times)."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

EXPECTED = [
    "full design r=1 alpha=0",
    "full design r=0.2 alpha=0.8",
    "local-unit integer step (per sample)",
    "local unit ADC in -> DAC out round trip (median)",
    "lockstep samples/s, 1 loop on one bus",
    "lockstep loop-samples/s, 4 loops on one bus (vbus)",
    "lockstep loop-samples/s, 16 loops on one bus (vbus)",
    "lockstep loop-samples/s, 16 loops on python-can's virtual bus",
    "shortest miss-free real-time period, 1 loop on one bus",
    "shortest miss-free real-time period, 4 loops on one bus",
    "shortest miss-free real-time period, 16 loops on one bus",
    "identify --structure fopdt (120 samples, 4 starts)",
    "identify --structure auto (120 samples, 4 starts)",
    "M0 loop_step n=8, cycles (QEMU count, 16 MHz M0 timings)",
    "M0 loop_step n=3, cycles per instruction",
    "host C loop_step via ctypes, n=3 (per sample)",
    "lockstep samples/s, the unit as unit.elf in QEMU over SLCAN",
    "gain set push -> applied ack, median",
    "gain set push -> applied ack, p99",
    "supervisor.link.push() call, median",
    "supervisor.link.push() call, p99",
    "gain set pushed to 16 units at once, until every ack (median)",
    "tune --sim to push, lockstep (SOPDT plant, step experiment)",
]
KEYS = {"name", "value", "baseline", "baseline_name", "unit", "ratio"}


def _bench(*flags, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "bench", *flags], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.slow
def test_quick_json_gives_every_row_with_a_finite_positive_ratio():
    out = _bench("--quick", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert [r["name"] for r in rows] == EXPECTED
    for r in rows:
        assert set(r) == KEYS, r
        assert r["baseline_name"] and r["unit"] in ("s", "1/s", "cycles"), r
        for k in ("value", "baseline", "ratio"):
            assert isinstance(r[k], float) and math.isfinite(r[k]) and r[k] > 0, (k, r)
    assert "bench: all took" in out.stderr


def test_markdown_and_text_formatting(capsys):
    from bench.common import fmt_ratio, markdown_table, print_table, row
    rows = [row("a", 2.0, 1.0, "one"), row("b", 0.001234, 1.0, "one", unit="1/s"), row("c", 123.4, 1.0, "one")]
    md = markdown_table(rows).splitlines()
    assert md[0].startswith("Machine: ") and md[2] == "| measurement | ratio | baseline (same run) |"
    assert md[4:] == ["| a | 2.00 | one |", "| b | 0.00123 | one |", "| c | 123 | one |"]
    print_table(rows)
    text = capsys.readouterr().out.splitlines()
    assert text[0].startswith("machine: ") and len(text) == 5 and "0.00123  x one" in text[3]
    assert fmt_ratio(float("nan")) == "nan" and fmt_ratio(12.345) == "12.3"
