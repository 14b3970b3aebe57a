"""The case-file schema: the TOML tables as pydantic models, generated from the parameter model
(:mod:`fiberrs.params`), and :class:`CaseFile`, a whole validated file.

A case file describes either a paper :class:`~fiberrs.Case` (tables ``[fiber]``, ``[obstacle]``,
``[interactions]``: exactly the ``Case`` fields, grouped) or a hand-built
:class:`~fiberrs.Scene` (``[scene]``, ``[[fibers]]``, ``[[obstacles]]``, and ``[suspension]``:
fibers placed at random from a seed, :func:`~fiberrs.suspension.suspension`), plus ``[meta]``,
``[solver]`` and ``[run]``, and for both the optional ``[flow]`` (an ambient flow) and
``[wall]`` (a plane no-slip wall: ``point``, ``normal``, ``obstacle_below_wall``; one at most)
and ``[cell]`` (a periodic cell, SPEC §12: ``kind`` and its keys, ``ewald_tolerance``; one at
most).
How the obstacle constraint is solved (SPEC §11.3): ``obstacle_solver``, ``constraint_rings``
and ``dense_memory_limit`` in ``[obstacle]`` (a Case) or ``[scene]`` (a Scene), the
iterative solver's ``solver_tolerance`` and ``solver_max_iterations`` in ``[solver]`` (both).
Units are those of the objects: ``L`` and ``T = L eta / W`` for a case, the scene's own
consistent units for a scene.

Validation raises :class:`~fiberrs.errors.ConfigError` whose records read
``table.key: rule, got value``: first the schema (unknown keys, types, ranges, missing keys),
then, in :meth:`CaseFile.build`, the objects and the geometry checks. Checking a Case's geometry
uses a straight fiber at the release point (it integrates nothing); the exact initial shape is
checked again when the :class:`~fiberrs.Simulation` is built.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Any, Literal, NamedTuple, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator

from ..model import params as P
from ..model.case import INITIAL_SHAPES, Case, Fiber, Scene
from ..model.cell import CELL_KINDS, Cell
from ..model.errors import ConfigError, record
from ..model.flow import FLOW_KINDS
from ..model.geometry import (
    Obstacle,
    check_fiber_clear,
    check_gaps,
    check_obstacles_disjoint,
    conformal_obstacle,
    contour_obstacle,
    sorting_lattice,
)
from ..model.params import Param, key_error, records_from
from ..model.shapes import midpoint, straight_fiber
from ..model.suspension import suspension
from ..model.wall import Wall
from .toml_writer import parse_toml, write_case_file

__all__ = [
    "CASE_KEYS",
    "CASE_SHARED_KEYS",
    "CASE_TABLES",
    "CELL_KEYS",
    "SHARED_TABLES",
    "CaseFile",
    "case_file_from_dict",
    "check_case_geometry",
    "config_from_objects",
    "json_schema",
    "ReferenceRow",
    "reference_rows",
    "shared_table_keys",
    "shared_table_parameters",
]

#: Version of the case-file layout (written as ``format = 1`` under ``[meta]``).
FORMAT_VERSION = 1


class _Model(BaseModel):
    model_config = ConfigDict(
        extra="forbid", strict=True, allow_inf_nan=False, validate_default=False
    )


def _table(
    name: str,
    doc: str,
    params: Sequence[Param],
    base: type = _Model,
    tag: str | None = None,
    tag_key: str = "type",
) -> Any:
    """A strict pydantic model with one field per parameter (TOML key = ``toml_key`` extra or
    the parameter name); ``tag`` adds the ``type = "tag"`` key of an obstacle kind (or
    ``kind = "tag"`` of a flow, with ``tag_key``)."""
    fields: dict[str, Any] = {}
    if tag is not None:
        what = "flow kind" if tag_key == "kind" else "obstacle kind"
        fields[tag_key] = (Literal[tag], Field(..., description=what))
    for p in params:
        key = p.extra.get("toml_key", p.name)
        # A tuple default as validated (and parsed back from TOML): a list.
        default = list(p.default) if isinstance(p.default, tuple) else p.default
        fields[key] = (p.annotation(strict=True), p.field(default=default))
    model: Any = create_model(name, __base__=base, __doc__=doc, **fields)
    model.__params__ = {p.extra.get("toml_key", p.name): p for p in params}
    return model


# ----------------------------------------------------------------------------------------------
# Case tables: the Case fields, grouped
# ----------------------------------------------------------------------------------------------

#: Table -> the Case parameters it holds (the only place the grouping is written).
CASE_TABLES: dict[str, tuple[Param, ...]] = {
    "fiber": (P.N_BEADS, P.BE, P.DX, P.DY, P.INITIAL_SHAPE, P.WEIGHT_RATIO, P.KT, P.BROWNIAN_SEED),
    "obstacle": (
        P.WITH_OBSTACLE,
        P.XI,
        P.K,
        P.Y,
        P.ALPHA,
        P.DS_OVER_C_P,
        P.TOUCHING,
        P.N_RINGS,
        P.OBSTACLE_SOLVER,
        P.CONSTRAINT_RINGS,
        P.DENSE_MEMORY_LIMIT,
    ),
    "interactions": (P.REPULSION_RATIO, P.CUTOFF_FACTOR, P.FIBER_FIBER, P.MIN_INDEX_GAP),
}

#: Case keyword -> (table, key) in a case file.
CASE_KEYS: dict[str, tuple[str, str]] = {
    p.name: (table, p.extra.get("toml_key", p.name))
    for table, ps in CASE_TABLES.items()
    for p in ps
}
#: The obstacle solver's stopping rule, in ``[solver]`` with the BDF tolerances (Case and Scene).
SOLVER_SHARED_PARAMS: tuple[Param, ...] = (P.SOLVER_TOLERANCE, P.SOLVER_MAX_ITERATIONS)

#: Case keyword -> the table it is read from that a Scene shares (not a Case table).
CASE_SHARED_KEYS: dict[str, tuple[str, str]] = {
    "flow": ("flow", ""),  # the whole [flow] table
    "wall": ("wall", ""),  # [wall] point, normal
    "obstacle_below_wall": ("wall", "obstacle_below_wall"),
    "cell": ("cell", ""),  # [cell] kind and its keys
    "ewald_tolerance": ("cell", "ewald_tolerance"),
    **{p.name: ("solver", p.name) for p in SOLVER_SHARED_PARAMS},
}
_missing = set(P.model_params(Case)) - set(CASE_KEYS) - set(CASE_SHARED_KEYS)
if _missing:  # pragma: no cover - a Case field without a table is a programming error
    raise RuntimeError(f"Case fields without a case-file table: {sorted(_missing)}")


class MetaTable(_Model):
    """Free-form labels of the case (not used by the physics)."""

    name: str = Field("", description="short name of the case")
    description: str = Field("", description="what the case is")
    format: int = Field(FORMAT_VERSION, description="case-file format version")

    @model_validator(mode="after")
    def _format(self) -> MetaTable:
        if self.format != FORMAT_VERSION:
            raise key_error(
                "format", f"must be {FORMAT_VERSION} (the format this fiberrs reads)", self.format
            )
        return self


class _FiberBase(_Model):
    @model_validator(mode="before")
    @classmethod
    def _shape(cls, data: Any) -> Any:
        shape = data.get("initial_shape") if isinstance(data, dict) else None
        if shape is None or isinstance(shape, str):
            if isinstance(shape, str) and shape not in INITIAL_SHAPES:
                raise key_error(
                    "initial_shape",
                    'must be "equilibrium", "straight" or an array of [x, y, z] rows',
                    shape,
                )
            return data
        rows = shape if isinstance(shape, list) else None
        ok = rows is not None and len(rows) > 0
        ok = ok and all(
            isinstance(r, list)
            and len(r) == 3
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in r)
            and all(math.isfinite(float(x)) for x in r)
            for r in rows  # type: ignore[union-attr]
        )
        if not ok:
            raise key_error("initial_shape", "must be an array of finite [x, y, z] rows")
        n = data.get("n_beads", P.N_BEADS.default)
        if isinstance(n, int) and len(rows) != n:  # type: ignore[arg-type]
            raise key_error("initial_shape", f"must have n_beads = {n} rows", len(rows))  # type: ignore[arg-type]
        return data


FiberTable = _table(
    "FiberTable",
    "``[fiber]`` of a Case: the fiber and where it starts (units of L).",
    CASE_TABLES["fiber"],
    _FiberBase,
)
ObstacleTable = _table(
    "ObstacleTable",
    "``[obstacle]`` of a Case: the conformal-map obstacle (SPEC §5) and how its constraint is "
    "solved (SPEC §11.3).",
    CASE_TABLES["obstacle"],
)
InteractionsTable = _table(
    "InteractionsTable",
    "``[interactions]`` of a Case: steric repulsion (SPEC §3).",
    CASE_TABLES["interactions"],
)

# ----------------------------------------------------------------------------------------------
# Scene tables
# ----------------------------------------------------------------------------------------------

SceneTable = _table(
    "SceneTable",
    "``[scene]``: physical parameters of a hand-built scene (consistent units) and how the "
    "obstacle constraint is solved (SPEC §11.3).",
    (
        P.VISCOSITY,
        P.REPULSION,
        P.CUTOFF_FACTOR,
        P.FIBER_FIBER,
        P.MIN_INDEX_GAP,
        P.OBSTACLE_SOLVER,
        P.CONSTRAINT_RINGS,
        P.DENSE_MEMORY_LIMIT,
        P.SCENE_KT,
        P.BROWNIAN_SEED,
    ),
)


class _SceneFiberBase(_Model):
    @model_validator(mode="after")
    def _choices(self) -> Any:
        s: Any = self
        if s.positions is None and s.n_beads is None:
            raise key_error("n_beads", "give n_beads (straight fiber) or positions")
        if s.positions is not None:
            if len(s.positions) < 3:
                raise key_error("positions", "must hold at least 3 beads", len(s.positions))
            if s.n_beads is not None and s.n_beads != len(s.positions):
                raise key_error("n_beads", f"must equal the {len(s.positions)} rows of positions")
        if (s.radius is None) == (s.length is None):
            raise key_error("radius", "give exactly one of radius or length")
        if (s.bending_modulus is None) == (s.Be is None):
            raise key_error("bending_modulus", "give exactly one of bending_modulus or Be")
        if s.theta is not None and s.angle is not None:
            raise key_error("theta", "give theta or the deprecated angle, not both")
        if s.Be is not None and s.weight == 0:
            raise key_error("Be", "needs weight > 0 (Be = W L^3 / B); give bending_modulus")
        return self

    @property
    def count(self) -> int:
        """Number of beads."""
        s: Any = self
        return len(s.positions) if s.positions is not None else int(s.n_beads or 0)

    def direction(self) -> tuple[float, float]:
        """Unit vector of a straight fiber: ``(sin theta, -cos theta)`` (theta from ``-y``)."""
        s: Any = self
        if s.angle is not None:
            phi = math.radians(s.angle)
            return math.cos(phi), math.sin(phi)
        theta = 0.5 * math.pi if s.theta is None else s.theta
        return math.sin(theta), -math.cos(theta)

    def build(self) -> Fiber:
        """The :class:`~fiberrs.Fiber` (``ConfigError`` from its own checks)."""
        s: Any = self
        n = self.count
        a = s.radius if s.radius is not None else float(s.length) / (2 * n)
        if s.positions is not None:
            pos = np.array(s.positions, dtype=float)
        else:
            line = straight_fiber(n, a)[:, 0]
            tx, ty = self.direction()
            pos = np.column_stack([s.center[0] + line * tx, s.center[1] + line * ty, np.zeros(n)])
        length = 2.0 * a * n
        # Be = W L^3 / B with W = weight / L  =>  B = weight L^2 / Be
        bend = s.bending_modulus if s.bending_modulus is not None else s.weight * length**2 / s.Be
        return Fiber(pos, a, bend, s.weight, s.stretching_modulus)


SceneFiber = _table(
    "SceneFiber",
    "One ``[[fibers]]`` entry: explicit ``positions`` or a straight fiber (``n_beads``, "
    "``center``, ``theta``); size from ``radius`` or ``length``; stiffness from "
    "``bending_modulus`` or ``Be``.",
    (
        P.FIBER_N_BEADS,
        P.CENTER,
        P.THETA,
        P.ANGLE_DEG,
        P.FIBER_POSITIONS,
        P.FIBER_RADIUS,
        P.FIBER_LENGTH,
        P.FIBER_BENDING,
        P.FIBER_BE,
        P.WEIGHT,
        P.STRETCHING,
    ),
    _SceneFiberBase,
)


class _SuspensionBase(_Model):
    def build(self, obstacles: Sequence[Obstacle] = ()) -> list[Fiber]:
        """The fibers (:func:`~fiberrs.suspension.suspension`, placed clear of ``obstacles``;
        ``ConfigError`` keyed by the table's keys)."""
        s: Any = self
        return suspension(
            s.n_fibers,
            s.n_beads,
            s.Be,
            tuple(s.region),
            s.seed,
            shape=s.shape,
            orientation=s.orientation,
            min_gap=s.min_gap,
            obstacles=obstacles,
            weight=s.weight,
        )


SuspensionTable = _table(
    "SuspensionTable",
    "``[suspension]`` of a scene: ``n_fibers`` fibers placed at random in ``region`` without "
    "overlap (:func:`~fiberrs.suspension.suspension`; units of L: length 1, a = 1 / (2 n_beads), "
    "B = 1 / Be, weight in W L), after the ``[[fibers]]`` entries and clear of them and of the "
    "``[[obstacles]]`` by ``min_gap``; the seed makes them the same on every build.",
    P.SUSPENSION_PARAMS,
    _SuspensionBase,
)


def _renamed(data: Any, old: str, new: str) -> Any:
    """A table with the deprecated key ``old`` read as ``new`` (its replacement)."""
    if not (isinstance(data, dict) and old in data):
        return data
    if new in data:
        raise key_error(old, f"give {new} ({old} is its old name), not both")
    out = {k: v for k, v in data.items() if k != old}
    out[new] = data[old]
    return out


class _ConformalBase(_Model):
    @model_validator(mode="before")
    @classmethod
    def _alias(cls, data: Any) -> Any:
        return _renamed(data, "touching", "touching_beads")

    @model_validator(mode="after")
    def _one(self) -> Any:
        s: Any = self
        chosen = (s.ds_over_C is not None) + (s.n_per_slice is not None) + bool(s.touching_beads)
        if chosen != 1:
            raise key_error(
                "ds_over_C", "give exactly one of ds_over_C, n_per_slice or touching_beads = true"
            )
        return self

    def build(self) -> list[Obstacle]:
        s: Any = self
        kw: dict[str, Any] = {}
        if s.ds_over_C is not None:
            kw["ds_over_C"] = s.ds_over_C
        elif s.n_per_slice is not None:
            kw["n_per_slice"] = s.n_per_slice
        else:
            kw["touching"] = True
        if s.name is not None:
            kw["name"] = s.name
        return [
            conformal_obstacle(
                s.K,
                s.width,
                s.bead_radius,
                n_rings=s.n_rings,
                center=tuple(s.center),
                Y=s.Y,
                **kw,
            )
        ]


ConformalSpec = _table(
    "ConformalSpec",
    '``type = "conformal"``: a conformal-map obstacle (:func:`~fiberrs.conformal_obstacle`).',
    (
        P.K,
        P.Y,
        P.OBS_WIDTH,
        P.OBS_BEAD_RADIUS,
        P.OBS_DS,
        P.N_PER_SLICE,
        P.OBS_TOUCHING,
        P.N_RINGS,
        P.OBS_CENTER,
        P.OBS_NAME,
    ),
    _ConformalBase,
    tag="conformal",
)


class _ContourBase(_Model):
    @model_validator(mode="after")
    def _one(self) -> Any:
        s: Any = self
        if s.n_per_slice is not None and s.spacing is not None:
            raise key_error("spacing", "give at most one of n_per_slice or spacing")
        return self

    def build(self) -> list[Obstacle]:
        s: Any = self
        return [
            contour_obstacle(
                np.array(s.points, dtype=float),
                s.bead_radius,
                n_per_slice=s.n_per_slice,
                spacing=s.spacing,
                n_rings=s.n_rings,
                center=None if s.center is None else tuple(s.center),
                name=s.name or "contour",
            )
        ]


ContourSpec = _table(
    "ContourSpec",
    '``type = "contour"``: an obstacle from a closed polygon (:func:`~fiberrs.contour_obstacle`).',
    (
        P.CONTOUR_POINTS,
        P.OBS_BEAD_RADIUS,
        P.N_PER_SLICE,
        P.ARC_SPACING,
        P.N_RINGS,
        P.CONTOUR_CENTER,
        P.OBS_NAME,
    ),
    _ContourBase,
    tag="contour",
)


class _LatticeBase(_Model):
    @model_validator(mode="before")
    @classmethod
    def _alias(cls, data: Any) -> Any:
        return _renamed(data, "spacing", "center_distance")

    def build(self) -> list[Obstacle]:
        s: Any = self
        return sorting_lattice(
            s.width,
            s.bead_radius,
            K=s.K,
            Y=s.Y,
            center_distance=s.center_distance,
            ds_over_C=s.ds_over_C,
            center=tuple(s.center),
            cells=(int(s.cells[0]), int(s.cells[1])),
        )


LatticeSpec = _table(
    "LatticeSpec",
    '``type = "lattice"``: the five-circle sorting cell of Fig. 8, or an array of ``cells`` '
    "such cells (:func:`~fiberrs.sorting_lattice`).",
    (
        P.K,
        P.Y,
        P.LATTICE_WIDTH,
        P.OBS_BEAD_RADIUS,
        P.CENTER_DISTANCE,
        P.LATTICE_DS,
        P.OBS_CENTER.with_(doc="centre of the middle circle [x, y]"),
        P.LATTICE_CELLS,
    ),
    _LatticeBase,
    tag="lattice",
)


class _BeadsBase(_Model):
    @model_validator(mode="after")
    def _sizes(self) -> Any:
        s: Any = self
        if len(s.radii) != len(s.positions):
            raise key_error(
                "radii", f"must have one entry per bead ({len(s.positions)})", len(s.radii)
            )
        return self

    def build(self) -> list[Obstacle]:
        s: Any = self
        return [Obstacle.from_beads(s.positions, s.radii, name=s.name or "beads")]


BeadsSpec = _table(
    "BeadsSpec",
    '``type = "beads"``: any bead set held fixed (:meth:`~fiberrs.Obstacle.from_beads`).',
    (P.BEAD_POSITIONS, P.BEAD_RADII, P.OBS_NAME),
    _BeadsBase,
    tag="beads",
)


#: Obstacle kind -> its table model.
OBSTACLE_KINDS: dict[str, Any] = {
    "conformal": ConformalSpec,
    "contour": ContourSpec,
    "lattice": LatticeSpec,
    "beads": BeadsSpec,
}

ObstacleSpec = Annotated[
    Union[ConformalSpec, ContourSpec, LatticeSpec, BeadsSpec],  # noqa: UP007 - discriminated union
    Field(discriminator="type"),
]

# ----------------------------------------------------------------------------------------------
# Flow ([flow], for a Case and a Scene alike)
# ----------------------------------------------------------------------------------------------


class _FlowBase(_Model):
    _flow_class: Any = None

    def build(self) -> Any:
        """The flow object (:mod:`fiberrs.flow`)."""
        kw = {k: getattr(self, k) for k in type(self).model_fields if k != "kind"}
        return self._flow_class(**kw)


def _flow_table(kind: str, cls: Any) -> Any:
    model = _table(
        f"{cls.__name__}Table",
        f'``[flow] kind = "{kind}"``: ' + " ".join((cls.__doc__ or "").split()),
        list(P.model_params(cls).values()),
        _FlowBase,
        tag=kind,
        tag_key="kind",
    )
    model._flow_class = cls
    return model


#: Flow kind -> its table model.
FLOW_TABLES: dict[str, Any] = {k: _flow_table(k, c) for k, c in FLOW_KINDS.items()}

FlowSpec = Annotated[
    Union[tuple(FLOW_TABLES.values())],  # noqa: UP007 - discriminated union
    Field(discriminator="kind"),
]


# ----------------------------------------------------------------------------------------------
# Wall ([wall], for a Case and a Scene alike)
# ----------------------------------------------------------------------------------------------


class _WallBase(_Model):
    @model_validator(mode="after")
    def _wall(self) -> Any:
        try:
            self.build()
        except ConfigError as exc:
            r = exc.records[0]
            value = [r.value] if r.has_value else []
            raise key_error(r.key.removeprefix("wall."), r.rule, *value) from None
        return self

    def build(self) -> Any:
        """The :class:`~fiberrs.Wall` (``ConfigError`` naming ``wall.<key>``)."""
        s: Any = self
        return Wall(point=s.point, normal=s.normal)

    def case_parameters(self) -> dict[str, Any]:
        """The ``Case`` / ``Scene`` keyword arguments of the table (``wall``,
        ``obstacle_below_wall``)."""
        s: Any = self
        return {"wall": self.build(), "obstacle_below_wall": s.obstacle_below_wall}


WallTable = _table(
    "WallTable",
    "``[wall]``: a plane no-slip wall through point with normal pointing into the fluid "
    "(SPEC §11.2; one wall at most; length units of the file).",
    (P.WALL_POINT, P.WALL_NORMAL, P.OBSTACLE_BELOW_WALL),
    _WallBase,
)


# ----------------------------------------------------------------------------------------------
# Cell ([cell], for a Case and a Scene alike)
# ----------------------------------------------------------------------------------------------

#: Cell kind -> its own keys in ``[cell]`` (the arguments of :meth:`~fiberrs.Cell.from_recipe`).
CELL_KEYS = P.CELL_KEYS
_kinds_text = ", ".join(f'"{k}"' for k in CELL_KINDS)

#: The keys of ``[cell]`` (defined once in :mod:`fiberrs.params`; :class:`~fiberrs.Cell`
#: validates through the same parameters).
CELL_TABLE_PARAMS: tuple[Param, ...] = (*P.CELL_KEY_PARAMS, P.EWALD_TOLERANCE)
_EDGES = {"lx": 0, "ly": 1, "lz": 2}


class _CellBase(_Model):
    @model_validator(mode="after")
    def _cell(self) -> Any:
        self.build()
        return self

    def recipe(self) -> dict[str, Any]:
        """The cell's keys as :attr:`fiberrs.Cell.recipe` holds them (``kind`` and its keys;
        ``kind = "vectors"`` when only ``vectors`` is given)."""
        s: Any = self
        kind = s.kind
        if kind is None:
            if s.vectors is None:
                raise key_error("kind", f"give the cell's kind ({_kinds_text}), or its vectors")
            kind = "vectors"
        out: dict[str, Any] = {"kind": kind}
        for key in type(self).model_fields:
            if key in ("kind", "ewald_tolerance"):
                continue
            v = getattr(s, key)
            if v is not None:
                out[key] = v
        return out

    def build(self) -> Cell:
        """The :class:`~fiberrs.Cell` (errors raised as ``key_error`` of this table, so that
        a case file names them ``cell.<key>``)."""
        recipe = self.recipe()
        try:
            return Cell.from_recipe(recipe)
        except ConfigError as exc:
            r = exc.records[0]
            key = r.key.removeprefix("cell.")
            rule = r.rule
            if key in _EDGES:  # Cell.box names its edges
                rule = f"entry {_EDGES[key]} ({key}) {rule}"
                key = "lengths"
            value = [r.value] if r.has_value else []
            raise key_error(key, rule, *value) from None
        except ValueError as exc:  # the core's check of the vectors (not independent, ...)
            key = "vectors" if recipe["kind"] == "vectors" else "kind"
            raise key_error(key, str(exc).removeprefix(f"cell.{key}: ")) from None

    def case_parameters(self) -> dict[str, Any]:
        """The ``Case`` / ``Scene`` keyword arguments of the table (``cell``,
        ``ewald_tolerance``)."""
        s: Any = self
        return {"cell": self.build(), "ewald_tolerance": s.ewald_tolerance}


CellTable = _table(
    "CellTable",
    "``[cell]``: a periodic cell (SPEC §12; one at most): the scene is one cell of an infinite "
    'lattice. kind = "dld" (spacing, row_shift, depth: one post of a deterministic lateral '
    'displacement array, driven along -y), "sorting" (center_distance, depth: the Fig. 8 '
    'lattice), "cubic" (side), "box" (lengths) or "vectors" (vectors: L1, L2, L3 as rows); '
    "ewald_tolerance sets the accuracy of the periodic sums. "
    "Length units of the file.",
    CELL_TABLE_PARAMS,
    _CellBase,
)


# ----------------------------------------------------------------------------------------------
# Solver and run
# ----------------------------------------------------------------------------------------------

SolverTable = _table(
    "SolverTable",
    "``[solver]``: BDF tolerances (``atol``, ``max_step`` in length / time units) and the "
    "stopping rule of the iterative obstacle solves.",
    (
        P.RTOL_P,
        P.ATOL_P,
        P.MAX_STEP_P,
        P.PLANAR,
        P.INTEGRATOR_P,
        P.JACOBIAN_P,
        *SOLVER_SHARED_PARAMS,
        *P.BROWNIAN_SOLVER_PARAMS,
    ),
)


class _RunBase(_Model):
    @model_validator(mode="after")
    def _cadence(self) -> Any:
        s: Any = self
        if s.n_frames is not None and s.frame_interval is not None:
            raise key_error("frame_interval", "give at most one of n_frames or frame_interval")
        if s.frame_interval is not None:
            q = s.t_end / s.frame_interval
            if abs(q - round(q)) > 1e-9 * max(q, 1.0) or round(q) < 1:
                raise key_error(
                    "frame_interval",
                    f"t_end / frame_interval must be a whole number >= 1 (it is {q:.6g})",
                    s.frame_interval,
                )
        return self

    @property
    def frame_count(self) -> int:
        """Number of frames (default :data:`fiberrs.params.DEFAULT_N_FRAMES`)."""
        s: Any = self
        if s.frame_interval is not None:
            return int(round(s.t_end / s.frame_interval)) + 1
        return P.DEFAULT_N_FRAMES if s.n_frames is None else int(s.n_frames)

    def frame_times(self) -> np.ndarray:
        """Frame times ``(n_frames,)`` from 0 to ``t_end``."""
        s: Any = self
        return np.linspace(0.0, s.t_end, self.frame_count)


RunTable = _table(
    "RunTable",
    "``[run]``: run length and output cadence (time units).",
    (P.T_END, P.N_FRAMES, P.FRAME_INTERVAL),
    _RunBase,
)

# ----------------------------------------------------------------------------------------------
# The whole file
# ----------------------------------------------------------------------------------------------

_SCENE_TABLES = ("scene", "fibers", "obstacles", "suspension")


class CaseFile(_Model):
    """A whole case file. Exactly one of the Case tables (``fiber``/``obstacle``/
    ``interactions``) or the Scene tables (``scene``/``fibers``/``obstacles``) is used; ``run``
    is required."""

    meta: MetaTable = Field(default_factory=MetaTable)  # type: ignore[arg-type]
    fiber: FiberTable | None = None  # type: ignore[valid-type]
    obstacle: ObstacleTable | None = None  # type: ignore[valid-type]
    interactions: InteractionsTable | None = None  # type: ignore[valid-type]
    scene: SceneTable | None = None  # type: ignore[valid-type]
    fibers: list[SceneFiber] | None = None  # type: ignore[valid-type]
    obstacles: list[ObstacleSpec] | None = None
    suspension: SuspensionTable | None = None  # type: ignore[valid-type]
    flow: FlowSpec | None = None  # type: ignore[valid-type]
    wall: WallTable | None = None  # type: ignore[valid-type]
    cell: CellTable | None = None  # type: ignore[valid-type]
    if TYPE_CHECKING:  # tables built at run time (create_model): opaque to type checkers
        solver: Any
        run: Any
    else:
        solver: SolverTable = Field(default_factory=SolverTable)
        run: RunTable

    @model_validator(mode="before")
    @classmethod
    def _one_wall(cls, data: Any) -> Any:
        walls = data.get("wall") if isinstance(data, dict) else None
        if isinstance(walls, list):
            raise key_error(
                "wall",
                "one wall at a time: give one [wall] table, not [[wall]] (two-wall channels are "
                "not supported)",
                len(walls),
            )
        cells = data.get("cell") if isinstance(data, dict) else None
        if isinstance(cells, list):
            raise key_error(
                "cell", "one periodic cell: give one [cell] table, not [[cell]]", len(cells)
            )
        return data

    def table_order(self) -> list[str]:
        """The tables of this file in the order they are written: ``meta``, the case's (or the
        scene's) tables, ``wall``, ``cell``, ``flow``, ``solver``, ``run``."""
        tables = _SCENE_TABLES if self.is_scene else tuple(CASE_TABLES)
        return ["meta", *tables, "wall", "cell", "flow", "solver", "run"]

    @model_validator(mode="after")
    def _mode(self) -> CaseFile:
        case_t = [t for t in CASE_TABLES if getattr(self, t) is not None]
        scene_t = [t for t in _SCENE_TABLES if getattr(self, t) is not None]
        if case_t and scene_t:
            raise key_error(
                scene_t[0],
                "a file describes either a Case ([fiber], [obstacle], [interactions]) or a "
                "Scene ([scene], [[fibers]], [[obstacles]], [suspension]), not both (found "
                f"[{case_t[0]}])",
            )
        if scene_t and not self.fibers and self.suspension is None:
            raise key_error(
                "fibers", "a scene needs at least one [[fibers]] entry or a [suspension] table"
            )
        return self

    # --- mode and objects ---------------------------------------------------------------------
    @property
    def n_fibers(self) -> int:
        """Number of fibers the file describes: one for a Case; for a scene its ``[[fibers]]``
        and the ``[suspension]``'s ``n_fibers``."""
        if not self.is_scene:
            return 1
        extra = 0 if self.suspension is None else int(self.suspension.n_fibers)
        return len(self.fibers or []) + extra

    @property
    def is_scene(self) -> bool:
        """True for a hand-built scene, False for a paper Case."""
        return self.fibers is not None or self.suspension is not None

    def table(self, name: str) -> Any:
        """A Case table, filled with defaults when the file leaves it out."""
        val = getattr(self, name)
        if val is None and name in CASE_TABLES:
            return _CASE_TABLE_MODELS[name]()
        return val

    def case_parameters(self) -> dict[str, Any]:
        """The ``Case`` keyword arguments of a case-mode file."""
        if self.is_scene:
            raise ConfigError(record("fiber", "this file describes a scene, not a Case"))
        return {kw: getattr(self.table(t), k) for kw, (t, k) in CASE_KEYS.items()}

    def flow_object(self) -> Any:
        """The ambient flow of the file (:mod:`fiberrs.flow`), or ``None``."""
        if self.flow is None:
            return None
        try:
            return self.flow.build()
        except ConfigError as exc:
            raise ConfigError(_unprefix(exc.records, "flow")).prefixed("flow") from None

    def wall_parameters(self) -> dict[str, Any]:
        """``wall`` and ``obstacle_below_wall`` of the ``[wall]`` table (empty without one)."""
        return {} if self.wall is None else self.wall.case_parameters()

    def cell_parameters(self) -> dict[str, Any]:
        """``cell`` and ``ewald_tolerance`` of the ``[cell]`` table (empty without one)."""
        return {} if self.cell is None else self.cell.case_parameters()

    def shared_parameters(self, table: str) -> dict[str, Any]:
        """The ``Case`` / ``Scene`` keywords of one of the :data:`SHARED_TABLES` (``flow``:
        ``flow``; ``wall``: ``wall``, ``obstacle_below_wall``; ``cell``: ``cell``,
        ``ewald_tolerance``); a table the file leaves out gives ``{"flow": None}``,
        ``{"wall": None}``, ``{"cell": None}``."""
        if getattr(self, table) is None:
            return {table: None}
        if table == "flow":
            return {"flow": self.flow_object()}
        if table == "wall":
            return self.wall_parameters()
        if table == "cell":
            return self.cell_parameters()
        raise KeyError(table)

    def obstacle_solve_parameters(self) -> dict[str, Any]:
        """``solver_tolerance`` and ``solver_max_iterations`` of the ``[solver]`` table (the
        ``Case`` / ``Scene`` keywords)."""
        return {p.name: getattr(self.solver, p.name) for p in SOLVER_SHARED_PARAMS}

    def to_case(self) -> Case:
        """The :class:`~fiberrs.Case` (no geometry checks; see :meth:`build`)."""
        params = {
            **self.case_parameters(),
            "flow": self.flow_object(),
            **self.wall_parameters(),
            **self.cell_parameters(),
            **self.obstacle_solve_parameters(),
        }
        try:
            return Case(**params)
        except ConfigError as exc:
            raise ConfigError([_case_key(r) for r in exc.records]) from None

    def obstacle_list(self) -> list[Obstacle]:
        """The scene's obstacles, lattices expanded (``ConfigError`` keyed by entry)."""
        out: list[Obstacle] = []
        for i, spec in enumerate(self.obstacles or []):
            try:
                out += spec.build()
            except ConfigError as exc:
                raise exc.prefixed(f"obstacles[{i}]") from None
            except ValueError as exc:
                raise ConfigError(record(f"obstacles[{i}]", str(exc))) from None
        return out

    def to_scene(self, check_geometry: bool = True) -> Scene:
        """The :class:`~fiberrs.Scene` of a scene-mode file, geometry checked by default."""
        if not self.is_scene:
            raise ConfigError(record("fibers", "this file describes a Case, not a scene"))
        fibers = []
        for i, spec in enumerate(self.fibers or []):
            try:
                fibers.append(spec.build())
            except ConfigError as exc:
                raise ConfigError(
                    [r.prefixed(f"fibers[{i}]") for r in _unprefix(exc.records, "fiber")]
                ) from None
        obstacles = self.obstacle_list()
        fibers += self._suspension_fibers(fibers, obstacles)
        if check_geometry and obstacles:
            self._check_scene_geometry(fibers, obstacles)
        sc = self.scene or SceneTable()
        kwargs = {k: getattr(sc, k) for k in type(sc).model_fields}
        try:
            return Scene(
                fibers=fibers,
                obstacles=obstacles,
                check_geometry=False,
                flow=self.flow_object(),
                **self.wall_parameters(),
                **self.cell_parameters(),
                **self.obstacle_solve_parameters(),
                **kwargs,
            )
        except ConfigError as exc:
            raise ConfigError([_scene_key(r) for r in exc.records]) from None

    def _suspension_fibers(
        self, fibers: Sequence[Fiber], obstacles: Sequence[Obstacle]
    ) -> list[Fiber]:
        """The fibers of ``[suspension]`` (none without one), placed clear of the obstacles and
        of the explicit ``fibers`` (as bead obstacles); ``ConfigError`` keyed
        ``suspension.<key>``."""
        if self.suspension is None:
            return []
        avoid = list(obstacles)
        if fibers:
            beads = np.vstack([f.positions for f in fibers])
            radii = np.concatenate([np.full(f.n_beads, f.radius) for f in fibers])
            avoid.append(Obstacle.from_beads(beads, radii, name="[[fibers]]"))
        try:
            return self.suspension.build(avoid)
        except ConfigError as exc:
            raise exc.prefixed("suspension") from None

    def _check_scene_geometry(self, fibers: list[Fiber], obstacles: list[Obstacle]) -> None:
        a_min = min(f.radius for f in fibers)
        for i, obs in _obstacle_owners(self.obstacles or [], obstacles):
            try:
                check_gaps(obs, a_min)
            except ValueError as exc:
                raise ConfigError(record(f"obstacles[{i}]", str(exc))) from None
        try:
            check_obstacles_disjoint(obstacles)
        except ValueError as exc:
            raise ConfigError(record("obstacles", str(exc))) from None
        n_explicit = len(self.fibers or [])
        for i, (spec, f) in enumerate(zip(self.fibers or [], fibers, strict=False)):
            try:
                check_fiber_clear(f.positions, f.radius, obstacles)
            except ValueError as exc:
                key = "positions" if spec.positions is not None else "center"
                raise ConfigError(
                    record(f"fibers[{i}].{key}", f"the fiber overlaps an obstacle: {exc}")
                ) from None
        for f in fibers[n_explicit:]:  # placed clear of them: a safeguard
            try:
                check_fiber_clear(f.positions, f.radius, obstacles)
            except ValueError as exc:
                raise ConfigError(
                    record("suspension.region", f"a fiber overlaps an obstacle: {exc}")
                ) from None

    def build(self, check_geometry: bool = True) -> Case | Scene:
        """The Case or Scene, with the checks a run does before computing anything (for a Case
        the geometry is checked with a straight fiber at the release point:
        :func:`check_case_geometry`)."""
        built: Case | Scene = self.to_scene(check_geometry) if self.is_scene else self.to_case()
        if built.kT > 0 and self.solver.dt is None:
            raise ConfigError(
                record(
                    "solver.dt",
                    "required when kT > 0: the time step of the stochastic integrator",
                )
            )
        if check_geometry and isinstance(built, Case):
            check_case_geometry(built)
        return built

    def run_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :meth:`Simulation.run` for this file (``t_end``, ``n_frames``,
        ``max_step``)."""
        return {
            "t_end": self.run.t_end,
            "n_frames": self.run.frame_count,
            "max_step": self.solver.max_step,
        }

    def with_integrator(self, integrator: str) -> CaseFile:
        """This file with ``[solver] integrator`` set to ``integrator`` (``"scipy"`` or
        ``"rust"``; :class:`~fiberrs.errors.ConfigError` otherwise)."""
        P.INTEGRATOR_P.validate(integrator)
        solver = self.solver.model_copy(update={"integrator": integrator})
        return self.model_copy(update={"solver": solver})

    def solver_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`~fiberrs.Simulation` for this file (``rtol``, ``atol``,
        ``planar``, ``integrator``, ``jacobian``, and the stochastic integrator's ``dt``,
        ``noise``, ``lanczos_tolerance``)."""
        s = self.solver
        return {
            "rtol": s.rtol,
            "atol": s.atol,
            "planar": s.planar,
            "integrator": s.integrator,
            "jacobian": s.jacobian,
            **{p.name: getattr(s, p.name) for p in P.BROWNIAN_SOLVER_PARAMS},
        }

    # --- serialisation -------------------------------------------------------------------------
    def to_toml(self, comments: bool = True, header: str | None = None) -> str:
        """TOML text of this file (every key written, defaults included; ``comments`` adds the
        key descriptions). ``parse_case_toml(cf.to_toml())`` gives back an equal object."""
        return write_case_file(self, comments, header)

    def canonical(self) -> dict[str, Any]:
        """Plain dict of everything that affects the trajectory, used to check that a resumed
        file belongs to this case and to hash sweep runs. Left out: ``meta``, and
        ``[solver] integrator``, which picks how the same BDF method is executed (the two agree
        to the tolerances, docs/integrators.md), and ``[solver] jacobian``, which only steers
        Newton's iteration (SPEC §4.4, §11.4): a run may be resumed, and a sweep store
        completed, with the other integrator or Jacobian. A deterministic file (``kT = 0``)
        leaves out the thermal keys (``kT``, ``seed`` and the stochastic integrator's
        ``[solver]`` keys), which do not change its trajectory: its hash is the one it had
        before they existed."""
        normal = case_file_from_dict(parse_toml(self.to_toml(comments=False)))
        d = normal.model_dump(
            exclude_none=True, exclude={"meta": True, "solver": {"integrator", "jacobian"}}
        )
        thermal = d.get("scene" if self.is_scene else "fiber", {})
        if not thermal.get("kT"):
            for key in (P.KT.name, P.BROWNIAN_SEED.name):
                thermal.pop(key, None)
            for p in P.BROWNIAN_SOLVER_PARAMS:
                d.get("solver", {}).pop(p.name, None)
        return json.loads(json.dumps(d, default=str))


_CASE_TABLE_MODELS: dict[str, Any] = {
    "fiber": FiberTable,
    "obstacle": ObstacleTable,
    "interactions": InteractionsTable,
}


def _case_key(r: Any) -> Any:
    """A Case-keyword record as a case-file record (``Be`` -> ``fiber.Be``,
    ``solver_tolerance`` -> ``solver.solver_tolerance``)."""
    head, _, rest = r.key.partition(".")
    table, key = CASE_KEYS.get(head) or CASE_SHARED_KEYS.get(head) or ("", "")
    if key:
        return type(r)(
            f"{table}.{key}" + (f".{rest}" if rest else ""), r.rule, r.value, r.has_value
        )
    return r


def _scene_key(r: Any) -> Any:
    """A Scene-keyword record as a case-file record (``viscosity`` -> ``scene.viscosity``; the
    keys of ``[wall]``, ``[cell]``, ``[flow]`` and ``[solver]`` under their tables)."""
    head = r.key.partition(".")[0]
    if head.startswith("wall") or head in ("cell", "flow"):
        return r
    if head in CASE_SHARED_KEYS and CASE_SHARED_KEYS[head][1]:  # ewald_tolerance, solver keys
        table, key = CASE_SHARED_KEYS[head]
        rest = r.key[len(head) :]
        return type(r)(f"{table}.{key}{rest}", r.rule, r.value, r.has_value)
    return r.prefixed("scene")


def _unprefix(records: Sequence[Any], prefix: str) -> list[Any]:
    out = []
    for r in records:
        key = r.key.removeprefix(prefix + ".") if r.key.startswith(prefix + ".") else r.key
        out.append(type(r)(key, r.rule, r.value, r.has_value))
    return out


def check_case_geometry(case: Case) -> None:
    """The geometry checks of a Case, keyed to case-file keys (``ConfigError``): the obstacle's
    gaps, and the initial fiber clear of the obstacle. The fiber is the initial array when the
    case gives one, else a straight fiber at the release point (no equilibrium shape is
    computed here; the exact shape is checked again when the simulation is built)."""
    try:
        obstacles = case.obstacles()
    except ValueError as exc:
        raise ConfigError(record("obstacle", str(exc))) from None
    shape = case.initial_shape
    if isinstance(shape, str):
        shape = straight_fiber(case.n_beads, case.fiber_radius)
        what = "a straight fiber at the release point"
    else:
        what = "the initial fiber"
    pos = shape - midpoint(shape) + np.array([case.Dx_over_L, case.Dy_over_L, 0.0])
    if case.wall is not None:
        try:
            case.wall.check_fibers([pos])
        except ConfigError as exc:
            rule = f"{exc.records[0].rule} (checked with {what})"
            raise ConfigError(record("wall", rule)) from None
        if obstacles:
            beads = np.vstack([o.positions for o in obstacles])
            case.wall.obstacle_keep(beads, case.obstacle_below_wall)
    if not obstacles:
        return
    try:
        check_gaps(obstacles, case.fiber_radius)
    except ValueError as exc:
        key = "touching_beads" if case.touching_beads else "ds_over_C"
        raise ConfigError(record(f"obstacle.{key}", str(exc))) from None
    for shift in _image_shifts(case.cell, midpoint(pos)):
        try:
            check_fiber_clear(pos - shift, case.fiber_radius, obstacles)
        except ValueError as exc:
            image, frame = "", ""
            if np.any(shift):
                image = "'s periodic image at ({:.4g}, {:.4g}, {:.4g})".format(*shift)
                frame = " (bead positions relative to that image)"
            raise ConfigError(
                record(
                    "fiber.Dy_over_L",
                    f"the initial fiber overlaps the obstacle{image} (checked with {what}; "
                    f"Dx_over_L = {case.Dx_over_L:g}, Dy_over_L = {case.Dy_over_L:g}): "
                    f"{exc}{frame}",
                )
            ) from None


def _image_shifts(cell: Cell | None, point: np.ndarray) -> list[np.ndarray]:
    """The lattice translations ``t`` for which the obstacle's image at ``t`` may touch a fiber
    near ``point``: none but ``0`` without a cell; in a cell, the translation that brings
    ``point`` nearest the obstacle's cell (the origin) and its 26 neighbours, nearest first.
    (The fiber, shifted by ``-t``, is checked against the obstacle.)"""
    if cell is None:
        return [np.zeros(3)]
    vectors = cell.vectors
    home = np.round(np.linalg.solve(vectors.T, np.asarray(point, dtype=float)))
    shifts = [(home + np.array(d)) @ vectors for d in itertools.product((-1, 0, 1), repeat=3)]
    shifts.sort(key=lambda t: float(np.linalg.norm(t)))
    return shifts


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


def _drop_tags(loc: Sequence[Any]) -> list[Any]:
    parts: list[Any] = []
    for p in loc:
        if isinstance(p, str) and (p in OBSTACLE_KINDS or p in FLOW_TABLES) and parts:
            continue  # the discriminated-union tag pydantic inserts
        parts.append(p)
    return parts


def case_file_from_dict(data: dict[str, Any], source: str | None = None) -> CaseFile:
    """Validate a parsed TOML document (``ConfigError`` listing every schema problem)."""
    try:
        return CaseFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(records_from(exc, model=CaseFile, drop=_drop_tags), source) from None


#: The tables a Case shares with a Scene whose keys a sweep may set one at a time
#: (``cell.row_shift``, ``wall.point``, ``flow.velocity``): table -> its table model(s) (a flow's
#: one per kind).
SHARED_TABLES: dict[str, tuple[Any, ...]] = {
    "flow": tuple(FLOW_TABLES.values()),
    "wall": (WallTable,),
    "cell": (CellTable,),
}


def shared_table_keys(table: str) -> list[str]:
    """The keys of one of the :data:`SHARED_TABLES` (for a flow, those of every kind)."""
    return list(dict.fromkeys(k for m in SHARED_TABLES[table] for k in m.model_fields))


def shared_table_parameters(table: str, data: dict[str, Any]) -> dict[str, Any]:
    """The ``Case`` keywords of one of the :data:`SHARED_TABLES` given as a dict of its keys
    (``shared_table_parameters("cell", {"kind": "cubic", "side": 2.0})`` -> ``{"cell":
    Cell.cubic(2.0), "ewald_tolerance": 1e-10}``), validated as in a case file:
    :class:`~fiberrs.errors.ConfigError` naming ``table.key``."""
    if table not in SHARED_TABLES:
        raise ConfigError(record(table, f"not one of the tables {', '.join(SHARED_TABLES)}"))
    cf = case_file_from_dict({"run": {"t_end": 1.0}, table: dict(data)})
    return cf.shared_parameters(table)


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
    integrator: str | None = None,
    jacobian: str | None = None,
    name: str = "",
    description: str = "",
    **brownian_settings: Any,
) -> CaseFile:
    """A :class:`CaseFile` for a Case, a Scene or a Simulation (its tolerances and stochastic
    step unless given; ``brownian_settings`` are the ``[solver]`` keys of the stochastic
    integrator, :data:`fiberrs.params.BROWNIAN_SOLVER_PARAMS`: ``dt``, ``noise``,
    ``lanczos_tolerance``).

    A Scene's fibers are written with explicit positions, radius and moduli; its conformal and
    contour obstacles with their parameters and ``n_per_slice`` (lattices become five conformal
    obstacles), so the file rebuilds the same beads.
    """
    brownian: dict[str, Any] = {}
    if not isinstance(obj, (Case, Scene)) and hasattr(obj, "case") and hasattr(obj, "rtol"):
        # a Simulation (not imported here: the simulation layer sits above this one)
        rtol = obj.rtol if rtol is None else rtol
        atol = obj.atol if atol is None else atol
        integrator = getattr(obj, "integrator", None) if integrator is None else integrator
        jacobian = getattr(obj, "jacobian", None) if jacobian is None else jacobian
        brownian = {p.name: getattr(obj, p.name, p.default) for p in P.BROWNIAN_SOLVER_PARAMS}
        obj = obj.case
    data: dict[str, Any] = {
        "meta": {"name": name, "description": description},
        "solver": {
            "rtol": P.RTOL_P.default if rtol is None else rtol,
            "atol": P.ATOL_P.default if atol is None else atol,
            "max_step": max_step,
            "integrator": P.INTEGRATOR_P.default if integrator is None else integrator,
            "jacobian": P.JACOBIAN_P.default if jacobian is None else jacobian,
            **{p.name: getattr(obj, p.name, None) for p in SOLVER_SHARED_PARAMS},
        },
        "run": {"t_end": t_end},
    }
    names = {p.name for p in P.BROWNIAN_SOLVER_PARAMS}
    unknown = set(brownian_settings) - names
    if unknown:
        raise TypeError(f"config_from_objects: unknown keywords {sorted(unknown)}")
    brownian.update({k: v for k, v in brownian_settings.items() if v is not None})
    for key, value in brownian.items():
        if value is not None:
            data["solver"][key] = value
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
        data["scene"] = {k: getattr(obj, k) for k in SceneTable.model_fields}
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
    if obj.flow is not None:
        data["flow"] = obj.flow.table()
    if obj.wall is not None:
        data["wall"] = {**obj.wall.table(), "obstacle_below_wall": obj.obstacle_below_wall}
    cell = getattr(obj, "cell", None)
    if cell is not None:
        data["cell"] = {**cell.recipe, "ewald_tolerance": obj.ewald_tolerance}
    return case_file_from_dict(_plain(data))


