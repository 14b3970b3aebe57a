"""``fiberrs.theory`` is :mod:`fiberrs.model.theory`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import theory as _module
from .model.theory import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
