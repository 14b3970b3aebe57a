//! Short-range steric repulsion between beads (SPEC §3), and the pair search that finds the
//! pairs within the cutoff: the neighbour grid, the Verlet lists and a scene's search over its
//! fiber and obstacle beads (`PairSearch`, crate-internal), and the periodic pair search over the
//! images of a cell (`PeriodicBins`, SPEC §12).
//!
//! With `σ = a_i + a_j`, `R_c = c σ` (c = 1.1 in the paper), `d = r_i − r_j`, `q = R_c² − r²`
//! and `Q = R_c² − σ²`, the force on bead i is `F = (F_R/σ)(q/Q)⁴ d` for `r < R_c`, zero beyond.
//! It derives from the pair potential `φ = F_R q⁵/(10 σ Q⁴)` and has the Jacobian
//! `∂F_i/∂r_i = F_R/(σQ⁴) [q⁴ I − 8 q³ d dᵀ]` (SPEC §3.1). Its magnitude is exactly `F_R` at
//! contact `r = σ`, peaks at about 252 F_R for `r ≈ 0.367σ` and falls to zero at `r = 0`.

use std::sync::Mutex;

use crate::cell::{mat_vec, norm, Cell};

use nalgebra::{Matrix3, Vector3};

/// Parameters of the repulsion law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Repulsion {
    /// `F_R`, the force at geometric contact (force units).
    pub strength: f64,
    /// `R_c/σ`, the cutoff as a multiple of the contact distance (> 1).
    pub cutoff_factor: f64,
}

impl Default for Repulsion {
    /// The paper's law: `F_R = 4 F^G` (force units of a `Case`, `F^G = W L`) and `R_c = 1.1 σ`.
    fn default() -> Self {
        Repulsion {
            strength: 4.0,
            cutoff_factor: 1.1,
        }
    }
}

/// Which bead pairs feel the repulsion (SPEC §3.2), and the law they feel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactOptions {
    /// The force law.
    pub repulsion: Repulsion,
    /// Fiber–obstacle pairs.
    pub fiber_obstacle: bool,
    /// Fiber–fiber pairs (same fiber only when `|i − j| ≥ min_index_gap`).
    pub fiber_fiber: bool,
    /// Smallest index distance of same-fiber pairs that repel (≥ 1; the paper's code uses 2).
    pub min_index_gap: usize,
}

impl Default for ContactOptions {
    /// [`Repulsion::default`], every pair kind on, same-fiber pairs from `|i − j| ≥ 2`.
    fn default() -> Self {
        ContactOptions {
            repulsion: Repulsion::default(),
            fiber_obstacle: true,
            fiber_fiber: true,
            min_index_gap: 2,
        }
    }
}

/// Distance ratio `r/σ` at which the force magnitude is largest: `(q/Q)⁴ r` peaks where
/// `R_c² − r² = 8 r²`, i.e. `r = R_c/3`.
pub fn peak_distance_ratio(cutoff_factor: f64) -> f64 {
    cutoff_factor / 3.0
}

impl Repulsion {
    /// Cutoff distance `R_c` for a pair of radii.
    #[inline]
    pub fn cutoff(&self, ai: f64, aj: f64) -> f64 {
        self.cutoff_factor * (ai + aj)
    }

    /// `(σ, q, Q)` of a pair within the cutoff (`None` beyond it): `q = R_c² − r²`,
    /// `Q = R_c² − σ²`.
    #[inline]
    fn within_cutoff(&self, d: &Vector3<f64>, ai: f64, aj: f64) -> Option<(f64, f64, f64)> {
        let sigma = ai + aj;
        let rc2 = (self.cutoff_factor * sigma).powi(2);
        let r2 = d.norm_squared();
        (r2 < rc2).then_some((sigma, rc2 - r2, rc2 - sigma * sigma))
    }

    /// Force on bead i from bead j, `d = r_i − r_j`; zero beyond the cutoff.
    #[inline]
    pub fn force(&self, d: &Vector3<f64>, ai: f64, aj: f64) -> Vector3<f64> {
        match self.within_cutoff(d, ai, aj) {
            Some((sigma, q, qq)) => d * (self.strength / sigma * (q / qq).powi(4)),
            None => Vector3::zeros(),
        }
    }

