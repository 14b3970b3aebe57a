"""Fig. 8: sorting fibers in a lattice of obstacles
================================================

Fig. 8 of the paper: sorting fibers in a lattice of obstacles.

The unit cell of a centred square lattice of circles of width omega (SPEC §5.4, A25): obstacles at
(0, 0) and (+-1.0607, +-1.0607) omega, one slice each, alpha = 2, ds/C = 0.01 (touching beads;
the paper's 0.02 leaves gaps, see DS_OVER_C); fibers released horizontally at D = (0.05, 5) L
from the centre obstacle. Scenarios:
(a) xi = 2, Be = 200 vs 1000 (paper: separation 2.13 L after one cell);
(b) same EI: xi = 1, Be = 200 vs xi = 2, Be = 1600 (paper: dx/L = 0.7 and 5e-4);
(c) same Be = 200: xi = 1 vs 2 (paper: separation 2.84 L);
(d) Be = 200, xi = 2 on K = -0.3 vs K = 0 cells (paper: residence 15 T vs 10 T).
Lateral positions are reported in units of omega (shared by all fibers) and of each fiber's L,
"after one cell" (where the centre of mass crosses the bottom of the lower obstacles,
y = -(1.0607 + 0.5) omega) and at t = 30 T and 60 T (the ends of the quick and full modes); the
paper does not say where it measures (SPEC A25), so fig8_scenarios.csv gives all three. The
five runs go through fiberrs.sweep.run_cases (two worker processes by default). --gallery is
--quick with the Rust integrator (the five runs over the five-post cell take about 100 s on 2
cores: 1,500 obstacle unknowns in every solve).

    python examples/fig8_sorting.py [--quick]
"""

from __future__ import annotations

import fiberrs
import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, sweep_store, write_table
from fiberrs import Case, Fiber, Scene, analysis, catalog, geometry
from fiberrs.sweep import run_cases

SQRT_HALF = np.sqrt(0.5)
# The paper states ds/C = 0.02 with alpha = 2 for Fig. 8 (SPEC §5.4). With N_F = round(200 xi/pi)
# that spaces the obstacle beads 4 a_O apart, a surface gap of 4a that a fiber bead slips through
# (fiberrs refuses such an obstacle). ds/C = 0.01 gives touching beads, as in Figs. 3-7.
DS_OVER_C = 0.01
#: Times (T) at which the lateral displacements are also reported.
TIMES = (30.0, 60.0)
#: (label, xi, Be, K) of the five runs.
RUNS = [
    ("xi2-Be200", 2.0, 200.0, 0.0),
    ("xi2-Be1000", 2.0, 1000.0, 0.0),
    ("xi1-Be200", 1.0, 200.0, 0.0),
    ("xi2-Be1600", 2.0, 1600.0, 0.0),
    ("xi2-Be200-K-0.3", 2.0, 200.0, -0.3),
]


def scene(xi: float, Be: float, K: float) -> Scene:
    """One fiber (N_F = round(200 xi / pi), equilibrium shape, released at D = (0.05, 5) L)
    above the lattice cell of obstacles of width omega = L / xi and shape K."""
    n = catalog.paper_n_beads(xi)
    case = Case(n_beads=n, Be=Be, xi=xi, alpha=2, Dx_over_L=0.05, Dy_over_L=5)
    shape = case.place(fiberrs.equilibrium_shape(n, Be))
    fiber = Fiber(shape, case.fiber_radius, case.bending_modulus, 1.0, case.stretching_modulus)
    cell = geometry.sorting_lattice(
        case.obstacle_width, case.obstacle_bead_radius, K=K, ds_over_C=DS_OVER_C
    )
    return Scene(fibers=[fiber], obstacles=cell)


