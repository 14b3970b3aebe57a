"""Parameter sweeps: many :class:`~fiberrs.Case` runs on a laptop or a cluster, into a resumable
store, summarised as one table (pandas / Parquet) and, for grids, an ``xarray.Dataset``.

The user guide is ``docs/sweeps.md``: grids and sweep files, the engines (the default local one
needs no ``if __name__ == "__main__":`` guard, and why it is built the way it is), SLURM
clusters, the store layout and the table's columns.

This module holds the user API (:func:`sweep`, :func:`run_cases`, :func:`sweep_from_toml`,
:func:`load_sweep`) and the result tables (:class:`SweepResult`, :func:`trapping_counts`). What
a sweep runs is built in :mod:`fiberrs.sweep_spec` (grids, sweep files, run ids), the store and
the task a worker executes are in :mod:`fiberrs.run_store`, the engines in
:mod:`fiberrs.engines`; their public names used before the split stay importable from here. The
plots of Figs. 5 and 6 are in :mod:`fiberrs.plotting` (re-exported here)."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
import logging
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

from .._dependencies import import_optional
from ..analysis.ensemble import ensemble_table, run_row
from ..analysis.sweep_tables import as_table, numeric_column, select_rows, trapping_counts
from ..model.errors import ConfigError, record
from ..run.runfile import load
from ..viz.plotting import plot_phase_diagram, plot_trapping_map  # re-exported (they moved there)
from . import store as run_store
from .engines import check_not_bootstrapping, open_engine
from .spec import (
    RunSpec,
    SweepSpec,
    base_config,
    case_columns,
    case_runs,
    expand_grid,
    load_sweep_toml,
    run_id,
)

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

    from ..casefile.config import CaseFile
    from ..model.case import Case, Scene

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
    pd = import_optional("pandas")

    df = pd.DataFrame(rows)
    for col in ("outcome", "status", "message", "run_id"):
        if col in df:
            df[col] = df[col].astype(object).where(df[col].notna(), None)
    for col in ("shift_delta_x", "shift_theta0", "shift_beta0", "residence_time"):
        if col in df and not df[col].map(lambda v: isinstance(v, list)).any():
            df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
    return df


def _parquet_safe(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with every column that mixes per-fiber lists (runs of several fibers) and scalars
    (one-fiber runs) written as JSON text, the one type Parquet accepts for such a column."""
    out = df
    for col in df.columns:
        lists = df[col].map(lambda v: isinstance(v, list)) if df[col].dtype == object else None
        if lists is not None and lists.any() and not (lists | df[col].isna()).all():
            if out is df:
                out = df.copy()
            out[col] = df[col].map(lambda v: None if v is None else json.dumps(v))
    return out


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
        return run_store.run_dir(self.store, rid)

    def run_file(self, run: str | int) -> Path:
        """The run file of a run (by ``run_id`` or row number); it may not exist yet."""
        return self.run_dir(run) / run_store.RUNFILE

    def load(self, run: str | int) -> Any:
        """The :class:`~fiberrs.Result` (trajectory) of a run, by ``run_id`` or row number."""
        return load(self.run_dir(run) / run_store.RUNFILE)

    def results(self) -> list[Any]:
        """The :class:`~fiberrs.Result` of every row, in table order (``None`` for a run with no
        run file: pending, or failed before its first frame)."""
        paths = [self.run_dir(str(rid)) / run_store.RUNFILE for rid in self.table["run_id"]]
        return [load(p) if p.exists() else None for p in paths]

    def ensembles(
        self,
        over: str = "seed",
        *,
        by: Sequence[str] | None = None,
        depth: float | None = None,
        summary_options: Mapping[str, Any] | None = None,
        confidence: float = 0.95,
        method: str = "wilson",
        shift_method: str = "t",
    ) -> pd.DataFrame:
        """The runs grouped into ensembles, one row of statistics per ensemble
        (:func:`fiberrs.analysis.ensemble.ensemble_table`: trapping probability, residence and
        first-passage times, lateral shift, each with its interval at ``confidence``).

        An ensemble is the runs that differ only in ``over`` (default ``seed``): they are
        grouped by ``by``, default every grid axis (or every keyword the points set) but
        ``over``. The table's stored summaries are used, unless ``depth`` (``L``: the first
        passage ``depth`` below the obstacles, :func:`~fiberrs.analysis.ensemble.
        first_passage_time`) or ``summary_options`` (passed to
        :func:`~fiberrs.analysis.summary`, e.g. the classifier's ``speed_tol`` and ``window``
        for noisy runs) are given: then every completed run's file is read and its row
        recomputed (:func:`~fiberrs.analysis.ensemble.run_row`).
        """
        keys = list(self.axes) if self.axes is not None else self._point_keys()
        if by is None:
            if over not in keys:
                raise ConfigError(
                    record("over", f"must be an axis of the sweep ({', '.join(keys)})", over)
                )
            by = [k for k in keys if k != over]
        df = self.table
        if depth is not None or summary_options is not None:
            df = df.copy().astype(object)
            for i, status in enumerate(self.table["status"]):
                path = self.run_file(i)
                if status != "completed" or not path.exists():
                    continue
                row = run_row(load(path), depth=depth, summary_options=summary_options)
                for k, v in row.items():
                    if k not in df:
                        df[k] = None
                    df.at[df.index[i], k] = v
        return ensemble_table(
            df, by, confidence=confidence, method=method, shift_method=shift_method
        )

    def to_parquet(self, path: str | Path | None = None) -> Path:
        """Write the table as Parquet (default ``STORE/table.parquet``), atomically."""
        out = Path(path) if path is not None else self.store / run_store.TABLE
        with run_store.replacing(out) as tmp:
            _parquet_safe(self.table).to_parquet(tmp, index=False)
        return out

    def to_xarray(self) -> xr.Dataset:
        """An ``xarray.Dataset`` over the grid axes (one variable per table column).

        For explicit points the dimensions are the keywords the points set (the product of
        their values, missing combinations filled with NaN / None).
        """
        import_optional("xarray")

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
            meta = run_store.read_sweep_meta(self.store)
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
    meta = run_store.read_sweep_meta(st)
    rows = []
    for rid, params in zip(meta["run_ids"], meta["parameters"], strict=True):
        rows.append(_row(params, rid, run_store.read_record(run_store.run_dir(st, rid))))
    return SweepResult(_frame(rows), st, meta.get("axes"))


