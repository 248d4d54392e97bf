"""Scheme B of Chapter 6 (DNN-based MPC/ISM, §6.2), the mathematics, pure numpy (never imports pydrake).

The MPC plans on the DNN model of the plant with h = 0 (the ISM rejects the residual, spec-ch6 §4.2)::

    x1' = x2,   x2' = Phi_hat(x) + B_hat(x) u                                  (6.34), (6.20) with h = 0

over a horizon of N samples of period T_s (0.05 s in §6.2.3), with the cost (6.26)-(6.27)::

    J = sum_{i=0}^{N-1} T_s ( ||x_i - x*||_Q^2 + ||u_i||_R^2 ) + ||x_N - x*||_P^2  (+ slack penalty)

and the sets tightened as in §6.2 (:func:`tighten_state_box`, :func:`tighten_input_box`)::

    X_c~ = X_c shrunk by (t_{k+N-1} - t_k) varsigma = (N - 1) T_s varsigma in every x1 direction
           and by varsigma in every x2 direction
    U~   = { |u_i| <= (u_bar_i - rho1) / (1 + rho2) }    (constant form of (6.25), spec §4.2 / P15(a))

The QP transcription is the sparse one of spec-ch6 §4.3 (:class:`SparseMpcQp`): decision vector
``z = [u_0..u_{N-1}, x_1..x_N, s_1..s_N]`` with exact-penalty slacks s on the state box (x_0 is
fixed, never constrained, P15(c)). Only the dynamics rows (A_d, B_d, c_d, x_0) and the linear cost
term (x*) change from one solve to the next; the Hessian, the bounds and the state rows are fixed,
which is what lets :class:`~dnnism_drake.control.mpc.DnnMpc` build its MathematicalProgram once.

The selector (6.37) and the auxiliary law (6.38) are not written here: (6.38) is the existing
nominal law (5.71) / (5.73) of :mod:`dnnism_drake.control.nominal_math`, and (6.37) is one
comparison, :func:`selector_delta`.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np
import scipy.linalg

from dnnism_drake.errors import ConfigError, as_matrix, as_vector, check_positive

DISCRETISATIONS = ("euler", "zoh")
SOLVERS = ("osqp", "clarabel")


@dataclasses.dataclass
class DnnMpcConfig:
    """The DNN-based MPC of scheme B (§6.2, (6.26)-(6.37)).

    Plant-neutral: the horizon, the weights and the boxes are "not set" (0 / empty) and
    :meth:`validate` names each one; :func:`duffing_mpc_config` is the §6.2.3 preset.

    Attributes:
        horizon: N, the number of predicted samples (20 in §6.2.3). Not set by default (0).
        period: T_s = t_{k+1} - t_k [s], the MPC sampling and discretisation step; 0.05 s is
            the only value the dissertation uses (§6.2.3).
        selector_period: the rate [s] at which delta (6.37) and u_aux (6.38) are evaluated and
            u_n is refreshed. The controller's step Dt (1e-4 s in §6.2.3): the reported switch
            at 0.04 s is finer than T_s (spec §4.2, "delta evaluation rate"). Not set (nan).
            ``period`` must be an integer multiple of it.
        Q: state weight (n x n, PSD) of l = ||x - x*||_Q^2 (6.26); 100 I_2 in §6.2.3.
        R: input weight (m x m, positive definite) of (6.26); 5 in §6.2.3.
        P: terminal weight Pi (n x n, PSD) of V_f (6.27), read as ||x_N - x*||_Pi^2. Empty means
            Pi = Q: [ASSUMED] the dissertation gives no Pi (spec §4.3).
        x_lo, x_hi: the state box X_c (6.21) before tightening ((n,) each); [-1.8, -1.57],
            [1.8, 1.57] in §6.2.3.
        u_lo, u_hi: the input box U (6.22) ((m,) each, must contain 0 strictly); +-10 in §6.2.3.
        varsigma: the practical-sliding threshold of the selector (6.37) and of the tightening
            (0.005 in §6.2.3). Not set (nan).
        rho1, rho2: the switching gain rho = rho1 + rho2 ||u_n|| the input box is tightened by
            (6.25) (0.15, 0.05 in §6.2.3). 0, 0 = no input tightening.
        soft_state: True (default) = the state box holds through exact-penalty slacks
            [DEVIATION, spec §4.3 / P15(c): after the auxiliary phase x may lie outside X_c~ and a
            hard box would make the QP infeasible]; False = the literal hard box of (6.34).
        slack_w1, slack_w2: the slack penalty w1 1's + w2 ||s||^2; 1e4 each [ASSUMED, spec §4.3]:
            w1 larger than any multiplier of the box makes the penalty exact.
        discretisation: ``"euler"`` (default, x_{i+1} = x_i + T_s F(x_i, u_i), [ASSUMED] spec
            §4.3) or ``"zoh"`` (exact zero-order hold of the linearised model, matrix exponential).
        solver: ``"osqp"`` (default, spec §4.3) or ``"clarabel"``; the other one is the fallback
            when the first fails.
        eps_abs, eps_rel: OSQP tolerances, 1e-6 each (spec §4.3 "set explicitly").
        polish: OSQP solution polishing (on, spec §4.3).
        max_iter: OSQP iteration cap (4000, OSQP's default).
        latch: False (default) = (6.37) literally, delta = 1 while ||sigma|| <= varsigma; True =
            once delta = 1 it stays 1 (R4 says "after 0.04 s the MPC is always employed").
        kkt_shortcut: False (default) = every solve goes through the solver. True = first solve
            the equality-constrained QP in closed form (KKT, s = 0); when it satisfies every
            bound strictly it IS the optimum of the convex QP (all inequality multipliers zero
            except w1 on s >= 0), and the solver is skipped; otherwise the solver runs
            [implementation choice, issue 8 "closed-form or active-set for the small cases"].
    """

    horizon: int = 0
    period: float = 0.05
    selector_period: float = math.nan
    Q: list[list[float]] = dataclasses.field(default_factory=list)
    R: list[list[float]] = dataclasses.field(default_factory=list)
    P: list[list[float]] = dataclasses.field(default_factory=list)
    x_lo: list[float] = dataclasses.field(default_factory=list)
    x_hi: list[float] = dataclasses.field(default_factory=list)
    u_lo: list[float] = dataclasses.field(default_factory=list)
    u_hi: list[float] = dataclasses.field(default_factory=list)
    varsigma: float = math.nan
    rho1: float = 0.0
    rho2: float = 0.0
    soft_state: bool = True
    slack_w1: float = 1e4
    slack_w2: float = 1e4
    discretisation: str = "euler"
    solver: str = "osqp"
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    polish: bool = True
    max_iter: int = 4000
    latch: bool = False
    kkt_shortcut: bool = False

    def sizes(self, where: str = "DnnMpcConfig") -> tuple[int, int]:
        """(n, m) from the boxes; raises ConfigError when they are missing or odd."""
        if len(self.x_lo) == 0 or len(self.x_hi) == 0:
            raise ConfigError(f"{where}.x_lo/x_hi are not set (empty): the state box X_c (6.21) depends "
                              "on the plant; e.g. duffing_mpc_config() uses [-1.8, -1.57] .. [1.8, 1.57]")
        if len(self.u_lo) == 0 or len(self.u_hi) == 0:
            raise ConfigError(f"{where}.u_lo/u_hi are not set (empty): the input box U (6.22) depends "
                              "on the plant; e.g. duffing_mpc_config() uses [-10] .. [10]")
        n, m = len(self.x_lo), len(self.u_lo)
        if len(self.x_hi) != n:
            raise ConfigError(f"{where}.x_hi has {len(self.x_hi)} entries; x_lo has {n}")
        if len(self.u_hi) != m:
            raise ConfigError(f"{where}.u_hi has {len(self.u_hi)} entries; u_lo has {m}")
        if n != 2 * m:
            raise ConfigError(f"{where}: the state box has n={n} entries and the input box m={m}; "
                              "scheme B needs n = 2m (x = [x1; x2], (6.20))")
        return n, m

    def validate(self, where: str = "DnnMpcConfig") -> None:
        """Raises ConfigError naming the first field that is not allowed."""
        n, m = self.sizes(where)
        if not isinstance(self.horizon, (int, np.integer)) or isinstance(self.horizon, bool) or self.horizon < 1:
            raise ConfigError(f"{where}.horizon={self.horizon!r} must be a positive integer (N >= 1; "
                              "20 in §6.2.3)")
        check_positive(where, "period", self.period)
        check_positive(where, "selector_period", self.selector_period)
        ratio = self.period / self.selector_period
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ConfigError(f"{where}.period={self.period!r} must be an integer multiple of "
                              f"selector_period={self.selector_period!r}")
        for name, size in (("Q", n), ("R", m)):
            if len(getattr(self, name)) == 0:
                raise ConfigError(f"{where}.{name} is not set (empty): the weight of (6.26) depends on the "
                                  "plant; e.g. duffing_mpc_config() uses Q = 100 I_2, R = 5")
        _psd(where, "Q", self.Q, n, definite=False)
        _psd(where, "R", self.R, m, definite=True)
        if len(self.P) > 0:
            _psd(where, "P", self.P, n, definite=False)
        xlo, xhi = as_vector(where, "x_lo", self.x_lo, size=n), as_vector(where, "x_hi", self.x_hi, size=n)
        ulo, uhi = as_vector(where, "u_lo", self.u_lo, size=m), as_vector(where, "u_hi", self.u_hi, size=m)
        for name, lo, hi in (("x", xlo, xhi), ("u", ulo, uhi)):
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                raise ConfigError(f"{where}.{name}_lo/{name}_hi = {lo.tolist()} / {hi.tolist()} must be finite")
            bad = np.flatnonzero(lo >= hi)
            if bad.size:
                i = int(bad[0])
                raise ConfigError(f"{where}: the {name} box is empty in entry {i}: {name}_lo[{i}]={float(lo[i])!r} >= "
                                  f"{name}_hi[{i}]={float(hi[i])!r}; need {name}_lo < {name}_hi")
        if not (np.all(ulo < 0) and np.all(uhi > 0)):
            raise ConfigError(f"{where}: the input box u_lo={ulo.tolist()}, u_hi={uhi.tolist()} must contain 0 "
                              "strictly ((6.21): U compact and contains 0)")
        check_positive(where, "varsigma", self.varsigma)
        check_positive(where, "rho1", self.rho1, allow_zero=True)
        check_positive(where, "rho2", self.rho2, allow_zero=True)
        check_positive(where, "slack_w1", self.slack_w1, allow_zero=True)
        check_positive(where, "slack_w2", self.slack_w2, allow_zero=True)
        if self.soft_state and self.slack_w1 + self.slack_w2 <= 0:
            raise ConfigError(f"{where}: soft_state=True needs slack_w1 + slack_w2 > 0 (got {self.slack_w1!r}, "
                              f"{self.slack_w2!r}); otherwise the state box is free")
        if self.discretisation not in DISCRETISATIONS:
            raise ConfigError(f"{where}.discretisation={self.discretisation!r}; allowed: {DISCRETISATIONS}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"{where}.solver={self.solver!r}; allowed: {SOLVERS}")
        check_positive(where, "eps_abs", self.eps_abs)
        check_positive(where, "eps_rel", self.eps_rel)
        if not isinstance(self.max_iter, (int, np.integer)) or self.max_iter < 1:
            raise ConfigError(f"{where}.max_iter={self.max_iter!r} must be a positive integer")
        # the tightened sets must be non-empty
        tighten_state_box(xlo, xhi, self.horizon, self.period, self.varsigma, where=where)
        tighten_input_box(ulo, uhi, self.rho1, self.rho2, where=where)

    def matrices(self) -> dict:
        """Q, R, P (= Q when empty) as arrays; call after :meth:`validate`."""
        n, m = self.sizes()
        Q = as_matrix("DnnMpcConfig", "Q", self.Q, rows=n, cols=n)
        P = Q if len(self.P) == 0 else as_matrix("DnnMpcConfig", "P", self.P, rows=n, cols=n)
        return {"Q": Q, "R": as_matrix("DnnMpcConfig", "R", self.R, rows=m, cols=m), "P": P}

    def tightened_sets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x_lo~, x_hi~, u_lo~, u_hi~): the sets the QP uses; call after :meth:`validate`."""
        xlo, xhi = tighten_state_box(self.x_lo, self.x_hi, self.horizon, self.period, self.varsigma)
        ulo, uhi = tighten_input_box(self.u_lo, self.u_hi, self.rho1, self.rho2)
        return xlo, xhi, ulo, uhi


def _psd(where: str, name: str, data, size: int, *, definite: bool) -> np.ndarray:
    M = as_matrix(where, name, data, rows=size, cols=size)
    if not np.all(np.isfinite(M)):
        raise ConfigError(f"{where}.{name}={M.tolist()} must be finite")
    if not np.allclose(M, M.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.abs(M).max()))):
        raise ConfigError(f"{where}.{name}={M.tolist()} must be symmetric")
    lam = float(np.linalg.eigvalsh(M).min())
    tol = 1e-12 * max(1.0, float(np.abs(M).max()))
    if (definite and lam <= tol) or (not definite and lam < -tol):
        kind = "positive definite" if definite else "positive semidefinite"
        raise ConfigError(f"{where}.{name}={M.tolist()} must be {kind} (smallest eigenvalue {lam:.3g})")
    return M


