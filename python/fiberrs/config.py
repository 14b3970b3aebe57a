"""TOML case files: validated, round-tripping descriptions of a run.

A case file describes either a paper :class:`~fiberrs.Case` (tables ``[fiber]``, ``[obstacle]``,
``[interactions]``, keys named exactly like the ``Case`` keywords) or a hand-built
:class:`~fiberrs.Scene` (``[scene]``, ``[[fibers]]``, ``[[obstacles]]``), plus the common tables
``[meta]``, ``[solver]`` and ``[run]``. Units are those of the objects: ``L`` and ``T = L eta / W``
for a case, the scene's own consistent units for a scene.

Validation happens in two stages, both raising :class:`ConfigError` (a ``ValueError``) whose
lines read ``key.path: message, got value``:

1. the schema (pydantic): unknown keys, wrong types, out-of-range values, missing keys;
2. the physics objects: ``Case``/``Scene`` construction and the geometry checks (obstacle gaps a
   bead could slip through, fibers overlapping an obstacle, overlapping obstacles).

Public functions: :func:`parse_case_toml`, :func:`load_case_toml`, :func:`dump_case_toml`,
:func:`save_case_toml`, :func:`simulation_from_toml`, :func:`template` (and :data:`TEMPLATES`).
"""

from __future__ import annotations