    /// Pair potential `φ(r)`.
    #[inline]
    pub fn potential(&self, d: &Vector3<f64>, ai: f64, aj: f64) -> f64 {
        match self.within_cutoff(d, ai, aj) {
            Some((sigma, q, qq)) => self.strength * q.powi(5) / (10.0 * sigma * qq.powi(4)),
            None => 0.0,
        }
    }

    /// `∂F_i/∂r_i` (the `(i, j)` block is its negative); zero beyond the cutoff.
    #[inline]
    pub fn jacobian(&self, d: &Vector3<f64>, ai: f64, aj: f64) -> Matrix3<f64> {
        match self.within_cutoff(d, ai, aj) {
            Some((sigma, q, qq)) => {
                let pref = self.strength / (sigma * qq.powi(4));
                (Matrix3::identity() * q.powi(4) - d * d.transpose() * (8.0 * q.powi(3))) * pref
            }
            None => Matrix3::zeros(),
        }
    }

    /// Penetration depth ratio `r/σ` below which the force law is past its maximum (the
    /// barrier has been overcome and the law no longer pushes harder as beads approach).
    pub fn breach_ratio(&self) -> f64 {
        peak_distance_ratio(self.cutoff_factor)
    }
}

/// A uniform grid of cells over a fixed point set (the obstacle beads), in compressed
/// sparse-row form: the points of cell `c` are `index[start[c]..start[c + 1]]`, in increasing
/// order. Built once; a query visits the 27 cells around a point.
#[derive(Clone, Debug)]
pub struct CellGrid {
    origin: [f64; 3],
    cell: f64,
    dims: [usize; 3],
    start: Vec<usize>,
    index: Vec<usize>,
}

/// Cap on the number of cells; beyond it the cells are made larger.
const MAX_CELLS: usize = 1 << 22;

impl CellGrid {
    /// Grid over `points` (flat, 3 per point) with cells of at least `cell` (> 0).
    pub fn new(points: &[f64], cell: f64) -> Self {
        let n = points.len() / 3;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for i in 0..n {
            for c in 0..3 {
                lo[c] = lo[c].min(points[3 * i + c]);
                hi[c] = hi[c].max(points[3 * i + c]);
            }
        }
        if n == 0 {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let mut cell = cell;
        let dims = loop {
            let d = [0, 1, 2].map(|c| (((hi[c] - lo[c]) / cell).floor() as usize) + 1);
            if d[0].saturating_mul(d[1]).saturating_mul(d[2]) <= MAX_CELLS {
                break d;
            }
            cell *= 2.0;
        };
        let n_cells = dims[0] * dims[1] * dims[2];
        let mut grid = CellGrid {
            origin: lo,
            cell,
            dims,
            start: vec![0; n_cells + 1],
            index: vec![0; n],
        };
        let cell_of: Vec<usize> = (0..n)
            .map(|i| grid.cell_index(&points[3 * i..3 * i + 3]))
            .collect();
        for &c in &cell_of {
            grid.start[c + 1] += 1;
        }
        for c in 0..n_cells {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        for (i, &c) in cell_of.iter().enumerate() {
            grid.index[fill[c]] = i;
            fill[c] += 1;
        }
        grid
    }

    fn coord(&self, x: f64, c: usize) -> isize {
        ((x - self.origin[c]) / self.cell).floor() as isize
    }

    fn cell_index(&self, p: &[f64]) -> usize {
        let i = [0, 1, 2].map(|c| (self.coord(p[c], c).max(0) as usize).min(self.dims[c] - 1));
        (i[2] * self.dims[1] + i[1]) * self.dims[0] + i[0]
    }

    /// Calls `visit(j)` for every point within one cell (≥ the construction cell size) of `p`,
    /// possibly a few more; in a fixed order.
    #[inline]
    pub fn for_each_near(&self, p: &[f64], mut visit: impl FnMut(usize)) {
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for c in 0..3 {
            let k = self.coord(p[c], c);
            let (a, b) = (k - 1, k + 1);
            if b < 0 || a >= self.dims[c] as isize {
                return;
            }
            lo[c] = a.max(0) as usize;
            hi[c] = (b as usize).min(self.dims[c] - 1);
        }
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = (z * self.dims[1] + y) * self.dims[0];
                for &j in &self.index[self.start[row + lo[0]]..self.start[row + hi[0] + 1]] {
                    visit(j);
                }
            }
        }
    }
}

