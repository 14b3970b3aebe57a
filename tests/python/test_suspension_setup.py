"""Setting up a suspension (SPEC §11.4): ``fiberrs.suspension.suspension`` places many fibers at
random without overlap, and the ``[suspension]`` table of a scene case file does the same from
its keys. Units of L throughout."""

from __future__ import annotations

import inspect
import math
from typing import Any

import fiberrs
import numpy as np
import pytest
from fiberrs import params
from fiberrs.case import midpoint
from fiberrs.config import TEMPLATES, case_file_from_dict, parse_case_toml, template
from fiberrs.errors import ConfigError
from fiberrs.geometry import (
    check_fiber_clear,
    conformal_obstacle,
    points_in_polygon,
    sorting_lattice,
)
from fiberrs.schema import json_schema, reference_rows
from fiberrs.simulation import equilibrium_shape
from fiberrs.suspension import ATTEMPTS_PER_FIBER, suspension
from scipy.spatial.distance import cdist

REGION = (-2.0, 2.0, 0.0, 4.0)
#: The Fig. 8 cell of the sorting-lattice template (circles of width 0.5 L, a_O = 2 a at 32 beads).
LATTICE = {"width": 0.5, "bead_radius": 2.0 / 64, "ds_over_C": 0.02}
#: The call most tests make: 12 fibers of 16 beads at Be = 100 (equilibrium, random).
BASE: dict[str, Any] = {"n_fibers": 12, "n_beads": 16, "Be": 100.0, "region": REGION, "seed": 3}


@pytest.fixture(scope="module")
def lattice() -> list[Any]:
    return sorting_lattice(**LATTICE)


def place(**changes: Any) -> list[Any]:
    return suspension(**{**BASE, **changes})


def refusal(**changes: Any) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        place(**changes)
    return info.value


def closest_fiber_gap(fibers: list[Any]) -> float:
    """Smallest surface gap between beads of different fibers, over all bead pairs."""
    r = np.vstack([f.positions for f in fibers])
    a = np.concatenate([np.full(f.n_beads, f.radius) for f in fibers])
    owner = np.concatenate([np.full(f.n_beads, k) for k, f in enumerate(fibers)])
    gap = cdist(r, r) - (a[:, None] + a[None, :])
    gap[owner[:, None] == owner[None, :]] = np.inf
    return float(gap.min())


def closest_obstacle_gap(fibers: list[Any], obstacles: list[Any]) -> float:
    """Smallest surface gap between a fiber bead and an obstacle bead, over all pairs."""
    r = np.vstack([f.positions for f in fibers])
    a = np.concatenate([np.full(f.n_beads, f.radius) for f in fibers])
    ro = np.vstack([o.positions for o in obstacles])
    ao = np.concatenate([o.radii for o in obstacles])
    gap = cdist(r, ro) - (a[:, None] + ao[None, :])
    return float(gap.min())


def tilt(f: Any) -> float:
    """Angle in [0, pi) of the end-to-end vector from +x."""
    d = f.positions[-1] - f.positions[0]
    return math.atan2(d[1], d[0]) % math.pi


# ----------------------------------------------------------------------------------------------
# The Python function
# ----------------------------------------------------------------------------------------------


def test_same_seed_gives_the_same_fibers_bit_for_bit() -> None:
    a, b = place(), place()
    assert len(a) == len(b) == 12
    for f, g in zip(a, b, strict=True):
        assert f.positions.tobytes() == g.positions.tobytes()
    straight = place(shape="straight", seed=11)
    again = place(shape="straight", seed=11)
    assert all(
        np.array_equal(f.positions, g.positions) for f, g in zip(straight, again, strict=True)
    )


def test_different_seeds_give_different_fibers() -> None:
    a, b = place(seed=1), place(seed=2)
    assert not np.array_equal(
        np.vstack([f.positions for f in a]), np.vstack([f.positions for f in b])
    )


