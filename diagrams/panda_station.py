"""``panda-station``: the Panda station with an RGB-D camera and a human (App. C, Ch. 10).

A smoke test of the whole Ch. 10 scene, not a dissertation figure: our own Panda model
(App. C) holds the ready pose q_ready = (0, -π/4, 0, -3π/4, 0, π/2, π/4) under Drake's
``InverseDynamicsController`` while a person stands next to it; the Kinect v1-like camera of
§10.4 takes one RGB-D frame of robot and person, and Meshcat records a replay.

Diagram::

    ConstantVectorSource([q_ready; 0]) ─► IDC.desired_state
    Panda station (plant + SceneGraph) ─state─► IDC.estimated_state ─τ─► station.actuation
    HumanBody ─geometry_pose─► SceneGraph ─query─► RgbdSensor (+ DepthToPointCloud)
                                          └──────► MeshcatVisualizer (recording → replay.html)
    floor (anchored SceneGraph geometry)

The IDC runs on a second plant built from the *same* :class:`PandaConfig` without a
SceneGraph (the controller's model; identical parameters, so the hold is exact up to
integration error). The run also checks the model: Drake's forward kinematics against the
modified-DH chain of Table C.2 (:mod:`dnnism_drake.plants.panda.kinematics`) at random
configurations, and the spectrum of M(q_ready).

Outputs in the results folder: ``camera_color.png``, ``camera_depth.png`` (16-bit PNG,
millimetres, 0 = invalid), ``camera_depth_colormap.png``, ``camera_label.png``,
``replay.html``, ``timeseries.npz`` (t, q, v, tau, q_err) and ``q_error.png``.
"""


import dataclasses
import math
import sys
import time

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.experiments import Experiment, advance_with_progress
from dnnism_drake.hri.human import HumanConfig
from dnnism_drake.plants.panda.station import PandaConfig
from dnnism_drake.vision.camera import RgbdCameraConfig


def _default_panda() -> PandaConfig:
    return PandaConfig(gravity=True, gravity_compensation=False)


def _default_camera() -> RgbdCameraConfig:
    return RgbdCameraConfig(enabled=True, rate_hz=0.0)


@dataclasses.dataclass
class PandaStationConfig:
    """Config of ``panda-station`` (App. C, Ch. 10 §10.4).

    Attributes:
        duration: simulated time [s] of the hold.
        panda: the Panda model. Default: gravity on and *not* compensated by the station, so
            that the IDC has work to do (it cancels gravity through its own model); the rest
            are the station defaults (continuous plant, reflected inertia, Gaz inertials).
        camera: the RGB-D camera. Default: Kinect v1-like 640x480, rendered on demand
            (``rate_hz = 0``): one frame at the end of the run, instead of 30 frames per
            simulated second (≈ 0.1 s wall each on a CPU). ``enabled = False`` skips images.
        human: the person next to the robot (in the default camera view).
        floor: add a floor slab (visible to camera and replay; no contact).
        kp, kd, ki: IDC gains per joint [1/s², 1/s, 1/s³]. Default 100 / 20 / 1: critically
            damped error dynamics ë + kd ė + kp e = 0 at ω = 10 rad/s with a slow integral
            (kd kp > ki keeps the PID loop Hurwitz) [choice; the hold is not in the thesis].
        replay: record the run with Meshcat and write ``replay.html``.
        meshcat_live: also serve the scene live on http://localhost:7000+ while running.
        replay_period: frame period of the replay [s].
        log_period: sampling period of the time series [s].
        fk_samples: number of random configurations (uniform within Table C.1) for the
            FK check; >= 20.
        seed: seed of those configurations.
        render_repeats: timed renders per image type for ``render_ms_*`` (median).

    Notes:
        [NOT IN DISS.] The hold experiment, its gains and its duration are this project's
        station check, not a dissertation experiment. The camera pose and intrinsics and the
        person's placement are [NOT GIVEN] in §10.4 (see :class:`RgbdCameraConfig` and
        :class:`HumanConfig`).
    """

    duration: float = 2.0
    panda: PandaConfig = dataclasses.field(default_factory=_default_panda)
    camera: RgbdCameraConfig = dataclasses.field(default_factory=_default_camera)
    human: HumanConfig = dataclasses.field(default_factory=HumanConfig)
    floor: bool = True
    kp: list[float] = dataclasses.field(default_factory=lambda: [100.0] * 7)
    kd: list[float] = dataclasses.field(default_factory=lambda: [20.0] * 7)
    ki: list[float] = dataclasses.field(default_factory=lambda: [1.0] * 7)
    replay: bool = True
    meshcat_live: bool = False
    replay_period: float = 1.0 / 32.0
    log_period: float = 5e-3
    fk_samples: int = 20
    seed: int = 0
    render_repeats: int = 3

    def validate(self) -> None:
        w = "PandaStationConfig"
        n = self.panda.nq
        for name in ("kp", "kd", "ki"):
            g = as_vector(w, name, getattr(self, name), size=n)
            if np.any(g < 0):
                raise ConfigError(f"{w}.{name}={list(getattr(self, name))!r} must be >= 0 ({n} joint gains)")
        if np.any(np.asarray(self.kp) <= 0) or np.any(np.asarray(self.kd) <= 0):
            raise ConfigError(f"{w}: kp={list(self.kp)!r} and kd={list(self.kd)!r} must be > 0 to hold the pose")
        if np.any(np.asarray(self.ki) >= np.asarray(self.kp) * np.asarray(self.kd)):
            raise ConfigError(f"{w}.ki={list(self.ki)!r} must be < kp*kd per joint (PID loop Hurwitz)")
        check_positive(w, "replay_period", self.replay_period)
        check_positive(w, "log_period", self.log_period)
        if not isinstance(self.fk_samples, int) or self.fk_samples < 20:
            raise ConfigError(f"{w}.fk_samples={self.fk_samples!r} must be an integer >= 20")
        if not isinstance(self.render_repeats, int) or self.render_repeats < 1:
            raise ConfigError(f"{w}.render_repeats={self.render_repeats!r} must be an integer >= 1")
        if not isinstance(self.seed, int):
            raise ConfigError(f"{w}.seed={self.seed!r} must be an integer")


