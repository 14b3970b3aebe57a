"""Robustness: every fault mode of docs/robustness.md gets a clear, specific outcome.

* a catalogue of bad inputs across the entry points (Python API, Rust functions, TOML, CLI),
  each asserting the error type and that the message names the offending parameter;
* numerical failures during a run (penetration, non-finite velocity, BDF step collapse, memory
  refused mid-run, unexpected errors): status "failed" with the cause, the frames kept on disk;
* problems too big for the machine: refused up front with the size needed and available;
* SIGKILL inside the run file's own critical sections (opening, closing) leaves a readable,
  resumable file.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import fiberrs
import h5py
import numpy as np
import pytest
from cases import FAST
from fiberrs import _core, errors
from fiberrs.config import ConfigError, config_from_objects, parse_case_toml
from fiberrs.io import load, read_run
from fiberrs.runner import run_to_file
from support import HANG_TIMEOUT

FAST_TOML = """
[fiber]
n_beads = 16
Be = 50.0
Dy_over_L = 1.2
initial_shape = "straight"
[obstacle]
xi = 2.0
alpha = 2.0
ds_over_C = 0.05
[run]
t_end = 6.0
n_frames = 31
"""


def is_panic(err: BaseException) -> bool:
    """PyO3 turns a Rust panic into ``pyo3_runtime.PanicException`` (a ``BaseException``)."""
    return type(err).__name__ == "PanicException"


def _env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["FIBERRS_CACHE_DIR"] = str(tmp / "cache")
    return env


# ----------------------------------------------------------------------------------------------
# Bad input catalogue
# ----------------------------------------------------------------------------------------------


def _fiber(**kw: Any) -> fiberrs.Fiber:
    args: dict[str, Any] = {
        "positions": fiberrs.case.straight_fiber(5, 0.1) + [0.0, 5.0, 0.0],
        "radius": 0.1,
        "bending_modulus": 1.0,
        "weight": 1.0,
    }
    args.update(kw)
    return fiberrs.Fiber(**args)


def _obstacle(**kw: Any) -> fiberrs.Obstacle:
    args: dict[str, Any] = {"K": 0.0, "width": 1.0, "bead_radius": 0.2, "touching": True}
    args.update(kw)
    K, width, a_o = args.pop("K"), args.pop("width"), args.pop("bead_radius")
    return fiberrs.conformal_obstacle(K, width, a_o, **args)


def _system(**kw: Any) -> Any:
    args: dict[str, Any] = {
        "fiber_n_beads": [5],
        "fiber_radius": [0.1],
        "bending_modulus": [1.0],
        "stretching_modulus": [400.0],
        "bead_force": [[0.0, -0.2, 0.0]],
        "repulsion_strength": 4.0,
    }
    args.update(kw)
    return _core.System(**args)


def _state(n: int = 5) -> np.ndarray:
    return np.asarray(_system().state_from_positions(fiberrs.case.straight_fiber(n, 0.1)))


def _sim() -> fiberrs.Simulation:
    return fiberrs.Simulation(fiberrs.Case(**FAST))


def _toml(extra: str, base: str = FAST_TOML) -> Callable[[], Any]:
    """Parse ``base`` with ``extra`` lines set (``table.key = value``), all checks on."""

    def parse() -> Any:
        lines = base.strip().splitlines()
        for item in extra.split(";"):
            key, value = (s.strip() for s in item.split("=", 1))
            table, name = key.rsplit(".", 1)
            head = f"[{table}]"
            if head not in lines:
                lines.append(head)
            i = lines.index(head) + 1
            lines = [
                ln for ln in lines if not (ln.startswith(f"{name} =") and lines.index(ln) >= i)
            ]
            lines.insert(lines.index(head) + 1, f"{name} = {value}")
        return parse_case_toml("\n".join(lines), check=True)

    return parse


nan, inf = math.nan, math.inf
#: (id, call, expected exception type, text the message must contain)
CATALOGUE: list[tuple[str, Callable[[], Any], type[BaseException], str]] = [
    # --- Python API: Case --------------------------------------------------------------------
    ("case-Be-negative", lambda: fiberrs.Case(Be=-3), ValueError, "Be: must be > 0, got -3"),
    ("case-Be-zero", lambda: fiberrs.Case(Be=0), ValueError, "Be: must be > 0"),
    (
        "case-Be-nan",
        lambda: fiberrs.Case(Be=nan),
        ValueError,
        "Be: must be a finite number, got nan",
    ),
    (
        "case-Be-string",
        lambda: fiberrs.Case(Be="big"),
        ValueError,
        'Be: must be a number, got "big"',
    ),
    (
        "case-xi-inf",
        lambda: fiberrs.Case(xi=inf),
        ValueError,
        "xi: must be a finite number, got inf",
    ),
    ("case-xi-zero", lambda: fiberrs.Case(xi=0.0), ValueError, "xi: must be > 0"),
    ("case-K-one", lambda: fiberrs.Case(K=1.0), ValueError, "K: must be in (-1, 1), got 1.0"),
    ("case-K-below", lambda: fiberrs.Case(K=-1.5), ValueError, "K: must be in (-1, 1)"),
    ("case-Y-one", lambda: fiberrs.Case(Y=-1.0), ValueError, "Y: must be in (-1, 1)"),
    ("case-alpha-zero", lambda: fiberrs.Case(alpha=0.0), ValueError, "alpha: must be > 0"),
    (
        "case-n-beads-2",
        lambda: fiberrs.Case(n_beads=2),
        ValueError,
        "n_beads: must be an integer >= 3",
    ),
    (
        "case-n-beads-float",
        lambda: fiberrs.Case(n_beads=5.5),
        ValueError,
        "n_beads: must be an integer",
    ),
    (
        "case-n-beads-bool",
        lambda: fiberrs.Case(n_beads=True),
        ValueError,
        "n_beads: must be an integer",
    ),
    (
        "case-rings-even",
        lambda: fiberrs.Case(n_rings=2),
        ValueError,
        "n_rings: must be an odd integer >= 1 (1, 3, 5, ...), got 2",
    ),
    (
        "case-rings-zero",
        lambda: fiberrs.Case(n_rings=0),
        ValueError,
        "n_rings: must be an odd integer >= 1 (1, 3, 5, ...), got 0",
    ),
    (
        "case-ds-too-big",
        lambda: fiberrs.Case(ds_over_C=0.6),
        ValueError,
        "ds_over_C: must be in (0, 1/3]",
    ),
    (
        "case-ds-zero",
        lambda: fiberrs.Case(ds_over_C=0.0),
        ValueError,
        "ds_over_C: must be in (0, 1/3]",
    ),
    (
        "case-cutoff-one",
        lambda: fiberrs.Case(cutoff_factor=1.0),
        ValueError,
        "cutoff_factor: must be in (1, 3]",
    ),
    (
        "case-repulsion-negative",
        lambda: fiberrs.Case(repulsion_ratio=-1),
        ValueError,
        "repulsion_ratio: must be >= 0",
    ),
    (
        "case-Dy-nan",
        lambda: fiberrs.Case(Dy_over_L=nan),
        ValueError,
        "Dy_over_L: must be a finite number, got nan",
    ),
    (
        "case-shape-unknown",
        lambda: fiberrs.Case(initial_shape="curly"),
        ValueError,
        'initial_shape: must be "equilibrium", "straight" or an (N_F, 3) array',
    ),
    (
        "case-shape-wrong-rows",
        lambda: fiberrs.Case(n_beads=5, initial_shape=np.zeros((4, 3))),
        ValueError,
        "initial_shape: expected shape (5, 3)",
    ),
    (
        "case-shape-nan",
        lambda: fiberrs.Case(n_beads=3, initial_shape=[[0, 0, 0], [1, 0, 0], [nan, 0, 0]]),
        ValueError,
        "initial_shape: all entries must be finite",
    ),
    (
        "case-flag-not-bool",
        lambda: fiberrs.Case(with_obstacle="yes"),
        ValueError,
        "with_obstacle: must be true or false",
    ),
    (
        "case-replace-unknown",
        lambda: fiberrs.Case().replace(Bee=3),
        ValueError,
        "Bee: unknown Case parameter; allowed: n_beads, Be",
    ),
    # --- Python API: Fiber, Scene, geometry ----------------------------------------------------
    ("fiber-radius-zero", lambda: _fiber(radius=0.0), ValueError, "fiber.radius: must be > 0"),
    ("fiber-radius-negative", lambda: _fiber(radius=-0.1), ValueError, "fiber.radius: must be > 0"),
    (
        "fiber-bending-nan",
        lambda: _fiber(bending_modulus=nan),
        ValueError,
        "fiber.bending_modulus: must be a finite number, got nan",
    ),
    ("fiber-weight-negative", lambda: _fiber(weight=-1), ValueError, "fiber.weight: must be >= 0"),
    (
        "fiber-two-beads",
        lambda: _fiber(positions=np.zeros((2, 3))),
        ValueError,
        "fiber.n_beads: must be an integer >= 3, got 2",
    ),
    (
        "fiber-positions-2d",
        lambda: _fiber(positions=np.zeros((5, 2))),
        ValueError,
        "fiber.positions: expected shape (N, 3)",
    ),
    (
        "fiber-positions-inf",
        lambda: _fiber(positions=[[0, 0, 0], [1, 0, 0], [inf, 0, 0]]),
        ValueError,
        "fiber.positions: all entries must be finite",
    ),
    ("fiber-positions-text", lambda: _fiber(positions="abc"), ValueError, "fiber.positions"),
    (
        "scene-viscosity-zero",
        lambda: fiberrs.Scene([_fiber()], viscosity=0.0),
        ValueError,
        "viscosity: must be > 0",
    ),
    (
        "scene-viscosity-negative",
        lambda: fiberrs.Scene([_fiber()], viscosity=-2.0),
        ValueError,
        "viscosity: must be > 0",
    ),
    ("scene-no-fiber", lambda: fiberrs.Scene([]), ValueError, "fibers: at least one fiber"),
    (
        "scene-not-a-fiber",
        lambda: fiberrs.Scene([np.zeros((5, 3))]),
        ValueError,
        'fibers[0]: must be a fiberrs.Fiber, got "ndarray"',
    ),
    (
        "scene-fiber-inside-obstacle",
        lambda: fiberrs.Scene(
            [_fiber(positions=fiberrs.case.straight_fiber(3, 0.05))], [_obstacle()]
        ),
        ValueError,
        "lies inside obstacle",
    ),
    (
        "scene-fiber-overlaps-obstacle",
        lambda: fiberrs.Scene(
            [_fiber(positions=fiberrs.case.straight_fiber(5, 0.05) + [0, 0.55, 0], radius=0.05)],
            [_obstacle()],
        ),
        ValueError,
        "overlaps",
    ),
    (
        "scene-gap-too-wide",
        lambda: fiberrs.Scene(
            [_fiber(radius=0.01, positions=fiberrs.case.straight_fiber(5, 0.01) + [0, 5, 0])],
            [_obstacle(touching=False, n_per_slice=20, bead_radius=0.02)],
        ),
        ValueError,
        "could slip through",
    ),
    (
        "scene-obstacles-overlap",
        lambda: fiberrs.Scene([_fiber()], [_obstacle(), _obstacle(center=(0.3, 0.0))]),
        ValueError,
        "have intersecting contours",
    ),
    ("obstacle-rings-even", lambda: _obstacle(n_rings=4), ValueError, "n_rings"),
    ("obstacle-K-one", lambda: _obstacle(K=1.0), ValueError, "K"),
    ("obstacle-radius-zero", lambda: _obstacle(bead_radius=0.0), ValueError, "bead_radius"),
    # --- Python API: Simulation ----------------------------------------------------------------
    (
        "sim-not-a-case",
        lambda: fiberrs.Simulation({"Be": 3}),
        ValueError,
        "case: must be a fiberrs.Case",
    ),
    (
        "sim-rtol-zero",
        lambda: fiberrs.Simulation(fiberrs.Case(**FAST), rtol=0.0),
        ValueError,
        "rtol: must be in [1e-13, 0.1]",
    ),
    (
        "sim-atol-nan",
        lambda: fiberrs.Simulation(fiberrs.Case(**FAST), atol=nan),
        ValueError,
        "atol: must be a finite number, got nan",
    ),
    (
        "run-t-end-negative",
        lambda: _sim().run(-1.0),
        ValueError,
        "t_end: must be finite and > t_start",
    ),
    ("run-t-end-inf", lambda: _sim().run(inf), ValueError, "t_end: must be finite"),
    (
        "run-n-frames-one",
        lambda: _sim().run(1.0, n_frames=1),
        ValueError,
        "n_frames: must be an integer >= 2",
    ),
    (
        "run-max-step-zero",
        lambda: _sim().run(1.0, max_step=0.0),
        ValueError,
        "max_step: must be > 0",
    ),
    (
        "run-max-step-nan",
        lambda: _sim().run(1.0, max_step=nan),
        ValueError,
        "max_step: must be > 0",
    ),
    (
        "run-frame-times-decreasing",
        lambda: _sim().run(1.0, frame_times=[0.5, 0.2]),
        ValueError,
        "frame_times: must be a non-empty increasing",
    ),
    (
        "run-start-positions-shape",
        lambda: _sim().run(1.0, start_positions=np.zeros((3, 3))),
        ValueError,
        "positions: expected shape (16, 3)",
    ),
    (
        "run-start-positions-nan",
        lambda: _sim().run(1.0, start_positions=np.full((16, 3), nan)),
        ValueError,
        "positions: entry 0 is NaN",
    ),
    (
        "velocities-wrong-dtype",
        lambda: _sim().fiber_velocities(np.zeros((16, 3), dtype=complex)),
        ValueError,
        "positions: must be a real numeric array",
    ),
    # --- Rust functions called directly --------------------------------------------------------
    (
        "rpy-positions-1d",
        lambda: _core.rpy_matrix(np.zeros(3), [1.0]),
        ValueError,
        "positions: expected shape (N, 3)",
    ),
    (
        "rpy-positions-text",
        lambda: _core.rpy_matrix("abc", [1.0]),
        ValueError,
        "positions: must be a real numeric array",
    ),
    (
        "rpy-positions-object",
        lambda: _core.rpy_matrix([[1, 2, None]], [1.0]),
        ValueError,
        "positions: must be a real numeric array",
    ),
    (
        "rpy-positions-complex",
        lambda: _core.rpy_matrix(np.zeros((1, 3), complex), [1.0]),
        ValueError,
        "positions: must be a real numeric array",
    ),
    (
        "rpy-positions-nan",
        lambda: _core.rpy_matrix([[nan, 0, 0]], [1.0]),
        ValueError,
        "positions: entry 0 is NaN",
    ),
    (
        "rpy-radius-zero",
        lambda: _core.rpy_matrix([[0, 0, 0]], [0.0]),
        ValueError,
        "radii: entry 0 is 0; must be finite and > 0",
    ),
    (
        "rpy-radius-negative",
        lambda: _core.rpy_matrix([[0, 0, 0]], [-1.0]),
        ValueError,
        "radii: entry 0 is -1",
    ),
    (
        "rpy-radii-length",
        lambda: _core.rpy_matrix([[0, 0, 0], [1, 0, 0]], [1.0]),
        ValueError,
        "radii has 1 entries",
    ),
    (
        "rpy-viscosity-zero",
        lambda: _core.rpy_matrix([[0, 0, 0]], [1.0], 0.0),
        ValueError,
        "viscosity: must be finite and > 0, got 0",
    ),
    (
        "rpy-viscosity-nan",
        lambda: _core.rpy_matrix([[0, 0, 0]], [1.0], nan),
        ValueError,
        "viscosity: must be finite and > 0",
    ),
    (
        "matvec-forces-shape",
        lambda: _core.rpy_matvec([[0, 0, 0]], [1.0], [[1, 2]]),
        ValueError,
        "forces: expected shape (1, 3)",
    ),
    (
        "matvec-forces-inf",
        lambda: _core.rpy_matvec([[0, 0, 0]], [1.0], [[inf, 0, 0]]),
        ValueError,
        "forces: entry 0 is inf",
    ),
    (
        "rect-target-radii",
        lambda: _core.rpy_matvec_rect([[0, 0, 0]], [-1.0], [[1, 0, 0]], [1.0], [[1, 0, 0]]),
        ValueError,
        "target_radii",
    ),
    (
        "coefficients-r-negative",
        lambda: _core.rpy_coefficients(-1.0, 1.0, 1.0),
        ValueError,
        "r: must be finite and >= 0, got -1",
    ),
    (
        "coefficients-a-zero",
        lambda: _core.rpy_coefficients(1.0, 0.0, 1.0),
        ValueError,
        "ai: must be finite and > 0, got 0",
    ),
    (
        "system-two-beads",
        lambda: _system(fiber_n_beads=[2]),
        ValueError,
        "fiber_n_beads[0]: must be >= 3, got 2",
    ),
    (
        "system-no-fiber",
        lambda: _system(
            fiber_n_beads=[],
            fiber_radius=[],
            bending_modulus=[],
            stretching_modulus=[],
            bead_force=np.zeros((0, 3)),
        ),
        ValueError,
        "fibers: at least one fiber",
    ),
    (
        "system-radius-zero",
        lambda: _system(fiber_radius=[0.0]),
        ValueError,
        "fibers[0].radius: must be finite and > 0, got 0",
    ),
    (
        "system-bending-negative",
        lambda: _system(bending_modulus=[-1.0]),
        ValueError,
        "fibers[0].bending_modulus: must be finite and > 0, got -1",
    ),
    (
        "system-stretching-zero",
        lambda: _system(stretching_modulus=[0.0]),
        ValueError,
        "fibers[0].stretching_modulus",
    ),
    (
        "system-force-nan",
        lambda: _system(bead_force=[[nan, 0, 0]]),
        ValueError,
        "fibers[0].bead_force: entry 0 is NaN",
    ),
    (
        "system-radius-list-length",
        lambda: _system(fiber_radius=[0.1, 0.1]),
        ValueError,
        "fiber_radius: expected shape (1)",
    ),
    (
        "system-viscosity-negative",
        lambda: _system(viscosity=-1.0),
        ValueError,
        "viscosity: must be finite and > 0, got -1",
    ),
    (
        "system-repulsion-nan",
        lambda: _system(repulsion_strength=nan),
        ValueError,
        "repulsion_strength: must be finite and >= 0",
    ),
    (
        "system-cutoff-one",
        lambda: _system(cutoff_factor=1.0),
        ValueError,
        "cutoff_factor: must be in (1, 3], got 1",
    ),
    (
        "system-index-gap-zero",
        lambda: _system(min_index_gap=0),
        ValueError,
        "min_index_gap: must be >= 1, got 0",
    ),
    (
        "system-reuse-negative",
        lambda: _system(mobility_reuse_distance=-1.0),
        ValueError,
        "mobility_reuse_distance: must be finite and >= 0",
    ),
    (
        "system-obstacle-half-given",
        lambda: _system(obstacle_positions=[[0, 0, 0]]),
        ValueError,
        "obstacle_positions/obstacle_radii: give both or neither",
    ),
    (
        "system-obstacle-radius-zero",
        lambda: _system(obstacle_positions=[[0, 0, 0]], obstacle_radii=[0.0]),
        ValueError,
        "obstacle_radii: entry 0 is 0",
    ),
    (
        "system-obstacle-coincident",
        lambda: _system(obstacle_positions=[[0, 0, 0], [0, 0, 0]], obstacle_radii=[1.0, 1.0]),
        ValueError,
        "obstacle mobility M_OO is not positive definite",
    ),
    (
        "system-planar-asymmetric",
        lambda: _system(planar=True, obstacle_positions=[[0, 0, 1.0]], obstacle_radii=[0.1]),
        ValueError,
        "planar: the obstacle is not mirror-symmetric",
    ),
    (
        "system-rhs-nan",
        lambda: _system().rhs(0.0, np.full(15, nan)),
        ValueError,
        "state y is not finite",
    ),
    (
        "system-rhs-length",
        lambda: _system().rhs(0.0, np.zeros(14)),
        ValueError,
        "y: has length 14; expected 15",
    ),
    (
        "system-rhs-2d",
        lambda: _system().rhs(0.0, np.zeros((15, 1))),
        ValueError,
        "y: expected shape (15)",
    ),
    (
        "system-rhs-text",
        lambda: _system().rhs(0.0, "y"),
        ValueError,
        "y: must be a real numeric array",
    ),
    (
        "system-rhs-coincident-beads",
        lambda: _system().rhs(0.0, np.zeros(15)),
        ValueError,
        "fiber velocity is not finite",
    ),
    (
        "system-jacobian-coincident",
        lambda: _system().jacobian(0.0, np.zeros(15)),
        ValueError,
        "Jacobian is not finite",
    ),
    (
        "system-velocities-shape",
        lambda: _system().velocities(np.zeros((4, 3))),
        ValueError,
        "positions: expected shape (5, 3)",
    ),
    (
        "system-mobility-product-forces",
        lambda: _system().mobility_product(np.zeros((5, 3)), np.zeros((4, 3))),
        ValueError,
        "forces: expected shape (5, 3)",
    ),
    # --- TOML case files ----------------------------------------------------------------------
    ("toml-syntax", lambda: parse_case_toml("[fiber\nBe = 3"), ConfigError, "invalid TOML"),
    ("toml-Be-negative", _toml("fiber.Be = -3.0"), ConfigError, "fiber.Be: must be > 0, got -3.0"),
    ("toml-Be-string", _toml('fiber.Be = "big"'), ConfigError, "fiber.Be: must be a number"),
    ("toml-Be-nan", _toml("fiber.Be = nan"), ConfigError, "fiber.Be"),
    (
        "toml-n-beads-2",
        _toml("fiber.n_beads = 2"),
        ConfigError,
        "fiber.n_beads: must be an integer >= 3",
    ),
    ("toml-K-one", _toml("obstacle.K = 1.0"), ConfigError, "obstacle.K: must be in (-1, 1)"),
    (
        "toml-rings-even",
        _toml("obstacle.n_rings = 2"),
        ConfigError,
        "obstacle.n_rings: must be an odd integer",
    ),
    ("toml-alpha-zero", _toml("obstacle.alpha = 0.0"), ConfigError, "obstacle.alpha: must be > 0"),
    ("toml-unknown-key", _toml("fiber.Bee = 3.0"), ConfigError, "fiber.Bee"),
    (
        "toml-rtol-huge",
        _toml("solver.rtol = 0.5"),
        ConfigError,
        "solver.rtol: must be in [1e-13, 0.1]",
    ),
    ("toml-t-end-zero", _toml("run.t_end = 0.0"), ConfigError, "run.t_end: must be > 0"),
    (
        "toml-fiber-in-obstacle",
        _toml("fiber.Dy_over_L = 0.0"),
        ConfigError,
        "fiber.Dy_over_L: the initial fiber overlaps the obstacle",
    ),
    ("toml-gap-too-wide", _toml("obstacle.ds_over_C = 0.2"), ConfigError, "obstacle.ds_over_C"),
    (
        "toml-shape-rows",
        _toml("fiber.initial_shape = [[0.0, 0.0, 0.0]]"),
        ConfigError,
        "fiber.initial_shape: must have n_beads = 16 rows",
    ),
]


def test_catalogue_size() -> None:
    assert len(CATALOGUE) >= 40
    assert len({name for name, *_ in CATALOGUE}) == len(CATALOGUE)


@pytest.mark.parametrize(
    ("call", "exc", "text"), [c[1:] for c in CATALOGUE], ids=[c[0] for c in CATALOGUE]
)
def test_bad_input(call: Callable[[], Any], exc: type[BaseException], text: str) -> None:
    try:
        call()
    except exc as err:
        assert issubclass(exc, ValueError)
        assert text in str(err), str(err)
    except BaseException as err:  # pragma: no cover - what this test guards against
        what = "a Rust panic reached Python" if is_panic(err) else "wrong exception"
        pytest.fail(f"{what}: {type(err).__name__}: {err}")
    else:
        pytest.fail(f"no {exc.__name__} raised")


def test_rpy_matrix_of_no_beads() -> None:
    m = _core.rpy_matrix(np.zeros((0, 3)), np.zeros(0))
    assert m.shape == (0, 0)


def test_rpy_extreme_scale_is_finite() -> None:
    a, b = 4.868457637719871e76, 4.868457637719867e76  # found by hypothesis
    f, g = _core.rpy_coefficients(a, a, b)
    assert np.isfinite(f) and np.isfinite(g)
    assert np.all(np.isfinite(_core.rpy_matrix([[0, 0, 0], [a, 0, 0]], [a, b])))


def test_system_bead_count_overflow() -> None:
    with pytest.raises((ValueError, MemoryError), match="fiber_n_beads"):
        _system(fiber_n_beads=[2**62])


def test_scalar_of_wrong_python_type_is_a_type_error() -> None:
    # PyO3 refuses a scalar of the wrong Python type with TypeError naming the argument.
    with pytest.raises(TypeError, match="viscosity"):
        _core.rpy_matrix([[0.0, 0.0, 0.0]], [1.0], "thick")


# ----------------------------------------------------------------------------------------------
# CLI: one line, non-zero exit, no traceback
# ----------------------------------------------------------------------------------------------

CLI_CASES = {
    "Be-negative": ("fiber.Be = -3.0", "fiber.Be: must be > 0, got -3.0"),
    "rings-even": ("obstacle.n_rings = 4", "obstacle.n_rings: must be an odd integer"),
    "K-out-of-range": ("obstacle.K = -1.0", "obstacle.K: must be in (-1, 1)"),
    "fiber-in-obstacle": ("fiber.Dy_over_L = 0.0", "fiber.Dy_over_L: the initial fiber overlaps"),
}


def _with(extra: str) -> str:
    key, value = (s.strip() for s in extra.split("=", 1))
    table, name = key.split(".")
    out, seen = [], False
    for line in FAST_TOML.strip().splitlines():
        if line.startswith(f"{name} =") and seen:
            continue
        out.append(line)
        if line == f"[{table}]":
            out.append(f"{name} = {value}")
            seen = True
        elif line.startswith("["):
            seen = False
    return "\n".join(out) + "\n"


def test_cli_bad_input_one_line(tmp_path: Path) -> None:
    env = _env(tmp_path)
    for name, (extra, expected) in CLI_CASES.items():
        case = tmp_path / f"{name}.toml"
        case.write_text(_with(extra))
        out = tmp_path / f"{name}.h5"
        proc = subprocess.run(
            [sys.executable, "-m", "fiberrs.cli", "run", str(case), "-o", str(out)],
            capture_output=True,
            text=True,
            env=env,
            timeout=HANG_TIMEOUT,
        )
        assert proc.returncode == 2, (name, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, proc.stderr)
        assert expected in lines[0], (name, lines[0])
        assert not out.exists()


HUGE_SCENE = """
[[fibers]]
n_beads = 5
radius = 0.001
center = [0.0, 20.0]
Be = 100.0
[[obstacles]]
type = "conformal"
width = 10.0
bead_radius = 0.0003
n_per_slice = 60000
[run]
t_end = 1.0
n_frames = 3
"""


def test_cli_refuses_too_big_problem(tmp_path: Path) -> None:
    case = tmp_path / "huge.toml"
    case.write_text(HUGE_SCENE)
    out = tmp_path / "huge.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "fiberrs.cli", "run", str(case), "-o", str(out)],
        capture_output=True,
        text=True,
        env=_env(tmp_path),
        timeout=HANG_TIMEOUT,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    line = proc.stderr.strip()
    assert line.startswith("error: the problem is too big for this machine: ")
    assert "obstacle solver" in line and "needs" in line and "available" in line
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# Problems too big for the machine
# ----------------------------------------------------------------------------------------------


def test_dense_mobility_refused() -> None:
    n = 100_000  # (3N)^2 doubles = 720 GB
    with pytest.raises(MemoryError, match=r"needs 720000000000 bytes .* available"):
        _core.rpy_matrix(np.random.default_rng(0).random((n, 3)) * 1e3, np.ones(n))


def test_obstacle_factorization_refused() -> None:
    n = 60_000
    pos = np.random.default_rng(1).random((n, 3)) * 1e3
    beads = {"obstacle_positions": pos, "obstacle_radii": np.full(n, 0.1)}
    with pytest.raises(MemoryError, match=r"dense obstacle solver of 60000 beads .* available"):
        _system(**beads, obstacle_solver="dense")
    # "auto" falls back to the iterative solver, whose near field (one ring of every bead
    # here: no ring layout) does not fit either.
    with pytest.raises(MemoryError, match=r"iterative obstacle solver of 60000 beads: .* avail"):
        _system(**beads)


def test_dense_jacobian_refused() -> None:
    n = 30_000  # M_eff is (3N)^2 doubles = 64.8 GB
    sysm = _system(fiber_n_beads=[n])
    pos = fiberrs.case.straight_fiber(n, 0.1)
    with pytest.raises(MemoryError, match=r"Jacobian needs 64800000000 bytes .* available"):
        sysm.jacobian(0.0, np.asarray(sysm.state_from_positions(pos)))


_HUGE_SYSTEM = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
from fiberrs import _core
try:
    _core.System(fiber_n_beads=[2**40], fiber_radius=[0.1], bending_modulus=[1.0],
                 stretching_modulus=[400.0], bead_force=[[0.0, -1.0, 0.0]],
                 repulsion_strength=4.0)
except (MemoryError, ValueError) as exc:
    oom, typed = isinstance(exc, MemoryError), isinstance(exc, _core.TooLargeError)
    print(type(exc).__name__, oom, typed, exc)
    sys.exit(0)
sys.exit(1)
"""


