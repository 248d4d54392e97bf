"""The numerics of the Chapter 9 ergonomic handover (pure numpy; never imports pydrake).

Everything here is a small function or dataclass called by the LeafSystems of
:mod:`dnnism_drake.hri.handover` (and testable without a simulator):

* rotations: :func:`skew`, :func:`vee`, :func:`axis_angle` (Algorithm 4, Siciliano et al.),
  :func:`rodrigues` (4.1), the IMU orientation (9.10) :func:`imu_rotation` and its inverse
  :func:`imu_angles_from_rotation`;
* the pose error (9.11)-(9.12) :func:`pose_error` and the joint references: the literal
  Jacobian-transpose step (9.13) :func:`jacobian_transpose_reference` and the integrated
  (CLIK) reading :func:`clik_step` (spec-ch9 §2.7);
* the simulated operator: :class:`HandoverObject` (one object, YAML-editable),
  :func:`chapter9_objects` (the 4 objects of spec §3.2), :class:`ImuProfileConfig`
  (quintic transitions, sway, noise, heading drift) and the presentation logic
  :func:`human_step` / :func:`imu_angles_at`;
* the task logic of §9.2.1: :class:`HandoverSupervisorConfig` and :func:`supervisor_step`.

Conventions (spec-ch9 §2.1, §2.6, P1, P2, P9):

* ``J = [J_p; J_o]`` (linear rows first, (4.8)); Drake's spatial Jacobian is ``[w; v]``:
  :func:`geometric_from_spatial` swaps the blocks.
* Both error parts are desired − current: ``e_pos = p_h* − p_e`` and
  ``e_or = alpha R_e omega`` with ``(alpha, omega)`` the axis-angle of ``R_e^T R_h``. The OCR
  of (9.11)-(9.13) reads current − desired with ``+ kappa J^T e``, which diverges; one sign
  was lost [UNSURE, spec §2.6]. With these signs a small step of (9.13) reduces ``||e||``.
* (9.10): ``R_h = R_h(t0) Rx(a_x) Ry(a_y) Rz(a_z)`` with the IMU output ordered
  ``[a_x, a_y, a_z] = [psi, theta, phi]`` as OCR'd [UNSURE, P9]; the simulated IMU and the
  reconstruction use the same convention (round trip tested).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.plants.panda.kinematics import rot_x, rot_y, rot_z  # noqa: F401  (re-exported: (9.10))

__all__ = [
    "HandoverObject", "HandoverSupervisorConfig", "HumanState", "ImuProfileConfig", "PresentationConfig",
    "REACH", "PLACE", "axis_angle", "chapter9_objects", "check_objects", "clik_step", "geometric_from_spatial",
    "human_step", "imu_angles_at", "imu_angles_from_rotation", "imu_rotation", "initial_human_state",
    "jacobian_transpose_reference", "orientation_error", "pose_error", "quintic", "rodrigues", "rot_x", "rot_y",
    "rot_z", "skew", "supervisor_initial_state", "supervisor_step", "vee",
]

#: Supervisor phases (§9.2.1): hand reaching (9.13), and placing at q_place.
REACH, PLACE = 0, 1


# ----------------------------------------------------------------------------- rotations
def skew(v) -> np.ndarray:
    """S(v) with S(v) w = v x w (Definition 4.1)."""
    v = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def vee(S) -> np.ndarray:
    """The inverse of :func:`skew` (of the skew part of S)."""
    S = np.asarray(S, dtype=float)
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) * 0.5


def axis_angle(R, *, identity_tol: float = 1e-9, pi_tol: float = 1e-6) -> tuple[float, np.ndarray]:
    """Algorithm 4 (rotation matrix -> axis-angle, Siciliano et al. [81]).

    Returns ``(alpha, omega)`` with ``alpha`` in [0, pi] and ``omega`` a unit axis, so that
    ``R = rodrigues(alpha, omega)``. Branches (spec-ch9 §2.6):

    * R = I: ``alpha = 0`` and ``omega = 0`` (undefined axis, so ``alpha omega = 0``);
    * ``pi - alpha < pi_tol`` (tr R = -1): the axis from the column of ``R + I`` with the
      largest diagonal entry (the largest denominator of Algorithm 4), with the sign of
      vee(R) (which is ``sin(alpha) omega``; arbitrary at exactly pi, P10);
    * otherwise ``S(omega) = (R - R^T)/(2 sin alpha)``.

    The angle is ``atan2(||vee(R)||, (tr R - 1)/2)``, which equals Algorithm 4's
    ``arccos((tr R - 1)/2)`` but stays accurate near 0 and pi (the arccos loses half the
    digits there: at R = R^T R for a random R it returns ~1e-8 with a zero axis).
    """
    R = np.asarray(R, dtype=float)
    c = float(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
    v = vee(R)                                   # sin(alpha) omega
    sn = float(np.linalg.norm(v))
    # atan2 instead of the arccos of Algorithm 4: the same angle, well conditioned near 0 and pi.
    alpha = math.atan2(sn, c)
    if alpha < identity_tol or sn == 0.0 and c > 0.0:
        return (alpha, v / sn) if sn > 0.0 else (0.0, np.zeros(3))
    if math.pi - alpha < pi_tol:
        k = int(np.argmax(np.diag(R)))
        col = R[:, k].copy()
        col[k] += 1.0
        w = col / np.linalg.norm(col)
        if float(w @ v) < 0.0:                   # the sign that a rotation just short of pi has
            w = -w
        return alpha, w
    return alpha, v / sn


def rodrigues(alpha: float, omega) -> np.ndarray:
    """(4.1): ``R = omega omega^T (1 - cos alpha) + I cos alpha + S(omega) sin alpha``
    (the ``I cos alpha`` term is lost in the OCR)."""
    w = np.asarray(omega, dtype=float).reshape(3)
    n = np.linalg.norm(w)
    if n == 0.0 or alpha == 0.0:
        return np.eye(3)
    w = w / n
    return np.outer(w, w) * (1.0 - math.cos(alpha)) + np.eye(3) * math.cos(alpha) + skew(w) * math.sin(alpha)


def imu_rotation(R0, angles) -> np.ndarray:
    """(9.10): ``R_h^b(t) = R_h^b(t0) Rx(a_x) Ry(a_y) Rz(a_z)`` (intrinsic x-y-z, post-multiplied),
    ``angles = [a_x, a_y, a_z] = [psi, theta, phi]`` in rad [UNSURE axis assignment, P9]."""
    a = np.asarray(angles, dtype=float).reshape(3)
    return np.asarray(R0, dtype=float) @ rot_x(a[0]) @ rot_y(a[1]) @ rot_z(a[2])


def imu_angles_from_rotation(R_rel) -> np.ndarray:
    """The ``[a_x, a_y, a_z]`` with ``Rx(a_x) Ry(a_y) Rz(a_z) = R_rel`` (``|a_y| < pi/2``);
    the inverse of :func:`imu_rotation` with ``R0 = I``."""
    R = np.asarray(R_rel, dtype=float)
    ay = math.asin(float(np.clip(R[0, 2], -1.0, 1.0)))
    ax = math.atan2(-R[1, 2], R[2, 2])
    az = math.atan2(-R[0, 1], R[0, 0])
    return np.array([ax, ay, az])


def geometric_from_spatial(J_spatial) -> np.ndarray:
    """Drake's ``[J_w; J_v]`` (angular rows first) -> the dissertation's ``J = [J_p; J_o]`` (P2)."""
    J = np.asarray(J_spatial, dtype=float)
    return np.vstack([J[3:6], J[0:3]])


# ----------------------------------------------------------------------------- pose error, references
def orientation_error(R_e, R_h) -> np.ndarray:
    """(9.12) (desired - current, [UNSURE sign, spec §2.6]): ``e_or = alpha R_e omega`` with
    ``(alpha, omega)`` the axis-angle (Algorithm 4) of ``R_h^e = R_e^T R_h``, so that rotating
    the end effector by ``e_or`` (base-frame axes) aligns ``O_e`` with ``O_h``."""
    R_e = np.asarray(R_e, dtype=float)
    alpha, omega = axis_angle(R_e.T @ np.asarray(R_h, dtype=float))
    return alpha * (R_e @ omega)


def pose_error(p_star, p_e, R_e, R_h) -> np.ndarray:
    """``e = [e_pos; e_or]`` (6, m and rad): (9.11) ``e_pos = p_h* - p_e`` and (9.12)."""
    e = np.empty(6)
    e[:3] = np.asarray(p_star, dtype=float).reshape(3) - np.asarray(p_e, dtype=float).reshape(3)
    e[3:] = orientation_error(R_e, R_h)
    return e


def jacobian_transpose_reference(q, J, e, kappa: float) -> np.ndarray:
    """(9.13), the literal ("measured") reference: ``q* = q + kappa J(q)^T e`` at the measured q."""
    return np.asarray(q, dtype=float) + float(kappa) * (np.asarray(J, dtype=float).T @ np.asarray(e, dtype=float))


def clik_step(r, J_r, e_r, kappa_int: float, q_min, q_max) -> np.ndarray:
    """The integrated reading of (9.13) [ASSUMPTION, spec §2.7]: one CLIK step of the reference
    state, ``r+ = clip(r + kappa_int J(r)^T e(r, t), q_min, q_max)``, with the pose error of the
    kinematics of r (not of the measured q). Converges if ``kappa_int lambda_max(J J^T) < 2``."""
    step = np.asarray(r, dtype=float) + float(kappa_int) * (np.asarray(J_r, dtype=float).T @ np.asarray(e_r, float))
    return np.clip(step, q_min, q_max)


# ----------------------------------------------------------------------------- objects
SHAPES = ("cylinder", "box")


@dataclasses.dataclass
class HandoverObject:
    """One object the operator hands over (spec-ch9 §3.2; the dissertation says only "four
    different objects ... from few grams up to 1.5 kilograms" [NOT REPORTED]).

    Attributes:
        name: a label for plots and logs.
        mass: [kg], > 0 and <= 3 (the Panda's rated payload).
        com_offset: the object's centre of mass along the TCP z axis [m], >= 0 (how far it
            sticks out of the gripper).
        shape: ``"cylinder"`` (size = [radius, height]) or ``"box"`` (size = [x, y, z]); its
            solid inertia about the centre of mass is added to the payload at the grasp.
        size: see ``shape`` [m].
        imu_target_deg: the hand orientation [a_x, a_y, a_z] (deg, (9.10)) while this object is
            presented, relative to the calibration; each within +-45 deg (P10: the axis-angle
            of Algorithm 4 is ambiguous near 180 deg).
    """

    name: str = "object"
    mass: float = 0.1
    com_offset: float = 0.05
    shape: str = "box"
    size: list[float] = dataclasses.field(default_factory=lambda: [0.05, 0.05, 0.1])
    imu_target_deg: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])

    def validate(self, where: str = "HandoverObject") -> None:
        m = self.mass
        if not (isinstance(m, (int, float)) and math.isfinite(m) and 0.0 < m <= 3.0):
            raise ConfigError(f"{where}.mass={m!r} kg must be in (0, 3] (the Panda's rated payload is 3 kg)")
        check_positive(where, "com_offset", self.com_offset, allow_zero=True)
        if self.shape not in SHAPES:
            raise ConfigError(f"{where}.shape={self.shape!r}; allowed: {SHAPES}")
        want = 2 if self.shape == "cylinder" else 3
        size = as_vector(where, "size", self.size)
        if size.size != want or np.any(size <= 0.0):
            raise ConfigError(f"{where}.size={list(self.size)!r} must be {want} positive lengths for a {self.shape} "
                              f"({'[radius, height]' if want == 2 else '[x, y, z]'}, m)")
        a = as_vector(where, "imu_target_deg", self.imu_target_deg)
        if a.size != 3 or np.any(np.abs(a) > 45.0):
            raise ConfigError(f"{where}.imu_target_deg={list(self.imu_target_deg)!r} must be 3 angles within "
                              "+-45 deg of the calibration (P10)")

    def unit_inertia_about_com(self) -> np.ndarray:
        """The 3x3 inertia per unit mass about the centre of mass (solid cylinder along z or box)."""
        if self.shape == "cylinder":
            r, h = self.size
            ixx = (3.0 * r * r + h * h) / 12.0
            return np.diag([ixx, ixx, 0.5 * r * r])
        x, y, z = self.size
        return np.diag([(y * y + z * z) / 12.0, (x * x + z * z) / 12.0, (x * x + y * y) / 12.0])


def chapter9_objects() -> list[HandoverObject]:
    """The four objects of spec-ch9 §3.2 [ASSUMPTION: the dissertation gives no list]: a marker
    (0.02 kg), a box (0.40 kg), a bottle (0.90 kg) and a tool (1.50 kg, the stated maximum), with
    the IMU targets (0,0,0), (15,-10,20), (-20,10,-25), (10,20,30) deg."""
    return [
        HandoverObject("marker", 0.02, 0.03, "cylinder", [0.01, 0.12], [0.0, 0.0, 0.0]),
        HandoverObject("box", 0.40, 0.05, "box", [0.06, 0.06, 0.10], [15.0, -10.0, 20.0]),
        HandoverObject("bottle", 0.90, 0.08, "cylinder", [0.035, 0.20], [-20.0, 10.0, -25.0]),
        HandoverObject("tool", 1.50, 0.10, "box", [0.05, 0.05, 0.20], [10.0, 20.0, 30.0]),
    ]


def check_objects(objects, where: str = "objects", *, allow_empty: bool = False) -> list[HandoverObject]:
    """Validates a list of :class:`HandoverObject` (one ConfigError naming the entry); an empty
    list only with ``allow_empty`` (an operator who presents nothing: the hand is tracked)."""
    objects = list(objects)
    if not objects and not allow_empty:
        raise ConfigError(f"{where} is empty: at least one object must be handed over")
    for i, obj in enumerate(objects):
        if not isinstance(obj, HandoverObject):
            raise ConfigError(f"{where}[{i}] is a {type(obj).__name__}; expected a HandoverObject")
        obj.validate(f"{where}[{i}]")
    return objects


# ----------------------------------------------------------------------------- the simulated operator
def quintic(s: float) -> float:
    """The quintic blend ``10 s^3 - 15 s^4 + 6 s^5`` on s clipped to [0, 1] (zero velocity and
    acceleration at both ends)."""
    s = min(max(float(s), 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclasses.dataclass
class ImuProfileConfig:
    """The operator's hand-orientation profile around the object targets (spec-ch9 §3.2)
    [ASSUMPTION: the dissertation shows no IMU time series].

    Attributes:
        transition_time: the quintic transition from one object's target to the next [s],
            starting at the release of the previous object; 3.
        sway_amplitude_deg, sway_frequency, sway_weights: natural sway
            ``A sin(2 pi f t) w`` added to [a_x, a_y, a_z]; 2 deg, 0.3 Hz, [1, 0.5, -0.7].
        noise_std_deg: white measurement noise per axis [deg], redrawn every sample; off
            ([0, 0, 0]) by default; [0.5, 0.5, 1] in the robustness run (typical MEMS-IMU
            orientation noise, not from the dissertation).
        heading_drift_deg_per_s: a constant drift of a_z [deg/s] (the unobservable yaw of a
            MEMS IMU); 0 by default; 0.05 (3 deg/min) in the robustness run.
        seed: the noise seed (the draw of sample k depends only on (seed, k)).
    """

    transition_time: float = 3.0
    sway_amplitude_deg: float = 2.0
    sway_frequency: float = 0.3
    sway_weights: list[float] = dataclasses.field(default_factory=lambda: [1.0, 0.5, -0.7])
    noise_std_deg: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    heading_drift_deg_per_s: float = 0.0
    seed: int = 0

    def validate(self, where: str = "ImuProfileConfig") -> None:
        check_positive(where, "transition_time", self.transition_time)
        check_positive(where, "sway_amplitude_deg", self.sway_amplitude_deg, allow_zero=True)
        check_positive(where, "sway_frequency", self.sway_frequency, allow_zero=True)
        as_vector(where, "sway_weights", self.sway_weights, size=3)
        n = as_vector(where, "noise_std_deg", self.noise_std_deg, size=3)
        if np.any(n < 0.0):
            raise ConfigError(f"{where}.noise_std_deg={list(self.noise_std_deg)!r} must be >= 0")
        if not math.isfinite(self.heading_drift_deg_per_s):
            raise ConfigError(f"{where}.heading_drift_deg_per_s={self.heading_drift_deg_per_s!r} must be finite")
        if int(self.seed) != self.seed:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer")


@dataclasses.dataclass
class PresentationConfig:
    """When the operator presents the objects (spec-ch9 §3.2) [ASSUMPTION].

    Attributes:
        first_available: the first object is available from this time [s]; 2.
        delay_after_release: object i+1 becomes available this long after the release of
            object i [s]; 3 (the hand's transition to the next orientation takes as long).
    """

    first_available: float = 2.0
    delay_after_release: float = 3.0

    def validate(self, where: str = "PresentationConfig") -> None:
        check_positive(where, "first_available", self.first_available, allow_zero=True)
        check_positive(where, "delay_after_release", self.delay_after_release, allow_zero=True)


class HumanState:
    """Layout of the operator's discrete state (a flat vector of :data:`SIZE`): the index of the
    current object (``n`` when all are handed over), the time it becomes available, whether
    the robot holds it, the previous grasp flag, the start of the current orientation
    transition, its start and end targets (rad) and the current noise draw (rad)."""

    INDEX, T_AVAIL, HELD, PREV_DG, T_TRANS = 0, 1, 2, 3, 4
    FROM = slice(5, 8)
    TO = slice(8, 11)
    NOISE = slice(11, 14)
    SIZE = 14


def _target(objects, i) -> np.ndarray:
    if not objects:
        return np.zeros(3)
    return np.deg2rad(np.asarray(objects[min(i, len(objects) - 1)].imu_target_deg, dtype=float))


def initial_human_state(objects, presentation: PresentationConfig) -> np.ndarray:
    """The state at t0: object 0 available at ``first_available``, the hand already at its
    target (its transition "started" one transition time before t0)."""
    s = np.zeros(HumanState.SIZE)
    s[HumanState.T_AVAIL] = presentation.first_available if len(objects) else np.inf
    s[HumanState.T_TRANS] = -np.inf
    s[HumanState.FROM] = s[HumanState.TO] = _target(objects, 0)
    return s


def object_available(state, t: float, num_objects: int) -> bool:
    """An object is available from its presentation time until the robot holds it."""
    return bool(state[HumanState.INDEX] < num_objects and t >= state[HumanState.T_AVAIL] - 1e-12
                and state[HumanState.HELD] < 0.5)


def human_step(state, t: float, delta_g: float, objects, presentation: PresentationConfig,
               profile: ImuProfileConfig, sample: int) -> np.ndarray:
    """One sample of the operator (returns the new state): a grasp (delta_g 0 -> 1) takes the
    object; a release (1 -> 0) ends it, moves to the next object (available
    ``delay_after_release`` later) and starts the hand's transition to its target."""
    s = np.array(state, dtype=float)
    n = len(objects)
    dg = 1.0 if delta_g > 0.5 else 0.0
    prev = s[HumanState.PREV_DG]
    if dg > prev and s[HumanState.INDEX] < n:                  # grasp completed
        s[HumanState.HELD] = 1.0
    elif dg < prev and s[HumanState.HELD] > 0.5:               # release completed
        s[HumanState.HELD] = 0.0
        s[HumanState.INDEX] += 1
        i = int(s[HumanState.INDEX])
        s[HumanState.T_AVAIL] = t + presentation.delay_after_release if i < n else np.inf
        s[HumanState.FROM] = _current_target(s, t, profile)
        s[HumanState.TO] = _target(objects, i)
        s[HumanState.T_TRANS] = t
    s[HumanState.PREV_DG] = dg
    std = np.deg2rad(np.asarray(profile.noise_std_deg, dtype=float))
    if np.any(std > 0.0):
        rng = np.random.default_rng([int(profile.seed), int(sample)])
        s[HumanState.NOISE] = std * rng.standard_normal(3)
    return s


def _current_target(s, t, profile) -> np.ndarray:
    a0, a1 = s[HumanState.FROM], s[HumanState.TO]
    tt = s[HumanState.T_TRANS]
    b = 1.0 if not math.isfinite(tt) else quintic((t - tt) / profile.transition_time)
    return a0 + (a1 - a0) * b


def imu_angles_at(state, t: float, profile: ImuProfileConfig) -> np.ndarray:
    """The IMU output ``[a_x, a_y, a_z]`` (rad) at t: the quintic blend between the targets,
    plus the sway, the heading drift of a_z and the held noise draw."""
    s = np.asarray(state, dtype=float)
    a = _current_target(s, t, profile)
    a = a + math.radians(profile.sway_amplitude_deg) * math.sin(2.0 * math.pi * profile.sway_frequency * t) * \
        np.asarray(profile.sway_weights, dtype=float)
    a[2] += math.radians(profile.heading_drift_deg_per_s) * t
    return a + s[HumanState.NOISE]


# ----------------------------------------------------------------------------- the task logic
@dataclasses.dataclass
class HandoverSupervisorConfig:
    """The two-phase task logic of §9.2.1 [ASSUMPTION: the dissertation gives no values].

    Attributes:
        eps_e: grasp when ``||e|| < eps_e`` (the 6-D mixed-unit pose error of the measured pose,
            P11) while an object is available; 0.03.
        eps_p: release when ``||q - q_place|| < eps_p`` [rad]; 0.05.
        close_time: the gripper's closing time [s]; the payload is attached at its end and the
            robot keeps reaching meanwhile; 0.5.
        open_time: the gripper's opening time [s]; the payload is detached at its end; 0.5.
    """

    eps_e: float = 0.03
    eps_p: float = 0.05
    close_time: float = 0.5
    open_time: float = 0.5

    def validate(self, where: str = "HandoverSupervisorConfig") -> None:
        check_positive(where, "eps_e", self.eps_e)
        check_positive(where, "eps_p", self.eps_p)
        check_positive(where, "close_time", self.close_time, allow_zero=True)
        check_positive(where, "open_time", self.open_time, allow_zero=True)


#: Layout of the supervisor state: [phase, delta_g, t_close_start, t_open_start, n_done].
PHASE, DELTA_G, T_CLOSE, T_OPEN, N_DONE = 0, 1, 2, 3, 4


def supervisor_initial_state() -> np.ndarray:
    """REACH, nothing held, no gripper motion, nothing handed over."""
    return np.array([REACH, 0.0, np.nan, np.nan, 0.0])


def supervisor_step(state, t: float, e_norm: float, place_distance: float, available: bool,
                    config: HandoverSupervisorConfig) -> np.ndarray:
    """One sample of the §9.2.1 state machine (returns the new state).

    REACH: with an object available and ``||e|| < eps_e``, start closing; after
    ``close_time`` the object is held (``delta_g = 1``) and the phase is PLACE. PLACE: once
    ``||q - q_place|| < eps_p``, start opening; after ``open_time`` the object is released
    (``delta_g = 0``), one more handover is done and the phase is REACH again.
    """
    s = np.array(state, dtype=float)
    tol = 1e-9
    if s[PHASE] == REACH:
        if math.isnan(s[T_CLOSE]):
            if available and e_norm < config.eps_e:
                s[T_CLOSE] = t
        if not math.isnan(s[T_CLOSE]) and t - s[T_CLOSE] >= config.close_time - tol:
            s[DELTA_G], s[PHASE], s[T_CLOSE] = 1.0, PLACE, np.nan
    else:
        if math.isnan(s[T_OPEN]) and place_distance < config.eps_p:
            s[T_OPEN] = t
        if not math.isnan(s[T_OPEN]) and t - s[T_OPEN] >= config.open_time - tol:
            s[DELTA_G], s[PHASE], s[T_OPEN] = 0.0, REACH, np.nan
            s[N_DONE] += 1.0
    return s
