"""Time integration of a scene: ``dR/dt = M_eff(R) F'(R)`` with scipy's BDF, the Rust
right-hand side and the Rust Jacobian ``M_eff K`` (SPEC §4.4), and the initial equilibrium
shape (SPEC §6.6).

The integrator is :class:`scipy.integrate.BDF` (the method behind
``solve_ivp(method="BDF")``), stepped here so that frames are delivered as soon as they are
computed (``on_frame``), which is what crash-safe output needs. Frames at the requested times are
interpolated from the BDF dense output, as ``solve_ivp``'s ``t_eval`` does.
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import BDF

from . import _core
from .case import Case, Scene, midpoint, straight_fiber
from .rigid import rigid_settling_speed

FloatArray = NDArray[np.float64]
log = logging.getLogger("fiberrs")

#: Default relative and absolute (units of L) tolerances of the BDF solver (SPEC A27).
DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-8

FrameCallback = Callable[[int, float, FloatArray], None]


class SimulationError(RuntimeError):
    """A run that could not continue; ``result`` holds every frame computed before the failure."""

    def __init__(self, message: str, result: Result) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class SolverStats:
    """Work done by the BDF solver in one run."""

    n_steps: int = 0
    n_rhs: int = 0
    n_jacobian: int = 0
    n_lu: int = 0
    wall_time: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "n_steps": self.n_steps,
            "n_rhs": self.n_rhs,
            "n_jacobian": self.n_jacobian,
            "n_lu": self.n_lu,
            "wall_time": self.wall_time,
        }


@dataclass
class Result:
    """A trajectory. Units: ``L`` and ``T`` for a :class:`Case` (the scene's own otherwise).

    ``times (n,)``; ``positions (n, N_F, 3)`` (all fibers concatenated, split by
    ``fiber_offsets``); ``obstacle_positions (N_O, 3)``, ``obstacle_radii (N_O,)``;
    ``fiber_radius`` (``a`` of the first fiber); ``v_perp`` the rigid broadside speed of the
    first fiber (SPEC §6.4); ``status`` is ``"completed"``, ``"running"``, ``"failed"`` or
    ``"interrupted"`` with ``message``.
    """

    times: FloatArray
    positions: FloatArray
    obstacle_positions: FloatArray
    obstacle_radii: FloatArray
    fiber_radius: float
    fiber_radii: FloatArray
    fiber_offsets: list[int]
    v_perp: float
    cutoff_factor: float
    case: Case | Scene
    stats: SolverStats = field(default_factory=SolverStats)
    status: str = "completed"
    message: str = ""
    _system: Any = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    def system(self) -> Any:
        """The Rust system of this scene (built on first use, e.g. for a loaded file)."""
        if self._system is None:
            self._system = build_system(_scene_of(self.case, self.positions[0]))
        return self._system

    def forces(self, k: int) -> dict[str, FloatArray]:
        """Force breakdown at frame ``k`` (units of ``F^G`` for a case): ``stretching``,
        ``bending``, ``elastic``, ``gravity``, ``repulsion``, ``total`` ``(N_F, 3)`` and
        ``repulsion_tangential`` ``(N_F,)``."""
        return dict(self.system().forces(self.positions[k]))

    def repulsion_forces(self, k: int) -> FloatArray:
        """Total repulsion on each fiber bead at frame ``k``, ``(N_F, 3)``."""
        return np.asarray(self.system().forces(self.positions[k])["repulsion"])


def _scene_of(case: Case | Scene, positions: FloatArray) -> Scene:
    if isinstance(case, Scene):
        return case.with_fiber_positions(positions)
    return case.scene(positions)


def _mirror_symmetric(points: FloatArray, radii: FloatArray) -> bool:
    if points.shape[0] == 0:
        return True
    scale = max(float(np.max(np.abs(points))), 1.0)
    key = np.round(np.column_stack([points, radii]) / (1e-9 * scale)).astype(np.int64)
    mirrored = key.copy()
    mirrored[:, 2] = -mirrored[:, 2]
    a = key[np.lexsort(key.T[::-1])]
    b = mirrored[np.lexsort(mirrored.T[::-1])]
    return bool(np.array_equal(a, b))


#: The Jacobian's dense ``M_eff`` is reused while no bead moved more than this fraction of the
#: smallest fiber bead radius (it only steers Newton's iteration; accuracy is unaffected).
MOBILITY_REUSE_FRACTION = 1.0


def build_system(
    scene: Scene, planar: bool | None = None, mobility_reuse: float = MOBILITY_REUSE_FRACTION
) -> Any:
    """The Rust ``System`` for a scene. ``planar=None`` picks the exact 2D reduction
    (SPEC §4.2) when every fiber lies in ``z = 0`` and the obstacles are mirror-symmetric.
    ``mobility_reuse`` is the Jacobian's ``M_eff`` reuse distance in fiber bead radii."""
    fibers = scene.fibers
    opos, orad = scene.obstacle_positions, scene.obstacle_radii
    if planar is None:
        planar = all(np.all(f.positions[:, 2] == 0.0) for f in fibers) and _mirror_symmetric(
            opos, orad
        )
    return _core.System(
        fiber_n_beads=[f.n_beads for f in fibers],
        fiber_radius=[f.radius for f in fibers],
        bending_modulus=[f.bending_modulus for f in fibers],
        stretching_modulus=[f.stretching_modulus for f in fibers],
        bead_force=[[0.0, -f.weight / f.n_beads, 0.0] for f in fibers],
        obstacle_positions=opos if len(orad) else None,
        obstacle_radii=orad if len(orad) else None,
        viscosity=scene.viscosity,
        repulsion_strength=scene.repulsion_strength,
        cutoff_factor=scene.cutoff_factor,
        fiber_fiber=scene.fiber_fiber_repulsion,
        min_index_gap=scene.min_index_gap,
        planar=planar,
        mobility_reuse_distance=mobility_reuse * min(f.radius for f in fibers),
    )


class Simulation:
    """A simulation of a :class:`Case` (paper units ``L``, ``T``) or a hand-built :class:`Scene`.

    ``rtol``/``atol`` are the BDF tolerances (``atol`` in length units); ``planar=None`` uses the
    exact 2D reduction when the scene allows it.
    """

    def __init__(
        self,
        case: Case | Scene,
        *,
        rtol: float = DEFAULT_RTOL,
        atol: float = DEFAULT_ATOL,
        planar: bool | None = None,
    ) -> None:
        if not isinstance(case, (Case, Scene)):
            raise ValueError(f"case: must be a fiberrs.Case or fiberrs.Scene, got {type(case)}")
        _check_tolerances(rtol, atol)
        self.case = case
        #: Run settings (``t_end``, ``n_frames``, ``max_step``) of the TOML file this simulation
        #: was read from (:meth:`from_toml`); empty otherwise.
        self.run_settings: dict[str, Any] = {}
        self.rtol = float(rtol)
        self.atol = float(atol)
        if isinstance(case, Case):
            self.scene = case.scene(initial_positions(case))
        else:
            self.scene = case
        self.system = build_system(self.scene, planar)
        first = self.scene.fibers[0]
        self.v_perp = rigid_settling_speed(
            first.n_beads,
            radius=first.radius,
            viscosity=self.scene.viscosity,
            weight=first.weight,
        )

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Simulation:
        """The validated simulation of a TOML case file (see :mod:`fiberrs.config`); its run
        settings are in :attr:`run_settings`, so ``sim.run(**sim.run_settings)`` runs it."""
        from .config import load_case_toml

        cfg = load_case_toml(path)
        sim = cfg.simulation()
        sim.run_settings = cfg.run_kwargs()
        return sim

    def to_toml(
        self, path: str | os.PathLike[str], *, t_end: float, n_frames: int | None = None, **run: Any
    ) -> Path:
        """Write this simulation (case or scene, tolerances, run length ``t_end`` and output
        cadence) as a TOML case file that :meth:`from_toml` reads back."""
        from .config import save_case_toml

        return save_case_toml(path, self, t_end=t_end, n_frames=n_frames, **run)

    @property
    def initial_positions(self) -> FloatArray:
        """Initial fiber bead positions ``(N_F, 3)``."""
        return self.scene.initial_positions

    @property
    def obstacle_positions(self) -> FloatArray:
        """Obstacle bead centres actually used, ``(N_O, 3)``."""
        return np.asarray(self.system.obstacle_positions)

    @property
    def obstacle_radii(self) -> FloatArray:
        """Obstacle bead radii actually used, ``(N_O,)``."""
        return np.asarray(self.system.obstacle_radii)

    def fiber_velocities(self, positions: ArrayLike) -> FloatArray:
        """Constrained fiber velocities ``U_F = M_eff F'`` at fiber positions ``(N_F, 3)``."""
        return np.asarray(self.system.velocities(positions))

    def energy(self, positions: ArrayLike) -> float:
        """Total potential ``Phi`` (SPEC §4.3) at fiber positions ``(N_F, 3)``."""
        return float(self.system.energy(positions))

    def _empty_result(self) -> Result:
        first = self.scene.fibers[0]
        return Result(
            times=np.zeros(0),
            positions=np.zeros((0, self.system.n_fiber_beads, 3)),
            obstacle_positions=self.obstacle_positions,
            obstacle_radii=self.obstacle_radii,
            fiber_radius=first.radius,
            fiber_radii=np.asarray(self.system.fiber_radii),
            fiber_offsets=list(self.system.fiber_offsets),
            v_perp=self.v_perp,
            cutoff_factor=self.scene.cutoff_factor,
            case=self.case,
            status="running",
            _system=self.system,
        )

    def run(
        self,
        t_end: float,
        n_frames: int = 201,
        *,
        rtol: float | None = None,
        atol: float | None = None,
        max_step: float = math.inf,
        t_start: float = 0.0,
        start_positions: ArrayLike | None = None,
        frame_times: ArrayLike | None = None,
        on_frame: FrameCallback | None = None,
        on_step: Callable[[Any], None] | None = None,
        raise_on_failure: bool = True,
    ) -> Result:
        """Integrate from ``t_start`` to ``t_end`` and return the frames.

        Frames are at ``n_frames`` equally spaced times in ``[t_start, t_end]`` (or at the given
        ``frame_times``). ``on_frame(k, t, positions)`` is called for each frame as soon as it is
        computed; ``on_step(solver)`` after each BDF step. ``start_positions`` restarts from a
        given configuration (resume). On a numerical failure the result holds every frame
        computed so far with ``status="failed"``; it is raised inside a
        :class:`SimulationError` unless ``raise_on_failure=False``.
        """
        rtol = self.rtol if rtol is None else rtol
        atol = self.atol if atol is None else atol
        _check_tolerances(rtol, atol)
        t_end = float(t_end)
        t_start = float(t_start)
        if not (math.isfinite(t_end) and t_end > t_start):
            raise ValueError(f"t_end: must be finite and > t_start = {t_start}, got {t_end}")
        if frame_times is None:
            if isinstance(n_frames, bool) or int(n_frames) != n_frames or n_frames < 2:
                raise ValueError(f"n_frames: must be an integer >= 2, got {n_frames!r}")
            frames = np.linspace(t_start, t_end, int(n_frames))
        else:
            frames = np.asarray(frame_times, dtype=float)
            if frames.ndim != 1 or frames.size < 1 or np.any(np.diff(frames) <= 0):
                raise ValueError("frame_times: must be a non-empty increasing 1-D array")
            if frames[0] < t_start or frames[-1] > t_end:
                raise ValueError(f"frame_times: must lie in [{t_start}, {t_end}]")
        if not (max_step > 0):
            raise ValueError(f"max_step: must be > 0, got {max_step}")
        x0 = self.initial_positions if start_positions is None else start_positions
        y0 = np.asarray(self.system.state_from_positions(x0), dtype=float)

        result = self._empty_result()
        times: list[float] = []
        shapes: list[FloatArray] = []
        stats = result.stats
        sysm = self.system
        rhs0, jac0 = sysm.counters
        breach = self.scene.cutoff_factor / 3.0

        def emit(t: float, y: FloatArray) -> None:
            pos = np.asarray(sysm.positions_from_state(y))
            n_pairs, ratio = sysm.contact_report(pos)
            if n_pairs and ratio < breach:
                raise _Breach(
                    f"beads penetrated to r/(a_i+a_j) = {ratio:.3f} at t = {t:.6g}, past the "
                    f"maximum of the contact law at {breach:.3f}: the repulsion cannot hold them "
                    "apart (increase repulsion_ratio, or reduce Be or the time step tolerance)"
                )
            times.append(t)
            shapes.append(pos)
            if on_frame is not None:
                on_frame(len(times) - 1, t, pos)

        wall0 = time.perf_counter()
        k = 0
        failure = ""
        last_good: tuple[float, FloatArray] = (t_start, y0)
        try:
            with _single_threaded_blas():
                if frames[0] == t_start:
                    emit(t_start, y0)
                    k = 1
                solver = BDF(
                    sysm.rhs,
                    t_start,
                    y0,
                    t_end,
                    rtol=rtol,
                    atol=atol,
                    jac=sysm.jacobian,
                    max_step=max_step,
                )
                _use_rust_lu(solver)
                while k < len(frames):
                    message = solver.step()
                    if solver.status == "failed":
                        failure = f"BDF step failed at t = {solver.t:.6g}: {message}"
                        break
                    stats.n_steps += 1
                    last_good = (solver.t, solver.y)
                    if on_step is not None:
                        on_step(solver)
                    if frames[k] <= solver.t:
                        dense = solver.dense_output()
                        while k < len(frames) and frames[k] <= solver.t:
                            emit(float(frames[k]), dense(frames[k]))
                            k += 1
                    if solver.status == "finished" and k < len(frames):
                        emit(float(frames[k]), solver.y)
                        k += 1
                stats.n_lu = solver.nlu
        except _Breach as exc:
            failure = str(exc)
        except ValueError as exc:
            failure = (
                f"the solver's rhs/Jacobian evaluation failed near t = {last_good[0]:.6g}: {exc}"
            )
        except MemoryError as exc:
            failure = f"out of memory near t = {last_good[0]:.6g}: {exc}"
        except KeyboardInterrupt:
            result.status = "interrupted"
            result.message = "interrupted by the user"
        stats.wall_time = time.perf_counter() - wall0
        rhs1, jac1 = sysm.counters
        stats.n_rhs = rhs1 - rhs0
        stats.n_jacobian = jac1 - jac0
        result.times = np.asarray(times, dtype=float)
        result.positions = np.asarray(shapes) if shapes else np.zeros((0, sysm.n_fiber_beads, 3))
        if failure:
            result.status = "failed"
            result.message = failure
            log.error("%s", failure)
            if raise_on_failure:
                raise SimulationError(failure, result)
        elif result.status == "running":
            result.status = "completed"
        return result


class _Breach(Exception):
    pass


def _use_rust_lu(solver: BDF) -> None:
    """Give scipy's BDF the Rust partial-pivoting LU (faer, sequential) for its Newton
    iteration matrix ``I - c J``: the same factorization ``scipy.linalg.lu_factor`` computes,
    without its per-call Python wrapping, paid on every Newton iteration."""

    def lu(a: FloatArray) -> Any:
        solver.nlu += 1
        return _core.lu_factor(a)

    def solve_lu(factor: Any, b: FloatArray) -> FloatArray:
        return factor.solve(b)

    solver.lu = lu
    solver.solve_lu = solve_lu


def _check_tolerances(rtol: float, atol: float) -> None:
    if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and 1e-13 <= rtol <= 0.1):
        raise ValueError(f"rtol: must be in [1e-13, 0.1], got {rtol!r}")
    if not (isinstance(atol, (int, float)) and math.isfinite(atol) and atol > 0):
        raise ValueError(f"atol: must be finite and > 0, got {atol!r}")


