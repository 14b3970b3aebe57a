//! A plane no-slip wall: the Rotne–Prager–Blake mobility for unequal radii (SPEC §11.2).
//!
//! The wall passes through `p` with unit normal `n`; the fluid is on the `+n` side and a bead's
//! height is `h = (r − p)·n`. The mobility is the free RPY mobility of [`crate::rpy`] plus, per
//! pair (target `i` of radius `b`, source `j` of radius `a`), the wall correction of Swan & Brady
//! (2007) generalised to unequal radii,
//!
//! `ΔM_ij = −1/(8πη) [S0 + 2 S1 + (2b²/3) S2 + (2a²/3) S3 + (2a²b²/3) S4] P`,
//!
//! evaluated against the image `r̄_j = r_j − 2 h_j n`, with `r = r_i − r̄_j`, `r₃ = r·n = h_i + h_j`,
//! `J = n nᵀ` and `P = I − 2J` (the same formula gives the self block, `r = 2 h_i n`).
//! SPEC §11.2 writes it in the wall frame (`n = ẑ`); here `ẑ` is replaced by `n` throughout,
//! which is that formula in any frame (every term is built from `r` and `ẑ`, so it is
//! covariant under rotations of the configuration and the wall together).
//!
//! Near-wall regularisation (SPEC §11.2): every term — free and wall part — is evaluated at the
//! effective heights `max(h_i, a_i)` (the bead moved along `n`), and the blocks are damped,
//! `M = B M(h_eff) B` with `B_ii = min(1, h_i/a_i)`. `M(h_eff)` is an RPB matrix of beads no
//! closer to the wall than their radius and `B` is positive, so `M` stays symmetric positive
//! definite, and a bead's mobility vanishes as its centre reaches the wall. One exception, as in
//! free space (SPEC §1): two beads of equal radius on the same wall normal, both closer to the
//! wall than their radius, coincide after the lift, and `M` is then only semidefinite. Bead
//! centres on or below the wall (`h ≤ 0`) are refused.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::error::{check_positive_scalar, FiberError, Result};
use crate::rpy::{bead, check_beads, rpy_block, self_mobility, BeadSoa};
use crate::simd::{self, Arith, Isa, Plain};
#[cfg(target_arch = "x86_64")]
use crate::simd::{Fused, Rsqrt14};

/// A plane no-slip wall through `point` with unit `normal` (the fluid is on the `+normal` side).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wall {
    point: Vector3<f64>,
    normal: Vector3<f64>,
}

impl Wall {
    /// A wall through `point` with normal direction `normal` (normalised here). Errors name
    /// `wall.point` (non-finite) and `wall.normal` (non-finite or zero).
    pub fn new(point: [f64; 3], normal: [f64; 3]) -> Result<Self> {
        if let Some(k) = point.iter().position(|v| !v.is_finite()) {
            return Err(FiberError::invalid(
                "wall.point",
                format!(
                    "entry {k} is {}; all entries must be finite, got {point:?}",
                    point[k]
                ),
            ));
        }
        if let Some(k) = normal.iter().position(|v| !v.is_finite()) {
            return Err(FiberError::invalid(
                "wall.normal",
                format!(
                    "entry {k} is {}; all entries must be finite, got {normal:?}",
                    normal[k]
                ),
            ));
        }
        let n = Vector3::from(normal);
        let norm = n.norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return Err(FiberError::invalid(
                "wall.normal",
                format!("must be a nonzero vector (length > 0), got {normal:?}"),
            ));
        }
        Ok(Wall {
            point: Vector3::from(point),
            normal: n / norm,
        })
    }

    /// The point the wall passes through.
    pub fn point(&self) -> [f64; 3] {
        self.point.into()
    }

    /// The unit normal (pointing into the fluid).
    pub fn normal(&self) -> [f64; 3] {
        self.normal.into()
    }

    /// Height `(r − p)·n` of a point above the wall (negative below it).
    #[inline]
    pub fn height(&self, r: &[f64; 3]) -> f64 {
        (Vector3::from(*r) - self.point).dot(&self.normal)
    }

    /// Heights of the beads of a flat `[x0, y0, z0, …]` slice; refuses, naming `name` and the
    /// bead, a bead centre on or below the wall (`h ≤ 0`).
    pub fn heights(&self, name: &str, positions: &[f64]) -> Result<Vec<f64>> {
        (0..positions.len() / 3)
            .map(|i| {
                let h = self.height(&bead(positions, i));
                if h > 0.0 {
                    Ok(h)
                } else {
                    Err(FiberError::invalid(
                        name,
                        format!(
                            "bead {i} is at height {h} from the wall (point {:?}, normal {:?}); \
                             bead centres must lie above the wall (height > 0)",
                            self.point(),
                            self.normal()
                        ),
                    ))
                }
            })
            .collect()
    }
}

