"""``duffing-mpc-ism``: scheme B of Chapter 6, the DNN-based MPC with ISM on the Duffing oscillator
(§6.2.3, Figs. 6.5-6.6; spec-ch6 §6.B, §8.4).

The plant (2.3) with eta = 1 [UNSURE] and h(t) = 0.1 sin t; the DNN-ISM controller
(:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`, 2 x 16 tanh nets, Gamma 10 / 5, Ts =
1e-4 s, rho = 0.15 + 0.05 ||u_n||, weights adapting the whole run: ``supervisor.enabled = False``,
spec §4.2 [UNSURE]) with an external nominal ``u_n`` from
:class:`~dnnism_drake.control.mpc.DnnMpc` (N = 20, T_s = 0.05 s, Q = 100 I, R = 5, Pi = Q,
X = [-1.8, 1.8] x [-1.57, 1.57] tightened per §6.2, |u| <= 10 tightened to 9.380952, varsigma =
0.005, auxiliary law (5.71) with eps = 1e-3); x* = [0.5, 0], [1.95, 0], [0.35, 0] on [0, 10),
[10, 20), [20, 30) s; x(0) = [0, 0]; 30 s.

Diagram::

    piecewise x* ──► controller.x_ref, mpc.x_ref      Sine h ──► plant.h
    plant.x ──► controller.x, mpc.x                   controller.u ──► plant.u
    controller.{f_hat_now, B_hat_now, sigma} ──► mpc.{f_hat, B_hat, sigma}
    mpc.u_n ──► controller.u_n                         (all MPC outputs from state: no loop)

R4 ("after 0.04 s the MPC is always employed since ||sigma|| < varsigma") does NOT reproduce
with the printed parameters (measured at full length: t_mpc = 29.82 s, delta = 1 on 80 % of the
samples, |u| <= 5.98 and x in X after t_mpc; R5's plateaus hold). The mechanism, measured
against the true f2 and B = 1: the matched residual (f2 - Phi_hat) + (1 - Psi_hat) u_n + h
exceeds rho = 0.15 + 0.05 |u_n| whenever the state enters a region the networks have not
learned (from 0.2 s; after the set-point jumps at 10 and 20 s, where f2 changes by up to 2.5),
so sigma leaves the band and delta falls back to the auxiliary law until the adaptation, driven
by sigma alone, catches up (Phi_hat moves by ~0.03 per second at ||sigma|| ~ 5e-3). A larger
constant gain does not help: rho1 = 2.5 or 4 keeps sigma in the band early but then stops the
learning (sigma ~ 0), and the residual exceeds rho once x1 nears 1.7 (f2 ~ -3.2); rho1 = 4 gave
t_mpc = 18.9 s. The bound (6.33) needs rho above sup |f2 - Phi_hat| over X (~5.6 with Phi_hat
~ 0), which the input box |u| <= 10 cannot afford. ``delta_zero_windows`` records where the
auxiliary law ran.

Metrics (issue 8): ``t_mpc`` (first time from which delta stays 1; None if it never does),
``max_abs_u``, ``x1_end_0_10``, ``max_x1_10_20``, ``x1_end_20_30``, ``mpc_solve_ms_median``,
``mpc_solve_ms_p99``, ``mpc_failures``; plus ``fraction_delta_1``, ``delta_zero_windows``, ``max_abs_u_after_t_mpc``,
``max_state_violation_after_t_mpc`` and the wall time.
"""

import dataclasses
import math
import time

import numpy as np

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, duffing_config
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.constraints_math import windows
from dnnism_drake.control.mpc_math import DnnMpcConfig, duffing_mpc_config
from dnnism_drake.control.nominal_math import DuffingNominalConfig, ExternalNominalConfig
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.experiments import Experiment, advance_with_progress, summary_row
from dnnism_drake.plants.duffing import DuffingConfig


def _controller_config() -> DnnIsmConfig:
    # sigma0 = x2 (C1 = 0, C2 = 1): (6.31)
    return duffing_config(nominal=ExternalNominalConfig(), sliding=SlidingConfig(c1=0.0),
                          gain=GainConfig(rho1=0.15, rho2=0.05, gamma_hi=1.0),
                          supervisor=SupervisorConfig(enabled=False))


