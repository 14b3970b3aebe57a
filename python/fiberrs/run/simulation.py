"""Time integration of a scene: ``dR/dt = M_eff(R) F'(R)`` with a stiff BDF integrator, the
Rust right-hand side and the Rust Jacobian ``M_eff K`` (SPEC §4.4), and the initial equilibrium
shape (SPEC §6.6).

Two integrators run the same method (variable-order, variable-step BDF in NDF form):

* ``integrator="scipy"`` (the default and the reference): :class:`scipy.integrate.BDF` (the
  method behind ``solve_ivp(method="BDF")``), stepped here from Python;
* ``integrator="rust"``: diffsol's BDF inside the core (``System.integrate_bdf``), the GIL
  released, with CVODE's reuse of the Jacobian and of the Newton matrix's LU across steps.

Either way frames are delivered as soon as they are computed (``on_frame``), which is what
crash-safe output needs, and frames at the requested times are interpolated from the BDF
interpolant (as ``solve_ivp``'s ``t_eval`` does), never stepped to. docs/integrators.md compares
the two.

With a thermal energy ``kT > 0`` (``Case(kT=...)``, SPEC §13) the run is stochastic instead: the
core's linearly implicit Itô step (``System.integrate_brownian``, :doc:`/brownian`) in equal
steps of at most ``dt`` between frames, with the noise of the seed ``case.seed``.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import BDF
from scipy.sparse import csc_matrix

from ..casefile.config import load_case_toml, save_case_toml
from ..casefile.schema import CaseFile
from ..model import params as P
from ..model.case import Case, Scene
from ..model.cell import Cell

# Moved to the model layer (fiberrs.model.system, fiberrs.model.equilibrium); importable from
# here as before.
from ..model.equilibrium import _EQUILIBRIUM_CACHE as _EQUILIBRIUM_CACHE  # noqa: E402
from ..model.equilibrium import equilibrium_shape as equilibrium_shape  # noqa: E402
from ..model.equilibrium import initial_positions  # noqa: E402
from ..model.errors import (
    ConfigError,
    ContactPenetrationError,
    FiberPenetrationError,
    NonFiniteError,
    NonFiniteStateError,
    ObstacleSolveError,
    SimulationError,
    SolverConvergenceError,
    SolverMemoryError,
    StepSizeError,
    attach_result,
    record,
)
from ..model.flow import CallableFlow
from ..model.system import MOBILITY_REUSE_FRACTION as MOBILITY_REUSE_FRACTION  # noqa: E402
from ..model.system import CallableFlowSystem as CallableFlowSystem  # noqa: E402
from ..model.system import build_system, reference_speed, single_threaded_blas, use_rust_lu

FloatArray = NDArray[np.float64]
log = logging.getLogger("fiberrs")

#: Default relative and absolute (units of L) tolerances of the BDF solver (SPEC A27).
DEFAULT_RTOL: float = P.RTOL_P.default
DEFAULT_ATOL: float = P.ATOL_P.default

FrameCallback = Callable[[int, float, FloatArray], None]


@dataclass
class SolverStats:
    """Work done by the BDF solver in one run (:attr:`Result.stats`).

    Parameters
    ----------
    n_steps
        accepted steps.
    n_rhs
        evaluations of the right-hand side (the fiber velocities).
    n_jacobian
        Jacobian evaluations.
    n_lu
        factorizations of the Newton matrix ``I - c J``.
    wall_time
        seconds spent integrating (a measurement: it differs from run to run).

    Raises
    ------
    TypeError
        for an unknown counter name (it is a plain dataclass: nothing else is checked).

    Examples
    --------
    >>> import fiberrs
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> stats = fiberrs.Simulation(case, integrator="rust").run(12.0, 49).stats
    >>> stats.n_steps > 0 and stats.n_rhs >= stats.n_steps
    True
    >>> sorted(stats.as_dict())
    ['n_jacobian', 'n_lu', 'n_rhs', 'n_steps', 'wall_time']
    """

    n_steps: int = 0
    n_rhs: int = 0
    n_jacobian: int = 0
    n_lu: int = 0
    wall_time: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """The counters as a plain mapping (the run file's ``/parameters/solver_stats``)."""
        return {
            "n_steps": self.n_steps,
            "n_rhs": self.n_rhs,
            "n_jacobian": self.n_jacobian,
            "n_lu": self.n_lu,
            "wall_time": self.wall_time,
        }


@dataclass(frozen=True)
class StepInfo:
    """One accepted step of the Rust integrator, as ``on_step`` receives it: the time reached
    ``t``, the size of the next step ``h_abs`` (time units) and the BDF ``order`` (1–5); the
    attributes of scipy's ``BDF`` that :class:`~fiberrs.progress.RunProgress` reads."""

    t: float
    h_abs: float
    order: int


@dataclass
class Result:
    """A trajectory. Units: ``L`` and ``T`` for a :class:`Case` (the scene's own otherwise).

    ``times (n,)``; ``positions (n, N_F, 3)`` (all fibers concatenated, split by
    ``fiber_offsets``); ``obstacle_positions (N_O, 3)``, ``obstacle_radii (N_O,)``;
    ``fiber_radius`` (``a`` of the first fiber); ``v_perp`` the rigid broadside speed of the
    first fiber (SPEC §6.4); ``status`` is ``"completed"``, ``"running"``, ``"failed"``,
    ``"interrupted"`` or ``"damaged"`` (the intact frames of a damaged run file, read with
    ``fiberrs.load(path, recover=True)``) with ``message``; ``obstacle_mode`` the obstacle
    solver the run used (``System.obstacle_mode``: ``solver``, ``constraint_rings``,
    ``n_near``, ``n_jacobian``, ``preconditioner_blocks``, and the conjugate-gradient counters
    ``cg_solves``,
    ``cg_iterations``, ``last_cg_iterations``, ``last_cg_residual`` since the system was built,
    the flow response included), a JSON-serialisable dict; ``None`` for a file written before
    it was recorded.

    :meth:`Simulation.run` and :func:`fiberrs.load` make results; the analysis functions
    (:mod:`fiberrs.analysis`) read them.

    Parameters
    ----------
    times
        frame times ``(n,)``.
    positions
        fiber bead centres ``(n, N_F, 3)``, all fibers concatenated.
    obstacle_positions, obstacle_radii
        obstacle bead centres ``(N_O, 3)`` and radii ``(N_O,)``.
    fiber_radius
        the bead radius ``a`` of the first fiber.
    fiber_radii
        the bead radius of every fiber bead ``(N_F,)``.
    fiber_offsets
        where each fiber's beads start in ``positions`` (``[0, N_1, N_1 + N_2, ..., N_F]``).
    v_perp
        the rigid broadside settling speed of the first fiber (SPEC §6.4).
    cutoff_factor
        the repulsion's range ``R_c / (a_i + a_j)``.
    case
        the :class:`Case` or :class:`Scene` that was run.
    stats
        the solver's :class:`SolverStats`.
    status, message
        the run's status and, unless completed, why it stopped.
    obstacle_mode
        the obstacle solver the run used (see above).

    Raises
    ------
    TypeError
        for a missing or unknown field (it is a plain dataclass: the values are not checked).

    Examples
    --------
    >>> import fiberrs
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> res = fiberrs.Simulation(case, integrator="rust").run(t_end=12.0, n_frames=49)
    >>> res.status, res.n_frames, float(res.times[-1])
    ('completed', 49, 12.0)
    >>> res.positions.shape, res.obstacle_positions.shape
    ((49, 16, 3), (20, 3))
    >>> sorted(res.forces(0))  # the force breakdown at frame 0, in units of F^G
    ['bending', 'elastic', 'gravity', 'repulsion', 'repulsion_tangential', 'stretching', 'total']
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
    obstacle_mode: dict[str, Any] | None = None
    _system: Any = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        """Number of frames computed (``len(times)``)."""
        return int(self.times.shape[0])

    @property
    def cell(self) -> Cell | None:
        """The periodic cell of the run (:class:`~fiberrs.Cell`, SPEC §12), ``None`` in free
        space. The positions are unwrapped (continuous trajectories); the analyses of
        :mod:`fiberrs.analysis.periodic` count the cells and rows passed."""
        return self.case.cell

    @property
    def system(self) -> Any:
        """The Rust system of this scene (built on first use, e.g. for a loaded file); an
        attribute, as :attr:`Simulation.system` is. The old method spelling ``res.system()``
        still works and warns (``DeprecationWarning``)."""
        if self._system is None:
            self._system = build_system(_scene_of(self.case, self.positions[0]))
        return self._system

    def forces(self, k: int) -> dict[str, FloatArray]:
        """Force breakdown at frame ``k`` (units of ``F^G`` for a case): ``stretching``,
        ``bending``, ``elastic``, ``gravity``, ``repulsion``, ``total`` ``(N_F, 3)`` and
        ``repulsion_tangential`` ``(N_F,)``."""
        return dict(self.system.forces(self.positions[k]))

    def repulsion_forces(self, k: int) -> FloatArray:
        """Total repulsion on each fiber bead at frame ``k``, ``(N_F, 3)``."""
        return np.asarray(self.system.forces(self.positions[k])["repulsion"])


def _scene_of(case: Case | Scene, positions: FloatArray) -> Scene:
    if isinstance(case, Scene):
        return case.with_fiber_positions(positions)
    return case.scene(positions)


class Simulation:
    """A simulation of a :class:`Case` (paper units ``L``, ``T``) or a hand-built :class:`Scene`.

    Parameters
    ----------
    case
        the :class:`Case` or :class:`Scene` to simulate; a case's initial fiber (its
        equilibrium shape, if asked for) is set up here.
    rtol, atol
        the BDF tolerances (``atol`` in length units); defaults ``1e-6`` and ``1e-8``.
    planar
        ``None`` uses the exact 2D reduction (SPEC §4.2) when the scene allows it (fibers in
        ``z = 0``, mirror-symmetric obstacles, flow and wall); ``True`` uses it, ``False``
        integrates in 3D.
    integrator
        ``"scipy"`` (scipy's BDF, the default and the reference) or ``"rust"`` (diffsol's BDF
        in the core: the same method, faster; not with a :class:`~fiberrs.flow.CallableFlow`,
        whose velocities are Python).
    jacobian
        the Newton Jacobian's coupling of the fibers: ``"dense"``, ``"blocks"`` (one block per
        cluster of touching fibers, for suspensions; SPEC §11.4) or ``"auto"`` (the default:
        blocks for many fibers). The Jacobian only steers Newton's iteration: every choice
        gives the same trajectory to the tolerances.
    dt, noise, lanczos_tolerance
        the stochastic integrator's time step (required when ``case.kT > 0``), the square root
        of the noise (``"auto"``, ``"cholesky"``, ``"lanczos"``) and the Lanczos stopping rule
        (:mod:`fiberrs.params`; SPEC §13, :doc:`/brownian`). With ``kT > 0`` the run is
        stochastic whatever ``integrator`` says; ``rtol``/``atol`` are then unused.

    Raises
    ------
    ValueError
        if ``case`` is neither a :class:`Case` nor a :class:`Scene`.
    ConfigError
        (:class:`fiberrs.ConfigError`, a ``ValueError``) for a tolerance out of range, an
        unknown ``integrator`` or ``jacobian``, or the Rust integrator with a
        :class:`~fiberrs.flow.CallableFlow`.
    TooLargeError
        (:class:`fiberrs.TooLargeError`) if the obstacle solver's dense part would exceed the
        scene's ``dense_memory_limit``.

    See Also
    --------
    Simulation.run : integrate and return the :class:`Result`.

    Examples
    --------
    >>> import fiberrs
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> sim = fiberrs.Simulation(case, integrator="rust")
    >>> sim.initial_positions.shape  # N_F beads, (x, y, z) in units of L
    (16, 3)
    >>> res = sim.run(t_end=12.0, n_frames=49)
    >>> res.status, res.n_frames
    ('completed', 49)
    >>> fiberrs.Simulation(case, rtol=0.5)
    Traceback (most recent call last):
        ...
    fiberrs.model.errors.ConfigError: rtol: must be in [1e-13, 0.1], got 0.5
    """

    def __init__(
        self,
        case: Case | Scene,
        *,
        rtol: float = DEFAULT_RTOL,
        atol: float = DEFAULT_ATOL,
        planar: bool | None = None,
        integrator: str = P.INTEGRATOR_P.default,
        jacobian: str = P.JACOBIAN_P.default,
        dt: float | None = P.BROWNIAN_DT.default,
        noise: str = P.NOISE_METHOD.default,
        lanczos_tolerance: float = P.LANCZOS_TOLERANCE.default,
    ) -> None:
        if not isinstance(case, (Case, Scene)):
            raise ValueError(f"case: must be a fiberrs.Case or fiberrs.Scene, got {type(case)}")
        _check_tolerances(rtol, atol)
        P.INTEGRATOR_P.validate(integrator)
        #: The stochastic integrator's step, noise method and Lanczos tolerance (``kT > 0``).
        self.dt = None if dt is None else float(P.BROWNIAN_DT.validate(dt))
        self.noise = str(P.NOISE_METHOD.validate(noise))
        self.lanczos_tolerance = float(P.LANCZOS_TOLERANCE.validate(lanczos_tolerance))
        #: Word position of the noise stream at the last frame delivered (``kT > 0``): what a
        #: run continued from that frame passes as ``rng_word_pos``.
        self.rng_word_pos = 0
        scene_flow = case.flow
        if case.kT > 0:
            if self.dt is None:
                raise ConfigError(
                    record(
                        "dt",
                        "required when kT > 0: the time step of the stochastic integrator "
                        "(chosen by accuracy; see docs/brownian.md)",
                    )
                )
            if isinstance(scene_flow, CallableFlow):
                raise ConfigError(
                    record("flow", "a CallableFlow cannot drive a stochastic run (kT > 0)")
                )
        if integrator == "rust" and isinstance(scene_flow, CallableFlow):
            raise ConfigError(
                record(
                    "integrator",
                    "must be 'scipy' with a CallableFlow (its velocities are evaluated in "
                    "Python, which the Rust integrator cannot call between its steps)",
                    integrator,
                )
            )
        #: The time integrator: ``"scipy"`` or ``"rust"``.
        self.integrator = str(integrator)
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
        # A stochastic step's Jacobian must be a function of the state alone (no M_eff reused
        # from earlier steps), so that a run resumed from a frame repeats it bit for bit.
        reuse = {"mobility_reuse": 0.0} if case.kT > 0 else {}
        self.system = build_system(self.scene, planar, jacobian=jacobian, **reuse)
        #: The Newton Jacobian's coupling as asked (``"auto"``, ``"dense"``, ``"blocks"``);
        #: ``system.jacobian_coupling`` is the one used.
        self.jacobian = str(jacobian)
        #: Reference speed of the results (``V_perp``, :func:`reference_speed`; a Case's
        #: ``V_perp`` of weight ``W L`` even for a neutrally buoyant fiber).
        self.v_perp = case.v_perp if isinstance(case, Case) else reference_speed(self.scene)

    @classmethod
    def from_case_file(cls, cf: CaseFile, check_geometry: bool = True) -> Simulation:
        """The checked simulation of a validated :class:`~fiberrs.schema.CaseFile`, with the
        file's tolerances; its run settings are in :attr:`run_settings`."""
        sim = cls(cf.build(check_geometry), **cf.solver_kwargs())
        sim.run_settings = cf.run_kwargs()
        return sim

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Simulation:
        """The validated simulation of a TOML case file (see :mod:`fiberrs.config`); its run
        settings are in :attr:`run_settings`, so ``sim.run(**sim.run_settings)`` runs it."""
        return cls.from_case_file(load_case_toml(path))

    def to_toml(
        self, path: str | os.PathLike[str], *, t_end: float, n_frames: int | None = None, **run: Any
    ) -> Path:
        """Write this simulation (case or scene, tolerances, run length ``t_end`` and output
        cadence) as a TOML case file that :meth:`from_toml` reads back."""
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
        """Constrained fiber velocities at fiber positions ``(N_F, 3)``:
        ``U_F = u~(R_F) + M_FO lambda_inf + M_eff F'`` (SPEC §11.1; ``M_eff F'`` without a
        flow)."""
        return np.asarray(self.system.velocities(positions))

    def flow_at(self, points: ArrayLike, positions: ArrayLike | None = None) -> FloatArray:
        """Fluid velocity ``(M, 3)`` at point probes ``(M, 3)``: the ambient flow plus the
        obstacle's response ``sum_o M(r, r_o) lambda_inf_o`` (the flow past the held obstacle,
        SPEC §11.1); with ``positions`` (a fiber configuration ``(N_F, 3)``), also the
        disturbance of the fiber's forces and of the obstacle's reaction to them. Without a
        flow and without ``positions`` it is zero."""
        pts = np.asarray(points, dtype=float)
        pos = None if positions is None else np.asarray(positions, dtype=float)
        return np.asarray(self.system.flow_at(pts, pos))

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
        n_frames: int = P.DEFAULT_N_FRAMES,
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
        rng_word_pos: int = 0,
    ) -> Result:
        """Integrate from ``t_start`` to ``t_end`` and return the frames.

        Parameters
        ----------
        t_end
            the end time (``T`` for a :class:`Case`).
        n_frames
            the number of frames, equally spaced in ``[t_start, t_end]`` (both included).
        rtol, atol
            the BDF tolerances of this run (default: the simulation's).
        max_step
            the largest step the integrator may take (time units).
        t_start
            the start time.
        start_positions
            restart from this fiber configuration ``(N_F, 3)`` (resume) instead of the initial
            one.
        frame_times
            the frame times instead of ``n_frames`` equally spaced ones (increasing, from
            ``t_start`` to ``t_end``).
        on_frame
            ``on_frame(k, t, positions)``, called for each frame as soon as it is computed.
        on_step
            ``on_step(solver)``, called after each BDF step (scipy's ``BDF`` object, or with the
            Rust integrator a :class:`StepInfo` with the same ``t``, ``h_abs`` and ``order``).
        raise_on_failure
            ``False`` returns a failed run's :class:`Result` (``status="failed"``, ``message``
            says why) instead of raising.
        rng_word_pos
            a stochastic run (``kT > 0``): the word position of the noise stream to start from
            (``0`` for a new run; :attr:`rng_word_pos` after a frame continues from it, bit for
            bit).

        Returns
        -------
        Result
            the frames (``times``, ``positions``), the obstacle beads, the solver's
            :class:`SolverStats` and the run's ``status``: ``"completed"``, or ``"failed"`` with
            ``raise_on_failure=False``.

        Raises
        ------
        SimulationError
            on a numerical failure, unless ``raise_on_failure=False``: a subclass of
            :class:`~fiberrs.errors.SimulationError`
            (:class:`~fiberrs.errors.NonFiniteStateError`,
            :class:`~fiberrs.errors.StepSizeError`,
            :class:`~fiberrs.errors.ContactPenetrationError`,
            :class:`~fiberrs.errors.SolverMemoryError`,
            :class:`~fiberrs.errors.ObstacleSolveError`) with ``.time`` and ``.result``, the
            frames computed so far (``status="failed"``).
        ValueError
            for a bad argument: ``t_end <= t_start``, ``n_frames < 2``, frame times that do not
            increase or leave ``[t_start, t_end]``, or a tolerance out of range (a
            :class:`~fiberrs.ConfigError`).
        KeyboardInterrupt
            propagates with the frames so far as ``exc.result`` (``status="interrupted"``);
            only the runner and the CLI turn it into a stopped run. An exception raised by
            ``on_frame``/``on_step`` propagates unchanged.

        Examples
        --------
        >>> import fiberrs
        >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
        ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
        >>> sim = fiberrs.Simulation(case, integrator="rust")
        >>> res = sim.run(t_end=12.0, n_frames=49)  # times in T, lengths in L
        >>> res.times[:3]
        array([0.  , 0.25, 0.5 ])
        >>> res.positions.shape  # frames, fiber beads, (x, y, z)
        (49, 16, 3)
        >>> seen = []
        >>> _ = sim.run(4.0, 5, on_frame=lambda k, t, positions: seen.append(t))
        >>> seen
        [0.0, 1.0, 2.0, 3.0, 4.0]
        """
        rtol = self.rtol if rtol is None else rtol
        atol = self.atol if atol is None else atol
        _check_tolerances(rtol, atol)
        t_start, t_end = float(t_start), float(t_end)
        frames = _frame_times(t_start, t_end, n_frames, frame_times)
        P.MAX_STEP_P.validate(max_step)
        x0 = self.initial_positions if start_positions is None else start_positions
        y0 = np.asarray(self.system.state_from_positions(x0), dtype=float)
        rec = _Recorder(self.system, self._empty_result(), on_frame)
        integrate = rec.integrate if self.integrator == "scipy" else rec.integrate_rust
        if self.case.kT > 0:
            integrate = rec.integrate_brownian
            rec.brownian = dict(
                kT=float(self.case.kT),
                dt=self.dt,
                seed=int(self.case.seed or 0),
                word_pos=int(rng_word_pos),
                noise=self.noise,
                lanczos_tolerance=self.lanczos_tolerance,
            )
            rec.on_rng = lambda w: setattr(self, "rng_word_pos", w)
        try:
            with single_threaded_blas():
                failure = integrate(
                    frames,
                    y0,
                    t_start,
                    t_end,
                    on_step,
                    dict(rtol=rtol, atol=atol, max_step=max_step),
                )
        except KeyboardInterrupt as exc:
            rec.finish("interrupted", "interrupted by the user")
            attach_result(exc, rec.result)
            raise
        if failure is None:
            return rec.finish("completed", "")
        result = rec.finish("failed", str(failure))
        failure.result = result
        log.error("%s", failure)
        if raise_on_failure:
            raise failure
        return result


