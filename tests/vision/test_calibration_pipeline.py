"""Tests of the markerless HE-calibration pipeline (Fig. 10.1, §10.2) and its Drake blocks.

The rendered tests use the E1 scene at 640x480 with a small orientation grid around the test
camera's azimuth (5 azimuths x 2 elevations, 1 render per cell and configuration).
"""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision.calibration_pipeline import (CalibrationFrame, MarkerlessCalibrator, build_lookup,
                                                      load_lookups, lookup_latents, save_lookups)
from dnnism_drake.vision.camera_math import project_points

FX, FY, CX, CY = 525.0, 525.0, 319.5, 239.5


# ------------------------------------------------------------------------------ pure maths
def test_ray_rotation_turns_the_optical_axis_onto_the_box_centre_ray():
    for box in ((300, 200, 339, 279), (10, 20, 90, 140), (500, 300, 620, 470)):
        R = cm.ray_rotation(box, FX, FY, CX, CY)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        uv = project_points((R @ [0.0, 0.0, 1.0])[None], FX, FY, CX, CY)[0]
        np.testing.assert_allclose(uv, [0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])], atol=1e-9)
        # the smallest such rotation: its axis is perpendicular to the optical axis (no twist)
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        assert abs(w[2]) < 1e-12
    np.testing.assert_allclose(cm.ray_rotation((CX - 10, CY - 10, CX + 10, CY + 10), FX, FY, CX, CY), np.eye(3),
                               atol=1e-12)


def test_depth_lookup_scaled_height_recovers_the_depth_and_offsets():
    # a robot 1.1 m tall whose base origin projects 6 px above the box bottom at z = 2 m: the
    # box height and the offset both scale with 1 / z (pinhole)
    z_tab = np.array([1.8, 2.0, 2.6])
    h_tab = FY * 1.1 / z_tab
    off_tab = np.column_stack([3.0 * 2.0 / z_tab, -6.0 * 2.0 / z_tab])
    boxes = np.column_stack([np.full(3, 300.0), 400.0 - h_tab + 1.0, np.full(3, 340.0), np.full(3, 400.0)])
    lt = cm.DepthLookupTable(boxes, z_tab, off_tab, cells=[4, 4, 4])
    for z in (1.7, 2.3, 2.9):
        h = FY * 1.1 / z
        z_hat, off = lt.query_scaled((100.0, 250.0 - h + 1.0, 160.0, 250.0), 4)
        assert z_hat == pytest.approx(z, rel=1e-12)
        np.testing.assert_allclose(off, [3.0 * 2.0 / z, -6.0 * 2.0 / z], rtol=1e-12)
    # first_guess uses the scaled key only with a cell; without one it falls back to the box key
    box = (100.0, 250.0 - FY * 1.1 / 2.3 + 1.0, 160.0, 250.0)
    assert lt.first_guess(box, FX, FY, CX, CY, cell=4)[2] == pytest.approx(2.3, rel=1e-12)
    assert lt.first_guess(box, FX, FY, CX, CY)[2] in set(z_tab.tolist())
    with pytest.raises(ConfigError, match="cell=7"):
        lt.query_scaled(box, 7)
    with pytest.raises(ConfigError, match="no cells"):
        cm.DepthLookupTable(boxes, z_tab).query_scaled(box, 4)
    with pytest.raises(ConfigError, match="lookup_key"):
        cm.PositionGuessConfig(lookup_key="uv").validate()


