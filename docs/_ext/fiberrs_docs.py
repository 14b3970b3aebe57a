"""Sphinx extension: the reference pages generated from the installed package.

At ``builder-inited`` it writes, under ``docs/_generated/`` (not committed):

- ``api/fiberrs.md``: every class and function of ``fiberrs.__all__``, documented under the
  name users type (``fiberrs.Case``), grouped by the module that defines it;
- ``api/<module>.md``: each public module (every module and layer subpackage of the package
  whose path has no part starting with ``_``): its docstring, then its own public names
  (``__all__`` when it has one) except those already documented at the top level, which are
  linked instead; an old path kept by a shim (``fiberrs.io``, now ``fiberrs.run.runfile``)
  gets a page that points to the module it is;
- ``toml_tables.md``: every case-file table and key (type, default, unit, allowed range,
  description), from :func:`fiberrs.schema.reference_rows`, the same rows ``fiberrs schema``
  prints; the rows come from the one parameter model (:mod:`fiberrs.params`).

A new module, public name or parameter therefore appears in the site without editing a page.

It also completes the gallery: every example's page gets the figures of its full run,
committed under ``examples/output/<name>/``, after the figures of the reduced run the build
made (``--gallery``), or alone when the build did not run it (``-D plot_gallery=0``, or one
named in ``conf.py``'s ``NOT_RUN``, none today), with a caption that says which is which.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path
from typing import Any

from sphinx.application import Sphinx

#: Headings of the top-level page, by the module that defines the objects (in this order).
TOP_LEVEL_GROUPS = {
    "fiberrs.model.case": "Cases, scenes and fibers",
    "fiberrs.run.simulation": "Simulation and results",
    "fiberrs.model.geometry": "Obstacles",
    "fiberrs.model.flow": "Ambient flows",
    "fiberrs.model.wall": "The wall",
    "fiberrs.model.cell": "Periodic cells",
    "fiberrs.model.suspension": "Suspensions",
    "fiberrs.model.rigid": "Reference velocities",
    "fiberrs.model.kernels": "Mobility kernels",
    "fiberrs.model.system": "The Rust system of a case",
    "fiberrs.model.equilibrium": "Equilibrium shapes",
    "fiberrs.run.runfile": "Run files",
    "fiberrs.sweep.sweeps": "Sweeps",
    "fiberrs.model.errors": "Errors",
    "fiberrs._core": "The Rust core",
}


def _walk() -> list[tuple[str, str]]:
    """``(path, module name)`` of every public module path of the installed package, layer
    subpackages and their modules included; an old path kept by a shim (``fiberrs.io``) gives
    the name of the module it is (``fiberrs.run.runfile``)."""
    import fiberrs

    out = []
    for info in pkgutil.walk_packages(fiberrs.__path__, "fiberrs."):
        if any(part.startswith("_") for part in info.name.split(".")[1:]):
            continue
        out.append((info.name, importlib.import_module(info.name).__name__))
    return sorted(out)


def public_modules() -> list[str]:
    """The public modules of the installed package, by name (each once: not the old paths)."""
    return [path for path, name in _walk() if path == name]


def old_paths() -> dict[str, str]:
    """``{"fiberrs.io": "fiberrs.run.runfile", ...}``: the old module paths that still import,
    each the same module object as the one it names."""
    return {path: name for path, name in _walk() if path != name}


def public_names(mod: Any) -> list[str]:
    """``mod.__all__``, else the classes and functions ``mod`` defines without a leading ``_``."""
    names = getattr(mod, "__all__", None)
    if names is not None:
        return list(names)
    return [
        n
        for n, v in vars(mod).items()
        if not n.startswith("_")
        and (inspect.isclass(v) or inspect.isfunction(v))
        and getattr(v, "__module__", None) == mod.__name__
    ]


def module_short_names() -> set[str]:
    """``{"analysis", "sweep", ...}``: a top-level function of the same name as a module path
    (``fiberrs.sweep``, ``fiberrs.suspension``) is documented on the module's page, since
    the two would share one name in the index."""
    return {path.removeprefix("fiberrs.") for path, _ in _walk() if path.count(".") == 1}


def attr_docs(modname: str) -> set[str]:
    """The module-level names that carry a ``#:`` doc comment in ``modname``'s source."""
    from sphinx.pycode import ModuleAnalyzer

    try:
        docs = ModuleAnalyzer.for_module(modname).find_attr_docs()
    except Exception:  # a compiled module has no source to read
        return set()
    return {name for scope, name in docs if scope == ""}


