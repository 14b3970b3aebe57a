"""The installed package's version (``fiberrs.__version__``), read once on first use."""

from __future__ import annotations

import functools


@functools.cache
def package_version() -> str:
    """The version of the installed distribution, or the extension's own for a source tree."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fiberrs")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        from ._core import __version__

        return str(__version__)
