"""Property-based tests (hypothesis) of the Rust kernels.

* random polydisperse, overlapping, nested and coincident configurations give a symmetric
  positive semi-definite RPY mobility (positive definite when the positions are distinct),
  finite entries, and matrix-free products that agree with the dense matrix;
* random garbage (wrong shapes, dtypes, non-finite or non-positive entries) gives
  ``ValueError``, never a crash or a Rust panic;
* the integrator's right-hand side is finite or raises ``ValueError`` for any state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fiberrs import _core
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


def is_panic(err: BaseException) -> bool:
    return type(err).__name__ == "PanicException"


@st.composite
def configurations(draw: Any, distinct: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Beads in a box about as large as their radii (lots of overlap), radii over two decades;
    unless ``distinct``, some beads are copies of others (same point, same or other radius)."""
    n = draw(st.integers(1, 10))
    coord = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
    pos = draw(hnp.arrays(np.float64, (n, 3), elements=coord))
    radii = draw(hnp.arrays(np.float64, (n,), elements=st.floats(0.05, 5.0)))
    if not distinct and n > 1:
        for i in draw(st.lists(st.integers(1, n - 1), max_size=3, unique=True)):
            j = draw(st.integers(0, i - 1))
            pos[i] = pos[j]
            if draw(st.booleans()):
                radii[i] = radii[j]
    if distinct:
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.sqrt((diff**2).sum(-1)) + np.eye(n) * 1e9
        assume(dist.min() > 1e-2 * radii.min())
    return pos, radii


def _check_psd(m: np.ndarray, strict: bool) -> None:
    assert np.all(np.isfinite(m))
    np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-14 * np.abs(m).max())
    eig = np.linalg.eigvalsh(m)
    scale = eig.max()
    assert eig.min() >= -1e-12 * scale, eig.min() / scale
    if strict:
        assert eig.min() > 1e-12 * scale, eig.min() / scale
        np.linalg.cholesky(m)


@SETTINGS
@given(configurations(), st.floats(0.1, 10.0))
def test_mobility_symmetric_psd(config: tuple[np.ndarray, np.ndarray], eta: float) -> None:
    pos, radii = config
    m = np.asarray(_core.rpy_matrix(pos, radii, eta))
    assert m.shape == (3 * len(radii),) * 2
    _check_psd(m, strict=False)


@SETTINGS
@given(configurations(distinct=True))
def test_mobility_positive_definite_for_distinct_positions(
    config: tuple[np.ndarray, np.ndarray],
) -> None:
    pos, radii = config
    _check_psd(np.asarray(_core.rpy_matrix(pos, radii)), strict=True)


def test_equal_coincident_spheres_are_singular() -> None:
    # Physics, not a bug: two equal spheres at one point move as one, so M is only PSD.
    m = np.asarray(_core.rpy_matrix(np.zeros((2, 3)), [1.0, 1.0]))
    eig = np.linalg.eigvalsh(m)
    assert abs(eig.min()) < 1e-14 * eig.max()
    assert eig.min() >= -1e-14 * eig.max()


@SETTINGS
@given(configurations(), st.integers(0, 2**32 - 1))
def test_products_match_dense(config: tuple[np.ndarray, np.ndarray], seed: int) -> None:
    pos, radii = config
    n = len(radii)
    forces = np.random.default_rng(seed).normal(size=(n, 3))
    m = np.asarray(_core.rpy_matrix(pos, radii))
    u = np.asarray(_core.rpy_matvec(pos, radii, forces))
    assert np.all(np.isfinite(u))
    # tolerance on the scale of the sum (the kernels may sum in another order, SIMD/threads)
    tol = 1e-12 * np.abs(m).max() * np.abs(forces).max() * 3 * n
    np.testing.assert_allclose(u.ravel(), m @ forces.ravel(), rtol=1e-10, atol=tol)
    k = max(1, n // 2)
    rect = np.asarray(_core.rpy_matvec_rect(pos[:k], radii[:k], pos[k:], radii[k:], forces[k:]))
    np.testing.assert_allclose(
        rect.ravel(), m[: 3 * k, 3 * k :] @ forces[k:].ravel(), rtol=1e-10, atol=tol
    )


@SETTINGS
@given(st.floats(0.0, 20.0), st.floats(0.05, 5.0), st.floats(0.05, 5.0), st.floats(0.1, 10.0))
def test_coefficients_finite_and_symmetric(r: float, ai: float, aj: float, eta: float) -> None:
    f, g = _core.rpy_coefficients(r, ai, aj, eta)
    assert np.isfinite(f) and np.isfinite(g)
    f2, g2 = _core.rpy_coefficients(r, aj, ai, eta)
    assert f == pytest.approx(f2, rel=1e-12) and g == pytest.approx(g2, rel=1e-12, abs=1e-300)
    # the block f I + g rr is PSD: eigenvalues f (twice) and f + g
    assert f >= 0 and f + g >= -1e-15 * abs(f)


# ----------------------------------------------------------------------------------------------
# Garbage in: ValueError, never a crash
# ----------------------------------------------------------------------------------------------

_DTYPES = st.sampled_from(
    [np.float64, np.float32, np.int64, np.int8, np.uint16, np.bool_, np.complex128, "U3", object]
)
_ELEMENTS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5), st.just(0.0)
)


