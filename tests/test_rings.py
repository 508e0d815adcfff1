"""The unit's fixed-size buffers (local_unit.rings): stage box, ack queue, record ring."""
from array import array
from types import SimpleNamespace

import pytest

from local_unit.rings import AckQueue, RecordRing, StageBox


def _item(name, apply_at=None):
    return SimpleNamespace(name=name, apply_at=apply_at)


def test_stage_box_gives_the_oldest_due_item_first_and_keeps_the_rest():
    box = StageBox(4)
    for item in (_item("a", 5), _item("b"), _item("c", 2), _item("d", 9)):
        assert box.put(item)
    assert [box.take_due(3).name, box.take_due(3).name, box.take_due(3)] == ["b", "c", None]
    assert len(box) == box.qsize() == 2
    assert box.take_due(9).name == "a" and box.take_due(9).name == "d" and len(box) == 0


def test_a_full_stage_box_refuses():
    box = StageBox(2)
    assert box.put(_item("a", 9)) and box.put(_item("b", 9)) and not box.put(_item("c"))
    assert len(box) == 2


def test_ack_queue_is_fifo_bounded_and_counts_what_it_drops():
    q = AckQueue(3)
    assert [q.push(k) for k in range(5)] == [True, True, True, False, False]
    assert len(q) == 3 and q.dropped == 2
    assert q.pop() == 0 and q.push(5)                         # a slot freed is reused
    assert [q.pop(), q.pop(), q.pop(), q.pop()] == [1, 2, 5, None]
    assert len(q) == 0 and q.capacity == 3


@pytest.mark.parametrize("capacity", [0, -1, 1.5])
def test_capacities_must_be_positive_integers(capacity):
    for make in (StageBox, AckQueue, lambda c: RecordRing(c, 1, tuple)):
        with pytest.raises(ValueError, match=f"capacity: expected an integer >= 1, found {capacity!r}"):
            make(capacity)


def test_record_ring_overwrites_the_oldest_slot_in_place():
    ring = RecordRing(3, 2, lambda *fields: fields)
    arrays = (ring.sample, ring.faults)
    for l in range(5):
        ring.write(l, 100 + l, -1 if l == 3 else 10 * l, 20 * l, l % 3, 7, array("i", [l, 2 * l]))
    assert len(ring) == 3 and (ring.sample, ring.faults) == arrays and len(ring.sample) == 3
    assert [r[0] for r in ring] == [2, 3, 4]
    assert ring[-1] == ring.latest() == (4, 104, 40, 80, 1, 7, array("i", [4, 8]))
    assert ring[1][2] == -1 and ring[0] == ring[-3]
    with pytest.raises(IndexError, match="record 3: the ring holds 3"):
        ring[3]


def test_an_empty_record_ring_has_no_latest():
    ring = RecordRing(2, 1, tuple)
    assert ring.latest() is None and list(ring) == []
