"""The Ch. 10 perception blocks in Drake scenes (vision/perception.py).

Scenes: the library Panda (continuous plant, gravity off) on a floor, a 320x240 Kinect-like
camera at the default pose (2.6 m from the base, 1.4 m high) and, where needed, the primitive
human standing 0.45 m in front of the robot. The checks:

* P3 (spec §6 item 3): with no human, O^c is empty (noise on, several frames and robot poses);
* only the human is in O^c: its points project onto human pixels of the label image;
* Λ against the analytic distance between the twin's samples and the human primitives;
* time alignment (P4) with a moving robot, once-per-frame updates, the ports.
"""

import math

import numpy as np
import pytest

from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageDepth32F

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.hri import human_math
from dnnism_drake.hri.human import HumanConfig, add_human
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN
from dnnism_drake.plants.panda.station import PandaConfig, add_panda, add_panda_model
from dnnism_drake.vision import camera_math
from dnnism_drake.vision import perception_math as pm
from dnnism_drake.vision.camera import RgbdCameraConfig, add_rgbd_camera, capture
from dnnism_drake.vision.perception import (NEAREST_DELAY, KinectDepthNoise, NearestRobotObstacle, ObstaclePointCloud,
                                            PandaTwinKinematics, RobotTwinCloud, add_obstacle_perception,
                                            camera_pose_in_base)
from dnnism_drake.vision.scene import add_floor

HUMAN = HumanConfig(position=[0.1, -0.45, 0.0])   # facing the robot, right hand 0.17 m from link 6
ROBOT_LABELS = set(range(1, 12))                  # the plant's body indices (panda_link0 = 1)


def camera_config(**kw):
    base = dict(enabled=True, width=320, height=240, rate_hz=30.0)
    base.update(kw)
    return RgbdCameraConfig(**base)


def build(*, human=True, camera=None, perception=True, panda=None, q0=None, v0=None):
    builder = DiagramBuilder()
    panda = add_panda(builder, panda if panda is not None else PandaConfig())
    add_floor(panda.scene_graph)
    hum = add_human(builder, panda.scene_graph, HUMAN) if human else None
    cam = add_rgbd_camera(builder, panda.scene_graph, camera or camera_config(), point_cloud=False)
    per = add_obstacle_perception(builder, cam, panda) if perception else None
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pctx = panda.plant.GetMyMutableContextFromRoot(ctx)
    if q0 is not None:
        panda.plant.SetPositions(pctx, panda.model_instance, q0)
    if v0 is not None:
        panda.plant.SetVelocities(pctx, panda.model_instance, v0)
    return dict(diagram=diagram, sim=sim, ctx=ctx, panda=panda, human=hum, camera=cam, per=per)


def ev(port, root):
    return port.Eval(port.get_system().GetMyContextFromRoot(root))


def twin_distance_to_human(twin, q, prims, excluded=(0,)):
    """Ground truth: min over the twin's samples (links not excluded) of the analytic distance."""
    cloud = twin.pose(pm.panda_link_transforms(q))
    keep = ~np.isin(cloud.labels, excluded)
    return float(np.min(human_math.distance_to_body(cloud.points[keep], prims)))


@pytest.fixture(scope="module")
def human_scene():
    s = build(human=True)
    s["sim"].AdvanceTo(2e-3)              # the t = 0 frame, then the closest pair at NEAREST_DELAY
    s["images"] = capture(s["camera"], s["ctx"])
    s["prims"] = ev(s["human"].primitives_output, s["ctx"])
    return s


@pytest.fixture(scope="module")
def empty_scene():
    s = build(human=False, camera=camera_config(rate_hz=0.0), perception=False)
    s["cloud"] = ObstaclePointCloud(s["camera"].config, panda=s["panda"].config)
    return s


