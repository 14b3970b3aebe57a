//! Rotne–Prager–Yamakawa mobility for spheres of unequal radii (SPEC §1).
//!
//! Each 3×3 block is `M_ij = f(r) I + g(r) r̂ r̂` with `r = r_i − r_j`, following Zuk et al. 2014 and
//! Wajnryb et al. 2013, in three regimes:
//!
//! * (I) `r > a_i + a_j`: `f = (1 + (a_i²+a_j²)/(3r²)) / (8πηr)`, `g = (1 − (a_i²+a_j²)/r²) / (8πηr)`;
//! * (II) `|a_i − a_j| < r ≤ a_i + a_j`:
//!   `f = [16r³(a_i+a_j) − ((a_i−a_j)² + 3r²)²] / (32 r³ · 6πη a_i a_j)`,
//!   `g = 3((a_i−a_j)² − r²)² / (32 r³ · 6πη a_i a_j)`;
//! * (III) `r ≤ |a_i − a_j|`: `f = 1/(6πη a_>)`, `g = 0`;
//!
//! and the self term `f = 1/(6πη a_i)`, `g = 0`. The mobility matrix is symmetric positive
//! (semi-)definite for every configuration (definite unless two equal spheres coincide exactly).
//!
//! Positions, forces and velocities are flat row-major `[x0, y0, z0, x1, …]` slices.
//!
//! The matrix-free products never form the matrix. The symmetric product [`rpy_matvec`] evaluates
//! each unordered pair once and applies it to both beads; work is split into row tiles whose size
//! depends only on `N`, and the partial results are summed in tile order, so the result is
//! bit-identical whatever the number of rayon threads.
//!
//! On x86_64 CPUs with AVX-512F (detected at run time) the products use explicit AVX-512
//! kernels (module `avx512`): `1/r` from `vrsqrt14pd` plus a third-order correction, near pairs
//! (`r ≤ a_i + a_j` and the self pair) masked out of the vector path and evaluated exactly by the
//! scalar code, 8 target rows per register block and L1-sized column blocks. Elsewhere a portable
//! kernel (compiled for AVX2+FMA when available) computes the same thing. Both agree with the
//! dense matrix to ~1e-15 relative.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::error::{check_finite, check_positive, check_positive_scalar, FiberError, Result};
use crate::simd::{self, multiversion, Isa};

/// Viscosity `η` of the functions' Python defaults and of a scene's configuration: the
/// unit of a `Case` (`T = L η / W`).
pub const DEFAULT_VISCOSITY: f64 = 1.0;

/// Lanes of the far-field kernel (one AVX-512 register of f64).
const LANES: usize = 8;
/// Below this many pair interactions a product runs on the calling thread.
const PARALLEL_PAIRS: usize = 200_000;
/// Columns processed per cache block of the symmetric product (portable kernel).
const COL_BLOCK: usize = 2048;

/// Scalar coefficients `(f, g)` of the RPY block for two distinct beads at distance `r`
/// (all three regimes, SPEC §1.1). Units: 1/(viscosity × length).
#[inline]
pub fn rpy_coefficients(r: f64, ai: f64, aj: f64, viscosity: f64) -> (f64, f64) {
    let sum = ai + aj;
    let diff = ai - aj;
    if r > sum {
        let c = 1.0 / (8.0 * PI * viscosity * r);
        let (xi, xj) = (ai / r, aj / r);
        let s = xi * xi + xj * xj;
        (c * (1.0 + s / 3.0), c * (1.0 - s))
    } else if r > diff.abs() {
        // In units of a_>, and with r³ divided out (`q/r`, `p/r` stay O(r) since |a_i − a_j| < r),
        // so that neither huge nor vanishing lengths overflow or underflow to 0/0.
        let scale = ai.max(aj);
        let (r, ai, aj) = (r / scale, ai / scale, aj / scale);
        let (sum, diff) = (ai + aj, ai - aj);
        let c = 1.0 / (6.0 * PI * viscosity * ai * aj * 32.0 * scale);
        let q_r = diff * diff / r + 3.0 * r;
        let p_r = diff * diff / r - r;
        (c * (16.0 * sum - q_r * q_r / r), c * 3.0 * p_r * p_r / r)
    } else {
        (1.0 / (6.0 * PI * viscosity * ai.max(aj)), 0.0)
    }
}

/// Radial derivatives `(f', g')` of the coefficients of [`rpy_coefficients`] with respect to
/// `r`, in the regime that holds at `r` (SPEC §1.1; units 1/(viscosity × length²)):
///
/// * (I) `f' = −c (1/r² + S/r⁴)`, `g' = −c (1/r² − 3S/r⁴)` with `c = 1/(8πη)`, `S = a_i² + a_j²`;
/// * (II) `f' = −3K q (r² − Δ²) / (32 r⁴)`, `g' = −3K p (r² + 3Δ²) / (32 r⁴)` with
///   `K = 1/(6πη a_i a_j)`, `Δ = a_i − a_j`, `q = Δ² + 3r²`, `p = Δ² − r²`;
/// * (III) `f' = g' = 0`.
///
/// `f` is `C¹` at `r = a_i + a_j` and only `C⁰` at `r = |a_i − a_j|`, where this returns the
/// derivative of regime III (the closed side of its condition).
#[inline]
pub fn rpy_coefficient_derivatives(r: f64, ai: f64, aj: f64, viscosity: f64) -> (f64, f64) {
    let sum = ai + aj;
    let diff = ai - aj;
    if r > sum {
        let c = 1.0 / (8.0 * PI * viscosity * r * r);
        let (xi, xj) = (ai / r, aj / r);
        let s = xi * xi + xj * xj;
        (-c * (1.0 + s), -c * (1.0 - 3.0 * s))
    } else if r > diff.abs() {
        // Scaled by a_> as in `rpy_coefficients`: the ratios below are dimensionless.
        let scale = ai.max(aj);
        let (r, ai, aj) = (r / scale, ai / scale, aj / scale);
        let d2 = (ai - aj) * (ai - aj);
        let r2 = r * r;
        let c = 3.0 / (6.0 * PI * viscosity * ai * aj * 32.0 * scale * scale * r2 * r2);
        let (q, p) = (d2 + 3.0 * r2, d2 - r2);
        (-c * q * (r2 - d2), -c * p * (r2 + 3.0 * d2))
    } else {
        (0.0, 0.0)
    }
}

/// The 3×3 block `M_ij` for two distinct beads (`r_i`, `r_j` positions).
pub fn rpy_block(ri: &[f64; 3], rj: &[f64; 3], ai: f64, aj: f64, viscosity: f64) -> Matrix3<f64> {
    let d = Vector3::new(ri[0] - rj[0], ri[1] - rj[1], ri[2] - rj[2]);
    let r = d.norm();
    let (f, g) = rpy_coefficients(r, ai, aj, viscosity);
    let mut m = Matrix3::identity() * f;
    if g != 0.0 {
        let e = d / r;
        m += e * e.transpose() * g;
    }
    m
}

