"""``panda-fd-fe5``: scenario FE5 of §8.4 (Fig. 8.6, Table 8.4): mixed sensor and acceleration faults.

spec-ch7-8 §2.6-§2.9, §3.2, §4.2 (A8-1..A8-3), P8-1, P8-5..P8-11. The loop is the Fig. 8.2 scheme
of :mod:`dnnism_drake.loops.fault_diagnosis` (as ``panda-fd-fe4``: Panda of App. C.3, PD (8.20) on
the corrected signals, q̃ = q + δ_q + ν at 1 ms, p_e from the true q, the trained DRL actor with
flags (8.18) and correction (8.19), the SOSM UIO bank on (q_c, q̇_c, y)) with the ``faults`` of
the config, default FE5:

* joint 1: an acceleration fault δ_y,1 = 3 sin(8πt) for t ≥ 1 s and a sensor fault
  δ_q,1 = −0.247 rad for t ≥ 1.5 s (a mixed fault on one joint);
* joint 7: an acceleration fault δ_y,7 = 5 sin(12πt) for t ≥ 3 s,

δ_y injected as δ_τ = M(q) δ_y with the TRUE q (8.13), P8-11.

Readings of the untrackable joint-7 fault (P8-1, A8-1), as in ``panda-fd-fe3``: one simulation
per fault list, banks that do not act on the plant sharing one simulation:

* unsuffixed (primary): ``faults`` (the π variant) with α raised on the joints whose fault slews
  faster than α − α_r allows (:func:`~dnnism_drake.observers.bank.raise_alpha_for_slew`:
  α_7 = 208.5; joint 1 (slope 24π = 75.4 < 80) keeps α = 100);
* ``_pi_alpha100``: ``faults`` with the default α = 100 (same plant run as the primary);
* ``_no_pi``: ``faults_no_pi`` (3 sin(8t), 5 sin(12t)) with the default α = 100.

Metrics, per reading suffix (lists of 7 are over the joints 1..7; each joint is measured on its
OWN window, from its own onset; ``_full`` over [0, T]):

* sensor: ``rms_sensor_fault_err`` / ``_full`` (RMS(δ̂_q,i − δ_q,i); window [t_on,i +
  ``sensor_window_start``, T], joint 1 from 1.5 s), ``sensor_flag_rate`` / ``_full`` /
  ``_expected``, ``sensor_flag_rate_faulty`` (joint 1), ``false_sensor_flag_rate_healthy``
  (joints 2..7) and its ``_max``, ``table_8_4_sensor_rms`` (joint 1: 0.031) and
  ``sensor_rms_ratio_to_table``;
* acceleration: ``rms_accel_fault_err`` / ``_full`` (RMS(δ̂_y,i − δ_y,i); window [t_on,i +
  ``accel_window_start``, T]: joint 1 from 1.5 s, joint 7 from 3.5 s), ``rms_torque_fault_err``,
  ``accel_flag_rate`` / ``_full`` / ``_expected``, ``accel_flag_rate_faulty`` (joints 1, 7),
  ``false_accel_flag_rate_healthy`` (joints 2..6) and its ``_max``, ``table_8_4_accel_rms``
  (joints 1, 7: 0.3226, 0.194), ``accel_rms_ratio_to_table``, ``slew_rate_bound``, ``alpha``;
* the sensor-onset transient of P8-9 (:func:`~dnnism_drake.loops.fault_diagnosis.sensor_onset_transient`):
  ``p8_9_q_c_jump`` (the jump of q_c,1 − q_1 at the 1.5 s sample: ≈ −0.247 if the step is not
  corrected in the same sample, ≈ 0 if it is), ``p8_9_accel_err_peak`` (max |δ̂_y,1 − δ_y,1| on
  [1.5, 1.5 + ``onset_zoom``] s) and ``p8_9_accel_err_peak_before`` (on [1.5 − ``onset_zoom``, 1.5));

plus ``sensor_faulty_joints``, ``accel_faulty_joints``, ``table_sensor_joints``,
``table_accel_joints``, ``sensor_window_start`` / ``accel_window_start`` (per joint),
``actor``, ``actor_metadata``, ``targets`` (:func:`check_targets`), ``wall_time_s``, ``steps``,
``failure``.

Windows (spec §3.2: RMS over [t_on, T] [UNSURE: window]): with mixed onsets (1 s acceleration j1,
1.5 s sensor j1, 3 s acceleration j7) a single window would mix a fault-free stretch into one
joint's error and cut another's; so each joint's error is measured from its own onset of that
kind plus the named delay, and also over the whole run (``_full``). A joint without a fault of a
kind takes the earliest onset of that kind (sensor: 1.5 s, acceleration: 1 s), so its false flags
are counted while the others are faulty (:func:`~dnnism_drake.loops.fault_diagnosis.joint_windows`).
The joint-1 acceleration window [1.5, T] starts at the sensor onset: a sensor step that is not
corrected in the same sample shows in it (P8-9).

Timing: as ``panda-fd-fe4`` (:mod:`dnnism_drake.loops.fault_diagnosis`).
"""

