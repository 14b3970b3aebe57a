"""Tests of fiberrs.geometry against SPEC §5 (conformal map, bead layout, checks)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from fiberrs.geometry import (
    Obstacle,
    check_fiber_clear,
    check_gaps,
    check_obstacles_disjoint,
    conformal_arc_length,
    conformal_contour,
    conformal_curvature,
    conformal_height,
    conformal_obstacle,
    conformal_point,
    conformal_raw_width,
    conformal_scale,
    conformal_theta_at_arc,
    contour_obstacle,
    contour_perimeter,
    max_penetration,
    points_in_polygon,
    polygon_area,
    polygon_centroid,
    slice_gaps,
    sorting_lattice,
    translate_obstacle,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

# SPEC §5.1 table (omega = 1): K, raw width, s_K, perimeter, height, top y, bottom y,
# side curvature, max curvature, its radius. Strings keep the printed precision.
# NOTE: SPEC prints the |K| = 0.3 vertex curvature as 11.02; the exact value at theta = 0 (the
# curvature maximum) is 11.0147, i.e. 11.01, consistent with SPEC's own radius 0.0908
# (1/11.02 = 0.09074 would print as 0.0907). The corrected value is used below.
TABLE_TEXT = """
-0.6  2.76503  0.36166  3.01434  0.8736  0.2984  -0.5752  -0.362  78.46  0.0127
-0.3  2.23552  0.44732  3.05681  0.9340  0.3721  -0.5619   0.203  11.01  0.0908
0     2        0.5      3.14159  1       0.5     -0.5      2       2      0.5
0.3   2.23552  0.44732  3.05681  0.9340  0.5619  -0.3721   0.203  11.01  0.0908
0.6   2.76503  0.36166  3.01434  0.8736  0.5752  -0.2984  -0.362  78.46  0.0127
"""
TABLE = [tuple(line.split()) for line in TABLE_TEXT.strip().splitlines()]


def _tol(s: str) -> float:
    """Half a unit in the last printed digit (at least 1e-4 relative to 1 for integers)."""
    decimals = len(s.split(".")[1]) if "." in s else 4
    return 0.5 * 10.0 ** (-decimals) + 1e-12


def _close(value: float, printed: str) -> None:
    assert abs(value - float(printed)) <= _tol(printed), (value, printed)


@pytest.mark.parametrize("row", TABLE, ids=[r[0] for r in TABLE])
def test_spec_table(row: tuple[str, ...]) -> None:
    K = float(row[0])
    _close(conformal_raw_width(K), row[1])
    _close(conformal_scale(K), row[2])
    _close(contour_perimeter(K), row[3])
    top, bottom = conformal_height(K)
    _close(top - bottom, row[4])
    _close(top, row[5])
    _close(bottom, row[6])
    # Y = 0: three-fold symmetric; for K > 0 a vertex is at theta = 0 (top) and a side mid-point
    # at theta = pi; for K < 0 the other way round (SPEC §5.1).
    side_theta, vertex_theta = (math.pi, 0.0) if K > 0 else (0.0, math.pi)
    _close(float(conformal_curvature(side_theta, K)), row[7])
    kmax = float(conformal_curvature(vertex_theta, K))
    _close(kmax, row[8])
    _close(1.0 / kmax, row[9])
    # the vertex is the curvature maximum over the whole contour
    th = np.linspace(0.0, 2.0 * np.pi, 20001)
    assert np.max(conformal_curvature(th, K)) <= kmax * (1.0 + 1e-9)


@pytest.mark.parametrize("K", [-0.6, -0.3, 0.0, 0.3, 0.6])
def test_orientation_start_and_sense(K: float) -> None:
    c = conformal_contour(K, n_points=4096)
    # starts on the vertical symmetry axis at the top (theta = 0) and runs clockwise
    assert abs(c[0, 0]) < 1e-14
    assert polygon_area(c) < 0.0
    if K >= 0:
        assert c[0, 1] == pytest.approx(np.max(c[:, 1]), abs=1e-12)  # upward vertex / top point
    # mirror symmetric in x: point at -theta is the mirror of the point at theta
    th = np.linspace(0.1, 3.0, 7)
    p, q = conformal_point(th, K), conformal_point(-th, K)
    np.testing.assert_allclose(p[:, 0], -q[:, 0], atol=1e-14)
    np.testing.assert_allclose(p[:, 1], q[:, 1], atol=1e-14)


@pytest.mark.parametrize(("K", "Y", "width"), [(0.6, 0.0, 1.0), (-0.3, 0.0, 0.5), (0.3, 0.25, 2.0)])
def test_area_centroid_width(K: float, Y: float, width: float) -> None:
    n = 8192
    c = conformal_contour(K, Y, width, n_points=n)
    s = conformal_scale(K, Y, width)
    # polygon inscribed in a smooth curve: area error O((2 pi / n)^2) relative
    assert abs(polygon_area(c)) == pytest.approx(math.pi * s * s, rel=1e-5)
    np.testing.assert_allclose(polygon_centroid(c), 0.0, atol=1e-6 * width)
    assert np.ptp(c[:, 0]) == pytest.approx(width, rel=1e-6)


@settings(max_examples=15, deadline=None)
@given(K=st.floats(-0.85, 0.85), width=st.floats(0.1, 5.0))
def test_area_preserving_property(K: float, width: float) -> None:
    c = conformal_contour(K, 0.0, width, n_points=8192)
    s = conformal_scale(K, 0.0, width)
    assert abs(polygon_area(c)) == pytest.approx(math.pi * s * s, rel=1e-4)
    np.testing.assert_allclose(polygon_centroid(c), 0.0, atol=1e-6 * width)


@pytest.mark.parametrize("bad", [1.0, -1.0, 1.5, float("nan")])
def test_K_validation(bad: float) -> None:
    with pytest.raises(ValueError, match=r"K=.*\(-1, 1\)"):
        conformal_contour(bad)
    with pytest.raises(ValueError, match="K="):
        conformal_obstacle(bad, 1.0, 0.01, ds_over_C=0.01)


def _fd_speed(theta: float, K: float, Y: float, width: float) -> float:
    """|dP/dtheta| by a central difference of the lab-frame points (independent of the series)."""
    h = 1e-5
    d = conformal_point(np.array([theta + h]), K, Y, width) - conformal_point(
        np.array([theta - h]), K, Y, width
    )
    return float(np.linalg.norm(d) / (2 * h))


@pytest.mark.parametrize(("K", "Y"), [(0.6, 0.0), (-0.3, 0.0), (0.5, 0.2)])
def test_arc_length_against_quadrature(K: float, Y: float) -> None:
    width = 0.7
    th = np.array([0.3, 1.7, math.pi, 4.0, 2 * math.pi])
    s = conformal_arc_length(th, K, Y, width)
    for t, v in zip(th, s, strict=True):
        ref, _ = quad(_fd_speed, 0.0, float(t), args=(K, Y, width), epsabs=1e-12, limit=200)
        # central difference error ~ h^2 |P'''| ~ 1e-10 relative
        assert v == pytest.approx(ref, rel=1e-8)
    assert float(s[-1]) == pytest.approx(contour_perimeter(K, Y, width), rel=1e-13)
    # inverse
    targets = np.linspace(0.0, contour_perimeter(K, Y, width), 37)
    back = conformal_arc_length(conformal_theta_at_arc(targets, K, Y, width), K, Y, width)
    np.testing.assert_allclose(back, targets, atol=1e-12)


def _theta_of_point(p: np.ndarray, K: float, width: float) -> float:
    """Recover the map parameter of a contour point: root of (P(theta) - p) . P'(theta)."""
    grid = np.linspace(0.0, 2 * np.pi, 20001)
    pts = conformal_point(grid, K, 0.0, width)
    j = int(np.argmin(np.linalg.norm(pts - p[:2], axis=1)))
    h = grid[1] - grid[0]

    def g(t: float) -> float:
        e = 1e-7
        d = (
            conformal_point(np.array([t + e]), K, 0.0, width)
            - conformal_point(np.array([t - e]), K, 0.0, width)
        )[0] / (2 * e)
        return float(np.dot(conformal_point(np.array([t]), K, 0.0, width)[0] - p[:2], d))

    t = brentq(g, grid[j] - h, grid[j] + h, xtol=1e-15)
    dist = float(np.linalg.norm(conformal_point(np.array([t]), K, 0.0, width)[0] - p[:2]))
    assert dist < 1e-12  # the bead centre lies on the contour
    return float(t)


