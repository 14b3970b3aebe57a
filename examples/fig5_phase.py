"""Figs. 5 and 3c: the phase diagram of the lateral shift
======================================================

Figs. 5 and 3c of the paper, from one sweep: the phase diagram of the lateral shift over
(K, xi) for Be = 10, 100, 200, 1000 with trapped states marked, the four trapped conformations
the paper shows, and the lateral shift against beta0/Be with the Li et al. lines (Fig. 3c uses
the Be = 10, 100, 200 runs of the same grid).

D = (0.05, 5) L, ds/C = 0.01, alpha = 2, one slice, N_F = round(200 xi / pi). Runs go through
`fiberrs.sweep` into a resumable store (re-running skips finished runs). The shift needs the
fiber to turn back to horizontal after leaving the obstacle, which takes ~1/(Be C) in Li's time
unit: t_end = 700 T at Be = 10, 150 T otherwise. Full mode: xi in {0.5, 1, 2, 5} (80 runs);
--quick: xi in {0.5, 1, 2} (60 runs); --gallery: xi in {0.5, 1} (40 runs, Rust integrator).
Paper (SPEC 8.7.4, 8.7.6): the maximum shift saturates in 1/Be for Be >= 200; at Be = 1000 the
shift decreases with xi (the opposite for 10 <= Be <= 200); for Be >= 100 trapping in the
short-fiber/K < 0 and long-fiber/K > 0 corners; at Be = 10 trapping only for K <= 0; trapped
examples (Be, xi, K) = (10, 0.5, -0.6), (100, 2, -0.3), (200, 2, 0.3), (1000, 5, 0.6).
Fig. 3c: dx/L monotonic in beta0/Be, growing slowly with xi, close to Li et al. for xi > 1.

    python examples/fig5_phase.py [--quick]
"""

from __future__ import annotations

import math
from pathlib import Path

import fiberrs
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from _common import output_dir, parse_args
from fiberrs import analysis, catalog
from fiberrs.plotting import plot_obstacles
from fiberrs.sweep import SweepResult, plot_phase_diagram
from fiberrs.theory import li2013_lateral_shift

KS = [-0.6, -0.3, 0.0, 0.3, 0.6]
BES = [(10.0, 700.0), (100.0, 150.0), (200.0, 150.0), (1000.0, 150.0)]
PAPER_TRAPPED = [(10.0, 0.5, -0.6), (100.0, 2.0, -0.3), (200.0, 2.0, 0.3), (1000.0, 5.0, 0.6)]
COLS = [
    "Be",
    "xi",
    "K",
    "n_beads",
    "status",
    "outcome",
    "shift_theta0",
    "shift_beta0",
    "shift_delta_x",
    "shift_converged",
    "residence_time",
    "li_delta_x",
    "ratio_to_li",
]


n_beads = catalog.paper_n_beads


def run_grid(
    xis: list[float], out: Path, integrator: str
) -> tuple[pd.DataFrame, dict[float, SweepResult]]:
    """The sweep over K x ``xis`` for every Be of BES, one store per Be under ``out``."""
    points = [{"K": K, "xi": xi, "n_beads": n_beads(xi)} for K in KS for xi in xis]
    base = fiberrs.Case(**catalog.PAPER_STUDY)
    tables, results = [], {}
    for Be, t_end in BES:
        res = fiberrs.sweep(
            base.replace(Be=Be),
            points,
            out / f"store-Be{Be:g}",
            t_end=t_end,
            n_frames=int(t_end * 2) + 1,
            integrator=integrator,
        )
        results[Be] = res
        tables.append(res.table)
    return pd.concat(tables, ignore_index=True), results


def plot_fig5(table: pd.DataFrame, out: Path) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.5))
    for ax, (Be, _) in zip(axes, BES, strict=True):
        plot_phase_diagram(table, x="K", y="xi", value="shift_delta_x", where={"Be": Be}, ax=ax)
        ax.set_title(f"Be = {Be:g}: dx/L (trapped in purple)")
        ax.set_yscale("log")
    fig.tight_layout()
    fig.savefig(out / "fig5.png", dpi=110)
    print(f"wrote {out / 'fig5.png'}")