import dataclasses
import json
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.experiments.registry import summary_row
from dnnism_drake.faults.profiles import FaultEntry, chapter8_fault_entries, scenario_from_entries
from dnnism_drake.loops.fault_diagnosis import (DEFAULT_ACTOR, N_JOINTS, FaultDiagnosisLoopConfig, actor_path,
                                                diagnosis_metrics, estimate_panels, flag_panels, resolve_actor,
                                                sensor_onset_transient)

N = N_JOINTS
#: Table 8.4 (spec §4.2): RMS(δ̂_q − δ_q) [rad] of FE5 (joint 1) and RMS(δ̂_y − δ_y) [rad/s²] (joints 1, 7).
TABLE_8_4_SENSOR = {1: 0.031}
TABLE_8_4_ACCEL = {1: 0.3226, 7: 0.194}
#: reading label -> (fault list field, α raised for the slew, metric suffix)
READINGS = {"pi": ("faults", True, ""), "pi_alpha100": ("faults", False, "_pi_alpha100"),
            "no_pi": ("faults_no_pi", False, "_no_pi")}
SUFFIXES = {v[2]: k for k, v in READINGS.items()}
#: A8-1 / A8-3 (spec §4.2): RMS ≤ this × the table; A8-1a: the raised-α RMS bound [rad/s²].
RMS_FACTOR = 2.0
RAISED_ALPHA_RMS_MAX = 1.5
#: A8-3: false sensor flags ≤ this on healthy joints; A8-2: healthy accel flags ≤ 1 %, faulty ≥ 50 %.
FALSE_SENSOR_FLAG_MAX = 0.05
FALSE_ACCEL_FLAG_MAX = 0.01
FAULTY_ACCEL_FLAG_MIN = 0.5
__all__ = ["DEFAULT_ACTOR", "EXPERIMENT", "PandaFdFe5Config", "READINGS", "TABLE_8_4_ACCEL", "TABLE_8_4_SENSOR",
           "check_targets", "run", "run_metrics", "simulate", "summarize"]


