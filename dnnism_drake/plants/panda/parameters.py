"""Published numbers of the Franka Emika Panda (FER), as plain Python data (no pydrake).

Everything the project's own Panda model is generated from lives here, each block with its
source. Nothing is copied from a third-party model file: the numbers are the published
tables, re-typed.

Sources:
    [C.1], [C.2]: the dissertation, App. C, Table C.1 (limits) and Table C.2 (modified DH),
        identical to Franka's "Limits for Panda" and DH tables (frankaemika/docs,
        ``control_parameters.rst``), with the OCR truncations fixed (d1 = 0.333, a7 = 0.088).
    [Gaz19]: C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca, "Dynamic
        Identification of the Franka Emika Panda Robot With Retrieval of Feasible Parameters
        Using Penalty-Based Optimization", IEEE RA-L 4(4), 4147-4154, 2019; supplementary
        material Tables VIII (mass, CoM) and IX (inertia), column p-hat.
    [FR3]: Franka's published reflected inertias of the FR3, split as rotor inertia x gear
        ratio 100 (the split is arbitrary; only rotor_inertia * ratio**2 matters).
    [FD]: Franka docs, example robot state: end-effector transform F_T_EE and the Franka Hand
        load (m_ee, F_x_Cee, I_ee).

Conventions:
    Link frame ``panda_link{i}`` is the modified-DH (Craig) frame i: origin on joint axis i,
    z_i along it. A Gaz et al. inertial row is (m, c_x, c_y, c_z, I_xx, I_xy, I_xz, I_yy, I_yz,
    I_zz): CoM in frame i [m], and the **barycentric** inertia tensor (about the CoM, axes of
    frame i) [kg m^2], products as tensor entries (I_xy = -int xy dm), i.e. exactly the URDF
    ``<inertial>`` convention with ``rpy = 0``.
"""

from __future__ import annotations

import math

import numpy as np

NUM_JOINTS = 7

#: Modified-DH table (Table C.2, Craig convention): row i = (a_{i-1} [m], d_i [m],
#: alpha_{i-1} [rad]) of joint i = 1..7; theta_i = q_i, no offsets.
DH_TABLE: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)

#: The fixed flange frame ``panda_link8`` (Table C.2, last row): (a_7, d_F, alpha_7).
FLANGE_DH: tuple[float, float, float] = (0.0, 0.107, 0.0)

#: Franka Hand TCP in the flange frame [FD]: F_T_EE = RotZ(-pi/4), then 0.1034 m along z.
EE_YAW: float = -math.pi / 4
EE_OFFSET: float = 0.1034

#: Joint limits, Table C.1 (= Franka "Limits for Panda").
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
V_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
A_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: Franka docs only (not in the dissertation): jerk and torque-rate limits.
JERK_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
TAU_RATE_MAX = np.full(7, 1000.0)

#: Ready pose (the usual default pose; inside every limit).
Q_READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])

#: Gaz et al. feasible parameters p-hat [Gaz19] Tables VIII/IX: per link 1..7 the row
#: (m, c_x, c_y, c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz). c1z is "don't care" in the paper
#: (it does not enter fixed-base dynamics, joint 1 being vertical): set to 0 here.
GAZ_INERTIALS: tuple[tuple[float, ...], ...] = (
    (4.970684, 3.875e-03, 2.081e-03, 0.0,
     7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03),
    (0.646926, -3.141e-03, -2.872e-02, 3.495e-03,
     7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02),
    (3.228604, 2.7518e-02, 3.9252e-02, -6.6502e-02,
     3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02),
    (3.587895, -5.317e-02, 1.04419e-01, 2.7454e-02,
     2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02),
    (1.225946, -1.1953e-02, 4.1065e-02, -3.8437e-02,
     3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03),
    (1.666555, 6.0149e-02, -1.4117e-02, -1.0517e-02,
     1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03),
    (0.735522, 1.0517e-02, -4.252e-03, 6.1597e-02,
     1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03),
)

#: Column names of an inertial row (GAZ_INERTIALS and PandaConfig.custom_inertials).
INERTIAL_COLUMNS = ("m", "cx", "cy", "cz", "ixx", "ixy", "ixz", "iyy", "iyz", "izz")

