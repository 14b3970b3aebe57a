"""Statistics over ensembles of stochastic runs (:mod:`fiberrs.analysis.ensemble`): the
intervals against scipy and hand-computed values, the Kaplan–Meier estimate against a worked
example and the exponential law, the per-group table, and one small Brownian ensemble through
a sweep to that table and its plots.

Statistical checks and their false-failure rates (every draw uses a fixed seed, so a test
either always passes or always fails; the rate is how likely a correct estimator would fail
with some other seed):

* the Kaplan–Meier estimate of censored exponential times at four times, each within 5
  Greenwood standard errors of ``exp(-t)`` (asymptotically normal): at most
  ``4 x 5.7e-7 = 2.3e-6``;
* the coverage of the 95 % band over ``N_REP`` independent samples: the count of covering
  samples is binomial, judged at 5 of its standard deviations: ``5.7e-7`` (plus the finite-
  sample deviation of the band's coverage from 95 %, below 1 % at this size, which moves the
  bound by less than one standard deviation).
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from fiberrs import Case, ConfigError
from fiberrs.analysis import ensemble
from fiberrs.analysis.ensemble import (
    CensoredTimes,
    ensemble_table,
    first_passage_time,
    first_passage_times,
    kaplan_meier,
    mean_interval,
    proportion_interval,
    residence_times,
    run_table,
    survival_curves,
    table_times,
)
from scipy import stats
from support import cli

pd = pytest.importorskip("pandas")

#: Samples of the band's coverage test.
N_REP = 400


# ----------------------------------------------------------------------------------------------
# A probability
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["wilson", "clopper-pearson"])
def test_proportion_interval_is_scipys(method: str) -> None:
    scipy_method = {"wilson": "wilson", "clopper-pearson": "exact"}[method]
    for n in (1, 2, 3, 8, 20, 101, 1000):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            for c in (0.9, 0.95, 0.99):
                p = proportion_interval(k, n, confidence=c, method=method)
                ref = stats.binomtest(k, n).proportion_ci(c, method=scipy_method)
                assert p.estimate == k / n
                assert p.low == pytest.approx(ref.low, abs=1e-12), (k, n, c)
                assert p.high == pytest.approx(ref.high, abs=1e-12), (k, n, c)


def test_proportion_interval_names_bad_input() -> None:
    with pytest.raises(ConfigError, match="trials: must be an integer >= 1"):
        proportion_interval(0, 0)
    with pytest.raises(ConfigError, match=r"successes: must be an integer in \[0, trials = 3\]"):
        proportion_interval(4, 3)
    with pytest.raises(ConfigError, match="successes: must be an integer >= 0"):
        proportion_interval(1.5, 3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"confidence: must lie in \(0, 1\)"):
        proportion_interval(1, 3, confidence=1.0)
    with pytest.raises(ConfigError, match="method: must be one of 'wilson', 'clopper-pearson'"):
        proportion_interval(1, 3, method="wald")


# ----------------------------------------------------------------------------------------------
# A mean
# ----------------------------------------------------------------------------------------------


def test_mean_interval_t_and_bootstrap() -> None:
    """The t interval is scipy's exactly. The percentile bootstrap of a normal sample's mean
    (200 values, 9,999 resamples) has ends within 10 % of the t interval's width of the t
    ends: their difference is the bootstrap's O(1/n) bias plus a Monte-Carlo error of about
    1 % of the width, so 10 % is about 10 of its standard deviations (false-failure rate far
    below 1e-6)."""
    rng = np.random.default_rng(3)
    x = rng.normal(0.3, 0.1, size=200)
    m = mean_interval(x, confidence=0.9)
    lo, hi = stats.t.interval(0.9, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    assert (m.n, m.mean, m.std) == (200, pytest.approx(x.mean()), pytest.approx(x.std(ddof=1)))
    assert (m.low, m.high) == (pytest.approx(lo, rel=1e-12), pytest.approx(hi, rel=1e-12))
    b = mean_interval(x, confidence=0.9, method="bootstrap", seed=5)
    assert b == mean_interval(x, confidence=0.9, method="bootstrap", seed=5)  # reproducible
    # the percentile bootstrap of a normal mean is the t interval to O(1/sqrt(resamples))
    assert b.low == pytest.approx(m.low, abs=0.1 * (m.high - m.low))
    assert b.high == pytest.approx(m.high, abs=0.1 * (m.high - m.low))
    same = mean_interval([0.2, 0.2, 0.2], method="bootstrap")
    assert (same.low, same.high) == (pytest.approx(0.2), pytest.approx(0.2))
    with pytest.raises(ConfigError, match="values: must be finite"):
        mean_interval([0.1, math.nan])
    with pytest.raises(ConfigError, match="values: must hold at least 2 values"):
        mean_interval([0.1])
    with pytest.raises(ConfigError, match="method: must be one of 't', 'bootstrap'"):
        mean_interval([0.1, 0.2], method="z")


# ----------------------------------------------------------------------------------------------
# Kaplan-Meier
# ----------------------------------------------------------------------------------------------


def test_kaplan_meier_worked_example() -> None:
    """1, 2, 2+, 3, 4+, 5 (``+`` censored), by hand: at risk 6, 5, 3, 1; S = 5/6, 2/3, 4/9,
    0; Greenwood sums 1/30, 1/30 + 1/20, ... + 1/6."""
    km = kaplan_meier([1, 2, 2, 3, 4, 5], [True, True, False, True, False, True])
    np.testing.assert_array_equal(km.time, [1, 2, 3, 5])
    np.testing.assert_array_equal(km.n_at_risk, [6, 5, 3, 1])
    np.testing.assert_array_equal(km.n_events, [1, 1, 1, 1])
    np.testing.assert_array_equal(km.censored_times, [2, 4])
    surv = np.array([5 / 6, 2 / 3, 4 / 9, 0.0])
    np.testing.assert_allclose(km.survival, surv, rtol=1e-15)
    green = np.cumsum([1 / 30, 1 / 20, 1 / 6])
    np.testing.assert_allclose(km.std_error[:3], surv[:3] * np.sqrt(green), rtol=1e-14)
    assert km.std_error[3] == 0.0 and km.low[3] == km.high[3] == 0.0  # S = 0: undefined
    z = stats.norm.ppf(0.975)
    sigma = np.sqrt(green) / np.abs(np.log(surv[:3]))
    np.testing.assert_allclose(km.low[:3], surv[:3] ** np.exp(z * sigma), rtol=1e-13)
    np.testing.assert_allclose(km.high[:3], surv[:3] ** np.exp(-z * sigma), rtol=1e-13)
    plain = kaplan_meier([1, 2, 2, 3, 4, 5], [1, 1, 0, 1, 0, 1], transform="plain")
    np.testing.assert_allclose(plain.low[:3], np.clip(surv[:3] - z * km.std_error[:3], 0, 1))
    np.testing.assert_allclose(plain.high[:3], np.clip(surv[:3] + z * km.std_error[:3], 0, 1))
    np.testing.assert_allclose(
        km.at([0.5, 1.0, 2.5, 4.9, 5.0, 6.0]), [1, 5 / 6, 2 / 3, 4 / 9, 0, np.nan]
    )
    assert km.median == 3.0
    low, med, high = km.quantile(0.5)
    assert low == km.time[np.flatnonzero(km.low <= 0.5)[0]] and high == 5.0 and med == 3.0
    # all events, no censoring: the empirical survival function
    full = kaplan_meier(CensoredTimes(np.array([3.0, 1.0, 2.0, 2.0]), np.ones(4, bool)))
    np.testing.assert_allclose(full.survival, [0.75, 0.25, 0.0])
    # nothing observed: S = 1 throughout, the median not reached
    none = kaplan_meier([1.0, 2.0], [False, False])
    assert none.time.size == 0 and none.quantile(0.5) == (math.inf, math.inf, math.inf)


def test_kaplan_meier_names_bad_input() -> None:
    with pytest.raises(ConfigError, match="durations: must be >= 0"):
        kaplan_meier([-1.0, 2.0])
    with pytest.raises(ConfigError, match="durations: must be finite"):
        kaplan_meier([math.inf, 2.0])
    with pytest.raises(ConfigError, match=r"observed: must hold one flag per duration \(2\)"):
        kaplan_meier([1.0, 2.0], [True])
    with pytest.raises(ConfigError, match="durations: must hold at least one time"):
        kaplan_meier([])
    with pytest.raises(ConfigError, match="transform: must be one of"):
        kaplan_meier([1.0], transform="arcsine")
    with pytest.raises(ConfigError, match=r"q: must lie in \(0, 1\)"):
        kaplan_meier([1.0]).quantile(1.0)


def _censored_exponential(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Event times of rate 1, censored by independent times of rate 1/2 and at t = 3."""
    t = rng.exponential(1.0, n)
    c = np.minimum(rng.exponential(2.0, n), 3.0)
    return np.minimum(t, c), t <= c


