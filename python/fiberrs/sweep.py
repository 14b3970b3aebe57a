"""Parameter sweeps: many :class:`~fiberrs.Case` runs on a laptop or a cluster, into a resumable
store, summarised as one table (pandas / Parquet) and, for grids, an ``xarray.Dataset``.

The user guide is ``docs/sweeps.md``: grids and sweep files, the engines (the default local one
needs no ``if __name__ == "__main__":`` guard, and why it is built the way it is), SLURM
clusters, the store layout and the table's columns. The plots of Figs. 5 and 6 are in
:mod:`fiberrs.plotting` (re-exported here)."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import itertools
import json
import logging
import math
import os
import socket
import sys
import tempfile
import time
import traceback
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .case import Case, Scene
from .plotting import plot_phase_diagram, plot_trapping_map  # re-exported (they moved there)

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

    from .config import CaseFile

log = logging.getLogger("fiberrs")

__all__ = [
    "RunSpec",
    "SweepResult",
    "SweepSpec",
    "as_table",
    "case_runs",
    "expand_grid",
    "load_sweep",
    "load_sweep_toml",
    "numeric_column",
    "plot_phase_diagram",
    "plot_trapping_map",
    "run_cases",
    "run_id",
    "select_rows",
    "sweep",
    "sweep_from_toml",
    "trapping_counts",
]

#: Columns placed first in the table (after ``run_id`` and the Case parameters).
KEY_COLUMNS = (
    "status",
    "message",
    "outcome",
    "shift_delta_x",
    "shift_theta0",
    "shift_beta0",
    "residence_time",
    "friction_signed_at_max",
    "friction_abs_max",
    "wall_time",
    "elapsed",
    "attempts",
)
#: Columns that change from one execution to the next (left out when comparing sweeps).
TIMING_COLUMNS = ("wall_time", "elapsed", "attempts", "worker", "finished_at")
_FINAL = ("completed", "failed")
_SUMMARY = "summary.json"
_RUNFILE = "run.h5"
_CASEFILE = "case.toml"
_ATTEMPTS = "attempts.log"
_LOCK = ".lock"


# ----------------------------------------------------------------------------------------------
# Grid and run specifications
# ----------------------------------------------------------------------------------------------


def _plain(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _values(key: str, values: Any) -> list[Any]:
    """A grid axis: a sequence, a 1-D array, a scalar, or ``{start, stop, num}`` (linspace)."""
    if isinstance(values, Mapping):
        unknown = set(values) - {"start", "stop", "num"}
        if unknown or not {"start", "stop", "num"} <= set(values):
            raise ValueError(f"grid.{key}: a table must hold exactly start, stop and num")
        num = values["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ValueError(f"grid.{key}.num: must be an integer >= 1, got {num!r}")
        # 12 significant digits: 0.3, not 0.30000000000000004 (the run ids hash exact values)
        return [float(f"{x:.12g}") for x in np.linspace(values["start"], values["stop"], num)]
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        return [_plain(values)]
    out = [_plain(v) for v in values]
    if not out:
        raise ValueError(f"grid.{key}: must hold at least one value")
    return out


def _check_key(key: str, where: str) -> None:
    from .config import CASE_KEYS

    if key not in CASE_KEYS:
        allowed = ", ".join(sorted(CASE_KEYS))
        raise ValueError(f"{where}{key}: not a Case keyword (allowed: {allowed})")


def expand_grid(
    grid: Mapping[str, Any] | Sequence[Mapping[str, Any]],
) -> tuple[dict[str, list[Any]] | None, list[dict[str, Any]]]:
    """The points of a grid: ``(axes, points)``.

    A mapping ``{keyword: values}`` is a Cartesian grid: ``axes`` is ``{keyword: values}`` and
    the points run through the product (last key fastest). A sequence of mappings is a list of
    explicit points (``axes`` is ``None``). Keys must be :class:`~fiberrs.Case` keywords.
    """
    if isinstance(grid, Mapping):
        axes: dict[str, list[Any]] = {}
        for key, values in grid.items():
            _check_key(str(key), "grid.")
            axes[str(key)] = _values(str(key), values)
        keys = list(axes)
        points = [
            dict(zip(keys, combo, strict=True)) for combo in itertools.product(*axes.values())
        ]
        return axes, points
    if isinstance(grid, (str, bytes)) or not isinstance(grid, Sequence):
        raise TypeError("grid: expected a mapping {keyword: values} or a list of points")
    points = []
    for i, point in enumerate(grid):
        if not isinstance(point, Mapping):
            raise TypeError(f"points[{i}]: expected a mapping {{keyword: value}}")
        for key in point:
            _check_key(str(key), f"points[{i}].")
        points.append({str(k): _plain(v) for k, v in point.items()})
    if not points:
        raise ValueError("points: the sweep has no points")
    return None, points


def run_id(config: CaseFile) -> str:
    """The store name of a run: 16 hex digits of the SHA-256 of its canonical case file."""
    text = json.dumps(config.canonical(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its ``run_id``, grid ``point``, ``case`` (``None`` for a scene), case
    file and ``label`` (the name :func:`run_cases` was given for it, else ``""``)."""

    run_id: str
    point: dict[str, Any]
    case: Case | None
    config: CaseFile
    label: str = ""

    def toml(self) -> str:
        """The case file's TOML text (what the worker runs)."""
        return self.config.to_toml(comments=False)

    def columns(self) -> dict[str, Any]:
        """The run's input columns of the table: ``label`` (if any), then every Case parameter
        (arrays as ``"array"``), or for a scene ``n_fibers`` and ``n_obstacles``."""
        out: dict[str, Any] = {"label": self.label} if self.label else {}
        if self.case is not None:
            params = self.case.parameters()
        else:
            cfg = self.config
            params = {"n_fibers": len(cfg.fibers or []), "n_obstacles": len(cfg.obstacle_list())}
        for k, v in params.items():
            out[k] = "array" if isinstance(v, (list, np.ndarray)) else v
        return out


