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
//! On x86_64 the products run hand-written kernels (module `vector`, one body generic over the
//! register) on the path [`crate::simd`] selects: AVX-512 (8 lanes, `1/r` from `vrsqrt14pd`
//! plus a third-order correction) or AVX2 + FMA (4 lanes, `1/r` by `vsqrtpd` and `vdivpd`);
//! near pairs (`r ≤ a_i + a_j` and the self pair) are masked out of the vector path and
//! evaluated exactly by the scalar code, several target rows per register block and L1-sized
//! column blocks. The portable kernel (plain Rust) computes the same thing. All agree with the
//! dense matrix to ~1e-15 relative.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::error::{check_finite, check_positive, check_positive_scalar, FiberError, Result};
use crate::simd::{self, Isa, Num};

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

/// `(f, g/r²)` of a pair at separation `d` in any regime ([`rpy_coefficients`]; `g/r²` is
/// zero where `g` is, so coincident centres give no 0/0).
#[inline]
pub(crate) fn exact_coefficients(d: [f64; 3], ai: f64, aj: f64, viscosity: f64) -> (f64, f64) {
    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let (f, g) = rpy_coefficients(r, ai, aj, viscosity);
    (f, if g != 0.0 { g / r / r } else { 0.0 })
}

/// `f F + (g/r²)(d·F) d`, lane-wise: the velocity of one bead of a pair from the force `F` on
/// the other (the same formula for either bead, the block being symmetric). On `f64` (the
/// scalar exact path) and on the vector kernels' registers alike.
#[inline(always)]
pub(crate) fn apply_block<V: Num>(f: V, gg: V, d: [V; 3], force: [V; 3]) -> [V; 3] {
    let w = gg * V::fma(d[2], force[2], V::fma(d[1], force[1], d[0] * force[0]));
    [
        V::fma(w, d[0], f * force[0]),
        V::fma(w, d[1], f * force[1]),
        V::fma(w, d[2], f * force[2]),
    ]
}

/// `acc += f F + (g/r²)(d·F) d`: the accumulating form of [`apply_block`] (two multiply-adds
/// per component, the vector kernels' form).
#[inline(always)]
pub(crate) fn add_block<V: Num>(acc: &mut [V; 3], f: V, gg: V, d: [V; 3], force: [V; 3]) {
    let w = gg * V::fma(d[2], force[2], V::fma(d[1], force[1], d[0] * force[0]));
    for (a, (dc, fc)) in acc.iter_mut().zip(d.into_iter().zip(force)) {
        *a = V::fma(w, dc, V::fma(f, fc, *a));
    }
}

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
    let (f, gg) = exact_coefficients(d, ai, src.a[j], viscosity);
    if let Some((o, (ux, uy, uz))) = recip {
        let v = apply_block(f, gg, d, fi);
        ux[o] += v[0];
        uy[o] += v[1];
        uz[o] += v[2];
    }
    apply_block(f, gg, d, [src.fx[j], src.fy[j], src.fz[j]])
}

/// Rows per tile of the symmetric product: a function of `n` only (determinism). A multiple of
/// 32, so tiles start on a lane boundary and split evenly into register blocks.
fn sym_tile_rows(n: usize) -> usize {
    (n / 32).clamp(64, 1024).div_ceil(32) * 32
}

/// Portable version of one row tile `[i0, i1)` of the symmetric product: pairs (i, j) with i
/// in the tile and j > i. `bx, by, bz` receive velocities of beads `base..padded`
/// (index `j − base`), `base ≤ i0`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sym_tile(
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
    // Diagonal band: for each i, columns i+1 .. aligned start of the column blocks.
    let band_end = (i1.div_ceil(LANES) * LANES).min(padded);
    for i in i0..i1 {
        let xi = [src.x[i], src.y[i], src.z[i]];
        let fi = [src.fx[i], src.fy[i], src.fz[i]];
        let ai = src.a[i];
        let lo = i + 1;
        if lo < band_end {
            let o = lo - base;
            let u = row_kernel(
                xi,
                fi,
                ai,
                src,
                lo,
                band_end,
                i,
                viscosity,
                Some((&mut bx[o..], &mut by[o..], &mut bz[o..])),
            );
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
            let u = row_kernel(
                xi,
                fi,
                src.a[i],
                src,
                c0,
                c1,
                usize::MAX,
                viscosity,
                Some((&mut bx[o..], &mut by[o..], &mut bz[o..])),
            );
            bx[i - base] += u[0];
            by[i - base] += u[1];
            bz[i - base] += u[2];
        }
        c0 = c1;
    }
}

