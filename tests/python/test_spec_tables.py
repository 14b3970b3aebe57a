"""The [computed] table of SPEC §8.5 (free tilted fiber against Li et al. 2013) and the
far-obstacle limit of SPEC §8.6 (a fiber far from the obstacle settles like the free fiber of
SPEC §8.4).

Units: lengths in ``L``, times in ``T = L eta / W``, forces in ``F^G = W L``
(``eta = W = L = 1``), angles in rad (tilt ``theta`` from the vertical, ``pi/2`` = horizontal),
as in :class:`fiberrs.Case`.
"""

from __future__ import annotations

import math

import fiberrs
import numpy as np
import pytest
from fiberrs import Case, Simulation, analysis, rigid_settling_speed
from fiberrs.case import straight_fiber
from fiberrs.theory import li2013_C, li2013_c0, li2013_lateral_shift, li2013_reorientation_rate

# ----------------------------------------------------------------------------------------------
# SPEC §8.5: free tilted fiber against the Li theory
# ----------------------------------------------------------------------------------------------

#: SPEC §8.5 stop criterion: theta_mid = pi/2 - THETA_TOL.
THETA_TOL = 2e-3
#: SPEC §8.5 window of the C_eff fit, 0.6 < theta < 1.2 (rad).
FIT_WINDOW = (0.6, 1.2)
#: Frames per run; the fit window then holds >= 25 frames and the last frame spacing is
#: ~0.02 rad in theta before the stop (both only enter through interpolation, see below).
N_FRAMES = 401

# N_F, Be, theta0, bead dx/L, Li dx/L (paper c0), bead C_eff, Li C (printed precision kept)
TILT_TABLE = """
32   10   0.38  19.15  32.58  0.01460  0.01084
75   10   0.38  23.72  36.88  0.01602  0.01232
75   10   1.00  11.35  17.68  0.01602  0.01232
75   100  0.38  2.367  3.688  0.01598  0.01232
127  10   0.38  26.92  39.94  0.01646  0.01295
"""
TILT_ROWS = [line.split() for line in TILT_TABLE.strip().splitlines()]

#: Relative allowance for the BDF integration error of delta x at the default rtol = 1e-6: the
#: local error control bounds the global relative error by about rtol per e-fold of
#: h = tan(theta), and the runs cover ln(tan(pi/2 - 2e-3) / tan(0.38)) ~ 7 e-folds, so ~1e-5.
#: (Check: rtol = 1e-8 moves delta x by < 1.1e-6 relative on the 32/10, 75/100 and 127/10 rows.)
DX_INTEGRATION_RTOL = 1e-5


def _half_ulp(printed: str) -> float:
    """Half a unit in the last printed digit: the rounding error of a printed reference value."""
    return 0.5 * 10.0 ** (-len(printed.split(".")[1]))


def _tilted_release(n: int, be: float, theta0: float) -> fiberrs.Result:
    """A straight fiber released at tilt ``theta0`` with no obstacle, run until it is beyond
    ``pi/2 - THETA_TOL`` (the run length is the time Li's slower reorientation, SPEC §6.5, needs;
    the bead fiber turns ~30% faster, so it gets there well before the end)."""
    s = straight_fiber(n, 0.5 / n)[:, 0]
    shape = np.column_stack([s * math.sin(theta0), -s * math.cos(theta0), np.zeros(n)])
    case = Case(n_beads=n, Be=be, with_obstacle=False, initial_shape=shape, Dy_over_L=0.0)
    e_folds = math.log(math.tan(math.pi / 2 - THETA_TOL) / math.tan(theta0))
    return Simulation(case).run(e_folds / li2013_reorientation_rate(n, be), n_frames=N_FRAMES)


