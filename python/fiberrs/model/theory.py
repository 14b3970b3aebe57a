"""Analytic reference results: slender-body spheroid speeds and the Li et al. (2013) theory.

Units (SPEC §6.1, §6.3, A30)
----------------------------
Public quantities are in units of the fiber length ``L`` and the sedimentation time
``T = L eta / W``; velocities are in ``L/T = W/eta``. Li, Manikantan, Saintillan & Spagnolie
(2013) use the velocity unit ``W/(8 pi eta)`` and the time unit ``8 pi eta L / W = 8 pi T``
(SPEC §6.5, A8). The conversion is explicit: :data:`LI_TIME_UNIT` ``= 8 pi`` (in units of ``T``)
and :data:`LI_VELOCITY_UNIT` ``= 1/(8 pi)`` (in units of ``L/T``); ``t_li = t / LI_TIME_UNIT``.

The fiber aspect ratio enters through ``n_beads = N_F = 1/epsilon``, with ``epsilon = 2a/L``
(SPEC §0, A5, A6), so ``L/a = 2 N_F``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LI_K",
    "LI_TIME_UNIT",
    "LI_VELOCITY_UNIT",
    "LiTrajectory",
    "li2013_C",
    "li2013_c0",
    "li2013_lateral_shift",
    "li2013_reorientation_rate",
    "li2013_tail",
    "li2013_tilt",
    "li2013_trajectory",
    "li2013_velocity",
    "sbt_spheroid_v_parallel",
    "sbt_spheroid_v_perp",
]

FloatArray = NDArray[np.float64]

#: Li's time unit ``8 pi eta L / W`` expressed in units of ``T = L eta / W``.
LI_TIME_UNIT: float = 8.0 * math.pi
#: Li's velocity unit ``W / (8 pi eta)`` expressed in units of ``L/T = W/eta``.
LI_VELOCITY_UNIT: float = 1.0 / (8.0 * math.pi)
#: ``k = (1813 - 300 pi^2 + 630 ln 2) / 18000`` in ``C = 7/400 + k/c0`` (SPEC §6.5).
LI_K: float = (1813.0 - 300.0 * math.pi**2 + 630.0 * math.log(2.0)) / 18000.0


def _n_beads(n_beads: float) -> float:
    n = float(n_beads)
    if not math.isfinite(n) or n < 1.0:
        raise ValueError(f"n_beads={n_beads!r} must be a finite number >= 1 (N_F = 1/epsilon)")
    return n


def _be(Be: float) -> float:
    b = float(Be)
    if not math.isfinite(b) or b <= 0.0:
        raise ValueError(f"Be={Be!r} must be a finite positive elastogravitational number")
    return b


def _theta0(theta0: float) -> float:
    t = float(theta0)
    if not math.isfinite(t) or not 0.0 < t <= math.pi / 2:
        raise ValueError(
            f"theta0={theta0!r} must lie in (0, pi/2]: it is the tilt from -y at release "
            "(theta = pi/2 is horizontal); theta0 = 0 never reorients"
        )
    return t


def sbt_spheroid_v_perp(n_beads: float) -> float:
    """Broadside speed of a prolate spheroid by slender-body theory (SPEC §6.4), in ``L/T``.

    ``V_perp = (W / 8 pi eta) (2 ln(L/a) + 1)`` with ``L/a = 2 N_F``; equivalently
    ``(c0 + 2 + 2 ln 2) / (8 pi)`` with the paper's ``c0 = 2 ln N_F - 1``.
    """
    n = _n_beads(n_beads)
    return (2.0 * math.log(2.0 * n) + 1.0) * LI_VELOCITY_UNIT


def sbt_spheroid_v_parallel(n_beads: float) -> float:
    """Axial speed of a prolate spheroid by slender-body theory (SPEC §6.4), in ``L/T``.

    ``V_par = (W / 8 pi eta) (4 ln(L/a) - 2)`` with ``L/a = 2 N_F``.
    """
    n = _n_beads(n_beads)
    return (4.0 * math.log(2.0 * n) - 2.0) * LI_VELOCITY_UNIT


def li2013_c0(n_beads: float) -> float:
    """``c0 = ln(1/(epsilon^2 e)) = 2 ln N_F - 1`` with ``epsilon = 1/N_F`` (SPEC §6.5, A6, A33)."""
    return 2.0 * math.log(_n_beads(n_beads)) - 1.0


def li2013_C(c0: float) -> float:
    """Reorientation coefficient ``C = 7/400 + k/c0`` with :data:`LI_K` (SPEC §6.5).

    Raises ``ValueError`` when ``C <= 0`` (``c0 <= 2.25777``, i.e. ``epsilon >= 0.19615``): the
    fiber is too thick (epsilon too large) for the weak-flexibility theory.
    """
    c = float(c0)
    if not math.isfinite(c) or c <= 0.0:
        raise ValueError(f"c0={c0!r} must be finite and positive (epsilon too large)")
    value = 7.0 / 400.0 + LI_K / c
    if value <= 0.0:
        raise ValueError(
            f"C = 7/400 + k/c0 = {value:.4g} <= 0 for c0 = {c:.4g}: epsilon = 2a/L is too large "
            "for the Li et al. theory (need c0 > 2.25777, i.e. epsilon < 0.19615, N_F >= 6)"
        )
    return value


def li2013_reorientation_rate(n_beads: float, Be: float) -> float:
    """``T d ln h / dt = 2 C Be / (8 pi)`` with ``h = tan(theta)`` (SPEC §6.5), dimensionless.

    In Li's time unit (``8 pi T``) the rate is ``2 C Be``.
    """
    c0 = li2013_c0(n_beads)
    return 2.0 * li2013_C(c0) * _be(Be) / LI_TIME_UNIT


def li2013_lateral_shift(n_beads: float, Be: float, theta0: float) -> float:
    """Total lateral drift ``delta x / L = c0 beta0 / (2 C Be)``, ``beta0 = pi/2 - theta0``.

    SPEC §6.5; positive towards the side of the lower fiber end. Units of ``L``.
    """
    c0 = li2013_c0(n_beads)
    return c0 * (math.pi / 2 - _theta0(theta0)) / (2.0 * li2013_C(c0) * _be(Be))


def li2013_tail(n_beads: float, Be: float, theta_tol: float) -> float:
    """Drift left at ``theta = pi/2 - theta_tol``: ``c0 theta_tol/(2 C Be)`` (SPEC §6.6); in L."""
    tol = float(theta_tol)
    if not math.isfinite(tol) or not 0.0 <= tol < math.pi / 2:
        raise ValueError(f"theta_tol={theta_tol!r} must lie in [0, pi/2)")
    c0 = li2013_c0(n_beads)
    return c0 * tol / (2.0 * li2013_C(c0) * _be(Be))


def li2013_velocity(n_beads: float, theta: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Leading-order velocity ``(U_x, U_y)`` of a straight fiber at tilt theta, in ``L/T``.

    ``U = (W / 8 pi eta)[2 c0 cos(theta) t - c0 sin(theta) n]`` with ``t = (sin, -cos)`` and
    ``n = (cos, sin)`` (SPEC §6.5), i.e. ``U_x = c0 sin(2 theta)/2``,
    ``U_y = -c0 (1 + cos^2 theta)`` in Li's units.
    """
    c0 = li2013_c0(n_beads)
    th = np.asarray(theta, dtype=float)
    ux = 0.5 * c0 * np.sin(2.0 * th) * LI_VELOCITY_UNIT
    uy = -c0 * (1.0 + np.cos(th) ** 2) * LI_VELOCITY_UNIT
    return ux, uy


