"""Fig. 3b: tilt and lateral shift against Li et al.
=================================================

Fig. 3b of the paper: tilt after leaving the obstacle and the lateral shift, against Li et al.

Be = 10, xi = 2, K = 0.6, ds/C = 0.01, alpha = 2, one slice, D = (0.05, 5) L (D_x assumed,
SPEC A24), N_F = round(200 xi / pi) = 127. The fiber leaves the obstacle tilted by theta(0)
(paper: 0.38) and drifts sideways while it turns back to horizontal; Li et al.'s weak-flexibility
trajectory is started from the same exit state. The run stops at theta = pi/2 - 2e-3
(SPEC §6.6).

    python examples/fig3b_tilt.py [--quick]
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, write_table
from fiberrs import Simulation, analysis, catalog, plotting, theory


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig3b")
    n_beads = 32 if args.gallery else 64 if args.quick else 127
    xi = 0.5 if args.gallery else 1.0 if args.quick else 2.0
    case = catalog.case("fig3b-tilt", n_beads=n_beads, xi=xi)
    t_end = 120.0 if args.gallery else 250.0 if args.quick else 700.0
    with Timer() as tm:
        res = Simulation(case).run(t_end, n_frames=int(t_end * 4) + 1)
    shift = analysis.lateral_shift(res)
    li = theory.li2013_lateral_shift(n_beads, case.Be, shift.theta0)
    print(
        f"N_F={n_beads} xi={xi}: theta0 = {shift.theta0:.3f} (paper 0.38), dx/L = "
        f"{shift.delta_x:.2f} (converged: {shift.converged}); Li: {li:.2f}; wall {tm.seconds:.0f} s"
    )
    com = analysis.center_of_mass(res)
    k0 = shift.leave_frame
    t = res.times[k0:] - res.times[k0]
    traj = theory.li2013_trajectory(n_beads, case.Be, shift.theta0, t, x0=com[k0, 0], y0=com[k0, 1])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    plotting.plot_trajectory(res, ax=ax1, label="fiberrs")
    ax1.plot(traj.x, traj.y, "--", color="tab:orange", label="Li et al. 2013 from theta(0)")
    ax1.set_aspect("auto")
    ax1.legend()
    ax2.plot(t, analysis.tilt_angle(res)[k0:], label="fiberrs")
    ax2.plot(t, traj.theta, "--", label="Li et al. 2013")
    ax2.set_xlabel("t / T after leaving the obstacle")
    ax2.set_ylabel("midpoint tilt theta (rad)")
    ax2.legend()
    fig.suptitle(
        f"Be = 10, xi = {xi}, K = 0.6: theta0 = {shift.theta0:.3f}, "
        f"dx/L = {shift.delta_x:.2f} (Li: {li:.2f})"
    )
    fig.tight_layout()
    fig.savefig(out / "fig3b.png", dpi=110)
    print(f"wrote {out / 'fig3b.png'}")
    write_table(
        out / "fig3b.csv",
        ["N_F", "xi", "theta0", "dx_over_L", "converged", "li_dx_over_L", "ratio", "wall_s"],
        [
            [
                n_beads,
                xi,
                shift.theta0,
                shift.delta_x,
                shift.converged,
                li,
                shift.delta_x / li,
                tm.seconds,
            ]
        ],
    )
    np.savez_compressed(
        out / "fig3b_series.npz", t=res.times, com=com, theta=analysis.tilt_angle(res)
    )


if __name__ == "__main__":
    main()
