"""What a sweep runs: grids of :class:`~fiberrs.Case` keywords, the run of each point
(:class:`RunSpec`, named by the hash of its canonical case file), sweep files (a case file plus
``[grid]`` or ``[[points]]``, docs/sweeps.md) and lists of complete cases.

Nothing here runs anything; bad input is refused before a run starts (``ValueError`` naming the
point and the key, :class:`~fiberrs.errors.ConfigError` for a sweep file).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..casefile.config import CaseFile, ConfigError, case_file_from_dict, config_from_objects
from ..casefile.schema import (
    CASE_KEYS,
    CASE_SHARED_KEYS,
    SHARED_TABLES,
    shared_table_keys,
    shared_table_parameters,
)
from ..casefile.toml_writer import parse_toml
from ..model import params as P
from ..model.case import Case, Scene
from ..model.cell import Cell
from ..model.flow import Flow
from ..model.wall import Wall

if TYPE_CHECKING:
    from ..casefile.config import CaseFile

__all__ = [
    "RunSpec",
    "cell_columns",
    "point_changes",
    "SweepSpec",
    "base_config",
    "case_columns",
    "case_runs",
    "expand_grid",
    "load_sweep_toml",
    "run_id",
]


def _plain(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _axis_value(v: Any) -> Any:
    """A grid coordinate as the table shows it (a flow, a wall or a cell by its repr, like its
    column)."""
    return repr(v) if isinstance(v, (Flow, Wall, Cell)) else v


def cell_columns(cell: Cell | None) -> dict[str, Any]:
    """A periodic cell as scalar table columns (sweep tables): ``cell`` (its repr; ``None``
    without a cell), ``cell_kind`` and the keys of its ``[cell]`` table (``cell_spacing``,
    ``cell_row_shift``, ``cell_depth``, ``cell_side``, ``cell_lengths_x`` ...,
    ``cell_vectors_1x`` ... ``cell_vectors_3z``)."""
    if cell is None:
        return {"cell": None}
    out: dict[str, Any] = {"cell": repr(cell)}
    for key, v in cell.recipe.items():
        arr = np.asarray(v)
        if arr.ndim == 0:
            out[f"cell_{key}"] = _plain(v)
        elif arr.ndim == 1:
            out.update({f"cell_{key}_{c}": float(x) for c, x in zip("xyz", arr, strict=False)})
        else:
            for i, row in enumerate(arr, start=1):
                out.update(
                    {f"cell_{key}_{i}{c}": float(x) for c, x in zip("xyz", row, strict=False)}
                )
    return out


def _values(key: str, values: Any) -> list[Any]:
    """A grid axis: a sequence, a 1-D array, a scalar, or ``{start, stop, num}`` (linspace)."""
    if isinstance(values, Mapping):
        unknown = set(values) - {"start", "stop", "num"}
        if unknown or not {"start", "stop", "num"} <= set(values):
            raise ValueError(f"grid.{key}: a table must hold exactly start, stop and num")
        num = values["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ValueError(f"grid.{key}.num: must be an integer >= 1, got {num!r}")
        # 12 significant digits: 0.3, not 0.30000000000000004 (the run ids hash exact values)
        return [float(f"{x:.12g}") for x in np.linspace(values["start"], values["stop"], num)]
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        return [_plain(values)]
    out = [_plain(v) for v in values]
    if not out:
        raise ValueError(f"grid.{key}: must hold at least one value")
    return out


def _check_key(key: str, where: str) -> None:
    """``key`` a Case keyword or a key of a shared table, ``table.key`` (``cell.row_shift``,
    ``wall.point``, ``flow.velocity``); ``ValueError`` naming it and what is allowed."""
    table, dot, sub = key.partition(".")
    if dot and table in SHARED_TABLES:
        keys = shared_table_keys(table)
        if sub not in keys:
            raise ValueError(
                f"{where}{key}: not a key of [{table}] (allowed: "
                + ", ".join(f"{table}.{k}" for k in keys)
                + ")"
            )
        return
    if key not in CASE_KEYS and key not in CASE_SHARED_KEYS:
        allowed = ", ".join(sorted([*CASE_KEYS, *CASE_SHARED_KEYS]))
        tables = ", ".join(f"{t}.<key>" for t in SHARED_TABLES)
        raise ValueError(
            f"{where}{key}: not a Case keyword (allowed: {allowed}; or a table key {tables})"
        )


def _flatten(point: Mapping[str, Any]) -> dict[str, Any]:
    """A grid or a point with the keys of a shared table as ``table.key``: TOML reads
    ``cell.row_shift = [...]`` as a nested table ``{"cell": {"row_shift": [...]}}``."""
    out: dict[str, Any] = {}
    for key, v in point.items():
        if str(key) in SHARED_TABLES and isinstance(v, Mapping):
            out.update({f"{key}.{k}": x for k, x in v.items()})
        else:
            out[str(key)] = v
    return out


def point_changes(base: CaseFile, point: Mapping[str, Any]) -> dict[str, Any]:
    """The Case keywords of one grid point over the base case file: Case keywords as they are;
    the ``table.key`` entries of a shared table set in the base's table (or in an empty one
    when the base has none), which is then validated and built as in a case file
    (:class:`~fiberrs.errors.ConfigError` naming ``table.key``); a Case keyword the table also
    gives (``ewald_tolerance`` with ``cell.row_shift``) is the point's. A point that sets a
    table both whole (``cell``) and by key (``cell.side``), or one key both ways
    (``ewald_tolerance`` and ``cell.ewald_tolerance``), is refused."""
    tables: dict[str, dict[str, Any]] = {}
    plain: dict[str, Any] = {}
    for key, v in point.items():
        table, dot, sub = key.partition(".")
        if dot and table in SHARED_TABLES:
            tables.setdefault(table, {})[sub] = v
        else:
            plain[key] = v
    for key in plain:  # ``cell`` with ``cell.side``, ``ewald_tolerance`` with its table key
        table, sub = CASE_SHARED_KEYS.get(key, ("", ""))
        if table in tables and (not sub or sub in tables[table]):
            given = f"{table}.{sub}" if sub else f"{table}.{next(iter(tables[table]))}"
            raise ValueError(f"{key}: set both as a Case keyword and as {given}; give one")
    out: dict[str, Any] = {}
    for table, keys in tables.items():
        current = getattr(base, table)
        data = {} if current is None else current.model_dump(exclude_none=True)
        if "kind" in keys and keys["kind"] != data.get("kind"):
            # another kind: none of the old kind's keys (a cell keeps its Ewald tolerance)
            data = {k: v for k, v in data.items() if k == "ewald_tolerance"}
        data.update(keys)
        out.update(shared_table_parameters(table, data))
    return {**out, **plain}


def _is_table_key(key: str) -> bool:
    table, dot, _ = key.partition(".")
    return bool(dot) and table in SHARED_TABLES


def _table_coordinate(config: CaseFile, key: str) -> Any:
    """The value of a ``table.key`` grid key in a run's case file, as the table normalised it
    (``2`` -> ``2.0``); an array as its JSON text (a coordinate and a table column)."""
    table, _, sub = key.partition(".")
    v = _plain(getattr(getattr(config, table), sub))
    return json.dumps(v) if isinstance(v, (list, tuple)) else v


def _axis_coordinate(spec: RunSpec, key: str) -> Any:
    """The value of grid axis ``key`` in a run, as the Case (or its table) normalised it."""
    if _is_table_key(key):
        return _table_coordinate(spec.config, key)
    return _axis_value(getattr(spec.case, key))


def expand_grid(
    grid: Mapping[str, Any] | Sequence[Mapping[str, Any]],
) -> tuple[dict[str, list[Any]] | None, list[dict[str, Any]]]:
    """The points of a grid: ``(axes, points)``.

    A mapping ``{keyword: values}`` is a Cartesian grid: ``axes`` is ``{keyword: values}`` and
    the points run through the product (last key fastest). A sequence of mappings is a list of
    explicit points (``axes`` is ``None``). Keys must be :class:`~fiberrs.Case` keywords or keys
    of a shared table as ``table.key`` (``cell.row_shift``, ``wall.point``, ``flow.velocity``;
    a nested ``{"cell": {"row_shift": [...]}}``, as TOML reads dotted keys, is the same).
    """
    if isinstance(grid, Mapping):
        axes: dict[str, list[Any]] = {}
        for key, values in _flatten(grid).items():
            _check_key(str(key), "grid.")
            axes[str(key)] = _values(str(key), values)
        keys = list(axes)
        points = [
            dict(zip(keys, combo, strict=True)) for combo in itertools.product(*axes.values())
        ]
        return axes, points
    if isinstance(grid, (str, bytes)) or not isinstance(grid, Sequence):
        raise TypeError("grid: expected a mapping {keyword: values} or a list of points")
    points = []
    for i, point in enumerate(grid):
        if not isinstance(point, Mapping):
            raise TypeError(f"points[{i}]: expected a mapping {{keyword: value}}")
        point = _flatten(point)
        for key in point:
            _check_key(str(key), f"points[{i}].")
        points.append({str(k): _plain(v) for k, v in point.items()})
    if not points:
        raise ValueError("points: the sweep has no points")
    return None, points


def run_id(config: CaseFile) -> str:
    """The store name of a run: 16 hex digits of the SHA-256 of its canonical case file."""
    text = json.dumps(config.canonical(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its ``run_id``, grid ``point``, ``case`` (``None`` for a scene), case
    file and ``label`` (the name :func:`fiberrs.sweep.run_cases` was given for it, else ``""``)."""

    run_id: str
    point: dict[str, Any]
    case: Case | None
    config: CaseFile
    label: str = ""

    def toml(self) -> str:
        """The case file's TOML text (what the worker runs)."""
        return self.config.to_toml(comments=False)

    def columns(self) -> dict[str, Any]:
        """The run's input columns of the table: ``label`` (if any), then every Case parameter
        (arrays as ``"array"``; a flow, a wall or a cell also by component, ``cell_row_shift``),
        or for a scene ``n_fibers`` and ``n_obstacles``; then the grid's ``table.key`` entries
        under their own names (the axes of :meth:`SweepResult.to_xarray`)."""
        out: dict[str, Any] = {"label": self.label} if self.label else {}
        if self.case is not None:
            params = self.case.parameters()
        else:
            cfg = self.config
            params = {"n_fibers": cfg.n_fibers, "n_obstacles": len(cfg.obstacle_list())}
        for k, v in params.items():
            if k in ("flow", "wall"):
                out.update(v.columns() if v is not None else {k: None})
            elif k == "cell":
                out.update(cell_columns(v))
            else:
                out[k] = "array" if isinstance(v, (list, np.ndarray)) else v
        # the grid's table keys (cell.row_shift, ...) under their own names: the axes
        out.update({k: v for k, v in self.point.items() if _is_table_key(k)})
        return out


