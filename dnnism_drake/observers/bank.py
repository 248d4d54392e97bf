"""The bank of SOSM UIOs of Sec. 8.3.2 on a robot model: per-joint parameters and δ̂_τ (8.30).

:class:`SosmUioBank` is a Diagram around :class:`~dnnism_drake.observers.sosm.SosmUio` (the
scalar observers (8.22)-(8.29), vectorised over the joints; the law is in
:mod:`~dnnism_drake.observers.sosm_math` and is not repeated here). It adds

* per-joint α_i, α_r,i (or F_i = α_i − α_r,i, (8.26)), β_i and thresholds Λ_a,low/high,i
  (:class:`SosmUioBankConfig`); joints with equal β share one ``SosmUio`` (``SosmUioConfig``
  has one β), so the usual uniform β is a single block;
* the torque-fault estimate δ̂_τ = M(q_c) δ̂_y (8.30), computed by Drake's C++
  ``InverseDynamics`` on the model at the state [q_c; 0] with the desired acceleration δ̂_y
  (at zero velocity the bias term vanishes, so the output is M(q_c) δ̂_y; the model's gravity,
  if any, is removed with a ``kGravityCompensation`` block).

:func:`raise_alpha_for_slew` gives the "α raised" reading of the two untrackable faults of the
π variant (spec P8-1); the other reading is the fault variant
``chapter8_fault_scenario(name, variant="no_pi")`` with the default α.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses

import numpy as np
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, Gain, MatrixGain, Multiplexer

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.faults.profiles import FaultProfile
from dnnism_drake.observers.residual import check_plant_model, model_has_gravity
from dnnism_drake.observers.sosm import SosmUio
from dnnism_drake.observers.sosm_math import SIGMA2_MODES, Y_TIMINGS, SosmUioConfig


@dataclasses.dataclass
class SosmUioBankConfig:
    """Per-joint parameters of the bank of SOSM UIOs (Sec. 8.3.2, Sec. 8.4).

    Every list has 1 entry (the same for all joints) or one entry per joint.

    Attributes:
        alpha: α_i > F_i, the amplitude of w (8.25) [rad/s³]; 100 (Sec. 8.4). v slews at most
            α_i, so it can follow δ_y,i only if α_i > max|δ̇_y,i| (P8-1; see
            :func:`raise_alpha_for_slew`).
        alpha_r: α_r,i = α_i − F_i (8.26), 0 < α_r ≤ α. [UNSURE: F_i not given] 20 = 0.2 α
            (less chattering than 0.5 α in the quick check, spec §3.2 / P8-4). Ignored when
            ``F`` is given.
        F: F_i, the bound |f_i| ≤ F_i of Ass. 8.6; empty (default) = use ``alpha_r``;
            otherwise α_r,i = α_i − F_i (must be > 0).
        beta: β_i > 0 of σ1 = β e1 + e2 (8.23); 1 (Sec. 8.4).
        period: the sampling period Ts [s]. [UNSURE: not stated] 1 ms (P8-2).
        threshold_low: Λ_a,low,i of (8.29) [rad/s²]; −0.5 (Sec. 8.4).
        threshold_high: Λ_a,high,i of (8.29) [rad/s²]; 0.5 (Sec. 8.4).
        sigma2_mode: how σ2 is obtained [UNSURE: not stated], see ``SosmUioConfig``;
            ``"velocity_fd"`` (default, P8-3).
        y_timing: see ``SosmUioConfig``. Default ``"applied_after"`` (unlike ``SosmUioConfig``),
            for the wiring of Fig. 8.2, where q_c, q̇_c come from the same sampled sensor that
            feeds the :class:`~dnnism_drake.observers.residual.InverseDynamicsPd` giving y: at
            the update t_k the bank reads the sensor's held sample x(t_(k−1)) and the y computed
            from it, which is applied on [t_(k−1), t_k) and shows only in the next sample; the
            motion between the previous and the current held sample was produced by the y read
            at the previous update (y_prev). ``"applied_before"`` is right when q_c, q̇_c are
            read from the plant directly (not sampled) and y through a ZeroOrderHold. The
            difference is O(ẏ Ts) in σ2, below the O(α Ts) chattering: on the Panda test
            (noiseless, δ_y = 2 sin(2πt)) RMS(δ̂_y − δ_y) was 0.068 vs 0.073.
    """

    alpha: list[float] = dataclasses.field(default_factory=lambda: [100.0])
    alpha_r: list[float] = dataclasses.field(default_factory=lambda: [20.0])
    F: list[float] = dataclasses.field(default_factory=list)
    beta: list[float] = dataclasses.field(default_factory=lambda: [1.0])
    period: float = 1e-3
    threshold_low: list[float] = dataclasses.field(default_factory=lambda: [-0.5])
    threshold_high: list[float] = dataclasses.field(default_factory=lambda: [0.5])
    sigma2_mode: str = "velocity_fd"
    y_timing: str = "applied_after"

    def _joints(self, where, name, n, value=None):
        value = getattr(self, name) if value is None else value
        a = np.atleast_1d(np.asarray(value, dtype=float))
        if a.ndim != 1 or a.size not in (1, n) or not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}.{name}={np.asarray(value).tolist()!r} must be 1 or n = {n} finite numbers")
        return np.full(n, a[0]) if a.size == 1 else a

    def resolve(self, n: int, where: str = "SosmUioBankConfig") -> dict:
        """Validates; returns per-joint arrays alpha, alpha_r, F, beta, low, high (size n) and
        ``groups``, the 0-based joint indices of each distinct β (in order of appearance)."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"{where}: n={n!r} must be a positive integer")
        if self.sigma2_mode not in SIGMA2_MODES:
            raise ConfigError(f"{where}.sigma2_mode={self.sigma2_mode!r}; allowed: {SIGMA2_MODES}")
        if self.y_timing not in Y_TIMINGS:
            raise ConfigError(f"{where}.y_timing={self.y_timing!r}; allowed: {Y_TIMINGS}")
        check_positive(where, "period", self.period)
        alpha = self._joints(where, "alpha", n)
        if len(self.F):
            F = self._joints(where, "F", n)
            if np.any(F < 0.0) or np.any(F >= alpha):
                raise ConfigError(f"{where}.F={list(self.F)!r} must satisfy 0 <= F < alpha={list(self.alpha)!r} "
                                  "(alpha_r = alpha - F > 0, (8.26))")
            alpha_r = alpha - F
        else:
            alpha_r = self._joints(where, "alpha_r", n)
        beta = self._joints(where, "beta", n)
        if np.any(beta <= 0.0):
            raise ConfigError(f"{where}.beta={list(self.beta)!r} must be > 0 on every joint")
        out = dict(alpha=alpha, alpha_r=alpha_r, F=alpha - alpha_r, beta=beta,
                   low=self._joints(where, "threshold_low", n), high=self._joints(where, "threshold_high", n))
        # the remaining checks (alpha > 0, 0 < alpha_r <= alpha, low < high) are SosmUioConfig's
        out["groups"] = [np.flatnonzero(beta == b) for b in dict.fromkeys(beta.tolist())]
        for joints in out["groups"]:
            self.uio_config(joints, out).resolve(joints.size, where)
        return out

    def validate(self, n: int = 7, where: str = "SosmUioBankConfig") -> None:
        self.resolve(n, where)

    def uio_config(self, joints, resolved: dict) -> SosmUioConfig:
        """The ``SosmUioConfig`` of the joints ``joints`` (0-based; all with the same β)."""
        j = np.asarray(joints, dtype=int)
        beta = resolved["beta"][j]
        if np.any(beta != beta[0]):
            raise ConfigError(f"SosmUioBankConfig.uio_config: joints {j.tolist()} have different beta {beta.tolist()}")
        pick = lambda key: [float(x) for x in resolved[key][j]]
        return SosmUioConfig(alpha=pick("alpha"), alpha_r=pick("alpha_r"), beta=float(beta[0]),
                             period=float(self.period),
                             threshold_low=pick("low"), threshold_high=pick("high"), sigma2_mode=self.sigma2_mode,
                             y_timing=self.y_timing)


