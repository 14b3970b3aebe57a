"""Kill and resume, once and deterministically: ``fiberrs run CASE -o OUT`` SIGKILLed at a
chosen point of its life, then ``fiberrs run CASE -o OUT --resume``.

The run kills itself (:func:`support.stopped_run`): before its run file is created, once the
header is written, right after frame ``k``, as the file is being closed, or while its compacted
copy replaces it. No moment depends on
the machine's speed. Each time the file (if there is one) opens, holds only complete frames at
the planned times, equal to those of an uninterrupted run, and ``--resume`` completes it to the
uninterrupted run's final state within the integrator's tolerance (and a second ``--resume``
leaves the complete file as it is).
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from fiberrs.io import load, read_run
from support import cli, stopped_run

N_FRAMES, T_END = 151, 30.0
#: the BDF tolerances of the case (the defaults; positions in L)
RTOL, ATOL_SOLVER = 1e-6, 1e-8
CASE = f"""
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
[solver]
integrator = "{{integrator}}"
rtol = {RTOL}
atol = {ATOL_SOLVER}
[run]
t_end = {T_END}
n_frames = {N_FRAMES}
"""
#: A resumed run restarts the integrator from its last frame, so it takes other steps than the
#: uninterrupted one: both hold each step's local error to about rtol |x| (|x| <= 4 L here),
#: and these errors add up over the run's steps. 100 rtol (1e-4 L) bounds the difference.
ATOL = 100 * RTOL

#: (moment, k, integrator) of each kill: k = the frames written when the process dies
KILLS = [
    ("setup", 0, "scipy"),
    ("header", 0, "rust"),
    ("frame", 37, "scipy"),
    ("frame", 96, "rust"),
    ("closing", N_FRAMES, "scipy"),
    ("compacting", N_FRAMES, "rust"),
]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, env: dict[str, str]) -> dict[str, Path]:
    """The case file of each integrator, next to its uninterrupted run (``NAME.h5``)."""
    folder = tmp_path_factory.mktemp("reference")
    cases = {}
    for integrator in ("scipy", "rust"):
        case = folder / f"{integrator}.toml"
        case.write_text(CASE.format(integrator=integrator))
        proc = cli("run", case, "-o", case.with_suffix(".h5"), env=env)
        assert proc.returncode == 0, proc.stderr
        cases[integrator] = case
    return cases


@pytest.mark.parametrize(
    ("moment", "k", "integrator"), KILLS, ids=[f"{m}{k}-{i}" for m, k, i in KILLS]
)
def test_sigkill_then_resume_matches_uninterrupted(
    moment: str,
    k: int,
    integrator: str,
    reference: dict[str, Path],
    env: dict[str, str],
    tmp_path: Path,
) -> None:
    case = reference[integrator]
    full = load(case.with_suffix(".h5"))
    assert full.status == "completed" and full.n_frames == N_FRAMES
    out = tmp_path / "run.h5"
    killed = stopped_run(case, out, env, moment=moment, k=k, sig="SIGKILL")
    assert killed.returncode == -9, killed.stderr
    if moment == "setup":
        # killed before the run file was opened: no file, or one without frames
        assert not out.exists() or load(out).n_frames == 0
    else:
        part = load(out)  # readable after SIGKILL
        assert part.status == "running"
        assert part.n_frames == k
        np.testing.assert_array_equal(part.times, full.times[:k])
        # the frames before the kill are those of the uninterrupted run (same steps)
        np.testing.assert_array_equal(part.positions, full.positions[:k])
        info = cli("info", out, env=env)
        assert info.returncode == 0 and "running" in info.stdout, info.stderr
    resumed = cli("run", case, "-o", out, "--resume", env=env)
    assert resumed.returncode == 0, resumed.stderr
    assert f"completed, {N_FRAMES} frames" in resumed.stdout
    back = load(out)
    assert back.status == "completed"
    with h5py.File(out, "r") as f:  # closed normally, its summary over every frame
        assert f["parameters/run"].attrs["status"] == "completed"
        assert json.loads(f["parameters/run"].attrs["summary_json"])["n_frames"] == N_FRAMES
    np.testing.assert_array_equal(back.times, np.linspace(0.0, T_END, N_FRAMES))
    np.testing.assert_array_equal(back.positions[:k], full.positions[:k])
    np.testing.assert_allclose(back.positions, full.positions, rtol=0, atol=ATOL)
    # the file says it was resumed from its frames (a file without frames: a new run)
    assert bool(read_run(out).provenance.get("resumed_at")) == (k > 0)
    # resuming a complete file does nothing
    again = cli("run", case, "-o", out, "--resume", env=env)
    assert again.returncode == 0, again.stderr
    np.testing.assert_array_equal(load(out).positions, back.positions)
    # nothing left behind but the run file (and temporary files of the killed process)
    leftovers = [p.name for p in tmp_path.iterdir() if p.name != "run.h5"]
    assert all(name.startswith(".run.h5.") for name in leftovers), leftovers
