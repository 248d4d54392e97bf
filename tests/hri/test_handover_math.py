"""The Chapter 9 handover numerics (spec-ch9 §4.3 U1-U3, U8-U9 and the task logic), no simulator."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.hri import handover_math as hm
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda.parameters import EE_OFFSET, Q_READY


def _random_rotation(rng):
    axis = rng.standard_normal(3)
    return hm.rodrigues(rng.uniform(0.0, math.pi), axis / np.linalg.norm(axis))


def test_axis_angle_round_trip_u1():
    """U1: Algorithm 4 inverts Rodrigues (4.1) for random axes and angles, near 0 and near pi."""
    rng = np.random.default_rng(0)
    for alpha in list(rng.uniform(1e-3, math.pi - 1e-3, 40)) + [1e-7, 5e-7, math.pi - 1e-7, math.pi]:
        w = rng.standard_normal(3)
        w /= np.linalg.norm(w)
        R = hm.rodrigues(alpha, w)
        a2, w2 = hm.axis_angle(R)
        np.testing.assert_allclose(hm.rodrigues(a2, w2), R, atol=2e-6)
        if 1e-3 < alpha < math.pi - 1e-3:
            assert a2 == pytest.approx(alpha, abs=1e-9)
            np.testing.assert_allclose(w2, w, atol=1e-9)
    assert hm.axis_angle(np.eye(3)) == (0.0, pytest.approx(np.zeros(3)))


def test_rodrigues_is_a_rotation_about_its_axis():
    w = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(hm.rodrigues(0.3, w), hm.rot_z(0.3), atol=1e-15)
    np.testing.assert_allclose(hm.rodrigues(0.3, [1.0, 0, 0]), hm.rot_x(0.3), atol=1e-15)


def test_orientation_error_u2():
    """U2: e_or = 0 for equal orientations; for R_h = R_e Rot(a, d), e_or = d R_e a (exact
    for the axis-angle, which is what (9.12) builds)."""
    rng = np.random.default_rng(1)
    for _ in range(10):
        R_e = _random_rotation(rng)
        np.testing.assert_allclose(hm.orientation_error(R_e, R_e), 0.0, atol=1e-12)
        a = rng.standard_normal(3)
        a /= np.linalg.norm(a)
        d = rng.uniform(0.01, 0.5)
        e = hm.orientation_error(R_e, R_e @ hm.rodrigues(d, a))
        np.testing.assert_allclose(e, d * (R_e @ a), atol=1e-9)
        # Rotating R_e about the base-frame axis e_or by ||e_or|| gives R_h (desired - current).
        n = np.linalg.norm(e)
        np.testing.assert_allclose(hm.rodrigues(n, e / n) @ R_e, R_e @ hm.rodrigues(d, a), atol=1e-9)


def test_imu_rotation_round_trip():
    """(9.10): R0 Rx Ry Rz; the inverse recovers the angles (P9)."""
    rng = np.random.default_rng(2)
    R0 = _random_rotation(rng)
    for _ in range(20):
        a = rng.uniform(-1.2, 1.2, 3)
        R = hm.imu_rotation(R0, a)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(hm.imu_angles_from_rotation(R0.T @ R), a, atol=1e-10)
    # the order matters: intrinsic x then y then z (post-multiplied)
    a = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(hm.imu_rotation(np.eye(3), a), hm.rot_x(0.3) @ hm.rot_y(-0.2) @ hm.rot_z(0.5))
    assert not np.allclose(hm.imu_rotation(np.eye(3), a), hm.rot_z(0.5) @ hm.rot_y(-0.2) @ hm.rot_x(0.3))


def _panda_error(q, p_star, R_h):
    T = K.fk_ee(q)
    return hm.pose_error(p_star, T[:3, 3], T[:3, :3], R_h)


def test_jacobian_transpose_step_reduces_the_error_u3():
    """U3 (the sign check of §2.6): one small step of (9.13) reduces ||e|| on the Panda, and
    the error decreases at the rate -kappa ||J^T e||^2 to first order."""
    rng = np.random.default_rng(3)
    R0 = K.fk_ee(Q_READY)[:3, :3]
    for _ in range(10):
        q = Q_READY + rng.uniform(-0.3, 0.3, 7)
        p_star = np.array([0.47, 0.18, 0.47])
        R_h = hm.imu_rotation(R0, rng.uniform(-0.4, 0.4, 3))
        e = _panda_error(q, p_star, R_h)
        J = K.geometric_jacobian(q, point_in_flange=(0.0, 0.0, EE_OFFSET))
        kappa = 1e-3
        q1 = hm.jacobian_transpose_reference(q, J, e, kappa)
        e1 = _panda_error(q1, p_star, R_h)
        assert np.linalg.norm(e1) < np.linalg.norm(e)
        g = J.T @ e
        # d/dq (1/2 ||e||^2) along the step is -kappa ||J^T e||^2 (e = desired - current)
        lhs = 0.5 * (e1 @ e1 - e @ e)
        assert lhs == pytest.approx(-kappa * g @ g, rel=0.05)


def test_clik_converges_and_clips():
    """The integrated reading converges to the pose for kappa_int = 0.3 and stays in the limits."""
    from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN

    R_h = hm.imu_rotation(K.fk_ee(Q_READY)[:3, :3], np.deg2rad([10.0, 20.0, 30.0]))
    p_star = np.array([0.47, 0.18, 0.47])
    r = Q_READY.copy()
    for _ in range(600):
        J = K.geometric_jacobian(r, point_in_flange=(0.0, 0.0, EE_OFFSET))
        r = hm.clik_step(r, J, _panda_error(r, p_star, R_h), 0.3, Q_MIN, Q_MAX)
        assert np.all(r >= Q_MIN) and np.all(r <= Q_MAX)
    assert np.linalg.norm(_panda_error(r, p_star, R_h)) < 1e-4
    clipped = hm.clik_step(np.zeros(2), np.eye(6)[:, :2], np.r_[10.0, -10.0, 0, 0, 0, 0], 1.0, [-1, -1], [1, 1])
    np.testing.assert_allclose(clipped, [1.0, -1.0])


def test_geometric_from_spatial_swaps_blocks_u9():
    Js = np.arange(42.0).reshape(6, 7)
    J = hm.geometric_from_spatial(Js)
    np.testing.assert_array_equal(J[:3], Js[3:])
    np.testing.assert_array_equal(J[3:], Js[:3])


def test_quintic():
    assert hm.quintic(-1.0) == 0.0 and hm.quintic(0.0) == 0.0 and hm.quintic(1.0) == 1.0 and hm.quintic(2.0) == 1.0
    assert hm.quintic(0.5) == pytest.approx(0.5)
    h = 1e-5
    for s in (1e-3, 1 - 1e-3):
        assert abs((hm.quintic(s + h) - hm.quintic(s - h)) / (2 * h)) < 1e-4   # zero slope at the ends


def test_objects_validate_and_inertia():
    objs = hm.chapter9_objects()
    assert [o.mass for o in objs] == [0.02, 0.40, 0.90, 1.50]
    hm.check_objects(objs)
    box = hm.HandoverObject(shape="box", size=[0.1, 0.2, 0.3])
    np.testing.assert_allclose(np.diag(box.unit_inertia_about_com()), [(0.04 + 0.09) / 12, (0.01 + 0.09) / 12,
                                                                       (0.01 + 0.04) / 12])
    cyl = hm.HandoverObject(shape="cylinder", size=[0.1, 0.3])
    np.testing.assert_allclose(np.diag(cyl.unit_inertia_about_com()), [(0.03 + 0.09) / 12, (0.03 + 0.09) / 12, 0.005])
    with pytest.raises(ConfigError, match=r"objects\[1\]\.mass=-0.5"):
        hm.check_objects([objs[0], hm.HandoverObject(mass=-0.5)])
    with pytest.raises(ConfigError, match=r"imu_target_deg"):
        hm.HandoverObject(imu_target_deg=[0.0, 60.0, 0.0]).validate()
    with pytest.raises(ConfigError, match=r"size"):
        hm.HandoverObject(shape="cylinder", size=[0.1, 0.2, 0.3]).validate()
    with pytest.raises(ConfigError, match="empty"):
        hm.check_objects([])


def test_human_presentation_logic():
    """Object i+1 becomes available delay_after_release after the release of object i; the
    grasp takes it; the hand's transition to the next target starts at the release."""
    objs = hm.chapter9_objects()[:2]
    pres = hm.PresentationConfig(first_available=2.0, delay_after_release=3.0)
    prof = hm.ImuProfileConfig(sway_amplitude_deg=0.0)
    s = hm.initial_human_state(objs, pres)
    assert not hm.object_available(s, 1.9, 2) and hm.object_available(s, 2.0, 2)
    np.testing.assert_allclose(hm.imu_angles_at(s, 0.0, prof), 0.0)
    s = hm.human_step(s, 3.0, 1.0, objs, pres, prof, sample=3000)        # grasp
    assert not hm.object_available(s, 3.0, 2)
    s = hm.human_step(s, 6.0, 0.0, objs, pres, prof, sample=6000)        # release
    assert s[hm.HumanState.INDEX] == 1
    assert not hm.object_available(s, 8.99, 2) and hm.object_available(s, 9.0, 2)
    np.testing.assert_allclose(hm.imu_angles_at(s, 6.0, prof), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(hm.imu_angles_at(s, 7.5, prof)), 0.5 * np.array([15.0, -10.0, 20.0]))
    np.testing.assert_allclose(np.rad2deg(hm.imu_angles_at(s, 9.0, prof)), [15.0, -10.0, 20.0])


