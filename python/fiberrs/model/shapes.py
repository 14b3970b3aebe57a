"""Fiber shapes built from nothing but their bead count and radius: the straight chain, the
midpoint, and the default stretching modulus of a bending modulus (SPEC §2.1)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["midpoint", "straight_fiber", "stretching_from_bending"]


def midpoint(positions: FloatArray) -> FloatArray:
    """Fiber midpoint: the middle bead (odd ``N_F``) or the middle of the middle bond (even)."""
    n = positions.shape[0]
    if n % 2 == 1:
        return positions[n // 2].copy()
    return 0.5 * (positions[n // 2 - 1] + positions[n // 2])


def stretching_from_bending(bending_modulus: float, radius: float) -> float:
    """The default stretching modulus ``S = 4 B / a^2`` (``S = pi E a^2`` with
    ``B = pi E a^4 / 4``, SPEC §2.1)."""
    return 4.0 * bending_modulus / radius**2


def straight_fiber(n_beads: int, radius: float) -> FloatArray:
    """A straight horizontal chain of touching beads (spacing ``2a``) centred on the origin."""
    s = (np.arange(n_beads) - (n_beads - 1) / 2.0) * 2.0 * radius
    return np.column_stack([s, np.zeros(n_beads), np.zeros(n_beads)])