def _settings(cfg: CaseFile) -> dict[str, Any]:
    """The run and solver settings of a case file, as :func:`config_from_objects` keywords."""
    settings: dict[str, Any] = {
        "t_end": cfg.run.t_end,
        "rtol": cfg.solver.rtol,
        "atol": cfg.solver.atol,
        "max_step": cfg.solver.max_step,
        "planar": cfg.solver.planar,
    }
    if cfg.run.frame_interval is not None:
        settings["frame_interval"] = cfg.run.frame_interval
    else:
        settings["n_frames"] = cfg.run.frame_count
    return settings


@dataclasses.dataclass
class SweepSpec:
    """A sweep: the base case file (base Case plus run and solver settings) and the grid."""

    base: CaseFile
    grid: Mapping[str, Any] | Sequence[Mapping[str, Any]]
    name: str = ""

    def runs(self) -> tuple[dict[str, list[Any]] | None, list[RunSpec]]:
        """``(axes, runs)``: every point validated (``ValueError`` naming the point and key)."""
        from .config import ConfigError, config_from_objects

        axes, points = expand_grid(self.grid)
        base_case = self.base.to_case()
        cfg = self.base
        settings = _settings(cfg)
        specs: list[RunSpec] = []
        name = self.name or cfg.meta.name
        for i, point in enumerate(points):
            try:
                case = base_case.replace(**point)
                config = config_from_objects(
                    case,
                    name=name,
                    description=", ".join(f"{k} = {v}" for k, v in point.items()),
                    **settings,
                )
            except (ValueError, ConfigError) as exc:
                raise ValueError(f"grid point {i} {point}: {exc}") from None
            specs.append(RunSpec(run_id(config), point, case, config))
        if axes is not None:
            # the axis values as the Case normalised them (50 -> 50.0), for the xarray coords
            n = len(specs)
            stride = n
            for key, values in axes.items():
                stride //= len(values)
                axes[key] = [getattr(specs[j * stride].case, key) for j in range(len(values))]
        return axes, specs


def _base_config(
    base: Case | CaseFile,
    t_end: float | None,
    n_frames: int | None,
    frame_interval: float | None,
    rtol: float | None,
    atol: float | None,
    max_step: float | None,
    planar: bool | None,
    name: str,
) -> CaseFile:
    from .config import CaseFile, config_from_objects

    if isinstance(base, CaseFile):
        if base.is_scene:
            raise ValueError("base: a sweep varies a Case, not a scene")
        run = base.run
        solver = base.solver
        t = run.t_end if t_end is None else t_end
        if n_frames is None and frame_interval is None:
            n_frames, frame_interval = run.n_frames, run.frame_interval
            if n_frames is None and frame_interval is None:
                n_frames = run.frame_count
        return config_from_objects(
            base.to_case(),
            t_end=t,
            n_frames=n_frames,
            frame_interval=frame_interval,
            rtol=solver.rtol if rtol is None else rtol,
            atol=solver.atol if atol is None else atol,
            max_step=solver.max_step if max_step is None else max_step,
            planar=solver.planar if planar is None else planar,
            name=name or base.meta.name,
            description=base.meta.description,
        )
    if not isinstance(base, Case):
        raise TypeError(f"base: expected a Case or a CaseFile, got {type(base).__name__}")
    if t_end is None:
        raise ValueError("t_end: required (final time of every run, in T)")
    return config_from_objects(
        base,
        t_end=t_end,
        n_frames=n_frames,
        frame_interval=frame_interval,
        rtol=rtol,
        atol=atol,
        max_step=math.inf if max_step is None else max_step,
        planar=planar,
        name=name,
    )


