//! Dense symmetric positive definite solves of a bead set's mobility: the Cholesky factor
//! `DenseFactor` (with the explicit inverse of small sets) and the packed symmetric matrix
//! `PackedSymmetric` whose product applies that inverse. Used by the obstacle constraint
//! (its dense mode) and by the block-Jacobi preconditioner of its iterative mode.

use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{dyn_stack::MemBuffer, dyn_stack::MemStack, Mat, Par};

use crate::error::{FiberError, Result};
use crate::mobility::Mobility;
use crate::simd::{self, Isa};

/// Smallest accepted ratio of a squared Cholesky pivot to its diagonal entry.
const SINGULAR_PIVOT: f64 = 1e-10;
/// Largest obstacle system (unknowns) for which `M_OO⁻¹` is formed explicitly.
pub const INVERSE_MAX_DIM: usize = 2048;

/// Bytes of the dense solver of `n_obstacle` beads: the factorization and, up to
/// [`INVERSE_MAX_DIM`] unknowns, the explicit inverse.
pub fn dense_solver_bytes(n_obstacle: usize) -> u64 {
    DenseFactor::bytes_components(n_obstacle, 3)
}

/// The Cholesky factor `L` of the mobility of one bead set (and `M⁻¹` for small sets).
#[derive(Clone, Debug)]
pub(crate) struct DenseFactor {
    dim: usize,
    /// `L`, column-major `dim²` (upper triangle zero).
    factor: Vec<f64>,
    /// `M⁻¹` itself for small sets (≤ [`INVERSE_MAX_DIM`] unknowns), its upper triangle packed
    /// ([`PackedSymmetric`]): one product per call is faster than two dependent triangular
    /// solves.
    inverse: Option<PackedSymmetric>,
}

impl DenseFactor {
    /// Bytes of [`Self::new`] for `n` beads ([`dense_solver_bytes`]).
    pub(crate) fn bytes(n: usize) -> u64 {
        dense_solver_bytes(n)
    }

    /// Bytes of [`Self::with_components`] for `n` beads and `d` components each: the matrix,
    /// factorized in place, faer's scratch (one column) and, up to [`INVERSE_MAX_DIM`]
    /// unknowns, the explicit inverse (its packed upper triangle).
    pub(crate) fn bytes_components(n: usize, d: usize) -> u64 {
        let dim = (d * n) as u64;
        let inverse = if dim as usize <= INVERSE_MAX_DIM {
            PackedSymmetric::bytes(dim as usize)
        } else {
            0
        };
        dim * dim * 8 + dim * 64 + inverse
    }

    /// Assembles the mobility of the beads at `positions` (flat 3n, checked against the wall)
    /// and factorizes it in place with parallelism `par`. Refuses a matrix that is not
    /// (numerically) positive definite.
    pub(crate) fn new(
        mobility: &Mobility,
        positions: &[f64],
        radii: &[f64],
        par: Par,
    ) -> Result<Self> {
        Self::with_components(mobility, positions, radii, 3, par)
    }

    /// [`Self::new`] over the first `d` components of each bead (`d = 2`: the `xy` block, the
    /// whole mobility's for beads in the plane `z = 0`, the in-plane reduction).
    pub(crate) fn with_components(
        mobility: &Mobility,
        positions: &[f64],
        radii: &[f64],
        d: usize,
        par: Par,
    ) -> Result<Self> {
        let dim = d * radii.len();
        let mut buf = vec![0.0; dim * dim];
        if dim > 0 {
            mobility.fill_self_block(positions, radii, d, &mut buf);
            let diag: Vec<f64> = (0..dim).map(|i| buf[i * dim + i]).collect();
            let mut m = faer::MatMut::from_column_major_slice_mut(&mut buf, dim, dim);
            let mut mem = MemBuffer::new(cholesky_in_place_scratch::<f64>(
                dim,
                par,
                Default::default(),
            ));
            let stack = MemStack::new(&mut mem);
            match cholesky_in_place(
                m.as_mut(),
                Default::default(),
                par,
                stack,
                Default::default(),
            ) {
                Ok(_) => {}
                Err(LltError::NonPositivePivot { index }) => {
                    return Err(FiberError::NotPositiveDefinite {
                        pivot: index,
                        size: dim,
                    })
                }
            }
            // A pivot that lost almost all of its diagonal means a numerically singular
            // matrix (coincident equal beads): refuse it rather than amplify round-off.
            if let Some(i) = (0..dim).find(|&i| m[(i, i)] * m[(i, i)] < SINGULAR_PIVOT * diag[i]) {
                return Err(FiberError::NotPositiveDefinite {
                    pivot: i,
                    size: dim,
                });
            }
            for j in 0..dim {
                for i in 0..j {
                    m[(i, j)] = 0.0;
                }
            }
        }
        let factor = faer::MatRef::from_column_major_slice(&buf, dim, dim);
        let inverse = explicit_inverse(factor);
        Ok(DenseFactor {
            dim,
            factor: buf,
            inverse,
        })
    }

