"""Kinematics and analytic distances of the primitive human body (pure numpy)."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.hri import human_math as hm

H = 1.75


def _hand(base, arms, side):
    return hm.hand_position(H, base, arms, side)


def test_body_spans_floor_to_height():
    prims = hm.body_primitives(H)
    names = [p.name for p in prims]
    assert len(set(names)) == len(names)
    assert {"head", "torso", "neck", "leg_l", "leg_r", "upper_arm_l", "forearm_r", "hand_l"} <= set(names)
    poses = hm.frame_poses(H, [0, 0, 0, 0], np.zeros(6))
    world = hm.primitives_in_world(prims, poses)
    zmin = min(X[2, 3] - (0.5 * p.dims[1] + p.dims[0] if p.shape == "capsule" else p.dims[0])
               for p, X in world if p.name.startswith("leg"))
    head = next(X for p, X in world if p.name == "head")
    head_r = next(p.dims[0] for p in prims if p.name == "head")
    assert zmin == pytest.approx(0.0, abs=1e-12)            # feet on the floor
    assert head[2, 3] + head_r == pytest.approx(H)          # top of the head at the body height
    # Scaling: a 1.5 m person is 1.5/1.75 the size.
    small = hm.BodyDimensions.from_height(1.5)
    big = hm.BodyDimensions.from_height(H)
    assert small.upper_arm / big.upper_arm == pytest.approx(1.5 / H)


def test_arms_hang_down_at_zero_angles():
    d = hm.BodyDimensions.from_height(H)
    reach = d.upper_arm + d.forearm + 0.6 * d.hand_radius
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        np.testing.assert_allclose(_hand([0, 0, 0, 0], np.zeros(6), side),
                                   [0.0, sgn * d.shoulder_y, d.shoulder_z - reach], atol=1e-12)


def test_flexion_abduction_elbow_directions():
    d = hm.BodyDimensions.from_height(H)
    reach = d.upper_arm + d.forearm + 0.6 * d.hand_radius
    # Flexion pi/2: both arms straight forward (+x of the body).
    flex = np.array([math.pi / 2, 0, 0, math.pi / 2, 0, 0])
    np.testing.assert_allclose(_hand([0, 0, 0, 0], flex, "l"), [reach, d.shoulder_y, d.shoulder_z], atol=1e-12)
    # Abduction pi/2: arms sideways, away from the body.
    abd = np.array([0, math.pi / 2, 0, 0, math.pi / 2, 0])
    np.testing.assert_allclose(_hand([0, 0, 0, 0], abd, "l"), [0, d.shoulder_y + reach, d.shoulder_z], atol=1e-12)
    np.testing.assert_allclose(_hand([0, 0, 0, 0], abd, "r"), [0, -d.shoulder_y - reach, d.shoulder_z], atol=1e-12)
    # Elbow pi/2 with the upper arm hanging: forearm points forward.
    elbow = np.array([0, 0, math.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(_hand([0, 0, 0, 0], elbow, "l"),
                               [d.forearm + 0.6 * d.hand_radius, d.shoulder_y, d.shoulder_z - d.upper_arm], atol=1e-12)


def test_base_pose_moves_and_yaws_the_whole_body():
    arms = np.array([0.3, 0.2, 0.5, -0.1, 0.4, 1.0])
    local = hm.frame_poses(H, [0, 0, 0, 0], arms)
    base = [1.0, -2.0, 0.1, 0.7]
    moved = hm.frame_poses(H, base, arms)
    X_WB = hm.base_transform(base)
    for name in hm.FRAMES:
        np.testing.assert_allclose(moved[name], X_WB @ local[name], atol=1e-12)
    np.testing.assert_allclose(X_WB[:3, :3], hm.rot_z(0.7))
    with pytest.raises(ConfigError, match="base_pose"):
        hm.base_transform([0, 0, 0])
    with pytest.raises(ConfigError, match="arm_angles"):
        hm.frame_poses(H, [0, 0, 0, 0], np.zeros(5))


def test_signed_distance_hand_cases():
    T = np.eye(4)
    T[:3, 3] = [1.0, 0.0, 0.0]
    # Sphere radius 0.5 at (1, 0, 0).
    np.testing.assert_allclose(hm.signed_distance([[3, 0, 0], [1, 0, 0]], "sphere", (0.5,), T), [1.5, -0.5])
    # Capsule r = 0.1, length 1 along z: side, above the cap, inside.
    np.testing.assert_allclose(hm.signed_distance([[1.5, 0, 0.3], [1, 0, 1.0], [1, 0, 0]], "capsule", (0.1, 1.0), T),
                               [0.4, 0.4, -0.1])
    # Cylinder r = 0.2, length 1: side, above the flat top, off the rim, inside near the top.
    pts = [[1.5, 0, 0], [1, 0, 0.8], [1.5, 0, 0.9], [1.0, 0.0, 0.45]]
    expect = [0.3, 0.3, math.hypot(0.3, 0.4), -0.05]
    np.testing.assert_allclose(hm.signed_distance(pts, "cylinder", (0.2, 1.0), T), expect)
    # Rotated capsule: axis along world x.
    R = np.eye(4)
    R[:3, :3] = hm.rot_y(math.pi / 2)
    np.testing.assert_allclose(hm.signed_distance([[0.9, 0, 0], [0, 0.5, 0]], "capsule", (0.1, 1.0), R), [0.3, 0.4])
    with pytest.raises(ConfigError, match="shape"):
        hm.signed_distance([[0, 0, 0]], "cone", (1.0,), T)


def test_distance_to_body_is_min_over_parts():
    prims = hm.body_primitives(H)
    world = hm.primitives_in_world(prims, hm.frame_poses(H, [0, 0, 0, 0], np.zeros(6)))
    head = next(X for p, X in world if p.name == "head")
    r = next(p.dims[0] for p in prims if p.name == "head")
    above = head[:3, 3] + [0, 0, r + 0.3]
    assert hm.distance_to_body([above], world)[0] == pytest.approx(0.3)
    assert hm.distance_to_body([[0.0, 0.0, 1.2]], world)[0] < 0      # inside the torso
    assert np.isinf(hm.distance_to_body([[0, 0, 0]], [])[0])
