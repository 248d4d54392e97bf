"""The double tank (6.59): numerics, ports, Torricelli draining and the steady levels."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.plants.double_tank import (DoubleTankConfig, DoubleTankPlant, double_tank_drift,
                                             double_tank_equilibrium, double_tank_input_matrix,
                                             double_tank_rhs)

P = DoubleTankConfig()


def test_parameters_and_input_matrix_of_sec_6_3_4():
    assert (P.S1, P.S2, P.a1, P.a2, P.g) == (0.017, 0.031, 0.007, 0.007, 9.81)
    B = double_tank_input_matrix()
    np.testing.assert_allclose(np.diag(B), [58.8235294, 32.2580645], rtol=1e-7)  # γ̄ = 58.82, γ = 32.26
    assert B[0, 1] == B[1, 0] == 0.0


def test_drift_is_torricelli_and_clamps_negative_levels():
    x = np.array([0.3, 0.2])
    q = np.sqrt(2 * 9.81 * x)
    np.testing.assert_allclose(double_tank_drift(x), [(-0.007 * q[0] + 0.007 * q[1]) / 0.017,
                                                      -0.007 * q[1] / 0.031], rtol=1e-14)
    np.testing.assert_array_equal(double_tank_drift([-0.1, -0.2]), [0.0, 0.0])  # √max(x, 0)
    assert np.all(np.isfinite(double_tank_drift([-1.0, 0.5])))
    u, h = np.array([0.01, -0.02]), np.array([0.03, 0.04])
    np.testing.assert_allclose(double_tank_rhs(x, u, h), double_tank_drift(x) + double_tank_input_matrix() @ u + h)


@pytest.mark.parametrize("name", ["S1", "S2", "a1", "a2", "g"])
def test_non_positive_parameters_raise_naming_the_field(name):
    with pytest.raises(ConfigError, match=name):
        DoubleTankConfig(**{name: 0.0}).validate()
    with pytest.raises(ConfigError, match=name):
        DoubleTankPlant(DoubleTankConfig(**{name: -1.0}))


def test_yaml_round_trip():
    cfg = DoubleTankConfig(S1=0.02, x0=[0.1, 0.2])
    assert load_config(DoubleTankConfig, data=dump_config(cfg)) == cfg


def test_ports_and_derivatives():
    plant = DoubleTankPlant()
    assert plant.GetInputPort("u").size() == 2 and plant.GetInputPort("h").size() == 2
    assert plant.GetOutputPort("x").size() == 2
    for i in range(plant.num_input_ports()):
        assert not plant.HasDirectFeedthrough(i, 0)
    ctx = plant.CreateDefaultContext()
    np.testing.assert_array_equal(ctx.get_continuous_state_vector().CopyToVector(), [0.375, 0.375])
    rng = np.random.default_rng(2)
    for _ in range(10):
        x, u, h = rng.uniform(-0.1, 0.8, 2), rng.normal(0, 0.01, 2), rng.normal(0, 0.02, 2)
        plant.set_state(ctx, x)
        plant.GetInputPort("u").FixValue(ctx, u)
        plant.GetInputPort("h").FixValue(ctx, h)
        np.testing.assert_allclose(plant.EvalTimeDerivatives(ctx).CopyToVector(), double_tank_rhs(x, u, h),
                                   rtol=1e-13, atol=1e-15)
    ctx2 = plant.CreateDefaultContext()  # h unconnected -> zero
    plant.GetInputPort("u").FixValue(ctx2, [0.0, 0.0])
    np.testing.assert_allclose(plant.EvalTimeDerivatives(ctx2).CopyToVector(), double_tank_drift([0.375, 0.375]))


def _simulate(u, x0, T):
    builder = DiagramBuilder()
    plant = builder.AddSystem(DoubleTankPlant(DoubleTankConfig(x0=list(x0))))
    src = builder.AddSystem(ConstantVectorSource(np.asarray(u, float)))
    builder.Connect(src.get_output_port(), plant.GetInputPort("u"))
    sim = Simulator(builder.Build())
    sim.get_mutable_integrator().set_target_accuracy(1e-9)
    sim.AdvanceTo(T)
    return sim.get_context().get_continuous_state_vector().CopyToVector()


def test_tank_2_drains_as_torricelli_predicts():
    # u = 0: d√x2/dt = −(a2/S2) √(2g) / 2, so √x2(t) = √x2(0) − k t (exact, until empty)
    x0, T = np.array([0.3, 0.5]), 0.6
    k = (0.007 / 0.031) * math.sqrt(2 * 9.81) / 2
    xT = _simulate([0.0, 0.0], x0, T)
    assert xT[1] == pytest.approx((math.sqrt(0.5) - k * T) ** 2, rel=1e-5)


def test_constant_inflow_reaches_the_steady_levels():
    u = np.array([0.004, 0.006])
    x_eq = double_tank_equilibrium(u)
    np.testing.assert_allclose(double_tank_rhs(x_eq, u), [0.0, 0.0], atol=1e-12)
    xT = _simulate(u, [0.375, 0.375], 30.0)
    np.testing.assert_allclose(xT, x_eq, rtol=1e-4)
    with pytest.raises(ConfigError, match="steady state"):
        double_tank_equilibrium([0.0, -1.0])