def plot_trapped(table: pd.DataFrame, results: dict[float, SweepResult], out: Path) -> None:
    """The paper's four trapped examples (those in the grid): final conformation if trapped here,
    else the last frame in contact."""
    fig, axes = plt.subplots(1, 4, figsize=(16, 4))
    for ax, (Be, xi, K) in zip(axes, PAPER_TRAPPED, strict=True):
        sel = table[np.isclose(table.Be, Be) & np.isclose(table.xi, xi) & np.isclose(table.K, K)]
        if sel.empty:
            ax.set_title(f"(Be, xi, K) = ({Be:g}, {xi:g}, {K:g}): not in this grid")
            ax.axis("off")
            continue
        row = sel.iloc[0]
        res = results[Be].load(str(row.run_id))
        plot_obstacles(res, ax)
        # The final conformation if trapped, else the last frame in contact.
        contact = np.flatnonzero(analysis.contact_mask(res))
        k = -1 if row.outcome == "trapped" or not contact.size else int(contact[-1])
        r = np.asarray(res.positions)[k]
        ax.plot(r[:, 0], r[:, 1], color="tab:blue", linewidth=1.5)
        ax.update_datalim(r[:, :2])
        ax.autoscale_view()
        ax.set_title(
            f"Be={Be:g}, xi={xi:g}, K={K:g}: {row.outcome}, t={res.times[k]:g} T", fontsize=9
        )
    fig.tight_layout()
    fig.savefig(out / "fig5_trapped.png", dpi=110)
    print(f"wrote {out / 'fig5_trapped.png'}")


def plot_fig3c(table: pd.DataFrame, out: Path) -> None:
    """dx/L against beta0/Be (glided runs with a converged shift) and the Li et al. lines."""
    fig, ax = plt.subplots(figsize=(7, 5))
    markers = {10.0: "o", 100.0: "s", 200.0: "^"}
    xis = sorted(table.xi.unique())
    colors = dict(zip(xis, plt.cm.viridis(np.linspace(0, 0.9, len(xis))), strict=True))
    converged = table.shift_converged.where(table.shift_converged.notna(), False).astype(bool)
    ok = table[(table.outcome == "glided") & converged]
    ok = ok[ok.Be.isin(list(markers))]
    x = (ok.shift_beta0 / ok.Be).to_numpy()
    x_lo, x_hi = (float(x.min()) / 1.5, float(x.max()) * 1.5) if len(ok) else (1e-3, 0.2)
    for xi, color in colors.items():
        # Li's shift is linear in beta0 / Be: the slope is its value at beta0 = Be = 1.
        slope = li2013_lateral_shift(n_beads(xi), 1.0, math.pi / 2 - 1.0)
        xs = np.geomspace(x_lo, x_hi, 2)
        ax.plot(xs, slope * xs, color=color, linewidth=0.8, label=f"Li et al., xi={xi:g}")
        for Be, m in markers.items():
            s = ok[np.isclose(ok.xi, xi) & np.isclose(ok.Be, Be)]
            ax.scatter(s.shift_beta0 / Be, s.shift_delta_x.abs(), color=color, marker=m, s=30)
    for Be, m in markers.items():
        ax.scatter([], [], color="gray", marker=m, label=f"Be = {Be:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("beta0 / Be")
    ax.set_ylabel("|dx| / L")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig3c.png", dpi=110)
    print(f"wrote {out / 'fig3c.png'}")


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig5")
    xis = [0.5, 1.0] if args.gallery else [0.5, 1.0, 2.0] if args.quick else [0.5, 1.0, 2.0, 5.0]
    table, results = run_grid(xis, out, args.integrator)
    table["li_delta_x"] = [
        li2013_lateral_shift(n, Be, th) if np.isfinite(th) else np.nan
        for n, Be, th in zip(table.n_beads, table.Be, table.shift_theta0, strict=True)
    ]
    table["ratio_to_li"] = table.shift_delta_x.abs() / table.li_delta_x
    cols = [c for c in COLS if c in table]
    table[cols].to_csv(out / "fig5.csv", index=False, float_format="%.6g")
    print(table[cols].to_string(index=False))
    plot_fig5(table, out)
    plot_trapped(table, results, out)
    plot_fig3c(table, out)


if __name__ == "__main__":
    main()
