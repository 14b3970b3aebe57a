"""Post-processing of simulation results: observables of SPEC §3.3 and §6.6.

Every public function takes a result object ``res`` (see :class:`ResultLike`) with

- ``res.times`` ``(n,)`` in units of ``T = L eta / W``;
- ``res.positions`` ``(n, N_F, 3)`` fiber bead centres in units of ``L``;
- ``res.obstacle_positions`` ``(N_O, 3)`` and ``res.obstacle_radii`` ``(N_O,)`` in ``L``;
- ``res.v_perp`` (rigid broadside speed in ``L/T``);
- ``res.system``: the Rust :class:`fiberrs._core.System` of the scene. Contacts are its
  ``obstacle_contacts`` (the repulsion's own pairs, SPEC §3.1); ``res.forces(k)`` is its force
  breakdown at frame ``k`` (``System.forces``): ``repulsion`` ``(N_F, 3)`` and
  ``repulsion_tangential`` ``(N_F,)``, in units of the fiber weight ``F^G = W L``;
- optionally ``res.fiber_offsets`` (bead ``k`` of fiber ``f`` is row ``fiber_offsets[f] + k``;
  absent means one fiber) and ``res.case`` (the :class:`~fiberrs.Case` or
  :class:`~fiberrs.Scene`, for the rigid speed of fibers after the first).

Several fibers: every per-fiber function takes ``fiber=`` (an index into the result's fibers,
:func:`fiber_slice`). ``fiber=None`` (the default) means the only fiber of a one-fiber result,
so one-fiber code is unchanged; for a result with several fibers it raises
:class:`~fiberrs.errors.ConfigError` naming ``fiber`` and the allowed range (there is no
meaningful "all fibers" default for a centre of mass, a tilt or a contact time). Only
:func:`summary` covers every fiber by default: one summary per fiber.

Contacts are the costly part: every contact function evaluates the Rust query over all frames.
Inside ``with cached_contacts(res):`` it runs once for ``res`` and every call in the block reuses
its flags (:func:`summary` and :mod:`fiberrs.collective` do this for themselves); outside such a
block nothing is kept, so a result whose frames change is always seen as it is.

Velocities are in ``L/T``, angles in radians, forces in ``F^G``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from ..model.errors import ConfigError, record
from ..model.rigid import rigid_settling_speed

if TYPE_CHECKING:
    from .._core import System

__all__ = [
    "FrictionTotals",
    "LateralShift",
    "ResultLike",
    "SagWidth",
    "cached_contacts",
    "center_of_mass",
    "center_of_mass_velocity",
    "classify",
    "contact_intervals",
    "contact_mask",
    "fiber_slice",
    "fiber_v_perp",
    "first_contact_time",
    "friction_totals",
    "leave_frame",
    "leave_time",
    "lateral_shift",
    "n_fibers",
    "residence_time",
    "sag_and_width",
    "speed",
    "summary",
    "tangential_repulsion",
    "tilt_angle",
    "tilt_from_positions",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_T = TypeVar("_T")


class ResultLike(Protocol):
    """The attributes of a simulation result used here (units in the module docstring)."""

    times: FloatArray
    positions: FloatArray
    obstacle_positions: FloatArray
    obstacle_radii: FloatArray
    v_perp: float

    @property
    def system(self) -> System:
        """The Rust system of the run (contacts and forces are computed with it)."""
        ...

    def forces(self, k: int) -> Mapping[str, FloatArray]:
        """The force breakdown at frame ``k`` (see :meth:`fiberrs.Result.forces`)."""
        ...


# ----------------------------------------------------------------------------------------------
# Input access
# ----------------------------------------------------------------------------------------------


def _times(res: ResultLike) -> FloatArray:
    t = np.asarray(res.times, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError("res.times must be a non-empty 1-D array")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        raise ValueError("res.times must be strictly increasing")
    return t


def _all_positions(res: ResultLike) -> FloatArray:
    r = np.asarray(res.positions, dtype=float)
    if r.ndim != 3 or r.shape[2] != 3:
        raise ValueError(f"res.positions must have shape (n, N_F, 3), got {r.shape}")
    if r.shape[0] != np.asarray(res.times).shape[0]:
        raise ValueError("res.positions and res.times have different numbers of frames")
    return r


def _offsets(res: ResultLike) -> list[int]:
    """``[0, n_0, n_0 + n_1, ..., N_F]``: where each fiber's beads start in ``res.positions``."""
    n_beads = int(np.asarray(res.positions).shape[1])
    raw = getattr(res, "fiber_offsets", None)
    if raw is None:
        return [0, n_beads]
    offsets = [int(x) for x in raw]
    if (
        len(offsets) < 2
        or offsets[0] != 0
        or offsets[-1] != n_beads
        or any(b <= a for a, b in zip(offsets[:-1], offsets[1:], strict=True))
    ):
        raise ValueError(
            f"res.fiber_offsets: must increase from 0 to N_F = {n_beads}, got {offsets}"
        )
    return offsets


