"""Tests of fiberrs.analysis on synthetic, analytically known results (SPEC §3.3, §6.6, §8.4)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from fiberrs.analysis import (
    center_of_mass,
    center_of_mass_velocity,
    classify,
    contact_intervals,
    contact_mask,
    fiber_slice,
    first_contact_time,
    friction_totals,
    lateral_shift,
    leave_frame,
    leave_time,
    n_fibers,
    residence_time,
    sag_and_width,
    speed,
    summary,
    tangential_repulsion,
    tilt_angle,
    tilt_from_positions,
)
from fiberrs.errors import ConfigError
from fiberrs.theory import li2013_C, li2013_c0, li2013_lateral_shift, li2013_trajectory
from hypothesis import given, settings
from hypothesis import strategies as st
from support import FakeResult

F_R = 4.0  # repulsion strength in units of the fiber weight F^G (SPEC §3.1, A4)


def reference_repulsion(
    fiber: np.ndarray, a: float, obs: np.ndarray, obs_r: np.ndarray, cutoff: float = 1.1
) -> np.ndarray:
    """Brute-force numpy SPEC §3.1 repulsion on fiber beads from obstacle beads, units of F^G.

    F_i = F_R / sigma (q/Q)^4 d, d = r_i - r_j, q = R_c^2 - r^2, Q = R_c^2 - sigma^2, r < R_c.
    """
    out = np.zeros_like(fiber)
    if obs.shape[0] == 0:
        return out
    d = fiber[:, None, :] - obs[None, :, :]
    r2 = np.sum(d * d, axis=2)
    sigma = a + obs_r[None, :]
    rc2 = (cutoff * sigma) ** 2
    q = rc2 - r2
    Q = rc2 - sigma**2
    w = np.where(r2 < rc2, F_R / sigma * (q / Q) ** 4, 0.0)
    return np.sum(w[:, :, None] * d, axis=1)


def rod(center: np.ndarray, theta: float, n: int) -> np.ndarray:
    """Straight touching-bead rod (spacing 2a = 1/n) with tangent (sin, -cos): bead 0 upper-left."""
    s = (np.arange(n) - (n - 1) / 2) / n
    t = np.array([math.sin(theta), -math.cos(theta), 0.0])
    return np.asarray(center, dtype=float)[None, :] + s[:, None] * t[None, :]


def test_reference_repulsion_sanity() -> None:
    a, ao = 0.02, 0.03
    sigma = a + ao
    fib = np.array([[sigma, 0.0, 0.0], [0.0, 1.1 * sigma, 0.0], [0.0, -1.05 * sigma, 0.0]])
    f = reference_repulsion(fib, a, np.zeros((1, 3)), np.array([ao]))
    assert np.linalg.norm(f[0]) == pytest.approx(F_R, rel=1e-14)  # exactly F_R at contact
    assert np.all(f[1] == 0.0)  # zero at R_c
    assert f[2, 1] < 0.0  # pushes away from the obstacle


# ---------------------------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------------------------


def _moving_rod(times: np.ndarray, path: np.ndarray, n: int = 11) -> FakeResult:
    pos = np.stack([rod(p, math.pi / 2, n) for p in path])
    return FakeResult(times, pos, np.zeros((0, 3)), np.zeros(0), 1 / (2 * n))


def test_center_of_mass_velocity_exact_for_quadratics() -> None:
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 3.0, 40))
    coeff = np.array([[0.1, -0.5, 0.0], [0.3, 0.2, 0.0], [-0.05, 0.07, 0.0]])
    path = coeff[0] + t[:, None] * coeff[1] + t[:, None] ** 2 * coeff[2]
    res = _moving_rod(t, path)
    np.testing.assert_allclose(center_of_mass(res), path, atol=1e-14)
    exact = coeff[1] + 2 * t[:, None] * coeff[2]
    # second-order differences (central and one-sided) are exact for quadratics
    np.testing.assert_allclose(center_of_mass_velocity(res), exact, atol=1e-10)
    np.testing.assert_allclose(speed(res), np.linalg.norm(exact, axis=1), atol=1e-10)


def test_center_of_mass_velocity_second_order() -> None:
    errs = []
    for m in (40, 80, 160):
        base = np.linspace(0.0, 2.0, m)
        t = base + 0.3 * (base[1] - base[0]) * np.sin(7 * base)  # non-uniform, increasing
        path = np.column_stack([np.sin(t), np.cos(2 * t), np.zeros_like(t)])
        res = _moving_rod(t, path)
        exact = np.column_stack([np.cos(t), -2 * np.sin(2 * t), np.zeros_like(t)])
        errs.append(np.max(np.abs(center_of_mass_velocity(res) - exact)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 3.0) and np.all(ratios < 5.5), ratios  # ~4 per halving


@pytest.mark.parametrize("n", [31, 30])
def test_tilt_straight_rod(n: int) -> None:
    for phi in np.linspace(0.0, math.pi, 13):
        theta = float(tilt_from_positions(rod(np.zeros(3), float(phi), n)))
        expected = phi if phi <= math.pi / 2 else math.pi - phi
        assert theta == pytest.approx(expected, abs=1e-7)
        reversed_ = float(tilt_from_positions(rod(np.zeros(3), float(phi), n)[::-1]))
        assert reversed_ == pytest.approx(theta, abs=1e-12)


@pytest.mark.parametrize("n", [31, 30])
def test_tilt_uses_midpoint_tangent(n: int) -> None:
    """A circular arc whose midpoint tangent has tilt phi: the ends point elsewhere."""
    phi, R = 0.7, 0.6
    ds = 1.0 / n
    s = (np.arange(n) - (n - 1) / 2) * ds
    ang = s / R  # turning angle relative to the midpoint
    # tangent at arc length s: (sin(phi + ang), -cos(phi + ang)); integrate exactly
    x = R * (np.cos(phi) - np.cos(phi + ang))
    y = R * (np.sin(phi) - np.sin(phi + ang))
    pos = np.column_stack([x, y, np.zeros(n)])
    assert float(tilt_from_positions(pos)) == pytest.approx(phi, abs=1e-12)
    # a bead-end chord tilt would differ markedly
    end = pos[-1] - pos[0]
    assert abs(math.acos(abs(end[1]) / np.linalg.norm(end)) - phi) < 1e-12  # symmetric arc
    bent_end = pos[-1] - pos[-2]
    assert abs(math.acos(abs(bent_end[1]) / np.linalg.norm(bent_end)) - phi) > 0.5


# ---------------------------------------------------------------------------------------------
# Contacts
# ---------------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), equal=st.booleans())
def test_contact_mask_matches_brute_force(seed: int, equal: bool) -> None:
    rng = np.random.default_rng(seed)
    n_frames, nf, no = 6, 9, 15
    a = 0.02
    pos = rng.uniform(-0.3, 0.3, (n_frames, nf, 3))
    obs = rng.uniform(-0.3, 0.3, (no, 3))
    rad = np.full(no, 0.03) if equal else rng.uniform(0.01, 0.05, no)
    res = FakeResult(np.arange(n_frames, dtype=float), pos, obs, rad, a)
    d = np.linalg.norm(pos[:, :, None, :] - obs[None, None, :, :], axis=3)
    brute = (d < 1.1 * (a + rad)[None, None, :]).any(axis=(1, 2))
    np.testing.assert_array_equal(contact_mask(res), brute)
    rust = [res.forces(k)["repulsion"] for k in range(n_frames)]
    for k in range(n_frames):  # the Rust repulsion is the SPEC §3.1 law
        ref = reference_repulsion(pos[k], a, obs, rad)
        np.testing.assert_allclose(
            rust[k], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max(initial=1)
        )
    forces = np.array([np.abs(f).sum() > 0 for f in rust])
    np.testing.assert_array_equal(contact_mask(res), forces)


def test_obstacle_contacts_match_brute_force_near_an_obstacle() -> None:
    """Per bead, ``System.obstacle_contacts`` is ``|r_i - r_O| < 1.1 (a_i + a_O)`` for some
    obstacle bead, over all pairs; one frame ``(N_F, 3)`` or a batch ``(n, N_F, 3)``."""
    rng = np.random.default_rng(7)
    n_o, a = 40, 0.02
    phi = np.linspace(0.0, 2.0 * math.pi, n_o, endpoint=False)
    obs = np.column_stack([0.3 * np.cos(phi), 0.3 * np.sin(phi), np.zeros(n_o)])
    rad = rng.uniform(0.01, 0.05, n_o)
    # 8 frames of two fibers (9 and 6 beads, radii a and 2a) scattered over a band around the
    # ring, so that some beads touch and some do not
    sizes, radii = [9, 6], np.array([a] * 9 + [2 * a] * 6)
    ang = rng.uniform(0.0, 2.0 * math.pi, (8, 15))
    rho = 0.3 + rng.uniform(-0.1, 0.1, (8, 15))
    pos = np.stack([rho * np.cos(ang), rho * np.sin(ang), rng.uniform(-0.05, 0.05, (8, 15))], -1)
    res = FakeResult(
        np.arange(8.0), pos, obs, rad, a, fiber_offsets=[0, *np.cumsum(sizes)], fiber_radii=radii
    )
    d = np.linalg.norm(pos[:, :, None, :] - obs[None, None, :, :], axis=3)
    brute = (d < 1.1 * (radii[:, None] + rad[None, :])[None]).any(axis=2)
    assert 10 < brute.sum() < brute.size - 10  # both kinds of bead are there
    np.testing.assert_array_equal(res.system.obstacle_contacts(pos), brute)
    np.testing.assert_array_equal(res.system.obstacle_contacts(pos[3]), brute[3])
    for f, sl in enumerate([slice(0, 9), slice(9, 15)]):
        np.testing.assert_array_equal(contact_mask(res, f), brute[:, sl].any(axis=1))


def _contact_pattern(pattern: list[bool]) -> FakeResult:
    """A fiber that is within/outside R_c of one obstacle bead according to ``pattern``."""
    n, a, ao = 5, 0.1, 0.1
    sigma = a + ao
    frames = []
    for c in pattern:
        gap = 1.05 * sigma if c else 1.2 * sigma  # distance of the middle bead from the obstacle
        frames.append(rod(np.array([0.0, gap, 0.0]), math.pi / 2, n))
    return FakeResult(
        np.arange(len(pattern), dtype=float) * 0.5, np.stack(frames), np.zeros((1, 3)),
        np.array([ao]), a,
    )  # fmt: skip


def test_contact_intervals_leave_and_residence() -> None:
    res = _contact_pattern([False, True, True, False, True, False, False])
    np.testing.assert_array_equal(contact_mask(res), [False, True, True, False, True, False, False])
    assert contact_intervals(res) == [(0.5, 1.0), (2.0, 2.0)]
    assert leave_frame(res) == 4 and leave_time(res) == 2.0
    assert residence_time(res) == pytest.approx(1.5)
    still = _contact_pattern([False, True, True])
    assert leave_frame(still) is None and leave_time(still) is None
    never = _contact_pattern([False, False])
    assert leave_time(never) is None and residence_time(never) is None
    assert contact_intervals(never) == []
    with pytest.raises(ValueError, match="still in contact"):
        lateral_shift(still)
    with pytest.raises(ValueError, match="never touched"):
        lateral_shift(never)


# ---------------------------------------------------------------------------------------------
# Lateral shift against the Li et al. trajectory
# ---------------------------------------------------------------------------------------------

N_LI, BE_LI, TH0_LI = 31, 200.0, 0.38


def li_result(t_end: float = 60.0, dt: float = 0.05, n_rest: int = 10) -> FakeResult:
    """A rigid rod resting in contact for ``n_rest`` frames, then following Li's trajectory.

    The obstacle bead (a_O = a) sits 1.05 sigma beyond the upper end (bead 0) along the rod axis,
    so bead 0 is the only bead in contact until t = 0; afterwards the rod settles away from it.
    """
    a = 1.0 / (2 * N_LI)
    t_free = np.arange(0.0, t_end + 0.5 * dt, dt)
    traj = li2013_trajectory(N_LI, BE_LI, TH0_LI, t_free, x0=0.0, y0=0.0)
    frames = [rod(np.array([x, y, 0.0]), th, N_LI) for x, y, th in zip(*traj, strict=True)]
    rest = [frames[0]] * n_rest
    times = np.concatenate([-dt * np.arange(n_rest, 0, -1), t_free])
    tangent = np.array([math.sin(TH0_LI), -math.cos(TH0_LI), 0.0])
    obstacle = frames[0][0] - 1.05 * (2 * a) * tangent
    return FakeResult(times, np.stack(rest + frames), obstacle[None, :], np.array([a]), a)


def test_lateral_shift_reproduces_li() -> None:
    res = li_result()
    k0 = 10  # the t = 0 frame
    assert leave_frame(res) == k0 and leave_time(res) == pytest.approx(0.0, abs=1e-15)
    sh = lateral_shift(res, theta_tol=2e-3, tail=True)
    assert sh.converged and sh.theta0 == pytest.approx(TH0_LI, abs=1e-12)
    assert sh.beta0 == pytest.approx(math.pi / 2 - TH0_LI, abs=1e-12)
    assert sh.theta_stop > math.pi / 2 - 2e-3
    assert tilt_angle(res)[sh.stop_frame - 1] <= math.pi / 2 - 2e-3
    expected = li2013_lateral_shift(N_LI, BE_LI, TH0_LI)
    # x is linear in theta along Li's trajectory, so the finite-difference ratio dx/dtheta is
    # exact to round-off and the tail closes the gap exactly.
    assert sh.delta_x == pytest.approx(expected, rel=1e-9)
    assert sh.abs == pytest.approx(expected, rel=1e-9)
    c0 = li2013_c0(N_LI)
    g = c0 / (2 * li2013_C(c0) * BE_LI)
    assert sh.delta_x_raw == pytest.approx(g * (sh.theta_stop - TH0_LI), rel=1e-9)
    assert sh.tail == pytest.approx(g * (math.pi / 2 - sh.theta_stop), rel=1e-6)
    assert 0.0 < sh.tail <= g * 2e-3
    no_tail = lateral_shift(res, tail=False)
    assert no_tail.delta_x == no_tail.delta_x_raw == sh.delta_x_raw and no_tail.tail == 0.0
    # mirrored run drifts the other way
    mirrored = FakeResult(
        res.times, res.positions * [-1, 1, 1], res.obstacle_positions * [-1, 1, 1],
        res.obstacle_radii, res.fiber_radius,
    )  # fmt: skip
    assert lateral_shift(mirrored).delta_x == pytest.approx(-expected, rel=1e-9)
    assert classify(res) == "glided"


def test_lateral_shift_not_converged() -> None:
    res = li_result(t_end=10.0)
    sh = lateral_shift(res)
    assert not sh.converged and sh.stop_frame == res.times.size - 1 and sh.tail == 0.0
    assert sh.delta_x < li2013_lateral_shift(N_LI, BE_LI, TH0_LI)


def test_friction_on_end_bead() -> None:
    """At rest, only bead 0 touches the obstacle on the rod axis: the force is purely tangential.

    r = 1.05 sigma: q/Q = (1.21 - 1.05^2)/0.21 and |F| = F_R (r/sigma) (q/Q)^4 along +tangent.
    """
    res = li_result(t_end=1.0)
    prof = tangential_repulsion(res, 0)
    qq = (1.21 - 1.05**2) / 0.21
    expected = F_R * 1.05 * qq**4
    assert prof[0] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_array_equal(prof[1:], 0.0)
    tot = friction_totals(res, 0)
    assert tot.signed == pytest.approx(expected) and tot.absolute == pytest.approx(expected)
    assert friction_totals(res, -1) == (0.0, 0.0)


def test_friction_symmetric_pair_cancels() -> None:
    n, a, ao = 21, 1 / 42, 1 / 42  # with a_O = a only beads 5 and 15 are within R_c
    fib = rod(np.zeros(3), math.pi / 2, n)  # horizontal, tangent +x
    sigma = a + ao
    # two obstacle beads below beads 5 and 15, offset outward by 0.3 sigma, 1.0 sigma below
    obs = np.array([fib[5] + [-0.3 * sigma, -sigma, 0], fib[15] + [0.3 * sigma, -sigma, 0]])
    res = FakeResult(np.array([0.0]), fib[None], obs, np.full(2, ao), a)
    prof = tangential_repulsion(res, 0)
    r = sigma * math.hypot(0.3, 1.0)
    rc2 = (1.1 * sigma) ** 2
    fx = F_R / sigma * ((rc2 - r * r) / (rc2 - sigma**2)) ** 4 * 0.3 * sigma
    assert prof[5] == pytest.approx(fx, rel=1e-12) and prof[15] == pytest.approx(-fx, rel=1e-12)
    np.testing.assert_array_equal(np.delete(prof, [5, 15]), 0.0)
    tot = friction_totals(res, 0)
    assert tot.signed == pytest.approx(0.0, abs=1e-14)
    assert tot.absolute == pytest.approx(2 * fx, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Classification
# ---------------------------------------------------------------------------------------------


def _resting(duration: float, drift: float, dt: float = 0.1) -> FakeResult:
    """A horizontal fiber lying on an obstacle bead under its middle, drifting at ``drift`` L/T."""
    n, a = 21, 1 / 42
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    base = rod(np.zeros(3), math.pi / 2, n)
    pos = np.stack([base + [drift * tk, 0.0, 0.0] for tk in t])
    obs = np.array([[0.0, -1.08 * 2 * a, 0.0]])
    return FakeResult(t, pos, obs, np.array([a]), a, v_perp=0.36)


def test_classify_trapped_and_undecided() -> None:
    v = 0.36
    assert classify(_resting(10.0, 0.5e-3 * v)) == "trapped"
    assert classify(_resting(10.0, 2e-3 * v)) == "undecided"  # still creeping
    assert classify(_resting(10.0, 2e-3 * v), speed_tol=5e-3) == "trapped"
    assert classify(_resting(3.0, 0.0)) == "undecided"  # shorter than the 5 T window
    assert classify(_resting(3.0, 0.0), window=2.0) == "trapped"
    s = summary(_resting(10.0, 0.0))
    assert s["outcome"] == "trapped" and s["shift_delta_x"] == 0.0 and s["leave_time"] is None


def test_classify_no_contact_and_glided_recently() -> None:
    n, a = 11, 1 / 22
    t = np.linspace(0.0, 4.0, 41)
    obs = np.array([[2.0, 0.0, 0.0]])
    path = np.column_stack([np.zeros_like(t), 1.0 - 0.5 * t, np.zeros_like(t)])
    passed = _moving_rod(t, path, n)
    passed.obstacle_positions, passed.obstacle_radii = obs, np.array([a])
    assert classify(passed) == "no_contact"  # fell past the obstacle level without touching
    early = _moving_rod(t[:5], path[:5], n)
    early.obstacle_positions, early.obstacle_radii = obs, np.array([a])
    assert classify(early) == "undecided"  # has not reached the obstacle yet
    assert classify(_moving_rod(t, path, n)) == "no_contact"  # no obstacle at all
    res = li_result(t_end=0.5)
    assert classify(res) == "undecided"  # left only 0.5 T ago
    assert classify(res, min_free_time=0.25) == "glided"


# ---------------------------------------------------------------------------------------------
# Shape and summary
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [31, 30])
def test_sag_and_width_parabola(n: int) -> None:
    c = 0.4
    x = (np.arange(n) - (n - 1) / 2) / n
    pos = np.column_stack([x, c * x**2 - 3.0, np.zeros(n)])
    res = FakeResult(np.array([0.0]), pos[None], np.zeros((0, 3)), np.zeros(0), 1 / (2 * n))
    sw = sag_and_width(res)
    mid = 0.0 if n % 2 else c * (0.5 / n) ** 2
    assert sw.sag == pytest.approx(c * x[-1] ** 2 - mid, rel=1e-12)
    assert sw.width == pytest.approx((n - 1) / n, rel=1e-12)
    flipped = FakeResult(
        res.times, pos[None, ::-1], res.obstacle_positions, res.obstacle_radii, 0.1
    )
    assert sag_and_width(flipped) == sw


def test_summary_json() -> None:
    res = li_result()
    s = summary(res)
    json.dumps(s)  # serialisable
    assert s["outcome"] == "glided"
    sh = lateral_shift(res)
    assert s["shift_delta_x"] == pytest.approx(sh.delta_x) and s["shift_converged"] is True
    assert s["leave_time"] == pytest.approx(0.0, abs=1e-15)
    assert s["first_contact_time"] == pytest.approx(res.times[0])
    assert s["residence_time"] == pytest.approx(-res.times[0])
    assert s["friction_abs_max"] == pytest.approx(F_R * 1.05 * ((1.21 - 1.05**2) / 0.21) ** 4)
    assert s["speed_ratio_max"] > s["speed_ratio_min"] >= 0.0
    for v in s.values():
        assert v is None or isinstance(v, (str, bool, int, float))


# ---------------------------------------------------------------------------------------------
# Several fibers
# ---------------------------------------------------------------------------------------------


def _two_rods() -> FakeResult:
    """Fiber 0: 11 horizontal beads (a = 1/22) resting on an obstacle bead; fiber 1: 8 beads
    (a = 1/16) tilted by 0.3 rad, 3 L to the right and 2 L below, falling at 0.1 L/T."""
    t = np.linspace(0.0, 1.0, 11)
    a0, a1 = 1 / 22, 1 / 16
    r0 = rod(np.zeros(3), math.pi / 2, 11)
    frames = [np.vstack([r0, rod(np.array([3.0, -2.0 - 0.1 * tk, 0.0]), 0.3, 8)]) for tk in t]
    ao = 0.05
    obs = np.array([[0.0, -1.05 * (a0 + ao), 0.0]])
    radii = np.concatenate([np.full(11, a0), np.full(8, a1)])
    res = FakeResult(
        t, np.stack(frames), obs, np.array([ao]), a0, fiber_offsets=[0, 11, 19], fiber_radii=radii
    )
    fibers = [
        SimpleNamespace(n_beads=11, radius=a0, weight=1.0),
        SimpleNamespace(n_beads=8, radius=a1, weight=1.0),
    ]
    res.case = SimpleNamespace(fibers=fibers, viscosity=1.0)
    return res


def test_each_fiber_from_its_own_beads() -> None:
    res = _two_rods()
    assert n_fibers(res) == 2
    assert fiber_slice(res, 0) == slice(0, 11) and fiber_slice(res, 1) == slice(11, 19)
    np.testing.assert_allclose(center_of_mass(res, 0), 0.0, atol=1e-15)
    np.testing.assert_allclose(center_of_mass(res, 1)[:, 0], 3.0, atol=1e-15)
    np.testing.assert_allclose(center_of_mass_velocity(res, 1), [[0.0, -0.1, 0.0]] * 11, atol=1e-12)
    # the tilt of each fiber uses its own middle beads (not the middle of the concatenation)
    np.testing.assert_allclose(tilt_angle(res, 0), math.pi / 2, atol=1e-12)
    np.testing.assert_allclose(tilt_angle(res, 1), 0.3, atol=1e-12)
    assert sag_and_width(res, 0, fiber=1).width == pytest.approx(7 / 8 * math.sin(0.3), rel=1e-12)
    assert contact_mask(res, 0).all() and not contact_mask(res, 1).any()
    assert first_contact_time(res, fiber=1) is None and residence_time(res, fiber=0) == 1.0
    # the obstacle bead is straight below fiber 0's middle bead: no tangential push on it
    np.testing.assert_allclose(tangential_repulsion(res, 0, fiber=0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(tangential_repulsion(res, 0, fiber=1), np.zeros(8))
    with pytest.raises(ConfigError, match=r"fiber: must be given .* \[0, 1\]"):
        center_of_mass(res)
    with pytest.raises(ConfigError, match=r"fiber: must be an integer in \[0, 1\], got 2"):
        tilt_angle(res, 2)
    with pytest.raises(ConfigError, match="fiber: must be an integer"):
        classify(res, fiber=True)  # type: ignore[arg-type]


def test_contact_uses_each_fibers_radius() -> None:
    """A bead at distance d from an obstacle bead of radius a_O touches it exactly when
    d < 1.1 (a + a_O) with its own fiber's bead radius a."""
    a_small, a_big, ao = 0.02, 0.05, 0.05
    d = 1.1 * (0.5 * (a_small + a_big) + ao)  # between the two fibers' cutoffs
    f0 = rod(np.array([-1.0, d, 0.0]), math.pi / 2, 5)
    f1 = f0 + [2.0, 0.0, 0.0]
    obs = np.array([[f0[2, 0], 0.0, 0.0], [f1[2, 0], 0.0, 0.0]])
    radii = np.concatenate([np.full(5, a_small), np.full(5, a_big)])
    res = FakeResult(
        np.array([0.0]), np.vstack([f0, f1])[None], obs, np.full(2, ao), a_small,
        fiber_offsets=[0, 5, 10], fiber_radii=radii,
    )  # fmt: skip
    assert not contact_mask(res, 0)[0] and contact_mask(res, 1)[0]
    assert contact_mask(res, 1).tolist() == [
        bool(np.any(np.linalg.norm(f1 - obs[1], axis=1) < 1.1 * (a_big + ao)))
    ]


def test_summary_one_per_fiber() -> None:
    from fiberrs.rigid import rigid_settling_speed

    res = _two_rods()
    s = summary(res, window=0.5)
    assert isinstance(s, list) and [x["fiber"] for x in s] == [0, 1]
    json.dumps(s)
    assert s[0] == {"fiber": 0, **summary(res, fiber=0, window=0.5)}
    assert s[0]["outcome"] == "trapped" and s[1]["outcome"] == "no_contact"
    assert s[1]["tilt_final"] == pytest.approx(0.3) and s[1]["x_cm_final"] == pytest.approx(3.0)
    # fiber 1's speed ratio uses its own rigid speed (8 beads of radius 1/16)
    v1 = rigid_settling_speed(8, radius=1 / 16)
    assert s[1]["speed_ratio_final"] == pytest.approx(0.1 / v1, rel=1e-9)
    one = li_result(t_end=1.0)
    assert isinstance(summary(one), dict) and "fiber" not in summary(one)