def _settings(cfg: CaseFile) -> dict[str, Any]:
    """The run and solver settings of a case file, as :func:`config_from_objects` keywords."""
    settings: dict[str, Any] = {
        "t_end": cfg.run.t_end,
        "rtol": cfg.solver.rtol,
        "atol": cfg.solver.atol,
        "max_step": cfg.solver.max_step,
        "planar": cfg.solver.planar,
        "integrator": cfg.solver.integrator,
        "jacobian": cfg.solver.jacobian,
        # the stochastic integrator's [solver] keys (kT > 0)
        **{p.name: getattr(cfg.solver, p.name) for p in P.BROWNIAN_SOLVER_PARAMS},
    }
    if cfg.run.frame_interval is not None:
        settings["frame_interval"] = cfg.run.frame_interval
    else:
        settings["n_frames"] = cfg.run.frame_count
    return settings


@dataclasses.dataclass
class SweepSpec:
    """A sweep: the base case file (base Case plus run and solver settings) and the grid."""

    base: CaseFile
    grid: Mapping[str, Any] | Sequence[Mapping[str, Any]]
    name: str = ""

    def runs(self) -> tuple[dict[str, list[Any]] | None, list[RunSpec]]:
        """``(axes, runs)``: every point validated (``ValueError`` naming the point and key)."""
        axes, points = expand_grid(self.grid)
        base_case = self.base.to_case()
        cfg = self.base
        settings = _settings(cfg)
        specs: list[RunSpec] = []
        name = self.name or cfg.meta.name
        for i, point in enumerate(points):
            try:
                case = base_case.replace(**point_changes(cfg, point))
                config = config_from_objects(
                    case,
                    name=name,
                    description=", ".join(f"{k} = {v}" for k, v in point.items()),
                    **settings,
                )
            except (ValueError, ConfigError) as exc:
                raise ValueError(f"grid point {i} {point}: {exc}") from None
            shown = {  # JSON-safe (a flow's repr), table keys as their table holds them
                k: _table_coordinate(config, k) if _is_table_key(k) else _axis_value(v)
                for k, v in point.items()
            }
            specs.append(RunSpec(run_id(config), shown, case, config))
        if axes is not None:
            # the axis values as the Case normalised them (50 -> 50.0), for the xarray coords
            n = len(specs)
            stride = n
            for key, values in axes.items():
                stride //= len(values)
                axes[key] = [_axis_coordinate(specs[j * stride], key) for j in range(len(values))]
        return axes, specs


