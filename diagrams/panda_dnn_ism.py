"""``panda-dnn-ism``: DNN-ISM on the simulated Franka Panda, §5.5.2, Figs. 5.5-5.7.

The two-phase DNN-ISM (scheme S3: weights adapted until t1, then frozen and the gain adapted
by (5.60)) tracks q*(t) of §5.5.2 under the matched disturbance h(t) at acceleration level
(5.1), on the project's Panda model (Gaz et al. inertials, reflected rotor inertia ON) with
gravity compensated, 15 s at Ts = 1e-4 s (150,000 controller samples). Diagram::

    reference (Sine) --x*, x*'--> DnnIsmController --u--> Panda (MbP, continuous) --x--> controller
    h(t) (Sine) --> M(q) h (InverseDynamics at [q; 0]) --> applied generalized force

Three runs of the same seed (the last two can be switched off):

* ``adaptive``: the experiment, checked against A3 (spec-ch5 §4.2 as amended in §7);
* ``frozen``: the same controller with adaptation disabled (weights frozen at t0; phase 2,
  the gain adaptation, from t0 as in review-ch5 §2.5), for A3(f): the adaptive run's mean ρ
  over [5, 15] s must be <= 0.9x the frozen run's;
* ``rotor_off``: the adaptive controller on the link-side-only model (reflected inertia
  OFF), a reported variant with no acceptance target (review-ch5 §2.4: not reachable).

metrics.json (adaptive run unless the key says otherwise): ``max_norm_sigma_after_2s``,
``max_norm_q_err_after_5s``, ``mean_rho_5_15``, ``mean_rho_5_15_frozen``,
``rho_ratio_adaptive_over_frozen``, ``t1``, ``diverged``, ``max_abs_tau``,
``max_abs_tau_after_1s``, ``sigma_t0``, ``fraction_below_varsigma_after_t1``, the same
figures for the variants under ``frozen_*`` / ``rotor_off_*``, and ``wall_time_s`` = the
wall time of the adaptive run's 150,000 steps (``wall_time_total_s`` for all runs). A
window the (shortened) run does not reach is ``null``.

``replay.html``: a self-contained 3D replay (Meshcat, opens offline in a browser) of the
adaptive run, 25 frames/s (``simulation.replay_period``); the frozen and rotor-off runs
look the same to the eye and are not recorded. ``--set replay=false`` skips it.

Notes:
    * [UNSURE] reference constants a1 = π/2, a2 = −π/4, a4 = −5π/6, a6 = π/2, a7 = −π/4
      (:class:`~diagrams._ch5_panda.PandaSimReferenceConfig`); a6 = π/2 rather than the
      literal π/4 keeps q6* inside joint 6's range.
    * [NOT REPORTED] q(0) = q*(0), q̇(0) = 0; weights N(0, 0.1²) with the Ψ̂ output bias vec(I_7);
      T_arm = T_dwell = 0.5 s; a1 = a2 = 0.1, γ_hi = 5; projection on; tanh; the integrator
      (fixed-step semi-implicit Euler at 1e-4 s, as PyBullet's). See the config classes.
    * Effort limits are OFF (PyBullet's torque control, which the dissertation used, does
      not clamp; spec-ch5 §5.4, P18); the hardware emulation keeps them.
"""

import dataclasses
import time

import numpy as np

from diagrams import _ch5_panda as C
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.plants.panda.station import PandaConfig


def _panda_default() -> PandaConfig:
    return PandaConfig(effort_limits=False, collision_geometry=False)