def _free_shift(res: fiberrs.Result) -> float:
    """``|x_cm(t*) - x_cm(0)|`` with ``theta_mid(t*) = pi/2 - THETA_TOL`` (SPEC §8.5, no tail).

    ``t*`` lies between two frames; x_cm is interpolated linearly in theta there. Near
    ``theta = pi/2`` both ``dx_cm/dt`` and ``dtheta/dt`` are linear in ``pi/2 - theta`` (SPEC §6.6),
    so ``x_cm(theta)`` is linear to O(pi/2 - theta) and the interpolation error is of order
    ``(frame spacing in theta)^2 |d^2x/dtheta^2| / 8 ~ 1e-5 L``, negligible against the table's
    rounding (>= 5e-4).
    """
    theta = analysis.tilt_angle(res)
    x = analysis.center_of_mass(res)[:, 0]
    above = np.flatnonzero(theta > math.pi / 2 - THETA_TOL)
    assert above.size, f"theta reached only {theta.max():.5f} by t = {res.times[-1]:.1f} T"
    k = int(above[0])
    f = (math.pi / 2 - THETA_TOL - theta[k - 1]) / (theta[k] - theta[k - 1])
    return abs(float(x[k - 1] + f * (x[k] - x[k - 1]) - x[0]))


def _c_eff(res: fiberrs.Result, be: float) -> float:
    """SPEC §8.5 ``C_eff``: least-squares slope of ``ln tan theta`` against ``t`` over the fit
    window, divided by ``2 Be / (8 pi T)``.

    To make the fit independent of where the frames fall, the window's ends ``t(0.6)``,
    ``t(1.2)`` (or ``t = 0`` when ``theta0`` is inside the window) are interpolated and
    ``ln tan theta`` is resampled linearly at 400 equally spaced times between them. The linear
    interpolation error is ``dt^2/8 |d^2 ln h/dt^2|`` with ``dt`` the frame spacing; ``ln h`` is
    linear in ``t`` up to the shape's slow relaxation, so this is < 1e-7 relative.
    """
    t, theta = res.times, analysis.tilt_angle(res)
    lo, hi = FIT_WINDOW
    stop = int(np.flatnonzero(theta > hi)[0]) + 1
    t_lo = float(np.interp(lo, theta[:stop], t[:stop])) if theta[0] < lo else 0.0
    t_hi = float(np.interp(hi, theta[:stop], t[:stop]))
    grid = np.linspace(t_lo, t_hi, 400)
    slope = np.polyfit(grid, np.log(np.tan(np.interp(grid, t, theta))), 1)[0]
    return float(slope) * 8.0 * math.pi / (2.0 * be)


@pytest.mark.parametrize("row", TILT_ROWS, ids=[" ".join(r[:3]) for r in TILT_ROWS])
def test_free_tilted_fiber_against_li(row: list[str]) -> None:
    """SPEC §8.5 [computed] table: bead shift and reorientation rate of a free tilted fiber.

    Tolerances. The bead columns are regression targets of an independent implementation of the
    same model, printed to 4 significant digits: each is allowed half a unit in its last digit
    (rounding) plus this implementation's numerical error. For ``delta x`` that error is the BDF
    integration error, ``DX_INTEGRATION_RTOL`` relative, plus the stop-point interpolation
    (``_free_shift``, ~1e-5 L); for ``C_eff`` the fit is resampled (``_c_eff``) so only the
    rounding remains. The Li columns are closed-form (SPEC §6.5): half a unit in the last digit.
    """
    n, be, th0 = int(row[0]), float(row[1]), float(row[2])
    bead_dx, li_dx, bead_c, li_c = row[3:]
    res = _tilted_release(n, be, th0)
    assert res.status == "completed"
    dx = _free_shift(res)
    assert abs(dx - float(bead_dx)) <= _half_ulp(bead_dx) + DX_INTEGRATION_RTOL * dx, dx
    c_eff = _c_eff(res, be)
    assert abs(c_eff - float(bead_c)) <= _half_ulp(bead_c), c_eff
    assert abs(li2013_lateral_shift(n, be, th0) - float(li_dx)) <= _half_ulp(li_dx)
    assert abs(li2013_C(li2013_c0(n)) - float(li_c)) <= _half_ulp(li_c)


