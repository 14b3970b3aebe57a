"""``fiberrs.movie`` is :mod:`fiberrs.viz.movie`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .viz import movie as _module
from .viz.movie import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
