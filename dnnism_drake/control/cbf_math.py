"""CLF/CBF quadratic programs of Scheme C (Sec. 6.3) and of a generic CBF safety filter, pure numpy.

Never imports pydrake: the LeafSystems of :mod:`dnnism_drake.control.cbf` call into this module.

Scheme C, the modified CLF/CBF-QP (6.56)-(6.58) over the DNN model x' = Phi_hat(x) + B_hat(x) u::

    u_qp = argmin_{u, delta} 1/2 r ||u||^2 + 1/2 l delta^2                        (R = r I)
      s.t. L_f V + L_B V u <= delta - xi(V)                                      (6.58b)
           L_f th + L_B th u >= -alpha(th)                                       (6.58c)
           ||u|| <= (U_r - rho1) / (1 + rho2),  delta >= 0                       (6.56), (6.58d)

with the CLF V = ||x - x*||^2, xi(V) = xi_gain V, the tightened barrier (6.57)
th(x) = r_b^p - sum_i (x_i - c_i)^p (p even) and alpha(th) = alpha_gain th.

Generic safety filter (beyond the dissertation)::

    u = argmin_u ||u - u_nom||^2  s.t.  a_i^T u >= b_i (one row per barrier),  u in U (ball or box)

Solvers. :func:`solve_clf_cbf_qp` is the closed form of (6.58) per active set;
:func:`solve_ball_qp` is an exact active-set (KKT enumeration) solver for
min 1/2 ||w - w0||^2 s.t. A w <= b, ||w[:m]|| <= radius with at most a few rows (both the
Scheme C QP after the scaling w = (sqrt(r) u, sqrt(l) delta) and the filter with a ball);
:func:`project_halfspace_ball` and :func:`project_halfspace_box` are the closed forms for
one barrier; :func:`solve_polytope_qp` is an exact dual active-set (Goldfarb-Idnani) solver for
any number of barriers with a box or no input set. The general path (a ball with more than 4
barriers) is Drake's solver in :mod:`dnnism_drake.control.cbf`; tests check they agree.

Infeasibility (spec P17(b)): (6.58) has no slack on the CBF row, so with a poor B_hat the
row may be unreachable inside the ball. The documented fallbacks (``fallback``):
``"max_barrier_rate"``: the input of the input set that maximises the (sum of the) barrier
rate(s), the limit of a CBF-slack formulation as the slack weight goes to infinity;
``"hold"``: the previous solution; ``"nominal"``: u_nom projected onto the input set.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import itertools
import math

import numpy as np
from scipy.optimize import brentq

from dnnism_drake.errors import ConfigError, check_positive

#: Readings of xi(.) and alpha(.) for the double-tank experiment (spec P17(c)).
XI_READINGS = ("literal", "alternative")
#: Fallbacks after an infeasible or failed solve (module docstring).
FALLBACKS = ("max_barrier_rate", "hold", "nominal")
#: Input sets of the safety filter.
INPUT_SETS = ("ball", "box", "none")
#: Solver paths: exact active set / closed form ("closed_form") or Drake's solver ("drake").
SOLVER_PATHS = ("closed_form", "drake")

#: "Not set" marker of the plant-specific fields (validate() names them).
_UNSET = math.nan

#: Status codes on the ``status`` ports.
STATUS_OK = 0
STATUS_FALLBACK = 1


def tightened_input_radius(u_bar: float, rho1: float, rho2: float) -> float:
    """Radius of the tightened input ball U~ of (6.56) / Assumption 6.2: (U_r - rho1)/(1 + rho2).

    With u_r = -rho sigma/||sigma||, rho = rho1 + rho2 ||u_qp||, any ||u_qp|| <= this radius gives
    ||u_qp + u_r|| <= ||u_qp|| (1 + rho2) + rho1 <= U_r. R9: (0.5 - 0.05)/(1 + 0.05) = 0.428571...

    Raises:
        ConfigError: if rho1 >= u_bar (empty set) or a value is negative.
    """
    u_bar = check_positive("tightened_input_radius", "u_bar", u_bar)
    rho1 = check_positive("tightened_input_radius", "rho1", rho1, allow_zero=True)
    rho2 = check_positive("tightened_input_radius", "rho2", rho2, allow_zero=True)
    if rho1 >= u_bar:
        raise ConfigError(f"tightened_input_radius: rho1={rho1!r} must be < u_bar={u_bar!r} (else U~ is empty)")
    return (u_bar - rho1) / (1.0 + rho2)


def xi_reading_gains(reading: str) -> tuple:
    """(xi_gain, alpha_gain) of a reading of P17(c): ``literal`` (0.01, 1) or ``alternative`` (100, 9)."""
    if reading == "literal":
        return 0.01, 1.0
    if reading == "alternative":
        return 100.0, 9.0
    raise ConfigError(f"xi_reading={reading!r} must be one of {XI_READINGS}")


@dataclasses.dataclass
class SuperellipseBarrierConfig:
    """The barrier th(x) = radius^p - sum_i (x_i - center_i)^p (6.45) / (6.57), p even.

    Plant-neutral: centre and radius are not set by default; the tank preset
    (:func:`tank_clf_cbf_qp_config`) uses centre 0.375, radius 0.275 and p = 4.

    Attributes:
        center: c (n); empty = not set (tank: [0.375, 0.375], the box centre, Sec. 6.3.4).
        radius: r_b > 0; nan = not set (tank: 0.325 for X_a, 0.275 = 0.325 - eps_sigma for X^_a (6.57)).
        p: even exponent >= 2; default 2 (a ball); tank 4 [UNSURE, spec P17(d)]: a squircle.
    """

    center: list[float] = dataclasses.field(default_factory=list)
    radius: float = _UNSET
    p: int = 2

    def validate(self, where: str = "SuperellipseBarrierConfig") -> None:
        check_positive(where, "radius", self.radius)
        if int(self.p) != self.p or int(self.p) < 2 or int(self.p) % 2:
            raise ConfigError(f"{where}: p={self.p!r} must be an even integer >= 2")
        c = np.asarray(self.center, dtype=float)
        if c.ndim != 1 or c.size < 1 or not np.all(np.isfinite(c)):
            raise ConfigError(f"{where}: center={self.center!r} must be a non-empty finite vector (not set)")


def superellipse_barrier(x, center, radius: float, p: int) -> tuple:
    """(th(x), grad th(x)) of :class:`SuperellipseBarrierConfig`; grad_i = -p (x_i - c_i)^(p-1)."""
    d = np.asarray(x, dtype=float) - center
    dp1 = d ** (p - 1)
    return radius ** p - float(dp1 @ d), -p * dp1


def quadratic_clf(x, x_ref) -> tuple:
    """(V, grad V) of the CLF V = ||x - x*||^2 of the tank experiment (Sec. 6.3.4)."""
    e = np.asarray(x, dtype=float) - np.asarray(x_ref, dtype=float)
    return float(e @ e), 2.0 * e


def lie_derivatives(grad, f, B) -> tuple:
    """(L_f h, L_B h) = (grad . f, grad^T B) along x' = f(x) + B(x) u (6.44), (6.47)."""
    return float(grad @ f), grad @ B


