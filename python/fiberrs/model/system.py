"""The Rust system of a scene (:func:`build_system`, SPEC §11), its Python-flow wrapper
(:class:`CallableFlowSystem`), the reference speed of a scene's results, and the two settings
under which scipy's BDF steps it (the Rust LU, single-threaded BLAS)."""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import BDF
from scipy.sparse import block_diag, csc_matrix
from threadpoolctl import threadpool_limits

from .. import _core
from . import params as P
from .case import Scene
from .errors import ConfigError, record
from .flow import CallableFlow
from .rigid import rigid_settling_speed

FloatArray = NDArray[np.float64]

__all__ = [
    "MOBILITY_REUSE_FRACTION",
    "CallableFlowSystem",
    "build_system",
    "reference_speed",
    "single_threaded_blas",
    "use_rust_lu",
]


#: The Jacobian's dense ``M_eff`` is reused while no bead moved more than this fraction of the
#: smallest fiber bead radius (it only steers Newton's iteration; accuracy is unaffected).
MOBILITY_REUSE_FRACTION = 1.0


def build_system(
    scene: Scene,
    planar: bool | None = None,
    mobility_reuse: float = MOBILITY_REUSE_FRACTION,
    jacobian: str = P.JACOBIAN_P.default,
) -> Any:
    """The Rust ``System`` for a scene. ``planar=None`` picks the exact 2D reduction
    (SPEC §4.2) when every fiber lies in ``z = 0`` and the obstacles, the flow and the wall
    (normal with no ``z`` component) are mirror-symmetric. A wall (``scene.wall``) reaches the
    core as ``wall={"point", "normal"}`` (SPEC §11.2), a periodic cell (``scene.cell``) as its
    lattice vectors with ``ewald_tolerance`` (SPEC §12.3). ``mobility_reuse`` is the Jacobian's
    ``M_eff`` reuse distance in fiber bead radii. The obstacle solver's options (SPEC §11.3)
    are the scene's (``obstacle_solver``, ``constraint_rings``, ``dense_memory_limit``,
    ``solver_tolerance``, ``solver_max_iterations``), with the rings of its obstacles
    (:attr:`Scene.obstacle_ring_layout <fiberrs.Scene.obstacle_ring_layout>`: beads kept above
    a wall only); a dense part over ``dense_memory_limit`` raises
    :class:`~fiberrs.errors.TooLargeError` here. ``jacobian`` is the Newton Jacobian's fiber
    coupling (``"auto"``, ``"dense"``, ``"blocks"``; SPEC §11.4, ``fiberrs.params.JACOBIAN_P``).
    With a :class:`~fiberrs.flow.CallableFlow`, the returned object wraps the Rust system and
    adds the Python flow at the fiber beads (:class:`CallableFlowSystem`)."""
    fibers = scene.fibers
    opos, orad = scene.obstacle_positions, scene.obstacle_radii
    flow = scene.flow
    core_planar: bool | None = planar
    if planar is None and not all(np.all(f.positions[:, 2] == 0.0) for f in fibers):
        core_planar = False
    # planar=None reaches the core when the fibers lie in z = 0: it decides from the obstacles,
    # the flow and the wall it has just parsed (each crosses into Rust once).
    if isinstance(flow, CallableFlow):
        if planar:
            raise ConfigError(
                record("planar", "a CallableFlow cannot be checked for mirror symmetry; use 3D")
            )
        core_flow: dict[str, Any] | None = flow.core_given(opos)
    else:
        core_flow = None if flow is None else flow.core()
    rings, ring_obstacle = scene.obstacle_ring_layout
    optional: dict[str, Any] = {}  # the flow, the wall and the cell, when there are
    if core_flow is not None:
        optional["flow"] = core_flow
    if scene.wall is not None:
        optional["wall"] = scene.wall.core()
    if scene.cell is not None:
        optional["cell"] = scene.cell.vectors
        optional["ewald_tolerance"] = scene.ewald_tolerance
    system = _core.System(
        fiber_n_beads=[f.n_beads for f in fibers],
        fiber_radius=[f.radius for f in fibers],
        bending_modulus=[f.bending_modulus for f in fibers],
        # set on construction (S = 4 B / a^2 when given as None)
        stretching_modulus=cast(list[float], [f.stretching_modulus for f in fibers]),
        bead_force=[[0.0, -f.weight / f.n_beads, 0.0] for f in fibers],
        obstacle_positions=opos if len(orad) else None,
        obstacle_radii=orad if len(orad) else None,
        viscosity=scene.viscosity,
        repulsion_strength=scene.repulsion_strength,
        cutoff_factor=scene.cutoff_factor,
        fiber_fiber_repulsion=scene.fiber_fiber_repulsion,
        min_index_gap=scene.min_index_gap,
        planar=core_planar,
        mobility_reuse_distance=mobility_reuse * min(f.radius for f in fibers),
        **optional,
        obstacle_solver=scene.obstacle_solver,
        constraint_rings=scene.constraint_rings,
        obstacle_rings=rings if rings else None,
        obstacle_ring_obstacle=ring_obstacle if rings else None,
        dense_memory_limit=scene.dense_memory_limit,
        solver_tolerance=scene.solver_tolerance,
        solver_max_iterations=scene.solver_max_iterations,
        jacobian=P.JACOBIAN_P.validate(jacobian),
    )
    if isinstance(flow, CallableFlow):
        return CallableFlowSystem(system, flow)
    return system


