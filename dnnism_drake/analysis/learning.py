"""How much the DNN-ISM networks learn, measured against the true dynamics (numpy only).

The estimates f̂_k = Φ̂(x_k) and B̂_k = vec⁻¹ Ψ̂(x_k) of (5.17) are compared, on the
controller's samples t_k, with the true f2(x_k) and B(x_k) of (5.72). Three figures
(issue 7, "learning shown against the truth"):

* the model error that matters for the control, r*: with the desired acceleration of the
  nominal law (5.73)

      a_d,k = q̈*_k − Kp e_q,k − Kd e_q̇,k,     e = x − x*,

  the torque the model-based ISM with the true model (the oracle structure S0) would apply
  is u*_k = M(q_k)(a_d,k − f2(x_k)) = B_k⁻¹(a_d,k − f2_k), and

      r*_k = (f2_k − f̂_k) + (B_k − B̂_k) u*_k  =  B̂_k (u_n,k − u*_k),

  the second form because (5.73) gives B̂_k u_n,k = a_d,k − f̂_k. r* is the acceleration the
  learned model gets wrong at the torque the true model asks for: zero iff u_n = u*;
  ``rms_model_err`` = sqrt(mean_k ||r*_k||²);
* ``rel_err_f`` = RMS_k ||f̂_k − f2_k|| / RMS_k ||f2_k||;
* ``rel_err_B`` = RMS_k ||B̂_k − B_k||_F / RMS_k ||B_k||_F.

Conventions: time along the first axis (``(N, m)`` vectors, ``(N, m, m)`` matrices); B̂ as
the controller logs it is vec(B̂), **column-major** (Def. 3.1), ``(N, m²)``:
:func:`unvec` turns it into ``(N, m, m)``. The true f2, B, M at logged states come from the
plant (for the Panda :func:`dnnism_drake.plants.panda.truth.true_dynamics_at`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


# ----------------------------------------------------------------------------- layout
def unvec(b, m: int | None = None) -> np.ndarray:
    """vec⁻¹ of column-major vectors: ``(N, m²)`` → ``(N, m, m)`` (a single ``(m²,)`` →
    ``(m, m)``); B[k][i, j] = b[k][j m + i] (Def. 3.1, the layout of Ψ̂'s output)."""
    b = np.asarray(b, dtype=float)
    single = b.ndim == 1
    b2 = b.reshape(1, -1) if single else b.reshape(b.shape[0], -1)
    if m is None:
        m = int(round(math.sqrt(b2.shape[1])))
    if m * m != b2.shape[1]:
        raise ValueError(f"unvec: {b2.shape[1]} entries per sample is not m² for m = {m}")
    B = b2.reshape(b2.shape[0], m, m).transpose(0, 2, 1)
    return B[0] if single else B


def _as_batch_matrix(A, m: int, name: str) -> np.ndarray:
    """(N, m, m) from (N, m, m) or column-major (N, m²)."""
    A = np.asarray(A, dtype=float)
    if A.ndim == 2 and A.shape[1] == m * m:
        return unvec(A, m)
    if A.ndim == 3 and A.shape[1:] == (m, m):
        return A
    raise ValueError(f"{name}: shape {A.shape}; expected (N, {m}, {m}) or column-major (N, {m * m})")


def _matvec(A, v) -> np.ndarray:
    """A_k v_k for every sample k: (N, m, m) x (N, m) → (N, m)."""
    return np.einsum("kij,kj->ki", A, v)


# ----------------------------------------------------------------------------- laws
def desired_acceleration(qdd_ref, e_q, e_qd, Kp, Kd) -> np.ndarray:
    """a_d = q̈* − Kp e_q − Kd e_q̇ of the nominal law (5.73), per sample.

    Args:
        qdd_ref: (N, m) q̈*(t_k); e_q, e_qd: (N, m) e = q − q*, q̇ − q̇*.
        Kp, Kd: (m, m) gains (a scalar is taken as that multiple of I).
    """
    qdd_ref, e_q, e_qd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (qdd_ref, e_q, e_qd))
    m = qdd_ref.shape[1]
    Kp = np.asarray(Kp, dtype=float) * (np.eye(m) if np.ndim(Kp) == 0 else 1.0)
    Kd = np.asarray(Kd, dtype=float) * (np.eye(m) if np.ndim(Kd) == 0 else 1.0)
    return qdd_ref - e_q @ Kp.T - e_qd @ Kd.T