import difflib
import json
import math
import re
import sys
import textwrap
import types
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from .case import INITIAL_SHAPES, Case, Fiber, Scene
from .geometry import (
    Obstacle,
    check_fiber_clear,
    check_gaps,
    check_obstacles_disjoint,
    conformal_obstacle,
    contour_obstacle,
    sorting_lattice,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

if typing.TYPE_CHECKING:
    from .simulation import Simulation

__all__ = [
    "TEMPLATES",
    "CaseFile",
    "ConfigError",
    "config_from_objects",
    "dump_case_toml",
    "load_case_toml",
    "parse_case_toml",
    "save_case_toml",
    "simulation_from_toml",
    "template",
]

#: Version of the case-file layout (written as ``format = 1`` under ``[meta]``).
FORMAT_VERSION = 1


class ConfigError(ValueError):
    """An invalid case file. ``errors`` holds one ``"key.path: message"`` line per problem."""

    def __init__(self, errors: str | Sequence[str], source: str | None = None) -> None:
        self.errors = [errors] if isinstance(errors, str) else list(errors)
        self.source = source
        head = f"{source}: " if source else ""
        super().__init__("\n".join(head + e for e in self.errors))


# ----------------------------------------------------------------------------------------------
# Constrained types (messages name the allowed range; the formatter appends ", got <value>")
# ----------------------------------------------------------------------------------------------


def _rule(pred: Callable[[Any], bool], message: str) -> AfterValidator:
    def check(v: Any) -> Any:
        if not pred(v):
            raise ValueError(message)
        return v

    return AfterValidator(check)


Positive = Annotated[float, _rule(lambda v: v > 0, "must be > 0")]
NonNegative = Annotated[float, _rule(lambda v: v >= 0, "must be >= 0")]
OpenUnit = Annotated[float, _rule(lambda v: -1 < v < 1, "must be in (-1, 1)")]
Cutoff = Annotated[float, _rule(lambda v: 1 < v <= 3, "must be in (1, 3]")]
DsOverC = Annotated[float, _rule(lambda v: 0 < v <= 0.5, "must be in (0, 0.5]")]
DsOverC3 = Annotated[float, _rule(lambda v: 0 < v <= 1 / 3, "must be in (0, 1/3]")]
RTol = Annotated[float, _rule(lambda v: 1e-13 <= v <= 0.1, "must be in [1e-13, 0.1]")]
MaxStep = Annotated[
    float,
    Field(allow_inf_nan=True),
    _rule(lambda v: v > 0 and not math.isnan(v), "must be > 0 (inf for no limit)"),
]
NBeads = Annotated[int, _rule(lambda v: v >= 3, "must be an integer >= 3")]
NFrames = Annotated[int, _rule(lambda v: v >= 2, "must be an integer >= 2")]
IndexGap = Annotated[int, _rule(lambda v: v >= 1, "must be an integer >= 1")]
OddRings = Annotated[
    int, _rule(lambda v: v >= 1 and v % 2 == 1, "must be an odd integer >= 1 (1, 3, 5, ...)")
]
Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Model(BaseModel):
    model_config = ConfigDict(
        extra="forbid", strict=True, allow_inf_nan=False, validate_default=False
    )


def _doc(text: str, default: Any = ...) -> Any:
    return Field(default, description=text)


# ----------------------------------------------------------------------------------------------
# Case tables
# ----------------------------------------------------------------------------------------------


class MetaTable(_Model):
    """Free-form labels of the case (not used by the physics)."""

    name: str = _doc("short name of the case", "")
    description: str = _doc("what the case is", "")
    format: int = _doc("case-file format version", FORMAT_VERSION)

    @field_validator("format")
    @classmethod
    def _format(cls, v: int) -> int:
        if v != FORMAT_VERSION:
            raise ValueError(f"must be {FORMAT_VERSION} (the format this fiberrs reads)")
        return v


class FiberTable(_Model):
    """``[fiber]`` of a Case: the fiber and where it starts (units of L)."""

    n_beads: NBeads = _doc("N_F, number of beads (= L / 2a), >= 3", 64)
    Be: Positive = _doc("elasto-gravitational number W L^3 / EI, > 0", 100.0)
    Dx_over_L: float = _doc("initial midpoint x relative to the obstacle centre (L)", 0.05)
    Dy_over_L: float = _doc("initial midpoint y relative to the obstacle centre (L)", 5.0)
    initial_shape: Any = _doc(
        '"equilibrium" (free-settling shape), "straight", or N_F rows [x, y, z] (L)',
        "equilibrium",
    )

    @field_validator("initial_shape", mode="before")
    @classmethod
    def _shape(cls, v: Any) -> Any:
        if isinstance(v, str):
            if v not in INITIAL_SHAPES:
                raise ValueError('must be "equilibrium", "straight" or an array of [x, y, z] rows')
            return v
        return _rows(v, 3)

    @model_validator(mode="after")
    def _shape_len(self) -> FiberTable:
        s = self.initial_shape
        if not isinstance(s, str) and len(s) != self.n_beads:
            raise _KeyError("initial_shape", f"must have n_beads = {self.n_beads} rows", len(s))
        return self


class ObstacleTable(_Model):
    """``[obstacle]`` of a Case: the conformal-map obstacle (SPEC §5)."""

    enabled: bool = _doc("false for a free fiber (Case keyword `obstacle`)", True)
    xi: Positive = _doc("relative length L / omega (omega = obstacle width), > 0", 1.0)
    K: OpenUnit = _doc("conformal-map shape parameter in (-1, 1); K > 0 points up", 0.0)
    Y: OpenUnit = _doc("second conformal-map parameter in (-1, 1)", 0.0)
    alpha: Positive = _doc("obstacle-to-fiber bead radius ratio a_O / a, > 0", 2.0)
    ds_over_C: DsOverC = _doc("bead spacing over perimeter, N_s = round(1 / ds_over_C)", 0.01)
    touching_beads: bool = _doc("use N_s = round(C / 2 a_O) instead of ds_over_C", False)
    n_rings: OddRings = _doc("odd number of HCP-stacked slices in depth", 1)


class InteractionsTable(_Model):
    """``[interactions]`` of a Case: steric repulsion (SPEC §3)."""

    repulsion_ratio: NonNegative = _doc("F_R / F^G, repulsion at contact, >= 0", 4.0)
    cutoff_factor: Cutoff = _doc("R_c / (a_i + a_j), in (1, 3]", 1.1)
    fiber_fiber_repulsion: bool = _doc("self-contact repulsion of the fiber", True)
    min_index_gap: IndexGap = _doc("beads closer than this along the fiber do not repel", 2)


# ----------------------------------------------------------------------------------------------
# Scene tables
# ----------------------------------------------------------------------------------------------


class SceneTable(_Model):
    """``[scene]``: physical parameters of a hand-built scene (consistent units)."""

    viscosity: Positive = _doc("fluid viscosity eta, > 0", 1.0)
    repulsion_strength: NonNegative = _doc("repulsion force at contact F_R, >= 0", 4.0)
    cutoff_factor: Cutoff = _doc("R_c / (a_i + a_j), in (1, 3]", 1.1)
    fiber_fiber_repulsion: bool = _doc("fiber-fiber and self-contact repulsion", True)
    min_index_gap: IndexGap = _doc("beads closer than this along a fiber do not repel", 2)


class SceneFiber(_Model):
    """One ``[[fibers]]`` entry: explicit ``positions`` or a straight fiber (``n_beads``,
    ``center``, ``angle``); size from ``radius`` or ``length``; stiffness from
    ``bending_modulus`` or ``Be``."""

    n_beads: NBeads | None = _doc("number of beads of a straight fiber, >= 3", None)
    center: Vec2 = _doc("midpoint [x, y] of a straight fiber", [0.0, 0.0])
    angle: float = _doc("angle of a straight fiber to the +x axis (degrees)", 0.0)
    positions: list[Vec3] | None = _doc("bead centres [[x, y, z], ...]", None)
    radius: Positive | None = _doc("bead radius a, > 0 (rest bond length 2a)", None)
    length: Positive | None = _doc("fiber length 2 a N_F, > 0 (instead of radius)", None)
    bending_modulus: Positive | None = _doc("bending modulus B = EI, > 0", None)
    Be: Positive | None = _doc("W L^3 / B with W = weight / length (instead of B)", None)
    weight: NonNegative = _doc("total buoyant weight F^G along -y, >= 0", 1.0)
    stretching_modulus: Positive | None = _doc("S, > 0 (default 4 B / a^2)", None)

    @model_validator(mode="after")
    def _choices(self) -> SceneFiber:
        if self.positions is None and self.n_beads is None:
            raise _KeyError("n_beads", "give n_beads (straight fiber) or positions", None)
        if self.positions is not None:
            if len(self.positions) < 3:
                raise _KeyError("positions", "must hold at least 3 beads", len(self.positions))
            if self.n_beads is not None and self.n_beads != len(self.positions):
                raise _KeyError(
                    "n_beads", f"must equal the {len(self.positions)} rows of positions", None
                )
        if (self.radius is None) == (self.length is None):
            raise _KeyError("radius", "give exactly one of radius or length", None)
        if (self.bending_modulus is None) == (self.Be is None):
            raise _KeyError("bending_modulus", "give exactly one of bending_modulus or Be", None)
        return self

    @property
    def count(self) -> int:
        """Number of beads."""
        return len(self.positions) if self.positions is not None else int(self.n_beads or 0)

    def build(self) -> Fiber:
        """The :class:`~fiberrs.Fiber` (raises ``ValueError`` from its own checks)."""
        n = self.count
        a = self.radius if self.radius is not None else float(self.length or 0) / (2 * n)
        if self.positions is not None:
            pos = np.array(self.positions, dtype=float)
        else:
            s = (np.arange(n) - (n - 1) / 2.0) * 2.0 * a
            th = math.radians(self.angle)
            pos = np.column_stack(
                [
                    self.center[0] + s * math.cos(th),
                    self.center[1] + s * math.sin(th),
                    np.zeros(n),
                ]
            )
        length = 2.0 * a * n
        if self.bending_modulus is not None:
            bend = self.bending_modulus
        else:
            # Be = W L^3 / B with W = weight / L  =>  B = weight L^2 / Be
            bend = max(self.weight, 1e-300) * length**2 / float(self.Be or 1.0)
        return Fiber(pos, a, bend, self.weight, self.stretching_modulus)


class ConformalSpec(_Model):
    """``type = "conformal"``: a conformal-map obstacle (:func:`conformal_obstacle`)."""

    type: Literal["conformal"] = _doc("obstacle kind")
    K: OpenUnit = _doc("shape parameter in (-1, 1)", 0.0)
    Y: OpenUnit = _doc("second map parameter in (-1, 1)", 0.0)
    width: Positive = _doc("horizontal extent of the bead-centre contour, > 0")
    bead_radius: Positive = _doc("obstacle bead radius a_O, > 0")
    ds_over_C: DsOverC3 | None = _doc("N_s = round(1 / ds_over_C), in (0, 1/3]", None)
    n_per_slice: NBeads | None = _doc("explicit beads per slice N_s, >= 3", None)
    touching: bool = _doc("N_s = round(C / 2 a_O)", False)
    n_rings: OddRings = _doc("odd number of slices in depth", 1)
    center: Vec2 = _doc("centre [x, y]", [0.0, 0.0])
    name: str | None = _doc("label used in messages", None)

    @model_validator(mode="after")
    def _one(self) -> ConformalSpec:
        chosen = (self.ds_over_C is not None) + (self.n_per_slice is not None) + self.touching
        if chosen != 1:
            raise _KeyError(
                "ds_over_C", "give exactly one of ds_over_C, n_per_slice or touching = true", None
            )
        return self

    def build(self) -> list[Obstacle]:
        kw: dict[str, Any] = {}
        if self.ds_over_C is not None:
            kw["ds_over_C"] = self.ds_over_C
        elif self.n_per_slice is not None:
            kw["n_per_slice"] = self.n_per_slice
        else:
            kw["touching"] = True
        if self.name is not None:
            kw["name"] = self.name
        return [
            conformal_obstacle(
                self.K,
                self.width,
                self.bead_radius,
                n_rings=self.n_rings,
                center=tuple(self.center),
                Y=self.Y,
                **kw,
            )
        ]


class ContourSpec(_Model):
    """``type = "contour"``: an obstacle from a closed polygon (:func:`contour_obstacle`)."""

    type: Literal["contour"] = _doc("obstacle kind")
    points: list[Vec2] = _doc("closed contour [[x, y], ...] (bead centres)")
    bead_radius: Positive = _doc("obstacle bead radius a_O, > 0")
    n_per_slice: NBeads | None = _doc("beads per slice (default: touching beads)", None)
    spacing: Positive | None = _doc("arc spacing of the beads (instead of n_per_slice)", None)
    n_rings: OddRings = _doc("odd number of slices in depth", 1)
    center: Vec2 | None = _doc("move the contour's centroid here", None)
    name: str = _doc("label used in messages", "contour")

    @model_validator(mode="after")
    def _one(self) -> ContourSpec:
        if self.n_per_slice is not None and self.spacing is not None:
            raise _KeyError("spacing", "give at most one of n_per_slice or spacing", None)
        return self

    def build(self) -> list[Obstacle]:
        return [
            contour_obstacle(
                np.array(self.points, dtype=float),
                self.bead_radius,
                n_per_slice=self.n_per_slice,
                spacing=self.spacing,
                n_rings=self.n_rings,
                center=None if self.center is None else tuple(self.center),
                name=self.name,
            )
        ]


class LatticeSpec(_Model):
    """``type = "lattice"``: the five-circle sorting cell of Fig. 8 (:func:`sorting_lattice`)."""

    type: Literal["lattice"] = _doc("obstacle kind")
    width: Positive = _doc("circle diameter (bead centres), > 0")
    bead_radius: Positive = _doc("obstacle bead radius a_O, > 0")
    spacing: Positive | None = _doc("centre-corner distance (default 1.5 width)", None)
    ds_over_C: DsOverC3 = _doc("N_s = round(1 / ds_over_C), in (0, 1/3]", 0.02)
    center: Vec2 = _doc("centre of the middle circle [x, y]", [0.0, 0.0])

    def build(self) -> list[Obstacle]:
        return sorting_lattice(
            self.width,
            self.bead_radius,
            spacing=self.spacing,
            ds_over_C=self.ds_over_C,
            center=tuple(self.center),
        )


ObstacleSpec = Annotated[
    Union[ConformalSpec, ContourSpec, LatticeSpec],  # noqa: UP007 - discriminated union
    Field(discriminator="type"),
]
_OBSTACLE_KINDS = {"conformal": ConformalSpec, "contour": ContourSpec, "lattice": LatticeSpec}


# ----------------------------------------------------------------------------------------------
# Solver and run
# ----------------------------------------------------------------------------------------------


class SolverTable(_Model):
    """``[solver]``: BDF tolerances (``atol``, ``max_step`` in length / time units)."""

    rtol: RTol = _doc("relative tolerance, in [1e-13, 0.1]", 1e-6)
    atol: Positive = _doc("absolute tolerance (length units), > 0", 1e-8)
    max_step: MaxStep = _doc("largest time step (time units), inf for no limit", math.inf)
    planar: bool | None = _doc("force (true) or forbid (false) the exact 2D reduction", None)


class RunTable(_Model):
    """``[run]``: run length and output cadence (time units)."""

    t_end: Positive = _doc("final time (T for a case), > 0")
    n_frames: NFrames | None = _doc("frames stored, equally spaced in [0, t_end], >= 2", None)
    frame_interval: Positive | None = _doc("time between frames (instead of n_frames)", None)

    @model_validator(mode="after")
    def _cadence(self) -> RunTable:
        if self.n_frames is not None and self.frame_interval is not None:
            msg = "give at most one of n_frames or frame_interval"
            raise _KeyError("frame_interval", msg, None)
        if self.frame_interval is not None:
            q = self.t_end / self.frame_interval
            if abs(q - round(q)) > 1e-9 * max(q, 1.0) or round(q) < 1:
                raise _KeyError(
                    "frame_interval",
                    f"t_end / frame_interval must be a whole number >= 1 (it is {q:.6g})",
                    self.frame_interval,
                )
        return self

    @property
    def frame_count(self) -> int:
        """Number of frames (default 201)."""
        if self.frame_interval is not None:
            return int(round(self.t_end / self.frame_interval)) + 1
        return 201 if self.n_frames is None else int(self.n_frames)

    def frame_times(self) -> np.ndarray:
        """Frame times ``(n_frames,)`` from 0 to ``t_end``."""
        return np.linspace(0.0, self.t_end, self.frame_count)


# ----------------------------------------------------------------------------------------------
# The whole file
# ----------------------------------------------------------------------------------------------

_CASE_TABLES = ("fiber", "obstacle", "interactions")
_SCENE_TABLES = ("scene", "fibers", "obstacles")
#: Case keyword -> (table, key) in a case file.
CASE_KEYS: dict[str, tuple[str, str]] = {
    **{k: ("fiber", k) for k in FiberTable.model_fields},
    **{k: ("obstacle", k) for k in ObstacleTable.model_fields if k != "enabled"},
    "obstacle": ("obstacle", "enabled"),
    **{k: ("interactions", k) for k in InteractionsTable.model_fields},
}


class CaseFile(_Model):
    """A whole case file. Exactly one of the Case tables (``fiber``/``obstacle``/
    ``interactions``) or the Scene tables (``scene``/``fibers``/``obstacles``) is used; ``run``
    is required."""

    meta: MetaTable = Field(default_factory=MetaTable)
    fiber: FiberTable | None = None
    obstacle: ObstacleTable | None = None
    interactions: InteractionsTable | None = None
    scene: SceneTable | None = None
    fibers: list[SceneFiber] | None = None
    obstacles: list[ObstacleSpec] | None = None
    solver: SolverTable = Field(default_factory=SolverTable)
    run: RunTable

    @model_validator(mode="after")
    def _mode(self) -> CaseFile:
        case_t = [t for t in _CASE_TABLES if getattr(self, t) is not None]
        scene_t = [t for t in _SCENE_TABLES if getattr(self, t) is not None]
        if case_t and scene_t:
            raise _KeyError(
                scene_t[0],
                "a file describes either a Case ([fiber], [obstacle], [interactions]) or a "
                f"Scene ([scene], [[fibers]], [[obstacles]]), not both (found [{case_t[0]}])",
                None,
            )
        if scene_t and not self.fibers:
            raise _KeyError("fibers", "a scene needs at least one [[fibers]] entry", None)
        return self

    # --- mode and objects ---------------------------------------------------------------------
    @property
    def is_scene(self) -> bool:
        """True for a hand-built scene, False for a paper Case."""
        return self.fibers is not None

    def case_parameters(self) -> dict[str, Any]:
        """The ``Case`` keyword arguments of a case-mode file."""
        if self.is_scene:
            raise ConfigError("fiber: this file describes a scene, not a Case")
        tables = {
            "fiber": self.fiber or FiberTable(),
            "obstacle": self.obstacle or ObstacleTable(),
            "interactions": self.interactions or InteractionsTable(),
        }
        return {kw: getattr(tables[t], k) for kw, (t, k) in CASE_KEYS.items()}

    def to_case(self) -> Case:
        """The :class:`~fiberrs.Case` (no geometry checks; those need the initial shape)."""
        params = self.case_parameters()
        if not isinstance(params["initial_shape"], str):
            params["initial_shape"] = np.array(params["initial_shape"], dtype=float)
        try:
            return Case(**params)
        except ValueError as exc:
            raise ConfigError(_case_error(str(exc))) from None

    def obstacle_list(self) -> list[Obstacle]:
        """The scene's obstacles, lattices expanded (``ValueError`` keyed by entry)."""
        out: list[Obstacle] = []
        for i, spec in enumerate(self.obstacles or []):
            try:
                out += spec.build()
            except ValueError as exc:
                raise ConfigError(_prefixed(f"obstacles[{i}]", str(exc))) from None
        return out

    def to_scene(self, check_geometry: bool = True) -> Scene:
        """The :class:`~fiberrs.Scene` of a scene-mode file, geometry checked by default."""
        if not self.is_scene:
            raise ConfigError("fibers: this file describes a Case, not a scene")
        fibers = []
        for i, spec in enumerate(self.fibers or []):
            try:
                fibers.append(spec.build())
            except ValueError as exc:
                raise ConfigError(_prefixed(f"fibers[{i}]", str(exc))) from None
        obstacles = self.obstacle_list()
        if check_geometry and obstacles:
            a_min = min(f.radius for f in fibers)
            for obs_spec_index, obs in _obstacle_owners(self.obstacles or [], obstacles):
                try:
                    check_gaps(obs, a_min)
                except ValueError as exc:
                    raise ConfigError(f"obstacles[{obs_spec_index}]: {exc}") from None
            try:
                check_obstacles_disjoint(obstacles)
            except ValueError as exc:
                raise ConfigError(f"obstacles: {exc}") from None
            for i, (spec, f) in enumerate(zip(self.fibers or [], fibers, strict=True)):
                try:
                    check_fiber_clear(f.positions, f.radius, obstacles)
                except ValueError as exc:
                    key = "positions" if spec.positions is not None else "center"
                    raise ConfigError(
                        f"fibers[{i}].{key}: the fiber overlaps an obstacle: {exc}"
                    ) from None
        sc = self.scene or SceneTable()
        try:
            return Scene(
                fibers=fibers,
                obstacles=obstacles,
                viscosity=sc.viscosity,
                repulsion_strength=sc.repulsion_strength,
                cutoff_factor=sc.cutoff_factor,
                fiber_fiber_repulsion=sc.fiber_fiber_repulsion,
                min_index_gap=sc.min_index_gap,
                check_geometry=False,
            )
        except ValueError as exc:
            raise ConfigError(_prefixed("scene", str(exc))) from None

    def build(self, check_geometry: bool = True) -> Case | Scene:
        """The Case or Scene, with every check a run would do (for a Case this computes the
        initial shape, so an ``"equilibrium"`` case may take a moment the first time)."""
        if self.is_scene:
            return self.to_scene(check_geometry)
        case = self.to_case()
        if check_geometry:
            check_case_geometry(case)
        return case

    def simulation(self, check_geometry: bool = True) -> Simulation:
        """A :class:`~fiberrs.Simulation` with the file's tolerances."""
        from .simulation import Simulation

        obj = self.build(check_geometry)
        return Simulation(
            obj, rtol=self.solver.rtol, atol=self.solver.atol, planar=self.solver.planar
        )

    def run_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :meth:`Simulation.run` for this file (``t_end``, ``n_frames``,
        ``max_step``)."""
        return {
            "t_end": self.run.t_end,
            "n_frames": self.run.frame_count,
            "max_step": self.solver.max_step,
        }

    # --- serialisation -------------------------------------------------------------------------
    def to_toml(self, comments: bool = True, header: str | None = None) -> str:
        """TOML text of this file (every key written, defaults included; ``comments`` adds the
        key descriptions). ``parse_case_toml(cf.to_toml())`` gives back an equal object."""
        return _write_toml(self, comments, header)

    def canonical(self) -> dict[str, Any]:
        """Plain dict of everything that affects the trajectory (``meta`` left out), used to
        check that a resumed file belongs to this case."""
        normal = parse_case_toml(self.to_toml(comments=False))  # default tables filled in
        d = normal.model_dump(exclude_none=True, exclude={"meta"})
        return json.loads(json.dumps(d, default=str))


def check_case_geometry(case: Case) -> None:
    """The geometry checks of a Case's scene, keyed to case-file keys (``ConfigError``)."""
    from .simulation import initial_positions

    try:
        obstacles = case.obstacles()
    except ValueError as exc:
        raise ConfigError(_prefixed("obstacle", str(exc))) from None
    if not obstacles:
        return
    try:
        check_gaps(obstacles, case.fiber_radius)
    except ValueError as exc:
        key = "touching_beads" if case.touching_beads else "ds_over_C"
        raise ConfigError(f"obstacle.{key}: {exc}") from None
    pos = initial_positions(case)
    try:
        check_fiber_clear(pos, case.fiber_radius, obstacles)
    except ValueError as exc:
        raise ConfigError(
            f"fiber.Dy_over_L: the initial fiber overlaps the obstacle "
            f"(Dx_over_L = {case.Dx_over_L:g}, Dy_over_L = {case.Dy_over_L:g}): {exc}"
        ) from None


def _obstacle_owners(
    specs: Sequence[Any], obstacles: Sequence[Obstacle]
) -> list[tuple[int, Obstacle]]:
    out: list[tuple[int, Obstacle]] = []
    k = 0
    for i, spec in enumerate(specs):
        n = 5 if isinstance(spec, LatticeSpec) else 1
        out += [(i, o) for o in obstacles[k : k + n]]
        k += n
    return out


class _KeyError(ValueError):
    """A model-level error attributed to one key of the table being validated."""

    def __init__(self, key: str, message: str, value: Any) -> None:
        self.key = key
        self.message = message
        self.value = value
        super().__init__(f"@{key}@{message}" + ("" if value is None else f", got {value!r}"))


_KEY_RE = re.compile(r"^@(\w+)@(.*)$", re.S)


def _prefixed(prefix: str, message: str) -> str:
    """``prefix.key: ...`` when an object's message starts with ``key=`` or ``key:``."""
    m = re.match(r"^(?:fiber\.)?([A-Za-z_]\w*)(=|: )", message)
    if m is None:
        return f"{prefix}: {message}"
    key = m.group(1)
    rest = message if m.group(2) == "=" else message[m.end() :]
    return f"{prefix}.{key}: {rest}"


def _case_error(message: str) -> str:
    m = re.match(r"^(\w+): (.*)$", message, re.S)
    if m and m.group(1) in CASE_KEYS:
        table, key = CASE_KEYS[m.group(1)]
        return f"{table}.{key}: {m.group(2)}"
    return message


def _rows(v: Any, width: int) -> list[list[float]]:
    if not isinstance(v, list) or not v:
        raise ValueError(f"must be a non-empty array of [{', '.join('xyz'[:width])}] rows")
    out = []
    for i, row in enumerate(v):
        ok = isinstance(row, list) and len(row) == width
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in row)
        if not ok or not all(math.isfinite(float(x)) for x in row):
            raise ValueError(f"row {i} must be {width} finite numbers, got {row!r}")
        out.append([float(x) for x in row])
    return out


