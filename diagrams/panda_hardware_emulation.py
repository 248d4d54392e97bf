"""``panda-hardware-emulation``: the real-robot experiment of §5.6 (Figs. 5.8-5.9), emulated.

The dissertation's hardware run drives a real Franka Panda through libfranka at "more or less
800 Hz", with gravity and friction compensated by the robot, and filters the discontinuous
component with the first-order filter (2.75), μ = 0.01 s, "in order to do not cause damages
to the robot motor". Here the same controller runs on the project's Panda model:

* the sampled DnnIsmController at Ts = 1/800 s; its output u_k is discrete state, held on
  [t_k, t_k+1) (zero-order hold), and the continuous plant is integrated with fixed steps of
  Ts/10;
* average control (5.67)-(5.68): u = u_n + u_r,av with μ = 0.01 s (exact discretisation);
* effort limits ON: the plant clamps τ to Table C.1 (87 / 12 N m), as the robot does;
* Φ̂ 2 x 16 (Γ = 50), Ψ̂ 5 x 16 (Γ = 250), Kp = Kd = I, ρ = 1.5 + 0.75 ||u_n||, ς = 1e-3;
* the reference of §5.6 with analytic derivatives, the disturbance h(t) of §5.5.2
  (acceleration level), robot at rest at q*(0), 60 s.

A second run without the filter (u = u_n + u_r) gives the A4 comparison.

``replay.html``: a self-contained 3D replay (Meshcat, opens offline in a browser) of the
filtered run, 25 frames/s (``simulation.replay_period``, 32 controller periods); the
unfiltered run is not recorded. ``--set replay=false`` skips it.

metrics.json: ``rms_norm_sigma_40_60`` (filtered), ``rms_norm_sigma_40_60_unfiltered``,
``max_norm_q_err_40_60``, ``max_abs_tau`` (commanded; ``max_abs_tau_applied`` after the
clamp), ``phase2_reached`` (and ``t1``), the torque-rate figures
``max_abs_du_dt[_unfiltered]`` [N m/s], and the same figures for the other run with the
suffix ``_unfiltered``.

Notes:
    * [UNSURE] b1 = π/2, b2 = −π/4, q4* offset −3π/4, q5* frequency 3π rad/s
      (:class:`~dnnism_drake.plants.panda.references.PandaHardwareReferenceConfig`). With 3π, q̈5* peaks at
      17.8 rad/s², above joint 5's 15 rad/s² limit (not enforced by the model).
    * Expected (spec-ch5 §5.5, P5): ||σ|| ~ Ts ρ λ(C2 B) > ς at 800 Hz, so phase 2 may never
      start; it is reported, not required.
    * [NOT REPORTED] weights, initial state, a1, a2, γ_hi, projection, activation: as in
      ``panda-dnn-ism``; the plant step Ts/10 (the spec prototype's 0.125 ms).
"""

import dataclasses
import time

import numpy as np

from dnnism_drake.analysis.metrics import (
    row_norms, window_max_abs, window_max_norm, window_mean, window_rms_norm
)
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_hardware_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops import (
    LoopRun, SimulationConfig, build_panda_dnn_ism, diverged, save_loop_replay, save_run,
    simulate_loop
)
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaHardwareReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig

HW_PERIOD = 1.0 / 800.0


def hardware_controller_config(**overrides) -> DnnIsmConfig:
    """The §5.6 controller: the library preset
    :func:`~dnnism_drake.control.dnn_ism_math.panda_hardware_config` (800 Hz, Φ̂ 2 x 16, Ψ̂ 5 x 16,
    Kp = Kd = I, ρ = 1.5 + 0.75 ||u_n||, filtered u_r with μ = 0.01 s)."""
    return panda_hardware_config(**overrides)


def _panda_default() -> PandaConfig:
    return PandaConfig(effort_limits=True, collision_geometry=False)


def _sim_default() -> SimulationConfig:
    return SimulationConfig(step=HW_PERIOD / 10.0)


