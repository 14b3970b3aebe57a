"""Brownian motion (SPEC §13): the parameters, the stochastic integrator against the exact
equilibria of SPEC §13.2, fluctuation-dissipation with a held obstacle, the drift above a wall
against a Metropolis sampling, the limit kT -> 0, bad input, and an exact resume.

Statistical checks and their false-failure rates. Every run uses a fixed seed, so a test
either always passes or always fails; the rates say how likely a correct integrator would be to
fail with some *other* seed:

* time averages of a run are judged with batch means (``N_BATCH`` batches, each much longer
  than the correlation time): the estimate over its batch standard error is Student-t with
  ``N_BATCH - 1`` degrees of freedom, and ``|t| > 5`` has probability ``P_T5`` (2e-4 at 19
  degrees of freedom, computed in :func:`_p_t5`);
* the Metropolis reference averages independent chains (normal: ``P(|z| > 5) = 5.7e-7``);
* the covariance test bounds each entry at 5 standard errors of a sample covariance (normal to
  ``O(1/N)``; at most 78 entries: a family-wise rate below 1e-4).

The integrator's own bias (weak order 1) is kept well below these bounds by the step sizes,
checked in the test of each: what is asserted is the exact value within 5 standard errors.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cases import FAST, FREE
from fiberrs import Case, ConfigError, Fiber, Obstacle, Scene, Simulation, Wall
from fiberrs.errors import StepSizeError
from fiberrs.io import load
from scipy import integrate, special, stats
from support import cli, stopped_run

N_BATCH = 20


def _p_t5() -> float:
    """P(|t| > 5) for Student's t with N_BATCH - 1 degrees of freedom."""
    return float(2 * stats.t.sf(5.0, N_BATCH - 1))


def test_stated_false_failure_rate() -> None:
    assert _p_t5() < 3e-4


def batch_mean(x: np.ndarray) -> tuple[float, float]:
    """Mean of a time series (along axis 0, averaged over any other axes first) and its
    standard error from N_BATCH batch means."""
    x = np.asarray(x, dtype=float).reshape(len(x), -1).mean(axis=1)
    n = len(x) // N_BATCH * N_BATCH
    means = x[:n].reshape(N_BATCH, -1).mean(axis=1)
    return float(means.mean()), float(means.std(ddof=1) / math.sqrt(N_BATCH))


def chain_scene(n_beads: int, planar: bool, *, bending: float, stretching: float) -> Scene:
    """A free chain (a = 1/2, bond 1, eta = 1), no gravity, no self-contact, kT = 1."""
    x = np.arange(n_beads, dtype=float)
    pos = np.column_stack([x, 0.2 * np.sin(x), np.zeros(n_beads) if planar else 0.1 * x])
    fiber = Fiber(
        pos, radius=0.5, bending_modulus=bending, weight=0.0, stretching_modulus=stretching
    )
    return Scene(fibers=[fiber], fiber_fiber_repulsion=False, kT=1.0, seed=2026)


def joint_cosines(pos: np.ndarray) -> np.ndarray:
    t = np.diff(pos, axis=1)
    t /= np.linalg.norm(t, axis=2, keepdims=True)
    return np.sum(t[:, 1:] * t[:, :-1], axis=2)


def bond_lengths(pos: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(pos, axis=1), axis=2)


# ----------------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------------


def test_kT_and_seed_are_parameters_with_their_groups() -> None:
    case = Case(**FAST, kT=0.01, seed=7)
    assert case.peclet_number == pytest.approx(100.0)
    assert case.persistence_ratio == pytest.approx(100.0 / FAST["Be"])
    assert "Pe = 100" in case.describe_thermal()
    assert Case(**FAST).kT == 0.0 and Case(**FAST).peclet_number == math.inf
    assert case.scene(np.asarray(Simulation(Case(**FAST)).initial_positions)).kT == 0.01
    with pytest.raises(ConfigError, match="kT: must be >= 0"):
        Case(**FAST, kT=-1.0)
    with pytest.raises(ConfigError, match="seed: required when kT > 0"):
        Case(**FAST, kT=0.01)
    with pytest.raises(ConfigError, match="seed: required when kT > 0"):
        chain_scene(4, False, bending=1.0, stretching=10.0).replace(seed=None)
    with pytest.raises(ConfigError, match="dt: required when kT > 0"):
        Simulation(case)


