"""The link's admission rules (local_unit.admission), as plain values: no Zenoh, no clock."""
import pytest

from contract.gainset import VERSION_AHEAD_MS
from contract.messages import APPLY_AT_HORIZON, MessageError, Reason
from local_unit import admission as adm

NOW_MS = 1_700_000_000_000


def _refused(fn, *args, **kw) -> MessageError:
    with pytest.raises(MessageError) as exc:
        fn(*args, **kw)
    assert "\n" not in str(exc.value)
    return exc.value


def test_due_is_the_next_boundary_for_none_or_a_sample_not_yet_reached():
    assert adm.due(None, 9) == 10 and adm.due(10, 9) == 10 and adm.due(50, 9) == 50
    assert adm.due(5, 9) == 10           # staged before sample 9 closed: the next boundary takes it


def test_a_version_is_bounded_by_the_clock_and_not_by_its_own_size():
    adm.check_version(NOW_MS + VERSION_AHEAD_MS, 1, now_ms=NOW_MS, active=5, floor=5)
    err = _refused(adm.check_version, NOW_MS + VERSION_AHEAD_MS + 1, 1, now_ms=NOW_MS, active=5, floor=5)
    assert err.reason is Reason.AHEAD and str(NOW_MS + VERSION_AHEAD_MS) in str(err)
    assert _refused(adm.check_version, (1 << 63) - 1, 1, now_ms=NOW_MS, active=5, floor=5).reason is Reason.AHEAD


def test_replay_names_the_active_version_or_the_floor_above_it():
    err = _refused(adm.check_version, 5, 1, now_ms=NOW_MS, active=5, floor=3)
    assert str(err) == "gain set: version 5 is not newer than the active version 5" and err.reason is Reason.REPLAY
    err = _refused(adm.check_version, 8, 1, now_ms=NOW_MS, active=5, floor=9)
    assert "not newer than the replay floor 9" in str(err) and "active version 5" in str(err)
    adm.check_version(10, 1, now_ms=NOW_MS, active=5, floor=9)


def test_only_staged_sets_due_no_later_block_a_version():
    staged = [(8, 1000)]
    adm.check_version(7, 999, now_ms=NOW_MS, active=5, floor=5, staged=staged)          # applies first
    err = _refused(adm.check_version, 7, 1000, now_ms=NOW_MS, active=5, floor=5, staged=staged)
    assert str(err) == "gain set: version 7 is not newer than the staged version 8 (due at sample 1000)"
    adm.check_version(9, 1000, now_ms=NOW_MS, active=5, floor=5, staged=staged)


def test_a_newer_set_supersedes_the_lower_ones_due_no_sooner():
    staged = {"a": (8, 1000), "b": (8, 10), "c": (12, 2000), "d": (7, 20)}
    assert adm.superseded(9, 20, staged) == ["a", "d"]
    assert adm.superseded_line((8, 1000), (9, 20)) == ("gain set: staged version 8 (due at sample 1000) "
                                                        "superseded by version 9 (due at sample 20)")


def test_staging_refuses_late_beyond_the_horizon_and_without_room():
    adm.check_staging(10 + APPLY_AT_HORIZON, 10, 0, 8, "gainset")
    assert _refused(adm.check_staging, 10, 10, 0, 8, "gainset").reason is Reason.LATE
    assert _refused(adm.check_staging, 11 + APPLY_AT_HORIZON, 10, 0, 8, "gainset").reason is Reason.AHEAD
    err = _refused(adm.check_staging, None, 10, 8, 8, "setpoint")
    assert err.reason is Reason.REJECTED and str(err).startswith("setpoint: the unit already holds 8 staged items")
