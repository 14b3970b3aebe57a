//! The Rust integrator's matrix type: a block-diagonal matrix for diffsol (SPEC §11.4).
//!
//! diffsol's BDF keeps the rhs Jacobian `J` and the identity as matrices of the equations'
//! matrix type and forms the Newton matrix `I − c J` from them (`scale_add_and_assign`) before
//! the linear solver factorizes it. With faer's dense matrices that is three `n × n` arrays and
//! an `n²` pass per factorization even when `J` is block-diagonal (one block per fiber cluster),
//! which at 64 fibers of 32 beads (`n = 4096`) cost as much as the block LUs themselves.
//!
//! [`BlockMat`] stores what diffsol produces on this path without the zeros: a diagonal (the
//! identity, a zero matrix) or dense blocks over a partition of the state (`J`, `I − c J`), so
//! forming `I − c J` costs `Σ m²` over the blocks of sizes `m`. Its entries are computed with
//! the same expressions as faer's dense matrices (`x + β y` entry by entry), so the dense
//! coupling (a single block) gives the same bits as before. Everything else the [`Matrix`]
//! trait asks for (general gathers, triplets, non-square matrices, ...), which the BDF never
//! uses without a mass matrix, goes through a dense [`FaerMat`] and stays correct, only dense.

use std::ops::Mul;

use diffsol::{FaerContext, FaerMat, FaerVec, Matrix, MatrixCommon, Scale, Vector, VectorCommon};
use diffsol_la::{Dense, DenseRef, LaError};

type V = FaerVec<f64>;
type Index = <V as Vector>::Index;

/// The entries of a (single-batch) diffsol vector.
fn values(v: &V) -> &[f64] {
    v.inner().col_as_slice(0)
}

/// How a [`BlockMat`] is stored.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum BlockData {
    /// `diag(d)` (square, `d` of length `n`): the identity, the zero matrix.
    Diagonal(Vec<f64>),
    /// Dense blocks over a partition of `0..n` (square): block `b` covers the entries
    /// `groups[b]` and holds `values[b]` column-major; zero outside the blocks.
    Blocks {
        groups: Vec<Vec<usize>>,
        values: Vec<Vec<f64>>,
    },
    /// Any matrix, dense.
    Dense(FaerMat<f64>),
}

/// A matrix stored as a diagonal, as dense diagonal blocks or dense (see the module docs).
#[derive(Clone, Debug)]
pub(crate) struct BlockMat {
    nrows: usize,
    ncols: usize,
    ctx: FaerContext,
    data: BlockData,
}

/// The blocks are a partition of `0..n`: each entry in exactly one group.
pub(crate) fn is_partition(n: usize, groups: &[Vec<usize>]) -> bool {
    let mut seen = vec![false; n];
    let mut count = 0;
    for &i in groups.iter().flatten() {
        if i >= n || seen[i] {
            return false;
        }
        seen[i] = true;
        count += 1;
    }
    count == n
}

impl BlockMat {
    /// How the matrix is stored.
    pub(crate) fn data(&self) -> &BlockData {
        &self.data
    }

    /// Takes over the blocks of a square matrix: `groups` must partition `0..n`
    /// ([`is_partition`]) and `values[b]` be `|groups[b]|²` entries, column-major.
    pub(crate) fn set_blocks(&mut self, groups: Vec<Vec<usize>>, values: Vec<Vec<f64>>) {
        debug_assert!(self.nrows == self.ncols && is_partition(self.nrows, &groups));
        debug_assert!(groups
            .iter()
            .zip(&values)
            .all(|(g, v)| v.len() == g.len() * g.len()));
        self.data = BlockData::Blocks { groups, values };
    }

    /// Makes the (square) matrix `diag(d)`.
    pub(crate) fn set_diagonal(&mut self, d: Vec<f64>) {
        debug_assert!(self.nrows == self.ncols && d.len() == self.nrows);
        self.data = BlockData::Diagonal(d);
    }

    /// The matrix as a dense one.
    fn dense(&self) -> FaerMat<f64> {
        if let BlockData::Dense(m) = &self.data {
            return m.clone();
        }
        let mut out = FaerMat::zeros(self.nrows, self.ncols, self.ctx);
        let mat = out.inner_mut();
        match &self.data {
            BlockData::Diagonal(d) => {
                for (i, &v) in d.iter().enumerate() {
                    mat[(i, i)] = v;
                }
            }
            BlockData::Blocks { groups, values } => {
                for (g, vals) in groups.iter().zip(values) {
                    let m = g.len();
                    for (c, &gc) in g.iter().enumerate() {
                        for (r, &gr) in g.iter().enumerate() {
                            mat[(gr, gc)] = vals[c * m + r];
                        }
                    }
                }
            }
            BlockData::Dense(_) => {}
        }
        out
    }

