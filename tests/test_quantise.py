import numpy as np
import pytest

from contract import gainset
from supervisor.errors import QuantisationError
from supervisor.quantise import choose_shift, dequantised_K, quantise, to_q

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
