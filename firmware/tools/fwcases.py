"""Test inputs for the firmware: gain sets from the supervisor's own design pipeline, and
selftest.h scripts with the replies ``local_unit.loop`` predicts for them.

Used by ``tests/test_firmware*.py``, ``bench/bench_firmware.py`` and ``icount.py``.
"""
from __future__ import annotations

from fwharness import gainset_line


class Case:
    """One gain set with what made it: the plant model (engineering units), the converters, the
    float design (``K``, observer gain ``f``) it was quantised from."""

    def __init__(self, gs, model, adc, dac, K=None, f=None):
        self.gs, self.model, self.adc, self.dac, self.K, self.f = gs, model, adc, dac, K, f


def _random_plant(rng):
    from supervisor.models import paper_model, sopdt_model
    if rng.random() < 0.1:
        return paper_model()
    n_target = int(rng.integers(1, 9))
    nc = 1 if n_target == 1 else int(rng.integers(1, 3))
    m = n_target - nc                      # delayed-input states: d whole samples (+1 for a fraction)
    frac = m > 0 and rng.random() < 0.5
    delay = (m - 1 + rng.uniform(0.1, 0.9)) if frac else float(m)
    gain = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 3.0))
    T2 = float(rng.uniform(0.2, 4.0)) if nc == 2 else 0.0
    return sopdt_model(gain, delay, float(rng.uniform(0.3, 6.0)), T2, 1.0)


def _random_converters(rng):
    from contract.scaling import Converter
    adc = Converter.from_range(int(rng.integers(6, 17)), -float(rng.uniform(0.0, 4.0)), float(rng.uniform(0.5, 6.0)))
    dac = Converter.from_range(int(rng.integers(6, 17)), -float(rng.uniform(0.2, 4.0)), float(rng.uniform(0.2, 4.0)))
    return adc, dac


def random_cases(count: int, seed: int = 1, designs_per_plant: int = 3, converters_per_design: int = 6):
    """``count`` Cases: random SOPDT plants (n = 1..8) and the paper's, random disks, weights,
    observers and converters, through ``supervisor.design.design``, ``observer_gain``,
    ``quantise`` and ``contract.gainset.parse`` (designs the pipeline refuses are drawn again)."""
    import numpy as np

    from contract import gainset
    from contract.errors import ContractError
    from supervisor.design import design
    from supervisor.errors import SupervisorError
    from supervisor.observer import observer_gain
    from supervisor.quantise import quantise

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        model = _random_plant(rng)
        for _ in range(designs_per_plant):
            r = float(rng.uniform(0.15, 1.0))
            alpha = float(rng.uniform(-0.2, 1.0 - r)) if r < 1.0 else 0.0
            try:
                d = design(model, q=float(rng.uniform(0.1, 10.0)), h=float(rng.uniform(0.1, 10.0)), r=r, alpha=alpha)
                f = observer_gain(model.A, model.C, method=str(rng.choice(["deadbeat", "kalman"])))
            except SupervisorError:
                continue
            for _ in range(converters_per_design):
                adc, dac = _random_converters(rng)
                lo, hi, safe = _limits(rng, dac)
                try:
                    doc = quantise(model.A, model.B, model.C, d.K, f, adc=adc, dac=dac, u_min=lo, u_max=hi,
                                   u_safe=safe, node=int(rng.integers(1, 128)), version=len(out) + 1)
                    out.append(Case(gainset.parse(doc), model, adc, dac, d.K, f))
                except (SupervisorError, ContractError):
                    continue
                if len(out) == count:
                    return out
    return out


def _limits(rng, dac):
    import numpy as np
    lo, hi = sorted(rng.uniform(dac.lo, dac.hi, 2))
    return float(lo), float(hi), float(np.clip(0.0, lo, hi))


def switch_target(case, donor, rng, version: int, n_max: int = 8):
    """A gain set ``case``'s unit may switch to: ``donor``'s design (another plant, another disk)
    quantised by the pipeline for ``case``'s converters and node, with new output limits and
    ``version``; ``case``'s own design with new limits when the donor's does not quantise (or
    is above ``n_max``). ``rng`` is a numpy Generator."""
    from contract import gainset
    from contract.errors import ContractError
    from supervisor.errors import SupervisorError
    from supervisor.quantise import quantise

    for src in ((donor, case) if donor.gs.n <= n_max else (case,)):
        lo, hi, safe = _limits(rng, case.dac)
        try:
            doc = quantise(src.model.A, src.model.B, src.model.C, src.K, src.f, adc=case.adc, dac=case.dac,
                           u_min=lo, u_max=hi, u_safe=safe, node=case.gs.node, version=version)
            return gainset.parse(doc)
        except (SupervisorError, ContractError):
            continue
    return None


class Script:
    """A selftest.h command script and the replies ``local_unit.loop`` predicts for it, built together."""

    def __init__(self):
        self.lines: list[str] = []
        self.expect: list[str] = []
        self.slots = [None, None]
        self.s = None

    def _add(self, line: str, reply: str) -> None:
        self.lines.append(line)
        self.expect.append(reply)

    def gainset(self, slot: int, gs) -> None:
        self.slots[slot] = gs
        self._add(gainset_line(slot, gs), "ok")

    def init(self, slot: int) -> None:
        from local_unit import loop
        self.s = loop.LoopQ31()
        loop.init(self.s, self.slots[slot])
        self._add(f"I {slot} 1", "0")

    def switch(self, slot: int) -> None:
        from local_unit import loop
        loop.switch(self.s, self.slots[slot])
        self._add(f"W {slot}", "0")

    def setpoint(self, y0_q: int) -> None:
        from local_unit import loop
        loop.set_setpoint(self.s, y0_q)
        self._add(f"P {y0_q}", "ok")

    def steps(self, adcs) -> list[int]:
        from local_unit import loop
        dacs = [loop.step(self.s, a) for a in adcs]
        self._add("Y " + " ".join(map(str, adcs)), " ".join(map(str, dacs)))
        return dacs

    def coast(self) -> None:
        from local_unit import loop
        loop.coast(self.s)
        self._add("O", "ok")

    def hold(self, dac: int) -> None:
        from local_unit import loop
        loop.hold(self.s, dac)
        self._add(f"H {dac}", "ok")

    def state(self) -> None:
        s = self.s
        self._add("S", " ".join(map(str, [s.u_q, s.dac_prev, s.y0_q, *list(s.xhat)[:s.n]])))

    def text(self) -> str:
        return "\n".join(self.lines + ["X 0", ""])

    def mismatches(self, replies: list[str]) -> list[tuple]:
        """(line number, command, expected, found) for every reply that differs (and a missing tail)."""
        out = [(i, c[:60], e, r) for i, (c, e, r) in enumerate(zip(self.lines, self.expect, replies)) if e != r]
        if len(replies) != len(self.expect):
            out.append((len(replies), "(reply count)", len(self.expect), len(replies)))
        return out
