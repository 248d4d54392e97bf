"""Forward + VJP cost of one DNN estimator: reference Mlp vs the hot-path MlpWorkspace.

Run: python benchmarks/bench_networks.py. Both are timed interleaved in one process, and
medians over repetitions are quoted with their ratio (the machine is noisy).
"""

import time

import numpy as np

from dnnism_drake.networks.mlp import Mlp, MlpWorkspace



def main():
    rng = np.random.default_rng(0)
    rows = []
    for label, hidden, n_out, heads in [("Phi 14-3x16-7", (16, 16, 16), 7, None),
                                        ("Psi 14-3x16-49", (16, 16, 16), 49, (7,) * 7)]:
        net = Mlp(14, hidden, n_out, heads=heads)
        theta = net.init_params(rng)
        ws = MlpWorkspace(net)
        ws.load(theta)
        x = rng.normal(size=14)
        s = rng.normal(size=n_out)

        def ref():
            _, c = net.forward(theta, x)
            net.vjp(theta, c, s)

        def fast():
            ws.forward(x)
            ws.vjp(s)

        times = {"reference": [], "workspace": []}
        for _ in range(30):
            for name, fn in (("reference", ref), ("workspace", fast)):
                t = time.perf_counter()
                for _ in range(1000):
                    fn()
                times[name].append((time.perf_counter() - t) * 1e3)  # µs per call
        med = {k: float(np.median(v)) for k, v in times.items()}
        rows.append((label, med["reference"], med["workspace"], med["workspace"] / med["reference"]))
    print(f"{'network':18s} {'reference µs':>13s} {'workspace µs':>13s} {'ratio':>6s}")
    for r in rows:
        print(f"{r[0]:18s} {r[1]:13.1f} {r[2]:13.1f} {r[3]:6.2f}")


if __name__ == "__main__":
    main()
