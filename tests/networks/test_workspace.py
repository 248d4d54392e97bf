"""MlpWorkspace (the hot-path implementation) equals Mlp.forward / Mlp.vjp exactly."""

import numpy as np
import pytest

from dnnism_drake.networks.mlp import Mlp, MlpWorkspace


@pytest.mark.parametrize("activation", ["tanh", "sigmoid"])
@pytest.mark.parametrize("literal", [False, True])
@pytest.mark.parametrize("shape", [(14, (16, 16, 16), 49, (7,) * 7), (2, (16, 16), 1, None), (3, (5,), 4, (2, 2))])
def test_workspace_matches_reference(activation, literal, shape):
    n_in, hidden, n_out, heads = shape
    net = Mlp(n_in, hidden, n_out, heads=heads, activation=activation, adapt_bias_carrier=literal)
    rng = np.random.default_rng(3)
    theta = net.init_params(rng, std=0.3)
    if literal:  # exercise a learned bias-carrier column too
        theta += 0.05 * rng.normal(size=theta.size)
    ws = MlpWorkspace(net)
    ws.load(theta)
    for _ in range(3):  # repeated calls reuse the buffers
        x = rng.normal(size=n_in)
        s = rng.normal(size=n_out)
        y_ref, cache = net.forward(theta, x)
        g_ref = net.vjp(theta, cache, s)
        np.testing.assert_array_equal(ws.forward(x), y_ref)
        np.testing.assert_allclose(ws.vjp(s), g_ref, rtol=0, atol=1e-15)


def test_workspace_keeps_structural_gradient_zero():
    net = Mlp(4, (6, 5), 3)
    rng = np.random.default_rng(0)
    ws = MlpWorkspace(net)
    ws.load(net.init_params(rng))
    ws.forward(rng.normal(size=4))
    g = ws.vjp(rng.normal(size=3))
    assert np.all(g[net.bias_carrier_mask()] == 0.0)
