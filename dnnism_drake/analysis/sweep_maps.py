"""Robustness maps from a sweep's table: values on a 2-D grid, failure fractions, heatmaps.

A sweep (:func:`dnnism_drake.experiments.sweep.run_sweep`) gives one row per cell (a dict, or
a row of ``results.csv`` read back with :mod:`csv` or pandas). :func:`grid_map` reduces the rows
of each (x, y) grid point over the remaining axes (the seeds) to one number; :func:`fail_map`
gives the fraction of failing rows per point; :func:`plot_heatmap` draws either, with the
failing points marked. The grid values are sorted numerically.
"""

from __future__ import annotations

import math

import numpy as np

REDUCERS = {"median": np.median, "mean": np.mean, "max": np.max, "min": np.min}


def _num(v) -> float:
    """A table value as a float: None, "" and non-numbers are nan."""
    if v is None or isinstance(v, bool):
        return float(v) if isinstance(v, bool) else math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def row_within(row: dict, bounds: dict) -> bool:
    """True if the cell ran to the end (``status`` ok, not ``diverged``) and every column of
    ``bounds`` is at most its bound (a missing or non-numeric value is not within): the usual
    "this cell passes" of a robustness map."""
    if row.get("status") != "ok" or row.get("diverged") in (True, "True"):
        return False
    return all(_num(row.get(k)) <= b for k, b in bounds.items())


def grid_axes(rows, x: str, y: str) -> tuple[list, list]:
    """The sorted distinct values of columns ``x`` and ``y``."""
    xs = sorted({_num(r[x]) for r in rows})
    ys = sorted({_num(r[y]) for r in rows})
    return xs, ys


def grid_map(rows, x: str, y: str, value: str, *, reduce: str = "median") -> tuple[list, list, np.ndarray]:
    """``(xs, ys, Z)`` with ``Z[i, j]`` = ``reduce`` of column ``value`` over the rows with
    ``y = ys[i]``, ``x = xs[j]`` (missing or non-finite values are left out; a point with none
    is nan)."""
    if reduce not in REDUCERS:
        raise ValueError(f"grid_map: reduce={reduce!r}; allowed: {', '.join(REDUCERS)}")
    xs, ys = grid_axes(rows, x, y)
    buckets: dict = {}
    for r in rows:
        v = _num(r.get(value))
        key = (_num(r[y]), _num(r[x]))
        buckets.setdefault(key, [])
        if math.isfinite(v):
            buckets[key].append(v)
    Z = np.full((len(ys), len(xs)), np.nan)
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            vals = buckets.get((yv, xv), [])
            if vals:
                Z[i, j] = float(REDUCERS[reduce](vals))
    return xs, ys, Z


def fail_map(rows, x: str, y: str, failed) -> tuple[list, list, np.ndarray]:
    """``(xs, ys, F)``: the fraction of rows at each point for which ``failed(row)`` is true
    (nan where the point has no row)."""
    xs, ys = grid_axes(rows, x, y)
    count = np.zeros((len(ys), len(xs)))
    bad = np.zeros((len(ys), len(xs)))
    ix = {v: j for j, v in enumerate(xs)}
    iy = {v: i for i, v in enumerate(ys)}
    for r in rows:
        i, j = iy[_num(r[y])], ix[_num(r[x])]
        count[i, j] += 1
        bad[i, j] += bool(failed(r))
    with np.errstate(invalid="ignore", divide="ignore"):
        return xs, ys, np.where(count > 0, bad / np.maximum(count, 1), np.nan)


def plot_heatmap(ax, xs, ys, Z, *, log: bool = True, fail=None, xlabel: str = "", ylabel: str = "",
                 title: str = "", cbar_label: str = "", vmin=None, vmax=None, annotate: bool = True):
    """Draws ``Z`` (rows: ``ys``, columns: ``xs``) as a heatmap on ``ax``; ``fail`` (same shape,
    fractions in [0, 1]) marks each failing point with a cross and its fraction. Returns the
    image."""
    import matplotlib.colors as mcolors

    Zp = np.where(np.isfinite(Z), Z, np.nan)
    norm = None
    finite = Zp[np.isfinite(Zp) & (Zp > 0)] if log else Zp[np.isfinite(Zp)]
    if log and finite.size:
        norm = mcolors.LogNorm(vmin=vmin or float(finite.min()), vmax=vmax or float(finite.max()))
    im = ax.imshow(Zp, origin="lower", aspect="auto", cmap="viridis", norm=norm,
                   vmin=None if norm else vmin, vmax=None if norm else vmax)
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    if annotate:
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(Zp[i, j]):
                    ax.text(j, i, f"{Zp[i, j]:.2g}", ha="center", va="center", fontsize=6, color="w")
    if fail is not None:
        for i in range(len(ys)):
            for j in range(len(xs)):
                f = fail[i, j]
                if np.isfinite(f) and f > 0:
                    ax.plot(j, i, marker="x", color="r", ms=14, mew=2)
                    if f < 1:
                        ax.text(j, i - 0.32, f"{f:.0%}", ha="center", va="center", fontsize=6, color="r")
    cb = ax.figure.colorbar(im, ax=ax)
    if cbar_label:
        cb.set_label(cbar_label, fontsize=8)
    return im


def failure_frontier(xs, ys, F) -> dict:
    """For each y: the smallest x at which any row fails (None: none fails), as
    ``{y: x_min_failing}``; how "where it fails" reads along the x axis."""
    out = {}
    for i, yv in enumerate(ys):
        failing = [xs[j] for j in range(len(xs)) if np.isfinite(F[i, j]) and F[i, j] > 0]
        out[yv] = min(failing) if failing else None
    return out
