"""Case files: schema validation messages, templates and round trips with Case/Scene objects."""

from __future__ import annotations

import math
from pathlib import Path

import fiberrs
import numpy as np
import pytest
from cases import FAST
from fiberrs.config import (
    TEMPLATES,
    CaseFile,
    ConfigError,
    config_from_objects,
    load_case_toml,
    parse_case_toml,
    save_case_toml,
    template,
)
from fiberrs.geometry import conformal_obstacle, contour_obstacle
from fiberrs.toml_writer import tomllib


def fast_toml(**changes: object) -> str:
    case = fiberrs.Case(**FAST)
    cf = config_from_objects(case, t_end=4.0, n_frames=21)
    text = cf.to_toml()
    data = tomllib.loads(text)
    for key, value in changes.items():
        table, _, name = key.rpartition(".")
        data.setdefault(table, {})[name] = value
    return _dumps(data)


def _dumps(data: dict) -> str:
    from fiberrs.config import case_file_from_dict

    return case_file_from_dict(data).to_toml(comments=False)


def errors_of(text: str, check: bool = True) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text, check=check)
    return info.value.errors


@pytest.mark.parametrize("name", list(TEMPLATES))
def test_templates_are_valid_and_round_trip(name: str) -> None:
    text = template(name)
    assert text.startswith("# fiberrs case file")
    cf = parse_case_toml(text)
    assert parse_case_toml(cf.to_toml()) == cf
    assert parse_case_toml(cf.to_toml(comments=False)) == cf
    assert cf.meta.name == name


def test_case_round_trip_through_file(tmp_path: Path) -> None:
    shape = fiberrs.case.straight_fiber(16, 1 / 32)
    shape[:, 1] = 0.05 * shape[:, 0] ** 2
    case = fiberrs.Case(**{**FAST, "initial_shape": shape, "K": 0.3, "n_rings": 3, "Y": 0.1})
    path = save_case_toml(tmp_path / "c.toml", case, t_end=5.0, frame_interval=0.25, rtol=1e-7)
    cf = load_case_toml(path, check=True)
    back = cf.to_case()
    p0, p1 = case.parameters(), back.parameters()
    assert p0.keys() == p1.keys()
    for k in p0:
        assert np.array_equal(np.asarray(p0[k]), np.asarray(p1[k])), k
    assert cf.solver.rtol == 1e-7 and cf.run.frame_count == 21
    assert math.isinf(cf.solver.max_step)
    np.testing.assert_allclose(cf.run.frame_times()[[0, -1]], [0.0, 5.0])


def test_scene_round_trip_keeps_beads(tmp_path: Path) -> None:
    a = 1 / 32
    f1 = fiberrs.Fiber(fiberrs.case.straight_fiber(16, a) + [0.1, 1.5, 0.0], a, 0.02, 1.0)
    f2 = fiberrs.Fiber(fiberrs.case.straight_fiber(12, a) + [-0.1, 2.5, 0.0], a, 0.01, 0.8, 30.0)
    obs1 = conformal_obstacle(0.3, 0.5, 2 * a, ds_over_C=0.02, center=(0.0, 0.0))
    square = [[1.0, -0.2], [1.0, 0.2], [1.4, 0.2], [1.4, -0.2]]
    obs2 = contour_obstacle(square, 2 * a, n_rings=3)
    scene = fiberrs.Scene([f1, f2], [obs1, obs2], viscosity=2.0, min_index_gap=3)
    path = save_case_toml(tmp_path / "s.toml", scene, t_end=2.0, n_frames=5)
    cf = load_case_toml(path)
    assert cf.is_scene
    back = cf.to_scene()
    np.testing.assert_array_equal(back.initial_positions, scene.initial_positions)
    np.testing.assert_allclose(back.obstacle_positions, scene.obstacle_positions, atol=1e-12)
    np.testing.assert_array_equal(back.obstacle_radii, scene.obstacle_radii)
    assert [f.stretching_modulus for f in back.fibers] == [
        f.stretching_modulus for f in scene.fibers
    ]
    assert back.viscosity == 2.0 and back.min_index_gap == 3


