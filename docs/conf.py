"""Sphinx configuration of the fiberrs documentation site.

Built by ``bash scripts/docs.sh`` from the *installed* package (``import fiberrs`` must resolve
to the wheel in ``.venv``, not to ``python/`` in the source tree): the API reference, the CLI
reference and the TOML reference are generated from the code, and the gallery runs the examples'
``--quick`` modes. ``-D plot_gallery=0`` builds the site without running them.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import fiberrs
from sphinx.errors import ConfigError

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))

# The reference must describe what users install: refuse the source tree's python/ unless asked
# for (FIBERRS_DOCS_FROM_SOURCE=1, for editing docstrings with a development install).
_SOURCE = DOCS.parent / "python"
if _SOURCE in Path(fiberrs.__file__).resolve().parents and not os.environ.get(
    "FIBERRS_DOCS_FROM_SOURCE"
):
    raise ConfigError(
        f"fiberrs is imported from the source tree ({fiberrs.__file__}), not the installed "
        "wheel: build with `bash scripts/docs.sh` (or set FIBERRS_DOCS_FROM_SOURCE=1)"
    )

project = "fiberrs"
author = "the fiberrs developers"
copyright = "2026, the fiberrs developers"
release = fiberrs.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx_click",
    "sphinx_gallery.gen_gallery",
    "fiberrs_docs",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "_generated/toml_tables.md",
    "gallery/*.ipynb",
    "gallery/*.py",
    "gallery/*.zip",
]
templates_path: list[str] = []
nitpicky = False

# MyST: the Markdown pages (README-style reports written before the site) use $...$ math,
# heading anchors for links such as sweeps.md#engines, and definition-style tables.
myst_enable_extensions = ["dollarmath", "amsmath", "deflist", "colon_fence", "attrs_inline"]
myst_heading_anchors = 3
mathjax3_config = {"tex": {"macros": {"bm": ["\\boldsymbol{#1}", 1]}}}

# autodoc: docstrings are reStructuredText with Google/numpy-style sections (napoleon).
autodoc_default_options = {
    "members": True,
    "undoc-members": False,
    "show-inheritance": True,
    "member-order": "bysource",
}
autodoc_typehints = "description"
autodoc_typehints_format = "short"
# numpy's ArrayLike is a union of seven private protocols (_Buffer | _SupportsArray[...] |
# _NestedSequence[...] | ...); the package's annotations are postponed (strings), so autodoc can
# print them by the names the code uses. Where such an alias is nested in another type, Sphinx
# prints it as TypeAliasForwardRef('...'): fiberrs_docs.clean_type puts the name back.
autodoc_type_aliases = {
    "ArrayLike": "ArrayLike",
    "FloatArray": "NDArray[float64]",
    "BoolArray": "NDArray[bool]",
    "CellLike": "CellLike",
}
autoclass_content = "both"
autosummary_generate = False
napoleon_google_docstring = True
napoleon_numpy_docstring = True
napoleon_use_ivar = True

# The gallery: the examples of examples/ in their --gallery mode (the smallest version that
# draws the figure: under a minute each on 2 cores but fig8_sorting's ~100 s;
# docs/development.md gives the measured times), their figures picked up from the folder they
# write (docs/_ext/gallery_hooks.py). NOT_RUN names examples the build leaves out (their pages
# show the committed full-run figures); today every example is run.
NOT_RUN = ()
sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "gallery",
    "filename_pattern": r"/(?!_" + "".join("|" + n for n in NOT_RUN) + r")[a-z0-9_]+\.py$",
    "ignore_pattern": r"(^|/)_[a-z]+\.py$",
    "reset_argv": "gallery_hooks.reset_argv",
    "image_scrapers": ("gallery_hooks.output_figures",),
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "line_numbers": False,
    "capture_repr": (),
    "min_reported_time": 1,
    "show_memory": False,
}

html_theme = "pydata_sphinx_theme"
html_title = f"fiberrs {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_static_path: list[str] = []
html_show_sourcelink = False
smartquotes = False
# Pages without sub-pages need no section navigation.
html_sidebars = {"index": [], "getting-started": []}
