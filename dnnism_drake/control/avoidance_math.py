"""The artificial-potential-field avoidance law of Ch. 10, eqs. (10.10)-(10.14) (pure numpy).

Given the closest robot-obstacle pair ``(p_r, p_o)`` of (10.3) at a vision frame t_k, with
``Λ = ||p_r - p_o||`` (10.9), the point ``p_r`` fixed to link ``l`` (coordinates ``p_r^L``
in that link's frame) and the measured joints ``q(t_k)``:

* (10.10) the FIRAS potential ``V_o = ½ η (1/Λ - 1/λ0)²`` for ``Λ ≤ λ0``, else 0
  (:func:`repulsive_potential`);
* (10.11) the repulsive velocity of ``p_r``, ``v = -∇_{p_r} V_o = η (1/Λ - 1/λ0) (1/Λ²)
  (p_r - p_o)/Λ`` for ``Λ ≤ λ0``, else 0 (:func:`repulsive_velocity`; pointing away from the
  obstacle; η in m³/s so that v is in m/s);
* (10.12)-(10.13) the point Jacobian ``J_k(q, p_r) = [J^(1) … J^(k) 0 … 0]`` (6 x 7, rows
  [linear; angular] as in (4.6)-(4.8)), ``J^(i) = [z_i x (p_r - p_i); z_i]`` from the
  modified-DH frames ``T_i`` of :mod:`dnnism_drake.plants.panda.kinematics`
  (:func:`point_jacobian`);
* (10.14) the joint reference ``q_av = q + γ J_k^† [v; 0_3]`` (:func:`avoidance_reference`),
  with the step cap ``||q_av - q||_∞ ≤ Δq_max`` and the joint-limit clamp;
* the reference switching of spec-ch10 §2.6: ``q* = q_av`` while the flag ``δ = 1`` (``Λ <
  λ0``), ``q* = q_d`` when ``δ = 0`` (:func:`avoidance_step`).

The robot is the Franka Panda at the world origin (``panda_link0``); the links are indexed by
:data:`LINK_NAMES` (0 = ``panda_link0`` ... 7 = ``panda_link7``, 8 = ``panda_link8`` (the
flange), 9 = ``panda_hand``, 10 = ``panda_ee`` (the TCP)). Link ``i ≤ 7`` is moved by joints
1..i; link 0 by none (its Jacobian is zero: a closest point on the base gives no motion,
spec-ch10 §6 item 7); the flange, hand and TCP by all 7.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda.parameters import NUM_JOINTS, Q_MAX, Q_MIN, Q_READY

__all__ = ["LINK_NAMES", "MAPPINGS", "PotentialFieldConfig", "avoidance_flag", "avoidance_reference",
           "avoidance_step", "cap_step", "joints_moving_link", "link_index_of", "link_transform",
           "point_jacobian", "point_position", "repulsive_potential", "repulsive_velocity"]

#: Link index -> Drake body/frame name of the project's Panda model (the ``link_index`` input
#: of :class:`~dnnism_drake.control.avoidance.PotentialFieldReference`).
LINK_NAMES = ("panda_link0", "panda_link1", "panda_link2", "panda_link3", "panda_link4", "panda_link5",
              "panda_link6", "panda_link7", "panda_link8", "panda_hand", "panda_ee")

#: Joint-space mappings of (10.14): "pinv" (SVD pseudoinverse, Def. 4.2), "dls" (damped least
#: squares) and "transpose" (the Jacobian transpose of the author's (9.13)).
MAPPINGS = ("pinv", "dls", "transpose")


def link_index_of(name: str) -> int:
    """The index in :data:`LINK_NAMES` of a link/frame name (ConfigError if unknown)."""
    if name not in LINK_NAMES:
        raise ConfigError(f"link name {name!r} is not a Panda link; allowed: {LINK_NAMES}")
    return LINK_NAMES.index(name)


def _check_link(link_index) -> int:
    try:
        li = int(link_index)
    except (TypeError, ValueError):
        raise ConfigError(f"link_index={link_index!r} must be an integer in [0, {len(LINK_NAMES) - 1}]") from None
    if li != link_index or not 0 <= li < len(LINK_NAMES):
        raise ConfigError(f"link_index={link_index!r} must be an integer in [0, {len(LINK_NAMES) - 1}] "
                          f"({', '.join(f'{i}={n}' for i, n in enumerate(LINK_NAMES))})")
    return li


def joints_moving_link(link_index: int) -> int:
    """k of (10.12): the number of joints moving link ``link_index`` (link i ≤ 7: i; the
    flange, hand and TCP: 7; link 0: 0)."""
    return min(_check_link(link_index), NUM_JOINTS)


def link_transform(q, link_index: int, frames=None) -> np.ndarray:
    """4x4 pose in panda_link0 of link ``link_index`` at ``q`` (modified DH, eq. (4.3)).

    Args:
        q: joint positions (7).
        link_index: index in :data:`LINK_NAMES`.
        frames: optional precomputed ``kinematics.forward_kinematics(q)``.
    """
    li = _check_link(link_index)
    if li == 0:
        return np.eye(4)
    frames = K.forward_kinematics(q) if frames is None else frames
    if li <= 8:
        return frames[li - 1]
    if li == 9:   # panda_hand: the flange rotated EE_YAW about z (no offset)
        T = np.eye(4)
        T[:3, :3] = K.rot_z(K.EE_YAW)
        return frames[7] @ T
    return frames[7] @ K.ee_transform_in_flange()


def point_position(q, link_index: int, p_local, frames=None) -> np.ndarray:
    """World (panda_link0) position of a point fixed in link ``link_index``."""
    T = link_transform(q, link_index, frames)
    return T[:3, :3] @ as_vector("point_position", "p_local", p_local, size=3) + T[:3, 3]


def point_jacobian(q, link_index: int, p_local) -> np.ndarray:
    """(10.12)-(10.13): the 6 x 7 geometric Jacobian of a point fixed in a link.

    ``J_k = [J^(1), …, J^(k), 0_6, …, 0_6]`` with ``J^(i) = [z_i x (p_r - p_i); z_i]`` for the
    revolute joints ``i ≤ k = joints_moving_link(link_index)``, where ``z_i`` and ``p_i`` are
    the third column and the translation of the modified-DH frame ``T_i(q)`` (on joint i's
    axis) and ``p_r = T_l(q) p_local``. Rows are [linear; angular] (4.6)-(4.8), so
    ``[ṗ_r; ω_l] = J_k q̇``.

    Args:
        q: joint positions (7).
        link_index: the link carrying the point (index in :data:`LINK_NAMES`).
        p_local: the point in that link's frame [m] (3).
    """
    frames = K.forward_kinematics(q)
    k = joints_moving_link(link_index)
    p_r = point_position(q, link_index, p_local, frames)
    J = np.zeros((6, NUM_JOINTS))
    for i in range(k):
        z, p = frames[i][:3, 2], frames[i][:3, 3]
        J[:3, i] = np.cross(z, p_r - p)
        J[3:, i] = z
    return J


def repulsive_potential(Lambda, eta: float, lambda0: float, *, lambda_min: float = 1e-3) -> float:
    """(10.10): ``V_o = ½ η (1/Λ - 1/λ0)²`` if ``Λ ≤ λ0``, else 0 (Λ guarded ≥ ``lambda_min``).

    Args:
        Lambda: the distance Λ [m] (``inf`` = no obstacle).
        eta: the gain η [m³/s].
        lambda0: the influence distance λ0 [m].
        lambda_min: the singularity guard of spec-ch10 §6 item 8 [m].
    """
    lam = float(Lambda)
    if not lam <= lambda0:   # also catches inf and nan
        return 0.0
    lam = max(lam, lambda_min)
    return 0.5 * eta * (1.0 / lam - 1.0 / lambda0) ** 2


def repulsive_velocity(p_r, p_o, eta: float, lambda0: float, *, Lambda=None, lambda_min: float = 1e-3,
                       v_max: float = math.inf) -> np.ndarray:
    """(10.11): the repulsive velocity of ``p_r`` (3, base frame, m/s).

    ``v = η (1/Λ - 1/λ0) (1/Λ²) ∂Λ/∂p_r`` with ``∂Λ/∂p_r = (p_r - p_o)/||p_r - p_o||`` (the
    unit vector from the obstacle to the robot point: v points away from the obstacle) if
    ``Λ ≤ λ0``, else 0. This is ``-∇_{p_r} V_o`` of (10.10).

    Args:
        p_r, p_o: the robot and obstacle points (3 each, same frame).
        eta, lambda0: η [m³/s] and λ0 [m].
        Lambda: Λ [m] for the magnitude (default ``||p_r - p_o||``; the perceived Λ of the
            distance block when given, so that v and the flag use the same number).
        lambda_min: the guard ``Λ ≥ lambda_min`` of the magnitude (spec-ch10 §6 item 8).
        v_max: cap of ``|v|`` [m/s] (``inf`` = none); the direction is kept.

    Notes:
        With ``p_r = p_o`` the direction is undefined and v = 0 (the perceived Λ is at least
        the self-filter radius r_f, so this does not happen with the camera in the loop).
    """
    d = np.asarray(p_r, dtype=float).reshape(3) - np.asarray(p_o, dtype=float).reshape(3)
    dist = float(np.linalg.norm(d))
    lam = dist if Lambda is None else float(Lambda)
    if not lam <= lambda0 or dist < 1e-12:
        return np.zeros(3)
    lam = max(lam, lambda_min)
    mag = eta * (1.0 / lam - 1.0 / lambda0) / lam**2
    mag = min(mag, v_max)
    return (mag / dist) * d


def avoidance_flag(Lambda, lambda0: float, *, valid: bool = True, previous: bool = False,
                   hysteresis: float = 0.0) -> bool:
    """The avoidance/state flag δ of Fig. 10.10: ``δ = 1`` exactly while ``Λ < λ0`` (and the
    measurement is valid). With ``hysteresis = h > 0`` (off by default, spec-ch10 §6 item 9)
    a set flag stays set until ``Λ ≥ λ0 + h``."""
    lam = float(Lambda)
    if not valid or math.isnan(lam):
        return False
    if previous and hysteresis > 0.0:
        return lam < lambda0 + hysteresis
    return lam < lambda0


def cap_step(dq, dq_max: float) -> np.ndarray:
    """The step cap of (10.14): ``dq`` scaled by ``dq_max / ||dq||_∞`` when ``||dq||_∞ >
    dq_max`` (the whole vector is scaled, so the joint-space direction is kept; no per-joint
    clipping)."""
    dq = np.asarray(dq, dtype=float)
    m = float(np.max(np.abs(dq))) if dq.size else 0.0
    if m > dq_max:
        return dq * (dq_max / m)
    return dq.copy()


def avoidance_reference(q, v, J, gamma: float, *, mapping: str = "pinv", rcond: float = 1e-3,
                        damping: float = 1e-2, position_rows_only: bool = False, dq_max: float = math.inf,
                        q_min=None, q_max=None) -> np.ndarray:
    """(10.14): ``q_av = q + γ J_k^† [v; 0_3]``, capped and clamped.

    Args:
        q: the measured joints at the frame (7).
        v: the repulsive velocity (10.11) (3).
        J: the point Jacobian (10.12) (6 x 7, [linear; angular]).
        gamma: γ [s].
        mapping: ``"pinv"``: SVD pseudoinverse ``numpy.linalg.pinv(J, rcond)`` (Def. 4.2; J_k is
            rank-deficient for k < 6, so the right-pseudoinverse formula does not apply);
            ``"dls"``: ``J^T (J J^T + λ² I)^{-1}`` with λ = ``damping``; ``"transpose"``: J^T
            (as in (9.13); then γ J^T v is not a velocity-consistent step).
        rcond: relative singular-value cut-off of ``"pinv"``.
        damping: λ of ``"dls"`` [m].
        position_rows_only: map ``v`` through the 3 position rows only (``J_p^† v``) instead of
            ``[v; 0_3]`` through all six (which also asks for zero angular velocity of the link).
        dq_max: the cap of :func:`cap_step` on ``q_av - q`` (infinity norm, scaled) [rad].
        q_min, q_max: joint limits; ``q_av`` is clamped to them after the cap (None = none).
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    v = np.asarray(v, dtype=float).reshape(3)
    J = np.asarray(J, dtype=float)
    if position_rows_only:
        A, w = J[:3], v
    else:
        A, w = J, np.r_[v, 0.0, 0.0, 0.0]
    if mapping == "pinv":
        qdot = np.linalg.pinv(A, rcond=rcond) @ w
    elif mapping == "dls":
        qdot = A.T @ np.linalg.solve(A @ A.T + damping**2 * np.eye(A.shape[0]), w)
    elif mapping == "transpose":
        qdot = A.T @ w
    else:
        raise ConfigError(f"avoidance_reference: mapping={mapping!r}; allowed: {MAPPINGS}")
    q_av = q + cap_step(gamma * qdot, dq_max)
    if q_min is not None or q_max is not None:
        lo = -np.inf if q_min is None else np.asarray(q_min, dtype=float)
        hi = np.inf if q_max is None else np.asarray(q_max, dtype=float)
        q_av = np.clip(q_av, lo, hi)
    return q_av