@pytest.mark.parametrize("K", [0.6, -0.6, 0.0])
def test_beads_equal_arc_length(K: float) -> None:
    width, a_o = 1.0, 0.015
    obs = conformal_obstacle(K, width, a_o, ds_over_C=0.04)
    assert obs.n_per_slice == 25
    C = contour_perimeter(K, 0.0, width)
    assert obs.spacing == pytest.approx(C / 25, rel=1e-14)
    thetas = np.unwrap([_theta_of_point(p, K, width) for p in obs.positions])
    assert thetas[0] == pytest.approx(0.0, abs=1e-9)  # bead 0 at map parameter 0 (delta = 0)
    for t0, t1 in zip(thetas[:-1], thetas[1:], strict=True):
        arc, _ = quad(_fd_speed, t0, t1, args=(K, 0.0, width), epsabs=1e-13)
        assert arc == pytest.approx(obs.spacing, rel=1e-7)
    np.testing.assert_array_equal(obs.positions[:, 2], 0.0)
    np.testing.assert_array_equal(obs.radii, a_o)
    assert obs.depth == pytest.approx(2 * a_o)


@pytest.mark.parametrize("K", [0.6, -0.3])
@pytest.mark.parametrize("n_rings", [1, 3])
def test_bead_set_mirror_symmetric(K: float, n_rings: int) -> None:
    obs = conformal_obstacle(K, 1.0, 0.01, n_per_slice=40, n_rings=n_rings)
    p = obs.positions
    mirrored = p * np.array([-1.0, 1.0, 1.0])
    d = np.linalg.norm(p[:, None, :] - mirrored[None, :, :], axis=2).min(axis=1)
    assert np.max(d) < 1e-12
    mirrored_z = p * np.array([1.0, 1.0, -1.0])
    dz = np.linalg.norm(p[:, None, :] - mirrored_z[None, :, :], axis=2).min(axis=1)
    assert np.max(dz) < 1e-12