def li2013_tilt(n_beads: float, Be: float, theta0: float, t: ArrayLike) -> FloatArray:
    """Tilt ``theta(t) = arctan(tan(theta0) exp(2 C Be t / (8 pi T)))``; ``t`` in units of ``T``."""
    c0 = li2013_c0(n_beads)
    C = li2013_C(c0)
    th0 = _theta0(theta0)
    t_li = np.asarray(t, dtype=float) / LI_TIME_UNIT
    if not np.all(np.isfinite(t_li)):
        raise ValueError("t must be finite")
    # arctan(tan(th0) e^u) written as pi/2 - arctan(cot(th0) e^-u) to stay finite for large u
    u = 2.0 * C * _be(Be) * t_li
    return np.pi / 2 - np.arctan(np.exp(-u) / math.tan(th0))


class LiTrajectory(NamedTuple):
    """Li et al. trajectory: centre position ``x, y`` (units of ``L``) and tilt ``theta`` (rad)."""

    x: FloatArray
    y: FloatArray
    theta: FloatArray


def li2013_trajectory(
    n_beads: float,
    Be: float,
    theta0: float,
    t: ArrayLike,
    x0: float = 0.0,
    y0: float = 0.0,
    drift_sign: float = 1.0,
) -> LiTrajectory:
    """Closed-form Li et al. (2013) trajectory (SPEC §6.5).

    ``t`` is in units of ``T`` and converted to Li's unit: ``t_li = t / LI_TIME_UNIT``. With
    ``theta(t_li) = arctan(tan(theta0) e^{2 C Be t_li})`` and lengths in ``L``:
    ``x - x0 = drift_sign * c0 (theta - theta0) / (2 C Be)`` and
    ``y - y0 = -c0 t_li - c0 ln(sin theta / sin theta0) / (2 C Be)``.
    ``drift_sign = +1`` when the lower fiber end is on the ``+x`` side (tangent ``(sin, -cos)``).
    """
    if drift_sign not in (1, -1, 1.0, -1.0):
        raise ValueError(f"drift_sign={drift_sign!r} must be +1 or -1")
    c0 = li2013_c0(n_beads)
    C = li2013_C(c0)
    be = _be(Be)
    th0 = _theta0(theta0)
    t_arr = np.asarray(t, dtype=float)
    theta = li2013_tilt(n_beads, be, th0, t_arr)
    t_li = t_arr / LI_TIME_UNIT
    g = c0 / (2.0 * C * be)
    x = float(x0) + float(drift_sign) * g * (theta - th0)
    y = float(y0) - c0 * t_li - g * np.log(np.sin(theta) / math.sin(th0))
    return LiTrajectory(x=x, y=y, theta=theta)
