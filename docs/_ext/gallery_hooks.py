"""sphinx-gallery hooks: run each example in its ``--gallery`` mode and show the figures it writes.

The examples are command-line programs (``python examples/NAME.py [--gallery | --quick] [--out
DIR]``) that save their figures and tables into an output folder rather than leaving matplotlib
figures open, so the gallery gives each one ``--gallery --out docs/_build/gallery-output/NAME``
(the smallest version that draws the figure: about a minute on 2 cores) and takes as its figures
the PNG files that appear in that folder.

The examples' caches (the equilibrium shapes, ``deep_obstacle``'s runs) go to
``docs/_build/gallery-cache`` (:data:`CACHE`, set as ``$FIBERRS_CACHE_DIR`` when this module is
imported), which ``scripts/docs.sh`` empties before each build: every build runs the examples
from scratch, as a fresh clone does, not from the caches of earlier runs in ``examples/output``.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from typing import Any

OUTPUT = Path(__file__).resolve().parents[1] / "_build" / "gallery-output"
#: The examples' cache folder during the build.
CACHE = OUTPUT.parent / "gallery-cache"
os.environ["FIBERRS_CACHE_DIR"] = str(CACHE)


def output_folder(src_file: str | Path) -> Path:
    """Where the example ``src_file`` writes its figures and tables during the build."""
    return OUTPUT / Path(src_file).stem


def reset_argv(gallery_conf: dict[str, Any], script_vars: dict[str, Any]) -> list[str]:
    """The example's command line: its gallery mode, writing into :func:`output_folder`."""
    out = output_folder(script_vars["src_file"])
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    return ["--gallery", "--out", str(out)]


class OutputFigures:
    """Image scraper: the PNG files the example wrote into its output folder, in name order,
    copied to the places sphinx-gallery reserves for the example's images; then every pyplot
    figure still open is closed."""

    def __repr__(self) -> str:  # sphinx-gallery compares scrapers by repr between builds
        return "OutputFigures"

    def __call__(self, block: Any, block_vars: dict[str, Any], gallery_conf: dict[str, Any]) -> str:
        from sphinx_gallery.scrapers import figure_rst

        out = output_folder(block_vars["src_file"])
        shown = block_vars.setdefault("fiberrs_shown", set())
        images = []
        for png in sorted(out.glob("*.png")):
            if png.name in shown:
                continue
            shown.add(png.name)
            dest = Path(next(block_vars["image_path_iterator"]))
            shutil.copyfile(png, dest)
            images.append(str(dest))
        # The examples run one after the other in this process and save their figures to files
        # without closing them; close them here, as sphinx-gallery's matplotlib scraper does, so
        # that pyplot does not pile them up (and warn) over the gallery's examples.
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:
            plt.close("all")
        return figure_rst(images, gallery_conf["src_dir"])


#: The scraper instance ``conf.py`` names (sphinx-gallery wants an instance, given by name).
output_figures = OutputFigures()
