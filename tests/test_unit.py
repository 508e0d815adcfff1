"""The unit's sample state machine (local_unit.unit): every fault path, frame by frame, no bus."""
import dataclasses
import tracemalloc

import numpy as np
import pytest

from contract import frames as fr
from contract.e2e import frame_crc
from contract.messages import Reason
from local_unit.faults import Fault
from local_unit.fixed import INT32_MAX
from contract.scaling import setpoint_q
from local_unit import loop
from local_unit.unit import RESYNC_SYNCS, STAGE_CAPACITY, AckRecord, Staged, StageKind, Unit
from loophelpers import ADC, DAC, DESIGNS, A, B, C, F, K_R1, paper_gainset, paper_K
from plant_sim.plant import LinearPlant, PlantIO
from supervisor.models import paper_model
from supervisor.simulate import FloatController, simulate


class Bench:
    """A unit fed SYNC and ADC frames by a plant, sample by sample."""

    def __init__(self, design="r1", fault_limit=3, setpoint=1.0):
        self.gs = paper_gainset(design)
        self.unit = Unit(self.gs, fault_limit=fault_limit, setpoint=setpoint)
        self.io = PlantIO(LinearPlant(A, B, C), ADC, DAC)
        self.l, self.counter, self.last_adc = 0, 0, None

    def adc_frame(self, l=None, value=None, counter=None, **kw):
        """ADC(l) (default: the current sample) with the next counter; an explicit ``counter`` is not the plant's."""
        frame = fr.Adc(node=1, value=self.io.sample(self.l) if value is None else value,
                       sample=(self.l if l is None else l) & 0xFFFF,
                       counter=self.counter if counter is None else counter, **kw)
        if counter is None:
            self.counter = (self.counter + 1) & 0x0F
        self.last_adc = fr.encode(frame)
        return self.last_adc

    def sync(self):
        return self.unit.on_frame(*fr.encode(fr.Sync(sample=self.l & 0xFFFF)))

    def good_sample(self):
        out = self.sync() + self.unit.on_frame(*self.adc_frame())
        return self.finish(out)

    def finish(self, out):
        dac = fr.decode(*[f for f in out if fr.kind_of(f[0])[0] == "dac"][-1])
        self.io.apply(self.l, dac.value)
        self.l += 1
        return dac, out


def emcy_codes(out):
    return [int.from_bytes(d[0:2], "little") for i, d in out if fr.kind_of(i)[0] == "emcy"]


@pytest.mark.parametrize("design", ["r1", "r02"])
def test_good_samples_follow_the_float_law_through_the_converters(design):
    b = Bench(design)
    r, alpha = DESIGNS[design]
    ref = simulate(paper_model(), paper_K(r, alpha), F, 40, setpoint=1.0, u_min=-2.0, u_max=2.0, adc=ADC, dac=DAC)
    dacs = [b.good_sample()[0].value for _ in range(40)]
    assert max(abs(d - DAC.to_counts(u)) for d, u in zip(dacs, ref["u"])) <= 1
    assert sum(b.unit.faults.values()) == 0 and b.unit.last_sample == 39


def test_missing_adc_times_out_and_holds_the_output():
    b = Bench()
    for _ in range(5):
        good, _ = b.good_sample()
    b.sync()
    dac, _ = b.finish(b.unit.expire())
    assert dac.held and not dac.safe and dac.value == good.value
    assert b.unit.faults["timeout"] == 1 and b.unit.mode == fr.MODE_HOLD


def test_a_sync_while_a_sample_is_open_closes_it_as_a_timeout():
    b = Bench()
    b.good_sample()
    b.sync()
    b.l += 1
    out = b.sync()
    assert fr.decode(*out[-1]).held and b.unit.faults["timeout"] == 1


def test_adc_frame_for_another_sample_is_late_and_ignored():
    b = Bench()
    b.good_sample()
    b.sync()
    assert b.unit.on_frame(*b.adc_frame(l=b.l - 1)) == []
    assert b.unit.faults["late"] == 1
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))    # the right frame still closes the sample
    assert not dac.held


def test_repeated_adc_frame_is_rejected():
    b = Bench()
    b.good_sample()
    assert b.unit.on_frame(*b.last_adc) == []
    assert b.unit.faults["repeated"] == 1


