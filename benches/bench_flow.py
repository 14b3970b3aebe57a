"""Cost of an ambient flow (SPEC §11.1) in the Rust core: System.rhs and System.jacobian of the
paper-like scene of bench_core.py (N_F = 64 beads above one 100-bead ring, planar) without a
flow and with a uniform, a shear and a Poiseuille flow, as ratios measured in one run; and
System.flow_at on a grid of probes.

    python benches/bench_flow.py [--quick]

With a flow the rhs adds ``u~(R_F)`` (N_F evaluations) and ``M_FO lambda_inf``, which rides
on the constraint's own ``M_FO`` product (one subtraction of 3 N_O numbers); the Jacobian adds
one 3x3 block per fiber bead (N_F N_O pair derivatives). Target: at most 10% on the rhs.
Nothing is asserted (timings depend on the machine and its load; best of several repeats).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import types
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from fiberrs import _core

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_core  # noqa: E402  (the scene and the timer of the core benchmark)

FLOWS: dict[str, dict[str, Any] | None] = {
    "none": None,
    "uniform": {"kind": "uniform", "velocity": [0.3, -0.5, 0.0]},
    "shear": {
        "kind": "linear",
        "velocity": [0.0, 0.0, 0.0],
        "gradient": [[0.0, 0.8, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        "origin": [0.0, 0.0, 0.0],
    },
    "poiseuille": {
        "kind": "poiseuille",
        "max_velocity": 1.0,
        "direction": [1.0, 0.0, 0.0],
        "across": [0.0, 1.0, 0.0],
        "center": 0.0,
        "half_width": 2.0,
    },
}


@contextlib.contextmanager
def core_with_flow(flow: dict[str, Any] | None) -> Iterator[None]:
    """Makes bench_core.make_system build its scene with ``flow`` (its System gets the keyword),
    so that both cases are the very same scene."""
    real = bench_core._core
    shim = types.SimpleNamespace(System=partial(_core.System, flow=flow))
    bench_core._core = shim  # type: ignore[assignment]
    try:
        yield
    finally:
        bench_core._core = real


def bench_rhs_jacobian(n_f: int, n_o: int, repeat: int) -> None:
    print(f"\n## System.rhs / System.jacobian, N_F = {n_f}, N_O = {n_o} (one ring, planar)")
    hdr = (
        f"{'flow':>11} {'rhs us':>9} {'rhs ratio':>9} {'jacobian ms':>12} {'jac ratio':>9} "
        f"{'cpu/wall':>8}"
    )
    print(hdr)
    print("-" * len(hdr))
    base: tuple[float, float] | None = None
    # Interleave the cases twice and keep the best of each, so that a change of machine load
    # during the run does not favour one case.
    best: dict[str, list[float]] = {}
    for _ in range(2):
        for name, flow in FLOWS.items():
            with core_with_flow(flow):
                system, y = bench_core.make_system(n_f, n_o, 1)
            t_rhs, _ = bench_core.best_time(partial(system.rhs, 0.0, y), repeat)
            t_jac, load = bench_core.best_time(partial(system.jacobian, 0.0, y), repeat)
            old = best.get(name, [np.inf, np.inf, 0.0])
            best[name] = [min(old[0], t_rhs), min(old[1], t_jac), load]
    for name, (t_rhs, t_jac, load) in best.items():
        if base is None:
            base = (t_rhs, t_jac)
        print(
            f"{name:>11} {t_rhs * 1e6:>9.1f} {t_rhs / base[0]:>9.3f} {t_jac * 1e3:>12.3f} "
            f"{t_jac / base[1]:>9.3f} {load:>8.2f}"
        )


def bench_flow_at(n_f: int, n_o: int, side: int) -> None:
    print(f"\n## System.flow_at on a {side} x {side} grid of probes (N_O = {n_o})")
    with core_with_flow(FLOWS["uniform"]):
        system, y = bench_core.make_system(n_f, n_o, 1)
    g = np.linspace(-1.5, 1.5, side)
    xx, yy = np.meshgrid(g, g)
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    pos = system.positions_from_state(y)
    for label, args in [("obstacle only", (pts,)), ("with the fiber", (pts, pos))]:
        system.flow_at(*args)
        t0 = time.perf_counter()
        system.flow_at(*args)
        t = time.perf_counter() - t0
        print(f"{label:>15}: {t * 1e3:8.2f} ms ({t / len(pts) * 1e9:.0f} ns per probe)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()
    repeat = 3 if args.quick else 7
    info = bench_core.machine()
    print(f"machine: {info['model']}, {info['cores']} cores")
    bench_rhs_jacobian(64, 100, repeat)
    bench_flow_at(64, 100, 100 if args.quick else 300)


if __name__ == "__main__":
    main()
