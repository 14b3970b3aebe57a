//! Iterative solution of the obstacle constraint `M_OO x = b` (SPEC §11.3), and the GMRES
//! refinement of the Rust integrator's large Newton solves ([`gmres_refine`]).
//!
//! `M_OO` is symmetric positive definite, so preconditioned conjugate gradients apply. The
//! product `M_OO p` is matrix-free ([`Mobility::sym_matvec`] on the obstacle [`Beads`], free
//! space or above a wall), so memory grows as `N_O`, not `N_O²`. The preconditioner is
//! block-Jacobi: the dense Cholesky factor of the diagonal block of `M_OO` over each group of
//! consecutive rings of one obstacle ([`block_partition`]), so the strong interactions within
//! and between neighbouring rings are inverted exactly and CG only has to resolve the weaker,
//! smooth coupling between distant groups.
//!
//! Determinism: the product is bit-identical for any number of threads; the blocks are applied
//! in parallel but each writes only its own rows with a sequential solve; every dot product is
//! a sequential sum in index order. The iterates therefore do not depend on
//! `RAYON_NUM_THREADS`.

use std::ops::Range;

use rayon::prelude::*;

use crate::dense::DenseFactor;
use crate::error::{check_finite, FiberError, Result};
use crate::mobility::{Beads, Mobility};

/// Largest preconditioner block (beads): consecutive rings of one obstacle are grouped while
/// the group holds at most this many beads (a ring larger than this is cut into pieces of at
/// most this many consecutive beads).
///
/// Measured (`cargo bench --bench preconditioner`, benches/preconditioner.rs; Set I rings: circle of bead-centre radius `0.5/7.71 L`,
/// 50 beads of radius `0.61/150 L` per ring, hcp stacking; free space, one random right-hand
/// side, relative residual 1e-10, 2 cores; iterations / wall time of the whole solve including
/// the factorization of the blocks):
///
/// | block (beads) | 63 rings, N_O = 3150 | 127 rings, N_O = 6350 |
/// |---|---|---|
/// | 50 (1 ring)     | 195 it, 1.40 s | 225 it, 10.5 s |
/// | 150 (3 rings)   | 101 it, 0.99 s | 118 it, 6.2 s |
/// | 250 (5 rings)   |  84 it, 1.09 s |  95 it, 6.4 s |
/// | 500 (10 rings)  |  67 it, 1.91 s |  76 it, 8.0 s |
/// | 750 (15 rings)  |  59 it, 1.88 s |  71 it, 8.4 s |
/// | 1500 (30 rings) |  50 it, 3.79 s |  58 it, 13.9 s |
///
/// Larger blocks save iterations (each a matrix-free product, `O(N_O²)`), but their
/// factorization (`O(b² N_O)`) and their application (`O(b N_O)` per iteration, triangular
/// solves above [`crate::dense::INVERSE_MAX_DIM`] unknowns) cost more than they save on
/// 2 cores; 150 beads (3 rings) is the fastest at both depths, with a preconditioner of
/// `72 · 150 · N_O` bytes (0.3 GB at the experiment's 28,000 beads). (Wall times on a shared
/// 2-core machine: ±20%.)
pub const PRECONDITIONER_BLOCK_BEADS: usize = 150;

/// Outcome of one converged solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CgOutcome {
    /// Iterations taken (0 when the initial guess already met the tolerance).
    pub iterations: usize,
    /// Final relative residual `‖b − M x‖ / ‖b‖` (recomputed from `x`, not the recurrence).
    pub residual: f64,
}

/// Stopping rule of [`conjugate_gradient`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CgSettings {
    /// Relative residual `‖b − M x‖ / ‖b‖` to reach.
    pub tolerance: f64,
    /// Most iterations before [`FiberError::SolverNotConverged`].
    pub max_iterations: usize,
}

