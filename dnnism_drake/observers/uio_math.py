"""The ISM unknown-input observers of Ch. 7 as one pure-numpy step (never imports pydrake).

Plant class (7.1), n states, m inputs, x = [x1; x2], x1 in R^(n-m), x2 in R^m::

    x1' = f1(x),   x2' = f2(x) + B(x) (u + Delta u)

One core, :class:`UioCore`, implements both schemes (spec-ch7-8 §1, §2.4, §2.5):

* ``model="known"`` (S7a, Sec. 7.2, (7.2)-(7.7)): f1, f2 and B are known (a
  :class:`PlantModel`); the observer is the model copy (7.2) with drift d = f(x_hat);
* ``model="dnn"`` (S7b, Sec. 7.3, (7.8)-(7.15)): B (and optionally f1) known, the drift
  estimated online by a DNN Phi_hat evaluated at the PLANT state x, adapted by (7.11)-(7.12)
  with the projection of App. A; the observer drift d is one of the readings of the lost
  (7.8) (``observer_drift``: A = Phi_hat(x), B = Phi_hat(x_hat), D = 0; P7-1).

Per sample t_k (period Ts), all from the SAME x_k, u_k (u = the applied NOMINAL control,
not u + Delta u)::

    e       = x - x_hat                      sigma0 = C1 e1 + C2 e2 = C e          (7.5)
    sigma   = sigma0 - z                                                         (7.9)/(2.69)
    v_n     = K_P e + K_I xi,   xi = int e dt        (the PI injection of Sec. 7.4)
    v_r     = +rho sigma/||sigma||                   (7.4), sign +1 (P7-6)
    v       = v_n + v_r                                                          (7.3)
    Phi     = f(x)  (known)  |  [f1(x) or Phi_hat^[1](x); Phi_hat^[2](x)]  (dnn)
    d       = f(x_hat) (known, (7.2))  |  Phi_hat(x), Phi_hat(x_hat) or 0  (dnn, (7.8) A/B/D)
    z      += Ts [C1 y1 + C2 y2],  (y1, y2) = observer_rates(Phi, d, B(x), B(x_hat), u, v_n)   (7.6)/(7.10)
    x_hat  += Ts [d + (0; B(x_hat)(u + v))]                                      (7.2)/(7.8)
    xi     += Ts e
    v_eq   <- exact ZOH step of mu v_eq' = v_r - v_eq                            (7.7)
    dnn, phase 1: theta <- R(theta + Ts proj(Gamma Lambda^T g)),  g = C^T sigma (C2^T sigma, f1 known)   (7.11)-(7.12)
    optional (Thm 7.3): the window trigger t1 of spec §2.5, then weights frozen and
             rho' = (lambda_min(C2) gamma + alpha_rho) ||sigma||, rho <= rho_bar   (7.14a)

The fault estimate is Delta u_hat = B(x)^-1 B(x_hat) v_eq_hat (= v_eq_hat for a constant B),
Thm 7.1; with the DNN it is biased by the approximation error, (7.15).

Explicit Euler for x_hat, z and xi (every rate from the values at t_k): then the one-step
sigma increment of an Euler-integrated plant is exactly Ts C2 [B(x) Delta u - B(x_hat) v_r]
(+ Ts C (f - Phi) with the DNN), the sliding dynamics of proof B.7/B.8 (tested).

Every law is the library's: :class:`~dnnism_drake.control.sliding_math.IntegralSlidingLaw`
(sigma = C xi - z with xi = e, and its Euler step), :func:`~dnnism_drake.control.sliding_math.observer_rates`
((7.10)), :func:`~dnnism_drake.control.switching_math.switching_law` with sign +1,
:func:`~dnnism_drake.control.switching_math.lowpass_update` ((7.7) = (2.75)),
:class:`~dnnism_drake.control.estimator_math.AdaptiveNetwork` and
:class:`~dnnism_drake.control.estimator_math.Cotangents` ((7.11)-(7.12)),
:class:`~dnnism_drake.control.gains_math.GainLaw` (``law="observer"``, (7.14a)) and
:func:`~dnnism_drake.control.gains_math.supervisor_step` (the t1 trigger). The only new law
here is the PI injection v_n (:func:`pi_injection`).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import typing

import numpy as np

from dnnism_drake.control.estimator_math import AdaptiveNetwork, Cotangents, NetworkConfig
from dnnism_drake.control.gains_math import GainConfig, GainLaw, supervisor_step
from dnnism_drake.control.sliding_math import IntegralSlidingLaw, observer_rates, sliding_matrices
from dnnism_drake.control.switching_math import lowpass_factor, lowpass_update, switching_law, unit_vector
from dnnism_drake.errors import ConfigError, SimulationError, as_matrix, check_finite, check_positive

#: Values of ``UioConfig.model``.
UIO_MODELS = ("known", "dnn")
#: Values of ``UioConfig.observer_drift`` (readings A, B, D of (7.8), spec §2.5).
OBSERVER_DRIFTS = ("dnn_at_x", "dnn_at_xhat", "zero")
#: Values of ``UioConfig.switching``.
UIO_SWITCHING = ("unit_vector", "boundary_layer")

_UNSET = float("nan")


# ---------------------------------------------------------------------------------- model
@typing.runtime_checkable
class UioModel(typing.Protocol):
    """What the observers need to know about a plant of the class (7.1).

    Attributes:
        num_states: n.
        num_inputs: m (1 <= m < n).
        B_constant: the m x m matrix B when it does not depend on x (lets the step skip the
            B(x), B(x_hat) calls and the solve of the fault estimate), else None.

    Methods ``f1(x) -> (n-m,)``, ``f2(x) -> (m,)`` and ``B(x) -> (m, m)``; ``has_f1`` /
    ``has_f2`` say which of f1, f2 are known (the model-based observer needs both, the DNN
    observer only B, and f1 unless ``learn_f1``). An optional attribute ``f1_is_x2 = True``
    says f1(x) = x2 (mechanical systems, n - m = m); the step then reads x2 directly.
    """

    num_states: int
    num_inputs: int
    B_constant: typing.Optional[np.ndarray]
    has_f1: bool
    has_f2: bool

    def f1(self, x) -> np.ndarray: ...

    def f2(self, x) -> np.ndarray: ...

    def B(self, x) -> np.ndarray: ...


class PlantModel:
    """A :class:`UioModel` from user callables.

    Args:
        num_states, num_inputs: n and m of (7.1).
        f1: x -> f1(x) (size n - m), ``"x2"`` for f1(x) = x2 (mechanical systems, n - m = m), or
            None when unknown.
        f2: x -> f2(x) (size m), or None when unknown (the DNN observer learns it).
        B: x -> B(x) (m x m), or a constant matrix (nested list / array; a scalar for m = 1).
        name: used in error messages.

    Raises:
        ConfigError: n, m not positive integers with m < n, or B missing.
    """

    def __init__(self, num_states: int, num_inputs: int, *, f1=None, f2=None, B=None, name: str = "PlantModel"):
        for nm, v in (("num_states", num_states), ("num_inputs", num_inputs)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{name}: {nm}={v!r} must be a positive integer")
        n, m = int(num_states), int(num_inputs)
        if m >= n:
            raise ConfigError(f"{name}: num_inputs={m} must be < num_states={n} (class (7.1): x2 has m entries)")
        if B is None:
            raise ConfigError(f"{name}: B is required (a callable x -> m x m, or a constant matrix); "
                              "both observers of Ch. 7 assume B known")
        self.num_states, self.num_inputs, self.name = n, m, name
        self.f1_is_x2 = isinstance(f1, str) and f1 == "x2"
        if isinstance(f1, str) and not self.f1_is_x2:
            raise ConfigError(f"{name}: f1={f1!r}; allowed: a callable, 'x2' or None")
        if self.f1_is_x2 and n - m != m:
            raise ConfigError(f"{name}: f1='x2' needs n - m = m; got n={n}, m={m}")
        if self.f1_is_x2:
            f1 = lambda x: np.array(x[m:], dtype=float)  # noqa: E731
        self._f1, self._f2 = f1, f2
        self.has_f1, self.has_f2 = f1 is not None, f2 is not None
        if callable(B):
            self._B, self.B_constant = B, None
        else:
            self.B_constant = as_matrix(name, "B", B, rows=m, cols=m)
            self._B = None

    def f1(self, x) -> np.ndarray:
        if self._f1 is None:
            raise ConfigError(f"{self.name}: f1 is not known (give f1= or use learn_f1)")
        return np.asarray(self._f1(x), dtype=float).reshape(-1)

    def f2(self, x) -> np.ndarray:
        if self._f2 is None:
            raise ConfigError(f"{self.name}: f2 is not known (give f2= or use model='dnn')")
        return np.asarray(self._f2(x), dtype=float).reshape(-1)

    def B(self, x) -> np.ndarray:
        if self.B_constant is not None:
            return self.B_constant
        return np.asarray(self._B(x), dtype=float)


def duffing_model(eta_d: float = 1.0, *, known_f2: bool = True) -> PlantModel:
    """The Duffing oscillator (2.3) as a :class:`PlantModel`: n = 2, m = 1, f1 = x2,
    f2 = x1 - x1^3 - eta_d x2, B = 1 (``known_f2=False``: f2 unknown, for the DNN UIO)."""
    from dnnism_drake.plants.duffing import duffing_f2

    eta = float(eta_d)
    return PlantModel(2, 1, f1="x2",
                      f2=(lambda x: np.array([duffing_f2(x, eta)])) if known_f2 else None,
                      B=[[1.0]], name="duffing_model")


# ---------------------------------------------------------------------------------- laws
def pi_injection(K_PI, e_xi, out=None) -> np.ndarray:
    """v_n = K_P e + K_I int e = [K_P K_I] [e; int e] (the PI observer injection of Sec. 7.4; any v_n
    that stabilises e = x - x_hat when Delta u = 0 is allowed by (7.3)).

    Args:
        K_PI: the m x 2n matrix [K_P K_I].
        e_xi: [e; xi] (2n), xi = int e dt.
    """
    out = np.empty(np.shape(K_PI)[0]) if out is None else out
    return np.dot(K_PI, e_xi, out=out)


def fault_estimate(v_eq, B_x, B_xhat) -> np.ndarray:
    """Delta u_hat = B(x)^-1 B(x_hat) v_eq_hat (Thm 7.1)."""
    B_x, B_xhat = np.asarray(B_x, dtype=float), np.asarray(B_xhat, dtype=float)
    return np.linalg.solve(B_x, B_xhat @ np.asarray(v_eq, dtype=float))


def sigma_rate(C1, C2, f_true, phi_hat, B_x, B_xhat, delta_u, v_r) -> np.ndarray:
    """The sliding dynamics of proof B.7/B.8, an independent reference for tests:
    sigma' = C1 [f1 - Phi_hat^[1]] + C2 [f2 - Phi_hat^[2] + B(x) Delta u - B(x_hat) v_r]
    (the model-based case is Phi_hat = f: sigma' = C2 [B(x) Delta u - B(x_hat) v_r])."""
    f_true, phi_hat = np.asarray(f_true, dtype=float), np.asarray(phi_hat, dtype=float)
    p = np.shape(C1)[1]
    return (np.asarray(C1) @ (f_true[:p] - phi_hat[:p])
            + np.asarray(C2) @ (f_true[p:] - phi_hat[p:] + np.asarray(B_x) @ np.asarray(delta_u, dtype=float)
                                - np.asarray(B_xhat) @ np.asarray(v_r, dtype=float)))


# ---------------------------------------------------------------------------------- config
@dataclasses.dataclass
class UioConfig:
    """The ISM unknown-input observer (S7a) and the DNN-ISM UIO (S7b). Plant-neutral: rho and
    the network's learning rate are not set by default; :func:`duffing_uio_config` gives the
    Sec. 7.4 set-up.

    Attributes:
        period: the sampling period Ts [s] of the discrete update; 1e-4 (spec §3.1: not given,
            the Ch. 5 simulations use 1e-4).
        num_states, num_inputs: n and m; 0 = taken from the plant model (a value that differs
            from the model's raises ConfigError).
        model: ``"known"`` (S7a: f1, f2, B known, (7.2)-(7.7)) or ``"dnn"`` (S7b: B known, the
            drift learned, (7.8)-(7.15)).
        c1, c2, C1, C2: the sliding matrices of sigma0 = C1 e1 + C2 e2 (7.5): C1 (m x (n-m))
            and C2 (m x m, Ass. 5.4: C2 B positive definite) as nested lists, or empty for
            c1 I / c2 I (c1 I needs n - m = m). Sec. 7.4: C1 = C2 = 1.
        K_P, K_I: the m x n gains of the PI injection v_n = K_P e + K_I int e (Sec. 7.4:
            [2 2] and [0.5 0.5]); empty = zero (no v_n: x_hat then follows x only through
            v_r).
        rho: the switching gain rho > 0 of (7.4) (Sec. 7.4: 0.175); nan = not set. Thm 7.1
            needs rho > ||C2|| gamma_hi delta_bar/(lambda(C2) gamma) (0.15 there).
        mu: the time constant of the equivalent-injection filter (7.7) [s], 0.01 (Sec. 7.4);
            discretised exactly (ZOH), like (2.75)/(5.68).
        switching: ``"unit_vector"`` (7.4) or ``"boundary_layer"``, v_r = rho sigma/(||sigma|| +
            eps_bl) (the (5.70) option of spec §2.5; not used in Ch. 7).
        eps_bl: the boundary-layer width [NOT IN DISSERTATION for Ch. 7]; 1e-3.
        observer_drift: the reading of the lost (7.8) (P7-1; ``model="dnn"`` only, the
            model-based observer is always (7.2), d = f(x_hat)): ``"dnn_at_x"`` (A, default: the
            only reading whose x_hat converges and which keeps the DNN input the plant state),
            ``"dnn_at_xhat"`` (B) or ``"zero"`` (D, the most literal reading of "0_{n-m}").
            sigma, the weights and v_eq_hat do not depend on it (T7-6).
        learn_f1: ``model="dnn"``: the network also estimates f1 (heads (n-m, m), cotangent
            C^T sigma, (7.12a)); False (default): f1 is known from the model and the network
            outputs f2 only (Sec. 5.5.1 / 7.4: "Phi only estimates f2"; cotangent C2^T sigma).
        phi: the drift network (architecture, Gamma = gamma I, init std, projection V_bar,
            alpha). The learning rate is not set by default (10 in Sec. 7.4).
        seed: seed of the initial weights (numpy default_rng).
        adapt_weights: False freezes the weights at their initial values.
        gain_adaptation: the two-phase mode of Thm 7.3 (the window trigger t1, then frozen
            weights and (7.14a)); off by default: Sec. 7.4 reports a constant rho (P7-3).
        rho_bar: the cap of (7.14a); 0 = 20 rho [NOT REPORTED; the GainConfig rule].
        alpha_rho: alpha_rho > 0 of (7.14a) [NOT REPORTED]; 0.1.
        gamma_lo: the lower eigenvalue bound gamma of B (Ass. 5.2) in (7.14a); needed only
            with ``gain_adaptation`` (1 for the Duffing, B = 1); 0 = not set.
        varsigma, t_min, window: the trigger of spec §2.5 [NOT IN DISSERTATION]: t1 is the
            first sample with t - t0 >= t_min and ||sigma|| < varsigma on every sample of the
            last ``window`` seconds (1e-3, 1 s, 1 s).
        xhat0: x_hat(t0); empty (default) = x(t0) as in (7.2). z(t0) is set to sigma0(t0), so
            sigma(t0) = 0 in either case (the ISM anchor (2.69)).
        check_finite: raise SimulationError on NaN/inf in the observer state.
    """

    period: float = 1e-4
    num_states: int = 0
    num_inputs: int = 0
    model: str = "known"
    c1: float = 1.0
    c2: float = 1.0
    C1: list[list[float]] = dataclasses.field(default_factory=list)
    C2: list[list[float]] = dataclasses.field(default_factory=list)
    K_P: list[list[float]] = dataclasses.field(default_factory=list)
    K_I: list[list[float]] = dataclasses.field(default_factory=list)
    rho: float = _UNSET
    mu: float = 0.01
    switching: str = "unit_vector"
    eps_bl: float = 1e-3
    observer_drift: str = "dnn_at_x"
    learn_f1: bool = False
    phi: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    seed: int = 0
    adapt_weights: bool = True
    gain_adaptation: bool = False
    rho_bar: float = 0.0
    alpha_rho: float = 0.1
    gamma_lo: float = 0.0
    varsigma: float = 1e-3
    t_min: float = 1.0
    window: float = 1.0
    xhat0: list[float] = dataclasses.field(default_factory=list)
    check_finite: bool = True

    def validate(self, where: str = "UioConfig") -> None:
        """Checks the fields that do not need the plant model (the sizes are checked by
        :meth:`matrices` / :class:`UioCore`); raises ConfigError naming the field."""
        check_positive(where, "period", self.period)
        for name in ("num_states", "num_inputs"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise ConfigError(f"{where}.{name}={v!r} must be an integer >= 0 (0 = from the plant model)")
        if self.model not in UIO_MODELS:
            raise ConfigError(f"{where}.model={self.model!r}; allowed: {UIO_MODELS}")
        if isinstance(self.rho, float) and math.isnan(self.rho):
            raise ConfigError(f"{where}.rho is not set (nan): it depends on the fault bound (Thm 7.1: rho > "
                              "||C2|| gamma_hi delta_bar/(lambda(C2) gamma)); duffing_uio_config() uses 0.175")
        check_positive(where, "rho", self.rho)
        check_positive(where, "mu", self.mu)
        if self.switching not in UIO_SWITCHING:
            raise ConfigError(f"{where}.switching={self.switching!r}; allowed: {UIO_SWITCHING}")
        check_positive(where, "eps_bl", self.eps_bl)
        if self.observer_drift not in OBSERVER_DRIFTS:
            raise ConfigError(f"{where}.observer_drift={self.observer_drift!r}; allowed: {OBSERVER_DRIFTS}")
        if self.model == "dnn":
            self.phi.validate(f"{where}.phi")
            self.phi.require_learning_rate(f"{where}.phi")
        if int(self.seed) != self.seed:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer")
        check_positive(where, "rho_bar", self.rho_bar, allow_zero=True)
        check_positive(where, "alpha_rho", self.alpha_rho)
        check_positive(where, "gamma_lo", self.gamma_lo, allow_zero=True)
        if self.gain_adaptation:
            if self.gamma_lo == 0.0:
                raise ConfigError(f"{where}.gamma_lo is not set (0): gain_adaptation=True ((7.14a)) needs the lower "
                                  "eigenvalue bound of B (1 for the Duffing)")
            if 0.0 < self.rho_bar < self.rho:
                raise ConfigError(f"{where}.rho_bar={self.rho_bar!r} must be >= rho={self.rho!r}")
        check_positive(where, "varsigma", self.varsigma)
        check_positive(where, "t_min", self.t_min, allow_zero=True)
        check_positive(where, "window", self.window, allow_zero=True)

    def gain_config(self) -> GainConfig:
        """The :class:`GainConfig` of (7.14a) (``law="observer"``, or ``"constant"``)."""
        return GainConfig(rho1=float(self.rho), rho2=0.0, law="observer" if self.gain_adaptation else "constant",
                          adapt_in="phase2", gamma_lo=float(self.gamma_lo) if self.gain_adaptation else 0.0,
                          alpha_rho=float(self.alpha_rho), rho1_bar=float(self.rho_bar))


def duffing_uio_config(model: str = "dnn", **overrides) -> UioConfig:
    """The Sec. 7.4 observer on the Duffing oscillator (spec-ch7-8 §3.1), with field overrides.

    n = 2, m = 1, C1 = C2 = 1, v_n = [2 2] e + [0.5 0.5] int e, rho = 0.175, mu = 0.01,
    Ts = 1e-4; ``model="dnn"``: 2 x 16 tanh, Gamma = 10, init N(0, 0.3^2) [UNSURE], V_bar = 50
    per block with alpha = 1 [UNSURE], seed 0, f1 = x2 known; gamma_lo = 1 (B = 1).
    """
    cfg = UioConfig(
        period=1e-4, num_states=2, num_inputs=1, model=model,
        C1=[[1.0]], C2=[[1.0]], K_P=[[2.0, 2.0]], K_I=[[0.5, 0.5]],
        rho=0.175, mu=0.01,
        phi=NetworkConfig(hidden=[16, 16], learning_rate=10.0, init_std=0.3, bound=50.0, alpha_fraction=0.02),
        seed=0, gamma_lo=1.0,
    )
    return dataclasses.replace(cfg, **overrides)


# ---------------------------------------------------------------------------------- layout
class UioLayout:
    """Named slices of the observer's flat state.

    The first ``num_signals`` entries are the signals OF SAMPLE k (computed from x_k, u_k and
    the observer state at t_k; the LeafSystem outputs them): ``x_hat`` (n: x_hat_k),
    ``sigma``, ``sigma0``, ``z`` (m each, at t_k), ``v``, ``v_n``, ``v_r`` (m each: the
    injection applied on [t_k, t_k+1)), ``v_eq_hat`` (m: the filter state at t_k), ``fault_hat``
    (m: B(x_k)^-1 B(x_hat_k) v_eq_hat_k), ``phi_hat`` (n_f: the drift estimate at x_k, f2(x_k)
    in the model-based mode), ``rho``, ``phase`` (1: 1 adapt weights, 2 frozen / adapt rho),
    ``t1`` (-1 until the trigger), ``projection_count`` (cumulative block activations). Then the internal
    state at t_{k+1}: ``initialized``, ``t0``, ``theta_norm2`` (||theta||^2, for the projection
    pre-check), ``below``, ``below_since``, ``xh`` (n), ``zz``
    (m), ``veq`` (m), ``e`` (n: e_k, scratch kept next to xi), ``xi`` (n: int e), ``rho_hat``
    (2: GainLaw's (rho1, rho2 = 0)),
    ``phase_s``, ``t1_s`` and ``theta`` (the Mlp weights, column-major vec per layer).
    """

    SIGNALS = ("x_hat", "z", "v_eq_hat", "phase", "t1", "rho", "sigma", "sigma0", "v", "v_n", "v_r", "fault_hat",
               "phi_hat", "projection_count")

    def __init__(self, n: int, m: int, n_f: int, n_theta: int):
        # (x_hat, z, v_eq_hat, phase, t1, rho) and (xh, zz, veq, phase_s, t1_s, rho_hat[0]) are in the
        # same order: one copy per sample
        sizes = dict(x_hat=n, z=m, v_eq_hat=m, phase=1, t1=1, rho=1, sigma=m, sigma0=m, v=m, v_n=m, v_r=m,
                     fault_hat=m, phi_hat=n_f, projection_count=1,
                     initialized=1, t0=1, theta_norm2=1, below=1, below_since=1, xh=n, zz=m, veq=m, phase_s=1,
                     t1_s=1, rho_hat=2, e=n, xi=n, theta=n_theta)
        self.names, self.sizes = list(sizes), sizes
        start = 0
        for name, size in sizes.items():
            setattr(self, name, slice(start, start + size))
            start += size
        self.size = start
        self.num_signals = self.projection_count.stop
        self.signals = slice(0, self.num_signals)
        self.internal = slice(self.num_signals, self.size)
        for name in ("rho", "phase", "t1", "projection_count", "initialized", "t0", "theta_norm2", "below",
                     "below_since", "phase_s", "t1_s"):
            setattr(self, "i_" + name, getattr(self, name).start)


# ---------------------------------------------------------------------------------- core
class UioCore:
    """Immutable configuration + state layout + :meth:`step`: the numerics of one observer.

    Args:
        config: a :class:`UioConfig` (validated here).
        plant_model: a :class:`UioModel` (e.g. :class:`PlantModel`, :func:`duffing_model`).
        name: the block name used in error messages.

    Attributes:
        n, m, p: sizes (p = n - m); ``n_f``: the network output size (m, or n with learn_f1).
        C1, C2, C, K_P, K_I: the matrices.
        layout: the :class:`UioLayout`; ``buffer``: a state-sized scratch array that
            :meth:`step` works in (pass it as ``state`` for the no-copy path).
        network: the :class:`AdaptiveNetwork` (None in the model-based mode).

    Raises:
        ConfigError: a size that does not match (n, m of the model, C1, C2, K_P, K_I, the
            outputs of f1, f2, B at x = 0 or x_hat0), C2 B(0) not positive definite (Ass. 5.4),
            or a model that lacks what the mode needs.
    """

    def __init__(self, config: UioConfig, plant_model, *, name: str = "UnknownInputObserver"):
        if not isinstance(config, UioConfig):
            raise ConfigError(f"{name}: config={config!r} must be a UioConfig (e.g. duffing_uio_config())")
        config.validate()
        if not isinstance(plant_model, UioModel):
            raise ConfigError(f"{name}: plant_model={plant_model!r} must provide num_states, num_inputs, B_constant, "
                              "has_f1, has_f2, f1(x), f2(x), B(x) (see PlantModel)")
        self.config, self.model_obj, self.name = config, plant_model, name
        n, m = int(plant_model.num_states), int(plant_model.num_inputs)
        for field, v, want in (("num_states", config.num_states, n), ("num_inputs", config.num_inputs, m)):
            if v not in (0, want):
                raise ConfigError(f"{name}: UioConfig.{field}={v!r} does not match the plant model's {want}")
        if not 1 <= m < n:
            raise ConfigError(f"{name}: the plant model has n={n}, m={m}; class (7.1) needs 1 <= m < n")
        self.n, self.m, self.p = n, m, n - m
        self.known = config.model == "known"
        self.learn_f1 = bool(config.learn_f1) and not self.known
        where = "UioConfig"
        if self.known and not (plant_model.has_f1 and plant_model.has_f2):
            raise ConfigError(f"{name}: UioConfig.model='known' needs f1 and f2 in the plant model "
                              f"(has_f1={plant_model.has_f1}, has_f2={plant_model.has_f2}); use model='dnn'")
        if not self.known and not self.learn_f1 and not plant_model.has_f1:
            raise ConfigError(f"{name}: the plant model has no f1; set UioConfig.learn_f1=True (the network "
                              "estimates [f1; f2], (7.12a))")
        self.C1, self.C2 = sliding_matrices(n, m, c1=config.c1, c2=config.c2, C1=config.C1 or None,
                                            C2=config.C2 or None, where=where)
        self.C = np.hstack([self.C1, self.C2])
        self.K_P = as_matrix(where, "K_P", config.K_P, rows=m, cols=n) if config.K_P else np.zeros((m, n))
        self.K_I = as_matrix(where, "K_I", config.K_I, rows=m, cols=n) if config.K_I else np.zeros((m, n))
        self.K_PI = np.hstack([self.K_P, self.K_I])
        self.xhat0 = None
        if config.xhat0:
            self.xhat0 = np.asarray(config.xhat0, dtype=float)
            if self.xhat0.shape != (n,) or not np.all(np.isfinite(self.xhat0)):
                raise ConfigError(f"{where}.xhat0={config.xhat0!r} must be empty or have n = {n} finite entries")
        self.Ts = float(config.period)
        # ---- the model: sizes checked once at x = 0
        x_chk = np.zeros(n) if self.xhat0 is None else self.xhat0
        self.B_const = None if plant_model.B_constant is None else np.asarray(plant_model.B_constant, dtype=float)
        B0 = np.asarray(plant_model.B(x_chk), dtype=float) if self.B_const is None else self.B_const
        if B0.shape != (m, m):
            raise ConfigError(f"{name}: the plant model's B(x) has shape {B0.shape}; expected (m, m) = ({m}, {m})")
        A = self.C2 @ B0
        lam = float(np.min(np.linalg.eigvalsh(0.5 * (A + A.T)))) if np.all(np.isfinite(A)) else math.nan
        if not lam > 0.0:
            raise ConfigError(f"{name}: C2 B(x) is not positive definite at x = {x_chk.tolist()!r} (smallest "
                              f"eigenvalue of its symmetric part {lam:.3g}); Ass. 5.4 (check UioConfig.C2)")
        if plant_model.has_f1 and (self.known or not self.learn_f1):
            s = np.asarray(plant_model.f1(x_chk), dtype=float).reshape(-1).size
            if s != n - m:
                raise ConfigError(f"{name}: the plant model's f1(x) has size {s}; expected n - m = {n - m}")
        if self.known:
            s = np.asarray(plant_model.f2(x_chk), dtype=float).reshape(-1).size
            if s != m:
                raise ConfigError(f"{name}: the plant model's f2(x) has size {s}; expected m = {m}")
        self._f1 = plant_model.f1 if plant_model.has_f1 else None
        self._f1_x2 = bool(getattr(plant_model, "f1_is_x2", False)) and self.p == m
        self._f2 = plant_model.f2 if plant_model.has_f2 else None
        self._B = plant_model.B
        # ---- the laws (library objects)
        self.sliding_law = IntegralSlidingLaw(self.C1, self.C2, self.Ts)     # sigma = C e - z, z += Ts(C1 y1 + C2 y2)
        self._sw_law, self._eps_bl = config.switching, float(config.eps_bl)
        self._a_f = lowpass_factor(self.Ts, config.mu)
        self.gain_law = GainLaw(config.gain_config(), self.C2, self.Ts, f"{where}.gain")
        self._gain_adapt = bool(config.gain_adaptation)
        self._sup = (float(config.varsigma), float(config.t_min), float(config.window))
        self._drift = config.observer_drift
        self._check = bool(config.check_finite)
        # ---- the network
        self.network = None
        n_theta = 0
        self.n_f = m
        if not self.known:
            self.n_f = n if self.learn_f1 else m
            net = config.phi.make_mlp(n, self.n_f, heads=(n - m, m) if self.learn_f1 else None)
            theta0 = net.init_params(np.random.default_rng(int(config.seed)), std=config.phi.init_std)
            self.network = AdaptiveNetwork(net, config.phi, theta0, where=f"{name}: {where}.phi")
            self.cotangents = Cotangents(self.C1, self.C2, self.learn_f1)      # C^T sigma or C2^T sigma
            n_theta = net.num_params
        self.layout = UioLayout(n, m, self.n_f, n_theta)
        self.buffer = np.zeros(self.layout.size)
        self._bind(self.buffer)

    # ------------------------------------------------------------------ set-up
    def _bind(self, buf):
        L = self.layout
        self._v = v = {name: buf[getattr(L, name)] for name in L.names}
        self._views = tuple(v[k] for k in ("xh", "zz", "xi", "veq", "x_hat", "z", "sigma", "sigma0", "v_n", "v_r", "v",
                                           "v_eq_hat", "fault_hat", "phi_hat", "rho_hat"))
        self._idx = (L.i_initialized, L.i_t0, L.i_rho, L.i_phase, L.i_phase_s, L.i_t1, L.i_t1_s)
        self._adapt_on = self.network is not None and bool(self.config.adapt_weights)
        self._pre_s = buf[L.x_hat.start:L.rho.stop]                 # x_hat_k, z_k, v_eq_hat_k, phase, t1, rho ...
        self._pre_i = buf[L.xh.start:L.rho_hat.start + 1]           # ... copied from the internal state
        self._unit = self.config.switching == "unit_vector"
        n, m = self.n, self.m
        self._e = buf[L.e]
        self._e_xi = buf[L.e.start:L.xi.stop]
        self._ts_e = np.zeros(n)
        self._d = np.zeros(n)
        self._phi = np.zeros(n)
        self._y1, self._y2 = np.zeros(n - self.m), np.zeros(self.m)     # observer_rates buffers
        self._rate = np.zeros(n)
        self._uv = np.zeros(m)
        self._zero_n = np.zeros(n)
        # the explicit-Euler steps of x_hat (constant B) and xi as matrix products (a fused layout)
        self._M_xi = np.hstack([self.Ts * np.eye(n), np.eye(n)])
        self._M_xh = self._w_xh = None
        if self.B_const is not None:
            TsB = np.vstack([np.zeros((n - m, m)), self.Ts * self.B_const])
            self._M_xh = np.hstack([np.eye(n), self.Ts * np.eye(n), TsB, TsB])
            self._w_xh = np.zeros(2 * n + 2 * m)
        if self.network is not None:
            an = self.network
            th = buf[L.theta]
            # a workspace whose theta IS the state's weights: forward/vjp without copies
            from dnnism_drake.networks import MlpWorkspace

            self._ws = MlpWorkspace(an.net, theta=th)
            self._th = th
            self._scale = self.Ts * an.gamma                       # Ts Gamma (structural entries: grad is 0)
            self._g = np.zeros(self.n_f)
            self._min_bound2 = float(np.min(an.bounds)) ** 2
            self._min_radius2 = float(np.min(an.radius)) ** 2

    def initial_state(self) -> np.ndarray:
        """The state before the first sample: theta(t0), rho = rho (constant until t1), phase 1,
        t1 = -1; x_hat and z are set from x(t0) at the first sample."""
        L = self.layout
        s = np.zeros(L.size)
        r1, r2 = self.gain_law.initial()
        s[L.rho_hat] = (r1, r2)
        s[L.i_rho] = r1
        s[L.i_phase] = s[L.i_phase_s] = 1.0
        s[L.i_t1] = s[L.i_t1_s] = -1.0
        if self.network is not None:
            s[L.theta] = self.network.theta0
            s[L.i_theta_norm2] = float(self.network.theta0 @ self.network.theta0)
        return s

    def weights(self, state) -> np.ndarray:
        """theta (Mlp layout, a copy) of ``state``."""
        return np.array(np.asarray(state)[self.layout.theta])

    def norm_ratio(self, state) -> float:
        """max_b ||theta_b||/(V_bar_b + alpha_b) of the weights in ``state`` (<= 1 with the
        projection and the re-projection on; 0 without a network)."""
        if self.network is None:
            return 0.0
        return self.network.norm_ratio(np.asarray(state)[self.layout.theta])

    def drift_estimate(self, state, x) -> np.ndarray:
        """The network estimate Phi_hat(x) (n_f) with the weights in ``state`` (no side effects)."""
        if self.network is None:
            return self._f2(x).copy()
        return self.network.forward(np.asarray(state)[self.layout.theta], np.asarray(x, dtype=float))

    # ------------------------------------------------------------------ step
    def step(self, state, x, u, t: float) -> np.ndarray:
        """Advances ``state`` in place by one sample at t_k with x = x(t_k) and u = u_k (the
        applied nominal control, held on [t_k, t_k+1)); returns ``state``.

        Raises:
            SimulationError: NaN/inf in x or in the observer state (block name and t).
        """
        if type(x) is not np.ndarray or x.dtype != np.float64:
            x = np.asarray(x, dtype=float)
        if type(u) is not np.ndarray or u.dtype != np.float64:
            u = np.asarray(u, dtype=float)
        if state is not self.buffer:
            self.buffer[:] = state
            self._step(x, u, float(t))
            state[:] = self.buffer
            return state
        self._step(x, u, float(t))
        return state

    def _step(self, x, u, t):
        b = self.buffer
        p, Ts = self.p, self.Ts
        (xh, zz, xi, veq, xh_s, z_s, sig, sig0, vn, vr, vv, veq_s, fh_s, phi_s, rho_hat) = self._views
        (i_init, i_t0, i_rho, i_phase, i_phase_s, i_t1, i_t1_s) = self._idx
        sliding = self.sliding_law
        e = self._e
        # 0. first sample: x_hat(t0) = x(t0) (7.2), z(t0) = sigma0(t0) so that sigma(t0) = 0 (2.69)
        if b[i_init] == 0.0:
            xh[:] = x if self.xhat0 is None else self.xhat0
            sliding.anchor(np.subtract(x, xh, out=e), zz)
            b[i_init] = 1.0
            b[i_t0] = t
        # 1. the signals of sample k
        self._pre_s[:] = self._pre_i                                      # x_hat_k, z_k, v_eq_hat_k, phase, t1, rho
        np.subtract(x, xh, out=e)
        sliding.sigma(e, zz, sig)                                         # sigma = C e - z  (7.9)
        np.dot(self.C, e, out=sig0)                                       # sigma0 = C e      (7.5)
        s_norm = math.sqrt(float(sig.dot(sig)))
        pi_injection(self.K_PI, self._e_xi, vn)
        rho = float(b[i_rho])
        phase = float(b[i_phase])
        if self._unit:                                                    # (7.4), sign +1 (P7-6)
            unit_vector(sig, rho, vr, sign=1.0, norm=s_norm)
        else:
            switching_law(self._sw_law, sig, rho, eps_bl=self._eps_bl, sign=1.0, out=vr, norm=s_norm)
        np.add(vn, vr, out=vv)                                            # v = v_n + v_r     (7.3)
        if self.B_const is not None:
            Bx = Bxh = self.B_const
            fh_s[:] = veq
        else:
            Bx, Bxh = np.asarray(self._B(x), dtype=float), np.asarray(self._B(xh), dtype=float)
            fh_s[:] = fault_estimate(veq, Bx, Bxh)
        # 2. the drift at x (Phi) and the observer's drift d
        phi, d = self._phi, self._d
        if self.known:
            if self._f1_x2:
                phi[:p] = x[p:]
                d[:p] = xh[p:]
            else:
                phi[:p] = self._f1(x)
                d[:p] = self._f1(xh)
            phi[p:] = self._f2(x)
            d[p:] = self._f2(xh)
            phi_s[:] = phi[p:]
        else:
            ws = self._ws
            drift = self._drift
            if drift == "dnn_at_xhat":                                    # reading B: Phi_hat(x_hat) first
                yh = ws.forward(xh)
                if self.learn_f1:
                    d[:] = yh
                else:
                    d[:p] = xh[p:] if self._f1_x2 else self._f1(xh)
                    d[p:] = yh
            y = ws.forward(x)                                             # the cache at x stays for the VJP
            phi_s[:] = y
            if self.learn_f1:
                phi[:] = y
            else:
                phi[:p] = x[p:] if self._f1_x2 else self._f1(x)
                phi[p:] = y
            if drift == "dnn_at_x":                                       # reading A (default): d = Phi
                d = phi
            elif drift == "zero":                                         # reading D (d stays 0)
                d = self._zero_n
        # 3. z' of (7.6)/(7.10), x_hat' of (7.2)/(7.8): explicit Euler
        y1, y2 = observer_rates(phi, d, Bx, Bxh, u, vn, p, self._y1, self._y2)
        sliding.advance(zz, y1, y2)                                       # z += Ts (C1 y1 + C2 y2)
        if self._M_xh is not None:
            # constant B: x_hat + Ts (d + [0; B (u + v)]) as ONE product [I | Ts I | Ts B~ | Ts B~] [x_hat; d; u; v]
            w, n = self._w_xh, self.n
            w[:n] = xh
            w[n:2 * n] = d
            w[2 * n:2 * n + self.m] = u
            w[2 * n + self.m:] = vv
            xh[:] = self._M_xh.dot(w, out=self._rate)
        else:
            rate = np.multiply(d, Ts, out=self._rate)
            rate[p:] += (Ts * Bxh).dot(np.add(u, vv, out=self._uv))
            xh += rate
        xi[:] = self._M_xi.dot(self._e_xi, out=self._ts_e)                # xi + Ts e = [Ts I | I] [e; xi]
        lowpass_update(veq, vr, self._a_f)                                # (7.7), exact ZOH
        # 4. weights (7.11)-(7.12), phase 1 only
        if self._adapt_on and phase == 1.0:
            self._adapt(sig)
        # 5. gain (7.14a) after t1, and the trigger of spec §2.5
        if self._gain_adapt:
            self._gain_step(phase, s_norm, t)
        if self._check and not math.isfinite(s_norm):                 # NaN/inf reach sigma one sample later
            check_finite(self.name, t, x=x, x_hat=xh, sigma=sig, z=zz)
            raise SimulationError(f"{self.name}: non-finite value at t = {t:.6g} s")

    def _gain_step(self, phase, s_norm, t):
        b, L = self.buffer, self.layout
        if self.gain_law.adapts(phase):
            self.gain_law.step(self._views[-1], s_norm, 0.0)
        if phase == 1.0:
            varsigma, t_min, window = self._sup
            ph, below, since, switched = supervisor_step(phase, b[L.i_below], b[L.i_below_since], t, b[L.i_t0],
                                                         s_norm, varsigma=varsigma, t_arm=t_min, t_dwell=window)
            b[L.i_below], b[L.i_below_since] = below, since
            if switched:
                b[L.i_phase_s] = ph
                b[L.i_t1_s] = t

    def _adapt(self, sig):
        """theta <- R(theta + Ts proj(Gamma Lambda^T g)) with g = C^T sigma or C2^T sigma (7.11)-(7.12),
        using the workspace's cache of the forward pass at x (AdaptiveNetwork's projection)."""
        an, th, b, L = self.network, self._th, self.buffer, self.layout
        cot = self.cotangents
        g = cot.drift(sig, self._g) if self.learn_f1 else cot.c2t_e(sig)    # C^T sigma | C2^T sigma (no copy)
        tau = self._ws.vjp(g)
        tau *= self._scale                                                 # Ts Gamma Lambda^T g
        # every block norm <= ||theta||: inside the smallest V_bar the rate projection is the identity,
        # inside the smallest V_bar + alpha no block needs the re-projection
        if an.projection and b[L.i_theta_norm2] >= self._min_bound2:
            b[L.i_projection_count] += an.project_rate(th, tau)
        th += tau
        total2 = float(th.dot(th))
        if total2 > self._min_radius2 and an.reproject:
            count = an.reproject_theta(th)
            if count:
                b[L.i_projection_count] += count
                total2 = float(th.dot(th))
        b[L.i_theta_norm2] = total2
