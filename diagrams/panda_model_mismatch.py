"""``panda-model-mismatch``: model-based computed torque vs model-free DNN-ISM (beyond the thesis).

The question the dissertation motivates but does not test: what does DNN-ISM buy over a
model-based controller when the model is wrong? Four closed loops track q*(t) of §5.5.2
under h(t) of §5.5.2 (acceleration level, as in ``panda-dnn-ism``):

* (a) ``idc_exact``: Drake's C++ ``InverseDynamicsController`` (computed torque,
  τ = M̂(q)(q̈* + Kp e + Kd ė) + Ĉ(q, q̇) q̇) whose internal plant IS the simulated one;
* (b) ``idc_mismatch``: the same controller, still with the nominal internal model, on a
  plant that carries a 2 kg payload at the flange and link masses 30 % off (every link mass
  x 1.3) — the controller does not know either;
* (s0) ``s0_mismatch``: the model-based ISM (the oracle structure S0: the same
  ``DnnIsmController`` with ``model="oracle"``, the same sliding variable, switching law, gain
  ρ = ρ1 + ρ2 ||u_n||, its (5.60) adaptation and the supervisor) fed the WRONG model: its f2,
  B come from an :class:`~dnnism_drake.plants.panda.dynamics.OracleDynamics` on the nominal
  plant (``build_panda_dnn_ism(..., oracle_model=nominal)``), on the mismatched plant. It
  has the DNN-ISM's disturbance rejection and lacks only the learning;
* (c) ``dnn_ism_mismatch``: the §5.5.2 DNN-ISM controller on the mismatched plant; it uses no
  model at all (its networks start from random weights at t0).

(a) vs (b) is what the wrong model costs a computed-torque controller; (b) vs (s0) is what
the integral sliding mode buys with the same wrong model (disturbance and mismatch
rejection); (s0) vs (c) is what the learning buys over a fixed wrong model. The IDC has no
disturbance rejection at all, so (a) and (b) are far behind both ISMs whatever the model.

Both controllers sample at Ts = 1e-4 s (the IDC through a ``ZeroOrderHold``) and use the
same nominal error dynamics ë + Kd ė + Kp e = 0 with Kp = Kd = 5 (the DNN-ISM's (5.73)), so
the difference is model knowledge and disturbance rejection only. The IDC has no integral
action by default (Ki = 0); a stiffer IDC (Kp = 100, Kd = 20) is reported beside.

metrics.json: ``rms_q_err_idc_exact``, ``rms_q_err_idc_mismatch``,
``rms_q_err_s0_mismatch``, ``rms_q_err_dnn_ism_mismatch`` = RMS of ||q − q*|| [rad] over
[``rms_window_start``, end] (the DNN-ISM's learning transient and the nominal poles' decay
from the start at rest are excluded, as A3 does from 5 s), the same over the whole run
(``*_full``), the maxima, the stiff-IDC figures and the ratios
(``ratio_idc_mismatch_over_exact``, ``ratio_s0_mismatch_over_idc_mismatch``,
``ratio_dnn_ism_mismatch_over_s0_mismatch``, ``ratio_dnn_ism_mismatch_over_idc_mismatch``).
For the two ISMs, the error of the model each one uses against the truth of the simulated
plant over the same window (:mod:`dnnism_drake.analysis.learning`): ``rms_model_err_*``
(RMS ||r*||, r* = B̂(u_n − u*)), ``rel_err_f_*`` and ``rel_err_B_*``.

Replays (self-contained Meshcat HTML, open offline in a browser; 25 frames/s,
``simulation.replay_period``): ``replay.html`` of the main run (c), and
``replay_idc_exact.html``, ``replay_idc_mismatch.html`` of (a) and (b) for the side-by-side
look (the IDC loops are all C++; a recording costs < 0.1 s and ~3 MB for 15 s). The stiff-IDC
variants are not recorded. ``--set replay=false`` skips all three.
"""

import dataclasses
import time

import numpy as np

from dnnism_drake.analysis.metrics import window_max_norm, window_rms_norm
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.loops import (
    LoopRun, SimulationConfig, build_panda_dnn_ism, build_panda_idc, diverged, save_loop_replay,
    simulate_loop
)
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig
from dnnism_drake.plants.panda.truth import learning_series_of_run


