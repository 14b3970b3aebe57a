"""The Rust-native integrator reproduces the scipy path's physics (long: marked ``slow``).

Run with ``python -m pytest -m slow tests/python/test_integrator_physics.py``.

On the paper-like run, Set I, Set II, a trapped Fig. 6 case and a Fig. 5 row (Be = 100,
xi = 1, K from -0.6 to 0.6), the two integrators give the same classification, and the same
lateral shift delta x / L, exit angle theta(0) and extremes of V / V_perp to the tolerance that
rtol implies.

The check, per quantity: the two integrators converge to the same solution. Their
``rtol = 1e-8`` runs must agree to within the sum of the two integrators' errors at
``rtol = 1e-5`` (each measured as its deviation from its own ``rtol = 1e-8`` run). At the
default ``rtol = 1e-6`` each path then lies within its own measured error of that common
solution, so the two differ by at most the sum of their deviations at 1e-6 and the tight runs'
difference (reported in the assertion message). Each integrator's own deviation is used because
the error at a fixed rtol varies by an order of magnitude with the step sequence (measured on
the paper-like delta x: 1e-5 .. 3e-4 L at rtol = 1e-5 for the same method and a shape changed
by round-off). An earlier version compared the two values at 1e-6 directly against the
deviations at 1e-5, on the assumption that the error falls with rtol; it does not always for
one quantity: on the paper-like run (equilibrium shape computed afresh) scipy's own minimum of
V/V_perp deviates from its 1e-8 run by 1.1e-6 at rtol 1e-5 and by 3.5e-6 at 1e-6 (measured
2026-12-22). Frame-based quantities (theta at the leave frame, speeds from frame differences)
carry the same integration error, as the frames are the same times in both paths.
"""

from __future__ import annotations

import math
from typing import Any

import fiberrs
import numpy as np
import pytest
from fiberrs import Simulation, analysis, catalog

pytestmark = pytest.mark.slow


def _features(res: fiberrs.Result) -> dict[str, Any]:
    v = analysis.speed(res) / res.v_perp
    out: dict[str, Any] = {
        "outcome": analysis.classify(res),
        "v_max": float(np.max(v)),
        "v_min": float(np.min(v)),
    }
    if out["outcome"] == "glided":
        shift = analysis.lateral_shift(res, theta_tol=2e-3)
        if shift.converged:
            out["dx_over_L"] = shift.delta_x
        out["theta0"] = shift.theta0
    return out


def _run(case: fiberrs.Case, t_end: float, n_frames: int, integrator: str, rtol: float) -> Any:
    sim = Simulation(case, rtol=rtol, atol=1e-2 * rtol, integrator=integrator)
    res = sim.run(t_end, n_frames)
    assert res.status == "completed", res.message
    return _features(res)


def _compare(case: fiberrs.Case, t_end: float, n_frames: int) -> dict[str, Any]:
    runs = {
        (integrator, rtol): _run(case, t_end, n_frames, integrator, rtol)
        for integrator in ("scipy", "rust")
        for rtol in (1e-5, 1e-6, 1e-8)
    }
    scipy, rust = runs["scipy", 1e-6], runs["rust", 1e-6]
    assert {r["outcome"] for r in runs.values()} == {scipy["outcome"]}
    assert rust.keys() == scipy.keys()
    for key in scipy.keys() - {"outcome"}:
        band = sum(abs(runs[i, 1e-5][key] - runs[i, 1e-8][key]) for i in ("scipy", "rust"))
        # a quantity the integration error does not move at all still gets round-off room
        band = max(band, 1e-9 * max(1.0, abs(scipy[key])))
        tight = abs(runs["rust", 1e-8][key] - runs["scipy", 1e-8][key])
        default = abs(rust[key] - scipy[key])
        assert tight <= band, (key, "rtol 1e-8 runs differ by", tight, "band", band, default)
    return scipy


def _named(name: str) -> tuple[fiberrs.Case, float, int]:
    entry = catalog.case_file(name)
    return entry.to_case(), entry.run.t_end, entry.run.frame_count


def test_paper_like_run() -> None:
    case, _, _ = _named("paper-like")
    got = _compare(case, 120.0, 481)
    assert got["outcome"] == "glided" and got["theta0"] < math.pi / 6


def test_set1_gliding() -> None:
    got = _compare(*_named("set1-gliding"))
    assert got["v_max"] > 1.1  # the overshoot after release (Fig. 2)


def test_set2_trapping() -> None:
    got = _compare(*_named("set2-trapping"))
    assert got["outcome"] == "trapped"


def test_a_trapped_fig6_case() -> None:
    case, t_end, n_frames = _named("fig6-trapping")
    got = _compare(case.replace(Be=100.0, K=-0.3, Dx_over_L=0.0), t_end, n_frames)
    assert got["outcome"] == "trapped"


@pytest.mark.parametrize("K", [-0.6, -0.3, 0.0, 0.3, 0.6])
def test_fig5_row(K: float) -> None:
    case, _, _ = _named("paper-like")
    _compare(case.replace(K=K), 150.0, 601)
