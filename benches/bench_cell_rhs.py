"""The right-hand side of a paper-like scene in a periodic cell against the same scene in free
space, measured in the same run (issue 31: "the paper-like run in a cell at most 3x free").

A Case of ``--beads`` fiber beads, ``xi = 1``, a 3-ring post, released straight above it; the
cell is ``Cell.dld(3, 0.1, post_depth)`` (an infinitely deep post). Prints, for free space and
for each ``--tolerances`` value, the set-up time, the mean of ``--repeats`` calls of
``System.rhs`` and one ``System.jacobian``, the ratio of each to free space, and the Ewald
split chosen (method, wave vectors, tolerance reached). With ``--run T``, also the wall time of
a whole run from 0 to ``T`` with the Rust integrator (rtol 1e-6), its rhs and Jacobian counts,
for free space and each tolerance (the issue's ratio is of runs). Name the CPU beside the
numbers; ``RAYON_NUM_THREADS=1`` and CPU time (``--cpu``) make a loaded machine's numbers
steadier.

    .venv/bin/python benches/bench_cell_rhs.py [--beads 32] [--tolerances 1e-6,1e-10]
        [--run 4] [--cpu]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from fiberrs import Case, Cell, Simulation

CLOCK = time.perf_counter


def measure(case: Case, repeats: int) -> tuple[float, float, float, object]:
    t0 = CLOCK()
    sim = Simulation(case)
    setup = CLOCK() - t0
    system = sim.system
    pos = np.asarray(sim.initial_positions)
    y = (pos[:, :2] if system.planar else pos).ravel()
    system.rhs(0.0, y)  # warm
    t1 = CLOCK()
    for _ in range(repeats):
        system.rhs(0.0, y)
    rhs = (CLOCK() - t1) / repeats
    t2 = CLOCK()
    system.jacobian(0.0, y)
    jac = CLOCK() - t2
    return setup, rhs, jac, system.periodic


def run(case: Case, t_end: float) -> tuple[float, int, int, str]:
    """A whole run from 0 to ``t_end`` (Rust integrator): time, rhs and Jacobian counts."""
    sim = Simulation(case, integrator="rust")
    t0 = CLOCK()
    res = sim.run(t_end=t_end, n_frames=11)
    wall = CLOCK() - t0
    n_rhs, n_jac = sim.system.counters
    return wall, n_rhs, n_jac, res.status


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--beads", type=int, default=32)
    ap.add_argument("--tolerances", default="1e-6,1e-10")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--run", type=float, default=0.0, help="also time a run to this T")
    ap.add_argument("--cpu", action="store_true", help="process CPU time, not wall time")
    args = ap.parse_args()
    global CLOCK
    if args.cpu:
        CLOCK = time.process_time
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
    if args.run > 0:
        w0, n0, k0, st0 = run(base, args.run)
        print(f"run to {args.run:g} T, free space: {w0:.2f} s, {n0} rhs, {k0} jacobians ({st0})")
    for tol in (float(t) for t in args.tolerances.split(",")):
        case = base.replace(cell=cell, ewald_tolerance=tol)
        s, r, j, split = measure(case, args.repeats)
        print(
            f"cell, ewald_tolerance {tol:g}: set-up {s:.3f} s, rhs {r * 1e3:.3f} ms "
            f"(x{r / r0:.0f} free), jacobian {j * 1e3:.1f} ms (x{j / j0:.0f} free); "
            f"{split.method}, {split.wave_count} waves, reached {split.tolerance_reached:.1e}"
        )
        if args.run > 0:
            w, n, k, st = run(case, args.run)
            print(
                f"  run to {args.run:g} T: {w:.2f} s (x{w / w0:.1f} free), {n} rhs, "
                f"{k} jacobians ({st})"
            )


if __name__ == "__main__":
    main()
