"""The model layer's public functions: the RPY kernels take a :class:`fiberrs.Wall`; the
equilibrium shape computed on the Rust system (no :class:`fiberrs.Simulation`) is the one the
simulation gives; an optional package that is missing is named with its extra."""

from __future__ import annotations

import fiberrs
import numpy as np
import pytest
from click.testing import CliRunner
from fiberrs import _core
from fiberrs._dependencies import MissingDependencyError, import_optional
from fiberrs.model.shapes import midpoint

POS = np.array([[0.0, 0.3, 2.0], [0.9, 1.1, 1.5], [-0.4, 2.0, 3.0]])
RADII = np.array([0.5, 0.4, 0.7])
FORCES = np.array([[1.0, 0.0, -1.0], [0.0, 2.0, 0.5], [0.3, -0.2, 0.1]])
WALL = fiberrs.Wall(point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 2.0))


def test_kernels_take_a_wall_as_the_core_takes_its_dict() -> None:
    core_wall = WALL.core()
    np.testing.assert_array_equal(
        fiberrs.rpy_matrix(POS, RADII, 2.0, wall=WALL),
        _core.rpy_matrix(POS, RADII, 2.0, wall=core_wall),
    )
    np.testing.assert_array_equal(
        fiberrs.rpy_matvec(POS, RADII, FORCES, 2.0, wall=WALL),
        _core.rpy_matvec(POS, RADII, FORCES, 2.0, wall=core_wall),
    )
    np.testing.assert_array_equal(
        fiberrs.rpy_matvec_rect(POS[:1], RADII[:1], POS[1:], RADII[1:], FORCES[1:], wall=WALL),
        _core.rpy_matvec_rect(POS[:1], RADII[:1], POS[1:], RADII[1:], FORCES[1:], wall=core_wall),
    )
    # the dict form is still taken, and no wall is free space
    np.testing.assert_array_equal(
        fiberrs.rpy_matrix(POS, RADII, wall=core_wall), fiberrs.rpy_matrix(POS, RADII, wall=WALL)
    )
    np.testing.assert_array_equal(fiberrs.rpy_matrix(POS, RADII), _core.rpy_matrix(POS, RADII))
    assert fiberrs.rpy_coefficients(1.5, 0.5, 0.4) == _core.rpy_coefficients(1.5, 0.5, 0.4)


def test_a_bead_below_the_wall_is_refused_naming_positions() -> None:
    below = POS - [0.0, 0.0, 1.8]
    with pytest.raises(_core.InvalidArgumentError, match=r"^positions: bead 1 is at height"):
        fiberrs.rpy_matrix(below, RADII, wall=WALL)


def _equilibrium_by_simulation(n_beads: int, Be: float) -> np.ndarray:
    """The equilibrium shape as fiberrs computed it before it moved to the model layer: the
    free fiber run by :class:`fiberrs.Simulation` (``rtol = 1e-8``, ``atol = 1e-10``), checked
    every 5 T after 40 T until speed and shape change by less than 1e-4."""
    free = fiberrs.Case(
        n_beads=n_beads, Be=Be, with_obstacle=False, initial_shape="straight", Dy_over_L=0.0
    )
    sim = fiberrs.Simulation(free, rtol=1e-8, atol=1e-10)

    def speed(pos: np.ndarray) -> float:
        return float(np.linalg.norm(sim.fiber_velocities(pos).mean(axis=0)))

    pos, t = sim.run(40.0, n_frames=2).positions[-1], 40.0
    v = speed(pos)
    while True:
        new = sim.run(t + 5.0, n_frames=2, t_start=t, start_positions=pos).positions[-1]
        new_v = speed(new)
        change = np.max(np.abs((new - midpoint(new)) - (pos - midpoint(pos))))
        pos, t = new, t + 5.0
        if (abs(new_v - v) <= 1e-4 * v and change <= 1e-4) or t >= 200.0:
            return pos - midpoint(pos)
        v = new_v


def test_equilibrium_shape_on_the_system_is_the_simulations(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Both step scipy's BDF on the same Rust system with the same tolerances, so the shapes
    agree to the integrator's tolerance: 100 atol_solver + rtol |x| (|x| <= L/2)."""
    monkeypatch.setenv("FIBERRS_CACHE_DIR", "")
    shape = fiberrs.equilibrium_shape(12, 80.0, use_cache=False)
    reference = _equilibrium_by_simulation(12, 80.0)
    assert shape.shape == (12, 3)
    np.testing.assert_allclose(shape, reference, rtol=0.0, atol=100 * 1e-10 + 1e-8 * 0.5)
    assert np.ptp(shape[:, 1]) > 0.01  # bent: the comparison is not of two straight fibers


def test_a_missing_optional_package_names_its_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    real = importlib.import_module

    def without_pandas(name: str, package: str | None = None) -> object:
        if name.partition(".")[0] == "pandas":
            err = ModuleNotFoundError(f"No module named {name!r}")
            err.name = name
            raise err
        return real(name, package)

    monkeypatch.setattr(importlib, "import_module", without_pandas)
    with pytest.raises(MissingDependencyError, match=r"pip install 'fiberrs\[sweep\]'"):
        import_optional("pandas")
    with pytest.raises(ValueError, match="module: must be one of the optional packages"):
        import_optional("numpy")


def test_the_cli_prints_a_missing_package_as_one_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path
) -> None:
    from fiberrs import cli

    def missing(*args: object, **kwargs: object) -> None:
        raise MissingDependencyError("matplotlib is not installed: pip install 'fiberrs[plot]'")

    @cli.cli.command("needs-plot")
    @cli._user_errors
    def needs_plot() -> None:
        missing()

    try:
        out = CliRunner().invoke(cli.cli, ["needs-plot"])
    finally:
        cli.cli.commands.pop("needs-plot")
    assert out.exit_code == cli.EXIT_USER_ERROR
    assert out.output.strip().splitlines() == [
        "error: matplotlib is not installed: pip install 'fiberrs[plot]'"
    ]
