"""Rigid bead-rod reference velocities (SPEC §6.4, A17).

The paper normalises velocities by ``V_perp``, the settling speed of the rigid fiber falling
broadside. fiberrs takes it operationally from the bead model itself: a straight rigid chain of
``N_F`` touching beads (spacing ``2a``) with RPY mobility ``M`` translates with
``U = R^{-1} F``, where ``R = sum_ij (M^{-1})_ij`` is its translational resistance. A straight
rod is fore-aft symmetric, so translation and rotation decouple and the rod does not rotate.
Units: lengths in ``L``, velocities in ``L/T = W/eta`` (``F^G = W L = 1``) unless a radius,
viscosity and weight are given.

Near a plane wall (:class:`~fiberrs.Wall`, SPEC §11.2) :func:`rigid_settling_speed` takes the
rod at a given centre and uses the Rotne–Prager–Blake mobility ``M`` of the core. A wall
couples translation and rotation, so the rod moves as a free rigid body: with ``d_i = r_i - c``
and ``A = [I; [d_i]_x]`` (6 x 3N, bead force to total force and torque about the centre ``c``),
the rigid-body resistance is ``R = A M^{-1} A^T`` (6 x 6) and ``(U, Omega) = R^{-1} (F, 0)``
(the spin about the rod's own axis, which moves no bead, left out).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from .shapes import straight_fiber
from .wall import as_wall

FloatArray = NDArray[np.float64]


@functools.lru_cache(maxsize=256)
def _resistance(n_beads: int, radius: float, viscosity: float) -> FloatArray:
    pos = straight_fiber(n_beads, radius)
    m = _core.rpy_matrix(pos, np.full(n_beads, radius), viscosity)
    rhs = np.tile(np.eye(3), (n_beads, 1))
    x = np.linalg.solve(m, rhs)
    res = x.reshape(n_beads, 3, 3).sum(axis=0)
    res.setflags(write=False)
    return res


def rigid_rod_velocity(
    n_beads: int,
    theta: float = 0.0,
    *,
    radius: float | None = None,
    viscosity: float = 1.0,
    weight: float = 1.0,
) -> FloatArray:
    """Velocity ``(U_x, U_y)`` of a rigid straight bead rod settling under its weight with its
    axis tilted by ``theta`` from the vertical ``-y`` (``theta = pi/2`` is horizontal, falling
    broadside), lower end towards ``+x``. Default units: ``L/T`` with ``a = 1/(2 N_F)``.

    For ``theta = pi/4`` and ``N_F = 75`` this is ``((V_par - V_perp)/2, -(V_par + V_perp)/2)``
    (SPEC §8.3).
    """
    if isinstance(n_beads, bool) or int(n_beads) != n_beads or n_beads < 2:
        raise ValueError(f"n_beads: must be an integer >= 2, got {n_beads!r}")
    n = int(n_beads)
    a = 0.5 / n if radius is None else float(radius)
    if not (np.isfinite(a) and a > 0):
        raise ValueError(f"radius: must be > 0, got {radius!r}")
    res = _resistance(n, a, float(viscosity))
    # Rod along x; rotate the weight into the rod frame instead of the rod.
    t_hat = np.array([np.sin(theta), -np.cos(theta)])
    n_hat = np.array([np.cos(theta), np.sin(theta)])
    force = np.array([0.0, -float(weight)])
    # In the rod frame, x is along the axis, y across it.
    f_rod = np.array([force @ t_hat, force @ n_hat, 0.0])
    u_rod = np.linalg.solve(res, f_rod)
    return u_rod[0] * t_hat + u_rod[1] * n_hat


def rigid_settling_speed(
    n_beads: int,
    *,
    orientation: str = "perpendicular",
    radius: float | None = None,
    viscosity: float = 1.0,
    weight: float = 1.0,
    wall: Any = None,
    center: ArrayLike = (0.0, 0.0, 0.0),
) -> float:
    """``V_perp`` (broadside, default) or ``V_par`` (``orientation="parallel"``, falling along its
    axis) of the rigid bead rod, SPEC §6.4. Default units ``L/T`` (``= W/eta``); for ``N_F = 75``
    ``V_perp = 0.42715`` and ``V_par/V_perp = 1.5954``.

    ``wall`` (a :class:`~fiberrs.Wall` or ``{point, normal}``; ``None``: unbounded fluid, the
    paper's reference speed): the speed ``|U|`` of the rod's centre near the wall, the rod
    centred at ``center`` (length units, those of ``radius``) along ``x`` (broadside) or ``y``
    (parallel), gravity along ``-y``, moving as a free rigid body (torque-free: a wall couples
    translation and rotation; see the module). Every bead centre must lie above the wall
    (``ValueError`` naming ``center`` otherwise).
    """
    if orientation not in ("perpendicular", "parallel"):
        raise ValueError(f"orientation: must be 'perpendicular' or 'parallel', got {orientation!r}")
    if wall is None:
        theta = np.pi / 2 if orientation == "perpendicular" else 0.0
        u = rigid_rod_velocity(n_beads, theta, radius=radius, viscosity=viscosity, weight=weight)
        return float(np.hypot(u[0], u[1]))
    return _settling_speed_near_wall(
        n_beads, orientation, radius, viscosity, weight, as_wall(wall), center
    )


def _settling_speed_near_wall(
    n_beads: int,
    orientation: str,
    radius: float | None,
    viscosity: float,
    weight: float,
    wall: Any,
    center: ArrayLike,
) -> float:
    """``|U|`` of the torque-free rigid rod near ``wall`` (see :func:`rigid_settling_speed`)."""
    if isinstance(n_beads, bool) or int(n_beads) != n_beads or n_beads < 2:
        raise ValueError(f"n_beads: must be an integer >= 2, got {n_beads!r}")
    n = int(n_beads)
    a = 0.5 / n if radius is None else float(radius)
    if not (np.isfinite(a) and a > 0):
        raise ValueError(f"radius: must be > 0, got {radius!r}")
    c = np.asarray(center, dtype=float).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center: must be 3 finite numbers, got {center!r}")
    s = straight_fiber(n, a)[:, 0]
    axis = np.array([1.0, 0.0, 0.0] if orientation == "perpendicular" else [0.0, 1.0, 0.0])
    d = s[:, None] * axis  # bead offsets from the centre
    h = wall.height(c + d)
    if np.any(h <= 0.0):
        raise ValueError(
            f"center: the rod reaches the wall (lowest bead height {float(np.min(h)):g}); every "
            "bead centre must lie above it"
        )
    m = _core.rpy_matrix(c + d, np.full(n, a), float(viscosity), wall=wall.core())
    cross = np.zeros((n, 3, 3))  # [d_i]_x, so that [d_i]_x f = d_i x f
    cross[:, 0, 1], cross[:, 0, 2] = -d[:, 2], d[:, 1]
    cross[:, 1, 0], cross[:, 1, 2] = d[:, 2], -d[:, 0]
    cross[:, 2, 0], cross[:, 2, 1] = -d[:, 1], d[:, 0]
    big_a = np.vstack([np.tile(np.eye(3), n), np.hstack(list(cross))])  # (6, 3N)
    res = big_a @ np.linalg.solve(m, big_a.T)
    # A spin about the rod's own axis moves no bead (d_i is along it): keep the two rotations
    # across the axis, so the 5 x 5 resistance is nonsingular.
    across = np.eye(3)[[k for k in range(3) if axis[k] == 0.0]].T  # (3, 2)
    basis = np.zeros((6, 5))
    basis[:3, :3] = np.eye(3)
    basis[3:, 3:] = across
    load = np.array([0.0, -float(weight), 0.0, 0.0, 0.0, 0.0])
    motion = basis @ np.linalg.solve(basis.T @ res @ basis, basis.T @ load)
    return float(np.linalg.norm(motion[:3]))