def oracle_torque(M, a_d, f2) -> np.ndarray:
    """u* = M(q)(a_d − f2(x)) per sample: the torque of the model-based ISM with the true
    model (S0), i.e. (5.73) with f̂ = f2 and B̂ = B = M⁻¹. M: (N, m, m); a_d, f2: (N, m)."""
    a_d, f2 = np.atleast_2d(a_d), np.atleast_2d(f2)
    return _matvec(_as_batch_matrix(M, a_d.shape[1], "oracle_torque: M"), a_d - f2)


def model_error(f2, B, f_hat, B_hat, u_star) -> np.ndarray:
    """r* = (f2 − f̂) + (B − B̂) u* per sample, (N, m). B, B_hat: (N, m, m) or column-major
    (N, m²)."""
    f2, f_hat, u_star = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (f2, f_hat, u_star))
    m = f2.shape[1]
    dB = _as_batch_matrix(B, m, "model_error: B") - _as_batch_matrix(B_hat, m, "model_error: B_hat")
    return (f2 - f_hat) + _matvec(dB, u_star)


def model_error_from_nominal(B_hat, u_n, u_star) -> np.ndarray:
    """B̂ (u_n − u*) per sample: equal to :func:`model_error` when u_n is (5.73) with the
    same x_k and gains (the identity of the module docstring)."""
    u_n, u_star = np.atleast_2d(u_n), np.atleast_2d(u_star)
    return _matvec(_as_batch_matrix(B_hat, u_n.shape[1], "model_error_from_nominal: B_hat"), u_n - u_star)


# ----------------------------------------------------------------------------- figures
def rms_norm(y) -> float:
    """sqrt(mean_k ||y_k||²), the Euclidean (vectors) or Frobenius (matrices) norm of each
    sample (NaN for no sample)."""
    y = np.asarray(y, dtype=float)
    if y.shape[0] == 0:
        return math.nan
    return float(np.sqrt(np.mean(np.sum(y.reshape(y.shape[0], -1) ** 2, axis=1))))


def relative_rms_error(estimate, truth) -> float:
    """RMS_k ||estimate_k − truth_k|| / RMS_k ||truth_k|| (Frobenius for matrices); NaN for
    no sample or a zero truth. Shapes must agree."""
    estimate, truth = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    if estimate.shape != truth.shape:
        raise ValueError(f"relative_rms_error: shapes {estimate.shape} and {truth.shape} differ")
    den = rms_norm(truth)
    if not (den > 0):
        return math.nan
    return rms_norm(estimate - truth) / den