def _data_home(name: str) -> str | None:
    """The public module whose source documents the constant ``name`` (``#:``)."""
    for m in public_modules():
        if name in attr_docs(m):
            return m
    return None


def _directive(obj: Any) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if callable(obj):
        return "autofunction"
    return "autodata"


def _object_lines(modname: str, name: str, mod: Any) -> list[str]:
    """The autodoc directive of ``mod.name``, documented as ``modname.name``."""
    obj = getattr(mod, name)
    lines = [f".. {_directive(obj)}:: {modname}.{name}"]
    if inspect.isclass(obj) and not issubclass(obj, BaseException):
        lines += ["   :members:", "   :show-inheritance:"]
    elif _directive(obj) == "autodata" and len(repr(obj)) > 120:
        lines.append("   :no-value:")  # a long table: its doc comment says what it holds
    return [*lines, ""]


def _rst_block(lines: list[str]) -> str:
    return "```{eval-rst}\n" + "\n".join(lines) + "\n```\n"


def top_level_page() -> str:
    """``api/fiberrs.md``: the names users import from ``fiberrs``."""
    import fiberrs

    groups: dict[str, list[str]] = {}
    clash = module_short_names()
    for name in fiberrs.__all__:
        obj = getattr(fiberrs, name)
        if inspect.ismodule(obj) or name.startswith("__") or name in clash:
            continue
        home = getattr(obj, "__module__", "") or ""
        groups.setdefault(TOP_LEVEL_GROUPS.get(home, "Other"), []).append(name)
    order = [*TOP_LEVEL_GROUPS.values(), "Other"]
    out = [
        "# `fiberrs`\n",
        _rst_block([".. automodule:: fiberrs", "   :no-members:", "   :no-index:"]),
        "The classes and functions below are imported from `fiberrs` itself; each is defined in "
        "the submodule named beside its group, whose page documents the rest of that module.\n",
    ]
    for heading in sorted(groups, key=order.index):
        names = groups[heading]
        home = getattr(getattr(fiberrs, names[0]), "__module__", "")
        where = f" (`{home}`)" if home and not home.startswith("fiberrs._") else ""
        out.append(f"## {heading}{where}\n")
        lines = [ln for name in names for ln in _object_lines("fiberrs", name, fiberrs)]
        out.append(_rst_block(lines))
    return "\n".join(out)


def module_page(modname: str) -> str:
    """``api/<modname>.md``: one public submodule."""
    import fiberrs

    mod = importlib.import_module(modname)
    clash = module_short_names()
    top = {id(getattr(fiberrs, n)) for n in fiberrs.__all__ if n not in clash}
    documented = attr_docs(modname)
    own: list[str] = []
    linked: list[str] = []
    elsewhere: list[tuple[str, str]] = []
    for name in public_names(mod):
        obj = getattr(mod, name)
        if inspect.ismodule(obj):
            continue
        is_code = inspect.isclass(obj) or callable(obj)
        home = getattr(obj, "__module__", None) if is_code else None
        if not is_code and name not in documented:
            home = _data_home(name)
        defined_here = home == modname or (not is_code and name in documented)
        if id(obj) in top and is_code:
            linked.append(name)
        elif defined_here:
            own.append(name)
        else:
            elsewhere.append((name, str(home)))
    out = [
        f"# `{modname}`\n",
        _rst_block([f".. automodule:: {modname}", "   :no-members:"]),
    ]
    if linked:
        refs = ", ".join(
            f"{{py:{'class' if inspect.isclass(getattr(mod, n)) else 'func'}}}`fiberrs.{n}`"
            for n in linked
        )
        out.append(f"Documented with the top-level names: {refs}.\n")
    if elsewhere:
        refs = ", ".join(
            f"{{py:obj}}`{n} <{h}.{n}>`" if h != "None" else f"`{n}`" for n, h in elsewhere
        )
        out.append(f"Also importable from here: {refs}.\n")
    if own:
        lines = [ln for name in own for ln in _object_lines(modname, name, mod)]
        out.append(_rst_block(lines))
    return "\n".join(out)


