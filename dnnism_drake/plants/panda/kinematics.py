"""Panda kinematics from the modified-DH table (pure numpy; never imports pydrake).

Implements the Craig-convention link transform eq. (4.5),

    A_i^{i-1} = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i),

the forward kinematics (4.3) of every link frame, the flange (Table C.2, last row) and the
Franka Hand TCP, and the geometric Jacobian (4.6)-(4.10) in the dissertation's ordering
``J = [J_p; J_o]`` (linear rows first; Drake's spatial Jacobian is ``[w; v]``). For the
modified convention the revolute column i is ``[z_i x (p_e - p_i); z_i]`` with z_i, p_i taken
from T_i (which includes A_i), eq. (10.13).
"""

from __future__ import annotations

import math

import numpy as np

from dnnism_drake.plants.panda.parameters import DH_TABLE, EE_OFFSET, EE_YAW, FLANGE_DH, NUM_JOINTS


def rot_x(angle: float) -> np.ndarray:
    """3x3 rotation about x."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """3x3 rotation about y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    """3x3 rotation about z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (extrinsic x, y, z) to R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def matrix_to_rpy(R) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_to_matrix` (pitch in [-pi/2, pi/2]); exact for pure rotations about x."""
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in roll
        return (math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0)
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return (roll, pitch, yaw)


def mdh_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """4x4 modified-DH link transform, eq. (4.5)."""
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -d * sa],
        [st * sa, ct * sa, ca, d * ca],
        [0.0, 0.0, 0.0, 1.0],
    ])


def joint_origin(i: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """URDF origin (xyz, rpy) of joint i = 1..7, or of the flange joint for i = 8.

    xyz = (a_{i-1}, -sin(alpha_{i-1}) d_i, cos(alpha_{i-1}) d_i), rpy = (alpha_{i-1}, 0, 0): the
    origin transform times RotZ(q_i) equals (4.5).
    """
    a, d, alpha = DH_TABLE[i - 1] if i <= NUM_JOINTS else FLANGE_DH
    return (a, -math.sin(alpha) * d, math.cos(alpha) * d), (alpha, 0.0, 0.0)


def _check_q(q) -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != NUM_JOINTS:
        raise ValueError(f"q has size {q.size}; expected {NUM_JOINTS}")
    return q


def ee_transform_in_flange() -> np.ndarray:
    """4x4 pose of the Franka Hand TCP in the flange frame: RotZ(-pi/4) and 0.1034 m along z."""
    T = np.eye(4)
    T[:3, :3] = rot_z(EE_YAW)
    T[2, 3] = EE_OFFSET
    return T


def forward_kinematics(q) -> list[np.ndarray]:
    """Poses in panda_link0 of link frames 1..7 and of the flange (8 matrices, 4x4), eq. (4.3)."""
    q = _check_q(q)
    T = np.eye(4)
    frames = []
    for (a, d, alpha), qi in zip(DH_TABLE, q):
        T = T @ mdh_transform(a, d, alpha, qi)
        frames.append(T)
    frames.append(T @ mdh_transform(*FLANGE_DH, 0.0))
    return frames


def fk_flange(q) -> np.ndarray:
    """4x4 flange pose (panda_link8) in panda_link0."""
    return forward_kinematics(q)[-1]


def fk_ee(q) -> np.ndarray:
    """4x4 Franka Hand TCP pose (panda_ee) in panda_link0."""
    return fk_flange(q) @ ee_transform_in_flange()


def geometric_jacobian(q, *, point_in_flange=(0.0, 0.0, 0.0)) -> np.ndarray:
    """6x7 geometric Jacobian [J_p; J_o] (4.6)-(4.10) of a point fixed to the flange.

    Args:
        q: joint positions (7).
        point_in_flange: the point, in flange coordinates (default: the flange origin; use
            ``(0, 0, EE_OFFSET)`` for the TCP).

    Returns:
        J with ``[p_dot; omega] = J q_dot``, both expressed in panda_link0.
    """
    frames = forward_kinematics(q)
    TF = frames[-1]
    pe = TF[:3, :3] @ np.asarray(point_in_flange, dtype=float) + TF[:3, 3]
    J = np.zeros((6, NUM_JOINTS))
    for i, T in enumerate(frames[:NUM_JOINTS]):
        z, p = T[:3, 2], T[:3, 3]
        J[:3, i] = np.cross(z, pe - p)
        J[3:, i] = z
    return J
