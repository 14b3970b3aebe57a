"""Two fibers in one scene: each is analysed from its own beads, and each behaves as it does
alone up to the hydrodynamic coupling between them.

Scene (units ``L``, ``T``, ``F^G``; the 16-bead fast case of ``cases.FAST`` with
``Dx_over_L = 0.1``): fiber A falls onto the obstacle and glides off it; fiber B, the same
fiber tilted by 0.6 rad from the vertical, starts 6 L to the side and never comes near it.

Tolerance of the comparison with each fiber simulated alone (same obstacle). To leading order
in ``L/r`` the other fiber acts on the fluid as a Stokeslet of its weight ``F^G`` (its elastic
forces are internal and cancel in the sum; the obstacle's holding force opposes A's weight, so
it at most cancels it), placed at distance ``r >= d`` from every bead of this fiber, where ``d``
is the smallest bead distance between this fiber and the other fiber (and, for B, the obstacle)
over the run. The Stokeslet ``G = (I + r̂r̂)/(8 pi eta r)`` has ``|G| <= 1/(4 pi eta r)`` and
velocity gradient ``|grad(G F)| <= 2 |F| / (8 pi eta r^2)`` (the largest operator norm over the
directions of ``F`` and ``r̂``), so

    extra velocity      eps   = F^G / (4 pi eta d)     (relative to V_perp: 1/(4 pi d V_perp))
    extra rotation rate gamma = F^G / (4 pi eta d^2)

and from the common start: ``|Delta x_cm(t)| <= eps t`` and, for the free fiber B,
``|Delta theta(t)| <= gamma t`` (for A only before its first contact: the contact turns it at a
rate set by the obstacle). A displacement ``eps t_c`` along A's fall at ``>= V_perp - eps``
moves its first contact by at most ``eps t_c / (V_perp - eps)``. Every bound is used with a
factor ``SAFETY = 2`` for the next multipole (relative size ``L/d <= 0.2`` here) and for the
neglected feedback of the perturbation on itself (``O(eps^2)``). With d = 5.2 L,
``eps = 0.015 L/T`` (5 % of ``V_perp = 0.30``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import fiberrs
import h5py
import numpy as np
import pytest
from cases import FAST
from fiberrs import analysis
from fiberrs.config import config_from_objects
from fiberrs.errors import ConfigError
from fiberrs.io import read_run
from fiberrs.runner import run_to_file
from fiberrs.simulation import initial_positions

T_END = 12.0
N_FRAMES = 49
SEPARATION = 6.0  # lateral distance of B's centre from A's start, in L
TILT_B = 0.6  # B's initial tilt from the vertical, rad
SAFETY = 2.0
VISCOSITY = 1.0  # eta in units of the Case (L, T, F^G)
WEIGHT = 1.0  # F^G


def _scenes() -> tuple[fiberrs.Scene, fiberrs.Scene, fiberrs.Scene]:
    case = fiberrs.Case(**{**FAST, "Dx_over_L": 0.1})
    alone_a = case.scene(initial_positions(case))
    a = alone_a.fibers[0]
    s = (np.arange(a.n_beads) - (a.n_beads - 1) / 2) / a.n_beads
    pos_b = np.column_stack(
        [SEPARATION + s * math.sin(TILT_B), FAST["Dy_over_L"] - s * math.cos(TILT_B), 0 * s]
    )
    b = fiberrs.Fiber(pos_b, a.radius, a.bending_modulus, a.weight, a.stretching_modulus)
    common = {
        "obstacles": alone_a.obstacles,
        "viscosity": alone_a.viscosity,
        "repulsion_strength": alone_a.repulsion_strength,
        "cutoff_factor": alone_a.cutoff_factor,
    }
    return fiberrs.Scene(fibers=[a, b], **common), alone_a, fiberrs.Scene(fibers=[b], **common)


@pytest.fixture(scope="module")
def runs() -> dict[str, fiberrs.Result]:
    both, alone_a, alone_b = _scenes()
    return {
        name: fiberrs.Simulation(scene).run(T_END, N_FRAMES)
        for name, scene in (("both", both), ("a", alone_a), ("b", alone_b))
    }


def _min_distance(points: np.ndarray, others: np.ndarray) -> float:
    """Smallest distance between a bead of ``points (n, N, 3)`` and of ``others (n, M, 3)``
    at the same frame."""
    d = np.linalg.norm(points[:, :, None, :] - others[:, None, :, :], axis=3)
    return float(d.min())


def test_outcome_of_each_fiber(runs: dict[str, fiberrs.Result]) -> None:
    both = runs["both"]
    assert analysis.n_fibers(both) == 2
    assert analysis.classify(both, fiber=0) == analysis.classify(runs["a"]) == "glided"
    assert analysis.classify(both, fiber=1) == analysis.classify(runs["b"]) == "no_contact"
    with pytest.raises(ConfigError, match=r"fiber: must be given for a result with 2 fibers"):
        analysis.classify(both)
    summaries = analysis.summary(both)
    assert [s["fiber"] for s in summaries] == [0, 1]
    assert [s["outcome"] for s in summaries] == ["glided", "no_contact"]


def test_same_as_alone_within_the_coupling(runs: dict[str, fiberrs.Result]) -> None:
    both, t = runs["both"], runs["both"].times
    pos = both.positions
    sl_a, sl_b = analysis.fiber_slice(both, 0), analysis.fiber_slice(both, 1)
    n = pos.shape[0]
    obstacle = np.broadcast_to(both.obstacle_positions, (n, *both.obstacle_positions.shape))
    d_a = _min_distance(pos[:, sl_a], pos[:, sl_b])  # B's beads seen from A
    d_b = _min_distance(pos[:, sl_b], np.concatenate([pos[:, sl_a], obstacle], axis=1))
    assert d_b > 0.8 * SEPARATION - 0.5  # B stays far: the estimate applies
    for fiber, alone, d in ((0, runs["a"], d_a), (1, runs["b"], d_b)):
        eps = WEIGHT / (4 * math.pi * VISCOSITY * d)
        dx = np.linalg.norm(
            analysis.center_of_mass(both, fiber) - analysis.center_of_mass(alone), axis=1
        )
        assert np.all(dx <= SAFETY * eps * t + 1e-9), (fiber, np.max(dx / np.maximum(t, 1e-12)))
    # B's tilt, from B's own beads (the middle of the concatenation would be a bond between
    # the two fibers, 6 L long and nearly horizontal)
    gamma_b = WEIGHT / (4 * math.pi * VISCOSITY * d_b**2)
    th_b = analysis.tilt_angle(both, fiber=1)
    assert th_b[0] == pytest.approx(TILT_B, abs=1e-12)
    assert np.all(np.abs(th_b - analysis.tilt_angle(runs["b"])) <= SAFETY * gamma_b * t + 1e-9)
    assert np.ptp(th_b) > 3 * SAFETY * gamma_b * T_END  # B turns more than the tolerance
    # A's tilt up to its first contact, and the time of that contact
    tc = analysis.first_contact_time(runs["a"])
    assert tc is not None
    gamma_a = WEIGHT / (4 * math.pi * VISCOSITY * d_a**2)
    free = t < tc
    th_a = analysis.tilt_angle(both, fiber=0)
    assert np.all(
        np.abs(th_a - analysis.tilt_angle(runs["a"]))[free] <= SAFETY * gamma_a * t[free] + 1e-9
    )
    eps_a = WEIGHT / (4 * math.pi * VISCOSITY * d_a)
    shift = SAFETY * eps_a * tc / (both.v_perp - eps_a)
    frame = t[1] - t[0]  # contact is seen at frame times
    assert abs(analysis.first_contact_time(both, fiber=0) - tc) <= shift + frame


def test_friction_profile_is_the_fibers_own(runs: dict[str, fiberrs.Result]) -> None:
    """The Rust tangential repulsion of fiber A in the two-fiber scene is that of A alone at the
    same bead positions (only the obstacle touches it; its tangents are its own)."""
    both, alone = runs["both"], runs["a"]
    contact = np.flatnonzero(analysis.contact_mask(both, fiber=0))
    assert contact.size
    system_a = alone.system
    for k in contact[:: max(1, contact.size // 4)]:
        prof = analysis.tangential_repulsion(both, int(k), fiber=0)
        ref = system_a.forces(both.positions[k, analysis.fiber_slice(both, 0)])
        np.testing.assert_allclose(prof, ref["repulsion_tangential"], rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(analysis.tangential_repulsion(both, int(k), fiber=1), 0.0)


def test_run_file_stores_one_summary_per_fiber(tmp_path: Path, caplog) -> None:
    both, _, _ = _scenes()
    out = tmp_path / "two.h5"
    res = run_to_file(
        config_from_objects(both, t_end=T_END, n_frames=N_FRAMES), out, progress=False
    )
    assert res.status == "completed"
    rf = read_run(out)
    assert isinstance(rf.summary, list) and rf.n_fibers == 2
    assert [s["outcome"] for s in rf.summary] == ["glided", "no_contact"]
    assert rf.fiber_summaries == rf.summary
    # A file of an older fiberrs: one summary of both fibers analysed as one. It is ignored.
    old = {"outcome": "undecided", "n_frames": N_FRAMES}
    with h5py.File(out, "a") as f:
        f["parameters/run"].attrs["summary_json"] = json.dumps(old)
    with caplog.at_level("WARNING", logger="fiberrs"):
        assert read_run(out).summary is None
    assert "analysed 2 fibers as one" in caplog.text
