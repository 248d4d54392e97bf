"""The DNN core of Sec. 3.1.1 / 5.2: forward pass (3.4)-(3.6), Λ_j (5.26)/(5.28)/(5.37), VJPs (5.45)-(5.49)."""

import numpy as np
import pytest

from dnnism_drake.networks import Mlp, unvec, vec

SHAPES = [
    dict(n_in=2, hidden=(16, 16), n_out=1),                 # Duffing Φ̂ (known f1) and Ψ̂
    dict(n_in=3, hidden=(6, 5, 4), n_out=4, heads=(2, 2)),  # k = 3, two heads
    dict(n_in=4, hidden=(5,), n_out=3),                     # k = 1
]


def _fd_jacobian(net, theta, x, sl, eps=1e-6):
    """Central differences of Φ(x) w.r.t. θ[sl]: shape (n_out, len)."""
    idx = np.arange(net.num_params)[sl]
    J = np.empty((net.n_out, idx.size))
    th = theta.copy()
    for c, i in enumerate(idx):
        th[i] = theta[i] + eps
        yp = net(th, x)
        th[i] = theta[i] - eps
        ym = net(th, x)
        th[i] = theta[i]
        J[:, c] = (yp - ym) / (2 * eps)
    return J


def _random_net(shape, activation="tanh", literal=False, seed=0, perturb=0.3):
    net = Mlp(**shape, activation=activation, adapt_bias_carrier=literal)
    rng = np.random.default_rng(seed)
    theta = net.init_params(rng, std=0.5)
    theta = theta + perturb * rng.normal(size=theta.size)  # a generic point: structural columns moved too
    return net, theta, rng


