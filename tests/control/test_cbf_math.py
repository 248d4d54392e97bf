"""Mathematics of the CLF/CBF-QP (6.56)-(6.58) and of the CBF safety filter (no simulator)."""

import itertools
import math

import numpy as np
import pytest

from dnnism_drake.control import cbf_math as cm
from dnnism_drake.errors import ConfigError


def test_r9_tightened_input_radius_exact():
    # R9: (0.5 - 0.05) / (1 + 0.05) = 0.428571...
    assert cm.tightened_input_radius(0.5, 0.05, 0.05) == pytest.approx(0.45 / 1.05, abs=1e-15)
    assert round(cm.tightened_input_radius(0.5, 0.05, 0.05), 6) == 0.428571
    assert cm.tank_clf_cbf_qp_config().input_radius == pytest.approx(0.428571428571, abs=1e-12)
    # the bound of Assumption 6.2 holds on the boundary of U~ for any direction of sigma
    r = cm.tank_clf_cbf_qp_config().input_radius
    rho = 0.05 + 0.05 * r
    assert r + rho == pytest.approx(0.5, abs=1e-15)
    with pytest.raises(ConfigError, match="rho1"):
        cm.tightened_input_radius(0.5, 0.5, 0.05)


def test_xi_readings_and_validation():
    assert cm.xi_reading_gains("literal") == (0.01, 1.0)
    assert cm.xi_reading_gains("alternative") == (100.0, 9.0)
    cfg = cm.tank_clf_cbf_qp_config("alternative")
    assert (cfg.xi_gain, cfg.alpha_gain) == (100.0, 9.0)
    with pytest.raises(ConfigError, match="xi_reading"):
        cm.xi_reading_gains("fast")
    for field, value in (("r_weight", 0.0), ("slack_weight", -1.0), ("alpha_gain", 0.0), ("barrier_at", "z"),
                         ("solver", "osqp"), ("fallback", "nominal")):
        with pytest.raises(ConfigError, match=field):
            cm.tank_clf_cbf_qp_config(**{field: value})
    # plant-neutral defaults: not set, and validate() names the first missing field
    with pytest.raises(ConfigError, match="r_weight"):
        cm.ClfCbfQpConfig().validate()
    with pytest.raises(ConfigError, match="center"):
        cm.tank_clf_cbf_qp_config(barrier=cm.SuperellipseBarrierConfig(radius=0.3))
    with pytest.raises(ConfigError, match="bound"):
        cm.StateBoundBarrier(alpha=1.0).validate(2)
    with pytest.raises(ConfigError, match="p=3"):
        cm.SuperellipseBarrierConfig(center=[0.0], radius=1.0, p=3).validate()
    with pytest.raises(ConfigError, match="empty"):
        cm.CbfFilterConfig(input_set="box", lower=[1.0], upper=[0.0]).validate(1)
    with pytest.raises(ConfigError, match="radius"):
        cm.CbfFilterConfig(input_set="ball", radius=0.0).validate(1)


def test_barrier_clf_and_lie_derivatives_by_finite_differences():
    rng = np.random.default_rng(0)
    c = np.array([0.375, 0.375])
    for p in (2, 4):
        x = rng.uniform(0.05, 0.7, 2)
        th, g = cm.superellipse_barrier(x, c, 0.275, p)
        assert th == pytest.approx(0.275 ** p - np.sum((x - c) ** p))
        fd = [(cm.superellipse_barrier(x + e, c, 0.275, p)[0] - cm.superellipse_barrier(x - e, c, 0.275, p)[0]) / 2e-6
              for e in np.eye(2) * 1e-6]
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
    x, xr = np.array([0.3, 0.5]), np.array([0.8, 0.4])
    V, gV = cm.quadratic_clf(x, xr)
    assert V == pytest.approx(0.26) and np.allclose(gV, [-1.0, 0.2])
    f, B = np.array([1.0, 2.0]), np.array([[2.0, 0.0], [1.0, 3.0]])
    Lf, LB = cm.lie_derivatives(gV, f, B)
    assert Lf == pytest.approx(-0.6) and np.allclose(LB, [-1.8, 0.6])
    # the tank centre is the interior point where th^ = 0.275^p, and the box corner is outside
    assert cm.superellipse_barrier(c, c, 0.275, 4)[0] == pytest.approx(0.275 ** 4)
    assert cm.superellipse_barrier(np.array([0.7, 0.7]), c, 0.275, 4)[0] < 0


