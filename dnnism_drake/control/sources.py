"""Reference and disturbance sources: the ONE place where a Diagram gets x*, ẋ* and h(t).

A *reference* (or a disturbance) is one of:

* a :class:`~dnnism_drake.control.sources_math.SinusoidalTrajectory`,
  y = c + A ⊙ sin(ω t + φ) (constant plus sinusoids; every Ch. 5 Panda signal), built from
  Drake's C++ ``Sine`` + ``ConstantVectorSource`` + ``Adder`` with the analytic ẏ, ÿ;
* a :class:`~dnnism_drake.control.sources_math.PiecewiseConstant` set point (§5.5.1,
  spec-ch6 §6.C), ẏ = ÿ = 0;
* any Drake ``pydrake.trajectories.Trajectory`` with one column (e.g. a
  ``PiecewisePolynomial``), through ``TrajectorySource(output_derivative_order=2)`` (Drake's
  analytic derivative of the trajectory; all derivatives 0 before its start and after its
  end, where y holds its end value);
* an array-like: a constant (``SinusoidalTrajectory.constant``).

Blocks:

* :func:`add_trajectory_source` -> the (y, ẏ, ÿ) output ports;
* :func:`add_reference_source` -> (x_ref, xdot_ref) for the ``x_ref`` / ``xdot_ref`` inputs
  of a :class:`~dnnism_drake.control.dnn_ism.DnnIsmController`: for the reduced
  second-order form (5.72), x = [q; q̇], x* = [y; ẏ], ẋ* = [ẏ; ÿ] (``order=2``, default);
  for a plant whose state is the tracked output, x* = y, ẋ* = ẏ (``order=1``);
* :func:`add_disturbance_source` -> the y port of a disturbance h(t) (to connect to a plant's
  disturbance input, or to :func:`dnnism_drake.plants.panda.disturbance.add_disturbance_injection`);
* :func:`evaluate_reference` evaluates any of them in numpy (metrics, plots, tests).

Single systems for a Diagram built by hand: :func:`piecewise_constant_source` (the
piecewise-constant reference of §5.5.1, x* = [1.25, 0] on [0, 20) s, then [−0.25, 0]) and
:func:`sinusoid_source` (a vector sinusoid with per-component phases, e.g. the tank
disturbance h = [0.025 sin 6πt, 0.015 cos 8πt]).
"""

import numpy as np
from pydrake.systems.primitives import Sine, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial, Trajectory

from dnnism_drake.control.sources_math import (  # noqa: F401  (re-exported)
    PiecewiseConstant,
    SinusoidalTrajectory,
    check_order,
    piecewise_constant_value,
    piecewise_constant_values,
    reference_state,
)
from dnnism_drake.errors import ConfigError, as_vector

__all__ = [
    "PiecewiseConstant",
    "SinusoidalTrajectory",
    "add_disturbance_source",
    "add_reference_ports",
    "add_reference_source",
    "add_trajectory_source",
    "as_reference",
    "evaluate_reference",
    "piecewise_constant_source",
    "piecewise_constant_value",
    "piecewise_constant_values",
    "reference_size",
    "reference_state",
    "sinusoid_source",
]


def piecewise_constant_source(times, values) -> TrajectorySource:
    """A source whose output is ``values[i]`` on [times[i], times[i+1]) and the last row after.

    Right-continuous: at a switching time the output already has the new value. ``times`` must
    start at 0 and increase strictly; ``values`` has one row (of size n) per time.

    Example: ``piecewise_constant_source([0, 20], [[1.25, 0], [-0.25, 0]])`` (§5.5.1).
    """
    t, v = piecewise_constant_values(times, values)
    breaks = np.append(t, t[-1] + 1.0)  # a final knot; constant extrapolation holds the last row
    samples = np.vstack([v, v[-1]]).T
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, samples))


