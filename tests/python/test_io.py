"""Run files: H5MD layout, streaming writes, load, failure status, resume and XDMF export."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import fiberrs
import h5py
import numpy as np
import pytest
from cases import FAST
from fiberrs.config import config_from_objects
from fiberrs.io import RunWriter, load, read_run, write_xdmf
from fiberrs.runner import RunFileError, run_to_file


def fast_config(**changes: object):
    return config_from_objects(fiberrs.Case(**{**FAST, **changes}), t_end=6.0, n_frames=31)


def test_run_file_matches_direct_run(tmp_path: Path) -> None:
    cf = fast_config()
    out = tmp_path / "run.h5"
    res = run_to_file(cf, out, progress=False)
    assert res.status == "completed" and res.n_frames == 31
    direct = fiberrs.Simulation.from_case_file(cf).run(6.0, 31)
    np.testing.assert_array_equal(res.positions, direct.positions)
    back = load(out)
    assert isinstance(back, fiberrs.Result) and back.status == "completed"
    np.testing.assert_array_equal(back.positions, res.positions)
    np.testing.assert_array_equal(back.times, res.times)
    np.testing.assert_array_equal(back.obstacle_positions, res.obstacle_positions)
    assert back.case.parameters() == cf.to_case().parameters()
    assert back.stats.n_steps == res.stats.n_steps > 0
    # the loaded result rebuilds forces and the analysis like a fresh one
    assert back.forces(5)["total"].shape == (16, 3)
    assert fiberrs.analysis.summary(back)["outcome"] == fiberrs.analysis.summary(res)["outcome"]


def test_h5md_layout(tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    run_to_file(fast_config(), out, progress=False)
    with h5py.File(out, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "fiberrs"
        value = f["particles/fiber/position/value"]
        assert value.shape == (31, 16, 3) and value.maxshape[0] is None
        assert value.chunks[1:] == (16, 3) and value.compression == "gzip"
        assert f["particles/fiber/position/time"].shape == (31,)
        assert f["particles/fiber/box"].attrs["dimension"] == 3
        assert f["particles/obstacle/position"].shape[1] == 3
        case_toml = f["parameters/case_toml"][()].decode()
        assert "[fiber]" in case_toml and "Be = 50.0" in case_toml
        prov = f["parameters/provenance"].attrs
        for key in ("fiberrs_version", "git_hash", "numpy_version", "scipy_version", "start_time"):
            assert key in prov
        run = f["parameters/run"].attrs
        assert run["status"] == "completed"
        summary = json.loads(run["summary_json"])
        assert summary["n_frames"] == 31
        assert f["parameters/solver_stats"].attrs["n_steps"] > 0


def test_frames_readable_while_writing(tmp_path: Path) -> None:
    cf = fast_config()
    sim = fiberrs.Simulation.from_case_file(cf)
    out = tmp_path / "live.h5"
    writer = RunWriter(out, cf, sim)
    seen: list[int] = []

    def on_frame(k: int, t: float, pos: np.ndarray) -> None:
        writer.append(k, t, pos)
        if k in (3, 10):
            seen.append(read_run(out).n_frames)  # a second reader, SWMR

    res = sim.run(6.0, 31, on_frame=on_frame)
    writer.abandon()  # as if killed: no final status
    assert seen == [4, 11]
    part = load(out)
    assert part.status == "running" and "resume" in part.message
    np.testing.assert_array_equal(part.positions, res.positions)


def test_failed_run_keeps_frames(tmp_path: Path) -> None:
    out = tmp_path / "fail.h5"
    res = run_to_file(fast_config(repulsion_ratio=0.0), out, progress=False)
    assert res.status == "failed" and "penetrated" in res.message
    back = load(out)
    assert back.status == "failed" and back.message == res.message
    assert 1 < back.n_frames < 31
    np.testing.assert_array_equal(back.positions, res.positions)


# a run killed mid-way, then resumed: tests/python/test_kill.py


def test_output_never_overwritten_silently(tmp_path: Path) -> None:
    cf = fast_config()
    out = tmp_path / "run.h5"
    run_to_file(cf, out, progress=False)
    with pytest.raises(RunFileError, match="--resume"):
        run_to_file(cf, out, progress=False)
    with pytest.raises(RunFileError, match="mutually exclusive"):
        run_to_file(cf, out, resume=True, overwrite=True)
    with pytest.raises(RunFileError, match="different case"):
        run_to_file(fast_config(Be=60.0), out, resume=True)
    res = run_to_file(fast_config(Be=60.0), out, overwrite=True, progress=False)
    assert load(out).case.Be == 60.0 and res.status == "completed"


def test_scene_run_file(tmp_path: Path) -> None:
    from fiberrs.config import parse_case_toml, template

    cf = parse_case_toml(template("custom-contour"))
    data = cf.model_dump(exclude_none=True)
    data["run"] = {"t_end": 1.0, "n_frames": 5}
    from fiberrs.config import case_file_from_dict

    cf = case_file_from_dict(data)
    out = tmp_path / "scene.h5"
    res = run_to_file(cf, out, progress=False)
    back = load(out)
    assert isinstance(back.case, fiberrs.Scene) and back.n_frames == res.n_frames == 5


def test_xdmf_sidecar(tmp_path: Path) -> None:
    out = tmp_path / "run.h5"
    run_to_file(fast_config(), out, progress=False)
    x = write_xdmf(out)
    assert x == tmp_path / "run.xdmf"
    root = ET.parse(x).getroot()
    temporal = root.find("./Domain/Grid[@CollectionType='Temporal']")
    assert temporal is not None
    frames = temporal.findall("Grid")
    assert len(frames) == 31
    assert float(frames[-1].find("Time").get("Value")) == pytest.approx(6.0)
    refs = [d.text for d in root.iter("DataItem") if d.get("Format") == "HDF"]
    assert all(r.startswith("run.h5:/") for r in refs)
    with h5py.File(out, "r") as f:
        for r in set(refs):
            assert r.split(":", 1)[1] in f


def test_keyboard_interrupt_keeps_frames_and_resumes(tmp_path: Path, monkeypatch) -> None:
    """``Simulation.run`` lets a KeyboardInterrupt out with the frames so far in ``exc.result``;
    the runner records ``interrupted``, keeps every frame written and the solver statistics."""
    cf = fast_config()
    out = tmp_path / "stopped.h5"
    real_run = fiberrs.Simulation.run

    def run_then_interrupt(self, t_end, *args, frame_times=None, **kwargs):
        partial = real_run(self, t_end, *args, frame_times=frame_times[:7], **kwargs)
        exc = KeyboardInterrupt()
        exc.result = partial  # type: ignore[attr-defined]
        raise exc

    monkeypatch.setattr(fiberrs.Simulation, "run", run_then_interrupt)
    res = run_to_file(cf, out, progress=False)
    assert res.status == "interrupted" and res.message == "interrupted (Ctrl-C)"
    assert res.n_frames == 7
    rf = read_run(out)
    assert rf.status == "interrupted" and rf.n_frames == 7
    assert rf.stats["n_steps"] == res.stats.n_steps > 0  # the partial result's statistics
    assert rf.summary is not None and rf.summary["n_frames"] == 7
    monkeypatch.undo()
    done = run_to_file(cf, out, resume=True, progress=False)
    assert done.status == "completed" and done.n_frames == 31


def test_sigint_during_run_is_a_clean_stop(tmp_path: Path, monkeypatch) -> None:
    """A real SIGINT in the middle of the integration (sent from the progress callback)."""
    import os
    import signal

    import fiberrs.runner

    class SignalAfterSteps:
        def __init__(self, *args, **kwargs) -> None:
            self.steps = 0

        def __enter__(self):
            return self

        def __exit__(self, *exc) -> None:
            return None

        def on_step(self, solver) -> None:
            self.steps += 1
            if self.steps == 5:
                os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(fiberrs.runner, "RunProgress", SignalAfterSteps)
    out = tmp_path / "sigint.h5"
    res = run_to_file(fast_config(), out, progress=False)
    assert res.status == "interrupted"
    back = load(out)
    assert back.status == "interrupted" and 1 <= back.n_frames < 31
    np.testing.assert_array_equal(back.positions, res.positions)


def test_provenance_commit_is_recorded_at_build_time(tmp_path: Path, monkeypatch) -> None:
    import subprocess

    from fiberrs import _core
    from fiberrs.io import UNRECORDED_COMMIT, build_commit, provenance

    def no_git(*args, **kwargs):
        raise AssertionError("provenance must not run git at run time")

    monkeypatch.setattr(subprocess, "run", no_git)
    monkeypatch.setattr(subprocess, "Popen", no_git)
    assert provenance()["git_hash"] == build_commit()
    monkeypatch.setattr(_core, "build_info", lambda: {"commit": "abc123", "dirty": True}, False)
    assert build_commit() == "abc123-dirty"
    monkeypatch.setattr(_core, "build_info", lambda: {"commit": "abc123", "dirty": False}, False)
    assert provenance()["git_hash"] == "abc123"
    monkeypatch.setattr(_core, "build_info", lambda: {"commit": "unknown", "dirty": False}, False)
    assert build_commit() == "unknown (built outside a git checkout)"
    monkeypatch.delattr(_core, "build_info", raising=False)
    assert build_commit() == UNRECORDED_COMMIT
