"""Perception numerics of Ch. 10 (vision/perception_math.py): no simulator.

The Kinect v1 depth model (§10.4), the digital twin's surface sampling, the obstacle set (10.8)
with the workspace crop, and the closest pair (10.9) against brute force.
"""

import math

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.panda import kinematics
from dnnism_drake.plants.panda.parameters import EE_YAW, Q_MAX, Q_MIN, Q_READY
from dnnism_drake.vision import perception_math as pm


def _noise(**kw):
    return pm.KinectNoiseConfig(**kw)


# ============================================================================ depth model
def test_quantization_step_matches_the_two_figures_of_section_10_4():
    c = _noise()
    # §10.4: about 1.5 mm at 0.5 m and 5 cm at 5 m; spec §2.1 lists 4.3 / 12.4 / 23 mm at 1 / 2 / 3 m.
    np.testing.assert_allclose(pm.quantization_step([0.5, 5.0], c), [1.5e-3, 0.05], rtol=2e-3)
    np.testing.assert_allclose(pm.quantization_step([1.0, 2.0, 3.0], c), [4.3e-3, 12.4e-3, 23e-3], rtol=0.02)


@pytest.mark.parametrize("z0", [0.5, 1.0, 2.0, 5.0])
def test_quantized_levels_are_s_of_z_apart(z0):
    c = _noise()
    s = float(pm.quantization_step(z0, c))
    z = np.linspace(z0 - 3 * s, z0 + 3 * s, 20001)
    q = pm.quantize_depth(z, c)
    levels = np.unique(np.round(q, 12))
    inner = levels[(levels > z0 - 2 * s) & (levels < z0 + 2 * s)]
    np.testing.assert_allclose(np.diff(inner), s, rtol=0.05)
    mid = 0.5 * (inner[1:] + inner[:-1])            # the local step, to first order in s/z
    np.testing.assert_allclose(np.diff(inner), pm.quantization_step(mid, c), rtol=2e-3)
    # Rounding to the nearest level: the error is at most half a local step (s varies by
    # ~0.3 % across one step at 0.5 m, hence the margin).
    assert np.max(np.abs(q - z) / pm.quantization_step(z, c)) <= 0.505


def test_axial_noise_std_grows_with_z_squared():
    c = _noise(quantize=False, edge_dropout_prob=0.0, seed=4)
    depths = np.array([1.0, 2.0, 3.0, 4.0])
    std, mean = [], []
    for k, z in enumerate(depths):
        img = np.full((200, 200), z)
        e = pm.kinect_noise(img, c, k).astype(float) - z
        std.append(e.std())
        mean.append(e.mean())
    std = np.array(std)
    sigma = pm.axial_sigma(depths, c)
    np.testing.assert_allclose(std, sigma, rtol=0.03)          # 40 000 samples: ~0.4 % sampling error
    np.testing.assert_allclose(mean, 0.0, atol=3 * sigma.max() / 200)
    # Nguyen et al.: 0.0012 + 0.0019 (z - 0.4)^2, a parabola in z: fit it back from the samples.
    a2, a1, a0 = np.polyfit(depths - 0.4, std, 2)
    assert a2 == pytest.approx(0.0019, rel=0.1) and abs(a1) < 1e-3 and a0 == pytest.approx(0.0012, abs=5e-4)
    assert std[3] / std[1] == pytest.approx(sigma[3] / sigma[1], rel=0.05) and std[3] / std[1] > 3.5


def test_noise_is_deterministic_per_seed_and_frame():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.8, 4.0, (60, 80)).astype(np.float32)
    c = _noise(seed=7)
    a = pm.kinect_noise(depth, c, 5)
    for k in range(5):                               # other frames drawn in between change nothing
        pm.kinect_noise(depth, c, k)
    np.testing.assert_array_equal(pm.kinect_noise(depth, c, 5), a)
    assert not np.array_equal(pm.kinect_noise(depth, c, 6), a)
    assert not np.array_equal(pm.kinect_noise(depth, _noise(seed=8), 5), a)
    assert a.dtype == np.float32 and a.shape == depth.shape
    np.testing.assert_array_equal(pm.kinect_noise(depth, _noise(enabled=False), 5), depth)
    with pytest.raises(ConfigError, match="frame_index"):
        pm.kinect_noise(depth, c, -1)


