"""Tests of fiberrs.theory against SPEC §6.4-6.5."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fiberrs.theory import (
    LI_K,
    LI_TIME_UNIT,
    LI_VELOCITY_UNIT,
    li2013_C,
    li2013_c0,
    li2013_lateral_shift,
    li2013_reorientation_rate,
    li2013_tail,
    li2013_tilt,
    li2013_trajectory,
    li2013_velocity,
    sbt_spheroid_v_parallel,
    sbt_spheroid_v_perp,
)
from scipy.integrate import solve_ivp

# SPEC §6.5 reference table: N_F, Be, theta0, c0, C, dx/L, T dln h/dt (printed precision kept)
LI_TABLE = """
127  10   0.38  8.6884  0.012952  39.939  0.010307
75   10   0.38  7.6350  0.012325  36.883  0.009808
127  100  0.38  8.6884  0.012952  3.9939  0.10307
127  200  0.38  8.6884  0.012952  1.9969  0.20614
75   200  pi/6  7.6350  0.012325  1.6218  0.19616
"""
ROWS = [line.split() for line in LI_TABLE.strip().splitlines()]


def _half_ulp(printed: str) -> float:
    """Half a unit in the last printed digit."""
    return 0.5 * 10.0 ** (-len(printed.split(".")[1]))


@pytest.mark.parametrize("row", ROWS, ids=[" ".join(r[:3]) for r in ROWS])
def test_li_reference_table(row: list[str]) -> None:
    n, be = int(row[0]), float(row[1])
    th0 = math.pi / 6 if row[2] == "pi/6" else float(row[2])
    c0 = li2013_c0(n)
    values = [c0, li2013_C(c0), li2013_lateral_shift(n, be, th0), li2013_reorientation_rate(n, be)]
    for v, printed in zip(values, row[3:], strict=True):
        assert abs(v - float(printed)) <= _half_ulp(printed), (v, printed)


def test_constants_and_threshold() -> None:
    assert LI_K == pytest.approx(-0.0395110, abs=5e-8)
    assert LI_TIME_UNIT == pytest.approx(8 * math.pi)
    assert LI_VELOCITY_UNIT * LI_TIME_UNIT == pytest.approx(1.0)
    # C > 0 iff c0 > 2.25777 iff epsilon < 0.19615 (SPEC §6.5)
    c_star = -LI_K * 400 / 7
    assert c_star == pytest.approx(2.25777, abs=5e-6)
    assert li2013_C(c_star * (1 + 1e-9)) > 0
    with pytest.raises(ValueError, match="epsilon"):
        li2013_C(c_star * (1 - 1e-9))
    eps_star = 1.0 / math.exp((c_star + 1) / 2)
    assert eps_star == pytest.approx(0.19615, abs=5e-6)
    with pytest.raises(ValueError, match="too large"):
        li2013_lateral_shift(1 / eps_star * 0.999, 10.0, 0.38)
    assert li2013_C(li2013_c0(1 / eps_star * 1.001)) > 0
    # c0 -> infinity limit 7/400
    assert li2013_C(1e12) == pytest.approx(7 / 400, rel=1e-10)


def test_input_validation() -> None:
    for bad in (0.0, -0.1, math.pi / 2 + 1e-9, float("nan")):
        with pytest.raises(ValueError, match="theta0"):
            li2013_lateral_shift(75, 10.0, bad)
    with pytest.raises(ValueError, match="Be"):
        li2013_reorientation_rate(75, 0.0)
    with pytest.raises(ValueError, match="n_beads"):
        li2013_c0(0.5)
    with pytest.raises(ValueError, match="drift_sign"):
        li2013_trajectory(75, 10.0, 0.38, [0.0], drift_sign=0.5)
    assert li2013_lateral_shift(75, 10.0, math.pi / 2) == 0.0


# SPEC §6.4 table: N_F, SBT spheroid 2 ln(L/a) + 1, Li c0
SBT_TABLE = [(20, 8.378, 4.991), (32, 9.318, 5.931), (64, 10.704, 7.318), (75, 11.021, 7.635),
             (91, 11.408, 8.022), (127, 12.075, 8.688), (318, 13.910, 10.524)]  # fmt: skip


@pytest.mark.parametrize(("n", "sbt", "c0"), SBT_TABLE)
def test_spheroid_sbt(n: int, sbt: float, c0: float) -> None:
    vp, va = sbt_spheroid_v_perp(n), sbt_spheroid_v_parallel(n)
    assert 8 * math.pi * vp == pytest.approx(sbt, abs=5e-4)
    assert li2013_c0(n) == pytest.approx(c0, abs=5e-4)
    # SPEC §6.4 identities in the paper's c0
    assert 8 * math.pi * vp == pytest.approx(li2013_c0(n) + 2 + 2 * math.log(2), rel=1e-14)
    assert 8 * math.pi * va == pytest.approx(2 * li2013_c0(n) + 4 * math.log(2), rel=1e-14)
    # classical drags F_perp = 4 pi eta L U / (ln(L/a) + 1/2) with F = W L = 1, eta = L = 1
    assert vp == pytest.approx((math.log(2 * n) + 0.5) / (4 * math.pi), rel=1e-14)
    assert va == pytest.approx((math.log(2 * n) - 0.5) / (2 * math.pi), rel=1e-14)


@pytest.mark.parametrize(("n", "be", "th0"), [(75, 10.0, 0.38), (127, 200.0, 1.0), (32, 50.0, 0.1)])
def test_trajectory_matches_integrated_velocity(n: int, be: float, th0: float) -> None:
    """Integrate U(theta) and theta' = C Be sin(2 theta) / (8 pi T) and compare (SPEC §6.5)."""
    c0 = li2013_c0(n)
    C = li2013_C(c0)
    rate = li2013_reorientation_rate(n, be)
    t_end = 12.0 / rate  # h grows by e^12: theta within 1e-5 of pi/2 at the end
    t = np.linspace(0.0, t_end, 301)

    def rhs(_t: float, z: np.ndarray) -> list[float]:
        ux, uy = li2013_velocity(n, z[2])
        return [float(ux), float(uy), C * be * math.sin(2 * z[2]) / LI_TIME_UNIT]

    sol = solve_ivp(rhs, (0.0, t_end), [0.1, -0.2, th0], t_eval=t, rtol=1e-11, atol=1e-12)
    traj = li2013_trajectory(n, be, th0, t, x0=0.1, y0=-0.2)
    scale = max(1.0, float(np.max(np.abs(sol.y[:2]))))
    np.testing.assert_allclose(traj.theta, sol.y[2], atol=1e-8)
    np.testing.assert_allclose(traj.x, sol.y[0], atol=1e-8 * scale)
    np.testing.assert_allclose(traj.y, sol.y[1], atol=1e-8 * scale)
    # the drift at t -> infinity is the closed-form shift; the rest is the SPEC §6.6 tail
    shift = li2013_lateral_shift(n, be, th0)
    remaining = math.pi / 2 - float(traj.theta[-1])
    assert float(traj.x[-1]) - 0.1 + li2013_tail(n, be, remaining) == pytest.approx(
        shift, rel=1e-12
    )
    far = li2013_trajectory(n, be, th0, [50.0 / rate])
    assert float(far.x[0]) == pytest.approx(shift, rel=1e-12)
    # lateral speed is the numerical derivative of x (second-order central difference)
    h = 1e-3 / rate
    tm = np.array([0.3, 1.0, 3.0]) / rate
    dxdt = (li2013_trajectory(n, be, th0, tm + h).x - li2013_trajectory(n, be, th0, tm - h).x) / (
        2 * h
    )
    np.testing.assert_allclose(dxdt, li2013_velocity(n, li2013_tilt(n, be, th0, tm))[0], rtol=1e-6)