def test_huge_fiber_refused_not_killed() -> None:
    # A child process with a 4 GiB address-space limit, so the failure mode (an abort on a
    # failed allocation) cannot take the test runner down with it.
    proc = subprocess.run(
        [sys.executable, "-c", _HUGE_SYSTEM], capture_output=True, text=True, timeout=HANG_TIMEOUT
    )
    assert proc.returncode == 0, proc.stderr[-500:]
    assert proc.stdout.startswith("TooLargeError True True") and "available" in proc.stdout


# ----------------------------------------------------------------------------------------------
# Numerical failures during a run
# ----------------------------------------------------------------------------------------------


class _Faulty:
    """A Rust ``System`` with a fault injected after ``t_fault``: ``mode`` is ``"nan"`` (the
    real right-hand side is handed a non-finite state, as after an overflow), ``"blowup"``
    (a finite-time singularity: the BDF step size collapses), ``"memory"`` (the dense
    Jacobian refused for lack of memory, as the Rust core does) or ``"bug"`` (an unexpected
    exception)."""

    def __init__(self, inner: Any, mode: str, t_fault: float = 1.0) -> None:
        self._inner, self._mode, self._t = inner, mode, t_fault

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def rhs(self, t: float, y: np.ndarray) -> Any:
        if t > self._t:
            if self._mode == "nan":
                return self._inner.rhs(t, np.full_like(y, np.nan))
            if self._mode == "blowup":
                v = np.asarray(self._inner.rhs(t, y))
                t_star = self._t + 0.5
                return v + 1.0 / (t_star - t) ** 2 if t < t_star else v * np.inf
            if self._mode == "bug":
                raise RuntimeError("injected bug")
        return self._inner.rhs(t, y)

    def jacobian(self, t: float, y: np.ndarray) -> Any:
        if self._mode == "memory" and t > self._t:
            raise MemoryError("the dense effective mobility for the Jacobian needs 1 TB")
        return self._inner.jacobian(t, y)