def _frame_times(
    t_start: float, t_end: float, n_frames: int, frame_times: ArrayLike | None
) -> FloatArray:
    """The requested frame times, checked: ``n_frames`` equally spaced in ``[t_start, t_end]``
    or the given increasing ``frame_times`` inside it."""
    if not (math.isfinite(t_end) and t_end > t_start):
        raise ValueError(f"t_end: must be finite and > t_start = {t_start}, got {t_end}")
    if frame_times is None:
        if isinstance(n_frames, bool) or int(n_frames) != n_frames or n_frames < 2:
            raise ValueError(f"n_frames: must be an integer >= 2, got {n_frames!r}")
        return np.linspace(t_start, t_end, int(n_frames))
    frames = np.asarray(frame_times, dtype=float)
    if frames.ndim != 1 or frames.size < 1 or np.any(np.diff(frames) <= 0):
        raise ValueError("frame_times: must be a non-empty increasing 1-D array")
    if frames[0] < t_start or frames[-1] > t_end:
        raise ValueError(f"frame_times: must lie in [{t_start}, {t_end}]")
    return frames


def _core_step_hook(
    on_step: Callable[[Any], None] | None,
) -> Callable[[float, float, int], None] | None:
    """The core integrators' ``on_step(t, h, order)`` calling ``on_step(StepInfo(...))``, or
    ``None`` without a hook."""
    if on_step is None:
        return None
    hook = on_step

    def step(t: float, h: float, order: int) -> None:
        hook(StepInfo(t, h, order))

    return step