def test_fibers_are_in_case_units() -> None:
    fibers = place(Be=250.0, weight=0.5)
    for f in fibers:
        assert isinstance(f, fiberrs.Fiber)
        assert f.n_beads == 16 and f.radius == 1.0 / 32 and f.length == pytest.approx(1.0)
        assert f.bending_modulus == 1.0 / 250.0 and f.weight == 0.5
        assert f.stretching_modulus == pytest.approx(4.0 * f.bending_modulus / f.radius**2)
        assert np.all(np.isfinite(f.positions)) and np.all(f.positions[:, 2] == 0.0)
    shape = equilibrium_shape(16, 250.0)[:, :2]
    for f in place(Be=250.0, orientation="horizontal"):  # a translated copy of the shape
        offsets = f.positions[:, :2] - midpoint(f.positions)[:2]
        np.testing.assert_allclose(offsets, shape - midpoint(shape), atol=1e-12)


@pytest.mark.parametrize("min_gap", [0.0, 0.05, 0.2])
def test_no_overlap_and_clear_of_a_sorting_lattice(min_gap: float, lattice: list[Any]) -> None:
    """The region covers the lattice, so many attempts land on it and are refused."""
    region = (-1.5, 1.5, -1.5, 1.5)
    fibers = place(n_fibers=10, region=region, min_gap=min_gap, obstacles=lattice, seed=5)
    assert len(fibers) == 10
    tol = 1e-12
    assert closest_fiber_gap(fibers) >= min_gap - tol
    assert closest_obstacle_gap(fibers, lattice) >= min_gap - tol
    for f in fibers:
        for o in lattice:
            assert not np.any(points_in_polygon(f.positions, o.contour))
    scene = fiberrs.Scene(fibers=fibers, obstacles=lattice)  # its geometry checks pass
    assert len(scene.fibers) == 10 and len(scene.obstacles) == 5


def test_every_bead_inside_the_region() -> None:
    x0, x1, y0, y1 = region = (0.5, 2.0, -1.0, 1.5)
    for orientation in params.ORIENTATIONS:
        fibers = place(n_fibers=6, region=region, orientation=orientation)
        r = np.vstack([f.positions for f in fibers])
        assert np.all((r[:, 0] >= x0) & (r[:, 0] <= x1) & (r[:, 1] >= y0) & (r[:, 1] <= y1))


def test_horizontal_orientation_gives_horizontal_fibers() -> None:
    for f in place(shape="straight", orientation="horizontal"):
        assert np.ptp(f.positions[:, 1]) == 0.0  # every bead at the same height
        np.testing.assert_allclose(np.diff(f.positions[:, 0]), 2 * f.radius, rtol=1e-12)
    for f in place(orientation="horizontal"):  # the U: ends level, midpoint lowest
        assert f.positions[0, 1] == pytest.approx(f.positions[-1, 1], abs=1e-12)
        assert f.positions[:, 1].min() == pytest.approx(midpoint(f.positions)[1], abs=1e-3)
        assert abs(f.positions[-1, 1] - f.positions[0, 1]) < 1e-12


def test_straight_shape_gives_straight_fibers_at_random_angles() -> None:
    fibers = place(n_fibers=20, shape="straight")
    for f in fibers:
        d = f.positions - f.positions[0]
        end = d[-1] / np.linalg.norm(d[-1])
        off_line = d[:, :2] @ np.array([-end[1], end[0]])
        assert np.max(np.abs(off_line)) < 1e-12
        bonds = np.linalg.norm(np.diff(f.positions, axis=0), axis=1)
        np.testing.assert_allclose(bonds, 2 * f.radius, rtol=1e-12)
    angles = np.array([tilt(f) for f in fibers])
    assert np.ptp(angles) > 1.5  # spread over [0, pi), not all alike


def test_a_region_narrower_than_a_fiber_takes_it_upright() -> None:
    region = (0.0, 0.5, 0.0, 4.0)
    e = refusal(shape="straight", orientation="horizontal", region=region, n_fibers=2)
    assert e.keys() == ["region"]
    assert "0.5 L x 4 L" in e.records[0].rule and "0.9375 L x 0 L" in e.records[0].rule
    fibers = place(shape="straight", region=region, n_fibers=2)  # random: near-vertical fits
    assert all(abs(tilt(f) - math.pi / 2) < math.acos(0.5 / 0.9375) for f in fibers)


