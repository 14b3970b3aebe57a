"""Obstacles standing on a wall
============================

Obstacles standing on a wall (issue: a no-slip wall, SPEC §11.2).

(a) The Set I case (catalog ``set1-gliding``: N_F = 75, Be = 200, xi = 7.71, circle, D = (0.25,
1.75) L, 0 -> 12 T) with its obstacle standing on a wall, as the experiment's obstacle is held
against the tank wall: the wall ``z = -D_O/2`` touches the obstacle's end ring and the fiber
settles in the mid-plane ``z = 0``, D_O/2 from the wall (3D state: the wall breaks the mirror
symmetry). Against the free-standing obstacle of the same depth, for n_rings = 15 and 31 (D_O =
0.11 and 0.22 L).

(b) Fibers carried by a shear flow along the wall past a post standing on it: a neutrally
buoyant fiber (N_F = 31, Be = 200, the fiber straight along y) at mid-height of a circular post
(xi = 7.71, alpha = 0.61, 15 rings, D_O = 0.26 L) on the wall ``z = -D_O/2``, in the no-slip
shear ``u = rate (z + D_O/2) e_x`` (:meth:`fiberrs.Wall.shear`), the rate set so that the flow
speed at the fiber's plane is 1 L/T. The fiber starts 1.5 L upstream, with its midpoint at
lateral offsets y0 = 0, 0.1, 0.2, 0.35 L from the post's axis, and is followed for 4 T; the same
runs without the wall in a uniform flow of 1 L/T (the model that ignores the wall; an unbounded
linear shear would reverse below the wall's plane) show what the wall changes.

(a') The release speed of the free Set I fiber beside such a wall (parallel to gravity) at
distances d = 0.05 … 10 L, against free space (wall_post_side_wall.csv).

Figure: (a) V/V_perp(t); (b) the midpoint trajectories (x, y) with the post's contour. Tables:
wall_post_settling.csv and wall_post_shear.csv.

    python examples/wall_post.py [--quick]    (quick: (a) at 15 rings only, (b) 2 offsets)
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, write_table
from fiberrs import Simulation, UniformFlow, Wall, analysis, catalog
from fiberrs.case import midpoint

SQRT3 = float(np.sqrt(3.0))


def depth(case) -> float:  # noqa: ANN001
    """Obstacle depth ``D_O = sqrt(3) a_O (n_rings - 1) + 2 a_O`` (SPEC §5.3), units of L."""
    a_o = case.obstacle_bead_radius
    return SQRT3 * a_o * (case.n_rings - 1) + 2.0 * a_o


def floor_under(case) -> Wall:  # noqa: ANN001
    """The wall ``z = -D_O/2`` touching the obstacle's end ring (fluid on ``+z``)."""
    return Wall(point=(0.0, 0.0, -0.5 * depth(case)), normal=(0.0, 0.0, 1.0))


def settling(args, out) -> None:  # noqa: ANN001
    base = catalog.case("set1-gliding")
    fig, ax = plt.subplots(figsize=(6.5, 4.4))
    rows = []
    for n_rings in [5] if args.gallery else [15] if args.quick else [15, 31]:
        case0 = base.replace(n_rings=n_rings)
        d_o = depth(case0)
        for label, case in [
            ("free-standing", case0),
            ("on a wall", case0.replace(wall=floor_under(case0))),
        ]:
            with Timer() as tm:
                res = Simulation(case).run(
                    6.0 if args.gallery else 8.0 if args.quick else 12.0,
                    n_frames=81 if args.quick else 121,
                )
            v = analysis.speed(res) / case.v_perp
            contact = analysis.contact_mask(res)
            t_c = analysis.first_contact_time(res)
            x_cm = analysis.center_of_mass(res)[:, 0]
            rows.append(
                [
                    n_rings,
                    d_o,
                    label,
                    analysis.classify(res),
                    float(v[0]),
                    float(v[contact].min()) if contact.any() else float("nan"),
                    float(v.max()),
                    float("nan") if t_c is None else float(t_c),
                    float(x_cm[-1] - x_cm[0]),
                    float(np.abs(res.positions[:, :, 2]).max()),
                    tm.seconds,
                    res.stats.n_steps,
                ]
            )
            print(
                f"(a) {n_rings} rings (D_O {d_o:.3f} L) {label:13s}: {rows[-1][3]}, V0 {v[0]:.4f} "
                f"Vmin {rows[-1][5]:.4f} Vmax {rows[-1][6]:.4f} t_c {rows[-1][7]:.2f} dx "
                f"{rows[-1][8]:+.4f} max|z| {rows[-1][9]:.2e} ({tm.seconds:.0f} s)"
            )
            ax.plot(
                res.times,
                v,
                "-" if label == "on a wall" else ":",
                label=f"{n_rings} rings, {label}",
            )
    ax.set(xlabel="t / T", ylabel="V / V_perp", title="Set I, obstacle standing on a wall")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "wall_post_settling.png", dpi=110)
    print(f"wrote {out / 'wall_post_settling.png'}")
    write_table(
        out / "wall_post_settling.csv",
        [
            "n_rings",
            "D_O/L",
            "obstacle",
            "outcome",
            "V0/Vperp",
            "Vmin/Vperp (contact)",
            "Vmax/Vperp",
            "t_first_contact/T",
            "delta_x/L (t_end)",
            "max |z|/L",
            "wall_s",
            "bdf_steps",
        ],
        rows,
    )