def raise_alpha_for_slew(config, fault_profile: FaultProfile, margin: float = 1.0, *, num_joints: int | None = None):
    """The "α raised" reading of the untrackable faults (spec P8-1): a copy of ``config`` with

        α_i' = max(α_i, α_r,i + margin · r_i),     r_i = ``fault_profile.rate_bound()[i]`` ≥ sup|δ̇_y,i|,

    α_r,i unchanged, so F_i' = α_i' − α_r,i ≥ margin · r_i: the bound of Ass. 8.6 holds for
    f_i ≈ δ̇_y,i (8.24) and the injection can slew at |v̇_i| = α_i' > r_i. Joints whose
    F_i ≥ margin · r_i (healthy joints, slow faults) keep their α. With the defaults
    (α = 100, α_r = 20, F = 80) and the π variant, FE3 joint 3 (7 sin(10πt), r = 220) gets
    α = 240, joint 6 (8 sin(4πt), r = 100.5) gets 120.5, and FE5 joint 7 (5 sin(12πt),
    r = 188.5) gets 208.5; FE3 joints 1, 4 (r = 75.4, 18.8) keep 100. The other reading of
    P8-1 is the fault variant ``chapter8_fault_scenario(..., variant="no_pi")`` with the
    default α; report both (acceptance A8-1).

    Args:
        config: a :class:`SosmUioBankConfig` (returned with explicit per-joint ``alpha`` and
            ``alpha_r`` lists, ``F`` emptied) or a ``SosmUioConfig`` (per-channel lists).
        fault_profile: the acceleration fault δ_y(t) (``FaultScenario.acceleration``).
        margin: ≥ 1; F_i' ≥ margin · r_i. Default 1: in the scalar Sec. 8.4 joint model with
            0.2° noise at Ts = 1 ms, RMS(δ̂_y − δ_y) over [0.5, 2] s was 0.24 (r = 220, α = 240)
            and 0.225 (r = 188.5, α = 208.5); margin 1.1 gave 0.24 and 0.24 (no gain), the
            default α = 100 gave 5.1 and 3.5.
        num_joints: n; default the profile's number of channels.

    Returns:
        A new config of the same type (the input is not modified).
    """
    where = "raise_alpha_for_slew"
    if not isinstance(fault_profile, FaultProfile):
        raise ConfigError(f"{where}: fault_profile={fault_profile!r} must be a FaultProfile")
    fault_profile.validate(f"{where}.fault_profile")
    margin = check_positive(where, "margin", margin)
    if margin < 1.0:
        raise ConfigError(f"{where}: margin={margin!r} must be >= 1 (F_i >= margin * max|d delta_y_i/dt|)")
    n = fault_profile.size if num_joints is None else int(num_joints)
    if n < 1:
        raise ConfigError(f"{where}: the profile has no channels; give num_joints")
    if fault_profile.size not in (0, n):
        raise ConfigError(f"{where}: fault_profile has {fault_profile.size} channels, num_joints={n}")
    rate = fault_profile.rate_bound() if fault_profile.size else np.zeros(n)
    if isinstance(config, SosmUioBankConfig):
        p = config.resolve(n, f"{where}.config")
        alpha = np.maximum(p["alpha"], p["alpha_r"] + margin * rate)
        return dataclasses.replace(config, alpha=[float(a) for a in alpha],
                                   alpha_r=[float(a) for a in p["alpha_r"]], F=[])
    if isinstance(config, SosmUioConfig):
        p = config.resolve(n, f"{where}.config")
        alpha = np.maximum(p["alpha"], p["alpha_r"] + margin * rate)
        return dataclasses.replace(config, alpha=[float(a) for a in alpha], alpha_r=[float(a) for a in p["alpha_r"]])
    raise ConfigError(f"{where}: config={config!r} must be a SosmUioBankConfig or a SosmUioConfig")