def test_kaplan_meier_recovers_the_exponential_law() -> None:
    """4,000 censored exponential times (a third censored): ``S(t)`` within 5 Greenwood
    standard errors of ``exp(-t)`` at four times (false-failure rate < 2.3e-6)."""
    d, o = _censored_exponential(np.random.default_rng(12), 4000)
    assert 0.25 < 1 - o.mean() < 0.45
    km = kaplan_meier(d, o)
    for t in (0.25, 0.5, 1.0, 2.0):
        k = int(np.searchsorted(km.time, t, side="right")) - 1
        assert abs(km.survival[k] - math.exp(-t)) < 5 * km.std_error[k], t
    assert km.median == pytest.approx(math.log(2), abs=0.05)


def test_kaplan_meier_band_covers_at_its_confidence() -> None:
    """The 95 % log-log band at t = 1 over N_REP samples of 100 covers ``exp(-1)`` in a
    binomial(N_REP, 0.95) count of them, within 5 standard deviations (false-failure rate
    5.7e-7, see the module docstring)."""
    rng = np.random.default_rng(2027)
    covers = 0
    for _ in range(N_REP):
        km = kaplan_meier(*_censored_exponential(rng, 100))
        k = int(np.searchsorted(km.time, 1.0, side="right")) - 1
        covers += int(km.low[k] <= math.exp(-1.0) <= km.high[k])
    mean, sd = 0.95 * N_REP, math.sqrt(N_REP * 0.95 * 0.05)
    assert abs(covers - mean) < 5 * sd, covers


