"""A kinematic human made of primitives, living in the SceneGraph (Ch. 9-10).

The human of Ch. 10 is the obstacle that the RGB-D camera sees and the robot avoids; in Ch. 9
it is the handover partner. Here it is a simple but recognisable person -- legs, torso, neck
and head, two 3-DoF arms with hands (:mod:`~dnnism_drake.hri.human_math`) -- registered by
:class:`HumanBody` as its own SceneGraph geometry source:

* **illustration** role (Meshcat replays) and **perception** role with one distinct
  ``RenderLabel`` (``HumanConfig.label``, default 100) so the camera renders it and the label
  image segments it;
* optional **proximity** role for distance queries (``QueryObject``
  ``ComputeSignedDistancePairClosestPoints`` / ``ComputeSignedDistanceToPoint``). Contact
  with everything else is filtered out: a MultibodyPlant aborts on contact pairs involving
  geometry it does not own, and the human is kinematic (it does not push the robot).

The pose is driven through input ports (base ``(x, y, z, yaw)`` and six arm angles), e.g. by a
``TrajectorySource`` of a ``PiecewisePolynomial`` (:func:`add_human` does the wiring).
"""


import dataclasses
import math

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.geometry import (Capsule, CollisionFilterDeclaration, Cylinder, FramePoseVector, GeometryFrame,
                              GeometryInstance, GeometrySet, MakePhongIllustrationProperties,
                              PerceptionProperties, ProximityProperties, RenderLabel, Rgba, Role, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from dnnism_drake.errors import ConfigError, as_vector, check_finite
from dnnism_drake.hri import human_math


def _rgba(where: str, name: str, value) -> list[float]:
    v = as_vector(where, name, value, size=4)
    if np.any(v < 0.0) or np.any(v > 1.0):
        raise ConfigError(f"{where}.{name}={list(value)!r} must have 4 entries in [0, 1] (RGBA)")
    return v.tolist()


@dataclasses.dataclass
class HumanConfig:
    """A standing person near the robot.

    Notes:
        [NOT GIVEN] in the dissertation (Ch. 10 shows a real person): the body shape, size
        and where the person stands. The defaults put an average adult (1.75 m) 1 m from
        the robot base, facing it, inside the default camera view; the arm pose is relaxed.
    """

    name: str = "human"
    """SceneGraph source name and prefix of the frame/geometry names."""
    height_m: float = 1.75
    """Body height in m (an average adult; segment lengths scale with it)."""
    position: list[float] = dataclasses.field(default_factory=lambda: [0.3, -0.95, 0.0])
    """Base (floor point between the feet) in world, m: 1 m beside the robot base (at the edge
    of the Panda's 0.855 m reach)."""
    yaw: float = math.pi / 2
    """Facing direction in rad about world z (pi/2 faces +y, i.e. towards the robot)."""
    arm_angles: list[float] = dataclasses.field(default_factory=lambda: [0.2, 0.15, 0.5, 0.2, 0.15, 0.5])
    """Default [flexion, abduction, elbow] of the left then right arm, rad (relaxed pose);
    used when the ``arm_angles`` input port is not connected."""
    skin_rgba: list[float] = dataclasses.field(default_factory=lambda: [0.93, 0.75, 0.62, 1.0])
    """Colour of the head, neck and hands."""
    shirt_rgba: list[float] = dataclasses.field(default_factory=lambda: [0.15, 0.45, 0.80, 1.0])
    """Colour of the torso and upper arms."""
    pants_rgba: list[float] = dataclasses.field(default_factory=lambda: [0.20, 0.20, 0.25, 1.0])
    """Colour of the legs."""
    label: int = 100
    """RenderLabel of every human pixel (distinct from the plant's body-index labels; spec
    -ch10 §5.3 uses 100+)."""
    proximity: bool = True
    """Register proximity geometry for distance queries (contact is always filtered out)."""

    def validate(self) -> None:
        where = "HumanConfig"
        if not self.name:
            raise ConfigError(f"{where}.name={self.name!r} must be a non-empty string")
        if not (isinstance(self.height_m, (int, float)) and 0.5 <= self.height_m <= 2.5):
            raise ConfigError(f"{where}.height_m={self.height_m!r} must be in [0.5, 2.5] m")
        as_vector(where, "position", self.position, size=3)
        if not math.isfinite(self.yaw):
            raise ConfigError(f"{where}.yaw={self.yaw!r} must be finite (rad)")
        as_vector(where, "arm_angles", self.arm_angles, size=6)
        for name in ("skin_rgba", "shirt_rgba", "pants_rgba"):
            _rgba(where, name, getattr(self, name))
        if not isinstance(self.label, int) or not (1 <= self.label < 32764):
            raise ConfigError(f"{where}.label={self.label!r} must be an integer in [1, 32763] "
                              "(32764+ are Drake's reserved render labels)")

    def base_pose(self) -> np.ndarray:
        """``[x, y, z, yaw]`` of the configured standing pose."""
        return np.r_[np.asarray(self.position, dtype=float), float(self.yaw)]


def _part_colour(config: HumanConfig, prim: human_math.Primitive) -> list[float]:
    if prim.name.startswith("leg"):
        return list(config.pants_rgba)
    if prim.name in ("head", "neck") or prim.name.startswith("hand") or prim.name.startswith("forearm"):
        return list(config.skin_rgba)
    return list(config.shirt_rgba)


def _shape(prim: human_math.Primitive):
    if prim.shape == "sphere":
        return Sphere(prim.dims[0])
    if prim.shape == "capsule":
        return Capsule(prim.dims[0], prim.dims[1])
    if prim.shape == "cylinder":
        return Cylinder(prim.dims[0], prim.dims[1])
    raise ConfigError(f"unknown primitive shape {prim.shape!r}")


def _rt(T: np.ndarray) -> RigidTransform:
    return RigidTransform(RotationMatrix(T[:3, :3]), T[:3, 3])


class HumanBody(LeafSystem):
    """A kinematic person: a SceneGraph geometry source whose frames follow the input pose.

    The frame poses are :func:`human_math.frame_poses` of ``(base_pose, arm_angles)``. An
    unconnected input falls back to the configured pose (``HumanConfig.position``/``yaw``
    and ``arm_angles``), so a standing person needs no wiring beyond ``geometry_pose``.

    .. pydrake_system::

        name: HumanBody
        input_ports:
        - base_pose
        - arm_angles
        output_ports:
        - geometry_pose
        - primitives

    * ``base_pose`` (4): ``[x, y, z, yaw]`` of the floor frame ``B`` in world (m, rad).
    * ``arm_angles`` (6): ``[phi_l, alpha_l, eps_l, phi_r, alpha_r, eps_r]`` (rad).
    * ``geometry_pose``: ``FramePoseVector``, connect to ``scene_graph.get_source_pose_port(
      source_id)`` (:func:`add_human` does).
    * ``primitives``: abstract ``list[(Primitive, X_WG 4x4)]``, the posed body for analytic
      ground truth (:func:`human_math.distance_to_body`).

    Args:
        scene_graph: the SceneGraph to register with (before the diagram is built).
        config: body size, pose, colours and label.
    """

    def __init__(self, scene_graph, config: HumanConfig | None = None):
        super().__init__()
        config = config if config is not None else HumanConfig()
        config.validate()
        self._config = config
        self._height = float(config.height_m)
        self._default_base = config.base_pose()
        self._default_arms = np.asarray(config.arm_angles, dtype=float)
        self._primitives = human_math.body_primitives(self._height)
        self.source_id = scene_graph.RegisterSource(config.name)
        self.frame_ids = {}
        for f in human_math.FRAMES:
            self.frame_ids[f] = scene_graph.RegisterFrame(self.source_id, GeometryFrame(f"{config.name}::{f}"))
        self.geometry_ids = {}
        label = RenderLabel(config.label)
        for prim in self._primitives:
            inst = GeometryInstance(_rt(prim.X_FG), _shape(prim), f"{config.name}::{prim.name}")
            rgba = _part_colour(config, prim)
            inst.set_illustration_properties(MakePhongIllustrationProperties(np.asarray(rgba)))
            perception = PerceptionProperties()
            perception.AddProperty("phong", "diffuse", Rgba(*rgba))
            perception.AddProperty("label", "id", label)
            inst.set_perception_properties(perception)
            if config.proximity:
                inst.set_proximity_properties(ProximityProperties())
            self.geometry_ids[prim.name] = scene_graph.RegisterGeometry(self.source_id, self.frame_ids[prim.frame], inst)
        if config.proximity:
            exclude_from_contact(scene_graph, list(self.geometry_ids.values()))

        self._base_in = self.DeclareVectorInputPort("base_pose", 4)
        self._arms_in = self.DeclareVectorInputPort("arm_angles", 6)
        deps = {self.input_port_ticket(self._base_in.get_index()),
                self.input_port_ticket(self._arms_in.get_index())}
        self.DeclareAbstractOutputPort("geometry_pose", lambda: AbstractValue.Make(FramePoseVector()),
                                       self._calc_geometry_pose, prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("primitives", lambda: AbstractValue.Make([]),
                                       self._calc_primitives, prerequisites_of_calc=deps)

    @property
    def config(self) -> HumanConfig:
        return self._config

    @property
    def label(self) -> int:
        return int(self._config.label)

    @property
    def primitives(self) -> list[human_math.Primitive]:
        return list(self._primitives)

    def _pose_inputs(self, context) -> tuple[np.ndarray, np.ndarray]:
        base = self._base_in.Eval(context) if self._base_in.HasValue(context) else self._default_base
        arms = self._arms_in.Eval(context) if self._arms_in.HasValue(context) else self._default_arms
        check_finite(self.get_name() or "HumanBody", context.get_time(), base_pose=base, arm_angles=arms)
        return np.asarray(base, dtype=float), np.asarray(arms, dtype=float)

    def frame_poses(self, context) -> dict[str, np.ndarray]:
        """World poses (4x4) of the body frames at ``context`` (this system's context)."""
        base, arms = self._pose_inputs(context)
        return human_math.frame_poses(self._height, base, arms)

    def _calc_geometry_pose(self, context, output):
        poses = self.frame_poses(context)
        fpv = output.get_mutable_value()
        fpv.clear()
        for name, fid in self.frame_ids.items():
            fpv.set_value(fid, _rt(poses[name]))

    def _calc_primitives(self, context, output):
        output.set_value(human_math.primitives_in_world(self._primitives, self.frame_poses(context)))


def exclude_from_contact(scene_graph, geometry_ids, context=None) -> None:
    """Filters contact between ``geometry_ids`` and every other proximity geometry (and within).

    Call it again (or register the human last) if proximity geometry is added afterwards.
    ``context``: apply to a SceneGraph context instead of the model.
    """
    mine = GeometrySet(list(geometry_ids))
    inspector = scene_graph.model_inspector() if context is None else scene_graph.get_query_output_port() \
        .Eval(context).inspector()
    others = [g for g in inspector.GetAllGeometryIds(Role.kProximity) if g not in set(geometry_ids)]
    decl = CollisionFilterDeclaration().ExcludeWithin(mine)
    if others:
        decl = decl.ExcludeBetween(mine, GeometrySet(others))
    manager = scene_graph.collision_filter_manager() if context is None else \
        scene_graph.collision_filter_manager(context)
    manager.Apply(decl)


@dataclasses.dataclass
class HumanHandles:
    """What :func:`add_human` added."""

    system: HumanBody
    source_id: object
    frame_ids: dict
    geometry_ids: dict
    label: int
    base_pose_input: object
    """``HumanBody`` input port (connected when a trajectory was given)."""
    arm_angles_input: object
    primitives_output: object
    base_trajectory_source: object = None
    arm_trajectory_source: object = None


def base_pose_trajectory(times, poses) -> PiecewisePolynomial:
    """A piecewise-linear base trajectory through waypoints.

    Args:
        times: ``(K,)`` strictly increasing times (s), ``K >= 2``.
        poses: ``(K, 4)`` rows ``[x, y, z, yaw]``.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    P = np.asarray(poses, dtype=float)
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise ConfigError(f"base_pose_trajectory: times={t.tolist()!r} must be >= 2 strictly increasing values")
    if P.shape != (t.size, 4) or not np.all(np.isfinite(P)):
        raise ConfigError(f"base_pose_trajectory: poses has shape {P.shape}; expected ({t.size}, 4) finite")
    return PiecewisePolynomial.FirstOrderHold(t, P.T)


def add_human(builder, scene_graph, config: HumanConfig | None = None, *, trajectory=None,
              arm_trajectory=None) -> HumanHandles:
    """Adds a :class:`HumanBody` and connects it to ``scene_graph``.

    Args:
        builder: the ``DiagramBuilder`` holding ``scene_graph``.
        scene_graph: the SceneGraph (register the robot first, so contact filtering covers it).
        config: the body (default :class:`HumanConfig`).
        trajectory: optional 4-row ``Trajectory`` of ``[x, y, z, yaw]`` (e.g.
            :func:`base_pose_trajectory`) driving ``base_pose`` through a ``TrajectorySource``.
        arm_trajectory: optional 6-row ``Trajectory`` driving ``arm_angles``.
    """
    config = config if config is not None else HumanConfig()
    body = builder.AddSystem(HumanBody(scene_graph, config))
    body.set_name(config.name)
    builder.Connect(body.GetOutputPort("geometry_pose"), scene_graph.get_source_pose_port(body.source_id))
    handles = HumanHandles(system=body, source_id=body.source_id, frame_ids=dict(body.frame_ids),
                           geometry_ids=dict(body.geometry_ids), label=body.label,
                           base_pose_input=body.GetInputPort("base_pose"),
                           arm_angles_input=body.GetInputPort("arm_angles"),
                           primitives_output=body.GetOutputPort("primitives"))
    for traj, rows, port, attr in ((trajectory, 4, handles.base_pose_input, "base_trajectory_source"),
                                   (arm_trajectory, 6, handles.arm_angles_input, "arm_trajectory_source")):
        if traj is None:
            continue
        if traj.rows() != rows or traj.cols() != 1:
            raise ConfigError(f"add_human: {attr.replace('_source', '')} has shape ({traj.rows()}, {traj.cols()}); "
                              f"expected ({rows}, 1)")
        src = builder.AddSystem(TrajectorySource(traj))
        src.set_name(f"{config.name}_{attr.replace('_source', '')}")
        builder.Connect(src.get_output_port(0), port)
        setattr(handles, attr, src)
    return handles
