"""Analysis of runs in a periodic cell (SPEC §12.1): lattice cells and rows passed, displacement
per row and per cell, the DLD mode of each fiber, mean velocities, and wrapping for drawing.

Positions in a cell stay **unwrapped**: a fiber's beads move continuously through the infinite
lattice, and every analysis here reads those continuous trajectories. Where a point lies in the
lattice is given by its fractional coordinates in the cell's basis,

``s = L^-T r``, i.e. ``r = s_1 L_1 + s_2 L_2 + s_3 L_3``

(``L`` the matrix whose rows are the lattice vectors, :attr:`fiberrs.Cell.vectors`), so the
integer part ``floor(s_i)`` counts the cells along ``L_i`` and a change of ``s_i`` by one is one
cell passed along ``L_i``. :func:`wrap_positions` and :func:`wrap_fibers` fold points back into
one cell, for drawing only.

**Rows.** A row of posts is a lattice plane spanned by ``L_1`` and ``L_3``; rows are stacked
along ``L_2`` (as in :meth:`fiberrs.Cell.dld`). A fiber driven along the unit vector ``d`` (the
drive: gravity or the mean flow; ``-y`` in SPEC §12.1) passes ``n = sign(d . b_2) (s_2(end) -
s_2(start))`` rows, counted positive along the drive, where ``b_2`` is the reciprocal vector of
``L_2`` (``b_i . L_j = delta_ij``). Going one row along the drive, the lattice moves by
``R = sign(d . b_2) L_2``; a point moving straight along ``d`` over that row moves by
``p = d / |d . b_2|``, so the posts of the next row are shifted, relative to straight motion, by

``delta = R - p``  (in the plane of the rows, ``delta . b_2 = 0``).

For the DLD cell ``L_1 = (lambda, 0, 0)``, ``L_2 = (epsilon lambda, lambda, 0)`` driven along
``-y``: ``R = -L_2``, ``p = (0, -lambda, 0)`` and ``delta = (-epsilon lambda, 0, 0)``: a fiber in
bump mode follows the posts and moves by ``-epsilon lambda`` along ``x`` per row passed, one in
zigzag mode moves by ``0`` on average. :func:`row_geometry` gives these vectors for any cell and
drive; :func:`dld_mode` compares a fiber's lateral displacement per row with ``|delta|``.

Every function takes the :class:`~fiberrs.Cell` explicitly; for a result, :func:`result_cell`
reads ``res.cell`` (``None`` in free space) and :func:`fiber_centers` its fibers' centres of
mass. Lengths in the units of the run (``L`` for a :class:`~fiberrs.Case`), times in ``T``.
Bad input raises :class:`~fiberrs.errors.ConfigError` naming the parameter and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.cell import Cell, as_cell
from ..model.errors import ConfigError, record

__all__ = [
    "DLD_DRIVE",
    "DLD_MODES",
    "DLDMode",
    "RowGeometry",
    "cells_passed",
    "displacement_per_cell",
    "displacement_per_row",
    "dld_mode",
    "dld_modes",
    "fiber_centers",
    "fractional_coordinates",
    "lattice_indices",
    "mean_velocity",
    "result_cell",
    "row_geometry",
    "rows_passed",
    "suspension_velocity",
    "wrap_fibers",
    "wrap_positions",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The drive of a DLD array (SPEC §12.1): gravity or the mean flow along ``-y``.
DLD_DRIVE = (0.0, -1.0, 0.0)

#: The modes :func:`dld_mode` tells apart.
DLD_MODES = ("bump", "zigzag", "mixed")


# ----------------------------------------------------------------------------------------------
# Checks of the input
# ----------------------------------------------------------------------------------------------


def _as_cell(cell: Any) -> Cell:
    """``cell`` as a :class:`~fiberrs.Cell`, required (:func:`~fiberrs.model.cell.as_cell`)."""
    return cast(Cell, as_cell(cell, required=True))


def _points(name: str, points: ArrayLike, min_ndim: int = 1) -> FloatArray:
    """``points`` as a finite float array of shape ``(..., 3)``."""
    try:
        a = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(record(name, "must be an array of points, shape (..., 3)")) from None
    if a.ndim < min_ndim or a.shape[-1] != 3:
        dims = {1: "(..., 3)", 2: "(N, 3) or (T, N, 3)"}.get(min_ndim, "(T, N, 3)")
        raise ConfigError(record(name, f"must be an array of shape {dims}", a))
    if not np.all(np.isfinite(a)):
        raise ConfigError(record(name, "must be finite (no NaN or inf)", a))
    return a


def _paths(name: str, paths: ArrayLike) -> FloatArray:
    """Centre-of-mass paths ``(T, 3)`` or ``(T, F, 3)`` with ``T >= 2`` frames, finite."""
    try:
        a = np.asarray(paths, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(record(name, "must be an array of shape (T, 3) or (T, F, 3)")) from None
    if a.ndim not in (2, 3) or a.shape[-1] != 3:
        raise ConfigError(record(name, "must be an array of shape (T, 3) or (T, F, 3)", a))
    if a.shape[0] < 2:
        raise ConfigError(record(name, f"must hold at least 2 frames, got {a.shape[0]}"))
    if a.ndim == 3 and a.shape[1] < 1:
        raise ConfigError(record(name, "must hold at least one fiber (F >= 1)", a))
    if not np.all(np.isfinite(a)):
        raise ConfigError(record(name, "must be finite (no NaN or inf)", a))
    return a


def _origin(origin: ArrayLike | None) -> FloatArray:
    if origin is None:
        return np.zeros(3)
    o = _points("origin", origin)
    if o.shape != (3,):
        raise ConfigError(record("origin", "must be one point (x, y, z)", o))
    return o


def _positive(name: str, value: float, *, zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = math.isfinite(v) and (v >= 0.0 if zero else v > 0.0)
    if not ok:
        raise ConfigError(record(name, "must be finite and " + (">= 0" if zero else "> 0"), value))
    return v


def _axis(axis: Any) -> int:
    if isinstance(axis, bool) or not isinstance(axis, (int, np.integer)) or not 0 <= axis <= 2:
        raise ConfigError(
            record("axis", "must be 0, 1 or 2 (the lattice vector L_1, L_2, L_3)", axis)
        )
    return int(axis)


def _offsets(fiber_offsets: Sequence[int] | ArrayLike | None, n_beads: int) -> list[int]:
    if fiber_offsets is None:
        return [0, n_beads]
    try:
        offsets = [int(x) for x in np.asarray(fiber_offsets).reshape(-1)]
    except (TypeError, ValueError):
        offsets = []
    if (
        len(offsets) < 2
        or offsets[0] != 0
        or offsets[-1] != n_beads
        or any(b <= a for a, b in zip(offsets[:-1], offsets[1:], strict=True))
    ):
        raise ConfigError(
            record(
                "fiber_offsets",
                f"must increase strictly from 0 to the number of beads N = {n_beads}",
                fiber_offsets,
            )
        )
    return offsets


# ----------------------------------------------------------------------------------------------
# Lattice coordinates and wrapping
# ----------------------------------------------------------------------------------------------


def fractional_coordinates(points: ArrayLike, cell: Cell) -> FloatArray:
    """Fractional coordinates ``s = L^-T r`` of points in the cell's basis.

    ``r = s_1 L_1 + s_2 L_2 + s_3 L_3`` with the lattice vectors ``L_i`` (rows of
    ``cell.vectors``); ``floor(s_i)`` is the index of the cell along ``L_i``.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Positions (length), finite.
    cell : Cell
        The periodic cell (or its ``(3, 3)`` lattice vectors, one per row).

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        ``s`` (dimensionless: cells along ``L_1, L_2, L_3``).

    Raises
    ------
    fiberrs.errors.ConfigError
        ``points`` not of shape ``(..., 3)`` or not finite; ``cell`` not a cell.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.dld(spacing=2.0, row_shift=0.25, depth=1.0)
    >>> periodic.fractional_coordinates([0.5, 4.0, 0.5], cell).tolist()
    [-0.25, 2.0, 0.5]
    """
    c = _as_cell(cell)
    r = _points("points", points)
    # r = s V (row vectors) -> s = r V^-1
    return np.asarray(np.linalg.solve(c.vectors.T, r.reshape(-1, 3).T).T.reshape(r.shape))


def lattice_indices(points: ArrayLike, cell: Cell, *, origin: ArrayLike | None = None) -> IntArray:
    """The lattice cell each point lies in: ``n = floor(L^-T (r - origin))``, integers.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Positions (length), finite.
    cell : Cell
        The periodic cell.
    origin : array_like, shape (3,), optional
        The corner of the cell ``n = (0, 0, 0)`` (length); default the origin.

    Returns
    -------
    numpy.ndarray of int64, shape (..., 3)
        ``n_1, n_2, n_3``: the point is ``origin + (n + f) . L`` with ``f`` in ``[0, 1)^3``.

    Raises
    ------
    fiberrs.errors.ConfigError
        ``points`` or ``origin`` of the wrong shape or not finite.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.box(1.0, 2.0, 3.0)
    >>> periodic.lattice_indices([[2.5, -0.5, 3.0]], cell).tolist()
    [[2, -1, 1]]
    """
    o = _origin(origin)
    s = fractional_coordinates(_points("points", points) - o, cell)
    return np.floor(s).astype(np.int64)


def wrap_positions(points: ArrayLike, cell: Cell, *, origin: ArrayLike | None = None) -> FloatArray:
    """Points folded into one cell, each on its own (for drawing; analyses use unwrapped ones).

    ``r - n . L`` with ``n`` = :func:`lattice_indices`: the image of each point in the cell with
    corner ``origin`` spanned by ``L_1, L_2, L_3`` (fractional coordinates in ``[0, 1)``, up to
    rounding). Beads of one fiber that straddle a face land on opposite sides: use
    :func:`wrap_fibers` to keep each fiber whole.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Unwrapped positions (length), finite.
    cell : Cell
        The periodic cell.
    origin : array_like, shape (3,), optional
        The corner of the cell to fold into (length); default the origin.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        The wrapped positions (length).

    Raises
    ------
    fiberrs.errors.ConfigError
        ``points`` or ``origin`` of the wrong shape or not finite.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.dld(spacing=1.0, row_shift=0.5, depth=1.0)
    >>> periodic.wrap_positions([0.25, -0.5, 0.0], cell).tolist()  # + L_2 = (0.5, 1, 0)
    [0.75, 0.5, 0.0]
    """
    c = _as_cell(cell)
    r = _points("points", points)
    n = lattice_indices(r, c, origin=origin)
    return np.asarray(r - n.astype(float) @ c.vectors)


def wrap_fibers(
    positions: ArrayLike,
    cell: Cell,
    fiber_offsets: Sequence[int] | ArrayLike | None = None,
    *,
    origin: ArrayLike | None = None,
) -> FloatArray:
    """Each fiber moved whole by the lattice vector that brings its centre of mass into the cell.

    Frame by frame and fiber by fiber, the beads are shifted by ``-n . L`` with ``n`` the
    :func:`lattice_indices` of the fiber's centre of mass, so every fiber stays in one piece
    and its centre of mass lies in the cell with corner ``origin`` (its beads may stick out).
    For drawing; analyses use the unwrapped positions.

    Parameters
    ----------
    positions : array_like, shape (T, N, 3) or (N, 3)
        Unwrapped bead positions of all fibers (length), all frames or one.
    cell : Cell
        The periodic cell.
    fiber_offsets : sequence of int, optional
        Where each fiber's beads start along the bead axis (``[0, N_1, N_1 + N_2, ..., N]``);
        default one fiber.
    origin : array_like, shape (3,), optional
        The corner of the cell (length); default the origin.

    Returns
    -------
    numpy.ndarray
        The moved positions, the shape of ``positions``.

    Raises
    ------
    fiberrs.errors.ConfigError
        ``positions`` not of shape ``(T, N, 3)`` or ``(N, 3)``, not finite; bad
        ``fiber_offsets`` or ``origin``.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.cubic(1.0)
    >>> periodic.wrap_fibers([[0.9, 2.5, 0.0], [1.3, 2.5, 0.0]], cell).tolist()
    [[-0.09999999999999998, 0.5, 0.0], [0.30000000000000004, 0.5, 0.0]]
    """
    c = _as_cell(cell)
    r = _points("positions", positions, min_ndim=2)
    if r.ndim not in (2, 3):
        raise ConfigError(record("positions", "must be an array of shape (T, N, 3) or (N, 3)", r))
    frames = r if r.ndim == 3 else r[None]
    offsets = _offsets(fiber_offsets, frames.shape[1])
    out = frames.copy()
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        n = lattice_indices(frames[:, a:b].mean(axis=1), c, origin=origin)  # (T, 3)
        out[:, a:b] -= (n.astype(float) @ c.vectors)[:, None, :]
    return out if r.ndim == 3 else out[0]


def fiber_centers(
    positions: ArrayLike, fiber_offsets: Sequence[int] | ArrayLike | None = None
) -> FloatArray:
    """Centre of mass of each fiber in each frame (the mean of its beads), ``(T, F, 3)``.

    Accepts a result instead of the arrays: ``fiber_centers(res)`` reads ``res.positions`` and
    ``res.fiber_offsets``.

    Parameters
    ----------
    positions : array_like, shape (T, N, 3), or a result
        Bead positions of all fibers, concatenated (length).
    fiber_offsets : sequence of int, optional
        Where each fiber's beads start (``[0, N_1, ..., N]``); default one fiber (or the
        result's).

    Returns
    -------
    numpy.ndarray, shape (T, F, 3)
        The centres of mass (length).

    Raises
    ------
    fiberrs.errors.ConfigError
        ``positions`` not of shape ``(T, N, 3)`` or not finite; bad ``fiber_offsets``.

    Examples
    --------
    >>> from fiberrs.analysis import periodic
    >>> r = [[[0, 0, 0], [2, 0, 0], [0, 1, 0], [0, 3, 0]]]
    >>> periodic.fiber_centers(r, [0, 2, 4]).tolist()
    [[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]]
    """
    if hasattr(positions, "positions"):
        res: Any = positions
        positions = res.positions
        if fiber_offsets is None:
            fiber_offsets = getattr(res, "fiber_offsets", None)
    r = _points("positions", positions, min_ndim=3)
    if r.ndim != 3:
        raise ConfigError(record("positions", "must be an array of shape (T, N, 3)", r))
    offsets = _offsets(fiber_offsets, r.shape[1])
    return np.stack(
        [r[:, a:b].mean(axis=1) for a, b in zip(offsets[:-1], offsets[1:], strict=True)], axis=1
    )


def result_cell(res: Any, cell: Cell | ArrayLike | None = None) -> Cell:
    """The cell of a run: ``cell`` when given, else ``res.cell``.

    Parameters
    ----------
    res : Result
        A run (any object; its ``cell`` attribute is read when ``cell`` is ``None``).
    cell : Cell or array_like (3, 3), optional
        A cell that overrides the result's.

    Returns
    -------
    Cell

    Raises
    ------
    fiberrs.errors.ConfigError
        Naming ``cell``: none given and the result has none (a run in free space).

    Examples
    --------
    >>> import types, fiberrs
    >>> from fiberrs.analysis import periodic
    >>> res = types.SimpleNamespace(cell=fiberrs.Cell.cubic(3.0))
    >>> periodic.result_cell(res).volume
    27.0
    >>> periodic.result_cell(types.SimpleNamespace(cell=None))
    Traceback (most recent call last):
        ...
    fiberrs.model.errors.ConfigError: cell: must be a fiberrs.Cell (a run in free space ...
    """
    return _as_cell(getattr(res, "cell", None) if cell is None else cell)


# ----------------------------------------------------------------------------------------------
# Rows and cells passed
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RowGeometry:
    """The rows of a lattice as seen along a drive (module docstring, "Rows"); lengths in the
    cell's unit.

    Attributes
    ----------
    drive : numpy.ndarray, shape (3,)
        ``d``, the unit drive direction.
    reciprocal : numpy.ndarray, shape (3,)
        ``b_2``, the reciprocal vector of ``L_2`` (``b_2 . L_j = delta_2j``; 1/length).
    sign : int
        ``sign(d . b_2)``: ``+1`` when the drive goes along ``+L_2``, ``-1`` along ``-L_2``.
    row_vector : numpy.ndarray, shape (3,)
        ``R = sign L_2``: the lattice translation from one row to the next along the drive.
    advance : numpy.ndarray, shape (3,)
        ``p = d / |d . b_2|``: straight motion along the drive over one row.
    shift : numpy.ndarray, shape (3,)
        ``delta = R - p``: the posts' shift per row relative to straight motion (in the plane
        of the rows).
    shift_length : float
        ``|delta|`` (``epsilon lambda`` for :meth:`fiberrs.Cell.dld` driven along ``-y``).
    lateral : numpy.ndarray, shape (3,)
        ``delta / |delta|``, the direction the posts shift (zeros when ``|delta| = 0``).
    """

    drive: FloatArray
    reciprocal: FloatArray
    sign: int
    row_vector: FloatArray
    advance: FloatArray
    shift: FloatArray
    shift_length: float
    lateral: FloatArray


def _drive(drive: ArrayLike) -> FloatArray:
    try:
        d = np.asarray(drive, dtype=float)
    except (TypeError, ValueError):
        d = np.zeros(0)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.any(d):
        raise ConfigError(record("drive", "must be a finite, non-zero vector (x, y, z)", drive))
    return np.asarray(d / np.linalg.norm(d))


def row_geometry(cell: Cell, drive: ArrayLike = DLD_DRIVE) -> RowGeometry:
    """The rows of the lattice along the drive: their translation, spacing and the posts' shift.

    Rows are the lattice planes spanned by ``L_1`` and ``L_3``, stacked along ``L_2``; with
    ``b_2`` the reciprocal vector of ``L_2`` and ``d`` the unit drive: ``R = sign(d . b_2) L_2``,
    ``p = d / |d . b_2|`` and the shift ``delta = R - p`` (module docstring, "Rows").

    Parameters
    ----------
    cell : Cell
        The periodic cell.
    drive : array_like, shape (3,), optional
        The direction the fibers are driven (gravity or the mean flow); any length but zero.
        It must cross the rows: ``|d . b_2| >= 1e-9 |b_2|``. Default :data:`DLD_DRIVE`,
        ``(0, -1, 0)``.

    Returns
    -------
    RowGeometry

    Raises
    ------
    fiberrs.errors.ConfigError
        ``drive`` zero, not finite, not three numbers, or parallel to the rows.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> rows = periodic.row_geometry(fiberrs.Cell.dld(spacing=2.0, row_shift=0.1, depth=1.0))
    >>> rows.sign, rows.row_vector.tolist(), rows.shift.tolist(), round(rows.shift_length, 12)
    (-1, [-0.2, -2.0, 0.0], [-0.2, 0.0, 0.0], 0.2)
    """
    c = _as_cell(cell)
    d = _drive(drive)
    b2 = np.linalg.inv(c.vectors)[:, 1]  # column 2 of V^-1: b_2 . L_j = delta_2j
    db = float(d @ b2)
    if abs(db) < 1e-9 * float(np.linalg.norm(b2)):
        raise ConfigError(
            record(
                "drive",
                "must cross the rows (have a component along the reciprocal vector of L_2; rows "
                "are the planes of L_1 and L_3)",
                drive,
            )
        )
    sign = 1 if db > 0.0 else -1
    big_r = sign * c.vectors[1]
    p = d / abs(db)
    delta = big_r - p
    delta -= (delta @ b2) / float(b2 @ b2) * b2  # exactly in the plane of the rows
    length = float(np.linalg.norm(delta))
    tiny = 1e-12 * float(np.linalg.norm(c.vectors[1]))
    lateral = delta / length + 0.0 if length > tiny else np.zeros(3)
    return RowGeometry(  # + 0.0: no negative zeros
        drive=d + 0.0,
        reciprocal=b2 + 0.0,
        sign=sign,
        row_vector=big_r + 0.0,
        advance=p + 0.0,
        shift=delta + 0.0 if length > tiny else np.zeros(3),
        shift_length=length if length > tiny else 0.0,
        lateral=lateral,
    )


def cells_passed(paths: ArrayLike, cell: Cell, *, origin: ArrayLike | None = None) -> IntArray:
    """The lattice cells passed between the first and last frame, along each lattice vector.

    ``n(end) - n(start)`` with ``n`` = :func:`lattice_indices` of the centre of mass: the signed
    number of cell faces crossed (net) along ``L_1, L_2, L_3``.

    Parameters
    ----------
    paths : array_like, shape (T, 3) or (T, F, 3)
        Unwrapped centre-of-mass paths (one fiber, or ``F`` fibers: :func:`fiber_centers`),
        ``T >= 2`` frames (length).
    cell : Cell
        The periodic cell.
    origin : array_like, shape (3,), optional
        The corner of the cell ``n = 0`` (length); default the origin.

    Returns
    -------
    numpy.ndarray of int64, shape (3,) or (F, 3)
        Cells passed along ``L_1, L_2, L_3`` (signed).

    Raises
    ------
    fiberrs.errors.ConfigError
        ``paths`` of the wrong shape, fewer than 2 frames, or not finite.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> path = [[0.5, 0.5, 0.5], [2.5, -3.5, 0.5]]
    >>> periodic.cells_passed(path, fiberrs.Cell.cubic(1.0)).tolist()
    [2, -4, 0]
    """
    x = _paths("paths", paths)
    n = lattice_indices(x, cell, origin=origin)
    return np.asarray(n[-1] - n[0], dtype=np.int64)


def rows_passed(paths: ArrayLike, cell: Cell, *, drive: ArrayLike = DLD_DRIVE) -> FloatArray:
    """The rows passed along the drive between the first and last frame (continuous count).

    ``n = sign(d . b_2) (s_2(end) - s_2(start))`` with ``s`` the :func:`fractional_coordinates`
    of the centre of mass: positive for motion along the drive, not rounded (a fiber that moved
    by ``m`` row spacings gives ``m`` whatever its start in the row; ``cells_passed(...)[..., 1]``
    counts the faces crossed).

    Parameters
    ----------
    paths : array_like, shape (T, 3) or (T, F, 3)
        Unwrapped centre-of-mass paths, ``T >= 2`` frames (length).
    cell : Cell
        The periodic cell.
    drive : array_like, shape (3,), optional
        The drive direction (:func:`row_geometry`); default :data:`DLD_DRIVE`, ``(0, -1, 0)``.

    Returns
    -------
    numpy.ndarray, shape () or (F,)
        Rows passed (dimensionless).

    Raises
    ------
    fiberrs.errors.ConfigError
        Bad ``paths`` or ``drive``.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.dld(spacing=2.0, row_shift=0.1, depth=1.0)
    >>> float(periodic.rows_passed([[0.0, 1.0, 0.0], [-0.5, -6.0, 0.0]], cell))
    3.5
    """
    rows = row_geometry(cell, drive)
    x = _paths("paths", paths)
    ds = (x[-1] - x[0]) @ rows.reciprocal
    return np.asarray(rows.sign * ds)


def _enough(name: str, count: FloatArray, minimum: float, what: str) -> None:
    """Refuse any fiber whose ``|count|`` is below ``minimum``, naming ``name``."""
    c = np.atleast_1d(np.abs(count))
    low = np.flatnonzero(c < minimum)
    if low.size:
        k = int(low[0])
        who = f"fiber {k}" if np.ndim(count) else "the fiber"
        raise ConfigError(
            record(
                name,
                f"{who} passed {float(c[k]):.4g} {what}, fewer than {name} = {minimum:g}: run "
                f"longer or lower {name} (> 0)",
            )
        )


def displacement_per_row(
    paths: ArrayLike, cell: Cell, *, drive: ArrayLike = DLD_DRIVE, min_rows: float = 1.0
) -> FloatArray:
    """Mean displacement of the centre of mass per row passed along the drive.

    ``(x(end) - x(start)) / n`` with ``n`` = :func:`rows_passed`. Its component across the
    drive, ``displacement_per_row - advance`` (:attr:`RowGeometry.advance`), is the lateral
    displacement per row that :func:`dld_mode` compares with the posts' shift.

    Parameters
    ----------
    paths : array_like, shape (T, 3) or (T, F, 3)
        Unwrapped centre-of-mass paths, ``T >= 2`` frames (length).
    cell : Cell
        The periodic cell.
    drive : array_like, shape (3,), optional
        The drive direction; default :data:`DLD_DRIVE`, ``(0, -1, 0)``.
    min_rows : float, default 1.0
        The fewest rows (``> 0``) a fiber must have passed along the drive.

    Returns
    -------
    numpy.ndarray, shape (3,) or (F, 3)
        Displacement per row (length).

    Raises
    ------
    fiberrs.errors.ConfigError
        Bad ``paths``, ``drive`` or ``min_rows``; naming ``min_rows``, a fiber that passed
        fewer rows (or moved against the drive by as many).

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.dld(spacing=1.0, row_shift=0.2, depth=1.0)
    >>> path = [[0.0, 0.0, 0.0], [-1.0, -5.0, 0.0]]     # 5 rows, -0.2 along x per row
    >>> periodic.displacement_per_row(path, cell).round(12).tolist()
    [-0.2, -1.0, 0.0]
    """
    m = _positive("min_rows", min_rows)
    x = _paths("paths", paths)
    n = rows_passed(x, cell, drive=drive)
    _enough("min_rows", n, m, "rows along the drive")
    return np.asarray((x[-1] - x[0]) / np.asarray(n)[..., None])


def displacement_per_cell(
    paths: ArrayLike, cell: Cell, *, axis: int = 1, min_cells: float = 1.0
) -> FloatArray:
    """Mean displacement of the centre of mass per cell passed along one lattice vector.

    ``(x(end) - x(start)) / |s_a(end) - s_a(start)|`` with ``s`` the
    :func:`fractional_coordinates` and ``a = axis`` (continuous count; for ``axis=1`` and a
    drive along ``-L_2`` it is :func:`displacement_per_row`).

    Parameters
    ----------
    paths : array_like, shape (T, 3) or (T, F, 3)
        Unwrapped centre-of-mass paths, ``T >= 2`` frames (length).
    cell : Cell
        The periodic cell.
    axis : {0, 1, 2}, default 1
        The lattice vector ``L_1``, ``L_2`` or ``L_3`` along which cells are counted.
    min_cells : float, default 1.0
        The fewest cells (``> 0``) a fiber must have passed along ``L_axis``.

    Returns
    -------
    numpy.ndarray, shape (3,) or (F, 3)
        Displacement per cell passed (length).

    Raises
    ------
    fiberrs.errors.ConfigError
        Bad ``paths``, ``axis`` or ``min_cells``; naming ``min_cells``, a fiber that passed
        fewer cells.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> path = [[0.0, 0.0, 0.0], [1.0, 8.0, 0.0]]
    >>> periodic.displacement_per_cell(path, fiberrs.Cell.box(1.0, 2.0, 1.0)).tolist()
    [0.25, 2.0, 0.0]
    """
    a = _axis(axis)
    m = _positive("min_cells", min_cells)
    x = _paths("paths", paths)
    ds = fractional_coordinates(x[-1] - x[0], cell)[..., a]
    _enough("min_cells", ds, m, f"cells along L_{a + 1}")
    return np.asarray((x[-1] - x[0]) / np.abs(ds)[..., None])


# ----------------------------------------------------------------------------------------------
# DLD mode
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DLDMode:
    """The DLD mode of one fiber (:func:`dld_mode`); lengths in the cell's unit.

    Attributes
    ----------
    mode : str
        ``"bump"``, ``"zigzag"`` or ``"mixed"``.
    rows : float
        Rows passed along the drive (:func:`rows_passed`).
    lateral_per_row : float
        The displacement per row across the drive, along the posts' shift direction
        (:attr:`RowGeometry.lateral`): ``(displacement_per_row - advance) . lateral``.
    shift : float
        ``|delta|``, the posts' shift per row (``epsilon lambda`` for a DLD cell).
    ratio : float
        ``lateral_per_row / shift``: 1 in bump mode, 0 in zigzag mode.
    """

    mode: str
    rows: float
    lateral_per_row: float
    shift: float
    ratio: float


def dld_mode(
    path: ArrayLike,
    cell: Cell,
    *,
    drive: ArrayLike = DLD_DRIVE,
    bump_tol: float = 0.25,
    zigzag_tol: float = 0.25,
    min_rows: float = 3.0,
) -> DLDMode:
    """The DLD mode of one fiber from its centre-of-mass path: bump, zigzag or mixed.

    With the posts' shift per row ``delta`` (:func:`row_geometry`; ``epsilon lambda`` along
    ``-x`` for :meth:`fiberrs.Cell.dld` driven along ``-y``), the fiber's lateral displacement
    per row along ``delta`` is ``l = (Delta x / n - p) . delta / |delta|`` and its ratio
    ``q = l / |delta|``:

    - ``"bump"`` when ``|q - 1| <= bump_tol``: the fiber follows the posts' shift;
    - ``"zigzag"`` when ``|q| <= zigzag_tol``: no net lateral motion;
    - ``"mixed"`` otherwise (in between, against the shift, or beyond it).

    Parameters
    ----------
    path : array_like, shape (T, 3)
        One fiber's unwrapped centre-of-mass path, ``T >= 2`` frames (length).
    cell : Cell
        The periodic cell; its rows must shift (``|delta| > 0``, i.e. a row shift ``epsilon >
        0``), else bump and zigzag are the same motion.
    drive : array_like, shape (3,), optional
        The drive direction; default :data:`DLD_DRIVE`, ``(0, -1, 0)``.
    bump_tol : float, default 0.25
        Largest ``|q - 1|`` of a bumping fiber, in ``(0, 1)``.
    zigzag_tol : float, default 0.25
        Largest ``|q|`` of a zigzagging fiber, in ``(0, 1)``; ``bump_tol + zigzag_tol < 1``.
    min_rows : float, default 3.0
        The fewest rows (``> 0``) the fiber must have passed along the drive.

    Returns
    -------
    DLDMode
        ``mode``, ``rows``, ``lateral_per_row``, ``shift`` and ``ratio``.

    Raises
    ------
    fiberrs.errors.ConfigError
        Naming ``min_rows`` when the fiber passed fewer rows; naming ``cell`` for rows without
        a shift; a tolerance out of range; bad ``path`` or ``drive``.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.dld(spacing=1.0, row_shift=0.1, depth=1.0)
    >>> bump = [[0.0, 0.0, 0.0], [-1.0, -10.0, 0.0]]  # -0.1 along x per row: the posts' shift
    >>> periodic.dld_mode(bump, cell).mode
    'bump'
    >>> periodic.dld_mode([[0.3, 0.0, 0.0], [0.3, -10.0, 0.0]], cell).mode
    'zigzag'
    >>> periodic.dld_mode([[0.0, 0.0, 0.0], [0.0, -2.0, 0.0]], cell)
    Traceback (most recent call last):
        ...
    fiberrs.model.errors.ConfigError: min_rows: the fiber passed 2 rows along the drive, fewer ...
    """
    x = _paths("path", path)
    if x.ndim != 2:
        raise ConfigError(
            record("path", "must be one fiber's path, shape (T, 3) (dld_modes takes several)", x)
        )
    return _modes(x[:, None, :], _as_cell(cell), drive, bump_tol, zigzag_tol, min_rows, True)[0]


def _tolerance(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise ConfigError(record(name, "must be in (0, 1)", value))
    return v


def dld_modes(
    paths: Any,
    cell: Cell | ArrayLike | None = None,
    *,
    drive: ArrayLike = DLD_DRIVE,
    bump_tol: float = 0.25,
    zigzag_tol: float = 0.25,
    min_rows: float = 3.0,
) -> list[DLDMode]:
    """The DLD mode of every fiber (:func:`dld_mode`), from their paths or from a result.

    Parameters
    ----------
    paths : array_like, shape (T, F, 3), or a result
        Unwrapped centre-of-mass paths of ``F`` fibers (:func:`fiber_centers`), or a result
        (``res.positions``, ``res.fiber_offsets`` and, when ``cell`` is ``None``, ``res.cell``).
    cell : Cell, optional
        The periodic cell; required with arrays, the result's by default.
    drive : array_like, shape (3,), optional
        The drive direction; default :data:`DLD_DRIVE`, ``(0, -1, 0)``.
    bump_tol, zigzag_tol : float, default 0.25
        As for :func:`dld_mode`.
    min_rows : float, default 3.0
        The fewest rows each fiber must have passed along the drive.

    Returns
    -------
    list of DLDMode
        One per fiber, in order.

    Raises
    ------
    fiberrs.errors.ConfigError
        As :func:`dld_mode`, naming the first fiber that passed fewer than ``min_rows`` rows;
        naming ``cell`` when there is none.

    Examples
    --------
    >>> import numpy as np, fiberrs
    >>> from fiberrs.analysis import periodic
    >>> cell = fiberrs.Cell.dld(spacing=1.0, row_shift=0.1, depth=1.0)
    >>> y = np.linspace(0.0, -10.0, 11)
    >>> paths = np.stack([np.column_stack([0.1 * y, y, 0 * y]),
    ...                   np.column_stack([0.05 * y, y, 0 * y])], axis=1)
    >>> [m.mode for m in periodic.dld_modes(paths, cell)]
    ['bump', 'mixed']
    """
    if hasattr(paths, "positions"):
        c = result_cell(paths, cell)
        x = _paths("paths", fiber_centers(paths))
    else:
        c = _as_cell(cell)
        x = _paths("paths", paths)
        if x.ndim != 3:
            raise ConfigError(record("paths", "must be an array of shape (T, F, 3)", x))
    return _modes(x, c, drive, bump_tol, zigzag_tol, min_rows, False)


def _modes(
    x: FloatArray,
    c: Cell,
    drive: ArrayLike,
    bump_tol: float,
    zigzag_tol: float,
    min_rows: float,
    one: bool,
) -> list[DLDMode]:
    """The modes of paths ``x`` ``(T, F, 3)``; ``one``: a single fiber's (for the message)."""
    bt = _tolerance("bump_tol", bump_tol)
    zt = _tolerance("zigzag_tol", zigzag_tol)
    if bt + zt >= 1.0:
        raise ConfigError(
            record("bump_tol", f"must be < 1 - zigzag_tol = {1.0 - zt:g} (the modes overlap)", bt)
        )
    m = _positive("min_rows", min_rows)
    rows = row_geometry(c, drive)
    if rows.shift_length == 0.0:
        raise ConfigError(
            record(
                "cell",
                "its rows must shift along the drive (row shift epsilon > 0): with no shift, "
                "bump and zigzag are the same motion",
                c,
            )
        )
    n = rows_passed(x, c, drive=drive)
    _enough("min_rows", n[0] if one else n, m, "rows along the drive")
    per_row = (x[-1] - x[0]) / n[:, None]
    lateral = (per_row - rows.advance) @ rows.lateral
    out = []
    for nk, lk in zip(n, lateral, strict=True):
        q = float(lk) / rows.shift_length
        mode = "bump" if abs(q - 1.0) <= bt else "zigzag" if abs(q) <= zt else "mixed"
        out.append(DLDMode(mode, float(nk), float(lk), rows.shift_length, q))
    return out


