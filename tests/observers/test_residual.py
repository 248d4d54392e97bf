"""Inverse-dynamics residual (Sec. 8.2): the PD law, τ = M(q) y + n(q, q̇) (8.9)/(8.20) against
the model's M and C, y recovered from τ, and on a short Drake simulation of the Panda
q̈ = y (8.10) without faults and q̈ − y = δ_y with δ_τ = M(q) δ_y injected (8.13)."""

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, LogVectorOutput

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import ActuatorFaultInjector, FaultProfile, SensorFaultInjector, sinusoid_term, step_term
from dnnism_drake.loops import make_control_plant
from dnnism_drake.observers.residual import AccelerationFromTorque, InverseDynamicsPd, PdAcceleration
from dnnism_drake.observers.residual_math import InverseDynamicsPdConfig, acceleration_from_torque, pd_acceleration
from dnnism_drake.plants.panda import PandaConfig, add_panda
from dnnism_drake.plants.panda.disturbance import add_disturbance_injection

N = 7
Q_STEP = np.array([0.3, 0.2, -0.3, 0.3, 0.2, -0.2, 0.3])   # spec §3.2: q* = q_ready + this


@pytest.fixture(scope="module")
def models():
    return {g: make_control_plant(PandaConfig(gravity=g, collision_geometry=False)) for g in (False, True)}


def _point(seed=0):
    rng = np.random.default_rng(seed)
    q = np.array([0.1, -0.6, 0.2, -2.2, 0.3, 1.7, 0.5]) + rng.uniform(-0.2, 0.2, N)
    return q, rng.uniform(-1.0, 1.0, N), q + rng.uniform(-0.3, 0.3, N)


def _dynamics(plant, q, v):
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    return plant.CalcMassMatrix(ctx), plant.CalcBiasTerm(ctx), plant.CalcGravityGeneralizedForces(ctx)


def test_pd_law_and_its_inverse():
    q, v = np.array([0.1, -0.2]), np.array([0.5, 1.0])
    y = pd_acceleration(q, v, [0.4, 0.0], [0.0, 2.0], [1.0, -1.0], [31.0, 10.0], [2.0, 3.0])
    np.testing.assert_allclose(y, [1.0 + 2.0 * (0.0 - 0.5) + 31.0 * 0.3, -1.0 + 3.0 * 1.0 + 10.0 * 0.2])
    rng = np.random.default_rng(1)
    A = rng.standard_normal((N, N))
    M, n, y = A @ A.T + N * np.eye(N), rng.standard_normal(N), rng.standard_normal(N)
    np.testing.assert_allclose(acceleration_from_torque(M, n, M @ y + n), y, rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="positive definite"):
        acceleration_from_torque(-np.eye(2), np.zeros(2), np.ones(2))


@pytest.mark.parametrize("kwargs, field", [
    (dict(kp=[-1.0]), "kp"), (dict(kd=[1.0, 2.0]), "kd"), (dict(q_des=[0.0, 1.0]), "q_des"),
    (dict(include_gravity="no"), "include_gravity"),
])
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        InverseDynamicsPdConfig(**kwargs).validate(N)


