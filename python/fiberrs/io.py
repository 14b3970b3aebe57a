"""``fiberrs.io`` is :mod:`fiberrs.run.runfile`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .run import runfile as _module
from .run.runfile import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