@dataclasses.dataclass
class ClfCbfQpConfig:
    """The modified CLF/CBF-QP (6.56)-(6.58).

    Plant-neutral: the weights, gains, input radius and barrier are not set (nan) by default
    and :meth:`validate` names them; :func:`tank_clf_cbf_qp_config` is the Sec. 6.3.4 preset
    (values in brackets below).

    Attributes:
        r_weight: R = r_weight I > 0 [100].
        slack_weight: l > 0, weight of the CLF slack delta [100].
        xi_gain: xi(V) = xi_gain V [literal 0.01; P17(c) alternative 100, see :func:`xi_reading_gains`].
        alpha_gain: alpha(th) = alpha_gain th [1, UNSURE: OCR "alpha = 9"; alternative 9].
        u_bar: radius U_r of the input ball U (6.46) [0.5].
        rho1, rho2: the switching gain rho = rho1 + rho2 ||u_qp|| of Thm 6.3 [0.05, 0.05].
        barrier: the tightened barrier th^ (6.57) [centre 0.375, radius 0.275, p = 4].
        barrier_at: ``"x"`` (literal (6.58c)) or ``"z_hat"`` (x - sigma, as in the proof B.6).
        fallback: after an infeasible or failed solve (module docstring); default
            ``"max_barrier_rate"`` (P17(b)).
        solver: ``"closed_form"`` (exact active set, default: ~20x faster than a solver call)
            or ``"drake"`` (Clarabel through a persistent MathematicalProgram).
        feas_tol: tolerance on the constraints when checking a KKT point (1e-9).
    """

    r_weight: float = _UNSET
    slack_weight: float = _UNSET
    xi_gain: float = _UNSET
    alpha_gain: float = _UNSET
    u_bar: float = _UNSET
    rho1: float = _UNSET
    rho2: float = _UNSET
    barrier: SuperellipseBarrierConfig = dataclasses.field(default_factory=SuperellipseBarrierConfig)
    barrier_at: str = "x"
    fallback: str = "max_barrier_rate"
    solver: str = "closed_form"
    feas_tol: float = 1e-9

    @property
    def input_radius(self) -> float:
        """The tightened radius of U~ (6.56)."""
        return tightened_input_radius(self.u_bar, self.rho1, self.rho2)

    def validate(self, where: str = "ClfCbfQpConfig") -> None:
        check_positive(where, "r_weight", self.r_weight)
        check_positive(where, "slack_weight", self.slack_weight)
        check_positive(where, "xi_gain", self.xi_gain, allow_zero=True)
        check_positive(where, "alpha_gain", self.alpha_gain)
        check_positive(where, "u_bar", self.u_bar)
        check_positive(where, "rho1", self.rho1, allow_zero=True)
        check_positive(where, "rho2", self.rho2, allow_zero=True)
        check_positive(where, "feas_tol", self.feas_tol)
        if self.rho1 >= self.u_bar:
            raise ConfigError(f"{where}: rho1={self.rho1!r} must be < u_bar={self.u_bar!r} (else U~ is empty)")
        self.barrier.validate(f"{where}.barrier")
        if self.barrier_at not in ("x", "z_hat"):
            raise ConfigError(f"{where}: barrier_at={self.barrier_at!r} must be 'x' or 'z_hat'")
        if self.fallback not in ("max_barrier_rate", "hold"):
            raise ConfigError(f"{where}: fallback={self.fallback!r} must be 'max_barrier_rate' or 'hold'")
        if self.solver not in SOLVER_PATHS:
            raise ConfigError(f"{where}: solver={self.solver!r} must be one of {SOLVER_PATHS}")


