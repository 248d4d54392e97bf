"""Sweep throughput with 1 and 2 workers, local process pool and Ray (issue 14; target: the
efficiency, throughput with 2 workers / (2 x throughput with 1), >= 90 % on this 2-core machine).

Run: python benchmarks/bench_sweep.py [--cells 12] [--duration 6] [--reps 2] [--backends local,ray]

The cells: ``duffing-dnn-ism`` for ``--duration`` s (60,000 controller steps at 1e-4 s for 6 s),
``plant.eta_d`` over ``--cells`` distinct values, ``cell_files=metrics``. Each (backend,
workers) sweep runs into a fresh folder, ``--reps`` times, interleaved (1, 2, 1, 2 workers per
backend), so that the machine's load hits both alike. Reported (medians over the reps):

* wall [s] of the whole sweep, from the call to the table (worker start-up included: the
  local pool spawns its workers per sweep, each imports Drake; Ray is started once per
  process before the first sweep and its start-up is reported on its own line);
* cells/min = cells / wall x 60;
* cell [s]: the median time a worker spends in one cell (``timing.csv``'s cell_wall_time_s:
  building the diagram, simulating, plots, writing the folder);
* overhead/cell [s] = (wall x workers - sum of cell times) / cells: what the backend adds per
  cell (start-up, scheduling, the idle tail), the cost that must not eat the speed-up;
* efficiency = cells/min with 2 / (2 x cells/min with 1).

The table is printed as Markdown.
"""

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def _sweep(backend, workers, cells, duration, root):
    import csv

    from dnnism_drake.experiments.sweep import run_sweep

    out = Path(tempfile.mkdtemp(dir=root))
    shutil.rmtree(out)
    etas = [round(0.5 + 0.1 * i, 3) for i in range(cells)]
    t0 = time.perf_counter()
    r = run_sweep("duffing-dnn-ism", {"plant.eta_d": etas}, duration=duration, out=out, backend=backend,
                  workers=workers, progress=False, cell_files="metrics")
    wall = time.perf_counter() - t0
    assert not r.failed, r.failed
    with open(out / "timing.csv") as f:
        cell_times = [float(row["cell_wall_time_s"]) for row in csv.DictReader(f)]
    return {"wall": wall, "cell": statistics.median(cell_times), "sum_cells": sum(cell_times),
            "table": (out / "results.csv").read_bytes()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=12)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--backends", default="local,ray")
    args = ap.parse_args()
    backends = [b for b in args.backends.split(",") if b]
    root = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    ray_start = None
    if "ray" in backends:
        from dnnism_drake.experiments.sweep import RAY_ENV, WORKER_ENV

        os.environ.update(RAY_ENV)   # no usage report to the network
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
                 runtime_env={"env_vars": {**WORKER_ENV, **RAY_ENV}})
        ray_start = time.perf_counter() - t0
    runs = {(b, w): [] for b in backends for w in (1, 2)}
    for _ in range(args.reps):
        for b in backends:
            for w in (1, 2):
                runs[(b, w)].append(_sweep(b, w, args.cells, args.duration, root))
    tables = {r["table"] for rs in runs.values() for r in rs}
    print(f"machine: {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}; {args.cells} cells of duffing-dnn-ism "
          f"{args.duration:g} s; {args.reps} reps; identical tables across all runs: {len(tables) == 1}")
    if ray_start is not None:
        print(f"Ray start-up (ray.init, once per process): {ray_start:.1f} s")
    print()
    print("| backend | workers | wall [s] | cells/min | cell [s] | overhead/cell [s] | efficiency |")
    print("|---|---|---|---|---|---|---|")
    for b in backends:
        thr = {}
        for w in (1, 2):
            rs = runs[(b, w)]
            wall = statistics.median(r["wall"] for r in rs)
            cell = statistics.median(r["cell"] for r in rs)
            over = statistics.median((r["wall"] * w - r["sum_cells"]) / args.cells for r in rs)
            thr[w] = args.cells / wall * 60
            eff = "" if w == 1 else f"{thr[2] / (2 * thr[1]):.1%}"
            print(f"| {b} | {w} | {wall:.1f} | {thr[w]:.1f} | {cell:.2f} | {over:.2f} | {eff} |")
    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
