"""The learning figures against the truth (dnnism_drake.analysis.learning)."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.analysis import learning as Lr


def _spd(rng, N, m, lo=0.5):
    A = rng.normal(size=(N, m, m))
    return A @ A.transpose(0, 2, 1) + lo * np.eye(m)


def test_unvec_is_column_major_and_inverts_fortran_vec():
    rng = np.random.default_rng(0)
    B = rng.normal(size=(5, 3, 3))
    b = np.stack([Bk.reshape(-1, order="F") for Bk in B])
    np.testing.assert_array_equal(Lr.unvec(b), B)
    np.testing.assert_array_equal(Lr.unvec(b[2], 3), B[2])
    assert Lr.unvec(b)[0, 1, 0] == b[0, 1] and Lr.unvec(b)[0, 0, 1] == b[0, 3]
    with pytest.raises(ValueError):
        Lr.unvec(np.ones((2, 5)), 2)


def test_scalar_case_by_hand():
    # m = 1: a_d = qdd* - kp e - kd ed; u* = M (a_d - f2); r* = (f2 - fh) + (b - bh) u*
    f2, b, fh, bh = 0.3, 2.0, 0.1, 1.5
    M = 1.0 / b
    qdd, e, ed, kp, kd = 1.0, 0.2, -0.4, 5.0, 3.0
    a_d = qdd - kp * e - kd * ed
    u_star = M * (a_d - f2)
    r = (f2 - fh) + (b - bh) * u_star
    got = Lr.learning_errors(f2=[[f2]], B=[[b]], M=[[[M]]], f_hat=[[fh]], B_hat=[[bh]], qdd_ref=[[qdd]],
                             e_q=[[e]], e_qd=[[ed]], Kp=kp, Kd=kd)
    assert got.rms_model_err == pytest.approx(abs(r), rel=1e-14)
    assert got.rel_err_f == pytest.approx(abs(fh - f2) / abs(f2))
    assert got.rel_err_B == pytest.approx(abs(bh - b) / abs(b))
    assert math.isnan(got.identity_residual) and got.samples == 1


def test_exact_model_gives_zero_error_and_known_relative_errors():
    rng = np.random.default_rng(1)
    N, m = 50, 4
    M = _spd(rng, N, m)
    B = np.linalg.inv(M)
    f2 = rng.normal(size=(N, m))
    args = dict(f2=f2, B=B, M=M, qdd_ref=rng.normal(size=(N, m)), e_q=rng.normal(size=(N, m)),
                e_qd=rng.normal(size=(N, m)), Kp=2.0, Kd=3.0)
    exact = Lr.learning_errors(f_hat=f2, B_hat=B, **args)
    assert exact.rms_model_err == 0.0 and exact.rel_err_f == 0.0 and exact.rel_err_B == 0.0
    # a 10 % scaling of both estimates: relative errors are exactly 0.1
    scaled = Lr.learning_errors(f_hat=1.1 * f2, B_hat=0.9 * B, **args)
    assert scaled.rel_err_f == pytest.approx(0.1, rel=1e-12)
    assert scaled.rel_err_B == pytest.approx(0.1, rel=1e-12)
    # r* = -0.1 f2 + 0.1 B u* = 0.1 (a_d - 2 f2)
    a_d = Lr.desired_acceleration(args["qdd_ref"], args["e_q"], args["e_qd"], 2.0, 3.0)
    assert scaled.rms_model_err == pytest.approx(Lr.rms_norm(0.1 * (a_d - 2 * f2)), rel=1e-12)
    # column-major vec(B_hat) is read as the controller logs it
    b_vec = np.stack([Bk.reshape(-1, order="F") for Bk in 0.9 * B])
    assert Lr.learning_errors(f_hat=1.1 * f2, B_hat=b_vec, **args) == scaled


def test_matrix_gains_and_rms_helpers():
    rng = np.random.default_rng(2)
    Kp, Kd = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    e, ed, qdd = rng.normal(size=(7, 3)), rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    want = np.stack([qdd[k] - Kp @ e[k] - Kd @ ed[k] for k in range(7)])
    np.testing.assert_allclose(Lr.desired_acceleration(qdd, e, ed, Kp, Kd), want, rtol=1e-13)
    assert Lr.rms_norm(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(5 / math.sqrt(2))
    assert Lr.rms_norm(np.ones((4, 2, 2))) == pytest.approx(2.0)   # Frobenius per sample
    assert math.isnan(Lr.rms_norm(np.zeros((0, 3))))
    assert math.isnan(Lr.relative_rms_error(np.ones((2, 2)), np.zeros((2, 2))))
    with pytest.raises(ValueError):
        Lr.relative_rms_error(np.ones((2, 2)), np.ones((2, 3)))


def test_identity_r_star_equals_bhat_times_nominal_gap_with_the_controllers_law():
    """r* = B_hat (u_n - u*) when u_n is the controller's own (5.73) at the same x_k: one
    sample of the Panda DnnIsmController (random weights, Kp != Kd), any true M and f2."""
    from pydrake.systems.analysis import Simulator

    from dnnism_drake.control.dnn_ism import DnnIsmController
    from dnnism_drake.control.dnn_ism_math import panda_sim_config
    from dnnism_drake.control.nominal_math import FeedbackLinearizingNominalConfig

    cfg = panda_sim_config(seed=3)
    cfg = dataclasses.replace(cfg, nominal=FeedbackLinearizingNominalConfig(kp=3.0, kd=7.0))
    ctrl = DnnIsmController(cfg, name="c")
    rng = np.random.default_rng(4)
    m = 7
    x = np.r_[rng.uniform(-1, 1, m), rng.uniform(-0.5, 0.5, m)]
    x_ref = x + 0.05 * rng.normal(size=2 * m)
    xdot_ref = rng.normal(size=2 * m)
    ctx = ctrl.CreateDefaultContext()
    for name, v in (("x", x), ("x_ref", x_ref), ("xdot_ref", xdot_ref)):
        ctrl.GetInputPort(name).FixValue(ctx, v)
    sim = Simulator(ctrl, ctx)
    sim.AdvanceTo(0.5 * cfg.period)        # the sample at t0 = 0 only
    f_hat = ctrl.GetOutputPort("f_hat").Eval(ctx)[None]
    B_hat = ctrl.GetOutputPort("B_hat").Eval(ctx)[None]
    u_n = ctrl.GetOutputPort("u_n").Eval(ctx)[None]
    M = _spd(rng, 1, m)
    f2 = rng.normal(size=(1, m))
    e = (x - x_ref)[None]
    got = Lr.learning_errors(f2=f2, B=np.linalg.inv(M), M=M, f_hat=f_hat, B_hat=B_hat,
                             qdd_ref=xdot_ref[None, m:], e_q=e[:, :m], e_qd=e[:, m:], Kp=3.0, Kd=7.0,
                             u_n=u_n)
    assert got.rms_model_err > 1e-3           # the random nets are far from this truth
    assert got.identity_residual < 1e-12
    # the wrong gains (Kp and Kd swapped) break the identity: the check can fail
    bad = Lr.learning_errors(f2=f2, B=np.linalg.inv(M), M=M, f_hat=f_hat, B_hat=B_hat,
                             qdd_ref=xdot_ref[None, m:], e_q=e[:, :m], e_qd=e[:, m:], Kp=7.0, Kd=3.0,
                             u_n=u_n)
    assert bad.identity_residual > 1e-3


def test_oracle_torque_is_the_inverse_of_the_acceleration_map():
    # with u = u*, the true plant accelerates as asked: f2 + B u* = a_d
    rng = np.random.default_rng(5)
    M = _spd(rng, 20, 7)
    f2, a_d = rng.normal(size=(20, 7)), rng.normal(size=(20, 7))
    u = Lr.oracle_torque(M, a_d, f2)
    np.testing.assert_allclose(f2 + np.einsum("kij,kj->ki", np.linalg.inv(M), u), a_d, atol=1e-10)


def test_from_logs_picks_the_state_of_each_sample_and_detects_a_one_sample_shift():
    """Synthetic logs: a 'controller' computes f_hat, B_hat and the (5.73) u_n from x(t_k) every
    Ts; the estimates are logged every 10 samples. Read on the right sample times, the identity
    holds to round-off; one sample off (a log that was not re-timed), it does not."""
    rng = np.random.default_rng(6)
    m, Ts, N = 2, 1e-3, 400
    t_x = np.arange(N) * Ts
    x = np.cumsum(rng.normal(scale=0.05, size=(N, 2 * m)), axis=0)
    ref = lambda t: (np.stack([np.sin(t), np.cos(t)], 1), np.stack([np.cos(t), -np.sin(t)], 1),  # noqa: E731
                     np.stack([-np.sin(t), -np.cos(t)], 1))
    K = np.hstack([2.0 * np.eye(m), 3.0 * np.eye(m)])
    W = rng.normal(size=(m, 2 * m))

    def truth(X):
        M = np.stack([np.array([[2.0 + np.cos(X[k, 1]), 0.3], [0.3, 1.0]]) for k in range(X.shape[0])])
        return np.sin(X[:, m:]), np.linalg.inv(M), M

    f_hat = np.tanh(x @ W.T)
    B_hat = np.stack([np.eye(m) * (1.0 + 0.1 * np.sin(xk[0])) for xk in x])
    q, qd, qdd = ref(t_x)
    e = x - np.hstack([q, qd])
    a_d = qdd - e @ K.T
    u_n = np.linalg.solve(B_hat, (a_d - f_hat)[..., None])[..., 0]
    b_vec = np.stack([Bk.reshape(-1, order="F") for Bk in B_hat])
    sel = np.arange(5, N, 10)
    args = dict(t_x=t_x, x=x, reference=ref, truth=truth, K=K, t0=0.05, t1=0.35)
    good = Lr.learning_errors_from_logs(t=t_x[sel], f_hat=f_hat[sel], B_hat=b_vec[sel], u_n=u_n[sel], **args)
    assert good.samples == 30 and good.identity_residual < 1e-13 and good.rms_model_err > 0.1
    whole = Lr.learning_series_from_logs(t=t_x[sel], f_hat=f_hat[sel], B_hat=b_vec[sel], u_n=u_n[sel],
                                         **dict(args, t0=-np.inf, t1=np.inf))
    assert whole.t.size == sel.size and whole.errors(0.05, 0.35) == good
    late = Lr.learning_errors_from_logs(t=t_x[sel] + Ts, f_hat=f_hat[sel], B_hat=b_vec[sel], u_n=u_n[sel], **args)
    assert late.identity_residual > 1e-4
    with pytest.raises(ValueError, match="no sample at"):
        Lr.learning_errors_from_logs(t=t_x[sel] + 0.5 * Ts, f_hat=f_hat[sel], B_hat=b_vec[sel], **args)
    empty = Lr.learning_errors_from_logs(t=t_x[sel], f_hat=f_hat[sel], B_hat=b_vec[sel], **dict(args, t0=5.0, t1=6.0))
    assert empty.samples == 0 and math.isnan(empty.rms_model_err)