def _obstacle_spec(o: Obstacle) -> dict[str, Any]:
    if o.kind == "beads":
        return {
            "type": "beads",
            "positions": np.asarray(o.positions).tolist(),
            "radii": np.asarray(o.radii).tolist(),
            "name": o.name,
        }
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


class ReferenceRow(NamedTuple):
    """One key of the case-file reference (``fiberrs schema``, the site's TOML reference)."""

    key: str
    #: The parameter kind (``float``, ``int``, ``str``, ``vec3``, ...; see :class:`params.Param`).
    type: str
    #: ``repr`` of the default, or ``"required"``.
    default: str
    #: The unit (``L``, ``T``, ``F^G``, ``GiB``, ...), ``-`` for a dimensionless or text value.
    unit: str
    #: ``doc [unit]; range``, as in the TOML comments and the JSON schema.
    description: str
    #: The allowed range in words (``> 0``, ``one of "a", "b"``), empty when any value is allowed.
    range: str = ""
    #: The one-line description alone.
    doc: str = ""


def reference_rows() -> dict[str, list[ReferenceRow]]:
    """The case-file reference, one :class:`ReferenceRow` per key, for each table (``fiberrs
    schema``; the documentation's TOML reference)."""
    tables: dict[str, Any] = {
        "meta": MetaTable,
        **_CASE_TABLE_MODELS,
        "scene": SceneTable,
        "fibers": SceneFiber,
        "suspension": SuspensionTable,
        **{f"obstacles (type = {k!r})": v for k, v in OBSTACLE_KINDS.items()},
        **{f"flow (kind = {k!r})": v for k, v in FLOW_TABLES.items()},
        "wall": WallTable,
        "cell": CellTable,
        "solver": SolverTable,
        "run": RunTable,
    }
    out: dict[str, list[ReferenceRow]] = {}
    for name, model in tables.items():
        ps = getattr(model, "__params__", {})
        rows = []
        for key, info in model.model_fields.items():
            p = ps.get(key)
            kind = p.kind if p is not None else "str" if key != "format" else "int"
            if key in ("type", "kind"):
                kind = "str"
            default = "required" if info.is_required() else repr(info.default)
            unit = p.unit if p is not None and p.unit not in ("", "1") else "-"
            description = info.description or ""
            rng = p.range_text() if p is not None else ""
            doc = p.doc if p is not None else description
            rows.append(ReferenceRow(key, kind, default, unit, description, rng, doc))
        out[name] = rows
    return out


def json_schema() -> dict[str, Any]:
    """The JSON schema of a case file (every table, key, type, range, default and unit)."""
    return CaseFile.model_json_schema()
