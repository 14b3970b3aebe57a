"""The documentation site (issue 16): every public name has a docstring, the site builds with
Sphinx warnings as errors, and its internal links resolve.

The build without the gallery's examples (about a minute) is in the default suite; the whole
build, which runs the examples' quick modes, is marked ``slow``. Both build a copy of ``docs/``
and ``examples/`` in a temporary folder, so the source tree is not written to.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path

import fiberrs
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "scripts"))

from check_links import broken_links  # noqa: E402


def module_paths() -> dict[str, str]:
    """``{path: module name}`` of every public module path of the package (the layer
    subpackages and their modules; an old path such as ``fiberrs.io`` maps to the module it
    is, ``fiberrs.run.runfile``)."""
    out = {}
    for info in pkgutil.walk_packages(fiberrs.__path__, "fiberrs."):
        if not any(part.startswith("_") for part in info.name.split(".")[1:]):
            out[info.name] = importlib.import_module(info.name).__name__
    return out


def public_modules() -> list[str]:
    """``fiberrs`` and its public modules, each once (not the old paths)."""
    return ["fiberrs"] + sorted(path for path, name in module_paths().items() if path == name)


def public_objects() -> list[tuple[str, object]]:
    """``(qualified name, object)`` of every public class, function, method and property: the
    names in each public module's ``__all__`` (or, without one, the classes and functions it
    defines), and the public members of each such class."""
    out: list[tuple[str, object]] = []
    for modname in public_modules():
        mod = importlib.import_module(modname)
        out.append((modname, mod))
        names = getattr(mod, "__all__", None)
        if names is None:
            names = [
                n
                for n, v in vars(mod).items()
                if n[0] != "_"
                and (inspect.isclass(v) or inspect.isfunction(v))
                and v.__module__ == modname
            ]
        for name in names:
            obj = getattr(mod, name)
            if inspect.ismodule(obj) or not (inspect.isclass(obj) or callable(obj)):
                continue
            out.append((f"{modname}.{name}", obj))
            if inspect.isclass(obj):
                for member, value in vars(obj).items():
                    if member[0] == "_":
                        continue
                    if isinstance(value, property) or callable(getattr(obj, member)):
                        out.append((f"{modname}.{name}.{member}", getattr(obj, member)))
    return out


def test_every_public_name_has_a_docstring() -> None:
    objs = public_objects()
    assert len(objs) > 400, len(objs)  # the walk reaches the classes' members
    missing = [name for name, obj in objs if not (inspect.getdoc(obj) or "").strip()]
    assert not missing, "no docstring: " + ", ".join(missing)


def test_the_walk_sees_the_rust_core_and_a_missing_docstring(monkeypatch) -> None:
    names = {name for name, _ in public_objects()}
    assert {"fiberrs.System", "fiberrs.System.rhs", "fiberrs.Simulation.run"} <= names

    def undocumented() -> None:
        pass

    monkeypatch.setattr(fiberrs.analysis, "undocumented", undocumented, raising=False)
    monkeypatch.setattr(fiberrs.analysis, "__all__", [*fiberrs.analysis.__all__, "undocumented"])
    found = [n for n, o in public_objects() if not (inspect.getdoc(o) or "").strip()]
    assert found == ["fiberrs.analysis.undocumented"]


def test_link_checker_reports_missing_pages_and_anchors(tmp_path: Path) -> None:
    (tmp_path / "index.html").write_text(
        '<a href="a.html#here">ok</a> <a href="a.html#gone">anchor</a> <a href="b.html">page</a>'
        ' <a href="#top">self</a> <img src="img/x.png"> <a href="https://example.org">ext</a>'
        ' <h1 id="top">t</h1> <a href="../outside.html">out</a>'
    )
    (tmp_path / "a.html").write_text('<h2 id="here">h</h2>')
    problems, checked = broken_links(tmp_path)
    assert checked == 6
    assert sorted(p.split(" (")[1] for p in problems) == [
        "no anchor #gone)",
        "no such file)",
        "no such file)",
        "outside the site)",
    ]


def build_site(tmp_path: Path, gallery: bool) -> Path:
    """Build a copy of the site (``docs/`` and ``examples/``) into ``tmp_path/html``."""
    for folder in ("docs", "examples"):
        shutil.copytree(
            REPO / folder,
            tmp_path / folder,
            ignore=shutil.ignore_patterns("_build", "_generated", "gallery", ".cache", "*-quick"),
        )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if (REPO / "python") in Path(fiberrs.__file__).resolve().parents:
        env["FIBERRS_DOCS_FROM_SOURCE"] = "1"  # a development install (CI tests the wheel)
    html = tmp_path / "html"
    cmd = [sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html"]
    cmd += ["-D", f"plot_gallery={int(gallery)}", str(tmp_path / "docs"), str(html)]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-8000:]
    problems, checked = broken_links(html)
    assert not problems, problems
    assert checked > 1000
    return html


def test_site_builds_without_warnings_and_its_links_resolve(tmp_path: Path) -> None:
    html = build_site(tmp_path, gallery=False)
    pages = {p.relative_to(html).as_posix() for p in html.rglob("*.html")}
    for page in (
        "index.html",
        "getting-started.html",
        "guide.html",
        "sweeps.html",
        "reproduction.html",
        "reference/toml.html",
        "reference/cli.html",
        "reference/spec.html",
        "_generated/api/fiberrs.html",
        "_generated/api/fiberrs.analysis.html",
        "gallery/index.html",
        "gallery/fig2_validation.html",
    ):
        assert page in pages, page
    # every module has its page, every old path one that names its module; the reference
    # tables come from the parameter model
    for mod in public_modules()[1:]:
        assert f"_generated/api/{mod}.html" in pages, mod
    old = {path: name for path, name in module_paths().items() if path != name}
    assert "fiberrs.io" in old
    for path, name in old.items():
        assert f"_generated/api/{path}.html" in pages, path
        assert f'href="{name}.html' in (html / "_generated" / "api" / f"{path}.html").read_text()
    toml = (html / "reference" / "toml.html").read_text()
    for p in (fiberrs.params.BE, fiberrs.params.JACOBIAN_P):
        assert f'<code class="docutils literal notranslate"><span class="pre">{p.name}' in toml
    api = (html / "_generated" / "api" / "fiberrs.html").read_text()
    assert 'id="fiberrs.Simulation.run"' in api and 'id="fiberrs.Case"' in api
    assert "Other" not in [h.split(" (")[0] for h in api.split("<h2>")[1:]]  # all grouped
    # a function moved into a layer is documented at its new home
    home = html / "_generated" / "api" / "fiberrs.analysis.observables.html"
    assert 'id="fiberrs.analysis.observables.classify"' in home.read_text()
    cli = (html / "reference" / "cli.html").read_text()
    assert "--resume" in cli and "--integrator" in cli
    # without the gallery run, every example page shows its committed full-run figures
    fig5 = (html / "gallery" / "fig5_phase.html").read_text()
    assert "Figures of the full run" in fig5 and "fig5.png" in fig5
    assert "This build did not run the example" in fig5
    # array parameters read ArrayLike (and arrays NDArray[...]), not numpy's expansion of them
    api_pages = sorted((html / "_generated" / "api").glob("*.html"))
    leaks = {
        page.name: [text for text in TYPE_EXPANSIONS if text in page.read_text()]
        for page in api_pages
    }
    assert not any(leaks.values()), leaks
    top = (html / "_generated" / "api" / "fiberrs.html").read_text()
    assert top.count("ArrayLike") > 20


#: How numpy's array aliases read once expanded: ``numpy.typing.ArrayLike`` is
#: ``_Buffer | _SupportsArray[dtype[Any]] | _NestedSequence[...] | complex | bytes | str``,
#: ``NDArray[float64]`` is ``ndarray[tuple[Any, ...], dtype[float64]]``; ``TypeAliasForwardRef``
#: is Sphinx's repr of an ``autodoc_type_aliases`` entry nested in another type.
TYPE_EXPANSIONS = (
    "_SupportsArray",
    "_NestedSequence",
    "_Buffer",
    "TypeAliasForwardRef",
    "ndarray[",
)


def test_type_cleaning_of_the_docs_extension() -> None:
    """The extension's type cleaning (docs/_ext/fiberrs_docs.py), on the strings Sphinx records."""
    sys.path.insert(0, str(REPO / "docs" / "_ext"))
    from fiberrs_docs import clean_type

    assert clean_type("TypeAliasForwardRef('ArrayLike') | None") == "ArrayLike | None"
    nd = "~numpy.ndarray[tuple[~typing.Any, ...], ~numpy.dtype[~numpy.float64]]"
    assert (
        clean_type(f"Callable[[int, {nd}], None]")
        == "Callable[[int, NDArray[~numpy.float64]], None]"
    )
    assert clean_type("Annotated[float, Gt(0)] | None") == "float | None"


