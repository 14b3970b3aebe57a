"""Fig. 2: the validation events against the experiment
====================================================

Fig. 2 of the paper: the two validation events against the experiment.

Set I (gliding: N_F = 75, Be = 200, xi = 7.71, alpha = 0.61, ds/C = 0.02, D = (0.25, 1.75) L) and
Set II (trapping: N_F = 91, Be = 210, xi = 9.35, D = (0.03, 1.45) L) on a circular obstacle.
Chronophotographies with frames every 10 s of the experiment (0.174 T and 0.121 T, SPEC §7) and
V/V_perp against t/T for several obstacle depths n_rings (1, 5, 15, and 31 in full mode).
Table (fig2.csv): per run the initial speed, the minimum in contact and the maximum after
first contact, located between frames (``fiberrs.analysis.speed_extremes``: the Rust
velocities at the frames, a cubic Hermite interpolant; with its time and interpolation-error
estimate), the frame-sampled minimum beside it, the located first contact, and the final
centre of mass. Set II is also run from the symmetric start D_x = 0 (one ring), to see whether
its asymmetric trapped state is seeded by the release offset.

    python examples/fig2_validation.py [--quick]
"""

from __future__ import annotations

import matplotlib.pyplot as plt
from _common import Timer, output_dir, parse_args, speed_events, write_table
from fiberrs import Simulation, analysis, catalog, plotting

#: Frames per experimental frame interval (10 s).
SUBFRAMES = 16

SETS = {
    "set1": dict(
        case=catalog.case("set1-gliding"),
        t_end=12.0,
        frame=10.0 / 57.5,  # 10 s of the experiment in T (T = 57.5 s)
    ),
    "set2": dict(
        case=catalog.case("set2-trapping"),
        t_end=20.0,
        frame=10.0 / 82.4,  # T = 82.4 s
    ),
}


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig2")
    depths = [1] if args.gallery else [1, 5] if args.quick else [1, 5, 15, 31]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    rows = []
    for col, (name, spec) in enumerate(SETS.items()):
        case, t_end, frame = spec["case"], spec["t_end"], spec["frame"]
        # frames 16 times denser than the experiment's, for the located extremes (the contact
        # dip of V is about 0.1 T wide); the chronophotography shows every 16th
        n_frames = SUBFRAMES * int(round(t_end / frame)) + 1
        ax_v = axes[1, col]
        # Set II also from the symmetric start D_x = 0 (one ring): is its asymmetric trapped
        # state seeded by the paper's 0.03 L offset?
        plan = [(n, case.Dx_over_L) for n in depths]
        plan += [(depths[0], 0.0)] if name == "set2" else []
        for n_rings, dx in plan:
            with Timer() as tm:
                run_case = case.replace(n_rings=n_rings, Dx_over_L=dx)
                res = Simulation(run_case).run(t_end, n_frames=n_frames)
            v = analysis.speed(res) / res.v_perp
            contact = analysis.contact_mask(res)
            ev = speed_events(res, res.v_perp)
            x_cm = analysis.center_of_mass(res)[:, 0]
            rows.append(
                [
                    name,
                    n_rings,
                    dx,
                    res.obstacle_radii.size,
                    analysis.classify(res),
                    ev["V0"],
                    ev["Vmin"],
                    ev["t_Vmin"],
                    ev["err_Vmin"],
                    float(v[contact].min()) if contact.any() else float("nan"),
                    ev["Vmax_after"],
                    ev["t_Vmax_after"],
                    ev["err_Vmax_after"],
                    v[-1],
                    ev["t_contact"],
                    float(x_cm[-1]),
                    tm.seconds,
                ]
            )
            print(
                f"{name} n_rings={n_rings} D_x={dx:g}: {rows[-1][4]}, V/Vperp start {ev['V0']:.4f} "
                f"min {ev['Vmin']:.4f} (frames {rows[-1][9]:.4f}) max after contact "
                f"{ev['Vmax_after']:.4f}, first contact {ev['t_contact']:.3f} T "
                f"({tm.seconds:.1f} s)"
            )
            if dx != case.Dx_over_L:
                continue
            plotting.plot_velocity(
                res, ax=ax_v, label=f"n_rings = {n_rings}", shade_contact=n_rings == depths[0]
            )
            if n_rings == 1:
                plotting.plot_chronophotography(res, every=SUBFRAMES, ax=axes[0, col])
                axes[0, col].set_title(f"{name}: frames every 10 s (experiment)")
        ax_v.legend()
        ax_v.set_title(f"{name}: V/V_perp, several obstacle depths")
    fig.tight_layout()
    fig.savefig(out / "fig2.png", dpi=110)
    print(f"wrote {out / 'fig2.png'}")
    write_table(
        out / "fig2.csv",
        [
            "set",
            "n_rings",
            "Dx/L",
            "N_O",
            "outcome",
            "V0/Vperp",
            "Vmin/Vperp (contact, located)",
            "t_Vmin/T",
            "err Vmin/Vperp",
            "Vmin/Vperp (contact frames)",
            "Vmax/Vperp (after first contact, located)",
            "t_Vmax/T",
            "err Vmax/Vperp",
            "Vend/Vperp",
            "t_first_contact/T (located)",
            "x_cm_end/L",
            "wall_s",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
