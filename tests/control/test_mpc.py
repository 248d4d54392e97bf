"""Scheme B (§6.2): the persistent MPC QP against independent solutions, the fallback, the
selector (6.37) and the DnnMpc port dependencies in a closed loop with the DNN-ISM controller."""

import dataclasses

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Sine

from dnnism_drake.control.dnn_ism import DnnIsmController, connect_external_nominal
from dnnism_drake.control.dnn_ism_math import duffing_config
from dnnism_drake.control.gains_math import GainConfig
from dnnism_drake.control.mpc import STATUS_FAILED, STATUS_OK, DnnMpc, MpcQpSolver
from dnnism_drake.control.mpc_math import duffing_mpc_config
from dnnism_drake.control.nominal_math import DuffingNominalConfig, ExternalNominalConfig
from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.duffing import DuffingPlant


def _riccati_u0(A, B, Q, R, P, N, e0):
    """Finite-horizon LQR (backward Riccati recursion) for sum T(e'Qe + u'Ru) + e_N'Pe_N with the
    stage weights already multiplied by T: u_0 = -K_0 e_0 and the predicted u sequence."""
    S = P
    Ks = []
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
        S = Q + A.T @ S @ (A - B @ K)
        Ks.append(K)
    Ks.reverse()
    e, us = e0, []
    for K in Ks:
        u = -K @ e
        us.append(u)
        e = A @ e + B @ u
    return np.array(us)


@pytest.mark.parametrize("solver", ["osqp", "clarabel"])
def test_double_integrator_matches_finite_horizon_lqr(solver):
    """f = 0, B = 1 (x1'' = u), Euler: with no bound active the QP solution is the finite-horizon
    LQR of the same discrete model and cost, solved by the Riccati recursion (independent)."""
    cfg = dataclasses.replace(duffing_mpc_config(), solver=solver)
    s = MpcQpSolver(cfg)
    T = cfg.period
    x0, xr = np.array([0.4, 0.1]), np.array([0.5, 0.0])
    z, status, _ = s.solve(x0, xr, [0.0], [1.0])
    assert status == STATUS_OK
    u, x, sl = s.qp.split(z)
    A = np.array([[1.0, T], [0.0, 1.0]])
    B = np.array([[0.0], [T]])
    Q = 100.0 * np.eye(2)
    u_ref = _riccati_u0(A, B, T * Q, T * 5.0 * np.eye(1), Q, cfg.horizon, x0 - xr)
    np.testing.assert_allclose(u, u_ref, atol=1e-6)
    assert np.max(np.abs(sl)) < 1e-8
    # the constraint is not active here: the KKT solution of the equality-only QP agrees too
    Ad, Bd, cd = s.qp.model_at(x0, [0.0], [1.0])
    Aeq, beq = s.qp.dynamics(Ad, Bd, cd, x0)
    np.testing.assert_allclose(z, s.qp.solve_equality_only(Aeq, beq, s.qp.linear_cost(xr)), atol=1e-6)


def test_active_input_bound_is_respected_and_matches_clarabel():
    """A far set point saturates the input at the tightened bound (9.380952); OSQP's solution
    equals Clarabel's on an independently built program, and the state box holds."""
    cfg = dataclasses.replace(duffing_mpc_config(), solver="osqp")
    s = MpcQpSolver(cfg)
    x0, xr = np.array([-1.0, 0.0]), np.array([1.7, 0.0])
    z, status, _ = s.solve(x0, xr, [0.0], [1.0])
    assert status == STATUS_OK
    u, x, sl = s.qp.split(z)
    u_max = 9.85 / 1.05
    assert np.max(np.abs(u)) <= u_max + 1e-6
    assert np.max(np.abs(u)) == pytest.approx(u_max, abs=1e-5)  # active
    assert np.all(x <= s.qp.x_hi_t + np.maximum(sl, 0) + 1e-7)
    qp = s.qp
    prog = MathematicalProgram()
    zz = prog.NewContinuousVariables(qp.nz)
    Aeq, beq = qp.dynamics(*qp.model_at(x0, [0.0], [1.0]), x0)
    prog.AddQuadraticCost(qp.H, qp.linear_cost(xr), zz, is_convex=True)
    prog.AddLinearEqualityConstraint(Aeq, beq, zz)
    prog.AddBoundingBoxConstraint(qp.z_lo, qp.z_hi, zz)
    prog.AddLinearConstraint(qp.G, qp.r_lo, qp.r_hi, zz)
    r = ClarabelSolver().Solve(prog)
    assert r.is_success()
    np.testing.assert_allclose(u.ravel(), r.GetSolution(zz)[:qp.nu], atol=1e-4)