# ----------------------------------------------------------------------------------------------
# Times of runs, tables
# ----------------------------------------------------------------------------------------------


def _fake_run(tops: list[float]) -> SimpleNamespace:
    """A two-bead fiber whose upper bead is at ``tops`` (one per frame, 0.5 T apart) above an
    obstacle bead of radius 0.1 at the origin (lowest surface y = -0.1)."""
    y = np.asarray(tops, dtype=float)
    pos = np.zeros((y.size, 2, 3))
    pos[:, 0, 1], pos[:, 1, 1] = y, y - 0.05
    return SimpleNamespace(
        times=0.5 * np.arange(y.size) + 1.0,
        positions=pos,
        obstacle_positions=np.zeros((1, 3)),
        obstacle_radii=np.array([0.1]),
    )


def test_first_passage_time() -> None:
    run = _fake_run([0.5, 0.0, -0.1, -0.35, -0.6])
    assert first_passage_time(run) == (1.0, True)  # y_top = -0.1 at t = 2.0, 1 T after the start
    assert first_passage_time(run, depth=0.2) == (1.5, True)
    assert first_passage_time(run, depth=1.0) == (2.0, False)  # censored at the end
    times = first_passage_times([run, _fake_run([0.5, 0.4])], depth=0.2)
    np.testing.assert_array_equal(times.durations, [1.5, 0.5])
    np.testing.assert_array_equal(times.observed, [True, False])
    with pytest.raises(ConfigError, match="depth: must be a finite number"):
        first_passage_time(run, depth=math.nan)
    run.obstacle_positions, run.obstacle_radii = np.zeros((0, 3)), np.zeros(0)
    with pytest.raises(ValueError, match="no obstacle"):
        first_passage_time(run)