def test_kT_in_case_files_and_the_command_line(tmp_path: Path, env: dict[str, str]) -> None:
    sim = Simulation(Case(**FAST, kT=0.01, seed=7), dt=0.02, noise="cholesky")
    path = sim.to_toml(tmp_path / "b.toml", t_end=0.2, n_frames=3)
    text = path.read_text()
    assert "kT = 0.01" in text and "seed = 7" in text and "dt = 0.02" in text
    back = Simulation.from_toml(path)
    assert back.case.kT == 0.01 and back.case.seed == 7
    assert back.dt == 0.02 and back.noise == "cholesky"
    proc = cli("validate", path, env=env)
    assert proc.returncode == 0 and "Pe = 100" in proc.stdout, proc.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("seed = 7", ""))
    proc = cli("validate", bad, env=env)
    assert proc.returncode != 0 and "seed" in proc.stderr


def test_kT_zero_is_the_deterministic_model_bit_for_bit() -> None:
    runs = [
        Simulation(Case(**FAST, **extra), integrator="rust").run(2.0, 5)
        for extra in ({}, {"kT": 0.0}, {"kT": 0.0, "seed": 3})
    ]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.positions, runs[0].positions)


# ----------------------------------------------------------------------------------------------
# Exact equilibria of a free chain (SPEC §13.2)
# ----------------------------------------------------------------------------------------------

#: bending kappa_B = B / 2a = 2 kT, stretching: bond-length standard deviation 0.14 (of 1)
BEND, STRETCH = 2.0, 50.0


@pytest.mark.parametrize("planar", [False, True], ids=["3d", "plane"])
def test_free_chain_joint_angles_and_bond_lengths(planar: bool) -> None:
    scene = chain_scene(6, planar, bending=BEND, stretching=STRETCH)
    sim = Simulation(scene, dt=0.02, planar=planar)
    assert sim.system.planar == planar
    res = sim.run(3000.0, 3001)
    pos = res.positions[101:]  # 100 time units (about 50 bending relaxation times) dropped
    beta_k = BEND / (2 * 0.5)
    bessel = special.i1(beta_k) / special.i0(beta_k)  # density exp(beta k cos th), circle
    langevin = 1 / math.tanh(beta_k) - 1 / beta_k  # sin th exp(beta k cos th), sphere
    exact_cos, other = (bessel, langevin) if planar else (langevin, bessel)
    jac = 1 if planar else 2  # bond-length density l^jac exp(-beta S (l - 2a)^2 / 4a)
    mean, se = batch_mean(joint_cosines(pos))
    assert abs(mean - exact_cos) < 5 * se, (mean, se, exact_cos)
    assert abs(mean - other) > 5 * se  # informative: the other geometry's law is excluded

    def density(ell: float) -> float:
        return ell**jac * math.exp(-STRETCH * (ell - 1.0) ** 2 / (4 * 0.5))

    norm = integrate.quad(density, 0.0, 3.0)[0]
    exact_l = integrate.quad(lambda ell: ell * density(ell), 0.0, 3.0)[0] / norm
    exact_l2 = integrate.quad(lambda ell: ell**2 * density(ell), 0.0, 3.0)[0] / norm
    bonds = bond_lengths(pos)
    mean, se = batch_mean(bonds)
    assert abs(mean - exact_l) < 5 * se, (mean, se, exact_l)
    assert abs(exact_l - 1.0) > 10 * se  # the Jacobian l^jac is resolved, not just the spring
    mean2, se2 = batch_mean(bonds**2)
    assert abs(mean2 - exact_l2) < 5 * se2, (mean2, se2, exact_l2)


# ----------------------------------------------------------------------------------------------
# Fluctuation-dissipation with a held obstacle
# ----------------------------------------------------------------------------------------------


def obstacle_scene(planar_ok: bool) -> Scene:
    """A 4-bead fiber resting near a ring of 16 obstacle beads (one slice)."""
    phi = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.column_stack([0.4 * np.cos(phi), 0.4 * np.sin(phi), np.zeros(16)])
    x = np.linspace(-0.15, 0.15, 4)
    z = np.zeros(4) if planar_ok else np.full(4, 0.02)
    fiber = Fiber(np.column_stack([x, np.full(4, 0.56), z]), radius=0.05, bending_modulus=1.0)
    return Scene(
        fibers=[fiber],
        obstacles=[Obstacle.from_beads(ring, np.full(16, 0.08))],
        kT=1.0,
        seed=1,
    )