@dataclasses.dataclass
class DuffingMpcIsmConfig:
    """Config of ``duffing-mpc-ism`` (§6.2.3; spec-ch6 §6.B).

    Attributes:
        duration: simulated time [s] (30 in §6.2.3).
        reference_times, reference_values: the piecewise-constant x* (0 / 10 / 20 s;
            [0.5, 0], [1.95, 0] (outside X), [0.35, 0]).
        h_amplitude, h_frequency: h(t) = A sin(w t) (0.1, 1 rad/s).
        plant: the Duffing parameters (eta = 1 [UNSURE]; x(0) = [0, 0] [ASSUMED]).
        controller: the DNN-ISM with the external nominal; sigma0 = x2 (C1 = 0, C2 = 1, (6.31));
            rho = 0.15 + 0.05 ||u_n|| (§6.2.3); weights keep adapting (supervisor off)
            [UNSURE, spec §4.2].
        mpc: the MPC (:func:`duffing_mpc_config`).
        aux: the auxiliary law (6.38) = (5.71) with K = [1 2], eps = 1e-3 [ASSUMED, spec §6.B].
        integrator, max_step: fixed-step runge_kutta2 at 1e-4 s (as duffing-dnn-ism).
        save_every: keep every n-th sample in timeseries.npz and the plots.
    """

    duration: float = 30.0
    reference_times: list[float] = dataclasses.field(default_factory=lambda: [0.0, 10.0, 20.0])
    reference_values: list[list[float]] = dataclasses.field(
        default_factory=lambda: [[0.5, 0.0], [1.95, 0.0], [0.35, 0.0]])
    h_amplitude: float = 0.1
    h_frequency: float = 1.0
    plant: DuffingConfig = dataclasses.field(default_factory=DuffingConfig)
    controller: DnnIsmConfig = dataclasses.field(default_factory=_controller_config)
    mpc: DnnMpcConfig = dataclasses.field(default_factory=duffing_mpc_config)
    aux: DuffingNominalConfig = dataclasses.field(
        default_factory=lambda: DuffingNominalConfig(K=[1.0, 2.0], eps_den=1e-3))
    integrator: str = "runge_kutta2"
    max_step: float = 1e-4
    save_every: int = 10

    def validate(self) -> None:
        where = "DuffingMpcIsmConfig"
        from dnnism_drake.control.sources import piecewise_constant_values

        piecewise_constant_values(self.reference_times, self.reference_values)
        for v in self.reference_values:
            as_vector(where, "reference_values[i]", v, size=2)
        check_positive(where, "duration", self.duration)
        if not isinstance(self.controller.nominal, ExternalNominalConfig):
            raise ConfigError(f"{where}.controller.nominal must be !ExternalNominalConfig {{}} (u_n comes from the MPC)")
        self.mpc.validate(f"{where}.mpc")
        if abs(self.mpc.selector_period - self.controller.period) > 1e-12:
            raise ConfigError(f"{where}.mpc.selector_period={self.mpc.selector_period!r} must equal "
                              f"controller.period={self.controller.period!r}")
        check_positive(where, "max_step", self.max_step)
        if self.max_step > self.controller.period * (1 + 1e-12):
            raise ConfigError(f"{where}.max_step={self.max_step!r} must be <= controller.period")
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")