def test_depth_lookup_depth_key_adds_the_cells_offset_to_the_box_depth():
    """The "depth" key: z = d_query + mean over the cell of (z_j - d_j), at the configured percentile."""
    P = cm.BOX_DEPTH_PERCENTILES
    z_tab = np.array([2.0, 2.4, 3.0, 2.2])
    # the robot's visible surface at percentile p is z_j - (0.30 - 0.001 p): offsets 0.27 at p = 30
    d_tab = z_tab[:, None] - (0.30 - 0.001 * P[None, :])
    d_tab[3] += 0.5                                        # another cell, other offsets
    boxes = np.tile([300.0, 100.0, 340.0, 400.0], (4, 1))
    off = np.tile([2.0, -4.0], (4, 1))
    lt = cm.DepthLookupTable(boxes, z_tab, off, cells=[1, 1, 1, 2], box_depths=d_tab)
    z, o = lt.query_depth(1.93, 1, 30.0)
    assert z == pytest.approx(1.93 + 0.27, abs=1e-12)
    np.testing.assert_allclose(o, np.mean(off[:3] * z_tab[:3, None], axis=0) / z, rtol=1e-12)
    assert lt.query_depth(1.93, 1, 50.0)[0] == pytest.approx(1.93 + 0.25, abs=1e-12)
    assert lt.query_depth(1.93, 2, 30.0)[0] == pytest.approx(1.93 + 0.27 - 0.5, abs=1e-12)
    cfg = cm.PositionGuessConfig(lookup_key="depth")
    box = (100.0, 50.0, 140.0, 300.0)
    p = lt.first_guess(box, FX, FY, CX, CY, cfg, cell=1, box_depth=1.93)
    assert p[2] == pytest.approx(2.2, abs=1e-12)
    # no box depth: the "height" key of the same cell
    assert lt.first_guess(box, FX, FY, CX, CY, cfg, cell=1)[2] == pytest.approx(lt.query_scaled(box, 1)[0])
    with pytest.raises(ConfigError, match="percentile=33"):
        lt.query_depth(1.93, 1, 33.0)
    with pytest.raises(ConfigError, match="depth_percentile"):
        cm.PositionGuessConfig(depth_percentile=33.0).validate()
    # box_depth_percentiles: the valid depths inside an inclusive box
    depth = np.full((10, 10), np.inf)
    depth[2:5, 3:7] = np.arange(12).reshape(3, 4) + 1.0
    np.testing.assert_allclose(cm.box_depth_percentiles(depth, (3, 2, 6, 4)), np.percentile(np.arange(12) + 1.0, P))
    assert np.all(np.isnan(cm.box_depth_percentiles(depth, (0, 6, 2, 9))))


def test_mask_encoder_is_the_flattened_mask_crop():
    enc = cm.MaskEncoder(4)
    m = np.arange(16, dtype=float).reshape(4, 4)
    np.testing.assert_array_equal(enc.encode(m), np.arange(16.0))
    np.testing.assert_array_equal(enc.encode_batch(np.stack([m, 2 * m])), np.stack([np.arange(16.0), 2 * np.arange(16.0)]))
    assert enc.latent_dim == 16 and isinstance(enc, cm.Encoder)
    with pytest.raises(ConfigError, match=r"\(4, 4\)"):
        enc.encode(np.zeros((5, 4)))


# ------------------------------------------------------------------------------ rendered
AZ = [-20.0, -10.0, 0.0, 10.0, 20.0]
POSE = (np.array([2.25, 0.15, 1.15]), np.array([0.02, -0.01, 0.46]))  # azimuth 3.8 deg, 2.26 m


@pytest.fixture(scope="module")
def rendered():
    from dnnism_drake.vision.calibration import calibration_tier
    from dnnism_drake.vision.calibration_data import (CalibrationScene, CalibrationSceneConfig, OrientationGridConfig,
                                                      render_orientation_set)

    scene = CalibrationScene(CalibrationSceneConfig())
    grid = OrientationGridConfig(azimuth_deg=AZ, elevation_deg=[14.0, 22.0], renders_per_cell=1, num_backgrounds=2)
    sets = [render_orientation_set(scene, grid, q, q_index=i) for i, q in enumerate(scene.config.q_hc)]
    cal = calibration_tier("T0", sets=sets, robot_labels=scene.robot_labels)
    frames, T_true = [], None
    for q in scene.config.q_hc:
        s = scene.render(q, *POSE, empty_depth=True)
        frames.append(CalibrationFrame(rgb=s["rgb"], depth=s["depth"], q=np.asarray(q), label=s["label"],
                                       empty_depth=s["empty_depth"]))
        T_true = s["X_CB"]
    return dict(scene=scene, grid=grid, sets=sets, cal=cal, frames=frames, T_true=T_true)


