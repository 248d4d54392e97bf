"""The sampled DNN-ISM controller of Ch. 5 as one pure-numpy step (never imports pydrake).

:class:`DnnIsmCore` is the numerics of :class:`~dnnism_drake.control.dnn_ism.DnnIsmController`:
an immutable configuration plus a flat state layout, and ``step(state, x, x_ref, xdot_ref, t)``
which overwrites ``state`` with the state after sample k. Per sample t_k (spec-ch5 §5.3, in
this order, all from the SAME x_k, so nothing is delayed):

1. forward both networks at x_k: f_hat_k = Phi_hat(x_k), B_hat_k = vec^-1 Psi_hat(x_k) (5.17)
   (or the true f2, B in oracle mode, scheme S0);
2. the nominal control u_n,k, (5.71) or (5.73);
3. sigma_k = C x_k - w_k (identity I1 of (5.39)-(5.43)); at the first sample w is set to
   C x_k, so sigma(t0) = 0 from the ACTUAL initial state (P2);
4. rho_k = rho1 + rho2 ||u_n,k||, u_r,k (5.44) / sign / (5.70), the average-control filter
   (5.67)-(5.68) in exact discretisation, u_k = u_n,k + u_r,k (or + u_av,k);
5. w_{k+1} = w_k + Ts (C1 f1_k + C2 (f2_hat_k + B_hat_k u_n,k));
6. phase 1: theta <- R(theta + Ts proj(Gamma ⊙ Lambda^T g)) for both networks (5.45)-(5.49),
   App. A; phase 2: rho_i <- min(rho_bar_i, rho_i + Ts rate_i) (5.60);
7. the phase supervisor (t1 with arming and dwell, spec §2.10 / P4).

Every logged signal (sigma_k, u_n,k, u_r,k, rho_k, f_hat_k, B_hat_k, block norms) is part
of the state, so the LeafSystem's outputs are all taken from discrete state (no direct
feedthrough at all; u_k is held on [t_k, t_k+1)).

Hot path (measured by ``benchmarks/bench_controller_step.py``). Preallocated scratch and
views bound once to :attr:`DnnIsmCore.buffer`, which the LeafSystem fills from the Context
(one copy per discrete-state group) and steps in place; both networks evaluated as ONE
block-diagonal network (:class:`~dnnism_drake.control.fused_pair.FusedPair`, when they have
the same depth and activation) with a backprop VJP, never explicit Kronecker Jacobians; the
gradient masked and scaled by Ts Gamma_j in one call; B_hat^+ r by LU + explicit inverse with
an exact 1-norm conditioning check (SVD pseudoinverse fallback); the rate projection is
skipped while the stored norm ratio shows every block strictly inside its ball; NaN/inf are
caught from the scalars the step computes anyway (||sigma||, ||u_n||, rho, the norm ratio).
``vjp="explicit"`` replaces the VJP by the explicit Kronecker Jacobians Lambda_j (5.26),
(5.28), (5.37) of Sec. 5.4.1, for the timing comparison only.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import typing

import numpy as np

from dnnism_drake.control.estimator_math import (
    AdaptiveNetwork,
    NetworkConfig,
    project_rate_subspace,
    reproject_subspace,
)
from dnnism_drake.control.fused_pair import FusedPair, can_fuse
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.nominal_math import (
    DuffingNominalConfig,
    FeedbackLinearizingNominalConfig,
    PseudoInverseSolver,
)
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.control.switching_math import SwitchingConfig, lowpass_factor
from dnnism_drake.errors import ConfigError, SimulationError, as_vector, check_finite, check_positive
from dnnism_drake.networks import MlpWorkspace

MODELS = ("dnn", "oracle")
VJP_MODES = ("backprop", "explicit")


@dataclasses.dataclass
class DnnIsmConfig:
    """Everything the sampled DNN-ISM controller needs (defaults: the Duffing of §5.5.1).

    Attributes:
        period: the sampling period Ts [s] (1e-4 in §5.5; 1/800 s for the real-robot rate).
        num_states: n, the size of x (must match the plant's state port).
        num_inputs: m, the size of u (must match the plant's input port).
        sliding: C1, C2 and the f1 mode (known x2 / network / callable), (5.5), §2.12.
        model: ``"dnn"`` (DNN-ISM) or ``"oracle"`` (the model-based ideal ISM S0: the true
            f2 and B come in on input ports ``f_true`` and ``B_true``; no networks).
        adapt_weights: False freezes the weights at their initial values (the "learning
            matters" comparison, review-ch5 §2.5); the supervisor and gains run as usual.
        seed: seed of the initial weights (numpy default_rng; Phi_hat drawn first, then Psi_hat).
        phi: the drift network Phi_hat (2 x 16 tanh, Gamma = 10 in §5.5.1).
        psi: the control-effectiveness network Psi_hat (2 x 16 tanh, Gamma = 5 in §5.5.1).
        psi_output_bias: b0 in the initial output bias vec(b0 I_m) of Psi_hat, so that
            B_hat(t0) is close to b0 I [NOT REPORTED; spec P6: with bias 0 the Duffing run
            fails; b0 in [gamma_lo, gamma_hi], 1 for both the Duffing and the Panda].
        nominal: the nominal law, ``!DuffingNominalConfig`` (5.71) or
            ``!FeedbackLinearizingNominalConfig`` (5.73).
        switching: the discontinuous law and the optional average-control filter.
        gain: rho = rho1 + rho2 ||u_n|| and its phase-2 adaptation (5.60).
        supervisor: the phase-1 -> phase-2 switch at t1.
        vjp: ``"backprop"`` (default) or ``"explicit"`` (Kronecker Lambda_j; timing only).
        check_finite: stop with SimulationError on NaN/inf in x or in the new state.
        check_state: the state at which C2 B_hat is checked for singularity at construction
            (empty = the origin) [implementation choice: x(t0) is not known then].
    """

    period: float = 1e-4
    num_states: int = 2
    num_inputs: int = 1
    sliding: SlidingConfig = dataclasses.field(default_factory=SlidingConfig)
    model: str = "dnn"
    adapt_weights: bool = True
    seed: int = 0
    phi: NetworkConfig = dataclasses.field(default_factory=lambda: NetworkConfig(learning_rate=10.0))
    psi: NetworkConfig = dataclasses.field(default_factory=lambda: NetworkConfig(learning_rate=5.0))
    psi_output_bias: float = 1.0
    nominal: typing.Union[DuffingNominalConfig, FeedbackLinearizingNominalConfig] = dataclasses.field(
        default_factory=DuffingNominalConfig)
    switching: SwitchingConfig = dataclasses.field(default_factory=SwitchingConfig)
    gain: GainConfig = dataclasses.field(default_factory=GainConfig)
    supervisor: SupervisorConfig = dataclasses.field(default_factory=SupervisorConfig)
    vjp: str = "backprop"
    check_finite: bool = True
    check_state: list[float] = dataclasses.field(default_factory=list)

    def validate(self, where: str = "DnnIsmConfig") -> None:
        """Checks every field (dimensions, positivity); raises ConfigError naming it."""
        check_positive(where, "period", self.period)
        for name in ("num_states", "num_inputs"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{where}.{name}={v!r} must be a positive integer")
        n, m = int(self.num_states), int(self.num_inputs)
        if m >= n:
            raise ConfigError(f"{where}: num_inputs={m!r} must be < num_states={n!r} (class (5.1): x = [x1; x2], "
                              "x2 of size m)")
        self.sliding.validate(f"{where}.sliding")
        self.sliding.matrices(n, m, f"{where}.sliding")
        if self.model not in MODELS:
            raise ConfigError(f"{where}.model={self.model!r}; allowed: {MODELS}")
        self.phi.validate(f"{where}.phi")
        self.psi.validate(f"{where}.psi")
        if not math.isfinite(self.psi_output_bias):
            raise ConfigError(f"{where}.psi_output_bias={self.psi_output_bias!r} must be finite")
        if isinstance(self.nominal, DuffingNominalConfig):
            self.nominal.validate(f"{where}.nominal")
            if m != 1:
                raise ConfigError(f"{where}.nominal: DuffingNominalConfig (5.71) is for m = 1; got num_inputs={m}")
            as_vector(f"{where}.nominal", "K", self.nominal.K, size=n)
        elif isinstance(self.nominal, FeedbackLinearizingNominalConfig):
            self.nominal.validate(f"{where}.nominal")
            self.nominal.gain_matrix(n, m, f"{where}.nominal")
        else:
            raise ConfigError(f"{where}.nominal={self.nominal!r} must be a DuffingNominalConfig or a "
                              "FeedbackLinearizingNominalConfig")
        self.switching.validate(f"{where}.switching")
        self.gain.validate(f"{where}.gain")
        self.supervisor.validate(f"{where}.supervisor")
        if self.vjp not in VJP_MODES:
            raise ConfigError(f"{where}.vjp={self.vjp!r}; allowed: {VJP_MODES}")
        if len(self.check_state) not in (0, n):
            raise ConfigError(f"{where}.check_state has {len(self.check_state)} entries; expected 0 or n = {n}")
        if int(self.seed) != self.seed:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer")


def duffing_config(**overrides) -> DnnIsmConfig:
    """The §5.5.1 Duffing controller (the dataclass defaults), with field overrides."""
    return dataclasses.replace(DnnIsmConfig(), **overrides)


def panda_sim_config(**overrides) -> DnnIsmConfig:
    """The §5.5.2 Panda simulation controller (spec-ch5 §3.3), with field overrides.

    n = 14, m = 7, f1 = qdot, C1 = C2 = I, 3 x 16 tanh nets, Gamma_Phi = 50, Gamma_Psi = 250,
    Psi_hat output bias vec(I_7), (5.73) with Kp = Kd = 5 I, rho = 0.5 + 1.5 ||u_n||,
    gamma_hi = 5 (reflected inertia on), T_arm = T_dwell = 0.5 s, Ts = 1e-4.
    """
    cfg = DnnIsmConfig(
        period=1e-4, num_states=14, num_inputs=7,
        phi=NetworkConfig(hidden=[16, 16, 16], learning_rate=50.0),
        psi=NetworkConfig(hidden=[16, 16, 16], learning_rate=250.0),
        psi_output_bias=1.0,
        nominal=FeedbackLinearizingNominalConfig(kp=5.0, kd=5.0),
        gain=GainConfig(rho1=0.5, rho2=1.5, gamma_hi=5.0),
        supervisor=SupervisorConfig(t_arm=0.5, t_dwell=0.5),
    )
    return dataclasses.replace(cfg, **overrides)


class StateLayout:
    """Named slices of the controller's flat state vector.

    The first ``num_signals`` entries are the logged signals (the LeafSystem keeps them in
    their own discrete-state group, so that one logger records them without the weights):
    ``u`` (m), ``sigma`` (m), ``u_n`` (m), ``u_r`` (m: the law's output, before the
    filter), ``u_av`` (m: the filter state, (5.68)), ``rho`` (1: rho_k), ``rho_hat`` (2:
    rho1, rho2), ``phase`` (1: 1 or 2), ``t1`` (1: -1 until phase 2), ``w`` (m), ``f_hat``
    (m, or n in the general case), ``B_hat`` (m^2, column-major), ``norm_ratio`` (1:
    max_b ||theta_b||/(Vbar_b + alpha_b)), ``projection_count`` (1: cumulative block
    activations of the projection), ``svd_count`` (1: cumulative SVD fallbacks of
    B_hat^+), ``block_norms2`` (one ||theta_b||^2 per projection block, in
    :attr:`DnnIsmCore.block_labels` order). Then the internal part: ``initialized``,
    ``below``, ``below_since``, ``t0`` (1 each) and ``theta``, the weights of both networks
    (in the fused layout of :class:`~dnnism_drake.control.fused_pair.FusedPair` when the two
    networks can be fused, else theta_Phi then theta_Psi in the :class:`Mlp` layout; use
    :meth:`DnnIsmCore.weights` to read them as Mlp theta).
    """

    SIGNALS = ("u", "sigma", "u_n", "u_r", "u_av", "rho", "rho_hat", "phase", "t1", "w", "f_hat", "B_hat",
               "norm_ratio", "projection_count", "svd_count", "block_norms2")

    def __init__(self, m: int, n_f: int, n_blocks: int, n_theta: int):
        sizes = dict(u=m, sigma=m, u_n=m, u_r=m, u_av=m, rho=1, rho_hat=2, phase=1, t1=1, w=m, f_hat=n_f,
                     B_hat=m * m, norm_ratio=1, projection_count=1, svd_count=1, block_norms2=n_blocks,
                     initialized=1, below=1, below_since=1, t0=1, theta=n_theta)
        self.names = list(sizes)
        self.sizes = sizes
        start = 0
        for name, size in sizes.items():
            setattr(self, name, slice(start, start + size))
            start += size
        self.size = start
        self.num_signals = self.block_norms2.stop
        self.signals = slice(0, self.num_signals)
        self.internal = slice(self.num_signals, self.size)
        self.estimates = slice(self.f_hat.start, self.B_hat.stop)   # [f_hat; vec B_hat], adjacent
        for name in ("rho", "phase", "t1", "norm_ratio", "projection_count", "svd_count", "initialized",
                     "below", "below_since", "t0"):
            setattr(self, "i_" + name, getattr(self, name).start)

    def view(self, state, name: str) -> np.ndarray:
        """The named part of ``state`` (a view)."""
        return state[getattr(self, name)]


def initial_weights(config: DnnIsmConfig) -> tuple[np.ndarray, np.ndarray]:
    """theta_Phi(t0), theta_Psi(t0): N(0, std^2) from ``default_rng(seed)``, Phi_hat first;
    Psi_hat's output bias vec(b0 I_m) (spec P6)."""
    n, m = int(config.num_states), int(config.num_inputs)
    phi_net, psi_net = network_shapes(config)
    rng = np.random.default_rng(int(config.seed))
    th_phi = phi_net.init_params(rng, std=config.phi.init_std)
    th_psi = psi_net.init_params(rng, std=config.psi.init_std,
                                 output_bias=config.psi_output_bias * np.eye(m).reshape(-1, order="F"))
    del n
    return th_phi, th_psi


def network_shapes(config: DnnIsmConfig):
    """The (Phi_hat, Psi_hat) :class:`Mlp` shapes: Phi_hat outputs f2 (m) or [f1; f2] (n,
    two heads); Psi_hat outputs vec(B) (m^2) with m heads (one per column of B)."""
    n, m = int(config.num_states), int(config.num_inputs)
    if config.sliding.f1 == "network":
        phi = config.phi.make_mlp(n, n, heads=(n - m, m))
    else:
        phi = config.phi.make_mlp(n, m)
    psi = config.psi.make_mlp(n, m * m, heads=(m,) * m)
    return phi, psi


class DnnIsmCore:
    """Immutable configuration + state layout + ``step``: the numerics of one controller.

    Args:
        config: a :class:`DnnIsmConfig` (validated here).
        known_f1: f1(x) -> array (n - m), required iff ``config.sliding.f1 == "callable"``.
        name: the block name used in SimulationError messages.
        fuse: evaluate the two networks as one block-diagonal network when they have the
            same depth and activation (:class:`FusedPair`; the state then holds the weights
            in the fused layout). False forces two separate workspaces (same numbers).

    Attributes:
        layout: the :class:`StateLayout`.
        buffer: a state-sized scratch array; :meth:`step` is fastest when given this array
            (its views are precomputed), otherwise it copies in and out.
        phi, psi: the two :class:`AdaptiveNetwork` (None in oracle mode).
        fused: the :class:`FusedPair` used for both networks, or None (separate workspaces).
        C1, C2, C: the sliding matrices; K: the nominal gain row (m = 1) or [Kp Kd].
        block_labels: (network, block index in ``Mlp.projection_blocks()``) per entry of
            ``block_norms2``.
    """

    def __init__(self, config: DnnIsmConfig, *, known_f1=None, name: str = "DnnIsmController", fuse: bool = True):
        config.validate()
        self.config = config
        self.name = name
        n, m = int(config.num_states), int(config.num_inputs)
        self.n, self.m, self.p = n, m, n - m
        p = self.p
        self.C1, self.C2 = config.sliding.matrices(n, m, "DnnIsmConfig.sliding")
        self.C = np.hstack([self.C1, self.C2])
        self.f1_mode = config.sliding.f1
        if (self.f1_mode == "callable") != (known_f1 is not None):
            raise ConfigError(f"{name}: known_f1 must be given iff sliding.f1 == 'callable' "
                              f"(sliding.f1={self.f1_mode!r}, known_f1={known_f1!r})")
        self.known_f1 = known_f1
        self.general = self.f1_mode == "network"
        self.oracle = config.model == "oracle"
        self.Ts = float(config.period)
        self.n_f = n if self.general else m
        # ---- networks and their blocks
        self.phi = self.psi = self.fused = None
        self.block_labels: list[tuple[str, int]] = []
        n_theta = 0
        if not self.oracle:
            phi_net, psi_net = network_shapes(config)
            th_phi, th_psi = initial_weights(config)
            self.phi = AdaptiveNetwork(phi_net, config.phi, th_phi, where=f"{name}: phi")
            self.psi = AdaptiveNetwork(psi_net, config.psi, th_psi, where=f"{name}: psi")
            if fuse and can_fuse(phi_net, psi_net):
                self._fused_shape = FusedPair(phi_net, psi_net)   # shape + maps (scratch unused)
                n_theta = self._fused_shape.size
                order = list(zip(self._fused_shape.block_net, self._fused_shape.mlp_block))
            else:
                self._fused_shape = None
                n_theta = phi_net.num_params + psi_net.num_params
                order = [(0, b) for b in range(len(self.phi.blocks))] + [(1, b) for b in range(len(self.psi.blocks))]
            self.block_labels = [("phi" if net == 0 else "psi", int(b)) for net, b in order]
        self.layout = L = StateLayout(m, self.n_f, len(self.block_labels), n_theta)
        # ---- nominal
        nom = config.nominal
        self.duffing_nominal = isinstance(nom, DuffingNominalConfig)
        if self.duffing_nominal:
            self.K = np.asarray(nom.K, dtype=float).reshape(1, n)
            self._k_row = self.K[0].copy()
            self.solver = None
        else:
            self.K = nom.gain_matrix(n, m)
            self.solver = PseudoInverseSolver(m, nom.inverse, damping=nom.damping, rcond=nom.rcond,
                                              lu_rcond_min=nom.lu_rcond_min)
        self._nominal_cfg = nom
        # ---- switching, gains, supervisor
        sw = config.switching
        self._a_f = lowpass_factor(self.Ts, sw.mu)
        self._rho1_bar, self._rho2_bar = config.gain.caps()
        self._c2_norm = float(np.linalg.norm(self.C2, 2))
        self._adapt = bool(config.adapt_weights) and not self.oracle
        self._law, self._eps_bl, self._filtered = sw.law, float(sw.eps_bl), bool(sw.filtered)
        self._gain_adaptive = bool(config.gain.adaptive)
        sup = config.supervisor
        self._sup_on, self._varsigma = bool(sup.enabled), float(sup.varsigma)
        self._t_arm, self._t_dwell = float(sup.t_arm) - 1e-9, float(sup.t_dwell) - 1e-9
        self._check = bool(config.check_finite)
        self._explicit = config.vjp == "explicit"
        self._c2_identity = bool(np.array_equal(self.C2, np.eye(m)))
        self._c1_identity = p == m and bool(np.array_equal(self.C1, np.eye(m)))
        self._c2t = np.ascontiguousarray(self.C2.T)
        self._c1t = np.ascontiguousarray(self.C1.T)
        # ---- the state buffer and its views (the LeafSystem steps this array in place)
        self.buffer = np.zeros(L.size)
        self._bind(self.buffer)
        self._check_singularity(name)

    # ------------------------------------------------------------------ set-up
    def _bind(self, buf):
        """Precomputes views of ``buf`` and the network workspaces bound to its theta."""
        L, m, n, p = self.layout, self.m, self.n, self.p
        self._v = {name: buf[getattr(L, name)] for name in L.names}
        self._B_v = buf[L.B_hat].reshape((m, m), order="F")          # vec^-1, column-major (5.17)
        self._est_v = buf[L.estimates]
        self._e = np.zeros(n)
        self._r = np.zeros(m)
        self._tmp = np.zeros(m)
        self._lu = np.zeros((m, m), order="F")
        if self.oracle:
            return
        th = buf[L.theta]
        if self._fused_shape is not None:
            fp = FusedPair(self.phi.net, self.psi.net, theta=th)
            self.fused = fp
            nb = len(fp.blocks)
            nets = (self.phi, self.psi)
            self._blocks = list(fp.blocks)
            self._adapt_blocks = list(fp.blocks)                          # structural entries not stored
            self._struct2 = fp.block_struct.copy()
            self._norm_add = self._struct2                                # the structural 1^2 is not stored
            pick = lambda attr: np.array([getattr(nets[a], attr)[b] for a, b in zip(fp.block_net, fp.mlp_block)])
            self._bounds, self._alphas, self._radius = pick("bounds"), pick("alpha"), pick("radius")
            self._block_starts = fp.block_starts
            rates = fp.scale_vector(self.phi.gamma, self.psi.gamma)
            self._gmask = self.Ts * rates                                  # Ts Gamma_j on the diagonal blocks, 0 off
            self._grad = fp.grad
            self._net_of_block = fp.block_net
            self._proj_on = np.array([nets[a].projection for a in fp.block_net])
            self._rep_on = np.array([nets[a].reproject for a in fp.block_net])
            self._g_phi = fp.cotangent[: self.n_f]
            self._g_psi = fp.cotangent[self.n_f:].reshape(m, m)           # row i = u_n,i C2^T sigma
        else:
            n_phi = self.phi.net.num_params
            self._ws_phi = MlpWorkspace(self.phi.net, theta=th[:n_phi])
            self._ws_psi = MlpWorkspace(self.psi.net, theta=th[n_phi:])
            self._blocks = [(s.start, s.stop) for s in self.phi.blocks] + \
                [(n_phi + s.start, n_phi + s.stop) for s in self.psi.blocks]
            self._adapt_blocks = [(s.start, s.stop) for s in self.phi.adapt_blocks] + \
                [(n_phi + s.start, n_phi + s.stop) for s in self.psi.adapt_blocks]
            self._struct2 = np.concatenate([self.phi.struct2, self.psi.struct2])
            self._norm_add = np.zeros(len(self._struct2))                 # full Mlp blocks: already included
            self._bounds = np.concatenate([self.phi.bounds, self.psi.bounds])
            self._alphas = np.concatenate([self.phi.alpha, self.psi.alpha])
            self._radius = np.concatenate([self.phi.radius, self.psi.radius])
            self._block_starts = np.array([b[0] for b in self._blocks], dtype=np.intp)
            self._gmask = self.Ts * np.concatenate([self.phi.gamma, self.psi.gamma])
            self._grad = np.zeros(th.size)
            self._net_of_block = np.array([0] * len(self.phi.blocks) + [1] * len(self.psi.blocks))
            self._proj_on = np.array([self.phi.projection] * len(self.phi.blocks)
                                     + [self.psi.projection] * len(self.psi.blocks))
            self._rep_on = np.array([self.phi.reproject] * len(self.phi.blocks)
                                    + [self.psi.reproject] * len(self.psi.blocks))
            self._g_phi = np.zeros(self.n_f)
            self._g_psi = np.zeros((m, m))
        self._th = th
        self._inv_r2 = 1.0 / self._radius ** 2
        self._sq = np.zeros(th.size)
        self._rv = np.zeros(len(self._blocks))
        # below this norm ratio every block is strictly inside its ball B (rate projection = identity)
        self._inside2 = (float(np.min(self._bounds / self._radius)) ** 2 if np.any(self._proj_on) else math.inf)
        self._any_rep = bool(np.any(self._rep_on))

    def _check_singularity(self, name):
        if self.oracle:
            return
        x = np.asarray(self.config.check_state, dtype=float) if self.config.check_state else np.zeros(self.n)
        B = self.psi.forward(self.psi.theta0, x).reshape((self.m, self.m), order="F")
        with np.errstate(all="ignore"):
            rc = 1.0 / np.linalg.cond(self.C2 @ B)
        if not (np.isfinite(rc) and rc > 1e-10):
            raise ConfigError(f"{name}: sliding.C2={self.C2.tolist()!r} makes C2 B_hat(t0) singular at "
                              f"x = {x.tolist()!r} (reciprocal condition {rc:.3g}); Ass. 5.4 needs C2 B "
                              "positive definite (check sliding.C2 and psi_output_bias)")

    # ------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        """The state before the first sample: weights theta(t0), rho_hat = (rho1, rho2),
        phase 1, t1 = -1, w not yet initialised (it is set from x at the first sample, P2)."""
        L = self.layout
        s = np.zeros(L.size)
        g = self.config.gain
        s[L.rho_hat] = (g.rho1, g.rho2)
        s[L.i_rho] = g.rho1
        s[L.i_phase] = 1.0
        s[L.i_t1] = -1.0
        if not self.oracle:
            self.set_weights(s, self.phi.theta0, self.psi.theta0)
        return s

    def weights(self, state) -> tuple[np.ndarray, np.ndarray]:
        """(theta_Phi, theta_Psi) of ``state`` in the :class:`Mlp` layout (copies)."""
        th = np.asarray(state)[self.layout.theta]
        if self._fused_shape is not None:
            return self._fused_shape.unpack(th)
        n_phi = self.phi.net.num_params
        return th[:n_phi].copy(), th[n_phi:].copy()

    def set_weights(self, state, theta_phi, theta_psi) -> None:
        """Writes Mlp-layout weights into ``state`` and refreshes the stored norms."""
        th = state[self.layout.theta]
        if self._fused_shape is not None:
            self._fused_shape.pack(theta_phi, theta_psi, out=th)
        else:
            n_phi = self.phi.net.num_params
            th[:n_phi] = theta_phi
            th[n_phi:] = theta_psi
        self.refresh_norms(state)

    def refresh_norms(self, state) -> None:
        """Recomputes ``block_norms2`` and ``norm_ratio`` from the weights in ``state`` (the
        step relies on the stored ratio to skip the projection checks)."""
        if self.oracle:
            return
        L = self.layout
        th = state[L.theta]
        bn2 = np.add.reduceat(th * th, self._block_starts) + self._norm_add
        state[L.block_norms2] = bn2
        state[L.i_norm_ratio] = math.sqrt(float(np.max(bn2 * self._inv_r2)))

    def weight_norms(self, state) -> np.ndarray:
        """[||theta_Phi||, ||theta_Psi||] (Frobenius norms over all layers) from ``block_norms2``."""
        if self.oracle:
            return np.zeros(2)
        bn2 = np.asarray(state)[..., self.layout.block_norms2]
        out = np.stack([bn2[..., self._net_of_block == k].sum(axis=-1) for k in (0, 1)], axis=-1)
        return np.sqrt(out)

    def B_hat(self, state) -> np.ndarray:
        """B_hat_k (m x m) logged in ``state``."""
        return np.asarray(state)[self.layout.B_hat].reshape((self.m, self.m), order="F")

    def estimates(self, state, x) -> tuple[np.ndarray, np.ndarray]:
        """(f_hat(x), B_hat(x)) with the weights in ``state`` (no side effects)."""
        tp, ts = self.weights(state)
        return self.phi.forward(tp, x), self.psi.forward(ts, x).reshape((self.m, self.m), order="F")

    # ------------------------------------------------------------------ step
    def step(self, state, x, x_ref, xdot_ref, t: float, f_true=None, B_true=None) -> np.ndarray:
        """Advances ``state`` (in place) by one sample at time t with x = x(t_k).

        Args:
            state: the flat state (:attr:`layout`), overwritten with the state after t_k.
                Pass :attr:`buffer` for the fast path (no copies).
            x, x_ref, xdot_ref: x_k, x*_k, x*'_k (size n; only xdot_ref[n-m:] is used, by the
                nominal feed-forward).
            t: the sample time t_k [s].
            f_true, B_true: oracle mode only: the true f2(x_k) (m; [f1; f2] (n) in the
                general case) and B(x_k) (m^2 column-major, or m x m).
        Returns:
            ``state``.
        Raises:
            SimulationError: NaN or inf in x, the estimates, u or the weights (block name, t).
        """
        if state is not self.buffer:
            self.buffer[:] = state
            self._step(x, x_ref, xdot_ref, t, f_true, B_true)
            state[:] = self.buffer
            return state
        self._step(x, x_ref, xdot_ref, t, f_true, B_true)
        return state

    def _step(self, x, x_ref, xdot_ref, t, f_true, B_true):
        v, m, p, Ts = self._v, self.m, self.p, self.Ts
        buf = self.buffer
        L = self.layout
        sig, un, w = v["sigma"], v["u_n"], v["w"]
        if buf[L.i_initialized] == 0.0:
            np.dot(self.C, x, out=w)                      # w(t0) = C x(t0): sigma(t0) = 0 (P2)
            buf[L.i_initialized] = 1.0
            buf[L.i_t0] = t
        # 1. estimates at x_k -> state [f_hat; B_hat]
        if self.oracle:
            v["f_hat"][:] = f_true
            B_true = np.asarray(B_true, dtype=float)
            v["B_hat"][:] = B_true.reshape(-1, order="F") if B_true.ndim == 2 else B_true
        elif self.fused is not None:
            self.fused.forward(x, out=self._est_v)
        else:
            v["f_hat"][:] = self._ws_phi.forward(x)
            v["B_hat"][:] = self._ws_psi.forward(x)
        f_hat = v["f_hat"]
        f2 = f_hat[p:] if self.general else f_hat
        B = self._B_v
        # 2. nominal control u_n,k
        e = np.subtract(x, x_ref, out=self._e)
        if self.duffing_nominal:
            nom = self._nominal_cfg
            num = float(f2[0]) + float(self._k_row.dot(e))
            if nom.feedforward:
                num -= float(xdot_ref[p])
            b = float(B[0, 0])
            den = max(b, nom.gamma_lo) if nom.denominator == "clip" else b + nom.eps_den
            un[0] = -num / den
        else:
            r = self.K.dot(e, out=self._r)               # -r = x2*' - (f2_hat + Kp e1 + Kd e2)
            r += f2
            np.subtract(xdot_ref[p:], r, out=r)
            solver = self.solver
            solver.solve(B, r, out=un)                   # u_n = -B_hat^+ r  (5.73)
            if solver.used_svd:
                buf[L.i_svd_count] += 1.0
        # 3. sigma_k = C x_k - w_k
        if self._c1_identity and self._c2_identity:
            np.add(x[:p], x[p:], out=sig)
        else:
            self.C.dot(x, out=sig)
        sig -= w
        s_norm = math.sqrt(float(sig.dot(sig)))
        un_norm = math.sqrt(float(un.dot(un)))
        # 4. gain, switching law, filter, u_k
        rho_hat = v["rho_hat"]
        rho1, rho2 = float(rho_hat[0]), float(rho_hat[1])
        rho = rho1 + rho2 * un_norm
        buf[L.i_rho] = rho
        ur = v["u_r"]
        law = self._law
        if law == "unit_vector":
            if s_norm == 0.0:
                ur[:] = 0.0                               # P25
            else:
                np.multiply(sig, -rho / s_norm, out=ur)
        elif law == "sign":
            np.sign(sig, out=ur)
            ur *= -rho
        else:
            np.multiply(sig, -rho / (s_norm + self._eps_bl), out=ur)
        if self._filtered:
            uav = v["u_av"]
            uav *= self._a_f                              # exact ZOH discretisation of (5.68)
            uav += (1.0 - self._a_f) * ur
            np.add(un, uav, out=v["u"])
        else:
            np.add(un, ur, out=v["u"])
        # 5. w_{k+1} = w_k + Ts (C1 f1 + C2 (f2_hat + B_hat u_n))
        tmp = B.dot(un, out=self._tmp)
        tmp += f2
        if not self._c2_identity:
            tmp = self.C2.dot(tmp)
        if self.f1_mode == "x2":
            f1 = x[p:]
        elif self.f1_mode == "callable":
            f1 = np.asarray(self.known_f1(x), dtype=float)
        else:
            f1 = f_hat[:p]
        if self._c1_identity:
            tmp += f1
        else:
            tmp += self.C1.dot(f1)
        tmp *= Ts
        w += tmp
        # 6. adaptation (phase 1) or gain adaptation (phase 2)
        phase = buf[L.i_phase]
        if phase == 1.0:
            if self._adapt:
                self._adapt_weights(x, sig, un)
        elif self._gain_adaptive:
            g = self.config.gain
            k = self._c2_norm * g.gamma_hi               # (5.60) with gamma_hi (spec §2.10 (i))
            rho_hat[0] = min(self._rho1_bar, rho1 + Ts * (k + g.a1) * s_norm)
            rho_hat[1] = min(self._rho2_bar, rho2 + Ts * (k * un_norm + g.a2) * s_norm)
        # 7. supervisor (t1 with arming and dwell)
        if phase == 1.0 and self._sup_on:
            if s_norm < self._varsigma:
                if buf[L.i_below] == 0.0:
                    buf[L.i_below] = 1.0
                    buf[L.i_below_since] = t
                # 1e-9 s slack: sample times are k*Ts in floating point
                if t - buf[L.i_t0] >= self._t_arm and t - buf[L.i_below_since] >= self._t_dwell:
                    buf[L.i_phase] = 2.0
                    buf[L.i_t1] = t
            else:
                buf[L.i_below] = 0.0
        if self._check and not math.isfinite(s_norm + un_norm + rho + buf[L.i_norm_ratio]):
            self._raise_nonfinite(x, t)

    def _adapt_weights(self, x, sig, un):
        """theta <- R(theta + Ts proj(Gamma ⊙ Lambda^T g)) for both networks, in place."""
        buf, L, m = self.buffer, self.layout, self.m
        # cotangents g_Phi = C2^T sigma (or C^T sigma), g_Psi = kron(u_n, C2^T sigma) (5.45)-(5.49)
        gp, gs = self._g_phi, self._g_psi
        if self._c2_identity:
            g2 = sig
        else:
            g2 = self._c2t.dot(sig)
        if self.general:
            self._c1t.dot(sig, out=gp[: self.p])
            gp[self.p:] = g2
        else:
            gp[:] = g2
        np.multiply.outer(un, g2, out=gs)
        th = self._th
        grad = self._grad
        if self._explicit:
            tp, ts = self.weights(buf)
            gphi = self.phi.net.explicit_vjp(tp, x, np.ascontiguousarray(gp))
            gpsi = self.psi.net.explicit_vjp(ts, x, gs.reshape(-1))
            if self.fused is not None:
                grad[:] = self.fused.scale_vector(gphi, gpsi)
            else:
                grad[:] = np.concatenate([gphi, gpsi])
        elif self.fused is not None:
            self.fused.vjp(None)                          # cotangent already in place
        else:
            n_phi = self.phi.net.num_params
            grad[:n_phi] = self._ws_phi.vjp(gp)
            grad[n_phi:] = self._ws_psi.vjp(gs.reshape(-1))
        grad *= self._gmask                               # Ts Gamma ⊙ Lambda^T g (0 off the diagonal blocks)
        if buf[L.i_norm_ratio] ** 2 >= self._inside2:
            buf[L.i_projection_count] += self._project_rate(th, grad)
        th += grad
        bn2 = np.add.reduceat(np.multiply(th, th, out=self._sq), self._block_starts, out=buf[L.block_norms2])
        bn2 += self._norm_add
        r2 = float(np.multiply(bn2, self._inv_r2, out=self._rv).max())
        if r2 > 1.0 and self._any_rep:
            buf[L.i_projection_count] += self._reproject_blocks(th, bn2)
            r2 = float(np.multiply(bn2, self._inv_r2, out=self._rv).max())
        buf[L.i_norm_ratio] = math.sqrt(r2)

    def _project_rate(self, th, tau) -> int:
        """The smooth projection (5.54) of the (scaled) rate, block by block, in place."""
        active = 0
        for b, (s0, s1) in enumerate(self._adapt_blocks):
            if not self._proj_on[b]:
                continue
            new, hit = project_rate_subspace(th[s0:s1], tau[s0:s1], self._bounds[b], self._alphas[b],
                                             self._struct2[b])
            if hit:
                tau[s0:s1] = new
                active += 1
        return active

    def _reproject_blocks(self, th, bn2) -> int:
        """Radial re-projection onto ||theta_b|| <= Vbar_b + alpha_b; updates bn2."""
        count = 0
        for b, (s0, s1) in enumerate(self._adapt_blocks):
            if self._rep_on[b] and reproject_subspace(th[s0:s1], self._radius[b], self._struct2[b]):
                bn2[b] = float(th[s0:s1] @ th[s0:s1]) + self._struct2[b]
                count += 1
        return count

    def _raise_nonfinite(self, x, t):
        L = self.layout
        parts = {"x": np.asarray(x)}
        parts.update({name: self.buffer[getattr(L, name)] for name in L.names})
        check_finite(self.name, t, **parts)
        raise SimulationError(f"{self.name}: non-finite value at t = {t:.6g} s")