def duffing_mpc_config() -> DnnMpcConfig:
    """The §6.2.3 preset (spec-ch6 §6.B): N = 20, T_s = 0.05 s, Q = 100 I_2, R = 5, Pi = Q
    [ASSUMED], X_c = [-1.8, 1.8] x [-1.57, 1.57], |u| <= 10, varsigma = 0.005,
    rho = 0.15 + 0.05 ||u_n||, selector at the control step 1e-4 s.

    The solver is Clarabel (OSQP the fallback) [DEVIATION from spec §4.3's OSQP default, for
    speed]: measured by benchmarks/bench_mpc.py on the 600 solves of the 30 s run, OSQP
    (eps 1e-6) needs up to its 4000-iteration cap while the tightened x1 bound is active
    ([10, 20) s), p99 about 16 ms, whereas Clarabel's interior point gives median about 1 ms,
    p99 about 2.2 ms, and the same solutions. ``solver="osqp"`` restores the spec default.
    """
    return DnnMpcConfig(horizon=20, period=0.05, selector_period=1e-4,
                        Q=[[100.0, 0.0], [0.0, 100.0]], R=[[5.0]],
                        x_lo=[-1.8, -1.57], x_hi=[1.8, 1.57], u_lo=[-10.0], u_hi=[10.0],
                        varsigma=0.005, rho1=0.15, rho2=0.05, solver="clarabel")


