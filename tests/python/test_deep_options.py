"""The deep-obstacle options from Python and TOML (SPEC §11.3, issue 12): ``obstacle_solver``,
``constraint_rings``, ``dense_memory_limit``, ``solver_tolerance``, ``solver_max_iterations``
on Case and Scene, in the case file, passed to the core with the obstacles' ring layout; the
failures they can cause (memory refusal before allocating, a solve that does not converge)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import fiberrs
import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from fiberrs import _core, params
from fiberrs.case import straight_fiber
from fiberrs.cli import cli
from fiberrs.config import config_from_objects, load_case_toml, parse_case_toml, save_case_toml
from fiberrs.errors import ConfigError, ObstacleSolveError, SimulationError, TooLargeError
from fiberrs.io import load
from fiberrs.runner import run_to_file
from fiberrs.schema import reference_rows

#: The five options, by name.
OPTIONS = {p.name: p for p in params.OBSTACLE_SOLVER_PARAMS}

#: A 5-ring Set I-like case small enough for a fraction of a second of iterative solves: a
#: 20-bead fiber released 0.6 L above a circle of 50 beads per ring (250 obstacle beads, two
#: preconditioner blocks of the core).
DEEP: dict[str, Any] = {
    "n_beads": 20,
    "n_rings": 5,
    "ds_over_C": 0.02,
    "Dy_over_L": 0.6,
    "initial_shape": "straight",
}

#: Non-default values of every option (a round trip must keep each).
CHANGED: dict[str, Any] = {
    "obstacle_solver": "iterative",
    "constraint_rings": 3,
    "dense_memory_limit": 0.5,
    "solver_tolerance": 1e-9,
    "solver_max_iterations": 50,
}


def deep(**changes: Any) -> fiberrs.Case:
    return fiberrs.Case(**{**DEEP, **changes})


def two_obstacle_scene(**changes: Any) -> fiberrs.Scene:
    """A fiber above two conformal obstacles of different depth and ring size, and a bead
    cluster (``Obstacle.from_beads``: one ring)."""
    obstacles = [
        fiberrs.conformal_obstacle(0.0, 0.5, 0.05, n_rings=3, ds_over_C=0.03, center=(-0.6, 0.0)),
        fiberrs.conformal_obstacle(0.3, 0.4, 0.05, n_rings=5, ds_over_C=0.05, center=(0.6, 0.0)),
        fiberrs.Obstacle.from_beads([[0.0, -0.8, z] for z in (-0.1, 0.0, 0.1)], 0.05),
    ]
    fiber = fiberrs.Fiber(straight_fiber(20, 0.025) + [0.0, 0.6, 0.0], 0.025, 0.01)
    return fiberrs.Scene([fiber], obstacles, **changes)


# ----------------------------------------------------------------------------------------------
# Parameters: defaults, round trips, errors
# ----------------------------------------------------------------------------------------------


def test_defaults_are_the_cores() -> None:
    rust = _core.defaults()
    case, scene = fiberrs.Case(), two_obstacle_scene()
    for name, p in OPTIONS.items():
        assert p.default == rust[name], name
        assert getattr(case, name) == rust[name], name
        assert getattr(scene, name) == rust[name], name


def test_case_round_trip_through_the_case_file(tmp_path: Path) -> None:
    case = deep(**CHANGED)
    path = save_case_toml(tmp_path / "deep.toml", case, t_end=1.0, n_frames=2)
    back = load_case_toml(path).to_case()
    assert back.parameters() == case.parameters()
    cf = load_case_toml(path)
    assert cf.obstacle.constraint_rings == 3 and cf.obstacle.obstacle_solver == "iterative"
    assert cf.solver.solver_tolerance == 1e-9 and cf.solver.solver_max_iterations == 50
    for rings in ("all", "auto"):
        again = config_from_objects(case.replace(constraint_rings=rings), t_end=1.0, n_frames=2)
        assert parse_case_toml(again.to_toml()).to_case().constraint_rings == rings
    # the Case passes its options on to the scene it builds
    scene = case.scene(straight_fiber(20, case.fiber_radius) + [0.0, 0.6, 0.0])
    assert {k: getattr(scene, k) for k in CHANGED} == CHANGED


def test_scene_round_trip_through_the_case_file() -> None:
    scene = two_obstacle_scene(**CHANGED)
    text = config_from_objects(scene, t_end=1.0, n_frames=2).to_toml()
    back = parse_case_toml(text).to_scene()
    assert {k: getattr(back, k) for k in CHANGED} == CHANGED
    assert back.obstacle_ring_layout == scene.obstacle_ring_layout


def test_schema_shows_the_options() -> None:
    rows = {table: {r[0]: r for r in rs} for table, rs in reference_rows().items()}
    for table in ("obstacle", "scene"):
        for name in ("obstacle_solver", "constraint_rings", "dense_memory_limit"):
            assert name in rows[table], (table, name)
    assert rows["obstacle"]["dense_memory_limit"][3] == "GiB"
    for name in ("solver_tolerance", "solver_max_iterations"):
        assert name in rows["solver"], name
    out = CliRunner().invoke(cli, ["schema"])
    assert out.exit_code == 0
    for name in OPTIONS:
        assert re.search(rf"^\s+{name}\s", out.output, re.MULTILINE), name
    assert '"auto", "all" or an integer >= 1' in out.output


BAD = [
    ("constraint_rings", True),
    ("constraint_rings", 0),
    ("constraint_rings", 2.5),
    ("constraint_rings", "some"),
    ("obstacle_solver", "cg"),
    ("dense_memory_limit", 0.0),
    ("dense_memory_limit", -1.0),
    ("solver_tolerance", 0.0),
    ("solver_tolerance", 1.0),
    ("solver_max_iterations", 0),
    ("solver_max_iterations", 2.5),
]


@pytest.mark.parametrize(("name", "value"), BAD)
def test_bad_values_are_named(name: str, value: Any) -> None:
    for build in (fiberrs.Case, two_obstacle_scene):
        with pytest.raises(ConfigError) as info:
            build(**{name: value})
        assert info.value.keys() == [name]
        assert str(info.value).startswith(f"{name}: must be")


@pytest.mark.parametrize(("name", "value"), BAD)
def test_bad_values_in_the_case_file_are_named(name: str, value: Any) -> None:
    table = "solver" if name.startswith("solver_") else "obstacle"
    good = config_from_objects(deep(), t_end=1.0, n_frames=2).to_toml(comments=False)
    toml_value = json.dumps(value)  # true, 0, 2.5, "some" ...: JSON scalars are TOML values
    text, n = re.subn(rf"^{name} = .*$", f"{name} = {toml_value}", good, flags=re.MULTILINE)
    assert n == 1
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text)
    assert info.value.keys() == [f"{table}.{name}"]
    scene = config_from_objects(two_obstacle_scene(), t_end=1.0, n_frames=2).to_toml()
    scene_table = "solver" if table == "solver" else "scene"
    text = re.sub(rf"^{name} = .*$", f"{name} = {toml_value}", scene, flags=re.MULTILINE)
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text)
    assert info.value.keys() == [f"{scene_table}.{name}"]


# ----------------------------------------------------------------------------------------------
# Ring layout passed to the core
# ----------------------------------------------------------------------------------------------


def test_ring_layout_of_several_obstacles() -> None:
    """With one central ring per obstacle, the near field holds one ring of each obstacle: the
    layout passed splits every obstacle into its own rings (a wrong one, e.g. one ring of all
    beads, would put every bead in the near field)."""
    scene = two_obstacle_scene(constraint_rings=1)
    a, b, c = scene.obstacles
    sizes, owners = scene.obstacle_ring_layout
    assert sizes == [a.n_per_slice] * 3 + [b.n_per_slice] * 5 + [3]
    assert owners == [0] * 3 + [1] * 5 + [2]
    mode = fiberrs.build_system(scene).obstacle_mode
    assert mode["n_near"] == a.n_per_slice + b.n_per_slice + 3 < sum(sizes)
    three = fiberrs.build_system(scene.replace(constraint_rings=3)).obstacle_mode
    assert three["n_near"] == 3 * a.n_per_slice + 3 * b.n_per_slice + 3


def test_ring_layout_counts_only_the_beads_kept_above_a_wall() -> None:
    case = deep(constraint_rings=1)
    ring_z = np.unique(case.obstacles()[0].positions[:, 2])
    n_s = case.obstacles()[0].n_per_slice
    # a wall between the second and the third ring drops the two lowest rings whole
    floor = fiberrs.Wall(point=(0.0, 0.0, 0.5 * (ring_z[1] + ring_z[2])), normal=(0.0, 0.0, 1.0))
    sim = fiberrs.Simulation(case.replace(wall=floor, obstacle_below_wall="drop"))
    assert sim.scene.obstacle_ring_layout == ([n_s] * 3, [0] * 3)
    assert sim.system.obstacle_mode["n_near"] == n_s
    # a wall across the rings keeps part of each ring (the hcp rings are staggered: not the
    # same count in each)
    side = fiberrs.Wall(point=(0.0, -0.3, 0.0), normal=(0.0, 1.0, 0.0))
    sim = fiberrs.Simulation(case.replace(wall=side, obstacle_below_wall="drop"))
    kept = sim.scene.obstacle_positions
    sizes, _ = sim.scene.obstacle_ring_layout
    assert sizes == [int(np.sum(kept[:, 2] == z)) for z in ring_z]
    assert sum(sizes) == kept.shape[0] and len(set(sizes)) > 1
    assert sim.system.obstacle_mode["n_near"] == int(np.sum(kept[:, 2] == 0.0))
    assert sim.run(0.02, n_frames=2).status == "completed"


# ----------------------------------------------------------------------------------------------
# Runs
# ----------------------------------------------------------------------------------------------


def test_iterative_and_dense_runs_agree() -> None:
    """The conjugate-gradient solves stop at a relative residual ``solver_tolerance`` (1e-11):
    the velocities are then within ``kappa(M_OO) * 1e-11`` (``kappa`` ~ 1e2 here, SPEC §11.3)
    of the dense ones, so the positions agree to 1e-8 of the distance travelled."""
    t_end, n = 0.3, 4
    dense = fiberrs.Simulation(deep(obstacle_solver="dense")).run(t_end, n)
    iterative = fiberrs.Simulation(deep(obstacle_solver="iterative")).run(t_end, n)
    assert dense.obstacle_mode["solver"] == "dense" and dense.obstacle_mode["cg_solves"] == 0
    mode = iterative.obstacle_mode
    assert mode["solver"] == "iterative" and mode["constraint_rings"] == "all"
    assert mode["cg_solves"] >= 1 and mode["cg_iterations"] >= mode["cg_solves"]
    assert mode["last_cg_residual"] <= params.SOLVER_TOLERANCE.default
    travelled = np.max(np.abs(dense.positions[-1] - dense.positions[0]))
    assert travelled > 0.0
    np.testing.assert_allclose(iterative.positions, dense.positions, rtol=0, atol=1e-8 * travelled)
    json.dumps(mode)  # a plain, JSON-serialisable record


def test_central_rings_are_an_approximation() -> None:
    t_end, n = 0.3, 4
    exact = fiberrs.Simulation(deep()).run(t_end, n)
    near = fiberrs.Simulation(deep(constraint_rings=1)).run(t_end, n)
    assert near.status == "completed"
    assert near.obstacle_mode["constraint_rings"] == 1
    assert near.obstacle_mode["n_near"] < exact.obstacle_mode["n_near"]
    travelled = np.max(np.abs(exact.positions[-1] - exact.positions[0]))
    # the far rings' response is dropped: the trajectory changes, by far more than the
    # integrator's error (rtol 1e-6 of the distance travelled)
    assert np.max(np.abs(near.positions - exact.positions)) > 1e-4 * travelled


def _needed_bytes(case: fiberrs.Case) -> int:
    """The bytes the core asks for, from its refusal under a 1-byte-scale budget."""
    with pytest.raises(TooLargeError) as info:
        fiberrs.Simulation(case.replace(dense_memory_limit=1e-9))
    found = re.search(r"needs (\d+) bytes", str(info.value))
    assert found, str(info.value)
    return int(found.group(1))


def test_memory_refusal_is_an_input_error_with_the_numbers() -> None:
    limit = 1e-3  # GiB
    with pytest.raises(TooLargeError) as info:
        fiberrs.Simulation(deep(obstacle_solver="dense", dense_memory_limit=limit))
    text = str(info.value)
    assert "dense_memory_limit" in text and str(int(limit * 2**30)) in text
    assert re.search(r"needs \d+ bytes", text)
    assert isinstance(info.value, MemoryError) and not isinstance(info.value, SimulationError)


def test_memory_refusal_from_the_command_line(tmp_path: Path) -> None:
    path = save_case_toml(
        tmp_path / "big.toml",
        deep(obstacle_solver="dense", dense_memory_limit=1e-3),
        t_end=0.1,
        n_frames=2,
    )
    out = CliRunner().invoke(cli, ["run", str(path), "-o", str(tmp_path / "big.h5")])
    assert out.exit_code == 2, out.output
    assert "too big" in out.output and "dense_memory_limit" in out.output
    assert not (tmp_path / "big.h5").exists()


def test_auto_takes_the_iterative_solver_past_the_dense_budget() -> None:
    case = deep(constraint_rings=1)
    dense_need = _needed_bytes(case.replace(obstacle_solver="dense"))
    iterative_need = _needed_bytes(case.replace(obstacle_solver="iterative"))
    assert iterative_need < dense_need
    between = 0.5 * (dense_need + iterative_need) / 2**30
    above = 2.0 * dense_need / 2**30
    tight = fiberrs.Simulation(case.replace(dense_memory_limit=between)).system
    assert tight.obstacle_mode["solver"] == "iterative"
    ample = fiberrs.Simulation(case.replace(dense_memory_limit=above)).system
    assert ample.obstacle_mode["solver"] == "dense"


def test_a_solve_that_does_not_converge_fails_the_run() -> None:
    sim = fiberrs.Simulation(deep(obstacle_solver="iterative", solver_max_iterations=1))
    with pytest.raises(SimulationError) as info:
        sim.run(0.3, n_frames=4)
    exc = info.value
    assert isinstance(exc, ObstacleSolveError) and isinstance(exc, fiberrs.SolverConvergenceError)
    assert re.search(r"residual \S+ after 1 iterations", str(exc))
    res = exc.result
    assert res is not None and res.status == "failed" and res.message == str(exc)
    assert res.n_frames == 1 and res.times[0] == 0.0  # the frames before the failure
    assert res.obstacle_mode["solver"] == "iterative"
    # not raising: the same failure recorded in the result
    res = fiberrs.Simulation(sim.case).run(0.3, n_frames=4, raise_on_failure=False)
    assert res.status == "failed" and "after 1 iterations" in res.message


def test_run_file_records_the_obstacle_mode(tmp_path: Path) -> None:
    cf = config_from_objects(deep(obstacle_solver="iterative"), t_end=0.05, n_frames=3)
    out = tmp_path / "deep.h5"
    res = run_to_file(cf, out, progress=False, summary=False)
    assert res.status == "completed" and res.obstacle_mode["solver"] == "iterative"
    with h5py.File(out, "r") as f:
        stored = json.loads(f["parameters/run"].attrs["obstacle_mode_json"])
    assert stored == res.obstacle_mode and stored["cg_solves"] >= 1
    assert load(out).obstacle_mode == res.obstacle_mode