    /// The lower Cholesky factor `L` (`M = L Lᵀ`).
    pub(crate) fn factor(&self) -> faer::MatRef<'_, f64> {
        faer::MatRef::from_column_major_slice(&self.factor, self.dim, self.dim)
    }

    /// Solves `M x = b` in place (`b` of length dim); `scratch` is reused.
    pub(crate) fn solve_with(&self, b: &mut [f64], scratch: &mut Vec<f64>) {
        let dim = b.len();
        match &self.inverse {
            Some(inv) if dim > 0 => {
                // The product overwrites it: no zeroing here.
                scratch.resize(dim, 0.0);
                inv.matvec(b, scratch);
                b.copy_from_slice(scratch);
            }
            _ => self.solve_in_place(b),
        }
    }

    /// Solves `M x = b` in place with the triangular factors.
    pub(crate) fn solve_in_place(&self, b: &mut [f64]) {
        let dim = b.len();
        if dim == 0 {
            return;
        }
        let mut rhs = faer::MatMut::from_column_major_slice_mut(b, dim, 1);
        solve_lower_triangular_in_place(self.factor(), rhs.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.factor().transpose(), rhs.as_mut(), Par::Seq);
    }
}

/// A symmetric `dim × dim` matrix by its upper triangle, packed by columns: column `j` holds
/// rows `0..=j` from offset `j (j + 1) / 2`. Half the memory of the full matrix, so that the
/// product, which streams the matrix once, reads half as much. The whole diagonal blocks of
/// the product's groups of four columns are kept as well, square.
#[derive(Clone, Debug)]
pub(crate) struct PackedSymmetric {
    data: Vec<f64>,
    /// The 4 × 4 diagonal blocks `A[j..j+4, j..j+4]`, `j = 0, 4, …` while `j + 4 ≤ dim`,
    /// column-major, 16 entries each (block `j/4` from offset `4j`).
    diag: Vec<f64>,
}

impl PackedSymmetric {
    /// Bytes of the packed triangle of order `dim` and its diagonal blocks.
    pub(crate) fn bytes(dim: usize) -> u64 {
        ((dim * (dim + 1) / 2 + dim / 4 * 16) * 8) as u64
    }

    /// The upper triangle of the square `m` (its lower triangle is not read).
    fn from_upper(m: faer::MatRef<'_, f64>) -> Self {
        let dim = m.nrows();
        let mut data = Vec::with_capacity(dim * (dim + 1) / 2);
        for j in 0..dim {
            data.extend((0..=j).map(|i| m[(i, j)]));
        }
        let mut diag = Vec::with_capacity(dim / 4 * 16);
        for j in (0..dim / 4).map(|g| 4 * g) {
            for c in j..j + 4 {
                diag.extend((j..j + 4).map(|r| m[(r.min(c), r.max(c))]));
            }
        }
        PackedSymmetric { data, diag }
    }

    /// `out = A x` (`x`, `out` of the matrix's order).
    fn matvec(&self, x: &[f64], out: &mut [f64]) {
        let n = x.len();
        debug_assert!(self.data.len() == n * (n + 1) / 2 && out.len() == n);
        packed_symv(self, x, out, simd::active());
    }
}

/// The rows `0..len` (a multiple of 4) of four packed columns `c` in [`packed_symv`]:
/// `out += Σ_k c_k x_k` and, lane by lane, `acc[k] += c_k · x`.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn symv_rows(c: [&[f64]; 4], xj: [f64; 4], x: &[f64], out: &mut [f64], acc: &mut [[f64; 4]; 4]) {
    for i0 in (0..out.len()).step_by(4) {
        for l in 0..4 {
            let i = i0 + l;
            out[i] += c[0][i] * xj[0] + c[1][i] * xj[1] + c[2][i] * xj[2] + c[3][i] * xj[3];
            for k in 0..4 {
                acc[k][l] += c[k][i] * x[i];
            }
        }
    }
}

/// [`symv_rows`] with AVX2 and FMA.
///
/// # Safety
/// The CPU must have AVX2 and FMA; `x` and every `c[k]` hold at least `out.len()` entries, a
/// multiple of 4.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn symv_rows_avx2(
    c: [&[f64]; 4],
    xj: [f64; 4],
    x: &[f64],
    out: &mut [f64],
    acc: &mut [[f64; 4]; 4],
) {
    use std::arch::x86_64::*;
    let n = out.len();
    debug_assert!(n.is_multiple_of(4) && x.len() >= n && c.iter().all(|ck| ck.len() >= n));
    let xv = xj.map(|v| _mm256_set1_pd(v));
    let mut a = [_mm256_setzero_pd(); 4];
    for i in (0..n).step_by(4) {
        // SAFETY: i + 4 <= n, within every slice (the caller's contract).
        unsafe {
            let cv = c.map(|ck| _mm256_loadu_pd(ck.as_ptr().add(i)));
            let xi = _mm256_loadu_pd(x.as_ptr().add(i));
            let po = out.as_mut_ptr().add(i);
            let mut y = _mm256_loadu_pd(po);
            for k in 0..4 {
                y = _mm256_fmadd_pd(cv[k], xv[k], y);
                a[k] = _mm256_fmadd_pd(cv[k], xi, a[k]);
            }
            _mm256_storeu_pd(po, y);
        }
    }
    for (acc_k, a_k) in acc.iter_mut().zip(a) {
        let mut lanes = [0.0; 4];
        // SAFETY: four f64 lanes into a four-entry array.
        unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), a_k) };
        for (v, l) in acc_k.iter_mut().zip(lanes) {
            *v += l;
        }
    }
}

