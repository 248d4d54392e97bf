"""Additive fault signals δ(t) of Ch. 7-8, pure numpy (never imports pydrake).

A :class:`FaultProfile` is a sum of :class:`FaultTerm` s, each vector-valued (one amplitude
per channel) and active on a window [onset, end):

* ``"step"``: δ(t) = A on [onset, end) (the constant sensor faults of FE2, FE4, FE5);
* ``"ramp"``: δ(t) = A (t − onset) on [onset, end) (A is the slope per second; a drift fault);
* ``"sinusoid"``: δ(t) = A sin(ω t + φ) on [onset, end), in ABSOLUTE time t, like the
  dissertation's Δu(t) = 0.1 sin(2πt) + 0.05 cos(πt) (Sec. 7.4) and δ_y,i = A_i sin(ω_i t)
  "starting at t_on" (Sec. 8.4, (8.31)); ``relative_time=True`` uses t − onset instead.

Outside [onset, end) a term is zero. Presets: :func:`chapter7_actuator_fault` (Sec. 7.4) and
:func:`chapter8_fault_scenario` (the fault events FE1..FE5 of Table 8.1, spec-ch7-8 §3.2).

The dataclasses are loadable with ``pydrake.common.yaml`` (lists, not tuples).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError

FAULT_KINDS = ("step", "ramp", "sinusoid")


@dataclasses.dataclass
class FaultTerm:
    """One additive fault term, active on [onset, end).

    Attributes:
        kind: ``"step"`` (A), ``"ramp"`` (A (t − onset)) or ``"sinusoid"`` (A sin(ω t + φ)).
        amplitude: A, one entry per channel (for a ramp: the slope per second).
        frequency: ω [rad/s] of a sinusoid (ignored otherwise).
        phase: φ [rad] of a sinusoid (a cosine is φ = π/2).
        onset: the time the term starts [s].
        end: the time the term stops [s] (exclusive; ``inf`` = never).
        relative_time: a sinusoid uses t − onset instead of t. Default False: the
            dissertation writes its faults in absolute time (Sec. 7.4, (8.31)).
    """

    kind: str = "step"
    amplitude: list[float] = dataclasses.field(default_factory=list)
    frequency: float = 0.0
    phase: float = 0.0
    onset: float = 0.0
    end: float = math.inf
    relative_time: bool = False

    def active(self, t: float) -> bool:
        """Whether t is in [onset, end)."""
        return self.onset <= t < self.end

    def value(self, t: float) -> np.ndarray:
        """δ_term(t) (zero outside [onset, end))."""
        a = np.asarray(self.amplitude, dtype=float)
        if not self.active(t):
            return np.zeros(a.size)
        if self.kind == "step":
            return a.copy()
        if self.kind == "ramp":
            return a * (t - self.onset)
        tau = t - self.onset if self.relative_time else t
        return a * math.sin(self.frequency * tau + self.phase)

    def bound(self) -> float:
        """sup_t ‖δ_term(t)‖ (exact for steps and ramps, ≥ for sinusoids)."""
        norm = float(np.linalg.norm(np.asarray(self.amplitude, dtype=float)))
        if self.kind == "ramp":
            return 0.0 if norm == 0.0 else norm * (self.end - self.onset)
        return norm

    def validate(self, where: str = "FaultTerm") -> None:
        if self.kind not in FAULT_KINDS:
            raise ConfigError(f"{where}.kind={self.kind!r}; allowed: {FAULT_KINDS}")
        a = np.asarray(self.amplitude, dtype=float)
        if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}.amplitude={self.amplitude!r} must be a non-empty list of finite numbers "
                              "(one per channel)")
        for name in ("frequency", "phase", "onset"):
            if not math.isfinite(float(getattr(self, name))):
                raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be finite")
        if math.isnan(float(self.end)) or not float(self.onset) < float(self.end):
            raise ConfigError(f"{where}: onset={self.onset!r} and end={self.end!r}; need onset < end "
                              "(end may be inf)")


@dataclasses.dataclass
class FaultProfile:
    """δ(t) = Σ_terms δ_term(t) ∈ R^size (an additive actuator or sensor fault).

    Attributes:
        terms: the fault terms; all have the same number of channels. No terms = no fault
            (then the size is 0 and the blocks take their size from their own argument).
    """

    terms: list[FaultTerm] = dataclasses.field(default_factory=list)

    @property
    def size(self) -> int:
        """The number of channels (0 for an empty profile)."""
        return len(self.terms[0].amplitude) if self.terms else 0

    def value(self, t: float) -> np.ndarray:
        """δ(t), shape (size,)."""
        out = np.zeros(self.size)
        for term in self.terms:
            if term.active(t):
                out += term.value(t)
        return out

    def values(self, times) -> np.ndarray:
        """δ at each time, shape (len(times), size) (for logs, metrics and plots)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        return np.array([self.value(t) for t in times]).reshape(times.size, self.size)

    def bound(self) -> float:
        """An upper bound of sup_t ‖δ(t)‖ (triangle inequality over the terms), δ̄ of Ass. 7.1 /
        Ass. 8.2; ``inf`` for a ramp that never ends."""
        return float(sum(term.bound() for term in self.terms))

    def rate_bound(self) -> np.ndarray:
        """Per channel, an upper bound of sup |dδ_i/dt| between the jumps of steps and window
        edges (Σ |A_i| ω over sinusoids + Σ |slope_i| over ramps). The SOSM UIO can follow
        δ_y,i only if this is below α_r,i (slew limit of (8.28), pitfall P8-1)."""
        out = np.zeros(self.size)
        for term in self.terms:
            a = np.abs(np.asarray(term.amplitude, dtype=float))
            if term.kind == "sinusoid":
                out += a * abs(term.frequency)
            elif term.kind == "ramp":
                out += a
        return out

    def validate(self, where: str = "FaultProfile") -> None:
        for i, term in enumerate(self.terms):
            if not isinstance(term, FaultTerm):
                raise ConfigError(f"{where}.terms[{i}]={term!r} must be a FaultTerm")
            term.validate(f"{where}.terms[{i}]")
            if len(term.amplitude) != self.size:
                raise ConfigError(f"{where}.terms[{i}].amplitude has {len(term.amplitude)} channels; "
                                  f"terms[0] has {self.size} (all terms need the same number)")

    def check_within(self, duration: float, where: str = "FaultProfile") -> None:
        """Raises ConfigError if a term's onset is negative or not before ``duration`` (a fault
        that starts outside the run is a configuration mistake)."""
        for i, term in enumerate(self.terms):
            if not 0.0 <= float(term.onset) < float(duration):
                raise ConfigError(f"{where}.terms[{i}].onset={term.onset!r} is outside the run [0, {duration!r}); "
                                  "a fault must start at 0 <= onset < duration")


