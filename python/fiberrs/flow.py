"""``fiberrs.flow`` is :mod:`fiberrs.model.flow`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import flow as _module
from .model.flow import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