/// [`PackedSymmetric::matvec`] on the packed triangle `a`: four columns a pass. Their common
/// rows above the diagonal block give both halves of the product at once (the axpy
/// `out[..j] += A[..j, j..j+4] x[j..j+4]` and the dots `A[..j, j+k] · x[..j]`, in four lanes;
/// with AVX2 and FMA where `isa` has them), and the 4 × 4 diagonal block
/// from its square copy.
fn packed_symv(m: &PackedSymmetric, x: &[f64], out: &mut [f64], isa: Isa) {
    let (a, diag) = (&m.data[..], &m.diag[..]);
    let n = x.len();
    let off = |j: usize| j * (j + 1) / 2;
    out[..n].fill(0.0);
    let mut j = 0;
    while j + 4 <= n {
        let c = [0, 1, 2, 3].map(|k| &a[off(j + k)..off(j + k) + j]);
        let xj = [x[j], x[j + 1], x[j + 2], x[j + 3]];
        let mut acc = [[0.0f64; 4]; 4];
        // `j` is a multiple of 4: the rows above the diagonal block are whole groups of four.
        let (head, _) = out.split_at_mut(j);
        match isa {
            // SAFETY: the CPU has AVX2 and FMA (`isa` is supported); every slice holds `j`
            // entries.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => unsafe { symv_rows_avx2(c, xj, &x[..j], head, &mut acc) },
            _ => symv_rows(c, xj, &x[..j], head, &mut acc),
        }
        for (k, lanes) in acc.iter().enumerate() {
            out[j + k] += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        }
        let d = &diag[4 * j..4 * j + 16];
        for r in 0..4 {
            out[j + r] += d[r] * xj[0] + d[4 + r] * xj[1] + d[8 + r] * xj[2] + d[12 + r] * xj[3];
        }
        j += 4;
    }
    while j < n {
        let col = &a[off(j)..off(j) + j + 1];
        let mut dot = 0.0;
        for i in 0..j {
            out[i] += col[i] * x[j];
            dot += col[i] * x[i];
        }
        out[j] += dot + col[j] * x[j];
        j += 1;
    }
}

/// `M_OO⁻¹ = L⁻ᵀ L⁻¹` from the lower Cholesky factor, for small systems (else `None`).
fn explicit_inverse(factor: faer::MatRef<'_, f64>) -> Option<PackedSymmetric> {
    let dim = factor.nrows();
    if dim == 0 || dim > INVERSE_MAX_DIM {
        return None;
    }
    let mut inv = Mat::<f64>::identity(dim, dim);
    solve_lower_triangular_in_place(factor, inv.as_mut(), Par::Seq);
    solve_upper_triangular_in_place(factor.transpose(), inv.as_mut(), Par::Seq);
    // Exactly symmetric: the mean of the two triangles, of which the upper is kept.
    for j in 0..dim {
        for i in 0..j {
            inv[(i, j)] = 0.5 * (inv[(i, j)] + inv[(j, i)]);
        }
    }
    Some(PackedSymmetric::from_upper(inv.as_ref()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::testing::assert_close;

    /// The packed symmetric product equals the full one, for every order modulo the four
    /// columns a pass (the tail columns and the diagonal blocks), in every version this CPU
    /// runs (within 8n ulp of the largest entry of the portable product).
    #[test]
    fn packed_symmetric_product_matches_the_full_matrix() {
        for n in (1..=13).chain([37, 64, 201]) {
            let m = Mat::<f64>::from_fn(n, n, |i, j| {
                let (i, j) = (i.min(j) as f64, i.max(j) as f64);
                (0.3 * i + 0.7 * j).sin() + if i == j { 2.0 } else { 0.0 }
            });
            let x: Vec<f64> = (0..n).map(|i| (1.3 * i as f64).cos()).collect();
            let full: Vec<f64> = (0..n)
                .map(|i| (0..n).map(|j| m[(i, j)] * x[j]).sum())
                .collect();
            let p = PackedSymmetric::from_upper(m.as_ref());
            assert_eq!(
                (p.data.len() + p.diag.len()) as u64 * 8,
                PackedSymmetric::bytes(n)
            );
            let mut portable = vec![f64::NAN; n];
            packed_symv(&p, &x, &mut portable, Isa::Portable);
            for i in 0..n {
                assert!(
                    (portable[i] - full[i]).abs() < 1e-13 * n as f64,
                    "n = {n}, row {i}"
                );
            }
            let mut out = vec![f64::NAN; n];
            p.matvec(&x, &mut out);
            for isa in Isa::available() {
                packed_symv(&p, &x, &mut out, isa);
                // The vector version sums the same products in four lanes, fused.
                assert_close(&format!("{isa} n = {n}"), &out, &portable, 8.0 * n as f64);
            }
        }
    }
}