# ----------------------------------------------------------------------------------------------
# Error formatting
# ----------------------------------------------------------------------------------------------

_TYPE_MESSAGES = {
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "int_type": "must be an integer",
    "int_from_float": "must be an integer",
    "int_parsing": "must be an integer",
    "bool_type": "must be true or false",
    "bool_parsing": "must be true or false",
    "string_type": "must be a string",
    "list_type": "must be an array",
    "dict_type": "must be a table",
    "model_type": "must be a table",
    "model_attributes_type": "must be a table",
    "finite_number": "must be a finite number",
    "missing": "required key missing",
}


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "a table"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _loc_path(loc: Sequence[Any], drop_tags: bool = True) -> list[Any]:
    parts: list[Any] = []
    for p in loc:
        if drop_tags and isinstance(p, str) and p in _OBSTACLE_KINDS and parts:
            continue  # the discriminated-union tag pydantic inserts
        parts.append(p)
    return parts


def _join(parts: Sequence[Any]) -> str:
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(file)"


def _model_at(loc: Sequence[Any]) -> type[BaseModel] | None:
    """The model class describing the table at ``loc`` (for 'allowed keys' hints)."""
    cls: Any = CaseFile
    for p in loc:
        if isinstance(p, int):
            continue
        if isinstance(p, str) and p in _OBSTACLE_KINDS and cls is None:
            cls = _OBSTACLE_KINDS[p]
            continue
        if not (isinstance(cls, type) and issubclass(cls, BaseModel)) or p not in cls.model_fields:
            if p in _OBSTACLE_KINDS:
                cls = _OBSTACLE_KINDS[p]
                continue
            return None
        cls = _unwrap(cls.model_fields[p].annotation)
    return cls if isinstance(cls, type) and issubclass(cls, BaseModel) else None