/// Groups `rings` (bead ranges, consecutive in bead order) into preconditioner blocks: runs of
/// consecutive rings with the same `ring_obstacle` index holding at most `cap_beads` beads; a
/// ring larger than `cap_beads` becomes pieces of at most `cap_beads` consecutive beads.
pub fn block_partition(
    rings: &[Range<usize>],
    ring_obstacle: &[usize],
    cap_beads: usize,
) -> Vec<Range<usize>> {
    let cap = cap_beads.max(1);
    let mut blocks: Vec<Range<usize>> = Vec::new();
    let mut current: Option<(Range<usize>, usize)> = None;
    for (ring, &obstacle) in rings.iter().zip(ring_obstacle) {
        if ring.len() > cap {
            if let Some((b, _)) = current.take() {
                blocks.push(b);
            }
            let mut s = ring.start;
            while s < ring.end {
                let e = (s + cap).min(ring.end);
                blocks.push(s..e);
                s = e;
            }
            continue;
        }
        current = match current.take() {
            Some((b, o)) if o == obstacle && b.end == ring.start && b.len() + ring.len() <= cap => {
                Some((b.start..ring.end, o))
            }
            Some((b, _)) => {
                blocks.push(b);
                Some((ring.clone(), obstacle))
            }
            None => Some((ring.clone(), obstacle)),
        };
    }
    if let Some((b, _)) = current {
        blocks.push(b);
    }
    blocks
}

/// Block-Jacobi preconditioner: `P = blockdiag(M_bb)⁻¹` over bead ranges `b`, each block
/// Cholesky-factorized (dense, faer).
#[derive(Debug)]
pub struct BlockJacobi {
    blocks: Vec<(Range<usize>, DenseFactor)>,
}

impl BlockJacobi {
    /// Bytes the factors of blocks of `sizes` beads need ([`DenseFactor::bytes`] each).
    pub fn bytes(sizes: impl IntoIterator<Item = usize>) -> u64 {
        sizes.into_iter().map(DenseFactor::bytes).sum()
    }

    /// Factorizes the diagonal blocks of `M_OO` over the bead ranges `blocks` (which must
    /// partition `0..N`) of the beads at `positions` (flat 3N, already validated) with `radii`.
    /// Blocks are factorized in parallel, each sequentially (bit-identical for any thread count).
    pub fn new(
        mobility: &Mobility,
        positions: &[f64],
        radii: &[f64],
        blocks: &[Range<usize>],
    ) -> Result<Self> {
        let factors: Result<Vec<_>> = blocks
            .par_iter()
            .map(|r| {
                DenseFactor::new(
                    mobility,
                    &positions[3 * r.start..3 * r.end],
                    &radii[r.clone()],
                    faer::Par::Seq,
                )
                .map(|f| (r.clone(), f))
                .map_err(|e| match e {
                    FiberError::NotPositiveDefinite { pivot, size } => {
                        FiberError::NotPositiveDefinite {
                            pivot: 3 * r.start + pivot,
                            size: size.max(3 * radii.len()),
                        }
                    }
                    e => e,
                })
            })
            .collect();
        Ok(BlockJacobi { blocks: factors? })
    }

    /// Number of blocks.
    pub fn n_blocks(&self) -> usize {
        self.blocks.len()
    }

    /// `z = P r` (both of length 3N).
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        z.copy_from_slice(r);
        let mut pieces: Vec<(&DenseFactor, &mut [f64])> = Vec::with_capacity(self.blocks.len());
        let mut rest = z;
        let mut at = 0;
        for (range, f) in &self.blocks {
            let (_, tail) = rest.split_at_mut(3 * range.start - at);
            let (piece, tail) = tail.split_at_mut(3 * range.len());
            pieces.push((f, piece));
            rest = tail;
            at = 3 * range.end;
        }
        pieces.into_par_iter().for_each(|(f, piece)| {
            let mut scratch = Vec::new();
            f.solve_with(piece, &mut scratch);
        });
    }
}