/// The Verlet lists' skin `s` as a fraction of the largest fiber–fiber cutoff `R_c`
/// ([`VerletLists`]): the lists hold the pairs closer than `R_c + s`, and last while no bead has
/// moved by [`VERLET_MOVE_LIMIT`]` s`.
pub const VERLET_SKIN: f64 = 0.5;

/// How far (as a fraction of the skin) a bead may move before the lists are rebuilt: less than
/// the `s/2` that the triangle inequality allows, so that a pair at the edge is never lost to
/// rounding.
pub const VERLET_MOVE_LIMIT: f64 = 0.45;

/// Verlet (neighbour) lists of the contact search: the candidate fiber–obstacle and fiber–fiber
/// pairs closer than the cutoff plus a skin `s` at some reference positions of the fiber beads.
///
/// While every bead is within `s/2` of its reference position, every pair closer than the
/// cutoff now was closer than the cutoff plus `s` then (`|d| ≤ |d_ref| + |Δr_i| + |Δr_j|`; the
/// obstacle beads do not move), so it is on the lists: a search costs a displacement check and
/// a pass over the candidates, each checked against the cutoff exactly. Beyond that the lists
/// are rebuilt from a full search. The pairs found are exactly those of a full search, in the
/// order the search gives them, so the forces do not depend on when the lists were built.
#[derive(Clone, Debug, Default)]
pub struct VerletLists {
    /// The fiber-bead positions of the last build (flat, 3 per bead; empty before the first).
    reference: Vec<f64>,
    /// Fiber–obstacle candidates `(fiber bead, obstacle bead, image)`, in search order (the
    /// image `n` of the obstacle bead at `r_j + 𝕃n` in a cell; `[0; 3]` in free space).
    pub obstacle: Vec<(usize, usize, Image)>,
    /// Fiber–fiber candidates `(i, j, image)`, `i < j`, in increasing order.
    pub fiber: Vec<(usize, usize, Image)>,
}

/// The lattice coordinates `n` of a bead's image `r + 𝕃n` in a periodic cell (`[0; 3]`: the
/// bead itself, the only image in free space).
pub type Image = [i64; 3];

impl VerletLists {
    /// Whether the lists, built with skin `skin`, still hold every pair within the cutoff at
    /// `positions`: no bead has moved by [`VERLET_MOVE_LIMIT`]` skin` or more since the build (a
    /// non-finite position never passes).
    pub fn holds(&self, positions: &[f64], skin: f64) -> bool {
        let limit = (VERLET_MOVE_LIMIT * skin).powi(2);
        self.reference.len() == positions.len()
            && positions
                .chunks_exact(3)
                .zip(self.reference.chunks_exact(3))
                .all(|(p, q)| {
                    let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    d2 < limit
                })
    }

    /// Empties the lists and takes `positions` as their reference (the caller then adds the
    /// pairs closer than the cutoff plus the skin).
    pub fn reset(&mut self, positions: &[f64]) {
        self.reference.clear();
        self.reference.extend_from_slice(positions);
        self.obstacle.clear();
        self.fiber.clear();
    }
}

/// Bead `i` of a flat `3N` array.
#[inline]
fn bead(flat: &[f64], i: usize) -> [f64; 3] {
    [flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]]
}

/// The bead sets of one contact search: the fixed obstacle beads and the fiber beads' radii
/// (the fiber positions are the search's argument).
#[derive(Clone, Copy, Debug)]
pub(crate) struct ContactBeads<'a> {
    /// Obstacle centres, flat 3N_O.
    pub obstacle_positions: &'a [f64],
    /// Obstacle radii, N_O.
    pub obstacle_radii: &'a [f64],
    /// Fiber bead radii, N_F.
    pub fiber_radii: &'a [f64],
}

