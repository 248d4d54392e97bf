"""Calibration renders (spec-ch10 §3.2 E1, §5.3 items 16/21, §5.4 T0/T1): one 160x120 scene."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN
from dnnism_drake.vision import camera_math
from dnnism_drake.vision.calibration_data import (CalibrationDatasetConfig, CalibrationScene, CalibrationSceneConfig,
                                                  DepthForegroundDetector, OracleRobotDetector, RobotDetector,
                                                  bbox_from_mask, box_iou, generate_dataset)
from dnnism_drake.vision.scene import FLOOR_LABEL

POSES = [([2.2, -0.3, 1.2], [0.0, 0.0, 0.45]),    # spec E1 example eye
         ([1.3, 1.6, 1.0], [0.05, -0.05, 0.5]),   # azimuth ~51 deg, low
         ([2.6, -1.2, 1.5], [0.0, 0.0, 0.4])]


@pytest.fixture(scope="module")
def scene():
    return CalibrationScene(CalibrationSceneConfig.ci())


@pytest.fixture(scope="module")
def renders(scene):
    return [scene.render(q, p, t, empty_depth=True) for q, (p, t) in zip(scene.config.q_hc, POSES)]


def test_oracle_box_is_tight_robot_label_box_and_contains_projected_tcp_and_base(scene, renders):
    det = OracleRobotDetector(scene.robot_labels)
    K = scene.render_intrinsics()
    for r, q in zip(renders, scene.config.q_hc):
        rows, cols = np.nonzero(np.isin(r["label"], scene.robot_labels))
        box = det.detect(r["rgb"], r["label"])
        assert box[:4] == (cols.min(), rows.min(), cols.max(), rows.max()) == r["bbox"]
        assert box[4] == 1.0
        assert 0 < box[0] and box[2] < scene.config.width - 1 and 0 < box[1] and box[3] < scene.config.height - 1
        scene.set_state(q, r["X_WC"])
        P_W = scene.frame_positions_W(["panda_link0", "panda_link4", "panda_link8"])
        P_C = camera_math.transform_points(np.linalg.inv(r["X_WC"]), P_W)
        uv = camera_math.project_points(P_C, *K)
        assert np.all(uv[:, 0] >= box[0] - 0.5) and np.all(uv[:, 0] <= box[2] + 0.5), (uv, box)
        assert np.all(uv[:, 1] >= box[1] - 0.5) and np.all(uv[:, 1] <= box[3] + 0.5), (uv, box)
        # The flange is near the top of the arm and the base at the bottom (camera above, up = +z).
        assert uv[2, 1] < uv[0, 1]
        assert uv[0, 1] > box[1] + 0.6 * (box[3] - box[1])
    assert OracleRobotDetector(scene.robot_labels).detect(None, np.full((4, 4), FLOOR_LABEL, np.int16)) is None


def test_returned_poses_match_camera_config_and_the_rendered_floor(scene, renders):
    fx, fy, cx, cy = scene.render_intrinsics()
    for r, (p, t) in zip(renders, POSES):
        X_WC = scene.config.camera_config(position=p, look_at=t).X_WC_matrix()
        np.testing.assert_allclose(r["X_WC"], X_WC, atol=1e-12)
        np.testing.assert_allclose(r["X_BC"], np.linalg.solve(scene.X_WB, X_WC), atol=1e-12)
        np.testing.assert_allclose(r["X_CB"] @ r["X_BC"], np.eye(4), atol=1e-12)
        # T_b^c maps base-frame points to camera-frame points: the base origin sits at p_b^c.
        np.testing.assert_allclose(r["X_CB"][:3, 3], np.linalg.inv(X_WC)[:3, 3], atol=1e-12)
        # The images were rendered from that pose: floor depths back-project onto z_W = 0.
        z = r["depth"].astype(float)
        floor = (r["label"] == FLOOR_LABEL) & np.isfinite(z) & (z > 0)
        v, u = np.nonzero(floor)
        P_C = np.column_stack([(u - cx) * z[v, u] / fx, (v - cy) * z[v, u] / fy, z[v, u]])
        P_W = camera_math.transform_points(r["X_WC"], P_C)
        assert floor.sum() > 1000
        assert np.max(np.abs(P_W[:, 2])) < 0.01, np.max(np.abs(P_W[:, 2]))


def test_depth_foreground_detector_matches_oracle(scene, renders):
    oracle = OracleRobotDetector(scene.robot_labels)
    ious = []
    for r in renders:
        det = DepthForegroundDetector(r["empty_depth"])
        assert isinstance(det, RobotDetector) and isinstance(oracle, RobotDetector)
        box = det.detect(r["rgb"], depth=r["depth"])
        ref = oracle.detect(r["rgb"], r["label"])
        assert box is not None and box_iou(box[:4], ref[:4]) >= 0.8, (box, ref)
        ious.append(box_iou(box[:4], ref[:4]))
        assert 0.5 < box[4] <= 1.0
        # The empty scene has no robot: no foreground at all.
        assert det.detect(depth=r["empty_depth"]) is None
    assert np.median(ious) >= 0.95, ious      # measured: 0.977, 1.0, 1.0
    assert box_iou((0, 0, 9, 9), (0, 0, 9, 9)) == 1.0
    assert box_iou((0, 0, 9, 9), (5, 0, 14, 9)) == pytest.approx(50 / 150)


def test_dataset_deterministic_per_seed_and_backgrounds_only_behind_robot(scene):
    cfg = CalibrationDatasetConfig.ci(num_samples=3, num_backgrounds=2, light_gain_range=[1.0, 1.0], light_tint=0.0)
    a = generate_dataset(cfg, scene=scene)
    b = generate_dataset(cfg, scene=scene)
    for key in ("rgb", "depth", "label", "bbox", "X_WC", "q", "backgrounds"):
        np.testing.assert_array_equal(a[key], b[key])
    c = generate_dataset(CalibrationDatasetConfig.ci(num_samples=2, num_backgrounds=2, seed=1), scene=scene)
    assert not np.allclose(a["X_WC"][:2], c["X_WC"])
    # Every sample draws its own camera pose.
    pos = a["X_WC"][:, :3, 3]
    assert min(np.linalg.norm(pos[i] - pos[j]) for i in range(3) for j in range(i)) > 1e-3
    # Sample i depends only on (seed, i).
    d = generate_dataset(CalibrationDatasetConfig.ci(num_samples=1, num_backgrounds=2, light_gain_range=[1.0, 1.0],
                                                     light_tint=0.0), scene=scene)
    np.testing.assert_array_equal(d["rgb"][0], a["rgb"][0])
    for i in range(3):
        m = a["robot_mask"][i]
        assert m.any() and (~m).any()
        np.testing.assert_array_equal(a["rgb"][i][m], a["rgb_clean"][i][m])
        np.testing.assert_array_equal(a["rgb"][i][~m], a["backgrounds"][a["background_index"][i]][~m])
        assert np.all(a["robot_only"][i][~m] == 0)
        assert tuple(a["bbox"][i]) == bbox_from_mask(m)
        assert np.all(a["q"][i] >= Q_MIN) and np.all(a["q"][i] <= Q_MAX)
        assert np.max(np.abs(a["q"][i] - np.asarray(cfg.scene.q_hc)[i % 3])) <= cfg.q_jitter_rad + 1e-12
    assert a["timing"]["render_ms_per_sample"] > 0


def test_relighting_changes_only_robot_pixels(scene):
    a = generate_dataset(CalibrationDatasetConfig.ci(num_samples=1, num_backgrounds=1, light_gain_range=[0.5, 0.5],
                                                     light_tint=0.0, composite_background=False), scene=scene)
    m = a["robot_mask"][0]
    np.testing.assert_array_equal(a["rgb"][0][~m], a["rgb_clean"][0][~m])
    expect = np.clip(a["rgb_clean"][0][m].astype(np.float32) * 0.5, 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(a["rgb"][0][m], expect)


def test_camera_pose_sampling_within_spec_ranges():
    cfg = CalibrationSceneConfig()
    rng = np.random.default_rng(3)
    P = np.array([cfg.sample_camera_pose(rng)[0] for _ in range(400)])
    d = np.hypot(P[:, 0], P[:, 1])
    az = np.degrees(np.arctan2(P[:, 1], P[:, 0]))
    assert 1.8 <= d.min() < 1.85 and 2.75 < d.max() <= 2.8
    assert 0.9 <= P[:, 2].min() < 0.95 and 1.45 < P[:, 2].max() <= 1.5
    assert -60 <= az.min() < -55 and 55 < az.max() <= 60


def test_configs_yaml_roundtrip_and_validation():
    cfg = CalibrationDatasetConfig.ci(seed=7)
    back = load_config(CalibrationDatasetConfig, data=dump_config(cfg))
    assert back == cfg
    assert CalibrationDatasetConfig().num_samples == 2400 and CalibrationDatasetConfig().num_backgrounds == 50
    fx, fy, cx, cy = CalibrationSceneConfig().intrinsics()
    assert (fx, fy, cx, cy) == (525.0, 525.0, 319.5, 239.5)
    assert CalibrationSceneConfig.ci().intrinsics() == (131.25, 131.25, 79.5, 59.5)
    CalibrationSceneConfig().validate()
    for q in CalibrationSceneConfig().q_hc:
        assert np.all(np.asarray(q) > Q_MIN) and np.all(np.asarray(q) < Q_MAX)
    bad_q = [[0.0, -math.pi / 4, 0.0, 0.0, 0.0, math.pi / 2, math.pi / 4]]   # joint 4 = 0 violates Table C.1
    with pytest.raises(ConfigError, match="q_hc"):
        CalibrationSceneConfig(q_hc=bad_q).validate()
    with pytest.raises(ConfigError, match="height_range_m"):
        CalibrationSceneConfig(height_range_m=[1.5, 0.9]).validate()
    with pytest.raises(ConfigError, match="num_samples"):
        CalibrationDatasetConfig(num_samples=0).validate()


def test_moved_base_gives_X_BC_relative_to_the_base():
    cfg = CalibrationSceneConfig.ci(base_xyz=[0.2, -0.1, 0.0], base_yaw=0.5, empty_scene_renderer=False)
    s = CalibrationScene(cfg)
    r = s.render(cfg.q_hc[0], [2.0, 0.5, 1.2], [0.2, -0.1, 0.45])
    c, sn = math.cos(0.5), math.sin(0.5)
    X_WB = np.array([[c, -sn, 0, 0.2], [sn, c, 0, -0.1], [0, 0, 1, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(s.X_WB, X_WB, atol=1e-12)
    np.testing.assert_allclose(r["X_BC"], np.linalg.inv(X_WB) @ r["X_WC"], atol=1e-12)
    np.testing.assert_allclose(r["X_CB"], np.linalg.inv(r["X_WC"]) @ X_WB, atol=1e-12)
    # The base origin projects (with T_b^c and the render intrinsics) inside the robot box.
    u, v = camera_math.project_points(r["X_CB"][:3, 3][None], *s.render_intrinsics())[0]
    b = r["bbox"]
    assert b[0] - 0.5 <= u <= b[2] + 0.5 and b[1] - 0.5 <= v <= b[3] + 0.5, (u, v, b)


def test_depth_foreground_detector_keeps_the_largest_blob():
    empty = np.full((60, 80), 3.0, np.float32)
    empty[:5] = np.inf                                  # invalid (too far) background rows
    depth = empty.copy()
    depth[10:40, 50:70] = 2.0                           # big blob: 30 x 20 px
    depth[45:52, 5:12] = 2.5                            # small blob: 7 x 7 px
    depth[20, 20] = 1.0                                 # one speckle pixel (removed by the opening)
    depth[2, 2] = 0.0                                   # invalid (too near) current pixel
    box = DepthForegroundDetector(empty, min_diff_m=0.02, open_px=3).detect(depth=depth)
    assert box[:4] == (50, 10, 69, 39)
    assert box[4] == pytest.approx(600 / 649)
    shallow = empty.copy()
    shallow[10:40, 50:70] = 2.99                        # 1 cm nearer: below the threshold
    assert DepthForegroundDetector(empty, min_diff_m=0.02).detect(depth=shallow) is None
