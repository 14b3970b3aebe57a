"""A fiber settling onto a floor (SPEC §11.2): it comes to rest on the floor with no bead
through it, lying flat, and a mirror-symmetric start stays mirror-symmetric."""

from __future__ import annotations

import numpy as np
from fiberrs import Simulation, Wall, analysis, catalog


def test_fiber_comes_to_rest_on_the_floor_mirror_symmetric() -> None:
    # Set I fiber parameters at N_F = 21 (Be = 200), no obstacle, equilibrium shape (symmetric
    # about x = 0), released with its midpoint 0.5 L above the floor y = -0.5 L.
    case = catalog.case("set1-gliding").replace(
        n_beads=21, with_obstacle=False, Dx_over_L=0.0, Dy_over_L=0.0
    )
    case = case.replace(wall=Wall(point=(0.0, -0.5, 0.0), normal=(0.0, 1.0, 0.0)))
    sim = Simulation(case)
    res = sim.run(15.0, n_frames=31)
    a = case.fiber_radius
    heights = res.positions[:, :, 1] + 0.5
    # No bead through the floor at any frame: bead centres stay above the contact law's
    # maximum (breach ratio) and, at rest, between the surface contact h = a and the cutoff.
    assert heights.min() / a > sim.system.breach_ratio
    last = res.positions[-1]
    h_last = last[:, 1] + 0.5
    assert np.all(h_last > a) and np.all(h_last < case.cutoff_factor * a)
    # At rest: the free fiber settles at ~V_perp; on the floor every bead's speed is below a
    # millionth of it (the approach to rest is exponential in time).
    u = np.abs(np.asarray(sim.system.velocities(last)))
    assert u.max() < 1e-6 * case.v_perp
    # Lying flat: uniform weight on a uniform support leaves no sag; width = rigid (N-1)/N.
    sag, width = analysis.sag_and_width(res, -1)
    assert abs(sag) < 1e-6
    assert abs(width - (case.n_beads - 1) / case.n_beads) < 1e-6
    # Mirror symmetry about x = 0: the rhs is equivariant, so only round-off breaks it (the
    # bound is 1e4 ulps of the coordinates, far below the solver's atol).
    assert np.abs(last[:, 1] - last[::-1, 1]).max() < 1e-12
    assert np.abs(last[:, 0] + last[::-1, 0]).max() < 1e-12
