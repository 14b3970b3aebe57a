"""Helpers shared by several test modules (imported as ``support``, like ``cases``).

- :class:`FakeResult`: a stand-in for :class:`fiberrs.Result` with exact, hand-made frames;
- :func:`cli`: ``fiberrs ARGS`` in a subprocess;
- :data:`STOP_DRIVER` and :func:`stopped_run`: a real CLI run that signals itself at a chosen
  point of its life (after frame ``k`` is written, ...), so that kill and interrupt tests do
  not depend on how fast the machine is.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from fiberrs import _core

#: The limit on a test's subprocess, in seconds: a guard against a hung process only, far above
#: what any of them takes on a loaded machine, so that no outcome depends on the machine's speed.
HANG_TIMEOUT = 1800.0

#: repulsion strength of :class:`FakeResult`'s system, in units of the fiber weight F^G
#: (SPEC §3.1, A4)
F_R = 4.0


@dataclass
class FakeResult:
    """Stand-in for fiberrs' Result (the attributes of ``analysis.ResultLike``) with exact
    frames: ``positions`` of shape ``(n_frames, n_beads, 3)`` at ``times``, the obstacle beads,
    and the Rust system of these beads for the contact queries and forces."""

    times: np.ndarray
    positions: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_radii: np.ndarray
    fiber_radius: float
    v_perp: float = 0.36
    cutoff_factor: float = 1.1
    fiber_offsets: list[int] | None = None  # None: one fiber
    fiber_radii: np.ndarray | None = None  # per bead; None: fiber_radius everywhere
    case: Any = None  # the scene's fibers, for the rigid speed of fibers after the first
    status: str = "completed"
    repulsion_strength: float = F_R

    @property
    def n_frames(self) -> int:
        return int(self.times.shape[0])

    @cached_property
    def system(self) -> _core.System:
        """The Rust system of these fibers and obstacle beads (fiber-obstacle repulsion only,
        ``repulsion_strength`` in ``F^G``), as ``fiberrs.Result.system`` is."""
        n = self.positions.shape[1]
        offsets = self.fiber_offsets or [0, n]
        sizes = np.diff(offsets).tolist()
        radii = self.fiber_radii if self.fiber_radii is not None else np.full(n, self.fiber_radius)
        obs = np.asarray(self.obstacle_positions, dtype=float).reshape(-1, 3)
        return _core.System(
            fiber_n_beads=sizes,
            fiber_radius=[float(radii[o]) for o in offsets[:-1]],
            bending_modulus=[1.0] * len(sizes),
            stretching_modulus=[1.0] * len(sizes),
            bead_force=[[0.0, -1.0 / m, 0.0] for m in sizes],
            obstacle_positions=obs if obs.shape[0] else None,
            obstacle_radii=self.obstacle_radii if obs.shape[0] else None,
            repulsion_strength=self.repulsion_strength,
            cutoff_factor=self.cutoff_factor,
            fiber_fiber_repulsion=False,
        )

    def forces(self, k: int) -> dict[str, np.ndarray]:
        """The Rust force breakdown at frame ``k``, as ``fiberrs.Result.forces`` gives it."""
        return dict(self.system.forces(self.positions[k]))


def cli(
    *args: str | Path, env: dict[str, str], cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """``fiberrs ARGS`` (``python -m fiberrs.cli``) in a subprocess, its output captured."""
    return subprocess.run(
        [sys.executable, "-m", "fiberrs.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=HANG_TIMEOUT,
    )


#: ``python -c STOP_DRIVER MOMENT K SIGNAL CLI-ARGS...`` runs ``fiberrs CLI-ARGS`` (the
#: installed package's own CLI code) with :class:`fiberrs.io.RunWriter` patched so that the
#: process sends itself ``SIGNAL`` at ``MOMENT``:
#:
#: - ``setup``: as the run file is about to be created (the case is set up);
#: - ``header``: once the run file exists with its header and no frame of this segment;
#: - ``frame``: right after the ``K``-th frame of the file is written and flushed;
#: - ``closing``: as the file is about to be closed (every frame written);
#: - ``compacting``: as the closed file's compacted copy is about to replace it (``os.replace``
#:   of ``*.compact``: the final file is not in place yet).
#:
#: ``signal.raise_signal`` delivers the signal to the calling thread before it returns, so the
#: moment is exact: SIGKILL ends the process there; SIGINT/SIGTERM reach fiberrs' handler there
#: (which defers them to the end of the frame being written).
STOP_DRIVER = """
import os
import signal
import sys

from fiberrs.cli import main
from fiberrs.io import RunWriter

moment, k, sig = sys.argv[1], int(sys.argv[2]), getattr(signal, sys.argv[3])
init, append, close = RunWriter.__init__, RunWriter.append, RunWriter.close
replace = os.replace


def patched_init(self, *args, **kwargs):
    if moment == "setup":
        signal.raise_signal(sig)
    init(self, *args, **kwargs)
    if moment == "header":
        signal.raise_signal(sig)


def patched_append(self, *args, **kwargs):
    append(self, *args, **kwargs)
    if moment == "frame" and self.n_frames == k:
        signal.raise_signal(sig)


def patched_close(self, *args, **kwargs):
    if moment == "closing":
        signal.raise_signal(sig)
    return close(self, *args, **kwargs)


def patched_replace(src, dst):
    if moment == "compacting" and str(src).endswith(".compact"):
        signal.raise_signal(sig)
    replace(src, dst)


RunWriter.__init__, RunWriter.append, RunWriter.close = patched_init, patched_append, patched_close
os.replace = patched_replace
main(sys.argv[4:])
"""


def stopped_run(
    case: Path,
    out: Path,
    env: dict[str, str],
    *,
    moment: str,
    k: int = 0,
    sig: str = "SIGKILL",
) -> subprocess.CompletedProcess[str]:
    """``fiberrs run CASE -o OUT`` in a subprocess that sends itself ``sig`` at ``moment``
    (see :data:`STOP_DRIVER`); returns the finished process (SIGKILL: return code -9)."""
    assert moment in ("setup", "header", "frame", "closing", "compacting"), moment
    return subprocess.run(
        [sys.executable, "-c", STOP_DRIVER, moment, str(k), sig]
        + ["run", str(case), "-o", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=HANG_TIMEOUT,
    )
