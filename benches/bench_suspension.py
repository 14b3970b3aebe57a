"""Fiber suspensions (issue 15, SPEC §11.4): the block Jacobian against the dense one, the cost
of many fibers, and the 64-fiber target.

The scene (units of L and T): ``n`` fibers of 32 beads at Be = 200 (equilibrium shape, random
orientation, ``fiberrs.suspension`` with ``--seed``) released in the region x in [-1.8, 1.8],
y in [2.1, 8.1] above a 3 x 3 sorting lattice (``geometry.sorting_lattice(cells=(3, 3))``: 25
circular posts of width 0.5 L, i.e. xi = 2 as in Fig. 8a, alpha = 2, touching beads, one ring
each, 625 obstacle beads). Modes (each measures its baseline in the same run):

* ``--compare 8,16``: for each count, the dense and the block Jacobian with each integrator of
  ``--integrators`` (default both)
  over ``--t-compare`` T (default 8: the first fibers reach the lattice): steps, rhs, Jacobians,
  LUs, Newton and error-test failures (Rust integrator), wall time, its ratio to the dense run,
  and the largest bead-position difference from the dense run of the same integrator;
* ``--scaling 1,4,16,64``: time per simulated T (Rust integrator, ``jacobian = "auto"``) over
  ``--t-scaling`` T (default 4), written with a log-log plot to ``--out``;
* ``--target``: 64 fibers from 0 to ``--t-target`` T (default 40) with the Rust integrator:
  steps, rhs, Jacobians, LUs, failures and the seconds per part (the issue's target: < 30 min
  on 2 cores); ``--deadline 1800`` stops it at 30 minutes and reports the time reached.

    python benches/bench_suspension.py --compare 8,16 --scaling 1,4,16,64 --target

Nothing is asserted (timings depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from fiberrs import Scene, Simulation, geometry, suspension

N_BEADS = 32
BE = 200.0
WIDTH = 0.5  # obstacle width omega in L (xi = 2)
REGION = (-1.8, 1.8, 2.1, 8.1)


def lattice() -> list[geometry.Obstacle]:
    """The 3 x 3 sorting lattice of 25 posts (alpha = 2, touching beads: 25 per ring)."""
    a_o = 2.0 * 0.5 / N_BEADS
    n_s = round(np.pi * WIDTH / (2.0 * a_o))
    return geometry.sorting_lattice(WIDTH, a_o, ds_over_C=1.0 / n_s, cells=(3, 3))


def scene(n: int, seed: int) -> Scene:
    """``n`` fibers above the lattice (see the module docs)."""
    posts = lattice()
    fibers = suspension(n, N_BEADS, BE, REGION, seed, obstacles=posts)
    return Scene(fibers=fibers, obstacles=posts)


def run_rust(
    sim: Simulation,
    t_end: float,
    n_frames: int,
    progress: bool = False,
    deadline: float = np.inf,
) -> tuple[dict[str, Any], np.ndarray]:
    """One Rust-integrator run through ``System.integrate_bdf`` (all its statistics); with
    ``progress``, a line per whole T reached (simulated time, wall seconds). The run stops at
    the first frame after ``deadline`` wall seconds (status ``"stopped"``, ``time`` the
    simulated time reached)."""
    frames = np.linspace(0.0, t_end, n_frames)
    y0 = np.asarray(sim.system.state_from_positions(sim.initial_positions))
    last: list[np.ndarray] = []

    def frame(k: int, t: float, y: np.ndarray) -> bool:
        last[:] = [np.asarray(y)]
        if progress and abs(t - round(t)) < 1e-9:
            print(f"  t = {t:g} T after {time.perf_counter() - t0:.0f} s", flush=True)
        return time.perf_counter() - t0 > deadline

    t0, c0 = time.perf_counter(), time.process_time()
    out = sim.system.integrate_bdf(
        y0, 0.0, t_end, frames, rtol=sim.rtol, atol=sim.atol, max_step=np.inf, on_frame=frame
    )
    out["wall"] = time.perf_counter() - t0
    out["cpu"] = time.process_time() - c0
    return out, np.asarray(sim.system.positions_from_state(last[0]))


def run_scipy(sim: Simulation, t_end: float, n_frames: int) -> tuple[dict[str, Any], np.ndarray]:
    """One scipy-integrator run (``Simulation.run``)."""
    t0 = time.perf_counter()
    res = sim.run(t_end, n_frames)
    out: dict[str, Any] = {**res.stats.as_dict(), "status": res.status}
    out["wall"] = time.perf_counter() - t0
    return out, res.positions[-1]


def compare(
    counts: list[int], t_end: float, seed: int, integrators: list[str]
) -> list[dict[str, Any]]:
    rows = []
    for n in counts:
        sc = scene(n, seed)
        for integrator in integrators:
            ref = None
            for jac in ("dense", "blocks"):
                sim = Simulation(sc, integrator=integrator, jacobian=jac)
                run = run_rust if integrator == "rust" else run_scipy
                out, last = run(sim, t_end, 9)
                if ref is None:
                    ref = (out["wall"], last)
                row = {
                    "n_fibers": n,
                    "integrator": integrator,
                    "jacobian": jac,
                    "status": out["status"],
                    "n_steps": out["n_steps"],
                    "n_rhs": out["n_rhs"],
                    "n_jacobian": out["n_jacobian"],
                    "n_lu": out["n_lu"],
                    "newton_failures": out.get("n_newton_failures", ""),
                    "error_test_failures": out.get("n_error_test_failures", ""),
                    "wall_s": round(out["wall"], 2),
                    "time_vs_dense": round(out["wall"] / ref[0], 3),
                    "max_dx_vs_dense_L": float(np.abs(last - ref[1]).max()),
                }
                print(json.dumps(row), flush=True)
                rows.append(row)
    return rows


def scaling(counts: list[int], t_end: float, seed: int, out: Path) -> list[dict[str, Any]]:
    rows = []
    for n in counts:
        sim = Simulation(scene(n, seed), integrator="rust")
        stats, _ = run_rust(sim, t_end, 5)
        row = {
            "n_fibers": n,
            "n_dof": int(sim.system.n_dof),
            "jacobian": sim.system.jacobian_coupling,
            "status": stats["status"],
            "n_steps": stats["n_steps"],
            "wall_s": round(stats["wall"], 2),
            "seconds_per_T": round(stats["wall"] / t_end, 3),
            "seconds_rhs": round(stats["seconds_rhs"], 2),
            "seconds_jacobian": round(stats["seconds_jacobian"], 2),
            "seconds_lu": round(stats["seconds_lu"], 2),
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "suspension_scaling.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["n_fibers"] for r in rows], dtype=float)
    s = np.array([r["seconds_per_T"] for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(n, s, "o-", label="measured (Rust BDF, jacobian auto)")
    for p, ls in ((1, ":"), (2, "--")):
        ax.loglog(n, s[-1] * (n / n[-1]) ** p, ls, color="gray", label=f"slope {p}")
    ax.set_xlabel("fibers (32 beads each)")
    ax.set_ylabel("wall seconds per simulated T (2 cores)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "suspension_scaling.png", dpi=120)
    print(f"wrote {out / 'suspension_scaling.png'}")
    return rows


def target(t_end: float, seed: int, deadline: float) -> dict[str, Any]:
    sim = Simulation(scene(64, seed), integrator="rust")
    stats, _ = run_rust(sim, t_end, int(t_end * 5) + 1, progress=True, deadline=deadline)
    row = {"n_fibers": 64, "t_end": t_end, "jacobian": sim.system.jacobian_coupling, **stats}
    print(json.dumps({k: v for k, v in row.items() if k != "error"}, default=str), flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compare", default="")
    ap.add_argument("--t-compare", type=float, default=8.0)
    ap.add_argument("--integrators", default="scipy,rust", help="of --compare")
    ap.add_argument("--scaling", default="")
    ap.add_argument("--t-scaling", type=float, default=4.0)
    ap.add_argument("--target", action="store_true")
    ap.add_argument("--t-target", type=float, default=40.0)
    ap.add_argument(
        "--deadline",
        type=float,
        default=float("inf"),
        help="of --target: stop after this many wall seconds (1800: the issue's 30 minutes) "
        "and report how far the run got",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("benches/output"))
    args = ap.parse_args()
    if args.compare:
        counts = [int(c) for c in args.compare.split(",")]
        compare(counts, args.t_compare, args.seed, args.integrators.split(","))
    if args.scaling:
        scaling([int(c) for c in args.scaling.split(",")], args.t_scaling, args.seed, args.out)
    if args.target:
        target(args.t_target, args.seed, args.deadline)


if __name__ == "__main__":
    main()
