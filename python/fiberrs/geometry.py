"""``fiberrs.geometry`` is :mod:`fiberrs.model.geometry`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import geometry as _module
from .model.geometry import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
