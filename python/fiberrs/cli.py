"""The ``fiberrs`` command line: a thin layer over :mod:`fiberrs.config`, :mod:`fiberrs.runner`,
:mod:`fiberrs.io` and :mod:`fiberrs.movie`.

Commands: ``demo``, ``init``, ``validate``, ``run``, ``info``, ``check``, ``plot``, ``movie``,
``export``, ``sweep``, ``ensembles`` (``fiberrs COMMAND --help`` for each). User mistakes (bad
case files, existing outputs, missing files, invalid parameters, problems too big for the
machine) print ``error: ...`` without a traceback and exit with status 2; any other exception is
a bug and is shown with its traceback. A failed run exits 3, an interrupted one 130, ``check``
of a damaged file 4. Every command that reads a run file validates it first: a damaged one is
``error: FILE: damaged run file: DATASET: what is wrong`` (each problem on a line), never a
result. Log messages go to standard error under the ``fiberrs`` logger (``-v`` for more, ``-q``
for less).
"""

from __future__ import annotations

import functools
import json
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import click

from ._dependencies import MissingDependencyError
from .model.errors import INPUT_ERRORS, TooLargeError

log = logging.getLogger("fiberrs")

F = TypeVar("F", bound=Callable[..., Any])

#: Exit statuses.
EXIT_USER_ERROR = 2
EXIT_FAILED = 3
EXIT_DAMAGED = 4
EXIT_INTERRUPTED = 130


class UserError(click.ClickException):
    """A mistake of the user: printed as ``error: ...``, exit status 2, no traceback."""

    exit_code = EXIT_USER_ERROR

    def show(self, file: Any = None) -> None:
        """Print the message as one line, ``error: ...``, on standard error."""
        click.echo(f"error: {self.format_message()}", err=True)


