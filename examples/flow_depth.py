"""Obstacle depth in an ambient flow
=================================

The paper's conjecture on obstacle depth with an ambient flow (seed, discussion of Fig. 2).

"In the case of a fiber transported by a convective ... flow, the fiber velocity would be
strongly correlated to the obstacle depth." The Set I case (catalog ``set1-gliding``: N_F = 75,
Be = 200, xi = 7.71, circle, D = (0.25, 1.75) L) for obstacle depths n_rings in {1, 5, 15, 31}
(full; {1, 5} with --quick) in three conditions:

* ``settling``: weight 1, quiescent fluid (the paper's Fig. 2 case);
* ``settling+flow``: weight 1 and a uniform flow ``u = -U e_y`` with ``U = V_perp``;
* ``carried``: neutrally buoyant (weight 0) in the same flow (``mu = 8 pi U Be``).

Figure: V/V_perp(t) per depth, one panel per condition. Table (flow_depth.csv): per depth and
condition the V/V_perp extremes and the first-contact time located between frames
(``fiberrs.analysis.speed_extremes``, ``located_first_contact_time``; frames 0.01 T apart, the
extremes' interpolation-error estimates in their own columns), the midpoint shift delta_x/L at t_end
and the largest deviation of V(t)/V_perp from the 1-ring history; flow_depth_spread.csv: the
spread (max - min over depths) of each quantity per condition.

    python examples/flow_depth.py [--quick]
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, speed_events, write_table
from fiberrs import Case, Simulation, UniformFlow, analysis, catalog, plotting

T_END = 12.0  # T: the catalog's Set I duration; the fiber has left the obstacle well before
#: Frames 0.01 T apart: the contact dip of V is about 0.1 T wide; its located minimum
#: (``analysis.speed_extremes``) needs frames that resolve it.
N_FRAMES = 1201


def conditions(base: Case) -> dict[str, Case]:
    """The three transport conditions of the Set I case (``U = V_perp`` along ``-y``)."""
    flow = UniformFlow((0.0, -base.v_perp, 0.0))
    return {
        "settling": base.replace(weight=1.0, flow=None),
        "settling+flow": base.replace(weight=1.0, flow=flow),
        "carried": base.replace(weight=0.0, flow=flow),
    }


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "flow_depth")
    depths = [1, 3] if args.gallery else [1, 5] if args.quick else [1, 5, 15, 31]
    t_end = 6.0 if args.gallery else 8.0 if args.quick else T_END
    n_frames = 81 if args.quick else N_FRAMES
    base = catalog.case("set1-gliding")
    conds = conditions(base)
    fig, axes = plt.subplots(1, len(conds), figsize=(5.2 * len(conds), 4.2), sharey=True)
    rows = []
    for ax, (name, case) in zip(axes, conds.items(), strict=True):
        v_ref = None
        for n_rings in depths:
            with Timer() as tm:
                sim = Simulation(case.replace(n_rings=n_rings), integrator=args.integrator)
                res = sim.run(t_end, n_frames=n_frames)
            ev = speed_events(res, case.v_perp)
            u = analysis.center_of_mass_motion(res).velocity
            v = np.linalg.norm(u, axis=1) / case.v_perp
            v_ref = v if v_ref is None else v_ref
            x_cm = analysis.center_of_mass(res)[:, 0]
            rows.append(
                [
                    name,
                    n_rings,
                    res.obstacle_radii.size,
                    analysis.classify(res),
                    ev["V0"],
                    ev["Vmin"],
                    ev["Vmax"],
                    ev["t_contact"],
                    float(x_cm[-1] - x_cm[0]),
                    float(np.max(np.abs(v - v_ref))),
                    ev["err_Vmin"],
                    ev["err_Vmax"],
                    ev["t_Vmax"],
                    tm.seconds,
                ]
            )
            print(
                f"{name:14s} n_rings={n_rings:2d}: {rows[-1][3]}, V/Vperp min {ev['Vmin']:.4f} "
                f"max {ev['Vmax']:.4f}, t_contact {ev['t_contact']:.3f}, dx {rows[-1][8]:+.4f}, "
                f"max|V-V(1 ring)| {rows[-1][9]:.4f} ({tm.seconds:.1f} s)"
            )
            plotting.plot_velocity(
                res, ax=ax, label=f"n_rings = {n_rings}", shade_contact=n_rings == depths[0]
            )
        extra = "" if case.flow is None else f", U/V_perp = {case.flow_speed_ratio:.3g}"
        ax.set_title(f"{name} (weight {case.weight:g}{extra})")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "flow_depth.png", dpi=110)
    print(f"wrote {out / 'flow_depth.png'}")
    header = [
        "condition",
        "n_rings",
        "N_O",
        "outcome",
        "V0/Vperp",
        "Vmin/Vperp (contact, located)",
        "Vmax/Vperp (located)",
        "t_first_contact/T (located)",
        "delta_x/L (t_end)",
        "max|V-V(1 ring)|/Vperp",
        "err Vmin/Vperp",
        "err Vmax/Vperp",
        "t_Vmax/T",
        "wall_s",
    ]
    write_table(out / "flow_depth.csv", header, rows)
    spread_rows = []
    for name in conds:
        sel = np.array([r[4:10] for r in rows if r[0] == name], dtype=float)
        spread = np.nanmax(sel, axis=0) - np.nanmin(sel, axis=0)
        spread_rows.append([name, len(depths), *spread[1:5], float(np.nanmax(sel[:, 5]))])
        print(
            f"{name:14s} spread over depths {depths}: Vmin {spread[1]:.4f}, Vmax {spread[2]:.4f}, "
            f"t_contact {spread[3]:.3f}, dx {spread[4]:.4f}, max|V-V1| {spread_rows[-1][-1]:.4f}"
        )
    write_table(
        out / "flow_depth_spread.csv",
        [
            "condition",
            "n_depths",
            "spread Vmin/Vperp",
            "spread Vmax/Vperp",
            "spread t_first_contact/T",
            "spread delta_x/L",
            "max over depths max|V-V(1 ring)|/Vperp",
        ],
        spread_rows,
    )


if __name__ == "__main__":
    main()
