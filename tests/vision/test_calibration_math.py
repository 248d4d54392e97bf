"""Tests of the markerless HE-calibration maths (§10.2, (10.4)-(10.7), Table 10.1, Fig. 10.5)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dnnism_drake.errors import ConfigError
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision.camera_math import look_at_rotation, project_points

FX, FY, CX, CY = 525.0, 530.0, 319.5, 239.5
Q_READY = [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]


# ------------------------------------------------------------------------------------ (10.5)
def test_position_first_guess_back_projects_a_known_point():
    p = np.array([0.31, -0.12, 2.4])
    u, v = project_points(p[None], FX, FY, CX, CY)[0]
    box = (u - 40.0, v - 180.0, u + 40.0, v)  # bottom centre at the projection of p
    np.testing.assert_allclose(cm.position_first_guess(box, FX, FY, CX, CY, p[2]), p, atol=1e-12)
    box_c = (u - 40.0, v - 90.0, u + 40.0, v + 90.0)  # centre at the projection of p
    np.testing.assert_allclose(cm.position_first_guess(box_c, FX, FY, CX, CY, p[2], reference_point="center"), p,
                               atol=1e-12)
    # hand computation with an offset: u_ref = 100 + 5, v_ref = 300 - 2
    got = cm.position_first_guess((60.0, 100.0, 140.0, 300.0), FX, FY, CX, CY, 2.0, offset_px=(5.0, -2.0))
    np.testing.assert_allclose(got, [(105.0 - CX) * 2.0 / FX, (298.0 - CY) * 2.0 / FY, 2.0], atol=1e-12)
    with pytest.raises(ConfigError, match="box"):
        cm.position_first_guess((10.0, 10.0, 5.0, 20.0), FX, FY, CX, CY, 2.0)
    with pytest.raises(ConfigError, match="z_hat"):
        cm.position_first_guess(box, FX, FY, CX, CY, 0.0)


def test_depth_lookup_table_recovers_the_base_origin_with_offsets():
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-0.4, 0.4, 20), rng.uniform(0.1, 0.5, 20), rng.uniform(1.6, 3.0, 20)])
    uv = project_points(P, FX, FY, CX, CY)
    h = FY * 1.0 / P[:, 2]  # box height of a 1 m robot
    # the base origin is 12 px above the box bottom and 7 px right of its centre (base-radius bias)
    boxes = np.column_stack([uv[:, 0] - 7 - 0.3 * h, uv[:, 1] + 12 - h, uv[:, 0] - 7 + 0.3 * h, uv[:, 1] + 12])
    lt = cm.DepthLookupTable.from_projections(boxes, P, FX, FY, CX, CY)
    np.testing.assert_allclose(lt.offsets, np.tile([7.0, -12.0], (20, 1)), atol=1e-9)
    for j in (0, 7, 19):
        np.testing.assert_allclose(lt.first_guess(boxes[j], FX, FY, CX, CY), P[j], atol=1e-12)
        bad = lt.first_guess(boxes[j], FX, FY, CX, CY, cm.PositionGuessConfig(use_offsets=False))
        assert np.linalg.norm(bad - P[j]) > 0.01
    # inverse-distance weighting over k = 2 (hand computation)
    lt2 = cm.DepthLookupTable([[0, 0, 10, 10], [0, 0, 20, 20]], [1.0, 3.0])
    z, off = lt2.query([0, 0, 12, 12], k=2)  # distances 2 sqrt2 and 8 sqrt2 -> weights 0.8, 0.2
    assert z == pytest.approx(0.8 * 1.0 + 0.2 * 3.0, abs=1e-12)
    np.testing.assert_array_equal(off, [0.0, 0.0])
    assert lt2.query([0, 0, 16, 16])[0] == 3.0


# ------------------------------------------------------------------------------------ (10.6)-(10.7)
def test_euler_convention_is_the_product_of_elementary_rotations():
    a = np.array([0.3, -0.7, 1.1])
    Rx = np.array([[1, 0, 0], [0, math.cos(a[0]), -math.sin(a[0])], [0, math.sin(a[0]), math.cos(a[0])]])
    Ry = np.array([[math.cos(a[1]), 0, math.sin(a[1])], [0, 1, 0], [-math.sin(a[1]), 0, math.cos(a[1])]])
    Rz = np.array([[math.cos(a[2]), -math.sin(a[2]), 0], [math.sin(a[2]), math.cos(a[2]), 0], [0, 0, 1]])
    np.testing.assert_allclose(cm.euler_to_matrix(a, "xyz"), Rx @ Ry @ Rz, atol=1e-14)
    Rz0 = cm.elementary_rotation("z", a[0])
    np.testing.assert_allclose(cm.euler_to_matrix(a, "zyz"), Rz0 @ Ry @ Rz, atol=1e-14)
    for conv in ("xyz", "zyz", "zyx"):
        np.testing.assert_allclose(cm.euler_to_matrix(cm.matrix_to_euler(cm.euler_to_matrix(a, conv), conv), conv),
                                   cm.euler_to_matrix(a, conv), atol=1e-12)
    with pytest.raises(ConfigError, match="convention"):
        cm.euler_to_matrix(a, "xxz")


def _grid_and_latents(rng, latent_dim=16):
    angles = cm.euler_grid(np.radians([-10, 0, 10, 20]), np.radians([-20, 0, 20]), np.radians(np.arange(0, 360, 30)))
    centres = rng.normal(size=(len(angles), latent_dim))  # one well-separated latent per grid cell
    return angles, centres


def test_orientation_table_recovers_the_grid_orientation_of_noisy_latents():
    rng = np.random.default_rng(0)
    angles, centres = _grid_and_latents(rng)
    assert angles.shape == (144, 3)  # k = 144 of §10.2.2
    cells = np.repeat(np.arange(144), 10)  # 10 renders per cell, as in §10.2.2
    train = centres[cells] + 0.15 * rng.normal(size=(cells.size, centres.shape[1]))
    lt = cm.OrientationLookupTable.build(train, cells, angles, convention="xyz")
    assert len(lt) == 144
    np.testing.assert_allclose(lt.latents[5], train[cells == 5].mean(axis=0), atol=1e-12)
    test_cells = rng.integers(0, 144, size=200)
    hits = 0
    for j in test_cells:
        a, R = lt.query(centres[j] + 0.15 * rng.normal(size=centres.shape[1]))
        hits += bool(np.allclose(a, angles[j]))
        np.testing.assert_allclose(R, cm.euler_to_matrix(a, "xyz"), atol=1e-14)
    assert hits == 200
    # the convention parameter is used when reading the table
    lt_zyz = cm.OrientationLookupTable(lt.latents, angles, convention="zyz")
    np.testing.assert_allclose(lt_zyz.query(centres[40])[1], cm.euler_to_matrix(angles[40], "zyz"), atol=1e-14)
    with pytest.raises(ConfigError, match="no training crop"):
        cm.OrientationLookupTable.build(train[:50], cells[:50], angles)


def test_rotation_mean_and_vote_pick_the_consistent_majority():
    Rz = lambda d: cm.elementary_rotation("z", math.radians(d))  # noqa: E731
    np.testing.assert_allclose(cm.rotation_mean([Rz(20), Rz(-20)]), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cm.rotation_mean([Rz(10), Rz(30)]), Rz(20), atol=1e-12)
    base = cm.euler_to_matrix([0.4, -0.2, 1.3])
    R1 = base
    R2 = base @ cm.elementary_rotation("x", math.radians(4.0))
    R3 = base @ cm.elementary_rotation("y", math.radians(150.0))  # the symmetric mis-prediction
    for order in ([0, 1, 2], [2, 0, 1], [1, 2, 0]):
        Rs = [[R1, R2, R3][i] for i in order]
        v = cm.vote_rotations(Rs, math.radians(10.0))
        assert v.majority
        assert sorted(order[i] for i in v.members) == [0, 1]
        assert math.degrees(cm.rotation_angle(v.rotation, R1)) == pytest.approx(2.0, abs=1e-6)
        assert math.degrees(cm.rotation_angle(v.rotation, R2)) == pytest.approx(2.0, abs=1e-6)
    # no two agree: the average of all predictions
    v = cm.vote_rotations([Rz(0), Rz(40), Rz(80)], math.radians(10.0))
    assert not v.majority and v.members == [0, 1, 2]
    np.testing.assert_allclose(v.rotation, Rz(40), atol=1e-12)
    # a tie between two agreeing pairs: the average of all
    v = cm.vote_rotations([Rz(0), Rz(5), Rz(60), Rz(65)], math.radians(10.0))
    assert not v.majority
    np.testing.assert_allclose(v.rotation, Rz(32.5), atol=1e-12)


# ------------------------------------------------------------------------------------ encoder
def _images(rng, n=60, side=16):
    # low-rank "renders" plus noise, uint8
    basis = rng.uniform(0, 1, size=(6, side, side, 3))
    w = rng.uniform(0, 1, size=(n, 6))
    X = np.einsum("nk,khwc->nhwc", w, basis) / 3.0 + 0.05 * rng.uniform(size=(n, side, side, 3))
    return np.clip(np.round(255 * X), 0, 255).astype(np.uint8)


def test_pca_encoder_is_orthonormal_and_reconstructs_better_with_more_components():
    rng = np.random.default_rng(1)
    imgs = _images(rng)
    X = imgs.reshape(len(imgs), -1) / 255.0
    s_all = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    errors = []
    for L in (1, 3, 6, 12, 30, 60):
        enc = cm.PcaEncoder(L).fit(imgs)
        assert isinstance(enc, cm.Encoder)
        W = enc.components
        np.testing.assert_allclose(W @ W.T, np.eye(L), atol=1e-12)
        Z = enc.encode_batch(imgs)
        assert Z.shape == (60, L)
        np.testing.assert_allclose(enc.encode(imgs[7]), Z[7], atol=1e-12)
        err = float(np.sum((enc.decode(Z).reshape(60, -1) - X) ** 2))
        # Eckart-Young: the residual is the energy of the discarded singular values
        assert err == pytest.approx(float(np.sum(s_all[L:] ** 2)), rel=1e-9, abs=1e-9)
        errors.append(err)
    assert all(a > b for a, b in zip(errors, errors[1:-1]))
    assert errors[-1] < 1e-18 * 60 + 1e-12  # L = N: exact
    assert errors[0] > 10 * errors[3]
    with pytest.raises(ConfigError, match="latent_dim"):
        cm.PcaEncoder(61).fit(imgs)


def test_crop_box_pads_to_a_square_and_resizes():
    img = np.zeros((480, 640, 3), dtype=np.uint8)
    img[100:200, 300:400] = 200  # a 100 x 100 block
    c = cm.crop_box(img, (300, 100, 400, 200), size=128, margin=0.0)
    assert c.shape == (128, 128, 3) and c.dtype == np.uint8
    assert np.all(c == 200)
    # a 50-wide, 100-high box is padded to a 100 x 100 square about its centre
    img2 = np.zeros((480, 640), dtype=np.uint8)
    img2[100:200, 325:375] = 255
    c2 = cm.crop_box(img2, (325, 100, 375, 200), size=100, margin=0.0)
    assert c2.shape == (100, 100)
    assert np.all(c2[:, 25:75] == 255) and np.all(c2[:, :25] == 0) and np.all(c2[:, 75:] == 0)
    # a box at the image corner: the part outside the image is zero
    c3 = cm.crop_box(np.full((480, 640), 9, np.uint8), (-50, -50, 50, 50), size=100, margin=0.0)
    assert c3.shape == (100, 100) and np.all(c3[:50, :] == 0) and np.all(c3[50:, 50:] == 9)


# ------------------------------------------------------------------------------------ ICP §10.2.3
@pytest.fixture(scope="module")
def panda_clouds():
    from dnnism_drake.vision import perception_math as pm

    X = pm.panda_link_transforms(Q_READY)
    model_B = pm.panda_twin(spacing=0.01, seed=0).pose(X).points
    scene_B = pm.panda_twin(spacing=0.01, seed=1).pose(X).points  # other samples of the same surface
    eye = np.array([2.2, -0.3, 1.2])
    T_true = np.linalg.inv(cm.make_transform(look_at_rotation(eye, [0.0, 0.0, 0.45]), eye))  # T_b^c = X_CB
    scene_C = scene_B @ T_true[:3, :3].T + T_true[:3, 3]
    return model_B, scene_C, T_true


def _perturb(T, dp_m, da_deg, seed):
    rng = np.random.default_rng(seed)
    ax = rng.normal(size=3)
    d = rng.normal(size=3)
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(math.radians(da_deg) * ax / np.linalg.norm(ax)).as_matrix() @ T[:3, :3]
    out[:3, 3] += dp_m * d / np.linalg.norm(d)
    return out


def test_icp_recovers_the_transform_from_inside_the_basin(panda_clouds):
    model_B, scene_C, T_true = panda_clouds
    for seed in (0, 1):
        T0 = _perturb(T_true, 0.03, 5.0, seed)
        e0 = cm.pose_error(T0, T_true)
        assert e0.translation_cm == pytest.approx(3.0) and e0.rotation_deg == pytest.approx(5.0)
        r = cm.icp_refine(scene_C, model_B, T0)
        e = cm.pose_error(r.T, T_true)
        assert e.translation_cm < 0.1 and e.rotation_deg < 0.1, e  # < 1 mm, < 0.1°
        assert r.fitness > 0.99 and r.inlier_rmse_m < 0.006
        assert [s.max_correspondence_m for s in r.stages] == [0.05, 0.02, 0.01]
        np.testing.assert_allclose(r.T[:3, :3] @ r.T[:3, :3].T, np.eye(3), atol=1e-9)
    r2 = cm.icp_refine(scene_C, model_B, T0)
    np.testing.assert_allclose(r2.T, r.T, rtol=0, atol=1e-12)  # deterministic (to OpenMP summation order)


def test_icp_from_far_outside_the_basin_does_not_converge(panda_clouds):
    model_B, scene_C, T_true = panda_clouds
    for dp, da in ((0.3, 60.0), (0.5, 90.0)):
        r = cm.icp_refine(scene_C, model_B, _perturb(T_true, dp, da, 2))
        e = cm.pose_error(r.T, T_true)
        assert e.translation_cm > 5.0 or e.rotation_deg > 10.0
        assert r.fitness < 0.9  # and it says so


# ------------------------------------------------------------------------------------ errors, configs
def test_pose_error_against_hand_computations():
    T_true = cm.make_transform(np.eye(3), [1.0, 2.0, 3.0])
    T_est = cm.make_transform(cm.elementary_rotation("z", math.radians(30.0)), [1.03, 2.04, 3.0])
    e = cm.pose_error(T_est, T_true)
    assert e.translation_cm == pytest.approx(5.0, abs=1e-12)
    assert e.rotation_deg == pytest.approx(30.0, abs=1e-9)
    R = cm.euler_to_matrix([0.2, 0.5, -0.3])
    e2 = cm.pose_error(cm.make_transform(R @ cm.elementary_rotation("y", 0.25), [0, 0, 0]),
                       cm.make_transform(R, [0, 0, 0]))
    assert e2.rotation_deg == pytest.approx(math.degrees(0.25), abs=1e-9)
    assert cm.pose_error(T_true, T_true).rotation_deg == 0.0
    assert cm.in_icp_basin(cm.PoseError(5.0, 10.0))
    assert not cm.in_icp_basin(cm.PoseError(5.01, 1.0))
    assert not cm.in_icp_basin(cm.PoseError(1.0, 10.01))


def test_configs_load_from_yaml_and_validate():
    from dnnism_drake.experiments import load_config

    cfg = load_config(cm.HandEyeCalibrationConfig,
                      data="icp: {max_correspondence_m: [0.1, 0.05, 0.02]}\norientation: {convention: zyz}\n")
    cfg.validate()
    assert cfg.icp.max_correspondence_m == [0.1, 0.05, 0.02]
    assert cfg.orientation.convention == "zyz" and cfg.encoder.latent_dim == 128 and cfg.encoder.crop_size_px == 128
    cm.HandEyeCalibrationConfig().validate()
    for bad, field in ((cm.PositionGuessConfig(reference_point="top"), "reference_point"),
                       (cm.OrientationGuessConfig(convention="xx"), "convention"),
                       (cm.OrientationGuessConfig(vote_threshold_deg=0.0), "vote_threshold_deg"),
                       (cm.PcaEncoderConfig(latent_dim=0), "latent_dim"),
                       (cm.IcpConfig(max_correspondence_m=[]), "max_correspondence_m"),
                       (cm.IcpConfig(method="gicp"), "method")):
        with pytest.raises(ConfigError, match=field):
            bad.validate()
