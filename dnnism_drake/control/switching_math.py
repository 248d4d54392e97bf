"""Discontinuous (switching) laws of the ISM schemes, pure numpy (never imports pydrake).

Each law is written once here and called by the composite controller and the modular
blocks alike. ``sign`` is -1 for a controller and +1 for an observer's injection (7.4).

* Unit vector, eq. (5.44) / (5.9) / (2.71): ``u_r = -rho sigma / ||sigma||`` with
  ``u_r = 0`` at ``sigma = 0`` (spec P25: any value in the ball of radius rho is admissible
  there; 0 keeps an exactly-zero sigma where it is).
* Component-wise sign (relay), eq. (2.5) / (2.81a): ``u_r = -rho sign(sigma)``, sign(0) = 0.
* Boundary layer, eq. (5.70): ``u_r = -rho sigma / (||sigma|| + eps_bl)``.
* Average control, eqs. (5.67)-(5.68) = (2.75): the first-order low-pass filter
  ``mu d/dt u_av = u_r - u_av`` with ``mu`` a TIME CONSTANT in seconds (spec P27), in its
  exact zero-order-hold discretisation ``u_av <- e^{-Ts/mu} u_av + (1 - e^{-Ts/mu}) u_r``
  (explicit Euler would need Ts < mu and is not used).

The chattering-reduction variants (boundary layer, filter) give up the ideal sliding mode
and only guarantee a practical one (Sec. 5.4.2).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive

#: Names accepted by :func:`switching_law` (and ``SwitchingConfig.law``).
SWITCHING_LAWS = ("unit_vector", "sign", "boundary_layer")
#: Values of ``SwitchingConfig.sign``: -1 for a controller (u_r = -rho ...), +1 for the
#: observers of Ch. 7-8 (v_r = +rho sigma/||sigma||, (7.4)), whose sigma-dynamics carry -B(x_hat) v_r.
SWITCHING_SIGNS = (-1.0, 1.0)


def _norm(sigma, norm):
    return math.sqrt(float(sigma @ sigma)) if norm is None else float(norm)


def unit_vector(sigma, rho: float, out=None, *, sign: float = -1.0, norm=None) -> np.ndarray:
    """u_r = sign rho sigma/||sigma|| (5.44) (sign = -1; +1 is (7.4)); zero when sigma = 0 exactly (P25)."""
    sigma = np.asarray(sigma, dtype=float)
    out = np.empty_like(sigma) if out is None else out
    nrm = _norm(sigma, norm)
    if nrm == 0.0:
        out[...] = 0.0
    else:
        np.multiply(sigma, sign * float(rho) / nrm, out=out)
    return out


def sign_law(sigma, rho, out=None, *, sign: float = -1.0) -> np.ndarray:
    """u_r = sign rho sign(sigma), per component, with sign(0) = 0 (2.5) (sign = -1)."""
    sigma = np.asarray(sigma, dtype=float)
    out = np.empty_like(sigma) if out is None else out
    np.sign(sigma, out=out)
    np.multiply(out, sign * np.asarray(rho, dtype=float), out=out)
    return out


def boundary_layer(sigma, rho: float, eps_bl: float, out=None, *, sign: float = -1.0, norm=None) -> np.ndarray:
    """u_r = sign rho sigma/(||sigma|| + eps_bl) (5.70) (sign = -1), eps_bl > 0."""
    sigma = np.asarray(sigma, dtype=float)
    out = np.empty_like(sigma) if out is None else out
    nrm = _norm(sigma, norm)
    np.multiply(sigma, sign * float(rho) / (nrm + float(eps_bl)), out=out)
    return out


def switching_law(law: str, sigma, rho: float, *, eps_bl: float = 1e-3, sign: float = -1.0, out=None,
                  norm=None) -> np.ndarray:
    """Dispatches to :func:`unit_vector`, :func:`sign_law` or :func:`boundary_layer`.

    ``norm`` may pass a precomputed ||sigma|| (the controller has it already)."""
    if law == "unit_vector":
        return unit_vector(sigma, rho, out, sign=sign, norm=norm)
    if law == "sign":
        return sign_law(sigma, rho, out, sign=sign)
    if law == "boundary_layer":
        return boundary_layer(sigma, rho, eps_bl, out, sign=sign, norm=norm)
    raise ValueError(f"switching_law: law={law!r}; allowed: {SWITCHING_LAWS}")


def lowpass_factor(period: float, mu: float) -> float:
    """The pole a = e^{-Ts/mu} of the exact discretisation of (2.75) for a held input."""
    return math.exp(-float(period) / float(mu))


def lowpass_update(u_av, u_r, a: float) -> np.ndarray:
    """u_av <- a u_av + (1 - a) u_r in place (the exact ZOH step of (2.75)/(5.68), pole a)."""
    u_av *= a
    u_av += (1.0 - a) * u_r
    return u_av


def lowpass_step(u_av, u_r, period: float, mu: float, out=None) -> np.ndarray:
    """One exact ZOH step of (2.75)/(5.68): ``a u_av + (1 - a) u_r`` with a = e^{-Ts/mu}.

    For a unit step input from u_av(0) = 0, k steps give exactly 1 - e^{-k Ts/mu}, the
    solution (2.76) sampled at t_k.
    """
    a = lowpass_factor(period, mu)
    out = np.array(u_av, dtype=float) if out is None else out
    if out is not u_av:
        out[...] = u_av
    return lowpass_update(out, np.asarray(u_r, dtype=float), a)


@dataclasses.dataclass
class SwitchingConfig:
    """The discontinuous part u_r and its chattering reduction (Sec. 5.4.2).

    Attributes:
        law: ``"unit_vector"`` (5.44), the law of every Ch. 5 experiment; ``"sign"``
            (component-wise relay (2.5)); ``"boundary_layer"`` (5.70).
        eps_bl: the boundary-layer constant eps_sigma of (5.70), "arbitrarily small"
            [NOT REPORTED]; 1e-3 = the practical-sliding threshold varsigma.
        filtered: apply the average control (5.67)-(5.68): u = u_n + u_av with the low-pass
            filter of time constant ``mu``; the real-robot experiment (§5.6) does.
        mu: the filter time constant mu [s] (P27: a time constant, not a bandwidth);
            0.01 as in §5.6.
        sign: -1 for a controller (u_r = -rho sigma/||sigma||, (5.44)); +1 for the
            unknown-input observers of Ch. 7-8 (v_r = +rho sigma/||sigma||, (7.4)).
    """

    law: str = "unit_vector"
    eps_bl: float = 1e-3
    filtered: bool = False
    mu: float = 0.01
    sign: float = -1.0

    def validate(self, where: str = "SwitchingConfig") -> None:
        if self.law not in SWITCHING_LAWS:
            raise ConfigError(f"{where}.law={self.law!r}; allowed: {SWITCHING_LAWS}")
        if float(self.sign) not in SWITCHING_SIGNS:
            raise ConfigError(f"{where}.sign={self.sign!r}; allowed: -1 (a controller, (5.44)) or +1 (an observer's "
                              "injection, (7.4))")
        check_positive(where, "eps_bl", self.eps_bl)
        check_positive(where, "mu", self.mu)