def _check_kkt_optimal(u, u_nom, G, g, radius, ntrials=2000, seed=0):
    """u feasible, and no feasible random point near u does better."""
    assert np.all(G @ u - g >= -1e-9) and u @ u <= radius ** 2 + 1e-9
    rng = np.random.default_rng(seed)
    J = np.sum((u - u_nom) ** 2)
    for _ in range(ntrials):
        v = u + rng.normal(0, 0.05, u.size)
        if np.all(G @ v >= g) and v @ v <= radius ** 2:
            assert np.sum((v - u_nom) ** 2) >= J - 1e-12


def test_project_halfspace_ball_closed_form_cases():
    a = np.array([0.0, 1.0])
    # inactive: u_nom returned unchanged
    u, ok = cm.project_halfspace_ball([0.2, 0.3], a, 0.0, 1.0)
    assert ok and np.array_equal(u, [0.2, 0.3])
    # halfspace active only
    u, ok = cm.project_halfspace_ball([0.2, -0.3], a, 0.1, 1.0)
    assert ok and np.allclose(u, [0.2, 0.1])
    # ball active only
    u, ok = cm.project_halfspace_ball([3.0, 4.0], a, 0.0, 1.0)
    assert ok and np.allclose(u, [0.6, 0.8])
    # both active: the point of the circle on the line u2 = 0.6 closest to (3, -1)
    u, ok = cm.project_halfspace_ball([3.0, -1.0], a, 0.6, 1.0)
    assert ok and np.allclose(u, [0.8, 0.6])
    # empty
    u, ok = cm.project_halfspace_ball([0.0, 0.0], a, 1.5, 1.0)
    assert not ok and u is None
    rng = np.random.default_rng(3)
    for k in range(100):
        un, av, bv = rng.normal(0, 1.5, 3), rng.normal(0, 1, 3), rng.normal(0, 0.5)
        u, ok = cm.project_halfspace_ball(un, av, bv, 1.0)
        if ok:
            _check_kkt_optimal(u, un, av[None], np.array([bv]), 1.0, ntrials=200, seed=k)


def test_project_halfspace_box_closed_form_cases():
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    u, ok = cm.project_halfspace_box([0.5, 2.0], np.array([1.0, 0.0]), -0.5, lo, hi)
    assert ok and np.allclose(u, [0.5, 1.0])  # only the box active
    u, ok = cm.project_halfspace_box([0.0, 0.0], np.array([1.0, 1.0]), 1.0, lo, hi)
    assert ok and np.allclose(u, [0.5, 0.5])
    u, ok = cm.project_halfspace_box([0.9, 0.0], np.array([1.0, 1.0]), 1.6, lo, hi)
    assert ok and np.allclose(u, [1.0, 0.6])  # u1 saturates, u2 carries the rest
    u, ok = cm.project_halfspace_box([0.0, 0.0], np.array([1.0, 1.0]), 2.5, lo, hi)
    assert not ok


