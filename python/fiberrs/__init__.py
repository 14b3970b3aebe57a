"""fiberrs: flexible elastic fibers settling under gravity in a viscous fluid past fixed
obstacles (Makanga, Sepahi, Duprat & Delmotte), with a Rust core.

Public units for :class:`Case` runs: lengths in ``L`` (fiber length; origin at the obstacle
centre, gravity along ``-y``), times in ``T = L eta / W``, forces in ``F^G = W L``.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from . import analysis, catalog, collective, flow, geometry, params, theory, wall
from ._core import System, rpy_coefficients, rpy_matrix, rpy_matvec, rpy_matvec_rect
from .case import Case, Fiber, Scene
from .errors import (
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
from .flow import CallableFlow, LinearFlow, PoiseuilleFlow, ShearFlow, UniformFlow
from .geometry import Obstacle, conformal_obstacle, contour_obstacle, sorting_lattice
from .rigid import rigid_rod_velocity, rigid_settling_speed
from .simulation import (
    Result,
    Simulation,
    SolverStats,
    StepInfo,
    build_system,
    equilibrium_shape,
)
from .suspension import suspension
from .wall import Wall

try:
    __version__ = version("fiberrs")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    from ._core import __version__

__all__ = [
    "CallableFlow",
    "Case",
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
]

# User-facing layer: run files (h5py is imported on first use, not here).
from .io import load  # noqa: E402

__all__ += ["load"]

# Parameter sweeps (dask, pandas and xarray are imported on first use, not here).
from .sweep import SweepResult, sweep  # noqa: E402

__all__ += ["SweepResult", "sweep"]
