"""``fiberrs.plotting`` is :mod:`fiberrs.viz.plotting`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .viz import plotting as _module
from .viz.plotting import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