def old_path_page(path: str, name: str) -> str:
    """``api/<old path>.md``: an old module path, which is the module ``name``."""
    return "\n".join(
        [
            f"# `{path}`\n",
            _rst_block([f".. py:module:: {path}", ""]),
            f"`{path}` is the old path of {{py:mod}}`{name}`: the module moved there when the "
            "package was split into its layers, and this path imports the same module object "
            "(its names, private ones included, and monkeypatching keep working). New code "
            f"imports `{name}`.\n",
        ]
    )


def _toml_default(text: str) -> str:
    """A default of :func:`~fiberrs.schema.reference_rows` (a Python ``repr``) as TOML:
    ``True`` -> ``true``, ``'auto'`` -> ``"auto"``; *required* or *not set* (``None``) in words."""
    import ast
    import math

    from fiberrs.toml_writer import toml_value

    if text == "required":
        return "*required*"
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        value = math.inf if text == "inf" else text
    return "*not set*" if value is None else f"`{toml_value(value)}`"


def toml_tables() -> str:
    """``toml_tables.md``: the case-file reference, one table per TOML table."""
    from fiberrs.schema import reference_rows

    out = []
    for table, rows in reference_rows().items():
        out.append(f"## `[{table}]`\n")
        out.append("| key | type | default | unit | allowed | description |")
        out.append("|---|---|---|---|---|---|")
        for r in rows:
            cells = [
                f"`{r.key}`",
                r.type,
                _toml_default(r.default),
                r.unit,
                r.range or "any",
                r.doc,
            ]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:  # unchanged files keep Sphinx's cache
        path.write_text(text)


def generate(app: Sphinx) -> None:
    gen = Path(app.srcdir) / "_generated"
    api = gen / "api"
    pages = {"fiberrs": top_level_page()}
    pages.update({m: module_page(m) for m in public_modules()})
    pages.update({path: old_path_page(path, name) for path, name in old_paths().items()})
    for stale in api.glob("*.md") if api.exists() else []:
        if stale.stem not in pages:
            stale.unlink()
    for name, text in pages.items():
        _write(api / f"{name}.md", text)
    _write(gen / "toml_tables.md", toml_tables())


def _output_name(example: Path) -> str | None:
    """The ``examples/output/<name>`` folder an example writes (its ``output_dir(args, name)``)."""
    m = re.search(r"output_dir\(args, \"([^\"]+)\"\)", example.read_text())
    return m.group(1) if m else None


def committed_figures(app: Sphinx, docname: str, source: list[str]) -> None:
    """``source-read``: append the committed full-run figures to every gallery page of an
    example that has them. A page whose example this build ran shows the figures of its
    reduced run (``--gallery``) first, then these, so that a reader sees the real result too;
    a page whose example was not run shows only these."""
    if not docname.startswith("gallery/") or docname == "gallery/index":
        return
    examples = Path(app.srcdir).parent / "examples"
    example = examples / (docname.removeprefix("gallery/") + ".py")
    name = _output_name(example) if example.exists() else None
    figures = sorted((examples / "output" / name).glob("*.png")) if name else []
    if not figures:
        return
    ran = "image-sg::" in source[0] or "image::" in source[0]
    full = (
        f"the figures of its full run (``python examples/{example.name}``), committed in "
        f"``examples/output/{name}/``. :doc:`../reproduction` compares them with the paper."
    )
    if ran:
        intro = (
            "The figures above are those of the example's reduced run (``--gallery``: fewer "
            "and shorter runs, so that the site builds in minutes). These are " + full
        )
    else:
        intro = "This build did not run the example; these are " + full
    lines = ["", ".. rubric:: Figures of the full run", "", intro, ""]
    for fig in figures:
        rel = Path("..", "..", "examples", "output", name, fig.name).as_posix()
        lines += [f".. image:: {rel}", f"   :alt: {fig.stem}", "   :width: 90%", ""]
    text = "\n".join(lines) + "\n"
    page = source[0]
    # right under the reduced run's figures and printed output (before the code listing), else
    # before the download links, else at the end
    cut = page.find("\n.. code-block:: Python", page.find("image-sg::")) if ran else -1
    if cut < 0:
        cut = page.find("\n.. _sphx_glr_download_")
    source[0] = page + text if cut < 0 else page[:cut] + text + page[cut:]


