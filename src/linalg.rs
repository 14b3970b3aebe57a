//! Dense LU factorization for the implicit integrator's Newton iterations.
//!
//! scipy's BDF factorizes `I − c J` whenever the step size or the Jacobian changes and solves
//! with the factor on every Newton iteration. This is the same partial-pivoting LU (faer),
//! without Python-side wrapping: sequential below [`PARALLEL_FACTOR_MIN`] (the integrator's
//! one-fiber systems), and above it split into a fixed number of tasks ([`fixed_par`]), so
//! that the factors are bit-identical for any rayon pool size.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::factor::{lu_in_place, lu_in_place_scratch};
use faer::{Mat, Par};

use crate::error::{check_finite, FiberError, Result};

/// Smallest order of a matrix that [`factor_par`] factorizes in parallel: below it faer's
/// parallel blocking costs more than it saves (the LU of `n = 128`, the paper-like run's
/// Newton matrix, stays sequential); above it, a suspension's cluster blocks of thousands of
/// unknowns use both cores.
pub(crate) const PARALLEL_FACTOR_MIN: usize = 384;

/// Parallelism of a dense factorization or triangular solve: a fixed number of tasks, the
/// hardware thread count (not the rayon pool's size), so that the result is bit-identical for
/// any `RAYON_NUM_THREADS`; sequential on one hardware thread.
pub(crate) fn fixed_par() -> Par {
    let n = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    if n > 1 {
        Par::rayon(n)
    } else {
        Par::Seq
    }
}

/// [`fixed_par`] for a matrix of order `n` of at least [`PARALLEL_FACTOR_MIN`], else sequential.
pub(crate) fn factor_par(n: usize) -> Par {
    if n >= PARALLEL_FACTOR_MIN {
        fixed_par()
    } else {
        Par::Seq
    }
}

/// `P A = L U` of a square matrix.
#[derive(Clone, Debug)]
pub struct DenseLu {
    lu: Mat<f64>,
    perm: Vec<usize>,
}

impl DenseLu {
    /// Factorizes the row-major `n × n` matrix `a`.
    pub fn factor(a: &[f64], n: usize) -> Result<Self> {
        if a.len() != n * n {
            return Err(FiberError::invalid(
                "a",
                format!(
                    "has {} entries; expected a square ({n}, {n}) matrix",
                    a.len()
                ),
            ));
        }
        check_finite("a", a)?;
        Ok(Self::factor_mat(Mat::<f64>::from_fn(n, n, |i, j| {
            a[i * n + j]
        })))
    }

    /// Factorizes a square faer matrix (taken over as the storage of the factors), in
    /// parallel from order [`PARALLEL_FACTOR_MIN`] ([`factor_par`]). No checks: a non-finite
    /// or singular matrix gives non-finite solutions, never a panic.
    pub fn factor_mat(mut lu: Mat<f64>) -> Self {
        let n = lu.nrows();
        let par = factor_par(n);
        let mut perm = vec![0usize; n];
        let mut perm_inv = vec![0usize; n];
        let mut mem = MemBuffer::new(lu_in_place_scratch::<usize, f64>(
            n,
            n,
            par,
            Default::default(),
        ));
        lu_in_place(
            lu.as_mut(),
            &mut perm,
            &mut perm_inv,
            par,
            MemStack::new(&mut mem),
            Default::default(),
        );
        DenseLu { lu, perm }
    }

    /// The factors' storage, for reuse as the next matrix to factorize.
    pub fn into_storage(self) -> Mat<f64> {
        self.lu
    }

    /// Order of the matrix.
    pub fn n(&self) -> usize {
        self.perm.len()
    }

    /// Solves `A x = b`, returning `x`.
    pub fn solve(&self, b: &[f64]) -> Result<Vec<f64>> {
        let n = self.n();
        if b.len() != n {
            return Err(FiberError::invalid(
                "b",
                format!("has length {}; expected {n}", b.len()),
            ));
        }
        let mut x = b.to_vec();
        let mut work = vec![0.0; n];
        self.solve_in_place(&mut x, &mut work);
        Ok(x)
    }

    /// Solves `A x = b` in place (`x` holds `b` on entry; `work` is scratch of the same length).
    pub fn solve_in_place(&self, x: &mut [f64], work: &mut [f64]) {
        let n = self.n();
        for (w, &p) in work.iter_mut().zip(&self.perm) {
            *w = x[p];
        }
        x[..n].copy_from_slice(&work[..n]);
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the enabled features (checked at run time).
            unsafe { substitute_avx2(&self.lu, &mut x[..n]) };
            return;
        }
        substitute(&self.lu, &mut x[..n]);
    }
}

/// `x ← U⁻¹ L⁻¹ x` with the packed factors (`L` unit lower, `U` upper), by columns: each
/// column of a factor is contiguous, so the updates are vectorizable axpys. For the small
/// systems of the integrator (n ≈ 10²) this is about twice as fast as faer's blocked
/// triangular solves, which are built for many right-hand sides.
#[inline(always)]
fn substitute(lu: &Mat<f64>, x: &mut [f64]) {
    let n = x.len();
    for j in 0..n {
        let xj = x[j];
        if xj != 0.0 {
            let col = &lu.col_as_slice(j)[j + 1..n];
            for (v, &l) in x[j + 1..].iter_mut().zip(col) {
                *v -= l * xj;
            }
        }
    }
    for j in (0..n).rev() {
        let col = lu.col_as_slice(j);
        x[j] /= col[j];
        let xj = x[j];
        if xj != 0.0 {
            for (v, &u) in x[..j].iter_mut().zip(&col[..j]) {
                *v -= u * xj;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn substitute_avx2(lu: &Mat<f64>, x: &mut [f64]) {
    substitute(lu, x)
}
