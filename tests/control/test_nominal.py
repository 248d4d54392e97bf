"""Nominal laws (5.71), (5.73) and the fast pseudoinverse (LU with an SVD fallback)."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.control.nominal import DuffingNominal, FeedbackLinearizingNominal
from dnnism_drake.control.nominal_math import (
    DuffingNominalConfig,
    FeedbackLinearizingNominalConfig,
    PseudoInverseSolver,
    duffing_nominal,
    feedback_linearizing_nominal,
)
from dnnism_drake.errors import ConfigError


def _with_singular_values(rng, m, svals):
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(m, m)))
    return (U * np.asarray(svals)) @ V.T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pinv_equals_numpy_when_well_conditioned(seed):
    rng = np.random.default_rng(seed)
    s = PseudoInverseSolver(7)
    for _ in range(50):
        B = np.eye(7) + 0.4 * rng.normal(size=(7, 7))
        r = rng.normal(size=7)
        x = s.solve(B, r)
        assert not s.used_svd
        ref = np.linalg.pinv(B) @ r
        # LU and SVD agree to cond(B) * eps
        assert np.linalg.norm(x - ref) <= 1e-13 * np.linalg.cond(B) * np.linalg.norm(ref)
        np.testing.assert_allclose(s.pinv(B), np.linalg.pinv(B), atol=1e-12 * np.linalg.cond(B))


def test_pinv_falls_back_to_svd_when_ill_conditioned_or_singular():
    rng = np.random.default_rng(3)
    s = PseudoInverseSolver(7)
    for svals in ([1, 1, 1, 1, 1, 1, 1e-12], [2, 1, 1, 1, 0.5, 0.0, 0.0], [1] * 6 + [1e-9]):
        B = _with_singular_values(rng, 7, svals)
        r = rng.normal(size=7)
        x = s.solve(B, r)
        assert s.used_svd
        np.testing.assert_array_equal(x, np.linalg.pinv(B) @ r)   # the same SVD pseudoinverse
    assert s.svd_count == 3
    # exactly singular (zero column): dgetrf reports it, SVD path
    B = np.eye(3)
    B[:, 1] = 0.0
    s3 = PseudoInverseSolver(3)
    np.testing.assert_array_equal(s3.solve(B, np.ones(3)), np.linalg.pinv(B) @ np.ones(3))
    assert s3.used_svd


def test_scalar_damped_and_svd_modes():
    s1 = PseudoInverseSolver(1)
    assert s1.solve(np.array([[4.0]]), np.array([2.0]))[0] == 0.5
    assert s1.solve(np.array([[0.0]]), np.array([2.0]))[0] == 0.0   # pinv(0) = 0
    rng = np.random.default_rng(4)
    B, r = rng.normal(size=(5, 5)), rng.normal(size=5)
    lam = 0.3
    d = PseudoInverseSolver(5, "damped", damping=lam).solve(B, r)
    np.testing.assert_allclose(d, np.linalg.solve(B.T @ B + lam ** 2 * np.eye(5), B.T @ r))
    np.testing.assert_allclose(PseudoInverseSolver(5, "svd").solve(B, r), np.linalg.pinv(B) @ r)


def test_feedback_linearizing_closed_form():
    rng = np.random.default_rng(5)
    cfg = FeedbackLinearizingNominalConfig(kp=5.0, kd=3.0)
    K = cfg.gain_matrix(14, 7)
    x, xr, xdr = rng.normal(size=14), rng.normal(size=14), rng.normal(size=14)
    f2, B = rng.normal(size=7), np.eye(7) + 0.2 * rng.normal(size=(7, 7))
    un = feedback_linearizing_nominal(f2, B, x - xr, xdr[7:], K, PseudoInverseSolver(7))
    e1, e2 = x[:7] - xr[:7], x[7:] - xr[7:]
    np.testing.assert_allclose(un, -np.linalg.pinv(B) @ (f2 + 5.0 * e1 + 3.0 * e2 - xdr[7:]), rtol=1e-10)
    # with B_hat = B and f2_hat = f2 the nominal loop is e'' + Kd e' + Kp e = 0
    qdd = f2 + B @ un
    np.testing.assert_allclose(qdd - xdr[7:], -5.0 * e1 - 3.0 * e2, atol=1e-10)


def test_duffing_nominal_closed_form():
    cfg = DuffingNominalConfig(eps_den=1e-4)
    x, xr = np.array([0.3, -0.2]), np.array([1.25, 0.0])
    un = duffing_nominal(0.7, 1.1, x - xr, 0.0, cfg)
    assert un == pytest.approx(-(0.7 + 1.0 * (0.3 - 1.25) + 2.0 * (-0.2)) / (1.1 + 1e-4))
    clip = DuffingNominalConfig(denominator="clip", gamma_lo=1.0)
    assert duffing_nominal(0.7, 0.2, x - xr, 0.0, clip) == pytest.approx(-(0.7 - 0.95 - 0.4) / 1.0)


def _eval(system, inputs):
    b = DiagramBuilder()
    sys_ = b.AddSystem(system)
    for name, v in inputs.items():
        src = b.AddSystem(ConstantVectorSource(np.asarray(v, float)))
        b.Connect(src.get_output_port(), sys_.GetInputPort(name))
    d = b.Build()
    return sys_.GetOutputPort("u_n").Eval(sys_.GetMyContextFromRoot(d.CreateDefaultContext()))


def test_nominal_blocks_match_numerics():
    rng = np.random.default_rng(6)
    x, xr, xdr = rng.normal(size=14), rng.normal(size=14), rng.normal(size=14)
    f2, B = rng.normal(size=7), np.eye(7) + 0.2 * rng.normal(size=(7, 7))
    cfg = FeedbackLinearizingNominalConfig(kp=5.0, kd=5.0)
    y = _eval(FeedbackLinearizingNominal(cfg), dict(x=x, x_ref=xr, xdot_ref=xdr, f_hat=f2,
                                                    B_hat=B.reshape(-1, order="F")))
    ref = feedback_linearizing_nominal(f2, B, x - xr, xdr[7:], cfg.gain_matrix(14, 7), PseudoInverseSolver(7))
    np.testing.assert_allclose(y, ref, rtol=1e-12)
    y = _eval(DuffingNominal(), dict(x=[0.1, 0.2], x_ref=[1.25, 0.0], f_hat=[0.5], B_hat=[1.2]))
    assert y[0] == pytest.approx(duffing_nominal(0.5, 1.2, np.array([0.1 - 1.25, 0.2]), 0.0, DuffingNominalConfig()))


def test_nominal_config_errors():
    with pytest.raises(ConfigError, match="kp"):
        FeedbackLinearizingNominalConfig(kp=-1.0, kd=1.0).validate()
    with pytest.raises(ConfigError, match="inverse"):
        FeedbackLinearizingNominalConfig(kp=1.0, kd=1.0, inverse="qr").validate()
    with pytest.raises(ConfigError, match="Kp"):
        FeedbackLinearizingNominalConfig(Kp=[[1.0, 2.0]]).gain_matrix(14, 7)
    with pytest.raises(ConfigError, match="eps_den"):
        DuffingNominalConfig(eps_den=-1.0).validate()
    with pytest.raises(ConfigError, match="K"):
        DuffingNominal(DuffingNominalConfig(K=[1.0, 2.0, 3.0]), num_states=2)
