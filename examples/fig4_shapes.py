"""Fig. 4: the obstacle shape changes the trajectory
=================================================

Fig. 4 of the paper: the obstacle shape changes the trajectory.

xi = 1 (N_F = 64), D = (0.05, 5) L, ds/C = 0.01, alpha = 2, one slice; K = 0, 0.3, 0.6 at
Be = 100 and Be = 1000. Paper: at Be = 100 the shift is largest for K = 0 and 0.3 and smallest for
0.6; at Be = 1000 it is largest for K = 0.6, after a plateau of prolonged adherence; the exit
angle is typically below pi/6. Also fig4_resolution.csv: the Be = 1000 runs again at
ds/C = 0.02, 0.005, 0.0025 (alpha = 4, 1, 0.5, touching beads), since the exit there is set by the
bead roughness of the obstacle.

The runs go through fiberrs.sweep.run_cases (two worker processes by default).

    python examples/fig4_shapes.py [--quick]
"""

from __future__ import annotations

import matplotlib.pyplot as plt
from _common import output_dir, parse_args, sweep_store, write_table
from fiberrs import Case, Result, analysis
from fiberrs.sweep import run_cases


def case(Be: float, K: float, ds_over_C: float, alpha: float) -> Case:
    """xi = 1 (N_F = 64), D = (0.05, 5) L, one slice."""
    return Case(
        n_beads=64,
        Be=Be,
        xi=1.0,
        K=K,
        alpha=alpha,
        ds_over_C=ds_over_C,
        Dx_over_L=0.05,
        Dy_over_L=5,
    )


def readings(res: Result, params: tuple[float, float, float, float]) -> dict:
    """Outcome, centre-of-mass path, lateral shift and residence time of one run."""
    Be, K, ds_over_C, alpha = params
    out = {
        "Be": Be,
        "K": K,
        "ds_over_C": ds_over_C,
        "alpha": alpha,
        "outcome": analysis.classify(res),
        "wall": res.stats.wall_time,
        "com": analysis.center_of_mass(res),
        "t": res.times,
    }
    try:
        s = analysis.lateral_shift(res)
        out.update(
            dx=s.delta_x,
            theta0=s.theta0,
            converged=s.converged,
            residence=analysis.residence_time(res),
        )
    except ValueError as exc:  # still in contact at the end
        out.update(
            dx=float("nan"),
            theta0=float("nan"),
            converged=False,
            residence=float("nan"),
            note=str(exc),
        )
    return out


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig4")
    t_end = 25.0 if args.gallery else 60.0 if args.quick else 150.0
    ks = (0.6,) if args.gallery else (0.0, 0.3, 0.6)  # gallery: one obstacle shape per panel
    jobs = [(Be, K, 0.01, 2.0) for Be in (100.0, 1000.0) for K in ks]
    # Obstacle-resolution check of the Be = 1000 panel (touching beads: alpha follows ds/C).
    res_ks = () if args.gallery else (0.6,) if args.quick else (0.0, 0.3, 0.6)
    res_ds = (
        ((0.02, 4.0), (0.005, 1.0)) if args.quick else ((0.02, 4.0), (0.005, 1.0), (0.0025, 0.5))
    )
    res_jobs = [(1000.0, K, ds, a) for K in res_ks for ds, a in res_ds]
    with sweep_store(args, "fig4") as store:
        sw = run_cases(
            [case(*p) for p in jobs + res_jobs],
            store,
            t_end,
            int(t_end * 4) + 1,
            name="fig4",
            integrator=args.integrator,
        )
        if sw.counts.get("completed", 0) != len(sw.table):
            raise SystemExit(f"runs did not complete:\n{sw.table[['status', 'message']]}")
        results = [readings(r, p) for r, p in zip(sw.results(), jobs + res_jobs, strict=True)]
    resolution = results[len(jobs) :]
    results = results[: len(jobs)]
    write_table(
        out / "fig4_resolution.csv",
        ["Be", "K", "ds_over_C", "alpha", "outcome", "theta0", "dx_over_L", "residence_T"],
        [
            [r["Be"], r["K"], r["ds_over_C"], r["alpha"], r["outcome"], r["theta0"], r["dx"]]
            + [r["residence"]]
            for r in sorted(
                resolution + [r for r in results if r["Be"] == 1000.0],
                key=lambda r: (r["K"], -r["ds_over_C"]),
            )
        ],
    )
    fig, axes = plt.subplots(1, 2, figsize=(12, 6), sharey=True)
    rows = []
    for r in results:
        ax = axes[0 if r["Be"] == 100.0 else 1]
        ax.plot(r["com"][:, 0], r["com"][:, 1], label=f"K = {r['K']:g}: dx/L = {r['dx']:.2f}")
        rows.append(
            [
                r["Be"],
                r["K"],
                r["outcome"],
                r["theta0"],
                r["dx"],
                r["converged"],
                r["residence"],
                r["wall"],
            ]
        )
        print(rows[-1])
    for ax, Be in zip(axes, (100, 1000), strict=False):
        ax.set_title(f"Be = {Be}, xi = 1")
        ax.set_xlabel("x_cm / L")
        ax.legend()
        ax.plot([0], [0], "ko")
    axes[0].set_ylabel("y_cm / L")
    fig.tight_layout()
    fig.savefig(out / "fig4.png", dpi=110)
    print(f"wrote {out / 'fig4.png'}")
    write_table(
        out / "fig4.csv",
        ["Be", "K", "outcome", "theta0", "dx_over_L", "converged", "residence_T", "wall_s"],
        rows,
    )


if __name__ == "__main__":
    main()
