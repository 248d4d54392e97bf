"""The experiment kit of dnnism_drake.loops: generic DNN-ISM loops, re-timed logs, Panda loops."""

import numpy as np
import pytest
from pydrake.systems.framework import BasicVector, ContinuousStateIndex, LeafSystem

from dnnism_drake.control.dnn_ism_math import duffing_config, panda_sim_config
from dnnism_drake.control.sources import PiecewiseConstant, SinusoidalTrajectory
from dnnism_drake.errors import ConfigError
from dnnism_drake.loops import (SimulationConfig, build_dnn_ism_loop, build_panda_dnn_ism, diverged,
                                sample_times, simulate_loop)
from dnnism_drake.plants.duffing import DuffingPlant

RK2 = SimulationConfig(integrator="runge_kutta2")


class SecondOrderPlant(LeafSystem):
    """q̈ = −a sin q − b q̇ + u: a pendulum (a > 0), or a double integrator (a = b = 0).
    Ports: input ``u`` (1), state output ``x`` = [q, q̇]."""

    def __init__(self, a: float = 0.0, b: float = 0.0):
        super().__init__()
        self._a, self._b = float(a), float(b)
        self.DeclareContinuousState(BasicVector(np.zeros(2)), 1, 1, 0)
        self._u = self.DeclareVectorInputPort("u", 1)
        self.DeclareStateOutputPort("x", ContinuousStateIndex(0))

    def DoCalcTimeDerivatives(self, context, derivatives):
        q, v = context.get_continuous_state_vector().CopyToVector()
        u = self._u.Eval(context)[0]
        derivatives.get_mutable_vector().SetFromVector([v, -self._a * np.sin(q) - self._b * v + u])


def _smooth_reference():
    from pydrake.trajectories import PiecewisePolynomial

    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        [0.0, 0.5, 1.0, 1.5, 2.0], np.array([[0.2, 0.6, 0.1, -0.3, 0.2]]), np.zeros(1), np.zeros(1))


# ----------------------------------------------------------------------------- re-timing
def test_sample_times_of_publishes():
    Ts = 1e-3
    np.testing.assert_array_equal(sample_times([0.0, 1e-3, 2e-3], Ts), [-1e-3, 0.0, 1e-3])
    # a log period off the sample grid reads the last update strictly before the publish
    np.testing.assert_allclose(sample_times([0.8e-3, 1.6e-3, 2.0e-3, 2.4e-3], Ts), [0.0, 1e-3, 1e-3, 2e-3])


def test_controller_logs_are_on_their_sample_times():
    """On a double integrator q̈ = u the plant's velocity gain over [t_k, t_k+1) is exactly
    Ts u_k: so the u logged at t_k must be the input held on [t_k, t_k+1), and σ at t = 0
    must be σ(t0) = 0 (P2). A log one sample late fails both."""
    Ts = 1e-3
    loop = build_dnn_ism_loop(SecondOrderPlant(), duffing_config(period=Ts), SinusoidalTrajectory(
        offset=(0.1,), amplitude=(0.5,), frequency=(4.0,), phase=(0.3,)), log_period=2.5 * Ts)
    run = simulate_loop(loop, 0.4, RK2, x0=[0.0, 0.0])
    u = run.sig["u"][:, 0]
    assert run.tc[0] == 0.0 and run.sig["sigma"][0, 0] == 0.0
    np.testing.assert_allclose(run.tc, run.t[:run.tc.size], atol=1e-12)
    dv = np.diff(run.x[:, 1]) / Ts
    k = min(dv.size, u.size)
    np.testing.assert_allclose(u[:k], dv[:k], rtol=1e-8, atol=1e-9)
    assert np.max(np.abs(u[1:k] - dv[:k - 1])) > 1e-3  # a shifted log would not match
    assert np.max(np.abs(run.sig["sigma"][1:])) > 0  # σ itself moves after t0
    # the plot-rate log (period 2.5 Ts, off the grid) holds the full-rate samples of its times
    idx = np.rint(run.t_log / Ts).astype(int)
    np.testing.assert_allclose(run.t_log, idx * Ts, atol=1e-12)
    np.testing.assert_array_equal(run.log["u"][:, 0], u[idx])
    np.testing.assert_array_equal(run.log["sigma"], run.sig["sigma"][idx])


