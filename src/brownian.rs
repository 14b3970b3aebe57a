//! Brownian motion of the fibers past held obstacles (SPEC §13): the Itô equation
//!
//! `dR = [U_F(R) + kT ∇·M_eff] dt + √(2kT) M_eff^{1/2} dW`
//!
//! integrated by a linearly implicit θ-method (θ = ½ by default) on the scene's [`System`]:
//!
//! `(I − θ Δt J) ΔR = Δt (U_F(R) + kT ∇·M_eff) + √(2kT Δt) M_eff^{1/2} W`,
//!
//! with `J ≈ M_eff K` the Jacobian of the deterministic step (SPEC §4.4, §11.1, the same one the
//! BDF uses). For a linear (Ornstein–Uhlenbeck) mode of rate `λ` the θ = ½ step keeps the exact
//! stationary variance for every `Δt λ` (`2DΔt / ((1+hλ/2)² − (1−hλ/2)²) = D/λ`), so the
//! stiff springs neither limit the step nor bias the bond-length density; θ = 1 (implicit
//! Euler) damps them instead (variance `D/λ / (1 + hλ/2)`). The neglected `∂M/∂R F` term and
//! the state dependence of `M_eff` make the scheme weak order 1.
//!
//! **Noise with held obstacles** (SPEC §13.1). Two square roots, both of the exact `M_eff`:
//! - [`NoiseMethod::Cholesky`]: `M_eff = L_S L_Sᵀ` of the dense `M_eff`. This *is* the draw
//!   over fiber and obstacle beads together, `w = L W` with the Cholesky factor of the whole
//!   mobility ordered obstacle first, followed by `w_F − M_FO M_OO⁻¹ w_O`: that factor is
//!   `[[L_OO, 0], [Yᵀ, L_S]]` with `Y = L_OO⁻¹ M_OF`, so `w_O = L_OO W_O`,
//!   `w_F = Yᵀ W_O + L_S W_F` and `M_FO M_OO⁻¹ w_O = Yᵀ W_O`: what is left is `L_S W_F`.
//! - [`NoiseMethod::Lanczos`]: `w = M^{1/2} z` over all beads by the Lanczos (Krylov) method on
//!   the matrix-free product (Ando et al. 2012), stopped when the relative change of the iterate
//!   falls below [`BrownianOptions::lanczos_tolerance`] (the estimate is reported), then
//!   `w_F − M_FO M_OO⁻¹ w_O` with the scene's obstacle solve (dense or conjugate gradients).
//!
//! In the plane (a planar state) the noise is the `xy` part of the 3D draw: its covariance is
//! the `xy` block of `M_eff`, the planar `M_eff` (SPEC §4.2); no out-of-plane noise.
//!
//! **Drift** by random finite differences (Delong et al. 2014):
//! `kT ∇·M_eff ≈ (kT/δ) [M_eff(R + δ/2 W̃) − M_eff(R − δ/2 W̃)] W̃`, `W̃ ~ N(0, I)`, `δ` =
//! [`BrownianOptions::rfd_delta`] × the smallest fiber radius. It is left out only where it is
//! exactly zero: 3D states in free space or a periodic cell with no obstacle (RPY is
//! divergence-free); never with an obstacle, a wall, or a planar state (the `xy` block of the
//! free RPY tensor restricted to the plane has a nonzero divergence).
//!
//! **Random numbers**: one ChaCha12 stream ([`rand_chacha::ChaCha12Rng`], seeded by
//! [`BrownianOptions::seed`]) drawn on one thread in a fixed order, normal variates by
//! [`rand_distr::StandardNormal`]: the trajectory is bit-identical for any number of threads,
//! and the stream's word position ([`RngState`]) resumes it exactly.

use std::ops::ControlFlow;
use std::time::Instant;

use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::{dyn_stack::MemBuffer, dyn_stack::MemStack, Mat, Par};
use nalgebra::{DMatrix, SymmetricEigen};
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha12Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::constraint::{ConstraintRings, ObstacleSolver};
use crate::error::{FiberError, Result};
use crate::integrator::{Failure, Outcome, StepInfo};
use crate::linalg::DenseLu;
use crate::mobility::Beads;
use crate::system::System;

