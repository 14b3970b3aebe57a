"""Parameter sweeps (:mod:`fiberrs.sweep`): grids, the store, local dask clusters, kills and
resumption, failures, tables, xarray and the plot helpers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import fiberrs
import numpy as np
import pytest
from fiberrs.sweep import (
    TIMING_COLUMNS,
    SweepResult,
    expand_grid,
    load_sweep,
    load_sweep_toml,
    sweep,
)
from support import HANG_TIMEOUT

pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("xarray")

ROOT = Path(__file__).resolve().parents[2]
#: ~0.1-0.3 s per run.
QUICK = fiberrs.Case(
    n_beads=16, Be=50, xi=2, alpha=2, ds_over_C=0.05, Dy_over_L=1.2, initial_shape="straight"
)
QUICK_GRID = {"Be": [20.0, 50.0], "Dx_over_L": [0.0, 0.1, 0.3, 0.6]}
#: ~0.8 s per run, 161 frames: a sweep killed in its third run (test_kill_mid_sweep_then_resume).
SLOWER = fiberrs.Case(
    n_beads=40, Be=100, xi=1, alpha=2, ds_over_C=0.01, Dy_over_L=4.0, initial_shape="straight"
)
SLOWER_GRID = {"Be": [50.0, 100.0], "Dx_over_L": [0.1, 0.15, 0.2, 0.3]}
SLOWER_RUN = {"t_end": 40.0, "n_frames": 161}


@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    """A two-worker local dask cluster shared by the tests of this module."""
    from fiberrs.engines import local_cluster

    cluster, cl = local_cluster(2)
    try:
        yield cl
    finally:
        cl.close()
        cluster.close()


def comparable(table: pd.DataFrame) -> pd.DataFrame:
    """The table without the columns that change from one execution to the next."""
    return table.drop(columns=[c for c in TIMING_COLUMNS if c in table]).reset_index(drop=True)


def assert_tables_equal(a: pd.DataFrame, b: pd.DataFrame, rtol: float = 0.0) -> None:
    a, b = comparable(a), comparable(b)
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f" or y.dtype.kind == "f":
            np.testing.assert_allclose(
                x.astype(float), y.astype(float), rtol=rtol, atol=rtol * 1e-2, err_msg=col
            )
        else:
            assert list(x) == list(y), col


def records(store: Path) -> dict[str, dict[str, Any]]:
    out = {}
    for d in (store / "runs").iterdir():
        f = d / "summary.json"
        if f.exists():
            out[d.name] = json.loads(f.read_text())
    return out


def attempts(store: Path, rid: str) -> int:
    f = store / "runs" / rid / "attempts.log"
    return len(f.read_text().splitlines()) if f.exists() else 0


# ----------------------------------------------------------------------------------------------
# grids and sweep files (no runs)
# ----------------------------------------------------------------------------------------------


def test_expand_grid_product_and_points() -> None:
    axes, points = expand_grid({"Be": [10, 100], "K": np.array([-0.3, 0.0, 0.3])})
    assert axes == {"Be": [10, 100], "K": [-0.3, 0.0, 0.3]}
    assert len(points) == 6 and points[0] == {"Be": 10, "K": -0.3} and points[1]["K"] == 0.0
    assert type(points[1]["K"]) is float  # numpy scalars made plain
    axes, points = expand_grid([{"Be": 10}, {"Be": 20, "K": 0.5}])
    assert axes is None and points[1] == {"Be": 20, "K": 0.5}
    axes, _ = expand_grid({"Dx_over_L": {"start": 0.0, "stop": 0.5, "num": 6}})
    assert axes == {"Dx_over_L": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]}
    with pytest.raises(ValueError, match="grid.Bee: not a Case keyword"):
        expand_grid({"Bee": [1.0]})
    with pytest.raises(ValueError, match=r"points\[1\].foo"):
        expand_grid([{"Be": 1.0}, {"foo": 2}])


def test_invalid_point_is_rejected_before_running(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"grid point 1 \{'K': 1.5\}: K: must be in \(-1, 1\)"):
        sweep(QUICK, {"K": [0.0, 1.5]}, tmp_path / "s", t_end=5.0, executor="serial")
    assert not (tmp_path / "s" / "runs").exists() or not any((tmp_path / "s" / "runs").iterdir())
    with pytest.raises(ValueError, match="t_end"):
        sweep(QUICK, {"K": [0.0]}, tmp_path / "s", executor="serial")


def test_run_ids_hash_the_canonical_case(tmp_path: Path) -> None:
    from fiberrs.sweep import SweepSpec
    from fiberrs.sweep_spec import base_config

    base = base_config(QUICK, 5.0, 11, None, None, None, None, None, "")
    _, a = SweepSpec(base, {"Be": [50, 50.0, 60.0]}).runs()
    assert a[0].run_id == a[1].run_id != a[2].run_id  # 50 and 50.0 are the same case
    other = base_config(QUICK, 6.0, 11, None, None, None, None, None, "named")
    _, b = SweepSpec(other, {"Be": [50.0]}).runs()
    assert b[0].run_id != a[0].run_id  # the run settings are part of the hash, the name is not
    _, c = SweepSpec(base.model_copy(), {"Be": [50.0]}, name="x").runs()
    assert c[0].run_id == a[0].run_id


def test_sweep_toml(tmp_path: Path) -> None:
    spec = load_sweep_toml(ROOT / "examples" / "sweep_small.toml")
    axes, runs = spec.runs()
    assert axes == {"Be": [20.0, 50.0], "Dx_over_L": [0.0, 0.1, 0.2, 0.3, 0.4]}
    assert len(runs) == 10 and runs[0].config.run.t_end == 10.0
    assert runs[3].case.Dx_over_L == 0.3 and runs[3].case.n_beads == 16
    from fiberrs.config import ConfigError

    bad = tmp_path / "bad.toml"
    text = (ROOT / "examples" / "sweep_small.toml").read_text()
    bad.write_text(text.replace("\n[grid]", "\n[gird]"))
    with pytest.raises(ConfigError, match=r"\[grid\]"):
        load_sweep_toml(bad)
    bad.write_text(text.replace("Be = [20.0, 50.0]", "Be = [20.0, -5.0]"))
    with pytest.raises(ConfigError, match="Be: must be > 0"):
        load_sweep_toml(bad)
    pts = tmp_path / "points.toml"
    head = text.split("\n[grid]")[0] + "\n"
    pts.write_text(head + "[[points]]\nBe = 20.0\n\n[[points]]\nBe = 30.0\nK = 0.2\n")
    axes, runs = load_sweep_toml(pts).runs()
    assert axes is None and [r.case.K for r in runs] == [0.0, 0.2]


_INJECTED_BUG = """
import sys
import fiberrs.run_store
from fiberrs.cli import main

