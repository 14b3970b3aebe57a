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

    python benches/bench_sweep.py --sample 8 [--workers 2] [--t-end 40] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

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
    store = args.store or tempfile.mkdtemp(prefix="fiberrs-bench-sweep-")
    try:
        t0 = time.perf_counter()
        res = fiberrs.sweep(
            BASE, points, store, t_end=args.t_end, n_frames=args.n_frames, executor=client
        )
        wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()

    t = res.table
    ran = t[t["attempts"] > 0]
    capacity = args.workers * wall
    solver = float(ran["wall_time"].sum())
    task = float(ran["elapsed"].sum())
    n = len(ran)
    rate = n / wall * 3600.0
    print(f"fiberrs {fiberrs.__version__}; {args.workers} workers; store {store}")
    print(f"sample: {n} of {len(grid)} Fig. 6 runs (seed {args.seed}), t_end = {args.t_end:g} T")
    print(f"equilibrium shapes (one-off, cached): {t_eq:.1f} s; cluster start-up {t_start:.1f} s")
    outcomes = {str(k): int(v) for k, v in t["outcome"].value_counts().items()}
    print(f"outcomes: {outcomes}; status: {res.counts}")
    print(f"per run: solver {ran['wall_time'].mean():.2f} s, task {ran['elapsed'].mean():.2f} s")
    print(f"sweep wall time {wall:.1f} s -> {rate:.0f} runs/hour")
    print(f"full grid ({len(grid)} runs) at this rate: {len(grid) / rate:.2f} h")
    overhead, idle = (task - solver) / capacity, 1.0 - task / capacity
    print(
        f"worker time: solver {solver / capacity:.1%}, in-task overhead (setup, HDF5, "
        f"summary) {overhead:.1%}, scheduling and idle {idle:.1%}"
    )
    print(f"lost to scheduling and I/O: {1.0 - solver / capacity:.1%}")


if __name__ == "__main__":
    main()
