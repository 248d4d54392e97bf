"""Switching laws (5.44), (2.5), (5.70) and the average-control filter (5.67)-(5.68)."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dnnism_drake.control.switching import AverageControlFilter, DiscontinuousControl
from dnnism_drake.control.switching_math import (
    SwitchingConfig,
    boundary_layer,
    lowpass_factor,
    lowpass_step,
    sign_law,
    switching_law,
    unit_vector,
)
from dnnism_drake.errors import ConfigError


def test_unit_vector_norm_and_lyapunov_identity():
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = rng.normal(size=rng.integers(1, 8)) * 10.0 ** rng.uniform(-6, 2)
        rho = rng.uniform(0.01, 5.0)
        ur = unit_vector(s, rho)
        assert np.linalg.norm(ur) == pytest.approx(rho, rel=1e-12)          # ||u_r|| = rho
        assert s @ ur == pytest.approx(-rho * np.linalg.norm(s), rel=1e-12)  # sigma^T u_r = -rho ||sigma||


def test_laws_at_sigma_zero_are_zero():
    z = np.zeros(3)
    for law in ("unit_vector", "sign", "boundary_layer"):
        np.testing.assert_array_equal(switching_law(law, z, 2.0, eps_bl=1e-3), z)   # P25


def test_sign_and_boundary_layer():
    np.testing.assert_array_equal(sign_law([0.3, -1e-9, 0.0], 0.5), [-0.5, 0.5, 0.0])
    s = np.array([3.0, 4.0])
    np.testing.assert_allclose(boundary_layer(s, 2.0, 1.0), -2.0 * s / 6.0)
    # the boundary layer tends to the unit vector when ||sigma|| >> eps_bl
    np.testing.assert_allclose(boundary_layer(1e6 * s, 2.0, 1e-3), unit_vector(s, 2.0), rtol=1e-8)


def test_exact_filter_step_response():
    Ts, mu = 1e-3, 0.01
    u, out = np.zeros(1), []
    for _ in range(100):
        u = lowpass_step(u, [1.0], Ts, mu)
        out.append(u[0])
    t = Ts * np.arange(1, 101)
    np.testing.assert_allclose(out, 1.0 - np.exp(-t / mu), rtol=0, atol=1e-14)   # (2.76)
    assert lowpass_factor(Ts, mu) == pytest.approx(math.exp(-0.1))


def test_filter_leafsystem_step_response_and_no_feedthrough():
    Ts, mu = 1e-3, 0.01
    b = DiagramBuilder()
    f = b.AddSystem(AverageControlFilter(mu, period=Ts, num_inputs=2))
    src = b.AddSystem(ConstantVectorSource(np.array([1.0, -2.0])))
    b.Connect(src.get_output_port(), f.GetInputPort("u_r"))
    log = LogVectorOutput(f.GetOutputPort("u_av"), b, Ts)
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.05)
    lg = log.FindLog(sim.get_context())
    t, y = lg.sample_times(), lg.data()
    # a sink publishing at t_k reads the state before the update: the exact solution at t_k
    np.testing.assert_allclose(y[0], 1.0 - np.exp(-t / mu), atol=1e-12)
    np.testing.assert_allclose(y[1], -2.0 * (1.0 - np.exp(-t / mu)), atol=1e-12)
    assert not f.HasAnyDirectFeedthrough()
    look = AverageControlFilter(mu, period=Ts, lookahead=True)
    assert look.HasDirectFeedthrough(0, 0)


def test_discontinuous_control_block():
    b = DiagramBuilder()
    d = b.AddSystem(DiscontinuousControl(SwitchingConfig(law="unit_vector"), num_inputs=2))
    s = b.AddSystem(ConstantVectorSource(np.array([3.0, 4.0])))
    r = b.AddSystem(ConstantVectorSource(np.array([0.5])))
    b.Connect(s.get_output_port(), d.GetInputPort("sigma"))
    b.Connect(r.get_output_port(), d.GetInputPort("rho"))
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    y = d.GetOutputPort("u_r").Eval(d.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(y, [-0.3, -0.4])


@pytest.mark.parametrize("kw, field", [(dict(law="relay"), "law"), (dict(eps_bl=0.0), "eps_bl"),
                                       (dict(mu=-1.0), "mu")])
def test_config_errors(kw, field):
    with pytest.raises(ConfigError, match=field):
        SwitchingConfig(**kw).validate()
    with pytest.raises(ConfigError, match="mu"):
        AverageControlFilter(0.0)
