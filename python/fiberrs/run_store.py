"""``fiberrs.run_store`` is :mod:`fiberrs.sweep.store`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .sweep import store as _module
from .sweep.store import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
