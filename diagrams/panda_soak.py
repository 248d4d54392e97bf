"""``panda-soak``: one simulated hour of the Chapter-5 Panda DNN-ISM at 1 kHz (issue 14).

Beyond the thesis (whose runs are 15 s): the §5.5.2 loop of ``panda-dnn-ism`` (the two-phase
DNN-ISM, scheme S3, on the Panda with reflected inertia, q*(t) and h(t) of §5.5.2 at
acceleration level (5.1)) with the controller sampled at 1 kHz instead of 10 kHz, simulated
for ``duration`` = 3600 s (3.6 million controller samples) in chunks of ``chunk_s`` s by
:func:`~dnnism_drake.loops.simulate_in_chunks`: after each chunk its logs are reduced to
per-chunk statistics and cleared, so the memory does not grow with the duration.

Acceptance (``summarize``, PASS/FAIL):

* weights in their balls: max over the run of the controller's ``norm_ratio`` =
  max_b ||θ_b||/(V̄_b + α_b) <= 1 (the projection of App. A);
* ||σ|| bounded after the transient: max ||σ_k|| for t_k >= ``transient_s`` <= ``sigma_bound``;
* nothing non-finite: no NaN/inf in any log, no SimulationError, the run reaches ``duration``;
* flat memory: ``rss_growth_mb`` (peak RSS at the end minus at ``checkpoint_s`` = 10 min)
  <= ``rss_growth_limit_mb``;
* and the wall time per simulated minute constant: (last 10 minutes) / (first 10 minutes)
  <= ``wall_ratio_limit``.

The §5.5.2 controller at 1 kHz (measured, 600-s prototypes, this repository's Panda):

* unchanged (``panda_sim_config(period=1e-3)``): the weight adaptation diverges, NaN at
  t = 3.6 s. Its discrete step is θ += Ts Γ Λᵀg; at Ts = 1e-3 s the §5.5.2 rates Γ_Φ = 50,
  Γ_Ψ = 250 take 10x the per-sample step they take at 1e-4 s. ``learning_rate_scale`` = 0.1
  keeps Ts·Γ, the per-sample step of §5.5.2;
* with only that: the sampled practical band of ||σ|| is O(Ts) (about 1e-2 at 1 kHz against
  1e-3 at 10 kHz), never below ς = 1e-3, so the supervisor never starts phase 2 and the
  weights adapt for the whole hour: adaptation bursts (||σ|| up to 1.6, |u| up to 371 N m
  within 600 s). ``varsigma`` = 1e-2 scales ς with Ts like the band: phase 2 starts at
  t1 ≈ 0.9 s as in §5.5.2;
* with both: in phase 2 the gain law (5.60) integrates (γ_hi + a_i) ||σ|| > 0 at every
  sample (the sampled band never vanishes), so ρ̂ reaches its projection caps
  ρ̄ = 20 ρ(t1) = [10, 30] within the first minute, and ||σ|| then chatters in a steady band
  of about 0.36 (|u| up to about 130 N m; effort limits are off, as in §5.5.2). The soak
  measures that this is a bound: nothing grows over the hour. (At 10 kHz the same law
  would reach the caps too, in about half an hour by estimate: ||σ|| ≈ 1e-3 gives
  ρ̂1' ≈ (γ_hi + a1) 1e-3 ≈ 5e-3 /s; not run.)

metrics.json: ``rss_peak_mb_10min``, ``rss_peak_mb_60min`` (at the end if the run is
shorter), ``rss_growth_mb``, ``rss_now_mb_10min``, ``rss_now_mb_end``, ``wall_time_s``,
``wall_per_sim_minute_first10_s``, ``wall_per_sim_minute_last10_s``,
``wall_ratio_last10_over_first10``, the same for the CPU time (``cpu_per_sim_minute_*``,
``cpu_ratio_last10_over_first10``: less sensitive to other jobs),
``max_norm_sigma_after_transient``, ``max_norm_ratio``, ``any_nonfinite``, ``failure``,
``completed``, ``t_end``, ``t1``, ``max_norm_q_err``,
``max_norm_q_err_after_first_chunk``, ``max_abs_u``, ``mean_rho_last_chunk``,
``log_mb_per_chunk`` (the logs one chunk held before clearing: what would accumulate per
chunk without it), ``log_mb_cleared_total``, ``controller_steps``, ``us_per_step``, the
effective gains (``effective_learning_rates``, ``effective_varsigma``) and ``acceptance``
(each item's verdict). ``soak_chunks.npz``: the per-chunk series
(:meth:`~dnnism_drake.loops.LongRun.series`: t_end, max ||σ||, norm ratio, ||q − q*||, RSS,
wall per chunk, ...). ``fig_soak.png``: per-chunk max ||σ||, norm ratio, RSS (now and peak)
and wall time per chunk against simulated minutes.

Notes:
    * [NOT REPORTED] everything of the 1 kHz variant (the dissertation simulates at 10 kHz
      for 15 s); the two changed gains are the named fields ``learning_rate_scale`` and
      ``varsigma`` with their measurements above; q(0) = q*(0), q̇(0) = 0 and the other
      [UNSURE]/[NOT REPORTED] choices are those of ``panda-dnn-ism``.
    * The plant is integrated by fixed-step semi-implicit Euler at the controller period
      (``simulation.step`` = 0), like PyBullet's stepping at the control rate.
    * The wall-time ratio is measured on a shared machine: other processes change it; the
      limit leaves room for that noise, and the CPU-time ratio is reported beside it.
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops import SimulationConfig, build_panda_dnn_ism
from dnnism_drake.loops.long_run import LongRun, simulate_in_chunks
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig


def _controller_default() -> DnnIsmConfig:
    return panda_sim_config(period=1e-3)


@dataclasses.dataclass
class PandaSoakConfig:
    """Configuration of ``panda-soak`` (issue 14).

    Attributes:
        duration: simulated time [s]; one hour (issue 14).
        controller: the DNN-ISM controller before the two 1-kHz changes below; default the
            §5.5.2 :func:`panda_sim_config` at period 1e-3 s (1 kHz, a real-robot rate:
            libfranka's; the dissertation simulates at 1e-4 s).
        learning_rate_scale: multiplies both learning rates Γ_Φ, Γ_Ψ of ``controller``; 0.1
            [our choice] keeps Ts·Γ, the per-sample adaptation step θ += Ts Γ Λᵀg of §5.5.2
            (10 kHz): with the §5.5.2 Γ at 1 kHz the loop diverges (NaN at t = 3.6 s,
            measured). 1 = the controller's own rates.
        varsigma: the supervisor's threshold ς of phase 2 (Prop. 5.4) [our choice: 1e-2];
            the sampled practical band of ||σ|| is O(Ts) (about 1e-2 at 1 kHz), so §5.5.2's
            1e-3 is never reached at 1 kHz, phase 2 never starts and the weights adapt the
            whole hour with bursts (||σ|| up to 1.6 in 600 s, measured); 10x ς for 10x Ts.
            0 = keep ``controller.supervisor.varsigma``.
        panda: the plant; the defaults of ``panda-dnn-ism`` (reflected inertia on, gravity
            compensated, effort limits off as in PyBullet, no collision geometry).
        reference: the [UNSURE] constants of q*(t) (§5.5.2).
        disturbance: h(t) of §5.5.2 and its injection point (acceleration level, (5.1)).
        simulation: integrator and logging; ``log_period`` 1e-3 s = Ts: the plot-rate log
            (which holds ``norm_ratio``) records every sample, so the weight-ball check sees
            every sample. ``step`` 0 = the controller period.
        chunk_s: simulated seconds per chunk [s]; 60 (issue 14): the per-minute series, and
            one chunk's logs (about 80 MB at 1 kHz) is all the run holds at a time.
        transient_s: ``max_norm_sigma_after_transient`` counts t_k >= this [s]; 2 s, the
            window of A3 (spec-ch5 §4.2, ||σ|| for t >= 2 s): the reaching phase from
            σ(t0) = 0 and phase 1 end within it (t1 ≈ 0.9 s at 1 kHz, measured).
        sigma_bound: the bound ||σ|| must stay under after ``transient_s`` [our choice: 1.0]:
            about 3x the measured steady band (0.36) once ρ̂ sits at its caps
            ρ̄ = [10, 30]; the band of the sampled law is of the order Ts γ_hi ρ̄ √m ≈ 1 with
            ρ = ρ̄1 + ρ̄2 ||u_n|| ≈ 90. Growth (a drift, a burst, instability) crosses it.
        checkpoint_s: the time of the first RSS reading and the length of the first and last
            timing windows [s]; 600, ten simulated minutes (issue 14). A run shorter than
            twice this uses half its duration for the windows.
        rss_growth_limit_mb: the largest allowed peak-RSS growth from ``checkpoint_s`` to the
            end [MB; our choice: 50]: less than the logs of one 60-s chunk (about 80 MB at
            1 kHz, ``log_mb_per_chunk``), so logs kept by mistake for even one chunk fail it,
            while allocator noise is a few MB.
        wall_ratio_limit: the largest allowed ratio of the wall time per simulated minute of
            the last ten minutes to the first ten [our choice: 1.5]: constant cost is 1; the
            machine is shared (2 cores), and other jobs change it by tens of percent, while a
            cost that grows with the logs' size (e.g. appending to an uncleared log whose
            copies grow) would grow with the run.
    """

    duration: float = 3600.0
    controller: DnnIsmConfig = dataclasses.field(default_factory=_controller_default)
    learning_rate_scale: float = 0.1
    varsigma: float = 1e-2
    panda: PandaConfig = dataclasses.field(default_factory=PandaConfig.simulation)
    reference: PandaSimReferenceConfig = dataclasses.field(default_factory=PandaSimReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    chunk_s: float = 60.0
    transient_s: float = 2.0
    sigma_bound: float = 1.0
    checkpoint_s: float = 600.0
    rss_growth_limit_mb: float = 50.0
    wall_ratio_limit: float = 1.5

    def validate(self) -> None:
        w = "PandaSoakConfig"
        if self.controller.num_states != 14 or self.controller.num_inputs != 7:
            raise ConfigError(f"{w}.controller: num_states={self.controller.num_states!r}, num_inputs="
                              f"{self.controller.num_inputs!r}; the Panda needs 14 and 7")
        if self.panda.nq != 7:
            raise ConfigError(f"{w}.panda.locked_joints={self.panda.locked_joints!r}: this experiment needs all 7 "
                              "joints")
        for name, zero_ok in (("duration", False), ("learning_rate_scale", False), ("varsigma", True),
                              ("chunk_s", False), ("transient_s", True), ("sigma_bound", False),
                              ("checkpoint_s", False), ("rss_growth_limit_mb", False), ("wall_ratio_limit", False)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                           and (v >= 0 if zero_ok else v > 0)):
                raise ConfigError(f"{w}.{name}={v!r} must be a finite number {'>= 0' if zero_ok else '> 0'}")
        if self.transient_s >= self.duration:
            raise ConfigError(f"{w}.transient_s={self.transient_s!r} must be < duration={self.duration!r} [s]")
        r = self.chunk_s / float(self.controller.period)
        if abs(r - round(r)) > 1e-6 * max(1.0, r):
            raise ConfigError(f"{w}.chunk_s={self.chunk_s!r} must be a whole number of controller periods "
                              f"(controller.period = {self.controller.period!r} s)")
        if self.wall_ratio_limit < 1.0:
            raise ConfigError(f"{w}.wall_ratio_limit={self.wall_ratio_limit!r} must be >= 1 (1 = constant cost)")


def soak_controller(config: PandaSoakConfig) -> DnnIsmConfig:
    """The controller the soak runs: ``config.controller`` with both learning rates times
    ``learning_rate_scale`` and ς = ``varsigma`` (when > 0)."""
    c = config.controller
    k = float(config.learning_rate_scale)
    out = dataclasses.replace(c, phi=dataclasses.replace(c.phi, learning_rate=c.phi.learning_rate * k),
                              psi=dataclasses.replace(c.psi, learning_rate=c.psi.learning_rate * k))
    if config.varsigma > 0:
        out = dataclasses.replace(out, supervisor=dataclasses.replace(c.supervisor, varsigma=float(config.varsigma)))
    return out


def _window_wall_per_minute(s: dict, first: bool, window: float, key: str = "wall_s") -> float:
    """Wall time (``key="cpu_s"``: CPU time) per simulated minute [s] of the chunks in the
    first (last) ``window`` s."""
    if s["t_end"].size == 0:
        return math.nan
    if first:
        m = s["t_end"] <= s["t_start"][0] + window + 1e-9
    else:
        m = s["t_start"] >= s["t_end"][-1] - window - 1e-9
    span = float(np.sum(s["t_end"][m] - s["t_start"][m]))
    return float(np.sum(s[key][m])) / (span / 60.0) if span > 0 else math.nan


def _finite_or_none(v):
    return None if v is None or not math.isfinite(v) else float(v)


def soak_metrics(run: LongRun, config: PandaSoakConfig) -> dict:
    """The metrics of one soak run (module docstring) from its per-chunk statistics."""
    s = run.series()
    n = s["t_end"].size
    cp = float(config.checkpoint_s)
    window = min(cp, 0.5 * run.duration)
    at_cp = np.flatnonzero(s["t_end"] >= cp - 1e-9)
    i_cp = int(at_cp[0]) if at_cp.size else n - 1
    m = {}
    if n:
        m["rss_peak_mb_10min"] = float(s["rss_peak_mb"][i_cp])
        m["rss_peak_mb_60min"] = float(s["rss_peak_mb"][-1])
        m["rss_growth_mb"] = m["rss_peak_mb_60min"] - m["rss_peak_mb_10min"]
        m["rss_now_mb_10min"] = _finite_or_none(s["rss_mb"][i_cp])
        m["rss_now_mb_end"] = _finite_or_none(s["rss_mb"][-1])
        m["rss_checkpoint_t"] = float(s["t_end"][i_cp])
    else:
        for k in ("rss_peak_mb_10min", "rss_peak_mb_60min", "rss_growth_mb", "rss_now_mb_10min", "rss_now_mb_end",
                  "rss_checkpoint_t"):
            m[k] = None
    first = _window_wall_per_minute(s, True, window)
    last = _window_wall_per_minute(s, False, window)
    m["wall_time_s"] = run.wall_time_s
    m["wall_per_sim_minute_first10_s"] = _finite_or_none(first)
    m["wall_per_sim_minute_last10_s"] = _finite_or_none(last)
    m["wall_ratio_last10_over_first10"] = _finite_or_none(last / first) if first > 0 else None
    cf, cl = (_window_wall_per_minute(s, f, window, "cpu_s") for f in (True, False))
    m["cpu_per_sim_minute_first10_s"] = _finite_or_none(cf)
    m["cpu_per_sim_minute_last10_s"] = _finite_or_none(cl)
    m["cpu_ratio_last10_over_first10"] = _finite_or_none(cl / cf) if cf > 0 else None
    m["timing_window_s"] = window
    m["max_norm_sigma_after_transient"] = _finite_or_none(run.max_of("max_norm_sigma_after_transient"))
    m["max_norm_ratio"] = _finite_or_none(run.max_of("max_norm_ratio"))
    m["any_nonfinite"] = bool(np.any(s["any_nonfinite"])) or (run.failure is not None and (
        run.failure.startswith("SimulationError") or run.failure.startswith("NonFinite")))
    m["failure"] = run.failure
    m["completed"] = run.completed()
    m["t_end"] = run.t_end
    t1 = s["t1_end"][-1] if n else math.nan
    m["t1"] = float(t1) if math.isfinite(t1) and t1 >= 0 else None
    m["max_norm_q_err"] = _finite_or_none(run.max_of("max_norm_q_err"))
    m["max_norm_q_err_after_first_chunk"] = _finite_or_none(float(np.nanmax(s["max_norm_q_err"][1:]))) \
        if n > 1 and np.any(np.isfinite(s["max_norm_q_err"][1:])) else None
    m["max_abs_u"] = _finite_or_none(run.max_of("max_abs_u"))
    m["mean_rho_last_chunk"] = _finite_or_none(s["mean_rho"][-1]) if n else None
    m["log_mb_per_chunk"] = float(np.max(s["log_mb"])) if n else None
    m["log_mb_cleared_total"] = float(np.sum(s["log_mb"]))
    steps = int(np.sum(s["controller_samples"]))
    m["controller_steps"] = steps
    m["us_per_step"] = 1e6 * run.wall_time_s / max(steps, 1)
    m["chunks"] = n
    m["limits"] = {"norm_ratio": 1.0, "sigma_bound": float(config.sigma_bound),
                   "rss_growth_limit_mb": float(config.rss_growth_limit_mb),
                   "wall_ratio_limit": float(config.wall_ratio_limit), "transient_s": float(config.transient_s)}
    m["acceptance"] = acceptance(m, config)
    return m


def acceptance(m: dict, config: PandaSoakConfig) -> dict:
    """Each acceptance item's verdict (None when not measured)."""

    def le(v, lim):
        return None if v is None else bool(v <= lim)

    return {
        "weights_in_balls": le(m.get("max_norm_ratio"), 1.0),
        "sigma_bounded_after_transient": le(m.get("max_norm_sigma_after_transient"), config.sigma_bound),
        "no_nonfinite": bool(not m["any_nonfinite"] and m["completed"]),
        "memory_flat": le(m.get("rss_growth_mb"), config.rss_growth_limit_mb),
        "wall_per_minute_constant": le(m.get("wall_ratio_last10_over_first10"), config.wall_ratio_limit),
    }


