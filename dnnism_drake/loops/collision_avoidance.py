"""The Chapter 10 collision-avoidance loop (Fig. 10.6, spec-ch10 §2.4-§2.8, §5.2) from public blocks.

Typical use::

    from dnnism_drake.loops.collision_avoidance import (CollisionAvoidanceConfig,
        simulate_collision_avoidance, avoidance_metrics)

    config = CollisionAvoidanceConfig(duration=12.0)
    run = simulate_collision_avoidance(config, progress=True)
    print(avoidance_metrics(run, config)["min_distance_gt_m"])

Diagram (the camera frames at t_k = k/30 s; the controller every 1 ms)::

    scripted HumanBody ──► SceneGraph ◄── Panda (gravity off: compensated by the robot, App. C)
    RgbdSensor (on demand) ──depth──► ObstaclePointCloud (t_k: Kinect noise, K^c, twin R^b(q(t_k)), (10.8))
        ──O^b──► NearestRobotObstacle (t_k + 0.1 ms: Λ, p_r, p_o, link (10.9))
        ──► PotentialFieldReference (t_k + 0.2 ms: (10.10)-(10.14), δ = [Λ < λ0], q* held)
        ──x_ref──► DnnIsmController (model-based ISM, σ re-anchored at every jump of q*) ──τ──► Panda
    OracleDynamics(x) ──f2, B──► controller (the digital twin's M, C: model="oracle")
    RobotTwinCloud(true x) + HumanBody.primitives ──► HumanRobotDistance (ground truth d_gt)

The camera pose the perception uses (``camera_pose_source``) is the true one, a perturbed one
(the calibration error a user should expect), or one given explicitly (e.g. the estimate of the
hand-eye calibration of part 2).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import time
from typing import Optional

import numpy as np

from dnnism_drake.analysis.metrics import true_intervals
from dnnism_drake.control.avoidance_math import PotentialFieldConfig
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_avoidance_config
from dnnism_drake.errors import ConfigError, SimulationError, as_vector, check_positive
from dnnism_drake.hri.script import FLOOR_Z, HumanScriptConfig, chapter10_script
from dnnism_drake.plants.panda.parameters import Q_READY, V_MAX
from dnnism_drake.plants.panda.station import PandaConfig
from dnnism_drake.vision.camera import RgbdCameraConfig
from dnnism_drake.vision.perception_math import ObstacleCloudConfig

__all__ = ["AvoidanceLoop", "AvoidanceRun", "CAMERA_POSE_SOURCES", "CollisionAvoidanceConfig", "avoidance_metrics",
           "build_collision_avoidance_loop", "perturbed_pose", "plot_avoidance", "simulate_collision_avoidance"]

CAMERA_POSE_SOURCES = ("true", "perturbed", "given", "calibrated")


def _camera() -> RgbdCameraConfig:
    return RgbdCameraConfig(enabled=True, width=320, height=240, rate_hz=0.0, position=[1.3, -1.9, 1.1],
                            look_at=[0.45, 0.05, 0.35], render_label=True)


def _panda() -> PandaConfig:
    return PandaConfig(time_step=0.0, gravity=False, collision_geometry=False)


def calibrated_camera_pose(config: "CollisionAvoidanceConfig") -> np.ndarray:
    """``X_BC`` from the markerless calibration (tier T2) of the loop's camera pose, in this
    scene's layout (floor at ``floor_z``, the 0.5 x 0.5 m bench); see ``camera_pose_source``."""
    from dnnism_drake.vision.calibration import calibrate_camera_pose
    from dnnism_drake.vision.calibration_data import CalibrationSceneConfig

    sc = CalibrationSceneConfig(floor_z=float(config.floor_z), bench_size_m=[0.5, 0.5],
                                base_xyz=list(config.panda.base_xyz), base_yaw=float(config.panda.base_rpy[2]))
    result, _ = calibrate_camera_pose(config.camera.position, config.camera.look_at, scene_config=sc)
    return np.asarray(result.X_BC, dtype=float)