def step_term(amplitude, onset: float = 0.0, end: float = math.inf) -> FaultTerm:
    """A constant fault A on [onset, end)."""
    return FaultTerm(kind="step", amplitude=[float(a) for a in np.atleast_1d(amplitude)], onset=float(onset),
                     end=float(end))


def ramp_term(slope, onset: float = 0.0, end: float = math.inf) -> FaultTerm:
    """A drift A (t − onset) on [onset, end)."""
    return FaultTerm(kind="ramp", amplitude=[float(a) for a in np.atleast_1d(slope)], onset=float(onset),
                     end=float(end))


def sinusoid_term(amplitude, frequency: float, phase: float = 0.0, onset: float = 0.0, end: float = math.inf,
                  *, relative_time: bool = False) -> FaultTerm:
    """A sin(ω t + φ) on [onset, end) (absolute time unless ``relative_time``)."""
    return FaultTerm(kind="sinusoid", amplitude=[float(a) for a in np.atleast_1d(amplitude)],
                     frequency=float(frequency), phase=float(phase), onset=float(onset), end=float(end),
                     relative_time=bool(relative_time))


def chapter7_actuator_fault() -> FaultProfile:
    """The actuator fault of Sec. 7.4 (Duffing, m = 1):

    Δu(t) = 0.1 sin(2πt) + 0.05 cos(πt) for t ∈ [0, 15) s, Δu(t) = 0.1 sin(2πt) for t ≥ 15 s.

    The π are reconstructed from the OCR "27t", "nt" (spec-ch7-8 §3.1). Bound δ̄ = 0.15.
    """
    return FaultProfile(terms=[
        sinusoid_term([0.1], 2.0 * math.pi),
        sinusoid_term([0.05], math.pi, math.pi / 2.0, 0.0, 15.0),
    ])


