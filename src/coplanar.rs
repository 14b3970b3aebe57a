//! The exact two-dimensional reduction of the obstacle correction for beads in one plane
//! (SPEC §4.2: a single slice at `z = 0` and a planar fiber in `z = 0`).
//!
//! Between two beads in the plane `z = 0` the separation has `d_z = 0`, so the RPY block
//! `M_ij = f I + (g/r²) d dᵀ` has no `xz` or `yz` entries: in-plane forces give in-plane
//! velocities and the `z` components decouple exactly, in `M_OF`, in `M_OO` and therefore in
//! `M_OO⁻¹`. The in-plane fiber velocities of the obstacle correction are
//!
//! `u_F,xy −= M_FO,xy (M_OO,xy⁻¹ (M_OF,xy F_F,xy) − λ∞,xy)`,
//!
//! with `2N_O` obstacle unknowns instead of `3N_O` (about 2.25× fewer operations in the solve)
//! and two components per pair in the products. The pair coefficients `(f, g/r²)` of the
//! first product (each needs the pair's `1/r`) are kept and reused by the second (the
//! transpose), which then costs a few multiply-adds per pair. The fiber–fiber product of a
//! planar system has the same two-component form ([`sym_matvec`]).
//!
//! Products are split into tiles of [`TILE`] obstacle beads whose size does not depend on the
//! number of threads, and every sum runs in the same order, so the results are bit-identical
//! for any number of rayon threads.

use rayon::prelude::*;

use crate::rpy::rpy_coefficients;
use crate::simd::{self, Isa};

/// Obstacle beads per tile: the tile's velocities stay in L1 while every fiber bead passes.
pub const TILE: usize = 64;
/// Below this many pairs the products run on the calling thread.
const PARALLEL_PAIRS: usize = 200_000;

/// Beads in the plane `z = 0`: centres `(x, y)` and radii, structure of arrays.
#[derive(Clone, Debug, Default)]
pub struct PlaneBeads {
    /// Centre x coordinates.
    pub x: Vec<f64>,
    /// Centre y coordinates.
    pub y: Vec<f64>,
    /// Radii `a`.
    pub a: Vec<f64>,
    /// Squared radii `a²`.
    pub a2: Vec<f64>,
    /// Reciprocal radii `1/a`.
    pub inv_a: Vec<f64>,
    /// Smallest centre coordinates `(x, y)`, and the largest (infinite when empty).
    bounds: [[f64; 2]; 2],
    /// Smallest radius.
    a_min: f64,
}

impl PlaneBeads {
    /// From flat 3D positions (their `z` is ignored: the caller checks that it is 0) and radii.
    pub fn new(positions: &[f64], radii: &[f64]) -> Self {
        let mut b = PlaneBeads::default();
        b.set(positions, radii);
        b
    }

    /// Refills from flat 3D positions and radii, reusing the allocations.
    pub fn set(&mut self, positions: &[f64], radii: &[f64]) {
        self.x.clear();
        self.y.clear();
        self.a.clear();
        self.a2.clear();
        self.inv_a.clear();
        self.x.extend(positions.chunks_exact(3).map(|p| p[0]));
        self.y.extend(positions.chunks_exact(3).map(|p| p[1]));
        self.a.extend_from_slice(radii);
        self.a2.extend(radii.iter().map(|a| a * a));
        self.inv_a.extend(radii.iter().map(|a| 1.0 / a));
        let fold = |v: &[f64]| {
            v.iter().fold([f64::INFINITY, f64::NEG_INFINITY], |m, &c| {
                [m[0].min(c), m[1].max(c)]
            })
        };
        let (bx, by) = (fold(&self.x), fold(&self.y));
        self.bounds = [[bx[0], by[0]], [bx[1], by[1]]];
        self.a_min = radii.iter().copied().fold(f64::INFINITY, f64::min);
    }

    /// Whether every far pair of these beads and `other`'s (`r > a_i + a_j`) has `r²` within
    /// `[1e-150, 1e150]`, and a near pair's stand-in `r² = 1` too: the range where the AVX2
    /// fiber–obstacle kernel inverts two pairs' `r²` with one division.
    fn pair_range_fits(&self, other: &PlaneBeads) -> bool {
        let extent = |c: usize| {
            self.bounds[1][c].max(other.bounds[1][c]) - self.bounds[0][c].min(other.bounds[0][c])
        };
        let (dx, dy) = (extent(0), extent(1));
        let s = self.a_min + other.a_min;
        dx * dx + dy * dy <= 1e150 && s * s >= 1e-150
    }

    /// Number of beads.
    pub fn n(&self) -> usize {
        self.a.len()
    }
}

/// Scratch of one correction: the pair coefficients and the obstacle-side vectors (reused
/// between calls; sized on use).
#[derive(Clone, Debug, Default)]
pub struct PlanarWork {
    /// Fiber beads of the call.
    pub fiber: PlaneBeads,
    /// `f` of each (obstacle, fiber) pair, tile by tile (see [`forward`]).
    f: Vec<f64>,
    /// `g/r²` of each pair, same layout.
    gg: Vec<f64>,
    /// Obstacle velocities, then multipliers: x components.
    vx: Vec<f64>,
    /// y components.
    vy: Vec<f64>,
    /// Fiber velocities of the fiber–fiber product: x components.
    ux: Vec<f64>,
    /// y components.
    uy: Vec<f64>,
    /// Fiber forces: x components.
    fx: Vec<f64>,
    /// y components.
    fy: Vec<f64>,
    /// Interleaved `[x0, y0, x1, …]` copy for the dense solve.
    pub interleaved: Vec<f64>,
    /// Scratch of the dense solve.
    pub scratch: Vec<f64>,
}

impl PlanarWork {
    /// The fiber forces' `x` and `y` components from flat 3N_F forces.
    fn set_forces(&mut self, forces: &[f64]) {
        self.fx.clear();
        self.fx.extend(forces.chunks_exact(3).map(|f| f[0]));
        self.fy.clear();
        self.fy.extend(forces.chunks_exact(3).map(|f| f[1]));
    }

