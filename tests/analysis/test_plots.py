"""Plot helpers (dnnism_drake.analysis.plots) draw and save without a display."""

import numpy as np

from dnnism_drake.analysis import plots as P
from dnnism_drake.experiments import Results


def test_time_series_grid_with_shading_units_and_refs(tmp_path):
    t = np.linspace(0, 10, 501)
    fig = P.time_series_grid(t, [
        {"name": "q", "unit": "rad", "ref": [1.0, -1.0], "series": [{"y": np.sin(t), "label": "a"},
                                                                     {"y": np.cos(t), "label": "b", "ls": "--"}]},
        {"name": "τ", "unit": "N m", "series": [{"y": np.stack([t, -t], axis=1), "labels": ["τ1", "τ2"]}],
         "ylim": (-12, 12)},
        {"name": "σ", "series": [{"y": t[::2], "t": t[::2]}]},
    ], title="demo", shade=(2.0, 4.0), xlim=(0, 10))
    axes = fig.get_axes()
    assert len(axes) == 3
    assert axes[0].get_ylabel() == "q [rad]" and axes[1].get_ylabel() == "τ [N m]" and axes[2].get_ylabel() == "σ"
    assert axes[2].get_xlabel() == "t [s]" and axes[0].get_xlabel() == ""
    assert axes[1].get_ylim() == (-12, 12) and axes[0].get_xlim() == (0, 10)
    assert len(axes[0].get_lines()) == 4 and axes[0].get_legend() is not None  # 2 curves + 2 refs
    assert len(axes[1].get_lines()) == 2
    assert all(len(ax.patches) >= 1 for ax in axes)  # the shaded window
    res = Results(tmp_path)
    p = res.save_figure(fig, "grid")
    assert p.stat().st_size > 5000


def test_figure_grid_and_helpers():
    fig, axes = P.figure_grid(2, 2, sharex=False)
    assert len(axes) == 4
    P.plot_series(axes[0], [0, 1, 2], [1, 2, 3], label="x")
    P.band(axes[1], [0, 1, 2], -1.0, 1.0, label="tolerance")
    P.reference_line(axes[2], 0.5, label="x*")
    P.label_axes(axes[3], "u", "N", xlabel=True)
    assert axes[3].get_ylabel() == "u [N]" and axes[3].get_xlabel() == "t [s]"
    P.finish(fig, axes)
    assert axes[0].get_legend() is not None and axes[3].get_legend() is None
    assert P.axis_label("x", "-") == "x [-]" and P.axis_label("x") == "x"
    with P.style():
        import matplotlib

        assert matplotlib.rcParams["axes.grid"] is True


def test_legend_only_on_the_first_panel():
    t = np.linspace(0, 1, 11)
    panels = [{"name": n, "series": [{"y": t, "label": "a"}, {"y": -t, "label": "b"}]} for n in ("x", "y")]
    fig = P.time_series_grid(t, panels, legend="first")
    a, b = fig.get_axes()
    assert a.get_legend() is not None and b.get_legend() is None