def broken(*args, **kwargs):
    raise ValueError("injected bug")

fiberrs.run_store.pending_runs = broken
main(sys.argv[1:])
"""


def _cli(*args: str | Path, code: str | None = None) -> subprocess.CompletedProcess[str]:
    """``fiberrs ARGS`` in a subprocess (or ``python -c code ARGS``)."""
    head = ["-c", code] if code is not None else ["-m", "fiberrs"]
    return subprocess.run(
        [sys.executable, *head, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=HANG_TIMEOUT,
    )


def _one_error_line(proc: subprocess.CompletedProcess[str], *words: str) -> None:
    """Input error: exit status 2, no traceback, one ``error:`` line holding ``words``."""
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and all(w in lines[0] for w in words), proc.stderr


def test_cli_sweep_input_errors_are_one_line_bugs_show_a_traceback(tmp_path: Path) -> None:
    """`fiberrs sweep` follows the rest of the CLI: bad input (a grid value out of range, a file
    that is not UTF-8, a scheduler address dask cannot parse, a missing file) is one ``error:``
    line with exit status 2; a ValueError raised inside the sweep machinery is a bug: Python's
    traceback, exit status 1, not ``error: ...``."""
    text = (ROOT / "examples" / "sweep_small.toml").read_text()
    store = tmp_path / "store"
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("Be = [20.0, 50.0]", "Be = [20.0, -5.0]"))
    _one_error_line(
        _cli("sweep", bad, "--store", store), "grid point 5", "Be: must be > 0, got -5.0"
    )
    bad.write_bytes(b"\xff\xfe[fiber]\n")
    _one_error_line(_cli("sweep", bad, "--store", store), "cannot read the sweep file")
    _one_error_line(_cli("sweep", tmp_path / "none.toml", "--store", store), "none.toml")
    good = tmp_path / "good.toml"
    good.write_text(text)
    proc = _cli("sweep", good, "--store", store, "--scheduler", "nonsense", "--no-progress")
    _one_error_line(proc, "executor: must be a dask scheduler address", '"nonsense"')
    bug = _cli("sweep", good, "--store", store, "--no-progress", code=_INJECTED_BUG)
    assert bug.returncode == 1, bug.stderr
    assert "Traceback (most recent call last)" in bug.stderr
    assert bug.stderr.rstrip().endswith("ValueError: injected bug")
    assert "error: injected bug" not in bug.stderr


def test_import_fiberrs_stays_light() -> None:
    code = (
        "import sys, fiberrs; assert callable(fiberrs.sweep), fiberrs.sweep; "
        "heavy = [m for m in ('dask', 'distributed', 'pandas', 'xarray', 'pyarrow', "
        "'matplotlib', 'h5py') if m in sys.modules]; assert not heavy, heavy"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# ----------------------------------------------------------------------------------------------
# running sweeps
# ----------------------------------------------------------------------------------------------


def test_local_dask_sweep_table(tmp_path: Path) -> None:
    """The default engine (a local dask cluster, 2 workers) gives the same table as running
    the cases one by one in this process, and a second call runs nothing."""
    store = tmp_path / "dask"
    res = sweep(QUICK, QUICK_GRID, store, t_end=10.0, n_frames=41, workers=2)
    assert isinstance(res, SweepResult) and len(res.table) == 8
    t = res.table
    assert list(t["status"]) == ["completed"] * 8
    assert list(t["Be"]) == [20.0] * 4 + [50.0] * 4
    assert list(t["Dx_over_L"]) == [0.0, 0.1, 0.3, 0.6] * 2
    assert set(t["outcome"]) <= {"glided", "undecided", "trapped", "no_contact"}
    assert (t.loc[t["Dx_over_L"] == 0.3, "outcome"] == "glided").all()
    assert (t.loc[t["Dx_over_L"] == 0.3, "shift_delta_x"] > 0.1).all()
    assert (t["wall_time"] > 0).all() and (t["elapsed"] >= t["wall_time"]).all()
    assert (t["attempts"] == 1).all()
    for col in ("shift_theta0", "residence_time", "friction_abs_max", "run_id", "n_beads"):
        assert col in t
    # the reference: each run in this process
    ref = sweep(QUICK, QUICK_GRID, tmp_path / "serial", t_end=10.0, n_frames=41, executor="serial")
    assert_tables_equal(res.table, ref.table)
    # one directory per run with its case, trajectory and summary
    rid = t["run_id"].iloc[2]
    run_dir = store / "runs" / rid
    assert {p.name for p in run_dir.iterdir()} >= {"case.toml", "run.h5", "summary.json"}
    r = res.load(2)
    assert r.status == "completed" and r.n_frames == 41
    from fiberrs.config import load_case_toml

    assert load_case_toml(run_dir / "case.toml").case_parameters()["Dx_over_L"] == 0.3
    # Parquet table and xarray
    back = pd.read_parquet(store / "table.parquet")
    assert_tables_equal(back, res.table)
    ds = res.to_xarray()
    assert dict(ds.sizes) == {"Be": 2, "Dx_over_L": 4}
    assert float(ds["shift_delta_x"].sel(Be=50.0, Dx_over_L=0.3)) == pytest.approx(
        float(t["shift_delta_x"].iloc[6])
    )
    assert_tables_equal(load_sweep(store).table, res.table)
    # again: everything is skipped, nothing recomputed
    mtimes = {p: p.stat().st_mtime_ns for p in store.glob("runs/*/*")}
    again = sweep(QUICK, QUICK_GRID, store, t_end=10.0, n_frames=41, workers=2)
    assert again.n_skipped == 8
    assert {p: p.stat().st_mtime_ns for p in store.glob("runs/*/*")} == mtimes
    assert_tables_equal(again.table, res.table)


def test_failed_runs_are_recorded_and_rerun_on_request(tmp_path: Path) -> None:
    """A run that fails numerically (no repulsion: the fiber falls into the obstacle) and one
    whose geometry is invalid (the fiber starts inside the obstacle) are recorded as failed;
    the others complete; a second sweep leaves them alone unless rerun_failed=True."""
    points = [
        {"Dx_over_L": 0.0, "repulsion_ratio": 0.0},
        {"Dx_over_L": 0.3},
        {"Dx_over_L": 0.0, "Dy_over_L": 0.0},
        {"Dx_over_L": 0.6},
    ]
    store = tmp_path / "s"
    res = sweep(QUICK, points, store, t_end=8.0, n_frames=41, executor="serial")
    t = res.table
    assert list(t["status"]) == ["failed", "completed", "failed", "completed"]
    assert "beads penetrated" in t["message"].iloc[0]
    assert "ConfigError" in t["message"].iloc[2] and "overlap" in t["message"].iloc[2]
    assert res.counts == {"failed": 2, "completed": 2}
    assert len(res.failed) == 2
    rids = list(t["run_id"])
    res2 = sweep(QUICK, points, store, t_end=8.0, n_frames=41, executor="serial")
    assert res2.n_skipped == 4 and [attempts(store, r) for r in rids] == [1, 1, 1, 1]
    assert_tables_equal(res2.table, t)
    res3 = sweep(QUICK, points, store, t_end=8.0, n_frames=41, executor="serial", rerun_failed=True)
    assert [attempts(store, r) for r in rids] == [2, 1, 2, 1]
    assert list(res3.table["status"]) == list(t["status"])
    # explicit points: to_xarray spans the keywords the points set
    ds = res.to_xarray()
    assert set(ds.sizes) == {"Dx_over_L", "repulsion_ratio", "Dy_over_L"}


def test_run_cases_of_cases_scenes_and_case_files(tmp_path: Path) -> None:
    """run_cases runs a list of complete cases (differing in resolution, a scene, a case file
    with its own rtol) into a store, one labelled row each; a scene built from a Case is the
    same run as the Case (the same numbers); results() gives every trajectory in row order."""
    from fiberrs.config import config_from_objects
    from fiberrs.sweep import run_cases

    case = QUICK.replace(Dx_over_L=0.3)
    scene = case.scene(fiberrs.Simulation(case).initial_positions)
    own_rtol = config_from_objects(case, t_end=10.0, n_frames=41, rtol=1e-5)
    cases = [case, case.replace(n_beads=20), scene, own_rtol]
    labels = ["case", "N20", "scene", "rtol"]
    res = run_cases(cases, tmp_path / "s", 10.0, 41, labels=labels, executor="serial")
    t = res.table
    assert list(t["label"]) == labels and list(t["status"]) == ["completed"] * 4
    assert list(t["n_beads"].iloc[[0, 1, 3]]) == [16, 20, 16] and t["n_fibers"].iloc[2] == 1
    assert list(t["rtol"]) == [1e-6, 1e-6, 1e-6, 1e-5] and (t["t_end"] == 10.0).all()
    # the scene is the Case's run (same beads, same ODE): same outcome and shift
    assert t["outcome"].iloc[2] == t["outcome"].iloc[0] == "glided"
    assert t["shift_delta_x"].iloc[2] == pytest.approx(t["shift_delta_x"].iloc[0], rel=1e-12)
    results = res.results()
    assert [r.n_frames for r in results] == [41] * 4
    assert fiberrs.analysis.lateral_shift(results[1]).delta_x == pytest.approx(
        t["shift_delta_x"].iloc[1], rel=1e-12
    )
    assert dict(res.to_xarray().sizes) == {"label": 4}
    again = run_cases(cases, tmp_path / "s", 10.0, 41, labels=labels, executor="serial")
    assert again.n_skipped == 4
    # without labels, the points are the columns that differ between the cases
    plain = run_cases(cases[:2], tmp_path / "s", 10.0, 41, executor="serial")
    assert plain.n_skipped == 2 and dict(plain.to_xarray().sizes) == {"n_beads": 2}
    with pytest.raises(ValueError, match="labels: must be 2 distinct"):
        run_cases(cases[:2], tmp_path / "s", 10.0, labels=["a", "a"], executor="serial")
    with pytest.raises(ValueError, match=r"cases\[0\]: t_end: required"):
        run_cases([case], tmp_path / "s", executor="serial")


def test_concurrent_futures_executor(tmp_path: Path) -> None:
    """Any concurrent.futures.Executor runs a sweep (here threads, for speed)."""
    from concurrent.futures import ThreadPoolExecutor

    grid = {"Dx_over_L": [0.1, 0.3]}
    with ThreadPoolExecutor(2) as ex:
        res = sweep(QUICK, grid, tmp_path / "s", t_end=8.0, n_frames=21, executor=ex)
    assert list(res.table["status"]) == ["completed", "completed"]


UNGUARDED_SCRIPT = """\
import os

