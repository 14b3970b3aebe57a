"""A suspension of fibers: many fibers placed at random without overlap (SPEC §11.4).

:func:`suspension` returns :class:`~fiberrs.Fiber` s for a :class:`~fiberrs.Scene`; the
``[suspension]`` table of a scene case file calls it (:mod:`fiberrs.schema`). Parameters,
ranges, defaults and units: :data:`fiberrs.params.SUSPENSION_PARAMS`.

Units are those of a :class:`~fiberrs.Case`: lengths in the fiber length ``L`` (each fiber has
length 1, bead radius ``a = 1 / (2 N_F)``), forces in ``W L`` (the fiber weight ``F^G`` is
``weight``), bending modulus ``B = W L^3 / Be = 1 / Be``, stretching modulus ``S = 4 B / a^2``
(the :class:`~fiberrs.Fiber` default). The fibers lie in the plane ``z = 0``, gravity along
``-y``.

Placement is random sequential addition: fibers are placed one after the other, each at the
first random attempt that fits, and are never moved afterwards.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from . import params as P
from .case import Fiber
from .equilibrium import equilibrium_shape
from .errors import ConfigError, ErrorRecord, record
from .geometry import Obstacle, points_in_polygon
from .shapes import midpoint, straight_fiber

FloatArray = NDArray[np.float64]

__all__ = ["ATTEMPTS_PER_FIBER", "suspension"]

#: Random attempts allowed per requested fiber: the placement gives up (``ConfigError`` naming
#: ``n_fibers``) after ``ATTEMPTS_PER_FIBER * n_fibers`` attempts in all.
ATTEMPTS_PER_FIBER = 2000

#: Angles in [0, pi) at which the up-front check tries to fit a randomly oriented fiber.
_FIT_ANGLES = 1800


def suspension(
    n_fibers: int,
    n_beads: int,
    Be: float,
    region: Sequence[float],
    seed: int,
    *,
    shape: str = P.SUSPENSION_SHAPE.default,
    orientation: str = P.ORIENTATION.default,
    min_gap: float = P.MIN_GAP.default,
    obstacles: Obstacle | Iterable[Obstacle] = (),
    weight: float = P.WEIGHT_RATIO.default,
    length: float = P.SUSPENSION_LENGTH.default,
) -> list[Fiber]:
    """``n_fibers`` fibers of ``n_beads`` beads at ``Be``, placed at random in ``region``
    without overlapping one another or ``obstacles`` (units of ``L``, see the module).

    Ranges and defaults: :mod:`fiberrs.params`.

    Parameters
    ----------
    n_fibers
        number of fibers (>= 1).
    n_beads
        beads per fiber ``N_F`` (>= 3); bead radius ``a = 1 / (2 N_F)`` L.
    Be
        elasto-gravitational number ``W L^3 / B`` (> 0); ``B = 1 / Be`` in ``W L^3``.
    region
        ``(x_min, x_max, y_min, y_max)`` in ``L``: every bead centre lies inside.
    seed
        seed of :func:`numpy.random.default_rng` (>= 0). The same arguments and seed give
        the same fibers, bit for bit.
    shape
        ``"equilibrium"`` (the free-settling shape at ``Be``,
        :func:`fiberrs.simulation.equilibrium_shape`: horizontal, U-shaped) or ``"straight"``
        (:func:`fiberrs.case.straight_fiber`: touching beads along ``x``).
    orientation
        ``"random"`` (each fiber turned about ``z`` through its midpoint by an angle
        uniform in ``[0, pi)``) or ``"horizontal"`` (the shape as is).
    min_gap
        smallest surface gap in ``L`` (>= 0) between a bead of one fiber and a bead of
        another fiber or of an obstacle.
    obstacles
        :class:`~fiberrs.Obstacle` s (one or several) the fibers must clear.
    weight
        fiber weight ``F^G`` in ``W L`` (>= 0).
    length
        fiber length ``l`` in ``L`` (> 0; default 1): bead radius ``a = l / (2 N_F)``,
        bending modulus ``B = l^3 / Be`` (``Be = W l^3 / B`` with the line weight ``W = 1``),
        the shape scaled by ``l``. A mixture is two calls, the second clear of the first
        (``obstacles=[..., Obstacle.from_beads(first positions, radii)]``); fibers of the same
        material as the unit-length ones have ``weight = length``.

    Notes
    -----
    Algorithm (random sequential addition, one generator ``default_rng(seed)``): each attempt
    draws the angle (``orientation = "random"`` only) and then the midpoint uniformly in
    ``region``; it is rejected when a bead centre leaves the region, when a bead comes closer
    than ``2a + min_gap`` (centre to centre) to a bead of a fiber placed before, or closer
    than ``a + a_O + min_gap`` to an obstacle bead of radius ``a_O`` (3D distances, so every
    ring of a deep obstacle counts), or when a bead lies inside an obstacle's bead-centre
    contour; the first attempt that passes places the fiber. The distance checks use k-d trees
    (:class:`scipy.spatial.cKDTree`), so 64 fibers of 32 beads place in tens of milliseconds.
    Near the region's edges fewer angles fit, so the placed fibers there lean towards the
    edges' direction (in a region narrower than a fiber, only the angles that fit occur).

    Returns the fibers in the order placed, as :class:`~fiberrs.Fiber` s (``radius = a``,
    ``bending_modulus = 1 / Be``, ``weight``, default stretching modulus) with ``z = 0``.

    Raises :class:`~fiberrs.errors.ConfigError`, keyed by the parameter: for each argument out
    of range (all of them at once); ``region`` before placing when the request cannot fit (the
    fibers' own area, ``n_fibers L (2a + min_gap)``, exceeds the region's, which random
    addition never fills, or the fiber's bead centres span more than the region at the
    requested orientation, at every angle for ``"random"``); ``n_fibers`` when the placement
    gives up after ``ATTEMPTS_PER_FIBER * n_fibers`` attempts (how many fibers it placed, and
    what to change).
    """
    values = _validated(
        n_fibers=n_fibers,
        n_beads=n_beads,
        Be=Be,
        region=region,
        seed=seed,
        shape=shape,
        orientation=orientation,
        min_gap=min_gap,
        weight=weight,
        length=length,
    )
    obs = _obstacle_list(obstacles)
    n, nb = int(values["n_fibers"]), int(values["n_beads"])
    be, gap = float(values["Be"]), float(values["min_gap"])
    box = tuple(float(v) for v in values["region"])
    ell = float(values["length"])
    radius = ell / (2.0 * nb)
    base = ell * _shape(values["shape"], nb, be, 1.0 / (2.0 * nb))
    random = values["orientation"] == "random"
    _check_fits(n, radius, gap, box, base, random, values["shape"])
    placed = _place(n, radius, gap, box, base, random, obs, int(values["seed"]))
    bend = ell**3 / be
    return [
        Fiber(positions=r, radius=radius, bending_modulus=bend, weight=float(values["weight"]))
        for r in placed
    ]


# ----------------------------------------------------------------------------------------------
# Inputs
# ----------------------------------------------------------------------------------------------


def _validated(**given: Any) -> dict[str, Any]:
    """Every argument checked as its :class:`~fiberrs.params.Param` (one ``ConfigError`` with
    a record per bad argument)."""
    params = {p.name: p for p in P.SUSPENSION_PARAMS}
    out: dict[str, Any] = {}
    errors: list[ErrorRecord] = []
    for name, value in given.items():
        try:
            out[name] = params[name].validate(value)
        except ConfigError as exc:
            errors += exc.records
    if errors:
        raise ConfigError(errors)
    return out


def _obstacle_list(obstacles: Obstacle | Iterable[Obstacle]) -> list[Obstacle]:
    if isinstance(obstacles, Obstacle):
        return [obstacles]
    try:
        items = list(obstacles)
    except TypeError:
        raise ConfigError(
            record("obstacles", "must be a fiberrs.Obstacle or a list of them", obstacles)
        ) from None
    for i, o in enumerate(items):
        if not isinstance(o, Obstacle):
            raise ConfigError(record(f"obstacles[{i}]", "must be a fiberrs.Obstacle", o))
    return items


def _shape(shape: str, n_beads: int, Be: float, radius: float) -> FloatArray:
    """The ``(N_F, 2)`` bead offsets of the fiber shape from its midpoint (units of ``L``)."""
    if shape == "equilibrium":
        r = equilibrium_shape(n_beads, Be)
    else:
        r = straight_fiber(n_beads, radius)
    r = np.asarray(r, dtype=float)
    return np.ascontiguousarray((r - midpoint(r))[:, :2])


def _rotated(offsets: FloatArray, angle: float) -> FloatArray:
    """``offsets`` turned about ``z`` by ``angle`` (counter-clockwise)."""
    c, s = math.cos(angle), math.sin(angle)
    return offsets @ np.array([[c, s], [-s, c]])


# ----------------------------------------------------------------------------------------------
# Up-front bounds
# ----------------------------------------------------------------------------------------------


def _check_fits(
    n: int,
    radius: float,
    gap: float,
    box: tuple[float, ...],
    offsets: FloatArray,
    random: bool,
    shape: str,
) -> None:
    """Refuse (``ConfigError`` naming ``region``) a request no placement can meet."""
    x0, x1, y0, y1 = box
    width, height = x1 - x0, y1 - y0
    area = width * height
    ell = 2.0 * radius * offsets.shape[0]  # the fiber length, L = 2 a N_F
    need = n * ell * (2.0 * radius + gap)
    fix = "give a larger region, fewer n_fibers or a smaller min_gap"
    if need > area:
        raise ConfigError(
            record(
                "region",
                f"is {width:.4g} L x {height:.4g} L = {area:.4g} L^2, less than the fibers' own "
                f"area n_fibers L (2a + min_gap) = {n} x {ell:.4g} x ({2.0 * radius:.4g} + "
                f"{gap:.4g}) = "
                f"{need:.4g} L^2; {fix}",
                list(box),
            )
        )
    if not random:
        w, h = float(np.ptp(offsets[:, 0])), float(np.ptp(offsets[:, 1]))
        if w > width or h > height:
            raise ConfigError(
                record(
                    "region",
                    f"is {width:.4g} L x {height:.4g} L, smaller than a horizontal {shape} "
                    f"fiber, whose bead centres span {w:.4g} L x {h:.4g} L; give a larger "
                    'region or orientation = "random"',
                    list(box),
                )
            )
        return
    # Extents of the turned fiber on a grid of angles. Between two grid angles an extent
    # changes by at most (grid step) x (largest bead distance from the midpoint), so the
    # slack keeps this a necessary condition: a fiber refused here fits at no angle.
    angles = np.arange(_FIT_ANGLES) * (math.pi / _FIT_ANGLES)
    slack = float(np.max(np.hypot(offsets[:, 0], offsets[:, 1]))) * math.pi / _FIT_ANGLES
    spans = np.empty((_FIT_ANGLES, 2))
    step = max(1, 1_000_000 // max(offsets.shape[0], 1))
    for k in range(0, _FIT_ANGLES, step):
        c, s = np.cos(angles[k : k + step, None]), np.sin(angles[k : k + step, None])
        x = offsets[None, :, 0] * c - offsets[None, :, 1] * s
        y = offsets[None, :, 0] * s + offsets[None, :, 1] * c
        spans[k : k + step, 0] = np.ptp(x, axis=1)
        spans[k : k + step, 1] = np.ptp(y, axis=1)
    over = np.maximum(spans[:, 0] - width, spans[:, 1] - height)
    best = int(np.argmin(over))
    if over[best] > slack:
        w, h = spans[best]
        raise ConfigError(
            record(
                "region",
                f"is {width:.4g} L x {height:.4g} L: a {shape} fiber fits it at no angle (at "
                f"the best, {angles[best]:.3g} rad, its bead centres span {w:.4g} L x "
                f"{h:.4g} L); give a larger region",
                list(box),
            )
        )


# ----------------------------------------------------------------------------------------------
# Random sequential addition
# ----------------------------------------------------------------------------------------------


class _Obstacles:
    """The obstacle beads (a k-d tree) and contours (with bounding boxes) a fiber must clear."""

    def __init__(self, obstacles: Sequence[Obstacle], radius: float, gap: float) -> None:
        self.radius, self.gap = radius, gap
        self.tree: cKDTree | None = None
        self.contours: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        if not obstacles:
            return
        self.positions = np.vstack([np.asarray(o.positions, dtype=float) for o in obstacles])
        self.radii = np.concatenate([np.asarray(o.radii, dtype=float) for o in obstacles])
        self.tree = cKDTree(self.positions)
        self.reach = radius + float(np.max(self.radii)) + gap
        for o in obstacles:
            if o.has_contour:
                poly = np.asarray(o.contour, dtype=float)
                self.contours.append((poly, poly.min(axis=0), poly.max(axis=0)))

    def clear(self, beads: FloatArray) -> bool:
        """True when every bead is at least ``min_gap`` (surface to surface) from every
        obstacle bead and outside every contour."""
        if self.tree is None:
            return True
        d, _ = self.tree.query(beads, k=1, distance_upper_bound=self.reach)
        close = np.isfinite(d)
        if np.any(close):
            rows = np.flatnonzero(close)
            near_lists = self.tree.query_ball_point(beads[close], self.reach)
            for i, near in zip(rows, near_lists, strict=True):
                idx = np.asarray(near, dtype=int)
                dist = np.linalg.norm(self.positions[idx] - beads[i], axis=1)
                if np.any(dist < self.radius + self.radii[idx] + self.gap):
                    return False
        lo, hi = beads[:, :2].min(axis=0), beads[:, :2].max(axis=0)
        for poly, plo, phi in self.contours:
            if np.all(lo <= phi) and np.all(plo <= hi) and np.any(points_in_polygon(beads, poly)):
                return False
        return True


def _place(
    n: int,
    radius: float,
    gap: float,
    box: tuple[float, ...],
    offsets: FloatArray,
    random: bool,
    obstacles: Sequence[Obstacle],
    seed: int,
) -> list[FloatArray]:
    """The bead positions ``(N_F, 3)`` of each fiber placed (``ConfigError`` naming
    ``n_fibers`` when the attempts run out)."""
    x0, x1, y0, y1 = box
    rng = np.random.default_rng(seed)
    obs = _Obstacles(obstacles, radius, gap)
    contact = 2.0 * radius + gap
    zeros = np.zeros((offsets.shape[0], 1))
    placed: list[FloatArray] = []
    tree: cKDTree | None = None
    budget = ATTEMPTS_PER_FIBER * n
    attempts = 0
    while len(placed) < n and attempts < budget:
        attempts += 1
        xy = _rotated(offsets, rng.uniform(0.0, math.pi)) if random else offsets
        xy = xy + np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if xy[:, 0].min() < x0 or xy[:, 0].max() > x1:
            continue
        if xy[:, 1].min() < y0 or xy[:, 1].max() > y1:
            continue
        beads = np.hstack([xy, zeros])
        if tree is not None:
            d, _ = tree.query(beads, k=1, distance_upper_bound=contact)
            if np.any(d < contact):
                continue
        if not obs.clear(beads):
            continue
        placed.append(beads)
        tree = cKDTree(np.vstack(placed))
    if len(placed) < n:
        raise ConfigError(
            record(
                "n_fibers",
                f"placed only {len(placed)} of the n_fibers = {n} fibers in {attempts} attempts "
                f"(the limit, {ATTEMPTS_PER_FIBER} per fiber) with min_gap = {gap:.4g} L in "
                f"region [{x0:g}, {x1:g}, {y0:g}, {y1:g}]"
                + (" clear of the obstacles" if obstacles else "")
                + "; give a larger region, fewer n_fibers or a smaller min_gap",
            )
        )
    return placed
