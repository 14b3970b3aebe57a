"""Ambient flows past the fixed obstacles (SPEC §11.1).

A steady, incompressible ambient flow ``u(r)`` enters every bead's velocity through its Faxén
value ``u~(r_i) = u(r_i) + (a_i^2 / 6) lap u(r_i)``; the obstacle holds still against it through
``lambda_inf = -M_OO^{-1} u~(R_O)`` (one solve per run), and the fibers move with

    U_F = u~(R_F) + M_FO lambda_inf + M_eff F'_F.

Flows (velocities in length / time: ``L / T`` for a :class:`~fiberrs.Case`, where
``L / T = W / eta``):

* :class:`UniformFlow` ``u = U``;
* :class:`LinearFlow` ``u = U_0 + G (r - r_0)`` with ``G`` traceless (``G[a][b] = du_a/dr_b``);
  :class:`ShearFlow` (simple shear), :func:`planar_extension` and :func:`rotation` are linear
  flows by name;
* :class:`PoiseuilleFlow` ``u = U_max (1 - s^2 / h^2) e`` with ``s`` the coordinate across the
  profile measured from ``center`` (an unbounded parabola: the ambient field only, no walls);
* :class:`CallableFlow` a Python function returning the velocity and its gradient at points (an
  escape hatch: Python calls it at every right-hand side and Jacobian, and its Faxén correction
  is not applied). Measured on the paper-like scene (N_F = 64, 100 obstacle beads, 3D): one rhs
  costs 64 µs with a numpy shear as the callable, against 34 µs with :class:`ShearFlow`
  evaluated in Rust and 33 µs without a flow.

With a plane wall (:class:`~fiberrs.Wall`, SPEC §11.2) the ambient flow should satisfy no-slip
on it: :meth:`Wall.shear <fiberrs.Wall.shear>` gives the simple shear along the wall,
``u = rate (n . (r - p)) t``, a :class:`LinearFlow` that vanishes on the wall. The other flows
do not satisfy no-slip at a wall; they are allowed with one, with a
:class:`~fiberrs.wall.WallSlipWarning` when they do not vanish on it.

The analytic flows are evaluated by the Rust core from their :meth:`Flow.core` dict (what
``fiberrs._core.System(flow=...)`` reads); the ``*_at`` methods evaluate them in numpy for
plots and checks.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _core
from . import params as P
from .errors import ConfigError, record
from .params import key_error

FloatArray = NDArray[np.float64]

__all__ = [
    "FLOW_KINDS",
    "CallableFlow",
    "Flow",
    "LinearFlow",
    "PoiseuilleFlow",
    "ShearFlow",
    "UniformFlow",
    "planar_extension",
    "rotation",
]

_AXIS = {"x": 0, "y": 1, "z": 2}
#: |trace G| allowed, relative to max |G_ab| (round-off of a traceless matrix given in decimals).
TRACE_TOL = 1e-12


def _unit(axis: str) -> FloatArray:
    e = np.zeros(3)
    e[_AXIS[axis]] = 1.0
    return e


@functools.cache
def _core_keys() -> dict[str, tuple[str, ...]]:
    """The core's flow kinds and their keys (``_core.flow_kinds()``: their one definition)."""
    return dict(_core.flow_kinds())


def _core_dict(kind: str, *values: Any) -> dict[str, Any]:
    """The core's dict of a ``kind`` flow: ``kind`` and the core's keys for it, in their order,
    with ``values``."""
    return {"kind": kind, **dict(zip(_core_keys()[kind], values, strict=True))}


def _points(points: ArrayLike) -> FloatArray:
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ConfigError(record("points", "expected shape (M, 3)", arr.shape))
    return arr