def load_sweep_toml(path: str | Path) -> SweepSpec:
    """Read a sweep file: a case file plus ``[grid]`` or ``[[points]]`` (docs/sweeps.md).

    Raises :class:`~fiberrs.config.ConfigError` for a bad file (the case tables are checked as
    for ``fiberrs validate``) and ``ValueError`` naming the key for a bad grid.
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    from .config import ConfigError, case_file_from_dict

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(p)) from None
    grid = data.pop("grid", None)
    points = data.pop("points", None)
    if (grid is None) == (points is None):
        raise ConfigError("give exactly one of a [grid] table or [[points]] entries", str(p))

    base = case_file_from_dict(data, str(p))
    if base.is_scene:
        raise ConfigError("fiber: a sweep file describes a Case, not a scene", str(p))
    spec = SweepSpec(base=base, grid=grid if grid is not None else points, name=base.meta.name)
    try:
        spec.runs()
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc), str(p)) from None
    return spec


# ----------------------------------------------------------------------------------------------
# The store and the worker side
# ----------------------------------------------------------------------------------------------


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same directory + rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _read_record(run_dir: Path) -> dict[str, Any] | None:
    try:
        return json.loads((run_dir / _SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _count_attempts(run_dir: Path) -> int:
    try:
        with open(run_dir / _ATTEMPTS, encoding="utf-8") as fh:
            return sum(1 for line in fh if line.strip())
    except OSError:
        return 0


@contextlib.contextmanager
def _run_lock(run_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on the run directory (released when the process dies)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    with open(run_dir / _LOCK, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _read_h5_summary(path: Path) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """The analysis summary and solver statistics stored in a closed run file."""
    from .io import _attrs, open_run

    try:
        with open_run(path) as f:
            run = _attrs(f["parameters/run"])
            stats = _attrs(f["parameters/solver_stats"])
        text = run.get("summary_json") or ""
        return (json.loads(text) if text else None), stats
    except (OSError, KeyError, ValueError):
        return None, {}


def _execute(
    store: str, rid: str, case_toml: str, point: dict[str, Any], rerun_failed: bool
) -> dict[str, Any]:
    """Run one case into ``store/runs/rid`` (the task a worker executes); returns its record.

    Never raises for a failing run: the failure is recorded (``status = "failed"``).
    """
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    t0 = time.perf_counter()
    run_dir = Path(store) / "runs" / rid
    run_dir.mkdir(parents=True, exist_ok=True)
    with _run_lock(run_dir):
        old = _read_record(run_dir)
        if old is not None and (
            old.get("status") == "completed" or (old.get("status") == "failed" and not rerun_failed)
        ):
            return old
        case_path = run_dir / _CASEFILE
        if not case_path.exists() or case_path.read_text(encoding="utf-8") != case_toml:
            _atomic_write(case_path, case_toml)
        worker = f"{socket.gethostname()}:{os.getpid()}"
        with open(run_dir / _ATTEMPTS, "a", encoding="utf-8") as fh:
            fh.write(f"{_now()} {worker}\n")
        h5 = run_dir / _RUNFILE
        retry_failed = old is not None and old.get("status") == "failed"
        status, message = "failed", ""
        resumed = False
        try:
            from .config import parse_case_toml
            from .runner import RunFileError, run_to_file

            cfg = parse_case_toml(case_toml, str(case_path))
            res = None
            if h5.exists() and not retry_failed:
                try:
                    res = run_to_file(cfg, h5, resume=True, progress=False)
                    resumed = True
                except RunFileError as exc:
                    log.warning("%s: cannot resume (%s); starting again", h5, exc)
            if res is None:
                res = run_to_file(cfg, h5, overwrite=True, progress=False)
            status, message = res.status, res.message
        except Exception as exc:  # noqa: BLE001 - recorded, never stops the sweep
            status = "failed"
            message = f"{type(exc).__name__}: {exc}"
            log.debug("run %s failed:\n%s", rid, traceback.format_exc())
        summary, stats = _read_h5_summary(h5) if h5.exists() else (None, {})
        record: dict[str, Any] = {
            "run_id": rid,
            "status": status,
            "message": message,
            "point": point,
            "summary": summary,
            "wall_time": float(stats.get("wall_time", 0.0)),
            "elapsed": time.perf_counter() - t0,
            "attempts": _count_attempts(run_dir),
            "resumed": resumed,
            "worker": worker,
            "finished_at": _now(),
        }
        _atomic_write(run_dir / _SUMMARY, json.dumps(record, indent=1, allow_nan=False))
        return record


# ----------------------------------------------------------------------------------------------
# Engines
# ----------------------------------------------------------------------------------------------


def _worker_init() -> None:
    os.environ["RAYON_NUM_THREADS"] = "1"
    os.environ.setdefault("OMP_NUM_THREADS", "1")


_WORKER_ENV = {"RAYON_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


class _Engine:
    """Submit tasks and iterate over them as they finish (one interface for every executor)."""

    def __init__(self, submit: Any, as_completed: Any, close: Any = None, name: str = "") -> None:
        self.submit = submit
        self.as_completed = as_completed
        self._close = close
        self.name = name

    def close(self) -> None:
        if self._close is not None:
            self._close()


class _Done:
    """A finished 'future' of the serial engine."""

    def __init__(self, fn: Any, args: tuple[Any, ...]) -> None:
        self.fn, self.args = fn, args

    def result(self) -> Any:
        return self.fn(*self.args)

    def cancel(self) -> bool:
        return True


def _dask_engine(client: Any, owned: list[Any]) -> _Engine:
    from distributed import as_completed

    def submit(fn: Any, *args: Any) -> Any:
        key = f"fiberrs-run-{args[1]}-{uuid.uuid4().hex[:8]}"
        return client.submit(fn, *args, key=key, pure=False)

    def close() -> None:
        for obj in owned:
            with contextlib.suppress(Exception):
                obj.close()

    return _Engine(submit, lambda fs: as_completed(fs), close, name=f"dask {client}")


def _futures_engine(executor: Any, owned: bool) -> _Engine:
    import concurrent.futures as cf

    return _Engine(
        executor.submit,
        cf.as_completed,
        (lambda: executor.shutdown(wait=True, cancel_futures=True)) if owned else None,
        name=type(executor).__name__,
    )


def _process_pool(workers: int) -> Any:
    import concurrent.futures as cf
    import multiprocessing as mp

    return cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init
    )


class _LocalWorkers:
    """A dask cluster on this machine whose workers never import the user's ``__main__``.

    The scheduler runs in this process (a ``LocalCluster`` without workers); the workers run in
    one ``python -m distributed.cli.dask_worker`` process started with :mod:`subprocess`:
    ``workers`` single-threaded workers, each under a nanny that restarts it if it dies, with
    ``RAYON_NUM_THREADS = OMP_NUM_THREADS = 1`` and this process's ``fiberrs`` on their path.

    dask's own ``LocalCluster(processes=True)`` starts workers with multiprocessing's "spawn",
    which re-runs the user's script in each of them: a script that calls :func:`sweep` at its
    top level (no ``if __name__ == "__main__":``) then fails with ``Nanny failed to start``.
    Fresh interpreters started as a program have no such requirement.
    """

    #: Seconds to wait for the workers to register with the scheduler.
    START_TIMEOUT = 120.0

    def __init__(self, workers: int) -> None:
        import subprocess

        from distributed import LocalCluster

        self._proc: subprocess.Popen[bytes] | None = None
        self._logdir = tempfile.mkdtemp(prefix="fiberrs-workers-")
        self.cluster = LocalCluster(
            n_workers=0,
            host="127.0.0.1",
            scheduler_port=0,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        self.scheduler_address = str(self.cluster.scheduler_address)
        cmd = [
            sys.executable,
            "-m",
            "distributed.cli.dask_worker",
            self.scheduler_address,
            "--nworkers",
            str(workers),
            "--nthreads",
            "1",
            "--no-dashboard",
            "--death-timeout",
            "60",
        ]
        self._log = Path(self._logdir) / "workers.log"
        try:
            with open(self._log, "wb") as fh:
                self._proc = subprocess.Popen(
                    cmd,
                    env=_worker_environment(),
                    stdin=subprocess.DEVNULL,
                    stdout=fh,
                    stderr=subprocess.STDOUT,
                )
        except BaseException:
            self.close()
            raise

    def wait(self, client: Any, workers: int) -> None:
        """Return once ``workers`` workers are connected (``RuntimeError`` with their log if
        the worker process exits or they do not come within :attr:`START_TIMEOUT`)."""
        end = time.monotonic() + self.START_TIMEOUT
        while len(client.scheduler_info(n_workers=-1)["workers"]) < workers:
            assert self._proc is not None
            if self._proc.poll() is not None or time.monotonic() > end:
                what = (
                    f"exited with status {self._proc.returncode}"
                    if self._proc.returncode is not None
                    else f"did not connect within {self.START_TIMEOUT:g} s"
                )
                raise RuntimeError(f"the local dask workers {what}:\n{self.log_tail()}")
            time.sleep(0.1)

    def log_tail(self, n: int = 20) -> str:
        """The last ``n`` lines the worker process wrote."""
        try:
            lines = self._log.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def close(self) -> None:
        """Stop the workers (SIGTERM, then SIGKILL after 20 s) and the scheduler."""
        import shutil
        import subprocess

        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        with contextlib.suppress(Exception):
            self.cluster.close()
        shutil.rmtree(self._logdir, ignore_errors=True)


def _worker_environment() -> dict[str, str]:
    """The environment of local worker processes: this one's, single-threaded, with the
    directory this ``fiberrs`` was imported from first on ``PYTHONPATH`` (so that the workers
    import the same package, whichever way this process found it), and this process's dask
    configuration less the nannies' ``MALLOC_TRIM_THRESHOLD_``.

    dask sets ``MALLOC_TRIM_THRESHOLD_=65536`` in its workers by default, which turns off
    glibc's adaptive mmap threshold: every Jacobian-sized array (``(3 N)^2`` doubles, about a MB)
    is then mapped and unmapped afresh, and a run spends ~40% longer in the kernel
    (``benches/bench_sweep.py``; docs/sweeps.md).
    """
    import dask.config

    env = dict(os.environ)
    env.update(_WORKER_ENV)
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        env["DASK_INTERNAL_INHERIT_CONFIG"] = dask.config.serialize(dask.config.global_config)
    here = str(Path(__file__).resolve().parents[1])
    path = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([here, *(p for p in path if p != here)])
    return env


def _local_cluster(workers: int) -> tuple[Any, Any]:
    """``(cluster, client)``: a :class:`_LocalWorkers` cluster of ``workers`` single-threaded
    worker processes and a ``distributed.Client`` connected to it (close both)."""
    from distributed import Client

    cluster = _LocalWorkers(workers)
    try:
        client = Client(cluster.cluster)
        try:
            cluster.wait(client, workers)
        except BaseException:
            client.close()
            raise
    except BaseException:
        cluster.close()
        raise
    return cluster, client


def _check_not_bootstrapping() -> None:
    """Refuse to run in a process that multiprocessing is still starting ("spawn" or
    "forkserver" re-import the parent's ``__main__`` script there): a script that calls
    :func:`sweep` at its top level and uses a process pool would run its sweep again in each
    pool worker."""
    import multiprocessing as mp

    if not getattr(mp.current_process(), "_inheriting", False):  # set while "spawn" prepares
        return
    main = sys.modules.get("__mp_main__") or sys.modules.get("__main__")
    script = getattr(main, "__file__", None) or "the main script"
    raise RuntimeError(
        f"fiberrs.sweep: called while a multiprocessing worker re-imports {script}. "
        "A process pool (executor='processes', or the default engine when dask.distributed is "
        "not installed) re-runs the script in every worker: put the sweep under "
        '`if __name__ == "__main__":`, or install dask.distributed (pip install '
        "'fiberrs[sweep]') for the default engine, which needs no guard"
    )


def _open_engine(executor: Any, workers: int | None) -> _Engine:
    n = int(workers) if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"workers: must be >= 1, got {workers!r}")
    if executor is None:
        try:
            cluster, client = _local_cluster(n)
        except ImportError:
            log.info("dask.distributed is not installed: using a process pool")
            return _futures_engine(_process_pool(n), owned=True)
        return _dask_engine(client, [client, cluster])
    if isinstance(executor, str):
        if executor == "serial":
            return _Engine(lambda fn, *a: _Done(fn, a), lambda fs: iter(fs), name="serial")
        if executor == "processes":
            return _futures_engine(_process_pool(n), owned=True)
        from distributed import Client

        if "://" not in executor and Path(executor).is_file():
            client = Client(scheduler_file=executor)
        else:
            client = Client(executor)
        return _dask_engine(client, [client])
    dist = sys.modules.get("distributed")
    if dist is not None and isinstance(executor, dist.Client):
        return _dask_engine(executor, [])
    import concurrent.futures as cf

    if isinstance(executor, cf.Executor):
        return _futures_engine(executor, owned=False)
    raise TypeError(
        "executor: expected None, a scheduler address, 'processes', 'serial', a "
        f"distributed.Client or a concurrent.futures.Executor, got {type(executor).__name__}"
    )


# ----------------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------------


def _flat_summary(summary: Any) -> dict[str, Any]:
    """A run's analysis summary as one mapping: a one-fiber run's as stored; for a run of
    several fibers (a list of per-fiber summaries) each key holds the list of the fibers'
    values, in fiber order."""
    if not summary:
        return {}
    if isinstance(summary, Mapping):
        return dict(summary)
    if len(summary) == 1:
        return {k: v for k, v in summary[0].items() if k != "fiber"}
    keys = dict.fromkeys(k for d in summary for k in d if k != "fiber")
    return {k: [d.get(k) for d in summary] for k in keys}


def _row(columns: dict[str, Any], rid: str, record: dict[str, Any] | None) -> dict[str, Any]:
    """One table row: ``run_id``, the run's input ``columns``, then its record and summary."""
    row: dict[str, Any] = {"run_id": rid}
    for k, v in columns.items():
        row[k] = v if not isinstance(v, (list, np.ndarray)) else "array"
    record = record or {"status": "pending", "message": ""}
    summ = _flat_summary(record.get("summary"))
    row["status"] = record.get("status", "pending")
    row["message"] = record.get("message", "")
    for k in KEY_COLUMNS[2:]:
        if k in ("wall_time", "elapsed", "attempts"):
            row[k] = record.get(k)
        else:
            row[k] = summ.get(k)
    for k, v in summ.items():
        if k not in row:
            row[k] = v
    return row


def _frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    import pandas as pd

    df = pd.DataFrame(rows)
    for col in ("outcome", "status", "message", "run_id"):
        if col in df:
            df[col] = df[col].astype(object).where(df[col].notna(), None)
    for col in ("shift_delta_x", "shift_theta0", "shift_beta0", "residence_time"):
        if col in df and not df[col].map(lambda v: isinstance(v, list)).any():
            df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
    return df


@dataclasses.dataclass
class SweepResult:
    """The outcome of :func:`sweep`: ``table`` (one row per run, grid order), the ``store``
    directory, the grid ``axes`` (``None`` for explicit points) and the counts."""

    table: pd.DataFrame
    store: Path
    axes: dict[str, list[Any]] | None = None
    n_skipped: int = 0
    wall_time: float = 0.0

    @property
    def counts(self) -> dict[str, int]:
        """Number of runs per status."""
        return {str(k): int(v) for k, v in self.table["status"].value_counts().items()}

    @property
    def failed(self) -> pd.DataFrame:
        """The rows of failed runs (with their ``message``)."""
        return self.table[self.table["status"] == "failed"]

    def run_dir(self, run: str | int) -> Path:
        """The store directory of a run (by ``run_id`` or row number)."""
        rid = str(self.table["run_id"].iloc[run]) if isinstance(run, int) else run
        return self.store / "runs" / rid

    def load(self, run: str | int) -> Any:
        """The :class:`~fiberrs.Result` (trajectory) of a run, by ``run_id`` or row number."""
        from .io import load

        return load(self.run_dir(run) / _RUNFILE)

    def results(self) -> list[Any]:
        """The :class:`~fiberrs.Result` of every row, in table order (``None`` for a run with no
        run file: pending, or failed before its first frame)."""
        from .io import load

        paths = [self.run_dir(str(rid)) / _RUNFILE for rid in self.table["run_id"]]
        return [load(p) if p.exists() else None for p in paths]

    def to_parquet(self, path: str | Path | None = None) -> Path:
        """Write the table as Parquet (default ``STORE/table.parquet``), atomically."""
        out = Path(path) if path is not None else self.store / "table.parquet"
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
        os.close(fd)
        try:
            self.table.to_parquet(tmp, index=False)
            os.replace(tmp, out)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        return out

    def to_xarray(self) -> xr.Dataset:
        """An ``xarray.Dataset`` over the grid axes (one variable per table column).

        For explicit points the dimensions are the keywords the points set (the product of
        their values, missing combinations filled with NaN / None).
        """
        import xarray as xr  # noqa: F401 - pandas needs it for to_xarray

        dims = list(self.axes) if self.axes is not None else self._point_keys()
        if not dims:
            raise ValueError("the sweep has no axes")
        df = self.table.set_index(dims)
        if not df.index.is_unique:
            raise ValueError(f"the points are not unique over {dims}")
        ds = df.to_xarray()
        if self.axes is not None:
            ds = ds.reindex({k: v for k, v in self.axes.items()})
        ds.attrs["store"] = str(self.store)
        return ds

    def _point_keys(self) -> list[str]:
        try:
            meta = json.loads((self.store / "sweep.json").read_text(encoding="utf-8"))
            keys = meta.get("point_keys") or []
        except (OSError, ValueError):
            keys = []
        return [k for k in keys if k in self.table]

    def __repr__(self) -> str:
        counts = ", ".join(f"{v} {k}" for k, v in sorted(self.counts.items()))
        return f"SweepResult({len(self.table)} runs: {counts}; store {self.store})"


def load_sweep(store: str | Path) -> SweepResult:
    """The :class:`SweepResult` of the last sweep written to ``store``, from its run records
    (nothing is run; runs not finished show as ``pending``)."""
    st = Path(store)
    meta = json.loads((st / "sweep.json").read_text(encoding="utf-8"))
    rows = []
    for rid, params in zip(meta["run_ids"], meta["parameters"], strict=True):
        rows.append(_row(params, rid, _read_record(st / "runs" / rid)))
    return SweepResult(_frame(rows), st, meta.get("axes"))


# ----------------------------------------------------------------------------------------------
# The sweep
# ----------------------------------------------------------------------------------------------


def _progress_bar(total: int, initial: int, enabled: bool | None) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc="sweep",
        unit="run",
        file=sys.stderr,
        disable=None if enabled is None else not enabled,
        dynamic_ncols=True,
        mininterval=0.5,
        smoothing=0.05,
    )