def _user_errors(func: F) -> F:
    """Turn the exceptions a user can cause into :class:`UserError` (one line, exit status 2):
    bad input (:data:`fiberrs.errors.INPUT_ERRORS`), a missing optional package (the message
    names its extra), missing or existing files and other operating-system errors, and problems
    the core refuses as too big for the machine. Any other exception is a bug and propagates
    with its traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except INPUT_ERRORS as exc:
            raise UserError(str(exc)) from None
        except MissingDependencyError as exc:  # an optional package, with its install hint
            raise UserError(str(exc)) from None
        except BrokenPipeError:
            raise
        except OSError as exc:  # FileExistsError, FileNotFoundError, permissions, disk full
            raise UserError(str(exc)) from None
        except TooLargeError as exc:  # a problem too big for this machine, refused up front
            raise UserError(f"the problem is too big for this machine: {exc}") from None

    return wrapper  # type: ignore[return-value]


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = (
        logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    )
    logger = logging.getLogger("fiberrs")
    logger.setLevel(level)
    if not any(getattr(h, "_fiberrs_cli", False) for h in logger.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("fiberrs: %(levelname)s: %(message)s"))
        handler._fiberrs_cli = True  # type: ignore[attr-defined]
        logger.addHandler(handler)
        logger.propagate = False


def _version() -> str:
    from ._version import package_version

    return package_version()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(_version(), "-V", "--version", prog_name="fiberrs")
@click.option("-v", "--verbose", count=True, help="More log messages (-vv for debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors.")
def cli(verbose: int, quiet: bool) -> None:
    """fiberrs: flexible fibers settling past obstacles in Stokes flow.

    Start with `fiberrs demo`, or `fiberrs init > case.toml`, edit it, then
    `fiberrs run case.toml`.
    """
    _setup_logging(verbose, quiet)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def _describe_cell(cf: Any) -> str:
    """The ``[cell]`` of a case file in one clause (``"; DLD cell: spacing 2, row shift 0.1,
    depth 0.3, Ewald tolerance 1e-10"``), empty without one."""
    if cf.cell is None:
        return ""
    cell = cf.cell.build()
    return f"; {cell.describe()}, Ewald tolerance {cf.cell.ewald_tolerance:g}"


def _describe(cf: Any) -> str:
    run = cf.run
    unit = "" if cf.is_scene else " T"
    cadence = f"t_end = {run.t_end:g}{unit}, {run.frame_count} frames, {cf.solver.integrator} BDF"
    cell = _describe_cell(cf)
    kt = (cf.scene.kT if cf.scene is not None else 0.0) if cf.is_scene else cf.table("fiber").kT
    if kt > 0:  # a stochastic run (SPEC §13)
        cadence = f"t_end = {run.t_end:g}{unit}, {run.frame_count} frames, Brownian dt = "
        cadence += f"{cf.solver.dt:g}{unit}" if cf.solver.dt is not None else "(not given)"
    if cf.is_scene:
        n_obs = len(cf.obstacles or [])
        thermal = f"; kT = {kt:g}, seed {cf.scene.seed}" if kt > 0 else ""
        return (
            f"scene with {cf.n_fibers} fiber(s), {n_obs} obstacle entr(ies){cell}{thermal}; "
            f"{cadence}"
        )
    p = cf.case_parameters()
    thermal = f"; {cf.to_case().describe_thermal()}" if kt > 0 else ""
    return (
        f"Case N_F = {p['n_beads']}, Be = {p['Be']:g}, xi = {p['xi']:g}, K = {p['K']:g}, "
        f"alpha = {p['alpha']:g}, D = ({p['Dx_over_L']:g}, {p['Dy_over_L']:g}) L{cell}{thermal}; "
        f"{cadence}"
    )


def _finish_run(res: Any, out: Path) -> None:
    """Print a run's outcome and exit with the status's code."""
    span = f"t = {res.times[0]:g} .. {res.times[-1]:g}" if res.n_frames else "no frames"
    click.echo(f"wrote {out}: {res.status}, {res.n_frames} frames ({span})")
    if res.status == "failed":
        click.echo(f"error: the run failed: {res.message}", err=True)
        sys.exit(EXIT_FAILED)
    if res.status == "interrupted":
        click.echo(f"{res.message}; continue with --resume", err=True)
        sys.exit(EXIT_INTERRUPTED)


def _integrator_option(func: F) -> F:
    return click.option(
        "--integrator",
        type=click.Choice(["scipy", "rust"]),
        default=None,
        help="Time integrator (default: the file's [solver] integrator): scipy's BDF, the "
        "reference, or the Rust-native BDF (faster, same method).",
    )(func)


def _progress_option(func: F) -> F:
    return click.option(
        "--progress/--no-progress",
        default=None,
        help="Progress bar (default: only on a terminal).",
    )(func)


# ----------------------------------------------------------------------------------------------
# commands
# ----------------------------------------------------------------------------------------------


@cli.command()
@click.option(
    "-o",
    "--output-dir",
    "output_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("fiberrs-demo"),
    show_default=True,
    help="Directory for the case file, trajectory and figure.",
)
@_progress_option
@_user_errors
def demo(output_dir: Path, progress: bool | None) -> None:
    """Run the built-in case (paper Set I, a gliding event) and plot it.

    Writes DIR/set1-gliding.toml (the case), DIR/set1-gliding.h5 (the trajectory) and
    DIR/set1-gliding.png (a figure); existing demo files are replaced.
    """
    from .casefile.config import DEFAULT_TEMPLATE, parse_case_toml, template
    from .run.runner import run_to_file
    from .viz.movie import plot_figure

    output_dir.mkdir(parents=True, exist_ok=True)
    name = DEFAULT_TEMPLATE
    text = template(name)
    cf = parse_case_toml(text, name)
    case_path = output_dir / f"{name}.toml"
    h5_path = output_dir / f"{name}.h5"
    fig_path = output_dir / f"{name}.png"
    replaced = [p for p in (case_path, h5_path, fig_path) if p.exists()]
    case_path.write_text(text, encoding="utf-8")
    click.echo(f"running {name}: {_describe(cf)}")
    res = run_to_file(cf, h5_path, overwrite=True, progress=progress)
    if res.status != "completed":
        _finish_run(res, h5_path)
    fig = plot_figure(res, ["chrono", "trajectory", "velocity", "tilt"], title=cf.meta.description)
    fig.savefig(fig_path, dpi=120)
    from .analysis.observables import summary

    outcome = cast(dict[str, Any], summary(res, friction=False))["outcome"]
    click.echo(f"outcome: {outcome} (wall time {res.stats.wall_time:.1f} s)")
    for p, what in ((case_path, "case file"), (h5_path, "trajectory (HDF5)"), (fig_path, "figure")):
        note = " (replaced)" if p in replaced else ""
        click.echo(f"wrote {p.resolve()}  [{what}]{note}")
    click.echo(
        f"next: fiberrs info {h5_path}; fiberrs movie {h5_path} -o {output_dir / 'movie.mp4'}"
    )


@cli.command()
@click.option(
    "--case",
    "name",
    default="set1-gliding",
    show_default=True,
    help="Template name (see --list).",
)
@click.option("--list", "list_", is_flag=True, help="List the template names and exit.")
@_user_errors
def init(name: str, list_: bool) -> None:
    """Print a commented case-file template to standard output.

    fiberrs init --case set2-trapping > case.toml
    """
    from .casefile.config import TEMPLATES, template

    if list_:
        for key, (desc, _make) in TEMPLATES.items():
            click.echo(f"{key:16s} {desc}")
        return
    click.echo(template(name), nl=False)


@cli.command()
@click.argument("cases", nargs=-1, required=True, type=click.Path(path_type=Path))
@_user_errors
def validate(cases: tuple[Path, ...]) -> None:
    """Check case files (schema, ranges and geometry) without running them.

    Prints one line per file (the case, its [cell] if any, the run); each problem is printed
    as FILE: key.path: message. Exits 2 if any file is invalid. The geometry of a Case is
    checked with a straight fiber at the release point (no equilibrium shape is computed);
    `fiberrs run` checks the exact shape again.
    """
    from .casefile.config import ConfigError, load_case_toml

    bad = 0
    for path in cases:
        try:
            cf = load_case_toml(path, check=True)
        except ConfigError as exc:
            bad += 1
            for line in exc.errors:
                click.echo(f"{path}: error: {line}", err=True)
            continue
        note = "" if cf.is_scene else "; geometry checked with a straight fiber"
        click.echo(f"{path}: ok ({_describe(cf)}{note})")
    if bad:
        sys.exit(EXIT_USER_ERROR)


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="The JSON schema instead of the table.")
def schema(as_json: bool) -> None:
    """Every case-file table and key: type, default, unit, allowed range, description.

    Generated from the parameter model (fiberrs.params), like the validation itself.
    """
    from .casefile.schema import json_schema, reference_rows

    if as_json:
        click.echo(json.dumps(json_schema(), indent=2, default=str))
        return
    for table, rows in reference_rows().items():
        click.echo(f"[{table}]")
        for r in rows:
            click.echo(f"  {r.key:22s} {r.type:8s} {r.default:>14s} {r.unit:>14s}  {r.description}")
        click.echo("")