import fiberrs

base = fiberrs.Case({case})
res = fiberrs.sweep(base, {{"Dx_over_L": [0.0, 0.3]}}, store="store", t_end=6.0, n_frames=13,
                    workers=2, progress=False)
print("STATUS", ",".join(res.table["status"]), os.getpid())
"""


def _run_script(script: Path) -> subprocess.CompletedProcess[str]:
    """``python SCRIPT`` in the script's folder, its output captured."""
    return subprocess.run(
        [sys.executable, str(script)],
        cwd=script.parent,
        capture_output=True,
        text=True,
        timeout=HANG_TIMEOUT,
    )


def test_unguarded_script_runs_on_the_default_engine(tmp_path: Path) -> None:
    """A script that calls fiberrs.sweep at its top level, without
    `if __name__ == "__main__":`, run as `python script.py`, completes on the default local
    engine: its workers are fresh `dask worker` processes, not multiprocessing children that
    re-run the script (each re-run would print a second "STATUS" line or fail to start)."""
    from cases import FAST

    case = ", ".join(f"{k}={v!r}" for k, v in FAST.items())
    script = tmp_path / "script.py"
    script.write_text(UNGUARDED_SCRIPT.format(case=case))
    proc = _run_script(script)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith("STATUS completed,completed "), lines
    script_pid = int(lines[0].split()[-1])
    worker_pids = {int(r["worker"].rsplit(":", 1)[1]) for r in records(tmp_path / "store").values()}
    assert worker_pids and script_pid not in worker_pids  # ran in worker processes