@pytest.mark.parametrize("row", TILT_ROWS, ids=[" ".join(r[:3]) for r in TILT_ROWS])
def test_li_shortfall_is_drift_coefficient_times_reorientation(row: list[str]) -> None:
    """The report's explanation of the Li shortfall (docs/reproduction.md, Fig. 3b; SPEC §8.5).

    Li's shift is ``c0 beta0 / (2 C Be)`` (SPEC §6.5): a lateral-drift coefficient ``c0`` (in
    ``W/(8 pi eta)``) over a reorientation rate ``C``. For the quasi-rigid bead fiber the same
    closed form holds with the rigid bead rod's drift coefficient
    ``D = 8 pi eta (V_par - V_perp) / W`` (SPEC §6.4, §8.3: a rod at tilt theta drifts at
    ``(V_par - V_perp) sin(2 theta) / 2``) and the fitted ``C_eff``:
    ``delta x_bead = D beta0 / (2 C_eff Be)``. So ``delta x_bead / delta x_Li =
    (D / c0) (C / C_eff)`` (0.84 x 0.77 = 0.64 at N_F = 75), which is the whole shortfall.

    Tolerance: the closed form neglects the fiber's bending, whose relative size in the weak
    flexibility theory is the end-minus-mean deflection ``|Delta| Be / c0`` with
    ``Delta = -7/2400`` (SPEC §6.5; 0.4% at Be = 10, 3.8% at Be = 100 for N_F = 75). The bending
    changes the mobility at first order in that deflection, so the relative error is bounded by it.
    """
    n, be, th0 = int(row[0]), float(row[1]), float(row[2])
    res = _tilted_release(n, be, th0)
    c0 = li2013_c0(n)
    drift = (
        8.0 * math.pi * (rigid_settling_speed(n, orientation="parallel") - rigid_settling_speed(n))
    )
    predicted = drift * (math.pi / 2 - th0) / (2.0 * _c_eff(res, be) * be)
    assert _free_shift(res) == pytest.approx(predicted, rel=7.0 / 2400.0 * be / c0)
    if n == 75:
        # SPEC §8.5: the drift coefficient 6.39 against Li's c0 (7.635, SPEC §6.4 table).
        assert drift == pytest.approx(6.39, abs=5e-3)
        assert c0 == pytest.approx(7.635, abs=5e-4)


# ----------------------------------------------------------------------------------------------
# SPEC §8.6: a far obstacle reduces to SPEC §8.4
# ----------------------------------------------------------------------------------------------

# SPEC §8.4 rows used (N_F, Be, V/V_perp, sag/L, width/L) with the obstacle of a paper case:
# the Figs. 3-8 obstacle (xi = 1, alpha = 2, Delta s/C = 0.01) and Set I's (xi = 7.71,
# alpha = 0.61, Delta s/C = 0.02).
FAR_CASES = [
    ((64, 200.0, 1.0779, 0.2057, 0.8726), {"xi": 1.0, "alpha": 2.0, "ds_over_C": 0.01}),
    ((75, 200.0, 1.0720, 0.1975, 0.8846), {"xi": 7.71, "alpha": 0.61, "ds_over_C": 0.02}),
]
#: SPEC §8.4 values are stationary to 4 digits: two units in the last digit.
EQUILIBRIUM_ABS = 2e-4