/// The search for the bead pairs within the repulsion cutoff of a scene: the grid over the
/// obstacle beads, the fiber of each fiber bead and the Verlet lists ([`VerletLists`]).
///
/// In a periodic cell (SPEC §12.3) a pair is a fiber bead and an *image* of the other bead
/// (`r_j + 𝕃n`), found through [`PeriodicBins`]; every image within the cutoff repels (the
/// scene refuses cells thinner than twice the largest cutoff, so that is the nearest one).
#[derive(Debug)]
pub(crate) struct PairSearch {
    /// Which pairs repel, and the law.
    options: ContactOptions,
    /// The grid over the obstacle beads, with cells of the largest fiber–obstacle cutoff plus
    /// the Verlet skin.
    grid: CellGrid,
    /// The fiber of each fiber bead.
    bead_fiber: Vec<usize>,
    /// The largest fiber–fiber repulsion cutoff (the cell of the fiber-bead grid; the Verlet
    /// lists' skin is [`VERLET_SKIN`] of it).
    fiber_cutoff: f64,
    lists: Mutex<VerletLists>,
    /// The periodic cell, with the obstacle beads binned for its images (cutoff plus skin).
    periodic: Option<(Cell, PeriodicBins)>,
}

impl PairSearch {
    /// The search of `options` for obstacle beads at `obstacle_positions` and fiber beads of
    /// fibers `bead_fiber` (one entry per bead), with the largest radii of each set.
    pub(crate) fn new(
        options: ContactOptions,
        obstacle_positions: &[f64],
        max_fiber_radius: f64,
        max_obstacle_radius: f64,
        bead_fiber: Vec<usize>,
        cell: Option<Cell>,
    ) -> Self {
        let fiber_cutoff = options.repulsion.cutoff(max_fiber_radius, max_fiber_radius);
        let reach = options
            .repulsion
            .cutoff(max_fiber_radius, max_obstacle_radius)
            + VERLET_SKIN * fiber_cutoff;
        let grid = CellGrid::new(obstacle_positions, reach);
        let periodic = cell.map(|c| {
            let bins = PeriodicBins::new(&c, obstacle_positions, reach);
            (c, bins)
        });
        PairSearch {
            options,
            grid,
            bead_fiber,
            fiber_cutoff,
            lists: Mutex::new(VerletLists::default()),
            periodic,
        }
    }

    /// The image `n` of bead `q` that [`PeriodicBins::for_each_within`] reported at separation
    /// `v` from `p` (`p − q − 𝕃n = v` up to rounding).
    fn image_of(cell: &Cell, p: &[f64], q: &[f64], v: &[f64; 3]) -> Image {
        let t = [p[0] - q[0] - v[0], p[1] - q[1] - v[1], p[2] - q[2] - v[2]];
        mat_vec(&cell.inverse(), &t).map(|x| x.round() as i64)
    }

    /// The candidates `(j, n)` among `bins` (over `points`) whose image `r_j + 𝕃n` is within
    /// `reach` of `p`, sorted (each image once).
    fn periodic_candidates(
        cell: &Cell,
        bins: &PeriodicBins,
        points: &[f64],
        p: &[f64],
        reach: f64,
        out: &mut Vec<(usize, Image)>,
    ) {
        out.clear();
        let r2 = reach * reach;
        bins.for_each_within(&[p[0], p[1], p[2]], |j, v| {
            if v[0] * v[0] + v[1] * v[1] + v[2] * v[2] < r2 {
                out.push((j, Self::image_of(cell, p, &points[3 * j..3 * j + 3], &v)));
            }
        });
        out.sort_unstable();
        out.dedup();
    }

    /// The grid over the obstacle beads.
    pub(crate) fn grid(&self) -> &CellGrid {
        &self.grid
    }

