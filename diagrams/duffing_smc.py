"""``duffing-smc``: conventional first-order SMC on the Duffing oscillator (§5.5.1, Fig. 5.4).

The comparison of §5.5.1 (spec-ch5 §3.2): the Duffing oscillator (2.3) with the matched
disturbance h(t) = 0.1 sin t, the constant set point x* = [1.25, 0], the sliding variable
σ = (x1 − x1*) + (x2 − x2*) and the relay u = −ρ sign(σ) sampled at Ts = 1e-4 s, for
ρ ∈ {0.15, 0.25, 0.5, 0.75}. Fig. 5.4 shows σ on [6, 20] s: no gain keeps σ at zero.

Physics. With C = [1 1] and η_d = 1 the x2 terms cancel: σ' = x1 − x1³ + h + u. On the
manifold near x1* = 1.25 a sliding mode needs ρ > |x1* − x1*³| + max|h| = 0.703 + 0.1 ≈ 0.803
(:func:`sliding_gain_bound`), so all four gains fail, 0.75 only slightly (σ escapes while
h(t) < −0.047). ρ = 0.85 slides, with the sampled relay's band |σ| ≲ Ts (ρ + F).

Diagram, per gain::

    Sine(h) ──────────────► DuffingPlant.h
    SmcBaseline.u ────────► DuffingPlant.u
    DuffingPlant.x ───────► SmcBaseline.x
    ConstantVectorSource(x*) ► SmcBaseline.x_ref

Structure for overlays: :func:`simulate` runs ONE closed loop for any controller factory
(ports ``x``, ``x_ref`` in; ``u``, ``sigma`` out, sampled) and returns a :class:`RunLog`;
:func:`simulate_smc` is the SMC case. :func:`report` writes the files for a list of SMC logs
plus ``extra`` curves, and :func:`run_metrics` takes a window, so the DNN-ISM of Fig. 5.3 is
one more :class:`RunLog` (``report(config, logs, results, extra=[dnn_log])`` and
``run_metrics(config, dnn_log, window=[15, 20])``).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.analysis import metrics as M
from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops.sampled import SampledRun, check_sampled_loop, simulate_sampled_loop
from dnnism_drake.plants.duffing import DuffingConfig


@dataclasses.dataclass
class DuffingSmcConfig:
    """Config of ``duffing-smc`` (§5.5.1, Fig. 5.4; spec-ch5 §3.2).

    Attributes:
        duration: simulated time [s] (Fig. 5.4 ends at 20 s).
        rhos: the switching gains ρ compared in Fig. 5.4.
        x_ref: the constant set point x* (the first equilibrium of §5.5.1).
        C: the sliding-surface row, σ = C (x − x*) = (x1 − x1*) + (x2 − x2*).
        h_amplitude: amplitude of h(t) = A sin(ω t + φ) (0.1 in §5.5.1).
        h_frequency: ω [rad/s] (1 in §5.5.1).
        h_phase: φ [rad] (0 in §5.5.1).
        plant: the Duffing parameters; η_d = 1 [UNSURE] and x(0) = [0, 0] [NOT REPORTED].
        period: the controller's sampling period Ts [s] ("time step 1e-4" of §5.5.1).
        integrator: Drake integration scheme of the plant. Default runge_kutta2 (Heun) in
            fixed-step mode with step Ts: the input is piecewise constant between samples,
            so a fixed step landing on every sample loses nothing to the discontinuity.
            Measured on 2 s at Ts = 1e-4 (CPU time per simulated second / max |x − x_RK5|):
            runge_kutta2 0.57 s / 1.3e-9; runge_kutta3 (error-controlled, max_step = Ts)
            0.82 s / 3e-14; explicit_euler 0.38 s / 1.5e-4 (as large as the sliding band
            Ts(ρ + F) ≈ 1.65e-4, so too coarse) [NOT REPORTED; spec-ch5 §3.1 suggests RK4/RK2].
        max_step: integrator step [s] (fixed step, or the max step of an error-controlled
            scheme); must be <= period so that every sample is an integration point.
        fixed_step: run the integrator in fixed-step mode (ignored by schemes that only
            have it).
        window: the window [t0, t1] of the metrics and of the σ plot (Fig. 5.4's [6, 20] s),
            clipped to the duration.
        reach_tolerance: ``t_first_reach`` is the first sample with |σ| <= this; 1e-3 is the
            practical-sliding threshold ς of Ch. 5 [choice].
        save_every: keep every n-th sample in timeseries.npz and the plots (the metrics use
            every sample); 10 keeps the file small [choice, not in the dissertation].
        dnn_ism: overlay the DNN-ISM of Fig. 5.3 (§5.5.1 controller, same loop) on Fig. 5.4 and
            report ``dnn_ism_max_abs_sigma_15_20`` (the comparison the dissertation makes).

    Notes:
        [UNSURE] η_d = 1 (Ch. 5 does not restate it; §2.4.3's value). [NOT REPORTED] x(0) = [0, 0];
        the plant integrator (see ``integrator``). sign(0) = 0 in the relay (measure-zero in
        practice). The dissertation's figure shows only σ on [6, 20] s; ``t_first_reach`` and
        the chattering index are ours.
    """

    duration: float = 20.0
    rhos: list[float] = dataclasses.field(default_factory=lambda: [0.15, 0.25, 0.5, 0.75])
    x_ref: list[float] = dataclasses.field(default_factory=lambda: [1.25, 0.0])
    C: list[float] = dataclasses.field(default_factory=lambda: [1.0, 1.0])
    h_amplitude: float = 0.1
    h_frequency: float = 1.0
    h_phase: float = 0.0
    plant: DuffingConfig = dataclasses.field(default_factory=DuffingConfig)
    period: float = 1e-4
    integrator: str = "runge_kutta2"
    max_step: float = 1e-4
    fixed_step: bool = True
    window: list[float] = dataclasses.field(default_factory=lambda: [6.0, 20.0])
    reach_tolerance: float = 1e-3
    dnn_ism: bool = True
    save_every: int = 10

    def validate(self) -> None:
        where = "DuffingSmcConfig"
        if len(self.rhos) == 0:
            raise ConfigError(f"{where}.rhos={self.rhos!r} must list at least one gain")
        for i, r in enumerate(self.rhos):
            check_positive(where, f"rhos[{i}]", r)
        as_vector(where, "x_ref", self.x_ref, size=2)
        as_vector(where, "C", self.C, size=2)
        for name in ("h_amplitude", "h_frequency", "h_phase"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ConfigError(f"{where}.{name}={v!r} must be finite")
        check_positive(where, "reach_tolerance", self.reach_tolerance)
        check_sampled_loop(where, period=self.period, integrator=self.integrator, max_step=self.max_step)
        w = as_vector(where, "window", self.window, size=2)
        if not (0.0 <= w[0] < w[1]):
            raise ConfigError(f"{where}.window={self.window!r} must satisfy 0 <= t0 < t1")
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")


#: one closed-loop run on the controller's sample times (the library's loop record)
RunLog = SampledRun


def sliding_gain_bound(config: DuffingSmcConfig) -> float:
    """F = |x1*(1 − x1*²) − η_d x2*| + |A|: the gain a sliding mode at x* needs (ρ > F)."""
    x1, x2 = config.x_ref
    return abs(x1 * (1.0 - x1 * x1) - config.plant.eta_d * x2) + abs(config.h_amplitude)


def metric_window(config: DuffingSmcConfig, window=None) -> tuple[float, float]:
    """The metrics window (``config.window`` unless given), clipped to [0, duration]."""
    w = config.window if window is None else window
    return M.clip_window(w[0], w[1], config.duration)


def simulate(config: DuffingSmcConfig, make_controller, *, label: str, progress: bool = False,
             params: dict | None = None) -> RunLog:
    """Simulates the Duffing plant with h(t) and x* under one sampled controller.

    Args:
        config: the experiment config (plant, disturbance, set point, integrator, duration).
        make_controller: ``make_controller(builder) -> system`` adds the controller to the
            DiagramBuilder; it has vector input ports ``x`` (2) and ``x_ref`` (2) and output
            ports ``u`` (1) and ``sigma`` (1) taken from discrete state with period
            ``config.period`` and first sample at t = 0.
        label: the curve's label (legends, metrics).
        progress: show a progress bar.
        params: extra values stored in the log (e.g. ``{"rho": 0.5}``).
    Returns:
        A :class:`RunLog` with samples t_k = k Ts, k = 0 .. round(duration/Ts) − 1.
    """
    from pydrake.systems.primitives import Sine

    from dnnism_drake.plants.duffing import DuffingPlant

    disturbance = Sine(np.array([config.h_amplitude]), np.array([config.h_frequency]), np.array([config.h_phase]))
    disturbance.set_name("h")
    plant = DuffingPlant(config.plant)
    plant.set_name("plant")
    return simulate_sampled_loop(plant, make_controller, np.asarray(config.x_ref, float), duration=config.duration,
                                 period=config.period, disturbance=disturbance, integrator=config.integrator,
                                 max_step=config.max_step, fixed_step=config.fixed_step, label=label,
                                 progress=progress, params=params, where="DuffingSmcConfig")


def simulate_smc(config: DuffingSmcConfig, rho: float, *, progress: bool = False) -> RunLog:
    """One run of the conventional SMC (scheme S5) with gain ``rho``."""
    from dnnism_drake.control.smc import SmcBaseline

    def make(builder):
        return builder.AddNamedSystem("smc", SmcBaseline(np.asarray(config.C, float).reshape(1, 2), rho,
                                                         config.period, num_states=2))

    return simulate(config, make, label=f"SMC ρ = {rho:g}", progress=progress, params={"rho": float(rho)})


def run_metrics(config: DuffingSmcConfig, log: RunLog, window=None) -> dict:
    """The figures of merit of one run on a window (default ``config.window``, Fig. 5.4's
    [6, 20] s), clipped to the duration; the names carry the unclipped window, e.g.
    ``max_abs_sigma_6_20`` (a DNN-ISM curve would use ``window=[15, 20]``)."""
    w = config.window if window is None else window
    t0, t1 = metric_window(config, w)
    sfx = M.window_suffix(w)
    e1 = log.x[:, 0] - config.x_ref[0]
    out = dict(log.params)
    out.update({
        f"max_abs_sigma_{sfx}": M.max_abs_in_window(log.t, log.sigma, t0, t1),
        f"rms_sigma_{sfx}": M.rms_norm_in_window(log.t, log.sigma, t0, t1),
        f"max_abs_e1_{sfx}": M.max_abs_in_window(log.t, e1, t0, t1),
        f"chattering_{sfx}": M.chattering_index(log.t, log.u, t0, t1),
        "max_abs_sigma": float(np.max(np.abs(log.sigma))) if log.sigma.size else math.nan,
        "t_first_reach": M.first_time(log.t, np.abs(log.sigma) <= config.reach_tolerance),
        "wall_time_s": log.wall_time_s,
    })
    return out


def plot_runs(config: DuffingSmcConfig, logs: list[RunLog], results) -> None:
    """Fig. 5.4 (σ on the window, every curve) and the states x1, x2 of every curve."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    t0, t1 = metric_window(config)
    shade = (t0, t1) if t0 < t1 else None
    if shade is None:  # the run ends before the window: plot the whole run
        t0, t1 = 0.0, config.duration
    fig, (ax,) = P.figure_grid(1, title="Conventional SMC on the Duffing oscillator (cf. Fig. 5.4)")
    for lg in logs:
        tw, sw = M.window(lg.t[::k], lg.sigma[::k], t0, t1)
        P.plot_series(ax, tw, sw, label=lg.label)
    P.reference_line(ax, 0.0)
    P.label_axes(ax, r"$\sigma$", None, xlabel=True)
    results.save_figure(P.finish(fig, [ax], xlim=(t0, t1)), "sigma_window")

    panels = [
        {"name": "$x_1$", "unit": None, "ref": config.x_ref[0],
         "series": [{"y": lg.x[::k, 0], "t": lg.t[::k], "label": lg.label} for lg in logs]},
        {"name": "$x_2$", "unit": None, "ref": config.x_ref[1],
         "series": [{"y": lg.x[::k, 1], "t": lg.t[::k], "label": lg.label} for lg in logs]},
        {"name": r"$\sigma$", "unit": None,
         "series": [{"y": lg.sigma[::k], "t": lg.t[::k], "label": lg.label} for lg in logs]},
    ]
    fig = P.time_series_grid(None, panels, title="Duffing oscillator under SMC: states and σ",
                             shade=shade, legend="first")
    results.save_figure(fig, "states")


def save_logs(config: DuffingSmcConfig, logs: list[RunLog], results, name: str = "timeseries") -> None:
    """Writes the (decimated) logs: t, and per run x1, x2, sigma, u stacked along axis 0."""
    k = int(config.save_every)
    n = min(lg.t.size for lg in logs)
    results.save_timeseries(
        name,
        t=logs[0].t[:n:k],
        labels=np.array([lg.label for lg in logs]),
        rho=np.array([lg.params.get("rho", np.nan) for lg in logs], dtype=float),
        x1=np.stack([lg.x[:n:k, 0] for lg in logs]),
        x2=np.stack([lg.x[:n:k, 1] for lg in logs]),
        sigma=np.stack([lg.sigma[:n:k] for lg in logs]),
        u=np.stack([lg.u[:n:k] for lg in logs]),
    )


def report(config: DuffingSmcConfig, logs: list[RunLog], results, *, extra: list[RunLog] = ()) -> dict:
    """Writes timeseries.npz and the plots of every curve (the SMC runs ``logs``, then the
    ``extra`` curves, e.g. a DNN-ISM run) and returns the metrics, with one entry of
    ``runs`` per SMC run. The caller adds the extra curves' metrics (see :func:`run_metrics`)."""
    curves = [*logs, *extra]
    t0, t1 = metric_window(config)
    save_logs(config, curves, results)
    plot_runs(config, curves, results)
    return {
        "window_s": [t0, t1] if t0 < t1 else None,  # None: the run ends before the window
        "sliding_gain_bound": sliding_gain_bound(config),
        "period_s": config.period,
        "integrator": config.integrator,
        "runs": [run_metrics(config, lg) for lg in logs],
    }


def run(config: DuffingSmcConfig, results, progress: bool = True) -> dict:
    """Runs every gain of ``config.rhos``; writes timeseries.npz and the plots. With
    ``config.dnn_ism`` the DNN-ISM curve of Fig. 5.3 is overlaid (see :func:`add_dnn_ism_overlay`)."""
    logs = [simulate_smc(config, rho, progress=progress) for rho in config.rhos]
    if not config.dnn_ism:
        return report(config, logs, results)
    return add_dnn_ism_overlay(config, logs, results, progress=progress)


# --------------------------------------------------------------------------------------------
# DNN-ISM overlay of Fig. 5.4 (owned by the DNN-ISM blocks; kept apart from the SMC code above)
# --------------------------------------------------------------------------------------------
#: the window of the DNN-ISM figure of merit (A2: "the DNN-ISM max |σ| on [15, 20] s is
#: smaller than every SMC one", spec-ch5 §4.2)
DNN_ISM_WINDOW = (15.0, 20.0)


def simulate_dnn_ism(config: DuffingSmcConfig, controller=None, *, progress: bool = False) -> RunLog:
    """The DNN-ISM of Fig. 5.3 (scheme S3, §5.5.1) in the SAME loop as the SMC runs (plant,
    h, x(0), constant x* = [1.25, 0], integrator), as one more :class:`RunLog`.

    Args:
        config: the duffing-smc config (its ``period`` is the controller's Ts).
        controller: a :class:`~dnnism_drake.control.dnn_ism_math.DnnIsmConfig`; default the
            §5.5.1 controller (:func:`~dnnism_drake.control.dnn_ism_math.duffing_config`) with
            ``period = config.period``.
    """
    from dnnism_drake.control.dnn_ism import DnnIsmController
    from dnnism_drake.control.dnn_ism_math import duffing_config

    cfg = controller if controller is not None else duffing_config(period=config.period)

    def make(builder):
        return builder.AddNamedSystem("dnn_ism", DnnIsmController(cfg, name="dnn_ism"))

    return simulate(config, make, label="DNN-ISM", progress=progress, params={"scheme": "DNN-ISM"})


def add_dnn_ism_overlay(config: DuffingSmcConfig, logs: list[RunLog], results, *, progress: bool = False,
                        controller=None) -> dict:
    """Runs the DNN-ISM curve, overlays it on Fig. 5.4 and the state plots, and adds its
    metrics: ``dnn_ism_max_abs_sigma_15_20`` (NaN when the run ends before 15 s),
    ``dnn_ism`` (its figures of merit on the Fig. 5.4 window and on [15, 20]) and
    ``dnn_ism_below_every_smc`` (A2's last item). The SMC time series stay in timeseries.npz;
    the DNN-ISM curve goes to timeseries_dnn_ism.npz."""
    dnn = simulate_dnn_ism(config, controller, progress=progress)
    t0, t1 = metric_window(config)
    save_logs(config, logs, results)
    save_logs(config, [dnn], results, name="timeseries_dnn_ism")
    plot_runs(config, [*logs, dnn], results)
    metrics = {
        "window_s": [t0, t1] if t0 < t1 else None,
        "sliding_gain_bound": sliding_gain_bound(config),
        "period_s": config.period,
        "integrator": config.integrator,
        "runs": [run_metrics(config, lg) for lg in logs],
    }
    dm = run_metrics(config, dnn)
    dm.update(run_metrics(config, dnn, window=list(DNN_ISM_WINDOW)))
    key = f"max_abs_sigma_{M.window_suffix(list(DNN_ISM_WINDOW))}"
    metrics["dnn_ism_max_abs_sigma_15_20"] = dm[key]
    smc_max = [r[f"max_abs_sigma_{M.window_suffix(config.window)}"] for r in metrics["runs"]]
    ok = [m for m in smc_max if not math.isnan(m)]
    metrics["dnn_ism_below_every_smc"] = (bool(dm[key] < min(ok)) if ok and not math.isnan(dm[key]) else None)
    metrics["dnn_ism"] = dm
    return metrics


EXPERIMENT = Experiment(
    name="duffing-smc",
    summary="§5.5.1 / Fig. 5.4: conventional SMC u = −ρ sign(σ) on the Duffing oscillator, ρ ∈ {0.15, 0.25, 0.5, 0.75}",
    config_type=DuffingSmcConfig,
    run=run,
)