/// Sequential dot product (fixed order: bit-identical for any thread count).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solves `M x = b` for the SPD mobility `M` of the prepared bead set `beads` (its forces are
/// overwritten) by preconditioned conjugate gradients. `x` holds the initial guess on entry
/// (zeros, or a warm start) and the solution on return. Converged when the relative residual
/// `‖b − M x‖/‖b‖`, recomputed from `x` at the end (not only the recurrence), is at most
/// `settings.tolerance`; otherwise [`FiberError::SolverNotConverged`] naming `what`, with the
/// iterations and the residual reached. A zero `b` gives `x = 0` in no iterations; a non-finite
/// `b` is [`FiberError::NonFinite`].
pub fn conjugate_gradient(
    what: &str,
    mobility: &Mobility,
    beads: &mut Beads,
    precond: &BlockJacobi,
    b: &[f64],
    x: &mut [f64],
    settings: CgSettings,
) -> Result<CgOutcome> {
    let dim = b.len();
    if b.iter().any(|v| !v.is_finite()) {
        return Err(FiberError::NonFinite {
            what: format!("right-hand side of {what}"),
            detail: String::new(),
        });
    }
    check_finite("initial guess", x)?;
    let bnorm = dot(b, b).sqrt();
    if bnorm == 0.0 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return Ok(CgOutcome {
            iterations: 0,
            residual: 0.0,
        });
    }
    let target = settings.tolerance * bnorm;
    let mut apply = |v: &[f64], out: &mut [f64]| {
        mobility.set_forces(beads, v);
        mobility.sym_matvec(beads, out);
    };
    let mut r = vec![0.0; dim];
    let mut q = vec![0.0; dim];
    let true_residual = |x: &[f64], r: &mut [f64], apply: &mut dyn FnMut(&[f64], &mut [f64])| {
        apply(x, r);
        for (ri, bi) in r.iter_mut().zip(b) {
            *ri = bi - *ri;
        }
        dot(r, r).sqrt()
    };
    let mut rnorm = if x.iter().all(|&v| v == 0.0) {
        r.copy_from_slice(b);
        bnorm
    } else {
        true_residual(x, &mut r, &mut apply)
    };
    let mut z = vec![0.0; dim];
    let mut p = vec![0.0; dim];
    let mut iterations = 0;
    loop {
        // (Re)start the recurrence from the current residual.
        precond.apply(&r, &mut z);
        p.copy_from_slice(&z);
        let mut rz = dot(&r, &z);
        while rnorm > target && iterations < settings.max_iterations {
            apply(&p, &mut q);
            let pq = dot(&p, &q);
            if !(pq > 0.0 && pq.is_finite()) {
                break;
            }
            let alpha = rz / pq;
            for i in 0..dim {
                x[i] += alpha * p[i];
                r[i] -= alpha * q[i];
            }
            rnorm = dot(&r, &r).sqrt();
            iterations += 1;
            precond.apply(&r, &mut z);
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..dim {
                p[i] = z[i] + beta * p[i];
            }
        }
        // The recurrence drifts from the true residual: check it from x.
        let true_norm = true_residual(x, &mut r, &mut apply);
        if true_norm <= target {
            return Ok(CgOutcome {
                iterations,
                residual: true_norm / bnorm,
            });
        }
        if iterations >= settings.max_iterations || !true_norm.is_finite() || rnorm > target {
            return Err(FiberError::SolverNotConverged {
                what: what.to_string(),
                iterations,
                residual: true_norm / bnorm,
                tolerance: settings.tolerance,
            });
        }
        rnorm = true_norm;
    }
}

