"""Movies of a run (MP4 through ffmpeg, GIF through Pillow) and multi-panel figures.

Frames are drawn with matplotlib on an Agg canvas (no pyplot, no GUI, no LaTeX) and encoded with
matplotlib's animation writers: ``FFMpegWriter`` with the ``ffmpeg`` binary of
``imageio-ffmpeg`` (or one on ``PATH``) for ``.mp4``, ``PillowWriter`` for ``.gif``; when no
ffmpeg exists an ``.mp4`` request falls back to a GIF next to it (with a warning). Lengths in
``L`` and times in ``T`` for a Case.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._dependencies import import_optional
from ..analysis.collective import fiber_table
from ..analysis.observables import cached_contacts, center_of_mass, fiber_slice, n_fibers
from ..model.errors import ConfigError, record
from ..run.runfile import load
from . import plotting
from .plotting import FIBER_COLORS, OUTCOME_COLORS, plot_obstacles

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..run.simulation import Result

log = logging.getLogger("fiberrs")

__all__ = ["PLOT_KINDS", "ffmpeg_path", "make_movie", "plot_figure"]

#: ``fiberrs plot --kind`` names and the fiberrs.plotting function each uses.
PLOT_KINDS = {
    "trajectory": "plot_trajectory",
    "chrono": "plot_chronophotography",
    "velocity": "plot_velocity",
    "tilt": "plot_tilt",
    "flow": "plot_flow",
    "suspension": "plot_suspension",
}

#: Above this many fibers a movie colours fibers by outcome by default (per-fiber colours of
#: :data:`fiberrs.plotting.FIBER_COLORS` would repeat).
MAX_FIBER_COLORED = 9

#: Fiber beads of a movie are outlined in black up to this many (beyond, the outline would hide
#: the colours: they are outlined in their own colour).
MAX_OUTLINED_BEADS = 400


def ffmpeg_path() -> str | None:
    """The ffmpeg executable: imageio-ffmpeg's, else one on ``PATH``, else ``None``."""
    try:
        imageio_ffmpeg = import_optional("imageio_ffmpeg")

        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError, OSError):
        return shutil.which("ffmpeg")


def _new_figure(figsize: tuple[float, float]) -> Figure:
    FigureCanvasAgg = import_optional("matplotlib.backends.backend_agg").FigureCanvasAgg
    Figure = import_optional("matplotlib.figure").Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _title(res: Result) -> str:
    case = res.case
    name = type(case).__name__
    if name == "Case":
        c: Any = case
        return (
            f"N_F={c.n_beads}, Be={c.Be:g}, xi={c.xi:g}, K={c.K:g}, "
            f"D=({c.Dx_over_L:g}, {c.Dy_over_L:g}) L"
        )
    n_fib = max(1, len(res.fiber_offsets) - 1)
    return f"scene: {n_fib} fiber(s), {res.obstacle_radii.size} obstacle beads"


def plot_figure(res: Result, kinds: str | list[str] = "chrono", title: str | None = None) -> Figure:
    """A figure with one panel per plot kind (:data:`PLOT_KINDS`), side by side (2x2 for four).
    Returns the matplotlib ``Figure`` (Agg canvas); save it with ``fig.savefig(path)``.

    Any number of fibers: the obstacle contacts are computed once for all panels
    (:func:`fiberrs.analysis.cached_contacts`); beyond
    :data:`fiberrs.plotting.MAX_LEGEND_FIBERS` fibers the panels have no per-fiber legend, and
    ``"suspension"`` draws the last frame coloured by outcome (:func:`~fiberrs.plotting.
    plot_suspension`)."""
    ks = [kinds] if isinstance(kinds, str) else list(kinds)
    for k in ks:
        if k not in PLOT_KINDS:
            raise ValueError(f"kind: must be one of {', '.join(PLOT_KINDS)}, got {k!r}")
    if res.n_frames < 1:
        raise ValueError("the run has no frames to plot")
    n = len(ks)
    rows, cols = (2, 2) if n == 4 else (1, n)
    fig = _new_figure((5.5 * cols, 4.6 * rows))
    with cached_contacts(res):
        for i, k in enumerate(ks):
            ax = fig.add_subplot(rows, cols, i + 1)
            getattr(plotting, PLOT_KINDS[k])(res, ax=ax)
            ax.set_title(k)
    status = "" if res.status == "completed" else f" [{res.status}]"
    fig.suptitle((title or _title(res)) + status, fontsize=10)
    fig.tight_layout()
    return fig


