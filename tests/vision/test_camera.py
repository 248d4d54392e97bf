"""The simulated RGB-D camera: rendering, depth geometry, labels, point clouds, PNGs, config.

One low-resolution (160x120) scene is built per module: a 0.4 m box whose front face is the
plane x = 1.8 m, a floor, and a person standing 3 m in front of a camera at (0, 0, 0.5)
looking along +x.
"""

import math

import numpy as np
import pytest

from pydrake.geometry import Box, SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.perception import DepthImageToPointCloud
from pydrake.systems.sensors import CameraInfo, ImageDepth32F

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.hri import human_math
from dnnism_drake.hri.human import HumanConfig, add_human, base_pose_trajectory
from dnnism_drake.vision import camera_math
from dnnism_drake.vision.camera import (LABEL_EMPTY, RENDER_PRINCIPAL_POINT_SHIFT, DepthToPointCloud, RgbdCameraConfig, add_rgbd_camera,
                                        capture, measure_render_ms, point_clouds, save_images)
from dnnism_drake.vision.scene import FLOOR_LABEL, add_floor

BOX_X, BOX_HALF, BOX_Z = 2.0, 0.2, 0.5


def build_scene(camera_config, *, human=True, second_camera=None, human_trajectory=None):
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    box = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1.0, 0.4, 0.4, 0.4))
    shape = Box(2 * BOX_HALF, 2 * BOX_HALF, 2 * BOX_HALF)
    plant.RegisterVisualGeometry(box, RigidTransform(), shape, "box_visual", [0.9, 0.2, 0.2, 1.0])
    plant.RegisterCollisionGeometry(box, RigidTransform(), shape, "box_collision", CoulombFriction(0.5, 0.5))
    plant.WeldFrames(plant.world_frame(), box.body_frame(), RigidTransform([BOX_X, 0.0, BOX_Z]))
    plant.Finalize()
    add_floor(sg)
    hum = add_human(builder, sg, HumanConfig(position=[3.0, 0.9, 0.0], yaw=math.pi),
                    trajectory=human_trajectory) if human else None
    cam = add_rgbd_camera(builder, sg, camera_config)
    cam2 = add_rgbd_camera(builder, sg, second_camera, name="camera2") if second_camera else None
    diagram = builder.Build()
    return dict(diagram=diagram, plant=plant, sg=sg, box=box, human=hum, camera=cam, camera2=cam2)


def camera_config(**kw):
    base = dict(position=[0.0, 0.0, BOX_Z], look_at=[3.0, 0.0, BOX_Z], rate_hz=10.0)
    base.update(kw)
    return RgbdCameraConfig.low_res(**base)


@pytest.fixture(scope="module")
def scene():
    s = build_scene(camera_config())
    simulator = Simulator(s["diagram"])
    simulator.AdvanceTo(0.0)  # the t = 0 render event
    s["simulator"] = simulator
    s["context"] = simulator.get_context()
    s["images"] = capture(s["camera"], s["context"])
    return s


def test_image_shapes_and_types(scene):
    im = scene["images"]
    assert im["color"].shape == (120, 160, 3) and im["color"].dtype == np.uint8
    assert im["depth"].shape == (120, 160) and im["depth"].dtype == np.float32
    assert im["label"].shape == (120, 160) and im["label"].dtype == np.int16


def test_depth_at_image_centre_is_the_box_face(scene):
    d = scene["images"]["depth"]
    # Every pixel on the face x = 1.8 has camera depth z_C = 1.8 (the face is fronto-parallel).
    centre = d[58:62, 78:82]
    np.testing.assert_allclose(centre, BOX_X - BOX_HALF, atol=2e-3)
    valid = np.isfinite(d) & (d > 0)
    assert valid.mean() > 0.3
    assert d[valid].min() >= 0.5 - 1e-6 and d[valid].max() <= 4.5 + 1e-6
    # Out-of-range pixels follow Drake's convention: +inf beyond depth_max (the sky).
    assert np.isinf(d[0, :]).any()


def test_label_image_segments_box_human_floor(scene):
    L = scene["images"]["label"]
    box_label = int(scene["box"].index())
    human_label = scene["human"].label
    assert human_label == 100
    assert L[60, 80] == box_label
    labels = set(np.unique(L).tolist())
    assert {box_label, human_label, FLOOR_LABEL, LABEL_EMPTY} <= labels
    # The person (at world y = +0.9) is in the left half of the image (image right = world -y).
    cols = np.nonzero(L == human_label)[1]
    assert cols.size > 100 and cols.mean() < 80