@pytest.mark.parametrize("activation", ["tanh", "sigmoid"])
@pytest.mark.parametrize("shape", SHAPES)
def test_every_lambda_is_the_finite_difference_jacobian(shape, activation):
    net, theta, rng = _random_net(shape, activation)
    x = rng.normal(size=net.n_in)
    lams = net.jacobians(theta, x)
    assert len(lams) == net.k + 1
    for j, lam in enumerate(lams):
        L = net.layer_sizes
        cols = L[j + 1] if j < net.k else net.n_out
        assert lam.shape == (net.n_out, L[j] * cols)
        np.testing.assert_allclose(lam, _fd_jacobian(net, theta, x, net.layer_slice(j)), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("shape", SHAPES)
def test_last_layer_lambda_is_kron_identity_phi(shape):
    # (I3): Λ_k = I_{n_out} ⊗ φ_k^T
    net, theta, rng = _random_net(shape)
    x = rng.normal(size=net.n_in)
    _, (phis, _) = net.forward(theta, x)
    np.testing.assert_allclose(net.jacobians(theta, x)[net.k], np.kron(np.eye(net.n_out), phis[net.k][None, :]))


@pytest.mark.parametrize("literal", [False, True])
@pytest.mark.parametrize("shape", SHAPES)
def test_vjp_equals_explicit_lambda_and_the_gradient(shape, literal):
    net, theta, rng = _random_net(shape, literal=literal)
    x, s = rng.normal(size=net.n_in), rng.normal(size=net.n_out)
    _, cache = net.forward(theta, x)
    g = net.vjp(theta, cache, s)
    g_explicit = net.explicit_vjp(theta, x, s)
    np.testing.assert_allclose(g, g_explicit, rtol=1e-6, atol=1e-6 * np.max(np.abs(g_explicit)))
    fd = np.concatenate([_fd_jacobian(net, theta, x, net.layer_slice(j)).T @ s for j in range(net.k + 1)])
    mask = net.bias_carrier_mask()
    if not literal:
        fd[mask] = 0.0
        assert np.all(g[mask] == 0.0)
    else:
        assert np.any(g[mask] != 0.0) or not mask.any()
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


def test_drift_cotangents_general_and_known_f1():
    """(5.45)/(5.47): s = C^T σ (Φ̂ outputs [f1; f2]) or C2^T σ (f1 known, Φ̂ outputs f2)."""
    rng = np.random.default_rng(4)
    n, m = 4, 2
    C1, C2, sigma = rng.normal(size=(m, n - m)), rng.normal(size=(m, m)), rng.normal(size=m)
    C = np.hstack([C1, C2])
    x = rng.normal(size=n)
    full = Mlp(n, (7, 6), n, heads=(n - m, m))
    th = full.init_params(rng, std=0.4)
    _, cache = full.forward(th, x)
    g = full.vjp(th, cache, C.T @ sigma)
    # the gradient of the scalar σ^T C Φ̂(x): check along random directions
    for _ in range(3):
        d = rng.normal(size=th.size)
        d[full.bias_carrier_mask()] = 0.0
        e = 1e-6
        fd = (sigma @ C @ full(th + e * d, x) - sigma @ C @ full(th - e * d, x)) / (2 * e)
        assert g @ d == pytest.approx(fd, rel=1e-6)
    # C^T σ splits over the heads as [C1^T σ; C2^T σ] (5.46)-(5.47)
    lam_k = full.jacobians(th, x)[full.k]
    head1, head2 = full.head_slices()
    off = full.layer_slice(full.k).start
    np.testing.assert_allclose(g[head1], (lam_k[: n - m].T @ (C1.T @ sigma))[head1.start - off: head1.stop - off])
    np.testing.assert_allclose(g[head2], (lam_k[n - m:].T @ (C2.T @ sigma))[head2.start - off: head2.stop - off])
    known = Mlp(n, (7, 6), m)
    th2 = known.init_params(rng, std=0.4)
    _, cache2 = known.forward(th2, x)
    np.testing.assert_allclose(known.vjp(th2, cache2, C2.T @ sigma), known.explicit_vjp(th2, x, C2.T @ sigma),
                               rtol=1e-6, atol=1e-12)


def test_control_effectiveness_cotangent():
    """(5.48)-(5.49): s = kron(u_n, C2^T σ) gives s^T Ψ̂ = σ^T C2 B̂ u_n, B̂ = vec^-1(Ψ̂, m, m)."""
    rng = np.random.default_rng(5)
    n, m = 5, 3
    psi = Mlp(n, (8, 8), m * m, heads=(m,) * m)
    th = psi.init_params(rng, std=0.4, output_bias=vec(np.eye(m)))
    x, C2, sigma, u_n = rng.normal(size=n), rng.normal(size=(m, m)), rng.normal(size=m), rng.normal(size=m)
    s = np.kron(u_n, C2.T @ sigma)
    out, cache = psi.forward(th, x)
    B_hat = unvec(out, m, m)
    assert s @ out == pytest.approx(sigma @ C2 @ B_hat @ u_n, rel=1e-12)
    # Σ_i u_{n,i} Λ^[i]^T C2^T σ: the per-head Jacobian blocks (5.37), summed
    lam = psi.jacobians(th, x)
    for j in range(psi.k + 1):
        per_head = sum(u_n[i] * lam[j][i * m:(i + 1) * m].T @ (C2.T @ sigma) for i in range(m))
        np.testing.assert_allclose(lam[j].T @ s, per_head, rtol=1e-12, atol=1e-14)
    g = psi.vjp(th, cache, s)
    np.testing.assert_allclose(g, psi.explicit_vjp(th, x, s), rtol=1e-6, atol=1e-12)

    def scalar(t):
        return sigma @ C2 @ unvec(psi(t, x), m, m) @ u_n

    for _ in range(3):
        d = rng.normal(size=th.size)
        d[psi.bias_carrier_mask()] = 0.0
        e = 1e-6
        assert g @ d == pytest.approx((scalar(th + e * d) - scalar(th - e * d)) / (2 * e), rel=1e-6)
    # last layer, head i (5.49): vec(U^[i])' ∝ u_{n,i} vec(ψ_k σ^T C2)
    _, (phis, _) = psi.forward(th, x)
    for i, sl in enumerate(psi.head_slices()):
        np.testing.assert_allclose(g[sl], u_n[i] * vec(np.outer(phis[psi.k], C2.T @ sigma)), rtol=1e-12, atol=1e-14)


def test_column_heads_are_output_slices():
    """(3.14)-(3.16): column i of B̂ = (V_k^[i])^T φ_k, the i-th output slice; heads are independent."""
    rng = np.random.default_rng(6)
    m = 3
    psi = Mlp(4, (6, 6), m * m, heads=(m,) * m)
    th = psi.init_params(rng, std=0.5)
    x = rng.normal(size=4)
    out, (phis, _) = psi.forward(th, x)
    B_hat = unvec(out, m, m)
    Vk = psi.weights(th, psi.k)
    for i, sl in enumerate(psi.head_slices()):
        Vi = th[sl].reshape(m, -1).T  # vec^-1 of the contiguous head block: L_k x m
        np.testing.assert_array_equal(Vi, Vk[:, i * m:(i + 1) * m])
        np.testing.assert_allclose(B_hat[:, i], Vi.T @ phis[psi.k], rtol=1e-13)
        np.testing.assert_allclose(B_hat[:, i], out[i * m:(i + 1) * m])
        th2 = th.copy()
        th2[sl] += rng.normal(size=th2[sl].size)
        changed = unvec(psi(th2, x), m, m) != B_hat
        assert changed[:, i].all() and not np.delete(changed, i, axis=1).any()
    assert psi.projection_blocks()[-m:] == psi.head_slices()


def test_augmented_forward_pass_equals_a_plain_network():
    """(3.4)-(3.6): at the structural init Φ_j's last entry is 1, and the output equals W, b form (3.3)."""
    rng = np.random.default_rng(7)
    for activation, act in (("tanh", np.tanh), ("sigmoid", lambda z: 1 / (1 + np.exp(-z)))):
        net = Mlp(3, (5, 4, 6), 2, activation=activation)
        th = net.init_params(rng, std=0.7)
        x = rng.normal(size=3)
        y, (phis, dphis) = net.forward(th, x)
        for j in range(net.k + 1):
            assert phis[j][-1] == 1.0  # φ_0 = x_h; φ_j(Φ_{j-1}) keeps the bias unit at 1
        for j in range(net.k):
            V = net.weights(th, j)
            np.testing.assert_array_equal(V[:, -1], np.r_[np.zeros(V.shape[0] - 1), 1.0])
            assert dphis[j + 1][-1] == 1.0
        a = x
        for j in range(net.k):
            V = net.weights(th, j)
            W, b = V[:-1, :-1], V[-1, :-1]
            a = act(W.T @ a + b)
        Vk = net.weights(th, net.k)
        np.testing.assert_allclose(y, Vk[:-1].T @ a + Vk[-1], rtol=1e-13)


def test_layout_and_bias_carrier_mask():
    net = Mlp(2, (16, 16), 1)
    assert net.layer_sizes == (3, 17, 17)
    assert net.num_params == 3 * 17 + 17 * 17 + 17 * 1  # = 357, as spec-ch6 §8 counts
    th = np.arange(net.num_params, dtype=float)
    for j in range(net.k + 1):
        assert net.weights(th, j).base is not None  # a view into θ
        np.testing.assert_array_equal(vec(net.weights(th, j)), th[net.layer_slice(j)])
    mask = net.bias_carrier_mask()
    expected = np.zeros(net.num_params, dtype=bool)
    for j in range(net.k):
        view = np.zeros(net.num_params, dtype=bool)
        net.weights(view, j)[:, -1] = True
        expected |= view
    np.testing.assert_array_equal(mask, expected)
    assert mask.sum() == 3 + 17  # the last column of V_0 (L_0 = 3) and of V_1 (L_1 = 17)
    with pytest.raises(ValueError, match="heads"):
        Mlp(2, (4,), 4, heads=(2, 3))
    with pytest.raises(ValueError, match="activation"):
        Mlp(2, (4,), 1, activation="relu")


def test_init_is_seeded_and_sets_the_output_bias():
    net = Mlp(2, (4, 4), 4, heads=(2, 2))
    a = net.init_params(np.random.default_rng(11), output_bias=vec(np.eye(2)))
    b = net.init_params(np.random.default_rng(11), output_bias=vec(np.eye(2)))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(net.weights(a, net.k)[-1], [1.0, 0.0, 0.0, 1.0])
