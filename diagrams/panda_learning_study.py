"""``panda-learning-study``: how much the networks learn when phase 1 lasts longer (beyond the thesis).

In ``panda-dnn-ism`` the supervisor ends phase 1 (weight adaptation) at t1 ≈ 0.9 s, the first
time after the arming time T_arm = 0.5 s that ||σ|| has stayed below ς = 1e-3 for T_dwell =
0.5 s; after t1 the weights are frozen and only the gain adapts (5.60). Measured against the
true dynamics, the estimates then improve on frozen-at-t0 weights by only about 10 % (r*) and
2-3 % (B̂). This study runs the same loop (same seed, plant, reference, disturbance) with
phase 1 of different lengths:

* ``frozen``: weights frozen at t0 (phase 1 of length 0; the frozen run of ``panda-dnn-ism``,
  phase 2 from t0);
* ``arm_<T>``: the supervisor armed at T_arm = T for each T of ``t_arm`` (T_dwell and ς
  unchanged), so that phase 1 lasts until t1 >= T; ``arm_0.5`` is ``panda-dnn-ism`` itself;
* ``no_freeze``: the supervisor disabled (``supervisor.enabled = false``): the weights adapt
  for the whole run, and the gain never does.

For each run, over ``window`` ([5, 15] s, A3's window), with the truth of the simulated plant
(:mod:`dnnism_drake.plants.panda.truth`, :mod:`dnnism_drake.analysis.learning`):
``rms_model_err`` (RMS ||r*||, r* = (f2 − f̂) + (B − B̂) u* = B̂(u_n − u*), u* the torque of
the model-based ISM with the true model), ``rel_err_f`` = RMS ||f̂ − f2|| / RMS ||f2||,
``rel_err_B`` = RMS ||B̂ − B||_F / RMS ||B||_F, and the tracking error ``rms_q_err`` (RMS
||q − q*||), ``max_q_err``, ``mean_rho``, ``max_abs_tau`` (whole run), the measured t1 and
the phase-1 length (t1 − t0; the run's length for ``no_freeze``).

metrics.json: ``table`` (one row per run, in the order above) and, per run, the same figures
as ``<figure>_<run>``, plus ``model_err_ratio_<run>_over_frozen``. Plots:
``learning_vs_phase1.png`` (the four figures against the phase-1 length) and
``model_error_time.png`` (||r*||(t) of every run). Each 15 s Panda run costs about 45 s
of wall time on an idle core (measured; 2-3x that on a loaded machine); the default is five
runs. ``--duration`` shortens all of them (the window is
clipped to the run; a window the run does not reach gives null).
"""

import dataclasses
import math
import time

import numpy as np

from dnnism_drake.analysis.metrics import window_max_norm, window_mean, window_rms_norm
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.loops import SimulationConfig, build_panda_dnn_ism, diverged, simulate_loop
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig
from dnnism_drake.plants.panda.truth import learning_series_of_run


@dataclasses.dataclass
class PandaLearningStudyConfig:
    """Configuration of ``panda-learning-study``.

    Attributes:
        duration: simulated time of every run [s] (15, as ``panda-dnn-ism``).
        controller: the DNN-ISM (:func:`panda_sim_config`, §5.5.2); each run changes only its
            ``supervisor`` (or, for ``frozen``, ``adapt_weights``).
        panda, reference, disturbance, simulation: as in ``panda-dnn-ism`` (reflected inertia
            on, gravity compensated, effort limits off; q*(t), h(t) of §5.5.2).
        t_arm: the arming times T_arm [s] of the supervised runs, one run each; default
            [0.5, 2.5, 7.5]: 0.5 s is ``panda-dnn-ism`` (t1 ≈ 0.9 s), 7.5 s puts t1 inside
            the window [5, 15] s. Phase 1 then ends at the first time after T_arm that
            ||σ|| has stayed below ς for T_dwell.
        frozen: also run the weights frozen at t0 (phase 1 of length 0; phase 2 from t0).
        no_freeze: also run with the supervisor disabled (phase 1 for the whole run).
        window: [t0, t1] of every figure [s]; default [5, 15], A3's window (clipped to the run).
    """

    duration: float = 15.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_sim_config)
    panda: PandaConfig = dataclasses.field(default_factory=PandaConfig.simulation)
    reference: PandaSimReferenceConfig = dataclasses.field(default_factory=PandaSimReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    t_arm: list[float] = dataclasses.field(default_factory=lambda: [0.5, 2.5, 7.5])
    frozen: bool = True
    no_freeze: bool = True
    window: list[float] = dataclasses.field(default_factory=lambda: [5.0, 15.0])

    def validate(self) -> None:
        w = "PandaLearningStudyConfig"
        if self.controller.num_states != 14 or self.controller.num_inputs != 7 or self.panda.nq != 7:
            raise ConfigError(f"{w}: the study needs the 7-joint Panda (controller.num_states=14, num_inputs=7)")
        for v in self.t_arm:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{w}.t_arm={self.t_arm!r}: every arming time must be finite and >= 0 s")
        if len(set(float(v) for v in self.t_arm)) != len(self.t_arm):
            raise ConfigError(f"{w}.t_arm={self.t_arm!r} has repeated values")
        if not (self.t_arm or self.frozen or self.no_freeze):
            raise ConfigError(f"{w}: nothing to run (t_arm is empty, frozen and no_freeze are false)")
        lw = self.window
        if not (len(lw) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in lw)
                and 0 <= lw[0] < lw[1]):
            raise ConfigError(f"{w}.window={lw!r} must be [t0, t1] with 0 <= t0 < t1 [s]")