#: Gear ratio of every joint [FR3 split]. Only ROTOR_INERTIA * GEAR_RATIO**2 matters.
GEAR_RATIO: float = 100.0
#: Rotor inertia [kg m^2] per joint, so that ROTOR_INERTIA * 100**2 equals Franka's FR3
#: reflected inertia 0.6057 (J1, J2), 0.4625 (J3, J4), 0.2055 (J5-J7) kg m^2. No Panda-specific
#: values are published.
ROTOR_INERTIA = np.array([6.05721456e-05, 6.05721456e-05, 4.62474144e-05, 4.62474144e-05,
                          2.05544064e-05, 2.05544064e-05, 2.05544064e-05])
REFLECTED_INERTIA = ROTOR_INERTIA * GEAR_RATIO**2

#: Franka Hand as a rigid load on the flange [FD]: mass [kg], CoM in the flange frame [m],
#: inertia about the CoM with flange axes [kg m^2] (fingers included, not actuated here).
HAND_MASS: float = 0.73
HAND_COM_F = (-0.01, 0.0, 0.03)
HAND_INERTIA_F = (0.001, 0.0025, 0.0017)   # diag(I_xx, I_yy, I_zz)

#: Configurations used by panda-parameters §8 to compare parameter sets.
COMPARISON_CONFIGURATIONS: dict[str, np.ndarray] = {
    "q_ready": Q_READY.copy(),
    "q_elbow90": np.array([0.0, 0.0, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0]),
    "q_A": np.array([math.pi / 2, math.pi / 4, -math.pi / 4, -2.0, 1.0, 2.5, -1.0]),
    "q_B": np.array([-1.2, 1.2, 1.5, -0.5, -1.5, 1.0, 2.0]),
    "q_C": np.array([0.5, -1.5, -2.0, -2.8, 2.0, 3.5, -2.5]),
}

#: Published eigenvalue ranges of M(q) [kg m^2] for the Gaz p-hat set on these kinematics
#: (panda-parameters §8.2, measured with Drake 1.51.1): (lambda_min, lambda_max).
PUBLISHED_EIG_GAZ_NO_ROTOR: dict[str, tuple[float, float]] = {
    "q_ready": (0.00466, 1.805), "q_elbow90": (0.00472, 2.961), "q_A": (0.00425, 2.836),
    "q_B": (0.00467, 3.443), "q_C": (0.00402, 1.110),
}
PUBLISHED_EIG_GAZ_ROTOR: dict[str, tuple[float, float]] = {
    "q_ready": (0.2103, 2.375), "q_elbow90": (0.2103, 3.539), "q_A": (0.2098, 3.389),
    "q_B": (0.2103, 4.026), "q_C": (0.2097, 1.678),
}
#: Published diag M(q_ready), Gaz p-hat, no rotor term (panda-parameters §8.2).
PUBLISHED_DIAG_M_READY_GAZ = np.array([0.4612, 1.4450, 0.8789, 0.7887, 0.0279, 0.0326, 0.0049])


def inertial_table(table=None) -> np.ndarray:
    """Returns an inertial table as a (7, 10) float array (default: GAZ_INERTIALS)."""
    return np.array(GAZ_INERTIALS if table is None else table, dtype=float)


def inertia_matrix(row) -> np.ndarray:
    """The 3x3 barycentric inertia tensor of an inertial row (m, c, ixx, ixy, ixz, iyy, iyz, izz)."""
    _, _, _, _, ixx, ixy, ixz, iyy, iyz, izz = (float(v) for v in row)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def physical_validity_problem(row, *, tol: float = 1e-12) -> str | None:
    """Returns why an inertial row is not physically valid, or None if it is.

    Checks: finite entries, mass > 0, the barycentric tensor positive definite and its
    principal moments satisfying the triangle inequality (what Drake's
    ``CouldBePhysicallyValid`` tests).
    """
    r = np.asarray(row, dtype=float)
    if r.shape != (10,) or not np.all(np.isfinite(r)):
        return "must be 10 finite numbers (m, cx, cy, cz, ixx, ixy, ixz, iyy, iyz, izz)"
    if r[0] <= 0.0:
        return f"mass {r[0]!r} must be > 0"
    eig = np.linalg.eigvalsh(inertia_matrix(r))
    if eig[0] <= 0.0:
        return f"inertia tensor is not positive definite (principal moments {eig.tolist()!r})"
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9) - tol:
        return f"principal moments {eig.tolist()!r} violate the triangle inequality"
    return None