/// How the noise `M_eff^{1/2} W` is drawn (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseMethod {
    /// [`Self::Cholesky`] when the obstacle solve is dense over the whole obstacle and the state
    /// has at most [`CHOLESKY_MAX_DOF`] entries, else [`Self::Lanczos`].
    Auto,
    /// The Cholesky factor of the dense `M_eff` (exact).
    Cholesky,
    /// Lanczos on the matrix-free product over fiber and obstacle beads, then the obstacle
    /// correction.
    Lanczos,
}

/// State size up to which [`NoiseMethod::Auto`] takes the dense Cholesky factor (its
/// `M_eff` is formed for the Jacobian anyway).
pub const CHOLESKY_MAX_DOF: usize = 3000;

/// Settings of a stochastic run (the Python parameter model holds the user-facing ranges and
/// defaults: `fiberrs.params.KT`, `BROWNIAN_DT`, `BROWNIAN_SEED`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BrownianOptions {
    /// Thermal energy `k_B T` (force × length), `> 0`.
    pub kt: f64,
    /// Time step (time units), `> 0`: frames are reached by equal sub-steps of at most `dt`.
    pub dt: f64,
    /// Seed of the random stream.
    pub seed: u64,
    /// How the noise is drawn.
    pub noise: NoiseMethod,
    /// Stopping rule of the Lanczos iteration: relative change `‖y_k − y_{k−1}‖/‖y_k‖` of the
    /// iterate, in `[1e-14, 0.1]`.
    pub lanczos_tolerance: f64,
    /// Most Lanczos iterations per draw before [`FiberError::SolverNotConverged`], `≥ 2`.
    pub lanczos_max_iterations: usize,
    /// RFD step `δ` relative to the smallest fiber bead radius, in `[1e-8, 1e-2]`.
    pub rfd_delta: f64,
    /// Implicitness `θ` of the linearly implicit step, in `[0.5, 1]`.
    pub theta: f64,
    /// Whether the drift `kT ∇·M_eff` is added (false only to show what it does).
    pub drift: bool,
    /// Largest displacement of a fiber bead in one step, in units of its radius (`> 0`); a
    /// larger one ends the run with an error naming `dt` (an unstable or too coarse step). An
    /// accurate step moves a bead a small fraction of its radius (the noise's standard
    /// deviation `√(2kTμΔt)` included), so the default 4 is never reached by a Gaussian tail of
    /// a step that resolves the motion, and always by an unstable one.
    pub max_displacement: f64,
}

impl Default for BrownianOptions {
    /// `kT = 0` (to be set), `dt = 0` (to be set), seed 0, [`NoiseMethod::Auto`], Lanczos to a
    /// relative change of 1e-8 in at most 200 iterations, `δ = 1e-4 a` (SPEC §13.1), θ = ½,
    /// with the drift, at most four bead radii per step.
    fn default() -> Self {
        BrownianOptions {
            kt: 0.0,
            dt: 0.0,
            seed: 0,
            noise: NoiseMethod::Auto,
            lanczos_tolerance: 1e-8,
            lanczos_max_iterations: 200,
            rfd_delta: 1e-4,
            theta: 0.5,
            drift: true,
            max_displacement: 4.0,
        }
    }
}

