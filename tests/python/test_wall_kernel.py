"""The Rotne–Prager–Blake wall mobility through ``fiberrs.rpy_matrix(..., wall=...)``
(SPEC §11.2): Swan & Brady's self mobilities, a numpy transcription of the wall-frame formula,
symmetry and positive definiteness (hypothesis), the far-wall limit, rotation covariance and
the refusal of bad wall input."""

from __future__ import annotations

from typing import Any

import fiberrs
import numpy as np
import pytest
from fiberrs import _core
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

#: Relative accuracy of a closed-form expression of a few dozen floating-point operations.
EXACT = 1e-13
FLOOR = {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}


def swan_brady(z: float) -> tuple[float, float]:
    """``6πηa (M_par, M_perp)`` of one sphere at height ``h``, ``z = a/h`` (Swan & Brady 2007)."""
    return 1 - 9 / 16 * z + z**3 / 8 - z**5 / 16, 1 - 9 / 8 * z + z**3 / 2 - z**5 / 8


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("ratio", np.geomspace(1.05, 100.0, 9))
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (1.0, -2.0, 0.5)])
def test_self_mobility_matches_swan_brady(ratio: float, normal: tuple[float, float, float]) -> None:
    a, eta = 0.8, 2.0
    n = unit(np.array(normal))
    point = np.array([0.5, 1.0, -2.0])
    pos = (point + ratio * a * n)[None, :]
    m = fiberrs.rpy_matrix(pos, [a], eta, wall={"point": point, "normal": normal})
    par, perp = swan_brady(1 / ratio)
    want = (par * (np.eye(3) - np.outer(n, n)) + perp * np.outer(n, n)) / (6 * np.pi * eta * a)
    np.testing.assert_allclose(n @ m @ n, want @ n @ n, rtol=EXACT)
    t = unit(np.cross(n, [1.0, 0.0, 0.0]))
    np.testing.assert_allclose(t @ m @ t, par / (6 * np.pi * eta * a), rtol=EXACT)
    np.testing.assert_allclose(m, want, rtol=0, atol=EXACT * np.abs(want).max())


