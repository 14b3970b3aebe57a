"""Analysis and plots of a fiber suspension (fiberrs.collective, plotting.plot_suspension,
plotting.plot_shift_histogram, movies of many fibers).

Two kinds of input (units ``L``, ``T``, ``F^G`` of the 12-bead ``cases.FAST`` fiber, bead
radius ``a = 1/24``, over its one circular obstacle of width ``L/2`` at the origin):

- short simulated scenes: ``mixed`` (4 fibers, 12 T): fiber 0 falls onto the obstacle and glides
  off, fibers 1 and 2 start stacked 1.05 (a_i + a_j) apart (inside the cutoff 1.1 (a_i + a_j))
  and settle together as a doublet, fiber 3 falls past alone; ``trap`` (3 fibers, 12 T,
  mirror-symmetric): fiber 0 centred on the obstacle ends trapped, fibers 1 and 2 fall past;
- hand-made result-like objects whose frames are given exactly (``FakeResult``, with the Rust
  system of their beads for the contact queries).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import fiberrs
import numpy as np
import pytest
from cases import FAST
from fiberrs import analysis, collective
from fiberrs.errors import ConfigError
from fiberrs.plotting import OUTCOME_COLORS, plot_shift_histogram, plot_suspension
from fiberrs.simulation import initial_positions
from matplotlib.colors import to_rgba
from support import FakeResult

N_BEADS = 12
A = 1 / (2 * N_BEADS)
CUTOFF = 1.1
STACK = 1.05 * 2 * A  # vertical distance of the stacked pair: inside the cutoff 1.1 * 2a


# ----------------------------------------------------------------------------------------------
# Inputs
# ----------------------------------------------------------------------------------------------


def _scene(places: list[tuple[float, float]], **changes: Any) -> fiberrs.Scene:
    """Straight horizontal 12-bead FAST fibers with midpoints at ``places`` (``L``) over the
    FAST obstacle."""
    case = fiberrs.Case(**{**FAST, "n_beads": N_BEADS, "Dx_over_L": 0.0})
    ref = case.scene(initial_positions(case))
    f = ref.fibers[0]
    fibers = [
        fiberrs.Fiber(
            f.positions - f.positions.mean(axis=0) + [x, y, 0.0],
            f.radius,
            f.bending_modulus,
            f.weight,
            f.stretching_modulus,
        )
        for x, y in places
    ]
    return fiberrs.Scene(
        fibers=fibers,
        obstacles=ref.obstacles,
        viscosity=ref.viscosity,
        repulsion_strength=ref.repulsion_strength,
        cutoff_factor=ref.cutoff_factor,
        **changes,
    )


MIXED = [(0.1, 1.2), (-2.0, 1.2), (-2.0, 1.2 + STACK), (2.0, 1.0)]
TRAP = [(0.0, 1.0), (-2.5, 1.0), (2.5, 1.0)]


@pytest.fixture(scope="module")
def mixed() -> fiberrs.Result:
    return fiberrs.Simulation(_scene(MIXED)).run(12.0, 49)


@pytest.fixture(scope="module")
def trap() -> fiberrs.Result:
    return fiberrs.Simulation(_scene(TRAP)).run(12.0, 49)


@pytest.fixture(scope="module")
def single() -> fiberrs.Result:
    """Fiber 3 of ``mixed`` alone."""
    return fiberrs.Simulation(_scene(MIXED[3:])).run(12.0, 49)


def _rod(x: float, y: float, n: int = N_BEADS, theta: float = math.pi / 2) -> np.ndarray:
    """Straight rod of touching beads (spacing 1/n) through ``(x, y)``; ``theta`` from -y."""
    s = (np.arange(n) - (n - 1) / 2) / n
    return np.column_stack([x + s * math.sin(theta), y - s * math.cos(theta), 0 * s])


def _fake(frames: list[list[np.ndarray]], times: np.ndarray, obstacle: bool = True) -> FakeResult:
    """A FakeResult of fibers given frame by frame (``frames[k][f]`` the beads of fiber ``f``)."""
    sizes = [r.shape[0] for r in frames[0]]
    pos = np.stack([np.concatenate(fr, axis=0) for fr in frames])
    opos = np.array([[0.0, 0.0, 0.0]]) if obstacle else np.zeros((0, 3))
    orad = np.array([0.25]) if obstacle else np.zeros(0)
    fibers = [SimpleNamespace(n_beads=m, radius=A, weight=1.0) for m in sizes]
    return FakeResult(
        np.asarray(times, dtype=float),
        pos,
        opos,
        orad,
        A,
        v_perp=fiberrs.rigid_settling_speed(sizes[0], radius=A),
        fiber_offsets=[0, *np.cumsum(sizes).tolist()],
        fiber_radii=np.full(pos.shape[1], A),
        case=SimpleNamespace(fibers=fibers, viscosity=1.0),
    )


class CountingSystem:
    """Forwards to a Rust system, counting the contact queries."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.calls = {"obstacle_contacts": 0, "fiber_contacts_frames": 0}

    def obstacle_contacts(self, positions: Any) -> Any:
        self.calls["obstacle_contacts"] += 1
        return self.inner.obstacle_contacts(positions)

    def fiber_contacts_frames(self, positions: Any) -> Any:
        self.calls["fiber_contacts_frames"] += 1
        return self.inner.fiber_contacts_frames(positions)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _counting(res: fiberrs.Result) -> tuple[fiberrs.Result, CountingSystem]:
    counter = CountingSystem(res.system)
    return dataclasses.replace(res, _system=counter), counter


