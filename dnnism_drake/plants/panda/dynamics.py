"""Ground-truth Panda dynamics from Drake, for logging and oracle tests.

The state-space form (5.72) of (C.1), gravity and friction compensated by the robot:

    x = [q; q_dot],  x1_dot = q_dot,  x2_dot = f2(x) + B(x) u (+ h),
    f2 = -M(q)^{-1} C(q, q_dot) q_dot,  B = M(q)^{-1}  (SPD, Ass. 5.2),  u = tau.

Drake gives M = ``CalcMassMatrix`` (with the reflected rotor inertia when the model has it)
and C q_dot = ``CalcBiasTerm`` (which excludes gravity). **Controllers must not use these**:
they are the truth the DNN estimates are compared with.

All functions take an optional ``model_instance``: the Panda's rows/columns are selected
from the full plant, which is exact when the Panda is the only tree its bodies belong to
(M block-diagonal between trees; true for a welded arm next to other models).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.errors import ConfigError, check_finite

PAYLOAD_BODY = "panda_payload"


# ----------------------------------------------------------------------------- selection
def velocity_indices(plant, model_instance=None) -> np.ndarray:
    """Indices of the model instance's generalized velocities in the plant's v."""
    nv = plant.num_velocities()
    if model_instance is None:
        return np.arange(nv)
    return np.rint(plant.GetVelocitiesFromArray(model_instance, np.arange(nv, dtype=float))).astype(int)


def position_indices(plant, model_instance=None) -> np.ndarray:
    """Indices of the model instance's generalized positions in the plant's q."""
    nq = plant.num_positions()
    if model_instance is None:
        return np.arange(nq)
    return np.rint(plant.GetPositionsFromArray(model_instance, np.arange(nq, dtype=float))).astype(int)


def _sel(plant, model_instance):
    return velocity_indices(plant, model_instance)


def mass_matrix(plant, context, model_instance=None) -> np.ndarray:
    """M(q) of the model instance (nq x nq), including the reflected rotor inertia if modelled."""
    idx = _sel(plant, model_instance)
    return plant.CalcMassMatrix(context)[np.ix_(idx, idx)]


def bias_term(plant, context, model_instance=None) -> np.ndarray:
    """C(q, q_dot) q_dot of the model instance (Drake's ``CalcBiasTerm``; no gravity)."""
    return plant.CalcBiasTerm(context)[_sel(plant, model_instance)]


def gravity_forces(plant, context, model_instance=None) -> np.ndarray:
    """tau_g(q) on the right-hand side (M q_ddot + C q_dot = tau_g + tau); 0 when disabled."""
    return plant.CalcGravityGeneralizedForces(context)[_sel(plant, model_instance)]


def drift_f2(plant, context, model_instance=None, *, include_gravity: bool = False) -> np.ndarray:
    """f2 = -M^{-1} C q_dot of (5.72) (plus M^{-1} tau_g if ``include_gravity``)."""
    rhs = -bias_term(plant, context, model_instance)
    if include_gravity:
        rhs = rhs + gravity_forces(plant, context, model_instance)
    return np.linalg.solve(mass_matrix(plant, context, model_instance), rhs)


def input_matrix_B(plant, context, model_instance=None) -> np.ndarray:
    """B = M(q)^{-1} of (5.72)."""
    return np.linalg.inv(mass_matrix(plant, context, model_instance))


def coriolis_matrix(plant, context, model_instance=None, *, eps: float = 1e-3) -> np.ndarray:
    """Christoffel C(q, q_dot) with C q_dot = CalcBiasTerm, as C = 1/2 d(C q_dot)/d q_dot.

    The bias term is quadratic in q_dot, so the central difference used here is exact up to
    round-off for any ``eps``. Restores the context's velocities afterwards.
    """
    idx = _sel(plant, model_instance)
    v0 = plant.GetVelocities(context).copy()
    C = np.zeros((idx.size, idx.size))
    try:
        for k, j in enumerate(idx):
            vp, vm = v0.copy(), v0.copy()
            vp[j] += eps
            vm[j] -= eps
            plant.SetVelocities(context, vp)
            cp = plant.CalcBiasTerm(context)[idx]
            plant.SetVelocities(context, vm)
            cm = plant.CalcBiasTerm(context)[idx]
            C[:, k] = 0.25 * (cp - cm) / eps
    finally:
        plant.SetVelocities(context, v0)
    return C


# ----------------------------------------------------------------------------- payload
def payload_spatial_inertia(mass: float, com) -> SpatialInertia:
    """A point mass ``mass`` at ``com`` (flange frame), as a spatial inertia about the flange."""
    com = np.asarray(com, dtype=float).reshape(3)
    return SpatialInertia(float(mass), com, UnitInertia.PointMass(com))


def get_payload_body(plant, model_instance=None):
    """The ``panda_payload`` body of the model instance, or None if the model has none."""
    if model_instance is None:
        return plant.GetBodyByName(PAYLOAD_BODY) if plant.HasBodyNamed(PAYLOAD_BODY) else None
    if plant.HasBodyNamed(PAYLOAD_BODY, model_instance):
        return plant.GetBodyByName(PAYLOAD_BODY, model_instance)
    return None


def set_payload(plant, plant_context, mass: float, com=None, *, model_instance=None) -> None:
    """Sets the payload welded to the flange (a point mass) in ``plant_context``.

    The payload is a Drake parameter of the plant Context, so it may be changed between
    ``Simulator.AdvanceTo`` calls (a pick-up or drop during a run).

    Args:
        plant: the finalized plant holding the generated Panda model.
        plant_context: the plant's (mutable) context, e.g.
            ``plant.GetMyMutableContextFromRoot(root_context)``.
        mass: payload mass [kg], >= 0.
        com: payload CoM in the flange frame ``panda_link8`` [m]; None keeps the current one.
        model_instance: the Panda's model instance (needed if the plant holds several).

    Notes:
        The station's own dynamics blocks (disturbance injection, gravity compensation) and
        an :class:`OracleDynamics` keep their own copy of the payload:
        :func:`~dnnism_drake.plants.panda.station.set_station_payload` updates all of them.
    """
    body = get_payload_body(plant, model_instance)
    if body is None:
        raise ConfigError(f"set_payload: the plant has no {PAYLOAD_BODY!r} body")
    m = float(mass)
    if not (np.isfinite(m) and m >= 0.0):
        raise ConfigError(f"set_payload: mass={mass!r} must be finite and >= 0 kg")
    if com is None:
        com = body.CalcSpatialInertiaInBodyFrame(plant_context).get_com()
    body.SetSpatialInertiaInBodyFrame(plant_context, payload_spatial_inertia(m, com))


# ----------------------------------------------------------------------------- systems
class PandaDynamicsSystem(LeafSystem):
    """Base of the blocks that evaluate the Panda's dynamics in a private scratch context.

    It declares the input ``x`` = [q; q_dot] (2 nq) and, when the model has a payload body, a
    numeric parameter ``[mass, com_x, com_y, com_z]`` copied into the scratch plant context
    before each evaluation (change it with :meth:`set_payload`). The scratch context is a
    preallocated buffer overwritten from the system's Context at every evaluation; no
    simulation state lives in Python.
    """

    def __init__(self, plant, model_instance=None):
        super().__init__()
        if not plant.is_finalized():
            raise ConfigError(f"{type(self).__name__}: the plant must be finalized first")
        self._plant = plant
        self._mi = model_instance
        self._q_idx = position_indices(plant, model_instance)
        self._v_idx = velocity_indices(plant, model_instance)
        if self._q_idx.size != self._v_idx.size:
            raise ConfigError(f"{type(self).__name__}: nq={self._q_idx.size} != nv={self._v_idx.size}")
        self.nq = int(self._v_idx.size)
        self._scratch = plant.CreateDefaultContext()
        # The Panda alone in the plant (the usual case): no index gymnastics per call.
        self._whole_plant = (self._v_idx.size == plant.num_velocities()
                             and np.array_equal(self._v_idx, np.arange(self._v_idx.size)))
        self._ix = np.ix_(self._v_idx, self._v_idx)
        self._x_port = self.DeclareVectorInputPort("x", 2 * self.nq)
        self._payload = get_payload_body(plant, model_instance)
        self._payload_index = None
        if self._payload is not None:
            si = self._payload.default_spatial_inertia()
            self._payload_in_scratch = np.r_[si.get_mass(), si.get_com()]   # what _scratch holds
            self._payload_index = self.DeclareNumericParameter(BasicVector(self._payload_in_scratch.copy()))

    def set_payload(self, context, mass: float, com=None) -> None:
        """Sets the payload copy in this system's ``context`` (mass [kg], CoM in the flange frame)."""
        if self._payload_index is None:
            raise ConfigError(f"{type(self).__name__}.set_payload: the model has no payload body")
        p = context.get_mutable_numeric_parameter(self._payload_index)
        old = p.CopyToVector()
        p.SetFromVector(np.r_[float(mass), old[1:] if com is None else np.asarray(com, float).reshape(3)])

    def _prerequisites(self, *tickets):
        return {*tickets, self.all_parameters_ticket()}

    def _update_scratch(self, context) -> np.ndarray:
        """Copies x (and the payload) into the scratch plant context; returns x."""
        x = self._x_port.Eval(context)
        if not np.isfinite(x).all():
            check_finite(self.get_name() or type(self).__name__, context.get_time(), x=x)
        if self._whole_plant:
            self._plant.SetPositionsAndVelocities(self._scratch, x)
        else:
            self._plant.SetPositionsAndVelocities(self._scratch, self._mi, x)
        if self._payload_index is not None:
            payload = context.get_numeric_parameter(self._payload_index).value()
            if not np.array_equal(payload, self._payload_in_scratch):
                # Only when it changed: building a SpatialInertia costs ~20 us in Python.
                self._payload.SetSpatialInertiaInBodyFrame(
                    self._scratch, payload_spatial_inertia(payload[0], payload[1:]))
                self._payload_in_scratch = payload.copy()
        return x

    def _mass_matrix(self) -> np.ndarray:
        M = self._plant.CalcMassMatrix(self._scratch)
        return M if self._whole_plant else M[self._ix]

    def _select(self, full: np.ndarray) -> np.ndarray:
        return full if self._whole_plant else full[self._v_idx]


class OracleDynamics(PandaDynamicsSystem):
    """Ground-truth f2(x) and B(x) of (5.72) for any nq (7, or 3 for the locked variant).

    f2 = M^{-1} (-C q_dot [+ tau_g]), B = M^{-1}; ``B_vec`` is vec(B), **column-major**
    (Def. 3.1), the layout of the Psi-hat network output. For logging and tests only: a
    controller must not read it.

    .. pydrake_system::

        name: OracleDynamics
        input_ports:
        - x
        output_ports:
        - f2
        - B_vec

    Args:
        plant: the finalized plant holding the Panda.
        model_instance: the Panda's model instance (None: all of the plant's dofs).
        include_gravity: add M^{-1} tau_g to f2; use it only for a plant whose gravity is on
            and not compensated (App. C compensates it, so the default is False).

    Notes:
        Both outputs depend on ``x`` (and the payload parameter) only. They share one Drake
        cache entry holding [f2; vec(B)], computed once per x in the system's own scratch plant
        context (about 60 us for nq = 7).
    """

    def __init__(self, plant, model_instance=None, *, include_gravity: bool = False):
        from pydrake.common.value import AbstractValue
        from pydrake.systems.framework import ValueProducer

        super().__init__(plant, model_instance)
        self._include_gravity = bool(include_gravity)
        n = self.nq
        pre = self._prerequisites(self._x_port.ticket())
        self._cache = self.DeclareCacheEntry(
            "f2 and vec(B)",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(n + n * n)),
                          calc=self._calc_cache),
            prerequisites_of_calc=pre)
        cache_pre = {self._cache.ticket()}
        self.DeclareVectorOutputPort("f2", n, self._calc_f2, prerequisites_of_calc=cache_pre)
        self.DeclareVectorOutputPort("B_vec", n * n, self._calc_B, prerequisites_of_calc=cache_pre)

    def _calc_cache(self, context, abstract_value):
        self._update_scratch(context)
        rhs = -self._select(self._plant.CalcBiasTerm(self._scratch))
        if self._include_gravity:
            rhs = rhs + self._select(self._plant.CalcGravityGeneralizedForces(self._scratch))
        B = np.linalg.inv(self._mass_matrix())
        abstract_value.set_value(np.concatenate([B @ rhs, B.reshape(-1, order="F")]))

    def _calc_f2(self, context, output):
        output.SetFromVector(self._cache.Eval(context)[: self.nq])

    def _calc_B(self, context, output):
        output.SetFromVector(self._cache.Eval(context)[self.nq:])


class GravityCompensation(PandaDynamicsSystem):
    """The robot's internal gravity compensation, -tau_g(q) (App. C, spec §5.3).

    Added to the user's torque before the plant's effort clamp, as on the real robot.

    .. pydrake_system::

        name: GravityCompensation
        input_ports:
        - x
        output_ports:
        - tau
    """

    def __init__(self, plant, model_instance=None):
        super().__init__(plant, model_instance)
        self.DeclareVectorOutputPort("tau", self.nq, self._calc,
                                     prerequisites_of_calc=self._prerequisites(self._x_port.ticket()))

    def _calc(self, context, output):
        self._update_scratch(context)
        output.SetFromVector(-self._select(self._plant.CalcGravityGeneralizedForces(self._scratch)))
