"""Sorting a suspension of fibers
==============================

Does the Fig. 8 sorting survive a suspension? (issue 15; the paper's closing open question)

The paper's Fig. 8c sorts two fiber lengths at the same Be = 200 in a centred square lattice of
circles of width omega: xi = L/omega = 2 (long) and xi = 1 (short). Here the lattice is a
3 x 3 array of such cells (``geometry.sorting_lattice(cells=(3, 3))``: 25 posts, centre-to-corner
distance 1.5 omega, alpha = 2, touching beads), in units of the long fiber's length
(omega = 0.5 L); the long fibers have 32 beads, the short ones 16 beads of the same radius
a = L/64 = omega/32 (the paper's Fig. 8 fibers have N_F = round(200 xi / pi), a = omega/128:
this is a quarter of its resolution, what 64-fiber runs afford), weight in proportion to
length (the same material) and each its own Be = 200.

* Single fibers: each length alone, released horizontal (equilibrium shape) at six offsets
  (two in ``--quick``) spread over one L about the array's centre line: the single-fiber
  distribution of the lateral displacement.
* Suspensions: an equal mixture of the two lengths, ``n`` fibers in all (``--runs``: 4 and 16
  by default), placed at random (``fiberrs.suspension``, random orientations, min_gap 0.05 L)
  in the region x in [-1, 1] L, y in [2.1, 5.1] L above the array (6 L^2 = 5.3 cell areas),
  for seeds 1, 2, 3 (``fiberrs.sweep.run_cases``, the runs in parallel).

For every fiber: its outcome, its lateral displacement dx from release to where its centre of
mass leaves the array (the lowest post bottom), per cell row crossed (three rows; in omega), and
its residence. Per length and concentration: the trapping fraction, the mean displacement per
row and its spread (std over fibers, and the standard error over seeds), the separation of the
two lengths' means and the separation over the pooled spread. Written: ``sorting_fibers.csv``
(every fiber), ``sorting_summary.csv``, ``sorting_suspension.png`` (histograms and the
separation against concentration) and ``sorting_snapshot.png`` (the densest suspension).

    python examples/suspension_sorting.py [--quick] [--runs 4:1,2,3/16:1,2,3]
"""

from __future__ import annotations

import argparse
import math

import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, sweep_store, write_table
from fiberrs import Obstacle, Scene, collective, equilibrium_shape, geometry, plotting
from fiberrs import suspension as place
from fiberrs.case import Fiber
from fiberrs.sweep import run_cases

OMEGA = 0.5  # post width, units of the long fiber's length L
N_LONG, N_SHORT = 32, 16
BE = 200.0
REGION = (-1.0, 1.0, 2.1, 5.1)
ROWS = 3  # cell rows crossed
SINGLE_Y = 2.5  # release height of the single fibers (midpoint)


def lattice() -> list[Obstacle]:
    """The 25 posts (alpha = 2: a_O = 2 a = L/32; touching beads, 25 per post)."""
    a_o = 2.0 * 0.5 / N_LONG
    n_s = round(math.pi * OMEGA / (2.0 * a_o))
    return geometry.sorting_lattice(OMEGA, a_o, ds_over_C=1.0 / n_s, cells=(3, 3))


