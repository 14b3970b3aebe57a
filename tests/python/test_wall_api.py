"""The plane no-slip wall from Python, TOML and the CLI (SPEC §11.2): :class:`fiberrs.Wall`, its
validation, ``Scene`` / ``Case(wall=...)`` with the geometry checks against it, the ``[wall]``
table, the shear flow along a wall, the planar detection, and a sphere settling toward the wall
against Swan & Brady's closed form.

Units: lengths in ``L`` and times in ``T`` for a Case; the sphere test uses ``a = eta = F = 1``.
"""

from __future__ import annotations

import math
import warnings

import fiberrs
import numpy as np
import pytest
from cases import FREE
from click.testing import CliRunner
from fiberrs import Case, ConfigError, Fiber, Scene, Simulation, Wall
from fiberrs.cli import cli
from fiberrs.config import dump_case_toml, parse_case_toml
from fiberrs.flow import ShearFlow, UniformFlow
from fiberrs.schema import check_case_geometry, reference_rows
from scipy.integrate import quad, solve_ivp

#: A floor a distance 0.4 L below the release point of a free fiber (gravity along -y).
FLOOR = Wall(point=(0.0, -0.4, 0.0), normal=(0.0, 1.0, 0.0))


def free_case(**kw: object) -> Case:
    """A small free fiber released straight at the origin (:data:`cases.FREE`)."""
    return Case(**{**FREE, **kw})


# ----------------------------------------------------------------------------------------------
# Wall: validation and geometry
# ----------------------------------------------------------------------------------------------


def test_wall_defaults_and_normalisation() -> None:
    w = Wall()
    assert w.point == (0.0, 0.0, 0.0) and w.normal == (0.0, 0.0, 1.0)
    assert Wall(normal=(0, 0, 3)).normal == (0.0, 0.0, 1.0)
    tilted = Wall(normal=(1.0, 1.0, 0.0))
    np.testing.assert_allclose(tilted.normal, [math.sqrt(0.5), math.sqrt(0.5), 0.0], rtol=1e-15)
    # a normal that is already unit is kept as given (a round trip does not move it)
    assert Wall(normal=tilted.normal).normal == tilted.normal
    # tiny and huge normals normalise without underflow or overflow
    np.testing.assert_allclose(Wall(normal=(0, 1e-300, 0)).normal, [0, 1, 0], rtol=1e-15)
    np.testing.assert_allclose(Wall(normal=(1e300, 1e300, 0)).normal, tilted.normal, rtol=1e-15)
    assert fiberrs.Wall is Wall and "Wall" in fiberrs.__all__
    # value equality: the same plane written the same way is the same wall
    assert Wall(normal=(0, 0, 3)) == Wall() and hash(Wall(normal=(0, 0, 3))) == hash(Wall())
    assert Wall(point=(0, 0, 1)) != Wall()


def test_wall_height_is_signed() -> None:
    w = Wall(point=(1.0, 2.0, 3.0), normal=(0.0, 0.0, -2.0))  # fluid below z = 3
    np.testing.assert_array_equal(w.height([[0.0, 0.0, 1.0], [5.0, 5.0, 4.0]]), [2.0, -1.0])
    assert w.height([0.0, 0.0, 3.0]) == 0.0
    assert w.core() == {"point": [1.0, 2.0, 3.0], "normal": [0.0, 0.0, -1.0]}
    cols = w.columns()
    assert cols["wall"] == repr(w) and cols["wall_point_y"] == 2.0 and cols["wall_normal_z"] == -1.0