def test_too_small_region_is_refused_with_the_numbers() -> None:
    e = refusal(n_fibers=3, region=(0.0, 1.0, 0.0, 0.1), shape="straight")
    assert e.keys() == ["region"]
    rule = e.records[0].rule
    assert "0.1 L^2" in rule and "3 x 1 x (0.0625 + 0.05) = 0.3375 L^2" in rule
    assert "larger region, fewer n_fibers or a smaller min_gap" in rule
    assert e.records[0].value == [0.0, 1.0, 0.0, 0.1]


def test_region_that_fits_the_fiber_at_no_angle_is_refused() -> None:
    e = refusal(n_fibers=1, region=(0.0, 0.6, 0.0, 0.6), shape="straight")
    assert e.keys() == ["region"]
    assert "fits it at no angle" in str(e) and "0.6 L x 0.6 L" in str(e)


def test_failed_placement_says_how_far_it_got() -> None:
    block = conformal_obstacle(0.0, 2.0, 0.05, ds_over_C=0.01)  # covers the whole region
    e = refusal(n_fibers=2, region=(-0.5, 0.5, -0.5, 0.5), shape="straight", obstacles=block)
    assert e.keys() == ["n_fibers"]
    rule = e.records[0].rule
    assert f"placed only 0 of the n_fibers = 2 fibers in {2 * ATTEMPTS_PER_FIBER} attempts" in rule
    assert "larger region, fewer n_fibers or a smaller min_gap" in rule


@pytest.mark.parametrize(
    ("changes", "key", "rule"),
    [
        ({"n_fibers": 0}, "n_fibers", "must be an integer >= 1"),
        ({"n_fibers": 2.5}, "n_fibers", "must be an integer"),
        ({"n_fibers": True}, "n_fibers", "must be an integer"),
        ({"n_beads": 2}, "n_beads", "must be an integer >= 3"),
        ({"Be": 0.0}, "Be", "must be > 0"),
        ({"Be": -5.0}, "Be", "must be > 0"),
        ({"Be": math.nan}, "Be", "must be a finite number"),
        ({"Be": math.inf}, "Be", "must be a finite number"),
        ({"region": (0.0, 1.0, 0.0)}, "region", "must have exactly 4 entries"),
        ({"region": (1.0, 0.0, 0.0, 1.0)}, "region", "x_min < x_max and y_min < y_max"),
        ({"region": (0.0, 1.0, 2.0, 2.0)}, "region", "x_min < x_max and y_min < y_max"),
        ({"region": (0.0, math.nan, 0.0, 1.0)}, "region", "all entries must be finite"),
        ({"region": (0.0, math.inf, 0.0, 1.0)}, "region", "all entries must be finite"),
        ({"region": "everywhere"}, "region", "must be 4 numbers"),
        ({"seed": -1}, "seed", "must be an integer >= 0"),
        ({"seed": 1.5}, "seed", "must be an integer"),
        ({"seed": "7"}, "seed", "must be an integer"),
        ({"shape": "curly"}, "shape", "must be one of 'equilibrium', 'straight'"),
        ({"orientation": "vertical"}, "orientation", "must be one of 'random', 'horizontal'"),
        ({"min_gap": -0.01}, "min_gap", "must be >= 0"),
        ({"min_gap": math.nan}, "min_gap", "must be a finite number"),
        ({"weight": -1.0}, "weight", "must be >= 0"),
        ({"obstacles": [object()]}, "obstacles[0]", "must be a fiberrs.Obstacle"),
        ({"obstacles": 5}, "obstacles", "must be a fiberrs.Obstacle or a list of them"),
    ],
)
def test_bad_inputs_are_refused_naming_the_key(changes: dict, key: str, rule: str) -> None:
    e = refusal(**changes)
    assert e.keys() == [key]
    assert rule in e.records[0].rule