def test_process_pool_in_an_unguarded_script_says_what_to_do(tmp_path: Path) -> None:
    """executor="processes" starts its workers with multiprocessing's "spawn", which re-imports
    the script: the sweep called again in a worker refuses with the fix (the guard, or the
    default engine), rather than re-running the script's work."""
    from cases import FAST

    case = ", ".join(f"{k}={v!r}" for k, v in FAST.items())
    script = tmp_path / "script.py"
    text = UNGUARDED_SCRIPT.format(case=case).replace(
        "workers=2,", 'workers=1, executor="processes",'
    )
    script.write_text(text)
    proc = _run_script(script)
    assert "fiberrs.sweep: called while a multiprocessing worker re-imports" in proc.stderr
    assert 'if __name__ == "__main__":' in proc.stderr
    assert proc.stdout.count("STATUS") <= 1  # the worker did not run the sweep


#: ``python -c SWEEP_KILL_DRIVER SWEEPFILE STORE K``: the sweep of SWEEPFILE run into STORE in
#: this one process (the serial engine: the runs one after the other, in the grid's order), with
#: :class:`fiberrs.io.RunWriter` patched so that the process SIGKILLs itself right after the
#: third run has written its K-th frame: two runs finished, one killed mid-run, five not begun.
SWEEP_KILL_DRIVER = """
import signal
import sys

from fiberrs.io import RunWriter
from fiberrs.sweep import sweep_from_toml

sweepfile, store, k = sys.argv[1], sys.argv[2], int(sys.argv[3])
init, append = RunWriter.__init__, RunWriter.append
opened = []


def patched_init(self, *args, **kwargs):
    init(self, *args, **kwargs)
    opened.append(self.path)


def patched_append(self, *args, **kwargs):
    append(self, *args, **kwargs)
    if len(opened) == 3 and self.n_frames == k:
        signal.raise_signal(signal.SIGKILL)


RunWriter.__init__, RunWriter.append = patched_init, patched_append
sweep_from_toml(sweepfile, store, executor="serial", progress=False)
"""