def _com(res: Any, k: int) -> np.ndarray:
    off = res.fiber_offsets
    return np.asarray(res.positions)[:, off[k] : off[k + 1]].mean(axis=1)


# ----------------------------------------------------------------------------------------------
# fiber_table
# ----------------------------------------------------------------------------------------------


def test_fiber_table_rows_are_the_per_fiber_analysis(mixed: fiberrs.Result) -> None:
    tab = collective.fiber_table(mixed)
    assert list(tab.columns) == list(collective.FIBER_COLUMNS)
    assert tab["fiber"].tolist() == [0, 1, 2, 3]
    assert tab["n_beads"].tolist() == [N_BEADS] * 4
    np.testing.assert_allclose(tab["length"], 1.0, rtol=1e-12)  # L = 2 a N_F
    outcomes = [analysis.classify(mixed, fiber=k) for k in range(4)]
    assert (
        tab["outcome"].tolist() == outcomes == ["glided", "no_contact", "no_contact", "no_contact"]
    )
    for k in range(4):
        row = tab.iloc[k]
        rt, fc = analysis.residence_time(mixed, k), analysis.first_contact_time(mixed, k)
        assert (math.isnan(row.residence_time) and rt is None) or row.residence_time == rt
        assert (math.isnan(row.first_contact_time) and fc is None) or row.first_contact_time == fc
        assert row.v_perp == pytest.approx(analysis.fiber_v_perp(mixed, k), rel=1e-12)
    shift = analysis.lateral_shift(mixed, fiber=0).delta_x
    assert tab["shift_delta_x"].iloc[0] == shift
    assert tab["shift_delta_x"].iloc[1:].isna().all()
    assert tab["residence_time"].iloc[0] > 0.0