def make_controller_plant(panda: PandaConfig):
    """The IDC's model: a continuous ``MultibodyPlant`` of the same Panda, no SceneGraph.

    Gravity follows the config, except that when the station compensates gravity itself
    (``gravity and gravity_compensation``) the controller must not compensate it again.
    """
    from pydrake.multibody.plant import MultibodyPlant

    from dnnism_drake.plants.panda.station import add_panda_model

    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, panda)
    if panda.gravity and panda.gravity_compensation:
        plant.set_gravity_enabled(mi, False)
    plant.Finalize()
    return plant, mi


def full_q(panda_handles, q_free) -> np.ndarray:
    """The 7 joint angles of the DH chain from the free ones (locked joints at their angle)."""
    q = np.zeros(7)
    locked = panda_handles.config.locked_map()
    for j in range(1, 8):
        if j in locked:
            q[j - 1] = locked[j]
    q[np.array(panda_handles.free_joints) - 1] = q_free
    return q


def fk_check(panda_handles, qs) -> tuple[float, float]:
    """Max position error [m] and max rotation-entry error of every link frame 1..8,
    Drake (``panda_link0`` → ``panda_link{i}``) vs :func:`kinematics.forward_kinematics`."""
    from dnnism_drake.plants.panda import kinematics

    plant, mi = panda_handles.plant, panda_handles.model_instance
    ctx = plant.CreateDefaultContext()
    base = plant.GetFrameByName("panda_link0", mi)
    frames = [plant.GetFrameByName(f"panda_link{i}", mi) for i in range(1, 9)]
    e_p, e_R = 0.0, 0.0
    for q in qs:
        plant.SetPositions(ctx, mi, q)
        dh = kinematics.forward_kinematics(full_q(panda_handles, q))
        for F, T in zip(frames, dh):
            X = plant.CalcRelativeTransform(ctx, base, F).GetAsMatrix4()
            e_p = max(e_p, float(np.linalg.norm(X[:3, 3] - T[:3, 3])))
            e_R = max(e_R, float(np.max(np.abs(X[:3, :3] - T[:3, :3]))))
    return e_p, e_R


