"""``fiberrs.schema`` is :mod:`fiberrs.casefile.schema`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .casefile import schema as _module
from .casefile.schema import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
