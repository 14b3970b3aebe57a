"""A flow-driven trapping map
==========================

A flow-driven gliding/trapping map: the Fig. 6 sweep with the fiber carried by a flow.

The Fig. 6 geometry (catalog ``fig6-trapping``: xi = 2, alpha = 2, one slice of 100 beads) at
N_F = 64, a neutrally buoyant fiber (weight 0), straight and horizontal at release (a free fiber
in a uniform flow only translates, so it has no bent equilibrium shape), D_y = 2 L, in a uniform
flow ``u = -U e_y`` with ``U = V_perp``. Grid: K in {-0.6, -0.3, 0, 0.3, 0.6}, Be in {10, 100,
200, 1000} (the elasto-viscous number ``mu = 8 pi U Be`` then spans 1e2 ... 1e4), D_x/L in 11
offsets in [0, 0.5] (--quick: K in {-0.6, 0, 0.6}, Be in {10, 1000}, 3 offsets). t_end = 25 T:
contact at t ~ 5 T, and the trapped/glided decision needs 5 T of stationary contact.

The runs go through `fiberrs.sweep` (a local dask cluster; the table carries the flow as its
repr and its components, e.g. `flow_velocity_y`); the map and counts are the sweep module's
`trapping_counts` and `plot_trapping_map`.

Outputs: flow_map.png (trapping map, K against Be / mu), flow_map_counts.csv (trapping events per
(K, Be) with mu), flow_map_runs.csv (one row per run), and, where the full Fig. 6 table exists,
flow_map_vs_fig6.csv (trapping probability with flow against gravity, per (K, Be)).

    python examples/flow_map.py [--quick]
"""

from __future__ import annotations

import math

import fiberrs
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from _common import HERE, Timer, output_dir, parse_args, sweep_store, write_table
from fiberrs import catalog
from fiberrs.sweep import plot_trapping_map, trapping_counts

N_BEADS = 64
DY_OVER_L = 2.0
T_END = 25.0


def base_case() -> fiberrs.Case:
    """The neutrally buoyant Fig. 6 fiber in the uniform flow ``-V_perp e_y``."""
    case = catalog.case(
        "fig6-trapping",
        n_beads=N_BEADS,
        Dy_over_L=DY_OVER_L,
        initial_shape="straight",
        weight=0.0,
    )
    return case.replace(flow=fiberrs.UniformFlow((0.0, -case.v_perp, 0.0)))


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "flow_map")
    base = base_case()
    u = base.flow.speed
    if args.gallery:
        grid = {"K": [-0.6, 0.6], "Be": [10.0, 1000.0], "Dx_over_L": [0.0]}
    elif args.quick:
        grid = {"K": [-0.6, 0.0, 0.6], "Be": [10.0, 1000.0], "Dx_over_L": [0.0, 0.25, 0.5]}
    else:
        grid = {
            "K": [-0.6, -0.3, 0.0, 0.3, 0.6],
            "Be": [10.0, 100.0, 200.0, 1000.0],
            "Dx_over_L": list(np.round(np.linspace(0.0, 0.5, 11), 12)),
        }
    with Timer() as tm, sweep_store(args, "flow_map") as store:
        table = fiberrs.sweep(base, grid, store, t_end=T_END, n_frames=101).table
    res = table
    print(f"{len(table)} runs in {tm.seconds:.1f} s")
    table.to_csv(out / "flow_map_runs.csv", index=False)
    counts = trapping_counts(res)
    counts["mu"] = 8.0 * math.pi * u * counts["Be"]
    write_table(
        out / "flow_map_counts.csv",
        ["K", "Be", "mu", "n_runs", "n_trapped", "trapping_probability"],
        counts[["K", "Be", "mu", "n_runs", "n_trapped", "trapping_probability"]].itertuples(
            index=False
        ),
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
    n_dx = len(grid["Dx_over_L"])
    ax.set_title(
        f"Carried by U = V_perp (weight 0): trapping over {n_dx} offsets D_x/L in [0, 0.5]\n"
        f"mu = 8 pi U Be = {8 * math.pi * u:.3g} Be (xi = 2, N_F = {N_BEADS})",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out / "flow_map.png", dpi=110)
    print(f"wrote {out / 'flow_map.png'}")
    fig6 = HERE / "output" / "fig6" / "fig6_counts.csv"
    if fig6.exists():
        grav = pd.read_csv(fig6)
        both = counts.merge(grav, on=["K", "Be"], suffixes=("_flow", "_gravity"))
        write_table(
            out / "flow_map_vs_fig6.csv",
            ["K", "Be", "mu", "P_trapped (flow)", "P_trapped (gravity, Fig. 6)"],
            both[
                ["K", "Be", "mu", "trapping_probability_flow", "trapping_probability_gravity"]
            ].itertuples(index=False),
        )


if __name__ == "__main__":
    main()
