"""The loop's int64 proof (contract.bounds, checked by contract.gainset.parse): issue 9, defect 7.

The oracle is independent of the bounds: the primitives of ``local_unit.fixed`` the loop calls
are wrapped so that every value they are given, and every value they form before saturating
(``acc + a*b``, ``v + 2^(s-1)``, ``v << k``), is checked against int64 as C would compute it.
Every intermediate of the loop is an argument of one of them.
"""
import dataclasses
import json
import random
import re

import pytest

from contract import bounds, gainset
from contract.errors import GainSetError
from contract.reasons import Reason
from local_unit import fixed, loop
from loophelpers import paper_doc, paper_gainset

INT64 = (-(1 << 63), (1 << 63) - 1)
INT32 = (-(1 << 31), (1 << 31) - 1)


class Overflow(AssertionError):
    pass


def _in(v, lo_hi, what):
    if not lo_hi[0] <= v <= lo_hi[1]:
        raise Overflow(f"{what}: {v} (2^{v.bit_length()})")


def _instrument(monkeypatch):
    """Wrap the loop's primitives: raise Overflow on any value C could not hold."""
    def mac(acc, a, b):
        _in(acc, INT64, "mac acc")
        _in(a, INT32, "mac operand")
        _in(b, INT32, "mac operand")
        _in(acc + a * b, INT64, "acc + a*b")
        return fixed.mac(acc, a, b)

    def rshift_round(v, s):
        _in(v, INT64, "shifted value")
        _in(v + (1 << (s - 1)) if s > 0 else v << -s, INT64, f"rshift_round by {s}")
        return fixed.rshift_round(v, s)

    def align(v, a, b):
        return rshift_round(v, a - b)

    def sat32(v):
        _in(v, INT64, "sat32 argument")
        return fixed.sat32(v)

    def clamp(v, lo, hi):
        for x in (v, lo, hi):
            _in(x, INT64, "clamp argument")
        return fixed.clamp(v, lo, hi)

    for name, f in (("mac", mac), ("rshift_round", rshift_round), ("align", align), ("sat32", sat32),
                    ("clamp", clamp)):
        monkeypatch.setattr(loop, name, f)


def _coeffs(rng, count):
    return [max(INT32[0], min(INT32[1], rng.choice((-1, 1)) * rng.randrange(1 << rng.randrange(32))))
            for _ in range(count)]


def _random_doc(rng) -> dict:
    n = rng.choice((1, 2, 3, 4, 8))
    adc_bits, dac_bits = rng.randrange(2, 17), rng.randrange(2, 17)
    sX, sU = rng.randrange(0, min(24, 29 - adc_bits) + 1), rng.randrange(0, min(24, 29 - dac_bits) + 1)
    dac_max = (1 << dac_bits) - 1
    u_min = rng.randrange(dac_max)
    u_max = rng.randrange(u_min + 1, dac_max + 1)
    block = lambda q: {"q": q, "shift": rng.randrange(31)}     # noqa: E731
    doc = {"schema": gainset.SCHEMA, "node": 1, "version": 1, "n": n,
           "A": block([_coeffs(rng, n) for _ in range(n)]), "B": block(_coeffs(rng, n)),
           "C": block(_coeffs(rng, n)), "F": block(_coeffs(rng, n)), "K": block(_coeffs(rng, n + 1)),
           "q_format": {"x": sX, "u": sU},
           "io": {"adc": {"bits": adc_bits, "lsb": 0.001, "zero": rng.randrange(1 << adc_bits)},
                  "dac": {"bits": dac_bits, "lsb": 0.001, "zero": rng.randrange(dac_max + 1)},
                  "u_min_counts": u_min, "u_max_counts": u_max, "u_safe_counts": rng.randrange(u_min, u_max + 1)}}
    doc["K"]["shift"] = max(doc["K"]["shift"], sU - sX)
    return gainset.seal(doc)


def _extreme(rng):
    return rng.choice((INT32[0], INT32[1], rng.randrange(*INT32)))


def _exercise(gs, rng, samples=4):
    """Run every verb of the loop from extreme int32 states over random in-range counts."""
    s = loop.LoopQ31()
    loop.init(s, gs)
    adc = lambda: rng.randrange(1 << gs.adc_bits)             # noqa: E731
    for _ in range(samples):
        for i in range(gs.n):
            s.xhat[i] = _extreme(rng)
        s.y0_q = _extreme(rng)
        loop.hold(s, rng.choice((gs.u_min, gs.u_max, rng.randrange(1 << 16))))
        loop.step(s, adc())
        loop.coast(s)
        loop.switch(s, dataclasses.replace(gs, version=gs.version + 1))
        loop.resume(s, adc(), rng.randrange(1 << gs.dac_bits))
        loop.step(s, adc())
        loop.load_setpoint(s, rng.randrange(*INT32))


def test_random_gain_sets_that_parse_never_leave_int64_in_any_verb_of_the_loop(monkeypatch):
    _instrument(monkeypatch)
    rng = random.Random(9)
    accepted = refused = 0
    for _ in range(400):
        try:
            gs = gainset.parse(_random_doc(rng))
        except GainSetError as exc:
            assert exc.reason is Reason.OVERFLOW
            refused += 1
            continue
        accepted += 1
        _exercise(gs, rng)
    assert accepted >= 100 and refused >= 20, (accepted, refused)      # both sides were exercised