def test_time_unit_is_8_pi_T() -> None:
    """tan(theta) grows by e^{2 C Be} per Li time unit 8 pi T (SPEC A8): e^{C Be t / (4 pi T)}."""
    n, be, th0 = 75, 10.0, 0.38
    C = li2013_C(li2013_c0(n))
    th = li2013_tilt(n, be, th0, [0.0, LI_TIME_UNIT, 1.0])
    assert math.tan(th[0]) == pytest.approx(math.tan(th0), rel=1e-14)
    assert math.tan(th[1]) == pytest.approx(math.tan(th0) * math.exp(2 * C * be), rel=1e-12)
    assert math.tan(th[2]) == pytest.approx(math.tan(th0) * math.exp(C * be / (4 * math.pi)))
    assert math.log(math.tan(th[2]) / math.tan(th0)) == pytest.approx(
        li2013_reorientation_rate(n, be), rel=1e-12
    )


def test_drift_direction_and_sign() -> None:
    t = np.linspace(0.0, 30.0, 7)
    plus = li2013_trajectory(75, 100.0, 0.5, t)
    minus = li2013_trajectory(75, 100.0, 0.5, t, drift_sign=-1)
    assert np.all(np.diff(plus.x) > 0) and np.all(np.diff(plus.y) < 0)
    np.testing.assert_allclose(minus.x, -plus.x)
    np.testing.assert_allclose(minus.y, plus.y)
    # broadside (theta = pi/2) settling speed c0 / (8 pi) in L/T, no lateral drift
    ux, uy = li2013_velocity(75, math.pi / 2)
    assert float(ux) == pytest.approx(0.0, abs=1e-15)
    assert float(uy) == pytest.approx(-li2013_c0(75) / (8 * math.pi))
    # vertical: twice faster (2 c0), no drift
    assert float(li2013_velocity(75, 0.0)[1]) == pytest.approx(-2 * li2013_c0(75) / (8 * math.pi))
