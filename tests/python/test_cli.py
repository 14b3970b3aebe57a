"""The fiberrs command line, exercised through subprocesses (``python -m fiberrs.cli``)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from fiberrs.io import load
from support import HANG_TIMEOUT, stopped_run
from support import cli as fiberrs

FAST_CASE: dict[str, Any] = {
    "fiber": {"n_beads": 16, "Be": 50.0, "Dy_over_L": 1.2, "initial_shape": "straight"},
    "obstacle": {"xi": 2.0, "alpha": 2.0, "ds_over_C": 0.05},
    "run": {"t_end": 4.0, "n_frames": 21},
}


def dumps(data: dict[str, Any]) -> str:
    """Minimal TOML writer for the tests (JSON scalars and arrays are valid TOML values)."""
    lines: list[str] = []
    for table, body in data.items():
        if isinstance(body, list):
            for item in body:
                lines.append(f"[[{table}]]")
                lines += [f"{k} = {json.dumps(v)}" for k, v in item.items()]
        else:
            lines.append(f"[{table}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in body.items()]
    return "\n".join(lines) + "\n"


def with_changes(base: dict[str, Any], **changes: Any) -> dict[str, Any]:
    data = json.loads(json.dumps(base))
    for key, value in changes.items():
        table, _, name = key.partition("__")
        if value is DELETE:
            del data[table][name]
        else:
            data.setdefault(table, {})[name] = value
    return data


DELETE = object()


def no_traceback(proc: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr


# ----------------------------------------------------------------------------------------------
# demo, init, validate
# ----------------------------------------------------------------------------------------------


def test_demo_writes_its_files(tmp_path: Path, env: dict[str, str]) -> None:
    proc = fiberrs("demo", "-o", tmp_path / "demo", env=env)
    assert proc.returncode == 0, proc.stderr
    for suffix in ("toml", "h5", "png"):
        path = tmp_path / "demo" / f"set1-gliding.{suffix}"
        assert path.stat().st_size > 0
        assert str(path.resolve()) in proc.stdout
    res = load(tmp_path / "demo" / "set1-gliding.h5")
    assert res.status == "completed" and "outcome: glided" in proc.stdout


def test_init_templates_validate(tmp_path: Path, env: dict[str, str]) -> None:
    names = ["set1-gliding", "set2-trapping", "paper-like", "sorting-lattice", "custom-contour"]
    listing = fiberrs("init", "--list", env=env)
    files = []
    for name in names:
        assert name in listing.stdout
        proc = fiberrs("init", "--case", name, env=env)
        assert proc.returncode == 0 and proc.stdout.startswith("# fiberrs case file")
        files.append(tmp_path / f"{name}.toml")
        files[-1].write_text(proc.stdout)
    proc = fiberrs("validate", *files, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count(": ok (") == len(names)
    bad = fiberrs("init", "--case", "no-such-case", env=env)
    assert bad.returncode == 2 and "set1-gliding" in bad.stderr
    no_traceback(bad)


SCENE = {
    "scene": {"viscosity": 1.0},
    "fibers": [{"n_beads": 16, "length": 1.0, "Be": 50.0, "center": [0.0, 1.5]}],
    "obstacles": [{"type": "conformal", "width": 0.5, "bead_radius": 0.0625, "ds_over_C": 0.05}],
    "run": {"t_end": 2.0},
}

#: (name, file text, text the error line must start with after "FILE: error: ")
CATALOGUE: list[tuple[str, str, str]] = [
    ("unknown-table", dumps(with_changes(FAST_CASE, fibre__Be=3)), "fibre: unknown key"),
    ("unknown-key", dumps(with_changes(FAST_CASE, fiber__Bee=3)), "fiber.Bee: unknown key"),
    ("negative-Be", dumps(with_changes(FAST_CASE, fiber__Be=-3)), "fiber.Be: must be > 0, got -3"),
    ("zero-Be", dumps(with_changes(FAST_CASE, fiber__Be=0)), "fiber.Be: must be > 0"),
    ("string-Be", dumps(with_changes(FAST_CASE, fiber__Be="100")), "fiber.Be: must be a number"),
    ("K-is-1", dumps(with_changes(FAST_CASE, obstacle__K=1.0)), "obstacle.K: must be in (-1, 1)"),
    ("K-below", dumps(with_changes(FAST_CASE, obstacle__K=-1.5)), "obstacle.K: must be in (-1, 1)"),
    ("even-rings", dumps(with_changes(FAST_CASE, obstacle__n_rings=2)), "obstacle.n_rings: must"),
    ("NF-2", dumps(with_changes(FAST_CASE, fiber__n_beads=2)), "fiber.n_beads: must be an integer"),
    ("NF-float", dumps(with_changes(FAST_CASE, fiber__n_beads=10.5)), "fiber.n_beads: must be"),
    (
        "fiber-in-obstacle",
        dumps(with_changes(FAST_CASE, fiber__Dy_over_L=0.0)),
        "fiber.Dy_over_L: the initial fiber overlaps the obstacle",
    ),
    ("alpha-0", dumps(with_changes(FAST_CASE, obstacle__alpha=0)), "obstacle.alpha: must be > 0"),
    ("ds-big", dumps(with_changes(FAST_CASE, obstacle__ds_over_C=0.7)), "obstacle.ds_over_C: must"),
    (
        "gappy-obstacle",
        dumps(with_changes(FAST_CASE, obstacle__ds_over_C=0.3, obstacle__alpha=0.3)),
        "obstacle.ds_over_C:",
    ),
    ("xi-negative", dumps(with_changes(FAST_CASE, obstacle__xi=-1)), "obstacle.xi: must be > 0"),
    (
        "cutoff",
        dumps(with_changes(FAST_CASE, interactions__cutoff_factor=5)),
        "interactions.cutoff_factor: must be in (1, 3]",
    ),
    (
        "repulsion",
        dumps(with_changes(FAST_CASE, interactions__repulsion_ratio=-1)),
        "interactions.repulsion_ratio: must be >= 0",
    ),
    (
        "bool-type",
        dumps(with_changes(FAST_CASE, interactions__fiber_fiber_repulsion="yes")),
        "interactions.fiber_fiber_repulsion: must be true or false",
    ),
    ("rtol", dumps(with_changes(FAST_CASE, solver__rtol=1.0)), "solver.rtol: must be in"),
    ("atol", dumps(with_changes(FAST_CASE, solver__atol=0)), "solver.atol: must be > 0"),
    ("no-t_end", dumps(with_changes(FAST_CASE, run__t_end=DELETE)), "run.t_end: required key"),
    ("t_end-neg", dumps(with_changes(FAST_CASE, run__t_end=-5)), "run.t_end: must be > 0"),
    ("frames-1", dumps(with_changes(FAST_CASE, run__n_frames=1)), "run.n_frames: must be"),
    (
        "two-cadences",
        dumps(with_changes(FAST_CASE, run__frame_interval=0.1)),
        "run.frame_interval: give at most one",
    ),
    (
        "bad-shape-name",
        dumps(with_changes(FAST_CASE, fiber__initial_shape="curly")),
        "fiber.initial_shape: must be",
    ),
    (
        "bad-shape-rows",
        dumps(with_changes(FAST_CASE, fiber__initial_shape=[[0.0, 0.0, 0.0]] * 5)),
        "fiber.initial_shape: must have n_beads = 16 rows",
    ),
    ("toml-syntax", "[fiber]\nBe = = 3\n", "invalid TOML"),
    (
        "case-and-scene",
        dumps({**FAST_CASE, "fibers": SCENE["fibers"]}),
        "fibers: a file describes either a Case",
    ),
    (
        "obstacle-type",
        dumps({**SCENE, "obstacles": [{"type": "triangle", "width": 1.0}]}),
        "obstacles[0].type: must be one of",
    ),
    (
        "two-stiffnesses",
        dumps({**SCENE, "fibers": [{**SCENE["fibers"][0], "bending_modulus": 0.1}]}),
        "fibers[0].bending_modulus: give exactly one",
    ),
    (
        "scene-overlap",
        dumps({**SCENE, "fibers": [{**SCENE["fibers"][0], "center": [0.0, 0.0]}]}),
        "fibers[0].center: the fiber overlaps an obstacle",
    ),
    (
        "scene-unknown",
        dumps({**SCENE, "fibers": [{**SCENE["fibers"][0], "radiuss": 0.1}]}),
        "fibers[0].radiuss: unknown key",
    ),
    (
        "touching-type",
        dumps(with_changes(FAST_CASE, obstacle__touching_beads=1)),
        "obstacle.touching_beads: must be true or false",
    ),
]


@pytest.fixture(scope="module")
def catalogue_run(
    tmp_path_factory: pytest.TempPathFactory, env: dict[str, str]
) -> tuple[dict[str, Path], subprocess.CompletedProcess[str]]:
    folder = tmp_path_factory.mktemp("bad")
    paths = {}
    for name, text, _ in CATALOGUE:
        paths[name] = folder / f"{name}.toml"
        paths[name].write_text(text)
    return paths, fiberrs("validate", *paths.values(), env=env)


def test_catalogue_is_large_enough() -> None:
    assert len(CATALOGUE) >= 20
    assert len({n for n, _, _ in CATALOGUE}) == len(CATALOGUE)


@pytest.mark.parametrize(("name", "expected"), [(n, e) for n, _, e in CATALOGUE])
def test_validate_rejects(
    name: str, expected: str, catalogue_run: tuple[dict[str, Path], Any]
) -> None:
    paths, proc = catalogue_run
    assert proc.returncode == 2
    no_traceback(proc)
    mine = [ln for ln in proc.stderr.splitlines() if ln.startswith(f"{paths[name]}: error: ")]
    assert mine, proc.stderr
    messages = [ln.split(": error: ", 1)[1] for ln in mine]
    assert any(m.startswith(expected) for m in messages), messages
    assert f"{paths[name]}: ok" not in proc.stdout


@pytest.mark.parametrize("name", ["negative-Be", "even-rings", "fiber-in-obstacle", "toml-syntax"])
def test_validate_single_bad_file_exit_status(
    name: str, catalogue_run: tuple[dict[str, Path], Any], env: dict[str, str]
) -> None:
    paths, _ = catalogue_run
    proc = fiberrs("validate", paths[name], env=env)
    assert proc.returncode == 2 and "error:" in proc.stderr
    no_traceback(proc)
    run = fiberrs("run", paths[name], "-o", paths[name].with_suffix(".h5"), env=env)
    assert run.returncode == 2 and not paths[name].with_suffix(".h5").exists()
    no_traceback(run)


# ----------------------------------------------------------------------------------------------
# run, kill, resume, signals
# ----------------------------------------------------------------------------------------------


#: A run of 301 frames, interrupted at frame 10 by the tests below.
SIGNAL_CASE: dict[str, Any] = {
    "fiber": {
        "n_beads": 64,
        "Be": 100.0,
        "Dx_over_L": 0.05,
        "Dy_over_L": 5.0,
        "initial_shape": "straight",
    },
    "obstacle": {"xi": 1.0, "K": 0.0, "alpha": 2.0, "ds_over_C": 0.01},
    "run": {"t_end": 60.0, "n_frames": 301},
}


# SIGKILL and --resume: tests/python/test_kill.py


@pytest.mark.parametrize("integrator", ["scipy", "rust"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_cleanly(
    tmp_path: Path, env: dict[str, str], sig: signal.Signals, integrator: str
) -> None:
    """SIGTERM or SIGINT received while frame 10 is being written (the run sends it to itself
    there, :func:`support.stopped_run`): the frame is finished, the file closed as
    "interrupted" with exactly those 10 frames, exit status 130, no traceback."""
    case = tmp_path / "slow.toml"
    case.write_text(dumps({**SIGNAL_CASE, "solver": {"integrator": integrator}}))
    out = tmp_path / "slow.h5"
    proc = stopped_run(case, out, env, moment="frame", k=10, sig=sig.name)
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr
    with h5py.File(out, "r") as f:  # closed normally: no SWMR needed
        assert f["parameters/run"].attrs["status"] == "interrupted"
    res = load(out)
    assert res.status == "interrupted"
    assert res.message == (
        "interrupted (Ctrl-C)" if sig == signal.SIGINT else "interrupted by SIGTERM"
    )
    assert res.n_frames == 10
    np.testing.assert_array_equal(res.times, np.linspace(0, 60, 301)[:10])


def test_run_refuses_to_overwrite(tmp_path: Path, env: dict[str, str]) -> None:
    case = tmp_path / "fast.toml"
    case.write_text(dumps(FAST_CASE))
    first = fiberrs("run", case, env=env)
    assert first.returncode == 0, first.stderr
    out = tmp_path / "fast.h5"  # default output name
    assert load(out).n_frames == 21
    again = fiberrs("run", case, env=env)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    both = fiberrs("run", case, "--resume", "--overwrite", env=env)
    assert both.returncode == 2 and "mutually exclusive" in both.stderr
    no_traceback(again)
    no_traceback(both)
    over = fiberrs("run", case, "--overwrite", env=env)
    assert over.returncode == 0


def test_failed_run_exit_status(tmp_path: Path, env: dict[str, str]) -> None:
    case = tmp_path / "soft.toml"
    case.write_text(
        dumps(with_changes(FAST_CASE, interactions__repulsion_ratio=0.0, run__t_end=8.0))
    )
    proc = fiberrs("run", case, env=env)
    assert proc.returncode == 3 and "the run failed" in proc.stderr
    no_traceback(proc)
    res = load(tmp_path / "soft.h5")
    assert res.status == "failed" and res.n_frames > 1


_INJECTED_BUG = """
import sys
import fiberrs.io
from fiberrs.cli import main

