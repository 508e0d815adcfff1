import math

import numpy as np
import pytest

from contract import gainset
from supervisor.errors import QuantisationError
from supervisor.quantise import choose_shift, dequantised_K, precision_problems, quantise, to_q

from conftest import PAPER_A, PAPER_B, PAPER_C, PAPER_F

K = np.array([0.58540, 0.0, 0.58540, 0.31732])


def test_choose_shift_keeps_every_row_sum_inside_int32():
    rows = np.array([[0.3, -1.7, 0.2], [5.0, 0.0, 0.0]])
    s = choose_shift(rows)
    q = np.abs(np.array(to_q(rows, s)))
    assert q.sum(axis=1).max() < 2 ** 31
    assert np.abs(np.array(to_q(rows, s + 1))).sum(axis=1).max() >= 2 ** 31 or s == 28


def test_choose_shift_refuses_a_coefficient_beyond_int32():
    with pytest.raises(QuantisationError, match="cannot be held in int32"):
        choose_shift(np.array([[3e9]]))


def test_dequantised_gains_are_within_one_lsb_of_the_design(converters):
    adc, dac = converters
    gs = gainset.parse(quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, u_min=-2, u_max=2, version=1))
    lsb = adc.lsb / dac.lsb / (1 << gs.sK)
    assert np.max(np.abs(dequantised_K(gs) - K)) <= lsb * dac.lsb / adc.lsb


def test_quantise_refuses_bad_limits(converters):
    adc, dac = converters
    with pytest.raises(QuantisationError, match="u_min < u_max"):
        quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, u_min=1, u_max=-1)
    with pytest.raises(QuantisationError, match="safe output"):
        quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, u_min=0, u_max=1, u_safe=-1.5)


def test_design_record_and_signature_travel_in_the_document(converters):
    adc, dac = converters
    key = bytes(range(32))
    doc = quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, u_min=-2, u_max=2, version=7,
                   design={"r": 1.0}, key=key)
    assert doc["design"] == {"r": 1.0} and doc["signature"].startswith("hmac-sha256:")
    assert gainset.parse(doc, key=key).version == 7


@pytest.mark.parametrize("limits, match", [
    ({"u_safe": 9.0}, r"u_safe: expected a finite value inside the DAC span \[-2.00049, 1.99951\], found 9.0"),
    ({"u_safe": math.nan}, "u_safe: expected a finite value inside the DAC span .*, found nan"),
    ({"u_min": -5.0, "u_max": 5.0}, "u_min: expected a finite value inside the DAC span .*, found -5.0"),
    ({"u_min": -1.0, "u_max": 2.01}, "u_max: expected a finite value inside the DAC span .*, found 2.01"),
    ({"u_min": -math.inf, "u_max": 1.0}, "u_min: expected a finite value inside the DAC span .*, found -inf"),
])
def test_quantise_refuses_limits_outside_the_dac_span_instead_of_clamping_them(converters, limits, match):
    adc, dac = converters                  # the -2..2 V DAC of 12 bits spans -2048 * 4/4095 .. 2047 * 4/4095
    kwargs = {"u_min": -1.0, "u_max": 1.0, "u_safe": 0.0, **limits}
    with pytest.raises(QuantisationError, match=match):
        quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, **kwargs)


def test_quantise_accepts_the_nominal_span_one_count_beyond_the_top_count(converters):
    adc, dac = converters
    doc = quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, u_min=-2.0, u_max=2.0, version=1)
    assert (doc["io"]["u_min_counts"], doc["io"]["u_max_counts"]) == (0, dac.max_count)


def test_precision_problems_name_a_gain_set_too_small_for_the_largest_shift(converters):
    adc, dac = converters
    tiny = K * 1e-8                                      # like --q 1e-12 --h 1e12: K * 2**28 is a few counts
    gs = gainset.parse(quantise(PAPER_A, PAPER_B, PAPER_C, tiny, PAPER_F, adc=adc, dac=dac, u_min=-2, u_max=2,
                                version=1))
    assert gs.sK == 28
    stored = np.array(gs.K) / 2 ** 28 * dac.lsb / adc.lsb
    err = np.max(np.abs(stored - tiny)) / np.max(np.abs(tiny))
    assert err > 0.01
    problems = precision_problems(gs, PAPER_A, PAPER_B, PAPER_C, tiny, PAPER_F)
    assert len(problems) == 1 and problems[0].startswith(f"K is held to {err:.1%} only (more than 1%: at Q28")


def test_precision_problems_are_empty_for_the_paper_design(converters):
    adc, dac = converters
    gs = gainset.parse(quantise(PAPER_A, PAPER_B, PAPER_C, K, PAPER_F, adc=adc, dac=dac, u_min=-2, u_max=2,
                                version=1))
    assert precision_problems(gs, PAPER_A, PAPER_B, PAPER_C, K, PAPER_F) == []
    assert precision_problems(gs, PAPER_A, PAPER_B, PAPER_C, K * 1.05, PAPER_F)[0].startswith("K is held to 4.8%")