def side_wall(out) -> None:  # noqa: ANN001
    """Release speed of the free Set I fiber (no obstacle) beside a wall parallel to gravity,
    the wall ``z = -d`` (the experiment's obstacle is held against such a wall, D_O/2 = 2 L
    from the fiber's plane), against free space: one velocity evaluation per distance."""
    base = catalog.case("set1-gliding").replace(with_obstacle=False)
    v_free = float(
        np.mean(Simulation(base).system.velocities(Simulation(base).initial_positions)[:, 1])
    )
    rows = []
    for d in (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0):
        sim = Simulation(base.replace(wall=Wall(point=(0.0, 0.0, -d), normal=(0.0, 0.0, 1.0))))
        u = np.asarray(sim.system.velocities(sim.initial_positions))
        rows.append([d, float(np.mean(u[:, 1])) / v_free, float(np.abs(u[:, 2]).max() / -v_free)])
        print(
            f"(a') side wall at {d:5.2f} L: V0/V_free {rows[-1][1]:.4f}, max |u_z|/V_free", end=""
        )
        print(f" {rows[-1][2]:.1e}")
    write_table(out / "wall_post_side_wall.csv", ["d/L", "V0/V_free", "max |u_z|/V_free"], rows)


def shear(args, out) -> None:  # noqa: ANN001
    base = catalog.case("set1-gliding").replace(n_beads=31, n_rings=15, weight=0.0)
    d_o = depth(base)
    wall = floor_under(base)
    rate = 1.0 / (0.5 * d_o)  # u = 1 L/T in the fiber's plane z = 0
    n = base.n_beads
    a = base.fiber_radius
    line = np.column_stack([np.zeros(n), (np.arange(n) - (n - 1) / 2) * 2 * a, np.zeros(n)])
    offsets = [0.0] if args.gallery else [0.0, 0.2] if args.quick else [0.0, 0.1, 0.2, 0.35]
    t_end = 4.0
    fig, ax = plt.subplots(figsize=(9.0, 4.4))
    rows = []
    for y0 in offsets:
        for label, case in [
            ("wall", base.replace(wall=wall, flow=wall.shear(rate, "x"))),
            ("no wall, uniform", base.replace(flow=UniformFlow((1.0, 0.0, 0.0)))),
        ]:
            case = case.replace(initial_shape=line, Dx_over_L=-1.5, Dy_over_L=y0)
            with Timer() as tm:
                res = Simulation(case).run(t_end, n_frames=81)
            mid = np.array([midpoint(p) for p in res.positions])
            contact = analysis.contact_mask(res)
            t_c = analysis.first_contact_time(res)
            u = np.gradient(mid[:, 0], res.times)
            rows.append(
                [
                    y0,
                    label,
                    analysis.classify(res),
                    float("nan") if t_c is None else float(t_c),
                    float(contact.mean()),
                    float(mid[-1, 0]),
                    float(mid[-1, 1] - y0),
                    float(mid[:, 2].min()),
                    float(u.min()),
                    tm.seconds,
                ]
            )
            print(
                f"(b) y0 = {y0:.2f} L, {label:16s}: {rows[-1][2]}, t_c {rows[-1][3]:.2f}, contact "
                f"{rows[-1][4]:.2f} of frames, x_end {rows[-1][5]:+.3f}, dy {rows[-1][6]:+.3f}, "
                f"min z {rows[-1][7]:+.4f}, min u_x {rows[-1][8]:.3f} ({tm.seconds:.0f} s)"
            )
            ax.plot(
                mid[:, 0], mid[:, 1], "-" if label == "wall" else ":", label=f"y0 = {y0:g}, {label}"
            )
    theta = np.linspace(0, 2 * np.pi, 200)
    r = 0.5 / base.xi
    ax.fill(r * np.cos(theta), r * np.sin(theta), color="0.7")
    ax.set(xlabel="x / L", ylabel="midpoint y / L", title="shear along the wall past a post")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(out / "wall_post_shear.png", dpi=110)
    print(f"wrote {out / 'wall_post_shear.png'}")
    write_table(
        out / "wall_post_shear.csv",
        [
            "y0/L",
            "flow",
            "outcome",
            "t_first_contact/T",
            "fraction of frames in contact",
            "x_mid(t_end)/L",
            "y_mid(t_end)-y0 (L)",
            "min z_mid/L",
            "min dx_mid/dt (L/T)",
            "wall_s",
        ],
        rows,
    )


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "wall_post")
    side_wall(out)
    settling(args, out)
    shear(args, out)


if __name__ == "__main__":
    main()