def test_delta_x_exit_and_settling_speed_from_the_positions(mixed: fiberrs.Result) -> None:
    """delta_x, exit_time and the settling speed recomputed directly from the bead positions:
    the first frame with y_cm below the lowest obstacle bead bottom, linear interpolation."""
    tab = collective.fiber_table(mixed)
    t = mixed.times
    bottom = float(np.min(mixed.obstacle_positions[:, 1] - mixed.obstacle_radii))
    for k in range(4):
        c = _com(mixed, k)
        j = int(np.argmax(c[:, 1] < bottom))
        assert c[j, 1] < bottom <= c[j - 1, 1] and j > 0  # every fiber leaves in 12 T
        s = (c[j - 1, 1] - bottom) / (c[j - 1, 1] - c[j, 1])
        t_exit = t[j - 1] + s * (t[j] - t[j - 1])
        x_exit = c[j - 1, 0] + s * (c[j, 0] - c[j - 1, 0])
        row = tab.iloc[k]
        assert bool(row.exited)
        assert row.exit_time == pytest.approx(t_exit, rel=1e-12)
        assert row.delta_x == pytest.approx(x_exit - c[0, 0], rel=1e-10, abs=1e-14)
        speed = (c[0, 1] - bottom) / (t_exit - t[0]) / row.v_perp
        assert row.settling_speed == pytest.approx(speed, rel=1e-10)
    # the glider is pushed sideways by the obstacle, the others barely move sideways
    assert tab["delta_x"].iloc[0] > 0.1
    assert np.all(np.abs(tab["delta_x"].iloc[1:]) < 0.05)
    # a higher exit line: the same definition with exit_y
    high = collective.fiber_table(mixed, exit_y=0.5)
    c = _com(mixed, 0)
    j = int(np.argmax(c[:, 1] < 0.5))
    assert high["exit_time"].iloc[0] <= t[j] and high["exit_time"].iloc[0] > t[j - 1]


def test_exact_displacement_of_fibers_in_uniform_motion() -> None:
    """Fibers translating at constant velocity: the interpolated exit is exact. Fiber 0 crosses
    the exit line between frames; fiber 1 never reaches it (delta_x to the final frame); fiber 2
    starts below it (exited at the first frame, delta_x = 0)."""
    t = np.linspace(0.0, 4.0, 9)  # frames every 0.5 T
    vel = [(0.15, -0.8), (0.1, -0.1), (-0.2, -0.5)]
    start = [(0.0, 1.3), (3.0, 2.0), (-3.0, -1.0)]
    frames = [
        [_rod(x0 + vx * tk, y0 + vy * tk) for (x0, y0), (vx, vy) in zip(start, vel, strict=True)]
        for tk in t
    ]
    res = _fake(frames, t)
    tab = collective.fiber_table(res)
    bottom = -0.25
    t_exit = (1.3 - bottom) / 0.8  # 1.9375 T: between frames 3 and 4
    assert tab["exited"].tolist() == [True, False, True]
    assert tab["exit_time"].iloc[0] == pytest.approx(t_exit, rel=1e-12)
    assert tab["delta_x"].iloc[0] == pytest.approx(0.15 * t_exit, rel=1e-12)
    assert math.isnan(tab["exit_time"].iloc[1])
    assert tab["delta_x"].iloc[1] == pytest.approx(0.1 * 4.0, rel=1e-12)
    assert tab["exit_time"].iloc[2] == 0.0 and tab["delta_x"].iloc[2] == 0.0
    v_perp = tab["v_perp"].to_numpy()
    np.testing.assert_allclose(tab["settling_speed"], np.array([0.8, 0.1, 0.5]) / v_perp)
    assert tab["outcome"].tolist() == [analysis.classify(res, fiber=k) for k in range(3)]
    # no obstacles: nothing to leave, every delta_x runs to the end
    free = collective.fiber_table(_fake(frames, t, obstacle=False))
    assert not free["exited"].any()
    np.testing.assert_allclose(free["delta_x"], [0.6, 0.4, -0.8], rtol=1e-12)


def test_trapped_fiber(trap: fiberrs.Result) -> None:
    tab = collective.fiber_table(trap)
    assert tab["outcome"].tolist() == ["trapped", "no_contact", "no_contact"]
    assert tab["shift_delta_x"].iloc[0] == 0.0  # SPEC §6.6: delta x = 0 when trapped
    assert not tab["exited"].iloc[0] and tab["exited"].iloc[1:].all()
    assert abs(tab["delta_x"].iloc[0]) < 1e-9  # symmetric: it stays on the axis
    assert tab["settling_speed"].iloc[0] < 0.5 * tab["settling_speed"].iloc[1]
    summ = collective.suspension_summary(trap, table=tab)
    assert summ["n_trapped"] == 1 and summ["n_decided"] == 3
    assert summ["trapping_fraction"] == pytest.approx(1 / 3)
    assert summ["trapping_fraction_of_contacts"] == 1.0
    assert summ["n_exited"] == 2 and summ["n_delta_x_all"] == 3


