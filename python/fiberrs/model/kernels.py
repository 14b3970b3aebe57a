"""The RPY mobility kernels of the core (SPEC §1.1, §11.2, §12.2) as public functions that take
the public objects: ``wall`` is a :class:`~fiberrs.Wall` (or, as before, the core's dict
``{"point": (3,), "normal": (3,)}``), handed to :mod:`fiberrs._core` in its dict form;
``cell`` is a :class:`~fiberrs.Cell` (or its ``(3, 3)`` lattice vectors), for the periodic
mobility.

Units: any consistent set; with lengths in ``L``, viscosity ``eta`` and forces in ``F^G``, the
mobilities are in ``1 / (eta L)`` and the velocities in ``F^G / (eta L)``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .cell import DEFAULT_TOLERANCE, Cell
from .wall import Wall

FloatArray = NDArray[np.float64]

#: A wall as the kernels take it: a :class:`Wall`, the core's dict form, or ``None``.
WallLike = Wall | Mapping[str, ArrayLike] | None
#: A periodic cell as the kernels take it: a :class:`Cell`, its ``(3, 3)`` vectors, or ``None``.
CellLike = Cell | ArrayLike | None

__all__ = [
    "WallLike",
    "rpy_coefficients",
    "rpy_matrix",
    "rpy_matvec",
    "rpy_matvec_rect",
]


def _core_wall(wall: WallLike) -> Mapping[str, ArrayLike] | None:
    """The core's dict form of ``wall`` (a :class:`Wall` converted, anything else passed on for
    the core to check, which names the offending key: ``wall.normal``, ``wall.point``)."""
    if isinstance(wall, Wall):
        return wall.core()
    return wall


def _core_cell(cell: CellLike) -> ArrayLike | None:
    """The ``(3, 3)`` lattice vectors of ``cell`` (``None`` passed on)."""
    if isinstance(cell, Cell):
        return cell.vectors
    return cell


def rpy_coefficients(r: float, ai: float, aj: float, viscosity: float = 1.0) -> tuple[float, float]:
    """The scalars ``(f, g)`` of the RPY block ``M_ij = f I + g r̂ r̂`` of two distinct beads.

    Parameters
    ----------
    r : float
        Centre distance ``|r_i - r_j|`` (length), ``>= 0``.
    ai, aj : float
        Bead radii (length), ``> 0``.
    viscosity : float, default 1.0
        Fluid viscosity ``eta``, ``> 0``.

    Returns
    -------
    tuple of float
        ``(f, g)`` in ``1 / (eta length)``, from the regime the distance falls in (SPEC §1.1:
        apart, ``r > ai + aj``; overlapping; one bead inside the other).

    Raises
    ------
    fiberrs.errors.InvalidArgumentError
        A negative or non-finite distance, radius or viscosity (named in the message).
    """
    return _core.rpy_coefficients(r, ai, aj, viscosity)


def rpy_matrix(
    positions: ArrayLike,
    radii: ArrayLike,
    viscosity: float = 1.0,
    wall: WallLike = None,
    cell: CellLike = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> FloatArray:
    """Dense RPY mobility ``M`` of ``N`` beads of unequal radii, ``(3N, 3N)``.

    Free space: symmetric positive definite. With a ``wall``, the Rotne–Prager–Blake mobility
    (SPEC §11.2): free RPY plus the Swan & Brady wall correction for unequal radii, every term
    at the effective heights ``max(h_i, a_i)`` and damped, ``M = B M(h_eff) B`` with
    ``B_ii = min(1, h_i / a_i)`` (``h_i`` the bead's height above the wall).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Bead centres (length).
    radii : array_like, shape (N,)
        Bead radii ``a_i`` (length), ``> 0``.
    viscosity : float, default 1.0
        Fluid viscosity ``eta``, ``> 0``.
    wall : Wall or mapping or None, default None
        A plane no-slip wall, the fluid on the ``+normal`` side: a :class:`~fiberrs.Wall`, or
        the core's ``{"point": (3,), "normal": (3,)}``; ``None`` for free space.
    cell : Cell or array_like of shape (3, 3) or None, default None
        A periodic cell (:class:`~fiberrs.Cell`, or its lattice vectors one per row): the
        periodic RPY mobility (SPEC §12.2), every bead with its images, velocities relative to
        the cell average; ``None`` for no periodicity. Not together with ``wall``.
    tolerance : float, default 1e-12
        With ``cell``: each Ewald sum's dropped terms at most ``tolerance / 2`` times
        ``1 / (6 pi eta a_max)`` per block entry, in ``[1e-15, 0.1]``.

    Returns
    -------
    numpy.ndarray, shape (3N, 3N)
        ``M`` in ``1 / (eta length)``: the velocity of bead ``i`` is ``sum_j M_ij F_j``.

    Raises
    ------
    fiberrs.errors.InvalidArgumentError
        Wrong shapes, non-finite entries, a radius ``<= 0``, a wall dict with a missing or
        unknown key or a zero normal (``wall.normal``), a bead centre on or below the wall
        (``positions``); an invalid cell (``cell.vectors``: not (3, 3), not finite, linearly
        dependent), ``tolerance`` out of range (``ewald_tolerance``), ``wall`` and ``cell``
        together (``cell``).

    Examples
    --------
    One bead in a cubic cell of side ``L``: ``6 pi eta a mu = 1 - 2.837297 a/L + (4 pi/3)(a/L)^3``
    (Hasimoto's constant; exact for RPY beads).

    >>> import numpy as np, fiberrs
    >>> m = fiberrs.rpy_matrix([[0.0, 0.0, 0.0]], [0.1], cell=fiberrs.Cell.cubic(1.0))
    >>> round(float(m[0, 0] * 6 * np.pi * 0.1), 9)
    0.720459042
    """
    return _core.rpy_matrix(
        positions,
        radii,
        viscosity,
        wall=_core_wall(wall),
        cell=_core_cell(cell),
        tolerance=tolerance,
    )


def rpy_matvec(
    positions: ArrayLike,
    radii: ArrayLike,
    forces: ArrayLike,
    viscosity: float = 1.0,
    wall: WallLike = None,
    cell: CellLike = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> FloatArray:
    """Matrix-free ``U = M F`` of :func:`rpy_matrix` (rayon-parallel, bit-identical for any
    thread count; equal to ``rpy_matrix(...) @ F`` to round-off).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Bead centres (length).
    radii : array_like, shape (N,)
        Bead radii (length), ``> 0``.
    forces : array_like, shape (N, 3)
        Bead forces ``F_j`` (force).
    viscosity : float, default 1.0
        Fluid viscosity ``eta``, ``> 0``.
    wall : Wall or mapping or None, default None
        As in :func:`rpy_matrix`.
    cell, tolerance
        As in :func:`rpy_matrix`.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Bead velocities ``U_i = sum_j M_ij F_j`` (force / (eta length)).

    Raises
    ------
    fiberrs.errors.InvalidArgumentError
        As :func:`rpy_matrix`, and a ``forces`` shape other than ``(N, 3)``.
    """
    return _core.rpy_matvec(
        positions,
        radii,
        forces,
        viscosity,
        wall=_core_wall(wall),
        cell=_core_cell(cell),
        tolerance=tolerance,
    )


def rpy_matvec_rect(
    targets: ArrayLike,
    target_radii: ArrayLike,
    sources: ArrayLike,
    source_radii: ArrayLike,
    forces: ArrayLike,
    viscosity: float = 1.0,
    wall: WallLike = None,
    cell: CellLike = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> FloatArray:
    """Velocities of ``targets`` due to ``forces`` on distinct ``sources``: the off-diagonal
    block ``M_TS F_S`` of the mobility of targets and sources together.

    Parameters
    ----------
    targets : array_like, shape (N_T, 3)
        Target bead centres (length).
    target_radii : array_like, shape (N_T,)
        Their radii (length), ``> 0``.
    sources : array_like, shape (N_S, 3)
        Source bead centres (length), none coinciding with a target.
    source_radii : array_like, shape (N_S,)
        Their radii (length), ``> 0``.
    forces : array_like, shape (N_S, 3)
        Forces on the sources (force).
    viscosity : float, default 1.0
        Fluid viscosity ``eta``, ``> 0``.
    wall : Wall or mapping or None, default None
        As in :func:`rpy_matrix`.
    cell, tolerance
        As in :func:`rpy_matrix`.

    Returns
    -------
    numpy.ndarray, shape (N_T, 3)
        Target velocities (force / (eta length)).

    Raises
    ------
    fiberrs.errors.InvalidArgumentError
        As :func:`rpy_matrix` (a bead on or below the wall named ``targets`` or ``sources``).
    """
    return _core.rpy_matvec_rect(
        targets,
        target_radii,
        sources,
        source_radii,
        forces,
        viscosity,
        wall=_core_wall(wall),
        cell=_core_cell(cell),
        tolerance=tolerance,
    )