/// Portable version: targets `[t0, t1)` of `tgt` against every source of `src` (no symmetry).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rect_tile(
    tgt: &BeadSoa,
    src: &BeadSoa,
    t0: usize,
    t1: usize,
    viscosity: f64,
    skip_same: bool,
    out: &mut [f64],
) {
    let padded = src.x.len();
    for i in t0..t1 {
        let xi = [tgt.x[i], tgt.y[i], tgt.z[i]];
        let u = row_kernel(
            xi,
            [0.0; 3],
            tgt.a[i],
            src,
            0,
            padded,
            if skip_same { i } else { usize::MAX },
            viscosity,
            None,
        );
        let o = 3 * (i - t0);
        out[o] = u[0];
        out[o + 1] = u[1];
        out[o + 2] = u[2];
    }
}

/// Hand-written vector kernels (x86_64, selected at run time), generic over the register:
/// AVX-512 ([`V8`], 8 lanes) and AVX2 + FMA ([`V4`], 4 lanes), one body for both.
///
/// Same arithmetic plan as the portable kernel, but: `1/r` from [`Lanes::inv_sqrt`]
/// (AVX-512: `vrsqrt14pd` refined to a few ulp, [`crate::simd::x86::inv_sqrt_512`]; AVX2:
/// `vsqrtpd` and `vdivpd`); near pairs (`r ≤ a_i + a_j`, regimes II/III, and the self pair)
/// are masked out of the vector path and evaluated by the scalar [`pair_exact`]; `R` target
/// rows share each chunk of sources (and, in the symmetric product, one load/store of the
/// sources' reciprocal velocities); columns are blocked so that a block's sources and
/// reciprocal velocities stay in L1.
#[cfg(target_arch = "x86_64")]
pub(crate) mod vector {
    use crate::simd::x86::{Lanes, V4, V8};

    use super::{add_block, pair_exact, BeadSoa, Recip, LANES, PI};

    /// Target rows per register block of the AVX-512 kernels (32 registers).
    const R512: usize = 8;
    /// Target rows per register block of the AVX2 kernels (16 registers).
    const R256: usize = 2;
    /// Columns per cache block of the off-diagonal part of the symmetric product: 8 source
    /// arrays and 3 reciprocal-velocity arrays of 256 doubles (22 KiB).
    const COL_BLOCK: usize = 256;
    /// Columns per pass of a row block: the near-pair masks of a pass are kept and the near
    /// pairs evaluated (scalar, exact) after it, outside the hot loop.
    const PASS_COLS: usize = 512;
    /// Chunks per pass at the narrowest register (4 lanes).
    const PASS_CHUNKS: usize = PASS_COLS / 4;

    /// One target bead (scalars; broadcast at use).
    #[derive(Clone, Copy)]
    pub(crate) struct Row {
        /// Centre.
        pub(crate) x: f64,
        /// Centre.
        pub(crate) y: f64,
        /// Centre.
        pub(crate) z: f64,
        /// Force (zero in a rectangular product).
        pub(crate) fx: f64,
        /// Force.
        pub(crate) fy: f64,
        /// Force.
        pub(crate) fz: f64,
        /// Radius.
        pub(crate) a: f64,
        /// Squared radius.
        pub(crate) a2: f64,
        /// Source index to leave out (the target itself), or `usize::MAX`.
        pub(crate) skip: usize,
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

