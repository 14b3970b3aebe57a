"""The packages fiberrs imports on first use, in one place: the optional ones, with the extra
that installs each (``pip install 'fiberrs[EXTRA]'``): matplotlib (``plot``), imageio-ffmpeg and
Pillow (``movie``), dask/distributed, pandas, pyarrow and xarray (``sweep``); and h5py, a
required dependency that is slow to import (about 0.1 s), as :data:`h5py`, a module that imports
the real one on its first attribute access (so that ``fiberrs.sweep`` and the run layer load
without it until a run file is read or written).

Every other import in fiberrs is at the top of its module; a module that needs an optional
package calls :func:`import_optional` where it uses it, so that ``import fiberrs`` and the
modules that do not plot or sweep work without them. A missing package raises
:class:`MissingDependencyError` (an ``ImportError``) naming the extra; the command line prints
it as one line.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

__all__ = ["EXTRAS", "MissingDependencyError", "h5py", "import_optional"]

#: The extra of ``pyproject.toml`` that installs each optional top-level package.
EXTRAS: dict[str, str] = {
    "matplotlib": "plot",
    "imageio_ffmpeg": "movie",
    "PIL": "movie",
    "dask": "sweep",
    "distributed": "sweep",
    "pandas": "sweep",
    "pyarrow": "sweep",
    "xarray": "sweep",
}


#: Required packages imported on first use (:func:`lazy_module`).
LAZY_REQUIRED = ("h5py",)


class MissingDependencyError(ImportError):
    """An optional package is not installed; the message names the extra that installs it."""


def import_optional(module: str) -> ModuleType:
    """The module ``module`` (e.g. ``"pandas"``, ``"matplotlib.collections"``) of one of the
    optional packages of :data:`EXTRAS`, imported now.

    Raises
    ------
    MissingDependencyError
        The package is not installed: ``"pandas is not installed: pip install
        'fiberrs[sweep]'"``. An ``ImportError`` raised inside an installed package propagates
        unchanged.
    ValueError
        ``module`` is not one of the optional packages (a programming error).
    """
    top = module.partition(".")[0]
    if top not in EXTRAS and top not in LAZY_REQUIRED:
        raise ValueError(f"module: must be one of the optional packages {sorted(EXTRAS)}")
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name is None or exc.name.partition(".")[0] != top:
            raise
        how = f"pip install 'fiberrs[{EXTRAS[top]}]'" if top in EXTRAS else "pip install fiberrs"
        raise MissingDependencyError(f"{top} is not installed: {how}") from exc


class _LazyModule(ModuleType):
    """A stand-in for a module that imports it (:func:`import_optional`) on the first attribute
    access and then forwards every attribute to it."""

    def __getattr__(self, attr: str) -> Any:
        real = import_optional(self.__name__)
        return getattr(real, attr)


def lazy_module(name: str) -> ModuleType:
    """The module ``name`` (one of :data:`LAZY_REQUIRED` or :data:`EXTRAS`), imported on its
    first attribute access."""
    return _LazyModule(name)


#: h5py, imported on first use (run files: :mod:`fiberrs.run.runfile`).
h5py = lazy_module("h5py")
