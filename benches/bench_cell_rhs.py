"""The right-hand side of a paper-like scene in a periodic cell against the same scene in free
space, measured in the same run (issue 31: "the paper-like run in a cell at most 3x free").

A Case of ``--beads`` fiber beads, ``xi = 1``, a 3-ring post, released straight above it; the
cell is ``Cell.dld(3, 0.1, post_depth)`` (an infinitely deep post). Prints, for free space and
for each ``--tolerances`` value, the set-up time, the mean of ``--repeats`` calls of
``System.rhs`` and one ``System.jacobian``, the ratio of each to free space, and the Ewald
split chosen (method, wave vectors, tolerance reached). Name the CPU beside the numbers.

    .venv/bin/python benches/bench_cell_rhs.py [--beads 32] [--tolerances 1e-6,1e-10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from fiberrs import Case, Cell, Simulation


def measure(case: Case, repeats: int) -> tuple[float, float, float, object]:
    t0 = time.perf_counter()
    sim = Simulation(case)
    setup = time.perf_counter() - t0
    system = sim.system
    pos = np.asarray(sim.initial_positions)
    y = (pos[:, :2] if system.planar else pos).ravel()
    system.rhs(0.0, y)  # warm
    t1 = time.perf_counter()
    for _ in range(repeats):
        system.rhs(0.0, y)
    rhs = (time.perf_counter() - t1) / repeats
    t2 = time.perf_counter()
    system.jacobian(0.0, y)
    jac = time.perf_counter() - t2
    return setup, rhs, jac, system.periodic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--beads", type=int, default=32)
    ap.add_argument("--tolerances", default="1e-6,1e-10")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    base = Case(
        n_beads=args.beads,
        Be=100.0,
        xi=1.0,
        n_rings=3,
        Dx_over_L=0.05,
        Dy_over_L=0.6,
        initial_shape="straight",
    )
    cell = Cell.dld(spacing=3.0, row_shift=0.1, depth=base.post_depth)
    s0, r0, j0, _ = measure(base, args.repeats)
    print(f"free space: set-up {s0:.3f} s, rhs {r0 * 1e3:.3f} ms, jacobian {j0 * 1e3:.1f} ms")
    for tol in (float(t) for t in args.tolerances.split(",")):
        s, r, j, split = measure(base.replace(cell=cell, ewald_tolerance=tol), args.repeats)
        print(
            f"cell, ewald_tolerance {tol:g}: set-up {s:.3f} s, rhs {r * 1e3:.3f} ms "
            f"(x{r / r0:.0f} free), jacobian {j * 1e3:.1f} ms (x{j / j0:.0f} free); "
            f"{split.method}, {split.wave_count} waves, reached {split.tolerance_reached:.1e}"
        )


if __name__ == "__main__":
    main()
