"""Throughput of :func:`fiberrs.sweep` on the Fig. 6 grid (trapping maps), from a random sample.

Grid: xi = 2, N_F = 127, one slice of 100 beads (ds/C = 0.01), alpha = 2, D_y/L = 5, from the
equilibrium shape, K in {-0.6, -0.3, 0, 0.3, 0.6}, Be in {10, 100, 200, 1000}, D_x/L in
[0, 0.5] step 0.01 (5 x 4 x 51 = 1020 runs; the paper's +-0.5 offsets are twice that).

t_end = 40 T by default: the fiber falls D_y = 5 L at V ~ 0.47 L/T and touches the obstacle at
t ~ 9-11 T; gliding fibers leave within a few T, and the 30 T left after contact give the
trapped/glided classification (a 5 T window of stationary contact) a wide margin.
161 frames (every 0.25 T).

Reported: runs per hour (sampled runs / sweep wall time, cluster start-up excluded), the time
the full grid would take at that rate, and where the workers' time went: solver (BDF +
Rust), in-task overhead (building the case, HDF5 writes, compaction, analysis summary, store
files) and scheduling (dask, idle workers at the end of the sample, Python start-up).

``--integrators scipy,rust`` runs the same sample with each integrator in turn (each in its own
store, on the same cluster) and prints the ratio of their sweep wall times and whether the
outcomes (trapped / glided / ...) agree run by run.

    python benches/bench_sweep.py --sample 8 [--workers 2] [--t-end 40] [--seed 0]
        [--integrators scipy,rust]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

import fiberrs
import numpy as np
from fiberrs.engines import local_cluster
from fiberrs.simulation import equilibrium_shape

K_VALUES = [-0.6, -0.3, 0.0, 0.3, 0.6]
BE_VALUES = [10.0, 100.0, 200.0, 1000.0]
DX_VALUES = [round(0.01 * i, 2) for i in range(51)]
BASE = fiberrs.Case(n_beads=127, xi=2.0, alpha=2.0, ds_over_C=0.01, Dy_over_L=5.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sample", type=int, default=8, help="runs sampled from the grid")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--t-end", type=float, default=40.0, help="final time (T)")
    ap.add_argument("--n-frames", type=int, default=161)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--store", default=None, help="store directory (default: a temporary one)")
    ap.add_argument(
        "--integrators", default="scipy", help="comma-separated: scipy, rust or scipy,rust"
    )
    args = ap.parse_args()

    grid = [
        {"K": k, "Be": be, "Dx_over_L": dx}
        for k in K_VALUES
        for be in BE_VALUES
        for dx in DX_VALUES
    ]
    rng = np.random.default_rng(args.seed)
    pick = sorted(rng.choice(len(grid), size=min(args.sample, len(grid)), replace=False))
    points = [grid[i] for i in pick]

    t0 = time.perf_counter()
    for be in sorted({p["Be"] for p in points}):
        equilibrium_shape(BASE.n_beads, be)  # cached on disk: a one-off cost per (N_F, Be)
    t_eq = time.perf_counter() - t0

    t0 = time.perf_counter()
    cluster, client = local_cluster(args.workers)
    t_start = time.perf_counter() - t0
    print(f"fiberrs {fiberrs.__version__}; {args.workers} workers")
    print(
        f"sample: {len(points)} of {len(grid)} Fig. 6 runs (seed {args.seed}), "
        f"t_end = {args.t_end:g} T"
    )
    print(f"equilibrium shapes (one-off, cached): {t_eq:.1f} s; cluster start-up {t_start:.1f} s")
    walls: dict[str, float] = {}
    outcomes: dict[str, list[str]] = {}
    try:
        for integrator in args.integrators.split(","):
            store = (
                os.path.join(args.store, integrator)
                if args.store
                else tempfile.mkdtemp(prefix=f"fiberrs-bench-sweep-{integrator}-")
            )
            t0 = time.perf_counter()
            res = fiberrs.sweep(
                BASE,
                points,
                store,
                t_end=args.t_end,
                n_frames=args.n_frames,
                integrator=integrator,
                executor=client,
            )
            walls[integrator] = time.perf_counter() - t0
            outcomes[integrator] = [str(v) for v in res.table["outcome"]]
            report(integrator, res, walls[integrator], args.workers, len(grid), store)
    finally:
        client.close()
        cluster.close()
    if len(walls) == 2:
        (a, wa), (b, wb) = walls.items()
        same = sum(x == y for x, y in zip(*outcomes.values(), strict=True))
        print(f"ratio {a} / {b}: x{wa / wb:.2f}; outcomes agree on {same} of {len(points)} runs")


def report(integrator: str, res: Any, wall: float, workers: int, n_grid: int, store: str) -> None:
    """Rate, projected grid time and where the workers' time went, for one sweep."""
    t = res.table
    ran = t[t["attempts"] > 0]
    capacity = workers * wall
    solver = float(ran["wall_time"].sum())
    task = float(ran["elapsed"].sum())
    n = len(ran)
    rate = n / wall * 3600.0
    print(f"[{integrator}] store {store}")
    outcomes = {str(k): int(v) for k, v in t["outcome"].value_counts().items()}
    print(f"  outcomes: {outcomes}; status: {res.counts}")
    print(f"  per run: solver {ran['wall_time'].mean():.2f} s, task {ran['elapsed'].mean():.2f} s")
    print(f"  sweep wall time {wall:.1f} s -> {rate:.0f} runs/hour")
    print(f"  full grid ({n_grid} runs) at this rate: {n_grid / rate * 60:.1f} min")
    overhead, idle = (task - solver) / capacity, 1.0 - task / capacity
    print(
        f"  worker time: solver {solver / capacity:.1%}, in-task overhead (setup, HDF5, "
        f"summary) {overhead:.1%}, scheduling and idle {idle:.1%}"
    )
    print(f"  lost to scheduling and I/O: {1.0 - solver / capacity:.1%}")


if __name__ == "__main__":
    main()
