"""Start-up time of the package and of the command line, against a bare interpreter.

    python benches/bench_startup.py [--repeats N]

Times three commands in fresh subprocesses, interleaved (one of each per round, so that a
machine whose load changes during the run shifts all three alike), and prints the best of
``N`` rounds of each and the differences to ``python -c pass``:

* ``python -c pass`` (the interpreter's own start);
* ``python -c "import fiberrs"``;
* ``fiberrs --help`` (the console script of the same interpreter's environment).

The targets of issue 30 are ``import fiberrs`` at most 0.3 s and ``fiberrs --help`` at most
0.5 s above the bare start on a 2-core machine. Nothing is asserted: the figures depend on the
machine and on what else runs on it (the best of several rounds is the least disturbed). Run it
from outside the source tree (or with the package installed, as scripts/install.sh does) so
that the installed package, not ``python/``, is what is timed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path


def commands() -> dict[str, list[str]]:
    """The three commands, by label: the bare interpreter, the import, the CLI's help."""
    exe = sys.executable
    script = Path(exe).with_name("fiberrs")
    cli = [str(script)] if script.exists() else [shutil.which("fiberrs") or "fiberrs"]
    return {
        "python -c pass": [exe, "-c", "pass"],
        'python -c "import fiberrs"': [exe, "-c", "import fiberrs"],
        "fiberrs --help": [*cli, "--help"],
    }


def wall_time(cmd: list[str]) -> float:
    """Seconds of wall time of one run of ``cmd`` (its output discarded; it must succeed)."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15, help="rounds (best of N; default 15)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats: must be an integer >= 1")
    cmds = commands()
    for cmd in cmds.values():  # warm the file cache and the bytecode caches once
        wall_time(cmd)
    times: dict[str, list[float]] = {label: [] for label in cmds}
    for _ in range(args.repeats):
        for label, cmd in cmds.items():
            times[label].append(wall_time(cmd))
    best = {label: min(ts) for label, ts in times.items()}
    bare = best["python -c pass"]
    print(f"python {sys.version.split()[0]} ({sys.executable}); {os.cpu_count()} CPUs")
    print(f"best of {args.repeats} interleaved rounds (median in brackets):")
    for label, ts in times.items():
        median = sorted(ts)[len(ts) // 2]
        extra = "" if label == "python -c pass" else f"   {best[label] - bare:+.3f} s above bare"
        print(f"  {label:<30} {best[label]:.3f} s  ({median:.3f} s){extra}")


if __name__ == "__main__":
    main()