@pytest.mark.parametrize("solver", ["osqp", "clarabel"])
def test_persistent_program_equals_rebuilt_program(solver):
    cfg = dataclasses.replace(duffing_mpc_config(), solver=solver)
    a, b = MpcQpSolver(cfg), MpcQpSolver(cfg, rebuild=True)
    rng = np.random.default_rng(7)
    warm = None
    for k in range(12):
        x = rng.uniform([-1.5, -1.0], [1.5, 1.0])
        xr = np.array([rng.choice([0.5, 1.95, 0.35]), 0.0])
        f, B = [rng.normal()], [rng.uniform(0.5, 2.0)]
        za, sa, _ = a.solve(x, xr, f, B, warm)
        zb, sb, _ = b.solve(x, xr, f, B)
        assert sa == sb == STATUS_OK
        np.testing.assert_allclose(za[:a.qp.nu], zb[:b.qp.nu], atol=2e-5, err_msg=f"solve {k}")
        warm = a.qp.shifted(za)
    assert a.prog is not None and len(a.prog.linear_equality_constraints()) == 1


def _mpc(**over):
    cfg = dataclasses.replace(duffing_mpc_config(), **over)
    return DnnMpc(cfg, DuffingNominalConfig(K=[1.0, 2.0], eps_den=1e-3))


def _step(sys, x, xr, f, B, sigma, context=None):
    ctx = context or sys.CreateDefaultContext()
    for name, v in (("x", x), ("x_ref", xr), ("f_hat", f), ("B_hat", B), ("sigma", sigma)):
        sys.GetInputPort(name).FixValue(ctx, np.asarray(v, float))
    upd = sys.EvalUniquePeriodicDiscreteUpdate(ctx)
    ctx.SetDiscreteState(upd)
    out = {p: sys.GetOutputPort(p).Eval(ctx).copy() for p in
           ("u_n", "u_mpc", "delta", "solver_status", "solve_time", "failures")}
    return ctx, out


def test_fallback_on_infeasible_hard_box():
    """Hard state box (the literal (6.34)) with x2 far outside it: the QP is infeasible, the
    failure is counted and u_n is the auxiliary law (6.38); no exception."""
    sys = _mpc(soft_state=False)
    x, xr = np.array([0.0, 5.0]), np.array([0.5, 0.0])
    f, B = [0.3], [1.0]
    ctx, out = _step(sys, x, xr, f, B, [0.0])
    assert out["solver_status"][0] == STATUS_FAILED and out["failures"][0] == 1.0
    assert out["delta"][0] == 1.0
    u_aux = -(0.3 + 1.0 * (0.0 - 0.5) + 2.0 * 5.0) / (1.0 + 1e-3)
    assert out["u_n"][0] == pytest.approx(u_aux, rel=1e-12)
    # NaN model: also a counted failure, u_n stays finite
    sys2 = _mpc()
    _, out2 = _step(sys2, x, xr, [np.nan], B, [0.0])
    assert out2["solver_status"][0] == STATUS_FAILED and np.isfinite(out2["u_n"][0])
    # the soft box of the default config solves the same problem
    _, out3 = _step(_mpc(), x, xr, f, B, [0.0])
    assert out3["solver_status"][0] == STATUS_OK and out3["u_n"][0] == out3["u_mpc"][0]


def test_selector_switches_between_mpc_and_aux_and_holds_the_solution():
    sys = _mpc()
    x, xr, f, B = np.array([0.1, 0.0]), np.array([0.5, 0.0]), [0.2], [1.1]
    ctx, out = _step(sys, x, xr, f, B, [0.004])
    assert out["delta"][0] == 1.0 and out["solver_status"][0] == STATUS_OK
    u_mpc = out["u_mpc"][0]
    assert out["u_n"][0] == u_mpc and abs(u_mpc) > 0.1
    assert out["solve_time"][0] > 0
    # next control sample (not an MPC instant): sigma above varsigma -> aux; u_mpc held although x moved
    ctx, out = _step(sys, [0.2, 0.3], xr, f, B, [0.006], ctx)
    assert out["delta"][0] == 0.0 and out["u_mpc"][0] == u_mpc
    assert out["u_n"][0] == pytest.approx(sys.aux_law(np.array([0.2, 0.3]), xr, f, B)[0], rel=1e-14)
    # after period/selector_period samples the QP is solved again at the new state
    for _ in range(sys.ratio - 2):
        ctx, out = _step(sys, [0.2, 0.3], xr, f, B, [0.0], ctx)
        assert out["u_mpc"][0] == u_mpc
    ctx, out = _step(sys, [0.2, 0.3], xr, f, B, [0.0], ctx)
    assert out["u_mpc"][0] != u_mpc and out["u_n"][0] == out["u_mpc"][0]