class _single_threaded_blas:
    """Limit numpy/scipy BLAS to one thread inside the solver (their pools fight over cores)."""

    def __enter__(self) -> None:
        try:
            from threadpoolctl import threadpool_limits

            self._ctx: Any = threadpool_limits(limits=1, user_api="blas")
        except ImportError:  # pragma: no cover - threadpoolctl is a dependency
            self._ctx = None

    def __exit__(self, *exc: object) -> None:
        if self._ctx is not None:
            self._ctx.unregister()


# --------------------------------------------------------------------------------------------
# Initial shape (SPEC §6.6)
# --------------------------------------------------------------------------------------------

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
    free = Case(n_beads=key[0], Be=key[1], obstacle=False, initial_shape="straight", Dy_over_L=0.0)
    sim = Simulation(free, rtol=1e-8, atol=1e-10)
    res = sim.run(t_settle, n_frames=2)
    pos, t = res.positions[-1], t_settle
    speed = _com_speed(sim, pos)
    while True:
        nxt = sim.run(t + check_every, n_frames=2, t_start=t, start_positions=pos)
        new_pos = nxt.positions[-1]
        new_speed = _com_speed(sim, new_pos)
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


def _com_speed(sim: Simulation, positions: FloatArray) -> float:
    return float(np.linalg.norm(sim.fiber_velocities(positions).mean(axis=0)))


def initial_positions(case: Case) -> FloatArray:
    """Initial fiber positions of a case: its shape with the midpoint at ``(D_x, D_y, 0)``."""
    shape = case.initial_shape
    if isinstance(shape, str):
        if shape == "straight":
            base = straight_fiber(case.n_beads, case.fiber_radius)
        else:
            base = equilibrium_shape(case.n_beads, case.Be)
    else:
        base = np.asarray(shape, dtype=float)
    return case.place(base)