def tank_clf_cbf_qp_config(xi_reading: str = "literal", **overrides) -> ClfCbfQpConfig:
    """Preset of Sec. 6.3.4: the double-tank QP with the ``literal`` or ``alternative`` xi/alpha reading."""
    xi, alpha = xi_reading_gains(xi_reading)
    base = dict(r_weight=100.0, slack_weight=100.0, xi_gain=xi, alpha_gain=alpha, u_bar=0.5, rho1=0.05, rho2=0.05,
                barrier=SuperellipseBarrierConfig(center=[0.375, 0.375], radius=0.275, p=4))
    base.update(overrides)
    cfg = ClfCbfQpConfig(**base)
    cfg.validate(f"tank_clf_cbf_qp_config({xi_reading})")
    return cfg


# ----------------------------------------------------------------------------------------------
# Exact small solvers
# ----------------------------------------------------------------------------------------------

def _solve_small(G, r):
    """G lam = r for a 1x1 / 2x2 / general SPD G (explicit formulas: numpy's solve costs ~10 us)."""
    k = r.size
    if k == 1:
        g = G[0, 0]
        return None if g <= 1e-300 else r / g
    if k == 2:
        a, b, c, d = G[0, 0], G[0, 1], G[1, 0], G[1, 1]
        det = a * d - b * c
        if abs(det) <= 1e-14 * (abs(a * d) + abs(b * c)) or det == 0.0:
            return None
        return np.array([d * r[0] - b * r[1], a * r[1] - c * r[0]]) / det
    try:
        return np.linalg.solve(G, r)
    except np.linalg.LinAlgError:
        return None


def solve_ball_qp(w0, A, b, m: int, radius: float, tol: float = 1e-9):
    """Exact solution of min 1/2 ||w - w0||^2 s.t. A w <= b, ||w[:m]|| <= radius (few rows).

    KKT enumeration over the active rows and the ball, smallest sets first; the objective is
    strictly convex, so the first KKT point found is THE minimiser. With the ball active the
    multiplier mu enters through t = 1/(1 + mu) in (0, 1]; ||w_u(t)|| is monotone in t (a
    larger penalty mu shrinks the penalised block), so the root is found by Brent's method.

    Args:
        w0: the unconstrained minimiser (k).
        A, b: rows (q x k), (q); q small (<= 4).
        m: the first m coordinates are in the ball.
        radius: ball radius >= 0 (``math.inf``: no ball).
        tol: feasibility / sign tolerance.

    Returns:
        (w, ok): the minimiser and True, or (None, False) if infeasible (no KKT point).
    """
    w0 = np.asarray(w0, dtype=float)
    A = np.asarray(A, dtype=float).reshape(-1, w0.size)
    b = np.asarray(b, dtype=float).reshape(-1)
    q = A.shape[0]
    btol = tol * (1.0 + np.abs(b))
    use_ball = math.isfinite(radius)
    r2 = radius * radius * (1.0 + 2e-9) + tol

    def feasible(w):
        if q and (A @ w - b > btol).any():
            return False
        return not use_ball or float(w[:m] @ w[:m]) <= r2

    if feasible(w0):
        return w0.copy(), True
    AAT = A @ A.T
    res0 = A @ w0 - b
    for size in range(0, q + 1):
        for S in itertools.combinations(range(q), size):
            idx = list(S)
            if size == 1:
                i = S[0]
                g = AAT[i, i]
                if g > 1e-300:
                    lam = res0[i] / g
                    if lam >= -tol:
                        w = w0 - A[i] * lam
                        if feasible(w):
                            return w, True
            elif size:
                lam = _solve_small(AAT[idx][:, idx], res0[idx])
                if lam is not None and (lam >= -tol).all():
                    w = w0 - A[idx].T @ lam
                    if feasible(w):
                        return w, True
            if use_ball:
                w = _ball_active(w0, A[idx] if size else None, b[idx] if size else None, m, radius, tol)
                if w is not None and feasible(w):
                    return w, True
    return None, False


