"""Matplotlib figures of obstacles, trajectories, shapes, speed and tilt.

Every function takes ``ax=None``; when ``ax`` is ``None`` a new figure is created with the Agg
canvas (no pyplot, no GUI, safe on headless machines) and its axes used. Functions return the list
of artists they added (the figure is ``artists[0].axes.figure`` or ``ax.figure``); nothing calls
``show()``. Matplotlib is imported lazily, so importing this module does not require it.

Axes units: lengths in ``L``, time in ``T = L eta / W``, speed in ``V_perp`` (each fiber's own
rigid broadside speed), angles in radians. Text uses plain strings (no LaTeX).

A result with several fibers is drawn one fiber at a time: each fiber is its own line (its own
polyline per frame in a chronophotography), labelled ``fiber k`` in a legend (up to
:data:`MAX_LEGEND_FIBERS` fibers; a suspension of more has no per-fiber legend). For a suspension
(many fibers, :mod:`fiberrs.collective`) :func:`plot_suspension` colours the fibers by outcome
and :func:`plot_shift_histogram` draws the distribution of their lateral displacements.

A run in a periodic cell (``res.cell``, or ``cell=``): :func:`plot_cell` draws the cell's
outline projected on the plane and the images of the posts in the neighbouring cells;
:func:`plot_trajectory` and :func:`plot_chronophotography` draw it under the fibers, whose
positions are unwrapped (continuous through the lattice, the default) or, with ``wrap=True``,
folded into the cell (:mod:`fiberrs.analysis.periodic`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from .._dependencies import import_optional
from ..analysis.collective import OUTCOMES, fiber_table
from ..analysis.ensemble import SurvivalCurve, mean_interval, proportion_interval, shift_values
from ..analysis.observables import (
    ResultLike,
    cached_contacts,
    center_of_mass,
    contact_intervals,
    fiber_slice,
    fiber_v_perp,
    n_fibers,
    speed,
    tilt_angle,
)
from ..analysis.periodic import fiber_centers, lattice_indices, wrap_fibers, wrap_positions
from ..analysis.sweep_tables import as_table, numeric_column, select_rows, trapping_counts
from ..model.cell import Cell, as_cell
from ..model.errors import ConfigError, record
from ..model.geometry import Obstacle, points_in_polygon

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes

__all__ = [
    "plot_cell",
    "plot_chronophotography",
    "plot_flow",
    "plot_obstacles",
    "plot_shift_histogram",
    "plot_suspension",
    "plot_tilt",
    "plot_trajectory",
    "plot_velocity",
]


def _axes(ax: Axes | None, figsize: tuple[float, float] = (6.0, 5.0)) -> Axes:
    if ax is not None:
        return ax
    FigureCanvasAgg = import_optional("matplotlib.backends.backend_agg").FigureCanvasAgg
    Figure = import_optional("matplotlib.figure").Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig.add_subplot(1, 1, 1)


#: Line colours of fibers 0, 1, ... in a result with several fibers (matplotlib's tab10).
FIBER_COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)


def _fibers(
    res: ResultLike, color: str | Sequence[str] | None, label: str | None
) -> list[tuple[int | None, str, str | None]]:
    """``(fiber, colour, label)`` per fiber: ``fiber`` is ``None`` for a one-fiber result (the
    analysis default); ``color`` is one colour (one fiber) or one per fiber; several fibers are
    labelled ``fiber k`` (after ``label``, if given)."""
    n = n_fibers(res)
    if n == 1:
        c = color if isinstance(color, str) else (color[0] if color else FIBER_COLORS[0])
        return [(None, c, label)]
    if isinstance(color, str) or color is None:
        colors = [FIBER_COLORS[k % len(FIBER_COLORS)] for k in range(n)]
    elif len(color) != n:
        raise ValueError(f"color: must be one colour or {n} (one per fiber), got {len(color)}")
    else:
        colors = list(color)
    prefix = f"{label}, " if label else ""
    return [(k, colors[k], f"{prefix}fiber {k}") for k in range(n)]


#: The most fibers a per-fiber legend (``fiber k``) names; a result with more fibers (a
#: suspension, whose colours repeat anyway) is drawn without one.
MAX_LEGEND_FIBERS = 10


def _legend(res: ResultLike, ax: Axes, artists: list[Artist]) -> None:
    """A legend naming the fibers, when there are several (and at most
    :data:`MAX_LEGEND_FIBERS`)."""
    if 1 < n_fibers(res) <= MAX_LEGEND_FIBERS:
        artists.append(ax.legend(fontsize="small"))


def _obstacle_data(
    source: Any,
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[NDArray[np.float64]]]:
    """Bead positions, radii and contours from an Obstacle, a list of them, or a result."""
    if isinstance(source, Obstacle):
        return np.asarray(source.positions), np.asarray(source.radii), [source.contour]
    if hasattr(source, "obstacle_positions"):
        pos = np.asarray(source.obstacle_positions, dtype=float).reshape(-1, 3)
        rad = np.asarray(source.obstacle_radii, dtype=float).reshape(-1)
        return pos, rad, []
    if isinstance(source, Iterable):
        items = list(source)
        if not all(isinstance(o, Obstacle) for o in items):
            raise TypeError("expected an Obstacle, a sequence of Obstacles, or a result")
        if not items:
            return np.zeros((0, 3)), np.zeros(0), []
        return (
            np.vstack([o.positions for o in items]),
            np.concatenate([o.radii for o in items]),
            [o.contour for o in items],
        )
    raise TypeError("expected an Obstacle, a sequence of Obstacles, or a result")


def _wall_of(source: Any) -> Any:
    """The :class:`~fiberrs.Wall` of a result's case or scene (or of a Case / Scene), if any."""
    scene = getattr(source, "case", source)
    return getattr(scene, "wall", None)


def _draw_wall(wall: Any, ax: Axes) -> list[Artist]:
    """The wall's trace in the plane ``z = 0`` (the line ``n_x x + n_y y = n . p``) as an
    infinite line; nothing for a wall parallel to that plane (normal along ``z``)."""
    n, p = wall.unit_normal, wall.point_array
    if n[0] == 0.0 and n[1] == 0.0:
        return []
    # the point of the trace nearest the origin, and the trace direction (-n_y, n_x)
    nn = n[:2] / float(np.hypot(n[0], n[1]))
    foot = nn * (float(n @ p) / float(np.hypot(n[0], n[1])))
    tangent = np.array([-nn[1], nn[0]])
    line = ax.axline(
        (float(foot[0]), float(foot[1])),
        (float(foot[0] + tangent[0]), float(foot[1] + tangent[1])),
        color="0.25",
        linewidth=2.0,
        label="wall",
    )
    return [line]


