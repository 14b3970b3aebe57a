"""Set I on deep obstacles, up to the experiment's depth
======================================================

Set I on deep obstacles, up to an isolated obstacle of the experiment's depth (issue: obstacles
past dense memory, SPEC §11.3). Without a flow the 569-ring near-field run is the 31-ring run by
construction (lambda_inf = 0), so Fig. 2 itself is not run at the experiment's depth.

The paper's Set I (catalog ``set1-gliding``: N_F = 75, Be = 200, xi = 7.71, circle, D = (0.25,
1.75) L, 0 -> 12 T) with the obstacle 1, 5, 15, 31 and 63 rings deep (dense ``M_OO``
factorization, exact) and at the experiment's depth D_O/L = 4 (569 rings, N_O = 28,450 beads:
``obstacle_solver = "iterative"``, the fiber-induced response from the central 31 or 63
rings, the flow response from the whole obstacle by conjugate gradients), in two conditions:

* ``settling``: quiescent fluid (the paper's Fig. 2 case; "weak dependence on depth");
* ``settling+flow``: the same fiber in a uniform flow ``u = -V_perp e_y`` (the paper's
  conjecture: in a flow "the fiber velocity would be strongly correlated to the obstacle
  depth").

Each run is a subprocess (so its peak memory, ``ru_maxrss``, is its own) whose result is cached
under ``$FIBERRS_CACHE_DIR/deep_obstacle`` (``examples/output/.cache`` by default; delete it
to rerun). Figure: V/V_perp(t) per depth, one panel per condition. Table (deep_obstacle.csv):
per run the V/V_perp extremes and the first contact located between frames
(``fiberrs.analysis.speed_extremes`` and ``located_first_contact_time``, frames 0.01 T apart;
with the interpolation-error estimates and the time of the maximum), the midpoint shift at
t_end, the largest deviation of V(t)/V_perp (the Rust velocities at the frames) from the
63-ring dense history, wall time, peak memory, BDF steps, rhs, Jacobian and LU counts. The
31-ring quiescent case is also run exactly by conjugate gradients at every rhs (mode "exact"),
to compare the solver's work (steps, Jacobians, LU factorizations) with the dense mode.

    python examples/deep_obstacle.py [--quick] [--cached-only]     (quick: 1, 5, 15 rings, 8 T)
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from _common import HERE, output_dir, parse_args, speed_events, write_table
from fiberrs import Case, Simulation, UniformFlow, analysis, catalog

T_END = 12.0  # T: the catalog's Set I duration
#: Frames 0.01 T apart: the speed's contact dip is about 0.1 T wide, and its located minimum
#: (``analysis.speed_extremes``) needs the frames to resolve it (interpolation error ~ h^4).
N_FRAMES = 1201
#: Rings of Set I at D_O/L = 4: D_O = sqrt(3) a_O (n - 1) + 2 a_O (SPEC §11.3).
FULL_DEPTH_RINGS = 569


def cache_dir() -> Path:
    """Where the runs are cached: ``$FIBERRS_CACHE_DIR/deep_obstacle`` (the examples' cache,
    ``examples/output/.cache`` by default)."""
    return Path(os.environ.get("FIBERRS_CACHE_DIR", HERE / "output" / ".cache")) / "deep_obstacle"


def case_for(condition: str, n_rings: int, mode: str) -> Case:
    """The Set I case of a condition at a depth; ``mode`` "dense" (exact, one dense
    factorization), "exact" (exact, conjugate gradients at every rhs, the Jacobian from the
    central 15 rings) or "nearK" (iterative solver, the fiber-induced response from the central
    K rings, the flow response from the whole obstacle)."""
    base = catalog.case("set1-gliding").replace(n_rings=n_rings)
    if condition == "settling+flow":
        base = base.replace(flow=UniformFlow((0.0, -base.v_perp, 0.0)))
    if mode == "dense":
        return base.replace(obstacle_solver="dense")
    if mode == "exact":
        return base.replace(obstacle_solver="iterative", constraint_rings="all")
    return base.replace(obstacle_solver="iterative", constraint_rings=int(mode[4:]))


def run_one(condition: str, n_rings: int, mode: str, t_end: float, n_frames: int) -> None:
    """One run (in this process); writes its npz and json to the cache."""
    case = case_for(condition, n_rings, mode)
    sim = Simulation(case)
    res = sim.run(t_end, n_frames=n_frames)
    tag = f"{condition}-{n_rings}-{mode}-{t_end:g}"
    cache = cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    ev = speed_events(res, case.v_perp)
    v = np.linalg.norm(analysis.center_of_mass_motion(res).velocity, axis=1) / case.v_perp
    x_cm = analysis.center_of_mass(res)[:, 0]
    np.savez(cache / f"{tag}.npz", t=res.times, v=v)
    info = {
        "condition": condition,
        "n_rings": n_rings,
        "mode": mode,
        "N_O": int(res.obstacle_radii.size),
        "outcome": analysis.classify(res),
        **ev,
        "dx": float(x_cm[-1] - x_cm[0]),
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "obstacle_mode": {
            k: str(val) for k, val in dict(getattr(sim.system, "obstacle_mode", {})).items()
        },
        **res.stats.as_dict(),
    }
    (cache / f"{tag}.json").write_text(json.dumps(info, indent=1))


def is_cached(condition: str, n_rings: int, mode: str, t_end: float) -> bool:
    """Whether the run is in the cache."""
    return (cache_dir() / f"{condition}-{n_rings}-{mode}-{t_end:g}.json").exists()


def cached(condition: str, n_rings: int, mode: str, t_end: float, n_frames: int) -> dict:
    """The cached run, running it in a subprocess first if needed."""
    tag = f"{condition}-{n_rings}-{mode}-{t_end:g}"
    path = cache_dir() / f"{tag}.json"
    if not path.exists():
        # This script again, in a child process (``sys.argv[0]``: sphinx-gallery, which runs
        # the examples for the documentation, sets it but not ``__file__``).
        cmd = [sys.executable, sys.argv[0], "--one", condition, str(n_rings), mode]
        cmd += [str(t_end), str(n_frames)]
        print("running", " ".join(cmd[2:]), flush=True)
        subprocess.run(cmd, check=True)
    info = json.loads(path.read_text())
    with np.load(cache_dir() / f"{tag}.npz") as z:
        info["t"], info["v"] = z["t"], z["v"]
    return info


def main() -> None:
    args = parse_args(
        __doc__,
        extra=lambda ap: ap.add_argument(
            "--cached-only",
            action="store_true",
            help="tabulate only the runs already in the cache (the others are left out)",
        ),
    )
    out = output_dir(args, "deep_obstacle")
    if args.gallery:
        dense = [(1, "dense"), (3, "dense")]
        runs = {"settling": [*dense, (3, "near1")], "settling+flow": dense}
        t_end, n_frames = 6.0, 61
    elif args.quick:
        dense = [(1, "dense"), (5, "dense"), (15, "dense")]
        runs = {"settling": [*dense, (15, "exact"), (63, "near5")], "settling+flow": dense}
        t_end, n_frames = 8.0, 81
    else:
        dense = [(n, "dense") for n in (1, 5, 15, 31, 63)]
        deep = (FULL_DEPTH_RINGS, "near31")
        runs = {
            "settling": [*dense, (31, "exact"), deep],
            "settling+flow": [*dense, deep, (FULL_DEPTH_RINGS, "near63")],
        }
        t_end, n_frames = T_END, N_FRAMES
    conditions = ["settling", "settling+flow"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    rows = []
    for ax, cond in zip(axes, conditions, strict=True):
        if args.cached_only:
            present = [(n, m) for n, m in runs[cond] if is_cached(cond, n, m, t_end)]
            for n, m in sorted(set(runs[cond]) - set(present)):
                print(f"not in the cache, left out: {cond} {n} rings {m}")
            runs[cond] = present
        infos = [cached(cond, n, mode, t_end, n_frames) for n, mode in runs[cond]]
        ref = max((i for i in infos if i["mode"] == "dense"), key=lambda i: i["n_rings"])
        for info in infos:
            dev = float(np.max(np.abs(info["v"] - ref["v"])))
            label = f"{info['n_rings']} rings ({info['N_O']} beads, {info['mode']})"
            style = (
                "--" if info["mode"].startswith("near") else ":" if info["mode"] == "exact" else "-"
            )
            ax.plot(info["t"], info["v"], style, lw=1.2, label=label)
            rows.append(
                [
                    cond,
                    info["n_rings"],
                    info["N_O"],
                    info["mode"],
                    info["outcome"],
                    info["V0"],
                    info["Vmin"],
                    info["err_Vmin"],
                    info["Vmax"],
                    info["err_Vmax"],
                    info["t_Vmax"],
                    float(info["v"][-1]),
                    info["t_contact"],
                    info["dx"],
                    dev,
                    info["wall_time"],
                    info["peak_rss_gib"],
                    info["n_steps"],
                    info["n_rhs"],
                    info["n_jacobian"],
                    info["n_lu"],
                ]
            )
            print(
                f"{cond:14s} {info['n_rings']:4d} rings {info['mode']:5s}: V0 {info['V0']:.4f}"
                f" Vmin {info['Vmin']:.4f} Vmax {info['Vmax']:.4f} t_c "
                f"{info['t_contact']:.2f} dx {info['dx']:+.4f} max|V-V({ref['n_rings']})| "
                f"{dev:.4f} ({info['wall_time']:.0f} s, {info['peak_rss_gib']:.2f} GiB)"
            )
        ax.set_title(cond)
        ax.set_xlabel("t / T")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("V / V_perp")
    fig.tight_layout()
    fig.savefig(out / "deep_obstacle.png", dpi=110)
    print(f"wrote {out / 'deep_obstacle.png'}")
    header = [
        "condition",
        "n_rings",
        "N_O",
        "mode",
        "outcome",
        "V0/Vperp",
        "Vmin/Vperp (contact, located)",
        "err Vmin/Vperp",
        "Vmax/Vperp (located)",
        "err Vmax/Vperp",
        "t_Vmax/T",
        "Vend/Vperp",
        "t_first_contact/T (located)",
        "delta_x/L (t_end)",
        "max|V-V(deepest dense)|/Vperp",
        "wall_s",
        "peak_rss_GiB",
        "bdf_steps",
        "n_rhs",
        "n_jacobian",
        "n_lu",
    ]
    write_table(out / "deep_obstacle.csv", header, rows)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--one":
        cond, n, mode, t_end, n_frames = sys.argv[2:7]
        run_one(cond, int(n), mode, float(t_end), int(n_frames))
    else:
        main()
