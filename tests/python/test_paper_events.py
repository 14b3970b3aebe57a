"""The paper's validation events and the paper-like run (long: marked ``slow``).

Run with ``bash scripts/test.sh -m slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from fiberrs import Case, Simulation, analysis

pytestmark = pytest.mark.slow


SET1 = Case(
    n_beads=75, Be=200, xi=7.71, alpha=0.61, ds_over_C=0.02, K=0, Dx_over_L=0.25, Dy_over_L=1.75
)


def test_set1_gliding_event_features() -> None:
    """SPEC §8.7.1: V > V_perp at start, a minimum on contact, a maximum V/V_perp ~ 1.2 after
    release, then back to the initial speed while drifting sideways."""
    res = Simulation(SET1).run(14.0, n_frames=281)
    v = analysis.speed(res) / res.v_perp
    # The free Be = 200 equilibrium shape settles at 1.0720 V_perp (SPEC §8.4, N_F = 75); the
    # obstacle 1.75 L below slows it slightly.
    assert 1.05 < v[0] < 1.072
    contact = analysis.contact_mask(res)
    assert contact.any() and not contact[-1]
    first, last = np.argmax(contact), len(contact) - 1 - np.argmax(contact[::-1])
    k_min = int(np.argmin(v))
    assert first <= k_min <= last and v[k_min] < 0.8
    after = v[last:]
    # Paper: ~1.2 (Fig. 2c). The bead model here gives 1.16 at n_rings = 1; accept 1.1-1.3.
    assert 1.1 < after.max() < 1.3
    assert v[-1] == pytest.approx(v[0], abs=0.02)
    assert analysis.classify(res) == "glided"
    assert analysis.center_of_mass(res)[-1, 0] > analysis.center_of_mass(res)[0, 0]


def test_paper_like_run_glides_with_a_positive_shift() -> None:
    case = Case(n_beads=64, Be=100, xi=1, K=0, alpha=2, ds_over_C=0.01, Dx_over_L=0.05, Dy_over_L=5)
    res = Simulation(case).run(60.0, n_frames=241)
    assert res.status == "completed"
    assert analysis.classify(res) == "glided"
    shift = analysis.lateral_shift(res, theta_tol=2e-3)
    # Fig. 3c/4 scale: O(1) shifts for Be = 100, xi = 1.
    assert 0.5 < shift.delta_x < 20
    assert shift.theta0 < np.pi / 6  # "the exit angle is typically theta < pi/6" (Fig. 4)