# ----------------------------------------------------------------------------------------------
# Mean velocities
# ----------------------------------------------------------------------------------------------


def _result_paths(paths: Any, times: ArrayLike | None) -> tuple[Any, ArrayLike]:
    """``(paths, times)``: a result's :func:`fiber_centers` and times, or the arrays given."""
    if hasattr(paths, "positions"):
        return fiber_centers(paths), paths.times if times is None else times
    if times is None:
        raise ConfigError(record("times", "must be given with arrays of paths (frame times)"))
    return paths, times


def _times(times: ArrayLike, n_frames: int) -> FloatArray:
    try:
        t = np.asarray(times, dtype=float)
    except (TypeError, ValueError):
        t = np.zeros(0)
    if t.ndim != 1 or t.size != n_frames:
        raise ConfigError(record("times", f"must be a 1-D array of {n_frames} frame times", t))
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ConfigError(record("times", "must be finite and strictly increasing", t))
    return t


def mean_velocity(
    paths: Any,
    times: ArrayLike | None = None,
    *,
    t_start: float | None = None,
    t_end: float | None = None,
) -> FloatArray:
    """Mean velocity of each centre of mass over a time window.

    ``U = (x(t_b) - x(t_a)) / (t_b - t_a)``, the exact time average of ``dx/dt`` between the
    first frame ``t_a >= t_start`` and the last frame ``t_b <= t_end`` (unwrapped positions: in
    a cell this is the drift through the lattice).

    Parameters
    ----------
    paths : array_like, shape (T, 3) or (T, F, 3), or a result
        Unwrapped centre-of-mass paths (length), or a result (its :func:`fiber_centers`,
        ``(F, 3)`` out, and its ``times`` when ``times`` is ``None``).
    times : array_like, shape (T,)
        Frame times, strictly increasing (time); required with arrays.
    t_start, t_end : float, optional
        The window (time); default the whole run. At least 2 frames must lie in it.

    Returns
    -------
    numpy.ndarray, shape (3,) or (F, 3)
        Mean velocity (length / time).

    Raises
    ------
    fiberrs.errors.ConfigError
        Bad ``paths`` or ``times``; naming ``t_start``/``t_end`` when fewer than 2 frames lie
        in the window.

    Examples
    --------
    >>> from fiberrs.analysis import periodic
    >>> path = [[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, -4.0, 0.0]]
    >>> periodic.mean_velocity(path, [0.0, 1.0, 2.0]).tolist()
    [0.5, -2.0, 0.0]
    >>> periodic.mean_velocity(path, [0.0, 1.0, 2.0], t_end=1.0).tolist()
    [0.0, -1.0, 0.0]
    """
    paths, times = _result_paths(paths, times)
    x = _paths("paths", paths)
    t = _times(times, x.shape[0])
    lo = -math.inf if t_start is None else float(t_start)
    hi = math.inf if t_end is None else float(t_end)
    if math.isnan(lo) or math.isnan(hi):
        raise ConfigError(record("t_start" if math.isnan(lo) else "t_end", "must be a number"))
    inside = np.flatnonzero((t >= lo) & (t <= hi))
    if inside.size < 2:
        raise ConfigError(
            record(
                "t_start",
                f"the window [t_start, t_end] = [{lo:g}, {hi:g}] must hold at least 2 frames of "
                f"[{t[0]:g}, {t[-1]:g}], got {inside.size}",
            )
        )
    a, b = int(inside[0]), int(inside[-1])
    return np.asarray((x[b] - x[a]) / (t[b] - t[a]))