impl BrownianOptions {
    /// Checks every option; a violation names it and its range.
    pub fn check(&self) -> Result<()> {
        let bad = |name: &str, rule: &str, v: f64| {
            Err(FiberError::invalid(
                name,
                format!("must be {rule}, got {v}"),
            ))
        };
        if !(self.kt.is_finite() && self.kt > 0.0) {
            return bad("kT", "finite and > 0 for a stochastic run", self.kt);
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return bad("dt", "finite and > 0", self.dt);
        }
        if !(self.lanczos_tolerance.is_finite() && (1e-14..=0.1).contains(&self.lanczos_tolerance))
        {
            return bad(
                "lanczos_tolerance",
                "in [1e-14, 0.1]",
                self.lanczos_tolerance,
            );
        }
        if self.lanczos_max_iterations < 2 {
            return bad(
                "lanczos_max_iterations",
                ">= 2",
                self.lanczos_max_iterations as f64,
            );
        }
        if !(self.rfd_delta.is_finite() && (1e-8..=1e-2).contains(&self.rfd_delta)) {
            return bad("rfd_delta", "in [1e-8, 1e-2]", self.rfd_delta);
        }
        if !(self.theta.is_finite() && (0.5..=1.0).contains(&self.theta)) {
            return bad("theta", "in [0.5, 1]", self.theta);
        }
        if !(self.max_displacement.is_finite() && self.max_displacement > 0.0) {
            return bad("max_displacement", "finite and > 0", self.max_displacement);
        }
        Ok(())
    }
}

/// The state of the random stream: its seed and word position (resume a run exactly with it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RngState {
    /// The seed.
    pub seed: u64,
    /// Words of the ChaCha12 stream consumed so far.
    pub word_pos: u128,
}

/// Work of a stochastic run. The `seconds_*` are wall-clock times around each part of a step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BrownianStats {
    /// Steps taken.
    pub n_steps: usize,
    /// Deterministic velocity evaluations `U_F(R)`.
    pub n_rhs: usize,
    /// Lanczos iterations over all draws (0 with Cholesky).
    pub n_lanczos_iterations: usize,
    /// The largest Lanczos error estimate (relative change at exit) over the draws.
    pub lanczos_error: f64,
    /// Seconds drawing the noise (square root and obstacle correction; with Cholesky the
    /// dense `M_eff` is the Jacobian's, so building it counts in `seconds_jacobian`).
    pub seconds_noise: f64,
    /// Seconds in the random finite differences.
    pub seconds_drift: f64,
    /// Seconds in the velocities `U_F`.
    pub seconds_rhs: f64,
    /// Seconds forming the Jacobian.
    pub seconds_jacobian: f64,
    /// Seconds factorizing and solving `I − θΔt J`.
    pub seconds_solve: f64,
    /// Seconds of the whole run.
    pub seconds_total: f64,
}

/// A noise draw and how it was made.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseDraw {
    /// `M_eff^{1/2} W` in state coordinates (covariance `M_eff`).
    pub noise: Vec<f64>,
    /// Lanczos iterations (0 for Cholesky).
    pub iterations: usize,
    /// Lanczos error estimate (0 for Cholesky).
    pub error: f64,
}

/// A stochastic integrator of one [`System`]: the random stream, the options, the counters.
#[derive(Debug)]
pub struct Brownian<'a> {
    system: &'a System,
    options: BrownianOptions,
    rng: ChaCha12Rng,
    noise: NoiseMethod,
    /// `kT ∇·M_eff` is not identically zero.
    drift_nonzero: bool,
    /// Counters.
    pub stats: BrownianStats,
}

impl<'a> Brownian<'a> {
    /// A stochastic integrator of `system` with `options` (checked), its stream at `word_pos`
    /// of the seed's ChaCha12 stream (0 for a new run). Refuses the near-field approximation of
    /// the obstacle (`constraint_rings = K`): its `M_eff` would not be the one of the noise.
    pub fn new(system: &'a System, options: BrownianOptions, word_pos: u128) -> Result<Self> {
        options.check()?;
        let obstacle = system.obstacle();
        let mode = obstacle.mode();
        if matches!(mode.constraint_rings, ConstraintRings::Central(_)) {
            return Err(FiberError::invalid(
                "constraint_rings",
                "a stochastic run (kT > 0) needs the exact obstacle response (\"auto\" or \
                 \"all\"): the near field of K rings would break fluctuation-dissipation",
            ));
        }
        let exact_dense = mode.solver == ObstacleSolver::Dense && mode.n_jacobian == obstacle.n();
        let noise =
            match options.noise {
                NoiseMethod::Auto if exact_dense && system.n_dof() <= CHOLESKY_MAX_DOF => {
                    NoiseMethod::Cholesky
                }
                NoiseMethod::Auto => NoiseMethod::Lanczos,
                NoiseMethod::Cholesky if !exact_dense => return Err(FiberError::invalid(
                    "noise",
                    "\"cholesky\" needs the dense obstacle solver over the whole obstacle; use \
                     \"lanczos\" or \"auto\"",
                )),
                m => m,
            };
        let mobility = obstacle.mobility();
        let drift_nonzero = system.planar() || obstacle.n() > 0 || mobility.wall().is_some();
        let mut rng = ChaCha12Rng::seed_from_u64(options.seed);
        rng.set_word_pos(word_pos);
        Ok(Brownian {
            system,
            options,
            rng,
            noise,
            drift_nonzero,
            stats: BrownianStats::default(),
        })
    }

