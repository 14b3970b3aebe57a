"""Ambient flows (SPEC §11.1): the flow objects, their case-file table and bad input, and the
physics through the Rust core (a held sphere is Stokes' sphere; a free fiber is carried by the
flow bead by bead; a far obstacle disturbs the flow as its Stokeslet)."""

from __future__ import annotations

import math

import fiberrs
import numpy as np
import pytest
from cases import FAST
from fiberrs import CallableFlow, LinearFlow, PoiseuilleFlow, ShearFlow, UniformFlow
from fiberrs.config import config_from_objects, parse_case_toml
from fiberrs.errors import ConfigError
from fiberrs.flow import planar_extension, rotation

RNG = np.random.default_rng(7)
POINTS = RNG.normal(size=(6, 3))


# ----------------------------------------------------------------------------------------------
# The flow objects
# ----------------------------------------------------------------------------------------------


def _fd_gradient(flow: object, points: np.ndarray, h: float = 1e-6) -> np.ndarray:
    out = np.zeros((points.shape[0], 3, 3))
    for b in range(3):
        e = np.zeros(3)
        e[b] = h
        out[:, :, b] = (flow.velocity_at(points + e) - flow.velocity_at(points - e)) / (2 * h)
    return out


@pytest.mark.parametrize(
    "flow",
    [
        UniformFlow((0.3, -1.0, 0.2)),
        LinearFlow([[0.0, 1.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0]], origin=(1, 2, 0)),
        ShearFlow(2.0, direction="x", gradient="y", origin=0.5),
        PoiseuilleFlow(1.5, direction="y", across="x", center=0.2, half_width=2.0),
        planar_extension(0.7),
        rotation((0.0, 0.0, 1.3), origin=(0.5, 0.0, 0.0)),
    ],
)
def test_gradient_is_the_derivative_of_the_velocity(flow: object) -> None:
    """``gradient_at`` is ``du_a/dr_b`` (central differences, exact to round-off for these
    polynomial flows: error ~ 1e-10 for h = 1e-6) and every flow is incompressible."""
    g = flow.gradient_at(POINTS)
    np.testing.assert_allclose(g, _fd_gradient(flow, POINTS), atol=1e-8)
    np.testing.assert_allclose(np.trace(g, axis1=1, axis2=2), 0.0, atol=1e-12)


def test_named_linear_flows() -> None:
    s = ShearFlow(2.0, origin=0.5)
    np.testing.assert_allclose(s.velocity_at([[3.0, 1.5, -1.0]]), [[2.0, 0.0, 0.0]])
    r = rotation((0.0, 0.0, 1.0))
    np.testing.assert_allclose(r.velocity_at([[1.0, 0.0, 0.0]]), [[0.0, 1.0, 0.0]], atol=1e-15)
    e = planar_extension(1.0)
    np.testing.assert_allclose(e.velocity_at([[1.0, 2.0, 3.0]]), [[1.0, -2.0, 0.0]])


def test_poiseuille_profile_and_laplacian() -> None:
    p = PoiseuilleFlow(2.0, direction="x", across="y", center=1.0, half_width=0.5)
    u = p.velocity_at([[0.0, 1.0, 0.0], [0.0, 1.5, 0.0], [0.0, 1.25, 0.0]])
    np.testing.assert_allclose(u[:, 0], [2.0, 0.0, 1.5])
    np.testing.assert_allclose(p.laplacian_at([[0.0, 0.0, 0.0]]), [[-16.0, 0.0, 0.0]])
    a = 0.1
    faxen = p.faxen_velocity_at([[0.0, 1.0, 0.0]], [a])
    assert faxen[0, 0] == pytest.approx(2.0 - a**2 / 6 * 16.0)


@pytest.mark.parametrize(
    ("make", "key", "rule"),
    [
        (lambda: UniformFlow((1.0, 2.0)), "flow.velocity", "must have exactly 3 entries"),
        (lambda: UniformFlow((math.nan, 0, 0)), "flow.velocity", "finite"),
        (lambda: LinearFlow(np.eye(3)), "flow.gradient", "an incompressible flow needs trace"),
        (lambda: LinearFlow([[1, 0], [0, 1]]), "flow.gradient", "3 x 3"),
        (lambda: ShearFlow(1.0, direction="y"), "flow.gradient", "must differ from direction"),
        (lambda: ShearFlow(1.0, direction="w"), "flow.direction", "must be one of"),
        (lambda: ShearFlow(math.inf), "flow.rate", "finite"),
        (lambda: PoiseuilleFlow(1.0, half_width=0.0), "flow.half_width", "must be > 0"),
        (lambda: PoiseuilleFlow(1.0, half_width=1.0, across="x"), "flow.across", "differ"),
        (lambda: PoiseuilleFlow(1.0), "flow.half_width", "required"),
        (lambda: fiberrs.Case(flow=3.0), "flow", "must be a fiberrs flow"),
    ],
)
def test_bad_flow_input_names_the_field(make: object, key: str, rule: str) -> None:
    with pytest.raises(ConfigError) as info:
        make()
    assert info.value.records[0].key == key, info.value
    assert rule in str(info.value)