def base_config(
    base: Case | CaseFile,
    t_end: float | None,
    n_frames: int | None,
    frame_interval: float | None,
    rtol: float | None,
    atol: float | None,
    max_step: float | None,
    planar: bool | None,
    name: str,
    integrator: str | None = None,
) -> CaseFile:
    """The base case file of :func:`fiberrs.sweep.sweep`: a case-mode ``base`` CaseFile with
    its run and solver settings where these are ``None`` (its frames unless ``n_frames`` or
    ``frame_interval`` is given), or a Case with these settings (``t_end``, in T, required)."""
    if isinstance(base, CaseFile):
        if base.is_scene:
            raise ValueError("base: a sweep varies a Case, not a scene")
        settings = _settings(base)
        if n_frames is not None or frame_interval is not None:
            settings.pop("n_frames", None)
            settings.pop("frame_interval", None)
        given: dict[str, Any] = {
            "t_end": t_end,
            "n_frames": n_frames,
            "frame_interval": frame_interval,
        }
        given.update(rtol=rtol, atol=atol, max_step=max_step, planar=planar, integrator=integrator)
        settings.update({k: v for k, v in given.items() if v is not None})
        return config_from_objects(
            base.to_case(),
            name=name or base.meta.name,
            description=base.meta.description,
            **settings,
        )
    if not isinstance(base, Case):
        raise TypeError(f"base: expected a Case or a CaseFile, got {type(base).__name__}")
    if t_end is None:
        raise ValueError("t_end: required (final time of every run, in T)")
    return config_from_objects(
        base,
        t_end=t_end,
        n_frames=n_frames,
        frame_interval=frame_interval,
        rtol=rtol,
        atol=atol,
        max_step=math.inf if max_step is None else max_step,
        planar=planar,
        integrator=integrator,
        name=name,
    )


