"""[EXTENSION] Right-arm model and RULA-inspired cost of the ergonomic handover-point
optimizer (spec-ch9 §5.10; pure numpy, no pydrake import).

Not in the dissertation: Assumption 9.2 fixes the handover point p_h* beforehand ("hand
guiding", p_h* = [0.47, 0.18, 0.47] m in §9.3). The optimizer of
:mod:`~dnnism_drake.hri.ergonomics` replaces that choice by a one-shot optimisation over the
posture of a simulated operator's right arm; this module holds its mathematics.

Frames
    * Robot base frame ``b`` (``panda_link0`` = world): the frame of p_h*.
    * Human frame ``h``: origin at the right shoulder joint, ``x_h`` = the person's facing
      direction, ``y_h`` = the person's left, ``z_h`` = up (the convention of
      :mod:`~dnnism_drake.hri.human_math`). It is ``R_bh = Rz(yaw)``: with the default
      ``yaw = pi`` the person stands in +x of the robot and faces it (``x_h = -x_b``,
      ``y_h = -y_b``), as the visual skeleton of spec-ch9 §3.2 (shoulder at
      ``p_h* + [0.40, 0, 0.30]`` m).

Joints ``theta = [sh_flex, sh_abd, sh_rot, el_flex, wr_flex, wr_dev]`` (rad), all zero with
the arm hanging along ``-z_h`` and the hand continuing the forearm:

    R_u = Ry(-sh_flex) Rx(-sh_abd) Rz(sh_rot)     upper arm (shoulder, 3 DoF)
    R_f = R_u Ry(-el_flex)                        forearm (elbow)
    R_p = R_f Ry(-wr_flex) Rx(wr_dev)             hand (wrist, 2 DoF)
    p_hand = p_sh + R_bh ( l_u R_u (-e_z) + l_f R_f (-e_z) + l_p R_p (-e_z) )

i.e. spec §5.10's ``p_sh + R_sh (l_u (-e_z) + R_y(el_flex) l_f (-e_z)) + palm offset`` with the
flexions written as *positive rotations about the person's right-pointing lateral axis*
``-y``: ``Ry(-a)`` (a literal ``Ry(+a)`` about ``+y_h`` would bend the arm backwards).

* ``sh_flex`` > 0 raises the arm forward (< 0: extension, behind the body);
* ``sh_abd`` > 0 raises it sideways, away from the body (to the person's right);
* ``sh_rot`` > 0 is internal rotation (about the upper arm's long axis: with the elbow bent the
  forearm swings towards the body);
* ``el_flex`` > 0 bends the forearm forward/up (0 = straight arm);
* ``wr_flex``, ``wr_dev``: [ASSUMPTION] the forearm is held supinated (palm up, as when
  offering an object), so wrist flexion turns the palm about the elbow-parallel axis in the
  elbow's flexion sense and ulnar deviation (``wr_dev`` > 0) moves the hand towards the body's
  midline. Pronation/supination itself is not modelled (the position does not depend on it).

Segment lengths from the stature ``H`` (Drillis & Contini fractions, spec §5.10): upper arm
``0.186 H``, forearm ``0.146 H``, wrist-to-palm ``0.05 H``. The hand point is the palm centre.

Cost (spec §5.10, a smooth surrogate of the RULA bands: upper arm 20/45/90° flexion, lower
arm 60-100°, wrist ±15°)::

    J(theta) = sum_i ((theta_i - theta_neutral_i) / s_i)^2,
    theta_neutral = [0, 0, 0, 80°, 0, 0],  s = [45°, 30°, 45°, 20°, 15°, 15°]

Constraints (spec §5.10): ``p = p_hand(theta)``; the joint ranges (a box); robot
reachability ``||p - c|| <= r`` (``c = [0, 0, 0.333]`` m the Panda's shoulder, ``r = 0.75`` m <
the 0.855 m reach); ``p_z >= 0.15`` m; clearance ``>= 0.25`` m from the torso, modelled as a
vertical segment (an axis, no radius) hanging from the shoulder's height down to the hip
(length ``0.288 H`` = shoulder height 0.818 H minus hip height 0.530 H), by default directly
below the right shoulder joint (``torso_offset``, in the human frame, moves it, e.g. to the
body's midline ``[0, 0.1295 H]``).

Every function here works on floats and, where the optimizer needs it, on numpy object
arrays of pydrake ``AutoDiffXd`` or ``symbolic.Expression`` scalars (only ``np.cos``,
``np.sin``, arithmetic and comparisons with floats are used).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError

#: Joint names, in the order of ``theta``.
JOINT_NAMES = ("sh_flex", "sh_abd", "sh_rot", "el_flex", "wr_flex", "wr_dev")
#: Neutral (cost-free) posture [deg] (spec §5.10; elbow 80°, the middle of RULA's 60-100°).
THETA_NEUTRAL_DEG = (0.0, 0.0, 0.0, 80.0, 0.0, 0.0)
#: Cost scales [deg] (spec §5.10; from the RULA bands).
THETA_SCALE_DEG = (45.0, 30.0, 45.0, 20.0, 15.0, 15.0)
#: Joint ranges [deg]: typical active ranges of motion of an adult (AAOS tables: shoulder
#: flexion 180 / extension 50, abduction 180 / adduction 30, internal 70 / external 90 rotation,
#: elbow 0-145, wrist flexion 80 / extension 70, ulnar 30 / radial 20), the shoulder tops cut
#: to 170° to keep away from the Euler singularity at 180°.
THETA_LOWER_DEG = (-50.0, -30.0, -90.0, 0.0, -70.0, -20.0)
THETA_UPPER_DEG = (170.0, 170.0, 70.0, 145.0, 80.0, 30.0)
#: Segment lengths as fractions of the stature: upper arm, forearm, wrist-to-palm (spec §5.10).
SEGMENT_FRACTIONS = (0.186, 0.146, 0.05)
#: Torso length (shoulder to hip) as a fraction of the stature (0.818 H - 0.530 H).
TORSO_LENGTH_FRACTION = 0.288


def rot_x(a):
    """Rotation about x by ``a`` (float or AutoDiffXd / Expression scalar)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    """Rotation about y by ``a``."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    """Rotation about z by ``a``."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_DOWN = np.array([0.0, 0.0, -1.0])