def test_invalid_pixels_stay_invalid():
    depth = np.full((10, 12), 2.0, dtype=np.float32)
    depth[0, :] = np.inf          # too far
    depth[:, 0] = 0.0             # too near
    out = pm.kinect_noise(depth, _noise(edge_dropout_prob=0.0), 0)
    assert np.all(np.isinf(out[0, 1:])) and np.all(out[:, 0] == 0.0)
    assert np.all(np.isfinite(out[1:, 1:])) and np.all(out[1:, 1:] > 1.9)


def _step_image():
    """A 1.5 m square in front of a 3 m wall: the edge is the square's outline."""
    depth = np.full((40, 50), 3.0)
    depth[10:30, 15:35] = 1.5
    return depth


def test_depth_edges_mark_both_sides_of_a_discontinuity():
    depth = _step_image()
    e = pm.depth_edges(depth, 0.05, 1)
    sq = np.zeros(depth.shape, bool)
    sq[10:30, 15:35] = True
    inner_ring = sq & ~np.pad(sq[1:-1, 1:-1] & sq[2:, 1:-1] & sq[:-2, 1:-1] & sq[1:-1, 2:] & sq[1:-1, :-2],
                              1)
    outer_ring = ~sq & (np.roll(sq, 1, 0) | np.roll(sq, -1, 0) | np.roll(sq, 1, 1) | np.roll(sq, -1, 1))
    np.testing.assert_array_equal(e, inner_ring | outer_ring)
    assert inner_ring.sum() == 2 * (20 + 20) - 4 and not e[20, 25] and not e[2, 2]
    # Width 2 adds one ring on each side; a gentle slope (2 % per pixel) is no edge.
    assert pm.depth_edges(depth, 0.05, 2).sum() > e.sum() + 150
    ramp = 2.0 * 1.02 ** np.arange(50)[None, :].repeat(40, 0)
    assert not pm.depth_edges(ramp, 0.05, 1).any()
    # Next to an invalid pixel (the sky, a dropout) is an edge too.
    hole = np.full((5, 5), 2.0)
    hole[2, 2] = np.inf
    np.testing.assert_array_equal(np.argwhere(pm.depth_edges(hole, 0.05, 1)), [[1, 2], [2, 1], [2, 3], [3, 2]])


def test_dropouts_hit_edges_only_at_the_configured_rate():
    depth = _step_image()
    edges = pm.depth_edges(depth, 0.05, 1)
    fracs = []
    for k in range(20):
        out = pm.kinect_noise(depth, _noise(seed=1), k)
        dropped = out == 0.0
        assert not np.any(dropped & ~edges)
        fracs.append(dropped[edges].mean())
    assert np.mean(fracs) == pytest.approx(0.5, abs=0.04)
    out = pm.kinect_noise(depth, _noise(edge_dropout_prob=1.0, dropout_prob=0.1), 0)
    assert np.all(out[edges] == 0.0)
    assert (out[~edges] == 0.0).mean() == pytest.approx(0.1, abs=0.03)


def test_noise_config_validation():
    for kw, field in ((dict(step_exponent=0.0), "step_exponent"), (dict(edge_dropout_prob=1.5), "edge_dropout_prob"),
                      (dict(edge_width_px=0), "edge_width_px"), (dict(seed=-1), "seed"),
                      (dict(sigma_const_m=-1e-3), "sigma_const_m")):
        with pytest.raises(ConfigError, match=field):
            _noise(**kw).validate()


# ============================================================================ twin sampling
SHAPES = [("sphere", (0.07,)), ("cylinder", (0.06, 0.14)), ("capsule", (0.05, 0.2)), ("box", (0.3, 0.22, 0.012))]


