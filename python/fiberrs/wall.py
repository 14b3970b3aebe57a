"""``fiberrs.wall`` is :mod:`fiberrs.model.wall`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import wall as _module
from .model.wall import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
