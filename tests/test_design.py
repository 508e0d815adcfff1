import math

import numpy as np
import pytest
import scipy.linalg

from supervisor.design import design
from supervisor.errors import DesignError, DiskError, ModelError, SolvabilityError
from supervisor.models import Model, paper_model, sopdt_model

PAPER_K = [0.58540, 0.0, 0.58540, 0.31732]     # the digest's K for r = 1, alpha = 0, q = h = 1

MODELS = {
    "paper": paper_model(),
    "sopdt_zoh": sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0),
    "fopdt": sopdt_model(2.0, 1.7, 3.0, 0.0, 1.0),
}


def disks():
    out = []
    for r in (0.2, 0.4, 0.6, 0.9):
        edge = 1.0 - r
        alphas = {-edge, -edge / 2, 0.0, edge / 2, edge}
        if 2 * r <= 1:
            alphas.add(r)          # the rim of the disk passes through z = 0, where the unseen modes sit
        out += [(r, a) for a in sorted(alphas)]
    return out


def independent_gain(model, q, h):
    """K from scipy's DARE on (2.2) built here from the block formula, without the package."""
    A, B, C = model.A, model.B, model.C
    n = model.n
    Abar = np.block([[np.ones((1, 1)), C @ A], [np.zeros((n, 1)), A]])
    Bbar = np.vstack([C @ B, B])
    Q = np.zeros((n + 1, n + 1))
    Q[0, 0] = q
    P = scipy.linalg.solve_discrete_are(Abar, Bbar, Q, np.array([[h]]))
    return np.linalg.solve(h + Bbar.T @ P @ Bbar, Bbar.T @ P @ Abar)[0], Abar, Bbar


@pytest.mark.parametrize("solver", ["schur", "iterate"])
def test_paper_unconstrained_gain_matches_digest(solver):
    d = design(paper_model(), q=1.0, h=1.0, r=1.0, alpha=0.0, solver=solver)
    np.testing.assert_allclose(d.K, PAPER_K, atol=5e-6)
    assert d.solver == solver and d.solver_requested == solver
    assert (d.iterations is None) == (solver == "schur")


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("solver", ["schur", "iterate"])
@pytest.mark.parametrize("q, h", [(1.0, 1.0), (3.0, 0.5)])
def test_unconstrained_gain_matches_independent_dare(name, solver, q, h):
    K_ref, _, _ = independent_gain(MODELS[name], q, h)
    d = design(MODELS[name], q=q, h=h, r=1.0, alpha=0.0, solver=solver)
    np.testing.assert_allclose(d.K, K_ref, atol=1e-6)


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("solver", ["schur", "iterate"])
def test_every_pole_is_in_the_disk_over_a_grid_of_disks(name, solver):
    model = MODELS[name]
    _, Abar, Bbar = independent_gain(model, 1.0, 1.0)
    for r, alpha in disks():
        d = design(model, r=r, alpha=alpha, solver=solver)
        poles = np.linalg.eigvals(Abar - Bbar @ d.K[None, :])
        assert np.all(np.abs(poles - alpha) < r), (r, alpha, poles, d.notes)
        np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(d.poles), atol=1e-9)
        assert d.in_disk.all() and d.disk_margin > 0
        assert d.notes and d.notes[-1].startswith(f"used {d.solver}")


def test_trap_iterate_falls_back_to_the_stabilising_solution_and_says_why():
    d = design(paper_model(), r=0.2, alpha=0.8, solver="iterate")
    assert np.all(np.abs(d.poles - 0.8) < 0.2)
    assert d.solver == "schur" and d.solver_requested == "iterate" and d.iterations is None
    assert "converged in" in d.notes[0] and "pole(s) 0 outside the disk |z-0.8|<0.2" in d.notes[0]
    assert "mode invisible to Q~" in d.notes[0]
    assert "stabilising (Schur)" in d.notes[0]
    np.testing.assert_array_equal(d.Q_tilde, np.diag([1.0, 0, 0, 0]))
    K_schur = design(paper_model(), r=0.2, alpha=0.8, solver="schur").K
    np.testing.assert_allclose(d.K, K_schur, atol=1e-9)


def test_disk_through_an_unseen_mode_uses_a_positive_definite_weight():
    d = design(paper_model(), r=0.4, alpha=0.4, solver="schur")   # z = 0 lies on the rim
    assert d.in_disk.all()
    assert np.min(np.linalg.eigvalsh(d.Q_tilde)) > 0
    assert "Q~ = Q +" in d.notes[-1]


def test_given_q_tilde_is_used():
    Qt = np.diag([1.0, 0.1, 0.1, 0.1])
    d = design(paper_model(), r=0.2, alpha=0.8, solver="iterate", Q_tilde=Qt)
    assert d.solver == "iterate" and d.iterations > 0 and d.in_disk.all()
    np.testing.assert_array_equal(d.Q_tilde, Qt)


def test_no_gain_meets_the_disk_raises_design_error(monkeypatch):
    import supervisor.design as design_module

    def no_solution(*args, **kwargs):
        raise DesignError("riccati schur: expected a stabilising solution, found none (forced)")
    monkeypatch.setattr(design_module, "riccati_schur", no_solution)
    with pytest.raises(DesignError, match=r"design: expected a gain with all poles in \|z-0.8\|<0.2, found none") as info:
        design(paper_model(), r=0.2, alpha=0.8, solver="iterate")
    assert "\n" not in str(info.value)