@cli.command()
@click.argument("case", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Run file (default: CASE with the suffix .h5).",
)
@click.option("--resume", is_flag=True, help="Continue OUT from its last complete frame.")
@click.option("--overwrite", is_flag=True, help="Replace an existing OUT.")
@_integrator_option
@_progress_option
@_user_errors
def run(
    case: Path,
    output: Path | None,
    resume: bool,
    overwrite: bool,
    integrator: str | None,
    progress: bool | None,
) -> None:
    """Run a case file and write its trajectory to an HDF5 run file.

    A case file with a [cell] table runs in a periodic cell (kind = "dld", "sorting", "cubic",
    "box" or "vectors"; see `fiberrs schema`). The file is written frame by frame, so a killed
    run keeps every frame so far; Ctrl-C or SIGTERM stop cleanly (status "interrupted");
    --resume continues either.
    """
    from .casefile.config import load_case_toml
    from .run.runner import run_to_file

    if resume and overwrite:
        raise click.UsageError("--resume and --overwrite are mutually exclusive")
    out = output if output is not None else case.with_suffix(".h5")
    cf = load_case_toml(case)
    if integrator is not None:
        cf = cf.with_integrator(integrator)
    log.info("case %s: %s", case, _describe(cf))
    if cf.cell is not None:  # a periodic run says so up front
        click.echo(f"periodic cell: {_describe_cell(cf).removeprefix('; ')}")
    res = run_to_file(cf, out, resume=resume, overwrite=overwrite, progress=progress)
    _finish_run(res, out)


def _suspension_info(runfile: Path, as_json: bool) -> None:
    """``fiberrs info --suspension``: the collective analysis of a run file."""
    from .analysis.collective import fiber_table, suspension_summary
    from .run.runfile import load

    res = load(runfile)
    if res.n_frames < 2:
        raise click.ClickException(f"{runfile}: needs at least 2 frames, has {res.n_frames}")
    table = fiber_table(res)
    summ = suspension_summary(res, table=table)
    if as_json:
        rows = json.loads(table.to_json(orient="records"))
        click.echo(json.dumps({"summary": summ, "fibers": rows}, indent=2, default=str))
        return
    click.echo("[suspension summary]")
    for key, v in summ.items():
        if v is not None:
            click.echo(f"  {key:32s} {v:.6g}" if isinstance(v, float) else f"  {key:32s} {v}")
    click.echo("\n[fibers]")
    click.echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