def _plots(results, run: LongRun, config: PandaSoakConfig) -> None:
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, reference_line

    s = run.series()
    tm = s["t_end"] / 60.0
    fig, ax = figure_grid(4, 1, row_height=1.8, title=f"panda-soak: {run.t_end / 60:.1f} simulated minutes at "
                          f"{1.0 / float(config.controller.period):.0f} Hz, per {config.chunk_s:g}-s chunk")
    ax[0].semilogy(tm, np.maximum(s["max_norm_sigma"], 1e-9), ".-", lw=0.8, label="max ||σ||")
    ax[0].semilogy(tm, np.maximum(s["max_norm_sigma_after_transient"], 1e-9), ".", ms=3,
                   label=f"max ||σ||, t >= {config.transient_s:g} s")
    reference_line(ax[0], config.sigma_bound, label=f"bound {config.sigma_bound:g}")
    label_axes(ax[0], "max ||σ||", "-")
    ax[1].plot(tm, s["max_norm_ratio"], ".-", lw=0.8, label="max ||θ_b||/(V̄_b + α_b)")
    reference_line(ax[1], 1.0, label="ball (1)")
    ax[1].set_ylim(0, 1.1)
    label_axes(ax[1], "norm ratio", "-")
    ax[2].plot(tm, s["rss_mb"], ".-", lw=0.8, label="RSS now")
    ax[2].plot(tm, s["rss_peak_mb"], ".-", lw=0.8, label="peak RSS")
    label_axes(ax[2], "RSS", "MB")
    ax[3].plot(tm, s["wall_s"], ".-", lw=0.8, label="wall per chunk")
    label_axes(ax[3], "wall time", "s", xlabel="simulated time [min]")
    results.save_figure(finish(fig, ax), "fig_soak")


