"""The paper's validation events and the paper-like run (long: marked ``slow``).

Run with ``python -m pytest -m slow tests/python/test_paper_events.py``.

Each band is derived from the method, not drawn around the observed value:

- against the committed report outputs (``examples/output/fig2/fig2.csv``,
  ``examples/output/convergence/convergence.csv``), rerun with the same case, tolerances and
  frames: half a unit in the printed last digit plus the integration error at the default
  ``rtol = 1e-6``, bounded as stated in each test;
- against oracle-independent numbers: the free-fiber speed of SPEC §8.4 corrected by the
  obstacle's far field (``far_field_slowdown`` of ``test_spec_tables``);
- against the paper's statements to the precision it prints them (``V/V_perp ~ 1.2``: one decimal).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from fiberrs import Simulation, analysis, catalog
from fiberrs.simulation import DEFAULT_RTOL
from test_spec_tables import far_field_slowdown

pytestmark = pytest.mark.slow

OUTPUT = Path(__file__).resolve().parents[2] / "examples" / "output"

SET1 = catalog.case("set1-gliding")
#: Fig. 2 run of examples/fig2_validation.py: 12 T, one frame per 10 s of the experiment
#: (T = 57.5 s, SPEC §7).
SET1_T_END, SET1_FRAME = 12.0, 10.0 / 57.5
#: SPEC §8.4, N_F = 75, Be = 200: free equilibrium speed, stationary to 4 digits (2 units).
SET1_FREE_V, EQUILIBRIUM_ABS = 1.0720, 2e-4


def _half_ulp(printed: str) -> float:
    """Half a unit in the last printed digit (the CSVs print 6 significant digits)."""
    mantissa = printed.lower().split("e")[0]
    exponent = int(printed.lower().split("e")[1]) if "e" in printed.lower() else 0
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    return 0.5 * 10.0 ** (exponent - decimals)


def _csv_row(path: Path, **match: str) -> dict[str, str]:
    with path.open() as fh:
        rows = [r for r in csv.DictReader(fh) if all(r[k] == v for k, v in match.items())]
    assert len(rows) == 1, (path, match, len(rows))
    return rows[0]


def test_set1_gliding_event_features() -> None:
    """SPEC §8.7.1 (Set I, n_rings = 1): V > V_perp at the start, a minimum on contact, a maximum
    V/V_perp ~ 1.2 after release, then back towards the initial speed while drifting sideways.

    Bands:
    - initial speed (exact velocities, not frame differences): the free Be = 200 shape's
      1.0720 V_perp (SPEC §8.4) minus the obstacle's far-field slowdown at D_y = 1.75 L, to the
      far-field bound (``far_field_slowdown``) plus the table's 2e-4;
    - the four Fig. 2 numbers of the report (fig2.csv, n_rings = 1), from the same frames:
      half a unit in the last digit plus the integration error. BDF at ``rtol`` keeps the global
      position error below ``10 rtol |x|`` (|x| <= 2 L here); the speeds are second-order
      differences over the frame spacing ``dt = 0.174 T``, so the speed error is below
      ``2 * 10 rtol * 2 L / dt`` = 2.3e-4 L/T = 5.4e-4 V_perp;
    - the paper's maximum "~1.2": within half a unit of its one printed decimal, 1.2 +- 0.05.
    """
    sim = Simulation(SET1)
    u0 = sim.fiber_velocities(sim.initial_positions).mean(axis=0)
    slowdown, _, rel = far_field_slowdown(sim)
    v0_free = SET1_FREE_V * sim.v_perp
    assert abs(float(np.linalg.norm(u0)) - (v0_free - slowdown)) <= (
        EQUILIBRIUM_ABS * sim.v_perp + rel * slowdown
    )
    assert np.linalg.norm(u0) > sim.v_perp  # "starts at V > V_perp"

    n_frames = int(round(SET1_T_END / SET1_FRAME)) + 1
    res = sim.run(SET1_T_END, n_frames=n_frames)
    v = analysis.speed(res) / res.v_perp
    contact = analysis.contact_mask(res)
    assert contact.any() and not contact[-1]
    assert analysis.classify(res) == "glided"
    first = int(np.argmax(contact))
    last = len(contact) - 1 - int(np.argmax(contact[::-1]))
    got = {
        "V0/Vperp": float(v[0]),
        "Vmin/Vperp (contact)": float(v[contact].min()),
        "Vmax/Vperp (after first contact)": float(v[first:].max()),
        "Vend/Vperp": float(v[-1]),
    }
    row = _csv_row(OUTPUT / "fig2" / "fig2.csv", set="set1", n_rings="1")
    dt = res.times[1] - res.times[0]
    speed_err = 2.0 * 10.0 * DEFAULT_RTOL * 2.0 / dt / res.v_perp
    for key, value in got.items():
        assert abs(value - float(row[key])) <= _half_ulp(row[key]) + speed_err, (key, value)
    # The minimum is on contact, the maximum after release (SPEC §8.7.1).
    k_min, k_max = int(np.argmin(v)), first + int(np.argmax(v[first:]))
    assert first <= k_min <= last < k_max
    assert abs(v[k_max] - 1.2) <= 0.05
    # "Relaxes back to the initial speed": most of the post-release overshoot has decayed.
    assert abs(v[-1] - v[0]) < 0.1 * (v[k_max] - v[0])
    com = analysis.center_of_mass(res)
    assert com[-1, 0] > com[0, 0]  # drifts to the side it was released on (D_x > 0)


#: The paper-like base case of examples/convergence.py (Be = 100, xi = 1, K = 0).
PAPER_LIKE = catalog.case("paper-like")


@pytest.mark.parametrize(("ds_over_C", "alpha"), [(0.02, 4.0), (0.01, 2.0), (0.005, 1.0)])
def test_paper_like_run_glides_with_the_reported_shift(ds_over_C: float, alpha: float) -> None:
    """The paper-like run glides, leaves at theta(0) < pi/6 (Fig. 4) and its converged lateral
    shift is the report's (docs/reproduction.md, convergence study and Fig. 4) at each obstacle
    resolution (beads kept touching), rerun as examples/convergence.py does (120 T, 4 frames per
    T).

    Tolerance: half a unit in the CSV's last digit plus the integration error at rtol = 1e-6,
    bounded by the change of delta x (and theta0) from rtol = 1e-5 to 1e-8 in the same CSV (the
    error falls with rtol, so the rtol = 1e-5 deviation bounds the rtol = 1e-6 one). The
    obstacle-resolution error itself (0.8-0.9% per halving of Delta s/C) is what the three
    parametrised rows measure; they must reproduce it, not hide it in the tolerance.
    """
    case = PAPER_LIKE.replace(ds_over_C=ds_over_C, alpha=alpha)
    res = Simulation(case).run(120.0, n_frames=481)
    assert res.status == "completed"
    assert analysis.classify(res) == "glided"
    shift = analysis.lateral_shift(res, theta_tol=2e-3)
    assert shift.converged, f"theta reached only {shift.theta_stop:.5f} by 120 T"
    table = OUTPUT / "convergence" / "convergence.csv"
    row = _csv_row(table, base="paper-like", knob="ds_over_C", value=str(ds_over_C))
    loose = _csv_row(table, base="paper-like", knob="rtol", value="1e-05")
    tight = _csv_row(table, base="paper-like", knob="rtol", value="1e-08")
    for key, got in (("dx_over_L", shift.delta_x), ("theta0", shift.theta0)):
        integration = abs(float(loose[key]) - float(tight[key]))
        assert abs(got - float(row[key])) <= _half_ulp(row[key]) + integration, (key, got)
    assert shift.theta0 < math.pi / 6  # "the exit angle is typically theta < pi/6" (Fig. 4)
