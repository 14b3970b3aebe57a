"""Type stubs of the Rust extension ``fiberrs._core`` (src/python/).

Arrays are float64. Positions ``(N, 3)``, radii ``(N,)``, forces ``(N, 3)``; any consistent units
(``Case`` runs use ``L``, ``T``, ``F^G``). Every function raises ``ValueError`` naming the argument
for a wrong shape, a non-finite entry or an out-of-range value (:class:`InvalidArgumentError`,
:class:`NonFiniteError`, :class:`SingularMobilityError`), ``MemoryError``
(:class:`TooLargeError`) when a dense matrix would not fit in memory, and ``RuntimeError``
(:class:`SolverConvergenceError`) when an iterative solve does not converge.

Defaults written ``= ...`` are those of the Rust core, returned by :func:`defaults`.
"""

from collections.abc import Callable, Mapping, Sequence
from typing import Any, NoReturn, TypedDict, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "rpy_matrix",
    "rpy_matvec",
    "rpy_matvec_rect",
    "rpy_coefficients",
    "System",
    "LuFactor",
    "lu_factor",
    "mirror_symmetric",
    "flow_mirror_symmetric",
    "defaults",
    "isa",
    "flow_kinds",
    "cell_geometry",
    "PeriodicMobility",
    "FiberrsError",
    "InvalidArgumentError",
    "NonFiniteError",
    "SingularMobilityError",
    "TooLargeError",
    "SolverConvergenceError",
    "build_info",
    "__version__",
]

__version__: str

_FloatArray = NDArray[np.float64]

class FiberrsError(Exception):
    """Base class of every exception fiberrs raises on purpose (``fiberrs.FiberrsError``)."""

class InvalidArgumentError(FiberrsError, ValueError):
    """A core argument has the wrong shape, a non-finite entry or a value out of range; the
    message is ``name: rule, got value``."""

class NonFiniteError(FiberrsError, ValueError):
    """A state vector or a computed velocity/Jacobian is not finite."""

class SingularMobilityError(FiberrsError, ValueError):
    """The obstacle mobility ``M_OO`` is not positive definite (coincident or nested beads)."""

class TooLargeError(FiberrsError, MemoryError):
    """A dense matrix or the state would not fit in the available memory."""

class SolverConvergenceError(FiberrsError, RuntimeError):
    """An iterative obstacle solve (conjugate gradients) stopped before its tolerance; the
    message gives the iterations and the relative residual reached."""

class _Defaults(TypedDict):
    """The core's parameter defaults (``SystemConfig::default()`` in src/system.rs)."""

    viscosity: float
    repulsion_strength: float
    cutoff_factor: float
    fiber_obstacle: bool
    fiber_fiber_repulsion: bool
    min_index_gap: int
    planar: bool
    mobility_reuse_distance: float
    obstacle_solver: str
    constraint_rings: str | int
    dense_memory_limit: float
    solver_tolerance: float
    solver_max_iterations: int

def mirror_symmetric(positions: ArrayLike, radii: ArrayLike) -> bool:
    """Whether the beads are mirror-symmetric about ``z = 0`` (each has an image of the same
    radius within ``1e-9`` of its radius), so that the planar state is exact (SPEC §4.2)."""

def flow_mirror_symmetric(flow: Mapping[str, Any]) -> bool:
    """Whether a flow dict (the ``flow=`` of :class:`System`) is symmetric under ``z -> -z``,
    within ``1e-12`` of its scale: a uniform flow with ``U_z = 0``; a linear flow with
    ``G_xz = G_zx = G_yz = G_zy = 0`` and ``u_z = 0`` at ``z = 0``; a Poiseuille flow with
    ``direction`` and ``across`` in the xy plane. ``False`` for a ``given`` flow (known only at
    the obstacle beads). The condition of the exact planar reduction (SPEC §4.2)."""

class _BuildInfo(TypedDict):
    """Provenance recorded when the extension was compiled (build.rs)."""

    commit: str
    dirty: bool