def _ball_active(w0, As, bs, m, radius, tol):
    """KKT point with the ball and the rows As active (None if none with lambda, mu >= 0)."""
    if As is None:
        n0 = math.sqrt(float(w0[:m] @ w0[:m]))
        if n0 <= radius:
            return None
        w = w0.copy()
        w[:m] *= radius / n0
        return w
    Au, Ar = As[:, :m], As[:, m:]
    Guu, Grr = Au @ Au.T, Ar @ Ar.T
    cu, cr = Au @ w0[:m], Ar @ w0[m:]
    w0u = w0[:m]

    def point(t):
        lam = _solve_small(t * Guu + Grr, t * cu + cr - bs)
        if lam is None:
            return None, None
        return lam, t * (w0u - Au.T @ lam)

    def g(t):
        lam, wu = point(t)
        return math.inf if lam is None else math.sqrt(float(wu @ wu)) - radius

    t_lo = 1e-12
    g_hi = g(1.0)
    if not g_hi > 0.0:
        return None
    g_lo = g(t_lo)
    if not g_lo < 0.0:
        return None
    t = brentq(g, t_lo, 1.0, xtol=1e-15, rtol=1e-13, maxiter=200)
    lam, wu = point(t)
    if lam is None or not np.all(lam >= -tol):
        return None
    w = np.empty_like(w0)
    nu = math.sqrt(float(wu @ wu))
    w[:m] = wu * (radius / nu) if nu > 0 else wu  # remove the root-finding residual
    w[m:] = w0[m:] - Ar.T @ lam
    return w


def project_halfspace_ball(u_nom, a, b: float, radius: float):
    """Closed-form projection of u_nom onto {a^T u >= b} intersected with {||u|| <= radius}.

    Returns:
        (u, ok); ok is False if the set is empty (then u is None).
    """
    u_nom = np.asarray(u_nom, dtype=float)
    a = np.asarray(a, dtype=float)
    aa = float(a @ a)
    if aa == 0.0:
        if b > 0.0:
            return None, False
        n = math.sqrt(float(u_nom @ u_nom))
        return (u_nom * (radius / n) if n > radius else u_nom.copy()), True
    na = math.sqrt(aa)
    if b > radius * na * (1.0 + 1e-12):
        return None, False
    n = math.sqrt(float(u_nom @ u_nom))
    if float(a @ u_nom) >= b and n <= radius:
        return u_nom.copy(), True
    u1 = u_nom * (radius / n) if n > radius else u_nom
    if float(a @ u1) >= b:
        return u1.copy(), True
    u2 = u_nom + (b - float(a @ u_nom)) / aa * a
    if float(u2 @ u2) <= radius * radius:
        return u2, True
    c = (b / aa) * a
    s = math.sqrt(max(radius * radius - b * b / aa, 0.0))
    d = u2 - c
    nd = math.sqrt(float(d @ d))
    if nd == 0.0:  # u_nom on the axis: any point of the circle; pick one orthogonal to a
        e = np.zeros_like(a)
        e[int(np.argmin(np.abs(a)))] = 1.0
        d = e - (float(e @ a) / aa) * a
        nd = math.sqrt(float(d @ d))
    return c + (s / nd) * d, True


