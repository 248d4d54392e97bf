"""The inverse-dynamics residual of Sec. 8.2 as Drake blocks.

* :class:`PdAcceleration`: y = a_des + K_d(v_des − q̇_c) + K_p(q_des − q_c) (LeafSystem).
* :class:`InverseDynamicsPd`: the controller of Fig. 8.2, a Diagram of :class:`PdAcceleration`
  and Drake's C++ ``InverseDynamics`` (kInverseDynamics): τ = M(q_c) y + n(q_c, q̇_c) (8.20).
  It outputs ``y`` and ``tau``; plug a :class:`~dnnism_drake.observers.bank.SosmUioBank` on
  (q_c, q̇_c, y) after it.
* :class:`AccelerationFromTorque`: y = M(q_c)⁻¹(τ − n(q_c, q̇_c)), the acceleration-level signal
  recovered from any commanded torque with the model (the inverse of (8.9)), for a bank behind
  a controller that does not expose y.

The mathematics and the derivation of what the bank sees (q̈_c − y = δ_y when q_c = q and the
model is exact, (8.12)-(8.13)) are in :mod:`dnnism_drake.observers.residual_math`.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import ModelInstanceIndex, MultibodyForces
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Adder, Gain, Multiplexer

from dnnism_drake.errors import ConfigError, check_finite
from dnnism_drake.observers.residual_math import (
    InverseDynamicsPdConfig,
    acceleration_from_torque,
    pd_acceleration,
)


def check_plant_model(where: str, plant) -> int:
    """The model must be finalized and hold only the robot (nq = nv = number of joints)."""
    if not hasattr(plant, "is_finalized") or not plant.is_finalized():
        raise ConfigError(f"{where}: plant_model={plant!r} must be a finalized MultibodyPlant "
                          "(e.g. dnnism_drake.loops.make_control_plant(PandaConfig()))")
    n = plant.num_velocities()
    if plant.num_positions() != n or n < 1:
        raise ConfigError(f"{where}: the model has nq={plant.num_positions()}, nv={n}; need nq = nv >= 1 "
                          "(a plant holding only the robot)")
    return n


def model_has_gravity(plant) -> bool:
    """Whether gravity acts on a moving model instance of ``plant`` (nonzero field, enabled for
    an instance with velocities; ``PandaConfig(gravity=False)`` disables it for the Panda)."""
    if not np.any(plant.gravity_field().gravity_vector()):
        return False
    instances = (ModelInstanceIndex(i) for i in range(plant.num_model_instances()))
    return any(plant.num_velocities(mi) > 0 and plant.is_gravity_enabled(mi) for mi in instances)


class PdAcceleration(LeafSystem):
    """The PD auxiliary input y = a_des + K_d(v_des − v) + K_p(q_des − q) (spec §5.2 (4)).

    .. pydrake_system::

        name: PdAcceleration
        input_ports:
        - q
        - v
        - q_des (optional)
        - v_des (optional)
        - a_des (optional)
        output_ports:
        - y

    All ports have size n. An optional input that is not connected takes its default:
    ``q_des`` = ``config.q_des`` (the constant set point q*), ``v_des`` = ``a_des`` = 0 (the
    regulation of Sec. 8.4). ``y`` has direct feedthrough from every input.

    Args:
        config: the :class:`InverseDynamicsPdConfig` (only K_p, K_d, q_des are used here).
        num_joints: n >= 1.
        name: the system's name.
    """

    def __init__(self, config: InverseDynamicsPdConfig | None = None, num_joints: int = 7, *,
                 name: str = "pd_acceleration"):
        super().__init__()
        config = InverseDynamicsPdConfig() if config is None else config
        if not isinstance(config, InverseDynamicsPdConfig):
            raise ConfigError(f"PdAcceleration: config={config!r} must be an InverseDynamicsPdConfig")
        if not isinstance(num_joints, (int, np.integer)) or num_joints < 1:
            raise ConfigError(f"PdAcceleration: num_joints={num_joints!r} must be a positive integer")
        n = int(num_joints)
        p = config.resolve(n, "PdAcceleration.config")
        self.config, self.n = config, n
        self._kp, self._kd, self._q_des = p["kp"], p["kd"], p["q_des"]
        self._zero = np.zeros(n)
        self.set_name(name)
        self._q = self.DeclareVectorInputPort("q", n)
        self._v = self.DeclareVectorInputPort("v", n)
        self._qd = self.DeclareVectorInputPort("q_des", n)
        self._vd = self.DeclareVectorInputPort("v_des", n)
        self._ad = self.DeclareVectorInputPort("a_des", n)
        self.DeclareVectorOutputPort("y", n, self._calc_y)

    def _opt(self, port, context, default):
        return port.Eval(context) if port.HasValue(context) else default

    def _calc_y(self, context, output):
        q, v = self._q.Eval(context), self._v.Eval(context)
        y = pd_acceleration(q, v, self._opt(self._qd, context, self._q_des), self._opt(self._vd, context, self._zero),
                            self._opt(self._ad, context, self._zero), self._kp, self._kd)
        if not np.all(np.isfinite(y)):
            check_finite(self.get_name(), context.get_time(), y=y, q=q, v=v)
        output.SetFromVector(y)


class InverseDynamicsPd(Diagram):
    """Inverse-dynamics PD control with its own plant model (8.9), (8.20), Sec. 8.4.

    .. pydrake_system::

        name: InverseDynamicsPd
        input_ports:
        - q
        - v
        - q_des (optional)
        - v_des (optional)
        - a_des (optional)
        output_ports:
        - y
        - tau

    ``q``, ``v`` are the corrected measurements q_c, q̇_c (Fig. 8.2; the measured velocity is
    used directly, spec §2.7). The outputs are

        y   = a_des + K_d(v_des − q̇_c) + K_p(q_des − q_c)          (PdAcceleration)
        tau = M(q_c) y + n(q_c, q̇_c)                                (8.20) without δ_τ

    where τ is computed by Drake's C++ ``InverseDynamics`` in ``kInverseDynamics`` mode on the
    MODEL plant (Ass. 8.1: the controller's own model, which may differ from the simulated
    plant), with the state [q_c; q̇_c] and the desired acceleration y: n = C(q, q̇) q̇ − τ_g(q)
    (plus the model's applied force elements). With ``include_gravity=False`` (default) and a
    model with gravity, the model's gravity term is removed by subtracting a second
    ``InverseDynamics`` in ``kGravityCompensation`` mode (−τ_g(q)); with gravity off in the
    model (the Panda of App. C.3, ``PandaConfig(gravity=False)``) that block is not added.
    Both outputs have direct feedthrough from every input (inputs normally come from a sampled
    sensor, so they are piecewise constant).

    Args:
        plant_model: a finalized MultibodyPlant holding only the robot, e.g.
            ``dnnism_drake.loops.make_control_plant(PandaConfig())``. Kept alive by this block.
        config: the :class:`InverseDynamicsPdConfig` (K_p, K_d, q*, include_gravity).
        name: the diagram's name.

    Notes:
        [UNSURE] spec §3.2: K_p = 31 (OCR, could be 3); q* not given (``config.q_des``, empty =
        zeros; a connected ``q_des`` port overrides it); the velocity channel is the measured
        q̇ (spec §2.7, P8-10). Friction is not modelled (App. C.3 removes it); n contains
        whatever force elements the model plant has.
    """

    def __init__(self, plant_model, config: InverseDynamicsPdConfig | None = None, *,
                 name: str = "inverse_dynamics_pd"):
        super().__init__()
        where = "InverseDynamicsPd"
        config = InverseDynamicsPdConfig() if config is None else config
        if not isinstance(config, InverseDynamicsPdConfig):
            raise ConfigError(f"{where}: config={config!r} must be an InverseDynamicsPdConfig")
        n = check_plant_model(where, plant_model)
        self.plant_model, self.config, self.n = plant_model, config, n
        b = DiagramBuilder()
        pd = b.AddNamedSystem("pd", PdAcceleration(config, n))
        mux = b.AddNamedSystem("state", Multiplexer([n, n]))
        inv = b.AddNamedSystem("inverse_dynamics", InverseDynamics(
            plant_model, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
        for port in ("q", "v", "q_des", "v_des", "a_des"):
            b.ExportInput(pd.GetInputPort(port), port)
        b.ConnectInput("q", mux.get_input_port(0))
        b.ConnectInput("v", mux.get_input_port(1))
        b.Connect(mux.get_output_port(0), inv.get_input_port_estimated_state())
        b.Connect(pd.get_output_port(0), inv.get_input_port_desired_acceleration())
        b.ExportOutput(pd.get_output_port(0), "y")
        self.gravity_removed = (not config.include_gravity) and model_has_gravity(plant_model)
        if self.gravity_removed:
            grav = b.AddNamedSystem("gravity", InverseDynamics(
                plant_model, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
            neg = b.AddNamedSystem("minus_gravity", Gain(-1.0, n))
            add = b.AddNamedSystem("tau", Adder(2, n))
            b.Connect(mux.get_output_port(0), grav.get_input_port_estimated_state())
            b.Connect(grav.get_output_port_generalized_force(), neg.get_input_port())
            b.Connect(inv.get_output_port_generalized_force(), add.get_input_port(0))
            b.Connect(neg.get_output_port(), add.get_input_port(1))
            b.ExportOutput(add.get_output_port(), "tau")
        else:
            b.ExportOutput(inv.get_output_port_generalized_force(), "tau")
        b.BuildInto(self)
        self.set_name(name)


class AccelerationFromTorque(LeafSystem):
    """y = M(q_c)⁻¹ (τ − n(q_c, q̇_c)): the acceleration command behind a commanded torque.

    .. pydrake_system::

        name: AccelerationFromTorque
        input_ports:
        - q_c
        - v_c
        - tau
        output_ports:
        - y

    The inverse of (8.9)/(8.20) with the model: for τ = M(q_c) y + n(q_c, q̇_c) from an
    :class:`InverseDynamicsPd` on the same model it returns that y (to round-off); for any
    other torque controller it gives the y that the SOSM bank needs, so that q̈_c − y = δ_y
    (8.12)-(8.13) when q_c = q and the model is exact. n(q, q̇) = C(q, q̇) q̇ − τ_app(q, q̇),
    computed as the model's inverse dynamics at zero acceleration (Drake's
    ``CalcInverseDynamics`` with the force elements' contribution, exactly as the
    ``InverseDynamics`` block), with the gravity part removed unless ``include_gravity``.
    M(q_c) from ``CalcMassMatrix``; the solve uses a Cholesky factorisation. The model is
    evaluated in a preallocated scratch context overwritten at every evaluation. ``y`` has
    direct feedthrough from every input.

    Args:
        plant_model: a finalized MultibodyPlant holding only the robot.
        include_gravity: whether n contains the model's g(q) (match the controller's setting,
            :attr:`InverseDynamicsPdConfig.include_gravity`; default False).
        name: the system's name.
    """

    def __init__(self, plant_model, *, include_gravity: bool = False, name: str = "acceleration_from_torque"):
        super().__init__()
        where = "AccelerationFromTorque"
        n = check_plant_model(where, plant_model)
        if not isinstance(include_gravity, bool):
            raise ConfigError(f"{where}: include_gravity={include_gravity!r} must be a bool")
        self.plant_model, self.n, self.include_gravity = plant_model, n, include_gravity
        self._scratch = plant_model.CreateDefaultContext()
        self._forces = MultibodyForces(plant_model)
        self._zero = np.zeros(n)
        self._remove_gravity = (not include_gravity) and model_has_gravity(plant_model)
        self.set_name(name)
        self._q = self.DeclareVectorInputPort("q_c", n)
        self._v = self.DeclareVectorInputPort("v_c", n)
        self._tau = self.DeclareVectorInputPort("tau", n)
        self.DeclareVectorOutputPort("y", n, self._calc_y)

    def bias(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """(M(q), n(q, v)) of the model (the numbers this block uses)."""
        p, ctx = self.plant_model, self._scratch
        p.SetPositions(ctx, q)
        p.SetVelocities(ctx, v)
        p.CalcForceElementsContribution(ctx, self._forces)
        nvec = p.CalcInverseDynamics(ctx, self._zero, self._forces)
        if self._remove_gravity:
            nvec = nvec + p.CalcGravityGeneralizedForces(ctx)
        return p.CalcMassMatrix(ctx), nvec

    def _calc_y(self, context, output):
        q, v, tau = self._q.Eval(context), self._v.Eval(context), self._tau.Eval(context)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and np.all(np.isfinite(tau))):
            check_finite(self.get_name(), context.get_time(), q_c=q, v_c=v, tau=tau)
        M, nvec = self.bias(q, v)
        output.SetFromVector(acceleration_from_torque(M, nvec, tau))
