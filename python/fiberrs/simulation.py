"""``fiberrs.simulation`` is :mod:`fiberrs.run.simulation`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .run import simulation as _module
from .run.simulation import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
