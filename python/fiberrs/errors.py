"""``fiberrs.errors`` is :mod:`fiberrs.model.errors`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import errors as _module
from .model.errors import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