def single(length: float, x0: float, posts: list[Obstacle]) -> Scene:
    """One fiber of ``length`` (in L) alone, horizontal, midpoint at ``(x0, SINGLE_Y)``."""
    n = N_LONG if length == 1.0 else N_SHORT
    shape = length * np.asarray(equilibrium_shape(n, BE))
    shape = shape - shape[n // 2] + np.array([x0, SINGLE_Y, 0.0])
    fiber = Fiber(shape, length / (2 * n), length**3 / BE, length, None)
    return Scene(fibers=[fiber], obstacles=posts)


def mixture(n: int, seed: int, posts: list[Obstacle]) -> Scene:
    """``n/2`` long and ``n/2`` short fibers at random in ``REGION`` (long ones first)."""
    long = place(n // 2, N_LONG, BE, REGION, seed, obstacles=posts)
    pos = np.vstack([f.positions for f in long])
    rad = np.concatenate([np.full(f.n_beads, f.radius) for f in long])
    short = place(
        n - n // 2,
        N_SHORT,
        BE,
        REGION,
        seed + 1000,
        length=0.5,
        weight=0.5,
        obstacles=[*posts, Obstacle.from_beads(pos, rad, name="long fibers")],
    )
    return Scene(fibers=long + short, obstacles=posts)


def _options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--runs",
        default=None,
        help="suspensions to run: COUNT:SEED,SEED,.../COUNT:... (default 4:1,2,3/16:1,2,3; "
        "--quick 4:1)",
    )


def _plan(text: str) -> dict[int, list[int]]:
    """``{count: seeds}`` of ``--runs``."""
    plan: dict[int, list[int]] = {}
    for group in text.split("/"):
        count, _, seeds = group.partition(":")
        plan[int(count)] = [int(s) for s in seeds.split(",")]
    return plan


def main() -> None:
    args = parse_args(__doc__, _options)
    out = output_dir(args, "suspension_sorting")
    quick = args.quick
    plan = _plan(args.runs or ("4:1" if quick else "4:1,2,3/16:1,2,3"))
    counts = sorted(plan)
    n_single = 1 if args.gallery else 2 if quick else 6
    t_end = 4.0 if args.gallery else 8.0 if quick else 30.0
    posts = lattice()
    offsets = np.linspace(-0.5, 0.5, n_single + 1)[:-1] + 0.5 / n_single
    scenes, labels = [], []
    for length in (1.0, 0.5):
        for x0 in offsets:
            scenes.append(single(length, float(x0), posts))
            labels.append(f"single-L{length:g}-x{x0:+.3f}")
    for n in counts:
        for seed in plan[n]:
            scenes.append(mixture(n, seed, posts))
            labels.append(f"n{n}-seed{seed}")
    with sweep_store(args, "suspension_sorting") as store:
        sw = run_cases(
            scenes,
            store,
            t_end,
            n_frames=int(t_end * 4) + 1,
            labels=labels,
            integrator="rust",
            name="suspension_sorting",
        )
        if sw.counts.get("completed", 0) != len(scenes):
            raise SystemExit(f"runs did not complete:\n{sw.table[['label', 'status', 'message']]}")
        rows = []
        densest = None
        for label, res in zip(labels, sw.results(), strict=True):
            table = collective.fiber_table(res)
            count = 1 if label.startswith("single") else int(label[1:].split("-")[0])
            for k, r in table.iterrows():
                rows.append(
                    {
                        "run": label,
                        "n_fibers": count,
                        "fiber": int(k),
                        "length_L": round(float(r["length"]), 9),
                        "outcome": r["outcome"],
                        "exited": bool(r["exited"]),
                        "dx_L": float(r["delta_x"]),
                        "dx_per_row_omega": float(r["delta_x"]) / OMEGA / ROWS,
                        "residence_T": r["residence_time"],
                        "settling_speed": float(r["settling_speed"]),
                        "n_encounters": int(r["n_encounters"]),
                    }
                )
            if label.startswith(f"n{counts[-1]}-") and densest is None:
                densest = (res, table)
    import pandas as pd

    fibers = pd.DataFrame(rows)
    fibers.to_csv(out / "sorting_fibers.csv", index=False)
    print(f"wrote {out / 'sorting_fibers.csv'}")
    summary = []
    for n in [1, *counts]:
        by_len = {}
        for length in (1.0, 0.5):
            sel = fibers[(fibers.n_fibers == n) & (fibers.length_L == length)]
            decided = sel[sel.outcome.isin(["glided", "trapped", "no_contact"])]
            ex = sel[sel.exited]
            per_seed = ex.groupby("run").dx_per_row_omega.mean()
            trap_seed = decided.groupby("run").outcome.apply(lambda o: (o == "trapped").mean())
            by_len[length] = ex.dx_per_row_omega
            summary.append(
                [
                    n,
                    length,
                    len(sel),
                    int((sel.outcome == "trapped").sum()),
                    float((decided.outcome == "trapped").mean()) if len(decided) else math.nan,
                    float(trap_seed.std() / math.sqrt(len(trap_seed)))
                    if len(trap_seed) > 1
                    else math.nan,
                    float(ex.dx_per_row_omega.mean()) if len(ex) else math.nan,
                    float(ex.dx_per_row_omega.std()) if len(ex) > 1 else math.nan,
                    float(per_seed.std() / math.sqrt(len(per_seed)))
                    if len(per_seed) > 1
                    else math.nan,
                    float(sel.settling_speed.mean()),
                ]
            )
        a, b = by_len[1.0], by_len[0.5]
        sep = abs(a.mean() - b.mean()) if len(a) and len(b) else math.nan
        pooled = math.sqrt(0.5 * (a.var() + b.var())) if len(a) > 1 and len(b) > 1 else math.nan
        summary.append([n, "separation", "", "", "", "", sep, pooled, sep / pooled, ""])
    write_table(
        out / "sorting_summary.csv",
        [
            "n_fibers",
            "length_L",
            "fibers",
            "trapped",
            "trapping_fraction",
            "trapping_fraction_sem_seeds",
            "dx_per_row_mean_omega",
            "dx_per_row_std_omega",
            "dx_per_row_sem_seeds_omega",
            "settling_speed_over_vperp",
        ],
        summary,
    )
    for row in summary:
        print(row)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for n in [1, *counts]:
        for length, ls in ((1.0, "-"), (0.5, "--")):
            sel = fibers[(fibers.n_fibers == n) & (fibers.length_L == length) & fibers.exited]
            if len(sel):
                axes[0].hist(
                    sel.dx_per_row_omega,
                    bins=np.linspace(-1.5, 1.5, 25),
                    histtype="step",
                    linestyle=ls,
                    label=f"n = {n}, L = {length:g}",
                )
    axes[0].set_xlabel("lateral displacement per cell row / omega")
    axes[0].set_ylabel("fibers")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    else:  # no fiber left the lattice in this run (a short --gallery run)
        axes[0].text(0.5, 0.5, "no fiber exited", transform=axes[0].transAxes, ha="center")
    for length, marker in ((1.0, "o-"), (0.5, "s--")):
        rows_l = [r for r in summary if r[1] == length]
        axes[1].errorbar(
            [r[0] for r in rows_l],
            [r[4] for r in rows_l],
            yerr=[0.0 if not np.isfinite(r[5]) else r[5] for r in rows_l],
            fmt=marker,
            capsize=3,
            label=f"L = {length:g} (xi = {2 * length:g})",
        )
    axes[1].set_xscale("log")
    axes[1].set_ylim(-0.05, 1.05)
    axes[1].set_xlabel("fibers in the release region (6 L^2); 1 = single fibers")
    axes[1].set_ylabel("trapping fraction (error: s.e.m. over seeds)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "sorting_suspension.png", dpi=110)
    print(f"wrote {out / 'sorting_suspension.png'}")
    if densest is not None:
        fig, ax = plt.subplots(figsize=(6, 7))
        plotting.plot_suspension(densest[0], k=-1, ax=ax, table=densest[1])
        fig.savefig(out / "sorting_snapshot.png", dpi=110)
        print(f"wrote {out / 'sorting_snapshot.png'}")


if __name__ == "__main__":
    main()