def sweep(
    base: Case | CaseFile,
    grid: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    store: str | Path,
    t_end: float | None = None,
    n_frames: int | None = None,
    *,
    frame_interval: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
    planar: bool | None = None,
    executor: Any = None,
    workers: int | None = None,
    rerun_failed: bool = False,
    progress: bool | None = None,
    name: str = "",
) -> SweepResult:
    """Run every point of ``grid`` (a Cartesian ``{keyword: values}`` or a list of points) on
    ``base`` into the resumable ``store`` directory and return the :class:`SweepResult`.

    ``base`` is a :class:`~fiberrs.Case` (then ``t_end``, in ``T = L eta / W``, is required;
    ``n_frames`` defaults to 201) or a case-mode :class:`~fiberrs.config.CaseFile` whose run and
    solver settings are used unless given here. ``rtol``/``atol`` (length ``L``)/``max_step``
    (``T``) are the BDF settings. ``executor``: ``None`` (a local dask cluster with ``workers``
    single-threaded processes, default one per core), a scheduler address or scheduler-file
    path, a ``distributed.Client``, any ``concurrent.futures.Executor``, ``"processes"`` or
    ``"serial"`` (docs/sweeps.md). Finished runs are skipped, killed ones resumed, failed ones
    recorded (and re-run with ``rerun_failed=True``). ``progress=None`` shows a bar only on a
    terminal. The table is also written to ``STORE/table.parquet``.
    """
    _check_not_bootstrapping()
    cfg = _base_config(base, t_end, n_frames, frame_interval, rtol, atol, max_step, planar, name)
    axes, runs = SweepSpec(cfg, grid, name).runs()
    return _run_all(
        runs,
        [r.columns() for r in runs],
        store,
        axes=axes,
        meta={"name": name or cfg.meta.name, "base": cfg.canonical()},
        executor=executor,
        workers=workers,
        rerun_failed=rerun_failed,
        progress=progress,
    )