@pytest.mark.parametrize(
    ("planar", "noise"),
    [(False, "cholesky"), (False, "lanczos"), (True, "cholesky"), (True, "lanczos")],
)
def test_noise_covariance_is_the_effective_mobility(planar: bool, noise: str) -> None:
    sim = Simulation(obstacle_scene(planar), dt=1e-3, planar=planar)
    system = sim.system
    y = np.asarray(system.state_from_positions(sim.initial_positions))
    n = 10000
    # a Lanczos error of 1e-6 is far below the sampling error 1/sqrt(n) = 1e-2
    w = np.asarray(system.brownian_samples(y, n, seed=5, noise=noise, lanczos_tolerance=1e-6))
    meff = np.asarray(system.effective_mobility(sim.initial_positions))
    cov = w.T @ w / n  # the mean is zero: E[w w^T] = M_eff
    d = np.sqrt(np.diag(meff))
    se = np.sqrt((np.outer(d, d) ** 2 + meff**2) / n)
    z = np.abs(cov - meff) / se
    assert z.max() < 5, (z.max(), np.unravel_index(z.argmax(), z.shape))
    # the obstacle matters: M_eff differs from the free mobility by far more than the noise
    free = Simulation(Scene(fibers=list(sim.scene.fibers)), planar=planar)
    m_ff = np.asarray(free.system.effective_mobility(sim.initial_positions))
    assert np.max(np.abs(cov - m_ff) / se) > 20


def test_rfd_mean_is_the_divergence_of_the_effective_mobility() -> None:
    sim = Simulation(obstacle_scene(True), dt=1e-3)
    system = sim.system
    y = np.asarray(system.state_from_positions(sim.initial_positions))
    n = 20000
    samples = np.asarray(system.brownian_samples(y, n, what="divergence", seed=9))
    h = 1e-6
    div = np.zeros(y.size)
    for j in range(y.size):
        yp, ym = y.copy(), y.copy()
        yp[j] += h
        ym[j] -= h
        mp = np.asarray(system.effective_mobility(system.positions_from_state(yp)))
        mm = np.asarray(system.effective_mobility(system.positions_from_state(ym)))
        div += (mp[:, j] - mm[:, j]) / (2 * h)
    se = samples.std(axis=0, ddof=1) / math.sqrt(n)
    assert np.all(np.abs(samples.mean(axis=0) - div) < 5 * se)
    assert np.max(np.abs(div) / se) > 20  # nonzero with the obstacle


# ----------------------------------------------------------------------------------------------
# The drift: a short stiff fiber above a wall under gravity against Metropolis
# ----------------------------------------------------------------------------------------------

#: bead radius, weight of a fiber (its height scale kT / W = 0.33 = 0.67 a: the beads stay
#: where the wall changes their mobility most), repulsion at contact, moduli (a stiff fiber)
A, W_TOTAL, F_R, WALL_BEND, WALL_STRETCH = 0.5, 3.0, 20.0, 20.0, 200.0
#: fibers of a run, 80 apart along x: independent samples of the same density (the mobility
#: couples them, which changes the dynamics but not the equilibrium)
N_WALL_FIBERS = 4


