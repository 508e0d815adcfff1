import math
import warnings

import numpy as np
import pytest
import scipy.linalg

from supervisor.augment import augment
from supervisor.errors import DesignError, DiskError, ModelError
from supervisor.models import paper_model, sopdt_model
from supervisor.riccati import check_disk, disk_transform, riccati_iterate, riccati_schur

PAPER_K = [0.58540, 0.0, 0.58540, 0.31732]     # the digest's K for r = 1, alpha = 0, q = h = 1


def paper_problem(r=1.0, alpha=0.0):
    m = paper_model()
    Abar, Bbar = augment(m.A, m.B, m.C)
    At, Bt = disk_transform(Abar, Bbar, r, alpha)
    return Abar, Bbar, At, Bt, np.diag([1.0, 0, 0, 0])


@pytest.mark.parametrize("r, alpha", [(1.0, 0.0), (0.2, 0.8), (0.5, -0.5), (0.3, 0.7)])
def test_check_disk_accepts_disks_inside_the_unit_circle(r, alpha):
    check_disk(r, alpha)


@pytest.mark.parametrize("r, alpha, match", [
    (0.0, 0.0, "r: expected a radius r > 0, found 0"),
    (-0.1, 0.0, "r: expected a radius r > 0"),
    (0.3, 0.8, r"expected \|alpha\| \+ r <= 1 \(inside the unit circle\), found 1.1"),
    (0.5, -0.6, r"expected \|alpha\| \+ r <= 1"),
    (1.5, 0.0, r"expected \|alpha\| \+ r <= 1"),
    (math.nan, 0.0, "r: expected a finite real number"),
    (0.2, math.inf, "alpha: expected a finite real number"),
])
def test_check_disk_rejects_bad_disks(r, alpha, match):
    with pytest.raises(DiskError, match=match):
        check_disk(r, alpha)


def test_disk_transform_maps_eigenvalues_by_2_6():
    Abar, Bbar, At, Bt, _ = paper_problem(0.2, 0.8)
    np.testing.assert_allclose(np.sort_complex(0.8 + 0.2 * np.linalg.eigvals(At)),
                               np.sort_complex(np.linalg.eigvals(Abar)), atol=1e-12)
    np.testing.assert_allclose(Bt * 0.2, Bbar)


def test_iterate_and_schur_agree_with_the_paper_for_the_unconstrained_design():
    _, _, At, Bt, Q = paper_problem()
    K_it, P_it, iterations = riccati_iterate(At, Bt, Q, 1.0)
    K_s, P_s = riccati_schur(At, Bt, Q, 1.0)
    np.testing.assert_allclose(K_it, PAPER_K, atol=5e-6)
    np.testing.assert_allclose(K_s, PAPER_K, atol=5e-6)
    np.testing.assert_allclose(P_it, P_s, atol=1e-8)
    assert 1 < iterations < 10000


def test_iterate_solution_satisfies_the_riccati_equation_2_10():
    _, _, At, Bt, Q = paper_problem()
    K, P, _ = riccati_iterate(At, Bt, Q, 1.0)
    Acl = At - Bt @ K[None, :]
    np.testing.assert_allclose(Q + np.outer(K, K) + Acl.T @ P @ Acl, P, atol=1e-9)


def test_schur_gain_matches_independent_dare_on_zoh_model():
    m = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    Abar, Bbar = augment(m.A, m.B, m.C)
    At, Bt = disk_transform(Abar, Bbar, 0.4, 0.5)
    Q = np.diag([2.0, 0, 0, 0])
    P = scipy.linalg.solve_discrete_are(At, Bt, Q, np.array([[0.5]]))
    K_ref = np.linalg.solve(0.5 + Bt.T @ P @ Bt, Bt.T @ P @ At)[0]
    K, _ = riccati_schur(At, Bt, Q, 0.5)
    np.testing.assert_allclose(K, K_ref, atol=1e-10)


def test_iterate_converges_in_the_trap_to_a_gain_with_a_pole_at_zero():
    Abar, Bbar, At, Bt, Q = paper_problem(0.2, 0.8)
    K, _, _ = riccati_iterate(At, Bt, Q, 1.0)
    poles = np.linalg.eigvals(Abar - Bbar @ K[None, :])
    assert np.min(np.abs(poles)) < 1e-9                   # the mode at z = 0 is left alone
    assert np.max(np.abs(poles - 0.8)) > 0.2              # ... and it is outside the disk
    K_s, _ = riccati_schur(At, Bt, Q, 1.0)
    assert np.all(np.abs(np.linalg.eigvals(Abar - Bbar @ K_s[None, :]) - 0.8) < 0.2)


def test_iterate_raises_when_it_does_not_converge():
    _, _, At, Bt, Q = paper_problem()
    with pytest.raises(DesignError, match="expected convergence within 3 iterations"):
        riccati_iterate(At, Bt, Q, 1.0, max_iter=3)


def test_schur_raises_design_error_without_a_stabilising_solution():
    At = np.diag([1.0, 0.5])             # a mode on the unit circle, not controllable
    Bt = np.array([[0.0], [1.0]])
    with pytest.raises(DesignError, match="riccati schur: expected a stabilising solution"):
        riccati_schur(At, Bt, np.diag([0.0, 1.0]), 1.0)


def test_schur_accepts_a_small_disk_whose_p_is_huge_and_matches_an_independent_dare():
    m = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    Abar, Bbar = augment(m.A, m.B, m.C)
    At, Bt = (Abar + 0.8 * np.eye(4)) / 0.05, Bbar / 0.05          # (2.6) for |z + 0.8| < 0.05, built here
    Q = np.diag([1.0, 0, 0, 0])
    K, P = riccati_schur(At, Bt, Q, 1.0)
    assert np.max(np.abs(P)) > 1e10                                 # the scale that the old residual test refused
    P_ref = scipy.linalg.solve_discrete_are(At, Bt, Q, np.array([[1.0]]))
    K_ref = np.linalg.solve(1.0 + Bt.T @ P_ref @ Bt, Bt.T @ P_ref @ At)[0]
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(Abar - Bbar @ K[None, :]) + 0.8)) < 0.05


@pytest.mark.parametrize("max_iter, match", [(0, "max_iter: expected an integer >= 1, found 0"),
                                             (-3, "max_iter: expected an integer >= 1, found -3"),
                                             (2.5, "max_iter: expected an integer >= 1, found 2.5")])
def test_iterate_refuses_an_iteration_cap_below_one(max_iter, match):
    _, _, At, Bt, Q = paper_problem()
    with pytest.raises(ModelError, match=match):
        riccati_iterate(At, Bt, Q, 1.0, max_iter=max_iter)


@pytest.mark.parametrize("tol", [0.0, -1e-9, math.nan, math.inf])
def test_iterate_refuses_a_tolerance_that_is_not_a_positive_number(tol):
    _, _, At, Bt, Q = paper_problem()
    with pytest.raises(ModelError, match="tol: expected a finite number > 0"):
        riccati_iterate(At, Bt, Q, 1.0, tol=tol)


def test_schur_turns_a_failed_qz_iteration_into_a_design_error_without_warnings():
    m = sopdt_model(1e-300, 0.3, 1.5, 1.2, 1.0)       # B of 1e-300: scipy's QZ iteration fails
    Abar, Bbar = augment(m.A, m.B, m.C)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DesignError, match="riccati schur: expected a stabilising solution, found none"):
            riccati_schur(Abar, Bbar, np.diag([1.0, 0, 0, 0]), 1.0)