# ----------------------------------------------------------------------------- P3 and the label image
def test_no_human_means_no_obstacle(empty_scene):
    """P3: robot, floor and noise leave nothing in O^c (3 poses x 4 noise frames)."""
    s = empty_scene
    panda, cloud = s["panda"], s["cloud"]
    pctx = panda.plant.GetMyMutableContextFromRoot(s["ctx"])
    rng = np.random.default_rng(11)
    poses = [panda.q_ready, np.clip(panda.q_ready + rng.uniform(-0.6, 0.6, 7), Q_MIN, Q_MAX),
             np.array([0.8, 0.4, -0.3, -1.4, 0.4, 1.9, 0.0])]
    no_crop = pm.ObstacleCloudConfig(crop_radius_m=0.0, crop_z_min_m=-1.0)
    for q in poses:
        panda.plant.SetPositions(pctx, panda.model_instance, q)
        im = capture(s["camera"], s["ctx"])
        x = np.r_[q, np.zeros(7)]
        assert np.isin(im["label"], list(ROBOT_LABELS)).sum() > 1500            # the robot is in view
        for k in range(4):
            frame = cloud.process_frame(im["depth"], x, k)
            assert frame.obstacles.shape == (0, 3), (q, k, frame.counts)
            assert frame.counts["cropped"] > 1000                               # ... and in the cloud
        # The twin explains every robot pixel: noise-free robot points lie on its samples.
        clean = ObstaclePointCloud(s["camera"].config, pm.ObstacleCloudConfig(noise=pm.KinectNoiseConfig(
            enabled=False), voxel_size_m=0.0, dbscan=False), panda=panda.config)
        fx, fy, cx, cy = clean.render_intrinsics
        P = camera_math.depth_to_points(im["depth"], fx, fy, cx, cy, organized=True)
        robot_px = np.isin(im["label"].reshape(-1), list(ROBOT_LABELS)) & ~np.isnan(P[:, 0])
        P_B = camera_math.transform_points(clean.X_BC, P[robot_px])
        R = clean.twin.pose(pm.panda_link_transforms(q)).points
        from scipy.spatial import cKDTree
        d, _ = cKDTree(R).query(P_B)
        assert d.max() < 0.015, d.max()        # within sqrt(2) x 1 cm (+ the pixel's depth rounding)
    # Without the static-scene removal the floor would be an obstacle (spec P2).
    loose = ObstaclePointCloud(s["camera"].config, no_crop, panda=panda.config).process_frame(im["depth"], x, 0)
    assert loose.obstacles.shape[0] > 1000 and np.percentile(loose.obstacles[:, 2], 50) < 0.05


def test_obstacle_points_are_human_pixels(human_scene):
    s = human_scene
    O = ev(s["per"].obstacle_points, s["ctx"])
    assert O.shape[0] > 1000
    assert ev(s["per"].cloud.GetOutputPort("num_obstacle_points"), s["ctx"])[0] == O.shape[0]
    assert ev(s["per"].cloud.GetOutputPort("image_time"), s["ctx"])[0] == 0.0 == s["images"]["time"]
    cloud = s["per"].cloud
    O_C = camera_math.transform_points(pm.invert_transform(cloud.X_BC), O)
    uv = camera_math.project_points(O_C, *cloud.render_intrinsics)
    u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    inside = (u >= 0) & (u < 320) & (v >= 0) & (v < 240)
    assert inside.all()
    labels = s["images"]["label"][v, u]
    assert np.mean(labels == HUMAN.label) >= 0.99, np.unique(labels, return_counts=True)
    # And they lie on the body: within the noise (3 sigma at ~2.3 m is 2.5 cm) of its surface.
    d = human_math.distance_to_body(O, s["prims"])
    assert np.percentile(np.abs(d), 99) < 0.03


