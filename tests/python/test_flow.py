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