@cli.command()
@click.argument("runfile", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option(
    "--suspension",
    "suspension_view",
    is_flag=True,
    help="Analyse the run as a suspension (fiberrs.collective): its summary (outcome fractions, "
    "lateral displacement statistics, settling speed, encounters) and one row per fiber, in "
    "place of the per-fiber summaries.",
)
@_user_errors
def info(runfile: Path, as_json: bool, suspension_view: bool) -> None:
    """Show a run file: case, status, provenance, solver statistics and analysis summary."""
    from .run.runfile import read_run

    rf = read_run(runfile)
    if suspension_view:
        _suspension_info(runfile, as_json)
        return
    summaries = list(rf.fiber_summaries or [])
    if not summaries and rf.n_frames >= 2:
        from .analysis.observables import summary as make_summary
        from .run.runfile import load

        try:
            made = make_summary(load(runfile))
        except Exception as exc:  # noqa: BLE001 - informative only
            log.warning("no analysis summary: %s", exc)
        else:
            summaries = made if isinstance(made, list) else [made]
    summary: Any = summaries[0] if len(summaries) == 1 else (summaries or None)
    span = [float(rf.times[0]), float(rf.times[-1])] if rf.n_frames else None
    data = {
        "file": str(runfile),
        "status": rf.status,
        "message": rf.message,
        "n_frames": rf.n_frames,
        "n_frames_planned": int(rf.frame_times.size),
        "time_span": span,
        "n_fiber_beads": int(rf.positions.shape[1]),
        "n_obstacle_beads": int(rf.obstacle_radii.size),
        "provenance": rf.provenance,
        "solver_stats": rf.stats,
        "obstacle_mode": rf.obstacle_mode,
        "summary": summary,
        "case_toml": rf.case_toml,
    }
    if as_json:
        click.echo(json.dumps(data, indent=2, default=str))
        return
    click.echo(f"file      {runfile}")
    status = rf.status + (f" ({rf.message})" if rf.message else "")
    if rf.status == "running":
        status += " -- not closed: killed, or still running; `fiberrs run CASE --resume`"
    click.echo(f"status    {status}")
    click.echo(
        f"frames    {rf.n_frames} of {rf.frame_times.size}"
        + (f", t = {span[0]:g} .. {span[1]:g}" if span else "")
    )
    click.echo(f"beads     {data['n_fiber_beads']} fiber, {data['n_obstacle_beads']} obstacle")
    click.echo("\n[provenance]")
    for k, text in rf.provenance.items():
        click.echo(f"  {k:16s} {text}")
    click.echo("\n[solver statistics]")
    for k, v in rf.stats.items():
        click.echo(f"  {k:16s} {v:.4g}" if isinstance(v, float) else f"  {k:16s} {v}")
    if rf.obstacle_mode:
        click.echo("\n[obstacle solver]")
        for k, mode in rf.obstacle_mode.items():
            click.echo(f"  {k:22s} {mode:.4g}" if isinstance(mode, float) else f"  {k:22s} {mode}")
    for i, one in enumerate(summaries):
        title = "analysis summary" + (f", fiber {i}" if len(summaries) > 1 else "")
        click.echo(f"\n[{title}]")
        for key, v in one.items():
            if v is not None and key != "fiber":
                click.echo(f"  {key:24s} {v:.6g}" if isinstance(v, float) else f"  {key:24s} {v}")
    click.echo("\n[case]")
    for line in rf.case_toml.strip().splitlines():
        click.echo(f"  {line}")


@cli.command()
@click.argument("runfile", type=click.Path(path_type=Path))
@_user_errors
def check(runfile: Path) -> None:
    """Check a run file: intact, or damaged and what of it can be recovered.

    Validates everything a reader needs (the case, the shapes against it, the radii and the
    obstacle, every frame: readable, finite, at the planned times; the status against the
    frames present) and prints what is intact. Exits 0 for an intact file, 4 for a damaged one
    whose intact frames can be recovered (fiberrs.load(FILE, recover=True) reads them,
    `fiberrs run CASE -o FILE --resume` continues from the last one, keeping the damaged file
    as FILE.damaged), and 2 when nothing can be recovered (the message says why).
    """
    from .run.runfile import read_run

    rf = read_run(runfile, recover=True)
    planned = rf.frame_times.size
    span = f" (t = {rf.times[0]:g} .. {rf.times[-1]:g})" if rf.n_frames else ""
    frames = f"{rf.n_frames} of {planned} planned frames{span}"
    if not rf.damage:
        note = " (not closed: killed, or still running)" if rf.status == "running" else ""
        click.echo(f"{runfile}: intact: {rf.status}{note}, {frames}")
        return
    recorded = f'recorded status "{rf.recorded_status}"' if rf.recorded_status else "no status"
    click.echo(f"{runfile}: damaged ({recorded}, {rf.n_stored} frame times stored)")
    for d in rf.damage:
        click.echo(f"  {d}")
    if rf.n_frames:
        click.echo(
            f"{runfile}: recoverable: {frames} intact; fiberrs.load(FILE, recover=True) reads "
            "them, `fiberrs run CASE -o FILE --resume` continues from the last one"
        )
    else:
        click.echo(
            f"{runfile}: no intact frame (the header is intact); `fiberrs run CASE -o FILE "
            "--resume` starts the run again"
        )
    sys.exit(EXIT_DAMAGED)


@cli.command()
@click.argument("runfile", type=click.Path(path_type=Path))
@click.option(
    "--kind",
    type=click.Choice(["trajectory", "chrono", "velocity", "tilt", "flow", "suspension", "all"]),
    default="chrono",
    show_default=True,
    help="What to draw (all: a 2x2 figure of the first four; flow: streamlines of the "
    "disturbed ambient flow around the obstacle with the trajectory; suspension: every fiber "
    "and its path coloured by outcome).",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Figure file, any matplotlib format (default: RUNFILE_KIND.png).",
)
@click.option("--dpi", type=click.IntRange(20, 1200), default=150, show_default=True)
@_user_errors
def plot(runfile: Path, kind: str, output: Path | None, dpi: int) -> None:
    """Plot a run file (trajectory, chronophotography, velocity, tilt or flow)."""
    from .run.runfile import load
    from .viz.movie import plot_figure

    res = load(runfile)
    if res.n_frames < 1:
        raise UserError(f"{runfile} holds no frames yet")
    kinds = ["chrono", "trajectory", "velocity", "tilt"] if kind == "all" else [kind]
    out = output if output is not None else runfile.with_name(f"{runfile.stem}_{kind}.png")
    fig = plot_figure(res, kinds)
    try:
        fig.savefig(out, dpi=dpi)
    except ValueError as exc:  # unknown format
        raise UserError(f"cannot write {out}: {exc}") from None
    click.echo(f"wrote {out}")


@cli.command()
@click.argument("runfile", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="MOVIE.mp4 (ffmpeg) or MOVIE.gif (Pillow).",
)
@click.option("--fps", type=click.IntRange(1, 240), default=20, show_default=True)
@click.option("--dpi", type=click.IntRange(20, 600), default=100, show_default=True)
@click.option(
    "--max-frames",
    type=click.IntRange(1, 100000),
    default=300,
    show_default=True,
    help="Subsample to at most this many frames.",
)
@_user_errors
def movie(runfile: Path, output: Path, fps: int, dpi: int, max_frames: int) -> None:
    """Make a movie of a run file."""
    from .run.runfile import load
    from .viz.movie import make_movie

    res = load(runfile)
    if res.n_frames < 1:
        raise UserError(f"{runfile} holds no frames yet")
    out = make_movie(res, output, fps=fps, dpi=dpi, max_frames=max_frames)
    click.echo(f"wrote {out}")


@cli.command()
@click.argument("runfile", type=click.Path(path_type=Path))
@click.option("--xdmf", is_flag=True, help="Write an XDMF sidecar for ParaView / VisIt.")
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Sidecar file (default: RUNFILE with the suffix .xdmf).",
)
@_user_errors
def export(runfile: Path, xdmf: bool, output: Path | None) -> None:
    """Export a run file for other tools (--xdmf: ParaView opens FILE.xdmf directly)."""
    from .run.runfile import write_xdmf

    if not xdmf:
        raise click.UsageError("choose an export format: --xdmf")
    out = write_xdmf(runfile, output)
    click.echo(f"wrote {out} (open it in ParaView; it reads {runfile})")