def test_callable_flow_checks_its_function() -> None:
    good = CallableFlow(lambda r: (np.ones_like(r), np.zeros((len(r), 3, 3))))
    u, g = good.evaluate(POINTS)
    assert u.shape == (6, 3) and g.shape == (6, 3, 3) and good.speed == pytest.approx(math.sqrt(3))
    with pytest.raises(ConfigError, match="velocity must have shape"):
        CallableFlow(lambda r: (np.ones(3), np.zeros((len(r), 3, 3)))).evaluate(POINTS)

    def nan_at_third(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.zeros_like(r)
        u[2, 1] = np.nan
        return u, np.zeros((len(r), 3, 3))

    with pytest.raises(ConfigError, match=r"non-finite value at point 2 = \["):
        CallableFlow(nan_at_third).evaluate(POINTS)
    with pytest.raises(ConfigError, match=r"trace\(gradient\) = 0"):
        CallableFlow(lambda r: (r, np.broadcast_to(np.eye(3), (len(r), 3, 3)))).evaluate(POINTS)
    with pytest.raises(ConfigError, match="must return"):
        CallableFlow(lambda r: np.zeros_like(r)).evaluate(POINTS)
    with pytest.raises(ConfigError, match="callable"):
        CallableFlow(3)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------
# Cases, scenes and files
# ----------------------------------------------------------------------------------------------


def test_case_flow_groups() -> None:
    """``U / V_perp`` and ``mu = 8 pi U Be`` (uniform) or ``8 pi gamma Be`` (shear) in Case
    units (SPEC §11.1)."""
    case = fiberrs.Case(**FAST, flow=UniformFlow((0.0, -0.25, 0.0)), weight=0.0)
    assert case.flow_speed_ratio == pytest.approx(0.25 / case.v_perp)
    assert case.elastoviscous_number == pytest.approx(8 * math.pi * 0.25 * FAST["Be"])
    shear = fiberrs.Case(**FAST, flow=ShearFlow(0.5))
    assert shear.elastoviscous_number == pytest.approx(8 * math.pi * 0.5 * FAST["Be"])
    assert fiberrs.Case(**FAST).flow_speed_ratio is None
    assert case.scene(fiberrs.Simulation(fiberrs.Case(**FAST)).initial_positions).flow is case.flow


@pytest.mark.parametrize(
    "flow",
    [
        UniformFlow((0.0, -1.0, 0.0)),
        LinearFlow([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], origin=(0, 1, 0)),
        ShearFlow(0.5, direction="y", gradient="x"),
        PoiseuilleFlow(1.0, direction="y", across="x", half_width=3.0),
    ],
)
def test_flow_table_round_trip(flow: object) -> None:
    cf = config_from_objects(fiberrs.Case(**FAST, flow=flow), t_end=1.0, n_frames=2)
    text = cf.to_toml()
    assert "[flow]" in text and f'kind = "{flow.kind}"' in text
    back = parse_case_toml(text).to_case().flow
    assert type(back) is type(flow) and back.core() == flow.core()


def test_flow_table_errors_are_keyed() -> None:
    cf = config_from_objects(fiberrs.Case(**FAST, flow=ShearFlow(0.5)), t_end=1.0, n_frames=2)
    text = cf.to_toml(comments=False)
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text.replace('kind = "shear"', 'kind = "couette"'))
    assert info.value.keys() == ["flow.kind"]
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text.replace("rate = 0.5", "rate = [1.0]"))
    assert info.value.keys() == ["flow.rate"]
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text.replace('direction = "x"', 'direction = "y"')).to_case()
    assert info.value.keys() == ["flow.gradient"]
    with pytest.raises(ConfigError) as info:
        parse_case_toml(text.replace("rate = 0.5", "rate = 0.5\nspeed = 3.0"))
    assert info.value.keys() == ["flow.speed"]