def project_halfspace_box(u_nom, a, b: float, lo, hi):
    """Closed-form projection of u_nom onto {a^T u >= b} intersected with the box [lo, hi].

    u(lam) = clip(u_nom + lam a, lo, hi), lam >= 0; a^T u(lam) is piecewise linear and
    non-decreasing, so lam is found exactly between the sorted breakpoints.

    Returns:
        (u, ok); ok is False if the set is empty (then u is None).
    """
    u_nom = np.asarray(u_nom, dtype=float)
    a = np.asarray(a, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    u = np.clip(u_nom, lo, hi)
    if float(a @ u) >= b:
        return u, True
    umax = np.where(a > 0, hi, lo)
    if float(a @ umax) < b - 1e-12 * (1.0 + abs(b)):
        return None, False
    nz = a != 0.0
    # breakpoints where a coordinate enters or leaves its bound
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(nz, (lo - u_nom) / a, 0.0)
        t2 = np.where(nz, (hi - u_nom) / a, 0.0)
    bps = np.unique(np.concatenate([t1[nz], t2[nz]]))
    bps = bps[bps > 0.0]
    prev_l, prev_v = 0.0, float(a @ u)
    for lam in bps:
        v = float(a @ np.clip(u_nom + lam * a, lo, hi))
        if v >= b:
            lam_star = prev_l + (b - prev_v) * (lam - prev_l) / (v - prev_v)
            return np.clip(u_nom + lam_star * a, lo, hi), True
        prev_l, prev_v = lam, v
    return umax, True


def solve_polytope_qp(u_nom, G, g, lo=None, hi=None, *, tol: float = 1e-10,
                      max_iter: int = 100):
    """Exact min ||u - u_nom||^2 s.t. G u >= g and lo <= u <= hi (either bound may be None).

    The box is added only if the minimiser over the rows G alone leaves it (then that minimiser
    is not feasible; otherwise it is optimal for the full problem): a filter whose torque box
    rarely binds pays for the rows only. See :func:`_dual_active_set`.

    Returns:
        (u, ok): ok False if the set is empty (then u is None).
    """
    u_nom = np.asarray(u_nom, dtype=float)
    m = u_nom.size
    G = np.asarray(G, dtype=float).reshape(-1, m)
    rg = np.asarray(g, dtype=float).reshape(-1) - G @ u_nom
    in_box = (lo is None or (u_nom >= lo).all()) and (hi is None or (u_nom <= hi).all())
    if in_box and (rg <= tol * (1.0 + np.abs(rg))).all():
        return u_nom.copy(), True
    if in_box:
        z, ok = _dual_active_set(G, rg, tol, max_iter)
        if not ok:
            return None, False
        u = u_nom + z
        if (lo is None or (u >= lo).all()) and (hi is None or (u <= hi).all()):
            return u, True
    A, r = [G], [rg]
    if lo is not None:
        A.append(np.eye(m))
        r.append(np.asarray(lo, dtype=float) - u_nom)
    if hi is not None:
        A.append(-np.eye(m))
        r.append(u_nom - np.asarray(hi, dtype=float))
    z, ok = _dual_active_set(np.vstack(A), np.concatenate(r), tol, max_iter)
    if not ok:
        return None, False
    u = u_nom + z
    return np.clip(u, lo if lo is not None else -np.inf, hi if hi is not None else np.inf), True  # round-off


def _dual_active_set(A, r, tol: float, max_iter: int):
    """min ||z|| s.t. A z >= r, exactly: the dual active-set method of Goldfarb and Idnani
    (Math. Prog. 27, 1983) for the identity Hessian, written in the multipliers: with z = u - u_nom and the stacked rows A z >= r
    (G, then the box as +-I), the minimiser is z = A_W^T lam_W for the active set W. Start at
    z = 0, add the most violated row p, then either the full step (p becomes active) or the
    partial step that drops the active row whose multiplier reaches 0; repeat. Finite for a
    strictly convex QP; every iteration solves a |W| x |W| system in K = A A^T (|W| <= m), so
    nothing of size m is touched inside the loop. u_nom feasible returns at once (the usual
    sample of a safety filter).

    Returns:
        (z, ok): the minimiser of ||z|| over {A z >= r}; ok False if that set is empty.
    """
    K = A @ A.T
    rtol = tol * (1.0 + np.abs(r))
    W: list[int] = []
    lam = np.zeros(0)
    s = -r                                              # A z - r at z = 0
    for _ in range(max_iter):
        p = int(np.argmin(s + rtol))
        if s[p] + rtol[p] >= 0.0:
            return A[W].T @ lam, True
        lam_p = 0.0
        kpp = K[p, p]
        while True:
            if W:
                rr = _solve_small(K[np.ix_(W, W)], K[W, p])
                if rr is None:                          # dependent active normals
                    return None, False
                Ad = K[:, p] - K[:, W] @ rr             # A d, d = a_p - A_W^T rr
            else:
                rr = lam
                Ad = K[:, p]
            dap = float(Ad[p])
            t2 = -float(s[p]) / dap if dap > 1e-12 * kpp else math.inf
            t1, k = math.inf, -1
            if W:
                for j in range(len(W)):
                    if rr[j] > 1e-14:
                        tj = lam[j] / rr[j]
                        if tj < t1:
                            t1, k = tj, j
            t = t2 if t2 <= t1 else t1
            if not math.isfinite(t):
                return None, False                      # the polytope is empty
            if math.isfinite(t2):
                s = s + t * Ad
            if W:
                lam = lam - t * rr
            lam_p += t
            if t2 <= t1:                                # full step: p joins W
                W.append(p)
                lam = np.append(lam, lam_p)
                break
            del W[k]                                    # partial step: k leaves W
            lam = np.delete(lam, k)
        s = K[:, W] @ lam - r                           # re-synchronise the slacks (z = A_W^T lam)
    return None, False


# ----------------------------------------------------------------------------------------------
# Scheme C: (6.58)
# ----------------------------------------------------------------------------------------------

def clf_cbf_rows(x, x_ref, f, B, config: ClfCbfQpConfig, x_barrier=None):
    """Rows of (6.58) in (u, delta): returns (A, b) of A [u; delta] <= b, V and th^.

    Row 0: L_f V + L_B V u - delta <= -xi(V) (6.58b); row 1: -(L_f th + L_B th u) <= alpha(th) (6.58c).
    ``x_barrier`` is where th^ is evaluated (x, or x - sigma for ``barrier_at = "z_hat"``).
    """
    bc = config.barrier
    V, gV = quadratic_clf(x, x_ref)
    th, gth = superellipse_barrier(x if x_barrier is None else x_barrier, np.asarray(bc.center, float),
                                   float(bc.radius), int(bc.p))
    LfV, LBV = lie_derivatives(gV, f, B)
    Lfh, LBh = lie_derivatives(gth, f, B)
    m = LBV.size
    A = np.zeros((2, m + 1))
    A[0, :m] = LBV
    A[0, m] = -1.0
    A[1, :m] = -LBh
    b = np.array([-config.xi_gain * V - LfV, config.alpha_gain * th + Lfh])
    return A, b, V, th


def solve_clf_cbf_qp(A, b, config: ClfCbfQpConfig):
    """Exact (6.58) from its rows (:func:`clf_cbf_rows`): closed form over its active sets.

    In u (cost 1/2 r||u||^2 + 1/2 l delta^2): delta = max(0, L_B V u - beta_V) at the optimum,
    so delta >= 0 never binds. The active sets, checked in order with their KKT signs:
    none (u = 0); the CLF row; the CBF row; both rows (2x2); the ball and the CLF row
    (closed form: u = -s a_V/||a_V||, ||u|| = U~_r); and last the ball with both rows, which
    needs no sign check (if the problem is feasible and no other set is optimal it must be
    this one): u on the circle {a_h^T u = c_h, ||u|| = U~_r} minimising L_B V u. The ball
    with only the CBF row active is degenerate (the minimum-norm point of a halfspace is
    inside the ball unless it is on the sphere) and is covered by the last case.
    :func:`solve_ball_qp` solves the same problem by generic enumeration (tests compare).

    Returns:
        (u, delta, ok); ok is False if {a_h^T u >= c_h} misses the ball (P17(b)).
    """
    m = A.shape[1] - 1
    r, l, rad = config.r_weight, config.slack_weight, config.input_radius
    tol = config.feas_tol
    aV, beta = A[0, :m], b[0]          # aV u - delta <= beta
    ah, ch = -A[1, :m], -b[1]          # ah u >= ch
    rad2 = rad * rad * (1.0 + 2e-9) + tol
    tV, th = tol * (1.0 + abs(beta)), tol * (1.0 + abs(ch))

    def ok_point(u, delta):
        return (float(aV @ u) - delta <= beta + tV and float(ah @ u) >= ch - th and float(u @ u) <= rad2)

    z = np.zeros(m)
    if ok_point(z, 0.0):
        return z, 0.0, True
    aa_V, aa_h, a_Vh = float(aV @ aV), float(ah @ ah), float(aV @ ah)
    k = aa_V / r + 1.0 / l             # CLF row alone: u = -(lam/r) aV, delta = lam/l
    if beta < 0.0:
        lam = -beta / k
        u, d = -(lam / r) * aV, lam / l
        if ok_point(u, d):
            return u, d, True
    if ch > 0.0 and aa_h > 0.0:        # CBF row alone: u = (nu/r) ah
        u = (ch / aa_h) * ah
        if ok_point(u, 0.0):
            return u, 0.0, True
    # both rows: [k, -a_Vh/r; -a_Vh/r, aa_h/r] [lam; nu] = [-beta; ch]
    g11, g12, g22 = k, -a_Vh / r, aa_h / r
    det = g11 * g22 - g12 * g12
    if det > 1e-14 * g11 * g22:
        lam = (g22 * -beta - g12 * ch) / det
        nu = (g11 * ch - g12 * -beta) / det
        if lam >= -tol and nu >= -tol:
            u, d = (-lam * aV + nu * ah) / r, max(lam / l, 0.0)
            if ok_point(u, d):
                return u, d, True
    # ball + CLF row: u = -rad aV/||aV||, delta = aV u - beta, and mu >= 0 <=> delta l ||aV|| >= r rad
    nV = math.sqrt(aa_V)
    if nV > 0.0:
        u = -(rad / nV) * aV
        d = -rad * nV - beta
        if d >= 0.0 and l * d * nV >= r * rad * (1.0 - 1e-12) and ok_point(u, d):
            return u, d, True
    # ball + both rows
    if aa_h == 0.0:
        return None, None, False
    c = (ch / aa_h) * ah
    s2 = rad * rad - ch * ch / aa_h
    if s2 < -tol:
        return None, None, False
    s = math.sqrt(max(s2, 0.0))
    ap = aV - (a_Vh / aa_h) * ah
    nap = math.sqrt(float(ap @ ap))
    u = c - (s / nap) * ap if nap > 1e-300 else c
    if float(ah @ u) < ch:  # keep the CBF row exact despite rounding
        u = u + ((ch - float(ah @ u)) / aa_h) * ah
    return u, max(float(aV @ u) - beta, 0.0), True


def solve_clf_cbf_qp_enumerated(A, b, config: ClfCbfQpConfig):
    """(6.58) by the generic :func:`solve_ball_qp` after the scaling w = (sqrt(r) u, sqrt(l) delta).

    The reference for :func:`solve_clf_cbf_qp` (same result, ~5x slower when the ball is active).
    """
    m = A.shape[1] - 1
    sr, sl = math.sqrt(config.r_weight), math.sqrt(config.slack_weight)
    As = A.copy()
    As[:, :m] /= sr
    As[:, m] /= sl
    w, ok = solve_ball_qp(np.zeros(m + 1), As, b, m, sr * config.input_radius, config.feas_tol)
    if not ok:
        return None, None, False
    return w[:m] / sr, max(w[m] / sl, 0.0), True


def max_rate_in_ball(a, radius: float) -> np.ndarray:
    """argmax_{||u|| <= radius} a^T u = radius a/||a|| (0 if a = 0): the ``max_barrier_rate`` fallback."""
    a = np.asarray(a, dtype=float)
    n = math.sqrt(float(a @ a))
    return np.zeros_like(a) if n == 0.0 else a * (radius / n)


def max_rate_in_box(a, lo, hi) -> np.ndarray:
    """argmax_{lo <= u <= hi} a^T u (hi where a > 0, lo where a < 0, the centre where a = 0)."""
    a = np.asarray(a, dtype=float)
    return np.where(a > 0, hi, np.where(a < 0, lo, 0.5 * (np.asarray(lo) + np.asarray(hi))))


# ----------------------------------------------------------------------------------------------
# Generic safety filter
# ----------------------------------------------------------------------------------------------

@dataclasses.dataclass
class StateBoundBarrier:
    """Relative-degree-1 barrier on one state: h = upper - x_i (``side="upper"``) or x_i - lower.

    Condition L_f h + L_B h u >= -alpha h (6.44).

    Attributes:
        index: the state index i.
        bound: the limit value (nan = not set).
        side: ``"upper"`` or ``"lower"``.
        alpha: class-K gain > 0 [1/s] (nan = not set: no dissertation value, the user's choice).
    """

    index: int = 0
    bound: float = _UNSET
    side: str = "upper"
    alpha: float = _UNSET

    def validate(self, n: int, where: str = "StateBoundBarrier") -> None:
        if not 0 <= int(self.index) < n:
            raise ConfigError(f"{where}: index={self.index!r} must be in [0, {n})")
        if self.side not in ("upper", "lower"):
            raise ConfigError(f"{where}: side={self.side!r} must be 'upper' or 'lower'")
        if not math.isfinite(float(self.bound)):
            raise ConfigError(f"{where}: bound={self.bound!r} must be finite (not set)")
        check_positive(where, "alpha", self.alpha)

    def value(self, x) -> float:
        d = float(self.bound) - float(x[self.index])
        return d if self.side == "upper" else -d

    def row(self, x, f, B):
        """(a, b, h): a^T u >= b."""
        s = -1.0 if self.side == "upper" else 1.0
        h = self.value(x)
        return s * B[self.index], -self.alpha * h - s * float(f[self.index]), h


@dataclasses.dataclass
class PositionLimitBarrier:
    """Relative-degree-2 exponential CBF for a position limit of a mechanical model.

    x contains q_i at ``q_index`` and v_i = q_i' at ``v_index``; row ``accel_row`` of the
    model (f, B) is v_i' = f_r + B_r u (``accel_row = v_index`` for a full state model,
    or i for an acceleration model q'' = f(x) + B(x) u). With h = q_max - q_i (upper) or
    q_i - q_min (lower) and a double pole at -``rate``, the exponential CBF condition is
    h'' + 2 rate h' + rate^2 h >= 0 (forward-invariant {h >= 0} for h(0) >= 0, h'(0) + rate h(0) >= 0).

    Attributes:
        q_index, v_index, accel_row: see above.
        bound: the limit (nan = not set).
        side: ``"upper"`` or ``"lower"``.
        rate: pole rate > 0 [1/s] (nan = not set: no dissertation value, the user's choice).
    """

    q_index: int = 0
    v_index: int = 1
    accel_row: int = 1
    bound: float = _UNSET
    side: str = "upper"
    rate: float = _UNSET

    def validate(self, n: int, n_f: int | None = None, where: str = "PositionLimitBarrier") -> None:
        n_f = n if n_f is None else n_f
        for name, v, lim in (("q_index", self.q_index, n), ("v_index", self.v_index, n),
                             ("accel_row", self.accel_row, n_f)):
            if not 0 <= int(v) < lim:
                raise ConfigError(f"{where}: {name}={v!r} must be in [0, {lim})")
        if self.side not in ("upper", "lower"):
            raise ConfigError(f"{where}: side={self.side!r} must be 'upper' or 'lower'")
        if not math.isfinite(float(self.bound)):
            raise ConfigError(f"{where}: bound={self.bound!r} must be finite (not set)")
        check_positive(where, "rate", self.rate)

    def value(self, x) -> float:
        d = float(self.bound) - float(x[self.q_index])
        return d if self.side == "upper" else -d

    def row(self, x, f, B):
        s = -1.0 if self.side == "upper" else 1.0
        h = self.value(x)
        hd = s * float(x[self.v_index])
        k1, k0 = 2.0 * self.rate, self.rate * self.rate
        return s * B[self.accel_row], -k1 * hd - k0 * h - s * float(f[self.accel_row]), h


@dataclasses.dataclass
class CallableBarrier:
    """Relative-degree-1 barrier from user callables h(x) -> float and grad_h(x) -> (n,).

    Not loadable from YAML (callables). Condition grad_h.(f + B u) >= -alpha h.
    """

    h: object = None
    grad_h: object = None
    alpha: float = _UNSET

    def validate(self, n: int, where: str = "CallableBarrier") -> None:
        if not callable(self.h) or not callable(self.grad_h):
            raise ConfigError(f"{where}: h={self.h!r} and grad_h={self.grad_h!r} must be callables")
        check_positive(where, "alpha", self.alpha)

    def value(self, x) -> float:
        return float(self.h(x))

    def row(self, x, f, B):
        hv = float(self.h(x))
        g = np.asarray(self.grad_h(x), dtype=float)
        return g @ B, -self.alpha * hv - float(g @ f), hv


@dataclasses.dataclass
class CbfFilterConfig:
    """The safety filter min ||u - u_nom||^2 s.t. barrier rows, u in U.

    Attributes:
        input_set: ``"ball"`` (||u|| <= radius), ``"box"`` (lower <= u <= upper) or ``"none"``.
        radius: the ball radius (> 0 for a ball).
        lower, upper: the box (m each; lower < upper).
        fallback: ``"nominal"`` (default: u_nom projected onto U, the filter gives up for one
            sample), ``"max_barrier_rate"`` (the input of U maximising the sum of the active
            barrier rates) or ``"hold"`` (the previous output).
        solver: ``"closed_form"`` (one barrier: closed form; a box or no input set with any
            number of barriers: the exact dual active set :func:`solve_polytope_qp`; a ball with
            <= 4 barriers: exact KKT enumeration; a ball with more: the Drake path) or ``"drake"``.
        active_tol: ||u - u_nom|| above which the filter counts as active (1e-9).
    """

    input_set: str = "none"
    radius: float = math.inf
    lower: list[float] = dataclasses.field(default_factory=list)
    upper: list[float] = dataclasses.field(default_factory=list)
    fallback: str = "nominal"
    solver: str = "closed_form"
    active_tol: float = 1e-9

    def validate(self, m: int, where: str = "CbfFilterConfig") -> None:
        if self.input_set not in INPUT_SETS:
            raise ConfigError(f"{where}: input_set={self.input_set!r} must be one of {INPUT_SETS}")
        if self.input_set == "ball":
            check_positive(where, "radius", self.radius)
            if not math.isfinite(self.radius):
                raise ConfigError(f"{where}: radius={self.radius!r} must be finite for input_set='ball'")
        if self.input_set == "box":
            lo = np.asarray(self.lower, dtype=float).reshape(-1)
            hi = np.asarray(self.upper, dtype=float).reshape(-1)
            if lo.size != m or hi.size != m:
                raise ConfigError(f"{where}: lower={self.lower!r}, upper={self.upper!r} must have {m} entries")
            if not np.all(lo < hi):
                raise ConfigError(f"{where}: lower={self.lower!r} must be < upper={self.upper!r} in every entry "
                                  "(else the input box is empty)")
        if self.fallback not in FALLBACKS:
            raise ConfigError(f"{where}: fallback={self.fallback!r} must be one of {FALLBACKS}")
        if self.solver not in SOLVER_PATHS:
            raise ConfigError(f"{where}: solver={self.solver!r} must be one of {SOLVER_PATHS}")
        check_positive(where, "active_tol", self.active_tol)


def barrier_rows(barriers, x, f, B):
    """Stack the rows of the barriers: (G, g, h) meaning G u >= g, h the barrier values."""
    q = len(barriers)
    m = B.shape[1]
    G = np.empty((q, m))
    g = np.empty(q)
    h = np.empty(q)
    for i, bar in enumerate(barriers):
        G[i], g[i], h[i] = bar.row(x, f, B)
    return G, g, h


def project_input_set(u, config: CbfFilterConfig) -> np.ndarray:
    """u projected onto the input set of ``config``."""
    if config.input_set == "ball":
        n = math.sqrt(float(u @ u))
        return u * (config.radius / n) if n > config.radius else u.copy()
    if config.input_set == "box":
        return np.clip(u, config.lower, config.upper)
    return u.copy()


def filter_closed_form(u_nom, G, g, config: CbfFilterConfig):
    """Exact filter for the small cases; returns (u, ok, handled).

    handled is False when the case needs the general (Drake) solver: a ball with more than
    4 barriers. Any number of barriers with a box or no input set: :func:`solve_polytope_qp`.
    """
    q = G.shape[0]
    u_nom = np.asarray(u_nom, dtype=float)
    if q == 0:
        return project_input_set(u_nom, config), True, True
    if q == 1:
        if config.input_set == "box":
            u, ok = project_halfspace_box(u_nom, G[0], g[0], config.lower, config.upper)
        else:
            u, ok = project_halfspace_ball(u_nom, G[0], g[0],
                                           config.radius if config.input_set == "ball" else math.inf)
        return u, ok, True
    if config.input_set == "ball":
        if q > 4:
            return None, False, False
        u, ok = solve_ball_qp(u_nom, -G, -g, u_nom.size, config.radius)
        return u, ok, True
    if config.input_set == "box":
        u, ok = solve_polytope_qp(u_nom, G, g, np.asarray(config.lower, float), np.asarray(config.upper, float))
    else:
        u, ok = solve_polytope_qp(u_nom, G, g)
    return u, ok, True