def far_field_slowdown(sim: Simulation) -> tuple[float, float, float]:
    """Far-field slowdown of the fiber by the fixed obstacle and its relative error bound.

    Returns ``(slowdown, d, rel)``, ``d`` the height of the fiber's centre of mass above the
    obstacle centre, all at the initial positions. The Schur complement ``M_FO M_OO^-1 M_OF``
    (SPEC §4.1) expanded in ``1/d``:

    - The fiber's bead forces ``F_j`` (weight ``F^G`` in all, plus elastic forces summing to zero)
      make a Stokeslet flow ``-2 F^G / (8 pi eta d)`` along gravity at the obstacle
      (``(I + r r)/(8 pi eta r)`` with ``r`` along ``g``), corrected at first order by the force
      dipole ``D_kl = sum_j F_jk (r_j - r_cm)_l``: the gradient of the Oseen tensor along ``y``
      has ``d_x G_yx = 1/(8 pi eta d^2)`` and ``d_y G_yy = -2/(8 pi eta d^2)``, giving the factor
      ``1 - (D_xx - 2 D_yy) / (2 F^G d)``.
    - Holding the obstacle still takes ``R_O`` times that flow, with ``R_O = g^T (sum_ij
      (M_OO^-1)_ij) g`` its rigid translational resistance (RPY); the obstacle is up-down
      symmetric, so its own first-order term vanishes.
    - That force's Stokeslet, averaged over the fiber beads (the centre-of-mass velocity weighs
      them equally, so no first-order term about ``r_cm``), slows the fiber by
      ``A / d^2 (1 - (D_xx - 2 D_yy)/(2 F^G d))`` with ``A = R_O F^G / (16 pi^2 eta^2)``.

    Error: the second-order terms of the two Stokeslet expansions are at most ``l^2/d^2`` per leg
    and body, i.e. ``2 (l_F^2 + l_O^2)/d^2`` relative, with ``l`` the largest bead distance from
    each body's centre (RPY's finite-size terms are ``O(a^2/d^2)``, far smaller); ``rel`` takes
    1.5 times that to cover the third-order terms (``(l/d)^3 <= 1e-3`` for ``d >= 5 L``).
    """
    fiber = sim.initial_positions
    obs, radii = sim.obstacle_positions, sim.obstacle_radii
    n_o = obs.shape[0]
    mobility = np.asarray(fiberrs.rpy_matrix(obs, radii))
    resistance = np.linalg.inv(mobility).reshape(n_o, 3, n_o, 3).sum(axis=(0, 2))[1, 1]
    # Hydrodynamic shielding: the ring's drag is below the sum of its beads' Stokes drags.
    assert 0.0 < resistance < 6.0 * math.pi * float(radii.sum())
    forces = np.asarray(sim.system.forces(fiber)["total"])
    weight = -float(forces[:, 1].sum())
    offsets = fiber - fiber.mean(axis=0)
    dipole = forces.T @ offsets
    centre = obs.mean(axis=0)
    d = float(fiber[:, 1].mean() - centre[1])
    first_order = 1.0 - (dipole[0, 0] - 2.0 * dipole[1, 1]) / (2.0 * weight * d)
    l_f = float(np.linalg.norm(offsets, axis=1).max())
    l_o = float(np.linalg.norm(obs - centre, axis=1).max())
    slowdown = resistance * weight / (16.0 * math.pi**2 * d**2) * first_order
    return slowdown, d, 3.0 * (l_f**2 + l_o**2) / d**2


@pytest.mark.parametrize(("row", "obstacle"), FAR_CASES, ids=["paper obstacle", "Set I obstacle"])
def test_far_obstacle_reduces_to_free_settling(
    row: tuple[int, float, float, float, float], obstacle: dict[str, float]
) -> None:
    """SPEC §8.6: with the obstacle far below (D_y -> infinity) the fiber settles as in SPEC §8.4.

    The equilibrium shape released at D_y = 5, 10, 20, 40 L above the obstacle: its settling
    speed differs from the free one by the far-field slowdown of :func:`far_field_slowdown`
    (~1/d^2), to the bound stated there, and so reaches the SPEC §8.4 value (``EQUILIBRIUM_ABS``)
    as 1/d^2; it does not drift sideways (U-shape, released on the axis). A short run at
    D_y = 20 L keeps the §8.4 sag and width.
    """
    n, be, v_ratio, sag, width = row
    shape = fiberrs.equilibrium_shape(n, be)
    free = Simulation(
        Case(n_beads=n, Be=be, with_obstacle=False, initial_shape=shape, Dy_over_L=0.0)
    )
    u_free = free.fiber_velocities(free.initial_positions).mean(axis=0)
    assert np.linalg.norm(u_free) / free.v_perp == pytest.approx(v_ratio, abs=EQUILIBRIUM_ABS)
    for dy in (5.0, 10.0, 20.0, 40.0):
        case = Case(n_beads=n, Be=be, K=0.0, Dx_over_L=0.0, Dy_over_L=dy, initial_shape=shape)
        sim = Simulation(case.replace(**obstacle))
        u = sim.fiber_velocities(sim.initial_positions).mean(axis=0)
        slowdown, d, rel = far_field_slowdown(sim)
        assert u[1] - u_free[1] == pytest.approx(slowdown, rel=rel), (dy, d)
        assert abs(u[0]) < 1e-10
        v = np.linalg.norm(u) / sim.v_perp
        assert abs(v - v_ratio) <= EQUILIBRIUM_ABS + slowdown * (1 + rel) / sim.v_perp
    sim = Simulation(Case(n_beads=n, Be=be, Dx_over_L=0.0, Dy_over_L=20.0, **obstacle))
    res = sim.run(4.0, n_frames=5)
    assert not analysis.contact_mask(res).any()
    got = analysis.sag_and_width(res, -1)
    assert got.sag == pytest.approx(sag, abs=EQUILIBRIUM_ABS)
    assert got.width == pytest.approx(width, abs=EQUILIBRIUM_ABS)
