"""``duffing-uio``: fault estimation with the ISM / DNN-ISM unknown-input observers (§7.4, Fig. 7.2).

spec-ch7-8 §3.1: the Duffing oscillator (2.3) (eta_d = 1, B = 1, x(0) = 0) under the PI
controller u = -3 (x1 - 1.5) - 3 x2 - 2 int (x1 - 1.5) dt [UNSURE gains], with the actuator
fault Delta u(t) = 0.1 sin(2 pi t) + 0.05 cos(pi t) on [0, 15) s and 0.1 sin(2 pi t) after
(:func:`~dnnism_drake.faults.chapter7_actuator_fault`), entering with u (x2' = f2 + B (u +
Delta u)). Observers (:class:`~dnnism_drake.observers.UnknownInputObserver`, Ts = 1e-4,
C1 = C2 = 1, v_n = [2 2] e + [0.5 0.5] int e, rho = 0.175, mu = 0.01):

* S7a, the model-based ISM-UIO (f2 known; the companion run of spec §3.1, a test oracle);
* S7b, the DNN-ISM UIO (2 x 16 tanh, Gamma = 10, N(0, 0.3^2) init with a fixed seed, V_bar = 50),
  once per reading of (7.8): A (``dnn_at_x``), B (``dnn_at_xhat``), D (``zero``).

All observers run in ONE diagram on the same plant, control and fault (they do not act on
the plant), so the three DNN readings see identical inputs: T7-6 (sigma and v_eq_hat equal
across A/B/D to round-off) is then a property of the observer alone. Each observer gets u
BEFORE the fault injector (the observer uses u, not u + Delta u).

Diagram::

    PI ──u──► ActuatorFaultInjector(Δu) ──u+Δu──► DuffingPlant ──x──┬──► PI
     └────────u─────────────────────────────────────────────────────┼──► uio_model, uio_A, uio_B, uio_D (u)
                                                                      └──► uio_* (x)

Timing: the PI controller is Drake's ``PidController`` (kp = 3, ki = 2, kd = 3 on [x1, x2]
against [x1*, 0]); its integral is a continuous state integrated with the plant, and its output
u = -kp e1 - kd x2 - ki int e1 is a feedthrough of the plant state, so the observers read at t_k
the control the plant receives at t_k (a held u would reach the observers one sample late).
The plant is integrated with fixed-step runge_kutta2 at Ts (every sample an integration point).

Metrics (spec §4.1, targets T7-1..T7-6): ``rms_fault_err_model_1_20`` (RMS(Delta u_hat -
Delta u) on [1, 20] s, model-based), ``max_abs_sigma_model`` (whole run); per reading suffix
``_A``, ``_B``, ``_D``: ``max_abs_sigma_5_20``, ``corr_fault_5_20``, ``rms_fault_err_5_20``,
``rms_state_err_5_20`` (RMS ||x - x_hat||); ``max_diff_sigma_ABD``, ``max_diff_veq_ABD``
(T7-6); ``t1``: the time after which |sigma| of reading A stays below varsigma = 1e-3 for the
rest of the run (the sample after the last one with |sigma| >= varsigma; 0 if it never
reaches varsigma; None if it is still above at the end) and ``t1_trigger``: the window
trigger of spec §2.5 (first t >= t_min = 1 s with |sigma| < varsigma on all of [t - W, t],
W = 1 s; what ``gain_adaptation`` would use); ``wall_time_s``. Windows are closed, [a, b],
clipped to the run (None when the run does not reach a). Delta u_hat is the logged
``fault_hat`` (= v_eq_hat, B = 1) at t_k, compared with Delta u(t_k).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.experiments import Experiment
from dnnism_drake.experiments.registry import summary_row
from dnnism_drake.faults.profiles import FaultProfile, chapter7_actuator_fault
from dnnism_drake.observers.uio_math import OBSERVER_DRIFTS, UioConfig, duffing_model, duffing_uio_config
from dnnism_drake.plants.duffing import DuffingConfig, duffing_f2

#: metric suffix of each reading of (7.8).
READING_SUFFIX = {"dnn_at_x": "_A", "dnn_at_xhat": "_B", "zero": "_D"}
#: per-reading metric keys (with the suffix appended).
READING_KEYS = ("max_abs_sigma_5_20", "corr_fault_5_20", "rms_fault_err_5_20", "rms_state_err_5_20")
#: the observer signals logged at every sample.
LOGGED = ("x_hat", "sigma", "v_r", "v_eq_hat", "fault_hat", "phi_hat")


@dataclasses.dataclass
class DuffingUioConfig:
    """Config of ``duffing-uio`` (§7.4, Fig. 7.2; spec-ch7-8 §3.1).

    Attributes:
        duration: simulated time [s] (20 in §7.4).
        plant: the Duffing parameters; eta_d = 1 [UNSURE: not restated in §7.4]; x(0) = [0, 0]
            [UNSURE: not given].
        x1_ref: the set point x1* (x* = [1.5, 0] in §7.4).
        pi_kp, pi_kd, pi_ki: the PI gains of u = -kp (x1 - x1*) - kd x2 - ki int (x1 - x1*)
            [UNSURE: "simple PI controller", gains not given; 3, 3, 2 work in the spec's quick check];
            Drake's ``PidController`` on [x1, x2] against [x1*, 0] (its integral is a continuous
            state, integrated with the plant).
        fault: the actuator fault Delta u(t) (§7.4; :func:`chapter7_actuator_fault`); every
            term must start inside the run.
        model_based: the S7a observer (f2 known), :func:`duffing_uio_config` ("known").
        dnn: the S7b observer, :func:`duffing_uio_config` ("dnn"); its ``observer_drift`` is
            replaced by each entry of ``readings``.
        readings: the readings of (7.8) to run (P7-1): ``dnn_at_x`` (A), ``dnn_at_xhat`` (B),
            ``zero`` (D); all three by default (T7-5, T7-6).
        run_model_based: also run S7a (T7-1).
        integrator, max_step, fixed_step: the plant's Drake integrator (runge_kutta2 at Ts,
            fixed step, as ``duffing-dnn-ism``).
        save_every: keep every n-th sample in timeseries.npz and the plots (metrics use all).
    """

    duration: float = 20.0
    plant: DuffingConfig = dataclasses.field(default_factory=DuffingConfig)
    x1_ref: float = 1.5
    pi_kp: float = 3.0
    pi_kd: float = 3.0
    pi_ki: float = 2.0
    fault: FaultProfile = dataclasses.field(default_factory=chapter7_actuator_fault)
    model_based: UioConfig = dataclasses.field(default_factory=lambda: duffing_uio_config("known"))
    dnn: UioConfig = dataclasses.field(default_factory=lambda: duffing_uio_config("dnn"))
    readings: list[str] = dataclasses.field(default_factory=lambda: list(OBSERVER_DRIFTS))
    run_model_based: bool = True
    integrator: str = "runge_kutta2"
    max_step: float = 1e-4
    fixed_step: bool = True
    save_every: int = 10

    def validate(self) -> None:
        where = "DuffingUioConfig"
        check_positive(where, "duration", self.duration)
        self.plant.validate()
        for name in ("x1_ref", "pi_kp", "pi_kd", "pi_ki"):
            if not math.isfinite(float(getattr(self, name))):
                raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be finite")
        self.fault.validate(f"{where}.fault")
        if self.fault.size not in (0, 1):
            raise ConfigError(f"{where}.fault has {self.fault.size} channels; the Duffing plant has m = 1")
        self.fault.check_within(self.duration, f"{where}.fault")
        for name in ("model_based", "dnn"):
            cfg = getattr(self, name)
            cfg.validate(f"{where}.{name}")
            if cfg.num_states not in (0, 2) or cfg.num_inputs not in (0, 1):
                raise ConfigError(f"{where}.{name}: num_states={cfg.num_states!r}, num_inputs={cfg.num_inputs!r}; "
                                  "the Duffing plant has n = 2, m = 1")
        if self.model_based.model != "known" or self.dnn.model != "dnn":
            raise ConfigError(f"{where}: model_based.model={self.model_based.model!r} must be 'known' and "
                              f"dnn.model={self.dnn.model!r} must be 'dnn'")
        if self.model_based.period != self.dnn.period:
            raise ConfigError(f"{where}: model_based.period={self.model_based.period!r} and dnn.period="
                              f"{self.dnn.period!r} must be equal (one sample grid)")
        if not self.readings or len(set(self.readings)) != len(self.readings) or \
                any(r not in OBSERVER_DRIFTS for r in self.readings):
            raise ConfigError(f"{where}.readings={self.readings!r} must list distinct values of {OBSERVER_DRIFTS}")
        check_positive(where, "max_step", self.max_step)
        if self.max_step > self.dnn.period * (1 + 1e-12):
            raise ConfigError(f"{where}.max_step={self.max_step!r} must be <= the observer period {self.dnn.period!r}")
        from pydrake.systems.analysis import GetIntegrationSchemes

        if self.integrator not in GetIntegrationSchemes():
            raise ConfigError(f"{where}.integrator={self.integrator!r}; allowed: {GetIntegrationSchemes()}")
        if int(self.save_every) != self.save_every or self.save_every < 1:
            raise ConfigError(f"{where}.save_every={self.save_every!r} must be an integer >= 1")


def _observers(config: DuffingUioConfig) -> list[tuple[str, UioConfig, bool]]:
    """(label, config, f2 known) of each observer: "model" and one per reading (A, B, D)."""
    out = [("model", config.model_based, True)] if config.run_model_based else []
    for r in config.readings:
        out.append((READING_SUFFIX[r][1:], dataclasses.replace(config.dnn, observer_drift=r), False))
    return out


def build(config: DuffingUioConfig):
    """The Diagram; returns (diagram, plant, observers {label: system}, loggers)."""
    from pydrake.systems.controllers import PidController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, MatrixGain

    from dnnism_drake.faults import ActuatorFaultInjector
    from dnnism_drake.loops import log_sampled_output
    from dnnism_drake.observers.uio import UnknownInputObserver, connect_uio
    from dnnism_drake.plants.duffing import DuffingPlant

    Ts = float(config.dnn.period)
    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DuffingPlant(config.plant))
    # the "simple PI controller" of §7.4: Drake's PidController on x = [x1, x2] against [x1*, 0]
    ctrl = b.AddNamedSystem("pi_controller", PidController(kp=[config.pi_kp], ki=[config.pi_ki], kd=[config.pi_kd]))
    ref = b.AddNamedSystem("x_ref", ConstantVectorSource(np.array([config.x1_ref, 0.0])))
    inj = b.AddNamedSystem("actuator_fault", ActuatorFaultInjector(config.fault, size=1))
    b.Connect(plant.GetOutputPort("x"), ctrl.get_input_port_estimated_state())
    b.Connect(ref.get_output_port(), ctrl.get_input_port_desired_state())
    u_port = ctrl.get_output_port_control()
    b.Connect(u_port, inj.GetInputPort("u_cmd"))
    b.Connect(inj.GetOutputPort("u_applied"), plant.GetInputPort("u"))
    loggers = {"x": LogVectorOutput(plant.GetOutputPort("x"), b, Ts),
               "fault": LogVectorOutput(inj.GetOutputPort("fault"), b, Ts),
               "u": LogVectorOutput(u_port, b, Ts)}
    observers = {}
    eta = config.plant.eta_d
    for label, cfg, known in _observers(config):
        uio = b.AddNamedSystem(f"uio_{label}", UnknownInputObserver(cfg, duffing_model(eta, known_f2=known),
                                                                    name=f"uio_{label}"))
        connect_uio(b, uio, state_port=plant.GetOutputPort("x"), control_port=u_port)
        slices = uio.signal_slices()
        rows = [i for nm in LOGGED for i in range(slices[nm].start, slices[nm].stop)]
        D = np.zeros((len(rows), uio.core.layout.num_signals))
        D[np.arange(len(rows)), rows] = 1.0
        sel = b.AddNamedSystem(f"sel_{label}", MatrixGain(D))
        b.Connect(uio.GetOutputPort("signals"), sel.get_input_port())
        cols, c = {}, 0
        for nm in LOGGED:
            k = slices[nm].stop - slices[nm].start
            cols[nm] = slice(c, c + k)
            c += k
        loggers[label] = log_sampled_output(b, sel.get_output_port(), Ts, columns=cols, name=f"log_{label}")
        observers[label] = uio
    return b.Build(), plant, observers, loggers


def simulate(config: DuffingUioConfig, *, progress: bool = False) -> dict:
    """Runs the diagram; returns {"t", "x", "u", "fault", "obs": {label: {signal: array}},
    "wall_time_s", "failure", "t_end", "weights": {label: theta(T)}} on the sample times t_k."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    from dnnism_drake.loops import run_simulator

    config.validate()
    diagram, plant, observers, loggers = build(config)
    sim = Simulator(diagram)
    integ = ResetIntegratorFromFlags(sim, config.integrator, config.max_step)
    if config.fixed_step:
        integ.set_fixed_step_mode(True)
    ctx = sim.get_mutable_context()
    wall, failure = run_simulator(sim, config.duration, progress=progress, desc="duffing-uio")

    def raw(name):
        lg = loggers[name].FindLog(ctx)
        return lg.sample_times().copy(), lg.data().T.copy()

    tx, x = raw("x")
    _, fault = raw("fault")
    _, u = raw("u")
    obs, n = {}, tx.size
    for label in observers:
        tk, sig = loggers[label].read(ctx)
        obs[label] = sig
        n = min(n, tk.size)
    # the observers' samples t_k (re-timed) are the first n plant samples; the last update is never logged
    out = {"t": tx[:n], "x": x[:n], "u": u[:n], "fault": fault[:n],
           "obs": {k: {nm: a[:n] for nm, a in v.items()} for k, v in obs.items()},
           "wall_time_s": wall, "failure": failure, "t_end": ctx.get_time(),
           "weights": {k: uio.get_weights(ctx) for k, uio in observers.items()}}
    return out