def sinusoid_source(amplitudes, frequencies, phases=0.0) -> Sine:
    """h_i(t) = A_i sin(ω_i t + φ_i) per component (ω in rad/s); scalars broadcast.

    A cosine is a phase of π/2: the tank disturbance is
    ``sinusoid_source([0.025, 0.015], [6π, 8π], [0, π/2])``.
    """
    a = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    w = np.atleast_1d(np.asarray(frequencies, dtype=float))
    p = np.atleast_1d(np.asarray(phases, dtype=float))
    try:
        a, w, p = np.broadcast_arrays(a, w, p)
    except ValueError:
        raise ConfigError(f"sinusoid_source: amplitudes {a.tolist()!r}, frequencies {w.tolist()!r} and "
                          f"phases {p.tolist()!r} have incompatible sizes") from None
    for name, arr in (("amplitudes", a), ("frequencies", w), ("phases", p)):
        as_vector("sinusoid_source", name, arr)
    return Sine(a.astype(float).copy(), w.astype(float).copy(), p.astype(float).copy())


# ----------------------------------------------------------------------------- any reference
def as_reference(reference):
    """Returns ``reference`` as one of the supported kinds (see the module docstring).

    An array-like becomes the constant ``SinusoidalTrajectory.constant(reference)``.

    Raises:
        ConfigError: an unsupported type, or a Drake trajectory with more than one column.
    """
    if isinstance(reference, (SinusoidalTrajectory, PiecewiseConstant)):
        return reference
    if isinstance(reference, Trajectory):
        if reference.cols() != 1:
            raise ConfigError(f"reference: a Drake trajectory of shape ({reference.rows()}, {reference.cols()}); "
                              "a column vector trajectory (cols() == 1) is required")
        return reference
    if isinstance(reference, (list, tuple, np.ndarray, float, int)):
        return SinusoidalTrajectory.constant(reference)
    raise ConfigError(f"reference of type {type(reference).__name__}; allowed: SinusoidalTrajectory, "
                      "PiecewiseConstant, a pydrake.trajectories.Trajectory, or a constant vector")


def reference_size(reference) -> int:
    """Number of components of y."""
    reference = as_reference(reference)
    return reference.rows() if isinstance(reference, Trajectory) else reference.size


def evaluate_reference(reference, t):
    """(y, ẏ, ÿ) of any supported reference at ``t`` (scalar: shape (n,); array (N,): (N, n)).

    For a Drake trajectory the derivatives are ``EvalDerivative`` (analytic) inside
    [start_time, end_time] and 0 outside, y its (end-held) value: what
    ``TrajectorySource(..., zero_derivatives_beyond_limits=True)`` outputs.
    """
    reference = as_reference(reference)
    if not isinstance(reference, Trajectory):
        return reference.evaluate(t)
    tt = np.asarray(t, dtype=float)
    flat = np.atleast_1d(tt)
    n = reference.rows()
    out = np.zeros((3, flat.size, n))
    t0, t1 = reference.start_time(), reference.end_time()
    for i, ti in enumerate(flat):
        out[0, i] = reference.value(min(max(ti, t0), t1)).ravel()
        if t0 <= ti <= t1:
            out[1, i] = reference.EvalDerivative(ti, 1).ravel()
            out[2, i] = reference.EvalDerivative(ti, 2).ravel()
    if tt.ndim == 0:
        return out[0, 0], out[1, 0], out[2, 0]
    return out[0], out[1], out[2]