def build(config: DuffingMpcIsmConfig):
    """The Diagram; returns (diagram, plant, controller, mpc, loggers)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, Sine

    from dnnism_drake.control.dnn_ism import DnnIsmController, connect_external_nominal
    from dnnism_drake.control.mpc import DnnMpc
    from dnnism_drake.control.sources import piecewise_constant_source
    from dnnism_drake.plants.duffing import DuffingPlant

    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DuffingPlant(config.plant))
    h = b.AddNamedSystem("h", Sine(np.array([config.h_amplitude]), np.array([config.h_frequency]), np.zeros(1)))
    ref = b.AddNamedSystem("x_ref", piecewise_constant_source(config.reference_times, config.reference_values))
    ctrl = b.AddNamedSystem("controller", DnnIsmController(config.controller, name="controller"))
    mpc = b.AddNamedSystem("mpc", DnnMpc(config.mpc, config.aux, name="mpc"))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    b.Connect(ctrl.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(plant.GetOutputPort("x"), ctrl.GetInputPort("x"))
    b.Connect(ref.get_output_port(), ctrl.GetInputPort("x_ref"))
    connect_external_nominal(b, mpc, ctrl, state_port=plant.GetOutputPort("x"), x_ref_port=ref.get_output_port(),
                             from_controller=[("sigma", "sigma")])
    Ts = config.controller.period
    loggers = {"x": LogVectorOutput(plant.GetOutputPort("x"), b, Ts),
               "u": LogVectorOutput(ctrl.GetOutputPort("u"), b, Ts),
               "sigma": LogVectorOutput(ctrl.GetOutputPort("sigma"), b, Ts)}
    for p in ("u_n", "delta", "solver_status", "solve_time", "failures"):
        loggers[p] = LogVectorOutput(mpc.GetOutputPort(p), b, Ts)
    return b.Build(), plant, ctrl, mpc, loggers


def simulate(config: DuffingMpcIsmConfig, *, progress: bool = False) -> dict:
    """Runs the loop; returns the sampled signals (a publish at t_k of a controller/MPC output
    reads the sample of t_{k-1}: those series are shifted by one sample to align with x(t_k))."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    diagram, plant, ctrl, mpc, loggers = build(config)
    sim = Simulator(diagram)
    integ = ResetIntegratorFromFlags(sim, config.integrator, config.max_step)
    integ.set_fixed_step_mode(True)
    t0 = time.perf_counter()
    sim.Initialize()
    advance_with_progress(sim, config.duration, progress=progress, desc="duffing-mpc-ism")
    wall = time.perf_counter() - t0
    ctx = sim.get_context()
    logs = {k: lg.FindLog(ctx) for k, lg in loggers.items()}
    tx, x = logs["x"].sample_times(), logs["x"].data().T
    n = max(0, tx.size - 1)
    out = {"t": tx[:n].copy(), "x": x[:n].copy(), "wall_time_s": wall,
           "x_ref": np.array([_ref(config, tk) for tk in tx[:n]]).reshape(-1, 2)}
    for k in ("u", "sigma", "u_n", "delta", "solver_status", "solve_time", "failures"):
        out[k] = logs[k].data().T[1:n + 1].copy()
    return out


def _ref(config, t):
    from dnnism_drake.control.sources import piecewise_constant_value

    return piecewise_constant_value(config.reference_times, config.reference_values, t)


def _merge(wins, gap: float):
    out = []
    for a, b in wins:
        if out and a - out[-1][1] < gap:
            out[-1][1] = b
        else:
            out.append([a, b])
    return [[round(a, 4), round(b, 4)] for a, b in out]


def _window(t, a, b):
    m = (t >= a) & (t < b)
    return m if np.any(m) else None


def run_metrics(config: DuffingMpcIsmConfig, r: dict) -> dict:
    t, x, u = r["t"], r["x"], r["u"][:, 0]
    delta = r["delta"][:, 0]
    zero = np.flatnonzero(delta < 0.5)
    if zero.size == 0:
        t_mpc = float(t[0]) if t.size else None
    else:
        t_mpc = float(t[zero[-1] + 1]) if zero[-1] + 1 < t.size else None
    # one solve per MPC instant: the solve_time / status changes at those samples
    ratio = int(round(config.mpc.period / config.mpc.selector_period))
    st = r["solve_time"][::ratio, 0] * 1e3
    # the three set-point intervals of config.reference_times (0 / 10 / 20 s in §6.2.3; the keys
    # keep the names of issue 8)
    rt = list(config.reference_times) + [math.inf] * 3
    w = {k: _window(t, rt[i], rt[i + 1]) for i, k in enumerate(("0_10", "10_20", "20_30"))}
    after = (t >= t_mpc) if t_mpc is not None else None
    x_lo, x_hi = np.array(config.mpc.x_lo), np.array(config.mpc.x_hi)
    viol = np.maximum(np.maximum(x - x_hi, x_lo - x), 0.0).max(axis=1) if t.size else np.zeros(0)
    return {
        "t_mpc": t_mpc,
        "max_abs_u": float(np.max(np.abs(u))) if t.size else None,
        "x1_end_0_10": float(x[w["0_10"], 0][-1]) if w["0_10"] is not None else None,
        "max_x1_10_20": float(np.max(x[w["10_20"], 0])) if w["10_20"] is not None else None,
        "x1_end_20_30": float(x[w["20_30"], 0][-1]) if w["20_30"] is not None else None,
        "mpc_solve_ms_median": float(np.median(st)) if st.size else None,
        "mpc_solve_ms_p99": float(np.percentile(st, 99)) if st.size else None,
        "mpc_failures": int(r["failures"][-1, 0]) if t.size else 0,
        "fraction_delta_1": float(np.mean(delta > 0.5)) if t.size else None,
        "max_abs_u_after_t_mpc": float(np.max(np.abs(u[after]))) if after is not None and after.any() else None,
        "max_state_violation_after_t_mpc": float(np.max(viol[after])) if after is not None and after.any() else None,
        "max_abs_sigma": float(np.max(np.abs(r["sigma"]))) if t.size else None,
        # the intervals with delta = 0 (||sigma|| > varsigma), merged across gaps < 0.05 s
        "delta_zero_windows": _merge(windows(t, delta < 0.5), 0.05),
        "steps": int(t.size),
        "wall_time_s": r["wall_time_s"],
    }


