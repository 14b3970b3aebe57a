"""Events located between frames: the extremes of the settling speed and the contact times.

The frame-based observables of :mod:`fiberrs.analysis.observables` read the stored frames only:
``speed`` differentiates the centre of mass by finite differences and a contact starts at the
first *frame* in contact, so an extreme or an event is known to a frame spacing at best (0.1 T
for most committed runs). The functions here locate them on an interpolant of the trajectory
that is exact at the frames, to the order of the interpolant, and read the speeds from the
model itself:

- the velocity of every bead at every frame is the right-hand side of the ODE, ``dR/dt =
  M_eff(R) F'(R)`` (+ the flow), from the Rust system (``res.system.velocities``), so
  ``U_cm`` at a frame is the integrator's own value (no differencing);
- its time derivative ``dU_cm/dt = (D v . v)_cm`` is the derivative of the right-hand side
  along the velocity, by a central difference ``(v(R + s v) - v(R - s v)) / 2s`` with ``s``
  moving the fastest bead by ``fd_displacement`` (the difference is even in ``s`` to second
  order, so the stiff modes that ``R + s v`` leaves the trajectory by, ``O(s^2)``, cancel);
- between frames ``U_cm(t)`` is the cubic Hermite interpolant of those values and slopes, and
  the positions the cubic Hermite interpolant of the frames and their velocities
  (:class:`scipy.interpolate.CubicHermiteSpline`). The interpolation error of either is
  ``h^4 / 384 max |f''''|`` for a frame spacing ``h``: the located extremes carry that
  estimate (``error``), with ``U''''`` from the jumps of the interpolant's third derivative
  between neighbouring intervals;
- ``V = |U_cm|`` is extreme where ``d|U|^2/dt = 2 U . U' = 0``: the real roots of that
  quintic on each interval (:func:`speed_extremes`);
- a contact edge lies between a frame out of contact and one in contact; it is located by
  bracketing the Rust contact flags (``res.system.obstacle_contacts``, the repulsion's own
  pairs) on the interpolated positions, 32 sub-samples per round, down to ``time_tol``
  (:func:`located_contact_intervals`).

So the located values are accurate to the integrator's tolerance plus the interpolation error,
which falls as ``h^4``: doubling the frame count moves them by ``1/16`` of that error
(``tests/python/test_events.py`` checks it). Contacts that begin and end between two frames
are not looked for (no frame sees them, as for :func:`~fiberrs.analysis.contact_mask`).

Units: times in ``T``, speeds in ``L/T`` (divide by :func:`~fiberrs.analysis.fiber_v_perp`
for ``V / V_perp``), as in :mod:`fiberrs.analysis.observables`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline

from .observables import (
    ResultLike,
    _all_positions,
    _bead_contacts,
    _memo,
    _runs,
    _times,
    cached_contacts,
    fiber_slice,
)

__all__ = [
    "CentreOfMassMotion",
    "LocatedExtreme",
    "SpeedExtremes",
    "center_of_mass_motion",
    "frame_velocities",
    "located_contact_intervals",
    "located_first_contact_time",
    "located_leave_time",
    "speed_extremes",
]

FloatArray = NDArray[np.float64]

#: Displacement of the fastest bead in the central difference of the velocity along itself,
#: in units of the smallest fiber bead radius.
FD_DISPLACEMENT: float = 1e-4
#: Sub-samples of a frame interval per round of the contact-edge search.
_SUBSAMPLES = 32


class CentreOfMassMotion(NamedTuple):
    """One fiber's centre-of-mass velocity and acceleration at every frame.

    ``times (n,)`` in ``T``; ``velocity (n, 3)`` ``U_cm`` in ``L/T`` (the mean of the Rust
    bead velocities); ``acceleration (n, 3)`` ``dU_cm/dt`` in ``L/T^2``.
    """

    times: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


class LocatedExtreme(NamedTuple):
    """An extreme of ``V = |U_cm|``: ``time`` (``T``), ``value`` (``L/T``), ``error`` the
    interpolation-error estimate ``h^4/384 |U''''|`` of its frame interval (``L/T``; 0 for an
    extreme at a frame), ``frame`` the frame at or before it."""

    time: float
    value: float
    error: float
    frame: int


class SpeedExtremes(NamedTuple):
    """The smallest and largest ``V`` over a time window (each a :class:`LocatedExtreme`)."""

    minimum: LocatedExtreme
    maximum: LocatedExtreme


def frame_velocities(res: ResultLike) -> FloatArray:
    """Velocity of every fiber bead at every frame, ``(n, N_F, 3)`` in ``L/T``.

    The right-hand side of the ODE at the stored positions (``res.system.velocities``: the
    constrained velocities ``M_eff F'`` plus the flow's, SPEC §4), i.e. the exact time
    derivative of the integrator's trajectory at its frames, not a finite difference of the
    frames. Computed once per :func:`~fiberrs.analysis.cached_contacts` block.
    """

    def compute() -> FloatArray:
        r = _all_positions(res)
        return np.stack([np.asarray(res.system.velocities(p), dtype=float) for p in r])

    return _memo(res, "frame_velocities", compute)


def _bead_accelerations(res: ResultLike, fd_displacement: float) -> FloatArray:
    """``d v/dt = D v . v`` of every bead at every frame, ``(n, N_F, 3)``: central difference of
    the Rust velocities along the velocity."""
    r = _all_positions(res)
    v = frame_velocities(res)
    radii = getattr(res, "fiber_radii", None)
    a = float(np.min(radii)) if radii is not None else float(getattr(res, "fiber_radius", 1.0))
    out = np.zeros_like(v)
    for k in range(r.shape[0]):
        vmax = float(np.max(np.linalg.norm(v[k], axis=1)))
        if vmax == 0.0:
            continue
        s = fd_displacement * a / vmax
        plus = np.asarray(res.system.velocities(r[k] + s * v[k]), dtype=float)
        minus = np.asarray(res.system.velocities(r[k] - s * v[k]), dtype=float)
        out[k] = (plus - minus) / (2.0 * s)
    return out


def center_of_mass_motion(
    res: ResultLike, fiber: int | None = None, *, fd_displacement: float = FD_DISPLACEMENT
) -> CentreOfMassMotion:
    """``U_cm`` and ``dU_cm/dt`` of one fiber at every frame, from the Rust velocities.

    Parameters
    ----------
    res
        a run (:class:`fiberrs.Result`, or any :class:`~fiberrs.analysis.ResultLike` with a
        ``system``).
    fiber
        which fiber of a scene (``None``: the only one).
    fd_displacement
        the fastest bead's displacement in the central difference of the velocity along
        itself, in units of the smallest fiber bead radius (> 0; default ``1e-4``).

    Returns
    -------
    CentreOfMassMotion
        ``times`` (``T``), ``velocity`` ``U_cm`` (``L/T``) and ``acceleration`` ``dU_cm/dt``
        (``L/T^2``), one row per frame.

    Raises
    ------
    ValueError
        if ``fd_displacement`` is not a finite positive number.

    Examples
    --------
    >>> import numpy as np
    >>> import fiberrs
    >>> from fiberrs import analysis
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> res = fiberrs.Simulation(case, integrator="rust").run(t_end=12.0, n_frames=49)
    >>> motion = analysis.center_of_mass_motion(res)
    >>> motion.velocity.shape, motion.acceleration.shape
    ((49, 3), (49, 3))
    >>> v0 = motion.velocity[0, 1] / res.v_perp  # slower than V_perp: the obstacle below
    >>> round(float(v0), 4)
    -0.9713
    """
    d = float(fd_displacement)
    if not math.isfinite(d) or d <= 0.0:
        raise ValueError(f"fd_displacement={fd_displacement!r} must be a finite positive number")
    sl = fiber_slice(res, fiber)
    t = _times(res)
    v = frame_velocities(res)[:, sl].mean(axis=1)
    acc = _memo(res, f"bead_accelerations:{d!r}", lambda: _bead_accelerations(res, d))
    return CentreOfMassMotion(times=t, velocity=v, acceleration=acc[:, sl].mean(axis=1))


def _interval_errors(spline: CubicHermiteSpline, t: FloatArray) -> FloatArray:
    """``h_j^4 / 384 |f''''|`` per interval ``j``: the cubic's constant third derivative
    ``6 c_0`` differenced between neighbouring intervals (the larger of the two sides)."""
    h = np.diff(t)
    third = 6.0 * np.asarray(spline.c[0], dtype=float)  # (n-1, 3)
    if h.size < 2:
        return np.zeros(h.size)
    mid = 0.5 * (h[1:] + h[:-1])
    fourth = np.linalg.norm(np.diff(third, axis=0), axis=1) / mid  # between j and j+1
    side = np.zeros(h.size)
    side[:-1] = fourth
    side[1:] = np.maximum(side[1:], fourth)
    return np.asarray(h**4 / 384.0 * side, dtype=float)


def speed_extremes(
    res: ResultLike,
    fiber: int | None = None,
    *,
    t_min: float | None = None,
    t_max: float | None = None,
    fd_displacement: float = FD_DISPLACEMENT,
) -> SpeedExtremes:
    """The smallest and largest centre-of-mass speed ``V = |U_cm|`` over ``[t_min, t_max]``,
    located between frames.

    ``U_cm(t)`` is the cubic Hermite interpolant of :func:`center_of_mass_motion` (exact
    values and slopes at the frames); on each frame interval the extremes of ``V`` are the real
    roots of ``d|U|^2/dt = 2 U . U'`` (a quintic), and the window's ends are candidates too.

    Parameters
    ----------
    res
        a run with at least two frames.
    fiber
        which fiber of a scene (``None``: the only one).
    t_min, t_max
        the window, in ``T`` (default: the whole run); e.g. the located contact interval for
        the minimum "in contact".
    fd_displacement
        see :func:`center_of_mass_motion`.

    Returns
    -------
    SpeedExtremes
        ``minimum`` and ``maximum``, each a :class:`LocatedExtreme` (time in ``T``, value in
        ``L/T``, the interpolation-error estimate, the frame at or before it).

    Raises
    ------
    ValueError
        for fewer than two frames or a window that misses the run or is empty.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs import analysis
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> res = fiberrs.Simulation(case, integrator="rust").run(t_end=12.0, n_frames=49)
    >>> ext = analysis.speed_extremes(res)
    >>> t_c = analysis.located_first_contact_time(res)
    >>> slowest = analysis.speed_extremes(res, t_min=t_c).minimum
    >>> round(slowest.value / res.v_perp, 3), round(slowest.time, 2)
    (0.386, 3.8)
    >>> round(slowest.error / res.v_perp, 4)  # interpolation error estimate, frames 0.25 T apart
    0.0017
    >>> v, c = analysis.speed(res), analysis.contact_mask(res)  # the frames only
    >>> round(float(v[c].min()) / res.v_perp, 3)
    0.414
    >>> analysis.speed_extremes(res, t_min=13.0)
    Traceback (most recent call last):
        ...
    ValueError: speed_extremes: the window [13, 12] holds no time of the run [0, 12]
    """
    t = _times(res)
    if t.size < 2:
        raise ValueError("speed_extremes: at least two frames are needed")
    lo = float(t[0]) if t_min is None else max(float(t_min), float(t[0]))
    hi = float(t[-1]) if t_max is None else min(float(t_max), float(t[-1]))
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
        raise ValueError(
            f"speed_extremes: the window [{lo:g}, {hi:g}] holds no time of the run "
            f"[{t[0]:g}, {t[-1]:g}]"
        )
    with cached_contacts(res):
        motion = center_of_mass_motion(res, fiber, fd_displacement=fd_displacement)
    spline = CubicHermiteSpline(t, motion.velocity, motion.acceleration, axis=0)
    errors = _interval_errors(spline, t)
    deriv = spline.derivative()
    candidates = [lo, hi, *[float(x) for x in t if lo < x < hi]]
    coeffs = np.asarray(spline.c, dtype=float)  # (4, n-1, 3), highest power first
    dcoeffs = np.asarray(deriv.c, dtype=float)  # (3, n-1, 3)
    first = max(int(np.searchsorted(t, lo, side="right")) - 1, 0)
    last = min(int(np.searchsorted(t, hi, side="left")), t.size - 1)
    for j in range(first, last):
        # 2 U.U' on [t_j, t_j+1] in the local variable x = t - t_j: sum over components of
        # the products of the cubic and quadratic (highest power first).
        poly = sum(np.polymul(coeffs[:, j, c], dcoeffs[:, j, c]) for c in range(3))
        roots = np.roots(np.trim_zeros(np.asarray(poly, dtype=float), "f"))
        for x in roots[np.abs(roots.imag) <= 1e-12 * max(1.0, abs(t[j + 1] - t[j]))].real:
            tt = float(t[j] + x)
            if lo <= tt <= hi and t[j] <= tt <= t[j + 1]:
                candidates.append(tt)
    times = np.asarray(candidates)
    speeds = np.linalg.norm(spline(times), axis=1)

    def located(i: int) -> LocatedExtreme:
        tt = float(times[i])
        k = min(int(np.searchsorted(t, tt, side="right")) - 1, t.size - 2)
        at_frame = bool(np.isclose(tt, t[k], rtol=0.0, atol=1e-14 * max(1.0, abs(tt))))
        if at_frame:
            err = 0.0
        else:
            err = float(errors[k])
        return LocatedExtreme(time=tt, value=float(speeds[i]), error=err, frame=k)

    return SpeedExtremes(
        minimum=located(int(np.argmin(speeds))), maximum=located(int(np.argmax(speeds)))
    )


def _contact_on(res: ResultLike, sl: slice, positions: FloatArray) -> NDArray[np.bool_]:
    """Whether the fiber ``sl`` touches an obstacle in each of the frames ``(m, N_F, 3)``
    (the Rust flags)."""
    flags = np.asarray(res.system.obstacle_contacts(positions), dtype=bool)
    return np.asarray(flags[:, sl].any(axis=1), dtype=bool)


def _edge(
    res: ResultLike, sl: slice, mask: NDArray[np.bool_], k: int, start: bool, time_tol: float
) -> float:
    """The edge of a contact between frames ``k`` and ``k + 1``: where the fiber's contact
    turns on (``start``; frame ``k`` free, ``k + 1`` in contact) or the last time it is on
    (an end; ``k`` in contact, ``k + 1`` free), bracketed to ``time_tol``.

    The positions come from the cubic Hermite interpolant of the free side, extrapolated
    into the bracket: frames ``k - 1, k`` for a start, ``k + 1, k + 2`` for an end (the
    motion there is free, so smooth; the contact side has a fast transient that an
    interpolant across the edge would smear). Where that side is not free, or its
    extrapolation does not reach the edge, the interpolant of frames ``k, k + 1`` is used.
    """
    t = _times(res)
    r = _all_positions(res)
    v = frame_velocities(res)
    spline = CubicHermiteSpline(t[k : k + 2], r[k : k + 2], v[k : k + 2], axis=0)
    j = k - 1 if start else k + 1  # the free side's interval
    if 0 <= j and j + 1 < t.size and not mask[j] and not mask[j + 1]:
        free = CubicHermiteSpline(t[j : j + 2], r[j : j + 2], v[j : j + 2], axis=0)
        far = t[k + 1] if start else t[k]
        if bool(_contact_on(res, sl, free(np.array([far])))[0]):
            spline = free
    t0, t1 = float(t[k]), float(t[k + 1])
    while t1 - t0 > time_tol:
        ts = np.linspace(t0, t1, _SUBSAMPLES + 1)
        on = _contact_on(res, sl, spline(ts))
        on[0], on[-1] = (not start), start  # the bracket's ends, as the frames say
        if start:  # the first sub-sample in contact
            i = int(np.flatnonzero(on)[0])
            t0, t1 = float(ts[i - 1]), float(ts[i])
        else:  # the last sub-sample in contact
            i = int(np.flatnonzero(on)[-1])
            t0, t1 = float(ts[i]), float(ts[i + 1])
    return t1 if start else t0


def located_contact_intervals(
    res: ResultLike, fiber: int | None = None, *, time_tol: float = 1e-9
) -> list[tuple[float, float]]:
    """``(t_start, t_end)`` of each of the fiber's obstacle contacts, the edges located
    between frames.

    Each run of contact frames of :func:`~fiberrs.analysis.contact_intervals` becomes an
    interval whose start lies between the last free frame and the first contact frame and
    whose end lies between the last contact frame and the next free one: the Rust contact
    flags (a bead within ``R_c = cutoff_factor (a_i + a_O)`` of an obstacle bead, SPEC §3.1)
    are evaluated on the cubic Hermite interpolant of the positions (frames and Rust
    velocities) and the edge bracketed to ``time_tol``. A contact at the first frame starts
    there; one still on at the last frame ends there.

    Parameters
    ----------
    res
        a run (with a ``system``).
    fiber
        which fiber of a scene (``None``: the only one).
    time_tol
        width of the final bracket, in ``T`` (> 0). The interpolation error of the positions
        (``h^4/384 |R''''|``, divided by the approach speed) is usually larger.

    Returns
    -------
    list of (float, float)
        the located intervals, in ``T``, in time order.

    Raises
    ------
    ValueError
        if ``time_tol`` is not a finite positive number.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs import analysis
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> res = fiberrs.Simulation(case, integrator="rust").run(t_end=12.0, n_frames=49)
    >>> analysis.contact_intervals(res)  # frame times, every 0.25 T
    [(3.5, 6.5)]
    >>> [(round(a, 3), round(b, 3)) for a, b in analysis.located_contact_intervals(res)]
    [(3.414, 6.744)]
    """
    tol = float(time_tol)
    if not math.isfinite(tol) or tol <= 0.0:
        raise ValueError(f"time_tol={time_tol!r} must be a finite positive number")
    sl = fiber_slice(res, fiber)
    t = _times(res)
    out = []
    with cached_contacts(res):
        mask = np.asarray(_bead_contacts(res)[:, sl].any(axis=1), dtype=bool)
        for s, e in _runs(mask):
            start = t[0] if s == 0 else _edge(res, sl, mask, s - 1, True, tol)
            end = t[-1] if e == t.size - 1 else _edge(res, sl, mask, e, False, tol)
            out.append((float(start), float(end)))
    return out


def located_first_contact_time(
    res: ResultLike, fiber: int | None = None, *, time_tol: float = 1e-9
) -> float | None:
    """Start of the fiber's first obstacle contact, located between frames (``T``), or
    ``None`` if no frame is in contact (:func:`located_contact_intervals`)."""
    intervals = located_contact_intervals(res, fiber, time_tol=time_tol)
    return intervals[0][0] if intervals else None


def located_leave_time(
    res: ResultLike, fiber: int | None = None, *, time_tol: float = 1e-9
) -> float | None:
    """End of the fiber's last obstacle contact, located between frames (``T``): the paper's
    ``t = 0`` of §3.A. ``None`` if never in contact or still in contact at the last frame (as
    :func:`~fiberrs.analysis.leave_time`)."""
    with cached_contacts(res):
        intervals = located_contact_intervals(res, fiber, time_tol=time_tol)
        if not intervals or bool(_bead_contacts(res)[-1, fiber_slice(res, fiber)].any()):
            return None
    return intervals[-1][1]