@st.composite
def garbage(draw: Any) -> Any:
    kind = draw(st.sampled_from(["array", "list", "scalar", "none", "text"]))
    if kind == "none":
        return None
    if kind == "text":
        return draw(st.text(max_size=5))
    if kind == "scalar":
        return draw(_ELEMENTS)
    shape = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4))
    dtype = draw(_DTYPES)
    values = draw(hnp.arrays(np.float64, shape, elements=_ELEMENTS))
    with np.errstate(all="ignore"):
        arr = values.astype(dtype) if dtype not in ("U3", object) else values.astype(dtype)
    return arr.tolist() if kind == "list" else arr


def _call_safely(fn: Any, *args: Any) -> Any:
    try:
        return fn(*args)
    except (ValueError, TypeError, MemoryError) as exc:
        assert str(exc)  # a message, never an empty error
        return None
    except BaseException as exc:  # pragma: no cover - what this test guards against
        kind = "a Rust panic" if is_panic(exc) else type(exc).__name__
        pytest.fail(f"{kind} reached Python: {exc}")


def _empty(*arrays: Any) -> bool:
    """N = 0 beads (tested separately: test_robustness.test_rpy_matrix_of_no_beads)."""
    return any(np.shape(a)[:1] == (0,) for a in arrays if not isinstance(a, str))


@SETTINGS
@given(garbage(), garbage(), garbage())
def test_kernels_refuse_garbage(positions: Any, radii: Any, forces: Any) -> None:
    assume(not _empty(positions, radii))
    for out in (
        _call_safely(_core.rpy_matrix, positions, radii),
        _call_safely(_core.rpy_matvec, positions, radii, forces),
        _call_safely(_core.rpy_matvec_rect, positions, radii, positions, radii, forces),
    ):
        if out is not None and _moderate(positions, radii, forces):
            assert np.all(np.isfinite(np.asarray(out)))


def _moderate(*values: Any) -> bool:
    """Every magnitude in [1e-30, 1e30] (beyond, the kernels overflow: see the xfail
    test_rpy_extreme_scale_is_finite in test_robustness.py)."""
    for v in values:
        try:
            a = np.abs(np.asarray(v, dtype=float))
        except (TypeError, ValueError):
            return False
        if np.any((a > 1e30) | ((a < 1e-30) & (a > 0))):
            return False
    return True


@SETTINGS
@given(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
)
def test_coefficients_refuse_garbage(r: float, ai: float, aj: float) -> None:
    out = _call_safely(_core.rpy_coefficients, r, ai, aj)
    valid = np.isfinite([r, ai, aj]).all() and r >= 0 and ai > 0 and aj > 0
    assert (out is not None) == bool(valid)
    if out is not None and _moderate(r, ai, aj):
        assert np.all(np.isfinite(out))


_SYSTEM = _core.System(
    fiber_n_beads=[6],
    fiber_radius=[0.1],
    bending_modulus=[1.0],
    stretching_modulus=[400.0],
    bead_force=[[0.0, -1.0 / 6, 0.0]],
    obstacle_positions=[[0.0, -1.0, 0.0], [0.3, -1.0, 0.0]],
    obstacle_radii=[0.2, 0.2],
    repulsion_strength=4.0,
)


@SETTINGS
@given(garbage())
def test_system_methods_refuse_garbage(y: Any) -> None:
    for method in ("rhs", "jacobian"):
        _call_safely(getattr(_SYSTEM, method), 0.0, y)
    for method in ("velocities", "energy", "contact_report", "forces"):
        _call_safely(getattr(_SYSTEM, method), y)


@SETTINGS
@given(hnp.arrays(np.float64, (18,), elements=st.floats(-2.0, 2.0)))
def test_rhs_finite_or_value_error(y: np.ndarray) -> None:
    """Any finite state (beads overlapping each other or the obstacle, coincident, folded):
    the velocity is finite, or a ValueError says it is not."""
    out = _call_safely(_SYSTEM.rhs, 0.0, y)
    if out is not None:
        assert np.all(np.isfinite(np.asarray(out)))
