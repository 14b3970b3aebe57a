"""The deep-obstacle options of the core System from Python (SPEC §11.3, issue 12): keywords,
the resolved mode, errors naming the keyword, memory refusal, and non-convergence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fiberrs import _core
from fiberrs.errors import (
    FiberrsError,
    InvalidArgumentError,
    SolverConvergenceError,
    TooLargeError,
)

A = 1.0 / 150.0
A_O = 0.61 * A


def rings(n_rings: int, per_ring: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Set I-like rings: a circle of radius 0.5/7.71, hcp stacking about z = 0."""
    r = 0.5 / 7.71
    pts = []
    for m in np.arange(n_rings) - (n_rings - 1) / 2:
        delta = 0.5 if int(abs(m)) % 2 else 0.0
        t = 2 * math.pi * (np.arange(per_ring) + delta) / per_ring
        pts.append(np.c_[r * np.sin(t), r * np.cos(t), np.full(per_ring, math.sqrt(3) * A_O * m)])
    p = np.vstack(pts)
    return p, np.full(len(p), A_O)


def system(n_rings: int, **kw: object) -> _core.System:
    p, a = rings(n_rings)
    return _core.System(
        [15],
        [A],
        [1 / 200],
        [200.0],
        [[0.0, -1 / 15, 0.0]],
        p,
        a,
        obstacle_rings=[50] * n_rings,
        **kw,
    )


def fiber() -> np.ndarray:
    x = (np.arange(15) - 7) * 2 * A
    return np.c_[x, np.full(15, 0.5 / 7.71 + A_O + 3 * A) + 4 * x**2, np.zeros(15)]


def test_default_is_dense_and_exact_and_mode_reports_it() -> None:
    m = system(3).obstacle_mode
    assert m["solver"] == "dense" and m["constraint_rings"] == "all"
    assert m["n_near"] == 150 and m["preconditioner_blocks"] == 0 and m["cg_solves"] == 0


def test_iterative_matches_dense_and_counts_iterations() -> None:
    dense = system(7, obstacle_solver="dense")
    it = system(7, obstacle_solver="iterative", constraint_rings="all")
    u_d, u_i = dense.velocities(fiber()), it.velocities(fiber())
    # CG to 1e-11 relative residual; kappa(M_OO) < 1e3 (see tests/deep.rs): 1e-8 relative.
    assert np.linalg.norm(u_i - u_d) <= 1e-8 * np.linalg.norm(u_d)
    m = it.obstacle_mode
    assert m["solver"] == "iterative" and m["preconditioner_blocks"] >= 2
    assert m["cg_solves"] == 1 and m["last_cg_iterations"] > 1
    assert 0.0 < m["last_cg_residual"] <= 1e-11


def test_central_rings_take_the_middle_rings() -> None:
    s = system(7, obstacle_solver="dense", constraint_rings=3)
    m = s.obstacle_mode
    assert m["constraint_rings"] == 3 and m["n_near"] == 150 and m["n_jacobian"] == 150
    # "auto" is exact with the iterative solver too; its Jacobian uses a near field (at most
    # JACOBIAN_RINGS = 15 rings: here the whole 7-ring obstacle).
    auto = system(7, obstacle_solver="iterative").obstacle_mode
    assert auto["constraint_rings"] == "all" and auto["n_jacobian"] == 50 * 7


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"obstacle_solver": "cg"}, "obstacle_solver"),
        ({"constraint_rings": "some"}, "constraint_rings"),
        ({"constraint_rings": 0}, "constraint_rings"),
        ({"constraint_rings": True}, "constraint_rings"),
        ({"constraint_rings": 2.5}, "constraint_rings"),
        ({"dense_memory_limit": -1.0}, "dense_memory_limit"),
        ({"dense_memory_limit": math.nan}, "dense_memory_limit"),
        ({"solver_tolerance": 0.0}, "solver_tolerance"),
        ({"solver_tolerance": 2.0}, "solver_tolerance"),
        ({"solver_max_iterations": 0}, "solver_max_iterations"),
        ({"obstacle_rings": [50, 50, -1]}, "obstacle_rings"),
        ({"obstacle_rings": [50, 50, 49]}, "obstacle_rings"),
        ({"obstacle_ring_obstacle": [0, 1]}, "obstacle_ring_obstacle"),
    ],
)
def test_bad_values_name_the_keyword(kw: dict[str, object], name: str) -> None:
    args = {"obstacle_rings": [50] * 3, **kw}
    p, a = rings(3)
    with pytest.raises(InvalidArgumentError, match=name):
        _core.System([15], [A], [1 / 200], [200.0], [[0.0, -1 / 15, 0.0]], p, a, **args)


def test_memory_refusal_names_the_numbers_and_auto_falls_back() -> None:
    tiny = 1e-3  # GiB: below the 31-ring dense factorization (0.17 GiB), above nothing else
    with pytest.raises(TooLargeError, match="dense_memory_limit") as exc:
        system(31, obstacle_solver="dense", dense_memory_limit=tiny)
    assert isinstance(exc.value, MemoryError) and isinstance(exc.value, FiberrsError)
    assert str(int(tiny * 2**30)) in str(exc.value)
    auto = system(31, dense_memory_limit=0.15, constraint_rings=3)
    assert auto.obstacle_mode["solver"] == "iterative"


def test_non_convergence_raises_with_the_residual() -> None:
    s = system(7, obstacle_solver="iterative", constraint_rings="all", solver_max_iterations=1)
    with pytest.raises(SolverConvergenceError, match=r"residual .* after 1 iterations") as exc:
        s.velocities(fiber())
    assert isinstance(exc.value, RuntimeError) and isinstance(exc.value, FiberrsError)
    assert _core.SolverConvergenceError is SolverConvergenceError