/// Wall correction `ΔM_ij` of SPEC §11.2 for target `i` (radius `b`, height `h_i`) and source
/// `j` (radius `a`, height `h_j`), with `d = r_i − r_j`, unit wall normal `n` and heights as
/// given (the caller passes effective heights). Units: 1/(viscosity × length).
#[allow(clippy::too_many_arguments)]
pub fn wall_correction(
    d: &Vector3<f64>,
    hi: f64,
    hj: f64,
    b: f64,
    a: f64,
    n: &Vector3<f64>,
    viscosity: f64,
) -> Matrix3<f64> {
    // r = r_i − r̄_j: the tangential part of d plus (h_i + h_j) n.
    let r3 = hi + hj;
    let r = d - n * d.dot(n) + n * r3;
    let rn = r.norm();
    let (i1, i3, i5, i7) = {
        let inv = 1.0 / rn;
        let inv2 = inv * inv;
        (inv, inv * inv2, inv * inv2 * inv2, inv * inv2 * inv2 * inv2)
    };
    let i9 = i7 * i1 * i1;
    let id = Matrix3::identity();
    let jj = n * n.transpose();
    let rr = r * r.transpose();
    let r_n = r * n.transpose();
    let n_r = n * r.transpose();
    let s = a * a + b * b;

    let s0 = id * (i1 * (1.0 + s * i1 * i1 / 3.0)) + rr * (i3 * (1.0 - s * i1 * i1));
    let s1 = -jj * i1 - r_n * (hi * i3) - n_r * (hj * i3) + (id * i3 - rr * (3.0 * i5)) * (hi * hj);
    let bracket = id * (3.0 * r3 * i5) + (n_r + r_n) * (3.0 * i5) - rr * (15.0 * r3 * i7);
    let s2 = -jj * i3 + r_n * (3.0 * r3 * i5) - bracket * hj;
    let s3 = -jj * i3 + n_r * (3.0 * r3 * i5) - bracket * hi;
    let s4 = id * (-i5 + 5.0 * r3 * r3 * i7) - jj * (2.0 * i5)
        + (n_r + r_n) * (10.0 * r3 * i7)
        + rr * (5.0 * i7 - 35.0 * r3 * r3 * i9);
    let t = s0
        + s1 * 2.0
        + s2 * (2.0 * b * b / 3.0)
        + s3 * (2.0 * a * a / 3.0)
        + s4 * (2.0 * a * a * b * b / 3.0);
    let p = id - jj * 2.0;
    t * p * (-1.0 / (8.0 * PI * viscosity))
}