def test_lambda_matches_the_analytic_distance(human_scene):
    """Λ = min ||p_r - p_o|| over twin samples and perceived human points vs the same minimum
    over twin samples and the analytic human primitives (d_gt = 0.172 m here).

    Bounds: Λ >= d_gt - 2.8 cm: the depth noise moves a human point along its ray by up to
    3 sigma + s/2 = 2.2 + 0.6 cm at the person's ~2.3 m (Nguyen's sigma, the §10.4 ladder), the
    voxel centroid adds at most ~0.5 cm towards the robot at worst and nothing else can bring a
    perceived point closer than the body. Λ <= d_gt + 1.5 cm: the closest body point is seen
    here (camera in front of the hand); its pixel footprint (~7 mm at 320x240), voxels, an edge
    dropout and the twin's covering radius can only lose ~1 cm. Noise-free: d_gt - 0.5 cm <= Λ <=
    d_gt + 1 cm. Measured: Λ - d_gt in [-3.8, +5.8] mm over 20 noise frames, +5.3 mm noise-free.
    """
    s = human_scene
    q = s["panda"].q_ready
    twin = s["per"].cloud.twin
    d_gt = twin_distance_to_human(twin, q, s["prims"])
    assert 0.15 < d_gt < 0.2
    lam = float(ev(s["per"].Lambda, s["ctx"])[0])
    assert ev(s["per"].valid, s["ctx"])[0] == 1.0
    assert d_gt - 0.028 <= lam <= d_gt + 0.015, (lam, d_gt)
    # The pair is consistent: ||p_r - p_o|| = Λ, p_r on its link, p_o on the body.
    p_r, p_o = ev(s["per"].p_r, s["ctx"]), ev(s["per"].p_o, s["ctx"])
    link = int(ev(s["per"].link_index, s["ctx"])[0])
    local = ev(s["per"].p_r_local, s["ctx"])
    assert np.linalg.norm(p_r - p_o) == pytest.approx(lam, abs=1e-12)
    assert 1 <= link <= 8
    X = pm.panda_link_transforms(q)[link]
    np.testing.assert_allclose(X[:3, :3] @ local + X[:3, 3], p_r, atol=1e-12)
    assert abs(human_math.distance_to_body(p_o[None, :], s["prims"])[0]) < 0.03
    # Over several noise frames and without noise.
    cloud = s["per"].cloud
    x = np.r_[q, np.zeros(7)]
    nearest = s["per"].nearest
    lams = [nearest.compute(cloud.process_frame(s["images"]["depth"], x, k).obstacles, x).distance
            for k in range(1, 5)]
    assert all(d_gt - 0.028 <= v <= d_gt + 0.015 for v in lams), (lams, d_gt)
    exact = ObstaclePointCloud(cloud.camera, pm.ObstacleCloudConfig(noise=pm.KinectNoiseConfig(enabled=False)),
                               panda=s["panda"].config)
    lam0 = nearest.compute(exact.process_frame(s["images"]["depth"], x, 0).obstacles, x).distance
    assert d_gt - 0.005 <= lam0 <= d_gt + 0.01, (lam0, d_gt)


# ----------------------------------------------------------------------------- timing and alignment
def test_frames_are_paired_with_the_q_of_their_instant():
    """P4 with the arm swinging about joint 1 at 2 rad/s (up to 6 cm per frame): pairing the
    image with the q of its own instant leaves O^c empty, pairing it with the previous
    frame's q leaves the robot's trail in O^c."""
    q0 = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 1.7, 0.8])
    builder = DiagramBuilder()
    panda = add_panda(builder, PandaConfig())
    add_floor(panda.scene_graph)
    cam = add_rgbd_camera(builder, panda.scene_graph, camera_config(render_label=False), point_cloud=False)
    live = builder.AddSystem(ObstaclePointCloud(cam.config, panda=panda.config))
    held = builder.AddSystem(ObstaclePointCloud(cam.config, panda=panda.config, depth_is_held=True))
    wrong = builder.AddSystem(ObstaclePointCloud(cam.config, panda=panda.config, depth_is_held=True))
    for block, port in ((live, cam.sensor.depth_image_32F_output_port()), (held, cam.depth_image),
                        (wrong, cam.sensor.depth_image_32F_output_port())):
        builder.Connect(port, block.GetInputPort("depth_image"))
        builder.Connect(panda.state_output, block.GetInputPort("x"))
    sim = Simulator(builder.Build())
    ctx = sim.get_mutable_context()
    pctx = panda.plant.GetMyMutableContextFromRoot(ctx)
    panda.plant.SetPositions(pctx, panda.model_instance, q0)
    panda.plant.SetVelocities(pctx, panda.model_instance, np.r_[2.0, np.zeros(6)])
    calls = []
    original = live.process_frame
    live.process_frame = lambda *a, **kw: calls.append(1) or original(*a, **kw)
    counts = {"live": [], "held": [], "wrong": []}
    for k in range(5):
        t = k / 30.0
        for j in range(1, 34, 4):                         # a fast consumer between the frames
            sim.AdvanceTo(t + 1e-3 * j)
            for name, block in (("live", live), ("held", held), ("wrong", wrong)):
                n = ev(block.GetOutputPort("num_obstacle_points"), ctx)[0]
                if j == 1:
                    counts[name].append(n)
        x_img = ev(live.GetOutputPort("x_image"), ctx)
        assert x_img[0] == pytest.approx(q0[0] + 2.0 * t, abs=0.02)    # q1 at the image instant
    assert len(calls) == 5                                             # one update per frame
    assert counts["live"] == [0.0] * 5
    assert counts["held"] == [0.0] * 5          # the held image with the previous update's q
    assert max(counts["wrong"][1:]) > 50, counts["wrong"]              # the robot's trail