def _mask(t, a, b, t_end):
    b = min(b, t_end)
    if t.size == 0 or a > b:
        return None
    m = (t >= a - 1e-9) & (t <= b + 1e-9)
    return m if np.any(m) else None


def _rms(y, m):
    return None if m is None else float(np.sqrt(np.mean(np.sum(np.atleast_2d(y.T).T[m] ** 2, axis=1))))


def _max_abs(y, m):
    return None if m is None else float(np.max(np.abs(y[m])))


def settle_time(t, y, threshold: float):
    """The time after which |y| stays below ``threshold`` until the end: the sample after the
    last one with |y| >= threshold (t[0] if there is none; None if the last sample is above)."""
    above = np.flatnonzero(np.abs(np.asarray(y)).reshape(len(t), -1).max(axis=1) >= threshold)
    if above.size == 0:
        return float(t[0]) if len(t) else None
    k = int(above[-1])
    return None if k + 1 >= len(t) else float(t[k + 1])


def trigger_time(t, y, threshold: float, t_min: float, window: float):
    """The window trigger of spec §2.5 on a log (the rule of
    :func:`~dnnism_drake.control.gains_math.supervisor_step`): the first sample t_k with
    t_k - t_0 >= t_min and |y| < threshold on every sample of the current run, which started at
    least ``window`` seconds before t_k. None if it never fires."""
    t = np.asarray(t, dtype=float)
    below = np.abs(np.asarray(y)).reshape(t.size, -1).max(axis=1) < threshold
    idx = np.arange(t.size)
    start = np.maximum.accumulate(np.where(~below, idx, -1)) + 1
    start = np.minimum(start, t.size - 1)
    ok = below & (t - t[start] >= window - 1e-9) & (t - t[0] >= t_min - 1e-9)
    k = np.flatnonzero(ok)
    return float(t[k[0]]) if k.size else None