def _table() -> pd.DataFrame:
    """Two ensembles of five runs: kT = 1e-3 (two trapped, one still held at the end,
    censored) and kT = 2e-3 (one failed run, left out)."""
    return pd.DataFrame(
        {
            "kT": [1e-3] * 5 + [2e-3] * 5,
            "seed": list(range(5)) * 2,
            "status": ["completed"] * 9 + ["failed"],
            "outcome": ["trapped", "glided", "glided", "trapped", "glided"]
            + ["glided", "glided", "no_contact", "undecided", None],
            "first_contact_time": [1.0, 1.0, 1.2, 0.8, 1.1, 1.0, 1.3, None, 1.0, None],
            "leave_time": [None, 2.0, 2.5, None, 3.0, 2.0, 2.2, None, None, None],
            "residence_time": [9.0, 1.0, 1.3, 9.2, 1.9, 1.0, 0.9, None, 4.0, None],
            "shift_delta_x": [0.0, 0.2, 0.3, 0.0, 0.25, 0.2, 0.4, None, None, None],
        }
    )


def test_ensemble_table_statistics() -> None:
    tab = ensemble_table(_table(), by=["kT"], confidence=0.9, method="clopper-pearson")
    a, b = (tab.iloc[i] for i in range(2))
    assert list(tab["kT"]) == [1e-3, 2e-3]
    assert (a["n_runs"], a["n_completed"], a["n_trapped"], a["n_glided"]) == (5, 5, 2, 3)
    assert (b["n_runs"], b["n_completed"], b["n_no_contact"], b["n_undecided"]) == (5, 4, 1, 1)
    p = proportion_interval(2, 5, confidence=0.9, method="clopper-pearson")
    assert (a["p_trapped"], a["p_trapped_low"], a["p_trapped_high"]) == (0.4, p.low, p.high)
    assert b["p_trapped"] == 0.0 and b["p_trapped_low"] == 0.0
    # residence: five runs touched, the two trapped ones censored at 9.0 and 9.2
    km = kaplan_meier([9.0, 1.0, 1.3, 9.2, 1.9], [False, True, True, False, True], confidence=0.9)
    assert (a["n_residence"], a["n_residence_observed"]) == (5, 3)
    assert (a["residence_median_low"], a["residence_median"], a["residence_median_high"]) == (
        km.quantile(0.5)
    )
    assert a["residence_median"] == 1.9
    # kT = 2e-3: three touched (the undecided run is still in contact: censored at 4.0)
    assert (b["n_residence"], b["n_residence_observed"], b["residence_median"]) == (3, 2, 1.0)
    # shifts of the glided runs only (the trapped runs' 0.0 is no shift)
    m = mean_interval([0.2, 0.3, 0.25], confidence=0.9)
    assert a["n_shift"] == 3
    assert (a["shift_mean"], a["shift_mean_low"], a["shift_mean_high"]) == pytest.approx(
        (m.mean, m.low, m.high)
    )
    with pytest.raises(ConfigError, match="what: must be one of 'residence', 'first_passage'"):
        table_times(_table(), "contact")
    with pytest.raises(ConfigError, match="table: must have a column 'first_passage_time'"):
        table_times(_table(), "first_passage")
    failed = pd.DataFrame({"kT": [1e-3], "status": ["failed"], "outcome": [None]})
    none = ensemble_table(failed, by="kT").iloc[0]  # every run failed: no summary columns
    assert (none["n_completed"], none["n_residence"]) == (0, 0)
    assert math.isnan(none["p_trapped"]) and math.isnan(none["residence_median"])
    whole = ensemble_table(_table())
    assert len(whole) == 1 and whole["n_runs"].iloc[0] == 10 and whole["n_trapped"].iloc[0] == 2
    with pytest.raises(ConfigError, match="by: must name columns of the table, no column 'Pe'"):
        ensemble_table(_table(), by="Pe")
    with pytest.raises(ConfigError, match="shift_method: must be one of"):
        ensemble_table(_table(), shift_method="median")


# ----------------------------------------------------------------------------------------------
# A real ensemble through a sweep
# ----------------------------------------------------------------------------------------------

#: A small fiber released just above a small post, centred (deterministically it would stay
#: on it) and off-centre (it glides off): 16 runs of 8 T with the stochastic step dt = 0.005 T
#: at kT = 3e-3 W L^2 (Pe = 333), about 3 s in all.
NEAR = {
    "n_beads": 12,
    "Be": 50.0,
    "xi": 2.0,
    "alpha": 2.0,
    "ds_over_C": 0.05,
    "Dx_over_L": 0.0,
    "Dy_over_L": 0.4,
    "initial_shape": "straight",
}
#: The classifier's options for these noisy runs: the frame-difference speed of a fiber held
#: on the post is noise (0.2 - 1.9 V_perp here), so "trapped" asks for contact in every frame
#: of the last 3 T only (the speed test disabled by a large tolerance).
NOISY = {"speed_tol": 100.0, "window": 3.0}


