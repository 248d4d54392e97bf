"""``duffing-dnn-ism``: the two-phase DNN-ISM on the Duffing oscillator (§5.5.1, Fig. 5.3).

spec-ch5 §3.1: the Duffing oscillator (2.3) (eta_d = 1) with h(t) = 0.1 sin t, the set point
x* = [1.25, 0] on [0, 20) s and [-0.25, 0] afterwards, the sampled DNN-ISM controller
(:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`, Ts = 1e-4) with 2 x 16 tanh nets,
Gamma_Phi = 10, Gamma_Psi = 5, the nominal law (5.71), rho = 0.11 + 0.01 |u_n|, varsigma = 1e-3,
x(0) = [0, 0], fixed seed; 40 s. The plant is integrated like ``duffing-smc`` (fixed-step
runge_kutta2 at 1e-4 s, every sample an integration point).

Diagram::

    piecewise x* ─────────────► controller.x_ref
    Sine h ───────────────────► plant.h
    controller.u ─────────────► plant.u          (held between samples)
    plant.x ──────────────────► controller.x

Metrics (targets A1 of spec-ch5 §4.2, x(0) = [0, 0] pinned per review-ch5): no divergence;
max |sigma| <= 1e-2 on [15, 20) and [35, 40); max |e1| <= 1e-2 on [15, 20) and <= 2e-2 on
[35, 40); max rho <= 0.3 on [0, 20); t1 < 20 s. Windows are half-open and clipped to the run;
a window the run does not reach gives None. After t1 only about 60 % of the samples have
||sigma|| < varsigma (review-ch5): this is reported, never required.
"""

import dataclasses
import math
import time

import numpy as np

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, duffing_config
from dnnism_drake.errors import ConfigError, SimulationError, as_vector, check_positive
from dnnism_drake.experiments import Experiment, advance_with_progress
from dnnism_drake.plants.duffing import DuffingConfig

#: signals logged at every sample (metrics); everything else is logged every ``save_every``.
FULL_RATE = ("u", "sigma", "u_n", "u_r", "rho", "rho_hat", "phase", "t1", "norm_ratio")