def run(config: PandaSoakConfig, results, progress: bool = True) -> dict:
    """Runs the soak in chunks; returns the metrics (module docstring)."""
    config.validate()
    ctrl = soak_controller(config)
    sim = config.simulation
    loop = build_panda_dnn_ism(ctrl, config.panda, config.reference.trajectory(),
                               disturbance=config.disturbance.trajectory(), injection=config.disturbance.injection,
                               log_period=sim.log_period)
    lr = simulate_in_chunks(loop, config.duration, sim, chunk_s=config.chunk_s, transient_s=config.transient_s,
                            progress=progress, desc="panda-soak")
    metrics = soak_metrics(lr, config)
    metrics["effective_learning_rates"] = [float(ctrl.phi.learning_rate), float(ctrl.psi.learning_rate)]
    metrics["effective_varsigma"] = float(ctrl.supervisor.varsigma)
    metrics["controller_period"] = float(ctrl.period)
    results.save_timeseries("soak_chunks", **lr.series())
    try:
        _plots(results, lr, config)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    return metrics


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def summarize(m: dict) -> list[dict]:
    """The end-of-run table of ``dnnism-drake run panda-soak``: the acceptance items of issue
    14 (PASS/FAIL) and the figures behind them."""
    from dnnism_drake.experiments import summary_row

    a = m.get("acceptance", {})
    lim = m.get("limits", {})
    return [
        summary_row("max norm ratio max_b ||θ_b||/(V̄_b + α_b) (weights in balls)", m.get("max_norm_ratio"),
                    "<= 1", passed=a.get("weights_in_balls")),
        summary_row(f"max ||σ|| for t >= {_fmt(lim.get('transient_s'))} s", m.get("max_norm_sigma_after_transient"),
                    f"<= {_fmt(lim.get('sigma_bound'))}", passed=a.get("sigma_bounded_after_transient")),
        summary_row("non-finite values / early stop (t_end [s])", m.get("t_end"),
                    "none; " + ("completed" if m.get("completed") else f"stopped: {m.get('failure')}"),
                    passed=a.get("no_nonfinite")),
        summary_row("peak RSS growth, 10 min -> end [MB]", m.get("rss_growth_mb"),
                    f"<= {_fmt(lim.get('rss_growth_limit_mb'))} (peak {_fmt(m.get('rss_peak_mb_10min'))} -> "
                    f"{_fmt(m.get('rss_peak_mb_60min'))} MB)",
                    passed=a.get("memory_flat")),
        summary_row("wall per sim minute, last 10 / first 10", m.get("wall_ratio_last10_over_first10"),
                    f"<= {_fmt(lim.get('wall_ratio_limit'))} ({_fmt(m.get('wall_per_sim_minute_first10_s'))} -> "
                    f"{_fmt(m.get('wall_per_sim_minute_last10_s'))} s)", passed=a.get("wall_per_minute_constant")),
        summary_row("CPU per sim minute, last 10 / first 10", m.get("cpu_ratio_last10_over_first10"),
                    f"{_fmt(m.get('cpu_per_sim_minute_first10_s'))} -> {_fmt(m.get('cpu_per_sim_minute_last10_s'))} s"),
        summary_row("wall time [s]", m.get("wall_time_s")),
        summary_row("t1, start of phase 2 [s]", m.get("t1")),
        summary_row("max |u| [N m]", m.get("max_abs_u")),
    ]


EXPERIMENT = Experiment(
    name="panda-soak",
    summary="beyond the thesis: one simulated hour of the Panda DNN-ISM at 1 kHz: weights in their balls, "
            "bounded sigma, flat memory, constant wall time per minute",
    config_type=PandaSoakConfig,
    run=run,
    summarize=summarize,
)
