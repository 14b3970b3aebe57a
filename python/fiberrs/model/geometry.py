"""Obstacle geometry: conformal-map contours, bead discretisation and sanity checks (SPEC §5).

Units
-----
All lengths are in units of the fiber length ``L`` (SPEC §6.1, "public units"); the origin is the
obstacle centre, gravity points along ``-y`` and the fiber moves in the plane ``z = 0``. The
obstacle width ``omega = 1/xi`` (in ``L``) is the horizontal extent of the **bead-centre** contour
(SPEC §5.1, A10). Obstacle beads have radius ``a_O = alpha * a`` with ``a = 1/(2 N_F)``; the caller
passes ``a_O`` directly.

Conformal map (SPEC §5.1)
-------------------------
``F(z) = W z + Y/z + K/(sqrt(2) z**2)`` on ``z = exp(i theta)`` with ``W = sqrt(1 + Y**2 + K**2)``.
It is area preserving (enclosed area ``pi`` before scaling). The raw curve is rotated so that the
map's real axis is vertical (A9): ``x_lab = s_K * Y_map``, ``y_lab = s_K * X_map``, hence ``K > 0``
is an upward-pointing rounded triangle. ``s_K = width / (max Y_map - min Y_map)``. The area centroid
is subtracted numerically (it is exactly zero for ``Y = 0``).

Bead layout (SPEC §5.2-5.3)
---------------------------
Bead ``k = 0..N_s-1`` of a slice sits on the contour at arc length ``s_k = (k + delta) * ds`` with
``ds = C / N_s``, measured from map parameter ``theta = 0`` (the top of the vertical symmetry axis)
in the direction of increasing ``theta`` (clockwise in the lab frame). Rings (slices)
``m = -(n_rings-1)/2 .. (n_rings-1)/2`` sit at ``z_m = sqrt(3) a_O m`` with ``delta = 0`` for even
``|m|`` and ``delta = 1/2`` for odd ``|m|`` (hexagonal close packing in depth). ``positions`` is
ordered ring by ring (increasing ``m``), ``n_per_slice`` consecutive beads per ring.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar
from scipy.spatial import cKDTree

__all__ = [
    "Obstacle",
    "check_fiber_clear",
    "check_gaps",
    "check_obstacles_disjoint",
    "conformal_arc_length",
    "conformal_contour",
    "conformal_curvature",
    "conformal_height",
    "conformal_obstacle",
    "conformal_point",
    "conformal_raw_width",
    "conformal_scale",
    "conformal_theta_at_arc",
    "contour_obstacle",
    "contour_perimeter",
    "max_penetration",
    "points_in_polygon",
    "polygon_area",
    "polygon_centroid",
    "polygon_perimeter",
    "slice_gaps",
    "sorting_lattice",
    "translate_obstacle",
]

logger = logging.getLogger("fiberrs")

FloatArray = NDArray[np.float64]

_SQRT2 = math.sqrt(2.0)
_SQRT3 = math.sqrt(3.0)


# ----------------------------------------------------------------------------------------------
# Conformal map: raw curve, derivatives, Fourier arc length
# ----------------------------------------------------------------------------------------------


def _validate_map(K: float, Y: float) -> tuple[float, float, float]:
    """Validate the map parameters and return ``(K, Y, W)``."""
    K = float(K)
    Y = float(Y)
    if not math.isfinite(K) or not -1.0 < K < 1.0:
        raise ValueError(
            f"K={K!r} is outside the open range (-1, 1): the conformal map F(z) = W z + Y/z + "
            "K/(sqrt(2) z^2) develops a cusp at |K| = 1; choose -1 < K < 1 (the paper uses "
            "-0.6..0.6)."
        )
    if not math.isfinite(Y):
        raise ValueError(f"Y={Y!r} must be a finite number (the paper uses Y = 0).")
    W = math.sqrt(1.0 + Y * Y + K * K)
    # |F'| >= W - |Y| - sqrt(2)|K| is a sufficient no-cusp condition; check the actual minimum.
    th = np.linspace(0.0, 2.0 * np.pi, 4097)
    if float(np.min(_raw_speed(th, K, Y, W))) <= 1e-9 * W:
        raise ValueError(
            f"the combination K={K}, Y={Y} gives a cusp (|F'(z)| vanishes on the unit circle); "
            "reduce |K| or |Y|."
        )
    return K, Y, W


def _raw_xy(theta: FloatArray, K: float, Y: float, W: float) -> tuple[FloatArray, FloatArray]:
    """Raw map coordinates ``(X_map, Y_map)`` of ``F(exp(i theta))`` (SPEC §5.1)."""
    c = K / _SQRT2
    X = (W + Y) * np.cos(theta) + c * np.cos(2.0 * theta)
    Ym = (W - Y) * np.sin(theta) - c * np.sin(2.0 * theta)
    return X, Ym


def _raw_d1(theta: FloatArray, K: float, Y: float, W: float) -> tuple[FloatArray, FloatArray]:
    """First theta-derivatives ``(X', Y')`` of the raw map curve."""
    X1 = -(W + Y) * np.sin(theta) - _SQRT2 * K * np.sin(2.0 * theta)
    Y1 = (W - Y) * np.cos(theta) - _SQRT2 * K * np.cos(2.0 * theta)
    return X1, Y1


def _raw_d2(theta: FloatArray, K: float, Y: float, W: float) -> tuple[FloatArray, FloatArray]:
    """Second theta-derivatives ``(X'', Y'')`` of the raw map curve."""
    X2 = -(W + Y) * np.cos(theta) - 2.0 * _SQRT2 * K * np.cos(2.0 * theta)
    Y2 = -(W - Y) * np.sin(theta) + 2.0 * _SQRT2 * K * np.sin(2.0 * theta)
    return X2, Y2


def _raw_speed(theta: FloatArray, K: float, Y: float, W: float) -> FloatArray:
    """``|dF/dtheta| = |W - Y e^{-2i theta} - sqrt(2) K e^{-3i theta}|`` (SPEC §5.2)."""
    e = np.exp(-1j * np.asarray(theta, dtype=float))
    return np.abs(W - Y * e**2 - _SQRT2 * K * e**3)


@dataclass(frozen=True)
class _ArcSeries:
    """Spectral representation of the raw arc length ``S(theta) = int_0^theta |F'| dphi``.

    ``|F'(theta)|`` is smooth and 2 pi-periodic, so its Fourier series converges geometrically and
    ``S(theta) = c_0 theta + sum_k 2 Re[c_k (e^{ik theta} - 1)/(ik)]`` is spectrally accurate.
    """

    c0: float
    ck: NDArray[np.complex128]  # coefficients for k = 1..kmax

    @property
    def raw_perimeter(self) -> float:
        return 2.0 * math.pi * self.c0

    def arc(self, theta: FloatArray) -> FloatArray:
        theta = np.asarray(theta, dtype=float)
        flat = theta.ravel()
        out = self.c0 * flat
        kmax = self.ck.size
        if kmax:
            k = np.arange(1, kmax + 1, dtype=float)
            coef = self.ck / (1j * k)
            block = max(1, 2_000_000 // kmax)
            for i in range(0, flat.size, block):
                th = flat[i : i + block]
                phase = np.exp(1j * np.outer(th, k)) - 1.0
                out[i : i + block] += 2.0 * np.real(phase @ coef)
        return out.reshape(theta.shape)


_ARC_CACHE: dict[tuple[float, float], _ArcSeries] = {}


def _arc_series(K: float, Y: float, W: float) -> _ArcSeries:
    key = (K, Y)
    cached = _ARC_CACHE.get(key)
    if cached is not None:
        return cached
    M = 256
    while True:
        th = 2.0 * np.pi * np.arange(M) / M
        c = np.fft.rfft(_raw_speed(th, K, Y, W)) / M
        tail = np.max(np.abs(c[M // 4 :]))
        if tail < 1e-15 * abs(c[0]) or M >= 2**20:
            break
        M *= 2
    mags = np.abs(c[1 : M // 2])
    significant = np.nonzero(mags > 1e-17 * abs(c[0]))[0]
    kmax = int(significant[-1]) + 1 if significant.size else 0
    series = _ArcSeries(c0=float(np.real(c[0])), ck=np.array(c[1 : kmax + 1]))
    if len(_ARC_CACHE) > 64:
        _ARC_CACHE.clear()
    _ARC_CACHE[key] = series
    return series


def conformal_raw_width(K: float, Y: float = 0.0) -> float:
    """Horizontal extent ``max Y_map - min Y_map`` of the unscaled rotated map curve (SPEC §5.1).

    Dimensionless (unit-circle map units). Equals 2 for the circle and 2.76503 for ``|K| = 0.6``.
    """
    K, Y, W = _validate_map(K, Y)

    def neg(t: float) -> float:
        return -float(_raw_xy(np.array([t]), K, Y, W)[1][0])

    th = np.linspace(0.0, 2.0 * np.pi, 8193)
    Ym = _raw_xy(th, K, Y, W)[1]
    i = int(np.argmax(Ym))
    h = th[1] - th[0]
    res = minimize_scalar(
        neg, bounds=(th[i] - h, th[i] + h), method="bounded", options={"xatol": 1e-14}
    )
    ymax = -float(res.fun)
    # Y_map is odd in theta (mirror symmetry in x_lab), so min Y_map = -max Y_map.
    return 2.0 * max(ymax, float(Ym[i]))


def conformal_scale(K: float, Y: float = 0.0, width: float = 1.0) -> float:
    """Scale factor ``s_K = width / (max Y_map - min Y_map)`` (SPEC §5.1, A10). Units: ``L``."""
    width = _positive("width", width)
    return width / conformal_raw_width(K, Y)


def _centroid_raw(K: float, Y: float, W: float) -> tuple[float, float]:
    """Area centroid ``(X_c, Y_c)`` of the raw map curve (Green's theorem, spectral trapezoid)."""
    M = 4096
    th = 2.0 * np.pi * np.arange(M) / M
    X, Ym = _raw_xy(th, K, Y, W)
    X1, Y1 = _raw_d1(th, K, Y, W)
    h = 2.0 * np.pi / M
    area = 0.5 * np.sum(X * Y1 - Ym * X1) * h
    cx = 0.5 * np.sum(X * X * Y1) * h / area
    cy = -0.5 * np.sum(Ym * Ym * X1) * h / area
    return float(cx), float(cy)


def _lab_offsets(K: float, Y: float, width: float) -> tuple[float, float, float, float, float]:
    """Validate and return ``(W, s_K, x_c, y_c, K)``: scale and lab-frame centroid offset."""
    K, Y, W = _validate_map(K, Y)
    s = _positive("width", width) / conformal_raw_width(K, Y)
    if Y == 0.0:
        return W, s, 0.0, 0.0, K
    cX, cY = _centroid_raw(K, Y, W)
    return W, s, s * cY, s * cX, K


def conformal_point(theta: ArrayLike, K: float, Y: float = 0.0, width: float = 1.0) -> FloatArray:
    """Lab-frame points ``(x, y)`` of the scaled, rotated, centred contour at map parameter theta.

    ``x = s_K Y_map(theta) - x_c``, ``y = s_K X_map(theta) - y_c`` (SPEC §5.1), in units of ``L``
    when ``width = omega = 1/xi``. Returns an array of shape ``theta.shape + (2,)``.
    """
    W, s, xc, yc, K = _lab_offsets(K, Y, width)
    th = np.asarray(theta, dtype=float)
    X, Ym = _raw_xy(th, K, float(Y), W)
    return np.stack([s * Ym - xc, s * X - yc], axis=-1)


def conformal_contour(
    K: float,
    Y: float = 0.0,
    width: float = 1.0,
    n_points: int = 2048,
    *,
    closed: bool = False,
) -> FloatArray:
    """Contour of the area-preserving conformal-map obstacle (SPEC §5.1), shape ``(n, 2)``.

    Points are uniformly spaced in the map parameter ``theta in [0, 2 pi)`` starting at the top
    of the vertical symmetry axis and running clockwise in the lab frame. Lengths in the units of
    ``width`` (``L`` when ``width = omega = 1/xi``); the horizontal extent is ``width`` and the area
    centroid is at the origin. With ``closed=True`` the first point is repeated at the end.
    """
    n = _positive_int("n_points", n_points, minimum=3)
    th = 2.0 * np.pi * np.arange(n) / n
    pts = conformal_point(th, K, Y, width)
    if closed:
        pts = np.vstack([pts, pts[:1]])
    return pts


def conformal_arc_length(
    theta: ArrayLike, K: float, Y: float = 0.0, width: float = 1.0
) -> FloatArray:
    """Arc length ``s(theta) = s_K int_0^theta |F'(e^{i phi})| dphi`` (SPEC §5.2), units of ``L``.

    Computed from the Fourier series of ``|F'|`` (spectral accuracy, ~1e-14 relative).
    """
    K, Y, W = _validate_map(K, Y)
    s = conformal_scale(K, Y, width)
    return s * _arc_series(K, Y, W).arc(np.asarray(theta, dtype=float))


def contour_perimeter(K: float, Y: float = 0.0, width: float = 1.0) -> float:
    """Perimeter ``C = s_K int_0^{2 pi} |F'| dtheta`` of the scaled conformal contour (SPEC §5.1).

    Units of ``width``. ``C = pi`` for the circle of diameter 1 and 3.01434 for ``|K| = 0.6``.
    """
    K, Y, W = _validate_map(K, Y)
    return conformal_scale(K, Y, width) * _arc_series(K, Y, W).raw_perimeter


def conformal_theta_at_arc(
    s: ArrayLike, K: float, Y: float = 0.0, width: float = 1.0
) -> FloatArray:
    """Invert ``s(theta)`` (SPEC §5.2): map parameter at arc length ``s in [0, C]``.

    Initial guess from a dense monotone table, then safeguarded Newton steps on the spectral arc
    length; converged to ~1e-13 in ``theta``.
    """
    K, Y, W = _validate_map(K, Y)
    scale = conformal_scale(K, Y, width)
    series = _arc_series(K, Y, W)
    target = np.asarray(s, dtype=float) / scale
    if np.any(~np.isfinite(target)):
        raise ValueError("arc lengths s must be finite")
    grid = np.linspace(0.0, 2.0 * np.pi, 2049)
    table = series.arc(grid)
    th = np.interp(target.ravel(), table, grid)
    for _ in range(30):
        f = series.arc(th) - target.ravel()
        step = f / _raw_speed(th, K, Y, W)
        th = np.clip(th - step, 0.0, 2.0 * np.pi)
        if np.max(np.abs(step), initial=0.0) < 1e-14:
            break
    return th.reshape(target.shape)


def conformal_curvature(
    theta: ArrayLike, K: float, Y: float = 0.0, width: float = 1.0
) -> FloatArray:
    """Signed curvature of the scaled contour at map parameter theta (SPEC §5.1 table).

    ``kappa = (X' Y'' - Y' X'') / (X'^2 + Y'^2)^{3/2} / s_K`` for the counter-clockwise raw curve,
    positive where the obstacle is convex, negative where concave. Units ``1/L``. Equals ``2`` on
    the circle of diameter 1.
    """
    K, Y, W = _validate_map(K, Y)
    s = conformal_scale(K, Y, width)
    th = np.asarray(theta, dtype=float)
    X1, Y1 = _raw_d1(th, K, Y, W)
    X2, Y2 = _raw_d2(th, K, Y, W)
    return (X1 * Y2 - Y1 * X2) / (X1 * X1 + Y1 * Y1) ** 1.5 / s


def conformal_height(K: float, Y: float = 0.0, width: float = 1.0) -> tuple[float, float]:
    """Top and bottom lab ``y`` of the scaled, centred contour (SPEC §5.1 table), units of ``L``."""
    W, s, _xc, yc, K = _lab_offsets(K, Y, width)
    Y = float(Y)
    th = np.linspace(0.0, 2.0 * np.pi, 8193)
    X = _raw_xy(th, K, Y, W)[0]
    h = th[1] - th[0]
    out = []
    for sign, i in ((-1.0, int(np.argmax(X))), (1.0, int(np.argmin(X)))):

        def f(t: float, sign: float = sign) -> float:
            return sign * float(_raw_xy(np.array([t]), K, Y, W)[0][0])

        r = minimize_scalar(
            f, bounds=(th[i] - h, th[i] + h), method="bounded", options={"xatol": 1e-14}
        )
        out.append(s * sign * float(r.fun) - yc)
    return out[0], out[1]


# ----------------------------------------------------------------------------------------------
# Polygons
# ----------------------------------------------------------------------------------------------


def polygon_area(points: ArrayLike) -> float:
    """Signed shoelace area of a closed polygon given by its vertices (positive if CCW)."""
    p = np.asarray(points, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_centroid(points: ArrayLike) -> FloatArray:
    """Area centroid ``(x_c, y_c)`` of a simple closed polygon (shoelace formula)."""
    p = np.asarray(points, dtype=float)
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * np.sum(cross)
    if a == 0.0:
        raise ValueError("polygon has zero area; its centroid is undefined")
    return np.array([np.sum((x + xn) * cross), np.sum((y + yn) * cross)]) / (6.0 * a)


def polygon_perimeter(points: ArrayLike) -> float:
    """Perimeter of the closed polygon through ``points`` (closing edge included)."""
    p = np.asarray(points, dtype=float)
    return float(np.sum(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)))


def points_in_polygon(points: ArrayLike, polygon: ArrayLike) -> NDArray[np.bool_]:
    """Even-odd (ray casting) point-in-polygon test, vectorised; boundary points are ambiguous.

    ``points`` has shape ``(n, 2)`` (extra columns ignored) and ``polygon`` ``(m, 2)``; the polygon
    may or may not repeat its first vertex. Any units, the same for both.

    Only the points inside the polygon's bounding box (widened by ``1e-9`` of its largest
    coordinate, far beyond rounding) are tested against its edges: a point outside it crosses
    either no edge or an even number of them, so it is outside, as the full test finds too.
    """
    p = np.asarray(points, dtype=float)[:, :2]
    poly = np.asarray(polygon, dtype=float)[:, :2]
    inside = np.zeros(p.shape[0], dtype=bool)
    if poly.shape[0] == 0 or p.shape[0] == 0:
        return inside
    rows = _points_in_box(p, poly)
    if rows.size == 0:
        return inside
    inside[rows] = _ray_cast(p[rows], poly)
    return inside


def _points_in_box(p: FloatArray, poly: FloatArray) -> NDArray[np.intp]:
    """Indices of the points of ``p`` inside the bounding box of ``poly`` (widened by ``1e-9``
    of its largest coordinate); every index when ``poly`` has a non-finite vertex."""
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return np.arange(p.shape[0])
    m = 1e-9 * float(max(np.max(np.abs(lo)), np.max(np.abs(hi))))
    keep = (p[:, 0] >= lo[0] - m) & (p[:, 0] <= hi[0] + m)
    keep &= (p[:, 1] >= lo[1] - m) & (p[:, 1] <= hi[1] + m)
    return np.flatnonzero(keep)


def _ray_cast(p: FloatArray, poly: FloatArray) -> NDArray[np.bool_]:
    """Even-odd count of the edges of ``poly`` (closed by wrap-around) crossed by a ray from
    each point of ``p`` towards ``+x``; True where odd."""
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    inside = np.zeros(p.shape[0], dtype=bool)
    block = max(1, 4_000_000 // max(poly.shape[0], 1))
    for i in range(0, p.shape[0], block):
        px = p[i : i + block, 0:1]
        py = p[i : i + block, 1:2]
        straddle = (y1 > py) != (y2 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xcross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
        hits = straddle & (px < xcross)
        inside[i : i + block] = (np.count_nonzero(hits, axis=1) % 2) == 1
    return inside


def _segments_cross(
    a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray
) -> NDArray[np.bool_]:
    """Proper crossing of segments ``a0a1`` (rows) and ``b0b1`` (columns); shape ``(na, nb)``."""

    def orient(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    A0, A1 = a0[:, None, :], a1[:, None, :]
    B0, B1 = b0[None, :, :], b1[None, :, :]
    d1 = orient(B0, B1, A0)
    d2 = orient(B0, B1, A1)
    d3 = orient(A0, A1, B0)
    d4 = orient(A0, A1, B1)
    return (d1 * d2 < 0.0) & (d3 * d4 < 0.0)


def _polygon_self_intersects(p: FloatArray) -> bool:
    n = p.shape[0]
    a0, a1 = p, np.roll(p, -1, axis=0)
    idx = np.arange(n)
    block = max(1, 2_000_000 // n)
    for i in range(0, n, block):
        cross = _segments_cross(a0[i : i + block], a1[i : i + block], a0, a1)
        rows = idx[i : i + block, None]
        gap = np.abs(rows - idx[None, :])
        adjacent = (gap <= 1) | (gap == n - 1)
        if np.any(cross & ~adjacent):
            return True
    return False


def _polygons_cross(p: FloatArray, q: FloatArray) -> bool:
    """Whether an edge of the closed polygon ``p`` properly crosses one of ``q``. Only the
    edges that reach into the other polygon's bounding box (widened by ``1e-9`` of the largest
    coordinate, far beyond rounding) can cross it, so only they are compared."""
    a0, a1 = p, np.roll(p, -1, axis=0)
    b0, b1 = q, np.roll(q, -1, axis=0)
    ea, eb = _edges_in_box(a0, a1, q), _edges_in_box(b0, b1, p)
    if ea.size == 0 or eb.size == 0:
        return False
    a0, a1, b0, b1 = a0[ea], a1[ea], b0[eb], b1[eb]
    block = max(1, 2_000_000 // b0.shape[0])
    for i in range(0, a0.shape[0], block):
        if np.any(_segments_cross(a0[i : i + block], a1[i : i + block], b0, b1)):
            return True
    return False


def _edges_in_box(e0: FloatArray, e1: FloatArray, poly: FloatArray) -> NDArray[np.intp]:
    """Indices of the edges ``e0 e1`` whose bounding boxes meet that of ``poly`` (widened by
    ``1e-9`` of the largest coordinate); every index when a coordinate is not finite."""
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    elo, ehi = np.minimum(e0, e1), np.maximum(e0, e1)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return np.arange(e0.shape[0])
    m = 1e-9 * float(max(np.max(np.abs(lo)), np.max(np.abs(hi))))
    return np.flatnonzero(np.all((elo <= hi + m) & (ehi >= lo - m), axis=1))


# ----------------------------------------------------------------------------------------------
# Obstacle
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A fixed obstacle made of beads (SPEC §5). All lengths in units of ``L``.

    Attributes
    ----------
    positions
        (N_O, 3) bead centres, ordered ring by ring (``n_per_slice`` beads per ring, rings
        from ``z < 0`` to ``z > 0``); ``N_O = n_rings * n_per_slice``.
    radii
        (N_O,) bead radii (all equal to ``bead_radius = a_O = alpha a``).
    center
        (2,) area centroid of the bead-centre contour in the fiber plane.
    contour
        (M, 2) bead-centre contour, closed (last point equals the first), clockwise.
    bead_radius, n_rings, n_per_slice
        discretisation (SPEC §5.2-5.3).
    spacing
        arc-length spacing ``ds = C / N_s`` between consecutive beads of a slice.
    perimeter
        contour length ``C``.
    width
        horizontal extent of the contour (``omega``).
    kind
        ``"conformal"``, ``"contour"`` or ``"beads"`` (:meth:`from_beads`: any bead set, no
        contour, no slice structure); ``K``, ``Y`` are set for conformal obstacles.
    name
        free-form label used in error messages.
    """

    positions: FloatArray
    radii: FloatArray
    center: FloatArray
    contour: FloatArray
    bead_radius: float
    n_rings: int
    n_per_slice: int
    spacing: float
    perimeter: float
    width: float
    kind: str = "contour"
    K: float | None = None
    Y: float | None = None
    name: str = "obstacle"
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for attr in ("positions", "radii", "center", "contour"):
            arr = np.array(getattr(self, attr), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)
        if self.positions.ndim != 2 or self.positions.shape[1] != 3:
            raise ValueError("positions must have shape (N_O, 3)")
        if self.radii.shape != (self.positions.shape[0],):
            raise ValueError("radii must have shape (N_O,)")
        if self.positions.shape[0] != self.n_rings * self.n_per_slice:
            raise ValueError("positions must hold n_rings * n_per_slice beads")

    @classmethod
    def from_beads(cls, positions: ArrayLike, radii: ArrayLike, name: str = "beads") -> Obstacle:
        """Any bead set as a fixed obstacle: ``positions (N_O, 3)`` bead centres, ``radii`` one
        radius or ``(N_O,)`` (lengths in the scene's units). For a user's own meshing (and a
        single held sphere): no contour and no slices, so the slip-through check of
        :func:`check_gaps` does not apply (the beads' layout is the user's responsibility);
        overlaps with fibers and other obstacles are still refused."""
        pos = np.asarray(positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
            raise ValueError(f"positions must have shape (N_O, 3) with N_O >= 1, got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions must be finite")
        rad = np.broadcast_to(np.asarray(radii, dtype=float), (pos.shape[0],)).copy()
        if not np.all(np.isfinite(rad)) or np.any(rad <= 0):
            raise ValueError("radii must be finite and > 0")
        return cls(
            positions=pos,
            radii=rad,
            center=pos[:, :2].mean(axis=0),
            contour=np.zeros((0, 2)),
            bead_radius=float(rad.max()),
            n_rings=1,
            n_per_slice=pos.shape[0],
            spacing=math.nan,
            perimeter=0.0,
            width=float(np.ptp(pos[:, 0])),
            kind="beads",
            name=name,
        )

    @property
    def has_contour(self) -> bool:
        """Whether the obstacle has a bead-centre contour (not so for :meth:`from_beads`)."""
        return self.contour.shape[0] >= 3

    @property
    def n_beads(self) -> int:
        """Total number of obstacle beads ``N_O``."""
        return int(self.positions.shape[0])

    @property
    def depth(self) -> float:
        """Obstacle depth ``D_O = sqrt(3) a_O (n_rings - 1) + 2 a_O`` (SPEC §5.3), units of L."""
        return _SQRT3 * self.bead_radius * (self.n_rings - 1) + 2.0 * self.bead_radius

    def ring(self, index: int) -> FloatArray:
        """Bead centres of ring ``index`` (0-based from the most negative ``z``), ``(N_s, 3)``."""
        if not 0 <= index < self.n_rings:
            raise IndexError(f"ring index {index} out of range [0, {self.n_rings})")
        n = self.n_per_slice
        return self.positions[index * n : (index + 1) * n]

    def translated(self, offset: ArrayLike) -> Obstacle:
        """A copy moved by ``offset = (dx, dy)`` (or ``(dx, dy, 0)``) in the fiber plane."""
        off = np.asarray(offset, dtype=float).ravel()
        if off.size == 3:
            if off[2] != 0.0:
                raise ValueError("offset must lie in the fiber plane (dz = 0)")
            off = off[:2]
        if off.size != 2 or not np.all(np.isfinite(off)):
            raise ValueError("offset must be a finite (dx, dy) pair")
        pos = np.array(self.positions)
        pos[:, :2] += off
        return replace(
            self,
            positions=pos,
            center=np.asarray(self.center) + off,
            contour=np.asarray(self.contour) + off,
            metadata=dict(self.metadata),
        )


def translate_obstacle(obstacle: Obstacle, offset: ArrayLike) -> Obstacle:
    """Functional form of :meth:`Obstacle.translated`."""
    return obstacle.translated(offset)


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}={value!r} must be a finite positive number")
    return v


def _positive_int(name: str, value: int, minimum: int = 1) -> int:
    if isinstance(value, bool) or int(value) != value or int(value) < minimum:
        raise ValueError(f"{name}={value!r} must be an integer >= {minimum}")
    return int(value)


def _check_rings(n_rings: int) -> int:
    n = _positive_int("n_rings", n_rings)
    if n % 2 == 0:
        raise ValueError(
            f"n_rings={n_rings} must be odd so that a ring lies in the fiber plane z = 0 and the "
            "stacking is mirror-symmetric in z (SPEC §5.3); use n_rings = 1, 3, 5, ..."
        )
    return n


def _ring_layout(n_rings: int, bead_radius: float) -> list[tuple[float, float]]:
    """``(z_m, delta_m)`` for rings ``m = -(n-1)/2 .. (n-1)/2`` (SPEC §5.3)."""
    half = (n_rings - 1) // 2
    return [(_SQRT3 * bead_radius * m, 0.5 if m % 2 else 0.0) for m in range(-half, half + 1)]


def _log_mismatch(name: str, spacing: float, bead_radius: float) -> float:
    mismatch = spacing / (2.0 * bead_radius) - 1.0
    logger.info(
        "obstacle %s: arc spacing ds = %.6g, 2 a_O = %.6g, mismatch ds/(2 a_O) - 1 = %+.4f",
        name,
        spacing,
        2.0 * bead_radius,
        mismatch,
    )
    return mismatch


def conformal_obstacle(
    K: float,
    width: float,
    bead_radius: float,
    *,
    ds_over_C: float | None = None,
    n_per_slice: int | None = None,
    touching: bool = False,
    n_rings: int = 1,
    center: ArrayLike = (0.0, 0.0),
    Y: float = 0.0,
    n_contour: int = 1024,
    name: str | None = None,
) -> Obstacle:
    """Conformal-map obstacle discretised with beads (SPEC §5.1-5.3, §6.1 step 3).

    Exactly one of ``ds_over_C`` (``N_s = round(1 / ds_over_C)``, the paper's input),
    ``n_per_slice`` (explicit ``N_s``) or ``touching=True`` (``N_s = round(C / 2 a_O)``) selects the
    number of beads per slice. Beads sit on the contour at equal arc length, bead ``k`` at
    ``s_k = (k + delta) ds`` from map parameter 0 (top of the symmetry axis). ``n_rings`` (odd)
    rings are HCP-stacked in depth. ``width`` (``omega``), ``bead_radius`` (``a_O``) and
    ``center`` are in units of ``L``.
    The mismatch ``ds / (2 a_O) - 1`` is logged on the ``"fiberrs"`` logger.
    """
    K, Y, _W = _validate_map(K, Y)
    width = _positive("width", width)
    a_o = _positive("bead_radius", bead_radius)
    n_rings = _check_rings(n_rings)
    ctr = np.asarray(center, dtype=float).ravel()
    if ctr.shape != (2,) or not np.all(np.isfinite(ctr)):
        raise ValueError(f"center={center!r} must be a finite (x, y) pair")
    perimeter = contour_perimeter(K, Y, width)
    n_s = _beads_per_slice(perimeter, a_o, ds_over_C, n_per_slice, touching, spacing=None)
    spacing = perimeter / n_s
    label = name if name is not None else f"conformal(K={K:g})"
    _log_mismatch(label, spacing, a_o)
    rings = []
    for z, delta in _ring_layout(n_rings, a_o):
        s_k = (np.arange(n_s) + delta) * spacing
        th = conformal_theta_at_arc(s_k, K, Y, width)
        xy = conformal_point(th, K, Y, width) + ctr
        rings.append(np.column_stack([xy, np.full(n_s, z)]))
    contour = conformal_contour(K, Y, width, _positive_int("n_contour", n_contour, 3), closed=True)
    return Obstacle(
        positions=np.vstack(rings),
        radii=np.full(n_s * n_rings, a_o),
        center=ctr,
        contour=contour + ctr,
        bead_radius=a_o,
        n_rings=n_rings,
        n_per_slice=n_s,
        spacing=spacing,
        perimeter=perimeter,
        width=width,
        kind="conformal",
        K=K,
        Y=Y,
        name=label,
        metadata={"mismatch": spacing / (2.0 * a_o) - 1.0},
    )


def _beads_per_slice(
    perimeter: float,
    a_o: float,
    ds_over_C: float | None,
    n_per_slice: int | None,
    touching: bool,
    spacing: float | None,
) -> int:
    chosen = sum(x is not None for x in (ds_over_C, n_per_slice, spacing)) + int(bool(touching))
    if chosen != 1:
        raise ValueError(
            "give exactly one of ds_over_C, n_per_slice, spacing or touching=True to set the "
            "number of beads per slice"
        )
    if ds_over_C is not None:
        r = _positive("ds_over_C", ds_over_C)
        if r > 1.0 / 3.0:
            raise ValueError(
                f"ds_over_C={ds_over_C} gives fewer than 3 beads per slice; use <= 1/3"
            )
        return int(round(1.0 / r))
    if n_per_slice is not None:
        return _positive_int("n_per_slice", n_per_slice, minimum=3)
    if spacing is not None:
        n = int(round(perimeter / _positive("spacing", spacing)))
    else:
        n = int(round(perimeter / (2.0 * a_o)))
    if n < 3:
        raise ValueError(
            f"the obstacle would get only {n} beads per slice (perimeter {perimeter:.4g}); "
            "reduce the bead spacing / bead_radius"
        )
    return n


def contour_obstacle(
    points: ArrayLike,
    bead_radius: float,
    *,
    n_per_slice: int | None = None,
    spacing: float | None = None,
    n_rings: int = 1,
    center: ArrayLike | None = None,
    name: str = "contour",
) -> Obstacle:
    """Obstacle from an arbitrary closed contour (polygon or sampled smooth curve), units of ``L``.

    ``points`` (shape ``(n, 2)``, either orientation, with or without the first point repeated) is
    treated as a piecewise-linear closed curve and resampled at equal arc length: bead ``k`` at
    ``s_k = (k + delta) ds`` from ``points[0]``, traversed clockwise (like conformal_obstacle).
    ``N_s`` is ``n_per_slice``, or ``round(C / spacing)``, or by default ``round(C / 2 a_O)``
    (touching beads). If ``center`` is given the contour is translated so that its area centroid
    lies there; otherwise the points are used as given. Rings are stacked as in SPEC §5.3.

    Raises ``ValueError`` for non-finite input, fewer than 3 distinct points, zero area or a
    self-intersecting polygon (checked for up to 5000 vertices).
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points must be finite (no NaN or inf)")
    a_o = _positive("bead_radius", bead_radius)
    n_rings = _check_rings(n_rings)
    if p.shape[0] == 0:
        raise ValueError("points must contain at least 3 distinct points")
    scale = float(np.max(np.ptp(p, axis=0))) if p.shape[0] > 1 else 0.0
    tol = 1e-12 * max(scale, 1e-300)
    # drop consecutive duplicates, then a repeated closing point
    keep = np.ones(p.shape[0], dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > tol
    p = p[keep]
    if p.shape[0] > 1 and np.linalg.norm(p[-1] - p[0]) <= tol:
        p = p[:-1]
    if p.shape[0] < 3:
        raise ValueError("points must contain at least 3 distinct points")
    if p.shape[0] <= 5000 and _polygon_self_intersects(p):
        raise ValueError("the contour self-intersects; pass a simple closed curve")
    area = polygon_area(p)
    if abs(area) <= 1e-12 * scale * scale:
        raise ValueError("the contour encloses zero area (collinear or degenerate points)")
    if area > 0.0:  # counter-clockwise -> clockwise, keeping points[0] first
        p = np.concatenate([p[:1], p[:0:-1]])
    centroid = polygon_centroid(p)
    if center is not None:
        ctr = np.asarray(center, dtype=float).ravel()
        if ctr.shape != (2,) or not np.all(np.isfinite(ctr)):
            raise ValueError(f"center={center!r} must be a finite (x, y) pair")
        p = p + (ctr - centroid)
        centroid = ctr
    closed = np.vstack([p, p[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    perimeter = float(cum[-1])
    n_s = _beads_per_slice(
        perimeter, a_o, None, n_per_slice, n_per_slice is None and spacing is None, spacing
    )
    ds = perimeter / n_s
    _log_mismatch(name, ds, a_o)
    rings = []
    for z, delta in _ring_layout(n_rings, a_o):
        s_k = (np.arange(n_s) + delta) * ds
        x = np.interp(s_k, cum, closed[:, 0])
        y = np.interp(s_k, cum, closed[:, 1])
        rings.append(np.column_stack([x, y, np.full(n_s, z)]))
    return Obstacle(
        positions=np.vstack(rings),
        radii=np.full(n_s * n_rings, a_o),
        center=centroid,
        contour=closed,
        bead_radius=a_o,
        n_rings=n_rings,
        n_per_slice=n_s,
        spacing=ds,
        perimeter=perimeter,
        width=float(np.ptp(p[:, 0])),
        kind="contour",
        name=name,
        metadata={"mismatch": ds / (2.0 * a_o) - 1.0},
    )


def sorting_lattice(
    width: float,
    bead_radius: float,
    *,
    K: float = 0.0,
    Y: float = 0.0,
    center_distance: float | None = None,
    ds_over_C: float = 0.02,
    center: ArrayLike = (0.0, 0.0),
    spacing: float | None = None,
    n_rings: int = 1,
    cells: tuple[int, int] = (1, 1),
) -> list[Obstacle]:
    """Centred-square unit cell of obstacles (SPEC §5.4, Fig. 8), or an array of such cells,
    lengths in ``L``.

    Five equal conformal obstacles of width ``width`` and shape ``K``, ``Y`` (as
    :func:`conformal_obstacle`: ``-1 < K < 1``, no cusp; the default ``K = Y = 0`` is the
    paper's circles; Fig. 8d uses ``K = -0.3``) sit at the centre and at
    ``(+-d/sqrt 2, +-d/sqrt 2)`` with the centre-to-corner distance ``d = center_distance``
    (default ``1.5 * width``; ``spacing`` is its deprecated old name). Order: centre, top-left,
    top-right, bottom-left, bottom-right. ``n_rings`` (odd) HCP-stacked slices per obstacle
    (SPEC §5.3; one, as in the paper, by default): deep posts, each preconditioned on its own by
    the iterative obstacle solver (SPEC §11.3). ``ValueError`` if the obstacles would overlap.

    ``cells = (n_x, n_y)`` (default one cell) tiles ``n_x`` by ``n_y`` cells of side
    ``s = sqrt 2 d`` centred on ``center``, corners shared: ``n_x n_y`` cell centres and
    ``(n_x + 1)(n_y + 1)`` corners (a 3 x 3 array has 25 posts), ordered row by row from the
    top, left to right (the cell centres' rows between the corners' rows).
    """
    if spacing is not None:
        warnings.warn(
            "sorting_lattice(spacing=...) is deprecated; use center_distance=",
            DeprecationWarning,
            stacklevel=2,
        )
        if center_distance is not None:
            raise ValueError("give center_distance (spacing is its old name), not both")
        center_distance = spacing
    width = _positive("width", width)
    d = 1.5 * width if center_distance is None else _positive("center_distance", center_distance)
    ctr = np.asarray(center, dtype=float).ravel()
    if ctr.shape != (2,) or not np.all(np.isfinite(ctr)):
        raise ValueError(f"center={center!r} must be a finite (x, y) pair")
    if d <= width:
        raise ValueError(
            f"center_distance={d} must exceed the obstacle width {width} (obstacles would overlap)"
        )
    h = d / _SQRT2
    nx, ny = _cells(cells)
    if (nx, ny) == (1, 1):
        offsets = [(0.0, 0.0), (-h, h), (h, h), (-h, -h), (h, -h)]
        names = ["centre", "top-left", "top-right", "bottom-left", "bottom-right"]
    else:
        offsets, names = [], []
        for row in range(2 * ny + 1):  # corner rows (even) and centre rows (odd), from the top
            y = (ny - row) * h
            count = nx + 1 if row % 2 == 0 else nx
            for col in range(count):
                x = (2 * col - count + 1) * h
                offsets.append((x, y))
                names.append(f"{'corner' if row % 2 == 0 else 'centre'} r{row} c{col}")
    base = conformal_obstacle(
        K, width, bead_radius, ds_over_C=ds_over_C, center=ctr, Y=Y, n_rings=n_rings
    )
    cell = [
        replace(base.translated(off), name=f"lattice {nm}")
        for off, nm in zip(offsets, names, strict=True)
    ]
    check_obstacles_disjoint(cell)  # beads of radius a_O reach past the contours
    return cell


def _cells(cells: Any) -> tuple[int, int]:
    """``(n_x, n_y)`` of :func:`sorting_lattice`, two integers >= 1 (``ValueError`` otherwise)."""
    try:
        nx, ny = (int(c) for c in cells)
        ok = all(float(c) == int(c) for c in cells) and nx >= 1 and ny >= 1
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"cells={cells!r} must be two integers >= 1 (n_x, n_y)")
    return nx, ny


def max_penetration(alpha: float) -> float:
    """Maximum penetration ``delta/a = 1 + alpha - sqrt(alpha (2 + alpha))`` (SPEC §3.3).

    Depth (in fiber-bead radii) to which an obstacle bead of radius ``alpha a`` can enter the
    gap between two touching fiber beads; 0.348 for ``alpha = 0.61`` and 0.172 for ``alpha = 2``.
    """
    al = _positive("alpha", alpha)
    return 1.0 + al - math.sqrt(al * (2.0 + al))


# ----------------------------------------------------------------------------------------------
# Checks
# ----------------------------------------------------------------------------------------------


def _as_list(obstacles: Obstacle | Iterable[Obstacle]) -> list[Obstacle]:
    if isinstance(obstacles, Obstacle):
        return [obstacles]
    return list(obstacles)


def slice_gaps(obstacle: Obstacle) -> FloatArray:
    """Surface gaps ``|r_{k+1} - r_k| - (a_k + a_{k+1})`` between consecutive beads of every ring.

    Shape ``(n_rings, n_per_slice)``, wrap-around included; negative values mean overlap.
    """
    n = obstacle.n_per_slice
    pos = np.asarray(obstacle.positions).reshape(obstacle.n_rings, n, 3)
    rad = np.asarray(obstacle.radii).reshape(obstacle.n_rings, n)
    chord = np.linalg.norm(np.roll(pos, -1, axis=1) - pos, axis=2)
    return chord - (rad + np.roll(rad, -1, axis=1))


def check_gaps(obstacle: Obstacle | Sequence[Obstacle], fiber_radius: float) -> None:
    """Refuse obstacles a fiber bead could slip through (SPEC §5.2).

    Raises ``ValueError`` when the surface gap between consecutive beads of a slice
    (chord minus ``a_k + a_{k+1}``) is ``>= 2 * fiber_radius``. Lengths in units of ``L``.
    """
    a = _positive("fiber_radius", fiber_radius)
    for obs in _as_list(obstacle):
        if not obs.has_contour:
            continue  # a bead set of the user's own (Obstacle.from_beads): no slices to check
        gaps = slice_gaps(obs)
        k = int(np.argmax(gaps))
        g = float(gaps.ravel()[k])
        if g >= 2.0 * a:
            raise ValueError(
                f"obstacle {obs.name!r}: the surface gap between consecutive beads of a slice is "
                f"{g:.4g} >= 2*fiber_radius = {2 * a:.4g}, so a fiber bead could slip through "
                f"(beads per slice n_per_slice={obs.n_per_slice}, a_O={obs.bead_radius:.4g}). "
                "Use more beads per slice (smaller ds_over_C / larger n_per_slice) or larger "
                "obstacle beads (larger alpha)."
            )


def check_fiber_clear(
    fiber_positions: ArrayLike,
    fiber_radius: float,
    obstacles: Obstacle | Sequence[Obstacle],
) -> None:
    """Refuse an initial fiber that starts inside or overlapping an obstacle.

    A fiber bead centre inside an obstacle's bead-centre contour (point in polygon, fiber plane) or
    closer than ``a + a_O`` to an obstacle bead (3D centre distance) raises ``ValueError``.
    Lengths in units of ``L``. The obstacles are checked in order, each first for a bead inside
    and then for an overlap; the message names the first bead (and obstacle bead) that fails.

    Cost: only the fiber beads inside an obstacle's bounding box are tested against its contour,
    and only those within ``a + max a_O`` of the box of its beads against its beads, so an
    obstacle far from the fiber costs a few comparisons.
    """
    r = np.asarray(fiber_positions, dtype=float)
    if r.ndim != 2 or r.shape[1] not in (2, 3):
        raise ValueError(f"fiber_positions must have shape (N_F, 3), got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("fiber_positions must be finite")
    if r.shape[1] == 2:
        r = np.column_stack([r, np.zeros(r.shape[0])])
    a = _positive("fiber_radius", fiber_radius)
    for j, obs in enumerate(_as_list(obstacles)):
        if obs.has_contour:
            inside = points_in_polygon(r[:, :2], obs.contour)
            if np.any(inside):
                i = int(np.argmax(inside))
                raise ValueError(
                    f"fiber bead {i} at ({r[i, 0]:.4g}, {r[i, 1]:.4g}) lies inside obstacle {j} "
                    f"({obs.name!r}); start the fiber elsewhere (larger D_y or a different D_x)."
                )
        hit = _first_overlap(r, a, obs.positions, obs.radii)
        if hit is not None:
            i, k = hit
            d = float(np.linalg.norm(obs.positions[k] - r[i]))
            raise ValueError(
                f"fiber bead {i} overlaps bead {k} of obstacle {j} ({obs.name!r}): distance "
                f"{d:.4g} < a + a_O = {a + obs.radii[k]:.4g}; start the fiber further from "
                "the obstacle (larger D_y or a different D_x)."
            )


#: Above this many (fiber bead, obstacle bead) pairs, :func:`_first_overlap` uses a k-d tree.
_BRUTE_FORCE_PAIRS = 250_000


def _first_overlap(
    r: FloatArray, a: float, positions: FloatArray, radii: FloatArray
) -> tuple[int, int] | None:
    """``(i, k)``: the first fiber bead ``i`` (of ``r``, ``(N_F, 3)``, radius ``a``) closer than
    ``a + radii[k]`` to an obstacle bead ``k`` (centres ``positions``, ``(N_O, 3)``), with the
    lowest such ``k``; None when every pair is clear. Lengths in any one unit.

    Only the fiber beads within ``reach = a + max(radii)`` (widened by ``1e-9`` of the largest
    coordinate, far beyond rounding) of the obstacle beads' bounding box can overlap, so only
    they are measured: against every obstacle bead when there are few pairs, else against the
    beads a k-d tree finds within ``reach``. Distances are ``|positions[k] - r[i]|``.
    """
    if positions.shape[0] == 0:
        return None
    reach = a + float(np.max(radii))
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    m = 1e-9 * float(max(np.max(np.abs(lo)), np.max(np.abs(hi)), reach))
    near_box = np.all((r >= lo - (reach + m)) & (r <= hi + (reach + m)), axis=1)
    rows = np.flatnonzero(near_box)
    if rows.size == 0:
        return None
    limit = a + radii
    if rows.size * positions.shape[0] <= _BRUTE_FORCE_PAIRS:
        dist = np.linalg.norm(positions[None, :, :] - r[rows, None, :], axis=2)
        bad = dist < limit[None, :]
        first = np.flatnonzero(np.any(bad, axis=1))
        if first.size == 0:
            return None
        return int(rows[first[0]]), int(np.argmax(bad[first[0]]))
    tree = cKDTree(positions)
    for i, near in zip(rows, tree.query_ball_point(r[rows], reach + m), strict=True):
        if not near:
            continue
        idx = np.sort(np.asarray(near, dtype=np.intp))
        bad = np.linalg.norm(positions[idx] - r[i], axis=1) < limit[idx]
        if np.any(bad):
            return int(i), int(idx[np.argmax(bad)])
    return None


def check_obstacles_disjoint(obstacles: Sequence[Obstacle]) -> None:
    """Refuse obstacles whose beads overlap or whose contours intersect (or nest).

    Raises ``ValueError`` naming the two obstacles; lengths in units of ``L``. A pair whose
    bounding boxes (contour and beads, widened by the largest bead radius) are apart can
    neither cross, nest nor overlap, and is skipped.
    """
    obs = _as_list(obstacles)
    boxes = [_obstacle_box(o) for o in obs]
    for i in range(len(obs)):
        for j in range(i + 1, len(obs)):
            (alo, ahi), (blo, bhi) = boxes[i], boxes[j]
            if np.any(alo > bhi) or np.any(blo > ahi):
                continue
            A, B = obs[i], obs[j]
            pa = np.asarray(A.contour)[:-1]
            pb = np.asarray(B.contour)[:-1]
            both = A.has_contour and B.has_contour
            nested = both and bool(
                points_in_polygon(pa[:1], pb)[0] or points_in_polygon(pb[:1], pa)[0]
            )
            if nested or (both and _polygons_cross(pa, pb)):
                raise ValueError(
                    f"obstacles {i} ({A.name!r}) and {j} ({B.name!r}) have intersecting contours; "
                    "move them apart (e.g. a larger lattice spacing)."
                )
            tb = cKDTree(B.positions)
            reach = float(np.max(A.radii) + np.max(B.radii))
            for ka, near in enumerate(tb.query_ball_point(A.positions, reach)):
                if not near:
                    continue
                near_arr = np.asarray(near)
                dist = np.linalg.norm(B.positions[near_arr] - A.positions[ka], axis=1)
                if np.any(dist < A.radii[ka] + B.radii[near_arr]):
                    raise ValueError(
                        f"beads of obstacles {i} ({A.name!r}) and {j} ({B.name!r}) overlap "
                        f"(bead {ka} of obstacle {i}); move the obstacles apart."
                    )


def _obstacle_box(o: Obstacle) -> tuple[FloatArray, FloatArray]:
    """``(lo, hi)`` in the fiber plane: the box of the contour and the bead centres, widened by
    the largest bead radius and by ``1e-9`` of the largest coordinate (far beyond rounding)."""
    pts = np.vstack([np.asarray(o.contour)[:, :2], np.asarray(o.positions)[:, :2]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = float(np.max(o.radii)) + 1e-9 * float(max(np.max(np.abs(lo)), np.max(np.abs(hi))))
    return lo - pad, hi + pad