    /// `V::LANES` consecutive sources.
    struct Chunk<V> {
        x: V,
        y: V,
        z: V,
        a: V,
        a2: V,
        fx: V,
        fy: V,
        fz: V,
    }

    /// Loads sources `j .. j + V::LANES`.
    ///
    /// # Safety
    /// `j + V::LANES ≤ s.x.len()` (the padded length) and `V`'s features are available.
    #[inline(always)]
    unsafe fn load_chunk<V: Lanes>(s: &BeadSoa, j: usize) -> Chunk<V> {
        debug_assert!(j + V::LANES <= s.x.len());
        // SAFETY: every array has the padded length (the caller's contract on `j`).
        unsafe {
            Chunk {
                x: V::load(s.x.as_ptr().add(j)),
                y: V::load(s.y.as_ptr().add(j)),
                z: V::load(s.z.as_ptr().add(j)),
                a: V::load(s.a.as_ptr().add(j)),
                a2: V::load(s.a2.as_ptr().add(j)),
                fx: V::load(s.fx.as_ptr().add(j)),
                fy: V::load(s.fy.as_ptr().add(j)),
                fz: V::load(s.fz.as_ptr().add(j)),
            }
        }
    }

    /// Far-field (regime I) coefficients of one target against a chunk of sources at
    /// separations `d`: `(near, f, g/r²)`, `f = c (1 + q/3)`, `g/r² = c (1 − q)/r²`,
    /// `c = pref/r`, `q = (a_i² + a_j²)/r²`, with `s = a_i + a_j`, `a2 = a_i² + a_j²`. `near`:
    /// the lanes of `valid` with `r ≤ s` (taken by [`pair_exact`]); `f` and `g/r²` are zero
    /// outside `valid` and on near lanes. The vector twin of [`super::far_coefficients`], also
    /// the free part of the fused wall kernels.
    #[inline(always)]
    pub(crate) fn far_pair<V: Lanes>(
        d: [V; 3],
        s: V,
        a2: V,
        pref: V,
        valid: V::Mask,
    ) -> (V::Mask, V, V) {
        let [dx, dy, dz] = d;
        far_pair_r2(V::fma(dz, dz, V::fma(dy, dy, dx * dx)), s, a2, pref, valid)
    }

    /// [`far_pair`] from the squared distance `r2`.
    #[inline(always)]
    pub(crate) fn far_pair_r2<V: Lanes>(
        r2: V,
        s: V,
        a2: V,
        pref: V,
        valid: V::Mask,
    ) -> (V::Mask, V, V) {
        let near = V::and(valid, r2.le(s * s));
        let y = r2.inv_sqrt();
        let far = V::and_not(near, valid);
        let inv_r2 = y * y;
        let c = pref * y;
        let q = a2 * inv_r2;
        let c3 = c * inv_r2;
        let f = V::fma(c, q * c.splat(1.0 / 3.0), c).keep(far);
        let gg = V::fma(-c3, q, c3).keep(far);
        (near, f, gg)
    }

    /// Adds to `tail[k]` the exact contributions of the near pairs of one pass: lane `l` of
    /// `chunks[ci][k]` flags row `k` against source `p0 + V::LANES ci + l`. In a fixed order
    /// (chunk, row, lane). With `recip = (base, (ux, uy, uz))`, the reciprocal parts go into
    /// `u*[j − base]`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn add_near_pairs<const K: usize>(
        lanes: usize,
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
                    let jj = p0 + ci * lanes + m.trailing_zeros() as usize;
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