def plot_obstacles(
    obstacles_or_res: Any,
    ax: Axes | None = None,
    *,
    plane_only: bool = True,
    color: str = "tab:red",
    show_contour: bool = True,
    wall: Any = None,
) -> list[Artist]:
    """Draw obstacle beads to scale as circles (and contours when known), equal aspect, in ``L``.

    With ``plane_only=True`` each bead is drawn as its cross-section with the fiber plane
    ``z = 0`` (radius ``sqrt(a_O^2 - z^2)``; beads not cutting the plane are skipped), so HCP rings
    do not clutter the picture; otherwise all beads are projected with their full radius.
    A plane wall (``wall``, a :class:`~fiberrs.Wall`; by default the result's, if it has one) is
    drawn as its trace in ``z = 0`` (a grey line; nothing for a wall with normal along ``z``).
    """
    PatchCollection = import_optional("matplotlib.collections").PatchCollection
    Circle = import_optional("matplotlib.patches").Circle

    ax = _axes(ax)
    pos, rad, contours = _obstacle_data(obstacles_or_res)
    artists: list[Artist] = []
    wall = _wall_of(obstacles_or_res) if wall is None else wall
    if wall is not None:
        artists += _draw_wall(wall, ax)
    if pos.shape[0]:
        if plane_only:
            z = pos[:, 2]
            keep = np.abs(z) < rad
            r_eff = np.sqrt(np.maximum(rad[keep] ** 2 - z[keep] ** 2, 0.0))
            centres = pos[keep, :2]
        else:
            r_eff = rad
            centres = pos[:, :2]
        patches = [
            Circle((float(c[0]), float(c[1])), float(r))
            for c, r in zip(centres, r_eff, strict=True)
        ]
        coll = PatchCollection(
            patches, facecolor=color, edgecolor="black", linewidth=0.3, alpha=0.8
        )
        ax.add_collection(coll)
        artists.append(coll)
        pad = float(np.max(rad))
        lo = pos[:, :2].min(axis=0) - pad
        hi = pos[:, :2].max(axis=0) + pad
        ax.update_datalim(np.array([lo, hi]))
    if show_contour:
        for c in contours:
            c = np.asarray(c)
            (line,) = ax.plot(c[:, 0], c[:, 1], color="black", linewidth=0.6, linestyle=":")
            artists.append(line)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    return artists


# ----------------------------------------------------------------------------------------------
# Periodic cells (fiberrs.analysis.periodic)
# ----------------------------------------------------------------------------------------------

#: The most lattice cells :func:`plot_cell` draws (outlines and post images); more is refused,
#: naming ``images``.
MAX_CELL_IMAGES = 4096


def _image_cells(
    cell: Cell, images: int, around: Any, origin: NDArray[np.float64], plane_only: bool
) -> NDArray[np.int64]:
    """The lattice indices ``n`` ``(M, 3)`` of the cells to draw: those of the points ``around``
    (default the cell ``n = 0``) widened by ``images`` along each lattice vector. A vector with
    no component in the plot plane (``L_3`` of a DLD cell) gets only ``-1, 0, 1`` (its images
    cut the plane ``z = 0``) with ``plane_only``, only ``0`` (they project onto the others)
    without."""
    if isinstance(images, bool) or not isinstance(images, (int, np.integer)) or images < 0:
        raise ConfigError(record("images", "must be an integer >= 0", images))
    if around is None:
        lo = np.zeros(3, dtype=np.int64)
        hi = np.zeros(3, dtype=np.int64)
    else:
        n = lattice_indices(np.asarray(around, dtype=float).reshape(-1, 3), cell, origin=origin)
        lo, hi = n.min(axis=0), n.max(axis=0)
    v = cell.vectors
    ranges = []
    for k in range(3):
        in_plane = float(np.hypot(v[k, 0], v[k, 1])) > 1e-9 * float(np.linalg.norm(v[k]))
        if in_plane:
            ranges.append(np.arange(lo[k] - int(images), hi[k] + int(images) + 1))
        else:
            ranges.append(np.arange(-1, 2) if plane_only else np.zeros(1, dtype=np.int64))
    count = int(np.prod([r.size for r in ranges]))
    if count > MAX_CELL_IMAGES:
        raise ConfigError(
            record(
                "images",
                f"would draw {count} cells, more than MAX_CELL_IMAGES = {MAX_CELL_IMAGES}: "
                "lower images or draw fewer frames",
                images,
            )
        )
    grid = np.meshgrid(*ranges, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1).astype(np.int64)


