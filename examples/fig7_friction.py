"""Fig. 7a of the paper: the tangential ("friction") part of the repulsion against xi.

K = -0.6 (concave top, sharp bottom vertex), D = (0.05, 5) L, ds/C = 0.01, alpha = 2, one slice,
N_F = round(200 xi / pi); Be = 10 and 1000; xi = 0.5, 1, 2, 5. For each run the total
tangential repulsion sum_i |F^R_i . tau_i| / F^G is taken at its maximum over the contact
(the paper's "total tangential component of the resultant steric force" is not defined more
precisely, SPEC A22), together with the signed total at that moment; the profile along the
fiber at that moment is plotted for xi = 2. Other readings are tabulated too: the maximum of the
signed total, the contact-time means of the absolute and signed totals, and the impulse (the time
integral of |signed total|). Paper: small for xi <= 1; at Be = 1000 a jump by a
factor 24 between xi = 1 and 2, at least twice the rigid (Be = 10) value; saturation at xi = 5.

    python examples/fig7_friction.py [--quick]
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import matplotlib.pyplot as plt
import numpy as np
from _common import output_dir, parse_args, write_table
from fiberrs import Case, Simulation, analysis


def run_one(params: tuple[float, float, float]) -> dict:
    Be, xi, t_end = params
    n = int(round(200 * xi / np.pi))
    case = Case(
        n_beads=n, Be=Be, xi=xi, K=-0.6, alpha=2, ds_over_C=0.01, Dx_over_L=0.05, Dy_over_L=5
    )
    res = Simulation(case).run(t_end, n_frames=int(t_end * 5) + 1)
    contact = np.flatnonzero(analysis.contact_mask(res))
    totals = np.array([analysis.friction_totals(res, int(k)) for k in contact]).reshape(-1, 2)
    signed_k, abs_k = totals[:, 0], totals[:, 1]
    i_best = int(np.argmax(abs_k)) if contact.size else -1
    k_best = int(contact[i_best]) if contact.size else -1
    profile = analysis.tangential_repulsion(res, k_best) if k_best >= 0 else np.zeros(n)
    dt = float(res.times[1] - res.times[0])
    return {
        "Be": Be,
        "xi": xi,
        "n": n,
        "outcome": analysis.classify(res),
        # Candidate readings of the paper's "total tangential component" (SPEC A22), all in F^G:
        "abs": float(abs_k.max(initial=0.0)),  # max over contact of sum_i |F_tau,i|
        "signed": float(signed_k[i_best]) if contact.size else 0.0,
        "signed_absmax": float(np.abs(signed_k).max(initial=0.0)),  # max |sum_i F_tau,i|
        "abs_mean": float(abs_k.mean()) if contact.size else 0.0,  # contact-time mean
        "signed_mean": float(abs(signed_k.mean())) if contact.size else 0.0,
        "impulse": float(np.abs(signed_k).sum() * dt),  # integral of |sum F_tau| dt, F^G T
        "t": res.times[k_best] if k_best >= 0 else float("nan"),
        "profile": profile,
        "wall": res.stats.wall_time,
    }


MEASURES = ["abs", "signed_absmax", "abs_mean", "signed_mean", "impulse"]


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "fig7")
    xis = (0.5, 1.0, 2.0) if args.quick else (0.5, 1.0, 2.0, 5.0)
    t_end = 40.0 if args.quick else 80.0
    jobs = [(Be, xi, t_end) for Be in (10.0, 1000.0) for xi in xis]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(run_one, jobs))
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
