# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Robustness maps: sweeps of the DNN-ISM against its baselines
#
# A single run shows that a controller works once. Robustness is a map: the same run over unknown
# payloads, disturbance levels, initial weights. This notebook runs a small sweep with the library's
# Python API (`dnnism_drake.experiments.sweep.run_sweep`, the same as `dnnism-drake sweep`), loads its
# table into pandas and draws the heatmaps of `dnnism_drake.analysis.sweep_maps`.
#
# | section | what | API |
# |---|---|---|
# | 1 | the Panda of §5.5.2 with an unknown payload x a disturbance scale, DNN-ISM vs computed torque | `run_sweep("panda-tracking", grid, ...)` |
# | 2 | the table in pandas, one row per cell | `pandas.read_csv(result.table)` |
# | 3 | heatmaps, failing points crossed | `grid_map`, `fail_map`, `plot_heatmap` |
# | 4 | resume: the same sweep again computes nothing | `run_sweep(...)` on the same folder |
#
# The full maps (4 payloads x 4 scales, 5 weight seeds, three controllers; and the Duffing map over
# η_d x the disturbance amplitude x the initial state) are the experiments `dnnism-drake run
# panda-robustness` and `dnnism-drake run duffing-robustness`. The same sweep on a Ray cluster is one
# flag: `dnnism-drake sweep panda-tracking --grid payload_mass=0,1,2,3 --backend ray --address ray://HEAD:10001`.
#
# With `DNNISM_TEST_MODE=1` (the test suite) each cell is 3 s (error window [2, 3] s); otherwise 15 s
# (window [5, 15] s, as A3 of §5.5.2).
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `robustness.ipynb`: edit either, then `jupytext --sync notebooks/robustness.py`.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from dnnism_drake.analysis.sweep_maps import fail_map, grid_map, plot_heatmap
from dnnism_drake.experiments.sweep import run_sweep

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T = 3.0 if TEST else 15.0             # simulated seconds per cell (§5.5.2: 15 s)
WINDOW = 2.0 if TEST else 5.0         # start of the error window [s] (A3: 5 s)
FAIL = 1e-2                           # a cell fails above max ||q - q*|| = 1e-2 rad in the window (A3)
OUT = Path(tempfile.mkdtemp(prefix="robustness_"))
rob = {"test_mode": TEST}             # the figures this notebook computes (summary at the end)
print("test mode" if TEST else "full length", "- results in", OUT)

# %% [markdown]
# ## 1. A sweep: unknown payload x disturbance scale, two controllers
#
# The cell is the experiment `panda-tracking`: the §5.5.2 reference q*(t) and disturbance h(t)
# (times `disturbance.scale`) on the Panda station carrying `payload_mass` kg at the flange, which no
# controller knows. `controller_kind` picks the DNN-ISM (no model; its weights start from
# `controller.seed`) or computed torque (Drake's `InverseDynamicsController` on the nominal model,
# the same nominal error dynamics Kp = Kd = 5). Each (payload, scale, controller) is one run with its
# own results folder; the grid is the product of the `grid` values.

# %%
GRID = {"payload_mass": [0.0, 3.0], "disturbance.scale": [1.0, 3.0]}
sweeps = {}
for kind in ("dnn_ism", "computed_torque"):
    sweeps[kind] = run_sweep("panda-tracking", GRID, seeds=1, duration=T,
                             overrides=[f"controller_kind={kind}", f"window_start={WINDOW}"],
                             out=OUT / kind, workers=2, cell_files="metrics", progress=False)
    s = sweeps[kind]
    print(f"{kind:16s} {len(s.rows)} cells, {s.computed} run, {len(s.failed)} failed, {s.wall_time_s:.0f} s")
rob["n_cells"] = sum(len(s.rows) for s in sweeps.values())
rob["status"] = sorted({r["status"] for s in sweeps.values() for r in s.rows})

# %% [markdown]
# ## 2. The table in pandas
#
# `results.csv` has one row per cell: the cell index, the seed, the grid values, the status
# (`ok`, `diverged`, `failed`) and error, then every scalar of the cell's `metrics.json`.
# Machine-dependent figures (wall times) are in `timing.csv`, so that the same sweep gives the same
# table on any machine and with any number of workers.

# %%
frames = []
for kind, s in sweeps.items():
    df = pd.read_csv(s.table)
    df["controller"] = kind
    frames.append(df)
