"""Loggers of sampled (discrete) controller outputs, re-timed to the sample times t_k.

Drake's event order at a sample time t_k: a periodic *publish* event due at t_k (a
``VectorLogSink``) fires at the end of the integration step that ends at t_k, BEFORE the
periodic *discrete update* due at t_k (which starts the next step). So a sink publishing at
t_k records the controller state computed at the previous update, t_{k-1}: the log of a
``DnnIsmController`` output is one sample late, and its entry at t = 0 is the state before
the first update. A :class:`ControllerLog` undoes that once, in the library:
:meth:`ControllerLog.read` returns the samples on THEIR sample times t_k (the time of the
update that computed them, i.e. u_k is the input the plant receives on [t_k, t_{k+1}) and
σ_k is computed from x(t_k)); the entry recorded at t = 0 (the pre-start state) is dropped,
and the sample of the last update of a run (at its end time) is never recorded.

A log period that is not a whole number of sample periods is allowed: a publish at t then
reads the sample of the last update strictly before t, t_k = (⌈t/Ts⌉ − 1) Ts.

The plant state (a continuous state output) needs no re-timing: a sink publishing at t_k
records x(t_k).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive

#: The DnnIsmController signals the loops log at EVERY sample (through one C++ selector, so
#: logging costs no Python call per step); everything else is logged at the plot period.
FULL_RATE_SIGNALS = ("u", "sigma", "rho", "rho_hat", "phase", "t1")

__all__ = ["FULL_RATE_SIGNALS", "ControllerLog", "add_controller_loggers", "log_sampled_output",
           "sample_times"]


def sample_times(t_publish, sample_period: float) -> np.ndarray:
    """The sample time t_k of the value that a sink publishing at ``t_publish`` recorded from a
    periodic discrete state of period ``sample_period`` (offset 0): the last update strictly
    before the publish, t_k = (⌈t/Ts⌉ − 1) Ts; t − Ts exactly when t is on the sample grid.
    A negative result marks the pre-start state (the publish at t = 0)."""
    Ts = float(sample_period)
    t = np.asarray(t_publish, dtype=float)
    r = t / Ts
    on_grid = np.abs(r - np.round(r)) <= 1e-9 * np.maximum(1.0, np.abs(r))
    return np.where(on_grid, t - Ts, (np.ceil(r) - 1.0) * Ts)


@dataclasses.dataclass(frozen=True)
class ControllerLog:
    """A logger of a sampled output, read back on the sample times (module docstring).

    Attributes:
        sink: the ``VectorLogSink``.
        sample_period: the period Ts of the logged discrete state [s].
        columns: {name: slice of the logged vector}.
    """

    sink: object
    sample_period: float
    columns: dict

    def read(self, root_context) -> tuple[np.ndarray, dict]:
        """(t, {name: (N, k) array}): the logged samples on their sample times t_k
        (time-major copies; the pre-start entry at t = 0 dropped)."""
        log = self.sink.FindLog(root_context)
        t_pub = log.sample_times()
        data = log.data().T
        tk = sample_times(t_pub, self.sample_period)
        keep = tk > -0.5 * self.sample_period
        if np.all(keep[1:]) and (keep.size == 0 or not keep[0]):
            tk, data = tk[1:], data[1:]          # the usual case: only the t = 0 entry goes
        else:
            tk, data = tk[keep], data[keep]
        return tk.copy(), {name: data[:, sl].copy() for name, sl in self.columns.items()}


def log_sampled_output(builder, port, sample_period: float, *, log_period: float | None = None,
                       columns: dict | None = None, name: str | None = None) -> ControllerLog:
    """Logs the output ``port`` of a periodically updated discrete state (a controller's
    ``u``, a ``ZeroOrderHold``) so that :meth:`ControllerLog.read` returns it on its sample
    times.

    Args:
        builder: the DiagramBuilder.
        port: the output port; its value must change only at the updates t_k = k Ts.
        sample_period: Ts [s].
        log_period: publish period [s]; default Ts (every sample).
        columns: {name: slice}; default ``{"value": all columns}``.
        name: the sink's name.
    """
    from pydrake.systems.primitives import LogVectorOutput

    Ts = check_positive("log_sampled_output", "sample_period", sample_period)
    P = Ts if log_period is None else check_positive("log_sampled_output", "log_period", log_period)
    sink = LogVectorOutput(port, builder, P)
    if name:
        sink.set_name(name)
    cols = {"value": slice(0, port.size())} if columns is None else dict(columns)
    return ControllerLog(sink, Ts, cols)


def add_controller_loggers(builder, controller, names=FULL_RATE_SIGNALS, period: float | None = None, *,
                           name: str = "controller_log") -> ControllerLog:
    """Logs signals of a :class:`~dnnism_drake.control.dnn_ism.DnnIsmController`, re-timed to
    their sample times (module docstring).

    Args:
        builder: the DiagramBuilder holding ``controller``.
        controller: the DnnIsmController.
        names: the signals to log (names of ``controller.signal_slices()``), through one C++
            selector (:func:`~dnnism_drake.control.dnn_ism.add_signal_selector`); None = the
            whole ``signals`` output.
        period: the log period [s]; default the controller period (every sample).
        name: the sink's name (the selector is ``{name}_selector``).

    Returns:
        a :class:`ControllerLog`; ``log.read(root_context)`` -> (t_k, {name: array}), e.g.
        ``sigma`` at t = 0 is σ(t0) of the first sample and ``u`` at t_k is the input the plant
        receives on [t_k, t_{k+1}).
    """
    from dnnism_drake.control.dnn_ism import add_signal_selector

    Ts = float(controller.config.period)
    slices = controller.signal_slices()
    if names is None:
        port, columns = controller.GetOutputPort("signals"), dict(slices)
    else:
        names = tuple(names)
        unknown = [nm for nm in names if nm not in slices]
        if unknown:
            raise ConfigError(f"add_controller_loggers: names={list(names)!r}: {unknown} are not signals of "
                              f"{controller.get_name()!r}; known: {list(slices)}")
        sel = add_signal_selector(builder, controller, names, name=f"{name}_selector")
        port, columns, col = sel.get_output_port(), {}, 0
        for nm in names:
            k = slices[nm].stop - slices[nm].start
            columns[nm] = slice(col, col + k)
            col += k
    return log_sampled_output(builder, port, Ts, log_period=period, columns=columns, name=name)
