"""``python -m fiberrs``: the command-line interface."""

from .cli import main

main()
