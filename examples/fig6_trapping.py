"""Fig. 6: trapping maps
=====================

Fig. 6 of the paper: trapping maps.

xi = 2 (N_F = 127), one slice of 100 beads (ds/C = 0.01), alpha = 2, D_y/L = 5; K in
{-0.6, -0.3, 0, 0.3, 0.6}, Be in {10, 100, 200, 1000}; the number of trapping events over the
offsets D_x/L in [0, 0.5] (51 offsets in full mode, 11 with --quick), through `fiberrs.sweep`
(a resumable store under the output folder: re-running skips finished runs). t_end = 40 T: the
fiber reaches the obstacle at t ~ 10 T and the trapped/glided decision needs 5 T of stationary
contact. Also the final centrelines of the trapped fibers per (Be, K) (fig6_centrelines.png).
Paper: at Be = 10 the trapping events fall from K = -0.6 to 0.6; at Be = 1000 trapping is mostly
on K = +-0.6; at Be = 100 and 200 trapping is reduced on -0.6, increased on -0.3, and more likely
on 0.6 than on 0.3.

    python examples/fig6_trapping.py [--quick] [--integrator rust]
"""

from __future__ import annotations

from pathlib import Path

import fiberrs
import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, write_table
from fiberrs import catalog
from fiberrs.plotting import plot_obstacles
from fiberrs.sweep import plot_trapping_map, trapping_counts


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig6")
    n_dx = 2 if args.gallery else 11 if args.quick else 51
    base = catalog.case("fig6-trapping")
    grid = {
        "K": [-0.6, 0.6] if args.gallery else [-0.6, -0.3, 0.0, 0.3, 0.6],
        "Be": [100.0, 1000.0] if args.gallery else [10.0, 100.0, 200.0, 1000.0],
        "Dx_over_L": list(np.round(np.linspace(0.0, 0.5, n_dx), 12)),
    }
    t_end = 25.0 if args.gallery else 40.0
    res = fiberrs.sweep(
        base,
        grid,
        out / "store",
        t_end=t_end,
        n_frames=int(t_end * 4) + 1,
        integrator=args.integrator,
    )
    table = res.table
    table.to_csv(out / "fig6_runs.csv", index=False)
    counts = trapping_counts(res)
    write_table(
        out / "fig6_counts.csv",
        ["K", "Be", "n_runs", "n_trapped", "trapping_probability"],
        counts[["K", "Be", "n_runs", "n_trapped", "trapping_probability"]].itertuples(index=False),
    )
    print(counts.pivot(index="Be", columns="K", values="n_trapped"))
    print(
        "status:",
        table["status"].value_counts().to_dict(),
        "outcomes:",
        table["outcome"].value_counts().to_dict(),
    )
    fig, ax = plt.subplots(figsize=(7, 5))
    plot_trapping_map(res, x="K", y="Be", ax=ax)
    ax.set_title(f"Trapping events over {n_dx} offsets D_x/L in [0, 0.5] (xi = 2)")
    fig.tight_layout()
    fig.savefig(out / "fig6.png", dpi=110)
    print(f"wrote {out / 'fig6.png'}")
    plot_trapped_centrelines(res, out)


def plot_trapped_centrelines(res: fiberrs.sweep.SweepResult, out: Path) -> None:
    """The distribution of trapped fiber centrelines (final frames), one panel per (Be, K)."""
    table = res.table
    bes = sorted(table.Be.unique())
    ks = sorted(table.K.unique())
    fig, axes = plt.subplots(
        len(bes), len(ks), figsize=(3.2 * len(ks), 2.2 * len(bes)), squeeze=False
    )
    for i, Be in enumerate(bes):
        for j, K in enumerate(ks):
            ax = axes[i, j]
            sel = table[np.isclose(table.Be, Be) & np.isclose(table.K, K)]
            trapped = sel[sel.outcome == "trapped"]
            first = True
            for rid in trapped.run_id:
                run = res.load(str(rid))
                if first:
                    plot_obstacles(run, ax)
                    first = False
                r = np.asarray(run.positions)[-1]
                ax.plot(r[:, 0], r[:, 1], color="tab:blue", alpha=0.5, linewidth=1.0)
            if first:
                ax.text(0.5, 0.5, "no trapping", transform=ax.transAxes, ha="center")
            ax.set_xlim(-0.75, 0.75)
            ax.set_ylim(-0.5, 0.5)
            ax.set_aspect("equal", adjustable="box")  # fixed limits: the box adapts
            ax.set_title(f"Be={Be:g}, K={K:g}: {len(trapped)}/{len(sel)}", fontsize=8)
            ax.tick_params(labelsize=6)
            ax.set_xlabel("")
            ax.set_ylabel("")
    fig.tight_layout()
    fig.savefig(out / "fig6_centrelines.png", dpi=100)
    print(f"wrote {out / 'fig6_centrelines.png'}")


if __name__ == "__main__":
    main()