def study_settings(config: PandaLearningStudyConfig) -> list[tuple[str, DnnIsmConfig]]:
    """(run name, controller config) of every run, shortest phase 1 first."""
    c = config.controller
    out = []
    if config.frozen:
        out.append(("frozen", dataclasses.replace(
            c, adapt_weights=False, supervisor=dataclasses.replace(c.supervisor, t_arm=0.0, t_dwell=0.0))))
    for T in sorted(float(v) for v in config.t_arm):
        out.append((f"arm_{T:g}", dataclasses.replace(c, supervisor=dataclasses.replace(c.supervisor, t_arm=T))))
    if config.no_freeze:
        out.append(("no_freeze", dataclasses.replace(c, supervisor=dataclasses.replace(c.supervisor, enabled=False))))
    return out


FIGURES = ("rms_model_err", "rel_err_f", "rel_err_B", "rms_q_err")


def _row(name, ctrl, loop, rr, config, t0, t1) -> tuple[dict, object]:
    try:
        series = learning_series_of_run(loop, rr)
    except (RuntimeError, ValueError):   # e.g. non-finite states of a diverged run
        series = None
    covered = rr.t_end + 1e-9 >= t1 and t1 > t0
    e = series.errors(t0, t1) if (covered and series is not None) else None
    t1v = float(rr.sig["t1"][-1, 0]) if rr.tc.size else -1.0
    if not ctrl.adapt_weights:
        length = 0.0
    elif t1v >= 0:
        length = t1v - float(rr.tc[0])
    else:
        length = float(rr.t_end)          # never frozen: phase 1 lasted the whole run
    err = rr.x[:, :7] - rr.q_ref

    def fin(v):
        return None if v is None or not np.isfinite(v) else float(v)

    row = {
        "run": name,
        "t_arm": float(ctrl.supervisor.t_arm) if (ctrl.adapt_weights and ctrl.supervisor.enabled) else None,
        "t1": t1v if t1v >= 0 else None,
        "phase1_length": length,
        "rms_model_err": fin(e.rms_model_err) if e else None,
        "rel_err_f": fin(e.rel_err_f) if e else None,
        "rel_err_B": fin(e.rel_err_B) if e else None,
        "rms_q_err": window_rms_norm(rr.t, err, t0, t1, duration=rr.t_end) if covered else None,
        "max_q_err": window_max_norm(rr.t, err, t0, t1, duration=rr.t_end) if covered else None,
        "mean_rho": window_mean(rr.tc, rr.sig["rho"][:, 0], t0, t1, duration=rr.t_end) if covered else None,
        "max_abs_tau": float(np.max(np.abs(rr.sig["u"]))) if rr.sig["u"].size else None,
        "identity_residual": fin(e.identity_residual) if e else None,
        "diverged": diverged(rr, config.duration, config.simulation),
        "wall_time_s": rr.wall_time_s,
    }
    return row, series


