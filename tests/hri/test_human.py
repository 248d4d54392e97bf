"""The HumanBody SceneGraph source: registration, roles, pose updates, distances, contact filter."""

import math

import numpy as np
import pytest

from pydrake.geometry import Box, Role
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, CoulombFriction
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial

from dnnism_drake.errors import ConfigError, SimulationError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.hri import human_math
from dnnism_drake.hri.human import HumanBody, HumanConfig, add_human, base_pose_trajectory


def build(config=None, *, trajectory=None, arm_trajectory=None, robot_box=True, time_step=0.0):
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, time_step=time_step)
    box = None
    if robot_box:
        # A free box (the "robot") overlapping the person's torso: contact must be filtered.
        box = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(1.0, 0.2, 0.2, 0.2))
        plant.RegisterCollisionGeometry(box, RigidTransform(), Box(0.2, 0.2, 0.2), "box", CoulombFriction(0.5, 0.5))
        plant.SetDefaultFloatingBaseBodyPose(box, RigidTransform([0.0, 0.0, 1.2]))
        plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    plant.Finalize()
    human = add_human(builder, sg, config or HumanConfig(position=[0.0, 0.0, 0.0], yaw=0.0),
                      trajectory=trajectory, arm_trajectory=arm_trajectory)
    diagram = builder.Build()
    return dict(diagram=diagram, plant=plant, sg=sg, human=human, box=box)


def query(s, context):
    return s["sg"].get_query_output_port().Eval(s["sg"].GetMyContextFromRoot(context))


def test_registration_roles_and_label():
    s = build(robot_box=False)
    inspector = s["sg"].model_inspector()
    h = s["human"]
    assert len(h.geometry_ids) == len(human_math.body_primitives(1.75)) == 11
    assert set(h.frame_ids) == set(human_math.FRAMES)
    for gid in h.geometry_ids.values():
        assert inspector.GetPerceptionProperties(gid) is not None
        assert inspector.GetIllustrationProperties(gid) is not None
        assert inspector.GetProximityProperties(gid) is not None
        assert inspector.GetPerceptionProperties(gid).GetProperty("label", "id") == h.label == 100
    assert inspector.GetName(h.source_id) == "human"
    assert inspector.NumGeometriesWithRole(Role.kProximity) == 11
    ghost = build(HumanConfig(proximity=False, name="ghost"), robot_box=False)
    assert ghost["sg"].model_inspector().NumGeometriesWithRole(Role.kProximity) == 0
    assert ghost["sg"].model_inspector().NumGeometriesWithRole(Role.kPerception) == 11


def test_default_pose_when_inputs_are_unconnected():
    cfg = HumanConfig(position=[0.5, -1.0, 0.0], yaw=0.3, arm_angles=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    s = build(cfg, robot_box=False)
    ctx = s["diagram"].CreateDefaultContext()
    q = query(s, ctx)
    expect = human_math.frame_poses(1.75, cfg.base_pose(), cfg.arm_angles)
    for name, fid in s["human"].frame_ids.items():
        np.testing.assert_allclose(q.GetPoseInWorld(fid).GetAsMatrix4(), expect[name], atol=1e-12)


def test_pose_update_moves_geometry():
    # Walk 1 m along +x in 1 s while turning by 90 deg; raise the right arm forward.
    traj = base_pose_trajectory([0.0, 1.0], [[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, math.pi / 2]])
    arms = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[0, 0, 0, 0, 0, 0],
                                                                     [0, 0, 0, math.pi / 2, 0, 0]]).T)
    s = build(trajectory=traj, arm_trajectory=arms, robot_box=False)
    sim = Simulator(s["diagram"])
    head_id = s["human"].geometry_ids["head"]
    hand_id = s["human"].geometry_ids["hand_r"]
    sim.AdvanceTo(0.0)
    q0 = query(s, sim.get_context())
    head0 = q0.GetPoseInWorld(head_id).translation().copy()
    sim.AdvanceTo(1.0)
    q1 = query(s, sim.get_context())
    head1 = q1.GetPoseInWorld(head_id).translation()
    np.testing.assert_allclose(head1 - head0, [1.0, 0.0, 0.0], atol=1e-12)
    hand1 = q1.GetPoseInWorld(hand_id).translation()
    np.testing.assert_allclose(hand1, human_math.hand_position(1.75, [1.0, 0, 0, math.pi / 2],
                                                                 [0, 0, 0, math.pi / 2, 0, 0], "r"), atol=1e-12)
    # Facing +y after the turn: the raised right arm points along world +y.
    d = human_math.BodyDimensions.from_height(1.75)
    assert hand1[1] == pytest.approx(d.upper_arm + d.forearm + 0.6 * d.hand_radius, abs=1e-12)


