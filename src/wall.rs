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

/// Adds the wall part of a product, `out_i += Σ_j ΔM(s_i, s_j) F_j`, for targets `tgt` and
/// sources `src` (prepared bead sets: lifted centres `s`, effective heights `ht`, `hs`, forces
/// already damped; see [`crate::mobility`]). Every pair is evaluated, the self pair of a shared
/// set included (its image term). Target rows in parallel, each summed in source order, so the
/// result does not depend on the number of threads.
pub fn add_wall_matvec(
    wall: &Wall,
    tgt: &BeadSoa,
    ht: &[f64],
    src: &BeadSoa,
    hs: &[f64],
    viscosity: f64,
    out: &mut [f64],
) {
    let nv = wall.normal;
    let row = |i: usize, o: &mut [f64]| {
        let ri = Vector3::new(tgt.x[i], tgt.y[i], tgt.z[i]);
        let mut u = Vector3::zeros();
        for (j, &hj) in hs.iter().enumerate().take(src.n) {
            let d = ri - Vector3::new(src.x[j], src.y[j], src.z[j]);
            let m = wall_correction(&d, ht[i], hj, tgt.a[i], src.a[j], &nv, viscosity);
            u += m * Vector3::new(src.fx[j], src.fy[j], src.fz[j]);
        }
        for c in 0..3 {
            o[c] += u[c];
        }
    };
    if tgt.n * src.n < WALL_PARALLEL_PAIRS {
        out.chunks_mut(3)
            .take(tgt.n)
            .enumerate()
            .for_each(|(i, o)| row(i, o));
    } else {
        out.par_chunks_mut(3)
            .take(tgt.n)
            .enumerate()
            .for_each(|(i, o)| row(i, o));
    }
}

/// Below this many pairs the wall product runs on the calling thread.
const WALL_PARALLEL_PAIRS: usize = 50_000;
