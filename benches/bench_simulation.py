"""Benchmark of a whole simulation: the "paper-like" run of the simulation issue, with both
integrators (scipy's BDF, the reference, and the Rust-native BDF), measured side by side in
one run, with the profile of each.

N_F = 64, xi = 1, one slice of 100 beads (ds/C = 0.01), alpha = 2, K = 0, Be = 100,
D_x/L = 0.05, D_y/L = 5, from the equilibrium shape to t = 60 T, rtol 1e-6.

Integrators: the runs alternate (scipy, rust, scipy, ...) and the best of ``--repeat`` of each
is reported with the ratio. Profiles (separate, instrumented runs): the scipy path with timers
around the rhs, Jacobian, LU and solve calls (the rest is scipy's Python step loop); the Rust
path from the integrator's own timers (``System.integrate_bdf``'s ``seconds_*``).

The baseline, measured in the same run, is a plain vectorised numpy/scipy implementation of the
same method (dense RPY blocks per call, the obstacle mobility Cholesky-factored once with
scipy, forces and the Jacobian M_eff K in numpy) driven by the same scipy BDF. By default the
baseline's per-call costs are measured and multiplied by the call counts of the fiberrs run
(plus the measured scipy overhead); ``--full-baseline`` integrates the baseline for real
(about a minute or more).

    python benches/bench_simulation.py [--full-baseline] [--repeat 3] [--integrators-only]
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import fiberrs
import numpy as np
from fiberrs import Simulation, _core
from fiberrs.params import INTEGRATORS
from scipy.integrate import BDF
from scipy.linalg import cho_factor, cho_solve, solve_triangular

PAPER_LIKE = fiberrs.catalog.case("paper-like")


def rpy_blocks(ra: np.ndarray, aa: np.ndarray, rb: np.ndarray, ab: np.ndarray) -> np.ndarray:
    """Dense RPY blocks (len(ra)*3, len(rb)*3), vectorised over pairs (eta = 1)."""
    d = ra[:, None, :] - rb[None, :, :]
    r = np.linalg.norm(d, axis=2)
    ai, aj = aa[:, None], ab[None, :]
    s2 = ai**2 + aj**2
    with np.errstate(divide="ignore", invalid="ignore"):
        e = d / r[..., None]
        f1 = (1 + s2 / (3 * r**2)) / (8 * np.pi * r)
        g1 = (1 - s2 / r**2) / (8 * np.pi * r)
        c = 1 / (6 * np.pi * ai * aj * 32 * r**3)
        f2 = c * (16 * r**3 * (ai + aj) - ((ai - aj) ** 2 + 3 * r**2) ** 2)
        g2 = c * 3 * ((ai - aj) ** 2 - r**2) ** 2
    far = r > ai + aj
    mid = (~far) & (r > np.abs(ai - aj))
    f = np.where(far, f1, np.where(mid, f2, 1 / (6 * np.pi * np.maximum(ai, aj))))
    g = np.where(far, g1, np.where(mid, g2, 0.0))
    e = np.nan_to_num(e)
    blk = f[..., None, None] * np.eye(3) + g[..., None, None] * e[..., :, None] * e[..., None, :]
    return blk.transpose(0, 2, 1, 3).reshape(3 * len(ra), 3 * len(rb))


class NumpyReference:
    """The method in plain numpy (planar state, 3D hydrodynamics)."""

    def __init__(self, sim: Simulation) -> None:
        case = PAPER_LIKE
        self.n = case.n_beads
        self.a = case.fiber_radius
        self.kb = case.bending_modulus / (2 * self.a)
        self.ks = case.stretching_modulus / (2 * self.a)
        self.ro = sim.obstacle_positions
        self.ao = sim.obstacle_radii
        self.af = np.full(self.n, self.a)
        # Self blocks come out of regime III at r = 0: 1/(6 pi a) I.
        moo = rpy_blocks(self.ro, self.ao, self.ro, self.ao)
        self.cho = cho_factor(moo, lower=True)
        self.lower = np.tril(self.cho[0])
        self.fr = case.repulsion_ratio

    def positions(self, y: np.ndarray) -> np.ndarray:
        return np.column_stack([y.reshape(-1, 2), np.zeros(self.n)])

    def mobility_ff(self, r: np.ndarray) -> np.ndarray:
        return rpy_blocks(r, self.af, r, self.af)

    def forces(self, r: np.ndarray) -> np.ndarray:
        f = np.zeros_like(r)
        f[:, 1] = -1.0 / self.n
        t = np.diff(r, axis=0)
        ell = np.linalg.norm(t, axis=1)
        th = t / ell[:, None]
        tau = self.ks * (ell - 2 * self.a)[:, None] * th
        f[:-1] += tau
        f[1:] -= tau
        u, v, lu, lv = th[:-1], th[1:], ell[:-1], ell[1:]
        c = np.sum(u * v, axis=1)[:, None]
        p = (v - c * u) / lu[:, None]
        q = (u - c * v) / lv[:, None]
        f[:-2] -= self.kb * p
        f[1:-1] += self.kb * (p - q)
        f[2:] += self.kb * q
        d = r[:, None, :] - self.ro[None, :, :]
        dist2 = np.sum(d**2, axis=2)
        sigma = self.a + self.ao[None, :]
        rc2 = (1.1 * sigma) ** 2
        qq = rc2 - sigma**2
        w = np.where(dist2 < rc2, self.fr / sigma * ((rc2 - dist2) / qq) ** 4, 0.0)
        f += np.sum(w[..., None] * d, axis=1)
        return f

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        r = self.positions(y)
        f = self.forces(r).ravel()
        mof = rpy_blocks(self.ro, self.ao, r, self.af)
        u = self.mobility_ff(r) @ f - mof.T @ cho_solve(self.cho, mof @ f)
        return u.reshape(-1, 3)[:, :2].ravel()

    def effective_mobility(self, y: np.ndarray) -> np.ndarray:
        r = self.positions(y)
        mof = rpy_blocks(self.ro, self.ao, r, self.af)
        yy = solve_triangular(self.lower, mof, lower=True)
        return self.mobility_ff(r) - yy.T @ yy

    def jacobian(self, t: float, y: np.ndarray) -> np.ndarray:
        r = self.positions(y)
        meff = self.effective_mobility(y)
        k = np.zeros((3 * self.n, 3 * self.n))
        h = 1e-7
        base = self.forces(r).ravel()
        for j in range(3 * self.n):  # finite-difference force Jacobian, as research scripts do
            rp = r.copy().ravel()
            rp[j] += h
            k[:, j] = (self.forces(rp.reshape(-1, 3)).ravel() - base) / h
        keep = np.array([3 * i + c for i in range(self.n) for c in (0, 1)])
        return (meff @ k)[np.ix_(keep, keep)]


def per_call(fun, *args, repeat: int = 50) -> float:
    fun(*args)
    t0 = time.perf_counter()
    for _ in range(repeat):
        fun(*args)
    return (time.perf_counter() - t0) / repeat


class _Timed:
    """A wrapper that accumulates the wall time of calls to ``fn``."""

    def __init__(self, fn: Any) -> None:
        self.fn, self.seconds, self.calls = fn, 0.0, 0

    def __call__(self, *args: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.fn(*args)
        finally:
            self.seconds += time.perf_counter() - t0
            self.calls += 1


class _TimedSystem:
    """A Rust system whose ``rhs`` and ``jacobian`` are timed (every other attribute is the
    system's)."""

    def __init__(self, system: Any) -> None:
        self._system = system
        self.rhs = _Timed(system.rhs)
        self.jacobian = _Timed(system.jacobian)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._system, name)


