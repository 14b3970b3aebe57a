"""Bit-identical trajectories across repeated runs and rayon thread counts."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

SCRIPT = r"""
import hashlib, sys
import numpy as np
import fiberrs
case = fiberrs.Case(n_beads=24, Be=80.0, xi=1.5, alpha=2.0, ds_over_C=0.02, n_rings=5,
                    Dx_over_L=0.1, Dy_over_L=0.8)
res = fiberrs.Simulation(case).run(3.0, n_frames=7)
rng = np.random.default_rng(0)
p = rng.uniform(0, 30, (3000, 3)); a = rng.uniform(0.5, 1.5, 3000); f = rng.normal(size=p.shape)
u = fiberrs.rpy_matvec(p, a, f)
h = hashlib.sha256(res.positions.tobytes() + u.tobytes()).hexdigest()
print(h)
"""


def _run(threads: int, cache: str) -> str:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads), FIBERRS_CACHE_DIR=cache)
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_bit_identical_across_thread_counts_and_repeats(tmp_path) -> None:
    cache = str(tmp_path)
    one = _run(1, cache)
    two = _run(2, cache)
    again = _run(2, cache)
    assert one == two == again


def test_repeated_matvec_is_bit_identical() -> None:
    import fiberrs

    rng = np.random.default_rng(1)
    p = rng.uniform(0, 20, (2500, 3))
    a = rng.uniform(0.2, 1.0, 2500)
    f = rng.normal(size=p.shape)
    first = fiberrs.rpy_matvec(p, a, f)
    for _ in range(3):
        assert np.array_equal(fiberrs.rpy_matvec(p, a, f), first)
