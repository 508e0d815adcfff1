"""Bus-load arithmetic against figures computed by hand from the CAN 2.0A frame layout."""
import pytest

from supervisor.busload import (BusLoadError, bits_per_sample, bus_load, check, frame_bits,
                                max_loop_samples_per_s)


def test_frame_bits_match_the_worst_case_of_davis_et_al():
    # 34 + 8n stuffable bits, floor((33 + 8n) / 4) stuff bits, 13 fixed tail bits (CRC del, ACK 2, EOF 7, IFS 3)
    assert frame_bits(0) == 34 + 8 + 13 == 55
    assert frame_bits(1) == 42 + 10 + 13 == 65
    assert frame_bits(2) == 50 + 12 + 13 == 75
    assert frame_bits(8) == 98 + 24 + 13 == 135


def test_one_loop_at_one_second_on_500k():
    # SYNC 75 + ADC 135 + DAC 135 + one heartbeat 65 per 1 s sample = 410 bits; 410 / 500000 = 0.082 %
    load = bus_load(1, 1.0, 500_000)
    assert load.bits_per_sample == pytest.approx(410.0)
    assert load.load_pct == pytest.approx(0.082)
    assert check(load) is None


def test_sixteen_loops_at_10ms_on_500k_warn():
    # 75 + 16 * (270 + 65 * 0.01) = 4405.4 bits per 0.01 s sample = 5000 bit times: 88.108 %
    load = bus_load(16, 0.01, 500_000)
    assert load.bits_per_sample == pytest.approx(4405.4)
    assert load.load_pct == pytest.approx(88.108)
    assert "above 70 %" in check(load)


def test_four_loops_at_1ms_on_1m_are_refused():
    # 75 + 4 * (270 + 0.065) = 1155.26 bits per 1000 bit times: 115.526 %
    load = bus_load(4, 0.001, 1_000_000)
    assert load.load_pct == pytest.approx(115.526)
    with pytest.raises(BusLoadError, match=r"bus load 115.5 % .*expected at most 100 %"):
        check(load)


def test_heartbeat_share_follows_its_period():
    assert bits_per_sample(2, 0.5, heartbeat_s=0.5) - bits_per_sample(2, 0.5, heartbeat_s=1.0) == pytest.approx(65.0)


def test_physical_limit_per_bitrate():
    # one loop per SYNC: 75 + 270 = 345 bits per loop-sample; 500000 / 345 = 1449.3
    assert max_loop_samples_per_s(500_000) == pytest.approx(500_000 / 345)
    # many loops share the SYNC: 16 loops cost 75 + 16 * 270 = 4395 bits for 16 loop-samples
    assert max_loop_samples_per_s(125_000, loops=16) == pytest.approx(125_000 * 16 / 4395)


@pytest.mark.parametrize("args, match", [
    ((0, 1.0), r"loops: expected an integer 1\.\.127, found 0"),
    ((1, -1.0), r"period: expected a finite number > 0, found -1\.0"),
    ((1, float("nan")), r"period: expected a finite number > 0, found nan"),
    ((1, 1.0, 2_000_000), r"bitrate: expected an integer 10000\.\.1000000 bit/s .*found 2000000"),
])
def test_nonsense_configurations_are_refused(args, match):
    with pytest.raises(BusLoadError, match=match):
        bus_load(*args)


def test_bus_load_json_keys():
    assert set(bus_load(1, 1.0).as_dict()) >= {"bitrate", "bits_per_sample", "load_pct"}
