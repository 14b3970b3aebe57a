"""The Rust-native integrator (``Simulation(integrator="rust")``) against scipy's BDF, the
reference: the same trajectory to the tolerance, the same callbacks, failures and statistics,
and the integrator as a parameter of files, sweeps and the command line.

The agreement band is derived from the method: each integrator's global error at the default
``rtol = 1e-6`` is bounded by its own change of the trajectory between ``rtol = 1e-5`` and
``rtol = 1e-8`` (the error falls with rtol, so the looser run's deviation bounds the default
one's); the two trajectories differ by at most the sum of the two bounds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import fiberrs
import numpy as np
import pytest
from cases import FAST
from fiberrs import Simulation, errors, run_store
from fiberrs.config import config_from_objects, load_case_toml, parse_case_toml
from fiberrs.io import read_run
from fiberrs.simulation import SolverStats, StepInfo
from fiberrs.sweep_spec import run_id

T_END, N_FRAMES = 4.0, 21


def _run(integrator: str, rtol: float = 1e-6, **case: Any) -> fiberrs.Result:
    case_ = fiberrs.Case(**{**FAST, **case})
    sim = Simulation(case_, rtol=rtol, atol=1e-2 * rtol, integrator=integrator)
    return sim.run(T_END, N_FRAMES)


def _deviation(a: fiberrs.Result, b: fiberrs.Result) -> float:
    return float(np.max(np.abs(a.positions - b.positions)))


@pytest.fixture(scope="module")
def band() -> float:
    """The sum of the two integrators' error bounds at rtol = 1e-6 (module docstring), in L."""
    return sum(_deviation(_run(i, 1e-5), _run(i, 1e-8)) for i in ("scipy", "rust"))


def test_same_trajectory_to_the_tolerance(band: float) -> None:
    scipy, rust = _run("scipy"), _run("rust")
    assert rust.status == scipy.status == "completed"
    np.testing.assert_array_equal(rust.times, scipy.times)
    assert 0.0 < _deviation(rust, scipy) <= band
    # the band is meaningful: the integration error is small on the scale of the motion
    assert band < 1e-2 * float(np.ptp(scipy.positions[:, :, 1]))


def test_error_falls_with_rtol() -> None:
    reference = _run("scipy", 1e-10)
    coarse = _deviation(_run("rust", 1e-5), reference)
    fine = _deviation(_run("rust", 1e-8), reference)
    assert fine < coarse / 10.0, (coarse, fine)


def test_statistics_have_the_same_keys() -> None:
    res = _run("rust")
    assert set(res.stats.as_dict()) == set(SolverStats().as_dict())
    s = res.stats
    assert s.n_steps > 0 and s.n_rhs >= s.n_steps and 0 < s.n_jacobian <= s.n_lu
    assert s.wall_time > 0.0


def test_callbacks_frames_and_steps() -> None:
    sim = Simulation(fiberrs.Case(**FAST), integrator="rust")
    frames: list[tuple[int, float]] = []
    steps: list[StepInfo] = []
    res = sim.run(
        T_END,
        N_FRAMES,
        on_frame=lambda k, t, pos: frames.append((k, t)),
        on_step=steps.append,
    )
    assert frames == [(k, t) for k, t in enumerate(np.linspace(0.0, T_END, N_FRAMES))]
    assert len(steps) == res.stats.n_steps
    assert all(isinstance(s, StepInfo) and 1 <= s.order <= 5 and s.h_abs > 0 for s in steps)
    assert steps[-1].t == T_END and np.all(np.diff([s.t for s in steps]) > 0)


def test_max_step_bounds_every_step() -> None:
    sim = Simulation(fiberrs.Case(**FAST), integrator="rust")
    times: list[float] = []
    sim.run(1.0, 3, max_step=0.01, on_step=lambda s: times.append(s.t))
    assert np.max(np.diff([0.0, *times])) <= 0.01 * (1 + 1e-9)
    assert times[-1] == 1.0


def test_resume_from_a_frame() -> None:
    sim = Simulation(fiberrs.Case(**FAST), integrator="rust")
    first = sim.run(2.0, 11)
    rest = sim.run(T_END, 11, t_start=2.0, start_positions=first.positions[-1])
    assert rest.times[0] == 2.0 and rest.times[-1] == T_END
    np.testing.assert_array_equal(rest.positions[0], first.positions[-1])


def test_callback_exceptions_propagate_unchanged() -> None:
    sim = Simulation(fiberrs.Case(**FAST), integrator="rust")

    def boom(k: int, t: float, pos: np.ndarray) -> None:
        if k == 3:
            raise LookupError("from the callback")

    with pytest.raises(LookupError, match="from the callback"):
        sim.run(T_END, N_FRAMES, on_frame=boom)


@pytest.mark.parametrize("integrator", ["scipy", "rust"])
def test_keyboard_interrupt_carries_the_frames(integrator: str) -> None:
    sim = Simulation(fiberrs.Case(**FAST), integrator=integrator)

    def stop(k: int, t: float, pos: np.ndarray) -> None:
        if k == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        sim.run(T_END, N_FRAMES, on_frame=stop)
    res = info.value.result  # type: ignore[attr-defined]
    # frame 5 was recorded before its callback raised, as with scipy
    assert res.status == "interrupted" and res.n_frames == 6


def test_penetration_is_the_same_failure() -> None:
    def fail(integrator: str) -> fiberrs.Result:
        sim = Simulation(fiberrs.Case(**FAST, repulsion_ratio=0.0), integrator=integrator)
        return sim.run(8.0, 31, raise_on_failure=False)

    scipy, rust = fail("scipy"), fail("rust")
    assert rust.status == "failed" and "beads penetrated to r/(a_i+a_j) = " in rust.message
    assert rust.n_frames == scipy.n_frames
    with pytest.raises(errors.ContactPenetrationError) as info:
        Simulation(fiberrs.Case(**FAST, repulsion_ratio=0.0), integrator="rust").run(8.0, 31)
    assert info.value.result.n_frames == rust.n_frames