def test_adc_counter_jump_is_a_wrong_sequence():
    b = Bench()
    b.good_sample()
    b.sync()
    b.counter += 7
    assert b.unit.on_frame(*b.adc_frame()) == []
    assert b.unit.faults["wrong_sequence"] == 1


def test_some_lost_adc_frames_are_accepted_and_counted():
    b = Bench()
    b.good_sample()
    b.sync()
    b.counter += 2
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))
    assert not dac.held and b.unit.faults["lost"] == 2


def test_corrupt_crc_is_rejected():
    b = Bench()
    b.sync()
    i, d = b.adc_frame()
    assert b.unit.on_frame(i, bytes([d[0] ^ 0xFF]) + d[1:]) == []
    assert b.unit.faults["crc"] == 1 and b.unit.open_sample == 0


@pytest.mark.parametrize("length", [0, 7, 9])
def test_wrong_length_adc_is_rejected(length):
    b = Bench()
    b.sync()
    i, d = b.adc_frame()
    assert b.unit.on_frame(i, (d + bytes(2))[:length]) == []
    assert b.unit.faults["length"] == 1


def test_wrong_length_sync_is_counted():
    b = Bench()
    assert b.unit.on_frame(fr.SYNC_ID, b"\x00") == []
    assert b.unit.faults["length"] == 1


def test_reserved_bits_in_an_adc_frame_are_a_field_fault():
    b = Bench()
    b.sync()
    i, d = b.adc_frame()
    data = bytearray(d)
    data[7] = 0x80
    data[0] = frame_crc(fr.data_id(i), data)
    assert b.unit.on_frame(i, bytes(data)) == []
    assert b.unit.faults["field"] == 1


def test_unknown_id_is_counted():
    b = Bench()
    assert b.unit.on_frame(0x123, bytes(8)) == []
    assert b.unit.faults["unknown_id"] == 1


def test_another_nodes_adc_is_not_ours_and_not_a_fault():
    b = Bench()
    b.sync()
    assert b.unit.on_frame(*fr.encode(fr.Adc(node=2, value=5, sample=0))) == []
    assert sum(b.unit.faults.values()) == 0 and b.unit.open_sample == 0


@pytest.mark.parametrize("flag", ["sensor_fault", "overrange"])
def test_sensor_fault_bit_holds_the_output(flag):
    b = Bench()
    good, _ = b.good_sample()
    b.sync()
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame(**{flag: True})))
    assert dac.held and dac.value == good.value
    assert b.unit.faults["sensor"] == 1


def test_n_consecutive_faults_drive_the_safe_output_with_emcy_ff10():
    b = Bench(fault_limit=3)
    for _ in range(10):
        b.good_sample()
    outs = []
    for _ in range(3):
        b.sync()
        outs.append(b.finish(b.unit.expire()))
    assert [d.held for d, _ in outs[:2]] == [True, True]
    dac, out = outs[2]
    assert dac.safe and dac.value == b.gs.u_safe and b.unit.mode == fr.MODE_SAFE
    assert emcy_codes(out) == [fr.EMCY_SAFE_OUTPUT]
    b.sync()
    dac, out = b.finish(b.unit.expire())          # still safe, no second EMCY
    assert dac.safe and emcy_codes(out) == []


def test_first_good_sample_after_safe_resumes_bumplessly_with_emcy_0000():
    b = Bench(fault_limit=2)
    for _ in range(10):
        b.good_sample()
    for _ in range(2):
        b.sync()
        b.finish(b.unit.expire())
    s, gs = b.unit.s, b.gs
    assert s.u_q == (gs.u_safe - gs.dac_zero) << gs.sU      # the velocity form starts from u_safe
    # the float law (3.4), (2.13) from the same estimate and from u_safe: what the next sample must give
    u_safe = DAC.to_value(gs.u_safe)
    ctrl = FloatController(K_R1, A, B, C, F, -2.0, 2.0)
    ctrl.reset(u_safe, [v / (1 << gs.sX) * ADC.lsb for v in s.xhat[:3]])
    b.sync()
    i, d = b.adc_frame()
    expected = DAC.to_counts(ctrl.step(ADC.to_value(fr.decode(i, d).value), 1.0, u_safe))
    dac, out = b.finish(b.unit.on_frame(i, d))
    assert emcy_codes(out) == [fr.EMCY_NO_ERROR]
    assert abs(dac.value - expected) <= 1 and not dac.safe and not dac.held and b.unit.mode == fr.MODE_NORMAL
    assert b.unit.consecutive == 0