class _TimedLu:
    """``_core.lu_factor`` with its factorizations and the factors' solves timed."""

    def __init__(self) -> None:
        self.factor = _Timed(_core.lu_factor)
        self.solve_seconds = 0.0

    def __call__(self, a: np.ndarray) -> Any:
        lu = self.factor(a)
        outer = self

        class Factor:
            def solve(self, b: np.ndarray) -> np.ndarray:
                t0 = time.perf_counter()
                try:
                    return lu.solve(b)
                finally:
                    outer.solve_seconds += time.perf_counter() - t0

        return Factor()


def profile_scipy(case: Any) -> dict[str, float]:
    """Seconds in rhs, Jacobian, LU, solves and the rest (scipy's Python loop) of one
    instrumented scipy run."""
    sim = Simulation(case, rtol=1e-6, integrator="scipy")
    timed = _TimedSystem(sim.system)
    sim.system = timed
    lu = _TimedLu()
    real = fiberrs._core.lu_factor
    fiberrs._core.lu_factor = lu  # type: ignore[attr-defined]
    try:
        res = sim.run(60.0, n_frames=121)
    finally:
        fiberrs._core.lu_factor = real  # type: ignore[attr-defined]
    total = res.stats.wall_time
    parts = {
        "rhs": timed.rhs.seconds,
        "jacobian": timed.jacobian.seconds,
        "LU": lu.factor.seconds,
        "solves": lu.solve_seconds,
    }
    parts["integrator (Python)"] = total - sum(parts.values())
    parts["total"] = total
    return parts


def profile_rust(sim: Simulation) -> dict[str, float]:
    """The Rust integrator's own timers over one run (no frames recorded)."""
    y0 = np.asarray(sim.system.state_from_positions(sim.initial_positions))
    frames = np.linspace(0.0, 60.0, 121)
    out = sim.system.integrate_bdf(
        y0, 0.0, 60.0, frames, rtol=1e-6, atol=1e-8, max_step=math.inf, on_frame=lambda *a: False
    )
    parts = {
        "rhs": out["seconds_rhs"],
        "jacobian": out["seconds_jacobian"],
        "LU": out["seconds_lu"],
        "solves": out["seconds_solve"],
    }
    parts["integrator (Rust)"] = out["seconds_total"] - sum(parts.values())
    parts["total"] = out["seconds_total"]
    return parts


