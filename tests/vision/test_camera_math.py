"""Pinhole numerics of the RGB-D camera (pure numpy, vision/camera_math.py)."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.vision import camera_math as cm


def test_intrinsics_from_fov_kinect_numbers():
    fx, fy, cx, cy = cm.intrinsics_from_fov(640, 480, math.radians(43.0))
    assert fx == fy == pytest.approx(240.0 / math.tan(math.radians(21.5)))
    assert fx == pytest.approx(609.28, abs=0.01)
    assert (cx, cy) == (319.5, 239.5)
    # Horizontal FOV follows from square pixels: 2 atan(320 / fx) ~ 55.4 deg (Kinect: 57).
    assert math.degrees(2 * math.atan(320.0 / fx)) == pytest.approx(55.42, abs=0.01)


def test_intrinsics_from_fov_rejects_bad_values():
    with pytest.raises(ConfigError, match="fov_y"):
        cm.intrinsics_from_fov(640, 480, math.pi)
    with pytest.raises(ConfigError, match="width"):
        cm.intrinsics_from_fov(0, 480, 1.0)


def test_back_projection_hand_case():
    # 3x4 image, fx = 2, fy = 4, cx = 1.5, cy = 1: pixel (u, v) = (3, 2) at z = 2 m
    # -> X = (3 - 1.5) * 2 / 2 = 1.5, Y = (2 - 1) * 2 / 4 = 0.5.
    depth = np.full((3, 4), np.inf)
    depth[2, 3] = 2.0
    depth[0, 0] = 1.0  # (u, v) = (0, 0): X = -0.75, Y = -0.25
    depth[1, 1] = 0.0  # invalid (too near)
    depth[0, 2] = np.nan
    P = cm.depth_to_points(depth, 2.0, 4.0, 1.5, 1.0)
    np.testing.assert_allclose(P, [[-0.75, -0.25, 1.0], [1.5, 0.5, 2.0]])
    Porg = cm.depth_to_points(depth[:, :, None], 2.0, 4.0, 1.5, 1.0, organized=True)
    assert Porg.shape == (12, 3)
    np.testing.assert_allclose(Porg[2 * 4 + 3], [1.5, 0.5, 2.0])
    assert np.isnan(Porg[1 * 4 + 1]).all() and np.isnan(Porg[2]).all()


def test_back_projection_depth_range():
    depth = np.array([[0.4, 0.5, 4.5, 4.6]])
    P = cm.depth_to_points(depth, 1.0, 1.0, 0.0, 0.0, z_min=0.5, z_max=4.5)
    np.testing.assert_allclose(P[:, 2], [0.5, 4.5])


def test_project_back_project_round_trip():
    rng = np.random.default_rng(3)
    fx, fy, cx, cy = 525.0, 520.0, 319.5, 239.5
    P = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-0.7, 0.7, 50), rng.uniform(0.6, 4.0, 50)])
    uv = cm.project_points(P, fx, fy, cx, cy)
    back_x = (uv[:, 0] - cx) * P[:, 2] / fx
    back_y = (uv[:, 1] - cy) * P[:, 2] / fy
    np.testing.assert_allclose(np.column_stack([back_x, back_y]), P[:, :2], atol=1e-12)
    assert np.isnan(cm.project_points([[0.0, 0.0, -1.0]], fx, fy, cx, cy)).all()


def test_look_at_rotation_axes():
    R = cm.look_at_rotation([0, 0, 1], [3, 0, 1])
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-15)    # optical axis
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-15)   # image right = world -y
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-15)   # image down = world -z
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    R2 = cm.look_at_rotation([2.4, 0.9, 1.4], [0.1, -0.5, 0.85])
    np.testing.assert_allclose(R2.T @ R2, np.eye(3), atol=1e-14)
    with pytest.raises(ConfigError, match="parallel"):
        cm.look_at_rotation([0, 0, 2], [0, 0, 0])
    with pytest.raises(ConfigError, match="coincides"):
        cm.look_at_rotation([1, 1, 1], [1, 1, 1])


def test_transform_points():
    T = np.eye(4)
    T[:3, :3] = cm.look_at_rotation([0, 0, 1], [3, 0, 1])
    T[:3, 3] = [0, 0, 1]
    # A point 2 m along the optical axis and 0.5 m to the image right is at world (2, -0.5, 1).
    np.testing.assert_allclose(cm.transform_points(T, [[0.5, 0.0, 2.0]]), [[2.0, -0.5, 1.0]], atol=1e-15)
    with pytest.raises(ConfigError):
        cm.transform_points(np.eye(3), [[0, 0, 0]])


def test_uint16_mm_and_colormaps():
    z = np.array([[0.0, 0.5, 1.2344, np.inf], [4.5, 4.6, np.nan, 2.0]], dtype=np.float32)
    mm = cm.depth_to_uint16_mm(z, z_min=0.5, z_max=4.5)
    assert mm.dtype == np.uint16
    np.testing.assert_array_equal(mm, [[0, 500, 1234, 0], [4500, 0, 0, 2000]])
    rgb = cm.colorize_depth(z, z_min=0.5, z_max=4.5)
    assert rgb.shape == (2, 4, 3) and rgb.dtype == np.uint8
    assert (rgb[0, 0] == 0).all() and (rgb[0, 3] == 0).all() and rgb[0, 1].any()
    labels = np.array([[32766, 1], [100, 100]], dtype=np.int16)
    lab = cm.colorize_labels(labels)
    assert (lab[0, 0] == 0).all() and (lab[1, 0] == lab[1, 1]).all() and (lab[0, 1] != lab[1, 0]).any()
