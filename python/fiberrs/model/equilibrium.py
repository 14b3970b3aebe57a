"""The initial fiber shape (SPEC §6.6): the free-settling equilibrium shape at a given
``Be``, computed on the Rust system of one fiber with no obstacle (:func:`build_system`)
stepped by scipy's BDF, cached in memory and on disk; and a case's initial positions."""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import BDF

from .case import Case
from .errors import SimulationError
from .shapes import midpoint, straight_fiber
from .system import build_system, single_threaded_blas, use_rust_lu

FloatArray = NDArray[np.float64]
log = logging.getLogger("fiberrs")

__all__ = ["equilibrium_shape", "initial_positions"]

_EQUILIBRIUM_CACHE: dict[tuple[int, float], FloatArray] = {}
_EQUILIBRIUM_VERSION = 1


def _cache_dir() -> Path | None:
    root = os.environ.get("FIBERRS_CACHE_DIR")
    if root == "":
        return None
    path = Path(root) if root else Path.home() / ".cache" / "fiberrs"
    return path / "equilibrium"


def equilibrium_shape(
    n_beads: int,
    Be: float,
    *,
    t_settle: float = 40.0,
    check_every: float = 5.0,
    t_max: float = 200.0,
    tol: float = 1e-4,
    use_cache: bool = True,
) -> FloatArray:
    """Free-settling equilibrium shape at ``Be`` (SPEC §6.6), ``(N_F, 3)`` with its midpoint at
    the origin, in units of ``L``.

    A straight horizontal fiber settles with no obstacle; after ``t_settle`` T the speed ``V`` is
    checked every ``check_every`` T until it changes by less than ``tol`` (relative) and the
    shape by less than ``tol L``. Cached per ``(N_F, Be)`` in memory and on disk
    (``$FIBERRS_CACHE_DIR`` or ``~/.cache/fiberrs``; set the variable to the empty string to
    disable the disk cache) so sweeps do not redo it.
    """
    key = (int(n_beads), float(Be))
    if use_cache and key in _EQUILIBRIUM_CACHE:
        return _EQUILIBRIUM_CACHE[key].copy()
    path = None
    directory = _cache_dir() if use_cache else None
    if directory is not None:
        path = directory / f"v{_EQUILIBRIUM_VERSION}_N{key[0]}_Be{key[1]!r}.npy"
        if path.exists():
            try:
                shape = np.load(path)
                if shape.shape == (key[0], 3) and np.all(np.isfinite(shape)):
                    _EQUILIBRIUM_CACHE[key] = shape
                    return shape.copy()
            except (OSError, ValueError):
                log.warning("ignoring unreadable equilibrium cache file %s", path)
    free = Case(
        n_beads=key[0], Be=key[1], with_obstacle=False, initial_shape="straight", Dy_over_L=0.0
    )
    start = initial_positions(free)  # straight
    system = build_system(free.scene(start))
    pos, t = _settle(system, start, 0.0, t_settle), t_settle
    speed = _com_speed(system, pos)
    while True:
        new_pos = _settle(system, pos, t, t + check_every)
        new_speed = _com_speed(system, new_pos)
        shape_change = np.max(np.abs((new_pos - midpoint(new_pos)) - (pos - midpoint(pos))))
        pos, t = new_pos, t + check_every
        if abs(new_speed - speed) <= tol * speed and shape_change <= tol:
            break
        speed = new_speed
        if t >= t_max:
            log.warning("equilibrium shape N_F=%d Be=%g not stationary after %g T", *key, t)
            break
    shape = pos - midpoint(pos)
    _EQUILIBRIUM_CACHE[key] = shape
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npy", delete=False) as fh:
                np.save(fh, shape)
            os.replace(fh.name, path)
        except OSError as exc:
            log.warning("could not write equilibrium cache %s: %s", path, exc)
    return shape.copy()


#: BDF tolerances of the settling run (relative; absolute in units of ``L``): tighter than a
#: run's (SPEC A27), the shape is reused by every run that starts from it.
SETTLE_RTOL = 1e-8
SETTLE_ATOL = 1e-10


def _settle(system: Any, positions: FloatArray, t_start: float, t_end: float) -> FloatArray:
    """Bead positions ``(N_F, 3)`` at ``t_end`` (units of ``T``) of the free fiber started at
    ``positions`` at ``t_start``: scipy's BDF on the Rust right-hand side and Jacobian
    (``rtol = 1e-8``, ``atol = 1e-10 L``), factorised by the Rust LU with single-threaded
    BLAS, stepped until it reaches ``t_end`` exactly (its last step ends there)."""
    y0 = np.asarray(system.state_from_positions(positions), dtype=float)
    with single_threaded_blas():
        solver = BDF(
            system.rhs,
            t_start,
            y0,
            t_end,
            jac=system.jacobian,
            rtol=SETTLE_RTOL,
            atol=SETTLE_ATOL,
        )
        use_rust_lu(solver)
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise SimulationError(
                    f"the equilibrium shape's settling run failed at t = {solver.t:g} T: {message}",
                    time=float(solver.t),
                )
    return np.asarray(system.positions_from_state(solver.y), dtype=float)


def _com_speed(system: Any, positions: FloatArray) -> float:
    """Speed ``|U_c|`` (``L / T``) of the fiber's centre of mass, the mean bead velocity."""
    return float(np.linalg.norm(np.asarray(system.velocities(positions)).mean(axis=0)))


def initial_positions(case: Case) -> FloatArray:
    """Initial fiber positions of a case: its shape with the midpoint at ``(D_x, D_y, 0)``. The
    equilibrium shape is that of ``Be * weight``; a neutrally buoyant fiber (``weight = 0``)
    starts straight."""
    shape = case.initial_shape
    if isinstance(shape, str):
        if shape == "straight" or case.weight == 0.0:
            base = straight_fiber(case.n_beads, case.fiber_radius)
        else:
            # the shape depends on F^G L^2 / B = weight Be (SPEC §6.6)
            base = equilibrium_shape(case.n_beads, case.Be * case.weight)
    else:
        base = np.asarray(shape, dtype=float)
    return case.place(base)
