"""``panda-handover``: the ergonomic human-to-robot handover of Chapter 9 (§9.3, Figs. 9.3-9.4;
spec-ch9 §3.2, §4.3).

The Panda takes four objects (0.02-1.5 kg, spec §3.2 [ASSUMPTION: the dissertation lists
none]) from the operator's hand at p_h* = [0.47, 0.18, 0.47] m, following the hand's
orientation measured by a (simulated) IMU, places each at q_place and comes back; 90 s at
1 ms. Controller: the adaptive DNN-ISM of Theorem 9.1
(:func:`~dnnism_drake.control.dnn_ism_math.panda_handover_config`: one 2 x 16 tanh network
learning tau_h - v, M(q) known, Kp = Kd = 5 I, C1 = C2 = I, Gamma = I, the leaky gain (9.22)
with mu = 0.85, eps_sigma = 0.3 from rho_hat(t0) = 0). Reference: the INTEGRATED reading of
(9.13) (CLIK, kappa_int = 0.3, spec §2.7 [ASSUMPTION]): the literal one needs ~55 s for the
first reach (``panda-handover-literal``). The loop is
:func:`dnnism_drake.loops.handover.simulate_handover` (public blocks only).

Metrics (issue 11): ``handovers_completed``, ``grasp_times``, ``release_times``,
``max_time_to_reach_after_available``, ``final_pos_err_m``, ``final_or_err_rad``,
``fraction_sigma_below_eps_outside_events``, ``max_sigma_return_time_s``, ``rho_hat_t0``,
``max_rho_hat``, ``max_abs_tau``, ``max_weight_norm_ratio``, ``joint_limit_violations``
(definitions in :func:`~dnnism_drake.loops.handover.handover_metrics`), plus ``targets``
(A1-A7 of spec §4.3). With ``variants`` the same scenario runs again with every object
50 % heavier (``heavy``) and with IMU noise and heading drift (``noisy``); their
``handovers_completed`` and sigma fraction are reported with the prefix ``<variant>_``.

Files: ``fig9_4.png`` (pose error with yellow spans while an object is held, ||sigma|` with
eps_sigma dashed, rho_hat), ``imu.png`` (the hand orientation and the phases),
``timeseries.npz``, ``replay.html`` (robot, operator, objects).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import json
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.loops.handover import HandoverLoopConfig

__all__ = ["EXPERIMENT", "PandaHandoverConfig", "VARIANTS", "check_targets", "run", "summarize", "variant_config"]

#: The robustness variants (issue 11, "Beyond"): objects 50 % heavier; IMU noise and drift on.
VARIANTS = ("heavy", "noisy")


@dataclasses.dataclass
class PandaHandoverConfig(HandoverLoopConfig):
    """Config of ``panda-handover``: the loop fields of
    :class:`~dnnism_drake.loops.handover.HandoverLoopConfig` (90 s, the §3.2 scenario, replay
    on) plus:

    Attributes:
        variants: robustness runs after the main one: ``heavy`` (every mass x1.5) and/or
            ``noisy`` (IMU noise 0.5/0.5/1 deg and a 0.05 deg/s heading drift); default none.
        save_every: keep every n-th full-rate sample in ``timeseries.npz``.
    """

    replay: bool = True
    variants: list[str] = dataclasses.field(default_factory=list)
    save_every: int = 10

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        super().validate(where)
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad:
            raise ConfigError(f"{where}.variants={self.variants!r}: {bad} unknown; allowed: {list(VARIANTS)}")
        if isinstance(self.save_every, bool) or int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")


def variant_config(config: HandoverLoopConfig, variant: str) -> HandoverLoopConfig:
    """The loop config of a robustness variant (no replay)."""
    from dnnism_drake.hri.handover_math import HandoverObject, ImuProfileConfig

    base = HandoverLoopConfig(**{f.name: getattr(config, f.name) for f in dataclasses.fields(HandoverLoopConfig)})
    base = dataclasses.replace(base, replay=False)
    if variant == "heavy":
        objs = [HandoverObject(**{**dataclasses.asdict(o), "mass": 1.5 * o.mass}) for o in config.objects]
        return dataclasses.replace(base, objects=objs)
    if variant == "noisy":
        imu = ImuProfileConfig(**{**dataclasses.asdict(config.imu), "noise_std_deg": [0.5, 0.5, 1.0],
                                  "heading_drift_deg_per_s": 0.05})
        return dataclasses.replace(base, imu=imu)
    raise ConfigError(f"variant_config: variant={variant!r}; allowed: {list(VARIANTS)}")


def check_targets(m: dict) -> dict:
    """A1-A7 of spec-ch9 §4.3 (True/False; None when not measured)."""
    def le(key, bound):
        v = m.get(key)
        return None if v is None else bool(v <= bound)

    out = {
        "A1_all_handed_over": bool(m["handovers_completed"] >= m["objects"]),
        "A2_reach_within_10s": le("max_time_to_reach_after_available", 10.0),
        "A2_final_pos_5mm": le("final_pos_err_m", 0.005),
        "A2_final_or_0.06rad": le("final_or_err_rad", 0.06),
        "A3_sigma_fraction_95": None if m["fraction_sigma_below_eps_outside_events"] is None else
        bool(m["fraction_sigma_below_eps_outside_events"] >= 0.95),
        "A3_sigma_t0_zero": None if m["sigma_t0"] is None else bool(m["sigma_t0"] == 0.0),
        "A4_spikes_return_3s": le("max_sigma_return_time_s", 3.0),
        "A5_rho_hat": None if m["max_rho_hat"] is None else
        bool(m["rho_hat_t0"] == 0.0 and m["min_rho_hat"] >= 0.0 and m["max_rho_hat"] <= 20.0),
        "A5_tau_40Nm": le("max_abs_tau", 40.0),
        "A6_weights_in_balls": le("max_weight_norm_ratio", 1.0),
        "A7_no_joint_limit_violation": bool(m["joint_limit_violations"] == 0),
    }
    return out


def plot_imu(run, results) -> None:
    """The IMU angles (deg) with the phase and the object index."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 4.5), sharex=True)
    for i, lab in enumerate(("$a_x$", "$a_y$", "$a_z$")):
        axes[0].plot(run.t_slow, np.rad2deg(run.imu[:, i]), label=lab)
    axes[0].set_ylabel("IMU angles [deg]")
    axes[0].legend(ncol=3, fontsize=8)
    axes[1].step(run.t, run.phase, where="post", label="phase (1 = PLACE)")
    axes[1].step(run.t, run.delta_g, where="post", label=r"$\delta_g$")
    axes[1].step(run.t, run.available, where="post", label="object available", alpha=0.7)
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    results.save_figure(fig, "imu")


