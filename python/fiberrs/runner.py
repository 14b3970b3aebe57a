"""``fiberrs.runner`` is :mod:`fiberrs.run.runner`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .run import runner as _module
from .run.runner import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