@pytest.mark.parametrize(
    ("kwargs", "key", "rule"),
    [
        ({"normal": (0, 0, 0)}, "wall.normal", "nonzero"),
        ({"normal": (0, math.nan, 1)}, "wall.normal", "finite"),
        ({"normal": (0, math.inf, 1)}, "wall.normal", "finite"),
        ({"normal": (0, 1)}, "wall.normal", "3 entries"),
        ({"point": (0, math.inf, 0)}, "wall.point", "finite"),
        ({"point": (0, 0, math.nan)}, "wall.point", "finite"),
        ({"height": 1.0}, "wall.height", "unknown key"),
    ],
)
def test_wall_bad_input_names_the_field(kwargs: dict, key: str, rule: str) -> None:
    with pytest.raises(ConfigError) as exc:
        Wall(**kwargs)
    assert exc.value.keys() == [key]
    assert rule in str(exc.value)
    assert len(str(exc.value).splitlines()) == 1


def test_second_wall_is_refused() -> None:
    for walls in ([Wall(), Wall(point=(0, 0, 1), normal=(0, 0, -1))], (Wall(), Wall())):
        with pytest.raises(ConfigError, match="one wall at a time") as exc:
            free_case(wall=walls)
        assert exc.value.keys() == ["wall"]
        fiber = Fiber(np.eye(3) + [0, 0, 2], 0.1, 1.0)
        with pytest.raises(ConfigError, match="two-wall channels are not supported"):
            Scene([fiber], wall=walls)


def test_wall_given_as_a_table_and_bad_wall_types() -> None:
    case = free_case(wall={"point": (0, -0.4, 0), "normal": (0, 2, 0)})
    assert case.wall.normal == (0.0, 1.0, 0.0)
    with pytest.raises(ConfigError) as exc:
        free_case(wall={"normal": (0, 0, 0)})
    assert exc.value.keys() == ["wall.normal"]
    with pytest.raises(ConfigError, match="must be a fiberrs.Wall") as exc:
        free_case(wall="floor")
    assert exc.value.keys() == ["wall"]


# ----------------------------------------------------------------------------------------------
# Scene / Case with a wall
# ----------------------------------------------------------------------------------------------


def test_case_on_a_floor_integrates_and_stays_above_it() -> None:
    case = free_case(wall=FLOOR)
    sim = Simulation(case)
    assert sim.system.planar  # a y-normal floor keeps the exact planar reduction
    res = sim.run(0.3, n_frames=4)
    assert res.status == "completed"
    assert np.all(FLOOR.height(res.positions.reshape(-1, 3)) > 0.0)
    # the floor slows the fiber: its initial settling speed is below the free one
    free = Simulation(free_case())
    v_wall = -sim.fiber_velocities(res.positions[0])[:, 1].mean()
    v_free = -free.fiber_velocities(res.positions[0])[:, 1].mean()
    assert 0.0 < v_wall < v_free
    # the run file's scene carries the wall (analysis, plots and io see it)
    assert res.case.wall is FLOOR


def test_scene_with_a_wall_integrates() -> None:
    n, a = 8, 0.05
    pos = np.column_stack([(np.arange(n) - 3.5) * 2 * a, np.full(n, 0.3), np.zeros(n)])
    scene = Scene([Fiber(pos, a, 0.05)], wall=Wall(normal=(0, 1, 0)))
    sim = Simulation(scene)
    res = sim.run(0.05, n_frames=3)
    assert res.status == "completed"
    assert np.all(res.positions[..., 1] > 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        moved = scene.with_fiber_positions(pos + [0, 0.1, 0])
    assert moved.wall is scene.wall


def test_fiber_on_or_below_the_wall_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"fiber 0 bead \d+ is at height -0\.1") as exc:
        Simulation(free_case(wall=Wall(point=(0, 0.1, 0), normal=(0, 1, 0))))
    assert exc.value.keys() == ["wall"]
    n, a = 8, 0.05
    pos = np.column_stack([(np.arange(n) - 3.5) * 2 * a, np.zeros(n), np.zeros(n)])
    pos[5, 1] = -0.01
    with pytest.raises(ConfigError, match=r"fiber 1 bead 5 is at height -0\.01") as exc:
        Scene([Fiber(pos + [0, 1, 0], a, 1.0), Fiber(pos, a, 1.0)], wall=Wall(normal=(0, 1, 0)))
    assert exc.value.keys() == ["wall"]
    # a bead centre exactly on the wall is refused too (height must be > 0)
    pos[5, 1] = 0.0
    with pytest.raises(ConfigError, match="height 0 "):
        Scene([Fiber(pos, a, 1.0)], wall=Wall(normal=(0, 1, 0)), check_geometry=False)
    # the Case check of a file (straight fiber at the release point) names the wall as well
    with pytest.raises(ConfigError, match="checked with a straight fiber") as exc:
        check_case_geometry(free_case(wall=Wall(point=(0, 0.5, 0), normal=(0, 1, 0))))
    assert exc.value.keys() == ["wall"]