def test_hcp_stacking_circle() -> None:
    a_o, width = 0.02, 1.0
    obs = conformal_obstacle(0.0, width, a_o, touching=True, n_rings=5)
    n_s = round(math.pi * width / (2 * a_o))
    assert obs.n_per_slice == n_s and obs.n_rings == 5 and obs.n_beads == 5 * n_s
    z = np.unique(np.round(obs.positions[:, 2], 14))
    np.testing.assert_allclose(z, math.sqrt(3) * a_o * np.arange(-2, 3), atol=1e-14)
    assert obs.depth == pytest.approx(math.sqrt(3) * a_o * 4 + 2 * a_o)
    centre = obs.ring(2)
    np.testing.assert_allclose(centre[0], [0.0, 0.5, 0.0], atol=1e-13)  # delta = 0 ring at z = 0
    odd = obs.ring(1)
    R = 0.5
    ds = math.pi * width / n_s
    # delta = 1/2 ring: first bead at half a spacing along the circle
    np.testing.assert_allclose(
        odd[0, :2], [R * math.sin(ds / 2 / R), R * math.cos(ds / 2 / R)], atol=1e-13
    )
    # nearest neighbours in the adjacent ring: in-plane chord of half a spacing, depth sqrt(3) a_O
    d = np.linalg.norm(centre[:, None, :] - odd[None, :, :], axis=2).min(axis=1)
    expected = math.hypot(2 * R * math.sin(ds / 4 / R), math.sqrt(3) * a_o)
    np.testing.assert_allclose(d, expected, rtol=1e-12)
    # touching beads: ds = 2 a_O up to the rounding of N_s, so the neighbour distance is ~2 a_O
    assert expected == pytest.approx(2 * a_o, rel=abs(ds / (2 * a_o) - 1) + 1e-3)