def tighten_state_box(x_lo, x_hi, horizon: int, period: float, varsigma: float, *,
                      where: str = "tighten_state_box") -> tuple[np.ndarray, np.ndarray]:
    """The tightened state box X_c~ of §6.2 (before (6.34)).

    In a practical sliding mode ||sigma|| <= varsigma the DNN prediction of x2 is off by at most
    varsigma, so the x1 error over the horizon is at most (t_{k+N-1} - t_k) varsigma: every x1
    bound moves inward by (N - 1) T_s varsigma, every x2 bound by varsigma (R10: 0.00475 and
    0.005 for N = 20, T_s = 0.05 s, varsigma = 0.005).

    Args:
        x_lo, x_hi: the box X_c ((n,), n = 2m, positions first).
        horizon: N.
        period: T_s [s].
        varsigma: the threshold of (6.37).

    Returns:
        (x_lo~, x_hi~).

    Raises:
        ConfigError: the tightened box is empty.
    """
    lo, hi = np.asarray(x_lo, dtype=float).copy(), np.asarray(x_hi, dtype=float).copy()
    n = lo.size
    if n % 2:
        raise ConfigError(f"{where}: the state box has n={n} entries; scheme B needs n = 2m")
    m = n // 2
    margin = np.concatenate([np.full(m, (int(horizon) - 1) * float(period) * float(varsigma)),
                             np.full(m, float(varsigma))])
    lo += margin
    hi -= margin
    bad = np.flatnonzero(lo >= hi)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"{where}: the tightened state box is empty in entry {i} (margin {float(margin[i])!r}, "
                          f"box [{float(x_lo[i])!r}, {float(x_hi[i])!r}]); reduce varsigma, the horizon or the period")
    return lo, hi


