"""Scheme B (§6.2) mathematics: the tightening of R10, the config checks, the DNN-model
linearisation/discretisation and the sparse QP matrices (no solver, no simulator)."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from dnnism_drake.control.mpc_math import (DnnMpcConfig, SparseMpcQp, discretise, duffing_mpc_config,
                                           linearise_dnn_model, selector_delta, tighten_input_box,
                                           tighten_state_box)
from dnnism_drake.errors import ConfigError


def test_r10_tightening_numbers_are_exact():
    """R10 from the stated parameters: N = 20, T_s = 0.05 s, varsigma = 0.005, |u| <= 10,
    rho = 0.15 + 0.05 ||u_n||  ->  0.00475 in x1, 0.005 in x2, |u_MPC| <= 9.380952."""
    lo, hi = tighten_state_box([-1.8, -1.57], [1.8, 1.57], 20, 0.05, 0.005)
    margin_lo = lo - np.array([-1.8, -1.57])
    margin_hi = np.array([1.8, 1.57]) - hi
    assert margin_lo == pytest.approx([0.00475, 0.005], abs=1e-15)
    assert margin_hi == pytest.approx([0.00475, 0.005], abs=1e-15)
    assert lo == pytest.approx([-1.79525, -1.565], abs=1e-15)
    ulo, uhi = tighten_input_box([-10.0], [10.0], 0.15, 0.05)
    assert uhi[0] == pytest.approx(9.85 / 1.05, rel=1e-15)
    assert round(float(uhi[0]), 6) == 9.380952
    assert ulo[0] == -uhi[0]
    # the same numbers through the preset
    xlo, xhi, ulo2, uhi2 = duffing_mpc_config().tightened_sets()
    assert xhi == pytest.approx([1.79525, 1.565], abs=1e-15) and uhi2 == pytest.approx(uhi, rel=1e-15)


def test_input_tightening_is_sufficient_for_every_sigma():
    """u_MPC in U~ and |u_r,i| <= rho1 + rho2 ||u_MPC|| keep u_MPC + u_r in U (6.25), also for m = 2."""
    rng = np.random.default_rng(0)
    lo, hi = np.array([-3.0, -2.0]), np.array([4.0, 2.5])
    rho1, rho2 = 0.2, 0.1
    lo_t, hi_t = tighten_input_box(lo, hi, rho1, rho2)
    worst = -np.inf
    for _ in range(2000):
        u = rng.uniform(lo_t, hi_t)
        sigma = rng.normal(size=2)
        ur = -(rho1 + rho2 * np.linalg.norm(u)) * sigma / np.linalg.norm(sigma)
        worst = max(worst, float(np.max(u + ur - hi)), float(np.max(lo - u - ur)))
    # the corner of U~ with the largest norm, sigma aligned with one axis, is tight
    corner = np.array([hi_t[0], hi_t[1]])
    a = rho1 + rho2 * np.linalg.norm(np.maximum(np.abs(lo_t), np.abs(hi_t)))
    assert worst <= 1e-12
    assert hi[0] - hi_t[0] == pytest.approx(a, rel=1e-12)
    assert np.all(corner <= hi)


def test_tightening_rejects_empty_sets():
    with pytest.raises(ConfigError, match="tightened state box is empty"):
        tighten_state_box([-0.1, -1.0], [0.1, 1.0], 200, 0.05, 0.05)
    with pytest.raises(ConfigError, match="tightened input box is empty"):
        tighten_input_box([-1.0], [1.0], 1.5, 0.0)


@pytest.mark.parametrize("field,value,match", [
    ("horizon", 0, "horizon"),
    ("horizon", 2.5, "horizon"),
    ("period", -0.05, "period"),
    ("x_hi", [-1.9, 1.57], "state box|x box is empty"),
    ("u_lo", [11.0], "u box is empty"),
    ("Q", [[1.0, 0.0], [0.0, -1.0]], "Q.*positive semidefinite"),
    ("R", [[0.0]], "R.*positive definite"),
    ("P", [[1.0, 2.0], [0.0, 1.0]], "P.*symmetric"),
    ("varsigma", float("nan"), "varsigma"),
    ("selector_period", 0.03, "integer multiple"),
    ("solver", "mosek", "solver"),
    ("discretisation", "rk4", "discretisation"),
])
def test_config_errors_name_the_field(field, value, match):
    cfg = dataclasses.replace(duffing_mpc_config(), **{field: value})
    with pytest.raises(ConfigError, match=match):
        cfg.validate()


def test_unset_config_names_missing_fields():
    with pytest.raises(ConfigError, match="x_lo/x_hi are not set"):
        DnnMpcConfig().validate()
    cfg = dataclasses.replace(duffing_mpc_config(), Q=[])
    with pytest.raises(ConfigError, match="Q is not set"):
        cfg.validate()
    duffing_mpc_config().validate()


def test_selector_6_37():
    assert selector_delta(0.004, 0.005) == 1.0
    assert selector_delta(0.005, 0.005) == 1.0
    assert selector_delta(0.0051, 0.005) == 0.0
    assert selector_delta(0.2, 0.005, previous=1.0, latch=True) == 1.0
    assert selector_delta(0.2, 0.005, previous=1.0, latch=False) == 0.0


def test_linearisation_and_discretisation_of_a_linear_model():
    """For f2 = A2 x (with its Jacobian) the affine model is the plant; Euler and ZOH match
    I + T A and expm(T A) of the double integrator with a spring."""
    A2 = np.array([[-2.0, -0.5]])
    x = np.array([0.3, -0.2])
    A_c, B_c, c_c = linearise_dnn_model(x, A2 @ x, [3.0], jac_f=A2)
    A = np.array([[0.0, 1.0], [-2.0, -0.5]])
    assert A_c == pytest.approx(A, abs=1e-15)
    assert B_c == pytest.approx(np.array([[0.0], [3.0]]), abs=1e-15)
    assert c_c == pytest.approx(np.zeros(2), abs=1e-15)
    T = 0.05
    Ad, Bd, cd = discretise(A_c, B_c, c_c, T, "euler")
    assert Ad == pytest.approx(np.eye(2) + T * A) and Bd == pytest.approx(T * B_c)
    Ad, Bd, cd = discretise(A_c, B_c, c_c, T, "zoh")
    assert Ad == pytest.approx(scipy.linalg.expm(T * A), rel=1e-12)
    Bz = np.linalg.solve(A, (scipy.linalg.expm(T * A) - np.eye(2))) @ B_c
    assert Bd == pytest.approx(Bz, rel=1e-10)
    # frozen drift (no Jacobian): double integrator with constant drift f2 = 0.7, ZOH exact
    Ad, Bd, cd = discretise(*linearise_dnn_model(x, [0.7], [1.0]), T, "zoh")
    assert Ad == pytest.approx(np.array([[1.0, T], [0.0, 1.0]]), abs=1e-14)
    assert Bd.ravel() == pytest.approx([T * T / 2, T], rel=1e-12)
    assert cd == pytest.approx([0.7 * T * T / 2, 0.7 * T], rel=1e-12)


def test_linearisation_reads_B_column_major():
    x = np.zeros(4)
    B = np.array([[1.0, 2.0], [3.0, 4.0]])
    _, B_c, _ = linearise_dnn_model(x, np.zeros(2), B.reshape(-1, order="F"))
    assert B_c[2:] == pytest.approx(B)


def test_sparse_qp_rows_reproduce_the_rollout():
    """A feasible z built by rolling the discrete model out satisfies Aeq z = beq, and its cost
    1/2 z'Hz + g'z + const equals the cost (6.26)-(6.27) summed directly."""
    cfg = dataclasses.replace(duffing_mpc_config(), horizon=6)
    qp = SparseMpcQp(cfg)
    x0 = np.array([0.2, -0.1])
    xr = np.array([0.5, 0.0])
    Ad, Bd, cd = qp.model_at(x0, [0.3], [1.2])
    Aeq, beq = qp.dynamics(Ad, Bd, cd, x0)
    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, size=(qp.N, 1))
    xs, x = [], x0
    for i in range(qp.N):
        x = Ad @ x + Bd @ u[i] + cd
        xs.append(x)
    z = np.concatenate([u.ravel(), np.ravel(xs), np.zeros(qp.nx)])
    assert Aeq @ z == pytest.approx(beq, abs=1e-13)
    T = cfg.period
    Q, R, P = qp.Q, qp.R, qp.P
    J = T * (x0 - xr) @ Q @ (x0 - xr)
    for i in range(qp.N):
        J += T * u[i] @ R @ u[i]
        e = xs[i] - xr
        J += (e @ P @ e) if i == qp.N - 1 else T * e @ Q @ e
    const = T * (x0 - xr) @ Q @ (x0 - xr) + sum(T * xr @ Q @ xr for _ in range(qp.N - 1)) + xr @ P @ xr
    g = qp.linear_cost(xr)
    assert 0.5 * z @ qp.H @ z + g @ z + const == pytest.approx(J, rel=1e-12)
    # the soft-box rows and the tightened bounds
    assert qp.r_hi[:qp.n] == pytest.approx(qp.x_hi_t) and qp.r_lo[qp.nx:qp.nx + qp.n] == pytest.approx(qp.x_lo_t)
    assert qp.z_hi[0] == pytest.approx(9.85 / 1.05)


def test_shifted_warm_start():
    cfg = dataclasses.replace(duffing_mpc_config(), horizon=3)
    qp = SparseMpcQp(cfg)
    z = np.arange(qp.nz, dtype=float)
    u, x, s = qp.split(qp.shifted(z))
    assert u.ravel() == pytest.approx([1, 2, 2])
    assert x[0] == pytest.approx(z[qp.nu + 2:qp.nu + 4]) and x[2] == pytest.approx(z[qp.nu + 4:qp.nu + 6])


def test_riccati_unconstrained_equals_kkt():
    """The O(N) Riccati recursion and the dense KKT solve give the same equality-only optimum
    (affine drift c_d != 0, set point not an equilibrium, ZOH and Euler)."""
    for method in ("euler", "zoh"):
        cfg = dataclasses.replace(duffing_mpc_config(), horizon=8, discretisation=method,
                                  P=[[30.0, 1.0], [1.0, 10.0]])
        qp = SparseMpcQp(cfg)
        x0, xr = np.array([0.3, -0.4]), np.array([0.9, 0.2])
        Ad, Bd, cd = qp.model_at(x0, [0.7], [1.4], jac_f=[[-1.0, -0.3]])
        Aeq, beq = qp.dynamics(Ad, Bd, cd, x0)
        z_kkt = qp.solve_equality_only(Aeq, beq, qp.linear_cost(xr))
        z_ric = qp.solve_unconstrained(Ad, Bd, cd, x0, xr)
        np.testing.assert_allclose(z_ric, z_kkt, rtol=1e-9, atol=1e-10)


def test_config_round_trips_through_yaml():
    from dnnism_drake.experiments import dump_config, load_config

    cfg = dataclasses.replace(duffing_mpc_config(), P=[[30.0, 0.0], [0.0, 10.0]], latch=True)
    back = load_config(DnnMpcConfig, data=dump_config(cfg))
    assert back == cfg
    back.validate()
