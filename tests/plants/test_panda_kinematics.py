"""Panda kinematics: Drake model (our URDF) vs the modified-DH chain (4.5), golden poses, Jacobians."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.station import PandaConfig, add_panda_model


def _plant(**kw):
    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, PandaConfig(collision_geometry=False, **kw))
    plant.Finalize()
    return plant, mi, plant.CreateDefaultContext()


@pytest.fixture(scope="module")
def panda():
    return _plant()


def _random_q(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(P.Q_MIN, P.Q_MAX, size=(n, 7))


def test_fk_all_frames_match_dh_chain(panda):
    plant, mi, ctx = panda
    frames = [plant.GetFrameByName(f"panda_link{i}", mi) for i in range(1, 9)]
    worst = 0.0
    for q in _random_q(25):
        plant.SetPositions(ctx, q)
        for F, T in zip(frames, K.forward_kinematics(q)):
            X = plant.CalcRelativeTransform(ctx, plant.world_frame(), F).GetAsMatrix4()
            worst = max(worst, np.abs(X - T).max())
    print(f"max |T_drake - T_dh| (link1..7, flange; 25 q) = {worst:.2e}")
    assert worst < 1e-9


def test_ee_frame_is_flange_rotz_minus_pi4_plus_0p1034(panda):
    plant, mi, ctx = panda
    for q in _random_q(5, seed=1):
        plant.SetPositions(ctx, q)
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName("panda_ee", mi))
        assert np.allclose(X.GetAsMatrix4(), K.fk_ee(q), atol=1e-12)
    T = K.ee_transform_in_flange()
    assert np.allclose(T[:3, 3], [0, 0, 0.1034]) and np.isclose(np.arctan2(T[1, 0], T[0, 0]), -np.pi / 4)


@pytest.mark.parametrize("q, p, R", [
    (np.zeros(7), (0.088, 0.0, 0.926), np.diag([1.0, -1.0, -1.0])),
    (P.Q_READY, (0.306891, 0.0, 0.590282),
     [[0.707107, -0.707107, 0], [-0.707107, -0.707107, 0], [0, 0, -1]]),
    (np.array([0.5, -0.3, 0.2, -1.8, 0.4, 1.2, -0.6]), (0.276170, 0.318988, 0.644966),
     [[0.189269, 0.881024, -0.433560], [0.980995, -0.188874, 0.044443],
      [-0.042733, -0.433732, -0.900028]]),
])
def test_golden_flange_poses(panda, q, p, R):
    """spec-ch2-4 §5.6 golden flange poses, both from numpy DH and from Drake."""
    plant, mi, ctx = panda
    T = K.fk_flange(q)
    assert np.allclose(T[:3, 3], p, atol=1e-6) and np.allclose(T[:3, :3], R, atol=1e-6)
    plant.SetPositions(ctx, q)
    X = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName("panda_link8", mi))
    assert np.allclose(X.GetAsMatrix4(), T, atol=1e-12)


def test_jacobian_matches_drake_and_finite_differences(panda):
    plant, mi, ctx = panda
    W, F = plant.world_frame(), plant.GetFrameByName("panda_link8", mi)
    tcp = np.array([0.0, 0.0, P.EE_OFFSET])
    for q in _random_q(6, seed=2):
        plant.SetPositions(ctx, q)
        for point in (np.zeros(3), tcp):
            J_wv = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, F, point, W, W)
            J_dh = K.geometric_jacobian(q, point_in_flange=point)
            assert np.allclose(np.vstack([J_wv[3:], J_wv[:3]]), J_dh, atol=1e-12)
        # Finite differences of the numpy FK: linear part from p, angular from log(R^T R(q+d)).
        J = K.geometric_jacobian(q)
        h = 1e-6
        T0 = K.fk_flange(q)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            Tp, Tm = K.fk_flange(q + dq), K.fk_flange(q - dq)
            assert np.allclose((Tp[:3, 3] - Tm[:3, 3]) / (2 * h), J[:3, i], atol=1e-8)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T   # = skew(omega)
            assert np.allclose([dR[2, 1], dR[0, 2], dR[1, 0]], J[3:, i], atol=1e-8)


def test_rpy_round_trip():
    rng = np.random.default_rng(3)
    for rpy in rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(20, 3)):
        R = K.rpy_to_matrix(rpy)
        assert np.allclose(K.rpy_to_matrix(K.matrix_to_rpy(R)), R, atol=1e-14)


def test_joint_origins_follow_the_dh_formula():
    for i, (a, d, alpha) in enumerate(P.DH_TABLE, start=1):
        xyz, rpy = K.joint_origin(i)
        T = np.eye(4)
        T[:3, :3] = K.rot_x(rpy[0])
        T[:3, 3] = xyz
        for th in (0.0, 0.7, -2.1):
            Tz = np.eye(4)
            Tz[:3, :3] = K.rot_z(th)
            assert np.allclose(T @ Tz, K.mdh_transform(a, d, alpha, th), atol=1e-15)


def test_locked_planar_variant_fk_matches_full_model():
    """Joints 1, 3, 5, 7 fixed (angles folded into the origins): FK equals the full chain."""
    locked = {1: 0.3, 3: -0.4, 5: 0.2, 7: 1.1}
    plant, mi, ctx = _plant(locked_joints=list(locked), locked_positions=list(locked.values()))
    assert plant.num_positions() == plant.num_velocities() == plant.num_actuators() == 3
    frames = [plant.GetFrameByName(f"panda_link{i}", mi) for i in range(1, 9)]
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(P.Q_MIN, P.Q_MAX)
        q[[0, 2, 4, 6]] = list(locked.values())
        plant.SetPositions(ctx, q[[1, 3, 5]])
        for F, T in zip(frames, K.forward_kinematics(q)):
            X = plant.CalcRelativeTransform(ctx, plant.world_frame(), F).GetAsMatrix4()
            assert np.abs(X - T).max() < 1e-9


def test_planar_variant_axes_parallel_with_zero_locks():
    """Sec. 6.1.4 [ASSUMED] locks q1 = q3 = q5 = q7 = 0: the joint 2/4/6 axes are parallel."""
    q = P.Q_READY.copy()
    q[[0, 2, 4, 6]] = 0.0
    frames = K.forward_kinematics(q)
    z2, z4, z6 = (frames[i][:3, 2] for i in (1, 3, 5))
    assert np.allclose(np.abs([z2 @ z4, z2 @ z6]), 1.0, atol=1e-12)