@dataclasses.dataclass
class PandaFdFe5Config(FaultDiagnosisLoopConfig):
    """Config of ``panda-fd-fe5`` (§8.4 FE5, Fig. 8.6, Table 8.4; spec-ch7-8 §3.2). The loop
    fields are those of :class:`~dnnism_drake.loops.fault_diagnosis.FaultDiagnosisLoopConfig`.

    Attributes:
        actor: the DRL actor ``.npz``: ``default`` = the committed
            ``dnnism_drake/observers/data/drl_sensor_fault_actor.npz`` (TD3, ``train-sensor-fault-agent``),
            a path (relative to the working directory), or ``none`` = no estimator (δ̂_q ≡ 0).
        faults: the fault scenario of the ``pi`` and ``pi_alpha100`` readings, one entry per fault
            (joint 1..7, kind sensor/acceleration, shape step/ramp/sinusoid, onset, end,
            amplitude, frequency, phase); default FE5 in the π reading of the OCR "8mt", "127t"
            (δ_q,1 = −0.247 from 1.5 s; δ_y,1 = 3 sin(8πt) from 1 s; δ_y,7 = 5 sin(12πt) from 3 s;
            [UNSURE, P8-1]).
        faults_no_pi: the scenario of the ``no_pi`` reading; default FE5 with ω = 8, 12 rad/s
            (the other reading of P8-1, feasible with α = 100).
        readings: which readings to run (P8-1, module docstring): ``"pi"`` (``faults``, α raised:
            the primary), ``"pi_alpha100"`` (``faults``, default α), ``"no_pi"`` (``faults_no_pi``,
            default α). All three by default: A8-1 asks for both readings of the infeasible fault.
        slew_margin: the ``margin`` of :func:`raise_alpha_for_slew` (≥ 1; F_i ≥ margin max|δ̇_y,i|);
            1 (its measured default).
        sensor_window_start: the sensor metrics of joint i start at its sensor onset + this [s];
            0 (spec §3.2: RMS over [t_on, T] [UNSURE: window]; ``_full`` over [0, T]).
        accel_window_start: the acceleration metrics of joint i start at its acceleration onset
            + this [s]; 0.5 (A8-2 "after t_on + 0.5 s": the UIO locks onto the sinusoid).
        onset_zoom: the half-width of the P8-9 window and plot around each sensor onset [s]; 0.1.
        save_every: keep every n-th sample in timeseries.npz and the plots (metrics use all).
    """

    actor: str = "default"
    faults: list[FaultEntry] = dataclasses.field(default_factory=lambda: chapter8_fault_entries("FE5"))
    faults_no_pi: list[FaultEntry] = dataclasses.field(
        default_factory=lambda: chapter8_fault_entries("FE5", variant="no_pi"))
    readings: list[str] = dataclasses.field(default_factory=lambda: list(READINGS))
    slew_margin: float = 1.0
    sensor_window_start: float = 0.0
    accel_window_start: float = 0.5
    onset_zoom: float = 0.1
    save_every: int = 5

    def validate(self, where: Optional[str] = None) -> None:
        where = where or type(self).__name__
        super().validate(where)
        for name in ("faults", "faults_no_pi"):
            scenario_from_entries(getattr(self, name), num_joints=N, duration=self.duration, where=f"{where}.{name}")
        if not self.readings or len(set(self.readings)) != len(self.readings) or \
                any(r not in READINGS for r in self.readings):
            raise ConfigError(f"{where}.readings={self.readings!r} must list distinct values of {tuple(READINGS)}")
        if not float(self.slew_margin) >= 1.0:
            raise ConfigError(f"{where}.slew_margin={self.slew_margin!r} must be >= 1")
        check_positive(where, "sensor_window_start", self.sensor_window_start, allow_zero=True)
        check_positive(where, "accel_window_start", self.accel_window_start, allow_zero=True)
        check_positive(where, "onset_zoom", self.onset_zoom)
        if isinstance(self.save_every, bool) or int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")

    def scenario(self, field: str = "faults"):
        """The :class:`~dnnism_drake.faults.FaultScenario` of ``faults`` or ``faults_no_pi``."""
        return scenario_from_entries(getattr(self, field), num_joints=N, duration=self.duration,
                                     name="FE5" if field == "faults" else "FE5 (no pi)",
                                     where=f"{type(self).__name__}.{field}")


def bank_config(config: PandaFdFe5Config, reading: str):
    """The bank of a reading: the config's bank, with α raised for the slew of its fault list
    when the reading asks for it (:func:`raise_alpha_for_slew`)."""
    from dnnism_drake.observers.bank import raise_alpha_for_slew

    field, raised, _ = READINGS[reading]
    if raised:
        return raise_alpha_for_slew(config.bank, config.scenario(field).acceleration, config.slew_margin, num_joints=N)
    return config.bank


def _runs(config: PandaFdFe5Config) -> dict:
    """{fault list field: [reading labels]} (readings of one fault list share one simulation)."""
    out = {}
    for r in config.readings:
        out.setdefault(READINGS[r][0], []).append(r)
    return out


def simulate(config: PandaFdFe5Config, *, progress: bool = False) -> dict:
    """One simulation per fault list. Returns {"runs": {field: FaultDiagnosisRun},
    "scenarios": {field: FaultScenario}, "alpha": {reading: α list}, "actor", "actor_metadata"}."""
    from dnnism_drake.loops.fault_diagnosis import simulate_fault_diagnosis

    config.validate()
    weights = resolve_actor(config.actor, f"{type(config).__name__}.actor")
    runs, scenarios, alphas = {}, {}, {}
    for field, labels in _runs(config).items():
        banks = {lab: bank_config(config, lab) for lab in labels}
        alphas.update({lab: [float(a) for a in c.resolve(N)["alpha"]] for lab, c in banks.items()})
        scenarios[field] = config.scenario(field)
        runs[field] = simulate_fault_diagnosis(config, scenarios[field], banks=banks, actor=weights,
                                               progress=progress, desc=f"panda-fd-fe5 ({field})")
    path = actor_path(config.actor)
    return {"runs": runs, "scenarios": scenarios, "alpha": alphas, "actor": None if path is None else str(path),
            "actor_metadata": dict(weights.metadata) if weights is not None else {}}