/// Dense Rotne–Prager–Blake mobility, row-major `(3N)×(3N)`: free RPY plus the wall correction,
/// with the near-wall regularisation (module docs); block rows in parallel. Errors: the checks
/// of [`crate::rpy::rpy_matrix`], and a bead centre on or below the wall (naming `positions`).
pub fn rpy_wall_matrix(
    positions: &[f64],
    radii: &[f64],
    viscosity: f64,
    wall: &Wall,
) -> Result<Vec<f64>> {
    check_beads("positions", positions, "radii", radii)?;
    check_positive_scalar("viscosity", viscosity)?;
    let heights = wall.heights("positions", positions)?;
    let n = radii.len();
    if n == 0 {
        return Ok(Vec::new());
    }
    let dim = 3 * n;
    let mut out = crate::rpy::dense_buffer("dense RPY-wall matrix", dim)?;
    let nv = wall.normal;
    let h_eff: Vec<f64> = heights.iter().zip(radii).map(|(&h, &a)| h.max(a)).collect();
    let damping: Vec<f64> = heights
        .iter()
        .zip(radii)
        .map(|(&h, &a)| (h / a).min(1.0))
        .collect();
    // Effective positions: each bead moved along n to its effective height.
    let shifted: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let r = Vector3::from(bead(positions, i)) + nv * (h_eff[i] - heights[i]);
            r.into()
        })
        .collect();
    out.par_chunks_mut(3 * dim)
        .enumerate()
        .for_each(|(i, rows)| {
            let ri = shifted[i];
            for j in 0..n {
                let free = if i == j {
                    Matrix3::identity() * self_mobility(radii[i], viscosity)
                } else {
                    rpy_block(&ri, &shifted[j], radii[i], radii[j], viscosity)
                };
                let d = Vector3::from(ri) - Vector3::from(shifted[j]);
                let m = (free
                    + wall_correction(&d, h_eff[i], h_eff[j], radii[i], radii[j], &nv, viscosity))
                    * (damping[i] * damping[j]);
                for a in 0..3 {
                    for b in 0..3 {
                        rows[a * dim + 3 * j + b] = m[(a, b)];
                    }
                }
            }
        });
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Matrix-free products of the wall correction.
//
// Expanded form. Every `S_k` of SPEC §11.2 is a combination of `I`, `J = n nᵀ`, `r rᵀ`, `r nᵀ`
// and `n rᵀ`, so the bracket is `T = α I + β n nᵀ + γ r rᵀ + δ r nᵀ + ε n rᵀ` and
// `ΔM_ij = −T P/(8πη)`. With `t = r·n = h_i + h_j`, `p = h_i h_j`, `s = a² + b²`,
// `m = (2/3)(b² h_j + a² h_i)`, `k = (2/3)(b² − a²)`, `w = (2/3) a² b²` (target radius `b`,
// source radius `a`) and inverse powers `ρ_q = r^−q`:
//
// * `α = ρ₁ + (s/3 + 2p) ρ₃ − (3 t m + w) ρ₅ + 5 w t² ρ₇`
// * `β = −2 ρ₁ − (2/3) s ρ₃ − 2 w ρ₅`
// * `γ = ρ₃ − (s + 6p) ρ₅ + (15 t m + 5 w) ρ₇ − 35 w t² ρ₉`
// * `δ = h_i (3k ρ₅ − 2 ρ₃) + 10 w t ρ₇`
// * `ε = −h_j (3k ρ₅ + 2 ρ₃) + 10 w t ρ₇`
//
// (`S₀` gives `ρ₁ + sρ₃/3` to α and `ρ₃ − sρ₅` to γ; `2S₁` gives `−2ρ₁` to β, `2pρ₃`, `−6pρ₅`,
// `−2h_iρ₃`, `−2h_jρ₃`; `(2b²/3)S₂` and `(2a²/3)S₃` give the `m`, `k` and `−(2/3)sρ₃` terms;
// `(2a²b²/3)S₄` the `w` terms.) The products work in the wall frame `(e₁, e₂, n)`, where
// `r = (u_i − u_j, v_i − v_j, h_i + h_j)` is formed from tangential coordinates and heights (so
// `r·n = h_i + h_j` holds exactly), `n nᵀ` only touches the third component and `P` flips it:
//
// `ΔM_ij F_j = −[α G + (γ r·G + δ G₃) r + (β G₃ + ε r·G) n]/(8πη)`, `G = P F_j`,
//
// and, for the reciprocal half of a symmetric product (`ΔM_ji = ΔM_ijᵀ`, SPEC §11.2),
// `ΔM_ji F_i = −P [α F_i + (γ r·F_i + ε F_i₃) r + (β F_i₃ + δ r·F_i) n]/(8πη)`.
// The image distance `r ≥ h_i + h_j ≥ a_i + a_j > 0` (effective heights), so every pair,
// the self image included, takes the same smooth formula: no near-field branch.
//
// [`wall_correction`] (the dense matrix) is the term-by-term transcription of SPEC §11.2; the
// products are checked against it (tests/mobility.rs).

/// Lanes of the wall kernel (one AVX-512 register of f64; two AVX2 registers).
const LANES: usize = 8;
/// Below this many pair evaluations a wall product runs on the calling thread.
const WALL_PARALLEL_PAIRS: usize = 50_000;
/// Targets per parallel task of the rectangular product.
const RECT_TILE: usize = 32;
/// Columns per cache block of the symmetric product: 7 source arrays and 3 velocity arrays
/// of 512 doubles (40 KiB, L1/L2).
const COL_BLOCK: usize = 512;
/// Tangential coordinate of the padding beads: far from everything, so that all inverse
/// powers stay normal numbers (`r⁻⁴ ≈ 1e-120`); their forces are zero, so they contribute
/// exactly nothing.
const FAR: f64 = 1e30;

/// Rows per tile of the symmetric wall product: a function of `n` only (determinism), a
/// multiple of `LANES` so that tiles start on a lane boundary.
fn wall_tile_rows(n: usize) -> usize {
    (n / 32).clamp(32, 512).div_ceil(LANES) * LANES
}

/// Orthonormal wall frame `(e₁, e₂, n)` with origin at the wall point. For `n = ẑ` it is
/// exactly `(x̂, ŷ, ẑ)`.
#[derive(Clone, Copy, Debug)]
struct Frame {
    p: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    n: Vector3<f64>,
}

impl Frame {
    fn new(wall: &Wall) -> Self {
        let n = wall.normal;
        let seed = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = (seed - n * seed.dot(&n)).normalize();
        let e2 = n.cross(&e1);
        Frame {
            p: wall.point,
            e1,
            e2,
            n,
        }
    }

    /// World vector → frame components.
    #[inline]
    fn frame_components(&self, v: &Vector3<f64>) -> [f64; 3] {
        [v.dot(&self.e1), v.dot(&self.e2), v.dot(&self.n)]
    }

