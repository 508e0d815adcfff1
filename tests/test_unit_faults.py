"""The unit's faults (local_unit.unit): each fault kind, hold, the safe output after N, recovery."""
import numpy as np
import pytest

from contract import frames as fr
from contract.e2e import frame_crc
from local_unit.faults import Fault
from local_unit.fixed import INT32_MAX
from local_unit import loop
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, F, K_R1, paper_gainset
from supervisor.simulate import FloatController
from unithelpers import Bench, emcy_codes, reference_loop, run_to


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


def test_repeated_adc_frame_is_rejected():
    b = Bench()
    b.good_sample()
    assert b.unit.on_frame(*b.last_adc) == []
    assert b.unit.faults["repeated"] == 1


def test_a_copy_of_the_last_adc_frame_while_the_next_sample_is_open_is_repeated():
    b = Bench()
    b.good_sample()
    b.sync()                                                   # sample 1 open
    assert b.unit.on_frame(*b.last_adc) == []
    assert b.unit.fault_counts() == {"repeated": 1} and b.unit.open_sample == 1
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))         # the genuine ADC(1) is still taken
    assert not dac.held


@pytest.mark.parametrize("back", [16, 32, 15, 3])
def test_a_replayed_older_adc_frame_is_late_whatever_its_counter_says(back):
    # the 16-bit sample number says the frame is past; a 4-bit counter equal modulo 16 is no repeat
    b = Bench()
    sent = run_to(b, 40)
    b.sync()
    assert b.unit.on_frame(*sent[40 - back]) == []
    assert b.unit.fault_counts() == {"late": 1}
    dac, _ = b.finish(b.unit.on_frame(*b.adc_frame()))         # the counter was not touched: ADC(41) taken
    assert not dac.held and b.unit.fault_counts() == {"late": 1}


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


@pytest.mark.parametrize("limit", [1, 3])
def test_going_safe_coasts_the_estimate_on_the_output_the_plant_had_not_on_the_safe_output(limit):
    b = Bench(fault_limit=limit)
    run_to(b, 9)
    for _ in range(limit - 1):                                 # held samples: the output stays as it was
        b.sync()
        b.finish(b.unit.expire())
    s, gs, n = b.unit.s, b.gs, b.gs.n
    applied = s.dac_prev                                       # DAC counts (from the zero) over the sample closing
    assert abs(applied + gs.dac_zero - gs.u_safe) > 100        # far from the safe output, so the case tells
    # (3.4) open loop, in floats from the set's integers: x0(l) = A xhat(l-1) + B u(l-1), u(l-1) applied
    a = np.array(gs.A, dtype=float).reshape(n, n) / 2 ** gs.sA
    want = a @ (np.array(s.xhat[:n]) / 2 ** gs.sX) + np.array(gs.B, dtype=float) / 2 ** gs.sB * applied
    b.sync()
    dac, _ = b.finish(b.unit.expire())
    assert dac.safe and dac.value == gs.u_safe
    got = np.array(b.unit.s.xhat[:n]) / 2 ** gs.sX
    assert np.max(np.abs(got - want)) < 1e-3, (got, want)     # ADC counts; u_safe instead would be off by ~350


def test_faults_never_raise_on_garbage():
    b = Bench()
    rng = np.random.default_rng(0)
    for _ in range(500):
        i = int(rng.integers(0, 0x800))
        b.unit.on_frame(i, bytes(rng.integers(0, 256, int(rng.integers(0, 9))).astype(np.uint8)))
    assert sum(b.unit.faults.values()) > 0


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


# -- the reliability issue (9), its fault-path tests (the sample-numbering ones are in test_unit_samples.py) ------

@pytest.mark.parametrize("limit", range(1, 9))
def test_every_outage_holds_then_goes_safe_after_exactly_n_then_recovers_bumplessly_losing_nothing_more(limit):
    for k in range(1, limit + 4):
        b = Bench(fault_limit=limit)
        ref = reference_loop(b.gs)
        for _ in range(10):
            adc = b.io.sample(b.l)
            dac, _ = b.good_sample()
            assert dac.value == loop.step(ref, adc)
        good = dac.value
        for j in range(1, k + 1):                              # ADC(l) sent (its counter moves), never arrives
            b.sync()
            b.adc_frame()
            loop.coast(ref)                                    # on the output the plant had, then safe
            if j == limit:
                loop.hold(ref, b.gs.u_safe)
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
    run_to(b, 9)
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
