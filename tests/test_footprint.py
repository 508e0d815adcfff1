"""The chip's RAM footprint (local_unit.footprint)."""
import ctypes

from contract.gainset import N_MAX
from local_unit import footprint
from local_unit.loop import LoopQ31 as PyLoop


def test_table_rows_sum_to_the_struct_size():
    assert sum(size for _, _, size in footprint.table()) == footprint.total() == ctypes.sizeof(footprint.Chip)


def test_footprint_is_within_one_kib():
    assert footprint.total() <= footprint.RAM_GOAL == 1024


def test_c_layout_has_every_field_of_the_python_loop_struct():
    c_fields = {name for name, _ in footprint.Coefficients._fields_} | {n for n, _ in footprint.LoopQ31._fields_}
    assert set(PyLoop.__slots__) <= c_fields


def test_arrays_are_sized_for_n_max():
    assert footprint.Coefficients.A.size == 4 * N_MAX * N_MAX
    assert footprint.LoopQ31.xhat.size == 4 * N_MAX


def test_report_ends_with_the_total():
    last = footprint.report().splitlines()[-1]
    assert last.split()[-1] == str(footprint.total()) and "within 1024 B" in last
