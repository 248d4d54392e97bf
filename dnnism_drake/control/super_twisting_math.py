"""The super-twisting algorithm (STA), sampled, pure numpy (never imports pydrake).

Beyond the dissertation: the super-twisting algorithm is NOT written out in the dissertation
(spec-ch7-8 §2.10, spec-ch2-4 §1.13: Ch. 2 only gives the 2-SM examples (2.81a)/(2.81b) and
Ch. 7-8 do not use it). The law is the literature form of Levant's 1993 paper on sliding order
and sliding accuracy, with the gain rule of Moreno and Osorio's 2012 strict-Lyapunov analysis
(cited in words only; no code copied):

    u = −k1 |σ|^{1/2} sign(σ) + v,      v' = −k2 sign(σ)                      (STA)

per component of σ ∈ R^m. For σ' = u + d with |d'| ≤ L, the standard gains are
k1 = 1.5 √L, k2 = 1.1 L (:func:`standard_gains`); then σ = σ' = 0 is reached in finite time and
v → −d (v is an estimate of the equivalent control). Unlike the relay (2.5), u is continuous
in time: the discontinuity sits in v', so v (and u) has no jump.

Sampled form (explicit Euler, period Ts): with σ_k the sample at t_k,

    u_k     = −k1 |σ_k|^{1/2} sign(σ_k) + v_k          (held on [t_k, t_k + Ts))
    v_{k+1} = v_k − Ts k2 sign(σ_k)

(:func:`sta_step`). With a sampled σ the 2-sliding accuracy is |σ| = O(Ts²), |σ'| = O(Ts)
(Levant 1993), against |σ| = O(Ts) for the sampled relay.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, as_matrix, check_positive, check_positive_array

#: The ways of choosing (k1, k2): from a bound L (:func:`standard_gains`) or given by the user.
STA_GAIN_MODES = ("standard", "user")
#: Where σ comes from: ``"state"`` computes σ = C (x − x*) from inputs x, x_ref (as
#: :class:`~dnnism_drake.control.smc.SmcBaseline`); ``"sigma"`` takes σ on an input port.
STA_INPUT_MODES = ("state", "sigma")


def standard_gains(L) -> tuple[np.ndarray, np.ndarray]:
    """The standard STA gains k1 = 1.5 √L, k2 = 1.1 L for σ' = u + d, |d'| ≤ L (Levant; Moreno-Osorio).

    Args:
        L: the bound L > 0 on |d'| (a scalar or one per channel).
    Returns:
        (k1, k2) as float arrays of L's shape (at least 1-D).
    """
    L = check_positive_array("standard_gains", "L", L)
    return 1.5 * np.sqrt(L), 1.1 * L


def sta_output(sigma, v, k1) -> np.ndarray:
    """u = −k1 |σ|^{1/2} sign(σ) + v per component (sign(0) = 0)."""
    s = np.asarray(sigma, dtype=float)
    return -np.asarray(k1, dtype=float) * np.sqrt(np.abs(s)) * np.sign(s) + np.asarray(v, dtype=float)


def sta_step(sigma, v, k1, k2, period: float) -> tuple[np.ndarray, np.ndarray]:
    """One sampled STA step (explicit Euler): returns (u_k, v_{k+1}) from σ_k and v_k.

    u_k = −k1 |σ_k|^{1/2} sign(σ_k) + v_k,  v_{k+1} = v_k − Ts k2 sign(σ_k).
    """
    s = np.asarray(sigma, dtype=float)
    u = sta_output(s, v, k1)
    v_next = np.asarray(v, dtype=float) - float(period) * np.asarray(k2, dtype=float) * np.sign(s)
    return u, v_next


@dataclasses.dataclass
class SuperTwistingConfig:
    """Config of the sampled super-twisting controller (beyond the dissertation).

    Attributes:
        gains: ``"standard"``: k1 = 1.5 √L, k2 = 1.1 L from ``L`` (:func:`standard_gains`);
            ``"user"``: ``k1`` and ``k2`` as given.
        L: the bound on |d'| of σ' = u + d (``gains="standard"``); a scalar or one per channel;
            empty = not set (plant-specific, no generic default).
        k1: the proportional gain(s) k1 > 0 (``gains="user"``); one value or one per channel.
        k2: the integral gain(s) k2 > 0 (``gains="user"``); one value or one per channel.
        period: the sampling period Ts > 0 [s]; NaN = not set (plant-specific).
        input_mode: ``"state"``: σ = C (x − x*) from the inputs x, x_ref; ``"sigma"``: σ is an
            input port of size ``num_channels``.
        C: the sliding-surface matrix m x n (``input_mode="state"``); a flat list is one row.
        num_channels: m, the size of σ and u (``input_mode="sigma"``; ignored otherwise).
        v0: the initial integral term v(0) (one value or one per channel). 0: the STA's v
            starts from no estimate of the equivalent control [choice, literature default].

    Notes:
        [NOT IN DISSERTATION] the whole law (spec-ch7-8 §2.10). The discretisation (explicit
        Euler of v, u from the current sample) is the plain sampled STA of the literature;
        sign(0) = 0 as in :func:`~dnnism_drake.control.smc.sign0`.
    """

    gains: str = "standard"
    L: list[float] = dataclasses.field(default_factory=list)
    k1: list[float] = dataclasses.field(default_factory=list)
    k2: list[float] = dataclasses.field(default_factory=list)
    period: float = math.nan
    input_mode: str = "state"
    C: list[list[float]] = dataclasses.field(default_factory=list)
    num_channels: int = 1
    v0: list[float] = dataclasses.field(default_factory=lambda: [0.0])

    def validate(self, where: str = "SuperTwistingConfig") -> None:
        if self.gains not in STA_GAIN_MODES:
            raise ConfigError(f"{where}.gains={self.gains!r}; allowed: {STA_GAIN_MODES}")
        if self.input_mode not in STA_INPUT_MODES:
            raise ConfigError(f"{where}.input_mode={self.input_mode!r}; allowed: {STA_INPUT_MODES}")
        check_positive(where, "period", self.period)
        m = self.sizes(where)[0]
        names = ("L",) if self.gains == "standard" else ("k1", "k2")
        for name in names:
            val = getattr(self, name)
            if len(np.atleast_1d(val)) == 0:
                raise ConfigError(f"{where}.{name}={val!r} is not set (gains={self.gains!r} needs it)")
            a = check_positive_array(where, name, val)
            if a.size not in (1, m):
                raise ConfigError(f"{where}.{name}={list(val)!r} must have 1 or m = {m} entries")
        v0 = np.atleast_1d(np.asarray(self.v0, dtype=float))
        if v0.size not in (1, m) or not np.all(np.isfinite(v0)):
            raise ConfigError(f"{where}.v0={self.v0!r} must be finite with 1 or m = {m} entries")

    def sizes(self, where: str = "SuperTwistingConfig") -> tuple[int, int]:
        """(m, n): the size of σ and u, and of x (0 in ``sigma`` mode)."""
        if self.input_mode == "sigma":
            if not isinstance(self.num_channels, (int, np.integer)) or self.num_channels < 1:
                raise ConfigError(f"{where}.num_channels={self.num_channels!r} must be a positive integer")
            return int(self.num_channels), 0
        C = self.matrix(where)
        return C.shape

    def matrix(self, where: str = "SuperTwistingConfig") -> np.ndarray:
        """C as an m x n array (a flat list is one row); raises ConfigError if unset or bad."""
        if len(self.C) == 0:
            raise ConfigError(f"{where}.C={self.C!r} is not set (input_mode='state' needs C, m x n)")
        C = np.asarray(self.C, dtype=float)
        C = as_matrix(where, "C", C.reshape(1, -1) if C.ndim == 1 else C)
        if C.shape[0] > C.shape[1]:
            raise ConfigError(f"{where}.C has shape {C.shape}; expected m x n with 1 <= m <= n")
        return C

    def resolved_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """(k1, k2) per channel (size m), after :meth:`validate`."""
        m = self.sizes()[0]
        if self.gains == "standard":
            k1, k2 = standard_gains(self.L)
        else:
            k1, k2 = np.asarray(self.k1, float), np.asarray(self.k2, float)
        return np.broadcast_to(k1, (m,)).astype(float), np.broadcast_to(k2, (m,)).astype(float)


def duffing_sta_config(L: float = 0.25, period: float = 1e-4) -> SuperTwistingConfig:
    """The STA on the §5.5.1 Duffing set-up: σ = (x1 − x1*) + (x2 − x2*), standard gains from L.

    L = 0.25 is the gain ρ = 0.25 of the first-order SMC it is compared with in
    ``duffing-smc-family`` (the issue's "same L as first-order SMC ρ = 0.25") [choice].
    """
    return SuperTwistingConfig(gains="standard", L=[float(L)], period=float(period), input_mode="state",
                               C=[[1.0, 1.0]])
