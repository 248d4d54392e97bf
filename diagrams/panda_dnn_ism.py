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
  the gain adaptation, from t0 as in review-ch5 §2.5), for A3's learning item (below);
* ``rotor_off``: the adaptive controller on the link-side-only model (reflected inertia
  OFF), a reported variant with no acceptance target (review-ch5 §2.4: not reachable).

Learning shown against the truth (issue 7; :mod:`dnnism_drake.analysis.learning`): on
every 1 ms controller sample t_k of ``learning_window`` ([5, 15] s), with the true f2, B = M⁻¹
of the simulated plant (:mod:`dnnism_drake.plants.panda.truth`),
a_d,k = q̈* − Kp e_q − Kd e_q̇, u*_k = M(q_k)(a_d,k − f2(x_k)) (the torque of the model-based
ISM with the true model, S0) and r*_k = (f2 − f̂_k) + (B − B̂_k) u*_k = B̂_k(u_n,k − u*_k):

* ``rms_model_err`` = RMS ||r*|| [rad/s²]; ``rel_err_f`` = RMS ||f̂ − f2|| / RMS ||f2||;
  ``rel_err_B`` = RMS ||B̂ − B||_F / RMS ||B||_F; ``learning_identity_residual`` = the
  relative gap of the two forms of r* (round-off when f̂, B̂, u_n and x are of the same
  sample: the check of the log timing).

A3's learning item is all three of: mean ρ on [5, 15] s <= 0.9x the frozen run's,
``rms_model_err`` <= 0.95x the frozen run's, and max |τ| over the whole run <= 2x the
frozen run's (the ρ ratio alone is met by anti-learning: an inflated B̂ shrinks ||u_n||, and
so ρ, while the torque explodes).