def n_fibers(res: ResultLike) -> int:
    """Number of fibers in ``res`` (1 when it has no ``fiber_offsets``)."""
    return len(_offsets(res)) - 1


def _fiber_index(res: ResultLike, fiber: int | None) -> int:
    n = n_fibers(res)
    allowed = f"an integer in [0, {n - 1}]"
    if fiber is None:
        if n == 1:
            return 0
        raise ConfigError(
            record("fiber", f"must be given for a result with {n} fibers: {allowed}", fiber)
        )
    if isinstance(fiber, bool) or not isinstance(fiber, (int, np.integer)) or not 0 <= fiber < n:
        raise ConfigError(record("fiber", f"must be {allowed}", fiber))
    return int(fiber)


def fiber_slice(res: ResultLike, fiber: int | None = None) -> slice:
    """The beads of fiber ``fiber`` along axis 1 of ``res.positions`` (``res.positions[:, s]``).

    ``fiber=None`` is the only fiber of a one-fiber result; with several fibers it must be given
    (:class:`~fiberrs.errors.ConfigError` otherwise, or for an index outside ``[0, n - 1]``).
    """
    k = _fiber_index(res, fiber)
    offsets = _offsets(res)
    return slice(offsets[k], offsets[k + 1])


def _positions(res: ResultLike, fiber: int | None) -> FloatArray:
    """``(n, N_k, 3)`` bead positions of one fiber."""
    return _all_positions(res)[:, fiber_slice(res, fiber)]


def fiber_v_perp(res: ResultLike, fiber: int | None = None) -> float:
    """``V_perp`` of one fiber: the rigid broadside settling speed of a straight rod of its beads
    (SPEC §6.4), in ``L/T`` for a Case. ``res.v_perp`` for the first fiber (that is what it
    holds); for another, computed from the scene's fiber (``res.case.fibers[k]``)."""
    k = _fiber_index(res, fiber)
    if k == 0:
        return float(res.v_perp)

    scene: Any = getattr(res, "case", None)
    fibers = getattr(scene, "fibers", None)
    if fibers is None or len(fibers) != n_fibers(res):
        raise ValueError(
            f"res.case: the rigid speed of fiber {k} needs the scene with its fibers, got "
            f"{type(scene).__name__}"
        )
    f = fibers[k]
    return rigid_settling_speed(
        f.n_beads, radius=f.radius, viscosity=scene.viscosity, weight=f.weight
    )


def _frame(res: ResultLike, k: int) -> int:
    n = np.asarray(res.times).shape[0]
    kk = int(k)
    if kk < 0:
        kk += n
    if not 0 <= kk < n:
        raise IndexError(f"frame {k} out of range for {n} frames")
    return kk


def _obstacles(res: ResultLike) -> tuple[FloatArray, FloatArray]:
    p = np.asarray(res.obstacle_positions, dtype=float).reshape(-1, 3)
    r = np.asarray(res.obstacle_radii, dtype=float).reshape(-1)
    if r.shape[0] != p.shape[0]:
        raise ValueError("res.obstacle_positions and res.obstacle_radii disagree in length")
    return p, r


# ----------------------------------------------------------------------------------------------
# Kinematics
# ----------------------------------------------------------------------------------------------