    /// The noise method in use ([`NoiseMethod::Auto`] resolved).
    pub fn noise_method(&self) -> NoiseMethod {
        self.noise
    }

    /// Whether the drift is computed (it is exactly zero otherwise, see the module docs).
    pub fn drift_computed(&self) -> bool {
        self.options.drift && self.drift_nonzero
    }

    /// The random stream's state.
    pub fn rng_state(&self) -> RngState {
        RngState {
            seed: self.options.seed,
            word_pos: self.rng.get_word_pos(),
        }
    }

    fn normals(&mut self, n: usize) -> Vec<f64> {
        (0..n)
            .map(|_| StandardNormal.sample(&mut self.rng))
            .collect()
    }

    fn positions(&self, y: &[f64]) -> Result<Vec<f64>> {
        let mut pos = Vec::new();
        self.system.positions_from_state(y, &mut pos)?;
        Ok(pos)
    }

    /// One draw of `M_eff^{1/2} W` at state `y` (state coordinates, covariance `M_eff`).
    /// The Cholesky draw takes the dense `M_eff` that the system's last Jacobian computed at
    /// `y` where it holds it ([`System::cached_effective_mobility`]), else builds it.
    pub fn draw_noise(&mut self, y: &[f64]) -> Result<NoiseDraw> {
        let pos = self.positions(y)?;
        match self.noise {
            NoiseMethod::Lanczos => {
                let n_all = 3 * (self.system.n_fiber_beads() + self.system.n_obstacle_beads());
                let z = self.normals(n_all);
                noise_lanczos(
                    self.system,
                    &pos,
                    &z,
                    self.options.lanczos_tolerance,
                    self.options.lanczos_max_iterations,
                )
            }
            _ => {
                let z = self.normals(self.system.n_dof());
                let noise = match self.system.cached_effective_mobility(&pos) {
                    Some(m) => cholesky_noise_of((*m).clone(), &z)?,
                    None => noise_cholesky(self.system, &pos, &z)?,
                };
                Ok(NoiseDraw {
                    noise,
                    iterations: 0,
                    error: 0.0,
                })
            }
        }
    }

    /// One random-finite-difference sample of `∇·M_eff` at state `y` (state coordinates,
    /// without the factor `kT`); zeros where the divergence is exactly zero or the drift is off.
    pub fn draw_divergence(&mut self, y: &[f64]) -> Result<Vec<f64>> {
        if !self.drift_computed() {
            return Ok(vec![0.0; y.len()]);
        }
        let w = self.normals(y.len());
        rfd_divergence(self.system, y, &w, self.options.rfd_delta)
    }

