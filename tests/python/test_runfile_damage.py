"""Damaged run files (issue 35): a corpus made here from one real, short run, each file read by
every reader.

One run of a small case (16 beads, 151 frames in three chunks of 64) is written by
``run_to_file``, and one more is killed by SIGKILL after frame 100 (``support.stopped_run``:
the file is left open by its writer, in SWMR mode). Every damaged file is a copy of one of them
with one thing broken: cut short at many offsets, NaN or inf frames, datasets of the wrong shape
or dtype, times and positions of different lengths, missing groups, datasets and attributes,
an empty file, a text file, a directory. Each is read by ``fiberrs.load`` and ``read_run``
(strict and ``recover=True``), ``fiberrs info``, ``check``, ``plot``, ``movie``, ``export``,
the sweep store, and ``fiberrs run --resume``: each gives a ``RunFileError`` naming the file
and the damaged dataset, or its intact frames (bit-identical to the reference's), never a
crash, a garbage array or "completed"; the resumed run from each recoverable file equals the
uninterrupted one within the integrator's tolerance.
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import fiberrs
import h5py
import numpy as np
import pytest
from cases import FAST
from click.testing import CliRunner
from fiberrs import cli
from fiberrs.config import config_from_objects
from fiberrs.io import load, read_run
from fiberrs.run.validate import lookup3
from fiberrs.runner import run_to_file
from fiberrs.sweep import store as run_store
from support import stopped_run

N_FRAMES, T_END = 151, 6.0
#: BDF tolerance of the case (the default). A resumed run restarts the integrator from its
#: last intact frame and takes other steps than the uninterrupted one; each step's local error
#: is held to about rtol |x| (|x| <= 2 L here) and these add up over the steps: 100 rtol
#: bounds the difference (as in test_kill.py).
RTOL = 1e-6
ATOL = 100 * RTOL
VALUE = "/particles/fiber/position/value"
TIME = "/particles/fiber/position/time"
STEP = "/particles/fiber/position/step"


@dataclass
class Made:
    """The reference run and its killed twin."""

    folder: Path
    case: Path  # the case file
    ref: Path  # a completed run file
    killed: Path  # the same run SIGKILLed after frame KILLED_AT
    full: fiberrs.Result


KILLED_AT = 100


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory, env: dict[str, str]) -> Made:
    folder = tmp_path_factory.mktemp("damage")
    cf = config_from_objects(fiberrs.Case(**FAST), t_end=T_END, n_frames=N_FRAMES)
    case = folder / "case.toml"
    case.write_text(cf.to_toml())
    ref = folder / "ref.h5"
    full = run_to_file(cf, ref, progress=False)
    assert full.status == "completed" and full.n_frames == N_FRAMES
    killed = folder / "killed.h5"
    proc = stopped_run(case, killed, env, moment="frame", k=KILLED_AT, sig="SIGKILL")
    assert proc.returncode == -9, proc.stderr
    return Made(folder, case, ref, killed, load(ref))


# ----------------------------------------------------------------------------------------------
# The corpus: (name, source, damage, the dataset the error names, frames intact or None)
# ----------------------------------------------------------------------------------------------


def _writable(path: Path) -> None:
    """Clear the consistency flags of a file left open by its killed writer and set its end of
    file to its size (``h5clear -s --increment``), so that h5py opens it for writing."""
    data = bytearray(path.read_bytes())
    data[11] = 0
    data[28:36] = struct.pack("<Q", len(data))
    data[44:48] = struct.pack("<I", lookup3(bytes(data[:44])))
    path.write_bytes(bytes(data))


def _h5(fn: Callable[[h5py.File], None]) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        if path.read_bytes()[11]:  # left open by a killed writer
            _writable(path)
        with h5py.File(path, "a") as f:
            fn(f)

    return damage


def _replace(name: str, data: object) -> Callable[[Path], None]:
    def fn(f: h5py.File) -> None:
        del f[name]
        f[name] = data

    return _h5(fn)


def _delete(name: str) -> Callable[[Path], None]:
    def fn(f: h5py.File) -> None:
        del f[name]

    return _h5(fn)


def _set(name: str, index: object, value: object) -> Callable[[Path], None]:
    def fn(f: h5py.File) -> None:
        f[name][index] = value

    return _h5(fn)


def _attr(group: str, key: str, value: object | None) -> Callable[[Path], None]:
    def fn(f: h5py.File) -> None:
        if value is None:
            del f[group].attrs[key]
        else:
            f[group].attrs[key] = value

    return _h5(fn)


def _resize(**lengths: int) -> Callable[[Path], None]:
    def fn(f: h5py.File) -> None:
        for name, n in lengths.items():
            d = f[f"particles/fiber/position/{name}"]
            old = d.shape[0]
            d.resize(n, axis=0)
            if n > old and name == "time":
                d[old:] = d[old - 1] + np.arange(1, n - old + 1)  # plausible, increasing

    return _h5(fn)


def _write_text(text: bytes) -> Callable[[Path], None]:
    def fn(path: Path) -> None:
        path.write_bytes(text)

    return fn


def _make_directory(path: Path) -> None:
    path.unlink()
    path.mkdir()


N = N_FRAMES
CORPUS: list[tuple[str, str, Callable[[Path], None], str, int | None]] = [
    # the examples
    ("value-nan-3x7", "ref", _replace(VALUE[1:], np.full((3, 7), np.nan)), VALUE, None),
    ("frames-60-120-nan", "ref", _set(VALUE[1:], slice(60, 121), np.nan), VALUE, 60),
    ("time-one-more", "ref", _resize(time=N + 1), TIME, N),
    # frames
    ("value-one-more", "ref", _resize(value=N + 1), VALUE, N),
    ("frames-deleted", "ref", _resize(value=90, time=90, step=90), "/parameters/run@status", 90),
    ("position-inf", "ref", _set(VALUE[1:], (10, 3, 1), np.inf), VALUE, 10),
    ("time-nan", "ref", _set(TIME[1:], 40, np.nan), TIME, 40),
    ("time-repeated", "ref", _set(TIME[1:], 30, 29 * T_END / (N - 1)), TIME, 30),
    ("time-off-plan", "ref", _set(TIME[1:], 50, 50 * T_END / (N - 1) + 1e-3), TIME, 50),
    ("step-wrong", "ref", _set(STEP[1:], 20, 7), STEP, 20),
    ("step-missing", "ref", _delete(STEP[1:]), STEP, N),
    ("killed-time-short", "killed", _resize(time=KILLED_AT - 5), VALUE, KILLED_AT - 5),
    # shapes and dtypes
    ("value-15-beads", "ref", _replace(VALUE[1:], np.zeros((N, 15, 3))), VALUE, None),
    ("value-int", "ref", _replace(VALUE[1:], np.zeros((N, 16, 3), dtype=int)), VALUE, None),
    ("time-text", "ref", _replace(TIME[1:], np.array([b"0"] * N)), TIME, None),
    ("time-2d", "ref", _replace(TIME[1:], np.zeros((N, 2))), TIME, None),
    (
        "radius-nan",
        "ref",
        _set("particles/fiber/radius", 0, np.nan),
        "/particles/fiber/radius",
        None,
    ),
    # missing groups, datasets and attributes
    ("no-case-toml", "ref", _delete("parameters/case_toml"), "/parameters/case_toml", None),
    (
        "case-toml-garbage",
        "ref",
        _replace("parameters/case_toml", "[fiber\nBe = "),
        "/parameters/case_toml",
        None,
    ),
    ("no-value", "ref", _delete(VALUE[1:]), VALUE, None),
    ("no-time", "ref", _delete(TIME[1:]), TIME, None),
    ("no-obstacle", "ref", _delete("particles/obstacle"), "/particles/obstacle", None),
    (
        "no-fiber-offsets",
        "ref",
        _attr("parameters", "fiber_offsets", None),
        "/parameters@fiber_offsets",
        None,
    ),
    (
        "fiber-offsets-wrong",
        "ref",
        _attr("parameters", "fiber_offsets", np.array([0, 8, 16])),
        "/parameters@fiber_offsets",
        None,
    ),
    ("no-status", "ref", _attr("parameters/run", "status", None), "/parameters/run@status", N),
    (
        "status-unknown",
        "ref",
        _attr("parameters/run", "status", "done"),
        "/parameters/run@status",
        N,
    ),
    ("no-provenance", "ref", _delete("parameters/provenance"), "/parameters/provenance", N),
    ("no-solver-stats", "ref", _delete("parameters/solver_stats"), "/parameters/solver_stats", N),
    (
        "summary-not-json",
        "ref",
        _attr("parameters/run", "summary_json", "{oops"),
        "/parameters/run@summary_json",
        N,
    ),
    ("no-h5md", "ref", _delete("h5md"), "/h5md", N),
    # not a run file at all
    ("empty", "ref", _write_text(b""), "/", None),
    ("text", "ref", _write_text(b"t x y z\n0 1 2 3\n" * 100), "/", None),
    ("directory", "ref", _make_directory, "/", None),
]
RECOVERABLE = [c for c in CORPUS if c[4] is not None]


def _copy(made: Made, source: str, tmp_path: Path, name: str = "run.h5") -> Path:
    path = tmp_path / name
    shutil.copy(made.ref if source == "ref" else made.killed, path)
    return path


def _invoke(*args: str | Path) -> tuple[int, str]:
    out = CliRunner().invoke(cli.cli, [str(a) for a in args])
    assert out.exception is None or isinstance(out.exception, SystemExit), out.exception
    return out.exit_code, out.output


def _readers_refuse(path: Path, dataset: str, n_intact: int | None, made: Made) -> None:
    """Every reader: a RunFileError naming the file and ``dataset``, or (recover) the intact
    frames; never "completed"."""
    for read in (load, read_run):
        with pytest.raises(fiberrs.RunFileError) as err:
            read(path)
        assert str(path) in str(err.value) and dataset in str(err.value), str(err.value)
        assert any(d.dataset.startswith(dataset) for d in err.value.damage), err.value.damage
        assert err.value.n_intact == n_intact
    if n_intact is None:
        with pytest.raises(fiberrs.RunFileError, match="nothing can be recovered"):
            load(path, recover=True)
    else:
        back = load(path, recover=True)
        assert back.status == "damaged" and dataset in back.message
        assert back.n_frames == n_intact
        np.testing.assert_array_equal(back.times, made.full.times[:n_intact])
        np.testing.assert_array_equal(back.positions, made.full.positions[:n_intact])
    for args in (
        ("info", path),
        ("info", "--json", path),
        ("plot", path, "-o", path.with_suffix(".png")),
        ("movie", path, "-o", path.with_suffix(".gif")),
        ("export", "--xdmf", path),
    ):
        code, text = _invoke(*args)
        assert code == cli.EXIT_USER_ERROR, (args, text)
        assert text.startswith("error: ") and str(path) in text, (args, text)
        assert "status    completed" not in text and "intact: completed" not in text
    assert not path.with_suffix(".png").exists() and not path.with_suffix(".gif").exists()
    code, text = _invoke("check", path)
    if n_intact is None:
        assert code == cli.EXIT_USER_ERROR and "nothing can be recovered" in text, text
    else:
        assert code == cli.EXIT_DAMAGED and dataset in text, text
        assert f"{n_intact} of {N_FRAMES} planned frames" in text or n_intact == 0, text


@pytest.mark.parametrize(
    ("name", "source", "damage", "dataset", "n_intact"), CORPUS, ids=[c[0] for c in CORPUS]
)
def test_every_reader_names_the_damage_or_recovers_the_intact_frames(
    name: str,
    source: str,
    damage: Callable[[Path], None],
    dataset: str,
    n_intact: int | None,
    made: Made,
    tmp_path: Path,
) -> None:
    path = _copy(made, source, tmp_path)
    damage(path)
    _readers_refuse(path, dataset, n_intact, made)


def _resume_matches_uninterrupted(path: Path, made: Made, n_intact: int) -> None:
    original = path.read_bytes()
    code, text = _invoke("run", made.case, "-o", path, "--resume", "--no-progress")
    assert code == 0 and f"completed, {N_FRAMES} frames" in text, text
    back = load(path)  # sound again
    assert back.status == "completed"
    np.testing.assert_array_equal(back.times, made.full.times)
    # nothing before the last intact frame is rewritten; the rest within the tolerance
    np.testing.assert_array_equal(back.positions[:n_intact], made.full.positions[:n_intact])
    np.testing.assert_allclose(back.positions, made.full.positions, rtol=0, atol=ATOL)
    assert "damaged file" in read_run(path).provenance["repaired"]
    kept = path.with_name(path.name + ".damaged")
    assert kept.read_bytes() == original  # the damaged file is kept as it was
    assert _invoke("check", path) == (
        0,
        f"{path}: intact: completed, {N_FRAMES} of "
        f"{N_FRAMES} planned frames (t = 0 .. {T_END:g})\n",
    )


@pytest.mark.parametrize(
    ("name", "source", "damage", "dataset", "n_intact"),
    RECOVERABLE,
    ids=[c[0] for c in RECOVERABLE],
)
def test_resume_continues_from_the_last_intact_frame(
    name: str,
    source: str,
    damage: Callable[[Path], None],
    dataset: str,
    n_intact: int,
    made: Made,
    tmp_path: Path,
) -> None:
    path = _copy(made, source, tmp_path)
    damage(path)
    _resume_matches_uninterrupted(path, made, n_intact)


def test_resume_refuses_a_file_nothing_can_be_recovered_from_and_leaves_it(
    made: Made, tmp_path: Path
) -> None:
    path = _copy(made, "ref", tmp_path)
    _delete("parameters/case_toml")(path)
    before = path.read_bytes()
    code, text = _invoke("run", made.case, "-o", path, "--resume")
    assert code == cli.EXIT_USER_ERROR and "cannot resume this file" in text
    assert "/parameters/case_toml: is missing" in text
    assert path.read_bytes() == before


# ----------------------------------------------------------------------------------------------
# Files cut short
# ----------------------------------------------------------------------------------------------


def _chunk_starts(path: Path) -> list[int]:
    """The byte offset of each chunk of the positions, in frame order."""
    with h5py.File(path, "r") as f:
        d = f[VALUE]
        return [d.id.get_chunk_info(i).byte_offset for i in range(d.id.get_num_chunks())]


@pytest.mark.parametrize("source", ["ref", "killed"])
def test_a_file_cut_short_anywhere_is_named_or_gives_its_intact_frames(
    source: str, made: Made, tmp_path: Path
) -> None:
    original = made.ref if source == "ref" else made.killed
    data = original.read_bytes()
    recovered = {}
    for frac in np.linspace(0.01, 0.99, 15):
        cut = int(frac * len(data))
        path = tmp_path / f"cut{cut}.h5"
        path.write_bytes(data[:cut])
        with pytest.raises(fiberrs.RunFileError) as err:
            load(path)
        assert str(path) in str(err.value)
        try:
            back = load(path, recover=True)
        except fiberrs.RunFileError as exc:
            assert exc.n_intact is None and "nothing can be recovered" in str(exc)
            code, text = _invoke("check", path)
            assert code == cli.EXIT_USER_ERROR and "nothing can be recovered" in text
            continue
        k = back.n_frames
        assert back.status == "damaged" and k <= N_FRAMES  # a cut after the frames keeps all
        np.testing.assert_array_equal(back.positions, made.full.positions[:k])
        np.testing.assert_array_equal(back.times, made.full.times[:k])
        recovered[cut] = k
    # the header comes first and the frames last (compact), so cuts in the frames keep a prefix
    assert recovered and max(recovered.values()) > 0, recovered


def test_a_cut_inside_the_last_chunk_keeps_every_earlier_chunk(made: Made, tmp_path: Path) -> None:
    starts = _chunk_starts(made.ref)
    assert len(starts) == 3  # 151 frames in chunks of 64
    path = tmp_path / "cut.h5"
    path.write_bytes(made.ref.read_bytes()[: starts[-1] + 10])
    with pytest.raises(fiberrs.RunFileError, match="cut short") as err:
        load(path)
    assert err.value.n_intact == 128
    _resume_matches_uninterrupted(path, made, 128)


def test_the_killed_file_is_intact_and_resumes(made: Made, tmp_path: Path) -> None:
    path = _copy(made, "killed", tmp_path)
    part = load(path)  # not damage: a writer killed between frames
    assert part.status == "running" and part.n_frames == KILLED_AT
    code, text = _invoke("check", path)
    assert code == 0 and "intact: running (not closed" in text, text


# ----------------------------------------------------------------------------------------------
# The sweep store
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "damage", "resumed"),
    [
        ("frames-60-120-nan", _set(VALUE[1:], slice(60, 121), np.nan), True),
        ("no-case-toml", _delete("parameters/case_toml"), False),
    ],
)
def test_the_store_never_counts_a_damaged_file_completed(
    name: str, damage: Callable[[Path], None], resumed: bool, made: Made, tmp_path: Path
) -> None:
    store, rid = tmp_path / "store", "r0"
    rdir = run_store.run_dir(store, rid)
    rdir.mkdir(parents=True)
    case_toml = made.case.read_text()
    (rdir / run_store.CASEFILE).write_text(case_toml)
    shutil.copy(made.ref, rdir / run_store.RUNFILE)
    record = run_store.new_record(rid, {}, "completed", "", rdir)
    run_store.write_record(rdir, record)
    damage(rdir / run_store.RUNFILE)
    again = run_store.execute_run(str(store), rid, case_toml, {}, rerun_failed=False)
    assert again["status"] == "completed" and again["resumed"] is resumed
    back = load(rdir / run_store.RUNFILE)
    assert back.status == "completed"
    np.testing.assert_allclose(back.positions, made.full.positions, rtol=0, atol=ATOL)
    assert (rdir / (run_store.RUNFILE + ".damaged")).exists()
    assert json.loads((rdir / run_store.SUMMARY).read_text())["status"] == "completed"


# ----------------------------------------------------------------------------------------------
# Missing optional packages
# ----------------------------------------------------------------------------------------------

#: ``python -c WITHOUT PACKAGE CLI-ARGS...``: ``fiberrs CLI-ARGS`` with ``PACKAGE`` impossible to
#: import (as if not installed).
WITHOUT = """
import sys
from importlib.abc import MetaPathFinder


class Missing(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] == sys.argv[1]:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, Missing())
from fiberrs.cli import main

main(sys.argv[2:])
"""


@pytest.mark.parametrize(
    ("package", "extra", "command"),
    [
        ("matplotlib", "plot", ["plot", "{ref}", "-o", "{tmp}/f.png"]),
        ("matplotlib", "plot", ["movie", "{ref}", "-o", "{tmp}/m.gif"]),
        (
            "distributed",
            "sweep",
            ["sweep", "{sweep}", "--store", "{tmp}/store", "--scheduler", "tcp://127.0.0.1:1"],
        ),
    ],
)
def test_a_missing_optional_package_is_one_line_naming_its_extra(
    package: str, extra: str, command: list[str], made: Made, tmp_path: Path, env: dict[str, str]
) -> None:
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(made.case.read_text() + "\n[grid]\nBe = [40.0, 50.0]\n")
    args = [a.format(ref=made.ref, tmp=tmp_path, sweep=sweep) for a in command]
    proc = subprocess.run(
        [sys.executable, "-c", WITHOUT, package, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,  # a hung process only
    )
    assert proc.returncode == cli.EXIT_USER_ERROR, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [f"error: {package} is not installed: pip install 'fiberrs[{extra}]'"], lines
