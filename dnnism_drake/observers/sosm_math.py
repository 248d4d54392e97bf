"""Second-order sliding-mode unknown-input observer of Sec. 8.3.2, pure numpy (no pydrake).

One scalar observer per channel (a joint of the Panda), vectorised over n channels. The
nominal model of a channel under inverse-dynamics control is the double integrator
(8.21) q̈_c = y + δ_y; the observer (8.22) is

    q̂̈_c = y + v,          e1 = q_c − q̂_c,  e2 = q̇_c − q̂̇_c,

with the sliding variable (8.23) σ1 = β e1 + e2 and σ2 = σ̇1 = β e2 + (q̈_c − y) − v. The
injection v is the integral of the discontinuous input w (8.24), chosen by the
"optimal-reaching" (minimum-time, twisting-type) second-order law (8.25)-(8.26)

    w = α sign(σ1 + σ2 |σ2| / (2 α_r)),   α_r = α − F,   α > F ≥ |f| (Ass. 8.6),

which drives (σ1, σ2) to 0 in finite time (Thm 8.1). Then v = v_eq → δ_y (8.27): the
estimate is the injection itself, δ̂_y = v = ∫ w (8.28) (the integrator is the filter), and
the fault flag of each channel is f_a = 0 inside [Λ_low, Λ_high], 1 outside (8.29).

Sign convention (spec-ch7-8 §2.9): if δ_y > v then q̈_c − q̂̈_c > 0, σ2 grows, w = +α and v
rises: v is pulled towards δ_y.

Discrete implementation (period Ts, one update per sample t_k; :meth:`SosmUioLaw.step`):

1. first sample: q̂ = q_c, q̂̇ = q̇_c, v = 0 (spec §3.2), remember q̇_c and y; no switching.
2. propagate the observer (8.22) over [t_(k−1), t_k) with the held input y_a + v_a (the y
   and v that were applied on that interval), exactly (ZOH discretisation of a double
   integrator): q̂ += Ts q̂̇ + Ts²/2 (y_a + v_a), q̂̇ += Ts (y_a + v_a).
3. e1, e2 at t_k; σ1 = β e1 + e2 (8.23).
4. σ2 (``sigma2_mode``; [UNSURE] the dissertation does not say how σ2 is obtained):
   ``"velocity_fd"`` (default): σ2 = β e2 + (q̇_c[k] − q̇_c[k−1])/Ts − (y_a + v_a);
   ``"sigma_fd"``: σ2 = (σ1[k] − σ1[k−1])/Ts (amplifies position noise by 1/Ts, P8-3);
   ``"oracle"``: σ2 = β e2 + q̈_true − (y_a + v_a) (simulation only, for debugging).
5. w = α sign(σ1 + σ2|σ2|/(2α_r)) (8.25), sign(0) = 0; v += Ts w (8.28).

``y_timing`` says which interval the y read at t_k belongs to: ``"applied_before"`` (default:
y was applied on [t_(k−1), t_k); what the update sees when y is HELD from the previous
sample, e.g. a ZeroOrderHold in front of the plant while q_c is the plant's own state) or
``"applied_after"`` (y will be applied on [t_k, t_(k+1)); the pseudo-code of spec §5.2 (6):
y_a = y_prev, the y read at the previous sample). Which one matches depends on the wiring:
when q_c comes from a sampled sensor (held x(t_(k−1))) and y is computed from that same held
sample, the y read at t_k is the one of the NEXT interval, so ``"applied_after"`` matches
(the Ch. 8 bank, :class:`~dnnism_drake.observers.bank.SosmUioBank`, defaults to it).

State layout (a flat vector of size 7n + 1, see :data:`STATE_FIELDS`):
``[q_hat (n), v_hat (n), v (n), v_c_prev (n), y_prev (n), sigma1 (n), sigma2 (n), initialized (1)]``.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses

import numpy as np

from dnnism_drake.errors import ConfigError, check_finite, check_positive, check_positive_array

SIGMA2_MODES = ("velocity_fd", "sigma_fd", "oracle")
Y_TIMINGS = ("applied_before", "applied_after")
STATE_FIELDS = ("q_hat", "v_hat", "v", "v_c_prev", "y_prev", "sigma1", "sigma2")


def sosm_switching(sigma1, sigma2, alpha, alpha_r) -> np.ndarray:
    """w = α sign(σ1 + σ2|σ2|/(2α_r)) per channel (8.25), sign(0) = 0.

    The switching curve σ1 = −σ2|σ2|/(2α_r) is the minimum-time curve of the auxiliary
    system σ̈1 = f − w with |f| ≤ α − α_r (B.10).
    """
    s2 = np.asarray(sigma2, dtype=float)
    return np.asarray(alpha, dtype=float) * np.sign(np.asarray(sigma1, dtype=float)
                                                     + s2 * np.abs(s2) / (2.0 * np.asarray(alpha_r, dtype=float)))


def threshold_flags(value, low, high) -> np.ndarray:
    """f = 0 where low ≤ value ≤ high, 1 otherwise (8.29) / (8.18), as floats."""
    v = np.asarray(value, dtype=float)
    return ((v < np.asarray(low, dtype=float)) | (v > np.asarray(high, dtype=float))).astype(float)


@dataclasses.dataclass
class SosmUioConfig:
    """The bank of scalar SOSM UIOs of Sec. 8.3.2 (one per channel).

    Lists of length 1 apply to every channel; otherwise they need one entry per channel.

    Attributes:
        alpha: α_i > F_i, the amplitude of w (8.25) [rad/s³]; 100 (Sec. 8.4). v slews at
            most α, so v can follow δ_y only if max|δ̇_y| < α_r (pitfall P8-1).
        alpha_r: α_r,i = α_i − F_i (8.26), 0 < α_r ≤ α. [UNSURE: F_i not given] 20 = 0.2 α
            (less chattering than 0.5 α in the quick check, spec §3.2 / P8-4).
        beta: β > 0 of σ1 = β e1 + e2 (8.23); 1 (Sec. 8.4).
        period: the sampling period Ts [s]. [UNSURE: not stated] 1 ms (the Panda's 1 kHz;
            keeps the ±0.5 thresholds quiet on healthy joints, P8-2).
        threshold_low: Λ_a,low of (8.29) [rad/s²]; −0.5 (Sec. 8.4).
        threshold_high: Λ_a,high of (8.29) [rad/s²]; 0.5 (Sec. 8.4).
        sigma2_mode: how σ2 = σ̇1 is obtained [UNSURE: not stated]: ``"velocity_fd"``
            (default; differences the measured velocity, P8-3), ``"sigma_fd"`` or ``"oracle"``.
        y_timing: ``"applied_before"`` (default, the y read at t_k was applied on
            [t_(k−1), t_k): y held from the previous sample) or ``"applied_after"`` (spec §5.2 (6)
            pseudo-code; the wiring of a sampled sensor feeding both the controller and the
            observer). See the module docstring.
    """

    alpha: list[float] = dataclasses.field(default_factory=lambda: [100.0])
    alpha_r: list[float] = dataclasses.field(default_factory=lambda: [20.0])
    beta: float = 1.0
    period: float = 1e-3
    threshold_low: list[float] = dataclasses.field(default_factory=lambda: [-0.5])
    threshold_high: list[float] = dataclasses.field(default_factory=lambda: [0.5])
    sigma2_mode: str = "velocity_fd"
    y_timing: str = "applied_before"

    def _per_channel(self, where, name, n, *, positive=True):
        value = getattr(self, name)
        a = check_positive_array(where, name, value) if positive else np.atleast_1d(np.asarray(value, dtype=float))
        if a.ndim != 1 or not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}.{name}={value!r} must be a list of finite numbers")
        if n is not None and a.size not in (1, n):
            raise ConfigError(f"{where}.{name}={np.asarray(value).tolist()!r} must have 1 or n = {n} entries")
        return a if n is None or a.size == n else np.full(n, a[0])

    def validate(self, where: str = "SosmUioConfig", n: int | None = None) -> None:
        self.resolve(n, where)

    def resolve(self, n: int | None = None, where: str = "SosmUioConfig") -> dict:
        """Validates and returns the per-channel arrays (size n, or as given if n is None)."""
        if self.sigma2_mode not in SIGMA2_MODES:
            raise ConfigError(f"{where}.sigma2_mode={self.sigma2_mode!r}; allowed: {SIGMA2_MODES}")
        if self.y_timing not in Y_TIMINGS:
            raise ConfigError(f"{where}.y_timing={self.y_timing!r}; allowed: {Y_TIMINGS}")
        out = dict(beta=check_positive(where, "beta", self.beta), period=check_positive(where, "period", self.period))
        out["alpha"] = self._per_channel(where, "alpha", n)
        out["alpha_r"] = self._per_channel(where, "alpha_r", n)
        if n is None and out["alpha"].size != out["alpha_r"].size and 1 not in (out["alpha"].size, out["alpha_r"].size):
            raise ConfigError(f"{where}: alpha and alpha_r have different sizes")
        if np.any(out["alpha_r"] > out["alpha"]):
            raise ConfigError(f"{where}.alpha_r={self.alpha_r!r} must satisfy 0 < alpha_r <= alpha={self.alpha!r} "
                              "(alpha_r = alpha - F, (8.26))")
        out["low"] = self._per_channel(where, "threshold_low", n, positive=False)
        out["high"] = self._per_channel(where, "threshold_high", n, positive=False)
        if np.any(out["low"] >= out["high"]):
            raise ConfigError(f"{where}: threshold_low={self.threshold_low!r} must be < threshold_high="
                              f"{self.threshold_high!r}")
        return out


class SosmUioLaw:
    """The discrete SOSM UIO update of n channels (see the module docstring for the steps).

    Args:
        config: the :class:`SosmUioConfig`.
        n: the number of channels (n >= 1).
        where: the name used in error messages.
    """

    def __init__(self, config: SosmUioConfig, n: int, where: str = "SosmUioLaw"):
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"{where}: n={n!r} must be a positive integer")
        self.n = n = int(n)
        self.config = config
        p = config.resolve(n, f"{where}.config")
        self.alpha, self.alpha_r, self.beta, self.period = p["alpha"], p["alpha_r"], p["beta"], p["period"]
        self.low, self.high = p["low"], p["high"]
        self.mode, self.timing = config.sigma2_mode, config.y_timing
        self.where = where
        self.slices = {name: slice(i * n, (i + 1) * n) for i, name in enumerate(STATE_FIELDS)}
        self.state_size = 7 * n + 1

    @property
    def F(self) -> np.ndarray:
        """F_i = α_i − α_r,i, the bound on |f_i| the law tolerates (Ass. 8.6, (8.26))."""
        return self.alpha - self.alpha_r

    def initial_state(self) -> np.ndarray:
        """All zeros, ``initialized = 0`` (the first sample initialises q̂, q̂̇ from q_c, q̇_c)."""
        return np.zeros(self.state_size)

    def field(self, state, name: str) -> np.ndarray:
        """A view of one field of the state (``"q_hat"``, ``"v"``, ...)."""
        return state[self.slices[name]]

    def flags(self, state) -> np.ndarray:
        """The actuator-fault flags (8.29) of δ̂_y = v."""
        return threshold_flags(self.field(state, "v"), self.low, self.high)

    def step(self, state, q_c, v_c, y, qddot=None, *, time: float = float("nan")) -> np.ndarray:
        """One sample: updates ``state`` in place (and returns it)."""
        s = self.slices
        q_c, v_c, y = (np.asarray(a, dtype=float) for a in (q_c, v_c, y))
        if state[-1] == 0.0:
            state[s["q_hat"]] = q_c
            state[s["v_hat"]] = v_c
            state[s["v"]] = 0.0
            state[s["v_c_prev"]] = v_c
            state[s["y_prev"]] = y
            state[s["sigma1"]] = 0.0
            state[s["sigma2"]] = 0.0
            state[-1] = 1.0
            return state
        Ts, beta = self.period, self.beta
        y_a = y if self.timing == "applied_before" else state[s["y_prev"]].copy()
        acc = y_a + state[s["v"]]                              # the observer's input on [t_(k-1), t_k)
        q_hat = state[s["q_hat"]] + Ts * state[s["v_hat"]] + 0.5 * Ts * Ts * acc   # (8.22), exact ZOH
        v_hat = state[s["v_hat"]] + Ts * acc
        e1, e2 = q_c - q_hat, v_c - v_hat
        sigma1 = beta * e1 + e2                                                     # (8.23)
        if self.mode == "velocity_fd":
            sigma2 = beta * e2 + (v_c - state[s["v_c_prev"]]) / Ts - acc
        elif self.mode == "sigma_fd":
            sigma2 = (sigma1 - state[s["sigma1"]]) / Ts
        else:
            if qddot is None:
                raise ConfigError(f"{self.where}: sigma2_mode='oracle' needs qddot (the true acceleration)")
            sigma2 = beta * e2 + np.asarray(qddot, dtype=float) - acc
        w = sosm_switching(sigma1, sigma2, self.alpha, self.alpha_r)                # (8.25)
        state[s["v"]] += Ts * w                                                     # (8.28)
        state[s["q_hat"]] = q_hat
        state[s["v_hat"]] = v_hat
        state[s["v_c_prev"]] = v_c
        state[s["y_prev"]] = y
        state[s["sigma1"]] = sigma1
        state[s["sigma2"]] = sigma2
        if not np.all(np.isfinite(state)):
            check_finite(self.where, time, state=state)
        return state