def test_kill_mid_sweep_then_resume(tmp_path: Path, client: Any) -> None:
    """A sweep SIGKILLed while its third run writes frame 40 (the process kills itself there:
    no race with the machine's speed); the re-run, on a local dask cluster, recomputes none of
    the two finished runs and does not touch their files, resumes the killed one from its 40
    frames and runs the five others, and gives the table of an uninterrupted sweep."""
    from fiberrs.config import dump_case_toml
    from fiberrs.simulation import DEFAULT_RTOL

    sweep_file = tmp_path / "sweep.toml"
    text = dump_case_toml(SLOWER, comments=False, **SLOWER_RUN)
    grid = "\n".join(f"{k} = {json.dumps(v)}" for k, v in SLOWER_GRID.items())
    sweep_file.write_text(f"{text}\n[grid]\n{grid}\n")
    store = tmp_path / "store"
    # The installed fiberrs (the wheel under test), not the source tree.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    killed = subprocess.run(
        [sys.executable, "-c", SWEEP_KILL_DRIVER, str(sweep_file), str(store), "40"],
        env=env,
        capture_output=True,
        text=True,
        timeout=HANG_TIMEOUT,
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-3000:]
    finished = records(store)
    assert len(finished) == 2
    assert all(r["status"] == "completed" for r in finished.values())
    started = sorted(d.name for d in (store / "runs").iterdir() if (d / "run.h5").exists())
    assert len(started) == 3
    (victim,) = set(started) - set(finished)
    assert attempts(store, victim) == 1
    part = fiberrs.load(store / "runs" / victim / "run.h5")  # readable after SIGKILL
    assert part.status == "running" and part.n_frames == 40
    stamps = {
        (rid, f): (store / "runs" / rid / f).stat().st_mtime_ns
        for rid in finished
        for f in ("summary.json", "run.h5")
    }
    res = sweep(SLOWER, SLOWER_GRID, store, executor=client, **SLOWER_RUN)
    assert res.n_skipped == 2
    assert list(res.table["status"]) == ["completed"] * 8
    for rid in finished:  # not recomputed, not touched
        assert attempts(store, rid) == 1
        for f in ("summary.json", "run.h5"):
            assert (store / "runs" / rid / f).stat().st_mtime_ns == stamps[rid, f]
    after = records(store)
    assert attempts(store, victim) == 2
    assert after[victim]["status"] == "completed" and after[victim]["resumed"] is True
    assert not any(after[rid]["resumed"] for rid in after if rid != victim)
    np.testing.assert_array_equal(
        fiberrs.load(store / "runs" / victim / "run.h5").positions[:40], part.positions
    )
    ref = sweep(SLOWER, SLOWER_GRID, tmp_path / "ref", executor=client, **SLOWER_RUN)
    # a resumed run restarts the BDF solver from its last frame: its observables (shifts,
    # tilts) agree with the uninterrupted run's to the solver's tolerance, amplified by the
    # run (1000 rtol)
    assert_tables_equal(res.table, ref.table, rtol=1000 * DEFAULT_RTOL)
    assert list(res.table["outcome"]) == list(ref.table["outcome"])


