"""simulate_sampled_loop: one plant under one sampled controller, re-timed samples, clear errors."""

import numpy as np
import pytest
from pydrake.systems.primitives import Sine

from dnnism_drake.control.smc import SmcBaseline
from dnnism_drake.errors import ConfigError
from dnnism_drake.loops import simulate_sampled_loop
from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant, duffing_rhs


def _relay(builder):
    return builder.AddNamedSystem("smc", SmcBaseline([1.0, 1.0], 0.5, 1e-3))


def test_samples_are_on_the_controller_instants_and_match_the_law_and_the_plant():
    h = Sine([0.1], [1.0], [0.0])
    run = simulate_sampled_loop(DuffingPlant(DuffingConfig(x0=[0.2, 0.0])), _relay, [1.0, 0.0], duration=0.5,
                                period=1e-3, disturbance=h, max_step=1e-4, label="relay", params={"rho": 0.5})
    assert run.t.size == 500 and np.allclose(run.t, 1e-3 * np.arange(500))
    np.testing.assert_allclose(run.x[0], [0.2, 0.0])
    sigma = (run.x - [1.0, 0.0]) @ [1.0, 1.0]
    np.testing.assert_allclose(run.sigma, sigma, atol=1e-15)          # σ[k] computed from x(t_k)
    np.testing.assert_array_equal(run.u, -0.5 * np.sign(sigma))       # u[k] = −ρ sign σ[k], held
    # x[k+1] follows from x[k] under the held u[k] (RK2 at 1e-4: a coarse check of the alignment)
    k = 100
    x, dt = run.x[k].copy(), 1e-4
    for i in range(10):
        t = run.t[k] + i * dt
        x = x + dt * duffing_rhs(x + 0.5 * dt * duffing_rhs(x, run.u[k], 0.1 * np.sin(t)), run.u[k],
                                 0.1 * np.sin(t + 0.5 * dt))
    np.testing.assert_allclose(x, run.x[k + 1], atol=1e-9)
    assert run.label == "relay" and run.params == {"rho": 0.5} and run.wall_time_s > 0


@pytest.mark.parametrize("kwargs, needle", [
    (dict(duration=0.0), "duration"),
    (dict(period=-1.0), "period"),
    (dict(max_step=1e-2), "max_step"),
    (dict(integrator="leapfrog"), "integrator"),
    (dict(x_ref=[1.0, 0.0, 0.0]), "x_ref"),
    (dict(integrator="runge_kutta2", fixed_step=False), "fixed_step"),
])
def test_bad_arguments_name_the_field(kwargs, needle):
    args = dict(x_ref=[1.0, 0.0], duration=0.01, period=1e-3) | kwargs
    with pytest.raises(ConfigError, match=needle):
        simulate_sampled_loop(DuffingPlant(DuffingConfig()), _relay, args.pop("x_ref"), **args)