@dataclasses.dataclass
class DuffingDnnIsmConfig:
    """Config of ``duffing-dnn-ism`` (§5.5.1, Fig. 5.3; spec-ch5 §3.1).

    Attributes:
        duration: simulated time [s] (40 in §5.5.1).
        reference_times: switching times of the piecewise-constant x* [s] (0 and 20).
        reference_values: x* on each interval ([1.25, 0] then [-0.25, 0]).
        h_amplitude, h_frequency, h_phase: h(t) = A sin(w t + phi) (0.1, 1 rad/s, 0).
        plant: the Duffing parameters; eta_d = 1 [UNSURE]; x(0) = [0, 0] [NOT REPORTED,
            pinned for A1 by review-ch5].
        controller: the DNN-ISM controller; default :func:`duffing_config` (§5.5.1: 2 x 16 tanh,
            Gamma 10 / 5, (5.71) with eps_den = 1e-4, rho = 0.11 + 0.01|u_n|, varsigma = 1e-3,
            T_arm = T_dwell = 1 s, a1 = a2 = 0.1, gamma_hi = 1, caps 20x, seed 0).
        integrator: Drake integration scheme of the plant (runge_kutta2, as duffing-smc).
        max_step: integrator step [s]; <= the controller period.
        fixed_step: fixed-step mode.
        save_every: keep every n-th sample in timeseries.npz and the plots (metrics use every
            sample).
        divergence_bound: |x| above this counts as divergence (and stops the run).
    """

    duration: float = 40.0
    reference_times: list[float] = dataclasses.field(default_factory=lambda: [0.0, 20.0])
    reference_values: list[list[float]] = dataclasses.field(default_factory=lambda: [[1.25, 0.0], [-0.25, 0.0]])
    h_amplitude: float = 0.1
    h_frequency: float = 1.0
    h_phase: float = 0.0
    plant: DuffingConfig = dataclasses.field(default_factory=DuffingConfig)
    controller: DnnIsmConfig = dataclasses.field(default_factory=duffing_config)
    integrator: str = "runge_kutta2"
    max_step: float = 1e-4
    fixed_step: bool = True
    save_every: int = 10
    divergence_bound: float = 1e3

    def validate(self) -> None:
        where = "DuffingDnnIsmConfig"
        from dnnism_drake.control.sources import piecewise_constant_values

        piecewise_constant_values(self.reference_times, self.reference_values)
        for v in self.reference_values:
            as_vector(where, "reference_values[i]", v, size=2)
        for name in ("h_amplitude", "h_frequency", "h_phase"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be finite")
        if self.controller.num_states != 2 or self.controller.num_inputs != 1:
            raise ConfigError(f"{where}.controller: num_states={self.controller.num_states!r}, num_inputs="
                              f"{self.controller.num_inputs!r}; the Duffing plant has n = 2, m = 1")
        check_positive(where, "max_step", self.max_step)
        if self.max_step > self.controller.period * (1 + 1e-12):
            raise ConfigError(f"{where}.max_step={self.max_step!r} must be <= controller.period="
                              f"{self.controller.period!r} (every sample must be an integration point)")
        from pydrake.systems.analysis import GetIntegrationSchemes

        if self.integrator not in GetIntegrationSchemes():
            raise ConfigError(f"{where}.integrator={self.integrator!r}; allowed: {GetIntegrationSchemes()}")
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")
        check_positive(where, "divergence_bound", self.divergence_bound)


@dataclasses.dataclass
class DnnIsmRun:
    """One closed-loop run sampled at t_k = k Ts: x[k] = x(t_k); the controller samples of
    t_k (sig[name][k], computed from x(t_k), u held on [t_k, t_k+1)); ``slow`` holds every
    signal of the layout every ``save_every`` samples (t_slow)."""

    t: np.ndarray
    x: np.ndarray
    x_ref: np.ndarray
    sig: dict
    t_slow: np.ndarray
    slow: dict
    wall_time_s: float
    failure: str | None
    t_end: float
    block_labels: list


def build(config: DuffingDnnIsmConfig, *, make_controller=None):
    """The Diagram of the experiment; returns (diagram, plant, controller, loggers)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, Sine

    from dnnism_drake.control.dnn_ism import DnnIsmController, add_signal_selector
    from dnnism_drake.control.sources import piecewise_constant_source
    from dnnism_drake.plants.duffing import DuffingPlant

    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DuffingPlant(config.plant))
    h = b.AddNamedSystem("h", Sine(np.array([config.h_amplitude]), np.array([config.h_frequency]),
                                   np.array([config.h_phase])))
    ref = b.AddNamedSystem("x_ref", piecewise_constant_source(config.reference_times, config.reference_values))
    ctrl = b.AddNamedSystem("controller", make_controller() if make_controller else
                            DnnIsmController(config.controller, name="controller"))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    b.Connect(ctrl.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(plant.GetOutputPort("x"), ctrl.GetInputPort("x"))
    b.Connect(ref.get_output_port(), ctrl.GetInputPort("x_ref"))
    Ts = config.controller.period
    sel = add_signal_selector(b, ctrl, FULL_RATE, name="full_rate")
    loggers = {
        "sig": LogVectorOutput(sel.get_output_port(), b, Ts),
        "x": LogVectorOutput(plant.GetOutputPort("x"), b, Ts),
        "slow": LogVectorOutput(ctrl.GetOutputPort("signals"), b, Ts * config.save_every),
    }
    return b.Build(), plant, ctrl, loggers


def simulate(config: DuffingDnnIsmConfig, *, progress: bool = False) -> DnnIsmRun:
    """Runs the closed loop; a SimulationError or a state beyond ``divergence_bound`` ends it
    early (``failure`` says why) and the logs up to then are returned."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    from dnnism_drake.control.sources import piecewise_constant_value

    diagram, plant, ctrl, loggers = build(config)
    sim = Simulator(diagram)
    integ = ResetIntegratorFromFlags(sim, config.integrator, config.max_step)
    if config.fixed_step:
        integ.set_fixed_step_mode(True)
    ctx = sim.get_mutable_context()
    failure = None
    bound = config.divergence_bound
    pc = plant.GetMyContextFromRoot(ctx)

    def monitor(_):
        from pydrake.systems.framework import EventStatus

        x = pc.get_continuous_state_vector().CopyToVector()
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > bound:
            return EventStatus.ReachedTermination(plant, f"|x| > {bound:g}")
        return EventStatus.Succeeded()

    sim.set_monitor(monitor)
    t0 = time.perf_counter()
    try:
        sim.Initialize()
        advance_with_progress(sim, config.duration, progress=progress, desc="duffing-dnn-ism")
        if ctx.get_time() < config.duration - 1e-9:
            failure = f"diverged: |x| > {bound:g} at t = {ctx.get_time():.4g} s"
    except (SimulationError, RuntimeError) as err:
        failure = f"{type(err).__name__}: {err}"
    wall = time.perf_counter() - t0
    Ts = config.controller.period
    L = ctrl.core.layout

    def data(name):
        lg = loggers[name].FindLog(ctx)
        return lg.sample_times().copy(), lg.data().T.copy()

    tx, x = data("x")
    ts, s = data("sig")
    # a sink publishing at t_k reads the sample of t_{k-1} (publish before update): re-time
    n = max(0, min(tx.size, ts.size - 1))
    t, x, s = tx[:n], x[:n], s[1:n + 1]
    from dnnism_drake.control.dnn_ism import split_selected_signals

    sig = split_selected_signals(s, ctrl, FULL_RATE)
    tl, sl = data("slow")
    from dnnism_drake.loops import sample_times

    tl, sl = sample_times(tl[1:], Ts), sl[1:]   # a publish at t reads the sample of t - Ts
    slow = {name: sl[:, getattr(L, name)] for name in L.SIGNALS}
    slow["weight_norms"] = ctrl.core.weight_norms(sl) if sl.size else np.zeros((0, 2))
    x_ref = np.array([piecewise_constant_value(config.reference_times, config.reference_values, tk) for tk in t]) \
        if t.size else np.zeros((0, 2))
    return DnnIsmRun(t=t, x=x, x_ref=x_ref, sig=sig, t_slow=tl, slow=slow, wall_time_s=wall, failure=failure,
                     t_end=ctx.get_time(), block_labels=ctrl.core.block_labels)


def _window(t, t_end, a, b):
    """Half-open [a, b) clipped to the run; None when the run does not reach it."""
    b = min(b, t_end)
    if t.size == 0 or a >= b:
        return None
    m = (t >= a) & (t < b)
    return m if np.any(m) else None


def _max_abs(t, y, t_end, a, b):
    m = _window(t, t_end, a, b)
    return None if m is None else float(np.max(np.abs(y[m])))


def run_metrics(config: DuffingDnnIsmConfig, run: DnnIsmRun) -> dict:
    """The A1 figures of merit of one run (None for windows outside the run)."""
    t, T = run.t, min(run.t_end, config.duration)
    sigma = run.sig["sigma"][:, 0]
    e1 = run.x[:, 0] - run.x_ref[:, 0] if t.size else np.zeros(0)
    rho = run.sig["rho"][:, 0]
    t1v = float(run.sig["t1"][-1, 0]) if t.size else -1.0
    t1 = t1v if t1v >= 0 else None
    diverged = run.failure is not None
    vs = config.controller.supervisor.varsigma
    after = None
    if t1 is not None and np.any(t > t1):
        after = float(np.mean(np.abs(sigma[t > t1]) < vs))
    out = {
        "max_abs_sigma_15_20": _max_abs(t, sigma, T, 15.0, 20.0),
        "max_abs_e1_15_20": _max_abs(t, e1, T, 15.0, 20.0),
        "max_abs_sigma_35_40": _max_abs(t, sigma, T, 35.0, 40.0),
        "max_abs_e1_35_40": _max_abs(t, e1, T, 35.0, 40.0),
        "max_rho_0_20": _max_abs(t, rho, T, 0.0, 20.0),
        "t1": t1,
        "diverged": diverged,
        "max_weight_norm_ratio": float(np.max(run.sig["norm_ratio"])) if t.size else None,
        # information (no target)
        "sigma_t0": float(sigma[0]) if t.size else None,
        "max_abs_sigma_5_10": _max_abs(t, sigma, T, 5.0, 10.0),
        "max_abs_sigma_20_25": _max_abs(t, sigma, T, 20.0, 25.0),
        "max_abs_e1_20_25": _max_abs(t, e1, T, 20.0, 25.0),
        "max_rho_20_40": _max_abs(t, rho, T, 20.0, 40.0),
        "rho_hat_end": run.sig["rho_hat"][-1].tolist() if t.size else None,
        "fraction_below_varsigma_after_t1": after,
        "max_abs_u": float(np.max(np.abs(run.sig["u"]))) if t.size else None,
        "projection_activations": float(run.slow["projection_count"][-1, 0]) if run.t_slow.size else None,
        "steps": int(t.size),
        "t_end": run.t_end,
        "wall_time_s": run.wall_time_s,
        "failure": run.failure,
    }
    out["a1"] = a1_check(out, config)
    return out


def a1_check(metrics: dict, config: DuffingDnnIsmConfig) -> dict:
    """Each A1 item (spec-ch5 §4.2): True / False, or None when the run is too short to tell."""

    def le(v, lim):
        return None if v is None else bool(v <= lim)

    full = config.duration >= 40.0 - 1e-9
    t1 = metrics["t1"]
    return {
        "no_divergence": not metrics["diverged"],
        "sigma_15_20_le_1e-2": le(metrics["max_abs_sigma_15_20"], 1e-2),
        "e1_15_20_le_1e-2": le(metrics["max_abs_e1_15_20"], 1e-2),
        "sigma_35_40_le_1e-2": le(metrics["max_abs_sigma_35_40"], 1e-2),
        "e1_35_40_le_2e-2": le(metrics["max_abs_e1_35_40"], 2e-2),
        "rho_0_20_le_0.3": le(metrics["max_rho_0_20"], 0.3),
        "t1_lt_20": (t1 is not None and t1 < 20.0) if (t1 is not None or config.duration >= 20.0) else None,
        "complete": full,
    }


def plot_run(config: DuffingDnnIsmConfig, run: DnnIsmRun, results) -> None:
    """Figures mirroring Fig. 5.3: states vs x*, sigma, u_n / u_r / u, rho, phase; weights."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    t = run.t[::k]
    sig = {name: v[::k] for name, v in run.sig.items()}
    x, xr = run.x[::k], run.x_ref[::k]
    panels = [
        {"name": "x_1", "series": [{"y": x[:, 0], "label": "x_1"}, {"y": xr[:, 0], "label": "x_1*", "ls": "--"}]},
        {"name": "x_2", "series": [{"y": x[:, 1], "label": "x_2"}, {"y": xr[:, 1], "label": "x_2*", "ls": "--"}]},
        {"name": "σ", "series": [{"y": sig["sigma"][:, 0], "label": "σ"}]},
        {"name": "u", "series": [{"y": sig["u"][:, 0], "label": "u", "alpha": 0.45},
                                 {"y": sig["u_r"][:, 0], "label": "u_r", "alpha": 0.8},
                                 {"y": sig["u_n"][:, 0], "label": "u_n"}]},
        {"name": "ρ", "series": [{"y": sig["rho"][:, 0], "label": "ρ"}]},
        {"name": "phase", "series": [{"y": sig["phase"][:, 0], "label": "phase (1 adapt weights, 2 adapt gain)"}],
         "ylim": (0.8, 2.2)},
    ]
    fig = P.time_series_grid(t, panels, title="DNN-ISM on the Duffing oscillator (cf. Fig. 5.3)")
    results.save_figure(fig, "fig5_3")
    # |sigma| on a log scale with the practical-sliding threshold
    fig, (ax,) = P.figure_grid(1, title="|σ| and the threshold ς")
    ax.semilogy(run.t, np.maximum(np.abs(run.sig["sigma"][:, 0]), 1e-12), lw=0.5, label="|σ|")
    P.reference_line(ax, config.controller.supervisor.varsigma, label="ς")
    t1 = float(run.sig["t1"][-1, 0]) if run.t.size else -1.0
    if t1 >= 0:
        ax.axvline(t1, color="0.3", lw=0.8, ls=":", label=f"t1 = {t1:.2f} s")
    P.label_axes(ax, "|σ|", None, xlabel=True)
    results.save_figure(P.finish(fig, [ax]), "sigma_log")
    if run.t_slow.size:
        fig = P.time_series_grid(run.t_slow, [
            {"name": "||θ||", "series": [{"y": run.slow["weight_norms"][:, 0], "label": "Φ̂"},
                                         {"y": run.slow["weight_norms"][:, 1], "label": "Ψ̂"}]},
            {"name": "max ||θ_b||/(V̄+α)", "series": [{"y": run.slow["norm_ratio"][:, 0], "label": "ratio"}]},
            {"name": "Φ̂(x), Ψ̂(x)", "series": [{"y": run.slow["f_hat"][:, 0], "label": "f̂2"},
                                               {"y": run.slow["B_hat"][:, 0], "label": "B̂"}]},
        ], title="Weights and estimates")
        results.save_figure(fig, "weights")


def save_run(config: DuffingDnnIsmConfig, run: DnnIsmRun, results) -> None:
    k = int(config.save_every)
    arrays = {"t": run.t[::k], "x": run.x[::k], "x_ref": run.x_ref[::k]}
    arrays.update({name: v[::k] for name, v in run.sig.items()})
    arrays.update({f"slow_{name}": v for name, v in run.slow.items()})
    arrays["t_slow"] = run.t_slow
    results.save_timeseries("timeseries", **arrays)


def run(config: DuffingDnnIsmConfig, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz and the plots; returns the metrics."""
    r = simulate(config, progress=progress)
    save_run(config, r, results)
    plot_run(config, r, results)
    return run_metrics(config, r)


EXPERIMENT = Experiment(
    name="duffing-dnn-ism",
    summary="§5.5.1 / Fig. 5.3: two-phase DNN-ISM on the Duffing oscillator, set-point jump at 20 s, 40 s at 1e-4 s",
    config_type=DuffingDnnIsmConfig,
    run=run,
    seed_field="controller.seed",
)