def test_every_bad_argument_is_reported_at_once() -> None:
    e = refusal(n_fibers=0, Be=-1.0, seed=-2)
    assert e.keys() == ["n_fibers", "Be", "seed"]


def test_defaults_come_from_the_parameter_model() -> None:
    sig = inspect.signature(suspension).parameters
    for p in params.SUSPENSION_PARAMS:
        if p.required:
            assert sig[p.name].default is inspect.Parameter.empty, p.name
        elif p.name not in ("n_beads", "Be"):  # positional in the function
            assert sig[p.name].default == p.default, p.name
    assert params.MIN_GAP.default == 0.05 and params.MIN_GAP.unit == "L"
    for name in ("n_fibers", "region", "seed", "shape", "orientation", "min_gap"):
        assert name in params.ALL_PARAMS


def test_many_fibers_place() -> None:
    fibers = suspension(64, 32, 200.0, (-4.0, 4.0, 0.0, 8.0), 0, shape="straight")
    assert len(fibers) == 64 and closest_fiber_gap(fibers) >= params.MIN_GAP.default - 1e-12


def test_64_fibers_above_a_3x3_lattice_are_pinned() -> None:
    """The benchmark's suspension (benches/bench_suspension.py: 64 fibers of 32 beads at Be = 200
    above 25 posts) is the same as before the geometry checks were sped up: the same attempts
    are accepted, so the same fibers come out (checksum taken with the earlier code). Every
    fiber passes the scene's fiber-obstacle check."""
    posts = sorting_lattice(0.5, 2 * 0.5 / 32, ds_over_C=1 / 25, cells=(3, 3))
    assert len(posts) == 25 and sum(o.n_beads for o in posts) == 625
    fibers = suspension(64, 32, 200.0, (-1.8, 1.8, 2.1, 8.1), 1, obstacles=posts)
    r = np.array([f.positions for f in fibers])
    assert r.shape == (64, 32, 3)
    assert float(r.sum()) == pytest.approx(10537.068283580309, abs=1e-9)
    np.testing.assert_allclose(r[0, 0], [1.399071088698, 2.550833404139, 0.0], atol=1e-11)
    np.testing.assert_allclose(r[-1, -1], [-0.722740098173, 6.612536076979, 0.0], atol=1e-11)
    assert closest_fiber_gap(fibers) >= params.MIN_GAP.default - 1e-12
    assert closest_obstacle_gap(fibers, posts) >= params.MIN_GAP.default - 1e-12
    for f in fibers:
        check_fiber_clear(f.positions, f.radius, posts)


# ----------------------------------------------------------------------------------------------
# The [suspension] table
# ----------------------------------------------------------------------------------------------


def scene_data(**suspension_changes: Any) -> dict[str, Any]:
    return {
        "scene": {},
        "obstacles": [{"type": "lattice", **LATTICE, "center": [0.0, 0.0]}],
        "suspension": {
            "n_fibers": 8,
            "n_beads": 16,
            "Be": 100.0,
            "region": [-1.5, 1.5, -1.5, 1.5],
            "seed": 4,
            **suspension_changes,
        },
        "run": {"t_end": 1.0, "n_frames": 2},
    }


