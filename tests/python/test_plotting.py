"""Smoke and structure tests of fiberrs.plotting with a synthetic result (Agg only)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from fiberrs.geometry import conformal_obstacle, sorting_lattice
from fiberrs.plotting import (
    plot_chronophotography,
    plot_obstacles,
    plot_tilt,
    plot_trajectory,
    plot_velocity,
)
from fiberrs.theory import li2013_tilt, li2013_trajectory
from support import FakeResult

N = 31
A = 1 / (2 * N)


@pytest.fixture(scope="module")
def result() -> FakeResult:
    """Rigid rod resting on a K = 0.6 obstacle for 1 T, then following Li's trajectory."""
    obs = conformal_obstacle(0.6, 0.5, 2 * A, ds_over_C=0.02, n_rings=3)
    t = np.linspace(0.0, 20.0, 201)
    traj = li2013_trajectory(N, 100.0, 0.38, t, x0=0.35, y0=0.0)
    s = (np.arange(N) - (N - 1) / 2) / N
    frames = []
    for x, y, th in zip(*traj, strict=True):
        tan = np.array([math.sin(th), -math.cos(th), 0.0])
        frames.append(np.array([x, y, 0.0]) + s[:, None] * tan)
    rest = [frames[0]] * 10
    times = np.concatenate([np.linspace(-1.0, -0.1, 10), t])
    return FakeResult(times, np.stack(rest + frames), obs.positions, obs.radii, A)


def _save(artists: list, path: Path) -> None:
    assert artists, "no artists returned"
    fig = artists[0].axes.figure if hasattr(artists[0], "axes") else artists[0].figure
    fig.savefig(path, dpi=60)
    assert path.stat().st_size > 1024


def test_plot_obstacles(tmp_path: Path) -> None:
    obs = conformal_obstacle(-0.6, 1.0, 0.02, touching=True, n_rings=3)
    arts = plot_obstacles(obs)
    coll = arts[0]
    # plane cross-section: only the central ring (|z| < a_O) is drawn, at full radius
    assert len(coll.get_paths()) == obs.n_per_slice
    assert arts[0].axes.get_aspect() == 1.0
    _save(arts, tmp_path / "obstacle.png")
    all_beads = plot_obstacles(obs, plane_only=False)
    assert len(all_beads[0].get_paths()) == obs.n_beads
    lattice = plot_obstacles(sorting_lattice(1.0, 0.01))
    assert len(lattice[0].get_paths()) == 5 * 50
    _save(lattice, tmp_path / "lattice.png")


def test_plot_trajectory(result: FakeResult, tmp_path: Path) -> None:
    arts = plot_trajectory(result)
    ax = arts[0].axes
    line = next(a for a in arts if hasattr(a, "get_xdata") and len(a.get_xdata()) > 2)
    np.testing.assert_allclose(line.get_xdata(), result.positions.mean(axis=1)[:, 0])
    assert ax.get_xlabel() == "x / L"
    _save(arts, tmp_path / "trajectory.png")


def test_plot_chronophotography(result: FakeResult, tmp_path: Path) -> None:
    arts = plot_chronophotography(result, n_shapes=9)
    fig = arts[0].axes.figure
    assert len(fig.axes) == 2  # main axes + colour bar
    lc = arts[-2]
    assert len(lc.get_segments()) == 9
    assert lc.get_array()[0] == pytest.approx(result.times[0])
    assert lc.get_array()[-1] == pytest.approx(result.times[-1])
    _save(arts, tmp_path / "chrono.png")
    every = plot_chronophotography(result, every=50, colorbar=False)
    assert len(every[-1].get_segments()) == len(range(0, result.times.size, 50))
    with pytest.raises(ValueError, match="every"):
        plot_chronophotography(result, every=0)