def broken(*args, **kwargs):
    raise ValueError("injected bug")

fiberrs.io.read_run = broken
main(sys.argv[1:])
"""


def test_bad_input_is_one_line_but_a_bug_shows_its_traceback(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """Bad input (a ConfigError) is one ``error:`` line, exit status 2; an exception that is
    not an input error (here a ValueError raised inside a command) is a bug: Python's
    traceback, exit status 1, not ``error: ...``."""
    case = tmp_path / "bad.toml"
    case.write_text(dumps(with_changes(FAST_CASE, fiber__Be=-1.0)))
    bad = fiberrs("run", case, env=env)
    assert bad.returncode == 2, bad.stderr
    no_traceback(bad)
    lines = [line for line in bad.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Be" in lines[0], bad.stderr
    bug = subprocess.run(
        [sys.executable, "-c", _INJECTED_BUG, "info", str(tmp_path / "any.h5")],
        capture_output=True,
        text=True,
        env=env,
        timeout=HANG_TIMEOUT,
    )
    assert bug.returncode == 1, bug.stderr
    assert "Traceback (most recent call last)" in bug.stderr
    assert bug.stderr.rstrip().endswith("ValueError: injected bug")
    assert "error: injected bug" not in bug.stderr


# ----------------------------------------------------------------------------------------------
# info, plot, movie, export
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory: pytest.TempPathFactory, env: dict[str, str]) -> Path:
    folder = tmp_path_factory.mktemp("fast")
    case = folder / "fast.toml"
    case.write_text(dumps(FAST_CASE))
    proc = fiberrs("run", case, env=env)
    assert proc.returncode == 0, proc.stderr
    return folder / "fast.h5"


def test_info(fast_run: Path, env: dict[str, str]) -> None:
    proc = fiberrs("info", fast_run, env=env)
    assert proc.returncode == 0
    for text in ("completed", "[solver statistics]", "n_steps", "[analysis summary]", "Be = 50.0"):
        assert text in proc.stdout
    assert "[obstacle solver]" in proc.stdout and "dense" in proc.stdout
    data = json.loads(fiberrs("info", fast_run, "--json", env=env).stdout)
    assert data["status"] == "completed" and data["summary"]["n_frames"] == 21
    assert data["obstacle_mode"]["solver"] == "dense"
    missing = fiberrs("info", fast_run.with_name("nope.h5"), env=env)
    assert missing.returncode == 2 and "no such file" in missing.stderr
    no_traceback(missing)


@pytest.mark.parametrize("kind", ["trajectory", "chrono", "velocity", "tilt"])
def test_plot(kind: str, fast_run: Path, tmp_path: Path, env: dict[str, str]) -> None:
    fig = tmp_path / f"{kind}.png"
    proc = fiberrs("plot", fast_run, "--kind", kind, "-o", fig, env=env)
    assert proc.returncode == 0, proc.stderr
    assert fig.stat().st_size > 1000
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_movie(suffix: str, fast_run: Path, tmp_path: Path, env: dict[str, str]) -> None:
    movie = tmp_path / f"movie{suffix}"
    proc = fiberrs("movie", fast_run, "-o", movie, "--max-frames", "8", "--dpi", "40", env=env)
    assert proc.returncode == 0, proc.stderr
    written = Path(proc.stdout.split("wrote ", 1)[1].strip())
    assert written.stat().st_size > 1000


def test_export_xdmf(fast_run: Path, env: dict[str, str]) -> None:
    proc = fiberrs("export", fast_run, "--xdmf", env=env)
    assert proc.returncode == 0, proc.stderr
    assert fast_run.with_suffix(".xdmf").stat().st_size > 0


TWO_FIBERS: dict[str, Any] = {
    "scene": {},
    "fibers": [
        {"n_beads": 12, "length": 1.0, "Be": 50.0, "center": [0.1, 1.0]},
        {"n_beads": 12, "length": 1.0, "Be": 50.0, "center": [6.0, -1.0]},
    ],
    "obstacles": [
        {"type": "conformal", "K": 0.0, "width": 0.5, "bead_radius": 2.0 / 24, "touching": True}
    ],
    "run": {"t_end": 2.0, "n_frames": 11},
}


def test_info_shows_one_summary_per_fiber(tmp_path: Path, env: dict[str, str]) -> None:
    case = tmp_path / "two.toml"
    case.write_text(dumps(TWO_FIBERS))
    proc = fiberrs("run", case, env=env)
    assert proc.returncode == 0, proc.stderr
    info = fiberrs("info", tmp_path / "two.h5", env=env)
    assert info.returncode == 0, info.stderr
    assert "[analysis summary, fiber 0]" in info.stdout
    assert "[analysis summary, fiber 1]" in info.stdout
    data = json.loads(fiberrs("info", tmp_path / "two.h5", "--json", env=env).stdout)
    assert [s["fiber"] for s in data["summary"]] == [0, 1]
    assert data["summary"][1]["outcome"] == "no_contact"


def test_schema_lists_every_key_with_unit_and_range(env: dict[str, str]) -> None:
    proc = fiberrs("schema", env=env)
    assert proc.returncode == 0, proc.stderr
    for text in ("[fiber]", "[obstacle]", "[solver]", "[fibers]"):
        assert text in proc.stdout
    be = next(line for line in proc.stdout.splitlines() if line.strip().startswith("Be "))
    assert "100.0" in be and "> 0" in be and "W L^3 / EI" in be
    schema = json.loads(fiberrs("schema", "--json", env=env).stdout)
    assert schema["$defs"]["FiberTable"]["properties"]["Be"]["range"] == "> 0"


def test_plot_flow_draws_the_disturbed_flow(tmp_path: Path, env: dict[str, str]) -> None:
    data = with_changes(FAST_CASE, fiber__Dy_over_L=1.0, run__t_end=1.0, run__n_frames=6)
    data["flow"] = {"kind": "uniform", "velocity": [0.0, -0.5, 0.0]}
    case = tmp_path / "flow.toml"
    case.write_text(dumps(data))
    assert fiberrs("run", case, env=env).returncode == 0
    fig = tmp_path / "flow.png"
    proc = fiberrs("plot", tmp_path / "flow.h5", "--kind", "flow", "-o", fig, env=env)
    assert proc.returncode == 0, proc.stderr
    assert fig.stat().st_size > 10_000
    quiet = tmp_path / "quiet.toml"
    quiet.write_text(dumps(with_changes(FAST_CASE, run__t_end=1.0, run__n_frames=3)))
    assert fiberrs("run", quiet, env=env).returncode == 0
    none = fiberrs("plot", tmp_path / "quiet.h5", "--kind", "flow", env=env)
    assert none.returncode == 2 and "no flow to draw" in none.stderr
    no_traceback(none)
