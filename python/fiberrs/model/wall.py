"""A plane no-slip wall (SPEC §11.2): :class:`Wall`, the checks of a scene against it, and the
one ambient flow that satisfies no-slip on it (:meth:`Wall.shear`).

The wall is the plane through ``point`` ``p`` with unit normal ``n``; the fluid is on the
``+n`` side, where the height of a point is ``h(r) = n . (r - p)`` (length units: ``L`` for a
:class:`~fiberrs.Case`, the scene's own for a :class:`~fiberrs.Scene`). With a wall every
hydrodynamic product of the core uses the Rotne–Prager–Blake mobility (free RPY plus the
Swan & Brady image correction for unequal radii) with the near-wall regularisation of
SPEC §11.2: a bead closer to the wall than its radius ``a_i`` is evaluated at the effective
height ``max(h_i, a_i)`` and damped, ``M = B M(h_eff) B`` with ``B_ii = min(1, h_i / a_i)``, so
the matrix stays symmetric positive definite and a bead's mobility vanishes on the wall.

Bead centres must lie strictly above the wall (``h > 0``): a fiber bead on or below it is
refused (``ConfigError`` naming ``wall``); obstacle beads on or below it are refused too unless
the scene says ``obstacle_below_wall = "drop"``, which removes them (a bead whose centre is in
the wall does nothing physical there: the wall itself holds the fluid still). One wall at a
time: two-wall channels are not supported.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import params as P
from .errors import ConfigError, record
from .flow import CallableFlow, LinearFlow
from .params import key_error

FloatArray = NDArray[np.float64]

__all__ = ["SLIP_TOL", "Wall", "WallSlipWarning", "as_wall"]


#: A direction counts as tangent to the wall when ``|t . n| <= TANGENT_TOL |t|`` (round-off of
#: a tangent given in decimals); its normal component is then removed.
TANGENT_TOL = 1e-12
#: A flow counts as vanishing on the wall when its largest speed on the wall is at most
#: ``SLIP_TOL`` times its largest speed one length above it (round-off of a vanishing flow).
SLIP_TOL = 1e-12
#: A normal whose length is 1 to within this many units of round-off is kept as given (so
#: normalising a normal again, e.g. after a TOML round trip, changes nothing).
_UNIT_ULPS = 4
#: The flow direction of :meth:`Wall.shear` given as a vector (a finite 3-vector).
_DIRECTION = P.Param("direction", "vec3", ..., "1", "flow direction t along the wall")


class WallSlipWarning(UserWarning):
    """The ambient flow does not vanish on the wall (it violates no-slip there)."""


@P.parameter_class(P.WALL_POINT, P.WALL_NORMAL, prefix="wall", eq=True)
class Wall:
    """A plane no-slip wall through ``point`` ``p`` (length units) with normal ``normal``
    ``n`` pointing into the fluid (finite and nonzero; normalised on construction; a normal of
    length 1 to within round-off is kept as given). The fluid is on the ``+n`` side; the
    height of a point is ``h(r) = n . (r - p)`` (length units).

    The mobility above the wall is the Rotne–Prager–Blake one with the near-wall
    regularisation (SPEC §11.2): beads closer than their radius are evaluated at
    ``max(h_i, a_i)`` and damped by ``min(1, h_i / a_i)``. Bead centres must lie above the wall
    (``h > 0``). For a :class:`~fiberrs.Case` (units of ``L``, gravity along ``-y``) a floor
    ``h`` below the obstacle centre is ``Wall(point=(0, -h, 0), normal=(0, 1, 0))``.

    Defaults and ranges: :mod:`fiberrs.params` (``fiberrs schema``, table ``[wall]``).
    """

    point: P.Vec3 = P.WALL_POINT.default
    normal: P.Vec3 = P.WALL_NORMAL.default

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=float)
        scale = float(np.max(np.abs(n)))
        if scale == 0.0:
            raise key_error("normal", "must be a nonzero vector", list(self.normal))
        unit = n / scale  # no overflow or underflow in the norm
        unit = unit / float(np.linalg.norm(unit))
        if scale <= 1.0 and abs(float(np.linalg.norm(n)) - 1.0) <= _UNIT_ULPS * np.finfo(float).eps:
            unit = n
        object.__setattr__(self, "normal", tuple(float(x) for x in unit))

    # --- geometry -----------------------------------------------------------------------------
    @property
    def unit_normal(self) -> FloatArray:
        """``n`` as an array ``(3,)`` (unit length)."""
        return np.array(self.normal, dtype=float)

    @property
    def point_array(self) -> FloatArray:
        """``p`` as an array ``(3,)``."""
        return np.array(self.point, dtype=float)

    def height(self, points: ArrayLike) -> FloatArray:
        """Signed height ``n . (r - p)`` of points ``(3,)`` or ``(M, 3)`` (length units;
        positive in the fluid)."""
        r = np.asarray(points, dtype=float)
        if r.shape[-1:] != (3,):
            raise ConfigError(record("points", "expected shape (3,) or (M, 3)", r.shape))
        return (r - self.point_array) @ self.unit_normal

    @property
    def mirror_symmetric(self) -> bool:
        """Whether the wall is its own mirror image under ``z -> -z`` (normal with no ``z``
        component), which the exact planar reduction (SPEC §4.2) needs."""
        return self.normal[2] == 0.0

    def core(self) -> dict[str, list[float]]:
        """The wall as the Rust core reads it (``_core.System(wall=...)``,
        ``rpy_matrix(wall=...)``): ``{"point": [3], "normal": [3]}``."""
        return {"point": list(self.point), "normal": list(self.normal)}

    def table(self) -> dict[str, list[float]]:
        """The wall as the keys of a TOML ``[wall]`` table (``point``, ``normal``)."""
        return self.core()

    def columns(self) -> dict[str, Any]:
        """The wall as scalar table columns (sweep tables): ``wall`` (its repr) and
        ``wall_point_x`` ... ``wall_normal_z``."""
        out: dict[str, Any] = {"wall": repr(self)}
        for name, vec in (("point", self.point), ("normal", self.normal)):
            out.update({f"wall_{name}_{c}": float(x) for c, x in zip("xyz", vec, strict=True)})
        return out

    def tangent(self, direction: Any) -> FloatArray:
        """The unit vector of ``direction`` (an axis ``"x"``, ``"y"``, ``"z"`` or a 3-vector),
        which must be tangent to the wall (``|t . n| <= TANGENT_TOL |t|``; ``ConfigError``
        naming ``direction`` otherwise). The round-off normal component is removed."""
        if isinstance(direction, str):
            axes = {"x": 0, "y": 1, "z": 2}
            if direction not in axes:
                raise ConfigError(
                    record("direction", 'must be "x", "y", "z" or a 3-vector', direction)
                )
            t = np.zeros(3)
            t[axes[direction]] = 1.0
        else:
            t = np.asarray(_DIRECTION.validate(direction), dtype=float)
        size = float(np.linalg.norm(t))
        n = self.unit_normal
        if size == 0.0:
            raise ConfigError(record("direction", "must be a nonzero vector", t.tolist()))
        if abs(float(t @ n)) > TANGENT_TOL * size:
            raise ConfigError(
                record(
                    "direction",
                    "must be tangent to the wall (perpendicular to its normal "
                    f"{list(self.normal)})",
                    t.tolist(),
                )
            )
        t = t - (t @ n) * n
        return t / float(np.linalg.norm(t))

    # --- flows --------------------------------------------------------------------------------
    def shear(self, rate: float, direction: Any = "x") -> Any:
        """Simple shear along the wall, ``u = rate (n . (r - p)) t``: a
        :class:`~fiberrs.flow.LinearFlow` with gradient ``rate t n^T`` (traceless, since
        ``t . n = 0``) and origin ``p``. It vanishes on the wall (no-slip) and grows linearly
        with the height. ``rate`` in 1 / time; ``direction`` the flow direction ``t``, an axis
        or a 3-vector tangent to the wall (:meth:`tangent`)."""
        g = float(P.SHEAR_RATE.validate(rate))
        t = self.tangent(direction)
        return LinearFlow(gradient=g * np.outer(t, self.unit_normal), origin=self.point)

    def slip(self, flow: Any, length: float = 1.0) -> float:
        """How far ``flow`` is from no-slip on this wall: its largest speed on a 3 x 3 grid of
        wall points of spacing ``length`` around ``p``, over its largest speed on the same grid
        lifted by ``length`` into the fluid (0 for a flow that vanishes on the wall; also 0 for
        a flow that vanishes on both grids). The uniform, linear and Poiseuille flows are
        polynomials of degree <= 2, so vanishing on the grid means vanishing on the whole
        plane. A :class:`~fiberrs.flow.CallableFlow` is not checked (0)."""
        if flow is None or isinstance(flow, CallableFlow):
            return 0.0
        n = self.unit_normal
        e1 = np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        s = np.array([-1.0, 0.0, 1.0]) * float(length)
        grid = np.array([self.point_array + a * e1 + b * e2 for a in s for b in s])
        on = float(np.max(np.linalg.norm(flow.velocity_at(grid), axis=1)))
        off = float(np.max(np.linalg.norm(flow.velocity_at(grid + float(length) * n), axis=1)))
        scale = max(on, off)
        return 0.0 if scale == 0.0 else on / scale

    def warn_if_slip(self, flow: Any, length: float = 1.0, stacklevel: int = 3) -> None:
        """A :class:`WallSlipWarning` (a ``UserWarning``) when ``flow`` does not vanish on the
        wall (:meth:`slip` above :data:`SLIP_TOL`): allowed, but not no-slip."""
        slip = self.slip(flow, length)
        if slip > SLIP_TOL:
            warnings.warn(
                f"flow: {type(flow).__name__} does not vanish on the wall (it violates no-slip "
                f"there: its speed on the wall is {slip:.3g} of its speed {length:g} above it); "
                "Wall.shear(rate, direction) gives the shear flow that satisfies no-slip",
                WallSlipWarning,
                stacklevel=stacklevel,
            )

    # --- checks -------------------------------------------------------------------------------
    def check_fibers(self, fibers: Sequence[ArrayLike], key: str = "wall") -> None:
        """Refuse fiber beads whose centres are on or below the wall (``ConfigError`` naming
        ``key``, the fiber, the bead and its height). ``fibers``: one ``(N_F, 3)`` array per
        fiber."""
        for i, pos in enumerate(fibers):
            h = self.height(pos)
            if np.any(h <= 0.0):
                k = int(np.argmin(h))
                raise ConfigError(
                    record(
                        key,
                        f"fiber {i} bead {k} is at height {h[k]:g} from the wall (point "
                        f"{list(self.point)}, normal {list(self.normal)}); every fiber bead "
                        "centre must lie above the wall (height > 0)",
                    )
                )

    def obstacle_keep(
        self, positions: ArrayLike, policy: str = "refuse", key: str = "wall"
    ) -> NDArray[np.bool_]:
        """Which obstacle beads ``(N_O, 3)`` stay: those with centres above the wall. Beads on
        or below it are refused (``policy = "refuse"``: ``ConfigError`` naming ``key`` with
        their count and the lowest height) or dropped (``"drop"``: the mask leaves them out)."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        h = self.height(pos)
        keep = h > 0.0
        if policy == "refuse" and not np.all(keep):
            raise ConfigError(
                record(
                    key,
                    f"{int(np.sum(~keep))} of {pos.shape[0]} obstacle beads have centres on or "
                    f"below the wall (lowest height {float(np.min(h)):g}); move the wall or the "
                    'obstacle, or set obstacle_below_wall = "drop" to remove them',
                )
            )
        return keep


# Value equality and hashing (the fields are tuples of floats): two walls through the same point
# with the same normal are the same wall (case comparisons, sweep grids).


def as_wall(value: Any) -> Any:
    """A :class:`Wall` from a ``Wall``, a mapping of its keywords, or ``None`` (``None``).
    A list or tuple of walls is refused: one wall at a time (``ConfigError`` naming ``wall``)."""
    if value is None or isinstance(value, Wall):
        return value
    if isinstance(value, Mapping):
        return Wall(**dict(value))
    if isinstance(value, (list, tuple)) and len(value) > 1:
        raise ConfigError(
            record(
                "wall",
                f"one wall at a time (two-wall channels are not supported), got {len(value)}",
            )
        )
    raise ConfigError(
        record(
            "wall",
            "must be a fiberrs.Wall (or a {point, normal} table) or None",
            type(value).__name__,
        )
    )