def run(config: PandaLearningStudyConfig, results, progress: bool = True) -> dict:
    """Runs every setting of :func:`study_settings`; returns the metrics (``table`` + flat keys)."""
    t_start = time.perf_counter()
    traj = config.reference.trajectory()
    dist = config.disturbance.trajectory()
    sim = config.simulation
    t0, t1 = float(config.window[0]), min(float(config.window[1]), float(config.duration))
    table, series = [], {}
    for name, ctrl in study_settings(config):
        loop = build_panda_dnn_ism(ctrl, config.panda, traj, disturbance=dist,
                                   injection=config.disturbance.injection, log_period=sim.log_period)
        rr = simulate_loop(loop, config.duration, sim, progress=progress, desc=f"learning-study {name}")
        row, s = _row(name, ctrl, loop, rr, config, t0, t1)
        if rr.failure:
            row["failure"] = rr.failure
        table.append(row)
        if s is not None:
            series[name] = s
            results.save_timeseries(name, t=s.t, model_err=s.model_err, f_err=s.f_err, f_norm=s.f_norm,
                                    B_err=s.B_err, B_norm=s.B_norm)
        del loop
    metrics = {"window": [t0, t1], "table": table}
    frozen = next((r for r in table if r["run"] == "frozen"), None)
    for r in table:
        for k in ("t1", "phase1_length", *FIGURES, "mean_rho", "max_abs_tau", "diverged"):
            metrics[f"{k}_{r['run']}"] = r[k]
        if frozen is not None and r["run"] != "frozen":
            a, b = r["rms_model_err"], frozen["rms_model_err"]
            metrics[f"model_err_ratio_{r['run']}_over_frozen"] = None if (a is None or not b) else a / b
    try:
        _plots(results, table, series, config, (t0, t1))
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    metrics["wall_time_total_s"] = time.perf_counter() - t_start
    return metrics


def _plots(results, table, series, config, window) -> None:
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, shade_window

    x = np.array([r["phase1_length"] for r in table], dtype=float)
    fig, ax = figure_grid(4, 1, sharex=True, row_height=1.8,
                          title=f"Learning vs the length of phase 1 (figures on [{window[0]:g}, {window[1]:g}] s)")
    names = {"rms_model_err": ("RMS ||r*||", "rad/s²"), "rel_err_f": ("rel. error of f̂", "-"),
             "rel_err_B": ("rel. error of B̂", "-"), "rms_q_err": ("RMS ||q − q*||", "rad")}
    for a, key in zip(ax, FIGURES):
        y = np.array([np.nan if r[key] is None else r[key] for r in table], dtype=float)
        a.plot(x, y, "o-", lw=1.0)
        for xi, yi, r in zip(x, y, table):
            if np.isfinite(yi):
                a.annotate(r["run"], (xi, yi), fontsize=6, xytext=(3, 3), textcoords="offset points")
        label_axes(a, *names[key], xlabel=key == "rms_q_err")
    ax[-1].set_xlabel("length of phase 1, t1 − t0 [s] (no_freeze: the whole run)")
    results.save_figure(finish(fig, ax[:1]), "learning_vs_phase1")
    fig, ax = figure_grid(1, 1, row_height=2.6, title="||r*||(t) = ||B̂(u_n − u*)|| for each length of phase 1")
    a = ax[0]
    for name, s in series.items():
        if s.t.size:
            a.semilogy(s.t, np.maximum(s.model_err, 1e-9), lw=0.7, label=name)
    shade_window(a, *window)
    label_axes(a, "||r*||", "rad/s²", xlabel=True)
    results.save_figure(finish(fig, ax), "model_error_time")


def summarize(m: dict) -> list[dict]:
    """One row per run: RMS ||r*|| over the window and its ratio to the frozen run (no targets:
    a study, not a dissertation claim)."""
    rows = []
    for r in m.get("table", []):
        ratio = m.get(f"model_err_ratio_{r['run']}_over_frozen")
        extra = "" if ratio is None else f"; / frozen = {ratio:.3g}"
        rows.append(summary_row(f"RMS ||r*||, {r['run']} (phase 1 = {r['phase1_length']:.3g} s)",
                                r["rms_model_err"],
                                f"rel. err. f {_fmt(r['rel_err_f'])}, B {_fmt(r['rel_err_B'])}{extra}"))
        rows.append(summary_row(f"RMS ||q − q*||, {r['run']} [rad]", r["rms_q_err"]))
    return rows


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3g}"


EXPERIMENT = Experiment(
    name="panda-learning-study",
    summary="beyond the thesis: DNN-ISM model error against the truth vs the length of phase 1 (Panda)",
    config_type=PandaLearningStudyConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
