"""``panda-fd-fe4``: scenario FE4 of §8.4 (Fig. 8.5, Table 8.3): constant sensor faults on joints 2 and 6.

spec-ch7-8 §2.6-§2.9, §3.2, §4.2 (A8-3), P8-5..P8-8. The loop is the Fig. 8.2 scheme of
:mod:`dnnism_drake.loops.fault_diagnosis` with the DRL sensor-fault estimator in it:

* the Panda of App. C.3 (gravity and friction off, no torque clamp) regulated from q_ready to
  q* = q_ready + [0.3, 0.2, −0.3, 0.3, 0.2, −0.2, 0.3] by the inverse-dynamics PD (8.20) on the
  corrected signals (K_p = 31, K_d = 2);
* the faulty position sensor q̃ = q + δ_q + ν (8.5a), Ts = 1 ms, ν uniform in ±0.2°, with the
  ``faults`` of the config (default FE4: δ_q,2 = −0.0309, δ_q,6 = 0.1149 rad, constant from
  t = 0 [UNSURE: onset not stated], spec §3.2);
* the fault-free TCP position p_e (Ass. 8.5) from the true q, sampled at Ts (the camera's ideal
  stand-in, :class:`~dnnism_drake.loops.fault_diagnosis.SampledTcpPosition`);
* the trained actor (``actor``, default the committed
  ``dnnism_drake/observers/data/drl_sensor_fault_actor.npz``) on s = [p_e; q̃] (8.14): δ̂_q, the
  flags f_s (8.18, ±0.026 rad) and q_c = q̃ − f_s ⊙ δ̂_q (8.19);
* the bank of SOSM UIOs on (q_c, q̇_c, y) (α = 100, α_r = 20, β = 1, ±0.5 rad/s²). FE4 has no
  acceleration fault, so every acceleration flag is a false alarm: it measures how much of the
  sensor-estimation error (8.19) passes into the UIO (P8-7).

Metrics (lists of 7 are over the joints 1..7): ``rms_sensor_fault_err`` (RMS(δ̂_q,i − δ_q,i) on the
joint's sensor window; on a healthy joint the RMS of δ̂_q,i), ``rms_sensor_fault_err_full`` (over
[0, T]), ``sensor_flag_rate`` (fraction of samples with f_s,i = 1), ``sensor_flag_rate_expected``
(of |δ_q,i| > 0.026: the best a threshold flag can do), ``sensor_flag_rate_faulty`` (the faulty
joints, default 2, 6), ``false_sensor_flag_rate_healthy`` (the healthy joints, default 1, 3, 4, 5,
7) and its ``_max`` (and ``_full`` over [0, T]), ``table_8_3_rms`` (Table 8.3, joints 2, 6),
``rms_ratio_to_table`` (ours / table); the bank's ``rms_accel_fault_err`` (RMS(δ̂_y,i − δ_y,i),
here the RMS of δ̂_y,i), ``accel_flag_rate`` (7), ``false_accel_flag_rate_healthy`` (the joints
without an acceleration fault: all by default) and its ``_max``; ``sensor_faulty_joints``,
``sensor_healthy_joints``, ``accel_faulty_joints``, ``accel_healthy_joints``, ``sensor_window``,
``accel_window``, ``actor`` (the file) and ``actor_metadata``, ``targets`` (:func:`check_targets`),
``wall_time_s``, ``steps``, ``failure``.

Windows: the sensor window of joint i is [t_on,i + ``sensor_window_start``, T] (spec §3.2: RMS
over [t_on, T] [UNSURE: window], t_on = 0 for FE4; ``_full`` over [0, T]); the acceleration
window [t_on + ``accel_window_start``, T] with 0.5 s (A8-2, as FE3: it skips the bank's reaching
phase and the first ~0.3 s of the 0.3 rad set-point step). A joint without a fault of a kind
takes the earliest onset of that kind (0 when there is none)
(:func:`~dnnism_drake.loops.fault_diagnosis.joint_windows`).

Timing: every signal is on the sample times t_k of the sample x(t_k) that produced it; δ̂_q, f_s,
q_c act in the same sample (the estimator is memoryless and instantaneous), δ̂_y carries the
bank's one sample of delay (the FE3 module and :mod:`dnnism_drake.loops.fault_diagnosis`).
"""

