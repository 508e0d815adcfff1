"""The rig's real-time knobs (supervisor.rig.RigConfig ``dispatcher`` and ``slip``): same results, other arrangement."""
import uuid

import pytest

from supervisor import rig


def _cfg(**kw):
    return rig.RigConfig(steps=20, bus=("vbus", f"test-rig-dispatch-{uuid.uuid4().hex}"), loops=3, **kw)


def test_a_dispatcher_serves_three_loops_from_one_thread_each_checked_against_its_own_simulation(paper_disk):
    report = rig.run(paper_disk, _cfg(dispatcher=True))
    assert [lp["node"] for lp in report["loops"]] == [1, 2, 3]
    assert all(lp["exact"] and lp["max_du_counts"] == 0 and lp["samples_recorded"] == 20 for lp in report["loops"])
    t = report["timing"]
    assert report["exact"] is True and t["threads"] == 2 and t["dispatcher"] is True
    assert t["deadline_misses"] == 0 and t["gc_collections"] == 0


def test_the_dispatcher_gives_the_same_trace_as_a_thread_per_unit(paper_disk):
    one, each = rig.run(paper_disk, _cfg(dispatcher=True)), rig.run(paper_disk, _cfg())
    assert each["timing"]["threads"] == 4 and each["timing"]["dispatcher"] is False
    assert (one["u"], one["y"]) == (each["u"], each["y"])
    assert [lp["metrics"] for lp in one["loops"]] == [lp["metrics"] for lp in each["loops"]]


@pytest.mark.parametrize("dispatcher", [False, True])
def test_a_real_time_run_with_slip_is_exact_and_reports_the_slips(paper_disk, dispatcher):
    report = rig.run(paper_disk, _cfg(period_s=0.02, slip=True, dispatcher=dispatcher))
    assert report["exact"] is True and report["mode"] == "realtime"
    assert report["plant"]["samples"] == 20 and report["plant"]["slipped"] >= 0