def test_outputs_read_state_only(human_scene):
    per = human_scene["per"]
    for block in (per.cloud, per.nearest):
        for i in range(block.num_input_ports()):
            for o in range(block.num_output_ports()):
                assert not block.HasDirectFeedthrough(i, o), (block.get_name(), i, o)


# ----------------------------------------------------------------------------- blocks alone
def _fixed(system, **inputs):
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(ctx, value)
    return sim, ctx


def _image(depth):
    img = ImageDepth32F(depth.shape[1], depth.shape[0])
    img.mutable_data[:, :, 0] = depth
    return img


def test_camera_pose_input_overrides_the_parameter(empty_scene):
    s = empty_scene
    panda = s["panda"]
    pctx = panda.plant.GetMyMutableContextFromRoot(s["ctx"])
    panda.plant.SetPositions(pctx, panda.model_instance, panda.q_ready)
    depth = capture(s["camera"], s["ctx"])["depth"]
    X_BC = camera_pose_in_base(s["camera"].config, panda.config)
    np.testing.assert_allclose(X_BC, s["camera"].config.X_WC_matrix())          # base at the world origin
    x = np.r_[panda.q_ready, np.zeros(7)]
    block = ObstaclePointCloud(s["camera"].config, panda=panda.config)
    for X, empty in ((RigidTransform(X_BC), True), (RigidTransform(X_BC @ _shift(0.06)), False)):
        sim, ctx = _fixed(block, depth_image=_image(depth), x=x, X_BC=X)
        sim.AdvanceTo(0.0)
        n = block.GetOutputPort("num_obstacle_points").Eval(ctx)[0]
        assert (n == 0) == empty, n              # a 6 cm calibration error leaves robot points (P3)
    with pytest.raises(ConfigError, match="X_BC"):
        ObstaclePointCloud(s["camera"].config, X_BC=np.ones((4, 4)))


def _shift(dx):
    T = np.eye(4)
    T[0, 3] = dx
    return T


def test_nearest_block_matches_the_numerics_and_reports_no_obstacle():
    block = NearestRobotObstacle(offset=NEAREST_DELAY)
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.5])
    x = np.r_[q, np.zeros(7)]
    O = np.random.default_rng(0).uniform(-0.3, 0.3, (200, 3)) + np.array([0.6, 0.4, 0.5])
    sim, ctx = _fixed(block, obstacle_points=O, x=x)
    assert block.GetOutputPort("Lambda").Eval(ctx)[0] == math.inf          # before the first frame
    sim.AdvanceTo(1e-3)
    ref = pm.nearest_pair(block.twin.pose(pm.panda_link_transforms(q)), O)
    out = {n: block.GetOutputPort(n).Eval(ctx) for n in ("Lambda", "p_r", "p_o", "link_index", "p_r_local", "valid")}
    assert out["Lambda"][0] == ref.distance and out["valid"][0] == 1.0 and out["link_index"][0] == ref.link
    np.testing.assert_array_equal(out["p_r"], ref.p_robot)
    np.testing.assert_array_equal(out["p_o"], ref.p_obstacle)
    np.testing.assert_array_equal(out["p_r_local"], ref.p_robot_local)
    sim, ctx = _fixed(block, obstacle_points=np.zeros((0, 3)), x=x)
    sim.AdvanceTo(1e-3)
    assert block.GetOutputPort("Lambda").Eval(ctx)[0] == math.inf
    assert block.GetOutputPort("valid").Eval(ctx)[0] == 0.0 and block.GetOutputPort("link_index").Eval(ctx)[0] == -1


