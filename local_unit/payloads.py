"""What the unit's link publishes besides acks: telemetry and the state-query answer (pure).

The payload shapes are those of :mod:`contract.messages`; engineering units are made
here, at the edge, from the gain set's converter scaling (:class:`contract.scaling.Converter`),
never in the loop.
"""
from __future__ import annotations

from contract.messages import CONTROLS
from contract.scaling import Converter


def adc(gs) -> Converter:
    """The ADC channel a gain set was made for (its span bounds a set-point)."""
    return Converter(gs.adc_bits, gs.y_lsb, gs.adc_zero)


def dac(gs) -> Converter:
    """The DAC channel a gain set was made for."""
    return Converter(gs.dac_bits, gs.u_lsb, gs.dac_zero)


def _nonzero(faults: dict) -> dict:
    return {k: v for k, v in dict(faults).items() if v}


def telemetry(node: int, rec, gs, now_unix_s: float) -> dict:
    """The telemetry payload of one sample's record (``y`` None in a held sample).

    Parameters
    ----------
    node : int
    rec : local_unit.unit.Record
    gs : contract.gainset.GainSet
        The set in force (its scaling turns counts into engineering units).
    now_unix_s : float
        The unit's clock when sent.
    """
    y = None if rec.adc is None else adc(gs).to_value(rec.adc)
    return {"node": node, "sample": rec.sample, "y0": rec.y0, "y": y, "u": dac(gs).to_value(rec.dac),
            "adc": rec.adc, "dac": rec.dac, "mode": rec.mode, "control": CONTROLS[rec.control], "version": rec.version,
            "faults": _nonzero(rec.faults), "time_unix_s": now_unix_s}


def state(unit, pending: int, sample_time_unix_s: float | None, now_unix_s: float) -> dict:
    """The state-queryable answer: active gain set, mode, control, last sample, faults, staged items, lease.

    Parameters
    ----------
    unit : local_unit.unit.Unit
    pending : int
        Items staged and not acked yet.
    sample_time_unix_s : float or None
        When the link last saw a new sample (None before the first).
    now_unix_s : float
    """
    gs = unit.gs
    m = unit.manual
    return {"node": unit.node, "version": gs.version, "gainset": gs.doc, "mode": unit.mode,
            "control": CONTROLS[m.control], "sample": unit.last_sample, "y0": unit.y0,
            "faults": _nonzero(unit.faults), "pending": pending, "lease_samples": m.lease,
            "lease_expired": unit.faults["lease"], "sample_time_unix_s": sample_time_unix_s, "time_unix_s": now_unix_s}
