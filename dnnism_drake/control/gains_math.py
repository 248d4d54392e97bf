"""Discontinuous gain laws and the two-phase supervisor, pure numpy (never imports pydrake).

Every gain law of the dissertation is written ONCE here (:class:`GainLaw`) and called by both
the composite controller (:class:`~dnnism_drake.control.dnn_ism_math.DnnIsmCore`) and the
modular block (:class:`~dnnism_drake.control.gains.DiscontinuousGain`). The gain is always
``rho = rho1_hat + rho2_hat ||u_n||`` (Thm 5.1); ``GainConfig.law`` picks how the
coefficients move (forward Euler with period Ts):

* ``"constant"``: never (Thm 5.1, Prop. 5.5);
* ``"adaptive"``: (5.60), projected on ``(0, rho_bar_i]``::

      rho1_hat' = (||C2|| gamma_hi + a1) ||sigma||              (5.60a)
      rho2_hat' = (||C2|| gamma_hi ||u_n|| + a2) ||sigma||      (5.60b)

  The rates are never negative, so the projection is a clamp at the cap and the gains are
  non-decreasing (spec §2.10): ``rho_i <- min(rho_bar_i, rho_i + Ts rate_i)``;
* ``"observer"``: (7.14a) of the DNN-ISM UIO, one coefficient::

      rho1_hat' = (lambda_min(C2) gamma_lo + alpha_rho) ||sigma||,   capped at rho1_bar

* ``"leaky"``: (9.22) of Thm 9.1, from ``rho_hat(t0) = 0`` allowed::

      rho1_hat' = mu ||sigma|| ||C2 B|| sign(||sigma|| - eps_sigma),   clamped to [0, rho1_bar]

  with B = M(q)^-1 in Ch. 9 (``leaky_norm="proof"``, the factor the proof B.11 needs) or
  without the factor (``"plain"``, the OCR of (9.22)); spec-ch9 §2.13, P17.

``GainConfig.adapt_in`` says when the law acts: ``"phase2"`` (after t1, Thm 5.2 / Thm 7.3)
or ``"always"`` (Thm 9.1 has no phases).

Supervisor (Prop. 5.4, strategy of Sec. 5.3.2). The switch from phase 1 (adapt the
weights) to phase 2 (freeze them, adapt the gain) happens at t1, "the first time a practical
sliding mode ||sigma|| < varsigma holds". Taken literally it fires at t0, where sigma = 0
(spec P4), so the rule used here is the spec's §2.10 recommendation: phase 2 starts at the
first sample t with ``t - t0 >= T_arm`` and ``||sigma(s)|| < varsigma`` for every sample s
in ``[t - T_dwell, t]``. ``T_dwell = 0`` is the literal rule (after arming). The switch is
one-way.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive


def gain_value(rho1: float, rho2: float, un_norm: float) -> float:
    """rho = rho1 + rho2 ||u_n|| (Thm 5.1 / Thm 5.2 law)."""
    return rho1 + rho2 * un_norm


def gain_rates(sigma_norm: float, un_norm: float, *, c2_norm: float, gamma_hi: float,
               a1: float, a2: float) -> tuple[float, float]:
    """The rates of (5.60): ((||C2|| gamma_hi + a1)||sigma||, (||C2|| gamma_hi ||u_n|| + a2)||sigma||).

    The bound is the UPPER eigenvalue bound gamma_hi of Ass. 5.2 (spec §2.10 [UNSURE] (i),
    confirmed by review-ch5 from (6.19a)/(7.14a)); the a_i enter as in the spec's
    implementation note (ii) (identical to the proof's ||C2||(gamma_hi + a_i) when C2 = I).
    """
    k = c2_norm * gamma_hi
    return (k + a1) * sigma_norm, (k * un_norm + a2) * sigma_norm


def gain_step(rho1: float, rho2: float, sigma_norm: float, un_norm: float, period: float, *,
              c2_norm: float, gamma_hi: float, a1: float, a2: float,
              rho1_bar: float, rho2_bar: float) -> tuple[float, float]:
    """One forward-Euler step of (5.60) with the projection cap: returns (rho1, rho2).

    The same arithmetic as :meth:`GainLaw.step` (which calls this function)."""
    k = c2_norm * gamma_hi
    return (min(rho1_bar, rho1 + period * (k + a1) * sigma_norm),
            min(rho2_bar, rho2 + period * (k * un_norm + a2) * sigma_norm))


def observer_gain_step(rho1: float, sigma_norm: float, period: float, *, k_rho: float, rho_bar: float) -> float:
    """One forward-Euler step of (7.14a), rho' = k_rho ||sigma|| with k_rho = lambda_min(C2) gamma_lo +
    alpha_rho, clipped at rho_bar (spec-ch7-8 §2.5)."""
    return min(rho_bar, rho1 + period * k_rho * sigma_norm)


def leaky_gain_step(rho1: float, sigma_norm: float, period: float, *, mu: float, eps_sigma: float,
                    c2b_norm: float, rho_bar: float) -> float:
    """One forward-Euler step of (9.22), rho' = mu ||sigma|| ||C2 B|| sign(||sigma|| - eps_sigma),
    clamped to [0, rho_bar] (spec-ch9 §2.13: (9.22) has no lower bound; rho < 0 would flip u_r).

    ``c2b_norm`` is ||C2 M^-1|| ("proof") or 1 ("plain")."""
    s = sigma_norm - eps_sigma
    sgn = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    return min(rho_bar, max(0.0, rho1 + period * mu * sigma_norm * c2b_norm * sgn))


def supervisor_step(phase: float, below: float, below_since: float, t: float, t0: float,
                    sigma_norm: float, *, varsigma: float, t_arm: float, t_dwell: float,
                    enabled: bool = True) -> tuple[float, float, float, bool]:
    """One sample of the phase supervisor.

    Args:
        phase: 1.0 (adapt the weights) or 2.0 (weights frozen, adapt the gain).
        below: 1.0 if the previous samples form an unbroken run with ||sigma|| < varsigma.
        below_since: the time of the first sample of that run.
        t: the current sample time; t0: the time of the first sample.
        sigma_norm: ||sigma(t)||.
        varsigma, t_arm, t_dwell: threshold (Prop. 5.4), arming and dwell times [s].
        enabled: False keeps phase 1 forever (the weights never freeze).
    Returns:
        (phase, below, below_since, switched): ``switched`` is True exactly at t1.
    """
    if phase != 1.0 or not enabled:
        return phase, below, below_since, False
    if sigma_norm < varsigma:
        if below == 0.0:
            below, below_since = 1.0, t
    else:
        below, below_since = 0.0, 0.0
    # 1e-9 s slack: sample times are k*Ts in floating point
    if below == 1.0 and t - t0 >= t_arm - 1e-9 and t - below_since >= t_dwell - 1e-9:
        return 2.0, below, below_since, True
    return phase, below, below_since, False



#: Values of ``GainConfig.law``.
GAIN_LAWS = ("constant", "adaptive", "observer", "leaky")
#: Values of ``GainConfig.adapt_in``.
GAIN_PHASES = ("phase2", "always")
#: Values of ``GainConfig.leaky_norm``.
LEAKY_NORMS = ("proof", "plain")

_UNSET = float("nan")


def _unset(where: str, name: str, value, hint: str, sentinel: str = "nan"):
    missing = (isinstance(value, float) and math.isnan(value)) if sentinel == "nan" else value == 0.0
    if missing:
        raise ConfigError(f"{where}.{name} is not set ({sentinel}): it depends on the plant; {hint}")


@dataclasses.dataclass
class GainConfig:
    """The discontinuous gain rho = rho1 + rho2 ||u_n|| and the law that adapts it.

    Plant-neutral: the coefficients have no default (nan = "not set"); the presets
    (:func:`~dnnism_drake.control.dnn_ism_math.duffing_config`,
    :func:`~dnnism_drake.control.dnn_ism_math.panda_sim_config`) set them.

    Attributes:
        rho1, rho2: the phase-1 coefficients (Thm 5.1), also rho_hat_i(t1) in phase 2, and
            rho_hat(t0) for the leaky law (0 allowed there: Thm 9.1 starts from 0). Not set by
            default (0.11, 0.01 for the Duffing of §5.5.1; 0.5, 1.5 for the Panda of §5.5.2).
        law: ``"constant"``, ``"adaptive"`` (5.60), ``"observer"`` (7.14a) or ``"leaky"``
            (9.22); see the module docstring. Default ``"adaptive"`` (scheme S3, Thm 5.2).
        adapt_in: ``"phase2"`` (the law acts after t1, Thm 5.2 / 7.3) or ``"always"``
            (Thm 9.1, no phases).
        a1, a2: the positive constants of (5.60) [NOT REPORTED]; 0.1 (spec §2.10).
        gamma_hi: the upper eigenvalue bound of B (Ass. 5.2) in (5.60) [NOT REPORTED]; needed by
            ``"adaptive"`` only; 0 = not set (1 for the Duffing, where B = 1; about 5 for the
            Panda with reflected inertia, spec §3.3).
        gamma_lo: the lower eigenvalue bound gamma of B in (7.14a); ``"observer"`` only; 0 = not set.
        alpha_rho: alpha_rho > 0 of (7.14a) [NOT REPORTED]; 0.1 like a1, a2.
        mu: the adaptation rate of (9.22) (0.85 in §9.3); ``"leaky"`` only; 0 = not set.
        eps_sigma: the leak threshold of (9.22) (0.3 in §9.3); ``"leaky"`` only; 0 = not set.
        leaky_norm: ``"proof"`` (the factor ||C2 M^-1|| that B.11 needs, default, spec-ch9 P17)
            or ``"plain"`` (the OCR of (9.22) without it).
        rho1_bar, rho2_bar: the projection caps; 0 means ``rho_bar_factor`` times the
            phase-1 value [NOT REPORTED; most likely the Prop. 5.5 values]. The leaky law
            needs an explicit rho1_bar when rho1 = 0 (0 * factor = 0), else it is unbounded.
        rho_bar_factor: the cap as a multiple of rho_i(t1) when rho_i_bar = 0; 20 (spec §2.10).
    """

    rho1: float = _UNSET
    rho2: float = _UNSET
    law: str = "adaptive"
    adapt_in: str = "phase2"
    a1: float = 0.1
    a2: float = 0.1
    gamma_hi: float = 0.0
    gamma_lo: float = 0.0
    alpha_rho: float = 0.1
    mu: float = 0.0
    eps_sigma: float = 0.0
    leaky_norm: str = "proof"
    rho1_bar: float = 0.0
    rho2_bar: float = 0.0
    rho_bar_factor: float = 20.0

    def validate(self, where: str = "GainConfig") -> None:
        hint = "e.g. duffing_config() uses rho1 = 0.11, rho2 = 0.01; panda_sim_config() 0.5, 1.5"
        _unset(where, "rho1", self.rho1, hint)
        _unset(where, "rho2", self.rho2, hint)
        if self.law not in GAIN_LAWS:
            raise ConfigError(f"{where}.law={self.law!r}; allowed: {GAIN_LAWS}")
        if self.adapt_in not in GAIN_PHASES:
            raise ConfigError(f"{where}.adapt_in={self.adapt_in!r}; allowed: {GAIN_PHASES}")
        check_positive(where, "rho1", self.rho1, allow_zero=self.law == "leaky")
        check_positive(where, "rho2", self.rho2, allow_zero=True)
        check_positive(where, "a1", self.a1)
        check_positive(where, "a2", self.a2)
        check_positive(where, "alpha_rho", self.alpha_rho)
        if self.law == "adaptive":
            _unset(where, "gamma_hi", self.gamma_hi, "law='adaptive' (5.60) needs the upper bound of B's eigenvalues "
                   "(1 for the Duffing, 5 for the Panda with reflected inertia)", "0")
            check_positive(where, "gamma_hi", self.gamma_hi)
        if self.law == "observer":
            _unset(where, "gamma_lo", self.gamma_lo, "law='observer' (7.14a) needs the lower bound of B's eigenvalues", "0")
            check_positive(where, "gamma_lo", self.gamma_lo)
        if self.law == "leaky":
            _unset(where, "mu", self.mu, "law='leaky' (9.22) needs the rate mu (0.85 in §9.3)", "0")
            _unset(where, "eps_sigma", self.eps_sigma, "law='leaky' (9.22) needs eps_sigma (0.3 in §9.3)", "0")
            check_positive(where, "mu", self.mu)
            check_positive(where, "eps_sigma", self.eps_sigma)
            if self.leaky_norm not in LEAKY_NORMS:
                raise ConfigError(f"{where}.leaky_norm={self.leaky_norm!r}; allowed: {LEAKY_NORMS}")
        check_positive(where, "rho1_bar", self.rho1_bar, allow_zero=True)
        check_positive(where, "rho2_bar", self.rho2_bar, allow_zero=True)
        check_positive(where, "rho_bar_factor", self.rho_bar_factor)
        r1, r2 = self.caps()
        if r1 < self.rho1 or r2 < self.rho2:
            raise ConfigError(f"{where}: the caps (rho1_bar, rho2_bar) = ({r1!r}, {r2!r}) must be >= the "
                              f"phase-1 gains (rho1, rho2) = ({self.rho1!r}, {self.rho2!r})")
        if self.law == "leaky" and r1 <= 0.0:
            raise ConfigError(f"{where}: law='leaky' with rho1={self.rho1!r} needs rho1_bar > 0 (the cap of "
                              f"rho_hat); got rho1_bar={self.rho1_bar!r}")

    def caps(self) -> tuple[float, float]:
        """(rho1_bar, rho2_bar) with the factor rule applied."""
        r1 = self.rho1_bar if self.rho1_bar > 0 else self.rho_bar_factor * self.rho1
        r2 = self.rho2_bar if self.rho2_bar > 0 else self.rho_bar_factor * self.rho2
        return float(r1), float(r2)


class GainLaw:
    """The gain of :class:`GainConfig` for a given C2: the ONE implementation of every gain law.

    Args:
        config: the gain configuration (validated here).
        C2: the m x m sliding matrix (||C2|| in (5.60), lambda_min(C2) in (7.14a), C2 B in (9.22)).
        period: Ts [s].
        where: prefix of error messages.

    Attributes:
        law, adapt_in: from the config; ``needs_B``: the law reads B (the leaky "proof" norm).
    """

    def __init__(self, config: GainConfig, C2, period: float, where: str = "GainConfig"):
        config.validate(where)
        self.config = config
        self.C2 = np.asarray(C2, dtype=float)
        self.period = float(period)
        self.law = config.law
        self.adapt_in = config.adapt_in
        self.caps = config.caps()
        self.c2_norm = float(np.linalg.norm(self.C2, 2))
        sym = 0.5 * (self.C2 + self.C2.T)
        self.c2_lambda_min = float(np.min(np.linalg.eigvalsh(sym)))
        self.k_observer = (self.c2_lambda_min * float(config.gamma_lo) + float(config.alpha_rho)
                           if config.law == "observer" else 0.0)
        self.needs_B = config.law == "leaky" and config.leaky_norm == "proof"

    def initial(self) -> tuple[float, float]:
        """(rho1_hat(t0), rho2_hat(t0))."""
        return float(self.config.rho1), float(self.config.rho2)

    def adapts(self, phase: float) -> bool:
        """Whether the law moves the coefficients at a sample in ``phase`` (1.0 or 2.0)."""
        if self.law == "constant":
            return False
        return self.adapt_in == "always" or phase == 2.0

    def value(self, rho_hat, un_norm: float) -> float:
        """rho = rho1_hat + rho2_hat ||u_n||."""
        return gain_value(float(rho_hat[0]), float(rho_hat[1]), un_norm)

    def step(self, rho_hat, sigma_norm: float, un_norm: float, B=None) -> None:
        """Advances ``rho_hat`` (array of 2) in place by one sample of the law.

        Args:
            rho_hat: (rho1_hat, rho2_hat), overwritten.
            sigma_norm, un_norm: ||sigma_k||, ||u_n,k||.
            B: the m x m B(x_k) (known, or estimated), needed by ``"leaky"`` with ``"proof"``.
        """
        g, Ts = self.config, self.period
        r1, r2 = float(rho_hat[0]), float(rho_hat[1])
        if self.law == "adaptive":
            rho_hat[0], rho_hat[1] = gain_step(r1, r2, sigma_norm, un_norm, Ts, c2_norm=self.c2_norm,
                                               gamma_hi=g.gamma_hi, a1=g.a1, a2=g.a2,
                                               rho1_bar=self.caps[0], rho2_bar=self.caps[1])
        elif self.law == "observer":
            rho_hat[0] = observer_gain_step(r1, sigma_norm, Ts, k_rho=self.k_observer, rho_bar=self.caps[0])
        elif self.law == "leaky":
            c2b = float(np.linalg.norm(self.C2 @ B, 2)) if self.needs_B else 1.0
            rho_hat[0] = leaky_gain_step(r1, sigma_norm, Ts, mu=g.mu, eps_sigma=g.eps_sigma, c2b_norm=c2b,
                                         rho_bar=self.caps[0])


@dataclasses.dataclass
class SupervisorConfig:
    """The phase supervisor (t1 detection, Prop. 5.4, Sec. 5.3.2, spec §2.10 / P4).

    Attributes:
        enabled: False keeps phase 1 (weight adaptation, constant gain) for the whole run.
        varsigma: the practical-sliding threshold ||sigma|| < varsigma; 1e-3 in every
            Ch. 5 experiment.
        t_arm: no switch before t0 + t_arm [s] [NOT REPORTED]; 1 s, the spec's §2.10
            recommendation (:func:`~dnnism_drake.control.dnn_ism_math.panda_sim_config` uses
            0.5 s). It prevents the switch at t0, where sigma = 0 (P4).
        t_dwell: ||sigma|| must stay below varsigma for t_dwell seconds [NOT REPORTED; same
            defaults]; 0 is the literal "first time" rule.
    """

    enabled: bool = True
    varsigma: float = 1e-3
    t_arm: float = 1.0
    t_dwell: float = 1.0

    def validate(self, where: str = "SupervisorConfig") -> None:
        check_positive(where, "varsigma", self.varsigma)
        check_positive(where, "t_arm", self.t_arm, allow_zero=True)
        check_positive(where, "t_dwell", self.t_dwell, allow_zero=True)