def run(config: PandaHandoverConfig, results, progress: bool = True) -> dict:
    """Runs the scenario (and the variants); writes the plots, time series and replay."""
    from dnnism_drake.loops.handover import build_handover_loop, handover_metrics, plot_handover, simulate_handover

    config.validate()
    loop = build_handover_loop(config, replay=config.replay)
    r = simulate_handover(config, loop=loop, progress=progress, desc="panda-handover")
    results.save_timeseries("timeseries", **r.timeseries(config.save_every))
    plot_handover(r, config, results)
    plot_imu(r, results)
    if loop.replay is not None:
        from dnnism_drake.analysis.replay import save_replay
        save_replay(loop.replay, results.path("replay.html"))
    m = handover_metrics(r, config)
    m["targets"] = check_targets(m)
    for v in config.variants:
        vc = variant_config(config, v)
        rv = simulate_handover(vc, progress=progress, desc=f"panda-handover ({v})")
        mv = handover_metrics(rv, vc)
        plot_handover(rv, vc, results, name=f"fig9_4_{v}", title=f"Handover, variant {v!r} (cf. Fig. 9.4)")
        for key in ("handovers_completed", "fraction_sigma_below_eps_outside_events", "max_sigma_return_time_s",
                    "max_rho_hat", "max_abs_tau", "final_pos_err_m", "final_or_err_rad", "grasp_times",
                    "release_times", "failure", "wall_time_s"):
            m[f"{v}_{key}"] = mv[key]
    json.dumps(m, default=str)
    return m


def summarize(m: dict) -> list:
    """The A1-A7 figures."""
    rows = [
        summary_row("handovers completed", m["handovers_completed"], f"A1: all {m['objects']} in the run",
                    bool(m["handovers_completed"] >= m["objects"])),
        summary_row("max time to reach after availability [s]", m["max_time_to_reach_after_available"], at_most=10.0),
        summary_row("final ||e_pos|| [m]", m["final_pos_err_m"], at_most=0.005),
        summary_row("final ||e_or|| [rad]", m["final_or_err_rad"], at_most=0.06),
        summary_row("fraction ||sigma|| <= 0.3 outside 3 s after events", m["fraction_sigma_below_eps_outside_events"],
                    at_least=0.95),
        summary_row("longest ||sigma|| spike above eps [s]", m["max_sigma_return_time_s"], at_most=3.0),
        summary_row("max rho_hat", m["max_rho_hat"], at_most=20.0),
        summary_row("max ||tau|| [N m]", m["max_abs_tau"], at_most=40.0),
        summary_row("max ||vec V_j|| / (Vbar + alpha)", m["max_weight_norm_ratio"], at_most=1.0),
        summary_row("joint-limit violations (samples)", m["joint_limit_violations"], at_most=0),
    ]
    for v in VARIANTS:
        if f"{v}_handovers_completed" in m:
            rows.append(summary_row(f"{v}: handovers completed", m[f"{v}_handovers_completed"], "beyond: report"))
            rows.append(summary_row(f"{v}: fraction ||sigma|| <= 0.3 outside events",
                                    m[f"{v}_fraction_sigma_below_eps_outside_events"], "beyond: report"))
    return rows


EXPERIMENT = Experiment(
    name="panda-handover",
    summary="§9.3 / Fig. 9.4: ergonomic handover of 4 objects (up to 1.5 kg) with the adaptive DNN-ISM of Thm 9.1, "
            "IMU hand orientation, integrated Jacobian-transpose reference, payload changes at grasp, 90 s at 1 ms",
    config_type=PandaHandoverConfig,
    run=run,
    summarize=summarize,
)
