"""Nominal control laws u_n of the DNN-ISM experiments, pure numpy (never imports pydrake).

* Duffing, eq. (5.71) (m = 1)::

      u_n = -( Phi_hat(x) + K (x - x*) - x2*' ) / ( Psi_hat(x) + eps_den ),   K = [1 2]

  In sliding mode the nominal loop is e1'' + 2 e1' + e1 = 0. eps_den biases the set point by
  about eps_den Phi_hat/Psi_hat (spec P7), hence the default 1e-4 (review-ch5 §3); the
  ``"clip"`` denominator max(Psi_hat, gamma_lo) is the alternative of spec P6/P7. The feed-
  forward term -x2*' is not printed in (5.71), whose reference is piecewise constant (x2*' = 0
  there); it is kept (``feedforward=True``) so that the law stays the m = 1 case of (5.73).
* Feedback linearisation, eq. (5.73)::

      u_n = -B_hat^+ ( f2_hat + Kp (x1 - x1*) + Kd (x2 - x2*) - x2*' )

  with ^+ the Moore-Penrose pseudoinverse (Def. 4.2). Nominal loop e'' + Kd e' + Kp e = 0.
  ``inverse="pinv"`` (default, faithful) computes B_hat^+ r fast: for a square B_hat that is
  well conditioned the pseudoinverse IS the inverse, so it inverts by LU (LAPACK
  dgetrf/dgetri) and falls back to the SVD pseudoinverse (``numpy.linalg.pinv`` with
  ``rcond``) only when the reciprocal 1-norm condition number 1/(||B||_1 ||B^-1||_1) (exact
  from the inverse; cheaper here than dgecon's estimate) is below ``lu_rcond_min``.
  ``inverse="damped"`` is damped least squares (B^T B + lambda^2 I)^{-1} B^T r (spec P8);
  ``inverse="svd"`` always calls numpy.linalg.pinv (reference; slow).
* External (:class:`ExternalNominalConfig`): u_n comes from outside the controller (an MPC,
  a CBF-QP, a human-reference law of Ch. 6, 9, 10) through its ``u_n`` input port.

Each law is one class (:class:`DuffingNominalLaw`, :class:`FeedbackLinearizingLaw`), called
by the composite controller and by the modular blocks alike; :func:`duffing_nominal` and
:func:`feedback_linearizing_nominal` are convenience wrappers around them.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np
from scipy.linalg import lapack as _lapack

_getrf, _getri, _lange = _lapack.dgetrf, _lapack.dgetri, _lapack.dlange

from dnnism_drake.errors import ConfigError, as_matrix, as_vector, check_positive

INVERSE_MODES = ("pinv", "damped", "svd")


@dataclasses.dataclass
class DuffingNominalConfig:
    """The Duffing nominal law (5.71) (m = 1).

    Attributes:
        K: the row gain on e = x - x* (size n); [1, 2] gives e1'' + 2 e1' + e1 = 0 (5.71).
        eps_den: the "small design parameter" epsilon of (5.71) [NOT REPORTED]; 1e-4 because
            the set-point bias is about eps_den Phi_hat/Psi_hat (spec P7, review-ch5 §3).
        denominator: ``"eps"`` = Psi_hat + eps_den (literal) or ``"clip"`` =
            max(Psi_hat, gamma_lo) (spec P6, a documented alternative).
        gamma_lo: the lower eigenvalue bound of B (Ass. 5.2) used by ``"clip"``; 1 for the
            Duffing, where B = 1.
        feedforward: subtract x2*' (zero for the piecewise-constant Duffing reference, so
            (5.71) is unchanged); see the module docstring.
    """

    K: list[float] = dataclasses.field(default_factory=lambda: [1.0, 2.0])
    eps_den: float = 1e-4
    denominator: str = "eps"
    gamma_lo: float = 1.0
    feedforward: bool = True

    def validate(self, where: str = "DuffingNominalConfig") -> None:
        as_vector(where, "K", self.K)
        v = float(self.eps_den)
        if not (math.isfinite(v) and v >= 0.0):
            raise ConfigError(f"{where}.eps_den={self.eps_den!r} must be finite and >= 0")
        if self.denominator not in ("eps", "clip"):
            raise ConfigError(f"{where}.denominator={self.denominator!r}; allowed: 'eps', 'clip'")
        check_positive(where, "gamma_lo", self.gamma_lo)


@dataclasses.dataclass
class FeedbackLinearizingNominalConfig:
    """The feedback-linearising nominal law (5.73).

    Attributes:
        kp: Kp = kp I when ``Kp`` is empty. Plant-specific, not set by default (0): 5 in
            §5.5.2, 1 on the real robot (§5.6).
        kd: Kd = kd I when ``Kd`` is empty (not set by default; 5 in §5.5.2).
        Kp: optional m x (n - m) matrix (nested list) overriding ``kp``.
        Kd: optional m x m matrix overriding ``kd``.
        inverse: ``"pinv"`` (Moore-Penrose, faithful; fast LU path), ``"damped"`` (damped
            least squares, spec P8) or ``"svd"`` (always numpy.linalg.pinv).
        damping: lambda of the damped inverse [NOT REPORTED]; 0.05 is the review-ch5 §2.2 value.
        rcond: relative singular-value cutoff of the SVD pseudoinverse (numpy's default 1e-15).
        lu_rcond_min: below this reciprocal 1-norm condition number of B_hat the LU inverse
            is replaced by the SVD pseudoinverse [implementation choice: above it pinv and the
            inverse agree to about 1e-8 relative].
    """

    kp: float = 0.0
    kd: float = 0.0
    Kp: list[list[float]] = dataclasses.field(default_factory=list)
    Kd: list[list[float]] = dataclasses.field(default_factory=list)
    inverse: str = "pinv"
    damping: float = 0.05
    rcond: float = 1e-15
    lu_rcond_min: float = 1e-8

    def validate(self, where: str = "FeedbackLinearizingNominalConfig") -> None:
        for name in ("kp", "kd"):
            v, M = getattr(self, name), getattr(self, name.capitalize())
            if len(M) == 0 and name == "kd" and v == 0.0:
                raise ConfigError(f"{where}.{name} is not set (0): it depends on the plant; e.g. "
                                  "panda_sim_config() uses kp = kd = 5")
            if len(M) == 0:
                check_positive(where, name, v, allow_zero=name == "kp")     # kp = 0: not set, checked by gain_matrix
        if self.inverse not in INVERSE_MODES:
            raise ConfigError(f"{where}.inverse={self.inverse!r}; allowed: {INVERSE_MODES}")
        check_positive(where, "damping", self.damping)
        check_positive(where, "rcond", self.rcond)
        check_positive(where, "lu_rcond_min", self.lu_rcond_min)

    def gain_matrix(self, n: int, m: int, where: str = "FeedbackLinearizingNominalConfig") -> np.ndarray:
        """K = [Kp Kd] (m x n), so that Kp e1 + Kd e2 = K e."""
        p = n - m
        if p == 0:
            Kp = np.zeros((m, 0))                       # no x1 part (sliding.f1 = 'none'): u_n = B^+(x*' - f - Kd e)
        elif len(self.Kp) == 0:
            if self.kp == 0.0:
                raise ConfigError(f"{where}.kp is not set (0): it depends on the plant; e.g. "
                                  "panda_sim_config() uses kp = kd = 5")
            if p != m:
                raise ConfigError(f"{where}.Kp is empty, and kp={self.kp!r} * I needs n - m = m; "
                                  f"got n={n}, m={m}; give Kp as an m x (n - m) matrix")
            Kp = float(self.kp) * np.eye(m)
        else:
            Kp = as_matrix(where, "Kp", self.Kp, rows=m, cols=p)
        Kd = float(self.kd) * np.eye(m) if len(self.Kd) == 0 else as_matrix(where, "Kd", self.Kd, rows=m, cols=m)
        return np.hstack([Kp, Kd])


class PseudoInverseSolver:
    """Computes B^+ r for a square B, fast: LU when well conditioned, SVD otherwise.

    Args:
        m: the size of B.
        mode: ``"pinv"``, ``"damped"`` or ``"svd"`` (see the module docstring).
        damping: lambda of the damped mode.
        rcond: the SVD cutoff (numpy.linalg.pinv's ``rcond``).
        lu_rcond_min: the dgecon threshold below which ``"pinv"`` uses the SVD.

    Attributes:
        used_svd: whether the last :meth:`solve` took the SVD path.
        svd_count: how many solves took it so far (diagnostic; scratch, not state).
    """

    def __init__(self, m: int, mode: str = "pinv", *, damping: float = 0.05, rcond: float = 1e-15,
                 lu_rcond_min: float = 1e-8):
        if mode not in INVERSE_MODES:
            raise ValueError(f"PseudoInverseSolver: mode={mode!r}; allowed: {INVERSE_MODES}")
        self.m = int(m)
        self.mode = mode
        self.damping = float(damping)
        self.rcond = float(rcond)
        self.lu_rcond_min = float(lu_rcond_min)
        self._eye_l2 = (self.damping ** 2) * np.eye(self.m)
        self.used_svd = False
        self.svd_count = 0

    def pinv(self, B) -> np.ndarray:
        """The matrix B^+ (same paths as :meth:`solve`; for tests and diagnostics)."""
        return np.column_stack([self.solve(B, e) for e in np.eye(self.m)])

    def solve(self, B, r, out=None) -> np.ndarray:
        """Returns B^+ r (or the damped solution); ``out`` receives it if given."""
        m = self.m
        if out is None:
            out = np.empty(m)
        self.used_svd = False
        if self.mode == "damped":
            out[:] = np.linalg.solve(B.T @ B + self._eye_l2, B.T @ r)
            return out
        if self.mode == "svd":
            np.dot(np.linalg.pinv(B, rcond=self.rcond), r, out=out)
            self.used_svd = True
            return out
        if m == 1:
            b = float(B[0, 0]) if np.ndim(B) == 2 else float(np.asarray(B).reshape(-1)[0])
            out[0] = float(r[0]) / b if b != 0.0 else 0.0  # pinv of a 1x1 (rcond is relative)
            return out
        # LU, explicit inverse, exact 1-norm reciprocal condition number 1/(||B||_1 ||B^-1||_1)
        lu, piv, info = _getrf(B)
        if info == 0:
            inv, info = _getri(lu, piv, overwrite_lu=1)
            if info == 0:
                rc = 1.0 / (_lange(b"1", B) * _lange(b"1", inv))
                if rc >= self.lu_rcond_min:
                    inv.dot(r, out=out)
                    return out
        if not np.all(np.isfinite(B)):   # NaN/inf weights or state: the step's own check names the block
            out[:] = np.nan
            return out
        self.used_svd = True
        self.svd_count += 1
        np.dot(np.linalg.pinv(np.asarray(B), rcond=self.rcond), r, out=out)
        return out


@dataclasses.dataclass
class ExternalNominalConfig:
    """u_n is not computed by the controller: it comes in on the ``u_n`` input port.

    The block that computes it (an MPC, a QP, a human-reference law) can read the controller's
    ``f_hat_now`` / ``B_hat_now`` outputs: Phi_hat(x(t)) and B_hat(x(t)) with the weights of
    the current sample, computed from the ``x`` input and the state (no dependence on
    ``u_n``, so no algebraic loop). At a sample time t_k they equal the f_hat_k, B_hat_k the
    controller uses in that sample's update.
    """


class DuffingNominalLaw:
    """u_n of (5.71) for m = 1: -(f2_hat + K e - x2*') / den(B_hat) (the one implementation).

    Args:
        config: K, eps_den, the denominator mode, the feed-forward flag.
        n: the state size (K has n entries).
    """

    def __init__(self, config: DuffingNominalConfig, n: int, where: str = "DuffingNominalConfig"):
        config.validate(where)
        self.config = config
        self.K = as_vector(where, "K", config.K, size=int(n))
        self._clip = config.denominator == "clip"
        self.used_svd = False

    def __call__(self, e, xdot2_ref, f2_hat, B_hat, out) -> np.ndarray:
        """Writes u_n into ``out`` (size 1) and returns it; B_hat is 1 x 1 (or size 1)."""
        c = self.config
        num = float(f2_hat[0]) + float(self.K.dot(e))
        if c.feedforward:
            num -= float(xdot2_ref[0])
        b = float(B_hat[0, 0]) if np.ndim(B_hat) == 2 else float(B_hat[0])
        den = max(b, c.gamma_lo) if self._clip else b + c.eps_den
        out[0] = -num / den
        return out


class FeedbackLinearizingLaw:
    """u_n of (5.73): -B_hat^+ (f2_hat + Kp e1 + Kd e2 - x2*'), computed as
    B_hat^+ (x2*' - f2_hat - K e) with K = [Kp Kd] (the one implementation).

    Attributes:
        used_svd: whether the last call took the SVD pseudoinverse (ill-conditioned B_hat).
    """

    def __init__(self, config: FeedbackLinearizingNominalConfig, n: int, m: int,
                 where: str = "FeedbackLinearizingNominalConfig"):
        config.validate(where)
        self.config = config
        self.K = config.gain_matrix(int(n), int(m), where)
        self.solver = PseudoInverseSolver(int(m), config.inverse, damping=config.damping, rcond=config.rcond,
                                          lu_rcond_min=config.lu_rcond_min)
        self._r = np.zeros(int(m))
        self.used_svd = False

    def __call__(self, e, xdot2_ref, f2_hat, B_hat, out) -> np.ndarray:
        """Writes u_n into ``out`` and returns it; B_hat is m x m (Fortran order is fastest)."""
        fl_nominal_kernel(self.K, self.solver, e, xdot2_ref, f2_hat, B_hat, self._r, out)
        self.used_svd = self.solver.used_svd
        return out


def fl_nominal_kernel(K, solver: PseudoInverseSolver, e, xdot2_ref, f2_hat, B_hat, r, out) -> np.ndarray:
    """The arithmetic of (5.73): r = x2*' - (K e + f2_hat), u_n = B_hat^+ r into ``out``."""
    K.dot(e, out=r)
    r += f2_hat
    np.subtract(xdot2_ref, r, out=r)
    return solver.solve(B_hat, r, out=out)


def make_nominal_law(config, n: int, m: int, where: str = "nominal"):
    """The law object of a nominal config, or None for :class:`ExternalNominalConfig`."""
    if isinstance(config, DuffingNominalConfig):
        if m != 1:
            raise ConfigError(f"{where}: DuffingNominalConfig (5.71) is for m = 1; got num_inputs={m}")
        return DuffingNominalLaw(config, n, where)
    if isinstance(config, FeedbackLinearizingNominalConfig):
        return FeedbackLinearizingLaw(config, n, m, where)
    if isinstance(config, ExternalNominalConfig):
        return None
    raise ConfigError(f"{where}={config!r} must be a DuffingNominalConfig, a FeedbackLinearizingNominalConfig "
                      "or an ExternalNominalConfig")


def duffing_nominal(f2_hat: float, B_hat: float, e, xdot2_ref: float, config: DuffingNominalConfig,
                    K=None) -> float:
    """u_n of (5.71) for m = 1: -(f2_hat + K e - x2*') / den(B_hat) (wraps :class:`DuffingNominalLaw`)."""
    cfg = config if K is None else dataclasses.replace(config, K=list(np.asarray(K, dtype=float).reshape(-1)))
    e = np.asarray(e, dtype=float)
    law = DuffingNominalLaw(cfg, e.size)
    return float(law(e, [xdot2_ref], [f2_hat], np.array([[float(B_hat)]]), np.zeros(1))[0])


def feedback_linearizing_nominal(f2_hat, B_hat, e, xdot2_ref, K, solver: PseudoInverseSolver,
                                 out=None) -> np.ndarray:
    """u_n of (5.73): -B_hat^+ (f2_hat + K e - x2*'), K = [Kp Kd] (the arithmetic of
    :class:`FeedbackLinearizingLaw`)."""
    K = np.asarray(K, dtype=float)
    out = np.empty(K.shape[0]) if out is None else out
    return fl_nominal_kernel(K, solver, np.asarray(e, dtype=float), np.asarray(xdot2_ref, dtype=float),
                             np.asarray(f2_hat, dtype=float), np.asarray(B_hat, dtype=float), np.empty(K.shape[0]), out)
