"""Small cases shared by the tests."""

from __future__ import annotations

#: A quick valid Case (keyword arguments): 16 beads falling onto a coarse circle; runs in well
#: under a second.
FAST = {
    "n_beads": 16,
    "Be": 50.0,
    "xi": 2.0,
    "alpha": 2.0,
    "ds_over_C": 0.05,
    "Dy_over_L": 1.2,
    "initial_shape": "straight",
}

#: A small free fiber released straight at the origin (8 beads, a = 1/16 L), no obstacle.
FREE = {
    "n_beads": 8,
    "Be": 50.0,
    "with_obstacle": False,
    "initial_shape": "straight",
    "Dx_over_L": 0.0,
    "Dy_over_L": 0.0,
}