class Flow:
    """Base of the ambient flows.

    ``velocity_at(points)`` ``(M, 3)``, ``gradient_at(points)`` ``(M, 3, 3)`` with
    ``[m, a, b] = du_a/dr_b``, ``laplacian_at(points)`` ``(M, 3)``, ``core()`` the dict the Rust
    core reads, ``speed`` and ``rate`` the characteristic velocity and rate (for the
    dimensionless groups), ``kind`` the TOML ``kind``.
    """

    kind = ""

    def velocity_at(self, points: ArrayLike) -> FloatArray:
        """``u(r)`` at the points, ``(M, 3)``."""
        raise NotImplementedError

    def gradient_at(self, points: ArrayLike) -> FloatArray:
        """``du_a/dr_b`` at the points, ``(M, 3, 3)``."""
        raise NotImplementedError

    def laplacian_at(self, points: ArrayLike) -> FloatArray:
        """``lap u`` at the points (zero for uniform and linear flows), ``(M, 3)``."""
        return np.zeros_like(_points(points))

    def faxen_velocity_at(self, points: ArrayLike, radii: ArrayLike) -> FloatArray:
        """``u~ = u + (a^2 / 6) lap u``: the velocity a free sphere of radius ``a`` takes."""
        r = _points(points)
        a = np.asarray(radii, dtype=float).reshape(-1, 1)
        return self.velocity_at(r) + a**2 / 6.0 * self.laplacian_at(r)

    def core(self) -> dict[str, Any]:
        """The flow as the Rust core reads it (``_core.System(flow=...)``)."""
        raise NotImplementedError

    def table(self) -> dict[str, Any]:
        """The flow as a TOML ``[flow]`` table (``kind`` and the fields)."""
        out: dict[str, Any] = {"kind": self.kind}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            out[f.name] = np.asarray(v).tolist() if isinstance(v, (tuple, np.ndarray)) else v
        return out

    def columns(self) -> dict[str, Any]:
        """The flow as scalar table columns (sweep tables): ``flow`` (its repr, also the label
        of a grid axis of flows) and ``flow_<field>`` per field, vectors and matrices split by
        component (``flow_velocity_y``, ``flow_gradient_xy``)."""
        out: dict[str, Any] = {"flow": repr(self)}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            arr = np.asarray(v)
            if arr.ndim == 0:
                out[f"flow_{f.name}"] = v
            elif arr.ndim == 1:
                for c, x in zip("xyz", arr, strict=False):
                    out[f"flow_{f.name}_{c}"] = float(x)
            else:
                for i, row in zip("xyz", arr, strict=False):
                    for j, x in zip("xyz", row, strict=False):
                        out[f"flow_{f.name}_{i}{j}"] = float(x)
        return out

    @property
    def speed(self) -> float:
        """Characteristic velocity ``U`` (length / time), for ``U / V_perp``."""
        raise NotImplementedError

    @property
    def rate(self) -> float | None:
        """Characteristic rate (1 / time) of a linear flow (``|G|_2``); ``None`` otherwise."""
        return None

    @property
    def mirror_symmetric(self) -> bool:
        """Whether the flow is symmetric under ``z -> -z`` (the exact planar reduction)."""
        return bool(_core.flow_mirror_symmetric(self.core()))


@P.parameter_class(P.FLOW_VELOCITY, prefix="flow")
class UniformFlow(Flow):
    """A uniform flow ``u = U`` (``velocity``, length / time). Unless ``U = 0`` it does not
    satisfy no-slip at a wall."""

    velocity: P.Vec3

    kind = "uniform"

    def velocity_at(self, points: ArrayLike) -> FloatArray:
        r = _points(points)
        return np.broadcast_to(np.asarray(self.velocity), r.shape).copy()

    def gradient_at(self, points: ArrayLike) -> FloatArray:
        return np.zeros((_points(points).shape[0], 3, 3))

    def core(self) -> dict[str, Any]:
        return _core_dict("uniform", list(self.velocity))

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.velocity))


class _Linear(Flow):
    """Shared evaluation of ``u = U_0 + G (r - r_0)``."""

    def _parts(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        raise NotImplementedError

    def velocity_at(self, points: ArrayLike) -> FloatArray:
        u0, g, r0 = self._parts()
        return u0 + (_points(points) - r0) @ g.T

    def gradient_at(self, points: ArrayLike) -> FloatArray:
        g = self._parts()[1]
        return np.broadcast_to(g, (_points(points).shape[0], 3, 3)).copy()

    def core(self) -> dict[str, Any]:
        u0, g, r0 = self._parts()
        return _core_dict("linear", u0.tolist(), g.tolist(), r0.tolist())

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self._parts()[0]))

    @property
    def rate(self) -> float:
        return float(np.linalg.norm(self._parts()[1], 2))


