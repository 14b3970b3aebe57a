"""TOML case files: reading, writing and the named templates.

The schema (tables, keys, ranges, defaults, units) is :mod:`fiberrs.schema`, generated from the
parameter model :mod:`fiberrs.params`; this module turns TOML text into a validated
:class:`~fiberrs.schema.CaseFile` and back. Errors are :class:`~fiberrs.errors.ConfigError`
whose lines read ``key.path: rule, got value``.

Public functions: :func:`parse_case_toml`, :func:`load_case_toml`, :func:`dump_case_toml`,
:func:`save_case_toml`, :func:`config_from_objects`, :func:`template` (and :data:`TEMPLATES`).
A simulation is built from a file by :meth:`fiberrs.Simulation.from_toml` (or
``Simulation.from_case_file``), one layer up.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..model.errors import ConfigError
from .catalog import CASES
from .schema import (
    CASE_KEYS,
    FORMAT_VERSION,
    CaseFile,
    case_file_from_dict,
    check_case_geometry,
    config_from_objects,
    json_schema,
)
from .toml_writer import parse_toml

__all__ = [
    "CASE_KEYS",
    "DEFAULT_TEMPLATE",
    "FORMAT_VERSION",
    "TEMPLATES",
    "CaseFile",
    "ConfigError",
    "case_file_from_dict",
    "check_case_geometry",
    "config_from_objects",
    "dump_case_toml",
    "json_schema",
    "load_case_toml",
    "parse_case_toml",
    "save_case_toml",
    "template",
]


def parse_case_toml(text: str, source: str | None = None, check: bool = False) -> CaseFile:
    """Parse and validate TOML text. ``check=True`` also builds the objects and runs the
    geometry checks a run does first (no ODE is integrated: see
    :func:`~fiberrs.schema.check_case_geometry`)."""
    cf = case_file_from_dict(parse_toml(text, source), source)
    if check:
        try:
            cf.build()
        except ConfigError as exc:
            raise exc.with_source(source) from None
    return cf


def load_case_toml(path: str | os.PathLike[str], check: bool = False) -> CaseFile:
    """Read and validate a case file (see :func:`parse_case_toml`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the case file: {exc}", str(p)) from None
    return parse_case_toml(text, str(p), check)


def dump_case_toml(obj: Any, *, comments: bool = True, **run: Any) -> str:
    """TOML text for a :class:`CaseFile`, or for a Case / Scene / Simulation with the run
    settings given as keywords (``t_end``, ``n_frames``, ``rtol``, ... of
    :func:`config_from_objects`)."""
    cf = obj if isinstance(obj, CaseFile) else config_from_objects(obj, **run)
    return cf.to_toml(comments=comments)


def save_case_toml(
    path: str | os.PathLike[str], obj: Any, *, comments: bool = True, **run: Any
) -> Path:
    """``Simulation.to_toml``: write :func:`dump_case_toml` to ``path`` (returned)."""
    p = Path(path)
    p.write_text(dump_case_toml(obj, comments=comments, **run), encoding="utf-8")
    return p


# ----------------------------------------------------------------------------------------------
# Named templates (fiberrs init --case NAME), from the catalog of named cases
# ----------------------------------------------------------------------------------------------


def _suspension_template() -> CaseFile:
    """16 fibers of 32 beads at Be = 200, placed at random (seed 1) in a 2 L x 4 L box above
    the Fig. 8 sorting cell of the ``sorting-lattice`` template (SPEC §11.4; units of L)."""
    lattice = CASES["sorting-lattice"].scene
    assert lattice is not None
    return case_file_from_dict(
        {
            "meta": {
                "name": "suspension",
                "description": "16 fibers (32 beads, Be = 200) placed at random above the "
                "Fig. 8 sorting cell settle onto it",
            },
            "scene": {},
            "obstacles": lattice()["obstacles"],
            "suspension": {
                "n_fibers": 16,
                "n_beads": 32,
                "Be": 200.0,
                "region": [-1.0, 1.0, 1.5, 5.5],
                "seed": 1,
            },
            "run": {"t_end": 40.0, "n_frames": 161},
        }
    )


#: Named templates: name -> (one-line description, factory of the CaseFile).
TEMPLATES: dict[str, tuple[str, Callable[[], CaseFile]]] = {
    **{name: (entry.summary, entry.case_file) for name, entry in CASES.items()},
    "suspension": (
        "hand-built scene: 16 fibers placed at random above the Fig. 8 sorting cell",
        _suspension_template,
    ),
}

#: The case ``fiberrs demo`` runs.
DEFAULT_TEMPLATE = "set1-gliding"

_HEADER = """fiberrs case file ({name}): {description}
Validate with `fiberrs validate FILE`, run with `fiberrs run FILE [-o OUT.h5]`.
Case units: lengths in L (fiber length; origin at the obstacle centre, gravity along -y),
times in T = L eta / W. Keys of [fiber], [obstacle], [interactions] are fiberrs.Case keywords
([obstacle] enabled = Case(with_obstacle=...)). A hand-built scene uses [scene], [[fibers]] and
[[obstacles]] instead (see `fiberrs init --case sorting-lattice`). Optional for both: [flow],
[wall] (a no-slip wall) and [cell] (a periodic cell, see `fiberrs init --case dld-cell`).
Ranges, defaults and units of every key: `fiberrs schema`."""


def template(name: str = DEFAULT_TEMPLATE, comments: bool = True) -> str:
    """Commented TOML of a named template (see :data:`TEMPLATES`)."""
    if name not in TEMPLATES:
        raise ConfigError(f"case: unknown template {name!r}; choose one of {', '.join(TEMPLATES)}")
    desc, make = TEMPLATES[name]
    cf = make()
    header = _HEADER.format(name=name, description=cf.meta.description or desc)
    return cf.to_toml(comments=comments, header=header if comments else None)
