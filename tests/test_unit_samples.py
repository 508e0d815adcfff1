"""The unit's sample numbering (local_unit.unit): late and replayed frames, the 16-bit wrap, resync."""
import numpy as np
import pytest

from contract import frames as fr
from local_unit.unit import RESYNC_SYNCS, Staged, StageKind
from unithelpers import Bench, decoded_dacs, run_to


def test_adc_frame_for_another_sample_is_late_and_ignored():
    b = Bench()
    b.good_sample()
    b.sync()
    assert b.unit.on_frame(*b.adc_frame(l=b.l - 1)) == []
    assert b.unit.faults["late"] == 1
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))    # the right frame still closes the sample
    assert not dac.held


def test_sample_numbers_extend_across_the_16_bit_wrap():
    b = Bench()
    b.unit.last_sample = 0xFFFE
    b.l = 0xFFFF
    b.good_sample()
    assert b.unit.last_sample == 0xFFFF
    b.good_sample()
    assert b.unit.last_sample == 0x10000


def test_a_repeated_sync_of_the_open_sample_changes_nothing():
    b = Bench()
    b.good_sample()
    b.sync()
    assert b.sync() == [] and b.unit.open_sample == 1 and b.unit.faults["timeout"] == 0


def test_an_adc_frame_after_its_sample_expired_is_late_not_a_new_sample():
    b = Bench()
    b.good_sample()
    b.sync()
    b.unit.expire()                                # sample 1 closed at its deadline
    assert b.unit.on_frame(*b.adc_frame()) == []   # ADC(1) comes after all
    assert b.unit.faults["late"] == 1 and b.unit.last_sample == 1 and b.unit.open_sample is None


def test_an_adc_frame_with_no_sync_opens_the_next_sample():
    b = Bench()
    b.good_sample()
    b.l = 1
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))     # SYNC(1) was lost
    assert dac.sample == 1 and b.unit.last_sample == 1 and not dac.held


def test_a_unit_joining_a_running_bus_starts_at_the_producers_sample():
    b = Bench()
    b.l = 40000
    dac, _ = b.good_sample()
    assert b.unit.last_sample == 40000 and dac.sample == 40000 and not dac.held


# -- the reliability issue (9): defects 1, 2, 3 and 6, each test failed before its fix ------------------------

def test_a_replayed_adc_of_a_closed_sample_is_refused_counted_and_not_stepped():
    b = Bench()
    sent = run_to(b, 20)
    state = (list(b.unit.s.xhat), b.unit.s.u_q)
    assert b.unit.on_frame(*sent[5]) == []                     # ADC(5) again, after sample 20 closed
    assert b.unit.faults["late"] == 1 and b.unit.last_sample == 20 and b.unit.open_sample is None
    assert (list(b.unit.s.xhat), b.unit.s.u_q) == state      # not stepped on the 15-sample-old value
    dac, _ = b.good_sample()                                   # and sample 21 steps as if nothing came
    assert dac.sample == 21 and not dac.held and b.unit.fault_counts() == {"late": 1}


@pytest.mark.parametrize("offset", [-16, -5, -1, 1, 3])
def test_a_crc_valid_adc_of_another_sample_does_not_use_up_the_e2e_counter(offset):
    b = Bench()
    run_to(b, 20)
    b.sync()
    assert b.unit.on_frame(*b.adc_frame(l=b.l + offset, counter=b.counter)) == []   # the counter ADC(21) will carry
    assert b.unit.fault_counts() == {"late": 1}
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))         # the genuine ADC(21) with that counter
    assert dac.sample == 21 and not dac.held and b.unit.fault_counts() == {"late": 1}


def test_an_adc_after_its_deadline_but_before_the_next_sync_does_not_step_again():
    b = Bench()
    run_to(b, 4)
    b.sync()
    expired = b.unit.expire()                                  # sample 5 closed at its deadline: held
    late = b.unit.on_frame(*b.adc_frame())                     # ADC(5) comes after all, before SYNC(6)
    assert len(decoded_dacs(expired + late)) == 1 and decoded_dacs(expired)[0].held
    assert b.unit.faults["late"] == 1 and b.unit.last_sample == 5
    b.finish(expired)
    dac, _ = b.good_sample()
    assert dac.sample == 6 and not dac.held


