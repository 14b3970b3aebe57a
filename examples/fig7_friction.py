"""Fig. 7: the friction part of the repulsion
==========================================

Fig. 7a of the paper: the tangential ("friction") part of the repulsion against xi.

K = -0.6 (concave top, sharp bottom vertex), D = (0.05, 5) L, ds/C = 0.01, alpha = 2, one slice,
N_F = round(200 xi / pi); Be = 10 and 1000; xi = 0.5, 1, 2, 5. For each run the total
tangential repulsion ``sum_i |F^R_i . tau_i| / F^G`` is taken at its maximum over the contact
(the paper's "total tangential component of the resultant steric force" is not defined more
precisely, SPEC A22), together with the signed total at that moment; the profile along the
fiber at that moment is plotted for xi = 2. Other readings are tabulated too: the maximum of the
signed total, the contact-time means of the absolute and signed totals, and the impulse (the time
integral of ``|signed total|``). Paper: small for xi <= 1; at Be = 1000 a jump by a
factor 24 between xi = 1 and 2, at least twice the rigid (Be = 10) value; saturation at xi = 5.

Fig. 7b (fig7b.png, fig7b.csv): the trapped states on K = 0.6 of the paper's panels iii
(Be = 10, xi = 2) and iv (Be = 200, xi = 5), released from their equilibrium shape at
D_y = 5 L as in Figs. 5 and 6, to t = 40 T (Fig. 6's run length). The paper does not give D_x
for them: iii is run at D_x = 0, the one offset of Fig. 6's Be = 10, K = 0.6 row that traps;
iv at D_x = 0.05 L, where Fig. 5 finds it trapped. All runs go through fiberrs.sweep.run_cases.

    python examples/fig7_friction.py [--quick]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, sweep_store, write_table
from fiberrs import Case, Result, analysis, catalog, plotting
from fiberrs.config import config_from_objects
from fiberrs.sweep import run_cases

#: Fig. 7b: (Be, xi, D_x/L) of the trapped states on K = 0.6 (module docstring).
TRAPPED = [(10.0, 2.0, 0.0), (200.0, 5.0, 0.05)]
T_TRAPPED = 40.0


def case(Be: float, xi: float, K: float, Dx_over_L: float) -> Case:
    """N_F = round(200 xi / pi), alpha = 2, ds/C = 0.01, one slice, D_y = 5 L."""
    n = catalog.paper_n_beads(xi)
    return Case(**{**catalog.PAPER_STUDY, "Dx_over_L": Dx_over_L}, n_beads=n, Be=Be, xi=xi, K=K)


def friction_readings(res: Result) -> dict:
    """The candidate readings of the paper's "total tangential component" (SPEC A22), all in
    F^G, and the profile along the fiber at the frame of the largest sum_i |F_tau,i|."""
    n = res.positions.shape[1]
    contact = np.flatnonzero(analysis.contact_mask(res))
    totals = np.array([analysis.friction_totals(res, int(k)) for k in contact]).reshape(-1, 2)
    signed_k, abs_k = totals[:, 0], totals[:, 1]
    i_best = int(np.argmax(abs_k)) if contact.size else -1
    k_best = int(contact[i_best]) if contact.size else -1
    profile = analysis.tangential_repulsion(res, k_best) if k_best >= 0 else np.zeros(n)
    dt = float(res.times[1] - res.times[0])
    return {
        "n": n,
        "abs": float(abs_k.max(initial=0.0)),  # max over contact of sum_i |F_tau,i|
        "signed": float(signed_k[i_best]) if contact.size else 0.0,
        "signed_absmax": float(np.abs(signed_k).max(initial=0.0)),  # max |sum_i F_tau,i|
        "abs_mean": float(abs_k.mean()) if contact.size else 0.0,  # contact-time mean
        "signed_mean": float(abs(signed_k.mean())) if contact.size else 0.0,
        "impulse": float(np.abs(signed_k).sum() * dt),  # integral of |sum F_tau| dt, F^G T
        "t": res.times[k_best] if k_best >= 0 else float("nan"),
        "profile": profile,
    }


MEASURES = ["abs", "signed_absmax", "abs_mean", "signed_mean", "impulse"]


def plot_trapped(runs: list[Result], table: Any, out: Path) -> None:
    """Fig. 7b: the conformation on the K = 0.6 obstacle at the end of each TRAPPED run, with
    earlier shapes from the first contact on (thin, lighter = earlier); fig7b.csv."""
    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 5))
    rows = []
    for ax, res, (Be, xi, dx), (_, row) in zip(axes, runs, TRAPPED, table.iterrows(), strict=True):
        plotting.plot_obstacles(res, ax)
        r = np.asarray(res.positions)[:, :, :2]
        k0 = int(np.flatnonzero(analysis.contact_mask(res))[0])
        for j, k in enumerate(np.linspace(k0, len(r) - 1, 6).astype(int)[:-1]):
            ax.plot(r[k, :, 0], r[k, :, 1], color=plt.cm.Blues(0.3 + 0.12 * j), lw=1)
        ax.plot(r[-1, :, 0], r[-1, :, 1], color="k", lw=2.5, label=f"t = {res.times[-1]:g} T")
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(-0.8, 0.8)
        ax.set_ylim(-0.7, 0.6)
        ax.set_title(f"K = 0.6, Be = {Be:g}, xi = {xi:g}, D_x = {dx:g} L: {row['outcome']}")
        ax.set_xlabel("x / L")
        ax.legend(fontsize=8, loc="lower right")
        rows.append(
            [Be, xi, r.shape[1], dx, row["outcome"], row["residence_time"], row["wall_time"]]
        )
        print(rows[-1])
    axes[0].set_ylabel("y / L")
    fig.suptitle("Fig. 7b: trapped states on K = 0.6 (paper panels iii and iv)")
    fig.tight_layout()
    fig.savefig(out / "fig7b.png", dpi=110)
    print(f"wrote {out / 'fig7b.png'}")
    write_table(
        out / "fig7b.csv",
        ["Be", "xi", "N_F", "Dx_over_L", "outcome", "residence_T", "wall_s"],
        rows,
    )


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig7")
    xis = (0.5, 1.0, 2.0) if args.quick else (0.5, 1.0, 2.0, 5.0)
    t_end = 40.0 if args.quick else 80.0
    friction = [(Be, xi) for Be in (10.0, 1000.0) for xi in xis]
    files = [
        config_from_objects(case(Be, xi, -0.6, 0.05), t_end=t_end, n_frames=int(t_end * 5) + 1)
        for Be, xi in friction
    ] + [
        config_from_objects(case(Be, xi, 0.6, dx), t_end=T_TRAPPED, n_frames=int(T_TRAPPED * 4) + 1)
        for Be, xi, dx in TRAPPED
    ]
    with sweep_store(args, "fig7") as store:
        sw = run_cases(files, store, name="fig7")
        if sw.counts.get("completed", 0) != len(files):
            raise SystemExit(f"runs did not complete:\n{sw.table[['status', 'message']]}")
        runs = sw.results()
    table = sw.table
    results = []
    for i, ((Be, xi), res) in enumerate(zip(friction, runs, strict=False)):
        row = table.iloc[i]
        results.append(
            {"Be": Be, "xi": xi, "outcome": row["outcome"], "wall": row["wall_time"]}
            | friction_readings(res)
        )
    plot_trapped(runs[len(friction) :], table.iloc[len(friction) :], out)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    rows = []
    for Be in (10.0, 1000.0):
        sel = [r for r in results if r["Be"] == Be]
        (line,) = ax1.plot(
            [r["xi"] for r in sel], [r["abs"] for r in sel], "o-", label=f"Be = {Be:g}: max sum |.|"
        )
        ax1.plot(
            [r["xi"] for r in sel],
            [r["signed_absmax"] for r in sel],
            "s--",
            color=line.get_color(),
            label=f"Be = {Be:g}: max |sum|",
        )
        for r in sel:
            rows.append(
                [r["Be"], r["xi"], r["n"], r["outcome"], r["signed"], r["t"]]
                + [r[m] for m in MEASURES]
                + [r["wall"]]
            )
            print(rows[-1])
            if r["xi"] == 2.0:
                s = (np.arange(r["n"]) + 0.5) / r["n"] - 0.5
                ax2.plot(s, r["profile"], label=f"Be = {Be:g}, t = {r['t']:.1f} T")
    ax1.set_xscale("log")
    ax1.set_yscale("log")
    ax1.set_xlabel("xi = L / omega")
    ax1.set_ylabel("tangential repulsion over the contact / F^G")
    ax1.legend()
    ax2.set_xlabel("s / L")
    ax2.set_ylabel("F^R . tau / F^G")
    ax2.set_title("profile along the fiber at xi = 2")
    ax2.legend()
    fig.suptitle("K = -0.6, D_x = 0.05 L: friction from the bead roughness")
    fig.tight_layout()
    fig.savefig(out / "fig7.png", dpi=110)
    print(f"wrote {out / 'fig7.png'}")
    write_table(
        out / "fig7.csv",
        ["Be", "xi", "N_F", "outcome", "friction_signed_at_max", "t_at_max"]
        + ["friction_" + m for m in MEASURES]
        + ["wall_s"],
        rows,
    )
    for m in MEASURES:
        by = {(r["Be"], r["xi"]): r[m] for r in results}
        if by.get((1000.0, 1.0)) and (1000.0, 2.0) in by:
            print(
                f"{m}: Be = 1000 jump xi 1 -> 2: x{by[(1000.0, 2.0)] / by[(1000.0, 1.0)]:.2f}, "
                f"Be 1000 / Be 10 at xi = 2: x{by[(1000.0, 2.0)] / by[(10.0, 2.0)]:.2f} "
                "(paper: x24 and >= 2)"
            )


if __name__ == "__main__":
    main()