@pytest.mark.parametrize("integrator", ["scipy", "rust"])
def test_an_obstacle_solve_failure_is_named(integrator: str) -> None:
    # 200 obstacle beads: two preconditioner blocks, so one iteration cannot converge
    params = {**FAST, "ds_over_C": 0.005}
    case = fiberrs.Case(**params, obstacle_solver="iterative", solver_max_iterations=1)
    with pytest.raises(errors.ObstacleSolveError, match="did not converge") as info:
        Simulation(case, integrator=integrator).run(T_END, N_FRAMES)
    err = info.value
    assert isinstance(err.__cause__, errors.SolverConvergenceError)
    assert err.result.status == "failed" and err.result.n_frames == 1 and err.time == 0.0


def test_bad_integrator_names_the_parameter() -> None:
    with pytest.raises(errors.ConfigError, match="integrator: must be one of 'scipy', 'rust'"):
        Simulation(fiberrs.Case(**FAST), integrator="lsoda")


def test_a_python_flow_needs_scipy() -> None:
    flow = fiberrs.flow.CallableFlow(lambda r: (np.zeros_like(r), np.zeros((len(r), 3, 3))))
    case = fiberrs.Case(**FAST, weight=1.0, flow=flow)
    with pytest.raises(errors.ConfigError, match="integrator: must be 'scipy' with a CallableFlow"):
        Simulation(case, integrator="rust", planar=False)


def test_toml_round_trip_and_run_identity(tmp_path: Path) -> None:
    case = fiberrs.Case(**FAST)
    scipy = config_from_objects(case, t_end=T_END)
    rust = config_from_objects(case, t_end=T_END, integrator="rust")
    assert scipy.solver.integrator == "scipy" and rust.solver.integrator == "rust"
    path = tmp_path / "case.toml"
    path.write_text(rust.to_toml())
    back = load_case_toml(path)
    assert back.solver.integrator == "rust"
    assert Simulation.from_case_file(back).integrator == "rust"
    # the integrator is how, not what: a run may be resumed and a store completed with the other
    assert run_id(rust) == run_id(scipy)
    assert json.dumps(rust.canonical(), sort_keys=True) == json.dumps(
        scipy.canonical(), sort_keys=True
    )
    assert scipy.with_integrator("rust").solver.integrator == "rust"
    with pytest.raises(errors.ConfigError, match="integrator"):
        scipy.with_integrator("euler")
    bad = tmp_path / "bad.toml"
    bad.write_text(rust.to_toml().replace('integrator = "rust"', 'integrator = "rk4"'))
    with pytest.raises(errors.ConfigError, match="integrator"):
        load_case_toml(bad)


def test_sweep_with_the_rust_integrator(tmp_path: Path) -> None:
    base = fiberrs.Case(**FAST)
    grid = {"Dx_over_L": [0.0, 0.2]}
    common: dict[str, Any] = dict(t_end=2.0, n_frames=5, executor="serial", progress=False)
    rust = fiberrs.sweep(base, grid, tmp_path / "store", integrator="rust", **common)
    assert set(rust.table["status"]) == {"completed"}
    for i in range(2):
        stored = read_run(rust.run_dir(i) / run_store.RUNFILE)
        assert parse_case_toml(stored.case_toml).solver.integrator == "rust"
    # the same store asked with scipy is complete: they are the same runs
    again = fiberrs.sweep(base, grid, tmp_path / "store", **common)
    assert again.n_skipped == 2


def test_rust_path_runs_a_wall_and_a_flow() -> None:
    for extra in (
        {"wall": fiberrs.Wall(point=(0.0, -1.0, 0.0), normal=(0.0, 1.0, 0.0))},
        {"flow": fiberrs.flow.UniformFlow((0.3, 0.0, 0.0))},
    ):
        a = Simulation(fiberrs.Case(**FAST, **extra), integrator="scipy").run(2.0, 5)
        b = Simulation(fiberrs.Case(**FAST, **extra), integrator="rust").run(2.0, 5)
        assert a.status == b.status == "completed"
        assert _deviation(a, b) < 1e-3, extra
        assert math.isfinite(b.stats.wall_time)


@pytest.mark.parametrize("integrator", ["scipy", "rust"])
def test_a_mirror_symmetric_scene_stays_symmetric(integrator: str) -> None:
    """A fiber centred above a mirror-symmetric obstacle (Fig. 6: K = 0, D_x = 0) stays
    mirror-symmetric to rounding while it settles (0 → 4 T, before the contact). The case is
    a balance on the obstacle's tip at Be = 1000, where the noise a path adds decides whether
    the fiber stays trapped: single-precision Newton factors (order 254) broke the symmetry at
    3e-9 L by 4 T, against 1e-14 L in double precision."""
    case = fiberrs.catalog.case("fig6-trapping").replace(K=0.0, Be=1000.0, Dx_over_L=0.0)
    res = Simulation(case, integrator=integrator).run(4.0, 5)
    p = res.positions
    mirror_x = np.abs(p[:, :, 0] + p[:, ::-1, 0]).max()
    mirror_y = np.abs(p[:, :, 1] - p[:, ::-1, 1]).max()
    # a few hundred roundings of O(1) coordinates, far below the 1e-9 of the noisy path
    assert max(mirror_x, mirror_y) < 1e-11, (mirror_x, mirror_y)
    assert float(np.ptp(p[:, :, 1])) > 0.1  # it did move
