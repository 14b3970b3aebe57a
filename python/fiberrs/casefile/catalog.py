"""Named cases: the paper's validation events, its parametric-study setup and the cases of its
figures, written once. Templates (``fiberrs init --case NAME``), examples, tests and benchmarks
read them from here.

``case(name, **changes)`` gives the :class:`~fiberrs.Case`, ``case_file(name)`` the whole
:class:`~fiberrs.schema.CaseFile` (with its run length and frames), ``NAMES`` the names.
Parameters and their sources: SPEC §7 (Sets I and II), §8.7 (the figures).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..model.case import Case
from ..model.cell import Cell
from ..model.errors import ConfigError, record
from ..model.wall import Wall
from .schema import CaseFile, case_file_from_dict, config_from_objects

__all__ = ["CASES", "NAMES", "NamedCase", "case", "case_file", "paper_n_beads"]

#: The parametric-study setup of the paper (Figs. 3-7): released 5 L above the obstacle,
#: D_x = 0.05 L (A-list choice), one slice of ds/C = 0.01 beads of radius 2a.
PAPER_STUDY: dict[str, Any] = {"alpha": 2.0, "ds_over_C": 0.01, "Dx_over_L": 0.05, "Dy_over_L": 5.0}


def paper_n_beads(xi: float) -> int:
    """``N_F = round(200 xi / pi)``: the fiber resolution the paper ties to ``xi`` (Figs. 5-8,
    obstacle perimeter about 100 fiber radii at every ``xi``)."""
    return int(round(200.0 * xi / math.pi))


@dataclass(frozen=True)
class NamedCase:
    """A named case: ``description`` (one line), ``t_end`` and ``n_frames`` of its run, and
    either ``params`` (``Case`` keywords) or ``scene`` (a function returning the case-file dict
    of a hand-built scene)."""

    name: str
    summary: str
    description: str
    t_end: float
    n_frames: int
    params: dict[str, Any] = field(default_factory=dict)
    scene: Callable[[], dict[str, Any]] | None = None

    def case(self, **changes: Any) -> Case:
        """The :class:`~fiberrs.Case` (``ConfigError`` for a scene entry)."""
        if self.scene is not None:
            raise ConfigError(record("case", f"{self.name!r} is a hand-built scene, not a Case"))
        return Case(**{**self.params, **changes})

    def case_file(self) -> CaseFile:
        """The whole case file (run length and frames included)."""
        if self.scene is not None:
            data = self.scene()
            data.setdefault("meta", {}).update(name=self.name, description=self.description)
            data["run"] = {"t_end": self.t_end, "n_frames": self.n_frames}
            return case_file_from_dict(data)
        return config_from_objects(
            self.case(),
            t_end=self.t_end,
            n_frames=self.n_frames,
            name=self.name,
            description=self.description,
        )


def _lattice_scene() -> dict[str, Any]:
    return {
        "scene": {},
        "fibers": [
            {"n_beads": 32, "length": 1.0, "Be": 1000.0, "weight": 1.0, "center": [0.05, 3.0]},
            {"n_beads": 32, "length": 1.0, "Be": 200.0, "weight": 1.0, "center": [0.05, 5.0]},
        ],
        "obstacles": [
            {"type": "lattice", "width": 0.5, "bead_radius": 2.0 / 64, "ds_over_C": 0.02}
        ],
    }


def _contour_scene() -> dict[str, Any]:
    return {
        "scene": {},
        "fibers": [
            {"n_beads": 32, "length": 1.0, "Be": 100.0, "weight": 1.0, "center": [0.1, 1.5]}
        ],
        "obstacles": [
            {
                "type": "contour",
                "points": [[-0.25, -0.25], [-0.25, 0.25], [0.25, 0.25], [0.25, -0.25]],
                "bead_radius": 2.0 / 64,
            }
        ],
    }


#: The paper's Set I (SPEC §7): the fiber, the circular obstacle and the release point.
SET1: dict[str, Any] = {
    "n_beads": 75,
    "Be": 200.0,
    "xi": 7.71,
    "alpha": 0.61,
    "ds_over_C": 0.02,
    "K": 0.0,
    "Dx_over_L": 0.25,
    "Dy_over_L": 1.75,
}

#: A fiber above the post of a DLD cell (SPEC §12.1; examples/dld_periodic.py): spacing
#: lambda = 2.5 L, row shift 0.1, a post of width 0.4 lambda and 3 rings spanning the cell's
#: depth (an infinitely deep post), released straight at (0.25 lambda, 0.5 lambda).
DLD_CELL: dict[str, Any] = {
    "n_beads": 16,
    "Be": 100.0,
    "xi": 1.0,
    "n_rings": 3,
    "Dx_over_L": 0.625,
    "Dy_over_L": 1.25,
    "initial_shape": "straight",
}
DLD_CELL["cell"] = Cell.dld(spacing=2.5, row_shift=0.1, depth=Case(**DLD_CELL).post_depth)
DLD_CELL["ewald_tolerance"] = 1e-6

_ENTRIES = [
    NamedCase(
        "set1-gliding",
        "paper Set I: gliding event on a circle (Fig. 2a,c), ~2 s",
        "Paper Set I (Fig. 2a,c): a fiber glides around a circular obstacle and leaves it",
        12.0,
        121,
        SET1,
    ),
    NamedCase(
        "set1-floor",
        "Set I fiber (no obstacle) settling onto a floor 2 L below (SPEC §11.2), ~1 s",
        "The Set I fiber settles onto a no-slip floor 2 L below its midpoint and comes to rest",
        20.0,
        201,
        {
            **SET1,
            "with_obstacle": False,
            "Dx_over_L": 0.0,
            "Dy_over_L": 0.0,
            "wall": Wall(point=(0.0, -2.0, 0.0), normal=(0.0, 1.0, 0.0)),
        },
    ),
    NamedCase(
        "set1-full-depth",
        "Set I at the experiment's obstacle depth D_O/L = 4 (569 rings, iterative, K = 31)",
        "Paper Set I with the obstacle 569 rings (28,450 beads) deep (SPEC §11.3): iterative "
        "solver, the fiber's response from the central 31 rings",
        12.0,
        121,
        {
            **SET1,
            "n_rings": 569,
            "obstacle_solver": "iterative",
            "constraint_rings": 31,
        },
    ),
    NamedCase(
        "set2-trapping",
        "paper Set II: asymmetric trapping on a circle (Fig. 2b,d)",
        "Paper Set II (Fig. 2b,d): a fiber wraps around a circular obstacle and stays trapped",
        15.0,
        151,
        {
            "n_beads": 91,
            "Be": 210.0,
            "xi": 9.35,
            "alpha": 0.61,
            "ds_over_C": 0.02,
            "K": 0.0,
            "Dx_over_L": 0.03,
            "Dy_over_L": 1.45,
        },
    ),
    NamedCase(
        "paper-like",
        "the parametric-study setup (Figs. 3-6): Be = 100, xi = 1, K = 0, D_y = 5 L",
        "Parametric-study setup of the paper (Figs. 3-6): released 5 L above the obstacle",
        60.0,
        201,
        {"n_beads": 64, "Be": 100.0, "xi": 1.0, "K": 0.0, **PAPER_STUDY},
    ),
    NamedCase(
        "fig3b-tilt",
        "Fig. 3b: tilt and lateral shift against Li et al. (Be = 10, xi = 2, K = 0.6)",
        "Fig. 3b: a fiber of N_F = 127 tilts past a K = 0.6 obstacle (Be = 10, xi = 2)",
        700.0,
        2801,
        {"n_beads": 127, "Be": 10.0, "xi": 2.0, "K": 0.6, **PAPER_STUDY},
    ),
    NamedCase(
        "fig6-trapping",
        "Fig. 6 base case: xi = 2 (N_F = 127), one slice of 100 beads; sweep K, Be, D_x",
        "Fig. 6 base case: N_F = 127, xi = 2; the figure sweeps K, Be and D_x",
        40.0,
        161,
        {"n_beads": 127, "Be": 10.0, "xi": 2.0, "K": 0.0, **PAPER_STUDY},
    ),
    NamedCase(
        "fig7-friction",
        "Fig. 7: a fiber on the K = -0.6 obstacle (concave top), Be = 10, xi = 1",
        "Fig. 7: friction on the concave K = -0.6 obstacle (Be = 10, xi = 1)",
        80.0,
        401,
        {"n_beads": paper_n_beads(1.0), "Be": 10.0, "xi": 1.0, "K": -0.6, **PAPER_STUDY},
    ),
    NamedCase(
        "dld-cell",
        "periodic DLD cell (SPEC §12): a fiber through a post array, spacing 2.5 L, row shift 0.1",
        "A fiber (Be = 100) settles through a DLD array of infinitely deep posts: one post per "
        "periodic cell, spacing 2.5 L, row shift 0.1",
        20.0,
        81,
        DLD_CELL,
    ),
    NamedCase(
        "sorting-lattice",
        "hand-built scene: two fibers in the Fig. 8 sorting cell",
        "Two fibers (Be = 1000 and 200) through the Fig. 8 sorting cell, xi = 2",
        40.0,
        201,
        scene=_lattice_scene,
    ),
    NamedCase(
        "custom-contour",
        "hand-built scene: a fiber on a polygonal obstacle",
        "A fiber settling onto a square obstacle given as a polygon",
        20.0,
        201,
        scene=_contour_scene,
    ),
]

#: Name -> :class:`NamedCase`.
CASES: dict[str, NamedCase] = {e.name: e for e in _ENTRIES}
#: The names, in order.
NAMES: tuple[str, ...] = tuple(CASES)


def _get(name: str) -> NamedCase:
    if name not in CASES:
        raise ConfigError(
            record("case", f"unknown named case; choose one of {', '.join(NAMES)}", name)
        )
    return CASES[name]


def case(name: str, **changes: Any) -> Case:
    """The :class:`~fiberrs.Case` of a named case, with some parameters changed."""
    return _get(name).case(**changes)


def case_file(name: str) -> CaseFile:
    """The :class:`~fiberrs.schema.CaseFile` of a named case or scene."""
    return _get(name).case_file()