def _cell_edges(cell: Cell, shifts: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """The 12 edges of the cell at each corner ``shifts`` ``(M, 3)``, projected on ``(x, y)``,
    without the zero-length ones and each once."""
    v = cell.vectors
    corners = {
        (i, j, k): i * v[0] + j * v[1] + k * v[2] for i in (0, 1) for j in (0, 1) for k in (0, 1)
    }
    pairs = [
        (a, b)
        for a in corners
        for b in corners
        if a < b and sum(x != y for x, y in zip(a, b, strict=True)) == 1
    ]
    scale = float(max(cell.lengths))
    seen: set[tuple[int, ...]] = set()
    out = []
    for s in shifts:
        for a, b in pairs:
            p, q = (corners[a] + s)[:2], (corners[b] + s)[:2]
            if float(np.hypot(*(q - p))) <= 1e-9 * scale:
                continue
            key_p = tuple(np.round(p / scale * 1e8).astype(np.int64))
            key_q = tuple(np.round(q / scale * 1e8).astype(np.int64))
            key = min(key_p, key_q) + max(key_p, key_q)
            if key in seen:
                continue
            seen.add(key)
            out.append(np.array([p, q]))
    return out


def plot_cell(
    cell: Cell | Any,
    ax: Axes | None = None,
    *,
    obstacles: Any = None,
    images: int = 1,
    around: Any = None,
    origin: Any = None,
    plane_only: bool = True,
    color: str = "tab:red",
    outline_color: str = "0.3",
) -> list[Artist]:
    """Draw a periodic cell: its outline projected on the ``(x, y)`` plane and the images of
    its posts around it, equal aspect, in the cell's length unit.

    The cell with corner ``origin`` (default the origin) spanned by ``L_1, L_2, L_3`` is drawn
    as its 12 edges projected on ``(x, y)`` (a parallelogram for :meth:`fiberrs.Cell.dld`);
    the neighbouring cells, ``images`` rings of them (``images=1``: the 8 neighbours in the
    plane), as thin dotted outlines, with the cells of the points ``around`` (e.g. an unwrapped
    trajectory) and ``images`` rings about them instead when given. The obstacle beads (posts)
    of ``obstacles`` are drawn in the cell (``color``) and their images ``r + n . L`` in the
    other cells (lighter), as in :func:`plot_obstacles`: with ``plane_only`` each bead's
    cross-section with ``z = 0`` (images along ``L_3`` included, so posts that span the cell's
    depth are cut where they cross the plane), else its projection; contours are translated
    with them.

    Parameters
    ----------
    cell : Cell
        The periodic cell (or its ``(3, 3)`` lattice vectors).
    ax : matplotlib.axes.Axes, optional
        Where to draw (default a new Agg figure).
    obstacles : Obstacle, sequence of Obstacle, or result, optional
        The posts of the cell (a result's ``obstacle_positions`` and ``obstacle_radii``).
    images : int, default 1
        Rings of neighbouring cells drawn (``>= 0``); at most :data:`MAX_CELL_IMAGES` cells.
    around : array_like, shape (..., 3), optional
        Points whose cells are drawn (widened by ``images``).
    origin : array_like, shape (3,), optional
        The cell's corner (default ``(0, 0, 0)``).
    plane_only : bool, default True
        Draw bead cross-sections with ``z = 0`` (else full projections).
    color, outline_color : str
        Colours of the posts and of the outlines.

    Returns
    -------
    list of matplotlib.artist.Artist
        The outlines' ``LineCollection`` (the cell's, then the images'), the posts'
        ``PatchCollection`` (the cell's, then the images', when there are beads) and the
        contours' lines.

    Raises
    ------
    fiberrs.errors.ConfigError
        ``cell`` not a cell; ``images`` not an integer ``>= 0`` or too many cells.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs.viz import plotting
    >>> cell = fiberrs.Cell.dld(spacing=2.0, row_shift=0.1, depth=1.0)
    >>> post = fiberrs.Obstacle.from_beads([[0.0, 0.0, 0.0]], 0.4)
    >>> artists = plotting.plot_cell(cell, obstacles=post, images=1)
    >>> [type(a).__name__ for a in artists]
    ['LineCollection', 'LineCollection', 'PatchCollection', 'PatchCollection']
    >>> len(artists[3].get_paths())  # the post's images in the 8 neighbouring cells
    8
    """
    LineCollection = import_optional("matplotlib.collections").LineCollection
    PatchCollection = import_optional("matplotlib.collections").PatchCollection
    Circle = import_optional("matplotlib.patches").Circle

    c = cast(Cell, as_cell(cell, required=True))
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=float).reshape(3)
    if not np.all(np.isfinite(o)):
        raise ConfigError(record("origin", "must be a finite point (x, y, z)", origin))
    ax = _axes(ax)
    cells = _image_cells(c, images, around, o, plane_only)
    home = np.all(cells == 0, axis=1)
    v = c.vectors
    shifts = cells.astype(float) @ v
    artists: list[Artist] = []
    home_edges = _cell_edges(c, o[None, :])
    image_edges = _cell_edges(c, o + shifts[~home])
    home_keys = {tuple(np.round(e.ravel(), 9)) for e in home_edges}
    image_edges = [e for e in image_edges if tuple(np.round(e.ravel(), 9)) not in home_keys]
    if image_edges:
        lc = LineCollection(
            image_edges, colors=outline_color, linewidths=0.5, linestyles="dotted", alpha=0.7
        )
        ax.add_collection(lc)
        artists.append(lc)
    if home_edges:
        lc = LineCollection(home_edges, colors=outline_color, linewidths=1.2, label="cell")
        ax.add_collection(lc)
        artists.insert(0, lc)
        ax.update_datalim(np.vstack(home_edges))
    if image_edges:
        ax.update_datalim(np.vstack(image_edges))
    if obstacles is not None:
        pos, rad, contours = _obstacle_data(obstacles)
        scale = float(max(c.lengths))
        for which, alpha in ((home, 0.8), (~home, 0.35)):
            if not pos.shape[0] or not which.any():
                continue
            p = (pos[None, :, :] + shifts[which][:, None, :]).reshape(-1, 3)
            a = np.tile(rad, int(which.sum()))
            if plane_only:
                keep = np.abs(p[:, 2]) < a
                r_eff = np.sqrt(np.maximum(a[keep] ** 2 - p[keep, 2] ** 2, 0.0))
                centres = p[keep, :2]
            else:
                r_eff, centres = a, p[:, :2]
            if not r_eff.size:
                continue
            rows = np.column_stack([centres, r_eff])
            _, first = np.unique(np.round(rows / scale * 1e9), axis=0, return_index=True)
            rows = rows[np.sort(first)]
            coll = PatchCollection(
                [Circle((float(x), float(y)), float(r)) for x, y, r in rows],
                facecolor=color,
                edgecolor="black",
                linewidth=0.3,
                alpha=alpha,
            )
            ax.add_collection(coll)
            artists.append(coll)
            ax.update_datalim(np.vstack([rows[:, :2] - rows[:, 2:3], rows[:, :2] + rows[:, 2:3]]))
        in_plane = np.unique(np.round(shifts[:, :2] / scale * 1e9), axis=0, return_index=True)[1]
        for contour in contours:
            cc = np.asarray(contour).reshape(-1, 2)
            if cc.shape[0] < 3:
                continue  # a bead set of the user's own: no contour
            for k in np.sort(in_plane):
                (line,) = ax.plot(
                    cc[:, 0] + shifts[k, 0],
                    cc[:, 1] + shifts[k, 1],
                    color="black",
                    linewidth=0.6,
                    linestyle=":",
                )
                artists.append(line)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    return artists


def _cell_of(res: Any, cell: Any, wrap: bool) -> Cell | None:
    """``cell``, else the result's (``res.cell``, ``None`` in free space); ``wrap`` needs one."""
    c = getattr(res, "cell", None) if cell is None else cell
    if c is None:
        if wrap:
            raise ConfigError(
                record("wrap", "needs a periodic cell: give cell= (the result has none)", wrap)
            )
        return None
    return cast(Cell, as_cell(c, required=True))


