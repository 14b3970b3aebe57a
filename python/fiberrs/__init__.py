"""fiberrs: flexible elastic fibers settling under gravity in a viscous fluid past fixed
obstacles (Makanga, Sepahi, Duprat & Delmotte), with a Rust core.

Public units for :class:`Case` runs: lengths in ``L`` (fiber length; origin at the obstacle
centre, gravity along ``-y``), times in ``T = L eta / W``, forces in ``F^G = W L``.

The package is in layers (docs/development.md, "Layers"), each a subpackage importing only
those below it: :mod:`fiberrs.model` (parameters, errors, flows, wall, geometry, cases, the
Rust system, the equilibrium shape, the RPY kernels), :mod:`fiberrs.casefile` (TOML case
files, the catalogue), :mod:`fiberrs.analysis` (observables), :mod:`fiberrs.run`
(simulation, run files), :mod:`fiberrs.viz` (plots, movies), :mod:`fiberrs.sweep` and the
command line :mod:`fiberrs.cli`. The names below and the old module paths (``fiberrs.params``,
``fiberrs.io``, ...) are loaded on first use (PEP 562), so ``import fiberrs`` stays fast.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from . import analysis, catalog, collective, flow, geometry, params, theory, wall
    from ._core import System
    from .model.case import Case, Fiber, Scene
    from .model.cell import Cell
    from .model.equilibrium import equilibrium_shape
    from .model.errors import (
        ConfigError,
        ContactPenetrationError,
        ErrorRecord,
        FiberPenetrationError,
        FiberrsError,
        InvalidArgumentError,
        NonFiniteError,
        NonFiniteStateError,
        ObstacleSolveError,
        RunFileError,
        SimulationError,
        SingularMobilityError,
        SolverConvergenceError,
        SolverMemoryError,
        StepSizeError,
        TooLargeError,
    )
    from .model.flow import CallableFlow, LinearFlow, PoiseuilleFlow, ShearFlow, UniformFlow
    from .model.geometry import Obstacle, conformal_obstacle, contour_obstacle, sorting_lattice
    from .model.kernels import rpy_coefficients, rpy_matrix, rpy_matvec, rpy_matvec_rect
    from .model.rigid import rigid_rod_velocity, rigid_settling_speed
    from .model.suspension import suspension
    from .model.system import build_system
    from .model.wall import Wall
    from .run.runfile import load
    from .run.simulation import Result, Simulation, SolverStats, StepInfo
    from .sweep.sweeps import SweepResult, sweep

    __version__: str

#: Where each public name is defined (the module is imported on first access).
_HOMES: dict[str, str] = {
    "System": "fiberrs._core",
    **dict.fromkeys(["Case", "Fiber", "Scene"], "fiberrs.model.case"),
    "Cell": "fiberrs.model.cell",
    **dict.fromkeys(
        [
            "ConfigError",
            "ContactPenetrationError",
            "ErrorRecord",
            "FiberPenetrationError",
            "FiberrsError",
            "InvalidArgumentError",
            "NonFiniteError",
            "NonFiniteStateError",
            "ObstacleSolveError",
            "RunFileError",
            "SimulationError",
            "SingularMobilityError",
            "SolverConvergenceError",
            "SolverMemoryError",
            "StepSizeError",
            "TooLargeError",
        ],
        "fiberrs.model.errors",
    ),
    **dict.fromkeys(
        ["CallableFlow", "LinearFlow", "PoiseuilleFlow", "ShearFlow", "UniformFlow"],
        "fiberrs.model.flow",
    ),
    **dict.fromkeys(
        ["Obstacle", "conformal_obstacle", "contour_obstacle", "sorting_lattice"],
        "fiberrs.model.geometry",
    ),
    **dict.fromkeys(
        ["rpy_coefficients", "rpy_matrix", "rpy_matvec", "rpy_matvec_rect"],
        "fiberrs.model.kernels",
    ),
    **dict.fromkeys(["rigid_rod_velocity", "rigid_settling_speed"], "fiberrs.model.rigid"),
    "suspension": "fiberrs.model.suspension",
    "build_system": "fiberrs.model.system",
    "equilibrium_shape": "fiberrs.model.equilibrium",
    "Wall": "fiberrs.model.wall",
    "load": "fiberrs.run.runfile",
    **dict.fromkeys(["Result", "Simulation", "SolverStats", "StepInfo"], "fiberrs.run.simulation"),
    **dict.fromkeys(["SweepResult", "sweep"], "fiberrs.sweep.sweeps"),
}

#: The submodules reachable as attributes (``fiberrs.params``, ...): the layers, and the old
#: flat module paths, kept as the same module objects (the shims import the real ones).
_SUBMODULES = frozenset(
    [
        "_core",
        "model",
        "casefile",
        "run",
        "viz",
        "analysis",
        "catalog",
        "case",
        "cli",
        "collective",
        "config",
        "engines",
        "errors",
        "flow",
        "geometry",
        "io",
        "movie",
        "params",
        "plotting",
        "progress",
        "rigid",
        "run_store",
        "runner",
        "schema",
        "simulation",
        "sweep_spec",
        "theory",
        "toml_writer",
        "wall",
    ]
)

#: Public functions named like a submodule: ``fiberrs.sweep`` and ``fiberrs.suspension`` are
#: the functions (as they always were), even after ``import fiberrs.sweep.spec``.
_FUNCTIONS_NAMED_LIKE_MODULES = frozenset(["suspension", "sweep"])

__all__ = [
    "CallableFlow",
    "Case",
    "Cell",
    "ConfigError",
    "ContactPenetrationError",
    "FiberPenetrationError",
    "ErrorRecord",
    "Fiber",
    "FiberrsError",
    "InvalidArgumentError",
    "LinearFlow",
    "NonFiniteError",
    "NonFiniteStateError",
    "Obstacle",
    "ObstacleSolveError",
    "PoiseuilleFlow",
    "Result",
    "RunFileError",
    "Scene",
    "ShearFlow",
    "Simulation",
    "SimulationError",
    "SingularMobilityError",
    "SolverConvergenceError",
    "SolverMemoryError",
    "SolverStats",
    "StepInfo",
    "StepSizeError",
    "System",
    "__version__",
    "analysis",
    "build_system",
    "catalog",
    "collective",
    "conformal_obstacle",
    "contour_obstacle",
    "equilibrium_shape",
    "flow",
    "geometry",
    "params",
    "rigid_rod_velocity",
    "rigid_settling_speed",
    "rpy_coefficients",
    "rpy_matrix",
    "rpy_matvec",
    "rpy_matvec_rect",
    "sorting_lattice",
    "suspension",
    "theory",
    "wall",
    "TooLargeError",
    "UniformFlow",
    "Wall",
    "load",
    "SweepResult",
    "sweep",
]


def __getattr__(name: str) -> Any:
    """Load a public name or a submodule on first access (PEP 562) and keep it."""
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name]), name)
    elif name in _SUBMODULES:
        value = importlib.import_module(f"{__name__}.{name}")
    elif name == "__version__":
        from ._version import package_version

        value = package_version()
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names, the submodules and the module's dunders (loaded or not)."""
    dunders = {name for name in globals() if name.startswith("__")}
    return sorted(dunders | set(__all__) | _SUBMODULES)


class _Package(types.ModuleType):
    """The package's module type: importing the submodule ``fiberrs.sweep`` (or
    ``fiberrs.suspension``) does not rebind the public function of that name."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _FUNCTIONS_NAMED_LIKE_MODULES and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
