"""Parameter projection (A.4), (5.50)-(5.55): Lemma A.1 on random samples, per-block balls, boundedness."""

import numpy as np
import pytest

from dnnism_drake.networks import BallProjection, Mlp, reproject, smooth_projection

BOUND, ALPHA = 1.2, 0.3


def _samples(rng, n, p, *, inner=False):
    """θ in the boundary layer B^α \\ B (or strictly inside B), τ random, Γ non-scalar diagonal."""
    for _ in range(n):
        d = rng.normal(size=p)
        d /= np.linalg.norm(d)
        r = rng.uniform(0.1, BOUND * 0.999) if inner else rng.uniform(BOUND, BOUND + ALPHA)
        yield r * d, rng.normal(size=p), rng.uniform(0.05, 20.0, size=p)


def test_identity_inside_and_for_inward_directions():
    rng = np.random.default_rng(0)
    for theta, tau, gam in _samples(rng, 200, 5, inner=True):
        out, active = smooth_projection(theta, tau, BOUND, ALPHA, gam)
        assert not active and out is tau
    for theta, tau, gam in _samples(rng, 200, 5):
        if theta @ tau <= 0:
            out, active = smooth_projection(theta, tau, BOUND, ALPHA, gam)
            assert not active and np.array_equal(out, tau)


def test_lemma_a1_properties_2_and_4_and_tangency_with_metric_gamma():
    rng = np.random.default_rng(1)
    active_count = 0
    for theta, tau, gam in _samples(rng, 5000, 6):
        out, active = smooth_projection(theta, tau, BOUND, ALPHA, gam)
        active_count += active
        ginv = 1.0 / gam
        # property 2: the Γ^-1 norm does not increase
        assert out @ (ginv * out) <= tau @ (ginv * tau) + 1e-12
        # property 4: for any ideal θ* in B, −(θ* − θ̂)^T Γ^-1 proj(τ) <= −(θ* − θ̂)^T Γ^-1 τ
        star = rng.normal(size=theta.size)
        star *= rng.uniform(0, BOUND) / np.linalg.norm(star)
        assert -(star - theta) @ (ginv * out) <= -(star - theta) @ (ginv * tau) + 1e-12
        # tangency (proof of property 3): ∇P^T proj(τ) = (1 − c) ∇P^T τ
        grad = theta / np.linalg.norm(theta)
        c = min(1.0, max(0.0, (np.linalg.norm(theta) - BOUND) / ALPHA)) if active else 0.0
        assert grad @ out == pytest.approx((1 - c) * (grad @ tau), abs=1e-12)
    assert active_count > 1000


def test_property_4_needs_metric_gamma_when_gamma_is_not_scalar():
    """Negative control (spec P15): with Θ = I but Γ non-scalar, property 4 fails on some samples."""
    rng = np.random.default_rng(2)
    failures = 0
    for theta, tau, gam in _samples(rng, 5000, 6):
        out, _ = smooth_projection(theta, gam * tau, BOUND, ALPHA)  # metric None: Θ = υI
        ginv = 1.0 / gam
        star = rng.normal(size=theta.size)
        star *= BOUND / np.linalg.norm(star)
        failures += -(star - theta) @ (ginv * out) > -(star - theta) @ (ginv * gam * tau) + 1e-12
    assert failures > 0