# ----------------------------------------------------------------------------------------------
# plots
# ----------------------------------------------------------------------------------------------


def _fake_table() -> pd.DataFrame:
    rows = []
    for K in (-0.3, 0.0, 0.3):
        for Be in (10.0, 100.0):
            for dx in (0.0, 0.1, 0.2):
                trapped = (K < 0 and dx < 0.15) or (K > 0 and Be > 50 and dx == 0.0)
                rows.append(
                    {
                        "K": K,
                        "Be": Be,
                        "xi": 2.0,
                        "Dx_over_L": dx,
                        "status": "completed",
                        "outcome": "trapped" if trapped else "glided",
                        "shift_delta_x": 0.0 if trapped else 0.1 + dx,
                    }
                )
    rows[-1]["status"] = "failed"
    return pd.DataFrame(rows)


def test_plot_helpers() -> None:
    pytest.importorskip("matplotlib")
    import importlib

    from fiberrs.plotting import plot_phase_diagram, plot_trapping_map
    from fiberrs.sweep import trapping_counts
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    # the plots live in fiberrs.plotting; the old fiberrs.sweep names are the same functions
    # (the module, not fiberrs.sweep: that attribute is the sweep function)
    module = importlib.import_module("fiberrs.sweep")
    assert module.plot_phase_diagram is plot_phase_diagram
    assert module.plot_trapping_map is plot_trapping_map
    from matplotlib.figure import Figure

    df = _fake_table()
    counts = trapping_counts(df, "K", "Be")
    assert len(counts) == 6
    row = counts[(counts["K"] == -0.3) & (counts["Be"] == 10.0)].iloc[0]
    assert row["n_trapped"] == 2 and row["n_runs"] == 3
    assert counts["n_runs"].sum() == 17  # the failed run is left out

    fig = Figure(figsize=(8, 3))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    art = plot_phase_diagram(df, x="K", y="Dx_over_L", where={"Be": 100.0, "xi": 2.0}, ax=ax1)
    assert len(art["trapped"].get_offsets()) == 3
    assert len(art["gliding"].get_offsets()) + len(art["other"].get_offsets()) == 6
    assert art["colorbar"] is not None
    with pytest.raises(ValueError, match="where="):
        plot_phase_diagram(df, x="K", y="Dx_over_L", ax=ax1)
    art2 = plot_trapping_map(df, x="K", y="Be", ax=ax2)
    assert len(art2["texts"]) == 6 and art2["texts"][0].get_text().startswith("TE = ")
    assert art2["mesh"].get_array().shape == (2, 3)
    fig.savefig(os.devnull, format="png")
    # without ax: a figure of its own (Agg canvas, no pyplot), as every fiberrs.plotting function
    own = plot_trapping_map(df, x="K", y="Be", annotate=False)
    assert own["mesh"].axes.figure is not fig and not own["texts"]