@dataclasses.dataclass
class PandaDnnIsmConfig:
    """Configuration of ``panda-dnn-ism`` (spec-ch5 §3.3).

    Attributes:
        duration: simulated time [s]; 15 s in §5.5.2.
        controller: the DNN-ISM controller; default :func:`panda_sim_config` (3 x 16 tanh
            nets, Γ_Φ = 50, Γ_Ψ = 250, Kp = Kd = 5 I, ρ = 0.5 + 1.5 ||u_n||, ς = 1e-3,
            Ts = 1e-4; its [NOT REPORTED] choices are documented there).
        panda: the plant. Defaults: reflected inertia on (project decision, review-ch5 §2);
            gravity off (compensated, (C.1)); effort limits OFF (PyBullet does not clamp,
            spec-ch5 P18); no collision geometry (no contact in this experiment, and the
            geometry queries cost time); continuous plant (time_step 0).
        reference: the [UNSURE] constants of q*(t).
        disturbance: h(t) and its injection point (acceleration level by default, (5.1)).
        simulation: integrator, logging, divergence criterion.
        compare_frozen: also run the same seed with the weights frozen at t0 (A3(f)).
        frozen_phase2_from_t0: in the frozen run, start phase 2 (gain adaptation (5.60))
            at t0 (T_arm = T_dwell = 0), exactly the review's "weights frozen at t0" run
            (review-ch5 §2.5); False keeps the supervisor's arming and dwell.
        rotor_off_variant: also run the adaptive controller with reflected inertia OFF
            (reported only; review-ch5 §2.4).
        plot_torque_limit: the |u| axis limit of the Fig. 5.6 plot [N m] (the dissertation's
            axes are clipped too; spikes are reported in metrics.json).
        replay: write ``replay.html``, a self-contained Meshcat replay of the main (adaptive)
            run; ``--set replay=false`` to skip (frame period ``simulation.replay_period``).
    """

    duration: float = 15.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_sim_config)
    panda: PandaConfig = dataclasses.field(default_factory=_panda_default)
    reference: C.PandaSimReferenceConfig = dataclasses.field(default_factory=C.PandaSimReferenceConfig)
    disturbance: C.PandaDisturbanceConfig = dataclasses.field(default_factory=C.PandaDisturbanceConfig)
    simulation: C.SimulationConfig = dataclasses.field(default_factory=C.SimulationConfig)
    compare_frozen: bool = True
    frozen_phase2_from_t0: bool = True
    rotor_off_variant: bool = True
    plot_torque_limit: float = 20.0
    replay: bool = True

    def validate(self) -> None:
        w = "PandaDnnIsmConfig"
        if self.controller.num_states != 14 or self.controller.num_inputs != 7:
            raise ConfigError(f"{w}.controller: num_states={self.controller.num_states!r}, num_inputs="
                              f"{self.controller.num_inputs!r}; the Panda needs 14 and 7")
        if self.panda.nq != 7:
            raise ConfigError(f"{w}.panda.locked_joints={self.panda.locked_joints!r}: "
                              "this experiment needs all 7 joints")
        if not (isinstance(self.plot_torque_limit, (int, float)) and self.plot_torque_limit > 0):
            raise ConfigError(f"{w}.plot_torque_limit={self.plot_torque_limit!r} must be > 0")


def frozen_controller(cfg: DnnIsmConfig, phase2_from_t0: bool = True) -> DnnIsmConfig:
    """The same controller with adaptation disabled (weights frozen at t0)."""
    out = dataclasses.replace(cfg, adapt_weights=False)
    if phase2_from_t0:
        out = dataclasses.replace(out, supervisor=dataclasses.replace(cfg.supervisor, t_arm=0.0, t_dwell=0.0))
    return out


def run_metrics(run: C.LoopRun, duration: float, sim: C.SimulationConfig, varsigma: float) -> dict:
    """The A3 figures of one run (None for windows the run does not reach)."""
    s_norm = C.row_norms(run.sig["sigma"])
    tc = run.tc
    rho = run.sig["rho"][:, 0]
    t1v = float(run.sig["t1"][-1, 0]) if tc.size else -1.0
    t1 = t1v if t1v >= 0 else None
    after = None
    if t1 is not None:
        m = tc > t1
        after = float(np.mean(s_norm[m] < varsigma)) if np.any(m) else None
    u = run.sig["u"]
    return {
        "max_norm_sigma_after_2s": C.window_max_norm(tc, run.sig["sigma"], 2.0, duration=duration),
        "max_norm_q_err_after_5s": C.window_max_norm(run.t, run.x[:, :7] - run.q_ref, 5.0, duration=duration),
        "mean_rho_5_15": C.window_mean(tc, rho, 5.0, 15.0, duration=duration),
        "t1": t1,
        "diverged": C.diverged(run, duration, sim),
        "max_abs_tau": float(np.max(np.abs(u))) if u.size else None,
        "max_abs_tau_after_1s": C.window_max_abs(tc, u, 1.0, duration=duration),
        "sigma_t0": float(s_norm[0]) if s_norm.size else None,
        "mean_norm_sigma_after_2s": C.window_mean(tc, s_norm, 2.0, duration=duration),
        "max_norm_q_err_2_5": C.window_max_norm(run.t, run.x[:, :7] - run.q_ref, 2.0, 5.0, duration=duration),
        "fraction_below_varsigma_after_t1": after,
        "rho_hat_end": run.sig["rho_hat"][-1].tolist() if tc.size else None,
        "t_end": run.t_end,
        "failure": run.failure,
    }