def test_plot_velocity_and_tilt_into_given_axes(result: FakeResult, tmp_path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    v = plot_velocity(result, ax=ax1)
    th = plot_tilt(result, ax=ax2)
    assert all(a.axes is ax1 for a in v) and all(a.axes is ax2 for a in th)
    line = next(a for a in th if hasattr(a, "get_ydata") and len(a.get_ydata()) > 2)
    assert float(line.get_ydata()[-1]) == pytest.approx(float(li2013_tilt(N, 100.0, 0.38, 20.0)))
    assert float(np.max(line.get_ydata())) <= math.pi / 2
    vline = next(a for a in v if hasattr(a, "get_ydata") and len(a.get_ydata()) > 2)
    assert float(vline.get_ydata()[0]) == pytest.approx(0.0, abs=1e-9)  # at rest before t = 0
    assert ax1.get_xlabel() == "t / T"
    fig.savefig(tmp_path / "vt.png", dpi=60)
    assert (tmp_path / "vt.png").stat().st_size > 1024
    _save(plot_velocity(result), tmp_path / "v.png")
    _save(plot_tilt(result), tmp_path / "t.png")


def test_import_is_lazy_and_pyplot_free(tmp_path: Path) -> None:
    code = (
        "import sys; import fiberrs.plotting, fiberrs.analysis, fiberrs.geometry, fiberrs.theory;"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported eagerly'"
    )
    # The installed fiberrs (the wheel under test), from an empty directory (the shared temp
    # directory may hold a file that shadows a standard module, e.g. numbers.py).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tmp_path)


def test_no_pyplot_figure_created(result: FakeResult) -> None:
    plot_trajectory(result)
    assert (
        "matplotlib.pyplot" not in sys.modules
        or not __import__("matplotlib.pyplot").pyplot.get_fignums()
    )


@pytest.fixture(scope="module")
def two_fibers(result: FakeResult) -> FakeResult:
    """The gliding rod of ``result`` and a 12-bead rod (a = 1/24) falling 2 L to its left."""
    m, a1 = 12, 1 / 24
    s1 = (np.arange(m) - (m - 1) / 2) / m
    t = result.times
    other = np.stack([np.column_stack([s1 - 2.0, -0.3 * (tk - t[0]) + 0 * s1, 0 * s1]) for tk in t])
    pos = np.concatenate([result.positions, other], axis=1)
    radii = np.concatenate([np.full(N, A), np.full(m, a1)])
    fibers = [SimpleNamespace(n_beads=N, radius=A, weight=1.0)]
    fibers.append(SimpleNamespace(n_beads=m, radius=a1, weight=1.0))
    return FakeResult(
        t, pos, result.obstacle_positions, result.obstacle_radii, A,
        fiber_offsets=[0, N, N + m], fiber_radii=radii,
        case=SimpleNamespace(fibers=fibers, viscosity=1.0),
    )  # fmt: skip


def _lines(artists: list) -> list:
    return [a for a in artists if hasattr(a, "get_xdata") and len(a.get_xdata()) > 2]


def _legend_texts(ax: Any) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None, "several fibers need a legend"
    return [t.get_text() for t in legend.get_texts()]


def test_several_fibers_each_its_own_line(two_fibers: FakeResult, tmp_path: Path) -> None:
    from fiberrs.rigid import rigid_settling_speed

    res = two_fibers
    com = [res.positions[:, :N].mean(axis=1), res.positions[:, N:].mean(axis=1)]
    arts = plot_trajectory(res)
    lines = _lines(arts)
    assert len(lines) == 2
    for line, c in zip(lines, com, strict=True):
        np.testing.assert_allclose(line.get_xdata(), c[:, 0])
        np.testing.assert_allclose(line.get_ydata(), c[:, 1])
    assert _legend_texts(arts[0].axes) == ["fiber 0", "fiber 1"]
    _save(arts, tmp_path / "trajectory2.png")

    chrono = plot_chronophotography(res, n_shapes=5)
    collections = [a for a in chrono if hasattr(a, "get_segments")]
    assert len(collections) == 2  # one per fiber, each with one polyline per frame
    assert [len(seg) for seg in collections[0].get_segments()] == [N] * 5
    assert [len(seg) for seg in collections[1].get_segments()] == [12] * 5
    np.testing.assert_allclose(collections[1].get_segments()[-1], res.positions[-1, N:, :2])
    assert _legend_texts(chrono[0].axes) == ["fiber 0", "fiber 1"]
    _save(chrono, tmp_path / "chrono2.png")

    vel = _lines(plot_velocity(res, label="v"))
    assert len(vel) == 2
    v1 = rigid_settling_speed(12, radius=1 / 24)  # fiber 1's own V_perp
    np.testing.assert_allclose(vel[1].get_ydata(), 0.3 / v1, rtol=1e-9)
    assert _legend_texts(vel[0].axes) == ["v, fiber 0", "v, fiber 1"]
    tilt = _lines(plot_tilt(res))
    np.testing.assert_allclose(tilt[1].get_ydata(), math.pi / 2, atol=1e-12)
    np.testing.assert_allclose(tilt[0].get_ydata()[-1], li2013_tilt(N, 100.0, 0.38, 20.0))
    with pytest.raises(ValueError, match="color: must be one colour or 2"):
        plot_tilt(res, color=["red", "green", "blue"])


def test_movie_of_several_fibers(two_fibers: FakeResult, tmp_path: Path) -> None:
    from fiberrs.movie import make_movie
    from fiberrs.plotting import FIBER_COLORS
    from matplotlib.colors import to_rgba

    out = make_movie(two_fibers, tmp_path / "two.gif", max_frames=3, dpi=100)
    assert out.stat().st_size > 1000
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == 3
        im.seek(2)
        rgb = np.asarray(im.convert("RGB")).reshape(-1, 3)
    for c in FIBER_COLORS[:2]:  # both fibers' bead colours are in the last frame
        want = np.round(np.asarray(to_rgba(c)[:3]) * 255)
        assert np.min(np.abs(rgb - want).sum(axis=1)) <= 24, c
