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