def test_lattice_and_straight_fiber_shortcuts() -> None:
    cf = parse_case_toml(template("sorting-lattice"))
    scene = cf.to_scene()
    assert len(scene.obstacles) == 5
    f = scene.fibers[1]
    assert f.n_beads == 32 and f.length == pytest.approx(1.0)
    assert f.bending_modulus == pytest.approx(1.0 / 200.0)  # B = F^G L^2 / Be
    np.testing.assert_allclose(fiberrs.case.midpoint(f.positions), [0.05, 5.0, 0.0])


def test_simulation_from_toml_runs(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(fast_toml(**{"solver.rtol": 1e-5}))
    sim = fiberrs.Simulation.from_toml(path)
    assert isinstance(sim, fiberrs.Simulation) and sim.rtol == 1e-5
    kw = load_case_toml(path).run_kwargs()
    res = sim.run(kw["t_end"], kw["n_frames"], max_step=kw["max_step"])
    assert res.status == "completed" and res.n_frames == 21


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"fiber.Be": -3}, "fiber.Be: must be > 0, got -3"),
        ({"fiber.Be": "100"}, 'fiber.Be: must be a number, got "100"'),
        ({"fiber.n_beads": 2}, "fiber.n_beads: must be an integer >= 3, got 2"),
        ({"obstacle.K": 1.0}, "obstacle.K: must be in (-1, 1), got 1.0"),
        ({"obstacle.n_rings": 2}, "obstacle.n_rings: must be an odd integer >= 1"),
        ({"fiber.Bee": 1.0}, "fiber.Bee: unknown key (did you mean 'Be'?)"),
        ({"run.n_frames": 1}, "run.n_frames: must be an integer >= 2, got 1"),
        ({"solver.rtol": 1.0}, "solver.rtol: must be in [1e-13, 0.1], got 1.0"),
    ],
)
def test_schema_messages(changes: dict, expected: str) -> None:
    text = fast_toml()
    data = tomllib.loads(text)
    for key, value in changes.items():
        table, _, name = key.partition(".")
        data[table][name] = value
    with pytest.raises(ConfigError) as info:
        _validate(data)
    assert any(e.startswith(expected) for e in info.value.errors), info.value.errors


@pytest.mark.parametrize(
    ("table", "expected"),
    [
        ("flow", "flow.kind: required key missing (one of 'uniform', 'linear', 'shear', "),
        ("cell", 'cell.kind: give the cell\'s kind ("vectors", "cubic", "box", "dld", "sorting")'),
    ],
)
def test_a_table_without_its_kind_lists_the_kinds(table: str, expected: str) -> None:
    data = tomllib.loads(fast_toml())
    data[table] = {"side": 3.0} if table == "cell" else {"velocity": [0.0, -1.0, 0.0]}
    with pytest.raises(ConfigError) as info:
        _validate(data)
    assert any(e.startswith(expected) for e in info.value.errors), info.value.errors


def _validate(data: dict) -> CaseFile:
    from fiberrs.config import case_file_from_dict

    return case_file_from_dict(data)


def test_geometry_errors_are_keyed() -> None:
    errs = errors_of(fast_toml(**{"fiber.Dy_over_L": 0.0}))
    assert errs[0].startswith("fiber.Dy_over_L: the initial fiber overlaps the obstacle")
    errs = errors_of(fast_toml(**{"obstacle.ds_over_C": 0.3, "obstacle.alpha": 0.3}))
    assert errs[0].startswith("obstacle.ds_over_C:") and "slip through" in errs[0]


def test_several_errors_reported_at_once() -> None:
    data = tomllib.loads(fast_toml())
    data["fiber"]["Be"] = 0
    data["obstacle"]["xi"] = -1
    del data["run"]["t_end"]
    with pytest.raises(ConfigError) as info:
        _validate(data)
    keys = {e.split(":")[0] for e in info.value.errors}
    assert {"fiber.Be", "obstacle.xi", "run.t_end"} <= keys


def test_toml_syntax_error_names_line() -> None:
    errs = errors_of("[fiber]\nBe = = 3\n[run]\nt_end = 1\n", check=False)
    assert errs[0].startswith("invalid TOML") and "line 2" in errs[0]


def test_unknown_template() -> None:
    with pytest.raises(ConfigError, match="set1-gliding"):
        template("nope")
