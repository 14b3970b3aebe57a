"""``fiberrs run`` creates its run file before the expensive set-up (the equilibrium shape, the
obstacle factorization): a run killed during its set-up, before its first frame, leaves a file
that ``--resume`` continues to the uninterrupted run. Deterministic: the run kills itself (a
``python -c`` driver makes the Rust system's construction send SIGKILL), no waiting."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fiberrs.io import load, read_run

CASE = """
[fiber]
n_beads = 12
Be = 50.0
Dx_over_L = 0.1
Dy_over_L = 1.0
[obstacle]
xi = 1.0
alpha = 2.0
ds_over_C = 0.05
[run]
t_end = 2.0
n_frames = 5
"""

#: ``python -c KILL_IN_SETUP CLI-ARGS...``: ``fiberrs CLI-ARGS`` with the set-up's
#: construction of the Rust system (``fiberrs.run.simulation.build_system``) replaced by a
#: SIGKILL of the process, after writing to stdout whether the run file existed then.
KILL_IN_SETUP = """
import os
import signal
import sys

import fiberrs.run.simulation as simulation
from fiberrs.cli import main

out = sys.argv[sys.argv.index("-o") + 1]


def killed(*args, **kwargs):
    print("run file before the set-up:", os.path.exists(out), flush=True)
    signal.raise_signal(signal.SIGKILL)


simulation.build_system = killed
main(sys.argv[1:])
"""


def fiberrs_cli(*args: str, driver: str | None = None, env: dict[str, str]):
    code = ["-c", driver] if driver is not None else ["-m", "fiberrs.cli"]
    return subprocess.run(
        [sys.executable, *code, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,  # a hung process only
    )


@pytest.fixture
def env(tmp_path: Path) -> dict[str, str]:
    return {**os.environ, "FIBERRS_CACHE_DIR": str(tmp_path / "cache")}


def test_a_kill_in_the_set_up_leaves_a_file_that_resume_continues(
    tmp_path: Path, env: dict[str, str]
) -> None:
    case = tmp_path / "case.toml"
    case.write_text(CASE)
    full_out, out = tmp_path / "full.h5", tmp_path / "run.h5"
    full = fiberrs_cli("run", str(case), "-o", str(full_out), "--no-progress", env=env)
    assert full.returncode == 0, full.stderr
    killed = fiberrs_cli(
        "run", str(case), "-o", str(out), "--no-progress", driver=KILL_IN_SETUP, env=env
    )
    assert killed.returncode == -9, killed.stderr
    assert "run file before the set-up: True" in killed.stdout
    part = read_run(out)
    assert part.status == "running" and part.n_frames == 0
    assert part.config.canonical() == read_run(full_out).config.canonical()
    assert load(out).n_frames == 0
    info = fiberrs_cli("info", str(out), env=env)
    assert info.returncode == 0 and "running" in info.stdout, info.stderr
    resumed = fiberrs_cli("run", str(case), "-o", str(out), "--resume", "--no-progress", env=env)
    assert resumed.returncode == 0, resumed.stderr
    back, reference = load(out), load(full_out)
    assert back.status == "completed" and back.n_frames == reference.n_frames == 5
    # no frame was written before the kill: the resumed run is a new run of the same case,
    # the same steps from the same start (bit-identical)
    np.testing.assert_array_equal(back.times, reference.times)
    np.testing.assert_array_equal(back.positions, reference.positions)
    np.testing.assert_array_equal(back.obstacle_positions, reference.obstacle_positions)
    assert not read_run(out).provenance.get("resumed_at")


def test_overwrite_keeps_the_old_file_until_the_set_up_has_succeeded(
    tmp_path: Path, env: dict[str, str]
) -> None:
    # A run killed in the set-up of an --overwrite leaves the file it was to replace intact
    # (no data already written is lost); the completed overwrite then replaces it.
    case = tmp_path / "case.toml"
    case.write_text(CASE)
    out = tmp_path / "run.h5"
    first = fiberrs_cli("run", str(case), "-o", str(out), "--no-progress", env=env)
    assert first.returncode == 0, first.stderr
    before = out.read_bytes()
    killed = fiberrs_cli(
        "run",
        str(case),
        "-o",
        str(out),
        "--overwrite",
        "--no-progress",
        driver=KILL_IN_SETUP,
        env=env,
    )
    assert killed.returncode == -9, killed.stderr
    assert out.read_bytes() == before
    assert load(out).status == "completed" and load(out).n_frames == 5