def _obstacle_case(**kw: object) -> Case:
    """The conformal obstacle of width 1/xi = 0.5 L at the origin, fiber released 1 L above."""
    return Case(
        n_beads=8,
        xi=2.0,
        ds_over_C=0.05,
        Dy_over_L=1.0,
        initial_shape="straight",
        wall=Wall(point=(0.0, -0.1, 0.0), normal=(0.0, 1.0, 0.0)),
        **kw,
    )


def test_obstacle_beads_below_the_wall_are_refused_or_dropped() -> None:
    refused = _obstacle_case()
    beads = np.vstack([o.positions for o in refused.obstacles()])
    below = int(np.sum(beads[:, 1] + 0.1 <= 0.0))
    assert 0 < below < len(beads)
    lowest = float(np.min(beads[:, 1] + 0.1))
    with pytest.raises(ConfigError, match=f"{below} of {len(beads)} obstacle beads") as exc:
        check_case_geometry(refused)
    assert exc.value.keys() == ["wall"] and f"{lowest:g}" in str(exc.value)
    with pytest.raises(ConfigError, match='obstacle_below_wall = "drop"'):
        Simulation(refused)

    dropped = _obstacle_case(obstacle_below_wall="drop")
    check_case_geometry(dropped)
    sim = Simulation(dropped)
    assert sim.scene.n_dropped_obstacle_beads == below
    assert sim.system.n_obstacle_beads == len(beads) - below
    kept = beads[beads[:, 1] + 0.1 > 0.0]
    np.testing.assert_array_equal(sim.obstacle_positions, kept)
    res = sim.run(0.02, n_frames=2)
    np.testing.assert_array_equal(res.obstacle_positions, kept)
    assert res.obstacle_radii.shape == (len(kept),)
    with pytest.raises(ConfigError, match="one of 'refuse', 'drop'") as exc:
        _obstacle_case(obstacle_below_wall="keep")
    assert exc.value.keys() == ["obstacle_below_wall"]


# ----------------------------------------------------------------------------------------------
# TOML and the CLI
# ----------------------------------------------------------------------------------------------


def test_wall_toml_round_trip_case_and_scene() -> None:
    case = _obstacle_case(obstacle_below_wall="drop")
    text = dump_case_toml(case, t_end=0.1, n_frames=3)
    assert "[wall]" in text and 'obstacle_below_wall = "drop"' in text
    back = parse_case_toml(text, check=True).build()
    assert back.wall.point == case.wall.point and back.wall.normal == case.wall.normal
    assert back.obstacle_below_wall == "drop"
    assert dump_case_toml(back, t_end=0.1, n_frames=3) == text

    n, a = 8, 0.05
    pos = np.column_stack([(np.arange(n) - 3.5) * 2 * a, np.full(n, 0.3), np.zeros(n)])
    tilted = Wall(point=(0.0, 0.0, -0.5), normal=(0.0, 0.3, 1.0))
    scene = Scene([Fiber(pos, a, 0.05)], wall=tilted)
    back_scene = parse_case_toml(dump_case_toml(scene, t_end=0.1)).build()
    assert back_scene.wall.normal == tilted.normal and back_scene.wall.point == tilted.point
    assert back_scene.obstacle_below_wall == "refuse"