def test_colour_image_shows_box_and_human(scene):
    c = scene["images"]["color"].astype(int)
    L = scene["images"]["label"]
    sky = c[L == LABEL_EMPTY].mean(axis=0)
    box = c[L == int(scene["box"].index())].mean(axis=0)
    human = c[L == scene["human"].label].mean(axis=0)
    assert box[0] > box[1] + 40  # red box
    assert np.linalg.norm(box - sky) > 60 and np.linalg.norm(human - sky) > 60


def test_point_cloud_block_matches_geometry(scene):
    ctx = scene["context"]
    cam = scene["camera"]
    P_C, P_W = point_clouds(cam, ctx)
    d = scene["images"]["depth"]
    L = scene["images"]["label"]
    fx, fy, cx, cy = cam.render_intrinsics
    org = camera_math.depth_to_points(d, fx, fy, cx, cy, z_min=0.5, z_max=4.5, organized=True)
    valid = ~np.isnan(org[:, 0])
    np.testing.assert_allclose(P_C, org[valid], rtol=0, atol=0)
    X_WC = cam.X_WC.GetAsMatrix4()
    np.testing.assert_allclose(P_W, camera_math.transform_points(X_WC, P_C), atol=1e-12)
    labels = L.reshape(-1)[valid]
    face = P_W[labels == int(scene["box"].index())]
    # Visible box points: the front face x = 1.8 (the top face is hidden: camera at the box centre height).
    np.testing.assert_allclose(face[:, 0], BOX_X - BOX_HALF, atol=3e-3)
    assert np.all(np.abs(face[:, 1]) <= BOX_HALF + 0.02) and np.all(np.abs(face[:, 2] - BOX_Z) <= BOX_HALF + 0.02)
    floor = P_W[labels == FLOOR_LABEL]
    np.testing.assert_allclose(floor[:, 2], 0.0, atol=1e-3)
    # Human points lie on the analytic body surface (depth is float32; pixel footprint).
    prims = scene["human"].system.GetOutputPort("primitives").Eval(
        scene["human"].system.GetMyContextFromRoot(ctx))
    dist = human_math.distance_to_body(P_W[labels == scene["human"].label], prims)
    assert np.max(np.abs(dist)) < 0.01


def test_point_cloud_agrees_with_drakes_depth_image_to_point_cloud(scene):
    cam = scene["camera"]
    d = scene["images"]["depth"]
    image = ImageDepth32F(160, 120)
    image.mutable_data[:, :, 0] = d
    ours = DepthToPointCloud(cam.config)
    octx = ours.CreateDefaultContext()
    ours.get_input_port(0).FixValue(octx, image)
    P = ours.GetOutputPort("points_C").Eval(octx)

    def drake_cloud(info):
        block = DepthImageToPointCloud(info)
        ctx = block.CreateDefaultContext()
        block.depth_image_input_port().FixValue(ctx, image)
        xyz = block.point_cloud_output_port().Eval(ctx).xyzs().T
        finite = np.all(np.isfinite(xyz), axis=1) & (xyz[:, 2] >= 0.5) & (xyz[:, 2] <= 4.5)
        return xyz[finite]

    # Same numbers as Drake's block given the intrinsics the renderer really uses ...
    np.testing.assert_allclose(P, drake_cloud(CameraInfo(160, 120, *cam.render_intrinsics)), atol=1e-6)
    # ... and half a pixel (times z / f) away from Drake's block given the nominal CameraInfo.
    nominal = drake_cloud(cam.camera_info)
    shift = P[:, :2] - nominal[:, :2]
    np.testing.assert_allclose(shift[:, 0], 0.5 * P[:, 2] / cam.intrinsics[0], atol=1e-6)
    np.testing.assert_allclose(shift[:, 1], 0.5 * P[:, 2] / cam.intrinsics[1], atol=1e-6)