def tighten_input_box(u_lo, u_hi, rho1: float, rho2: float, *,
                      where: str = "tighten_input_box") -> tuple[np.ndarray, np.ndarray]:
    """The constant input set U~ for u_MPC, so that u_MPC + u_r in U with |u_r,i| <= rho (6.25).

    (6.25) is circular (rho = rho1 + rho2 ||u_n|| depends on u_MPC) and undefined at sigma = 0;
    spec §4.2 / P15(a) replace it by a constant sufficient box: every bound moves inward by
    a = rho1 + rho2 nu, with nu the largest ||u_MPC|| the box allows. For m = 1 and symmetric
    bounds this is |u_MPC| <= (u_bar - rho1) / (1 + rho2) (R10: (10 - 0.15)/1.05 = 9.380952).
    For m > 1 or asymmetric bounds a solves a = rho1 + rho2 ||M - a 1|| with
    M_i = max(|u_lo_i|, u_hi_i) (a sufficient bound, since |u_r,i| <= rho for every sigma).

    Returns:
        (u_lo~, u_hi~).

    Raises:
        ConfigError: the tightened box is empty (rho1 too large for U).
    """
    lo, hi = np.asarray(u_lo, dtype=float), np.asarray(u_hi, dtype=float)
    rho1, rho2 = float(rho1), float(rho2)
    M = np.maximum(np.abs(lo), np.abs(hi))
    if M.size == 1:
        a = (rho1 + rho2 * float(M[0])) / (1.0 + rho2)  # the closed form of the fixed point
    else:
        g = lambda a: a - rho1 - rho2 * float(np.linalg.norm(M - a))  # increasing on [0, min M]
        top = float(M.min())
        if g(top) <= 0:
            a = top
        else:
            import scipy.optimize
            a = scipy.optimize.brentq(g, 0.0, top, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    lo_t, hi_t = lo + a, hi - a
    if M.size == 1 and lo[0] == -hi[0]:
        hi_t = (hi - rho1) / (1.0 + rho2)  # the printed form, R10
        lo_t = -hi_t
    bad = np.flatnonzero(lo_t >= hi_t)
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"{where}: the tightened input box is empty in entry {i}: rho1={rho1!r}, rho2={rho2!r} "
                          f"leave nothing of [{float(lo[i])!r}, {float(hi[i])!r}]")
    return lo_t, hi_t