def _faulty_sim(mode: str) -> fiberrs.Simulation:
    sim = fiberrs.Simulation(fiberrs.Case(**FAST))
    sim.system = _Faulty(sim.system, mode)
    return sim


@pytest.mark.parametrize(
    ("mode", "cause", "kind"),
    [
        ("nan", "evaluation failed near t = ", errors.NonFiniteStateError),
        (
            "blowup",
            "BDF step failed at t = 1.5: Required step size is less than spacing",
            errors.StepSizeError,
        ),
    ],
)
def test_numerical_failure_raises_with_cause_time_and_frames(
    mode: str, cause: str, kind: type[errors.SimulationError]
) -> None:
    with pytest.raises(fiberrs.SimulationError) as info:
        _faulty_sim(mode).run(6.0, 31)
    err = info.value
    assert type(err) is kind and isinstance(err, errors.FiberrsError)
    assert cause in str(err)
    # the time reached: at or after the last frame, before the blow-up at t = 1.5
    assert isinstance(err.time, float)
    assert err.result.times[-1] <= err.time <= 1.5 + 1e-12
    if mode == "nan":
        # the run failure is also the core's error, which caused it
        assert isinstance(err, errors.NonFiniteError)
        assert isinstance(err.__cause__, errors.NonFiniteError)
    if mode == "nan":
        assert "not finite" in str(err)
    res = err.result
    assert res.status == "failed" and res.message == str(err)
    assert 1 < res.n_frames < 31  # the last good state is the last frame
    assert np.all(np.isfinite(res.positions)) and res.times[-1] <= 1.5 + 1e-12
    np.testing.assert_array_equal(res.times, np.linspace(0, 6, 31)[: res.n_frames])


