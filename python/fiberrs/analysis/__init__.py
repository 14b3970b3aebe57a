"""Observables of a result (per fiber: :mod:`fiberrs.analysis.observables`, the module that
was ``fiberrs.analysis``; every name is offered here too) and collective statistics of
suspensions (:mod:`fiberrs.analysis.collective`, also ``fiberrs.collective``). The analysis
layer imports the model layer only."""

from typing import Any

from . import observables as _observables
from .observables import *  # noqa: F403
from .observables import __all__ as __all__


def __getattr__(name: str) -> Any:
    """The module-level names of :mod:`fiberrs.analysis.observables` not in ``__all__`` (as
    the old module offered them)."""
    try:
        return getattr(_observables, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
