"""The fault campaign (``python -m faults``): its oracles, its judge, its table, and a smoke of the quick rows."""
import json
import random
import struct
from collections import Counter

import pytest

from faults import __main__ as campaign
from faults import fuzz, oracle as o, persist, record, txfull
from faults.harness import DirectTarget, design
from faults.judge import Judge
from faults.model import FloatLoop
from local_unit.unit import Unit


@pytest.fixture(scope="module")
def res():
    return design()


def _expected(res, limit=3):
    return o.ExpectedUnit(res.gainset, 1.0, limit)


def _adc(l, value=2000, ctr=None, status=0):
    return o.ADC_BASE + 1, o.pdo(o.ADC_BASE + 1, l if ctr is None else ctr, status, value, l)


def test_the_bitwise_crc_gives_the_j1850_check_value():
    assert o.crc8_j1850(b"123456789") == 0x4B        # SAE J1850's published check value


def test_a_packed_adc_frame_is_the_one_the_demo_recorded_on_the_bus():
    # tests/fixtures/demo-replay/bus.asc, the first ADC frame: "281 d 8 F4 00 55 05 00 00 00 00"
    assert o.pdo(0x281, 0, 0, 0x555, 0) == bytes.fromhex("F400550500000000")


def test_a_past_sync_is_late_and_opens_nothing(res):
    exp = _expected(res)
    for l in range(5):
        exp.on_frame(*o.sync(l))
        exp.on_frame(*_adc(l))
    assert exp.on_frame(*o.sync(2)) == (Counter(late=1), [])
    assert exp.open is None and exp.last == 4


def test_a_replayed_adc_is_late_and_does_not_use_up_the_counter(res):
    exp = _expected(res)
    for l in range(5):
        exp.on_frame(*o.sync(l))
        exp.on_frame(*_adc(l))
    exp.on_frame(*o.sync(5))
    assert exp.on_frame(*_adc(3))[0] == Counter(late=1)
    faults, out = exp.on_frame(*_adc(5))
    assert faults == Counter() and [x[0] for x in out] == ["dac"]


@pytest.mark.parametrize("open_next", [False, True])
def test_a_copy_of_the_last_adc_frame_taken_is_repeated_an_older_frame_with_its_counter_late(res, open_next):
    exp = _expected(res)
    for l in range(20):
        exp.on_frame(*o.sync(l))
        exp.on_frame(*_adc(l, ctr=l & 0x0F))
    if open_next:
        exp.on_frame(*o.sync(20))
    assert exp.on_frame(*_adc(19, ctr=3))[0] == Counter(repeated=1)     # sample 19, counter 3: the last one again
    assert exp.on_frame(*_adc(3, ctr=3))[0] == Counter(late=1)          # counter 3 too, but sample 3 is 16 back


def test_the_oracle_adopts_the_sample_of_the_frame_whose_counter_the_unit_holds(res):
    unit, exp = Unit(res.gainset, setpoint=1.0), _expected(res)
    for l in range(4):
        unit.on_frame(*o.sync(l))
        unit.on_frame(*_adc(l))
    unit.on_frame(*o.sync(4))
    unit.expire()                                   # sample 4 timed out: the counter is still sample 3's
    exp.adopt(unit)
    assert (exp.last, exp.ctr, exp.ctr_sample) == (4, 3, 3)


def test_the_first_frame_after_an_outage_of_k_samples_is_taken(res):
    exp = _expected(res, limit=8)
    for l in range(12):
        exp.on_frame(*o.sync(l))
        if 3 <= l < 9:                              # six frames lost, their counters spent by the sender
            assert exp.expire()[0] == Counter(timeout=1)
        else:
            assert exp.on_frame(*_adc(l))[0] == Counter()


def test_a_counter_jump_with_no_outage_is_a_wrong_sequence_and_resynchronises(res):
    exp = _expected(res)
    for l in range(4):
        exp.on_frame(*o.sync(l))
        exp.on_frame(*_adc(l))
    exp.on_frame(*o.sync(4))
    assert exp.on_frame(*_adc(4, ctr=4 + 7))[0] == Counter(wrong_sequence=1)
    exp.expire()
    exp.on_frame(*o.sync(5))
    assert exp.on_frame(*_adc(5, ctr=4 + 8))[0] == Counter()