def test_config_from_yaml():
    cfg = yaml_load_typed(schema=InverseDynamicsPdConfig,
                          data="kp: [3]\nkd: [2, 2, 2, 2, 2, 2, 1]\ninclude_gravity: true\n")
    p = cfg.resolve(N)
    np.testing.assert_array_equal(p["kp"], np.full(N, 3.0))
    assert p["kd"][-1] == 1.0 and cfg.include_gravity and np.all(p["q_des"] == 0.0)
    assert InverseDynamicsPdConfig().kp == [31.0] and InverseDynamicsPdConfig().kd == [2.0]   # Sec. 8.4


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("include_gravity", [False, True])
def test_tau_is_the_model_inverse_dynamics_and_y_is_recovered(models, gravity, include_gravity):
    """τ = M(q) y + C(q, q̇) q̇ (− τ_g(q) if the model has gravity and include_gravity), with M,
    C q̇, τ_g from the plant's own CalcMassMatrix / CalcBiasTerm / CalcGravityGeneralizedForces;
    AccelerationFromTorque returns the same y from τ."""
    model = models[gravity]
    q, v, q_des = _point()
    cfg = InverseDynamicsPdConfig(kp=[31.0], kd=[2.0], q_des=q_des.tolist(), include_gravity=include_gravity)
    ctrl = InverseDynamicsPd(model, cfg)
    ctx = ctrl.CreateDefaultContext()
    ctrl.GetInputPort("q").FixValue(ctx, q)
    ctrl.GetInputPort("v").FixValue(ctx, v)
    y = ctrl.GetOutputPort("y").Eval(ctx)
    np.testing.assert_allclose(y, 31.0 * (q_des - q) - 2.0 * v, rtol=0, atol=1e-12)     # q_des from the config
    M, Cv, tau_g = _dynamics(model, q, v)
    assert np.max(np.abs(tau_g)) > (1.0 if gravity else -1.0) and (gravity or not np.any(tau_g))
    tau_expected = M @ y + Cv - (tau_g if include_gravity else 0.0)
    np.testing.assert_allclose(ctrl.GetOutputPort("tau").Eval(ctx), tau_expected, rtol=0, atol=1e-9)
    assert ctrl.gravity_removed == (gravity and not include_gravity)
    rec = AccelerationFromTorque(model, include_gravity=include_gravity)
    rctx = rec.CreateDefaultContext()
    for name, value in (("q_c", q), ("v_c", v), ("tau", tau_expected)):
        rec.GetInputPort(name).FixValue(rctx, value)
    np.testing.assert_allclose(rec.get_output_port(0).Eval(rctx), y, rtol=0, atol=1e-9)


def test_optional_reference_ports_override_the_constants(models):
    q, v, q_des = _point(2)
    pd = PdAcceleration(InverseDynamicsPdConfig(kp=[5.0], kd=[1.0], q_des=[9.0] * N), N)
    ctx = pd.CreateDefaultContext()
    pd.GetInputPort("q").FixValue(ctx, q)
    pd.GetInputPort("v").FixValue(ctx, v)
    np.testing.assert_allclose(pd.get_output_port(0).Eval(ctx), 5.0 * (9.0 - q) - v)
    a_des, v_des = np.linspace(-1, 1, N), np.full(N, 0.5)
    for name, value in (("q_des", q_des), ("v_des", v_des), ("a_des", a_des)):
        pd.GetInputPort(name).FixValue(ctx, value)
    np.testing.assert_allclose(pd.get_output_port(0).Eval(ctx), a_des + (v_des - v) + 5.0 * (q_des - q))
    ctrl = InverseDynamicsPd(models[False])
    names = [ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports())]
    assert names == ["q", "v", "q_des", "v_des", "a_des"]
    assert [ctrl.get_output_port(i).get_name() for i in range(2)] == ["y", "tau"]
    assert all(ctrl.HasDirectFeedthrough(i, o) for i in range(2) for o in range(2))
    with pytest.raises(ConfigError, match="finalized"):
        InverseDynamicsPd(object())