def test_t0_pipeline_first_guess_in_the_basin_and_icp_within_1cm_1deg(rendered):
    r = rendered["cal"].calibrate(rendered["frames"])
    T = rendered["T_true"]
    e0, e1 = cm.pose_error(r.T_first_guess, T), cm.pose_error(r.T_bc, T)
    assert cm.in_icp_basin(e0), e0
    assert e1.translation_cm <= 1.0 and e1.rotation_deg <= 1.0, e1
    assert e1.translation_cm < e0.translation_cm and e1.rotation_deg < e0.rotation_deg
    np.testing.assert_allclose(r.X_BC @ r.T_bc, np.eye(4), atol=1e-12)
    assert r.fitness > 0.2 and 0.0 < r.inlier_rmse_m < 0.01
    # every frame's own estimate: the vote and the mean position combine them
    for est in r.frames:
        assert math.degrees(cm.rotation_angle(est.rotation, T[:3, :3])) < 12.0
        assert np.linalg.norm(est.position - T[:3, 3]) < 0.15  # a 1-render-per-cell table
    np.testing.assert_allclose(r.T_first_guess[:3, 3], np.mean([r.frames[i].position for i in r.vote.members], axis=0),
                               atol=1e-12)


def test_ray_correction_removes_the_off_axis_error(rendered):
    """The camera turned 12 deg away from the robot: the crop still shows the robot as seen
    along its ray, so the table's ``R_b^v`` must be turned back by ``R_c^v`` (10.7 + ray)."""
    from dnnism_drake.vision.calibration import calibration_tier

    scene = rendered["scene"]
    pos, tgt = POSE
    d = tgt - pos
    c, s = math.cos(math.radians(12.0)), math.sin(math.radians(12.0))
    tgt_off = pos + np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
    frames, T = [], None
    for q in scene.config.q_hc:
        r = scene.render(q, pos, tgt_off)
        frames.append(CalibrationFrame(rgb=r["rgb"], depth=r["depth"], q=np.asarray(q), label=r["label"]))
        T = r["X_CB"]
    e_on = cm.pose_error(rendered["cal"].first_guess(frames)[0], T).rotation_deg
    literal = cm.HandEyeCalibrationConfig(orientation=cm.OrientationGuessConfig(ray_correction=False))
    cal_off = calibration_tier("T0", sets=rendered["sets"], robot_labels=scene.robot_labels, config=literal)
    e_off = cm.pose_error(cal_off.first_guess(frames)[0], T).rotation_deg
    assert e_on < 7.0, e_on
    assert e_off > e_on + 6.0, (e_off, e_on)


def test_lookups_round_trip_and_tier_from_file(rendered, tmp_path):
    cal = rendered["cal"]
    p = save_lookups(tmp_path / "lk.npz", cal.lookups, intrinsics=list(cal.intrinsics), note="x")
    lks, meta = load_lookups(p)
    assert meta["note"] == "x" and len(lks) == len(cal.lookups)
    for a, b in zip(lks, cal.lookups):
        np.testing.assert_array_equal(a.orientation.latents, b.orientation.latents)
        np.testing.assert_array_equal(a.orientation.angles, b.orientation.angles)
        np.testing.assert_array_equal(a.depth.cells, b.depth.cells)
        np.testing.assert_array_equal(a.q, b.q)
    cal2 = MarkerlessCalibrator(cal.detector, cal.encoder, lks, cal.intrinsics, encoder_input="mask")
    r1, r2 = cal.first_guess(rendered["frames"])[0], cal2.first_guess(rendered["frames"])[0]
    np.testing.assert_array_equal(r1, r2)
    with pytest.raises(ConfigError, match="not a file"):
        load_lookups(tmp_path / "missing.npz")
    np.savez(tmp_path / "bad.npz", x=np.zeros(2))
    with pytest.raises(ConfigError, match="not a save_lookups file"):
        load_lookups(tmp_path / "bad.npz")


def test_lookup_table_entries_are_the_renders_truth(rendered):
    s = rendered["sets"][0]
    lk = rendered["cal"].lookups[0]
    fx, fy, cx, cy = s["intrinsics"]
    # LT_z stores the base origin's true depth and its projection's offset from the box bottom centre
    np.testing.assert_allclose(lk.depth.depths, s["X_CB"][:, 2, 3])
    uv = project_points(s["X_CB"][:, :3, 3], fx, fy, cx, cy)
    ref = np.column_stack([0.5 * (s["bbox"][:, 0] + s["bbox"][:, 2]), s["bbox"][:, 3]])
    np.testing.assert_allclose(lk.depth.offsets, uv - ref, atol=1e-9)
    # with one render per cell, LT_R's angle of a cell is that render's R_b^v exactly
    j = 3
    k = int(np.flatnonzero(s["cell_index"] == j)[0])
    R_v = cm.ray_rotation(s["bbox"][k], fx, fy, cx, cy).T @ s["X_CB"][k, :3, :3]
    np.testing.assert_allclose(cm.euler_to_matrix(lk.orientation.angles[j]), R_v, atol=1e-9)
    np.testing.assert_allclose(lk.orientation.latents[j], lookup_latents(cm.MaskEncoder(32), s, "mask")[k])


