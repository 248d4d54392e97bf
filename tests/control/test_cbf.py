"""LeafSystems ClfCbfQp (scheme C, (6.58)) and CbfSafetyFilter in closed loop."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Integrator, VectorLogSink, ZeroOrderHold

from dnnism_drake.control import cbf_math as cm
from dnnism_drake.control.cbf import CbfSafetyFilter, ClfCbfQp
from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.double_tank import DoubleTankPlant, double_tank_drift, double_tank_input_matrix


def _single_integrator_loop(u_nom_value, x_max=1.0, alpha=10.0, dt=1e-3, t_end=1.5, config=None):
    """x' = u, h = x_max - x, constant nominal through the filter and a ZOH."""
    b = DiagramBuilder()
    plant = b.AddSystem(Integrator(1))
    nom = b.AddSystem(ConstantVectorSource([u_nom_value]))
    filt = b.AddSystem(CbfSafetyFilter([cm.StateBoundBarrier(index=0, bound=x_max, side="upper", alpha=alpha)],
                                       config, num_states=1, num_inputs=1, period=dt,
                                       model=lambda x: (np.zeros(1), np.ones((1, 1)))))
    zoh = b.AddSystem(ZeroOrderHold(dt, 1))
    b.Connect(plant.get_output_port(), filt.GetInputPort("x"))
    b.Connect(nom.get_output_port(), filt.GetInputPort("u_nom"))
    b.Connect(filt.GetOutputPort("u"), zoh.get_input_port())
    b.Connect(zoh.get_output_port(), plant.get_input_port())
    logs = {}
    for name, port in (("x", plant.get_output_port()), ("u", filt.GetOutputPort("u")),
                       ("active", filt.GetOutputPort("active")), ("failures", filt.GetOutputPort("failures"))):
        logs[name] = b.AddSystem(VectorLogSink(port.size(), dt))
        b.Connect(port, logs[name].get_input_port())
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(t_end)
    ctx = sim.get_context()
    return {k: v.FindLog(ctx) for k, v in logs.items()}, filt


def test_single_integrator_never_crosses_x_max_and_matches_nominal_when_inactive():
    logs, _ = _single_integrator_loop(2.0)
    x = logs["x"].data()[0]
    u = logs["u"].data()[0]
    act = logs["active"].data()[0]
    # the nominal alone would reach 3.0 at 1.5 s; the filtered loop never exceeds x_max
    assert 2.0 * 1.5 > 1.0
    assert x.max() <= 1.0 + 1e-12
    assert x[-1] > 0.99  # and converges to it
    # inactive while h >= u_nom/alpha = 0.2: u equals u_nom exactly
    inactive = act < 0.5
    assert inactive[0] and np.all(np.abs(u[inactive] - 2.0) <= 1e-9)  # active_tol
    assert np.all(x[inactive] <= 0.8 + 2.0 * 1e-3 + 1e-12)
    # active: u = alpha (x_max - x) < u_nom
    np.testing.assert_allclose(u[~inactive], 10.0 * (1.0 - x[~inactive]), atol=1e-12)
    assert logs["failures"].data()[0, -1] == 0


def test_filter_ball_limit_and_drake_path_agree():
    cfg_c = cm.CbfFilterConfig(input_set="ball", radius=0.5)
    cfg_d = cm.CbfFilterConfig(input_set="ball", radius=0.5, solver="drake")
    bars = [cm.StateBoundBarrier(index=0, bound=1.0, alpha=5.0), cm.StateBoundBarrier(index=1, bound=0.0,
                                                                                       side="lower", alpha=5.0)]
    fc = CbfSafetyFilter(bars, cfg_c, num_states=2, num_inputs=2, period=1e-3)
    fd = CbfSafetyFilter(bars, cfg_d, num_states=2, num_inputs=2, period=1e-3)
    rng = np.random.default_rng(2)
    n_active = 0
    for _ in range(50):
        x, un = rng.uniform(-0.2, 1.2, 2), rng.normal(0, 1.0, 2)
        B = np.eye(2) + 0.3 * rng.normal(size=(2, 2))
        G, g, h = cm.barrier_rows(bars, x, np.zeros(2), B)
        u1, ok1 = fc.solve(un, G, g)
        u2, ok2 = fd.solve(un, G, g)
        assert ok1 == ok2
        if ok1:
            assert np.linalg.norm(u1) <= 0.5 + 1e-12
            assert np.all(G @ u1 - g >= -1e-9)
            assert np.sum((u1 - un) ** 2) <= np.sum((u2 - un) ** 2) + 1e-8
            np.testing.assert_allclose(u1, u2, atol=1e-4)
            n_active += not np.allclose(u1, un)
    assert n_active > 10


