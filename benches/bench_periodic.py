"""The periodic RPY product (SPEC §12.2) against the free-space product of the same beads.

    python benches/bench_periodic.py [--sizes 1000,10000] [--tolerance 1e-6] [--repeats 3]

For each ``N``: ``N`` beads of radii in ``[0.1, 0.5]`` at 0.25 beads per unit volume in a cubic
cell, random forces. Times, best of ``--repeats``, in the same run:

* the free-space product ``fiberrs.rpy_matvec`` (all pairs, no images): the baseline;
* the periodic product ``PeriodicMobility.matvec`` with the split chosen by cost, and with each
  wave-space method forced (``direct`` only up to ``--direct-max`` beads);
* the split's set-up (``Cell.mobility``), once.

It prints the ratios periodic / free (the crossover is where a ratio falls below 1) and each
split's parameters (``xi``, ``r_cut``, ``k_cut``, grid). Nothing is asserted; name the CPU
beside any figure you quote.
"""

from __future__ import annotations

import argparse
import time

import fiberrs
import numpy as np


def best(f, repeats: int) -> float:  # type: ignore[no-untyped-def]
    """The best wall time of ``repeats`` calls of ``f`` (seconds)."""
    out = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t)
    return float(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,3000,10000")
    ap.add_argument("--tolerance", type=float, default=1e-6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--direct-max", type=int, default=3000)
    args = ap.parse_args()
    print(f"SIMD path {fiberrs._core.isa()}, tolerance {args.tolerance:g}")
    for n in (int(s) for s in args.sizes.split(",")):
        side = (n / 0.25) ** (1 / 3)
        rng = np.random.default_rng(1)
        pos = rng.uniform(0.0, side, (n, 3))
        rad = rng.uniform(0.1, 0.5, n)
        f = rng.normal(size=(n, 3))
        cell = fiberrs.Cell.cubic(side)
        free = best(lambda p=pos, r=rad, g=f: fiberrs.rpy_matvec(p, r, g), args.repeats)
        print(f"N {n} (cell {side:.1f}): free-space product {free:.4f} s")
        methods: list[str | None] = [None, "spectral"]
        if n <= args.direct_max:
            methods.append("direct")
        for method in methods:
            t0 = time.perf_counter()
            mob = cell.mobility(n, 0.5, tolerance=args.tolerance, method=method)
            setup = time.perf_counter() - t0
            per = best(lambda m=mob, p=pos, r=rad, g=f: m.matvec(p, r, g), args.repeats)
            label = method or f"auto ({mob.method})"
            print(
                f"  periodic {label:>18}: {per:.4f} s, x{per / free:.2f} free  "
                f"(set-up {setup:.3f} s; xi {mob.xi:.3f}, r_cut {mob.r_cut:.2f}, "
                f"k_cut {mob.k_cut:.2f}, grid {mob.grid_shape})"
            )


if __name__ == "__main__":
    main()
