"""The store of a sweep on disk, and the task a worker executes.

A store is a directory: ``sweep.json`` (the last sweep written to it: its axes, run ids and
input columns), ``table.parquet`` and one directory per run, ``runs/RUN_ID``, holding the run's
``case.toml``, its run file ``run.h5``, its record ``summary.json`` (status, message, analysis
summary, timings) and ``attempts.log`` (one line per execution: time and ``host:pid``). Every
file is replaced atomically, and a run directory is locked (``fcntl.flock`` on ``.lock``) while a
worker runs it, so two sweeps sharing a store never compute the same run at once
(docs/sweeps.md, "The store").

:func:`execute_run` is what every engine runs for one run; it never raises for a failing run.
This module imports neither the engines nor :mod:`fiberrs.sweep`.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import os
import socket
import tempfile
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeGuard

from ..casefile.config import parse_case_toml
from ..run.runfile import read_run
from ..run.runner import RunFileError, keep_damaged, run_to_file

if TYPE_CHECKING:
    from .spec import RunSpec

log = logging.getLogger("fiberrs")

__all__ = [
    "FINAL_STATUSES",
    "RUNFILE",
    "TABLE",
    "atomic_write",
    "execute_run",
    "is_done",
    "new_record",
    "now",
    "pending_runs",
    "read_record",
    "read_sweep_meta",
    "replacing",
    "run_dir",
    "write_record",
    "write_sweep_meta",
]

#: Statuses a run keeps until it is asked to run again (``failed`` only with ``rerun_failed``).
FINAL_STATUSES = ("completed", "failed")
#: File names in a run directory, and in the store.
SUMMARY = "summary.json"
RUNFILE = "run.h5"
CASEFILE = "case.toml"
ATTEMPTS = "attempts.log"
LOCK = ".lock"
SWEEP_FILE = "sweep.json"
TABLE = "table.parquet"


def run_dir(store: str | Path, rid: str) -> Path:
    """The directory of run ``rid`` in ``store``."""
    return Path(store) / "runs" / rid


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary file in ``path``'s directory that replaces ``path`` (rename) when the block
    ends, or is removed if it raises: ``path`` is always the old file or the complete new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` (mode 0644, flushed to disk) through :func:`replacing`."""
    with replacing(path) as tmp:
        os.chmod(tmp, 0o644)
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())