def _strip_annotated(text: str) -> str:
    """``Annotated[float, BeforeValidator(...), ...]`` -> ``float``, wherever it occurs: the
    parameter classes' fields carry pydantic validators in their annotations, which say nothing
    to a reader (the ranges are in the docstrings and :mod:`fiberrs.params`)."""
    for head in ("typing.Annotated[", "Annotated["):
        while head in text:
            start = text.index(head)
            i, depth, first_end = start + len(head), 1, None
            while i < len(text) and depth:
                c = text[i]
                if c in "[(":
                    depth += 1
                elif c in "])":
                    depth -= 1
                elif c == "," and depth == 1 and first_end is None:
                    first_end = i
                i += 1
            inner = text[start + len(head) : first_end if first_end is not None else i - 1]
            text = text[:start] + inner.strip() + text[i:]
    return re.sub(r"~(?=[A-Za-z_])", "", text)  # the short-name marker of the repr


#: ``TypeAliasForwardRef('ArrayLike')``: how Sphinx prints an alias of ``autodoc_type_aliases``
#: (``conf.py``) inside another type (``ArrayLike | None``, ``tuple[FloatArray, ...]``).
_ALIAS_REPR = re.compile(r"TypeAliasForwardRef\('([^']*)'\)")
#: ``ndarray[tuple[Any, ...], dtype[float64]]``: ``NDArray[float64]`` evaluated (an alias that
#: the module defined before autodoc could map it, e.g. inside a ``Callable``).
_NDARRAY = re.compile(
    r"~?(?:numpy\.)?ndarray\[tuple\[~?(?:typing\.)?Any, \.\.\.\], "
    r"~?(?:numpy\.)?dtype\[(~?[\w.]+)\]\]"
)


def clean_type(text: str) -> str:
    """A type as a reader wants it: ``Annotated[...]`` metadata stripped
    (:func:`_strip_annotated`), the aliases of ``autodoc_type_aliases`` by their names wherever
    they occur (:data:`_ALIAS_REPR`), an evaluated ``NDArray[X]`` as such (:data:`_NDARRAY`)."""
    text = _NDARRAY.sub(r"NDArray[\1]", _ALIAS_REPR.sub(r"\1", text))
    return _strip_annotated(text) if "Annotated[" in text else text


def clean_annotations(app: Sphinx, domain: str, objtype: str, contentnode: Any) -> None:
    """``object-description-transform``, before autodoc merges the type hints into the
    description: each recorded type and each attribute's annotation through
    :func:`clean_type`."""
    doc = getattr(app.env, "current_document", None)
    annotations = getattr(doc, "autodoc_annotations", None)
    if annotations is None:  # Sphinx 8
        annotations = app.env.temp_data.get("annotations", {})
    for hints in annotations.values():
        for key, value in hints.items():
            hints[key] = clean_type(value)
    from docutils import nodes
    from sphinx import addnodes

    signature = contentnode.parent[0] if len(contentnode.parent) else None
    if isinstance(signature, addnodes.desc_signature):  # an attribute's ``: type`` annotation
        for node in signature.findall(addnodes.desc_annotation):
            text = node.astext()
            if clean_type(text) != text:
                node.children = []
                node += nodes.Text(clean_type(text))


def core_defaults(
    app: Sphinx,
    what: str,
    name: str,
    obj: Any,
    options: Any,
    signature: str | None,
    ret: str | None,
) -> tuple[str | None, str | None] | None:
    """``autodoc-process-signature``: the Rust core's signatures show their defaults as ``...``
    (PyO3 cannot print a Rust constant); put in the values of ``fiberrs._core.defaults()``, the
    core's one copy of them."""
    if not signature or not re.search(r"=\s*(?:\.\.\.|Ellipsis)", signature):
        return None
    from fiberrs._core import defaults

    values = defaults()

    def value(m: re.Match[str]) -> str:
        key = m.group(1)
        return f"{key}={values[key]!r}" if key in values else m.group(0)

    return re.sub(r"(\w+)\s*=\s*(?:\.\.\.|Ellipsis)", value, signature), ret


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("autodoc-process-signature", core_defaults)
    app.connect("object-description-transform", clean_annotations, priority=400)
    app.connect("builder-inited", generate)
    app.connect("source-read", committed_figures)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
