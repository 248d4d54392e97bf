"""The Duffing oscillator (2.3): pure numerics, the LeafSystem's ports, and its physics."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.plants.duffing import (DuffingConfig, DuffingPlant, duffing_drift, duffing_f2,
                                         duffing_rhs)


def test_drift_matches_2_3_and_the_reduced_form():
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.uniform(-2, 2, 2)
        eta = rng.uniform(0, 2)
        u, h = rng.normal(size=2)
        f = duffing_drift(x, eta)
        np.testing.assert_allclose(f, [x[1], x[0] * (1 - x[0] ** 2) - eta * x[1]], rtol=1e-15)
        np.testing.assert_allclose(duffing_rhs(x, u, h, eta), f + [0.0, u + h], rtol=1e-15)
        assert duffing_f2(x, eta) == pytest.approx(f[1], rel=1e-14)  # f1 = x2 is known (5.1)


def test_unforced_equilibria_are_the_double_well():
    for x1 in (-1.0, 0.0, 1.0):
        np.testing.assert_array_equal(duffing_drift([x1, 0.0]), [0.0, 0.0])
    # linearisation: x1 = ±1 stable (eig real parts < 0 with damping), 0 unstable (saddle)
    for x1, stable in ((-1.0, True), (0.0, False), (1.0, True)):
        J = np.array([[0.0, 1.0], [1 - 3 * x1 ** 2, -1.0]])
        assert (np.max(np.linalg.eigvals(J).real) < 0) == stable


def test_config_validation_and_yaml_round_trip():
    with pytest.raises(ConfigError, match="eta_d"):
        DuffingConfig(eta_d=-0.1).validate()
    with pytest.raises(ConfigError, match="x0"):
        DuffingConfig(x0=[0.0, 0.0, 1.0]).validate()
    with pytest.raises(ConfigError, match="eta_d"):
        DuffingPlant(DuffingConfig(eta_d=float("inf")))
    cfg = DuffingConfig(eta_d=0.5, x0=[-1.0, 0.25])
    back = load_config(DuffingConfig, data=dump_config(cfg))
    assert back == cfg


def test_ports_sizes_and_no_feedthrough():
    plant = DuffingPlant()
    assert [plant.get_input_port(i).get_name() for i in range(plant.num_input_ports())] == ["u", "h"]
    assert plant.GetInputPort("u").size() == 1 and plant.GetInputPort("h").size() == 1
    assert plant.GetOutputPort("x").size() == 2
    assert plant.num_continuous_states() == 2
    for i in range(plant.num_input_ports()):
        assert not plant.HasDirectFeedthrough(i, 0)


def test_derivatives_equal_the_pure_function():
    plant = DuffingPlant(DuffingConfig(eta_d=0.7))
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = rng.uniform(-2, 2, 2)
        u, h = rng.normal(size=2)
        plant.set_state(ctx, x)
        plant.GetInputPort("u").FixValue(ctx, [u])
        plant.GetInputPort("h").FixValue(ctx, [h])
        xd = plant.EvalTimeDerivatives(ctx).CopyToVector()
        np.testing.assert_allclose(xd, duffing_rhs(x, u, h, 0.7), rtol=1e-14, atol=1e-15)
        np.testing.assert_array_equal(plant.GetOutputPort("x").Eval(ctx), x)


def test_unconnected_h_is_zero_and_default_state_comes_from_config():
    plant = DuffingPlant(DuffingConfig(x0=[0.3, -0.2]))
    ctx = plant.CreateDefaultContext()
    np.testing.assert_array_equal(ctx.get_continuous_state_vector().CopyToVector(), [0.3, -0.2])
    plant.GetInputPort("u").FixValue(ctx, [0.5])
    np.testing.assert_allclose(plant.EvalTimeDerivatives(ctx).CopyToVector(),
                               duffing_rhs([0.3, -0.2], 0.5, 0.0))
    with pytest.raises(ConfigError, match="size 3"):
        plant.set_state(ctx, [1.0, 2.0, 3.0])


def _simulate_unforced(eta_d, x0, T):
    builder = DiagramBuilder()
    plant = builder.AddSystem(DuffingPlant(DuffingConfig(eta_d=eta_d, x0=list(x0))))
    zero = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(zero.get_output_port(), plant.GetInputPort("u"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.get_mutable_integrator().set_target_accuracy(1e-9)
    sim.AdvanceTo(T)
    return plant.GetOutputPort("x").Eval(plant.GetMyContextFromRoot(sim.get_context()))


def _energy(x):
    # E = x2²/2 + V(x1), V = −x1²/2 + x1⁴/4 (the double-well potential of (2.3)); Ė = −η_d x2²
    return 0.5 * x[1] ** 2 - 0.5 * x[0] ** 2 + 0.25 * x[0] ** 4


def test_undamped_oscillator_conserves_energy():
    x0 = np.array([0.5, 0.3])
    xT = _simulate_unforced(0.0, x0, 5.0)
    assert _energy(xT) == pytest.approx(_energy(x0), abs=1e-6)
    assert not np.allclose(xT, x0, atol=1e-2)  # it did move


def test_damped_oscillator_settles_in_a_well():
    xT = _simulate_unforced(1.0, [0.5, 0.3], 30.0)
    np.testing.assert_allclose(xT, [1.0, 0.0], atol=1e-4)
    xT = _simulate_unforced(1.0, [-0.5, -0.3], 30.0)
    np.testing.assert_allclose(xT, [-1.0, 0.0], atol=1e-4)
