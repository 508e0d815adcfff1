"""The chip's RAM footprint (local_unit.footprint)."""
import ctypes

from contract.gainset import N_MAX
from local_unit import footprint
from local_unit.faults import Fault
from local_unit.loop import LoopQ31 as PyLoop
from local_unit.unit import ACK_CAPACITY, STAGE_CAPACITY, Unit
from loophelpers import paper_gainset


def test_layout_sizes_are_what_a_32_bit_c_compiler_gives_by_hand():
    assert (N_MAX, len(Fault), ACK_CAPACITY, STAGE_CAPACITY, footprint.CHIP_RECORDS) == (8, 15, 8, 8, 1)
    # Coefficients: A 64*4 = 256, B C F 3*8*4 = 96, K 9*4 = 36 -> 388; u_min_q u_max_q 8 -> 396;
    # uint64 version aligned to 8: 4 padding -> 400 + 8 = 408; 3 uint16 -> 414; 8 int8/uint8 -> 422;
    # size rounded up to the alignment 8 -> 424
    assert ctypes.sizeof(footprint.Coefficients) == 424
    # LoopQ31: coefficients 424, xhat and x0 2*32, u_q dac_prev y0_q 12 -> 500, rounded to 8 -> 504
    assert ctypes.sizeof(footprint.LoopQ31) == 504
    # UnitState: 4 uint32/int32 16, faults 15*4 60, e2e_lost 4, lease 4 -> 84, resync_s16 and manual_dac
    # 2*2 -> 88, 8 bytes -> 96 (the control state shares the mode byte, the two alive counters a byte)
    assert ctypes.sizeof(footprint.UnitState) == 96
    # Chip: 504 + 424 + 96 = 1024, a multiple of 8: the goal exactly
    assert footprint.control() == 1024
    # AckSlot 8+4+2+1+1 = 16; StagedSlot 4+4+2+1+1 = 12; RecordSlot 8+4+4+60+2+2+1 = 81 -> 88
    # LinkBuffers: 8*16 = 128, 4 + 4*1 -> 136, 8*12 = 96 -> 232, 1*88 -> 320
    assert ctypes.sizeof(footprint.LinkBuffers) == 320
    assert footprint.total() == 1024 + 320


def test_table_rows_sum_to_the_total():
    assert sum(size for _, _, size in footprint.table()) == footprint.total()


def test_control_state_is_within_one_kib():
    assert footprint.control() <= footprint.RAM_GOAL == 1024


def test_c_layout_has_every_field_of_the_python_loop_struct():
    c_fields = {name for name, _ in footprint.Coefficients._fields_} | {n for n, _ in footprint.LoopQ31._fields_}
    assert set(PyLoop.__slots__) <= c_fields


def test_arrays_are_sized_for_n_max():
    assert footprint.Coefficients.A.size == 4 * N_MAX * N_MAX
    assert footprint.LoopQ31.xhat.size == 4 * N_MAX


def test_fault_counters_are_int32_in_python_and_in_c():
    unit = Unit(paper_gainset())
    assert (unit._faults.typecode, unit._faults.itemsize, len(unit._faults)) == ("i", 4, len(Fault))
    assert footprint.UnitState.faults.size == 4 * len(Fault)


def test_link_buffers_follow_the_units_capacities():
    unit = Unit(paper_gainset())
    assert unit.acks.capacity == ACK_CAPACITY and footprint.LinkBuffers.acks.size == 16 * ACK_CAPACITY
    assert footprint.LinkBuffers.staged.size == 12 * STAGE_CAPACITY


def test_report_ends_with_the_total_and_judges_the_control_state():
    lines = footprint.report().splitlines()
    assert lines[-1].split()[-1] == str(footprint.total())
    verdict = next(line for line in lines if line.startswith("control state"))
    assert "within 1024 B" in verdict and verdict.split()[-1] == str(footprint.control())


def test_the_chip_keeps_the_manual_mode_state_in_the_c_types_of_its_ranges():
    fields = dict(footprint.UnitState._fields_)
    assert (fields["lease"], fields["manual_dac"]) == (ctypes.c_int32, ctypes.c_uint16)
    # the control state (auto, manual, hold: 0..2) fits the two bits above the fault mode in the mode byte,
    # as a record's mode byte keeps it
    from local_unit.staged import Control
    from local_unit.unit import _MODE_BITS
    assert max(Control) < 4 and _MODE_BITS == 2 and fields["mode"] == ctypes.c_uint8
    from local_unit.manual import Manual
    assert set(Manual.__slots__) == {"control", "dac", "lease"}      # every field of the Python state has a place