def test_count_selection_and_validation(caplog: pytest.LogCaptureFixture) -> None:
    C = contour_perimeter(0.6)
    with caplog.at_level(logging.INFO, logger="fiberrs"):
        obs = conformal_obstacle(0.6, 1.0, 0.015, ds_over_C=0.01)
    assert obs.n_per_slice == 100
    mism = C / 100 / 0.03 - 1
    assert obs.metadata["mismatch"] == pytest.approx(mism)
    assert any("mismatch" in r.getMessage() for r in caplog.records)
    assert conformal_obstacle(0.6, 1.0, 0.015, touching=True).n_per_slice == round(C / 0.03)
    assert conformal_obstacle(0.6, 1.0, 0.015, n_per_slice=17).n_per_slice == 17
    with pytest.raises(ValueError, match="exactly one"):
        conformal_obstacle(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match="exactly one"):
        conformal_obstacle(0.0, 1.0, 0.01, ds_over_C=0.01, touching=True)
    with pytest.raises(ValueError, match="n_rings"):
        conformal_obstacle(0.0, 1.0, 0.01, ds_over_C=0.01, n_rings=2)
    with pytest.raises(ValueError, match="bead_radius"):
        conformal_obstacle(0.0, 1.0, -0.01, ds_over_C=0.01)


def test_set_I_discretisation() -> None:
    """SPEC §6.1 Set I: xi = 7.71, N_F = 75, alpha = 0.61, ds/C = 0.02, in units of omega.

    SPEC quotes a_O = 0.03136 and 2 a_O = 0.06272; 0.61 * 7.71/150 = 0.031354 (2 a_O = 0.062708),
    so only 3 significant digits of the SPEC's a_O are checked.
    """
    a = 7.71 / (2 * 75)
    assert a == pytest.approx(0.0514, abs=5e-5)
    obs = conformal_obstacle(0.0, 1.0, 0.61 * a, ds_over_C=0.02)
    assert obs.n_per_slice == 50
    assert obs.spacing == pytest.approx(0.06283, abs=5e-6)
    assert obs.bead_radius == pytest.approx(0.0314, abs=5e-5)
    assert obs.metadata["mismatch"] == pytest.approx(0.06283 / 0.062708 - 1, abs=1e-4)


def test_translate_and_immutability() -> None:
    obs = conformal_obstacle(0.3, 1.0, 0.02, n_per_slice=30, center=(0.5, -1.0))
    assert obs.positions[:, 0].mean() == pytest.approx(0.5, abs=0.05)
    np.testing.assert_allclose(obs.center, [0.5, -1.0])
    moved = translate_obstacle(obs, (1.0, 2.0))
    np.testing.assert_allclose(moved.positions[:, :2], obs.positions[:, :2] + [1.0, 2.0])
    np.testing.assert_allclose(moved.contour, obs.contour + [1.0, 2.0])
    np.testing.assert_allclose(moved.center, [1.5, 1.0])
    np.testing.assert_array_equal(moved.positions[:, 2], obs.positions[:, 2])
    with pytest.raises(ValueError):
        obs.positions[0, 0] = 3.0
    with pytest.raises(ValueError, match="plane"):
        obs.translated((0.0, 0.0, 1.0))
    # the closed contour repeats its first point
    np.testing.assert_array_equal(obs.contour[0], obs.contour[-1])


SQUARE = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])  # clockwise from top-left