def test_toml_round_trip_and_the_same_fibers_as_python(lattice: list[Any]) -> None:
    cf = case_file_from_dict(scene_data(orientation="horizontal", min_gap=0.1, weight=0.5))
    assert cf.is_scene
    for comments in (True, False):
        text = cf.to_toml(comments=comments)
        assert "[suspension]" in text and "region = [-1.5, 1.5, -1.5, 1.5]" in text
        assert parse_case_toml(text) == cf
    assert cf.canonical()["suspension"] == {
        "n_fibers": 8,
        "n_beads": 16,
        "Be": 100.0,
        "region": [-1.5, 1.5, -1.5, 1.5],
        "seed": 4,
        "shape": "equilibrium",
        "orientation": "horizontal",
        "min_gap": 0.1,
        "weight": 0.5,
        "length": 1.0,
    }
    other = case_file_from_dict(scene_data(orientation="horizontal", min_gap=0.1, seed=5))
    assert other.canonical() != cf.canonical()
    scene = parse_case_toml(cf.to_toml()).to_scene()  # geometry checked
    expected = suspension(
        8,
        16,
        100.0,
        (-1.5, 1.5, -1.5, 1.5),
        4,
        orientation="horizontal",
        min_gap=0.1,
        weight=0.5,
        obstacles=lattice,
    )
    assert len(scene.fibers) == 8
    for f, g in zip(scene.fibers, expected, strict=True):
        assert np.array_equal(f.positions, g.positions)
        assert (f.radius, f.bending_modulus, f.weight) == (g.radius, g.bending_modulus, g.weight)
    np.testing.assert_array_equal(
        scene.obstacle_positions, np.vstack([o.positions for o in lattice])
    )