@P.parameter_class(P.FLOW_GRADIENT, P.FLOW_ORIGIN, P.FLOW_OFFSET_VELOCITY, prefix="flow")
class LinearFlow(_Linear):
    """A linear flow ``u = U_0 + G (r - r_0)``: ``gradient`` ``G`` (3 x 3, traceless, 1 / time,
    ``G[a][b] = du_a/dr_b``), ``origin`` ``r_0`` (length), ``velocity`` ``U_0`` (length /
    time). It satisfies no-slip at a wall only when it vanishes on the wall plane, as
    :meth:`Wall.shear <fiberrs.Wall.shear>` does."""

    gradient: P.Matrix3
    origin: P.Vec3 = P.FLOW_ORIGIN.default
    velocity: P.Vec3 = P.FLOW_OFFSET_VELOCITY.default

    kind = "linear"

    def __post_init__(self) -> None:
        g = np.asarray(self.gradient)
        scale = float(np.max(np.abs(g))) if g.size else 0.0
        if abs(float(np.trace(g))) > TRACE_TOL * max(scale, 1e-300) and scale > 0:
            raise key_error(
                "gradient", "an incompressible flow needs trace(G) = 0", float(np.trace(g))
            )

    def _parts(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return (np.asarray(self.velocity), np.asarray(self.gradient), np.asarray(self.origin))


@P.parameter_class(P.SHEAR_RATE, P.SHEAR_DIRECTION, P.SHEAR_GRADIENT, P.SHEAR_ORIGIN, prefix="flow")
class ShearFlow(_Linear):
    """Simple shear ``u = rate (r_g - origin) e_d``: velocity along ``direction``, varying along
    ``gradient`` (two different axes of ``"x"``, ``"y"``, ``"z"``), zero where the gradient
    coordinate equals ``origin``. ``rate`` is the shear rate (1 / time). It does not satisfy
    no-slip at a wall unless the wall is the plane ``r_g = origin``; for a wall in any
    orientation use :meth:`Wall.shear <fiberrs.Wall.shear>`."""

    rate: float
    direction: str = P.SHEAR_DIRECTION.default
    gradient: str = P.SHEAR_GRADIENT.default
    origin: float = P.SHEAR_ORIGIN.default

    kind = "shear"

    def __post_init__(self) -> None:
        if self.direction == self.gradient:
            raise key_error("gradient", "must differ from direction", self.gradient)

    def _parts(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        ed, eg = _unit(self.direction), _unit(self.gradient)
        return np.zeros(3), self.rate * np.outer(ed, eg), self.origin * eg

    @property  # type: ignore[no-redef]
    def rate(self) -> float:
        return abs(float(self.__dict__["rate"]))


def planar_extension(rate: float, stretch: str = "x", compress: str = "y") -> Any:
    """Planar extension ``u = rate (x e_x - y e_y)`` (axes by name): a :class:`LinearFlow`."""
    if stretch == compress or stretch not in _AXIS or compress not in _AXIS:
        raise ConfigError(record("compress", "must be an axis other than stretch", compress))
    g = rate * (
        np.outer(_unit(stretch), _unit(stretch)) - np.outer(_unit(compress), _unit(compress))
    )
    return LinearFlow(gradient=g)


def rotation(omega: ArrayLike, origin: ArrayLike = (0.0, 0.0, 0.0)) -> Any:
    """Solid-body rotation ``u = Omega x (r - r_0)``: a :class:`LinearFlow`."""
    w = np.asarray(omega, dtype=float).reshape(-1)
    if w.shape != (3,):
        raise ConfigError(record("omega", "must have 3 entries", w.shape))
    g = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return LinearFlow(gradient=g, origin=np.asarray(origin, dtype=float))


@P.parameter_class(
    P.POISEUILLE_MAX,
    P.POISEUILLE_DIRECTION,
    P.POISEUILLE_ACROSS,
    P.POISEUILLE_CENTER,
    P.POISEUILLE_HALF_WIDTH,
    prefix="flow",
)
class PoiseuilleFlow(Flow):
    """A plane Poiseuille profile ``u = U_max (1 - s^2 / h^2) e_d`` with ``s = r_a - center``:
    velocity along ``direction``, parabolic across ``across`` (two different axes), ``h =
    half_width`` > 0. Unbounded: it is the ambient field only (no walls; ``u < 0`` for
    ``|s| > h``). ``lap u = -2 U_max / h^2 e_d``. With a :class:`~fiberrs.Wall` it does not
    satisfy no-slip unless the wall is one of the planes ``s = +-h``."""

    max_velocity: float
    direction: str = P.POISEUILLE_DIRECTION.default
    across: str = P.POISEUILLE_ACROSS.default
    center: float = P.POISEUILLE_CENTER.default
    # required (no default): the type checkers' default only keeps the field order legal
    half_width: float = P.POISEUILLE_HALF_WIDTH.default

    kind = "poiseuille"

    def __post_init__(self) -> None:
        if self.direction == self.across:
            raise key_error("across", "must differ from direction", self.across)

    def _s(self, points: ArrayLike) -> FloatArray:
        return _points(points)[:, _AXIS[self.across]] - self.center

    def velocity_at(self, points: ArrayLike) -> FloatArray:
        s = self._s(points)
        prof = self.max_velocity * (1.0 - (s / self.half_width) ** 2)
        return prof[:, None] * _unit(self.direction)

    def gradient_at(self, points: ArrayLike) -> FloatArray:
        s = self._s(points)
        out = np.zeros((s.size, 3, 3))
        out[:, _AXIS[self.direction], _AXIS[self.across]] = (
            -2.0 * self.max_velocity * s / self.half_width**2
        )
        return out

    def laplacian_at(self, points: ArrayLike) -> FloatArray:
        n = _points(points).shape[0]
        lap = -2.0 * self.max_velocity / self.half_width**2 * _unit(self.direction)
        return np.broadcast_to(lap, (n, 3)).copy()

    def core(self) -> dict[str, Any]:
        return _core_dict(
            "poiseuille",
            float(self.max_velocity),
            _unit(self.direction).tolist(),
            _unit(self.across).tolist(),
            float(self.center),
            float(self.half_width),
        )

    @property
    def speed(self) -> float:
        return abs(float(self.max_velocity))


class CallableFlow(Flow):
    """A flow given by a Python function ``fn(points) -> (velocity, gradient)``: ``points``
    ``(M, 3)``, ``velocity`` ``(M, 3)``, ``gradient`` ``(M, 3, 3)`` (``du_a/dr_b``). The
    function must describe a steady, incompressible flow; fiberrs checks shapes and finiteness
    at every call (the first bad point is named) and ``trace(gradient) = 0`` at the first call.
    Cost: one Python call per right-hand side and per Jacobian (plus the numpy work of ``fn``);
    the Faxén correction is not applied (give a flow whose Laplacian is negligible on the bead
    scale, or use an analytic flow). ``speed`` is the largest ``|u|`` seen at the first call
    (over the fiber and obstacle beads) unless given. With a :class:`~fiberrs.Wall` nothing
    checks that it vanishes on the wall (no-slip is the function's business)."""

    kind = "callable"

    def __init__(
        self, fn: Callable[[FloatArray], tuple[ArrayLike, ArrayLike]], speed: float | None = None
    ):
        if not callable(fn):
            raise ConfigError(record("flow.fn", "must be a callable fn(points) -> (u, grad)"))
        self.fn = fn
        self._speed = None if speed is None else float(P.GT0(float(speed)))
        self._checked = False

    def evaluate(self, points: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(velocity (M, 3), gradient (M, 3, 3))`` from the function, checked."""
        r = _points(points)
        try:
            out = self.fn(r)
            u, g = out
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                record("flow.fn", f"must return (velocity, gradient); calling it failed: {exc}")
            ) from None
        u = np.asarray(u, dtype=float)
        g = np.asarray(g, dtype=float)
        m = r.shape[0]
        if u.shape != (m, 3):
            raise ConfigError(record("flow.fn", f"velocity must have shape ({m}, 3)", u.shape))
        if g.shape != (m, 3, 3):
            raise ConfigError(record("flow.fn", f"gradient must have shape ({m}, 3, 3)", g.shape))
        bad = ~(np.all(np.isfinite(u), axis=1) & np.all(np.isfinite(g), axis=(1, 2)))
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ConfigError(
                record("flow.fn", f"returned a non-finite value at point {k} = {r[k].tolist()}")
            )
        if not self._checked:
            tr = np.abs(np.trace(g, axis1=1, axis2=2))
            scale = np.max(np.abs(g), axis=(1, 2))
            off = tr > 1e-9 * np.maximum(scale, 1e-300)
            if np.any(off & (scale > 0)):
                k = int(np.argmax(off & (scale > 0)))
                raise ConfigError(
                    record(
                        "flow.fn",
                        "an incompressible flow needs trace(gradient) = 0; "
                        f"at point {k} = {r[k].tolist()} it is {float(np.trace(g[k])):g}",
                    )
                )
            self._checked = True
            if self._speed is None:
                self._speed = float(np.max(np.linalg.norm(u, axis=1))) if m else 0.0
        return u, g

    def velocity_at(self, points: ArrayLike) -> FloatArray:
        return self.evaluate(points)[0]

    def gradient_at(self, points: ArrayLike) -> FloatArray:
        return self.evaluate(points)[1]

    def core(self) -> dict[str, Any]:
        raise ConfigError(record("flow", "a CallableFlow is evaluated in Python, not by the core"))

    def core_given(self, obstacle_positions: ArrayLike) -> dict[str, Any]:
        """The core's ``"given"`` flow: the velocities at the obstacle beads."""
        pos = np.asarray(obstacle_positions, dtype=float).reshape(-1, 3)
        return _core_dict("given", self.velocity_at(pos) if len(pos) else pos)

    def table(self) -> dict[str, Any]:
        raise ConfigError(record("flow", "a CallableFlow cannot be written to a case file"))

    @property
    def speed(self) -> float:
        if self._speed is None:
            raise ConfigError(
                record("flow", "the speed of a CallableFlow is known after its first call")
            )
        return self._speed

    @property
    def mirror_symmetric(self) -> bool:
        return False


#: TOML ``kind`` -> flow class.
FLOW_KINDS: dict[str, Any] = {
    "uniform": UniformFlow,
    "linear": LinearFlow,
    "shear": ShearFlow,
    "poiseuille": PoiseuilleFlow,
}