metrics.json (adaptive run unless the key says otherwise): ``max_norm_sigma_after_2s``,
``max_norm_q_err_after_5s``, ``mean_rho_5_15``, ``mean_rho_5_15_frozen``,
``rho_ratio_adaptive_over_frozen``, ``rms_model_err``, ``rel_err_f``, ``rel_err_B``,
``model_err_ratio_adaptive_over_frozen``, ``tau_ratio_adaptive_over_frozen``, ``t1``,
``diverged``, ``max_abs_tau``, ``max_abs_tau_after_1s``, ``sigma_t0``,
``fraction_below_varsigma_after_t1``, the same figures for the variants under ``frozen_*`` /
``rotor_off_*``, ``a3`` (each item's verdict), and ``wall_time_s`` = the wall time of the
adaptive run's 150,000 steps (``wall_time_total_s`` for all runs). A window the (shortened)
run does not reach is ``null``. ``fig_learning.png``: ||r*||, ||f̂ − f2|| (beside ||f2||) and
||B̂ − B||_F/||B||_F over the run, adaptive against frozen; ``{run}_learning.npz`` the series.

``replay.html``: a self-contained 3D replay (Meshcat, opens offline in a browser) of the
adaptive run, 25 frames/s (``simulation.replay_period``); the frozen and rotor-off runs
look the same to the eye and are not recorded. ``--set replay=false`` skips it.

Notes:
    * [UNSURE] reference constants a1 = π/2, a2 = −π/4, a4 = −5π/6, a6 = π/2, a7 = −π/4
      (:class:`~dnnism_drake.plants.panda.references.PandaSimReferenceConfig`); a6 = π/2 rather than the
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

from dnnism_drake.analysis.metrics import row_norms, window_max_abs, window_max_norm, window_mean
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops import (
    LoopRun, SimulationConfig, build_panda_dnn_ism, diverged, save_loop_replay, save_run,
    simulate_loop
)
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig
from dnnism_drake.plants.panda.truth import learning_series_of_run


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
        compare_frozen: also run the same seed with the weights frozen at t0 (A3's learning
            item).
        frozen_phase2_from_t0: in the frozen run, start phase 2 (gain adaptation (5.60))
            at t0 (T_arm = T_dwell = 0), exactly the review's "weights frozen at t0" run
            (review-ch5 §2.5); False keeps the supervisor's arming and dwell.
        rotor_off_variant: also run the adaptive controller with reflected inertia OFF
            (reported only; review-ch5 §2.4).
        plot_torque_limit: the |u| axis limit of the Fig. 5.6 plot [N m] (the dissertation's
            axes are clipped too; spikes are reported in metrics.json).
        replay: write ``replay.html``, a self-contained Meshcat replay of the main (adaptive)
            run; ``--set replay=false`` to skip (frame period ``simulation.replay_period``).
        learning_window: [t0, t1] of the learning figures ``rms_model_err``, ``rel_err_f``,
            ``rel_err_B`` [s]; default [5, 15], A3's window of mean ρ (issue 7). A run that
            ends before t1 reports them as null.
    """

    duration: float = 15.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_sim_config)
    panda: PandaConfig = dataclasses.field(default_factory=PandaConfig.simulation)
    reference: PandaSimReferenceConfig = dataclasses.field(default_factory=PandaSimReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    compare_frozen: bool = True
    frozen_phase2_from_t0: bool = True
    rotor_off_variant: bool = True
    plot_torque_limit: float = 20.0
    replay: bool = True
    learning_window: list[float] = dataclasses.field(default_factory=lambda: [5.0, 15.0])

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
        lw = self.learning_window
        if not (len(lw) == 2 and all(isinstance(v, (int, float)) and np.isfinite(v) for v in lw)
                and 0 <= lw[0] < lw[1]):
            raise ConfigError(f"{w}.learning_window={lw!r} must be [t0, t1] with 0 <= t0 < t1 [s]")


def frozen_controller(cfg: DnnIsmConfig, phase2_from_t0: bool = True) -> DnnIsmConfig:
    """The same controller with adaptation disabled (weights frozen at t0)."""
    out = dataclasses.replace(cfg, adapt_weights=False)
    if phase2_from_t0:
        out = dataclasses.replace(out, supervisor=dataclasses.replace(cfg.supervisor, t_arm=0.0, t_dwell=0.0))
    return out


def run_metrics(run: LoopRun, duration: float, sim: SimulationConfig, varsigma: float) -> dict:
    """The A3 figures of one run (None for windows the run does not reach)."""
    s_norm = row_norms(run.sig["sigma"])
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
        "max_norm_sigma_after_2s": window_max_norm(tc, run.sig["sigma"], 2.0, duration=duration),
        "max_norm_q_err_after_5s": window_max_norm(run.t, run.x[:, :7] - run.q_ref, 5.0, duration=duration),
        "mean_rho_5_15": window_mean(tc, rho, 5.0, 15.0, duration=duration),
        "t1": t1,
        "diverged": diverged(run, duration, sim),
        "max_abs_tau": float(np.max(np.abs(u))) if u.size else None,
        "max_abs_tau_after_1s": window_max_abs(tc, u, 1.0, duration=duration),
        "sigma_t0": float(s_norm[0]) if s_norm.size else None,
        "mean_norm_sigma_after_2s": window_mean(tc, s_norm, 2.0, duration=duration),
        "max_norm_q_err_2_5": window_max_norm(run.t, run.x[:, :7] - run.q_ref, 2.0, 5.0, duration=duration),
        "fraction_below_varsigma_after_t1": after,
        "rho_hat_end": run.sig["rho_hat"][-1].tolist() if tc.size else None,
        "t_end": run.t_end,
        "failure": run.failure,
    }


LEARNING_KEYS = ("rms_model_err", "rel_err_f", "rel_err_B", "learning_identity_residual")


def learning_metrics(series, window, t_end: float) -> dict:
    """``rms_model_err``, ``rel_err_f``, ``rel_err_B`` and ``learning_identity_residual`` of a
    :class:`~dnnism_drake.analysis.learning.LearningSeries` over ``window`` (None for all
    when the run, which ended at ``t_end``, does not cover it, or ``series`` is None)."""
    t0, t1 = float(window[0]), float(window[1])
    if series is None or t_end + 1e-9 < t1:
        return {k: None for k in LEARNING_KEYS}
    e = series.errors(t0, t1)
    vals = (e.rms_model_err, e.rel_err_f, e.rel_err_B, e.identity_residual)
    return {k: (float(v) if np.isfinite(v) else None) for k, v in zip(LEARNING_KEYS, vals)}


def _ratio(a, b):
    return None if (a is None or not b) else float(a) / float(b)


def _learning_plot(results, learning: dict, window) -> None:
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, shade_window

    fig, ax = figure_grid(3, 1, row_height=1.9, title="Learning against the truth: adaptive vs frozen weights")
    for name, s in learning.items():
        if name == "rotor_off" or s.t.size == 0:
            continue
        ax[0].semilogy(s.t, np.maximum(s.model_err, 1e-9), lw=0.8, label=name)
        ax[1].semilogy(s.t, np.maximum(s.f_err, 1e-9), lw=0.8, label=f"||f̂ − f2|| ({name})")
        ax[2].plot(s.t, s.B_err / np.maximum(s.B_norm, 1e-12), lw=0.8, label=name)
    truth = learning.get("adaptive")
    if truth is not None and truth.t.size:
        ax[1].semilogy(truth.t, np.maximum(truth.f_norm, 1e-9), "k--", lw=0.7, label="||f2|| (truth)")
    for a in ax:
        shade_window(a, float(window[0]), float(window[1]))
    label_axes(ax[0], "||r*|| = ||B̂(u_n − u*)||", "rad/s²")
    label_axes(ax[1], "||f̂ − f2||, ||f2||", "rad/s²")
    label_axes(ax[2], "||B̂ − B||_F / ||B||_F", "-", xlabel=True)
    results.save_figure(finish(fig, ax), "fig_learning")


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
    e = row_norms(r.x_log[:, :7] - q_ref)
    ax[3].semilogy(tx, np.maximum(e, 1e-9), label="||q − q*||")
    ax[3].semilogy(tl, np.maximum(row_norms(r.log["sigma"]), 1e-9), label="||σ||")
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
            ax[0].semilogy(rr.t_log, np.maximum(row_norms(rr.log["sigma"]), 1e-9), label=name)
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
    runs, per, learning = {}, {}, {}
    for name, ctrl_cfg, panda_cfg in variants:
        record = config.replay and name == "adaptive"
        loop = build_panda_dnn_ism(ctrl_cfg, panda_cfg, traj, disturbance=dist,
                                   injection=config.disturbance.injection, log_period=sim.log_period,
                                   replay_period=sim.replay_period if record else None)
        rr = simulate_loop(loop, config.duration, sim, progress=progress, desc=f"panda-dnn-ism {name}")
        if record:
            save_loop_replay(loop, results.path("replay.html"))
        runs[name] = rr
        per[name] = run_metrics(rr, config.duration, sim, varsigma)
        per[name]["wall_time_s"] = rr.wall_time_s
        per[name]["steps"] = rr.steps
        save_run(results, name, rr, traj)
        try:
            series = learning_series_of_run(loop, rr)
        except (RuntimeError, ValueError) as err:   # e.g. a diverged variant's non-finite states
            series = None
            per[name]["learning_failure"] = f"{type(err).__name__}: {err}"
        per[name].update(learning_metrics(series, config.learning_window, rr.t_end))
        if series is not None:
            learning[name] = series
            results.save_timeseries(f"{name}_learning", t=series.t, model_err=series.model_err,
                                    f_err=series.f_err, f_norm=series.f_norm, B_err=series.B_err,
                                    B_norm=series.B_norm)
        del loop
    a = per["adaptive"]
    metrics = {k: a[k] for k in ("max_norm_sigma_after_2s", "max_norm_q_err_after_5s", "mean_rho_5_15")}
    fr = per.get("frozen", {})
    metrics["mean_rho_5_15_frozen"] = fr.get("mean_rho_5_15")
    ratio = None
    if metrics["mean_rho_5_15"] is not None and metrics["mean_rho_5_15_frozen"]:
        ratio = metrics["mean_rho_5_15"] / metrics["mean_rho_5_15_frozen"]
    metrics["rho_ratio_adaptive_over_frozen"] = ratio
    for k in LEARNING_KEYS:
        metrics[k] = a[k]
    metrics["model_err_ratio_adaptive_over_frozen"] = _ratio(a["rms_model_err"], fr.get("rms_model_err"))
    metrics["tau_ratio_adaptive_over_frozen"] = _ratio(a["max_abs_tau"], fr.get("max_abs_tau"))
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
        _learning_plot(results, learning, config.learning_window)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    metrics["wall_time_total_s"] = time.perf_counter() - t_start
    return metrics


#: A3's learning item (issue 7): adaptive / frozen ratios that must not be exceeded.
LEARNING_BOUNDS = {"rho_ratio_adaptive_over_frozen": 0.9, "model_err_ratio_adaptive_over_frozen": 0.95,
                   "tau_ratio_adaptive_over_frozen": 2.0}


def a3_checks(m: dict, duration: float) -> dict:
    """A3 (spec-ch5 §4.2 as amended, learning item of issue 7): each item's verdict, None
    when not measurable. ``learning`` is the conjunction of its three parts."""

    def le(v, lim):
        return None if v is None else bool(v <= lim)

    rho = m.get("mean_rho_5_15")
    b = LEARNING_BOUNDS
    parts = {
        "rho_le_0.9x_frozen": le(m.get("rho_ratio_adaptive_over_frozen"), b["rho_ratio_adaptive_over_frozen"]),
        "model_err_le_0.95x_frozen": le(m.get("model_err_ratio_adaptive_over_frozen"),
                                        b["model_err_ratio_adaptive_over_frozen"]),
        "max_tau_le_2x_frozen": le(m.get("tau_ratio_adaptive_over_frozen"), b["tau_ratio_adaptive_over_frozen"]),
    }
    vals = list(parts.values())
    learning = False if False in vals else (None if None in vals else True)
    return {
        "no_divergence": not m["diverged"],
        "sigma_le_5e-3_after_2s": le(m["max_norm_sigma_after_2s"], 5e-3),
        "q_err_le_1e-2_after_5s": le(m["max_norm_q_err_after_5s"], 1e-2),
        "mean_rho_5_15_in_2_8": None if rho is None else bool(2.0 <= rho <= 8.0),
        **parts,
        "learning": learning,
    }


def summarize(m: dict) -> list[dict]:
    """The end-of-run table of ``dnnism-drake run panda-dnn-ism``: each A3 figure beside its
    target (spec-ch5 §4.2 as amended; the learning item of issue 7), PASS/FAIL/n.a."""
    from dnnism_drake.experiments import summary_row

    tau, tau1 = m.get("max_abs_tau"), m.get("max_abs_tau_after_1s")
    rows = [
        summary_row("diverged (NaN, or ||q − q*|| > π)", None, "no", passed=not m["diverged"]),
        summary_row("max ||σ|| for t >= 2 s", m.get("max_norm_sigma_after_2s"), at_most=5e-3),
        summary_row("max ||q − q*|| for t >= 5 s [rad]", m.get("max_norm_q_err_after_5s"), at_most=1e-2),
        summary_row("mean ρ on [5, 15] s", m.get("mean_rho_5_15"), "in [2, 8] (settles around 5)",
                    at_least=2.0, at_most=8.0),
        summary_row("max |τ| after 1 s [N m]", tau1,
                    "< max |τ| = " + ("-" if tau is None else f"{tau:.3g}") + " (spikes in the 1st second)",
                    passed=None if (tau is None or tau1 is None) else bool(tau1 < tau)),
        summary_row("learning: mean ρ, adaptive / frozen", m.get("rho_ratio_adaptive_over_frozen"),
                    at_most=LEARNING_BOUNDS["rho_ratio_adaptive_over_frozen"]),
        summary_row("learning: RMS ||r*||, adaptive / frozen", m.get("model_err_ratio_adaptive_over_frozen"),
                    at_most=LEARNING_BOUNDS["model_err_ratio_adaptive_over_frozen"]),
        summary_row("learning: max |τ|, adaptive / frozen", m.get("tau_ratio_adaptive_over_frozen"),
                    at_most=LEARNING_BOUNDS["tau_ratio_adaptive_over_frozen"]),
        summary_row("RMS ||f̂ − f2|| / RMS ||f2|| (frozen: " + _fmt(m.get("frozen_rel_err_f")) + ")",
                    m.get("rel_err_f")),
        summary_row("RMS ||B̂ − B|| / RMS ||B|| (frozen: " + _fmt(m.get("frozen_rel_err_B")) + ")",
                    m.get("rel_err_B")),
        summary_row("t1, end of phase 1 [s]", m.get("t1")),
    ]
    return rows


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3g}"


EXPERIMENT = Experiment(
    name="panda-dnn-ism",
    summary="§5.5.2 / Figs. 5.5-5.7: DNN-ISM on the simulated Panda, 15 s at 1e-4 s",
    config_type=PandaDnnIsmConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