def test_explicit_fibers_come_first_and_are_avoided() -> None:
    data = scene_data(region=[-1.5, 1.5, 1.0, 3.0], n_fibers=10, shape="straight")
    data["fibers"] = [{"n_beads": 16, "length": 1.0, "Be": 100.0, "center": [0.0, 2.0]}]
    cf = case_file_from_dict(data)
    scene = parse_case_toml(cf.to_toml()).to_scene()
    assert len(scene.fibers) == 11
    np.testing.assert_allclose(midpoint(scene.fibers[0].positions), [0.0, 2.0, 0.0])
    assert closest_fiber_gap(list(scene.fibers)) >= params.MIN_GAP.default - 1e-12


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"region": [1.0, 0.0, 0.0, 1.0]}, "suspension.region: must be [x_min, x_max"),
        ({"region": [0.0, 1.0, 0.0]}, "suspension.region: must have exactly 4 entries, got 3"),
        ({"seed": -1}, "suspension.seed: must be an integer >= 0, got -1"),
        ({"seed": 1.5}, "suspension.seed: must be an integer"),
        ({"n_fibers": 0}, "suspension.n_fibers: must be an integer >= 1, got 0"),
        ({"Be": -2.0}, "suspension.Be: must be > 0, got -2.0"),
        ({"shape": "curly"}, "suspension.shape: must be one of 'equilibrium', 'straight'"),
        ({"min_gap": -1.0}, "suspension.min_gap: must be >= 0, got -1.0"),
        ({"n_fiber": 3}, "suspension.n_fiber: unknown key (did you mean 'n_fibers'?)"),
    ],
)
def test_table_errors_are_keyed_by_the_table(changes: dict, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        case_file_from_dict(scene_data(**changes))
    assert any(m.startswith(expected) for m in info.value.errors), info.value.errors


def test_missing_keys_and_placement_errors_are_keyed_by_the_table() -> None:
    data = scene_data()
    del data["suspension"]["seed"]
    with pytest.raises(ConfigError) as info:
        case_file_from_dict(data)
    assert info.value.errors == ["suspension.seed: required key missing"]
    small = case_file_from_dict(scene_data(region=[0.0, 1.0, 2.0, 2.1], shape="straight"))
    with pytest.raises(ConfigError) as info:
        parse_case_toml(small.to_toml(), check=True)
    assert info.value.keys() == ["suspension.region"] and "L^2" in info.value.errors[0]
    covered = case_file_from_dict(scene_data(region=[-0.2, 0.2, -0.2, 0.2], n_fibers=1))
    with pytest.raises(ConfigError) as info:
        covered.to_scene()
    assert info.value.keys() == ["suspension.region"]  # no angle fits the 0.4 L box
    data = {k: v for k, v in scene_data().items() if k in ("suspension", "run")}
    with pytest.raises(ConfigError) as info:
        case_file_from_dict({**data, "fiber": {"Be": 10.0}})
    assert info.value.keys() == ["suspension"] and "not both" in info.value.errors[0]


def test_suspension_template_validates_and_runs() -> None:
    assert "suspension" in TEMPLATES
    cf = parse_case_toml(template("suspension"))
    assert cf.suspension is not None and cf.fibers is None
    assert cf.obstacles is not None and cf.obstacles[0].type == "lattice"
    scene = cf.to_scene()  # the checks of `fiberrs validate` (parse_case_toml(check=True))
    assert len(scene.fibers) == 16 and len(scene.obstacles) == 5
    assert all(f.n_beads == 32 and f.bending_modulus == 1.0 / 200.0 for f in scene.fibers)
    assert min(f.positions[:, 1].min() for f in scene.fibers) > max(
        o.positions[:, 1].max() for o in scene.obstacles
    )  # above the lattice
    res = fiberrs.Simulation(scene, **cf.solver_kwargs()).run(0.02, n_frames=2)
    assert res.status == "completed" and np.all(np.isfinite(res.positions))


def test_suspension_table_in_the_reference_and_schema() -> None:
    rows = {r[0]: r for r in reference_rows()["suspension"]}
    assert list(rows) == [p.name for p in params.SUSPENSION_PARAMS]
    assert rows["region"][2] == "required" and rows["region"][3] == "L"
    assert rows["min_gap"][2] == "0.05"
    props = json_schema()["$defs"]["SuspensionTable"]["properties"]
    assert props["seed"]["range"] == "an integer >= 0" and props["min_gap"]["unit"] == "L"


def test_a_second_species_of_another_length_is_placed_clear_of_the_first() -> None:
    """``length`` scales the fiber (``a = l / (2 N_F)``, ``B = l^3 / Be``, the shape by ``l``);
    a mixture is two calls, the second clear of the first as bead obstacles."""
    from fiberrs import Obstacle

    region = (-2.0, 2.0, 0.0, 3.0)
    long = suspension(6, 16, 200.0, region, 3)
    pos = np.vstack([f.positions for f in long])
    rad = np.concatenate([np.full(f.n_beads, f.radius) for f in long])
    short = suspension(
        6, 8, 200.0, region, 4, length=0.5, weight=0.5, obstacles=[Obstacle.from_beads(pos, rad)]
    )
    for f in short:
        assert f.radius == pytest.approx(0.5 / 16) and f.length == pytest.approx(0.5)
        assert f.bending_modulus == pytest.approx(0.125 / 200.0) and f.weight == 0.5
        bonds = np.linalg.norm(np.diff(f.positions, axis=0), axis=1)
        np.testing.assert_allclose(bonds, 2 * f.radius, rtol=0.02)  # the shape scaled by l
        d = np.linalg.norm(f.positions[:, None, :] - pos[None, :, :], axis=2)
        assert d.min() >= f.radius + long[0].radius + 0.05 - 1e-12
        assert np.all((f.positions[:, 0] >= -2) & (f.positions[:, 0] <= 2))
    with pytest.raises(ConfigError) as info:
        suspension(2, 8, 200.0, region, 4, length=0.0)
    assert info.value.records[0].key == "length"


def test_a_lattice_of_cells_in_the_case_file() -> None:
    """``cells = [3, 3]`` in a ``type = "lattice"`` entry builds the 25-post array; a bad entry
    is refused naming ``obstacles[0].cells``."""
    data = {
        "obstacles": [
            {
                "type": "lattice",
                "width": 0.5,
                "bead_radius": 1 / 32,
                "ds_over_C": 0.04,
                "cells": [3, 3],
            }
        ],
        "suspension": {
            "n_fibers": 2,
            "n_beads": 16,
            "Be": 100.0,
            "region": [-1.0, 1.0, 2.1, 3.1],
            "seed": 1,
        },
        "run": {"t_end": 1.0},
    }
    cf = case_file_from_dict(data)
    assert len(cf.obstacle_list()) == 25 and cf.n_fibers == 2
    assert parse_case_toml(cf.to_toml()) == cf
    data["obstacles"][0]["cells"] = [3, 0]
    with pytest.raises(ConfigError) as info:
        case_file_from_dict(data)
    assert info.value.records[0].key == "obstacles[0].cells"