def test_the_crc_is_checked_before_the_reserved_bits(res):
    exp = _expected(res)
    exp.on_frame(*o.sync(0))
    cob, data = _adc(0, status=0x80)
    assert exp.on_frame(cob, data)[0] == Counter(field=1)
    assert exp.on_frame(cob, bytes([data[0] ^ 1]) + data[1:])[0] == Counter(crc=1)


def test_a_sensor_fault_is_counted_once_holds_then_goes_safe_and_recovers_in_normal_mode(res):
    exp = _expected(res, limit=2)
    exp.on_frame(*o.sync(0))
    exp.on_frame(*_adc(0))
    modes = []
    for l in (1, 2):
        exp.on_frame(*o.sync(l))
        faults, out = exp.on_frame(*_adc(l, status=0x20))
        assert faults == Counter(sensor=1)
        modes.append([x for x in out if x[0] == "dac"][0][3])
        assert exp.on_frame(*_adc(l, ctr=l + 1))[0] == Counter(late=1)   # the genuine frame after it
    assert modes == [o.HOLD, o.SAFE]
    exp.on_frame(*o.sync(3))
    _, out = exp.on_frame(*_adc(3, ctr=4))
    assert out[0] == ("emcy", o.EMCY_RECOVERED, o.NORMAL) and out[1][3] == o.NORMAL


def test_the_float_law_and_the_units_integer_loop_agree_on_good_samples(res):
    from faults.harness import plant_io
    unit, law, io = Unit(res.gainset, setpoint=1.0), FloatLoop(res.gainset, 1.0), plant_io(res)
    worst = 0
    for l in range(80):
        adc = io.sample(l)
        unit.on_frame(*o.sync(l))
        dac = struct.unpack("<H", unit.on_frame(*_adc(l, adc))[-1][1][2:4])[0]
        worst = max(worst, abs(dac - law.step(adc)))
        io.apply(l, dac)
    assert worst <= 1


def test_the_float_law_holds_the_output_then_drives_the_safe_one(res):
    law = FloatLoop(res.gainset, 1.0)
    law.step(1500)
    held = law.dac
    assert law.fault(False) == held
    assert law.fault(True) == res.gainset.u_safe


def test_the_judge_finds_a_frame_that_was_stepped_on_and_a_miscount(res):
    judge = Judge(res.gainset)
    frame = (o.DAC_BASE + 1, o.pdo(o.DAC_BASE + 1, 0, 0, 2048, 7, res.gainset.version))
    assert judge.check("replay_adc", (Counter(late=1), []), Counter(wrong_sequence=1), [frame])
    assert judge.kinds["accepted"] == 1 and judge.kinds["miscounted"] == 1
    assert not Judge(res.gainset).check("ok", (Counter(), [("dac", 2048, 7, o.NORMAL)]), Counter(), [frame])


def test_a_unit_that_steps_on_every_adc_frame_fails_the_fuzz(res):
    class Gullible(Unit):
        def on_frame(self, arbitration_id, data):
            if arbitration_id == o.ADC_BASE + 1 and len(data) == 8:
                self.open_sample = self.last_sample + 1 if self.open_sample is None else self.open_sample
                return self._step(int.from_bytes(data[2:4], "little") & 0xFFF)
            return super().on_frame(arbitration_id, data)

    fz = fuzz.run_target(DirectTarget(Gullible(res.gainset, setpoint=1.0)), res, 60, seed=3)
    assert fz.judge.kinds["accepted"] > 0 and fz.bad > 0


def test_bit_flipped_copies_never_keep_a_valid_crc():
    s = fuzz.Stream(random.Random(5), 1, 4095)
    flips = [s.hostile("bitflip", l, 1000) for l in range(2000)]
    assert all(f is None or f[1][0] != o.e2e_crc(f[0], f[1]) for f in flips)
    assert sum(f is not None for f in flips) > 1900


def test_a_result_is_green_only_with_cases_and_no_failures():
    assert record.Result(1, "x", cases=3).verdict == record.PASS
    assert record.Result(1, "x", cases=3, failures=1).verdict == record.FAIL
    assert record.Result(1, "x").verdict == record.FAIL
    assert record.Result.from_dict(json.loads(json.dumps(record.Result(2, "y", 5).to_dict()))).cases == 5