def test_iterate_that_does_not_converge_falls_back_and_says_so():
    d = design(paper_model(), r=1.0, alpha=0.0, solver="iterate", max_iter=2)
    assert d.solver == "schur"
    assert "expected convergence within 2 iterations" in d.notes[0]
    np.testing.assert_allclose(d.K, PAPER_K, atol=5e-6)


@pytest.mark.parametrize("kwargs, error, match", [
    ({"r": 0.0}, DiskError, "r: expected a radius r > 0"),
    ({"r": -0.2, "alpha": 0.5}, DiskError, "r: expected a radius r > 0"),
    ({"r": 0.5, "alpha": 0.6}, DiskError, r"expected \|alpha\| \+ r <= 1"),
    ({"r": 1.2, "alpha": 0.0}, DiskError, r"expected \|alpha\| \+ r <= 1"),
    ({"r": 0.3, "alpha": -0.8}, DiskError, r"expected \|alpha\| \+ r <= 1"),
    ({"q": math.nan}, ModelError, "q: expected a finite number > 0, found nan"),
    ({"h": 0.0}, ModelError, "h: expected a finite number > 0, found 0"),
    ({"h": math.inf}, ModelError, "h: expected a finite number > 0"),
    ({"solver": "newton"}, ModelError, "solver: expected one of"),
    ({"Q_tilde": np.eye(3)}, ModelError, r"Q_tilde: expected a finite \(4, 4\) matrix"),
    ({"Q_tilde": -np.eye(4)}, ModelError, "Q_tilde: expected Q >= 0"),
])
def test_bad_design_inputs_raise_their_error(kwargs, error, match):
    with pytest.raises(error, match=match):
        design(paper_model(), **kwargs)


@pytest.mark.parametrize("A, B, C, match", [
    (np.diag([0.5, 0.5]), [1.0, 1.0], [1.0, 0.0], r"\(A, B\) not controllable"),
    (np.diag([1.0, 0.5]), [1.0, 1.0], [1.0, 1.0], r"a pole at z = 1"),
    (np.diag([0.5, 0.2]), [1.0, 1.0], [1.0, -1.6], r"zero DC gain"),
])
def test_unsolvable_models_are_rejected_before_solving(A, B, C, match):
    with pytest.raises(SolvabilityError, match=match):
        design(Model(A=A, B=B, C=C, dt_s=1.0))


def test_design_rejects_something_that_is_not_a_model():
    with pytest.raises(ModelError, match="model: expected a supervisor.models.Model"):
        design({"A": [[0.5]]})


def test_as_dict_is_json_able():
    import json
    d = design(paper_model(), r=0.2, alpha=0.8)
    doc = json.loads(json.dumps(d.as_dict()))
    assert doc["K"] == pytest.approx(d.K.tolist()) and len(doc["poles"]) == 4


def test_small_disk_gain_matches_the_independent_tools_of_the_issue():
    # scipy and python-control's dlqr, run outside this package, give K ~ [37.98, -10.46, 5.497, 0.0492]
    d = design(sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0), r=0.05, alpha=-0.8)
    np.testing.assert_allclose(d.K, [37.98, -10.46, 5.497, 0.0492], rtol=2e-3)


@pytest.mark.parametrize("name", ["paper", "sopdt_zoh"])
@pytest.mark.parametrize("r", [0.05, 0.1])
@pytest.mark.parametrize("alpha", [-0.8, 0.0, 0.8, 0.95])
def test_small_disks_design_inside_the_disk_or_refuse_only_a_disk_outside_the_circle(name, r, alpha):
    model = MODELS[name]
    if abs(alpha) + r > 1:                          # the one true reason to refuse (figure 1)
        with pytest.raises(DiskError, match="inside the unit circle"):
            design(model, r=r, alpha=alpha)
        return
    d = design(model, r=r, alpha=alpha)
    _, Abar, Bbar = independent_gain(model, 1.0, 1.0)
    poles = np.linalg.eigvals(Abar - Bbar @ d.K[None, :])
    assert np.all(np.abs(poles - alpha) < r)


def test_a_disk_far_from_the_plant_is_refused_as_out_of_numerical_reach_with_the_transformed_radius(monkeypatch):
    import supervisor.design as design_module

    def no_solution(*args, **kwargs):
        raise DesignError("riccati schur: expected a stabilising solution, found none (forced)")
    monkeypatch.setattr(design_module, "riccati_schur", no_solution)
    m = MODELS["sopdt_zoh"]
    _, Abar, _ = independent_gain(m, 1.0, 1.0)
    rho = np.max(np.abs(np.linalg.eigvals((Abar + 0.854 * np.eye(4)) / 0.0338)))    # (2.6), computed here
    with pytest.raises(DesignError, match=f"out of numerical reach here: .* up to {rho:.3g} ") as info:
        design(m, r=0.0338, alpha=-0.854)
    assert "such a gain exists" in str(info.value) and "\n" not in str(info.value)