def test_obstacle_from_beads() -> None:
    obs = fiberrs.Obstacle.from_beads([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]], [0.1, 0.2])
    assert obs.kind == "beads" and obs.n_beads == 2 and not obs.has_contour
    np.testing.assert_array_equal(obs.radii, [0.1, 0.2])
    with pytest.raises(ValueError, match="radii"):
        fiberrs.Obstacle.from_beads([[0.0, 0.0, 0.0]], -1.0)
    with pytest.raises(ValueError, match="positions"):
        fiberrs.Obstacle.from_beads([[0.0, 0.0]], 1.0)
    fiber = fiberrs.Fiber(fiberrs.case.straight_fiber(8, 0.05) + [0.0, 0.06, 0.0], 0.05, 1.0)
    with pytest.raises(ConfigError, match="overlaps"):
        fiberrs.Scene([fiber], [obs])
    scene = fiberrs.Scene([fiber.__class__(fiber.positions + [0, 1, 0], 0.05, 1.0)], [obs])
    cf = config_from_objects(scene, t_end=1.0)
    back = parse_case_toml(cf.to_toml()).to_scene()
    np.testing.assert_array_equal(back.obstacle_radii, [0.1, 0.2])


# ----------------------------------------------------------------------------------------------
# Physics through Simulation (SPEC §11.1)
# ----------------------------------------------------------------------------------------------


def _far_fiber(n: int = 12, a: float = 0.05, y: float = 0.0, x: float = 0.0) -> fiberrs.Fiber:
    return fiberrs.Fiber(fiberrs.case.straight_fiber(n, a) + [x, y, 0.0], a, 1.0, weight=1.0)