def test_imu_sway_drift_and_noise_are_reproducible():
    objs = hm.chapter9_objects()
    pres = hm.PresentationConfig()
    prof = hm.ImuProfileConfig(noise_std_deg=[0.5, 0.5, 1.0], heading_drift_deg_per_s=0.05, seed=7)
    s = hm.initial_human_state(objs, pres)
    a = hm.human_step(s, 0.001, 0.0, objs, pres, prof, sample=1)
    b = hm.human_step(s, 0.001, 0.0, objs, pres, prof, sample=1)
    c = hm.human_step(s, 0.001, 0.0, objs, pres, prof, sample=2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[hm.HumanState.NOISE], c[hm.HumanState.NOISE])
    noiseless = hm.ImuProfileConfig()
    t = 1.234
    sway = math.radians(2.0) * math.sin(2 * math.pi * 0.3 * t) * np.array([1.0, 0.5, -0.7])
    np.testing.assert_allclose(hm.imu_angles_at(s, t, noiseless), sway, atol=1e-15)
    drift = hm.ImuProfileConfig(heading_drift_deg_per_s=0.05)
    np.testing.assert_allclose(hm.imu_angles_at(s, 100.0, drift)[2] - hm.imu_angles_at(s, 100.0, noiseless)[2],
                               math.radians(5.0))


