"""One sample of DnnIsmCore against an independent re-implementation of the equations.

The reference below is written from the dissertation's equations only (spec-ch5 §2, spec-ch6
§5.3, spec-ch9 §2.12), with numpy's pinv and finite differences of s^T Phi(x; theta) for the
adaptation directions: it shares no code with the controller's laws (only the reference
forward pass ``Mlp.__call__``). It is what the project's mutation check relies on: a flipped
sign, a transposed cotangent, u for u_n, a projection switched off each move one of the
compared numbers by O(1).
"""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, DnnIsmCore
from dnnism_drake.control.estimator_math import AdaptationErrorConfig, NetworkConfig
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.nominal_math import FeedbackLinearizingNominalConfig
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.control.switching_math import SwitchingConfig

N, M = 4, 2
TS = 1e-3


def _config(**kw):
    rng = np.random.default_rng(11)
    C2 = np.eye(M) + 0.3 * rng.normal(size=(M, M))
    C2 = 0.5 * (C2 + C2.T) + 0.5 * np.eye(M)                           # symmetric PD, not I
    C1 = np.array([[1.5, -0.4], [0.2, 0.8]])
    base = DnnIsmConfig(
        period=TS, num_states=N, num_inputs=M,
        sliding=SlidingConfig(C1=C1.tolist(), C2=C2.tolist()),
        phi=NetworkConfig(hidden=[5, 4], learning_rate=3.0, init_std=0.3),
        psi=NetworkConfig(hidden=[5, 4], learning_rate=2.0, init_std=0.3),
        nominal=FeedbackLinearizingNominalConfig(Kp=[[2.0, 0.5], [0.0, 3.0]], Kd=[[1.0, 0.0], [0.3, 2.0]]),
        gain=GainConfig(rho1=0.4, rho2=0.2, gamma_hi=2.0),
        supervisor=SupervisorConfig(enabled=False))
    return dataclasses.replace(base, **kw)


def _fd_grad(net, theta, x, s, mask, h=1e-6):
    """d(s^T Phi(x; theta))/d theta by central differences on the adaptable entries."""
    g = np.zeros_like(theta)
    for i in np.flatnonzero(mask):
        e = np.zeros_like(theta)
        e[i] = h
        g[i] = (s @ net(theta + e, x) - s @ net(theta - e, x)) / (2 * h)
    return g


def _drive(core, steps, seed=0, **kw):
    """Runs ``steps`` samples along a smooth x(t) off the reference, so that sigma != 0."""
    rng = np.random.default_rng(seed)
    s = core.initial_state()
    x0 = rng.normal(size=N)
    for k in range(steps):
        t = k * TS
        x = x0 + 0.5 * np.sin(3.0 * t + np.arange(N))
        core.step(s, x, 0.3 * np.cos(np.arange(N) + t), -0.3 * np.sin(np.arange(N) + t), t, **kw)
    return s


