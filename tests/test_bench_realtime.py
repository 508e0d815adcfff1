"""The real-time search's logic (bench.bench_realtime) with the rig replaced by scripted runs: no timing."""
import io

import pytest

from bench import bench_realtime as br


def _fake(misses_at, calls, slips_at=lambda p, n: 0):
    """A run_once giving ``misses_at(period_s, samples)`` misses, noting (loops, samples, period, knobs)."""
    def run_once(res, loops, samples, period_s, bus, rt_priority=None, knobs=None):
        calls.append((loops, samples, period_s, knobs))
        spread = {"p50": 0.001, "p99": 0.002, "max": 0.003}
        return {"misses": misses_at(period_s, samples), "steal_s": 0.0, "load": 0.0,
                "slipped": slips_at(period_s, samples),
                "loop_samples_per_s": 1000.0 * loops, "exact": True,
                "timing": {"sync_period_s": spread, "response_s": spread, "policy": ["SCHED_OTHER"]}}
    return run_once


@pytest.fixture
def calls(monkeypatch):
    got = []
    monkeypatch.setattr(br, "_design", lambda: None)
    return got


def test_grid_tries_the_periods_shortest_first_and_stops_at_the_first_without_a_miss(monkeypatch, calls):
    monkeypatch.setattr(br, "run_once", _fake(lambda p, n: 0 if p >= 0.1 else 3, calls))
    out = br.grid([0.4, 0.05, 0.1, 0.2], loops=[4], samples=500, log=io.StringIO())
    assert [c[2] for c in calls] == [0.05, 0.1] and all(c[1] == 500 for c in calls)
    assert out[4]["period_s"] == 0.1 and [t["misses"] for t in out[4]["tries"]] == [3, 0]


def test_a_try_with_a_slip_and_no_miss_is_not_miss_free(monkeypatch, calls):
    monkeypatch.setattr(br, "run_once", _fake(lambda p, n: 0, calls, slips_at=lambda p, n: 1 if p < 0.2 else 0))
    out = br.grid([0.05, 0.1, 0.2], loops=[16], log=io.StringIO())
    assert out[16]["period_s"] == 0.2 and [t["slipped"] for t in out[16]["tries"]] == [1, 1, 0]


def test_grid_reports_none_when_every_period_missed(monkeypatch, calls):
    monkeypatch.setattr(br, "run_once", _fake(lambda p, n: 1, calls))
    assert br.grid([0.05, 0.1], loops=[1], log=io.StringIO())[1]["period_s"] is None and len(calls) == 2


def test_a_confirmation_run_that_missed_raises_the_period_by_a_quarter(monkeypatch, calls):
    # miss-free over 1,000 samples from 8 ms on, over 10,000 only from 12 ms on; from 16 ms the
    # bracket runs 16, 8, 4, 5.66, 6.73 ms (within 25 % of 8: stop), then confirms 8, 10, 12.5 ms
    monkeypatch.setattr(br, "run_once", _fake(lambda p, n: 0 if p >= (0.012 if n > 1000 else 0.008) else 5, calls))
    out = br.shortest_period(None, 4, 10_000, 0.016, None, log=io.StringIO())
    geo = (0.008 * 0.004) ** 0.5
    assert [c[2] for c in calls if c[1] == 1000] == pytest.approx([0.016, 0.008, 0.004, geo, (0.008 * geo) ** 0.5])
    assert [c[2] for c in calls if c[1] == 10_000] == pytest.approx([0.008, 0.010, 0.0125])
    assert out["period_s"] == pytest.approx(0.0125) and out["missed_at_s"] == pytest.approx(0.010)


def test_compare_interleaves_the_arrangements_round_by_round(monkeypatch, calls):
    monkeypatch.setattr(br, "run_once", _fake(lambda p, n: 0, calls))
    runs = br.compare(0.01, loops=16, samples=300, rounds=2, log=io.StringIO())
    assert [r["variant"] for r in runs] == [name for name, _ in br.VARIANTS] * 2
    assert [c[3] for c in calls] == [knobs for _, knobs in br.VARIANTS] * 2


def test_a_try_runs_the_rig_with_the_dispatcher_and_slip_unless_told_otherwise(monkeypatch):
    from supervisor import rig
    seen = []

    def fake_run(res, cfg):
        seen.append(cfg)
        spread = {"p50": 0.001, "p99": 0.002, "max": 0.003}
        return {"timing": {"deadline_misses": 0, "sync_period_s": spread, "response_s": spread, "policy": []},
                "aggregate": {"loop_samples_per_s": 1.0}, "exact": True, "plant": {}}
    monkeypatch.setattr(rig, "run", fake_run)
    br.run_once(None, 4, 10, 0.01, (None, None))
    br.run_once(None, 4, 10, 0.01, (None, None), knobs={})
    assert (seen[0].dispatcher, seen[0].slip, seen[1].dispatcher, seen[1].slip) == (True, True, False, False)
    assert seen[0].bus[0] == "vbus" and seen[0].loops == 4 and seen[0].period_s == 0.01


def _result(loops, period, bracket, samples=10_000):
    return {"loops": loops, "samples": samples, "period_s": period, "bracket_period_s": bracket,
            "bracket_samples": 1000, "tries": [], "policy": ["SCHED_FIFO 10"]}


def test_rows_give_the_confirmed_periods_when_every_loop_count_has_one():
    m = {"samples": 10_000, "bus": "vbus", "lockstep_sample_s": 0.0002,
         "shortest": {1: _result(1, 0.004, 0.002), 16: _result(16, 0.012, 0.003)}}
    rows = br.rows_from(m)
    assert [r["value"] for r in rows] == [0.004, 0.012]
    assert rows[0]["ratio"] == pytest.approx(20) and rows[1]["ratio"] == pytest.approx(3)
    assert "10000 samples" in rows[1]["baseline_name"]


def test_rows_fall_back_to_the_bracketing_periods_for_all_when_one_loop_count_has_none(capsys):
    m = {"samples": 10_000, "bus": "vbus", "lockstep_sample_s": 0.0002,
         "shortest": {1: _result(1, 0.004, 0.002), 16: _result(16, None, 0.003)}}
    rows = br.rows_from(m)
    assert [r["value"] for r in rows] == [0.002, 0.003] and rows[1]["ratio"] == pytest.approx(1.5)
    assert all("1000 samples; none over 10000 samples for some loop count" in r["baseline_name"] for r in rows)
