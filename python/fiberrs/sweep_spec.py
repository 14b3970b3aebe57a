"""``fiberrs.sweep_spec`` is :mod:`fiberrs.sweep.spec`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .sweep import spec as _module
from .sweep.spec import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