import dataclasses
import json
from typing import Optional

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.experiments.registry import summary_row
from dnnism_drake.faults.profiles import FaultEntry, chapter8_fault_entries, scenario_from_entries
from dnnism_drake.loops.fault_diagnosis import (DEFAULT_ACTOR, N_JOINTS, FaultDiagnosisLoopConfig, actor_path,
                                                diagnosis_metrics, estimate_panels, flag_panels, resolve_actor)

N = N_JOINTS
#: Table 8.3 (spec §4.2): RMS(δ̂_q − δ_q) [rad] of FE4 on joints 2 and 6.
TABLE_8_3 = {2: 0.021, 6: 0.032}
#: A8-3 (spec §4.2): RMS ≤ this × the table on the faulty joints; false sensor flags ≤ FALSE_FLAG_MAX.
RMS_FACTOR = 2.0
FALSE_FLAG_MAX = 0.05
#: A8-2 (spec §4.2): healthy acceleration flags off on ≥ 99 % of the samples.
FALSE_ACCEL_FLAG_MAX = 0.01
__all__ = ["DEFAULT_ACTOR", "EXPERIMENT", "PandaFdFe4Config", "TABLE_8_3", "check_targets", "run", "run_metrics",
           "simulate", "summarize"]


@dataclasses.dataclass
class PandaFdFe4Config(FaultDiagnosisLoopConfig):
    """Config of ``panda-fd-fe4`` (§8.4 FE4, Fig. 8.5, Table 8.3; spec-ch7-8 §3.2). The loop
    fields are those of :class:`~dnnism_drake.loops.fault_diagnosis.FaultDiagnosisLoopConfig`.

    Attributes:
        actor: the DRL actor ``.npz``: ``default`` = the committed
            ``dnnism_drake/observers/data/drl_sensor_fault_actor.npz`` (TD3, ``train-sensor-fault-agent``),
            a path (relative to the working directory), or ``none`` = no estimator (δ̂_q ≡ 0).
        faults: the fault scenario, one entry per fault (joint 1..7, kind sensor/acceleration,
            shape step/ramp/sinusoid, onset, end, amplitude, frequency, phase); default FE4:
            δ_q,2 = −0.0309, δ_q,6 = 0.1149 rad from t = 0 ([UNSURE: onset not stated], spec §3.2).
        sensor_window_start: the sensor metrics start at each joint's onset + this [s]; 0 (spec
            §3.2: RMS over [t_on, T] [UNSURE: window]; ``_full`` metrics over [0, T]).
        accel_window_start: the acceleration-flag metrics start at t_on + this [s]; 0.5 (A8-2
            "after t_on + 0.5 s"; skips the bank's reaching phase and the set-point transient).
        save_every: keep every n-th sample in timeseries.npz and the plots (metrics use all).
    """

    actor: str = "default"
    faults: list[FaultEntry] = dataclasses.field(default_factory=lambda: chapter8_fault_entries("FE4"))
    sensor_window_start: float = 0.0
    accel_window_start: float = 0.5
    save_every: int = 5

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        super().validate(where)
        scenario_from_entries(self.faults, num_joints=N, duration=self.duration, where=f"{where}.faults")
        check_positive(where, "sensor_window_start", self.sensor_window_start, allow_zero=True)
        check_positive(where, "accel_window_start", self.accel_window_start, allow_zero=True)
        if isinstance(self.save_every, bool) or int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")

    def scenario(self):
        """The :class:`~dnnism_drake.faults.FaultScenario` of ``faults``."""
        return scenario_from_entries(self.faults, num_joints=N, duration=self.duration, name="FE4",
                                     where=f"{type(self).__name__}.faults")


def simulate(config: PandaFdFe4Config, *, progress: bool = False) -> dict:
    """One simulation of the loop. Returns {"run": FaultDiagnosisRun, "scenario", "actor",
    "actor_metadata"}."""
    from dnnism_drake.loops.fault_diagnosis import simulate_fault_diagnosis

    config.validate()
    weights = resolve_actor(config.actor, f"{type(config).__name__}.actor")
    scenario = config.scenario()
    run = simulate_fault_diagnosis(config, scenario, actor=weights, progress=progress, desc="panda-fd-fe4")
    path = actor_path(config.actor)
    return {"run": run, "scenario": scenario, "actor": None if path is None else str(path),
            "actor_metadata": dict(weights.metadata) if weights is not None else {}}


