"""Inverse-dynamics residual of Sec. 8.2, pure numpy (no pydrake).

The Ch. 8 fault-diagnosis loop (Fig. 8.2) runs the Panda under inverse-dynamics control with
the CORRECTED measurements q_c, q̇_c (8.20)

    τ̃ = M(q_c) y + n(q_c, q̇_c) + δ_τ,        n(q, q̇) = C(q, q̇) q̇ + F_v q̇ + F_s sign(q̇) + g(q)  (8.3)

with the auxiliary input (spec §5.2 (4); regulation of Sec. 8.4 is q̇* = q̈* = 0)

    y = a_des + K_d (v_des − q̇_c) + K_p (q_des − q_c).                               (PD)

With the exact model (Ass. 8.1) and q_c = q, the plant's acceleration is (8.10)/(8.12)-(8.13)

    q̈ = M⁻¹(q)(τ̃ − n(q, q̇)) = y + δ_y,       δ_y = M⁻¹(q) δ_τ,

so the acceleration-level signal the SOSM UIO bank observes is the triple (q_c, q̇_c, y): each
scalar observer i sees the double integrator q̈_c,i = y_i + δ_y,i (8.21) and its injection
converges to δ_y,i. When the torque is produced by another controller, y is recovered from the
commanded torque with the same model:

    y = M(q_c)⁻¹ (τ − n(q_c, q̇_c))                       (the inverse of (8.9)/(8.20))

(:func:`acceleration_from_torque`). When q_c ≠ q, what the bank estimates is
q̈_c − y = (G − I) y + ν + δ_y + d²(δ_q − δ̂_q)/dt² with G = M⁻¹(q) M(q_c),
ν = M⁻¹(q)(n(q_c, q̇_c) − n(q, q̇)) (8.12).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive_array


def pd_acceleration(q, v, q_des, v_des, a_des, kp, kd) -> np.ndarray:
    """y = a_des + K_d (v_des − v) + K_p (q_des − q), K_p, K_d diagonal (given as vectors).

    The auxiliary input of the inverse-dynamics law (8.9)/(8.20) (spec §5.2 (4)); with
    v_des = a_des = 0 it is the regulation PD of Sec. 8.4, y = K_p (q* − q_c) − K_d q̇_c.
    """
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    return (np.asarray(a_des, dtype=float) + np.asarray(kd, dtype=float) * (np.asarray(v_des, dtype=float) - v)
            + np.asarray(kp, dtype=float) * (np.asarray(q_des, dtype=float) - q))


def acceleration_from_torque(M, n, tau) -> np.ndarray:
    """y = M⁻¹ (τ − n): the acceleration command that produces τ = M y + n (8.9), solved with a
    Cholesky factorisation (M is symmetric positive definite)."""
    M = np.asarray(M, dtype=float)
    rhs = np.asarray(tau, dtype=float) - np.asarray(n, dtype=float)
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError as err:
        raise ConfigError(f"acceleration_from_torque: the mass matrix is not positive definite ({err})") from None
    return np.linalg.solve(L.T, np.linalg.solve(L, rhs))


@dataclasses.dataclass
class InverseDynamicsPdConfig:
    """The inverse-dynamics PD controller of Sec. 8.4 / spec §5.2 (4).

    Lists of length 1 apply to every joint; otherwise one entry per joint.

    Attributes:
        kp: K_p (diagonal) [1/s²]; 31 (Sec. 8.4, "31 I_7"). [UNSURE: the OCR "31I;" could be
            3 I_7; with 31, ζ = 2/(2√31) ≈ 0.18] (spec §3.2).
        kd: K_d (diagonal) [1/s]; 2 (Sec. 8.4).
        q_des: the constant set point q* used when the ``q_des`` input port is not connected;
            empty = zeros. [UNSURE: q* is not given] the Panda experiment sets it (spec §3.2:
            q_ready + [0.3, 0.2, −0.3, 0.3, 0.2, −0.2, 0.3]).
        include_gravity: False (default): n = C q̇ (+ damping) without g(q). The dissertation
            simulates the Panda with gravity disabled (App. C.3), and a station with gravity on
            compensates it inside the robot (``PandaConfig.gravity_compensation``), so the
            controller must not add it again. True: n includes g(q) of the model.
    """

    kp: list[float] = dataclasses.field(default_factory=lambda: [31.0])
    kd: list[float] = dataclasses.field(default_factory=lambda: [2.0])
    q_des: list[float] = dataclasses.field(default_factory=list)
    include_gravity: bool = False

    def resolve(self, n: int, where: str = "InverseDynamicsPdConfig") -> dict:
        """Validates and returns kp, kd, q_des as arrays of size n."""
        out = {}
        for name in ("kp", "kd"):
            a = check_positive_array(where, name, getattr(self, name), allow_zero=True)
            if a.ndim != 1 or a.size not in (1, n) or not np.all(np.isfinite(a)):
                raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be 1 or n = {n} finite numbers >= 0")
            out[name] = np.full(n, a[0]) if a.size == 1 else a
        q_des = np.asarray(self.q_des, dtype=float).reshape(-1)
        if q_des.size == 0:
            q_des = np.zeros(n)
        if q_des.size != n or not np.all(np.isfinite(q_des)):
            raise ConfigError(f"{where}.q_des={self.q_des!r} must be empty or n = {n} finite angles")
        out["q_des"] = q_des
        if not isinstance(self.include_gravity, bool):
            raise ConfigError(f"{where}.include_gravity={self.include_gravity!r} must be a bool")
        return out

    def validate(self, n: int = 7, where: str = "InverseDynamicsPdConfig") -> None:
        self.resolve(n, where)
