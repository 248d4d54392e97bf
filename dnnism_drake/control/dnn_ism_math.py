"""The sampled DNN-ISM controller of Ch. 5 (and its plug-ins for Ch. 6-10) as one pure-numpy step.

Never imports pydrake. :class:`DnnIsmCore` is the numerics of
:class:`~dnnism_drake.control.dnn_ism.DnnIsmController`: an immutable configuration plus a
flat state layout, and ``step(state, x, x_ref, xdot_ref, t, ...)`` which overwrites ``state``
with the state after sample k. Per sample t_k (spec-ch5 §5.3, in this order, all from the
SAME x_k, so nothing is delayed):

0. the anchor: at the first sample w := C x_k, so sigma(t0) = 0 from the ACTUAL initial
   state (P2); again at a configured reset (a change of the ``mode`` input, a jump of x*);
1. the model at x_k: f_hat_k = Phi_hat(x_k), B_hat_k = vec^-1 Psi_hat(x_k) (5.17); or the
   true f2, B (oracle mode, scheme S0); or a known B(x_k) (or M^-1) with only Phi_hat
   learned, Phi_hat possibly a torque-level drift (f2_hat = B Phi_hat, (9.15));
2. the nominal control u_n,k, (5.71) or (5.73), or the ``u_n`` input (external nominal);
3. sigma_k = C x_k - w_k (identity I1 of (5.39)-(5.43));
4. rho_k = rho1 + rho2 ||u_n,k||, u_r,k = sign rho (5.44) / sign law / (5.70), the
   average-control filter (5.67)-(5.68) in exact discretisation, u_k = u_n,k + u_r,k (or + u_av,k);
5. w_{k+1} = w_k + Ts (C1 f1_k + C2 (f2_hat_k + B_hat_k u_n,k)) (driven by u_n, never u);
6. phase 1: theta <- R(theta + Ts proj(Gamma ⊙ Lambda^T g)) for the networks (5.45)-(5.49),
   App. A, with g built from e = sigma or the BLF error (6.53)-(6.55); then the gain law
   ((5.60) in phase 2, (7.14a), or the leaky (9.22) from t0);
7. the phase supervisor (t1 with arming and dwell, spec §2.10 / P4).

Each law is ONE object or function of its own module (sliding_math, nominal_math,
switching_math, gains_math, estimator_math, networks.projection), built once in
:class:`DnnIsmCore` and called in :meth:`DnnIsmCore.step`; the modular LeafSystems
(:mod:`~dnnism_drake.control.modular`) call the same objects. The composite differs only in
memory layout: both networks are evaluated as ONE block-diagonal network
(:class:`~dnnism_drake.control.fused_pair.FusedPair`, when they have the same depth and
activation) with a backprop VJP, in buffers bound to the state (never explicit Kronecker
Jacobians); the gradient is masked and scaled by Ts Gamma_j in one call; the rate projection
is skipped while the stored norm ratio shows every block strictly inside its ball; NaN/inf are
caught from the scalars the step computes anyway (||sigma||, ||u_n||, rho, the norm ratio).

Every logged signal (sigma_k, u_n,k, u_r,k, rho_k, f_hat_k, B_hat_k, block norms, counts) is
part of the state, so the LeafSystem's logged outputs are all taken from discrete state (u_k
is held on [t_k, t_k+1)). ``vjp="explicit"`` replaces the VJP by the explicit Kronecker
Jacobians Lambda_j (5.26), (5.28), (5.37) of Sec. 5.4.1, for the timing comparison only.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import typing

import numpy as np
import scipy.linalg as _sla

from dnnism_drake.control.estimator_math import (
    AdaptationError,
    AdaptationErrorConfig,
    AdaptiveNetwork,
    Cotangents,
    NetworkConfig,
)
from dnnism_drake.control.fused_pair import FusedPair, can_fuse
from dnnism_drake.control.gains_math import GainConfig, GainLaw, SupervisorConfig, supervisor_step
from dnnism_drake.control.nominal_math import (
    DuffingNominalConfig,
    ExternalNominalConfig,
    FeedbackLinearizingNominalConfig,
    make_nominal_law,
)
from dnnism_drake.control.sliding_math import (
    IntegralSlidingLaw,
    SlidingConfig,
    predicted_x2_rate,
    reference_jumped,
)
from dnnism_drake.control.switching_math import SwitchingConfig, lowpass_factor, lowpass_update, switching_law
from dnnism_drake.errors import ConfigError, SimulationError, check_finite, check_positive
from dnnism_drake.networks import MlpWorkspace
from dnnism_drake.networks.projection import project_rate_blocks, reproject_blocks

MODELS = ("dnn", "oracle", "known_B")
VJP_MODES = ("backprop", "explicit")
KNOWN_B_FORMS = ("B", "M")
KNOWN_B_SOURCES = ("port", "callable")
DRIFT_OUTPUTS = ("acceleration", "torque")

_PRESETS = "start from a preset (duffing_config(), panda_sim_config()) or set every plant-specific field"


@dataclasses.dataclass
class DnnIsmConfig:
    """Everything the sampled DNN-ISM controller needs. Plant-neutral: the sizes and the
    plant-specific gains are not set by default (0 / nan) and :meth:`validate` names them;
    the presets :func:`duffing_config` (§5.5.1) and :func:`panda_sim_config` (§5.5.2) set them.

    Attributes:
        period: the sampling period Ts [s]; 1e-4, the dissertation's in every simulation
            (1/800 s is the real-robot rate of §5.6).
        num_states: n, the size of x (must match the plant's state port); 0 = not set.
        num_inputs: m, the size of u (must match the plant's input port); 0 = not set.
        sliding: C1, C2, the f1 mode, the anchor resets, (5.5), §2.12, spec-ch6 §2.6.
        model: ``"dnn"`` (both networks: DNN-ISM), ``"oracle"`` (the model-based ideal ISM S0:
            the true f2 and B come in on ports ``f_true`` and ``B_true``; no networks) or
            ``"known_B"`` (B(x) is known, from the ``B_known`` port or a callable; only the
            drift network Phi_hat is learned: Ch. 7 (B known), Ch. 9 (B = M(q)^-1)).
        known_B_form: what the known model gives: ``"B"`` (B(x), m^2 column-major) or ``"M"``
            (an inertia matrix M(q) with B = M^-1, solved by Cholesky each sample).
        known_B_source: ``"port"`` (input port ``B_known``) or ``"callable"`` (the
            ``known_B`` constructor argument, x -> m x m).
        drift_output: ``"acceleration"`` (Phi_hat estimates f2, Ch. 5) or ``"torque"``
            (Phi_hat estimates a torque-level drift and f2_hat = B Phi_hat, (9.15)-(9.19); needs
            ``model="known_B"``; the cotangent becomes B^T C2^T e, i.e. M^-T C2^T sigma).
        adapt_weights: False freezes the weights at their initial values (the "learning
            matters" comparison, review-ch5 §2.5); the supervisor and gains run as usual.
        seed: seed of the initial weights (numpy default_rng; Phi_hat drawn first, then Psi_hat).
        phi: the drift network Phi_hat (its learning rate is not set by default).
        psi: the control-effectiveness network Psi_hat (``model="dnn"`` only).
        psi_output_bias: b0 in the initial output bias vec(b0 I_m) of Psi_hat, so that
            B_hat(t0) is close to b0 I [NOT REPORTED; spec P6: with bias 0 the Duffing run
            fails; 1 keeps B_hat(t0) invertible and C2 B_hat(t0) positive definite for C2 = c I].
        nominal: ``!FeedbackLinearizingNominalConfig`` (5.73, the default law; its gains are not
            set by default), ``!DuffingNominalConfig`` (5.71, m = 1) or
            ``!ExternalNominalConfig`` (u_n on the ``u_n`` input port).
        error: the adaptation error e (sigma, or the BLF error of scheme C).
        switching: the discontinuous law, its sign and the optional average-control filter.
        gain: rho = rho1 + rho2 ||u_n|| and its law ((5.60), (7.14a), (9.22)).
        supervisor: the phase-1 -> phase-2 switch at t1.
        vjp: ``"backprop"`` (default) or ``"explicit"`` (Kronecker Lambda_j; timing only).
        check_finite: stop with SimulationError on NaN/inf in x or in the new state.
        check_state: the state at which C2 B_hat(t0) is checked to be positive definite
            (Ass. 5.4) at construction (empty = the origin) [implementation choice: x(t0) is
            not known then].
    """

    period: float = 1e-4
    num_states: int = 0
    num_inputs: int = 0
    sliding: SlidingConfig = dataclasses.field(default_factory=SlidingConfig)
    model: str = "dnn"
    known_B_form: str = "B"
    known_B_source: str = "port"
    drift_output: str = "acceleration"
    adapt_weights: bool = True
    seed: int = 0
    phi: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    psi: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    psi_output_bias: float = 1.0
    nominal: typing.Union[FeedbackLinearizingNominalConfig, DuffingNominalConfig, ExternalNominalConfig] = \
        dataclasses.field(default_factory=FeedbackLinearizingNominalConfig)
    error: AdaptationErrorConfig = dataclasses.field(default_factory=AdaptationErrorConfig)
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
                hint = f"; {_PRESETS}" if v == 0 else ""
                raise ConfigError(f"{where}.{name}={v!r} must be a positive integer{hint}")
        n, m = int(self.num_states), int(self.num_inputs)
        if m > n or (m == n and self.sliding.f1 != "none"):
            raise ConfigError(f"{where}: num_inputs={m!r} must be < num_states={n!r} (class (5.1): x = [x1; x2], "
                              "x2 of size m), or equal to it with sliding.f1='none' (no x1 part, scheme C (6.39))")
        self.sliding.validate(f"{where}.sliding")
        self.sliding.matrices(n, m, f"{where}.sliding")
        if self.sliding.form != "state":
            raise ConfigError(f"{where}.sliding.form={self.sliding.form!r}: the controller uses the state form; the "
                              "observer form (7.10) is for IntegralSlidingVariable(form='observer') and the UIOs")
        if self.model not in MODELS:
            raise ConfigError(f"{where}.model={self.model!r}; allowed: {MODELS}")
        if self.known_B_form not in KNOWN_B_FORMS:
            raise ConfigError(f"{where}.known_B_form={self.known_B_form!r}; allowed: {KNOWN_B_FORMS}")
        if self.known_B_source not in KNOWN_B_SOURCES:
            raise ConfigError(f"{where}.known_B_source={self.known_B_source!r}; allowed: {KNOWN_B_SOURCES}")
        if self.drift_output not in DRIFT_OUTPUTS:
            raise ConfigError(f"{where}.drift_output={self.drift_output!r}; allowed: {DRIFT_OUTPUTS}")
        if self.drift_output == "torque" and (self.model != "known_B" or self.sliding.f1 == "network"):
            raise ConfigError(f"{where}.drift_output='torque' (f2_hat = B Phi_hat, (9.15)) needs model='known_B' and a "
                              f"known f1; got model={self.model!r}, sliding.f1={self.sliding.f1!r}")
        if self.model != "oracle":
            self.phi.validate(f"{where}.phi")
            self.phi.require_learning_rate(f"{where}.phi")
        if self.model == "dnn":
            self.psi.validate(f"{where}.psi")
            self.psi.require_learning_rate(f"{where}.psi")
        if not math.isfinite(self.psi_output_bias):
            raise ConfigError(f"{where}.psi_output_bias={self.psi_output_bias!r} must be finite")
        make_nominal_law(self.nominal, n, m, f"{where}.nominal")
        self.error.validate(f"{where}.error")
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
    """The §5.5.1 Duffing controller (spec-ch5 §3.1), with field overrides.

    n = 2, m = 1, f1 = x2, C1 = C2 = 1, 2 x 16 tanh nets, Gamma_Phi = 10, Gamma_Psi = 5,
    Psi_hat output bias 1, (5.71) with K = [1 2], rho = 0.11 + 0.01 |u_n|, gamma_hi = 1
    (B = 1), T_arm = T_dwell = 1 s (spec §2.10), Ts = 1e-4.
    """
    cfg = DnnIsmConfig(
        period=1e-4, num_states=2, num_inputs=1,
        phi=NetworkConfig(hidden=[16, 16], learning_rate=10.0),
        psi=NetworkConfig(hidden=[16, 16], learning_rate=5.0),
        psi_output_bias=1.0,
        nominal=DuffingNominalConfig(),
        gain=GainConfig(rho1=0.11, rho2=0.01, gamma_hi=1.0),
        supervisor=SupervisorConfig(t_arm=1.0, t_dwell=1.0),
    )
    return dataclasses.replace(cfg, **overrides)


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


def panda_hardware_config(**overrides) -> DnnIsmConfig:
    """The §5.6 real-robot controller (spec-ch5 §3.4), with field overrides: 800 Hz (Ts = 1/800 s),
    Phi_hat 2 x 16, Psi_hat 5 x 16, Kp = Kd = I, rho = 1.5 + 0.75 ||u_n||, gamma_hi = 5, u_r filtered
    by the average control (5.67)-(5.68) with mu = 0.01 s, T_arm = T_dwell = 0.5 s."""
    cfg = panda_sim_config(
        period=1.0 / 800.0,
        phi=NetworkConfig(hidden=[16, 16], learning_rate=50.0),
        psi=NetworkConfig(hidden=[16, 16, 16, 16, 16], learning_rate=250.0),
        nominal=FeedbackLinearizingNominalConfig(kp=1.0, kd=1.0),
        gain=GainConfig(rho1=1.5, rho2=0.75, gamma_hi=5.0),
        switching=SwitchingConfig(law="unit_vector", filtered=True, mu=0.01),
        supervisor=SupervisorConfig(t_arm=0.5, t_dwell=0.5),
    )
    return dataclasses.replace(cfg, **overrides)


def panda_handover_config(**overrides) -> DnnIsmConfig:
    """The adaptive DNN-ISM of Theorem 9.1 on the Panda (§9.2.2-§9.3, spec-ch9 §2.9-§2.15),
    with field overrides.

    n = 14, m = 7, f1 = q̇, C1 = C2 = I (9.7); ONE network, 2 x 16 tanh, input [q; q̇], output
    the torque-level drift tau_h - v (9.14)-(9.15) with f2_hat = M(q)^-1 Phi_hat
    (``model="known_B"``, ``known_B_form="M"``: M(q) is known, libfranka's; pass it with the
    ``known_B`` callable or the ``B_known`` port), Gamma_j = I (learning rate 1); the adaptation
    (9.19) with the cotangent M^-T C2^T sigma; (9.18) = (5.73) with Kp = Kd = 5 I (it equals
    -M(Kp e + Kd e' - q̈*) - Phi_hat); u_r = -rho_hat sigma/||sigma|| (9.21) with the leaky law
    (9.22) from rho_hat(t0) = 0, mu = 0.85, eps_sigma = 0.3 and the ||C2 M^-1|| factor of the
    proof (``gain.leaky_norm="proof"``; "plain" = the OCR); no phases (the weights adapt from
    t0, Thm 9.1); Ts = 1 ms (libfranka's 1 kHz) [ASSUMPTION: not reported].

    [ASSUMPTION] values the dissertation omits: the weight balls Vbar_j = 30 with alpha = 3
    (spec §2.12), initial weights N(0, 0.1^2) (the library's; spec §2.9 suggests a zero output
    layer; both give Phi_hat(t0) ~ 0), and the cap rho1_bar = 100 N m on rho_hat, a safeguard
    far above the torque a 7-DoF Panda joint can use (acceptance A5 asks max rho_hat <= 20,
    so the cap never decides it).
    """
    cfg = DnnIsmConfig(
        period=1e-3, num_states=14, num_inputs=7,
        model="known_B", known_B_form="M", known_B_source="callable", drift_output="torque",
        phi=NetworkConfig(hidden=[16, 16], learning_rate=1.0, bound=30.0, alpha_fraction=0.1),
        nominal=FeedbackLinearizingNominalConfig(kp=5.0, kd=5.0),
        gain=GainConfig(rho1=0.0, rho2=0.0, law="leaky", adapt_in="always", mu=0.85, eps_sigma=0.3,
                        leaky_norm="proof", rho1_bar=100.0),
        supervisor=SupervisorConfig(enabled=False),
    )
    return dataclasses.replace(cfg, **overrides)


def panda_avoidance_config(**overrides) -> DnnIsmConfig:
    """The "standard ISM" of the Chapter 10 collision avoidance (spec-ch10 §2.7), with field
    overrides: the model-based ISM (``model="oracle"``: f2 = -M^-1 C q̇ and B = M^-1 of the
    digital twin on the ``f_true``/``B_true`` ports), C1 = C2 = I, (5.73) = the computed torque
    M(q̈* - Kp e - Kd ė) + C q̇ with Kp = 25, Kd = 10 (critically damped at 5 rad/s), the unit
    vector u_r = -rho sigma/||sigma|| with constant rho = 1.5 N m, the average-control filter
    (5.67)-(5.68) with mu = 0.01 s, sigma re-anchored (w := C x) at every jump of the
    piecewise-constant reference q* (``sliding.reset_on_reference_jump``, spec §2.7), 1 kHz.

    [NOT GIVEN] in Ch. 10: every gain and the rate; these are the spec's, checked on a prototype
    (spec §3.3: with the Ch. 9 gains Kp = Kd = 5 the robot is too slow to avoid, min distance
    3 cm). ``model="dnn"`` (with ``phi``/``psi`` learning rates, e.g. from
    :func:`panda_sim_config`) gives the DNN-ISM option of the issue.
    """
    cfg = DnnIsmConfig(
        period=1e-3, num_states=14, num_inputs=7, model="oracle",
        sliding=SlidingConfig(reset_on_reference_jump=1e-9),
        nominal=FeedbackLinearizingNominalConfig(kp=25.0, kd=10.0),
        gain=GainConfig(rho1=1.5, rho2=0.0, law="constant"),
        switching=SwitchingConfig(law="unit_vector", filtered=True, mu=0.01),
        supervisor=SupervisorConfig(enabled=False),
    )
    return dataclasses.replace(cfg, **overrides)


def tank_config(**overrides) -> DnnIsmConfig:
    """The §6.3.4 barrier-Lyapunov DNN-ISM of scheme C on the double tank (spec-ch6 §6.C, §8.5),
    with field overrides.

    n = m = 2 without an x1 part (``sliding.f1 = "none"``, C2 = I, (6.39)-(6.41)); Phi_hat (the
    whole f) and Psi_hat 2 x 8 tanh with Gamma = 10 (L = [3, 9, 9, 2] and [3, 9, 9, 4]); Psi_hat
    output bias b0 = (gamma + gamma_bar)/2 = (1/S2 + 1/S1)/2 = 45.54, the centre of the known
    eigenvalue bounds [32.26, 58.82] of B = diag(1/S1, 1/S2) (A5.2) [ASSUMED: spec §8.6 asks for
    b0 inside [gamma, gamma_bar]; its suggested 32 lies just below gamma and, measured, lets
    ||sigma|| reach eps_sigma after the first reference step]; the BLF error (6.52)-(6.55) with
    eps_sigma = 0.05 [UNSURE: inferred from the radius drop 0.325 -> 0.275 of (6.57)];
    rho = 0.05 + 0.05 ||u_n|| constant (Thm 6.3, u_n = u_qp); weights adapting the whole run
    (no phase-2 latch, spec §8.5); u_n from an external QP (``ExternalNominalConfig``);
    Ts = 5e-4 s.
    """
    cfg = DnnIsmConfig(
        period=5e-4, num_states=2, num_inputs=2,
        sliding=SlidingConfig(f1="none"),
        phi=NetworkConfig(hidden=[8, 8], learning_rate=10.0),
        psi=NetworkConfig(hidden=[8, 8], learning_rate=10.0),
        psi_output_bias=0.5 * (1.0 / 0.017 + 1.0 / 0.031),
        nominal=ExternalNominalConfig(),
        error=AdaptationErrorConfig(kind="blf", eps_sigma=0.05),
        gain=GainConfig(rho1=0.05, rho2=0.05, law="constant"),
        supervisor=SupervisorConfig(enabled=False),
    )
    return dataclasses.replace(cfg, **overrides)


class StateLayout:
    """Named slices of the controller's flat state vector.

    The first ``num_signals`` entries are the logged signals (the LeafSystem keeps them in
    their own discrete-state group, so that one logger records them without the weights):
    ``u`` (m), ``sigma`` (m), ``u_n`` (m), ``u_r`` (m: the law's output, before the
    filter), ``u_av`` (m: the filter state, (5.68)), ``rho`` (1: rho_k), ``rho_hat`` (2:
    rho1, rho2), ``phase`` (1: 1 or 2), ``t1`` (1: -1 until phase 2), ``w`` (m), ``f_hat``
    (m, or n in the general case), ``B_hat`` (m^2, column-major; the known B in
    ``model="known_B"``), ``norm_ratio`` (1: max_b ||theta_b||/(Vbar_b + alpha_b)),
    ``projection_count`` (1: cumulative block activations of the projection), ``svd_count``
    (1: cumulative SVD fallbacks of B_hat^+), ``reset_count`` (1: anchor resets of sigma after
    the first sample), ``blf_violations`` (1: samples where ||sigma|| reached the BLF clamp),
    ``block_norms2`` (one ||theta_b||^2 per projection block, in
    :attr:`DnnIsmCore.block_labels` order). Then the internal part: ``initialized``,
    ``below``, ``below_since``, ``t0``, ``mode_prev`` (1 each), ``xref_prev``,
    ``xdref_prev`` (n each: the reference of the previous sample, for the jump reset) and
    ``theta``, the weights of the networks (in the fused layout of
    :class:`~dnnism_drake.control.fused_pair.FusedPair` when the two networks can be fused,
    else theta_Phi then theta_Psi in the :class:`Mlp` layout; use :meth:`DnnIsmCore.weights`
    to read them as Mlp theta).
    """

    SIGNALS = ("u", "sigma", "u_n", "u_r", "u_av", "rho", "rho_hat", "phase", "t1", "w", "f_hat", "B_hat",
               "norm_ratio", "projection_count", "svd_count", "reset_count", "blf_violations", "block_norms2")

    def __init__(self, m: int, n_f: int, n_blocks: int, n_theta: int, n: int | None = None):
        n = 2 * m if n is None else int(n)
        sizes = dict(u=m, sigma=m, u_n=m, u_r=m, u_av=m, rho=1, rho_hat=2, phase=1, t1=1, w=m, f_hat=n_f,
                     B_hat=m * m, norm_ratio=1, projection_count=1, svd_count=1, reset_count=1, blf_violations=1,
                     block_norms2=n_blocks, initialized=1, below=1, below_since=1, t0=1, mode_prev=1,
                     xref_prev=n, xdref_prev=n, theta=n_theta)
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
        for name in ("rho", "phase", "t1", "norm_ratio", "projection_count", "svd_count", "reset_count",
                     "blf_violations", "initialized", "below", "below_since", "t0", "mode_prev"):
            setattr(self, "i_" + name, getattr(self, name).start)

    def view(self, state, name: str) -> np.ndarray:
        """The named part of ``state`` (a view)."""
        return state[getattr(self, name)]


def initial_weights(config: DnnIsmConfig) -> tuple[np.ndarray, np.ndarray | None]:
    """theta_Phi(t0), theta_Psi(t0): N(0, std^2) from ``default_rng(seed)``, Phi_hat first;
    Psi_hat's output bias vec(b0 I_m) (spec P6). theta_Psi is None unless ``model="dnn"``."""
    m = int(config.num_inputs)
    phi_net, psi_net = network_shapes(config)
    rng = np.random.default_rng(int(config.seed))
    th_phi = phi_net.init_params(rng, std=config.phi.init_std)
    if psi_net is None:
        return th_phi, None
    th_psi = psi_net.init_params(rng, std=config.psi.init_std,
                                 output_bias=config.psi_output_bias * np.eye(m).reshape(-1, order="F"))
    return th_phi, th_psi


def network_shapes(config: DnnIsmConfig):
    """The (Phi_hat, Psi_hat) :class:`Mlp` shapes: Phi_hat outputs f2 (m), [f1; f2] (n, two
    heads) or a torque-level drift (m); Psi_hat outputs vec(B) (m^2) with m heads (one per
    column of B), or is None when B is known."""
    n, m = int(config.num_states), int(config.num_inputs)
    if config.sliding.f1 == "network":
        phi = config.phi.make_mlp(n, n, heads=(n - m, m))
    else:
        phi = config.phi.make_mlp(n, m)
    psi = config.psi.make_mlp(n, m * m, heads=(m,) * m) if config.model == "dnn" else None
    return phi, psi


class DnnIsmCore:
    """Immutable configuration + state layout + ``step``: the numerics of one controller.

    Each law is an object of its own module, built once here and called in :meth:`step`
    (the modular blocks call the same objects): :class:`IntegralSlidingLaw`,
    the nominal law (:func:`make_nominal_law`), :class:`GainLaw`, :func:`switching_law`,
    :func:`lowpass_update`, :class:`AdaptationError`, :class:`Cotangents`,
    :func:`supervisor_step` and the block projection (:func:`project_rate_blocks`,
    :func:`reproject_blocks`). Only the memory layout is fused: both networks are evaluated
    as one block-diagonal network (:class:`FusedPair`) in a buffer bound to the state.

    Args:
        config: a :class:`DnnIsmConfig` (validated here).
        known_f1: f1(x) -> array (n - m), required iff ``config.sliding.f1 == "callable"``.
        known_B: x -> m x m (B(x), or M(x) with ``known_B_form="M"``), required iff
            ``model="known_B"`` and ``known_B_source="callable"``.
        name: the block name used in SimulationError messages.
        fuse: evaluate the two networks as one block-diagonal network when they have the
            same depth and activation (:class:`FusedPair`; the state then holds the weights
            in the fused layout). False forces two separate workspaces (same numbers).

    Attributes:
        layout: the :class:`StateLayout`.
        buffer: a state-sized scratch array; :meth:`step` is fastest when given this array
            (its views are precomputed), otherwise it copies in and out.
        phi, psi: the :class:`AdaptiveNetwork` (None when absent).
        fused: the :class:`FusedPair` used for both networks, or None.
        C1, C2, C: the sliding matrices.
        block_labels: (network, block index in ``Mlp.projection_blocks()``) per entry of
            ``block_norms2``.
        external_nominal, known_B_port, mode_port: which optional inputs :meth:`step` reads.
    """

    def __init__(self, config: DnnIsmConfig, *, known_f1=None, known_B=None, name: str = "DnnIsmController",
                 fuse: bool = True):
        if config is None or not isinstance(config, DnnIsmConfig):
            raise ConfigError(f"{name}: config={config!r} must be a DnnIsmConfig; {_PRESETS}")
        config.validate()
        self.config = config
        self.name = name
        n, m = int(config.num_states), int(config.num_inputs)
        self.n, self.m, self.p = n, m, n - m
        self.C1, self.C2 = config.sliding.matrices(n, m, "DnnIsmConfig.sliding")
        self.C = np.hstack([self.C1, self.C2])
        self.f1_mode = config.sliding.f1
        if (self.f1_mode == "callable") != (known_f1 is not None):
            raise ConfigError(f"{name}: known_f1 must be given iff sliding.f1 == 'callable' "
                              f"(sliding.f1={self.f1_mode!r}, known_f1={known_f1!r})")
        self.known_f1 = known_f1
        self.model = config.model
        self.oracle = config.model == "oracle"
        self.known_model = config.model == "known_B"
        want_callable = self.known_model and config.known_B_source == "callable"
        if want_callable != (known_B is not None):
            raise ConfigError(f"{name}: known_B must be given iff model == 'known_B' and known_B_source == 'callable' "
                              f"(model={config.model!r}, known_B_source={config.known_B_source!r}, "
                              f"known_B={known_B!r})")
        self.known_B = known_B
        self.known_B_port = self.known_model and config.known_B_source == "port"
        self.known_is_M = config.known_B_form == "M"
        self._eye_m = np.eye(m)
        self.torque_drift = config.drift_output == "torque"
        self.general = self.f1_mode == "network"
        self.Ts = float(config.period)
        self.n_f = n if self.general else m
        # ---- the laws (one object each, shared with the modular blocks)
        self.sliding_law = IntegralSlidingLaw(self.C1, self.C2, self.Ts)
        self.cotangents = Cotangents(self.C1, self.C2, self.general)
        self.error_law = AdaptationError(config.error, m, "DnnIsmConfig.error")
        self.nominal_law = make_nominal_law(config.nominal, n, m, "DnnIsmConfig.nominal")
        self.external_nominal = self.nominal_law is None
        self.gain_law = GainLaw(config.gain, self.C2, self.Ts, "DnnIsmConfig.gain")
        sw = config.switching
        self._law, self._eps_bl, self._sign = sw.law, float(sw.eps_bl), float(sw.sign)
        self._filtered = bool(sw.filtered)
        self._a_f = lowpass_factor(self.Ts, sw.mu)
        self.mode_port = bool(config.sliding.reset_on_mode)
        self._jump = float(config.sliding.reset_on_reference_jump)
        sup = config.supervisor
        self._sup = (bool(sup.enabled), float(sup.varsigma), float(sup.t_arm), float(sup.t_dwell))
        self._adapt = bool(config.adapt_weights) and not self.oracle
        self._check = bool(config.check_finite)
        self._explicit = config.vjp == "explicit"
        # ---- networks and their blocks
        self.phi = self.psi = self.fused = None
        self._fused_shape = None
        self.block_labels: list[tuple[str, int]] = []
        n_theta = 0
        if not self.oracle:
            phi_net, psi_net = network_shapes(config)
            th_phi, th_psi = initial_weights(config)
            self.phi = AdaptiveNetwork(phi_net, config.phi, th_phi, where=f"{name}: phi")
            order = [(0, b) for b in range(len(self.phi.blocks))]
            n_theta = phi_net.num_params
            if psi_net is not None:
                self.psi = AdaptiveNetwork(psi_net, config.psi, th_psi, where=f"{name}: psi")
                if fuse and can_fuse(phi_net, psi_net):
                    self._fused_shape = FusedPair(phi_net, psi_net)   # shape + maps (scratch unused)
                    n_theta = self._fused_shape.size
                    order = list(zip(self._fused_shape.block_net, self._fused_shape.mlp_block))
                else:
                    n_theta = phi_net.num_params + psi_net.num_params
                    order += [(1, b) for b in range(len(self.psi.blocks))]
            self.block_labels = [("phi" if net == 0 else "psi", int(b)) for net, b in order]
        self.layout = L = StateLayout(m, self.n_f, len(self.block_labels), n_theta, n)
        # ---- the state buffer and its views (the LeafSystem steps this array in place)
        self.buffer = np.zeros(L.size)
        self._now = None
        self._bind(self.buffer)
        self._check_assumption_5_4(name)

    # ------------------------------------------------------------------ set-up
    def _bind(self, buf):
        """Precomputes views of ``buf`` and the network workspaces bound to its theta."""
        L, m, n = self.layout, self.m, self.n
        self._v = {name: buf[getattr(L, name)] for name in L.names}
        self._B_v = buf[L.B_hat].reshape((m, m), order="F")          # vec^-1, column-major (5.17)
        self._est_v = buf[L.estimates]
        self._e = np.zeros(n)
        self._y2 = np.zeros(m)
        self._torque = np.zeros(m)
        if self.oracle:
            return
        th = buf[L.theta]
        nets = [self.phi] + ([self.psi] if self.psi is not None else [])
        if self._fused_shape is not None:
            fp = FusedPair(self.phi.net, self.psi.net, theta=th)
            self.fused = fp
            self._blocks = list(fp.blocks)
            self._adapt_blocks = list(fp.blocks)                          # structural entries not stored
            self._struct2 = fp.block_struct.copy()
            self._norm_add = self._struct2                                # the structural 1^2 is not stored
            pick = lambda attr: np.array([getattr(nets[a], attr)[b] for a, b in zip(fp.block_net, fp.mlp_block)])
            self._bounds, self._alphas, self._radius = pick("bounds"), pick("alpha"), pick("radius")
            self._block_starts = fp.block_starts
            self._gmask = self.Ts * fp.scale_vector(self.phi.gamma, self.psi.gamma)   # 0 off the diagonal blocks
            self._grad = fp.grad
            self._net_of_block = fp.block_net
            self._g_phi = fp.cotangent[: self.n_f]
            self._g_psi = fp.cotangent[self.n_f:].reshape(m, m)           # row i = u_n,i C2^T e
        else:
            offs = np.cumsum([0] + [a.net.num_params for a in nets])
            self._ws = [MlpWorkspace(a.net, theta=th[offs[i]:offs[i + 1]]) for i, a in enumerate(nets)]
            self._blocks, self._adapt_blocks = [], []
            for i, a in enumerate(nets):
                o = int(offs[i])
                self._blocks += [(o + s_.start, o + s_.stop) for s_ in a.blocks]
                self._adapt_blocks += [(o + s_.start, o + s_.stop) for s_ in a.adapt_blocks]
            cat = lambda attr: np.concatenate([getattr(a, attr) for a in nets])
            self._struct2 = cat("struct2")
            self._norm_add = np.zeros(len(self._struct2))                 # full Mlp blocks: already included
            self._bounds, self._alphas = cat("bounds"), cat("alpha")
            self._radius = cat("radius")
            self._block_starts = np.array([b[0] for b in self._blocks], dtype=np.intp)
            self._gmask = self.Ts * cat("gamma")
            self._grad = np.zeros(th.size)
            self._net_of_block = np.concatenate([np.full(len(a.blocks), i) for i, a in enumerate(nets)])
            self._g_phi = np.zeros(self.n_f)
            self._g_psi = np.zeros((m, m))
        self._proj_on = np.array([nets[a].projection for a in self._net_of_block])
        self._rep_on = np.array([nets[a].reproject for a in self._net_of_block])
        self._th = th
        self._inv_r2 = 1.0 / self._radius ** 2
        self._sq = np.zeros(th.size)
        self._rv = np.zeros(len(self._blocks))
        # below this norm ratio every block is strictly inside its ball B (rate projection = identity)
        self._inside2 = (float(np.min(self._bounds / self._radius)) ** 2 if np.any(self._proj_on) else math.inf)
        self._any_rep = bool(np.any(self._rep_on))

    def _check_assumption_5_4(self, name):
        """Ass. 5.4: C2 B_hat(t0) positive definite (x^T C2 B x > 0 for x != 0, i.e. its symmetric
        part has positive eigenvalues), at ``check_state``; with a known B callable, C2 B there."""
        if self.oracle or self.known_B_port:
            return
        x = np.asarray(self.config.check_state, dtype=float) if self.config.check_state else np.zeros(self.n)
        if self.known_model:
            B = self._known_B_matrix(self.known_B(x))
            what = "B(x)"
        else:
            B = self.psi.forward(self.psi.theta0, x).reshape((self.m, self.m), order="F")
            what = "B_hat(t0)"
        A = self.C2 @ B
        with np.errstate(all="ignore"):
            lam = float(np.min(np.linalg.eigvalsh(0.5 * (A + A.T)))) if np.all(np.isfinite(A)) else math.nan
        if not lam > 0.0:
            raise ConfigError(f"{name}: C2 {what} is not positive definite at x = {x.tolist()!r} (smallest "
                              f"eigenvalue of its symmetric part {lam:.3g}); Ass. 5.4 needs C2 B positive definite "
                              f"(check sliding.C2={self.C2.tolist()!r} and psi_output_bias / the known B)")

    def _known_B_matrix(self, value) -> np.ndarray:
        """B (m x m) from a known B or M value (m x m, or m^2 column-major)."""
        a = np.asarray(value, dtype=float)
        M = a.reshape((self.m, self.m), order="F") if a.ndim == 1 else a
        if not self.known_is_M:
            return M
        return _sla.cho_solve(_sla.cho_factor(M), self._eye_m)

    # ------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        """The state before the first sample: weights theta(t0), rho_hat = (rho1, rho2),
        phase 1, t1 = -1, w not yet initialised (it is set from x at the first sample, P2)."""
        L = self.layout
        s = np.zeros(L.size)
        r1, r2 = self.gain_law.initial()
        s[L.rho_hat] = (r1, r2)
        s[L.i_rho] = r1
        s[L.i_phase] = 1.0
        s[L.i_t1] = -1.0
        if not self.oracle:
            self.set_weights(s, self.phi.theta0, None if self.psi is None else self.psi.theta0)
        return s

    def weights(self, state) -> tuple[np.ndarray, np.ndarray | None]:
        """(theta_Phi, theta_Psi) of ``state`` in the :class:`Mlp` layout (copies; theta_Psi
        None when B is known)."""
        th = np.asarray(state)[self.layout.theta]
        if self._fused_shape is not None:
            return self._fused_shape.unpack(th)
        n_phi = self.phi.net.num_params
        return th[:n_phi].copy(), (th[n_phi:].copy() if self.psi is not None else None)

    def set_weights(self, state, theta_phi, theta_psi=None) -> None:
        """Writes Mlp-layout weights into ``state`` and refreshes the stored norms."""
        th = state[self.layout.theta]
        if self._fused_shape is not None:
            self._fused_shape.pack(theta_phi, theta_psi, out=th)
        else:
            n_phi = self.phi.net.num_params
            th[:n_phi] = theta_phi
            if self.psi is not None:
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

    def estimates(self, state, x, B_known=None) -> tuple[np.ndarray, np.ndarray]:
        """(f_hat(x), B_hat(x)) with the weights in ``state`` and the current x (no side effects):
        what :meth:`step` would compute at this sample (the ``f_hat_now``/``B_hat_now`` outputs).

        Oracle mode has no estimates (the controller forwards its f_true/B_true inputs)."""
        return self.estimates_from_theta(np.asarray(state)[self.layout.theta], x, B_known)

    def estimates_from_theta(self, theta, x, B_known=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`estimates` from the stored weights ``theta`` (the state's theta part, in the
        state's layout), through a scratch evaluator (fused when the step is)."""
        x = np.asarray(x, dtype=float)
        if self._now is None:
            if self._fused_shape is not None:
                self._now = FusedPair(self.phi.net, self.psi.net)
            else:
                self._now = [MlpWorkspace(a.net) for a in (self.phi, self.psi) if a is not None]
        m = self.m
        if self._fused_shape is not None:
            self._now.theta[:] = theta
            y = self._now.forward(x)
            f, B = y[: self.n_f].copy(), y[self.n_f:].reshape((m, m), order="F").copy()
            return f, B
        n_phi = self.phi.net.num_params
        self._now[0].load(theta[:n_phi])
        f = self._now[0].forward(x).copy()
        if self.known_model:
            B = self._known_B_matrix(self.known_B(x) if B_known is None and self.known_B is not None else B_known)
        else:
            self._now[1].load(theta[n_phi:])
            B = self._now[1].forward(x).reshape((m, m), order="F").copy()
        if self.torque_drift:
            f = B @ f
        return f, B

    # ------------------------------------------------------------------ step
    def step(self, state, x, x_ref, xdot_ref, t: float, f_true=None, B_true=None, *, u_n=None, B_known=None,
             mode=None) -> np.ndarray:
        """Advances ``state`` (in place) by one sample at time t with x = x(t_k).

        Args:
            state: the flat state (:attr:`layout`), overwritten with the state after t_k.
                Pass :attr:`buffer` for the fast path (no copies).
            x, x_ref, xdot_ref: x_k, x*_k, x*'_k (size n; xdot_ref[n-m:] is the nominal
                feed-forward; all of it predicts x* for the jump reset).
            t: the sample time t_k [s].
            f_true, B_true: oracle mode only: the true f2(x_k) (m; [f1; f2] (n) in the
                general case) and B(x_k) (m^2 column-major, or m x m).
            u_n: the external nominal u_n,k (``ExternalNominalConfig`` only).
            B_known: the known B(x_k) or M(q_k) (``model="known_B"`` with a port).
            mode: the mode input at t_k (``sliding.reset_on_mode``).
        Returns:
            ``state``.
        Raises:
            SimulationError: NaN or inf in x, the estimates, u or the weights (block name, t).
        """
        if state is not self.buffer:
            self.buffer[:] = state
            self._step(x, x_ref, xdot_ref, t, f_true, B_true, u_n, B_known, mode)
            state[:] = self.buffer
            return state
        self._step(x, x_ref, xdot_ref, t, f_true, B_true, u_n, B_known, mode)
        return state

    def _step(self, x, x_ref, xdot_ref, t, f_true, B_true, u_n_ext, B_known, mode):
        v, m, p = self._v, self.m, self.p
        buf = self.buffer
        L = self.layout
        sig, un, w = v["sigma"], v["u_n"], v["w"]
        sliding = self.sliding_law
        # 0. anchor: w := C x_k (sigma_k = 0) at the first sample (P2) and at the configured resets
        if buf[L.i_initialized] == 0.0:
            sliding.anchor(x, w)
            buf[L.i_initialized] = 1.0
            buf[L.i_t0] = t
        else:
            reset = False
            if self.mode_port and float(mode[0]) != buf[L.i_mode_prev]:
                reset = True
            if self._jump > 0.0 and reference_jumped(x_ref, v["xref_prev"], v["xdref_prev"], self.Ts, self._jump):
                reset = True
            if reset:
                sliding.anchor(x, w)
                buf[L.i_reset_count] += 1.0
        if self.mode_port:
            buf[L.i_mode_prev] = float(mode[0])
        if self._jump > 0.0:
            v["xref_prev"][:] = x_ref
            v["xdref_prev"][:] = xdot_ref
        # 1. estimates at x_k -> state [f_hat; B_hat]
        B = self._B_v
        if self.oracle:
            v["f_hat"][:] = f_true
            B_true = np.asarray(B_true, dtype=float)
            v["B_hat"][:] = B_true.reshape(-1, order="F") if B_true.ndim == 2 else B_true
        elif self.fused is not None:
            self.fused.forward(x, out=self._est_v)
        else:
            if self.known_model:
                B[:] = self._known_B_matrix(B_known if self.known_B_port else self.known_B(x))
            else:
                v["B_hat"][:] = self._ws[1].forward(x)
            if self.torque_drift:
                B.dot(self._ws[0].forward(x), out=v["f_hat"])          # f2_hat = B Phi_hat (9.15)
            else:
                v["f_hat"][:] = self._ws[0].forward(x)
        f_hat = v["f_hat"]
        f2 = f_hat[p:] if self.general else f_hat
        # 2. nominal control u_n,k
        if self.external_nominal:
            un[:] = u_n_ext
        else:
            e = np.subtract(x, x_ref, out=self._e)
            self.nominal_law(e, xdot_ref[p:], f2, B, un)
            if self.nominal_law.used_svd:
                buf[L.i_svd_count] += 1.0
        # 3. sigma_k = C x_k - w_k
        sliding.sigma(x, w, sig)
        s_norm = math.sqrt(float(sig.dot(sig)))
        un_norm = math.sqrt(float(un.dot(un)))
        # 4. gain, switching law, filter, u_k
        rho_hat = v["rho_hat"]
        rho = self.gain_law.value(rho_hat, un_norm)
        buf[L.i_rho] = rho
        ur = v["u_r"]
        switching_law(self._law, sig, rho, eps_bl=self._eps_bl, sign=self._sign, out=ur, norm=s_norm)
        if self._filtered:
            np.add(un, lowpass_update(v["u_av"], ur, self._a_f), out=v["u"])
        else:
            np.add(un, ur, out=v["u"])
        # 5. w_{k+1} = w_k + Ts (C1 f1 + C2 (f2_hat + B_hat u_n)): the model-predicted rate under u_n
        y2 = predicted_x2_rate(f2, B, un, self._y2)
        if self.f1_mode == "x2":
            f1 = x[p:]
        elif self.f1_mode == "callable":
            f1 = np.asarray(self.known_f1(x), dtype=float)
        else:
            f1 = f_hat[:p]
        sliding.advance(w, f1, y2)
        # 6. adaptation (phase 1) and gain law
        phase = buf[L.i_phase]
        if phase == 1.0 and self._adapt:
            err, violated = self.error_law(sig, s_norm)
            if violated:
                buf[L.i_blf_violations] += 1.0
            self._adapt_weights(x, err, un, B)
        if self.gain_law.adapts(phase):
            self.gain_law.step(rho_hat, s_norm, un_norm, B)
        # 7. supervisor (t1 with arming and dwell)
        enabled, varsigma, t_arm, t_dwell = self._sup
        if phase == 1.0 and enabled:
            ph, below, since, switched = supervisor_step(phase, buf[L.i_below], buf[L.i_below_since], t, buf[L.i_t0],
                                                         s_norm, varsigma=varsigma, t_arm=t_arm, t_dwell=t_dwell)
            buf[L.i_below], buf[L.i_below_since] = below, since
            if switched:
                buf[L.i_phase] = ph
                buf[L.i_t1] = t
        if self._check and not math.isfinite(s_norm + un_norm + rho + buf[L.i_norm_ratio]):
            self._raise_nonfinite(x, t)

    def _adapt_weights(self, x, err, un, B):
        """theta <- R(theta + Ts proj(Gamma ⊙ Lambda^T g)) for the networks, in place."""
        buf, L = self.buffer, self.layout
        cot = self.cotangents
        g2 = cot.c2t_e(err)
        cot.drift(err, self._g_phi, g2=g2, premultiplier=B if self.torque_drift else None)
        if self.psi is not None:
            cot.effectiveness(un, g2, self._g_psi)
        th = self._th
        grad = self._grad
        if self._explicit:
            tp, ts = self.weights(buf)
            gphi = self.phi.net.explicit_vjp(tp, x, np.ascontiguousarray(self._g_phi))
            if self.psi is None:
                grad[:] = gphi
            else:
                gpsi = self.psi.net.explicit_vjp(ts, x, self._g_psi.reshape(-1))
                grad[:] = self.fused.scale_vector(gphi, gpsi) if self.fused is not None else np.concatenate([gphi, gpsi])
        elif self.fused is not None:
            self.fused.vjp(None)                          # cotangent already in place
        else:
            n_phi = self.phi.net.num_params
            grad[:n_phi] = self._ws[0].vjp(self._g_phi)
            if self.psi is not None:
                grad[n_phi:] = self._ws[1].vjp(self._g_psi.reshape(-1))
        grad *= self._gmask                               # Ts Gamma ⊙ Lambda^T g (0 off the diagonal blocks)
        if buf[L.i_norm_ratio] ** 2 >= self._inside2:
            buf[L.i_projection_count] += project_rate_blocks(th, grad, self._adapt_blocks, self._bounds,
                                                             self._alphas, self._struct2, self._proj_on)
        th += grad
        bn2 = np.add.reduceat(np.multiply(th, th, out=self._sq), self._block_starts, out=buf[L.block_norms2])
        bn2 += self._norm_add
        r2 = float(np.multiply(bn2, self._inv_r2, out=self._rv).max())
        if r2 > 1.0 and self._any_rep:
            buf[L.i_projection_count] += reproject_blocks(th, self._adapt_blocks, self._radius, self._struct2,
                                                          self._rep_on, bn2)
            r2 = float(np.multiply(bn2, self._inv_r2, out=self._rv).max())
        buf[L.i_norm_ratio] = math.sqrt(r2)

    def _raise_nonfinite(self, x, t):
        L = self.layout
        parts = {"x": np.asarray(x)}
        parts.update({name: self.buffer[getattr(L, name)] for name in L.names})
        check_finite(self.name, t, **parts)
        raise SimulationError(f"{self.name}: non-finite value at t = {t:.6g} s")
