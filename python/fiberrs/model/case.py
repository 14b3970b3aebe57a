"""Simulation cases: the paper's dimensionless groups (:class:`Case`) and hand-built scenes
(:class:`Scene`, :class:`Fiber`).

Units (SPEC §6.1). Everything public is in units of the fiber length ``L`` (lengths; origin at
the obstacle centre; gravity along ``-y``; the fiber moves in ``z = 0``) and ``T = L eta / W``
(time). In these units ``eta = 1`` and ``W = 1``, so the fiber weight is ``F^G = W L = 1`` and
forces are in units of ``F^G``. A :class:`Case` maps its groups to model parameters as

* ``a = 1 / (2 N_F)`` (``L = 2 a N_F``, SPEC A5), obstacle width ``omega = 1 / xi``;
* obstacle bead radius ``a_O = alpha a``; ``N_s = round(1 / (ds/C))`` beads per slice
  (or touching beads, ``N_s = round(C / 2 a_O)``, SPEC A12);
* bending modulus ``B = W L^3 / Be = 1 / Be``, stretching modulus ``S = 4 B / a^2``;
* gravity ``-F^G / N_F`` on each bead; repulsion ``F_R = repulsion_ratio F^G``, cutoff
  ``R_c = cutoff_factor (a_i + a_j)`` (defaults: :mod:`fiberrs.params`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import params as P
from .cell import Cell, as_cell
from .errors import ConfigError, record
from .flow import Flow, UniformFlow
from .geometry import (
    Obstacle,
    check_fiber_clear,
    check_gaps,
    check_obstacles_disjoint,
    conformal_obstacle,
)
from .params import INITIAL_SHAPES, key_error
from .rigid import rigid_settling_speed
from .shapes import midpoint, straight_fiber, stretching_from_bending
from .wall import Wall, WallSlipWarning, as_wall

FloatArray = NDArray[np.float64]

__all__ = ["INITIAL_SHAPES", "Case", "Fiber", "Scene", "midpoint", "straight_fiber"]


# ----------------------------------------------------------------------------------------------
# Fiber
# ----------------------------------------------------------------------------------------------


@P.parameter_class(P.POSITIONS, P.RADIUS, P.BENDING, P.WEIGHT, P.STRETCHING, prefix="fiber")
class Fiber:
    """A fiber of a hand-built :class:`Scene` (any consistent units).

    ``positions (N_F, 3)`` initial bead centres; ``radius`` bead radius ``a`` (rest bond length
    ``2a``); ``bending_modulus`` ``B = EI``; ``weight`` the total buoyant weight ``F^G``
    (applied as ``F^G / N_F`` per bead along ``-y``; ``0`` for a neutrally buoyant fiber);
    ``stretching_modulus`` ``S`` (default ``4 B / a^2``, i.e. ``S = pi E a^2``). Ranges and
    defaults: :mod:`fiberrs.params`.
    """

    positions: FloatArray
    radius: float
    bending_modulus: float
    weight: float = P.WEIGHT.default
    stretching_modulus: float | None = P.STRETCHING.default

    def __post_init__(self) -> None:
        n = self.positions.shape[0]
        if n < 3:
            raise key_error("n_beads", "must be an integer >= 3", n)
        if self.stretching_modulus is None:
            s = stretching_from_bending(self.bending_modulus, self.radius)
            object.__setattr__(self, "stretching_modulus", s)

    @property
    def n_beads(self) -> int:
        """Number of beads ``N_F``."""
        return int(self.positions.shape[0])

    @property
    def length(self) -> float:
        """Fiber length ``L = 2 a N_F`` (SPEC A5)."""
        return 2.0 * self.radius * self.n_beads


# ----------------------------------------------------------------------------------------------
# Scene
# ----------------------------------------------------------------------------------------------


@P.parameter_class(
    P.VISCOSITY,
    P.REPULSION,
    P.CUTOFF_FACTOR,
    P.FIBER_FIBER,
    P.MIN_INDEX_GAP,
    P.CHECK_GEOMETRY,
    P.FLOW,
    P.WALL,
    P.OBSTACLE_BELOW_WALL,
    P.CELL,
    P.EWALD_TOLERANCE,
    *P.OBSTACLE_SOLVER_PARAMS,
    P.SCENE_KT,
    P.BROWNIAN_SEED,
)
class Scene:
    """A hand-built scene: fibers and obstacles with physical parameters (consistent units).

    ``fibers`` (one or more :class:`Fiber`), ``obstacles`` (:class:`~fiberrs.Obstacle` s, any
    number), ``viscosity`` ``eta``, ``repulsion_strength`` ``F_R`` (force at contact; the paper
    uses ``4 F^G``), ``cutoff_factor`` ``R_c / (a_i + a_j)``; ``fiber_fiber_repulsion`` and
    ``min_index_gap`` select the fiber-fiber pairs that repel (SPEC §3.2, A3);
    ``check_geometry`` runs :meth:`validate_geometry` on construction; ``flow`` an ambient flow
    (:mod:`fiberrs.flow`, SPEC §11.1) in the scene's units, ``None`` for a quiescent fluid;
    ``wall`` a plane no-slip wall (:class:`~fiberrs.Wall`, SPEC §11.2; one at most, ``None``
    for unbounded fluid). With a wall, fiber bead centres on or below it are refused
    (``ConfigError`` naming ``wall``), and so are obstacle beads unless
    ``obstacle_below_wall = "drop"``, which removes them from :attr:`obstacle_positions` (and so
    from the system, the results, the files and the figures): a bead whose centre is inside
    the wall does nothing physical, the wall replaces it. A flow that does not vanish on the
    wall is allowed with a :class:`~fiberrs.wall.WallSlipWarning` (:meth:`Wall.shear
    <fiberrs.Wall.shear>` is the no-slip shear). These wall checks run whatever
    ``check_geometry`` says (the core refuses such beads anyway).

    ``cell`` a periodic cell (:class:`~fiberrs.Cell`, SPEC §12; ``None`` for unbounded
    fluid): the scene is one unit of an infinite lattice, every bead has an image at
    ``r + n_1 L_1 + n_2 L_2 + n_3 L_3``; the mobility is the periodic RPY tensor (Ewald sums to
    ``ewald_tolerance`` per entry, relative to the largest self mobility), velocities are
    relative to the cell average, a :class:`~fiberrs.UniformFlow` is the mean (superficial)
    velocity through the array, contacts are with the nearest image and positions stay
    unwrapped. Refused with a wall (``cell``) and with a flow that is not uniform (``flow``);
    the core refuses a cell thinner than twice the largest contact cutoff and obstacles that
    overlap their own images across ``L_1`` or ``L_2`` (``cell``).

    How the obstacle constraint is solved (SPEC §11.3; the defaults are the core's):
    ``obstacle_solver`` ``"auto"`` (the dense Cholesky factorization of ``M_OO`` when it fits
    in ``dense_memory_limit`` GiB, else iterative), ``"dense"`` or
    ``"iterative"`` (block-preconditioned conjugate gradients, warm-started, to the relative
    residual ``solver_tolerance`` in at most ``solver_max_iterations`` iterations; a solve that
    does not converge ends the run with :class:`~fiberrs.errors.ObstacleSolveError`);
    ``constraint_rings`` ``"auto"`` or ``"all"`` (exact) or an integer ``K``: the fiber-induced
    response from the ``K`` rings of each obstacle nearest to ``z = 0`` (an approximation; the
    flow response always uses the whole obstacle). What would not fit in ``dense_memory_limit``
    is refused before allocating (:class:`~fiberrs.errors.TooLargeError` with the numbers).
    The rings are those of the obstacles (:attr:`obstacle_ring_layout`).

    ``kT`` the thermal energy ``k_B T`` (force x length; ``0``, the default, is the
    deterministic model) and ``seed`` the seed of its noise (required when ``kT > 0``): with
    ``kT > 0`` the fibers move by Brownian motion (SPEC §13, :doc:`/brownian`). Ranges and
    defaults: :mod:`fiberrs.params`.
    """

    if TYPE_CHECKING:
        fibers: Sequence[Fiber]
        obstacles: Sequence[Obstacle] = ()
    else:  # any value here: __post_init__ checks them, its errors keyed by fiber or obstacle
        fibers: Any
        obstacles: Any = ()
    viscosity: float = P.VISCOSITY.default
    repulsion_strength: float = P.REPULSION.default
    cutoff_factor: float = P.CUTOFF_FACTOR.default
    fiber_fiber_repulsion: bool = P.FIBER_FIBER.default
    min_index_gap: int = P.MIN_INDEX_GAP.default
    check_geometry: bool = P.CHECK_GEOMETRY.default
    flow: Flow | None = P.FLOW.default
    wall: Wall | None = P.WALL.default
    obstacle_below_wall: str = P.OBSTACLE_BELOW_WALL.default
    cell: Cell | None = P.CELL.default
    ewald_tolerance: float = P.EWALD_TOLERANCE.default
    obstacle_solver: str = P.OBSTACLE_SOLVER.default
    constraint_rings: int | str = P.CONSTRAINT_RINGS.default
    dense_memory_limit: float = P.DENSE_MEMORY_LIMIT.default
    solver_tolerance: float = P.SOLVER_TOLERANCE.default
    solver_max_iterations: int = P.SOLVER_MAX_ITERATIONS.default
    kT: float = P.SCENE_KT.default
    seed: int | None = P.BROWNIAN_SEED.default

    def __post_init__(self) -> None:
        _check_flow(self.flow)
        object.__setattr__(self, "wall", as_wall(self.wall))
        _check_cell(self)
        _check_seed(self)
        if isinstance(self.fibers, Fiber):
            raise key_error("fibers", "must be a list of fiberrs.Fiber (wrap one fiber in [ ])")
        try:
            fibers = tuple(self.fibers)
            obstacles = tuple(self.obstacles)
        except TypeError:
            raise key_error("fibers", "must be a list of fiberrs.Fiber") from None
        if not fibers:
            raise key_error("fibers", "at least one fiber is required", 0)
        for i, f in enumerate(fibers):
            if not isinstance(f, Fiber):
                raise key_error(f"fibers[{i}]", "must be a fiberrs.Fiber", type(f).__name__)
        for i, o in enumerate(obstacles):
            if not isinstance(o, Obstacle):
                raise key_error(f"obstacles[{i}]", "must be an Obstacle", type(o).__name__)
        object.__setattr__(self, "fibers", fibers)
        object.__setattr__(self, "obstacles", obstacles)
        if self.check_geometry:
            try:
                self.validate_geometry()
            except ValueError as exc:
                raise ConfigError(record("obstacles", str(exc))) from None
        if self.wall is not None:
            self.wall.check_fibers([f.positions for f in fibers])
            self.wall.obstacle_keep(self._all_obstacle_positions(), self.obstacle_below_wall)
            self.wall.warn_if_slip(self.flow, length=max(f.length for f in fibers), stacklevel=5)

    def validate_geometry(self) -> None:
        """Refuse obstacles a fiber bead can slip through, overlapping obstacles, and fibers that
        start inside or overlapping an obstacle (``ValueError`` saying what to change)."""
        if not self.obstacles:
            return
        a_min = min(f.radius for f in self.fibers)
        check_gaps(list(self.obstacles), a_min)
        if len(self.obstacles) > 1:
            check_obstacles_disjoint(list(self.obstacles))
        for f in self.fibers:
            for shift in _image_shifts(self.cell, f.positions.mean(axis=0)):
                check_fiber_clear(f.positions - shift, f.radius, list(self.obstacles))

    @property
    def fiber_slices(self) -> list[slice]:
        """The bead range of each fiber in the concatenated fiber arrays."""
        out, k = [], 0
        for f in self.fibers:
            out.append(slice(k, k + f.n_beads))
            k += f.n_beads
        return out

    def _all_obstacle_positions(self) -> FloatArray:
        if not self.obstacles:
            return np.zeros((0, 3))
        return np.vstack([o.positions for o in self.obstacles])

    def _obstacle_keep(self) -> NDArray[np.bool_] | None:
        """Mask of the obstacle beads above the wall (``None``: all beads, no wall)."""
        if self.wall is None or not self.obstacles:
            return None
        return self.wall.obstacle_keep(self._all_obstacle_positions(), "drop")

    @property
    def obstacle_positions(self) -> FloatArray:
        """All obstacle beads the system holds, ``(N_O, 3)`` (without those on or below the
        wall when ``obstacle_below_wall = "drop"``)."""
        pos = self._all_obstacle_positions()
        keep = self._obstacle_keep()
        return pos if keep is None else pos[keep]

    @property
    def obstacle_radii(self) -> FloatArray:
        """All obstacle bead radii, ``(N_O,)`` (as :attr:`obstacle_positions`)."""
        if not self.obstacles:
            return np.zeros(0)
        rad = np.concatenate([o.radii for o in self.obstacles])
        keep = self._obstacle_keep()
        return rad if keep is None else rad[keep]

    @property
    def obstacle_ring_layout(self) -> tuple[list[int], list[int]]:
        """``(beads per ring, obstacle index of each ring)`` of :attr:`obstacle_positions`, the
        core's ``obstacle_rings`` and ``obstacle_ring_obstacle``: each obstacle's ``n_rings``
        rings of ``n_per_slice`` consecutive beads (one ring of every bead for
        :meth:`Obstacle.from_beads <fiberrs.Obstacle.from_beads>`), counting only the beads
        kept above the wall; rings left empty are omitted."""
        keep = self._obstacle_keep()
        sizes: list[int] = []
        owners: list[int] = []
        start = 0
        for j, o in enumerate(self.obstacles):
            for _ in range(int(o.n_rings)):
                n = int(o.n_per_slice)
                kept = n if keep is None else int(np.count_nonzero(keep[start : start + n]))
                start += n
                if kept:
                    sizes.append(kept)
                    owners.append(j)
        return sizes, owners

    @property
    def n_dropped_obstacle_beads(self) -> int:
        """Obstacle beads left out because their centres are on or below the wall."""
        keep = self._obstacle_keep()
        return 0 if keep is None else int(np.sum(~keep))

    @property
    def initial_positions(self) -> FloatArray:
        """All fiber beads, ``(N_F, 3)`` (fibers concatenated)."""
        return np.vstack([f.positions for f in self.fibers])

    def parameters(self) -> dict[str, Any]:
        """The scene's keyword arguments (fibers and obstacles as objects)."""
        return {fl.name: getattr(self, fl.name) for fl in fields(self)}

    def replace(self, **changes: Any) -> Scene:
        """A copy with some parameters changed (validated)."""
        return _replace(self, changes)

    def with_fiber_positions(self, positions: ArrayLike) -> Scene:
        """A copy with new initial fiber positions (all fibers concatenated)."""
        n = sum(f.n_beads for f in self.fibers)
        pos = P.POSITIONS.validate(positions)
        if pos.shape != (n, 3):
            raise ConfigError(record("positions", f"expected shape ({n}, 3)", pos.shape))
        new = [
            Fiber(pos[s], f.radius, f.bending_modulus, f.weight, f.stretching_modulus)
            for f, s in zip(self.fibers, self.fiber_slices, strict=True)
        ]
        with warnings.catch_warnings():  # the flow and the wall were checked already
            warnings.simplefilter("ignore", WallSlipWarning)
            return self.replace(fibers=new)


def _image_shifts(cell: Cell | None, point: FloatArray) -> list[FloatArray]:
    """The lattice translations ``t`` whose obstacle images may touch a fiber near ``point``:
    none but ``0`` in free space; in a cell the 27 around the one that brings ``point`` nearest
    to the origin (the fiber is checked at ``positions - t`` against the obstacles)."""
    if cell is None:
        return [np.zeros(3)]
    vectors = cell.vectors
    n0 = np.round(np.linalg.solve(vectors.T, point))
    return [
        (n0 + np.array([i, j, k])) @ vectors
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
    ]


def _check_cell(obj: Any) -> None:
    """Converts ``obj.cell`` (:func:`~fiberrs.model.cell.as_cell`) and refuses what a cell
    cannot hold (SPEC §12.3): a wall (``cell``), a flow that is not uniform (``flow``)."""
    cell = as_cell(obj.cell)
    object.__setattr__(obj, "cell", cell)
    if cell is None:
        return
    if obj.wall is not None:
        raise key_error(
            "cell",
            "a wall together with a periodic cell is not supported (a later step); give one or "
            "the other",
        )
    if obj.flow is not None and not isinstance(obj.flow, UniformFlow):
        raise key_error(
            "flow",
            "a periodic cell takes a UniformFlow only (the mean, superficial velocity through "
            "the array); linear and Poiseuille flows are not periodic (shear would need "
            "Lees-Edwards conditions)",
            type(obj.flow).__name__,
        )


def _check_seed(obj: Any) -> None:
    """A stochastic case (``kT > 0``) needs the seed of its noise (``seed``)."""
    if obj.kT > 0 and obj.seed is None:
        raise key_error(
            "seed",
            "required when kT > 0: the seed of the thermal noise (an integer in [0, 2^64 - 1]; "
            "the same seed gives the same trajectory)",
        )


def _check_flow(flow: Any) -> None:
    if flow is not None and not isinstance(flow, Flow):
        raise key_error(
            "flow",
            "must be a fiberrs flow (UniformFlow, ShearFlow, ...) or None",
            type(flow).__name__,
        )


def _replace(obj: Any, changes: dict[str, Any]) -> Any:
    params = obj.parameters()
    unknown = set(changes) - set(params) - set(getattr(obj, "__aliases__", {}))
    if unknown:
        name = type(obj).__name__
        raise ConfigError(
            [record(k, f"unknown {name} parameter; allowed: {', '.join(params)}") for k in unknown]
        )
    params.update(changes)
    return type(obj)(**params)


# ----------------------------------------------------------------------------------------------
# Case
# ----------------------------------------------------------------------------------------------


@P.parameter_class(
    P.N_BEADS,
    P.BE,
    P.XI,
    P.K,
    P.ALPHA,
    P.DS_OVER_C_P,
    P.DX,
    P.DY,
    P.N_RINGS,
    P.INITIAL_SHAPE,
    P.Y,
    P.TOUCHING,
    P.REPULSION_RATIO,
    P.CUTOFF_FACTOR,
    P.FIBER_FIBER,
    P.MIN_INDEX_GAP,
    P.WITH_OBSTACLE,
    P.WEIGHT_RATIO,
    P.FLOW,
    P.WALL,
    P.OBSTACLE_BELOW_WALL,
    P.CELL,
    P.EWALD_TOLERANCE,
    *P.OBSTACLE_SOLVER_PARAMS,
    P.KT,
    P.BROWNIAN_SEED,
)
class Case:
    """One simulation of the paper in its dimensionless groups (SPEC §6.1), validated on
    construction. Results are in units of ``L`` and ``T = L eta / W``.

    Ranges, defaults and units: :mod:`fiberrs.params`, ``fiberrs schema``.

    Parameters
    ----------
    n_beads
        ``N_F = 1/epsilon``, fiber beads (>= 3).
    Be
        elasto-gravitational number ``W L^3 / EI`` (> 0).
    xi
        relative length ``L / omega`` (> 0).
    K, Y
        conformal-map shape parameters in (-1, 1) (``K > 0`` points up).
    alpha
        obstacle-to-fiber bead radius ratio ``a_O / a`` (> 0).
    ds_over_C
        obstacle resolution ``Delta s / C`` in (0, 1/3]; ``N_s = round(1/(ds/C))``.
    touching_beads
        use ``N_s = round(C / 2 a_O)`` instead (SPEC A12).
    Dx_over_L, Dy_over_L
        initial midpoint position relative to the obstacle centre.
    n_rings
        odd number of HCP-stacked obstacle slices (SPEC §5.3).
    initial_shape
        ``"equilibrium"`` (free-settling shape at ``Be``, SPEC §6.6), ``"straight"``
        (straight and horizontal), or an ``(N_F, 3)`` array (translated so its midpoint sits at
        ``(D_x, D_y, 0)``).
    repulsion_ratio, cutoff_factor
        the repulsion's strength ``F_R / (W L)`` (4 in the paper, where ``F^G = W L``) and
        range ``R_c/(a_i+a_j)``.
    fiber_fiber_repulsion, min_index_gap
        self-contact of the fiber (SPEC §3.2).
    with_obstacle
        ``True`` for the conformal obstacle, ``False`` for a free fiber (the old
        keyword ``obstacle=`` still works, with a ``DeprecationWarning``).
    flow
        an ambient flow (:mod:`fiberrs.flow`) with velocities in ``L / T = W / eta`` and
        rates in ``1 / T``, or ``None``. Its dimensionless groups: :attr:`flow_speed_ratio`
        ``U / V_perp`` (flow against settling) and :attr:`elastoviscous_number`
        ``mu = 8 pi eta U L^3 / B = 8 pi U Be`` for a uniform or Poiseuille flow of speed ``U``,
        ``8 pi eta gamma L^4 / B = 8 pi gamma Be`` for a linear flow of rate ``gamma``
        (SPEC §11.1; the number that matters for a neutrally buoyant fiber,
        ``repulsion_ratio`` and ``weight`` aside).
    weight
        ``F^G`` in units of ``W L`` (1: the fiber settles; 0: neutrally buoyant, carried
        by the flow only).
    wall
        a plane no-slip wall (:class:`~fiberrs.Wall`, SPEC §11.2) in units of ``L``, or
        ``None``. Gravity is along ``-y`` and the obstacle centre at the origin, so a floor a
        distance ``h`` below the obstacle centre is ``Wall(point=(0, -h, 0), normal=(0, 1,
        0))`` (planar runs stay possible: its normal has no ``z`` component); a wall at one end
        of the obstacle (as in the experiment) has normal ``(0, 0, 1)`` (3D runs). One wall at
        most. A flow that does not vanish on the wall gets a
        :class:`~fiberrs.wall.WallSlipWarning` (:meth:`Wall.shear <fiberrs.Wall.shear>` is the
        no-slip shear). The geometry against the wall is checked by
        :func:`~fiberrs.schema.check_case_geometry` and when the scene is built.
    obstacle_below_wall
        ``"refuse"`` (default) or ``"drop"`` the obstacle beads whose
        centres are on or below the wall (see :class:`Scene`).
    cell
        a periodic cell (:class:`~fiberrs.Cell`, SPEC §12) in units of ``L``, or ``None``:
        the case's obstacle becomes one post per cell of an infinite array (e.g.
        :meth:`Cell.dld <fiberrs.Cell.dld>` for a deterministic lateral displacement array;
        a depth of :attr:`post_depth` makes the post span the cell, an infinitely deep post),
        and a :class:`~fiberrs.UniformFlow` the mean flow through it (see :class:`Scene`).
    ewald_tolerance
        accuracy of the periodic sums per mobility entry (in a cell only), in
        ``[1e-15, 0.1]``.
    obstacle_solver, constraint_rings, dense_memory_limit
        how the obstacle constraint is
        solved: dense or iterative, exact or from the central rings, memory budget in GiB
        (SPEC §11.3, see :class:`Scene`). Deep obstacles (large ``n_rings``) past the budget
        need ``"iterative"``, which ``"auto"`` picks.
    solver_tolerance, solver_max_iterations
        the iterative solver's stopping rule (relative
        residual, iterations per solve).
    kT
        the thermal energy ``k_B T`` in ``W L^2`` (>= 0; ``0``, the default, is the
        deterministic model). With ``kT > 0`` the fiber moves by Brownian motion (SPEC §13,
        :doc:`/brownian`); its groups are :attr:`peclet_number` ``Pe = W L^2 / kT`` and
        :attr:`persistence_ratio` ``l_p / L = Pe / Be``.
    seed
        the seed of the thermal noise, an integer in ``[0, 2^64 - 1]``; required when
        ``kT > 0`` (the same seed gives the same trajectory, bit for bit).

    Raises
    ------
    ConfigError
        (:class:`fiberrs.ConfigError`, also a ``ValueError``) when a parameter is out of its
        range or of the wrong type, or when the parameters contradict each other (an
        ``initial_shape`` array without ``n_beads`` rows); its ``records`` name each offending
        key.

    Notes
    -----
    The model parameters derived from the groups (SPEC §6.1) are listed in
    :mod:`fiberrs.case` and returned by the properties below.

    Examples
    --------
    >>> import fiberrs
    >>> case = fiberrs.Case(n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05,
    ...                     Dx_over_L=0.3, Dy_over_L=1.2, initial_shape="straight")
    >>> case.Be, case.n_beads
    (50.0, 16)
    >>> round(case.v_perp, 3)  # the rigid broadside settling speed, in L / T
    0.304
    >>> case.replace(Be=100.0).Be  # a copy with one group changed, validated again
    100.0
    >>> fiberrs.Case(Be=-1.0)
    Traceback (most recent call last):
        ...
    fiberrs.model.errors.ConfigError: Be: must be > 0, got -1.0
    """

    n_beads: int = P.N_BEADS.default
    Be: float = P.BE.default
    xi: float = P.XI.default
    K: float = P.K.default
    alpha: float = P.ALPHA.default
    ds_over_C: float = P.DS_OVER_C_P.default
    Dx_over_L: float = P.DX.default
    Dy_over_L: float = P.DY.default
    n_rings: int = P.N_RINGS.default
    initial_shape: str | FloatArray = P.INITIAL_SHAPE.default
    Y: float = P.Y.default
    touching_beads: bool = P.TOUCHING.default
    repulsion_ratio: float = P.REPULSION_RATIO.default
    cutoff_factor: float = P.CUTOFF_FACTOR.default
    fiber_fiber_repulsion: bool = P.FIBER_FIBER.default
    min_index_gap: int = P.MIN_INDEX_GAP.default
    with_obstacle: bool = P.WITH_OBSTACLE.default
    weight: float = P.WEIGHT_RATIO.default
    flow: Flow | None = P.FLOW.default
    wall: Wall | None = P.WALL.default
    obstacle_below_wall: str = P.OBSTACLE_BELOW_WALL.default
    cell: Cell | None = P.CELL.default
    ewald_tolerance: float = P.EWALD_TOLERANCE.default
    obstacle_solver: str = P.OBSTACLE_SOLVER.default
    constraint_rings: int | str = P.CONSTRAINT_RINGS.default
    dense_memory_limit: float = P.DENSE_MEMORY_LIMIT.default
    solver_tolerance: float = P.SOLVER_TOLERANCE.default
    solver_max_iterations: int = P.SOLVER_MAX_ITERATIONS.default
    kT: float = P.KT.default
    seed: int | None = P.BROWNIAN_SEED.default

    __aliases__ = {"obstacle": "with_obstacle"}

    def __post_init__(self) -> None:
        _check_flow(self.flow)
        object.__setattr__(self, "wall", as_wall(self.wall))
        _check_cell(self)
        _check_seed(self)
        if self.wall is not None:
            self.wall.warn_if_slip(self.flow, length=1.0, stacklevel=5)
        shape = self.initial_shape
        if isinstance(shape, str):
            if shape not in INITIAL_SHAPES:
                raise key_error(
                    "initial_shape", 'must be "equilibrium", "straight" or an (N_F, 3) array', shape
                )
            return
        try:
            arr = np.array(shape, dtype=float)
        except (TypeError, ValueError):
            raise key_error("initial_shape", "must be a numeric (N_F, 3) array") from None
        if arr.shape != (self.n_beads, 3):
            raise key_error(
                "initial_shape", f"expected shape ({self.n_beads}, 3) (n_beads rows)", arr.shape
            )
        if not np.all(np.isfinite(arr)):
            raise key_error("initial_shape", "all entries must be finite")
        object.__setattr__(self, "initial_shape", arr)

    @property
    def obstacle(self) -> bool:
        """Deprecated spelling of :attr:`with_obstacle`."""
        warnings.warn(
            "Case.obstacle is deprecated; use Case.with_obstacle", DeprecationWarning, stacklevel=2
        )
        return bool(self.with_obstacle)

    # --- derived model parameters (units of L, T; SPEC §6.1) ---------------------------------
    @property
    def fiber_radius(self) -> float:
        """Fiber bead radius ``a = 1/(2 N_F)`` in units of ``L``."""
        return 0.5 / self.n_beads

    @property
    def obstacle_width(self) -> float:
        """Obstacle width ``omega = L / xi`` in units of ``L``."""
        return 1.0 / self.xi

    @property
    def obstacle_bead_radius(self) -> float:
        """Obstacle bead radius ``a_O = alpha a`` in units of ``L``."""
        return self.alpha * self.fiber_radius

    @property
    def post_depth(self) -> float:
        """The depth of the case's obstacle as a periodic post, ``n_rings sqrt(3) a_O`` in
        units of ``L`` (its rings are stacked ``sqrt(3) a_O`` apart, SPEC §5.3): a cell of this
        period along the post's axis makes the post span it (an infinitely deep post)."""
        return self.n_rings * math.sqrt(3.0) * self.obstacle_bead_radius

    @property
    def bending_modulus(self) -> float:
        """``B = W L^3 / Be`` in units of ``W L^3``."""
        return 1.0 / self.Be

    @property
    def stretching_modulus(self) -> float:
        """``S = 4 B / a^2`` in units of ``W L``."""
        return stretching_from_bending(self.bending_modulus, self.fiber_radius)

    @property
    def v_perp(self) -> float:
        """``V_perp`` in ``L / T``: the rigid bead rod of weight ``W L`` falling broadside
        (SPEC §6.4; the reference speed even for a neutrally buoyant fiber)."""
        return rigid_settling_speed(
            self.n_beads, radius=self.fiber_radius, viscosity=1.0, weight=1.0
        )

    @property
    def flow_speed_ratio(self) -> float | None:
        """``U / V_perp``: the flow's characteristic speed against the settling speed, with
        ``U`` the flow speed (uniform, Poiseuille) or ``gamma L`` (linear flows of rate
        ``gamma``, ``L = 1``); ``None`` without a flow."""
        if self.flow is None:
            return None
        rate = self.flow.rate
        return (self.flow.speed if rate is None else rate * 1.0) / self.v_perp

    @property
    def elastoviscous_number(self) -> float | None:
        """``mu = 8 pi eta U L^3 / B = 8 pi U Be`` (uniform, Poiseuille: ``U`` the flow speed)
        or ``8 pi eta gamma L^4 / B = 8 pi gamma Be`` (linear flows: ``gamma = |G|_2``), in the
        case's units ``eta = L = 1``, ``B = 1 / Be``; ``None`` without a flow."""
        if self.flow is None:
            return None
        rate = self.flow.rate
        scale = self.flow.speed if rate is None else rate
        return 8.0 * math.pi * scale * self.Be

    @property
    def peclet_number(self) -> float:
        """The gravitational Péclet number ``Pe = W L^2 / kT`` (SPEC §13.1; ``inf`` for the
        deterministic model ``kT = 0``)."""
        return math.inf if self.kT == 0 else 1.0 / self.kT

    @property
    def persistence_ratio(self) -> float:
        """``l_p / L = B / (kT L) = Pe / Be``, the persistence length over the fiber length
        (``inf`` for ``kT = 0``)."""
        return self.peclet_number / self.Be

    def describe_thermal(self) -> str:
        """The thermal groups in one clause (``"kT = 0.01 W L^2, Pe = 100, l_p/L = 2"``), or
        ``"deterministic (kT = 0)"``."""
        if self.kT == 0:
            return "deterministic (kT = 0)"
        return (
            f"kT = {self.kT:g} W L^2, Pe = {self.peclet_number:.4g}, "
            f"l_p/L = {self.persistence_ratio:.4g}, seed {self.seed}"
        )

    def parameters(self) -> dict[str, Any]:
        """The case's keyword arguments (arrays as nested lists), for serialisation."""
        out: dict[str, Any] = {}
        for fl in fields(self):
            v = getattr(self, fl.name)
            out[fl.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def replace(self, **changes: Any) -> Case:
        """A copy with some parameters changed (validated)."""
        return _replace(self, changes)

    def obstacles(self) -> list[Obstacle]:
        """The conformal obstacle of the case (SPEC §5), or none for a free fiber."""
        if not self.with_obstacle:
            return []
        kwargs: dict[str, Any] = (
            {"touching": True} if self.touching_beads else {"ds_over_C": self.ds_over_C}
        )
        return [
            conformal_obstacle(
                self.K,
                self.obstacle_width,
                self.obstacle_bead_radius,
                n_rings=self.n_rings,
                Y=self.Y,
                **kwargs,
            )
        ]

    def place(self, shape: FloatArray) -> FloatArray:
        """Translate a fiber shape so its midpoint sits at ``(D_x, D_y, 0)`` (units of ``L``)."""
        shape = np.asarray(shape, dtype=float)
        target = np.array([self.Dx_over_L, self.Dy_over_L, 0.0])
        return shape - midpoint(shape) + target

    def scene(self, fiber_positions: FloatArray, check_geometry: bool = True) -> Scene:
        """The :class:`Scene` of this case with the given initial fiber positions."""
        fiber = Fiber(
            positions=fiber_positions,
            radius=self.fiber_radius,
            bending_modulus=self.bending_modulus,
            weight=self.weight,
            stretching_modulus=self.stretching_modulus,
        )
        with warnings.catch_warnings():  # the case warned about its flow and wall already
            warnings.simplefilter("ignore", WallSlipWarning)
            return Scene(
                fibers=[fiber],
                obstacles=self.obstacles(),
                viscosity=1.0,
                repulsion_strength=self.repulsion_ratio,
                cutoff_factor=self.cutoff_factor,
                fiber_fiber_repulsion=self.fiber_fiber_repulsion,
                min_index_gap=self.min_index_gap,
                check_geometry=check_geometry,
                flow=self.flow,
                wall=self.wall,
                obstacle_below_wall=self.obstacle_below_wall,
                cell=self.cell,
                ewald_tolerance=self.ewald_tolerance,
                **{p.name: getattr(self, p.name) for p in P.OBSTACLE_SOLVER_PARAMS},
                kT=self.kT,  # W L^2 = F^G L: the scene's force x length
                seed=self.seed,
            )
