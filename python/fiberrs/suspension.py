"""``fiberrs.suspension`` is :mod:`fiberrs.model.suspension`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import suspension as _module
from .model.suspension import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