def test_the_markdown_table_escapes_pipes_and_joins_notes():
    table = record.markdown_table([record.Result(7, "a|b", 2, notes=["one", "t|wo"])])
    assert "a\\|b" in table and "one<br>t\\|wo" in table and table.count("\n") == 2


def test_rows_flag_takes_known_numbers_only():
    assert campaign.parse_rows("11, 2,2") == [2, 11]
    with pytest.raises(ValueError, match=r"--rows: expected row numbers 1..12 separated by commas, found '0,3'"):
        campaign.parse_rows("0,3")


def test_the_vcan_rows_are_skipped_without_vcan0_and_without_vm(monkeypatch):
    import faults.vmrows
    monkeypatch.setattr(faults.vmrows, "vcan_up", lambda: False)
    results = campaign.campaign([3, 5], quick=True, vm=False)
    assert [(r.row, r.verdict) for r in results] == [(3, record.SKIP), (5, record.SKIP)]


def test_a_row_that_raises_is_an_error_row_and_the_exit_status_is_1(monkeypatch, capsys):
    monkeypatch.setattr(txfull, "run", lambda quick: 1 / 0)
    assert campaign.main(["--rows", "9", "--json"]) == 1
    (row,) = json.loads(capsys.readouterr().out)
    assert row["verdict"] == record.ERROR and "ZeroDivisionError" in row["notes"][0]


@pytest.mark.slow
def test_the_quick_transmit_queue_row_is_green(capsys):
    assert campaign.main(["--quick", "--rows", "9"]) == 0
    assert "transmit queue full" in capsys.readouterr().out


def test_the_persistence_row_takes_the_replay_floor_for_part_of_the_store_and_a_temp_file_for_a_leftover(
        res, tmp_path):
    from contract import gainset as gsmod
    from local_unit.store import Store, temp_path
    store = tmp_path / "store.json"
    Store(store).save(gsmod.seal(dict(res.doc, version=2)))           # writes store.json and store.json.floor
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store.json", "store.json.floor"]
    assert persist.leftovers(str(tmp_path)) == []
    open(temp_path(store), "wb").close()                               # what a kill mid-write leaves
    assert persist.leftovers(str(tmp_path)) == [".store.json.tmp"]


def test_the_float_resume_is_the_fixed_point_of_the_observer_for_its_output_and_measurement(res):
    import numpy as np
    gs = res.gainset
    law = FloatLoop(gs, 1.0)
    law.resume(2100, 2600)
    a, b = np.array(law.A), np.array(law.B)
    c, f, x = np.array(law.C), np.array(law.F), np.array(law.xhat)
    x0 = a @ x + b * (2600 - gs.dac_zero)                               # (3.4) with u held at the applied count
    assert np.allclose(x, x0 + f * ((2100 - gs.adc_zero) - c @ x0), atol=1e-9)
    assert law.dac == 2600


def test_a_unit_restarted_at_a_running_plant_takes_over_as_the_float_resume_says(res):
    from contract import frames as fr
    from faults.harness import plant_io
    gs, io = res.gainset, plant_io(res)
    unit, dac = Unit(gs, setpoint=1.0), gs.dac_zero
    for l in range(40):                                                 # the first unit runs the plant
        unit.on_frame(*o.sync(l))
        dac = struct.unpack("<H", unit.on_frame(*_adc(l, io.sample(l)))[-1][1][2:4])[0]
        io.apply(l, dac)
    adc = io.sample(40)
    law = FloatLoop(gs, 1.0)
    law.resume(adc, dac)
    fresh = Unit(gs, setpoint=1.0)                                      # restarted: no history, told the DAC
    fresh.on_frame(*o.sync(40))
    out = fresh.on_frame(*fr.encode(fr.Adc(node=1, value=adc, sample=40, counter=3, applied=dac)))
    first = fr.decode(*out[-1]).value
    assert abs(first - law.step(adc)) <= 1
    assert abs(first - dac) < abs(FloatLoop(gs, 1.0, dac).step(adc) - dac)   # closer than a restart from rest
