"""``fiberrs.engines`` is :mod:`fiberrs.sweep.engines`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .sweep import engines as _module
from .sweep.engines import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
