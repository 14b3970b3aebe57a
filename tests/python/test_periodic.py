"""The periodic mobility from Python (SPEC §12.2): fiberrs.Cell, the kernel functions'
``cell=`` and ``fiberrs._core.PeriodicMobility``. The kernels' exactness (splitting parameter,
SPD, large-cell limit, spectral against direct) is tested in Rust (tests/periodic.rs); here the
same quantities are checked through the Python API, and the errors by name."""

from __future__ import annotations

import fiberrs
import numpy as np
import pytest
from fiberrs import _core

#: Hasimoto's constant of a simple cubic array.
HASIMOTO_SC = 2.8372974794806196


def beads(n: int, seed: int, box: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, box, (n, 3))
    pos[1] = pos[0] + [0.3, 0.1, 0.0]  # an overlapping pair
    return pos, rng.uniform(0.2, 0.5, n)


def test_one_bead_in_a_cubic_cell_has_hasimotos_mobility() -> None:
    # 6 pi eta a mu = 1 - 2.837297... a/L + (4 pi/3)(a/L)^3, exact for RPY beads.
    for a, side in [(0.05, 1.0), (0.2, 1.5)]:
        m = fiberrs.rpy_matrix([[0.1, 0.2, 0.3]], [a], cell=fiberrs.Cell.cubic(side))
        x = a / side
        assert m[0, 0] * 6 * np.pi * a == pytest.approx(
            1 - HASIMOTO_SC * x + 4 * np.pi / 3 * x**3, abs=1e-11
        )
        assert m[0, 0] == pytest.approx(m[1, 1], rel=1e-13)


def test_the_products_equal_the_matrix_in_a_skewed_cell() -> None:
    cell = fiberrs.Cell([[4.0, 0.0, 0.0], [1.0, 3.5, 0.0], [0.2, -0.4, 4.5]])
    pos, rad = beads(12, 1, 4.0)
    f = np.random.default_rng(2).normal(size=(12, 3))
    m = fiberrs.rpy_matrix(pos, rad, cell=cell)
    assert np.abs(m - m.T).max() <= 1e-14 * np.abs(m).max()
    assert np.linalg.eigvalsh(m).min() > 0
    u = fiberrs.rpy_matvec(pos, rad, f, cell=cell)
    assert np.abs(u.ravel() - m @ f.ravel()).max() <= 1e-12 * np.abs(u).max()
    ur = fiberrs.rpy_matvec_rect(pos[:5], rad[:5], pos[5:], rad[5:], f[5:], cell=cell.vectors)
    block = (m[:15, 15:] @ f[5:].ravel()).reshape(5, 3)
    assert np.abs(ur - block).max() <= 1e-12 * np.abs(block).max()


def test_a_periodic_mobility_object_keeps_its_split() -> None:
    cell = fiberrs.Cell.box(6.0, 5.0, 7.0)
    pos, rad = beads(30, 3, 5.0)
    f = np.random.default_rng(4).normal(size=(30, 3))
    direct = cell.mobility(30, 0.5, tolerance=1e-10, method="direct")
    spectral = cell.mobility(30, 0.5, tolerance=1e-10, method="spectral")
    assert direct.method == "direct" and direct.grid_shape is None
    assert spectral.method == "spectral" and len(spectral.grid_shape) == 3
    assert direct.tolerance == 1e-10 and direct.tolerance_reached <= 1e-10
    assert direct.r_cut > 0 and direct.k_cut > 0 and direct.xi > 0 and direct.wave_count > 0
    ud, us = direct.matvec(pos, rad, f), spectral.matvec(pos, rad, f)
    # Both within the tolerance of the exact sum: per entry tol / (6 pi a_max), summed over
    # 30 sources of |F| <= max |F|.
    bound = 30 * np.abs(f).max() * 1e-10 / (6 * np.pi * 0.5)
    assert np.abs(ud - us).max() <= bound
    assert "PeriodicMobility(method=" in repr(spectral)


def test_dld_and_box_cells() -> None:
    cell = fiberrs.Cell.dld(spacing=2.0, row_shift=0.1, depth=0.5)
    assert cell.vectors.tolist() == [[2.0, 0.0, 0.0], [0.2, 2.0, 0.0], [0.0, 0.0, 0.5]]
    assert cell.volume == pytest.approx(2.0)
    assert cell.lengths[1] == pytest.approx(np.hypot(0.2, 2.0))
    assert fiberrs.Cell.box(1, 2, 3) == fiberrs.Cell(np.diag([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError):
        cell.vectors[0, 0] = 5.0  # read-only


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: fiberrs.Cell([[1, 0, 0], [2, 0, 0], [0, 0, 1]]), "cell.vectors"),
        (lambda: fiberrs.Cell([[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]), "cell.vectors"),
        (lambda: fiberrs.Cell(np.eye(2)), "cell.vectors"),
        (lambda: fiberrs.Cell.cubic(-1.0), "side"),
        (lambda: fiberrs.Cell.dld(1.0, 1.0, 1.0), "row_shift"),
        (lambda: fiberrs.Cell.dld(0.0, 0.1, 1.0), "spacing"),
        (lambda: fiberrs.Cell.cubic(1.0).mobility(3, 0.1, tolerance=0.5), "ewald_tolerance"),
        (lambda: fiberrs.Cell.cubic(1.0).mobility(3, 0.1, method="fmm"), "method"),
        (
            lambda: fiberrs.rpy_matrix(
                [[0, 0, 1.0]], [0.1], wall=fiberrs.Wall(), cell=fiberrs.Cell.cubic(2.0)
            ),
            "cell",
        ),
        (
            lambda: fiberrs.Cell.cubic(1.0).mobility(2, 0.1).matrix([[0, 0, 0.0]] * 2, [0.1, 0.3]),
            "radii",
        ),
    ],
)
def test_bad_input_is_refused_by_name(make, name) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(fiberrs.FiberrsError, match=rf"^{name}"):
        make()


def test_flow_dicts_take_their_keys_from_the_core() -> None:
    kinds = _core.flow_kinds()
    assert set(kinds) == {"uniform", "linear", "poiseuille", "given"}
    flows = [
        fiberrs.UniformFlow(velocity=(0.0, 1.0, 0.0)),
        fiberrs.ShearFlow(rate=0.5),
        fiberrs.PoiseuilleFlow(max_velocity=1.0, half_width=2.0),
    ]
    for flow in flows:
        d = flow.core()
        assert tuple(k for k in d if k != "kind") == kinds[d["kind"]]
