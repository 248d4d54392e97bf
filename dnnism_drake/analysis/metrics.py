"""Figures of merit as pure functions of logged arrays (numpy only; never imports pydrake).

Conventions:

* ``t`` is a 1-D array of sample times, non-decreasing.
* ``y`` is an array whose FIRST axis is time (``y.shape[0] == t.size``): a scalar signal is
  ``(N,)``, a vector signal ``(N, k)``. Drake's ``VectorLog.data()`` is ``(k, N)``; pass its
  transpose (or use :func:`as_time_major`).
* Windows are closed intervals ``t0 <= t <= t1``. A window with no sample gives NaN (written as
  ``null`` in ``metrics.json``), never an exception, so a short ``--duration`` still produces a
  complete metrics file. :func:`clip_window` clips a window to the simulated span.
"""

from __future__ import annotations

import math

import numpy as np


def as_time_major(t, y) -> tuple[np.ndarray, np.ndarray]:
    """Returns (t, y) with y's first axis matching t (transposes a Drake ``(k, N)`` log)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        if y.size != t.size:
            raise ValueError(f"as_time_major: y has {y.size} samples; t has {t.size}")
        return t, y
    if y.shape[0] == t.size:
        return t, y
    if y.ndim == 2 and y.shape[1] == t.size:
        return t, y.T
    raise ValueError(f"as_time_major: y has shape {y.shape}; no axis matches t's {t.size} samples")


def window_mask(t, t0: float, t1: float) -> np.ndarray:
    """Boolean mask of the samples with t0 <= t <= t1."""
    t = np.asarray(t, dtype=float)
    return (t >= t0) & (t <= t1)


def window(t, y, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """The samples (t_w, y_w) of ``y`` with t0 <= t <= t1 (time along y's first axis)."""
    t, y = as_time_major(t, y)
    m = window_mask(t, t0, t1)
    return t[m], y[m]


def clip_window(t0: float, t1: float, t_end: float, t_start: float = 0.0) -> tuple[float, float]:
    """The window [t0, t1] clipped to the simulated span [t_start, t_end]."""
    return max(float(t0), float(t_start)), min(float(t1), float(t_end))


def window_suffix(window) -> str:
    """The metric-name suffix of a window: [6, 20] -> "6_20", [0.2, 0.4] -> "0p2_0p4"."""
    return f"{window[0]:g}_{window[1]:g}".replace(".", "p")


def row_norms(y) -> np.ndarray:
    """Euclidean norm of each sample (row) of a time-major array; |y| for a 1-D signal."""
    y = np.asarray(y, dtype=float)
    return np.abs(y) if y.ndim == 1 else np.sqrt(np.sum(y.reshape(y.shape[0], -1) ** 2, axis=1))


def reported_in_window(metric, t, y, t0: float, t1: float | None = None, *, t_end: float):
    """``metric(t, y, t0, t1)`` for a run that ended at ``t_end`` (t1 None = to the end), or
    None when the run does not cover the window or the value is not finite: the form
    ``metrics.json`` uses (JSON has no NaN, and a window outside a short run is undefined)."""
    stop = t_end if t1 is None else t1
    if not (t_end + 1e-9 >= stop and stop > t0):
        return None
    v = metric(t, y, t0, stop)
    return None if v is None or not np.isfinite(v) else float(v)


def max_abs_in_window(t, y, t0: float, t1: float) -> float:
    """max |y_i(t)| over every component and every sample in [t0, t1] (NaN if empty)."""
    _, yw = window(t, y, t0, t1)
    return float(np.max(np.abs(yw))) if yw.size else math.nan


def max_norm_in_window(t, y, t0: float, t1: float) -> float:
    """max_t ||y(t)|| (Euclidean norm of each sample) over [t0, t1] (NaN if empty)."""
    _, yw = window(t, y, t0, t1)
    return float(np.max(row_norms(yw))) if yw.shape[0] else math.nan


def rms_norm_in_window(t, y, t0: float, t1: float) -> float:
    """sqrt(mean_t ||y(t)||²) over the samples in [t0, t1] (NaN if empty)."""
    _, yw = window(t, y, t0, t1)
    return float(np.sqrt(np.mean(row_norms(yw) ** 2))) if yw.shape[0] else math.nan


def mean_in_window(t, y, t0: float, t1: float):
    """Sample mean over [t0, t1]: a float for a scalar signal, an array per component
    otherwise (NaN if empty)."""
    _, yw = window(t, y, t0, t1)
    if yw.shape[0] == 0:
        return math.nan if yw.ndim == 1 else np.full(yw.shape[1:], math.nan)
    m = np.mean(yw, axis=0)
    return float(m) if np.ndim(m) == 0 else m


def first_time(t, condition, *, hold: float = 0.0, t_min: float = -math.inf) -> float:
    """The first sample time t_k >= ``t_min`` at which ``condition`` holds and keeps holding
    for at least ``hold`` seconds (every sample in [t_k, t_k + hold] true). NaN if never.

    Args:
        t: sample times.
        condition: boolean array, one entry per sample (e.g. ``np.abs(sigma) < 1e-3``).
        hold: dwell time [s]; 0 returns the first sample where it holds.
        t_min: ignore samples before this time (arming).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    c = np.asarray(condition, dtype=bool).reshape(-1)
    if c.size != t.size:
        raise ValueError(f"first_time: condition has {c.size} entries; t has {t.size}")
    c = c & (t >= t_min)
    idx = np.flatnonzero(c)
    if idx.size == 0:
        return math.nan
    if hold <= 0:
        return float(t[idx[0]])
    # start of each run of consecutive true samples, and the time the run lasts until
    breaks = np.flatnonzero(np.diff(idx) != 1)
    starts = np.concatenate(([idx[0]], idx[breaks + 1]))
    ends = np.concatenate((idx[breaks], [idx[-1]]))
    for s, e in zip(starts, ends):
        last_true_time = t[e]
        if last_true_time - t[s] >= hold - 1e-12:
            return float(t[s])
    return math.nan


def true_intervals(t, condition) -> list[tuple[float, float]]:
    """The maximal runs of consecutive samples where ``condition`` holds, as ``[t_start, t_end)``:
    ``t_start`` = the run's first sample, ``t_end`` = the first sample after it (NaN if the run
    lasts to the end of the log)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    c = np.asarray(condition, dtype=bool).reshape(-1)
    if c.size != t.size:
        raise ValueError(f"true_intervals: condition has {c.size} entries; t has {t.size}")
    edges = np.diff(np.concatenate(([0], c.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(t[i]), float(t[j]) if j < t.size else math.nan) for i, j in zip(starts, stops)]


def settling_time(t, y, target, tol: float) -> float:
    """The first time after which ||y(t) − target|| <= tol for every later sample (NaN if the
    last sample is outside the band)."""
    t, y = as_time_major(t, y)
    err = row_norms(y - np.asarray(target, dtype=float))
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        return float(t[0]) if t.size else math.nan
    k = outside[-1]
    return float(t[k + 1]) if k + 1 < t.size else math.nan


def fraction_in_window(t, condition, t0: float, t1: float) -> float:
    """The fraction of samples in [t0, t1] where ``condition`` holds (NaN if empty)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    c = np.asarray(condition, dtype=bool).reshape(-1)
    m = window_mask(t, t0, t1)
    return float(np.mean(c[m])) if np.any(m) else math.nan


def total_variation(y) -> float:
    """Σ_k ||y_{k+1} − y_k||_1: the total variation of a sampled signal (time along axis 0)."""
    y = np.asarray(y, dtype=float)
    if y.shape[0] < 2:
        return 0.0
    return float(np.sum(np.abs(np.diff(y, axis=0))))


def chattering_index(t, u, t0: float | None = None, t1: float | None = None) -> float:
    """Total variation of u over [t0, t1] divided by the window's length [units of u per s].

    For a relay ±ρ switching every sample of period Ts this is 2ρ/Ts; for a smooth u it is
    the mean |u̇|. Defaults to the whole log. NaN if the window has fewer than two samples.
    """
    t, u = as_time_major(t, u)
    t0 = t[0] if t0 is None else t0
    t1 = t[-1] if t1 is None else t1
    tw, uw = window(t, u, t0, t1)
    if tw.size < 2 or tw[-1] <= tw[0]:
        return math.nan
    return total_variation(uw) / float(tw[-1] - tw[0])


def switching_rate(t, u, t0: float | None = None, t1: float | None = None) -> float:
    """Sign changes of a scalar u per second over [t0, t1] (NaN if fewer than two samples)."""
    t, u = as_time_major(t, u)
    t0 = t[0] if t0 is None else t0
    t1 = t[-1] if t1 is None else t1
    tw, uw = window(t, u, t0, t1)
    if tw.size < 2 or tw[-1] <= tw[0]:
        return math.nan
    s = np.sign(uw.reshape(uw.shape[0], -1))
    flips = np.sum((s[1:] * s[:-1]) < 0)
    return float(flips) / float(tw[-1] - tw[0])


# ----------------------------------------------------------------------------- metrics.json windows
# The form of a figure in ``metrics.json``: the window [start, stop] (stop None = to the end
# of the run) of a run of ``duration`` s, or None when the run does not reach the window's
# end (a shortened run) -- see :func:`reported_in_window`. An open window ("after 2 s") is
# reported once the run passes its start.
def window_max_norm(t, y, start: float, stop: float | None = None, *, duration: float):
    """max_t ||y(t)|| over [start, stop]; None if the run (``duration`` s) does not cover it."""
    return reported_in_window(max_norm_in_window, t, y, start, stop, t_end=duration)


def window_rms_norm(t, y, start: float, stop: float | None = None, *, duration: float):
    """sqrt(mean_t ||y(t)||²) over [start, stop]; None if not covered."""
    return reported_in_window(rms_norm_in_window, t, y, start, stop, t_end=duration)


def window_mean(t, y, start: float, stop: float | None = None, *, duration: float):
    """Mean of a scalar signal over [start, stop]; None if not covered."""
    return reported_in_window(mean_in_window, t, y, start, stop, t_end=duration)


def window_max_abs(t, y, start: float, stop: float | None = None, *, duration: float):
    """max |y_i(t)| over [start, stop]; None if not covered."""
    return reported_in_window(max_abs_in_window, t, y, start, stop, t_end=duration)
