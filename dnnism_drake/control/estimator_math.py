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
        learning_rate: the scalar Gamma = gamma I of every layer (10 for Phi_hat, 5 for
            Psi_hat in §5.5.1; 50 and 250 in §5.5.2). A scalar keeps the Theta = upsilon I
            projection exact (spec P15).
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
    learning_rate: float = 10.0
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
        check_positive(where, "learning_rate", self.learning_rate)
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

    def make_mlp(self, n_in: int, n_out: int, heads=None) -> Mlp:
        """The :class:`Mlp` of this config."""
        return Mlp(n_in=n_in, hidden=tuple(int(h) for h in self.hidden), n_out=n_out, heads=heads,
                   activation=self.activation, adapt_bias_carrier=self.adapt_bias_carrier)


def drift_cotangent(sigma, C1, C2, general: bool) -> np.ndarray:
    """g_Phi = C2^T sigma (known f1) or C^T sigma = [C1^T sigma; C2^T sigma] (general)."""
    g2 = C2.T @ sigma
    return np.concatenate([C1.T @ sigma, g2]) if general else g2


def effectiveness_cotangent(sigma, u_n, C2) -> np.ndarray:
    """g_Psi = kron(u_n, C2^T sigma) = vec(C2^T sigma u_n^T) (column-major), (5.48)-(5.49)."""
    return np.multiply.outer(np.asarray(u_n, dtype=float), C2.T @ sigma).reshape(-1)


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
