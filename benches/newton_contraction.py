"""What makes a reused Newton matrix fail: the contraction factor of the modified Newton
iteration with a Jacobian from an earlier state, split into its parts.

A BDF step solves ``y = psi + c f(y)`` by Newton iterations on ``I - c J_old``; their error
contracts by the spectral radius ``rho`` of ``(I - c J_old)^-1 c (J_true - J_old)`` per
iteration (``J_true``: central finite differences of the Rust rhs). Newton fails when ``rho``
nears 1 (diffsol declares divergence above 0.9, or when the rate cannot converge in its
remaining iterations). ``J = M_eff K`` (SPEC §4.4); for states ``lag`` earlier, the table
gives ``rho`` for

* ``stale``: ``M_eff K`` evaluated at the earlier state (what a reused matrix is);
* ``M old, K new`` and ``M new, K old``: one factor from each state;
* ``co-rotated``: ``R J_old R^T``, ``R_i`` the smallest rotation of bead ``i``'s tangent from the
  earlier state to this one (the Rust integrator's co-rotated solves);
* ``fiber-rotated``: the same with one rigid rotation per fiber (end-to-end vector);

and ``fresh``: ``M_eff K`` at the state itself (the neglected ``dM/dR F`` term alone).

Two scenes: 8 fibers of the suspension benchmark settling freely (t = 0.5 T), and the
paper-like single fiber gliding over its obstacle (t = 15 T).

    python benches/newton_contraction.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import fiberrs
import numpy as np
from fiberrs import Simulation

sys.path.insert(0, str(Path(__file__).parent))
from bench_suspension import scene  # noqa: E402


def fd_jacobian(system: object, y: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    """Central finite differences of ``System.rhs`` (column by column)."""
    n = len(y)
    jac = np.empty((n, n))
    for k in range(n):
        yp, ym = y.copy(), y.copy()
        yp[k] += eps
        ym[k] -= eps
        jac[:, k] = (np.asarray(system.rhs(0.0, yp)) - np.asarray(system.rhs(0.0, ym))) / (2 * eps)
    return jac


def rotations(angles: np.ndarray) -> np.ndarray:
    """Block-diagonal planar rotations by ``angles`` (one per bead)."""
    n = len(angles)
    r = np.zeros((2 * n, 2 * n))
    c, s = np.cos(angles), np.sin(angles)
    for i in range(n):
        r[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = [[c[i], -s[i]], [s[i], c[i]]]
    return r


def bead_angles(p: np.ndarray, offsets: list[int]) -> np.ndarray:
    """Angle of each bead's tangent (central differences, one-sided at the ends)."""
    out = []
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        t = np.gradient(p[a:b, :2], axis=0)
        out.append(np.arctan2(t[:, 1], t[:, 0]))
    return np.concatenate(out)


def fiber_angles(p: np.ndarray, offsets: list[int]) -> np.ndarray:
    """Angle of each fiber's end-to-end vector, repeated for its beads."""
    out = []
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        e = p[b - 1, :2] - p[a, :2]
        out.append(np.full(b - a, math.atan2(e[1], e[0])))
    return np.concatenate(out)


def analyse(
    label: str, sim: Simulation, t0: float, dt: float, lags: list[int], cs: list[float]
) -> None:
    system = sim.system
    start = sim.run(t0, n_frames=2) if t0 > 0 else None
    p0 = start.positions[-1] if start is not None else sim.initial_positions
    y0 = np.asarray(system.state_from_positions(p0))
    n_frames = max(lags) + 1
    frames = t0 + dt * np.arange(n_frames)
    states: list[np.ndarray] = []

    def keep(k: int, t: float, y: np.ndarray) -> bool:
        states.append(np.array(y))
        return False

    system.integrate_bdf(
        y0, t0, frames[-1], frames, rtol=1e-6, atol=1e-8, max_step=math.inf, on_frame=keep
    )
    pos = [np.asarray(system.positions_from_state(s)) for s in states]
    k = len(states) - 1
    y = states[k]
    n = len(y)
    xy = np.array([[3 * i, 3 * i + 1] for i in range(n // 2)]).ravel()
    offsets = list(system.fiber_offsets)

    def meff(j: int) -> np.ndarray:
        return np.asarray(system.effective_mobility(pos[j]))

    def kmat(j: int) -> np.ndarray:
        return np.asarray(system.force_jacobian(pos[j]))[np.ix_(xy, xy)]

    j_true = fd_jacobian(system, y)
    m_new, k_new = meff(k), kmat(k)
    eye = np.eye(n)
    print(f"\n{label}: t = {frames[-1]:.3f} T, n_dof = {n}")
    print(
        f"  {'c':>6} {'lag T':>7} {'stale':>7} {'M old,K new':>12} {'M new,K old':>12} "
        f"{'co-rotated':>11} {'fiber-rot.':>11}"
    )

    def contraction(c: float, j_old: np.ndarray) -> float:
        e = np.linalg.solve(eye - c * j_old, c * (j_true - j_old))
        return float(np.max(np.abs(np.linalg.eigvals(e))))

    for c in cs:

        def rho(j_old: np.ndarray, c: float = c) -> float:
            return contraction(c, j_old)

        print(f"  {c:6.3f} {'fresh':>7} {rho(m_new @ k_new):7.3f}")
        for lag in lags:
            j = k - lag
            m_old, k_old = meff(j), kmat(j)
            j_old = m_old @ k_old
            rb = rotations(bead_angles(pos[k], offsets) - bead_angles(pos[j], offsets))
            rf = rotations(fiber_angles(pos[k], offsets) - fiber_angles(pos[j], offsets))
            print(
                f"  {c:6.3f} {lag * dt:7.3f} {rho(j_old):7.3f} {rho(m_old @ k_new):12.3f} "
                f"{rho(m_new @ k_old):12.3f} {rho(rb @ j_old @ rb.T):11.3f} "
                f"{rho(rf @ j_old @ rf.T):11.3f}"
            )


def main() -> None:
    analyse(
        "8 fibers settling freely (suspension benchmark scene, dense Jacobian)",
        Simulation(scene(8, 1), integrator="rust", jacobian="dense"),
        0.4,
        0.01,
        [5, 10],
        [0.01, 0.04],
    )
    analyse(
        "paper-like fiber gliding over the obstacle",
        Simulation(fiberrs.catalog.case("paper-like"), rtol=1e-6, integrator="rust"),
        15.0,
        0.002,
        [3, 10, 30],
        [0.001, 0.003],
    )


if __name__ == "__main__":
    main()
