"""Tests of fiberrs.analysis.events: speed extremes and contact edges located between frames.

An analytic trajectory checks the located values against their exact ones within the cubic
Hermite remainder, and a real run checks that the located minimum of the settling speed and
the located contact edges do not move, within those estimates, when the frame count doubles.
"""

from __future__ import annotations

import doctest
import math
from types import SimpleNamespace

import numpy as np
import pytest
from cases import FAST
from fiberrs import Case, Simulation, analysis
from fiberrs.analysis import events

# ---------------------------------------------------------------------------------------------
# An analytic trajectory: two beads with v(r) = (1, sin(x - 1), 0), from x = 0
# ---------------------------------------------------------------------------------------------

#: The band of heights y in which the fake "obstacle" touches a bead.
BAND = (0.3, 0.9)


class _AnalyticSystem:
    """``velocities`` and ``obstacle_contacts`` of the field ``v = (1, sin(x - 1), 0)``: each
    bead follows ``x = t``, ``y = y0 + cos 1 - cos(t - 1)``, so ``U_cm = (1, sin(t - 1), 0)``
    and ``V = sqrt(1 + sin^2(t - 1))`` (a minimum 1 at t = 1, a maximum sqrt 2 at 1 + pi/2).
    A bead is "in contact" while ``BAND[0] < y < BAND[1]``."""

    def velocities(self, positions: np.ndarray) -> np.ndarray:
        p = np.asarray(positions, dtype=float)
        return np.stack([np.ones(p.shape[0]), np.sin(p[:, 0] - 1.0), np.zeros(p.shape[0])], 1)

    def obstacle_contacts(self, positions: np.ndarray) -> np.ndarray:
        y = np.asarray(positions, dtype=float)[..., 1]
        return (y > BAND[0]) & (y < BAND[1])


def analytic_result(n_frames: int, t_end: float = 4.0) -> SimpleNamespace:
    """Frames of the analytic trajectory (two beads at x = y = 0, z = 0 and 0.01)."""
    t = np.linspace(0.0, t_end, n_frames)
    y = math.cos(1.0) - np.cos(t - 1.0)
    pos = np.zeros((n_frames, 2, 3))
    pos[:, :, 0] = t[:, None]
    pos[:, :, 1] = y[:, None]
    pos[:, 1, 2] = 0.01
    return SimpleNamespace(
        times=t,
        positions=pos,
        obstacle_positions=np.zeros((0, 3)),
        obstacle_radii=np.zeros(0),
        v_perp=1.0,
        fiber_radius=0.01,
        system=_AnalyticSystem(),
    )


def crossing(height: float) -> float:
    """When ``y = cos 1 - cos(t - 1)`` rises through ``height`` (t > 1)."""
    return 1.0 + math.acos(math.cos(1.0) - height)


def test_speed_extremes_of_an_analytic_trajectory() -> None:
    """The located minimum and maximum of V equal the exact ones within the cubic Hermite
    remainder h^4/384 max|U''''| (= h^4/384 here: U_y = sin); the frames alone miss them by
    O(h^2)."""
    res = analytic_result(21)  # h = 0.2
    h = 0.2
    bound = h**4 / 384.0
    ext = analysis.speed_extremes(res)
    assert ext.minimum.value == pytest.approx(1.0, abs=bound)
    # At the minimum U_y = sin(t - 1) crosses 0 with slope 1: the time is off by <= the
    # value's error of U_y over that slope.
    assert ext.minimum.time == pytest.approx(1.0, abs=bound)
    assert ext.maximum.value == pytest.approx(math.sqrt(2.0), abs=bound)
    # At the maximum U_y' = cos(t - 1) crosses 0 with slope -1: the time is off by <= the
    # cubic Hermite remainder of the derivative, h^3/(72 sqrt 3) max|d^4 U/dt^4|.
    assert ext.maximum.time == pytest.approx(1.0 + math.pi / 2, abs=h**3 / (72 * math.sqrt(3)))
    # The frames alone: V at the nearest frame to 1 + pi/2 is off by O(h^2).
    v_frames = np.sqrt(1.0 + np.sin(res.times - 1.0) ** 2)
    assert math.sqrt(2.0) - v_frames.max() > 10 * bound
    # The error estimates are of the remainder's size, not zero.
    assert 0.0 < ext.maximum.error < 10 * bound
    # A window: the minimum over [2, 3] is at its left end (V grows from there to the max at
    # 2.57, then falls to sqrt(1 + sin^2 2) at t = 3, larger than sqrt(1 + sin^2 1) at t = 2).
    late = analysis.speed_extremes(res, t_min=2.0, t_max=3.0).minimum
    assert late.time == pytest.approx(2.0, abs=1e-12)
    assert late.value == pytest.approx(math.sqrt(1.0 + math.sin(1.0) ** 2), abs=bound)