/// Refines `x` (an approximate solution, e.g. a preconditioned solve) towards `A x = b`, `A v
/// = v − c J v` (`apply_j` gives `J v`), by right-preconditioned GMRES started from `x` with
/// the preconditioner `precond` (applied in place): stops once the relative residual `‖b −
/// A x‖/‖b‖` is at most `tolerance`, or after `max_iterations` iterations, keeping the
/// minimal-residual iterate (never worse than `x`); returns the iterations done (0 when `x`
/// already meets the tolerance). Modified Gram–Schmidt with Givens rotations; sequential
/// dot products, so the iterates do not depend on the thread count.
pub(crate) fn gmres_refine(
    b: &[f64],
    x: &mut [f64],
    c: f64,
    tolerance: f64,
    max_iterations: usize,
    mut apply_j: impl FnMut(&[f64], &mut [f64]),
    mut precond: impl FnMut(&mut [f64]),
) -> usize {
    let m = b.len();
    let kmax = max_iterations;
    let eta = tolerance;
    let mut jv = vec![0.0; m];
    let mut apply_a = |v: &[f64], out: &mut [f64], jv: &mut Vec<f64>| {
        apply_j(v, jv);
        for ((o, &vi), &ji) in out.iter_mut().zip(v).zip(jv.iter()) {
            *o = vi - c * ji;
        }
    };
    let norm_b = dot(b, b).sqrt();
    let mut r = vec![0.0; m];
    apply_a(x, &mut r, &mut jv);
    r.iter_mut().zip(b).for_each(|(ri, &bi)| *ri = bi - *ri);
    let beta = dot(&r, &r).sqrt();
    if !(beta.is_finite() && norm_b.is_finite()) || beta <= eta * norm_b {
        return 0;
    }
    let mut basis: Vec<Vec<f64>> = vec![r.iter().map(|v| v / beta).collect()];
    let mut zs: Vec<Vec<f64>> = Vec::with_capacity(kmax);
    let mut h = vec![vec![0.0; kmax]; kmax + 1];
    let (mut cs, mut sn) = (vec![0.0; kmax], vec![0.0; kmax]);
    let mut g = vec![0.0; kmax + 1];
    g[0] = beta;
    let mut k = 0;
    let mut w = vec![0.0; m];
    while k < kmax {
        let mut z = basis[k].clone();
        precond(&mut z);
        apply_a(&z, &mut w, &mut jv);
        zs.push(z);
        for (i, v) in basis.iter().enumerate() {
            let hij = dot(&w, v);
            h[i][k] = hij;
            w.iter_mut().zip(v).for_each(|(wi, vi)| *wi -= hij * vi);
        }
        let hnext = dot(&w, &w).sqrt();
        h[k + 1][k] = hnext;
        for i in 0..k {
            let (a, bb) = (h[i][k], h[i + 1][k]);
            h[i][k] = cs[i] * a + sn[i] * bb;
            h[i + 1][k] = -sn[i] * a + cs[i] * bb;
        }
        let den = h[k][k].hypot(h[k + 1][k]);
        if !(den.is_finite() && den > 0.0) {
            break;
        }
        cs[k] = h[k][k] / den;
        sn[k] = h[k + 1][k] / den;
        h[k][k] = den;
        h[k + 1][k] = 0.0;
        g[k + 1] = -sn[k] * g[k];
        g[k] *= cs[k];
        k += 1;
        if g[k].abs() <= eta * norm_b || hnext.is_nan() || hnext <= 0.0 {
            break;
        }
        basis.push(w.iter().map(|v| v / hnext).collect());
    }
    // y = H⁻¹ g (upper triangular, k × k); x += Z y.
    let mut y = vec![0.0; k];
    for i in (0..k).rev() {
        let s: f64 = (i + 1..k).map(|j| h[i][j] * y[j]).sum();
        y[i] = (g[i] - s) / h[i][i];
    }
    if y.iter().all(|v| v.is_finite()) {
        for (yi, z) in y.iter().zip(&zs) {
            x.iter_mut().zip(z).for_each(|(xi, zi)| *xi += yi * zi);
        }
    }
    k
}