def selector_delta(sigma_norm: float, varsigma: float, previous: float = 0.0, latch: bool = False) -> float:
    """delta of (6.37): 1 if ||sigma|| <= varsigma else 0 (with ``latch``, 1 stays 1)."""
    if latch and previous >= 0.5:
        return 1.0
    return 1.0 if sigma_norm <= varsigma else 0.0


def linearise_dnn_model(x, f_hat, B_hat, jac_f=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The continuous affine model x' ~ A_c x + B_c u + c_c of the DNN model at the current x.

    With f_hat of size m (Phi_hat estimates f2 only, §6.2: x1' = x2, x2' = f_hat + B_hat u)::

        A_c = [[0, I], [J]],   B_c = [[0], [B_hat]],   c_c = [0; f_hat(x) - J x]

    and with f_hat of size n (the f1 network of ``sliding.f1 = "network"``; x' = f_hat + [0; B_hat] u)
    ``A_c = J``, ``c_c = f_hat - J x``. J = d f_hat / dx at x (m x n or n x n).

    Notes:
        [UNSURE] The controller's ``f_hat_now`` / ``B_hat_now`` ports give the values at x(t_k),
        not the Jacobians; without ``jac_f`` (None) J = 0 ("frozen drift": the drift and B_hat are
        held at their t_k values over the horizon, the weights frozen as (6.34) says). This is
        exact for a plant whose drift does not depend on x (the double integrator) and the
        receding horizon re-linearises every T_s. Spec §4.3 proposes the full Jacobian along the
        shifted previous solution (RTI); pass ``jac_f`` for the Jacobian at x, and the
        dependence of B_hat on x is always neglected over the horizon.

    Args:
        x: the current state (n,).
        f_hat: Phi_hat(x) (m,) or (n,).
        B_hat: B_hat(x) (m x m, or its m^2 column-major entries).
        jac_f: optional d f_hat / dx at x ((m, n) or (n, n)).

    Returns:
        (A_c, B_c, c_c) of shapes (n, n), (n, m), (n,).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    f = np.asarray(f_hat, dtype=float).reshape(-1)
    n = x.size
    m = n // 2
    B = np.asarray(B_hat, dtype=float)
    B = B.reshape((m, m), order="F") if B.ndim == 1 else B.reshape(m, m)
    A_c = np.zeros((n, n))
    B_c = np.zeros((n, m))
    c_c = np.zeros(n)
    B_c[m:, :] = B
    if f.size == m:
        A_c[:m, m:] = np.eye(m)
        c_c[m:] = f
        if jac_f is not None:
            J = np.asarray(jac_f, dtype=float).reshape(m, n)
            A_c[m:, :] = J
            c_c[m:] -= J @ x
    elif f.size == n:
        c_c[:] = f
        if jac_f is not None:
            J = np.asarray(jac_f, dtype=float).reshape(n, n)
            A_c[:] = J
            c_c -= J @ x
    else:
        raise ValueError(f"linearise_dnn_model: f_hat has {f.size} entries; expected m={m} or n={n}")
    return A_c, B_c, c_c


def discretise(A_c, B_c, c_c, period: float, method: str = "euler") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_{i+1} = A_d x_i + B_d u_i + c_d over one step T_s of the affine model.

    ``"euler"``: A_d = I + T_s A_c, B_d = T_s B_c, c_d = T_s c_c (spec §4.3, [ASSUMED]).
    ``"zoh"``: the exact solution with u and the drift held over the step,
    expm(T_s [[A_c, B_c, c_c], [0, 0, 0]]) = [[A_d, B_d, c_d], [0, I, .]].
    """
    A_c, B_c, c_c = np.asarray(A_c, float), np.asarray(B_c, float), np.asarray(c_c, float).reshape(-1)
    n, m = B_c.shape
    T = float(period)
    if method == "euler":
        return np.eye(n) + T * A_c, T * B_c, T * c_c
    if method == "zoh":
        M = np.zeros((n + m + 1, n + m + 1))
        M[:n, :n], M[:n, n:n + m], M[:n, n + m] = A_c, B_c, c_c
        E = scipy.linalg.expm(T * M)
        return E[:n, :n], E[:n, n:n + m], E[:n, n + m]
    raise ValueError(f"discretise: method={method!r}; allowed: {DISCRETISATIONS}")


class SparseMpcQp:
    """The sparse QP of spec-ch6 §4.3 for fixed (N, n, m, weights, tightened boxes).

    Decision vector ``z = [u_0..u_{N-1} (N m), x_1..x_N (N n), s_1..s_N (N n)]``::

        min  1/2 z' H z + g' z
        s.t. Aeq z = beq                        (x_1 = A_d x_0 + B_d u_0 + c_d, x_{i+1} = A_d x_i + B_d u_i + c_d)
             z_lo <= z <= z_hi                  (u in U~, s >= 0 (s = 0 when the box is hard), x free)
             G z in [r_lo, r_hi]               (x_i - s_i <= x_hi~,  x_i + s_i >= x_lo~,  i = 1..N)

    H = blkdiag(2 T_s R (N times), 2 T_s Q (N - 1 times), 2 P, 2 w2 I) and
    g = [0, -2 T_s Q x* .., -2 P x*, w1 1]; the constant J term of x_0 is dropped. H, the bounds
    and G never change; :meth:`dynamics` and :meth:`linear_cost` give what does.

    Args:
        config: a validated DnnMpcConfig.
    """

    def __init__(self, config: DnnMpcConfig):
        config.validate()
        self.config = config
        n, m = config.sizes()
        N = int(config.horizon)
        self.n, self.m, self.N = n, m, N
        self.nu, self.nx = N * m, N * n
        self.nz = self.nu + 2 * self.nx
        mats = config.matrices()
        self.Q, self.R, self.P = mats["Q"], mats["R"], mats["P"]
        T = float(config.period)
        H = np.zeros((self.nz, self.nz))
        for i in range(N):
            H[i * m:(i + 1) * m, i * m:(i + 1) * m] = 2 * T * self.R
        for i in range(N):
            o = self.nu + i * n
            H[o:o + n, o:o + n] = 2 * (self.P if i == N - 1 else T * self.Q)
        s0 = self.nu + self.nx
        H[s0:, s0:] = 2 * float(config.slack_w2) * np.eye(self.nx)
        self.H = H
        xlo, xhi, ulo, uhi = config.tightened_sets()
        self.x_lo_t, self.x_hi_t, self.u_lo_t, self.u_hi_t = xlo, xhi, ulo, uhi
        self.z_lo = np.concatenate([np.tile(ulo, N), np.full(self.nx, -np.inf), np.zeros(self.nx)])
        s_hi = np.inf if config.soft_state else 0.0
        self.z_hi = np.concatenate([np.tile(uhi, N), np.full(self.nx, np.inf), np.full(self.nx, s_hi)])
        I = np.eye(self.nx)
        G = np.zeros((2 * self.nx, self.nz))
        G[:self.nx, self.nu:s0] = I
        G[:self.nx, s0:] = -I
        G[self.nx:, self.nu:s0] = I
        G[self.nx:, s0:] = I
        self.G = G
        self.r_lo = np.concatenate([np.full(self.nx, -np.inf), np.tile(xlo, N)])
        self.r_hi = np.concatenate([np.tile(xhi, N), np.full(self.nx, np.inf)])
        self._Aeq = np.zeros((self.nx, self.nz))
        for i in range(N):
            self._Aeq[i * n:(i + 1) * n, self.nu + i * n:self.nu + (i + 1) * n] = np.eye(n)
        self._g = np.zeros(self.nz)
        # index arrays of the -B_d blocks (every step) and -A_d blocks (steps 1..N-1) in Aeq
        N_ = self.N
        r = np.arange(N_)[:, None, None] * n + np.arange(n)[None, :, None]
        self._iB = (np.broadcast_to(r, (N_, n, m)).reshape(-1),
                    (np.arange(N_)[:, None, None] * m + np.arange(m)[None, None, :]).repeat(n, 1).reshape(-1))
        rA = r[1:]
        cA = self.nu + (np.arange(N_ - 1)[:, None, None] * n + np.arange(n)[None, None, :])
        self._iA = (np.broadcast_to(rA, (N_ - 1, n, n)).reshape(-1), np.broadcast_to(cA, (N_ - 1, n, n)).reshape(-1))
        self._ix = self.nu + np.arange(N_ * n)
        # the (u, x) cost block: diagonal and positive definite -> Schur-complement KKT shortcut
        Hk = self.H[:self.nu + self.nx, :self.nu + self.nx]
        d = np.diag(Hk).copy()
        diag = np.count_nonzero(Hk - np.diag(d)) == 0 and bool(np.all(d > 0))
        self._h_diag = d if diag else None
        self._h_inv = 1.0 / d if diag else None
        self._g[s0:] = float(config.slack_w1)

    def dynamics(self, A_d, B_d, c_d, x0) -> tuple[np.ndarray, np.ndarray]:
        """(Aeq, beq) of the horizon for the discrete model (A_d, B_d, c_d) from x_0."""
        n, m, N = self.n, self.m, self.N
        Aeq = self._Aeq.copy()
        beq = np.tile(np.asarray(c_d, float), N)
        Bd = np.asarray(B_d, float).reshape(n, m)
        Ad = np.asarray(A_d, float).reshape(n, n)
        Aeq[self._iB] = np.tile(-Bd.reshape(-1), N)
        Aeq[self._iA] = np.tile(-Ad.reshape(-1), N - 1)
        beq[:n] += Ad @ np.asarray(x0, float)
        return Aeq, beq

    def linear_cost(self, x_ref) -> np.ndarray:
        """g for the set point x* (the only cost term that changes)."""
        n, N = self.n, self.N
        g = self._g.copy()
        T = float(self.config.period)
        xr = np.asarray(x_ref, float)
        stage = -2 * ((T * self.Q) @ xr)
        gx = np.tile(stage, N)
        gx[(N - 1) * n:] = -2 * (self.P @ xr)
        g[self._ix] = gx
        return g

    def model_at(self, x, f_hat, B_hat, jac_f=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_d, B_d, c_d): :func:`linearise_dnn_model` then :func:`discretise` with the config's method."""
        return discretise(*linearise_dnn_model(x, f_hat, B_hat, jac_f), self.config.period,
                          self.config.discretisation)

    def split(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u (N, m), x (N, n) = x_1..x_N, s (N, n)) from a solution vector z."""
        z = np.asarray(z, float)
        return (z[:self.nu].reshape(self.N, self.m), z[self.nu:self.nu + self.nx].reshape(self.N, self.n),
                z[self.nu + self.nx:].reshape(self.N, self.n))

    def shifted(self, z) -> np.ndarray:
        """The previous solution shifted by one sample (last step repeated): the warm start."""
        u, x, s = self.split(z)
        roll = lambda a: np.vstack([a[1:], a[-1:]]).reshape(-1)
        return np.concatenate([roll(u), roll(x), roll(s)])

    def solve_equality_only(self, Aeq, beq, g) -> np.ndarray:
        """The KKT solution with every inequality dropped and s = 0: equal to the QP solution
        when it is strictly feasible (the KKT shortcut of :class:`~dnnism_drake.control.mpc.MpcQpSolver`).

        With a diagonal positive-definite cost block (the usual diagonal Q, R, Pi), by the Schur
        complement: lambda = -(A H^-1 A')^-1 (b + A H^-1 g), z = -H^-1 (g + A' lambda) (one
        (N n) x (N n) Cholesky solve); otherwise the dense KKT system.
        """
        k = self.nu + self.nx
        Ae = Aeq[:, :k]
        if self._h_diag is not None:
            hi = self._h_inv
            AHi = Ae * hi
            S = AHi.dot(Ae.T)
            rhs = beq + AHi.dot(g[:k])
            try:
                cho = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
                lam = -scipy.linalg.cho_solve(cho, rhs, check_finite=False)
                return np.concatenate([-hi * (g[:k] + Ae.T.dot(lam)), np.zeros(self.nx)])
            except (np.linalg.LinAlgError, ValueError):
                pass
        H = self.H[:k, :k]
        K = np.block([[H, Ae.T], [Ae, np.zeros((Ae.shape[0], Ae.shape[0]))]])
        sol = np.linalg.solve(K, np.concatenate([-g[:k], beq]))
        return np.concatenate([sol[:k], np.zeros(self.nx)])

    def solve_unconstrained(self, A_d, B_d, c_d, x0, x_ref) -> np.ndarray:
        """The same equality-only optimum as :meth:`solve_equality_only`, by the backward Riccati
        recursion of the affine tracking problem (O(N) small matrices, no large LAPACK call)::

            u_i = -K_i x_i - k_i,  M = T R + B' S B,  K = M^-1 B' S A,  k = M^-1 B' (S c + q),
            S_i = T K'RK + (A - BK)' S (A - BK) + T Q,  q_i = T K'R k + (A - BK)'(S d + q) - T Q x*
            (d = c - B k; S_N = P, q_N = -P x*; no state term at i = 0)
        """
        T = float(self.config.period)
        A, B, c = np.asarray(A_d, float), np.asarray(B_d, float), np.asarray(c_d, float)
        r = np.asarray(x_ref, float)
        TR, TQ = T * self.R, T * self.Q
        S, q = self.P.copy(), -self.P @ r
        Ks, ks = [None] * self.N, [None] * self.N
        Bt, TQr = B.T.copy(), TQ.dot(r)
        for i in range(self.N - 1, -1, -1):
            BtS = Bt.dot(S)
            M = TR + BtS.dot(B)
            Mi = 1.0 / M if self.m == 1 else np.linalg.inv(M)  # m x m, small
            K = Mi.dot(BtS.dot(A))
            k = Mi.dot(BtS.dot(c) + Bt.dot(q))
            Ks[i], ks[i] = K, k
            if i == 0:
                break
            Acl = A - B @ K
            d = c - B @ k
            S_next, q_next = S, q
            KtTR = K.T.dot(TR)
            AclT = Acl.T
            S = KtTR.dot(K) + AclT.dot(S_next).dot(Acl) + TQ
            q = KtTR.dot(k) + AclT.dot(S_next.dot(d) + q_next) - TQr
        us, xs = np.empty((self.N, self.m)), np.empty((self.N, self.n))
        x = np.asarray(x0, float)
        for i in range(self.N):
            u = -Ks[i].dot(x) - ks[i]
            x = A.dot(x) + B.dot(u) + c
            us[i], xs[i] = u, x
        return np.concatenate([us.reshape(-1), xs.reshape(-1), np.zeros(self.nx)])

    def strictly_feasible(self, z, margin: float = 1e-9) -> bool:
        """Whether z satisfies every bound and state row with slack > ``margin`` (so that the
        equality-only optimum is the QP optimum)."""
        u, x, _ = self.split(z)
        return bool(np.all(u > self.u_lo_t + margin) and np.all(u < self.u_hi_t - margin)
                    and np.all(x > self.x_lo_t + margin) and np.all(x < self.x_hi_t - margin))
