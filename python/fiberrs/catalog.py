"""``fiberrs.catalog`` is :mod:`fiberrs.casefile.catalog`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .casefile import catalog as _module
from .casefile.catalog import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
