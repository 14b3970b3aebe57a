"""The exceptions of fiberrs: one base class, :class:`FiberrsError`, and a class per kind of
failure. Each also derives from the built-in exception it replaced (``ValueError`` for bad
input, ``RuntimeError`` for a run that could not continue), so ``except ValueError`` clauses
written before these classes existed keep working.

* :class:`ConfigError` (``ValueError``): a parameter, a case file or a geometry is invalid.
  ``errors`` holds one structured :class:`ErrorRecord` per problem; ``str(exc)`` shows one
  ``name: rule, got value`` line per record.
* :class:`RunFileError` (``ValueError``): a run file cannot be read, resumed or written;
  ``path`` names the file, ``damage`` holds one :class:`Damage` (dataset, what is wrong) per
  problem found and ``n_intact`` the frames that can still be read (``None``: nothing can).
* :class:`SimulationError` (``RuntimeError``): an integration stopped; ``result`` holds every
  frame computed before the failure and ``time`` the time reached. A numerical failure is one
  of its subclasses: :class:`NonFiniteStateError` (the state or a velocity became NaN/inf),
  :class:`StepSizeError` (the BDF step size collapsed), :class:`ContactPenetrationError`
  (beads were pushed past the maximum of the contact law; :class:`FiberPenetrationError` when
  the beads belong to fibers, naming them), :class:`SolverMemoryError` (out of
  memory; also a ``MemoryError``), :class:`ObstacleSolveError` (an iterative obstacle solve did
  not converge; also a :class:`SolverConvergenceError`).

The Rust core (``fiberrs._core``) raises, where it detects them, :class:`InvalidArgumentError`
(``ValueError``; a core argument out of range), :class:`NonFiniteError` (``ValueError``),
:class:`SingularMobilityError` (``ValueError``; the obstacle mobility is not positive
definite: coincident or nested obstacle beads), :class:`TooLargeError` (``MemoryError``) and
:class:`SolverConvergenceError` (``RuntimeError``; an iterative obstacle solve did not reach
its tolerance: the message gives iterations and residual).
:class:`FiberrsError` itself is created by the core, so all of these share it.
:class:`NonFiniteStateError`, :class:`SolverMemoryError` and :class:`ObstacleSolveError` also
derive from the core's :class:`NonFiniteError`, :class:`TooLargeError` and
:class:`SolverConvergenceError`, so one ``except`` catches both the core's error and the run
failure it caused. A :class:`TooLargeError` raised while a system is built (a dense part over
``dense_memory_limit``, before allocating) is not a run failure: the input asks for too much.

``KeyboardInterrupt`` is not wrapped: it propagates out of :meth:`Simulation.run` with the
frames computed so far attached as ``exc.result`` (see :func:`attach_result`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .._core import (
    FiberrsError,
    InvalidArgumentError,
    NonFiniteError,
    SingularMobilityError,
    SolverConvergenceError,
    TooLargeError,
)

__all__ = [
    "INPUT_ERRORS",
    "ConfigError",
    "ContactPenetrationError",
    "Damage",
    "FiberPenetrationError",
    "ErrorRecord",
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
    "attach_result",
]


@dataclass(frozen=True)
class ErrorRecord:
    """One problem with one parameter: ``key`` (dotted path, e.g. ``fiber.Be`` or
    ``fibers[1].radius``; empty when the problem is not one key's), ``rule`` (what is allowed,
    e.g. ``must be > 0``) and ``value`` (what was given; ``None`` when there is nothing to
    show)."""

    key: str
    rule: str
    value: Any = None
    has_value: bool = False

    def __str__(self) -> str:
        head = f"{self.key}: " if self.key else ""
        tail = f", got {format_value(self.value)}" if self.has_value else ""
        return f"{head}{self.rule}{tail}"

    def prefixed(self, prefix: str) -> ErrorRecord:
        """The same record under ``prefix`` (``prefix.key``, or ``prefix[i]`` style keys)."""
        if not prefix:
            return self
        if not self.key:
            key = prefix
        elif self.key.startswith("["):
            key = prefix + self.key
        else:
            key = f"{prefix}.{self.key}"
        return ErrorRecord(key, self.rule, self.value, self.has_value)


def record(key: str, rule: str, *value: Any) -> ErrorRecord:
    """An :class:`ErrorRecord`; pass the offending value as a third argument to show it."""
    return ErrorRecord(key, rule, value[0] if value else None, bool(value))


def format_value(v: Any) -> str:
    """A short, TOML-like rendering of a value for an error message."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "a table"
    shape = getattr(v, "shape", None)
    if shape is not None and len(shape) > 0:
        return f"an array of shape {tuple(shape)}"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