def defaults() -> _Defaults:
    """The core's parameter defaults as plain values: ``viscosity`` (1, the unit of a ``Case``),
    ``repulsion_strength`` ``F_R`` (force at contact), ``cutoff_factor`` ``R_c/(a_i + a_j)``,
    ``fiber_obstacle`` and ``fiber_fiber_repulsion`` (which pairs repel), ``min_index_gap``
    (smallest ``|i - j|`` of repelling same-fiber pairs), ``planar`` and
    ``mobility_reuse_distance`` (length units; 0 recomputes ``M_eff`` at every Jacobian), and
    the obstacle solver's ``obstacle_solver``, ``constraint_rings``, ``dense_memory_limit``
    (GiB), ``solver_tolerance`` and ``solver_max_iterations`` (see :class:`System`)."""

def build_info() -> _BuildInfo:
    """``commit``: the git commit the extension was compiled from (``"unknown"`` outside a git
    checkout, e.g. a wheel built from an sdist); ``dirty``: tracked files differed from it."""

def isa() -> str:
    """The SIMD path of the kernels: ``"portable"``, ``"avx2"`` or ``"avx512"``, the best this
    CPU runs or the one the environment variable ``FIBERRS_ISA`` selects (read once).

    Raises :class:`InvalidArgumentError` naming ``FIBERRS_ISA``, its value and the values this
    machine allows when it is not one of these names or names a path this CPU cannot run (as
    do :class:`System` and the kernel functions: never a silent fallback)."""

def rpy_coefficients(r: float, ai: float, aj: float, viscosity: float = ...) -> tuple[float, float]:
    """``(f, g)`` of the RPY block ``f I + g r̂r̂`` of two distinct beads at distance ``r``
    (SPEC §1.1, all three regimes)."""

def rpy_matrix(
    positions: ArrayLike,
    radii: ArrayLike,
    viscosity: float = ...,
    wall: Mapping[str, ArrayLike] | None = None,
    cell: ArrayLike | None = None,
    tolerance: float = ...,
) -> _FloatArray:
    """Dense RPY mobility ``(3N, 3N)`` for unequal radii (symmetric positive definite).

    ``wall``: ``None`` (free space) or ``{"point": (3,), "normal": (3,)}``, a plane no-slip wall
    with the fluid on the ``+normal`` side (the normal need not be unit; a zero or non-finite
    one is refused naming ``wall.normal``). Then the matrix is the Rotne–Prager–Blake mobility
    (SPEC §11.2): free RPY plus the Swan & Brady wall correction for unequal radii, with every
    term at the effective heights ``max(h_i, a_i)`` and damped, ``M = B M(h_eff) B``,
    ``B_ii = min(1, h_i / a_i)`` (``h_i`` a bead's height above the wall); it stays symmetric
    positive definite, except that two equal beads on one wall normal, both below one radius,
    coincide after the lift (then semidefinite, as free RPY is for coincident equal beads). A
    bead centre on or below the wall is refused naming ``positions``.

    ``cell``: ``None`` or the ``(3, 3)`` lattice vectors (one per row) of a periodic cell; then
    the periodic RPY mobility (SPEC §12.2, an Ewald split chosen for ``tolerance``, see
    :class:`PeriodicMobility`). ``wall`` and ``cell`` together are refused naming ``cell``."""

def rpy_matvec(
    positions: ArrayLike,
    radii: ArrayLike,
    forces: ArrayLike,
    viscosity: float = ...,
    wall: Mapping[str, ArrayLike] | None = None,
    cell: ArrayLike | None = None,
    tolerance: float = ...,
) -> _FloatArray:
    """Matrix-free ``U = M F`` ``(N, 3)``, rayon-parallel, bit-identical for any thread count.

    ``wall``: as in :func:`rpy_matrix` (then ``M`` is the Rotne–Prager–Blake mobility, equal
    to ``rpy_matrix(..., wall=wall) @ F`` to round-off); a bead centre on or below the wall is
    refused naming ``positions``, a zero or non-finite normal naming ``wall.normal``.
    ``cell``, ``tolerance``: as in :func:`rpy_matrix`."""