def _evaluation_failure(exc: BaseException, t: float) -> SimulationError:
    """The run failure caused by an exception of the core (or scipy) during a solver call
    near time ``t``: non-finite state, out of memory, an iterative obstacle solve that did not
    converge, or another evaluation error."""
    t = float(t)
    if isinstance(exc, NonFiniteError):
        failure: SimulationError = NonFiniteStateError(
            f"the solver's rhs/Jacobian evaluation failed near t = {t:.6g}: {exc}", time=t
        )
    elif isinstance(exc, MemoryError):
        failure = SolverMemoryError(f"out of memory near t = {t:.6g}: {exc}", time=t)
    elif isinstance(exc, SolverConvergenceError):
        failure = ObstacleSolveError(
            f"the iterative obstacle solve failed near t = {t:.6g}: {exc}", time=t
        )
    else:
        failure = SimulationError(
            f"the solver's rhs/Jacobian evaluation failed near t = {t:.6g}: {exc}", time=t
        )
    failure.__cause__ = exc
    return failure


def _step_failure(t: float, message: str, step_size: bool) -> SimulationError:
    """The run failure of a BDF step the integrator gave up on at time ``t``: a
    :class:`~fiberrs.errors.StepSizeError` when the step size collapsed, else a
    :class:`~fiberrs.errors.SimulationError` with the integrator's ``message``."""
    kind = StepSizeError if step_size else SimulationError
    return kind(f"BDF step failed at t = {t:.6g}: {message}", time=t)


