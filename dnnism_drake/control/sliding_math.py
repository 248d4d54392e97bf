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
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses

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
    """w' = C1 f1 + C2 (f2_hat + B_hat u_n) (I1 of (5.43)); f1 known or estimated."""
    return C1 @ np.asarray(f1, dtype=float) + C2 @ (np.asarray(f2_hat, dtype=float)
                                                    + np.asarray(B_hat, dtype=float) @ np.asarray(u_n, dtype=float))


def z_hat_rate(C1, C2, f1, f2_hat, B_hat, u_n, xdot_ref) -> np.ndarray:
    """The literal z_hat' of (5.43): C1 (f1 - x1*') + C2 (f2_hat + B_hat u_n - x2*'); for tests."""
    xdr = np.asarray(xdot_ref, dtype=float)
    p = C1.shape[1]
    return w_rate(C1, C2, f1, f2_hat, B_hat, u_n) - C1 @ xdr[:p] - C2 @ xdr[p:]


#: Values of ``SlidingConfig.f1``.
F1_MODES = ("x2", "network", "callable")


@dataclasses.dataclass
class SlidingConfig:
    """The sliding surface sigma0 = C1 x1 + C2 x2 (5.5) and how f1 is obtained.

    Attributes:
        c1, c2: scales of C1 = c1 I and C2 = c2 I when ``C1`` / ``C2`` are empty; 1 in every
            Ch. 5 experiment (sigma0 = (x1 - x1*) + (x2 - x2*)).
        C1: optional m x (n - m) matrix (nested list) overriding ``c1``.
        C2: optional m x m matrix overriding ``c2``; C2 B must be positive definite (Ass. 5.4).
        f1: ``"x2"`` = f1 is known and equal to x2 (Duffing, Panda: every experiment, spec
            §2.12; needs n - m = m); ``"network"`` = the general case, Phi_hat estimates
            [f1; f2] and the drift cotangent is C^T sigma; ``"callable"`` = a known f1(x) given
            to the block's constructor.
    """

    c1: float = 1.0
    c2: float = 1.0
    C1: list[list[float]] = dataclasses.field(default_factory=list)
    C2: list[list[float]] = dataclasses.field(default_factory=list)
    f1: str = "x2"

    def validate(self, where: str = "SlidingConfig") -> None:
        check_positive(where, "c1", self.c1)
        check_positive(where, "c2", self.c2)
        if self.f1 not in F1_MODES:
            raise ConfigError(f"{where}.f1={self.f1!r}; allowed: {F1_MODES}")

    def matrices(self, n: int, m: int, where: str = "SlidingConfig") -> tuple[np.ndarray, np.ndarray]:
        """(C1, C2) for state size n and input size m (see :func:`sliding_matrices`)."""
        if self.f1 == "x2" and n - m != m:
            raise ConfigError(f"{where}.f1='x2' needs n - m = m (f1 = x2); got n={n}, m={m}")
        return sliding_matrices(n, m, c1=self.c1, c2=self.c2, C1=self.C1, C2=self.C2, where=where)
