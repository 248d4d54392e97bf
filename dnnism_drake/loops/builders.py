"""Closed-loop builders: reference -> DNN-ISM controller -> any plant, and the Panda loops.

* :func:`build_dnn_ism_loop`: the loop of Fig. 5.1 for ANY Drake plant with a state output
  port and an input port: a reference (any kind of :mod:`dnnism_drake.control.sources`) feeds
  ``x_ref``/``xdot_ref`` of a :class:`~dnnism_drake.control.dnn_ism.DnnIsmController`, whose
  ``u`` drives the plant; optionally a disturbance h(t) on a plant input; full-rate and
  plot-rate loggers re-timed by the library (:mod:`dnnism_drake.loops.logs`). Returns a
  :class:`Loop` for :func:`~dnnism_drake.loops.simulate_loop`.
* :func:`build_panda_dnn_ism`: the same on the Panda station (§5.5.2, §5.6), h injected as
  τ_d = M(q) h (:func:`~dnnism_drake.plants.panda.disturbance.add_disturbance_injection`),
  q(0) = q*(0), q̇(0) = 0, optional Meshcat replay.
* :func:`build_panda_idc`: the Panda under Drake's C++ ``InverseDynamicsController`` with its
  own (possibly wrong) internal model (:func:`make_control_plant`), sampled by a
  ``ZeroOrderHold``: the model-based baseline.

Example (a pendulum-like plant of your own; any LeafSystem with ports ``x`` and ``u``)::

    from dnnism_drake.control.dnn_ism_math import duffing_config
    from dnnism_drake.control.sources import PiecewiseConstant
    from dnnism_drake.loops import build_dnn_ism_loop, simulate_loop
    from dnnism_drake.plants.duffing import DuffingPlant

    loop = build_dnn_ism_loop(DuffingPlant(), duffing_config(),
                              PiecewiseConstant([0.0], [[1.0]]))   # y* = x1* = 1 (order 2)
    run = simulate_loop(loop, 5.0)
    run.sig["sigma"], run.q_err_norm
"""

import dataclasses
from typing import Callable

import numpy as np

from dnnism_drake.control.sources import (add_disturbance_source, add_reference_ports, as_reference,
                                          evaluate_reference, reference_size)
from dnnism_drake.errors import ConfigError, as_vector
from dnnism_drake.loops.logs import FULL_RATE_SIGNALS, add_controller_loggers, log_sampled_output
from dnnism_drake.loops.replay import add_loop_replay

__all__ = ["Loop", "build_dnn_ism_loop", "build_panda_dnn_ism", "build_panda_idc", "make_control_plant",
           "set_plant_state"]


@dataclasses.dataclass
class Loop:
    """A built closed-loop Diagram and the handles :func:`~dnnism_drake.loops.simulate_loop`
    needs.

    Attributes:
        diagram: the Diagram.
        plant: the plant handles: the plant System (generic loops) or the
            :class:`~dnnism_drake.plants.panda.station.PandaHandles` (Panda loops).
        controller: the controller system (a DnnIsmController, or the IDC).
        reference: the reference (a supported source kind, :func:`as_reference`).
        period: the controller sample period Ts [s].
        state_port: the plant's state output port (logged as x).
        loggers: the plant-side ``VectorLogSink`` s by name: ``x_full`` (x at every sample),
            ``x`` (plot rate), ``tau_applied`` (Panda, if asked).
        controller_logs: the :class:`~dnnism_drake.loops.ControllerLog` s by name:
            ``sig_full`` (full-rate signals), ``sig`` (every signal, plot rate), read on the
            sample times.
        replay: the ReplayHandles of :func:`~dnnism_drake.loops.add_loop_replay`, or None.
        reference_order: 2 (x* = [y; ẏ]) or 1 (x* = y).
        x0_default: the initial plant state of a run when none is given (None = the plant's
            own default state).
        set_plant_state: ``set_plant_state(root_context, x0)``; default
            :func:`set_plant_state` on ``plant``.
    """

    diagram: object
    plant: object
    controller: object
    reference: object
    period: float
    state_port: object
    loggers: dict
    controller_logs: dict
    replay: object = None
    reference_order: int = 2
    x0_default: object = None
    set_plant_state: Callable | None = None

    def set_state(self, root_context, x0) -> None:
        """Sets the plant's state to ``x0`` in the Diagram's ``root_context``."""
        if self.set_plant_state is not None:
            self.set_plant_state(root_context, x0)
        else:
            set_plant_state(self.plant, root_context, x0)

    def state(self, root_context) -> np.ndarray:
        """The plant state (the ``state_port`` value) in ``root_context``."""
        port = self.state_port
        return np.array(port.Eval(port.get_system().GetMyContextFromRoot(root_context)), dtype=float)

    def reference_at(self, t):
        """(y*, ẏ*, ÿ*) at ``t`` (numpy; :func:`~dnnism_drake.control.sources.evaluate_reference`)."""
        return evaluate_reference(self.reference, t)