def _unwrap(tp: Any) -> Any:
    for _ in range(6):
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            models = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            if len(args) == 1:
                tp = args[0]
            elif models and len(models) == len(args):
                return None  # discriminated union: resolved by the tag in loc
            else:
                return tp
        elif origin is list:
            tp = typing.get_args(tp)[0]
        else:
            return tp
    return tp


def _format_error(err: Any) -> str:
    loc = list(err["loc"])
    etype = err["type"]
    value = err.get("input")
    ctx = err.get("ctx") or {}
    if etype == "value_error":
        exc = ctx.get("error")
        text = str(exc) if exc is not None else err["msg"]
        m = _KEY_RE.match(text)
        if m:
            return f"{_join(_loc_path(loc) + [m.group(1)])}: {m.group(2)}"
        # field validators: full message, then the value
        if loc and "got" not in text:
            text += f", got {_fmt_value(value)}"
        return f"{_join(_loc_path(loc))}: {text}"
    path = _join(_loc_path(loc))
    if etype == "extra_forbidden":
        model = _model_at(_loc_path(loc[:-1], drop_tags=False))
        msg = "unknown key"
        if model is not None:
            allowed = list(model.model_fields)
            close = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
            if close:
                msg += f" (did you mean {close[0]!r}?)"
            msg += f"; allowed keys: {', '.join(allowed)}"
        return f"{path}: {msg}"
    if etype == "missing":
        return f"{path}: required key missing"
    if etype == "literal_error":
        return f"{path}: must be {ctx.get('expected', '')}, got {_fmt_value(value)}"
    if etype in ("union_tag_invalid", "union_tag_not_found"):
        kinds = ", ".join(f'"{k}"' for k in _OBSTACLE_KINDS)
        if etype == "union_tag_not_found":
            return f"{path}.type: required key missing (one of {kinds})"
        return f"{path}.type: must be one of {kinds}, got {_fmt_value(ctx.get('tag', value))}"
    if etype in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        if etype == "too_long":
            want = f"at most {hi}"
        else:
            want = f"at least {lo}"
        fixed = _fixed_length(loc)
        if fixed is not None:
            want = f"exactly {fixed}"
        return f"{path}: must have {want} entries, got {ctx.get('actual_length')}"
    base = _TYPE_MESSAGES.get(etype, err["msg"])
    return f"{path}: {base}, got {_fmt_value(value)}"