@dataclasses.dataclass(frozen=True)
class LearningErrors:
    """The learning figures of one run over a window (see the module docstring).

    Attributes:
        rms_model_err: RMS ||r*|| [rad/s²].
        rel_err_f: RMS ||f̂ − f2|| / RMS ||f2||.
        rel_err_B: RMS ||B̂ − B||_F / RMS ||B||_F.
        identity_residual: max_k ||r*_k − B̂_k(u_n,k − u*_k)|| / max(1, max_k ||r*_k||)
            (NaN when u_n was not given): the check that the logs are of the same sample
            (round-off, ~1e-13, when they are).
        samples: the number of samples used.
    """

    rms_model_err: float
    rel_err_f: float
    rel_err_B: float
    identity_residual: float
    samples: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class LearningSeries:
    """Per-sample norms of the model errors (time-major, one entry per sample).

    Attributes:
        t: (N,) the sample times (NaN-free; ``arange(N)`` when none were given).
        model_err: ||r*_k|| [rad/s²].
        f_err, f_norm: ||f̂_k − f2_k|| and ||f2_k||.
        B_err, B_norm: ||B̂_k − B_k||_F and ||B_k||_F.
        identity_gap: ||r*_k − B̂_k(u_n,k − u*_k)|| (NaN when u_n was not given).
    """

    t: np.ndarray
    model_err: np.ndarray
    f_err: np.ndarray
    f_norm: np.ndarray
    B_err: np.ndarray
    B_norm: np.ndarray
    identity_gap: np.ndarray

    def errors(self, t0: float = -math.inf, t1: float = math.inf) -> LearningErrors:
        """The :class:`LearningErrors` over the samples with t0 <= t <= t1 (NaN if none)."""
        w = (self.t >= t0) & (self.t <= t1)
        n = int(np.count_nonzero(w))
        if n == 0:
            return LearningErrors(math.nan, math.nan, math.nan, math.nan, 0)

        def rms(v):
            return float(np.sqrt(np.mean(v[w] ** 2)))

        def ratio(a, b):
            d = rms(b)
            return rms(a) / d if d > 0 else math.nan

        gap = self.identity_gap[w]
        resid = math.nan if np.all(np.isnan(gap)) else \
            float(np.max(gap) / max(1.0, float(np.max(self.model_err[w]))))
        return LearningErrors(rms_model_err=rms(self.model_err), rel_err_f=ratio(self.f_err, self.f_norm),
                              rel_err_B=ratio(self.B_err, self.B_norm), identity_residual=resid, samples=n)


