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
use crate::simd::{self, Isa};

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

/// Smallest order of a Newton matrix (or block) that [`DenseLu::factor_newton`] factorizes in
/// single precision. The Newton matrix is itself an approximation (an aged `J`, SPEC §4.4),
/// and the Newton iterations evaluate their residuals in double precision, so the factors'
/// rounding (relative `≈ 6e-8 κ`) mostly adds to the contraction factor of the iterations. Not
/// only: a step stops within the Newton tolerance, and the error it stops with carries that
/// rounding, which is not mirror-symmetric. On a symmetric scene (the Fig. 6 case K = 0,
/// Be = 1000, D_x = 0) single-precision factors of order 254 broke the symmetry at 3e-9 L by
/// t = 4 T, against 1e-15 L with double-precision factors and in scipy's path, and the fiber,
/// balanced on the obstacle's tip, glided off instead of staying trapped as in scipy's path.
/// Measured on 2 cores (AVX2, no AVX-512, faer's LU, one thread), single precision is 1.3 /
/// 1.5 times faster at order 128 / 256 (79 against 61 µs, 465 against 297 µs) and 2.2 / 1.7
/// times at 1,000 / 2,000: below this order the gain (about 4 % of the paper-like run) is
/// not worth the noise; from it, a gathered suspension's clusters, the factorization
/// dominates and their GMRES solves (the integrator's) start at the same order.
pub(crate) const SINGLE_PRECISION_MIN: usize = 768;

/// The packed factors of [`DenseLu`], in the precision they were computed in.
#[derive(Clone, Debug)]
enum Packed {
    Double(Mat<f64>),
    Single(Mat<f32>),
}

/// The storage of spent factors ([`DenseLu::into_storage`]), for the next factorization.
#[derive(Debug)]
pub struct Storage(Packed);

/// `P A = L U` of a square matrix.
#[derive(Clone, Debug)]
pub struct DenseLu {
    lu: Packed,
    perm: Vec<usize>,
}

/// Partial-pivoting LU in place (`P A = L U`, `L` unit lower and `U` upper packed in `a`);
/// returns the row permutation.
fn factor_in_place<T: faer::traits::ComplexField>(mut a: faer::MatMut<'_, T>) -> Vec<usize> {
    let n = a.nrows();
    let par = factor_par(n);
    let mut perm = vec![0usize; n];
    let mut perm_inv = vec![0usize; n];
    let mut mem = MemBuffer::new(lu_in_place_scratch::<usize, T>(
        n,
        n,
        par,
        Default::default(),
    ));
    lu_in_place(
        a.as_mut(),
        &mut perm,
        &mut perm_inv,
        par,
        MemStack::new(&mut mem),
        Default::default(),
    );
    perm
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
        let perm = factor_in_place(lu.as_mut());
        DenseLu {
            lu: Packed::Double(lu),
            perm,
        }
    }

    /// Factorizes a Newton matrix `I − c J` (or one of its blocks): as [`Self::factor_mat`],
    /// in single precision from order [`SINGLE_PRECISION_MIN`]. `storage` (the previous
    /// factors' [`Self::into_storage`]) takes the copy when it has the shape and precision.
    pub fn factor_newton(a: faer::MatRef<'_, f64>, storage: Option<Storage>) -> Self {
        let n = a.nrows();
        if n < SINGLE_PRECISION_MIN {
            let m = match storage {
                Some(Storage(Packed::Double(mut m))) if m.shape() == a.shape() => {
                    m.copy_from(a);
                    m
                }
                _ => a.to_owned(),
            };
            return Self::factor_mat(m);
        }
        let mut lu = match storage {
            Some(Storage(Packed::Single(m))) if m.shape() == a.shape() => m,
            _ => Mat::<f32>::zeros(n, n),
        };
        // Column by column (contiguous, vectorizable), the row order of `a` kept.
        for j in 0..n {
            let dst = lu.col_as_slice_mut(j);
            match a.col(j).try_as_col_major() {
                Some(src) => {
                    let src = src.as_slice();
                    for (d, &v) in dst.iter_mut().zip(src) {
                        *d = v as f32;
                    }
                }
                None => {
                    for (i, d) in dst.iter_mut().enumerate() {
                        *d = a[(i, j)] as f32;
                    }
                }
            }
        }
        let perm = factor_in_place(lu.as_mut());
        DenseLu {
            lu: Packed::Single(lu),
            perm,
        }
    }

    /// Whether the factors are in single precision ([`Self::factor_newton`]).
    pub fn is_single(&self) -> bool {
        matches!(self.lu, Packed::Single(_))
    }

    /// The factors' storage, for reuse by the next [`Self::factor_newton`] of the same order.
    pub fn into_storage(self) -> Storage {
        Storage(self.lu)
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
        match &self.lu {
            Packed::Double(lu) => {
                x[..n].copy_from_slice(&work[..n]);
                substitute_dispatch(lu, &mut x[..n]);
            }
            Packed::Single(lu) => {
                let mut single: Vec<f32> = work[..n].iter().map(|&v| v as f32).collect();
                substitute_dispatch(lu, &mut single);
                for (v, s) in x[..n].iter_mut().zip(single) {
                    *v = f64::from(s);
                }
            }
        }
    }
}

