"""Analysis and plots of runs in a periodic cell (:mod:`fiberrs.analysis.periodic`, the cell
plots of :mod:`fiberrs.viz.plotting`; issue 31 item 3).

Every trajectory here is synthetic and unwrapped, built with a known answer: a fiber that bumps
by exactly the posts' shift per row, one that zigzags (a sawtooth that jumps back by one
spacing every ``1/epsilon`` rows), one in between, in the DLD cell of SPEC §12.1 and in a
triclinic cell driven along a slanted direction. The answers are exact up to rounding, so the
tolerances are a few hundred ulps of the lengths involved (``1e-12`` relative).
"""

from __future__ import annotations

import doctest
import types
from pathlib import Path
from typing import Any

import fiberrs
import numpy as np
import pytest
from fiberrs import analysis
from fiberrs.analysis import periodic
from fiberrs.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
RTOL = 1e-12

LAM, EPS = 2.0, 0.1
DLD = fiberrs.Cell.dld(spacing=LAM, row_shift=EPS, depth=1.5)

#: A triclinic cell: no two lattice vectors orthogonal, L_3 with an in-plane component.
TRICLINIC = fiberrs.Cell([[1.7, 0.2, 0.1], [0.45, 1.3, -0.2], [0.3, -0.25, 1.1]])
#: A drive that is not along an axis.
SLANT = np.array([0.3, -1.0, 0.15])


def _rows_path(start: Any, rows: Any, per_row: Any, wobble: float = 0.0) -> np.ndarray:
    """``start + k * per_row`` at the (possibly fractional) rows ``k``, plus a wobble along
    ``x`` that vanishes at every whole row."""
    k = np.asarray(rows, dtype=float)[:, None]
    path = np.asarray(start, dtype=float) + k * np.asarray(per_row, dtype=float)
    path[:, 0] += wobble * np.sin(2 * np.pi * k[:, 0])
    return path


def _dld_paths(n_rows: int = 20, per_frame: int = 4) -> dict[str, np.ndarray]:
    """Bump, zigzag and half-bump (mixed) centre-of-mass paths in :data:`DLD`."""
    k = np.arange(n_rows * per_frame + 1) / per_frame
    down = np.array([0.0, -LAM, 0.0])
    bump = _rows_path([0.3, 0.7, 0.2], k, down + [-EPS * LAM, 0.0, 0.0], wobble=0.15)
    # zigzag: follows the posts for 1/eps rows, then jumps back one spacing: no net motion
    zig = _rows_path([0.3, 0.7, 0.2], k, down)
    zig[:, 0] -= EPS * LAM * (k % round(1 / EPS))
    mixed = _rows_path([0.3, 0.7, 0.2], k, down + [-0.5 * EPS * LAM, 0.0, 0.0])
    return {"bump": bump, "zigzag": zig, "mixed": mixed}


def _result(paths: np.ndarray, times: np.ndarray, cell: Any, n_beads: int = 5) -> Any:
    """A result-like object: straight fibers of ``n_beads`` along ``x`` centred on the paths
    ``(T, F, 3)``, one post at the origin, and ``cell`` (``None`` in free space)."""
    offsets = np.arange(n_beads) - (n_beads - 1) / 2
    beads = paths[:, :, None, :] + 0.1 * offsets[None, None, :, None] * np.array([1.0, 0, 0])
    n_t, n_f = paths.shape[:2]
    return types.SimpleNamespace(
        times=times,
        positions=beads.reshape(n_t, n_f * n_beads, 3),
        fiber_offsets=[n_beads * f for f in range(n_f + 1)],
        obstacle_positions=np.zeros((1, 3)),
        obstacle_radii=np.array([0.4]),
        cell=cell,
    )