def test_contour_obstacle_polygon_orientation_and_closure() -> None:
    a = contour_obstacle(SQUARE, 0.05, n_per_slice=8)
    expected = np.array(
        [[0, 1], [0.5, 1], [1, 1], [1, 0.5], [1, 0], [0.5, 0], [0, 0], [0, 0.5]], dtype=float
    )
    np.testing.assert_allclose(a.positions[:, :2], expected, atol=1e-15)
    assert a.spacing == pytest.approx(0.5) and a.perimeter == pytest.approx(4.0)
    ccw = np.concatenate([SQUARE[:1], SQUARE[:0:-1]])
    closed = np.vstack([ccw, ccw[:1]])
    b = contour_obstacle(closed, 0.05, n_per_slice=8)
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-15)
    np.testing.assert_allclose(a.center, [0.5, 0.5])
    assert a.width == pytest.approx(1.0)
    # default: touching beads, N_s = round(C / 2 a_O); spacing option
    assert contour_obstacle(SQUARE, 0.125).n_per_slice == 16
    assert contour_obstacle(SQUARE, 0.125, spacing=0.4).n_per_slice == 10
    moved = contour_obstacle(SQUARE, 0.05, n_per_slice=8, center=(0.0, 0.0))
    np.testing.assert_allclose(moved.positions[:, :2], expected - 0.5, atol=1e-15)
    rings = contour_obstacle(SQUARE, 0.05, n_per_slice=8, n_rings=3)
    np.testing.assert_allclose(rings.ring(0)[0, :2], [0.25, 1.0], atol=1e-15)  # delta = 1/2


def test_contour_obstacle_matches_conformal() -> None:
    """A dense polyline of the conformal contour resamples to the conformal beads.

    Chord-vs-arc deficit per segment is ~ (h kappa)^2 / 24 relative; with h ~ 1.5e-4 and
    kappa <= 78.5 the cumulative arc error is < 1e-5, hence the 1e-4 tolerance on positions.
    """
    K, n = 0.6, 20000
    dense = conformal_contour(K, n_points=n)
    a = contour_obstacle(dense, 0.015, n_per_slice=100)
    b = conformal_obstacle(K, 1.0, 0.015, n_per_slice=100)
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-4)
    assert a.perimeter == pytest.approx(b.perimeter, rel=1e-6)


def test_contour_obstacle_validation() -> None:
    with pytest.raises(ValueError, match="finite"):
        contour_obstacle([[0, 0], [1, 0], [np.nan, 1]], 0.1)
    with pytest.raises(ValueError, match="3 distinct"):
        contour_obstacle([[0, 0], [1, 0], [0, 0]], 0.1)
    with pytest.raises(ValueError, match="zero area"):
        contour_obstacle([[0, 0], [1, 0], [2, 0]], 0.1)
    with pytest.raises(ValueError, match="self-intersects"):
        contour_obstacle([[0, 0], [1, 1], [1, 0], [0, 1]], 0.1)  # bow tie
    with pytest.raises(ValueError, match="shape"):
        contour_obstacle(np.zeros((4, 3)), 0.1)


def test_sorting_lattice() -> None:
    lat = sorting_lattice(1.0, 0.01)
    assert len(lat) == 5
    h = 1.5 / math.sqrt(2)
    centres = np.array([o.center for o in lat])
    np.testing.assert_allclose(centres, [[0, 0], [-h, h], [h, h], [-h, -h], [h, -h]], atol=1e-15)
    assert h == pytest.approx(1.0607, abs=5e-5)
    for o in lat:
        assert o.n_per_slice == 50 and o.kind == "conformal"
        np.testing.assert_allclose(o.positions[:, :2].mean(axis=0), o.center, atol=1e-12)
    # SPEC §5.4: gap along the diagonal d - omega = 0.5, between the top-row circles 1.121
    top_gap = np.min(lat[2].contour[:, 0]) - np.max(lat[1].contour[:, 0])
    assert top_gap == pytest.approx(2 * h - 1.0, abs=1e-5)
    assert top_gap == pytest.approx(1.121, abs=5e-4)
    check_obstacles_disjoint(lat)
    with pytest.raises(ValueError, match="center_distance"):
        sorting_lattice(1.0, 0.01, center_distance=0.9)
    with pytest.warns(DeprecationWarning, match="center_distance"):
        old = sorting_lattice(1.0, 0.01, spacing=1.6)
    np.testing.assert_array_equal(
        old[1].positions, sorting_lattice(1.0, 0.01, center_distance=1.6)[1].positions
    )


