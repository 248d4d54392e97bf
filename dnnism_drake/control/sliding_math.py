"""The integral sliding variable of (5.39)-(5.43), pure numpy (never imports pydrake).

Literal form (5.39)-(5.43)::

    sigma = sigma0 - z_hat,   sigma0 = C1 (x1 - x1*) + C2 (x2 - x2*)              (5.5), (5.39)
    z_hat' = C1 [f1_hat - x1*'] + C2 [f2_hat + B_hat u_n - x2*'],  z_hat(t0) = sigma0(x(t0))   (5.43)

Reference-free identity I1 (spec-ch5 §2.13, checked in review-ch5 §1.1): with
``w = z_hat + C x*``::

    w' = C1 f1_hat + C2 (f2_hat + B_hat u_n),   w(t0) = C x(t0),   sigma = C x - w

exactly, for any C^1 reference, and x*' is never needed. It is the only correct form for a
piecewise-constant reference (the Duffing set point jumps at 20 s): the literal (5.43) with
x*' = 0 would make sigma jump by -C dx* (spec P3). Note that z_hat is driven by the NOMINAL
control u_n only, never by u = u_n + u_r (5.43); the switching part acts through the plant.

Forward Euler with period Ts: ``w_{k+1} = w_k + Ts (C1 f1_k + C2 (f2_hat_k + B_hat_k u_n,k))``.

Generic form (:class:`IntegralSlidingLaw`, the ONE implementation used by the composite
controller and by the modular :class:`~dnnism_drake.control.sliding.IntegralSlidingVariable`)::

    sigma = C xi - w,   w_{k+1} = w_k + Ts (C1 y1_k + C2 y2_k),   w(t_a) = C xi(t_a)

with xi the sliding coordinate and y = [y1; y2] the model-predicted xi' under the NOMINAL
input only:

* state form (Ch. 5, 6, 9, 10): xi = x, y1 = f1 (x2, a known f1 or f1_hat), y2 = f2_hat + B_hat u_n;
* observer form (7.9)-(7.10) (Ch. 7): xi = x - x_hat, y1 = Phi_hat^[1](x) - d1,
  y2 = Phi_hat^[2](x) - d2 + (B(x) - B(x_hat)) u - B(x_hat) v_n, w(t0) = z(t0) = 0 because
  x_hat(t0) = x(t0) (:func:`observer_rates`).

Anchors (spec-ch6 §2.6, §3.5 and (6.7); spec-ch10 §2.7): re-setting ``w := C xi(t_k)`` makes
sigma(t_k) = 0 and is exactly the ISM restarted at t_k (z(t_k) = sigma0(t_k)). It happens at
the first sample (P2), and, when configured, whenever the ``mode`` input changes value
(``reset_on_mode``) or the reference jumps (``reset_on_reference_jump``: x*_k departs from its
one-step prediction x*_{k-1} + Ts x*'_{k-1} by more than the threshold,
:func:`reference_jumped`).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, as_matrix, check_positive


def sliding_matrices(n: int, m: int, *, c1: float = 1.0, c2: float = 1.0, C1=None, C2=None,
                     where: str = "sliding") -> tuple[np.ndarray, np.ndarray]:
    """Builds and checks (C1, C2) of sigma0 = C1 x1 + C2 x2 (5.5).

    Args:
        n, m: state and input sizes (x1 has n - m entries, x2 has m).
        c1, c2: scales used when C1 / C2 is empty or None: C1 = c1 I, C2 = c2 I (C1 = c1 I
            needs n - m = m).
        C1: m x (n - m) matrix (nested list), or empty / None.
        C2: m x m matrix, or empty / None; must be nonsingular (Ass. 5.4 wants C2 B SPD;
            C2 = kappa I with kappa > 0 suffices).
        where: prefix of error messages (the config class).
    Raises:
        ConfigError: naming the field, on a wrong shape, a singular C2 or n - m != m with
            the scalar form.
    """
    n, m = int(n), int(m)
    if C1 is None or np.size(C1) == 0:
        if n - m != m:
            raise ConfigError(f"{where}: C1 is empty, and c1={c1!r} * I needs n - m = m; got n={n}, m={m}; "
                              "give C1 as an m x (n - m) matrix")
        C1 = float(c1) * np.eye(m)
    C1 = as_matrix(where, "C1", C1, rows=m, cols=n - m)
    if C2 is None or np.size(C2) == 0:
        C2 = float(c2) * np.eye(m)
    C2 = as_matrix(where, "C2", C2, rows=m, cols=m)
    rc = 1.0 / np.linalg.cond(C2) if np.all(np.isfinite(C2)) else 0.0
    if not rc > 1e-12:
        raise ConfigError(f"{where}: C2={C2.tolist()!r} is singular (reciprocal condition {rc:.3g}); "
                          "Ass. 5.4 needs C2 B positive definite, e.g. C2 = kappa I with kappa > 0")
    return C1, C2


def sigma0(C1, C2, x, x_ref) -> np.ndarray:
    """sigma0 = C1 (x1 - x1*) + C2 (x2 - x2*) (5.5)."""
    e = np.asarray(x, dtype=float) - np.asarray(x_ref, dtype=float)
    p = C1.shape[1]
    return C1 @ e[:p] + C2 @ e[p:]


def w_initial(C, x) -> np.ndarray:
    """w(t0) = C x(t0): with it sigma(t0) = 0 exactly (P2)."""
    return np.asarray(C, dtype=float) @ np.asarray(x, dtype=float)


def integral_sigma(C, x, w) -> np.ndarray:
    """sigma = C x - w (identity I1 for (5.39))."""
    return np.asarray(C, dtype=float) @ np.asarray(x, dtype=float) - np.asarray(w, dtype=float)


def w_rate(C1, C2, f1, f2_hat, B_hat, u_n) -> np.ndarray:
    """w' = C1 f1 + C2 (f2_hat + B_hat u_n) (I1 of (5.43)); f1 known or estimated.

    The literal formula, an independent reference for tests of :class:`IntegralSlidingLaw`."""
    return C1 @ np.asarray(f1, dtype=float) + C2 @ (np.asarray(f2_hat, dtype=float)
                                                    + np.asarray(B_hat, dtype=float) @ np.asarray(u_n, dtype=float))


def z_hat_rate(C1, C2, f1, f2_hat, B_hat, u_n, xdot_ref) -> np.ndarray:
    """The literal z_hat' of (5.43): C1 (f1 - x1*') + C2 (f2_hat + B_hat u_n - x2*'); for tests."""
    xdr = np.asarray(xdot_ref, dtype=float)
    p = C1.shape[1]
    return w_rate(C1, C2, f1, f2_hat, B_hat, u_n) - C1 @ xdr[:p] - C2 @ xdr[p:]


def predicted_x2_rate(f2_hat, B_hat, u_n, out) -> np.ndarray:
    """y2 = f2_hat + B_hat u_n (state form of (5.43)): the model-predicted x2' under u_n only."""
    B_hat.dot(u_n, out=out)
    out += f2_hat
    return out


def observer_rates(phi_hat, d, B_x, B_xhat, u, v_n, p: int, out1=None, out2=None) -> tuple[np.ndarray, np.ndarray]:
    """(y1, y2) of the observer form (7.10): y1 = Phi_hat^[1](x) - d1,
    y2 = Phi_hat^[2](x) - d2 + (B(x) - B(x_hat)) u - B(x_hat) v_n.

    Args:
        phi_hat: the drift estimate at the PLANT state x (n = [Phi1; Phi2]).
        d: the observer's drift (n; reading A: Phi_hat(x), B: Phi_hat(x_hat), D: 0).
        B_x, B_xhat: B(x) and B(x_hat) (m x m); pass the SAME array for a constant B (the
            (B(x) - B(x_hat)) u term is then exactly 0 and skipped).
        u: the applied control (the observer uses u, not u + Delta u); v_n: the observer's
            nominal injection.
        p: n - m.
        out1, out2: optional buffers (sizes n - m and m) for y1 and y2 (the hot path).
    """
    phi_hat, d = np.asarray(phi_hat, dtype=float), np.asarray(d, dtype=float)
    y1 = np.subtract(phi_hat[:p], d[:p], out=out1)
    y2 = np.subtract(phi_hat[p:], d[p:], out=out2)
    if B_x is not B_xhat:
        y2 += (B_x - B_xhat) @ np.asarray(u, dtype=float)
    y2 -= B_xhat @ np.asarray(v_n, dtype=float)
    return y1, y2


def reference_jumped(x_ref, prev_x_ref, prev_xdot_ref, period: float, threshold: float) -> bool:
    """True if ||x*_k - (x*_{k-1} + Ts x*'_{k-1})|| > threshold (a jump of the reference, as at
    every vision frame of Ch. 10; a smooth reference moves by O(Ts^2) from its prediction)."""
    d = np.asarray(x_ref, dtype=float) - prev_x_ref - period * prev_xdot_ref
    return math.sqrt(float(d @ d)) > threshold


class IntegralSlidingLaw:
    """sigma = C xi - w and w_{k+1} = w_k + Ts (C1 y1 + C2 y2): the one implementation (see the
    module docstring), with the identity shortcuts of the Ch. 5 experiments (C1 = C2 = I).

    Args:
        C1, C2: the sliding matrices (m x (n - m), m x m).
        period: Ts [s].
    """

    def __init__(self, C1, C2, period: float):
        self.C1, self.C2 = np.asarray(C1, dtype=float), np.asarray(C2, dtype=float)
        self.C = np.hstack([self.C1, self.C2])
        self.m, self.p = self.C2.shape[0], self.C1.shape[1]
        self.period = float(period)
        self.c2_identity = bool(np.array_equal(self.C2, np.eye(self.m)))
        self.c1_identity = self.p == self.m and bool(np.array_equal(self.C1, np.eye(self.m)))
        self._tmp = np.zeros(self.m)

    def anchor(self, xi, w) -> None:
        """w <- C xi: sigma = 0 at this sample (the first sample, P2, or a reset)."""
        np.dot(self.C, xi, out=w)

    def sigma(self, xi, w, out) -> np.ndarray:
        """out <- C xi - w."""
        p = self.p
        if self.c1_identity and self.c2_identity:
            np.add(xi[:p], xi[p:], out=out)
        else:
            self.C.dot(xi, out=out)
        out -= w
        return out

    def advance(self, w, y1, y2) -> None:
        """w <- w + Ts (C1 y1 + C2 y2) in place (``y2`` may be overwritten)."""
        tmp = y2
        if not self.c2_identity:
            tmp = self.C2.dot(y2, out=self._tmp)
        if self.c1_identity:
            tmp += y1
        else:
            tmp += self.C1.dot(y1)
        tmp *= self.period
        w += tmp


#: Values of ``SlidingConfig.f1``.
F1_MODES = ("x2", "network", "callable", "none")
#: Values of ``SlidingConfig.form``.
SLIDING_FORMS = ("state", "observer")


@dataclasses.dataclass
class SlidingConfig:
    """The sliding surface sigma0 = C1 x1 + C2 x2 (5.5) and how f1 is obtained.

    Attributes:
        c1, c2: scales of C1 = c1 I and C2 = c2 I when ``C1`` / ``C2`` are empty; 1 in every
            Ch. 5 experiment (sigma0 = (x1 - x1*) + (x2 - x2*)). c1 = 0 (>= 0 allowed) is the
            sigma0 = C2 x2 of scheme B, (6.31); c2 > 0 (Ass. 5.4).
        C1: optional m x (n - m) matrix (nested list) overriding ``c1``.
        C2: optional m x m matrix overriding ``c2``; C2 B must be positive definite (Ass. 5.4).
        f1: ``"x2"`` = f1 is known and equal to x2 (Duffing, Panda: every experiment, spec
            §2.12; needs n - m = m); ``"network"`` = the general case, Phi_hat estimates
            [f1; f2] and the drift cotangent is C^T sigma; ``"callable"`` = a known f1(x) given
            to the block's constructor; ``"none"`` = there is no x1 part (n = m, every state
            is actuated: scheme C of Ch. 6, (6.39)-(6.41), sigma0 = C2 (x - x*), C1 empty).
        form: ``"state"`` (xi = x, every controller) or ``"observer"`` (xi = x - x_hat, the
            ISM unknown-input observer of (7.9)-(7.10); modular IntegralSlidingVariable only).
        reset_on_mode: re-anchor sigma (w := C xi, so sigma = 0) at every sample where the
            ``mode`` input differs from its value at the previous sample: the resets of
            (6.7) / spec-ch6 §3.5 at each change of the avoidance flag. Default off (Ch. 5).
        reset_on_reference_jump: a threshold on ||x*_k - (x*_{k-1} + Ts x*'_{k-1})||; above
            it sigma is re-anchored (spec-ch10 §2.7: "reset z := sigma0 whenever q* changes").
            0 = off (default: with sigma = C x - w a jump leaves sigma continuous anyway, P3).
    """

    c1: float = 1.0
    c2: float = 1.0
    C1: list[list[float]] = dataclasses.field(default_factory=list)
    C2: list[list[float]] = dataclasses.field(default_factory=list)
    f1: str = "x2"
    form: str = "state"
    reset_on_mode: bool = False
    reset_on_reference_jump: float = 0.0

    def validate(self, where: str = "SlidingConfig") -> None:
        check_positive(where, "c1", self.c1, allow_zero=True)
        check_positive(where, "c2", self.c2)
        if self.f1 not in F1_MODES:
            raise ConfigError(f"{where}.f1={self.f1!r}; allowed: {F1_MODES}")
        if self.form not in SLIDING_FORMS:
            raise ConfigError(f"{where}.form={self.form!r}; allowed: {SLIDING_FORMS}")
        check_positive(where, "reset_on_reference_jump", self.reset_on_reference_jump, allow_zero=True)

    def matrices(self, n: int, m: int, where: str = "SlidingConfig") -> tuple[np.ndarray, np.ndarray]:
        """(C1, C2) for state size n and input size m (see :func:`sliding_matrices`)."""
        if self.f1 == "none" or n == m:
            if self.f1 != "none" or n != m:
                raise ConfigError(f"{where}.f1={self.f1!r} with n={n}, m={m}: a class without an x1 part (n = m) "
                                  "needs f1='none', and f1='none' needs n = m")
            _, C2 = sliding_matrices(2 * m, m, c2=self.c2, C2=self.C2, where=where)
            return np.zeros((m, 0)), C2
        if self.f1 == "x2" and n - m != m:
            raise ConfigError(f"{where}.f1='x2' needs n - m = m (f1 = x2); got n={n}, m={m}")
        return sliding_matrices(n, m, c1=self.c1, c2=self.c2, C1=self.C1, C2=self.C2, where=where)