def _pick(values, joints):
    return [values[j - 1] for j in joints]


def _max(values):
    vals = [v for v in values if v is not None]
    return max(vals) if vals else None


def run_metrics(config: PandaFdFe4Config, r: dict) -> dict:
    """The metrics of the module docstring."""
    run, scenario = r["run"], r["scenario"]
    m = diagnosis_metrics(run, scenario, "bank", sensor_window_start=config.sensor_window_start,
                          accel_window_start=config.accel_window_start, end=config.duration,
                          sensor_thresholds=config.sensor_thresholds(),
                          accel_thresholds=(config.bank.resolve(N)["low"], config.bank.resolve(N)["high"]))
    s_faulty, a_faulty = m["sensor_faulty_joints"], m["accel_faulty_joints"]
    s_healthy = [j for j in range(1, N + 1) if j not in s_faulty]
    a_healthy = [j for j in range(1, N + 1) if j not in a_faulty]
    m["sensor_healthy_joints"], m["accel_healthy_joints"] = s_healthy, a_healthy
    m["sensor_flag_rate_faulty"] = _pick(m["sensor_flag_rate"], s_faulty)
    m["false_sensor_flag_rate_healthy"] = _pick(m["sensor_flag_rate"], s_healthy)
    m["false_sensor_flag_rate_healthy_max"] = _max(m["false_sensor_flag_rate_healthy"])
    m["false_sensor_flag_rate_healthy_full"] = _pick(m["sensor_flag_rate_full"], s_healthy)
    m["accel_flag_rate_faulty"] = _pick(m["accel_flag_rate"], a_faulty)
    m["false_accel_flag_rate_healthy"] = _pick(m["accel_flag_rate"], a_healthy)
    m["false_accel_flag_rate_healthy_max"] = _max(m["false_accel_flag_rate_healthy"])
    m["table_joints"] = list(TABLE_8_3)
    m["table_8_3_rms"] = list(TABLE_8_3.values())
    rms = m["rms_sensor_fault_err"]
    m["rms_ratio_to_table"] = [None if rms[j - 1] is None else rms[j - 1] / TABLE_8_3[j] for j in TABLE_8_3]
    T = float(min(config.duration, run.t_end))
    m["sensor_window"] = [min(m["sensor_window_start"]), T]
    m["accel_window"] = [min(m["accel_window_start"]), T]
    m["actor"], m["actor_metadata"] = r["actor"], r["actor_metadata"]
    m["wall_time_s"] = float(run.wall_time_s)
    m["steps"] = int(run.t.size)
    m["failure"] = run.failure
    return m


def check_targets(m: dict) -> dict:
    """A8-3 of spec §4.2 and the P8-7 check (True / False; None when not measured).

    * ``A8-3_rms``: RMS(δ̂_q − δ_q) ≤ 2× Table 8.3 on joints 2 and 6 (those of them that have a
      sensor fault in ``faults``; None if neither has one);
    * ``A8-3_false_flags``: false sensor flags ≤ 5 % on every healthy joint;
    * ``A8-3``: both;
    * ``A8-2_healthy``: the bank's acceleration flags off on ≥ 99 % of the window samples of every
      joint without an acceleration fault (P8-7: a false sensor flag or a poor estimate corrupts
      q_c, which the UIO reports as an acceleration fault).
    """
    out = {}
    ratio = [r for j, r in zip(m.get("table_joints", []), m.get("rms_ratio_to_table", []))
             if j in m.get("sensor_faulty_joints", [])]
    out["A8-3_rms"] = None if not ratio or None in ratio else bool(all(r <= RMS_FACTOR for r in ratio))
    h = m.get("false_sensor_flag_rate_healthy_max")
    out["A8-3_false_flags"] = None if h is None else bool(h <= FALSE_FLAG_MAX)
    out["A8-3"] = None if None in (out["A8-3_rms"], out["A8-3_false_flags"]) else \
        bool(out["A8-3_rms"] and out["A8-3_false_flags"])
    a = m.get("false_accel_flag_rate_healthy_max")
    out["A8-2_healthy"] = None if a is None else bool(a <= FALSE_ACCEL_FLAG_MAX)
    return out


