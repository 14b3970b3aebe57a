"""Deep obstacles (SPEC §11.3, issue 12) in the Rust core: the near-field constraint and the
iterative (conjugate-gradient) solver on Set I obstacles, as ratios measured in one run.

    python benches/bench_deep.py                # rhs costs (15 rings vs 1), dense vs iterative
    python benches/bench_deep.py --rings-table  # near-field error against the dense solve
    python benches/bench_deep.py --lambda-inf 569   # the λ∞ CG solve at the experiment's depth
    python benches/bench_deep.py --exact-rhs 569    # exact rhs (CG, every ring) at that depth

* ``rhs``: one ``System.rhs`` of Set I (N_F = 75, planar) with a 15-ring obstacle in the
  near-field mode (``constraint_rings = K``) against the same scene with 1 ring (dense), with
  the near-field error ``max_i |U_near − U_dense| / V⊥`` beside it; and dense against
  iterative (``constraint_rings = "all"``, CG at every rhs, warm-started along a sequence of
  nearby configurations) at 15 rings.
* ``--rings-table``: ``max_i |U_K − U_dense| / V⊥`` for K central rings on 31- and 63-ring
  obstacles, quiescent and in a uniform flow of ``1 V⊥`` along ``−y``, at the release
  configuration and at fibers moved close to the obstacle (gaps of 2 a and a/2, centred and
  off-centre): the measurement documented at ``JACOBIAN_RINGS`` (src/constraint.rs).
* ``--lambda-inf N``: builds the N-ring Set I system in a uniform flow with the iterative solver
  and prints the λ∞ solve's iterations, time and residual.

Nothing is asserted (timings depend on the machine and its load; best of several repeats).
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from fiberrs import catalog, simulation
from fiberrs.flow import UniformFlow

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_core  # noqa: E402  (the timer of the core benchmark)

RINGS_K = (1, 3, 5, 9, 15, 21, 25, 29, 31, 41, 51, 57, 61, 63)
"""Central rings tried (odd: the near field stays mirror-symmetric about the fiber plane)."""


def set1(n_rings: int, flow: bool = False) -> Any:
    """The Set I case with ``n_rings`` rings, in a uniform flow of ``1 V⊥`` along ``−y``."""
    case = catalog.case("set1-gliding", n_rings=n_rings)
    if flow:
        case = catalog.case(
            "set1-gliding", n_rings=n_rings, flow=UniformFlow(velocity=(0.0, -case.v_perp, 0.0))
        )
    return case


def build(case: Any, **kw: Any) -> tuple[Any, simulation.Simulation]:
    """The core system of ``case`` with the obstacle options ``kw`` (``obstacle_solver``,
    ``constraint_rings``; the Case passes its rings of 50 beads)."""
    sim = simulation.Simulation(case.replace(**kw))
    return sim.system, sim


def near_configurations(sim: simulation.Simulation) -> dict[str, np.ndarray]:
    """The release configuration and the straight release fiber moved down to gaps of 2 a and
    a/2 above the obstacle (bead surface to bead surface), centred and at the release offset."""
    p0 = np.asarray(sim.initial_positions)
    opos, orad = sim.obstacle_positions, sim.obstacle_radii
    a = float(sim.system.fiber_radii[0])
    out = {"release": p0}
    for label, dx in (("centred", -p0[:, 0].mean()), ("offset", 0.0)):
        for gap_label, gap in (("2a", 2 * a), ("a/2", 0.5 * a)):
            q = p0.copy()
            q[:, 0] += dx

            def min_gap(dy: float, q: np.ndarray = q) -> float:
                d = np.linalg.norm((q + [0, dy, 0])[:, None, :] - opos[None], axis=2)
                return float((d - a - orad[None]).min())

            # Bisection on the shift: lowest bead at the obstacle's bottom (overlapping) .. none.
            lo, hi = -float(q[:, 1].min() - opos[:, 1].min()), 0.0
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if min_gap(mid) > gap else (mid, hi)
            q[:, 1] += hi
            out[f"{label}, gap {gap_label}"] = q
    return out


def rings_table(depths: tuple[int, ...], ks: tuple[int, ...], flows: tuple[bool, ...]) -> None:
    """Near-field error against the dense solve (the table at JACOBIAN_RINGS, constraint.rs)."""
    print("max_i |U_K - U_dense| / V_perp  (Set I, N_F = 75, rings of 50 beads)")
    for n_rings in depths:
        for flow in flows:
            case = set1(n_rings, flow)
            t0 = time.perf_counter()
            dense, sim = build(case, obstacle_solver="dense", constraint_rings="all")
            t_dense = time.perf_counter() - t0
            configs = near_configurations(sim)
            ref = {k: np.asarray(dense.velocities(p)) for k, p in configs.items()}
            v = case.v_perp
            print(
                f"\n{n_rings} rings (N_O = {dense.n_obstacle_beads}), "
                f"{'uniform flow 1 V_perp along -y' if flow else 'quiescent'}; dense build "
                f"{t_dense:.1f} s"
            )
            print("   K  " + "  ".join(f"{k:>18s}" for k in configs) + "     max")
            for k in [k for k in ks if k <= n_rings]:
                near, _ = build(case, obstacle_solver="iterative", constraint_rings=k)
                errs = [
                    float(np.linalg.norm(np.asarray(near.velocities(p)) - ref[c], axis=1).max()) / v
                    for c, p in configs.items()
                ]
                print(f"  {k:2d}  " + "  ".join(f"{e:18.2e}" for e in errs) + f"  {max(errs):.2e}")


def lambda_inf(n_rings: int) -> None:
    """The λ∞ CG solve of an ``n_rings`` Set I obstacle in a uniform flow of 1 V⊥."""
    case = set1(n_rings, flow=True)
    t0 = time.perf_counter()
    system, _ = build(case, obstacle_solver="iterative")
    t = time.perf_counter() - t0
    m = system.obstacle_mode
    print(
        f"lambda_inf, Set I {n_rings} rings, N_O = {system.n_obstacle_beads}: "
        f"{m['last_cg_iterations']} CG iterations, relative residual "
        f"{m['last_cg_residual']:.2e}, System build (blocks + near field + CG) {t:.1f} s; "
        f"{m['preconditioner_blocks']} blocks, near field {m['n_near']} beads"
    )


def exact_rhs(n_rings: int, repeat: int) -> None:
    """Seconds and CG iterations of exact rhs (``constraint_rings = "all"``, iterative) of the
    quiescent ``n_rings`` Set I case, along nearby states (warm starts, as in a run)."""
    case = set1(n_rings)
    system, sim = build(case, obstacle_solver="iterative", constraint_rings="all")
    y = np.asarray(system.state_from_positions(sim.initial_positions))
    rng = np.random.default_rng(0)
    a = float(system.fiber_radii[0])
    for k in range(repeat):
        yk = y + 1e-4 * a * rng.standard_normal(y.shape)
        m0 = system.obstacle_mode
        t0 = time.perf_counter()
        system.rhs(0.0, yk)
        dt = time.perf_counter() - t0
        its = system.obstacle_mode["cg_iterations"] - m0["cg_iterations"]
        print(
            f"exact rhs {k}, Set I {n_rings} rings (N_O = {system.n_obstacle_beads}): "
            f"{dt:.2f} s, {its} CG iterations"
        )


def bench_rhs(repeat: int, k: int | None) -> None:
    """rhs of the 15-ring obstacle: near field vs 1 ring, dense vs iterative."""
    one, sim1 = build(set1(1), obstacle_solver="dense")
    case15 = set1(15)
    dense, sim = build(case15, obstacle_solver="dense", constraint_rings="all")
    kk = k if k is not None else "auto"
    near, _ = build(case15, obstacle_solver="iterative", constraint_rings=kk)
    it, _ = build(case15, obstacle_solver="iterative", constraint_rings="all")
    y = np.asarray(sim.system.state_from_positions(sim.initial_positions))
    t1, _ = bench_core.best_time(partial(one.rhs, 0.0, y), repeat)
    td, _ = bench_core.best_time(partial(dense.rhs, 0.0, y), repeat)
    tn, _ = bench_core.best_time(partial(near.rhs, 0.0, y), repeat)
    configs = near_configurations(sim)
    v = case15.v_perp
    err = max(
        float(
            np.linalg.norm(
                np.asarray(near.velocities(p)) - np.asarray(dense.velocities(p)), axis=1
            ).max()
        )
        / v
        for p in configs.values()
    )
    mode = near.obstacle_mode
    print(
        f"rhs, Set I 15 rings: near field (K = {mode['constraint_rings']}, {mode['n_near']} "
        f"beads) {tn / t1:.1f}x the 1-ring rhs (dense 15 rings: {td / t1:.0f}x); near-field "
        f"error {err:.2e} V_perp (max over {len(configs)} configurations)"
    )
    # Iterative all-rings: a sequence of nearby states (as the integrator makes them), warm start.
    rng = np.random.default_rng(0)
    a = float(one.fiber_radii[0])
    states = [y + 1e-4 * a * rng.standard_normal(y.shape) for _ in range(20)]
    it.rhs(0.0, states[0])
    m0 = it.obstacle_mode
    t0 = time.perf_counter()
    for s in states:
        it.rhs(0.0, s)
    ti = (time.perf_counter() - t0) / len(states)
    m1 = it.obstacle_mode
    iters = (m1["cg_iterations"] - m0["cg_iterations"]) / (m1["cg_solves"] - m0["cg_solves"])
    print(
        f"rhs, Set I 15 rings, all rings: iterative (CG, warm start, {iters:.1f} iterations per "
        f"rhs) {ti / td:.2f}x the dense rhs ({ti / t1:.0f}x the 1-ring rhs)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rings-table", action="store_true", help="near-field error table")
    ap.add_argument("--lambda-inf", type=int, metavar="N_RINGS", help="the λ∞ solve at depth N")
    ap.add_argument(
        "--exact-rhs", type=int, metavar="N_RINGS", help="exact (all-rings CG) rhs at depth N"
    )
    ap.add_argument("--depths", default="31,63", help="obstacle rings of the table (comma list)")
    ap.add_argument("--ks", default=None, help="central rings of the table (comma list)")
    ap.add_argument(
        "--quiescent-only", action="store_true", help="table without the flow rows (equal)"
    )
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--k", type=int, default=None, help="central rings of the rhs bench")
    args = ap.parse_args()
    if args.rings_table:
        depths = tuple(int(d) for d in args.depths.split(","))
        ks = RINGS_K if args.ks is None else tuple(int(k) for k in args.ks.split(","))
        rings_table(depths, ks, (False,) if args.quiescent_only else (False, True))
    elif args.lambda_inf:
        lambda_inf(args.lambda_inf)
    elif args.exact_rhs:
        exact_rhs(args.exact_rhs, min(args.repeat, 4))
    else:
        bench_rhs(args.repeat, args.k)


if __name__ == "__main__":
    main()