def run_cases(
    cases: Sequence[Case | Scene | CaseFile],
    store: str | Path,
    t_end: float | None = None,
    n_frames: int | None = None,
    *,
    labels: Sequence[str] | None = None,
    frame_interval: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    max_step: float | None = None,
    planar: bool | None = None,
    executor: Any = None,
    workers: int | None = None,
    rerun_failed: bool = False,
    progress: bool | None = None,
    name: str = "",
) -> SweepResult:
    """Run a list of complete cases into the resumable ``store`` as :func:`sweep` runs a grid,
    and return the :class:`SweepResult` (one row per case, in the order given).

    Each entry is a :class:`~fiberrs.Case` or a :class:`~fiberrs.Scene` (run with ``t_end``,
    in ``T``, and the frame and solver settings given here; ``n_frames`` defaults to 201) or a
    :class:`~fiberrs.config.CaseFile` (run with its own settings; e.g. one from
    :func:`~fiberrs.config.config_from_objects` with its own ``rtol``). The cases may differ in
    anything, the resolution and the obstacles included. ``labels`` (one distinct string per
    case) name the rows: a ``label`` column, and the dimension of :meth:`SweepResult.to_xarray`.
    The table also holds each run's ``t_end``, ``rtol`` and ``atol``. Engines, resumption and
    failures as for :func:`sweep`; :meth:`SweepResult.results` loads the trajectories.
    """
    _check_not_bootstrapping()
    runs = case_runs(
        cases,
        labels=labels,
        t_end=t_end,
        n_frames=n_frames,
        frame_interval=frame_interval,
        rtol=rtol,
        atol=atol,
        max_step=max_step,
        planar=planar,
        name=name,
    )
    return _run_all(
        runs,
        [_case_columns(r) for r in runs],
        store,
        axes=None,
        meta={"name": name, "base": None},
        executor=executor,
        workers=workers,
        rerun_failed=rerun_failed,
        progress=progress,
    )