def plot_run(config: PandaFdFe4Config, r: dict, results) -> None:
    """Figures mirroring Fig. 8.5: δ_q and δ̂_q on every joint with ±Λ_s, the sensor flags f_s,
    and the bank's δ̂_y (the P8-7 leakage of the sensor-estimation error into the UIO)."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    run = r["run"]
    t = run.t[::k]
    fig = P.time_series_grid(t, estimate_panels(k, run.delta_q, {"δ̂_q (DRL)": run.delta_q_hat}, symbol="δ_q",
                                                unit="rad", thresholds=config.sensor_thresholds()),
                             title="FE4: sensor faults and DRL estimates (cf. Fig. 8.5)", row_height=1.3)
    results.save_figure(fig, "fig8_5")
    fig = P.time_series_grid(t, flag_panels(k, {"f_s": run.sensor_flags}, symbol="f_s"),
                             title="FE4: sensor-fault flags (8.18)", row_height=0.9)
    results.save_figure(fig, "fig8_5_flags")
    bank = run.banks["bank"]
    lo_hi = (config.bank.resolve(N)["low"], config.bank.resolve(N)["high"])
    fig = P.time_series_grid(t, estimate_panels(k, run.delta_y, {"δ̂_y (UIO)": bank["delta_y_hat"]}, symbol="δ_y",
                                                unit="rad/s²", thresholds=lo_hi),
                             title="FE4: acceleration estimates of the UIO bank (P8-7)", row_height=1.3)
    results.save_figure(fig, "accel_estimates")


def save_run(config: PandaFdFe4Config, r: dict, results) -> None:
    results.save_timeseries("timeseries", **r["run"].timeseries(config.save_every, bank_key="{name}"))


def run(config: PandaFdFe4Config, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz and the plots; returns the metrics."""
    r = simulate(config, progress=progress)
    save_run(config, r, results)
    plot_run(config, r, results)
    m = run_metrics(config, r)
    m["targets"] = check_targets(m)
    json.dumps(m)    # the metrics must be JSON-serialisable (fails here, not in the CLI)
    return m


def summarize(m: dict) -> list:
    """Our RMS beside Table 8.3 joint by joint, the flag rates (A8-3, P8-7)."""
    rows = []
    rms = m["rms_sensor_fault_err"]
    for j, ref in zip(m["table_joints"], m["table_8_3_rms"]):
        if j not in m["sensor_faulty_joints"]:
            continue                    # the table is about FE4's faulty joints
        rows.append(summary_row(f"RMS(δ̂_q − δ_q) joint {j} [rad]", rms[j - 1],
                                f"Table 8.3: {ref}; A8-3: <= {RMS_FACTOR * ref:.3g}",
                                None if rms[j - 1] is None else bool(rms[j - 1] <= RMS_FACTOR * ref)))
    for j, rate in zip(m["sensor_faulty_joints"], m["sensor_flag_rate_faulty"]):
        expected = m["sensor_flag_rate_expected"][j - 1]
        rows.append(summary_row(f"sensor flag rate, faulty joint {j}", rate,
                                "n.a." if expected is None else f"expected {expected:.3g} (|δ_q| > Λ_s)"))
    rows.append(summary_row("max false sensor flag rate, healthy joints", m["false_sensor_flag_rate_healthy_max"],
                            at_most=FALSE_FLAG_MAX))
    rows.append(summary_row("max false accel flag rate (P8-7)", m["false_accel_flag_rate_healthy_max"],
                            at_most=FALSE_ACCEL_FLAG_MAX))
    if "A8-3" in m.get("targets", {}):
        rows.append(summary_row("A8-3", None, "spec §4.2", m["targets"]["A8-3"]))
    return rows


EXPERIMENT = Experiment(
    name="panda-fd-fe4",
    summary="§8.4 / Fig. 8.5 / Table 8.3: FE4 constant sensor faults on Panda joints 2 and 6, DRL sensor-fault "
            "estimator with correction (8.19) and the SOSM UIO bank, 5 s at 1 ms",
    config_type=PandaFdFe4Config,
    run=run,
    summarize=summarize,
)
