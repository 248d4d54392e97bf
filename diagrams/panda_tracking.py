"""``panda-tracking``: one Panda tracking run under an unknown payload (the cell of ``panda-robustness``).

The §5.5.2 task (q*(t) of :class:`~dnnism_drake.plants.panda.references.PandaSimReferenceConfig`,
the matched disturbance h(t) scaled by ``disturbance.scale``) on the Panda station carrying a
payload at the flange that no controller knows, under one of three controllers
(``controller_kind``):

* ``dnn_ism``: the §5.5.2 DNN-ISM (:func:`~dnnism_drake.control.dnn_ism_math.panda_sim_config`),
  no model; its networks start from the random weights of ``controller.seed``;
* ``ism_nominal``: the model-based ISM (the same controller with ``model="oracle"``, S0 of
  ``panda-model-mismatch``) fed the NOMINAL model (``panda``, without the payload): the
  integral sliding mode without the learning;
* ``computed_torque``: Drake's C++ ``InverseDynamicsController`` on the nominal model,
  sampled at the controller period, with the DNN-ISM's nominal error dynamics (Kp = Kd = 5 of
  (5.73)).

metrics.json: ``rms_q_err`` and ``max_q_err`` (||q − q*|| [rad] over [``window_start``, end]),
``max_norm_sigma`` (max ||σ|| over the same window; ISM kinds only), ``max_abs_tau`` [N m],
``mean_rho`` (ISM kinds), ``diverged``, ``failure``, ``t_end``, ``wall_time_s``.
"""

import dataclasses

import numpy as np

from dnnism_drake.analysis.metrics import window_max_norm, window_mean, window_rms_norm
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, panda_sim_config
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.loops import (
    SimulationConfig, build_panda_dnn_ism, build_panda_idc, diverged, save_loop_replay, simulate_loop
)
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig

#: The controllers of :class:`PandaTrackingConfig` ``controller_kind``.
CONTROLLER_KINDS = ("dnn_ism", "ism_nominal", "computed_torque")