def rpy_matvec_rect(
    targets: ArrayLike,
    target_radii: ArrayLike,
    sources: ArrayLike,
    source_radii: ArrayLike,
    forces: ArrayLike,
    viscosity: float = ...,
    wall: Mapping[str, ArrayLike] | None = None,
    cell: ArrayLike | None = None,
    tolerance: float = ...,
) -> _FloatArray:
    """Velocities ``(N_T, 3)`` of ``targets`` due to ``forces`` on distinct ``sources``.

    ``wall``: as in :func:`rpy_matrix` (the off-diagonal block of the Rotne–Prager–Blake
    mobility of targets and sources together); a bead centre on or below the wall is refused
    naming ``targets`` or ``sources``. ``cell``, ``tolerance``: as in :func:`rpy_matrix`."""

def flow_kinds() -> dict[str, tuple[str, ...]]:
    """The core's flow dicts: each ``kind`` with its keys besides ``kind``, in order (the one
    definition of them; :mod:`fiberrs.flow` builds its dicts from it)."""

def cell_geometry(vectors: ArrayLike) -> tuple[float, tuple[float, float, float]]:
    """``(volume, lengths)`` of a periodic cell whose lattice vectors are the rows of
    ``vectors`` ``(3, 3)``; refused naming ``cell.vectors`` when an entry is not finite or the
    vectors are linearly dependent (``V <= 1e-12 |L_1||L_2||L_3|``)."""

@final
class PeriodicMobility:
    """The periodic RPY mobility of one cell for unequal radii (SPEC §12.2), kept for repeated
    products: an Ewald split (real space over images within ``r_cut`` through bins, wave space
    by the explicit wave vectors or by spectral Ewald) whose method and ``xi`` minimise the
    estimated cost for ``n_beads`` beads of radii up to ``max_radius``, with both sums' tails
    at most ``tolerance / 2`` times ``1/(6 pi eta max_radius)`` per block entry.

    ``method``: ``None`` (chosen by cost), ``"direct"`` or ``"spectral"``. Refused naming the
    argument: ``cell.vectors`` (see :func:`cell_geometry`), ``max_radius`` / ``viscosity`` not
    finite and positive (``radii``, ``viscosity``), ``tolerance`` outside ``[1e-15, 0.1]``
    (``ewald_tolerance``), an unknown ``method``; in the products, a radius above
    ``max_radius`` (``radii``)."""

    def __new__(
        cls,
        cell: ArrayLike,
        n_beads: int,
        max_radius: float,
        viscosity: float = ...,
        tolerance: float = ...,
        method: str | None = None,
    ) -> PeriodicMobility: ...
    @property
    def xi(self) -> float:
        """The splitting parameter (1/length)."""
    @property
    def r_cut(self) -> float:
        """The real-space cutoff (length)."""
    @property
    def k_cut(self) -> float:
        """The wave-space cutoff (1/length)."""
    @property
    def method(self) -> str:
        """``"direct"`` or ``"spectral"``."""
    @property
    def tolerance(self) -> float:
        """The tolerance asked for."""
    @property
    def tolerance_reached(self) -> float:
        """The estimated largest block-entry error of the truncated sums, relative to
        ``1/(6 pi eta max_radius)``."""
    @property
    def wave_count(self) -> int:
        """The explicit wave vectors kept (one of each ``+-k``)."""
    @property
    def grid_shape(self) -> tuple[int, int, int] | None:
        """The spectral grid's shape; ``None`` for the direct method."""
    def matrix(self, positions: ArrayLike, radii: ArrayLike) -> _FloatArray:
        """The dense periodic mobility ``(3N, 3N)``."""
    def matvec(self, positions: ArrayLike, radii: ArrayLike, forces: ArrayLike) -> _FloatArray:
        """``U = M F`` ``(N, 3)``."""
    def matvec_rect(
        self,
        targets: ArrayLike,
        target_radii: ArrayLike,
        sources: ArrayLike,
        source_radii: ArrayLike,
        forces: ArrayLike,
    ) -> _FloatArray:
        """Velocities ``(N_T, 3)`` of ``targets`` from ``forces`` on ``sources``."""