def set_plant_state(plant, root_context, x0) -> None:
    """Sets the state of ``plant`` (a System in the Diagram of ``root_context``) to ``x0``:
    ``SetPositionsAndVelocities`` for a MultibodyPlant, else its continuous state, else its
    single discrete state group. ConfigError if the size does not match."""
    from pydrake.multibody.plant import MultibodyPlant

    x0 = as_vector("set_plant_state", "x0", x0)
    pc = plant.GetMyMutableContextFromRoot(root_context)
    if isinstance(plant, MultibodyPlant):
        plant.SetPositionsAndVelocities(pc, x0)
        return
    if pc.num_continuous_states() == x0.size:
        pc.SetContinuousState(x0)
    elif pc.num_continuous_states() == 0 and pc.num_discrete_state_groups() == 1 and \
            pc.get_discrete_state(0).size() == x0.size:
        pc.SetDiscreteState(x0)
    else:
        raise ConfigError(f"set_plant_state: x0 has {x0.size} entries; {plant.get_name()!r} has "
                          f"{pc.num_continuous_states()} continuous states and {pc.num_discrete_state_groups()} "
                          "discrete groups (pass set_state= to the loop builder)")


def _port(system, port, kind: str, default_index_names):
    """``port`` if given, else the system's only (or conventionally named) port of ``kind``."""
    if port is not None:
        return port
    n = system.num_output_ports() if kind == "output" else system.num_input_ports()
    get = system.get_output_port if kind == "output" else system.get_input_port
    ports = [get(i) for i in range(n)]
    for nm in default_index_names:
        for p in ports:
            if p.get_name() == nm:
                return p
    if len(ports) == 1:
        return ports[0]
    which = "state_port" if kind == "output" else "input_port"
    raise ConfigError(f"build_dnn_ism_loop: {system.get_name()!r} has {len(ports)} {kind} ports "
                      f"{[p.get_name() for p in ports]}; pass {which}=")


def _add_loop_loggers(builder, controller, state_port, period: float, log_period: float,
                      log_signals) -> tuple[dict, dict]:
    """The full-rate (selected signals, x) and plot-rate (all signals, x) loggers."""
    from pydrake.systems.primitives import LogVectorOutput

    clogs = {"sig_full": add_controller_loggers(builder, controller, log_signals, period, name="log_sig_full"),
             "sig": add_controller_loggers(builder, controller, None, log_period, name="log_sig")}
    loggers = {"x_full": LogVectorOutput(state_port, builder, period),
               "x": LogVectorOutput(state_port, builder, log_period)}
    loggers["x_full"].set_name("log_x_full")
    loggers["x"].set_name("log_x")
    return loggers, clogs