def _broken_path(
    path: NDArray[np.float64], cell: Cell, origin: Any
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(wrapped, drawn)``: the path folded into the cell, and the same with a NaN row where
    it jumps to another image (so a line is not drawn across the cell)."""
    wrapped = wrap_positions(path, cell, origin=origin)
    n = lattice_indices(path, cell, origin=origin)
    jumps = np.flatnonzero(np.any(np.diff(n, axis=0) != 0, axis=1)) + 1
    drawn = np.insert(wrapped, jumps, np.nan, axis=0)
    return wrapped, drawn


def plot_trajectory(
    res: ResultLike,
    ax: Axes | None = None,
    *,
    obstacles: Any = None,
    color: str | Sequence[str] | None = None,
    label: str | None = None,
    cell: Cell | Any = None,
    wrap: bool = False,
    images: int = 1,
    origin: Any = None,
) -> list[Artist]:
    """Centre-of-mass trajectory ``(x_cm, y_cm)`` in ``L`` of each fiber with the obstacle(s),
    equal aspect; a circle marks the start, a square the end.

    ``obstacles`` (an Obstacle or a list) overrides the beads stored in ``res``. ``color``: one
    colour (default ``tab:blue``), or one per fiber.

    In a periodic cell (``cell``, a :class:`~fiberrs.Cell`; by default ``res.cell`` when the
    result has one) the cell and its posts are drawn by :func:`plot_cell`: with the unwrapped
    trajectory (the default) over every cell it visits and ``images`` rings about them; with
    ``wrap=True`` the trajectory folded into the cell with corner ``origin``, broken where it
    leaves through a face, over the cell and ``images`` rings of neighbours. ``wrap=True``
    without a cell raises :class:`~fiberrs.errors.ConfigError` naming ``wrap``.
    """
    ax = _axes(ax)
    the_cell = _cell_of(res, cell, wrap)
    posts = res if obstacles is None else obstacles
    paths = {fiber: center_of_mass(res, fiber) for fiber, _, _ in _fibers(res, color, label)}
    drawn = dict(paths)
    if the_cell is None:
        artists = plot_obstacles(posts, ax)
    else:
        if wrap:
            for fiber, xcm in paths.items():
                paths[fiber], drawn[fiber] = _broken_path(xcm, the_cell, origin)
        around = None if wrap else np.vstack(list(paths.values()))
        artists = plot_cell(
            the_cell, ax, obstacles=posts, images=images, around=around, origin=origin
        )
    for fiber, c, lab in _fibers(res, color, label):
        xcm, line_xy = paths[fiber], drawn[fiber]
        (line,) = ax.plot(line_xy[:, 0], line_xy[:, 1], color=c, linewidth=1.2, label=lab)
        start = ax.scatter(xcm[:1, 0], xcm[:1, 1], color=c, marker="o", s=18, zorder=3)
        end = ax.scatter(xcm[-1:, 0], xcm[-1:, 1], color=c, marker="s", s=18, zorder=3)
        artists += [line, start, end]
    _legend(res, ax, artists)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    return artists


def _contours(res: ResultLike) -> list[NDArray[np.float64]]:
    """The bead-centre contours of the result's obstacles (those that have one)."""
    scene: Any = getattr(res, "case", None)
    obstacles = scene.obstacles() if callable(getattr(scene, "obstacles", None)) else None
    if obstacles is None:
        obstacles = getattr(scene, "obstacles", ()) or ()
    return [np.asarray(o.contour) for o in obstacles if o.has_contour]


def plot_flow(
    res: ResultLike,
    ax: Axes | None = None,
    *,
    frame: int | None = None,
    extent: Sequence[float] | None = None,
    resolution: int = 120,
    trajectory: bool = True,
) -> list[Artist]:
    """Streamlines of the fluid velocity in the fiber plane ``z = 0``, coloured by speed, around
    the obstacle(s), with each fiber's centre-of-mass trajectory (``trajectory``).

    The velocity is ``Simulation.flow_at`` (SPEC §11.1) on a ``resolution`` x ``resolution``
    grid: the ambient flow plus the held obstacle's response; with ``frame`` (an index into the
    result's frames) also the disturbance of the fiber at that frame, which is drawn. Points
    inside obstacle beads are masked. ``extent = (x0, x1, y0, y1)`` in ``L`` (default: the
    obstacles and the trajectory with a margin). Speed in the result's length / time units.
    With a wall, points on or below it are masked (the fluid is above it).
    """
    ax = _axes(ax, (6.5, 5.5))
    system = res.system
    pos = np.asarray(res.positions)
    opos = np.asarray(res.obstacle_positions).reshape(-1, 3)
    orad = np.asarray(res.obstacle_radii).reshape(-1)
    if extent is None:
        pts = np.vstack([pos.reshape(-1, 3)[:, :2], opos[:, :2]]) if opos.size else pos[..., :2]
        pts = pts.reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        mid, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.15 + 0.1
        extent = (mid[0] - half, mid[0] + half, mid[1] - half, mid[1] + half)
    x0, x1, y0, y1 = (float(v) for v in extent)
    if not (x1 > x0 and y1 > y0):
        raise ConfigError(
            record("extent", "must be (x0, x1, y0, y1) with x1 > x0 and y1 > y0", extent)
        )
    n = int(resolution)
    if n < 8:
        raise ConfigError(record("resolution", "must be an integer >= 8", resolution))
    gx, gy = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    probes = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    fiber_at = None if frame is None else pos[int(frame)]
    wall = _wall_of(res)
    fluid = np.ones(gx.size, dtype=bool) if wall is None else wall.height(probes) > 0.0
    u = np.zeros_like(probes)
    if np.any(fluid):
        u[fluid] = np.asarray(system.flow_at(probes[fluid], fiber_at))
    if not np.any(u):
        raise ConfigError(
            record(
                "flow",
                "no flow to draw: the run has no ambient flow (in Python, give frame= to draw "
                "the disturbance of the fiber's own forces)",
            )
        )
    inside = ~fluid
    for r, a in zip(opos, orad, strict=True):
        inside |= np.hypot(probes[:, 0] - r[0], probes[:, 1] - r[1]) < a
    for contour in _contours(res):
        inside |= points_in_polygon(probes[:, :2], contour)
    ux = np.ma.masked_array(u[:, 0], inside).reshape(gx.shape)
    uy = np.ma.masked_array(u[:, 1], inside).reshape(gx.shape)
    mag = np.hypot(ux, uy)
    stream = ax.streamplot(gx, gy, ux, uy, color=mag, cmap="viridis", density=1.4, linewidth=0.8)
    ax.figure.colorbar(stream.lines, ax=ax, label="|u| (length / time)")
    artists: list[Artist] = [stream.lines]
    artists += plot_obstacles(res, ax)
    if trajectory:
        for fiber, c, lab in _fibers(res, None, None):
            xcm = center_of_mass(res, fiber)
            (line,) = ax.plot(
                xcm[:, 0],
                xcm[:, 1],
                color="k" if c == FIBER_COLORS[0] else c,
                lw=1.2,
                ls="--",
                label=lab,
            )
            artists.append(line)
    if fiber_at is not None:
        (shape,) = ax.plot(fiber_at[:, 0], fiber_at[:, 1], color="k", linewidth=2.0)
        artists.append(shape)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    return artists


def _frames(n: int, n_shapes: int, every: int | None) -> NDArray[np.int64]:
    if every is not None:
        if int(every) < 1:
            raise ValueError(f"every={every!r} must be a positive integer")
        return np.arange(0, n, int(every))
    if int(n_shapes) < 1:
        raise ValueError(f"n_shapes={n_shapes!r} must be a positive integer")
    times_idx = np.linspace(0, n - 1, min(int(n_shapes), n))
    return np.unique(np.round(times_idx).astype(np.int64))


def plot_chronophotography(
    res: ResultLike,
    n_shapes: int = 12,
    every: int | None = None,
    ax: Axes | None = None,
    *,
    obstacles: Any = None,
    cmap: str = "viridis",
    colorbar: bool = True,
    cell: Cell | Any = None,
    wrap: bool = False,
    images: int = 1,
    origin: Any = None,
) -> list[Artist]:
    """Fiber shapes at regular times coloured by ``t / T``, over the obstacle, equal aspect.

    ``n_shapes`` frames equally spaced in frame index (or every ``every``-th frame) are drawn as
    centre lines, one polyline per fiber and frame (one ``LineCollection`` per fiber; with
    several fibers each has its own line style, named in a legend); a colour bar labelled
    ``t / T`` is added when ``colorbar`` is true.

    In a periodic cell (``cell``, or ``res.cell`` when the result has one) the cell and its
    posts are drawn by :func:`plot_cell`, under the shapes unwrapped (the default: over every
    cell they visit, ``images`` rings about them) or, with ``wrap=True``, each fiber moved whole
    by the lattice vector that brings its centre of mass into the cell with corner ``origin``
    (:func:`fiberrs.analysis.periodic.wrap_fibers`). ``wrap=True`` without a cell raises
    :class:`~fiberrs.errors.ConfigError` naming ``wrap``.
    """
    LineCollection = import_optional("matplotlib.collections").LineCollection

    ax = _axes(ax)
    the_cell = _cell_of(res, cell, wrap)
    t = np.asarray(res.times, dtype=float)
    r = np.asarray(res.positions, dtype=float)
    idx = _frames(t.size, n_shapes, every)
    posts = res if obstacles is None else obstacles
    if the_cell is None:
        artists = plot_obstacles(posts, ax)
    else:
        if wrap:
            r = wrap_fibers(r, the_cell, getattr(res, "fiber_offsets", None), origin=origin)
        around = None if wrap else fiber_centers(r[idx], getattr(res, "fiber_offsets", None))
        artists = plot_cell(
            the_cell, ax, obstacles=posts, images=images, around=around, origin=origin
        )
    styles = ("solid", "dashed", "dotted", "dashdot")
    collections = []
    for i, (fiber, _, lab) in enumerate(_fibers(res, None, None)):
        sl = fiber_slice(res, fiber)
        lc = LineCollection(
            [r[k, sl, :2] for k in idx],
            cmap=cmap,
            linewidths=1.5,
            linestyles=styles[i % len(styles)],
            label=lab,
        )
        lc.set_array(t[idx])
        lc.set_clim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
        ax.add_collection(lc)
        collections.append(lc)
    artists += collections
    _legend(res, ax, artists)
    pts = r[idx, :, :2].reshape(-1, 2)
    ax.update_datalim(pts)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    if colorbar:
        cb = ax.figure.colorbar(collections[0], ax=ax)
        cb.set_label("t / T")
        artists.append(cb.ax)
    return artists


def _shade_contacts(
    res: ResultLike, ax: Axes, fiber: int | None = None, color: str = "tab:red"
) -> list[Artist]:
    """Shade the time intervals in which the fiber touches an obstacle."""
    out: list[Artist] = []
    for t0, t1 in contact_intervals(res, fiber):
        out.append(ax.axvspan(t0, t1, color=color, alpha=0.12, linewidth=0))
    return out


def _time_series(
    res: ResultLike,
    ax: Axes,
    values: Any,
    shade_contact: bool,
    color: str | Sequence[str] | None,
    label: str | None,
) -> list[Artist]:
    """One line ``values(res, fiber)`` against ``t`` per fiber, with its contact intervals
    shaded (red for one fiber, the fiber's colour for several) and a legend for several."""
    t = np.asarray(res.times, dtype=float)
    several = n_fibers(res) > 1
    artists: list[Artist] = []
    lines: list[Artist] = []
    with cached_contacts(res):  # one contact query for all fibers' shading
        for fiber, c, lab in _fibers(res, color, label):
            if shade_contact:
                artists += _shade_contacts(res, ax, fiber, c if several else "tab:red")
            kw: dict[str, Any] = {"color": c} if several or color is not None else {}
            (line,) = ax.plot(t, values(res, fiber), label=lab, **kw)
            lines.append(line)
    artists += lines
    _legend(res, ax, artists)
    return artists


def plot_velocity(
    res: ResultLike,
    ax: Axes | None = None,
    *,
    shade_contact: bool = True,
    label: str | None = None,
    color: str | Sequence[str] | None = None,
) -> list[Artist]:
    """Centre-of-mass speed ``V / V_perp`` against ``t / T`` (SPEC §6.6, Fig. 2c-d), one line
    per fiber, each divided by its own rigid broadside speed ``V_perp``.

    Frames in contact with an obstacle are shaded when ``shade_contact`` is true.
    """
    ax = _axes(ax, (6.0, 4.0))

    def ratio(r: ResultLike, fiber: int | None) -> Any:
        return speed(r, fiber) / fiber_v_perp(r, fiber)

    artists = _time_series(res, ax, ratio, shade_contact, color, label)
    ref = ax.axhline(1.0, color="gray", linewidth=0.6, linestyle="--")
    artists.append(ref)
    ax.set_xlabel("t / T")
    ax.set_ylabel("V / V⊥")
    return artists


def plot_tilt(
    res: ResultLike,
    ax: Axes | None = None,
    *,
    shade_contact: bool = True,
    label: str | None = None,
    color: str | Sequence[str] | None = None,
) -> list[Artist]:
    """Midpoint tilt ``theta`` (rad, from ``-y``; ``pi/2`` = horizontal) against ``t / T``, one
    line per fiber, each from its own beads."""
    ax = _axes(ax, (6.0, 4.0))
    artists = _time_series(res, ax, tilt_angle, shade_contact, color, label)
    ref = ax.axhline(np.pi / 2, color="gray", linewidth=0.6, linestyle="--")
    artists.append(ref)
    ax.set_xlabel("t / T")
    ax.set_ylabel("θ (rad)")
    return artists


# ----------------------------------------------------------------------------------------------
# Suspensions: many fibers of one run (fiberrs.collective)
# ----------------------------------------------------------------------------------------------

#: Colour of each outcome of :func:`fiberrs.analysis.classify` in suspension plots and movies
#: (trapped in purple, as in :func:`plot_phase_diagram`).
OUTCOME_COLORS = {
    "glided": "tab:blue",
    "trapped": "tab:purple",
    "no_contact": "tab:green",
    "undecided": "0.45",
}


def _outcome_table(res: ResultLike, table: Any) -> pd.DataFrame:
    """``table`` (a :func:`fiberrs.collective.fiber_table` of ``res``) checked, or computed."""
    if table is None:
        return fiber_table(res)
    n = n_fibers(res)
    if not hasattr(table, "columns") or "outcome" not in table.columns or len(table) != n:
        raise ConfigError(
            record(
                "table",
                f"must be the fiber_table of this result: one row per fiber ({n}) with an "
                "outcome column",
                type(table).__name__,
            )
        )
    return table


def _frame_index(res: ResultLike, k: Any) -> int:
    n = int(np.asarray(res.times).shape[0])
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not -n <= int(k) < n:
        raise ConfigError(record("k", f"must be a frame index in [{-n}, {n - 1}]", k))
    return int(k) % n


def _outcome_colors(outcomes: Iterable[str]) -> list[str]:
    """The :data:`OUTCOME_COLORS` colour of each outcome (``ConfigError`` for an unknown one)."""
    out = []
    for o in outcomes:
        if o not in OUTCOME_COLORS:
            raise ConfigError(record("outcome", f"must be one of {', '.join(OUTCOME_COLORS)}", o))
        out.append(OUTCOME_COLORS[o])
    return out


def plot_suspension(
    res: ResultLike,
    k: int = -1,
    ax: Axes | None = None,
    table: pd.DataFrame | None = None,
    *,
    obstacles: Any = None,
    trajectory: bool = True,
    linewidth: float = 1.8,
    cell: Cell | Any = None,
    images: int = 0,
) -> list[Artist]:
    """A suspension at frame ``k``: the obstacles, every fiber's centre line at frame ``k`` and
    (``trajectory``) its centre-of-mass path from the first frame up to ``k`` (dashed), all
    coloured by outcome (:data:`OUTCOME_COLORS`), with a legend ``outcome (count)``; lengths in
    ``L``, equal aspect, the frame time in the title (``t / T``).

    In a periodic cell (``cell``, a :class:`~fiberrs.Cell`; by default ``res.cell`` when the
    result has one) the positions stay unwrapped and :func:`plot_cell` draws every cell the
    shown beads are in, with ``images`` rings of neighbours and the posts' images, in place of
    :func:`plot_obstacles`.

    ``table`` is the result's :func:`fiberrs.collective.fiber_table` (computed when ``None``;
    its ``outcome`` column is used). Returns the artists: those of :func:`plot_obstacles`, then
    per outcome present (in the order of :data:`fiberrs.collective.OUTCOMES`) one
    ``LineCollection`` of the fiber shapes and, with ``trajectory``, one of the paths, and the
    legend last.
    """
    LineCollection = import_optional("matplotlib.collections").LineCollection

    kk = _frame_index(res, k)
    tab = _outcome_table(res, table)
    ax = _axes(ax, (6.5, 6.0))
    r = np.asarray(res.positions, dtype=float)
    posts = res if obstacles is None else obstacles
    the_cell = _cell_of(res, cell, False)
    if the_cell is None:
        artists = plot_obstacles(posts, ax)
    else:
        shown_beads = r[: kk + 1] if trajectory else r[kk : kk + 1]
        artists = plot_cell(
            the_cell, ax, obstacles=posts, images=images, around=shown_beads.reshape(-1, 3)
        )
    t = np.asarray(res.times, dtype=float)
    outcome = tab["outcome"].to_numpy(dtype=object)
    _outcome_colors(set(outcome))  # refuses unknown outcomes
    n = n_fibers(res)
    fibers: list[int | None] = [None] if n == 1 else list(range(n))
    for o in OUTCOMES:
        members = [f for i, f in enumerate(fibers) if outcome[i] == o]
        if not members:
            continue
        c = OUTCOME_COLORS[o]
        shapes = LineCollection(
            [r[kk, fiber_slice(res, f), :2] for f in members],
            colors=c,
            linewidths=float(linewidth),
            label=f"{o} ({len(members)})",
            zorder=3,
        )
        ax.add_collection(shapes)
        artists.append(shapes)
        if trajectory:
            paths = LineCollection(
                [center_of_mass(res, f)[: kk + 1, :2] for f in members],
                colors=c,
                linewidths=0.7,
                linestyles="dashed",
                alpha=0.7,
                zorder=2,
            )
            ax.add_collection(paths)
            artists.append(paths)
    shown = r[: kk + 1] if trajectory else r[kk : kk + 1]
    ax.update_datalim(shown[..., :2].reshape(-1, 2))
    artists.append(ax.legend(fontsize="small", title=f"{n} fibers"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_title(f"t / T = {t[kk]:.3g}")
    return artists


def _shift_values(item: Any, column: str, exited_only: bool) -> NDArray[np.float64]:
    """The finite ``column`` values of a fiber table, or of a result's fiber table."""
    if not hasattr(item, "columns"):
        if not hasattr(item, "positions"):
            raise ConfigError(
                record(
                    "data",
                    "must be a fiber table (pandas DataFrame), a Result, or a list or dict of them",
                    type(item).__name__,
                )
            )

        item = fiber_table(item)
    if column not in item.columns:
        raise ConfigError(
            record(
                "column", f"must be a column of the fiber table ({', '.join(item.columns)})", column
            )
        )
    sel = item["exited"].to_numpy(dtype=bool) if exited_only else np.ones(len(item), bool)
    v = item[column].to_numpy(dtype=float)[sel]
    return v[np.isfinite(v)]


def plot_shift_histogram(
    data: Any,
    ax: Axes | None = None,
    bins: int | Sequence[float] = 20,
    *,
    labels: Sequence[str] | None = None,
    column: str = "delta_x",
    exited_only: bool = False,
    density: bool = False,
) -> list[Artist]:
    """Histogram of the fibers' lateral displacement ``delta_x`` (``L``; another
    :func:`fiberrs.collective.fiber_table` column with ``column``, e.g. ``shift_delta_x``).

    ``data``: a fiber table, a :class:`~fiberrs.Result` (its fiber table is computed), or
    several of either (a list, one histogram each, labelled by ``labels``, default ``0, 1,
    ...``; or a dict ``{label: table or result}``, e.g. one per concentration), drawn as step
    outlines over common bin edges so they compare. ``bins``: a number of equal bins over the
    range of all values, or the bin edges (increasing). ``exited_only`` keeps the fibers that
    left the array; NaN values are left out. ``density`` normalises each histogram to unit area
    (``1/L``), otherwise the axis counts fibers. Returns one ``Polygon`` per histogram, then
    the legend (for several histograms or when ``labels`` is given).
    """
    if isinstance(data, Mapping):
        if labels is not None:
            raise ConfigError(record("labels", "must be omitted when data is a dict (its keys)"))
        names = [str(k) for k in data]
        items = list(data.values())
    elif isinstance(data, (list, tuple)):
        items = list(data)
        names = [str(i) for i in range(len(items))] if labels is None else [str(x) for x in labels]
    else:
        items = [data]
        names = [str(labels[0])] if labels is not None and len(labels) == 1 else [""]
        if labels is not None and len(labels) != 1:
            raise ConfigError(record("labels", "must hold one label for one data set", labels))
    if not items:
        raise ConfigError(record("data", "must hold at least one fiber table or result", data))
    if len(names) != len(items):
        raise ConfigError(
            record("labels", f"must hold one label per data set ({len(items)})", labels)
        )
    values = [_shift_values(it, column, exited_only) for it in items]
    if isinstance(bins, bool) or isinstance(bins, (int, np.integer)):
        if int(bins) < 1:
            raise ConfigError(
                record("bins", "must be an integer >= 1 or increasing bin edges", bins)
            )
        both = np.concatenate(values)
        lo, hi = (float(both.min()), float(both.max())) if both.size else (0.0, 1.0)
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5
        edges = np.linspace(lo, hi, int(bins) + 1)
    else:
        try:
            edges = np.asarray(bins, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            edges = np.zeros(0)
        if edges.size < 2 or not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
            raise ConfigError(
                record("bins", "must be an integer >= 1 or increasing bin edges", bins)
            )
    ax = _axes(ax, (6.0, 4.0))
    artists: list[Artist] = []
    for i, (v, name) in enumerate(zip(values, names, strict=True)):
        _, _, patches = ax.hist(
            v,
            bins=list(edges),
            density=density and v.size > 0,
            histtype="step",
            linewidth=1.5,
            color=FIBER_COLORS[i % len(FIBER_COLORS)],
            label=f"{name} ({v.size})" if name else None,
        )
        artists += list(patches)  # type: ignore[arg-type]
    if len(items) > 1 or labels is not None:
        artists.append(ax.legend(fontsize="small"))
    ax.set_xlabel(_sweep_label(column))
    ax.set_ylabel("probability density (1/L)" if density else "fibers")
    return artists


# ----------------------------------------------------------------------------------------------
# Sweep plots (Figs. 5 and 6): tables of fiberrs.sweep runs
# ----------------------------------------------------------------------------------------------

#: Axis labels of sweep parameters and table columns (matplotlib mathtext: no TeX needed).
SWEEP_LABELS = {
    "K": r"$\mathcal{K}$",
    "xi": r"$\xi$",
    "Be": r"$Be$",
    "Dx_over_L": r"$D_x/L$",
    "Dy_over_L": r"$D_y/L$",
    "shift_delta_x": r"$\delta x/L$",
    "delta_x": r"$\Delta x/L$",
    "shift_theta0": r"$\theta_0$ (rad)",
    "trapping_probability": "trapping probability",
}


def _sweep_label(key: str) -> str:
    return SWEEP_LABELS.get(key, key)


def plot_phase_diagram(
    data: Any,
    x: str = "K",
    y: str = "xi",
    value: str = "shift_delta_x",
    *,
    where: dict[str, Any] | None = None,
    ax: Axes | None = None,
    cmap: str = "viridis",
    trapped_color: str = "purple",
    size: float = 60.0,
    colorbar: bool = True,
) -> dict[str, Any]:
    """The phase diagram of Fig. 5: the lateral shift ``value`` (δx/L) at each ``(x, y)``,
    trapped runs in ``trapped_color``, other outcomes (failed, undecided, no contact) as grey
    crosses.

    ``data`` is a :class:`~fiberrs.sweep.SweepResult`, its table or its Dataset; ``where``
    selects a slice (e.g. ``{"Be": 100}``; each ``(x, y)`` must then hold one run). Returns the
    artists: ``{"gliding", "trapped", "other"}`` (``PathCollection``) and ``"colorbar"`` (or
    ``None``).
    """
    df = select_rows(as_table(data), where)
    if df.duplicated([x, y]).any():
        raise ValueError(
            f"several runs share an ({x}, {y}) point: select one slice with where={{...}}"
        )
    ax = _axes(ax, (6.0, 4.5))
    xs, ys = numeric_column(df[x]), numeric_column(df[y])
    outcome = df["outcome"].to_numpy(dtype=object) if "outcome" in df else np.full(len(df), None)
    status = df["status"].to_numpy(dtype=object)
    vals = numeric_column(df[value])
    ok = status == "completed"
    trapped = ok & (outcome == "trapped")
    gliding = ok & ~trapped & np.isfinite(vals) & (outcome == "glided")
    other = ~(trapped | gliding)
    art: dict[str, Any] = {}
    art["gliding"] = ax.scatter(
        xs[gliding], ys[gliding], c=vals[gliding], cmap=cmap, s=size, label="glided"
    )
    art["trapped"] = ax.scatter(
        xs[trapped], ys[trapped], color=trapped_color, s=size, marker="s", label="trapped"
    )
    art["other"] = ax.scatter(
        xs[other], ys[other], color="0.6", s=size * 0.6, marker="x", label="other"
    )
    art["colorbar"] = None
    if colorbar and gliding.any():
        art["colorbar"] = ax.figure.colorbar(art["gliding"], ax=ax, label=_sweep_label(value))
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    if where:
        ax.set_title(", ".join(f"{_sweep_label(k)} = {v:g}" for k, v in where.items()))
    return art


def plot_trapping_map(
    data: Any,
    x: str = "K",
    y: str = "Be",
    *,
    where: dict[str, Any] | None = None,
    ax: Axes | None = None,
    cmap: str = "Purples",
    annotate: bool = True,
    colorbar: bool = True,
    interval: bool = False,
    confidence: float = 0.95,
) -> dict[str, Any]:
    """The trapping map of Fig. 6: for each ``(x, y)`` cell (default obstacle shape K and Be),
    the fraction of runs (over the other parameters, e.g. the offsets ``D_x/L``) that end
    trapped, annotated with the number of trapping events ``TE``
    (:func:`fiberrs.sweep.trapping_counts`). Returns the artists
    ``{"mesh": QuadMesh, "texts": [Text], "colorbar": Colorbar or None}``.

    ``interval=True`` annotates each cell instead with the trapping probability and its Wilson
    interval at ``confidence`` (:func:`fiberrs.analysis.ensemble.proportion_interval`),
    ``p [low, high] (n)``: the map of an ensemble of stochastic runs per cell (e.g. the seeds
    of a sweep at ``kT > 0``), where a deterministic map (``kT = 0``) has ``0/1`` per run.

    The trapped shapes themselves (the paper's centre-line PDFs) are in the trajectories:
    :meth:`~fiberrs.sweep.SweepResult.load` a row's run file.
    """
    counts = trapping_counts(data, x, y, where=where)
    xv = sorted(counts[x].unique())
    yv = sorted(counts[y].unique())
    grid = np.full((len(yv), len(xv)), np.nan)
    label = np.full((len(yv), len(xv)), "", dtype=object)
    for _, row in counts.iterrows():
        i, j = yv.index(row[y]), xv.index(row[x])
        grid[i, j] = row["trapping_probability"]
        label[i, j] = f"TE = {int(row['n_trapped'])}"
        if interval:
            p = proportion_interval(
                int(row["n_trapped"]), int(row["n_runs"]), confidence=confidence
            )
            label[i, j] = f"{p.estimate:.2f}\n[{p.low:.2f}, {p.high:.2f}]\n({p.trials})"
    ax = _axes(ax, (6.0, 4.5))
    mesh = ax.pcolormesh(
        np.arange(len(xv) + 1) - 0.5,
        np.arange(len(yv) + 1) - 0.5,
        np.ma.masked_invalid(grid),
        cmap=cmap,
        vmin=0.0,
        vmax=1.0,
    )
    ax.set_xticks(range(len(xv)), [f"{v:g}" for v in xv])
    ax.set_yticks(range(len(yv)), [f"{v:g}" for v in yv])
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    texts = []
    if annotate:
        for i in range(len(yv)):
            for j in range(len(xv)):
                if np.isfinite(grid[i, j]):
                    color = "white" if grid[i, j] > 0.5 else "black"
                    texts.append(
                        ax.text(
                            j,
                            i,
                            label[i, j],
                            ha="center",
                            va="center",
                            color=color,
                            fontsize=8,
                        )
                    )
    cb = None
    if colorbar:
        cb = ax.figure.colorbar(mesh, ax=ax, label=_sweep_label("trapping_probability"))
    return {"mesh": mesh, "texts": texts, "colorbar": cb}


# ----------------------------------------------------------------------------------------------
# Ensembles of stochastic runs (fiberrs.analysis.ensemble)
# ----------------------------------------------------------------------------------------------


def plot_trapping_maps(
    data: Any,
    x: str = "K",
    y: str = "Be",
    by: str = "kT",
    *,
    where: dict[str, Any] | None = None,
    confidence: float = 0.95,
    figsize: tuple[float, float] | None = None,
) -> dict[Any, dict[str, Any]]:
    """A deterministic trapping map becoming a probability map: one :func:`plot_trapping_map`
    per value of ``by`` (default ``kT``), side by side in a new figure, each cell annotated
    with ``P(trap) [low, high] (n)`` (``interval=True``, Wilson at ``confidence``). At
    ``kT = 0`` a cell holds the deterministic runs of its other parameters; at ``kT > 0`` also
    the seeds of each, so the 0/1 of a run becomes a probability with its interval.

    ``data``: a sweep's :class:`~fiberrs.sweep.SweepResult`, its table or Dataset, with a
    column ``by``; ``where`` selects rows first. Returns ``{value: artists}`` in increasing
    order of ``by`` (the artists of :func:`plot_trapping_map`); the figure is
    ``artists["mesh"].axes.figure``.
    """
    df = select_rows(as_table(data), where)
    if by not in df:
        raise ConfigError(record("by", "must name a column of the table", by))
    values = sorted(df[by].dropna().unique())
    if not values:
        raise ConfigError(record("data", f"has no rows with a value of {by}", len(df)))
    FigureCanvasAgg = import_optional("matplotlib.backends.backend_agg").FigureCanvasAgg
    Figure = import_optional("matplotlib.figure").Figure

    fig = Figure(figsize=figsize or (4.5 * len(values), 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(values), squeeze=False)[0]
    out: dict[Any, dict[str, Any]] = {}
    for ax, v in zip(axes, values, strict=True):
        out[v] = plot_trapping_map(
            select_rows(df, {by: v}),
            x,
            y,
            ax=ax,
            interval=True,
            confidence=confidence,
            colorbar=v == values[-1],
        )
        ax.set_title(f"{_sweep_label(by)} = {v:g}")
    return out


def plot_survival(
    curves: SurvivalCurve | Sequence[SurvivalCurve] | Mapping[str, SurvivalCurve],
    ax: Axes | None = None,
    *,
    labels: Sequence[str] | None = None,
    band: bool = True,
    censored: bool = True,
    xlabel: str = "t (T)",
) -> list[Artist]:
    """Kaplan–Meier survival curves ``S(t)`` (:func:`fiberrs.analysis.ensemble.kaplan_meier`)
    as steps, each with its pointwise confidence band shaded (``band``) and its censored times
    marked ``+`` on the curve (``censored``).

    ``curves``: one curve, a list (labelled by ``labels``) or a dict ``{label: curve}``. The
    curve starts at ``S = 1`` at ``t = 0`` and ends at its largest duration ``t_max``. Returns
    per curve its line, then its band (``PolyCollection``) and its censoring marks when drawn,
    then the legend (when labelled).
    """
    if isinstance(curves, SurvivalCurve):
        items, names = [curves], list(labels) if labels is not None else [""]
    elif isinstance(curves, Mapping):
        if labels is not None:
            raise ConfigError(record("labels", "must be omitted when curves is a dict (its keys)"))
        items, names = list(curves.values()), [str(k) for k in curves]
    else:
        items = list(curves)
        names = [str(i) for i in range(len(items))] if labels is None else [str(v) for v in labels]
    if not items or not all(isinstance(c, SurvivalCurve) for c in items):
        raise ConfigError(
            record("curves", "must be a SurvivalCurve, or a list or dict of them", curves)
        )
    if len(names) != len(items):
        raise ConfigError(record("labels", f"must hold one label per curve ({len(items)})", labels))
    ax = _axes(ax, (6.0, 4.0))
    artists: list[Artist] = []
    for i, (c, name) in enumerate(zip(items, names, strict=True)):
        color = FIBER_COLORS[i % len(FIBER_COLORS)]
        t = np.concatenate([[0.0], c.time, [c.t_max]])
        s = np.concatenate([[1.0], c.survival, [c.survival[-1] if c.time.size else 1.0]])
        (line,) = ax.step(t, s, where="post", color=color, label=name or None)
        artists.append(line)
        if band:
            lo = np.concatenate([[1.0], c.low, [c.low[-1] if c.time.size else 1.0]])
            hi = np.concatenate([[1.0], c.high, [c.high[-1] if c.time.size else 1.0]])
            artists.append(ax.fill_between(t, lo, hi, step="post", color=color, alpha=0.2))
        if censored and c.censored_times.size:
            artists.append(
                ax.scatter(
                    c.censored_times, c.at(c.censored_times), marker="+", color=color, zorder=3
                )
            )
    if any(names):
        artists.append(ax.legend(fontsize="small"))
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("survival S(t)")
    return artists


def plot_shift_distribution(
    data: Any,
    by: str | None = None,
    ax: Axes | None = None,
    *,
    bins: int | Sequence[float] = 20,
    confidence: float = 0.95,
    density: bool = False,
) -> list[Artist]:
    """The distribution of the lateral shift ``delta x`` (``L``) over an ensemble of runs
    that glided (:func:`fiberrs.analysis.ensemble.shift_values`), as histograms
    (:func:`plot_shift_histogram`), each with its mean (dashed line) and the mean's Student-t
    interval at ``confidence`` shaded (:func:`fiberrs.analysis.ensemble.mean_interval`; drawn
    when it has at least two shifts).

    ``data``: a run table (a sweep's :class:`~fiberrs.sweep.SweepResult` or its table,
    :func:`fiberrs.analysis.ensemble.run_table`); ``by``: a column whose values split it into
    ensembles, one histogram each (e.g. ``"kT"``). Returns the histograms' artists, then per
    ensemble its mean line and interval span.
    """
    df = as_table(data)
    if by is not None and by not in df:
        raise ConfigError(record("by", "must name a column of the table", by))
    groups = {"": df} if by is None else {f"{by} = {k}": g for k, g in df.groupby(by, sort=True)}
    tables = {}
    pd = import_optional("pandas")
    for name, g in groups.items():
        tables[name] = pd.DataFrame({"shift_delta_x": shift_values(g)})
    hist_data: Any = tables if by is not None else tables[""]
    ax = _axes(ax, (6.0, 4.0))
    artists = plot_shift_histogram(hist_data, ax, bins, column="shift_delta_x", density=density)
    for i, tab in enumerate(tables.values()):
        v = tab["shift_delta_x"].to_numpy(dtype=float)
        if v.size < 2:
            continue
        m = mean_interval(v, confidence=confidence)
        color = FIBER_COLORS[i % len(FIBER_COLORS)]
        artists.append(ax.axvline(m.mean, color=color, linestyle="--"))
        artists.append(ax.axvspan(m.low, m.high, color=color, alpha=0.15))
    ax.set_ylabel("probability density (1/L)" if density else "runs")
    return artists


__all__ += [
    "plot_phase_diagram",
    "plot_shift_distribution",
    "plot_survival",
    "plot_trapping_map",
    "plot_trapping_maps",
]