class CallableFlowSystem:
    """A Rust ``System`` whose ambient flow is a Python :class:`~fiberrs.flow.CallableFlow`:
    the core holds the obstacle against the flow (``lambda_inf`` from the flow at the obstacle
    beads, computed once) and adds ``M_FO lambda_inf``; this wrapper adds ``u(R_F)`` to the
    right-hand side and velocities, ``blockdiag grad u(r_i)`` to the Jacobian, and ``u`` at the
    probes of :meth:`flow_at`. Every other attribute is the Rust system's."""

    def __init__(self, system: Any, flow: CallableFlow) -> None:
        self._system = system
        self.flow = flow

    def __getattr__(self, name: str) -> Any:
        return getattr(self._system, name)

    def rhs(self, t: float, y: ArrayLike) -> FloatArray:
        """``dR/dt``: the Rust system's right-hand side plus ``u(R_F)``, flattened ``(3 N_F,)``."""
        yy = np.asarray(y, dtype=float)
        u = self.flow.velocity_at(yy.reshape(-1, 3))
        return np.asarray(self._system.rhs(t, yy)) + u.reshape(-1)

    def jacobian(self, t: float, y: ArrayLike) -> FloatArray:
        """The Rust system's dense Jacobian plus ``blockdiag grad u(r_i)``, ``(3 N_F, 3 N_F)``."""
        yy = np.asarray(y, dtype=float)
        g = self.flow.gradient_at(yy.reshape(-1, 3))
        jac = np.array(self._system.jacobian(t, yy), dtype=float)
        for i in range(g.shape[0]):
            jac[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += g[i]
        return jac

    def jacobian_sparse(self, t: float, y: ArrayLike) -> tuple[FloatArray, Any, Any]:
        """The Rust system's block Jacobian (CSC parts) plus ``blockdiag grad u(r_i)``."""
        yy = np.asarray(y, dtype=float)
        n = yy.size
        jac = csc_matrix(self._system.jacobian_sparse(t, yy), shape=(n, n))
        jac = (jac + block_diag(self.flow.gradient_at(yy.reshape(-1, 3)), format="csc")).tocsc()
        jac.sort_indices()
        return jac.data, jac.indices, jac.indptr

    def velocities(self, positions: ArrayLike) -> FloatArray:
        """Bead velocities ``(N_F, 3)`` of the configuration ``positions``, the flow included."""
        pos = np.asarray(positions, dtype=float)
        return np.asarray(self._system.velocities(pos)) + self.flow.velocity_at(pos)

    def flow_at(self, points: ArrayLike, positions: ArrayLike | None = None) -> FloatArray:
        """The disturbed fluid velocity ``(M, 3)`` at ``points``, the Python flow included."""
        pts = np.asarray(points, dtype=float)
        return np.asarray(self._system.flow_at(pts, positions)) + self.flow.velocity_at(pts)


def reference_speed(scene: Scene) -> float:
    """The speed results are scaled by (``v_perp``): the first fiber's rigid broadside settling
    speed ``V_perp`` (SPEC §6.4), or for a neutrally buoyant fiber the flow's speed (``nan``
    without either)."""
    first = scene.fibers[0]
    if first.weight > 0.0:
        return rigid_settling_speed(
            first.n_beads, radius=first.radius, viscosity=scene.viscosity, weight=first.weight
        )
    if scene.flow is not None and scene.flow.speed > 0.0:
        return float(scene.flow.speed)
    return math.nan


def use_rust_lu(solver: BDF) -> None:
    """Give scipy's BDF the Rust partial-pivoting LU (faer, sequential) for its Newton
    iteration matrix ``I - c J``: the same factorization ``scipy.linalg.lu_factor`` computes,
    without its per-call Python wrapping, paid on every Newton iteration."""

    def lu(a: FloatArray) -> Any:
        solver.nlu += 1
        return _core.lu_factor(a)

    def solve_lu(factor: Any, b: FloatArray) -> FloatArray:
        return factor.solve(b)

    solver.lu = lu
    solver.solve_lu = solve_lu


def single_threaded_blas() -> Any:
    """Limit numpy/scipy BLAS to one thread inside the solver (their pools fight over cores with
    the core's rayon pool); a context manager."""
    return threadpool_limits(limits=1, user_api="blas")