    /// `(d, a_i, a_j)` of fiber bead `i` and bead `j` (an obstacle bead or a fiber bead, as
    /// `partner` says) when they are closer than the repulsion cutoff `R_c = c (a_i + a_j)` plus
    /// `extra` (`d = r_i − r_j`).
    #[inline]
    fn pair_within(
        &self,
        beads: &ContactBeads<'_>,
        positions: &[f64],
        i: usize,
        (j, image): (usize, Image),
        partner: Partner,
        extra: f64,
    ) -> Option<(Vector3<f64>, f64, f64)> {
        let (q, aj) = match partner {
            Partner::Obstacle => (bead(beads.obstacle_positions, j), beads.obstacle_radii[j]),
            Partner::Fiber => (bead(positions, j), beads.fiber_radii[j]),
        };
        let (p, ai) = (bead(positions, i), beads.fiber_radii[i]);
        let mut d = Vector3::new(p[0] - q[0], p[1] - q[1], p[2] - q[2]);
        if image != [0; 3] {
            if let Some((cell, _)) = &self.periodic {
                let t = cell.lattice_point(image);
                d -= Vector3::new(t[0], t[1], t[2]);
            }
        }
        let rc = self.options.repulsion.cutoff(ai, aj) + extra;
        (d.norm_squared() < rc * rc).then_some((d, ai, aj))
    }

    /// Calls `visit(i, j, d, a_i, a_j)` for every fiber bead `i` and obstacle bead `j` closer
    /// than the repulsion cutoff `R_c = c (a_i + a_j)` plus `extra` (`0 ≤ extra ≤` the skin the
    /// grid was built for), found through the neighbour grid, in a fixed order (by `i`, then
    /// grid order).
    pub(crate) fn scan_obstacle_pairs(
        &self,
        beads: &ContactBeads<'_>,
        positions: &[f64],
        extra: f64,
        mut visit: impl FnMut(usize, usize, Image, &Vector3<f64>, f64, f64),
    ) {
        if beads.obstacle_radii.is_empty() {
            return;
        }
        if let Some((cell, bins)) = &self.periodic {
            let a_f = beads.fiber_radii.iter().cloned().fold(0.0, f64::max);
            let a_o = beads.obstacle_radii.iter().cloned().fold(0.0, f64::max);
            let reach = self.options.repulsion.cutoff(a_f, a_o) + extra;
            let mut near = Vec::new();
            for i in 0..beads.fiber_radii.len() {
                let p = &positions[3 * i..3 * i + 3];
                Self::periodic_candidates(
                    cell,
                    bins,
                    beads.obstacle_positions,
                    p,
                    reach,
                    &mut near,
                );
                for &(j, n) in &near {
                    if let Some((d, ai, aj)) =
                        self.pair_within(beads, positions, i, (j, n), Partner::Obstacle, extra)
                    {
                        visit(i, j, n, &d, ai, aj);
                    }
                }
            }
            return;
        }
        for i in 0..beads.fiber_radii.len() {
            self.grid.for_each_near(&positions[3 * i..3 * i + 3], |j| {
                if let Some((d, ai, aj)) =
                    self.pair_within(beads, positions, i, (j, [0; 3]), Partner::Obstacle, extra)
                {
                    visit(i, j, [0; 3], &d, ai, aj);
                }
            });
        }
    }

