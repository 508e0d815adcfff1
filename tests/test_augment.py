import numpy as np
import pytest

from supervisor.augment import augment, check_solvable, controllable
from supervisor.errors import SolvabilityError
from supervisor.models import paper_model, sopdt_model


def test_augment_has_the_block_structure_of_2_2():
    m = paper_model()
    Abar, Bbar = augment(m.A, m.B, m.C)
    assert Abar.shape == (4, 4) and Bbar.shape == (4, 1)
    assert Abar[0, 0] == 1.0
    np.testing.assert_array_equal(Abar[0, 1:], (m.C @ m.A)[0])
    np.testing.assert_array_equal(Abar[1:, 0], 0.0)
    np.testing.assert_array_equal(Abar[1:, 1:], m.A)
    assert Bbar[0, 0] == pytest.approx((m.C @ m.B).item())
    np.testing.assert_array_equal(Bbar[1:], m.B)


def test_augmented_model_propagates_output_error_and_state_increments():
    m = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    Abar, Bbar = augment(m.A, m.B, m.C)
    rng = np.random.default_rng(0)
    u = rng.normal(size=12)
    y0 = 0.7
    x_prev, x = np.zeros(3), m.B[:, 0] * u[0]
    for l in range(1, 11):
        x_next = m.A @ x + m.B[:, 0] * u[l]
        xbar = np.concatenate([[(m.C @ x).item() - y0], x - x_prev])
        xbar_next = np.concatenate([[(m.C @ x_next).item() - y0], x_next - x])
        np.testing.assert_allclose(Abar @ xbar + Bbar[:, 0] * (u[l] - u[l - 1]), xbar_next, atol=1e-12)
        x_prev, x = x, x_next


def test_paper_and_zoh_models_are_solvable():
    for m in (paper_model(), sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0), sopdt_model(1.0, 2.4, 1.5, 0.0, 1.0)):
        check_solvable(m.A, m.B, m.C)
        Abar, Bbar = augment(m.A, m.B, m.C)
        assert controllable(Abar, Bbar)


def test_uncontrollable_model_is_rejected():
    A = np.diag([0.5, 0.5])
    with pytest.raises(SolvabilityError, match=r"\(A, B\) not controllable"):
        check_solvable(A, [1.0, 1.0], [1.0, 0.0])


def test_pole_at_one_is_rejected():
    A = np.diag([1.0, 0.5])
    with pytest.raises(SolvabilityError, match=r"rank\(A - I\) < n \(a pole at z = 1\)"):
        check_solvable(A, [1.0, 1.0], [1.0, 1.0])


def test_zero_dc_gain_is_rejected():
    A = np.diag([0.5, 0.2])            # C (I - A)^-1 B = 1/0.5 - 1.6/0.8 = 0
    with pytest.raises(SolvabilityError, match=r"C \(A - I\)\^-1 B = 0 \(zero DC gain"):
        check_solvable(A, [1.0, 1.0], [1.0, -1.6])


def test_uncontrollable_plant_or_zero_dc_gain_make_the_augmented_pair_uncontrollable():
    for A, B, C in [(np.diag([0.5, 0.5]), [1.0, 1.0], [1.0, 0.0]),
                    (np.diag([0.5, 0.2]), [1.0, 1.0], [1.0, -1.6])]:
        Abar, Bbar = augment(A, B, C)
        assert not controllable(Abar, Bbar)


@pytest.mark.parametrize("gain", [1e5, 1e-9, -1e12, 1e-15])
def test_solvability_verdict_does_not_depend_on_the_plant_gain(gain):
    m = sopdt_model(gain, 0.3, 1.5, 1.2, 1.0)       # the same plant as gain 1, in other units
    check_solvable(m.A, m.B, m.C)
    assert controllable(m.A, m.B)


def test_controllability_survives_any_diagonal_change_of_state_units():
    rng = np.random.default_rng(7)
    good = sopdt_model(1.0, 2.4, 1.5, 1.2, 1.0)     # controllable, 5 states (two lags, three delays)
    bad_A = np.array([[0.6, 0.1], [0.1, 0.6]])      # modes 0.7 along [1, 1] and 0.5 along [1, -1]
    bad_B = np.array([1.0, -1.0])                   # excites the mode at 0.5 only: 0.7 is never reached
    for _ in range(20):
        T = 10.0 ** rng.uniform(-8, 8, size=5)
        c = 10.0 ** rng.uniform(-8, 8)
        assert controllable(good.A * T[None, :] / T[:, None], c * good.B[:, 0] / T)
        T2 = T[:2]
        assert not controllable(bad_A * T2[None, :] / T2[:, None], c * bad_B / T2)


def test_a_plant_whose_units_hide_a_pole_at_one_is_still_refused_for_that_pole():
    m = sopdt_model(1.0, 0.3, 1e300, 1.2, 1.0)      # T1 = 1e300 s: x1 never decays, a pole at z = 1
    with pytest.raises(SolvabilityError, match=r"rank\(A - I\) < n \(a pole at z = 1\)"):
        check_solvable(m.A, m.B, m.C)


def test_entries_near_the_float_limit_are_judged_unscaled_without_overflow():
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(SolvabilityError, match="not controllable"):    # 0.5 is lost beside 1e308, as before
            check_solvable(np.diag([1e308, 0.5]), [1.0, 1.0], [1.0, 1.0])
