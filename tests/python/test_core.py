"""The Rust kernels through the Python API, against a small numpy reference written here
(SPEC §1, §4, §8.1)."""

from __future__ import annotations

import fiberrs
import numpy as np
import pytest
from fiberrs import _core


def rpy_reference(pos: np.ndarray, radii: np.ndarray, eta: float = 1.0) -> np.ndarray:
    """Dense RPY matrix for unequal radii, straight from SPEC §1.1 (independent of the Rust)."""
    n = len(radii)
    m = np.zeros((3 * n, 3 * n))
    for i in range(n):
        for j in range(n):
            ai, aj = radii[i], radii[j]
            if i == j:
                f, g, e = 1 / (6 * np.pi * eta * ai), 0.0, np.zeros(3)
            else:
                d = pos[i] - pos[j]
                r = np.linalg.norm(d)
                e = d / r if r > 0 else np.zeros(3)
                if r > ai + aj:
                    c = 1 / (8 * np.pi * eta * r)
                    f = c * (1 + (ai**2 + aj**2) / (3 * r**2))
                    g = c * (1 - (ai**2 + aj**2) / r**2)
                elif r > abs(ai - aj):
                    c = 1 / (6 * np.pi * eta * ai * aj * 32 * r**3)
                    f = c * (16 * r**3 * (ai + aj) - ((ai - aj) ** 2 + 3 * r**2) ** 2)
                    g = c * 3 * ((ai - aj) ** 2 - r**2) ** 2
                else:
                    f, g = 1 / (6 * np.pi * eta * max(ai, aj)), 0.0
            m[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = f * np.eye(3) + g * np.outer(e, e)
    return m


@pytest.fixture
def dense_config() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    n = 23
    return rng.uniform(0, 2.0, (n, 3)), rng.uniform(0.1, 0.9, n)


def test_rpy_matrix_matches_numpy_reference(dense_config: tuple[np.ndarray, np.ndarray]) -> None:
    pos, radii = dense_config
    m = fiberrs.rpy_matrix(pos, radii, viscosity=1.7)
    np.testing.assert_allclose(m, rpy_reference(pos, radii, 1.7), rtol=1e-12, atol=1e-14)
    assert np.linalg.eigvalsh(m).min() > 0


def test_rpy_matvec_matches_dense_product(dense_config: tuple[np.ndarray, np.ndarray]) -> None:
    pos, radii = dense_config
    f = np.random.default_rng(1).normal(size=pos.shape)
    u = fiberrs.rpy_matvec(pos, radii, f)
    np.testing.assert_allclose(u.ravel(), rpy_reference(pos, radii) @ f.ravel(), rtol=1e-11)
    targets, sources = pos[:9], pos[9:]
    ut = fiberrs.rpy_matvec_rect(targets, radii[:9], sources, radii[9:], f[9:])
    full = rpy_reference(pos, radii)
    np.testing.assert_allclose(ut.ravel(), full[:27, 27:] @ f[9:].ravel(), rtol=1e-11)


def test_two_spheres_closed_forms() -> None:
    a = 1.0
    for r, side, inline in [(2.0, 1.4375, 1.625), (4.0, 1.1953125, 1.359375)]:
        pos = np.array([[0.0, 0.0, 0.0], [r, 0.0, 0.0]])
        u_side = fiberrs.rpy_matvec(pos, [a, a], [[0, 1, 0], [0, 1, 0]])
        u_line = fiberrs.rpy_matvec(pos, [a, a], [[1, 0, 0], [1, 0, 0]])
        assert u_side[0, 1] * 6 * np.pi == pytest.approx(side, rel=1e-12)
        assert u_line[0, 0] * 6 * np.pi == pytest.approx(inline, rel=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"positions": np.zeros((3, 2)), "radii": np.ones(3)}, "positions"),
        ({"positions": np.zeros((3, 3)), "radii": np.ones(2)}, "positions"),
        ({"positions": np.zeros((2, 3)), "radii": [1.0, -1.0]}, "radii"),
        ({"positions": np.zeros((2, 3)), "radii": [1.0, 0.0]}, "radii"),
        ({"positions": [[0, 0, np.nan]], "radii": [1.0]}, "positions"),
        ({"positions": [[0, 0, np.inf]], "radii": [1.0]}, "positions"),
        ({"positions": [["a", "b", "c"]], "radii": [1.0]}, "positions"),
        ({"positions": np.zeros((1, 3)), "radii": [1.0], "viscosity": 0.0}, "viscosity"),
        ({"positions": np.zeros((1, 3)), "radii": [1.0], "viscosity": -1.0}, "viscosity"),
    ],
)
def test_bad_kernel_input_is_value_error_naming_argument(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        fiberrs.rpy_matrix(**kwargs)
    f = np.zeros((np.asarray(kwargs["radii"]).size, 3))
    with pytest.raises(ValueError, match=name):
        fiberrs.rpy_matvec(forces=f, **kwargs)


def test_matvec_force_shape_checked() -> None:
    with pytest.raises(ValueError, match="forces"):
        fiberrs.rpy_matvec(np.zeros((2, 3)), [1.0, 1.0], np.zeros((3, 3)))


def _ring(n: int, radius: float, z: float = 0.0) -> np.ndarray:
    t = 2 * np.pi * np.arange(n) / n
    return np.column_stack([radius * np.sin(t), radius * np.cos(t), np.full(n, z)])


def _system(fiber: np.ndarray, a: float, obstacle: np.ndarray, a_o: float, planar: bool):
    n = len(fiber)
    b = 0.01
    return _core.System(
        fiber_n_beads=[n],
        fiber_radius=[a],
        bending_modulus=[b],
        stretching_modulus=[4 * b / a**2],
        bead_force=[[0.0, -1.0 / n, 0.0]],
        obstacle_positions=obstacle,
        obstacle_radii=np.full(len(obstacle), a_o),
        repulsion_strength=4.0,
        planar=planar,
    )


def test_schur_complement_equals_saddle_point_solve_and_obstacle_does_not_move() -> None:
    """SPEC §4.1 and §8.1.5: U_F = M_eff F_F; U_O = 0; forces on obstacle beads are irrelevant."""
    a, a_o = 0.05, 0.03
    obstacle = np.vstack([_ring(40, 0.4, z) for z in (-np.sqrt(3) * a_o, 0, np.sqrt(3) * a_o)])
    fiber = np.column_stack([np.linspace(-0.4, 0.4, 9), np.full(9, 0.5), np.zeros(9)])
    sys3 = _system(fiber, a, obstacle, a_o, planar=False)
    rng = np.random.default_rng(0)
    forces = rng.normal(size=fiber.shape)
    u = sys3.mobility_product(fiber, forces)
    pos = np.vstack([fiber, obstacle])
    radii = np.concatenate([np.full(9, a), np.full(len(obstacle), a_o)])
    m = rpy_reference(pos, radii)
    nf = 27
    for f_obstacle in (np.zeros(3 * len(obstacle)), rng.normal(size=3 * len(obstacle))):
        # Saddle point: [M  J^T; J  0] [F_total; -] with U_O = 0 -> solve for lambda.
        moo, mof = m[nf:, nf:], m[nf:, :nf]
        lam = np.linalg.solve(moo, -mof @ forces.ravel() - moo @ f_obstacle)
        total = np.concatenate([forces.ravel(), f_obstacle + lam])
        u_all = m @ total
        assert np.abs(u_all[nf:]).max() < 1e-12 * np.abs(u_all[:nf]).max()
        np.testing.assert_allclose(u.ravel(), u_all[:nf], rtol=1e-10, atol=1e-14)
    meff = sys3.effective_mobility(fiber)
    np.testing.assert_allclose(meff, meff.T, atol=1e-14)
    assert np.linalg.eigvalsh(meff).min() > 0


def test_planar_system_matches_3d_system() -> None:
    a, a_o = 0.05, 0.03
    obstacle = _ring(60, 0.45)
    fiber = np.column_stack([np.linspace(-0.4, 0.4, 9), np.full(9, 0.5 + a), np.zeros(9)])
    s3 = _system(fiber, a, obstacle, a_o, planar=False)
    s2 = _system(fiber, a, obstacle, a_o, planar=True)
    y2 = s2.state_from_positions(fiber)
    u3 = s3.velocities(fiber)
    np.testing.assert_allclose(s2.rhs(0.0, y2).reshape(-1, 2), u3[:, :2], rtol=1e-12, atol=1e-15)
    j3 = s3.jacobian(0.0, fiber.ravel())
    keep = np.array([3 * i + c for i in range(9) for c in (0, 1)])
    np.testing.assert_allclose(s2.jacobian(0.0, y2), j3[np.ix_(keep, keep)], atol=1e-10)


def test_jacobian_is_meff_times_force_jacobian() -> None:
    a, a_o = 0.05, 0.03
    obstacle = _ring(60, 0.45)
    fiber = np.column_stack(
        [np.linspace(-0.4, 0.4, 9), np.full(9, 0.45 + a_o + 1.05 * a), np.zeros(9)]
    )
    s3 = _system(fiber, a, obstacle, a_o, planar=False)
    assert s3.contact_report(fiber)[0] > 0
    j = s3.jacobian(0.0, fiber.ravel())
    np.testing.assert_allclose(
        j, s3.effective_mobility(fiber) @ s3.force_jacobian(fiber), rtol=1e-10, atol=1e-12
    )
    # Finite differences of the force breakdown agree with the analytic K.
    k = s3.force_jacobian(fiber)
    h = 1e-7
    for c in range(0, 27, 4):
        dp = fiber.copy().ravel()
        dm = fiber.copy().ravel()
        dp[c] += h
        dm[c] -= h
        fp = s3.forces(dp.reshape(-1, 3))
        fm = s3.forces(dm.reshape(-1, 3))
        fd = ((fp["total"] - fm["total"]) / (2 * h)).ravel()
        np.testing.assert_allclose(fd, k[:, c], atol=1e-5 * np.abs(k).max())


def test_obstacle_contacts_one_frame_a_batch_and_bad_shapes() -> None:
    """Beads within R_c = 1.1 (a + a_O) of the ring are exactly those the obstacle pushes on;
    a batch of frames gives each frame's flags; wrong shapes name ``positions``."""
    a, a_o = 0.05, 0.03
    s = _system(np.zeros((9, 3)), a, _ring(60, 0.45), a_o, planar=False)
    # a straight fiber whose middle bead rests 1.05 (a + a_O) above the ring, the others higher;
    # bead spacing 2.5 a, so that no fiber-fiber pair repels
    x = np.linspace(-0.5, 0.5, 9)
    fiber = np.column_stack([x, np.full(9, 0.45 + 1.05 * (a + a_o)), np.zeros(9)])
    mask = s.obstacle_contacts(fiber)
    assert mask.dtype == np.bool_ and mask.shape == (9,) and mask[4] and not mask[0]
    pushed = np.abs(s.forces(fiber)["repulsion"]).sum(axis=1) > 0
    np.testing.assert_array_equal(mask, pushed)
    frames = np.stack([fiber, fiber + [0.0, 1.0, 0.0], fiber * [0.5, 0.0, 1.0]])
    batch = s.obstacle_contacts(frames)
    assert batch.shape == (3, 9)
    np.testing.assert_array_equal(batch, [s.obstacle_contacts(f) for f in frames])
    assert not batch[1].any() and not batch[2].any()  # far above; at the ring's centre
    assert s.obstacle_contacts(np.zeros((0, 9, 3))).shape == (0, 9)
    with pytest.raises(_core.InvalidArgumentError, match=r"positions: expected shape \(9, 3\) or"):
        s.obstacle_contacts(fiber.ravel())
    with pytest.raises(_core.InvalidArgumentError, match=r"positions: expected shape \(N, 9, 3\)"):
        s.obstacle_contacts(np.zeros((2, 8, 3)))
    frames[1, 3, 0] = np.nan
    with pytest.raises(_core.InvalidArgumentError, match="positions: entry 36 is NaN"):
        s.obstacle_contacts(frames)


def test_system_rejects_bad_input_with_named_parameter() -> None:
    a = 0.05
    fiber = np.column_stack([np.linspace(-0.2, 0.2, 5), np.zeros(5), np.zeros(5)])
    s = _system(fiber, a, _ring(40, 0.3, 0.0) - [0, 2, 0], 0.03, planar=True)
    with pytest.raises(ValueError, match="y"):
        s.rhs(0.0, np.zeros(3))
    with pytest.raises(_core.NonFiniteError, match="state y"):
        s.rhs(0.0, np.full(10, np.nan))
    with pytest.raises(ValueError, match="positions"):
        s.velocities(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="planar"):
        _system(fiber, a, _ring(40, 0.3, 0.05), 0.03, planar=True)
    with pytest.raises(_core.SingularMobilityError, match="not positive definite"):
        _system(fiber, a, np.zeros((2, 3)), 0.03, planar=False)
    with pytest.raises(ValueError, match="fiber_n_beads"):
        _core.System(
            fiber_n_beads=[2],
            fiber_radius=[a],
            bending_modulus=[1.0],
            stretching_modulus=[1.0],
            bead_force=[[0, -1, 0]],
            repulsion_strength=4.0,
        )


def test_nearly_coincident_and_huge_configurations_stay_finite() -> None:
    """Regime II with r << a (found by hypothesis: r = 6.3e-150) and with lengths ~1e76: the
    overlap formulas are evaluated with r^3 divided out and in units of a_>."""
    for r, a in [(6.27694938e-150, 1.0), (1e-300, 0.5), (4.87e76, 4.87e76)]:
        f, g = fiberrs.rpy_coefficients(r, a, a)
        assert np.isfinite(f) and np.isfinite(g)
        m = fiberrs.rpy_matrix([[0, 0, 0], [r, 0, 0]], [a, a])
        assert np.all(np.isfinite(m))
        u = fiberrs.rpy_matvec([[0, 0, 0], [r, 0, 0]], [a, a], [[1, 2, 3], [0, 0, 1]])
        np.testing.assert_allclose(u.ravel(), m @ [1, 2, 3, 0, 0, 1], rtol=1e-12)
    # The equal-radii limit r -> 0 is the self mobility.
    f, g = fiberrs.rpy_coefficients(1e-200, 1.0, 1.0)
    assert f * 6 * np.pi == pytest.approx(1.0) and g == pytest.approx(0.0, abs=1e-12)


def test_defaults_are_plain_values_and_are_the_system_defaults() -> None:
    """``_core.defaults()`` is what ``System`` uses when an argument is left out: a system built
    without the contact arguments has the same forces as one built with the returned values."""
    d = _core.defaults()
    assert set(d) >= {
        "viscosity",
        "repulsion_strength",
        "cutoff_factor",
        "fiber_fiber_repulsion",
        "min_index_gap",
    }
    assert all(type(v) in (bool, int, float, str) for v in d.values())
    assert d["obstacle_solver"] == "auto" and d["constraint_rings"] == "auto"
    a = 0.05
    # Beads 0.9 sigma apart (inside the cutoff), so the repulsion law enters the forces.
    fiber = np.column_stack([np.arange(6) * 1.8 * a, np.zeros(6), np.zeros(6)])
    fiber[5] = fiber[3] + [0.0, 1.9 * a, 0.0]
    obstacle = np.array([[0.0, -1.9 * a, 0.0]])
    common = dict(
        fiber_n_beads=[6],
        fiber_radius=[a],
        bending_modulus=[0.01],
        stretching_modulus=[4.0],
        bead_force=[[0.0, -1.0 / 6, 0.0]],
        obstacle_positions=obstacle,
        obstacle_radii=[a],
    )
    implicit = _core.System(**common)
    explicit = _core.System(
        **common,
        viscosity=d["viscosity"],
        repulsion_strength=d["repulsion_strength"],
        cutoff_factor=d["cutoff_factor"],
        fiber_obstacle=d["fiber_obstacle"],
        fiber_fiber_repulsion=d["fiber_fiber_repulsion"],
        min_index_gap=d["min_index_gap"],
        planar=d["planar"],
        mobility_reuse_distance=d["mobility_reuse_distance"],
    )
    assert implicit.contact_report(fiber)[0] > 0
    f0, f1 = implicit.forces(fiber), explicit.forces(fiber)
    for key in f0:
        np.testing.assert_array_equal(f0[key], f1[key])
    np.testing.assert_array_equal(implicit.velocities(fiber), explicit.velocities(fiber))


def test_build_info_records_a_commit_or_unknown() -> None:
    info = _core.build_info()
    assert isinstance(info["dirty"], bool)
    commit = info["commit"]
    assert commit == "unknown" or (len(commit) == 40 and int(commit, 16) >= 0)


def test_core_errors_are_typed_fiberrs_errors_and_builtin_errors() -> None:
    """Each core error (one mapping from the Rust ``FiberError``) is a ``FiberrsError`` and the
    built-in exception it used to be, so older ``except ValueError`` clauses still work."""
    from fiberrs import errors

    assert errors.FiberrsError is _core.FiberrsError is fiberrs.errors.FiberrsError
    for cls, builtin in [
        (_core.InvalidArgumentError, ValueError),
        (_core.NonFiniteError, ValueError),
        (_core.SingularMobilityError, ValueError),
        (_core.TooLargeError, MemoryError),
    ]:
        assert issubclass(cls, _core.FiberrsError) and issubclass(cls, builtin)
        assert cls.__module__ == "fiberrs._core" and getattr(_core, cls.__name__) is cls
    with pytest.raises(_core.InvalidArgumentError, match=r"^radii: entry 1 is -1"):
        _core.rpy_matrix(np.zeros((2, 3)), [0.1, -1.0])
    with pytest.raises(_core.InvalidArgumentError, match=r"^a: must be square"):
        _core.lu_factor(np.zeros((2, 3)))
    # Python's input errors derive from the Rust-created base too.
    assert issubclass(errors.ConfigError, _core.FiberrsError)
    assert issubclass(errors.ConfigError, ValueError)


def test_mirror_symmetry_and_breach_ratio_come_from_the_core() -> None:
    ring = _ring(12, 0.3)
    stacked = np.vstack([ring, ring + [0, 0, 0.05], ring - [0, 0, 0.05]])
    radii = np.full(len(stacked), 0.03)
    assert _core.mirror_symmetric(stacked, radii)
    assert not _core.mirror_symmetric(stacked[: 2 * len(ring)], radii[: 2 * len(ring)])
    # a mirrored bead of another radius is not a mirror image
    assert not _core.mirror_symmetric([[0, 0, 0.1], [0, 0, -0.1]], [0.03, 0.04])
    assert _core.mirror_symmetric(np.zeros((0, 3)), np.zeros(0))
    s = _system(np.zeros((5, 3)), 0.05, ring, 0.03, planar=True)
    # the force law (q/Q)^4 r peaks at r = R_c / 3 (SPEC §3.1)
    assert s.breach_ratio == pytest.approx(_core.defaults()["cutoff_factor"] / 3, rel=1e-15)


def test_fiber_fiber_is_a_deprecated_spelling() -> None:
    base = {
        "fiber_n_beads": [5],
        "fiber_radius": [0.1],
        "bending_modulus": [1.0],
        "stretching_modulus": [400.0],
        "bead_force": [[0.0, -0.2, 0.0]],
    }
    with pytest.warns(DeprecationWarning, match="fiber_fiber_repulsion"):
        old = _core.System(**base, fiber_fiber=False)
    new = _core.System(**base, fiber_fiber_repulsion=False)
    y = np.column_stack([np.arange(5) * 0.2, np.zeros(5), np.zeros(5)]).reshape(-1)
    np.testing.assert_array_equal(old.rhs(0.0, y), new.rhs(0.0, y))
    with pytest.raises(ValueError, match="not both"):
        _core.System(**base, fiber_fiber=False, fiber_fiber_repulsion=False)
