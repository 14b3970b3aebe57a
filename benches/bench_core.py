"""Benchmark of the Rust core: RPY matrix-free products, System.rhs / System.jacobian, and the
obstacle factorization of the System constructor.

    python benches/bench_core.py [--quick]

The RPY matvec is compared, in the same run, with a straightforward vectorised numpy
implementation of the same product (dense blocks built chunk by chunk over rows). Nothing is
asserted: the numbers depend on the machine and on what else runs on it (every timing is the
best of several repeats, and the CPU time used per wall second is printed so that a shared
machine shows up).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import time
from functools import partial

import numpy as np
from fiberrs import _core

# Flops of the AVX-512 symmetric kernel per unordered far pair (FMA = 2 flops; the mask compare
# and the 14-bit rsqrt estimate count 0 and 1): separation 3, r^2 5, near test 2, 1/r 11,
# f and g/r^2 10, target velocity 6 + 12, reciprocal velocity 6 + 12  ->  67.
FLOPS_PER_UNORDERED_PAIR = 67
FLOPS_PER_ORDERED_PAIR = FLOPS_PER_UNORDERED_PAIR / 2


# --------------------------------------------------------------------------------------------
# Machine


def machine() -> dict:
    info = {"cores": os.cpu_count() or 1, "ghz": None, "model": "?", "source": "?"}
    try:
        text = open("/proc/cpuinfo").read()
        mhz = [float(m) for m in re.findall(r"^cpu MHz\s*:\s*([\d.]+)", text, re.M)]
        model = re.findall(r"^model name\s*:\s*(.+)$", text, re.M)
        if mhz:
            info["ghz"] = max(mhz) / 1000
            info["source"] = "/proc/cpuinfo 'cpu MHz' (nominal; turbo may be higher)"
        if model:
            info["model"] = model[0].strip()
        info["avx512"] = " avx512f " in text
    except OSError:
        pass
    if info["ghz"] is None:
        try:
            out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
            m = re.search(r"CPU max MHz:\s*([\d.]+)", out)
            if m:
                info["ghz"] = float(m.group(1)) / 1000
                info["source"] = "lscpu 'CPU max MHz'"
        except OSError:
            pass
    if info["ghz"] is None:
        info["ghz"] = 2.0
        info["source"] = "assumed (no clock found)"
    # cores x GHz x 2 FMA units x 8 lanes x 2 flops
    info["peak"] = info["cores"] * info["ghz"] * 1e9 * 2 * 8 * 2
    return info


def best_time(fn, repeat: int, min_time: float = 0.2) -> tuple[float, float]:
    """Best mean time per call over `repeat` batches (each batch >= min_time), and CPU/wall."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    reps = max(1, int(min_time / once))
    best = float("inf")
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    load = (time.process_time() - c0) / max(time.perf_counter() - w0, 1e-9)
    return best, load


# --------------------------------------------------------------------------------------------
# numpy baseline of the RPY product (eta = 1)


def numpy_rpy_block_product(tp, ta, sp, sa, forces, self_offset=None, viscosity=1.0):
    """Velocities of targets (tp, ta) from forces on sources (sp, sa): dense 3x3 blocks, all
    three regimes, vectorised over the (targets x sources) pairs. With `self_offset` the targets
    are sources self_offset, self_offset+1, ... and their self term is used."""
    d = tp[:, None, :] - sp[None, :, :]
    r2 = np.einsum("ijk,ijk->ij", d, d)
    r = np.sqrt(r2)
    ai, aj = ta[:, None], sa[None, :]
    s2 = ai**2 + aj**2
    with np.errstate(divide="ignore", invalid="ignore"):
        f1 = (1 + s2 / (3 * r2)) / (8 * np.pi * viscosity * r)
        g1 = (1 - s2 / r2) / (8 * np.pi * viscosity * r)
        c = 1 / (6 * np.pi * viscosity * ai * aj * 32 * r**3)
        f2 = c * (16 * r**3 * (ai + aj) - ((ai - aj) ** 2 + 3 * r2) ** 2)
        g2 = c * 3 * ((ai - aj) ** 2 - r2) ** 2
        far = r > ai + aj
        mid = (~far) & (r > np.abs(ai - aj))
        f = np.where(far, f1, np.where(mid, f2, 1 / (6 * np.pi * viscosity * np.maximum(ai, aj))))
        gg = np.where(far, g1, np.where(mid, g2, 0.0)) / r2
    if self_offset is not None:
        k = np.arange(len(ta))
        f[k, k + self_offset] = 1 / (6 * np.pi * viscosity * ta)
        gg[k, k + self_offset] = 0.0
    gg = np.nan_to_num(gg, nan=0.0, posinf=0.0, neginf=0.0)
    dF = np.einsum("ijk,jk->ij", d, forces)
    return f @ forces + np.einsum("ij,ijk->ik", gg * dF, d)