    /// Calls `visit(i, j, d, a_i, a_j)` for the fiber–fiber pairs that can repel (`i < j`, of
    /// different fibers, or of one fiber at least `min_index_gap` apart along it) closer than
    /// the cutoff plus `extra`, in increasing `(i, j)`: the order, and so the sums, of a plain
    /// double loop. The pairs are found through a grid over the fiber beads (O(N), so that
    /// suspensions of thousands of beads stay cheap).
    fn scan_fiber_pairs(
        &self,
        beads: &ContactBeads<'_>,
        positions: &[f64],
        extra: f64,
        mut visit: impl FnMut(usize, usize, Image, &Vector3<f64>, f64, f64),
    ) {
        if beads.fiber_radii.is_empty() {
            return;
        }
        let gap = self.options.min_index_gap;
        if let Some((cell, _)) = &self.periodic {
            let n = beads.fiber_radii.len();
            let points = &positions[..3 * n];
            let reach = self.fiber_cutoff + extra;
            let bins = PeriodicBins::new(cell, points, reach);
            let mut near = Vec::new();
            for i in 0..n {
                let fi = self.bead_fiber[i];
                Self::periodic_candidates(
                    cell,
                    &bins,
                    points,
                    &points[3 * i..3 * i + 3],
                    reach,
                    &mut near,
                );
                // A pair of a fiber with its own image counts whatever the index gap (the
                // image is another copy of the fiber); one image of each pair `i < j`, and of
                // `i` with its own images the half `n > 0`.
                for &(j, img) in &near {
                    let keep = match j.cmp(&i) {
                        std::cmp::Ordering::Greater => {
                            self.bead_fiber[j] != fi || j >= i + gap || img != [0; 3]
                        }
                        std::cmp::Ordering::Equal => img > [0; 3],
                        std::cmp::Ordering::Less => false,
                    };
                    if !keep {
                        continue;
                    }
                    if let Some((d, ai, aj)) =
                        self.pair_within(beads, positions, i, (j, img), Partner::Fiber, extra)
                    {
                        visit(i, j, img, &d, ai, aj);
                    }
                }
            }
            return;
        }
        let grid = CellGrid::new(
            &positions[..3 * beads.fiber_radii.len()],
            self.fiber_cutoff + extra,
        );
        let mut near = Vec::new();
        for i in 0..beads.fiber_radii.len() {
            let fi = self.bead_fiber[i];
            near.clear();
            grid.for_each_near(&positions[3 * i..3 * i + 3], |j| {
                if j > i && (self.bead_fiber[j] != fi || j >= i + gap) {
                    near.push(j);
                }
            });
            near.sort_unstable();
            for &j in &near {
                if let Some((d, ai, aj)) =
                    self.pair_within(beads, positions, i, (j, [0; 3]), Partner::Fiber, extra)
                {
                    visit(i, j, [0; 3], &d, ai, aj);
                }
            }
        }
    }

    /// Calls `visit(i, pair, d, a_i, a_j)` for the fiber–obstacle and fiber–fiber pairs that
    /// repel (`pair` [`Pair::Obstacle`] or [`Pair::Fiber`]): those of a full search ([`Self::scan_obstacle_pairs`], [`Self::scan_fiber_pairs`]), in its
    /// order, taken from the Verlet lists ([`VerletLists`]) while they hold and rebuilt when
    /// they do not. A search that finds the lists in use elsewhere (another thread) makes the
    /// full search itself.
    pub(crate) fn visit_pairs(
        &self,
        beads: &ContactBeads<'_>,
        positions: &[f64],
        visit: &mut impl FnMut(usize, Pair, &Vector3<f64>, f64, f64),
    ) {
        let (obstacle, fiber) = (
            self.options.fiber_obstacle && !beads.obstacle_radii.is_empty(),
            self.options.fiber_fiber && !beads.fiber_radii.is_empty(),
        );
        if !obstacle && !fiber {
            return;
        }
        let Ok(mut lists) = self.lists.try_lock() else {
            if obstacle {
                self.scan_obstacle_pairs(beads, positions, 0.0, |i, _, _, d, ai, aj| {
                    visit(i, Pair::Obstacle, d, ai, aj)
                });
            }
            if fiber {
                self.scan_fiber_pairs(beads, positions, 0.0, |i, j, _, d, ai, aj| {
                    visit(i, Pair::Fiber(j), d, ai, aj)
                });
            }
            return;
        };
        let skin = VERLET_SKIN * self.fiber_cutoff;
        if !lists.holds(positions, skin) {
            let lists = &mut *lists;
            lists.reset(positions);
            if obstacle {
                self.scan_obstacle_pairs(beads, positions, skin, |i, j, n, _, _, _| {
                    lists.obstacle.push((i, j, n))
                });
            }
            if fiber {
                self.scan_fiber_pairs(beads, positions, skin, |i, j, n, _, _, _| {
                    lists.fiber.push((i, j, n))
                });
            }
        }
        for &(i, j, n) in &lists.obstacle {
            if let Some((d, ai, aj)) =
                self.pair_within(beads, positions, i, (j, n), Partner::Obstacle, 0.0)
            {
                visit(i, Pair::Obstacle, &d, ai, aj);
            }
        }
        for &(i, j, n) in &lists.fiber {
            if let Some((d, ai, aj)) =
                self.pair_within(beads, positions, i, (j, n), Partner::Fiber, 0.0)
            {
                visit(i, Pair::Fiber(j), &d, ai, aj);
            }
        }
    }
}