def _reference_sample(core, s, x, xr, xdr, *, B_known=None, error=None, premultiplied=False):
    """The sample k of the equations, from the state s (before the sample)."""
    cfg, L = core.config, core.layout
    C1, C2 = core.C1, core.C2
    p = N - M
    th_phi, th_psi = core.weights(s)
    phi_out = core.phi.net(th_phi, x)
    B = (core.psi.net(th_psi, x).reshape((M, M), order="F") if B_known is None else B_known)
    f2 = B @ phi_out if premultiplied else phi_out
    nom = cfg.nominal
    K = np.hstack([np.array(nom.Kp), np.array(nom.Kd)])
    un = -np.linalg.pinv(B) @ (f2 + K @ (x - xr) - xdr[p:])                                      # (5.73)
    w = s[L.w]
    sigma = C1 @ x[:p] + C2 @ x[p:] - w                                                          # sigma = C x - w
    rho = s[L.rho_hat][0] + s[L.rho_hat][1] * np.linalg.norm(un)
    ur = -rho * sigma / np.linalg.norm(sigma)                                                     # (5.44)
    w_next = w + TS * (C1 @ x[p:] + C2 @ (f2 + B @ un))                                           # (5.43) with u_n
    e = sigma if error is None else error(sigma)
    P = B if premultiplied else np.eye(M)
    g_phi = P.T @ C2.T @ e                                                                        # (5.45), (9.19)
    g_psi = np.kron(un, C2.T @ e)                                                                 # (5.48)-(5.49)
    mask_phi = ~core.phi.net.bias_carrier_mask()
    d_phi = TS * cfg.phi.learning_rate * _fd_grad(core.phi.net, th_phi, x, g_phi, mask_phi)
    d_psi = None
    if core.psi is not None:
        mask_psi = ~core.psi.net.bias_carrier_mask()
        d_psi = TS * cfg.psi.learning_rate * _fd_grad(core.psi.net, th_psi, x, g_psi, mask_psi)
    return dict(u_n=un, sigma=sigma, rho=rho, u_r=ur, u=un + ur, w=w_next, d_phi=d_phi, d_psi=d_psi, f2=f2, B=B)


