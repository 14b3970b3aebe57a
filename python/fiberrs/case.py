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
* gravity ``-F^G / N_F`` on each bead; repulsion ``F_R = 4 F^G``, cutoff ``R_c = 1.1 (a_i + a_j)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .geometry import (
    Obstacle,
    check_fiber_clear,
    check_gaps,
    check_obstacles_disjoint,
    conformal_obstacle,
)

FloatArray = NDArray[np.float64]

INITIAL_SHAPES = ("equilibrium", "straight")


def _require(cond: bool, name: str, message: str, value: Any) -> None:
    if not cond:
        raise ValueError(f"{name}: {message}, got {value!r}")


def _finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a real number, got {value!r}") from None
    _require(math.isfinite(v), name, "must be finite", value)
    return v


def _positive(name: str, value: Any) -> float:
    v = _finite(name, value)
    _require(v > 0.0, name, "must be > 0", value)
    return v


def _integer(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    v = int(value)
    _require(v >= minimum, name, f"must be an integer >= {minimum}", value)
    return v


def _positions(name: str, value: ArrayLike, n: int | None = None) -> FloatArray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a numeric (N, 3) array") from None
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: all entries must be finite")
    return arr


def midpoint(positions: FloatArray) -> FloatArray:
    """Fiber midpoint: the middle bead (odd ``N_F``) or the middle of the middle bond (even)."""
    n = positions.shape[0]
    if n % 2 == 1:
        return positions[n // 2].copy()
    return 0.5 * (positions[n // 2 - 1] + positions[n // 2])


def straight_fiber(n_beads: int, radius: float) -> FloatArray:
    """A straight horizontal chain of touching beads (spacing ``2a``) centred on the origin."""
    s = (np.arange(n_beads) - (n_beads - 1) / 2.0) * 2.0 * radius
    return np.column_stack([s, np.zeros(n_beads), np.zeros(n_beads)])


@dataclass(frozen=True, eq=False)
class Fiber:
    """A fiber of a hand-built :class:`Scene` (any consistent units).

    ``positions (N_F, 3)`` initial bead centres; ``radius`` bead radius ``a`` (rest bond length
    ``2a``); ``bending_modulus`` ``B = EI``; ``stretching_modulus`` ``S`` (default ``4 B / a^2``,
    i.e. ``S = pi E a^2``); ``weight`` the total buoyant weight ``F^G`` (applied as
    ``F^G / N_F`` per bead along ``-y``).
    """

    positions: FloatArray
    radius: float
    bending_modulus: float
    weight: float
    stretching_modulus: float | None = None

    def __post_init__(self) -> None:
        pos = _positions("fiber.positions", self.positions)
        _require(pos.shape[0] >= 3, "fiber.n_beads", "must be >= 3", pos.shape[0])
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "radius", _positive("fiber.radius", self.radius))
        object.__setattr__(
            self, "bending_modulus", _positive("fiber.bending_modulus", self.bending_modulus)
        )
        object.__setattr__(self, "weight", _finite("fiber.weight", self.weight))
        _require(self.weight >= 0.0, "fiber.weight", "must be >= 0", self.weight)
        s = self.stretching_modulus
        s = 4.0 * self.bending_modulus / self.radius**2 if s is None else s
        object.__setattr__(self, "stretching_modulus", _positive("fiber.stretching_modulus", s))

    @property
    def n_beads(self) -> int:
        """Number of beads ``N_F``."""
        return int(self.positions.shape[0])

    @property
    def length(self) -> float:
        """Fiber length ``L = 2 a N_F`` (SPEC A5)."""
        return 2.0 * self.radius * self.n_beads


@dataclass(frozen=True, eq=False)
class Scene:
    """A hand-built scene: fibers and obstacles with physical parameters (consistent units).

    ``repulsion_strength`` is ``F_R`` (force at contact; the paper uses ``4 F^G``),
    ``cutoff_factor`` is ``R_c / (a_i + a_j)``. ``fiber_fiber_repulsion`` and ``min_index_gap``
    select the fiber–fiber pairs that repel (SPEC §3.2, A3). ``time_unit`` and ``length_unit``
    only label results (``T`` and ``L`` for scenes made from a :class:`Case`).
    """

    fibers: Sequence[Fiber]
    obstacles: Sequence[Obstacle] = ()
    viscosity: float = 1.0
    repulsion_strength: float = 4.0
    cutoff_factor: float = 1.1
    fiber_fiber_repulsion: bool = True
    min_index_gap: int = 2
    length_unit: float = 1.0
    time_unit: float = 1.0
    check_geometry: bool = True

    def __post_init__(self) -> None:
        fibers = tuple(self.fibers)
        _require(len(fibers) >= 1, "fibers", "at least one fiber is required", len(fibers))
        for f in fibers:
            if not isinstance(f, Fiber):
                raise ValueError(f"fibers: entries must be fiberrs.Fiber, got {type(f).__name__}")
        obstacles = tuple(self.obstacles)
        for o in obstacles:
            if not isinstance(o, Obstacle):
                raise ValueError(f"obstacles: entries must be Obstacle, got {type(o).__name__}")
        object.__setattr__(self, "fibers", fibers)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "viscosity", _positive("viscosity", self.viscosity))
        rs = _finite("repulsion_strength", self.repulsion_strength)
        _require(rs >= 0.0, "repulsion_strength", "must be >= 0", rs)
        object.__setattr__(self, "repulsion_strength", rs)
        cf = _finite("cutoff_factor", self.cutoff_factor)
        _require(1.0 < cf <= 3.0, "cutoff_factor", "must be in (1, 3]", cf)
        object.__setattr__(self, "min_index_gap", _integer("min_index_gap", self.min_index_gap, 1))
        if self.check_geometry:
            self.validate_geometry()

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
            check_fiber_clear(f.positions, f.radius, list(self.obstacles))

    @property
    def obstacle_positions(self) -> FloatArray:
        """All obstacle beads, ``(N_O, 3)``."""
        if not self.obstacles:
            return np.zeros((0, 3))
        return np.vstack([o.positions for o in self.obstacles])

    @property
    def obstacle_radii(self) -> FloatArray:
        """All obstacle bead radii, ``(N_O,)``."""
        if not self.obstacles:
            return np.zeros(0)
        return np.concatenate([o.radii for o in self.obstacles])

    @property
    def initial_positions(self) -> FloatArray:
        """All fiber beads, ``(N_F, 3)`` (fibers concatenated)."""
        return np.vstack([f.positions for f in self.fibers])

    def with_fiber_positions(self, positions: ArrayLike) -> Scene:
        """A copy with new initial fiber positions (all fibers concatenated)."""
        pos = _positions("positions", positions, sum(f.n_beads for f in self.fibers))
        new, k = [], 0
        for f in self.fibers:
            new.append(
                Fiber(
                    pos[k : k + f.n_beads],
                    f.radius,
                    f.bending_modulus,
                    f.weight,
                    f.stretching_modulus,
                )
            )
            k += f.n_beads
        kwargs = {fl.name: getattr(self, fl.name) for fl in fields(self)}
        kwargs["fibers"] = new
        return Scene(**kwargs)


@dataclass(frozen=True, eq=False)
class Case:
    """One simulation of the paper in its dimensionless groups (SPEC §6.1), validated on
    construction. Results are in units of ``L`` and ``T = L eta / W``.

    Parameters
    ----------
    n_beads : ``N_F = 1/epsilon``, fiber beads (>= 3).
    Be : elasto-gravitational number ``W L^3 / EI`` (> 0).
    xi : relative length ``L / omega`` (> 0).
    K : conformal-map shape parameter in (-1, 1) (``K > 0`` points up); ``Y`` likewise.
    alpha : obstacle-to-fiber bead radius ratio ``a_O / a`` (> 0).
    ds_over_C : obstacle resolution ``Delta s / C`` in (0, 0.5]; ``N_s = round(1/(ds/C))``.
    touching_beads : use ``N_s = round(C / 2 a_O)`` instead (SPEC A12).
    Dx_over_L, Dy_over_L : initial midpoint position relative to the obstacle centre.
    n_rings : odd number of HCP-stacked obstacle slices (SPEC §5.3).
    initial_shape : ``"equilibrium"`` (free-settling shape at ``Be``, SPEC §6.6), ``"straight"``
        (straight and horizontal), or an ``(N_F, 3)`` array (translated so its midpoint sits at
        ``(D_x, D_y, 0)``).
    repulsion_ratio : ``F_R / F^G`` (4 in the paper); ``cutoff_factor`` ``R_c/(a_i+a_j)`` (1.1).
    fiber_fiber_repulsion, min_index_gap : self-contact of the fiber (SPEC §3.2).
    obstacle : ``True`` for the conformal obstacle, ``False`` for a free fiber (no obstacle).
    """

    n_beads: int = 64
    Be: float = 100.0
    xi: float = 1.0
    K: float = 0.0
    alpha: float = 2.0
    ds_over_C: float = 0.01
    Dx_over_L: float = 0.05
    Dy_over_L: float = 5.0
    n_rings: int = 1
    initial_shape: str | FloatArray = "equilibrium"
    Y: float = 0.0
    touching_beads: bool = False
    repulsion_ratio: float = 4.0
    cutoff_factor: float = 1.1
    fiber_fiber_repulsion: bool = True
    min_index_gap: int = 2
    obstacle: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "n_beads", _integer("n_beads", self.n_beads, 3))
        set_(self, "Be", _positive("Be", self.Be))
        set_(self, "xi", _positive("xi", self.xi))
        for name in ("K", "Y"):
            v = _finite(name, getattr(self, name))
            _require(-1.0 < v < 1.0, name, "must be in (-1, 1)", v)
            set_(self, name, v)
        set_(self, "alpha", _positive("alpha", self.alpha))
        d = _finite("ds_over_C", self.ds_over_C)
        _require(0.0 < d <= 0.5, "ds_over_C", "must be in (0, 0.5]", d)
        set_(self, "ds_over_C", d)
        set_(self, "Dx_over_L", _finite("Dx_over_L", self.Dx_over_L))
        set_(self, "Dy_over_L", _finite("Dy_over_L", self.Dy_over_L))
        n_rings = _integer("n_rings", self.n_rings, 1)
        _require(n_rings % 2 == 1, "n_rings", "must be odd (1, 3, 5, ...)", n_rings)
        set_(self, "n_rings", n_rings)
        shape = self.initial_shape
        if isinstance(shape, str):
            allowed = f"must be one of {INITIAL_SHAPES} or an (N_F, 3) array"
            _require(shape in INITIAL_SHAPES, "initial_shape", allowed, shape)
        else:
            set_(self, "initial_shape", _positions("initial_shape", shape, self.n_beads))
        rr = _finite("repulsion_ratio", self.repulsion_ratio)
        _require(rr >= 0.0, "repulsion_ratio", "must be >= 0", rr)
        set_(self, "repulsion_ratio", rr)
        cf = _finite("cutoff_factor", self.cutoff_factor)
        _require(1.0 < cf <= 3.0, "cutoff_factor", "must be in (1, 3]", cf)
        set_(self, "cutoff_factor", cf)
        set_(self, "min_index_gap", _integer("min_index_gap", self.min_index_gap, 1))
        for name in ("touching_beads", "fiber_fiber_repulsion", "obstacle"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"{name}: must be true or false, got {v!r}")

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
    def bending_modulus(self) -> float:
        """``B = W L^3 / Be`` in units of ``W L^3``."""
        return 1.0 / self.Be

    @property
    def stretching_modulus(self) -> float:
        """``S = 4 B / a^2`` in units of ``W L``."""
        return 4.0 * self.bending_modulus / self.fiber_radius**2

    def parameters(self) -> dict[str, Any]:
        """The case's keyword arguments (arrays as nested lists), for serialisation."""
        out: dict[str, Any] = {}
        for fl in fields(self):
            if fl.name.startswith("_"):
                continue
            v = getattr(self, fl.name)
            out[fl.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def replace(self, **changes: Any) -> Case:
        """A copy with some parameters changed (validated)."""
        params = self.parameters()
        unknown = set(changes) - set(params)
        if unknown:
            raise ValueError(f"unknown Case parameter(s): {', '.join(sorted(unknown))}")
        params.update(changes)
        return Case(**params)

    def obstacles(self) -> list[Obstacle]:
        """The conformal obstacle of the case (SPEC §5), or none for a free fiber."""
        if not self.obstacle:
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

    def scene(self, fiber_positions: FloatArray) -> Scene:
        """The :class:`Scene` of this case with the given initial fiber positions."""
        fiber = Fiber(
            positions=fiber_positions,
            radius=self.fiber_radius,
            bending_modulus=self.bending_modulus,
            weight=1.0,
            stretching_modulus=self.stretching_modulus,
        )
        return Scene(
            fibers=[fiber],
            obstacles=self.obstacles(),
            viscosity=1.0,
            repulsion_strength=self.repulsion_ratio,
            cutoff_factor=self.cutoff_factor,
            fiber_fiber_repulsion=self.fiber_fiber_repulsion,
            min_index_gap=self.min_index_gap,
        )