def test_filter_box_with_two_barriers_uses_drake_and_respects_limits():
    cfg = cm.CbfFilterConfig(input_set="box", lower=[-1.0, -1.0], upper=[1.0, 1.0])
    bars = [cm.StateBoundBarrier(index=0, bound=1.0, alpha=5.0), cm.StateBoundBarrier(index=1, bound=1.0, alpha=5.0)]
    f = CbfSafetyFilter(bars, cfg, num_states=2, num_inputs=2, period=1e-3)
    G, g, _ = cm.barrier_rows(bars, np.array([0.9, 0.95]), np.zeros(2), np.eye(2))
    u, ok = f.solve(np.array([3.0, -3.0]), G, g)
    assert ok
    np.testing.assert_allclose(u, [0.5, -1.0], atol=1e-6)  # 5*(1-0.9) caps u1; u2 clipped at the box


def test_filter_infeasible_falls_back_and_counts():
    # x' = u with |u| <= 0.1 cannot satisfy -u >= -alpha h = 5*(x-1) at x = 1.5 (needs u <= -2.5)
    b = DiagramBuilder()
    filt = b.AddSystem(CbfSafetyFilter([cm.StateBoundBarrier(index=0, bound=1.0, alpha=5.0)],
                                       cm.CbfFilterConfig(input_set="box", lower=[-0.1], upper=[0.1],
                                                          fallback="max_barrier_rate"),
                                       num_states=1, num_inputs=1, period=0.01,
                                       model=lambda x: (np.zeros(1), np.ones((1, 1)))))
    b.ExportInput(filt.GetInputPort("x"), "x")
    b.ExportInput(filt.GetInputPort("u_nom"), "u_nom")
    b.ExportOutput(filt.GetOutputPort("u"), "u")
    b.ExportOutput(filt.GetOutputPort("status"), "status")
    b.ExportOutput(filt.GetOutputPort("failures"), "failures")
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    d.get_input_port(0).FixValue(ctx, [1.5])
    d.get_input_port(1).FixValue(ctx, [0.3])
    assert d.get_output_port(0).Eval(ctx)[0] == pytest.approx(-0.1)  # the safest admissible input
    assert d.get_output_port(1).Eval(ctx)[0] == 1
    sim.AdvanceTo(0.045)  # updates at 0, 0.01, ..., 0.04
    assert d.get_output_port(2).Eval(ctx)[0] == 5


def test_no_direct_feedthrough_from_state_outputs_and_declared_dependencies():
    qp = ClfCbfQp(cm.tank_clf_cbf_qp_config(), num_states=2, period=5e-4)
    fail = qp.GetOutputPort("failures").get_index()
    for i in range(qp.num_input_ports()):
        assert not qp.HasDirectFeedthrough(i, fail)
        assert qp.HasDirectFeedthrough(i, qp.GetOutputPort("u_qp").get_index())
    filt = CbfSafetyFilter([cm.StateBoundBarrier(bound=1.0, alpha=1.0)], num_states=2, num_inputs=2, period=1e-3)
    assert not filt.HasDirectFeedthrough(filt.GetInputPort("u_nom").get_index(),
                                         filt.GetOutputPort("failures").get_index())
    with pytest.raises(ConfigError, match="num_states"):
        ClfCbfQp(cm.tank_clf_cbf_qp_config(), num_states=3, period=5e-4)
    with pytest.raises(ConfigError, match="index"):
        CbfSafetyFilter([cm.StateBoundBarrier(index=4, bound=1.0, alpha=1.0)], num_states=2, num_inputs=2, period=1e-3)