/// Self mobility `1/(6πηa)` of a bead of radius `a`.
#[inline]
pub fn self_mobility(a: f64, viscosity: f64) -> f64 {
    1.0 / (6.0 * PI * viscosity * a)
}

/// Validates a bead set: `positions` of length 3N, `radii` of length N, finite, radii > 0.
pub fn check_beads(
    positions_name: &str,
    positions: &[f64],
    radii_name: &str,
    radii: &[f64],
) -> Result<()> {
    if positions.len() != 3 * radii.len() {
        return Err(FiberError::invalid(
            positions_name,
            format!(
                "has {} coordinates but {radii_name} has {} entries; expected shape ({}, 3)",
                positions.len(),
                radii.len(),
                radii.len()
            ),
        ));
    }
    check_finite(positions_name, positions)?;
    check_positive(radii_name, radii)
}

/// A zeroed `dim x dim` buffer for a dense matrix, refused before allocating when it would not
/// fit in memory ([`crate::error::check_memory`]; `what` names it in the error).
pub(crate) fn dense_buffer(what: &str, dim: usize) -> Result<Vec<f64>> {
    dense_buffer_rect(what, dim, dim)
}

/// A zeroed `rows × cols` buffer for `what`, refused (naming `what`) beyond the memory check.
pub(crate) fn dense_buffer_rect(what: &str, rows: usize, cols: usize) -> Result<Vec<f64>> {
    let bytes = rows
        .checked_mul(cols)
        .and_then(|v| v.checked_mul(8))
        .unwrap_or(usize::MAX);
    crate::error::check_memory(what, bytes as u64)?;
    Ok(vec![0.0; rows * cols])
}

/// Dense mobility matrix, row-major `(3N)×(3N)`, rows in parallel.
pub fn rpy_matrix(positions: &[f64], radii: &[f64], viscosity: f64) -> Result<Vec<f64>> {
    check_beads("positions", positions, "radii", radii)?;
    check_positive_scalar("viscosity", viscosity)?;
    let n = radii.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let dim = 3 * n;
    let mut out = dense_buffer("dense RPY matrix", dim)?;
    out.par_chunks_mut(3 * dim)
        .enumerate()
        .for_each(|(i, rows)| {
            let ri = bead(positions, i);
            for j in 0..n {
                let m = if i == j {
                    Matrix3::identity() * self_mobility(radii[i], viscosity)
                } else {
                    rpy_block(&ri, &bead(positions, j), radii[i], radii[j], viscosity)
                };
                for a in 0..3 {
                    for b in 0..3 {
                        rows[a * dim + 3 * j + b] = m[(a, b)];
                    }
                }
            }
        });
    Ok(out)
}

#[inline]
pub(crate) fn bead(flat: &[f64], i: usize) -> [f64; 3] {
    [flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]]
}

/// Structure-of-arrays copy of a bead set and the forces on it, padded to a multiple of
/// `LANES` (8) with far-away, force-free dummy beads.
#[derive(Clone, Debug, Default)]
pub struct BeadSoa {
    /// Number of real beads (the arrays are padded beyond it).
    pub n: usize,
    /// Centre x coordinates.
    pub x: Vec<f64>,
    /// Centre y coordinates.
    pub y: Vec<f64>,
    /// Centre z coordinates.
    pub z: Vec<f64>,
    /// Radii `a`.
    pub a: Vec<f64>,
    /// Squared radii `a²`.
    pub a2: Vec<f64>,
    /// Force x components.
    pub fx: Vec<f64>,
    /// Force y components.
    pub fy: Vec<f64>,
    /// Force z components.
    pub fz: Vec<f64>,
}

impl BeadSoa {
    /// Fills from flat positions and radii (forces zero). Reuses the allocations.
    pub fn set_positions(&mut self, positions: &[f64], radii: &[f64]) {
        let n = radii.len();
        let padded = n.div_ceil(LANES) * LANES;
        self.n = n;
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.z,
            &mut self.a,
            &mut self.a2,
        ] {
            v.clear();
            v.resize(padded, 0.0);
        }
        for v in [&mut self.fx, &mut self.fy, &mut self.fz] {
            v.clear();
            v.resize(padded, 0.0);
        }
        for i in 0..n {
            self.x[i] = positions[3 * i];
            self.y[i] = positions[3 * i + 1];
            self.z[i] = positions[3 * i + 2];
            self.a[i] = radii[i];
            self.a2[i] = radii[i] * radii[i];
        }
        // Dummy beads: tiny, force-free, and far from everything. Their contributions are
        // exactly zero (zero force; never evaluated by the exact near-pair path). The distance
        // 1e30 keeps every intermediate of the far-field kernel normal: ~1e100 made `g/r²`
        // subnormal, and each subnormal result costs a microcode assist (~100 cycles).
        for i in n..padded {
            self.x[i] = 1e30 * (1.0 + i as f64);
            self.a[i] = 1e-300;
            self.a2[i] = 0.0;
        }
    }

    /// Sets the forces from a flat slice of length 3n.
    pub fn set_forces(&mut self, forces: &[f64]) {
        for i in 0..self.n {
            self.fx[i] = forces[3 * i];
            self.fy[i] = forces[3 * i + 1];
            self.fz[i] = forces[3 * i + 2];
        }
    }

    /// Bead set with positions, radii and forces.
    pub fn new(positions: &[f64], radii: &[f64], forces: &[f64]) -> Self {
        let mut s = BeadSoa::default();
        s.set_positions(positions, radii);
        s.set_forces(forces);
        s
    }
}