def test_faults_never_raise_on_garbage():
    b = Bench()
    rng = np.random.default_rng(0)
    for _ in range(500):
        i = int(rng.integers(0, 0x800))
        b.unit.on_frame(i, bytes(rng.integers(0, 256, int(rng.integers(0, 9))).astype(np.uint8)))
    assert sum(b.unit.faults.values()) > 0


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


def test_fault_counters_saturate_instead_of_wrapping():
    b = Bench()
    b.unit._faults[Fault.TIMEOUT] = INT32_MAX - 1
    for _ in range(3):
        b.sync()
        b.finish(b.unit.expire())
    assert b.unit.faults["timeout"] == INT32_MAX


def test_fault_limit_must_fit_a_byte():
    with pytest.raises(ValueError, match="fault_limit: expected an integer <= 255, found 256"):
        Unit(paper_gainset(), fault_limit=256)


def test_a_staged_setpoint_applies_at_the_next_boundary_and_acks_its_q16_form():
    b = Bench()
    b.good_sample()
    b.unit.stage(Staged(StageKind.SETPOINT, 0.5, token="sp"))
    assert b.unit.acks.pop() is None and b.unit.y0 == 1.0         # staged: nothing until a boundary
    b.good_sample()
    q16 = round(0.5 / ADC.lsb * 65536)           # 0.5 V / (6/4095 V per count) = 341.25 counts, Q16
    assert q16 == 22364160
    assert b.unit.acks.pop() == AckRecord("sp", True, Reason.NONE, q16, 1)
    assert b.unit.y0 == 0.5 and b.unit.latest().y0 == 0.5 and b.unit.s.y0_q == q16 >> (16 - b.gs.sX)


def test_a_staged_gain_set_applies_at_exactly_its_apply_at_sample():
    b = Bench()
    new = dataclasses.replace(b.gs, version=2)
    b.unit.stage(Staged(StageKind.GAINSET, new, apply_at=3, token="g2"))
    versions = [b.good_sample() and b.unit.latest().version for _ in range(5)]
    assert versions == [1, 1, 1, 2, 2]
    assert b.unit.acks.pop() == AckRecord("g2", True, Reason.NONE, 2, 3) and len(b.unit.acks) == 0


@pytest.mark.parametrize("change, reason, value", [
    (dict(node=2, version=2), Reason.NODE, 2),
    (dict(version=1), Reason.REPLAY, 1),
    (dict(version=2, adc_zero=0), Reason.IO, 0),
])
def test_a_gain_set_refused_at_the_boundary_acks_a_code_and_sends_emcy_ff20(change, reason, value):
    b = Bench()
    b.good_sample()
    b.unit.stage(Staged(StageKind.GAINSET, dataclasses.replace(b.gs, **change), token="bad"))
    _, out = b.good_sample()
    assert b.unit.acks.pop() == AckRecord("bad", False, reason, value, 1)
    assert emcy_codes(out) == [fr.EMCY_GAINSET_REJECTED] and b.unit.faults["rejected_gainset"] == 1
    assert b.unit.gs.version == 1
    _, out = b.good_sample()
    assert emcy_codes(out) == []                   # told once


def test_a_refusal_counted_by_the_link_is_told_in_emcy_ff20_at_the_next_boundary():
    b = Bench()
    b.good_sample()
    b.unit.count_rejected()                        # the link refused a push (e.g. a bad checksum)
    b.sync()
    _, out = b.finish(b.unit.expire())
    assert fr.EMCY_GAINSET_REJECTED in emcy_codes(out)


def test_a_full_stage_box_refuses_at_once_and_counts_a_gain_set():
    b = Bench()
    for k in range(STAGE_CAPACITY):
        b.unit.stage(Staged(StageKind.SETPOINT, 0.1, apply_at=100, token=k))
    b.unit.stage(Staged(StageKind.GAINSET, dataclasses.replace(b.gs, version=2), token="late"))
    assert b.unit.acks.pop() == AckRecord("late", False, Reason.REJECTED, 0, -1)
    assert len(b.unit.inbox) == STAGE_CAPACITY and b.unit.faults["rejected_gainset"] == 1