def _add_dnn_ism_parts(builder, controller_config, reference, state_port, input_port, *, order, known_f1,
                       name, disturbance, connect_disturbance, log_period, log_signals, full_logs):
    """Controller, reference, disturbance and loggers of a DNN-ISM loop (in this order)."""
    from pydrake.systems.primitives import LogVectorOutput

    from dnnism_drake.control.dnn_ism import add_dnn_ism_controller

    ctrl = add_dnn_ism_controller(builder, controller_config, state_port=state_port, input_port=input_port,
                                  known_f1=known_f1, name=name)
    ports = add_reference_ports(builder, reference, order=order)
    builder.Connect(ports["x_ref"], ctrl.GetInputPort("x_ref"))
    builder.Connect(ports["xdot_ref"], ctrl.GetInputPort("xdot_ref"))
    if disturbance is not None:
        connect_disturbance(builder, add_disturbance_source(builder, disturbance, "h"))
    period = float(controller_config.period)
    if full_logs:
        loggers, clogs = _add_loop_loggers(builder, ctrl, state_port, period, log_period, log_signals)
    else:
        loggers, clogs = {"x": LogVectorOutput(state_port, builder, log_period)}, {}
    return ctrl, loggers, clogs


def build_dnn_ism_loop(plant, controller_config, reference, *, builder=None, state_port=None,
                       input_port=None, disturbance=None, disturbance_port=None, reference_order: int = 2,
                       known_f1=None, name: str = "dnn_ism", log_period: float | None = None,
                       log_signals=FULL_RATE_SIGNALS, full_logs: bool = True, extra_logs: dict | None = None,
                       x0=None,
                       set_state: Callable | None = None, scene_graph=None,
                       replay_period: float | None = None, connect_controller: Callable | None = None) -> Loop:
    """Builds reference -> DnnIsmController -> ``plant`` (Fig. 5.1) for any plant.

    Args:
        plant: a Drake System (added to the builder unless it is already in it), or any
            handle object when ``state_port`` and ``input_port`` are given (e.g. a plant
            inside a sub-diagram).
        controller_config: the :class:`~dnnism_drake.control.dnn_ism_math.DnnIsmConfig`
            (use a preset, ``duffing_config()``, ``panda_sim_config()``, ...): its
            ``num_states`` must equal the state port's size and ``num_inputs`` the input
            port's.
        reference: y*(t), any kind of :mod:`dnnism_drake.control.sources` (a
            ``SinusoidalTrajectory``, a ``PiecewiseConstant``, a Drake ``Trajectory``, a
            constant vector), with analytic derivatives.
        builder: a DiagramBuilder to add to (default a new one). The loop is built (Build())
            here either way.
        state_port: the plant's state output x (default: its output port named ``x`` or
            ``state``, or its only output port).
        input_port: the plant's control input (default: its input port named ``u``, or its
            only input port).
        disturbance: h(t), any source kind, or None.
        disturbance_port: where h enters: an input port of the plant, or a callable
            ``connect(builder, h_output_port)`` (e.g. the Panda's τ_d = M(q) h injection).
            Required with ``disturbance``.
        reference_order: 2 (default): x = [q; q̇], x* = [y; ẏ], ẋ* = [ẏ; ÿ] (5.72); 1: x* = y.
        known_f1: f1(x) for ``sliding.f1 == "callable"``.
        name: the controller's name.
        log_period: plot-rate log period [s] (default 10 controller periods); the metrics
            logs run at every sample.
        log_signals: the controller signals logged at every sample.
        full_logs: False: only x at ``log_period`` (for :func:`~dnnism_drake.loops.time_loop`).
        extra_logs: {name: output port} logged at every sample into ``Loop.loggers`` (raw,
            not re-timed: for continuous or plant-side outputs, e.g. the Panda's applied
            torque ``tau_applied``).
        x0: the default initial plant state of a run (None: the plant's own default).
        set_state: ``set_state(root_context, x0)`` if :func:`set_plant_state` cannot set it.
        scene_graph, replay_period: a SceneGraph (or handles with ``scene_graph``) and a
            frame period [s] to record a Meshcat replay (:func:`~dnnism_drake.loops.add_loop_replay`).
        connect_controller: ``connect_controller(builder, controller)``, called after the
            controller is added and before ``Build()``, to wire its other inputs (e.g.
            ``f_true``/``B_true`` of the oracle mode, S0: see :func:`build_panda_dnn_ism`'s
            ``oracle_model``).

    Returns:
        the :class:`Loop`.

    Raises:
        ConfigError: port sizes that do not match the config, a missing port, a disturbance
            without ``disturbance_port``, a reference whose size does not match the state.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    builder = DiagramBuilder() if builder is None else builder
    reference = as_reference(reference)
    if state_port is None or input_port is None:
        if not hasattr(plant, "get_input_port"):
            raise ConfigError("build_dnn_ism_loop: plant is not a Drake System; pass state_port= and input_port=")
        if not any(s is plant for s in builder.GetSystems()):
            builder.AddSystem(plant)
        state_port = _port(plant, state_port, "output", ("x", "state"))
        input_port = _port(plant, input_port, "input", ("u",))
    n_y = reference_size(reference)
    expected = n_y * reference_order
    if expected != controller_config.num_states:
        raise ConfigError(f"build_dnn_ism_loop: the reference has {n_y} components; with reference_order="
                          f"{reference_order} that is x* of size {expected}, but DnnIsmConfig.num_states="
                          f"{controller_config.num_states}")
    connect = None
    if disturbance is not None:
        if disturbance_port is None:
            raise ConfigError("build_dnn_ism_loop: disturbance given without disturbance_port (a plant input "
                              "port, or a callable connect(builder, h_port))")
        connect = disturbance_port if callable(disturbance_port) else \
            (lambda b, h: b.Connect(h, disturbance_port))
    period = float(controller_config.period)
    log_period = 10 * period if log_period is None else float(log_period)
    ctrl, loggers, clogs = _add_dnn_ism_parts(
        builder, controller_config, reference, state_port, input_port, order=reference_order, known_f1=known_f1,
        name=name, disturbance=disturbance, connect_disturbance=connect, log_period=log_period,
        log_signals=log_signals, full_logs=full_logs)
    if connect_controller is not None:
        connect_controller(builder, ctrl)
    for key, port in (extra_logs or {}).items():
        loggers[key] = LogVectorOutput(port, builder, period)
        loggers[key].set_name(f"log_{key}")
    replay = None
    if replay_period is not None:
        sg = scene_graph if scene_graph is not None else getattr(plant, "scene_graph", None)
        if sg is None:
            raise ConfigError("build_dnn_ism_loop: replay_period given without a scene_graph")
        replay = add_loop_replay(builder, sg, period, replay_period)
    x0 = None if x0 is None else as_vector("build_dnn_ism_loop", "x0", x0)
    return Loop(builder.Build(), plant, ctrl, reference, period, state_port, loggers, clogs, replay,
                reference_order, x0, set_state)


# ----------------------------------------------------------------------------- the Panda
def _panda_state_setter(panda):
    def set_state(root_context, x0):
        pc = panda.plant.GetMyMutableContextFromRoot(root_context)
        n = panda.nq
        panda.plant.SetPositions(pc, panda.model_instance, np.asarray(x0[:n], float))
        panda.plant.SetVelocities(pc, panda.model_instance, np.asarray(x0[n:], float))
    return set_state


def _panda_x0(reference, nq: int) -> np.ndarray:
    """q(0) = q*(0), q̇(0) = 0 [NOT REPORTED in §5.5.2; the spec's choice]."""
    return np.concatenate([np.atleast_1d(evaluate_reference(reference, 0.0)[0]), np.zeros(nq)])


def build_panda_dnn_ism(controller_config, panda_config, reference, *, disturbance=None,
                        injection: str = "acceleration", log_period: float = 1e-3, log_applied: bool = False,
                        name: str = "dnn_ism", full_logs: bool = True,
                        replay_period: float | None = None, oracle_model=None) -> Loop:
    """The closed loop of Fig. 5.1 on the Panda station: reference -> DnnIsmController -> plant.

    Args:
        controller_config: e.g. :func:`~dnnism_drake.control.dnn_ism_math.panda_sim_config`.
        panda_config: the :class:`~dnnism_drake.plants.panda.station.PandaConfig` (its
            ``disturbance`` is replaced by ``"none"``: h enters through ``injection``).
        reference: q*(t), any source kind (e.g. :func:`~dnnism_drake.plants.panda.references.panda_sim_reference`).
        disturbance: h(t) (e.g. :func:`~dnnism_drake.plants.panda.references.panda_disturbance`) or None.
        injection: ``"acceleration"`` (τ_d = M(q) h, (5.1)) or ``"torque"``.
        log_period: plot-rate log period [s].
        log_applied: also log the plant's net (clamped) actuation as ``tau_applied``.
        name: the controller's name.
        full_logs: False: only x at ``log_period`` (for timing).
        replay_period: record a Meshcat replay with this frame period [s].
        oracle_model: for a controller with ``model="oracle"`` (the model-based ISM, S0):
            the :class:`~dnnism_drake.plants.panda.station.PandaConfig` of the model whose
            f2(x), B(x) feed ``f_true``/``B_true`` (an
            :class:`~dnnism_drake.plants.panda.dynamics.OracleDynamics` on
            :func:`make_control_plant`, fed by the measured state): a WRONG model in a
            model-mismatch study. None (default): the simulated plant itself (the exact S0).
            Ignored unless ``model="oracle"``.

    Runs start at q(0) = q*(0), q̇(0) = 0 unless told otherwise.
    """
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.disturbance import add_disturbance_injection

    panda_config = dataclasses.replace(panda_config, disturbance="none")
    builder = DiagramBuilder()
    panda = add_panda(builder, panda_config)
    reference = as_reference(reference)
    connect_oracle = None
    if controller_config.model == "oracle":
        connect_oracle = lambda b, ctrl: _connect_panda_oracle(b, ctrl, panda, oracle_model)  # noqa: E731
    return build_dnn_ism_loop(
        panda, controller_config, reference, builder=builder, state_port=panda.state_output,
        input_port=panda.actuation_input, disturbance=disturbance,
        disturbance_port=lambda b, h: add_disturbance_injection(b, panda, h, injection), name=name,
        log_period=log_period, full_logs=full_logs,
        extra_logs={"tau_applied": panda.net_actuation_output} if log_applied else None,
        x0=_panda_x0(reference, panda.nq), set_state=_panda_state_setter(panda), scene_graph=panda.scene_graph,
        replay_period=replay_period, connect_controller=connect_oracle)


def _connect_panda_oracle(builder, controller, panda, model_config) -> None:
    """f_true/B_true of an oracle-mode controller from the simulated plant (``model_config``
    None) or from a separate model plant built from ``model_config``."""
    from dnnism_drake.plants.panda.dynamics import OracleDynamics
    from dnnism_drake.plants.panda.station import add_oracle

    if model_config is None:
        oracle = add_oracle(builder, panda, name="oracle")
    else:
        if model_config.nq != panda.nq:
            raise ConfigError(f"build_panda_dnn_ism: oracle_model has {model_config.nq} joints; the plant has "
                              f"{panda.nq}")
        model = make_control_plant(model_config)
        oracle = builder.AddNamedSystem("oracle", OracleDynamics(
            model, include_gravity=bool(model_config.gravity and not model_config.gravity_compensation)))
        oracle._dnnism_model_plant = model  # keep the model plant alive with the system
        builder.Connect(panda.state_output, oracle.GetInputPort("x"))
    builder.Connect(oracle.GetOutputPort("f2"), controller.GetInputPort("f_true"))
    builder.Connect(oracle.GetOutputPort("B_vec"), controller.GetInputPort("B_true"))


def make_control_plant(panda_config):
    """A stand-alone finalized MultibodyPlant of the Panda for a model-based controller
    (e.g. Drake's ``InverseDynamicsController``): the controller's INTERNAL model, built from
    ``panda_config`` (which may differ from the simulated plant's)."""
    from pydrake.multibody.plant import MultibodyPlant

    from dnnism_drake.plants.panda.station import add_panda_model

    plant = MultibodyPlant(0.0)
    add_panda_model(plant, dataclasses.replace(panda_config, disturbance="none", collision_geometry=False))
    plant.Finalize()
    return plant


def build_panda_idc(model_config, panda_config, reference, *, kp, kd, ki=0.0, period: float,
                    disturbance=None, injection: str = "acceleration", log_period: float = 1e-3,
                    log_applied: bool = False, full_logs: bool = True,
                    replay_period: float | None = None) -> Loop:
    """The Panda under Drake's C++ ``InverseDynamicsController`` (computed torque with the
    reference acceleration as feed-forward), sampled with a ``ZeroOrderHold`` of ``period``.

    The controller's internal plant is built from ``model_config`` (:func:`make_control_plant`);
    the simulated plant from ``panda_config`` (they differ in a model-mismatch study).
    τ = M̂(q)(q̈* + Kp e_q + Kd e_q̇ + Ki ∫e_q) + Ĉ(q, q̇) q̇ with e = x* − x. The other
    arguments are those of :func:`build_panda_dnn_ism`; the held torque is logged as ``u``
    (re-timed like a DNN-ISM controller's).
    """
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput, ZeroOrderHold

    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.disturbance import add_disturbance_injection

    panda_config = dataclasses.replace(panda_config, disturbance="none")
    reference = as_reference(reference)
    builder = DiagramBuilder()
    panda = add_panda(builder, panda_config)
    n = panda.nq
    model = make_control_plant(model_config)
    idc = builder.AddNamedSystem("idc", InverseDynamicsController(
        model, np.full(n, float(kp)), np.full(n, float(ki)), np.full(n, float(kd)), True))
    idc._dnnism_model_plant = model  # keep the internal plant alive with the system
    Ts = float(period)
    zoh = builder.AddNamedSystem("idc_zoh", ZeroOrderHold(Ts, n))
    ports = add_reference_ports(builder, reference, order=2)
    builder.Connect(panda.state_output, idc.get_input_port_estimated_state())
    builder.Connect(ports["x_ref"], idc.get_input_port_desired_state())
    builder.Connect(ports["ydd"], idc.get_input_port_desired_acceleration())
    builder.Connect(idc.get_output_port_control(), zoh.get_input_port())
    builder.Connect(zoh.get_output_port(), panda.actuation_input)
    if disturbance is not None:
        add_disturbance_injection(builder, panda, add_disturbance_source(builder, disturbance, "h"), injection)
    loggers = {"x": LogVectorOutput(panda.state_output, builder, log_period)}
    clogs = {}
    if full_logs:
        clogs["sig_full"] = log_sampled_output(builder, zoh.get_output_port(), Ts, columns={"u": slice(0, n)},
                                               name="log_u_full")
        loggers["x_full"] = LogVectorOutput(panda.state_output, builder, Ts)
    if log_applied:
        loggers["tau_applied"] = LogVectorOutput(panda.net_actuation_output, builder, Ts)
    replay = None if replay_period is None else add_loop_replay(builder, panda, Ts, replay_period)
    return Loop(builder.Build(), panda, idc, reference, Ts, panda.state_output, loggers, clogs, replay,
                2, _panda_x0(reference, n), _panda_state_setter(panda))