@dataclasses.dataclass
class PandaTrackingConfig:
    """Configuration of ``panda-tracking``.

    Attributes:
        duration: simulated time [s] (15, as §5.5.2).
        controller_kind: ``dnn_ism``, ``ism_nominal`` (the model-based ISM fed the nominal
            model) or ``computed_torque`` (Drake's IDC on the nominal model).
        payload_mass: the unknown payload at the flange [kg] (0: none); the simulated plant
            carries it, no controller's model does.
        payload_com: its CoM in the flange frame [m] (the flange origin).
        panda: the nominal Panda (the models of ``ism_nominal`` and ``computed_torque``, and
            the simulated plant without the payload): the ``panda-dnn-ism`` station, effort
            limits OFF so that no clamp hides a controller's torque demand.
        controller: the DNN-ISM (:func:`panda_sim_config`, §5.5.2); ``ism_nominal`` runs it with
            ``model="oracle"``; ``computed_torque`` samples at its ``period``.
        reference, disturbance: q*(t) and h(t) of §5.5.2 (``disturbance.scale`` multiplies h).
        kp, kd: the computed-torque gains (5, 5: the DNN-ISM nominal loop's Kp = Kd = 5 of (5.73),
            so that the comparison is model knowledge and disturbance rejection only).
        window_start: start of the window of the error and σ figures [s] (5: A3's tracking
            window starts at 5 s, after the learning transient).
        simulation: integrator and logging (fixed-step semi-implicit Euler at Ts).
        replay: write ``replay.html`` (off by default: this is a sweep's cell).
    """

    duration: float = 15.0
    controller_kind: str = "dnn_ism"
    payload_mass: float = 0.0
    payload_com: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    panda: PandaConfig = dataclasses.field(default_factory=PandaConfig.simulation)
    controller: DnnIsmConfig = dataclasses.field(default_factory=panda_sim_config)
    reference: PandaSimReferenceConfig = dataclasses.field(default_factory=PandaSimReferenceConfig)
    disturbance: PandaDisturbanceConfig = dataclasses.field(default_factory=PandaDisturbanceConfig)
    kp: float = 5.0
    kd: float = 5.0
    window_start: float = 5.0
    simulation: SimulationConfig = dataclasses.field(default_factory=SimulationConfig)
    replay: bool = False

    def validate(self) -> None:
        w = "PandaTrackingConfig"
        if self.controller_kind not in CONTROLLER_KINDS:
            raise ConfigError(f"{w}.controller_kind={self.controller_kind!r}; allowed: {', '.join(CONTROLLER_KINDS)}")
        if not (self.payload_mass >= 0):
            raise ConfigError(f"{w}.payload_mass={self.payload_mass!r} must be >= 0 kg")
        if len(self.payload_com) != 3:
            raise ConfigError(f"{w}.payload_com={self.payload_com!r} must have 3 entries [m]")
        for name in ("kp", "kd"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{w}.{name}={getattr(self, name)!r} must be > 0")
        if not (self.window_start >= 0):
            raise ConfigError(f"{w}.window_start={self.window_start!r} must be >= 0 s")
        if self.panda.nq != 7 or self.controller.num_inputs != 7:
            raise ConfigError(f"{w}: the experiment needs the full 7-joint Panda")

    def simulated_plant(self) -> PandaConfig:
        """The nominal Panda with the unknown payload."""
        return dataclasses.replace(self.panda, payload_mass=float(self.payload_mass),
                                   payload_com=[float(c) for c in self.payload_com])


def build_loop(config: PandaTrackingConfig, *, replay_period=None):
    """The closed loop of ``config.controller_kind`` on the plant with the payload."""
    traj, dist = config.reference.trajectory(), config.disturbance.trajectory()
    sim, plant = config.simulation, config.simulated_plant()
    common = dict(disturbance=dist, injection=config.disturbance.injection, log_period=sim.log_period,
                  replay_period=replay_period)
    if config.controller_kind == "computed_torque":
        return build_panda_idc(config.panda, plant, traj, kp=config.kp, kd=config.kd,
                               period=float(config.controller.period), **common)
    if config.controller_kind == "ism_nominal":
        ctrl = dataclasses.replace(config.controller, model="oracle")
        return build_panda_dnn_ism(ctrl, plant, traj, oracle_model=config.panda, **common)
    return build_panda_dnn_ism(config.controller, plant, traj, **common)


def run(config: PandaTrackingConfig, results, progress: bool = True) -> dict:
    T, start = config.duration, config.window_start
    sim = config.simulation
    loop = build_loop(config, replay_period=sim.replay_period if config.replay else None)
    rr = simulate_loop(loop, T, sim, progress=progress, desc=f"panda-tracking {config.controller_kind}")
    if config.replay:
        save_loop_replay(loop, results.path("replay.html"))
    e = rr.x[:, :7] - rr.q_ref
    inside = start < T
    ism = config.controller_kind != "computed_torque"
    metrics = {
        "rms_q_err": window_rms_norm(rr.t, e, start, duration=T) if inside else None,
        "max_q_err": window_max_norm(rr.t, e, start, duration=T) if inside else None,
        "rms_q_err_full": window_rms_norm(rr.t, e, 0.0, duration=T),
        "max_norm_sigma": (window_max_norm(rr.tc, rr.sig["sigma"], start, duration=T)
                           if ism and inside else None),
        "mean_rho": (window_mean(rr.tc, rr.sig["rho"][:, 0], start, duration=T)
                     if ism and inside and "rho" in rr.sig else None),
        "max_abs_tau": float(np.max(np.abs(rr.sig["u"]))) if rr.sig["u"].size else None,
        "diverged": diverged(rr, T, sim),
        "failure": rr.failure,
        "t_end": rr.t_end,
        "wall_time_s": rr.wall_time_s,
    }
    step = max(1, int(round(sim.log_period / float(config.controller.period))))
    series = {"t": rr.t[::step], "q_err_norm": rr.q_err_norm[::step], "u": rr.sig["u"][::step]}
    if ism:
        series["sigma_norm"] = np.linalg.norm(rr.sig["sigma"], axis=1)[::step]
    results.save_timeseries("timeseries", **series)
    try:
        _plot(results, series, config)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    return metrics


def _plot(results, series, config):
    from dnnism_drake.analysis.plots import figure_grid, finish, label_axes, shade_window

    rows = 2 if "sigma_norm" in series else 1
    title = (f"{config.controller_kind}: payload {config.payload_mass:g} kg, disturbance x"
             f"{config.disturbance.scale:g}")
    fig, ax = figure_grid(rows, 1, row_height=2.2, title=title)
    ax = np.atleast_1d(ax)
    ax[0].semilogy(series["t"], np.maximum(series["q_err_norm"], 1e-9))
    label_axes(ax[0], "||q − q*||", "rad", xlabel=rows == 1)
    if rows == 2:
        ax[1].semilogy(series["t"], np.maximum(series["sigma_norm"], 1e-12))
        label_axes(ax[1], "||σ||", "", xlabel=True)
    for a in ax:
        shade_window(a, config.window_start, config.duration)
    results.save_figure(finish(fig, ax), "tracking")


def summarize(m: dict) -> list[dict]:
    return [
        summary_row("diverged (NaN, or ||q − q*|| > π)", None, "no", passed=not m["diverged"]),
        summary_row("RMS ||q − q*|| in the window [rad]", m.get("rms_q_err")),
        summary_row("max ||q − q*|| in the window [rad]", m.get("max_q_err"), at_most=1e-2),
        summary_row("max ||σ|| in the window", m.get("max_norm_sigma")),
    ]


EXPERIMENT = Experiment(
    name="panda-tracking",
    summary=("one Panda tracking run (the §5.5.2 q*(t), h(t)) under an unknown payload: DNN-ISM, model-based "
             "ISM (S0) fed the nominal model, or computed torque; the cell of panda-robustness"),
    config_type=PandaTrackingConfig,
    run=run,
    summarize=summarize,
    seed_field="controller.seed",
)