@final
class LuFactor:
    """Partial-pivoting LU factor of a square matrix (the BDF Newton matrix)."""

    def solve(self, b: ArrayLike) -> _FloatArray: ...

def lu_factor(a: ArrayLike) -> LuFactor:
    """``P A = L U`` of a square matrix ``a`` (faer, sequential)."""

@final
class System:
    """A scene for the integrator: fibers, a fixed obstacle (``M_OO`` Cholesky-factorized once),
    the repulsion law. State ``y``: fiber bead coordinates, ``(x, y)`` per bead when ``planar``
    (exact for obstacles mirror-symmetric about ``z = 0``), else ``(x, y, z)``.

    ``flow``: a steady ambient flow (SPEC §11.1), ``None`` for a quiescent fluid, or a dict
    (velocities in length / time):

    * ``{"kind": "uniform", "velocity": [3]}``;
    * ``{"kind": "linear", "velocity": [3], "gradient": [[3], [3], [3]], "origin": [3]}``:
      ``u = velocity + G (r - origin)``, ``G[a][b] = du_a/dr_b``, traceless
      (``|tr G| <= 1e-12 max |G_ab|``);
    * ``{"kind": "poiseuille", "max_velocity", "direction": [3], "across": [3], "center",
      "half_width"}``: ``u = max_velocity (1 - s^2/h^2) direction``, ``s = r . across - center``
      (unbounded; ``direction`` and ``across`` nonzero, orthogonal, normalised here; ``h > 0``);
    * ``{"kind": "given", "obstacle_velocity": (N_O, 3)}``: a flow evaluated by the caller; the
      core uses it at the obstacle beads only (``lambda_inf``), and ``rhs``, ``jacobian``,
      ``velocities`` and ``flow_at`` then include ``M_FO lambda_inf`` and its derivative but not
      ``u`` (nor its gradient) at the fiber beads or probes: the caller adds those.

    Each bead moves with the Faxén velocity ``u~ = u + (a^2/6) lap u`` (obstacle beads with their
    own radius); ``lambda_inf = -M_OO^-1 u~(R_O)`` is solved once here, and
    ``U_F = u~(R_F) + M_FO lambda_inf + M_eff F'``. A planar system needs a flow that
    :func:`flow_mirror_symmetric` accepts (else ``InvalidArgumentError`` naming ``flow``). Bad
    entries raise ``InvalidArgumentError`` naming ``flow.<key>``. ``energy`` ignores the flow
    (the flow does work on the fiber: ``Phi`` may then increase).

    ``wall``: a plane no-slip wall ``{"point": [3], "normal": [3]}`` (SPEC §11.2; the fluid is on
    the ``+normal`` side), or ``None``. Every product (``M_OO``, ``M_eff``, ``rhs``, the
    Jacobian, the flow response, ``flow_at``) then uses the Rotne–Prager–Blake mobility with the
    near-wall regularisation; bead centres (obstacle, fiber, probes) on or below the wall are
    refused, naming ``obstacle_positions``, ``positions`` or ``points``. A planar system needs a
    normal in the xy plane.

    ``cell``: the ``(3, 3)`` lattice vectors (one per row) of a periodic cell (SPEC §12.3), or
    ``None``. Every product, dense block and factorization then uses the periodic RPY mobility
    (Ewald sums to ``ewald_tolerance`` per entry, relative to the largest self mobility; the
    split is :attr:`periodic`); contacts are with the images; positions stay unwrapped. Refused
    (``InvalidArgumentError``): with a wall or a flow that is not uniform (naming ``cell``,
    ``flow``), a cell thinner than twice the largest contact cutoff or an obstacle overlapping
    its images across ``L_1``, ``L_2`` (``cell``), a planar state in a lattice that is not
    mirror-symmetric about ``z = 0`` (``planar``), ``ewald_tolerance`` outside
    ``[1e-15, 0.1]``.

    ``planar=None``: planar exactly when the obstacles (:func:`mirror_symmetric`), the flow
    (:func:`flow_mirror_symmetric`, never a ``given`` one) and the wall (normal in the xy plane)
    are mirror-symmetric about ``z = 0``, decided from the objects parsed here; the caller
    passes it only for fibers that lie in ``z = 0``. ``planar`` (the attribute) tells the
    outcome.

    Obstacles past dense memory (SPEC §11.3), keyword-only:

    * ``obstacle_solver``: ``"auto"`` (default: ``"dense"`` when the dense factorization of
      ``M_OO`` (``72 N_O^2`` bytes, twice that up to 682 beads where ``M_OO^-1`` is also
      formed) fits in ``dense_memory_limit``, else ``"iterative"``),
      ``"dense"`` (Cholesky of the whole ``M_OO``) or ``"iterative"`` (block-Jacobi
      preconditioned conjugate gradients with the matrix-free product).
    * ``constraint_rings``: ``"auto"`` (``None``; ``"all"`` with either solver), ``"all"``
      (exact: the whole obstacle; iterative: CG at every call, warm-started) or an integer
      ``K >= 1``: the fiber-induced response from the K rings of each obstacle whose
      centroids are nearest to ``z = 0``, one dense factor (an approximation; ``lambda_inf``
      of a flow always uses the whole obstacle). In the iterative and near-field modes the
      Jacobian's ``M_eff`` uses the near field (the K rings, else the central 15).
    * ``obstacle_rings``: beads per ring (consecutive in bead order, summing to ``N_O``;
      ``None``: one ring of every bead); ``obstacle_ring_obstacle``: the obstacle index of each
      ring (``None``: all of obstacle 0). Preconditioner blocks are consecutive rings of one
      obstacle.
    * ``dense_memory_limit``: budget in GiB of the dense parts (``None``: the core's 4 GiB);
      what would exceed it (or the available memory) is refused with ``TooLargeError`` giving
      the numbers, before allocating.
    * ``solver_tolerance``: CG relative residual (default ``1e-11``: the error of ``lambda``
      is at most ``kappa(M_OO)`` times it);
      ``solver_max_iterations``: iterations per solve before ``SolverConvergenceError``.

    ``jacobian`` (SPEC §11.4): ``"dense"`` (the full ``M_eff K``), ``"blocks"`` (one diagonal
    block ``M_eff[C, C] K[C, C]`` per cluster ``C`` of fibers linked by bead pairs within the
    repulsion cutoff: ``K`` is exact, the hydrodynamic coupling between clusters is left out)
    or ``"auto"`` (default: blocks for at least 4 fibers and 512 state entries).

    Bad values raise ``InvalidArgumentError`` naming the keyword and the allowed values."""

    def __new__(
        cls,
        fiber_n_beads: Sequence[int],
        fiber_radius: ArrayLike,
        bending_modulus: ArrayLike,
        stretching_modulus: ArrayLike,
        bead_force: ArrayLike,
        obstacle_positions: ArrayLike | None = None,
        obstacle_radii: ArrayLike | None = None,
        *,
        viscosity: float = ...,
        repulsion_strength: float = ...,
        cutoff_factor: float = ...,
        fiber_obstacle: bool = ...,
        fiber_fiber_repulsion: bool | None = None,
        min_index_gap: int = ...,
        planar: bool | None = ...,
        mobility_reuse_distance: float = ...,
        flow: Mapping[str, Any] | None = None,
        wall: Mapping[str, Any] | None = None,
        cell: ArrayLike | None = None,
        ewald_tolerance: float = ...,
        fiber_fiber: bool | None = None,
        obstacle_solver: str = ...,
        constraint_rings: int | str | None = None,
        obstacle_rings: Sequence[int] | None = None,
        obstacle_ring_obstacle: Sequence[int] | None = None,
        dense_memory_limit: float | None = None,
        solver_tolerance: float = ...,
        solver_max_iterations: int = ...,
        jacobian: str = ...,
    ) -> System: ...
    def rhs(self, t: float, y: ArrayLike) -> _FloatArray:
        """``dy/dt = M_eff F'``, with a flow ``u~(R_F) + M_FO lambda_inf + M_eff F'`` (the
        signature of scipy's ``solve_ivp``)."""
    def jacobian(self, t: float, y: ArrayLike) -> _FloatArray:
        """``≈ M_eff K`` ``(n_dof, n_dof)`` with the analytic force Jacobian ``K`` (SPEC §4.4);
        with a flow plus the exact blocks ``grad u~(r_i) + d/dr_i [sum_o M(r_i, r_o)
        lambda_inf_o]`` on the diagonal (SPEC §11.1)."""
    def jacobian_sparse(
        self, t: float, y: ArrayLike
    ) -> tuple[_FloatArray, NDArray[np.int64], NDArray[np.int64]]:
        """The Jacobian's diagonal blocks as CSC parts ``(data, indices, indptr)`` (one block
        per fiber cluster with ``jacobian_coupling == "blocks"``, one over the state for
        ``"dense"``)."""
    @property
    def periodic(self) -> PeriodicMobility | None:
        """The Ewald split of the periodic cell, ``None`` outside a cell."""
    @property
    def jacobian_coupling(self) -> str:
        """``"dense"`` or ``"blocks"``: the ``jacobian`` option with ``"auto"`` resolved."""
    def jacobian_clusters(self, positions: ArrayLike) -> list[list[int]]:
        """The Jacobian's fiber clusters at positions ``(N_F, 3)`` (all fibers in one when
        dense)."""
    def fiber_contacts_frames(self, positions: ArrayLike) -> NDArray[np.bool_]:
        """Fibers in contact (a bead pair within the repulsion cutoff ``R_c = cutoff_factor
        (a_i + a_j)``): ``(n_fibers, n_fibers)`` for positions ``(N_F, 3)``, ``(n, n_fibers,
        n_fibers)`` for frames ``(n, N_F, 3)``; symmetric, ``False`` on the diagonal."""
    def integrate_bdf(
        self,
        y0: ArrayLike,
        t_start: float,
        t_end: float,
        frame_times: ArrayLike,
        *,
        rtol: float,
        atol: float,
        max_step: float,
        on_frame: Callable[[int, float, _FloatArray], object],
        on_step: Callable[[float, float, int], object] | None = None,
    ) -> dict[str, Any]:
        """Integrate from state ``y0`` at ``t_start`` to ``t_end`` with the Rust BDF
        (diffsol: variable order 1-5, NDF, CVODE-style reuse of the Jacobian and of the LU of
        ``I - c J``), the GIL released between callbacks. ``on_frame(k, t, y)`` receives the
        state at each of ``frame_times`` (interpolated; a true return value stops the run);
        ``on_step(t, h, order)`` each accepted step. Signals are checked after every step: a
        ``KeyboardInterrupt`` (or any exception of a callback) ends the run and is raised.

        Returns ``status`` (``"completed"``, ``"stopped"``, ``"failed"``), ``failure``
        (``None``, ``"evaluation"``, ``"step_size"``, ``"newton"``, ``"error_test"``,
        ``"other"``), ``message``, ``error`` (the core's exception for an evaluation failure),
        ``time`` (last accepted step), ``n_frames``, and the statistics ``n_steps``, ``n_rhs``,
        ``n_jacobian``, ``n_lu``, ``n_newton_iterations``, ``n_newton_failures``,
        ``n_error_test_failures``, ``n_krylov_iterations`` (GMRES iterations of the Newton
        solves of blocks of order 768 or more), ``seconds_rhs``, ``seconds_jacobian``,
        ``seconds_lu`` (forming and factorizing ``I - c J``), ``seconds_solve`` (Newton
        solves, their GMRES iterations included), ``seconds_total``.
        Bad arguments raise :class:`InvalidArgumentError` naming them."""
    def integrate_brownian(
        self,
        y0: ArrayLike,
        t_start: float,
        frame_times: ArrayLike,
        *,
        kT: float,
        dt: float,
        seed: int,
        word_pos: int = 0,
        noise: str = "auto",
        lanczos_tolerance: float = ...,
        theta: float = ...,
        drift: bool = True,
        on_frame: Callable[[int, float, _FloatArray, int], object],
        on_step: Callable[[float, float, int], object] | None = None,
    ) -> dict[str, Any]:
        """A stochastic run (SPEC §13): the linearly implicit Itô step
        ``(I - theta dt J) dy = dt (U + kT div M_eff) + sqrt(2 kT dt) M_eff^1/2 W`` from state
        ``y0`` at ``t_start`` through ``frame_times``, each interval in equal steps of at most
        ``dt``; the noise from the ChaCha12 stream of ``seed`` starting at ``word_pos``;
        ``noise`` ``"auto"``, ``"cholesky"`` or ``"lanczos"`` (stopped at the relative change
        ``lanczos_tolerance``); ``drift=False`` leaves out ``kT div M_eff`` (to show what it
        does). ``on_frame(k, t, y, word_pos)`` receives each frame and the stream's position
        there (a true return value stops the run); ``on_step(t, h, 1)`` each step. The GIL is
        released between callbacks; signals are checked after every step.

        Returns ``status`` (``"completed"``, ``"stopped"``, ``"failed"``), ``message``,
        ``error`` (the core's exception of a failure: a step that is not finite or moves a
        bead more than four radii names ``dt``), ``time``, ``n_frames``, ``word_pos`` (at the
        end), ``noise`` (the method used), ``n_steps``, ``n_rhs``, ``n_lanczos_iterations``,
        ``lanczos_error`` (the largest Lanczos error estimate), ``seconds_rhs``,
        ``seconds_drift``, ``seconds_noise``, ``seconds_jacobian``, ``seconds_solve``,
        ``seconds_total``. Bad arguments raise :class:`InvalidArgumentError` naming them."""
    def brownian_samples(
        self,
        y: ArrayLike,
        n: int,
        *,
        what: str = "noise",
        seed: int = 0,
        noise: str = "auto",
        lanczos_tolerance: float = ...,
    ) -> _FloatArray:
        """``n`` draws ``(n, n_dof)`` at state ``y`` of the Brownian noise ``M_eff^1/2 W``
        (``what="noise"``, covariance ``M_eff``) or of the random-finite-difference estimate
        of ``div M_eff`` (``what="divergence"``), from the ChaCha12 stream of ``seed``."""
    def velocities(self, positions: ArrayLike) -> _FloatArray:
        """Constrained fiber velocities ``(N_F, 3)`` (with the flow, as :meth:`rhs`)."""
    def flow_at(self, points: ArrayLike, positions: ArrayLike | None = None) -> _FloatArray:
        """Fluid velocity ``(M, 3)`` at point probes ``(M, 3)`` (radius 0 in the RPY blocks):
        ``u(p) + sum_o M(p, r_o; 0, a_o) lambda_inf_o`` (``u`` omitted for a ``given`` flow;
        zero without a flow). With ``positions`` (a fiber configuration ``(N_F, 3)``) also the
        fiber's disturbance ``sum_F M(p, r_F; 0, a_F) F'_F + sum_o M(p, r_o; 0, a_o)
        (F'_O + lambda_F)_o``, ``F'_O + lambda_F = -M_OO^-1 M_OF F'_F`` (SPEC §4.1). In
        parallel, without the GIL."""
    def mobility_product(self, positions: ArrayLike, forces: ArrayLike) -> _FloatArray:
        """``M_eff F`` ``(N_F, 3)`` for arbitrary fiber forces (no flow term)."""
    def effective_mobility(self, positions: ArrayLike) -> _FloatArray:
        """Dense ``M_eff = M_FF - M_FO M_OO^-1 M_OF`` over the state components."""
    def force_jacobian(self, positions: ArrayLike) -> _FloatArray:
        """``K = dF'/dR`` ``(3N_F, 3N_F)``."""
    def forces(self, positions: ArrayLike) -> dict[str, _FloatArray]:
        """``stretching``, ``bending``, ``elastic``, ``gravity``, ``repulsion``, ``total``
        ``(N_F, 3)`` and ``repulsion_tangential`` ``(N_F,)``."""
    def energy(self, positions: ArrayLike) -> float:
        """Total potential ``Phi`` (elastic + repulsion + gravity, SPEC §4.3)."""
    def contact_report(self, positions: ArrayLike) -> tuple[int, float]:
        """``(number of repelling pairs, min r/(a_i + a_j))``."""
    def closest_contact(self, positions: ArrayLike) -> dict[str, Any] | None:
        """The closest repelling pair at positions ``(N_F, 3)``, ``None`` if none: ``ratio``
        (``r/(a_i + a_j)``, ``h/a`` for the wall), ``kind`` (``"obstacle"``, ``"fiber"``,
        ``"wall"``), ``bead``, ``fiber``, and for two fiber beads ``other_bead`` and
        ``other_fiber``."""
    def obstacle_contacts(self, positions: ArrayLike) -> NDArray[np.bool_]:
        """Which fiber beads touch an obstacle: bead ``i`` is in contact when it is closer than
        the repulsion cutoff ``R_c = cutoff_factor (a_i + a_O)`` to some obstacle bead (SPEC
        §3.1), the fiber-obstacle pairs of the repulsion (whether or not ``fiber_obstacle``
        repulsion is on). ``(N_F,)`` for positions ``(N_F, 3)``; ``(n, N_F)`` for frames
        ``(n, N_F, 3)``, computed in parallel without the GIL."""
    def state_from_positions(self, positions: ArrayLike) -> _FloatArray: ...
    def positions_from_state(self, y: ArrayLike) -> _FloatArray: ...
    def __call__(self, *args: NoReturn, **kwargs: NoReturn) -> System:
        """The system itself, with a ``DeprecationWarning``: keeps the old method spelling
        ``Result.system()`` working now that ``Result.system`` is a property."""
    @property
    def n_dof(self) -> int: ...
    @property
    def n_fiber_beads(self) -> int: ...
    @property
    def n_obstacle_beads(self) -> int: ...
    @property
    def planar(self) -> bool: ...
    @property
    def fiber_offsets(self) -> list[int]: ...
    @property
    def fiber_radii(self) -> _FloatArray: ...
    @property
    def obstacle_positions(self) -> _FloatArray: ...
    @property
    def obstacle_radii(self) -> _FloatArray: ...
    @property
    def lambda_inf(self) -> _FloatArray:
        """``lambda_inf = -M_OO^-1 u~(R_O)`` ``(N_O, 3)``: the forces the obstacle beads exert on
        the fluid to hold still in the flow (zeros without a flow; ``(0, 3)`` without an
        obstacle)."""
    @property
    def breach_ratio(self) -> float:
        """``r/(a_i + a_j)`` at the maximum of the contact law, ``R_c/(3 sigma)``."""
    @property
    def counters(self) -> tuple[int, int]:
        """``(rhs calls, jacobian calls)`` so far."""
    @property
    def obstacle_mode(self) -> dict[str, Any]:
        """The obstacle solver as resolved: ``solver`` (``"dense"`` or ``"iterative"``),
        ``constraint_rings`` (``"all"`` or the number K of central rings of the fiber-induced
        response), ``n_near`` (obstacle beads of that response), ``n_jacobian`` (obstacle beads
        of the Jacobian's ``M_eff``), ``preconditioner_blocks`` (0 when dense), and the
        conjugate-gradient counters ``cg_solves``, ``cg_iterations`` (all solves),
        ``last_cg_iterations``, ``last_cg_residual`` (relative)."""