def test_sorting_lattice_of_shaped_obstacles() -> None:
    """K and Y shape every obstacle of the cell as conformal_obstacle does (Fig. 8d: K = -0.3),
    are refused as it refuses them, and shapes that would touch their neighbours are refused."""
    lat = sorting_lattice(1.0, 0.01, K=-0.3, ds_over_C=0.01)
    ref = conformal_obstacle(-0.3, 1.0, 0.01, ds_over_C=0.01)
    for o in lat:
        assert o.K == -0.3 and o.n_per_slice == ref.n_per_slice
        np.testing.assert_allclose(o.positions - [*o.center, 0.0], ref.positions, atol=1e-12)
    assert sorting_lattice(1.0, 0.01, K=0.3, Y=0.1)[0].Y == 0.1
    for bad in (1.0, -1.2, float("nan")):
        with pytest.raises(ValueError, match=r"K=.*open range \(-1, 1\)"):
            sorting_lattice(1.0, 0.01, K=bad)
    with pytest.raises(ValueError, match="Y=inf must be a finite number"):
        sorting_lattice(1.0, 0.01, Y=float("inf"))
    # a tight cell (d = 1.05 omega): circles clear their neighbours; Y = 0.3 stretches each
    # obstacle to a height of 1.8 omega and the diagonal neighbours (offset 0.74 omega) cross
    sorting_lattice(1.0, 0.01, center_distance=1.05, ds_over_C=0.01)
    with pytest.raises(ValueError, match="intersecting contours"):
        sorting_lattice(1.0, 0.01, Y=0.3, center_distance=1.05, ds_over_C=0.01)


def test_check_gaps() -> None:
    a = 0.01
    # circle of radius R with N beads: gap = 2 R sin(pi/N) - 2 a_O, refused when >= 2 a
    R, a_o = 0.5, 0.01
    n_ok = math.ceil(math.pi / math.asin((2 * a + 2 * a_o) / (2 * R)))
    ok = conformal_obstacle(0.0, 2 * R, a_o, n_per_slice=n_ok)
    bad = conformal_obstacle(0.0, 2 * R, a_o, n_per_slice=n_ok - 1)
    check_gaps(ok, a)
    gap = float(slice_gaps(bad).max())
    assert gap == pytest.approx(2 * R * math.sin(math.pi / (n_ok - 1)) - 2 * a_o, rel=1e-12)
    assert gap >= 2 * a
    with pytest.raises(ValueError, match=r"slip through.*ds_over_C.*alpha"):
        check_gaps(bad, a)
    check_gaps(conformal_obstacle(0.6, 1.0, a_o, touching=True), a)


def test_check_fiber_clear() -> None:
    obs = conformal_obstacle(0.0, 1.0, 0.02, touching=True)
    a = 0.01
    x = np.linspace(-0.5, 0.5, 11)
    far = np.column_stack([x, np.full_like(x, 1.0), np.zeros_like(x)])
    check_fiber_clear(far, a, obs)
    check_fiber_clear(far, a, [obs, obs.translated((3.0, 0.0))])
    inside = far - [0.0, 1.0, 0.0]
    with pytest.raises(ValueError, match="inside obstacle 0"):
        check_fiber_clear(inside, a, obs)
    # outside the contour but overlapping the top bead (at (0, 0.5)): distance 0.025 < 0.03
    touching = far.copy()
    touching[:, 1] = 0.5 + 0.025
    with pytest.raises(ValueError, match="overlaps bead"):
        check_fiber_clear(touching, a, obs)
    touching[:, 1] = 0.5 + 0.031
    check_fiber_clear(touching, a, obs)


