"""``fiberrs.rigid`` is :mod:`fiberrs.model.rigid`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import rigid as _module
from .model.rigid import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