#: Exceptions of solver calls that end a run as a failure; anything else is a bug (or comes
#: from a user callback) and propagates.
_SOLVER_ERRORS = (ValueError, MemoryError, SolverConvergenceError)


def _penetration(
    closest: dict[str, Any], offsets: list[int], t: float, breach: float
) -> ContactPenetrationError:
    """The failure of a frame whose closest repelling pair (``System.closest_contact``) is past
    the maximum of the contact law: :class:`~fiberrs.errors.FiberPenetrationError` naming the
    fibers and beads for two fiber beads, else :class:`~fiberrs.errors.ContactPenetrationError`
    naming the bead and what it touches. Beads are numbered within their fiber (``offsets``:
    the first bead of each fiber in the concatenated arrays)."""
    ratio, kind = float(closest["ratio"]), str(closest["kind"])
    fiber = int(closest["fiber"])
    bead = int(closest["bead"]) - offsets[fiber]
    what = "h/a" if kind == "wall" else "r/(a_i+a_j)"
    if kind == "fiber":
        other = int(closest["other_fiber"])
        other_bead = int(closest["other_bead"]) - offsets[other]
        which = (
            f"fiber {fiber} bead {bead} and fiber {other} bead {other_bead}"
            if other != fiber
            else f"beads {bead} and {other_bead} of fiber {fiber}"
        )
    else:
        which = f"fiber {fiber} bead {bead} and the {kind}"
    message = (
        f"beads penetrated to {what} = {ratio:.3f} at t = {t:.6g} ({which}), past the maximum "
        f"of the contact law at {breach:.3f}: the repulsion cannot hold them apart (increase "
        "repulsion_ratio, or reduce Be or the time step tolerance)"
    )
    if kind == "fiber":
        return FiberPenetrationError(
            message, time=t, fibers=(fiber, other), beads=(bead, other_bead)
        )
    return ContactPenetrationError(message, time=t)