def run_metrics(config: DuffingUioConfig, r: dict) -> dict:
    """The T7-1..T7-6 figures of merit (spec §4.1) of one simulation (see the module docstring)."""
    t, T = r["t"], min(r["t_end"], config.duration)
    du = r["fault"][:, 0]
    m = {"steps": int(t.size), "t_end": r["t_end"], "failure": r["failure"], "wall_time_s": r["wall_time_s"]}
    if "model" in r["obs"]:
        o = r["obs"]["model"]
        m["rms_fault_err_model_1_20"] = _rms(o["fault_hat"][:, 0] - du, _mask(t, 1.0, 20.0, T))
        m["max_abs_sigma_model"] = _max_abs(o["sigma"][:, 0], _mask(t, 0.0, 20.0, T))
        m["rms_fault_err_model_5_20"] = _rms(o["fault_hat"][:, 0] - du, _mask(t, 5.0, 20.0, T))
        m["rms_state_err_model_5_20"] = _rms(r["x"] - o["x_hat"], _mask(t, 5.0, 20.0, T))
    w = _mask(t, 5.0, 20.0, T)
    for reading in config.readings:
        sfx = READING_SUFFIX[reading]
        o = r["obs"][sfx[1:]]
        err = o["fault_hat"][:, 0] - du
        m[f"max_abs_sigma_5_20{sfx}"] = _max_abs(o["sigma"][:, 0], w)
        m[f"corr_fault_5_20{sfx}"] = None if w is None else float(np.corrcoef(o["fault_hat"][w, 0], du[w])[0, 1])
        m[f"rms_fault_err_5_20{sfx}"] = _rms(err, w)
        m[f"mean_fault_err_5_20{sfx}"] = None if w is None else float(np.mean(err[w]))
        m[f"rms_state_err_5_20{sfx}"] = _rms(r["x"] - o["x_hat"], w)
        m[f"max_abs_sigma_0_5{sfx}"] = _max_abs(o["sigma"][:, 0], _mask(t, 0.0, 5.0, T))
        # DNN error along the trajectory, f2(x) - Phi_hat(x) (the bias of (7.15))
        f2 = np.array([duffing_f2(xk, config.plant.eta_d) for xk in r["x"][w]]) if w is not None else None
        m[f"rms_dnn_err_5_20{sfx}"] = None if w is None else float(np.sqrt(np.mean((f2 - o["phi_hat"][w, 0]) ** 2)))
    labels = [READING_SUFFIX[rd][1:] for rd in config.readings]
    if len(labels) > 1:
        ref = r["obs"][labels[0]]
        m["max_diff_sigma_ABD"] = max(float(np.max(np.abs(r["obs"][k]["sigma"] - ref["sigma"]))) for k in labels[1:])
        m["max_diff_veq_ABD"] = max(float(np.max(np.abs(r["obs"][k]["v_eq_hat"] - ref["v_eq_hat"])))
                                    for k in labels[1:])
        m["max_diff_weights_ABD"] = max(float(np.max(np.abs(r["weights"][k] - r["weights"][labels[0]])))
                                        for k in labels[1:])
    if labels:
        sig = r["obs"][labels[0]]["sigma"][:, 0]
        vs, tmin, win = config.dnn.varsigma, config.dnn.t_min, config.dnn.window
        m["t1"] = settle_time(t, sig, vs) if t.size else None
        m["t1_trigger"] = trigger_time(t, sig, vs, tmin, win) if t.size else None
    return m


