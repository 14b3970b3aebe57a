"""``fiberrs.params`` is :mod:`fiberrs.model.params`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .model import params as _module
from .model.params import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