def test_wall_toml_errors_name_the_key() -> None:
    text = dump_case_toml(free_case(wall=FLOOR), t_end=0.1)
    for bad, key, rule in [
        ("normal = [0.0, 0.0, 0.0]", "wall.normal", "nonzero"),
        ("normal = [0.0, nan, 0.0]", "wall.normal", "finite"),
        ("normal = [0.0, 1.0]", "wall.normal", "3 entries"),
    ]:
        with pytest.raises(ConfigError, match=rule) as exc:
            parse_case_toml(text.replace("normal = [0.0, 1.0, 0.0]", bad))
        [got] = exc.value.keys()  # the entry of a vector is named (wall.normal[1])
        assert got.startswith(key), got
    with pytest.raises(ConfigError) as exc:
        parse_case_toml(text.replace("point = [0.0, -0.4, 0.0]", "point = [0.0, inf, 0.0]"))
    assert exc.value.keys() == ["wall.point[1]"]
    two = text + "\n[[wall]]\npoint = [0.0, 1.0, 0.0]\nnormal = [0.0, -1.0, 0.0]\n"
    two = two.replace("[wall]\n", "[[wall]]\n", 1)
    with pytest.raises(ConfigError, match="one wall at a time") as exc:
        parse_case_toml(two)
    assert exc.value.keys() == ["wall"]


def test_cli_schema_validate_and_run_with_a_wall(tmp_path) -> None:  # noqa: ANN001
    rows = {key for key, *_ in reference_rows()["wall"]}
    assert rows == {"point", "normal", "obstacle_below_wall"}
    runner = CliRunner()
    out = runner.invoke(cli, ["schema"])
    assert out.exit_code == 0 and "wall" in out.output and "obstacle_below_wall" in out.output
    path = tmp_path / "floor.toml"
    path.write_text(dump_case_toml(free_case(wall=FLOOR), t_end=0.05, n_frames=2))
    out = runner.invoke(cli, ["validate", str(path)])
    assert out.exit_code == 0, out.output
    run = runner.invoke(cli, ["run", str(path), "-o", str(tmp_path / "floor.h5")])
    assert run.exit_code == 0, run.output
    res = fiberrs.load(tmp_path / "floor.h5")
    assert res.case.wall.point == FLOOR.point
    assert np.all(FLOOR.height(res.positions.reshape(-1, 3)) > 0.0)
    bad = tmp_path / "bad.toml"
    bad.write_text(path.read_text().replace("normal = [0.0, 1.0, 0.0]", "normal = [0, 0, 0]"))
    out = runner.invoke(cli, ["validate", str(bad)])
    assert out.exit_code != 0 and "wall.normal" in out.output


# ----------------------------------------------------------------------------------------------
# Flows along a wall
# ----------------------------------------------------------------------------------------------


def _wall_grid(wall: Wall) -> np.ndarray:
    n = wall.unit_normal
    e1 = np.cross(n, [0.3, 0.5, 0.7])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    s = np.linspace(-3.0, 3.0, 7)
    return np.array([wall.point_array + x * e1 + y * e2 for x in s for y in s])