def test_renderer_principal_point_shift_is_half_a_pixel(scene):
    """Pins RENDER_PRINCIPAL_POINT_SHIFT: if a Drake upgrade changes it, this fails."""
    L = scene["images"]["label"]
    d = scene["images"]["depth"]
    fx, fy, cx, cy = scene["camera"].intrinsics
    box = L == int(scene["box"].index())
    cols, rows = np.nonzero(box.any(axis=0))[0], np.nonzero(box.any(axis=1))[0]
    # The box is centred on the optical axis: its image is symmetric about the principal point.
    assert 0.5 * (cols.min() + cols.max()) == cx - RENDER_PRINCIPAL_POINT_SHIFT
    assert 0.5 * (rows.min() + rows.max()) == cy - RENDER_PRINCIPAL_POINT_SHIFT
    # Floor pixels (plane 0.5 m below the camera): v = fy * 0.5 / z + cy' gives cy' per pixel.
    v, u = np.nonzero(L == FLOOR_LABEL)
    z = d[v, u].astype(float)
    ok = np.isfinite(z)
    np.testing.assert_allclose(v[ok] - fy * BOX_Z / z[ok], cy - RENDER_PRINCIPAL_POINT_SHIFT, atol=2e-3)


def test_point_cloud_stride_keeps_pixel_geometry(scene):
    cam = scene["camera"]
    d = scene["images"]["depth"]
    full = DepthToPointCloud(cam.config).points_camera(d)
    sub = DepthToPointCloud(cam.config, stride=4).points_camera(d)
    fx, fy, cx, cy = cam.render_intrinsics
    ref = camera_math.depth_to_points(d[::4, ::4], fx / 4, fy / 4, cx / 4, cy / 4, z_min=0.5, z_max=4.5)
    np.testing.assert_allclose(sub, ref)
    assert 0 < sub.shape[0] < full.shape[0] / 8
    with pytest.raises(ConfigError, match="stride"):
        DepthToPointCloud(cam.config, stride=0)


def test_point_cloud_is_computed_once_per_frame():
    s = build_scene(camera_config(rate_hz=10.0), human=False)
    cloud = s["camera"].point_cloud
    calls = []
    original = cloud.points_camera
    cloud.points_camera = lambda depth: calls.append(1) or original(depth)
    sim = Simulator(s["diagram"])
    for k in range(51):  # a 100 Hz consumer over 0.5 s
        sim.AdvanceTo(0.01 * k)
        point_clouds(s["camera"], sim.get_context())
    assert 5 <= len(calls) <= 7  # frames at 0, 0.1, ..., 0.5 (plus the initial empty image)


def test_point_cloud_has_no_feedthrough_surprises(scene):
    block = scene["camera"].point_cloud
    assert block.HasDirectFeedthrough(0, 0) and block.HasDirectFeedthrough(0, 1)


def test_images_are_held_between_render_events():
    # The person walks along -y (to the image right) at 2 m/s; the camera renders at 10 Hz.
    traj = base_pose_trajectory([0.0, 1.0], [[3.0, 0.9, 0.0, math.pi], [3.0, -1.1, 0.0, math.pi]])
    s = build_scene(camera_config(rate_hz=10.0), human_trajectory=traj)
    assert set(s["camera"].holds) == {"color", "depth", "label", "image_time"}
    for hold in s["camera"].holds.values():
        assert hold.period() == pytest.approx(0.1)
    sim = Simulator(s["diagram"])
    label = s["human"].label

    def frame_at(t):
        sim.AdvanceTo(t)
        im = capture(s["camera"], sim.get_context())
        return np.nonzero(im["label"] == label)[1].mean(), im["time"]

    (c0, t0), (c05, t05), (c10, t10), (c15, t15), (c19, t19) = (frame_at(t) for t in (0.0, 0.05, 0.10, 0.15, 0.19))
    # Held between renders. (The Simulator handles the update at t = 0.1 at the start of the
    # next step, so AdvanceTo(0.1) still shows the t = 0 frame.)
    assert c0 == c05 == c10 and t0 == t05 == t10 == 0.0
    assert c15 > c0 + 2.0              # the 0.1 s frame shows the person 0.2 m to the right
    assert c19 == c15 and t15 == t19 == pytest.approx(0.1)


def test_on_demand_camera_has_no_holds():
    s = build_scene(camera_config(rate_hz=0.0), human=False)
    assert s["camera"].holds == {}
    assert s["camera"].color_image.get_system() is s["camera"].sensor


def test_on_demand_camera_renders_the_same_images(scene):
    s = build_scene(camera_config(rate_hz=0.0))
    ctx = s["diagram"].CreateDefaultContext()
    im = capture(s["camera"], ctx)
    np.testing.assert_array_equal(im["label"], scene["images"]["label"])
    np.testing.assert_allclose(im["depth"], scene["images"]["depth"], atol=1e-6)


