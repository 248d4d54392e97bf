"""Kinematics of the primitive human body of Ch. 9-10 (pure numpy).

The body is a rigid upper body on a floor-level base frame ``B`` plus two 3-DoF arms:

* frame ``B``: on the floor between the feet; ``x`` = facing direction, ``y`` = the person's
  left, ``z`` up. Its world pose is ``(x, y, z, yaw)``: ``X_WB = Trans(x, y, z) Rz(yaw)``.
* per arm (``l``/``r``): the upper-arm frame ``U`` at the shoulder joint, ``R_BU = Ry(-phi)
  Rx(+-alpha)`` (``phi`` = flexion, positive raises the arm forward; ``alpha`` = abduction,
  positive raises it sideways, away from the body; ``+`` for the left arm, ``-`` for the
  right), and the forearm frame ``F`` at the elbow, ``X_UF = Trans(0, 0, -L_upper) Ry(-eps)``
  (``eps`` = elbow flexion, positive bends the forearm forward when the arm hangs). With all
  angles 0 the arms hang straight down (``-z``).
* arm angle vector (6): ``[phi_l, alpha_l, eps_l, phi_r, alpha_r, eps_r]`` in radians.

Segment lengths scale with the body height ``H`` using Drillis & Contini's anthropometric
fractions (shoulder height 0.818 H, biacromial width 0.259 H, hip height 0.530 H, upper arm
0.186 H, forearm 0.146 H, head 0.130 H); radii are chosen to look like a person, not measured.

Primitives (Drake conventions): ``capsule`` and ``cylinder`` have ``dims = (radius, length)``
along their frame's ``z`` axis, centred at the frame origin (a capsule's length excludes the
end caps); ``sphere`` has ``dims = (radius,)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError

#: Frame names, in registration order.
FRAMES = ("body", "upper_arm_l", "forearm_l", "upper_arm_r", "forearm_r")

#: Reference height for the radii (radii scale with height / 1.75 m).
_H_REF = 1.75


@dataclasses.dataclass(frozen=True)
class Primitive:
    """One geometric primitive of the body, fixed to one frame.

    Attributes:
        name: unique name, e.g. ``"head"``.
        shape: ``"capsule"``, ``"cylinder"`` or ``"sphere"``.
        dims: ``(radius, length)`` for capsule/cylinder, ``(radius,)`` for sphere (m).
        frame: the name of the frame it is attached to (one of :data:`FRAMES`).
        X_FG: 4x4 pose of the primitive in its frame.
    """

    name: str
    shape: str
    dims: tuple
    frame: str
    X_FG: np.ndarray = dataclasses.field(compare=False)


def _T(p=(0.0, 0.0, 0.0), R=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclasses.dataclass(frozen=True)
class BodyDimensions:
    """Segment lengths and radii (m) for a body of height ``height``."""

    height: float
    shoulder_z: float
    shoulder_y: float
    hip_z: float
    hip_y: float
    upper_arm: float
    forearm: float
    torso_radius: float
    leg_radius: float
    arm_radius: float
    hand_radius: float
    neck_radius: float
    head_radius: float

    @classmethod
    def from_height(cls, height: float) -> "BodyDimensions":
        H = float(height)
        if not (math.isfinite(H) and 0.5 <= H <= 2.5):
            raise ConfigError(f"BodyDimensions: height={height!r} m must be in [0.5, 2.5]")
        k = H / _H_REF
        return cls(height=H, shoulder_z=0.818 * H, shoulder_y=0.1295 * H, hip_z=0.530 * H,
                   hip_y=0.052 * H, upper_arm=0.186 * H, forearm=0.146 * H,
                   torso_radius=0.155 * k, leg_radius=0.065 * k, arm_radius=0.043 * k,
                   hand_radius=0.05 * k, neck_radius=0.05 * k, head_radius=0.065 * H)


def body_primitives(height: float) -> list[Primitive]:
    """Returns the primitives of a body of the given height (see the module docstring)."""
    d = BodyDimensions.from_height(height)
    prims: list[Primitive] = []
    # Legs: capsules from the floor (end cap touching z = 0) to the hip.
    leg_len = d.hip_z - 2.0 * d.leg_radius
    for side, y in (("l", d.hip_y), ("r", -d.hip_y)):
        prims.append(Primitive(f"leg_{side}", "capsule", (d.leg_radius, leg_len), "body",
                               _T((0.0, y, d.leg_radius + 0.5 * leg_len))))
    # Torso: a cylinder from the hip to just below the shoulder joints.
    torso_top = d.shoulder_z + 0.02 * d.height
    prims.append(Primitive("torso", "cylinder", (d.torso_radius, torso_top - d.hip_z), "body",
                           _T((0.0, 0.0, 0.5 * (d.hip_z + torso_top)))))
    # Neck and head.
    head_c = d.height - d.head_radius
    neck_bot, neck_top = torso_top, head_c - 0.6 * d.head_radius
    prims.append(Primitive("neck", "cylinder", (d.neck_radius, neck_top - neck_bot + 0.02 * d.height), "body",
                           _T((0.0, 0.0, 0.5 * (neck_bot + neck_top)))))
    prims.append(Primitive("head", "sphere", (d.head_radius,), "body", _T((0.0, 0.0, head_c))))
    # Arms: capsules hanging along -z of their frames, and a hand sphere.
    for side in ("l", "r"):
        prims.append(Primitive(f"upper_arm_{side}", "capsule", (d.arm_radius, d.upper_arm), f"upper_arm_{side}",
                               _T((0.0, 0.0, -0.5 * d.upper_arm))))
        prims.append(Primitive(f"forearm_{side}", "capsule", (0.9 * d.arm_radius, d.forearm), f"forearm_{side}",
                               _T((0.0, 0.0, -0.5 * d.forearm))))
        prims.append(Primitive(f"hand_{side}", "sphere", (d.hand_radius,), f"forearm_{side}",
                               _T((0.0, 0.0, -d.forearm - 0.6 * d.hand_radius))))
    return prims


def base_transform(base_pose) -> np.ndarray:
    """``X_WB`` (4x4) from ``(x, y, z, yaw)``."""
    b = np.asarray(base_pose, dtype=float).reshape(-1)
    if b.size != 4:
        raise ConfigError(f"base_transform: base_pose has size {b.size}; expected 4 (x, y, z, yaw)")
    return _T(b[:3], rot_z(b[3]))


def frame_poses(height: float, base_pose, arm_angles) -> dict[str, np.ndarray]:
    """World poses ``X_WF`` (4x4) of every frame in :data:`FRAMES`.

    Args:
        height: body height in m.
        base_pose: ``(x, y, z, yaw)`` of frame ``B`` in world.
        arm_angles: ``[phi_l, alpha_l, eps_l, phi_r, alpha_r, eps_r]`` (rad).
    """
    d = BodyDimensions.from_height(height)
    a = np.asarray(arm_angles, dtype=float).reshape(-1)
    if a.size != 6:
        raise ConfigError(f"frame_poses: arm_angles has size {a.size}; expected 6")
    X_WB = base_transform(base_pose)
    out = {"body": X_WB}
    for i, (side, sgn) in enumerate((("l", 1.0), ("r", -1.0))):
        phi, alpha, eps = a[3 * i: 3 * i + 3]
        X_BU = _T((0.0, sgn * d.shoulder_y, d.shoulder_z), rot_y(-phi) @ rot_x(sgn * alpha))
        X_UF = _T((0.0, 0.0, -d.upper_arm), rot_y(-eps))
        out[f"upper_arm_{side}"] = X_WB @ X_BU
        out[f"forearm_{side}"] = X_WB @ X_BU @ X_UF
    return out


def primitives_in_world(primitives: list[Primitive], poses: dict[str, np.ndarray]) -> list[tuple[Primitive, np.ndarray]]:
    """Pairs each primitive with its world pose ``X_WG = X_WF X_FG``."""
    return [(p, poses[p.frame] @ p.X_FG) for p in primitives]


def hand_position(height: float, base_pose, arm_angles, side: str = "r") -> np.ndarray:
    """World position of the centre of the ``side`` (``"l"``/``"r"``) hand sphere."""
    if side not in ("l", "r"):
        raise ConfigError(f"hand_position: side={side!r} must be 'l' or 'r'")
    poses = frame_poses(height, base_pose, arm_angles)
    prim = next(p for p in body_primitives(height) if p.name == f"hand_{side}")
    return (poses[prim.frame] @ prim.X_FG)[:3, 3]


def signed_distance(points, shape: str, dims, X_WG) -> np.ndarray:
    """Signed distance from ``(N, 3)`` world points to one primitive (negative inside)."""
    P = np.atleast_2d(np.asarray(points, dtype=float))
    T = np.asarray(X_WG, dtype=float)
    local = (P - T[:3, 3]) @ T[:3, :3]  # R^T (p - o), row-wise
    if shape not in ("sphere", "capsule", "cylinder"):
        raise ConfigError(f"signed_distance: shape={shape!r} must be 'sphere', 'capsule' or 'cylinder'")
    r = float(dims[0])
    if shape == "sphere":
        return np.linalg.norm(local, axis=1) - r
    half = 0.5 * float(dims[1])
    if shape == "capsule":
        z = np.clip(local[:, 2], -half, half)
        seg = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
        return np.linalg.norm(local - seg, axis=1) - r
    # cylinder
    dr = np.hypot(local[:, 0], local[:, 1]) - r
    dz = np.abs(local[:, 2]) - half
    outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
    inside = np.minimum(np.maximum(dr, dz), 0.0)
    return outside + inside


def distance_to_body(points, world_primitives) -> np.ndarray:
    """Minimum signed distance from ``(N, 3)`` world points to a posed body (from
    :func:`primitives_in_world`); the analytic ground truth for the distance of (10.2)."""
    P = np.atleast_2d(np.asarray(points, dtype=float))
    if not world_primitives:
        return np.full(P.shape[0], np.inf)
    return np.min(np.stack([signed_distance(P, p.shape, p.dims, X) for p, X in world_primitives]), axis=0)
