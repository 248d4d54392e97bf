"""Levant's sampled robust exact differentiator: the law, its exactness on polynomials, the
asymptotic accuracy |z_i − f^{(i)}| ≤ μ_i L Ts^{k−i+1} (constants measured), the LeafSystem.

Measured on f = sin t, L = 1 (= max |f^{(k+1)}|), error after convergence (t ≥ 6 s):
order 1 (Ts = 4, 2, 1 ms): |z0 − f| ≈ 5.1-5.7 L Ts², |z1 − f'| ≈ 3.5-3.6 L Ts;
order 2 (Ts = 8, 4, 2 ms): |z0 − f| ≈ 7-9.6 L Ts³, |z1 − f'| ≈ 5.7-7.1 L Ts², |z2 − f''| ≈ 3.7-4.3 L Ts;
order 2 with plain Euler (no Taylor term): |z1 − f'| ≈ 0.5 Ts |f''| = O(Ts).
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Sine

from dnnism_drake.control.differentiator import LevantDifferentiator
from dnnism_drake.control.differentiator_math import (LevantDifferentiatorConfig, levant_initial_state,
                                                      levant_rates, levant_step, standard_lambdas)
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config


def test_lambdas_and_rates_by_hand():
    assert standard_lambdas(1) == (1.1, 1.5) and standard_lambdas(2) == (1.1, 1.5, 2.0)
    with pytest.raises(ConfigError, match="order"):
        standard_lambdas(3)
    # order 1, L = 4: v0 = −1.5·2·|0.25|^{1/2} + 0.3 = −1.2, v1 = −1.1·4·sign(z1 − v0) = −4.4
    v = levant_rates([[0.25], [0.3]], [0.0], 4.0, (1.1, 1.5))
    np.testing.assert_allclose(v[:, 0], [-1.2, -4.4], atol=1e-15)
    # order 2, L = 8: v0 = −2·2·|−0.125|^{2/3}·(−1) + 1 = 2; v1 = −1.5·√8·|z1 − v0|^{1/2} sign + z2
    z = np.array([[-0.125], [1.0], [0.5]])
    v = levant_rates(z, [0.0], 8.0, (1.1, 1.5, 2.0))
    v1 = -1.5 * math.sqrt(8.0) * math.sqrt(1.0) * (-1.0) + 0.5
    np.testing.assert_allclose(v[:, 0], [2.0, v1, -1.1 * 8.0 * np.sign(0.5 - v1)], atol=1e-14)
    zn = levant_step(z, [0.0], 8.0, 0.1, (1.1, 1.5, 2.0))
    np.testing.assert_allclose(zn[:, 0], z[:, 0] + 0.1 * v[:, 0] + [0.005 * 0.5, 0.0, 0.0], atol=1e-15)
    zn = levant_step(z, [0.0], 8.0, 0.1, (1.1, 1.5, 2.0), taylor_terms=False)
    np.testing.assert_allclose(zn[:, 0], z[:, 0] + 0.1 * v[:, 0], atol=1e-15)


@pytest.mark.parametrize("order", [1, 2])
def test_a_polynomial_of_degree_k_is_an_exact_fixed_point(order):
    """f = a + b t (+ c t²/2): with z on the polynomial, every step stays on it exactly
    (f^{(k+1)} = 0, so an exact differentiator must not move away). Dyadic numbers keep the
    arithmetic exact: with round-off, z_0 − f = ±1e-17 would switch sign() and kick z_k by
    λ_0 L Ts (the sliding mode then corrects it; that is not what this test checks)."""
    a, b, c, Ts = 0.25, -1.5, 2.5, 1.0 / 64.0
    poly = [lambda t: a + b * t + c * t * t / 2, lambda t: b + c * t, lambda t: c]
    if order == 1:
        poly = [lambda t: a + b * t, lambda t: b]
    z = np.array([[p(0.0)] for p in poly])
    for k in range(200):
        z = levant_step(z, [poly[0](k * Ts)], 1.0, Ts, standard_lambdas(order))
        np.testing.assert_array_equal(z[:, 0], [p((k + 1) * Ts) for p in poly])


def _sine_errors(order, Ts, *, T=10.0, t0=6.0, L=1.0, amp=1.0, taylor=True):
    n = int(round(T / Ts))
    t = np.arange(n) * Ts
    f = amp * np.sin(t)
    lam = standard_lambdas(order)
    z = levant_initial_state(f[0], order)
    Z = np.empty((n, order + 1))
    for k in range(n):
        Z[k] = z[:, 0]
        z = levant_step(z, f[k:k + 1], L, Ts, lam, taylor_terms=taylor)
    m = t >= t0
    return [float(np.max(np.abs(Z[m, i] - amp * np.sin(t[m] + i * math.pi / 2)))) for i in range(order + 1)]


def test_first_order_accuracy_scales_with_ts():
    """Order 1: |z1 − f'| ≤ μ1 L Ts, |z0 − f| ≤ μ0 L Ts² (Levant 2003): halving Ts halves / quarters."""
    e = {Ts: _sine_errors(1, Ts) for Ts in (4e-3, 2e-3, 1e-3)}
    for big, small in ((4e-3, 2e-3), (2e-3, 1e-3)):
        assert 1.6 <= e[big][1] / e[small][1] <= 2.5, e
        assert 2.5 <= e[big][0] / e[small][0] <= 6.0, e
    mu1 = [e[Ts][1] / Ts for Ts in e]
    mu0 = [e[Ts][0] / Ts ** 2 for Ts in e]
    assert all(2.5 <= m <= 5.0 for m in mu1), mu1   # measured ≈ 3.5-3.6
    assert all(3.0 <= m <= 8.0 for m in mu0), mu0   # measured ≈ 5.1-5.7