    fn from_dense(m: FaerMat<f64>) -> Self {
        Self {
            nrows: m.nrows(),
            ncols: m.ncols(),
            ctx: *m.context(),
            data: BlockData::Dense(m),
        }
    }

    /// Applies `f` to the dense form of the matrix, which it keeps.
    fn densify(&mut self, f: impl FnOnce(&mut FaerMat<f64>)) {
        let mut m = self.dense();
        f(&mut m);
        self.data = BlockData::Dense(m);
    }

    fn scale_values(&mut self, s: f64) {
        match &mut self.data {
            BlockData::Diagonal(d) => d.iter_mut().for_each(|v| *v *= s),
            BlockData::Blocks { values, .. } => {
                values.iter_mut().flatten().for_each(|v| *v *= s);
            }
            BlockData::Dense(m) => {
                let scaled = &*m * Scale(s);
                *m = scaled;
            }
        }
    }
}

impl MatrixCommon for BlockMat {
    type T = f64;
    type V = V;
    type C = FaerContext;
    type Inner = BlockData;

    fn nrows(&self) -> usize {
        self.nrows
    }
    fn ncols(&self) -> usize {
        self.ncols
    }
    fn inner(&self) -> &BlockData {
        &self.data
    }
}

impl Mul<Scale<f64>> for BlockMat {
    type Output = BlockMat;
    fn mul(mut self, rhs: Scale<f64>) -> BlockMat {
        self.scale_values(rhs.value());
        self
    }
}

impl Mul<Scale<f64>> for &BlockMat {
    type Output = BlockMat;
    fn mul(self, rhs: Scale<f64>) -> BlockMat {
        self.clone() * rhs
    }
}

impl Matrix for BlockMat {
    type Sparsity = Dense<Self>;
    type SparsityRef<'a> = DenseRef<'a, Self>;