/// One target bead against a run of source beads `[j0, j1)` (a multiple of LANES long, except
/// possibly at the end of the padded array). Returns the velocity of the target. When `recip` is
/// given, also accumulates the reciprocal velocities of the sources (forces `fi` on the target) into
/// `ux, uy, uz` (indexed from `j0`). `skip` is a source index to ignore (the target itself).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_kernel(
    xi: [f64; 3],
    fi: [f64; 3],
    ai: f64,
    src: &BeadSoa,
    j0: usize,
    j1: usize,
    skip: usize,
    viscosity: f64,
    mut recip: Option<Recip<'_, '_, '_>>,
) -> [f64; 3] {
    let pref = 1.0 / (8.0 * PI * viscosity);
    let ai2 = ai * ai;
    let mut acc = [[0.0f64; LANES]; 3];
    let mut tail = [0.0f64; 3];
    // Exact contribution of source jj (near pairs, and the remainder of an unpadded range).
    let mut exact = |jj: usize, recip: &mut Option<Recip<'_, '_, '_>>| {
        let r = recip.as_mut().map(|r| (jj - j0, r));
        let u = pair_exact(xi, fi, ai, src, jj, skip, viscosity, r);
        tail[0] += u[0];
        tail[1] += u[1];
        tail[2] += u[2];
    };
    let mut j = j0;
    while j < j1 {
        if j1 - j < LANES {
            // Remainder (only in unpadded subranges): scalar exact path.
            for jj in j..j1 {
                exact(jj, &mut recip);
            }
            break;
        }
        let xs = &src.x[j..j + LANES];
        let ys = &src.y[j..j + LANES];
        let zs = &src.z[j..j + LANES];
        let asr = &src.a[j..j + LANES];
        let a2s = &src.a2[j..j + LANES];
        let fxs = &src.fx[j..j + LANES];
        let fys = &src.fy[j..j + LANES];
        let fzs = &src.fz[j..j + LANES];
        let mut near = [false; LANES];
        let mut any_near = false;
        let mut rx = [0.0; LANES];
        let mut ry = [0.0; LANES];
        let mut rz = [0.0; LANES];
        // The lane loop stays in this function: moved into a helper (returning the reciprocal
        // lanes), LLVM stopped vectorizing the AVX2 rectangular product (3x slower) or the
        // portable one (1.4x), depending on the variant.
        for l in 0..LANES {
            let dx = xi[0] - xs[l];
            let dy = xi[1] - ys[l];
            let dz = xi[2] - zs[l];
            let (is_near, f, gg) = far_coefficients([dx, dy, dz], ai + asr[l], ai2 + a2s[l], pref);
            near[l] = is_near;
            any_near |= is_near;
            let dfj = dx * fxs[l] + dy * fys[l] + dz * fzs[l];
            acc[0][l] += f * fxs[l] + gg * dfj * dx;
            acc[1][l] += f * fys[l] + gg * dfj * dy;
            acc[2][l] += f * fzs[l] + gg * dfj * dz;
            let dfi = dx * fi[0] + dy * fi[1] + dz * fi[2];
            rx[l] = f * fi[0] + gg * dfi * dx;
            ry[l] = f * fi[1] + gg * dfi * dy;
            rz[l] = f * fi[2] + gg * dfi * dz;
        }
        if let Some((ux, uy, uz)) = recip.as_mut() {
            let o = j - j0;
            for l in 0..LANES {
                ux[o + l] += rx[l];
                uy[o + l] += ry[l];
                uz[o + l] += rz[l];
            }
        }
        if any_near {
            for (l, &is_near) in near.iter().enumerate() {
                if is_near {
                    exact(j + l, &mut recip);
                }
            }
        }
        j += LANES;
    }
    let mut out = tail;
    for c in 0..3 {
        out[c] += acc[c].iter().sum::<f64>();
    }
    out
}

/// Far-field (regime I) coefficients `(near, f, g/r²)` of a pair at separation `d` with
/// `s = a_i + a_j`, `a2 = a_i² + a_j²` and `pref = 1/(8πη)`: `f = c (1 + q/3)`,
/// `g/r² = c (1 − q)/r²`, `c = pref/r`, `q = a2/r²`; both zero for a near pair (`r ≤ s`),
/// which the exact [`pair_exact`] takes.
#[inline(always)]
fn far_coefficients(d: [f64; 3], s: f64, a2: f64, pref: f64) -> (bool, f64, f64) {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let is_near = r2 <= s * s;
    let inv_r = 1.0 / r2.sqrt();
    let inv_r2 = inv_r * inv_r;
    let q = a2 * inv_r2;
    let c = pref * inv_r;
    let f = if is_near {
        0.0
    } else {
        c * (1.0 + q * (1.0 / 3.0))
    };
    let gg = if is_near { 0.0 } else { c * (1.0 - q) * inv_r2 };
    (is_near, f, gg)
}

/// Reciprocal-velocity arrays `(u_x, u_y, u_z)` of the sources of a symmetric product.
type Recip<'x, 'y, 'z> = (&'x mut [f64], &'y mut [f64], &'z mut [f64]);

/// Exact contribution of source `j` to target `i` (any regime); reciprocal part into `recip`.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn pair_exact(
    xi: [f64; 3],
    fi: [f64; 3],
    ai: f64,
    src: &BeadSoa,
    j: usize,
    skip: usize,
    viscosity: f64,
    recip: Option<(usize, &mut Recip<'_, '_, '_>)>,
) -> [f64; 3] {
    if j == skip || j >= src.n {
        return [0.0; 3];
    }
    let d = [xi[0] - src.x[j], xi[1] - src.y[j], xi[2] - src.z[j]];
    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let (f, g) = rpy_coefficients(r, ai, src.a[j], viscosity);
    let gg = if g != 0.0 { g / r / r } else { 0.0 };
    let fj = [src.fx[j], src.fy[j], src.fz[j]];
    let dfj = d[0] * fj[0] + d[1] * fj[1] + d[2] * fj[2];
    if let Some((o, (ux, uy, uz))) = recip {
        let dfi = d[0] * fi[0] + d[1] * fi[1] + d[2] * fi[2];
        ux[o] += f * fi[0] + gg * dfi * d[0];
        uy[o] += f * fi[1] + gg * dfi * d[1];
        uz[o] += f * fi[2] + gg * dfi * d[2];
    }
    [
        f * fj[0] + gg * dfj * d[0],
        f * fj[1] + gg * dfj * d[1],
        f * fj[2] + gg * dfj * d[2],
    ]
}

/// Rows per tile of the symmetric product: a function of `n` only (determinism). A multiple of
/// 32, so tiles start on a lane boundary and split evenly into register blocks.
fn sym_tile_rows(n: usize) -> usize {
    (n / 32).clamp(64, 1024).div_ceil(32) * 32
}

multiversion! {
    /// Portable version of one row tile `[i0, i1)` of the symmetric product: pairs (i, j) with i
    /// in the tile and j > i. `bx, by, bz` receive velocities of beads `base..padded`
    /// (index `j − base`), `base ≤ i0`.
    #[allow(clippy::too_many_arguments)]
    fn sym_tile / sym_tile_avx2(src: &BeadSoa, i0: usize, i1: usize, viscosity: f64, base: usize, bx: &mut [f64], by: &mut [f64], bz: &mut [f64]) -> () {
        let padded = src.x.len();
        // Diagonal band: for each i, columns i+1 .. aligned start of the column blocks.
        let band_end = (i1.div_ceil(LANES) * LANES).min(padded);
        for i in i0..i1 {
            let xi = [src.x[i], src.y[i], src.z[i]];
            let fi = [src.fx[i], src.fy[i], src.fz[i]];
            let ai = src.a[i];
            let lo = i + 1;
            if lo < band_end {
                let o = lo - base;
                let u = row_kernel(xi, fi, ai, src, lo, band_end, i, viscosity,
                    Some((&mut bx[o..], &mut by[o..], &mut bz[o..])));
                bx[i - base] += u[0];
                by[i - base] += u[1];
                bz[i - base] += u[2];
            }
        }
        // Off-diagonal columns [band_end, padded) in cache blocks.
        let mut c0 = band_end;
        while c0 < padded {
            let c1 = (c0 + COL_BLOCK).min(padded);
            let o = c0 - base;
            for i in i0..i1 {
                let xi = [src.x[i], src.y[i], src.z[i]];
                let fi = [src.fx[i], src.fy[i], src.fz[i]];
                let u = row_kernel(xi, fi, src.a[i], src, c0, c1, usize::MAX, viscosity,
                    Some((&mut bx[o..], &mut by[o..], &mut bz[o..])));
                bx[i - base] += u[0];
                by[i - base] += u[1];
                bz[i - base] += u[2];
            }
            c0 = c1;
        }
    }
}