    /// Frame components → world vector.
    #[inline]
    fn world_vector(&self, w: [f64; 3]) -> Vector3<f64> {
        self.e1 * w[0] + self.e2 * w[1] + self.n * w[2]
    }
}

/// A prepared bead set in the wall frame, padded to a multiple of `LANES` with far, force-free
/// beads: tangential coordinates `u, v`, effective heights `h`, `q = (2/3)a²`, and
/// `G = P F` (the forces, already damped, with their normal component flipped).
#[derive(Debug, Default)]
struct WallSoa {
    u: Vec<f64>,
    v: Vec<f64>,
    h: Vec<f64>,
    q: Vec<f64>,
    gx: Vec<f64>,
    gy: Vec<f64>,
    gz: Vec<f64>,
}

impl WallSoa {
    fn new(frame: &Frame, soa: &BeadSoa, heights: &[f64]) -> Self {
        let n = soa.n;
        let padded = n.div_ceil(LANES) * LANES;
        let mut s = WallSoa {
            u: vec![FAR; padded],
            v: vec![0.0; padded],
            h: vec![1.0; padded],
            q: vec![0.0; padded],
            gx: vec![0.0; padded],
            gy: vec![0.0; padded],
            gz: vec![0.0; padded],
        };
        for (i, &h) in heights.iter().enumerate().take(n) {
            let c = Vector3::new(soa.x[i], soa.y[i], soa.z[i]) - frame.p;
            let f = frame.frame_components(&Vector3::new(soa.fx[i], soa.fy[i], soa.fz[i]));
            s.u[i] = c.dot(&frame.e1);
            s.v[i] = c.dot(&frame.e2);
            s.h[i] = h;
            s.q[i] = 2.0 / 3.0 * soa.a2[i];
            s.gx[i] = f[0];
            s.gy[i] = f[1];
            s.gz[i] = -f[2];
        }
        s
    }

    fn padded(&self) -> usize {
        self.u.len()
    }

    #[inline(always)]
    fn scaled(&self, j: usize) -> Scaled {
        Scaled {
            h: self.h[j],
            q: self.q[j],
        }
    }
}

/// One target bead: frame coordinates, effective height, `q = (2/3)a²` and its force `F`
/// (frame components, not flipped) for the reciprocal half of a symmetric product.
#[derive(Clone, Copy)]
struct Row {
    u: f64,
    v: f64,
    h: f64,
    q: f64,
    f: [f64; 3],
}

impl Row {
    #[inline(always)]
    fn of(s: &WallSoa, i: usize) -> Self {
        Row {
            u: s.u[i],
            v: s.v[i],
            h: s.h[i],
            q: s.q[i],
            f: [s.gx[i], s.gy[i], -s.gz[i]],
        }
    }

    #[inline(always)]
    fn scaled(&self) -> Scaled {
        Scaled {
            h: self.h,
            q: self.q,
        }
    }
}

/// Per-bead constants of a target row or a source: effective height `h` and `q = (2/3)a²`
/// (`a` the radius).
#[derive(Clone, Copy)]
struct Scaled {
    h: f64,
    /// `(2/3) a²`.
    q: f64,
}

/// `(α, β, γ, δ, ε)` of the expanded bracket (section comment above) for inverse distance
/// `i1 = 1/r`, target `ti` and source `sj` (Horner form in `1/r²`, which keeps every
/// intermediate of the padding beads a normal number). With `q = (2/3)a²`: `s = 3(q_i+q_j)/2`,
/// `m = q_i h_j + q_j h_i`, `3k = 3(q_i − q_j)`, `w = 3 q_i q_j / 2`.
#[inline(always)]
fn coefficients<S: Arith>(i1: f64, ti: Scaled, sj: Scaled) -> [f64; 5] {
    let fma = S::madd;
    let (hi, hj) = (ti.h, sj.h);
    let t = hi + hj;
    let i2 = i1 * i1;
    let i3 = i1 * i2;
    let qs = ti.q + sj.q; // (2/3) s
    let p2 = 2.0 * hi * hj;
    let m = fma(ti.q, hj, sj.q * hi);
    let k3 = 3.0 * (ti.q - sj.q);
    let w = 1.5 * ti.q * sj.q;
    let tm = t * m;
    let wt = w * t;
    let wtt = wt * t;
    // α = ρ₁[1 + x(s/3 + 2p + x(−(3tm + w) + x 5wt²))], x = ρ₂.
    let a1 = fma(0.5, qs, p2);
    let a2 = -fma(3.0, tm, w);
    let alpha = i1 * fma(i2, fma(i2, fma(i2, 5.0 * wtt, a2), a1), 1.0);
    // β = −ρ₁[2 + x((2/3)s + 2w x)].
    let beta = -i1 * fma(i2, fma(i2, 2.0 * w, qs), 2.0);
    // γ = ρ₃[1 + x(−(s + 6p) + x(15tm + 5w − 35wt² x))].
    let c1 = -fma(1.5, qs, 3.0 * p2);
    let c2 = fma(15.0, tm, 5.0 * w);
    let gamma = i3 * fma(i2, fma(i2, fma(i2, -35.0 * wtt, c2), c1), 1.0);
    // δ = ρ₃[h_i(3k x − 2) + 10wt x²], ε = ρ₃[10wt x² − h_j(3k x + 2)].
    let k3x = k3 * i2;
    let cross = 10.0 * wt * i2 * i2;
    let delta = i3 * fma(hi, k3x - 2.0, cross);
    let eps = i3 * fma(-hj, k3x + 2.0, cross);
    [alpha, beta, gamma, delta, eps]
}