class _Recorder:
    """One integration: steps scipy's BDF, records the frames into ``result`` and calls the
    user's ``on_frame``. Solver and core calls are guarded (their failures become a
    :class:`SimulationError` returned to :meth:`Simulation.run`); the callbacks are not."""

    def __init__(self, system: Any, result: Result, on_frame: FrameCallback | None) -> None:
        self.system = system
        self.result = result
        self.on_frame = on_frame
        self.times: list[float] = []
        self.shapes: list[FloatArray] = []
        self.breach = float(system.breach_ratio)
        self.counters0 = system.counters
        self.wall0 = time.perf_counter()
        self.solver: BDF | None = None
        #: The outcome dict of ``System.integrate_bdf`` (Rust integrator only).
        self.rust_stats: dict[str, Any] | None = None
        #: The keywords of ``System.integrate_brownian`` (stochastic runs only).
        self.brownian: dict[str, Any] = {}
        #: Receives the noise stream's word position before each frame (stochastic runs).
        self.on_rng: Callable[[int], None] | None = None

    def emit(self, t: float, y: FloatArray) -> SimulationError | None:
        """Record the frame at ``t`` (state ``y``) unless the beads penetrated past the
        maximum of the contact law; then call ``on_frame``."""
        try:
            pos = np.asarray(self.system.positions_from_state(y))
            n_pairs, ratio = self.system.contact_report(pos)
        except _SOLVER_ERRORS as exc:
            return _evaluation_failure(exc, t)
        if n_pairs and ratio < self.breach:
            closest = self.system.closest_contact(pos)
            return _penetration(closest, list(self.system.fiber_offsets), t, self.breach)
        self.times.append(t)
        self.shapes.append(pos)
        if self.on_frame is not None:
            self.on_frame(len(self.times) - 1, t, pos)
        return None

    def integrate(
        self,
        frames: FloatArray,
        y0: FloatArray,
        t_start: float,
        t_end: float,
        on_step: Callable[[Any], None] | None,
        options: dict[str, float],
    ) -> SimulationError | None:
        """Step from ``t_start`` until every frame is recorded; the failure, or ``None``."""
        k = 0
        if frames[0] == t_start:
            if (failure := self.emit(t_start, y0)) is not None:
                return failure
            k = 1
        blocks = self.system.jacobian_coupling == "blocks"
        jac = self._sparse_jacobian if blocks else self.system.jacobian
        try:
            solver = BDF(self.system.rhs, t_start, y0, t_end, jac=jac, **options)
        except _SOLVER_ERRORS as exc:
            return _evaluation_failure(exc, t_start)
        if not blocks:  # a sparse block Jacobian is factorized by scipy's splu
            use_rust_lu(solver)
        self.solver = solver
        t_good = t_start
        while k < len(frames):
            try:
                message = solver.step()
            except _SOLVER_ERRORS as exc:
                return _evaluation_failure(exc, t_good)
            if solver.status == "failed":
                return _step_failure(float(solver.t), str(message), "step size" in str(message))
            self.result.stats.n_steps += 1
            t_good = solver.t
            if on_step is not None:
                on_step(solver)
            if frames[k] <= solver.t:
                dense = solver.dense_output()
                while k < len(frames) and frames[k] <= solver.t:
                    if (failure := self.emit(float(frames[k]), dense(frames[k]))) is not None:
                        return failure
                    k += 1
            if solver.status == "finished" and k < len(frames):
                if (failure := self.emit(float(frames[k]), solver.y)) is not None:
                    return failure
                k += 1
        return None

    def _sparse_jacobian(self, t: float, y: FloatArray) -> csc_matrix:
        """The block Jacobian as a scipy CSC matrix (SPEC §11.4)."""
        n = y.size
        return csc_matrix(self.system.jacobian_sparse(t, y), shape=(n, n))

    def integrate_rust(
        self,
        frames: FloatArray,
        y0: FloatArray,
        t_start: float,
        t_end: float,
        on_step: Callable[[Any], None] | None,
        options: dict[str, float],
    ) -> SimulationError | None:
        """:meth:`integrate` with the core's BDF (``System.integrate_bdf``): the same frames,
        checks and callbacks; the failure, or ``None``."""
        failures: list[SimulationError] = []

        def frame(k: int, t: float, y: FloatArray) -> bool:
            failure = self.emit(t, y)
            if failure is not None:
                failures.append(failure)
                return True
            return False

        step = _core_step_hook(on_step)
        out = self.system.integrate_bdf(
            y0, t_start, t_end, frames, on_frame=frame, on_step=step, **options
        )
        self.rust_stats = out
        self.result.stats.n_steps = int(out["n_steps"])
        if failures:
            return failures[0]
        if out["status"] != "failed":
            return None
        t = float(out["time"])
        if out["failure"] == "evaluation":
            return _evaluation_failure(out["error"], t)
        return _step_failure(t, str(out["message"]), out["failure"] == "step_size")

    def integrate_brownian(
        self,
        frames: FloatArray,
        y0: FloatArray,
        t_start: float,
        t_end: float,
        on_step: Callable[[Any], None] | None,
        options: dict[str, float],
    ) -> SimulationError | None:
        """A stochastic run (``kT > 0``, SPEC §13) with the core's linearly implicit Itô step
        (``System.integrate_brownian``): the same frames, checks and callbacks as
        :meth:`integrate_rust`; the failure, or ``None``."""
        failures: list[SimulationError] = []

        def frame(k: int, t: float, y: FloatArray, word_pos: int) -> bool:
            if self.on_rng is not None:
                self.on_rng(int(word_pos))
            failure = self.emit(t, y)
            if failure is not None:
                failures.append(failure)
                return True
            return False

        step = _core_step_hook(on_step)
        out = self.system.integrate_brownian(
            y0, t_start, frames, on_frame=frame, on_step=step, **self.brownian
        )
        self.rust_stats = out
        self.result.stats.n_steps = int(out["n_steps"])
        if failures:
            return failures[0]
        if out["status"] != "failed":
            return None
        t = float(out["time"])
        message = str(out["message"])
        if message.startswith("dt:"):
            return StepSizeError(f"stochastic step failed at t = {t:.6g}: {message}", time=t)
        return _evaluation_failure(out["error"], t)

    def finish(self, status: str, message: str) -> Result:
        """Store the frames, the solver statistics and ``status`` in the result."""
        res, stats = self.result, self.result.stats
        stats.wall_time = time.perf_counter() - self.wall0
        if self.solver is not None:
            stats.n_lu = self.solver.nlu
        if self.rust_stats is not None:
            # one LU of I - theta dt J per stochastic step
            stats.n_lu = int(self.rust_stats.get("n_lu", self.rust_stats["n_steps"]))
        rhs1, jac1 = self.system.counters
        stats.n_rhs = rhs1 - self.counters0[0]
        stats.n_jacobian = jac1 - self.counters0[1]
        res.times = np.asarray(self.times, dtype=float)
        if self.shapes:
            res.positions = np.asarray(self.shapes)
        else:
            res.positions = np.zeros((0, self.system.n_fiber_beads, 3))
        res.status, res.message = status, message
        res.obstacle_mode = dict(self.system.obstacle_mode)
        return res


def _check_tolerances(rtol: float, atol: float) -> None:
    P.RTOL_P.validate(rtol)
    P.ATOL_P.validate(atol)