multiversion! {
    /// Portable version: targets `[t0, t1)` of `tgt` against every source of `src` (no symmetry).
    #[allow(clippy::too_many_arguments)]
    fn rect_tile / rect_tile_avx2(tgt: &BeadSoa, src: &BeadSoa, t0: usize, t1: usize, viscosity: f64, skip_same: bool, out: &mut [f64]) -> () {
        let padded = src.x.len();
        for i in t0..t1 {
            let xi = [tgt.x[i], tgt.y[i], tgt.z[i]];
            let u = row_kernel(xi, [0.0; 3], tgt.a[i], src, 0, padded,
                if skip_same { i } else { usize::MAX }, viscosity, None);
            let o = 3 * (i - t0);
            out[o] = u[0];
            out[o + 1] = u[1];
            out[o + 2] = u[2];
        }
    }
}

/// Explicit AVX-512 kernels (x86_64, selected at run time).
///
/// Same arithmetic plan as the portable kernel, but: `1/r` from `vrsqrt14pd` (relative error
/// < 2⁻¹⁴) refined by one correction step, the series of `(1 − e)^(−1/2)` through `e³` with
/// `e = 1 − r² y₀²` (truncation error `35e⁴/128` < 1e-16, far below the 1e-12 tolerance of the
/// products); near pairs (`r ≤ a_i + a_j`, regimes II/III, and the self pair) are masked out of
/// the vector path and evaluated by the scalar [`pair_exact`]; `R` target rows share each
/// chunk of 8 sources (and, in the symmetric product, one load/store of the sources'
/// reciprocal velocities); columns are blocked so that a block's sources and reciprocal
/// velocities stay in L1.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512 {
    use std::arch::x86_64::*;

    use super::{pair_exact, BeadSoa, Recip, LANES, PI};

    /// Target rows per register block.
    const R: usize = 8;
    /// Columns per cache block of the off-diagonal part of the symmetric product: 8 source
    /// arrays and 3 reciprocal-velocity arrays of 256 doubles (22 KiB).
    const COL_BLOCK: usize = 256;
    /// Chunks of 8 columns per pass of a row block: the near-pair masks of a pass are kept and
    /// the near pairs evaluated (scalar, exact) after it, outside the hot loop.
    const PASS_CHUNKS: usize = 64;

    /// One target bead (scalars; broadcast at use).
    #[derive(Clone, Copy)]
    struct Row {
        x: f64,
        y: f64,
        z: f64,
        fx: f64,
        fy: f64,
        fz: f64,
        a: f64,
        a2: f64,
        skip: usize,
    }

    #[inline(always)]
    fn row(s: &BeadSoa, i: usize, with_force: bool, skip: usize) -> Row {
        let (fx, fy, fz) = if with_force {
            (s.fx[i], s.fy[i], s.fz[i])
        } else {
            (0.0, 0.0, 0.0)
        };
        Row {
            x: s.x[i],
            y: s.y[i],
            z: s.z[i],
            fx,
            fy,
            fz,
            a: s.a[i],
            a2: s.a2[i],
            skip,
        }
    }

    /// Eight consecutive sources.
    struct Chunk {
        x: __m512d,
        y: __m512d,
        z: __m512d,
        a: __m512d,
        a2: __m512d,
        fx: __m512d,
        fy: __m512d,
        fz: __m512d,
    }

    /// Loads sources `j .. j+8`.
    ///
    /// # Safety
    /// `j + 8 ≤ s.x.len()` (the padded length) and AVX-512F is available.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn load_chunk(s: &BeadSoa, j: usize) -> Chunk {
        debug_assert!(j + LANES <= s.x.len());
        unsafe {
            Chunk {
                x: _mm512_loadu_pd(s.x.as_ptr().add(j)),
                y: _mm512_loadu_pd(s.y.as_ptr().add(j)),
                z: _mm512_loadu_pd(s.z.as_ptr().add(j)),
                a: _mm512_loadu_pd(s.a.as_ptr().add(j)),
                a2: _mm512_loadu_pd(s.a2.as_ptr().add(j)),
                fx: _mm512_loadu_pd(s.fx.as_ptr().add(j)),
                fy: _mm512_loadu_pd(s.fy.as_ptr().add(j)),
                fz: _mm512_loadu_pd(s.fz.as_ptr().add(j)),
            }
        }
    }

    /// Separations `d = r_i − r_j` and far-field (regime I) coefficients of one target against
    /// 8 sources.
    struct Pair {
        dx: __m512d,
        dy: __m512d,
        dz: __m512d,
        /// `f`, zero outside `valid` and for near pairs.
        f: __m512d,
        /// `g/r²`, zero outside `valid` and for near pairs.
        gg: __m512d,
        /// Near pairs (`r ≤ a_i + a_j`) within `valid`.
        near: u8,
    }

    /// The far-field kernel for target `r` and the sources `s`.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn pair(r: &Row, s: &Chunk, pref: __m512d, valid: u8) -> Pair {
        let dx = _mm512_sub_pd(_mm512_set1_pd(r.x), s.x);
        let dy = _mm512_sub_pd(_mm512_set1_pd(r.y), s.y);
        let dz = _mm512_sub_pd(_mm512_set1_pd(r.z), s.z);
        let r2 = _mm512_fmadd_pd(dz, dz, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)));
        let sa = _mm512_add_pd(_mm512_set1_pd(r.a), s.a);
        let near = _mm512_mask_cmp_pd_mask::<_CMP_LE_OQ>(valid, r2, _mm512_mul_pd(sa, sa));
        let y = crate::simd::x86::inv_sqrt_512(r2);
        // f = c (1 + q/3), g/r² = c (1 − q)/r², c = 1/(8πη r), q = (a_i² + a_j²)/r².
        let far = valid & !near;
        let inv_r2 = _mm512_mul_pd(y, y);
        let c = _mm512_mul_pd(pref, y);
        let q = _mm512_mul_pd(_mm512_add_pd(_mm512_set1_pd(r.a2), s.a2), inv_r2);
        let c3 = _mm512_mul_pd(c, inv_r2);
        Pair {
            dx,
            dy,
            dz,
            f: _mm512_maskz_fmadd_pd(far, c, _mm512_mul_pd(q, _mm512_set1_pd(1.0 / 3.0)), c),
            gg: _mm512_maskz_fnmadd_pd(far, c3, q, c3),
            near,
        }
    }

    /// Adds the velocity of a target from the forces `F_j` of the sources `s`, lane-wise:
    /// `acc += f F_j + (g/r²)(d·F_j) d`.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn add_target_velocity(acc: &mut [__m512d; 3], pr: &Pair, s: &Chunk) {
        let (dx, dy, dz, f) = (pr.dx, pr.dy, pr.dz, pr.f);
        let w = _mm512_mul_pd(
            pr.gg,
            _mm512_fmadd_pd(dz, s.fz, _mm512_fmadd_pd(dy, s.fy, _mm512_mul_pd(dx, s.fx))),
        );
        acc[0] = _mm512_fmadd_pd(w, dx, _mm512_fmadd_pd(f, s.fx, acc[0]));
        acc[1] = _mm512_fmadd_pd(w, dy, _mm512_fmadd_pd(f, s.fy, acc[1]));
        acc[2] = _mm512_fmadd_pd(w, dz, _mm512_fmadd_pd(f, s.fz, acc[2]));
    }

    /// Adds to `tail[k]` the exact contributions of the near pairs of one pass: lane `l` of
    /// `chunks[ci][k]` flags row `k` against source `p0 + 8 ci + l`. In a fixed order (chunk,
    /// row, lane). With `recip = (base, (ux, uy, uz))`, the reciprocal parts go into `u*[j − base]`.
    #[inline]
    fn add_near_pairs<const K: usize>(
        src: &BeadSoa,
        rows: &[Row; K],
        chunks: &[[u8; K]],
        p0: usize,
        viscosity: f64,
        mut recip: Option<(usize, Recip<'_, '_, '_>)>,
        tail: &mut [[f64; 3]; K],
    ) {
        for (ci, masks) in chunks.iter().enumerate() {
            for k in 0..K {
                let r = &rows[k];
                let mut m = masks[k];
                while m != 0 {
                    let jj = p0 + ci * LANES + m.trailing_zeros() as usize;
                    m &= m - 1;
                    let u = pair_exact(
                        [r.x, r.y, r.z],
                        [r.fx, r.fy, r.fz],
                        r.a,
                        src,
                        jj,
                        r.skip,
                        viscosity,
                        recip.as_mut().map(|(base, u)| (jj - *base, u)),
                    );
                    tail[k][0] += u[0];
                    tail[k][1] += u[1];
                    tail[k][2] += u[2];
                }
            }
        }
    }

    /// Each row's velocity: its exact near-pair part `tail` plus the lanes of its far part `acc`.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn row_velocities<const K: usize>(
        acc: &[[__m512d; 3]; K],
        tail: [[f64; 3]; K],
    ) -> [[f64; 3]; K] {
        let mut out = tail;
        for k in 0..K {
            for c in 0..3 {
                out[k][c] += _mm512_reduce_add_pd(acc[k][c]);
            }
        }
        out
    }

    /// Rows `rows` against columns `[c0, c1)` (multiples of 8, within the padded length) of the
    /// symmetric product. Kept in one piece: with its near-pair pass moved into
    /// [`add_near_pairs`] (as [`rect_rows`] has it) and its sums into [`row_velocities`], the
    /// product of 4000 beads ran 4–9% slower. Lanes outside `first_valid[k]` of the first chunk are skipped for row k.
    /// Returns each row's velocity; adds the reciprocal velocities of the columns into
    /// `bx, by, bz` (index `j − base`).
    ///
    /// # Safety
    /// AVX-512F available; `c1 ≤ src.x.len()`; `base ≤ c0`; `b*.len() ≥ c1 − base`.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn sym_rows<const K: usize>(
        src: &BeadSoa,
        rows: &[Row; K],
        c0: usize,
        c1: usize,
        first_valid: [u8; K],
        viscosity: f64,
        base: usize,
        bx: &mut [f64],
        by: &mut [f64],
        bz: &mut [f64],
    ) -> [[f64; 3]; K] {
        debug_assert!(c1 <= src.x.len() && base <= c0 && bx.len() >= c1 - base);
        debug_assert!(by.len() >= c1 - base && bz.len() >= c1 - base);
        let pref = _mm512_set1_pd(1.0 / (8.0 * PI * viscosity));
        let zero = _mm512_setzero_pd();
        let mut acc = [[zero; 3]; K];
        let mut tail = [[0.0f64; 3]; K];
        let mut valid = first_valid;
        let mut near = [[0u8; K]; PASS_CHUNKS];
        let mut p0 = c0;
        while p0 < c1 {
            let p1 = (p0 + PASS_CHUNKS * LANES).min(c1);
            let mut any_near = 0u8;
            let mut j = p0;
            // Hot loop: no calls, so everything stays in registers.
            while j < p1 {
                let s = unsafe { load_chunk(src, j) };
                let o = j - base;
                let (px, py, pz) = (
                    bx.as_mut_ptr().wrapping_add(o),
                    by.as_mut_ptr().wrapping_add(o),
                    bz.as_mut_ptr().wrapping_add(o),
                );
                let (mut ux, mut uy, mut uz) = unsafe {
                    (
                        _mm512_loadu_pd(px),
                        _mm512_loadu_pd(py),
                        _mm512_loadu_pd(pz),
                    )
                };
                let ci = (j - p0) / LANES;
                for k in 0..K {
                    let r = &rows[k];
                    let pr = pair(r, &s, pref, valid[k]);
                    near[ci][k] = pr.near;
                    any_near |= pr.near;
                    let (dx, dy, dz, f) = (pr.dx, pr.dy, pr.dz, pr.f);
                    let w = _mm512_mul_pd(
                        pr.gg,
                        _mm512_fmadd_pd(
                            dz,
                            s.fz,
                            _mm512_fmadd_pd(dy, s.fy, _mm512_mul_pd(dx, s.fx)),
                        ),
                    );
                    acc[k][0] = _mm512_fmadd_pd(w, dx, _mm512_fmadd_pd(f, s.fx, acc[k][0]));
                    acc[k][1] = _mm512_fmadd_pd(w, dy, _mm512_fmadd_pd(f, s.fy, acc[k][1]));
                    acc[k][2] = _mm512_fmadd_pd(w, dz, _mm512_fmadd_pd(f, s.fz, acc[k][2]));
                    let (fxi, fyi, fzi) = (
                        _mm512_set1_pd(r.fx),
                        _mm512_set1_pd(r.fy),
                        _mm512_set1_pd(r.fz),
                    );
                    let wi = _mm512_mul_pd(
                        pr.gg,
                        _mm512_fmadd_pd(dz, fzi, _mm512_fmadd_pd(dy, fyi, _mm512_mul_pd(dx, fxi))),
                    );
                    ux = _mm512_fmadd_pd(wi, dx, _mm512_fmadd_pd(f, fxi, ux));
                    uy = _mm512_fmadd_pd(wi, dy, _mm512_fmadd_pd(f, fyi, uy));
                    uz = _mm512_fmadd_pd(wi, dz, _mm512_fmadd_pd(f, fzi, uz));
                }
                unsafe {
                    _mm512_storeu_pd(px, ux);
                    _mm512_storeu_pd(py, uy);
                    _mm512_storeu_pd(pz, uz);
                }
                valid = [0xff; K];
                j += LANES;
            }
            // Near pairs of this pass, exactly, in a fixed order (chunk, row, lane).
            if any_near != 0 {
                let mut recip = (&mut *bx, &mut *by, &mut *bz);
                for (ci, masks) in near.iter().enumerate().take((p1 - p0) / LANES) {
                    for k in 0..K {
                        let r = &rows[k];
                        let mut m = masks[k];
                        while m != 0 {
                            let jj = p0 + ci * LANES + m.trailing_zeros() as usize;
                            m &= m - 1;
                            let u = pair_exact(
                                [r.x, r.y, r.z],
                                [r.fx, r.fy, r.fz],
                                r.a,
                                src,
                                jj,
                                r.skip,
                                viscosity,
                                Some((jj - base, &mut recip)),
                            );
                            tail[k][0] += u[0];
                            tail[k][1] += u[1];
                            tail[k][2] += u[2];
                        }
                    }
                }
            }
            p0 = p1;
        }
        let mut out = tail;
        for k in 0..K {
            for c in 0..3 {
                out[k][c] += _mm512_reduce_add_pd(acc[k][c]);
            }
        }
        out
    }

    /// Rows `rows` (without forces) against all sources of `src` (no reciprocal part).
    ///
    /// # Safety
    /// AVX-512F available.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn rect_rows<const K: usize>(
        src: &BeadSoa,
        rows: &[Row; K],
        viscosity: f64,
    ) -> [[f64; 3]; K] {
        let padded = src.x.len();
        let pref = _mm512_set1_pd(1.0 / (8.0 * PI * viscosity));
        let mut acc = [[_mm512_setzero_pd(); 3]; K];
        let mut tail = [[0.0f64; 3]; K];
        let mut near = [[0u8; K]; PASS_CHUNKS];
        let mut p0 = 0;
        while p0 < padded {
            let p1 = (p0 + PASS_CHUNKS * LANES).min(padded);
            let mut any_near = 0u8;
            let mut j = p0;
            // Hot loop: no calls once the helpers are inlined, so everything stays in registers.
            while j < p1 {
                let s = unsafe { load_chunk(src, j) };
                let ci = (j - p0) / LANES;
                for k in 0..K {
                    let pr = pair(&rows[k], &s, pref, 0xff);
                    near[ci][k] = pr.near;
                    any_near |= pr.near;
                    add_target_velocity(&mut acc[k], &pr, &s);
                }
                j += LANES;
            }
            if any_near != 0 {
                let chunks = &near[..(p1 - p0) / LANES];
                add_near_pairs(src, rows, chunks, p0, viscosity, None, &mut tail);
            }
            p0 = p1;
        }
        row_velocities(&acc, tail)
    }

    /// AVX-512 version of [`super::sym_tile`] (same contract).
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn sym_tile(
        src: &BeadSoa,
        i0: usize,
        i1: usize,
        viscosity: f64,
        base: usize,
        bx: &mut [f64],
        by: &mut [f64],
        bz: &mut [f64],
    ) {
        let padded = src.x.len();
        assert!(base <= i0 && i0 <= i1 && i1 <= src.n && padded.is_multiple_of(LANES));
        assert!(base.is_multiple_of(LANES));
        assert!(bx.len() >= padded - base && by.len() >= padded - base);
        assert!(bz.len() >= padded - base);
        // Diagonal band: row i against columns i+1 .. band_end, from the chunk holding i+1
        // with the lanes j ≤ i masked off.
        let band_end = (i1.div_ceil(LANES) * LANES).min(padded);
        for i in i0..i1 {
            let lo = i + 1;
            if lo >= band_end {
                continue;
            }
            let cs = (lo / LANES * LANES).max(base);
            let first = (0xffu32 << (lo - cs).min(LANES)) as u8;
            let rw = [row(src, i, true, i)];
            let u = unsafe {
                sym_rows::<1>(src, &rw, cs, band_end, [first], viscosity, base, bx, by, bz)
            };
            bx[i - base] += u[0][0];
            by[i - base] += u[0][1];
            bz[i - base] += u[0][2];
        }
        // Off-diagonal columns [band_end, padded) in cache blocks, R rows at a time.
        let mut c0 = band_end;
        while c0 < padded {
            let c1 = (c0 + COL_BLOCK).min(padded);
            let mut i = i0;
            while i + R <= i1 {
                let rw: [Row; R] = std::array::from_fn(|k| row(src, i + k, true, i + k));
                let u = unsafe {
                    sym_rows::<R>(src, &rw, c0, c1, [0xff; R], viscosity, base, bx, by, bz)
                };
                for (k, uk) in u.iter().enumerate() {
                    bx[i + k - base] += uk[0];
                    by[i + k - base] += uk[1];
                    bz[i + k - base] += uk[2];
                }
                i += R;
            }
            while i < i1 {
                let rw = [row(src, i, true, i)];
                let u =
                    unsafe { sym_rows::<1>(src, &rw, c0, c1, [0xff], viscosity, base, bx, by, bz) };
                bx[i - base] += u[0][0];
                by[i - base] += u[0][1];
                bz[i - base] += u[0][2];
                i += 1;
            }
            c0 = c1;
        }
    }

    /// AVX-512 version of [`super::rect_tile`] (same contract).
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn rect_tile(
        tgt: &BeadSoa,
        src: &BeadSoa,
        t0: usize,
        t1: usize,
        viscosity: f64,
        skip_same: bool,
        out: &mut [f64],
    ) {
        assert!(src.x.len().is_multiple_of(LANES) && t1 <= tgt.n && out.len() >= 3 * (t1 - t0));
        let skip = |i: usize| if skip_same { i } else { usize::MAX };
        let mut i = t0;
        while i + R <= t1 {
            let rw: [Row; R] = std::array::from_fn(|k| row(tgt, i + k, false, skip(i + k)));
            let u = unsafe { rect_rows::<R>(src, &rw, viscosity) };
            for (k, uk) in u.iter().enumerate() {
                out[3 * (i + k - t0)..3 * (i + k - t0) + 3].copy_from_slice(uk);
            }
            i += R;
        }
        while i < t1 {
            let rw = [row(tgt, i, false, skip(i))];
            let u = unsafe { rect_rows::<1>(src, &rw, viscosity) };
            out[3 * (i - t0)..3 * (i - t0) + 3].copy_from_slice(&u[0]);
            i += 1;
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_sym_tile(
    isa: Isa,
    src: &BeadSoa,
    i0: usize,
    i1: usize,
    viscosity: f64,
    base: usize,
    buf: &mut [f64],
) {
    let m = src.x.len() - base;
    let (bx, rest) = buf.split_at_mut(m);
    let (by, bz) = rest.split_at_mut(m);
    match isa {
        // SAFETY: the CPU supports the enabled features (`isa` is supported).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::sym_tile(src, i0, i1, viscosity, base, bx, by, bz) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { sym_tile_avx2(src, i0, i1, viscosity, base, bx, by, bz) },
        _ => sym_tile(src, i0, i1, viscosity, base, bx, by, bz),
    }
}

#[allow(clippy::too_many_arguments)]
fn run_rect_tile(
    isa: Isa,
    tgt: &BeadSoa,
    src: &BeadSoa,
    t0: usize,
    t1: usize,
    viscosity: f64,
    skip_same: bool,
    out: &mut [f64],
) {
    match isa {
        // SAFETY: the CPU supports the enabled features (`isa` is supported).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { avx512::rect_tile(tgt, src, t0, t1, viscosity, skip_same, out) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { rect_tile_avx2(tgt, src, t0, t1, viscosity, skip_same, out) },
        _ => rect_tile(tgt, src, t0, t1, viscosity, skip_same, out),
    }
}

thread_local! {
    /// Reciprocal-velocity buffer of the serial symmetric product.
    static SCRATCH: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Symmetric matrix-free product `U = M F` on a prepared bead set (self terms included).
/// `out` has length 3n. Validation is the caller's job.
///
/// Rows are split into tiles whose size depends only on `n`. Below `PARALLEL_PAIRS` (200 000)
/// pairs the tiles run in order on the calling thread into one buffer; above, each tile writes
/// its own buffer (in parallel) and the buffers are summed in tile order. Either way the result
/// does not depend on the number of threads.
pub fn sym_matvec_soa(src: &BeadSoa, viscosity: f64, out: &mut [f64]) {
    sym_matvec_soa_on(simd::active(), src, viscosity, out);
}

/// [`sym_matvec_soa`] with the kernels of `isa` (panics if this CPU cannot run them).
pub fn sym_matvec_soa_on(isa: Isa, src: &BeadSoa, viscosity: f64, out: &mut [f64]) {
    simd::assert_supported(isa);
    let n = src.n;
    if n == 0 {
        return;
    }
    let padded = src.x.len();
    let tb = sym_tile_rows(n);
    // Self term first, then the pair contributions.
    for i in 0..n {
        let mu = self_mobility(src.a[i], viscosity);
        out[3 * i] = mu * src.fx[i];
        out[3 * i + 1] = mu * src.fy[i];
        out[3 * i + 2] = mu * src.fz[i];
    }
    if n * n / 2 < PARALLEL_PAIRS {
        let mut serial = |buf: &mut Vec<f64>| {
            buf.clear();
            buf.resize(3 * padded, 0.0);
            for i0 in (0..n).step_by(tb) {
                run_sym_tile(isa, src, i0, (i0 + tb).min(n), viscosity, 0, buf);
            }
            for j in 0..n {
                out[3 * j] += buf[j];
                out[3 * j + 1] += buf[padded + j];
                out[3 * j + 2] += buf[2 * padded + j];
            }
        };
        // A per-thread scratch buffer keeps the small products (the simulation's fiber-fiber
        // product) allocation-free; a fresh one if it is in use (re-entrant call).
        SCRATCH.with(|cell| match cell.try_borrow_mut() {
            Ok(mut buf) => serial(&mut buf),
            Err(_) => serial(&mut Vec::new()),
        });
        return;
    }
    let starts: Vec<usize> = (0..n).step_by(tb).collect();
    let bufs: Vec<Vec<f64>> = starts
        .par_iter()
        .map(|&i0| {
            let mut buf = vec![0.0; 3 * (padded - i0)];
            run_sym_tile(isa, src, i0, (i0 + tb).min(n), viscosity, i0, &mut buf);
            buf
        })
        .collect();
    // Fixed-order reduction: tiles in order.
    for (&i0, buf) in starts.iter().zip(&bufs) {
        let m = padded - i0;
        for j in i0..n {
            let o = j - i0;
            out[3 * j] += buf[o];
            out[3 * j + 1] += buf[m + o];
            out[3 * j + 2] += buf[2 * m + o];
        }
    }
}

/// Rectangular product `U_T = M_TS F_S` (velocities of targets from forces on sources), on
/// prepared bead sets. With `same_set`, the targets are the sources and the self term is added.
/// Allocation-free; runs on the calling thread below `PARALLEL_PAIRS` (200 000) pairs.
pub fn rect_matvec_soa(
    tgt: &BeadSoa,
    src: &BeadSoa,
    viscosity: f64,
    same_set: bool,
    out: &mut [f64],
) {
    rect_matvec_soa_on(simd::active(), tgt, src, viscosity, same_set, out);
}

/// [`rect_matvec_soa`] with the kernels of `isa` (panics if this CPU cannot run them).
pub fn rect_matvec_soa_on(
    isa: Isa,
    tgt: &BeadSoa,
    src: &BeadSoa,
    viscosity: f64,
    same_set: bool,
    out: &mut [f64],
) {
    simd::assert_supported(isa);
    let nt = tgt.n;
    if nt == 0 {
        return;
    }
    const TGT_TILE: usize = 64;
    let pairs = nt * src.n;
    if pairs < PARALLEL_PAIRS {
        run_rect_tile(
            isa,
            tgt,
            src,
            0,
            nt,
            viscosity,
            same_set,
            &mut out[..3 * nt],
        );
    } else {
        out[..3 * nt]
            .par_chunks_mut(3 * TGT_TILE)
            .enumerate()
            .for_each(|(k, chunk)| {
                let t0 = k * TGT_TILE;
                let t1 = (t0 + TGT_TILE).min(nt);
                run_rect_tile(isa, tgt, src, t0, t1, viscosity, same_set, chunk);
            });
    }
    if same_set {
        for i in 0..nt {
            let mu = self_mobility(src.a[i], viscosity);
            out[3 * i] += mu * src.fx[i];
            out[3 * i + 1] += mu * src.fy[i];
            out[3 * i + 2] += mu * src.fz[i];
        }
    }
}

/// Matrix-free `U = M F` for one bead set (validated).
pub fn rpy_matvec(
    positions: &[f64],
    radii: &[f64],
    forces: &[f64],
    viscosity: f64,
) -> Result<Vec<f64>> {
    check_beads("positions", positions, "radii", radii)?;
    check_positive_scalar("viscosity", viscosity)?;
    if forces.len() != positions.len() {
        return Err(FiberError::invalid(
            "forces",
            format!(
                "has {} entries; expected shape ({}, 3) like positions",
                forces.len(),
                radii.len()
            ),
        ));
    }
    check_finite("forces", forces)?;
    let isa = simd::isa_from_env()?;
    let src = BeadSoa::new(positions, radii, forces);
    let mut out = vec![0.0; positions.len()];
    sym_matvec_soa_on(isa, &src, viscosity, &mut out);
    Ok(out)
}

/// Matrix-free rectangular product: velocities of `targets` due to `forces` on `sources`
/// (`M_TS F_S`), without forming the block. Targets and sources are distinct bead sets.
pub fn rpy_matvec_rect(
    targets: &[f64],
    target_radii: &[f64],
    sources: &[f64],
    source_radii: &[f64],
    forces: &[f64],
    viscosity: f64,
) -> Result<Vec<f64>> {
    check_beads("targets", targets, "target_radii", target_radii)?;
    check_beads("sources", sources, "source_radii", source_radii)?;
    check_positive_scalar("viscosity", viscosity)?;
    if forces.len() != sources.len() {
        return Err(FiberError::invalid(
            "forces",
            "must have the shape of sources",
        ));
    }
    check_finite("forces", forces)?;
    let isa = simd::isa_from_env()?;
    let tgt = BeadSoa::new(targets, target_radii, &vec![0.0; targets.len()]);
    let src = BeadSoa::new(sources, source_radii, forces);
    let mut out = vec![0.0; targets.len()];
    rect_matvec_soa_on(isa, &tgt, &src, viscosity, false, &mut out);
    Ok(out)
}

/// Dense block `M_TS` (rows: `dt` components of each target, columns: `ds` components of each
/// source; `dt`, `ds` ∈ {2, 3} select (x, y) or (x, y, z)), column-major into `out`
/// (`ld` = leading dimension ≥ dt·n_t). Targets and sources are distinct bead sets.
#[allow(clippy::too_many_arguments)]
pub fn fill_block(
    targets: &[f64],
    target_radii: &[f64],
    dt: usize,
    sources: &[f64],
    source_radii: &[f64],
    ds: usize,
    viscosity: f64,
    out: &mut [f64],
    ld: usize,
) {
    let block =
        |ri: &[f64; 3], ai: f64, rj: &[f64; 3], aj: f64| rpy_block(ri, rj, ai, aj, viscosity);
    fill_block_by(
        targets,
        target_radii,
        dt,
        sources,
        source_radii,
        ds,
        out,
        ld,
        block,
    );
}

/// [`fill_block`] with any pair block `block(r_i, a_i, r_j, a_j)` (the layout, once).
#[allow(clippy::too_many_arguments)]
pub(crate) fn fill_block_by(
    targets: &[f64],
    target_radii: &[f64],
    dt: usize,
    sources: &[f64],
    source_radii: &[f64],
    ds: usize,
    out: &mut [f64],
    ld: usize,
    block: impl Fn(&[f64; 3], f64, &[f64; 3], f64) -> Matrix3<f64>,
) {
    for (j, &aj) in source_radii.iter().enumerate() {
        let rj = bead(sources, j);
        for (i, &ai) in target_radii.iter().enumerate() {
            let m = block(&bead(targets, i), ai, &rj, aj);
            for b in 0..ds {
                let col = (ds * j + b) * ld;
                for a in 0..dt {
                    out[col + dt * i + a] = m[(a, b)];
                }
            }
        }
    }
}

/// Dense symmetric self block of one bead set with `d` ∈ {2, 3} components per bead,
/// column-major `(d·n)×(d·n)`.
pub fn fill_self_block(
    positions: &[f64],
    radii: &[f64],
    d: usize,
    viscosity: f64,
    out: &mut [f64],
) {
    fill_self_block_by(positions, radii, d, out, |ri, ai, rj, aj, same| {
        if same {
            Matrix3::identity() * self_mobility(ai, viscosity)
        } else {
            rpy_block(ri, rj, ai, aj, viscosity)
        }
    });
}

/// [`fill_self_block`] with any block `block(r_i, a_i, r_j, a_j, i == j)` (the layout, once).
pub(crate) fn fill_self_block_by(
    positions: &[f64],
    radii: &[f64],
    d: usize,
    out: &mut [f64],
    block: impl Fn(&[f64; 3], f64, &[f64; 3], f64, bool) -> Matrix3<f64>,
) {
    let n = radii.len();
    let ld = d * n;
    for j in 0..n {
        let rj = bead(positions, j);
        for i in 0..n {
            let m = block(&bead(positions, i), radii[i], &rj, radii[j], i == j);
            for b in 0..d {
                for a in 0..d {
                    out[(d * j + b) * ld + d * i + a] = m[(a, b)];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::testing::{assert_close, lcg, regimes, same_on_any_threads};

    /// Entries within `ULPS` ulp of the largest entry of the portable result (see
    /// [`assert_close`]): AVX2 sums the same terms fused, AVX-512 takes `1/r` from a refined
    /// `vrsqrt14pd` (a few ulp).
    /// Measured on these sets (AVX2 and AVX-512 against portable): at most about 15 ulp.
    const ULPS: f64 = 32.0;

    /// Every kernel this CPU can run agrees with the portable one, on dense polydisperse sets
    /// with far, overlapping, nested and coincident pairs; the parallel sizes give the same
    /// bits on 1, 2 and 4 threads.
    #[test]
    fn all_kernels_agree_with_the_portable_one() {
        let mut st = 42u64;
        for &n in &[1usize, 2, 3, 8, 9, 31, 77, 200, 513, 700] {
            for spread in [0.4, 1.5, 6.0] {
                let (pos, radii) = regimes(n, spread, 7 * n as u64 + 1);
                let f: Vec<f64> = (0..3 * n).map(|_| lcg(&mut st) - 0.5).collect();
                let src = BeadSoa::new(&pos, &radii, &f);
                let tgt = BeadSoa::new(&pos[..3 * n / 2], &radii[..n / 2], &f[..3 * n / 2]);
                let run = |isa: Isa| {
                    let sym = same_on_any_threads(&format!("{isa} sym n={n}"), || {
                        let mut u = vec![0.0; 3 * n];
                        sym_matvec_soa_on(isa, &src, 1.0, &mut u);
                        u
                    });
                    let same = same_on_any_threads(&format!("{isa} rect n={n}"), || {
                        let mut u = vec![0.0; 3 * n];
                        rect_matvec_soa_on(isa, &src, &src, 1.0, true, &mut u);
                        u
                    });
                    let rect = same_on_any_threads(&format!("{isa} rect n={n}"), || {
                        let mut u = vec![0.0; 3 * (n / 2)];
                        rect_matvec_soa_on(isa, &tgt, &src, 1.0, false, &mut u);
                        u
                    });
                    (sym, same, rect)
                };
                let reference = run(Isa::Portable);
                for isa in Isa::available() {
                    let got = run(isa);
                    let what = format!("{isa} n={n} spread={spread}");
                    assert_close(&format!("{what} sym"), &got.0, &reference.0, ULPS);
                    assert_close(
                        &format!("{what} rect, same set"),
                        &got.1,
                        &reference.1,
                        ULPS,
                    );
                    assert_close(&format!("{what} rect"), &got.2, &reference.2, ULPS);
                    // The symmetric and the rectangular kernels agree too.
                    assert_close(&format!("{what} sym/rect"), &got.1, &reference.0, ULPS);
                }
            }
        }
    }
}
