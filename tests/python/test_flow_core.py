"""The ambient flow of the Rust core (SPEC §11.1) through ``fiberrs._core.System(flow=...)``:
exact solutions (Stokes drag and Stokes flow past a sphere, a free fiber carried by a linear
flow, the Faxén term of a Poiseuille profile), the Jacobian's flow terms against finite
differences, the ``given`` kind, and validation."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
from fiberrs import _core

EPS = np.finfo(float).eps
A = 0.05  # fiber bead radius
ETA = 1.3


def fiber_system(
    n: int,
    obstacle: np.ndarray | None = None,
    obstacle_radii: np.ndarray | None = None,
    flow: dict[str, Any] | None = None,
    planar: bool = False,
    weight: float = 1.0,
) -> Any:
    """One fiber of ``n`` beads of radius ``A`` (bending modulus 0.01, ``Be``-like stiffness)."""
    b = 0.01
    return _core.System(
        fiber_n_beads=[n],
        fiber_radius=[A],
        bending_modulus=[b],
        stretching_modulus=[4 * b / A**2],
        bead_force=[[0.0, -weight / n, 0.0]],
        obstacle_positions=obstacle,
        obstacle_radii=obstacle_radii,
        viscosity=ETA,
        planar=planar,
        flow=flow,
    )


def wiggly_fiber(n: int, seed: int = 0, planar: bool = False) -> np.ndarray:
    """A 3D (or planar) chain with bonds near the rest length ``2A``."""
    rng = np.random.default_rng(seed)
    steps = np.column_stack(
        [np.ones(n - 1), rng.uniform(-0.4, 0.4, n - 1), rng.uniform(-0.4, 0.4, n - 1)]
    )
    if planar:
        steps[:, 2] = 0.0
    steps *= (2 * A * rng.uniform(0.95, 1.05, n - 1) / np.linalg.norm(steps, axis=1))[:, None]
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)]) + np.array([0.1, 0.2, 0.0])


def ring(n: int, radius: float, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    phi = 2 * np.pi * np.arange(n) / n
    return np.column_stack(
        [center[0] + radius * np.cos(phi), center[1] + radius * np.sin(phi), np.zeros(n)]
    )


def probe_block(p: np.ndarray, r: np.ndarray, a: float, eta: float = ETA) -> np.ndarray:
    """RPY block ``M(p, r; 0, a)`` of a point probe and a sphere (SPEC §1.1: regimes I and III;
    II is empty for a zero radius)."""
    d = p - r
    dist = np.linalg.norm(d)
    if dist <= a:
        return np.eye(3) / (6 * np.pi * eta * a)
    e = d / dist
    f = (1 + a**2 / (3 * dist**2)) / (8 * np.pi * eta * dist)
    g = (1 - a**2 / dist**2) / (8 * np.pi * eta * dist)
    return f * np.eye(3) + g * np.outer(e, e)


def uniform(u: Any) -> dict[str, Any]:
    return {"kind": "uniform", "velocity": list(u)}


def linear(g: Any, origin: Any = (0, 0, 0), velocity: Any = (0, 0, 0)) -> dict[str, Any]:
    return {
        "kind": "linear",
        "velocity": list(velocity),
        "gradient": np.asarray(g, dtype=float).tolist(),
        "origin": list(origin),
    }


def poiseuille(umax: float, direction: Any, across: Any, center: float, h: float) -> dict[str, Any]:
    return {
        "kind": "poiseuille",
        "max_velocity": umax,
        "direction": list(direction),
        "across": list(across),
        "center": center,
        "half_width": h,
    }


# --------------------------------------------------------------------------------------------
# Exact solutions


def test_one_obstacle_bead_gives_stokes_drag_and_stokes_flow_past_a_sphere() -> None:
    a, u = 0.4, np.array([0.3, -1.2, 0.5])
    center = np.array([0.2, -0.1, 0.3])
    sys = fiber_system(5, center[None, :], np.array([a]), flow=uniform(u), weight=0.0)
    lam = sys.lambda_inf
    assert lam.shape == (1, 3)
    np.testing.assert_allclose(lam[0], -6 * np.pi * ETA * a * u, rtol=1e-12, atol=0)
    rng = np.random.default_rng(5)
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    r = a * np.exp(rng.uniform(np.log(1.0 + 1e-9), np.log(80.0), 200))
    points = center + dirs * r[:, None]
    got = sys.flow_at(points)
    rh = dirs
    udotr = rh @ u
    stokes = (
        u
        - (3 * a / (4 * r) + a**3 / (4 * r**3))[:, None] * u
        - ((3 * a / (4 * r) - 3 * a**3 / (4 * r**3)) * udotr)[:, None] * rh
    )
    # Relative to |U|: the velocity vanishes on the sphere, so a pointwise relative error is
    # meaningless there.
    np.testing.assert_allclose(got, stokes, rtol=0, atol=1e-12 * np.linalg.norm(u))
    # On the surface the fluid is at rest (no slip).
    np.testing.assert_allclose(sys.flow_at(center + a * dirs), 0.0, atol=1e-12 * np.linalg.norm(u))


def test_free_fiber_moves_with_a_uniform_flow_added_bead_by_bead() -> None:
    pos = wiggly_fiber(9, seed=1)
    u = np.array([0.7, 0.2, -0.4])
    quiet, moving = fiber_system(9), fiber_system(9, flow=uniform(u))
    y = quiet.state_from_positions(pos)
    r0, r1 = quiet.rhs(0.0, y), moving.rhs(0.0, y)
    scale = np.abs(r0).max() + np.linalg.norm(u)
    np.testing.assert_allclose(r1 - r0, np.tile(u, 9), rtol=0, atol=4 * EPS * scale)
    np.testing.assert_allclose(
        moving.velocities(pos), quiet.velocities(pos) + u, atol=4 * EPS * scale
    )
    assert moving.lambda_inf.shape == (0, 3)
    # The shape is unchanged: the Jacobian is the same (uniform flow: no gradient).
    np.testing.assert_array_equal(moving.jacobian(0.0, y), quiet.jacobian(0.0, y))


def test_free_fiber_in_solid_body_rotation_turns_with_it() -> None:
    pos = wiggly_fiber(9, seed=2)
    omega = np.array([0.3, -0.5, 0.8])
    origin = np.array([1.5, -0.7, 0.4])
    g = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    quiet, turning = fiber_system(9), fiber_system(9, flow=linear(g, origin))
    y = quiet.state_from_positions(pos)
    expected = np.cross(omega, pos - origin)
    diff = (turning.rhs(0.0, y) - quiet.rhs(0.0, y)).reshape(-1, 3)
    scale = np.abs(quiet.rhs(0.0, y)).max() + np.abs(expected).max()
    np.testing.assert_allclose(diff, expected, rtol=0, atol=1e-12 * scale)
    # The Jacobian gains G on every diagonal block.
    j0 = quiet.jacobian(0.0, y)
    dj = turning.jacobian(0.0, y) - j0
    # (J0 + G) - J0: one rounding of each entry of J0 + G.
    np.testing.assert_allclose(dj, np.kron(np.eye(9), g), rtol=0, atol=EPS * np.abs(j0).max())


def test_poiseuille_faxen_term_per_bead_and_obstacle_multipliers() -> None:
    umax, h, center = 1.7, 0.4, 0.05
    d, e = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    flow = poiseuille(umax, [2.0, 0.0, 0.0], [0.0, 3.0, 0.0], center, h)  # normalised by the core
    pos = wiggly_fiber(7, seed=3)
    quiet, carried = fiber_system(7), fiber_system(7, flow=flow)
    y = quiet.state_from_positions(pos)
    u = umax * (1 - ((pos @ e - center) / h) ** 2)[:, None] * d
    faxen = A**2 / 6 * (-2 * umax / h**2) * d
    diff = (carried.rhs(0.0, y) - quiet.rhs(0.0, y)).reshape(-1, 3)
    scale = np.abs(quiet.rhs(0.0, y)).max() + np.abs(u).max()
    np.testing.assert_allclose(diff - u, np.tile(faxen, (7, 1)), rtol=0, atol=8 * EPS * scale)
    # Obstacle beads use their own radius: lambda_inf = -M_OO^-1 u~(R_O).
    opos = ring(30, 0.6, (0.0, -1.0))
    orad = np.linspace(0.05, 0.07, 30)
    sys = fiber_system(7, opos, orad, flow=flow)
    u_o = umax * (1 - ((opos @ e - center) / h) ** 2)[:, None] * d
    u_o += (orad**2 / 6 * (-2 * umax / h**2))[:, None] * d
    m_oo = _core.rpy_matrix(opos, orad, viscosity=ETA)
    expected = -np.linalg.solve(m_oo, u_o.ravel()).reshape(-1, 3)
    cond = np.linalg.cond(m_oo)
    np.testing.assert_allclose(
        sys.lambda_inf, expected, rtol=0, atol=10 * cond * EPS * np.abs(expected).max()
    )


def test_given_flow_equals_the_analytic_one_at_the_obstacle() -> None:
    opos = ring(40, 0.5)
    orad = np.full(40, 0.04)
    u = np.array([0.4, -0.6, 0.0])
    pos = wiggly_fiber(8, seed=4, planar=True) + np.array([-0.2, 0.55, 0.0])
    analytic = fiber_system(8, opos, orad, flow=uniform(u))
    given = fiber_system(
        8, opos, orad, flow={"kind": "given", "obstacle_velocity": np.tile(u, (40, 1))}
    )
    np.testing.assert_array_equal(given.lambda_inf, analytic.lambda_inf)
    y = analytic.state_from_positions(pos)
    scale = np.abs(analytic.rhs(0.0, y)).max()
    np.testing.assert_allclose(
        given.rhs(0.0, y) + np.tile(u, 8), analytic.rhs(0.0, y), rtol=0, atol=8 * EPS * scale
    )
    np.testing.assert_array_equal(given.jacobian(0.0, y), analytic.jacobian(0.0, y))
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.2, 0.3]])
    np.testing.assert_allclose(given.flow_at(pts) + u, analytic.flow_at(pts), atol=1e-15)


def test_flow_at_with_a_fiber_adds_its_disturbance_and_the_obstacle_reaction() -> None:
    opos = ring(24, 0.4)
    orad = np.full(24, 0.05)
    u = np.array([0.0, -0.8, 0.3])
    pos = wiggly_fiber(6, seed=6) + np.array([-0.25, 0.5, 0.0])
    sys = fiber_system(6, opos, orad, flow=uniform(u))
    quiet = fiber_system(6, opos, orad)
    pts = np.array([[0.0, 0.0, 0.0], [0.1, 0.6, 0.05], [-1.0, 0.3, 0.2], [0.4, 0.0, 0.01]])
    f = sys.forces(pos)["total"]
    m_oo = _core.rpy_matrix(opos, orad, viscosity=ETA)
    m_of = _core.rpy_matrix(np.vstack([opos, pos]), np.r_[orad, np.full(6, A)], viscosity=ETA)[
        : 3 * 24, 3 * 24 :
    ]
    reaction = -np.linalg.solve(m_oo, m_of @ f.ravel()).reshape(-1, 3)
    lam = sys.lambda_inf
    expected = np.array(
        [
            u
            + sum(probe_block(p, opos[o], orad[o]) @ (lam[o] + reaction[o]) for o in range(24))
            + sum(probe_block(p, pos[k], A) @ f[k] for k in range(6))
            for p in pts
        ]
    )
    scale = np.abs(expected).max()
    np.testing.assert_allclose(sys.flow_at(pts, pos), expected, rtol=0, atol=1e-11 * scale)
    # Without a flow, the fiber's disturbance alone; without positions, zero.
    np.testing.assert_allclose(
        quiet.flow_at(pts, pos), sys.flow_at(pts, pos) - sys.flow_at(pts), atol=1e-12 * scale
    )
    np.testing.assert_array_equal(quiet.flow_at(pts), 0.0)
    assert sys.flow_at(np.zeros((0, 3))).shape == (0, 3)


# --------------------------------------------------------------------------------------------
# Jacobian


FLOWS = {
    "uniform": uniform([0.5, -0.3, 0.2]),
    "shear": linear([[0, 1.2, 0], [0, 0, 0], [0, 0, 0]], origin=(0.0, 0.3, 0.0)),
    "linear": linear([[0.3, 0.5, -0.2], [-0.4, 0.1, 0.6], [0.7, -0.2, -0.4]], (0.1, 0.0, 0.2)),
    "poiseuille": poiseuille(1.1, [1, 0, 0], [0, 1, 0], 0.2, 0.6),
}


@pytest.mark.parametrize(
    ("name", "planar"),
    [(k, False) for k in FLOWS]
    + [(k, True) for k in FLOWS if _core.flow_mirror_symmetric(FLOWS[k])],
)
def test_jacobian_flow_terms_match_finite_differences(name: str, planar: bool) -> None:
    # A fiber lying on a ring obstacle: overlapping (regime II) and far pairs.
    opos = ring(36, 0.3)
    orad = np.full(36, 0.03)
    n = 8
    pos = np.column_stack(
        [
            np.linspace(-0.35, 0.35, n),
            0.3 + 0.06 + 0.2 * np.linspace(-0.35, 0.35, n) ** 2,
            np.zeros(n),
        ]
    )
    if not planar:
        pos[:, 2] = 0.01 * np.sin(np.arange(n))
    quiet = fiber_system(n, opos, orad, planar=planar, weight=0.0)
    sys = fiber_system(n, opos, orad, flow=FLOWS[name], planar=planar, weight=0.0)
    y = sys.state_from_positions(pos)
    # The mobility-derivative term of SPEC §4.4 is neglected in both Jacobians; the difference
    # holds only the exact flow terms, the derivative of rhs(flow) - rhs(no flow).
    dj = sys.jacobian(0.0, y) - quiet.jacobian(0.0, y)
    # Central differences: truncation h^2 |d^3 U|/6 ~ (h/l)^2 |dU| with l = A/2 the shortest
    # length of the RPY blocks here, plus round-off 2 eps |rhs| / h; h = 1e-5 l (near the
    # optimum eps^(1/3) l), a factor 10 for the constants.
    ell = A / 2
    h = 1e-5 * ell
    fd = np.empty_like(dj)
    for k in range(len(y)):
        yp, ym = y.copy(), y.copy()
        yp[k] += h
        ym[k] -= h
        dp = sys.rhs(0.0, yp) - quiet.rhs(0.0, yp)
        dm = sys.rhs(0.0, ym) - quiet.rhs(0.0, ym)
        fd[:, k] = (dp - dm) / (2 * h)
    rhs_scale = max(np.abs(sys.rhs(0.0, y)).max(), np.abs(quiet.rhs(0.0, y)).max())
    tol = 10 * ((h / ell) ** 2 * np.abs(dj).max() + 2 * EPS * rhs_scale / h)
    assert np.abs(dj).max() > 0
    np.testing.assert_allclose(dj, fd, rtol=0, atol=tol)
    # Block-diagonal.
    d = sys.n_dof // n
    mask = np.kron(np.eye(n), np.ones((d, d))) == 0
    assert np.all(dj[mask] == 0)


# --------------------------------------------------------------------------------------------
# Validation


BAD_FLOWS = [
    ([1.0, 0.0, 0.0], "flow"),
    ({"velocity": [1, 0, 0]}, "flow.kind"),
    ({"kind": "vortex"}, "flow.kind"),
    ({"kind": 3}, "flow.kind"),
    ({"kind": "uniform", "velocity": [1, 0, 0], "speed": 2.0}, "flow.speed"),
    ({"kind": "uniform"}, "flow.velocity"),
    ({"kind": "uniform", "velocity": [1, 0]}, "flow.velocity"),
    ({"kind": "uniform", "velocity": [1, np.nan, 0]}, "flow.velocity"),
    ({"kind": "uniform", "velocity": ["a", "b", "c"]}, "flow.velocity"),
    (linear(np.eye(3)), "flow.gradient"),
    ({**linear(np.zeros((3, 3))), "gradient": [[0, 0], [0, 0]]}, "flow.gradient"),
    (
        {**linear(np.zeros((3, 3))), "gradient": [[0, 0, np.inf], [0, 0, 0], [0, 0, 0]]},
        "flow.gradient",
    ),
    ({**linear(np.zeros((3, 3))), "origin": [0, 0, np.nan]}, "flow.origin"),
    ({k: v for k, v in linear(np.zeros((3, 3))).items() if k != "origin"}, "flow.origin"),
    (poiseuille(1.0, [1, 0, 0], [0, 1, 0], 0.0, 0.0), "flow.half_width"),
    (poiseuille(1.0, [1, 0, 0], [0, 1, 0], 0.0, -1.0), "flow.half_width"),
    (poiseuille(np.nan, [1, 0, 0], [0, 1, 0], 0.0, 1.0), "flow.max_velocity"),
    (poiseuille(1.0, [0, 0, 0], [0, 1, 0], 0.0, 1.0), "flow.direction"),
    (poiseuille(1.0, [1, 0, 0], [1, 1, 0], 0.0, 1.0), "flow.across"),
    (poiseuille(1.0, [1, 0, 0], [0, 1, 0], np.inf, 1.0), "flow.center"),
    ({**poiseuille(1.0, [1, 0, 0], [0, 1, 0], 0.0, 1.0), "center": "middle"}, "flow.center"),
    ({"kind": "given", "obstacle_velocity": np.zeros((3, 3))}, "flow.obstacle_velocity"),
    ({"kind": "given", "obstacle_velocity": np.zeros(12)}, "flow.obstacle_velocity"),
    ({"kind": "given", "obstacle_velocity": np.full((4, 3), np.nan)}, "flow.obstacle_velocity"),
]


@pytest.mark.parametrize(("flow", "key"), BAD_FLOWS)
def test_bad_flow_dicts_name_their_key(flow: Any, key: str) -> None:
    opos = ring(4, 0.5)
    with pytest.raises(_core.InvalidArgumentError, match="^" + re.escape(key) + ": "):
        fiber_system(5, opos, np.full(4, 0.05), flow=flow)


def test_traceless_message_and_tolerance() -> None:
    with pytest.raises(_core.InvalidArgumentError, match="an incompressible flow needs trace"):
        fiber_system(5, flow=linear(np.diag([1.0, 1.0, -2.0 + 1e-9])))
    fiber_system(5, flow=linear(np.diag([0.1, 0.2, -0.30000000000000004])))


@pytest.mark.parametrize(
    ("flow", "symmetric"),
    [
        (uniform([1, 2, 0]), True),
        (uniform([1, 2, 1e-3]), False),
        (linear([[0, 1, 0], [0, 0, 0], [0, 0, 0]]), True),
        (linear([[0, 0, 1], [0, 0, 0], [0, 0, 0]]), False),
        (linear([[0, 0, 0], [0, 0, 0], [1, 0, 0]]), False),
        (linear(np.diag([1.0, 0, -1.0]), origin=(0, 0, 2.0)), False),
        (linear(np.diag([1.0, 0, -1.0]), origin=(0, 0, 2.0), velocity=(0, 0, -2.0)), True),
        (poiseuille(1.0, [1, 1, 0], [1, -1, 0], 0.3, 1.0), True),
        (poiseuille(1.0, [1, 0, 0], [0, 0, 1], 0.3, 1.0), False),
        ({"kind": "given", "obstacle_velocity": np.zeros((0, 3))}, False),
    ],
)
def test_planar_systems_accept_only_mirror_symmetric_flows(
    flow: dict[str, Any], symmetric: bool
) -> None:
    assert _core.flow_mirror_symmetric(flow) is symmetric
    if symmetric:
        fiber_system(5, flow=flow, planar=True)
    else:
        with pytest.raises(_core.InvalidArgumentError, match=r"^flow: a planar system needs"):
            fiber_system(5, flow=flow, planar=True)
        fiber_system(5, flow=flow)


def test_flow_at_validates_its_arguments() -> None:
    sys = fiber_system(5, flow=uniform([1, 0, 0]))
    with pytest.raises(_core.InvalidArgumentError, match=r"^points: "):
        sys.flow_at(np.zeros((2, 2)))
    with pytest.raises(_core.InvalidArgumentError, match=r"^points: "):
        sys.flow_at([[0.0, np.nan, 0.0]])
    with pytest.raises(_core.InvalidArgumentError, match=r"^positions: "):
        sys.flow_at(np.zeros((2, 3)), np.zeros((4, 3)))
    np.testing.assert_array_equal(sys.flow_at(np.zeros((2, 3))), [[1, 0, 0], [1, 0, 0]])