@pytest.mark.parametrize("kind,dims", SHAPES)
def test_twin_samples_lie_on_the_surface_at_the_requested_density(kind, dims):
    h = 0.01
    P = pm.sample_shape_surface(kind, dims, h, np.random.default_rng(0), 1.0)
    np.testing.assert_allclose(pm.shape_signed_distance(P, kind, dims), 0.0, atol=1e-12)
    # Area-weighted count: one sample per cell of side <= h (rounding up per row/ring/band).
    ratio = P.shape[0] / (pm.shape_area(kind, dims) / h ** 2)
    assert 1.0 <= ratio <= 1.7, ratio
    # Covering radius: every surface point lies within a cell diagonal sqrt(2) h of a sample.
    ref = pm.sample_shape_surface(kind, dims, h / 6, None, 0.0)
    from scipy.spatial import cKDTree
    d, _ = cKDTree(P).query(ref)
    assert d.max() <= math.sqrt(2) * h
    assert np.median(d) < 0.5 * h


def test_twin_sampling_is_uniform_in_area():
    h = 0.005
    r = 0.1
    P = pm.sample_shape_surface("sphere", (r,), h, np.random.default_rng(1), 1.0)
    # A polar cap z > r/2 has a quarter of the sphere's area (Archimedes).
    assert np.mean(P[:, 2] > 0.5 * r) == pytest.approx(0.25, abs=0.01)
    C = pm.sample_shape_surface("capsule", (0.05, 0.2), h, np.random.default_rng(2), 1.0)
    side = np.abs(C[:, 2]) <= 0.1
    assert side.mean() == pytest.approx(0.2 / (0.2 + 2 * 0.05), abs=0.02)   # 2 pi r L / (2 pi r L + 4 pi r^2)
    B = pm.sample_shape_surface("box", (0.3, 0.1, 0.05), h, np.random.default_rng(3), 1.0)
    top = np.isclose(B[:, 2], 0.025)
    assert top.mean() == pytest.approx(0.3 * 0.1 / (2 * (0.03 + 0.005 + 0.015)), abs=0.01)


def test_twin_sampling_is_seeded():
    a = pm.sample_shape_surface("capsule", (0.05, 0.2), 0.01, np.random.default_rng(5), 1.0)
    b = pm.sample_shape_surface("capsule", (0.05, 0.2), 0.01, np.random.default_rng(5), 1.0)
    c = pm.sample_shape_surface("capsule", (0.05, 0.2), 0.01, np.random.default_rng(6), 1.0)
    np.testing.assert_array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)
    t1, t2 = pm.panda_twin(seed=3), pm.panda_twin(seed=3)
    np.testing.assert_array_equal(t1.points_local, t2.points_local)
    with pytest.raises(ConfigError, match="kind"):
        pm.sample_shape_surface("cone", (0.1,), 0.01)


def test_panda_twin_links_culling_and_posing():
    twin = pm.panda_twin()
    assert twin.link_names == list(pm.PANDA_LINK_NAMES) and twin.num_links == 9
    counts = np.bincount(twin.labels, minlength=9)
    assert np.all(counts > 100), counts
    assert np.all(np.diff(twin.labels) >= 0)     # grouped by link
    # No sample lies deeper than 2 mm inside another primitive of its own link.
    for s in twin.shapes:
        P = twin.points_local[twin.labels == s.link]
        T = s.X_LG
        local = (P - T[:3, 3]) @ T[:3, :3]
        assert pm.shape_signed_distance(local, s.kind, s.dims).min() >= -2e-3 - 1e-12
    # Posing: R^b = X_BL P_l per link.
    q = np.random.default_rng(0).uniform(Q_MIN, Q_MAX)
    X = pm.panda_link_transforms(q)
    cloud = twin.pose(X)
    for k in (0, 4, 8):
        P = twin.points_local[twin.labels == k]
        np.testing.assert_allclose(cloud.points[cloud.labels == k], P @ X[k][:3, :3].T + X[k][:3, 3], atol=1e-12)
    np.testing.assert_array_equal(cloud.points_local, twin.points_local)
    with pytest.raises(ConfigError, match="link transforms"):
        twin.pose(X[:5])