def _pick(values, joints):
    return [values[j - 1] for j in joints]


def _max(values):
    vals = [v for v in values if v is not None]
    return max(vals) if vals else None


def _min(values):
    vals = [v for v in values if v is not None]
    return min(vals) if vals else None


def reading_metrics(config: PandaFdFe5Config, r: dict, reading: str) -> dict:
    """The metrics of one reading (module docstring), without the suffix."""
    field = READINGS[reading][0]
    run, scenario = r["runs"][field], r["scenarios"][field]
    lo_hi = (config.bank.resolve(N)["low"], config.bank.resolve(N)["high"])
    m = diagnosis_metrics(run, scenario, reading, sensor_window_start=config.sensor_window_start,
                          accel_window_start=config.accel_window_start, end=config.duration,
                          sensor_thresholds=config.sensor_thresholds(), accel_thresholds=lo_hi)
    s_faulty, a_faulty = m["sensor_faulty_joints"], m["accel_faulty_joints"]
    s_healthy = [j for j in range(1, N + 1) if j not in s_faulty]
    a_healthy = [j for j in range(1, N + 1) if j not in a_faulty]
    m["sensor_flag_rate_faulty"] = _pick(m["sensor_flag_rate"], s_faulty)
    m["false_sensor_flag_rate_healthy"] = _pick(m["sensor_flag_rate"], s_healthy)
    m["false_sensor_flag_rate_healthy_max"] = _max(m["false_sensor_flag_rate_healthy"])
    m["accel_flag_rate_faulty"] = _pick(m["accel_flag_rate"], a_faulty)
    m["false_accel_flag_rate_healthy"] = _pick(m["accel_flag_rate"], a_healthy)
    m["false_accel_flag_rate_healthy_max"] = _max(m["false_accel_flag_rate_healthy"])
    s_rms, a_rms = m["rms_sensor_fault_err"], m["rms_accel_fault_err"]
    m["sensor_rms_ratio_to_table"] = [None if s_rms[j - 1] is None else s_rms[j - 1] / v
                                      for j, v in TABLE_8_4_SENSOR.items()]
    m["accel_rms_ratio_to_table"] = [None if a_rms[j - 1] is None else a_rms[j - 1] / v
                                     for j, v in TABLE_8_4_ACCEL.items()]
    m["slew_rate_bound"] = [float(v) for v in scenario.acceleration.rate_bound()]
    m["alpha"] = list(r["alpha"][reading])
    tr = sensor_onset_transient(run, scenario, reading, half_width=config.onset_zoom)
    m["p8_9_joints"], m["p8_9_onset"] = tr["joints"], tr["onset"]
    m["p8_9_q_c_jump"], m["p8_9_accel_err_peak"] = tr["q_c_jump"], tr["accel_err_peak"]
    m["p8_9_accel_err_peak_before"] = tr["accel_err_peak_before"]
    return m


#: the per-reading metric keys (with the suffix appended).
READING_KEYS = ("rms_sensor_fault_err", "rms_sensor_fault_err_full", "sensor_flag_rate", "sensor_flag_rate_full",
                "sensor_flag_rate_expected", "sensor_window_start", "sensor_faulty_joints", "rms_accel_fault_err",
                "rms_accel_fault_err_full", "rms_torque_fault_err", "accel_flag_rate", "accel_flag_rate_full",
                "accel_flag_rate_expected", "accel_window_start", "accel_faulty_joints", "sensor_flag_rate_faulty",
                "false_sensor_flag_rate_healthy", "false_sensor_flag_rate_healthy_max", "accel_flag_rate_faulty",
                "false_accel_flag_rate_healthy", "false_accel_flag_rate_healthy_max", "sensor_rms_ratio_to_table",
                "accel_rms_ratio_to_table", "slew_rate_bound", "alpha", "p8_9_joints", "p8_9_onset", "p8_9_q_c_jump",
                "p8_9_accel_err_peak", "p8_9_accel_err_peak_before")


