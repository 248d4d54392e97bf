"""Long (soak) simulations of a :class:`~dnnism_drake.loops.Loop` in chunks, with flat memory.

:func:`simulate_loop` keeps every logged sample: at 1 kHz the loggers of a DNN-ISM loop
hold about 1.4 KB per controller sample (the plot-rate ``sig`` log of every controller
signal alone is ~130 doubles): 79 MB per simulated minute at 1 kHz (measured on the §5.5.2
Panda loop), 4.7 GB for an hour. A
long run is therefore advanced in chunks of ``chunk_s`` simulated seconds; after each chunk
the loggers' data are reduced to a few per-chunk statistics (:class:`ChunkStats`) and the
logs are CLEARED (``VectorLogSink.FindMutableLog(context).Clear()``), so the memory does not
grow with the duration::

    from dnnism_drake.loops import build_panda_dnn_ism, simulate_in_chunks

    loop = build_panda_dnn_ism(controller_config, panda_config, q_star, disturbance=h)
    run = simulate_in_chunks(loop, 3600.0, chunk_s=60.0, transient_s=2.0, progress=True)
    s = run.series()                  # per-chunk arrays: t_end, max_norm_sigma, rss_peak_mb, wall_s, ...
    run.failure, run.t_end

Which samples a chunk [T_a, T_b] holds (Drake handles the publish events due at T_b inside
``AdvanceTo(T_b)`` and the discrete update due at T_b at the start of the next
``AdvanceTo``, so every sample is logged in exactly one chunk):

* controller signals (re-timed to their sample times t_k, :mod:`dnnism_drake.loops.logs`):
  t_k in [T_a, T_b) (the last update, at the end of the run, is never logged);
* the plant state x(t): t in (T_a, T_b], plus t = 0 in the first chunk.

The chunk boundaries must be whole numbers of controller periods (else a stop would split
an integrator step and change the results); with a fixed-step integrator (the default
:class:`SimulationConfig`) a chunked run is then the same run as an un-chunked
:func:`simulate_loop` (the tests compare the statistics with those of one full log). The
progress bar is one bar in simulated seconds over the whole run, driven by a simulator
monitor as in :func:`~dnnism_drake.experiments.advance_with_progress`.

A ``SimulationError`` (a block's NaN/inf, with its name and time; the DnnIsmController's
``check_finite``), an integrator failure or a numerical error raised inside a block (e.g. a
``LinAlgError`` of a pseudo-inverse of a NaN matrix; its message gets the time) ends the run:
the chunk's statistics up to then are kept and :attr:`LongRun.failure` holds the message. A
non-finite value that reaches a log (a block without a finiteness check) also ends the run,
with the log's name and the first time (:attr:`ChunkStats.any_nonfinite`).
"""

import dataclasses
import math
import os
import resource
import sys
import time

import numpy as np

from dnnism_drake.errors import ConfigError

__all__ = ["ChunkStats", "LongRun", "chunk_statistics", "clear_logs", "rss_mb", "simulate_in_chunks"]

#: the per-chunk statistics, in :meth:`LongRun.series` order.
CHUNK_FIELDS = ("index", "t_start", "t_end", "controller_samples", "plant_samples", "max_norm_sigma",
                "max_norm_sigma_after_transient", "max_norm_ratio", "max_norm_q_err", "max_abs_u", "mean_rho",
                "phase_end", "t1_end", "any_nonfinite", "log_mb", "rss_mb", "rss_peak_mb", "advance_wall_s", "wall_s",
                "cpu_s")