def _panda_loop(delta_y, *, Ts=1e-3, v0=0.5, T=0.06):
    """The Panda (continuous plant, our model) under InverseDynamicsPd with the same model, fed by
    a sampled sensor (period Ts, no noise); δ_τ = M(q) δ_y(t) with the TRUE q (C++
    InverseDynamics at [q; 0], add_disturbance_injection). Logs at the samples."""
    cfg = PandaConfig(collision_geometry=False, effort_limits=False)
    b = DiagramBuilder()
    panda = add_panda(b, cfg)
    model = make_control_plant(cfg)
    ctrl = b.AddSystem(InverseDynamicsPd(model, InverseDynamicsPdConfig(q_des=(panda.q_ready + Q_STEP).tolist())))
    sens = b.AddSystem(SensorFaultInjector(FaultProfile(), period=Ts, size=2 * N))
    demux = b.AddSystem(Demultiplexer([N, N]))
    b.Connect(panda.state_output, sens.get_input_port(0))
    b.Connect(sens.GetOutputPort("y_meas"), demux.get_input_port(0))
    b.Connect(demux.get_output_port(0), ctrl.GetInputPort("q"))
    b.Connect(demux.get_output_port(1), ctrl.GetInputPort("v"))
    b.Connect(ctrl.GetOutputPort("tau"), panda.actuation_input)
    fault = b.AddSystem(ActuatorFaultInjector(delta_y))
    b.Connect(b.AddSystem(ConstantVectorSource(np.zeros(N))).get_output_port(), fault.get_input_port(0))
    add_disturbance_injection(b, panda, fault.GetOutputPort("u_applied"))
    logs = dict(x=LogVectorOutput(panda.state_output, b, Ts), y=LogVectorOutput(ctrl.GetOutputPort("y"), b, Ts))
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    panda.plant.SetVelocities(panda.plant.GetMyMutableContextFromRoot(ctx), np.full(N, v0))
    sim.get_mutable_integrator().set_target_accuracy(1e-9)
    sim.Initialize()
    sim.AdvanceTo(T)
    out = {k: log.FindLog(sim.get_context()) for k, log in logs.items()}
    return out["x"].sample_times(), out["x"].data().T, out["y"].data().T


def test_panda_acceleration_equals_y_plus_the_acceleration_fault():
    """Exact model, q_c = q: the mean plant acceleration over each sample interval,
    (q̇(t_k) − q̇(t_(k−1)))/Ts, equals the y applied on it (8.10) on the healthy joints and
    y + δ_y on the faulty ones (8.12)-(8.13), up to the drift of M⁻¹(q)(M(q_k)y + n_k − n)
    inside an interval, which is first order in Ts: measured max 5.0e-3 rad/s² at Ts = 1 ms and
    2.5e-3 at 0.5 ms (|y| ≈ 10, |q̇| ≈ 0.5 rad/s). A model error would not shrink with Ts; the
    Coriolis term alone is 0.03-0.4 rad/s² here, so a τ without n(q, q̇), or a fault injected
    without M(q), fails."""
    delta_y = FaultProfile(terms=[sinusoid_term([0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0 * math.pi),
                                  step_term([0.0, 0.0, 0.0, 0.0, 0.0, -3.0, 0.0], onset=0.02)])
    worst = {}
    for Ts in (1e-3, 5e-4):
        t, x, y = _panda_loop(delta_y, Ts=Ts)
        fd = np.diff(x[:, N:], axis=0) / Ts            # mean q̈ on [t_(k−1), t_k)
        y_applied = y[1:]                              # the log at t_k holds the y of [t_(k−1), t_k)
        err = fd - y_applied - delta_y.values(t[:-1] + Ts / 2)   # δ_y at the interval midpoints
        keep = np.abs(t[1:] - 0.02) > 1.5 * Ts         # the step's own interval mixes 0 and −3
        worst[Ts] = np.max(np.abs(err[keep]), axis=0)
        assert np.max(np.abs(y_applied)) > 5.0
        assert np.max(worst[Ts]) < 1e-2 * Ts / 1e-3, worst[Ts]
        # the fault is there: ignoring it leaves an error of its size
        assert np.max(np.abs((fd - y_applied)[keep][:, 5])) > 2.9
    ratio = worst[5e-4] / worst[1e-3]
    assert np.all(np.abs(ratio - 0.5) < 0.1), ratio
    # M⁻¹ C q̇ is not negligible at this speed (so the n(q, q̇) term is tested)
    model = make_control_plant(PandaConfig(collision_geometry=False))
    M, Cv, _ = _dynamics(model, x[10, :N], x[10, N:])
    assert np.max(np.abs(np.linalg.solve(M, Cv))) > 0.1
