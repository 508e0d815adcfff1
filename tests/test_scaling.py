import math

import pytest

from contract.errors import ContractError
from contract.scaling import Converter, round_half_away, setpoint_q, setpoint_value


def test_round_half_away_matches_c_lround():
    assert [round_half_away(v) for v in (0.5, 1.5, -0.5, -1.5, 2.49)] == [1, 2, -1, -2, 2]


def test_converter_round_trips_counts_and_clamps_the_range():
    adc = Converter.from_range(12, -2.0, 4.0)
    assert adc.to_counts(0.0) == adc.zero
    for c in (0, 17, adc.zero, 4095):
        assert adc.to_counts(adc.to_value(c)) == c
    assert adc.to_counts(1e9) == 4095 and adc.to_counts(-1e9) == 0
    assert adc.to_counts(math.nan) == adc.zero


def test_converter_rejects_a_range_without_zero():
    with pytest.raises(ContractError, match="lo <= 0 < hi"):
        Converter.from_range(12, 1.0, 5.0)
    with pytest.raises(ContractError, match="bits"):
        Converter(bits=40, lsb=1.0, zero=0)


def test_setpoint_q_is_in_adc_counts_times_two_to_the_shift():
    assert setpoint_q(1.0, 0.25, 4) == 64
    with pytest.raises(ContractError, match="finite"):
        setpoint_q(math.inf, 0.25, 4)


def test_setpoint_value_is_the_inverse_of_setpoint_q():
    assert setpoint_value(64, 0.25, 4) == 1.0                    # 64 / 2**4 counts * 0.25 per count
    assert setpoint_value(setpoint_q(-0.75, 0.25), 0.25) == -0.75


def test_to_counts_clamps_a_finite_value_whose_count_overflows_a_float():
    c = Converter.from_range(12, -10.0, 10.0)
    tiny = Converter(bits=12, lsb=1e-300, zero=7)
    assert c.to_counts(1.7e308) == c.max_count
    assert c.to_counts(-1.7e308) == 0
    assert tiny.to_counts(1e10) == tiny.max_count
    assert tiny.to_counts(-1e10) == 0


def test_setpoint_q_refuses_a_finite_value_too_large_to_convert():
    with pytest.raises(ContractError, match="set-point: expected a value within the ADC range, found 1e\\+300"):
        setpoint_q(1e300, 1e-9)