def test_one_renderer_per_scene_graph():
    s = build_scene(camera_config(), human=False, second_camera=camera_config(position=[0.0, 1.0, 0.5]))
    assert s["sg"].RendererCount() == 1 and s["sg"].HasRenderer("vtk")
    ctx = s["diagram"].CreateDefaultContext()
    d2 = capture(s["camera2"], ctx)["depth"]
    assert np.isfinite(d2).any()


def test_measure_render_ms_reports_every_image_type_and_checks_repeats(scene):
    """The timings themselves are not asserted (performance is measured by benchmarks/);
    the function must time the three image types of a camera with labels and reject repeats < 1."""
    timing = measure_render_ms(scene["camera"], scene["context"], repeats=2)
    assert set(timing) == {"first_frame_ms", "color_ms", "depth_ms", "label_ms"}
    assert all(math.isfinite(v) for v in timing.values()), timing   # NaN would mean "no label image"
    with pytest.raises(ConfigError, match="repeats=0"):
        measure_render_ms(scene["camera"], scene["context"], repeats=0)


def test_save_images_round_trip(scene, tmp_path):
    from PIL import Image

    paths = save_images(tmp_path, scene["images"])
    for key in ("color", "depth", "depth_colormap", "label"):   # every file is an image of the frame's size
        assert np.asarray(Image.open(paths[key])).shape[:2] == (120, 160), key
    depth_png = np.asarray(Image.open(paths["depth"]))
    assert depth_png.dtype == np.uint16 and depth_png.shape == (120, 160)
    np.testing.assert_array_equal(depth_png, camera_math.depth_to_uint16_mm(scene["images"]["depth"],
                                                                          z_min=0.5, z_max=4.5))
    assert depth_png[60, 80] == pytest.approx(1800, abs=2)
    color_png = np.asarray(Image.open(paths["color"]))
    np.testing.assert_array_equal(color_png, scene["images"]["color"])


def test_config_defaults_validation_and_yaml():
    cfg = RgbdCameraConfig()
    cfg.validate()
    assert (cfg.width, cfg.height, cfg.rate_hz, cfg.fov_y_deg) == (640, 480, 30.0, 43.0)
    assert (cfg.depth_min_m, cfg.depth_max_m) == (0.5, 4.5) and cfg.enabled is False
    low = RgbdCameraConfig.low_res()
    assert (low.width, low.height, low.enabled) == (160, 120, True)
    assert low.intrinsics()[0] == pytest.approx(cfg.intrinsics()[0] / 4)
    explicit = RgbdCameraConfig(fx=525.0, fy=525.0, cx=319.5, cy=239.5, rpy=[-math.pi / 2, 0.0, -math.pi / 2])
    explicit.validate()
    assert explicit.intrinsics() == (525.0, 525.0, 319.5, 239.5)
    # rpy = (-pi/2, 0, -pi/2) is the look-along-+x camera of look_at_rotation.
    np.testing.assert_allclose(explicit.X_WC_matrix()[:3, :3],
                               camera_math.look_at_rotation([0, 0, 0], [1, 0, 0]), atol=1e-15)
    for c in (cfg, explicit):
        assert load_config(RgbdCameraConfig, data=dump_config(c)) == c
    bad = [dict(width=0), dict(fov_y_deg=180.0), dict(fx=500.0), dict(rate_hz=-1.0),
           dict(depth_min_m=5.0), dict(clip_near_m=0.6), dict(look_at=[2.4, 0.9, 1.4]),
           dict(position=[0.0, 0.0]), dict(fx=500.0, fy=500.0, cx=900.0, cy=10.0)]
    for kw in bad:
        with pytest.raises(ConfigError, match="RgbdCameraConfig"):
            RgbdCameraConfig(**kw).validate()


def test_world_frame_parent():
    # The sensor is posed in the world frame with X_BS = identity (spec-ch10 §2.0).
    s = build_scene(camera_config(rate_hz=0.0), human=False)
    sensor = s["camera"].rgbd
    assert sensor.default_parent_frame_id() == SceneGraph.world_frame_id()
    np.testing.assert_allclose(sensor.default_X_PB().GetAsMatrix4(), s["camera"].config.X_WC_matrix(),
                               atol=1e-15)
    assert s["camera"].color_camera.core().sensor_pose_in_camera_body().IsExactlyIdentity()