@dataclasses.dataclass
class FaultScenario:
    """A Ch. 8 fault event: joint-sensor faults δ_q (8.5a) and acceleration faults δ_y (8.13).

    The torque fault is δ_τ = M(q) δ_y, with the TRUE q (spec §3.2, pitfall P8-11).

    Attributes:
        name: ``"FE1"`` .. ``"FE5"`` (Table 8.1).
        sensor: δ_q(t) [rad], 7 channels.
        acceleration: δ_y(t) [rad/s²], 7 channels.
    """

    name: str = ""
    sensor: FaultProfile = dataclasses.field(default_factory=FaultProfile)
    acceleration: FaultProfile = dataclasses.field(default_factory=FaultProfile)

    def validate(self, where: str = "FaultScenario") -> None:
        self.sensor.validate(f"{where}.sensor")
        self.acceleration.validate(f"{where}.acceleration")


CHAPTER8_SCENARIOS = ("FE1", "FE2", "FE3", "FE4", "FE5")
FREQUENCY_VARIANTS = ("pi", "no_pi")


def _joint(n: int, i: int, value: float) -> list[float]:
    """A 7-vector with ``value`` at joint i (1-based, as in the dissertation)."""
    a = [0.0] * n
    a[i - 1] = float(value)
    return a


def chapter8_fault_scenario(name: str, *, variant: str = "pi", num_joints: int = 7) -> FaultScenario:
    """The Ch. 8 fault events of Table 8.1 (spec-ch7-8 §3.2), joints numbered 1..7.

    * FE3 (8.31): δ_y = [4 sin(6πt), 0, 7 sin(10πt), 3 sin(2πt), 0, 8 sin(4πt), 0] from t = 0.
    * FE4: δ_q,2 = −0.0309, δ_q,6 = 0.1149 (constant) from t = 0.
    * FE5: δ_q,1 = −0.247 for t ≥ 1.5 s; δ_y,1 = 3 sin(8πt) for t ≥ 1 s; δ_y,7 = 5 sin(12πt)
      for t ≥ 3 s.
    * FE1 (single actuator fault) and FE2 (single sensor fault): Table 8.1 lists them with no
      numbers [UNSURE]: FE1 = FE5's joint-1 acceleration fault alone (3 sin(8πt), t ≥ 1 s),
      FE2 = FE5's joint-1 sensor fault alone (−0.247 rad, t ≥ 1.5 s).

    Args:
        name: ``"FE1"`` .. ``"FE5"``.
        variant: ``"pi"`` (ω = 6π, 10π, ...: the π reading of the OCR "6wt", "107t", ...) or
            ``"no_pi"`` (ω = 6, 10, ...). [UNSURE, pitfall P8-1]: under the π reading FE3
            joint 3 (slope 220 rad/s³) and FE5 joint 7 (188) exceed the slew limit α = 100 of
            the SOSM UIO; the no-π reading is feasible.
        num_joints: the number of channels (7 for the Panda).

    Notes:
        Start times of FE3/FE4 are not stated [UNSURE] → t = 0. A side without faults is a
        single zero step (so both profiles always have ``num_joints`` channels).
    """
    if name not in CHAPTER8_SCENARIOS:
        raise ConfigError(f"chapter8_fault_scenario: name={name!r}; allowed: {CHAPTER8_SCENARIOS}")
    if variant not in FREQUENCY_VARIANTS:
        raise ConfigError(f"chapter8_fault_scenario: variant={variant!r}; allowed: {FREQUENCY_VARIANTS}")
    n = int(num_joints)
    if n < 7:
        raise ConfigError(f"chapter8_fault_scenario: num_joints={num_joints!r} must be >= 7 (faults on joint 7)")
    k = math.pi if variant == "pi" else 1.0
    sensor, accel = [step_term([0.0] * n)], [step_term([0.0] * n)]
    if name == "FE1":
        accel = [sinusoid_term(_joint(n, 1, 3.0), 8.0 * k, onset=1.0)]
    elif name == "FE2":
        sensor = [step_term(_joint(n, 1, -0.247), onset=1.5)]
    elif name == "FE3":
        accel = [sinusoid_term(_joint(n, j, a), w * k) for j, a, w in ((1, 4.0, 6.0), (3, 7.0, 10.0),
                                                                       (4, 3.0, 2.0), (6, 8.0, 4.0))]
    elif name == "FE4":
        sensor = [step_term(_joint(n, 2, -0.0309)), step_term(_joint(n, 6, 0.1149))]
    else:  # FE5
        sensor = [step_term(_joint(n, 1, -0.247), onset=1.5)]
        accel = [sinusoid_term(_joint(n, 1, 3.0), 8.0 * k, onset=1.0),
                 sinusoid_term(_joint(n, 7, 5.0), 12.0 * k, onset=3.0)]
    return FaultScenario(name=name, sensor=FaultProfile(terms=list(sensor)),
                         acceleration=FaultProfile(terms=list(accel)))


