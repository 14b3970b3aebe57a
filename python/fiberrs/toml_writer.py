"""``fiberrs.toml_writer`` is :mod:`fiberrs.casefile.toml_writer`: moved there, this path stays
importable as the same module object (its private names and monkeypatching keep
working)."""

import sys

from .casefile import toml_writer as _module
from .casefile.toml_writer import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