def test_penetration_fails_with_cause_and_time() -> None:
    res = fiberrs.Simulation(fiberrs.Case(**FAST, repulsion_ratio=0.0)).run(
        8.0, 31, raise_on_failure=False
    )
    assert res.status == "failed"
    assert "beads penetrated to r/(a_i+a_j) = " in res.message
    assert "past the maximum of the contact law" in res.message and "at t = " in res.message
    assert 1 < res.n_frames < 31
    with pytest.raises(errors.ContactPenetrationError) as info:
        fiberrs.Simulation(fiberrs.Case(**FAST, repulsion_ratio=0.0)).run(8.0, 31)
    err = info.value
    assert str(err) == res.message and err.result.n_frames == res.n_frames
    # the failing frame is the one after the last recorded one
    assert res.times[-1] < err.time <= res.times[-1] + 8.0 / 30 + 1e-12


def test_memory_refused_mid_run_is_a_failure() -> None:
    with pytest.raises(errors.SolverMemoryError, match="memory") as info:
        _faulty_sim("memory").run(6.0, 31)
    assert isinstance(info.value, MemoryError) and isinstance(info.value, fiberrs.SimulationError)
    assert info.value.result.status == "failed" and info.value.result.n_frames > 1


def _file_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str | None, **case: Any):
    cf = config_from_objects(fiberrs.Case(**{**FAST, **case}), t_end=8.0, n_frames=41)
    if mode is not None:
        real = fiberrs.simulation.build_system
        monkeypatch.setattr(
            fiberrs.simulation,
            "build_system",
            lambda *a, **k: _Faulty(real(*a, **k), mode),
        )
    out = tmp_path / "run.h5"
    return out, cf, lambda: run_to_file(cf, out, progress=False)