def test_records_keep_the_newest_samples_in_a_fixed_ring():
    b = Bench()
    b.unit = Unit(b.gs, setpoint=1.0, records=4)
    assert b.unit.latest() is None and len(b.unit.records) == 0
    for _ in range(6):
        b.good_sample()
    b.sync()
    b.finish(b.unit.expire())
    recs = list(b.unit.records)
    assert [r.sample for r in recs] == [3, 4, 5, 6] and len(b.unit.records) == 4
    assert recs[-1] == b.unit.latest() == b.unit.records[-1]
    assert (recs[-1].adc, recs[-1].mode, recs[-1].faults["timeout"]) == (None, fr.MODE_HOLD, 1)
    assert recs[0].adc is not None and recs[0].faults["timeout"] == 0 and recs[0].version == 1
    with pytest.raises(IndexError):
        b.unit.records[4]


@pytest.mark.slow
def test_memory_is_flat_over_100000_samples_through_the_frame_interface():
    gs = paper_gainset()
    unit = Unit(gs, setpoint=1.0)
    warm, n = 1000, 100_000           # the warm-up is shorter than the record ring: slots must not be made lazily

    def frames(l):
        adc = fr.Adc(node=1, value=gs.adc_zero + (l * 37) % 700, sample=l & 0xFFFF, counter=l & 0x0F)
        return fr.encode(fr.Sync(sample=l & 0xFFFF)), fr.encode(adc)

    feed = [frames(l) for l in range(warm + n)]          # built before tracing: only the unit is measured
    tracemalloc.start()
    try:
        for l in range(warm + n):
            if l == warm:
                before = tracemalloc.get_traced_memory()[0]
            (si, sd), (ai, ad) = feed[l]
            unit.on_frame(si, sd)
            if l % 97 == 0:
                unit.expire()                            # a timeout now and then; its ADC frame is then late
            unit.on_frame(ai, ad)
            if l % 1000 == 0:
                unit.stage(Staged(StageKind.SETPOINT, 0.25 * (l % 3), token=l))   # acks never popped
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert unit.last_sample == warm + n - 1 and unit.acks.dropped > 0
    assert unit.faults["timeout"] > 0 and unit.faults["late"] > 0
    # what does not return is allocator free lists (bounded), never a per-sample object
    assert growth < 64 * 1024, f"grew {growth} bytes over {n} samples"


# -- the reliability issue (9): defects 1, 2, 3 and 6, each test failed before its fix ------------------------

def _dacs(out):
    return [fr.decode(*f) for f in out if fr.kind_of(f[0])[0] == "dac"]


def _run_to(b, last):
    sent = {}
    while b.l <= last:
        b.good_sample()
        sent[b.l - 1] = b.last_adc
    return sent


def test_a_replayed_adc_of_a_closed_sample_is_refused_counted_and_not_stepped():
    b = Bench()
    sent = _run_to(b, 20)
    state = (list(b.unit.s.xhat), b.unit.s.u_q)
    assert b.unit.on_frame(*sent[5]) == []                     # ADC(5) again, after sample 20 closed
    assert b.unit.faults["late"] == 1 and b.unit.last_sample == 20 and b.unit.open_sample is None
    assert (list(b.unit.s.xhat), b.unit.s.u_q) == state      # not stepped on the 15-sample-old value
    dac, _ = b.good_sample()                                   # and sample 21 steps as if nothing came
    assert dac.sample == 21 and not dac.held and b.unit.fault_counts() == {"late": 1}


@pytest.mark.parametrize("offset", [-16, -5, -1, 1, 3])
def test_a_crc_valid_adc_of_another_sample_does_not_use_up_the_e2e_counter(offset):
    b = Bench()
    _run_to(b, 20)
    b.sync()
    assert b.unit.on_frame(*b.adc_frame(l=b.l + offset, counter=b.counter)) == []   # the counter ADC(21) will carry
    assert b.unit.fault_counts() == {"late": 1}
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))         # the genuine ADC(21) with that counter
    assert dac.sample == 21 and not dac.held and b.unit.fault_counts() == {"late": 1}


