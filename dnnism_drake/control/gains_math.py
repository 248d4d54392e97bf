"""Discontinuous gain and the two-phase supervisor, pure numpy (never imports pydrake).

Gain. Phase 1 (Thm 5.1) uses the constant-coefficient gain ``rho = rho1 + rho2 ||u_n||``.
Phase 2 (Thm 5.2) adapts the coefficients by (5.60), projected on ``(0, rho_bar_i]``::

    rho1_hat' = proj( (||C2|| gamma_hi + a1) ||sigma|| )              (5.60a)
    rho2_hat' = proj( (||C2|| gamma_hi ||u_n|| + a2) ||sigma|| )      (5.60b)

The rates are never negative, so the projection is a clamp at the cap and the gains are
non-decreasing (spec §2.10). In discrete time (forward Euler, period Ts) the clamp is
``rho_i <- min(rho_bar_i, rho_i + Ts rate_i)``.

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
    """One forward-Euler step of (5.60) with the projection cap: returns (rho1, rho2)."""
    r1, r2 = gain_rates(sigma_norm, un_norm, c2_norm=c2_norm, gamma_hi=gamma_hi, a1=a1, a2=a2)
    return min(rho1_bar, rho1 + period * r1), min(rho2_bar, rho2 + period * r2)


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



@dataclasses.dataclass
class GainConfig:
    """The discontinuous gain rho = rho1 + rho2 ||u_n|| and its adaptation (5.60).

    Attributes:
        rho1, rho2: the phase-1 coefficients (Thm 5.1), also rho_hat_i(t1) in phase 2.
            Defaults 0.11 and 0.01: the Duffing values of §5.5.1 (§5.5.2 uses 0.5, 1.5).
        adaptive: adapt the coefficients by (5.60) in phase 2 (Thm 5.2, scheme S3); False
            keeps them constant after t1.
        a1, a2: the positive constants of (5.60) [NOT REPORTED]; 0.1 (spec §2.10).
        gamma_hi: the upper eigenvalue bound of B (Ass. 5.2) in (5.60) [NOT REPORTED]; 1 for
            the Duffing (B = 1); about 5 for the Panda with reflected inertia (spec §3.3).
        rho1_bar, rho2_bar: the projection caps of (5.60); 0 means ``rho_bar_factor`` times
            the phase-1 value [NOT REPORTED; most likely the Prop. 5.5 values].
        rho_bar_factor: the cap as a multiple of rho_i(t1) when rho_i_bar = 0; 20 (spec §2.10).
    """

    rho1: float = 0.11
    rho2: float = 0.01
    adaptive: bool = True
    a1: float = 0.1
    a2: float = 0.1
    gamma_hi: float = 1.0
    rho1_bar: float = 0.0
    rho2_bar: float = 0.0
    rho_bar_factor: float = 20.0

    def validate(self, where: str = "GainConfig") -> None:
        check_positive(where, "rho1", self.rho1)
        check_positive(where, "rho2", self.rho2, allow_zero=True)
        check_positive(where, "a1", self.a1)
        check_positive(where, "a2", self.a2)
        check_positive(where, "gamma_hi", self.gamma_hi)
        check_positive(where, "rho1_bar", self.rho1_bar, allow_zero=True)
        check_positive(where, "rho2_bar", self.rho2_bar, allow_zero=True)
        check_positive(where, "rho_bar_factor", self.rho_bar_factor)
        r1, r2 = self.caps()
        if r1 < self.rho1 or r2 < self.rho2:
            raise ConfigError(f"{where}: the caps (rho1_bar, rho2_bar) = ({r1!r}, {r2!r}) must be >= the "
                              f"phase-1 gains (rho1, rho2) = ({self.rho1!r}, {self.rho2!r})")

    def caps(self) -> tuple[float, float]:
        """(rho1_bar, rho2_bar) with the factor rule applied."""
        r1 = self.rho1_bar if self.rho1_bar > 0 else self.rho_bar_factor * self.rho1
        r2 = self.rho2_bar if self.rho2_bar > 0 else self.rho_bar_factor * self.rho2
        return float(r1), float(r2)


@dataclasses.dataclass
class SupervisorConfig:
    """The phase supervisor (t1 detection, Prop. 5.4, Sec. 5.3.2, spec §2.10 / P4).

    Attributes:
        enabled: False keeps phase 1 (weight adaptation, constant gain) for the whole run.
        varsigma: the practical-sliding threshold ||sigma|| < varsigma; 1e-3 in every
            Ch. 5 experiment.
        t_arm: no switch before t0 + t_arm [s] [NOT REPORTED; spec §2.10: 0.5 s for the
            Panda, 1.0 s for the Duffing]. It prevents the switch at t0, where sigma = 0 (P4).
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
