"""A periodic cell (SPEC §12.1): three lattice vectors ``L_1, L_2, L_3``, any triclinic shape,
and the periodic RPY mobility of the beads in it (SPEC §12.2).

A scene in a cell is one unit of an infinite lattice: every bead has an image at
``r + n_1 L_1 + n_2 L_2 + n_3 L_3`` for all integers ``n``. The mobility is the RPY tensor summed
over all images, computed by an Ewald split (real space over images within a cutoff, wave space
over the reciprocal vectors ``k = 2 pi L^-T n``, directly or by spectral Ewald), without the
``k = 0`` term: velocities are relative to the cell average. A deterministic lateral displacement
(DLD) array of posts with spacing ``lambda`` and row shift ``epsilon`` is one post per cell,
:meth:`Cell.dld`.

Lengths in any consistent unit (``L`` for a :class:`~fiberrs.Case`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .errors import ConfigError, record

FloatArray = NDArray[np.float64]

#: The default tolerance of the periodic sums (per block entry, relative to the largest bead's
#: self mobility ``1 / (6 pi eta a_max)``).
DEFAULT_TOLERANCE = 1e-12

__all__ = ["DEFAULT_TOLERANCE", "Cell"]


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0.0):
        raise ConfigError(record(name, "must be finite and > 0", value))
    return v


class Cell:
    """A periodic cell from its lattice vectors.

    Parameters
    ----------
    vectors : array_like, shape (3, 3)
        The lattice vectors ``L_1, L_2, L_3``, one per row (length). Finite and linearly
        independent (volume above ``1e-12 |L_1||L_2||L_3|``); checked by the Rust core.

    Attributes
    ----------
    vectors : numpy.ndarray, shape (3, 3)
        The lattice vectors, one per row (a read-only copy).
    volume : float
        ``V = |det [L_1 L_2 L_3]|`` (length³).
    lengths : tuple of float
        ``|L_1|, |L_2|, |L_3|`` (length).

    Raises
    ------
    fiberrs.errors.InvalidArgumentError
        ``cell.vectors`` not of shape (3, 3), not finite, or linearly dependent.

    Examples
    --------
    >>> import fiberrs
    >>> cell = fiberrs.Cell.cubic(2.0)
    >>> cell.volume
    8.0
    >>> fiberrs.Cell.dld(spacing=1.0, row_shift=0.1, depth=0.5).vectors[1].tolist()
    [0.1, 1.0, 0.0]
    """

    __slots__ = ("_lengths", "_vectors", "_volume")

    def __init__(self, vectors: ArrayLike) -> None:
        volume, lengths = _core.cell_geometry(vectors)
        v = np.array(vectors, dtype=float).reshape(3, 3)
        v.flags.writeable = False
        self._vectors = v
        self._volume = float(volume)
        self._lengths = (float(lengths[0]), float(lengths[1]), float(lengths[2]))

    @classmethod
    def cubic(cls, side: float) -> Cell:
        """A cube of edge ``side`` (length, ``> 0``; else :class:`~fiberrs.errors.ConfigError`
        naming ``side``)."""
        s = _positive("side", side)
        return cls(np.eye(3) * s)

    @classmethod
    def box(cls, lx: float, ly: float, lz: float) -> Cell:
        """A rectangular box of edges ``lx, ly, lz`` along ``x, y, z`` (length, each ``> 0``;
        else :class:`~fiberrs.errors.ConfigError` naming the edge)."""
        return cls(np.diag([_positive("lx", lx), _positive("ly", ly), _positive("lz", lz)]))

    @classmethod
    def dld(cls, spacing: float, row_shift: float, depth: float) -> Cell:
        """One post of a deterministic lateral displacement array (SPEC §12.1).

        ``L_1 = (lambda, 0, 0)``, ``L_2 = (epsilon lambda, lambda, 0)``, ``L_3 = (0, 0, L_z)``:
        posts spaced ``spacing = lambda`` along ``x`` in each row, each row shifted by
        ``row_shift = epsilon`` of a spacing from the one below, the flow or gravity along
        ``-y``; ``depth = L_z`` is the period along the posts' axis (posts that span it are
        infinitely long).

        Parameters
        ----------
        spacing : float
            ``lambda`` (length), ``> 0``.
        row_shift : float
            ``epsilon``, the row shift as a fraction of the spacing, in ``[0, 1)``.
        depth : float
            ``L_z`` (length), ``> 0``.

        Returns
        -------
        Cell

        Raises
        ------
        fiberrs.errors.ConfigError
            ``spacing``, ``row_shift`` or ``depth`` out of range, named.
        """
        lam = _positive("spacing", spacing)
        eps = float(row_shift)
        if not (np.isfinite(eps) and 0.0 <= eps < 1.0):
            raise ConfigError(record("row_shift", "must be in [0, 1)", row_shift))
        lz = _positive("depth", depth)
        return cls([[lam, 0.0, 0.0], [eps * lam, lam, 0.0], [0.0, 0.0, lz]])

    @property
    def vectors(self) -> FloatArray:
        """The lattice vectors ``L_1, L_2, L_3``, one per row, ``(3, 3)`` (length; read-only)."""
        return self._vectors

    @property
    def volume(self) -> float:
        """``V = |det [L_1 L_2 L_3]|`` (length³)."""
        return self._volume

    @property
    def lengths(self) -> tuple[float, float, float]:
        """``|L_1|, |L_2|, |L_3|`` (length)."""
        return self._lengths

    def mobility(
        self,
        n_beads: int,
        max_radius: float,
        viscosity: float = 1.0,
        tolerance: float = DEFAULT_TOLERANCE,
        method: str | None = None,
    ) -> Any:
        """The periodic RPY mobility of this cell for repeated products.

        Parameters
        ----------
        n_beads : int
            The number of beads the products will see (sets the cheapest split).
        max_radius : float
            The largest bead radius (length), ``> 0``.
        viscosity : float, default 1.0
            ``eta``, ``> 0``.
        tolerance : float, default 1e-12
            Each sum's dropped terms at most ``tolerance / 2`` times ``1 / (6 pi eta a_max)``
            per block entry; in ``[1e-15, 0.1]``.
        method : {None, "direct", "spectral"}
            The wave-space sum: chosen by estimated cost when ``None``.

        Returns
        -------
        fiberrs._core.PeriodicMobility
            With ``matrix``, ``matvec``, ``matvec_rect`` and the split's ``xi``, ``r_cut``,
            ``k_cut``, ``method``, ``tolerance_reached``.

        Raises
        ------
        fiberrs.errors.InvalidArgumentError
            A radius or viscosity not finite and positive, ``tolerance`` out of range
            (``ewald_tolerance``), an unknown ``method``.
        """
        return _core.PeriodicMobility(
            self._vectors, n_beads, max_radius, viscosity, tolerance, method
        )

    def __repr__(self) -> str:
        return f"Cell({self._vectors.tolist()!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Cell) and bool(np.array_equal(self._vectors, other._vectors))

    def __hash__(self) -> int:
        return hash(self._vectors.tobytes())