def test_scalar_metric_cancels():
    rng = np.random.default_rng(3)
    for theta, tau, _ in _samples(rng, 50, 4):
        a, _ = smooth_projection(theta, tau, BOUND, ALPHA)
        b, _ = smooth_projection(theta, tau, BOUND, ALPHA, np.full(4, 7.5))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_ball_projection_acts_per_block():
    net = Mlp(2, (4, 3), 2, heads=(1, 1))
    blocks = net.projection_blocks()
    assert len(blocks) == net.k + 2  # V_0, V_1 and one ball per output head
    proj = BallProjection(blocks, bounds=[1.0, 2.0, 0.5, 0.5], alpha=0.1)
    rng = np.random.default_rng(4)
    theta = rng.normal(size=net.num_params)
    for b, s in enumerate(blocks):  # block 0 and the second head on their layer; the others inside
        theta[s] *= (proj.bounds[b] + (0.05 if b in (0, 3) else -0.5 * proj.bounds[b])) / np.linalg.norm(theta[s])
    tau = theta.copy()  # outward in every block
    out = tau.copy()
    assert proj.project_rate(theta, out) == 2
    for b, s in enumerate(blocks):
        if b in (0, 3):
            expected, hit = smooth_projection(theta[s], tau[s], proj.bounds[b], proj.alpha[b])
            assert hit
            np.testing.assert_allclose(out[s], expected)
        else:
            np.testing.assert_array_equal(out[s], tau[s])
    # a per-entry metric is sliced per block
    gam = rng.uniform(0.5, 5.0, size=net.num_params)
    out2 = tau.copy()
    proj.project_rate(theta, out2, gam)
    s = blocks[0]
    np.testing.assert_allclose(out2[s], smooth_projection(theta[s], tau[s], 1.0, 0.1, gam[s])[0])
    np.testing.assert_allclose(proj.norms(theta), [np.linalg.norm(theta[s]) for s in blocks])
    with pytest.raises(ValueError, match="must be > 0"):
        BallProjection(blocks, bounds=0.0, alpha=0.1)


def _random_walk(reproject_on, steps=50_000, dt=1e-3, seed=5):
    """Euler steps θ += dt proj(τ) with an adversarial τ (outward plus a large tangential part)."""
    rng = np.random.default_rng(seed)
    p = 8
    proj = BallProjection([slice(0, p)], BOUND, ALPHA, reproject=reproject_on)
    theta = rng.normal(size=p) * 0.1
    worst = 0.0
    noise = rng.normal(size=(steps, p)) * 50.0
    for k in range(steps):
        tau = 20.0 * theta / max(np.linalg.norm(theta), 1e-9) + noise[k]
        proj.project_rate(theta, tau)
        theta += dt * tau
        proj.reproject(theta)
        worst = max(worst, float(np.linalg.norm(theta)))
    return worst


def test_norm_stays_bounded_over_a_long_random_walk_with_reprojection():
    worst = _random_walk(True)
    assert BOUND < worst <= BOUND + ALPHA + 1e-12  # it reached the layer and never left B^α


def test_without_reprojection_euler_steps_overshoot():
    # the projected rate is only tangent at ∂B^α: each Euler step adds O(dt² |τ|²) outward
    assert _random_walk(False) > BOUND + ALPHA + 1e-3


def test_reproject_rescales_radially():
    th = np.array([3.0, 4.0])
    assert reproject(th, 4.0, 0.5)
    np.testing.assert_allclose(th, [2.7, 3.6])
    assert not reproject(th, 4.0, 0.5)


def test_for_mlp_keeps_the_structural_column_fixed():
    """BallProjection.for_mlp never moves the constant [0..0 1] column of V_j, j < k (P10),
    while that column's 1 still counts in ||θ_b||."""
    from dnnism_drake.networks import Mlp

    net = Mlp(3, (4, 4), 2)
    rng = np.random.default_rng(1)
    theta = net.init_params(rng, std=3.0)  # far outside a small ball
    mask = net.bias_carrier_mask()
    fixed = theta[mask].copy()
    proj = BallProjection.for_mlp(net, bounds=1.0, alpha=0.1)
    tau = rng.normal(size=theta.size)
    tau[mask] = 0.0
    proj.project_rate(theta, tau)
    assert np.all(tau[mask] == 0.0)
    proj.reproject(theta)
    np.testing.assert_array_equal(theta[mask], fixed)
    for s in net.projection_blocks():
        assert np.sqrt(theta[s] @ theta[s]) <= 1.1 + 1e-12