@pytest.mark.parametrize(
    ("wall", "direction"),
    [
        (FLOOR, "x"),
        (FLOOR, (0.0, 0.0, -2.0)),
        (Wall(point=(0.5, -1.0, 0.2), normal=(1.0, 1.0, 0.0)), (1.0, -1.0, 0.0)),
        (Wall(point=(0.1, 0.2, -0.7), normal=(0.2, -0.3, 1.0)), (1.0, 0.0, -0.2)),
    ],
)
def test_shear_along_the_wall_vanishes_on_it(wall: Wall, direction: object) -> None:
    rate = 1.7
    flow = wall.shear(rate, direction)
    grid = _wall_grid(wall)
    # on the wall u = rate (n . (r - p)) t = 0 up to the round-off of n . (r - p) (|r - p| <= 5)
    assert np.max(np.abs(flow.velocity_at(grid))) <= 10 * rate * 5.0 * np.finfo(float).eps
    # one unit above the wall it is rate t, with t the unit flow direction
    t = np.asarray(direction if not isinstance(direction, str) else (1.0, 0.0, 0.0), dtype=float)
    t /= np.linalg.norm(t)
    np.testing.assert_allclose(
        flow.velocity_at(grid + wall.unit_normal), np.tile(rate * t, (len(grid), 1)), atol=1e-14
    )
    assert abs(np.trace(np.asarray(flow.gradient))) <= 1e-15 * rate
    assert wall.slip(flow) <= fiberrs.wall.SLIP_TOL


def test_shear_across_the_wall_is_refused() -> None:
    for direction in ("y", (0.0, 1.0, 0.0), (1.0, 1e-6, 0.0)):
        with pytest.raises(ConfigError, match="must be tangent to the wall") as exc:
            FLOOR.shear(1.0, direction)
        assert exc.value.keys() == ["direction"]
    with pytest.raises(ConfigError) as exc:
        FLOOR.shear(1.0, (0.0, 0.0, 0.0))
    assert exc.value.keys() == ["direction"]
    with pytest.raises(ConfigError) as exc:
        FLOOR.shear(1.0, "w")
    assert exc.value.keys() == ["direction"]


def test_flow_that_slips_on_the_wall_warns() -> None:
    with pytest.warns(UserWarning, match="does not vanish on the wall"):
        free_case(wall=FLOOR, flow=UniformFlow(velocity=(0.3, 0.0, 0.0)))
    with pytest.warns(UserWarning, match="no-slip"):
        free_case(wall=FLOOR, flow=ShearFlow(rate=1.0))  # zero at y = 0, not on the floor
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the same shear, zero on the floor y = -0.4, and the wall's own shear: no warning
        case = free_case(wall=FLOOR, flow=ShearFlow(rate=1.0, origin=-0.4))
        sim = Simulation(free_case(wall=FLOOR, flow=FLOOR.shear(1.0)))
        sim.run(0.02, n_frames=2)
    assert case.flow is not None and sim.system.planar


# ----------------------------------------------------------------------------------------------
# Planar detection
# ----------------------------------------------------------------------------------------------


def test_planar_detection_needs_an_in_plane_normal() -> None:
    assert FLOOR.mirror_symmetric
    assert Simulation(free_case(wall=FLOOR)).system.planar
    side = Wall(point=(-2.0, 0.0, 0.0), normal=(1.0, 0.2, 0.0))
    assert side.mirror_symmetric and Simulation(free_case(wall=side)).system.planar
    back = Wall(point=(0.0, 0.0, -0.3), normal=(0.0, 0.0, 1.0))
    assert not back.mirror_symmetric
    assert not Simulation(free_case(wall=back)).system.planar
    with pytest.raises(fiberrs.FiberrsError):
        Simulation(free_case(wall=back), planar=True)


# ----------------------------------------------------------------------------------------------
# A sphere settling toward the wall (Swan & Brady's closed form) and the rigid rod
# ----------------------------------------------------------------------------------------------

#: Relative tolerance of the settling integration.
SETTLE_RTOL = 1e-10