/// `T G` (frame components) for the coefficients `c` of [`coefficients`] and separation `r`.
#[inline(always)]
fn apply<S: Arith>(c: &[f64; 5], r: [f64; 3], g: [f64; 3]) -> [f64; 3] {
    let fma = S::madd;
    let [alpha, beta, gamma, delta, eps] = *c;
    let rg = fma(r[0], g[0], fma(r[1], g[1], r[2] * g[2]));
    let along = fma(gamma, rg, delta * g[2]);
    [
        fma(alpha, g[0], along * r[0]),
        fma(alpha, g[1], along * r[1]),
        fma(alpha, g[2], fma(along, r[2], fma(beta, g[2], eps * rg))),
    ]
}

/// `P Tᵀ F` (frame components): the reciprocal half, `ΔM_ji F_i = −P Tᵀ F_i/(8πη)`.
#[inline(always)]
fn apply_transpose_flipped<S: Arith>(c: &[f64; 5], r: [f64; 3], f: [f64; 3]) -> [f64; 3] {
    let fma = S::madd;
    let [alpha, beta, gamma, delta, eps] = *c;
    let rf = fma(r[0], f[0], fma(r[1], f[1], r[2] * f[2]));
    let along = fma(gamma, rf, eps * f[2]);
    [
        fma(alpha, f[0], along * r[0]),
        fma(alpha, f[1], along * r[1]),
        -fma(alpha, f[2], fma(along, r[2], fma(beta, f[2], delta * rf))),
    ]
}

/// Scalar pair `i`–`j` (exact `1/√`): returns `T G_j`; with `recip`, adds `P Tᵀ F_i` to it.
#[inline(always)]
fn pair_scalar<S: Arith>(
    row: &Row,
    s: &WallSoa,
    j: usize,
    recip: Option<&mut [f64; 3]>,
) -> [f64; 3] {
    let r = [row.u - s.u[j], row.v - s.v[j], row.h + s.h[j]];
    let i1 = 1.0 / (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let c = coefficients::<S>(i1, row.scaled(), s.scaled(j));
    if let Some(w) = recip {
        let v = apply_transpose_flipped::<S>(&c, r, row.f);
        for k in 0..3 {
            w[k] += v[k];
        }
    }
    apply::<S>(&c, r, [s.gx[j], s.gy[j], s.gz[j]])
}

/// One target row against the sources `[j0, j1)` (multiples of `LANES`), lane-parallel:
/// returns `Σ_j T G_j` (lanes summed in a fixed order); with `RECIP`, adds `P Tᵀ F_i` of each
/// source into `w*[j − base]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_range<S: Arith, const RECIP: bool>(
    row: &Row,
    s: &WallSoa,
    j0: usize,
    j1: usize,
    base: usize,
    wx: &mut [f64],
    wy: &mut [f64],
    wz: &mut [f64],
) -> [f64; 3] {
    let mut acc = [[0.0f64; LANES]; 3];
    let mut j = j0;
    while j < j1 {
        let us = &s.u[j..j + LANES];
        let vs = &s.v[j..j + LANES];
        let hs = &s.h[j..j + LANES];
        let qs = &s.q[j..j + LANES];
        let gxs = &s.gx[j..j + LANES];
        let gys = &s.gy[j..j + LANES];
        let gzs = &s.gz[j..j + LANES];
        let mut rx = [0.0; LANES];
        let mut ry = [0.0; LANES];
        let mut rz = [0.0; LANES];
        let mut r2 = [0.0; LANES];
        for l in 0..LANES {
            rx[l] = row.u - us[l];
            ry[l] = row.v - vs[l];
            rz[l] = row.h + hs[l];
            r2[l] = S::madd(rx[l], rx[l], S::madd(ry[l], ry[l], rz[l] * rz[l]));
        }
        // SAFETY: `S`'s CPU features are those of the function this is inlined into.
        let i1 = unsafe { S::inv_sqrt(&r2) };
        let mut vx = [0.0; LANES];
        let mut vy = [0.0; LANES];
        let mut vz = [0.0; LANES];
        for l in 0..LANES {
            let sj = Scaled { h: hs[l], q: qs[l] };
            let c = coefficients::<S>(i1[l], row.scaled(), sj);
            let r = [rx[l], ry[l], rz[l]];
            let u = apply::<S>(&c, r, [gxs[l], gys[l], gzs[l]]);
            acc[0][l] += u[0];
            acc[1][l] += u[1];
            acc[2][l] += u[2];
            if RECIP {
                [vx[l], vy[l], vz[l]] = apply_transpose_flipped::<S>(&c, r, row.f);
            }
        }
        if RECIP {
            // Stored after the lane loop (not inside it), so the loop stays vectorized.
            let o = j - base;
            for (w, v) in [(&mut *wx, vx), (&mut *wy, vy), (&mut *wz, vz)] {
                for (wl, vl) in w[o..o + LANES].iter_mut().zip(v) {
                    *wl += vl;
                }
            }
        }
        j += LANES;
    }
    let mut out = [0.0; 3];
    for c in 0..3 {
        out[c] = acc[c].iter().sum::<f64>();
    }
    out
}