    /// The obstacle vector `(v_x, v_y)` interleaved into [`Self::interleaved`].
    pub fn interleave(&mut self) {
        self.interleaved.clear();
        for (x, y) in self.vx.iter().zip(&self.vy) {
            self.interleaved.push(*x);
            self.interleaved.push(*y);
        }
    }

    /// [`Self::interleaved`] back into `(v_x, v_y)`.
    pub fn deinterleave(&mut self) {
        for (k, p) in self.interleaved.chunks_exact(2).enumerate() {
            self.vx[k] = p[0];
            self.vy[k] = p[1];
        }
    }
}

/// `v_O = M_OF F_F` over the `xy` components (the fiber beads in `work.fiber`, `forces` flat
/// 3N_F with `z` ignored) into `work`'s obstacle vectors, recording the pair coefficients for
/// [`backward`]. `viscosity` is `η`.
pub fn forward(obstacle: &PlaneBeads, forces: &[f64], viscosity: f64, work: &mut PlanarWork) {
    forward_on(simd::active(), obstacle, forces, viscosity, work);
}

/// [`forward`] with the kernels of `isa` (panics if this CPU cannot run them).
pub fn forward_on(
    isa: Isa,
    obstacle: &PlaneBeads,
    forces: &[f64],
    viscosity: f64,
    work: &mut PlanarWork,
) {
    simd::assert_supported(isa);
    let (no, nf) = (obstacle.n(), work.fiber.n());
    work.f.resize(no * nf, 0.0);
    work.gg.resize(no * nf, 0.0);
    work.vx.clear();
    work.vx.resize(no, 0.0);
    work.vy.clear();
    work.vy.resize(no, 0.0);
    if no == 0 || nf == 0 {
        return;
    }
    work.set_forces(forces);
    let (fiber, fx, fy) = (&work.fiber, &work.fx, &work.fy);
    let paired = obstacle.pair_range_fits(fiber);
    let tile = |(k, (((cf, cg), vx), vy)): (usize, TileChunks<'_>)| {
        let j0 = k * TILE;
        let len = vx.len();
        let input = ForwardIn {
            t: Tile {
                x: &obstacle.x[j0..j0 + len],
                y: &obstacle.y[j0..j0 + len],
                a: &obstacle.a[j0..j0 + len],
                a2: &obstacle.a2[j0..j0 + len],
            },
            fiber,
            fx,
            fy,
            viscosity,
            paired,
        };
        run_forward_tile(isa, &input, &mut ForwardOut { cf, cg, vx, vy });
    };
    let chunks = work
        .f
        .chunks_mut(TILE * nf)
        .zip(work.gg.chunks_mut(TILE * nf))
        .zip(work.vx.chunks_mut(TILE))
        .zip(work.vy.chunks_mut(TILE));
    if no * nf < PARALLEL_PAIRS {
        chunks.enumerate().for_each(tile);
    } else {
        work.f
            .par_chunks_mut(TILE * nf)
            .zip(work.gg.par_chunks_mut(TILE * nf))
            .zip(work.vx.par_chunks_mut(TILE))
            .zip(work.vy.par_chunks_mut(TILE))
            .enumerate()
            .for_each(tile);
    }
}

/// `u_F −= M_FO w_O` over the `xy` components, with `w_O` in `work`'s obstacle vectors and the
/// pair coefficients of the last [`forward`] (same obstacle, same fiber beads). `u` is flat
/// 3N_F (its `z` components are left alone).
pub fn backward(obstacle: &PlaneBeads, work: &PlanarWork, u: &mut [f64]) {
    backward_on(simd::active(), obstacle, work, u);
}

/// [`backward`] with the kernels of `isa` (panics if this CPU cannot run them).
pub fn backward_on(isa: Isa, obstacle: &PlaneBeads, work: &PlanarWork, u: &mut [f64]) {
    simd::assert_supported(isa);
    let (no, nf) = (obstacle.n(), work.fiber.n());
    if no == 0 || nf == 0 {
        return;
    }
    let row = |i: usize| -> [f64; 2] {
        match isa {
            // SAFETY: the CPU supports the enabled features (`isa` is supported).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => unsafe { avx2::backward_fiber_row(obstacle, work, i) },
            _ => {
                let mut acc = [0.0; 2];
                for k in 0..no.div_ceil(TILE) {
                    let t = BackTile::new(obstacle, work, k, i);
                    acc = backward_row(&t, work.fiber.x[i], work.fiber.y[i], 0, acc);
                }
                acc
            }
        }
    };
    if no * nf < PARALLEL_PAIRS {
        for (i, ui) in u.chunks_exact_mut(3).enumerate() {
            let s = row(i);
            ui[0] -= s[0];
            ui[1] -= s[1];
        }
    } else {
        u.par_chunks_exact_mut(3).enumerate().for_each(|(i, ui)| {
            let s = row(i);
            ui[0] -= s[0];
            ui[1] -= s[1];
        });
    }
}

/// The dense in-plane mobility block between `targets` (rows) and the beads in `work.fiber`
/// (columns), column-major with leading dimension `ld` (at least `2 × targets.n()`): entry
/// `(2j + a, 2i + b)` is `f δ_ab + (g/r²) d_a d_b` of the pair (target `j`, bead `i`), the
/// coefficients of [`forward`] (exact in every regime; a bead paired with itself, at `r = 0`,
/// has `f = 1/(6πη a)`, `g = 0`). The same block as [`crate::rpy::fill_block`]'s `xy`
/// components, to rounding; `work`'s obstacle vectors are overwritten. `viscosity` is `η`.
pub fn fill_block(
    targets: &PlaneBeads,
    viscosity: f64,
    work: &mut PlanarWork,
    out: &mut [f64],
    ld: usize,
) {
    let (no, nf) = (targets.n(), work.fiber.n());
    assert!(
        ld >= 2 * no && out.len() >= ld * 2 * nf,
        "fill_block: output too small"
    );
    forward(targets, &vec![0.0; 3 * nf], viscosity, work);
    for (k, j0) in (0..no).step_by(TILE).enumerate() {
        let len = TILE.min(no - j0);
        for i in 0..nf {
            let base = k * TILE * nf + i * len;
            let (xi, yi) = (work.fiber.x[i], work.fiber.y[i]);
            let (c0, rest) = out[2 * i * ld..].split_at_mut(ld);
            let c1 = &mut rest[..ld];
            for l in 0..len {
                let j = j0 + l;
                let (f, gg) = (work.f[base + l], work.gg[base + l]);
                let (dx, dy) = (targets.x[j] - xi, targets.y[j] - yi);
                let gxy = gg * dx * dy;
                c0[2 * j] = f + gg * dx * dx;
                c0[2 * j + 1] = gxy;
                c1[2 * j] = gxy;
                c1[2 * j + 1] = f + gg * dy * dy;
            }
        }
    }
}