def _plots(results, cfg: PandaDnnIsmConfig, runs: dict) -> None:
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, plot_series, reference_line

    traj = cfg.reference.trajectory()
    r = runs["adaptive"]
    tl = r.t_log
    tx = r.t_x_log
    q_ref, qd_ref, _ = traj.evaluate(tx)
    # Fig. 5.5: q, qdot, sigma
    fig, ax = figure_grid(4, 1, row_height=1.8, title="Fig. 5.5: Panda, DNN-ISM: tracking and sliding variable")
    for i in range(7):
        ax[0].plot(tx, r.x_log[:, i], lw=1.0, color=f"C{i}")
        ax[0].plot(tx, q_ref[:, i], lw=0.8, ls="--", color=f"C{i}")
        ax[1].plot(tx, r.x_log[:, 7 + i], lw=1.0, color=f"C{i}")
        ax[1].plot(tx, qd_ref[:, i], lw=0.8, ls="--", color=f"C{i}")
    label_axes(ax[0], "q, q* (dashed)", "rad")
    label_axes(ax[1], "q̇, q̇* (dashed)", "rad/s")
    plot_series(ax[2], tl, r.log["sigma"], labels=[f"σ{i + 1}" for i in range(7)])
    ax[2].set_ylim(-6e-3, 6e-3)
    label_axes(ax[2], "σ", "-")
    e = C.row_norms(r.x_log[:, :7] - q_ref)
    ax[3].semilogy(tx, np.maximum(e, 1e-9), label="||q − q*||")
    ax[3].semilogy(tl, np.maximum(C.row_norms(r.log["sigma"]), 1e-9), label="||σ||")
    reference_line(ax[3], 1e-2, label="1e-2 rad (A3)")
    reference_line(ax[3], 5e-3, label="5e-3 (A3 σ)", color="C3")
    label_axes(ax[3], "norms", "-", xlabel=True)
    results.save_figure(finish(fig, ax[2:]), "fig5_5_tracking")
    # Fig. 5.6: u_n, u_r, u
    lim = cfg.plot_torque_limit
    fig, ax = figure_grid(3, 1, row_height=1.8, title=f"Fig. 5.6: control torques (axes clipped at ±{lim:g} N m)")
    for a, key, name in zip(ax, ("u_n", "u_r", "u"), ("u_n", "u_r", "u")):
        plot_series(a, tl, r.log[key], labels=[f"{name}{i + 1}" for i in range(7)] if key == "u" else None)
        a.set_ylim(-lim, lim)
        label_axes(a, name, "N m", xlabel=key == "u")
    results.save_figure(finish(fig, ax[2:]), "fig5_6_control")
    # Fig. 5.7: rho (adaptive vs frozen) and the phase
    fig, ax = figure_grid(2, 1, row_height=2.0, title="Fig. 5.7: discontinuous gain ρ = ρ1 + ρ2 ||u_n||")
    for name, rr in runs.items():
        if name == "rotor_off":
            continue
        plot_series(ax[0], rr.t_log, rr.log["rho"][:, 0], label=f"ρ ({name})")
        plot_series(ax[1], rr.t_log, rr.log["phase"][:, 0], label=f"phase ({name})")
    ax[0].set_ylim(0, max(12.0, 1.1 * float(np.max(r.log["rho"])) if r.log["rho"].size else 12.0))
    label_axes(ax[0], "ρ", "-")
    label_axes(ax[1], "phase", "-", xlabel=True)
    results.save_figure(finish(fig, ax), "fig5_7_rho")
    if "rotor_off" in runs:
        ro = runs["rotor_off"]
        fig, ax = figure_grid(2, 1, row_height=2.0, title="Variant: reflected rotor inertia ON (default) vs OFF")

        for name, rr in (("rotor on", r), ("rotor off", ro)):
            ax[0].semilogy(rr.t_log, np.maximum(C.row_norms(rr.log["sigma"]), 1e-9), label=name)
            ax[1].plot(rr.t_log, np.max(np.abs(rr.log["u"]), axis=1) if rr.log["u"].size else [], label=name)
        reference_line(ax[0], 5e-3, label="5e-3")
        label_axes(ax[0], "||σ||", "-")
        label_axes(ax[1], "max_i |u_i|", "N m", xlabel=True)
        results.save_figure(finish(fig, ax), "variant_rotor_off")


