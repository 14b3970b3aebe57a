"""The 3D RPY products on every SIMD path this CPU runs, from Python, against a numpy baseline
measured in the same run.

    python benches/bench_isa.py [--sizes 1000,10000,20000] [--repeat 3] [--quick]

Each path runs in a process of its own (``FIBERRS_ISA`` is read once per process): the free
symmetric product ``fiberrs.rpy_matvec``, the same above a wall (``wall=``, a tenth of the beads
closer to it than their radius; fused free and image terms on the vector paths), and the
rectangular products of the first half of the beads (targets) against the second half
(sources). pairs/s counts ordered pairs (``N²`` for a symmetric product, ``N_T N_S`` for a
rectangular one). The numpy baseline is bench_core.py's vectorised matrix-free free-space
product, timed on its first rows and extrapolated linearly to all of them. Nothing is asserted;
the CPU seconds per wall second of each process are printed so that a shared machine shows up.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from functools import partial

import numpy as np
from bench_core import numpy_rpy_matvec, random_beads

ISAS = ("portable", "avx2", "avx512")
FLOOR = {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}


def best(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Best wall seconds of one call over ``repeat`` calls (after a warm-up) and the CPU
    seconds per wall second over them."""
    fn()
    w0, c0 = time.perf_counter(), time.process_time()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    load = (time.process_time() - c0) / max(time.perf_counter() - w0, 1e-9)
    return min(times), load


def child(sizes: list[int], repeat: int) -> None:
    """Times the four products at each size on this process's path; one JSON line each."""
    import fiberrs
    from fiberrs import _core

    for n in sizes:
        p, a, f = random_beads(n)
        pw = p + np.array([0.0, 0.0, 2.0])
        low = np.arange(n) % 10 == 3
        pw[low, 2] = 0.5 * a[low]
        h = n // 2
        mv, rect = fiberrs.rpy_matvec, fiberrs.rpy_matvec_rect
        tgt, src = (p[:h], a[:h]), (p[h:], a[h:], f[h:])
        tgt_w, src_w = (pw[:h], a[:h]), (pw[h:], a[h:], f[h:])
        cases = {
            "free sym": (partial(mv, p, a, f), n * n),
            "wall sym": (partial(mv, pw, a, f, wall=FLOOR), n * n),
            "free rect": (partial(rect, *tgt, *src), h * (n - h)),
            "wall rect": (partial(rect, *tgt_w, *src_w, wall=FLOOR), h * (n - h)),
        }
        for name, (fn, pairs) in cases.items():
            t, load = best(fn, repeat)
            row = {"isa": _core.isa(), "n": n, "case": name, "s": t, "pairs": pairs, "load": load}
            print(json.dumps(row), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1000,10000,20000", help="bead counts, comma-separated")
    ap.add_argument("--repeat", type=int, default=3, help="calls per case (best)")
    ap.add_argument("--quick", action="store_true", help="N = 1000, 2000; 2 calls")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    sizes = [1000, 2000] if args.quick else [int(s) for s in args.sizes.split(",")]
    repeat = 2 if args.quick else args.repeat
    if args.child:
        child(sizes, repeat)
        return
    threads = os.environ.get("RAYON_NUM_THREADS", f"all ({os.cpu_count()})")
    print(f"# 3D RPY products per SIMD path, RAYON_NUM_THREADS = {threads}, numpy {np.__version__}")
    rates: dict[tuple[str, int, str], float] = {}
    loads: dict[str, float] = {}
    for isa in ISAS:
        env = dict(os.environ, FIBERRS_ISA=isa)
        cmd = [sys.executable, __file__, "--child", "--sizes", ",".join(map(str, sizes))]
        cmd += ["--repeat", str(repeat)]
        run = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if run.returncode != 0:
            print(f"{isa}: not run ({run.stderr.strip().splitlines()[-1:]})")
            continue
        rows = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
        for r in rows:
            rates[(isa, r["n"], r["case"])] = r["pairs"] / r["s"]
        loads[isa] = max((r["load"] for r in rows), default=float("nan"))
    numpy_rate = {}
    for n in sizes:
        p, a, f = random_beads(n)
        rows = min(n, 128)
        chunk = max(8, min(256, int(2e7 // (3 * n))))
        t, _ = best(partial(numpy_rpy_matvec, p, a, f, rows, chunk), 1)
        numpy_rate[n] = n * n / (t * n / rows)
    isas = [i for i in ISAS if i in loads]
    head = f"{'case':>10} {'N':>6} {'numpy':>9} " + " ".join(f"{i:>20}" for i in isas)
    print(head + "\n" + "-" * len(head))
    for n in sizes:
        for case in ("free sym", "wall sym", "free rect", "wall rect"):
            cells = []
            for isa in isas:
                rate = rates.get((isa, n, case), float("nan"))
                cells.append(f"{rate:9.2e} ({rate / numpy_rate[n]:5.0f}x)")
            print(f"{case:>10} {n:>6} {numpy_rate[n]:9.2e} " + " ".join(f"{c:>20}" for c in cells))
    for isa in isas:
        ratios = [
            rates[(isa, n, f"free {k}")] / rates[(isa, n, f"wall {k}")]
            for n in sizes
            for k in ("sym", "rect")
        ]
        print(
            f"{isa}: wall / free time per size (sym, rect): "
            + ", ".join(f"{r:.2f}" for r in ratios)
        )
    print(
        "pairs/s (x numpy's free-space product, same run); CPU seconds per wall second, worst "
        "case: " + ", ".join(f"{i} {loads[i]:.2f}" for i in isas)
    )


if __name__ == "__main__":
    main()