@dataclasses.dataclass(frozen=True)
class HumanArmModel:
    """The operator's right arm and torso, in the robot base frame.

    Attributes:
        shoulder: right shoulder joint position ``p_sh`` in the base frame [m] (3,).
        yaw: facing direction: ``R_bh = Rz(yaw)`` [rad] (pi = facing -x_b, the robot).
        lengths: ``(l_u, l_f, l_p)``: upper arm, forearm, wrist-to-palm [m].
        torso_offset: ``(forward, left)`` of the torso axis from the shoulder, human frame [m].
        torso_length: length of the torso segment below the shoulder height [m].
    """

    shoulder: tuple
    yaw: float
    lengths: tuple
    torso_offset: tuple = (0.0, 0.0)
    torso_length: float = TORSO_LENGTH_FRACTION * 1.75

    @classmethod
    def from_stature(cls, shoulder, stature: float, yaw: float = math.pi,
                     fractions=SEGMENT_FRACTIONS, torso_offset=(0.0, 0.0),
                     torso_length_fraction: float = TORSO_LENGTH_FRACTION) -> "HumanArmModel":
        """The arm of a person of stature ``stature`` [m] (segment lengths = fractions x H)."""
        H = float(stature)
        if not (math.isfinite(H) and 0.5 <= H <= 2.5):
            raise ConfigError(f"HumanArmModel: stature={stature!r} m must be in [0.5, 2.5]")
        f = np.asarray(fractions, dtype=float).reshape(-1)
        if f.size != 3 or not np.all(np.isfinite(f) & (f > 0.0)):
            raise ConfigError(f"HumanArmModel: fractions={list(np.atleast_1d(fractions))!r} must be 3 numbers > 0")
        sh = np.asarray(shoulder, dtype=float).reshape(-1)
        if sh.size != 3 or not np.all(np.isfinite(sh)):
            raise ConfigError(f"HumanArmModel: shoulder={list(np.atleast_1d(shoulder))!r} must be 3 finite numbers")
        return cls(shoulder=tuple(sh.tolist()), yaw=float(yaw), lengths=tuple((f * H).tolist()),
                   torso_offset=tuple(float(v) for v in torso_offset),
                   torso_length=float(torso_length_fraction) * H)

    @property
    def R_bh(self) -> np.ndarray:
        """Rotation of the human frame in the base frame, ``Rz(yaw)``."""
        return rot_z(self.yaw)

    @property
    def reach(self) -> float:
        """Longest shoulder-to-palm distance, ``l_u + l_f + l_p`` [m]."""
        return float(sum(self.lengths))

    def torso_segment(self) -> tuple[np.ndarray, np.ndarray]:
        """``(top, bottom)`` end points of the torso segment in the base frame [m]."""
        off = self.R_bh @ np.array([self.torso_offset[0], self.torso_offset[1], 0.0])
        top = np.asarray(self.shoulder, dtype=float) + off
        bottom = top - np.array([0.0, 0.0, self.torso_length])
        return top, bottom


def arm_points(theta, arm: HumanArmModel) -> dict:
    """Forward kinematics of the right arm (module docstring), in the base frame.

    Args:
        theta: the 6 joint angles [rad] (floats, or an object array of AutoDiffXd/Expression).
        arm: the arm model.

    Returns:
        ``{"shoulder", "elbow", "wrist", "palm"}``: positions (3,) [m]; ``"R_palm"``: the
        hand frame's rotation in the base frame (its ``-z`` axis points from wrist to palm).
    """
    th = theta
    R_u = rot_y(-th[0]) @ rot_x(-th[1]) @ rot_z(th[2])
    R_f = R_u @ rot_y(-th[3])
    R_p = R_f @ rot_y(-th[4]) @ rot_x(th[5])
    l_u, l_f, l_p = arm.lengths
    R_bh = arm.R_bh
    sh = np.asarray(arm.shoulder, dtype=float)
    elbow = sh + R_bh @ (l_u * (R_u @ _DOWN))
    wrist = elbow + R_bh @ (l_f * (R_f @ _DOWN))
    palm = wrist + R_bh @ (l_p * (R_p @ _DOWN))
    return {"shoulder": sh, "elbow": elbow, "wrist": wrist, "palm": palm, "R_palm": R_bh @ R_p}