def test_primitives_output_and_feedthrough():
    s = build(robot_box=False)
    body = s["human"].system
    ctx = body.CreateDefaultContext()
    body.GetInputPort("base_pose").FixValue(ctx, [2.0, 0.0, 0.0, 0.0])
    prims = body.GetOutputPort("primitives").Eval(ctx)
    assert len(prims) == 11
    head = next(X for p, X in prims if p.name == "head")
    assert head[0, 3] == pytest.approx(2.0)
    assert body.HasDirectFeedthrough(0, 0) and body.HasDirectFeedthrough(1, 0)
    body.GetInputPort("base_pose").FixValue(ctx, [np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(SimulationError, match="human"):
        body.GetOutputPort("geometry_pose").Eval(ctx)


def test_distance_queries_match_the_analytic_body():
    s = build()
    ctx = s["diagram"].CreateDefaultContext()
    q = query(s, ctx)
    inspector = q.inspector()
    box_id = s["plant"].GetCollisionGeometriesForBody(s["box"])[0]
    head_id = s["human"].geometry_ids["head"]
    # Box (0.2 m cube at z = 1.2) to head sphere: vertical gap.
    d = human_math.BodyDimensions.from_height(1.75)
    head_c = 1.75 - d.head_radius
    res = q.ComputeSignedDistancePairClosestPoints(box_id, head_id)
    assert res.distance == pytest.approx(head_c - d.head_radius - 1.3, abs=1e-9)
    # Point queries against the whole body agree with human_math.distance_to_body.
    prims = s["human"].system.GetOutputPort("primitives").Eval(s["human"].system.GetMyContextFromRoot(ctx))
    rng = np.random.default_rng(0)
    human_ids = set(s["human"].geometry_ids.values())
    for p in rng.uniform([-0.6, -0.6, 0.2], [0.6, 0.6, 1.9], size=(10, 3)):
        results = [r for r in q.ComputeSignedDistanceToPoint(p) if r.id_G in human_ids]
        drake_min = min(r.distance for r in results)
        assert drake_min == pytest.approx(human_math.distance_to_body([p], prims)[0], abs=1e-6)
    # Contact with the person is filtered: no pair involves it (the plant would abort).
    assert all(inspector.GetFrameId(pair.id_A) not in s["human"].frame_ids.values()
               for pair in q.ComputeSignedDistancePairwiseClosestPoints(10.0))


@pytest.mark.parametrize("time_step", [0.0, 1e-3])
def test_plant_simulates_with_overlapping_human(time_step):
    s = build(time_step=time_step)
    sim = Simulator(s["diagram"])
    sim.AdvanceTo(0.05)  # without the filter: "GeometryId ... not known to this plant"
    X = s["plant"].EvalBodyPoseInWorld(s["plant"].GetMyContextFromRoot(sim.get_context()), s["box"])
    np.testing.assert_allclose(X.translation(), [0.0, 0.0, 1.2], atol=1e-9)  # the person does not push


def test_camera_sees_the_human_label():
    from dnnism_drake.vision.camera import RgbdCameraConfig, add_rgbd_camera, capture

    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    plant.Finalize()
    human = add_human(builder, sg, HumanConfig(position=[0.0, 0.0, 0.0], yaw=0.0))
    cam = add_rgbd_camera(builder, sg, RgbdCameraConfig.low_res(position=[3.0, 0.0, 1.0], look_at=[0, 0, 1.0],
                                                                  rate_hz=0.0), point_cloud=False)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    im = capture(cam, ctx)
    mask = im["label"] == human.label
    assert mask.sum() > 300
    rows = np.nonzero(mask.any(axis=1))[0]
    # Head to feet: 1.75 m at 3 m with fy = 152.3 px spans about 1.75 / 3 * 152.3 = 89 rows.
    assert rows.max() - rows.min() == pytest.approx(1.75 / 2.85 * cam.intrinsics[1], rel=0.1)


def test_config_validation_and_yaml():
    cfg = HumanConfig()
    cfg.validate()
    assert load_config(HumanConfig, data=dump_config(cfg)) == cfg
    for kw, match in [(dict(height_m=3.0), "height_m"), (dict(position=[0, 0]), "position"),
                      (dict(arm_angles=[0] * 5), "arm_angles"), (dict(skin_rgba=[1, 1, 1, 2]), "skin_rgba"),
                      (dict(label=32766), "label"), (dict(name=""), "name"), (dict(yaw=math.inf), "yaw")]:
        with pytest.raises(ConfigError, match=match):
            HumanConfig(**kw).validate()
    with pytest.raises(ConfigError, match="times"):
        base_pose_trajectory([0.0, 0.0], np.zeros((2, 4)))
    with pytest.raises(ConfigError, match="shape"):
        base_pose_trajectory([0.0, 1.0], np.zeros((2, 3)))
    builder = DiagramBuilder()
    _, sg = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    bad = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="expected \\(4, 1\\)"):
        add_human(builder, sg, HumanConfig(), trajectory=bad)


def test_human_body_class_is_a_leaf_system():
    builder = DiagramBuilder()
    _, sg = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    body = HumanBody(sg, HumanConfig(name="walker"))
    assert body.num_input_ports() == 2 and body.num_output_ports() == 2
    assert body.GetInputPort("base_pose").size() == 4 and body.GetInputPort("arm_angles").size() == 6