def test_calibrator_rejects_bad_use(rendered):
    cal = rendered["cal"]
    with pytest.raises(ConfigError, match="2 frames for 3"):
        cal.calibrate(rendered["frames"][:2])
    with pytest.raises(ConfigError, match="encoder_input"):
        MarkerlessCalibrator(cal.detector, cal.encoder, cal.lookups, cal.intrinsics, encoder_input="depth")
    with pytest.raises(ConfigError, match="robot_mask"):
        MarkerlessCalibrator(object(), cal.encoder, cal.lookups, cal.intrinsics, encoder_input="mask")
    with pytest.raises(ConfigError, match="intrinsics"):
        MarkerlessCalibrator(cal.detector, cal.encoder, cal.lookups, (0.0, 1.0, 2.0, 3.0), encoder_input="mask")
    blank = [CalibrationFrame(rgb=f.rgb, depth=f.depth, q=f.q, label=np.full_like(f.label, 5000))
             for f in rendered["frames"]]
    with pytest.raises(ConfigError, match="found the robot in none"):
        cal.calibrate(blank)
    with pytest.raises(ConfigError, match="icp_frames"):
        cm.HandEyeCalibrationConfig(icp_frames="all").validate()


def test_t1_tier_with_a_depth_foreground_detector(rendered):
    from dnnism_drake.vision.calibration import calibration_tier

    cal = calibration_tier("T1", sets=rendered["sets"])
    r = cal.calibrate(rendered["frames"])
    e0, e1 = cm.pose_error(r.T_first_guess, rendered["T_true"]), cm.pose_error(r.T_bc, rendered["T_true"])
    assert e0.translation_cm < 10.0 and e0.rotation_deg < 15.0, e0
    assert e1.translation_cm <= 1.0 and e1.rotation_deg <= 1.0, e1
    with pytest.raises(ConfigError, match="pass sets="):
        calibration_tier("T1")


# ------------------------------------------------------------------------------ Drake blocks
def _kinematic_diagram(scene_config, q_traj, calibrator, *, with_label=True):
    """TrajectorySource(q) -> MultibodyPositionToGeometryPose -> SceneGraph -> RgbdSensor ->
    MarkerlessCalibration (a robot that follows q exactly; no dynamics)."""
    from pydrake.geometry import SceneGraph
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.systems.rendering import MultibodyPositionToGeometryPose

    from dnnism_drake.plants.panda import PandaConfig
    from dnnism_drake.plants.panda.station import add_panda_model
    from dnnism_drake.vision.calibration import MarkerlessCalibration
    from dnnism_drake.vision.camera import add_rgbd_camera
    from dnnism_drake.vision.scene import add_floor

    b = DiagramBuilder()
    sg = b.AddSystem(SceneGraph())
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(sg)
    add_panda_model(plant, PandaConfig(collision_geometry=False))
    plant.Finalize()
    to_pose = b.AddSystem(MultibodyPositionToGeometryPose(plant))
    b.Connect(to_pose.get_output_port(), sg.get_source_pose_port(plant.get_source_id()))
    src = b.AddSystem(TrajectorySource(q_traj))
    b.Connect(src.get_output_port(), to_pose.get_input_port())
    add_floor(sg, rgba=list(scene_config.floor_rgba))
    cam = add_rgbd_camera(b, sg, scene_config.camera_config(POSE[0], POSE[1]), name="cam")
    block = b.AddSystem(MarkerlessCalibration(calibrator, period_s=0.1, q_tolerance=1e-6))
    b.Connect(cam.color_image, block.GetInputPort("color_image"))
    b.Connect(cam.depth_image, block.GetInputPort("depth_image"))
    if with_label:
        b.Connect(cam.label_image, block.GetInputPort("label_image"))
    b.Connect(src.get_output_port(), block.GetInputPort("q"))
    return b.Build(), block, plant