# ----------------------------------------------------------------------------------------------
# Contacts: once per result
# ----------------------------------------------------------------------------------------------


def test_contacts_are_computed_once_per_result(mixed: fiberrs.Result) -> None:
    res, counter = _counting(mixed)
    tab = collective.fiber_table(res)
    assert counter.calls == {"obstacle_contacts": 1, "fiber_contacts_frames": 1}
    assert tab.equals(collective.fiber_table(mixed))
    counter.calls.update(obstacle_contacts=0, fiber_contacts_frames=0)
    collective.suspension_summary(res)
    assert counter.calls == {"obstacle_contacts": 1, "fiber_contacts_frames": 1}
    counter.calls.update(obstacle_contacts=0, fiber_contacts_frames=0)
    summaries = analysis.summary(res)  # one per fiber, all from one contact query
    assert len(summaries) == 4 and counter.calls["obstacle_contacts"] == 1
    # outside a block nothing is kept: each call queries the core again
    counter.calls.update(obstacle_contacts=0)
    analysis.contact_mask(res, 0)
    analysis.contact_mask(res, 1)
    assert counter.calls["obstacle_contacts"] == 2
    counter.calls.update(obstacle_contacts=0)
    with analysis.cached_contacts(res), analysis.cached_contacts(res):  # blocks nest
        masks = [analysis.contact_mask(res, k) for k in range(4)]
        assert [analysis.classify(res, fiber=k) for k in range(4)] == tab["outcome"].tolist()
    assert counter.calls["obstacle_contacts"] == 1
    for k, m in enumerate(masks):
        np.testing.assert_array_equal(m, analysis.contact_mask(mixed, k))


# ----------------------------------------------------------------------------------------------
# Encounters
# ----------------------------------------------------------------------------------------------


def test_encounter_of_fibers_pushed_into_contact(mixed: fiberrs.Result) -> None:
    """Fibers 1 and 2 start within the cutoff: one encounter from frame 0, found by the core on
    exactly the frames where a bead pair is within 1.1 (a_i + a_j) (checked by brute force)."""
    enc = collective.encounters(mixed)
    assert list(enc.columns) == list(collective.ENCOUNTER_COLUMNS)
    pos = mixed.positions
    s1, s2 = analysis.fiber_slice(mixed, 1), analysis.fiber_slice(mixed, 2)
    dist = np.linalg.norm(pos[:, s1, None, :] - pos[:, None, s2, :], axis=-1).min(axis=(1, 2))
    touching = dist < CUTOFF * 2 * A
    assert touching[0]
    runs = analysis._runs(touching)
    assert [(r.fiber_i, r.fiber_j, r.frame_start, r.frame_end) for r in enc.itertuples()] == [
        (1, 2, s, e) for s, e in runs
    ]
    assert enc["frame_start"].iloc[0] == 0 and enc["t_start"].iloc[0] == 0.0
    np.testing.assert_allclose(enc["duration"], enc["t_end"] - enc["t_start"])
    flags = collective.fiber_contacts(mixed)
    assert flags.shape == (49, 4, 4)
    np.testing.assert_array_equal(flags, flags.transpose(0, 2, 1))
    assert not flags[:, range(4), range(4)].any()
    np.testing.assert_array_equal(flags[:, 1, 2], touching)
    tab = collective.fiber_table(mixed)
    assert tab["n_encounters"].tolist() == [0, len(runs), len(runs), 0]
    assert tab["encounter_time"].iloc[1] == pytest.approx(float(enc["duration"].sum()))