def test_supervisor_state_machine():
    cfg = hm.HandoverSupervisorConfig(eps_e=0.03, eps_p=0.05, close_time=0.5, open_time=0.5)
    s = hm.supervisor_initial_state()
    s = hm.supervisor_step(s, 1.0, 0.02, 1.0, False, cfg)           # close enough but nothing available
    assert math.isnan(s[hm.T_CLOSE])
    s = hm.supervisor_step(s, 1.1, 0.05, 1.0, True, cfg)            # available but too far
    assert math.isnan(s[hm.T_CLOSE])
    s = hm.supervisor_step(s, 1.2, 0.02, 1.0, True, cfg)            # start closing
    assert s[hm.T_CLOSE] == 1.2 and s[hm.DELTA_G] == 0
    s = hm.supervisor_step(s, 1.69, 0.2, 1.0, False, cfg)           # still closing
    assert s[hm.DELTA_G] == 0 and s[hm.PHASE] == hm.REACH
    s = hm.supervisor_step(s, 1.7, 0.2, 1.0, False, cfg)            # held
    assert s[hm.DELTA_G] == 1 and s[hm.PHASE] == hm.PLACE
    s = hm.supervisor_step(s, 2.0, 0.2, 0.06, False, cfg)           # not at q_place yet
    assert math.isnan(s[hm.T_OPEN])
    s = hm.supervisor_step(s, 3.0, 0.2, 0.04, False, cfg)           # start opening
    s = hm.supervisor_step(s, 3.5, 0.2, 0.04, False, cfg)           # released
    assert s[hm.DELTA_G] == 0 and s[hm.PHASE] == hm.REACH and s[hm.N_DONE] == 1
    with pytest.raises(ConfigError, match="eps_e"):
        hm.HandoverSupervisorConfig(eps_e=0.0).validate()