class SosmUioBank(Diagram):
    """One second-order sliding-mode UIO per joint on a robot model, with δ̂_τ (8.30).

    .. pydrake_system::

        name: SosmUioBank
        input_ports:
        - q_c
        - v_c
        - y
        - qddot (only with sigma2_mode="oracle")
        output_ports:
        - delta_y_hat
        - flags
        - delta_tau_hat
        - sigma
        - q_hat
        - v_hat

    Inputs (size n): the corrected joint positions q_c and velocities q̇_c and the
    acceleration command y of the inverse-dynamics law (8.20) (``InverseDynamicsPd``'s ``y``,
    or ``AccelerationFromTorque``'s), so that q̈_c = y + δ_y (8.21). Outputs: δ̂_y = v (8.28),
    the flags f_a (8.29), δ̂_τ = M(q_c) δ̂_y (8.30) (n each), ``sigma`` = [σ1; σ2] (2n, (8.23)),
    the observer states q̂_c, q̂̇_c. All outputs but ``delta_tau_hat`` are discrete state
    (no direct feedthrough, samples t_k = k Ts); ``delta_tau_hat`` has direct feedthrough from
    ``q_c`` (M is evaluated at the current q_c).

    Args:
        plant_model: a finalized MultibodyPlant holding only the robot (the observer's model,
            Ass. 8.1), e.g. ``dnnism_drake.loops.make_control_plant(PandaConfig())``.
        config: a :class:`SosmUioBankConfig`, or a ``SosmUioConfig`` (one β for all).
        name: the diagram's name.

    Notes:
        [UNSURE] items (spec §2.9, §3.2, P8-1..P8-4), all config fields: α_r = 20 (F_i not
        given), Ts = 1 ms, σ2 by velocity differences, the y timing (default
        ``"applied_after"`` for the sampled-sensor wiring of Fig. 8.2, see
        :class:`SosmUioBankConfig`). The "α raised" reading of P8-1 is
        :func:`raise_alpha_for_slew`. Joints with different β run in separate ``SosmUio``
        blocks (same law, same state layout per block).

        Start-up: a ``SensorFaultInjector`` samples x(0) in its initialization event and again
        at t = 0, so the bank's first two samples are equal while y_0 was applied; on the Panda
        test (q* − q_0 up to 0.3 rad, y_0 ≈ 9 rad/s²) this reaching transient peaks at
        |δ̂_y| = 0.6 at 7 ms and raises healthy flags for 2 samples before 10 ms.
    """

    def __init__(self, plant_model, config=None, *, name: str = "sosm_uio_bank"):
        super().__init__()
        where = "SosmUioBank"
        n = check_plant_model(where, plant_model)
        if config is None:
            config = SosmUioBankConfig()
        if isinstance(config, SosmUioConfig):
            p = config.resolve(n, f"{where}.config")
            config = SosmUioBankConfig(alpha=p["alpha"].tolist(), alpha_r=p["alpha_r"].tolist(), beta=[p["beta"]],
                                       period=p["period"], threshold_low=p["low"].tolist(),
                                       threshold_high=p["high"].tolist(), sigma2_mode=config.sigma2_mode,
                                       y_timing=config.y_timing)
        if not isinstance(config, SosmUioBankConfig):
            raise ConfigError(f"{where}: config={config!r} must be a SosmUioBankConfig or a SosmUioConfig")
        resolved = config.resolve(n, f"{where}.config")
        self.plant_model, self.config, self.n = plant_model, config, n
        self.parameters = resolved
        self.groups = groups = resolved["groups"]
        oracle = config.sigma2_mode == "oracle"
        inputs = ("q_c", "v_c", "y") + (("qddot",) if oracle else ())
        b = DiagramBuilder()
        uios = [b.AddNamedSystem(f"uio_{k}", SosmUio(config.uio_config(g, resolved), g.size))
                for k, g in enumerate(groups)]
        self.uios = uios
        if len(groups) == 1:
            for port in inputs:
                b.ExportInput(uios[0].GetInputPort(port), port)
            outs = {port: uios[0].GetOutputPort(port) for port in ("delta_y_hat", "flags", "sigma", "q_hat", "v_hat")}
        else:
            for port in inputs:
                b.ExportInput(self._select(b, uios[0], groups[0], port, n), port)
                for uio, g in zip(uios[1:], groups[1:]):
                    b.ConnectInput(port, self._select(b, uio, g, port, n))
            outs = {}
            for port, width in (("delta_y_hat", 1), ("flags", 1), ("sigma", 2), ("q_hat", 1), ("v_hat", 1)):
                mux = b.AddNamedSystem(f"{port}_mux", Multiplexer([width * g.size for g in groups]))
                for k, uio in enumerate(uios):
                    b.Connect(uio.GetOutputPort(port), mux.get_input_port(k))
                # sigma of a group is [σ1_g; σ2_g]: reorder the stacked blocks to [σ1; σ2]
                stack = []
                for k, g in enumerate(groups):
                    stack += [(k, blk) for blk in range(width)]
                P = np.zeros((width * n, width * n))
                col = 0
                for k, blk in stack:
                    for j in groups[k]:
                        P[blk * n + j, col] = 1.0
                        col += 1
                gain = b.AddNamedSystem(f"{port}_order", MatrixGain(P))
                b.Connect(mux.get_output_port(0), gain.get_input_port())
                outs[port] = gain.get_output_port()
        # δ̂_τ = M(q_c) δ̂_y (8.30): InverseDynamics at [q_c; 0] with the acceleration δ̂_y
        S = np.zeros((2 * n, n))
        S[:n] = np.eye(n)
        state = b.AddNamedSystem("q_c_zero_velocity", MatrixGain(S))
        b.ConnectInput("q_c", state.get_input_port())
        inv = b.AddNamedSystem("mass_times_delta_y", InverseDynamics(
            plant_model, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
        b.Connect(state.get_output_port(), inv.get_input_port_estimated_state())
        b.Connect(outs["delta_y_hat"], inv.get_input_port_desired_acceleration())
        tau_port = inv.get_output_port_generalized_force()
        if model_has_gravity(plant_model):
            grav = b.AddNamedSystem("gravity", InverseDynamics(
                plant_model, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
            neg = b.AddNamedSystem("minus_gravity", Gain(-1.0, n))
            add = b.AddNamedSystem("delta_tau", Adder(2, n))
            b.Connect(state.get_output_port(), grav.get_input_port_estimated_state())
            b.Connect(grav.get_output_port_generalized_force(), neg.get_input_port())
            b.Connect(tau_port, add.get_input_port(0))
            b.Connect(neg.get_output_port(), add.get_input_port(1))
            tau_port = add.get_output_port()
        for port in ("delta_y_hat", "flags"):
            b.ExportOutput(outs[port], port)
        b.ExportOutput(tau_port, "delta_tau_hat")
        for port in ("sigma", "q_hat", "v_hat"):
            b.ExportOutput(outs[port], port)
        b.BuildInto(self)
        self.set_name(name)

    @staticmethod
    def _select(b, uio, joints, port, n):
        """A MatrixGain picking ``joints`` of an n-vector into ``uio``'s input ``port``."""
        S = np.zeros((joints.size, n))
        S[np.arange(joints.size), joints] = 1.0
        gain = b.AddNamedSystem(f"{uio.get_name()}_{port}_select", MatrixGain(S))
        b.Connect(gain.get_output_port(), uio.GetInputPort(port))
        return gain.get_input_port()

    def uio_contexts(self, root_context):
        """The ``SosmUio`` blocks with their contexts (for reading their discrete state)."""
        return [(u, u.GetMyContextFromRoot(root_context)) for u in self.uios]