def test_encounters_of_hand_made_frames() -> None:
    """Three fibers over 10 frames: 0 and 1 touch at frames 2-4 and again at frame 8 only; 1 and
    2 touch at frames 3-6 (so fiber 1 is in contact over frames 2-6 and 8). Distances: 1.05 of
    the cutoff sum (touching) or 2 L (apart)."""
    t = np.linspace(0.0, 9.0, 10) ** 1.2  # non-uniform frame times
    touch01 = {2, 3, 4, 8}
    touch12 = {3, 4, 5, 6}
    frames = []
    for k in range(10):
        y0 = 10.0
        f1 = _rod(0.0, y0)
        f0 = _rod(0.0, y0 + (STACK if k in touch01 else 2.0))
        f2 = _rod(0.0, y0 - (STACK if k in touch12 else 2.0))
        frames.append([f0, f1, f2])
    res = _fake(frames, t, obstacle=False)
    enc = collective.encounters(res)
    got = [(r.fiber_i, r.fiber_j, r.frame_start, r.frame_end) for r in enc.itertuples()]
    assert got == [(0, 1, 2, 4), (0, 1, 8, 8), (1, 2, 3, 6)]
    np.testing.assert_allclose(enc["t_start"], t[[2, 8, 3]])
    np.testing.assert_allclose(enc["duration"], [t[4] - t[2], 0.0, t[6] - t[3]])
    tab = collective.fiber_table(res)
    assert tab["n_encounters"].tolist() == [2, 3, 1]
    np.testing.assert_allclose(
        tab["encounter_time"], [t[4] - t[2], t[6] - t[2], t[6] - t[3]], rtol=1e-12
    )
    summ = collective.suspension_summary(res, table=tab)
    assert summ["n_encounters"] == 3 and summ["fraction_met"] == 1.0
    assert summ["encounter_duration_max"] == pytest.approx(t[6] - t[3])
    assert summ["encounter_duration_mean"] == pytest.approx(float(enc["duration"].mean()))
    # one fiber: no encounter, and no query of the core
    one = _fake([[fr[0]] for fr in frames], t, obstacle=False)
    counter = CountingSystem(one.system)
    one.__dict__["system"] = counter  # replaces the cached property's value
    assert collective.encounters(one).empty
    assert collective.fiber_table(one)["n_encounters"].tolist() == [0]
    assert counter.calls["fiber_contacts_frames"] == 0


# ----------------------------------------------------------------------------------------------
# Summary
# ----------------------------------------------------------------------------------------------


def test_summary_statistics_against_numpy(mixed: fiberrs.Result, single: fiberrs.Result) -> None:
    tab = collective.fiber_table(mixed)
    summ = collective.suspension_summary(mixed)
    json.dumps(summ, allow_nan=False)  # JSON-serialisable scalars
    assert summ["n_fibers"] == 4 and summ["n_frames"] == 49 and summ["t_final"] == 12.0
    assert (summ["n_glided"], summ["n_no_contact"], summ["n_trapped"]) == (1, 3, 0)
    assert summ["fraction_glided"] == 0.25 and summ["fraction_no_contact"] == 0.75
    assert summ["trapping_fraction"] == 0.0 and summ["n_decided"] == 4
    dx = tab["delta_x"].to_numpy()[tab["exited"].to_numpy()]
    assert summ["n_delta_x"] == dx.size == 4
    assert summ["delta_x_mean"] == pytest.approx(np.mean(dx))
    assert summ["delta_x_var"] == pytest.approx(np.var(dx, ddof=1))
    assert summ["delta_x_std"] == pytest.approx(np.std(dx, ddof=1))
    assert summ["delta_x_sem"] == pytest.approx(np.std(dx, ddof=1) / 2.0)
    assert summ["delta_x_abs_mean"] == pytest.approx(np.mean(np.abs(dx)))
    assert summ["delta_x_mean_all"] == pytest.approx(np.mean(tab["delta_x"]))
    speed = tab["settling_speed"].to_numpy()
    assert summ["settling_speed_mean"] == pytest.approx(np.mean(speed))
    assert summ["settling_speed_std"] == pytest.approx(np.std(speed, ddof=1))
    assert summ["single_settling_speed"] is None
    assert summ["n_encounters"] == 1 and summ["fraction_met"] == 0.5
    # against the fiber alone: given as a number or as its run
    alone = float(collective.fiber_table(single)["settling_speed"].iloc[0])
    assert alone == pytest.approx(1.0, abs=0.01)  # a nearly rigid fiber falling broadside
    with_run = collective.suspension_summary(mixed, single)
    with_number = collective.suspension_summary(mixed, alone, table=tab)
    assert with_run["single_settling_speed"] == pytest.approx(alone)
    for s in (with_run, with_number):
        assert s["settling_speed_ratio_to_single"] == pytest.approx(np.mean(speed) / alone)
    # the doublet settles faster than a fiber alone
    assert with_run["settling_speed_ratio_to_single"] > 1.0