@dataclasses.dataclass
class CollisionAvoidanceConfig:
    """Experiment E2 of spec-ch10 §3.2; every value the dissertation omits is marked.

    Attributes:
        duration: [s]; 40 (the script's length) [NOT GIVEN].
        controller: the "standard ISM" of spec §2.7 (:func:`panda_avoidance_config`: model-based,
            Kp = 25, Kd = 10, rho = 1.5, filtered u_r, σ re-anchored at reference jumps).
        avoidance: (10.10)-(10.14): η = 0.025, λ0 = 0.3 (§10.4), γ = 0.5 s, Δq_max = 1 rad
            [NOT GIVEN], q_d = the ready pose.
        perception: the (10.8) parameters, the crop, DBSCAN and the Kinect noise (on).
        camera: the RGB-D camera: 320 x 240 (the issue allows it; 640 x 480 is the Kinect's), on
            demand (the perception block renders one frame per update at 30 Hz), placed 2.1 m
            from the workspace at 1.1 m [NOT GIVEN].
        script: the human's waypoints (YAML-editable; :func:`chapter10_script`: (a)-(d)).
        panda: gravity OFF (the Panda compensates it, App. C.3), continuous plant integrated by
            semi-explicit Euler at ``integrator_step``.
        floor_z: the floor under the human, base frame [m]; the Panda stands on a bench (a
            standing person's hand cannot come down to the TCP at 0.49 m otherwise).
        camera_pose_source: ``true`` (the camera's real pose), ``perturbed`` (the true pose moved
            by ``camera_pose_error``: the calibration error of part 2) or ``given``
            (``camera_pose_given``, e.g. a hand-eye estimate).
        camera_pose_error: [translation m, rotation deg, seed]: the norm of the translation and
            the angle of the rotation error of ``perturbed`` (directions drawn from the seed);
            [0.02, 2.0, 0] is the issue's 2 cm / 2 deg.
        camera_pose_given: X_BC as 16 numbers (row-major 4x4) for ``given``.
            ``calibrated``: the markerless calibration of part 2 (tier T2, the committed networks
            and lookups; :func:`~dnnism_drake.vision.calibration.calibrate_camera_pose`) of a
            camera at ``camera.position`` / ``camera.look_at``, on 640x480 frames of this scene
            (the floor at ``floor_z``, the 0.5 m bench) with the robot at the three ``q_hc,i``
            before the run (spec §3.2 E2: "use the T_b^c estimated in E1").
        integrator_step: [s]; 0 = the controller period (1 ms).
        gt_period: period of the ground-truth distance [s]; 1/60.
        log_period: period of the plot logs [s]; 0.01.
        snapshots: times of the Fig. 10.9 snapshots [s]; empty = four instants chosen from
            the script (the closest approaches of its parts).
        timing_frames: frames (spread over the run) on which perception and rendering are
            timed (the same code the blocks run).
        replay: write ``replay.html`` (Meshcat: robot, human, floor and bench).
        replay_period: the frame period of ``replay.html`` [s]; 0.1.
    """

    duration: float = 40.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_avoidance_config)
    avoidance: PotentialFieldConfig = dataclasses.field(default_factory=PotentialFieldConfig)
    perception: ObstacleCloudConfig = dataclasses.field(default_factory=ObstacleCloudConfig)
    camera: RgbdCameraConfig = dataclasses.field(default_factory=_camera)
    script: HumanScriptConfig = dataclasses.field(default_factory=chapter10_script)
    panda: PandaConfig = dataclasses.field(default_factory=_panda)
    floor_z: float = FLOOR_Z
    camera_pose_source: str = "true"
    camera_pose_error: list[float] = dataclasses.field(default_factory=lambda: [0.02, 2.0, 0.0])
    camera_pose_given: list[float] = dataclasses.field(default_factory=list)
    integrator_step: float = 0.0
    gt_period: float = 1.0 / 60.0
    log_period: float = 0.01
    snapshots: list[float] = dataclasses.field(default_factory=list)
    timing_frames: int = 30
    replay: bool = False
    replay_period: float = 0.1

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        check_positive(where, "duration", self.duration)
        self.controller.validate(f"{where}.controller")
        if self.controller.num_states != 14 or self.controller.num_inputs != 7:
            raise ConfigError(f"{where}.controller: the Panda loop needs num_states=14, num_inputs=7")
        self.avoidance.validate()
        self.perception.validate()
        self.camera.validate()
        self.script.validate()
        self.panda.validate()
        if self.panda.nq != 7:
            raise ConfigError(f"{where}.panda: the avoidance needs the 7-joint Panda")
        if not (math.isfinite(self.floor_z) and -2.0 < self.floor_z <= 0.0):
            raise ConfigError(f"{where}.floor_z={self.floor_z!r} must be in (-2, 0] m")
        if self.camera_pose_source not in CAMERA_POSE_SOURCES:
            raise ConfigError(f"{where}.camera_pose_source={self.camera_pose_source!r}; allowed: {CAMERA_POSE_SOURCES}")
        err = as_vector(where, "camera_pose_error", self.camera_pose_error, size=3)
        if err[0] < 0 or err[1] < 0:
            raise ConfigError(f"{where}.camera_pose_error={self.camera_pose_error!r}: [m, deg, seed] with m, deg >= 0")
        if self.camera_pose_source == "given":
            X = as_vector(where, "camera_pose_given", self.camera_pose_given, size=16).reshape(4, 4)
            if not np.allclose(X[:3, :3] @ X[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(X[3], [0, 0, 0, 1]):
                raise ConfigError(f"{where}.camera_pose_given must be a rigid 4x4 transform (row-major)")
        for name in ("integrator_step",):
            check_positive(where, name, getattr(self, name), allow_zero=True)
        for name in ("gt_period", "log_period", "replay_period"):
            check_positive(where, name, getattr(self, name))
        for t in self.snapshots:
            if not (0.0 <= float(t) <= self.duration):
                raise ConfigError(f"{where}.snapshots: {t!r} is outside [0, duration={self.duration!r}]")
        if int(self.timing_frames) != self.timing_frames or self.timing_frames < 0:
            raise ConfigError(f"{where}.timing_frames={self.timing_frames!r} must be an integer >= 0")


def perturbed_pose(X, translation_m: float, rotation_deg: float, seed: int = 0) -> np.ndarray:
    """``X`` (4x4) moved by a translation of norm ``translation_m`` and a rotation of angle
    ``rotation_deg`` about an axis through its origin (directions from ``seed``), applied in
    the base frame: the calibration error of a camera pose estimate."""
    from dnnism_drake.hri.handover_math import rodrigues

    rng = np.random.default_rng(int(seed))
    t = rng.standard_normal(3)
    a = rng.standard_normal(3)
    T = np.asarray(X, dtype=float).copy()
    T[:3, :3] = rodrigues(math.radians(rotation_deg), a / np.linalg.norm(a)) @ T[:3, :3]
    T[:3, 3] = T[:3, 3] + translation_m * t / np.linalg.norm(t)
    return T


@dataclasses.dataclass
class AvoidanceLoop:
    """The built loop (for users who run it themselves)."""

    diagram: object
    panda: object
    camera: object
    human: object
    perception: object
    reference: object
    controller: object
    gt_twin: object
    gt_distance: object
    loggers: dict
    X_BC_true: np.ndarray
    X_BC_used: np.ndarray
    replay: object = None


def build_collision_avoidance_loop(config: CollisionAvoidanceConfig, *, replay: Optional[bool] = None) -> AvoidanceLoop:
    """Builds the diagram of the module docstring (validated config)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from dnnism_drake.control.avoidance import PotentialFieldReference
    from dnnism_drake.control.dnn_ism import DnnIsmController
    from dnnism_drake.hri.distance import HumanRobotDistance
    from dnnism_drake.hri.script import add_scripted_human
    from dnnism_drake.loops.logs import add_controller_loggers
    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.station import add_oracle
    from dnnism_drake.vision.camera import add_rgbd_camera
    from dnnism_drake.vision.perception import (NEAREST_DELAY, RobotTwinCloud, add_obstacle_perception,
                                                camera_pose_in_base)
    from dnnism_drake.vision.scene import add_floor

    config.validate()
    Ts = float(config.controller.period)
    builder = DiagramBuilder()
    panda = add_panda(builder, config.panda)
    sg = panda.scene_graph
    h = -float(config.floor_z)
    add_floor(sg, top_z=config.floor_z)
    add_floor(sg, size=(0.5, 0.5), thickness=h, top_z=0.0, rgba=(0.45, 0.45, 0.5, 1.0), label=201, name="bench")
    human = add_scripted_human(builder, sg, config.script)
    camera = add_rgbd_camera(builder, sg, config.camera, name="camera", point_cloud=False)
    X_true = np.asarray(camera_pose_in_base(config.camera, config.panda), dtype=float)
    if config.camera_pose_source == "true":
        X_used = X_true
    elif config.camera_pose_source == "perturbed":
        e = config.camera_pose_error
        X_used = perturbed_pose(X_true, e[0], e[1], int(e[2]))
    elif config.camera_pose_source == "calibrated":
        X_used = calibrated_camera_pose(config)
    else:
        X_used = np.asarray(config.camera_pose_given, dtype=float).reshape(4, 4)
    perception = add_obstacle_perception(builder, camera, panda, config.perception, X_BC=X_used)
    period = perception.cloud.period
    ref = builder.AddNamedSystem("avoidance_reference", PotentialFieldReference(
        config.avoidance, period=period, offset=2.0 * NEAREST_DELAY))
    builder.Connect(perception.cloud.GetOutputPort("x_image"), ref.GetInputPort("x"))
    for name in ("Lambda", "p_r", "p_o", "link_index", "p_r_local", "valid"):
        builder.Connect(getattr(perception, name), ref.GetInputPort(name))
    ctrl = builder.AddNamedSystem("ism", DnnIsmController(config.controller, name="ism"))
    builder.Connect(panda.state_output, ctrl.GetInputPort("x"))
    builder.Connect(ref.GetOutputPort("x_ref"), ctrl.GetInputPort("x_ref"))
    builder.Connect(ref.GetOutputPort("xdot_ref"), ctrl.GetInputPort("xdot_ref"))
    builder.Connect(ctrl.GetOutputPort("u"), panda.actuation_input)
    if config.controller.model == "oracle":
        oracle = add_oracle(builder, panda, name="twin_dynamics")
        builder.Connect(oracle.GetOutputPort("f2"), ctrl.GetInputPort("f_true"))
        builder.Connect(oracle.GetOutputPort("B_vec"), ctrl.GetInputPort("B_true"))
    # the ground truth: the twin at the TRUE state, against the posed human primitives
    gt_twin = builder.AddNamedSystem("gt_twin", RobotTwinCloud(config.perception, panda=config.panda,
                                                               period=config.gt_period))
    builder.Connect(panda.state_output, gt_twin.GetInputPort("x"))
    gt = builder.AddNamedSystem("gt_distance", HumanRobotDistance(period=config.gt_period, offset=1e-5,
                                                                  exclude_links=config.perception.excluded_links))
    builder.Connect(gt_twin.GetOutputPort("robot_cloud"), gt.GetInputPort("robot_cloud"))
    builder.Connect(human.primitives_output, gt.GetInputPort("primitives"))

    P = float(config.log_period)
    loggers = {
        "fast": add_controller_loggers(builder, ctrl, ("u", "sigma"), name="avoid_fast_log"),
        "x": LogVectorOutput(panda.state_output, builder, Ts),
        "Lambda": LogVectorOutput(perception.Lambda, builder, P),
        "valid": LogVectorOutput(perception.valid, builder, P),
        "p_r": LogVectorOutput(perception.p_r, builder, P),
        "link": LogVectorOutput(perception.link_index, builder, P),
        "flag": LogVectorOutput(ref.GetOutputPort("flag"), builder, P),
        "q_ref": LogVectorOutput(ref.GetOutputPort("q_ref"), builder, P),
        "counter": LogVectorOutput(ref.GetOutputPort("ref_counter"), builder, P),
        "n_obstacles": LogVectorOutput(perception.cloud.GetOutputPort("num_obstacle_points"), builder, P),
        "d_gt": LogVectorOutput(gt.GetOutputPort("distance"), builder, P),
        "gt_link": LogVectorOutput(gt.GetOutputPort("link_index"), builder, P),
    }
    replay_handles = None
    if config.replay if replay is None else replay:
        from dnnism_drake.loops.replay import add_loop_replay

        replay_handles = add_loop_replay(builder, sg, Ts, config.replay_period,
                                         camera_position=(1.4, -1.9, 1.0), camera_target=(0.4, 0.0, 0.3))
    diagram = builder.Build()
    return AvoidanceLoop(diagram=diagram, panda=panda, camera=camera, human=human, perception=perception,
                         reference=ref, controller=ctrl, gt_twin=gt_twin, gt_distance=gt, loggers=loggers,
                         X_BC_true=X_true, X_BC_used=np.asarray(X_used, dtype=float), replay=replay_handles)


@dataclasses.dataclass
class AvoidanceRun:
    """The logged run: full rate ``t``, ``u``, ``sigma``, ``x``; plot rate ``t_log``: ``Lambda``
    (perceived, +inf without obstacle points), ``valid``, ``p_r``, ``link``, ``flag``, ``q_ref``,
    ``counter``, ``n_obstacles``, ``d_gt`` (ground truth), ``gt_link``, ``ee_err`` (||p_e(q) -
    p_e(q_d)||, TCP); ``snapshots`` (Fig. 10.9 frames: time, RGB, label image, O^b, the pose
    used); ``timing`` (perception / render ms per timed frame)."""

    t: np.ndarray
    u: np.ndarray
    sigma: np.ndarray
    x: np.ndarray
    t_log: np.ndarray
    Lambda: np.ndarray
    valid: np.ndarray
    p_r: np.ndarray
    link: np.ndarray
    flag: np.ndarray
    q_ref: np.ndarray
    counter: np.ndarray
    n_obstacles: np.ndarray
    d_gt: np.ndarray
    gt_link: np.ndarray
    ee_err: np.ndarray
    snapshots: list
    timing: dict
    wall_time_s: float
    failure: Optional[str]
    t_end: float
    X_BC_true: Optional[np.ndarray] = None
    X_BC_used: Optional[np.ndarray] = None

    def timeseries(self, every: int = 1) -> dict:
        k = max(int(every), 1)
        out = {n: getattr(self, n)[::k] for n in ("t", "u", "sigma", "x")}
        out.update({n: getattr(self, n) for n in ("t_log", "Lambda", "valid", "p_r", "link", "flag", "q_ref",
                                                   "counter", "n_obstacles", "d_gt", "gt_link", "ee_err")})
        return out


def _snapshot_times(config: CollisionAvoidanceConfig) -> list[float]:
    if config.snapshots:
        return sorted(float(t) for t in config.snapshots)
    # the closest approach of the hand to the TCP in each part of the script (no simulation needed)
    t_grid = np.arange(0.0, config.duration, 0.05)
    hand = config.script.hand_positions(t_grid)
    from dnnism_drake.plants.panda import kinematics as K

    p_d = K.fk_ee(np.asarray(config.avoidance.q_d, dtype=float))[:3, 3]
    d = np.linalg.norm(np.asarray(hand) - p_d, axis=1)
    picks = []
    for a, b in ((0.0, 0.3), (0.3, 0.55), (0.55, 0.75), (0.75, 1.0)):
        sel = (t_grid >= a * config.duration) & (t_grid < b * config.duration)
        if np.any(sel):
            picks.append(float(t_grid[sel][np.argmin(d[sel])]))
    return picks


def simulate_collision_avoidance(config: CollisionAvoidanceConfig, *, loop: Optional[AvoidanceLoop] = None,
                                 progress: bool = False, desc: str = "collision avoidance") -> AvoidanceRun:
    """Runs the scenario with snapshots and timings; a NaN or an integrator failure ends the run
    early with ``failure`` set (the logs up to it are kept)."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    from dnnism_drake.experiments import advance_with_progress
    from dnnism_drake.vision.camera import color_array, depth_array, label_array

    loop = build_collision_avoidance_loop(config) if loop is None else loop
    Ts = float(config.controller.period)
    sim = Simulator(loop.diagram)
    root = sim.get_mutable_context()
    plant = loop.panda.plant
    pc = plant.GetMyMutableContextFromRoot(root)
    q_d = np.asarray(config.avoidance.q_d, dtype=float)
    plant.SetPositions(pc, loop.panda.model_instance, q_d)
    plant.SetVelocities(pc, loop.panda.model_instance, np.zeros(7))
    ResetIntegratorFromFlags(sim, "semi_explicit_euler", float(config.integrator_step) or Ts)
    sim.get_mutable_integrator().set_fixed_step_mode(True)
    # A snapshot is taken just after a frame's update (the image of frame t_k is re-rendered at
    # t_k + 0.5 ms, the scene having moved by < 1 mm), so its O^b is that frame's: AdvanceTo(t_k)
    # leaves the updates due at t_k pending.
    fp = 1.0 / config.camera.rate_hz if config.camera.rate_hz > 0 else 1.0 / 30.0
    snaps_at = sorted({round(math.floor(t / fp + 1e-9) * fp + 5e-4, 6) for t in _snapshot_times(config)
                       if t + 5e-4 <= config.duration})
    n_timed = int(config.timing_frames)
    timed_at = list(np.linspace(0.5, config.duration, n_timed)) if n_timed else []
    stops = sorted(set([round(t, 6) for t in snaps_at + timed_at] + [config.duration]))
    sensor = loop.camera.sensor
    sctx = sensor.GetMyContextFromRoot(root)
    cloud = loop.perception.cloud
    nearest = loop.perception.nearest
    snapshots, perc_ms, render_ms = [], [], []
    failure = None
    t0 = time.perf_counter()
    try:
        sim.Initialize()
        for t_stop in stops:
            advance_with_progress(sim, t_stop, progress=progress, desc=desc)
            t = root.get_time()
            if any(abs(t - s) < 1e-6 for s in snaps_at):
                color = color_array(sensor.color_image_output_port().Eval(sctx))
                label = label_array(sensor.label_image_output_port().Eval(sctx)) \
                    if config.camera.render_label else None
                O = np.asarray(cloud.GetOutputPort("obstacle_points").Eval(cloud.GetMyContextFromRoot(root)))
                snapshots.append({"t": float(t - 5e-4), "color": color, "label": label, "O_b": O.copy(),
                                  "X_BC": loop.X_BC_used.copy()})
            if any(abs(t - s) < 1e-6 for s in timed_at):
                r0 = time.perf_counter()
                depth = depth_array(sensor.depth_image_32F_output_port().Eval(sctx))
                r1 = time.perf_counter()
                x = plant.GetPositionsAndVelocities(pc, loop.panda.model_instance)
                k = cloud.frame_index(t)
                frame = cloud.process_frame(depth, x, k, loop.X_BC_used, time=t)
                nearest.compute(frame.obstacles, x)
                r2 = time.perf_counter()
                render_ms.append(1e3 * (r1 - r0))
                perc_ms.append(1e3 * (r2 - r1))
    except (SimulationError, RuntimeError) as err:
        failure = f"{type(err).__name__}: {err}"
    wall = time.perf_counter() - t0

    fast_t, fast = loop.loggers["fast"].read(root)

    def raw(name):
        log = loop.loggers[name].FindLog(root)
        return log.sample_times().copy(), log.data().T.copy()

    _, X = raw("x")
    n = fast_t.size
    X = X[:n]
    t_log, lam = raw("Lambda")
    m = t_log.size
    cols = {name: raw(name)[1][:m] for name in ("valid", "p_r", "link", "flag", "q_ref", "counter", "n_obstacles",
                                                "d_gt", "gt_link")}
    from dnnism_drake.hri.handover import drake_frame_kinematics
    from dnnism_drake.loops.builders import make_control_plant

    tcp = drake_frame_kinematics(make_control_plant(config.panda), "panda_ee")    # ~20 us (numpy DH: ~0.3 ms)
    p_d = tcp(q_d)[0]
    idx = np.minimum(np.round(t_log / Ts).astype(int), max(n - 1, 0))
    ee = np.array([np.linalg.norm(tcp(X[i, :7])[0] - p_d) for i in idx]) if n else np.zeros(0)
    return AvoidanceRun(
        t=fast_t, u=fast["u"], sigma=fast["sigma"], x=X, t_log=t_log, Lambda=lam[:, 0], valid=cols["valid"][:, 0],
        p_r=cols["p_r"], link=cols["link"][:, 0], flag=cols["flag"][:, 0], q_ref=cols["q_ref"],
        counter=cols["counter"][:, 0], n_obstacles=cols["n_obstacles"][:, 0], d_gt=cols["d_gt"][:, 0],
        gt_link=cols["gt_link"][:, 0], ee_err=ee, snapshots=snapshots,
        timing={"perception_ms": perc_ms, "render_ms": render_ms}, wall_time_s=float(wall), failure=failure,
        t_end=float(root.get_time()), X_BC_true=loop.X_BC_true.copy(), X_BC_used=loop.X_BC_used.copy())


# ----------------------------------------------------------------------------- metrics
def _pose_error_used(run: "AvoidanceRun"):
    """[cm, deg]: the used X_BC against the true one (None when the run does not carry them)."""
    if run.X_BC_true is None or run.X_BC_used is None:
        return None
    from dnnism_drake.vision.calibration_math import pose_error

    e = pose_error(run.X_BC_used, run.X_BC_true)
    return [e.translation_cm, e.rotation_deg]


def avoidance_metrics(run: AvoidanceRun, config: CollisionAvoidanceConfig, *, recovery_time: float = 3.0,
                      ee_tolerance: float = 0.01) -> dict:
    """The metrics of issue 12 (spec-ch10 §3.2 E2, §4).

    * ``min_distance_gt_m``: min over the run of the ground-truth distance from the whole robot
      (link 0 excluded: it is on the bench) to the human; ``min_distance_perceived_m``: min of Λ;
    * ``flag_matches_threshold``: δ = [Λ < λ0] on every logged sample with a valid pair (δ = 0
      without one), ``flag_mismatches``;
    * ``ee_err_after_intrusion_m``: the largest ||p_e - p_e,d|| at ``recovery_time`` after the
      end of an intrusion (δ 1 -> 0 with no new intrusion within ``recovery_time``), the
      ``intrusions`` and the per-intrusion errors;
    * ``max_abs_qdot`` and ``max_qdot_ratio`` (|q̇_i| / Table C.1);
    * ``max_norm_sigma_between_jumps``: max ||σ|| (σ is re-anchored at each jump of q*);
    * ``perception_ms_median``, ``perception_ms_p95``, ``render_ms_median`` on the timed frames;
    * ``camera_pose_source``, the pose error used (m, deg).
    """
    lam0 = float(config.avoidance.lambda0)
    valid = run.valid > 0.5
    want = valid & (run.Lambda < lam0)
    mism = int(np.sum((run.flag > 0.5) != want))
    intr = true_intervals(run.t_log, np.asarray(run.flag) > 0.5)
    errs = []
    for i, (a, b) in enumerate(intr):
        if not math.isfinite(b):
            continue
        nxt = intr[i + 1][0] if i + 1 < len(intr) else math.inf
        tt = b + recovery_time
        if nxt < tt or tt > run.t_log[-1]:
            continue
        errs.append(float(run.ee_err[int(np.searchsorted(run.t_log, tt))]))
    qd = np.abs(run.x[:, 7:]) if run.x.size else np.zeros((0, 7))
    sig = np.linalg.norm(run.sigma, axis=1) if run.sigma.size else np.zeros(0)
    pm, rm = np.asarray(run.timing["perception_ms"]), np.asarray(run.timing["render_ms"])
    return {
        "min_distance_gt_m": float(np.min(run.d_gt[np.isfinite(run.d_gt)])) if np.any(np.isfinite(run.d_gt)) else None,
        "min_distance_perceived_m": float(np.min(run.Lambda[valid])) if np.any(valid) else None,
        "flag_matches_threshold": bool(mism == 0),
        "flag_mismatches": mism,
        "flag_on_fraction": float(np.mean(run.flag > 0.5)) if run.flag.size else 0.0,
        "intrusions": [[a, b] for a, b in intr],
        "ee_err_after_intrusions_m": errs,
        "ee_err_after_intrusion_m": max(errs) if errs else None,
        "ee_err_final_m": float(run.ee_err[-1]) if run.ee_err.size else None,
        "max_abs_qdot": float(np.max(qd)) if qd.size else None,
        "max_qdot_ratio": float(np.max(qd / V_MAX)) if qd.size else None,
        "max_norm_sigma_between_jumps": float(np.max(sig)) if sig.size else None,
        "reference_jumps": int(run.counter[-1]) if run.counter.size else 0,
        "max_abs_tau": float(np.max(np.abs(run.u))) if run.u.size else None,
        "perception_ms_median": float(np.median(pm)) if pm.size else None,
        "perception_ms_p95": float(np.percentile(pm, 95)) if pm.size else None,
        "render_ms_median": float(np.median(rm)) if rm.size else None,
        "timed_frames": int(pm.size),
        "camera_pose_source": config.camera_pose_source,
        "camera_pose_error": list(config.camera_pose_error) if config.camera_pose_source == "perturbed" else [0, 0, 0],
        "camera_pose_error_used": _pose_error_used(run),
        "resolution": [config.camera.width, config.camera.height],
        "max_obstacle_points": int(np.max(run.n_obstacles)) if run.n_obstacles.size else 0,
        "t_end": run.t_end,
        "failure": run.failure,
        "wall_time_s": run.wall_time_s,
    }


# ----------------------------------------------------------------------------- plots
def plot_avoidance(run: AvoidanceRun, config: CollisionAvoidanceConfig, results, *, name: str = "fig10_10",
                   title: str = "Collision avoidance (cf. Fig. 10.10)") -> None:
    """Fig. 10.10: the EE-to-target distance, the robot-to-human distance (perceived Λ and the
    ground truth) with λ0 and 0.12 m, and the flag."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(run.t_log, run.ee_err, color="C0")
    axes[0].set_ylabel(r"$\|p_e - p_{e,d}\|$ [m]")
    lam = np.where(run.valid > 0.5, run.Lambda, np.nan)
    axes[1].plot(run.t_log, lam, color="C3", label=r"perceived $\Lambda$")
    axes[1].plot(run.t_log, run.d_gt, color="k", lw=0.8, label="ground truth")
    axes[1].axhline(config.avoidance.lambda0, ls="--", color="C3", lw=0.8, label=r"$\lambda_0$")
    axes[1].axhline(0.12, ls=":", color="k", lw=0.8, label="0.12 m")
    axes[1].set_ylim(0.0, max(1.0, 1.1 * config.avoidance.lambda0))
    axes[1].set_ylabel("robot-human distance [m]")
    axes[1].legend(fontsize=8, ncol=4)
    axes[2].step(run.t_log, run.flag, where="post", color="C2")
    axes[2].set_yticks([0, 1], ["reaching (0)", "avoidance (1)"])
    axes[2].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    results.save_figure(fig, name)


def snapshot_image(snapshot: dict, camera: RgbdCameraConfig) -> np.ndarray:
    """The RGB frame with O^b projected in red (Fig. 10.9) through the pose the perception used."""
    from dnnism_drake.vision.camera import render_intrinsics
    from dnnism_drake.vision.camera_math import project_points, transform_points

    img = np.asarray(snapshot["color"])[..., :3].copy()
    O = np.asarray(snapshot["O_b"])
    if O.size:
        X_CB = np.linalg.inv(snapshot["X_BC"])
        uv = project_points(transform_points(X_CB, O), *render_intrinsics(camera))
        u = np.round(uv[:, 0]).astype(int)
        v = np.round(uv[:, 1]).astype(int)
        ok = (u >= 0) & (u < img.shape[1]) & (v >= 0) & (v < img.shape[0])
        img[v[ok], u[ok]] = [255, 0, 0]
    return img


def plot_snapshots(run: AvoidanceRun, config: CollisionAvoidanceConfig, results, *, name: str = "fig10_9") -> None:
    """Fig. 10.9: the snapshots with O^b in red."""
    import matplotlib.pyplot as plt

    if not run.snapshots:
        return
    k = len(run.snapshots)
    fig, axes = plt.subplots(1, k, figsize=(3.2 * k, 2.8))
    axes = np.atleast_1d(axes)
    for ax, s in zip(axes, run.snapshots):
        ax.imshow(snapshot_image(s, config.camera))
        ax.set_title(f"t = {s['t']:.2f} s, |O| = {len(s['O_b'])}", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    results.save_figure(fig, name)