def test_held_sphere_is_stokes_sphere() -> None:
    """One obstacle bead of radius a held in a uniform flow U: lambda_inf = -6 pi eta a U and
    the flow past it is Stokes' solution, exactly (RPY between a point probe and a sphere is
    the Faxén-corrected Stokeslet, which is Stokes' solution for r >= a)."""
    a, eta = 0.3, 1.7
    u_inf = np.array([0.4, -1.0, 0.25])
    sphere = fiberrs.Obstacle.from_beads([[0.0, 0.0, 0.0]], a)
    scene = fiberrs.Scene(
        [_far_fiber(y=40.0)], [sphere], viscosity=eta, flow=UniformFlow(tuple(u_inf))
    )
    sim = fiberrs.Simulation(scene)
    np.testing.assert_allclose(sim.system.lambda_inf[0], -6 * np.pi * eta * a * u_inf, rtol=1e-12)
    dirs = RNG.normal(size=(50, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = a * (1.0 + 9.0 * RNG.random(50))
    pts = dirs * dist[:, None]
    rh = dirs
    rdotu = rh @ u_inf
    stokes = (
        u_inf
        - (3 * a / (4 * dist) + a**3 / (4 * dist**3))[:, None] * u_inf
        - ((3 * a / (4 * dist) - 3 * a**3 / (4 * dist**3)) * rdotu)[:, None] * rh
    )
    np.testing.assert_allclose(sim.flow_at(pts), stokes, atol=1e-12 * np.linalg.norm(u_inf))


def test_free_fiber_is_carried_by_uniform_flow() -> None:
    """No obstacle, uniform U: every bead's velocity is the quiescent one plus U (exactly), the
    trajectory is the quiescent one translated by U t and the shape is unchanged (to the BDF
    tolerance: rtol 1e-8 on O(1) positions)."""
    u = np.array([0.3, 0.5, 0.0])
    base = {"n_beads": 16, "Be": 50.0, "with_obstacle": False, "initial_shape": "straight"}
    still = fiberrs.Simulation(fiberrs.Case(**base), rtol=1e-8, atol=1e-10)
    moving = fiberrs.Simulation(
        fiberrs.Case(**base, flow=UniformFlow(tuple(u))), rtol=1e-8, atol=1e-10
    )
    jitter = RNG.normal(scale=1e-3, size=still.initial_positions.shape)
    x = still.initial_positions + jitter * [1.0, 1.0, 0.0]
    np.testing.assert_allclose(
        moving.fiber_velocities(x), still.fiber_velocities(x) + u, rtol=0, atol=1e-12
    )
    r0 = still.run(2.0, n_frames=5)
    r1 = moving.run(2.0, n_frames=5)
    shifted = r0.positions + u * r0.times[:, None, None]
    np.testing.assert_allclose(r1.positions, shifted, atol=1e-6)


def test_free_fiber_in_solid_body_rotation() -> None:
    """u = Omega x (r - r_0): velocities differ from the quiescent ones by exactly
    Omega x (r_i - r_0) (3D, out-of-plane rotation axis included)."""
    omega, origin = np.array([0.2, -0.1, 0.7]), np.array([0.3, -0.2, 0.1])
    fib = _far_fiber(n=10)
    pos = fib.positions + RNG.normal(scale=1e-3, size=fib.positions.shape)
    fib = fiberrs.Fiber(pos, fib.radius, fib.bending_modulus)
    still = fiberrs.Simulation(fiberrs.Scene([fib]), planar=False)
    turning = fiberrs.Simulation(
        fiberrs.Scene([fib], flow=rotation(tuple(omega), origin=tuple(origin))), planar=False
    )
    want = still.fiber_velocities(pos) + np.cross(omega, pos - origin)
    np.testing.assert_allclose(turning.fiber_velocities(pos), want, rtol=0, atol=1e-12)


def test_far_obstacle_disturbs_as_its_stokeslet() -> None:
    """A force-free (neutrally buoyant, straight) fiber 50 L from a held obstacle in a uniform
    flow moves with U plus the obstacle's disturbance, whose size is bounded by its Stokeslet:
    |u_d| <= |sum_o lambda_o| / (4 pi eta d) (1 + 2 R / d) with R the obstacle's radius about
    its centre (the Oseen tensor's largest eigenvalue is 2 / (8 pi eta d), and the nearest
    bead is at d - R at worst)."""
    u = np.array([0.0, -1.0, 0.0])
    case = fiberrs.Case(
        n_beads=32,
        Be=100.0,
        xi=1.0,
        ds_over_C=0.02,
        Dy_over_L=-50.0,
        initial_shape="straight",
        weight=0.0,
        flow=UniformFlow(tuple(u)),
    )
    sim = fiberrs.Simulation(case)
    v = sim.fiber_velocities(sim.initial_positions)
    lam = np.asarray(sim.system.lambda_inf)
    opos = sim.obstacle_positions
    d = float(np.min(np.linalg.norm(sim.initial_positions[:, None] - opos[None], axis=2)))
    radius = float(np.max(np.linalg.norm(opos[:, :2], axis=1)))
    bound = np.linalg.norm(lam.sum(axis=0)) / (4 * np.pi * d) * (1 + 2 * radius / d)
    dev = np.linalg.norm(v - u, axis=1)
    assert np.max(dev) <= bound
    assert np.max(dev) > 0.1 * bound  # the disturbance is there, of the Stokeslet's size


def test_callable_flow_matches_the_analytic_one() -> None:
    """A CallableFlow returning a shear flow gives the analytic ShearFlow's velocities and
    Jacobian (Faxén is zero for linear flows) with an obstacle present (lambda_inf from the
    given obstacle velocities)."""
    shear = ShearFlow(0.8, origin=0.3)
    as_fn = CallableFlow(lambda r: (shear.velocity_at(r), shear.gradient_at(r)))
    base = {**FAST, "weight": 0.0, "Dy_over_L": 1.5}
    a = fiberrs.Simulation(fiberrs.Case(**base, flow=shear), planar=False)
    b = fiberrs.Simulation(fiberrs.Case(**base, flow=as_fn))
    x = a.initial_positions
    np.testing.assert_allclose(b.fiber_velocities(x), a.fiber_velocities(x), atol=1e-12)
    y = x.reshape(-1)
    np.testing.assert_allclose(b.system.jacobian(0.0, y), a.system.jacobian(0.0, y), atol=1e-9)
    np.testing.assert_allclose(b.flow_at(x + 0.3), a.flow_at(x + 0.3), atol=1e-12)
    with pytest.raises(ConfigError, match="planar"):
        fiberrs.Simulation(fiberrs.Case(**base, flow=as_fn), planar=True)


def test_flow_run_through_a_case_file(tmp_path: object) -> None:
    """A neutrally buoyant fiber carried down by a uniform flow onto the obstacle, from a case
    file: it runs, meets the obstacle and moves on, and the run file keeps the flow."""
    from fiberrs.runner import run_to_file

    case = fiberrs.Case(**{**FAST, "Dx_over_L": 0.1}, weight=0.0, flow=UniformFlow((0, -0.5, 0)))
    cf = config_from_objects(case, t_end=8.0, n_frames=41)
    out = tmp_path / "flow.h5"  # type: ignore[operator]
    res = run_to_file(cf, out, progress=False)
    assert res.status == "completed"
    assert fiberrs.analysis.first_contact_time(res) is not None
    back = fiberrs.load(out)
    assert isinstance(back.case.flow, UniformFlow)
    np.testing.assert_allclose(back.positions, res.positions)