    /// `None`: diffsol treats the matrix as dense (its structure changes with the clusters, so
    /// it has no fixed sparsity pattern).
    fn sparsity(&self) -> Option<DenseRef<'_, Self>> {
        None
    }

    fn context(&self) -> &FaerContext {
        &self.ctx
    }

    fn inner_mut(&mut self) -> &mut BlockData {
        &mut self.data
    }

    fn partition_indices_by_zero_diagonal(&self) -> (Index, Index) {
        self.dense().partition_indices_by_zero_diagonal()
    }

    fn gemv(&self, alpha: f64, x: &V, beta: f64, y: &mut V) {
        let ax: Vec<f64> = match &self.data {
            BlockData::Dense(m) => return m.gemv(alpha, x, beta, y),
            BlockData::Diagonal(d) => d.iter().zip(values(x)).map(|(a, b)| a * b).collect(),
            BlockData::Blocks {
                groups,
                values: vals,
            } => {
                let x = values(x);
                let mut out = vec![0.0; self.nrows];
                for (g, v) in groups.iter().zip(vals) {
                    let m = g.len();
                    for (c, &gc) in g.iter().enumerate() {
                        let xc = x[gc];
                        for (r, &gr) in g.iter().enumerate() {
                            out[gr] += v[c * m + r] * xc;
                        }
                    }
                }
                out
            }
        };
        y.for_each_batch_host([], |y, [], _| {
            for (yi, a) in y.iter_mut().zip(&ax) {
                *yi = alpha * a + beta * *yi;
            }
        });
    }

    fn copy_from(&mut self, other: &Self) {
        self.clone_from(other);
    }

    /// The zero matrix (a zero diagonal when square).
    fn zeros(nrows: usize, ncols: usize, ctx: FaerContext) -> Self {
        if nrows == ncols {
            Self {
                nrows,
                ncols,
                ctx,
                data: BlockData::Diagonal(vec![0.0; nrows]),
            }
        } else {
            Self::from_dense(FaerMat::zeros(nrows, ncols, ctx))
        }
    }

    fn new_from_sparsity(
        nrows: usize,
        ncols: usize,
        _sparsity: Option<Self::Sparsity>,
        ctx: FaerContext,
    ) -> Self {
        Self::zeros(nrows, ncols, ctx)
    }

    fn from_diagonal(v: &V) -> Self {
        let n = v.len();
        Self {
            nrows: n,
            ncols: n,
            ctx: *v.context(),
            data: BlockData::Diagonal(values(v).to_vec()),
        }
    }

    fn set_column(&mut self, j: usize, v: &V) {
        self.densify(|m| m.set_column(j, v));
    }

    fn add_column_to_vector(&self, j: usize, v: &mut V) {
        self.dense().add_column_to_vector(j, v);
    }

    fn add_columns_to_batched_vector(&self, v: &mut V) {
        self.dense().add_columns_to_batched_vector(v);
    }

    fn set_data_with_indices(&mut self, dst: &Index, src: &Index, data: &V) {
        self.densify(|m| m.set_data_with_indices(dst, src, data));
    }

    fn gather(&mut self, other: &Self, indices: &Index) {
        let other = other.dense();
        self.densify(|m| m.gather(&other, indices));
    }

    /// `self = x + β y`. With `x` and `y` diagonal or blocks over the same groups (the BDF's
    /// `I − c J`) the result has those blocks, entry by entry `x + β y` as faer's dense
    /// matrices compute it; otherwise it is dense.
    fn scale_add_and_assign(&mut self, x: &Self, beta: f64, y: &Self) {
        let n = self.nrows;
        let square = [x, y]
            .iter()
            .all(|m| m.nrows == n && m.ncols == n && self.ncols == n);
        let groups = match (&x.data, &y.data) {
            (BlockData::Diagonal(_), BlockData::Diagonal(_)) if square => None,
            (BlockData::Blocks { groups, .. }, BlockData::Diagonal(_))
            | (BlockData::Diagonal(_), BlockData::Blocks { groups, .. })
                if square =>
            {
                Some(groups)
            }
            (BlockData::Blocks { groups: gx, .. }, BlockData::Blocks { groups: gy, .. })
                if square && gx == gy =>
            {
                Some(gx)
            }
            _ => {
                let (xd, yd) = (x.dense(), y.dense());
                let mut out = FaerMat::zeros(self.nrows, self.ncols, self.ctx);
                out.scale_add_and_assign(&xd, beta, &yd);
                self.data = BlockData::Dense(out);
                return;
            }
        };
        let Some(groups) = groups else {
            // Both diagonal.
            let (BlockData::Diagonal(dx), BlockData::Diagonal(dy)) = (&x.data, &y.data) else {
                return;
            };
            let d = dx.iter().zip(dy).map(|(a, b)| a + beta * b).collect();
            self.data = BlockData::Diagonal(d);
            return;
        };
        // Reuse this matrix's block storage when it has the same groups.
        let mut values = match std::mem::replace(&mut self.data, BlockData::Diagonal(Vec::new())) {
            BlockData::Blocks { groups: g, values } if &g == groups => values,
            _ => groups
                .iter()
                .map(|g| vec![0.0; g.len() * g.len()])
                .collect(),
        };
        // Entry (r, c) of block b of an operand: its block value, or its diagonal (0 off it).
        let entry = |m: &BlockData, b: usize, r: usize, c: usize, g: &[usize]| -> f64 {
            match m {
                BlockData::Diagonal(d) => {
                    if r == c {
                        d[g[r]]
                    } else {
                        0.0
                    }
                }
                BlockData::Blocks { values, .. } => values[b][c * g.len() + r],
                BlockData::Dense(_) => f64::NAN,
            }
        };
        for (b, (g, out)) in groups.iter().zip(values.iter_mut()).enumerate() {
            let m = g.len();
            if let (BlockData::Diagonal(dx), BlockData::Blocks { values: vy, .. }) =
                (&x.data, &y.data)
            {
                // The common case, I − c J, without the per-entry match: each column scaled
                // (vectorizable), then its diagonal entry (the off-diagonal `0 + β v` is `β v`
                // but for the sign of a zero).
                for ((col, src), c) in out.chunks_exact_mut(m).zip(vy[b].chunks_exact(m)).zip(0..) {
                    for (o, &v) in col.iter_mut().zip(src) {
                        *o = beta * v;
                    }
                    col[c] = dx[g[c]] + beta * src[c];
                }
                continue;
            }
            for c in 0..m {
                for r in 0..m {
                    out[c * m + r] = entry(&x.data, b, r, c, g) + beta * entry(&y.data, b, r, c, g);
                }
            }
        }
        self.data = BlockData::Blocks {
            groups: groups.clone(),
            values,
        };
    }

    fn triplet_iter(
        &self,
    ) -> (
        impl Iterator<Item = (usize, usize)> + '_,
        impl Iterator<Item = f64> + '_,
    ) {
        let d = self.dense();
        let (pos, vals) = {
            let (p, v) = d.triplet_iter();
            (p.collect::<Vec<_>>(), v.collect::<Vec<_>>())
        };
        (pos.into_iter(), vals.into_iter())
    }

    fn try_from_triplets(
        nrows: usize,
        ncols: usize,
        indices: Vec<(usize, usize)>,
        values: Vec<f64>,
        ctx: FaerContext,
    ) -> Result<Self, LaError> {
        FaerMat::try_from_triplets(nrows, ncols, indices, values, ctx).map(Self::from_dense)
    }
}

