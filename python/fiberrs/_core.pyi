"""Type stubs of the Rust extension ``fiberrs._core`` (src/python.rs).

Arrays are float64. Positions ``(N, 3)``, radii ``(N,)``, forces ``(N, 3)``; any consistent units
(``Case`` runs use ``L``, ``T``, ``F^G``). Every function raises ``ValueError`` naming the argument
for a wrong shape, a non-finite entry or an out-of-range value (:class:`InvalidArgumentError`,
:class:`NonFiniteError`, :class:`SingularMobilityError`), and ``MemoryError``
(:class:`TooLargeError`) when a dense matrix would not fit in memory.

Defaults written ``= ...`` are those of the Rust core, returned by :func:`defaults`.
"""

from collections.abc import Sequence
from typing import NoReturn, TypedDict, final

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
    "defaults",
    "FiberrsError",
    "InvalidArgumentError",
    "NonFiniteError",
    "SingularMobilityError",
    "TooLargeError",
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

def mirror_symmetric(positions: ArrayLike, radii: ArrayLike) -> bool:
    """Whether the beads are mirror-symmetric about ``z = 0`` (each has an image of the same
    radius within ``1e-9`` of its radius), so that the planar state is exact (SPEC §4.2)."""

class _BuildInfo(TypedDict):
    """Provenance recorded when the extension was compiled (build.rs)."""

    commit: str
    dirty: bool

def defaults() -> _Defaults:
    """The core's parameter defaults as plain values: ``viscosity`` (1, the unit of a ``Case``),
    ``repulsion_strength`` ``F_R`` (force at contact), ``cutoff_factor`` ``R_c/(a_i + a_j)``,
    ``fiber_obstacle`` and ``fiber_fiber_repulsion`` (which pairs repel), ``min_index_gap``
    (smallest ``|i - j|`` of repelling same-fiber pairs), ``planar`` and
    ``mobility_reuse_distance`` (length units; 0 recomputes ``M_eff`` at every Jacobian)."""

def build_info() -> _BuildInfo:
    """``commit``: the git commit the extension was compiled from (``"unknown"`` outside a git
    checkout, e.g. a wheel built from an sdist); ``dirty``: tracked files differed from it."""

def rpy_coefficients(r: float, ai: float, aj: float, viscosity: float = ...) -> tuple[float, float]:
    """``(f, g)`` of the RPY block ``f I + g r̂r̂`` of two distinct beads at distance ``r``
    (SPEC §1.1, all three regimes)."""

def rpy_matrix(positions: ArrayLike, radii: ArrayLike, viscosity: float = ...) -> _FloatArray:
    """Dense RPY mobility ``(3N, 3N)`` for unequal radii (symmetric positive definite)."""

def rpy_matvec(
    positions: ArrayLike, radii: ArrayLike, forces: ArrayLike, viscosity: float = ...
) -> _FloatArray:
    """Matrix-free ``U = M F`` ``(N, 3)``, rayon-parallel, bit-identical for any thread count."""

def rpy_matvec_rect(
    targets: ArrayLike,
    target_radii: ArrayLike,
    sources: ArrayLike,
    source_radii: ArrayLike,
    forces: ArrayLike,
    viscosity: float = ...,
) -> _FloatArray:
    """Velocities ``(N_T, 3)`` of ``targets`` due to ``forces`` on distinct ``sources``."""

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
    (exact for obstacles mirror-symmetric about ``z = 0``), else ``(x, y, z)``."""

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
        fiber_fiber: bool = ...,
        min_index_gap: int = ...,
        planar: bool = ...,
        mobility_reuse_distance: float = ...,
    ) -> System: ...
    def rhs(self, t: float, y: ArrayLike) -> _FloatArray:
        """``dy/dt = M_eff F'`` (the signature of scipy's ``solve_ivp``)."""
    def jacobian(self, t: float, y: ArrayLike) -> _FloatArray:
        """``≈ M_eff K`` ``(n_dof, n_dof)`` with the analytic force Jacobian ``K`` (SPEC §4.4)."""
    def velocities(self, positions: ArrayLike) -> _FloatArray:
        """Constrained fiber velocities ``(N_F, 3)``."""
    def mobility_product(self, positions: ArrayLike, forces: ArrayLike) -> _FloatArray:
        """``M_eff F`` ``(N_F, 3)`` for arbitrary fiber forces."""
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
    def breach_ratio(self) -> float:
        """``r/(a_i + a_j)`` at the maximum of the contact law, ``R_c/(3 sigma)``."""
    @property
    def counters(self) -> tuple[int, int]:
        """``(rhs calls, jacobian calls)`` so far."""