@cli.command()
@click.argument("sweepfile", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--store",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Store directory (one sub-directory per run; re-use it to resume).",
)
@click.option(
    "--workers",
    type=click.IntRange(1),
    default=None,
    help="Local worker processes (default: one per core).",
)
@click.option(
    "--scheduler",
    default=None,
    help="A dask scheduler address (tcp://host:8786) or scheduler file, instead of --workers.",
)
@click.option("--rerun-failed", is_flag=True, help="Run the runs recorded as failed again.")
@click.option(
    "--table",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table here (.parquet or .csv).",
)
@_integrator_option
@_progress_option
@_user_errors
def sweep(
    sweepfile: Path,
    store: Path,
    workers: int | None,
    scheduler: str | None,
    rerun_failed: bool,
    table: Path | None,
    integrator: str | None,
    progress: bool | None,
) -> None:
    """Run a parameter sweep file (a case file plus [grid] or [[points]]) into a store.

    Grid keys are Case keywords (Be, K, ewald_tolerance, ...) or keys of the [cell], [wall]
    and [flow] tables as table.key (cell.row_shift, cell.spacing, wall.point, ...), set in
    the base file's table.

    Finished runs in the store are skipped, killed ones resumed, failed ones recorded and
    left alone (--rerun-failed runs them again). Writes STORE/table.parquet (one row per run).
    Exits 0 once every run is completed or failed, 3 if some could not be run.
    """
    from .sweep.sweeps import sweep_from_toml

    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers and --scheduler are mutually exclusive")
    res = sweep_from_toml(
        sweepfile,
        store,
        executor=scheduler,
        workers=workers,
        rerun_failed=rerun_failed,
        progress=progress,
        integrator=integrator,
    )
    counts = res.counts
    done = ", ".join(f"{counts[k]} {k}" for k in sorted(counts))
    click.echo(
        f"{len(res.table)} runs ({res.n_skipped} already in the store): {done}; "
        f"table {res.store / 'table.parquet'}"
    )
    for _, row in res.failed.iterrows():
        click.echo(f"failed {row['run_id']}: {row['message']}", err=True)
    if table is not None:
        if table.suffix == ".csv":
            res.table.to_csv(table, index=False)
        else:
            res.to_parquet(table)
        click.echo(f"wrote {table}")
    if counts.get("pending", 0) or counts.get("interrupted", 0):
        sys.exit(EXIT_FAILED)


