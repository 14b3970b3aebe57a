"""Observables of a result (per fiber: :mod:`fiberrs.analysis.observables`, the module that
was ``fiberrs.analysis``; every name is offered here too), collective statistics of
suspensions (:mod:`fiberrs.analysis.collective`, also ``fiberrs.collective``) and the analysis
of runs in a periodic cell (:mod:`fiberrs.analysis.periodic`: cells and rows passed, the DLD
mode, mean velocities, wrapping; its names are offered here too) and events located between
frames (:mod:`fiberrs.analysis.events`: speed extremes and contact edges on an interpolant of
the frames and the Rust velocities; its names are offered here too) and statistics over
ensembles of stochastic runs (:mod:`fiberrs.analysis.ensemble`: probabilities, survival curves
of censored times and means, each with its confidence interval; its names are offered here
too). The analysis layer imports the model layer only."""

from typing import Any

from . import ensemble as _ensemble
from . import events as _events
from . import observables as _observables
from . import periodic as _periodic
from .ensemble import *  # noqa: F403
from .events import *  # noqa: F403
from .observables import *  # noqa: F403
from .periodic import *  # noqa: F403

__all__ = _observables.__all__ + _periodic.__all__ + _events.__all__ + _ensemble.__all__


def __getattr__(name: str) -> Any:
    """The module-level names of :mod:`fiberrs.analysis.observables` not in ``__all__`` (as
    the old module offered them)."""
    try:
        return getattr(_observables, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