def _brute_ball_qp(w0, A, b, m, radius):
    """Reference: scipy SLSQP on the same problem (many starts)."""
    from scipy.optimize import minimize
    cons = [{"type": "ineq", "fun": lambda w, i=i: b[i] - A[i] @ w} for i in range(A.shape[0])]
    cons.append({"type": "ineq", "fun": lambda w: radius ** 2 - w[:m] @ w[:m]})
    res = minimize(lambda w: 0.5 * np.sum((w - w0) ** 2), np.zeros_like(w0), jac=lambda w: w - w0,
                   constraints=cons, method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
    return res


def test_solve_ball_qp_matches_a_general_nlp_solver():
    rng = np.random.default_rng(7)
    checked = 0
    for k in range(60):
        k_dim, m, q = 3, 2, int(rng.integers(1, 4))
        w0, A, b = rng.normal(0, 1, k_dim), rng.normal(0, 1, (q, k_dim)), rng.normal(0, 0.5, q)
        w, ok = cm.solve_ball_qp(w0, A, b, m, 0.8)
        ref = _brute_ball_qp(w0, A, b, m, 0.8)
        if not ok:
            # infeasible: SLSQP cannot find a feasible point either
            viol = max(np.max(A @ ref.x - b), ref.x[:m] @ ref.x[:m] - 0.64)
            assert viol > 1e-6
            continue
        assert np.all(A @ w - b <= 1e-9) and w[:m] @ w[:m] <= 0.64 + 1e-9
        if ref.success:
            assert 0.5 * np.sum((w - w0) ** 2) <= ref.fun + 1e-8
            np.testing.assert_allclose(w, ref.x, atol=1e-5)
            checked += 1
    assert checked > 30


def test_clf_cbf_rows_and_scheme_c_qp():
    cfg = cm.tank_clf_cbf_qp_config("alternative")
    x, xr = np.array([0.375, 0.375]), np.array([0.8, 0.4])
    f, B = np.zeros(2), np.diag([58.82, 32.26])
    A, b, V, th = cm.clf_cbf_rows(x, xr, f, B, cfg)
    assert V == pytest.approx(0.425 ** 2 + 0.025 ** 2)
    assert th == pytest.approx(0.275 ** 4)
    u, delta, ok = cm.solve_clf_cbf_qp(A, b, cfg)
    assert ok
    # constraints (6.58b-d)
    assert A[0, :2] @ u - delta <= b[0] + 1e-9
    assert A[1, :2] @ u <= b[1] + 1e-9
    assert np.linalg.norm(u) <= cfg.input_radius + 1e-12 and delta >= 0
    # KKT optimality against random feasible perturbations of (u, delta)
    J = 0.5 * cfg.r_weight * u @ u + 0.5 * cfg.slack_weight * delta ** 2
    rng = np.random.default_rng(0)
    for _ in range(3000):
        v, d = u + rng.normal(0, 0.02, 2), max(delta + rng.normal(0, 0.5), 0.0)
        if A[0, :2] @ v - d <= b[0] and A[1, :2] @ v <= b[1] and v @ v <= cfg.input_radius ** 2:
            assert 0.5 * cfg.r_weight * v @ v + 0.5 * cfg.slack_weight * d ** 2 >= J - 1e-12
    # at the centre with the reference outside, the CLF pushes toward x* (positive inflows)
    assert u[0] > 0


def test_scheme_c_cbf_active_at_the_boundary():
    """On the tightened boundary with x* outside, the CBF row caps the outward rate."""
    cfg = cm.tank_clf_cbf_qp_config("alternative")
    c = 0.375
    x = np.array([c + 0.275 * 0.999, c])  # just inside th^ >= 0
    A, b, V, th = cm.clf_cbf_rows(x, np.array([0.8, c]), np.zeros(2), np.diag([58.82, 32.26]), cfg)
    u, delta, ok = cm.solve_clf_cbf_qp(A, b, cfg)
    assert ok and th > 0
    assert A[1, :2] @ u == pytest.approx(b[1], rel=1e-9)  # active CBF row
    assert delta > 0  # the CLF gave way


def test_filter_closed_form_dispatch():
    cfg = cm.CbfFilterConfig(input_set="ball", radius=1.0)
    G, g = np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0.5, 0.5])
    u, ok, handled = cm.filter_closed_form(np.zeros(2), G, g, cfg)
    assert handled and ok and np.allclose(u, [0.5, 0.5])
    # a box with two barriers: the dual active set; the box binds on the second coordinate
    cfgb = cm.CbfFilterConfig(input_set="box", lower=[-1, -1], upper=[1, 0.25])
    u, ok, handled = cm.filter_closed_form(np.zeros(2), G, np.array([0.5, 0.0]), cfgb)
    assert handled and ok and np.allclose(u, [0.5, 0.0])
    G2 = np.array([[1.0, 1.0], [0.0, 1.0]])           # u1 + u2 >= 1, u2 >= 0, u2 <= 0.25 -> (0.75, 0.25)
    u, ok, _ = cm.filter_closed_form(np.zeros(2), G2, np.array([1.0, 0.0]), cfgb)
    assert ok and np.allclose(u, [0.75, 0.25])
    # an empty set is reported, not solved
    u, ok, handled = cm.filter_closed_form(np.zeros(2), np.array([[1.0, 0.0]] * 2), np.array([2.0, 0.0]), cfgb)
    assert handled and not ok and u is None
    # a ball with more than 4 barriers still goes to the general solver
    assert not cm.filter_closed_form(np.zeros(2), np.ones((5, 2)), np.zeros(5), cfg)[2]