def test_summary_of_undecided_and_single_fibers() -> None:
    """Short runs leave fibers undecided; the trapping fraction then has no denominator. One
    fiber: no variance."""
    t = np.linspace(0.0, 1.0, 5)
    frames = [[_rod(0.0, 3.0 - 0.3 * tk), _rod(2.0, 3.0 - 0.3 * tk)] for tk in t]
    summ = collective.suspension_summary(_fake(frames, t))
    assert summ["n_undecided"] == 2 and summ["n_decided"] == 0
    assert summ["trapping_fraction"] is None and summ["trapping_fraction_of_contacts"] is None
    assert summ["n_exited"] == 0 and summ["delta_x_mean"] is None
    assert summ["delta_x_var_all"] == pytest.approx(0.0, abs=1e-24)
    assert summ["encounter_duration_mean"] is None
    one = collective.suspension_summary(_fake([[fr[0]] for fr in frames], t))
    assert one["delta_x_var_all"] is None and one["delta_x_mean_all"] == pytest.approx(0.0)
    json.dumps(one, allow_nan=False)


# ----------------------------------------------------------------------------------------------
# Sweeps
# ----------------------------------------------------------------------------------------------


def test_sweep_tables(tmp_path: Path) -> None:
    from fiberrs.sweep import run_cases

    scenes = [_scene([(0.1, 1.2), (2.0, 1.0)]), _scene(MIXED[:3])]
    sw = run_cases(
        scenes, tmp_path / "s", 6.0, 25, labels=["two", "three"], executor="serial", progress=False
    )
    table = collective.sweep_table(sw)
    assert table["run_id"].tolist() == sw.table["run_id"].tolist()
    assert table["label"].tolist() == ["two", "three"]
    assert table["n_fibers"].tolist() == [2, 3]
    for i in range(2):
        summ = collective.suspension_summary(sw.load(i))
        for key in ("delta_x_mean_all", "n_encounters", "settling_speed_mean", "n_glided"):
            assert table[key].iloc[i] == pytest.approx(summ[key])
    assert table["n_encounters"].tolist() == [0, 1]
    rows = collective.fiber_rows(sw)
    assert len(rows) == 5 and list(rows.columns) == ["run_id", *collective.FIBER_COLUMNS]
    assert (
        rows["run_id"].tolist()
        == [sw.table["run_id"].iloc[0]] * 2 + [sw.table["run_id"].iloc[1]] * 3
    )
    ref = collective.fiber_table(sw.load(1))
    np.testing.assert_allclose(rows["delta_x"].iloc[2:], ref["delta_x"])
    with_inputs = collective.fiber_rows(sw, inputs=True)
    assert with_inputs.columns[:2].tolist() == ["run_id", "label"]
    assert with_inputs["label"].tolist() == ["two"] * 2 + ["three"] * 3


# ----------------------------------------------------------------------------------------------
# Plots and movies
# ----------------------------------------------------------------------------------------------


def _rgba(c: Any) -> tuple[float, ...]:
    return tuple(np.round(np.asarray(to_rgba(c)), 6))


