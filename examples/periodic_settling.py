"""A periodic suspension settling without edges
==============================================

Flexible fibers settling under gravity in a periodic cube (issue 31, SPEC §12), against the
same fibers as a finite cloud in unbounded fluid and against each fiber alone.

``n`` fibers of 32 beads at ``Be = 200`` (equilibrium shape, random orientation in their
vertical plane, one placement seed) are placed by :func:`fiberrs.suspension` in the square
``|x|, |y| < side/2 - 0.1`` and moved to random heights ``z`` in the cube (``fibers_for``). The
same fibers settle (3D runs)

* ``cell``: in the cubic cell ``Cell.cubic(side)``, ``n / side^3`` fibers per ``L^3``;
* ``cloud``: in free space (a finite cloud, the suspensions of ``docs/suspensions.md``);
* ``alone``: each of these fibers alone in free space, from the same start (the reference:
  a fiber's speed depends on its orientation, which is random).

The settling speed of a run is the mean over fibers of the centre of mass's ``-dy/dt``
between ``t = T_SKIP`` and ``t_end`` (the first ``T_SKIP`` let the fibers leave their
equilibrium-shape start); the ratio is that mean over the mean of the same fibers' speeds
alone, and its spread the standard deviation over fibers of each fiber's speed over its own
speed alone. In a cell velocities are relative
to the cell average of fluid and beads (the k = 0 mode is absent, SPEC §12.2): the speed is
the hindered settling speed of the array against the zero-volume-flux frame.

Table (periodic_settling.csv): per run the condition, n, side, concentration, the speed
ratio and its spread over fibers, wall time, rhs count. Figure: the ratio against
concentration, cell and cloud (error bars: standard errors over fibers).

One placement seed, one resolution (32 beads), ``ewald_tolerance = 1e-6``.

    python examples/periodic_settling.py [--quick]   (quick: 8 fibers, two sides, 4 T)
"""

from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args
from fiberrs import Cell, Fiber, Scene, Simulation, suspension

N_BEADS = 32
BE = 200.0
T_SKIP = 2.0
#: The Rust BDF (the same method as scipy's, in the core): these runs are thousands of rhs.
INTEGRATOR = "rust"


def fibers_for(n: int, side: float, seed: int) -> list[Fiber]:
    """``n`` fibers placed at random in the square of side ``side - 0.2`` around the origin
    (:func:`fiberrs.suspension`, clear of each other in the plane), each then moved to a
    random height ``z`` in ``[-side/2, side/2)`` (so they stay clear in 3D): fibers in
    vertical planes, gravity in their plane, spread through the cube."""
    h = side / 2 - 0.1
    placed = suspension(n, N_BEADS, BE, region=(-h, h, -h, h), seed=seed)
    z = np.random.default_rng(seed).uniform(-side / 2, side / 2, size=n)
    return [
        dataclasses.replace(f, positions=f.positions + np.array([0.0, 0.0, dz]))
        for f, dz in zip(placed, z, strict=True)
    ]


def settle(fibers: list[Fiber], cell: Cell | None, t_end: float) -> dict[str, object]:
    """Runs the fibers from 0 to ``t_end``; each fiber's centre-of-mass ``-dy/dt`` over
    ``[T_SKIP, t_end]`` (L/T), with the run's cost."""
    scene = Scene(fibers=fibers, cell=cell, ewald_tolerance=1e-6)
    sim = Simulation(scene, integrator=INTEGRATOR, jacobian="auto")
    t0 = time.perf_counter()
    res = sim.run(t_end=t_end, n_frames=int(round(4 * t_end)) + 1)
    wall = time.perf_counter() - t0
    if res.status != "completed":
        raise RuntimeError(f"run ended {res.status}: {res.message}")
    t = np.asarray(res.times)
    pos = np.asarray(res.positions)
    offsets = list(sim.system.fiber_offsets)
    k0 = int(np.searchsorted(t, T_SKIP))
    speeds = []
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        y = pos[:, a:b, 1].mean(axis=1)
        speeds.append(-(y[-1] - y[k0]) / (t[-1] - t[k0]))
    return {"speeds": np.asarray(speeds), "wall_s": wall, "n_rhs": sim.system.counters[0]}


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "periodic_settling")
    quick = args.quick
    t_end = 4.0 if quick else 10.0
    sizes = [(8, [3.0, 6.0])] if quick else [(16, [3.0, 4.0, 6.0, 8.0]), (64, [5.0, 8.0])]
    rows = []
    for n, sides in sizes:
        for side in sides:
            fibers = fibers_for(n, side, seed=1)
            alone = np.array([settle([f], None, t_end)["speeds"][0] for f in fibers])
            for condition, cell in (
                ("cell", Cell.cubic(side)),
                ("cloud", None),
            ):
                r = settle(fibers, cell, t_end)
                speeds = np.asarray(r["speeds"])
                ratio = speeds / alone
                row = {
                    "condition": condition,
                    "n_fibers": n,
                    "side": side,
                    "concentration": n / side**3,
                    "speed_alone": float(alone.mean()),
                    "speed/alone": float(speeds.mean() / alone.mean()),
                    "spread": float(ratio.std(ddof=1)),
                    "stderr": float(ratio.std(ddof=1) / np.sqrt(n)),
                    "wall_s": r["wall_s"],
                    "n_rhs": r["n_rhs"],
                }
                rows.append(row)
                print(
                    f"{condition:5s} n={n:3d} side={side:4.1f}: speed/alone "
                    f"{row['speed/alone']:.4f} ± {row['stderr']:.4f} (spread {row['spread']:.3f}; "
                    f"{r['wall_s']:.1f} s, {r['n_rhs']} rhs)",
                    flush=True,
                )
    with open(out / "periodic_settling.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(out / "periodic_settling.csv", out / "periodic_settling.png")
    print(f"wrote {out / 'periodic_settling.csv'}")


def plot(table: Path, png: Path) -> None:
    """The speed ratio against concentration from the table: one series per condition and
    number of fibers (error bars: standard errors over fibers)."""
    with open(table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for condition, color in (("cell", "tab:blue"), ("cloud", "tab:orange")):
        for n, face in (("16", "none"), ("64", color)):
            sel = [r for r in rows if r["condition"] == condition and r["n_fibers"] == n]
            x = [float(r["concentration"]) for r in sel]
            y = [float(r["speed/alone"]) for r in sel]
            e = [float(r["stderr"]) for r in sel]
            label = "periodic cube" if condition == "cell" else "finite cloud (n / side³)"
            ax.errorbar(
                x,
                y,
                yerr=e,
                fmt="o" if condition == "cell" else "s",
                color=color,
                mfc=face,
                capsize=3,
                label=f"{label}, {n} fibers",
            )
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel("fibers per $L^3$")
    ax.set_ylabel("settling speed / the same fibers alone")
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)


if __name__ == "__main__":
    main()
