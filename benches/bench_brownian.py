"""One stochastic step (SPEC §13) of the paper-like system against one deterministic
right-hand side, measured in the same run (issue 32: "one stochastic step of 64 fiber beads and
100 obstacle beads at most 10x one deterministic rhs").

A Case of ``--beads`` fiber beads released straight above one slice of ``--obstacle-beads``
beads (``xi = 1``; planar, the exact in-plane reduction), ``kT = 0.01 W L^2``. Prints the mean
of ``--repeats`` calls of ``System.rhs``, then for each noise method the mean time of one step
of ``System.integrate_brownian`` over ``--steps`` steps (one frame at the end), its ratio to the
rhs, and where the time goes (the core's ``seconds_*``: velocities, drift, noise, Jacobian,
factorization and solve). ``--3d`` runs the 3D state instead. Name the CPU beside the numbers.

    .venv/bin/python benches/bench_brownian.py [--beads 64] [--obstacle-beads 100] [--3d]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from fiberrs import Case, Simulation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--beads", type=int, default=64)
    ap.add_argument("--obstacle-beads", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--3d", dest="three_d", action="store_true")
    args = ap.parse_args()
    case = Case(
        n_beads=args.beads,
        Be=100.0,
        xi=1.0,
        ds_over_C=1.0 / args.obstacle_beads,
        Dx_over_L=0.05,
        Dy_over_L=0.6,
        initial_shape="straight",
        kT=0.01,
        seed=1,
    )
    sim = Simulation(case, dt=args.dt, planar=False if args.three_d else None)
    system = sim.system
    y = np.asarray(system.state_from_positions(sim.initial_positions))
    print(
        f"{system.n_fiber_beads} fiber beads, {system.n_obstacle_beads} obstacle beads, "
        f"{'planar' if system.planar else '3D'} state of {system.n_dof} entries"
    )
    system.rhs(0.0, y)  # warm
    t0 = time.perf_counter()
    for _ in range(args.repeats):
        system.rhs(0.0, y)
    rhs = (time.perf_counter() - t0) / args.repeats
    print(f"deterministic rhs: {rhs * 1e3:.3f} ms")
    frames = np.array([0.0, args.steps * args.dt])
    for noise in ("cholesky", "lanczos"):
        out = system.integrate_brownian(
            y,
            0.0,
            frames,
            kT=case.kT,
            dt=args.dt,
            seed=1,
            noise=noise,
            on_frame=lambda k, t, yy, w: None,
        )
        assert out["status"] == "completed", out["message"]
        n = int(out["n_steps"])
        step = out["seconds_total"] / n
        parts = ", ".join(
            f"{key} {out['seconds_' + key] / n * 1e3:.3f}"
            for key in ("rhs", "drift", "noise", "jacobian", "solve")
        )
        extra = ""
        if noise == "lanczos":
            extra = (
                f"; {out['n_lanczos_iterations'] / n:.1f} Lanczos iterations per draw, "
                f"largest error estimate {out['lanczos_error']:.1e}"
            )
        print(
            f"stochastic step, {noise}: {step * 1e3:.3f} ms (x{step / rhs:.1f} the rhs); "
            f"per step in ms: {parts}{extra}"
        )


if __name__ == "__main__":
    main()