def test_noise_block_is_the_model_of_its_frame(human_scene):
    depth = human_scene["images"]["depth"]
    cfg = pm.KinectNoiseConfig(seed=3)
    block = KinectDepthNoise(cfg, width=320, height=240)
    sim, ctx = _fixed(block, depth_image=_image(depth))
    sim.AdvanceTo(2.5 / 30.0)                                           # frames 0, 1, 2 processed
    out = np.asarray(block.GetOutputPort("noisy_depth_image").Eval(ctx).data)[:, :, 0]
    np.testing.assert_array_equal(out, pm.kinect_noise(depth, cfg, 2))
    assert not np.array_equal(out, pm.kinect_noise(depth, cfg, 1))
    # ObstaclePointCloud applies the same model to the same frame.
    cloud = ObstaclePointCloud(human_scene["camera"].config, pm.ObstacleCloudConfig(noise=cfg))
    fx, fy, cx, cy = cloud.render_intrinsics
    np.testing.assert_array_equal(cloud.camera_points(depth, 2),
                                  camera_math.depth_to_points(out, fx, fy, cx, cy, z_min=0.5, z_max=4.5))


def test_twin_kinematics_equal_drakes_with_the_hand():
    config = PandaConfig(hand=True)
    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, config)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    kin = PandaTwinKinematics(config)
    twin_block = RobotTwinCloud(panda=config)
    assert twin_block.twin.link_names[9] == "panda_hand"
    base = plant.GetFrameByName("panda_link0", mi)
    q = np.random.default_rng(2).uniform(Q_MIN, Q_MAX)
    plant.SetPositions(ctx, mi, q)
    for k, (name, X) in enumerate(zip(twin_block.twin.link_names, kin(np.r_[q, np.zeros(7)]))):
        X_drake = plant.CalcRelativeTransform(ctx, base, plant.GetFrameByName(name, mi)).GetAsMatrix4()
        np.testing.assert_allclose(X, X_drake, atol=1e-10, err_msg=name)
    sim, sctx = _fixed(twin_block, x=np.r_[q, np.zeros(7)])
    sim.AdvanceTo(0.0)
    cloud = twin_block.GetOutputPort("robot_cloud").Eval(sctx)
    np.testing.assert_array_equal(cloud.points, twin_block.pose(np.r_[q, np.zeros(7)]).points)
    assert twin_block.GetOutputPort("robot_points").Eval(sctx).shape == (len(twin_block.twin), 3)
    # A locked joint (the planar variant) is read from the config, not from x.
    planar = PandaConfig.planar()
    kp = PandaTwinKinematics(planar)
    assert kp.state_size == 6 and kp.q_full(np.r_[0.1, 0.2, 0.3, 0, 0, 0])[[1, 3, 5]].tolist() == [0.1, 0.2, 0.3]


def test_config_yaml_round_trip():
    c = pm.ObstacleCloudConfig(crop_box_min=[-1.0, -1.0, 0.0], crop_box_max=[1.0, 1.0, 2.0],
                               noise=pm.KinectNoiseConfig(seed=4, dropout_prob=0.01))
    assert load_config(pm.ObstacleCloudConfig, data=dump_config(c)) == c
    text = dump_config(pm.ObstacleCloudConfig())
    assert "filter_radius_m: 0.03" in text and "step_exponent: 1.523" in text