def run(config: PandaDnnIsmConfig, results, progress: bool = True) -> dict:
    """Runs the adaptive, frozen and rotor-off simulations; returns the metrics."""
    t_start = time.perf_counter()
    traj = config.reference.trajectory()
    dist = config.disturbance.trajectory()
    sim = config.simulation
    varsigma = float(config.controller.supervisor.varsigma)
    variants = [("adaptive", config.controller, config.panda)]
    if config.compare_frozen:
        variants.append(("frozen", frozen_controller(config.controller, config.frozen_phase2_from_t0), config.panda))
    if config.rotor_off_variant:
        variants.append(("rotor_off", config.controller, dataclasses.replace(config.panda, reflected_inertia=False)))
    runs, per = {}, {}
    for name, ctrl_cfg, panda_cfg in variants:
        record = config.replay and name == "adaptive"
        loop = C.build_panda_dnn_ism(ctrl_cfg, panda_cfg, traj, disturbance=dist,
                                     injection=config.disturbance.injection, log_period=sim.log_period,
                                     replay_period=sim.replay_period if record else None)
        rr = C.simulate_loop(loop, config.duration, sim, progress=progress, desc=f"panda-dnn-ism {name}")
        if record:
            C.save_loop_replay(loop, results.path("replay.html"))
        runs[name] = rr
        per[name] = run_metrics(rr, config.duration, sim, varsigma)
        per[name]["wall_time_s"] = rr.wall_time_s
        per[name]["steps"] = rr.steps
        C.save_run(results, name, rr, traj)
        del loop
    a = per["adaptive"]
    metrics = {k: a[k] for k in ("max_norm_sigma_after_2s", "max_norm_q_err_after_5s", "mean_rho_5_15")}
    fr = per.get("frozen", {})
    metrics["mean_rho_5_15_frozen"] = fr.get("mean_rho_5_15")
    ratio = None
    if metrics["mean_rho_5_15"] is not None and metrics["mean_rho_5_15_frozen"]:
        ratio = metrics["mean_rho_5_15"] / metrics["mean_rho_5_15_frozen"]
    metrics["rho_ratio_adaptive_over_frozen"] = ratio
    for k in ("t1", "diverged", "max_abs_tau", "max_abs_tau_after_1s", "sigma_t0", "mean_norm_sigma_after_2s",
              "max_norm_q_err_2_5", "fraction_below_varsigma_after_t1", "rho_hat_end", "failure"):
        metrics[k] = a[k]
    metrics["wall_time_s"] = a["wall_time_s"]
    metrics["controller_steps"] = a["steps"]
    metrics["us_per_step"] = 1e6 * a["wall_time_s"] / max(a["steps"], 1)
    for name in ("frozen", "rotor_off"):
        if name in per:
            for k, v in per[name].items():
                metrics[f"{name}_{k}"] = v
    metrics["a3"] = a3_checks(metrics, config.duration)
    try:
        _plots(results, config, runs)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    metrics["wall_time_total_s"] = time.perf_counter() - t_start
    return metrics


def a3_checks(m: dict, duration: float) -> dict:
    """A3 (spec-ch5 §4.2 as amended): each item's verdict, None when not measurable."""

    def le(v, lim):
        return None if v is None else bool(v <= lim)

    rho = m.get("mean_rho_5_15")
    return {
        "no_divergence": not m["diverged"],
        "sigma_le_5e-3_after_2s": le(m["max_norm_sigma_after_2s"], 5e-3),
        "q_err_le_1e-2_after_5s": le(m["max_norm_q_err_after_5s"], 1e-2),
        "mean_rho_5_15_in_2_8": None if rho is None else bool(2.0 <= rho <= 8.0),
        "rho_le_0.9x_frozen": le(m.get("rho_ratio_adaptive_over_frozen"), 0.9),
    }


EXPERIMENT = Experiment(
    name="panda-dnn-ism",
    summary="§5.5.2 / Figs. 5.5-5.7: DNN-ISM on the simulated Panda, 15 s at 1e-4 s",
    config_type=PandaDnnIsmConfig,
    run=run,
)