    /// One step of size `h` from state `y` at time `t` (for the error message), in place.
    pub fn step(&mut self, y: &mut [f64], t: f64, h: f64) -> Result<()> {
        let sys = self.system;
        let n = y.len();
        let kt = self.options.kt;
        let t0 = Instant::now();
        let mut u = vec![0.0; n];
        sys.rhs(y, &mut u)?;
        self.stats.n_rhs += 1;
        let t1 = Instant::now();
        let div = self.draw_divergence(y)?;
        let t2 = Instant::now();
        // The Jacobian before the noise: its dense M_eff (computed at y) is the Cholesky
        // draw's. The order of the random numbers is unchanged (the Jacobian draws none).
        let jac = sys.jacobian_col_major(y)?;
        let t3 = Instant::now();
        let draw = self.draw_noise(y)?;
        self.stats.n_lanczos_iterations += draw.iterations;
        self.stats.lanczos_error = self.stats.lanczos_error.max(draw.error);
        let t4 = Instant::now();
        let scale = (2.0 * kt * h).sqrt();
        let mut dy: Vec<f64> = (0..n)
            .map(|i| h * (u[i] + kt * div[i]) + scale * draw.noise[i])
            .collect();
        let c = self.options.theta * h;
        let a = Mat::<f64>::from_fn(n, n, |i, j| {
            let v = -c * jac[j * n + i];
            if i == j {
                1.0 + v
            } else {
                v
            }
        });
        let lu = DenseLu::factor_mat(a);
        let mut work = vec![0.0; n];
        lu.solve_in_place(&mut dy, &mut work);
        let t5 = Instant::now();
        self.stats.seconds_rhs += (t1 - t0).as_secs_f64();
        self.stats.seconds_drift += (t2 - t1).as_secs_f64();
        self.stats.seconds_jacobian += (t3 - t2).as_secs_f64();
        self.stats.seconds_noise += (t4 - t3).as_secs_f64();
        self.stats.seconds_solve += (t5 - t4).as_secs_f64();
        self.check_step(&dy, t, h)?;
        for (yi, d) in y.iter_mut().zip(&dy) {
            *yi += d;
        }
        self.stats.n_steps += 1;
        Ok(())
    }

    /// Refuses a non-finite step or one that moves a bead farther than
    /// [`BrownianOptions::max_displacement`] radii, naming `dt`.
    fn check_step(&self, dy: &[f64], t: f64, h: f64) -> Result<()> {
        let d = self.system.dof_per_bead();
        let radii = self.system.fiber_radii();
        let mut worst = (0usize, 0.0f64);
        for (i, c) in dy.chunks_exact(d).enumerate() {
            let r = c.iter().map(|v| v * v).sum::<f64>().sqrt() / radii[i];
            if !r.is_finite() {
                return Err(FiberError::invalid(
                    "dt",
                    format!(
                        "the stochastic step of size {h:e} at t = {t:.6e} is not finite (fiber \
                         bead {i}): the step is unstable; reduce dt"
                    ),
                ));
            }
            if r > worst.1 {
                worst = (i, r);
            }
        }
        if worst.1 > self.options.max_displacement {
            return Err(FiberError::invalid(
                "dt",
                format!(
                    "the stochastic step of size {h:e} at t = {t:.6e} moved fiber bead {} by \
                     {:.3} radii (at most {} allowed): the step is unstable or too coarse; \
                     reduce dt",
                    worst.0, worst.1, self.options.max_displacement
                ),
            ));
        }
        Ok(())
    }
}

/// `L_S z` with `M_eff = L_S L_Sᵀ` (dense Cholesky, sequential: bit-identical for any thread
/// count) at fiber `positions`; `z` of the state's length.
pub fn noise_cholesky(system: &System, positions: &[f64], z: &[f64]) -> Result<Vec<f64>> {
    cholesky_noise_of(system.effective_mobility(positions)?, z)
}

/// `L z` with `m = L Lᵀ` (dense Cholesky in place of `m`, sequential: bit-identical for any
/// thread count); `z` of `m`'s order.
fn cholesky_noise_of(mut l: Mat<f64>, z: &[f64]) -> Result<Vec<f64>> {
    let n = l.nrows();
    if z.len() != n {
        return Err(FiberError::invalid(
            "z",
            format!("has length {}; expected {n}", z.len()),
        ));
    }
    let mut mem = MemBuffer::new(cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        Default::default(),
    ));
    let stack = MemStack::new(&mut mem);
    cholesky_in_place(
        l.as_mut(),
        Default::default(),
        Par::Seq,
        stack,
        Default::default(),
    )
    .map_err(|_| {
        FiberError::invalid(
            "positions",
            "the effective mobility M_eff is not positive definite here (beads coincide?)",
        )
    })?;
    let mut out = vec![0.0; n];
    for j in 0..n {
        let zj = z[j];
        for (i, o) in out.iter_mut().enumerate().skip(j) {
            *o += l[(i, j)] * zj;
        }
    }
    Ok(out)
}

