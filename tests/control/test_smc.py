"""SmcBaseline (scheme S5): validation, no feedthrough, sampled relay with zero-order hold."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dnnism_drake.control.smc import SmcBaseline, sign0, smc_law, smc_sigma
from dnnism_drake.errors import ConfigError, SimulationError


def test_pure_functions():
    np.testing.assert_array_equal(sign0([-2.0, 0.0, 3.0]), [-1.0, 0.0, 1.0])  # sign(0) = 0
    C = np.array([[1.0, 1.0]])
    np.testing.assert_allclose(smc_sigma(C, [1.0, 0.5], [1.25, 0.0]), [0.25])
    np.testing.assert_array_equal(smc_law([0.25, -1e-12, 0.0], 0.5), [-0.5, 0.5, 0.0])
    np.testing.assert_array_equal(smc_law([1.0, -1.0], [0.2, 0.3]), [-0.2, 0.3])


@pytest.mark.parametrize("kwargs, name", [
    (dict(C=[[1.0, 1.0]], rho=0.0, period=1e-4), "rho"),
    (dict(C=[[1.0, 1.0]], rho=-0.5, period=1e-4), "rho"),
    (dict(C=[[1.0, 1.0]], rho=float("nan"), period=1e-4), "rho"),
    (dict(C=[[1.0, 1.0]], rho=[0.1, 0.2], period=1e-4), "rho"),   # m = 1: one gain
    (dict(C=[[1.0, 1.0]], rho=0.5, period=0.0), "period"),
    (dict(C=[[1.0, 1.0]], rho=0.5, period=-1e-3), "period"),
    (dict(C=[[1.0, 1.0]], rho=0.5, period="fast"), "period"),
    (dict(C=[[1.0, 1.0, 1.0]], rho=0.5, period=1e-4, num_states=2), "C"),
    (dict(C=np.ones((3, 2)), rho=0.5, period=1e-4), "C"),          # m > n
    (dict(C=np.ones((1, 2, 2)), rho=0.5, period=1e-4), "C"),
    (dict(C=[[1.0, np.inf]], rho=0.5, period=1e-4), "C"),
])
def test_constructor_validation_names_the_argument(kwargs, name):
    with pytest.raises(ConfigError, match=rf"SmcBaseline: {name}"):
        SmcBaseline(**kwargs)


def test_ports_and_no_direct_feedthrough():
    smc = SmcBaseline([[1.0, 1.0]], 0.5, 1e-4)
    assert smc.GetInputPort("x").size() == 2 and smc.GetInputPort("x_ref").size() == 2
    assert smc.GetOutputPort("u").size() == 1 and smc.GetOutputPort("sigma").size() == 1
    for i in range(smc.num_input_ports()):
        for o in range(smc.num_output_ports()):
            assert not smc.HasDirectFeedthrough(i, o)
    mimo = SmcBaseline(np.eye(2, 4), [0.1, 0.2], 1e-3)
    assert mimo.GetOutputPort("u").size() == 2 and mimo.GetInputPort("x").size() == 4
    assert not mimo.HasAnyDirectFeedthrough()


def _closed_loop_free(x_value, x_ref, C, rho, period, T):
    """SMC fed by constant x and x_ref; returns the logs of u and sigma at the samples."""
    builder = DiagramBuilder()
    smc = builder.AddSystem(SmcBaseline(C, rho, period))
    x = builder.AddSystem(ConstantVectorSource(np.asarray(x_value, float)))
    r = builder.AddSystem(ConstantVectorSource(np.asarray(x_ref, float)))
    builder.Connect(x.get_output_port(), smc.GetInputPort("x"))
    builder.Connect(r.get_output_port(), smc.GetInputPort("x_ref"))
    lu = LogVectorOutput(smc.GetOutputPort("u"), builder, period / 4)
    ls = LogVectorOutput(smc.GetOutputPort("sigma"), builder, period / 4)
    sim = Simulator(builder.Build())
    sim.AdvanceTo(T)
    ctx = sim.get_context()
    return smc, sim, lu.FindLog(ctx), ls.FindLog(ctx)


def test_relay_value_and_zero_order_hold_between_samples():
    C = np.array([[1.0, 2.0], [0.0, 1.0]])
    smc, sim, lu, ls = _closed_loop_free([1.0, -1.0], [0.5, 0.0], C, [0.3, 0.7], 1e-2, 0.05)
    sigma = C @ np.array([0.5, -1.0])  # = [-1.5, -1.0]
    t = lu.sample_times()
    # the fresh context holds zeros; the first sample is at t = 0 and is held on [0, Ts)
    after = t > 1e-9
    np.testing.assert_allclose(ls.data()[:, after].T, np.tile(sigma, (after.sum(), 1)))
    np.testing.assert_allclose(lu.data()[:, after].T, np.tile([0.3, 0.7], (after.sum(), 1)))
    smc_ctx = smc.GetMyContextFromRoot(sim.get_context())
    np.testing.assert_allclose(smc.GetOutputPort("u").Eval(smc_ctx), -np.array([0.3, 0.7]) * np.sign(sigma))


def test_sign_of_zero_gives_zero_control():
    _, _, lu, ls = _closed_loop_free([1.25, 0.0], [1.25, 0.0], [[1.0, 1.0]], 0.5, 1e-3, 0.01)
    assert np.all(lu.data() == 0.0) and np.all(ls.data() == 0.0)


def test_update_is_periodic_with_the_given_period():
    smc = SmcBaseline([[1.0, 1.0]], 0.5, 2.5e-4)
    attr = smc.GetUniquePeriodicDiscreteUpdateAttribute()
    assert attr.period_sec() == 2.5e-4 and attr.offset_sec() == 0.0


def test_nan_state_raises_simulation_error():
    with pytest.raises(SimulationError, match="non-finite sigma at t = 0"):
        _closed_loop_free([np.nan, 0.0], [0.0, 0.0], [[1.0, 1.0]], 0.5, 1e-3, 0.01)


def test_reaching_time_bound_of_thm_2_1():
    """σ' = d(t) + u on a single integrator x' = u + d, |d| <= F, ρ = F + γ: t_r <= |σ0|/γ (+ Ts)."""
    from pydrake.systems.primitives import Integrator, Adder, Sine

    F, gamma, Ts = 0.4, 0.6, 1e-3
    builder = DiagramBuilder()
    smc = builder.AddSystem(SmcBaseline([[1.0]], F + gamma, Ts))
    plant = builder.AddSystem(Integrator(1))
    d = builder.AddSystem(Sine(F, 3.0, 0.0, 1))
    add = builder.AddSystem(Adder(2, 1))
    ref = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(smc.GetOutputPort("u"), add.get_input_port(0))
    builder.Connect(d.get_output_port(0), add.get_input_port(1))
    builder.Connect(add.get_output_port(), plant.get_input_port())
    builder.Connect(plant.get_output_port(), smc.GetInputPort("x"))
    builder.Connect(ref.get_output_port(), smc.GetInputPort("x_ref"))
    log = LogVectorOutput(plant.get_output_port(), builder, Ts)
    diagram = builder.Build()
    sim = Simulator(diagram)
    sigma0 = 1.2
    plant.set_integral_value(plant.GetMyContextFromRoot(sim.get_mutable_context()), [sigma0])
    sim.get_mutable_integrator().set_maximum_step_size(Ts)
    sim.AdvanceTo(4.0)
    lg = log.FindLog(sim.get_context())
    t, s = lg.sample_times(), lg.data()[0]
    t_r = t[np.argmax(np.abs(s) <= Ts * (F + gamma + F))]
    assert t_r <= sigma0 / gamma + Ts
    late = t > t_r
    assert np.max(np.abs(s[late])) <= Ts * (2 * F + gamma) * 1.01  # practical sliding band