def test_panda_link_transforms_are_the_dh_chain():
    q = np.random.default_rng(1).uniform(Q_MIN, Q_MAX)
    X = pm.panda_link_transforms(q, hand=True)
    assert len(X) == 10
    np.testing.assert_array_equal(X[0], np.eye(4))
    for a, b in zip(X[1:9], kinematics.forward_kinematics(q)):
        np.testing.assert_allclose(a, b, atol=1e-15)
    np.testing.assert_allclose(X[9][:3, :3], X[8][:3, :3] @ kinematics.rot_z(EE_YAW), atol=1e-15)
    names, shapes = pm.panda_twin_shapes(hand=True)
    assert names[9] == "panda_hand" and any(s.link == 9 for s in shapes)
    _, coll = pm.panda_twin_shapes(which="collision")
    assert 0 < len(coll) < len(pm.panda_twin_shapes()[1])


# ============================================================================ obstacle extraction
def _cfg(**kw):
    base = dict(dbscan=False, voxel_size_m=0.0, noise=pm.KinectNoiseConfig(enabled=False))
    base.update(kw)
    return pm.ObstacleCloudConfig(**base)


def _sphere_twin(c=(0.0, 0.0, 0.5), r=0.1, h=0.005):
    return pm.sample_shape_surface("sphere", (r,), h, np.random.default_rng(0), 1.0) + np.asarray(c)


