"""``duffing-smc-family``: first-order, boundary-layer and super-twisting SMC vs DNN-ISM (beyond the thesis).

The §5.5.1 set-up of ``duffing-smc`` (spec-ch5 §3.2), the same library loop
(:func:`~dnnism_drake.loops.simulate_sampled_loop`, as ``duffing-smc``):
the Duffing oscillator (2.3) (η_d = 1, x(0) = 0), h(t) = 0.1 sin t, the constant set point
x* = [1.25, 0], σ = (x1 − x1*) + (x2 − x2*), every controller sampled at Ts = 1e-4 s with the
plant on fixed-step runge_kutta2 at the same step. Four controllers, the same gain budget:

* ``smc``: the relay u = −ρ sign σ (2.5) (:class:`~dnnism_drake.control.smc.SmcBaseline`), ρ = 0.25;
* ``boundary_layer``: u = −ρ σ/(|σ| + ε) (5.70)
  (:class:`~dnnism_drake.control.smc.SmcBaseline` with ``law="boundary_layer"``), ρ = 0.25, ε = 1e-3;
* ``super_twisting``: u = −k1 |σ|^{1/2} sign σ + v, v' = −k2 sign σ
  (:class:`~dnnism_drake.control.super_twisting.SuperTwistingController`) with the standard
  gains of L = ρ = 0.25: k1 = 1.5 √L = 0.75, k2 = 1.1 L = 0.275;
* ``dnn_ism``: the §5.5.1 DNN-ISM (:func:`~dnnism_drake.control.dnn_ism_math.duffing_config`)
  (:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`) in the same loop.

The gain budget [choice]: the issue's "the same L as first-order SMC ρ = 0.25", i.e. L = ρ.
Physics: σ' = x1 − x1³ + h + u =: d + u. A sliding mode of a bounded law needs
|u| > |d| ≈ |x1* − x1*³| + |h| ≈ 0.80 near x*, so the relay and the boundary layer with
|u| ≤ 0.25 both fail (the same max |σ| ≈ 0.216 on [6, 20] s). The STA needs only |d'| ≤ L:
near x*, d' = (1 − 3 x1²) x2 + h' ≈ 0.1 cos t, so L = 0.25 is a valid bound once there; its
integral term v builds up the missing −d = −(x1 − x1³) − h ≈ 0.70 ± 0.1 (measured
u ∈ [0.59, 0.80] on [6, 20] s), so |u| exceeds 0.25 (max |u| ≈ 0.84 at t = 0). Measured on
20 s: STA max |σ| on [6, 20] s ≈ 7e-9 (the sampled 2-sliding band, O(Ts²)) against 0.216 for
the relay and the boundary layer, and 0.017 for the DNN-ISM (still learning before 15 s).
"Same L" is therefore not the same amplitude of u; the ``control_*`` metrics show the price
(∫u² dt: 8.65 for the STA against 1.25 for the relay).

Metrics per controller ``c`` (keys ``<name>_<c>``): ``max_abs_sigma_6_20`` (σ = C (x − x*)
from the sampled state, the same σ for all four, also the DNN-ISM's σ0), ``rms_e1_6_20``
(e1 = x1 − x1*), ``chattering_6_20`` (total variation of u per second on the window),
``control_total_variation`` (Σ_k |u_k − u_{k−1}| over the whole run, total, units of u),
``control_energy`` (∫ u² dt over the whole run = Ts Σ_k u_k², exact for the held u),
``max_abs_u``; the DNN-ISM also gets ``max_abs_sigma_ism_6_20_dnn_ism`` (its own integral
sliding variable). Windows are clipped to the run (NaN when the run ends before 6 s).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.analysis import metrics as M
from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.loops.sampled import SampledRun, check_sampled_loop, simulate_sampled_loop
from dnnism_drake.plants.duffing import DuffingConfig

#: the controllers, in plot order
CONTROLLERS = ("smc", "boundary_layer", "super_twisting", "dnn_ism")
LABELS = {"smc": "SMC (relay)", "boundary_layer": "boundary-layer SMC", "super_twisting": "super-twisting",
          "dnn_ism": "DNN-ISM"}
#: the figures of merit, each reported as ``<name>_<controller>``
METRIC_NAMES = ("max_abs_sigma_6_20", "rms_e1_6_20", "chattering_6_20", "control_total_variation",
                "control_energy", "max_abs_u")


@dataclasses.dataclass
class DuffingSmcFamilyConfig:
    """Config of ``duffing-smc-family`` (beyond the dissertation; the loop of §5.5.1 / spec-ch5 §3.2).

    Attributes:
        duration: simulated time [s] (20, as Fig. 5.4).
        controllers: which of ``smc``, ``boundary_layer``, ``super_twisting``, ``dnn_ism`` to run.
        rho: the first-order gain ρ of the relay and of the boundary layer (0.25: the issue's
            comparison gain, one of Fig. 5.4's).
        eps_bl: the boundary-layer width ε of (5.70); 1e-3 = the practical-sliding threshold
            ς of Ch. 5, as ``SwitchingConfig.eps_bl`` [choice].
        sta_L: the bound L of the super-twisting's standard gains k1 = 1.5 √L, k2 = 1.1 L;
            0.25 = ρ: "the same L as first-order SMC ρ = 0.25" (the issue) [choice].
        x_ref: the constant set point x* (§5.5.1's first equilibrium, as ``duffing-smc``).
        C: the sliding row, σ = C (x − x*) = (x1 − x1*) + (x2 − x2*).
        h_amplitude: amplitude A of h(t) = A sin(ω t + φ) (0.1 in §5.5.1).
        h_frequency: ω [rad/s] (1 in §5.5.1).
        h_phase: φ [rad] (0 in §5.5.1).
        plant: the Duffing parameters (η_d = 1 [UNSURE], x(0) = [0, 0] [NOT REPORTED]).
        period: every controller's sampling period Ts [s] (1e-4, §5.5.1).
        integrator: the plant's Drake scheme (runge_kutta2 at a fixed step Ts, as ``duffing-smc``).
        max_step: the integrator's step [s], <= period (every sample an integration point).
        fixed_step: run the integrator in fixed-step mode.
        window: the metrics window [t0, t1] (Fig. 5.4's [6, 20] s), clipped to the run.
        save_every: keep every n-th sample in timeseries.npz and the plots (metrics use all).

    Notes:
        [NOT IN DISSERTATION] the boundary-layer and super-twisting runs and the gain budget
        L = ρ. The DNN-ISM is the §5.5.1 controller, whose own figure of merit is on
        [15, 20] s (duffing-smc); here every controller is measured on [6, 20] s.
    """

    duration: float = 20.0
    controllers: list[str] = dataclasses.field(default_factory=lambda: list(CONTROLLERS))
    rho: float = 0.25
    eps_bl: float = 1e-3
    sta_L: float = 0.25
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
    save_every: int = 10

    def validate(self) -> None:
        where = "DuffingSmcFamilyConfig"
        if len(self.controllers) == 0 or len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"{where}.controllers={self.controllers!r} must list distinct controllers")
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ConfigError(f"{where}.controllers: {c!r} is not one of {CONTROLLERS}")
        for name in ("rho", "eps_bl", "sta_L"):
            check_positive(where, name, getattr(self, name))
        as_vector(where, "x_ref", self.x_ref, size=2)
        as_vector(where, "C", self.C, size=2)
        for name in ("h_amplitude", "h_frequency", "h_phase"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ConfigError(f"{where}.{name}={v!r} must be finite")
        self.plant.validate()
        check_sampled_loop(where, period=self.period, integrator=self.integrator, max_step=self.max_step,
                           duration=self.duration)
        w = as_vector(where, "window", self.window, size=2)
        if not (0.0 <= w[0] < w[1]):
            raise ConfigError(f"{where}.window={self.window!r} must satisfy 0 <= t0 < t1")
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")

    def sliding_gain_bound(self) -> float:
        """F = |x1*(1 − x1*²) − η_d x2*| + |A|: the amplitude a first-order sliding mode at x* needs."""
        x1, x2 = self.x_ref
        return abs(x1 * (1.0 - x1 * x1) - self.plant.eta_d * x2) + abs(self.h_amplitude)


def simulate_controller(config: DuffingSmcFamilyConfig, name: str, *, progress: bool = False) -> SampledRun:
    """One closed-loop run of controller ``name`` in the §5.5.1 loop (a :class:`~dnnism_drake.loops.SampledRun`)."""
    from pydrake.systems.primitives import Sine

    from dnnism_drake.control.dnn_ism import DnnIsmController
    from dnnism_drake.control.dnn_ism_math import duffing_config
    from dnnism_drake.control.smc import SmcBaseline
    from dnnism_drake.control.super_twisting import SuperTwistingController
    from dnnism_drake.control.super_twisting_math import SuperTwistingConfig
    from dnnism_drake.plants.duffing import DuffingPlant

    C = np.asarray(config.C, float).reshape(1, 2)
    if name == "smc":
        make, params = (lambda b: b.AddNamedSystem("smc", SmcBaseline(C, config.rho, config.period, num_states=2)),
                        {"rho": config.rho})
    elif name == "boundary_layer":
        make, params = (lambda b: b.AddNamedSystem("boundary_layer", SmcBaseline(
            C, config.rho, config.period, num_states=2, law="boundary_layer", eps_bl=config.eps_bl)),
            {"rho": config.rho, "eps_bl": config.eps_bl})
    elif name == "super_twisting":
        sta = SuperTwistingConfig(gains="standard", L=[config.sta_L], period=config.period, input_mode="state",
                                  C=C.tolist())
        sta.validate()
        k1, k2 = sta.resolved_gains()
        make, params = (lambda b: b.AddNamedSystem("super_twisting", SuperTwistingController(sta)),
                        {"L": config.sta_L, "k1": float(k1[0]), "k2": float(k2[0])})
    elif name == "dnn_ism":
        cfg = duffing_config(period=config.period)
        make, params = lambda b: b.AddNamedSystem("dnn_ism", DnnIsmController(cfg, name="dnn_ism")), {}
    else:
        raise ConfigError(f"duffing-smc-family: controller {name!r} is not one of {CONTROLLERS}")
    h = Sine(np.array([config.h_amplitude]), np.array([config.h_frequency]), np.array([config.h_phase]))
    h.set_name("h")
    return simulate_sampled_loop(DuffingPlant(config.plant), make, np.asarray(config.x_ref, float),
                                 duration=config.duration, period=config.period, disturbance=h,
                                 integrator=config.integrator, max_step=config.max_step,
                                 fixed_step=config.fixed_step, label=LABELS[name], progress=progress,
                                 params=params, where="DuffingSmcFamilyConfig")


def save_logs(config: DuffingSmcFamilyConfig, logs: dict, results) -> None:
    """timeseries.npz (every ``save_every``-th sample): t, labels, and per controller x1, x2, sigma, u."""
    k = int(config.save_every)
    runs = list(logs.values())
    n = min(lg.t.size for lg in runs)
    results.save_timeseries("timeseries", t=runs[0].t[:n:k], labels=np.array([lg.label for lg in runs]),
                            controllers=np.array(list(logs)),
                            x1=np.stack([lg.x[:n:k, 0] for lg in runs]), x2=np.stack([lg.x[:n:k, 1] for lg in runs]),
                            sigma=np.stack([lg.sigma[:n:k] for lg in runs]), u=np.stack([lg.u[:n:k] for lg in runs]))


def controller_metrics(config: DuffingSmcFamilyConfig, log: SampledRun) -> dict:
    """The figures of merit of one run (see the module docstring), unsuffixed."""
    t0, t1 = M.clip_window(config.window[0], config.window[1], config.duration)
    sfx = M.window_suffix(config.window)
    sigma0 = (log.x - np.asarray(config.x_ref, float)) @ np.asarray(config.C, float)
    e1 = log.x[:, 0] - config.x_ref[0]
    u = log.u
    return {
        f"max_abs_sigma_{sfx}": M.max_abs_in_window(log.t, sigma0, t0, t1),
        f"rms_e1_{sfx}": M.rms_norm_in_window(log.t, e1, t0, t1),
        f"chattering_{sfx}": M.chattering_index(log.t, u, t0, t1),
        "control_total_variation": M.total_variation(u),
        "control_energy": float(config.period * np.sum(u * u)),
        "max_abs_u": float(np.max(np.abs(u))) if u.size else math.nan,
    }


def plot_family(config: DuffingSmcFamilyConfig, logs: dict, results) -> None:
    """σ (whole run, and |σ| on the window on a log scale) and u of every controller."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    t0, t1 = M.clip_window(config.window[0], config.window[1], config.duration)
    fig, (ax_s, ax_l) = P.figure_grid(2, sharex=False, title="Duffing oscillator: the SMC family vs DNN-ISM")
    for lg in logs.values():
        sigma0 = (lg.x[::k] - np.asarray(config.x_ref, float)) @ np.asarray(config.C, float)
        P.plot_series(ax_s, lg.t[::k], sigma0, label=lg.label)
        if t0 < t1:
            tw, sw = M.window(lg.t, np.abs((lg.x - np.asarray(config.x_ref, float)) @ np.asarray(config.C, float)),
                              t0, t1)
            P.plot_series(ax_l, tw[::k], np.maximum(sw[::k], 1e-16), label=lg.label)
    P.reference_line(ax_s, 0.0)
    P.label_axes(ax_s, r"$\sigma$", None, xlabel=True)
    ax_l.set_yscale("log")
    P.label_axes(ax_l, r"$|\sigma|$ on the window", None, xlabel=True)
    results.save_figure(P.finish(fig, [ax_s, ax_l], legend="first"), "sigma")

    fig, (ax_u,) = P.figure_grid(1, title="Control input u of each controller")
    for lg in logs.values():
        P.plot_series(ax_u, lg.t[::k], lg.u[::k], label=lg.label)
    P.label_axes(ax_u, "$u$", None, xlabel=True)
    results.save_figure(P.finish(fig, [ax_u], xlim=(0.0, config.duration)), "u")


def run(config: DuffingSmcFamilyConfig, results, progress: bool = True) -> dict:
    """Runs every controller of ``config.controllers``; writes timeseries.npz, sigma.png, u.png."""
    logs = {name: simulate_controller(config, name, progress=progress) for name in config.controllers}
    save_logs(config, logs, results)
    plot_family(config, logs, results)
    t0, t1 = M.clip_window(config.window[0], config.window[1], config.duration)
    metrics = {"window_s": [t0, t1] if t0 < t1 else None, "window": list(config.window), "period_s": config.period,
               "controllers": list(config.controllers), "sliding_gain_bound": config.sliding_gain_bound()}
    for name, lg in logs.items():
        for key, value in controller_metrics(config, lg).items():
            metrics[f"{key}_{name}"] = value
        metrics[f"wall_time_s_{name}"] = lg.wall_time_s
        for key, value in lg.params.items():
            if isinstance(value, (int, float)):
                metrics[f"{key}_{name}"] = value
    if "dnn_ism" in logs:
        lg = logs["dnn_ism"]
        metrics[f"max_abs_sigma_ism_{M.window_suffix(config.window)}_dnn_ism"] = M.max_abs_in_window(
            lg.t, lg.sigma, t0, t1)
    sfx = M.window_suffix(config.window)
    if "smc" in logs and "super_twisting" in logs:
        a, b = metrics[f"max_abs_sigma_{sfx}_smc"], metrics[f"max_abs_sigma_{sfx}_super_twisting"]
        metrics[f"ratio_max_abs_sigma_{sfx}_smc_over_super_twisting"] = (a / b if b > 0 else math.inf) \
            if not (math.isnan(a) or math.isnan(b)) else math.nan
    return metrics


def summarize(m: dict) -> list[dict]:
    """The headline figures: max |σ| on the window per controller; the issue's target
    "STA at least 100x below the relay" (the relay's 0.216 of Fig. 5.4 at ρ = 0.25)."""
    w = m.get("window", [6.0, 20.0])
    sfx, span = M.window_suffix(w), f"[{w[0]:g}, {w[1]:g}] s"
    rows = [summary_row(f"max |σ| on {span}, {LABELS[c]}", m.get(f"max_abs_sigma_{sfx}_{c}"))
            for c in m.get("controllers", []) if c != "super_twisting"]
    smc = m.get(f"max_abs_sigma_{sfx}_smc")
    sta = m.get(f"max_abs_sigma_{sfx}_super_twisting")
    if sta is not None:
        rows.append(summary_row(f"max |σ| on {span}, {LABELS['super_twisting']}", sta, "<= relay / 100",
                                None if smc is None or math.isnan(smc) else sta <= smc / 100))
    for c in m.get("controllers", []):
        rows.append(summary_row(f"∫u² dt, {LABELS[c]}", m.get(f"control_energy_{c}")))
    return rows


EXPERIMENT = Experiment(
    name="duffing-smc-family",
    summary=("beyond the thesis: relay, boundary-layer and super-twisting SMC (L = ρ = 0.25) vs DNN-ISM "
             "on the §5.5.1 Duffing set-up, 20 s at 1e-4 s"),
    config_type=DuffingSmcFamilyConfig,
    run=run,
    summarize=summarize,
)