@dataclasses.dataclass
class PotentialFieldConfig:
    """Parameters of the potential-field avoidance reference (10.10)-(10.14), spec-ch10 §2.5-2.6.

    The block is the Panda's (its Jacobian is the modified-DH Panda of Table C.2), so the
    defaults are the §10.4 experiment on the Panda.

    Attributes:
        eta: η of (10.10)-(10.11) [m³/s]; 0.025 (§10.4).
        lambda0: λ0, the influence distance [m]; 0.3 (§10.4).
        gamma: γ of (10.14) [s], "a small design constant". [NOT GIVEN] 0.5 s: with the
            proposed ISM gains K_p/K_d = 2.5 it gave robust escape in the spec's prototype
            (min Λ 0.19-0.24 m at 0.2-0.5 m/s, spec-ch10 §3.3).
        dq_max: the cap ``||q_av - q||_∞ ≤ Δq_max`` [rad], applied by scaling the whole step.
            [NOT GIVEN] 1.0 rad: v diverges as Λ → 0 (167 m/s at 5 cm); 0.2 rad failed at
            0.3 m/s obstacles in the prototype, 1.0 rad held 0.22 m at 0.5 m/s (§3.3).
        mapping: ``"pinv"`` (default; [UNSURE] the OCR's "I}" read as the pseudoinverse of
            Def. 4.2 because the text speaks of the joint velocities inducing v on p_r),
            ``"dls"`` or ``"transpose"`` (the author's (9.13) style).
        rcond: relative singular-value cut-off of the SVD pseudoinverse. [NOT GIVEN] 1e-3
            (spec §2.6): J_k is rank-deficient for k < 6.
        damping: λ of the damped least squares [m]. [NOT GIVEN] 1e-2 (spec §2.6).
        position_rows_only: map v with the position rows only (J_p^† v). Default False: (10.14)
            writes ``[v; 0_3]`` (fidelity), which also asks for zero link angular velocity.
        v_max: cap of ``|v|`` [m/s]. [NOT GIVEN] inf (off): the Δq_max cap already bounds the
            step, and the dissertation has none.
        lambda_min: the guard ``Λ ≥ lambda_min`` in (10.10)-(10.11) [m]. [NOT GIVEN] 1e-3
            (spec §6 item 8: ∂Λ/∂p_r is undefined at Λ = 0).
        hysteresis: the flag stays 1 until ``Λ ≥ λ0 + hysteresis`` [m]. Default 0 (off,
            fidelity: the flag is 1 exactly while Λ < λ0; spec §6 item 9).
        q_d: the configuration to reach and hold [rad]; the Franka ready pose
            ``[0, -π/4, 0, -3π/4, 0, π/2, π/4]`` ([UNSURE] OCR, spec §6 item 11).
        q_min, q_max: the clamp of q* [rad]; Table C.1. Empty = no clamp.
    """

    eta: float = 0.025
    lambda0: float = 0.3
    gamma: float = 0.5
    dq_max: float = 1.0
    mapping: str = "pinv"
    rcond: float = 1e-3
    damping: float = 1e-2
    position_rows_only: bool = False
    v_max: float = math.inf
    lambda_min: float = 1e-3
    hysteresis: float = 0.0
    q_d: list[float] = dataclasses.field(default_factory=lambda: Q_READY.tolist())
    q_min: list[float] = dataclasses.field(default_factory=lambda: Q_MIN.tolist())
    q_max: list[float] = dataclasses.field(default_factory=lambda: Q_MAX.tolist())

    def validate(self, where: str = "PotentialFieldConfig") -> None:
        check_positive(where, "eta", self.eta)
        check_positive(where, "lambda0", self.lambda0)
        check_positive(where, "gamma", self.gamma)
        check_positive(where, "rcond", self.rcond)
        check_positive(where, "damping", self.damping)
        check_positive(where, "lambda_min", self.lambda_min)
        check_positive(where, "hysteresis", self.hysteresis, allow_zero=True)
        for name in ("dq_max", "v_max"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0.0 and not math.isnan(v)):
                raise ConfigError(f"{where}.{name}={v!r} must be > 0 (inf = no cap)")
        if self.lambda_min >= self.lambda0:
            raise ConfigError(f"{where}.lambda_min={self.lambda_min!r} must be < lambda0={self.lambda0!r}")
        if self.mapping not in MAPPINGS:
            raise ConfigError(f"{where}.mapping={self.mapping!r}; allowed: {MAPPINGS}")
        q_d = as_vector(where, "q_d", self.q_d, size=NUM_JOINTS)
        for name in ("q_min", "q_max"):
            if getattr(self, name):
                as_vector(where, name, getattr(self, name), size=NUM_JOINTS)
        lo, hi = self.limits()
        if np.any(lo >= hi):
            raise ConfigError(f"{where}: q_min={self.q_min!r} must be < q_max={self.q_max!r} entry by entry")
        if np.any(q_d < lo) or np.any(q_d > hi):
            raise ConfigError(f"{where}.q_d={self.q_d!r} is outside [q_min, q_max]")

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q_min, q_max)`` as arrays (±inf where not set)."""
        lo = np.asarray(self.q_min, dtype=float) if self.q_min else np.full(NUM_JOINTS, -np.inf)
        hi = np.asarray(self.q_max, dtype=float) if self.q_max else np.full(NUM_JOINTS, np.inf)
        return lo, hi


def avoidance_step(config: PotentialFieldConfig, q, *, Lambda, p_r, p_o, link_index, p_r_local, valid=True,
                   previous_flag: bool = False) -> tuple[np.ndarray, bool]:
    """One vision-frame update of the reference (spec-ch10 §2.6 "reference switching").

    ``δ = avoidance_flag(Λ)``; ``q* = q_av`` of (10.14) (v of (10.11) at ``p_r``, J of (10.12)
    at the link point ``p_r_local`` and the measured ``q``) if ``δ = 1``, else ``q* = q_d``.

    Returns:
        ``(q_star (7), flag)``.
    """
    lo, hi = config.limits()
    flag = avoidance_flag(Lambda, config.lambda0, valid=bool(valid), previous=previous_flag,
                          hysteresis=config.hysteresis)
    if not flag:
        return np.asarray(config.q_d, dtype=float).copy(), False
    q = np.asarray(q, dtype=float).reshape(-1)
    v = repulsive_velocity(p_r, p_o, config.eta, config.lambda0, Lambda=Lambda, lambda_min=config.lambda_min,
                           v_max=config.v_max)
    J = point_jacobian(q, link_index, p_r_local)
    q_av = avoidance_reference(q, v, J, config.gamma, mapping=config.mapping, rcond=config.rcond,
                               damping=config.damping, position_rows_only=config.position_rows_only,
                               dq_max=config.dq_max, q_min=lo, q_max=hi)
    return q_av, True