/// The multipliers `w_O` (x and y components) of `work` after the solve, minus `λ∞`'s (flat
/// 3N_O) when there is a flow.
pub fn subtract_multipliers(work: &mut PlanarWork, lambda_inf: &[f64]) {
    for (k, l) in lambda_inf.chunks_exact(3).enumerate() {
        work.vx[k] -= l[0];
        work.vy[k] -= l[1];
    }
}

/// One tile's coefficients `(f, g/r²)` and velocities `(v_x, v_y)`, as zipped chunks.
type TileChunks<'a> = (
    ((&'a mut [f64], &'a mut [f64]), &'a mut [f64]),
    &'a mut [f64],
);

/// Largest number of pairs of [`sym_matvec`] (it runs on the calling thread; larger sets take
/// the parallel 3D kernel, `rpy::sym_matvec_soa`).
pub const SYM_MAX_PAIRS: usize = PARALLEL_PAIRS;

/// `u = M F` over the `xy` components for the beads in the plane `work.fiber` (the self terms
/// included): the fiber–fiber product of a planar system. `forces` and `u` are flat 3N; `u`'s `z` components
/// are set to 0 (in-plane forces give in-plane velocities). Each unordered pair is evaluated
/// once and applied to both beads, in a fixed order. For sets of at most [`SYM_MAX_PAIRS`]
/// pairs.
pub fn sym_matvec(work: &mut PlanarWork, forces: &[f64], viscosity: f64, u: &mut [f64]) {
    sym_matvec_on(simd::active(), work, forces, viscosity, u);
}

/// [`sym_matvec`] with the kernels of `isa` (panics if this CPU cannot run them).
pub fn sym_matvec_on(
    isa: Isa,
    work: &mut PlanarWork,
    forces: &[f64],
    viscosity: f64,
    u: &mut [f64],
) {
    simd::assert_supported(isa);
    let n = work.fiber.n();
    work.set_forces(forces);
    for v in [&mut work.ux, &mut work.uy] {
        v.clear();
        v.resize(n, 0.0);
    }
    let (beads, fx, fy) = (&work.fiber, &work.fx, &work.fy);
    let (ux, uy) = (&mut work.ux, &mut work.uy);
    match isa {
        // SAFETY: the CPU supports the enabled features (`isa` is supported).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::sym_pairs(beads, fx, fy, viscosity, ux, uy) },
        _ => sym_pairs(beads, fx, fy, viscosity, 0, ux, uy),
    }
    for (i, ui) in u.chunks_exact_mut(3).enumerate() {
        let mu = crate::rpy::self_mobility(beads.a[i], viscosity);
        ui[0] = mu * fx[i] + ux[i];
        ui[1] = mu * fy[i] + uy[i];
        ui[2] = 0.0;
    }
}

/// The pairs `(i, j)`, `j > i`, of rows `i ≥ i0` of [`sym_matvec`] into `(u_x, u_y)`, exact in
/// every regime (the portable kernel, and the AVX2 kernel's remainder).
#[allow(clippy::too_many_arguments)]
fn sym_pairs(
    b: &PlaneBeads,
    fx: &[f64],
    fy: &[f64],
    viscosity: f64,
    i0: usize,
    ux: &mut [f64],
    uy: &mut [f64],
) {
    for i in i0..b.n() {
        for j in i + 1..b.n() {
            sym_pair(b, fx, fy, viscosity, i, j, ux, uy);
        }
    }
}

/// One unordered pair of [`sym_matvec`], exact.
#[allow(clippy::too_many_arguments)]
#[inline]
fn sym_pair(
    b: &PlaneBeads,
    fx: &[f64],
    fy: &[f64],
    viscosity: f64,
    i: usize,
    j: usize,
    ux: &mut [f64],
    uy: &mut [f64],
) {
    let (dx, dy) = (b.x[j] - b.x[i], b.y[j] - b.y[i]);
    let (f, gg) = pair_coefficients(dx, dy, b.a[i], b.a[j], viscosity);
    let dfj = dx * fx[j] + dy * fy[j];
    ux[i] += f * fx[j] + gg * dfj * dx;
    uy[i] += f * fy[j] + gg * dfj * dy;
    let dfi = dx * fx[i] + dy * fy[i];
    ux[j] += f * fx[i] + gg * dfi * dx;
    uy[j] += f * fy[i] + gg * dfi * dy;
}

/// One tile of obstacle beads (read-only parts).
struct Tile<'a> {
    x: &'a [f64],
    y: &'a [f64],
    a: &'a [f64],
    a2: &'a [f64],
}

/// The inputs of one tile of [`forward`]: the tile's obstacle beads, the fiber beads and
/// their forces' components, the viscosity.
struct ForwardIn<'a> {
    t: Tile<'a>,
    fiber: &'a PlaneBeads,
    fx: &'a [f64],
    fy: &'a [f64],
    viscosity: f64,
    /// Whether every pair's `r²` lies in the range of the AVX2 kernel's paired inversion
    /// ([`PlaneBeads::pair_range_fits`]).
    paired: bool,
}

/// The outputs of one tile of [`forward`]: the pair coefficients `f`, `g/r²` (row `i` of the
/// fiber beads at `i·len`, `len` the tile's length) and the obstacle beads' velocities.
struct ForwardOut<'a> {
    cf: &'a mut [f64],
    cg: &'a mut [f64],
    vx: &'a mut [f64],
    vy: &'a mut [f64],
}