def test_an_adc_after_its_deadline_but_before_the_next_sync_does_not_step_again():
    b = Bench()
    _run_to(b, 4)
    b.sync()
    expired = b.unit.expire()                                  # sample 5 closed at its deadline: held
    late = b.unit.on_frame(*b.adc_frame())                     # ADC(5) comes after all, before SYNC(6)
    assert len(_dacs(expired + late)) == 1 and _dacs(expired)[0].held
    assert b.unit.faults["late"] == 1 and b.unit.last_sample == 5
    b.finish(expired)
    dac, _ = b.good_sample()
    assert dac.sample == 6 and not dac.held


@pytest.mark.parametrize("same_counter", [False, True])
def test_a_sensor_fault_adc_then_the_genuine_one_closes_the_sample_once(same_counter):
    b = Bench()
    _run_to(b, 2)
    b.sync()
    counter = b.counter
    out = b.unit.on_frame(*b.adc_frame(sensor_fault=True))    # ADC(3) with the sensor fault: held
    out += b.unit.on_frame(*b.adc_frame(counter=counter if same_counter else None))   # the genuine ADC(3)
    assert len(_dacs(out)) == 1 and _dacs(out)[0].held and b.unit.last_sample == 3
    assert b.unit.faults["sensor"] == 1 and b.unit.faults["late"] + b.unit.faults["repeated"] == 1


@pytest.mark.parametrize("kind", ["sync", "adc"])
@pytest.mark.parametrize("offset", [0x8000, 0x8001, 0xC000, -1, -15])
def test_a_frame_far_from_the_sample_number_cannot_move_staged_apply_ats(kind, offset):
    b = Bench()
    _run_to(b, 20)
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
    _run_to(b, 4)
    b.l = 0                                                    # the SYNC producer restarts at 0
    for _ in range(RESYNC_SYNCS - 1):
        assert b.sync() == []                                  # a past sample: refused, counted
        b.l += 1
    assert b.unit.fault_counts() == {"late": RESYNC_SYNCS - 1} and b.unit.last_sample == 4
    b.counter = 7                                              # the I/O node's counter starts over too
    dac, _ = b.good_sample()                                   # the next in sequence: followed
    assert b.unit.last_sample == 0x10000 + RESYNC_SYNCS - 1 and dac.sample == RESYNC_SYNCS - 1 and not dac.held
    assert b.unit.fault_counts() == {"late": RESYNC_SYNCS - 1}  # the numbering's jump is not counted as lost


def _reference_loop(gs, setpoint=1.0):
    s = loop.LoopQ31()
    loop.init(s, gs)
    loop.load_setpoint(s, setpoint_q(setpoint, gs.y_lsb))
    return s


@pytest.mark.parametrize("limit", range(1, 9))
def test_every_outage_holds_then_goes_safe_after_exactly_n_then_recovers_bumplessly_losing_nothing_more(limit):
    for k in range(1, limit + 4):
        b = Bench(fault_limit=limit)
        ref = _reference_loop(b.gs)
        for _ in range(10):
            adc = b.io.sample(b.l)
            dac, _ = b.good_sample()
            assert dac.value == loop.step(ref, adc)
        good = dac.value
        for j in range(1, k + 1):                              # ADC(l) sent (its counter moves), never arrives
            b.sync()
            b.adc_frame()
            if j == limit:
                loop.hold(ref, b.gs.u_safe)
            loop.coast(ref)
            dac, out = b.finish(b.unit.expire())
            assert (dac.held, dac.safe) == ((False, True) if j >= limit else (True, False)), (k, j)
            assert dac.value == (b.gs.u_safe if j >= limit else good)
            assert emcy_codes(out) == ([fr.EMCY_SAFE_OUTPUT] if j == limit else [])
        adc = b.io.sample(b.l)
        dac, out = b.good_sample()                             # the first frame after the outage is taken
        assert not dac.held and not dac.safe and dac.value == loop.step(ref, adc), (limit, k)
        assert emcy_codes(out) == ([fr.EMCY_NO_ERROR] if k >= limit else [])
        assert b.unit.fault_counts() == {"timeout": k, "lost": k}, (limit, k)