def test_no_direct_feedthrough_and_config_errors():
    sys = _mpc()
    for i in range(sys.num_input_ports()):
        for j in range(sys.num_output_ports()):
            assert not sys.HasDirectFeedthrough(i, j), (sys.get_input_port(i).get_name(),
                                                        sys.get_output_port(j).get_name())
    with pytest.raises(ConfigError, match="horizon"):
        _mpc(horizon=0)
    with pytest.raises(ConfigError, match="aux"):
        DnnMpc(duffing_mpc_config(), None)
    with pytest.raises(ConfigError, match="DnnMpcConfig is required"):
        DnnMpc(None, DuffingNominalConfig())


def test_closed_loop_with_dnn_ism_has_no_algebraic_loop_and_keeps_input_box():
    """DnnMpc <-> DnnIsmController (external nominal) on the Duffing plant for 0.3 s: it builds
    and simulates (no algebraic loop), u_n stays inside U~ whenever delta = 1 and the solves succeed."""
    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DuffingPlant())
    cfg = duffing_config(nominal=ExternalNominalConfig(), gain=GainConfig(rho1=0.15, rho2=0.05, gamma_hi=1.0))
    c = b.AddNamedSystem("c", DnnIsmController(cfg))
    mpc = b.AddNamedSystem("mpc", _mpc())
    ref = b.AddSystem(ConstantVectorSource(np.array([0.5, 0.0])))
    h = b.AddSystem(Sine(np.array([0.1]), np.array([1.0]), np.array([0.0])))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    b.Connect(plant.GetOutputPort("x"), c.GetInputPort("x"))
    b.Connect(c.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(ref.get_output_port(), c.GetInputPort("x_ref"))
    connect_external_nominal(b, mpc, c, state_port=plant.GetOutputPort("x"), x_ref_port=ref.get_output_port(),
                             from_controller=[("sigma", "sigma")])
    logs = {p: LogVectorOutput(mpc.GetOutputPort(p), b, 1e-4) for p in ("u_n", "delta", "solver_status", "failures")}
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(0.3)
    ctx = sim.get_context()
    data = {p: lg.FindLog(ctx).data()[0] for p, lg in logs.items()}
    ok = (data["delta"] > 0.5) & (data["solver_status"] > 0.5)
    assert ok.sum() > 100
    assert np.max(np.abs(data["u_n"][ok])) <= 9.85 / 1.05 + 1e-6
    assert data["failures"][-1] == 0.0
    x = plant.GetOutputPort("x").Eval(plant.GetMyContextFromRoot(ctx))
    assert x[0] > 0.05  # moved toward x1* = 0.5 from 0


def test_kkt_shortcut_equals_the_solver_and_steps_aside_when_a_bound_is_active():
    from dnnism_drake.control.mpc import STATUS_KKT
    cfg = duffing_mpc_config()
    a, b = MpcQpSolver(cfg), MpcQpSolver(dataclasses.replace(cfg, kkt_shortcut=True))
    x0, xr = np.array([0.4, 0.1]), np.array([0.5, 0.0])
    za, sa, _ = a.solve(x0, xr, [0.2], [1.3])
    zb, sb, _ = b.solve(x0, xr, [0.2], [1.3])
    assert sa == STATUS_OK and sb == STATUS_KKT
    np.testing.assert_allclose(zb[:a.qp.nu], za[:a.qp.nu], atol=1e-6)
    # far set point: the input bound is active, the shortcut's solution is rejected, the solver runs
    zc, sc, _ = b.solve(np.array([-1.0, 0.0]), np.array([1.7, 0.0]), [0.0], [1.0])
    assert sc == STATUS_OK and np.max(np.abs(zc[:b.qp.nu])) == pytest.approx(9.85 / 1.05, abs=1e-5)