@pytest.fixture(scope="module")
def seed_sweep(tmp_path_factory: pytest.TempPathFactory) -> Any:
    pytest.importorskip("pyarrow")
    from fiberrs.config import config_from_objects
    from fiberrs.sweep import sweep

    base = config_from_objects(Case(**NEAR, kT=3e-3, seed=0), t_end=8.0, n_frames=41, dt=0.005)
    store = tmp_path_factory.mktemp("ensemble") / "store"
    grid = {"Dx_over_L": [0.0, 0.2], "seed": list(range(1, 9))}
    return sweep(base, grid, store, executor="serial", progress=False)


def test_a_seed_sweep_gives_the_ensemble_table(seed_sweep: Any) -> None:
    res = seed_sweep
    assert res.counts == {"completed": 16}, res.table
    table = res.table
    stored = res.ensembles()  # the stored summaries (default classifier options)
    assert list(stored["Dx_over_L"]) == [0.0, 0.2] and list(stored["n_runs"]) == [8, 8]
    for _, row in stored.iterrows():
        runs = table[table["Dx_over_L"] == row["Dx_over_L"]]
        for o in ("trapped", "glided", "undecided", "no_contact"):
            assert row[f"n_{o}"] == int((runs["outcome"] == o).sum())
    tab = res.ensembles(depth=0.0, summary_options=NOISY)
    results = res.results()
    direct = run_table(results, depth=0.0, summary_options=NOISY)
    again = ensemble_table(direct, by="Dx_over_L")
    pd.testing.assert_frame_equal(
        again.drop(columns="Dx_over_L"), tab.drop(columns="Dx_over_L"), check_dtype=False
    )
    centred, off = tab.iloc[0], tab.iloc[1]
    # the seeds are fixed, but another floating-point path (CPU, SIMD) changes the noisy
    # trajectories: these hold for any seeds but with probabilities ~1e-3 (3 of the 8 centred
    # runs left the post by 8 T here, all 8 off-centre ones glided)
    assert centred["n_residence_observed"] < centred["n_residence"] == 8  # some still held
    assert off["n_glided"] == off["n_shift"] > 0
    for row in (centred, off):
        p = proportion_interval(int(row["n_trapped"]), 8)
        assert (row["p_trapped"], row["p_trapped_low"], row["p_trapped_high"]) == p[2:5]
        assert row["n_first_passage"] == 8
    # a run still in contact at its last frame is censored, one that left is observed; the
    # table's times are the results' own
    times = residence_times(results[:8])
    contact_at_end = [bool(r.system.obstacle_contacts(r.positions)[-1].any()) for r in results]
    np.testing.assert_array_equal(times.observed, ~np.array(contact_at_end[:8]))
    from_table = table_times(direct[direct["Dx_over_L"] == 0.0])
    np.testing.assert_array_equal(from_table.durations, times.durations)
    np.testing.assert_array_equal(from_table.observed, times.observed)
    passage = table_times(direct, "first_passage")
    np.testing.assert_array_equal(passage.durations, first_passage_times(results).durations)
    km = kaplan_meier(times)
    assert (centred["residence_median_low"], centred["residence_median"]) == km.quantile(0.5)[:2]
    shifts = direct[(direct["Dx_over_L"] == 0.2) & (direct["outcome"] == "glided")]
    m = mean_interval(shifts["shift_delta_x"].to_numpy(float))
    assert (off["shift_mean"], off["shift_mean_low"]) == pytest.approx((m.mean, m.low))
    with pytest.raises(ConfigError, match="over: must be an axis of the sweep"):
        res.ensembles(over="Be")
    with pytest.raises(ConfigError, match="summary_options: keys must be among fiber, "):
        res.ensembles(summary_options={"speed": 1.0})