def test_contact_edges_of_an_analytic_trajectory() -> None:
    """The located edges of the band contact equal the exact crossings within the remainder of
    the free side's cubic extrapolated over one frame interval, max|y''''| (2h)^2 h^2 / 24 =
    h^4/6, divided by the crossing speed y' = sin(t - 1)."""
    for n, h in ((21, 0.2), (41, 0.1)):
        res = analytic_result(n)
        start, end = crossing(BAND[0]), crossing(BAND[1])
        (t0, t1), *rest = analysis.located_contact_intervals(res)
        assert not rest
        tol0 = h**4 / 6.0 / math.sin(start - 1.0)
        tol1 = h**4 / 6.0 / math.sin(end - 1.0)
        assert t0 == pytest.approx(start, abs=tol0)
        assert t1 == pytest.approx(end, abs=tol1)
        assert analysis.located_first_contact_time(res) == t0
        assert analysis.located_leave_time(res) == t1
        # the frame-based edges are the contact frames: within one frame spacing, outside the
        # located ones
        (f0, f1) = analysis.contact_intervals(res)[0]
        assert f0 - h < t0 <= f0 and f1 <= t1 < f1 + h


def test_arguments_are_checked() -> None:
    res = analytic_result(11)
    with pytest.raises(ValueError, match="window"):
        analysis.speed_extremes(res, t_min=5.0)
    with pytest.raises(ValueError, match="fd_displacement"):
        analysis.center_of_mass_motion(res, fd_displacement=0.0)
    with pytest.raises(ValueError, match="time_tol"):
        analysis.located_contact_intervals(res, time_tol=-1.0)
    one = analytic_result(1)
    with pytest.raises(ValueError, match="two frames"):
        analysis.speed_extremes(one)


# ---------------------------------------------------------------------------------------------
# A real run: the located minimum does not move when the frame count doubles
# ---------------------------------------------------------------------------------------------

#: The doctests' small gliding case (cases.FAST released at D_x = 0.3 L; 0.1 s a run).
CASE = Case(**{**FAST, "Dx_over_L": 0.3})


@pytest.fixture(scope="module")
def runs() -> dict[int, object]:
    """The same run with 97, 193 and 385 frames over 12 T (scipy's BDF: its steps do not
    depend on the frames, which are read off its interpolant)."""
    return {n: Simulation(CASE).run(t_end=12.0, n_frames=n) for n in (97, 193, 385)}


def test_located_minimum_does_not_move_when_the_frames_double(runs: dict) -> None:
    """The minimum of V in contact moves, per doubling of the frame count, by no more than the
    two runs' interpolation-error estimates (h^4/384 |U''''|) and the integrator's steps are
    the same in all three runs, so nothing else may move it; the estimate itself falls by
    8-11 per doubling here (16 for a resolved fourth derivative), to 2.5e-6 V_perp at 385
    frames (h = T/32). The frame-sampled minimum of analysis.speed moves far more."""
    assert len({r.stats.n_steps for r in runs.values()}) == 1
    located = {}
    for n, res in runs.items():
        t_c = analysis.located_first_contact_time(res)
        located[n] = analysis.speed_extremes(res, t_min=t_c).minimum
    v_perp = runs[97].v_perp
    for n, m in ((97, 193), (193, 385)):
        a, b = located[n], located[m]
        assert abs(a.value - b.value) <= a.error + b.error
    # the estimate converges faster than the frame-sampled minimum's O(h^2) (order 4 expected)
    assert located[97].error > 4 * located[193].error > 16 * located[385].error
    assert located[385].error < 1e-5 * v_perp
    # the frame-sampled minimum (finite differences at frames in contact)
    sampled = {}
    for n, res in runs.items():
        v, c = analysis.speed(res), analysis.contact_mask(res)
        sampled[n] = float(v[c].min())
    assert abs(sampled[97] - sampled[193]) > 10 * abs(located[97].value - located[193].value)


def test_located_contact_edges_do_not_move_when_the_frames_double(runs: dict) -> None:
    """The first contact and the leave time move between 193 and 385 frames by less than the
    integrator's position tolerance (rtol |r| + atol, |r| <= 2 L here) over the approach
    speed; the frame-based times move by a frame spacing's order."""
    first = {n: analysis.located_first_contact_time(r) for n, r in runs.items()}
    leave = {n: analysis.located_leave_time(r) for n, r in runs.items()}
    res = runs[385]
    speed_at_contact = float(
        np.linalg.norm(analysis.center_of_mass_motion(res).velocity, axis=1)[
            int(np.searchsorted(res.times, first[385]))
        ]
    )
    tol = (1e-6 * 2.0 + 1e-8) / speed_at_contact
    assert abs(first[193] - first[385]) < tol
    assert abs(leave[193] - leave[385]) < tol
    for n, r in runs.items():
        f0 = analysis.first_contact_time(r)
        h = float(r.times[1] - r.times[0])
        assert f0 - h < first[n] <= f0


def test_docstring_examples() -> None:
    """The module's examples run (a 16-bead fiber, a fraction of a second each)."""
    result = doctest.testmod(events, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