def check_targets(m: dict) -> dict:
    """T7-1..T7-6 of spec §4.1 (True / False, None when not measured). T7-5 for D is expected
    to fail (it documents the ambiguity of (7.8)) and is reported as ``T7-5_D``."""

    def le(key, lim):
        v = m.get(key)
        return None if v is None else bool(v <= lim)

    out = {"T7-1": None if m.get("rms_fault_err_model_1_20") is None else
           bool(m["rms_fault_err_model_1_20"] <= 0.015 and m["max_abs_sigma_model"] <= 1e-3)}
    for sfx in ("_A", "_B", "_D"):
        out[f"T7-2{sfx}"] = le(f"max_abs_sigma_5_20{sfx}", 1e-2)
        v = m.get(f"corr_fault_5_20{sfx}")
        out[f"T7-3{sfx}"] = None if v is None else bool(v >= 0.9)
        out[f"T7-4{sfx}"] = le(f"rms_fault_err_5_20{sfx}", 0.10)
        out[f"T7-5{sfx}"] = le(f"rms_state_err_5_20{sfx}", 1e-2)
    d = m.get("max_diff_sigma_ABD")
    out["T7-6"] = None if d is None else bool(d <= 1e-10 and m["max_diff_veq_ABD"] <= 1e-10)
    return out