@pytest.mark.parametrize("same_counter", [False, True])
def test_a_sensor_fault_adc_then_the_genuine_one_closes_the_sample_once(same_counter):
    b = Bench()
    run_to(b, 2)
    b.sync()
    counter = b.counter
    out = b.unit.on_frame(*b.adc_frame(sensor_fault=True))    # ADC(3) with the sensor fault: held
    out += b.unit.on_frame(*b.adc_frame(counter=counter if same_counter else None))   # the genuine ADC(3)
    assert len(decoded_dacs(out)) == 1 and decoded_dacs(out)[0].held and b.unit.last_sample == 3
    assert b.unit.faults["sensor"] == 1 and b.unit.faults["late"] + b.unit.faults["repeated"] == 1


@pytest.mark.parametrize("kind", ["sync", "adc"])
@pytest.mark.parametrize("offset", [0x8000, 0x8001, 0xC000, -1, -15])
def test_a_frame_far_from_the_sample_number_cannot_move_staged_apply_ats(kind, offset):
    b = Bench()
    run_to(b, 20)
    b.unit.stage(Staged(StageKind.SETPOINT, 0.5, apply_at=25, token="sp"))
    far = (20 + offset) & 0xFFFF
    frame = fr.encode(fr.Sync(sample=far)) if kind == "sync" else b.adc_frame(l=far, counter=b.counter)
    assert b.unit.on_frame(*frame) == []
    assert (b.unit.last_sample, b.unit.open_sample, len(b.unit.inbox)) == (20, None, 1)
    assert b.unit.fault_counts() == {"late": 1}
    setpoints = [b.good_sample() and b.unit.latest().y0 for _ in range(6)]          # samples 21..26
    assert setpoints == [1.0] * 4 + [0.5] * 2 and b.unit.acks.pop().sample == 25


def test_a_producer_that_restarts_its_numbering_is_followed_forward_after_syncs_in_sequence():
    b = Bench()
    run_to(b, 4)
    b.l = 0                                                    # the SYNC producer restarts at 0
    for _ in range(RESYNC_SYNCS - 1):
        assert b.sync() == []                                  # a past sample: refused, counted
        b.l += 1
    assert b.unit.fault_counts() == {"late": RESYNC_SYNCS - 1} and b.unit.last_sample == 4
    b.counter = 7                                              # the I/O node's counter starts over too
    dac, _ = b.good_sample()                                   # the next in sequence: followed
    assert b.unit.last_sample == 0x10000 + RESYNC_SYNCS - 1 and dac.sample == RESYNC_SYNCS - 1 and not dac.held
    assert b.unit.fault_counts() == {"late": RESYNC_SYNCS - 1}  # the numbering's jump is not counted as lost


def test_under_replays_and_random_numbers_samples_only_move_forward_each_closing_once():
    rng = np.random.default_rng(9)
    b = Bench()
    sent, dac_samples = [], []
    for _ in range(3000):
        r = rng.random()
        if r < 0.5:
            out = b.sync()
            frame = b.adc_frame()
            sent.append(frame)
            out += b.unit.on_frame(*frame) if rng.random() < 0.8 else b.unit.expire()
            if rng.random() < 0.1:
                out += b.unit.on_frame(*frame)                 # the same frame twice
            b.l += 1
        elif r < 0.7 and sent:
            out = b.unit.on_frame(*sent[int(rng.integers(len(sent)))])            # a replay
        elif r < 0.85:
            out = b.unit.on_frame(*fr.encode(fr.Sync(sample=int(rng.integers(1 << 16)))))
        else:
            out = b.unit.on_frame(*b.adc_frame(l=int(rng.integers(1 << 16)), counter=int(rng.integers(16))))
        out += b.unit.expire() if rng.random() < 0.2 else []
        dac_samples += [d.sample for d in decoded_dacs(out)]
        for d in decoded_dacs(out):
            b.io.apply(b.l, d.value)
    closed = [r.sample for r in b.unit.records]
    assert all(x < y for x, y in zip(closed, closed[1:])), "a sample number went back or closed twice"
    assert len(dac_samples) == len(closed) == len(set(closed))            # exactly one DAC frame per sample
    assert [s & 0xFFFF for s in closed] == dac_samples