table = pd.concat(frames, ignore_index=True)
cols = ["controller", "payload_mass", "disturbance.scale", "seed", "status", "rms_q_err", "max_q_err",
        "max_norm_sigma", "max_abs_tau"]
print(table[cols].to_string(index=False))
rob["numeric_columns"] = all(pd.api.types.is_float_dtype(table[c]) for c in ("rms_q_err", "max_q_err",
                                                                               "payload_mass", "disturbance.scale"))
pivot = table.pivot_table(index=["controller", "disturbance.scale"], columns="payload_mass", values="rms_q_err")
print("\nRMS ||q - q*|| [rad] in the window:\n", pivot)
rob["rms"] = {kind: {f"{p:g}kg_x{sc:g}": float(pivot.loc[(kind, sc), p])
                     for sc in GRID["disturbance.scale"] for p in GRID["payload_mass"]} for kind in sweeps}

# %% [markdown]
# Both start at rest on q*(0) while q̇*(0) ≠ 0, so the first seconds are the nominal error dynamics
# ë + 5ė + 5e = 0 from e(0) = 0, ė(0) = q̇*(0): ||e(t)|| = ||q̇*(0)|| |e^{r1 t} − e^{r2 t}| / (r1 − r2),
# r1,2 = (−5 ± √5)/2. An integral sliding mode keeps exactly that closed loop from t0 whatever
# matched perturbation acts: the DNN-ISM's RMS error in the window is this nominal figure at every
# point of the grid, while computed torque's grows with the payload and the disturbance.

# %%
from dnnism_drake.plants.panda.references import PandaSimReferenceConfig

r1, r2 = (-5 + np.sqrt(5)) / 2, (-5 - np.sqrt(5)) / 2
v0 = np.linalg.norm(PandaSimReferenceConfig().trajectory().derivative(0.0))
tw = np.linspace(WINDOW, T, 20001)
nominal = v0 * np.abs(np.exp(r1 * tw) - np.exp(r2 * tw)) / (r1 - r2)
rob["nominal_rms"] = float(np.sqrt(np.mean(nominal ** 2)))
print(f"nominal error dynamics: RMS ||e|| on [{WINDOW:g}, {T:g}] s = {rob['nominal_rms']:.4g} rad")

# %% [markdown]
# ## 3. Heatmaps
#
# `grid_map` reduces each (payload, scale) point over the seeds (the median), `fail_map` gives the
# fraction of failing cells per point, and `plot_heatmap` draws the map with the failing points
# crossed. Computed torque has no disturbance rejection: its error grows with the payload its model
# does not carry and with the disturbance. The DNN-ISM's sliding mode rejects both (matched
# perturbations).

# %%
def failed(row):
    return row["status"] != "ok" or not (float(row["max_q_err"]) <= FAIL)


fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
for ax, (kind, s) in zip(axes, sweeps.items()):
    xs, ys, F = fail_map(s.rows, "payload_mass", "disturbance.scale", failed)
    _, _, Z = grid_map(s.rows, "payload_mass", "disturbance.scale", "rms_q_err")
    plot_heatmap(ax, xs, ys, Z, fail=F, title=f"{kind}: RMS ||q − q*|| [rad]", xlabel="payload [kg]",
                 ylabel="disturbance scale")
    rob[f"fail_fraction_{kind}"] = F.tolist()
plt.show()

# %% [markdown]
# ## 4. Resume
#
# A cell's folder holds `cell.json` once it has finished, and its name carries a hash of the cell's
# resolved config. The same sweep on the same folder finds every cell done and recomputes nothing
# (an interrupted sweep re-run with the same command picks up where it stopped); the table is the
# same, byte for byte.

# %%
again = run_sweep("panda-tracking", GRID, seeds=1, duration=T,
                  overrides=["controller_kind=dnn_ism", f"window_start={WINDOW}"],
                  out=OUT / "dnn_ism", workers=2, cell_files="metrics", progress=False)
rob["resumed_computed"] = again.computed
rob["resumed_same_table"] = again.table.read_bytes() == sweeps["dnn_ism"].table.read_bytes()
print(f"re-run: {again.computed} computed, {again.reused} reused, same table: {rob['resumed_same_table']}")

# %% [markdown]
# ## Summary
#
# The figures computed above (the test suite runs this notebook in test mode and checks them).

# %%
for k, v in rob.items():
    print(f"{k:22s} {v}")