@pytest.mark.parametrize(
    ("mode", "case", "cause"),
    [
        (None, {"repulsion_ratio": 0.0}, "beads penetrated"),
        ("nan", {}, "not finite"),
        ("blowup", {}, "BDF step failed"),
        ("memory", {}, "the dense effective mobility for the Jacobian"),
    ],
    ids=["penetration", "non-finite-velocity", "step-collapse", "memory"],
)
def test_failure_recorded_in_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str | None, case: dict, cause: str
) -> None:
    out, _cf, go = _file_run(tmp_path, monkeypatch, mode, **case)
    res = go()  # a failure is recorded, not raised
    assert res.status == "failed" and cause in res.message
    with h5py.File(out, "r") as f:  # closed normally: readable by any HDF5 tool
        assert f["parameters/run"].attrs["status"] == "failed"
        assert cause in f["parameters/run"].attrs["message"]
        n = f["particles/fiber/position/time"].shape[0]
    back = load(out)
    assert back.status == "failed" and back.n_frames == n >= 2
    assert np.all(np.isfinite(back.positions))
    np.testing.assert_array_equal(back.times, np.linspace(0, 8, 41)[:n])


def test_unexpected_error_is_never_completed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out, _cf, go = _file_run(tmp_path, monkeypatch, "bug")
    with pytest.raises(RuntimeError, match="injected bug"):
        go()
    rf = read_run(out)
    assert rf.status == "failed"
    assert rf.message == "internal error: RuntimeError: injected bug"
    assert rf.n_frames >= 2


def test_failed_file_resumes_to_the_same_failure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out, cf, go = _file_run(tmp_path, monkeypatch, None, repulsion_ratio=0.0)
    first = go()
    again = run_to_file(cf, out, resume=True, progress=False)
    assert again.status == "failed" and "penetrated" in again.message
    assert again.n_frames >= first.n_frames


def test_resume_refuses_garbage_file(tmp_path: Path) -> None:
    cf = parse_case_toml(FAST_TOML)
    out = tmp_path / "garbage.h5"
    out.write_bytes(b"not an HDF5 file" * 10)
    with pytest.raises(fiberrs.runner.RunFileError, match="cannot resume this file"):
        run_to_file(cf, out, resume=True, progress=False)
    assert out.read_bytes() == b"not an HDF5 file" * 10  # untouched


def test_resume_refuses_other_case(tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    run_to_file(parse_case_toml(FAST_TOML), out, progress=False)
    other = parse_case_toml(FAST_TOML.replace("Be = 50.0", "Be = 60.0"))
    with pytest.raises(fiberrs.runner.RunFileError, match="different case"):
        run_to_file(other, out, resume=True, progress=False)


# SIGKILL while the run file is opened or compacted, then --resume: tests/python/test_kill.py
