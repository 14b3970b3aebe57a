"""Fig. 8 of the paper: sorting fibers in a lattice of obstacles.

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
y = -(1.0607 + 0.5) omega; the separations use this) and at t_end.

    python examples/fig8_sorting.py [--quick]
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import fiberrs
import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, write_table
from fiberrs import Case, Fiber, Scene, Simulation, analysis, geometry

SQRT_HALF = np.sqrt(0.5)
# The paper states ds/C = 0.02 with alpha = 2 for Fig. 8 (SPEC §5.4). With N_F = round(200 xi/pi)
# that spaces the obstacle beads 4 a_O apart, a surface gap of 4a that a fiber bead slips through
# (fiberrs refuses such an obstacle). ds/C = 0.01 gives touching beads, as in Figs. 3-7.
DS_OVER_C = 0.01


def lattice(K: float, width: float, bead_radius: float) -> list[geometry.Obstacle]:
    d = 1.5 * width * SQRT_HALF
    centres = [(0.0, 0.0), (-d, d), (d, d), (-d, -d), (d, -d)]
    return [
        geometry.conformal_obstacle(K, width, bead_radius, ds_over_C=DS_OVER_C, center=c)
        for c in centres
    ]


def run_one(params: tuple[str, float, float, float, float]) -> dict:
    label, xi, Be, K, t_end = params
    n = int(round(200 * xi / np.pi))
    case = Case(n_beads=n, Be=Be, xi=xi, alpha=2, Dx_over_L=0.05, Dy_over_L=5)
    shape = case.place(fiberrs.equilibrium_shape(n, Be))
    fiber = Fiber(shape, case.fiber_radius, case.bending_modulus, 1.0, case.stretching_modulus)
    scene = Scene(fibers=[fiber], obstacles=lattice(K, 1.0 / xi, 2.0 * case.fiber_radius))
    res = Simulation(scene).run(t_end, n_frames=int(t_end * 5) + 1)
    com = analysis.center_of_mass(res)
    # "After one cell": where the centre of mass crosses the bottom of the lower obstacles,
    # y = -(d + omega/2), interpolated between frames (NaN if it never gets there).
    width = 1.0 / xi
    y_exit = -(1.5 * width * SQRT_HALF + 0.5 * width)
    below = np.flatnonzero(com[:, 1] <= y_exit)
    x_exit = float("nan")
    if below.size and below[0] > 0:
        k = int(below[0])
        w = (com[k - 1, 1] - y_exit) / (com[k - 1, 1] - com[k, 1])
        x_exit = float(com[k - 1, 0] + w * (com[k, 0] - com[k - 1, 0]) - com[0, 0])
    return {
        "label": label,
        "xi": xi,
        "Be": Be,
        "K": K,
        "com": com,
        "x_end_L": com[-1, 0] - com[0, 0],
        "x_end_omega": (com[-1, 0] - com[0, 0]) * xi,
        "x_exit_L": x_exit,
        "x_exit_omega": x_exit * xi,
        "residence": analysis.residence_time(res),
        "outcome": analysis.classify(res),
        "wall": res.stats.wall_time,
        "obstacles_omega": res.obstacle_positions[:, :2] * xi,
    }


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig8")
    t_end = 30.0 if args.quick else 60.0
    jobs = [
        ("xi2-Be200", 2.0, 200.0, 0.0, t_end),
        ("xi2-Be1000", 2.0, 1000.0, 0.0, t_end),
        ("xi1-Be200", 1.0, 200.0, 0.0, t_end),
        ("xi2-Be1600", 2.0, 1600.0, 0.0, t_end),
        ("xi2-Be200-K-0.3", 2.0, 200.0, -0.3, t_end),
    ]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = {r["label"]: r for r in pool.map(run_one, jobs)}
    rows = [
        [
            r["label"],
            r["xi"],
            r["Be"],
            r["K"],
            r["outcome"],
            r["x_exit_L"],
            r["x_exit_omega"],
            r["x_end_L"],
            r["x_end_omega"],
            r["residence"],
            r["wall"],
        ]
        for r in results.values()
    ]
    for row in rows:
        print(row)
    write_table(
        out / "fig8_runs.csv",
        ["run", "xi", "Be", "K", "outcome", "dx_exit_over_L", "dx_exit_over_omega"]
        + ["dx_end_over_L", "dx_end_over_omega", "residence_T", "wall_s"],
        rows,
    )

    def sep(a: str, b: str) -> float:
        return abs(results[a]["x_exit_omega"] - results[b]["x_exit_omega"])

    scen = [
        ["(a) xi=2: Be 200 vs 1000", sep("xi2-Be200", "xi2-Be1000"), "2.13 L"],
        [
            "(b) same EI: xi=1 Be=200 vs xi=2 Be=1600",
            sep("xi1-Be200", "xi2-Be1600"),
            "dx/L = 0.7 and 5e-4",
        ],
        ["(c) Be=200: xi=1 vs 2", sep("xi1-Be200", "xi2-Be200"), "2.84 L"],
        [
            "(d) residence K=-0.3 vs K=0 (T)",
            results["xi2-Be200-K-0.3"]["residence"],
            "15 T vs 10 T",
        ],
    ]
    write_table(
        out / "fig8_scenarios.csv", ["scenario", "fiberrs (omega, or T for d)", "paper"], scen
    )
    fig, axes = plt.subplots(1, 4, figsize=(16, 6))
    pairs = [
        ("xi2-Be200", "xi2-Be1000"),
        ("xi1-Be200", "xi2-Be1600"),
        ("xi1-Be200", "xi2-Be200"),
        ("xi2-Be200", "xi2-Be200-K-0.3"),
    ]
    for ax, (a, b), s in zip(axes, pairs, scen, strict=False):
        for lab in (a, b):
            r = results[lab]
            xi = r["xi"]
            ax.plot(r["com"][:, 0] * xi, r["com"][:, 1] * xi, label=lab)
        ob = results[b]["obstacles_omega"]
        ax.plot(ob[:, 0], ob[:, 1], ".", ms=2, color="tab:red")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_ylim(-8.0, 6.0)
        ax.set_title(s[0], fontsize=9)
        ax.set_xlabel("x / omega")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("y / omega")
    fig.tight_layout()
    fig.savefig(out / "fig8.png", dpi=110)
    print(f"wrote {out / 'fig8.png'}")


if __name__ == "__main__":
    main()
