"""Scheme A of Ch. 6 (§6.1): time-varying box constraints on positions, pure numpy (no pydrake).

The admissible set is a box on the positions q of x = [q; q̇] (spec-ch6 §3.5)::

    A(t) = {x : q_lo(t) <= q <= q_hi(t)},   X_c(t) = X \\ A(t)                         (6.1)-(6.3)

* **Distance** (6.3b), for x in A(t): with the 2m face slacks s_i^- = q_i - q_lo,i and
  s_i^+ = q_hi,i - q_i and (i*, side*) their argmin, d_c = s* (``threshold_reading =
  "euclidean"``, default) or (s*)^2 (``"squared"``, the printed "for example, the squared
  Euclidean norm"). The threshold d* is compared with d_c in its own units (spec §6.A, P11):
  the printed "1/0.05" is read as d* = sqrt(0.05) = 0.2236; with the Euclidean reading this is
  a squared-distance threshold of 0.05, with the squared reading it means 0.473 rad.
* **Nearest non-admissible point** (6.3a): x_c = x with q_i* replaced by that bound (same
  velocity). **Unit normal** n_hat = (x - x_c)/||x - x_c|| = +e_i* (lower face) or -e_i*
  (upper face), zero velocity block.
* **[DEVIATION] x outside A(t)** (or on a face, where x - x_c = 0): the formula is 0/0. Then
  d_c = 0, x_c is on the most violated face (the smallest, most negative slack) and n_hat is
  that face's inward normal.
* **Ties** (a corner, or two equal slacks): the first minimum of [s^-; s^+] wins, i.e. lower
  faces before upper faces, lower joint index first [implementation choice].
* **Safe state** x_s = ?(t) + 0.2 n_hat, lead symbol OCR-garbled [UNSURE]: reading ``"A"``
  (default) x_s = x_c + offset n_hat (the point ``offset`` deep inside A(t) along the normal:
  the avoidance law regulates the critical slack to ``offset``); reading ``"B"``
  x_s = x + offset n_hat (a constant push of size offset K_a). In both x2s = q̇, so x - x_s has a
  zero velocity block.
* **Mode** (6.6): delta_a = 1 while d_c < d* (strict '<', [UNSURE, harmless]). Optional
  hysteresis [DEVIATION option, default off]: with kappa_h > 0 the mode turns on when
  d_c < d*(1 - kappa_h) and off when d_c >= d*(1 + kappa_h).
* **Avoidance nominal** u_n,a = -B_hat^+ (f_hat + K_a (q - q_s)) (K_a (x - x_s) with the zero
  velocity block dropped, spec §3.5 [UNSURE about dimensions; same result]) and **tracking
  nominal** u_n,r = (5.73); both are :class:`~dnnism_drake.control.nominal_math.FeedbackLinearizingLaw`
  (the one implementation): the avoidance law is (5.73) with Kp = K_a, x* = x_s, x2*' = 0.
  **[DEVIATION option, default off]** damping K_da q̇_i* on the critical joint (the literal law
  has none: the critical joint is an undamped spring ω = sqrt(K_a), P10); it is the Kd block
  of that law applied to e2 = q̇ masked to joint i*.
* u_n = (1 - delta_a) u_n,r + delta_a u_n,a (6.9a). The sigma reset at every change of delta_a
  (6.7) is done by the controller (``SlidingConfig(reset_on_mode=True)``, input ``mode``).

Presets: :func:`planar_panda_box_config` (the box of §6.A) and
:func:`planar_panda_constrained_config` (every §6.A parameter).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.control.nominal_math import FeedbackLinearizingLaw, FeedbackLinearizingNominalConfig
from dnnism_drake.control.sources_math import piecewise_constant_values
from dnnism_drake.errors import ConfigError, as_matrix, check_positive

THRESHOLD_READINGS = ("euclidean", "squared")
SAFE_STATE_READINGS = ("A", "B")


@dataclasses.dataclass
class JointBoxConfig:
    """A piecewise-constant box on the positions: q_lo(t) = lower[j], q_hi(t) = upper[j] on
    [times[j], times[j+1]) (right-continuous, the last row after the last time).

    Attributes:
        times: switching times [s], starting at 0, strictly increasing (one per row).
        lower: one row of m lower bounds per time [rad].
        upper: one row of m upper bounds per time [rad]; lower < upper componentwise.
    """

    times: list[float] = dataclasses.field(default_factory=lambda: [0.0])
    lower: list[list[float]] = dataclasses.field(default_factory=list)
    upper: list[list[float]] = dataclasses.field(default_factory=list)

    def validate(self, where: str = "JointBoxConfig") -> None:
        if len(self.lower) == 0 or len(self.upper) == 0:
            raise ConfigError(f"{where}.lower / {where}.upper are not set: give one row of bounds per time")
        try:
            t, lo = piecewise_constant_values(self.times, self.lower)
            _, hi = piecewise_constant_values(self.times, self.upper)
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        if lo.shape != hi.shape:
            raise ConfigError(f"{where}.lower has shape {lo.shape} but {where}.upper has {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ConfigError(f"{where}.lower / upper must be finite")
        bad = np.argwhere(~(lo < hi))
        if bad.size:
            j, i = (int(a) for a in bad[0])
            raise ConfigError(f"{where}.lower[{j}][{i}]={float(lo[j, i])!r} >= {where}.upper[{j}][{i}]={float(hi[j, i])!r}: "
                              f"the admissible box on [{t[j]}, ...) s is empty; need lower < upper")

    @property
    def size(self) -> int:
        """m, the number of constrained positions."""
        return len(self.lower[0])


class TimeVaryingBox:
    """q_lo(t), q_hi(t): from a :class:`JointBoxConfig` or from two callables t -> (m,).

    Args:
        config: the piecewise-constant box (validated), or None with ``lower_fn``/``upper_fn``.
        lower_fn, upper_fn: callables t -> bounds (checked at every call: lower < upper).
    """

    def __init__(self, config: JointBoxConfig | None = None, *, lower_fn=None, upper_fn=None,
                 where: str = "JointBoxConfig"):
        self._where = where
        if config is not None:
            config.validate(where)
            self._t, self._lo = piecewise_constant_values(config.times, config.lower)
            _, self._hi = piecewise_constant_values(config.times, config.upper)
            self._fns = None
            self.size = self._lo.shape[1]
        else:
            if lower_fn is None or upper_fn is None:
                raise ConfigError(f"{where}: give a JointBoxConfig or both lower_fn and upper_fn")
            self._fns = (lower_fn, upper_fn)
            self.size = int(np.atleast_1d(np.asarray(lower_fn(0.0), dtype=float)).size)

    def bounds(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q_lo(t), q_hi(t)), each (m,)."""
        if self._fns is None:
            j = max(0, int(np.searchsorted(self._t, t, side="right")) - 1)
            return self._lo[j], self._hi[j]
        lo = np.asarray(self._fns[0](t), dtype=float).reshape(-1)
        hi = np.asarray(self._fns[1](t), dtype=float).reshape(-1)
        if lo.size != self.size or hi.size != self.size or not np.all(lo < hi):
            raise ConfigError(f"{self._where}: the bounds at t={t} are {lo.tolist()} / {hi.tolist()}; "
                              f"need {self.size} entries each with lower < upper")
        return lo, hi

    def bounds_array(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(q_lo, q_hi) at every time of ``t`` (N,), each (N, m)."""
        pairs = [self.bounds(float(tk)) for tk in np.asarray(t, dtype=float).reshape(-1)]
        return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


@dataclasses.dataclass(frozen=True)
class BoxDistance:
    """The geometry of x relative to the box at one instant (spec-ch6 §3.5).

    Attributes:
        d_c: distance to X_c in the reading's units (slack or slack^2; 0 outside or on a face).
        slack: the signed critical slack s* (negative when x violates the box).
        index: i*, the critical joint.
        upper: True if the critical face is the upper bound.
        inside: True if q is inside or on the box (every slack >= 0).
        q_c: positions of x_c (velocity part of x_c = q̇).
        n_q: the q-block of n_hat (+e_i* lower face, -e_i* upper face; velocity block 0).
    """

    d_c: float
    slack: float
    index: int
    upper: bool
    inside: bool
    q_c: np.ndarray
    n_q: np.ndarray


def box_distance(q, lo, hi, threshold_reading: str = "euclidean") -> BoxDistance:
    """d_c (6.3b), x_c (6.3a) and n_hat of §3.5 for a box on positions, with the [DEVIATION]
    for q outside the box (d_c = 0, most violated face, inward normal)."""
    q = np.asarray(q, dtype=float)
    m = q.size
    ql, lol, hil = q.tolist(), np.asarray(lo).tolist(), np.asarray(hi).tolist()
    # first minimum of [s^-; s^+]: lower faces before upper faces, lower joint first
    sk, k = math.inf, 0
    for j in range(m):
        v = ql[j] - lol[j]
        if v < sk:
            sk, k = v, j
    for j in range(m):
        v = hil[j] - ql[j]
        if v < sk:
            sk, k = v, m + j
    i, up = k % m, k >= m
    inside = sk >= 0.0
    d = (sk if threshold_reading == "euclidean" else sk * sk) if inside else 0.0
    q_c = q.copy()
    q_c[i] = hil[i] if up else lol[i]
    n_q = np.zeros(m)
    n_q[i] = -1.0 if up else 1.0
    return BoxDistance(d_c=d, slack=sk, index=i, upper=up, inside=inside, q_c=q_c, n_q=n_q)


def safe_positions(q, geom: BoxDistance, offset: float, reading: str = "A") -> np.ndarray:
    """q_s of the safe state x_s = [q_s; q̇] (spec §3.5): reading A q_c + offset n, B q + offset n."""
    base = geom.q_c if reading == "A" else np.asarray(q, dtype=float)
    return base + offset * geom.n_q


def next_mode(d_c: float, d_star: float, previous: float = 0.0, hysteresis: float = 0.0) -> float:
    """delta_a of (6.6): 1.0 while d_c < d* (strict), 0.0 otherwise; with hysteresis kappa_h > 0
    it turns on below d*(1 - kappa_h) and off at or above d*(1 + kappa_h) [DEVIATION option]."""
    if hysteresis == 0.0:
        return 1.0 if d_c < d_star else 0.0
    if previous >= 0.5:
        return 1.0 if d_c < d_star * (1.0 + hysteresis) else 0.0
    return 1.0 if d_c < d_star * (1.0 - hysteresis) else 0.0


@dataclasses.dataclass
class ConstrainedNominalConfig:
    """Scheme A's nominal law and mode logic (§6.1, spec-ch6 §3.5). Plant-neutral: the box,
    K_a, d* and the offset are not set by default (validate names them); the §6.A values are
    in :func:`planar_panda_constrained_config`.

    Attributes:
        period: the sampling period [s] (must equal the controller's; 1e-4 as in every sim).
        box: the time-varying box on the positions (6.1).
        threshold_reading: ``"euclidean"`` (d_c = slack, default, spec §6.A) or ``"squared"``
            (d_c = slack^2, the printed "for example, the squared Euclidean norm") [UNSURE, P11].
        d_star: the threshold d* of (6.6) in the units of d_c; 0 = not set (§6.A: sqrt(0.05),
            the printed "1/0.05", spec §6.A).
        safe_offset: the depth of x_s inside the box along n_hat (0.2 in §6.A); 0 = not set.
        safe_state_reading: ``"A"`` (x_s = x_c + offset n_hat, default) or ``"B"``
            (x_s = x + offset n_hat) [UNSURE, P12].
        ka: K_a = ka I of the avoidance law (10 in §6.A) when ``Ka`` is empty; 0 = not set.
        Ka: optional m x m K_a.
        tracking: the tracking law (5.73) (K_q, K_qd = 5 I in §6.A); its ``inverse``,
            ``damping``, ``rcond``, ``lu_rcond_min`` are also used by the avoidance law.
        avoidance_damping: K_da on q̇_i* of the critical joint [DEVIATION option, default 0 = off,
            literal: the literal law has no damping, P10].
        hysteresis: kappa_h of the band d*(1 +- kappa_h) [DEVIATION option, default 0 = off].
    """

    period: float = 1e-4
    box: JointBoxConfig = dataclasses.field(default_factory=JointBoxConfig)
    threshold_reading: str = "euclidean"
    d_star: float = 0.0
    safe_offset: float = 0.0
    safe_state_reading: str = "A"
    ka: float = 0.0
    Ka: list[list[float]] = dataclasses.field(default_factory=list)
    tracking: FeedbackLinearizingNominalConfig = dataclasses.field(default_factory=FeedbackLinearizingNominalConfig)
    avoidance_damping: float = 0.0
    hysteresis: float = 0.0

    def validate(self, where: str = "ConstrainedNominalConfig") -> None:
        check_positive(where, "period", self.period)
        self.box.validate(f"{where}.box")
        if self.threshold_reading not in THRESHOLD_READINGS:
            raise ConfigError(f"{where}.threshold_reading={self.threshold_reading!r}; allowed: {THRESHOLD_READINGS}")
        if self.safe_state_reading not in SAFE_STATE_READINGS:
            raise ConfigError(f"{where}.safe_state_reading={self.safe_state_reading!r}; allowed: {SAFE_STATE_READINGS}")
        for name, hint in (("d_star", "sqrt(0.05) in §6.A"), ("safe_offset", "0.2 in §6.A")):
            v = getattr(self, name)
            if v == 0.0:
                raise ConfigError(f"{where}.{name} is not set (0): it depends on the plant ({hint}; "
                                  "see planar_panda_constrained_config())")
            check_positive(where, name, v)
        if len(self.Ka) == 0:
            if self.ka == 0.0:
                raise ConfigError(f"{where}.ka is not set (0): it depends on the plant (10 in §6.A)")
            check_positive(where, "ka", self.ka)
        self.tracking.validate(f"{where}.tracking")
        check_positive(where, "avoidance_damping", self.avoidance_damping, allow_zero=True)
        h = float(self.hysteresis)
        if not (math.isfinite(h) and 0.0 <= h < 1.0):
            raise ConfigError(f"{where}.hysteresis={self.hysteresis!r} must be in [0, 1)")

    def ka_matrix(self, m: int, where: str = "ConstrainedNominalConfig") -> np.ndarray:
        """K_a (m x m)."""
        return float(self.ka) * np.eye(m) if len(self.Ka) == 0 else as_matrix(where, "Ka", self.Ka, rows=m, cols=m)


class ConstrainedNominalLaw:
    """Scheme A's nominal: mode delta_a, safe state x_s and u_n = (1 - delta_a) u_n,r + delta_a u_n,a.

    Both laws are :class:`FeedbackLinearizingLaw` objects (the one implementation of (5.73)).

    Args:
        config: the configuration (validated here).
        num_positions: m (x = [q; q̇] has n = 2m entries).
    """

    def __init__(self, config: ConstrainedNominalConfig, num_positions: int, where: str = "ConstrainedNominalConfig"):
        config.validate(where)
        self.config = config
        m = self.m = int(num_positions)
        self.n = 2 * m
        self.box = TimeVaryingBox(config.box, where=f"{where}.box")
        if self.box.size != m:
            raise ConfigError(f"{where}.box has {self.box.size} bounds per row; expected m={m}")
        t = config.tracking
        self.tracking = FeedbackLinearizingLaw(t, self.n, m, f"{where}.tracking")
        Ka = config.ka_matrix(m, where)
        avoid = dataclasses.replace(t, kp=0.0, kd=0.0, Kp=Ka.tolist(),
                                    Kd=(float(config.avoidance_damping) * np.eye(m)).tolist())
        self.avoidance = FeedbackLinearizingLaw(avoid, self.n, m, f"{where}.Ka")
        self._euclid = config.threshold_reading == "euclidean"
        self._e = np.zeros(self.n)
        self._zeros_m = np.zeros(m)
        self._un = np.zeros(m)

    def geometry(self, x, t: float) -> BoxDistance:
        """The :class:`BoxDistance` of x at time t."""
        lo, hi = self.box.bounds(t)
        return box_distance(np.asarray(x, dtype=float)[:self.m], lo, hi, self.config.threshold_reading)

    def safe_state(self, x, geom: BoxDistance) -> np.ndarray:
        """x_s = [q_s; q̇] (n,)."""
        x = np.asarray(x, dtype=float)
        c = self.config
        return np.concatenate([safe_positions(x[:self.m], geom, c.safe_offset, c.safe_state_reading), x[self.m:]])

    def avoidance_nominal(self, x, x_s, index: int, f_hat, B_hat, out=None) -> np.ndarray:
        """u_n,a = -B_hat^+ (f_hat + K_a (q - q_s) [+ K_da q̇_i* e_i*])."""
        m, e = self.m, self._e
        out = np.empty(m) if out is None else out
        e[:m] = x[:m] - x_s[:m]
        e[m:] = 0.0
        e[m + index] = x[m + index]          # multiplied by K_da (0 = literal, no damping)
        return self.avoidance(e, self._zeros_m, f_hat, B_hat, out)

    def tracking_nominal(self, x, x_ref, xdot_ref, f_hat, B_hat, out=None) -> np.ndarray:
        """u_n,r of (5.73) (with q̈* = the last m entries of ``xdot_ref``)."""
        out = np.empty(self.m) if out is None else out
        return self.tracking(np.asarray(x) - np.asarray(x_ref), np.asarray(xdot_ref)[self.m:], f_hat, B_hat, out)

    def __call__(self, t: float, x, x_ref, xdot_ref, f_hat, B_hat, previous_mode: float = 0.0):
        """One sample: returns (u_n, delta_a, geometry, x_s).

        Only the law of the active mode is evaluated (6.9a with delta_a in {0, 1}).
        """
        x = np.asarray(x, dtype=float)
        B = np.asarray(B_hat, dtype=float)
        if B.ndim == 1:
            B = B.reshape(self.m, self.m, order="F")
        f = np.asarray(f_hat, dtype=float)
        g = self.geometry(x, t)
        mode = next_mode(g.d_c, self.config.d_star, previous_mode, self.config.hysteresis)
        x_s = self.safe_state(x, g)
        un = np.empty(self.m)
        if mode >= 0.5:
            self.avoidance_nominal(x, x_s, g.index, f, B, un)
        else:
            self.tracking_nominal(x, x_ref, xdot_ref, f, B, un)
        return un, mode, g, x_s


def mode_trajectory(t, q, box: TimeVaryingBox, d_star: float, threshold_reading: str = "euclidean",
                    hysteresis: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(delta_a, d_c, critical index) along a sampled position trajectory q (N, m) at times t (N,)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    q = np.asarray(q, dtype=float)
    modes, dist, idx = np.zeros(t.size), np.zeros(t.size), np.zeros(t.size, dtype=int)
    prev = 0.0
    for k, tk in enumerate(t):
        lo, hi = box.bounds(float(tk))
        g = box_distance(q[k], lo, hi, threshold_reading)
        prev = modes[k] = next_mode(g.d_c, d_star, prev, hysteresis)
        dist[k], idx[k] = g.d_c, g.index
    return modes, dist, idx


def violation(t, q, box: TimeVaryingBox) -> np.ndarray:
    """max(0, q_lo - q, q - q_hi) per sample and joint (N, m) [rad]."""
    lo, hi = box.bounds_array(t)
    q = np.asarray(q, dtype=float)
    return np.maximum(0.0, np.maximum(lo - q, q - hi))


def windows(t, mask) -> list[list[float]]:
    """The maximal intervals [t_start, t_end] on which the boolean ``mask`` (N,) is true, as
    [[first true time, last true time], ...] (sample times)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    m = np.asarray(mask, dtype=bool).reshape(-1)
    out, start = [], None
    for k in range(t.size):
        if m[k] and start is None:
            start = k
        if start is not None and (not m[k] or k == t.size - 1):
            end = k if m[k] else k - 1
            out.append([float(t[start]), float(t[end])])
            start = None
    return out


# ------------------------------------------------------------------ presets (§6.A)
def planar_panda_box_config() -> JointBoxConfig:
    """The time-varying box of §6.A on joints 2, 4, 6 (spec-ch6 §6.A; each set is 1x, 0.75x
    and 0.9x the t < 11 s set, which restores the OCR-lost sign of -0.045)."""
    return JointBoxConfig(times=[0.0, 11.0, 16.0],
                          lower=[[-1.76, -3.07, -0.0175], [-1.32, -2.3, -0.013], [-1.58, -2.76, -0.0157]],
                          upper=[[1.76, -0.06, 3.75], [1.32, -0.045, 2.812], [1.58, -0.054, 3.375]])


def planar_panda_constrained_config(threshold_reading: str = "euclidean", **overrides) -> ConstrainedNominalConfig:
    """Every §6.A parameter of scheme A: the box, d* = sqrt(0.05) (both readings, P11), offset 0.2,
    K_a = 10 I, K_q = K_qd = 5 I; keyword overrides replace fields."""
    cfg = ConstrainedNominalConfig(period=1e-4, box=planar_panda_box_config(), threshold_reading=threshold_reading,
                                   d_star=math.sqrt(0.05), safe_offset=0.2, safe_state_reading="A", ka=10.0,
                                   tracking=FeedbackLinearizingNominalConfig(kp=5.0, kd=5.0))
    return dataclasses.replace(cfg, **overrides)