def lateral(res: fiberrs.Result, xi: float) -> dict:
    """Lateral displacements of the centre of mass from its start, in L (and omega = L/xi):
    at the cell exit (y = -(d + omega/2), interpolated between frames; NaN if never reached)
    and at each of TIMES (NaN beyond the run)."""
    com = analysis.center_of_mass(res)
    width = 1.0 / xi
    y_exit = -(1.5 * width * SQRT_HALF + 0.5 * width)
    below = np.flatnonzero(com[:, 1] <= y_exit)
    x_exit = float("nan")
    if below.size and below[0] > 0:
        k = int(below[0])
        w = (com[k - 1, 1] - y_exit) / (com[k - 1, 1] - com[k, 1])
        x_exit = float(com[k - 1, 0] + w * (com[k, 0] - com[k - 1, 0]) - com[0, 0])
    out = {"com": com, "x_exit_L": x_exit, "x_exit_omega": x_exit * xi}
    t = res.times
    for T in TIMES:
        x = float(np.interp(T, t, com[:, 0]) - com[0, 0]) if T <= t[-1] + 1e-9 else float("nan")
        out[f"x_{T:g}_L"], out[f"x_{T:g}_omega"] = x, x * xi
    return out


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig8")
    t_end = 30.0 if args.quick else 60.0
    with sweep_store(args, "fig8") as store:
        sw = run_cases(
            [scene(xi, Be, K) for _, xi, Be, K in RUNS],
            store,
            t_end,
            n_frames=int(t_end * 5) + 1,
            labels=[lab for lab, *_ in RUNS],
            name="fig8",
            integrator=args.integrator,
        )
        if sw.counts.get("completed", 0) != len(RUNS):
            raise SystemExit(f"runs did not complete:\n{sw.table[['label', 'status', 'message']]}")
        results = {}
        for (label, xi, Be, K), res, row in zip(
            RUNS, sw.results(), sw.table.itertuples(), strict=True
        ):
            results[label] = {
                "label": label,
                "xi": xi,
                "Be": Be,
                "K": K,
                "outcome": row.outcome,
                "residence": row.residence_time,
                "wall": row.wall_time,
                "obstacles_omega": res.obstacle_positions[:, :2] * xi,
                **lateral(res, xi),
            }
    when = ["exit"] + [f"{T:g}" for T in TIMES]
    rows = [
        [r["label"], r["xi"], r["Be"], r["K"], r["outcome"]]
        + [r[f"x_{w}_{u}"] for w in when for u in ("L", "omega")]
        + [r["residence"], r["wall"]]
        for r in results.values()
    ]
    for row in rows:
        print(row)
    write_table(
        out / "fig8_runs.csv",
        ["run", "xi", "Be", "K", "outcome"]
        + [f"dx_{w if w == 'exit' else w + 'T'}_over_{u}" for w in when for u in ("L", "omega")]
        + ["residence_T", "wall_s"],
        rows,
    )

    def sep(a: str, b: str, w: str) -> float:
        return abs(results[a][f"x_{w}_omega"] - results[b][f"x_{w}_omega"])

    def dx(a: str, w: str) -> float:
        return results[a][f"x_{w}_L"]

    scen = [
        ["(a) xi=2: Be 200 vs 1000", "separation", "omega", "2.13 L"]
        + [sep("xi2-Be200", "xi2-Be1000", w) for w in when],
        ["(b) same EI: xi=1 Be=200 vs xi=2 Be=1600", "separation", "omega", ""]
        + [sep("xi1-Be200", "xi2-Be1600", w) for w in when],
        ["(b) xi=1 Be=200", "dx", "L", "0.7"] + [dx("xi1-Be200", w) for w in when],
        ["(b) xi=2 Be=1600", "dx", "L", "5e-4"] + [dx("xi2-Be1600", w) for w in when],
        ["(c) Be=200: xi=1 vs 2", "separation", "omega", "2.84 L"]
        + [sep("xi1-Be200", "xi2-Be200", w) for w in when],
        ["(d) K=-0.3 cells", "residence", "T", "15 T"]
        + [results["xi2-Be200-K-0.3"]["residence"], "", ""],
        ["(d) K=0 cells", "residence", "T", "10 T"] + [results["xi2-Be200"]["residence"], "", ""],
    ]
    write_table(
        out / "fig8_scenarios.csv",
        ["scenario", "quantity", "unit", "paper", "cell_exit"] + [f"t_{T:g}T" for T in TIMES],
        scen,
    )
    fig, axes = plt.subplots(1, 4, figsize=(16, 6))
    pairs = [
        ("xi2-Be200", "xi2-Be1000"),
        ("xi1-Be200", "xi2-Be1600"),
        ("xi1-Be200", "xi2-Be200"),
        ("xi2-Be200", "xi2-Be200-K-0.3"),
    ]
    titles = [scen[i][0] for i in (0, 1, 4, 5)]
    for ax, (a, b), title in zip(axes, pairs, titles, strict=True):
        for lab in (a, b):
            r = results[lab]
            xi = r["xi"]
            ax.plot(r["com"][:, 0] * xi, r["com"][:, 1] * xi, label=lab)
        ob = results[b]["obstacles_omega"]
        ax.plot(ob[:, 0], ob[:, 1], ".", ms=2, color="tab:red")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_ylim(-8.0, 6.0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x / omega")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("y / omega")
    fig.tight_layout()
    fig.savefig(out / "fig8.png", dpi=110)
    print(f"wrote {out / 'fig8.png'}")


if __name__ == "__main__":
    main()
