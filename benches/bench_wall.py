"""Cost of the plane no-slip wall (SPEC §11.2) in the matrix-free products: the
Rotne–Prager–Blake product ``fiberrs.rpy_matvec(..., wall=...)`` against the free-space
product ``fiberrs.rpy_matvec(...)`` of the same beads, in the same run.

    python benches/bench_wall.py [--n 10000] [--repeat 5] [--quick]

Beads: ``N`` polydisperse beads (radii uniform in [0.5, 1.5]) scattered in a slab above the
floor ``z = 0`` (a tenth of them closer to the floor than their radius, so the damped path is
exercised), random forces. Timed: the symmetric product of all ``N`` beads and the rectangular
product of the first half (targets) against the second half (sources), with and without the
wall; cases interleaved, each the median of ``--repeat`` repeats. Throughput in pairs/s counts
ordered target-source pairs (``N²`` for the symmetric product, ``N_T N_S`` for the rectangular
one). The issue's target is a wall product at most 2.5x the free-space cost. Nothing is
asserted (timings depend on the machine and its load; the CPU time per wall second is printed
so that a shared machine shows up).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import fiberrs
import numpy as np

FLOOR = {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}


def beads(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` polydisperse beads above the floor at a number density of ~0.02 per unit volume
    (radius ~1), a tenth of them below one radius from the floor; random forces."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.5, 1.5, n)
    side = (n / 0.02 / 20.0) ** 0.5
    pos = np.column_stack(
        [rng.uniform(-side / 2, side / 2, n), rng.uniform(-side / 2, side / 2, n)]
        + [rng.uniform(1.0, 20.0, n)]
    )
    low = rng.random(n) < 0.1
    pos[low, 2] = rng.uniform(0.05, 1.0, low.sum()) * radii[low]
    forces = rng.normal(size=(n, 3))
    return pos, radii, forces


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """Wall seconds of one call and the CPU seconds per wall second it used."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    wall = time.perf_counter() - w0
    return wall, (time.process_time() - c0) / max(wall, 1e-9)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of beads (default 1e4)")
    parser.add_argument("--repeat", type=int, default=5, help="repeats per case (median)")
    parser.add_argument("--quick", action="store_true", help="N = 2000, 3 repeats")
    args = parser.parse_args()
    n, repeat = (2000, 3) if args.quick else (args.n, args.repeat)
    pos, radii, forces = beads(n)
    h = n // 2
    cases: dict[str, tuple[Callable[[], object], int]] = {
        "sym free": (lambda: fiberrs.rpy_matvec(pos, radii, forces), n * n),
        "sym wall": (lambda: fiberrs.rpy_matvec(pos, radii, forces, wall=FLOOR), n * n),
        "rect free": (
            lambda: fiberrs.rpy_matvec_rect(pos[:h], radii[:h], pos[h:], radii[h:], forces[h:]),
            h * (n - h),
        ),
        "rect wall": (
            lambda: fiberrs.rpy_matvec_rect(
                pos[:h], radii[:h], pos[h:], radii[h:], forces[h:], wall=FLOOR
            ),
            h * (n - h),
        ),
    }
    for fn, _ in cases.values():  # warm-up (thread pool, page faults)
        fn()
    times: dict[str, list[float]] = {k: [] for k in cases}
    loads: list[float] = []
    for _ in range(repeat):
        for name, (fn, _) in cases.items():
            t, load = timed(fn)
            times[name].append(t)
            loads.append(load)
    threads = os.environ.get("RAYON_NUM_THREADS", f"all ({os.cpu_count()})")
    print(f"N = {n}, RAYON_NUM_THREADS = {threads}, median of {repeat} repeats")
    print(f"{'product':>10} {'ms':>9} {'pairs/s':>10}")
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, (_, pairs) in cases.items():
        print(f"{name:>10} {1e3 * med[name]:9.2f} {pairs / med[name]:10.3e}")
    for kind in ("sym", "rect"):
        ratio = med[f"{kind} wall"] / med[f"{kind} free"]
        print(f"{kind}: wall / free-space time = {ratio:.2f} (target <= 2.5)")
    print(f"CPU seconds per wall second: {statistics.median(loads):.2f}")


if __name__ == "__main__":
    main()