def compare_integrators(repeat: int) -> dict[str, Any]:
    """Best-of-``repeat`` runs of both integrators (alternating), their ratio and profiles."""
    sims = {name: Simulation(PAPER_LIKE, rtol=1e-6, integrator=name) for name in INTEGRATORS}
    best: dict[str, Any] = {}
    for _ in range(repeat):
        for name, sim in sims.items():
            res = sim.run(60.0, n_frames=121)
            if name not in best or res.stats.wall_time < best[name].stats.wall_time:
                best[name] = res
    print(f"  integrators, best of {repeat} (alternating runs):")
    for name, res in best.items():
        st = res.stats
        shift = fiberrs.analysis.lateral_shift(res, theta_tol=2e-3)
        print(
            f"    {name:5s} {st.wall_time:6.3f} s: steps {st.n_steps}, rhs {st.n_rhs}, jacobian "
            f"{st.n_jacobian}, LU {st.n_lu}; {fiberrs.analysis.classify(res)}, "
            f"delta x/L {shift.delta_x:.5f}"
        )
    ratio = best["scipy"].stats.wall_time / best["rust"].stats.wall_time
    gap = float(np.max(np.abs(best["scipy"].positions - best["rust"].positions)))
    print(f"    ratio scipy / rust: x{ratio:.2f}; largest position difference {gap:.2e} L")
    profiles = {"scipy": profile_scipy(PAPER_LIKE), "rust": profile_rust(sims["rust"])}
    print("  profile (seconds, one instrumented run each):")
    keys = ["rhs", "jacobian", "LU", "solves"]
    print("    " + " ".join(f"{k:>10s}" for k in ["", *keys, "integrator", "total"]))
    for name, p in profiles.items():
        rest = p["total"] - sum(p[k] for k in keys)
        row = [p[k] for k in keys] + [rest, p["total"]]
        print(f"    {name:>10s} " + " ".join(f"{v:10.3f}" for v in row))
    return {"best": best, "ratio": ratio, "profiles": profiles}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--full-baseline", action="store_true", help="integrate the numpy baseline")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each integrator (best reported)")
    ap.add_argument(
        "--integrators-only", action="store_true", help="only the scipy / Rust comparison"
    )
    args = ap.parse_args()

    fiberrs.equilibrium_shape(PAPER_LIKE.n_beads, PAPER_LIKE.Be)  # cached, not timed
    print(f"fiberrs {fiberrs.__version__}: paper-like run, N_F=64, N_O=100, 0 -> 60 T, rtol 1e-6")
    best = compare_integrators(args.repeat)["best"]["scipy"]
    if args.integrators_only:
        return
    sim = Simulation(PAPER_LIKE, rtol=1e-6)
    st = best.stats
    y = np.asarray(sim.system.state_from_positions(best.positions[60]))
    t_rhs = per_call(sim.system.rhs, 0.0, y, repeat=2000)
    # Per-call Jacobian cost without the M_eff reuse (every call rebuilds M_eff).
    fresh = fiberrs.build_system(sim.scene, None, 0.0)
    t_jac = per_call(fresh.jacobian, 0.0, y, repeat=200)
    ref = NumpyReference(sim)
    np.testing.assert_allclose(ref.rhs(0.0, y), sim.system.rhs(0.0, y), rtol=1e-9, atol=1e-12)
    r_rhs = per_call(ref.rhs, 0.0, y, repeat=200)
    r_jac = per_call(ref.jacobian, 0.0, y, repeat=5)
    r_meff = per_call(ref.effective_mobility, y, repeat=20)
    print(
        f"  per call: rhs {t_rhs * 1e6:.1f} us (numpy {r_rhs * 1e6:.0f} us, x{r_rhs / t_rhs:.0f});"
        f" jacobian {t_jac * 1e3:.3f} ms without M_eff reuse (numpy: {r_jac * 1e3:.1f} ms with a"
        f" finite-difference K as in the research scripts, {r_meff * 1e3:.1f} ms for M_eff alone)"
    )
    est_fd = st.n_rhs * r_rhs + st.n_jacobian * r_jac + st.n_steps * 100e-6
    est_an = st.n_rhs * r_rhs + st.n_jacobian * r_meff + st.n_steps * 100e-6
    print(
        "  numpy baseline estimated from its per-call costs x the scipy path's call counts + "
        f"100 us/step of scipy: {est_an:.0f} s with an analytic K (M_eff cost only), {est_fd:.0f}"
        f" s with the finite-difference K -> fiberrs (scipy path) is x{est_an / st.wall_time:.0f}"
        f" (x{est_fd / st.wall_time:.0f}) faster"
    )
    if args.full_baseline:
        y0 = np.asarray(sim.system.state_from_positions(sim.initial_positions))
        solver = BDF(ref.rhs, 0.0, y0, 60.0, rtol=1e-6, atol=1e-8, jac=ref.jacobian)
        t0 = time.perf_counter()
        steps = 0
        while solver.status == "running":
            solver.step()
            steps += 1
        wall = time.perf_counter() - t0
        print(
            f"  numpy baseline, integrated: {wall:.1f} s, {steps} steps, {solver.nfev} rhs, "
            f"{solver.njev} jacobian -> fiberrs (scipy path) is x{wall / st.wall_time:.0f} faster"
        )


if __name__ == "__main__":
    main()