def test_extraction_removes_exactly_the_points_within_r_f_of_the_twin():
    R = _sphere_twin()
    rng = np.random.default_rng(2)
    dirs = rng.normal(size=(4000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radii = rng.uniform(0.1, 0.2, 4000)                      # 0 .. 10 cm off the sphere's surface
    K = np.array([0.0, 0.0, 0.5]) + dirs * radii[:, None]
    ex = pm.extract_obstacles(K, np.eye(4), R, _cfg())
    d_out = cdist(ex.points, R).min(axis=1)
    assert np.all(d_out >= 0.03)
    d_all = cdist(K, R).min(axis=1)
    assert ex.points.shape[0] == np.count_nonzero(d_all >= 0.03)   # nothing beyond r_f was lost
    # Points 2 cm off the surface are always removed, 4 cm off always kept (twin spacing 5 mm).
    assert np.all(radii[d_all >= 0.03] > 0.1 + 0.025) and np.all(d_all[radii > 0.14] >= 0.03)
    assert ex.counts["filtered"] == ex.points.shape[0]
    # The manipulation volume M^b is removed like the robot.
    M = np.array([[0.0, 0.0, 0.5 + 0.18]])
    ex_m = pm.extract_obstacles(K, np.eye(4), R, _cfg(), manipulation_points_B=M)
    assert np.all(np.linalg.norm(ex_m.points - M, axis=1) >= 0.03) and ex_m.points.shape[0] < ex.points.shape[0]


def test_crop_removes_the_floor_and_far_points():
    rng = np.random.default_rng(3)
    floor = np.column_stack([rng.uniform(-2, 2, 3000), rng.uniform(-2, 2, 3000), rng.normal(0.0, 0.01, 3000)])
    body = np.column_stack([rng.uniform(0.4, 0.6, 500), rng.uniform(-0.6, -0.4, 500), rng.uniform(0.1, 1.7, 500)])
    wall = np.column_stack([np.full(200, 2.0), rng.uniform(-1, 1, 200), rng.uniform(0.1, 2.0, 200)])
    P = np.vstack([floor, body, wall])
    cfg = _cfg()
    keep = pm.crop_mask(P, cfg)
    assert not keep[:3000].any() and keep[3000:3500].all() and not keep[3500:].any()
    # The box crop cuts further; the radial crop can be switched off.
    box = pm.crop_mask(P, _cfg(crop_box_min=[0.0, -1.0, 0.0], crop_box_max=[1.0, 0.0, 1.0]))
    np.testing.assert_array_equal(box[3000:3500], body[:, 2] < 1.0)
    assert pm.crop_mask(P, _cfg(crop_radius_m=0.0))[3500:].all()


def test_extraction_uses_the_camera_pose_base_from_camera():
    # A camera 2 m in front of the base (+x), looking back along -x (z_C = -x_B), 1 m high.
    R_BC = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    X_BC = np.eye(4)
    X_BC[:3, :3], X_BC[:3, 3] = R_BC, [2.0, 0.0, 1.0]
    p_B = np.array([[0.5, 0.2, 0.8], [0.3, -0.4, 0.3]])
    p_C = (p_B - X_BC[:3, 3]) @ R_BC                 # X_CB p_B
    ex = pm.extract_obstacles(p_C, X_BC, np.zeros((0, 3)), _cfg())
    np.testing.assert_allclose(ex.points, p_B, atol=1e-12)
    # The inverse pose (X_CB for X_BC) puts them half a metre and more away.
    wrong = pm.extract_obstacles(p_C, pm.invert_transform(X_BC), np.zeros((0, 3)), _cfg(crop_z_max_m=10.0)).points
    assert wrong.shape == (2, 3) and np.all(np.linalg.norm(wrong - p_B, axis=1) > 0.5)


def test_voxel_downsample_gives_one_centroid_per_voxel():
    rng = np.random.default_rng(4)
    P = rng.uniform(0.0, 0.05, (5000, 3))
    V = pm.voxel_downsample(P, 0.01)
    assert V.shape == (125, 3)
    key = np.floor(P / 0.01).astype(int)
    for k in ([0, 0, 0], [4, 2, 1]):
        sel = np.all(key == k, axis=1)
        assert np.any(np.all(np.isclose(V, P[sel].mean(axis=0), atol=1e-12), axis=1))
    # open3d anchors its grid at the cloud's lower corner: the 5 cm cube spans 5 or 6 voxels per axis.
    assert 125 <= pm.voxel_downsample(P, 0.01, "open3d").shape[0] <= 216
    np.testing.assert_array_equal(pm.voxel_downsample(P, 0.0), P)
    assert pm.voxel_downsample(np.zeros((0, 3)), 0.01).shape == (0, 3)


def test_dbscan_drops_isolated_points_and_keeps_a_surface():
    rng = np.random.default_rng(5)
    g = np.arange(0.0, 0.2, 0.01)
    patch = np.array([[x, y, 0.5] for x in g for y in g]) + rng.normal(0, 0.003, (400, 3))
    stray = rng.uniform(-1, 1, (10, 3)) + np.array([0.0, 0.0, 2.0])
    keep = pm.remove_small_clusters(np.vstack([patch, stray]), 0.03, 8)
    assert keep[:400].all() and not keep[400:].any()


def test_plane_removal_removes_a_table_and_keeps_a_person():
    rng = np.random.default_rng(6)
    table = np.column_stack([rng.uniform(0, 1, 4000), rng.uniform(0, 1, 4000), np.full(4000, 0.7)])
    arm = np.column_stack([rng.normal(0.5, 0.03, 300), rng.normal(0.5, 0.03, 300), rng.uniform(0.8, 1.1, 300)])
    keep = pm.remove_plane(np.vstack([table, arm]), _cfg(plane_removal=True))
    assert not keep[:4000].any() and keep[4000:].all()
    assert pm.remove_plane(arm, _cfg(plane_removal=True)).all()      # too few inliers: no plane


# ============================================================================ closest pair
def _robot(n, rng, links=4):
    P = rng.uniform(-0.5, 0.5, (n, 3))
    labels = rng.integers(0, links, n)
    return pm.RobotCloud(points=P, labels=labels, points_local=P - labels[:, None] * 0.1)


@pytest.mark.parametrize("n_robot,n_obs", [(3000, 40), (50, 2000), (500, 500), (1, 1)])
def test_nearest_pair_equals_brute_force(n_robot, n_obs):
    rng = np.random.default_rng(n_robot + n_obs)
    robot = _robot(n_robot, rng)
    O = rng.uniform(-0.5, 0.5, (n_obs, 3)) + np.array([0.9, 0.0, 0.0])
    pair = pm.nearest_pair(robot, O, excluded_links=())
    D = cdist(robot.points, O)
    i, j = np.unravel_index(np.argmin(D), D.shape)
    assert pair.valid and pair.distance == pytest.approx(D[i, j], abs=1e-12)
    np.testing.assert_array_equal(pair.p_robot, robot.points[i])
    np.testing.assert_array_equal(pair.p_obstacle, O[j])
    assert pair.link == robot.labels[i] and (pair.robot_index, pair.obstacle_index) == (i, j)
    np.testing.assert_array_equal(pair.p_robot_local, robot.points_local[i])


def test_nearest_pair_excludes_link_0_by_default():
    rng = np.random.default_rng(7)
    robot = _robot(2000, rng)
    base = np.flatnonzero(robot.labels == 0)[0]
    O = robot.points[base][None, :] + np.array([[0.0, 0.0, 1e-3]])   # touching a base point
    assert pm.nearest_pair(robot, O, excluded_links=()).link == 0
    pair = pm.nearest_pair(robot, O)
    others = robot.labels != 0
    D = np.linalg.norm(robot.points[others] - O[0], axis=1)
    assert pair.link != 0 and pair.distance == pytest.approx(D.min(), abs=1e-12)


def test_nearest_pair_empty_sets_and_bound():
    rng = np.random.default_rng(8)
    robot = _robot(300, rng)
    none = pm.nearest_pair(robot, np.zeros((0, 3)))
    assert not none.valid and none.distance == math.inf and none.link == -1
    np.testing.assert_array_equal(none.p_robot, np.zeros(3))
    only_base = pm.RobotCloud(robot.points, np.zeros(300, dtype=int), robot.points_local)
    assert not pm.nearest_pair(only_base, rng.uniform(size=(5, 3))).valid
    far = rng.uniform(size=(5, 3)) + 3.0
    d_true = cdist(robot.points[robot.labels != 0], far).min()
    assert not pm.nearest_pair(robot, far, max_distance=1.0).valid
    assert pm.nearest_pair(robot, far, max_distance=d_true + 0.1).distance == pytest.approx(d_true)
    assert pm.nearest_pair(pm.RobotCloud.empty(), far).valid is False


# ============================================================================ config
def test_obstacle_config_validation():
    pm.ObstacleCloudConfig().validate()
    bad = [(dict(filter_radius_m=0.0), "filter_radius_m"), (dict(voxel_method="pcl"), "voxel_method"),
           (dict(crop_z_min_m=3.0), "crop_z_min_m"), (dict(crop_box_min=[0, 0, 0]), "crop_box"),
           (dict(crop_box_min=[0, 0, 0], crop_box_max=[1, -1, 1]), "crop_box_min"),
           (dict(twin_spacing_m=0.03), "twin_spacing_m"), (dict(excluded_links=[-1]), "excluded_links"),
           (dict(dbscan_min_points=0), "dbscan_min_points"), (dict(twin_jitter=2.0), "twin_jitter"),
           (dict(noise=pm.KinectNoiseConfig(edge_dropout_prob=-0.1)), "noise.edge_dropout_prob")]
    for kw, field in bad:
        with pytest.raises(ConfigError, match=field):
            pm.ObstacleCloudConfig(**kw).validate()


def test_dissertation_numbers_are_the_defaults():
    c = pm.ObstacleCloudConfig()
    assert (c.filter_radius_m, c.voxel_size_m, c.twin_spacing_m, c.excluded_links) == (0.03, 0.01, 0.01, [0])
    assert c.noise.enabled and (c.noise.step_ref_m, c.noise.step_ref_depth_m) == (1.5e-3, 0.5)
    assert Q_READY.shape == (7,)