class ConfigError(FiberrsError, ValueError):
    """Invalid input. ``errors`` holds one :class:`ErrorRecord` per problem (``messages`` the
    same as text lines); ``source`` names the file, if any."""

    def __init__(
        self,
        errors: str | ErrorRecord | Sequence[str | ErrorRecord],
        source: str | None = None,
    ) -> None:
        items = [errors] if isinstance(errors, (str, ErrorRecord)) else list(errors)
        self.records: list[ErrorRecord] = [
            e if isinstance(e, ErrorRecord) else ErrorRecord("", e) for e in items
        ]
        self.source = source
        head = f"{source}: " if source else ""
        super().__init__("\n".join(head + str(r) for r in self.records))

    @property
    def errors(self) -> list[str]:
        """One ``key: rule, got value`` line per problem."""
        return [str(r) for r in self.records]

    def keys(self) -> list[str]:
        """The keys named by the records, in order."""
        return [r.key for r in self.records]

    def prefixed(self, prefix: str) -> ConfigError:
        """The same error with every key under ``prefix``."""
        return ConfigError([r.prefixed(prefix) for r in self.records], self.source)

    def with_source(self, source: str | None) -> ConfigError:
        """The same error attributed to ``source`` (a file name)."""
        return ConfigError(self.records, source)


@dataclass(frozen=True)
class Damage:
    """One problem of a run file: ``dataset`` the HDF5 path of the dataset, group or attribute
    (``/parameters/run@status`` for an attribute; ``/`` for the file as a whole) and ``problem``
    what is wrong with it; ``frame`` the first frame it spoils (``None``: it spoils no frame,
    or the file cannot be read at all)."""

    dataset: str
    problem: str
    frame: int | None = None

    def __str__(self) -> str:
        return f"{self.dataset}: {self.problem}"


class RunFileError(FiberrsError, ValueError):
    """A run file that cannot be read, resumed or written.

    ``path`` is the file (``None`` when the error is not one file's), ``damage`` the problems
    found in it (one :class:`Damage` each, empty for an error that is not damage, e.g. a file
    of another case) and ``n_intact`` the frames that can still be read
    (``fiberrs.load(path, recover=True)``, ``fiberrs check FILE``): ``None`` when nothing can
    be recovered.
    """

    def __init__(
        self,
        message: str,
        *,
        path: Any = None,
        damage: Sequence[Damage] = (),
        n_intact: int | None = None,
    ) -> None:
        super().__init__(message)
        self.path = path
        self.damage: tuple[Damage, ...] = tuple(damage)
        self.n_intact = n_intact


class SimulationError(FiberrsError, RuntimeError):
    """A run that could not continue; ``result`` (a :class:`fiberrs.Result`, or ``None``) holds
    every frame computed before the failure and ``time`` the last time reached (units of the
    scene)."""

    def __init__(self, message: str, result: Any = None, time: float | None = None):
        super().__init__(message)
        self.result = result
        if time is None and result is not None and len(result.times):
            time = float(result.times[-1])
        self.time = time


class NonFiniteStateError(SimulationError, NonFiniteError):
    """The state or a computed velocity/Jacobian became NaN or infinite during a run."""


class StepSizeError(SimulationError):
    """The BDF step size collapsed below the floating-point spacing of ``t`` (the solver could
    not meet the tolerances: typically a stiff contact or an unresolved singularity)."""


class ContactPenetrationError(SimulationError):
    """Beads were pushed closer than the maximum of the contact law, ``r/(a_i + a_j) <
    R_c/(3 sigma)``: past it the repulsion weakens as beads approach and cannot hold them
    apart."""


class FiberPenetrationError(ContactPenetrationError):
    """A :class:`ContactPenetrationError` between two fibers (or two parts of one fiber):
    their beads were pushed past the maximum of the contact law, so one could pass through the
    other. ``fibers`` holds the two fiber indices and ``beads`` the two bead indices, each
    numbered within its own fiber."""

    def __init__(
        self, message: str, *, time: float | None, fibers: tuple[int, int], beads: tuple[int, int]
    ) -> None:
        super().__init__(message, time=time)
        self.fibers = fibers
        self.beads = beads


class SolverMemoryError(SimulationError, TooLargeError):
    """A run ran out of memory (also a ``MemoryError``)."""


class ObstacleSolveError(SimulationError, SolverConvergenceError):
    """An iterative obstacle solve (conjugate gradients, SPEC §11.3) did not reach
    ``solver_tolerance`` within ``solver_max_iterations`` during a run; the message gives the
    iterations and the residual reached (the velocity was discarded, never used)."""


#: Exceptions that mean bad input (shown as one line by the command-line interface); any other
#: exception is a bug and is shown with its traceback.
INPUT_ERRORS: tuple[type[BaseException], ...] = (ConfigError, RunFileError, InvalidArgumentError)


def attach_result(exc: BaseException, result: Any) -> BaseException:
    """Attach the frames computed so far to ``exc`` (``exc.result``, ``exc.time`` the last frame
    time or ``None``) and return it; used for ``KeyboardInterrupt`` leaving a run."""
    exc.result = result  # type: ignore[attr-defined]
    exc.time = float(result.times[-1]) if len(result.times) else None  # type: ignore[attr-defined]
    return exc