def _fixed_length(loc: Sequence[Any]) -> int | None:
    key = next((p for p in reversed(loc) if isinstance(p, str)), "")
    if key == "center":
        return 2
    if key == "positions" or (key == "points" and isinstance(loc[-1], int)):
        return 3 if key == "positions" else 2
    return None


def _validation_messages(exc: ValidationError) -> list[str]:
    seen: list[str] = []
    for err in exc.errors():
        m = _format_error(err)
        if m not in seen:
            seen.append(m)
    return seen


# ----------------------------------------------------------------------------------------------
# Reading and writing
# ----------------------------------------------------------------------------------------------


def case_file_from_dict(data: dict[str, Any], source: str | None = None) -> CaseFile:
    """Validate a parsed TOML document (``ConfigError`` listing every schema problem)."""
    try:
        return CaseFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_validation_messages(exc), source) from None


def parse_case_toml(text: str, source: str | None = None, check: bool = False) -> CaseFile:
    """Parse and validate TOML text. ``check=True`` also builds the objects and runs the
    geometry checks (as a run would)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", source) from None
    cf = case_file_from_dict(data, source)
    if check:
        try:
            cf.build()
        except ConfigError as exc:
            raise ConfigError(exc.errors, source) from None
    return cf


def load_case_toml(path: str | Path, check: bool = False) -> CaseFile:
    """Read and validate a case file (see :func:`parse_case_toml`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the case file: {exc}", str(p)) from None
    return parse_case_toml(text, str(p), check)


def simulation_from_toml(path: str | Path) -> Simulation:
    """``Simulation.from_toml``: the checked :class:`~fiberrs.Simulation` of a case file (its
    run settings are in ``load_case_toml(path).run_kwargs()``)."""
    return load_case_toml(path).simulation()


def config_from_objects(
    obj: Any,
    *,
    t_end: float,
    n_frames: int | None = None,
    frame_interval: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float = math.inf,
    planar: bool | None = None,
    name: str = "",
    description: str = "",
) -> CaseFile:
    """A :class:`CaseFile` for a Case, a Scene or a Simulation (its tolerances unless given).

    A Scene's fibers are written with explicit positions, radius and moduli; its conformal and
    contour obstacles with their parameters and ``n_per_slice`` (lattices become five conformal
    obstacles), so the file rebuilds the same beads.
    """
    from .simulation import DEFAULT_ATOL, DEFAULT_RTOL, Simulation

    if isinstance(obj, Simulation):
        rtol = obj.rtol if rtol is None else rtol
        atol = obj.atol if atol is None else atol
        obj = obj.case
    data: dict[str, Any] = {
        "meta": {"name": name, "description": description},
        "solver": {
            "rtol": DEFAULT_RTOL if rtol is None else rtol,
            "atol": DEFAULT_ATOL if atol is None else atol,
            "max_step": max_step,
        },
        "run": {"t_end": t_end},
    }
    if planar is not None:
        data["solver"]["planar"] = planar
    if n_frames is not None:
        data["run"]["n_frames"] = n_frames
    if frame_interval is not None:
        data["run"]["frame_interval"] = frame_interval
    if isinstance(obj, Case):
        params = obj.parameters()
        for kw, (table, key) in CASE_KEYS.items():
            v = params[kw]
            if isinstance(v, (np.floating, np.integer, np.bool_)):
                v = v.item()
            data.setdefault(table, {})[key] = v
    elif isinstance(obj, Scene):
        data["scene"] = {
            "viscosity": obj.viscosity,
            "repulsion_strength": obj.repulsion_strength,
            "cutoff_factor": obj.cutoff_factor,
            "fiber_fiber_repulsion": bool(obj.fiber_fiber_repulsion),
            "min_index_gap": int(obj.min_index_gap),
        }
        data["fibers"] = [
            {
                "positions": np.asarray(f.positions, dtype=float).tolist(),
                "radius": f.radius,
                "bending_modulus": f.bending_modulus,
                "weight": f.weight,
                "stretching_modulus": f.stretching_modulus,
            }
            for f in obj.fibers
        ]
        data["obstacles"] = [_obstacle_spec(o) for o in obj.obstacles]
        if not data["obstacles"]:
            del data["obstacles"]
    else:
        raise TypeError(f"expected a Case, Scene or Simulation, got {type(obj).__name__}")
    return case_file_from_dict(_plain(data))


def _obstacle_spec(o: Obstacle) -> dict[str, Any]:
    if o.kind == "conformal":
        return {
            "type": "conformal",
            "K": float(o.K or 0.0),
            "Y": float(o.Y or 0.0),
            "width": float(o.width),
            "bead_radius": float(o.bead_radius),
            "n_per_slice": int(o.n_per_slice),
            "n_rings": int(o.n_rings),
            "center": [float(c) for c in o.center],
            "name": o.name,
        }
    return {
        "type": "contour",
        "points": np.asarray(o.contour, dtype=float)[:-1].tolist(),
        "bead_radius": float(o.bead_radius),
        "n_per_slice": int(o.n_per_slice),
        "n_rings": int(o.n_rings),
        "name": o.name,
    }


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v


def dump_case_toml(obj: Any, *, comments: bool = True, **run: Any) -> str:
    """TOML text for a :class:`CaseFile`, or for a Case / Scene / Simulation with the run
    settings given as keywords (``t_end``, ``n_frames``, ``rtol``, ... of
    :func:`config_from_objects`)."""
    cf = obj if isinstance(obj, CaseFile) else config_from_objects(obj, **run)
    return cf.to_toml(comments=comments)


def save_case_toml(path: str | Path, obj: Any, *, comments: bool = True, **run: Any) -> Path:
    """``Simulation.to_toml``: write :func:`dump_case_toml` to ``path`` (returned)."""
    p = Path(path)
    p.write_text(dump_case_toml(obj, comments=comments, **run), encoding="utf-8")
    return p


# --- a small TOML writer that keeps comments and key order ------------------------------------


def _toml_value(v: Any, indent: str = "") -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, (list, tuple)) for x in v):
            rows = ",\n".join(f"{indent}    {_toml_value(x)}" for x in v)
            return f"[\n{rows},\n{indent}]"
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _doc_comment(cls: type) -> list[str]:
    doc = " ".join((cls.__doc__ or "").split())
    doc = re.sub(r":\w+:`~?([^`]*)`", r"\1", doc).replace("``", "")
    return [f"# {line}" for line in textwrap.wrap(doc, 96)]