/// The arithmetic [`substitute`] needs (`f64` and `f32`).
trait Real:
    Copy + PartialEq + std::ops::Mul<Output = Self> + std::ops::SubAssign + std::ops::DivAssign
{
    const ZERO: Self;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
}

impl Real for f32 {
    const ZERO: Self = 0.0;
}

/// [`substitute`] with the kernels of [`simd::active`].
fn substitute_dispatch<T: Real>(lu: &Mat<T>, x: &mut [T]) {
    substitute_on(simd::active(), lu, x);
}

/// [`substitute`] with the kernels of `isa` (AVX2 and FMA for both vector versions).
fn substitute_on<T: Real>(isa: Isa, lu: &Mat<T>, x: &mut [T]) {
    simd::assert_supported(isa);
    match isa {
        // SAFETY: the CPU supports the enabled features (`isa` is supported).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { substitute_avx2(lu, x) },
        _ => substitute(lu, x),
    }
}

/// `x ← U⁻¹ L⁻¹ x` with the packed factors (`L` unit lower, `U` upper), by columns: each
/// column of a factor is contiguous, so the updates are vectorizable axpys. For the small
/// systems of the integrator (n ≈ 10²) this is about twice as fast as faer's blocked
/// triangular solves, which are built for many right-hand sides.
#[inline(always)]
fn substitute<T: Real>(lu: &Mat<T>, x: &mut [T]) {
    let n = x.len();
    for j in 0..n {
        let xj = x[j];
        if xj != T::ZERO {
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
        if xj != T::ZERO {
            for (v, &u) in x[..j].iter_mut().zip(&col[..j]) {
                *v -= u * xj;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn substitute_avx2<T: Real>(lu: &Mat<T>, x: &mut [T]) {
    substitute(lu, x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::testing::{assert_close, lcg};

    /// The substitution of every version this CPU runs agrees with the portable one (f64 and
    /// f32), within `ULPS` ulp of the largest entry.
    #[test]
    fn substitution_kernels_agree_with_the_portable_one() {
        const ULPS: f64 = 16.0;
        let mut st = 3u64;
        for n in [1usize, 2, 7, 64, 131] {
            let lu = Mat::<f64>::from_fn(n, n, |i, j| {
                let v = lcg(&mut st) - 0.5;
                if i == j {
                    2.0 + v
                } else {
                    0.3 * v
                }
            });
            let lu32 = Mat::<f32>::from_fn(n, n, |i, j| lu[(i, j)] as f32);
            let b: Vec<f64> = (0..n).map(|_| lcg(&mut st) - 0.5).collect();
            let mut x0 = b.clone();
            substitute_on(Isa::Portable, &lu, &mut x0);
            let mut y0: Vec<f32> = b.iter().map(|&v| v as f32).collect();
            substitute_on(Isa::Portable, &lu32, &mut y0);
            for isa in Isa::available() {
                let mut x = b.clone();
                substitute_on(isa, &lu, &mut x);
                assert_close(&format!("{isa} f64 n={n}"), &x, &x0, ULPS);
                let mut y: Vec<f32> = b.iter().map(|&v| v as f32).collect();
                substitute_on(isa, &lu32, &mut y);
                let to64 = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
                let bound = ULPS * (f32::EPSILON as f64 / f64::EPSILON);
                assert_close(&format!("{isa} f32 n={n}"), &to64(&y), &to64(&y0), bound);
            }
        }
    }
}
