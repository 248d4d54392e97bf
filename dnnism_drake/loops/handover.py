"""The Chapter 9 handover loop (Figs. 9.1-9.2, spec-ch9 §3.2, §5.11) built from public blocks.

Typical use::

    from dnnism_drake.loops.handover import HandoverLoopConfig, simulate_handover, handover_metrics

    config = HandoverLoopConfig(duration=15.0)          # the 90-s scenario's first handover
    run = simulate_handover(config, progress=True)
    print(handover_metrics(run, config)["handovers_completed"])

Diagram (one sample period T_c for every discrete block, offset 0)::

    SimulatedHumanImu.imu_angles ─► HandOrientationFromImu ─► R_hb ─► HandoverReference, objects geometry
    SimulatedHumanImu.object_available ─► HandoverSupervisor
    plant.x ─► HandoverReference, HandoverSupervisor, DnnIsmController, gravity compensation
    HandoverSupervisor.phase (state) ─► HandoverReference.phase
    HandoverSupervisor.delta_g (state) ─► SimulatedHumanImu.delta_g; the payload manager
    HandoverReference.{x_ref, xdot_ref} ─► DnnIsmController ─► tau ─► (+ robot-only -tau_g) ─► plant

The controller is :class:`~dnnism_drake.control.dnn_ism.DnnIsmController` with
:func:`~dnnism_drake.control.dnn_ism_math.panda_handover_config` (Theorem 9.1) and M(q) of a
robot-only model plant (libfranka's M: the object's inertia is NOT in it). The plant has
gravity ON; the station adds the robot-only gravity torque (App. C.2), so the object's
weight and inertia are the unknown tau_h the DNN learns (P13). The payload manager
(:class:`~dnnism_drake.hri.handover.HandoverPayload`) changes the plant's payload between
``AdvanceTo`` calls on the sample grid, at the first sample after the supervisor's grasp /
release (P15). No output has a feedthrough loop: the supervisor's outputs and the
controller's come from discrete state.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import time
from typing import Optional

import numpy as np

from dnnism_drake.analysis.metrics import true_intervals
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_handover_config
from dnnism_drake.errors import ConfigError, SimulationError, as_vector, check_positive
from dnnism_drake.hri import handover_math as hm
from dnnism_drake.hri.ergonomics import ErgonomicOptimizerConfig
from dnnism_drake.hri.handover import HandoverReferenceConfig, panda_handover_reference_config
from dnnism_drake.plants.panda.parameters import EE_OFFSET, Q_MAX, Q_MIN, Q_READY
from dnnism_drake.plants.panda.station import PandaConfig

__all__ = ["HandoverLoop", "HandoverLoopConfig", "HandoverRun", "build_handover_loop", "handover_metrics",
           "plot_handover", "simulate_handover", "fit_human_arm", "robot_mass_matrix", "robot_model_plant", "sigma_spikes"]


def _handover_panda() -> PandaConfig:
    return PandaConfig(time_step=0.0, gravity=True, gravity_compensation=True, collision_geometry=False)


@dataclasses.dataclass
class HandoverLoopConfig:
    """The handover scenario (spec-ch9 §3.2); every value the dissertation omits is marked.

    Attributes:
        duration: [s]; 90 (§9.3).
        controller: the DNN-ISM of Theorem 9.1 (:func:`panda_handover_config`).
        reference: p_h*, kappa, the reference mode and q_place
            (:func:`~dnnism_drake.hri.handover.panda_handover_reference_config`; integrated mode).
        supervisor: eps_e, eps_p, gripper times [ASSUMPTION].
        objects: the objects in presentation order (YAML list of
            :class:`~dnnism_drake.hri.handover_math.HandoverObject`): mass, CoM offset, shape,
            size, IMU target; default :func:`~dnnism_drake.hri.handover_math.chapter9_objects`.
        presentation: when the operator presents them [ASSUMPTION].
        imu: the hand-orientation profile (sway, noise, heading drift) [ASSUMPTION].
        panda: the simulated Panda: continuous plant, gravity ON with the robot's own
            gravity compensation (App. C.2), reflected rotor inertia (P3).
        q0: the initial configuration; the Franka "ready" pose [ASSUMPTION].
        calibration: R_h^b(t0), 9 numbers row-major; empty = the end effector's R_e^b(q0)
            [ASSUMPTION, spec §2.4: zero initial orientation error].
        integrator_step: fixed step of the plant's semi-explicit Euler integrator [s]; 0 = the
            controller period (1 ms), as the spec's prototype.
        log_period: period of the plot logs [s] (the metrics use the full-rate logs of u,
            sigma, rho and x); 0.01.
        replay: record ``replay.html`` (robot, operator, objects) with frames every
            ``replay_period`` s.
        replay_period: [s]; 0.1.
        human_height: the operator's height for the replay's skeleton [m]; 1.75.
        ergonomic_optimizer: [EXTENSION, off by default] choose p_h* once before the task with
            the RULA-like :class:`~dnnism_drake.hri.ergonomics.ErgonomicHandoverPointOptimizer`
            (replacing the hand guiding of Assumption 9.2); when ``enabled`` its point replaces
            ``reference.p_star``.
    """

    duration: float = 90.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_handover_config)
    reference: HandoverReferenceConfig = dataclasses.field(default_factory=panda_handover_reference_config)
    supervisor: hm.HandoverSupervisorConfig = dataclasses.field(default_factory=hm.HandoverSupervisorConfig)
    objects: list[hm.HandoverObject] = dataclasses.field(default_factory=hm.chapter9_objects)
    presentation: hm.PresentationConfig = dataclasses.field(default_factory=hm.PresentationConfig)
    imu: hm.ImuProfileConfig = dataclasses.field(default_factory=hm.ImuProfileConfig)
    panda: PandaConfig = dataclasses.field(default_factory=_handover_panda)
    q0: list[float] = dataclasses.field(default_factory=lambda: Q_READY.tolist())
    calibration: list[float] = dataclasses.field(default_factory=list)
    integrator_step: float = 0.0
    log_period: float = 0.01
    replay: bool = False
    replay_period: float = 0.1
    human_height: float = 1.75
    ergonomic_optimizer: ErgonomicOptimizerConfig = dataclasses.field(default_factory=ErgonomicOptimizerConfig)

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        check_positive(where, "duration", self.duration)
        self.controller.validate(f"{where}.controller")
        if self.controller.num_states != 14 or self.controller.num_inputs != 7:
            raise ConfigError(f"{where}.controller: the Panda loop needs num_states=14, num_inputs=7; got "
                              f"{self.controller.num_states}, {self.controller.num_inputs}")
        if self.controller.model != "known_B" or self.controller.known_B_form != "M":
            raise ConfigError(f"{where}.controller: the handover loop passes the robot-only M(q) "
                              f"(model='known_B', known_B_form='M'); got model={self.controller.model!r}, "
                              f"known_B_form={self.controller.known_B_form!r}")
        self.reference.validate(f"{where}.reference", 7)
        self.supervisor.validate(f"{where}.supervisor")
        hm.check_objects(self.objects, f"{where}.objects", allow_empty=True)
        self.presentation.validate(f"{where}.presentation")
        self.imu.validate(f"{where}.imu")
        self.panda.validate()
        if self.panda.nq != 7:
            raise ConfigError(f"{where}.panda: the handover needs the 7-joint Panda (no locked joints)")
        q0 = as_vector(where, "q0", self.q0, size=7)
        if np.any(q0 < Q_MIN) or np.any(q0 > Q_MAX):
            raise ConfigError(f"{where}.q0={self.q0!r} is outside the Table C.1 limits")
        if self.calibration:
            R = as_vector(where, "calibration", self.calibration, size=9).reshape(3, 3)
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise ConfigError(f"{where}.calibration must be a rotation matrix (9 numbers, row-major)")
        check_positive(where, "integrator_step", self.integrator_step, allow_zero=True)
        check_positive(where, "log_period", self.log_period)
        check_positive(where, "replay_period", self.replay_period)
        self.ergonomic_optimizer.validate()
        if not 0.5 <= self.human_height <= 2.5:
            raise ConfigError(f"{where}.human_height={self.human_height!r} must be in [0.5, 2.5] m")


def robot_model_plant(panda_config: PandaConfig):
    """The robot-only model plant (no payload) of ``panda_config``: libfranka's model, whose M(q)
    and TCP kinematics the handover controller and reference know."""
    from dnnism_drake.loops.builders import make_control_plant

    return make_control_plant(dataclasses.replace(panda_config, payload_mass=0.0))


def robot_mass_matrix(panda_config: PandaConfig, *, plant=None):
    """``x -> M(q)`` of the robot-only model plant (:func:`robot_model_plant`, or ``plant``)."""
    plant = robot_model_plant(panda_config) if plant is None else plant
    ctx = plant.CreateDefaultContext()

    def M_of(x):
        plant.SetPositions(ctx, np.asarray(x[:7], dtype=float))
        return plant.CalcMassMatrix(ctx)

    M_of.plant = plant  # keep the model plant alive
    return M_of


def fit_human_arm(hand_position, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A standing operator facing the robot (-x) whose right hand is at ``hand_position``:
    ``(base_pose, arm_angles)`` of :class:`~dnnism_drake.hri.human.HumanBody`, fitted once by
    least squares (visual only; the hand position is not measured, Ass. 9.2).

    The right shoulder is placed 0.40 m in front of and 0.30 m above the hand (spec-ch9 §3.2),
    so the floor is below the robot's base: the robot stands on a table, as in Fig. 9.3.
    """
    from scipy.optimize import least_squares

    from dnnism_drake.hri import human_math

    p = np.asarray(hand_position, dtype=float)
    d = human_math.BodyDimensions.from_height(height)
    base = np.array([p[0] + 0.40, p[1] - d.shoulder_y, p[2] + 0.30 - d.shoulder_z, math.pi])

    def resid(v):
        arms = np.array([0.2, 0.15, 0.5, v[0], v[1], v[2]])
        return human_math.hand_position(height, base, arms, "r") - p

    sol = least_squares(resid, x0=np.array([0.6, 0.0, 1.2]), bounds=([-0.5, -0.5, 0.0], [2.5, 1.5, 2.5]))
    return base, np.array([0.2, 0.15, 0.5, sol.x[0], sol.x[1], sol.x[2]])


