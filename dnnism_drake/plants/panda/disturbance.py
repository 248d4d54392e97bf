"""Matched disturbance injection into the Panda plant (item 3 of issue 3).

The system class (5.1) puts the unknown term at acceleration level,
x2_dot = f2(x) + B(x) u + h. With B = M^{-1} this is the generalized force

    tau_d = M(q) h        ("acceleration": q_ddot = M^{-1}(tau - C q_dot) + h exactly),

fed to the plant's ``applied_generalized_force`` input. On a real robot an unknown term
would rather be a torque, ``tau_d = h`` ("torque"); both are offered, the default follows
(5.1) [UNSURE in the spec: the injection point].

Two implementations: the :class:`DisturbanceInjection` LeafSystem (general: any plant,
gravity on, payload changes through ``set_station_payload``), which the station adds for
``PandaConfig(disturbance=...)``, and :func:`add_disturbance_injection`, the same τ_d built
from Drake's C++ blocks for the long Ch. 5 runs (gravity off, fixed payload).
"""

from __future__ import annotations

import numpy as np

from dnnism_drake.errors import ConfigError, check_finite
from dnnism_drake.plants.panda.dynamics import PandaDynamicsSystem

DISTURBANCE_MODES = ("acceleration", "torque")


class DisturbanceInjection(PandaDynamicsSystem):
    """tau_d = M(q) h (acceleration level, (5.1)) or tau_d = h (torque level).

    .. pydrake_system::

        name: DisturbanceInjection
        input_ports:
        - x
        - h
        output_ports:
        - tau

    Args:
        plant: the finalized plant holding the Panda.
        model_instance: the Panda's model instance.
        mode: ``"acceleration"`` or ``"torque"``.

    The output ``tau`` has the size of the whole plant's v (the Panda's entries filled, the
    rest 0), so it connects directly to ``plant.get_applied_generalized_force_input_port()``.
    It depends on ``x`` and ``h`` only (acceleration) or on ``h`` only (torque); ``x`` needs no
    connection in torque mode. M is evaluated in the system's own scratch plant context, with
    the payload copy of its parameter (see ``set_station_payload``).
    """

    def __init__(self, plant, model_instance=None, *, mode: str = "acceleration"):
        if mode not in DISTURBANCE_MODES:
            raise ConfigError(f"DisturbanceInjection: mode={mode!r}; allowed {DISTURBANCE_MODES}")
        super().__init__(plant, model_instance)
        self.mode = mode
        self._h_port = self.DeclareVectorInputPort("h", self.nq)
        self._nv_full = plant.num_velocities()
        if mode == "acceleration":
            pre = self._prerequisites(self._x_port.ticket(), self._h_port.ticket())
        else:
            pre = {self._h_port.ticket()}
        self.DeclareVectorOutputPort("tau", self._nv_full, self._calc, prerequisites_of_calc=pre)

    def _calc(self, context, output):
        h = self._h_port.Eval(context)
        check_finite(self.get_name() or "DisturbanceInjection", context.get_time(), h=h)
        if self.mode == "acceleration":
            self._update_scratch(context)
            tau_p = self._mass_matrix() @ h
        else:
            tau_p = h
        tau = np.zeros(self._nv_full)
        tau[self._v_idx] = tau_p
        output.SetFromVector(tau)


def add_disturbance_injection(builder, panda, h_port, mode: str = "acceleration", name: str = "h_injection"):
    """Feeds h into ``panda.plant``'s applied generalized force, all in C++ blocks.

    ``"acceleration"`` (the form of (5.1)): τ_d = M(q) h, computed by Drake's
    ``InverseDynamics`` (kInverseDynamics) evaluated at the state [q; 0] with the desired
    acceleration h: at v = 0 the bias term vanishes and, with gravity off for the Panda, the
    output is exactly M(q) h (reflected inertia and payload included; tested against
    :func:`~dnnism_drake.plants.panda.dynamics.mass_matrix`). ``"torque"``: τ_d = h.

    It does what the station's Python :class:`DisturbanceInjection` does for
    ``PandaConfig(disturbance=...)``, at a fraction of the per-step cost (the 150,000-step
    §5.5.2 run evaluates it at every plant step); use it with ``PandaConfig(disturbance="none")``.
    Its limits, which the Python block does not have: gravity off, a plant holding only the
    Panda, and a payload fixed at the plant's default parameters (``PandaConfig.payload_mass``;
    ``InverseDynamics`` keeps its own plant context, so :func:`set_station_payload` cannot
    reach it). Returns the block that consumes h.
    """
    from pydrake.systems.controllers import InverseDynamics
    from pydrake.systems.primitives import MatrixGain, PassThrough

    plant = panda.plant
    if plant.num_velocities() != panda.nq or plant.num_positions() != panda.nq:
        raise ConfigError(f"add_disturbance_injection: the plant must hold only the Panda "
                          f"(nq = {panda.nq}); it has {plant.num_positions()} positions")
    if panda.disturbance_input is not None:
        raise ConfigError("add_disturbance_injection: the station already injects a disturbance "
                          f"(PandaConfig.disturbance={panda.config.disturbance!r}); use 'none'")
    if mode not in DISTURBANCE_MODES:
        raise ConfigError(f"add_disturbance_injection: mode={mode!r}; allowed: {DISTURBANCE_MODES}")
    if mode == "torque":
        sink = builder.AddNamedSystem(name, PassThrough(panda.nq))
        builder.Connect(h_port, sink.get_input_port())
        builder.Connect(sink.get_output_port(), plant.get_applied_generalized_force_input_port())
        return sink
    if panda.config.gravity:
        raise ConfigError("add_disturbance_injection: 'acceleration' needs gravity off for the Panda "
                          "(InverseDynamics would add -τ_g)")
    n = panda.nq
    select_q = np.zeros((2 * n, 2 * n))
    select_q[:n, :n] = np.eye(n)
    zero_v = builder.AddNamedSystem(f"{name}_q_only", MatrixGain(select_q))
    inv = builder.AddNamedSystem(name, InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    builder.Connect(panda.state_output, zero_v.get_input_port())
    builder.Connect(zero_v.get_output_port(), inv.get_input_port_estimated_state())
    builder.Connect(h_port, inv.get_input_port_desired_acceleration())
    builder.Connect(inv.get_output_port_generalized_force(), plant.get_applied_generalized_force_input_port())
    return inv


def add_acceleration_fault(builder, panda, profile, *, name: str = "acceleration_fault"):
    """Injects the acceleration fault δ_y(t) as the torque δ_τ = M(q) δ_y(t) with the TRUE q
    (8.13), P8-11: an ``ActuatorFaultInjector`` whose ``fault`` output (δ_y(t), time only)
    feeds :func:`~dnnism_drake.plants.panda.disturbance.add_disturbance_injection` in
    ``"acceleration"`` mode (C++ ``InverseDynamics`` at [q; 0]). Returns (injector, the
    block whose output is δ_τ).

    Args:
        builder: the DiagramBuilder holding ``panda`` (the Panda of :func:`~dnnism_drake.plants.panda.add_panda`).
        panda: the Panda handle (its plant, ``nq``).
        profile: a :class:`~dnnism_drake.faults.FaultProfile` δ_y(t) with one channel per joint.
        name: the injector's name (the torque block is ``<name>_torque``).
    """
    from dnnism_drake.faults import ActuatorFaultInjector

    inj = builder.AddNamedSystem(name, ActuatorFaultInjector(profile, size=panda.nq, name=name))
    tau = add_disturbance_injection(builder, panda, inj.GetOutputPort("fault"), name=f"{name}_torque")
    return inj, tau