def make_movie(
    res: Result | str | Path,
    output: str | Path,
    *,
    fps: int = 20,
    dpi: int = 100,
    max_frames: int = 300,
    trail: bool = True,
    figsize: tuple[float, float] | None = None,
    color_by: str | None = None,
) -> Path:
    """Write a movie of the fiber(s) settling past the obstacle(s) and return its path.

    ``res`` is a :class:`~fiberrs.Result` or a run file. ``output`` ending in ``.gif`` uses
    Pillow; anything else (``.mp4``) uses ffmpeg, or falls back to ``output.with_suffix('.gif')``
    when ffmpeg is missing. At most ``max_frames`` frames (evenly subsampled) at ``fps``; beads
    are drawn to scale; ``trail`` draws each fiber's centre-of-mass path so far; ``figsize``
    (inches) defaults to the aspect ratio of the region the fibers visit.

    ``color_by``: ``"fiber"`` gives each fiber its own colour
    (:data:`fiberrs.plotting.FIBER_COLORS`); ``"outcome"`` colours each fiber by its outcome at
    the end of the run (:func:`fiberrs.analysis.classify`,
    :data:`fiberrs.plotting.OUTCOME_COLORS`, with a legend of the counts); ``None`` (default)
    is ``"fiber"`` up to :data:`MAX_FIBER_COLORED` fibers and ``"outcome"`` beyond (a
    suspension).
    """
    animation = import_optional("matplotlib.animation")
    EllipseCollection = import_optional("matplotlib.collections").EllipseCollection
    Line2D = import_optional("matplotlib.lines").Line2D

    if not isinstance(res, (str, Path)):
        result = res
    else:
        result = load(res)
    out = Path(output)
    if result.n_frames < 1:
        raise ValueError("the run has no frames to animate")
    if int(fps) < 1 or int(max_frames) < 1:
        raise ValueError("fps and max_frames must be >= 1")
    if color_by not in (None, "fiber", "outcome"):
        raise ConfigError(record("color_by", 'must be "fiber", "outcome" or None', color_by))
    if out.suffix.lower() == ".gif":
        writer: Any = animation.PillowWriter(fps=int(fps))
    else:
        exe = ffmpeg_path()
        if exe is None:
            out = out.with_suffix(".gif")
            log.warning("ffmpeg not found (pip install 'fiberrs[movie]'); writing %s instead", out)
            writer = animation.PillowWriter(fps=int(fps))
        else:
            matplotlib = import_optional("matplotlib")

            matplotlib.rcParams["animation.ffmpeg_path"] = exe
            writer = animation.FFMpegWriter(
                fps=int(fps), codec="libx264", extra_args=["-pix_fmt", "yuv420p"]
            )

    t = np.asarray(result.times, dtype=float)
    r = np.asarray(result.positions, dtype=float)
    idx = np.unique(np.round(np.linspace(0, t.size - 1, min(int(max_frames), t.size))).astype(int))
    fibers: list[int | None] = [None] if n_fibers(result) == 1 else list(range(n_fibers(result)))
    outcomes: list[str] = []
    if color_by == "outcome" or (color_by is None and len(fibers) > MAX_FIBER_COLORED):
        try:
            outcomes = [str(o) for o in fiber_table(result)["outcome"]]
        except ValueError as exc:
            if color_by == "outcome":
                raise
            log.warning("movie: fibers coloured one by one (no outcomes: %s)", exc)
    if outcomes:
        colors = [OUTCOME_COLORS[o] for o in outcomes]
    else:
        colors = [FIBER_COLORS[i % len(FIBER_COLORS)] for i in range(len(fibers))]
    coms = [center_of_mass(result, f) for f in fibers]
    bead_color = np.empty(r.shape[1], dtype=object)
    for f, c in zip(fibers, colors, strict=True):
        bead_color[fiber_slice(result, f)] = c
    radii = np.asarray(result.fiber_radii, dtype=float).reshape(-1)
    if radii.size != r.shape[1]:
        radii = np.full(r.shape[1], float(result.fiber_radius))

    unit = " T" if type(result.case).__name__ == "Case" else ""
    opos = np.asarray(result.obstacle_positions, dtype=float).reshape(-1, 3)
    pts = np.vstack([r[:, :, :2].reshape(-1, 2), opos[:, :2]])
    pad = 0.1
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    if figsize is None:  # fit the frame to the region the fibers visit
        aspect = float((hi[0] - lo[0]) / max(hi[1] - lo[1], 1e-12))
        figsize = (float(np.clip(5.5 * aspect, 3.0, 11.0)) + 1.2, 6.0)
    # libx264 needs even pixel sizes
    figsize = tuple(max(2, round(x * dpi / 2)) * 2 / dpi for x in figsize)  # type: ignore[assignment]
    fig = _new_figure(figsize)
    ax = fig.add_subplot(1, 1, 1)
    plot_obstacles(result, ax)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    beads = EllipseCollection(
        2 * radii,
        2 * radii,
        np.zeros_like(radii),
        units="xy",
        offsets=r[0, :, :2],
        offset_transform=ax.transData,
        facecolor=list(bead_color),
        # thin black outlines would hide the colours of many small beads
        edgecolor="black" if r.shape[1] <= MAX_OUTLINED_BEADS else "face",
        linewidth=0.3,
    )
    ax.add_collection(beads)
    trails = [ax.plot([], [], color=c, linewidth=0.8, linestyle="--")[0] for c in colors]
    if outcomes:
        handles = [
            Line2D([], [], color=c, linewidth=3, label=f"{o} ({outcomes.count(o)})")
            for o, c in OUTCOME_COLORS.items()
            if o in outcomes
        ]
        ax.legend(handles=handles, fontsize="small", loc="lower right")
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", ha="left")
    ax.set_title(_title(result), fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(out), dpi):
        for k in idx:
            beads.set_offsets(r[k, :, :2])
            if trail:
                for line, com in zip(trails, coms, strict=True):
                    line.set_data(com[: k + 1, 0], com[: k + 1, 1])
            label.set_text(f"t = {t[k]:.2f}{unit}")
            writer.grab_frame()
    return out
