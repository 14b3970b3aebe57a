//! Several fibers (SPEC §11.4): which fibers touch, the clusters they form, and the layout of
//! the approximate Newton Jacobian that makes suspensions of many fibers affordable.
//!
//! Nothing in the equations assumes one fiber, but the dense Jacobian `M_eff K` over all fiber
//! beads costs `(3 N)²` entries and its LU `(3 N)³/3` operations (`N` fiber beads in all): for
//! 64 fibers of 32 beads that is a 6,144² matrix, seconds per factorization. The Jacobian only
//! steers Newton's iteration, never the accuracy of the solution (SPEC §4.4), so a suspension
//! may use a block-diagonal one ([`JacobianCoupling::Blocks`]): one block per *cluster* of
//! fibers, where fibers belong to one cluster when some bead pair of theirs is within the
//! repulsion cutoff `R_c = c (a_i + a_j)` (SPEC §3.1), directly or through other fibers. Each
//! block is `M_eff[C, C] K[C, C]` for its cluster `C`:
//!
//! * `K` (the force Jacobian) is exactly block-diagonal over the clusters: elastic forces act
//!   within a fiber, repulsion between beads within the cutoff, which share a cluster by
//!   construction; obstacle and wall contacts are bead-diagonal;
//! * what is left out is the hydrodynamic coupling `M_eff[C, C']` between different clusters,
//!   which decays as `1/r` with their distance and is a small perturbation of a dilute
//!   suspension, so Newton still converges, a little more slowly.

use rayon::prelude::*;

use crate::cell::Cell;
use crate::contact::{CellGrid, PeriodicBins};

/// How the Jacobian couples the fibers (the `jacobian` option; docs in the Python parameter
/// model, `fiberrs.params.JACOBIAN_P`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum JacobianCoupling {
    /// [`Self::Dense`] for small systems, [`Self::Blocks`] for suspensions: see
    /// [`Self::resolve`]. The default.
    #[default]
    Auto,
    /// The full `M_eff K` (one block over all fibers).
    Dense,
    /// One block per cluster of touching fibers (the module documentation).
    Blocks,
}

/// Fewest fibers for which [`JacobianCoupling::Auto`] uses blocks.
pub const AUTO_BLOCKS_MIN_FIBERS: usize = 4;
/// Smallest state (entries) for which [`JacobianCoupling::Auto`] uses blocks: 8 planar fibers of
/// 32 beads, where blocks took 0.64 times the dense Jacobian's time despite 35 % more steps
/// (`benches/bench_suspension.py --compare 8,16`, docs/suspensions.md); smaller systems keep
/// the exact Jacobian, whose Newton iterations converge best.
pub const AUTO_BLOCKS_MIN_DOF: usize = 512;

impl JacobianCoupling {
    /// The coupling actually used: `Auto` becomes `Blocks` for at least
    /// [`AUTO_BLOCKS_MIN_FIBERS`] fibers and [`AUTO_BLOCKS_MIN_DOF`] state entries, `Dense`
    /// otherwise; `Dense` and `Blocks` are kept.
    pub fn resolve(self, n_fibers: usize, n_dof: usize) -> JacobianCoupling {
        match self {
            JacobianCoupling::Auto
                if n_fibers >= AUTO_BLOCKS_MIN_FIBERS && n_dof >= AUTO_BLOCKS_MIN_DOF =>
            {
                JacobianCoupling::Blocks
            }
            JacobianCoupling::Auto => JacobianCoupling::Dense,
            other => other,
        }
    }

    /// The option's name: `"auto"`, `"dense"` or `"blocks"`.
    pub const fn name(self) -> &'static str {
        match self {
            JacobianCoupling::Auto => "auto",
            JacobianCoupling::Dense => "dense",
            JacobianCoupling::Blocks => "blocks",
        }
    }

    /// The coupling of a name (`None` for an unknown one).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "auto" => Some(JacobianCoupling::Auto),
            "dense" => Some(JacobianCoupling::Dense),
            "blocks" => Some(JacobianCoupling::Blocks),
            _ => None,
        }
    }
}

/// The fiber of each bead, for fibers whose beads are `offsets[k]..offsets[k + 1]`.
pub fn fiber_of_bead(offsets: &[usize]) -> Vec<usize> {
    let mut out = Vec::with_capacity(offsets.last().copied().unwrap_or(0));
    for (k, w) in offsets.windows(2).enumerate() {
        out.extend(std::iter::repeat_n(k, w[1] - w[0]));
    }
    out
}