def _table_lines(model: BaseModel, comments: bool) -> list[str]:
    lines = []
    for name, info in type(model).model_fields.items():
        v = getattr(model, name)
        if v is None:
            continue
        line = f"{name} = {_toml_value(v)}"
        if comments and info.description:
            if "\n" in line:
                lines.append(f"# {info.description}")
            else:
                line = f"{line:<34} # {info.description}"
        lines.append(line)
    return lines


def _write_toml(cf: CaseFile, comments: bool, header: str | None) -> str:
    out: list[str] = []
    if header:
        out += [f"# {h}".rstrip() for h in header.splitlines()]
        out.append("")
    order = ["meta"]
    order += list(_SCENE_TABLES) if cf.is_scene else list(_CASE_TABLES)
    order += ["solver", "run"]
    for name in order:
        val = getattr(cf, name)
        if val is None:
            if cf.is_scene or name not in _CASE_TABLES:
                continue
            val = {"fiber": FiberTable, "obstacle": ObstacleTable}.get(name, InteractionsTable)()
        if isinstance(val, list):
            for item in val:
                if comments:
                    out += _doc_comment(type(item))
                out.append(f"[[{name}]]")
                out += _table_lines(item, comments)
                out.append("")
            continue
        if comments:
            out += _doc_comment(type(val))
        out.append(f"[{name}]")
        out += _table_lines(val, comments)
        out.append("")
    return "\n".join(out).rstrip() + "\n"


