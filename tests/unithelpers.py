"""Shared helpers for the unit's tests (test_unit*.py): a bench that feeds a Unit frame by frame from a plant.

Imported by the test modules (``from unithelpers import ...``); pytest puts this folder on sys.path.
"""
from __future__ import annotations

from contract import frames as fr
from contract.scaling import setpoint_q
from local_unit import loop
from local_unit.unit import Unit
from loophelpers import ADC, DAC, A, B, C, paper_gainset
from plant_sim.plant import LinearPlant, PlantIO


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
    """The EMCY codes among the frames ``out``, in order."""
    return [int.from_bytes(d[0:2], "little") for i, d in out if fr.kind_of(i)[0] == "emcy"]


def decoded_dacs(out):
    """The DAC frames among the frames ``out``, decoded."""
    return [fr.decode(*f) for f in out if fr.kind_of(f[0])[0] == "dac"]


def run_to(b, last):
    """Good samples on the bench ``b`` up to sample ``last``; returns {sample: the ADC frame sent}."""
    sent = {}
    while b.l <= last:
        b.good_sample()
        sent[b.l - 1] = b.last_adc
    return sent


def reference_loop(gs, setpoint=1.0):
    """A bare integer loop (local_unit.loop) for ``gs`` at ``setpoint``: what the unit must step like."""
    s = loop.LoopQ31()
    loop.init(s, gs)
    loop.load_setpoint(s, setpoint_q(setpoint, gs.y_lsb))
    return s