def load_sweep_toml(path: str | Path) -> SweepSpec:
    """Read a sweep file: a case file plus ``[grid]`` or ``[[points]]`` (docs/sweeps.md).

    Raises :class:`~fiberrs.errors.ConfigError` for a bad file: not UTF-8 or not TOML, a bad
    case table (checked as for ``fiberrs validate``), or a bad grid or point (naming the point
    and the key); ``OSError`` if it cannot be read.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"cannot read the sweep file: {exc}", str(p)) from None
    data = parse_toml(text, str(p))
    grid = data.pop("grid", None)
    points = data.pop("points", None)
    if (grid is None) == (points is None):
        raise ConfigError("give exactly one of a [grid] table or [[points]] entries", str(p))

    base = case_file_from_dict(data, str(p))
    if base.is_scene:
        raise ConfigError("fiber: a sweep file describes a Case, not a scene", str(p))
    spec = SweepSpec(base=base, grid=grid if grid is not None else points, name=base.meta.name)
    try:
        spec.runs()
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc), str(p)) from None
    return spec


def _check_labels(labels: Sequence[str] | None, n: int) -> list[str] | None:
    """``labels`` as strings (``ValueError`` unless ``n`` distinct non-empty names)."""
    if labels is None:
        return None
    out = [str(x) for x in labels]
    if len(out) != n or len(set(out)) != len(out) or "" in out:
        raise ValueError(f"labels: must be {n} distinct non-empty names, one per case, got {out!r}")
    return out


def _case_config(obj: Any, t_end: float | None, name: str, label: str, **settings: Any) -> CaseFile:
    """The case file of one entry of :func:`case_runs` (a CaseFile as it is)."""
    if isinstance(obj, CaseFile):
        return obj
    if not isinstance(obj, (Case, Scene)):
        raise TypeError(f"expected a Case, Scene or CaseFile, got {type(obj).__name__}")
    if t_end is None:
        raise ValueError("t_end: required (final time of every run, in T)")
    return config_from_objects(obj, t_end=t_end, name=name, description=label, **settings)


def case_runs(
    cases: Sequence[Case | Scene | CaseFile],
    *,
    labels: Sequence[str] | None = None,
    t_end: float | None = None,
    name: str = "",
    **settings: Any,
) -> list[RunSpec]:
    """The :class:`RunSpec` of each of ``cases`` (:func:`fiberrs.sweep.run_cases`; ``settings``
    are the frame and solver keywords of :func:`~fiberrs.config.config_from_objects`).
    ``ValueError`` naming the case for an invalid one."""
    if isinstance(cases, (Case, Scene, CaseFile)) or not isinstance(cases, Sequence):
        raise TypeError("cases: expected a list of Case, Scene or CaseFile objects")
    if not cases:
        raise ValueError("cases: the list is empty")
    names = _check_labels(labels, len(cases))
    settings = {k: v for k, v in settings.items() if v is not None}
    settings.setdefault("max_step", math.inf)
    if "frame_interval" not in settings:
        settings.setdefault("n_frames", P.DEFAULT_N_FRAMES)
    specs: list[RunSpec] = []
    for i, obj in enumerate(cases):
        label = names[i] if names is not None else ""
        try:
            cfg = _case_config(obj, t_end, name, label, **settings)
            case = None if cfg.is_scene else cfg.to_case()
        except (ValueError, ConfigError) as exc:
            where = f"cases[{i}]" + (f" ({label})" if label else "")
            raise ValueError(f"{where}: {exc}") from None
        specs.append(RunSpec(run_id(cfg), {}, case, cfg, label))
    columns = [case_columns(r) for r in specs]
    keys = ["label"] if names is not None else _varying_columns(columns)
    return [
        dataclasses.replace(r, point={k: c[k] for k in keys})
        for r, c in zip(specs, columns, strict=True)
    ]


def _varying_columns(columns: list[dict[str, Any]]) -> list[str]:
    """The keys whose values are not the same in every one of ``columns``."""
    keys = list(dict.fromkeys(k for c in columns for k in c))
    return [k for k in keys if len({json.dumps(c.get(k), default=str) for c in columns}) > 1]


def case_columns(r: RunSpec) -> dict[str, Any]:
    """The input columns of a run of :func:`fiberrs.sweep.run_cases`: :meth:`RunSpec.columns`
    and the run settings ``t_end`` (T), ``rtol`` and ``atol`` (L), which may differ from case to
    case."""
    cfg = r.config
    return {**r.columns(), "t_end": cfg.run.t_end, "rtol": cfg.solver.rtol, "atol": cfg.solver.atol}