def test_sphere_settling_time_toward_the_wall_matches_swan_brady() -> None:
    """A sphere (a = eta = 1) pushed toward the wall by F = 1 from h0 = 6 to h1 = 1.2:
    ``dh/dt = -F M_perp(h)`` integrated through ``rpy_matrix(wall=)`` against the quadrature
    ``T = int_h1^h0 dh / (F M_perp(h))`` with ``6 pi eta a M_perp = 1 - 9z/8 + z^3/2 - z^5/8``,
    ``z = a / h``. The integrator's global relative error is bounded by its rtol times the
    number of e-folds the solution goes through (ln(h0/h1) ~ 1.6) times a safety factor of 10
    for the error estimator; the quadrature is converged to 1e-13."""
    a, eta, force, h0, h1 = 1.0, 1.0, 1.0, 6.0, 1.2
    wall = Wall(point=(0.3, -0.2, 0.5), normal=(0.0, 0.0, 1.0)).core()

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        m = fiberrs.rpy_matrix(np.array([[0.3, -0.2, 0.5 + y[0]]]), [a], eta, wall=wall)
        return [-force * m[2, 2]]

    def reached(_t: float, y: np.ndarray) -> float:
        return y[0] - h1

    reached.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(
        rhs, (0.0, 1e3), [h0], method="DOP853", rtol=SETTLE_RTOL, atol=1e-14, events=reached
    )
    t_num = float(sol.t_events[0][0])

    def m_perp(h: float) -> float:
        z = a / h
        return (1 - 9 * z / 8 + z**3 / 2 - z**5 / 8) / (6 * math.pi * eta * a)

    t_exact, err = quad(lambda h: 1.0 / (force * m_perp(h)), h1, h0, epsabs=0, epsrel=1e-13)
    assert err <= 1e-12 * t_exact
    tol = 10 * SETTLE_RTOL * math.log(h0 / h1)
    assert abs(t_num - t_exact) <= tol * t_exact, (t_num, t_exact)
    # and the free sphere would take the Stokes time (h0 - h1) 6 pi eta a / F: the wall slows it
    assert t_exact > (h0 - h1) * 6 * math.pi * eta * a / force


def test_rigid_settling_speed_near_a_wall() -> None:
    n = 16
    free = fiberrs.rigid_settling_speed(n)
    assert fiberrs.rigid_settling_speed(n, wall=None) == free
    speeds = []
    for h in (0.2, 1.0, 1e3, 1e4):
        floor = Wall(point=(0.0, -h, 0.0), normal=(0.0, 1.0, 0.0))
        speeds.append(fiberrs.rigid_settling_speed(n, wall=floor))
    assert speeds[0] < speeds[1] < speeds[2] < speeds[3] < free  # slower the closer the wall
    # far from the wall the correction falls off as 1/h (the image Stokeslet's leading order):
    # h (V_free - V(h)) is the same at h = 1e3 and 1e4 to O(1/h) = 1e-3 relative, within 2%
    c3, c4 = 1e3 * (free - speeds[2]), 1e4 * (free - speeds[3])
    assert abs(c3 - c4) <= 0.02 * c4
    with pytest.raises(ValueError, match="center: the rod reaches the wall"):
        fiberrs.rigid_settling_speed(n, wall=Wall(point=(0, 0, 0), normal=(1.0, 0.0, 0.0)))


# ----------------------------------------------------------------------------------------------
# Figures draw the wall
# ----------------------------------------------------------------------------------------------


def test_figures_draw_the_wall_and_mask_the_solid() -> None:
    pytest.importorskip("matplotlib")
    from fiberrs import plotting

    res = Simulation(free_case(wall=FLOOR, flow=FLOOR.shear(1.0))).run(0.02, n_frames=2)
    artists = plotting.plot_trajectory(res)
    assert any(getattr(x, "get_label", lambda: "")() == "wall" for x in artists)
    flow_artists = plotting.plot_flow(res, resolution=16, extent=(-1.0, 1.0, -1.0, 1.0))
    assert any(getattr(x, "get_label", lambda: "")() == "wall" for x in flow_artists)
    # a wall normal to z does not cut the fiber plane: nothing drawn for it
    back = Wall(point=(0.0, 0.0, -0.3), normal=(0.0, 0.0, 1.0))
    assert plotting._draw_wall(back, plotting._axes(None)) == []