def plot_run(config: DuffingUioConfig, r: dict, results) -> None:
    """Figures mirroring Fig. 7.2: states and x_hat, sigma, Delta u vs v_eq_hat; |sigma| (log)."""
    from dnnism_drake.analysis import plots as P

    k = int(config.save_every)
    t = r["t"][::k]
    x = r["x"][::k]
    obs = {lab: {nm: a[::k] for nm, a in o.items()} for lab, o in r["obs"].items()}
    du = r["fault"][::k, 0]
    style = {"model": {"ls": ":"}, "A": {}, "B": {"ls": "--"}, "D": {"ls": "-.", "alpha": 0.7}}
    panels = []
    for i in range(2):
        series = [{"y": x[:, i], "label": f"x_{i + 1}", "lw": 1.2}]
        series += [{"y": o["x_hat"][:, i], "label": f"x̂_{i + 1} ({lab})", **style.get(lab, {})}
                   for lab, o in obs.items()]
        panels.append({"name": f"x_{i + 1}", "series": series})
    dnn_labels = [lab for lab in obs if lab != "model"]
    if dnn_labels:
        panels.append({"name": "σ", "series": [{"y": obs[dnn_labels[0]]["sigma"][:, 0],
                                                "label": f"σ (DNN, {dnn_labels[0]})"}]})
    series = [{"y": du, "label": "Δu", "lw": 1.2}]
    series += [{"y": o["v_eq_hat"][:, 0], "label": f"v̂_eq ({lab})", **style.get(lab, {})} for lab, o in obs.items()
               if lab in ("model", *dnn_labels[:1])]
    panels.append({"name": "Δu, v̂_eq", "series": series})
    fig = P.time_series_grid(t, panels, title="ISM / DNN-ISM UIO on the Duffing oscillator (cf. Fig. 7.2)")
    results.save_figure(fig, "fig7_2")
    fig, (ax,) = P.figure_grid(1, title="|σ| of each observer and the threshold ς")
    for lab, o in obs.items():
        ax.semilogy(t, np.maximum(np.abs(o["sigma"][:, 0]), 1e-12), lw=0.5, label=lab)
    P.reference_line(ax, config.dnn.varsigma, label="ς")
    P.label_axes(ax, "|σ|", None, xlabel=True)
    results.save_figure(P.finish(fig, [ax]), "sigma_log")
    if dnn_labels:
        f2 = np.array([duffing_f2(xk, config.plant.eta_d) for xk in x])
        fig = P.time_series_grid(t, [{"name": "f2(x), Φ̂(x)", "series": [
            {"y": f2, "label": "f2(x)", "lw": 1.2}, {"y": obs[dnn_labels[0]]["phi_hat"][:, 0], "label": "Φ̂(x)"}]}],
            title="DNN drift estimate at the plant state")
        results.save_figure(fig, "dnn_estimate")