/// Lanczos iterations between two evaluations of the iterate (after the first few): each one
/// diagonalizes the tridiagonal matrix, `O(k³)`, so checking every step would cost `O(k⁴)`.
const LANCZOS_CHECK_EVERY: usize = 4;

/// `‖z‖ V_k sqrt(T_k) e_1`, the Lanczos iterate of `M^{1/2} z` after `k = alpha.len()` steps.
fn lanczos_iterate(alpha: &[f64], beta: &[f64], basis: &[Vec<f64>], norm_z: f64) -> Vec<f64> {
    let m = alpha.len();
    let t = DMatrix::from_fn(m, m, |i, j| {
        if i == j {
            alpha[i]
        } else if i + 1 == j {
            beta[i]
        } else if j + 1 == i {
            beta[j]
        } else {
            0.0
        }
    });
    let eig = SymmetricEigen::new(t);
    let n = basis[0].len();
    let mut y = vec![0.0; n];
    for (i, v) in basis.iter().take(m).enumerate() {
        let c = (0..m)
            .map(|j| {
                eig.eigenvectors[(i, j)]
                    * eig.eigenvalues[j].max(0.0).sqrt()
                    * eig.eigenvectors[(0, j)]
            })
            .sum::<f64>()
            * norm_z;
        for (yi, vi) in y.iter_mut().zip(v) {
            *yi += c * vi;
        }
    }
    y
}

/// `M^{1/2} z` by Lanczos for the symmetric positive (semi)definite operator `apply` of order
/// `z.len()`, with full reorthogonalization. The iterate is evaluated after 2, 3 and 4 steps,
/// then every [`LANCZOS_CHECK_EVERY`], and the iteration stops when its relative change since
/// the last evaluation is below `tol` (or the Krylov space is invariant, which makes it exact).
/// Returns the vector, the iterations and that change (the error estimate, 0 when exact); an
/// error naming the Lanczos iteration when it does not get there in `max_iterations`.
pub fn lanczos_sqrt(
    mut apply: impl FnMut(&[f64], &mut [f64]) -> Result<()>,
    z: &[f64],
    tol: f64,
    max_iterations: usize,
) -> Result<(Vec<f64>, usize, f64)> {
    let n = z.len();
    let norm_z = z.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n == 0 || norm_z == 0.0 {
        return Ok((vec![0.0; n], 0, 0.0));
    }
    let mut basis: Vec<Vec<f64>> = vec![z.iter().map(|v| v / norm_z).collect()];
    let (mut alpha, mut beta) = (Vec::<f64>::new(), Vec::<f64>::new());
    let mut prev: Option<Vec<f64>> = None;
    let mut w = vec![0.0; n];
    let mut change = f64::INFINITY;
    for k in 0..max_iterations.min(n) {
        apply(&basis[k], &mut w)?;
        let a: f64 = w.iter().zip(&basis[k]).map(|(x, y)| x * y).sum();
        alpha.push(a);
        // Full reorthogonalization against the basis (twice: classical Gram–Schmidt).
        for _ in 0..2 {
            for v in &basis {
                let c: f64 = w.iter().zip(v).map(|(x, y)| x * y).sum();
                for (x, y) in w.iter_mut().zip(v) {
                    *x -= c * y;
                }
            }
        }
        let b = w.iter().map(|v| v * v).sum::<f64>().sqrt();
        let m = alpha.len();
        let scale = alpha.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        let exact = b <= 1e-14 * scale || m == n;
        if exact || m <= 4 || m % LANCZOS_CHECK_EVERY == 0 {
            let y = lanczos_iterate(&alpha, &beta, &basis, norm_z);
            if let Some(p) = &prev {
                let ny = y.iter().map(|v| v * v).sum::<f64>().sqrt();
                let d = y
                    .iter()
                    .zip(p)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                change = if ny > 0.0 { d / ny } else { 0.0 };
            }
            if exact || change <= tol {
                return Ok((y, m, if exact { 0.0 } else { change }));
            }
            prev = Some(y);
        }
        beta.push(b);
        basis.push(w.iter().map(|v| v / b).collect());
    }
    Err(FiberError::SolverNotConverged {
        what: "the Lanczos square root of the mobility (the Brownian noise)".into(),
        iterations: max_iterations,
        residual: change,
        tolerance: tol,
    })
}