def _tank_oracle_loop(xi_reading, solver, x_ref, t_end=0.25, dt=5e-4):
    """Double tank, exact f and B on the QP's model ports, u = u_qp through a ZOH (no DNN, h = 0)."""
    b = DiagramBuilder()
    plant = b.AddSystem(DoubleTankPlant())
    qp = b.AddSystem(ClfCbfQp(cm.tank_clf_cbf_qp_config(xi_reading, solver=solver), num_states=2, period=dt))
    ref = b.AddSystem(ConstantVectorSource(x_ref))
    h = b.AddSystem(ConstantVectorSource([0.0, 0.0]))
    Bv = b.AddSystem(ConstantVectorSource(double_tank_input_matrix().reshape(-1, order="F")))

    from pydrake.systems.framework import LeafSystem

    class Drift(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorInputPort("x", 2)
            self.DeclareVectorOutputPort("f", 2, lambda c, o: o.SetFromVector(
                double_tank_drift(self.get_input_port().Eval(c))))

    drift = b.AddSystem(Drift())
    zoh = b.AddSystem(ZeroOrderHold(dt, 2))
    b.Connect(plant.GetOutputPort("x"), qp.GetInputPort("x"))
    b.Connect(plant.GetOutputPort("x"), drift.get_input_port())
    b.Connect(drift.get_output_port(), qp.GetInputPort("f_hat"))
    b.Connect(Bv.get_output_port(), qp.GetInputPort("B_hat"))
    b.Connect(ref.get_output_port(), qp.GetInputPort("x_ref"))
    b.Connect(qp.GetOutputPort("u_qp"), zoh.get_input_port())
    b.Connect(zoh.get_output_port(), plant.GetInputPort("u"))
    b.Connect(h.get_output_port(), plant.GetInputPort("h"))
    logs = {}
    for name in ("u_qp", "barrier", "status", "solve_time"):
        port = qp.GetOutputPort(name)
        logs[name] = b.AddSystem(VectorLogSink(port.size(), dt))
        b.Connect(port, logs[name].get_input_port())
    logs["x"] = b.AddSystem(VectorLogSink(2, dt))
    b.Connect(plant.GetOutputPort("x"), logs["x"].get_input_port())
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(t_end)
    ctx = sim.get_context()
    return {k: v.FindLog(ctx).data() for k, v in logs.items()}


@pytest.mark.parametrize("solver", ["closed_form", "drake"])
def test_tank_oracle_qp_stops_at_the_tightened_barrier(solver):
    """Alternative reading (P17(c)), x* = [0.8, 0.4] outside X_a: x stops near the boundary of X^_a."""
    logs = _tank_oracle_loop("alternative", solver, [0.8, 0.4], t_end=0.1 if solver == "drake" else 0.25)
    u = logs["u_qp"]
    assert np.max(np.linalg.norm(u, axis=0)) <= 0.45 / 1.05 + 1e-12  # R7, every sample
    assert np.all(logs["status"] == 0)
    # sampled-data violation of th^ >= 0 is small (P17(f)): th^ = 0.275^4 = 5.7e-3 at the centre
    assert logs["barrier"].min() > -0.1 * 0.275 ** 4
    x_end = logs["x"][:, -1]
    if solver == "closed_form":
        th_end = 0.275 ** 4 - np.sum((x_end - 0.375) ** 4)
        # the CBF row is active from the start: th^' = -alpha th^ (alpha = 9), so th^ decays as
        # e^{-9 t} toward the boundary of X^_a (not crossing it)
        assert th_end == pytest.approx(0.275 ** 4 * np.exp(-9.0 * 0.25), rel=0.05)
        assert x_end[0] > 0.63 and abs(x_end[1] - 0.40) < 0.01  # near [0.65, 0.40] (R6, spec §7)


def test_tank_oracle_literal_reading_drifts_short_of_the_boundary():
    """P17(c): xi(V) = 0.01 V asks for the minimum effort; the spec's check gives x(0.25) ~ [0.40, 0.24]."""
    logs = _tank_oracle_loop("literal", "closed_form", [0.8, 0.4], t_end=0.25)
    x_end = logs["x"][:, -1]
    np.testing.assert_allclose(x_end, [0.40, 0.24], atol=0.01)
    assert logs["barrier"].min() > 0.9 * 0.275 ** 4  # nowhere near the boundary


def test_position_limit_ecbf_on_a_double_integrator():
    """q'' = u (x = [q, v]), |u| <= 30, nominal PD toward q* = 1.3 past q_max = 1: q stays below q_max.

    Relative degree 2: the exponential CBF h'' + 2 lam h' + lam^2 h >= 0 keeps h >= 0 for the
    continuous closed loop; sampled at 1 ms the overshoot is O(dt^2) (checked <= 1e-4).
    """
    dt = 1e-3
    b = DiagramBuilder()
    from pydrake.systems.primitives import LinearSystem
    plant = b.AddSystem(LinearSystem(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]),
                                     np.eye(2), np.zeros((2, 1))))
    # u_nom = 20 (1.3 - q) - 8 v from a matrix gain
    pd = b.AddSystem(LinearSystem(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[-20.0, -8.0]])))
    off = b.AddSystem(ConstantVectorSource([26.0]))
    from pydrake.systems.primitives import Adder
    add = b.AddSystem(Adder(2, 1))
    bar = cm.PositionLimitBarrier(q_index=0, v_index=1, accel_row=0, bound=1.0, side="upper", rate=8.0)
    filt = b.AddSystem(CbfSafetyFilter([bar], cm.CbfFilterConfig(input_set="box", lower=[-30.0], upper=[30.0]),
                                       num_states=2, num_inputs=1, num_model_rows=1, period=dt,
                                       model=lambda x: (np.zeros(1), np.ones((1, 1)))))
    zoh = b.AddSystem(ZeroOrderHold(dt, 1))
    b.Connect(plant.get_output_port(), pd.get_input_port())
    b.Connect(pd.get_output_port(), add.get_input_port(0))
    b.Connect(off.get_output_port(), add.get_input_port(1))
    b.Connect(add.get_output_port(), filt.GetInputPort("u_nom"))
    b.Connect(plant.get_output_port(), filt.GetInputPort("x"))
    b.Connect(filt.GetOutputPort("u"), zoh.get_input_port())
    b.Connect(zoh.get_output_port(), plant.get_input_port())
    lx = b.AddSystem(VectorLogSink(2, dt))
    lu = b.AddSystem(VectorLogSink(1, dt))
    la = b.AddSystem(VectorLogSink(1, dt))
    lf = b.AddSystem(VectorLogSink(1, dt))
    b.Connect(filt.GetOutputPort("failures"), lf.get_input_port())
    b.Connect(plant.get_output_port(), lx.get_input_port())
    b.Connect(filt.GetOutputPort("u"), lu.get_input_port())
    b.Connect(filt.GetOutputPort("active"), la.get_input_port())
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(3.0)
    ctx = sim.get_context()
    q = lx.FindLog(ctx).data()[0]
    u = lu.FindLog(ctx).data()[0]
    assert q.max() <= 1.0 + 1e-4
    assert q[-1] > 0.99
    assert np.abs(u).max() <= 30.0 + 1e-12
    assert lf.FindLog(ctx).data()[0, -1] == 0
    act = la.FindLog(ctx).data()[0]
    assert 0 < act.mean() < 1  # inactive at the start, active near the limit