def center_of_mass(res: ResultLike, fiber: int | None = None) -> FloatArray:
    """Centre of mass ``x_cm``: mean of the fiber's bead positions, ``(n, 3)`` in L (SPEC §6.6)."""
    return _positions(res, fiber).mean(axis=1)


def center_of_mass_velocity(res: ResultLike, fiber: int | None = None) -> FloatArray:
    """``U_cm = d x_cm / dt`` of one fiber by second-order finite differences, ``(n, 3)`` in
    ``L/T``.

    Central differences inside, second-order one-sided at both ends (``numpy.gradient`` with
    ``edge_order=2``, valid on non-uniform time grids). Two frames give a first-order slope.
    """
    t = _times(res)
    x = center_of_mass(res, fiber)
    if t.size < 2:
        raise ValueError("at least two frames are needed to differentiate in time")
    return np.gradient(x, t, axis=0, edge_order=2 if t.size >= 3 else 1)


def speed(res: ResultLike, fiber: int | None = None) -> FloatArray:
    """``V = |U_cm|`` of one fiber (SPEC §6.6, A21), ``(n,)`` in ``L/T``; divide by
    ``res.v_perp`` for Fig. 2."""
    return np.linalg.norm(center_of_mass_velocity(res, fiber), axis=1)


def tilt_from_positions(positions: FloatArray) -> FloatArray:
    """Midpoint tilt ``theta = arccos |t . y|`` in ``[0, pi/2]`` for one fiber's beads, shapes
    ``(..., N_F, 3)``.

    SPEC §6.6, A18: for odd ``N_F`` the tangent is ``r_{m+1} - r_{m-1}`` around the middle bead
    ``m = (N_F - 1)/2`` (0-based); for even ``N_F`` it is the middle bond ``r_{N/2} - r_{N/2-1}``.
    ``theta = 0`` is vertical, ``pi/2`` horizontal.
    """
    r = np.asarray(positions, dtype=float)
    n = r.shape[-2]
    if n < 2:
        raise ValueError("the tilt needs at least two fiber beads")
    if n % 2:
        m = (n - 1) // 2
        tvec = r[..., m + 1, :] - r[..., m - 1, :]
    else:
        tvec = r[..., n // 2, :] - r[..., n // 2 - 1, :]
    norm = np.linalg.norm(tvec, axis=-1)
    cos = np.clip(np.abs(tvec[..., 1]) / norm, 0.0, 1.0)
    return np.arccos(cos)


def tilt_angle(res: ResultLike, fiber: int | None = None) -> FloatArray:
    """Midpoint tilt ``theta(t)`` of one fiber from ``-y`` (SPEC §6.6), ``(n,)`` in radians, in
    ``[0, pi/2]``, from that fiber's own beads."""
    return tilt_from_positions(_positions(res, fiber))


# ----------------------------------------------------------------------------------------------
# Contacts
# ----------------------------------------------------------------------------------------------


class _Scopes(threading.local):
    """The results inside a :func:`cached_contacts` block of this thread: ``id(res)`` to
    ``(res, memo)``. The entry holds ``res`` itself, so its ``id`` cannot be reused while the
    block lasts."""

    def __init__(self) -> None:
        self.open: dict[int, tuple[Any, dict[str, Any]]] = {}


_SCOPES = _Scopes()


@contextmanager
def cached_contacts(res: ResultLike) -> Iterator[None]:
    """Within the block, the contact queries of ``res`` run once and are reused.

    The Rust ``res.system.obstacle_contacts`` over all frames (and other per-result quantities
    of :mod:`fiberrs.collective`, e.g. the fiber-fiber contacts) is computed on first use inside
    the block and kept until the block ends; every :func:`contact_mask`, :func:`classify`,
    :func:`residence_time`, :func:`lateral_shift` ... of ``res`` in the block reads it. Results
    are unchanged (the same flags); the frames of ``res`` must not change inside the block.
    Blocks nest (an inner block of the same result shares the outer one's flags); the cache is
    per thread. Outside any block nothing is cached.
    """
    key = id(res)
    entry = _SCOPES.open.get(key)
    if entry is not None and entry[0] is res:
        yield
        return
    _SCOPES.open[key] = (res, {})
    try:
        yield
    finally:
        _SCOPES.open.pop(key, None)


def _memo(res: ResultLike, name: str, compute: Callable[[], _T]) -> _T:
    """``compute()``, kept under ``name`` while ``res`` is inside a :func:`cached_contacts`
    block (computed every time otherwise)."""
    entry = _SCOPES.open.get(id(res))
    if entry is None or entry[0] is not res:
        return compute()
    memo = entry[1]
    if name not in memo:
        memo[name] = compute()
    return cast(_T, memo[name])


def _bead_contacts(res: ResultLike) -> BoolArray:
    """``(n, N_F)`` per-bead obstacle contact flags of every frame (one Rust call; cached inside
    :func:`cached_contacts`)."""

    def compute() -> BoolArray:
        r = _all_positions(res)
        flags = np.asarray(res.system.obstacle_contacts(r), dtype=bool)
        if flags.shape != r.shape[:2]:
            raise ValueError(
                f"res.system.obstacle_contacts: expected shape {r.shape[:2]}, got {flags.shape}"
            )
        return flags

    return _memo(res, "obstacle_contacts", compute)


def contact_mask(res: ResultLike, fiber: int | None = None) -> BoolArray:
    """Per-frame contact flag ``(n,)``: any bead of the fiber closer than ``R_c`` to an obstacle
    bead.

    ``R_c = cutoff_factor (a_i + a_O)`` with the fiber's own bead radius ``a_i`` (SPEC §3.1),
    i.e. exactly the frames where an obstacle pushes on the fiber: the per-bead flags are the
    Rust ``res.system.obstacle_contacts`` over all frames at once (the repulsion's own pair
    search, frames in parallel), evaluated once per :func:`cached_contacts` block.
    """
    sl = fiber_slice(res, fiber)
    return np.asarray(_bead_contacts(res)[:, sl].any(axis=1), dtype=bool)


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    """Inclusive ``(first, last)`` frame indices of the runs of ``True`` in ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(s), int(e) - 1) for s, e in zip(edges[::2], edges[1::2], strict=True)]


def contact_intervals(res: ResultLike, fiber: int | None = None) -> list[tuple[float, float]]:
    """``(t_start, t_end)`` (units of ``T``) of each run of consecutive contact frames of one
    fiber.

    Both ends are frame times of contact frames, so a single-frame contact gives
    ``t_start == t_end``.
    """
    t = _times(res)
    return [(float(t[s]), float(t[e])) for s, e in _runs(contact_mask(res, fiber))]


def first_contact_time(res: ResultLike, fiber: int | None = None) -> float | None:
    """Time of the fiber's first contact frame (units of ``T``), or ``None`` if never in
    contact."""
    idx = np.flatnonzero(contact_mask(res, fiber))
    return float(_times(res)[idx[0]]) if idx.size else None


def leave_frame(res: ResultLike, fiber: int | None = None) -> int | None:
    """Index of the fiber's last contact frame, after which the repulsion vanishes for good
    (SPEC §6.6).

    ``None`` if the fiber never touched an obstacle **or** is still in contact at the last frame
    (it has not left; use :func:`contact_mask` to tell the two apart).
    """
    mask = contact_mask(res, fiber)
    idx = np.flatnonzero(mask)
    if idx.size == 0 or idx[-1] == mask.size - 1:
        return None
    return int(idx[-1])


def leave_time(res: ResultLike, fiber: int | None = None) -> float | None:
    """Time (units of ``T``) of :func:`leave_frame` — the paper's ``t = 0`` of §3.A (A19)."""
    k = leave_frame(res, fiber)
    return None if k is None else float(_times(res)[k])


def residence_time(res: ResultLike, fiber: int | None = None) -> float | None:
    """Time between the fiber's first and last obstacle contact frames (SPEC §6.6, A25), in
    ``T``.

    ``None`` if never in contact. For a fiber still in contact at the end this is a lower bound.
    """
    idx = np.flatnonzero(contact_mask(res, fiber))
    if idx.size == 0:
        return None
    t = _times(res)
    return float(t[idx[-1]] - t[idx[0]])


# ----------------------------------------------------------------------------------------------
# Lateral shift (SPEC §6.6, A19-A20)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LateralShift:
    """Lateral drift after leaving the obstacle; lengths in ``L``, times in ``T``, angles in rad.

    ``delta_x = x_cm(stop) - x_cm(leave) + tail`` (signed), ``abs = |delta_x|``;
    ``delta_x_raw`` excludes the tail. ``theta0`` is the tilt at the leave frame and
    ``beta0 = pi/2 - theta0``. ``converged`` is ``False`` when the tilt never exceeded
    ``pi/2 - theta_tol`` (then ``stop_frame`` is the last frame and no tail is added).
    """

    delta_x: float
    abs: float
    delta_x_raw: float
    tail: float
    theta0: float
    beta0: float
    leave_frame: int
    leave_time: float
    stop_frame: int
    stop_time: float
    theta_stop: float
    theta_tol: float
    converged: bool


def _backward_derivative(t: FloatArray, f: FloatArray, k: int) -> float:
    """Second-order backward difference ``f'(t_k)`` on a non-uniform grid (first order if k=1)."""
    if k >= 2:
        h1 = t[k] - t[k - 1]
        h2 = t[k - 1] - t[k - 2]
        return float(
            f[k] * (2.0 * h1 + h2) / (h1 * (h1 + h2))
            - f[k - 1] * (h1 + h2) / (h1 * h2)
            + f[k - 2] * h1 / (h2 * (h1 + h2))
        )
    return float((f[k] - f[k - 1]) / (t[k] - t[k - 1]))


def lateral_shift(
    res: ResultLike, theta_tol: float = 2e-3, tail: bool = True, *, fiber: int | None = None
) -> LateralShift:
    """Lateral shift ``delta x`` of one fiber between leaving the obstacle and reaching
    horizontal (SPEC §6.6).

    The shift runs from the leave frame (last contact) to the first later frame with
    ``theta > pi/2 - theta_tol``. With ``tail=True`` the remaining drift is added as
    ``(dx_cm/dtheta)|_stop * (pi/2 - theta_stop)`` with both rates from second-order backward
    differences; near ``theta = pi/2`` both rates are linear in ``pi/2 - theta`` so their ratio is
    constant (for the Li theory it is exactly ``c0/(2 C Be)``). SPEC writes the remaining angle as
    ``theta_tol``; the actual remaining angle ``pi/2 - theta_stop <= theta_tol`` is used here.

    Parameters
    ----------
    res
        a run (:class:`fiberrs.Result`, or any :class:`ResultLike`).
    theta_tol
        the fiber counts as horizontal once ``theta > pi/2 - theta_tol`` (radians, in
        ``(0, pi/2)``).
    tail
        add the remaining drift to horizontal, extrapolated from the stop frame.
    fiber
        which fiber of a scene (default: the first).

    Returns
    -------
    LateralShift
        ``delta_x`` (units of ``L``; ``abs`` its size, ``delta_x_raw`` and ``tail`` its
        parts), the angles ``theta0`` and ``beta0`` at the leave frame, the leave and stop
        frames and times, and ``converged``: ``False`` if the fiber had not reached horizontal
        by the end of the run (then ``delta_x`` is the drift so far).

    Raises
    ------
    ValueError
        if the fiber never touched an obstacle or never left it, or ``theta_tol`` is not in
        ``(0, pi/2)``.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs import analysis
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> res = fiberrs.Simulation(case, integrator="rust").run(t_end=12.0, n_frames=49)
    >>> shift = analysis.lateral_shift(res)
    >>> round(shift.delta_x, 2), shift.leave_time, shift.converged
    (0.32, 6.5, False)
    >>> missed = fiberrs.Simulation(case.replace(Dx_over_L=3.0), integrator="rust").run(2.0, 5)
    >>> analysis.lateral_shift(missed)
    Traceback (most recent call last):
        ...
    ValueError: no lateral shift: the fiber never touched an obstacle (see classify())
    """
    tol = float(theta_tol)
    if not math.isfinite(tol) or not 0.0 < tol < math.pi / 2:
        raise ValueError(f"theta_tol={theta_tol!r} must lie in (0, pi/2)")
    kl = leave_frame(res, fiber)
    if kl is None:
        mask = contact_mask(res, fiber)
        what = "never touched an obstacle" if not mask.any() else "is still in contact at the end"
        raise ValueError(f"no lateral shift: the fiber {what} (see classify())")
    t = _times(res)
    x = center_of_mass(res, fiber)[:, 0]
    th = tilt_angle(res, fiber)
    above = np.flatnonzero(th[kl:] > math.pi / 2 - tol)
    converged = bool(above.size)
    ks = kl + int(above[0]) if converged else t.size - 1
    raw = float(x[ks] - x[kl])
    tail_val = 0.0
    if tail and converged and ks > kl:
        dth = _backward_derivative(t, th, ks)
        if dth > 0.0:
            tail_val = _backward_derivative(t, x, ks) / dth * (math.pi / 2 - float(th[ks]))
    dx = raw + tail_val
    return LateralShift(
        delta_x=dx,
        abs=abs(dx),
        delta_x_raw=raw,
        tail=tail_val,
        theta0=float(th[kl]),
        beta0=math.pi / 2 - float(th[kl]),
        leave_frame=kl,
        leave_time=float(t[kl]),
        stop_frame=ks,
        stop_time=float(t[ks]),
        theta_stop=float(th[ks]),
        theta_tol=tol,
        converged=converged,
    )


# ----------------------------------------------------------------------------------------------
# Classification (SPEC §6.6, A23)
# ----------------------------------------------------------------------------------------------


def classify(
    res: ResultLike,
    *,
    fiber: int | None = None,
    speed_tol: float = 1e-3,
    window: float = 5.0,
    min_free_time: float = 1.0,
) -> str:
    """Outcome of one fiber: ``"glided"``, ``"trapped"``, ``"no_contact"`` or ``"undecided"``.

    - ``"trapped"``: every frame of the last ``window`` (units of ``T``, default 5) is in contact
      and ``|U_cm| < speed_tol * V_perp`` (default ``1e-3``, ``V_perp`` the fiber's own rigid
      broadside speed) there (SPEC §6.6).
    - ``"glided"``: the fiber touched an obstacle, left it, and stayed free for at least
      ``min_free_time`` (units of ``T``) until the end of the run.
    - ``"no_contact"``: it never touched an obstacle and at the last frame all its beads are below
      the lowest obstacle bead surface (it has passed the obstacles), or there are no obstacles.
    - ``"undecided"``: the run is too short to tell — still in contact but moving or in contact
      for less than ``window``; left less than ``min_free_time`` ago; or not yet reached the
      obstacles without contact. Rerun longer instead of guessing.

    Parameters
    ----------
    res
        a run (:class:`fiberrs.Result`, or any :class:`ResultLike`).
    fiber
        which fiber of a scene (default: the first).
    speed_tol
        a trapped fiber's largest centre-of-mass speed, in units of its ``V_perp`` (> 0).
    window
        how long a trapped fiber must have been in contact and still (units of ``T``, > 0).
    min_free_time
        how long a gliding fiber must have been free of the obstacle (units of ``T``, >= 0).

    Returns
    -------
    str
        ``"glided"``, ``"trapped"``, ``"no_contact"`` or ``"undecided"``.

    Raises
    ------
    ValueError
        if ``speed_tol`` or ``window`` is not a finite positive number, or ``min_free_time``
        not finite and ``>= 0``.

    Examples
    --------
    >>> import fiberrs
    >>> from fiberrs import analysis
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> res = fiberrs.Simulation(case, integrator="rust").run(t_end=12.0, n_frames=49)
    >>> analysis.classify(res)
    'glided'
    >>> analysis.classify(res, min_free_time=10.0)  # free for 5.5 T only: too short to tell
    'undecided'
    >>> analysis.classify(res, window=0.0)
    Traceback (most recent call last):
        ...
    ValueError: window=0.0 must be a finite positive number
    """
    for name, v in (("speed_tol", speed_tol), ("window", window)):
        if not math.isfinite(float(v)) or float(v) <= 0.0:
            raise ValueError(f"{name}={v!r} must be a finite positive number")
    if not math.isfinite(float(min_free_time)) or float(min_free_time) < 0.0:
        raise ValueError(f"min_free_time={min_free_time!r} must be finite and >= 0")
    t = _times(res)
    mask = contact_mask(res, fiber)
    obs, rad = _obstacles(res)
    if not mask.any():
        if obs.shape[0] == 0:
            return "no_contact"
        fiber_top = float(np.max(_positions(res, fiber)[-1, :, 1]))
        obstacle_bottom = float(np.min(obs[:, 1] - rad))
        return "no_contact" if fiber_top < obstacle_bottom else "undecided"
    if mask[-1]:
        if t[-1] - t[0] < window or t.size < 3:
            return "undecided"
        sel = t >= t[-1] - window
        vel = speed(res, fiber)
        if mask[sel].all() and float(np.max(vel[sel])) < speed_tol * fiber_v_perp(res, fiber):
            return "trapped"
        return "undecided"
    kl = int(np.flatnonzero(mask)[-1])
    return "glided" if t[-1] - t[kl] >= min_free_time else "undecided"


# ----------------------------------------------------------------------------------------------
# Friction (SPEC §3.3, A22)
# ----------------------------------------------------------------------------------------------


def tangential_repulsion(res: ResultLike, k: int, fiber: int | None = None) -> FloatArray:
    """Profile ``F^R_i . tau_i / F^G`` along one fiber at frame ``k`` (SPEC §3.3), ``(N_k,)``.

    Read from the Rust force breakdown (``res.forces(k)["repulsion_tangential"]``): ``F^R_i`` is
    the total repulsion on bead ``i`` (units of ``F^G``) and ``tau_i`` the fiber's own
    central-difference unit tangent, one-sided at its ends. The sign follows the bead numbering
    (positive = towards higher bead index).
    """
    kk = _frame(res, k)
    sl = fiber_slice(res, fiber)
    n_beads = int(np.asarray(res.positions).shape[1])
    prof = np.asarray(res.forces(kk)["repulsion_tangential"], dtype=float)
    if prof.shape != (n_beads,):
        raise ValueError(
            f"res.forces({kk})['repulsion_tangential'] must have shape ({n_beads},), "
            f"got {prof.shape}"
        )
    return prof[sl]


class FrictionTotals(NamedTuple):
    """Signed ``sum_i F^R_{tau,i}`` and absolute ``sum_i |F^R_{tau,i}|``, in units of ``F^G``."""

    signed: float
    absolute: float


def friction_totals(res: ResultLike, k: int, fiber: int | None = None) -> FrictionTotals:
    """Totals of one fiber's tangential repulsion at frame ``k`` (SPEC §3.3, A22), units of
    ``F^G``."""
    prof = tangential_repulsion(res, k, fiber)
    return FrictionTotals(signed=float(np.sum(prof)), absolute=float(np.sum(np.abs(prof))))


# ----------------------------------------------------------------------------------------------
# Shape (SPEC §8.4)
# ----------------------------------------------------------------------------------------------


class SagWidth(NamedTuple):
    """Sag ``(y_1 + y_N)/2 - y_mid`` and width ``|x_N - x_1|`` in units of ``L``."""

    sag: float
    width: float


def sag_and_width(res: ResultLike, k: int = -1, fiber: int | None = None) -> SagWidth:
    """Sag and width of one fiber at frame ``k`` (SPEC §8.4), units of ``L``.

    ``sag = (y_1 + y_{N_F})/2 - y_mid`` (positive for a U with the ends up), with ``y_mid`` the
    middle bead (odd ``N_F``) or the mean of the two middle beads (even ``N_F``);
    ``width = |x_{N_F} - x_1|`` between bead centres (rigid value ``(N_F - 1)/N_F``). The absolute
    value makes the width independent of the bead numbering direction.
    """
    r = _positions(res, fiber)[_frame(res, k)]
    n = r.shape[0]
    y = r[:, 1]
    y_mid = y[(n - 1) // 2] if n % 2 else 0.5 * (y[n // 2 - 1] + y[n // 2])
    return SagWidth(sag=float(0.5 * (y[0] + y[-1]) - y_mid), width=float(abs(r[-1, 0] - r[0, 0])))


# ----------------------------------------------------------------------------------------------
# Summary
# ----------------------------------------------------------------------------------------------


def _clean(v: Any) -> Any:
    if v is None or isinstance(v, (str, bool)):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    return f if math.isfinite(f) else None


def summary(
    res: ResultLike,
    *,
    fiber: int | None = None,
    theta_tol: float = 2e-3,
    speed_tol: float = 1e-3,
    window: float = 5.0,
    min_free_time: float = 1.0,
    friction: bool = True,
) -> dict[str, Any] | list[dict[str, Any]]:
    """JSON-serialisable scalars of a run (floats, ints, bools, str or ``None``).

    One fiber (or ``fiber=k``): one dict. Several fibers and ``fiber=None``: a list with one
    dict per fiber, in fiber order, each with a ``fiber`` key (its index) first.

    Keys: ``outcome`` (:func:`classify`), frame count and final time, first contact, leave and
    residence times, the :class:`LateralShift` fields prefixed ``shift_`` (``None`` when no
    shift is defined; ``shift_delta_x = 0`` for a trapped fiber, SPEC §6.6), speed ratios
    ``V/V_perp`` (initial, final, min, max; the fiber's own ``V_perp``), final centre of mass
    and tilt, final sag and width, and with ``friction=True`` the contact frame with the
    largest ``sum |F^R_tau|/F^G``. The obstacle contacts are computed once for all fibers
    (:func:`cached_contacts`).
    """
    options = {
        "theta_tol": theta_tol,
        "speed_tol": speed_tol,
        "window": window,
        "min_free_time": min_free_time,
        "friction": friction,
    }
    n = n_fibers(res)
    with cached_contacts(res):
        if fiber is not None or n == 1:
            return _fiber_summary(res, fiber, **options)  # type: ignore[arg-type]
        return [
            {"fiber": k, **_fiber_summary(res, k, **options)}  # type: ignore[arg-type]
            for k in range(n)
        ]


def _fiber_summary(
    res: ResultLike,
    fiber: int | None,
    *,
    theta_tol: float,
    speed_tol: float,
    window: float,
    min_free_time: float,
    friction: bool,
) -> dict[str, Any]:
    """The :func:`summary` of one fiber."""
    t = _times(res)
    outcome = classify(
        res, fiber=fiber, speed_tol=speed_tol, window=window, min_free_time=min_free_time
    )
    out: dict[str, Any] = {
        "outcome": outcome,
        "n_frames": int(t.size),
        "t_end": float(t[-1]),
        "first_contact_time": first_contact_time(res, fiber),
        "leave_time": leave_time(res, fiber),
        "residence_time": residence_time(res, fiber),
    }
    shift_keys = [f"shift_{k}" for k in LateralShift.__dataclass_fields__]
    try:
        shift = lateral_shift(res, theta_tol=theta_tol, fiber=fiber)
        out.update({f"shift_{k}": _clean(v) for k, v in asdict(shift).items()})
    except ValueError:
        out.update(dict.fromkeys(shift_keys))
        if outcome == "trapped":
            out["shift_delta_x"] = 0.0
            out["shift_abs"] = 0.0
    if t.size >= 2:
        ratio = speed(res, fiber) / fiber_v_perp(res, fiber)
        out.update(
            speed_ratio_initial=float(ratio[0]),
            speed_ratio_final=float(ratio[-1]),
            speed_ratio_min=float(np.min(ratio)),
            speed_ratio_max=float(np.max(ratio)),
        )
    xcm = center_of_mass(res, fiber)[-1]
    sw = sag_and_width(res, -1, fiber)
    out.update(
        x_cm_final=float(xcm[0]),
        y_cm_final=float(xcm[1]),
        tilt_final=float(tilt_angle(res, fiber)[-1]),
        sag_final=sw.sag,
        width_final=sw.width,
    )
    if friction:
        best: tuple[float, float, float] | None = None
        for k in np.flatnonzero(contact_mask(res, fiber)):
            tot = friction_totals(res, int(k), fiber)
            if best is None or tot.absolute > best[1]:
                best = (tot.signed, tot.absolute, float(t[k]))
        out.update(
            friction_signed_at_max=None if best is None else best[0],
            friction_abs_max=None if best is None else best[1],
            friction_max_time=None if best is None else best[2],
        )
    return {k: _clean(v) for k, v in out.items()}