# ----------------------------------------------------------------------------------------------
# Lattice coordinates and wrapping
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cell", [DLD, TRICLINIC], ids=["dld", "triclinic"])
def test_fractional_coordinates_invert_the_lattice(cell: fiberrs.Cell) -> None:
    rng = np.random.default_rng(3)
    n = rng.integers(-4, 4, (7, 5, 3))
    s = n + rng.uniform(0.05, 0.95, n.shape)  # away from the faces: floor(s) = n exactly
    r = s @ cell.vectors  # r = s_1 L_1 + s_2 L_2 + s_3 L_3
    np.testing.assert_allclose(periodic.fractional_coordinates(r, cell), s, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(periodic.lattice_indices(r, cell), n)
    origin = np.array([0.5, -0.25, 0.125])
    np.testing.assert_array_equal(periodic.lattice_indices(r + origin, cell, origin=origin), n)


@pytest.mark.parametrize("cell", [DLD, TRICLINIC], ids=["dld", "triclinic"])
def test_wrap_positions_folds_by_lattice_vectors(cell: fiberrs.Cell) -> None:
    origin = np.array([-0.3, 0.2, 0.1])
    r = np.random.default_rng(4).uniform(-9, 9, (200, 3))
    w = periodic.wrap_positions(r, cell, origin=origin)
    f = periodic.fractional_coordinates(w - origin, cell)
    assert np.all(f > -1e-12) and np.all(f < 1 + 1e-12)
    n = periodic.fractional_coordinates(r - w, cell)  # integers: a lattice translation
    np.testing.assert_allclose(n, np.round(n), rtol=0, atol=1e-11)


def test_wrap_fibers_keeps_each_fiber_whole() -> None:
    paths = np.stack(list(_dld_paths().values()), axis=1)
    res = _result(paths, np.arange(paths.shape[0], dtype=float), DLD)
    w = periodic.wrap_fibers(res.positions, DLD, res.fiber_offsets)
    assert w.shape == res.positions.shape
    # each fiber is moved rigidly: bead separations unchanged
    per_fiber = (paths.shape[0], paths.shape[1], -1, 3)
    np.testing.assert_allclose(
        np.diff(w.reshape(per_fiber), axis=2),
        np.diff(res.positions.reshape(per_fiber), axis=2),
        atol=1e-12,
    )
    com = periodic.fiber_centers(w, res.fiber_offsets)
    f = periodic.fractional_coordinates(com, DLD)
    assert np.all(f > -1e-12) and np.all(f < 1 + 1e-12)
    # one frame works alone
    np.testing.assert_allclose(
        periodic.wrap_fibers(res.positions[5], DLD, res.fiber_offsets), w[5], atol=0
    )


def test_fiber_centers_of_arrays_and_of_a_result() -> None:
    paths = np.stack(list(_dld_paths().values()), axis=1)
    res = _result(paths, np.arange(paths.shape[0], dtype=float), DLD)
    np.testing.assert_allclose(periodic.fiber_centers(res), paths, rtol=0, atol=1e-13)
    one = periodic.fiber_centers(res.positions)  # no offsets: one fiber of all beads
    np.testing.assert_allclose(one[:, 0], paths.mean(axis=1), atol=1e-13)


# ----------------------------------------------------------------------------------------------
# Rows, cells and the DLD mode
# ----------------------------------------------------------------------------------------------


def test_row_geometry_of_the_dld_cell_follows_the_drive() -> None:
    down = periodic.row_geometry(DLD)  # along -y
    assert down.sign == -1
    np.testing.assert_allclose(down.row_vector, -DLD.vectors[1], atol=0)
    np.testing.assert_allclose(down.advance, [0.0, -LAM, 0.0], atol=1e-15)
    np.testing.assert_allclose(down.shift, [-EPS * LAM, 0.0, 0.0], atol=1e-15)
    assert down.shift_length == pytest.approx(EPS * LAM, rel=RTOL)
    np.testing.assert_allclose(down.lateral, [-1.0, 0.0, 0.0], atol=1e-15)
    up = periodic.row_geometry(DLD, drive=[0.0, 5.0, 0.0])  # any length: a direction
    assert up.sign == 1
    np.testing.assert_allclose(up.shift, [EPS * LAM, 0.0, 0.0], atol=1e-15)


def test_row_geometry_of_a_triclinic_cell() -> None:
    rows = periodic.row_geometry(TRICLINIC, drive=SLANT)
    d = SLANT / np.linalg.norm(SLANT)
    b = np.linalg.inv(TRICLINIC.vectors)  # columns: reciprocal vectors
    assert rows.reciprocal @ TRICLINIC.vectors[1] == pytest.approx(1.0, rel=RTOL)
    assert abs(rows.reciprocal @ TRICLINIC.vectors[0]) < 1e-14
    np.testing.assert_allclose(rows.reciprocal, b[:, 1], rtol=RTOL)
    assert rows.sign == int(np.sign(d @ b[:, 1]))
    # one row along the drive: straight motion p along d, lattice step R, shift in the row plane
    np.testing.assert_allclose(np.cross(rows.advance, d), 0.0, atol=1e-14)
    assert rows.advance @ rows.reciprocal == pytest.approx(rows.sign, rel=RTOL)
    np.testing.assert_allclose(rows.row_vector - rows.advance, rows.shift, atol=1e-14)
    assert abs(rows.shift @ rows.reciprocal) < 1e-14
    assert rows.shift_length == pytest.approx(np.linalg.norm(rows.shift), rel=RTOL)


def test_rows_and_cells_passed() -> None:
    p = _dld_paths(n_rows=20)
    paths = np.stack(list(p.values()), axis=1)
    np.testing.assert_allclose(periodic.rows_passed(paths, DLD), 20.0, rtol=RTOL)
    assert periodic.rows_passed(p["bump"], DLD).shape == ()
    # against the drive: negative
    assert periodic.rows_passed(p["bump"][::-1], DLD) == pytest.approx(-20.0, rel=RTOL)
    cells = periodic.cells_passed(paths, DLD)
    assert cells.dtype == np.int64 and cells.shape == (3, 3)
    # the bumping fiber follows -L_2 and stays in its column; the zigzagging one moves across
    # one column every 1/eps = 10 rows (x fixed while the lattice shears by -eps lambda per row)
    assert cells[0].tolist() == [0, -20, 0]
    assert cells[1].tolist() == [2, -20, 0]
    assert cells[2].tolist() == [1, -20, 0]


@pytest.mark.parametrize("mode", ["bump", "zigzag", "mixed"])
def test_dld_mode_of_synthetic_fibers(mode: str) -> None:
    path = _dld_paths()[mode]
    got = periodic.dld_mode(path, DLD)
    expected_ratio = {"bump": 1.0, "zigzag": 0.0, "mixed": 0.5}[mode]
    assert got.mode == mode
    assert got.rows == pytest.approx(20.0, rel=RTOL)
    assert got.shift == pytest.approx(EPS * LAM, rel=RTOL)
    assert got.ratio == pytest.approx(expected_ratio, abs=1e-12)
    assert got.lateral_per_row == pytest.approx(expected_ratio * EPS * LAM, abs=1e-12)
    per_row = periodic.displacement_per_row(path, DLD)
    np.testing.assert_allclose(
        per_row, [-expected_ratio * EPS * LAM, -LAM, 0.0], rtol=0, atol=1e-12
    )


def test_dld_modes_of_several_fibers_and_of_a_result() -> None:
    p = _dld_paths()
    paths = np.stack([p["bump"], p["zigzag"], p["mixed"]], axis=1)
    assert [m.mode for m in periodic.dld_modes(paths, DLD)] == ["bump", "zigzag", "mixed"]
    res = _result(paths, np.linspace(0.0, 8.0, paths.shape[0]), DLD)
    from_res = periodic.dld_modes(res)  # cell from res.cell
    assert [m.mode for m in from_res] == ["bump", "zigzag", "mixed"]
    np.testing.assert_allclose([m.ratio for m in from_res], [1.0, 0.0, 0.5], atol=1e-12)
    assert analysis.dld_modes is periodic.dld_modes


def test_dld_mode_thresholds() -> None:
    """``q = 0.7``: mixed by default, bump with ``bump_tol=0.35``; ``q = 0.15``: zigzag by
    default, mixed with ``zigzag_tol=0.1``."""
    down = np.array([0.0, -LAM, 0.0])
    q07 = _rows_path([0.0, 0.0, 0.0], np.arange(11), down + [-0.7 * EPS * LAM, 0, 0])
    q015 = _rows_path([0.0, 0.0, 0.0], np.arange(11), down + [-0.15 * EPS * LAM, 0, 0])
    assert periodic.dld_mode(q07, DLD).mode == "mixed"
    assert periodic.dld_mode(q07, DLD, bump_tol=0.35).mode == "bump"
    assert periodic.dld_mode(q015, DLD).mode == "zigzag"
    assert periodic.dld_mode(q015, DLD, zigzag_tol=0.1).mode == "mixed"
    against = _rows_path([0.0, 0.0, 0.0], np.arange(11), down + [EPS * LAM, 0, 0])
    assert periodic.dld_mode(against, DLD).mode == "mixed"  # q = -1: against the shift


@pytest.mark.parametrize("q", [1.0, 0.0, 0.5])
def test_dld_mode_in_a_triclinic_cell_with_a_slanted_drive(q: float) -> None:
    rows = periodic.row_geometry(TRICLINIC, drive=SLANT)
    path = _rows_path([0.2, -0.1, 0.3], np.arange(0, 12.25, 0.25), rows.advance + q * rows.shift)
    got = periodic.dld_mode(path, TRICLINIC, drive=SLANT)
    assert got.mode == {1.0: "bump", 0.0: "zigzag", 0.5: "mixed"}[q]
    assert got.rows == pytest.approx(12.0, rel=RTOL)
    assert got.ratio == pytest.approx(q, abs=1e-12)
    # a bumping fiber moves by whole lattice steps R per row: its cell index along L_1 and L_3
    # is unchanged
    if q == 1.0:
        np.testing.assert_allclose(
            periodic.displacement_per_row(path, TRICLINIC, drive=SLANT), rows.row_vector, atol=1e-12
        )


def test_displacement_per_cell_in_a_triclinic_cell() -> None:
    v = TRICLINIC.vectors
    step = 3.0 * v[0] - 2.0 * v[1] + 0.5 * v[2]
    path = np.array([[0.1, 0.2, 0.3], [0.1, 0.2, 0.3] + step])
    for axis, n in enumerate([3.0, 2.0, 0.5]):
        got = periodic.displacement_per_cell(path, TRICLINIC, axis=axis, min_cells=0.25)
        np.testing.assert_allclose(got, step / n, rtol=RTOL)
    with pytest.raises(ConfigError) as err:
        periodic.displacement_per_cell(path, TRICLINIC, axis=2)  # 0.5 cells < min_cells = 1
    assert err.value.keys() == ["min_cells"]


# ----------------------------------------------------------------------------------------------
# Mean velocities
# ----------------------------------------------------------------------------------------------


def test_mean_velocity_over_windows() -> None:
    t = np.linspace(0.0, 4.0, 9)
    u1, u2 = np.array([0.3, -1.2, 0.1]), np.array([-0.5, -0.4, 0.0])
    wiggle = 0.2 * np.sin(np.pi * t)[:, None] * np.array([1.0, 0.0, 0.0])  # zero at whole t
    paths = np.stack([t[:, None] * u1 + wiggle, 1.0 + t[:, None] * u2], axis=1)
    np.testing.assert_allclose(periodic.mean_velocity(paths, t), [u1, u2], rtol=RTOL, atol=1e-15)
    np.testing.assert_allclose(
        periodic.mean_velocity(paths[:, 0], t, t_start=1.0, t_end=3.0), u1, rtol=RTOL
    )
    # the window's frames are t = 1.5 ... 2.5: the wiggle (0.2 sin(pi t)) is -0.2 and 0.2 there
    got = periodic.mean_velocity(paths[:, 0], t, t_start=1.2, t_end=2.7)
    np.testing.assert_allclose(got, u1 + [0.4, 0.0, 0.0], rtol=RTOL)
    np.testing.assert_allclose(periodic.suspension_velocity(paths, t), (u1 + u2) / 2, rtol=RTOL)
    res = _result(paths, t, None)
    np.testing.assert_allclose(periodic.mean_velocity(res), [u1, u2], rtol=RTOL, atol=1e-15)
    np.testing.assert_allclose(periodic.suspension_velocity(res), (u1 + u2) / 2, rtol=RTOL)


# ----------------------------------------------------------------------------------------------
# Bad input: named
# ----------------------------------------------------------------------------------------------


def _keys(call: Any) -> list[str]:
    with pytest.raises(ConfigError) as err:
        call()
    return err.value.keys()


def test_too_few_rows_is_refused_naming_min_rows() -> None:
    short = _rows_path([0.0, 0.0, 0.0], [0.0, 1.0, 2.0], [-EPS * LAM, -LAM, 0.0])
    with pytest.raises(ConfigError) as err:
        periodic.dld_mode(short, DLD)
    assert err.value.keys() == ["min_rows"]
    assert "the fiber passed 2 rows" in str(err.value) and "min_rows = 3" in str(err.value)
    assert periodic.dld_mode(short, DLD, min_rows=2.0).mode == "bump"
    p = _dld_paths()
    paths = np.stack([p["bump"], np.repeat(p["bump"][:1], p["bump"].shape[0], axis=0)], axis=1)
    with pytest.raises(ConfigError, match="fiber 1 passed 0 rows") as err:
        periodic.dld_modes(paths, DLD)
    assert err.value.keys() == ["min_rows"]
    assert _keys(lambda: periodic.displacement_per_row(paths, DLD)) == ["min_rows"]
    assert _keys(lambda: periodic.dld_mode(short, DLD, min_rows=0.0)) == ["min_rows"]


def test_bad_input_is_named() -> None:
    good = _dld_paths()["bump"]
    t = np.arange(good.shape[0], dtype=float)
    nan = good.copy()
    nan[3, 1] = np.nan
    cases = {
        "paths": [
            lambda: periodic.rows_passed(good[:, :2], DLD),
            lambda: periodic.rows_passed(good[:1], DLD),
            lambda: periodic.rows_passed(nan, DLD),
            lambda: periodic.dld_modes(good, DLD),  # one path where several are expected
            lambda: periodic.suspension_velocity(good, t),
        ],
        "path": [lambda: periodic.dld_mode(np.stack([good, good], axis=1), DLD)],
        "points": [
            lambda: periodic.fractional_coordinates([1.0, 2.0], DLD),
            lambda: periodic.wrap_positions([np.inf, 0.0, 0.0], DLD),
        ],
        "positions": [
            lambda: periodic.fiber_centers(good, None),
            lambda: periodic.wrap_fibers(np.zeros((2, 3, 3, 3)), DLD),
        ],
        "cell": [
            lambda: periodic.rows_passed(good, None),  # type: ignore[arg-type]
            lambda: periodic.rows_passed(good, np.eye(2)),  # type: ignore[arg-type]
            lambda: periodic.result_cell(types.SimpleNamespace(cell=None)),
            lambda: periodic.dld_mode(good, fiberrs.Cell.box(1.0, 2.0, 1.0)),  # no row shift
        ],
        "drive": [
            lambda: periodic.row_geometry(DLD, drive=[0.0, 0.0, 0.0]),
            lambda: periodic.row_geometry(DLD, drive=[1.0, 0.0, 0.0]),  # along the rows
            lambda: periodic.row_geometry(DLD, drive=[np.nan, 1.0, 0.0]),
        ],
        "origin": [lambda: periodic.wrap_positions(good, DLD, origin=[0.0, 1.0])],
        "fiber_offsets": [
            lambda: periodic.fiber_centers(np.zeros((2, 4, 3)), [0, 2, 3]),
            lambda: periodic.wrap_fibers(np.zeros((4, 3)), DLD, [0, 3, 3, 4]),
        ],
        "axis": [lambda: periodic.displacement_per_cell(good, DLD, axis=3)],
        "bump_tol": [
            lambda: periodic.dld_mode(good, DLD, bump_tol=0.0),
            lambda: periodic.dld_mode(good, DLD, bump_tol=0.6, zigzag_tol=0.5),  # overlap
        ],
        "zigzag_tol": [lambda: periodic.dld_mode(good, DLD, zigzag_tol=1.0)],
        "times": [
            lambda: periodic.mean_velocity(good, t[::-1]),
            lambda: periodic.mean_velocity(good, t[:-1]),
            lambda: periodic.mean_velocity(good),
        ],
        "t_start": [lambda: periodic.mean_velocity(good, t, t_start=2.5, t_end=3.5)],
    }
    for name, calls in cases.items():
        for i, call in enumerate(calls):
            assert _keys(call) == [name], (name, i)
    # every message says what is allowed
    with pytest.raises(ConfigError, match=r"bump_tol: must be in \(0, 1\)"):
        periodic.dld_mode(good, DLD, bump_tol=2.0)
    with pytest.raises(ConfigError, match="must hold at least 2 frames"):
        periodic.rows_passed(good[:1], DLD)


def test_the_names_are_exported() -> None:
    for name in periodic.__all__:
        assert getattr(analysis, name) is getattr(periodic, name), name
        assert name in analysis.__all__
    assert set(fiberrs.analysis.observables.__all__) <= set(analysis.__all__)


def test_docstring_examples_run() -> None:
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for test in finder.find(periodic, "fiberrs.analysis.periodic", globs={}):
        runner.run(test, out=report.append)
    results = runner.summarize(verbose=False)
    assert results.attempted > 30
    assert results.failed == 0, "".join(report)


def test_the_docs_example_runs() -> None:
    """The ``>>>`` example of docs/periodic.md, "Analysis in a cell"."""
    text = (REPO / "docs" / "periodic.md").read_text()
    section = text.split("## Analysis in a cell", 1)[1].split("\n## ", 1)[0]
    test = doctest.DocTestParser().get_doctest(section, {}, "periodic.md", "periodic.md", 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    runner.run(test, out=report.append)
    assert runner.summarize(verbose=False).attempted > 10
    assert runner.failures == 0, "".join(report)


# ----------------------------------------------------------------------------------------------
# Plots (Agg)
# ----------------------------------------------------------------------------------------------


@pytest.fixture
def mpl() -> Any:
    matplotlib = pytest.importorskip("matplotlib")
    return matplotlib


def _post() -> fiberrs.Obstacle:
    return fiberrs.Obstacle.from_beads([[0.0, 0.0, 0.0]], 0.4)


def test_plot_cell_draws_the_outline_and_the_post_images(mpl: Any) -> None:
    from fiberrs.viz import plotting

    one = plotting.plot_cell(DLD, obstacles=_post(), images=1)
    kinds = [type(a).__name__ for a in one]
    assert kinds == ["LineCollection", "LineCollection", "PatchCollection", "PatchCollection"]
    # the home cell's outline: the parallelogram L_1, L_2 (L_3 is along z: no in-plane edge)
    home = np.array(one[0].get_segments())
    assert home.shape == (4, 2, 2)
    corners = {tuple(np.round(p, 12)) for p in home.reshape(-1, 2)}
    v = DLD.vectors[:, :2]
    assert corners == {tuple(np.round(p, 12)) for p in [0 * v[0], v[0], v[1], v[0] + v[1]]}
    assert len(one[2].get_paths()) == 1  # the post
    assert len(one[3].get_paths()) == 8  # its images in the 8 neighbours
    two = plotting.plot_cell(DLD, obstacles=_post(), images=2)
    assert len(two[3].get_paths()) == 24
    bare = plotting.plot_cell(TRICLINIC, images=0)  # L_3 in the plane: 12 projected edges
    assert [type(a).__name__ for a in bare] == ["LineCollection"]
    assert len(bare[0].get_segments()) == 12
    with pytest.raises(ConfigError) as err:
        plotting.plot_cell(DLD, images=100)
    assert err.value.keys() == ["images"]
    with pytest.raises(ConfigError) as err:
        plotting.plot_cell(DLD, images=-1)
    assert err.value.keys() == ["images"]


def test_plot_cell_cuts_posts_spanning_the_depth(mpl: Any) -> None:
    """A post of beads along z spanning the cell's depth: the bead at the top (z = L_z - a/2)
    has an image at z = -a/2 that cuts the plane z = 0, drawn with its cross-section."""
    from fiberrs.viz import plotting

    a, lz = 0.4, 1.5
    cell = fiberrs.Cell.dld(spacing=LAM, row_shift=EPS, depth=lz)
    post = fiberrs.Obstacle.from_beads([[0.0, 0.0, 0.5], [0.0, 0.0, lz - a / 2]], a)
    art = plotting.plot_cell(cell, obstacles=post, images=0)
    circles = [c for a in art if type(a).__name__ == "PatchCollection" for c in a.get_paths()]
    assert len(circles) == 1  # the bead at z = 0.5 > a does not cut the plane
    extent = circles[0].get_extents()
    assert extent.width / 2 == pytest.approx(np.sqrt(a**2 - (a / 2) ** 2), rel=1e-6)


def test_trajectory_and_chronophotography_in_a_cell(mpl: Any) -> None:
    from fiberrs.viz import plotting

    p = _dld_paths(n_rows=6)
    paths = np.stack([p["bump"], p["zigzag"]], axis=1)
    t = np.linspace(0.0, 6.0, paths.shape[0])
    res = _result(paths, t, DLD)

    unwrapped = plotting.plot_trajectory(res)  # the cell from res.cell
    lines = [a for a in unwrapped if type(a).__name__ == "Line2D"]
    np.testing.assert_allclose(lines[0].get_xydata(), paths[:, 0, :2], atol=1e-13)
    posts = [a for a in unwrapped if type(a).__name__ == "PatchCollection"]
    # the post in every cell the paths visit, and one ring about them (the post cuts z = 0 in the
    # cells n_3 = 0 only)
    n = periodic.lattice_indices(paths.reshape(-1, 3), DLD)
    span = (n.max(axis=0) - n.min(axis=0) + 3)[:2]
    assert len(posts) == 2 and len(posts[0].get_paths()) == 1
    assert len(posts[1].get_paths()) == int(np.prod(span)) - 1

    wrapped = plotting.plot_trajectory(res, wrap=True, images=0)
    line = next(a for a in wrapped if type(a).__name__ == "Line2D")
    xy = line.get_xydata()
    finite = np.isfinite(xy).all(axis=1)
    n_breaks = int(np.sum(np.any(np.diff(periodic.lattice_indices(paths[:, 0], DLD), axis=0), 1)))
    assert int((~finite).sum()) == n_breaks > 0
    f = periodic.fractional_coordinates(np.column_stack([xy[finite], 0 * xy[finite, 0]]), DLD)
    assert np.all(f[:, :2] > -1e-12) and np.all(f[:, :2] < 1 + 1e-12)

    chrono = plotting.plot_chronophotography(res, n_shapes=5, wrap=True, colorbar=False)
    shapes = [
        a for a in chrono if type(a).__name__ == "LineCollection" and "fiber" in a.get_label()
    ]
    assert len(shapes) == 2
    for lc in shapes:  # each drawn fiber whole (its 5 beads, 0.1 apart) with its centre in the cell
        for seg in lc.get_segments():
            np.testing.assert_allclose(np.diff(seg[:, 0]), 0.1, rtol=1e-9)
            f = periodic.fractional_coordinates([*seg.mean(axis=0), 0.2], DLD)
            assert np.all(f[:2] > -1e-12) and np.all(f[:2] < 1 + 1e-12)
    plotting.plot_chronophotography(res, n_shapes=5, cell=DLD.vectors, colorbar=False)

    free = _result(paths, t, None)
    plotting.plot_trajectory(free)  # free space: unchanged
    for call in (
        lambda: plotting.plot_trajectory(free, wrap=True),
        lambda: plotting.plot_chronophotography(free, wrap=True),
    ):
        assert _keys(call) == ["wrap"]


def test_suspension_plot_in_a_cell_draws_the_cells_visited(mpl: Any) -> None:
    import pandas as pd
    from fiberrs.viz import plotting

    p = _dld_paths(n_rows=4)
    paths = np.stack([p["bump"], p["zigzag"]], axis=1)
    t = np.linspace(0.0, 4.0, paths.shape[0])
    res = _result(paths, t, DLD)
    table = pd.DataFrame({"outcome": ["glided", "glided"]})
    art = plotting.plot_suspension(res, table=table)
    outlines = [a for a in art if type(a).__name__ == "LineCollection" and a.get_label() == "cell"]
    assert len(outlines) == 1  # the cell's outline, as plot_cell draws it
    posts = [a for a in art if type(a).__name__ == "PatchCollection"]
    # images=0: the post once in each cell of the box of cells the shown beads visit (the
    # post cuts z = 0 in the cells n_3 = 0 only), as plot_trajectory
    n = periodic.lattice_indices(res.positions.reshape(-1, 3), DLD)
    span = (n.max(axis=0) - n.min(axis=0) + 1)[:2]
    assert sum(len(pc.get_paths()) for pc in posts) == int(np.prod(span))
    free = _result(paths, t, None)
    art_free = plotting.plot_suspension(free, table=table)
    assert not [a for a in art_free if getattr(a, "get_label", lambda: "")() == "cell"]
