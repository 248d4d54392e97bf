"""The numerics of the ISM / DNN-ISM unknown-input observers (Ch. 7), without the simulator:
the sliding dynamics of proofs B.7/B.8 by finite differences of one step, the sampled ideal
sliding mode of the model-based UIO, the (7.7) filter, the (7.11)-(7.12) weight step against
the explicit Jacobians, readings A/B/D (T7-6), the two-phase mode (7.14a) and the errors."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.control.estimator_math import NetworkConfig
from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.uio_math import (
    PlantModel,
    UioConfig,
    UioCore,
    duffing_model,
    duffing_uio_config,
    fault_estimate,
    sigma_rate,
)
from dnnism_drake.plants.duffing import duffing_drift

TS = 1e-4


# ------------------------------------------------------------------ a general plant of class (7.1)
def _general_model(known_f2=True, constant_B=False):
    """n = 4, m = 2, state-dependent symmetric positive definite B(x) (or the constant B(0))."""
    f1 = lambda x: np.array([x[2] + 0.3 * np.sin(x[0]), x[3] - 0.2 * x[1] * x[0]])
    f2 = lambda x: np.array([-x[0] - x[0] ** 3 - 0.5 * x[2], np.cos(x[1]) - x[3] + 0.1 * x[0] * x[2]])

    def B(x):
        return np.array([[2.0 + 0.3 * np.sin(x[0]), 0.2 * x[1]], [0.2 * x[1], 1.5 + 0.1 * x[2] ** 2]])

    return PlantModel(4, 2, f1=f1, f2=f2 if known_f2 else None, B=B(np.zeros(4)) if constant_B else B,
                      name="general")


def _general_config(model="known", **kw):
    base = dict(period=TS, model=model, C1=[[1.0, 0.2], [-0.1, 0.8]], C2=[[1.5, 0.1], [0.1, 1.2]],
                K_P=[[1.0, 0.2, 0.5, 0.0], [0.0, 0.7, 0.1, 0.4]], K_I=[[0.1, 0.0, 0.2, 0.0], [0.0, 0.3, 0.0, 0.1]],
                rho=0.8, mu=0.02,
                phi=NetworkConfig(hidden=[6, 5], learning_rate=3.0, init_std=0.4, bound=50.0, alpha_fraction=0.02))
    base.update(kw)
    return UioConfig(**base)


def _f_true(model, x):
    return np.concatenate([model.f1(x), model.f2(x)])


def _prepare(core, rng, x0):
    """One first step at x0 (anchors x_hat and z), then a random observer state."""
    core.buffer[:] = core.initial_state()
    core.step(core.buffer, x0, np.zeros(core.m), 0.0)
    L = core.layout
    core.buffer[L.xh] = x0 + rng.normal(0, 0.3, core.n)
    core.buffer[L.zz] = rng.normal(0, 0.2, core.m)
    core.buffer[L.xi] = rng.normal(0, 0.2, core.n)
    core.buffer[L.veq] = rng.normal(0, 0.1, core.m)


def _sigma_of(core, x):
    L = core.layout
    e = x - core.buffer[L.xh]
    return core.C @ e - core.buffer[L.zz]


@pytest.mark.parametrize("mode,drift,learn_f1,constant_B", [
    ("known", "dnn_at_x", False, False), ("dnn", "dnn_at_x", False, False), ("dnn", "dnn_at_xhat", False, False),
    ("dnn", "zero", False, False), ("dnn", "dnn_at_x", True, False), ("dnn", "zero", True, False),
    ("known", "dnn_at_x", False, True), ("dnn", "dnn_at_xhat", False, True)])
def test_sigma_dynamics_by_finite_differences_of_one_step(mode, drift, learn_f1, constant_B):
    """Proof B.7 / B.8: for an Euler step of the plant, (sigma_{k+1} - sigma_k)/Ts =
    C1 [f1 - Phi1] + C2 [f2 - Phi2 + B(x) Du - B(x_hat) v_r] exactly (round-off), for every
    reading of (7.8) and a general C1, C2, K_P, K_I, state-dependent B."""
    rng = np.random.default_rng(3)
    model = _general_model(known_f2=(mode == "known"), constant_B=constant_B)
    truth = _general_model(constant_B=constant_B)
    core = UioCore(_general_config(mode, observer_drift=drift, learn_f1=learn_f1), model)
    L = core.layout
    for trial in range(5):
        x = rng.normal(0, 0.8, 4)
        _prepare(core, rng, x)
        u, du = rng.normal(0, 1, 2), rng.normal(0, 0.3, 2)
        s_k = _sigma_of(core, x)
        if mode == "dnn":
            phi_net = core.drift_estimate(core.buffer, x)
            th_k = core.weights(core.buffer)
        xh_k = core.buffer[L.xh].copy()
        xi_k, veq_k = core.buffer[L.xi].copy(), core.buffer[L.veq].copy()
        core.step(core.buffer, x, u, 0.1 * trial)
        np.testing.assert_allclose(core.buffer[L.sigma], s_k, atol=1e-14)
        vr = core.buffer[L.v_r].copy()
        np.testing.assert_allclose(vr, 0.8 * s_k / np.linalg.norm(s_k), rtol=1e-12)     # (7.4), sign +1
        # the PI injection v_n = K_P e + K_I int e, its Euler integral, the fault estimate (Thm 7.1)
        e = x - xh_k
        vn = core.K_P @ e + core.K_I @ xi_k
        np.testing.assert_allclose(core.buffer[L.v_n], vn, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(core.buffer[L.xi], xi_k + TS * e, rtol=1e-12, atol=1e-16)
        np.testing.assert_allclose(core.buffer[L.fault_hat], np.linalg.solve(truth.B(x), truth.B(xh_k) @ veq_k),
                                   rtol=1e-12, atol=1e-15)
        # the observer's drift: (7.2) in the model-based mode, readings A / B / D of (7.8)
        if mode == "known":
            d = _f_true(truth, xh_k)
        elif drift == "zero":
            d = np.zeros(4)
        elif drift == "dnn_at_x":
            d = phi_net if learn_f1 else np.concatenate([truth.f1(x), phi_net])
        else:
            ph = core.network.forward(th_k, xh_k)
            d = ph if learn_f1 else np.concatenate([truth.f1(xh_k), ph])
        v = vn + vr
        xh_next = xh_k + TS * (d + np.concatenate([np.zeros(2), truth.B(xh_k) @ (u + v)]))
        np.testing.assert_allclose(core.buffer[L.xh], xh_next, rtol=1e-12, atol=1e-15)
        f = _f_true(truth, x)
        x_next = x + TS * (f + np.concatenate([np.zeros(2), truth.B(x) @ (u + du)]))
        if mode == "known":
            phi = f
        else:
            phi = phi_net if learn_f1 else np.concatenate([truth.f1(x), phi_net])
        want = sigma_rate(core.C1, core.C2, f, phi, truth.B(x), truth.B(xh_k), du, vr)
        got = (_sigma_of(core, x_next) - s_k) / TS
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9)


def _duffing_run(core, T, fault, *, x0=(0.0, 0.0), record=False, inputs=None):
    """Euler-integrated Duffing (the plant increment the observer assumes) under the Sec. 7.4
    PI controller; returns per-sample arrays."""
    h = core.Ts
    L = core.layout
    core.buffer[:] = core.initial_state()
    x, xi = np.array(x0, dtype=float), 0.0
    N = int(round(T / h))
    out = {k: np.zeros((N, s)) for k, s in (("sigma", 1), ("veq", 1), ("fh", 1), ("xhat", 2), ("x", 2), ("du", 1),
                                            ("u", 1), ("vr", 1))}
    for k in range(N):
        t = k * h
        if inputs is None:
            u = np.array([-3.0 * (x[0] - 1.5) - 3.0 * x[1] - 2.0 * xi])
        else:
            x, u = inputs["x"][k], inputs["u"][k]
        core.step(core.buffer, x, u, t)
        du = fault(t)
        for key, sl in (("sigma", L.sigma), ("veq", L.v_eq_hat), ("fh", L.fault_hat), ("xhat", L.x_hat),
                        ("vr", L.v_r)):
            out[key][k] = core.buffer[sl]
        out["x"][k], out["du"][k], out["u"][k] = x, du, u
        if inputs is None:
            xi += h * (x[0] - 1.5)
            x = x + h * (duffing_drift(x) + np.array([0.0, u[0] + du]))
    return out


def _ch7_fault(t):
    return 0.1 * math.sin(2 * math.pi * t) + (0.05 * math.cos(math.pi * t) if t < 15 else 0.0)


def test_model_based_ideal_sampled_sliding_mode():
    """S7a (Thm 7.1) with the exact model and an Euler plant: sigma_{k+1} = sigma_k + Ts (Du_k -
    rho sign sigma_k), so |sigma| <= Ts (rho + delta_bar) from t0 (the sampled ideal SM) and
    sigma(t0) = 0."""
    core = UioCore(duffing_uio_config("known"), duffing_model())
    r = _duffing_run(core, 0.5, _ch7_fault)
    assert r["sigma"][0, 0] == 0.0
    assert np.max(np.abs(r["sigma"])) <= TS * (0.175 + 0.15) * (1 + 1e-9)
    # the increment identity itself, sample by sample
    ds = np.diff(r["sigma"][:, 0]) / TS
    np.testing.assert_allclose(ds, r["du"][:-1, 0] - r["vr"][:-1, 0], atol=1e-9)
    # and the state error stays at round-off (the model copy plus an exact injection)
    assert np.max(np.abs(r["x"] - r["xhat"])) < 1e-4


def test_equivalent_injection_filter_converges_to_a_constant_fault():
    """(7.7): mu v_eq' = v_r - v_eq; the mean of the sampled v_r in sliding mode is Du, so
    v_eq_hat -> 0.1 (exponentially with time constant mu), and Du_hat = B(x)^-1 B(x_hat) v_eq = v_eq."""
    core = UioCore(duffing_uio_config("known"), duffing_model())
    r = _duffing_run(core, 0.3, lambda t: 0.1)
    t = np.arange(r["veq"].shape[0]) * TS
    late = t >= 0.2
    assert abs(np.mean(r["veq"][late, 0]) - 0.1) < 2e-4
    assert np.max(np.abs(r["veq"][late, 0] - 0.1)) < 3e-3
    assert abs(r["veq"][int(0.01 / TS), 0] - 0.1 * (1 - math.exp(-1))) < 0.01     # one time constant
    np.testing.assert_array_equal(r["fh"], r["veq"])


def test_fault_estimate_with_state_dependent_B():
    m = _general_model()
    x, xh, v = np.array([0.3, -0.2, 0.1, 0.5]), np.array([0.1, 0.4, -0.3, 0.2]), np.array([0.2, -0.1])
    np.testing.assert_allclose(m.B(x) @ fault_estimate(v, m.B(x), m.B(xh)), m.B(xh) @ v, atol=1e-15)


def test_weight_step_is_the_explicit_jacobian_law():
    """(7.11)-(7.12): theta_{k+1} - theta_k = Ts gamma Lambda^T g with g = C2^T sigma (f1 known)
    or C^T sigma (learn_f1), Lambda from the explicit Kronecker Jacobians (5.26)."""
    rng = np.random.default_rng(5)
    for learn_f1 in (False, True):
        core = UioCore(_general_config("dnn", learn_f1=learn_f1), _general_model(known_f2=False))
        L = core.layout
        x = rng.normal(0, 0.8, 4)
        _prepare(core, rng, x)
        th0 = core.weights(core.buffer)
        s = _sigma_of(core, x)
        core.step(core.buffer, x, rng.normal(0, 1, 2), 0.1)
        g = core.C.T @ s if learn_f1 else core.C2.T @ s
        want = TS * 3.0 * core.network.net.explicit_vjp(th0, x, g)
        np.testing.assert_allclose(core.buffer[L.theta] - th0, want, rtol=1e-9, atol=1e-15)
        assert np.any(want != 0.0)


def test_readings_A_B_D_share_sigma_weights_and_veq():
    """T7-6 (P7-1): with identical inputs, sigma, the weights and v_eq_hat of readings A, B, D agree
    to round-off, while x_hat differs; reading D keeps x_hat1 = x1(t0) (x_hat1' = 0)."""
    base = _duffing_run(UioCore(duffing_uio_config("known"), duffing_model()), 0.4, _ch7_fault)
    runs, thetas = {}, {}
    for drift in ("dnn_at_x", "dnn_at_xhat", "zero"):
        core = UioCore(duffing_uio_config("dnn", observer_drift=drift), duffing_model(known_f2=False))
        runs[drift] = _duffing_run(core, 0.4, _ch7_fault, inputs=base)
        thetas[drift] = core.weights(core.buffer)
    a = runs["dnn_at_x"]
    assert np.max(np.abs(a["sigma"])) > 1e-3                      # the DNN UIO is only in practical SM
    for drift in ("dnn_at_xhat", "zero"):
        np.testing.assert_allclose(runs[drift]["sigma"], a["sigma"], atol=1e-12)
        np.testing.assert_allclose(runs[drift]["veq"], a["veq"], atol=1e-12)
        np.testing.assert_allclose(thetas[drift], thetas["dnn_at_x"], atol=1e-12)
    assert np.max(np.abs(runs["zero"]["xhat"] - a["xhat"])) > 0.1
    np.testing.assert_array_equal(runs["zero"]["xhat"][:, 0], 0.0)
    assert np.max(np.abs(a["xhat"] - base["x"])) < 0.05


def test_anchor_with_a_given_initial_estimate():
    """x_hat(t0) != x(t0): z(t0) = sigma0(t0), so sigma(t0) = 0 all the same (P7-4)."""
    core = UioCore(duffing_uio_config("known", xhat0=[0.2, -0.1]), duffing_model())
    core.buffer[:] = core.initial_state()
    core.step(core.buffer, np.zeros(2), np.zeros(1), 0.0)
    L = core.layout
    assert core.buffer[L.sigma][0] == 0.0 and core.buffer[L.x_hat].tolist() == [0.2, -0.1]
    assert core.buffer[L.sigma0][0] == pytest.approx(-0.1) and core.buffer[L.z][0] == pytest.approx(-0.1)


def test_two_phase_mode_trigger_freeze_and_gain_law():
    """Thm 7.3 / (7.14a): the window trigger fires at the first sample with t - t0 >= t_min and
    ||sigma|| < varsigma over the window; then the weights are frozen and rho' =
    (lambda_min(C2) gamma + alpha_rho) ||sigma|| with the cap rho_bar."""
    cfg = duffing_uio_config("dnn", gain_adaptation=True, varsigma=10.0, t_min=0.01, window=0.005,
                             alpha_rho=0.5, gamma_lo=2.0, rho_bar=0.18)
    core = UioCore(cfg, duffing_model(known_f2=False))
    L = core.layout
    base = _duffing_run(UioCore(duffing_uio_config("known"), duffing_model()), 0.05, _ch7_fault)
    core.buffer[:] = core.initial_state()
    rho, th, t1 = [], [], []
    for k in range(500):
        core.step(core.buffer, base["x"][k], base["u"][k], k * TS)
        rho.append(core.buffer[L.rho_hat][0])
        th.append(core.weights(core.buffer))
        t1.append(core.buffer[L.t1_s][0])
    k1 = int(round(0.01 / TS))                                       # fires at t_min
    assert t1[k1] == pytest.approx(0.01) and t1[k1 - 1] == -1.0
    np.testing.assert_array_equal(th[-1], th[k1])                     # frozen from t1 on
    assert np.any(th[k1] != th[0])
    assert rho[k1] == 0.175
    sig = []
    core.buffer[:] = core.initial_state()
    for k in range(500):
        core.step(core.buffer, base["x"][k], base["u"][k], k * TS)
        sig.append(abs(core.buffer[L.sigma][0]))
    k_rho = 1.0 * 2.0 + 0.5
    for k in range(k1 + 1, 499):
        want = min(0.18, rho[k - 1] + TS * k_rho * sig[k])
        assert rho[k] == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert rho[-1] <= 0.18


def test_projection_keeps_weights_in_the_ball():
    cfg = duffing_uio_config("dnn", phi=NetworkConfig(hidden=[16, 16], learning_rate=1e3, init_std=0.3, bound=4.0,
                                                      alpha_fraction=0.05))
    core = UioCore(cfg, duffing_model(known_f2=False))
    r = _duffing_run(core, 0.2, _ch7_fault)
    L = core.layout
    assert core.buffer[L.projection_count][0] > 0
    assert core.network.norm_ratio(core.weights(core.buffer)) <= 1.0 + 1e-12
    assert core.norm_ratio(core.buffer) == core.network.norm_ratio(core.weights(core.buffer))
    assert core.buffer[L.theta_norm2][0] == pytest.approx(float(core.weights(core.buffer) @ core.weights(core.buffer)))
    assert np.all(np.isfinite(r["sigma"]))


# ------------------------------------------------------------------ errors
def _err(fn, *words):
    with pytest.raises(ConfigError) as ei:
        fn()
    for w in words:
        assert w in str(ei.value), str(ei.value)


def test_config_and_size_errors_name_the_field():
    dm = duffing_model()
    _err(lambda: UioCore(duffing_uio_config("known", K_P=[[2.0]]), dm), "K_P", "(1, 2)")
    _err(lambda: UioCore(duffing_uio_config("known", K_I=[[1.0, 1.0], [0.0, 0.0]]), dm), "K_I")
    _err(lambda: UioCore(duffing_uio_config("known", C1=[[1.0, 2.0]]), dm), "C1")
    _err(lambda: UioCore(duffing_uio_config("known", C2=[[0.0]]), dm), "C2")
    _err(lambda: UioCore(duffing_uio_config("known", C2=[[-1.0]]), dm), "C2 B", "Ass. 5.4")
    _err(lambda: UioCore(duffing_uio_config("known", num_states=3), dm), "num_states", "3")
    _err(lambda: UioCore(duffing_uio_config("known", num_inputs=2), dm), "num_inputs")
    _err(lambda: UioCore(duffing_uio_config("known", xhat0=[0.0]), dm), "xhat0")
    _err(lambda: UioCore(duffing_uio_config("known", rho=float("nan")), dm), "rho", "not set")
    _err(lambda: UioCore(duffing_uio_config("known", rho=-1.0), dm), "rho")
    _err(lambda: UioCore(duffing_uio_config("known", mu=0.0), dm), "mu")
    _err(lambda: UioCore(duffing_uio_config("known", observer_drift="x"), dm), "observer_drift")
    _err(lambda: UioCore(duffing_uio_config("magic"), dm), "model")
    _err(lambda: UioCore(duffing_uio_config("dnn", phi=NetworkConfig()), dm), "learning_rate")
    _err(lambda: UioCore(duffing_uio_config("dnn", gain_adaptation=True, gamma_lo=0.0), dm), "gamma_lo")
    _err(lambda: UioCore(duffing_uio_config("known"), duffing_model(known_f2=False)), "model='known'", "f2")
    _err(lambda: UioCore(UioConfig(rho=1.0), PlantModel(3, 1, f1=lambda x: x[1:3], f2=lambda x: x[:1],
                                                         B=[[1.0]])), "C1", "n - m")
    bad_B = PlantModel(2, 1, f1=lambda x: x[1:2], f2=lambda x: x[:1], B=lambda x: np.eye(2))
    _err(lambda: UioCore(duffing_uio_config("known"), bad_B), "B(x)", "(1, 1)")
    bad_f2 = PlantModel(2, 1, f1=lambda x: x[1:2], f2=lambda x: x, B=[[1.0]])
    _err(lambda: UioCore(duffing_uio_config("known"), bad_f2), "f2(x)", "size 2")
    no_f1 = PlantModel(2, 1, B=[[1.0]])
    _err(lambda: UioCore(duffing_uio_config("dnn"), no_f1), "learn_f1")
    _err(lambda: PlantModel(2, 2, B=np.eye(2)), "num_inputs")
    _err(lambda: PlantModel(2, 1, B=[[1.0, 0.0]]), "B")
    _err(lambda: UioCore(dataclasses.asdict(duffing_uio_config()), dm), "UioConfig")
    UioCore(duffing_uio_config("dnn", learn_f1=True), no_f1)          # the network learns [f1; f2]


def test_yaml_round_trip_of_the_config():
    from dnnism_drake.experiments import dump_config, load_config

    cfg = duffing_uio_config("dnn", observer_drift="zero")
    back = load_config(UioConfig, data=dump_config(cfg))
    assert back == cfg