def case_runs(
    cases: Sequence[Case | Scene | CaseFile],
    *,
    labels: Sequence[str] | None = None,
    t_end: float | None = None,
    name: str = "",
    **settings: Any,
) -> list[RunSpec]:
    """The :class:`RunSpec` of each of ``cases`` (:func:`run_cases`; ``settings`` are the frame
    and solver keywords of :func:`~fiberrs.config.config_from_objects`). ``ValueError``
    naming the case for an invalid one."""
    from .config import CaseFile, ConfigError, config_from_objects

    if isinstance(cases, (Case, Scene, CaseFile)) or not isinstance(cases, Sequence):
        raise TypeError("cases: expected a list of Case, Scene or CaseFile objects")
    if not cases:
        raise ValueError("cases: the list is empty")
    if labels is not None:
        labels = [str(x) for x in labels]
        if len(labels) != len(cases) or len(set(labels)) != len(labels) or "" in labels:
            raise ValueError(
                f"labels: must be {len(cases)} distinct non-empty names, one per case, "
                f"got {labels!r}"
            )
    settings = {k: v for k, v in settings.items() if v is not None}
    settings.setdefault("max_step", math.inf)
    if "frame_interval" not in settings:
        settings.setdefault("n_frames", 201)
    specs: list[RunSpec] = []
    for i, obj in enumerate(cases):
        label = labels[i] if labels is not None else ""
        where = f"cases[{i}]" + (f" ({label})" if label else "")
        try:
            if isinstance(obj, CaseFile):
                cfg = obj
            elif isinstance(obj, (Case, Scene)):
                if t_end is None:
                    raise ValueError("t_end: required (final time of every run, in T)")
                cfg = config_from_objects(
                    obj, t_end=t_end, name=name, description=label, **settings
                )
            else:
                raise TypeError(f"expected a Case, Scene or CaseFile, got {type(obj).__name__}")
            case = None if cfg.is_scene else cfg.to_case()
        except (ValueError, ConfigError) as exc:
            raise ValueError(f"{where}: {exc}") from None
        specs.append(RunSpec(run_id(cfg), {}, case, cfg, label))
    columns = [_case_columns(r) for r in specs]
    keys = ["label"] if labels is not None else _varying_columns(columns)
    return [
        dataclasses.replace(r, point={k: c[k] for k in keys})
        for r, c in zip(specs, columns, strict=True)
    ]