# ----------------------------------------------------------------------------- generic loops
def test_generic_loop_equals_the_hand_built_duffing_experiment():
    """The library loop (Duffing plant, piecewise-constant reference, h on the plant's input)
    reproduces the hand-wired diagram of ``duffing-dnn-ism`` to the last digit."""
    from dnnism_drake.diagrams import duffing_dnn_ism as D

    cfg = D.DuffingDnnIsmConfig(duration=0.5, controller=duffing_config())
    ref = D.simulate(cfg)
    plant = DuffingPlant(cfg.plant)
    y_steps = [[v[0]] for v in cfg.reference_values]
    loop = build_dnn_ism_loop(plant, cfg.controller, PiecewiseConstant(cfg.reference_times, y_steps),
                              disturbance=SinusoidalTrajectory((0.0,), (cfg.h_amplitude,), (cfg.h_frequency,),
                                                               (cfg.h_phase,)),
                              disturbance_port=plant.GetInputPort("h"))
    run = simulate_loop(loop, cfg.duration, SimulationConfig(integrator=cfg.integrator, step=cfg.max_step))
    n = ref.t.size
    assert n > 4000 and run.failure is None
    np.testing.assert_array_equal(run.t[:n], ref.t)
    np.testing.assert_array_equal(run.x[:n], ref.x)
    for name in ("u", "sigma", "rho"):
        np.testing.assert_array_equal(run.sig[name][:n], ref.sig[name])
    np.testing.assert_array_equal(np.column_stack([run.q_ref, run.qd_ref])[:n], ref.x_ref)


@pytest.mark.parametrize("amplitude, rejected", [(0.1, True), (0.3, False)])
def test_duffing_loop_rejects_a_matched_disturbance_below_the_gain(amplitude, rejected):
    """ISM on the Duffing plant from x(0) = x*(0): with |h| <= ρ1 (0.1 <= 0.11) σ stays at the
    O(Ts) level and x1 on the set point; with |h| = 0.3 > ρ the reaching condition fails and
    both grow by orders of magnitude (so the bounds below can fail)."""
    plant = DuffingPlant()
    loop = build_dnn_ism_loop(plant, duffing_config(period=1e-3), PiecewiseConstant([0.0], [[1.0]]),
                              disturbance=SinusoidalTrajectory((0.0,), (amplitude,), (3.0,), (0.0,)),
                              disturbance_port=plant.GetInputPort("h"))
    run = simulate_loop(loop, 2.0, RK2, x0=[1.0, 0.0])
    max_sigma = np.max(np.abs(run.sig["sigma"]))
    max_e1 = np.max(run.q_err_norm)
    assert run.failure is None and not diverged(run, 2.0, RK2)
    assert (max_sigma <= 1e-3 and max_e1 <= 1e-4) == rejected, (max_sigma, max_e1)


def test_pendulum_tracks_a_drake_trajectory():
    """A pendulum LeafSystem of the test's own (q̈ = −2 sin q − 0.1 q̇ + u), the Duffing preset
    controller with ρ1 raised above the gravity mismatch (|2 sin q| <= 1.2 on the reference;
    ISM rejects only what ρ dominates), and a PiecewisePolynomial reference (analytic
    derivatives from Drake). With the preset's ρ1 = 0.11 the error is ~10x larger (2.5e-2)."""
    import dataclasses

    traj = _smooth_reference()
    cfg = duffing_config(period=1e-3)
    cfg = dataclasses.replace(cfg, gain=dataclasses.replace(cfg.gain, rho1=1.5))
    loop = build_dnn_ism_loop(SecondOrderPlant(a=2.0, b=0.1), cfg, traj)
    run = simulate_loop(loop, 2.5, RK2, q0=traj.value(0.0).ravel())
    assert run.failure is None
    assert run.sig["sigma"][0, 0] == 0.0
    assert np.max(run.q_err_norm) < 5e-3, np.max(run.q_err_norm)
    assert np.max(np.abs(run.sig["sigma"])) < 5e-3
    assert np.max(np.abs(run.qd_ref)) > 0.5  # the reference moves