/// Row tile `[i0, i1)` of the symmetric wall product: for each row `i`, its self image and the
/// pairs `(i, j)`, `j > i`, applied to both beads. `w*` hold the (frame) velocities of beads
/// `base..padded` at index `j − base`, `base ≤ i0`, `base` a multiple of `LANES`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sym_tile<S: Arith>(
    s: &WallSoa,
    i0: usize,
    i1: usize,
    base: usize,
    wx: &mut [f64],
    wy: &mut [f64],
    wz: &mut [f64],
) {
    let padded = s.padded();
    // Diagonal band: row i against i (its image) and i+1 .. band_end.
    let band_end = (i1.div_ceil(LANES) * LANES).min(padded);
    for i in i0..i1 {
        let row = Row::of(s, i);
        let mut tail = pair_scalar::<S>(&row, s, i, None);
        let mut j = i + 1;
        while j < band_end && !j.is_multiple_of(LANES) {
            let o = j - base;
            let mut w = [wx[o], wy[o], wz[o]];
            let u = pair_scalar::<S>(&row, s, j, Some(&mut w));
            [wx[o], wy[o], wz[o]] = w;
            for k in 0..3 {
                tail[k] += u[k];
            }
            j += 1;
        }
        let u = row_range::<S, true>(&row, s, j.min(band_end), band_end, base, wx, wy, wz);
        let o = i - base;
        wx[o] += tail[0] + u[0];
        wy[o] += tail[1] + u[1];
        wz[o] += tail[2] + u[2];
    }
    // Off-diagonal columns [band_end, padded) in cache blocks.
    let mut c0 = band_end;
    while c0 < padded {
        let c1 = (c0 + COL_BLOCK).min(padded);
        for i in i0..i1 {
            let row = Row::of(s, i);
            let u = row_range::<S, true>(&row, s, c0, c1, base, wx, wy, wz);
            let o = i - base;
            wx[o] += u[0];
            wy[o] += u[1];
            wz[o] += u[2];
        }
        c0 = c1;
    }
}

