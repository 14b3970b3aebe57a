"""The package's import graph (grimp, installed with import-linter): no import circle at all
among fiberrs modules, imports inside functions and under ``TYPE_CHECKING`` included. The
layers contract itself is import-linter's (``[tool.importlinter]`` in pyproject.toml, run as
``lint-imports`` by scripts/test.sh); docs/development.md, "Layers"."""

from __future__ import annotations

import grimp
import pytest


def import_circles(graph: grimp.ImportGraph, package: str) -> list[list[str]]:
    """The strongly connected components of more than one module (or a module importing itself)
    of ``package``'s import graph: every import circle lies in one (Tarjan's algorithm)."""
    modules = sorted(m for m in graph.modules if m == package or m.startswith(package + "."))
    edges = {m: sorted(graph.find_modules_directly_imported_by(m) & set(modules)) for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in edges[v]:
                circles.append(sorted(component))

    for m in modules:
        if m not in index:
            visit(m)
    return circles


def core_as_a_module(graph: grimp.ImportGraph) -> grimp.ImportGraph:
    """The graph with ``from .. import _core`` as an import of ``fiberrs._core``: grimp reads
    Python files only, so it takes an import of the compiled extension for one of the package
    ``fiberrs`` itself (whose ``__init__`` loads its names on first use)."""
    graph.add_module("fiberrs._core")
    for importer in sorted(graph.find_modules_that_directly_import("fiberrs")):
        details = graph.get_import_details(importer=importer, imported="fiberrs")
        if details and all(d["line_contents"].endswith("import _core") for d in details):
            graph.remove_import(importer=importer, imported="fiberrs")
            graph.add_import(importer=importer, imported="fiberrs._core")
    return graph


def test_no_import_circle_in_fiberrs() -> None:
    graph = grimp.build_graph("fiberrs", exclude_type_checking_imports=False, cache_dir=None)
    graph = core_as_a_module(graph)
    circles = import_circles(graph, "fiberrs")
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


@pytest.mark.parametrize(
    ("imports", "expected"),
    [
        ([("p.a", "p.b"), ("p.b", "p.c")], []),
        ([("p.a", "p.b"), ("p.b", "p.c"), ("p.c", "p.a")], [["p.a", "p.b", "p.c"]]),
        ([("p.a", "p.a")], [["p.a"]]),
        ([("p.a", "p.b"), ("p.b", "p.a"), ("p.c", "p.d")], [["p.a", "p.b"]]),
    ],
)
def test_the_circle_finder_finds_circles(
    imports: list[tuple[str, str]], expected: list[list[str]]
) -> None:
    graph = grimp.ImportGraph()
    for mod in ("p", "p.a", "p.b", "p.c", "p.d"):
        graph.add_module(mod)
    for importer, imported in imports:
        graph.add_import(importer=importer, imported=imported)
    assert import_circles(graph, "p") == expected