# ----------------------------------------------------------------------------------------------
# Named templates (fiberrs init --case NAME)
# ----------------------------------------------------------------------------------------------


def _case_template(name: str, description: str, t_end: float, n_frames: int, **kw: Any) -> Any:
    def make() -> CaseFile:
        return config_from_objects(
            Case(**kw), t_end=t_end, n_frames=n_frames, name=name, description=description
        )

    return make


def _lattice_template() -> CaseFile:
    data = {
        "meta": {
            "name": "sorting-lattice",
            "description": "Two fibers (Be = 1000 and 200) through the Fig. 8 sorting cell, xi = 2",
        },
        "scene": {"viscosity": 1.0, "repulsion_strength": 4.0},
        "fibers": [
            {"n_beads": 32, "length": 1.0, "Be": 1000.0, "weight": 1.0, "center": [0.05, 3.0]},
            {"n_beads": 32, "length": 1.0, "Be": 200.0, "weight": 1.0, "center": [0.05, 5.0]},
        ],
        "obstacles": [
            {"type": "lattice", "width": 0.5, "bead_radius": 2.0 / 64, "ds_over_C": 0.02}
        ],
        "run": {"t_end": 40.0, "n_frames": 201},
    }
    return case_file_from_dict(data)


def _contour_template() -> CaseFile:
    data = {
        "meta": {
            "name": "custom-contour",
            "description": "A fiber settling onto a square obstacle given as a polygon",
        },
        "scene": {},
        "fibers": [
            {"n_beads": 32, "length": 1.0, "Be": 100.0, "weight": 1.0, "center": [0.1, 1.5]}
        ],
        "obstacles": [
            {
                "type": "contour",
                "points": [[-0.25, -0.25], [-0.25, 0.25], [0.25, 0.25], [0.25, -0.25]],
                "bead_radius": 2.0 / 64,
            }
        ],
        "run": {"t_end": 20.0, "n_frames": 201},
    }
    return case_file_from_dict(data)


