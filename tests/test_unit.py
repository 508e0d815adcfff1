"""The unit's step (local_unit.unit): frames in, DAC out, the float law, the record ring, flat memory, restarts."""
import tracemalloc

import pytest

from contract import frames as fr
from local_unit import loop
from local_unit.unit import Staged, StageKind, Unit
from loophelpers import ADC, DAC, DESIGNS, F, paper_gainset, paper_K
from supervisor.models import paper_model
from supervisor.simulate import simulate
from unithelpers import Bench, decoded_dacs, reference_loop, run_to


@pytest.mark.parametrize("design", ["r1", "r02"])
def test_good_samples_follow_the_float_law_through_the_converters(design):
    b = Bench(design)
    r, alpha = DESIGNS[design]
    ref = simulate(paper_model(), paper_K(r, alpha), F, 40, setpoint=1.0, u_min=-2.0, u_max=2.0, adc=ADC, dac=DAC)
    dacs = [b.good_sample()[0].value for _ in range(40)]
    assert max(abs(d - DAC.to_counts(u)) for d, u in zip(dacs, ref["u"])) <= 1
    assert sum(b.unit.faults.values()) == 0 and b.unit.last_sample == 39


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


# -- the fault campaign's row 4: a restarted unit resumes from the DAC the I/O node applies -------------------

@pytest.mark.parametrize("design", ["r1", "r02"])
def test_a_restarted_unit_resumes_bumplessly_from_the_applied_dac_of_its_first_adc_frame(design):
    b = Bench(design)
    run_to(b, 39)                                              # settled at the set-point
    applied = b.io.dac.to_counts(b.io.u)                        # what the plant holds: DAC(39)
    assert abs(applied - b.gs.dac_zero) > 100                   # far from the zero count a fresh start would use
    restarted = Unit(b.gs, setpoint=1.0)                        # no sample history (its store gave the set)
    for _ in range(10):
        sync = fr.encode(fr.Sync(sample=b.l))
        frame = b.adc_frame(applied=b.io.dac.to_counts(b.io.u))
        (dac,) = decoded_dacs(restarted.on_frame(*sync) + restarted.on_frame(*frame))
        going, _ = b.finish(b.unit.on_frame(*sync) + b.unit.on_frame(*frame))      # the unit that was never stopped
        assert abs(dac.value - going.value) <= 2 and not dac.held, (b.l, dac.value, going.value)
    fresh = Bench(design)
    run_to(fresh, 39)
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
    ref = reference_loop(b.gs)
    assert b.unit.latest().dac == loop.step(ref, b.unit.latest().adc)
