"""Fig. 2: the validation events against the experiment
====================================================

Fig. 2 of the paper: the two validation events against the experiment.

Set I (gliding: N_F = 75, Be = 200, xi = 7.71, alpha = 0.61, ds/C = 0.02, D = (0.25, 1.75) L) and
Set II (trapping: N_F = 91, Be = 210, xi = 9.35, D = (0.03, 1.45) L) on a circular obstacle.
Chronophotographies with frames every 10 s of the experiment (0.174 T and 0.121 T, SPEC §7) and
V/V_perp against t/T for several obstacle depths n_rings (1, 5, 15, and 31 in full mode).

    python examples/fig2_validation.py [--quick]
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, write_table
from fiberrs import Simulation, analysis, catalog, plotting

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
        n_frames = int(round(t_end / frame)) + 1
        ax_v = axes[1, col]
        for n_rings in depths:
            with Timer() as tm:
                res = Simulation(case.replace(n_rings=n_rings)).run(t_end, n_frames=n_frames)
            v = analysis.speed(res) / res.v_perp
            contact = analysis.contact_mask(res)
            after = v[np.argmax(contact) :] if contact.any() else v
            rows.append(
                [
                    name,
                    n_rings,
                    res.obstacle_radii.size,
                    analysis.classify(res),
                    v[0],
                    float(v[contact].min()) if contact.any() else float("nan"),
                    float(after.max()),
                    v[-1],
                    tm.seconds,
                ]
            )
            print(
                f"{name} n_rings={n_rings}: {rows[-1][3]}, V/Vperp start {v[0]:.3f} "
                f"min {rows[-1][5]:.3f} max after contact {rows[-1][6]:.3f} ({tm.seconds:.1f} s)"
            )
            plotting.plot_velocity(
                res, ax=ax_v, label=f"n_rings = {n_rings}", shade_contact=n_rings == depths[0]
            )
            if n_rings == 1:
                plotting.plot_chronophotography(res, every=1, ax=axes[0, col])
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
            "N_O",
            "outcome",
            "V0/Vperp",
            "Vmin/Vperp (contact)",
            "Vmax/Vperp (after first contact)",
            "Vend/Vperp",
            "wall_s",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