def test_sweep_over_flows(tmp_path: Path) -> None:
    """A base case carried by a flow and a grid axis of flows: the table gets the flow's repr
    and its components as columns, the store and the Parquet file round-trip, and each run
    used its own flow (the faster flow moves the fiber further)."""
    from fiberrs import UniformFlow

    base = QUICK.replace(weight=0.0, flow=UniformFlow((0.0, -0.2, 0.0)))
    flows = [UniformFlow((0.0, -0.2, 0.0)), UniformFlow((0.0, -0.4, 0.0))]
    res = sweep(base, {"flow": flows}, tmp_path / "s", t_end=2.0, n_frames=5, executor="serial")
    table = res.table
    assert list(table["flow"]) == [repr(f) for f in flows]
    assert list(table["flow_velocity_y"]) == [-0.2, -0.4]
    assert set(table["status"]) == {"completed"}
    runs = res.results()
    drop = [float(r.positions[0, :, 1].mean() - r.positions[-1, :, 1].mean()) for r in runs]
    assert drop[1] > 1.5 * drop[0] > 0
    res.to_parquet(tmp_path / "t.parquet")
    assert (tmp_path / "t.parquet").stat().st_size > 0


def test_sweep_over_walls(tmp_path: Path) -> None:
    """A grid axis of walls (floor heights): the table gets the wall's repr and its point and
    normal as columns, Parquet round-trips, and the nearer floor slows the fiber more."""
    from fiberrs import Wall

    base = QUICK.replace(with_obstacle=False, Dx_over_L=0.0, Dy_over_L=0.0)
    walls = [Wall(point=(0.0, -h, 0.0), normal=(0.0, 1.0, 0.0)) for h in (0.3, 3.0)]
    res = sweep(base, {"wall": walls}, tmp_path / "s", t_end=0.2, n_frames=3, executor="serial")
    table = res.table
    assert list(table["wall"]) == [repr(w) for w in walls]
    assert list(table["wall_point_y"]) == [-0.3, -3.0]
    assert set(table["status"]) == {"completed"}
    near, far = res.results()
    drops = [float(r.positions[0, :, 1].mean() - r.positions[-1, :, 1].mean()) for r in (near, far)]
    assert 0 < drops[0] < drops[1]
    res.to_parquet(tmp_path / "t.parquet")
    assert (tmp_path / "t.parquet").stat().st_size > 0