/// The pairs of different fibers `(k, l)`, `k < l`, with some bead pair closer than
/// `cutoff_factor (a_i + a_j)`, sorted, each once. `positions` flat `3 N`, `radii` `N`, fibers
/// as in [`fiber_of_bead`]. A neighbour grid over the beads makes this `O(N)`.
pub fn touching_fibers(
    positions: &[f64],
    radii: &[f64],
    offsets: &[usize],
    cutoff_factor: f64,
    cell: Option<&Cell>,
) -> Vec<(usize, usize)> {
    let n = radii.len();
    if offsets.len() < 3 || n == 0 {
        return Vec::new();
    }
    let owner = fiber_of_bead(offsets);
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    if let Some(cell) = cell {
        // Every image within the cutoff (PeriodicBins visits each once).
        let bins = PeriodicBins::new(cell, positions, cutoff_factor * 2.0 * a_max);
        let mut pairs = Vec::new();
        for i in 0..n {
            let p = [positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]];
            let fi = owner[i];
            bins.for_each_within(&p, |j, v| {
                let fj = owner[j];
                let rc = cutoff_factor * (radii[i] + radii[j]);
                if fj > fi && v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < rc * rc {
                    pairs.push((fi, fj));
                }
            });
        }
        pairs.sort_unstable();
        pairs.dedup();
        return pairs;
    }
    let grid = CellGrid::new(positions, cutoff_factor * 2.0 * a_max);
    let mut pairs = Vec::new();
    for i in 0..n {
        let p = &positions[3 * i..3 * i + 3];
        let fi = owner[i];
        grid.for_each_near(p, |j| {
            let fj = owner[j];
            if fj <= fi {
                return;
            }
            let rc = cutoff_factor * (radii[i] + radii[j]);
            let d2 = (0..3)
                .map(|c| (p[c] - positions[3 * j + c]).powi(2))
                .sum::<f64>();
            if d2 < rc * rc {
                pairs.push((fi, fj));
            }
        });
    }
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

/// The connected components of `n` fibers linked by `pairs`: each cluster's fibers in
/// increasing order, the clusters ordered by their first fiber (so every fiber is in exactly
/// one cluster, and an unlinked fiber is a cluster of its own).
pub fn clusters(n: usize, pairs: &[(usize, usize)]) -> Vec<Vec<usize>> {
    fn root(parent: &mut [usize], mut k: usize) -> usize {
        while parent[k] != k {
            parent[k] = parent[parent[k]];
            k = parent[k];
        }
        k
    }
    let mut parent: Vec<usize> = (0..n).collect();
    for &(a, b) in pairs {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        if ra != rb {
            parent[ra.max(rb)] = ra.min(rb);
        }
    }
    let mut slot = vec![usize::MAX; n];
    let mut out: Vec<Vec<usize>> = Vec::new();
    for k in 0..n {
        let r = root(&mut parent, k);
        if slot[r] == usize::MAX {
            slot[r] = out.len();
            out.push(Vec::new());
        }
        out[slot[r]].push(k);
    }
    out
}

/// A Jacobian given by its diagonal blocks: block `b` covers the state entries `groups[b]`
/// (increasing) and holds `values[b]`, column-major `|g|²` (`J[g[r]][g[c]]` at
/// `c |g| + r`); every entry outside the blocks is zero. The groups partition the state.
#[derive(Clone, Debug, PartialEq)]
pub struct JacobianBlocks {
    /// Length of the state.
    pub n: usize,
    /// State entries of each block, increasing.
    pub groups: Vec<Vec<usize>>,
    /// Each block's entries, column-major.
    pub values: Vec<Vec<f64>>,
}

impl JacobianBlocks {
    /// The dense Jacobian, column-major `n²` (a single block covering the state is moved, not
    /// copied).
    pub fn into_dense_col_major(mut self) -> Vec<f64> {
        let n = self.n;
        if self.groups.len() == 1 && self.groups[0].len() == n {
            if let Some(v) = self.values.pop() {
                return v;
            }
        }
        let mut out = vec![0.0; n * n];
        self.scatter(|r, c, v| out[c * n + r] = v);
        out
    }

    /// Calls `put(row, col, value)` for every entry of every block.
    pub fn scatter(&self, mut put: impl FnMut(usize, usize, f64)) {
        for (g, vals) in self.groups.iter().zip(&self.values) {
            let m = g.len();
            for (c, &gc) in g.iter().enumerate() {
                for (r, &gr) in g.iter().enumerate() {
                    put(gr, gc, vals[c * m + r]);
                }
            }
        }
    }