def test_plot_suspension(mixed: fiberrs.Result, trap: fiberrs.Result, tmp_path: Path) -> None:
    from matplotlib.collections import LineCollection

    arts = plot_suspension(mixed, k=20)
    ax = arts[0].axes
    colls = [a for a in arts if isinstance(a, LineCollection)]
    assert len(colls) == 4  # shapes and paths of the two outcomes present
    shapes, paths = colls[0::2], colls[1::2]
    assert [len(c.get_segments()) for c in shapes] == [1, 3]  # glided, no_contact
    for c, o in zip(shapes + paths, ["glided", "no_contact"] * 2, strict=True):
        assert {_rgba(x)[:3] for x in c.get_colors()} == {_rgba(OUTCOME_COLORS[o])[:3]}
    np.testing.assert_allclose(shapes[0].get_segments()[0], mixed.positions[20, :N_BEADS, :2])
    np.testing.assert_allclose(paths[1].get_segments()[2], _com(mixed, 3)[:21, :2])
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["glided (1)", "no_contact (3)"]
    assert ax.get_title() == "t / T = 5"
    ax.figure.savefig(tmp_path / "suspension.png")
    # a given table, the last frame, no trajectories; a trapped fiber in its own colour
    tab = collective.fiber_table(trap)
    arts = plot_suspension(trap, table=tab, trajectory=False)
    colls = [a for a in arts if isinstance(a, LineCollection)]
    assert len(colls) == 2
    assert {_rgba(x) for x in colls[0].get_colors()} == {_rgba(OUTCOME_COLORS["trapped"])}
    texts = [t.get_text() for t in arts[-1].get_texts()]
    assert texts == ["trapped (1)", "no_contact (2)"]
    assert len({_rgba(c) for c in OUTCOME_COLORS.values()}) == 4  # one colour per outcome


def test_plot_shift_histogram(mixed: fiberrs.Result, trap: fiberrs.Result) -> None:
    from matplotlib.patches import Polygon

    tab_m, tab_t = collective.fiber_table(mixed), collective.fiber_table(trap)
    one = plot_shift_histogram(tab_m, bins=5)
    assert len(one) == 1 and isinstance(one[0], Polygon)
    assert one[0].axes.get_legend() is None
    assert one[0].axes.get_xlabel() == r"$\Delta x/L$"
    # a list of a table and a Result (its table computed), labelled, over common edges
    edges = np.linspace(-0.5, 0.5, 11)
    arts = plot_shift_histogram([tab_m, trap], bins=edges, labels=["4 fibers", "3 fibers"])
    polys = [a for a in arts if isinstance(a, Polygon)]
    assert len(polys) == 2
    texts = [t.get_text() for t in arts[-1].get_texts()]
    assert texts == ["4 fibers (4)", "3 fibers (3)"]
    for poly, tab in zip(polys, (tab_m, tab_t), strict=True):
        counts, _ = np.histogram(tab["delta_x"], bins=edges)
        assert np.max(poly.get_xy()[:, 1]) == counts.max()  # the step outline's top
        assert poly.get_edgecolor() != polys[0].get_edgecolor() or poly is polys[0]
    # a dict: one histogram per key, only the fibers that exited
    arts = plot_shift_histogram({"a": tab_m, "b": tab_t}, exited_only=True, density=True)
    assert [t.get_text() for t in arts[-1].get_texts()] == ["a (4)", "b (2)"]


def _many_fibers(n: int = 12, m: int = 10, n_frames: int = 9) -> FakeResult:
    """``n`` straight fibers falling in a row past the obstacle (exact frames): those within
    reach of the obstacle hit it and pass through (they are not simulated)."""
    t = np.linspace(0.0, 8.0, n_frames)
    xs = np.linspace(-3.0, 3.0, n)
    frames = [[_rod(x, 2.0 - 0.6 * tk, n=m) for x in xs] for tk in t]
    res = _fake(frames, t)
    res.case.fibers = [SimpleNamespace(n_beads=m, radius=A, weight=1.0) for _ in range(n)]
    return res