def add_trajectory_source(builder, traj, name: str):
    """Adds the signal ``traj`` (any supported kind) to ``builder``; returns its (y, ẏ, ÿ)
    output ports, all functions of time only.

    * ``SinusoidalTrajectory``: ``Sine`` gives A sin(ωt + φ) and its two analytic
      derivatives; a ``ConstantVectorSource`` and an ``Adder`` add the offset to y (C++
      blocks only: the per-step cost is negligible next to the plant and the controller).
    * ``PiecewiseConstant``: :func:`piecewise_constant_source` for y, a zero source for ẏ, ÿ.
    * a Drake ``Trajectory``: ``TrajectorySource(traj, output_derivative_order=2)`` split by a
      ``Demultiplexer``.

    System names start with ``name`` (``{name}_sine``, ...), so use a different name per
    source in one Diagram.
    """
    from pydrake.systems.primitives import Adder, ConstantVectorSource, Demultiplexer

    traj = as_reference(traj)
    if isinstance(traj, SinusoidalTrajectory):
        c, a, w, p = traj.arrays()
        sine = builder.AddNamedSystem(f"{name}_sine", Sine(a, w, p))
        const = builder.AddNamedSystem(f"{name}_offset", ConstantVectorSource(c))
        add = builder.AddNamedSystem(f"{name}_sum", Adder(2, traj.size))
        builder.Connect(sine.get_output_port(0), add.get_input_port(0))
        builder.Connect(const.get_output_port(0), add.get_input_port(1))
        return add.get_output_port(0), sine.get_output_port(1), sine.get_output_port(2)
    if isinstance(traj, PiecewiseConstant):
        times, values = traj.arrays()
        y = builder.AddNamedSystem(f"{name}_steps", piecewise_constant_source(times, values))
        zero = builder.AddNamedSystem(f"{name}_zero", ConstantVectorSource(np.zeros(traj.size)))
        return y.get_output_port(0), zero.get_output_port(0), zero.get_output_port(0)
    n = traj.rows()
    src = builder.AddNamedSystem(f"{name}_trajectory", TrajectorySource(traj, output_derivative_order=2,
                                                                        zero_derivatives_beyond_limits=True))
    demux = builder.AddNamedSystem(f"{name}_split", Demultiplexer([n, n, n]))
    builder.Connect(src.get_output_port(0), demux.get_input_port(0))
    return demux.get_output_port(0), demux.get_output_port(1), demux.get_output_port(2)


def add_reference_ports(builder, reference, name: str = "reference", *, order: int = 2) -> dict:
    """Like :func:`add_reference_source`, but returns every port by name: ``x_ref``,
    ``xdot_ref``, ``y``, ``yd``, ``ydd`` (e.g. ÿ as the feed-forward of a computed-torque
    controller)."""
    from pydrake.systems.primitives import Multiplexer

    order = check_order(order)
    y, yd, ydd = add_trajectory_source(builder, reference, name)
    ports = {"y": y, "yd": yd, "ydd": ydd}
    if order == 1:
        ports.update(x_ref=y, xdot_ref=yd)
        return ports
    n = y.size()
    xr = builder.AddNamedSystem(f"{name}_x", Multiplexer([n, n]))
    xdr = builder.AddNamedSystem(f"{name}_xdot", Multiplexer([n, n]))
    builder.Connect(y, xr.get_input_port(0))
    builder.Connect(yd, xr.get_input_port(1))
    builder.Connect(yd, xdr.get_input_port(0))
    builder.Connect(ydd, xdr.get_input_port(1))
    ports.update(x_ref=xr.get_output_port(0), xdot_ref=xdr.get_output_port(0))
    return ports


def add_reference_source(builder, reference, name: str = "reference", *, order: int = 2):
    """Adds the reference of a DNN-ISM loop; returns the (x_ref, xdot_ref) output ports.

    Args:
        builder: the DiagramBuilder.
        reference: any supported kind (module docstring): a ``SinusoidalTrajectory``, a
            ``PiecewiseConstant``, a Drake ``Trajectory`` or a constant vector; y has n
            components.
        name: prefix of the added systems' names.
        order: 2 (default): the reduced second-order form (5.72), x = [q; q̇]:
            x_ref = [y; ẏ], xdot_ref = [ẏ; ÿ] (each of size 2 n). 1: a plant whose state is
            y itself: x_ref = y, xdot_ref = ẏ (size n).

    The derivatives are analytic (never finite differences); see :func:`add_trajectory_source`.
    """
    ports = add_reference_ports(builder, reference, name, order=order)
    return ports["x_ref"], ports["xdot_ref"]


def add_disturbance_source(builder, disturbance, name: str = "h"):
    """Adds a disturbance h(t) (any supported kind, as a reference); returns its output port.

    Connect it to a plant's disturbance input (the Duffing plant's ``h``), or inject it into
    the Panda with :func:`dnnism_drake.plants.panda.disturbance.add_disturbance_injection`
    (τ_d = M(q) h). Same blocks as :func:`add_trajectory_source` (ẏ, ÿ are not used).
    """
    return add_trajectory_source(builder, disturbance, name)[0]
