"""Fixed-size buffers of the unit: staged items, the ack queue, the record ring; allocated once.

:class:`StageBox` holds at most ``capacity`` staged items until their sample boundary.
:class:`AckQueue` is a FIFO of ``capacity`` slots between the loop (which pushes an ack
record per staged item it applies or refuses) and the link (which pops them); a push on a
full queue drops the new record and counts it. :class:`RecordRing` keeps the newest
``capacity`` samples as parallel arrays written in place, one slot per closed sample, as
a C array of structs would; reading a slot builds its view at the edge.
"""
from __future__ import annotations

import threading
from array import array

COUNT_MAX = (1 << 31) - 1     # a drop counter saturates here (int32), never wraps


class StageBox:
    """At most ``capacity`` staged items in arrival order: put from any thread, taken at a boundary.

    An item stays until it is due (:meth:`take_due`) or is removed by its token (:meth:`remove`);
    a put into a full box is refused.
    ``qsize`` answers as ``queue.Queue`` does (the edges and tests ask it).
    """

    __slots__ = ("_slots", "_count", "_lock")

    def __init__(self, capacity: int):
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"stage box capacity: expected an integer >= 1, found {capacity!r}")
        self._slots = [None] * capacity
        self._count = 0
        self._lock = threading.Lock()

    def put(self, item) -> bool:
        """Keep ``item`` (it has ``apply_at``: a sample number or None); False if the box is full."""
        with self._lock:
            if self._count == len(self._slots):
                return False
            self._slots[self._count] = item
            self._count += 1
            return True

    @property
    def capacity(self) -> int:
        return len(self._slots)

    def take_due(self, l: int):
        """The oldest item due at sample ``l`` (``apply_at`` None or <= ``l``), removed; None if none is."""
        with self._lock:
            for i in range(self._count):
                at = self._slots[i].apply_at
                if at is None or at <= l:
                    return self._take(i)
            return None

    def remove(self, token):
        """The item staged with ``token``, removed (a set superseded before its boundary); None if none is."""
        with self._lock:
            for i in range(self._count):
                if self._slots[i].token == token:
                    return self._take(i)
            return None

    def _take(self, i: int):
        slots = self._slots
        item = slots[i]
        for j in range(i + 1, self._count):
            slots[j - 1] = slots[j]
        self._count -= 1
        slots[self._count] = None
        return item

    def qsize(self) -> int:
        return self._count

    def __len__(self) -> int:
        return self._count


class AckQueue:
    """A bounded FIFO of records (``push``/``pop``), ``capacity`` slots allocated once.

    Parameters
    ----------
    capacity : int
        Slots; a push while all are taken is dropped and counted in :attr:`dropped`.

    One producer and one consumer may run in different threads (a lock guards the indices,
    as a chip masks the interrupt that shares them).
    """

    __slots__ = ("_slots", "_head", "_count", "dropped", "_lock")

    def __init__(self, capacity: int):
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"ack queue capacity: expected an integer >= 1, found {capacity!r}")
        self._slots = [None] * capacity
        self._head = 0            # oldest queued slot
        self._count = 0
        self.dropped = 0          # records refused because the queue was full
        self._lock = threading.Lock()

    @property
    def capacity(self) -> int:
        return len(self._slots)

    def push(self, record) -> bool:
        """Queue ``record``; False if the queue is full (the record is dropped and counted)."""
        with self._lock:
            if self._count == len(self._slots):
                self.dropped = min(self.dropped + 1, COUNT_MAX)
                return False
            i = (self._head + self._count) % len(self._slots)
            self._slots[i] = record
            self._count += 1
            return True

    def pop(self):
        """The oldest record, or None when the queue is empty."""
        with self._lock:
            if not self._count:
                return None
            i = self._head
            record, self._slots[i] = self._slots[i], None
            self._head = (i + 1) % len(self._slots)
            self._count -= 1
            return record

    def __len__(self) -> int:
        return self._count


class RecordRing:
    """The newest ``capacity`` closed samples, one slot each, in preallocated parallel arrays.

    Parameters
    ----------
    capacity : int
        Slots; the oldest is overwritten once all are written.
    n_faults : int
        Fault counters copied into each slot.
    view : callable
        ``view(sample, setpoint_q16, adc, dac, mode, version, faults) -> object``: what
        ``ring[k]`` returns (``adc`` -1 for a sample without a valid measurement).
    """

    def __init__(self, capacity: int, n_faults: int, view):
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"record ring capacity: expected an integer >= 1, found {capacity!r}")
        self.capacity, self.n_faults, self._view = capacity, n_faults, view
        self.sample = array("q", bytes(8 * capacity))        # sample number
        self.setpoint = array("q", bytes(8 * capacity))      # set-point in force, Q16 ADC counts from zero
        self.adc = array("i", bytes(4 * capacity))           # ADC count, -1 for none (held or coasted)
        self.dac = array("i", bytes(4 * capacity))           # DAC count sent
        self.mode = array("b", bytes(capacity))              # MODE_NORMAL / HOLD / SAFE
        self.version = array("q", bytes(8 * capacity))       # gain-set version that computed it
        self.faults = array("i", bytes(4 * capacity * n_faults))   # the counters when it closed
        self.head = 0             # the slot written next
        self.count = 0            # slots written, up to capacity

    def write(self, sample: int, setpoint: int, adc: int, dac: int, mode: int, version: int,
              faults: array) -> None:
        """Fill the next slot in place (the oldest once the ring is full)."""
        i = self.head
        self.sample[i], self.setpoint[i], self.adc[i], self.dac[i] = sample, setpoint, adc, dac
        self.mode[i], self.version[i] = mode, version
        n = self.n_faults
        self.faults[i * n:(i + 1) * n] = faults
        self.head = i + 1 if i + 1 < self.capacity else 0
        if self.count < self.capacity:
            self.count += 1

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, k: int):
        """The view of the ``k``-th oldest slot (negative: from the newest, ``ring[-1]``)."""
        if not -self.count <= k < self.count:
            raise IndexError(f"record {k}: the ring holds {self.count}")
        i = (self.head - self.count + (k % self.count)) % self.capacity
        n = self.n_faults
        return self._view(self.sample[i], self.setpoint[i], self.adc[i], self.dac[i], self.mode[i],
                          self.version[i], self.faults[i * n:(i + 1) * n])

    def __iter__(self):
        for k in range(self.count):
            yield self[k]

    def latest(self):
        """The newest slot's view, or None before the first sample."""
        return self[-1] if self.count else None
