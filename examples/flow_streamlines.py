"""Streamlines of the disturbed flow
=================================

Streamlines of the disturbed flow around a K = 0.6 obstacle with a fiber carried past it.

The paper-like setup (catalog ``paper-like``: N_F = 64, Be = 100, xi = 1, alpha = 2, one slice
of 100 beads) on the K = 0.6 shape, a neutrally buoyant fiber (weight 0), straight and
horizontal at release at D = (0.2, 1.5) L, in the uniform flow ``u = -V_perp e_y``. Three
panels (``plotting.plot_flow``, SPEC §11.1: the ambient flow, the held obstacle's response and
the fiber's own disturbance at that frame): 1.5 T before the first contact, 1 T after it, and
1.5 T after the fiber leaves the obstacle. Table flow_streamlines.csv: the frames drawn and the
run's summary numbers.

    python examples/flow_streamlines.py [--quick]
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, write_table
from fiberrs import Simulation, UniformFlow, analysis, catalog, plotting

EXTENT = (-1.3, 1.3, -1.3, 1.3)  # L, around the obstacle centre


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "flow_streamlines")
    case = catalog.case(
        "paper-like",
        K=0.6,
        Dx_over_L=0.2,
        Dy_over_L=1.5,
        initial_shape="straight",
        weight=0.0,
    )
    case = case.replace(flow=UniformFlow((0.0, -case.v_perp, 0.0)))
    t_end, n_frames = 22.0, 221
    with Timer() as tm:
        res = Simulation(case).run(t_end, n_frames=n_frames)
    t = np.asarray(res.times)
    t_c = analysis.first_contact_time(res)
    t_l = analysis.leave_time(res)
    outcome = analysis.classify(res)
    print(f"{outcome}: first contact {t_c}, leaves {t_l} ({tm.seconds:.1f} s)")
    if t_c is None:
        raise SystemExit("the fiber never touched the obstacle: no contact frames to draw")
    marks = {"before contact": t_c - 1.5, "in contact": t_c + 1.0}
    if t_l is not None:
        marks["after leaving"] = t_l + 1.5
    frames = {name: int(np.argmin(np.abs(t - tk))) for name, tk in marks.items()}
    resolution = 30 if args.gallery else 60 if args.quick else 140
    fig, axes = plt.subplots(1, len(frames), figsize=(6.0 * len(frames), 5.2))
    rows = []
    for ax, (name, k) in zip(np.atleast_1d(axes), frames.items(), strict=True):
        plotting.plot_flow(res, ax=ax, frame=k, extent=EXTENT, resolution=resolution)
        ax.set_title(f"{name}: t = {t[k]:.2f} T", fontsize=10)
        rows.append([name, k, float(t[k]), outcome, t_c, t_l, tm.seconds])
    fig.suptitle(
        f"K = 0.6, xi = 1, neutrally buoyant fiber (Be = {case.Be:g}) in u = -V_perp e_y "
        f"(mu = {case.elastoviscous_number:.3g})",
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(out / "flow_streamlines.png", dpi=100)
    print(f"wrote {out / 'flow_streamlines.png'}")
    write_table(
        out / "flow_streamlines.csv",
        ["panel", "frame", "t/T", "outcome", "t_first_contact/T", "t_leave/T", "run_wall_s"],
        rows,
    )


if __name__ == "__main__":
    main()
