"""A DNN estimator adapted online by (5.45)-(5.49) with the projection of App. A (pure numpy).

The drift network Phi_hat (5.15)-(5.17) estimates f2 (known f1, spec §2.12) or [f1; f2]
(general case); the control-effectiveness network Psi_hat estimates vec(B) (column-major,
m heads, one per column of B, (5.14c)). Both adapt, in phase 1 only, every layer j = 0..k by::

    d/dt theta = proj( Gamma ⊙ Lambda^T g )                               (5.45)-(5.49)

with Lambda^T g computed by backprop (:meth:`Mlp.vjp`, spec §2.13 I2), never with explicit
Kronecker Jacobians, and the cotangent g (:func:`drift_cotangent`, :func:`effectiveness_cotangent`)::

    Phi_hat, known f1:  g = C2^T sigma                       (§2.12; the C1 part of (5.45) vanishes)
    Phi_hat, general:   g = [C1^T sigma; C2^T sigma] = C^T sigma       (5.45)-(5.47)
    Psi_hat:            g = kron(u_n, C2^T sigma) = vec(C2^T sigma u_n^T)   (5.48)-(5.49)

Discrete time (review-ch5 §1.2 item 1): ``theta <- R(theta + Ts proj_theta(Gamma ⊙ Lambda^T g))``:
the smooth projection (5.54) of the RATE per block (each V_j, j < k, and each output head
V^[p] / U^[i]), then the Euler step, then the radial re-projection R onto
||theta_b|| <= Vbar_b + alpha_b. Both act on the ADAPTABLE entries of a block only
(:meth:`BallProjection.for_mlp <dnnism_drake.networks.BallProjection.for_mlp>`): the
structural column [0 .. 0 1] of V_j, j < k, is not a parameter (spec P10) and keeps its
value, while its 1^2 counts in ||theta_b||.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.networks import BallProjection, Mlp, MlpWorkspace
from dnnism_drake.networks.projection import project_rate_subspace, reproject_subspace  # noqa: F401 (re-export)


@dataclasses.dataclass
class NetworkConfig:
    """Architecture, learning rate, initialisation and projection of one DNN estimator.

    Attributes:
        hidden: activations per hidden layer; "16 neurons" is read as 16 activations plus the
            bias unit [UNSURE, spec §2.4]. Default [16, 16] = the Duffing nets of §5.5.1.
        activation: ``"tanh"`` or ``"sigmoid"`` [NOT REPORTED in Ch. 5 -> tanh, as in Ch. 9].
        learning_rate: the scalar Gamma = gamma I of every layer. Plant-specific, so not set
            by default (0): 10 for Phi_hat, 5 for Psi_hat in §5.5.1; 50 and 250 in §5.5.2.
            A scalar keeps the Theta = upsilon I projection exact (spec P15).
        layer_learning_rates: optional gamma_j per layer (k + 1 values) overriding
            ``learning_rate``.
        init_std: standard deviation of the i.i.d. N(0, std^2) initial weights and biases
            [NOT REPORTED -> 0.1, spec §3.1].
        projection: apply the parameter projection (App. A) [NOT REPORTED -> on, spec §2.8].
        bound: the radius Vbar (or Ubar) of every block; 0 means automatic, per block,
            max(bound_min, bound_factor ||theta_b(t0)||) [NOT REPORTED, spec §2.8].
        bound_min, bound_factor: the automatic radius rule (10 and 5, spec §2.8).
        alpha_fraction: alpha = alpha_fraction * Vbar, the width of the boundary layer B^alpha
            (0.1, spec §2.8).
        reproject: the radial re-projection after each Euler step (not in the dissertation;
            needed because the Euler step can overshoot B^alpha, spec-ch2-4 App. A).
        adapt_bias_carrier: also adapt the structural column [0..0 1] of V_j, j < k
            (literal laws; spec P10 recommends False).
    """

    hidden: list[int] = dataclasses.field(default_factory=lambda: [16, 16])
    activation: str = "tanh"
    learning_rate: float = 0.0
    layer_learning_rates: list[float] = dataclasses.field(default_factory=list)
    init_std: float = 0.1
    projection: bool = True
    bound: float = 0.0
    bound_min: float = 10.0
    bound_factor: float = 5.0
    alpha_fraction: float = 0.1
    reproject: bool = True
    adapt_bias_carrier: bool = False

    def validate(self, where: str = "NetworkConfig") -> None:
        if len(self.hidden) < 1 or any(int(h) != h or h < 1 for h in self.hidden):
            raise ConfigError(f"{where}.hidden={self.hidden!r} must list >= 1 positive integers")
        if self.activation not in ("tanh", "sigmoid"):
            raise ConfigError(f"{where}.activation={self.activation!r}; allowed: 'tanh', 'sigmoid'")
        if not self.layer_learning_rates:
            check_positive(where, "learning_rate", self.learning_rate, allow_zero=True)   # 0 = not set
        if len(self.layer_learning_rates) not in (0, len(self.hidden) + 1):
            raise ConfigError(f"{where}.layer_learning_rates={self.layer_learning_rates!r} must be empty or have "
                              f"k + 1 = {len(self.hidden) + 1} entries (one per weight matrix V_0..V_k)")
        for g in self.layer_learning_rates:
            check_positive(where, "layer_learning_rates[j]", g)
        check_positive(where, "init_std", self.init_std, allow_zero=True)
        check_positive(where, "bound", self.bound, allow_zero=True)
        check_positive(where, "bound_min", self.bound_min)
        check_positive(where, "bound_factor", self.bound_factor)
        check_positive(where, "alpha_fraction", self.alpha_fraction)

    def require_learning_rate(self, where: str = "NetworkConfig") -> None:
        """Raises ConfigError if the network is used but its learning rate is not set (0)."""
        if not self.layer_learning_rates and self.learning_rate == 0.0:
            raise ConfigError(f"{where}.learning_rate is not set (0): it depends on the plant; e.g. "
                              "duffing_config() uses 10 (Phi) and 5 (Psi), panda_sim_config() 50 and 250")

    def make_mlp(self, n_in: int, n_out: int, heads=None) -> Mlp:
        """The :class:`Mlp` of this config."""
        return Mlp(n_in=n_in, hidden=tuple(int(h) for h in self.hidden), n_out=n_out, heads=heads,
                   activation=self.activation, adapt_bias_carrier=self.adapt_bias_carrier)


#: Values of ``AdaptationErrorConfig.kind``.
ERROR_KINDS = ("linear", "blf")


@dataclasses.dataclass
class AdaptationErrorConfig:
    """The error e that drives the weight laws in place of sigma (the cotangents below).

    Attributes:
        kind: ``"linear"``: e = sigma (5.45)-(5.49) (Ch. 5, 6.A/B, 7, 9, 10); ``"blf"``: the
            barrier-Lyapunov error of scheme C (6.53)-(6.55), e = factor kappa_beta sigma with
            kappa_beta = 1/(2 (eps_sigma^2 - ||sigma||^2)) for the log-BLF
            beta = 1/2 log(eps^2/(eps^2 - ||sigma||^2)) (spec-ch6 §5.3).
        eps_sigma: the BLF bound eps_sigma > 0 of Omega_sigma (6.52); ``"blf"`` only.
        factor: the [UNSURE] factor of spec-ch6 §5.3: the printed laws show kappa_beta sigma
            (factor 1), the proof B.5 (beta' = 2 kappa_beta sigma^T sigma') needs 2 for exact
            cancellation. Default 2, from the proof: e = sigma/(eps^2 - ||sigma||^2).
        clamp: ||sigma||^2 is clamped to ``clamp`` eps^2 when a discrete step jumps past the
            barrier (spec-ch6 P18; the log is undefined there) and the violation is counted.
    """

    kind: str = "linear"
    eps_sigma: float = 0.0
    factor: float = 2.0
    clamp: float = 1.0 - 1e-6

    def validate(self, where: str = "AdaptationErrorConfig") -> None:
        if self.kind not in ERROR_KINDS:
            raise ConfigError(f"{where}.kind={self.kind!r}; allowed: {ERROR_KINDS}")
        if self.kind == "blf":
            check_positive(where, "eps_sigma", self.eps_sigma)
        check_positive(where, "factor", self.factor)
        if not 0.0 < float(self.clamp) < 1.0:
            raise ConfigError(f"{where}.clamp={self.clamp!r} must be in (0, 1)")


class AdaptationError:
    """e(sigma) of :class:`AdaptationErrorConfig` (the one implementation).

    Attributes:
        linear: True when e = sigma (callers may skip the copy).
    """

    def __init__(self, config: AdaptationErrorConfig, m: int, where: str = "AdaptationErrorConfig"):
        config.validate(where)
        self.config = config
        self.linear = config.kind == "linear"
        self._eps2 = float(config.eps_sigma) ** 2
        self._half_factor = 0.5 * float(config.factor)
        self._clamp2 = float(config.clamp) * self._eps2
        self.out = np.zeros(int(m))

    def __call__(self, sigma, sigma_norm: float | None = None, out=None) -> tuple[np.ndarray, bool]:
        """Returns (e, violated): ``violated`` is True when ||sigma|| >= clamp^(1/2) eps_sigma (BLF)."""
        if self.linear:
            return sigma, False
        s2 = float(sigma @ sigma) if sigma_norm is None else float(sigma_norm) ** 2
        violated = s2 > self._clamp2
        s2 = min(s2, self._clamp2)
        out = self.out if out is None else out
        np.multiply(sigma, self._half_factor / (self._eps2 - s2), out=out)
        return out, violated


class Cotangents:
    """The cotangents g of the weight laws (5.45)-(5.49), (6.12)-(6.16), (6.53)-(6.55), (7.11)-(7.12),
    (9.19), written once::

        Phi_hat, known f1:  g = P^T C2^T e                      (§2.12; P = I unless the net is premultiplied)
        Phi_hat, general:   g = [C1^T e; C2^T e] = C^T e        (5.45)-(5.47)
        Psi_hat:            g = kron(u_n, C2^T e) = vec(C2^T e u_n^T)   (5.48)-(5.49)

    ``e`` is sigma (linear) or the BLF error; P is a known premultiplier of the drift network's
    output, f2_hat = P Phi_hat (Ch. 9: the torque-level drift, P = M(q)^-1, so g = M^-T C2^T sigma,
    (9.19)).

    Args:
        C1, C2: the sliding matrices; general: the drift network outputs [f1; f2].
    """

    def __init__(self, C1, C2, general: bool):
        self.C1, self.C2 = np.asarray(C1, dtype=float), np.asarray(C2, dtype=float)
        self.m, self.p = self.C2.shape[0], self.C1.shape[1]
        self.general = bool(general)
        self.c2_identity = bool(np.array_equal(self.C2, np.eye(self.m)))
        self._c1t = np.ascontiguousarray(self.C1.T)
        self._c2t = np.ascontiguousarray(self.C2.T)
        self.g2 = np.zeros(self.m)

    def c2t_e(self, e) -> np.ndarray:
        """C2^T e (e itself when C2 = I)."""
        if self.c2_identity:
            return e
        return self._c2t.dot(e, out=self.g2)

    def drift(self, e, out, g2=None, premultiplier=None) -> np.ndarray:
        """g_Phi into ``out`` (size n_f); ``g2`` = C2^T e if already computed."""
        g2 = self.c2t_e(e) if g2 is None else g2
        if premultiplier is not None:
            g2 = premultiplier.T @ g2
        if self.general:
            self._c1t.dot(e, out=out[: self.p])
            out[self.p:] = g2
        else:
            out[:] = g2
        return out

    def effectiveness(self, u_n, g2, out) -> np.ndarray:
        """g_Psi into ``out`` viewed as (m, m) row-major: row i = u_n,i C2^T e, i.e. kron(u_n, C2^T e)."""
        np.multiply.outer(u_n, g2, out=out)
        return out


def drift_cotangent(sigma, C1, C2, general: bool, premultiplier=None) -> np.ndarray:
    """g_Phi = P^T C2^T sigma (known f1) or C^T sigma (general); see :class:`Cotangents`."""
    c = Cotangents(C1, C2, general)
    return c.drift(np.asarray(sigma, dtype=float), np.zeros(c.p + c.m if general else c.m),
                   premultiplier=None if premultiplier is None else np.asarray(premultiplier, dtype=float)).copy()


def effectiveness_cotangent(sigma, u_n, C2) -> np.ndarray:
    """g_Psi = kron(u_n, C2^T sigma) = vec(C2^T sigma u_n^T) (column-major), (5.48)-(5.49)."""
    C2 = np.asarray(C2, dtype=float)
    m = C2.shape[0]
    c = Cotangents(np.zeros((m, 1)), C2, False)
    out = np.zeros((m, m))
    return c.effectiveness(np.asarray(u_n, dtype=float), c.c2t_e(np.asarray(sigma, dtype=float)).copy(), out).reshape(-1)


class AdaptiveNetwork:
    """One estimator: an :class:`Mlp`, its initial weights, Gamma and the block projection.

    Args:
        net: the network shape (use :meth:`NetworkConfig.make_mlp`).
        config: learning rate, projection settings.
        theta0: the initial weights theta(t0) (the automatic projection radii use them).
        where: name used in error messages.

    Attributes:
        gamma: Gamma as a vector over theta (one gamma_j per layer).
        blocks: the projection blocks (slices of theta, ``Mlp.projection_blocks()``).
        adapt_blocks: the adaptable part of each block (without the structural column).
        struct2: the squared norm of each block's fixed entries (1 or 0).
        bounds, alpha, radius: Vbar_b, alpha_b and Vbar_b + alpha_b per block (computed, and
            used by :meth:`norm_ratio`, even when the projection is off).
        projection, reproject: whether the rate projection / the re-projection are applied.
    """

    def __init__(self, net: Mlp, config: NetworkConfig, theta0, *, where: str = "AdaptiveNetwork"):
        config.validate(where)
        config.require_learning_rate(where)
        self.net = net
        self.config = config
        self.theta0 = np.array(theta0, dtype=float)
        if self.theta0.shape != (net.num_params,):
            raise ConfigError(f"{where}: theta0 has shape {self.theta0.shape}; expected ({net.num_params},)")
        rates = config.layer_learning_rates or [config.learning_rate] * (net.k + 1)
        self.gamma = np.concatenate([np.full(net.layer_slice(j).stop - net.layer_slice(j).start, float(g))
                                     for j, g in enumerate(rates)])
        self.blocks = net.projection_blocks()
        norms0 = np.array([np.sqrt(self.theta0[s] @ self.theta0[s]) for s in self.blocks])
        if config.bound > 0:
            bounds = np.full(len(self.blocks), float(config.bound))
        else:
            bounds = np.maximum(config.bound_min, config.bound_factor * norms0)
        self.ball = BallProjection.for_mlp(net, bounds, config.alpha_fraction * bounds,
                                           reproject=bool(config.projection and config.reproject))
        self.adapt_blocks = self.ball.adapt_blocks
        self.struct2 = self.ball.fixed_norm2
        self.bounds = self.ball.bounds
        self.alpha = self.ball.alpha
        self.radius = self.bounds + self.alpha
        self.projection = bool(config.projection)
        self.reproject = self.ball.reproject_enabled
        self.ws = MlpWorkspace(net)

    def forward(self, theta, x) -> np.ndarray:
        """Phi_hat(x) with weights theta (a fresh array)."""
        self.ws.load(theta)
        return self.ws.forward(x).copy()

    def rate(self, theta, x, cotangent, *, explicit: bool = False) -> np.ndarray:
        """Gamma ⊙ Lambda^T g at state x (backprop, or the explicit Kronecker Lambda_j)."""
        theta = np.asarray(theta, dtype=float)
        if explicit:
            grad = self.net.explicit_vjp(theta, x, np.asarray(cotangent, dtype=float))
        else:
            self.ws.load(theta)
            self.ws.forward(x)
            grad = self.ws.vjp(cotangent)
        return self.gamma * grad

    def project_rate(self, theta, tau) -> int:
        """The smooth projection (5.54) of ``tau`` per block, in place; returns #active."""
        return self.ball.project_rate(theta, tau) if self.projection else 0

    def reproject_theta(self, theta) -> int:
        """Radial re-projection of every block, in place; returns the number rescaled."""
        return self.ball.reproject(theta)

    def adapt(self, theta, x, cotangent, period: float, *, explicit: bool = False) -> tuple[np.ndarray, int]:
        """One step theta <- R(theta + Ts proj(Gamma ⊙ Lambda^T g)) (review-ch5 §1.2 item 1).

        Returns:
            (new theta, number of projection activations: rate-projected + re-projected blocks).
        """
        theta = np.array(theta, dtype=float)
        tau = self.rate(theta, x, cotangent, explicit=explicit)
        active = self.project_rate(theta, tau)
        theta += period * tau
        active += self.reproject_theta(theta)
        return theta, active

    def block_norms(self, theta) -> np.ndarray:
        """||theta_b|| per projection block (Frobenius norm of V_j, or of an output head)."""
        return np.array([np.sqrt(theta[s] @ theta[s]) for s in self.blocks])

    def norm_ratio(self, theta) -> float:
        """max_b ||theta_b|| / (Vbar_b + alpha_b) (<= 1 whenever the projection and the
        re-projection are on)."""
        return float(np.max(self.block_norms(theta) / self.radius))