def mass_matrix_eigs(panda_handles, q) -> tuple[float, float, float]:
    """(min eig M, max eig M, max eig M^-1) of the station plant at ``q``."""
    plant, mi = panda_handles.plant, panda_handles.model_instance
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, mi, q)
    M = plant.CalcMassMatrix(ctx)
    idx = [plant.get_joint(j).velocity_start() for j in plant.GetJointIndices(mi)
           if plant.get_joint(j).num_velocities() == 1]
    M = M[np.ix_(idx, idx)]
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    eig_inv = np.linalg.eigvalsh(np.linalg.inv(M))
    return float(eig[0]), float(eig[-1]), float(eig_inv[-1])


def build(config: PandaStationConfig):
    """Builds the diagram; returns ``(diagram, parts)`` with the handles in ``parts``."""
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

    from dnnism_drake.analysis.replay import add_replay_recorder, start_meshcat
    from dnnism_drake.hri.human import add_human
    from dnnism_drake.plants.panda.station import add_panda
    from dnnism_drake.vision.camera import add_rgbd_camera
    from dnnism_drake.vision.scene import add_floor

    builder = DiagramBuilder()
    panda = add_panda(builder, config.panda)
    sg = panda.scene_graph
    if config.floor:
        add_floor(sg)
    human = add_human(builder, sg, config.human)
    camera = add_rgbd_camera(builder, sg, config.camera) if config.camera.enabled else None

    ctrl_plant, _ = make_controller_plant(config.panda)
    idc = builder.AddNamedSystem("idc", InverseDynamicsController(
        ctrl_plant, np.asarray(config.kp, float), np.asarray(config.ki, float), np.asarray(config.kd, float),
        False))
    x_ref = np.r_[panda.q_ready, np.zeros(panda.nq)]
    ref = builder.AddNamedSystem("x_ref", ConstantVectorSource(x_ref))
    builder.Connect(ref.get_output_port(0), idc.get_input_port_desired_state())
    builder.Connect(panda.state_output, idc.get_input_port_estimated_state())
    builder.Connect(idc.get_output_port_generalized_force(), panda.actuation_input)

    x_log = LogVectorOutput(panda.state_output, builder, config.log_period)
    tau_log = LogVectorOutput(idc.get_output_port_generalized_force(), builder, config.log_period)

    replay = None
    if config.replay or config.meshcat_live:
        meshcat = start_meshcat()
        if config.meshcat_live:
            print(f"panda-station: Meshcat at {meshcat.web_url()}", file=sys.stderr)
        replay = add_replay_recorder(builder, sg, meshcat=meshcat, publish_period=config.replay_period,
                                     live=config.meshcat_live)
    diagram = builder.Build()
    parts = dict(panda=panda, human=human, camera=camera, idc=idc, ctrl_plant=ctrl_plant,
                 x_log=x_log, tau_log=tau_log, replay=replay, x_ref=x_ref)
    return diagram, parts


def _plot_q_error(t, q_err):
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, plot_series

    fig, (ax,) = figure_grid(1, row_height=2.6, title="panda-station: hold at q_ready (IDC)")
    plot_series(ax, t, q_err, labels=[f"q{i + 1}" for i in range(q_err.shape[1])])
    label_axes(ax, "q − q_ready", "rad", xlabel=True)
    return finish(fig, [ax])