#[cfg(test)]
impl BlockMat {
    /// The diagonal entries of a diagonal or block matrix (`None` for a dense one).
    fn diagonal(&self) -> Option<Vec<f64>> {
        match &self.data {
            BlockData::Diagonal(d) => Some(d.clone()),
            BlockData::Blocks { groups, values } => {
                let mut d = vec![0.0; self.nrows];
                for (g, vals) in groups.iter().zip(values) {
                    let m = g.len();
                    for (k, &i) in g.iter().enumerate() {
                        d[i] = vals[k * m + k];
                    }
                }
                Some(d)
            }
            BlockData::Dense(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx() -> FaerContext {
        FaerContext::default()
    }

    fn vec_of(x: &[f64]) -> V {
        V::from_vec(x.to_vec(), ctx())
    }

    /// Blocks {0, 2} and {1} of a 3 × 3 matrix.
    fn blocks() -> BlockMat {
        let mut m = BlockMat::zeros(3, 3, ctx());
        m.set_blocks(
            vec![vec![0, 2], vec![1]],
            vec![vec![1.0, 2.0, 3.0, 4.0], vec![5.0]],
        );
        m
    }

    fn entries(m: &BlockMat) -> Vec<f64> {
        let d = m.dense();
        (0..3)
            .flat_map(|c| d.inner().col_as_slice(c).to_vec())
            .collect()
    }

    #[test]
    fn newton_matrix_of_blocks_is_the_dense_one() {
        let c = 0.37;
        let j = blocks();
        let eye = BlockMat::from_diagonal(&vec_of(&[1.0; 3]));
        let mut a = BlockMat::zeros(3, 3, ctx());
        a.scale_add_and_assign(&eye, -c, &j);
        assert!(matches!(a.data(), BlockData::Blocks { .. }));
        let mut dense = FaerMat::zeros(3, 3, ctx());
        dense.scale_add_and_assign(&eye.dense(), -c, &j.dense());
        let want: Vec<f64> = (0..3)
            .flat_map(|k| dense.inner().col_as_slice(k).to_vec())
            .collect();
        assert_eq!(entries(&a), want);
        // Again into the same storage, and blocks + blocks.
        a.scale_add_and_assign(&eye, -c, &j);
        assert_eq!(entries(&a), want);
        let mut b = BlockMat::zeros(3, 3, ctx());
        b.scale_add_and_assign(&a, 2.0, &j);
        let mut db = FaerMat::zeros(3, 3, ctx());
        db.scale_add_and_assign(&a.dense(), 2.0, &j.dense());
        let want: Vec<f64> = (0..3)
            .flat_map(|k| db.inner().col_as_slice(k).to_vec())
            .collect();
        assert_eq!(entries(&b), want);
        assert_eq!(b.diagonal(), Some(vec![want[0], want[4], want[8]]));
    }

    #[test]
    fn gemv_scaling_and_fallbacks_match_dense() {
        let j = blocks();
        let x = vec_of(&[1.0, -2.0, 0.5]);
        let mut y = vec_of(&[1.0, 1.0, 1.0]);
        j.gemv(2.0, &x, 3.0, &mut y);
        // J x = (1 + 3·0.5, 5·(−2), 2 + 4·0.5) = (2.5, −10, 4).
        assert_eq!(values(&y), &[8.0, -17.0, 11.0]);
        let s = &j * Scale(2.0);
        assert_eq!(
            entries(&s),
            entries(&j).iter().map(|v| 2.0 * v).collect::<Vec<_>>()
        );
        // Blocks over other groups: dense.
        let mut other = BlockMat::zeros(3, 3, ctx());
        other.set_blocks(vec![vec![0, 1, 2]], vec![(1..=9).map(f64::from).collect()]);
        let mut sum = BlockMat::zeros(3, 3, ctx());
        sum.scale_add_and_assign(&j, 1.0, &other);
        assert!(matches!(sum.data(), BlockData::Dense(_)));
        let want: Vec<f64> = entries(&j)
            .iter()
            .zip(entries(&other))
            .map(|(a, b)| a + b)
            .collect();
        assert_eq!(entries(&sum), want);
        let (pos, vals) = sum.triplet_iter();
        assert_eq!(pos.count(), 9);
        assert_eq!(vals.sum::<f64>(), want.iter().sum::<f64>());
        assert!(is_partition(3, &[vec![0, 2], vec![1]]));
        assert!(!is_partition(3, &[vec![0, 2], vec![2]]));
        assert!(!is_partition(3, &[vec![0, 2]]));
    }
}