def _add_table(scene_graph, floor_z: float) -> None:
    """A table under the robot and the floor the operator stands on (illustration only)."""
    from pydrake.geometry import Box, GeometryInstance, MakePhongIllustrationProperties
    from pydrake.math import RigidTransform

    src = scene_graph.RegisterSource("handover_table")
    h = -float(floor_z)
    for name, size, xyz, rgba in (
            ("table", (0.8, 1.2, h), (0.1, 0.0, -0.5 * h), (0.55, 0.42, 0.3, 1.0)),
            ("floor", (3.0, 3.0, 0.01), (0.5, 0.0, -h - 0.005), (0.8, 0.8, 0.8, 1.0))):
        inst = GeometryInstance(RigidTransform(list(xyz)), Box(*size), f"handover_table::{name}")
        inst.set_illustration_properties(MakePhongIllustrationProperties(np.asarray(rgba)))
        scene_graph.RegisterAnchoredGeometry(src, inst)


@dataclasses.dataclass
class HandoverLoop:
    """The built loop: the diagram and its blocks (for users who run it themselves)."""

    diagram: object
    panda: object
    controller: object
    reference: object
    supervisor: object
    human: object
    orientation: object
    payload: object
    loggers: dict
    kinematics: object
    calibration: np.ndarray
    replay: object = None
    config: Optional[HandoverLoopConfig] = None