def test_movie_and_figure_of_many_fibers(tmp_path: Path) -> None:
    from fiberrs.movie import MAX_FIBER_COLORED, make_movie, plot_figure
    from PIL import Image

    res = _many_fibers()
    assert analysis.n_fibers(res) > MAX_FIBER_COLORED
    outcomes = collective.fiber_table(res)["outcome"].tolist()
    assert len(set(outcomes)) >= 2
    out = make_movie(res, tmp_path / "many.gif", max_frames=2, dpi=80)
    with Image.open(out) as im:
        assert im.n_frames == 2
        im.seek(0)
        rgb = np.asarray(im.convert("RGB")).reshape(-1, 3).astype(int)
    for o in set(outcomes):  # the beads carry their outcome's colour
        want = np.round(np.asarray(to_rgba(OUTCOME_COLORS[o])[:3]) * 255)
        assert np.min(np.abs(rgb - want).sum(axis=1)) <= 24, o
    make_movie(res, tmp_path / "per_fiber.gif", max_frames=2, dpi=60, color_by="fiber")
    fig = plot_figure(res, ["suspension", "trajectory", "velocity", "tilt"])
    axes = fig.get_axes()
    assert axes[0].get_legend() is not None  # outcomes with counts
    assert all(ax.get_legend() is None for ax in axes[1:4])  # no legend of 12 fibers
    fig.savefig(tmp_path / "many.png", dpi=50)


# ----------------------------------------------------------------------------------------------
# Bad arguments
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"speed_tol": 0.0}, "speed_tol"),
        ({"speed_tol": "fast"}, "speed_tol"),
        ({"window": -1.0}, "window"),
        ({"theta_tol": 2.0}, "theta_tol"),
        ({"min_free_time": math.nan}, "min_free_time"),
        ({"exit_y": "bottom"}, "exit_y"),
        ({"exit_y": True}, "exit_y"),
    ],
)
def test_bad_options_are_refused(mixed: fiberrs.Result, kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ConfigError, match=rf"^{name}: must"):
        collective.fiber_table(mixed, **kwargs)
    with pytest.raises(ConfigError, match=rf"^{name}: must"):
        collective.suspension_summary(mixed, **kwargs)


def test_bad_arguments_are_refused(mixed: fiberrs.Result, tmp_path: Path) -> None:
    from fiberrs.movie import make_movie

    with pytest.raises(ConfigError, match=r"^res: must be a fiberrs.Result"):
        collective.fiber_table(object())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^single: must be a one-fiber"):
        collective.suspension_summary(mixed, mixed)
    with pytest.raises(ConfigError, match=r"^single: must be a finite number > 0"):
        collective.suspension_summary(mixed, -1.0)
    with pytest.raises(ConfigError, match=r"^single: must be a one-fiber"):
        collective.suspension_summary(mixed, "alone")  # type: ignore[arg-type]
    tab = collective.fiber_table(mixed)
    with pytest.raises(ConfigError, match=r"^table: must be the fiber_table of res"):
        collective.suspension_summary(mixed, table=tab.iloc[:2])
    with pytest.raises(ConfigError, match=r"^sweep_result: must be a fiberrs.SweepResult"):
        collective.sweep_table(tab)
    with pytest.raises(ConfigError, match=r"^sweep_result: must be"):
        collective.fiber_rows(object())
    with pytest.raises(ConfigError, match=r"^k: must be a frame index in \[-49, 48\]"):
        plot_suspension(mixed, k=49)
    with pytest.raises(ConfigError, match=r"^table: must be the fiber_table"):
        plot_suspension(mixed, table=tab.iloc[:3])
    with pytest.raises(ConfigError, match=r"^bins: must be an integer >= 1"):
        plot_shift_histogram(tab, bins=0)
    with pytest.raises(ConfigError, match=r"^bins: must be an integer >= 1"):
        plot_shift_histogram(tab, bins=[0.0, 0.0, 1.0])
    with pytest.raises(ConfigError, match=r"^labels: must hold one label per data set \(2\)"):
        plot_shift_histogram([tab, tab], labels=["one"])
    with pytest.raises(ConfigError, match=r"^column: must be a column of the fiber table"):
        plot_shift_histogram(tab, column="dx")
    with pytest.raises(ConfigError, match=r"^data: must hold at least one"):
        plot_shift_histogram([])
    with pytest.raises(ConfigError, match=r"^data: must be a fiber table"):
        plot_shift_histogram([tab, 3.0])
    with pytest.raises(ConfigError, match=r"^color_by: must be"):
        make_movie(mixed, tmp_path / "x.gif", color_by="speed")
