"""The engines that execute a sweep's runs: a local dask cluster whose workers are separate
programs (the default), a dask scheduler (address, scheduler file or ``distributed.Client``), a
process pool, any ``concurrent.futures.Executor``, or this process ("serial").

:func:`open_engine` turns the ``executor`` argument of :func:`fiberrs.sweep` into an
:class:`Engine`; docs/sweeps.md ("Engines") explains the choice and the measurements behind the
default. This module knows nothing of the store or of :mod:`fiberrs.sweep` (it imports only
:mod:`fiberrs.errors`): an engine runs any picklable function.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from .._dependencies import import_optional
from ..model.errors import ConfigError, record

log = logging.getLogger("fiberrs")

__all__ = ["Engine", "LocalWorkers", "check_not_bootstrapping", "local_cluster", "open_engine"]

#: The environment of every worker process: one thread each (the runs are the parallelism).
_WORKER_ENV = {"RAYON_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


class Engine:
    """Submit tasks and iterate over them as they finish (one interface for every executor):
    ``submit(fn, *args)`` returns a future (``.result()``, ``.cancel()``), ``as_completed``
    iterates over futures as they finish, :meth:`close` releases what the engine started."""

    def __init__(
        self,
        submit: Callable[..., Any],
        as_completed: Callable[[list[Any]], Iterable[Any]],
        close: Callable[[], Any] | None = None,
        name: str = "",
    ) -> None:
        self.submit = submit
        self.as_completed = as_completed
        self._close = close
        self.name = name

    def close(self) -> None:
        """Shut down the workers, cluster or client this engine started (not one it was given)."""
        if self._close is not None:
            self._close()


class _Done:
    """A 'future' of the serial engine: the call runs when its result is asked for."""

    def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        self.fn, self.args = fn, args

    def result(self) -> Any:
        return self.fn(*self.args)

    def cancel(self) -> bool:
        return True


def _worker_init() -> None:
    os.environ["RAYON_NUM_THREADS"] = "1"
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _dask_engine(client: Any, owned: list[Any]) -> Engine:
    """An engine on a ``distributed.Client`` (closing ``owned`` when done); task keys name the
    run (the second argument of the task)."""
    as_completed = import_optional("distributed").as_completed

    def submit(fn: Any, *args: Any) -> Any:
        key = f"fiberrs-run-{args[1]}-{uuid.uuid4().hex[:8]}"
        return client.submit(fn, *args, key=key, pure=False)

    def close() -> None:
        for obj in owned:
            with contextlib.suppress(Exception):
                obj.close()

    return Engine(submit, lambda fs: as_completed(fs), close, name=f"dask {client}")


def _futures_engine(executor: Any, owned: bool) -> Engine:
    return Engine(
        executor.submit,
        cf.as_completed,
        (lambda: executor.shutdown(wait=True, cancel_futures=True)) if owned else None,
        name=type(executor).__name__,
    )


def _process_pool(workers: int) -> Any:
    return cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init
    )


def _worker_command(scheduler_address: str, workers: int) -> list[str]:
    """The ``dask worker`` program: ``workers`` single-threaded workers under nannies."""
    return [
        sys.executable,
        "-m",
        "distributed.cli.dask_worker",
        scheduler_address,
        "--nworkers",
        str(workers),
        "--nthreads",
        "1",
        "--no-dashboard",
        "--death-timeout",
        "60",
    ]


class LocalWorkers:
    """A dask cluster on this machine whose workers never import the user's ``__main__``.

    The scheduler runs in this process (a ``LocalCluster`` without workers); the workers run in
    one ``python -m distributed.cli.dask_worker`` process started with :mod:`subprocess`:
    ``workers`` single-threaded workers, each under a nanny that restarts it if it dies, with
    ``RAYON_NUM_THREADS = OMP_NUM_THREADS = 1`` and this process's ``fiberrs`` on their path.

    dask's own ``LocalCluster(processes=True)`` starts workers with multiprocessing's "spawn",
    which re-runs the user's script in each of them: a script that calls :func:`fiberrs.sweep`
    at its top level (no ``if __name__ == "__main__":``) then fails with ``Nanny failed to
    start``. Fresh interpreters started as a program have no such requirement.
    """

    #: Seconds to wait for the workers to register with the scheduler.
    START_TIMEOUT = 120.0

    def __init__(self, workers: int) -> None:
        LocalCluster = import_optional("distributed").LocalCluster

        self._proc: subprocess.Popen[bytes] | None = None
        self._logdir = tempfile.mkdtemp(prefix="fiberrs-workers-")
        self.cluster = LocalCluster(
            n_workers=0,
            host="127.0.0.1",
            scheduler_port=0,
            # an ephemeral port: None still tries dask's 8787 first and warns when it is taken
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
        self.scheduler_address = str(self.cluster.scheduler_address)
        self._log = Path(self._logdir) / "workers.log"
        try:
            with open(self._log, "wb") as fh:
                self._proc = subprocess.Popen(
                    _worker_command(self.scheduler_address, workers),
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
    dask_config = import_optional("dask.config")

    env = dict(os.environ)
    env.update(_WORKER_ENV)
    with dask_config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        env["DASK_INTERNAL_INHERIT_CONFIG"] = dask_config.serialize(dask_config.global_config)
    here = str(Path(__file__).resolve().parents[2])  # python/fiberrs/sweep/engines.py
    path = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([here, *(p for p in path if p != here)])
    return env


def local_cluster(workers: int) -> tuple[LocalWorkers, Any]:
    """``(cluster, client)``: a :class:`LocalWorkers` cluster of ``workers`` single-threaded
    worker processes and a ``distributed.Client`` connected to it (close both)."""
    Client = import_optional("distributed").Client

    cluster = LocalWorkers(workers)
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


def check_not_bootstrapping() -> None:
    """Refuse to run in a process that multiprocessing is still starting ("spawn" or
    "forkserver" re-import the parent's ``__main__`` script there): a script that calls
    :func:`fiberrs.sweep` at its top level and uses a process pool would run its sweep again in
    each pool worker."""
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


def _named_engine(executor: str, workers: int) -> Engine:
    """The engine an ``executor`` string names: ``"serial"``, ``"processes"``, or a dask
    scheduler address or scheduler-file path."""
    if executor == "serial":
        return Engine(lambda fn, *a: _Done(fn, a), lambda fs: iter(fs), name="serial")
    if executor == "processes":
        return _futures_engine(_process_pool(workers), owned=True)
    Client = import_optional("distributed").Client

    try:
        if "://" not in executor and Path(executor).is_file():
            client = Client(scheduler_file=executor)
        else:
            client = Client(executor)
    except ValueError as exc:  # distributed's error for an address or file it cannot read
        rule = f"must be a dask scheduler address (tcp://host:port) or scheduler file ({exc})"
        raise ConfigError(record("executor", rule, executor)) from None
    return _dask_engine(client, [client])


def open_engine(executor: Any, workers: int | None) -> Engine:
    """The :class:`Engine` for ``executor``: ``None`` (a :func:`local_cluster` of ``workers``
    processes, default one per core; a process pool without dask.distributed), a string
    (``"serial"``, ``"processes"``, a scheduler address or scheduler file), a
    ``distributed.Client`` or a ``concurrent.futures.Executor`` (both left open).
    :class:`~fiberrs.errors.ConfigError` (a ``ValueError``) for a bad ``workers`` or scheduler
    address."""
    n = int(workers) if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigError(record("workers", "must be >= 1", workers))
    if executor is None:
        try:
            cluster, client = local_cluster(n)
        except ImportError:
            log.info("dask.distributed is not installed: using a process pool")
            return _futures_engine(_process_pool(n), owned=True)
        return _dask_engine(client, [client, cluster])
    if isinstance(executor, str):
        return _named_engine(executor, n)
    dist = sys.modules.get("distributed")
    if dist is not None and isinstance(executor, dist.Client):
        return _dask_engine(executor, [])

    if isinstance(executor, cf.Executor):
        return _futures_engine(executor, owned=False)
    raise TypeError(
        "executor: expected None, a scheduler address, 'processes', 'serial', a "
        f"distributed.Client or a concurrent.futures.Executor, got {type(executor).__name__}"
    )
