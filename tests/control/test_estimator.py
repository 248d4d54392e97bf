"""DNN estimator: adaptation direction (5.45)-(5.49), cotangents, projection bounds (App. A), block."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.control.estimator import DnnEstimator
from dnnism_drake.control.estimator_math import (
    AdaptiveNetwork,
    NetworkConfig,
    drift_cotangent,
    effectiveness_cotangent,
    project_rate_subspace,
    reproject_subspace,
)
from dnnism_drake.control.fused_pair import FusedPair, can_fuse
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.errors import ConfigError
from dnnism_drake.networks import Mlp


def test_effectiveness_cotangent_is_the_gradient_of_sigma_C2_Bhat_un():
    """kron(u_n, C2^T sigma) on vec(B_hat) (column-major) is d(sigma^T C2 B_hat u_n)/d vec(B_hat)."""
    rng = np.random.default_rng(0)
    m = 4
    s, un, C2 = rng.normal(size=m), rng.normal(size=m), np.eye(m) + 0.2 * rng.normal(size=(m, m))
    g = effectiveness_cotangent(s, un, C2)
    b = rng.normal(size=m * m)
    f = lambda v: s @ C2 @ v.reshape((m, m), order="F") @ un   # noqa: E731
    fd = np.array([(f(b + 1e-6 * e) - f(b - 1e-6 * e)) / 2e-6 for e in np.eye(m * m)])
    np.testing.assert_allclose(g, fd, atol=1e-8)
    np.testing.assert_allclose(g, np.kron(un, C2.T @ s))
    C1 = rng.normal(size=(m, 2))
    np.testing.assert_allclose(drift_cotangent(s, C1, C2, True), np.hstack([C1, C2]).T @ s)
    np.testing.assert_allclose(drift_cotangent(s, C1, C2, False), C2.T @ s)


def test_rate_backprop_equals_explicit_jacobians():
    rng = np.random.default_rng(1)
    net = Mlp(4, (5, 6), 4, heads=(2, 2))
    cfg = NetworkConfig(hidden=[5, 6], layer_learning_rates=[1.0, 2.0, 3.0])
    est = AdaptiveNetwork(net, cfg, net.init_params(rng))
    x, g = rng.normal(size=4), rng.normal(size=4)
    np.testing.assert_allclose(est.rate(est.theta0, x, g), est.rate(est.theta0, x, g, explicit=True), atol=1e-12)
    # Gamma_j per layer
    lam = net.jacobians(est.theta0, x)
    ref = np.concatenate([(j + 1.0) * lam[j].T @ g for j in range(3)])
    ref[net.bias_carrier_mask()] = 0.0                 # the structural columns are not adapted (P10)
    np.testing.assert_allclose(est.rate(est.theta0, x, g), ref, atol=1e-12)


def test_subspace_projection_lemma_A1():
    rng = np.random.default_rng(2)
    bound, alpha = 2.0, 0.4
    for _ in range(500):
        a = rng.normal(size=6)
        r = rng.uniform(bound, bound + alpha)
        a *= np.sqrt(r * r - 1.0) / np.linalg.norm(a)          # ||theta_b||^2 = ||a||^2 + 1 = r^2
        tau = rng.normal(size=6)
        p, active = project_rate_subspace(a, tau, bound, alpha, 1.0)
        grad = a / r
        c = min(1.0, (r - bound) / alpha)
        if a @ tau > 0:
            assert active
            np.testing.assert_allclose(grad @ p, (1 - c) * (grad @ tau), atol=1e-12)   # tangency
            assert a @ p <= a @ tau + 1e-12
            assert p @ p <= tau @ tau + 1e-12                                          # Lemma A.1 (2)
        else:
            assert not active and p is tau
    inside = rng.normal(size=6) * 0.1
    assert project_rate_subspace(inside, rng.normal(size=6), bound, alpha, 1.0)[0] is not None
    big = np.full(6, 10.0)
    assert reproject_subspace(big, 3.0, 1.0)
    assert np.sqrt(big @ big + 1.0) == pytest.approx(3.0)


def test_weights_stay_in_the_ball_and_structural_entries_are_fixed():
    """||theta_b|| <= Vbar + alpha over a long adversarial run with projection on."""
    rng = np.random.default_rng(3)
    net = Mlp(3, (8, 8), 2)
    cfg = NetworkConfig(hidden=[8, 8], learning_rate=50.0, bound=3.0)
    est = AdaptiveNetwork(net, cfg, net.init_params(rng))
    theta = est.theta0.copy()
    mask = net.bias_carrier_mask()
    hits = 0
    for _ in range(3000):
        x = rng.normal(size=3)
        theta, active = est.adapt(theta, x, 5.0 * np.sign(net(theta, x)) + rng.normal(size=2), 1e-2)
        hits += active
        assert np.all(est.block_norms(theta) <= est.radius * (1 + 1e-12))
    assert hits > 0
    np.testing.assert_array_equal(theta[mask], est.theta0[mask])   # [0 .. 0 1] columns untouched (P10)
    assert est.norm_ratio(theta) <= 1.0 + 1e-12


def test_fused_pair_equals_two_mlps():
    rng = np.random.default_rng(4)
    for act in ("tanh", "sigmoid"):
        phi = Mlp(5, (6, 7), 5, heads=(2, 3), activation=act)
        psi = Mlp(5, (4, 3), 9, heads=(3, 3, 3), activation=act)
        assert can_fuse(phi, psi)
        tp, ts = phi.init_params(rng), psi.init_params(rng)
        fp = FusedPair(phi, psi)
        fp.pack(tp, ts, out=fp.theta)
        a, b = fp.unpack(fp.theta)
        np.testing.assert_array_equal(a, tp)
        np.testing.assert_array_equal(b, ts)
        x, g = rng.normal(size=5), rng.normal(size=14)
        np.testing.assert_allclose(fp.forward(x), np.concatenate([phi(tp, x), psi(ts, x)]), atol=1e-14)
        fp.vjp(g)
        gp, gs = fp.unpack(fp.grad * fp.mask)
        gp[phi.bias_carrier_mask()] = 0.0
        gs[psi.bias_carrier_mask()] = 0.0
        _, c = phi.forward(tp, x)
        np.testing.assert_allclose(gp, phi.vjp(tp, c, g[:5]), atol=1e-14)
        _, c = psi.forward(ts, x)
        np.testing.assert_allclose(gs, psi.vjp(ts, c, g[5:]), atol=1e-14)
        bn = np.add.reduceat(fp.theta ** 2, fp.block_starts) + fp.block_struct
        nets = (phi, psi)
        for b_, (net, j) in enumerate(zip(fp.block_net, fp.mlp_block)):
            th = (tp, ts)[net][nets[net].projection_blocks()[j]]
            assert bn[b_] == pytest.approx(th @ th, rel=1e-13)
    assert not can_fuse(Mlp(5, (6,), 5), Mlp(5, (6, 6), 4))
    assert not can_fuse(Mlp(5, (6,), 5, adapt_bias_carrier=True), Mlp(5, (6,), 4))


def _estimator_diagram(kind, phase):
    b = DiagramBuilder()
    est = b.AddSystem(DnnEstimator(NetworkConfig(hidden=[6, 6], learning_rate=20.0), kind=kind, num_states=4,
                                   num_inputs=2, period=1e-3, sliding=SlidingConfig()))
    for name, v in (("x", [0.1, -0.2, 0.3, 0.4]), ("sigma", [0.05, -0.02]), ("u_n", [1.0, 2.0]), ("phase", [phase])):
        if est.HasInputPort(name):
            src = b.AddSystem(ConstantVectorSource(np.asarray(v, float)))
            b.Connect(src.get_output_port(), est.GetInputPort(name))
    return est, b.Build()


@pytest.mark.parametrize("kind", ["drift", "effectiveness"])
def test_estimator_block_adapts_in_phase_1_only(kind):
    est, d = _estimator_diagram(kind, 1.0)
    sim = Simulator(d)
    th0 = est.estimator.theta0
    sim.AdvanceTo(0.01)
    ctx = est.GetMyContextFromRoot(sim.get_context())
    th = est.GetOutputPort("theta").Eval(ctx)
    assert np.linalg.norm(th - th0) > 0
    # the first update equals one step of the numerics
    est2, d2 = _estimator_diagram(kind, 1.0)
    sim2 = Simulator(d2)
    sim2.AdvanceTo(1e-3 * 0.5)
    th1 = est2.GetOutputPort("theta").Eval(est2.GetMyContextFromRoot(sim2.get_context()))
    g = est2.cotangent(np.array([0.05, -0.02]), np.array([1.0, 2.0]))
    ref, _ = est2.estimator.adapt(th0, np.array([0.1, -0.2, 0.3, 0.4]), g, 1e-3)
    np.testing.assert_allclose(th1, ref, atol=1e-15)
    est3, d3 = _estimator_diagram(kind, 2.0)
    sim3 = Simulator(d3)
    sim3.AdvanceTo(0.01)
    np.testing.assert_array_equal(est3.GetOutputPort("theta").Eval(est3.GetMyContextFromRoot(sim3.get_context())), th0)
    # y depends on x and the state only
    y = est.GetOutputPort("y").get_index()
    for name in ("sigma", "phase") + (("u_n",) if kind == "effectiveness" else ()):
        assert not est.HasDirectFeedthrough(est.GetInputPort(name).get_index(), y)
    assert est.HasDirectFeedthrough(est.GetInputPort("x").get_index(), y)


def test_estimator_config_errors():
    with pytest.raises(ConfigError, match="learning_rate"):
        DnnEstimator(NetworkConfig(learning_rate=0.0))
    with pytest.raises(ConfigError, match="hidden"):
        NetworkConfig(hidden=[]).validate()
    with pytest.raises(ConfigError, match="layer_learning_rates"):
        NetworkConfig(layer_learning_rates=[1.0]).validate()
    with pytest.raises(ConfigError, match="kind"):
        DnnEstimator(NetworkConfig(learning_rate=1.0), kind="bias")
    with pytest.raises(ConfigError, match="period"):
        DnnEstimator(NetworkConfig(learning_rate=1.0), period=-1.0)