impl ForwardIn<'_> {
    /// The exact pair (obstacle bead `j` of the tile, fiber bead `i`), any regime: its
    /// coefficients into `out` and its share of obstacle bead `j`'s velocity.
    #[inline]
    fn exact_pair(&self, i: usize, j: usize, out: &mut ForwardOut<'_>) {
        let (t, len) = (&self.t, out.vx.len());
        let (dx, dy) = (t.x[j] - self.fiber.x[i], t.y[j] - self.fiber.y[i]);
        let (f, gg) = pair_coefficients(dx, dy, t.a[j], self.fiber.a[i], self.viscosity);
        let (fx, fy) = (self.fx[i], self.fy[i]);
        let df = dx * fx + dy * fy;
        out.vx[j] += f * fx + gg * df * dx;
        out.vy[j] += f * fy + gg * df * dy;
        out.cf[i * len + j] = f;
        out.cg[i * len + j] = gg;
    }

    /// Whether the pair (obstacle bead `j`, fiber bead `i`) is near, `r ≤ a_i + a_j`, with `r²`
    /// rounded as the AVX2 kernel's (`fma(d_x, d_x, d_y²)`), so that the two agree on every
    /// pair they mask out.
    #[inline]
    fn is_near(&self, i: usize, j: usize) -> bool {
        let (dx, dy) = (self.t.x[j] - self.fiber.x[i], self.t.y[j] - self.fiber.y[i]);
        let s = self.t.a[j] + self.fiber.a[i];
        dx.mul_add(dx, dy * dy) <= s * s
    }
}

/// One tile of the transposed product for one fiber bead.
struct BackTile<'a> {
    x: &'a [f64],
    y: &'a [f64],
    wx: &'a [f64],
    wy: &'a [f64],
    f: &'a [f64],
    gg: &'a [f64],
}

impl<'a> BackTile<'a> {
    /// Tile `k` of the obstacle beads for fiber bead `i`, from the multipliers in `work` and
    /// the coefficients of its last [`forward`].
    fn new(obstacle: &'a PlaneBeads, work: &'a PlanarWork, k: usize, i: usize) -> Self {
        let (no, nf) = (obstacle.n(), work.fiber.n());
        let j0 = k * TILE;
        let len = TILE.min(no - j0);
        let base = k * TILE * nf + i * len;
        BackTile {
            x: &obstacle.x[j0..j0 + len],
            y: &obstacle.y[j0..j0 + len],
            wx: &work.vx[j0..j0 + len],
            wy: &work.vy[j0..j0 + len],
            f: &work.f[base..base + len],
            gg: &work.gg[base..base + len],
        }
    }
}

fn run_forward_tile(isa: Isa, input: &ForwardIn<'_>, out: &mut ForwardOut<'_>) {
    match isa {
        // SAFETY: the CPU supports the enabled features (`isa` is supported).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { avx2::forward_tile(input, out) },
        _ => forward_tile(input, 0, out),
    }
}

/// The exact coefficients `(f, g/r²)` of a pair at separation `(d_x, d_y)` (all regimes).
#[inline]
fn pair_coefficients(dx: f64, dy: f64, ai: f64, aj: f64, viscosity: f64) -> (f64, f64) {
    let r2 = dx * dx + dy * dy;
    let r = r2.sqrt();
    let (f, g) = rpy_coefficients(r, ai, aj, viscosity);
    (f, if g != 0.0 { g / r2 } else { 0.0 })
}

/// One tile of [`forward`] from obstacle bead `j0` of the tile on (the kernels' remainder; 0
/// for the whole tile), exact in every regime.
fn forward_tile(input: &ForwardIn<'_>, j0: usize, out: &mut ForwardOut<'_>) {
    for i in 0..input.fiber.n() {
        for j in j0..out.vx.len() {
            input.exact_pair(i, j, out);
        }
    }
}

/// One tile of [`backward`] for the fiber bead at `(x_i, y_i)`, from obstacle bead `j0` of the
/// tile on, added to `acc`: `Σ_j f w_j + (g/r²)(d·w_j) d` over the tile's obstacle beads.
fn backward_row(t: &BackTile<'_>, xi: f64, yi: f64, j0: usize, acc: [f64; 2]) -> [f64; 2] {
    let mut out = acc;
    for k in j0..t.f.len() {
        let dx = t.x[k] - xi;
        let dy = t.y[k] - yi;
        let dw = dx * t.wx[k] + dy * t.wy[k];
        out[0] += t.f[k] * t.wx[k] + t.gg[k] * dw * dx;
        out[1] += t.f[k] * t.wy[k] + t.gg[k] * dw * dy;
    }
    out
}

