"""Closed loops for any plant: build, simulate with progress, logs on the sample times, replay.

The experiment kit of the library (what every Chapter 5 experiment is built from):

* builders (:mod:`.builders`): :func:`build_dnn_ism_loop` (any Drake plant + a
  DnnIsmController + any reference of :mod:`dnnism_drake.control.sources`),
  :func:`build_panda_dnn_ism`, :func:`build_panda_idc` (the computed-torque baseline),
  :func:`make_control_plant`, the :class:`Loop` they return;
* simulation (:mod:`.simulation`): :class:`SimulationConfig`, :func:`simulate_loop` ->
  :class:`LoopRun`, :func:`make_simulator`, :func:`time_loop`, :func:`diverged`,
  :func:`save_run`;
* logs (:mod:`.logs`): :func:`add_controller_loggers`, :func:`log_sampled_output` ->
  :class:`ControllerLog`, whose ``read`` returns a sampled controller's outputs on THEIR
  sample times t_k (Drake publishes before the update of the same time, so a raw log is one
  sample late; the library re-times it once);
* one plant under one sampled state-feedback controller (:mod:`.sampled`):
  :func:`simulate_sampled_loop` -> :class:`SampledRun` (the loop of the SMC comparisons:
  relay, boundary layer, super-twisting, DNN-ISM on the same plant);
* the fault-diagnosis loop of Fig. 8.2 on the Panda (:mod:`.fault_diagnosis`, Ch. 8):
  :class:`FaultDiagnosisLoopConfig`, :func:`build_fault_diagnosis_loop` ->
  :class:`FaultDiagnosisLoop`, :func:`simulate_fault_diagnosis` -> :class:`FaultDiagnosisRun`,
  :class:`SampledTcpPosition` (FE3, FE4, FE5 and any scenario of :class:`~dnnism_drake.faults.FaultEntry` s);
* the ergonomic handover of Ch. 9 on the Panda (:mod:`.handover`): :class:`HandoverLoopConfig`,
  :func:`build_handover_loop` -> :class:`HandoverLoop`, :func:`simulate_handover` ->
  :class:`HandoverRun` (the payload changed between samples), :func:`handover_metrics`,
  :func:`plot_handover` (Fig. 9.4);
* the RGB-D collision avoidance of Ch. 10 (:mod:`.collision_avoidance`):
  :class:`CollisionAvoidanceConfig`, :func:`build_collision_avoidance_loop` ->
  :class:`AvoidanceLoop`, :func:`simulate_collision_avoidance` -> :class:`AvoidanceRun`,
  :func:`avoidance_metrics`, :func:`plot_avoidance` (Fig. 10.10);
* long runs (:mod:`.long_run`): :func:`simulate_in_chunks` -> :class:`LongRun` of
  :class:`ChunkStats` (each chunk's logs reduced to statistics and cleared, so that an hour
  of simulation runs in constant memory; ``panda-soak``);
* replay (:mod:`.replay`): :func:`add_loop_replay`, :func:`save_loop_replay`,
  :func:`replay_frame_period`.

The Chapter 5 Panda loop with a reference of your own::

    import numpy as np
    from pydrake.trajectories import PiecewisePolynomial
    from dnnism_drake.control.dnn_ism_math import panda_sim_config
    from dnnism_drake.loops import SimulationConfig, build_panda_dnn_ism, simulate_loop
    from dnnism_drake.plants.panda import PandaConfig, Q_READY
    from dnnism_drake.plants.panda.references import panda_disturbance

    knots = np.stack([Q_READY, Q_READY + 0.3, Q_READY], axis=1)
    q_star = PiecewisePolynomial.CubicWithContinuousSecondDerivatives([0, 2, 4], knots,
                                                                      np.zeros(7), np.zeros(7))
    loop = build_panda_dnn_ism(panda_sim_config(), PandaConfig(effort_limits=False,
                               collision_geometry=False), q_star, disturbance=panda_disturbance())
    run = simulate_loop(loop, 4.0, SimulationConfig(), progress=True)
    print(run.q_err_norm.max(), np.abs(run.sig["sigma"]).max())
"""

from dnnism_drake.loops.builders import (Loop, build_dnn_ism_loop, build_panda_dnn_ism, build_panda_idc,
                                         make_control_plant, set_plant_state)
from dnnism_drake.loops.logs import (FULL_RATE_SIGNALS, ControllerLog, add_controller_loggers,
                                     log_sampled_output, sample_times)
from dnnism_drake.loops.replay import (REPLAY_CAMERA_POSITION, REPLAY_CAMERA_TARGET, add_loop_replay,
                                       replay_frame_period, save_loop_replay)
from dnnism_drake.loops.sampled import SampledRun, simulate_sampled_loop
from dnnism_drake.loops.simulation import (INTEGRATORS, LoopRun, SimulationConfig, collect_run, diverged,
                                           initial_state, make_simulator, run_simulator, save_run, simulate_loop,
                                           time_loop)

from dnnism_drake.loops.fault_diagnosis import (FaultDiagnosisLoop, FaultDiagnosisLoopConfig,  # noqa: E402
                                                FaultDiagnosisRun, SampledTcpPosition, build_fault_diagnosis_loop,
                                                simulate_fault_diagnosis)

from dnnism_drake.loops.handover import (HandoverLoop, HandoverLoopConfig, HandoverRun,  # noqa: E402
                                         build_handover_loop, handover_metrics, plot_handover, simulate_handover)

from dnnism_drake.loops.collision_avoidance import (AvoidanceLoop, AvoidanceRun,  # noqa: E402
                                                    CollisionAvoidanceConfig, avoidance_metrics,
                                                    build_collision_avoidance_loop, plot_avoidance,
                                                    simulate_collision_avoidance)

from dnnism_drake.loops.long_run import (ChunkStats, LongRun, chunk_statistics, clear_logs, rss_mb,  # noqa: E402
                                         simulate_in_chunks)

__all__ = [
    "ChunkStats", "LongRun", "chunk_statistics", "clear_logs", "rss_mb", "simulate_in_chunks",
    "AvoidanceLoop", "AvoidanceRun", "CollisionAvoidanceConfig", "avoidance_metrics", "build_collision_avoidance_loop",
    "plot_avoidance", "simulate_collision_avoidance",
    "HandoverLoop", "HandoverLoopConfig", "HandoverRun", "build_handover_loop", "handover_metrics", "plot_handover",
    "simulate_handover",
    "FaultDiagnosisLoop",
    "FaultDiagnosisLoopConfig",
    "FaultDiagnosisRun",
    "SampledTcpPosition",
    "build_fault_diagnosis_loop",
    "simulate_fault_diagnosis",
    "FULL_RATE_SIGNALS",
    "INTEGRATORS",
    "REPLAY_CAMERA_POSITION",
    "REPLAY_CAMERA_TARGET",
    "ControllerLog",
    "Loop",
    "LoopRun",
    "SampledRun",
    "SimulationConfig",
    "add_controller_loggers",
    "add_loop_replay",
    "build_dnn_ism_loop",
    "build_panda_dnn_ism",
    "build_panda_idc",
    "collect_run",
    "diverged",
    "initial_state",
    "log_sampled_output",
    "make_control_plant",
    "make_simulator",
    "replay_frame_period",
    "run_simulator",
    "sample_times",
    "save_loop_replay",
    "save_run",
    "set_plant_state",
    "simulate_loop",
    "simulate_sampled_loop",
    "time_loop",
]