def blake_reference(pos: np.ndarray, radii: np.ndarray, eta: float = 1.0) -> np.ndarray:
    """Wall correction of SPEC §11.2 above the floor ``z = 0`` for beads at ``h >= a``, written
    in the wall frame exactly as the spec states it (image, ``x_3``, ``y_3``, ``S_0..S_4``)."""
    n = len(radii)
    z = np.array([0.0, 0.0, 1.0])
    eye, jj = np.eye(3), np.outer(z, z)
    out = np.zeros((3 * n, 3 * n))
    for i in range(n):
        for j in range(n):
            b, a = radii[i], radii[j]
            hi, hj = pos[i, 2], pos[j, 2]
            r = pos[i] - pos[j] * np.array([1.0, 1.0, -1.0])
            d = np.linalg.norm(r)
            r3 = r[2]
            x3, y3, rr = hi * z, hj * z, np.outer(r, r)
            e = r / d
            s0 = (
                (1 + (a * a + b * b) / (3 * d * d)) * eye
                + (1 - (a * a + b * b) / d**2) * np.outer(e, e)
            ) / d
            s1 = -jj / d - np.outer(r, x3) / d**3 - np.outer(y3, r) / d**3
            s1 += hi * hj * (eye / d**3 - 3 * rr / d**5)
            br = 3 * r3 * eye / d**5 + 3 * np.outer(z, r) / d**5 + 3 * np.outer(r, z) / d**5
            br -= 15 * r3 * rr / d**7
            s2 = -jj / d**3 + 3 * r3 * np.outer(r, z) / d**5 - hj * br
            s3 = -jj / d**3 + 3 * r3 * np.outer(z, r) / d**5 - hi * br
            s4 = -eye / d**5 + 5 * r3**2 * eye / d**7 - 2 * jj / d**5
            s4 += 10 * r3 * (np.outer(z, r) + np.outer(r, z)) / d**7 + 5 * rr / d**7
            s4 -= 35 * r3**2 * rr / d**9
            t = s0 + 2 * s1 + 2 * b * b / 3 * s2 + 2 * a * a / 3 * s3 + 2 * a * a * b * b / 3 * s4
            out[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = -t @ (eye - 2 * jj) / (8 * np.pi * eta)
    return out


def test_pair_blocks_match_the_spec_formula() -> None:
    rng = np.random.default_rng(11)
    radii = rng.uniform(0.3, 2.0, 8)
    pos = np.column_stack([rng.uniform(-3, 3, (8, 2)), radii + rng.uniform(0, 4, 8)])
    free = fiberrs.rpy_matrix(pos, radii, 1.5)
    m = fiberrs.rpy_matrix(pos, radii, 1.5, wall=FLOOR)
    want = free + blake_reference(pos, radii, 1.5)
    np.testing.assert_allclose(m, want, rtol=0, atol=EXACT * np.abs(want).max())


def test_near_wall_regularisation() -> None:
    """A bead below one radius from the wall: every term at ``max(h, a)``, damped by ``h/a``."""
    radii = np.array([1.0, 0.5, 2.0])
    pos = np.array([[0.0, 0.0, 0.4], [1.0, 0.5, 0.45], [-1.0, 2.0, 3.0]])
    h_eff = np.maximum(pos[:, 2], radii)
    damp = np.repeat(np.minimum(1.0, pos[:, 2] / radii), 3)
    lifted = pos.copy()
    lifted[:, 2] = h_eff
    np.testing.assert_array_equal(
        fiberrs.rpy_matrix(lifted, radii, wall=FLOOR),
        fiberrs.rpy_matrix(lifted, radii, wall={"point": [0, 0, 0], "normal": [0, 0, 5]}),
    )
    want = damp[:, None] * fiberrs.rpy_matrix(lifted, radii, wall=FLOOR) * damp[None, :]
    got = fiberrs.rpy_matrix(pos, radii, wall=FLOOR)
    np.testing.assert_allclose(got, want, rtol=0, atol=EXACT * np.abs(want).max())


@st.composite
def wall_configurations(draw: Any, distinct: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Polydisperse beads (radii over a decade) in a box about as large as their radii, so that
    they overlap, at heights from 1% of a radius to several radii above the floor. Unless
    ``distinct``, some beads are put on another's wall normal, both below one radius, so that
    the lift to ``max(h, a)`` can make two beads coincide."""
    n = draw(st.integers(1, 10))
    radii = draw(hnp.arrays(np.float64, (n,), elements=st.floats(0.2, 2.0)))
    xy = draw(hnp.arrays(np.float64, (n, 2), elements=st.floats(-2.0, 2.0)))
    frac = draw(hnp.arrays(np.float64, (n,), elements=st.floats(0.01, 4.0)))
    if not distinct and n > 1:
        for i in draw(st.lists(st.integers(1, n - 1), max_size=3, unique=True)):
            j = draw(st.integers(0, i - 1))
            xy[i] = xy[j]
            frac[i], frac[j] = draw(st.floats(0.01, 0.99)), draw(st.floats(0.01, 0.99))
            if draw(st.booleans()):
                radii[i] = radii[j]
    pos = np.column_stack([xy, frac * radii])
    if distinct:
        # Distinct after the lift (the free-space condition of SPEC §1 for definiteness).
        lifted = np.column_stack([xy, np.maximum(frac, 1.0) * radii])
        diff = lifted[:, None, :] - lifted[None, :, :]
        dist = np.sqrt((diff**2).sum(-1)) + np.eye(n) * 1e9
        assume(dist.min() > 1e-2 * radii.min())
    return pos, radii


HYPOTHESIS = settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@HYPOTHESIS
@given(wall_configurations())
def test_symmetric_positive_definite(config: tuple[np.ndarray, np.ndarray]) -> None:
    pos, radii = config
    m = fiberrs.rpy_matrix(pos, radii, wall=FLOOR)
    np.testing.assert_allclose(m, m.T, rtol=0, atol=EXACT * np.abs(m).max())
    eig = np.linalg.eigvalsh(m)
    assert eig.min() > 1e-12 * eig.max(), eig.min() / eig.max()
    np.linalg.cholesky(m)


@HYPOTHESIS
@given(wall_configurations(distinct=False))
def test_positive_semidefinite_when_lifted_beads_coincide(
    config: tuple[np.ndarray, np.ndarray],
) -> None:
    """Two equal beads on one wall normal, both below one radius, coincide after the lift: the
    matrix is then only semidefinite, as free RPY is for two coincident equal beads."""
    pos, radii = config
    m = fiberrs.rpy_matrix(pos, radii, wall=FLOOR)
    np.testing.assert_allclose(m, m.T, rtol=0, atol=EXACT * np.abs(m).max())
    eig = np.linalg.eigvalsh(m)
    # Eigenvalues are resolved to ~ dim ε λ_max.
    assert eig.min() >= -100 * len(m) * np.finfo(float).eps * eig.max(), eig.min() / eig.max()


def test_far_from_the_wall_tends_to_free_rpy() -> None:
    rng = np.random.default_rng(5)
    radii = rng.uniform(0.5, 1.5, 6)
    pos = rng.uniform(-3, 3, (6, 3))
    free = fiberrs.rpy_matrix(pos, radii)
    scale = np.abs(free).max()
    errors = []
    for h in (1e2, 1e4, 1e6):
        m = fiberrs.rpy_matrix(pos + [0, 0, h], radii, wall=FLOOR)
        errors.append(np.abs(m - free).max())
        # The image is ~2h away: the correction is O(a/h) of the self block.
        assert errors[-1] < 2 * radii.max() / h * scale
    # ... and decays as 1/h.
    np.testing.assert_allclose(np.array(errors[1:]) / errors[:-1], 1e-2, rtol=0.05)


def test_rotating_configuration_and_wall_rotates_the_matrix() -> None:
    rng = np.random.default_rng(8)
    radii = rng.uniform(0.3, 2.0, 7)
    pos = np.column_stack([rng.uniform(-3, 3, (7, 2)), rng.uniform(0.2, 3.0, 7) * radii])
    m = fiberrs.rpy_matrix(pos, radii, wall=FLOOR)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    shift = np.array([1.0, -2.0, 0.5])
    wall = {"point": shift, "normal": q @ [0.0, 0.0, 3.0]}
    mr = fiberrs.rpy_matrix(pos @ q.T + shift, radii, wall=wall)
    big_q = np.kron(np.eye(7), q)
    np.testing.assert_allclose(mr, big_q @ m @ big_q.T, rtol=0, atol=EXACT * np.abs(m).max())


def test_wall_none_is_free_space() -> None:
    pos, radii = np.array([[0.0, 0, 1], [1.5, 0, 1]]), np.array([1.0, 0.5])
    np.testing.assert_array_equal(
        fiberrs.rpy_matrix(pos, radii, wall=None), fiberrs.rpy_matrix(pos, radii)
    )


@pytest.mark.parametrize(
    ("wall", "match"),
    [
        ({"point": [0, 0, 0], "normal": [0, 0, 0]}, r"^wall\.normal: must be a nonzero vector"),
        ({"point": [0, 0, 0], "normal": [0, np.nan, 1]}, r"^wall\.normal: entry 1 is NaN"),
        ({"point": [0, 0, 0], "normal": [np.inf, 0, 1]}, r"^wall\.normal: entry 0 is inf"),
        ({"point": [0, np.nan, 0], "normal": [0, 0, 1]}, r"^wall\.point: entry 1 is NaN"),
        ({"point": [0, 0], "normal": [0, 0, 1]}, r"^wall\.point: expected shape \(3\)"),
        ({"normal": [0, 0, 1]}, r"^wall\.point: is required"),
        ({"point": [0, 0, 0]}, r"^wall\.normal: is required"),
        ({"point": [0, 0, 0], "normal": [0, 0, 1], "height": 1}, r"^wall\.height: unknown key"),
        ([0, 0, 1], r"^wall: must be None or a dict"),
    ],
)
def test_bad_wall_names_its_field(wall: Any, match: str) -> None:
    with pytest.raises(_core.InvalidArgumentError, match=match):
        fiberrs.rpy_matrix([[0.0, 0.0, 2.0]], [1.0], wall=wall)


@pytest.mark.parametrize("z", [0.0, -0.3])
def test_bead_on_or_below_the_wall_is_refused(z: float) -> None:
    pos = [[0.0, 0.0, 2.0], [1.0, 1.0, z]]
    with pytest.raises(_core.InvalidArgumentError, match=r"^positions: bead 1 is at height"):
        fiberrs.rpy_matrix(pos, [1.0, 1.0], wall=FLOOR)


# --------------------------------------------------------------------------------------------
# Matrix-free products: fiberrs.rpy_matvec / rpy_matvec_rect(..., wall=...)

TILTED = {"point": [0.5, -1.0, -2.0], "normal": [1.0, -2.0, 0.5]}


def cloud(n: int, wall: dict[str, Any], seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` polydisperse overlapping beads above ``wall``, a third of them closer to it than
    their radius, and random forces."""
    rng = np.random.default_rng(seed)
    nv = unit(np.array(wall["normal"], dtype=float))
    radii = rng.uniform(0.1, 0.6, n)
    heights = np.where(
        np.arange(n) % 3 == 0, rng.uniform(0.05, 1.0, n) * radii, rng.uniform(0.6, 4.0, n)
    )
    along = rng.uniform(-3.0, 3.0, (n, 3))
    along -= np.outer(along @ nv, nv)
    pos = np.array(wall["point"], dtype=float) + along + np.outer(heights, nv)
    return pos, radii, rng.normal(size=(n, 3))


#: Round-off of a sum of ``N`` terms, relative to the largest velocity.
def round_off(n: int) -> float:
    return 10 * n * np.finfo(float).eps


@pytest.mark.parametrize("wall", [FLOOR, TILTED])
@pytest.mark.parametrize("n", [1, 9, 60, 400])
def test_matvec_equals_the_matrix_times_forces(wall: dict[str, Any], n: int) -> None:
    pos, radii, f = cloud(n, wall, n)
    m = fiberrs.rpy_matrix(pos, radii, 0.7, wall=wall)
    want = (m @ f.ravel()).reshape(n, 3)
    got = fiberrs.rpy_matvec(pos, radii, f, 0.7, wall=wall)
    np.testing.assert_allclose(got, want, rtol=0, atol=round_off(n) * np.abs(want).max())


@pytest.mark.parametrize("wall", [FLOOR, TILTED])
def test_rect_product_equals_the_off_diagonal_block(wall: dict[str, Any]) -> None:
    n, nt = 300, 110
    pos, radii, f = cloud(n, wall, 3)
    m = fiberrs.rpy_matrix(pos, radii, wall=wall)
    want = (m[: 3 * nt, 3 * nt :] @ f[nt:].ravel()).reshape(nt, 3)
    got = fiberrs.rpy_matvec_rect(pos[:nt], radii[:nt], pos[nt:], radii[nt:], f[nt:], wall=wall)
    np.testing.assert_allclose(got, want, rtol=0, atol=round_off(n) * np.abs(want).max())


def test_matvec_wall_none_is_free_space() -> None:
    pos, radii, f = cloud(20, FLOOR, 1)
    np.testing.assert_array_equal(
        fiberrs.rpy_matvec(pos, radii, f, wall=None), fiberrs.rpy_matvec(pos, radii, f)
    )
    args = (pos[:5], radii[:5], pos[5:], radii[5:], f[5:])
    np.testing.assert_array_equal(
        fiberrs.rpy_matvec_rect(*args, wall=None), fiberrs.rpy_matvec_rect(*args)
    )


def test_matvec_bad_input_names_its_field() -> None:
    ok = np.array([[0.0, 0.0, 1.0]])
    below = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, -0.1]])
    f1, f2 = np.zeros((1, 3)), np.zeros((2, 3))
    err = _core.InvalidArgumentError
    with pytest.raises(err, match=r"^positions: bead 1 is at height"):
        fiberrs.rpy_matvec(below, [0.1, 0.1], f2, wall=FLOOR)
    with pytest.raises(err, match=r"^targets: bead 1 is at height"):
        fiberrs.rpy_matvec_rect(below, [0.1, 0.1], ok, [0.1], f1, wall=FLOOR)
    with pytest.raises(err, match=r"^sources: bead 1 is at height"):
        fiberrs.rpy_matvec_rect(ok, [0.1], below, [0.1, 0.1], f2, wall=FLOOR)
    for normal, match in [([0, 0, 0], "must be a nonzero vector"), ([0, np.nan, 1], "entry 1")]:
        wall = {"point": [0, 0, 0], "normal": normal}
        with pytest.raises(err, match=rf"^wall\.normal: {match}"):
            fiberrs.rpy_matvec(ok, [0.1], f1, wall=wall)
        with pytest.raises(err, match=rf"^wall\.normal: {match}"):
            fiberrs.rpy_matvec_rect(ok, [0.1], ok, [0.1], f1, wall=wall)
    with pytest.raises(err, match=r"^forces: "):
        fiberrs.rpy_matvec(ok, [0.1], [[0.0, np.inf, 0.0]], wall=FLOOR)
