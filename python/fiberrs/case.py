"""``fiberrs.case`` is :mod:`fiberrs.model.case`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import case as _module
from .model.case import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