    /// Compressed sparse columns `(data, row indices, column pointers)` of the blocks (scipy's
    /// `csc_matrix` layout, rows increasing within each column).
    pub fn to_csc(&self) -> (Vec<f64>, Vec<usize>, Vec<usize>) {
        let n = self.n;
        let mut block_of = vec![(0usize, 0usize); n];
        for (b, g) in self.groups.iter().enumerate() {
            for (local, &s) in g.iter().enumerate() {
                block_of[s] = (b, local);
            }
        }
        let nnz: usize = self.groups.iter().map(|g| g.len() * g.len()).sum();
        let mut data = Vec::with_capacity(nnz);
        let mut rows = Vec::with_capacity(nnz);
        let mut ptr = Vec::with_capacity(n + 1);
        ptr.push(0);
        for &(b, local) in &block_of {
            let g = &self.groups[b];
            let m = g.len();
            rows.extend_from_slice(g);
            data.extend_from_slice(&self.values[b][local * m..(local + 1) * m]);
            ptr.push(rows.len());
        }
        (data, rows, ptr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clusters_are_the_connected_components() {
        let c = clusters(6, &[(0, 3), (3, 5), (1, 2)]);
        assert_eq!(c, vec![vec![0, 3, 5], vec![1, 2], vec![4]]);
        assert_eq!(clusters(3, &[]), vec![vec![0], vec![1], vec![2]]);
    }

    #[test]
    fn touching_fibers_match_brute_force() {
        // Three 3-bead fibers along x; the second is 0.05 above the first, the third far away.
        let mut p = Vec::new();
        for (x0, y0) in [(0.0, 0.0), (0.0, 0.21), (5.0, 0.0)] {
            for k in 0..3 {
                p.extend_from_slice(&[x0 + 0.2 * k as f64, y0, 0.0]);
            }
        }
        let radii = vec![0.1; 9];
        let offsets = [0, 3, 6, 9];
        assert_eq!(
            touching_fibers(&p, &radii, &offsets, 1.1, None),
            vec![(0, 1)]
        );
        assert!(touching_fibers(&p, &radii, &offsets, 1.04, None).is_empty());
    }

    #[test]
    fn blocks_scatter_to_dense_and_csc() {
        let jb = JacobianBlocks {
            n: 3,
            groups: vec![vec![0, 2], vec![1]],
            values: vec![vec![1.0, 2.0, 3.0, 4.0], vec![5.0]],
        };
        let d = jb.clone().into_dense_col_major();
        // column 0: rows 0, 2 = 1, 2; column 1: row 1 = 5; column 2: rows 0, 2 = 3, 4.
        assert_eq!(d, vec![1.0, 0.0, 2.0, 0.0, 5.0, 0.0, 3.0, 0.0, 4.0]);
        let (data, rows, ptr) = jb.to_csc();
        assert_eq!(ptr, vec![0, 2, 3, 5]);
        assert_eq!(rows, vec![0, 2, 1, 0, 2]);
        assert_eq!(data, vec![1.0, 2.0, 5.0, 3.0, 4.0]);
    }
}

/// The action `v ↦ M_C K_C(y) v` of one block of a Jacobian `M K` at the current state `y`,
/// with the block's mobility `M_C` from the last Jacobian evaluation and the stiffness
/// `K_C(y)` evaluated at `y` (see [`JacobianAction`]).
#[derive(Clone, Debug)]
pub struct ActionBlock {
    /// The block's mobility (column-major `m × m`, `m` its state entries), shared with the
    /// system's cache of the last Jacobian.
    pub mobility: std::sync::Arc<faer::Mat<f64>>,
    /// `K_C(y)`'s nonzero `d × d` blocks: (row point, column point, row-major `d × d`
    /// values), local point indices of the block (`d` state entries per point).
    pub stiffness: Vec<(usize, usize, [f64; 9])>,
    /// State entries per point.
    pub dim: usize,
}

impl ActionBlock {
    /// `out = M_C K_C v` (`v`, `out` over the block's state entries, in its order). The
    /// product with `M_C` runs over a fixed number of column chunks in parallel, their
    /// partial sums added in chunk order: the same bits for any thread count.
    pub fn apply(&self, v: &[f64], out: &mut [f64], kv: &mut Vec<f64>) {
        let m = self.mobility.nrows();
        let d = self.dim;
        kv.clear();
        kv.resize(m, 0.0);
        for (i, j, blk) in &self.stiffness {
            for a in 0..d {
                let mut s = 0.0;
                for b in 0..d {
                    s += blk[a * 3 + b] * v[d * j + b];
                }
                kv[d * i + a] += s;
            }
        }
        // Fixed column chunks (whole columns: contiguous reads), each summed into its own
        // partial result in parallel, the partials then added in chunk order.
        const CHUNKS: usize = 8;
        let mob = &*self.mobility;
        let width = m.div_ceil(CHUNKS).max(1);
        let partials: Vec<Vec<f64>> = (0..m.div_ceil(width))
            .into_par_iter()
            .map(|chunk| {
                let mut part = vec![0.0; m];
                let first = chunk * width;
                for (c, &x) in kv.iter().enumerate().skip(first).take(width) {
                    if x != 0.0 {
                        part.iter_mut()
                            .zip(mob.col_as_slice(c))
                            .for_each(|(p, &mi)| *p += mi * x);
                    }
                }
                part
            })
            .collect();
        out[..m].fill(0.0);
        for part in &partials {
            out[..m].iter_mut().zip(part).for_each(|(o, p)| *o += p);
        }
    }
}

/// The Jacobian `M K` of the last evaluation's blocks with the stiffness `K` of the current
/// Newton iterate: the Rust integrator's large Newton blocks solve with it by preconditioned
/// GMRES (the factors of the last `I − c J` as the preconditioner), so that the iterations
/// follow contacts that change between Jacobian evaluations. The blocks are in the order of
/// the last [`JacobianBlocks`].
#[derive(Clone, Debug, Default)]
pub struct JacobianAction {
    /// One per block of the last Jacobian.
    pub blocks: Vec<ActionBlock>,
}