def test_the_recovery_emcy_carries_the_normal_mode():
    b = Bench(fault_limit=2)
    _run_to(b, 9)
    for _ in range(2):
        b.sync()
        b.finish(b.unit.expire())
    _, out = b.good_sample()
    emcy = [fr.decode(*f) for f in out if fr.kind_of(f[0])[0] == "emcy"]
    assert [(e.code, e.mode) for e in emcy] == [(fr.EMCY_NO_ERROR, fr.MODE_NORMAL)]


def test_a_sensor_fault_frame_counts_sensor_only_not_also_timeout():
    b = Bench()
    b.good_sample()
    b.sync()
    b.finish(b.unit.on_frame(*b.adc_frame(sensor_fault=True)))
    assert b.unit.fault_counts() == {"sensor": 1}


def test_a_bit_flip_anywhere_in_an_adc_frame_is_a_crc_fault_never_a_field_fault():
    b = Bench()
    b.good_sample()
    b.sync()
    i, d = b.adc_frame(counter=b.counter)
    for bit in range(64):
        flipped = bytearray(d)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert b.unit.on_frame(i, bytes(flipped)) == []
    assert b.unit.fault_counts() == {"crc": 64}
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))       # the frame itself is still taken
    assert not dac.held


# -- the fault campaign's row 4: a restarted unit resumes from the DAC the I/O node applies -------------------

@pytest.mark.parametrize("design", ["r1", "r02"])
def test_a_restarted_unit_resumes_bumplessly_from_the_applied_dac_of_its_first_adc_frame(design):
    b = Bench(design)
    _run_to(b, 39)                                              # settled at the set-point
    applied = b.io.dac.to_counts(b.io.u)                        # what the plant holds: DAC(39)
    assert abs(applied - b.gs.dac_zero) > 100                   # far from the zero count a fresh start would use
    restarted = Unit(b.gs, setpoint=1.0)                        # no sample history (its store gave the set)
    for _ in range(10):
        sync = fr.encode(fr.Sync(sample=b.l))
        frame = b.adc_frame(applied=b.io.dac.to_counts(b.io.u))
        (dac,) = _dacs(restarted.on_frame(*sync) + restarted.on_frame(*frame))
        going, _ = b.finish(b.unit.on_frame(*sync) + b.unit.on_frame(*frame))      # the unit that was never stopped
        assert abs(dac.value - going.value) <= 2 and not dac.held, (b.l, dac.value, going.value)
    fresh = Bench(design)
    _run_to(fresh, 39)
    fresh.unit = Unit(fresh.gs, setpoint=1.0)
    assert abs(fresh.good_sample()[0].value - applied) > 100    # what a start from the zero count does instead


def test_a_restarted_unit_whose_first_frame_has_a_sensor_fault_holds_what_the_plant_applies():
    b = Bench()
    b.sync()
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame(applied=2500, sensor_fault=True)))
    assert dac.held and dac.value == 2500


def test_only_the_first_adc_frame_sets_the_output_later_applied_values_are_not_read():
    runs = []
    for later in (0, 4095):
        b = Bench()
        dacs = []
        for k in range(5):
            b.sync()
            dac, _ = b.finish(b.unit.on_frame(*b.adc_frame(applied=b.gs.dac_zero + 300 if k == 0 else later)))
            dacs.append(dac.value)
        runs.append(dacs)
    assert runs[0] == runs[1] and runs[0][0] != Bench().good_sample()[0].value


def test_a_unit_fed_frames_without_the_applied_dac_starts_from_the_zero_count():
    b = Bench()
    b.sync()
    b.unit.on_frame(*b.adc_frame())
    ref = _reference_loop(b.gs)
    assert b.unit.latest().dac == loop.step(ref, b.unit.latest().adc)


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
        dac_samples += [d.sample for d in _dacs(out)]
        for d in _dacs(out):
            b.io.apply(b.l, d.value)
    closed = [r.sample for r in b.unit.records]
    assert all(x < y for x, y in zip(closed, closed[1:])), "a sample number went back or closed twice"
    assert len(dac_samples) == len(closed) == len(set(closed))            # exactly one DAC frame per sample
    assert [s & 0xFFFF for s in closed] == dac_samples