def numpy_rpy_matvec(p, a, forces, row_stop, chunk):
    """Rows 0..row_stop of U = M F, in chunks of rows (bounded memory)."""
    out = np.empty((row_stop, 3))
    for i0 in range(0, row_stop, chunk):
        i1 = min(i0 + chunk, row_stop)
        out[i0:i1] = numpy_rpy_block_product(p[i0:i1], a[i0:i1], p, a, forces, self_offset=i0)
    return out


def random_beads(n, seed=0):
    """Polydisperse beads (radii 0.2-1.5) at number density 1/8: ~2 near pairs per bead."""
    rng = np.random.default_rng(seed)
    p = rng.random((n, 3)) * 2.0 * n ** (1 / 3)
    a = rng.uniform(0.2, 1.5, n)
    f = rng.standard_normal((n, 3))
    return p, a, f


def bench_matvec(sizes, repeat, numpy_rows_max, info):
    print("\n## RPY matrix-free product U = M F (rpy_matvec), ordered pairs N^2 per product")
    print(
        f"flops per ordered pair: {FLOPS_PER_ORDERED_PAIR} (kernel: {FLOPS_PER_UNORDERED_PAIR} per "
        "unordered pair, each evaluated once; FMA = 2)"
    )
    print(
        f"peak: {info['cores']} cores x {info['ghz']:.2f} GHz x 2 FMA units x 8 lanes x 2 flops "
        f"= {info['peak'] / 1e9:.1f} GFLOP/s  (clock from {info['source']})"
    )
    hdr = (
        f"{'N':>7} {'fiberrs ms':>11} {'pairs/s':>10} {'%peak':>6} {'cpu/wall':>8} "
        f"{'numpy ms':>10} {'numpy pairs/s':>13} {'rows timed':>10} {'ratio':>7} "
        f"{'max rel err':>11}"
    )
    print(hdr)
    print("-" * len(hdr))
    notes = []
    for n in sizes:
        p, a, f = random_beads(n)
        t, load = best_time(partial(_core.rpy_matvec, p, a, f), repeat)
        u = _core.rpy_matvec(p, a, f)
        rows = min(n, numpy_rows_max)
        chunk = max(8, min(256, int(2e7 // (3 * n))))
        tn, _ = best_time(
            partial(numpy_rpy_matvec, p, a, f, rows, chunk), 1 if rows < n else repeat, 0.0
        )
        un = numpy_rpy_matvec(p, a, f, rows, chunk)
        err = np.abs(un - u[:rows]).max() / np.abs(un).max()
        tn_full = tn * n / rows
        if rows < n:
            notes.append(n)
        rate = n * n / t
        frac = rate * FLOPS_PER_ORDERED_PAIR / info["peak"]
        print(
            f"{n:>7} {t * 1e3:>11.2f} {rate:>10.3e} {100 * frac:>5.1f}% "
            f"{load:>8.2f} {tn_full * 1e3:>10.1f} {n * n / tn_full:>13.3e} {rows:>10} "
            f"{tn_full / t:>6.0f}x {err:>11.1e}"
        )
    if notes:
        print(
            f"numpy at N = {', '.join(map(str, notes))}: only the first rows were computed and "
            "timed; "
            "its time is extrapolated linearly to all N rows (time x N / rows)."
        )
    print(
        "ratio = numpy time / fiberrs time; max rel err = |U_numpy - U_fiberrs|max / |U_numpy|max "
        "over the rows numpy computed."
    )


def bench_rect(repeat):
    print("\n## Rectangular product M_TS F_S (rpy_matvec_rect; includes the Python call)")
    hdr = (
        f"{'targets x sources':>18} {'fiberrs us':>11} {'pairs/s':>10} {'numpy us':>10} "
        f"{'ratio':>7}"
        f" {'max abs err':>9}"
    )
    print(hdr)
    print("-" * len(hdr))
    rng = np.random.default_rng(3)
    for nt, ns in [(100, 75), (1500, 318), (318, 1500)]:
        tp, tr = rng.random((nt, 3)) * 8, rng.uniform(0.05, 0.3, nt)
        sp, sr = rng.random((ns, 3)) * 8, rng.uniform(0.05, 0.3, ns)
        f = rng.standard_normal((ns, 3))
        t, _ = best_time(partial(_core.rpy_matvec_rect, tp, tr, sp, sr, f), repeat)
        tn, _ = best_time(partial(numpy_rpy_block_product, tp, tr, sp, sr, f), repeat)
        err = np.abs(
            numpy_rpy_block_product(tp, tr, sp, sr, f) - _core.rpy_matvec_rect(tp, tr, sp, sr, f)
        ).max()
        print(
            f"{f'{nt} x {ns}':>18} {t * 1e6:>11.1f} {nt * ns / t:>10.3e} {tn * 1e6:>10.0f} "
            f"{tn / t:>6.0f}x"
            f" {err:>9.1e}"
        )


# --------------------------------------------------------------------------------------------
# System.rhs / System.jacobian


def make_system(n_f, n_o, slices, xi=1.0):
    a = 1.0 / (2 * n_f)
    a_o = 2 * a
    bend = 0.01  # W L^3 / Be with W = L = 1, Be = 100
    theta = 2 * np.pi * np.arange(n_o) / n_o
    ring = 0.5 / xi * np.column_stack([np.cos(theta), np.sin(theta), np.zeros(n_o)])
    ms = range(-(slices // 2), slices // 2 + 1) if slices > 1 else [0]
    obs = np.vstack([ring + [0.0, 0.0, np.sqrt(3) * a_o * m] for m in ms])
    x = (np.arange(n_f) - (n_f - 1) / 2) * 2 * a
    fiber = np.column_stack([x, np.full(n_f, 0.6), np.zeros(n_f)])
    sys = _core.System(
        fiber_n_beads=[n_f],
        fiber_radius=[a],
        bending_modulus=[bend],
        stretching_modulus=[4 * bend / a**2],
        bead_force=[[0.0, -1.0 / n_f, 0.0]],
        obstacle_positions=obs,
        obstacle_radii=np.full(len(obs), a_o),
        repulsion_strength=4.0,
        planar=True,
    )
    return sys, sys.state_from_positions(fiber)


def bench_system(cases, repeat):
    print(
        "\n## System.rhs and System.jacobian (planar, fiber at y = 0.6 above a ring of radius 0.5)"
    )
    hdr = (
        f"{'N_F':>5} {'N_O/slice':>9} {'slices':>6} {'N_O':>5} {'rhs us':>9} "
        f"{'jacobian ms':>12} {'cpu/wall':>8}"
    )
    print(hdr)
    print("-" * len(hdr))
    for n_f, n_o, slices in cases:
        sys, y = make_system(n_f, n_o, slices)
        t_rhs, _ = best_time(partial(sys.rhs, 0.0, y), repeat)
        t_jac, load = best_time(partial(sys.jacobian, 0.0, y), repeat)
        print(
            f"{n_f:>5} {n_o:>9} {slices:>6} {n_o * slices:>5} {t_rhs * 1e6:>9.1f} "
            f"{t_jac * 1e3:>12.2f} {load:>8.2f}"
        )


def available_bytes():
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def bench_constructor(n_o_total):
    print("\n## System constructor with a large obstacle (dense M_OO, Cholesky with faer)")
    slices = 25
    per = n_o_total // slices
    n = 3 * per * slices
    need = 3 * n * n * 8  # the System's matrix + numpy's matrix and its factor
    avail = available_bytes()
    if avail is not None and need > 0.8 * avail:
        print(f"skipped: needs ~{need / 2**30:.1f} GiB, {avail / 2**30:.1f} GiB available")
        return
    t0 = time.perf_counter()
    sys, _ = make_system(127, per, slices)
    t = time.perf_counter() - t0
    flops = n**3 / 3
    print(
        f"N_O = {per * slices} ({slices} slices of {per}), {n} unknowns: {t:.2f} s, "
        f"{flops / t / 1e9:.1f} GFLOP/s (n^3/3 over the whole constructor, incl. filling M_OO)"
    )
    obs = np.asarray(sys.obstacle_positions)
    rad = np.asarray(sys.obstacle_radii)
    del sys
    m = _core.rpy_matrix(obs, rad)
    t0 = time.perf_counter()
    np.linalg.cholesky(m)
    tn = time.perf_counter() - t0
    print(
        f"numpy.linalg.cholesky of the same M_OO (LAPACK, factorization only): {tn:.2f} s, "
        f"{flops / tn / 1e9:.1f} GFLOP/s; ratio numpy/fiberrs (fiberrs incl. fill) = {tn / t:.2f}"
    )
    del m


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="fewer sizes and repeats (under a minute)")
    args = ap.parse_args()
    info = machine()
    threads = os.environ.get("RAYON_NUM_THREADS", "all")
    print(f"# fiberrs core benchmark{' (quick)' if args.quick else ''}")
    print(
        f"CPU: {info['model']}, {info['cores']} logical cores, AVX-512: {info.get('avx512')}, "
        f"RAYON_NUM_THREADS={threads}, numpy {np.__version__}"
    )
    if args.quick:
        bench_matvec([1000, 4000, 10_000, 20_000], repeat=3, numpy_rows_max=128, info=info)
        bench_rect(repeat=3)
        bench_system([(75, 100, 1), (318, 100, 1), (75, 100, 15), (318, 100, 15)], repeat=3)
        bench_constructor(2000)
        print("\n(--quick: N_O = 2000 for the constructor; the full run uses 5000.)")
    else:
        bench_matvec([1000, 4000, 10_000, 20_000], repeat=5, numpy_rows_max=1024, info=info)
        bench_rect(repeat=5)
        cases = [(nf, no, s) for s in (1, 15) for no in (50, 100) for nf in (75, 127, 318)]
        bench_system(cases, repeat=5)
        bench_constructor(5000)


if __name__ == "__main__":
    main()