def run_metrics(config: PandaFdFe5Config, r: dict) -> dict:
    """All metrics: per reading with its suffix, the tables, the run bookkeeping."""
    m = {"table_sensor_joints": list(TABLE_8_4_SENSOR), "table_8_4_sensor_rms": list(TABLE_8_4_SENSOR.values()),
         "table_accel_joints": list(TABLE_8_4_ACCEL), "table_8_4_accel_rms": list(TABLE_8_4_ACCEL.values())}
    for reading in config.readings:
        sfx = READINGS[reading][2]
        for k, v in reading_metrics(config, r, reading).items():
            m[f"{k}{sfx}"] = v
    runs = r["runs"].values()
    m["actor"], m["actor_metadata"] = r["actor"], r["actor_metadata"]
    m["wall_time_s"] = float(sum(x.wall_time_s for x in runs))
    m["wall_time_s_per_run"] = {f: float(x.wall_time_s) for f, x in r["runs"].items()}
    m["steps"] = int(max(x.t.size for x in runs))
    fails = [f"{f}: {x.failure}" for f, x in r["runs"].items() if x.failure]
    m["failure"] = "; ".join(fails) if fails else None
    return m


def check_targets(m: dict) -> dict:
    """A8-1, A8-2, A8-3 of spec §4.2 for FE5 (True / False; None when a reading was not run or a
    window was not reached).

    The table comparisons use only the table joints that have a fault of that kind in the run's
    fault list (all of them with the default FE5 lists; None if none has).

    * ``A8-3_rms``: RMS(δ̂_q,1 − δ_q,1) ≤ 2× Table 8.4 (primary reading, else the first run);
    * ``A8-3_false_flags``: false sensor flags ≤ 5 % on every healthy joint; ``A8-3``: both;
    * ``A8-1_feasible``: the table joints whose π fault is slew-feasible with the default α
      (max|δ̇_y,i| < 100: joint 1), RMS(δ̂_y − δ_y) ≤ 2× Table 8.4 (primary reading);
    * ``A8-1a``: the infeasible π joints (7) with α raised: RMS ≤ 1.5 rad/s²;
    * ``A8-1b``: the no-π reading, every table joint RMS ≤ 2× Table 8.4;
    * ``A8-1``: ``A8-1_feasible`` and (``A8-1a`` or ``A8-1b``);
    * ``A8-2<sfx>``: healthy acceleration flags off on ≥ 99 % of their window samples and faulty
      flags on on ≥ 50 % of theirs, per reading.
    """
    out = {}
    sfx0 = "" if "rms_sensor_fault_err" in m else next((s for s in ("_pi_alpha100", "_no_pi")
                                                        if f"rms_sensor_fault_err{s}" in m), None)
    if sfx0 is None:
        return out
    ratio = [v for j, v in zip(TABLE_8_4_SENSOR, m[f"sensor_rms_ratio_to_table{sfx0}"])
             if j in m[f"sensor_faulty_joints{sfx0}"]]
    out["A8-3_rms"] = None if not ratio or None in ratio else bool(all(v <= RMS_FACTOR for v in ratio))
    h = m[f"false_sensor_flag_rate_healthy_max{sfx0}"]
    out["A8-3_false_flags"] = None if h is None else bool(h <= FALSE_SENSOR_FLAG_MAX)
    out["A8-3"] = None if None in (out["A8-3_rms"], out["A8-3_false_flags"]) else \
        bool(out["A8-3_rms"] and out["A8-3_false_flags"])
    rms, rate = m.get("rms_accel_fault_err"), m.get("slew_rate_bound")
    base_alpha = m.get("alpha_pi_alpha100") or [100.0] * N
    table = [j for j in TABLE_8_4_ACCEL if j in (m.get("accel_faulty_joints") or [])]
    if rms is not None and table and all(rms[j - 1] is not None for j in table):
        feas = [j for j in table if rate[j - 1] < base_alpha[j - 1]]
        infeas = [j for j in table if j not in feas]
        out["A8-1_feasible_joints"] = feas
        out["A8-1_feasible"] = bool(all(rms[j - 1] <= RMS_FACTOR * TABLE_8_4_ACCEL[j] for j in feas))
        out["A8-1a"] = bool(all(rms[j - 1] <= RAISED_ALPHA_RMS_MAX for j in infeas))
    else:
        out["A8-1_feasible"] = out["A8-1a"] = None
    nopi = m.get("rms_accel_fault_err_no_pi")
    table = [j for j in TABLE_8_4_ACCEL if j in (m.get("accel_faulty_joints_no_pi") or [])]
    out["A8-1b"] = None if nopi is None or not table or any(nopi[j - 1] is None for j in table) else bool(
        all(nopi[j - 1] <= RMS_FACTOR * TABLE_8_4_ACCEL[j] for j in table))
    alt = [v for v in (out["A8-1a"], out["A8-1b"]) if v is not None]
    out["A8-1"] = None if out["A8-1_feasible"] is None or not alt else bool(out["A8-1_feasible"] and any(alt))
    for sfx in SUFFIXES:
        h, f = m.get(f"false_accel_flag_rate_healthy{sfx}"), m.get(f"accel_flag_rate_faulty{sfx}")
        if h is None or None in h or None in f:
            continue
        out[f"A8-2{sfx}"] = bool(max(h) <= FALSE_ACCEL_FLAG_MAX and (not f or min(f) >= FAULTY_ACCEL_FLAG_MIN))
    return out


