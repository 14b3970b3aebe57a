"""Parameter sweeps (the sweep layer): what a sweep runs (:mod:`fiberrs.sweep.spec`), the
store and a worker's task (:mod:`fiberrs.sweep.store`), the engines
(:mod:`fiberrs.sweep.engines`) and the user API and result tables
(:mod:`fiberrs.sweep.sweeps`, the module that was ``fiberrs.sweep``; every name is offered
here too). It imports every layer below it: run, plotting, analysis, case file, model."""

from typing import Any

from . import sweeps as _sweeps
from .sweeps import *  # noqa: F403
from .sweeps import __all__ as __all__


def __getattr__(name: str) -> Any:
    """The module-level names of :mod:`fiberrs.sweep.sweeps` not in ``__all__`` (as the old
    module offered them)."""
    try:
        return getattr(_sweeps, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
