"""faults/firmware_rows.py: the campaign's CAN-fuzz and ADC-outage rows run against the C unit.

The rows' oracle and judge give the C unit exactly the verdicts they give the Python unit on the
same stream (whatever those are while the campaign is being fixed), frame for frame."""
import pytest

from faults import firmware_rows as fwr
from faults import outage
from faults.fuzz import FAULT_LIMIT, SETPOINT, run_target
from faults.harness import DirectTarget, design
from faults.record import SKIP
from local_unit.unit import Unit


@pytest.fixture(scope="module")
def lib():
    fwr.tools().need(fwr.tools().HOST_TOOLS)
    lib, why = fwr.load()
    assert lib is not None, why
    return lib


def _verdict(fz):
    return fz.bad, fz.exceptions, fz.judge.twice, dict(fz.judge.tally.causes), dict(fz.judge.kinds), fz.judge.held


def test_c_fuzz_gets_the_python_units_verdicts_frame_for_frame(lib):
    res = design()
    py = run_target(DirectTarget(Unit(res.gainset, setpoint=SETPOINT, fault_limit=FAULT_LIMIT)), res, 400, seed=5)
    c = run_target(fwr.c_target(lib, Unit(res.gainset, setpoint=SETPOINT, fault_limit=FAULT_LIMIT)), res, 400,
                   seed=5)
    assert sum(c.kinds.values()) > 1500 and c.kinds == py.kinds
    assert _verdict(c) == _verdict(py)
    assert c.exceptions == 0 and c.judge.kinds["limits"] == 0


@pytest.mark.parametrize("limit, k, kind", [(1, 1, "lost"), (3, 2, "sensor"), (3, 3, "lost"), (5, 9, "sensor")])
def test_c_outage_gets_the_python_units_verdicts(lib, limit, k, kind):
    res = design()
    py_judge, py_lost = outage.one_case(res, limit, k, kind)
    saved = outage.BusTarget
    outage.BusTarget = lambda unit: fwr.c_target(lib, unit)
    try:
        c_judge, c_lost = outage.one_case(res, limit, k, kind)
    finally:
        outage.BusTarget = saved
    assert (c_lost, dict(c_judge.tally.causes), c_judge.held, c_judge.recoveries) == \
        (py_lost, dict(py_judge.tally.causes), py_judge.held, py_judge.recoveries)
    assert c_judge.held >= k


def test_run_is_one_campaign_row_over_both_streams_and_restores_the_outage_target(lib):
    saved = outage.BusTarget
    res = fwr.run(quick=True)
    assert outage.BusTarget is saved
    assert (res.row, res.name) == (fwr.ROW, fwr.TITLE)
    assert res.cases > 2000 and res.verdict in ("pass", "FAIL")
    assert res.notes[0].startswith("C fuzz: ") and any(n.startswith("C outage: fault limits") for n in res.notes)


def test_run_outage_restores_the_target_when_a_case_raises(lib, monkeypatch):
    saved = outage.BusTarget

    def boom(*_a):
        raise RuntimeError("case failed")
    monkeypatch.setattr(outage, "one_case", boom)
    with pytest.raises(RuntimeError, match="case failed"):
        fwr.run_outage(lib, quick=True)
    assert outage.BusTarget is saved


def test_run_is_skipped_with_the_reason_without_a_host_compiler(monkeypatch):
    monkeypatch.setattr(fwr.tools(), "missing", lambda tools: ["gcc"])
    res = fwr.run(quick=True)
    assert res.verdict == SKIP and res.notes == ["firmware host build needs gcc"]


def test_c_unit_shows_the_c_state_under_the_python_units_names(lib):
    gs = design().gainset
    u = fwr.CUnit(lib, gs, 0, 3)
    assert (u.last_sample, u.open_sample, u.adc_rx.last, u.mode) == (-1, None, None, 0)
    t = fwr.CTarget(u)
    delta, frames = t.send(0x080, b"\x07\x00")
    assert (dict(delta), frames, u.open_sample) == ({}, [], 7)
    delta, frames = t.deadline()
    assert dict(delta) == {"timeout": 1} and len(frames) == 1 and u.last_sample == 7 and u.consecutive == 1
    with pytest.raises(ValueError, match="app_init: expected 0, found -1"):
        fwr.CUnit(lib, gs, 0, 0)
