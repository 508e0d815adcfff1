import math
import warnings

import numpy as np
import pytest

from supervisor.errors import ModelError
from supervisor.models import Model, check_model, dc_gain, is_paper_model, paper_model, sopdt_model


def continuous_response(u_seq, gain, delay_s, T1_s, T2_s, dt_s, h_s=1e-3):
    """y at the sampling instants of T1 T2 y'' + (T1 + T2) y' + y = K u(t - tau), u held (ZOH), by RK4."""
    if T2_s > 0:
        Ac = np.array([[0.0, 1.0], [-1.0 / (T1_s * T2_s), -(T1_s + T2_s) / (T1_s * T2_s)]])
        Bc = np.array([0.0, gain / (T1_s * T2_s)])
    else:
        Ac, Bc = np.array([[-1.0 / T1_s]]), np.array([gain / T1_s])
    sub = int(round(dt_s / h_s))
    x = np.zeros(Ac.shape[0])
    ys = []
    for k in range(len(u_seq)):
        ys.append(x[0])
        for j in range(sub):
            idx = math.floor((k * dt_s + (j + 0.5) * h_s - delay_s) / dt_s)   # fine steps never straddle a switch
            v = u_seq[idx] if idx >= 0 else 0.0

            def rhs(z):
                return Ac @ z + Bc * v
            k1 = rhs(x)
            k2 = rhs(x + 0.5 * h_s * k1)
            k3 = rhs(x + 0.5 * h_s * k2)
            k4 = rhs(x + h_s * k3)
            x = x + h_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ys)


def discrete_response(model, u_seq):
    x = np.zeros(model.n)
    ys = []
    for u in u_seq:
        ys.append((model.C @ x).item())
        x = model.A @ x + model.B[:, 0] * u
    return np.array(ys)


def test_paper_model_is_printed_3_2_and_not_the_zoh_model():
    m = paper_model()
    np.testing.assert_array_equal(m.A, [[0, 1, 0], [0, 0, 1], [0, 0, 0.632]])
    np.testing.assert_array_equal(m.B[:, 0], [0.968, 0.264, 0.235])
    np.testing.assert_array_equal(m.C[0], [1, 0, 0])
    assert m.dt_s == 1.0 and m.n == 3
    assert dc_gain(m) == pytest.approx(1.8706, abs=1e-4)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(m.A).real), [0, 0, 0.632], atol=1e-12)
    assert "NOT the ZOH" in m.note


def test_sopdt_of_3_1_has_poles_of_the_lags_and_the_delay_state_and_unit_dc_gain():
    m = sopdt_model(1.0, 0.3, 1.5, 1.2, 1.0)
    assert m.n == 3
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(m.A).real),
                               np.sort([math.exp(-1 / 1.5), math.exp(-1 / 1.2), 0.0]), atol=1e-12)
    assert dc_gain(m) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("gain, delay_s, T1_s, T2_s, dt_s", [
    (1.0, 0.3, 1.5, 1.2, 1.0),
    (1.0, 2.4, 1.5, 1.2, 1.0),
    (2.0, 1.0, 1.5, 1.5, 1.0),     # T1 == T2, whole-sample delay
    (0.5, 0.7, 2.0, 0.0, 0.5),     # first order plus dead time
    (1.0, 0.0, 1.5, 1.2, 1.0),     # no dead time
])
def test_sopdt_matches_fine_step_simulation_of_continuous_plant_with_held_input(gain, delay_s, T1_s, T2_s, dt_s):
    m = sopdt_model(gain, delay_s, T1_s, T2_s, dt_s)
    u = np.random.default_rng(1).uniform(-1, 1, 25)
    np.testing.assert_allclose(discrete_response(m, u),
                               continuous_response(u, gain, delay_s, T1_s, T2_s, dt_s), atol=1e-9)
    assert dc_gain(m) == pytest.approx(gain, rel=1e-12)


def test_sopdt_delay_of_2_4_s_adds_three_delayed_input_states():
    m = sopdt_model(1.0, 2.4, 1.5, 1.2, 1.0)
    assert m.n == 2 + 3
    assert dc_gain(m) == pytest.approx(1.0, abs=1e-12)


def test_sopdt_equal_time_constants_and_first_order_orders():
    assert sopdt_model(1.0, 0.3, 1.5, 1.5, 1.0).n == 3
    assert sopdt_model(1.0, 0.3, 1.5, 0.0, 1.0).n == 2
    assert sopdt_model(1.0, 3 * 0.1, 1.5, 0.0, 0.1).n == 1 + 3   # 0.30000000000000004 s snaps to 3 samples


@pytest.mark.parametrize("args, match", [
    ((0.0, 0.3, 1.5, 1.2, 1.0), "gain"),
    ((1.0, -0.1, 1.5, 1.2, 1.0), "delay_s >= 0"),
    ((1.0, 0.3, 0.0, 1.2, 1.0), "T1_s > 0"),
    ((1.0, 0.3, 1.5, 1.2, math.nan), "dt_s: expected a finite number"),
])
def test_sopdt_rejects_bad_parameters(args, match):
    with pytest.raises(ModelError, match=match):
        sopdt_model(*args)