def test_clf_cbf_qp_fallback_when_the_cbf_row_is_infeasible():
    """P17(b): a wrong-sign B_hat makes (6.58c) unreachable inside U~: fallback, counted, no raise."""
    b = DiagramBuilder()
    qp = b.AddSystem(ClfCbfQp(cm.tank_clf_cbf_qp_config("literal"), num_states=2, period=0.01))
    for name in ("x", "x_ref", "f_hat", "B_hat"):
        b.ExportInput(qp.GetInputPort(name), name)
    for name in ("u_qp", "status", "failures"):
        b.ExportOutput(qp.GetOutputPort(name), name)
    d = b.Build()
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    d.GetInputPort("x").FixValue(ctx, [0.64, 0.375])        # th^ > 0, close to the boundary
    d.GetInputPort("x_ref").FixValue(ctx, [0.8, 0.4])
    d.GetInputPort("f_hat").FixValue(ctx, [100.0, 0.0])     # a huge outward drift
    d.GetInputPort("B_hat").FixValue(ctx, np.eye(2).reshape(-1))
    u = d.GetOutputPort("u_qp").Eval(ctx)
    assert d.GetOutputPort("status").Eval(ctx)[0] == 1
    # the max-barrier-rate fallback: -U~_r along grad th^ = -(+x1 direction)
    np.testing.assert_allclose(u, [-0.45 / 1.05, 0.0], atol=1e-12)
    sim.AdvanceTo(0.035)
    assert d.GetOutputPort("failures").Eval(ctx)[0] == 4


def test_polytope_qp_matches_clarabel():
    """The exact active set and Drake's Clarabel agree on 7 inputs, 14 rows and a box (feasible
    and empty sets, parallel and opposing rows), to Clarabel's tolerance."""
    rng = np.random.default_rng(0)
    m, q = 7, 14
    lo, hi = -np.ones(m), np.ones(m)
    bars = [cm.StateBoundBarrier(index=0, bound=1.0, alpha=1.0)] * q
    drake = CbfSafetyFilter(bars, cm.CbfFilterConfig(input_set="box", lower=list(lo), upper=list(hi), solver="drake"),
                            num_states=1, num_inputs=m, period=1e-3)
    n_ok = 0
    for k in range(300):
        G = rng.normal(size=(q, m))
        g = G @ rng.uniform(-0.9, 0.9, m) - rng.exponential(0.3, q) * (k % 2) + 0.05 * (1 - k % 2) * rng.normal(size=q)
        if k % 5 == 0:
            G[1], g[1] = -G[0], -g[0] + rng.choice([-0.5, 0.0, 0.5])
        un = 2.0 * rng.normal(size=m)
        ud, okd = drake.solve(un, G, g)
        up, okp = cm.solve_polytope_qp(un, G, g, lo, hi)
        assert okd == okp
        if okp:
            n_ok += 1
            np.testing.assert_allclose(up, ud, atol=1e-6)
            assert np.all(G @ up >= g - 1e-9) and np.all((up >= lo) & (up <= hi))
    assert 100 < n_ok < 300