def _varying_columns(columns: list[dict[str, Any]]) -> list[str]:
    """The keys whose values are not the same in every one of ``columns``."""
    keys = list(dict.fromkeys(k for c in columns for k in c))
    return [k for k in keys if len({json.dumps(c.get(k), default=str) for c in columns}) > 1]


def _run_all(
    runs: list[RunSpec],
    columns: list[dict[str, Any]],
    store: str | Path,
    *,
    axes: dict[str, list[Any]] | None,
    meta: dict[str, Any],
    executor: Any,
    workers: int | None,
    rerun_failed: bool,
    progress: bool | None,
) -> SweepResult:
    """Record the sweep in ``store``, run what is not done yet, return the table (one row per
    run: ``run_id``, its input ``columns``, its record)."""
    t_start = time.perf_counter()
    st = Path(store).resolve()
    (st / "runs").mkdir(parents=True, exist_ok=True)
    record = {
        **meta,
        "created": _now(),
        "axes": axes,
        "point_keys": list(dict.fromkeys(k for r in runs for k in r.point)),
        "run_ids": [r.run_id for r in runs],
        "parameters": columns,
    }
    _atomic_write(st / "sweep.json", json.dumps(record, indent=1, default=str))
    records, todo = _pending(st, runs, rerun_failed)
    n_skipped = len(records) - len(todo)
    log.info("sweep: %d runs, %d already done, %d to run", len(records), n_skipped, len(todo))
    if todo:
        _submit_all(st, todo, records, executor, workers, rerun_failed, progress, n_skipped)
    rows = [_row(c, r.run_id, records.get(r.run_id)) for c, r in zip(columns, runs, strict=True)]
    result = SweepResult(
        _frame(rows), st, axes, n_skipped=n_skipped, wall_time=time.perf_counter() - t_start
    )
    result.to_parquet()
    return result


def _case_columns(r: RunSpec) -> dict[str, Any]:
    """The input columns of a run of :func:`run_cases`: :meth:`RunSpec.columns` and the run
    settings ``t_end`` (T), ``rtol`` and ``atol`` (L), which may differ from case to case."""
    cfg = r.config
    return {**r.columns(), "t_end": cfg.run.t_end, "rtol": cfg.solver.rtol, "atol": cfg.solver.atol}


def _pending(
    store: Path, runs: list[RunSpec], rerun_failed: bool
) -> tuple[dict[str, dict[str, Any] | None], list[RunSpec]]:
    """``(records, todo)``: the record of every distinct run (``None`` where there is none
    yet) and the runs to execute (not finished, or failed and ``rerun_failed``)."""
    records: dict[str, dict[str, Any] | None] = {}
    todo: list[RunSpec] = []
    for r in runs:
        if r.run_id in records:
            continue
        rec = _read_record(store / "runs" / r.run_id)
        status = rec.get("status") if rec else None
        if status == "completed" or (status == "failed" and not rerun_failed):
            records[r.run_id] = rec
        else:
            records[r.run_id] = rec if rec and status not in _FINAL else None
            todo.append(r)
    return records, todo


