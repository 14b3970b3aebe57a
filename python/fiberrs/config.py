"""``fiberrs.config`` is :mod:`fiberrs.casefile.config`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .casefile import config as _module
from .casefile.config import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
