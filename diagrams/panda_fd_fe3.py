"""``panda-fd-fe3``: scenario FE3 of §8.4 (Fig. 8.4, Table 8.2): acceleration faults on joints 1, 3, 4, 6.

spec-ch7-8 §2.6, §2.7, §2.9, §3.2, §4.2, P8-1. FE3 has no sensor faults, so the DRL sensor-fault
estimator of Fig. 8.2 is not in the loop (δ̂_q ≡ 0, f_s ≡ 0, q_c = q̃). The loop is the one FE3,
FE4 and FE5 share, :func:`~dnnism_drake.loops.fault_diagnosis.build_fault_diagnosis_loop` with
``actor: none`` (:meth:`PandaFdFe3Config.loop_config`):

* the Panda of App. C.3 (our continuous MultibodyPlant, gravity and friction off, no torque
  clamp), started at q_ready;
* two sampled sensors (:class:`~dnnism_drake.faults.SensorFaultInjector`, Ts = 1 ms, zero sensor
  fault): q̃ = q + ν with ν uniform in ±0.2° (Sec. 8.4, i.i.d. per joint and sample, seeded), and
  q̇ noiseless (spec §2.7: the measured velocity is used directly);
* the inverse-dynamics PD :class:`~dnnism_drake.observers.residual.InverseDynamicsPd` on
  (q_c, q̇_c) = the held samples, with the same model (Ass. 8.1), K_p = 31, K_d = 2,
  q* = q_ready + [0.3, 0.2, −0.3, 0.3, 0.2, −0.2, 0.3] (spec §3.2), giving y and τ (8.20);
* the acceleration fault (8.31) δ_y(t) = [4 sin(6πt), 0, 7 sin(10πt), 3 sin(2πt), 0, 8 sin(4πt), 0]
  (:func:`~dnnism_drake.faults.chapter8_fault_scenario`), injected as the torque δ_τ = M(q) δ_y(t)
  with the TRUE q (8.13), P8-11 (:func:`~dnnism_drake.plants.panda.disturbance.add_acceleration_fault`);
* :class:`~dnnism_drake.observers.bank.SosmUioBank` on (q_c, q̇_c, y): δ̂_y (8.28), the flags
  (8.29) and δ̂_τ = M(q_c) δ̂_y (8.30).

Readings of the untrackable faults (P8-1, acceptance A8-1), one simulation per fault variant,
banks that do not act on the plant sharing one simulation:

* unsuffixed (primary): the π variant with α raised on the joints whose fault slews faster than
  α − α_r allows (:func:`~dnnism_drake.observers.bank.raise_alpha_for_slew`: α_3 = 240,
  α_6 = 120.5; the other joints keep α = 100);
* ``_pi_alpha100``: the π variant with the default α = 100 (same plant run as the primary);
* ``_no_pi``: the no-π fault variant (ω = 6, 10, 2, 4 rad/s) with the default α = 100.

Metrics (per reading suffix; lists are over the joints 1..7 unless named otherwise):
``rms_accel_fault_err`` (RMS(δ̂_y,i − δ_y,i) on the metric window, 7 entries; on a healthy joint
this is the RMS of δ̂_y,i), ``rms_accel_fault_err_full`` (same over the whole run),
``rms_torque_fault_err`` (RMS(δ̂_τ,i − δ_τ,i), δ_τ = M(q) δ_y logged from the injection),
``flag_rate`` (fraction of samples with f_a,i = 1, 7 entries), ``flag_rate_faulty`` (joints
1, 3, 4, 6), ``false_flag_rate_healthy`` (joints 2, 5, 7) and its ``_max``, ``flag_rate_expected``
(the fraction of the window where |δ_y,i| exceeds the threshold: the best a flag can do),
``table_8_2_rms`` (Table 8.2, joints 1, 3, 4, 6), ``rms_ratio_to_table`` (ours / table),
``slew_rate_bound`` (max|δ̇_y,i|) and ``alpha`` (the bank's α_i); plus ``targets`` (A8-1, A8-2 of
spec §4.2, see :func:`check_targets`), ``faulty_joints``, ``healthy_joints``, ``window``,
``wall_time_s`` (all simulations), ``steps``, ``failure``.

Metric window [t_on + ``window_start``, T] with t_on = 0 (FE3 onset [UNSURE], spec §3.2) and
``window_start`` = 0.5 s (A8-2 "after t_on + 0.5 s"). It also skips the start-up transient: the
observer's reaching phase (< 10 ms, ``SosmUioBank`` Notes) and the first ~0.3 s in which the
0.3 rad set-point step with |y| ≈ 9 rad/s² and the sinusoid onsets are being locked onto.

Timing: δ̂_y, the flags, δ̂_τ and q_c are read back on their sample times t_k with
:func:`~dnnism_drake.loops.log_sampled_output` (re-timed once) and compared with δ_y(t_k) and
the injected δ_τ at t_k. The bank reads at t_k the sensor sample of t_(k−1), so δ̂_y carries
one sample of delay by construction (it is part of the error, as in the dissertation).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.experiments.registry import summary_row
from dnnism_drake.faults.profiles import FaultProfile, chapter8_fault_scenario
from dnnism_drake.loops.fault_diagnosis import Q_STEP, FaultDiagnosisLoopConfig, loop_fields
from dnnism_drake.observers.bank import SosmUioBankConfig

N = 7
#: Table 8.2 (spec §4.2): RMS(δ̂_y − δ_y) [rad/s²] of FE3 on joints 1, 3, 4, 6.
TABLE_8_2 = {1: 0.2107, 3: 0.2698, 4: 0.5392, 6: 0.2234}
FAULTY = (1, 3, 4, 6)
HEALTHY = (2, 5, 7)
#: reading label -> (fault variant, α raised for the slew, metric suffix)
READINGS = {"pi": ("pi", True, ""), "pi_alpha100": ("pi", False, "_pi_alpha100"), "no_pi": ("no_pi", False, "_no_pi")}
#: the per-reading metric keys (with the suffix appended).
READING_KEYS = ("rms_accel_fault_err", "rms_accel_fault_err_full", "rms_torque_fault_err", "flag_rate",
                "flag_rate_faulty", "false_flag_rate_healthy", "false_flag_rate_healthy_max", "flag_rate_expected",
                "rms_ratio_to_table", "slew_rate_bound", "alpha")


@dataclasses.dataclass
class PandaFdFe3Config:
    """Config of ``panda-fd-fe3`` (§8.4 FE3, Fig. 8.4, Table 8.2; spec-ch7-8 §3.2).

    Attributes:
        duration: simulated time T [s]. [UNSURE: not stated] 5 s (spec §3.2: all FE events ≤ 3 s).
        period: Ts of the sensors and the bank [s]. [UNSURE: not stated] 1 ms (the Panda's 1 kHz,
            keeps the ±0.5 thresholds quiet on healthy joints, P8-2). Must equal ``bank.period``.
        q_step: q* − q_ready [rad]. [UNSURE: q0, q* not given] spec §3.2 (within Table C.1 and
            the 2.175 rad/s speed limit with K_p = 31).
        kp, kd: the PD gains of y = K_p (q* − q_c) − K_d q̇_c (Sec. 8.4: 31 I, 2 I; [UNSURE]
            the OCR "31I;" could be 3).
        noise_amplitude: the position noise ν ~ U[−a, a] [rad]; 0.2° (Sec. 8.4 "white noise with
            amplitude 0.2 degrees"; [UNSURE] distribution → uniform, spec §3.2).
        velocity_noise_amplitude: the same on q̇ [rad/s]. [UNSURE: channel] 0 (spec §3.2: on q̃ only).
        noise_seed: the noise seed (the velocity sensor uses ``noise_seed + 1``).
        bank: the SOSM UIO bank (α = 100, α_r = 20 [UNSURE: F_i not given], β = 1, ±0.5 rad/s²,
            σ2 by velocity differences [UNSURE], spec §2.9 / P8-2..P8-4).
        readings: which readings to run (P8-1, module docstring): ``"pi"`` (π variant, α raised:
            the primary), ``"pi_alpha100"`` (π variant, default α), ``"no_pi"`` (no-π variant,
            default α). All three by default: A8-1 asks for both readings of the infeasible faults.
        slew_margin: the ``margin`` of :func:`raise_alpha_for_slew` (≥ 1; F_i ≥ margin max|δ̇_y,i|);
            1 (its measured default).
        window_start: the metric window starts at t_on + this [s]; 0.5 (A8-2). [UNSURE: the
            dissertation's RMS window is not stated; ``_full`` metrics are over [0, T].]
        integrator, max_step, accuracy: the plant's error-controlled Drake integrator; RK3,
            steps ≤ Ts, 1e-6 (the faults are smooth in time; the sample events bound the step).
        save_every: keep every n-th sample in timeseries.npz and the plots (metrics use all).
    """

    duration: float = 5.0
    period: float = 1e-3
    q_step: list[float] = dataclasses.field(default_factory=lambda: list(Q_STEP))
    kp: list[float] = dataclasses.field(default_factory=lambda: [31.0])
    kd: list[float] = dataclasses.field(default_factory=lambda: [2.0])
    noise_amplitude: float = math.radians(0.2)
    velocity_noise_amplitude: float = 0.0
    noise_seed: int = 7
    bank: SosmUioBankConfig = dataclasses.field(default_factory=SosmUioBankConfig)
    readings: list[str] = dataclasses.field(default_factory=lambda: list(READINGS))
    slew_margin: float = 1.0
    window_start: float = 0.5
    integrator: str = "runge_kutta3"
    max_step: float = 1e-3
    accuracy: float = 1e-6
    save_every: int = 5

    def validate(self) -> None:
        where = "PandaFdFe3Config"
        self.loop_config().validate(where)
        if not self.readings or len(set(self.readings)) != len(self.readings) or \
                any(r not in READINGS for r in self.readings):
            raise ConfigError(f"{where}.readings={self.readings!r} must list distinct values of {tuple(READINGS)}")
        if not float(self.slew_margin) >= 1.0:
            raise ConfigError(f"{where}.slew_margin={self.slew_margin!r} must be >= 1")
        check_positive(where, "window_start", self.window_start, allow_zero=True)
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")

    def loop_config(self) -> FaultDiagnosisLoopConfig:
        """The shared loop's config: this config's loop fields, no DRL estimator (δ̂_q ≡ 0)."""
        return FaultDiagnosisLoopConfig(**loop_fields(self), actor="none")

    def pd_config(self, q_ready):
        return self.loop_config().pd_config(q_ready)


def fault_profile(variant: str) -> FaultProfile:
    """δ_y(t) of FE3 (8.31) in the ``"pi"`` or ``"no_pi"`` reading (P8-1)."""
    return chapter8_fault_scenario("FE3", variant=variant).acceleration


def onset(profile: FaultProfile) -> float:
    """t_on: the earliest onset of a term with a nonzero amplitude (0 for FE3)."""
    ons = [float(t.onset) for t in profile.terms if np.any(np.asarray(t.amplitude) != 0.0)]
    return min(ons) if ons else 0.0


def bank_config(config: PandaFdFe3Config, reading: str):
    """The bank config of a reading: the config's bank, with α raised for the π-variant slew when
    the reading asks for it (:func:`raise_alpha_for_slew`)."""
    from dnnism_drake.observers.bank import raise_alpha_for_slew

    variant, raised, _ = READINGS[reading]
    if raised:
        return raise_alpha_for_slew(config.bank, fault_profile(variant), config.slew_margin, num_joints=N)
    return config.bank


def build(config: PandaFdFe3Config, variant: str, banks: dict):
    """The FE3 loop of one fault variant with one bank per entry of ``banks`` ({label: bank
    config}): :func:`~dnnism_drake.loops.fault_diagnosis.build_fault_diagnosis_loop` without the
    DRL estimator. Returns the :class:`~dnnism_drake.loops.fault_diagnosis.FaultDiagnosisLoop`."""
    from dnnism_drake.loops.fault_diagnosis import build_fault_diagnosis_loop

    return build_fault_diagnosis_loop(config.loop_config(), chapter8_fault_scenario("FE3", variant=variant),
                                      banks=banks)


def _runs(config: PandaFdFe3Config) -> dict:
    """{fault variant: [reading labels]} (readings of one variant share one simulation)."""
    out = {}
    for r in config.readings:
        out.setdefault(READINGS[r][0], []).append(r)
    return out


def simulate(config: PandaFdFe3Config, *, progress: bool = False) -> dict:
    """Runs one simulation per fault variant. Returns {"runs": {variant: {"t", "x", "q_c",
    "delta_y", "delta_tau", "banks": {reading: {signal: array}}, "wall_time_s", "failure",
    "t_end"}}, "alpha": {reading: α list}} on the sample times t_k."""
    from dnnism_drake.loops import run_simulator

    config.validate()
    out, alphas = {}, {}
    for variant, labels in _runs(config).items():
        banks = {lab: bank_config(config, lab) for lab in labels}
        alphas.update({lab: [float(a) for a in c.resolve(N)["alpha"]] for lab, c in banks.items()})
        loop = build(config, variant, banks)
        sim = loop.make_simulator()
        wall, failure = run_simulator(sim, config.duration, progress=progress, desc=f"panda-fd-fe3 ({variant})")
        r = loop.collect(sim.get_context(), wall_time_s=wall, failure=failure)
        out[variant] = {"t": r.t, "x": r.x, "q_c": r.q_c, "delta_y": r.delta_y, "delta_tau": r.delta_tau,
                        "banks": r.banks, "wall_time_s": r.wall_time_s, "failure": r.failure, "t_end": r.t_end}
    return {"runs": out, "alpha": alphas}


def _rms(e, m):
    return [float(v) for v in np.sqrt(np.mean(np.square(e[m]), axis=0))] if np.any(m) else [None] * e.shape[1]


def reading_metrics(config: PandaFdFe3Config, run: dict, reading: str, alpha) -> dict:
    """The metrics of one reading (module docstring), without the suffix."""
    variant = READINGS[reading][0]
    prof = fault_profile(variant)
    t, dy, sig = run["t"], run["delta_y"], run["banks"][reading]
    T = min(run["t_end"], config.duration)
    t0 = onset(prof) + config.window_start
    win = (t >= t0 - 1e-9) & (t <= T + 1e-9)
    err = sig["delta_y_hat"] - dy
    flags = sig["flags"]
    high = np.asarray(config.bank.resolve(N)["high"])
    low = np.asarray(config.bank.resolve(N)["low"])
    expected = ((dy > high) | (dy < low)).astype(float)
    rate = [float(v) for v in np.mean(flags[win], axis=0)] if np.any(win) else [None] * N
    rms = _rms(err, win)
    m = {"rms_accel_fault_err": rms, "rms_accel_fault_err_full": _rms(err, np.ones(t.size, bool)),
         "rms_torque_fault_err": _rms(sig["delta_tau_hat"] - run["delta_tau"], win),
         "flag_rate": rate,
         "flag_rate_faulty": [rate[j - 1] for j in FAULTY],
         "false_flag_rate_healthy": [rate[j - 1] for j in HEALTHY],
         "flag_rate_expected": [float(v) for v in np.mean(expected[win], axis=0)] if np.any(win) else [None] * N,
         "slew_rate_bound": [float(v) for v in prof.rate_bound()],
         "alpha": list(alpha)}
    healthy = [v for v in m["false_flag_rate_healthy"] if v is not None]
    m["false_flag_rate_healthy_max"] = max(healthy) if healthy else None
    m["rms_ratio_to_table"] = [None if rms[j - 1] is None else rms[j - 1] / TABLE_8_2[j] for j in FAULTY]
    return m


def run_metrics(config: PandaFdFe3Config, r: dict) -> dict:
    """All metrics: per reading with its suffix, the table, the run bookkeeping."""
    m = {"faulty_joints": list(FAULTY), "healthy_joints": list(HEALTHY),
         "table_8_2_rms": [TABLE_8_2[j] for j in FAULTY]}
    for reading in config.readings:
        run = r["runs"][READINGS[reading][0]]
        sfx = READINGS[reading][2]
        for k, v in reading_metrics(config, run, reading, r["alpha"][reading]).items():
            m[f"{k}{sfx}"] = v
    runs = r["runs"].values()
    m["window"] = [onset(fault_profile("pi")) + config.window_start, float(config.duration)]
    m["wall_time_s"] = float(sum(x["wall_time_s"] for x in runs))
    m["wall_time_s_per_variant"] = {v: float(x["wall_time_s"]) for v, x in r["runs"].items()}
    m["steps"] = int(max(x["t"].size for x in runs))
    fails = [f"{v}: {x['failure']}" for v, x in r["runs"].items() if x["failure"]]
    m["failure"] = "; ".join(fails) if fails else None
    return m


def check_targets(m: dict) -> dict:
    """A8-1 and A8-2 of spec §4.2 (True / False; None when a reading was not run or the window
    was not reached).

    * ``A8-1_feasible``: π variant, the joints whose fault is slew-feasible with the default α
      (max|δ̇_y,i| < α = 100: joints 1, 4), RMS ≤ 2× Table 8.2 (primary reading; α is not
      raised on them, so it equals ``_pi_alpha100`` there).
    * ``A8-1a``: the infeasible π joints (3, 6) with α raised: RMS ≤ 1.5 rad/s².
    * ``A8-1b``: the no-π variant, every faulty joint RMS ≤ 2× Table 8.2.
    * ``A8-1``: ``A8-1_feasible`` and (``A8-1a`` or ``A8-1b``).
    * ``A8-2<sfx>``: healthy flags off on ≥ 99 % of the window samples and faulty flags on on
      ≥ 50 %, per reading.
    """
    out = {}
    rms, rate = m.get("rms_accel_fault_err"), m.get("slew_rate_bound")
    base_alpha = m.get("alpha_pi_alpha100") or [100.0] * N
    if rms is not None and None not in rms:
        feas = [j for j in FAULTY if rate[j - 1] < base_alpha[j - 1]]
        infeas = [j for j in FAULTY if j not in feas]
        out["A8-1_feasible_joints"] = feas
        out["A8-1_feasible"] = bool(all(rms[j - 1] <= 2.0 * TABLE_8_2[j] for j in feas))
        out["A8-1a"] = bool(all(rms[j - 1] <= 1.5 for j in infeas))
    else:
        out["A8-1_feasible"] = out["A8-1a"] = None
    nopi = m.get("rms_accel_fault_err_no_pi")
    out["A8-1b"] = None if nopi is None or None in nopi else bool(
        all(nopi[j - 1] <= 2.0 * TABLE_8_2[j] for j in FAULTY))
    alt = [v for v in (out["A8-1a"], out["A8-1b"]) if v is not None]
    out["A8-1"] = None if out["A8-1_feasible"] is None or not alt else bool(out["A8-1_feasible"] and any(alt))
    for sfx in ("", "_pi_alpha100", "_no_pi"):
        h, f = m.get(f"false_flag_rate_healthy{sfx}"), m.get(f"flag_rate_faulty{sfx}")
        if h is None or None in h or None in f:
            continue
        out[f"A8-2{sfx}"] = bool(max(h) <= 0.01 and min(f) >= 0.5)
    return out


def plot_run(config: PandaFdFe3Config, r: dict, results) -> None:
    """Figures mirroring Fig. 8.4: δ_y and δ̂_y on every joint (one figure per fault variant),
    and the flags f_a."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    style = {"pi": {}, "pi_alpha100": {"ls": "--", "alpha": 0.7}, "no_pi": {}}
    for variant, run in r["runs"].items():
        t = run["t"][::k]
        panels = []
        for j in range(N):
            series = [{"y": run["delta_y"][::k, j], "label": "δ_y", "lw": 1.2}]
            series += [{"y": s["delta_y_hat"][::k, j], "label": f"δ̂_y ({lab})", **style[lab]}
                       for lab, s in run["banks"].items()]
            panels.append({"name": f"joint {j + 1}", "unit": "rad/s²", "series": series, "ref": [-0.5, 0.5]})
        fig = P.time_series_grid(t, panels, title=f"FE3 ({variant}): acceleration faults and SOSM-UIO estimates "
                                                  "(cf. Fig. 8.4)", row_height=1.3)
        results.save_figure(fig, f"fig8_4_{variant}")
        panels = [{"name": f"f_a,{j + 1}", "series": [{"y": s["flags"][::k, j] + 0.05 * i, "label": lab}
                                                       for i, (lab, s) in enumerate(run["banks"].items())]}
                  for j in range(N)]
        fig = P.time_series_grid(t, panels, title=f"FE3 ({variant}): isolation flags (8.29)", row_height=0.9)
        results.save_figure(fig, f"flags_{variant}")


def save_run(config: PandaFdFe3Config, r: dict, results) -> None:
    k = int(config.save_every)
    arrays = {}
    for variant, run in r["runs"].items():
        for name in ("t", "x", "q_c", "delta_y", "delta_tau"):
            arrays[f"{name}_{variant}"] = run[name][::k]
        for lab, s in run["banks"].items():
            arrays.update({f"{nm}_{lab}": a[::k] for nm, a in s.items()})
    results.save_timeseries("timeseries", **arrays)


def run(config: PandaFdFe3Config, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz and the plots; returns the metrics."""
    r = simulate(config, progress=progress)
    save_run(config, r, results)
    plot_run(config, r, results)
    m = run_metrics(config, r)
    m["targets"] = check_targets(m)
    return m


def summarize(m: dict) -> list:
    """Our RMS beside Table 8.2 per faulty joint and reading, the flag rates (A8-1, A8-2)."""
    rows = []
    for sfx, what in (("", "π, α raised"), ("_pi_alpha100", "π, α = 100"), ("_no_pi", "no-π, α = 100")):
        rms = m.get(f"rms_accel_fault_err{sfx}")
        if rms is None:
            continue
        for j in FAULTY:
            rows.append(summary_row(f"RMS(δ̂_y − δ_y) joint {j} ({what})", rms[j - 1],
                                    f"Table 8.2: {TABLE_8_2[j]}"))
        rows.append(summary_row(f"max false flag rate, healthy joints ({what})",
                                m[f"false_flag_rate_healthy_max{sfx}"], at_most=0.01))
        f = m[f"flag_rate_faulty{sfx}"]
        rows.append(summary_row(f"min flag rate, faulty joints ({what})", None if None in f else min(f),
                                at_least=0.5))
    for key in ("A8-1", "A8-1a", "A8-1b"):
        if key in m.get("targets", {}):
            rows.append(summary_row(key, None, "spec §4.2", m["targets"][key]))
    return rows


EXPERIMENT = Experiment(
    name="panda-fd-fe3",
    summary="§8.4 / Fig. 8.4 / Table 8.2: FE3 acceleration faults on Panda joints 1, 3, 4, 6, bank of SOSM UIOs "
            "(π with α raised, π with α = 100, no-π), 5 s at 1 ms",
    config_type=PandaFdFe3Config,
    run=run,
    summarize=summarize,
)