def _compare(core, s, ref, x, xr, xdr, **kw):
    L = core.layout
    th_phi0, th_psi0 = core.weights(s)
    core.step(s, x, xr, xdr, 50 * TS, **kw)
    th_phi1, th_psi1 = core.weights(s)
    for name in ("u_n", "sigma", "u_r", "u", "w"):
        np.testing.assert_allclose(s[getattr(L, name)], ref[name], rtol=1e-9, atol=1e-12, err_msg=name)
    assert s[L.i_rho] == pytest.approx(ref["rho"], rel=1e-12)
    np.testing.assert_allclose(s[L.f_hat], ref["f2"], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(s[L.B_hat], ref["B"].reshape(-1, order="F"), rtol=1e-12, atol=1e-14)
    scale = np.max(np.abs(ref["d_phi"]))
    assert scale > 1e-8                                                   # the test is not vacuous
    np.testing.assert_allclose(th_phi1 - th_phi0, ref["d_phi"], rtol=0, atol=1e-6 * scale, err_msg="Phi law")
    if ref["d_psi"] is not None:
        scale = np.max(np.abs(ref["d_psi"]))
        assert scale > 1e-8
        np.testing.assert_allclose(th_psi1 - th_psi0, ref["d_psi"], rtol=0, atol=1e-6 * scale, err_msg="Psi law")


@pytest.mark.parametrize("fuse", [True, False])
def test_one_sample_equals_the_equations(fuse):
    """u_n (5.73), sigma = C x - w, rho, u_r (5.44), w (5.43) driven by u_n, and both weight
    laws (5.45)-(5.49) with m = 2, C1, C2 != I, inside the projection balls."""
    core = DnnIsmCore(_config(), fuse=fuse)
    s = _drive(core, 50)
    assert core.weights(s)[0] is not None and s[core.layout.i_norm_ratio] < 0.5       # projection inactive
    x = np.array([0.4, -0.7, 0.9, 0.2])
    xr, xdr = np.array([0.1, 0.2, -0.3, 0.5]), np.array([0.2, -0.1, 0.7, -0.4])
    ref = _reference_sample(core, s, x, xr, xdr)
    assert np.linalg.norm(ref["sigma"]) > 1e-3 and np.linalg.norm(ref["u_r"] - ref["u_n"]) > 1e-3
    _compare(core, s, ref, x, xr, xdr)


def test_blf_error_drives_the_laws():
    """Scheme C: e = sigma/(eps^2 - ||sigma||^2) (factor 2 kappa_beta, spec-ch6 §5.3) in every law."""
    eps = 1.5
    core = DnnIsmCore(_config(error=AdaptationErrorConfig(kind="blf", eps_sigma=eps)))
    s = _drive(core, 50)
    x = np.array([0.4, -0.7, 0.9, 0.2])
    xr, xdr = np.zeros(N), np.zeros(N)
    ref = _reference_sample(core, s, x, xr, xdr, error=lambda sg: sg / (eps ** 2 - sg @ sg))
    assert np.linalg.norm(ref["sigma"]) < eps
    _compare(core, s, ref, x, xr, xdr)


def test_known_B_and_torque_level_drift():
    """Ch. 9: B = M^-1 known, Phi_hat a torque: f2_hat = M^-1 Phi_hat, g = M^-T C2^T sigma (9.19)."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(M, M))
    Mq = A @ A.T + 2.0 * np.eye(M)
    Bn = np.linalg.inv(Mq) + 0.05 * np.array([[0.0, 1.0], [-1.0, 0.0]])      # a known B that is not symmetric
    for form, value, B in (("B", Bn, Bn), ("M", Mq, np.linalg.inv(Mq))):
        cfg = _config(model="known_B", drift_output="torque", known_B_form=form, known_B_source="callable")
        core = DnnIsmCore(cfg, known_B=lambda x, v=value: v)
        assert core.psi is None
        s = _drive(core, 50)
        x = np.array([0.4, -0.7, 0.9, 0.2])
        xr, xdr = np.zeros(N), np.zeros(N)
        ref = _reference_sample(core, s, x, xr, xdr, B_known=B, premultiplied=True)
        _compare(core, s, ref, x, xr, xdr)
    # the same through a port
    cfg = _config(model="known_B", drift_output="torque", known_B_form="M")
    core = DnnIsmCore(cfg)
    s = _drive(core, 50, B_known=Mq.reshape(-1, order="F"))
    ref = _reference_sample(core, s, x, xr, xdr, B_known=np.linalg.inv(Mq), premultiplied=True)
    _compare(core, s, ref, x, xr, xdr, B_known=Mq.reshape(-1, order="F"))


def test_rate_projection_in_the_controller_step():
    """Inside the boundary layer with an outward direction, the step is the smooth projection
    (5.54): tau - c theta_a (theta_a . tau)/||theta_a||^2 per block, not tau (App. A)."""
    cfg = _config(phi=NetworkConfig(hidden=[5, 4], learning_rate=400.0, init_std=0.3, bound=1.0, alpha_fraction=1.0),
                  psi=NetworkConfig(hidden=[5, 4], learning_rate=2.0, init_std=0.3))
    core = DnnIsmCore(cfg, fuse=False)
    s = _drive(core, 30)
    x = np.array([0.4, -0.7, 0.9, 0.2])
    xr, xdr = np.zeros(N), np.zeros(N)
    ref = _reference_sample(core, s, x, xr, xdr)
    th0, _ = core.weights(s)
    net = core.phi.net
    expected = ref["d_phi"].copy()
    hits = 0
    for b, sl in enumerate(net.projection_blocks()):
        j = min(b, net.k)
        fixed = j < net.k
        sa = slice(sl.start, sl.stop - net.layer_sizes[j]) if fixed else sl
        a = th0[sa]
        nrm = math.sqrt(a @ a + (1.0 if fixed else 0.0))
        tau = expected[sa]
        if nrm >= core.phi.bounds[b] and a @ tau > 0:
            c = min(1.0, (nrm - core.phi.bounds[b]) / core.phi.alpha[b])
            expected[sa] = tau - c * a * (a @ tau) / (a @ a)
            hits += 1
    assert hits >= 1, "the test state must put a block in the boundary layer with an outward rate"
    count0 = s[core.layout.i_projection_count]
    core.step(s, x, xr, xdr, 30 * TS)
    th1, _ = core.weights(s)
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(th1 - th0, expected, rtol=0, atol=1e-6 * scale)
    assert s[core.layout.i_projection_count] >= count0 + hits
    assert not np.allclose(th1 - th0, ref["d_phi"], atol=1e-3 * scale)         # the projection did act


def test_switching_sign_and_observer_gain():
    """sign = +1 gives v_r = +rho sigma/||sigma|| (7.4); (7.14a) grows rho by (lambda_min(C2) gamma + alpha)||sigma|| Ts."""
    cfg = _config(switching=SwitchingConfig(sign=1.0),
                  gain=GainConfig(rho1=0.4, rho2=0.0, law="observer", adapt_in="always", gamma_lo=0.5, alpha_rho=0.2,
                                  rho1_bar=10.0))
    core = DnnIsmCore(cfg)
    s = _drive(core, 20)
    L = core.layout
    rho0 = s[L.rho_hat][0]
    x = np.array([0.4, -0.7, 0.9, 0.2])
    core.step(s, x, np.zeros(N), np.zeros(N), 20 * TS)
    sig = s[L.sigma]
    np.testing.assert_allclose(s[L.u_r], +rho0 * sig / np.linalg.norm(sig), rtol=1e-12)
    lam = np.min(np.linalg.eigvalsh(core.C2))
    assert s[L.rho_hat][0] == pytest.approx(rho0 + TS * (lam * 0.5 + 0.2) * np.linalg.norm(sig), rel=1e-12)


def test_leaky_gain_9_22_from_zero():
    """(9.22): rho_hat(t0) = 0, rises while ||sigma|| > eps_sigma at mu ||sigma|| ||C2 B||, leaks below,
    never negative; it acts from t0 (no phases)."""
    eps = 0.05
    cfg = _config(gain=GainConfig(rho1=0.0, rho2=0.0, law="leaky", adapt_in="always", mu=0.85, eps_sigma=eps,
                                  rho1_bar=100.0))
    core = DnnIsmCore(cfg)
    L = core.layout
    s = core.initial_state()
    assert s[L.rho_hat][0] == 0.0
    x0 = np.array([0.4, -0.7, 0.9, 0.2])
    core.step(s, x0, np.zeros(N), np.zeros(N), 0.0)
    assert s[L.rho_hat][0] == 0.0 and s[L.i_rho] == 0.0                   # sigma(t0) = 0: 0 - leak, clamped
    rho_prev = 0.0
    for k in range(1, 40):
        x = x0 + 0.2 * k * np.ones(N)                                         # sigma grows above eps
        B = core.B_hat(s).copy()
        core.step(s, x, np.zeros(N), np.zeros(N), k * TS)
        sn = np.linalg.norm(s[L.sigma])
        B = core.B_hat(s)
        want = rho_prev + TS * 0.85 * sn * np.linalg.norm(core.C2 @ B, 2) * np.sign(sn - eps)
        assert s[L.rho_hat][0] == pytest.approx(min(100.0, max(0.0, want)), rel=1e-12, abs=1e-15)
        rho_prev = s[L.rho_hat][0]
    assert rho_prev > 0.0


def test_anchor_resets_on_mode_and_on_reference_jumps():
    """sigma = 0 at the sample where the mode changes (spec-ch6 §3.5) or x* jumps (spec-ch10 §2.7),
    and only there."""
    cfg = _config(sliding=dataclasses.replace(_config().sliding, reset_on_mode=True, reset_on_reference_jump=1e-2))
    core = DnnIsmCore(cfg)
    L = core.layout
    s = core.initial_state()
    rng = np.random.default_rng(2)
    x0 = rng.normal(size=N)
    resets = []
    for k in range(200):
        t = k * TS
        x = x0 + 0.5 * np.sin(3.0 * t + np.arange(N))
        mode = np.array([1.0 if 60 <= k < 120 else 0.0])
        xr = 0.3 * np.cos(np.arange(N) + t) + (0.5 if k >= 150 else 0.0)    # jump at k = 150
        xdr = -0.3 * np.sin(np.arange(N) + t)
        core.step(s, x, xr, xdr, t, mode=mode)
        if k > 0 and np.all(s[L.sigma] == 0.0):
            resets.append(k)
        else:
            assert k == 0 or np.linalg.norm(s[L.sigma]) > 0
    assert resets == [60, 120, 150]
    assert s[L.i_reset_count] == 3.0


def test_class_without_x1_part_n_equals_m():
    """sliding.f1='none' (n = m, scheme C (6.39)-(6.41)): sigma = C2 x - w, w' = C2 (f_hat + B_hat u_n);
    with the true model (oracle) on x' = A x + B u + h the ISM keeps sigma in its O(Ts) band, and the
    DNN step matches the equations (weights by finite differences)."""
    m = 2
    A = np.array([[-1.0, 0.5], [0.0, -2.0]])
    Bm = np.array([[2.0, 0.3], [0.1, 1.5]])
    C2 = np.array([[1.0, 0.2], [0.2, 0.8]])
    base = DnnIsmConfig(period=TS, num_states=m, num_inputs=m, sliding=SlidingConfig(f1="none", C2=C2.tolist()),
                        phi=NetworkConfig(hidden=[5, 4], learning_rate=3.0, init_std=0.3),
                        psi=NetworkConfig(hidden=[5, 4], learning_rate=2.0, init_std=0.3),
                        nominal=FeedbackLinearizingNominalConfig(kd=2.0),
                        gain=GainConfig(rho1=0.3, rho2=0.1, gamma_hi=2.5), supervisor=SupervisorConfig(enabled=False))
    core = DnnIsmCore(dataclasses.replace(base, model="oracle"))
    s = core.initial_state()
    L = core.layout
    x = np.array([0.3, -0.2])
    xr = np.array([1.0, 0.5])
    smax = 0.0
    for k in range(3000):
        t = k * TS
        core.step(s, x, xr, np.zeros(m), t, A @ x, Bm.reshape(-1, order="F"))
        if k == 0:
            assert np.all(s[L.sigma] == 0.0)
        smax = max(smax, np.linalg.norm(s[L.sigma]))
        h = 0.2 * np.sin(3 * t) * np.ones(m)
        x = x + TS * (A @ x + Bm @ (s[L.u] + 0.5 * h))
    rho = 0.3 + 0.1 * np.linalg.norm(s[L.u_n])
    assert smax < 5 * TS * rho * np.linalg.norm(C2 @ Bm, 2)              # the discretisation band, no reaching phase
    assert np.linalg.norm(x - xr) < 1e-2                                 # e' = -Kd e in sliding mode
    # the DNN step against the equations
    core = DnnIsmCore(base)
    s = core.initial_state()
    x0 = np.array([0.4, -0.7])
    for k in range(30):
        core.step(s, x0 + 0.2 * np.sin(5 * k * TS + np.arange(m)), xr, np.zeros(m), k * TS)
    x = np.array([0.1, 0.6])
    th_phi, th_psi = core.weights(s)
    f = core.phi.net(th_phi, x)
    B = core.psi.net(th_psi, x).reshape((m, m), order="F")
    un = -np.linalg.pinv(B) @ (f + 2.0 * (x - xr))
    sigma = C2 @ x - s[L.w]
    w_next = s[L.w] + TS * C2 @ (f + B @ un)
    d_phi = TS * 3.0 * _fd_grad(core.phi.net, th_phi, x, C2.T @ sigma, ~core.phi.net.bias_carrier_mask())
    core.step(s, x, xr, np.zeros(m), 30 * TS)
    np.testing.assert_allclose(s[L.u_n], un, rtol=1e-9)
    np.testing.assert_allclose(s[L.sigma], sigma, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s[L.w], w_next, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(core.weights(s)[0] - th_phi, d_phi, rtol=0, atol=1e-6 * np.max(np.abs(d_phi)))