/// The partner of a fiber bead in a repelling pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pair {
    /// A fiber bead and an obstacle bead.
    Obstacle,
    /// Two fiber beads (the other bead's index; of the same or another fiber).
    Fiber(usize),
    /// The bead and its mirror image in the wall (`d = 2h n`, both of the bead's radius).
    Wall,
}

/// Which bead set the second bead of a contact pair is in ([`PairSearch::pair_within`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Partner {
    Obstacle,
    Fiber,
}

/// Beads binned in the fractional coordinates of a cell, for the periodic pair search within a
/// cutoff: a bead's images within `r_c` of a point lie in the bins at most
/// `D_a = ⌈r_c B_a / h_a⌉` away along each lattice direction (`h_a = V / |L_b × L_c|` the cell's
/// thickness across direction `a`, `B_a` bins along it), bins beyond the cell wrapping to the
/// image they stand for. Each image of each bead is visited once, in a fixed order.
#[derive(Debug, Clone)]
pub struct PeriodicBins {
    counts: [usize; 3],
    reach: [i64; 3],
    /// Bead indices sorted by bin, and each bin's start in it (`len = bins + 1`).
    order: Vec<usize>,
    starts: Vec<usize>,
    /// Each bead wrapped into the cell (fractional coordinates in `[0, 1)`), Cartesian.
    wrapped: Vec<[f64; 3]>,
    /// `wrapped` in the order of `order`.
    sorted: Vec<[f64; 3]>,
    cell: Cell,
}

