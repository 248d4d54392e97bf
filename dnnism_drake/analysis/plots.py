"""Small helpers for dissertation-like figures, shared by every experiment.

One style (:data:`STYLE`): thin lines, light grid, labelled axes "name [unit]", the time axis
shared across stacked panels, windows of interest shaded. The helpers build
:class:`matplotlib.figure.Figure` objects directly (no pyplot state, no GUI backend needed);
save them with :meth:`dnnism_drake.experiments.Results.save_figure`. In a notebook, a returned
figure displays as usual.

Typical use::

    fig, axes = figure_grid(2)
    plot_series(axes[0], t, sigma, label="ρ = 0.5")
    label_axes(axes[0], "σ", "-")
    shade_window(axes[0], 6.0, 20.0)
    label_axes(axes[1], "x_1", "-", xlabel=True)
"""

from __future__ import annotations

import contextlib

import numpy as np

#: matplotlib rcParams of every figure of the project.
STYLE: dict = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "lines.linewidth": 1.0,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "figure.dpi": 110,
    "savefig.dpi": 110,
}

#: colours cycled over the curves of one panel (colour-blind friendly).
COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442")


@contextlib.contextmanager
def style():
    """Context manager applying :data:`STYLE` (for code that uses pyplot directly)."""
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def axis_label(name: str, unit: str | None = None) -> str:
    """"name [unit]"; dimensionless quantities pass ``unit="-"`` or None (no brackets)."""
    if unit in (None, ""):
        return name
    return f"{name} [{unit}]"


def figure_grid(nrows: int = 1, ncols: int = 1, *, sharex: bool = True, width: float = 6.4,
                row_height: float = 1.9, title: str | None = None):
    """A figure with an ``nrows`` x ``ncols`` grid of axes in the project style.

    Returns ``(fig, axes)`` with ``axes`` a flat list (row-major). The x axis is shared by
    default (time series stacked like the dissertation's figures).
    """
    import matplotlib
    from matplotlib.figure import Figure

    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(width, max(1.6, row_height * nrows + (0.3 if title else 0.0))),
                     layout="constrained")
        axs = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
        if title:
            fig.suptitle(title, fontsize=STYLE["axes.titlesize"] + 1)
    axes = [ax for row in axs for ax in row]
    for ax in axes:
        _apply_style(ax)
    return fig, axes


def _apply_style(ax) -> None:
    # Explicit settings: rcParams are read lazily (at draw time), so an rc_context around the
    # creation alone would not stick.
    ax.set_prop_cycle(color=list(COLORS))
    ax.tick_params(labelsize=STYLE["xtick.labelsize"])
    ax.grid(True, alpha=STYLE["grid.alpha"], linewidth=STYLE["grid.linewidth"])
    ax.spines["top"].set_visible(False)
    ax.spines["right"].set_visible(False)
    ax.xaxis.label.set_fontsize(STYLE["axes.labelsize"])
    ax.yaxis.label.set_fontsize(STYLE["axes.labelsize"])


def label_axes(ax, name: str, unit: str | None = None, *, xlabel: bool | str = False,
               time_unit: str = "s") -> None:
    """Labels the y axis "name [unit]"; with ``xlabel`` also the x axis (``True`` means "t [s]")."""
    ax.set_ylabel(axis_label(name, unit), fontsize=STYLE["axes.labelsize"])
    if xlabel:
        ax.set_xlabel(xlabel if isinstance(xlabel, str) else axis_label("t", time_unit),
                      fontsize=STYLE["axes.labelsize"])


def plot_series(ax, t, y, *, label=None, labels=None, **kwargs):
    """Plots one signal against time; a vector signal (time along axis 0) gives one line per
    component, labelled by ``labels`` (or ``label_i``)."""
    kwargs.setdefault("lw", STYLE["lines.linewidth"])
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim == 2 and y.shape[0] != t.size and y.shape[1] == t.size:
        y = y.T
    if y.ndim == 1:
        return ax.plot(t, y, label=label, **kwargs)
    lines = []
    for i in range(y.shape[1]):
        lab = labels[i] if labels is not None else (f"{label}_{i + 1}" if label else None)
        lines += ax.plot(t, y[:, i], label=lab, **kwargs)
    return lines


def shade_window(ax, t0: float, t1: float, *, label: str | None = None, color: str = "0.85"):
    """Shades the time window [t0, t1] (e.g. the window a metric is computed on)."""
    return ax.axvspan(t0, t1, color=color, alpha=0.5, lw=0, label=label, zorder=0)


def reference_line(ax, value: float, *, label: str | None = None, **kwargs):
    """A dashed horizontal line (a set point, a bound)."""
    kw = dict(color="0.3", ls="--", lw=0.8)
    kw.update(kwargs)
    return ax.axhline(value, label=label, **kw)


def band(ax, t, lo, hi, *, label: str | None = None, color: str = "0.6", alpha: float = 0.25):
    """Shades lo(t) <= y <= hi(t) (scalars broadcast), e.g. a constraint set or a tolerance."""
    t = np.asarray(t, dtype=float)
    return ax.fill_between(t, np.broadcast_to(lo, t.shape), np.broadcast_to(hi, t.shape),
                           color=color, alpha=alpha, lw=0, label=label)


def finish(fig, axes, *, legend: bool | str = True, xlim=None):
    """Adds legends to the axes that have labelled artists and sets a common x range.

    ``legend``: True (every labelled axes), ``"first"`` (only the first axes, for panels that
    share their curves' labels) or False.
    """
    for i, ax in enumerate(axes):
        if xlim is not None:
            ax.set_xlim(*xlim)
        if legend is True or (legend == "first" and i == 0):
            handles, labels = ax.get_legend_handles_labels()
            if any(lab and not lab.startswith("_") for lab in labels):
                ax.legend(loc="best", fontsize=STYLE["legend.fontsize"], frameon=False)
    return fig


def time_series_grid(t, panels: list[dict], *, title: str | None = None, shade=None,
                     xlim=None, legend: bool | str = True, width: float = 6.4,
                     row_height: float = 1.9):
    """A column of time-series panels sharing the time axis.

    Args:
        t: sample times (shared by every series unless a series gives its own ``t``).
        panels: one dict per panel: ``name`` and ``unit`` for the y label, ``series`` a list
            of dicts ``{"y": array, "label": str, "t": optional times, **line kwargs}``,
            optional ``ref`` (a value or list of values drawn dashed) and ``ylim``.
        title: figure title.
        shade: an optional (t0, t1) window shaded on every panel.
        xlim: x range (default: the data).
        legend: as in :func:`finish`.
    Returns:
        The figure.
    """
    fig, axes = figure_grid(len(panels), 1, width=width, row_height=row_height, title=title)
    for i, (ax, panel) in enumerate(zip(axes, panels)):
        for s in panel.get("series", []):
            s = dict(s)
            y = s.pop("y")
            ts = s.pop("t", t)
            plot_series(ax, ts, y, **s)
        refs = panel.get("ref")
        if refs is not None:
            for r in np.atleast_1d(refs):
                reference_line(ax, float(r))
        if shade is not None:
            shade_window(ax, *shade)
        if panel.get("ylim") is not None:
            ax.set_ylim(*panel["ylim"])
        label_axes(ax, panel.get("name", ""), panel.get("unit"), xlabel=(i == len(panels) - 1))
    return finish(fig, axes, xlim=xlim, legend=legend)
