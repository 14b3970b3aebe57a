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
use crate::simd::{self, Isa, Num};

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

/// The whole 3×3 block above the wall, `M_ij = M_free + ΔM_ij`, in one evaluation (the dense
/// blocks of a mobility above a wall): `d = s_i − s_j` the separation of the lifted centres,
/// `h_i`, `h_j` the effective heights, `a_i` (target) and `a_j` (source) the radii, `n` the
/// unit normal; `same` for the self block of bead `i` (then `d = 0` and `a_j = a_i`). The
/// image term takes the expanded form of the products ([`coefficients`]: one `1/|r|` of the
/// image separation `r = d − (d·n) n + (h_i + h_j) n`, `ΔM = −T P/(8πη)`), the free term
/// [`crate::rpy::exact_coefficients`] of `|d|` (the self mobility for `same`). Equal to
/// [`wall_correction`] plus [`crate::rpy::rpy_block`] to rounding.
#[allow(clippy::too_many_arguments)]
pub fn rpb_block(
    d: &Vector3<f64>,
    hi: f64,
    hj: f64,
    ai: f64,
    aj: f64,
    n: &Vector3<f64>,
    same: bool,
    viscosity: f64,
) -> Matrix3<f64> {
    let id = Matrix3::identity();
    let r = d - n * d.dot(n) + n * (hi + hj);
    let ti = Scaled {
        h: hi,
        q: 2.0 / 3.0 * ai * ai,
    };
    let sj = Scaled {
        h: hj,
        q: 2.0 / 3.0 * aj * aj,
    };
    let [alpha, beta, gamma, delta, eps] = coefficients(1.0 / r.norm(), ti, sj);
    let nn = n * n.transpose();
    let t = id * alpha
        + nn * beta
        + r * r.transpose() * gamma
        + r * n.transpose() * delta
        + n * r.transpose() * eps;
    let image = t * (id - nn * 2.0) * (-1.0 / (8.0 * PI * viscosity));
    let free = if same {
        id * self_mobility(ai, viscosity)
    } else {
        let (f, gg) = crate::rpy::exact_coefficients([d.x, d.y, d.z], ai, aj, viscosity);
        id * f + d * d.transpose() * gg
    };
    free + image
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
//
// The whole products above a wall ([`rpb_sym_matvec_on`], [`rpb_rect_matvec_on`], what a
// mobility with a wall runs) are fused on the vector paths: one pass over the pairs computes
// each pair's free-space and image terms together (module `fused`). The portable path runs the
// free product and then the wall part, two passes; the tests compare the two.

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
/// beads: tangential coordinates `u, v`, effective heights `h`, `q = (2/3)a²`, radii `a` and
/// `a²` (the free part of the fused kernels), and `G = P F` (the forces, already damped, with
/// their normal component flipped).
#[derive(Debug, Default)]
struct WallSoa {
    n: usize,
    u: Vec<f64>,
    v: Vec<f64>,
    h: Vec<f64>,
    q: Vec<f64>,
    a: Vec<f64>,
    a2: Vec<f64>,
    gx: Vec<f64>,
    gy: Vec<f64>,
    gz: Vec<f64>,
}

impl WallSoa {
    fn new(frame: &Frame, soa: &BeadSoa, heights: &[f64]) -> Self {
        let n = soa.n;
        let padded = n.div_ceil(LANES) * LANES;
        let mut s = WallSoa {
            n,
            u: vec![FAR; padded],
            v: vec![0.0; padded],
            h: vec![1.0; padded],
            q: vec![0.0; padded],
            a: vec![1e-300; padded],
            a2: vec![0.0; padded],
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
            s.a[i] = soa.a[i];
            s.a2[i] = soa.a2[i];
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
    fn scaled(&self, j: usize) -> Scaled<f64> {
        Scaled {
            h: self.h[j],
            q: self.q[j],
        }
    }
}

/// One target bead: frame coordinates, effective height, `q = (2/3)a²`, radius `a` and `a²`,
/// and its force `F` (frame components, not flipped) for the reciprocal half of a symmetric
/// product.
#[derive(Clone, Copy)]
struct Row {
    u: f64,
    v: f64,
    h: f64,
    q: f64,
    a: f64,
    a2: f64,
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
            a: s.a[i],
            a2: s.a2[i],
            f: [s.gx[i], s.gy[i], -s.gz[i]],
        }
    }

    #[inline(always)]
    fn scaled(&self) -> Scaled<f64> {
        Scaled {
            h: self.h,
            q: self.q,
        }
    }
}

/// Per-bead constants of a target row or a source: effective height `h` and `q = (2/3)a²`
/// (`a` the radius).
#[derive(Clone, Copy)]
struct Scaled<T> {
    h: T,
    /// `(2/3) a²`.
    q: T,
}

/// `(α, β, γ, δ, ε)` of the expanded bracket (section comment above) for inverse distance
/// `i1 = 1/r`, target `ti` and source `sj` (Horner form in `1/r²`, which keeps every
/// intermediate of the padding beads a normal number). With `q = (2/3)a²`: `s = 3(q_i+q_j)/2`,
/// `m = q_i h_j + q_j h_i`, `3k = 3(q_i − q_j)`, `w = 3 q_i q_j / 2`.
#[inline(always)]
fn coefficients<T: Num>(i1: T, ti: Scaled<T>, sj: Scaled<T>) -> [T; 5] {
    let fma = T::fma;
    let k = |x: f64| i1.splat(x);
    let (hi, hj) = (ti.h, sj.h);
    let t = hi + hj;
    let i2 = i1 * i1;
    let i3 = i1 * i2;
    let qs = ti.q + sj.q; // (2/3) s
    let p2 = k(2.0) * hi * hj;
    let m = fma(ti.q, hj, sj.q * hi);
    let k3 = k(3.0) * (ti.q - sj.q);
    let w = k(1.5) * ti.q * sj.q;
    let tm = t * m;
    let wt = w * t;
    let wtt = wt * t;
    // α = ρ₁[1 + x(s/3 + 2p + x(−(3tm + w) + x 5wt²))], x = ρ₂.
    let a1 = fma(k(0.5), qs, p2);
    let a2 = -fma(k(3.0), tm, w);
    let alpha = i1 * fma(i2, fma(i2, fma(i2, k(5.0) * wtt, a2), a1), k(1.0));
    // β = −ρ₁[2 + x((2/3)s + 2w x)].
    let beta = -i1 * fma(i2, fma(i2, k(2.0) * w, qs), k(2.0));
    // γ = ρ₃[1 + x(−(s + 6p) + x(15tm + 5w − 35wt² x))].
    let c1 = -fma(k(1.5), qs, k(3.0) * p2);
    let c2 = fma(k(15.0), tm, k(5.0) * w);
    let gamma = i3 * fma(i2, fma(i2, fma(i2, k(-35.0) * wtt, c2), c1), k(1.0));
    // δ = ρ₃[h_i(3k x − 2) + 10wt x²], ε = ρ₃[10wt x² − h_j(3k x + 2)].
    let k3x = k3 * i2;
    let cross = k(10.0) * wt * i2 * i2;
    let delta = i3 * fma(hi, k3x - k(2.0), cross);
    let eps = i3 * fma(-hj, k3x + k(2.0), cross);
    [alpha, beta, gamma, delta, eps]
}

/// `T G` (frame components) for the coefficients `c` of [`coefficients`] and separation `r`.
#[inline(always)]
fn apply<T: Num>(c: &[T; 5], r: [T; 3], g: [T; 3]) -> [T; 3] {
    let fma = T::fma;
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
fn apply_transpose_flipped<T: Num>(c: &[T; 5], r: [T; 3], f: [T; 3]) -> [T; 3] {
    let fma = T::fma;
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
fn pair_scalar(row: &Row, s: &WallSoa, j: usize, recip: Option<&mut [f64; 3]>) -> [f64; 3] {
    let r = [row.u - s.u[j], row.v - s.v[j], row.h + s.h[j]];
    let i1 = 1.0 / (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let c = coefficients(i1, row.scaled(), s.scaled(j));
    if let Some(w) = recip {
        let v = apply_transpose_flipped(&c, r, row.f);
        for k in 0..3 {
            w[k] += v[k];
        }
    }
    apply(&c, r, [s.gx[j], s.gy[j], s.gz[j]])
}

/// One target row against the sources `[j0, j1)` (multiples of `LANES`), lane-parallel:
/// returns `Σ_j T G_j` (lanes summed in a fixed order); with `RECIP`, adds `P Tᵀ F_i` of each
/// source into `w*[j − base]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_range<const RECIP: bool>(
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
            r2[l] = rx[l] * rx[l] + (ry[l] * ry[l] + rz[l] * rz[l]);
        }
        let i1 = r2.map(|v| 1.0 / v.sqrt());
        let mut vx = [0.0; LANES];
        let mut vy = [0.0; LANES];
        let mut vz = [0.0; LANES];
        for l in 0..LANES {
            let sj = Scaled { h: hs[l], q: qs[l] };
            let c = coefficients(i1[l], row.scaled(), sj);
            let r = [rx[l], ry[l], rz[l]];
            let u = apply(&c, r, [gxs[l], gys[l], gzs[l]]);
            acc[0][l] += u[0];
            acc[1][l] += u[1];
            acc[2][l] += u[2];
            if RECIP {
                [vx[l], vy[l], vz[l]] = apply_transpose_flipped(&c, r, row.f);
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
fn sym_tile(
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
        let mut tail = pair_scalar(&row, s, i, None);
        let mut j = i + 1;
        while j < band_end && !j.is_multiple_of(LANES) {
            let o = j - base;
            let mut w = [wx[o], wy[o], wz[o]];
            let u = pair_scalar(&row, s, j, Some(&mut w));
            [wx[o], wy[o], wz[o]] = w;
            for k in 0..3 {
                tail[k] += u[k];
            }
            j += 1;
        }
        let u = row_range::<true>(&row, s, j.min(band_end), band_end, base, wx, wy, wz);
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
            let u = row_range::<true>(&row, s, c0, c1, base, wx, wy, wz);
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
fn rect_tile(tgt: &WallSoa, src: &WallSoa, t0: usize, t1: usize, out: &mut [f64]) {
    let padded = src.padded();
    for i in t0..t1 {
        let row = Row::of(tgt, i);
        let u = row_range::<false>(&row, src, 0, padded, 0, &mut [], &mut [], &mut []);
        out[3 * (i - t0)..3 * (i - t0) + 3].copy_from_slice(&u);
    }
}

/// The fused wall kernels (x86_64, hand-written, one body generic over the register: AVX2 +
/// FMA [`V4`] and AVX-512 [`V8`]): each pair's image term `T G` and, with `FREE`, its free-space
/// RPY term in the same pass, from one load of the source chunk, one tangential separation
/// `(Δu, Δv)` and one `Δu² + Δv²` shared by the two distances `|r_i − r_j|` (free) and
/// `|r_i − r̄_j|` (image), and one load/store of the sources' reciprocal velocities. The two
/// distances differ, so each takes its own `1/r` ([`Lanes::inv_sqrt`]); the free part's
/// near pairs (`r ≤ a_i + a_j`) are masked out and evaluated exactly after each pass, as in
/// the free-space kernels (`crate::rpy`).
///
/// Units: every term is accumulated without the factor `1/(8πη)` and with the sign of the
/// image term (`T G − M̃ F`, `M̃` the free mobility times `8πη`), which [`add_to_world`] turns
/// into `(M_free + ΔM) F`.
#[cfg(target_arch = "x86_64")]
mod fused {
    use std::f64::consts::PI;

    use super::{
        apply, apply_transpose_flipped, coefficients, pair_scalar, Row, Scaled, WallSoa, LANES,
    };
    use crate::rpy::vector::far_pair_r2;
    use crate::rpy::{add_block, apply_block, exact_coefficients};
    use crate::simd::x86::{Lanes, V4, V8};

    /// Columns per cache block of the symmetric product: 9 source arrays and 3 velocity
    /// arrays of 512 doubles (48 KiB, L1/L2).
    const COL_BLOCK: usize = 512;
    /// Columns per pass: the near-pair masks of a pass are kept and its near pairs evaluated
    /// after it.
    const PASS_COLS: usize = 512;
    /// Chunks per pass at the narrowest register (4 lanes).
    const PASS_CHUNKS: usize = PASS_COLS / 4;
    /// The viscosity at which `1/(8πη) = 1`: the unit of the exact free pairs here.
    const UNIT_VISCOSITY: f64 = 1.0 / (8.0 * PI);

    /// Row `row` against the sources `[c0, c1)` of `s` (multiples of `V::LANES`; lanes
    /// outside `first_valid` of the first chunk skipped; source `skip` left out of the free
    /// part): returns `Σ_j (T G_j − M̃ F_j)`; with `RECIP`, adds `P Tᵀ F_i − M̃ F_i` of each
    /// source into `w*[j − base]`.
    ///
    /// # Safety
    /// `V`'s features available; `c1 ≤ s.padded()`; with `RECIP`, `base ≤ c0` and
    /// `w*.len() ≥ c1 − base`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn row_against<V: Lanes, const FREE: bool, const RECIP: bool>(
        row: &Row,
        skip: usize,
        s: &WallSoa,
        c0: usize,
        c1: usize,
        first_valid: u8,
        base: usize,
        wx: &mut [f64],
        wy: &mut [f64],
        wz: &mut [f64],
    ) -> [f64; 3] {
        debug_assert!(c1 <= s.padded());
        debug_assert!(!RECIP || (base <= c0 && wx.len() >= c1 - base));
        debug_assert!(!RECIP || (wy.len() >= c1 - base && wz.len() >= c1 - base));
        // SAFETY: `V`'s features are available (the caller's contract).
        let one = unsafe { V::splat_new(1.0) };
        let (zero, minus_one) = (one.splat(0.0), one.splat(-1.0));
        let all = one.mask(0xff);
        let mut valid = one.mask(first_valid);
        let (ui, vi, hi) = (one.splat(row.u), one.splat(row.v), one.splat(row.h));
        let (ai, a2i) = (one.splat(row.a), one.splat(row.a2));
        let fi = row.f.map(|x| one.splat(x));
        let ti = Scaled {
            h: hi,
            q: one.splat(row.q),
        };
        let mut acc = [zero; 3];
        let mut tail = [0.0f64; 3];
        let mut near = [0u8; PASS_CHUNKS];
        let mut p0 = c0;
        while p0 < c1 {
            let p1 = (p0 + PASS_COLS).min(c1);
            let mut any_near = 0u8;
            let mut j = p0;
            // Hot loop: no calls once the helpers are inlined.
            while j < p1 {
                // SAFETY: `j + V::LANES ≤ c1 ≤ s.padded()`, the length of every array.
                let ld = |v: &[f64]| unsafe { V::load(v.as_ptr().add(j)) };
                let (sh, g) = (ld(&s.h), [ld(&s.gx), ld(&s.gy), ld(&s.gz)]);
                let (du, dv) = (ui - ld(&s.u), vi - ld(&s.v));
                let rz = hi + sh;
                let duv = V::fma(dv, dv, du * du);
                // Image term (every lane of `valid`: no near branch).
                let i1 = V::fma(rz, rz, duv).inv_sqrt().keep(valid);
                let c = coefficients(i1, ti, Scaled { h: sh, q: ld(&s.q) });
                let r = [du, dv, rz];
                let v = apply(&c, r, g);
                let mut w = [zero; 3];
                if RECIP {
                    w = apply_transpose_flipped(&c, r, fi);
                }
                for k in 0..3 {
                    acc[k] = acc[k] + v[k];
                }
                if FREE {
                    // The free term with the factor −1 (the image term's sign), `f` and
                    // `g/r²` negated at once through the prefactor.
                    let dz = hi - sh;
                    let (is_near, f, gg) = far_pair_r2(
                        V::fma(dz, dz, duv),
                        ai + ld(&s.a),
                        a2i + ld(&s.a2),
                        minus_one,
                        valid,
                    );
                    let bits = V::bits(is_near);
                    near[(j - p0) / V::LANES] = bits;
                    any_near |= bits;
                    let d = [du, dv, dz];
                    add_block(&mut acc, f, gg, d, [g[0], g[1], -g[2]]);
                    if RECIP {
                        add_block(&mut w, f, gg, d, fi);
                    }
                }
                if RECIP {
                    let o = j - base;
                    for (buf, wk) in [(&mut *wx, w[0]), (&mut *wy, w[1]), (&mut *wz, w[2])] {
                        // SAFETY: `o + V::LANES ≤ c1 − base ≤ buf.len()` (the contract).
                        unsafe {
                            let p = buf.as_mut_ptr().add(o);
                            (V::load(p) + wk).store(p);
                        }
                    }
                }
                valid = all;
                j += V::LANES;
            }
            // The free part's near pairs of this pass, exactly, in a fixed order.
            if FREE && any_near != 0 {
                for (ci, &bits) in near[..(p1 - p0) / V::LANES].iter().enumerate() {
                    let mut m = bits;
                    while m != 0 {
                        let jj = p0 + ci * V::LANES + m.trailing_zeros() as usize;
                        m &= m - 1;
                        if jj == skip || jj >= s.n {
                            continue;
                        }
                        let d = [row.u - s.u[jj], row.v - s.v[jj], row.h - s.h[jj]];
                        let (f, gg) = exact_coefficients(d, row.a, s.a[jj], UNIT_VISCOSITY);
                        let u = apply_block(f, gg, d, [s.gx[jj], s.gy[jj], -s.gz[jj]]);
                        for k in 0..3 {
                            tail[k] -= u[k];
                        }
                        if RECIP {
                            let o = jj - base;
                            let u = apply_block(f, gg, d, row.f);
                            wx[o] -= u[0];
                            wy[o] -= u[1];
                            wz[o] -= u[2];
                        }
                    }
                }
            }
            p0 = p1;
        }
        [
            tail[0] + acc[0].sum(),
            tail[1] + acc[1].sum(),
            tail[2] + acc[2].sum(),
        ]
    }

    /// The vector version of [`super::sym_tile`] (same contract); with `FREE`, each row's
    /// self term and the free part of every pair too.
    ///
    /// # Safety
    /// `V`'s features available.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn sym_tile<V: Lanes, const FREE: bool>(
        s: &WallSoa,
        i0: usize,
        i1: usize,
        base: usize,
        wx: &mut [f64],
        wy: &mut [f64],
        wz: &mut [f64],
    ) {
        let padded = s.padded();
        assert!(base <= i0 && i0 <= i1 && i1 <= s.n && base.is_multiple_of(LANES));
        assert!(wx.len() >= padded - base && wy.len() >= padded - base);
        assert!(wz.len() >= padded - base);
        // Diagonal band: row i against its image (scalar, exact) and columns i+1 .. band_end,
        // from the chunk holding i+1 with the lanes j ≤ i masked off.
        let band_end = (i1.div_ceil(LANES) * LANES).min(padded);
        for i in i0..i1 {
            let row = Row::of(s, i);
            let mut tail = pair_scalar(&row, s, i, None);
            if FREE {
                // The self mobility 1/(6πη a) in units of 1/(8πη).
                let mu = 4.0 / (3.0 * row.a);
                for (t, f) in tail.iter_mut().zip(row.f) {
                    *t -= mu * f;
                }
            }
            let lo = i + 1;
            if lo < band_end {
                let cs = (lo / V::LANES * V::LANES).max(base);
                let first = (0xffu32 << (lo - cs).min(LANES)) as u8;
                // SAFETY: `V`'s features (the contract); `base ≤ cs`, `band_end ≤ padded`.
                let u = unsafe {
                    row_against::<V, FREE, true>(&row, i, s, cs, band_end, first, base, wx, wy, wz)
                };
                for k in 0..3 {
                    tail[k] += u[k];
                }
            }
            let o = i - base;
            wx[o] += tail[0];
            wy[o] += tail[1];
            wz[o] += tail[2];
        }
        // Off-diagonal columns [band_end, padded) in cache blocks.
        let mut c0 = band_end;
        while c0 < padded {
            let c1 = (c0 + COL_BLOCK).min(padded);
            for i in i0..i1 {
                let row = Row::of(s, i);
                // SAFETY: as above.
                let u = unsafe {
                    row_against::<V, FREE, true>(&row, i, s, c0, c1, 0xff, base, wx, wy, wz)
                };
                let o = i - base;
                wx[o] += u[0];
                wy[o] += u[1];
                wz[o] += u[2];
            }
            c0 = c1;
        }
    }

    /// The vector version of [`super::rect_tile`] (same contract); with `FREE`, the free part
    /// of every pair too (targets and sources distinct bead sets).
    ///
    /// # Safety
    /// `V`'s features available.
    #[inline(always)]
    unsafe fn rect_tile<V: Lanes, const FREE: bool>(
        tgt: &WallSoa,
        src: &WallSoa,
        t0: usize,
        t1: usize,
        out: &mut [f64],
    ) {
        let padded = src.padded();
        for i in t0..t1 {
            let row = Row::of(tgt, i);
            let none = || (&mut [][..], &mut [][..], &mut [][..]);
            let (wx, wy, wz) = none();
            // SAFETY: `V`'s features (the contract); all columns of `src`.
            let u = unsafe {
                row_against::<V, FREE, false>(&row, usize::MAX, src, 0, padded, 0xff, 0, wx, wy, wz)
            };
            out[3 * (i - t0)..3 * (i - t0) + 3].copy_from_slice(&u);
        }
    }

    /// [`sym_tile`] on AVX2 registers (`free`: with the free part).
    ///
    /// # Safety
    /// AVX2 and FMA available.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn sym_tile_256(
        s: &WallSoa,
        i0: usize,
        i1: usize,
        base: usize,
        free: bool,
        w: [&mut [f64]; 3],
    ) {
        let [wx, wy, wz] = w;
        // SAFETY: the features of V4 are enabled here (the contract).
        unsafe {
            if free {
                sym_tile::<V4, true>(s, i0, i1, base, wx, wy, wz)
            } else {
                sym_tile::<V4, false>(s, i0, i1, base, wx, wy, wz)
            }
        }
    }

    /// [`sym_tile`] on AVX-512 registers (`free`: with the free part).
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn sym_tile_512(
        s: &WallSoa,
        i0: usize,
        i1: usize,
        base: usize,
        free: bool,
        w: [&mut [f64]; 3],
    ) {
        let [wx, wy, wz] = w;
        // SAFETY: the features of V8 are enabled here (the contract).
        unsafe {
            if free {
                sym_tile::<V8, true>(s, i0, i1, base, wx, wy, wz)
            } else {
                sym_tile::<V8, false>(s, i0, i1, base, wx, wy, wz)
            }
        }
    }

    /// [`rect_tile`] on AVX2 registers (`free`: with the free part).
    ///
    /// # Safety
    /// AVX2 and FMA available.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn rect_tile_256(
        tgt: &WallSoa,
        src: &WallSoa,
        t0: usize,
        t1: usize,
        free: bool,
        out: &mut [f64],
    ) {
        // SAFETY: the features of V4 are enabled here (the contract).
        unsafe {
            if free {
                rect_tile::<V4, true>(tgt, src, t0, t1, out)
            } else {
                rect_tile::<V4, false>(tgt, src, t0, t1, out)
            }
        }
    }

    /// [`rect_tile`] on AVX-512 registers (`free`: with the free part).
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA available.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn rect_tile_512(
        tgt: &WallSoa,
        src: &WallSoa,
        t0: usize,
        t1: usize,
        free: bool,
        out: &mut [f64],
    ) {
        // SAFETY: the features of V8 are enabled here (the contract).
        unsafe {
            if free {
                rect_tile::<V8, true>(tgt, src, t0, t1, out)
            } else {
                rect_tile::<V8, false>(tgt, src, t0, t1, out)
            }
        }
    }
}

/// Runs one symmetric tile with the kernels of `k` into the velocity buffer `buf` (three arrays
/// of `padded − base`): the image terms, and with `free` (vector paths only) the free-space
/// terms too.
fn run_sym_tile(
    k: Isa,
    free: bool,
    s: &WallSoa,
    i0: usize,
    i1: usize,
    base: usize,
    buf: &mut [f64],
) {
    let m = s.padded() - base;
    let (wx, rest) = buf.split_at_mut(m);
    let (wy, wz) = rest.split_at_mut(m);
    match k {
        // SAFETY: `k` is supported, so the CPU has these features.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { fused::sym_tile_256(s, i0, i1, base, free, [wx, wy, wz]) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { fused::sym_tile_512(s, i0, i1, base, free, [wx, wy, wz]) },
        _ => {
            assert!(!free, "the portable wall kernels have no free part");
            sym_tile(s, i0, i1, base, wx, wy, wz)
        }
    }
}

/// Runs targets `[t0, t1)` of a rectangular product with the kernels of `k` (`free` as in
/// [`run_sym_tile`]).
fn run_rect_tile(
    k: Isa,
    free: bool,
    tgt: &WallSoa,
    src: &WallSoa,
    t0: usize,
    t1: usize,
    out: &mut [f64],
) {
    match k {
        // SAFETY: `k` is supported, so the CPU has these features.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { fused::rect_tile_256(tgt, src, t0, t1, free, out) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { fused::rect_tile_512(tgt, src, t0, t1, free, out) },
        _ => {
            assert!(!free, "the portable wall kernels have no free part");
            rect_tile(tgt, src, t0, t1, out)
        }
    }
}

/// Whether `k` has the fused kernels (free and image terms in one pass).
fn fuses(k: Isa) -> bool {
    cfg!(target_arch = "x86_64") && k != Isa::Portable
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
    add_sym(k, false, wall, src, hs, viscosity, out);
}

/// The whole symmetric product above a wall on one prepared bead set (lifted centres, damped
/// forces, effective heights `hs`): `out = (M_free + ΔM) F` (overwritten; the damping of the
/// velocities is the caller's), self terms included. On the vector paths one fused pass
/// computes the free and the image term of each pair together (module `fused`); the portable
/// path runs the free product ([`crate::rpy::sym_matvec_soa_on`]) and then
/// [`add_wall_sym_matvec_on`]. Bit-identical for any number of threads.
pub fn rpb_sym_matvec_on(
    k: Isa,
    wall: &Wall,
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
    simd::assert_supported(k);
    if fuses(k) {
        out[..3 * src.n].fill(0.0);
        add_sym(k, true, wall, src, hs, viscosity, out);
    } else {
        crate::rpy::sym_matvec_soa_on(k, src, viscosity, out);
        add_sym(k, false, wall, src, hs, viscosity, out);
    }
}

/// The tiles of a symmetric product with the kernels of `k` (a supported path), the image
/// terms and with `free` the free-space terms too, added to `out` (see
/// [`add_wall_sym_matvec`]).
fn add_sym(
    k: Isa,
    free: bool,
    wall: &Wall,
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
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
            run_sym_tile(k, free, &s, i0, (i0 + tb).min(n), 0, &mut buf);
        }
        buf
    } else {
        let starts: Vec<usize> = (0..n).step_by(tb).collect();
        let bufs: Vec<Vec<f64>> = starts
            .par_iter()
            .map(|&i0| {
                let mut buf = vec![0.0; 3 * (padded - i0)];
                run_sym_tile(k, free, &s, i0, (i0 + tb).min(n), i0, &mut buf);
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
    add_rect(k, false, wall, (tgt, ht), (src, hs), viscosity, out);
}

/// The whole rectangular product above a wall, `out = (M_free + ΔM)_TS F_S` (overwritten; the
/// damping of the velocities is the caller's), for distinct prepared bead sets: targets `tgt`
/// (effective heights `ht`) and sources `src` (`hs`, forces damped). Fused on the vector paths
/// as [`rpb_sym_matvec_on`]; the portable path runs [`crate::rpy::rect_matvec_soa_on`] and then
/// [`add_wall_rect_matvec_on`].
#[allow(clippy::too_many_arguments)]
pub fn rpb_rect_matvec_on(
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
    if fuses(k) {
        out[..3 * tgt.n].fill(0.0);
        add_rect(k, true, wall, (tgt, ht), (src, hs), viscosity, out);
    } else {
        crate::rpy::rect_matvec_soa_on(k, tgt, src, viscosity, false, out);
        add_rect(k, false, wall, (tgt, ht), (src, hs), viscosity, out);
    }
}

/// The target tiles of a rectangular product with the kernels of `k` (a supported path), the
/// image terms and with `free` the free-space terms too, added to `out`.
fn add_rect(
    k: Isa,
    free: bool,
    wall: &Wall,
    (tgt, ht): (&BeadSoa, &[f64]),
    (src, hs): (&BeadSoa, &[f64]),
    viscosity: f64,
    out: &mut [f64],
) {
    let nt = tgt.n;
    if nt == 0 || src.n == 0 {
        return;
    }
    let frame = Frame::new(wall);
    let t = WallSoa::new(&frame, tgt, ht);
    let s = WallSoa::new(&frame, src, hs);
    let mut w = vec![0.0; 3 * nt];
    if nt * src.n < WALL_PARALLEL_PAIRS {
        run_rect_tile(k, free, &t, &s, 0, nt, &mut w);
    } else {
        w.par_chunks_mut(3 * RECT_TILE)
            .enumerate()
            .for_each(|(c, chunk)| {
                let t0 = c * RECT_TILE;
                run_rect_tile(k, free, &t, &s, t0, (t0 + RECT_TILE).min(nt), chunk);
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
    use crate::simd::testing::{assert_close, lcg, regimes, same_on_any_threads};

    /// Entries within `ULPS` ulp of the largest entry of the portable result (see
    /// [`assert_close`]).
    /// Measured on these sets (AVX2 and AVX-512 against portable): at most 5.1 ulp for the
    /// wall part alone, 21 for the fused whole products.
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

    /// A bead set of [`regimes`] (far, overlapping, nested and coincident pairs) above
    /// `wall`, about a quarter of the centres closer to the wall than their radius, lifted as
    /// a mobility lifts them (to their radius along the normal): the lifted bead set (random
    /// forces) and its effective heights.
    fn lifted(wall: &Wall, n: usize, spread: f64, seed: u64) -> (BeadSoa, Vec<f64>) {
        let (mut pos, radii) = regimes(n, spread, seed);
        let nv = wall.normal();
        let mut st = seed ^ 0x9e37;
        // Heights drawn anew: 0 < h < a for a quarter of the beads, above a otherwise.
        for (i, &a) in radii.iter().enumerate() {
            let h0 = wall.height(&bead(&pos, i));
            let h = if i % 4 == 1 {
                a * (0.05 + 0.9 * lcg(&mut st))
            } else {
                a + (n as f64).cbrt() * spread * lcg(&mut st)
            };
            let lift = h.max(a) - h0;
            for c in 0..3 {
                pos[3 * i + c] += lift * nv[c];
            }
        }
        let hs = wall.heights("positions", &pos).expect("above the wall");
        let f: Vec<f64> = (0..3 * n).map(|_| lcg(&mut st) - 0.5).collect();
        (BeadSoa::new(&pos, &radii, &f), hs)
    }

    /// The whole products above a wall (fused free and image terms on the vector paths)
    /// agree with the portable two-pass ones, on every RPY regime of the free part, beads
    /// lifted from below their radius, a wall normal off the axes; and give the same bits on
    /// 1, 2 and 4 threads. Bound: [`ULPS`] (measured: at most 21 ulp, for one pair under the
    /// tilted wall, whose frame rotation rounds the separation the fused path works with).
    #[test]
    fn fused_products_agree_with_the_portable_two_pass_ones() {
        let walls = [
            Wall::new([0.0; 3], [0.0, 0.0, 1.0]).unwrap(),
            Wall::new([0.3, -1.0, 0.2], [0.3, -0.2, 1.0]).unwrap(),
        ];
        for wall in &walls {
            for n in [1usize, 2, 7, 8, 9, 64, 77, 333] {
                for spread in [0.5, 2.0] {
                    let (s, h) = lifted(wall, n, spread, 11 * n as u64 + 3);
                    let nt = n.div_ceil(2);
                    let (t, ht) = lifted(wall, nt, spread, 5 * n as u64 + 1);
                    let run = |k: Isa| {
                        let sym = same_on_any_threads(&format!("{k} sym n={n}"), || {
                            let mut u = vec![7.0; 3 * n];
                            rpb_sym_matvec_on(k, wall, &s, &h, 0.8, &mut u);
                            u
                        });
                        let rect = same_on_any_threads(&format!("{k} rect n={n}"), || {
                            let mut u = vec![7.0; 3 * nt];
                            rpb_rect_matvec_on(k, wall, &t, &ht, &s, &h, 0.8, &mut u);
                            u
                        });
                        (sym, rect)
                    };
                    let (sym0, rect0) = run(Isa::Portable);
                    for k in Isa::available() {
                        let (sym, rect) = run(k);
                        let what = format!("{k} n={n} spread={spread} normal={:?}", wall.normal());
                        assert_close(&format!("{what} sym"), &sym, &sym0, ULPS);
                        assert_close(&format!("{what} rect"), &rect, &rect0, ULPS);
                    }
                }
            }
        }
    }
}