/// The Lanczos noise at fiber `positions` (flat 3N_F) from `z` (3(N_F + N_O) normals): `w =
/// M^{1/2} z` over fiber and obstacle beads, then `w_F − M_FO M_OO⁻¹ w_O`, in state coordinates
/// (`xy` of each bead when planar).
pub fn noise_lanczos(
    system: &System,
    positions: &[f64],
    z: &[f64],
    tol: f64,
    max_iterations: usize,
) -> Result<NoiseDraw> {
    let obstacle = system.obstacle();
    let mobility = obstacle.mobility();
    let nf = system.n_fiber_beads();
    let no = obstacle.n();
    let radii: Vec<f64> = system
        .fiber_radii()
        .iter()
        .chain(obstacle.radii())
        .cloned()
        .collect();
    let all: Vec<f64> = positions
        .iter()
        .chain(obstacle.positions())
        .cloned()
        .collect();
    if z.len() != all.len() {
        return Err(FiberError::invalid(
            "z",
            format!("has length {}; expected {}", z.len(), all.len()),
        ));
    }
    let mut beads = Beads::default();
    mobility.set_positions("positions", &all, &radii, &mut beads)?;
    let apply = |x: &[f64], out: &mut [f64]| {
        let mut b = beads.clone();
        mobility.set_forces(&mut b, x);
        mobility.sym_matvec(&b, out);
        Ok(())
    };
    let (w, iterations, error) = lanczos_sqrt(apply, z, tol, max_iterations)?;
    let mut wf = w[..3 * nf].to_vec();
    if no > 0 {
        let x = obstacle.solve(&w[3 * nf..])?;
        let fiber = mobility.beads(
            "positions",
            positions,
            system.fiber_radii(),
            &vec![0.0; 3 * nf],
        )?;
        let mut corr = vec![0.0; 3 * nf];
        obstacle.velocities_from_obstacle(&fiber, &x, &mut corr);
        for (a, c) in wf.iter_mut().zip(&corr) {
            *a -= c;
        }
    }
    let noise = if system.planar() {
        wf.chunks_exact(3).flat_map(|c| [c[0], c[1]]).collect()
    } else {
        wf
    };
    Ok(NoiseDraw {
        noise,
        iterations,
        error,
    })
}

/// `(1/δ')[M_eff(R + δ'/2 w) − M_eff(R − δ'/2 w)] w` at state `y` for a given `w` (state
/// coordinates), `δ' = delta` × the smallest fiber radius: with `w ~ N(0, I)` an unbiased
/// estimate of `∇·M_eff` up to `O(δ'²)`; with `w = e_j` the `j`-th column's derivative, whose
/// sum over `j` is the divergence.
pub fn rfd_divergence(system: &System, y: &[f64], w: &[f64], delta: f64) -> Result<Vec<f64>> {
    let a_min = system
        .fiber_radii()
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    let step = delta * a_min;
    let d = system.dof_per_bead();
    let n = y.len();
    if w.len() != n {
        return Err(FiberError::invalid(
            "w",
            format!("has length {}; expected {n}", w.len()),
        ));
    }
    let lift = |s: f64| -> Vec<f64> { y.iter().zip(w).map(|(a, b)| a + s * b).collect() };
    let mut forces = vec![0.0; 3 * system.n_fiber_beads()];
    for i in 0..system.n_fiber_beads() {
        for c in 0..d {
            forces[3 * i + c] = w[d * i + c];
        }
    }
    let mut pos = Vec::new();
    system.positions_from_state(&lift(0.5 * step), &mut pos)?;
    let up = system.mobility_product(&pos, &forces)?;
    system.positions_from_state(&lift(-0.5 * step), &mut pos)?;
    let down = system.mobility_product(&pos, &forces)?;
    let mut out = vec![0.0; n];
    for i in 0..system.n_fiber_beads() {
        for c in 0..d {
            out[d * i + c] = (up[3 * i + c] - down[3 * i + c]) / step;
        }
    }
    Ok(out)
}

