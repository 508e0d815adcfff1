"""The unit's fault counters (local_unit.faults): a closed set of kinds, int32, saturating, read by name."""
import pytest

from local_unit.faults import FAULT_KINDS, Fault, FaultCounts, bump, new_counters
from local_unit.fixed import INT32_MAX

JSON_KEYS = ["timeout", "crc", "repeated", "wrong_sequence", "length", "field", "unknown_id", "late", "sensor",
             "lost", "bus_error", "send_error", "rejected_gainset", "remote", "lease"]     # telemetry/state/bench keys: a contract


def test_fault_names_are_the_json_keys_in_counter_order():
    assert list(FAULT_KINDS) == JSON_KEYS
    assert [f.key for f in sorted(Fault)] == JSON_KEYS and [int(f) for f in Fault] == list(range(15))


def test_counts_read_by_name_and_nonzero_lists_only_what_happened():
    c = new_counters()
    bump(c, Fault.LATE)
    bump(c, Fault.LATE)
    bump(c, Fault.BUS_ERROR)
    counts = FaultCounts(c)
    assert counts["late"] == 2 and counts[Fault.BUS_ERROR] == 1 and counts["timeout"] == 0
    assert list(counts) == JSON_KEYS and len(counts) == 15 and sum(counts.values()) == 3
    assert counts.nonzero() == {"late": 2, "bus_error": 1}


def test_an_unknown_name_is_a_key_error_naming_it():
    with pytest.raises(KeyError, match="nope"):
        FaultCounts(new_counters())["nope"]


def test_a_counter_saturates_at_int32_max():
    c = new_counters()
    c[Fault.CRC] = INT32_MAX - 1
    for _ in range(3):
        bump(c, Fault.CRC)
    assert c[Fault.CRC] == INT32_MAX == 2**31 - 1
