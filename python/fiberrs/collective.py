"""``fiberrs.collective`` is :mod:`fiberrs.analysis.collective`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .analysis import collective as _module
from .analysis.collective import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