def wall_scene() -> Scene:
    line = np.array([[-1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    fibers = [
        Fiber(
            line + [80.0 * k, 0.0, 0.0],
            radius=A,
            bending_modulus=WALL_BEND,
            weight=W_TOTAL,
            stretching_modulus=WALL_STRETCH,
        )
        for k in range(N_WALL_FIBERS)
    ]
    return Scene(
        fibers=fibers,
        repulsion_strength=F_R,
        wall=Wall(point=(0.0, 0.0, 0.0), normal=(0.0, 1.0, 0.0)),
        kT=1.0,
        seed=11,
    )


def wall_energy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """SPEC §2, §3.1 and gravity for beads at (x, y) (arrays (..., 3)) above the wall y = 0:
    the contact with the wall is half the pair potential of the bead and its image at 2y."""
    dx, dy = np.diff(x, axis=-1), np.diff(y, axis=-1)
    ell = np.hypot(dx, dy)
    e = WALL_STRETCH / (4 * A) * np.sum((ell - 2 * A) ** 2, axis=-1)
    tx, ty = dx / ell, dy / ell
    cos = tx[..., 1:] * tx[..., :-1] + ty[..., 1:] * ty[..., :-1]
    e += WALL_BEND / (2 * A) * np.sum(1 - cos, axis=-1)
    e += W_TOTAL / 3 * np.sum(y, axis=-1)
    sigma = 2 * A
    rc2, big_q = (1.1 * sigma) ** 2, (1.1 * sigma) ** 2 - sigma**2
    q = np.clip(rc2 - (2 * y) ** 2, 0.0, None)
    e += np.sum(0.5 * F_R * q**5 / (10 * sigma * big_q**4), axis=-1)
    return e


def metropolis_heights(n_chains: int = 1000, n_steps: int = 4000, seed: int = 4) -> np.ndarray:
    """Independent chains' mean centre-of-mass heights (kT = 1), cycling through moves of one
    bead, a translation of the fiber along y, and a rotation of the fiber about its middle."""
    rng = np.random.default_rng(seed)
    x = np.tile([-1.0, 0.0, 1.0], (n_chains, 1))
    y = np.full((n_chains, 3), 1.0)
    e = wall_energy(x, y)
    out = np.zeros(n_chains)
    kept = 0
    rows = np.arange(n_chains)
    for step in range(n_steps):
        kind = step % 3
        if kind == 0:  # a bead's move
            bead = rng.integers(0, 3, n_chains)
            nx, ny = x.copy(), y.copy()
            nx[rows, bead] += rng.normal(0, 0.04, n_chains)
            ny[rows, bead] += rng.normal(0, 0.04, n_chains)
        elif kind == 1:  # a move of the whole fiber along y
            nx, ny = x, y + rng.normal(0, 0.1, (n_chains, 1))
        else:  # a rotation of the whole fiber about its middle bead
            phi = rng.normal(0, 0.1, (n_chains, 1))
            cx, cy = x[:, 1:2], y[:, 1:2]
            c, s = np.cos(phi), np.sin(phi)
            nx = cx + c * (x - cx) - s * (y - cy)
            ny = cy + s * (x - cx) + c * (y - cy)
        ok = np.all(ny > 0, axis=1)
        ne = np.where(ok, wall_energy(nx, np.where(ny > 0, ny, 1.0)), np.inf)
        accept = rng.random(n_chains) < np.exp(-(ne - e))
        x = np.where(accept[:, None], nx, x)
        y = np.where(accept[:, None], ny, y)
        e = np.where(accept, ne, e)
        if step >= n_steps // 3:
            out += y.mean(axis=1)
            kept += 1
    return out / kept


def test_drift_above_a_wall_samples_the_boltzmann_density() -> None:
    """The mean centre-of-mass height of a stiff 3-bead fiber above a wall under gravity:
    the stochastic run (dt = 0.04; 4 fibers, 2000 time units, about 80 height correlation
    times each) against independent Metropolis chains of the same energy; without the drift
    kT div M_eff the beads crowd the wall, where their mobility is small."""
    sim = Simulation(wall_scene(), dt=0.04)
    system = sim.system
    assert system.planar
    rng = np.random.default_rng(0)  # the test's energy is the model's
    one = Simulation(wall_scene().replace(fibers=wall_scene().fibers[:1]), dt=0.04)
    for _ in range(5):
        p = np.array([[-1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
        p[:, :2] += rng.normal(0, 0.1, (3, 2))
        p[:, 1] = rng.uniform(0.45, 0.6, 3)
        want = wall_energy(p[None, :, 0], p[None, :, 1])[0]
        assert one.energy(p) == pytest.approx(want, rel=1e-12, abs=1e-12)
    chains = metropolis_heights()
    ref, ref_se = float(chains.mean()), float(chains.std(ddof=1) / math.sqrt(len(chains)))

    def heights(drift: bool, t_end: float) -> tuple[float, float]:
        y0 = np.asarray(system.state_from_positions(sim.initial_positions))
        seen: list[float] = []
        out = system.integrate_brownian(
            y0,
            0.0,
            np.linspace(0.0, t_end, 2001),
            kT=1.0,
            dt=0.04,
            seed=21,
            drift=drift,
            on_frame=lambda k, t, y, w: seen.append(float(np.mean(y[1::2]))),
        )
        assert out["status"] == "completed", out["message"]
        return batch_mean(np.asarray(seen[101:]))

    mean, se = heights(True, 2000.0)
    assert abs(mean - ref) < 5 * math.hypot(se, ref_se), (mean, se, ref, ref_se)
    wrong, wrong_se = heights(False, 1000.0)
    assert abs(wrong - ref) > 5 * math.hypot(wrong_se, ref_se), (wrong, wrong_se, ref)


# ----------------------------------------------------------------------------------------------
# kT -> 0, bad input, resume
# ----------------------------------------------------------------------------------------------


def test_small_kT_recovers_the_deterministic_trajectory() -> None:
    det = Simulation(Case(**FREE), integrator="rust", rtol=1e-10, atol=1e-12).run(1.0, 2)
    errors = []
    for dt in (0.02, 0.01):
        sim = Simulation(Case(**FREE, kT=1e-14, seed=1), dt=dt)
        res = sim.run(1.0, 2)
        errors.append(float(np.max(np.abs(res.positions[-1] - det.positions[-1]))))
    moved = float(np.max(np.abs(det.positions[-1] - det.positions[0])))
    # first order in dt (at least): halving dt at least nearly halves the error
    assert errors[1] < 0.6 * errors[0], errors
    assert errors[1] < 0.01 * moved, (errors, moved)


def test_an_unstable_step_is_named() -> None:
    sim = Simulation(Case(**FREE, kT=10.0, seed=1), dt=1.0)
    with pytest.raises(StepSizeError, match="dt: the stochastic step") as info:
        sim.run(2.0, 3)
    assert info.value.result.n_frames == 1  # the initial frame stands


CASE = """
[fiber]
n_beads = 8
Be = 50.0
Dy_over_L = 0.0
initial_shape = "straight"
kT = 0.001
seed = 12
[obstacle]
enabled = false
[solver]
dt = 0.005
[run]
t_end = 1.0
n_frames = 21
"""


def test_killed_stochastic_run_resumes_bit_for_bit(tmp_path: Path, env: dict[str, str]) -> None:
    case = tmp_path / "b.toml"
    case.write_text(CASE)
    full = tmp_path / "full.h5"
    proc = cli("run", case, "-o", full, env=env)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "run.h5"
    killed = stopped_run(case, out, env, moment="frame", k=9, sig="SIGKILL")
    assert killed.returncode == -9, killed.stderr
    assert load(out).n_frames == 9
    resumed = cli("run", case, "-o", out, "--resume", env=env)
    assert resumed.returncode == 0, resumed.stderr
    a, b = load(full), load(out)
    assert b.status == "completed" and b.n_frames == 21
    np.testing.assert_array_equal(b.positions, a.positions)


THREADS_SCRIPT = r"""
import hashlib
import fiberrs
case = fiberrs.Case(n_beads=24, Be=80.0, xi=1.5, alpha=2.0, ds_over_C=0.02, n_rings=3,
                    Dx_over_L=0.1, Dy_over_L=0.8, kT=1e-3, seed=5)
for noise in ("cholesky", "lanczos"):
    res = fiberrs.Simulation(case, dt=2e-3, noise=noise, planar=False).run(0.1, n_frames=3)
    print(noise, hashlib.sha256(res.positions.tobytes()).hexdigest())
"""


def test_stochastic_run_is_bit_identical_across_thread_counts(tmp_path: Path) -> None:
    """A 3-ring obstacle (a 3D state, the drift on), both noise methods, 1 and 2 threads."""
    out = []
    for threads in (1, 2):
        env = dict(os.environ, RAYON_NUM_THREADS=str(threads), FIBERRS_CACHE_DIR=str(tmp_path))
        proc = subprocess.run(
            [sys.executable, "-c", THREADS_SCRIPT], env=env, capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        out.append(proc.stdout)
    assert out[0] == out[1]
    assert len(set(out[0].split()[1::2])) == 2  # the two methods give different draws


def test_a_sweep_over_seeds(tmp_path: Path) -> None:
    """``seed`` (and ``kT``) are sweep axes like any Case keyword: different seeds give
    different trajectories, a repeated seed the same one."""
    pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    from fiberrs.config import parse_case_toml
    from fiberrs.sweep import sweep

    base = parse_case_toml(CASE.replace("t_end = 1.0", "t_end = 0.2").replace("21", "5"))
    res = sweep(
        base,
        [{"seed": 1}, {"seed": 2}, {"seed": 1, "kT": 0.002}],
        tmp_path / "s",
        executor="serial",
    )
    assert res.counts == {"completed": 3}, res.table
    a, b, c = (r.positions for r in res.results())
    assert not np.array_equal(a, b)
    assert not np.array_equal(a, c)  # same stream, another kT
    same = {**FREE, "Dx_over_L": 0.05}  # the case of CASE
    again = Simulation(Case(**same, kT=0.001, seed=1), dt=0.005).run(0.2, 5)
    np.testing.assert_array_equal(again.positions, a)