def test_check_model_normalises_vectors_to_column_and_row():
    A, B, C, dt = check_model(np.eye(2) * 0.5, [1, 2], [1, 0], 1)
    assert B.shape == (2, 1) and C.shape == (1, 2) and isinstance(dt, float)


@pytest.mark.parametrize("A, B, C, dt, match", [
    ([[0.5, 0.0]], [1.0], [1.0, 0.0], 1.0, r"A: expected a square matrix \(n, n\), found shape \(1, 2\)"),
    (np.eye(3) * 0.5, np.ones((3, 2)), np.ones(3), 1.0, r"B: expected shape \(3, 1\) \(one input\), found \(3, 2\)"),
    (np.eye(3) * 0.5, np.ones(2), np.ones(3), 1.0, r"B: expected shape \(3, 1\)"),
    (np.eye(3) * 0.5, np.ones(3), np.ones((2, 3)), 1.0, r"C: expected shape \(1, 3\) \(one output\), found \(2, 3\)"),
    ([[0.5, math.nan], [0, 0.2]], [1, 1], [1, 0], 1.0, "A: expected finite numbers"),
    (np.eye(2) * 0.5, [1, 1], [1, 0], 0.0, "dt: expected a finite number of seconds > 0, found 0"),
    (np.eye(2) * 0.5, [1, "x"], [1, 0], 1.0, "B: expected numbers"),
])
def test_check_model_names_the_culprit(A, B, C, dt, match):
    with pytest.raises(ModelError, match=match):
        check_model(A, B, C, dt, "m")


def test_model_is_read_only_and_as_dict_is_json_able():
    import json
    m = paper_model()
    with pytest.raises(ValueError):
        m.A[0, 0] = 1.0
    d = json.loads(json.dumps(m.as_dict()))
    assert set(d) == {"A", "B", "C", "dt"}
    assert d["B"] == [0.968, 0.264, 0.235] and d["C"] == [1.0, 0.0, 0.0] and d["dt"] == 1.0


def test_model_rejects_non_square_a_on_construction():
    with pytest.raises(ModelError, match="A: expected a square matrix"):
        Model(A=np.ones((2, 3)), B=np.ones(2), C=np.ones(2), dt_s=1.0)


def test_dc_gain_reports_pole_at_one():
    m = Model(A=np.eye(1), B=np.ones(1), C=np.ones(1), dt_s=1.0)
    with pytest.raises(ModelError, match="pole at z = 1"):
        dc_gain(m)


@pytest.mark.parametrize("delay_s, dt_s, samples", [(1e6, 1.0, "1e\\+06"), (0.3, 1e-6, "3e\\+05"),
                                                    (2000.0, 1.0, "2000"), (6.5, 1.0, "6.5"),
                                                    (1e300, 1e-300, "inf")])
def test_sopdt_refuses_more_delay_states_than_the_unit_holds_before_building_anything(monkeypatch, delay_s, dt_s,
                                                                                     samples):
    import plant_sim.zoh as zoh

    def no_discretisation(*args):
        raise AssertionError("the size must be checked before any matrix is built")
    monkeypatch.setattr(zoh, "_zoh_integral", no_discretisation)
    with pytest.raises(ModelError, match=f"delay_s: expected a dead time of at most 6 samples .* "
                                         f"n <= 8 states\\), found .* = {samples} samples"):
        sopdt_model(1.0, delay_s, 1.5, 1.2, dt_s)


def test_sopdt_with_the_largest_delay_the_unit_holds_has_eight_states():
    assert sopdt_model(1.0, 6.0, 1.5, 1.2, 1.0).n == 8
    assert sopdt_model(1.0, 6.9, 1.5, 0.0, 1.0).n == 8                  # first order: 1 + 7 registers


@pytest.mark.parametrize("args", [(1.0, 0.3, 1e-300, 1.2, 1.0), (1.0, 0.3, 1.5, 1e-300, 1.0),
                                  (1.0, 0.0, 1.5, 1.2, 1e300)])
def test_sopdt_refuses_a_discretisation_that_overflows_without_warnings(args):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ModelError, match="sopdt: expected a finite discretisation, found overflow"):
            sopdt_model(*args)


def test_is_paper_model_needs_the_papers_matrices_and_not_only_its_name():
    ref = paper_model()
    assert is_paper_model(ref)
    assert not is_paper_model(Model(A=np.diag([0.5, 0.3]), B=[1.0, 1.0], C=[1.0, 0.0], dt_s=1.0, name="paper 2"))
    assert not is_paper_model(Model(A=ref.A * 0.9, B=ref.B, C=ref.C, dt_s=1.0, name="paper, slower"))
    assert not is_paper_model(Model(A=ref.A, B=ref.B, C=ref.C, dt_s=1.0, name="mine"))