    /// Rows `rows` against columns `[c0, c1)` (multiples of `V::LANES`, within the padded
    /// length) of the symmetric product (`RECIP`) or of a rectangular one (no reciprocal part;
    /// `base` and `b*` unused). Lanes outside `first_valid[k]` of the first chunk are skipped
    /// for row k. Returns each row's velocity; with `RECIP`, adds the reciprocal velocities of
    /// the columns into `bx, by, bz` (index `j − base`).
    ///
    /// # Safety
    /// `V`'s features available; `c1 ≤ src.x.len()`; with `RECIP`, `base ≤ c0` and
    /// `b*.len() ≥ c1 − base`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rows_against<V: Lanes, const K: usize, const RECIP: bool>(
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
        debug_assert!(c1 <= src.x.len());
        debug_assert!(!RECIP || (base <= c0 && bx.len() >= c1 - base));
        debug_assert!(!RECIP || (by.len() >= c1 - base && bz.len() >= c1 - base));
        // SAFETY: `V`'s features are available (the caller's contract).
        let pref = unsafe { V::splat_new(1.0 / (8.0 * PI * viscosity)) };
        let zero = pref.splat(0.0);
        let all = pref.mask(0xff);
        let mut acc = [[zero; 3]; K];
        let mut tail = [[0.0f64; 3]; K];
        let mut valid: [V::Mask; K] = std::array::from_fn(|k| pref.mask(first_valid[k]));
        let mut near = [[0u8; K]; PASS_CHUNKS];
        let mut p0 = c0;
        while p0 < c1 {
            let p1 = (p0 + PASS_COLS).min(c1);
            let mut any_near = 0u8;
            let mut j = p0;
            // Hot loop: no calls, so everything stays in registers.
            while j < p1 {
                // SAFETY: `j + V::LANES ≤ c1 ≤ src.x.len()` (c1 a multiple of the lanes).
                let s = unsafe { load_chunk::<V>(src, j) };
                let o = j.wrapping_sub(base);
                let (px, py, pz) = (
                    bx.as_mut_ptr().wrapping_add(o),
                    by.as_mut_ptr().wrapping_add(o),
                    bz.as_mut_ptr().wrapping_add(o),
                );
                let mut u = [zero; 3];
                if RECIP {
                    // SAFETY: `o + V::LANES ≤ c1 − base ≤ b*.len()` (the contract).
                    u = unsafe { [V::load(px), V::load(py), V::load(pz)] };
                }
                let ci = (j - p0) / V::LANES;
                for k in 0..K {
                    let r = &rows[k];
                    let d = [
                        zero.splat(r.x) - s.x,
                        zero.splat(r.y) - s.y,
                        zero.splat(r.z) - s.z,
                    ];
                    let sa = zero.splat(r.a) + s.a;
                    let a2 = zero.splat(r.a2) + s.a2;
                    let (is_near, f, gg) = far_pair(d, sa, a2, pref, valid[k]);
                    let bits = V::bits(is_near);
                    near[ci][k] = bits;
                    any_near |= bits;
                    add_block(&mut acc[k], f, gg, d, [s.fx, s.fy, s.fz]);
                    if RECIP {
                        let fi = [zero.splat(r.fx), zero.splat(r.fy), zero.splat(r.fz)];
                        add_block(&mut u, f, gg, d, fi);
                    }
                }
                if RECIP {
                    // SAFETY: as for the loads.
                    unsafe {
                        u[0].store(px);
                        u[1].store(py);
                        u[2].store(pz);
                    }
                }
                valid = [all; K];
                j += V::LANES;
            }
            // Near pairs of this pass, exactly, in a fixed order (chunk, row, lane).
            if any_near != 0 {
                let chunks = &near[..(p1 - p0) / V::LANES];
                let recip = RECIP.then_some((base, (&mut *bx, &mut *by, &mut *bz)));
                add_near_pairs(V::LANES, src, rows, chunks, p0, viscosity, recip, &mut tail);
            }
            p0 = p1;
        }
        let mut out = tail;
        for k in 0..K {
            for c in 0..3 {
                out[k][c] += acc[k][c].sum();
            }
        }
        out
    }