def suspension_velocity(
    paths: Any,
    times: ArrayLike | None = None,
    *,
    t_start: float | None = None,
    t_end: float | None = None,
) -> FloatArray:
    """Mean velocity of a suspension: the average over fibers of :func:`mean_velocity`.

    Each fiber counts once (not by its number of beads); the fibers' mean velocities are
    ``(F, 3)`` from :func:`mean_velocity`.

    Parameters
    ----------
    paths : array_like, shape (T, F, 3), or a result
        Unwrapped centre-of-mass paths of ``F`` fibers (length), or a result (its
        :func:`fiber_centers` and ``times``; then ``times`` may be ``None``).
    times : array_like, shape (T,)
        Frame times, strictly increasing (time); required with arrays.
    t_start, t_end : float, optional
        The window (time); default the whole run.

    Returns
    -------
    numpy.ndarray, shape (3,)
        Mean velocity of the suspension (length / time).

    Raises
    ------
    fiberrs.errors.ConfigError
        As :func:`mean_velocity`.

    Examples
    --------
    >>> from fiberrs.analysis import periodic
    >>> paths = [[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[1.0, -2.0, 0.0], [-3.0, -4.0, 0.0]]]
    >>> periodic.suspension_velocity(paths, [0.0, 2.0]).tolist()
    [-0.5, -1.5, 0.0]
    """
    paths, times = _result_paths(paths, times)
    x = _paths("paths", paths)
    if x.ndim != 3:
        raise ConfigError(record("paths", "must be an array of shape (T, F, 3)", x))
    return np.asarray(mean_velocity(x, times, t_start=t_start, t_end=t_end).mean(axis=0))
