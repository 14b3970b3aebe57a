"""DLD of flexible fibers: one post per periodic cell
=====================================================

Beyond the paper (issue 31, SPEC §12): a deterministic lateral displacement (DLD) array of
infinitely deep circular posts as one periodic cell (:meth:`fiberrs.Cell.dld`: spacing lambda,
row shift epsilon, ``L_3`` = the post's depth so that the post spans it), a fiber settling under
gravity along ``-y`` through it. Each run gives the lateral displacement per row passed and the
DLD mode (:func:`fiberrs.analysis.periodic.dld_mode`: "bump" when the fiber follows the posts'
shift of epsilon lambda per row, "zigzag" when it goes straight down on average, else "mixed").

Grid: row shift epsilon in {0.1, 0.2, 0.3}, spacing lambda in {1.5, 2.5, 4} L (post width
omega = 0.4 lambda, so the gap is 0.6 lambda and the fiber is long or short against it), a stiff
(Be = 10) and a flexible (Be = 1000) fiber; 16 beads, posts of 3 rings (alpha = 2), released
straight at (0.25 lambda, 0.5 lambda) above the post at the origin, Ewald tolerance 1e-6, the
Rust BDF integrator. The runs last 30 lambda T (about 8 rows at the rigid settling speed).
--quick: epsilon in {0.1, 0.3} and lambda in {1.5, 4} only; --gallery: two runs at lambda = 1.5 L.

--drive flow: the same grid with the fiber neutrally buoyant (weight 0) and carried by a mean
flow through the array instead (:class:`fiberrs.UniformFlow` ``-V_perp e_y``, the superficial
velocity, ``V_perp`` the straight fiber's settling speed of the gravity runs), for the same
30 lambda T; lambda = 4 L at epsilon = 0.3 only (14 runs); written to ``dld_flow_runs.csv``
and ``dld_flow.png``.

    python examples/dld_periodic.py [--quick] [--drive gravity|flow]
"""

from __future__ import annotations

import argparse

import fiberrs
import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, sweep_store, write_table
from fiberrs import Case, Cell
from fiberrs.analysis import periodic as ap
from fiberrs.config import config_from_objects
from fiberrs.sweep import run_cases

EPSILONS = (0.1, 0.2, 0.3)
SPACINGS = (1.5, 2.5, 4.0)
BES = (10.0, 1000.0)
N_BEADS = 16
TOLERANCE = 1e-6


def case(eps: float, lam: float, Be: float, drive: str = "gravity") -> Case:
    """One fiber above the post of a DLD cell (see the module docs): settling under gravity
    (``drive = "gravity"``) or neutrally buoyant in the mean flow ``-V_perp e_y``
    (``"flow"``)."""
    omega = 0.4 * lam
    base = Case(
        n_beads=N_BEADS,
        Be=Be,
        xi=1.0 / omega,
        n_rings=3,
        Dx_over_L=0.25 * lam,
        Dy_over_L=0.5 * lam,
        initial_shape="straight",
    )
    cell = Cell.dld(spacing=lam, row_shift=eps, depth=base.post_depth)
    case = base.replace(cell=cell, ewald_tolerance=TOLERANCE)
    if drive == "flow":
        flow = fiberrs.UniformFlow((0.0, -case.v_perp, 0.0))
        case = case.replace(weight=0.0, flow=flow)
    return case


def _drive_option(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--drive",
        choices=["gravity", "flow"],
        default="gravity",
        help="what moves the fiber through the array (default gravity)",
    )


def main() -> None:
    args = parse_args(__doc__, _drive_option)
    out = output_dir(args, "dld_periodic")
    flow = args.drive == "flow"
    prefix = "dld_flow" if flow else "dld"
    eps_grid = (0.1, 0.3) if args.quick else EPSILONS
    lam_grid = (1.5, 4.0) if args.quick else SPACINGS
    runs = [(e, lam, Be) for Be in BES for lam in lam_grid for e in eps_grid]
    if flow and not args.quick:
        # Affordable on 2 cores: lambda = 4 L only where gravity switched the mode.
        runs = [r for r in runs if r[1] < 4.0 or r[0] == 0.3]
    if args.gallery:
        runs = [(0.1, 1.5, 10.0), (0.3, 1.5, 1000.0)]
    files = [
        config_from_objects(
            case(e, lam, Be, args.drive), t_end=30.0 * lam, n_frames=int(30 * lam) + 1
        )
        for e, lam, Be in runs
    ]
    labels = [f"eps{e:g}-lam{lam:g}-Be{Be:g}" for e, lam, Be in runs]
    rows = []
    name = "dld_flow" if flow else "dld_periodic"
    with sweep_store(args, name) as store:
        sw = run_cases(files, store, labels=labels, name=name, integrator="rust")
        for (e, lam, Be), label, res, row in zip(
            runs, labels, sw.results(), sw.table.itertuples(), strict=True
        ):
            path = ap.fiber_centers(res)[:, 0]
            try:
                m = ap.dld_mode(path, res.cell, min_rows=2.0)
                mode, rows_passed, per_row, ratio = m.mode, m.rows, m.lateral_per_row, m.ratio
            except ValueError as exc:  # trapped on a post: too few rows
                mode, rows_passed, per_row, ratio = (
                    "trapped",
                    float("nan"),
                    float("nan"),
                    float("nan"),
                )
                print(f"{label}: {exc}")
            rows.append(
                (
                    label,
                    e,
                    lam,
                    Be,
                    row.status,
                    f"{rows_passed:.3f}",
                    f"{per_row:.5f}",
                    f"{ratio:.4f}",
                    mode,
                )
            )
    write_table(
        out / f"{prefix}_runs.csv",
        [
            "label",
            "epsilon",
            "spacing_L",
            "Be",
            "status",
            "rows",
            "lateral_per_row_L",
            "ratio_to_shift",
            "mode",
        ],
        rows,
    )
    fig, axes = plt.subplots(1, len(BES), figsize=(9, 3.6), sharey=True)
    for ax, Be in zip(np.atleast_1d(axes), BES, strict=True):
        for lam in lam_grid:
            pts = [(r[1], float(r[7])) for r in rows if r[2] == lam and r[3] == Be]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, "o-", label=f"lambda = {lam:g} L")
        ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
        ax.axhline(0.0, color="0.6", lw=0.8, ls="--")
        ax.set_xlabel("row shift epsilon")
        ax.set_title(f"Be = {Be:g}" + (", mean flow" if flow else ", gravity"))
    np.atleast_1d(axes)[0].set_ylabel("lateral displacement per row / (epsilon lambda)")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / ("dld_flow.png" if flow else "dld_periodic.png"), dpi=130)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
