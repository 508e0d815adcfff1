"""CAN bus load of a configuration: bits on the wire per sample, worst case, and the load in percent.

A CAN 2.0A (11-bit identifier) data frame with ``n`` data bytes has

    SOF 1 + identifier 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15   = 34 + 8n bits

subject to bit stuffing (a stuff bit after every 5 equal bits; worst case one per 4 bits
after the first, so ``floor((34 + 8n - 1) / 4)`` stuff bits), then the unstuffed tail

    CRC delimiter 1 + ACK slot 1 + ACK delimiter 1 + EOF 7 + interframe space 3 = 13 bits.

So a frame takes at most ``47 + 8n + floor((33 + 8n) / 4)`` bit times: 135 for 8 bytes,
75 for SYNC's 2 bytes, 65 for a heartbeat's 1 byte (Davis, Burns, Bril, Lukkien,
"Controller Area Network (CAN) schedulability analysis", Real-Time Systems 35, 2007, eq. 2).

Per sample of ``loops`` loops (frames of :mod:`contract.frames`): one SYNC, and per loop
one ADC frame and one DAC frame (8 bytes each); plus each unit's heartbeat (1 byte) every
``heartbeat_s``, spread over the samples. EMCY frames are sent only on a fault and are not
counted.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from contract import frames as fr

DEFAULT_BITRATE = 500_000
WARN_PCT = 70.0
LIMIT_PCT = 100.0
SYNC_BYTES, PDO_BYTES, HEARTBEAT_BYTES = 2, 8, 1
BITRATES = (125_000, 250_000, 500_000, 1_000_000)


class BusLoadError(ValueError):
    """A configuration the bus cannot carry, or nonsense numbers (one-line message)."""


def frame_bits(data_bytes: int) -> int:
    """Worst-case bit times of one CAN 2.0A data frame with ``data_bytes`` bytes (stuffing and IFS included)."""
    if isinstance(data_bytes, bool) or not isinstance(data_bytes, int) or not 0 <= data_bytes <= 8:
        raise BusLoadError(f"data bytes: expected an integer 0..8, found {data_bytes!r}")
    stuffed = 34 + 8 * data_bytes
    return stuffed + (stuffed - 1) // 4 + 13


@dataclass(frozen=True)
class BusLoad:
    """The load of one configuration (the ``bus_load`` JSON object: ``bitrate``, ``bits_per_sample``, ``load_pct``)."""
    bitrate: int
    bits_per_sample: float
    load_pct: float
    loops: int
    period_s: float

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: d[k] for k in ("bitrate", "bits_per_sample", "load_pct", "loops", "period_s")}

    def describe(self) -> str:
        return (f"bus load {self.load_pct:.1f} % of {self.bitrate} bit/s ({self.loops} loop(s), "
                f"{self.bits_per_sample:.0f} bits per {self.period_s:g} s sample, worst-case stuffing)")


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise BusLoadError(f"{name}: expected a finite number > 0, found {value!r}")
    return float(value)


def bits_per_sample(loops: int, period_s: float, heartbeat_s: float = 1.0) -> float:
    """Worst-case bits on the wire per sample: SYNC + loops x (ADC + DAC) + the heartbeats' share."""
    if isinstance(loops, bool) or not isinstance(loops, int) or not fr.NODE_MIN <= loops <= fr.NODE_MAX:
        raise BusLoadError(f"loops: expected an integer {fr.NODE_MIN}..{fr.NODE_MAX}, found {loops!r}")
    period_s, heartbeat_s = _positive("period", period_s), _positive("heartbeat period", heartbeat_s)
    per_loop = 2 * frame_bits(PDO_BYTES) + frame_bits(HEARTBEAT_BYTES) * period_s / heartbeat_s
    return frame_bits(SYNC_BYTES) + loops * per_loop


def bus_load(loops: int, period_s: float, bitrate: int = DEFAULT_BITRATE, heartbeat_s: float = 1.0) -> BusLoad:
    """The load of ``loops`` loops sampled every ``period_s`` on a ``bitrate`` bus, in percent."""
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or not 10_000 <= bitrate <= 1_000_000:
        raise BusLoadError(f"bitrate: expected an integer 10000..1000000 bit/s (CAN 2.0), found {bitrate!r}")
    bits = bits_per_sample(loops, period_s, heartbeat_s)
    return BusLoad(bitrate, bits, 100.0 * bits / (period_s * bitrate), loops, float(period_s))


def check(load: BusLoad) -> str | None:
    """Raise :class:`BusLoadError` above 100 %; return a warning line above 70 %, else None."""
    if load.load_pct > LIMIT_PCT:
        raise BusLoadError(f"{load.describe()}: expected at most {LIMIT_PCT:g} %; use fewer loops per bus, "
                           "a longer --period or a higher --bitrate")
    if load.load_pct > WARN_PCT:
        return f"warning: {load.describe()} is above {WARN_PCT:g} %: little room for retransmissions and EMCY"
    return None


def max_loop_samples_per_s(bitrate: int, loops: int = 1) -> float:
    """Loop-samples per second a ``bitrate`` bus carries at 100 % load, ``loops`` loops sharing each SYNC
    (heartbeats, 65 bits per unit per second by default, neglected)."""
    per_sample = frame_bits(SYNC_BYTES) + loops * 2 * frame_bits(PDO_BYTES)
    return bitrate / per_sample * loops