# ---------------------------------------------------------------- YAML-editable scenarios

FAULT_ENTRY_KINDS = ("sensor", "acceleration")


@dataclasses.dataclass
class FaultEntry:
    """One fault on one joint: the readable, YAML-editable form of a Ch. 8 fault event.

    A list of entries is a :class:`FaultScenario` (:func:`scenario_from_entries`); a run's
    ``config.yaml`` then shows the scenario as a list such as::

        faults:
        - {joint: 2, kind: sensor, shape: step, amplitude: -0.0309}
        - {joint: 6, kind: sensor, shape: step, amplitude: 0.1149}

    Attributes:
        joint: the joint number, 1-based as in the dissertation (1..n).
        kind: ``"sensor"`` (an additive joint-sensor fault δ_q,i (8.5a) [rad]) or
            ``"acceleration"`` (an acceleration fault δ_y,i (8.13) [rad/s²], injected as the
            torque δ_τ = M(q) δ_y with the true q, P8-11).
        shape: ``"step"`` (A on [onset, end)), ``"ramp"`` (A (t − onset) on [onset, end); A is
            the slope per second) or ``"sinusoid"`` (A sin(ω t + φ) on [onset, end), in absolute
            time t as the dissertation writes (8.31)).
        onset: the time the fault starts [s]; 0 <= onset < the run's duration.
        end: the time the fault stops [s] (exclusive); inf (``.inf`` in YAML) = never.
        amplitude: A (rad for a sensor fault, rad/s² for an acceleration fault; a ramp's slope
            per second). Finite.
        frequency: ω [rad/s] of a sinusoid (ignored otherwise); the π reading of FE5 joint 1 is
            8π = 25.13 (P8-1).
        phase: φ [rad] of a sinusoid (a cosine is φ = π/2; ignored otherwise).
    """

    joint: int = 1
    kind: str = "sensor"
    shape: str = "step"
    onset: float = 0.0
    end: float = math.inf
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0

    def validate(self, num_joints: int = 7, duration: float | None = None, where: str = "FaultEntry") -> None:
        """Raises one ConfigError naming ``where``, the field, the value and what is allowed
        (the first bad field in the order joint, kind, shape, amplitude, frequency, phase,
        onset, end)."""
        n = int(num_joints)
        j = self.joint
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or not 1 <= int(j) <= n:
            raise ConfigError(f"{where}.joint={j!r} is not allowed: a joint number 1..{n} (1-based)")
        if self.kind not in FAULT_ENTRY_KINDS:
            raise ConfigError(f"{where}.kind={self.kind!r} is not allowed; allowed: {FAULT_ENTRY_KINDS}")
        if self.shape not in FAULT_KINDS:
            raise ConfigError(f"{where}.shape={self.shape!r} is not allowed; allowed: {FAULT_KINDS}")
        for name in ("amplitude", "frequency", "phase", "onset"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(v)):
                raise ConfigError(f"{where}.{name}={v!r} is not allowed: a finite number")
        end = self.end
        if isinstance(end, bool) or not isinstance(end, (int, float, np.integer, np.floating)) \
                or math.isnan(float(end)):
            raise ConfigError(f"{where}.end={end!r} is not allowed: a number > onset (inf = never)")
        if not float(self.onset) < float(end):
            raise ConfigError(f"{where}: onset={self.onset!r} >= end={end!r}; need onset < end (end may be inf)")
        if duration is not None and not 0.0 <= float(self.onset) < float(duration):
            raise ConfigError(f"{where}.onset={self.onset!r} is outside the run: need 0 <= onset < "
                              f"duration={duration!r}")

    def term(self, num_joints: int = 7) -> FaultTerm:
        """The :class:`FaultTerm` of this entry (n channels, A on channel ``joint − 1``)."""
        self.validate(num_joints)
        return FaultTerm(kind=self.shape, amplitude=_joint(int(num_joints), int(self.joint), float(self.amplitude)),
                         frequency=float(self.frequency), phase=float(self.phase), onset=float(self.onset),
                         end=float(self.end))


