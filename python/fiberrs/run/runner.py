"""Runs to a file: a case file in, a crash-safe HDF5 run file out (the engine of ``fiberrs run``).

:func:`run_to_file` builds the :class:`~fiberrs.Simulation` of a :class:`~fiberrs.config.CaseFile`,
streams every frame into a :class:`~fiberrs.io.RunWriter` as soon as it is computed, shows a
progress bar, turns ``SIGINT``/``SIGTERM`` (and a ``KeyboardInterrupt`` out of
``Simulation.run``) into a clean stop (status ``"interrupted"``, every frame already computed
kept), records failures (status ``"failed"`` with the reason, frames kept), stores the analysis
summary (one per fiber for several fibers, :func:`fiberrs.analysis.summary`), and continues a
killed or interrupted file with ``resume=True``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import shutil
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from ..analysis.observables import summary
from ..casefile.config import CaseFile, load_case_toml
from ..model.errors import RunFileError
from .progress import RunProgress
from .runfile import RunFile, RunWriter, load, read_run, start_run_file
from .simulation import Result, Simulation, SolverStats

log = logging.getLogger("fiberrs")

# ``RunFileError`` (defined in :mod:`fiberrs.errors`) stays importable from here.
__all__ = ["RunFileError", "run_to_file"]


class _Signals:
    """SIGINT/SIGTERM -> ``KeyboardInterrupt``, deferred while a frame is being written."""

    def __init__(self) -> None:
        self.received: str | None = None
        self._critical = False
        self._pending = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.received = signal.Signals(signum).name
        if self._critical:
            self._pending = True
            return
        raise KeyboardInterrupt

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    @contextlib.contextmanager
    def critical(self) -> Iterator[None]:
        """Defer signals until the block is done (a frame is never half written)."""
        self._critical = True
        try:
            yield
        finally:
            self._critical = False
        if self._pending:
            self._pending = False
            raise KeyboardInterrupt

    def hold(self) -> None:
        """Defer every further signal (the file is being finished)."""
        self._critical = True


def _add_stats(a: dict[str, float], b: dict[str, float]) -> SolverStats:
    keys = SolverStats.__dataclass_fields__
    sums: dict[str, Any] = {k: type(b.get(k, 0))(a.get(k, 0)) + b.get(k, 0) for k in keys}
    return SolverStats(**sums)


def run_to_file(
    config: CaseFile | str | Path,
    output: str | Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool | None = None,
    summary: bool = True,
) -> Result:
    """Run a case file (or :class:`CaseFile`) and write ``output`` (HDF5, see :mod:`fiberrs.io`).

    An existing ``output`` is never replaced silently: pass ``overwrite=True`` to replace it, or
    ``resume=True`` to continue it from its last complete frame (it must hold the same case;
    a missing file starts a new run; a damaged file continues from its last intact frame, its
    original kept as ``OUTPUT.damaged``; one nothing can be recovered from is a
    :class:`RunFileError`, the file untouched). The returned :class:`~fiberrs.Result` holds
    every frame of the file (earlier segments included) and ``status`` ``"completed"``,
    ``"interrupted"`` (Ctrl-C or SIGTERM) or ``"failed"`` (``message`` says why); a failure is
    not raised.
    ``progress=None`` shows a bar on a terminal only. Times in ``T`` for a Case.
    """
    if resume and overwrite:
        raise RunFileError("resume and overwrite are mutually exclusive")
    cfg = config if isinstance(config, CaseFile) else load_case_toml(config)
    out = Path(output)
    previous: RunFile | None = None
    if out.exists():
        if resume:
            previous = _resumable(out)
            if previous.config.canonical() != cfg.canonical():
                raise RunFileError(
                    f"{out} was written for a different case (its /parameters/case_toml differs "
                    "from this case file); use another output or overwrite it",
                    path=out,
                )
            if previous.status == "completed":
                log.info("%s is already complete (%d frames)", out, previous.n_frames)
                return load(out)
        elif not overwrite:
            raise RunFileError(
                f"{out} exists; pass --resume to continue it or --overwrite to replace it",
                path=out,
            )
    elif resume:
        log.info("%s does not exist yet: starting a new run", out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)

    # The file first (a new run: a header without frames), then the expensive set-up (the
    # equilibrium shape, the obstacle factorization): a run killed at any moment leaves a file
    # that --resume continues. A set-up that fails (bad input, a problem too big) leaves none.
    # An existing file that --overwrite replaces stays as it is until the set-up has succeeded
    # (RunWriter replaces it then): a failing or killed set-up loses no data already written.
    fresh = previous is None or previous.n_frames == 0
    early = fresh and not (overwrite and out.exists())
    if early:
        start_run_file(out, cfg)
    try:
        sim = Simulation.from_case_file(cfg)
    except Exception:
        if early:
            out.unlink(missing_ok=True)
        raise
    frames = cfg.run.frame_times()
    t_end = float(frames[-1])
    k0 = previous.n_frames if previous is not None else 0
    t_start = float(previous.times[-1]) if previous is not None and k0 else 0.0
    x0 = previous.positions[-1] if previous is not None and k0 else None
    remaining = frames[k0:]
    if k0:
        log.info("resuming %s from frame %d at t = %.6g", out, k0 - 1, t_start)

    writer = RunWriter(out, cfg, sim, previous=previous if k0 else None, replace=True)
    log.info("writing %s (%d frames to t = %g)", out, len(frames), t_end)
    res: Result | None = None
    full: Result | None = None
    status, message = "completed", ""
    unexpected: BaseException | None = None
    unit = "time" if cfg.is_scene else "T"
    with _Signals() as sig:
        try:
            if len(remaining):
                with RunProgress(t_start, t_end, enabled=progress, unit=unit) as bar:
                    stochastic = sim.case.kT > 0

                    def on_frame(k: int, t: float, pos: np.ndarray) -> None:
                        with sig.critical():
                            writer.append(k, t, pos, sim.rng_word_pos if stochastic else None)

                    res = sim.run(
                        t_end,
                        frame_times=remaining,
                        t_start=t_start,
                        start_positions=x0,
                        max_step=cfg.solver.max_step,
                        on_frame=on_frame,
                        on_step=bar.on_step,
                        raise_on_failure=False,
                        rng_word_pos=_resume_word_pos(previous, k0),
                    )
                status, message = res.status, res.message
        except KeyboardInterrupt as exc:
            # Simulation.run attaches the frames computed so far (``exc.result``); every one of
            # them that reached on_frame is already in the file.
            status, message = "interrupted", ""
            partial = getattr(exc, "result", None)
            if isinstance(partial, Result):
                res = partial
        except MemoryError as exc:  # a dense matrix refused (or a failed allocation)
            status, message = "failed", f"out of memory: {exc or 'allocation failed'}"
            log.error("%s", message)
        except Exception as exc:
            # Not a known failure mode: record it in the file (never "completed"), then raise.
            status = "failed"
            if isinstance(exc, OSError):
                message = f"could not write {out}: {exc}"
            else:
                message = f"internal error: {type(exc).__name__}: {exc}"
            log.error("%s", message)
            unexpected = exc
        finally:
            sig.hold()
            if status == "interrupted":
                how = sig.received or "SIGINT"
                message = f"interrupted by {how}" if how != "SIGINT" else "interrupted (Ctrl-C)"
            try:
                full = _merged(previous if k0 else None, res, writer.n_frames) if res else None
                if full is None and summary and status == "completed":
                    # every frame was already on disk (a run killed while closing its file)
                    full = load(out)
                summ = _summary(full) if summary and full is not None else None
                writer.close(
                    status,
                    message,
                    stats=res.stats.as_dict() if res is not None else {},
                    summary=summ,
                )
            except BaseException:
                writer.abandon()
                raise
    if unexpected is not None:
        raise unexpected
    if full is None:
        loaded = load(out)
        loaded.status, loaded.message = status, message
        return loaded
    full.status, full.message = status, message
    return full


def _resume_word_pos(previous: RunFile | None, k0: int) -> int:
    """The noise stream's word position at the last frame of ``previous`` (a stochastic run
    resumed from frame ``k0 - 1``), else 0 (a new stream)."""
    if previous is None or not k0 or previous.noise_word_pos is None:
        return 0
    if len(previous.noise_word_pos) < k0:
        raise RunFileError(
            f"{previous.path}: its noise stream state has {len(previous.noise_word_pos)} "
            f"entries for {k0} frames; cannot resume the stochastic run exactly"
        )
    return int(previous.noise_word_pos[k0 - 1])


def _resumable(out: Path) -> RunFile:
    """The file ``out`` to resume, validated: its intact frames (all of them when it is sound).

    A damaged file (:func:`~fiberrs.run.validate.read_fields`) is continued from its last
    intact frame; its original is kept beside it as ``OUT.damaged`` (a hard link, or a copy),
    since the resumed file replaces it, and the resumed file's provenance records the repair.
    A file nothing can be recovered from is a :class:`RunFileError` (the file is not touched).
    """
    try:
        previous = read_run(out, recover=True)
    except (RunFileError, OSError) as exc:
        raise RunFileError(
            f"{out}: cannot resume this file: {exc}",
            path=out,
            damage=getattr(exc, "damage", ()),
            n_intact=None,
        ) from None
    if previous.damage:
        kept = keep_damaged(out)
        what = "; ".join(str(d) for d in previous.damage)
        log.warning(
            "%s is damaged (%s): resuming from its %d intact frames; the damaged file is kept "
            "as %s",
            out,
            what,
            previous.n_frames,
            kept,
        )
        previous.provenance["repaired"] = (
            f"resumed from the {previous.n_frames} intact frames of a damaged file ({what}); "
            f"the damaged file was kept as {kept.name}"
        )
    return previous


def keep_damaged(path: Path) -> Path:
    """Keep the damaged file ``path`` as ``PATH.damaged`` (``PATH.damaged.1``, ... when that
    exists): a hard link where the file system allows one, else a copy. Returns its name."""
    for i in range(1000):
        kept = path.with_name(path.name + (".damaged" if i == 0 else f".damaged.{i}"))
        if kept.exists():
            continue
        try:
            os.link(path, kept)
        except OSError:
            shutil.copy2(path, kept)
        return kept
    raise RunFileError(f"{path}: too many damaged copies kept beside it", path=path)


def _merged(previous: RunFile | None, base: Result, n_written: int) -> Result:
    """All frames written (earlier segment + this one) as one Result."""
    k0 = previous.n_frames if previous is not None else 0
    n_new = max(0, n_written - k0)
    times = base.times[:n_new]
    positions = base.positions[:n_new]
    prev_stats: dict[str, float] = {}
    if previous is not None:
        times = np.concatenate([previous.times, times])
        shape = previous.positions.shape[1:]
        positions = np.concatenate([previous.positions, positions.reshape(-1, *shape)])
        prev_stats = previous.stats
    return dataclasses.replace(
        base,
        times=times,
        positions=positions,
        stats=_add_stats(prev_stats, base.stats.as_dict()),
    )


def _summary(res: Result) -> dict[str, Any] | list[dict[str, Any]] | None:
    if res.n_frames < 2:
        return None

    try:
        return summary(res)
    except Exception as exc:  # the run matters more than its summary
        log.warning("analysis summary failed: %s", exc)
        return None
