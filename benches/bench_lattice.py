"""A fiber through a 3 × 3 array of deep posts (issue 12): time per run with 15-ring posts
against the same array with 1-ring posts, measured in the same run.

The array: nine circular posts of the Set I obstacle (xi = 7.71, alpha = 0.61, ds/C = 0.02:
50 beads per ring) on a square grid of spacing 1.2 L (a 1.07 L gap between posts, wider than
the fiber's 0.88 L), centred on the origin; the Set I fiber (N_F = 75, Be = 200, its
equilibrium shape) released 1.5 L above the centre at x = 0.25 L (Set I's offset), so it glides
off the top post and settles on through the array, followed for ``--t-end`` T (default 12).
Modes:

* ``1 ring``: the posts one ring deep (dense factorization of 450 beads, exact);
* ``15 rings, near K``: 15-ring posts (6,750 beads) with the fiber-induced response from the
  central K rings of each post (``constraint_rings = K``, default 3; iterative solver);
* the near-field error of that mode, ``max_i |U_K - U| / V_perp``, against the exact
  (``constraint_rings = "all"``, conjugate gradients) velocities of the 15-ring array at the
  release configuration and at every fifth frame of the near-field run in contact with a post
  (the largest is printed).

    python benches/bench_lattice.py [--t-end 6] [--k 3]

Nothing is asserted (timings depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from fiberrs import Fiber, Scene, Simulation, analysis, catalog, equilibrium_shape, geometry

#: Centre-to-centre distance of the posts (L).
SPACING = 1.2


def array_scene(n_rings: int, **options: object) -> Scene:
    """The 3 × 3 post array with the Set I fiber above it (see the module docs)."""
    case = catalog.case("set1-gliding")
    posts = []
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            posts.append(
                geometry.conformal_obstacle(
                    0.0,
                    case.obstacle_width,
                    case.obstacle_bead_radius,
                    ds_over_C=case.ds_over_C,
                    center=(SPACING * i, SPACING * j),
                    n_rings=n_rings,
                )
            )
    shape = equilibrium_shape(case.n_beads, case.Be)
    shape = shape - shape.mean(axis=0) + np.array([0.25, SPACING + 1.5, 0.0])
    fiber = Fiber(shape, case.fiber_radius, case.bending_modulus, 1.0, case.stretching_modulus)
    return Scene(fibers=[fiber], obstacles=posts, **options)  # type: ignore[arg-type]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--t-end", type=float, default=12.0)
    ap.add_argument("--k", type=int, default=3)
    args = ap.parse_args()
    v_perp = catalog.case("set1-gliding").v_perp
    t0 = time.perf_counter()
    one = Simulation(array_scene(1)).run(args.t_end, n_frames=61)
    t_one = time.perf_counter() - t0
    t0 = time.perf_counter()
    near_sim = Simulation(array_scene(15, obstacle_solver="iterative", constraint_rings=args.k))
    near = near_sim.run(args.t_end, n_frames=61)
    t_near = time.perf_counter() - t0
    exact = Simulation(array_scene(15, obstacle_solver="iterative", constraint_rings="all"))

    def error(p: np.ndarray) -> float:
        u_k = np.asarray(near_sim.system.velocities(p))
        u = np.asarray(exact.system.velocities(p))
        return float(np.linalg.norm(u_k - u, axis=1).max()) / v_perp

    contact = np.nonzero(analysis.contact_mask(near))[0][::5]
    errs = [error(near.positions[0]), max((error(near.positions[k]) for k in contact), default=0)]
    n_o = near.obstacle_radii.size
    print(
        f"3x3 posts, 0 -> {args.t_end:g} T: 1 ring ({one.obstacle_radii.size} beads) {t_one:.1f} s,"
        f" {one.stats.n_steps} steps; 15 rings ({n_o} beads, near field K = {args.k}) "
        f"{t_near:.1f} s, {near.stats.n_steps} steps: {t_near / t_one:.1f}x the 1-ring run"
    )
    print(
        f"near-field error against the exact 15-ring velocities: {errs[0]:.2e} V_perp at "
        f"release, at most {errs[1]:.2e} V_perp over {contact.size} frames in contact; outcome "
        f"{analysis.classify(near)} (1 ring: {analysis.classify(one)})"
    )


if __name__ == "__main__":
    main()