    /// The vector version of [`super::sym_tile`] (same contract), `R` rows per register
    /// block.
    ///
    /// # Safety
    /// `V`'s features available.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn sym_tile<V: Lanes, const R: usize>(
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
            let cs = (lo / V::LANES * V::LANES).max(base);
            let first = (0xffu32 << (lo - cs).min(LANES)) as u8;
            let rw = [row(src, i, true, i)];
            // SAFETY: `V`'s features (the contract); `cs ≥ base`, `band_end ≤ padded`.
            let u = unsafe {
                rows_against::<V, 1, true>(
                    src,
                    &rw,
                    cs,
                    band_end,
                    [first],
                    viscosity,
                    base,
                    bx,
                    by,
                    bz,
                )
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
                // SAFETY: as above.
                let u = unsafe {
                    rows_against::<V, R, true>(
                        src, &rw, c0, c1, [0xff; R], viscosity, base, bx, by, bz,
                    )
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
                // SAFETY: as above.
                let u = unsafe {
                    rows_against::<V, 1, true>(
                        src,
                        &rw,
                        c0,
                        c1,
                        [0xff],
                        viscosity,
                        base,
                        bx,
                        by,
                        bz,
                    )
                };
                bx[i - base] += u[0][0];
                by[i - base] += u[0][1];
                bz[i - base] += u[0][2];
                i += 1;
            }
            c0 = c1;
        }
    }

    /// The vector version of [`super::rect_tile`] (same contract), `R` rows per register
    /// block.
    ///
    /// # Safety
    /// `V`'s features available.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn rect_tile<V: Lanes, const R: usize>(
        tgt: &BeadSoa,
        src: &BeadSoa,
        t0: usize,
        t1: usize,
        viscosity: f64,
        skip_same: bool,
        out: &mut [f64],
    ) {
        assert!(src.x.len().is_multiple_of(LANES) && t1 <= tgt.n && out.len() >= 3 * (t1 - t0));
        let padded = src.x.len();
        let skip = |i: usize| if skip_same { i } else { usize::MAX };
        let none = || (&mut [][..], &mut [][..], &mut [][..]);
        let mut i = t0;
        while i + R <= t1 {
            let rw: [Row; R] = std::array::from_fn(|k| row(tgt, i + k, false, skip(i + k)));
            let (bx, by, bz) = none();
            // SAFETY: `V`'s features (the contract); all columns of `src`.
            let u = unsafe {
                rows_against::<V, R, false>(
                    src, &rw, 0, padded, [0xff; R], viscosity, 0, bx, by, bz,
                )
            };
            for (k, uk) in u.iter().enumerate() {
                out[3 * (i + k - t0)..3 * (i + k - t0) + 3].copy_from_slice(uk);
            }
            i += R;
        }
        while i < t1 {
            let rw = [row(tgt, i, false, skip(i))];
            let (bx, by, bz) = none();
            // SAFETY: as above.
            let u = unsafe {
                rows_against::<V, 1, false>(src, &rw, 0, padded, [0xff], viscosity, 0, bx, by, bz)
            };
            out[3 * (i - t0)..3 * (i - t0) + 3].copy_from_slice(&u[0]);
            i += 1;
        }
    }

    /// The vector version of [`super::fill_block`] (same contract; `tgt` the targets as a
    /// padded bead set): for each source, `V::LANES` targets at a time; far pairs from
    /// [`far_pair`], near pairs (and coincident centres) from [`super::rpy_block`].
    ///
    /// # Safety
    /// `V`'s features available.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    // The lane index `l` picks a target and the lanes of five registers at once.
    #[allow(clippy::needless_range_loop)]
    unsafe fn fill_block<V: Lanes>(
        tgt: &BeadSoa,
        dt: usize,
        sources: &[f64],
        source_radii: &[f64],
        ds: usize,
        viscosity: f64,
        out: &mut [f64],
        ld: usize,
    ) {
        let nt = tgt.n;
        assert!(tgt.x.len().is_multiple_of(LANES) && tgt.x.len() >= nt);
        // SAFETY: `V`'s features are available (the contract).
        let pref = unsafe { V::splat_new(1.0 / (8.0 * PI * viscosity)) };
        let lanes = V::LANES;
        for (j, &aj) in source_radii.iter().enumerate() {
            let rj = super::bead(sources, j);
            let (xj, yj, zj) = (pref.splat(rj[0]), pref.splat(rj[1]), pref.splat(rj[2]));
            let (aj_v, a2j) = (pref.splat(aj), pref.splat(aj * aj));
            let mut i0 = 0;
            while i0 < nt {
                let m = (nt - i0).min(lanes);
                let valid = pref.mask((0xffu32 >> (LANES - m)) as u8);
                // SAFETY: `i0 + V::LANES ≤ tgt.x.len()` (padded to a multiple of 8 ≥ nt).
                let ld_t = |v: &[f64]| unsafe { V::load(v.as_ptr().add(i0)) };
                let d = [ld_t(&tgt.x) - xj, ld_t(&tgt.y) - yj, ld_t(&tgt.z) - zj];
                let (near, f, gg) =
                    far_pair(d, ld_t(&tgt.a) + aj_v, ld_t(&tgt.a2) + a2j, pref, valid);
                let near = V::bits(near);
                let mut lane = [[0.0f64; 8]; 5];
                for (buf, v) in lane.iter_mut().zip([f, gg, d[0], d[1], d[2]]) {
                    // SAFETY: each buffer holds 8 ≥ V::LANES values.
                    unsafe { v.store(buf.as_mut_ptr()) };
                }
                for l in 0..m {
                    let i = i0 + l;
                    let block = if near >> l & 1 == 1 {
                        let ri = [tgt.x[i], tgt.y[i], tgt.z[i]];
                        super::rpy_block(&ri, &rj, tgt.a[i], aj, viscosity)
                    } else {
                        let (f, gg) = (lane[0][l], lane[1][l]);
                        let dl = nalgebra::Vector3::new(lane[2][l], lane[3][l], lane[4][l]);
                        nalgebra::Matrix3::identity() * f + dl * dl.transpose() * gg
                    };
                    for b in 0..ds {
                        let col = (ds * j + b) * ld + dt * i;
                        for a in 0..dt {
                            out[col + a] = block[(a, b)];
                        }
                    }
                }
                i0 += lanes;
            }
        }
    }

    /// [`fill_block`] on AVX-512 registers.
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn fill_block_512(
        tgt: &BeadSoa,
        dt: usize,
        sources: &[f64],
        source_radii: &[f64],
        ds: usize,
        viscosity: f64,
        out: &mut [f64],
        ld: usize,
    ) {
        // SAFETY: the features of V8 are enabled here (the contract).
        unsafe { fill_block::<V8>(tgt, dt, sources, source_radii, ds, viscosity, out, ld) }
    }

    /// [`fill_block`] on AVX2 registers.
    ///
    /// # Safety
    /// AVX2 and FMA available.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn fill_block_256(
        tgt: &BeadSoa,
        dt: usize,
        sources: &[f64],
        source_radii: &[f64],
        ds: usize,
        viscosity: f64,
        out: &mut [f64],
        ld: usize,
    ) {
        // SAFETY: the features of V4 are enabled here (the contract).
        unsafe { fill_block::<V4>(tgt, dt, sources, source_radii, ds, viscosity, out, ld) }
    }

    /// [`sym_tile`] on AVX-512 registers.
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn sym_tile_512(
        src: &BeadSoa,
        i0: usize,
        i1: usize,
        viscosity: f64,
        base: usize,
        bx: &mut [f64],
        by: &mut [f64],
        bz: &mut [f64],
    ) {
        // SAFETY: the features of V8 are enabled here (the contract).
        unsafe { sym_tile::<V8, R512>(src, i0, i1, viscosity, base, bx, by, bz) }
    }

    /// [`sym_tile`] on AVX2 registers.
    ///
    /// # Safety
    /// AVX2 and FMA available.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn sym_tile_256(
        src: &BeadSoa,
        i0: usize,
        i1: usize,
        viscosity: f64,
        base: usize,
        bx: &mut [f64],
        by: &mut [f64],
        bz: &mut [f64],
    ) {
        // SAFETY: the features of V4 are enabled here (the contract).
        unsafe { sym_tile::<V4, R256>(src, i0, i1, viscosity, base, bx, by, bz) }
    }

    /// [`rect_tile`] on AVX-512 registers.
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn rect_tile_512(
        tgt: &BeadSoa,
        src: &BeadSoa,
        t0: usize,
        t1: usize,
        viscosity: f64,
        skip_same: bool,
        out: &mut [f64],
    ) {
        // SAFETY: the features of V8 are enabled here (the contract).
        unsafe { rect_tile::<V8, R512>(tgt, src, t0, t1, viscosity, skip_same, out) }
    }

    /// [`rect_tile`] on AVX2 registers.
    ///
    /// # Safety
    /// AVX2 and FMA available.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn rect_tile_256(
        tgt: &BeadSoa,
        src: &BeadSoa,
        t0: usize,
        t1: usize,
        viscosity: f64,
        skip_same: bool,
        out: &mut [f64],
    ) {
        // SAFETY: the features of V4 are enabled here (the contract).
        unsafe { rect_tile::<V4, R256>(tgt, src, t0, t1, viscosity, skip_same, out) }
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
        Isa::Avx512 => unsafe { vector::sym_tile_512(src, i0, i1, viscosity, base, bx, by, bz) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { vector::sym_tile_256(src, i0, i1, viscosity, base, bx, by, bz) },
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
        Isa::Avx512 => unsafe {
            vector::rect_tile_512(tgt, src, t0, t1, viscosity, skip_same, out)
        },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { vector::rect_tile_256(tgt, src, t0, t1, viscosity, skip_same, out) },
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
    let isa = simd::active();
    fill_block_on(
        isa,
        targets,
        target_radii,
        dt,
        sources,
        source_radii,
        ds,
        viscosity,
        out,
        ld,
    );
}

/// [`fill_block`] with the kernels of `isa` (panics if this CPU cannot run them): on the vector
/// paths the far pairs of each source take the vector kernel, several targets at a time.
#[allow(clippy::too_many_arguments)]
pub fn fill_block_on(
    isa: Isa,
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
    simd::assert_supported(isa);
    #[cfg(target_arch = "x86_64")]
    if isa != Isa::Portable {
        let mut tgt = BeadSoa::default();
        tgt.set_positions(targets, target_radii);
        let (t, s, r) = (&tgt, sources, source_radii);
        match isa {
            // SAFETY: `isa` is supported, so the CPU has these features.
            Isa::Avx512 => unsafe { vector::fill_block_512(t, dt, s, r, ds, viscosity, out, ld) },
            // SAFETY: as above.
            _ => unsafe { vector::fill_block_256(t, dt, s, r, ds, viscosity, out, ld) },
        }
        return;
    }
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
    /// Measured on these sets (AVX2 and AVX-512 against portable): at most 8.7 ulp.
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

    /// The dense blocks of every path agree with the portable ones (every regime, coincident
    /// centres, 2 or 3 components per bead, a leading dimension beyond the block); the rows
    /// outside the block are left alone.
    #[test]
    fn every_fill_block_agrees_with_the_portable_one() {
        for &n in &[1usize, 3, 8, 9, 31, 77] {
            for spread in [0.4, 1.5, 6.0] {
                let (pos, radii) = regimes(2 * n, spread, 3 * n as u64 + 5);
                let (tp, tr) = (&pos[..3 * n], &radii[..n]);
                // Sources: the other half, and one on top of target 0.
                let mut sp = pos[3 * n..].to_vec();
                sp[..3].copy_from_slice(&pos[..3]);
                let sr = &radii[n..];
                for (dt, ds) in [(3, 3), (2, 2), (3, 2)] {
                    let ld = dt * n + 5;
                    let run = |isa: Isa| {
                        let mut out = vec![-1.0; ld * ds * n];
                        fill_block_on(isa, tp, tr, dt, &sp, sr, ds, 0.7, &mut out, ld);
                        out
                    };
                    let reference = run(Isa::Portable);
                    for isa in Isa::available() {
                        let what = format!("{isa} fill n={n} spread={spread} dt={dt} ds={ds}");
                        assert_close(&what, &run(isa), &reference, 4.0);
                    }
                }
            }
        }
    }
}