def test_the_instrument_catches_what_the_bound_refuses(monkeypatch):
    """Run a refused set anyway (built past parse): the instrumented loop does overflow."""
    _instrument(monkeypatch)
    rng = random.Random(3)
    caught = 0
    for _ in range(400):
        doc = _random_doc(rng)
        try:
            gainset.parse(doc)
            continue
        except GainSetError as exc:
            if not re.search(r"B\[\d\]\*u <<", str(exc)):
                continue
        gs = dataclasses.replace(paper_gainset(), **_fields(doc))
        try:
            for _ in range(20):
                _exercise(gs, rng, samples=1)
        except Overflow:
            caught += 1
    assert caught >= 10


def _fields(doc) -> dict:
    io = doc["io"]
    f = {k: [v for row in doc[k]["q"] for v in row] if k == "A" else list(doc[k]["q"]) for k in "ABCFK"}
    return dict(n=doc["n"], **{k: tuple(v) for k, v in f.items()},
                **{f"s{k}": doc[k]["shift"] for k in "ABCFK"}, sX=doc["q_format"]["x"], sU=doc["q_format"]["u"],
                adc_bits=io["adc"]["bits"], adc_zero=io["adc"]["zero"], dac_bits=io["dac"]["bits"],
                dac_zero=io["dac"]["zero"], u_min=io["u_min_counts"], u_max=io["u_max_counts"],
                u_safe=io["u_safe_counts"])


def _crafted(mutate) -> dict:
    doc = json.loads(json.dumps(paper_doc("r1")))
    mutate(doc)
    return gainset.seal(doc)


@pytest.mark.parametrize("mutate, term", [
    (lambda d: d["B"].update(shift=0, q=[1 << 30, 0, 0]), r"B\[0\]\*u << \(sA\+sX-sB\) can reach 2\^85\.0, beyond int64"),
    (lambda d: d["A"]["q"].__setitem__(1, [-(1 << 31), -(1 << 31), 1 << 28]),
     r"A\[1\]\*xhat can reach 2\^63\.1, beyond int64"),        # (2^32 + 2^28) 2^31
    (lambda d: d["C"].update(q=[INT32[1]] * 3), r"C\*x0 can reach 2\^63\.6, beyond int64"),   # 3 (2^31 - 1) 2^31
    (lambda d: d["K"]["q"].__setitem__(3, -(1 << 31)), r"-K\[3\] can reach 2\^31\.0, beyond int32"),
    (lambda d: d["K"].update(q=[INT32[1]] * 4), r"du can reach 2\^64\.0, beyond int64"),
])
def test_a_crafted_set_beyond_the_bound_is_refused_naming_the_term(mutate, term):
    with pytest.raises(GainSetError, match=term) as exc:
        gainset.parse(_crafted(mutate))
    assert exc.value.reason is Reason.OVERFLOW


def test_the_papers_designs_and_the_sopdt_defaults_pass_the_bound(paper_unconstrained, paper_disk):
    from supervisor.pipeline import build
    from supervisor.spec import DesignSpec, ModelSpec
    sopdt = build(DesignSpec(model=ModelSpec(kind="sopdt"), version=3))
    for doc in (paper_doc("r1"), paper_doc("r02"), paper_unconstrained.doc, paper_disk.doc, sopdt.doc):
        assert gainset.parse(doc).version >= 1


@pytest.mark.parametrize("shifts", [{}, dict(sB=30, sA=0, sX=0), dict(sK=0, sX=0, sU=8)])
def test_every_term_is_named_in_the_derivation(shifts):
    f = _fields(paper_doc("r1")) | shifts
    kw = {k: f[k] for k in ("n", "A", "sA", "B", "sB", "C", "sC", "F", "sF", "K", "sK", "sX", "sU",
                            "adc_bits", "adc_zero", "dac_bits", "dac_zero")}
    names = {re.sub(r"\[\d+\]", "[i]", t.name) for t in bounds.loop_terms(**kw)}
    assert len(names) > 20 and not [n for n in names if n not in bounds.__doc__]


def test_the_bound_of_a_sum_is_the_sum_of_its_products_bounds():
    # one row, worked by hand: |A| = 3 and 5, xhat any int32: 8 * 2^31 = 2^34
    kw = dict(n=2, A=(3, -5, 0, 0), sA=0, B=(0, 0), sB=0, C=(1, 1), sC=0, F=(0, 0), sF=0, K=(1, 0, 0), sK=0,
              sX=0, sU=0, adc_bits=12, adc_zero=2048, dac_bits=12, dac_zero=2048)
    terms = {t.name: t.bound for t in bounds.loop_terms(**kw)}
    assert terms["A[0]*xhat"] == 1 << 34 and terms["C*x0"] == 1 << 32 and terms["du"] == 1 << 31
    assert terms["(adc - adc_zero) << sX"] == 2048 and bounds.first_overflow(**kw) is None
