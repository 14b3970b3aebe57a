"""``fiberrs.progress`` is :mod:`fiberrs.run.progress`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .run import progress as _module
from .run.progress import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