impl PeriodicBins {
    /// Bins of at least `r_cut` across for the beads at `positions` (flat `3N`).
    pub fn new(cell: &Cell, positions: &[f64], r_cut: f64) -> Self {
        let inv = cell.inverse();
        let (counts, reach) = periodic_bin_layout(cell, r_cut);
        let n = positions.len() / 3;
        let mut bin_of = Vec::with_capacity(n);
        let mut wrapped = Vec::with_capacity(n);
        for j in 0..n {
            let p = [positions[3 * j], positions[3 * j + 1], positions[3 * j + 2]];
            let s = mat_vec(&inv, &p);
            let frac = s.map(|v| v - v.floor());
            let b = [0, 1, 2].map(|a| ((frac[a] * counts[a] as f64) as usize).min(counts[a] - 1));
            bin_of.push((b[0] * counts[1] + b[1]) * counts[2] + b[2]);
            let shift = s.map(|v| -v.floor());
            let d = mat_vec(&cell.lattice(), &shift);
            wrapped.push([p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
        }
        let total = counts[0] * counts[1] * counts[2];
        let mut starts = vec![0usize; total + 1];
        for &b in &bin_of {
            starts[b + 1] += 1;
        }
        for b in 0..total {
            starts[b + 1] += starts[b];
        }
        let mut fill = starts.clone();
        let mut order = vec![0usize; n];
        for (j, &b) in bin_of.iter().enumerate() {
            order[fill[b]] = j;
            fill[b] += 1;
        }
        let sorted = order.iter().map(|&j| wrapped[j]).collect();
        PeriodicBins {
            counts,
            reach,
            order,
            starts,
            wrapped,
            sorted,
            cell: cell.clone(),
        }
    }

    /// The bead indices sorted by bin: position `k` of the bins' order holds bead `order()[k]`.
    pub fn order(&self) -> &[usize] {
        &self.order
    }

    /// The beads wrapped into the cell, in the bins' order ([`Self::order`]).
    pub fn sorted_positions(&self) -> &[[f64; 3]] {
        &self.sorted
    }

    /// The point `r` wrapped into the cell like the beads, and its bin along each direction.
    fn home(&self, r: &[f64; 3]) -> ([f64; 3], [i64; 3]) {
        let inv = self.cell.inverse();
        let s = mat_vec(&inv, r);
        let shift0 = s.map(|v| v.floor());
        let frac = [s[0] - shift0[0], s[1] - shift0[1], s[2] - shift0[2]];
        let back = mat_vec(&self.cell.lattice(), &shift0.map(|v| -v));
        let rw = [r[0] + back[0], r[1] + back[1], r[2] + back[2]];
        let c = self.counts.map(|v| v as i64);
        let home = [0, 1, 2].map(|a| ((frac[a] * c[a] as f64) as i64).min(c[a] - 1));
        (rw, home)
    }

    /// The same images as [`Self::for_each_within`], in the same order, as runs of consecutive
    /// beads of the bins' order: `visit(range, q)` with `q` the wrapped point less the image's
    /// lattice vector, so that the separation from bead `order()[k]`, `k` in `range`, is
    /// `q − sorted_positions()[k]`. Bins consecutive along the third direction (and in the same
    /// image) form one run.
    pub fn runs_within(
        &self,
        r: &[f64; 3],
        mut visit: impl FnMut(std::ops::Range<usize>, [f64; 3]),
    ) {
        let (rw, home) = self.home(r);
        let c = self.counts.map(|v| v as i64);
        for d0 in -self.reach[0]..=self.reach[0] {
            let (b0, n0) = split_bin(home[0] + d0, c[0]);
            for d1 in -self.reach[1]..=self.reach[1] {
                let (b1, n1) = split_bin(home[1] + d1, c[1]);
                let row = (b0 * c[1] + b1) * c[2];
                // Along the third direction: bins lo..=hi of the tiling, cut where the image changes.
                let (mut lo, hi) = (home[2] - self.reach[2], home[2] + self.reach[2]);
                while lo <= hi {
                    let (b2, n2) = split_bin(lo, c[2]);
                    let last = (c[2] - 1 - b2).min(hi - lo);
                    let first_bin = (row + b2) as usize;
                    let range = self.starts[first_bin]..self.starts[first_bin + last as usize + 1];
                    if !range.is_empty() {
                        let img = self.cell.lattice_point([n0, n1, n2]);
                        visit(range, [rw[0] - img[0], rw[1] - img[1], rw[2] - img[2]]);
                    }
                    lo += last + 1;
                }
            }
        }
    }

    /// Calls `visit(j, r − (r_j + 𝕃n))` for every bead `j` and every image `n` whose bin lies
    /// within reach of the point `r` (a superset of the images within the cutoff).
    pub fn for_each_within(&self, r: &[f64; 3], mut visit: impl FnMut(usize, [f64; 3])) {
        // r wrapped into the cell like the beads.
        let (rw, home) = self.home(r);
        let c = self.counts.map(|v| v as i64);
        for d0 in -self.reach[0]..=self.reach[0] {
            let (b0, n0) = split_bin(home[0] + d0, c[0]);
            for d1 in -self.reach[1]..=self.reach[1] {
                let (b1, n1) = split_bin(home[1] + d1, c[1]);
                for d2 in -self.reach[2]..=self.reach[2] {
                    let (b2, n2) = split_bin(home[2] + d2, c[2]);
                    let bin = ((b0 * c[1] + b1) * c[2] + b2) as usize;
                    let img = self.cell.lattice_point([n0, n1, n2]);
                    for &j in &self.order[self.starts[bin]..self.starts[bin + 1]] {
                        let p = &self.wrapped[j];
                        visit(
                            j,
                            [
                                rw[0] - p[0] - img[0],
                                rw[1] - p[1] - img[1],
                                rw[2] - p[2] - img[2],
                            ],
                        );
                    }
                }
            }
        }
    }
}

/// Bins per lattice direction (each at least `r_cut` thick, at most 64) and how many bins away
/// along each direction an image within `r_cut` can lie ([`PeriodicBins`]).
pub(crate) fn periodic_bin_layout(cell: &Cell, r_cut: f64) -> ([usize; 3], [i64; 3]) {
    let inv = cell.inverse();
    // Thickness across direction a: 1 / |row a of 𝕃⁻¹|.
    let thickness = [0, 1, 2].map(|a| 1.0 / norm(&inv[a]));
    let counts = thickness.map(|h| ((2.0 * h / r_cut).floor() as usize).clamp(1, 128));
    let reach = [0, 1, 2].map(|a| (r_cut * counts[a] as f64 / thickness[a]).ceil() as i64);
    (counts, reach)
}

/// A bin index along one axis of the infinite tiling as (bin in the cell, cell image).
fn split_bin(b: i64, count: i64) -> (i64, i64) {
    (b.rem_euclid(count), b.div_euclid(count))
}