/// AVX2 + FMA kernels (x86_64, selected at run time), four pairs per register.
///
/// `1/r²` of the far pairs from a double-precision division and `1/r = √r² · (1/r²)`, each
/// within about an ulp. The square root and the division share one unit; the fiber–obstacle
/// kernel inverts the product of two chunks' `r²` with one division (`1/r²_a = r²_b /
/// (r²_a r²_b)`) where that product stays within double precision's normal range (measured
/// faster; so was this whole plan against a single-precision `1/√r²` estimate refined by a
/// series, used before: docs/integrators.md). Near pairs (`r ≤ a_i + a_j`) are masked out of
/// the vector path and redone exactly.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{backward_row as backward_rest, forward_tile as forward_rest};
    use super::{sym_pair, BackTile, ForwardIn, ForwardOut, PlanarWork, PlaneBeads, Tile, TILE};

    /// `(1/r, 1/r²)` of four positive `r²`.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn inverses(r2: __m256d) -> (__m256d, __m256d) {
        let inv_r2 = _mm256_div_pd(_mm256_set1_pd(1.0), r2);
        (_mm256_mul_pd(_mm256_sqrt_pd(r2), inv_r2), inv_r2)
    }

    /// [`inverses`] of two chunks' `r²` (`a`, `b`) with one division: `1/r²_a = r²_b / (r²_a
    /// r²_b)`. For `r²` within `[1e-150, 1e150]` (the product stays normal).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn inverses_of_two(a: __m256d, b: __m256d) -> [(__m256d, __m256d); 2] {
        let inv_p = _mm256_div_pd(_mm256_set1_pd(1.0), _mm256_mul_pd(a, b));
        let (inv_a2, inv_b2) = (_mm256_mul_pd(inv_p, b), _mm256_mul_pd(inv_p, a));
        [
            (_mm256_mul_pd(_mm256_sqrt_pd(a), inv_a2), inv_a2),
            (_mm256_mul_pd(_mm256_sqrt_pd(b), inv_b2), inv_b2),
        ]
    }

    /// The per-row constants of [`forward_tile`]: fiber bead `i`'s position, radius, squared
    /// radius and force.
    struct ForwardRow {
        xi: __m256d,
        yi: __m256d,
        ai: __m256d,
        ai2: __m256d,
        fx: __m256d,
        fy: __m256d,
    }

    /// Separations `(d_x, d_y)` of obstacle beads `j .. j + 4` from the row's fiber bead, their
    /// `r²` (1 in the near lanes) and the near lanes' mask.
    ///
    /// # Safety
    /// `j + 4` must not exceed the tile's slices.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn separations(t: &Tile<'_>, r: &ForwardRow, j: usize) -> [__m256d; 4] {
        let dx = _mm256_sub_pd(_mm256_loadu_pd(t.x.as_ptr().add(j)), r.xi);
        let dy = _mm256_sub_pd(_mm256_loadu_pd(t.y.as_ptr().add(j)), r.yi);
        let r2 = _mm256_fmadd_pd(dx, dx, _mm256_mul_pd(dy, dy));
        let s = _mm256_add_pd(_mm256_loadu_pd(t.a.as_ptr().add(j)), r.ai);
        let near = _mm256_cmp_pd::<_CMP_LE_OQ>(r2, _mm256_mul_pd(s, s));
        [
            dx,
            dy,
            _mm256_blendv_pd(r2, _mm256_set1_pd(1.0), near),
            near,
        ]
    }

    /// Obstacle beads `j .. j + 4` of one row of [`forward_tile`] from their separations
    /// ([`separations`]) and `(1/r, 1/r²)`: the far pairs' coefficients `(f, g/r²)` (0 in the
    /// near lanes) stored at `row + j`, their velocities added to `(v_x, v_y)`.
    ///
    /// # Safety
    /// `j + 4` must not exceed the tile's slices, `row + j + 4` the coefficients'.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_chunk(
        t: &Tile<'_>,
        r: &ForwardRow,
        (j, row): (usize, usize),
        sep: [__m256d; 4],
        (inv_r, inv_r2): (__m256d, __m256d),
        (pref, out): (__m256d, &mut ForwardOut<'_>),
    ) {
        let [dx, dy, _, near] = sep;
        let (third, one) = (_mm256_set1_pd(1.0 / 3.0), _mm256_set1_pd(1.0));
        let q = _mm256_mul_pd(
            _mm256_add_pd(_mm256_loadu_pd(t.a2.as_ptr().add(j)), r.ai2),
            inv_r2,
        );
        let c = _mm256_mul_pd(pref, inv_r);
        let f = _mm256_andnot_pd(near, _mm256_mul_pd(c, _mm256_fmadd_pd(q, third, one)));
        let gg = _mm256_andnot_pd(
            near,
            _mm256_mul_pd(_mm256_mul_pd(c, _mm256_sub_pd(one, q)), inv_r2),
        );
        let ggdf = _mm256_mul_pd(gg, _mm256_fmadd_pd(dx, r.fx, _mm256_mul_pd(dy, r.fy)));
        let px = out.vx.as_mut_ptr().add(j);
        let py = out.vy.as_mut_ptr().add(j);
        let ux = _mm256_fmadd_pd(f, r.fx, _mm256_mul_pd(ggdf, dx));
        let uy = _mm256_fmadd_pd(f, r.fy, _mm256_mul_pd(ggdf, dy));
        _mm256_storeu_pd(px, _mm256_add_pd(_mm256_loadu_pd(px), ux));
        _mm256_storeu_pd(py, _mm256_add_pd(_mm256_loadu_pd(py), uy));
        _mm256_storeu_pd(out.cf.as_mut_ptr().add(row + j), f);
        _mm256_storeu_pd(out.cg.as_mut_ptr().add(row + j), gg);
    }

    /// [`super::forward_tile`], four obstacle beads at a time (the remainder by the portable
    /// code).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn forward_tile(input: &ForwardIn<'_>, out: &mut ForwardOut<'_>) {
        let (t, fiber) = (&input.t, input.fiber);
        let len = out.vx.len();
        let len4 = len / 4 * 4;
        assert!(t.x.len() >= len && t.y.len() >= len && t.a.len() >= len && t.a2.len() >= len);
        let n = fiber.n();
        assert!(out.vy.len() >= len && out.cf.len() >= n * len && out.cg.len() >= n * len);
        assert!(input.fx.len() >= n && input.fy.len() >= n);
        let pref = _mm256_set1_pd(1.0 / (8.0 * std::f64::consts::PI * input.viscosity));
        for i in 0..n {
            let r = ForwardRow {
                xi: _mm256_set1_pd(fiber.x[i]),
                yi: _mm256_set1_pd(fiber.y[i]),
                ai: _mm256_set1_pd(fiber.a[i]),
                ai2: _mm256_set1_pd(fiber.a2[i]),
                fx: _mm256_set1_pd(input.fx[i]),
                fy: _mm256_set1_pd(input.fy[i]),
            };
            let row = i * len;
            let mut near_any = 0;
            let mut j = 0;
            // Two chunks a pass (one division for both) where their `r²` allow, then the rest.
            while input.paired && j + 8 <= len4 {
                // SAFETY: j + 8 <= len4 <= len, within every slice (asserted above).
                unsafe {
                    let (sa, sb) = (separations(t, &r, j), separations(t, &r, j + 4));
                    near_any |= _mm256_movemask_pd(_mm256_or_pd(sa[3], sb[3]));
                    let [ia, ib] = inverses_of_two(sa[2], sb[2]);
                    forward_chunk(t, &r, (j, row), sa, ia, (pref, out));
                    forward_chunk(t, &r, (j + 4, row), sb, ib, (pref, out));
                }
                j += 8;
            }
            while j < len4 {
                // SAFETY: j + 4 <= len4 <= len, within every slice (asserted above).
                unsafe {
                    let sa = separations(t, &r, j);
                    near_any |= _mm256_movemask_pd(sa[3]);
                    forward_chunk(t, &r, (j, row), sa, inverses(sa[2]), (pref, out));
                }
                j += 4;
            }
            if near_any != 0 {
                for j in (0..len4).filter(|&j| input.is_near(i, j)) {
                    input.exact_pair(i, j, out);
                }
            }
        }
        if len4 < len {
            forward_rest(input, len4, out);
        }
    }

    /// Sum of the four lanes, in a fixed order.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn lanes_sum(v: __m256d) -> f64 {
        let mut a = [0.0; 4];
        // SAFETY: `a` holds four doubles.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        (a[0] + a[1]) + (a[2] + a[3])
    }

    /// Obstacle beads `k .. k + 4` of [`backward_row`] for the fiber bead at `(x_i, y_i)`
    /// (broadcast in `xi`, `yi`), added to the accumulators `ax`, `ay`.
    ///
    /// # Safety
    /// `k + 4` must not exceed any of the tile's slices.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn backward_chunk(
        t: &BackTile<'_>,
        k: usize,
        xi: __m256d,
        yi: __m256d,
        ax: &mut __m256d,
        ay: &mut __m256d,
    ) {
        let dx = _mm256_sub_pd(_mm256_loadu_pd(t.x.as_ptr().add(k)), xi);
        let dy = _mm256_sub_pd(_mm256_loadu_pd(t.y.as_ptr().add(k)), yi);
        let wx = _mm256_loadu_pd(t.wx.as_ptr().add(k));
        let wy = _mm256_loadu_pd(t.wy.as_ptr().add(k));
        let f = _mm256_loadu_pd(t.f.as_ptr().add(k));
        let gdw = _mm256_mul_pd(
            _mm256_loadu_pd(t.gg.as_ptr().add(k)),
            _mm256_fmadd_pd(dx, wx, _mm256_mul_pd(dy, wy)),
        );
        *ax = _mm256_fmadd_pd(gdw, dx, _mm256_fmadd_pd(f, wx, *ax));
        *ay = _mm256_fmadd_pd(gdw, dy, _mm256_fmadd_pd(f, wy, *ay));
    }

    /// The sum of [`super::backward_row`] over every tile for fiber bead `i`: eight obstacle
    /// beads a pass in two pairs of accumulators kept across the tiles, then four, the rest
    /// of a tile by the portable code.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn backward_fiber_row(
        obstacle: &PlaneBeads,
        work: &PlanarWork,
        i: usize,
    ) -> [f64; 2] {
        let (xi, yi) = (work.fiber.x[i], work.fiber.y[i]);
        let (vxi, vyi) = (_mm256_set1_pd(xi), _mm256_set1_pd(yi));
        let mut ax = [_mm256_setzero_pd(); 2];
        let mut ay = [_mm256_setzero_pd(); 2];
        let mut rest = [0.0; 2];
        for k in 0..obstacle.n().div_ceil(TILE) {
            let t = BackTile::new(obstacle, work, k, i);
            // All six slices have the tile's length (BackTile::new).
            let len = t.f.len();
            let len8 = len / 8 * 8;
            let mut j = 0;
            while j < len8 {
                for h in 0..2 {
                    // SAFETY: j + 4h + 4 <= len8 <= len, within every slice.
                    unsafe { backward_chunk(&t, j + 4 * h, vxi, vyi, &mut ax[h], &mut ay[h]) };
                }
                j += 8;
            }
            // Four more where they remain (a tile of 36, the paper-like obstacle's last).
            if j + 4 <= len {
                // SAFETY: j + 4 <= len, within every slice.
                unsafe { backward_chunk(&t, j, vxi, vyi, &mut ax[1], &mut ay[1]) };
                j += 4;
            }
            rest = backward_rest(&t, xi, yi, j, rest);
        }
        [
            lanes_sum(_mm256_add_pd(ax[0], ax[1])) + rest[0],
            lanes_sum(_mm256_add_pd(ay[0], ay[1])) + rest[1],
        ]
    }

    /// The per-row constants of [`sym_pairs`]: bead `i`'s position, radius and squared radius,
    /// `1/(6πη a_i)` and force, and `1/(8πη)`.
    struct SymRow {
        xi: __m256d,
        yi: __m256d,
        ai: __m256d,
        ai2: __m256d,
        ki: __m256d,
        fxi: __m256d,
        fyi: __m256d,
        pref: __m256d,
    }

    /// Four lanes from `p`, or (`MASKED`) the lanes of `valid` and 0 elsewhere.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn load<const MASKED: bool>(p: *const f64, valid: __m256i) -> __m256d {
        if MASKED {
            _mm256_maskload_pd(p, valid)
        } else {
            _mm256_loadu_pd(p)
        }
    }

    /// Columns `j .. j + 4` of row `i` of [`sym_pairs`] (with `MASKED`, only the lanes of
    /// `valid`: the row's last, partial chunk). Adds the row's share to `acc` (x, y) and the
    /// columns' to `(u_x, u_y)`; returns the mask of the lanes to redo exactly.
    ///
    /// # Safety
    /// The lanes loaded (all four, or those of `valid`) must lie within the slices.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn sym_chunk<const MASKED: bool>(
        b: &PlaneBeads,
        fx: &[f64],
        fy: &[f64],
        r: &SymRow,
        j: usize,
        valid: __m256i,
        acc: &mut [__m256d; 2],
        ux: &mut [f64],
        uy: &mut [f64],
    ) -> i32 {
        let (third, one) = (_mm256_set1_pd(1.0 / 3.0), _mm256_set1_pd(1.0));
        let (lo, hi) = (_mm256_set1_pd(1e-30), _mm256_set1_pd(1e30));
        let sixteen = _mm256_set1_pd(16.0);
        let (three, inv32) = (_mm256_set1_pd(3.0), _mm256_set1_pd(1.0 / 32.0));
        let dx = _mm256_sub_pd(load::<MASKED>(b.x.as_ptr().add(j), valid), r.xi);
        let dy = _mm256_sub_pd(load::<MASKED>(b.y.as_ptr().add(j), valid), r.yi);
        let r2 = _mm256_fmadd_pd(dx, dx, _mm256_mul_pd(dy, dy));
        let aj = load::<MASKED>(b.a.as_ptr().add(j), valid);
        let s = _mm256_add_pd(r.ai, aj);
        let delta = _mm256_sub_pd(r.ai, aj);
        let d2 = _mm256_mul_pd(delta, delta);
        let near = _mm256_cmp_pd::<_CMP_LE_OQ>(r2, _mm256_mul_pd(s, s));
        // Regime III, or `r²` where regime II's `r⁻⁵` could leave double precision's range:
        // exact, after the loop.
        let exact = _mm256_or_pd(
            _mm256_cmp_pd::<_CMP_LE_OQ>(r2, d2),
            _mm256_or_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(r2, lo),
                _mm256_cmp_pd::<_CMP_GT_OQ>(r2, hi),
            ),
        );
        // Lanes left out of the vector path: the exact ones, and those past the row's end.
        let (exact, out) = if MASKED {
            let v = _mm256_castsi256_pd(valid);
            let invalid = _mm256_xor_pd(v, _mm256_castsi256_pd(_mm256_set1_epi64x(-1)));
            let exact = _mm256_and_pd(exact, v);
            (exact, _mm256_or_pd(exact, invalid))
        } else {
            (exact, exact)
        };
        let (inv_r, inv_r2) = inverses(_mm256_blendv_pd(r2, one, out));
        // Regime I.
        let q = _mm256_mul_pd(
            _mm256_add_pd(r.ai2, load::<MASKED>(b.a2.as_ptr().add(j), valid)),
            inv_r2,
        );
        let c = _mm256_mul_pd(r.pref, inv_r);
        let f1 = _mm256_mul_pd(c, _mm256_fmadd_pd(q, third, one));
        let g1 = _mm256_mul_pd(_mm256_mul_pd(c, _mm256_sub_pd(one, q)), inv_r2);
        // Regime II (only where a lane is near: along a fiber, the first four columns of a
        // row): K = 1/(6πη a_i a_j), Q = Δ² + 3r², P = Δ² − r², f = K (16 S − Q²/r³)/32,
        // g/r² = 3K P²/(32 r⁵).
        let (f, gg) = if _mm256_movemask_pd(near) == 0 {
            (f1, g1)
        } else {
            let kk = _mm256_mul_pd(
                _mm256_mul_pd(r.ki, load::<MASKED>(b.inv_a.as_ptr().add(j), valid)),
                inv32,
            );
            let inv_r3 = _mm256_mul_pd(inv_r, inv_r2);
            let qq = _mm256_fmadd_pd(three, r2, d2);
            let pp = _mm256_sub_pd(d2, r2);
            let f2 = _mm256_mul_pd(
                kk,
                _mm256_fnmadd_pd(_mm256_mul_pd(qq, qq), inv_r3, _mm256_mul_pd(sixteen, s)),
            );
            let g2 = _mm256_mul_pd(
                _mm256_mul_pd(_mm256_mul_pd(three, kk), _mm256_mul_pd(pp, pp)),
                _mm256_mul_pd(inv_r3, inv_r2),
            );
            (
                _mm256_blendv_pd(f1, f2, near),
                _mm256_blendv_pd(g1, g2, near),
            )
        };
        let f = _mm256_andnot_pd(out, f);
        let gg = _mm256_andnot_pd(out, gg);
        // Target i from the forces on j, and j from the force on i.
        let fxj = load::<MASKED>(fx.as_ptr().add(j), valid);
        let fyj = load::<MASKED>(fy.as_ptr().add(j), valid);
        let dfj = _mm256_mul_pd(gg, _mm256_fmadd_pd(dx, fxj, _mm256_mul_pd(dy, fyj)));
        acc[0] = _mm256_fmadd_pd(dfj, dx, _mm256_fmadd_pd(f, fxj, acc[0]));
        acc[1] = _mm256_fmadd_pd(dfj, dy, _mm256_fmadd_pd(f, fyj, acc[1]));
        let dfi = _mm256_mul_pd(gg, _mm256_fmadd_pd(dx, r.fxi, _mm256_mul_pd(dy, r.fyi)));
        let px = ux.as_mut_ptr().add(j);
        let py = uy.as_mut_ptr().add(j);
        let vx = _mm256_fmadd_pd(dfi, dx, _mm256_mul_pd(f, r.fxi));
        let vy = _mm256_fmadd_pd(dfi, dy, _mm256_mul_pd(f, r.fyi));
        if MASKED {
            _mm256_maskstore_pd(px, valid, _mm256_add_pd(_mm256_maskload_pd(px, valid), vx));
            _mm256_maskstore_pd(py, valid, _mm256_add_pd(_mm256_maskload_pd(py, valid), vy));
        } else {
            _mm256_storeu_pd(px, _mm256_add_pd(_mm256_loadu_pd(px), vx));
            _mm256_storeu_pd(py, _mm256_add_pd(_mm256_loadu_pd(py), vy));
        }
        _mm256_movemask_pd(exact)
    }

    /// [`super::sym_pairs`] for all rows, four columns `j > i` at a time (a row's last,
    /// partial chunk through masked loads and stores): regimes I and II in the vector path
    /// (regime II from the same `1/r`, `1/r²` as regime I and the beads' `1/a`); regime III
    /// (`r ≤ |a_i − a_j|`) and `r²` outside `[1e-30, 1e30]` masked out and redone exactly; the reciprocal velocities of the columns loaded and stored with them.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn sym_pairs(
        b: &PlaneBeads,
        fx: &[f64],
        fy: &[f64],
        viscosity: f64,
        ux: &mut [f64],
        uy: &mut [f64],
    ) {
        let n = b.n();
        assert!(
            b.x.len() == n
                && b.y.len() == n
                && b.a.len() == n
                && b.a2.len() == n
                && b.inv_a.len() == n
                && fx.len() == n
                && fy.len() == n
                && ux.len() == n
                && uy.len() == n
        );
        let pref = _mm256_set1_pd(1.0 / (8.0 * std::f64::consts::PI * viscosity));
        let k6 = 1.0 / (6.0 * std::f64::consts::PI * viscosity);
        let all = _mm256_set1_epi64x(-1);
        for i in 0..n {
            let r = SymRow {
                xi: _mm256_set1_pd(b.x[i]),
                yi: _mm256_set1_pd(b.y[i]),
                ai: _mm256_set1_pd(b.a[i]),
                ai2: _mm256_set1_pd(b.a2[i]),
                ki: _mm256_set1_pd(k6 * b.inv_a[i]),
                fxi: _mm256_set1_pd(fx[i]),
                fyi: _mm256_set1_pd(fy[i]),
                pref,
            };
            let mut acc = [_mm256_setzero_pd(); 2];
            let mut j = i + 1;
            while j < n {
                let left = n - j;
                // SAFETY: j + 4 <= n, or (masked) only the lanes j .. n are touched.
                let exact = unsafe {
                    if left >= 4 {
                        sym_chunk::<false>(b, fx, fy, &r, j, all, &mut acc, ux, uy)
                    } else {
                        let lane = |l: usize| if left > l { -1 } else { 0 };
                        let lanes = _mm256_set_epi64x(lane(3), lane(2), lane(1), lane(0));
                        sym_chunk::<true>(b, fx, fy, &r, j, lanes, &mut acc, ux, uy)
                    }
                };
                if exact != 0 {
                    for l in 0..4 {
                        if exact & (1 << l) != 0 {
                            sym_pair(b, fx, fy, viscosity, i, j + l, ux, uy);
                        }
                    }
                }
                j += 4;
            }
            ux[i] += lanes_sum(acc[0]);
            uy[i] += lanes_sum(acc[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::testing::{assert_close, lcg, regimes, same_on_any_threads};

    /// Entries within `ULPS` ulp of the largest entry of the portable result (see
    /// [`assert_close`]): the AVX2 kernels fuse the products and pair the divisions.
    /// Measured on these sets (AVX2 and AVX-512 against portable): at most about 15 ulp.
    const ULPS: f64 = 32.0;

    /// Beads of [`regimes`] flattened onto the plane `z = 0` (far, overlapping, nested and
    /// coincident pairs in the plane).
    fn plane(n: usize, spread: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let (mut pos, radii) = regimes(n, spread, seed);
        for p in pos.chunks_exact_mut(3) {
            p[2] = 0.0;
        }
        (pos, radii)
    }

    /// The forward product (obstacle velocities and the recorded coefficients), the backward
    /// one and the fiber–fiber product of every version this CPU runs agree with the portable
    /// versions, and give the same bits on 1, 2 and 4 threads (sizes above the parallel
    /// threshold included).
    #[test]
    fn all_kernels_agree_with_the_portable_one() {
        let mut st = 11u64;
        for &(no, nf) in &[
            (1usize, 1usize),
            (3, 5),
            (9, 13),
            (64, 31),
            (257, 77),
            (1500, 150),
        ] {
            for spread in [0.4, 1.5, 6.0] {
                let (opos, orad) = plane(no, spread, 3 * no as u64 + 1);
                let (mut fpos, frad) = plane(nf, spread, 5 * nf as u64 + 2);
                // Fiber beads among the obstacle beads: overlapping and nested cross pairs.
                for (k, p) in fpos.chunks_exact_mut(3).enumerate().step_by(3) {
                    let o = 3 * (k % no);
                    p[0] = opos[o] + 0.01 * k as f64;
                    p[1] = opos[o + 1];
                }
                let forces: Vec<f64> = (0..3 * nf).map(|_| lcg(&mut st) - 0.5).collect();
                let lambda: Vec<f64> = (0..2 * no).map(|_| lcg(&mut st) - 0.5).collect();
                let obstacle = PlaneBeads::new(&opos, &orad);
                let run = |isa: Isa| {
                    same_on_any_threads(&format!("{isa} no={no} nf={nf}"), || {
                        let mut work = PlanarWork::default();
                        work.fiber.set(&fpos, &frad);
                        forward_on(isa, &obstacle, &forces, 0.8, &mut work);
                        let mut out = work.vx.clone();
                        out.extend(&work.vy);
                        out.extend(&work.f);
                        out.extend(&work.gg);
                        work.vx.copy_from_slice(&lambda[..no]);
                        work.vy.copy_from_slice(&lambda[no..]);
                        let mut u = vec![0.0; 3 * nf];
                        backward_on(isa, &obstacle, &work, &mut u);
                        out.extend(&u);
                        sym_matvec_on(isa, &mut work, &forces, 0.8, &mut u);
                        out.extend(&u);
                        out
                    })
                };
                let reference = run(Isa::Portable);
                let parts = [2 * no, 2 * no * nf, 3 * nf, 3 * nf];
                let names = [
                    "forward velocities",
                    "coefficients",
                    "backward",
                    "fiber–fiber",
                ];
                for isa in Isa::available() {
                    let got = run(isa);
                    let mut o = 0;
                    for (len, name) in parts.iter().zip(names) {
                        let what = format!("{isa} {name} no={no} nf={nf} spread={spread}");
                        let (a, b) = (&got[o..o + len], &reference[o..o + len]);
                        if name == "coefficients" {
                            // f and g/r² separately (different scales).
                            let h = len / 2;
                            assert_close(&what, &a[..h], &b[..h], ULPS);
                            assert_close(&what, &a[h..], &b[h..], ULPS);
                        } else {
                            assert_close(&what, a, b, ULPS);
                        }
                        o += len;
                    }
                }
            }
        }
    }
}