# ----------------------------------------------------------------------------------------------
# The sweep
# ----------------------------------------------------------------------------------------------


def _progress_bar(total: int, initial: int, enabled: bool | None) -> Any:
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
    integrator: str | None = None,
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
    (``T``) are the BDF settings, ``integrator`` (``"scipy"`` or ``"rust"``) the integrator of
    every run (it is not part of a run's identity: a store may be completed with the other
    one). ``executor``: ``None`` (a local dask cluster with ``workers``
    single-threaded processes, default one per core), a scheduler address or scheduler-file
    path, a ``distributed.Client``, any ``concurrent.futures.Executor``, ``"processes"`` or
    ``"serial"`` (docs/sweeps.md). Finished runs are skipped, killed ones resumed, failed ones
    recorded (and re-run with ``rerun_failed=True``). ``progress=None`` shows a bar only on a
    terminal. The table is also written to ``STORE/table.parquet``.
    """
    check_not_bootstrapping()
    cfg = base_config(
        base, t_end, n_frames, frame_interval, rtol, atol, max_step, planar, name, integrator
    )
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
    integrator: str | None = None,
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
    check_not_bootstrapping()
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
        integrator=integrator,
        name=name,
    )
    return _run_all(
        runs,
        [case_columns(r) for r in runs],
        store,
        axes=None,
        meta={"name": name, "base": None},
        executor=executor,
        workers=workers,
        rerun_failed=rerun_failed,
        progress=progress,
    )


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
        "created": run_store.now(),
        "axes": axes,
        "point_keys": list(dict.fromkeys(k for r in runs for k in r.point)),
        "run_ids": [r.run_id for r in runs],
        "parameters": columns,
    }
    run_store.write_sweep_meta(st, record)
    records, todo = run_store.pending_runs(st, runs, rerun_failed)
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
    engine = open_engine(executor, workers)
    bar = _progress_bar(len(records), n_skipped, progress)
    bar.set_postfix_str(f"failed={n_failed}", refresh=False)
    futures: dict[Any, RunSpec] = {}
    try:
        for r in todo:
            fut = engine.submit(
                run_store.execute_run, str(store), r.run_id, r.toml(), r.point, rerun_failed
            )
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
    if isinstance(exc, (cf.process.BrokenProcessPool, cf.CancelledError)):
        log.warning("run %s lost with its worker: %s", r.run_id, exc)
        return None
    rdir = run_store.run_dir(store, r.run_id)
    rec = run_store.new_record(r.run_id, r.point, "failed", f"{type(exc).__name__}: {exc}", rdir)
    with contextlib.suppress(OSError):
        run_store.write_record(rdir, rec)
    return rec


def sweep_from_toml(path: str | Path, store: str | Path, **kwargs: Any) -> SweepResult:
    """:func:`sweep` of a sweep file (:func:`load_sweep_toml`); ``kwargs`` as for :func:`sweep`
    (``executor``, ``workers``, ``rerun_failed``, ``progress``)."""
    spec = load_sweep_toml(path)
    return sweep(spec.base, spec.grid, store, name=spec.name, **kwargs)