@cli.command()
@click.argument("store", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--over",
    default="seed",
    show_default=True,
    help="The sweep axis whose runs form one ensemble (the others group them).",
)
@click.option(
    "--depth",
    type=float,
    default=None,
    help="Also the first-passage time this far below the obstacles (L; reads the run files).",
)
@click.option(
    "--speed-tol",
    type=click.FloatRange(0.0, min_open=True),
    default=None,
    help="Reclassify the runs with this speed_tol (V_perp; reads the run files): above the "
    "noise's frame-difference speed, so that trapped means held (fiberrs.analysis.classify).",
)
@click.option(
    "--window",
    type=click.FloatRange(0.0, min_open=True),
    default=None,
    help="Reclassify the runs with this window (T; reads the run files).",
)
@click.option(
    "--confidence",
    type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True),
    default=0.95,
    show_default=True,
    help="Confidence level of every interval.",
)
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table here (.csv or .parquet).",
)
@_user_errors
def ensembles(
    store: Path,
    over: str,
    depth: float | None,
    speed_tol: float | None,
    window: float | None,
    confidence: float,
    output: Path | None,
) -> None:
    """Statistics of a sweep's ensembles: the runs of STORE that differ only in --over.

    One row per ensemble (fiberrs.analysis.ensemble.ensemble_table): the trapping probability
    with its Wilson interval, the Kaplan-Meier median residence time (runs still held at the
    end are censored) with its interval, the mean lateral shift of the runs that glided with
    its t interval, and with --depth the median first-passage time.
    """
    from .sweep.sweeps import load_sweep

    options = {k: v for k, v in (("speed_tol", speed_tol), ("window", window)) if v is not None}
    tab = load_sweep(store).ensembles(
        over, depth=depth, summary_options=options or None, confidence=confidence
    )
    click.echo(tab.to_string(index=False))
    if output is not None:
        if output.suffix == ".csv":
            tab.to_csv(output, index=False)
        else:
            tab.to_parquet(output, index=False)
        click.echo(f"wrote {output}")


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point (``fiberrs``)."""
    try:
        cli.main(args=argv, prog_name="fiberrs")
    except BrokenPipeError:  # e.g. `fiberrs info RUN | head`
        sys.stderr.close()
        sys.exit(0)


if __name__ == "__main__":
    main()