def test_generic_builder_errors_name_the_problem():
    with pytest.raises(ConfigError, match="num_states"):
        build_dnn_ism_loop(DuffingPlant(), duffing_config(), PiecewiseConstant([0.0], [[1.0, 0.0]]))
    with pytest.raises(ConfigError, match="disturbance_port"):
        build_dnn_ism_loop(DuffingPlant(), duffing_config(), [1.0], disturbance=[0.1])
    two = LeafSystem()
    two.DeclareVectorInputPort("tau", 1)
    two.DeclareVectorInputPort("h", 1)
    two.DeclareVectorOutputPort("x", 2, lambda context, out: out.SetFromVector(np.zeros(2)))
    with pytest.raises(ConfigError, match="input_port="):
        build_dnn_ism_loop(two, duffing_config(), [1.0])  # tau or h: which one is the control?
    loop = build_dnn_ism_loop(DuffingPlant(), duffing_config(), [1.0])  # "u" by name among u, h
    assert loop.plant.GetInputPort("u").HasValue(loop.plant.GetMyContextFromRoot(loop.diagram.CreateDefaultContext()))


def test_disturbance_reaches_the_plant_input():
    plant = DuffingPlant()
    h = SinusoidalTrajectory((0.05,), (0.1,), (2.0,), (0.0,))
    loop = build_dnn_ism_loop(plant, duffing_config(), [1.0], input_port=plant.GetInputPort("u"),
                              disturbance=h, disturbance_port=plant.GetInputPort("h"))
    ctx = loop.diagram.CreateDefaultContext()
    ctx.SetTime(0.37)
    np.testing.assert_allclose(plant.GetInputPort("h").Eval(plant.GetMyContextFromRoot(ctx)), h.value(0.37),
                               atol=1e-15)


def test_extra_logs_reach_the_loop_run():
    """``extra_logs`` ports are logged at every sample and come back in ``LoopRun.extra``: the
    plant state logged again equals ``LoopRun.x`` sample for sample."""
    plant = DuffingPlant()
    loop = build_dnn_ism_loop(plant, duffing_config(), [1.0], input_port=plant.GetInputPort("u"),
                              extra_logs={"x_again": plant.GetOutputPort("x")})
    run = simulate_loop(loop, 0.01)
    assert set(run.extra) == {"x_again"}
    t, x = run.extra["x_again"]
    assert t.size == run.t.size >= 100
    np.testing.assert_array_equal(t, run.t)
    np.testing.assert_array_equal(x, run.x)
    assert np.abs(x[-1]).max() > 0   # the loop moved


# ----------------------------------------------------------------------------- the Panda
def test_panda_loop_with_a_user_reference():
    """The Ch. 5 Panda loop from public imports with a PiecewisePolynomial q*(t): the run
    starts at q*(0) with σ(t0) = 0 and tracks."""
    from pydrake.trajectories import PiecewisePolynomial

    from dnnism_drake.plants.panda import Q_READY
    from dnnism_drake.plants.panda.references import panda_disturbance
    from dnnism_drake.plants.panda.station import PandaConfig

    knots = np.stack([Q_READY, Q_READY + 0.05, Q_READY], axis=1)
    q_star = PiecewisePolynomial.CubicWithContinuousSecondDerivatives([0.0, 0.2, 0.4], knots, np.zeros(7),
                                                                      np.zeros(7))
    loop = build_panda_dnn_ism(panda_sim_config(period=5e-4),
                               PandaConfig(effort_limits=False, collision_geometry=False), q_star,
                               disturbance=panda_disturbance(), log_applied=True)
    run = simulate_loop(loop, 0.4, SimulationConfig())
    assert run.failure is None
    np.testing.assert_allclose(run.x[0, :7], Q_READY, atol=1e-15)
    np.testing.assert_array_equal(run.x[0, 7:], 0.0)
    assert np.max(np.abs(run.sig["sigma"][0])) == 0.0
    assert np.max(run.q_err_norm) < 1e-2, np.max(run.q_err_norm)
    assert run.tau_applied.shape == (run.t.size, 7)