@dataclasses.dataclass
class PandaHardwareEmulationConfig:
    """Configuration of ``panda-hardware-emulation`` (spec-ch5 §3.4).

    Attributes:
        duration: simulated time [s]; 60 s in §5.6.
        controller: :func:`hardware_controller_config` (filtered u_r, μ = 0.01 s).
        panda: the plant; effort limits ON (the robot clamps), reflected inertia on, gravity
            off (compensated by the robot, (C.1)), no collision geometry.
        reference: the [UNSURE] constants of the §5.6 reference.
        disturbance: h(t) of §5.5.2 (the dissertation applies "the same" disturbance).
        simulation: fixed-step semi-implicit Euler at Ts/10 = 0.125 ms [NOT REPORTED; the
            spec prototype's plant step]; the controller samples at Ts.
        compare_unfiltered: also run without the filter (A4: the filtered σ RMS must not
            exceed the unfiltered one).
        replay: write ``replay.html``, a self-contained Meshcat replay of the main (filtered)
            run; ``--set replay=false`` to skip (frame period ``simulation.replay_period``).
    """

    duration: float = 60.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=hardware_controller_config)
    panda: PandaConfig = dataclasses.field(default_factory=_panda_default)
    reference: PandaHardwareReferenceConfig = dataclasses.field(default_factory=PandaHardwareReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    simulation: SimulationConfig = dataclasses.field(default_factory=_sim_default)
    compare_unfiltered: bool = True
    replay: bool = True

    def validate(self) -> None:
        w = "PandaHardwareEmulationConfig"
        if self.controller.num_states != 14 or self.controller.num_inputs != 7:
            raise ConfigError(f"{w}.controller: num_states/num_inputs must be 14/7 for the Panda")
        if self.panda.nq != 7:
            raise ConfigError(f"{w}.panda.locked_joints={self.panda.locked_joints!r}: needs all 7 joints")


def run_metrics(run: LoopRun, duration: float, sim: SimulationConfig, period: float) -> dict:
    tc = run.tc
    sig = run.sig["sigma"]
    u = run.sig["u"]
    t1v = float(run.sig["t1"][-1, 0]) if tc.size else -1.0
    du = np.abs(np.diff(u, axis=0)) / period if u.shape[0] > 1 else np.zeros((0, 7))
    m = {
        "rms_norm_sigma_40_60": window_rms_norm(tc, sig, 40.0, 60.0, duration=duration),
        "max_norm_sigma_40_60": window_max_norm(tc, sig, 40.0, 60.0, duration=duration),
        "max_norm_q_err_40_60": window_max_norm(run.t, run.x[:, :7] - run.q_ref, 40.0, 60.0, duration=duration),
        "rms_norm_q_err_40_60": window_rms_norm(run.t, run.x[:, :7] - run.q_ref, 40.0, 60.0, duration=duration),
        "max_norm_q_err_10_15": window_max_norm(run.t, run.x[:, :7] - run.q_ref, 10.0, 15.0, duration=duration),
        "max_abs_tau": float(np.max(np.abs(u))) if u.size else None,
        "max_abs_tau_applied": (float(np.max(np.abs(run.tau_applied))) if run.tau_applied is not None
                                and run.tau_applied.size else None),
        "max_abs_du_dt": float(np.max(du)) if du.size else None,
        "max_abs_du_dt_40_60": window_max_abs(tc[1:], du, 40.0, 60.0, duration=duration) if du.size else None,
        "phase2_reached": bool(t1v >= 0),
        "t1": t1v if t1v >= 0 else None,
        "diverged": diverged(run, duration, sim),
        "mean_rho_40_60": window_mean(tc, run.sig["rho"][:, 0], 40.0, 60.0, duration=duration),
        "failure": run.failure,
        "t_end": run.t_end,
        "wall_time_s": run.wall_time_s,
        "steps": run.steps,
    }
    return m


def _plots(results, cfg, runs):
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, plot_series, reference_line

    traj = cfg.reference.trajectory()
    r = runs["filtered"]
    q_ref, qd_ref, _ = traj.evaluate(r.t_x_log)
    fig, ax = figure_grid(3, 1, row_height=1.9, title="Fig. 5.8: real-robot emulation (800 Hz, μ = 0.01 s)")
    for i in range(7):
        ax[0].plot(r.t_x_log, r.x_log[:, i], lw=1.0, color=f"C{i}")
        ax[0].plot(r.t_x_log, q_ref[:, i], lw=0.8, ls="--", color=f"C{i}")
    label_axes(ax[0], "q, q* (dashed)", "rad")
    plot_series(ax[1], r.t_log, r.log["sigma"], labels=[f"σ{i + 1}" for i in range(7)])
    ax[1].set_ylim(-3e-2, 3e-2)
    label_axes(ax[1], "σ", "-")
    for name, rr in runs.items():
        ax[2].semilogy(rr.t_log, np.maximum(row_norms(rr.log["sigma"]), 1e-9), label=f"||σ|| {name}")
    reference_line(ax[2], 1e-3, label="ς = 1e-3")
    label_axes(ax[2], "||σ||", "-", xlabel=True)
    results.save_figure(finish(fig, ax[2:]), "fig5_8_tracking")
    fig, ax = figure_grid(3, 1, row_height=1.9, title="Fig. 5.9: u_n, filtered u_r (μ = 0.01 s), u")
    for a, key, name in zip(ax, ("u_n", "u_av", "u"), ("u_n", "u_r,av", "u")):
        plot_series(a, r.t_log, r.log[key], labels=[f"{name}{i + 1}" for i in range(7)] if key == "u" else None)
        label_axes(a, name, "N m", xlabel=key == "u")
    results.save_figure(finish(fig, ax[2:]), "fig5_9_control")


def run(config: PandaHardwareEmulationConfig, results, progress: bool = True) -> dict:
    t_start = time.perf_counter()
    traj = config.reference.trajectory()
    dist = config.disturbance.trajectory()
    sim = config.simulation
    variants = [("filtered", config.controller)]
    if config.compare_unfiltered:
        variants.append(("unfiltered", dataclasses.replace(
            config.controller, switching=dataclasses.replace(config.controller.switching, filtered=False))))
    runs, per = {}, {}
    for name, ctrl_cfg in variants:
        record = config.replay and name == "filtered"
        loop = build_panda_dnn_ism(ctrl_cfg, config.panda, traj, disturbance=dist,
                                   injection=config.disturbance.injection, log_period=sim.log_period,
                                   log_applied=True, replay_period=sim.replay_period if record else None)
        rr = simulate_loop(loop, config.duration, sim, progress=progress, desc=f"hardware-emulation {name}")
        if record:
            save_loop_replay(loop, results.path("replay.html"))
        runs[name] = rr
        per[name] = run_metrics(rr, config.duration, sim, float(ctrl_cfg.period))
        save_run(results, name, rr, traj)
    metrics = dict(per["filtered"])
    if "unfiltered" in per:
        for k, v in per["unfiltered"].items():
            metrics[f"{k}_unfiltered"] = v
    f, u = metrics.get("rms_norm_sigma_40_60"), metrics.get("rms_norm_sigma_40_60_unfiltered")
    metrics["a4"] = {
        "no_divergence": not metrics["diverged"],
        "q_err_le_1e-2_40_60": None if metrics["max_norm_q_err_40_60"] is None
        else bool(metrics["max_norm_q_err_40_60"] <= 1e-2),
        "rms_sigma_le_5e-2_40_60": None if f is None else bool(f <= 5e-2),
        "filtered_rms_sigma_le_unfiltered": None if (f is None or u is None) else bool(f <= u),
    }
    try:
        _plots(results, config, runs)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    metrics["wall_time_total_s"] = time.perf_counter() - t_start
    return metrics


EXPERIMENT = Experiment(
    name="panda-hardware-emulation",
    summary="§5.6 / Figs. 5.8-5.9: real-robot emulation, 800 Hz ZOH, filtered u_r, effort limits, 60 s",
    config_type=PandaHardwareEmulationConfig,
    run=run,
    seed_field="controller.seed",
)