def save_run(config: DuffingUioConfig, r: dict, results) -> None:
    k = int(config.save_every)
    arrays = {"t": r["t"][::k], "x": r["x"][::k], "u": r["u"][::k], "fault": r["fault"][::k]}
    for lab, o in r["obs"].items():
        arrays.update({f"{nm}_{lab}": a[::k] for nm, a in o.items()})
    results.save_timeseries("timeseries", **arrays)


def run(config: DuffingUioConfig, results, progress: bool = True) -> dict:
    """Runs the experiment; writes timeseries.npz and the plots; returns the metrics."""
    r = simulate(config, progress=progress)
    save_run(config, r, results)
    plot_run(config, r, results)
    m = run_metrics(config, r)
    m["targets"] = check_targets(m)
    return m


def summarize(m: dict) -> list:
    """The headline figures (T7-1..T7-6 of spec §4.1)."""
    rows = []
    if "rms_fault_err_model_1_20" in m:
        rows += [summary_row("RMS(Δû − Δu) [1, 20] s, model-based", m["rms_fault_err_model_1_20"], at_most=0.015),
                 summary_row("max |σ|, model-based", m["max_abs_sigma_model"], at_most=1e-3)]
    for sfx in ("_A", "_B", "_D"):
        if f"max_abs_sigma_5_20{sfx}" not in m:
            continue
        rows += [summary_row(f"max |σ| [5, 20] s, DNN {sfx[1:]}", m[f"max_abs_sigma_5_20{sfx}"], at_most=1e-2),
                 summary_row(f"corr(v̂_eq, Δu) [5, 20] s, DNN {sfx[1:]}", m[f"corr_fault_5_20{sfx}"], at_least=0.9),
                 summary_row(f"RMS(v̂_eq − Δu) [5, 20] s, DNN {sfx[1:]}", m[f"rms_fault_err_5_20{sfx}"],
                             at_most=0.10)]
        if sfx == "_D":
            rows.append(summary_row("RMS ‖x − x̂‖ [5, 20] s, DNN D", m[f"rms_state_err_5_20{sfx}"],
                                    "> 1e-2 expected (x̂1 frozen, P7-1)"))
        else:
            rows.append(summary_row(f"RMS ‖x − x̂‖ [5, 20] s, DNN {sfx[1:]}", m[f"rms_state_err_5_20{sfx}"],
                                    at_most=1e-2))
    if "max_diff_sigma_ABD" in m:
        rows.append(summary_row("max |σ_A − σ_B,D| (T7-6)", m["max_diff_sigma_ABD"], at_most=1e-10))
    return rows


EXPERIMENT = Experiment(
    name="duffing-uio",
    summary="§7.4 / Fig. 7.2: ISM and DNN-ISM unknown-input observers (readings A, B, D of (7.8)) estimating "
            "an actuator fault on the Duffing oscillator, 20 s at 1e-4 s",
    config_type=DuffingUioConfig,
    run=run,
    summarize=summarize,
)