def plot_run(config: PandaFdFe5Config, r: dict, results) -> None:
    """Figures mirroring Fig. 8.6 (one set per fault list): δ_q and δ̂_q per joint with ±Λ_s and
    the sensor flags; δ_y and δ̂_y per joint (every bank) with ±Λ_a and the acceleration flags;
    and the P8-9 zoom around each sensor onset (q, q̃, q_c of the joint and its δ_y, δ̂_y)."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    style = {"pi": {}, "pi_alpha100": {"ls": "--", "alpha": 0.7}, "no_pi": {}}
    lo_hi = (config.bank.resolve(N)["low"], config.bank.resolve(N)["high"])
    for field, run in r["runs"].items():
        tag = "pi" if field == "faults" else "no_pi"
        t = run.t[::k]
        fig = P.time_series_grid(t, estimate_panels(k, run.delta_q, {"δ̂_q (DRL)": run.delta_q_hat}, symbol="δ_q",
                                                    unit="rad", thresholds=config.sensor_thresholds()),
                                 title=f"FE5 ({tag}): sensor faults and DRL estimates (cf. Fig. 8.6)", row_height=1.3)
        results.save_figure(fig, f"fig8_6_sensor_{tag}")
        panels = estimate_panels(k, run.delta_y, {f"δ̂_y ({lab})": s["delta_y_hat"] for lab, s in run.banks.items()},
                                 symbol="δ_y", unit="rad/s²", thresholds=lo_hi)
        for p in panels:
            for s, lab in zip(p["series"][1:], run.banks):
                s.update(style.get(lab, {}))
        fig = P.time_series_grid(t, panels, title=f"FE5 ({tag}): acceleration faults and SOSM-UIO estimates "
                                                  "(cf. Fig. 8.6)", row_height=1.3)
        results.save_figure(fig, f"fig8_6_accel_{tag}")
        flags = {"f_s": run.sensor_flags}
        flags.update({f"f_a ({lab})": s["flags"] for lab, s in run.banks.items()})
        fig = P.time_series_grid(t, flag_panels(k, flags, symbol="f"), row_height=0.9,
                                 title=f"FE5 ({tag}): sensor (8.18) and acceleration (8.29) flags")
        results.save_figure(fig, f"flags_{tag}")
        scenario = r["scenarios"][field]
        first = next(iter(run.banks))
        tr = sensor_onset_transient(run, scenario, first, half_width=config.onset_zoom)
        for j, t_on in zip(tr["joints"], tr["onset"]):
            zoom = (run.t >= t_on - 2 * config.onset_zoom) & (run.t <= t_on + 2 * config.onset_zoom)
            if not np.any(zoom):
                continue
            tz = run.t[zoom]
            panels = [{"name": f"joint {j} position", "unit": "rad", "series": [
                          {"y": run.q[zoom, j - 1], "label": "q (true)", "lw": 1.2},
                          {"y": run.q_meas[zoom, j - 1], "label": "q̃ (measured)", "alpha": 0.7},
                          {"y": run.q_c[zoom, j - 1], "label": "q_c (corrected)", "ls": "--"}]},
                      {"name": f"joint {j} δ_y", "unit": "rad/s²", "ref": [lo_hi[0][j - 1], lo_hi[1][j - 1]],
                       "series": [{"y": run.delta_y[zoom, j - 1], "label": "δ_y", "lw": 1.2}]
                       + [{"y": s["delta_y_hat"][zoom, j - 1], "label": f"δ̂_y ({lab})", **style.get(lab, {})}
                          for lab, s in run.banks.items()]}]
            fig = P.time_series_grid(tz, panels, title=f"FE5 ({tag}): sensor-fault onset on joint {j} at "
                                                       f"{t_on:g} s (P8-9)", shade=(t_on, t_on + config.onset_zoom),
                                     row_height=1.8)
            results.save_figure(fig, f"p8_9_onset_joint{j}_{tag}")


def save_run(config: PandaFdFe5Config, r: dict, results) -> None:
    arrays = {}
    for field, run in r["runs"].items():
        arrays.update(run.timeseries(config.save_every, suffix="_pi" if field == "faults" else "_no_pi"))
    results.save_timeseries("timeseries", **arrays)


def run(config: PandaFdFe5Config, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz and the plots; returns the metrics."""
    r = simulate(config, progress=progress)
    save_run(config, r, results)
    plot_run(config, r, results)
    m = run_metrics(config, r)
    m["targets"] = check_targets(m)
    json.dumps(m)    # the metrics must be JSON-serialisable (fails here, not in the CLI)
    return m


