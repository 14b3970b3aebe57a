"""A fiber settling onto a floor
=============================

A free fiber settling onto a floor (issue: a no-slip wall, SPEC §11.2).

The paper ignores the tank's walls because its "dimensions [are] approximately one order of
magnitude larger than the fiber length". Here the Set I fiber (N_F = 75, Be = 200, no
obstacle), released in its free-space equilibrium shape (SPEC §8.4: V/V_perp = 1.0720, sag
0.1975 L, width 0.8846 L), settles toward a floor ``Wall(point=(0, -H, 0), normal=(0, 1, 0))``
from midpoint heights H = 10, 5, 2, 1 and 0.5 L and comes to rest on it. Per frame: the gap
``g`` = lowest bead height minus its radius, the speed V (mean bead velocity along -y), the sag
and the width; the free-space run gives V_free, sag_free and width_free.

Figure: V/V_free against the gap (all heights), sag and width against the gap, and the
shapes of the H = 10 L run on the way down and at rest. Tables: wall_floor.csv (per height:
V/V_free at release, the gaps at which V first falls 5% and 10% below V_free, V/V_free at
g = 1, 0.5 and 0.1 L, the final sag, width, largest bead speed and mirror asymmetry, the
smallest h/a, wall time, BDF steps) and wall_floor_profile.csv (the H = 10 L run: V/V_free,
sag, width against the gap).

    python examples/wall_floor.py [--quick]     (quick: N_F = 31, H = 2 and 0.5 L)
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from _common import Timer, output_dir, parse_args, write_table
from fiberrs import Simulation, Wall, analysis, catalog

#: Time after the free fall from H at V_free for the fiber to come to rest (T).
REST_TIME = 15.0


def first_below(gap: np.ndarray, ratio: np.ndarray, level: float) -> float:
    """The largest gap at which V/V_free is first below ``level`` (NaN if never)."""
    idx = np.nonzero(ratio < level)[0]
    return float(gap[idx[0]]) if idx.size else float("nan")


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "wall_floor")
    base = catalog.case("set1-gliding").replace(with_obstacle=False, Dx_over_L=0.0, Dy_over_L=0.0)
    heights = [2.0, 0.5] if args.quick else [10.0, 5.0, 2.0, 1.0, 0.5]
    if args.quick:
        base = base.replace(n_beads=31)
    a = base.fiber_radius
    with Timer() as tm:
        free = Simulation(base).run(2.0, n_frames=3)
    v_free = float(np.mean(analysis.speed(free)))
    sag_free, width_free = analysis.sag_and_width(free, -1)
    print(
        f"free space: V/V_perp {v_free / base.v_perp:.4f}, sag {sag_free:.4f} L, width "
        f"{width_free:.4f} L ({tm.seconds:.1f} s)"
    )
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    rows, profile = [], []
    for h in heights:
        case = base.replace(wall=Wall(point=(0.0, -h, 0.0), normal=(0.0, 1.0, 0.0)))
        t_end = h / (v_free) + REST_TIME
        n_frames = int(20 * t_end) + 1
        with Timer() as tm:
            sim = Simulation(case)
            res = sim.run(t_end, n_frames=n_frames)
        heights_of = res.positions[:, :, 1] + h  # bead heights above the floor (L)
        gap = heights_of.min(axis=1) - a
        v = analysis.speed(res) / v_free
        sw = np.array([analysis.sag_and_width(res, k) for k in range(len(res.times))])
        last = res.positions[-1]
        mirror = float(
            max(
                np.abs(last[:, 1] - last[::-1, 1]).max(),
                np.abs(last[:, 0] + last[::-1, 0] - 2 * last[:, 0].mean()).max(),
            )
        )
        u_last = float(np.abs(np.asarray(sim.system.velocities(last))).max())
        at = {g: float(np.interp(-g, -gap, v)) for g in (1.0, 0.5, 0.1)}
        rows.append(
            [
                h,
                float(v[0]),
                first_below(gap, v, 0.95),
                first_below(gap, v, 0.90),
                at[1.0] if gap[0] > 1.0 else float("nan"),
                at[0.5] if gap[0] > 0.5 else float("nan"),
                at[0.1],
                sw[-1, 0],
                sw[-1, 1],
                float(u_last),
                mirror,
                float(heights_of.min() / a),
                float(gap[-1]),
                tm.seconds,
                res.stats.n_steps,
            ]
        )
        print(
            f"H = {h:g} L: V/V_free {v[0]:.4f} at release, < 0.95 from gap {rows[-1][2]:.3f} L, "
            f"< 0.9 from {rows[-1][3]:.3f} L; at rest sag {sw[-1, 0]:.4f} width {sw[-1, 1]:.4f}, "
            f"min h/a {rows[-1][11]:.3f}, mirror asym {mirror:.1e} ({tm.seconds:.0f} s)"
        )
        if h == max(heights):
            profile = [[g, r, s, w] for g, r, (s, w) in zip(gap, v, sw, strict=True)]
        axes[0].semilogx(np.maximum(gap, 1e-4), v, label=f"H = {h:g} L")
        axes[1].semilogx(np.maximum(gap, 1e-4), sw[:, 0] / sag_free, label=f"sag, H = {h:g} L")
        axes[1].semilogx(
            np.maximum(gap, 1e-4), sw[:, 1] / width_free, "--", label=f"width, H = {h:g} L"
        )
        if h == max(heights):
            for g in (1.0, 0.3, 0.1, 0.01, None):
                k = len(gap) - 1 if g is None else int(np.argmin(np.abs(gap - g)))
                lab = "at rest" if g is None else f"gap {gap[k]:.2g} L"
                axes[2].plot(res.positions[k, :, 0], heights_of[k], ".-", ms=2, label=lab)
    axes[0].set(xlabel="gap (L)", ylabel="V / V_free", title="settling speed toward the floor")
    axes[1].set(xlabel="gap (L)", ylabel="/ free-space value", title="sag and width")
    axes[2].axhline(0.0, color="k", lw=2)
    axes[2].set(
        xlabel="x / L",
        ylabel="height above the floor / L",
        title=f"shapes on the way down (H = {max(heights):g} L)",
        ylim=(-0.02, 1.3),
    )
    # Below a gap of about one bead radius the model's Rotne-Prager-Blake mobility departs from
    # the exact one (no lubrication: 5% too mobile at h = 2a, 4.2x at rest, h = 1.07a;
    # examples/_reanalysis.py): mark that part of the curves.
    for ax in axes[:2]:
        ax.axvspan(1e-4, a, color="0.85", zorder=0, label="gap < a: outside the model")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "wall_floor.png", dpi=110)
    print(f"wrote {out / 'wall_floor.png'}")
    write_table(
        out / "wall_floor.csv",
        [
            "H/L",
            "V/V_free at release",
            "gap at V/V_free<0.95 (L)",
            "gap at V/V_free<0.90 (L)",
            "V/V_free at gap 1 L",
            "V/V_free at gap 0.5 L",
            "V/V_free at gap 0.1 L",
            "final sag/L",
            "final width/L",
            "final max bead speed (L/T)",
            "final mirror asymmetry (L)",
            "min h/a over run",
            "final gap/L",
            "wall_s",
            "bdf_steps",
        ],
        rows,
    )
    write_table(out / "wall_floor_profile.csv", ["gap/L", "V/V_free", "sag/L", "width/L"], profile)


if __name__ == "__main__":
    main()
