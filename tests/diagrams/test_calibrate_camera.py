"""``calibrate-camera`` (§10.2, Fig. 10.8; spec-ch10 §3.2 E1) and ``train-calibration-networks``.

CI: two seeded camera poses with the T0 and T1 pipelines (lookup tables from a reduced grid
over E1's azimuths) and the committed T2 weights with their committed lookup tables; a user's
camera pose; a tiny training run through the CLI. The full E1 (10 poses, 144-cell grid,
robustness cases) is the slow test.
"""

import json
import math

import numpy as np
import pytest

from dnnism_drake.cli import run_experiment
from dnnism_drake.errors import ConfigError

AZ = "[-70,-60,-50,-40,-30,-20,-10,0,10,20,30,40,50,60,70]"
CI = ["num_poses=2", f"grid.azimuth_deg={AZ}", "grid.elevation_deg=[12,26]", "grid.renders_per_cell=1",
      "grid.num_backgrounds=4", "robustness=[]"]
KEYS = ("first_guess_err_cm", "first_guess_err_deg", "icp_err_cm", "icp_err_deg", "poses_within_1cm_1deg",
        "poses_in_icp_basin", "icp_fitness", "runtime_s")


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("calibrate_camera")
    m, _ = run_experiment("calibrate-camera", out=d,
                          overrides=CI + ["tiers=[T0,T1,T2]", "t2_lookups=committed"], progress=False)
    return d, m


def test_ci_two_poses_every_tier_within_1cm_1deg(ci_run):
    d, m = ci_run
    for tier in ("T0", "T1", "T2"):
        t = m[tier]
        for key in KEYS:
            assert key in t, (tier, key)
        assert t["num_poses"] == 2
        assert t["poses_within_1cm_1deg"] == 2, (tier, t["icp_err_cm"], t["icp_err_deg"])
        assert t["poses_in_icp_basin"] == 2, (tier, t["first_guess_err_cm"], t["first_guess_err_deg"])
        assert t["first_guess_worse"] == 2                       # ICP improves on every first guess
        assert t["icp_fitness"] > 0.2
        assert t["runtime_s"]["max"] <= 10.0                     # the "<= 10 s" per calibration
    assert not any(m["errors"].values())
    on_disk = json.loads((d / "metrics.json").read_text())
    assert on_disk["T0"]["icp_err_cm"]["max"] == pytest.approx(m["T0"]["icp_err_cm"]["max"])
    for f in ("overlay.png", "errors.png", "poses.npz", "config.yaml"):
        assert (d / f).exists(), f
    p = np.load(d / "poses.npz")
    # the stored errors are the errors of the stored transforms against the stored truth
    from dnnism_drake.vision.calibration_math import pose_error

    for k in range(2):
        e = pose_error(p["T2_T_bc"][k], p["T_true"][k])
        assert e.translation_cm == pytest.approx(p["T2_icp_err_cm"][k]) and e.rotation_deg == pytest.approx(
            p["T2_icp_err_deg"][k])


def test_a_user_camera_pose(tmp_path):
    """``--set camera.pose=[x, y, z]``: one pose, calibrated by T0, off the E1 ranges (2.5 m, 40 deg)."""
    pos = [2.5 * math.cos(math.radians(40)), 2.5 * math.sin(math.radians(40)), 1.3]
    m, _ = run_experiment("calibrate-camera", out=tmp_path,
                          overrides=CI + [f"camera.pose=[{pos[0]:.4f},{pos[1]:.4f},{pos[2]}]", "tiers=[T0]"],
                          progress=False)
    assert m["T0"]["num_poses"] == 1
    np.testing.assert_allclose(m["camera_poses"][0][:3], pos, atol=1e-4)
    assert m["T0"]["poses_within_1cm_1deg"] == 1, m["T0"]


def test_bad_configs():
    from dnnism_drake.diagrams.calibrate_camera import CalibrateCameraConfig, CameraPoseConfig

    with pytest.raises(ConfigError, match="camera.pose"):
        CalibrateCameraConfig(camera=CameraPoseConfig(pose=[1.0, 2.0])).validate()
    with pytest.raises(ConfigError, match="tiers"):
        CalibrateCameraConfig(tiers=["T3"]).validate()
    with pytest.raises(ConfigError, match="robustness"):
        CalibrateCameraConfig(robustness=["rain"]).validate()


def test_tiny_training_run_writes_loadable_weights(tmp_path):
    pytest.importorskip("torch")
    from dnnism_drake.vision.calibration_nets import CdaEncoder, CnnRobotDetector
    from dnnism_drake.vision.calibration_pipeline import load_lookups

    m, _ = run_experiment("train-calibration-networks", out=tmp_path, progress=False,
                          overrides=["dataset.num_samples=12", "dataset.num_backgrounds=3",
                                     "cda_grid.azimuth_deg=[-20,0,20]", "cda_grid.elevation_deg=[16]",
                                     "cda_grid.renders_per_cell=2", "cda_grid.num_backgrounds=2",
                                     "detector.epochs=1", "cda.epochs=1"])
    for key in ("detector_iou_val", "cda_val_loss", "lookup_orientation_err_deg_val", "wall_time_s"):
        assert key in m, key
    assert m["detector_images"] == 12 + 3 and m["cda_images"] == 3 * 3 * 2
    det = CnnRobotDetector(tmp_path / "calibration_detector.npz", score_threshold=0.0)
    assert det.detect(np.zeros((480, 640, 3), np.uint8)) is not None
    enc = CdaEncoder(tmp_path / "calibration_cda.npz")
    assert enc.encode(np.zeros((128, 128, 3), np.uint8)).shape == (128,)
    lks, meta = load_lookups(tmp_path / "calibration_lookups.npz")
    assert len(lks) == 3 and len(lks[0].orientation) == 3 and lks[0].orientation.latents.shape[1] == 128
    assert meta["image_size"] == [640, 480] and len(meta["intrinsics"]) == 4
    for name in ("calibration_detector.npz", "calibration_cda.npz", "calibration_lookups.npz"):
        assert (tmp_path / name).stat().st_size < 5e6


@pytest.mark.slow
def test_full_e1(tmp_path):
    m, _ = run_experiment("calibrate-camera", out=tmp_path, overrides=[], progress=False)
    for tier in ("T0", "T2"):
        assert m[tier]["poses_within_1cm_1deg"] >= 9, m[tier]
        assert m[tier]["poses_in_icp_basin"] >= 9, m[tier]
        assert m[tier]["first_guess_worse"] == 10


def test_collision_avoidance_takes_the_calibrated_pose():
    """Part 1's loop with ``camera_pose_source: calibrated``: T2 calibrates its camera (bench
    scene, 640x480 calibration frames) to within 1 cm / 1 deg of the true X_BC."""
    from dnnism_drake.loops.collision_avoidance import CollisionAvoidanceConfig, calibrated_camera_pose
    from dnnism_drake.vision.calibration_math import pose_error
    from dnnism_drake.vision.perception import camera_pose_in_base

    cfg = CollisionAvoidanceConfig(camera_pose_source="calibrated")
    cfg.validate()
    X = calibrated_camera_pose(cfg)
    X_true = np.asarray(camera_pose_in_base(cfg.camera, cfg.panda))
    e = pose_error(np.linalg.inv(X), np.linalg.inv(X_true))     # T_b^c errors, as E1 reports them
    assert e.translation_cm <= 1.0 and e.rotation_deg <= 1.0, e
