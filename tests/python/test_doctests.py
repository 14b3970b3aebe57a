"""The docstrings of the README's tour (README.md, "A short tour"): numpydoc sections that
cover every parameter, and examples that run.

Every object in :data:`TOUR` has ``Parameters``, ``Raises`` and ``Examples`` sections (functions
and methods also ``Returns``), its ``Parameters`` name every argument of its signature, and its
examples pass under :mod:`doctest` (each docstring on its own, with fresh globals). The examples
are small: a 16-bead fiber for 12 T with the Rust integrator, a fraction of a second each.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import inspect
import re
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]

#: The public classes and functions the README's tour uses, by the path users type.
TOUR = [
    "fiberrs.Case",
    "fiberrs.Simulation",
    "fiberrs.Simulation.run",
    "fiberrs.Result",
    "fiberrs.SolverStats",
    "fiberrs.analysis.classify",
    "fiberrs.analysis.lateral_shift",
]

_HEADING = re.compile(r"^([A-Z][A-Za-z ]+)\n-{3,}$", re.MULTILINE)


def resolve(path: str) -> Any:
    """The object at ``path`` (``fiberrs.Simulation.run``: a module, then attributes)."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(path)


def sections(doc: str) -> dict[str, str]:
    """The numpydoc sections of a (dedented) docstring: heading -> body."""
    found = list(_HEADING.finditer(doc))
    return {
        m.group(1): doc[m.end() : found[i + 1].start() if i + 1 < len(found) else len(doc)]
        for i, m in enumerate(found)
    }


def documented_parameters(body: str) -> set[str]:
    """The names a numpydoc ``Parameters`` body describes (``a, b`` lines at no indent)."""
    names: set[str] = set()
    for line in body.splitlines():
        if line and not line[0].isspace():
            names.update(n.strip().split(":")[0].strip("*") for n in line.split(","))
    return names


def signature_parameters(obj: Any) -> set[str]:
    """The public parameters of a function's or a class constructor's signature."""
    params = inspect.signature(obj).parameters.values()
    return {
        p.name
        for p in params
        if p.name not in ("self", "cls") and not p.name.startswith("_")
        and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    }  # fmt: skip


def test_the_tour_list_holds_what_the_readme_uses() -> None:
    """Every ``fiberrs.X`` and ``analysis.X`` of the tour's Python block is in :data:`TOUR`
    (a name added to the tour must get its docstring checked here)."""
    readme = (REPO / "README.md").read_text()
    tour = readme.split("## A short tour", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    used = set()
    for node in ast.walk(ast.parse(tour)):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            if node.value.id == "fiberrs":
                used.add(f"fiberrs.{node.attr}")
            elif node.value.id == "analysis":
                used.add(f"fiberrs.analysis.{node.attr}")
    assert used, tour
    assert used <= set(TOUR), used - set(TOUR)


@pytest.mark.parametrize("path", TOUR)
def test_numpydoc_sections_cover_the_signature(path: str) -> None:
    obj = resolve(path)
    doc = inspect.getdoc(obj) or ""
    found = sections(doc)
    required = {"Parameters", "Raises", "Examples"}
    if not inspect.isclass(obj):
        required.add("Returns")
    assert required <= set(found), f"{path}: missing {sorted(required - set(found))}"
    missing = signature_parameters(obj) - documented_parameters(found["Parameters"])
    assert not missing, f"{path}: Parameters does not describe {sorted(missing)}"
    assert documented_parameters(found["Raises"]), f"{path}: Raises names no exception"


@pytest.mark.parametrize("path", TOUR)
def test_docstring_examples_run(path: str) -> None:
    obj = resolve(path)
    tests = doctest.DocTestFinder(recurse=False).find(obj, path, globs={})
    runner = doctest.DocTestRunner(
        optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False
    )
    report: list[str] = []
    for test in tests:
        runner.run(test, out=report.append)
    results = runner.summarize(verbose=False)
    assert results.attempted > 0, f"{path}: no example"
    assert results.failed == 0, "".join(report)