def hand_position(theta, arm: HumanArmModel):
    """The palm position ``p_hand(theta)`` in the base frame [m] (the constraint p = p_hand)."""
    return arm_points(theta, arm)["palm"]


def hand_position_jacobian_fd(theta, arm: HumanArmModel, h: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian d p_hand / d theta (3 x 6) of :func:`hand_position`
    (a float-only oracle for tests and diagnostics)."""
    th = np.asarray(theta, dtype=float)
    J = np.zeros((3, th.size))
    for i in range(th.size):
        e = np.zeros_like(th)
        e[i] = h
        J[:, i] = (hand_position(th + e, arm) - hand_position(th - e, arm)) / (2.0 * h)
    return J


def cost_weights(scale) -> np.ndarray:
    """The diagonal weights ``1 / s_i^2`` of the cost J (s in rad)."""
    s = np.asarray(scale, dtype=float)
    return 1.0 / (s * s)


def ergonomic_cost(theta, neutral, scale):
    """The RULA-inspired cost ``J(theta) = sum_i ((theta_i - n_i) / s_i)^2`` (spec §5.10).

    Args:
        theta: joint angles [rad] (floats, or Variables/Expressions: then a quadratic
            Expression that a MathematicalProgram adds as a QuadraticCost).
        neutral: the cost-free posture ``n`` [rad].
        scale: the scales ``s`` [rad] (J = 1 when one joint is one scale away).
    """
    d = np.asarray(theta) - np.asarray(neutral, dtype=float)
    return np.sum(cost_weights(scale) * d * d)


def reach_margin(p, center, radius: float):
    """Robot reachability ``r^2 - ||p - c||^2`` (>= 0 inside the sphere) [m^2]."""
    d = np.asarray(p) - np.asarray(center, dtype=float)
    return float(radius) ** 2 - np.sum(d * d)


def torso_distance_sq(p, arm: HumanArmModel):
    """Squared distance [m^2] from ``p`` to the torso segment (module docstring).

    The squared distance to a convex set is continuously differentiable, so the torso
    clearance ``torso_distance_sq(p) >= clearance^2`` is a smooth NLP constraint. Works on
    AutoDiffXd (the branch is chosen by the value).
    """
    top, bottom = arm.torso_segment()
    dx = p[0] - top[0]
    dy = p[1] - top[1]
    if p[2] > top[2]:
        dz = p[2] - top[2]
    elif p[2] < bottom[2]:
        dz = p[2] - bottom[2]
    else:
        dz = 0.0 * p[2]
    return dx * dx + dy * dy + dz * dz


@dataclasses.dataclass(frozen=True)
class HandoverConstraints:
    """The constraint set of the handover point (spec §5.10), base frame.

    Attributes:
        lower, upper: joint ranges [rad] (6,).
        reach_center: the robot reachability sphere's centre [m].
        reach_radius: its radius [m].
        min_height: lower bound of ``p_z`` [m].
        torso_clearance: minimum distance from the torso segment [m].
    """

    lower: tuple
    upper: tuple
    reach_center: tuple = (0.0, 0.0, 0.333)
    reach_radius: float = 0.75
    min_height: float = 0.15
    torso_clearance: float = 0.25


def constraint_violations(theta, p, arm: HumanArmModel, cons: HandoverConstraints) -> dict:
    """How far ``(theta, p)`` is outside each constraint (0 = satisfied), floats only.

    Returns:
        ``{"hand": ||p - p_hand(theta)|| [m], "joint_range": max excess [rad],
        "reach": ||p - c|| - r (or 0) [m], "height": p_min - p_z (or 0) [m],
        "torso": clearance - distance (or 0) [m], "max": the largest of these}``.
    """
    th = np.asarray(theta, dtype=float)
    pp = np.asarray(p, dtype=float)
    out = {
        "hand": float(np.linalg.norm(pp - hand_position(th, arm))),
        "joint_range": float(max(0.0, np.max(np.asarray(cons.lower) - th), np.max(th - np.asarray(cons.upper)))),
        "reach": float(max(0.0, np.linalg.norm(pp - np.asarray(cons.reach_center)) - cons.reach_radius)),
        "height": float(max(0.0, cons.min_height - pp[2])),
        "torso": float(max(0.0, cons.torso_clearance - math.sqrt(torso_distance_sq(pp, arm)))),
    }
    out["max"] = max(out.values())
    return out