def test_the_ensembles_command(seed_sweep: Any, env: dict[str, str], tmp_path: Any) -> None:
    out = tmp_path / "ens.csv"
    proc = cli(
        "ensembles", seed_sweep.store, "--speed-tol", "100", "--window", "3", "-o", out, env=env
    )
    assert proc.returncode == 0, proc.stderr
    assert "p_trapped_high" in proc.stdout
    tab = pd.read_csv(out)
    ref = seed_sweep.ensembles(summary_options=NOISY)
    np.testing.assert_allclose(tab["p_trapped_high"], ref["p_trapped_high"].astype(float))
    proc = cli("ensembles", seed_sweep.store, "--over", "kT", env=env)
    assert proc.returncode == 2 and "over: must be an axis of the sweep" in proc.stderr
    proc = cli("ensembles", seed_sweep.store, "--speed-tol", "-1", env=env)
    assert proc.returncode == 2 and "--speed-tol" in proc.stderr and "Traceback" not in proc.stderr


def test_ensemble_plots(seed_sweep: Any) -> None:
    pytest.importorskip("matplotlib")
    from fiberrs.plotting import plot_shift_distribution, plot_survival, plot_trapping_map
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    results = seed_sweep.results()
    table = run_table(results, summary_options=NOISY)
    fig = Figure(figsize=(12, 3))
    ax1, ax2, ax3 = fig.subplots(1, 3)
    curves = survival_curves(table, by="Dx_over_L")
    assert list(curves) == ["Dx_over_L = 0.0", "Dx_over_L = 0.2"]
    assert curves["Dx_over_L = 0.2"].survival.tolist() == (
        kaplan_meier(residence_times(results[8:])).survival.tolist()
    )
    art = plot_survival(curves, ax1)
    assert sum(isinstance(a, PolyCollection) for a in art) == 2  # one band per curve
    plot_shift_distribution(table, by="Dx_over_L", ax=ax2)
    out = plot_trapping_map(table, x="Dx_over_L", y="Be", ax=ax3, interval=True)
    assert len(out["texts"]) == 2 and "[" in out["texts"][0].get_text()
    with pytest.raises(ConfigError, match="curves: must be a SurvivalCurve"):
        plot_survival([1.0], ax1)  # type: ignore[list-item]


def test_a_deterministic_map_becomes_a_probability_map() -> None:
    """kT = 0: one run per (K, Be) cell, 0 or 1; kT = 1e-3: eight seeds per cell, each cell
    P(trap) with its Wilson interval."""
    pytest.importorskip("matplotlib")
    from fiberrs.plotting import plot_trapping_maps

    rows = []
    for K in (-0.3, 0.3):
        for Be in (50.0, 200.0):
            rows.append(
                {
                    "kT": 0.0,
                    "K": K,
                    "Be": Be,
                    "status": "completed",
                    "outcome": "trapped" if K < 0 else "glided",
                }
            )
            for seed in range(8):
                trapped = seed < (6 if K < 0 else 1 + int(Be > 100))
                rows.append(
                    {
                        "kT": 1e-3,
                        "K": K,
                        "Be": Be,
                        "status": "completed",
                        "seed": seed,
                        "outcome": "trapped" if trapped else "glided",
                    }
                )
    maps = plot_trapping_maps(pd.DataFrame(rows), x="K", y="Be", by="kT")
    assert list(maps) == [0.0, 1e-3]
    det = sorted(t.get_text() for t in maps[0.0]["texts"])
    assert det == ["0.00\n[0.00, 0.79]\n(1)"] * 2 + ["1.00\n[0.21, 1.00]\n(1)"] * 2
    p = proportion_interval(6, 8)
    texts = [t.get_text() for t in maps[1e-3]["texts"]]
    assert f"{p.estimate:.2f}\n[{p.low:.2f}, {p.high:.2f}]\n(8)" in texts
    assert maps[0.0]["colorbar"] is None and maps[1e-3]["colorbar"] is not None
    with pytest.raises(ConfigError, match="by: must name a column of the table"):
        plot_trapping_maps(pd.DataFrame(rows), x="K", y="Be", by="Pe")


def test_module_doc_names_its_functions() -> None:
    assert ensemble.__doc__ is not None
    for name in ("proportion_interval", "mean_interval", "kaplan_meier", "ensemble_table"):
        assert name in ensemble.__doc__


def test_module_examples_run() -> None:
    import doctest

    result = doctest.testmod(ensemble, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 5 and result.failed == 0
