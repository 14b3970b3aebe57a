"""Rigid bead-rod reference velocities (SPEC §6.4, A17).

The paper normalises velocities by ``V_perp``, the settling speed of the rigid fiber falling
broadside. fiberrs takes it operationally from the bead model itself: a straight rigid chain of
``N_F`` touching beads (spacing ``2a``) with RPY mobility ``M`` translates with
``U = R^{-1} F``, where ``R = sum_ij (M^{-1})_ij`` is its translational resistance. A straight
rod is fore-aft symmetric, so translation and rotation decouple and the rod does not rotate.
Units: lengths in ``L``, velocities in ``L/T = W/eta`` (``F^G = W L = 1``) unless a radius,
viscosity and weight are given.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from . import _core
from .case import straight_fiber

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
) -> float:
    """``V_perp`` (broadside, default) or ``V_par`` (``orientation="parallel"``, falling along its
    axis) of the rigid bead rod, SPEC §6.4. Default units ``L/T`` (``= W/eta``); for ``N_F = 75``
    ``V_perp = 0.42715`` and ``V_par/V_perp = 1.5954``.
    """
    if orientation not in ("perpendicular", "parallel"):
        raise ValueError(f"orientation: must be 'perpendicular' or 'parallel', got {orientation!r}")
    theta = np.pi / 2 if orientation == "perpendicular" else 0.0
    u = rigid_rod_velocity(n_beads, theta, radius=radius, viscosity=viscosity, weight=weight)
    return float(np.hypot(u[0], u[1]))
