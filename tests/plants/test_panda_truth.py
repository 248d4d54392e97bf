"""The Panda's truth at logged states (plants/panda/truth.py) is the plant's own dynamics."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.station import PandaConfig, add_panda, set_station_payload
from dnnism_drake.plants.panda.truth import station_true_dynamics_at, true_dynamics_at


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.hstack([rng.uniform(P.Q_MIN, P.Q_MAX, size=(n, 7)), rng.uniform(-1.5, 1.5, size=(n, 7))])


def _station(**kw):
    builder = DiagramBuilder()
    h = add_panda(builder, PandaConfig(collision_geometry=False, effort_limits=False, **kw))
    diagram = builder.Build()
    return diagram, diagram.CreateDefaultContext(), h


def _accelerations(diagram, ctx, h, x, tau):
    """q_ddot of the whole station (its compensation blocks included) at x under torque tau."""
    pc = h.plant.GetMyMutableContextFromRoot(ctx)
    h.plant.SetPositionsAndVelocities(pc, h.model_instance, x)
    port = h.actuation_input
    port.FixValue(diagram.GetMutableSubsystemContext(port.get_system(), ctx), tau)
    return diagram.EvalTimeDerivatives(ctx).CopyToVector()[7:]


@pytest.mark.parametrize("kw", [dict(), dict(gravity=True), dict(gravity=True, gravity_compensation=False),
                                dict(reflected_inertia=False)])
def test_f2_and_B_reproduce_the_station_forward_dynamics(kw):
    """q_ddot = f2 + B tau for any tau, in each gravity/rotor setting of the station."""
    diagram, ctx, h = _station(**kw)
    X = _states(6)
    truth = station_true_dynamics_at(h, X)
    assert truth.f2.shape == (6, 7) and truth.B.shape == (6, 7, 7) and truth.M.shape == (6, 7, 7)
    rng = np.random.default_rng(1)
    for k in range(X.shape[0]):
        tau = rng.normal(scale=5.0, size=7)
        qdd = _accelerations(diagram, ctx, h, X[k], tau)
        np.testing.assert_allclose(truth.f2[k] + truth.B[k] @ tau, qdd, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(truth.B[k] @ truth.M[k], np.eye(7), atol=1e-10)
        assert np.linalg.eigvalsh(0.5 * (truth.B[k] + truth.B[k].T)).min() > 0   # Ass. 5.2


def test_uncompensated_gravity_is_in_f2_only_when_asked():
    _, _, h = _station(gravity=True, gravity_compensation=False)
    X = _states(3, seed=2)
    with_g = true_dynamics_at(h.plant, X, h.model_instance, include_gravity=True)
    without = true_dynamics_at(h.plant, X, h.model_instance, include_gravity=False)
    assert np.max(np.abs(with_g.f2 - without.f2)) > 1.0       # gravity is large
    np.testing.assert_array_equal(with_g.B, without.B)


def test_payload_of_a_run_context_is_used():
    diagram, ctx, h = _station()
    X = _states(2, seed=3)
    default = station_true_dynamics_at(h, X)
    set_station_payload(h, ctx, 3.0, [0.0, 0.0, 0.1])
    loaded = station_true_dynamics_at(h, X, root_context=ctx)
    assert np.max(np.abs(loaded.M - default.M)) > 1e-2
    np.testing.assert_array_equal(station_true_dynamics_at(h, X).M, default.M)   # context not altered


def test_bad_shape_is_a_config_error():
    _, _, h = _station()
    with pytest.raises(ConfigError, match="states has shape"):
        true_dynamics_at(h.plant, np.zeros((3, 13)), h.model_instance)