def _norms(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return np.sqrt(np.sum(a.reshape(a.shape[0], -1) ** 2, axis=1))


def learning_series(*, f2, B, M, f_hat, B_hat, qdd_ref, e_q, e_qd, Kp, Kd, u_n=None, t=None) -> LearningSeries:
    """The per-sample model errors from per-sample truth, estimates and tracking errors.

    Args:
        f2, B, M: (N, m), (N, m, m), (N, m, m) the true f2(x_k), B(x_k) = M(q_k)⁻¹ and M(q_k).
        f_hat, B_hat: (N, m) and (N, m²) column-major (or (N, m, m)) the estimates of the
            same samples.
        qdd_ref, e_q, e_qd, Kp, Kd: as :func:`desired_acceleration`.
        u_n: optional (N, m) logged nominal control of the same samples, for the identity
            check (``identity_gap``).
        t: optional (N,) sample times (for windows).
    """
    f2 = np.atleast_2d(np.asarray(f2, dtype=float))
    f_hat = np.atleast_2d(np.asarray(f_hat, dtype=float))
    m = f2.shape[1]
    B = _as_batch_matrix(B, m, "learning_series: B")
    B_hat = _as_batch_matrix(B_hat, m, "learning_series: B_hat")
    if f_hat.shape != f2.shape:
        raise ValueError(f"learning_series: f_hat has shape {f_hat.shape}; f2 has {f2.shape}")
    a_d = desired_acceleration(qdd_ref, e_q, e_qd, Kp, Kd)
    u_star = oracle_torque(M, a_d, f2)
    r = model_error(f2, B, f_hat, B_hat, u_star)
    N = r.shape[0]
    gap = np.full(N, math.nan) if u_n is None else _norms(r - model_error_from_nominal(B_hat, u_n, u_star))
    t = np.arange(N, dtype=float) if t is None else np.asarray(t, dtype=float).reshape(-1)
    return LearningSeries(t=t, model_err=_norms(r), f_err=_norms(f_hat - f2), f_norm=_norms(f2),
                          B_err=_norms(B_hat - B), B_norm=_norms(B), identity_gap=gap)


def learning_errors(*, f2, B, M, f_hat, B_hat, qdd_ref, e_q, e_qd, Kp, Kd, u_n=None) -> LearningErrors:
    """The learning figures over all the samples given (:func:`learning_series` then
    :meth:`LearningSeries.errors`)."""
    return learning_series(f2=f2, B=B, M=M, f_hat=f_hat, B_hat=B_hat, qdd_ref=qdd_ref, e_q=e_q, e_qd=e_qd,
                           Kp=Kp, Kd=Kd, u_n=u_n).errors()


def learning_series_from_logs(*, t, f_hat, B_hat, t_x, x, reference, truth, K, t0: float = -math.inf,
                              t1: float = math.inf, u_n=None, tol: float = 1e-8) -> LearningSeries:
    """:func:`learning_series` on the controller samples t_k in [t0, t1] of a run's logs.

    Args:
        t: (N,) the sample times t_k of the logged estimates, already re-timed to the sample
            that computed them (e.g. ``LoopRun.t_log``: a log sink publishing at t_k holds
            the sample of t_{k-1}; :mod:`dnnism_drake.loops.logs`).
        f_hat, B_hat: (N, m) and (N, m²) (column-major) the logged f̂_k, vec(B̂_k).
        t_x, x: a plant-state log that has x(t_k) for every t_k of the window (e.g. the
            full-rate ``LoopRun.t``, ``LoopRun.x``), x = [q; q̇] (size 2m).
        reference: ``reference(t) -> (q*, q̇*, q̈*)``, each (N, m) (e.g. ``Loop.reference_at``).
        truth: ``truth(X) -> (f2, B, M)`` at the (N, 2m) states X (e.g. ``lambda X:
            station_true_dynamics_at(loop.plant, X)`` of :mod:`dnnism_drake.plants.panda.truth`).
        K: [Kp Kd], the m x 2m gain of the nominal law (5.73)
            (``FeedbackLinearizingNominalConfig.gain_matrix(n, m)``).
        t0, t1: the closed window [s] (default: every sample).
        u_n: (N, m) the logged u_n,k, for the identity check (recommended: a gap above
            round-off means the logs are not of the same sample).
        tol: how close [s] a state sample must be to t_k.

    Raises:
        ValueError: the state log has no sample within ``tol`` of some t_k in the window.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    t_x = np.asarray(t_x, dtype=float).reshape(-1)
    w = (t >= t0) & (t <= t1)
    tk = t[w]
    f_hat = np.asarray(f_hat, dtype=float)
    m = f_hat.shape[1]
    if tk.size == 0:
        z = np.zeros(0)
        return LearningSeries(z, z, z, z, z, z, z)
    idx = np.clip(np.searchsorted(t_x, tk), 0, max(t_x.size - 1, 0))
    prev = np.clip(idx - 1, 0, None)
    idx = np.where(np.abs(t_x[prev] - tk) < np.abs(t_x[idx] - tk), prev, idx)
    gap = np.abs(t_x[idx] - tk)
    if gap.max() > tol:
        k = int(np.argmax(gap))
        raise ValueError(f"learning_series_from_logs: the state log has no sample at t_k = {tk[k]:.9g} s "
                         f"(nearest {t_x[idx[k]]:.9g} s); log x at every controller sample")
    X = np.asarray(x, dtype=float)[idx]
    q_ref, qd_ref, qdd_ref = (np.asarray(a, dtype=float).reshape(tk.size, -1) for a in reference(tk))
    f2, B, M = truth(X)
    K = np.asarray(K, dtype=float)
    e = X - np.hstack([q_ref, qd_ref])
    return learning_series(f2=f2, B=B, M=M, f_hat=f_hat[w], B_hat=np.asarray(B_hat, dtype=float)[w],
                           qdd_ref=qdd_ref, e_q=e[:, :m], e_qd=e[:, m:], Kp=K[:, :m], Kd=K[:, m:],
                           u_n=None if u_n is None else np.asarray(u_n, dtype=float)[w], t=tk)


def learning_errors_from_logs(**kwargs) -> LearningErrors:
    """:func:`learning_series_from_logs` (same arguments) reduced to :class:`LearningErrors`."""
    return learning_series_from_logs(**kwargs).errors()