def test_second_order_accuracy_first_derivative_is_order_ts_squared():
    """Order 2: |z1 − f'| ≤ μ1 L Ts² (the issue's "O(L Ts²) for the first derivative" is this
    differentiator's), |z2 − f''| ≤ μ2 L Ts; plain Euler loses the Ts² (z1 lags Ts/2)."""
    e = {Ts: _sine_errors(2, Ts) for Ts in (8e-3, 4e-3, 2e-3)}
    for big, small in ((8e-3, 4e-3), (4e-3, 2e-3)):
        assert 3.0 <= e[big][1] / e[small][1] <= 5.5, e
        assert 1.6 <= e[big][2] / e[small][2] <= 2.5, e
    mu1 = [e[Ts][1] / Ts ** 2 for Ts in e]
    mu2 = [e[Ts][2] / Ts for Ts in e]
    assert all(4.0 <= m <= 10.0 for m in mu1), mu1  # measured ≈ 5.7-7.1
    assert all(2.5 <= m <= 6.0 for m in mu2), mu2   # measured ≈ 3.7-4.3
    euler = _sine_errors(2, 4e-3, taylor=False)
    assert euler[1] == pytest.approx(0.5 * 4e-3, rel=0.1)  # (Ts/2)|f''|, 20x the proper form's


def test_homogeneity_in_the_signal_amplitude():
    """f → a f with L → a L scales every z_i by a (the differentiator is homogeneous)."""
    e1 = _sine_errors(2, 4e-3, T=3.0, t0=1.0)
    e3 = _sine_errors(2, 4e-3, T=3.0, t0=1.0, L=3.0, amp=3.0)
    np.testing.assert_allclose(np.array(e3), 3.0 * np.array(e1), rtol=1e-9)


@pytest.mark.parametrize("changes, name", [
    (dict(order=3), "order"), (dict(order=0), "order"), (dict(L=0.0), "L"), (dict(L=math.nan), "L"),
    (dict(period=-1.0), "period"), (dict(size=0), "size"), (dict(lambdas=[1.0]), "lambdas"),
    (dict(lambdas=[1.1, -1.5]), "lambdas"),
])
def test_config_validation_names_the_field(changes, name):
    cfg = LevantDifferentiatorConfig(L=1.0, period=1e-3)
    cfg.validate()
    for key, value in changes.items():
        setattr(cfg, key, value)
    with pytest.raises(ConfigError, match=rf"LevantDifferentiatorConfig[.:] ?{name}"):
        cfg.validate()
    assert load_config(LevantDifferentiatorConfig, data=dump_config(LevantDifferentiatorConfig(order=2, L=2.0,
                                                                                              period=0.1))).order == 2


@pytest.mark.parametrize("order", [1, 2])
def test_leaf_system_reproduces_the_numpy_recursion(order):
    Ts, N = 1e-3, 4000
    amps, freqs, phases = np.array([1.0, 0.5]), np.array([1.0, 2.0]), np.array([0.5, 1.0])  # f(0) != 0
    b = DiagramBuilder()
    src = b.AddSystem(Sine(amps, freqs, phases))
    dif = b.AddSystem(LevantDifferentiator(order, 4.0, Ts, 2))
    b.Connect(src.get_output_port(0), dif.get_input_port())
    names = ["f_hat", "df_hat", "ddf_hat"][:order + 1]
    assert [dif.get_output_port(i).get_name() for i in range(dif.num_output_ports())] == names
    assert not any(dif.HasDirectFeedthrough(0, j) for j in range(order + 1))
    sim = Simulator(b.Build())
    sim.AdvanceTo((N - 0.5) * Ts)  # the samples at 0, Ts, ..., (N − 1) Ts
    ctx = dif.GetMyContextFromRoot(sim.get_context())
    got = np.stack([dif.GetOutputPort(nm).Eval(ctx) for nm in names])
    # per component, an independent scalar differentiator
    for c in range(2):
        f = amps[c] * np.sin(freqs[c] * Ts * np.arange(N) + phases[c])
        z = levant_initial_state(f[0], order)
        for k in range(N):
            z = levant_step(z, f[k:k + 1], 4.0, Ts, standard_lambdas(order))
        np.testing.assert_allclose(got[:, c], z[:, 0], rtol=0, atol=1e-12)
        # and it differentiates: the estimate of f'(t_N) (L = 4 bounds |f^{(k+1)}| of both)
        assert abs(got[1, c] - amps[c] * freqs[c] * math.cos(freqs[c] * N * Ts + phases[c])) < 0.05
    with pytest.raises(ConfigError, match="order"):
        LevantDifferentiator(3, 1.0, 1e-3, 1)