/// Targets `[t0, t1)` of `tgt` against every source of `src`: frame velocities `T G` summed
/// into `out[3 (i − t0) ..]` (overwritten).
#[inline(always)]
fn rect_tile<S: Arith>(tgt: &WallSoa, src: &WallSoa, t0: usize, t1: usize, out: &mut [f64]) {
    let padded = src.padded();
    for i in t0..t1 {
        let row = Row::of(tgt, i);
        let u = row_range::<S, false>(&row, src, 0, padded, 0, &mut [], &mut [], &mut []);
        out[3 * (i - t0)..3 * (i - t0) + 3].copy_from_slice(&u);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn sym_tile_avx2(s: &WallSoa, i0: usize, i1: usize, base: usize, w: [&mut [f64]; 3]) {
    let [wx, wy, wz] = w;
    sym_tile::<Fused>(s, i0, i1, base, wx, wy, wz)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn sym_tile_avx512(s: &WallSoa, i0: usize, i1: usize, base: usize, w: [&mut [f64]; 3]) {
    let [wx, wy, wz] = w;
    sym_tile::<Rsqrt14>(s, i0, i1, base, wx, wy, wz)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rect_tile_avx2(tgt: &WallSoa, src: &WallSoa, t0: usize, t1: usize, out: &mut [f64]) {
    rect_tile::<Fused>(tgt, src, t0, t1, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn rect_tile_avx512(tgt: &WallSoa, src: &WallSoa, t0: usize, t1: usize, out: &mut [f64]) {
    rect_tile::<Rsqrt14>(tgt, src, t0, t1, out)
}

/// Runs one symmetric tile with the kernels of `k` into the velocity buffer `buf` (three arrays of
/// `padded − base`).
fn run_sym_tile(k: Isa, s: &WallSoa, i0: usize, i1: usize, base: usize, buf: &mut [f64]) {
    let m = s.padded() - base;
    let (wx, rest) = buf.split_at_mut(m);
    let (wy, wz) = rest.split_at_mut(m);
    match k {
        // SAFETY: `k` is supported, so the CPU has these features.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { sym_tile_avx2(s, i0, i1, base, [wx, wy, wz]) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { sym_tile_avx512(s, i0, i1, base, [wx, wy, wz]) },
        _ => sym_tile::<Plain>(s, i0, i1, base, wx, wy, wz),
    }
}

fn run_rect_tile(k: Isa, tgt: &WallSoa, src: &WallSoa, t0: usize, t1: usize, out: &mut [f64]) {
    match k {
        // SAFETY: `k` is supported, so the CPU has these features.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { rect_tile_avx2(tgt, src, t0, t1, out) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { rect_tile_avx512(tgt, src, t0, t1, out) },
        _ => rect_tile::<Plain>(tgt, src, t0, t1, out),
    }
}

/// Adds frame velocities `w` (times `−1/(8πη)`) to the world velocities `out`.
fn add_to_world(frame: &Frame, viscosity: f64, w: [f64; 3], out: &mut [f64]) {
    let u = frame.world_vector(w) * (-1.0 / (8.0 * PI * viscosity));
    out[0] += u.x;
    out[1] += u.y;
    out[2] += u.z;
}

/// Symmetric wall part of a product on one prepared bead set (lifted centres, damped forces):
/// `out_i += Σ_j ΔM(s_i, s_j) F_j` over all `j`, the self image included, with lifted centres
/// in `src`, effective heights `hs` and forces already damped.
///
/// Each unordered pair is evaluated once and applied to both beads (`ΔM_ji = ΔM_ijᵀ`). Rows
/// are split into tiles whose size depends only on `N` (`wall_tile_rows`); below
/// `WALL_PARALLEL_PAIRS` (50 000) pairs the tiles run in order on the calling thread into one
/// buffer, above, each tile writes its own buffer (in parallel) and the buffers are summed in
/// tile order. Either way the result does not depend on the number of threads.
pub fn add_wall_sym_matvec(
    wall: &Wall,
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
    add_wall_sym_matvec_on(simd::active(), wall, src, hs, viscosity, out);
}

/// [`add_wall_sym_matvec`] with the kernels of `k` (panics if this CPU cannot run them).
pub fn add_wall_sym_matvec_on(
    k: Isa,
    wall: &Wall,
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
    simd::assert_supported(k);
    let n = src.n;
    if n == 0 {
        return;
    }
    let frame = Frame::new(wall);
    let s = WallSoa::new(&frame, src, hs);
    let padded = s.padded();
    let tb = wall_tile_rows(n);
    let total: Vec<f64> = if n * n / 2 < WALL_PARALLEL_PAIRS {
        let mut buf = vec![0.0; 3 * padded];
        for i0 in (0..n).step_by(tb) {
            run_sym_tile(k, &s, i0, (i0 + tb).min(n), 0, &mut buf);
        }
        buf
    } else {
        let starts: Vec<usize> = (0..n).step_by(tb).collect();
        let bufs: Vec<Vec<f64>> = starts
            .par_iter()
            .map(|&i0| {
                let mut buf = vec![0.0; 3 * (padded - i0)];
                run_sym_tile(k, &s, i0, (i0 + tb).min(n), i0, &mut buf);
                buf
            })
            .collect();
        // Fixed-order reduction: tiles in order.
        let mut total = vec![0.0; 3 * padded];
        for (&i0, buf) in starts.iter().zip(&bufs) {
            let m = padded - i0;
            for c in 0..3 {
                for (t, b) in total[c * padded + i0..(c + 1) * padded]
                    .iter_mut()
                    .zip(&buf[c * m..(c + 1) * m])
                {
                    *t += b;
                }
            }
        }
        total
    };
    for i in 0..n {
        let w = [total[i], total[padded + i], total[2 * padded + i]];
        add_to_world(&frame, viscosity, w, &mut out[3 * i..3 * i + 3]);
    }
}

/// Rectangular wall part of a product, `out_i += Σ_j ΔM(t_i, s_j) F_j`, for targets `tgt`
/// (effective heights `ht`) and sources `src` (`hs`, forces already damped); every pair is
/// evaluated, so for the same set as targets and sources it is the whole wall part, self
/// images included. Target rows in parallel above `WALL_PARALLEL_PAIRS` pairs, each summed in
/// source order, so the result does not depend on the number of threads.
pub fn add_wall_rect_matvec(
    wall: &Wall,
    tgt: &BeadSoa,
    ht: &[f64],
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
    add_wall_rect_matvec_on(simd::active(), wall, tgt, ht, src, hs, viscosity, out);
}

/// [`add_wall_rect_matvec`] with the kernels of `k` (panics if this CPU cannot run them).
#[allow(clippy::too_many_arguments)]
pub fn add_wall_rect_matvec_on(
    k: Isa,
    wall: &Wall,
    tgt: &BeadSoa,
    ht: &[f64],
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
    simd::assert_supported(k);
    let nt = tgt.n;
    if nt == 0 || src.n == 0 {
        return;
    }
    let frame = Frame::new(wall);
    let t = WallSoa::new(&frame, tgt, ht);
    let s = WallSoa::new(&frame, src, hs);
    let mut w = vec![0.0; 3 * nt];
    if nt * src.n < WALL_PARALLEL_PAIRS {
        run_rect_tile(k, &t, &s, 0, nt, &mut w);
    } else {
        w.par_chunks_mut(3 * RECT_TILE)
            .enumerate()
            .for_each(|(c, chunk)| {
                let t0 = c * RECT_TILE;
                run_rect_tile(k, &t, &s, t0, (t0 + RECT_TILE).min(nt), chunk);
            });
    }
    for i in 0..nt {
        let wi = [w[3 * i], w[3 * i + 1], w[3 * i + 2]];
        add_to_world(&frame, viscosity, wi, &mut out[3 * i..3 * i + 3]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::testing::{assert_close, lcg, same_on_any_threads};

    /// Entries within `ULPS` ulp of the largest entry of the portable result (see
    /// [`assert_close`]).
    /// Measured on these sets (AVX2 and AVX-512 against portable): at most about 15 ulp.
    const ULPS: f64 = 32.0;

    /// `n` polydisperse beads above the wall `z = 0` with effective heights; `spread` sets how
    /// many pairs are far, overlapping or nested (small spread: most overlap or nest).
    fn set(n: usize, spread: f64, st: &mut u64) -> (BeadSoa, Vec<f64>) {
        let side = (n as f64).sqrt() * spread;
        let mut pos = Vec::new();
        let mut radii = Vec::new();
        let mut h = Vec::new();
        for k in 0..n {
            let a = 0.05 + 1.5 * lcg(st);
            let z = a + spread * 5.0 * lcg(st);
            pos.extend([side * lcg(st), side * lcg(st), z]);
            radii.push(a);
            h.push(z);
            if k % 4 == 3 {
                // One bead inside the one before (same height, centres 0.1 a apart).
                let o = 3 * (k - 1);
                let (x, y) = (pos[o], pos[o + 1]);
                pos[3 * k] = x + 0.1 * a;
                pos[3 * k + 1] = y;
            }
        }
        let f: Vec<f64> = (0..3 * n).map(|_| lcg(st) - 0.5).collect();
        (BeadSoa::new(&pos, &radii, &f), h)
    }

    /// Every compiled kernel this CPU runs agrees with the portable one, far, overlapping and
    /// nested pairs, and gives the same bits on 1, 2 and 4 threads.
    #[test]
    fn all_kernels_agree_with_the_portable_one() {
        let mut st = 5u64;
        let wall = Wall::new([0.0; 3], [0.0, 0.0, 1.0]).unwrap();
        for n in [1usize, 5, 8, 9, 77, 400] {
            for spread in [0.5, 3.0] {
                let (s, h) = set(n, spread, &mut st);
                let run = |k: Isa| {
                    let sym = same_on_any_threads(&format!("{k} sym n={n}"), || {
                        let mut u = vec![0.0; 3 * n];
                        add_wall_sym_matvec_on(k, &wall, &s, &h, 1.0, &mut u);
                        u
                    });
                    let rect = same_on_any_threads(&format!("{k} rect n={n}"), || {
                        let mut u = vec![0.0; 3 * n];
                        add_wall_rect_matvec_on(k, &wall, &s, &h, &s, &h, 1.0, &mut u);
                        u
                    });
                    (sym, rect)
                };
                let (sym0, rect0) = run(Isa::Portable);
                for k in Isa::available() {
                    let (sym, rect) = run(k);
                    assert_close(&format!("{k} sym n={n}"), &sym, &sym0, ULPS);
                    assert_close(&format!("{k} rect n={n}"), &rect, &rect0, ULPS);
                    assert_close(&format!("{k} sym/rect n={n}"), &rect, &sym0, ULPS);
                }
            }
        }
    }
}