def test_spec_page_is_the_project_spec() -> None:
    spec = REPO.parent / "shared" / "SPEC.md"
    if not spec.exists():
        pytest.skip("the project's shared/SPEC.md is not beside this checkout")
    page = (REPO / "docs" / "reference" / "spec.md").read_text()
    body = "\n".join(spec.read_text().splitlines()[1:])
    assert page.rstrip().endswith(body.rstrip())


@pytest.mark.slow
def test_site_builds_with_the_gallery_run(tmp_path: Path) -> None:
    html = build_site(tmp_path, gallery=True)
    conf = ast.parse((REPO / "docs" / "conf.py").read_text())
    (NOT_RUN,) = [
        ast.literal_eval(node.value)
        for node in conf.body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "NOT_RUN"
    ]

    examples = sorted(p.stem for p in (REPO / "examples").glob("[a-z]*.py"))
    for name in examples:
        page = (html / "gallery" / f"{name}.html").read_text()
        if name in NOT_RUN:
            assert "Figures of the full run" in page, name
        else:  # run by this build: its own (reduced) figures, then the committed full-run ones
            assert "sphx-glr-single-img" in page or "sphx-glr-multi-img" in page, name
            if committed(name):
                assert "Figures of the full run" in page, name
                assert "reduced run" in page, name
            # the printed output carries no library warnings (the sweep engines' dask scheduler
            # takes an ephemeral port: no note that 8787 is taken)
            for warning in ("Warning:", "Ignoring fixed", "warnings.warn"):
                assert warning not in page, (name, warning)


def committed(example: str) -> bool:
    """Whether ``examples/output/`` holds full-run figures of ``example`` (the folder its
    ``output_dir(args, NAME)`` names)."""
    sys.path.insert(0, str(REPO / "docs" / "_ext"))
    from fiberrs_docs import _output_name

    name = _output_name(REPO / "examples" / f"{example}.py")
    return bool(name and list((REPO / "examples" / "output" / name).glob("*.png")))