def read_record(rdir: Path) -> dict[str, Any] | None:
    """The record of the run in ``rdir`` (``None`` if there is none or it cannot be read)."""
    try:
        return json.loads((rdir / SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def write_record(rdir: Path, record: dict[str, Any]) -> None:
    """Replace the record of the run in ``rdir``."""
    atomic_write(rdir / SUMMARY, json.dumps(record, indent=1, allow_nan=False))


def is_done(record: dict[str, Any] | None, rerun_failed: bool) -> TypeGuard[dict[str, Any]]:
    """Whether a run with this record is not to run again: completed, or failed and not
    ``rerun_failed``."""
    status = record.get("status") if record else None
    return status == "completed" or (status == "failed" and not rerun_failed)


def _trusted(rdir: Path, record: dict[str, Any] | None, rerun_failed: bool) -> bool:
    """:func:`is_done`, and for a completed run its run file sound too (validated by
    :func:`~fiberrs.run.runfile.read_run`): a completed record whose file is missing or
    damaged runs again (resumed from the file's intact frames), never counted completed."""
    if not is_done(record, rerun_failed):
        return False
    if record.get("status") != "completed":
        return True
    try:
        rf = read_run(rdir / RUNFILE)
    except (RunFileError, OSError) as exc:
        log.warning(
            "%s: recorded completed, but its run file cannot be trusted (%s); running it again",
            rdir.name,
            str(exc).splitlines()[0],
        )
        return False
    return rf.status == "completed"


def _count_attempts(rdir: Path) -> int:
    try:
        with open(rdir / ATTEMPTS, encoding="utf-8") as fh:
            return sum(1 for line in fh if line.strip())
    except OSError:
        return 0


def now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def new_record(
    rid: str,
    point: dict[str, Any],
    status: str,
    message: str,
    rdir: Path,
    *,
    summary: Any = None,
    wall_time: float = 0.0,
    elapsed: float = 0.0,
    resumed: bool = False,
    worker: str = "",
) -> dict[str, Any]:
    """A run's record: its status and message, grid ``point``, analysis ``summary``, solver
    ``wall_time`` and ``elapsed`` time of the execution (s), the number of attempts so far (from
    ``rdir``'s attempts log), whether it was ``resumed``, the ``worker`` and the time now."""
    return {
        "run_id": rid,
        "status": status,
        "message": message,
        "point": point,
        "summary": summary,
        "wall_time": wall_time,
        "elapsed": elapsed,
        "attempts": _count_attempts(rdir),
        "resumed": resumed,
        "worker": worker,
        "finished_at": now(),
    }


@contextlib.contextmanager
def _run_lock(rdir: Path) -> Iterator[None]:
    """Hold an exclusive lock on the run directory (released when the process dies)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(rdir / LOCK, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _read_h5_summary(
    path: Path,
) -> tuple[dict[str, Any] | list[dict[str, Any]] | None, dict[str, Any]]:
    """The analysis summary and solver statistics stored in a run file (validated; a damaged
    file gives none)."""
    try:
        rf = read_run(path)
    except (RunFileError, OSError):
        return None, {}
    return rf.summary, rf.stats


def _start_attempt(rdir: Path, case_toml: str) -> str:
    """Write the run's case file (if it differs) and log an attempt; returns the worker name
    (``host:pid``)."""
    case_path = rdir / CASEFILE
    if not case_path.exists() or case_path.read_text(encoding="utf-8") != case_toml:
        atomic_write(case_path, case_toml)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    with open(rdir / ATTEMPTS, "a", encoding="utf-8") as fh:
        fh.write(f"{now()} {worker}\n")
    return worker


def _run_case(rdir: Path, rid: str, case_toml: str, retry_failed: bool) -> tuple[str, str, bool]:
    """Run the case into ``rdir/run.h5``, resuming a run file left by a killed attempt (unless
    the run failed before); ``(status, message, resumed)``, a failure as ``"failed"``."""
    h5 = rdir / RUNFILE
    try:
        cfg = parse_case_toml(case_toml, str(rdir / CASEFILE))
        if h5.exists() and not retry_failed:
            try:
                res = run_to_file(cfg, h5, resume=True, progress=False)
                return res.status, res.message, True
            except RunFileError as exc:
                kept = keep_damaged(h5)
                log.warning(
                    "%s: cannot resume (%s); starting again (the file is kept as %s)",
                    h5,
                    str(exc).splitlines()[0],
                    kept.name,
                )
        res = run_to_file(cfg, h5, overwrite=True, progress=False)
        return res.status, res.message, False
    except Exception as exc:  # noqa: BLE001 - recorded, never stops the sweep
        log.debug("run %s failed:\n%s", rid, traceback.format_exc())
        return "failed", f"{type(exc).__name__}: {exc}", False


def execute_run(
    store: str, rid: str, case_toml: str, point: dict[str, Any], rerun_failed: bool
) -> dict[str, Any]:
    """Run one case into ``store/runs/rid`` (the task a worker executes); returns its record.

    A run already done (:func:`is_done`) is left alone. Never raises for a failing run: the
    failure is recorded (``status = "failed"``).
    """
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    t0 = time.perf_counter()
    rdir = run_dir(store, rid)
    rdir.mkdir(parents=True, exist_ok=True)
    with _run_lock(rdir):
        old = read_record(rdir)
        if _trusted(rdir, old, rerun_failed):
            assert old is not None  # _trusted implies a record
            return old
        worker = _start_attempt(rdir, case_toml)
        retry_failed = old is not None and old.get("status") == "failed"
        status, message, resumed = _run_case(rdir, rid, case_toml, retry_failed)
        h5 = rdir / RUNFILE
        summary, stats = _read_h5_summary(h5) if h5.exists() else (None, {})
        record = new_record(
            rid,
            point,
            status,
            message,
            rdir,
            summary=summary,
            wall_time=float(stats.get("wall_time", 0.0)),
            elapsed=time.perf_counter() - t0,
            resumed=resumed,
            worker=worker,
        )
        write_record(rdir, record)
        return record


def pending_runs(
    store: Path, runs: list[RunSpec], rerun_failed: bool
) -> tuple[dict[str, dict[str, Any] | None], list[RunSpec]]:
    """``(records, todo)``: the record of every distinct run (``None`` where there is none
    yet) and the runs to execute (not :func:`is_done`)."""
    records: dict[str, dict[str, Any] | None] = {}
    todo: list[RunSpec] = []
    for r in runs:
        if r.run_id in records:
            continue
        rec = read_record(run_dir(store, r.run_id))
        if _trusted(run_dir(store, r.run_id), rec, rerun_failed):
            records[r.run_id] = rec
        else:
            records[r.run_id] = rec if rec and rec.get("status") not in FINAL_STATUSES else None
            todo.append(r)
    return records, todo


def write_sweep_meta(store: Path, meta: dict[str, Any]) -> None:
    """Record the sweep last written to ``store`` (``sweep.json``)."""
    atomic_write(store / SWEEP_FILE, json.dumps(meta, indent=1, default=str))


def read_sweep_meta(store: Path) -> dict[str, Any]:
    """The record of the sweep last written to ``store`` (``OSError``/``ValueError`` if there is
    none or it cannot be read)."""
    return json.loads((store / SWEEP_FILE).read_text(encoding="utf-8"))