def test_markerless_calibration_block_captures_each_configuration_and_latches(rendered):
    from pydrake.systems.analysis import Simulator
    from pydrake.trajectories import PiecewisePolynomial

    q = np.array(rendered["scene"].config.q_hc)
    # hold q_hc,3 first, then q_hc,1, then q_hc,2 (any order): knots at the hold ends
    t = [0.0, 0.25, 0.45, 0.75, 0.95, 1.25]
    Q = np.column_stack([q[2], q[2], q[0], q[0], q[1], q[1]])
    traj = PiecewisePolynomial.FirstOrderHold(t, Q)
    diagram, block, plant = _kinematic_diagram(rendered["scene"].config, traj, rendered["cal"])
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    bctx = block.GetMyContextFromRoot(ctx)
    sim.Initialize()
    sim.AdvanceTo(0.65)
    assert block.GetOutputPort("calibrated").Eval(bctx)[0] == 0.0
    assert np.all(np.isnan(block.GetOutputPort("quality").Eval(bctx)))
    np.testing.assert_allclose(block.GetOutputPort("X_BC").Eval(bctx).GetAsMatrix4(), np.eye(4))
    times = block.capture_times(bctx)
    assert times[2] == pytest.approx(0.0) and times[0] == pytest.approx(0.5) and math.isnan(times[1])
    sim.AdvanceTo(1.25)
    assert block.GetOutputPort("calibrated").Eval(bctx)[0] == 1.0
    assert block.capture_times(bctx)[1] == pytest.approx(1.0)
    T_bc = block.GetOutputPort("T_bc").Eval(bctx).GetAsMatrix4()
    e = cm.pose_error(T_bc, rendered["T_true"])
    assert e.translation_cm <= 1.0 and e.rotation_deg <= 1.0, e
    X_BC = block.GetOutputPort("X_BC").Eval(bctx).GetAsMatrix4()
    np.testing.assert_allclose(X_BC @ T_bc, np.eye(4), atol=1e-9)
    fit, rmse, n_vote, wall = block.GetOutputPort("quality").Eval(bctx)
    assert fit > 0.2 and 0 < rmse < 0.01 and n_vote >= 2 and wall > 0
    # all its state is in the context: a fresh context starts uncalibrated
    fresh = diagram.CreateDefaultContext()
    assert block.GetOutputPort("calibrated").Eval(block.GetMyContextFromRoot(fresh))[0] == 0.0


def test_icp_refinement_block_equals_the_function(rendered):
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
    from pydrake.common.value import AbstractValue
    from pydrake.systems.sensors import ImageDepth32F

    from dnnism_drake.vision.calibration import IcpRefinement, rigid_transform

    cal = rendered["cal"]
    f = rendered["frames"][0]
    T0 = cal.first_guess(rendered["frames"])[0]
    box = cal.estimate_frame(f, 0).box
    img = ImageDepth32F(f.depth.shape[1], f.depth.shape[0])
    img.mutable_data[:, :, 0] = f.depth
    b = DiagramBuilder()
    blk = b.AddSystem(IcpRefinement(cal))
    b.Connect(b.AddSystem(ConstantValueSource(AbstractValue.Make(img))).get_output_port(), blk.GetInputPort("depth_image"))
    b.Connect(b.AddSystem(ConstantVectorSource(f.q)).get_output_port(), blk.GetInputPort("q"))
    b.Connect(b.AddSystem(ConstantValueSource(AbstractValue.Make(rigid_transform(T0)))).get_output_port(),
              blk.GetInputPort("T_init"))
    b.Connect(b.AddSystem(ConstantVectorSource(np.asarray(box, float))).get_output_port(),
              blk.GetInputPort("robot_box"))
    d = b.Build()
    ctx = d.CreateDefaultContext()
    bctx = blk.GetMyContextFromRoot(ctx)
    T = blk.GetOutputPort("T_bc").Eval(bctx).GetAsMatrix4()
    ref = cm.icp_refine(cal.scene_points(f, box), cal.model_points(f.q), T0, cal.config.icp)
    np.testing.assert_allclose(T, ref.T, atol=1e-6)
    assert blk.GetOutputPort("fitness").Eval(bctx)[0] == pytest.approx(ref.fitness, abs=1e-9)
    assert blk.GetOutputPort("inlier_rmse").Eval(bctx)[0] == pytest.approx(ref.inlier_rmse_m, rel=1e-6)
    np.testing.assert_allclose(blk.GetOutputPort("X_BC").Eval(bctx).GetAsMatrix4() @ T, np.eye(4), atol=1e-9)
    e = cm.pose_error(T, rendered["T_true"])
    assert e.translation_cm <= 1.0 and e.rotation_deg <= 1.0
