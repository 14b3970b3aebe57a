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
from . import params as P
from .errors import ConfigError, record

FloatArray = NDArray[np.float64]

#: The default tolerance of the periodic sums (per block entry, relative to the largest bead's
#: self mobility ``1 / (6 pi eta a_max)``).
DEFAULT_TOLERANCE = 1e-12

__all__ = ["CELL_KINDS", "DEFAULT_TOLERANCE", "Cell", "as_cell"]

#: The ways a cell is made (:attr:`Cell.recipe` ``kind``; the ``[cell]`` table of a case file).
CELL_KINDS = P.CELL_KINDS


#: The recipe keys as required arguments (their single definitions are in :mod:`fiberrs.params`).
_SIDE, _LENGTHS, _SPACING, _ROW_SHIFT, _CENTER_DISTANCE, _DEPTH = (
    p.with_(optional=False)
    for p in (
        P.CELL_SIDE,
        P.CELL_LENGTHS,
        P.CELL_SPACING,
        P.CELL_ROW_SHIFT,
        P.CELL_CENTER_DISTANCE,
        P.CELL_DEPTH,
    )
)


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

    __slots__ = ("_lengths", "_recipe", "_vectors", "_volume")

    def __init__(self, vectors: ArrayLike) -> None:
        volume, lengths = _core.cell_geometry(vectors)
        v = np.array(vectors, dtype=float).reshape(3, 3)
        v.flags.writeable = False
        self._vectors = v
        self._volume = float(volume)
        self._lengths = (float(lengths[0]), float(lengths[1]), float(lengths[2]))
        self._recipe: dict[str, Any] = {"kind": "vectors", "vectors": v.tolist()}

    def _made_by(self, recipe: dict[str, Any]) -> Cell:
        self._recipe = recipe
        return self

    @classmethod
    def cubic(cls, side: float) -> Cell:
        """A cube of edge ``side`` (length, ``> 0``; else :class:`~fiberrs.errors.ConfigError`
        naming ``side``)."""
        s = _SIDE.validate(side)
        return cls(np.eye(3) * s)._made_by({"kind": "cubic", "side": s})

    @classmethod
    def box(cls, lx: float, ly: float, lz: float) -> Cell:
        """A rectangular box of edges ``lx, ly, lz`` along ``x, y, z`` (length, each ``> 0``;
        else :class:`~fiberrs.errors.ConfigError` naming ``lengths``)."""
        edges = [float(x) for x in _LENGTHS.validate([lx, ly, lz])]
        return cls(np.diag(edges))._made_by({"kind": "box", "lengths": edges})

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
        lam = _SPACING.validate(spacing)
        eps = _ROW_SHIFT.validate(row_shift)
        lz = _DEPTH.validate(depth)
        cell = cls([[lam, 0.0, 0.0], [eps * lam, lam, 0.0], [0.0, 0.0, lz]])
        return cell._made_by({"kind": "dld", "spacing": lam, "row_shift": eps, "depth": lz})

    @classmethod
    def sorting(cls, center_distance: float, depth: float) -> Cell:
        """The centred square lattice of Fig. 8 (SPEC §5.4) as a cell of one post.

        The finite lattice of :func:`~fiberrs.geometry.sorting_lattice` has a post at the centre
        and at the corners ``(+-h, +-h)``, ``h = d / sqrt 2`` with ``d = center_distance``; its
        primitive cell is ``L_1 = (h, h, 0)``, ``L_2 = (-h, h, 0)``, ``L_3 = (0, 0, depth)``
        (a square of side ``d`` turned by 45 degrees), gravity along ``-y`` along its diagonal.

        Parameters
        ----------
        center_distance : float
            ``d``, the centre-to-corner distance (length), ``> 0`` (the paper's ``1.5 omega``).
        depth : float
            ``L_3`` (length), ``> 0``: the period along the posts' axis.

        Returns
        -------
        Cell

        Raises
        ------
        fiberrs.errors.ConfigError
            ``center_distance`` or ``depth`` not finite and positive, named.

        Examples
        --------
        >>> from fiberrs import Cell
        >>> round(Cell.sorting(center_distance=2.0, depth=1.0).volume, 12)
        4.0
        """
        d = _CENTER_DISTANCE.validate(center_distance)
        lz = _DEPTH.validate(depth)
        h = d / np.sqrt(2.0)
        cell = cls([[h, h, 0.0], [-h, h, 0.0], [0.0, 0.0, lz]])
        return cell._made_by({"kind": "sorting", "center_distance": d, "depth": lz})

    @property
    def recipe(self) -> dict[str, Any]:
        """How the cell was made, as the keys of a case file's ``[cell]`` table: ``kind`` (one
        of :data:`CELL_KINDS`) and its arguments, e.g. ``{"kind": "dld", "spacing": 2.0,
        "row_shift": 0.1, "depth": 0.5}``; ``{"kind": "vectors", "vectors": [...]}`` for a cell
        given by its vectors. :meth:`from_recipe` rebuilds the cell (a copy)."""
        return dict(self._recipe)

    @classmethod
    def from_recipe(cls, recipe: dict[str, Any]) -> Cell:
        """The cell of a :attr:`recipe` (the keys of a ``[cell]`` table).

        Raises
        ------
        fiberrs.errors.ConfigError
            An unknown ``kind`` or key, a missing key, or a value out of range, named
            ``cell.<key>``.

        Examples
        --------
        >>> from fiberrs import Cell
        >>> Cell.from_recipe({"kind": "dld", "spacing": 2.0, "row_shift": 0.25, "depth": 1.0})
        Cell([[2.0, 0.0, 0.0], [0.5, 2.0, 0.0], [0.0, 0.0, 1.0]])
        """
        keys = P.CELL_KEYS
        r = dict(recipe)
        kind = r.pop("kind", "vectors")
        if kind not in keys:
            raise ConfigError(record("cell.kind", f"must be one of {', '.join(CELL_KINDS)}", kind))
        allowed = ", ".join(keys[kind])
        missing = [k for k in keys[kind] if k not in r]
        unknown = [k for k in r if k not in keys[kind]]
        if missing or unknown:
            raise ConfigError(
                [record(f"cell.{k}", f"required for kind = {kind!r}") for k in missing]
                + [
                    record(
                        f"cell.{k}",
                        f"unknown for kind = {kind!r}; allowed: {allowed}",
                    )
                    for k in unknown
                ]
            )
        try:
            if kind == "vectors":
                return cls(r["vectors"])
            if kind == "cubic":
                return cls.cubic(r["side"])
            if kind == "box":
                edges = list(r["lengths"])
                if len(edges) != 3:
                    raise ConfigError(record("lengths", "must be three edges [lx, ly, lz]", edges))
                return cls.box(*edges)
            if kind == "sorting":
                return cls.sorting(r["center_distance"], r["depth"])
            return cls.dld(r["spacing"], r["row_shift"], r["depth"])
        except ConfigError as exc:
            raise ConfigError(
                [
                    record(
                        rec.key if rec.key.startswith("cell.") else f"cell.{rec.key}",
                        rec.rule,
                        *((rec.value,) if rec.has_value else ()),
                    )
                    for rec in exc.records
                ]
            ) from None

    @property
    def thicknesses(self) -> tuple[float, float, float]:
        """The cell's thickness across each lattice direction, ``h_a = V / |L_b x L_c|``
        (length): the distance between the lattice planes of the other two vectors. A scene
        refuses a cell thinner than twice its largest contact cutoff."""
        inv = np.linalg.inv(self._vectors.T)
        h = 1.0 / np.linalg.norm(inv, axis=1)
        return (float(h[0]), float(h[1]), float(h[2]))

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

    def describe(self) -> str:
        """One line for summaries, e.g. ``"DLD cell: spacing 2, row shift 0.1, depth 0.5"``."""
        r = self._recipe
        if r["kind"] == "dld":
            return (
                f"DLD cell: spacing {r['spacing']:g}, row shift {r['row_shift']:g}, "
                f"depth {r['depth']:g}"
            )
        if r["kind"] == "sorting":
            return (
                f"Fig. 8 sorting cell: centre-to-corner {r['center_distance']:g}, "
                f"depth {r['depth']:g}"
            )
        if r["kind"] == "cubic":
            return f"cubic cell of side {r['side']:g}"
        if r["kind"] == "box":
            return "box cell {:g} x {:g} x {:g}".format(*r["lengths"])
        return f"cell with vectors {self._vectors.tolist()}"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Cell) and bool(np.array_equal(self._vectors, other._vectors))

    def __hash__(self) -> int:
        return hash(self._vectors.tobytes())


def as_cell(value: Any, name: str = "cell", *, required: bool = False) -> Cell | None:
    """``value`` as a :class:`Cell`: a cell itself, its ``(3, 3)`` lattice vectors (one per
    row), or ``None`` (unless ``required``: a run in free space has no cell); anything else is a
    :class:`~fiberrs.errors.ConfigError` naming ``name``."""
    if isinstance(value, Cell):
        return value
    if value is None:
        if required:
            raise ConfigError(
                record(name, "must be a fiberrs.Cell (a run in free space has none)", value)
            )
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3, 3):
        allowed = "" if required else ", or None"
        raise ConfigError(
            record(name, f"must be a fiberrs.Cell or its (3, 3) lattice vectors{allowed}", value)
        )
    return Cell(arr)