#: The recorded runs and their replay files (``replay.html`` is the main run).
REPLAY_FILES = {"dnn_ism_mismatch": "replay.html", "idc_exact": "replay_idc_exact.html",
                "idc_mismatch": "replay_idc_mismatch.html"}


@dataclasses.dataclass
class PandaModelMismatchConfig:
    """Configuration of ``panda-model-mismatch``.

    Attributes:
        duration: simulated time [s] (15, as §5.5.2).
        nominal: the model the IDC believes, and the plant of run (a): the default station
            (reflected inertia on, gravity off/compensated), effort limits OFF as in
            ``panda-dnn-ism`` (so that no clamp hides a controller's torque demand).
        payload_mass: the unknown payload of the mismatched plant [kg] (2).
        payload_com: its CoM in the flange frame [m] (the flange origin: "at the flange").
        mass_scale: the factor on every link mass of the mismatched plant (1.3 = 30 % off;
            CoM and barycentric inertia unchanged).
        controller: the DNN-ISM of run (c) (:func:`panda_sim_config`, §5.5.2); run (s0) is
            the same config with ``model="oracle"`` (fed the nominal model).
        reference, disturbance: as in ``panda-dnn-ism``.
        kp, kd, ki: IDC gains (5, 5, 0: the DNN-ISM nominal loop's Kp = Kd = 5 of (5.73),
            no integral action, as the nominal law has none).
        stiff_variant: also run the IDC with the stiff gains on both plants.
        stiff_kp, stiff_kd: the stiff IDC's gains (100, 20: a typical computed-torque
            tuning, landscape §3.0).
        rms_window_start: start of the RMS window [s] (5: A3's tracking window).
        simulation: integrator and logging (fixed-step semi-implicit Euler at Ts).
        replay: write ``replay.html`` (the main run, DNN-ISM on the wrong plant) and
            ``replay_idc_exact.html`` / ``replay_idc_mismatch.html``; ``--set replay=false``
            to skip (frame period ``simulation.replay_period``).
    """

    duration: float = 15.0
    nominal: PandaConfig = dataclasses.field(default_factory=PandaConfig.simulation)
    payload_mass: float = 2.0
    payload_com: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    mass_scale: float = 1.3
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_sim_config)
    reference: PandaSimReferenceConfig = dataclasses.field(default_factory=PandaSimReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    kp: float = 5.0
    kd: float = 5.0
    ki: float = 0.0
    stiff_variant: bool = True
    stiff_kp: float = 100.0
    stiff_kd: float = 20.0
    rms_window_start: float = 5.0
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    replay: bool = True

    def validate(self) -> None:
        w = "PandaModelMismatchConfig"
        if not (self.payload_mass >= 0):
            raise ConfigError(f"{w}.payload_mass={self.payload_mass!r} must be >= 0 kg")
        if not (self.mass_scale > 0):
            raise ConfigError(f"{w}.mass_scale={self.mass_scale!r} must be > 0")
        for name in ("kp", "kd", "stiff_kp", "stiff_kd"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{w}.{name}={getattr(self, name)!r} must be > 0")
        if self.ki < 0:
            raise ConfigError(f"{w}.ki={self.ki!r} must be >= 0")
        if not (0 <= self.rms_window_start):
            raise ConfigError(f"{w}.rms_window_start={self.rms_window_start!r} must be >= 0 s")
        if self.nominal.nq != 7 or self.controller.num_inputs != 7:
            raise ConfigError(f"{w}: the experiment needs the full 7-joint Panda")

    def mismatched(self) -> PandaConfig:
        """The simulated plant of runs (b), (s0) and (c)."""
        return dataclasses.replace(self.nominal, payload_mass=float(self.payload_mass),
                                   payload_com=list(self.payload_com),
                                   mass_scale=[float(s) * self.mass_scale for s in self.nominal.mass_scale])


def _errs(run: LoopRun, start: float, duration: float) -> dict:
    e = run.x[:, :7] - run.q_ref
    return {
        "rms": window_rms_norm(run.t, e, start, duration=duration) if start < duration else None,
        "rms_full": window_rms_norm(run.t, e, 0.0, duration=duration),
        "max": window_max_norm(run.t, e, start, duration=duration) if start < duration else None,
        "max_abs_tau": float(np.max(np.abs(run.sig["u"]))) if run.sig["u"].size else None,
        "failure": run.failure,
        "wall_time_s": run.wall_time_s,
    }


#: The four runs of the comparison, in the order of the plot and the README.
MAIN_RUNS = ("idc_exact", "idc_mismatch", "s0_mismatch", "dnn_ism_mismatch")


def s0_controller(cfg: DnnIsmConfig) -> DnnIsmConfig:
    """The model-based ISM S0: the same controller with the true-model inputs instead of the
    networks (``model="oracle"``); everything else (σ, switching law, gains, supervisor) is
    unchanged."""
    return dataclasses.replace(cfg, model="oracle")


def _ratio(num, den):
    return None if (num is None or not den) else float(num) / float(den)


def _model_errors(series, start: float, t_end: float, duration: float) -> dict:
    """RMS ||r*||, rel_err_f, rel_err_B over [start, duration] (None if not covered)."""
    keys = ("rms_model_err", "rel_err_f", "rel_err_B")
    if series is None or not (start < duration and t_end + 1e-9 >= duration):
        return dict.fromkeys(keys)
    e = series.errors(start, duration)
    return {k: (float(v) if np.isfinite(v) else None)
            for k, v in zip(keys, (e.rms_model_err, e.rel_err_f, e.rel_err_B))}


def run(config: PandaModelMismatchConfig, results, progress: bool = True) -> dict:
    t_start = time.perf_counter()
    traj = config.reference.trajectory()
    dist = config.disturbance.trajectory()
    sim, T, Ts = config.simulation, config.duration, float(config.controller.period)
    nominal, wrong = config.nominal, config.mismatched()
    plan = [("idc_exact", "idc", nominal, config.kp, config.kd),
            ("idc_mismatch", "idc", wrong, config.kp, config.kd),
            ("s0_mismatch", "s0", wrong, None, None),
            ("dnn_ism_mismatch", "dnn", wrong, None, None)]
    if config.stiff_variant:
        plan += [("idc_exact_stiff", "idc", nominal, config.stiff_kp, config.stiff_kd),
                 ("idc_mismatch_stiff", "idc", wrong, config.stiff_kp, config.stiff_kd)]
    runs, per = {}, {}
    for name, kind, plant_cfg, kp, kd in plan:
        replay_file = REPLAY_FILES.get(name) if config.replay else None
        rp = sim.replay_period if replay_file else None
        if kind == "idc":
            loop = build_panda_idc(nominal, plant_cfg, traj, kp=kp, kd=kd, ki=config.ki, period=Ts,
                                   disturbance=dist, injection=config.disturbance.injection,
                                   log_period=sim.log_period, replay_period=rp)
        else:   # the DNN-ISM, or S0 = the same controller fed the nominal (wrong) model
            ctrl = config.controller if kind == "dnn" else s0_controller(config.controller)
            loop = build_panda_dnn_ism(ctrl, plant_cfg, traj, disturbance=dist,
                                       injection=config.disturbance.injection, log_period=sim.log_period,
                                       replay_period=rp, oracle_model=nominal if kind == "s0" else None)
        rr = simulate_loop(loop, T, sim, progress=progress, desc=f"model-mismatch {name}")
        if replay_file:
            save_loop_replay(loop, results.path(replay_file))
        runs[name] = rr
        per[name] = _errs(rr, config.rms_window_start, T)
        per[name]["diverged"] = diverged(rr, T, sim)
        if kind != "idc":   # the model each ISM uses against the truth of the simulated plant
            try:
                series = learning_series_of_run(loop, rr)
            except (RuntimeError, ValueError) as err:   # e.g. non-finite states of a diverged run
                series, per[name]["learning_failure"] = None, f"{type(err).__name__}: {err}"
            per[name].update(_model_errors(series, config.rms_window_start, rr.t_end, T))
        q_ref, _, _ = traj.evaluate(rr.t_x_log)
        results.save_timeseries(name, t_x=rr.t_x_log, x=rr.x_log, q_ref=q_ref, t=rr.tc[::10],
                                u=rr.sig["u"][::10])
    metrics = {}
    for name in MAIN_RUNS:
        metrics[f"rms_q_err_{name}"] = per[name]["rms"]
    for name in ("s0_mismatch", "dnn_ism_mismatch"):
        for k in ("rms_model_err", "rel_err_f", "rel_err_B"):
            metrics[f"{k}_{name}"] = per[name][k]
    for name, p in per.items():
        metrics[f"rms_q_err_{name}_full"] = p["rms_full"]
        metrics[f"max_q_err_{name}"] = p["max"]
        metrics[f"max_abs_tau_{name}"] = p["max_abs_tau"]
        metrics[f"diverged_{name}"] = p["diverged"]
        if p["failure"]:
            metrics[f"failure_{name}"] = p["failure"]
    if config.stiff_variant:
        for name in ("idc_exact_stiff", "idc_mismatch_stiff"):
            metrics[f"rms_q_err_{name}"] = per[name]["rms"]
    a, b, s0, c = (metrics[f"rms_q_err_{k}"] for k in MAIN_RUNS)
    metrics["ratio_idc_mismatch_over_exact"] = _ratio(b, a)
    metrics["ratio_s0_mismatch_over_idc_mismatch"] = _ratio(s0, b)
    metrics["ratio_dnn_ism_mismatch_over_s0_mismatch"] = _ratio(c, s0)
    metrics["ratio_dnn_ism_mismatch_over_idc_mismatch"] = _ratio(c, b)
    metrics["wall_time_s_per_run"] = {k: p["wall_time_s"] for k, p in per.items()}
    try:
        _plot(results, runs, config)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    metrics["wall_time_total_s"] = time.perf_counter() - t_start
    return metrics


def _plot(results, runs, config):
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, shade_window

    labels = {"idc_exact": "IDC, exact model", "idc_mismatch": "IDC, wrong model",
              "s0_mismatch": "ISM S0, wrong model",
              "dnn_ism_mismatch": "DNN-ISM, no model",
              "idc_exact_stiff": "IDC stiff, exact", "idc_mismatch_stiff": "IDC stiff, wrong model"}
    title = f"Model mismatch: {config.payload_mass:g} kg payload, link masses x{config.mass_scale:g}"
    fig, ax = figure_grid(2, 1, sharex=False, row_height=2.4, title=title)
    for k, rr in runs.items():
        e = np.maximum(rr.q_err_norm, 1e-9)
        ls = ":" if k.endswith("stiff") else "-"
        ax[0].semilogy(rr.t[::10], e[::10], ls=ls, label=labels[k])
    shade_window(ax[0], config.rms_window_start, config.duration)
    label_axes(ax[0], "||q − q*||", "rad", xlabel=True)
    names = list(runs)
    vals = []
    for k in names:
        e = runs[k].x[:, :7] - runs[k].q_ref
        v = window_rms_norm(runs[k].t, e, config.rms_window_start, duration=config.duration)
        vals.append(np.nan if v is None else v)
    ax[1].bar(range(len(names)), vals, color=[f"C{i}" for i in range(len(names))])
    ax[1].set_yscale("log")
    ax[1].set_xticks(range(len(names)), [labels[k].replace(", ", "\n") for k in names], fontsize=7)
    label_axes(ax[1], f"RMS ||q − q*|| on [{config.rms_window_start:g}, {config.duration:g}] s", "rad")
    ax[1].grid(True, axis="y", alpha=0.3)
    results.save_figure(finish(fig, ax[:1]), "model_mismatch")


EXPERIMENT = Experiment(
    name="panda-model-mismatch",
    summary=("beyond the thesis: Drake IDC with exact / wrong model, model-based ISM (S0) with the wrong "
             "model, DNN-ISM, on a mismatched Panda"),
    config_type=PandaModelMismatchConfig,
    run=run,
    seed_field="controller.seed",
)