def run(config: PandaStationConfig, results, progress: bool = True) -> dict:
    """Builds and simulates the station; writes images, replay, time series and plot.

    Returns the metrics:

    * ``fk_max_error_m``, ``fk_max_rotation_error``: max over ``fk_samples`` random
      configurations (plus q_ready and the clipped zero pose) and over link frames 1..8 of
      the position error [m] / largest rotation-matrix entry error, Drake vs the modified-DH
      chain (Table C.2).
    * ``mass_matrix_min_eig``, ``mass_matrix_max_eig``, ``inv_mass_matrix_max_eig``: the
      spectrum of M(q_ready) [kg m²] and the largest eigenvalue of M^-1 (the gain-scale of
      the ISM designs, App. C).
    * ``render_first_frame_ms``, ``render_ms_color``, ``render_ms_depth``, ``render_ms_label``:
      wall time of one render (first frame; then the median of ``render_repeats``).
    * ``camera_human_pixels``, ``camera_robot_pixels``, ``camera_valid_depth_fraction``.
    * ``max_abs_q_err_rad``, ``final_abs_q_err_rad``: max |q − q_ready| over the run / at
      the end; ``max_abs_v_rad_s``, ``max_abs_tau_nm``; ``sim_wall_s``.
    """
    from pydrake.systems.analysis import Simulator

    from dnnism_drake.analysis.replay import save_replay
    from dnnism_drake.vision.camera import capture, measure_render_ms, save_images

    config.validate()
    diagram, parts = build(config)
    panda, camera, human = parts["panda"], parts["camera"], parts["human"]
    metrics: dict = {}

    rng = np.random.default_rng(config.seed)
    qs = rng.uniform(panda.q_min, panda.q_max, size=(config.fk_samples, panda.nq))
    qs = np.vstack([qs, panda.q_ready, np.clip(np.zeros(panda.nq), panda.q_min, panda.q_max)])
    metrics["fk_max_error_m"], metrics["fk_max_rotation_error"] = fk_check(panda, qs)
    metrics["fk_configurations"] = int(qs.shape[0])
    m_min, m_max, minv_max = mass_matrix_eigs(panda, panda.q_ready)
    metrics["mass_matrix_min_eig"] = m_min
    metrics["mass_matrix_max_eig"] = m_max
    metrics["inv_mass_matrix_max_eig"] = minv_max

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if camera is not None:
        t0 = time.perf_counter()
        timing = measure_render_ms(camera, context, repeats=config.render_repeats)
        metrics["render_first_frame_ms"] = timing["first_frame_ms"]
        metrics["render_ms_color"] = timing["color_ms"]
        metrics["render_ms_depth"] = timing["depth_ms"]
        metrics["render_ms_label"] = timing["label_ms"]
        metrics["render_timing_wall_s"] = time.perf_counter() - t0
    else:
        for k in ("render_first_frame_ms", "render_ms_color", "render_ms_depth", "render_ms_label"):
            metrics[k] = math.nan

    simulator.Initialize()
    t_sim0 = time.perf_counter()
    advance_with_progress(simulator, config.duration, progress=progress, desc="panda-station")
    metrics["sim_wall_s"] = time.perf_counter() - t_sim0

    if camera is not None:
        images = capture(camera, context)
        save_images(results.dir, images, prefix="camera", z_min=config.camera.depth_min_m,
                    z_max=config.camera.depth_max_m)
        if "label" in images:
            robot_labels = [int(b) for b in panda.plant.GetBodyIndices(panda.model_instance)]
            metrics["camera_human_pixels"] = int(np.count_nonzero(images["label"] == human.label))
            metrics["camera_robot_pixels"] = int(np.count_nonzero(np.isin(images["label"], robot_labels)))
        d = images["depth"]
        metrics["camera_valid_depth_fraction"] = float(np.mean(np.isfinite(d) & (d > 0)))
    if parts["replay"] is not None and config.replay:
        save_replay(parts["replay"], results.path("replay.html"))

    xl = parts["x_log"].FindLog(context)
    tl = parts["tau_log"].FindLog(context)
    t = xl.sample_times()
    x = xl.data().T
    nq = panda.nq
    q, v = x[:, :nq], x[:, nq:]
    q_err = q - panda.q_ready
    tau = tl.data().T
    results.save_timeseries(t=t, q=q, v=v, tau=tau, q_err=q_err, q_ready=panda.q_ready)
    results.save_figure(_plot_q_error(t, q_err), "q_error")
    metrics["max_abs_q_err_rad"] = float(np.max(np.abs(q_err))) if q_err.size else math.nan
    metrics["max_abs_v_rad_s"] = float(np.max(np.abs(v))) if v.size else math.nan
    metrics["final_abs_q_err_rad"] = float(np.max(np.abs(q_err[-1]))) if q_err.size else math.nan
    metrics["max_abs_tau_nm"] = float(np.max(np.abs(tau))) if tau.size else math.nan
    return metrics


EXPERIMENT = Experiment(
    name="panda-station",
    summary="App. C / Ch. 10 §10.4: our Panda held at q_ready by Drake's IDC, Kinect-like RGB-D frame "
            "with a human in view, Meshcat replay, FK vs modified-DH check",
    config_type=PandaStationConfig,
    run=run,
)
