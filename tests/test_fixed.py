from local_unit.fixed import INT32_MAX, INT32_MIN, INT64_MAX, INT64_MIN, align, clamp, mac, rshift_round, sat32, sat64


def test_sat32_clamps_instead_of_wrapping():
    assert sat32(INT32_MAX + 1) == INT32_MAX
    assert sat32(INT32_MIN - 5) == INT32_MIN
    assert sat32(-7) == -7


def test_sat64_clamps_instead_of_wrapping():
    assert sat64(INT64_MAX + 1) == INT64_MAX == 2**63 - 1
    assert sat64(INT64_MIN - 1) == INT64_MIN == -(2**63)
    assert sat64(12345) == 12345


def test_mac_saturates_the_int64_accumulator():
    acc = 0
    for _ in range(4):
        acc = mac(acc, INT32_MIN, INT32_MIN)     # +2**62 each time
    assert acc == INT64_MAX
    assert mac(INT64_MIN, -1, 1) == INT64_MIN


def test_rshift_round_rounds_half_up_like_the_c_idiom():
    assert rshift_round(3, 1) == 2       # 1.5 -> 2
    assert rshift_round(-3, 1) == -1     # -1.5 -> -1 (half up)
    assert rshift_round(5, 2) == 1       # 1.25 -> 1
    assert rshift_round(7, 2) == 2       # 1.75 -> 2
    assert rshift_round(-7, 2) == -2


def test_rshift_round_with_negative_shift_is_a_saturating_left_shift():
    assert rshift_round(3, -4) == 48
    assert rshift_round(1 << 62, -4) == INT64_MAX
    assert rshift_round(-(1 << 62), -70) == INT64_MIN


def test_align_moves_between_q_formats():
    assert align(3 << 8, 8, 16) == 3 << 16
    assert align((3 << 16) + (1 << 15), 16, 8) == (3 << 8) + (1 << 7)
    assert clamp(5, 0, 3) == 3 and clamp(-1, 0, 3) == 0
