"""Simulations in a periodic cell from Python (SPEC §12.3): ``Case`` / ``Scene(cell=...)``, the
cell's recipes, the refusals, unwrapped trajectories across the cell's faces, a mean flow, the
planar reduction in a DLD cell, and the run file's periodic box.

Units: lengths in ``L`` and times in ``T`` for a Case.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from cases import FREE
from fiberrs import Case, Cell, ConfigError, Fiber, Scene, Simulation
from fiberrs.config import config_from_objects
from fiberrs.errors import InvalidArgumentError
from fiberrs.flow import ShearFlow, UniformFlow
from fiberrs.io import load
from fiberrs.runner import run_to_file
from fiberrs.wall import Wall


def free_case(**kw: object) -> Case:
    """A small free fiber released straight at the origin (:data:`cases.FREE`)."""
    return Case(**{**FREE, **kw})


@pytest.mark.parametrize(
    "cell",
    [
        Cell.cubic(2.0),
        Cell.box(1.0, 2.0, 3.0),
        Cell.dld(spacing=2.0, row_shift=0.1, depth=0.5),
        Cell.sorting(center_distance=1.5, depth=2.0),
        Cell([[1.0, 0.0, 0.0], [0.3, 1.0, 0.0], [0.1, 0.2, 1.5]]),
    ],
)
def test_a_cell_is_rebuilt_from_its_recipe(cell: Cell) -> None:
    again = Cell.from_recipe(cell.recipe)
    assert again == cell and again.recipe == cell.recipe
    assert cell.describe()


def test_bad_recipes_are_named() -> None:
    with pytest.raises(ConfigError) as e:
        Cell.from_recipe({"kind": "hexagonal"})
    assert e.value.records[0].key == "cell.kind"
    with pytest.raises(ConfigError) as e:
        Cell.from_recipe({"kind": "dld", "spacing": 1.0, "row_shift": 1.5, "depth": 1.0})
    assert e.value.records[0].key == "cell.row_shift"
    with pytest.raises(ConfigError) as e:
        Cell.from_recipe({"kind": "cubic", "side": 1.0, "depth": 2.0})
    assert [r.key for r in e.value.records] == ["cell.depth"]
    with pytest.raises(ConfigError) as e:
        Cell.from_recipe({"kind": "dld", "spacing": 1.0})
    assert {r.key for r in e.value.records} == {"cell.row_shift", "cell.depth"}


def test_what_a_cell_cannot_hold_is_refused_by_name() -> None:
    cell = Cell.cubic(2.0)
    with pytest.raises(ConfigError) as e:
        free_case(cell=cell, wall=Wall(point=(0, -0.5, 0), normal=(0, 1, 0)))
    assert e.value.records[0].key == "cell"
    with pytest.raises(ConfigError) as e:
        free_case(cell=cell, flow=ShearFlow(rate=1.0))
    assert e.value.records[0].key == "flow"
    with pytest.raises(ConfigError) as e:
        free_case(cell="a box")
    assert e.value.records[0].key == "cell"
    with pytest.raises(ConfigError) as e:
        free_case(cell=cell, ewald_tolerance=0.5)
    assert e.value.records[0].key == "ewald_tolerance"
    # A (3, 3) array is a cell.
    assert free_case(cell=np.eye(3) * 2.0).cell == cell
    # The core refuses a cell thinner than twice the largest contact cutoff (naming it).
    with pytest.raises(InvalidArgumentError, match="cell"):
        Simulation(free_case(cell=Cell.box(2.0, 2.0, 0.1)))


def test_a_fiber_settles_through_the_faces_of_a_cubic_cell_continuously_and_hindered() -> None:
    side = 1.5
    case = free_case(cell=Cell.cubic(side))
    sim = Simulation(case)
    assert sim.system.periodic is not None and sim.system.planar
    assert sim.system.periodic.tolerance_reached <= case.ewald_tolerance
    free = Simulation(free_case())
    y0 = sim.initial_positions
    v_cell = -sim.fiber_velocities(y0)[:, 1].mean()
    v_free = -free.fiber_velocities(y0)[:, 1].mean()
    # Hindered settling: the cell's backflow (the k = 0 mode removed) slows the fiber.
    assert 0.0 < v_cell < v_free
    t_end = 1.2 * side / v_cell  # through the bottom face and on
    res = sim.run(t_end, n_frames=24)
    assert res.status == "completed" and res.cell == case.cell
    com = res.positions.mean(axis=1)
    assert com[-1, 1] < -side / 2  # unwrapped: below the cell it started in
    # Continuous: no frame-to-frame jump larger than the settling distance of a frame.
    steps = np.linalg.norm(np.diff(com, axis=0), axis=1)
    assert np.all(steps < 2.0 * v_free * t_end / 23)


def test_a_force_free_fiber_moves_with_the_mean_flow() -> None:
    u = (0.2, -0.7, 0.0)
    case = free_case(
        cell=Cell.dld(spacing=2.0, row_shift=0.1, depth=1.0),
        weight=0.0,
        flow=UniformFlow(velocity=u),
    )
    sim = Simulation(case)
    v = sim.fiber_velocities(sim.initial_positions)
    np.testing.assert_allclose(v, np.broadcast_to(u, v.shape), rtol=0, atol=1e-12)


def test_a_case_in_a_dld_cell_of_infinitely_deep_posts_runs_planar() -> None:
    base = Case(
        n_beads=8,
        Be=50.0,
        xi=2.0,
        n_rings=3,
        Dx_over_L=0.1,
        Dy_over_L=0.6,
        initial_shape="straight",
    )
    cell = Cell.dld(spacing=2.0, row_shift=0.1, depth=base.post_depth)
    case = base.replace(cell=cell)
    sim = Simulation(case)
    assert sim.system.planar  # a DLD cell and a centred post are mirror-symmetric about z = 0
    res = sim.run(0.5, n_frames=4)
    assert res.status == "completed" and np.all(np.isfinite(res.positions))
    assert res.cell is case.cell


def test_the_run_file_records_the_periodic_box(tmp_path: Path) -> None:
    case = free_case(cell=Cell.dld(spacing=2.0, row_shift=0.1, depth=1.0))
    path = tmp_path / "cell.h5"
    cf = config_from_objects(case, t_end=0.2, n_frames=3)
    run_to_file(cf, path, progress=False, summary=False)
    with h5py.File(path, "r") as f:
        box = f["particles/fiber/box"]
        assert [b.decode() for b in box.attrs["boundary"]] == ["periodic"] * 3
        np.testing.assert_array_equal(box["edges"][()], case.cell.vectors)
    res = load(path)
    assert res.cell == case.cell and res.case.ewald_tolerance == case.ewald_tolerance


def test_a_scene_in_a_cell() -> None:
    n, a = 8, 0.05
    pos = np.column_stack([(np.arange(n) - 3.5) * 2 * a, np.full(n, 0.3), np.zeros(n)])
    scene = Scene([Fiber(pos, a, 0.05)], cell=Cell.cubic(2.0))
    res = Simulation(scene).run(0.05, n_frames=3)
    assert res.status == "completed" and res.cell == Cell.cubic(2.0)
    moved = scene.with_fiber_positions(pos + [0, 0.1, 0])
    assert moved.cell is scene.cell


def test_a_scene_fiber_overlapping_an_image_of_the_post_is_refused() -> None:
    from fiberrs.geometry import conformal_obstacle

    post = conformal_obstacle(0.0, 0.5, 0.05, touching=True)
    n, a = 8, 0.05
    # Straight across x = 2, through the post's image one cell along L_1.
    pos = np.column_stack([2.0 + (np.arange(n) - 3.5) * 2 * a, np.zeros(n), np.zeros(n)])
    fiber = Fiber(pos, a, 0.05)
    Scene([fiber], obstacles=[post])  # free space: nothing there
    with pytest.raises(ConfigError) as e:
        Scene([fiber], obstacles=[post], cell=Cell.cubic(2.0))
    assert e.value.records[0].key == "obstacles"
