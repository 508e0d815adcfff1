"""The unit's sample state machine (local_unit.unit): every fault path, frame by frame, no bus."""
import copy

import numpy as np
import pytest

from contract import frames as fr
from contract.e2e import frame_crc
from local_unit import loop
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, paper_gainset
from plant_sim.plant import LinearPlant, PlantIO
from supervisor.intsim import simulate_integer


class Bench:
    """A unit fed SYNC and ADC frames by a plant, sample by sample."""

    def __init__(self, design="r1", fault_limit=3, setpoint=1.0):
        self.gs = paper_gainset(design)
        self.unit = Unit(self.gs, fault_limit=fault_limit, setpoint=setpoint)
        self.io = PlantIO(LinearPlant(A, B, C), ADC, DAC)
        self.l, self.counter, self.last_adc = 0, 0, None

    def adc_frame(self, l=None, value=None, **kw):
        frame = fr.Adc(node=1, value=self.io.sample(self.l) if value is None else value,
                       sample=(self.l if l is None else l) & 0xFFFF, counter=self.counter, **kw)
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


def test_good_samples_match_simulate_integer():
    b = Bench()
    ref = simulate_integer(b.gs, A, B, C, ADC, DAC, 30, setpoint=1.0)
    assert [b.good_sample()[0].value for _ in range(30)] == ref["dac"].tolist()
    assert sum(b.unit.faults.values()) == 0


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
    state = copy.deepcopy(b.unit.s)
    assert state.u_q == (b.gs.u_safe - b.gs.dac_zero) << b.gs.sU      # the velocity form starts from u_safe
    b.sync()
    i, d = b.adc_frame()
    expected = loop.step(state, fr.decode(i, d).value)
    dac, out = b.finish(b.unit.on_frame(i, d))
    assert emcy_codes(out) == [fr.EMCY_NO_ERROR]
    assert dac.value == expected and not dac.safe and not dac.held and b.unit.mode == fr.MODE_NORMAL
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