def test_check_obstacles_disjoint() -> None:
    c = conformal_obstacle(0.0, 1.0, 0.02, touching=True)
    check_obstacles_disjoint([c, c.translated((1.1, 0.0))])
    with pytest.raises(ValueError, match="intersecting contours"):
        check_obstacles_disjoint([c, c.translated((0.5, 0.0))])
    small = conformal_obstacle(0.0, 0.3, 0.01, touching=True)
    with pytest.raises(ValueError, match="intersecting contours"):
        check_obstacles_disjoint([c, small])  # nested
    # contours 0.03 apart, bead surfaces overlap (2 a_O = 0.04)
    with pytest.raises(ValueError, match="overlap"):
        check_obstacles_disjoint([c, c.translated((1.03, 0.0))])


def test_points_in_polygon() -> None:
    pts = np.array([[0.5, 0.5], [1.5, 0.5], [-0.1, 0.2], [0.99, 0.01]])
    np.testing.assert_array_equal(points_in_polygon(pts, SQUARE), [True, False, False, True])


def test_max_penetration() -> None:
    # SPEC §3.3: 0.348 at alpha = 0.61 and 0.172 at alpha = 2
    assert max_penetration(0.61) == pytest.approx(0.348, abs=5e-4)
    assert max_penetration(2.0) == pytest.approx(0.172, abs=5e-4)


def test_obstacle_shape_checks() -> None:
    with pytest.raises(ValueError, match="n_rings"):
        Obstacle(
            positions=np.zeros((3, 3)),
            radii=np.ones(3),
            center=np.zeros(2),
            contour=np.zeros((4, 2)),
            bead_radius=1.0,
            n_rings=1,
            n_per_slice=4,
            spacing=1.0,
            perimeter=4.0,
            width=1.0,
        )


def test_sorting_lattice_of_deep_posts() -> None:
    """``n_rings`` stacks every post of the cell (SPEC §5.3): each obstacle is the one-ring
    cell's obstacle with ``n_rings`` slices, the middle slice at the one-ring positions."""
    flat = sorting_lattice(0.5, 0.01)
    deep = sorting_lattice(0.5, 0.01, n_rings=5)
    for f, d in zip(flat, deep, strict=True):
        assert d.n_rings == 5 and d.n_per_slice == f.n_per_slice
        np.testing.assert_allclose(d.ring(2), f.ring(0), atol=1e-15)
        assert d.depth > f.depth
    with pytest.raises(ValueError, match="n_rings"):
        sorting_lattice(0.5, 0.01, n_rings=4)


def test_sorting_lattice_array_of_cells() -> None:
    """``cells = (n_x, n_y)``: cell centres on a square grid of side s = sqrt(2) d and the
    corners between them, shared (3 x 3: 9 + 16 = 25 posts), each the unit cell's circle."""
    d = 1.5
    lat = sorting_lattice(1.0, 0.01, cells=(3, 3))
    assert len(lat) == 25
    centres = np.array([o.positions[:, :2].mean(axis=0) for o in lat])
    h = d / np.sqrt(2.0)
    expected = {(i * h, j * h) for i in (-2, 0, 2) for j in (-2, 0, 2)}
    expected |= {(i * h, j * h) for i in (-3, -1, 1, 3) for j in (-3, -1, 1, 3)}
    got = {(round(x / h), round(y / h)) for x, y in centres}
    assert got == {(round(x / h), round(y / h)) for x, y in expected}
    np.testing.assert_allclose(np.sort(centres[:, 1])[[0, -1]], [-3 * h, 3 * h], atol=1e-9)
    one = sorting_lattice(1.0, 0.01)
    np.testing.assert_array_equal(
        sorting_lattice(1.0, 0.01, cells=(1, 1))[1].positions, one[1].positions
    )
    assert len(sorting_lattice(1.0, 0.01, cells=(2, 1))) == 2 + 6
    for bad in [(0, 1), (1.5, 1), (1,), "3x3"]:
        with pytest.raises(ValueError, match="cells"):
            sorting_lattice(1.0, 0.01, cells=bad)  # type: ignore[arg-type]