/// Receives the frames (with the random stream's state at each) and the steps of
/// [`integrate`]; `ControlFlow::Break` stops the run.
pub trait BrownianObserver {
    /// Frame `k` at time `t` with state `y`; `rng` resumes the run from here.
    fn frame(&mut self, k: usize, t: f64, y: &[f64], rng: RngState) -> ControlFlow<()>;
    /// After every step (`order` is 1).
    fn step(&mut self, info: &StepInfo) -> ControlFlow<()>;
}

/// The result of [`integrate`].
#[derive(Clone, Debug, PartialEq)]
pub struct BrownianRun {
    /// How it ended.
    pub outcome: Outcome,
    /// Time reached.
    pub t: f64,
    /// Frames delivered.
    pub n_frames: usize,
    /// The random stream at the end.
    pub rng: RngState,
    /// The noise method used.
    pub noise: NoiseMethod,
    /// Counters and timings.
    pub stats: BrownianStats,
}

/// Integrates `system` from state `y0` at `t_start` through `frames` (increasing, in
/// `[t_start, ∞)`), each interval between frames in equal steps of at most `options.dt`, the
/// stream starting at `word_pos`. Bad arguments are an `Err`; a failure during the run is in
/// the returned [`BrownianRun`] (the frames before it stand).
pub fn integrate(
    system: &System,
    y0: &[f64],
    t_start: f64,
    frames: &[f64],
    options: &BrownianOptions,
    word_pos: u128,
    observer: &mut impl BrownianObserver,
) -> Result<BrownianRun> {
    if y0.len() != system.n_dof() {
        return Err(FiberError::invalid(
            "y0",
            format!("has length {}; expected {}", y0.len(), system.n_dof()),
        ));
    }
    if frames.iter().any(|f| !f.is_finite())
        || frames.windows(2).any(|w| w[1] <= w[0])
        || frames.first().is_some_and(|&f| f < t_start)
    {
        return Err(FiberError::invalid(
            "frame_times",
            format!("must be finite, increasing and >= t_start = {t_start}"),
        ));
    }
    let start = Instant::now();
    let mut bm = Brownian::new(system, *options, word_pos)?;
    let mut y = y0.to_vec();
    let mut t = t_start;
    let mut run = BrownianRun {
        outcome: Outcome::Completed,
        t,
        n_frames: 0,
        rng: bm.rng_state(),
        noise: bm.noise_method(),
        stats: BrownianStats::default(),
    };
    'frames: for (k, &tf) in frames.iter().enumerate() {
        let span = tf - t;
        if span > 0.0 {
            let m = ((span / options.dt) * (1.0 - 1e-12)).ceil().max(1.0) as usize;
            let h = span / m as f64;
            for i in 0..m {
                if let Err(e) = bm.step(&mut y, t, h) {
                    run.outcome = Outcome::Failed(Failure::Evaluation(e));
                    break 'frames;
                }
                t = if i + 1 == m { tf } else { t + h };
                let info = StepInfo {
                    t,
                    h,
                    order: 1,
                    n_steps: bm.stats.n_steps,
                };
                if observer.step(&info).is_break() {
                    run.outcome = Outcome::Stopped;
                    break 'frames;
                }
            }
        }
        run.n_frames += 1;
        if observer.frame(k, tf, &y, bm.rng_state()).is_break() {
            run.outcome = Outcome::Stopped;
            break;
        }
    }
    run.t = t;
    run.rng = bm.rng_state();
    run.stats = bm.stats;
    run.stats.seconds_total = start.elapsed().as_secs_f64();
    Ok(run)
}

#[cfg(test)]
mod tests;
