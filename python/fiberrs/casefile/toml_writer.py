"""TOML text in and out: :func:`parse_toml` (``tomllib``, errors as
:class:`~fiberrs.errors.ConfigError`) and :func:`write_case_file`, a small writer that keeps
the schema's key order and writes each key's description (unit and range) as a comment."""

from __future__ import annotations

import json
import math
import re
import sys
import textwrap
from typing import Any, Protocol

from pydantic import BaseModel

from ..model.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


class CaseFileLike(Protocol):
    """What :func:`write_case_file` reads of a :class:`~fiberrs.schema.CaseFile` (this module
    sits below the schema, which writes itself through it)."""

    @property
    def is_scene(self) -> bool: ...

    def table_order(self) -> list[str]: ...

    def table(self, name: str) -> Any: ...


__all__ = ["parse_toml", "toml_value", "write_case_file"]


def parse_toml(text: str, source: str | None = None) -> dict[str, Any]:
    """The TOML document as a dict (``ConfigError`` for a syntax error)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", source) from None


def toml_value(v: Any, indent: str = "") -> str:
    """One TOML value (arrays of arrays one row a line)."""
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
            rows = ",\n".join(f"{indent}    {toml_value(x)}" for x in v)
            return f"[\n{rows},\n{indent}]"
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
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
        line = f"{name} = {toml_value(v)}"
        if comments and info.description:
            if "\n" in line:
                lines.append(f"# {info.description}")
            else:
                line = f"{line:<34} # {info.description}"
        lines.append(line)
    return lines


def write_case_file(cf: CaseFileLike, comments: bool, header: str | None) -> str:
    """TOML text of a :class:`~fiberrs.schema.CaseFile` (every key, defaults included)."""
    out: list[str] = []
    if header:
        out += [f"# {h}".rstrip() for h in header.splitlines()]
        out.append("")
    for name in cf.table_order():
        val = getattr(cf, name) if cf.is_scene else cf.table(name)
        if val is None:
            continue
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
