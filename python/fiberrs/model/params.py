"""The parameter model: every parameter of fiberrs defined once.

A :class:`Param` holds a parameter's type, allowed range (a :class:`Rule`), default, unit and
description. The Python objects (:class:`~fiberrs.Case`, :class:`~fiberrs.Scene`,
:class:`~fiberrs.Fiber`), the TOML case-file tables, their JSON schema, ``fiberrs validate`` and
every error message are built from these definitions: nothing else writes a range or a default.
The defaults of the Rust core (contact law, viscosity) are read from ``_core.defaults()``, the
one ``impl Default`` of each Rust struct.

Errors use one format, ``key: rule, got value``, as structured
:class:`~fiberrs.errors.ErrorRecord` s keyed by the field (never parsed back from text):
:func:`records_from` turns a pydantic ``ValidationError`` into records and :func:`key_error`
raises an error attributed to one key from inside a validator.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import math
import typing
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    AfterValidator,
    BeforeValidator,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationError,
)
from pydantic.dataclasses import dataclass as pydantic_dataclass
from pydantic_core import PydanticCustomError
from typing_extensions import dataclass_transform

from .. import _core
from .errors import ConfigError, ErrorRecord, record

__all__ = [
    "ALL_PARAMS",
    "Param",
    "Rule",
    "key_error",
    "model_params",
    "records_from",
]

#: Defaults of the Rust core, from its ``impl Default`` (SystemConfig, contact options).
RUST_DEFAULTS: dict[str, Any] = dict(_core.defaults())


# ----------------------------------------------------------------------------------------------
# Rules (allowed ranges)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rule:
    """An allowed range: ``check(value)`` is true inside it; ``text`` says it in words (``must be
    > 0``), used verbatim in error messages and in the schema."""

    check: Callable[[Any], bool]
    text: str

    def __call__(self, value: Any) -> Any:
        if not self.check(value):
            raise PydanticCustomError("rule", self.text)
        return value


def _odd(v: int) -> bool:
    return v >= 1 and v % 2 == 1


GT0 = Rule(lambda v: v > 0, "must be > 0")
GE0 = Rule(lambda v: v >= 0, "must be >= 0")
OPEN_UNIT = Rule(lambda v: -1 < v < 1, "must be in (-1, 1)")
CUTOFF = Rule(lambda v: 1 < v <= 3, "must be in (1, 3]")
DS_OVER_C = Rule(lambda v: 0 < v <= 1 / 3, "must be in (0, 1/3]")
RTOL = Rule(lambda v: 1e-13 <= v <= 0.1, "must be in [1e-13, 0.1]")
MAX_STEP = Rule(lambda v: v > 0 and not math.isnan(v), "must be > 0 (inf for no limit)")
INT_GE1 = Rule(lambda v: v >= 1, "must be an integer >= 1")
INT_GE2 = Rule(lambda v: v >= 2, "must be an integer >= 2")
INT_GE3 = Rule(lambda v: v >= 3, "must be an integer >= 3")
ODD = Rule(_odd, "must be an odd integer >= 1 (1, 3, 5, ...)")
OPEN_01 = Rule(lambda v: 0 < v < 1, "must be in (0, 1)")
INT_GE0 = Rule(lambda v: v >= 0, "must be an integer >= 0")
BOX = Rule(
    lambda v: v[0] < v[1] and v[2] < v[3],
    "must be [x_min, x_max, y_min, y_max] with x_min < x_max and y_min < y_max",
)


# ----------------------------------------------------------------------------------------------
# Coercion of Python inputs (numpy scalars accepted; strings and bools are not numbers)
# ----------------------------------------------------------------------------------------------


def _number(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, (bool, str)):
        raise PydanticCustomError("number", "must be a number")
    return v


def _integer(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, (bool, str)):
        raise PydanticCustomError("integer", "must be an integer")
    return v


def _boolean(v: Any) -> Any:
    if isinstance(v, np.bool_):
        return bool(v)
    if not isinstance(v, bool):
        raise PydanticCustomError("boolean", "must be true or false")
    return v


def _rows(width: int) -> Callable[[Any], Any]:
    """Coerce an ``(N, width)`` array-like of finite numbers to a float array."""

    def convert(v: Any) -> np.ndarray:
        try:
            arr = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise PydanticCustomError(
                "rows", f"must be a numeric (N, {width}) array of [x, y{', z' * (width == 3)}] rows"
            ) from None
        if arr.ndim != 2 or arr.shape[1] != width:
            raise PydanticCustomError(
                "rows",
                "expected shape (N, {width}), got {shape}",
                {"width": width, "shape": arr.shape},
            )
        if not np.all(np.isfinite(arr)):
            raise PydanticCustomError("rows", "all entries must be finite")
        return arr

    return convert


def _each(rule: Rule) -> Callable[[Any], Any]:
    def check(v: list[float]) -> list[float]:
        for i, x in enumerate(v):
            if not rule.check(x):
                raise PydanticCustomError(
                    "vector", "entry {i} " + rule.text + ", got {x}", {"i": i, "x": x}
                )
        return v

    return check


def _matrix3(v: Any) -> tuple[tuple[float, ...], ...]:
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise PydanticCustomError("vector", "must be a 3 x 3 array of numbers") from None
    if arr.shape != (3, 3):
        raise PydanticCustomError(
            "vector", "must be a 3 x 3 array, got shape {shape}", {"shape": arr.shape}
        )
    if not np.all(np.isfinite(arr)):
        raise PydanticCustomError("vector", "all entries must be finite")
    return tuple(tuple(float(x) for x in row) for row in arr)


def _matrix3_rows(v: list[list[float]]) -> list[list[float]]:
    if len(v) != 3 or any(len(row) != 3 for row in v):
        raise PydanticCustomError("vector", "must be 3 rows of 3 numbers")
    return v


def _vector(width: int) -> Callable[[Any], Any]:
    def convert(v: Any) -> tuple[float, ...]:
        try:
            arr = np.array(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise PydanticCustomError("vector", f"must be {width} numbers") from None
        if arr.size != width:
            raise PydanticCustomError(
                "vector",
                "must have exactly {width} entries, got {n}",
                {"width": width, "n": arr.size},
            )
        if not np.all(np.isfinite(arr)):
            raise PydanticCustomError("vector", "all entries must be finite")
        return tuple(float(x) for x in arr)

    return convert


# ----------------------------------------------------------------------------------------------
# Param
# ----------------------------------------------------------------------------------------------

_TYPES: dict[str, Any] = {"float": float, "int": int, "bool": bool, "str": str}


@dataclass(frozen=True)
class Param:
    """One parameter: ``name``, ``kind`` (``float``, ``int``, ``bool``, ``str``, ``rows2``,
    ``rows3``, ``vec2``, ``vec3``, ``vec4``, ``matrix3``, ``int_or_choice`` (one of
    ``choices`` or an integer inside ``rule``), ``any``), ``default`` (``...`` when required),
    ``unit`` (``1`` for dimensionless, ``L``, ``T``, ``F^G``, ...), ``doc`` (one line),
    ``rule`` (the allowed range), ``choices`` (allowed strings), ``optional`` (``None``
    allowed: "not given"), ``allow_inf`` (``inf`` is a value, e.g. ``max_step``)."""

    name: str
    kind: str
    default: Any
    unit: str
    doc: str
    rule: Rule | None = None
    choices: tuple[str, ...] | None = None
    optional: bool = False
    allow_inf: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def required(self) -> bool:
        """``True`` when the parameter has no default (it must be given)."""
        return self.default is ...

    def range_text(self) -> str:
        """The allowed range in words (empty when any value of the type is allowed)."""
        if self.choices:
            names = ", ".join(f'"{c}"' for c in self.choices)
            if self.kind == "int_or_choice" and self.rule is not None:
                return f"{names} or {self.rule.text.removeprefix('must be ')}"
            return "one of " + names
        return self.rule.text.removeprefix("must be ") if self.rule else ""

    def description(self) -> str:
        """``doc [unit]; range`` as shown in the TOML comments and the schema."""
        unit = "" if self.unit in ("", "1") else f" [{self.unit}]"
        rng = self.range_text()
        return f"{self.doc}{unit}" + (f"; {rng}" if rng else "")

    def annotation(self, strict: bool = False) -> Any:
        """The pydantic type of the parameter (coercion, then the rule). ``strict`` is for the
        TOML tables: no numpy inputs there, and arrays stay nested lists."""
        meta: list[Any] = []
        if self.kind in ("float", "int", "bool", "str"):
            base: Any = _TYPES[self.kind]
            if self.kind == "float" and self.allow_inf:
                meta.append(Field(allow_inf_nan=True))
            if not strict:
                coerce = {"float": _number, "int": _integer, "bool": _boolean}.get(self.kind)
                if coerce is not None:
                    meta.append(BeforeValidator(coerce))
            if self.choices:
                meta.append(AfterValidator(_choice(self.choices)))
            if self.rule is not None:
                meta.append(AfterValidator(self.rule))
        elif self.kind in ("rows2", "rows3"):
            width = int(self.kind[-1])
            if strict:
                base = list[list[float]]
                meta.append(AfterValidator(_row_lengths(width)))
            else:
                base = Any
                meta.append(BeforeValidator(_rows(width)))
        elif self.kind == "floats":
            base = list[float]
            if self.rule is not None:
                meta.append(AfterValidator(_each(self.rule)))
        elif self.kind == "matrix3":
            if strict:
                base = list[list[float]]
                meta.append(AfterValidator(_matrix3_rows))
            else:
                base = Any
                meta.append(BeforeValidator(_matrix3))
        elif self.kind in ("vec2", "vec3", "vec4"):
            width = int(self.kind[-1])
            if strict:
                base = list[float]
                meta.append(AfterValidator(_length(width)))
            else:
                base = Any
                meta.append(BeforeValidator(_vector(width)))
            if self.rule is not None:
                meta.append(AfterValidator(self.rule))
        elif self.kind == "int_or_choice":
            base = Any
            meta.append(BeforeValidator(_int_or_choice(self.choices or (), self.rule)))
        else:
            base = Any
        tp: Any = Annotated[tuple([base, *meta])] if meta else base  # noqa: C409
        if self.optional:
            tp = typing.Optional[tp]  # noqa: UP045 - runtime-built annotation
        return tp

    def field(self, **overrides: Any) -> Any:
        """The pydantic ``Field`` (default, description, schema extras: unit and range)."""
        default = overrides.pop("default", self.default)
        extra: dict[str, Any] = {
            "unit": self.unit,
            **({"range": self.range_text()} if self.range_text() else {}),
        }
        extra.update(self.extra)
        return Field(default, description=self.description(), json_schema_extra=extra, **overrides)

    def validate(self, value: Any) -> Any:
        """``value`` checked and coerced as this parameter (``ConfigError`` naming it)."""
        adapter = _ADAPTERS.get(self)
        if adapter is None:
            adapter = _ADAPTERS[self] = TypeAdapter(self.annotation(), config=_ADAPTER_CONFIG)
        try:
            return adapter.validate_python(value)
        except ValidationError as exc:
            raise ConfigError(records_from(exc, self.name)) from None

    def __hash__(self) -> int:
        return id(self)

    def with_(self, **changes: Any) -> Param:
        """A copy with some attributes changed (e.g. another default or doc in one table)."""
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        kw.update(changes)
        return Param(**kw)


def _length(width: int) -> Callable[[Any], Any]:
    def check(v: list[float]) -> list[float]:
        if len(v) != width:
            raise PydanticCustomError(
                "vector",
                "must have exactly {width} entries, got {n}",
                {"width": width, "n": len(v)},
            )
        return v

    return check


def _row_lengths(width: int) -> Callable[[Any], Any]:
    def check(v: list[list[float]]) -> list[list[float]]:
        for i, row in enumerate(v):
            if len(row) != width:
                raise PydanticCustomError(
                    "vector",
                    "row {i} must have exactly {width} entries, got {n}",
                    {"i": i, "width": width, "n": len(row)},
                )
        return v

    return check


_ADAPTERS: dict[Param, TypeAdapter[Any]] = {}
_ADAPTER_CONFIG = ConfigDict(allow_inf_nan=False, arbitrary_types_allowed=True)


def _choice(choices: tuple[str, ...]) -> Callable[[Any], Any]:
    def check(v: Any) -> Any:
        if v not in choices:
            raise PydanticCustomError(
                "choice", "must be one of {allowed}", {"allowed": ", ".join(map(repr, choices))}
            )
        return v

    return check


def _int_or_choice(choices: tuple[str, ...], rule: Rule | None) -> Callable[[Any], Any]:
    """One of the strings ``choices`` or an integer inside ``rule`` (numpy integers become
    ``int``; bools, floats and other strings are refused with both alternatives named)."""
    names = ", ".join(f'"{c}"' for c in choices)
    text = f"must be {names} or {rule.text.removeprefix('must be ') if rule else 'an integer'}"

    def check(v: Any) -> Any:
        if isinstance(v, np.integer):
            v = int(v)
        if isinstance(v, str) and v in choices:
            return v
        if isinstance(v, int) and not isinstance(v, bool) and (rule is None or rule.check(v)):
            return v
        raise PydanticCustomError("rule", text)

    return check


def model_params(cls: type) -> dict[str, Param]:
    """The :class:`Param` of each field of a class built on this model (``__params__``)."""
    return dict(getattr(cls, "__params__", {}))


# ----------------------------------------------------------------------------------------------
# The parameters
# ----------------------------------------------------------------------------------------------

# Fiber (Case units: L, T, F^G = W L; Scene: the scene's own consistent units)
N_BEADS = Param(
    "n_beads", "int", 64, "1", "N_F = 1/epsilon, number of fiber beads (= L / 2a)", INT_GE3
)
BE = Param("Be", "float", 100.0, "1", "elasto-gravitational number W L^3 / EI", GT0)
DX = Param("Dx_over_L", "float", 0.05, "L", "initial midpoint x relative to the obstacle centre")
DY = Param("Dy_over_L", "float", 5.0, "L", "initial midpoint y relative to the obstacle centre")
INITIAL_SHAPE = Param(
    "initial_shape",
    "any",
    "equilibrium",
    "L",
    '"equilibrium" (free-settling shape at Be), "straight" (horizontal), or N_F rows [x, y, z]',
)
INITIAL_SHAPES = ("equilibrium", "straight")
POSITIONS = Param("positions", "rows3", ..., "length", "bead centres [[x, y, z], ...]")
RADIUS = Param("radius", "float", ..., "length", "bead radius a (rest bond length 2a)", GT0)
BENDING = Param("bending_modulus", "float", ..., "force length^2", "bending modulus B = EI", GT0)
WEIGHT = Param(
    "weight",
    "float",
    1.0,
    "force",
    "total buoyant weight F^G, applied as F^G / N_F per bead along -y",
    GE0,
)
STRETCHING = Param(
    "stretching_modulus",
    "float",
    None,
    "force",
    "stretching modulus S (not given: 4 B / a^2, i.e. S = pi E a^2)",
    GT0,
    optional=True,
)

WEIGHT_RATIO = Param(
    "weight",
    "float",
    1.0,
    "W L",
    "fiber weight F^G in units of W L (0: neutrally buoyant, carried by a flow)",
    GE0,
)

# Obstacle of a Case (SPEC §5)
WITH_OBSTACLE = Param(
    "with_obstacle",
    "bool",
    True,
    "",
    "false for a free fiber (no obstacle)",
    extra={"toml_key": "enabled"},
)
XI = Param("xi", "float", 1.0, "1", "relative length L / omega (omega = obstacle width)", GT0)
K = Param("K", "float", 0.0, "1", "conformal-map shape parameter; K > 0 points up", OPEN_UNIT)
Y = Param("Y", "float", 0.0, "1", "second conformal-map parameter", OPEN_UNIT)
ALPHA = Param("alpha", "float", 2.0, "1", "obstacle-to-fiber bead radius ratio a_O / a", GT0)
DS_OVER_C_P = Param(
    "ds_over_C",
    "float",
    0.01,
    "1",
    "obstacle bead spacing over perimeter, N_s = round(1 / ds_over_C)",
    DS_OVER_C,
)
TOUCHING = Param(
    "touching_beads",
    "bool",
    False,
    "",
    "touching obstacle beads, N_s = round(C / 2 a_O), instead of ds_over_C",
)
N_RINGS = Param("n_rings", "int", 1, "1", "odd number of HCP-stacked obstacle slices in depth", ODD)

# Scene fibers given by a recipe ([[fibers]] of a case file)
FIBER_N_BEADS = N_BEADS.with_(
    default=None, optional=True, doc="number of beads of a straight fiber"
)
CENTER = Param("center", "vec2", (0.0, 0.0), "length", "midpoint [x, y] of a straight fiber")
THETA = Param(
    "theta",
    "float",
    None,
    "rad",
    "direction of a straight fiber from -y (pi/2: horizontal, the default)",
    optional=True,
)
ANGLE_DEG = Param(
    "angle",
    "float",
    None,
    "deg",
    "deprecated: direction from +x in degrees (use theta)",
    optional=True,
)
FIBER_POSITIONS = POSITIONS.with_(default=None, optional=True)
FIBER_RADIUS = RADIUS.with_(default=None, optional=True)
FIBER_LENGTH = Param(
    "length",
    "float",
    None,
    "length",
    "fiber length 2 a N_F (instead of radius)",
    GT0,
    optional=True,
)
FIBER_BENDING = BENDING.with_(default=None, optional=True)
FIBER_BE = BE.with_(
    default=None,
    optional=True,
    doc="W L^3 / B with W = weight / length (instead of bending_modulus)",
)

# A suspension of fibers (SPEC §11.4; fiberrs.suspension, the [suspension] table of a scene).
# Units of L, as a Case: length 1, a = 1 / (2 N_F), B = 1 / Be, weight in W L. The other keys
# of the table are N_BEADS, BE and WEIGHT_RATIO (SUSPENSION_PARAMS below).
N_FIBERS = Param("n_fibers", "int", ..., "1", "number of fibers placed", INT_GE1)
REGION = Param(
    "region",
    "vec4",
    ...,
    "L",
    "box of the plane z = 0 holding every bead centre",
    BOX,
)
SEED = Param(
    "seed",
    "int",
    ...,
    "1",
    "seed of numpy.random.default_rng for the placement (same seed: the same fibers, bit for bit)",
    INT_GE0,
)
SUSPENSION_SHAPE = Param(
    "shape",
    "str",
    INITIAL_SHAPE.default,
    "",
    "shape of every fiber: equilibrium (the free-settling shape at Be, a horizontal U) or straight",
    choices=INITIAL_SHAPES,
)
ORIENTATIONS = ("random", "horizontal")
ORIENTATION = Param(
    "orientation",
    "str",
    "random",
    "",
    "random (each fiber turned about z through its midpoint by an angle uniform in [0, pi)) or "
    "horizontal (the shape as is)",
    choices=ORIENTATIONS,
)
MIN_GAP = Param(
    "min_gap",
    "float",
    0.05,
    "L",
    "smallest surface gap at placement between beads of different fibers, and to obstacle "
    "beads (0.05 L: beyond the default repulsion range (cutoff_factor - 1)(a_i + a_j) <= "
    f"{(RUST_DEFAULTS['cutoff_factor'] - 1.0) / 3.0:.2g} L of fibers with n_beads >= 3, so "
    "no fiber starts in contact)",
    GE0,
)
SUSPENSION_LENGTH = Param(
    "length",
    "float",
    1.0,
    "L",
    "length of every fiber (1: the length unit; another value for the second species of a "
    "mixture): a = length / (2 n_beads), B = length^3 / Be (Be = W length^3 / B for the "
    "reference line weight W = 1; pass weight = length for fibers of the same material)",
    GT0,
)
#: The keys of ``[suspension]``, in order (also the arguments of ``fiberrs.suspension``).
SUSPENSION_PARAMS = (
    N_FIBERS,
    N_BEADS,
    BE,
    REGION,
    SEED,
    SUSPENSION_SHAPE,
    ORIENTATION,
    MIN_GAP,
    WEIGHT_RATIO,
    SUSPENSION_LENGTH,
)

# Obstacles of a scene ([[obstacles]]; geometry.conformal_obstacle, contour_obstacle,
# sorting_lattice)
OBS_WIDTH = Param(
    "width", "float", ..., "length", "horizontal extent of the bead-centre contour", GT0
)
OBS_BEAD_RADIUS = Param("bead_radius", "float", ..., "length", "obstacle bead radius a_O", GT0)
OBS_DS = DS_OVER_C_P.with_(default=None, optional=True)
N_PER_SLICE = Param(
    "n_per_slice", "int", None, "1", "explicit beads per slice N_s", INT_GE3, optional=True
)
OBS_TOUCHING = TOUCHING.with_(doc="touching beads, N_s = round(C / 2 a_O)")
OBS_CENTER = Param("center", "vec2", (0.0, 0.0), "length", "centre [x, y] of the obstacle")
OBS_NAME = Param("name", "str", None, "", "label used in messages", optional=True)
CONTOUR_POINTS = Param(
    "points", "rows2", ..., "length", "closed contour [[x, y], ...] (bead centres)"
)
ARC_SPACING = Param(
    "spacing",
    "float",
    None,
    "length",
    "arc spacing of the beads along the contour (instead of n_per_slice)",
    GT0,
    optional=True,
)
CONTOUR_CENTER = OBS_CENTER.with_(
    default=None, optional=True, doc="move the contour's area centroid here"
)
LATTICE_WIDTH = OBS_WIDTH.with_(doc="circle diameter (bead centres)")
CENTER_DISTANCE = Param(
    "center_distance",
    "float",
    None,
    "length",
    "centre-to-corner distance of the five-circle cell (not given: 1.5 width)",
    GT0,
    optional=True,
)
LATTICE_DS = DS_OVER_C_P.with_(default=0.02)
LATTICE_CELLS = Param(
    "cells",
    "vec2",
    (1, 1),
    "1",
    "[n_x, n_y] cells of the centred square lattice, corners shared ([1, 1]: the five-circle "
    "cell; [3, 3]: 25 circles)",
    Rule(
        lambda v: all(x >= 1 and float(x).is_integer() for x in np.ravel(v)),
        "entries must be whole numbers >= 1",
    ),
)
BEAD_POSITIONS = POSITIONS.with_(doc="obstacle bead centres [[x, y, z], ...]")
BEAD_RADII = Param("radii", "floats", ..., "length", "obstacle bead radii, one per bead", GT0)

# Ambient flows (SPEC §11.1); velocities in length / time (L / T for a Case)
AXES = ("x", "y", "z")
FLOW_VELOCITY = Param("velocity", "vec3", ..., "length/time", "uniform velocity U")
FLOW_OFFSET_VELOCITY = Param(
    "velocity", "vec3", (0.0, 0.0, 0.0), "length/time", "velocity at the origin U_0"
)
FLOW_GRADIENT = Param(
    "gradient", "matrix3", ..., "1/time", "velocity gradient G[a][b] = du_a/dr_b (traceless)"
)
FLOW_ORIGIN = Param("origin", "vec3", (0.0, 0.0, 0.0), "length", "point r_0 where u = U_0")
SHEAR_RATE = Param("rate", "float", ..., "1/time", "shear rate gamma-dot")
SHEAR_DIRECTION = Param("direction", "str", "x", "", "axis of the flow velocity", choices=AXES)
SHEAR_GRADIENT = Param(
    "gradient", "str", "y", "", "axis along which the velocity varies", choices=AXES
)
SHEAR_ORIGIN = Param(
    "origin", "float", 0.0, "length", "coordinate along the gradient axis where u = 0"
)
POISEUILLE_MAX = Param("max_velocity", "float", ..., "length/time", "centreline velocity U_max")
POISEUILLE_DIRECTION = SHEAR_DIRECTION.with_(doc="axis of the flow velocity")
POISEUILLE_ACROSS = Param(
    "across", "str", "y", "", "axis across the parabolic profile", choices=AXES
)
POISEUILLE_CENTER = Param(
    "center", "float", 0.0, "length", "coordinate of the centreline along the across axis"
)
POISEUILLE_HALF_WIDTH = Param(
    "half_width", "float", ..., "length", "half width h: u = U_max (1 - s^2 / h^2)", GT0
)

FLOW = Param(
    "flow",
    "any",
    None,
    "",
    "ambient flow (fiberrs.UniformFlow, LinearFlow, ShearFlow, PoiseuilleFlow, "
    "CallableFlow); None for a quiescent fluid",
    optional=True,
)

# A plane no-slip wall (SPEC §11.2; fiberrs.Wall, the [wall] table)
WALL_POINT = Param("point", "vec3", (0.0, 0.0, 0.0), "length", "a point p of the wall plane")
WALL_NORMAL = Param(
    "normal",
    "vec3",
    (0.0, 0.0, 1.0),
    "1",
    "wall normal n, pointing into the fluid (nonzero; normalised)",
)
WALL = Param(
    "wall",
    "any",
    None,
    "",
    "a plane no-slip wall (fiberrs.Wall; one at most); None for unbounded fluid",
    optional=True,
)
#: The ways a cell is made (``Cell.recipe["kind"]``; the ``[cell]`` table of a case file).
CELL_KINDS = ("vectors", "cubic", "box", "dld", "sorting")
#: Cell kind -> its own keys (the arguments of ``Cell.from_recipe`` and of ``[cell]``).
CELL_KEYS: dict[str, tuple[str, ...]] = {
    "vectors": ("vectors",),
    "cubic": ("side",),
    "box": ("lengths",),
    "dld": ("spacing", "row_shift", "depth"),
    "sorting": ("center_distance", "depth"),
}
CELL_KIND = Param(
    "kind",
    "str",
    None,
    "",
    'how the cell is made (default "vectors" when vectors is given)',
    choices=CELL_KINDS,
    optional=True,
)
CELL_VECTORS = Param(
    "vectors",
    "matrix3",
    None,
    "length",
    'lattice vectors L1, L2, L3, one per row, linearly independent (kind = "vectors")',
    optional=True,
)
CELL_SIDE = Param(
    "side", "float", None, "length", 'edge of a cubic cell (kind = "cubic")', GT0, optional=True
)
CELL_LENGTHS = Param(
    "lengths",
    "vec3",
    None,
    "length",
    'edges [lx, ly, lz] of a box cell along x, y, z (kind = "box")',
    Rule(lambda v: all(x > 0 for x in v), "must be three edges, each > 0"),
    optional=True,
)
CELL_SPACING = Param(
    "spacing",
    "float",
    None,
    "length",
    'post spacing lambda of a DLD array, L1 = (lambda, 0, 0) (kind = "dld")',
    GT0,
    optional=True,
)
CELL_ROW_SHIFT = Param(
    "row_shift",
    "float",
    None,
    "1",
    "row shift epsilon of a DLD array, a fraction of the spacing, "
    'L2 = (epsilon lambda, lambda, 0) (kind = "dld")',
    Rule(lambda v: 0 <= v < 1, "must be in [0, 1)"),
    optional=True,
)
CELL_CENTER_DISTANCE = Param(
    "center_distance",
    "float",
    None,
    "length",
    "centre-to-corner distance d of the Fig. 8 sorting lattice, L1 = (h, h, 0), "
    'L2 = (-h, h, 0), h = d / sqrt 2 (kind = "sorting")',
    GT0,
    optional=True,
)
CELL_DEPTH = Param(
    "depth",
    "float",
    None,
    "length",
    'period L_z along the posts, L3 = (0, 0, L_z) (kind = "dld", "sorting")',
    GT0,
    optional=True,
)
#: The keys of a cell's recipe, in the order of the ``[cell]`` table.
CELL_KEY_PARAMS = (
    CELL_KIND,
    CELL_VECTORS,
    CELL_SIDE,
    CELL_LENGTHS,
    CELL_SPACING,
    CELL_ROW_SHIFT,
    CELL_CENTER_DISTANCE,
    CELL_DEPTH,
)
CELL = Param(
    "cell",
    "any",
    None,
    "",
    "a periodic cell (fiberrs.Cell; SPEC §12): the scene is one unit of an infinite lattice; "
    "None for unbounded fluid",
    optional=True,
)
EWALD_TOLERANCE = Param(
    "ewald_tolerance",
    "float",
    RUST_DEFAULTS["ewald_tolerance"],
    "1",
    "accuracy of the periodic Ewald sums per mobility entry, relative to the largest bead's "
    "self mobility (in a cell only)",
    Rule(
        lambda v: RUST_DEFAULTS["ewald_tolerance_min"] <= v <= 0.1,
        f"must be in [{RUST_DEFAULTS['ewald_tolerance_min']:g}, 0.1]",
    ),
)
OBSTACLE_BELOW_WALL_CHOICES = ("refuse", "drop")
OBSTACLE_BELOW_WALL = Param(
    "obstacle_below_wall",
    "str",
    "refuse",
    "",
    "obstacle beads with centres on or below the wall: refuse, or drop them (the wall replaces "
    "them)",
    choices=OBSTACLE_BELOW_WALL_CHOICES,
)

# Obstacles past dense memory (SPEC §11.3); the defaults are the Rust core's ObstacleOptions
OBSTACLE_SOLVERS = ("auto", "dense", "iterative")
OBSTACLE_SOLVER = Param(
    "obstacle_solver",
    "str",
    RUST_DEFAULTS["obstacle_solver"],
    "",
    "obstacle constraint solver: auto (dense if it fits in dense_memory_limit), dense "
    "(Cholesky of M_OO) or iterative (conjugate gradients)",
    choices=OBSTACLE_SOLVERS,
)
CONSTRAINT_RING_NAMES = ("auto", "all")
CONSTRAINT_RINGS = Param(
    "constraint_rings",
    "int_or_choice",
    RUST_DEFAULTS["constraint_rings"],
    "1",
    "obstacle rings of the fiber-induced response: all (exact), auto (= all) or the K central "
    "rings of each obstacle (approximate; a flow's response uses every ring)",
    INT_GE1,
    choices=CONSTRAINT_RING_NAMES,
)
DENSE_MEMORY_LIMIT = Param(
    "dense_memory_limit",
    "float",
    RUST_DEFAULTS["dense_memory_limit"],
    "GiB",
    "memory budget of the obstacle solver's dense parts (more is refused before allocating)",
    GT0,
)
SOLVER_TOLERANCE = Param(
    "solver_tolerance",
    "float",
    RUST_DEFAULTS["solver_tolerance"],
    "1",
    "relative residual of the iterative obstacle solves",
    OPEN_01,
)
SOLVER_MAX_ITERATIONS = Param(
    "solver_max_iterations",
    "int",
    RUST_DEFAULTS["solver_max_iterations"],
    "1",
    "iterations per iterative obstacle solve before the run fails",
    INT_GE1,
)
#: The obstacle-solver parameters, in the order of the ``System`` keywords.
OBSTACLE_SOLVER_PARAMS = (
    OBSTACLE_SOLVER,
    CONSTRAINT_RINGS,
    DENSE_MEMORY_LIMIT,
    SOLVER_TOLERANCE,
    SOLVER_MAX_ITERATIONS,
)

# Interactions (SPEC §3); the contact-law defaults are the Rust core's
VISCOSITY = Param(
    "viscosity",
    "float",
    RUST_DEFAULTS["viscosity"],
    "force time / length^2",
    "fluid viscosity eta",
    GT0,
)
REPULSION_RATIO = Param(
    "repulsion_ratio",
    "float",
    RUST_DEFAULTS["repulsion_strength"],
    "F^G",
    "F_R / F^G, repulsion force at contact over the fiber weight",
    GE0,
)
REPULSION = Param(
    "repulsion_strength",
    "float",
    RUST_DEFAULTS["repulsion_strength"],
    "force",
    "repulsion force at contact F_R",
    GE0,
)
CUTOFF_FACTOR = Param(
    "cutoff_factor",
    "float",
    RUST_DEFAULTS["cutoff_factor"],
    "1",
    "repulsion cutoff R_c / (a_i + a_j)",
    CUTOFF,
)
FIBER_FIBER = Param(
    "fiber_fiber_repulsion",
    "bool",
    RUST_DEFAULTS["fiber_fiber_repulsion"],
    "",
    "fiber-fiber and self-contact repulsion (SPEC §3.2)",
)
MIN_INDEX_GAP = Param(
    "min_index_gap",
    "int",
    RUST_DEFAULTS["min_index_gap"],
    "1",
    "beads closer than this along a fiber do not repel",
    INT_GE1,
)
CHECK_GEOMETRY = Param(
    "check_geometry",
    "bool",
    True,
    "",
    "refuse gaps a bead slips through and fibers overlapping obstacles",
)

# Solver and run (SPEC §4.4, A27)
RTOL_P = Param("rtol", "float", 1e-6, "1", "relative tolerance of the BDF solver", RTOL)
ATOL_P = Param("atol", "float", 1e-8, "length", "absolute tolerance of the BDF solver", GT0)
MAX_STEP_P = Param(
    "max_step",
    "float",
    math.inf,
    "time",
    "largest time step, inf for no limit",
    MAX_STEP,
    allow_inf=True,
)
INTEGRATORS = ("scipy", "rust")
INTEGRATOR_P = Param(
    "integrator",
    "str",
    "scipy",
    "",
    "time integrator: scipy (scipy's BDF driven from Python, the reference) or rust "
    "(diffsol's BDF inside the core, the GIL released; same method, faster)",
    choices=INTEGRATORS,
)
JACOBIANS = ("auto", "dense", "blocks")
JACOBIAN_P = Param(
    "jacobian",
    "str",
    RUST_DEFAULTS["jacobian"],
    "",
    "Newton Jacobian of the BDF step (SPEC §11.4): dense (the full M_eff K), blocks (one block "
    "per cluster of touching fibers, the hydrodynamic coupling between clusters left out: "
    "cheaper for many fibers, same accuracy) or auto (blocks for >= 4 fibers and >= 512 "
    "state entries, dense otherwise)",
    choices=JACOBIANS,
)
PLANAR = Param(
    "planar",
    "bool",
    None,
    "",
    "force (true) or forbid (false) the exact 2D reduction (not given: automatic)",
    optional=True,
)
T_END = Param("t_end", "float", ..., "time", "final time (T for a Case)", GT0)
N_FRAMES = Param(
    "n_frames",
    "int",
    None,
    "1",
    "frames stored, equally spaced in [0, t_end] (not given: 201)",
    INT_GE2,
    optional=True,
)
FRAME_INTERVAL = Param(
    "frame_interval",
    "float",
    None,
    "time",
    "time between frames (instead of n_frames)",
    GT0,
    optional=True,
)
DEFAULT_N_FRAMES = 201

# Brownian motion (SPEC §13)
KT = Param(
    "kT",
    "float",
    0.0,
    "W L^2",
    "thermal energy k_B T (0: the deterministic model; > 0: Brownian motion, SPEC §13); "
    "Pe = W L^2 / kT, l_p / L = Pe / Be",
    GE0,
)
SCENE_KT = KT.with_(
    unit="force length",
    doc="thermal energy k_B T (0: the deterministic model; > 0: Brownian motion, SPEC §13)",
)
SEED_MAX = 2**64 - 1
BROWNIAN_SEED = Param(
    "seed",
    "int",
    None,
    "1",
    "seed of the thermal noise (one ChaCha12 stream: the same seed gives the same trajectory, "
    "bit for bit); required when kT > 0",
    Rule(lambda v: 0 <= v <= SEED_MAX, "must be an integer in [0, 2^64 - 1]"),
    optional=True,
)
BROWNIAN_DT = Param(
    "dt",
    "float",
    None,
    "time",
    "time step of the stochastic integrator (kT > 0; frames are reached in equal steps of at "
    "most dt); required when kT > 0",
    GT0,
    optional=True,
)
NOISE_METHODS = ("auto", "cholesky", "lanczos")
NOISE_METHOD = Param(
    "noise",
    "str",
    "auto",
    "",
    "square root of the mobility for the thermal noise: cholesky (dense M_eff), lanczos "
    "(Krylov on the matrix-free product, for large systems) or auto (cholesky while the "
    "obstacle solve is dense and the state has <= 3000 entries)",
    choices=NOISE_METHODS,
)
LANCZOS_TOLERANCE = Param(
    "lanczos_tolerance",
    "float",
    RUST_DEFAULTS["lanczos_tolerance"],
    "1",
    "Lanczos noise: stop when the relative change of the iterate is below this (the "
    "estimate of its error, reported)",
    Rule(lambda v: 1e-14 <= v <= 0.1, "must be in [1e-14, 0.1]"),
)
#: The stochastic integrator's settings (``Simulation`` keywords, ``[solver]`` keys).
BROWNIAN_SOLVER_PARAMS = (BROWNIAN_DT, NOISE_METHOD, LANCZOS_TOLERANCE)

#: Every parameter defined here, by name (the TOML reference is generated from this).
ALL_PARAMS: dict[str, Param] = {p.name: p for p in list(globals().values()) if isinstance(p, Param)}


# ----------------------------------------------------------------------------------------------
# Building classes on the parameters
# ----------------------------------------------------------------------------------------------


def declare(*params: Param, strict: bool = False) -> Callable[[type], type]:
    """Class decorator: add the annotation and field of each ``Param`` (in order, after the
    class's own annotated fields) to a class body before pydantic builds it, and record them
    in ``__params__``."""

    def wrap(cls: type) -> type:
        ann = dict(cls.__dict__.get("__annotations__", {}))
        for p in params:
            ann[p.name] = p.annotation(strict)
            setattr(cls, p.name, p.field())
        cls.__annotations__ = ann
        merged = dict(getattr(cls, "__params__", {}))
        merged.update({p.name: p for p in params})
        cls.__params__ = merged  # type: ignore[attr-defined]
        return cls

    return wrap


#: A 3-vector field of a parameter class: a tuple of 3 floats once validated; the constructor
#: takes any sequence or array of 3 numbers (length or velocity units).
Vec3 = tuple[float, float, float] | Sequence[float] | NDArray[np.float64]
#: A 3 x 3 matrix field (rows; a velocity gradient in 1 / time): a tuple of 3 row tuples once
#: validated; the constructor takes nested sequences or a (3, 3) array.
Matrix3 = (
    tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    | Sequence[Sequence[float]]
    | NDArray[np.float64]
)

#: pydantic settings of the parameter classes (:func:`parameter_class`): arrays allowed, no NaN
#: or inf, no unknown keyword.
PARAMETER_CONFIG = ConfigDict(arbitrary_types_allowed=True, allow_inf_nan=False, extra="forbid")

_Class = TypeVar("_Class", bound=type)


@dataclass_transform(frozen_default=True, eq_default=False)
def parameter_class(
    *params: Param, eq: bool = False, prefix: str = "", strict: bool = False
) -> Callable[[_Class], _Class]:
    """Class decorator of the public parameter classes (:class:`~fiberrs.Case`,
    :class:`~fiberrs.Scene`, :class:`~fiberrs.Fiber`, the flows, :class:`~fiberrs.Wall`): a
    frozen pydantic dataclass whose fields are the class's annotated fields, each ``Param`` of
    ``params`` giving the field of the same name its validation, default and documentation
    (:func:`declare`), and whose constructor raises :class:`ConfigError` keyed by field (with
    ``prefix``; :func:`raising_config_errors`, the class's ``__aliases__`` as deprecated
    keyword names).

    The class body annotates every field, in order, with the type its value has after
    validation (``Be: float = BE.default``), so that type checkers and IDEs see the fields and
    the constructor (PEP 681 ``dataclass_transform``); each ``Param`` must name one of them.
    """

    def wrap(cls: _Class) -> _Class:
        own = cls.__dict__.get("__annotations__", {})
        missing = [p.name for p in params if p.name not in own]
        if missing:
            raise TypeError(f"{cls.__name__}: annotate the fields {missing} in the class body")
        declared = declare(*params, strict=strict)(cls)
        dc = pydantic_dataclass(frozen=True, eq=eq, config=PARAMETER_CONFIG)(declared)
        return raising_config_errors(dc, getattr(cls, "__aliases__", None), prefix)  # type: ignore[return-value]

    return wrap


def raising_config_errors(
    cls: type, aliases: dict[str, str] | None = None, prefix: str = ""
) -> type:
    """Make ``cls(...)`` raise :class:`ConfigError` (records keyed by field) instead of
    pydantic's ``ValidationError``; ``aliases`` maps deprecated keyword names to their
    replacement (a ``DeprecationWarning`` each)."""
    init = cls.__init__  # type: ignore[misc]
    aliases = aliases or {}

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        for old, new in aliases.items():
            if old in kwargs:
                warnings.warn(
                    f"{cls.__name__}({old}=...) is deprecated; use {new}=",
                    DeprecationWarning,
                    stacklevel=2,
                )
                if new in kwargs:
                    raise ConfigError(record(new, f"give {new} or its old name {old}, not both"))
                kwargs[new] = kwargs.pop(old)
        if args:
            names = list(getattr(cls, "__pydantic_fields__", {}))
            if len(args) > len(names):
                raise ConfigError(
                    record("", f"{cls.__name__} takes at most {len(names)} arguments", len(args))
                )
            for name, value in zip(names, args, strict=False):
                if name in kwargs:
                    raise ConfigError(record(name, "given twice (by position and by name)"))
                kwargs[name] = value
        try:
            init(self, **kwargs)
        except ValidationError as exc:
            raise ConfigError(records_from(exc, prefix, model=cls)) from None

    cls.__init__ = __init__  # type: ignore[method-assign,misc]
    cls.__signature__ = _field_signature(cls)  # type: ignore[attr-defined]
    return cls


def _field_signature(cls: type) -> inspect.Signature:
    """The call signature of a pydantic dataclass built by :func:`declare`: its fields in
    order, with their defaults. Fields may be passed by position in that order, but a required
    field after one with a default (``PoiseuilleFlow.half_width``) cannot be written so in a
    Python signature; it and the fields after it are shown keyword-only."""
    fields = getattr(cls, "__pydantic_fields__", {})
    out = []
    kind: inspect._ParameterKind = inspect.Parameter.POSITIONAL_OR_KEYWORD
    seen_default = False
    for name, info in fields.items():
        required = info.is_required()
        if required and seen_default:
            kind = inspect.Parameter.KEYWORD_ONLY
        seen_default = seen_default or not required
        default = (
            inspect.Parameter.empty if required else info.get_default(call_default_factory=True)
        )
        out.append(inspect.Parameter(name, kind, default=default))
    return inspect.Signature(out)


# ----------------------------------------------------------------------------------------------
# Errors
# ----------------------------------------------------------------------------------------------


def key_error(key: str, rule: str, *value: Any) -> PydanticCustomError:
    """An error for :func:`records_from` attributed to ``key`` of the object being validated
    (raise it from a model validator). Pass the offending value to show it."""
    ctx: dict[str, Any] = {"key": key, "rule": rule}
    if value:
        ctx["value"] = value[0]
    return PydanticCustomError("key_error", "{rule}", ctx)


_TYPE_RULES = {
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "int_type": "must be an integer",
    "int_from_float": "must be an integer",
    "int_parsing": "must be an integer",
    "bool_type": "must be true or false",
    "bool_parsing": "must be true or false",
    "string_type": "must be a string",
    "list_type": "must be an array",
    "tuple_type": "must be an array",
    "dict_type": "must be a table",
    "model_type": "must be a table",
    "model_attributes_type": "must be a table",
    "dataclass_type": "must be a table",
    "finite_number": "must be a finite number",
    "missing": "required key missing",
    "missing_argument": "required key missing",
}


def join_key(parts: Sequence[Any]) -> str:
    """``("fibers", 1, "radius") -> "fibers[1].radius"``."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


def records_from(
    exc: ValidationError,
    prefix: str = "",
    model: Any = None,
    drop: Callable[[Sequence[Any]], Sequence[Any]] | None = None,
) -> list[ErrorRecord]:
    """One :class:`ErrorRecord` per pydantic error, keyed by its location (``prefix`` first).
    ``model`` is the class validated (for "allowed keys" hints on unknown keys); ``drop``
    removes location parts that are not keys (the tags of discriminated unions)."""
    out: list[ErrorRecord] = []
    for err in exc.errors():
        loc = list(err["loc"])
        if drop is not None:
            loc = list(drop(loc))
        if prefix:
            loc = [prefix, *loc]
        rec = _record(err, loc, model)
        if rec not in out:
            out.append(rec)
    return out


def _record(err: Any, loc: list[Any], model: Any) -> ErrorRecord:
    etype = err["type"]
    value = err.get("input")
    ctx = err.get("ctx") or {}
    key = join_key(loc)
    if etype == "key_error":
        key = join_key([*loc, ctx["key"]])
        return (
            record(key, ctx["rule"], ctx["value"]) if "value" in ctx else record(key, ctx["rule"])
        )
    if etype in ("rule", "number", "integer", "boolean", "choice", "vector", "rows"):
        if ", got " in err["msg"]:  # the message shows what was given (a shape, a count)
            return record(key, err["msg"])
        return record(key, err["msg"], value)
    if etype == "value_error":
        inner = ctx.get("error")
        if isinstance(inner, ConfigError):
            return inner.records[0].prefixed(key)
        return record(key, str(inner) if inner is not None else err["msg"], value)
    if etype in ("extra_forbidden", "unexpected_keyword_argument"):
        rule = "unknown key"
        allowed = _allowed_keys(model, loc[:-1])
        if allowed:
            close = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
            if close:
                rule += f" (did you mean {close[0]!r}?)"
            rule += f"; allowed keys: {', '.join(allowed)}"
        return record(key, rule)
    if etype in ("missing", "missing_argument"):
        return record(key, "required key missing")
    if etype == "literal_error":
        return record(key, f"must be {ctx.get('expected', '')}", value)
    if etype in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        want = f"at most {hi}" if etype == "too_long" else f"at least {lo}"
        return record(key, f"must have {want} entries", ctx.get("actual_length"))
    if etype in ("union_tag_invalid", "union_tag_not_found"):
        tags = ctx.get("expected_tags", "") or ", ".join(
            repr(t) for t in getattr(_class_at(model, loc), "__union_tags__", {})
        )
        tag_key = str(ctx.get("discriminator", "type")).strip("'\"")
        if etype == "union_tag_not_found":
            return record(join_key([*loc, tag_key]), f"required key missing (one of {tags})")
        return record(join_key([*loc, tag_key]), f"must be one of {tags}", ctx.get("tag", value))
    return record(key, _TYPE_RULES.get(etype, err["msg"]), value)


def _allowed_keys(model: Any, loc: Sequence[Any]) -> list[str]:
    """The field names of the table at ``loc`` below ``model`` (empty when unknown)."""
    cls = _class_at(model, loc)
    return list(_fields_of(cls)) if cls is not None else []


def _class_at(model: Any, loc: Sequence[Any]) -> Any:
    """The table model (or the union of tables, :class:`_UnionHolder`) at ``loc`` below
    ``model``; ``None`` when unknown."""
    cls = model
    for p in loc:
        if isinstance(p, int) or cls is None:
            continue
        fields = _fields_of(cls)
        if p in fields:
            cls = _unwrap(fields[p])
        elif hasattr(cls, "__tags__") and p in cls.__tags__:
            cls = cls.__tags__[p]
        else:
            tags = getattr(cls, "__union_tags__", {})
            cls = tags.get(p)
    return cls


def _fields_of(cls: Any) -> dict[str, Any]:
    if cls is None:
        return {}
    if hasattr(cls, "model_fields"):
        return {k: v.annotation for k, v in cls.model_fields.items()}
    if hasattr(cls, "__pydantic_fields__"):
        return {k: v.annotation for k, v in cls.__pydantic_fields__.items()}
    return {}


def _unwrap(tp: Any) -> Any:
    for _ in range(8):
        origin = typing.get_origin(tp)
        args = typing.get_args(tp)
        if origin is Annotated:
            tp = args[0]
        elif origin is list:
            tp = args[0]
        elif args and origin is not None:
            inner = [a for a in args if a is not type(None)]
            if len(inner) == 1:
                tp = inner[0]
            else:
                return _union_holder(inner)
        else:
            return tp if _fields_of(tp) else None
    return None


class _UnionHolder:
    """The members of a union of tables by their tag (the default of their ``type`` or
    ``kind`` key)."""

    def __init__(self, members: list[Any]) -> None:
        self.__union_tags__: dict[Any, Any] = {}
        for m in members:
            fields = getattr(m, "model_fields", {})
            key = next((k for k in ("type", "kind") if k in fields), None)
            if key is None:
                continue
            literal = typing.get_args(fields[key].annotation)
            tag = (
                literal[0] if typing.get_origin(fields[key].annotation) is typing.Literal else None
            )
            self.__union_tags__[tag if tag is not None else fields[key].default] = m


def _union_holder(members: list[Any]) -> Any:
    holder = _UnionHolder(members)
    return holder if holder.__union_tags__ else None
