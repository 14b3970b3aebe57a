"""Shared plumbing of the reproduction examples: ``--quick``, the output folder, tables."""

from __future__ import annotations

import argparse
import contextlib
import csv
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from fiberrs import analysis

matplotlib.use("Agg")

HERE = Path(__file__).resolve().parent


def parse_args(
    doc: str | None, extra: Callable[[argparse.ArgumentParser], None] | None = None
) -> argparse.Namespace:
    """``--quick`` (coarse, minutes), ``--gallery`` (smaller still, about a minute; implies
    ``--quick``), ``--out DIR`` (default ``examples/output/NAME``),
    ``--store DIR`` and ``--integrator`` (``scipy``, the default, or ``rust``); ``extra`` adds
    an example's own options."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawTextHelpFormatter)
    if extra is not None:
        extra(ap)
    ap.add_argument("--quick", action="store_true", help="coarser and fewer runs (minutes)")
    ap.add_argument(
        "--gallery",
        action="store_true",
        help="the smallest version that still draws the figure (about a minute on 2 cores; the "
        "documentation's gallery runs this); implies --quick",
    )
    ap.add_argument("--out", type=Path, default=None, help="output folder")
    ap.add_argument(
        "--store",
        type=Path,
        default=None,
        help="keep the runs in this fiberrs.sweep store (reused by the next call; default: a "
        "temporary store, deleted at the end)",
    )
    ap.add_argument(
        "--integrator",
        choices=["scipy", "rust"],
        default=None,
        help="time integrator of the runs (default scipy, the reference, and rust with --gallery; "
        "rust: the same BDF method in the core, faster)",
    )
    args = ap.parse_args()
    args.quick = args.quick or args.gallery
    args.integrator = args.integrator or ("rust" if args.gallery else "scipy")
    return args


@contextlib.contextmanager
def sweep_store(args: argparse.Namespace, name: str) -> Iterator[Path]:
    """The store directory of the example's runs: ``--store DIR/NAME``, else a temporary one
    (so that a changed fiberrs never reuses runs of an older one)."""
    if args.store is not None:
        yield args.store / name
        return
    with tempfile.TemporaryDirectory(prefix=f"fiberrs-{name}-") as tmp:
        yield Path(tmp)


def output_dir(args: argparse.Namespace, name: str) -> Path:
    out = args.out or HERE / "output" / (name + ("-quick" if args.quick else ""))
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("FIBERRS_CACHE_DIR", str(HERE / "output" / ".cache"))
    return out


def write_table(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """A small CSV table (the data behind a figure)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])
    print(f"wrote {path}")
    return path


class Timer:
    def __enter__(self) -> Timer:
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds = time.perf_counter() - self.t0


def speed_events(res: Any, v_perp: float) -> dict[str, float]:
    """The speed extremes and contact times of a one-fiber run, located between frames
    (:mod:`fiberrs.analysis.events`): ``V0`` (``|U_cm|`` at the first frame, the Rust
    velocities), ``Vmin`` the smallest V from the first contact to the end of the last one,
    ``Vmax`` the largest V of the run and ``Vmax_after`` from the first contact on (``V`` over
    ``v_perp``), each with its time (``t_...``) and interpolation-error estimate
    (``err_...``); ``t_contact`` and ``t_leave`` the located first and last contact edges
    (``nan`` where none)."""
    nan = float("nan")
    with analysis.cached_contacts(res):
        motion = analysis.center_of_mass_motion(res)
        intervals = analysis.located_contact_intervals(res)
        whole = analysis.speed_extremes(res)
        out = {
            "V0": float(np.linalg.norm(motion.velocity[0])) / v_perp,
            "Vmax": whole.maximum.value / v_perp,
            "t_Vmax": whole.maximum.time,
            "err_Vmax": whole.maximum.error / v_perp,
        }
        if intervals:
            t0, t1 = intervals[0][0], intervals[-1][1]
            inside = analysis.speed_extremes(res, t_min=t0, t_max=t1).minimum
            after = analysis.speed_extremes(res, t_min=t0).maximum
            leave = analysis.located_leave_time(res)
            out.update(
                Vmin=inside.value / v_perp,
                t_Vmin=inside.time,
                err_Vmin=inside.error / v_perp,
                Vmax_after=after.value / v_perp,
                t_Vmax_after=after.time,
                err_Vmax_after=after.error / v_perp,
                t_contact=t0,
                t_leave=nan if leave is None else leave,
            )
        else:
            out.update(dict.fromkeys(["Vmin", "t_Vmin", "err_Vmin", "Vmax_after"], nan))
            out.update(dict.fromkeys(["t_Vmax_after", "err_Vmax_after", "t_contact"], nan))
            out["t_leave"] = nan
    return out