def test_barrier_rows_state_and_position_limits():
    x = np.array([0.9, 0.3])  # q, v
    f, B = np.array([0.3, -1.0]), np.array([[0.0], [2.0]])
    bar = cm.PositionLimitBarrier(q_index=0, v_index=1, accel_row=1, bound=1.0, side="upper", rate=5.0)
    a, bb, h = bar.row(x, f, B)
    assert h == pytest.approx(0.1)
    # h'' + 10 h' + 25 h >= 0 with h' = -v = -0.3, h'' = -(f1 + B1 u) = 1 - 2u
    #   <=> 1 - 2u - 3 + 2.5 >= 0 <=> -2u >= -0.5
    assert a == pytest.approx([-2.0]) and bb == pytest.approx(-0.5)
    low = cm.StateBoundBarrier(index=0, bound=0.0, side="lower", alpha=2.0)
    a, bb, h = low.row(x, f, B)
    assert h == pytest.approx(0.9) and a == pytest.approx([0.0]) and bb == pytest.approx(-2.0 * 0.9 - 0.3)
    with pytest.raises(ConfigError, match="accel_row"):
        cm.PositionLimitBarrier(accel_row=5, bound=1.0, rate=1.0).validate(2)


def test_scheme_c_closed_form_equals_the_generic_enumeration():
    """solve_clf_cbf_qp (closed form per active set) == solve_ball_qp (generic KKT enumeration)."""
    rng = np.random.default_rng(5)
    seen_ball = n_infeasible = 0
    for reading in cm.XI_READINGS:
        cfg = cm.tank_clf_cbf_qp_config(reading)
        for _ in range(400):
            x, xr = rng.uniform(0.0, 0.75, 2), rng.uniform(-0.2, 1.0, 2)
            f, B = rng.normal(0, 2, 2), np.diag([58.8, 32.3]) + rng.normal(0, 10, (2, 2))
            A, b, _, _ = cm.clf_cbf_rows(x, xr, f, B, cfg)
            u1, d1, ok1 = cm.solve_clf_cbf_qp(A, b, cfg)
            u2, d2, ok2 = cm.solve_clf_cbf_qp_enumerated(A, b, cfg)
            assert ok1 == ok2
            if not ok1:
                n_infeasible += 1
                # really infeasible: the CBF halfspace misses the ball
                assert -b[1] > cfg.input_radius * np.linalg.norm(A[1, :2])
                continue
            np.testing.assert_allclose(u1, u2, atol=1e-7)
            assert d1 == pytest.approx(d2, rel=1e-6, abs=1e-9)
            assert np.linalg.norm(u1) <= cfg.input_radius * (1 + 1e-9)
            seen_ball += np.linalg.norm(u1) > cfg.input_radius * (1 - 1e-9)
    assert seen_ball > 50