def build_handover_loop(config: HandoverLoopConfig, *, replay: Optional[bool] = None) -> HandoverLoop:
    """Builds the diagram of the module docstring (validated config)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    from dnnism_drake.control.dnn_ism import DnnIsmController
    from dnnism_drake.hri import handover as H
    from dnnism_drake.loops.logs import add_controller_loggers
    from dnnism_drake.plants.panda import add_panda

    config.validate()
    if config.ergonomic_optimizer.enabled:
        from dnnism_drake.hri.ergonomics import handover_point

        p = handover_point(config.ergonomic_optimizer)
        config = dataclasses.replace(config, reference=dataclasses.replace(config.reference, p_star=p.tolist()))
    Ts = float(config.controller.period)
    builder = DiagramBuilder()
    panda = add_panda(builder, config.panda)
    # the TCP kinematics of the robot-only model plant (Drake: ~20 us; the numpy DH model gives the
    # same numbers to 1e-9 but takes ~0.3 ms, twice per sample)
    model = robot_model_plant(config.panda)
    kin = H.drake_frame_kinematics(model, "panda_ee")
    q0 = np.asarray(config.q0, dtype=float)
    R0 = (np.asarray(config.calibration, dtype=float).reshape(3, 3) if config.calibration else kin(q0)[1])

    human = builder.AddNamedSystem("operator", H.SimulatedHumanImu(
        config.objects, period=Ts, hand_position=config.reference.p_star, presentation=config.presentation,
        profile=config.imu))
    orient = builder.AddNamedSystem("hand_orientation", H.HandOrientationFromImu(R0))
    ref = builder.AddNamedSystem("handover_reference", H.HandoverReference(config.reference, kin, period=Ts, nq=7))
    sup = builder.AddNamedSystem("handover_supervisor", H.HandoverSupervisor(
        config.supervisor, config.reference.q_place, period=Ts))
    ctrl = builder.AddNamedSystem("dnn_ism", DnnIsmController(config.controller, known_B=robot_mass_matrix(config.panda, plant=model),
                                                             name="dnn_ism"))
    x = panda.state_output
    builder.Connect(human.GetOutputPort("imu_angles"), orient.GetInputPort("imu_angles"))
    builder.Connect(orient.GetOutputPort("R_hb"), ref.GetInputPort("R_hb"))
    builder.Connect(x, ref.GetInputPort("x"))
    builder.Connect(sup.GetOutputPort("phase"), ref.GetInputPort("phase"))
    builder.Connect(ref.GetOutputPort("pose_error_norm"), sup.GetInputPort("pose_error_norm"))
    builder.Connect(x, sup.GetInputPort("x"))
    builder.Connect(human.GetOutputPort("object_available"), sup.GetInputPort("object_available"))
    builder.Connect(sup.GetOutputPort("delta_g"), human.GetInputPort("delta_g"))
    builder.Connect(x, ctrl.GetInputPort("x"))
    builder.Connect(ref.GetOutputPort("x_ref"), ctrl.GetInputPort("x_ref"))
    builder.Connect(ref.GetOutputPort("xdot_ref"), ctrl.GetInputPort("xdot_ref"))
    builder.Connect(ctrl.GetOutputPort("u"), panda.actuation_input)

    P = float(config.log_period)
    loggers = {
        "fast": add_controller_loggers(builder, ctrl, ("u", "sigma", "rho"), name="handover_fast_log"),
        "slow": add_controller_loggers(builder, ctrl, ("u_n", "u_r", "f_hat", "norm_ratio", "block_norms2"),
                                       period=P, name="handover_slow_log"),
        "x": LogVectorOutput(x, builder, Ts),
        "e": LogVectorOutput(ref.GetOutputPort("pose_error"), builder, P),
        "q_star": LogVectorOutput(ref.GetOutputPort("q_star"), builder, P),
        "phase": LogVectorOutput(sup.GetOutputPort("phase"), builder, Ts),
        "delta_g": LogVectorOutput(sup.GetOutputPort("delta_g"), builder, Ts),
        "n_done": LogVectorOutput(sup.GetOutputPort("n_done"), builder, Ts),
        "available": LogVectorOutput(human.GetOutputPort("object_available"), builder, Ts),
        "object_index": LogVectorOutput(human.GetOutputPort("object_index"), builder, P),
        "imu": LogVectorOutput(human.GetOutputPort("imu_angles"), builder, P),
    }
    replay_handles = None
    if config.replay if replay is None else replay:
        from dnnism_drake.hri.human import HumanConfig, add_human
        from dnnism_drake.loops.replay import add_loop_replay

        base, arms = fit_human_arm(config.reference.p_star, config.human_height)
        hcfg = HumanConfig(name="operator_body", height_m=config.human_height, position=base[:3].tolist(),
                           yaw=float(base[3]), arm_angles=arms.tolist(), proximity=False)
        body = add_human(builder, panda.scene_graph, hcfg)
        rest = arms.copy()
        rest[3:] = [0.15, 0.1, 0.4]                                   # the right arm hanging, relaxed
        arm = builder.AddNamedSystem("operator_arm", H.OperatorArmMotion(
            height=config.human_height, base_pose=base, present_angles=arms, rest_angles=rest, period=Ts))
        builder.Connect(human.GetOutputPort("object_available"), arm.GetInputPort("object_available"))
        builder.Connect(arm.GetOutputPort("arm_angles"), body.arm_angles_input)
        geo = builder.AddNamedSystem("handover_objects", H.HandoverObjectsGeometry(
            panda.scene_graph, config.objects, kin, nq=7, hand_position=config.reference.p_star,
            place_position=kin(np.asarray(config.reference.q_place))[0]))
        builder.Connect(x, geo.GetInputPort("x"))
        builder.Connect(human.GetOutputPort("object_index"), geo.GetInputPort("object_index"))
        builder.Connect(sup.GetOutputPort("delta_g"), geo.GetInputPort("delta_g"))
        builder.Connect(orient.GetOutputPort("R_hb"), geo.GetInputPort("R_hb"))
        builder.Connect(arm.GetOutputPort("hand_position"), geo.GetInputPort("hand_position"))
        builder.Connect(geo.GetOutputPort("geometry_pose"), panda.scene_graph.get_source_pose_port(geo.source_id))
        _add_table(panda.scene_graph, floor_z=float(base[2]))
        replay_handles = add_loop_replay(builder, panda.scene_graph, Ts, config.replay_period,
                                         camera_position=(0.9, -1.9, 0.9), camera_target=(0.5, 0.1, 0.2))
        replay_handles.meshcat.SetProperty("/Grid", "visible", False)
    diagram = builder.Build()
    payload = H.HandoverPayload(panda.plant, panda.payload_body, tcp_offset=EE_OFFSET)
    return HandoverLoop(diagram=diagram, panda=panda, controller=ctrl, reference=ref, supervisor=sup, human=human,
                        orientation=orient, payload=payload, loggers=loggers, kinematics=kin, calibration=R0,
                        replay=replay_handles, config=config)


@dataclasses.dataclass
class HandoverRun:
    """The logged run. Full rate (every sample t_k): ``t``, ``u`` (tau), ``sigma``, ``rho``
    (rho_hat), ``x``, ``phase``, ``delta_g``, ``n_done``, ``available``. Plot rate
    (``t_slow``): ``e`` (6, of the measured pose), ``q_star``, ``object_index``, ``imu``; the
    controller's plot-rate signals on THEIR sample times ``t_ctrl_slow``: ``u_n`` (tau_n),
    ``u_r`` (tau_r), ``f_hat`` (M^-1 Phi_hat, the acceleration-level drift estimate),
    ``norm_ratio``, ``block_norms`` (||vec V_j||). Events: ``grasp_times``, ``release_times``,
    ``available_times`` (when each object became available)."""

    t: np.ndarray
    u: np.ndarray
    sigma: np.ndarray
    rho: np.ndarray
    x: np.ndarray
    phase: np.ndarray
    delta_g: np.ndarray
    n_done: np.ndarray
    available: np.ndarray
    t_slow: np.ndarray
    t_ctrl_slow: np.ndarray
    e: np.ndarray
    q_star: np.ndarray
    u_n: np.ndarray
    u_r: np.ndarray
    f_hat: np.ndarray
    norm_ratio: np.ndarray
    block_norms: np.ndarray
    object_index: np.ndarray
    imu: np.ndarray
    grasp_times: list
    release_times: list
    available_times: list
    payload_mass: np.ndarray
    wall_time_s: float
    failure: Optional[str]
    t_end: float

    @property
    def sigma_norm(self) -> np.ndarray:
        return np.linalg.norm(self.sigma, axis=1)

    def timeseries(self, every: int = 1) -> dict:
        """The arrays for ``timeseries.npz`` (full-rate ones decimated by ``every``)."""
        k = max(int(every), 1)
        full = {n: getattr(self, n)[::k] for n in ("t", "u", "sigma", "rho", "x", "phase", "delta_g", "n_done",
                                                    "available", "payload_mass")}
        slow = {n: getattr(self, n) for n in ("t_slow", "t_ctrl_slow", "e", "q_star", "u_n", "u_r", "f_hat", "norm_ratio",
                                               "block_norms", "object_index", "imu")}
        return {**full, **slow, "grasp_times": np.asarray(self.grasp_times),
                "release_times": np.asarray(self.release_times), "available_times": np.asarray(self.available_times)}


def _edges(t, flag, rising: bool) -> list:
    f = np.asarray(flag).reshape(-1) > 0.5
    idx = np.flatnonzero(f[1:] & ~f[:-1]) + 1 if rising else np.flatnonzero(~f[1:] & f[:-1]) + 1
    return [float(t[i]) for i in idx]


def simulate_handover(config: HandoverLoopConfig, *, loop: Optional[HandoverLoop] = None, progress: bool = False,
                      desc: str = "handover") -> HandoverRun:
    """Runs the scenario: advances the simulator sample by sample and applies the payload
    manager's attach/detach at the first sample after each grasp/release (P15). A NaN or a
    solver failure ends the run early with ``failure`` set (the logs up to it are kept)."""
    from pydrake.systems.analysis import Simulator

    loop = build_handover_loop(config) if loop is None else loop
    Ts = float(config.controller.period)
    sim = Simulator(loop.diagram)
    root = sim.get_mutable_context()
    plant = loop.panda.plant
    pc = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositions(pc, loop.panda.model_instance, np.asarray(config.q0, dtype=float))
    plant.SetVelocities(pc, loop.panda.model_instance, np.zeros(7))
    loop.payload.detach(pc)
    from pydrake.systems.analysis import ResetIntegratorFromFlags

    step = float(config.integrator_step) or Ts
    ResetIntegratorFromFlags(sim, "semi_explicit_euler", step)
    sim.get_mutable_integrator().set_fixed_step_mode(True)
    sup_ctx = loop.supervisor.GetMyContextFromRoot(root)
    hum_ctx = loop.human.GetMyContextFromRoot(root)
    n_steps = int(round(config.duration / Ts))
    masses = np.zeros(n_steps + 1)
    failure = None
    bar = None
    if progress:
        import sys

        from tqdm import tqdm
        bar = tqdm(total=round(config.duration, 6), desc=desc, unit="sim s", file=sys.stderr, mininterval=0.5,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")
    t0 = time.perf_counter()
    held = False
    mass = 0.0
    k_done = 0
    try:
        sim.Initialize()
        for k in range(1, n_steps + 1):
            sim.AdvanceTo(k * Ts)
            dg = sup_ctx.get_discrete_state(0).get_value()[hm.DELTA_G] > 0.5
            if dg and not held:
                i = int(hum_ctx.get_discrete_state(0).get_value()[hm.HumanState.INDEX])
                loop.payload.attach(pc, config.objects[min(i, len(config.objects) - 1)], i)
                mass = loop.payload.mass(pc)
            elif held and not dg:
                loop.payload.detach(pc)
                mass = 0.0
            held = dg
            masses[k] = mass
            k_done = k
            if bar is not None and k % 100 == 0:
                bar.update(min(100 * Ts, bar.total - bar.n))
    except (SimulationError, RuntimeError) as err:
        failure = f"{type(err).__name__}: {err}"
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    return _collect(loop, root, masses[:k_done + 1], wall, failure, Ts)


def _collect(loop: HandoverLoop, root, masses, wall, failure, Ts) -> HandoverRun:
    fast_t, fast = loop.loggers["fast"].read(root)
    slow_t, slow = loop.loggers["slow"].read(root)

    def raw(name):
        log = loop.loggers[name].FindLog(root)
        return log.sample_times().copy(), log.data().T.copy()

    # Full-rate controller samples t_k (k = 0..N-1); the plant/supervisor logs publish at t_k
    # with the value that the update at t_{k-1} produced (state outputs) or x(t_k).
    n = fast_t.size
    X = raw("x")[1][:n]
    st = {name: raw(name)[1][:n, 0] for name in ("phase", "delta_g", "n_done", "available")}
    te, e = raw("e")
    qs, oi, imu = (raw(name)[1] for name in ("q_star", "object_index", "imu"))
    m = min(te.size, e.shape[0])
    t = fast_t
    grasp = _edges(t, st["delta_g"], True)
    release = _edges(t, st["delta_g"], False)
    avail = _edges(t, st["available"], True)
    if st["available"].size and st["available"][0] > 0.5:
        avail = [float(t[0])] + avail
    ms = np.zeros(n)
    ms[:min(n, masses.size)] = masses[:n]
    ns = min(slow_t.size, m)
    return HandoverRun(
        t=t, u=fast["u"], sigma=fast["sigma"], rho=fast["rho"][:, 0], x=X, phase=st["phase"], delta_g=st["delta_g"],
        n_done=st["n_done"], available=st["available"], t_slow=te[:m], t_ctrl_slow=slow_t[:ns], e=e[:m], q_star=qs[:m],
        u_n=slow["u_n"][:ns], u_r=slow["u_r"][:ns], f_hat=slow["f_hat"][:ns], norm_ratio=slow["norm_ratio"][:ns, 0],
        block_norms=np.sqrt(np.maximum(slow["block_norms2"][:ns], 0.0)),
        object_index=oi[:m, 0], imu=imu[:m], grasp_times=grasp, release_times=release, available_times=avail,
        payload_mass=ms, wall_time_s=float(wall), failure=failure, t_end=float(root.get_time()))


# ----------------------------------------------------------------------------- metrics
def _event_mask(t, events, window: float) -> np.ndarray:
    mask = np.zeros(t.size, dtype=bool)
    for te in events:
        mask |= (t >= te) & (t < te + window)
    return mask


def sigma_spikes(t, sigma_norm, eps: float) -> list[tuple[float, float]]:
    """Maximal intervals [start, end) with ||sigma|| > eps (end = NaN if never back below)."""
    return true_intervals(t, np.asarray(sigma_norm) > eps)


def handover_metrics(run: HandoverRun, config: HandoverLoopConfig, *, event_window: float = 3.0,
                     final_after_last_release: float = 5.0) -> dict:
    """The metrics of issue 11 (spec-ch9 §4.3 A1-A7), from the logged run.

    * ``handovers_completed``, ``grasp_times``, ``release_times``, ``available_times``;
    * ``max_time_to_reach_after_available``: per handover, grasp start (grasp - close_time)
      minus availability; the max over the completed ones (A2: <= 10 s);
    * ``final_pos_err_m``, ``final_or_err_rad``: max ||e_pos||, ||e_or|| from 5 s after the
      last release to the end (A2: 5 mm, 0.06 rad); None if not all objects were handed over;
    * ``fraction_sigma_below_eps_outside_events``: the share of samples with
      ||sigma|| <= eps_sigma among those not within 3 s after a grasp or release (A3);
    * ``max_sigma_return_time_s``: the longest spike above eps_sigma (A4: <= 3 s; inf if a
      spike never returns);
    * ``rho_hat_t0``, ``min_rho_hat``, ``max_rho_hat`` (A5), ``max_abs_tau`` (max ||tau||, A5: <=
      40 N m), ``max_weight_norm_ratio`` (max ||vec V_j|| / (Vbar_j + alpha_j), A6: <= 1),
      ``joint_limit_violations`` (samples with q outside Table C.1, A7).
    """
    eps = float(config.controller.gain.eps_sigma)
    close = float(config.supervisor.close_time)
    t = run.t
    sn = run.sigma_norm
    events = list(run.grasp_times) + list(run.release_times)
    outside = ~_event_mask(t, events, event_window)
    frac = float(np.mean(sn[outside] <= eps)) if np.any(outside) else None
    spikes = sigma_spikes(t, sn, eps)
    durations = [(b - a) if math.isfinite(b) else math.inf for a, b in spikes]
    n_done = int(run.n_done[-1]) if run.n_done.size else 0
    reach = []
    for i, tg in enumerate(run.grasp_times):
        if i < len(run.available_times):
            reach.append(float(tg - close - run.available_times[i]))
    final_pos = final_or = None
    N = len(config.objects)
    if n_done >= N and run.release_times:
        ts = run.t_slow
        sel = ts >= run.release_times[N - 1] + final_after_last_release
        if np.any(sel):
            final_pos = float(np.max(np.linalg.norm(run.e[sel, :3], axis=1)))
            final_or = float(np.max(np.linalg.norm(run.e[sel, 3:], axis=1)))
    q = run.x[:, :7]
    viol = int(np.sum(np.any((q < Q_MIN - 1e-9) | (q > Q_MAX + 1e-9), axis=1)))
    e_norm = np.linalg.norm(run.e, axis=1)
    return {
        "handovers_completed": n_done,
        "objects": N,
        "grasp_times": [float(v) for v in run.grasp_times],
        "release_times": [float(v) for v in run.release_times],
        "available_times": [float(v) for v in run.available_times],
        "time_to_reach_after_available": reach,
        "max_time_to_reach_after_available": max(reach) if reach else None,
        "final_pos_err_m": final_pos,
        "final_or_err_rad": final_or,
        "fraction_sigma_below_eps_outside_events": frac,
        "fraction_sigma_below_eps_overall": float(np.mean(sn <= eps)) if sn.size else None,
        "sigma_t0": float(sn[0]) if sn.size else None,
        "max_sigma": float(np.max(sn)) if sn.size else None,
        "sigma_spikes": len(spikes),
        "max_sigma_return_time_s": max(durations) if durations else 0.0,
        "rho_hat_t0": float(run.rho[0]) if run.rho.size else None,
        "min_rho_hat": float(np.min(run.rho)) if run.rho.size else None,
        "max_rho_hat": float(np.max(run.rho)) if run.rho.size else None,
        "final_rho_hat": float(run.rho[-1]) if run.rho.size else None,
        "max_abs_tau": float(np.max(np.linalg.norm(run.u, axis=1))) if run.u.size else None,
        "max_abs_tau_component": float(np.max(np.abs(run.u))) if run.u.size else None,
        "max_weight_norm_ratio": float(np.max(run.norm_ratio)) if run.norm_ratio.size else None,
        "joint_limit_violations": viol,
        "min_pose_error_norm": float(np.min(e_norm)) if e_norm.size else None,
        "eps_sigma": eps,
        "reference_mode": config.reference.mode,
        "gain_law": config.controller.gain.leaky_norm,
        "t_end": run.t_end,
        "failure": run.failure,
        "wall_time_s": run.wall_time_s,
        "steps": int(t.size),
    }


# ----------------------------------------------------------------------------- plots
def _grasp_spans(ax, run: HandoverRun):
    for a, b in zip(run.grasp_times, list(run.release_times) + [run.t_end] * len(run.grasp_times)):
        ax.axvspan(a, b, color="gold", alpha=0.3, lw=0)


def plot_handover(run: HandoverRun, config: HandoverLoopConfig, results, *, name: str = "fig9_4",
                  title: str = "Handover (cf. Fig. 9.4)") -> None:
    """Fig. 9.4: pose-error components with yellow spans while an object is held, ||sigma||
    with the dashed eps_sigma, and rho_hat."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    ax = axes[0]
    labels = ["$e_x$", "$e_y$", "$e_z$", r"$e_{\phi}$", r"$e_{\theta}$", r"$e_{\psi}$"]
    for i in range(6):
        ax.plot(run.t_slow, run.e[:, i], lw=1.0, ls="-" if i < 3 else "--", label=labels[i])
    _grasp_spans(ax, run)
    ax.set_ylabel("pose error [m, rad]")
    ax.legend(ncol=6, fontsize=8, loc="upper right")
    ax = axes[1]
    ax.plot(run.t, run.sigma_norm, lw=0.8, color="C0", label=r"$\|\sigma\|$")
    ax.axhline(config.controller.gain.eps_sigma, ls="--", color="k", lw=1.0, label=r"$\varepsilon_\sigma$")
    _grasp_spans(ax, run)
    ax.set_ylabel(r"$\|\sigma\|$")
    ax.legend(fontsize=8, loc="upper right")
    ax = axes[2]
    ax.plot(run.t, run.rho, lw=1.0, color="C3")
    _grasp_spans(ax, run)
    ax.set_ylabel(r"$\hat\rho$")
    ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    results.save_figure(fig, name)
    plt.close(fig)