def rss_mb() -> tuple[float, float]:
    """(RSS now, peak RSS) of this process [MB = 2^20 bytes]: now from ``/proc/self/statm``
    (resident pages x page size; NaN where there is no /proc), peak from
    ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` (KB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    peak_mb = peak / 2**20 if sys.platform == "darwin" else peak / 2**10
    try:
        with open("/proc/self/statm") as f:
            resident = int(f.read().split()[1])
        now = resident * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        now = math.nan
    return float(now), float(peak_mb)


@dataclasses.dataclass
class ChunkStats:
    """The reduction of one chunk's logs (see the module docstring for which samples).

    Attributes:
        index: 0, 1, ...
        t_start, t_end: the chunk's simulated span [s] (t_end < the planned end if the run
            stopped in it).
        controller_samples: controller samples t_k logged in the chunk (full-rate log).
        plant_samples: plant-state samples x(t) logged in the chunk (full-rate log).
        max_norm_sigma: max_k ||σ_k|| (NaN when the loop logs no ``sigma``).
        max_norm_sigma_after_transient: the same over t_k >= ``transient_s`` (NaN when the
            chunk ends before it).
        max_norm_ratio: max of the controller's ``norm_ratio`` = max_b ||θ_b||/(V̄_b + α_b)
            (<= 1: every weight block in its ball, App. A) over the plot-rate samples (the
            ``sig`` log; NaN when it is not logged).
        max_norm_q_err: max ||y(t) − y*(t)|| (||q − q*|| for the Panda) over the plant samples.
        max_abs_u: max_k max_i |u_i,k| [the plant input's units].
        mean_rho: mean ρ_k (NaN when not logged).
        phase_end: the controller phase (1 or 2) at the chunk's last logged sample (NaN when
            not logged).
        t1_end: the controller's ``t1`` (the start of phase 2; -1 before it) at the chunk's
            last logged sample (NaN when not logged).
        any_nonfinite: a NaN/inf in any log of the chunk.
        log_mb: the logged data the chunk held before it was cleared [MB] (what would
            accumulate per chunk without clearing).
        rss_mb, rss_peak_mb: RSS now and the peak RSS after the chunk [MB] (:func:`rss_mb`).
        advance_wall_s: wall time of the chunk's ``AdvanceTo`` [s].
        wall_s: wall time of the chunk: ``AdvanceTo`` + the reduction and clearing of its logs [s]
            (the first chunk also includes ``Simulator.Initialize``).
        cpu_s: CPU time of this process over the same span [s] (``time.process_time``: what
            the chunk cost, less sensitive than ``wall_s`` to other jobs on a shared machine).
    """

    index: int
    t_start: float
    t_end: float
    controller_samples: int
    plant_samples: int
    max_norm_sigma: float
    max_norm_sigma_after_transient: float
    max_norm_ratio: float
    max_norm_q_err: float
    max_abs_u: float
    mean_rho: float
    phase_end: float
    t1_end: float
    any_nonfinite: bool
    log_mb: float
    rss_mb: float
    rss_peak_mb: float
    advance_wall_s: float
    wall_s: float
    cpu_s: float


@dataclasses.dataclass
class LongRun:
    """The outcome of :func:`simulate_in_chunks`.

    Attributes:
        chunks: the :class:`ChunkStats` of every chunk simulated, in order.
        t_end: the simulated time reached [s].
        failure: None, or the message that ended the run early (``"SimulationError: <block>:
            non-finite ... at t = ..."``, ``"RuntimeError: ... (stopped at t = ... s)"`` of the
            integrator, ``"LinAlgError: ..."`` / ``"FloatingPointError: ..."`` raised in a block,
            or ``"NonFinite: ..."`` for a NaN/inf found in a log).
        wall_time_s: total wall time [s].
        x_end: the plant state at ``t_end``.
        duration: the planned duration [s].
    """

    chunks: list
    t_end: float
    failure: object
    wall_time_s: float
    x_end: np.ndarray
    duration: float

    def series(self) -> dict:
        """{field: (n_chunks,) array} of every :class:`ChunkStats` field (for an npz)."""
        return {k: np.array([getattr(c, k) for c in self.chunks],
                            dtype=bool if k == "any_nonfinite" else (int if k.endswith(("samples", "index"))
                                                                     else float))
                for k in CHUNK_FIELDS}

    def completed(self) -> bool:
        """True if the run reached its duration without a failure."""
        return self.failure is None and self.t_end >= self.duration - 1e-9

    def max_of(self, field: str) -> float:
        """The max of a float :class:`ChunkStats` field over the chunks, ignoring NaN
        (NaN when there is none)."""
        v = np.array([getattr(c, field) for c in self.chunks], dtype=float)
        v = v[~np.isnan(v)]
        return float(v.max()) if v.size else math.nan


def _row_norms(a) -> np.ndarray:
    """||row|| of a (N, k) array (N = 0 allowed), as :func:`~dnnism_drake.analysis.metrics.row_norms`."""
    from dnnism_drake.analysis.metrics import row_norms

    a = np.asarray(a, dtype=float)
    return row_norms(a) if a.shape[0] else np.zeros(0)


def _max_or_nan(a) -> float:
    return float(np.max(a)) if np.size(a) else math.nan


def clear_logs(loop, root_context) -> int:
    """Clears every ``VectorLogSink`` of ``loop`` (``loop.loggers`` and the sinks of
    ``loop.controller_logs``) in ``root_context``; returns the number of samples dropped."""
    dropped = 0
    for sink in _sinks(loop).values():
        log = sink.FindMutableLog(root_context)
        dropped += log.num_samples()
        log.Clear()
    return dropped


def _sinks(loop) -> dict:
    out = {f"loggers[{k!r}]": s for k, s in loop.loggers.items()}
    out.update({f"controller_logs[{k!r}]": c.sink for k, c in loop.controller_logs.items()})
    return out


def chunk_statistics(loop, root_context, *, transient_s: float = 0.0) -> dict:
    """The statistics of the logs currently held in ``root_context`` (those of the last chunk
    when the logs are cleared after each one): the data fields of :class:`ChunkStats`
    (``controller_samples`` ... ``log_mb``) and ``nonfinite`` (None, or the name of the first
    log with a NaN/inf and its first time)."""
    from dnnism_drake.control.sources import evaluate_reference

    nan = math.nan
    out = {}
    nbytes = 0
    nonfinite = None
    for name, sink in _sinks(loop).items():
        log = sink.FindLog(root_context)
        data = log.data()
        nbytes += data.nbytes + log.sample_times().nbytes
        if nonfinite is None and data.size and not np.all(np.isfinite(data)):
            bad = np.flatnonzero(~np.all(np.isfinite(data), axis=0))[0]
            nonfinite = f"{name} at t = {log.sample_times()[bad]:.6g} s"
    out["log_mb"] = nbytes / 2**20
    sig = {}
    if "sig_full" in loop.controller_logs:
        tc, sig = loop.controller_logs["sig_full"].read(root_context)
    else:
        tc = np.zeros(0)
    out["controller_samples"] = int(tc.size)
    if "sigma" in sig:
        s = _row_norms(sig["sigma"])
        out["max_norm_sigma"] = _max_or_nan(s)
        out["max_norm_sigma_after_transient"] = _max_or_nan(s[tc >= transient_s - 1e-12])
    else:
        out["max_norm_sigma"] = out["max_norm_sigma_after_transient"] = nan
    out["max_abs_u"] = _max_or_nan(np.abs(sig["u"])) if "u" in sig else nan
    out["mean_rho"] = float(np.mean(sig["rho"])) if "rho" in sig and sig["rho"].size else nan
    for key in ("phase", "t1"):
        out[f"{key}_end"] = float(sig[key][-1, 0]) if key in sig and sig[key].size else nan
    log_all = {}
    if "sig" in loop.controller_logs and "norm_ratio" in loop.controller_logs["sig"].columns:
        _, log_all = loop.controller_logs["sig"].read(root_context)
    out["max_norm_ratio"] = _max_or_nan(log_all["norm_ratio"]) if "norm_ratio" in log_all else nan
    if "x_full" in loop.loggers:
        log = loop.loggers["x_full"].FindLog(root_context)
        t, x = log.sample_times(), log.data().T
        out["plant_samples"] = int(t.size)
        if t.size:
            y_ref = np.asarray(evaluate_reference(loop.reference, t)[0]).reshape(t.size, -1)
            out["max_norm_q_err"] = _max_or_nan(_row_norms(x[:, :y_ref.shape[1]] - y_ref))
        else:
            out["max_norm_q_err"] = nan
    else:
        out["plant_samples"], out["max_norm_q_err"] = 0, nan
    out["any_nonfinite"] = nonfinite is not None
    out["nonfinite"] = nonfinite
    return out


def _check_chunk(loop, chunk_s: float) -> None:
    if not (isinstance(chunk_s, (int, float)) and math.isfinite(chunk_s) and chunk_s > 0):
        raise ConfigError(f"simulate_in_chunks: chunk_s={chunk_s!r} must be finite and > 0 [s]")
    r = chunk_s / loop.period
    if abs(r - round(r)) > 1e-6 * max(1.0, r):
        raise ConfigError(f"simulate_in_chunks: chunk_s={chunk_s!r} must be a whole number of controller periods "
                          f"(Ts = {loop.period!r} s): a stop between samples would split an integrator step")


def simulate_in_chunks(loop, duration: float, sim=None, *, chunk_s: float = 60.0, transient_s: float = 0.0,
                       progress: bool = False, desc: str = "simulating", x0=None, q0=None, v0=None,
                       on_chunk=None) -> LongRun:
    """Simulates ``loop`` for ``duration`` s in chunks of ``chunk_s`` s, reducing each chunk's
    logs to a :class:`ChunkStats` and clearing them (module docstring).

    Args:
        loop: a :class:`~dnnism_drake.loops.Loop` with full logs (e.g. from
            :func:`~dnnism_drake.loops.build_panda_dnn_ism`); one with a Meshcat replay is
            refused (the recorded frames grow with the duration).
        duration: simulated time [s].
        sim: the :class:`~dnnism_drake.loops.SimulationConfig` (default one).
        chunk_s: simulated seconds per chunk (a whole number of controller periods; the last
            chunk may be shorter).
        transient_s: ``max_norm_sigma_after_transient`` counts the samples t_k >= this [s].
        progress: one progress bar (stderr) in simulated seconds over the whole run.
        desc: the bar's label.
        x0, q0, v0: the initial plant state (:func:`~dnnism_drake.loops.initial_state`).
        on_chunk: ``on_chunk(stats, root_context)`` called after each chunk (after its logs
            are cleared), e.g. to write partial results; it may change the context.

    Returns:
        the :class:`LongRun`.

    Raises:
        ConfigError: a bad ``duration``/``chunk_s``, or a loop with a replay.
    """
    from dnnism_drake.errors import SimulationError
    from dnnism_drake.loops.simulation import make_simulator

    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ConfigError(f"simulate_in_chunks: duration={duration!r} must be finite and > 0 [s]")
    _check_chunk(loop, chunk_s)
    if loop.replay is not None:
        raise ConfigError("simulate_in_chunks: the loop records a Meshcat replay (its frames grow with the "
                          "duration); build it without replay_period")
    simulator = make_simulator(loop, sim, x0=x0, q0=q0, v0=v0)
    ctx = simulator.get_mutable_context()
    n_chunks = max(1, int(math.ceil(duration / chunk_s - 1e-9)))
    bar = _ProgressBar(simulator, duration, desc) if progress else None
    chunks, failure = [], None
    t_wall0 = time.perf_counter()
    try:
        for i in range(n_chunks):
            t_a = ctx.get_time()
            # the boundary ON the sample grid, as Drake computes periodic event times (n * Ts)
            t_b = min(duration, round((i + 1) * chunk_s / loop.period) * loop.period)
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                if i == 0:
                    simulator.Initialize()
                simulator.AdvanceTo(t_b)
            except (SimulationError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as err:
                failure = f"{type(err).__name__}: {err}"
                if not isinstance(err, SimulationError):
                    failure += f" (stopped at t = {ctx.get_time():.6g} s)"
            w1 = time.perf_counter()
            st = chunk_statistics(loop, ctx, transient_s=transient_s)
            nonfinite = st.pop("nonfinite")
            clear_logs(loop, ctx)
            now, peak = rss_mb()
            stats = ChunkStats(index=i, t_start=t_a, t_end=ctx.get_time(), rss_mb=now, rss_peak_mb=peak,
                               advance_wall_s=w1 - w0, wall_s=time.perf_counter() - w0,
                               cpu_s=time.process_time() - c0, **st)
            chunks.append(stats)
            if failure is None and nonfinite is not None:
                failure = f"NonFinite: a NaN/inf in {nonfinite}"
            if failure is not None:
                break
            if on_chunk is not None:
                on_chunk(stats, ctx)
    finally:
        if bar is not None:
            bar.close()
    return LongRun(chunks=chunks, t_end=ctx.get_time(), failure=failure, wall_time_s=time.perf_counter() - t_wall0,
                   x_end=loop.state(ctx), duration=float(duration))


class _ProgressBar:
    """One tqdm bar in simulated seconds over several ``AdvanceTo`` calls, driven by a
    simulator monitor (as :func:`~dnnism_drake.experiments.advance_with_progress`; stderr)."""

    def __init__(self, simulator, total: float, desc: str, updates: int = 500):
        from pydrake.systems.framework import EventStatus
        from tqdm import tqdm

        self.simulator = simulator
        self.bar = tqdm(total=round(total, 6), desc=desc, unit="sim s", file=sys.stderr,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim s "
                                   "[{elapsed}<{remaining}]", mininterval=0.5)
        step = total / max(int(updates), 1)
        shown = [0.0, step]

        def monitor(root_context):
            t = root_context.get_time()
            if t >= shown[1]:
                self.bar.update(t - shown[0])
                shown[0], shown[1] = t, t + step
            return EventStatus.Succeeded()

        self.shown = shown
        self.previous = simulator.get_monitor()
        simulator.set_monitor(monitor)

    def close(self) -> None:
        t = self.simulator.get_context().get_time()
        self.bar.update(max(0.0, t - self.shown[0]))
        if self.previous is None:
            self.simulator.clear_monitor()
        else:
            self.simulator.set_monitor(self.previous)
        self.bar.close()
