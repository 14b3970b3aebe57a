"""Convergence with N_F, ds/C and rtol
===================================

Convergence study (not in the paper): how the lateral shift and the outcome change with the
fiber resolution N_F, the obstacle resolution ds/C and the solver tolerance rtol.

Base: the paper-like case (xi = 1, K = 0, alpha = 2, Be = 100, D = (0.05, 5) L, one slice,
ds/C = 0.01, N_F = 64, rtol = 1e-6) and a trapping-prone one (K = -0.6, Be = 10, xi = 0.5,
N_F = 32; Fig. 5 lists (10, 0.5, -0.6) as trapped). In the bead model N_F is also the aspect
ratio (epsilon = 1/N_F), so changing it changes the fiber, not only its discretisation: the
paper ties N_F to xi through epsilon (SPEC §6.1). The obstacle bead radius a_O = alpha a is kept
touching (Delta s = 2 a_O) by adjusting alpha with ds/C and N_F, so the bead roughness changes
with the resolution too (the model has no resolution knob that leaves it alone). Writes
convergence.csv and convergence.png. The runs go through fiberrs.sweep.run_cases (each rtol
variant as a case file with its own solver setting).

    python examples/convergence.py [--quick]
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
from _common import output_dir, parse_args, sweep_store, write_table
from fiberrs import Case, Result, analysis
from fiberrs.config import config_from_objects
from fiberrs.sweep import run_cases

BASES = {
    "paper-like": dict(
        n_beads=64,
        Be=100.0,
        xi=1.0,
        K=0.0,
        alpha=2.0,
        ds_over_C=0.01,
        Dx_over_L=0.05,
        Dy_over_L=5.0,
    ),
    "trap-prone": dict(
        n_beads=32,
        Be=10.0,
        xi=0.5,
        K=-0.6,
        alpha=2.0,
        ds_over_C=0.01,
        Dx_over_L=0.05,
        Dy_over_L=5.0,
    ),
}


def readings(res: Result, job: tuple[str, str, object]) -> list:
    """One table row: base, knob, value, outcome, theta0, dx/L, BDF steps, solver seconds."""
    base, knob, value = job
    outcome = analysis.classify(res)
    try:
        s = analysis.lateral_shift(res)
        dx, theta0 = s.delta_x, s.theta0
    except ValueError:
        dx, theta0 = float("nan"), float("nan")
    return [base, knob, value, outcome, theta0, dx, res.stats.n_steps, res.stats.wall_time]


def main() -> None:
    args = parse_args(__doc__)
    out = output_dir(args, "convergence")
    t_end = 60.0 if args.quick else 120.0
    jobs, files = [], []
    for name, p in BASES.items():
        n0 = p["n_beads"]
        for knob, values in [
            ("rtol", [1e-5, 1e-6, 1e-7, 1e-8]),
            ("ds_over_C", [0.02, 0.01, 0.005] if not args.quick else [0.02, 0.01]),
            ("n_beads", [n0 // 2, n0, 2 * n0] if not args.quick else [n0 // 2, n0]),
        ]:
            for v in values:
                params = dict(p)
                rtol = 1e-6
                if knob == "rtol":
                    rtol = float(v)
                else:
                    params[knob] = v
                    # Keep touching obstacle beads (Delta s = 2 a_O): with a = L/(2 N_F),
                    # a_O = alpha a must follow both the obstacle and the fiber resolution.
                    if knob == "ds_over_C":
                        params["alpha"] = p["alpha"] * float(v) / p["ds_over_C"]
                    else:
                        params["alpha"] = p["alpha"] * int(v) / n0
                jobs.append((name, knob, v))
                files.append(
                    config_from_objects(
                        Case(**params), t_end=t_end, n_frames=int(t_end * 4) + 1, rtol=rtol
                    )
                )
    with sweep_store(args, "convergence") as store:
        sw = run_cases(files, store, name="convergence")
        if sw.counts.get("completed", 0) != len(files):
            raise SystemExit(f"runs did not complete:\n{sw.table[['status', 'message']]}")
        rows = [readings(res, job) for res, job in zip(sw.results(), jobs, strict=True)]
    for r in rows:
        print(r)
    write_table(
        out / "convergence.csv",
        ["base", "knob", "value", "outcome", "theta0", "dx_over_L", "n_steps", "wall_s"],
        rows,
    )
    plot(rows, out)


def plot(rows: list[list], out: Path) -> None:
    """delta x / L and theta(0) of the paper-like base against each knob; trapped runs marked."""
    knobs = [("rtol", "rtol"), ("ds_over_C", "ds / C"), ("n_beads", "N_F")]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, (knob, label) in zip(axes, knobs, strict=True):
        twin = ax.twinx()
        for base, marker in (("paper-like", "o"), ("trap-prone", "x")):
            sel = [r for r in rows if r[0] == base and r[1] == knob]
            xs = [float(r[2]) for r in sel]
            if base == "paper-like":
                ax.plot(xs, [r[5] for r in sel], marker + "-", color="tab:blue", label="dx/L")
                twin.plot(xs, [r[4] for r in sel], "s--", color="tab:orange", label="theta(0)")
            else:
                trapped = [x for x, r in zip(xs, sel, strict=True) if r[3] == "trapped"]
                ax.scatter(
                    trapped,
                    [ax.get_ylim()[0]] * len(trapped),
                    marker="v",
                    color="k",
                    label="trap-prone case trapped",
                )
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("dx / L (paper-like)")
        twin.set_ylabel("theta(0)")
        ax.legend(loc="upper left", fontsize=7)
        twin.legend(loc="upper right", fontsize=7)
    fig.suptitle(
        "Convergence: lateral shift and exit tilt (Be 100, xi 1, K 0); trapping of (10, 0.5, -0.6)"
    )
    fig.tight_layout()
    fig.savefig(out / "convergence.png", dpi=110)
    print(f"wrote {out / 'convergence.png'}")


if __name__ == "__main__":
    main()