def summarize(m: dict) -> list:
    """Our RMS beside Table 8.4 joint by joint and reading, the flag rates, the P8-9 transient."""
    rows = []
    for sfx, what in (("", "π, α raised"), ("_pi_alpha100", "π, α = 100"), ("_no_pi", "no-π, α = 100")):
        s_rms, a_rms = m.get(f"rms_sensor_fault_err{sfx}"), m.get(f"rms_accel_fault_err{sfx}")
        if s_rms is None:
            continue
        if sfx != "_pi_alpha100":      # the same plant run (and DRL estimate) as the primary
            for j, ref in TABLE_8_4_SENSOR.items():
                if j not in m[f"sensor_faulty_joints{sfx}"]:
                    continue
                v = s_rms[j - 1]
                rows.append(summary_row(f"RMS(δ̂_q − δ_q) joint {j} [rad] ({what})", v,
                                        f"Table 8.4: {ref}; A8-3: <= {RMS_FACTOR * ref:.3g}",
                                        None if v is None else bool(v <= RMS_FACTOR * ref)))
            rows.append(summary_row(f"max false sensor flag rate, healthy joints ({what})",
                                    m[f"false_sensor_flag_rate_healthy_max{sfx}"], at_most=FALSE_SENSOR_FLAG_MAX))
        for j, ref in TABLE_8_4_ACCEL.items():
            if j not in m[f"accel_faulty_joints{sfx}"]:
                continue
            rows.append(summary_row(f"RMS(δ̂_y − δ_y) joint {j} [rad/s²] ({what})", a_rms[j - 1],
                                    f"Table 8.4: {ref}"))
        rows.append(summary_row(f"max false accel flag rate, healthy joints ({what})",
                                m[f"false_accel_flag_rate_healthy_max{sfx}"], at_most=FALSE_ACCEL_FLAG_MAX))
        rows.append(summary_row(f"min accel flag rate, faulty joints ({what})", _min(m[f"accel_flag_rate_faulty{sfx}"]),
                                at_least=FAULTY_ACCEL_FLAG_MIN))
        for j, jump in zip(m[f"p8_9_joints{sfx}"], m[f"p8_9_q_c_jump{sfx}"]):
            if sfx != "_pi_alpha100":
                rows.append(summary_row(f"P8-9: jump of q_c − q on joint {j} at the sensor onset [rad] ({what})", jump,
                                        "≈ 0 if corrected in the same sample"))
    for key in ("A8-1", "A8-1a", "A8-1b", "A8-3"):
        if key in m.get("targets", {}):
            rows.append(summary_row(key, None, "spec §4.2", m["targets"][key]))
    return rows


EXPERIMENT = Experiment(
    name="panda-fd-fe5",
    summary="§8.4 / Fig. 8.6 / Table 8.4: FE5 mixed faults on the Panda (sensor + acceleration on joint 1, "
            "acceleration on joint 7), DRL estimator and SOSM UIO bank (π with α raised, π with α = 100, no-π), "
            "5 s at 1 ms",
    config_type=PandaFdFe5Config,
    run=run,
    summarize=summarize,
)