#: Named templates: name -> (one-line description, factory of the CaseFile).
TEMPLATES: dict[str, tuple[str, Callable[[], CaseFile]]] = {
    "set1-gliding": (
        "paper Set I: gliding event on a circle (Fig. 2a,c), ~2 s",
        _case_template(
            "set1-gliding",
            "Paper Set I (Fig. 2a,c): a fiber glides around a circular obstacle and leaves it",
            12.0,
            121,
            n_beads=75,
            Be=200.0,
            xi=7.71,
            alpha=0.61,
            ds_over_C=0.02,
            K=0.0,
            Dx_over_L=0.25,
            Dy_over_L=1.75,
        ),
    ),
    "set2-trapping": (
        "paper Set II: asymmetric trapping on a circle (Fig. 2b,d)",
        _case_template(
            "set2-trapping",
            "Paper Set II (Fig. 2b,d): a fiber wraps around a circular obstacle and stays trapped",
            15.0,
            151,
            n_beads=91,
            Be=210.0,
            xi=9.35,
            alpha=0.61,
            ds_over_C=0.02,
            K=0.0,
            Dx_over_L=0.03,
            Dy_over_L=1.45,
        ),
    ),
    "paper-like": (
        "the parametric-study setup (Figs. 3-6): Be = 100, xi = 1, K = 0, D_y = 5 L",
        _case_template(
            "paper-like",
            "Parametric-study setup of the paper (Figs. 3-6): released 5 L above the obstacle",
            60.0,
            201,
            n_beads=64,
            Be=100.0,
            xi=1.0,
            K=0.0,
            alpha=2.0,
            ds_over_C=0.01,
            Dx_over_L=0.05,
            Dy_over_L=5.0,
        ),
    ),
    "sorting-lattice": (
        "hand-built scene: two fibers in the Fig. 8 sorting cell",
        _lattice_template,
    ),
    "custom-contour": ("hand-built scene: a fiber on a polygonal obstacle", _contour_template),
}

#: The case ``fiberrs demo`` runs.
DEFAULT_TEMPLATE = "set1-gliding"

_HEADER = """fiberrs case file ({name}): {description}
Validate with `fiberrs validate FILE`, run with `fiberrs run FILE [-o OUT.h5]`.
Case units: lengths in L (fiber length; origin at the obstacle centre, gravity along -y),
times in T = L eta / W. Keys of [fiber], [obstacle], [interactions] are fiberrs.Case keywords
([obstacle] enabled = Case(obstacle=...)). A hand-built scene uses [scene], [[fibers]] and
[[obstacles]] instead (see `fiberrs init --case sorting-lattice`)."""


def template(name: str = DEFAULT_TEMPLATE, comments: bool = True) -> str:
    """Commented TOML of a named template (see :data:`TEMPLATES`)."""
    if name not in TEMPLATES:
        raise ConfigError(f"case: unknown template {name!r}; choose one of {', '.join(TEMPLATES)}")
    desc, make = TEMPLATES[name]
    cf = make()
    header = _HEADER.format(name=name, description=cf.meta.description or desc)
    return cf.to_toml(comments=comments, header=header if comments else None)
