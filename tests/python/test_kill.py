"""SIGKILL at random moments of a CLI run (``python -m fiberrs.cli run CASE.toml -o OUT.h5``).

Each time: the file (if the run got far enough to create it) opens, holds only complete frames
at the planned times, and ``--resume`` completes it to the same final state as an uninterrupted
run, to the solver tolerance. The moments are drawn from a seeded generator over the whole life
of the process (start-up, header, integration, closing), so the test is reproducible.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fiberrs.io import load

CASE = """
[fiber]
n_beads = 48
Be = 100.0
Dx_over_L = 0.05
Dy_over_L = 3.0
initial_shape = "straight"
[obstacle]
xi = 1.0
alpha = 2.0
ds_over_C = 0.01
[run]
t_end = 30.0
n_frames = 151
"""
N_FRAMES, T_END = 151, 30.0
#: the solver tolerance on positions (rtol 1e-6 over O(1) lengths, accumulated over the run)
ATOL = 1e-4


def cli(*args: str | Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "fiberrs.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str], Path, float]:
    """The case file, environment, an uninterrupted reference run and its wall time."""
    folder = tmp_path_factory.mktemp("kill")
    env = dict(os.environ)
    env["FIBERRS_CACHE_DIR"] = str(folder / "cache")
    case = folder / "case.toml"
    case.write_text(CASE)
    ref = folder / "reference.h5"
    t0 = time.monotonic()
    proc = cli("run", case, "-o", ref, env=env)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stderr
    return case, env, ref, wall


def frames_in(path: Path) -> int:
    import h5py

    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            return int(f["particles/fiber/position/time"].shape[0])
    except (OSError, KeyError):
        return 0


def kill_moments() -> list[tuple[str, float | None, int]]:
    """(id, seconds after start, frames to wait for) of each kill, from seeded draws: one
    during start-up, four after a random number of frames (plus up to 50 ms), one once every
    frame is written (the file is being closed)."""
    out: list[tuple[str, float | None, int]] = [("startup", 0.3, 0)]
    for seed in range(1, 5):
        rng = random.Random(seed)
        k = rng.randint(1, N_FRAMES - 1)
        out.append((f"frame{k}", rng.uniform(0.0, 0.05), k))
    out.append(("closing", 0.0, N_FRAMES))
    return out


@pytest.mark.parametrize(
    ("delay", "n_wait"), [m[1:] for m in kill_moments()], ids=[m[0] for m in kill_moments()]
)
def test_sigkill_at_random_moment_then_resume(
    delay: float,
    n_wait: int,
    setup: tuple[Path, dict[str, str], Path, float],
    tmp_path: Path,
) -> None:
    case, env, ref, _wall = setup
    out = tmp_path / "run.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fiberrs.cli", "run", str(case), "-o", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    deadline = time.monotonic() + 120
    while n_wait and frames_in(out) < n_wait and proc.poll() is None:
        assert time.monotonic() < deadline, "the run never wrote its frames"
        time.sleep(0.005)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    full = load(ref)
    if out.exists():
        part = load(out)  # readable after SIGKILL, whatever the moment
        assert part.status in ("running", "completed")
        assert part.n_frames <= N_FRAMES
        np.testing.assert_array_equal(part.times, full.times[: part.n_frames])
        assert np.all(np.isfinite(part.positions))
        # frames before the kill are those of the uninterrupted run (same steps, same order)
        np.testing.assert_array_equal(part.positions, full.positions[: part.n_frames])
    resumed = cli("run", case, "-o", out, "--resume", env=env)
    assert resumed.returncode == 0, resumed.stderr
    assert f"completed, {N_FRAMES} frames" in resumed.stdout
    back = load(out)
    assert back.status == "completed"
    np.testing.assert_array_equal(back.times, np.linspace(0.0, T_END, N_FRAMES))
    np.testing.assert_allclose(back.positions, full.positions, rtol=0, atol=ATOL)
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "run.h5"]
    assert all(name.startswith(".run.h5.") for name in leftovers), leftovers
