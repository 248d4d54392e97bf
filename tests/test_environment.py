"""The installed environment works offline: optional extras import and do real work."""

import importlib.util

import numpy as np
import pytest


def test_pydrake_runs_offline():
    """Building a plant must not resolve any package://drake_models URL (no network)."""
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    plant.Finalize()
    assert plant.num_positions() == 0


@pytest.mark.skipif(importlib.util.find_spec("open3d") is None, reason="vision extra not installed")
def test_open3d_icp_recovers_a_translation():
    import open3d as o3d

    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.2, 0.2, size=(500, 3))
    shift = np.array([0.01, -0.02, 0.015])
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts + shift))
    reg = o3d.pipelines.registration.registration_icp(
        src, dst, 0.05, np.eye(4), o3d.pipelines.registration.TransformationEstimationPointToPoint())
    np.testing.assert_allclose(reg.transformation[:3, 3], shift, atol=1e-6)


@pytest.mark.skipif(importlib.util.find_spec("cv2") is None, reason="vision extra not installed")
def test_opencv_headless_solves_a_pose():
    import cv2

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    obj = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0], [0.05, 0.05, 0.05], [0, 0.1, 0.05]])
    rvec = np.array([0.1, -0.2, 0.05])
    tvec = np.array([0.02, -0.01, 1.0])
    img, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    ok, r, t = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    np.testing.assert_allclose(t.ravel(), tvec, atol=1e-6)




def test_panda_model_references_no_remote_package():
    """Our Panda model names no package:// URI, so parsing it never triggers a download.

    (Drake fetches package://drake_models from the internet on first use; this machine and
    CI are offline, so every station-building test would fail too, but this says why.)
    """
    from dnnism_drake.plants.panda.model import generate_panda_urdf

    for options in ({}, {"hand": True}):
        assert "package://" not in generate_panda_urdf(**options)