def check_fault_entries(entries, *, num_joints: int = 7, duration: float | None = None,
                        where: str = "faults") -> None:
    """Validates a list of :class:`FaultEntry`; the ConfigError names the entry,
    ``where[i].field``, its value and what is allowed."""
    if not isinstance(entries, (list, tuple)):
        raise ConfigError(f"{where}={entries!r} must be a list of FaultEntry (one fault per joint and shape)")
    for i, e in enumerate(entries):
        if not isinstance(e, FaultEntry):
            raise ConfigError(f"{where}[{i}]={e!r} must be a FaultEntry (fields joint, kind, shape, onset, end, "
                              "amplitude, frequency, phase)")
        e.validate(num_joints, duration, f"{where}[{i}]")


def scenario_from_entries(entries, *, num_joints: int = 7, duration: float | None = None, name: str = "",
                          where: str = "faults") -> FaultScenario:
    """The :class:`FaultScenario` of a list of :class:`FaultEntry` (n = ``num_joints`` channels).

    Each entry is one term of the sensor (δ_q) or the acceleration (δ_y) profile; entries on
    the same joint and kind add. A side without entries is a single zero step, as in
    :func:`chapter8_fault_scenario`, so both profiles always have n channels.

    Args:
        entries: the list of entries (an empty list = no fault).
        num_joints: n (7 for the Panda).
        duration: the run's duration [s]; when given, every onset must lie in [0, duration).
        name: the scenario's name.
        where: the name of the list in error messages (the config field, e.g.
            ``"PandaFdFe4Config.faults"``).

    Raises:
        ConfigError: on the first bad entry, naming ``where[i].field``, the value and what is
            allowed (joint outside 1..n, unknown kind or shape, non-finite amplitude, onset >= end,
            onset outside the run).
    """
    check_fault_entries(entries, num_joints=num_joints, duration=duration, where=where)
    n = int(num_joints)
    sensor = [e.term(n) for e in entries if e.kind == "sensor"]
    accel = [e.term(n) for e in entries if e.kind == "acceleration"]
    return FaultScenario(name=name, sensor=FaultProfile(terms=sensor or [step_term([0.0] * n)]),
                         acceleration=FaultProfile(terms=accel or [step_term([0.0] * n)]))


def scenario_entries(scenario: FaultScenario) -> list:
    """The reverse of :func:`scenario_from_entries`: one :class:`FaultEntry` per nonzero channel
    of every term (zero placeholders dropped), sensor terms first, in term order.

    Raises:
        ConfigError: for a term with ``relative_time=True`` (an entry is in absolute time).
    """
    out = []
    for kind, profile in (("sensor", scenario.sensor), ("acceleration", scenario.acceleration)):
        for i, term in enumerate(profile.terms):
            if term.relative_time:
                raise ConfigError(f"scenario_entries: {kind}.terms[{i}] has relative_time=True; a FaultEntry is in "
                                  "absolute time (shift the phase by -frequency*onset instead)")
            for j, a in enumerate(term.amplitude):
                if float(a) != 0.0:
                    out.append(FaultEntry(joint=j + 1, kind=kind, shape=term.kind, onset=float(term.onset),
                                          end=float(term.end), amplitude=float(a), frequency=float(term.frequency),
                                          phase=float(term.phase)))
    return out


def chapter8_fault_entries(name: str, *, variant: str = "pi", num_joints: int = 7) -> list:
    """:func:`chapter8_fault_scenario` as a list of :class:`FaultEntry` (for a config's
    ``faults`` field): e.g. FE4 -> [joint 2 sensor step −0.0309, joint 6 sensor step 0.1149]."""
    return scenario_entries(chapter8_fault_scenario(name, variant=variant, num_joints=num_joints))