def plot_run(config: DuffingMpcIsmConfig, r: dict, results) -> None:
    """Figures mirroring Fig. 6.5 (states with X, input with U, sigma) and Fig. 6.6 (delta)."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    t, x, xr = r["t"][::k], r["x"][::k], r["x_ref"][::k]
    lo, hi = config.mpc.x_lo, config.mpc.x_hi
    ones = np.ones_like(t)
    panels = [
        {"name": "x_1", "series": [{"y": x[:, 0], "label": "x_1"}, {"y": xr[:, 0], "label": "x_1*", "ls": "--"},
                                   {"y": hi[0] * ones, "label": "X", "ls": ":"}, {"y": lo[0] * ones, "ls": ":"}]},
        {"name": "x_2", "series": [{"y": x[:, 1], "label": "x_2"}, {"y": hi[1] * ones, "label": "X", "ls": ":"},
                                   {"y": lo[1] * ones, "ls": ":"}]},
        {"name": "u", "series": [{"y": r["u"][::k, 0], "label": "u", "alpha": 0.5},
                                 {"y": r["u_n"][::k, 0], "label": "u_n"},
                                 {"y": config.mpc.u_hi[0] * ones, "label": "U", "ls": ":"},
                                 {"y": config.mpc.u_lo[0] * ones, "ls": ":"}]},
        {"name": "σ", "series": [{"y": r["sigma"][::k, 0], "label": "σ"}]},
    ]
    results.save_figure(P.time_series_grid(t, panels, title="DNN-MPC/ISM on the Duffing oscillator (cf. Fig. 6.5)"),
                        "fig6_5")
    fig = P.time_series_grid(r["t"], [{"name": "δ", "series": [{"y": r["delta"][:, 0], "label": "δ (1 = MPC)"}],
                                       "ylim": (-0.1, 1.1)}], title="Selector δ (cf. Fig. 6.6)")
    results.save_figure(fig, "fig6_6")


def run(config: DuffingMpcIsmConfig, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz and the plots; returns the metrics."""
    r = simulate(config, progress=progress)
    k = int(config.save_every)
    results.save_timeseries("timeseries", **{key: v[::k] for key, v in r.items() if isinstance(v, np.ndarray)})
    plot_run(config, r, results)
    return run_metrics(config, r)


def summarize(m: dict) -> list:
    """The headline figures (R4, R5 of spec-ch6 §7; the MPC solve time of issue 8)."""
    t_mpc = m.get("t_mpc")
    return [
        summary_row("t_MPC (delta = 1 from then on) [s]", t_mpc, "≈ 0.04 s (R4); ≪ 30 s",
                    None if t_mpc is None else t_mpc < 0.1 * m.get("steps", 0) * 1e-4),  # ≪: under a tenth of the run
        summary_row("fraction of samples with delta = 1", m.get("fraction_delta_1"), "1 after t_MPC"),
        summary_row("max |u|", m.get("max_abs_u"), at_most=10.0),
        summary_row("x1 at 10 s", m.get("x1_end_0_10"), "≈ 0.5 (R5)"),
        summary_row("max x1 on [10, 20) s", m.get("max_x1_10_20"), at_most=1.8),
        summary_row("x1 at 30 s", m.get("x1_end_20_30"), "≈ 0.35 (R5)"),
        summary_row("MPC solve median [ms]", m.get("mpc_solve_ms_median"), at_most=1.0),
        summary_row("MPC failures", m.get("mpc_failures"), at_most=0),
    ]


EXPERIMENT = Experiment(
    name="duffing-mpc-ism",
    summary="§6.2.3 / Figs. 6.5-6.6: DNN-based MPC with ISM on the Duffing oscillator, X and U boxes, 30 s at 1e-4 s (R4 does not reproduce: see the module notes)",
    config_type=DuffingMpcIsmConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