def _submit_all(
    store: Path,
    todo: list[RunSpec],
    records: dict[str, dict[str, Any] | None],
    executor: Any,
    workers: int | None,
    rerun_failed: bool,
    progress: bool | None,
    n_skipped: int,
) -> None:
    """Run ``todo`` on the engine ``executor`` names, filling ``records`` as runs finish."""
    n_failed = sum(1 for rec in records.values() if rec and rec.get("status") == "failed")
    engine = _open_engine(executor, workers)
    bar = _progress_bar(len(records), n_skipped, progress)
    bar.set_postfix_str(f"failed={n_failed}", refresh=False)
    futures: dict[Any, RunSpec] = {}
    try:
        for r in todo:
            fut = engine.submit(_execute, str(store), r.run_id, r.toml(), r.point, rerun_failed)
            futures[fut] = r
        for fut in engine.as_completed(list(futures)):
            r = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:  # noqa: BLE001 - lost task (worker died too often)
                rec = _lost(store, r, exc)
            records[r.run_id] = rec
            if rec is not None and rec.get("status") == "failed":
                n_failed += 1
            bar.set_postfix_str(f"failed={n_failed}", refresh=False)
            bar.update(1)
    except BaseException:
        for fut in futures:
            with contextlib.suppress(Exception):
                fut.cancel()
        raise
    finally:
        bar.close()
        engine.close()


def _lost(store: Path, r: RunSpec, exc: BaseException) -> dict[str, Any] | None:
    """Record a task that raised in the engine (not inside the run): worker pool broken -> left
    pending for the next sweep; anything else (e.g. dask's ``KilledWorker``) -> failed."""
    import concurrent.futures as cf

    if isinstance(exc, (cf.process.BrokenProcessPool, cf.CancelledError)):
        log.warning("run %s lost with its worker: %s", r.run_id, exc)
        return None
    run_dir = store / "runs" / r.run_id
    rec = {
        "run_id": r.run_id,
        "status": "failed",
        "message": f"{type(exc).__name__}: {exc}",
        "point": r.point,
        "summary": None,
        "wall_time": 0.0,
        "elapsed": 0.0,
        "attempts": _count_attempts(run_dir),
        "resumed": False,
        "worker": "",
        "finished_at": _now(),
    }
    with contextlib.suppress(OSError):
        _atomic_write(run_dir / _SUMMARY, json.dumps(rec, indent=1))
    return rec


def sweep_from_toml(path: str | Path, store: str | Path, **kwargs: Any) -> SweepResult:
    """:func:`sweep` of a sweep file (:func:`load_sweep_toml`); ``kwargs`` as for :func:`sweep`
    (``executor``, ``workers``, ``rerun_failed``, ``progress``)."""
    spec = load_sweep_toml(path)
    return sweep(spec.base, spec.grid, store, name=spec.name, **kwargs)


# ----------------------------------------------------------------------------------------------
# Tables of sweep results (the plots of Figs. 5 and 6 are in fiberrs.plotting)
# ----------------------------------------------------------------------------------------------


def as_table(data: Any) -> pd.DataFrame:
    """The run table of ``data``: a :class:`SweepResult`, a DataFrame (returned as is) or an
    ``xarray.Dataset`` (flattened back to one row per grid point)."""
    import pandas as pd

    if isinstance(data, SweepResult):
        return data.table
    if isinstance(data, pd.DataFrame):
        return data
    if hasattr(data, "to_dataframe"):  # xarray.Dataset
        return data.to_dataframe().reset_index()
    raise TypeError(f"expected a SweepResult, DataFrame or xarray.Dataset, got {type(data)}")


def select_rows(df: pd.DataFrame, where: Mapping[str, Any] | None) -> pd.DataFrame:
    """The rows of ``df`` whose columns equal ``where``'s values (numbers compared with a
    relative tolerance of 1e-9, so 0.3 matches a grid value 0.30000000000000004)."""
    if not where:
        return df
    mask = np.ones(len(df), dtype=bool)
    for key, value in where.items():
        if key not in df:
            raise KeyError(f"where: no column {key!r}")
        col = df[key]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            mask &= np.isclose(numeric_column(col), float(value), rtol=1e-9, atol=1e-12)
        else:
            mask &= (col == value).to_numpy()
    return df[mask]


def numeric_column(col: Any) -> np.ndarray:
    """A column as a float array (non-numbers as NaN)."""
    import pandas as pd

    return pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)


def trapping_counts(data: Any, x: str = "K", y: str = "Be", *, where: Any = None) -> pd.DataFrame:
    """Trapping events per ``(x, y)`` cell over every other parameter (e.g. the offsets
    ``D_x/L``): columns ``x, y, n_runs`` (completed runs), ``n_trapped`` (TE) and
    ``trapping_probability`` (``n_trapped / n_runs``)."""
    df = select_rows(as_table(data), where)
    df = df[df["status"] == "completed"].assign(_trapped=lambda d: d["outcome"] == "trapped")
    g = df.groupby([x, y], sort=True)["_trapped"]
    out = g.agg(n_runs="size", n_trapped="sum").reset_index()
    out["n_trapped"] = out["n_trapped"].astype(int)
    out["trapping_probability"] = out["n_trapped"] / out["n_runs"]
    return out
