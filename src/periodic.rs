//! Periodic RPY mobility for spheres of unequal radii in a triclinic cell (SPEC §12.1–§12.2).
//!
//! # The cell
//! Three lattice vectors `L_1, L_2, L_3` (the columns of `𝕃`, volume `V = |det 𝕃|`); reciprocal
//! vectors `k_n = 2π 𝕃^{-T} n`, `n ∈ ℤ³ \ {0}`. Positions stay unwrapped; sums run over images.
//!
//! # The Ewald split (derived for this module; checked by the tests of `tests/periodic.rs`)
//! The periodic RPY tensor is the Fourier series (SPEC §12.2)
//! `M_ij = (1/ηV) Σ_{k≠0} e^{ik·r} j₀(ka_i) j₀(ka_j) (I − k̂k̂)/k²`, `r = r_i − r_j`.
//! With the far-field form factors `P_i(k) = 1 − a_i²k²/6` and Hasimoto's splitting function
//! `H(k) = (1 + k²/4ξ²) e^{−k²/4ξ²}`, it is written exactly as
//!
//! `M_ij = Σ_n [M^RPY_ij(r + n) − W_ij(r + n)] + (1/ηV) Σ_{k≠0} e^{ik·r} P_i P_j H (I − k̂k̂)/k²`,
//!
//! where `M^RPY` is the free-space RPY block of every regime (self term `I/(6πηa_i)` for the
//! bead's own image `n = 0`) and `W_ij(r) = (1/η) ∫ d³k/(2π)³ e^{ik·r} P_i P_j H (I − k̂k̂)/k²` is the
//! free-space, smooth (bounded at `r = 0`) form of the wave-space kernel. Why it is exact: for
//! `r > a_i + a_j` the free-space RPY block equals `(1 + c₁∇² + c₂∇⁴)` applied to the Oseen tensor
//! (`c₁ = (a_i²+a_j²)/6`, `c₂ = a_i²a_j²/36`; the `∇⁴` term is a derivative of a delta function), whose
//! transform is `P_i P_j (I − k̂k̂)/k²`; inside `r ≤ a_i + a_j` the RPY block differs from that form
//! by a compact function whose transform is `(j₀j₀ − P_iP_j)(I − k̂k̂)/k²`. Summing the real-space
//! kernel `M^RPY − W` over images is, by Poisson summation, the Fourier series of
//! `(j₀j₀ − P_iP_j H)(I − k̂k̂)/k²`, whose `k → 0` limit vanishes (`1 − H = O(k⁴)`); adding the
//! wave-space sum restores `j₀j₀` for every `k ≠ 0`.
//!
//! With `x = ξr`, `W = ξ[α₀ + c₁ξ²α₁ + c₂ξ⁴α₂] I + ξ[β₀ + c₁ξ²β₁ + c₂ξ⁴β₂] r̂r̂ / η`,
//!
//! * `α₀ = e^{−x²}/(4π^{3/2}) + erf x/(8πx)`, `β₀ = −e^{−x²}/(4π^{3/2}) + erf x/(8πx)`;
//! * `α₁ = (x² − 2) e^{−x²}/π^{3/2} − e^{−x²}/(2π^{3/2}x²) + erf x/(4πx³)`,
//!   `β₁ = (1 − x²) e^{−x²}/π^{3/2} + 3e^{−x²}/(2π^{3/2}x²) − 3 erf x/(4πx³)`;
//! * `α₂ = 2(2x⁴ − 11x² + 7) e^{−x²}/π^{3/2}`, `β₂ = x²(18 − 4x²) e^{−x²}/π^{3/2}`
//!
//! (derived with symbolic algebra from `∇⁴B = F⁻¹[e^{−k²/4ξ²}]`, checked against the radial
//! `k`-integrals to 1e-15). Below `x = 1` the `α, β` are taken from their Taylor series
//! (`α₀ = Σ (−1)ⁿx²ⁿ/n! · (2n+2)/((2n+1)4π^{3/2})`, `β₀ = Σ (−1)ⁿ⁺¹x²ⁿ/n! · 2n/((2n+1)4π^{3/2})`,
//! `α₁ = Σ (−1)ᵐx²ᵐ/m! · (1/(2m+3) − m − 2)/π^{3/2}`, `β₁ = Σ (−1)ᵐx²ᵐ/m! · (1 + m − 3/(2m+3))/π^{3/2}`),
//! where the closed forms cancel. For far pairs (`r ≥ a_i + a_j`, `x ≥ 1`) the real-space kernel
//! is evaluated in its `erfc` form, which decays like `e^{−x²}` without cancellation.
//!
//! The `k = 0` term is absent: velocities are relative to the cell average (SPEC §12.2).
//!
//! # This module's sums
//! Real space: every image within the cutoff `r_c` of each target, found through the cell's bins
//! (`contact::PeriodicBins`: `O(N)` candidates per target at fixed density). Wave space: the
//! direct Ewald sum over the explicit wave vectors within `k_c` (half of them, `±k` together),
//! through structure factors for the products (`O(N K)`) and per pair for the dense matrix, or
//! spectral Ewald for the products (`crate::spectral`, `O(N w³ + M log M)`). `ξ`, `r_c` and `k_c` are chosen from a requested tolerance by the
//! tails of both sums (see [`EwaldSplit::new`]); the tolerance the chosen cutoffs reach is reported.
//! Each output row is computed on its own, in a fixed order, so the results are bit-identical for
//! any number of rayon threads.

use std::f64::consts::PI;

use rayon::prelude::*;

use crate::cell::Cell;
use crate::contact::{periodic_bin_layout, PeriodicBins};
use crate::error::{check_finite, check_positive, FiberError, Result};
use crate::rpy::rpy_coefficients;
use crate::simd::{multiversion, Isa};
pub use crate::spectral::ProductTimings;

/// `π^{3/2}`.
const PI_3_2: f64 = 5.568_327_996_831_708;
/// Below this `x = ξr` the split kernel is evaluated from its Taylor series.
const SERIES_BELOW: f64 = 1.0;
/// Smallest tolerance that can be asked for (round-off sets the floor of the sums).
pub const MIN_TOLERANCE: f64 = 1e-15;
/// Default tolerance of the split, relative to the largest bead's self mobility.
pub const DEFAULT_TOLERANCE: f64 = 1e-12;

/// Coefficients `(A, B)` of the smooth wave-space kernel `W = A I + B r̂r̂` at `x = ξr`, in units
/// of `ξ/η` with `c₁ξ²`, `c₂ξ⁴` folded in by the caller: returns `(α₀, α₁, α₂, β₀, β₁, β₂)`.
fn split_parts(x: f64) -> [f64; 6] {
    let x2 = x * x;
    let e = (-x2).exp();
    let a2 = 2.0 * (2.0 * x2 * x2 - 11.0 * x2 + 7.0) * e / PI_3_2;
    let b2 = x2 * (18.0 - 4.0 * x2) * e / PI_3_2;
    if x < SERIES_BELOW {
        let (mut a0, mut b0, mut a1, mut b1) = (0.0, 0.0, 0.0, 0.0);
        // term = (−1)ⁿ x²ⁿ / n!
        let mut term = 1.0;
        for n in 0..40 {
            let nf = n as f64;
            a0 += term * (2.0 * nf + 2.0) / (2.0 * nf + 1.0);
            b0 -= term * 2.0 * nf / (2.0 * nf + 1.0);
            a1 += term * (1.0 / (2.0 * nf + 3.0) - nf - 2.0);
            b1 += term * (1.0 + nf - 3.0 / (2.0 * nf + 3.0));
            term *= -x2 / (nf + 1.0);
            if term.abs() < 1e-18 {
                break;
            }
        }
        let q = 4.0 * PI_3_2;
        [a0 / q, a1 / PI_3_2, a2, b0 / q, b1 / PI_3_2, b2]
    } else {
        let erf = libm::erf(x);
        let g = e / PI_3_2;
        let a0 = 0.25 * g + erf / (8.0 * PI * x);
        let b0 = -0.25 * g + erf / (8.0 * PI * x);
        let a1 = (x2 - 2.0) * g - g / (2.0 * x2) + erf / (4.0 * PI * x2 * x);
        let b1 = (1.0 - x2) * g + 1.5 * g / x2 - 3.0 * erf / (4.0 * PI * x2 * x);
        [a0, a1, a2, b0, b1, b2]
    }
}

/// The smooth wave-space kernel `W_ij(r) = A I + B r̂r̂` of the split (module doc), for radii
/// `a_i, a_j`, splitting parameter `ξ` and viscosity `η`. Bounded at `r = 0`, where `B = 0`.
pub fn wave_kernel(r: f64, ai: f64, aj: f64, xi: f64, viscosity: f64) -> (f64, f64) {
    let c1 = (ai * ai + aj * aj) / 6.0 * xi * xi;
    let c2 = ai * ai * aj * aj / 36.0 * xi.powi(4);
    let [a0, a1, a2, b0, b1, b2] = split_parts(xi * r);
    let s = xi / viscosity;
    (s * (a0 + c1 * a1 + c2 * a2), s * (b0 + c1 * b1 + c2 * b2))
}

/// The real-space kernel `M^RPY − W = f I + g r̂r̂` of a pair at distance `r > 0` (every RPY
/// regime), summed over images by the periodic products.
pub fn real_space_coefficients(r: f64, ai: f64, aj: f64, xi: f64, viscosity: f64) -> (f64, f64) {
    let x = xi * r;
    if r >= ai + aj && x >= SERIES_BELOW {
        // erfc form: no cancellation between the RPY block and W.
        let c1 = (ai * ai + aj * aj) / 6.0 * xi * xi;
        let c2 = ai * ai * aj * aj / 36.0 * xi.powi(4);
        let x2 = x * x;
        let g = (-x2).exp() / PI_3_2;
        let erfc = libm::erfc(x);
        let a0 = erfc / (8.0 * PI * x) - 0.25 * g;
        let b0 = erfc / (8.0 * PI * x) + 0.25 * g;
        let a1 = erfc / (4.0 * PI * x2 * x) - (x2 - 2.0) * g + g / (2.0 * x2);
        let b1 = -3.0 * erfc / (4.0 * PI * x2 * x) - (1.0 - x2) * g - 1.5 * g / x2;
        let a2 = 2.0 * (2.0 * x2 * x2 - 11.0 * x2 + 7.0) * g;
        let b2 = x2 * (18.0 - 4.0 * x2) * g;
        let s = xi / viscosity;
        return (s * (a0 + c1 * a1 - c2 * a2), s * (b0 + c1 * b1 - c2 * b2));
    }
    let (f, g) = rpy_coefficients(r, ai, aj, viscosity);
    let (wa, wb) = wave_kernel(r, ai, aj, xi, viscosity);
    (f - wa, g - wb)
}

/// The real-space self term `1/(6πηa) − W_ii(0)` (its `I` coefficient).
pub fn real_space_self(a: f64, xi: f64, viscosity: f64) -> f64 {
    1.0 / (6.0 * PI * viscosity * a) - wave_kernel(0.0, a, a, xi, viscosity).0
}

/// Polynomial degree of each interval of [`RealTable`].
const TABLE_DEGREE: usize = 7;
/// Coefficients per interval and power: the six kernel parts, padded to eight lanes.
const TABLE_LANES: usize = 8;
/// The table starts at `ξr = 0.5` (the `erfc` form has no cancellation there; closer pairs,
/// few, take the exact kernel).
const TABLE_FROM_X: f64 = 0.5;
/// Most intervals of a [`RealTable`] (beyond, the exact kernel is used).
const TABLE_MAX_INTERVALS: usize = 1 << 14;

/// The real-space kernel of far pairs (`r ≥ a_i + a_j`, `ξr ≥ 1/2`) tabulated in `u = r²` for one
/// split: with `c₁ = (a_i² + a_j²)ξ²/6`, `c₂ = a_i²a_j²ξ⁴/36`, the block is `f I + G v vᵀ` with
/// `f = T₀ + c₁T₁ − c₂T₂` and `G = g/r² = T₃ + c₁T₄ − c₂T₅`, the six `T` functions of `u` alone
/// (the `erfc` form of [`real_space_coefficients`]). Each of `n` equal intervals of
/// `[u₀, u₁] = [1/(4ξ²), r_c²]` holds the interpolant of degree 7 at Chebyshev points in a local
/// variable `τ ∈ [−1, 1]`, in powers of `τ`. Built only where its error, checked against the exact
/// kernel between the nodes, is below a hundredth of the tolerance times `1/(6πη a_max)`.
#[derive(Debug, Clone)]
struct RealTable {
    u0: f64,
    inv_h: f64,
    intervals: usize,
    /// `[interval][power][lane]`.
    coef: Vec<[f64; TABLE_LANES]>,
}

/// The six parts `T₀ … T₅` of the far-pair kernel at `u = r²` ([`RealTable`]).
fn far_parts(u: f64, xi: f64, viscosity: f64) -> [f64; 6] {
    let r = u.sqrt();
    let x = xi * r;
    let x2 = x * x;
    let g = (-x2).exp() / PI_3_2;
    let erfc = libm::erfc(x);
    let s = xi / viscosity;
    let a0 = erfc / (8.0 * PI * x) - 0.25 * g;
    let b0 = erfc / (8.0 * PI * x) + 0.25 * g;
    let a1 = erfc / (4.0 * PI * x2 * x) - (x2 - 2.0) * g + g / (2.0 * x2);
    let b1 = -3.0 * erfc / (4.0 * PI * x2 * x) - (1.0 - x2) * g - 1.5 * g / x2;
    let a2 = 2.0 * (2.0 * x2 * x2 - 11.0 * x2 + 7.0) * g;
    let b2 = x2 * (18.0 - 4.0 * x2) * g;
    [s * a0, s * a1, s * a2, s * b0 / u, s * b1 / u, s * b2 / u]
}

impl RealTable {
    /// The table for `ξ`, `r_c`, `η`, whose worst error in `f` and `g = G r²` for any pair of
    /// radii up to `a_max` is at most `bound`; `None` if that takes more than
    /// [`TABLE_MAX_INTERVALS`] intervals or the range is empty.
    fn new(xi: f64, r_cut: f64, a_max: f64, viscosity: f64, bound: f64) -> Option<Self> {
        let u0 = TABLE_FROM_X * TABLE_FROM_X / (xi * xi);
        let u1 = r_cut * r_cut;
        if u1.partial_cmp(&u0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let c1 = 2.0 * a_max * a_max * xi * xi / 6.0;
        let c2 = (a_max * xi).powi(4) / 36.0;
        // Start at 4 intervals per unit of ξ²u; double until the check passes.
        let mut intervals = (((u1 - u0) * xi * xi * 4.0).ceil() as usize).max(4);
        while intervals <= TABLE_MAX_INTERVALS {
            let table = Self::build(u0, u1, intervals, xi, viscosity);
            let h = (u1 - u0) / intervals as f64;
            let mut worst: f64 = 0.0;
            for k in 0..intervals {
                for q in 0..16 {
                    let u = u0 + h * (k as f64 + (q as f64 + 0.5) / 16.0);
                    let t = table.parts(u);
                    let e = far_parts(u, xi, viscosity);
                    let df =
                        (t[0] - e[0]).abs() + c1 * (t[1] - e[1]).abs() + c2 * (t[2] - e[2]).abs();
                    let dg =
                        ((t[3] - e[3]).abs() + c1 * (t[4] - e[4]).abs() + c2 * (t[5] - e[5]).abs())
                            * u;
                    worst = worst.max(df).max(dg);
                }
            }
            if worst <= bound {
                return Some(table);
            }
            intervals *= 2;
        }
        None
    }

    fn build(u0: f64, u1: f64, intervals: usize, xi: f64, viscosity: f64) -> Self {
        const P: usize = TABLE_DEGREE + 1;
        let h = (u1 - u0) / intervals as f64;
        // Chebyshev points τ_q and the Vandermonde inverse (monomials of τ) once.
        let tau: [f64; P] = std::array::from_fn(|q| (PI * (q as f64 + 0.5) / P as f64).cos());
        let inv = vandermonde_inverse(&tau);
        let mut coef = vec![[0.0; TABLE_LANES]; intervals * P];
        for k in 0..intervals {
            let vals: [[f64; 6]; P] = std::array::from_fn(|q| {
                far_parts(u0 + h * (k as f64 + 0.5 * (tau[q] + 1.0)), xi, viscosity)
            });
            for p in 0..P {
                for l in 0..6 {
                    coef[k * P + p][l] = (0..P).map(|q| inv[p][q] * vals[q][l]).sum();
                }
            }
        }
        RealTable {
            u0,
            inv_h: 1.0 / h,
            intervals,
            coef,
        }
    }

    /// `T₀ … T₅` at `u ∈ [u₀, u₁]` (lanes 6, 7 unused).
    #[inline(always)]
    fn parts(&self, u: f64) -> [f64; TABLE_LANES] {
        const P: usize = TABLE_DEGREE + 1;
        let t = (u - self.u0) * self.inv_h;
        let k = (t as usize).min(self.intervals - 1);
        let tau = 2.0 * (t - k as f64) - 1.0;
        let c = &self.coef[k * P..k * P + P];
        let mut acc = c[P - 1];
        for p in (0..P - 1).rev() {
            for l in 0..TABLE_LANES {
                acc[l] = acc[l] * tau + c[p][l];
            }
        }
        acc
    }
}

/// The inverse of the Vandermonde matrix `V[q][p] = τ_qᵖ` (Gauss–Jordan with partial pivoting;
/// small and well conditioned at Chebyshev points): `coef_p = Σ_q inv[p][q] value_q`.
fn vandermonde_inverse<const P: usize>(tau: &[f64; P]) -> [[f64; P]; P] {
    let mut a: [[f64; P]; P] =
        std::array::from_fn(|q| std::array::from_fn(|p| tau[q].powi(p as i32)));
    let mut inv: [[f64; P]; P] =
        std::array::from_fn(|i| std::array::from_fn(|j| f64::from(u8::from(i == j))));
    for col in 0..P {
        let piv = (col..P)
            .max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        inv.swap(col, piv);
        let d = a[col][col];
        for j in 0..P {
            a[col][j] /= d;
            inv[col][j] /= d;
        }
        for row in 0..P {
            if row != col {
                let m = a[row][col];
                for j in 0..P {
                    a[row][j] -= m * a[col][j];
                    inv[row][j] -= m * inv[col][j];
                }
            }
        }
    }
    inv
}

/// One wave vector of the direct sum with its weight `2 H(k) / (η V k²)` (the factor 2 counts
/// `−k` with `k`).
#[derive(Debug, Clone, Copy)]
struct Wave {
    /// Integer coordinates: `k = 2π 𝕃^{-T} n`.
    n: [i64; 3],
    k: [f64; 3],
    k2: f64,
    weight: f64,
}

/// How the wave-space sum of the products is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaveMethod {
    /// The explicit wave vectors: `O(N K)` per product.
    Direct,
    /// Spectral Ewald ([`crate::spectral`]): `O(N w³ + M log M)` per product.
    Spectral,
}

/// An Ewald split of the periodic RPY sums for one cell: `ξ`, the cutoffs, the images and wave
/// vectors they keep, and the tolerance they reach (SPEC §12.2).
#[derive(Debug, Clone)]
pub struct EwaldSplit {
    cell: Cell,
    xi: f64,
    r_cut: f64,
    k_cut: f64,
    viscosity: f64,
    a_max: f64,
    tolerance: f64,
    reached: f64,
    waves: Vec<Wave>,
    spectral: Option<crate::spectral::SpectralGrid>,
    /// The far-pair kernel of the products, where accurate enough ([`RealTable`]).
    table: Option<RealTable>,
}

/// `∫_{lo}^{∞} f`, by composite Simpson over `[lo, lo + span]` (the integrands decay like
/// Gaussians; `span` covers the tail to far below round-off).
fn tail_integral(lo: f64, span: f64, f: impl Fn(f64) -> f64) -> f64 {
    let n = 240;
    let h = span / n as f64;
    let mut s = f(lo) + f(lo + span);
    for i in 1..n {
        let w = if i % 2 == 1 { 4.0 } else { 2.0 };
        s += w * f(lo + i as f64 * h);
    }
    s * h / 3.0
}

/// The spectral window's error as a share of the tolerance (`w = 8` at 1e-6; a share of 1,
/// `w = 7`, measured 7.5e-7 of the largest velocity at 10⁴ beads: too close).
const WINDOW_SHARE: f64 = 0.1;

/// How many times the rms error of a product's velocities its largest error is taken to be
/// (the largest of `N` nearly Gaussian errors; the measured errors relative to the largest
/// velocity are smaller still, docs/periodic.md).
const MAX_OVER_RMS: f64 = 2.0;

/// The rms error of the velocities of a product cut at `x_c = ξ r_c` in real space, for forces
/// of unit rms size on `density` beads per unit volume, relative to `1/(6πη a)`:
/// `√(ρ ∫_{r_c}^∞ 4πr² (2f² + (f+g)²)/3 dr)` with `f, g` the real-space kernel of two beads of
/// radius `a` (the dropped terms of a bead's velocity are a sum of `ρ 4πr² dr` random terms).
fn real_tail(x_c: f64, xi: f64, a: f64, density: f64) -> f64 {
    let integrand = |x: f64| {
        let r = x / xi;
        let (f, g) = real_space_coefficients(r, a, a, xi, 1.0);
        4.0 * PI * r * r * (2.0 * f * f + (f + g) * (f + g)) / 3.0 / xi
    };
    (density * tail_integral(x_c, 6.0, integrand)).sqrt() * 6.0 * PI * a
}

/// The rms error of the velocities of a product whose wave-space sum is cut at `k_c = 2ξκ_c`,
/// as [`real_tail`]: `√(ρ ∫_{k_c}^∞ (k²/2π²) (2/3) (P² H / k²)² dk)` with `P = 1 + a²k²/6`
/// (the dropped modes of a bead's velocity, `V d³k/(2π)³` of them, each a sum of `N` random
/// terms of size `P² H/(V k²)`).
fn wave_tail(kappa_c: f64, xi: f64, a: f64, density: f64) -> f64 {
    let integrand = |kappa: f64| {
        let k = 2.0 * xi * kappa;
        let p = 1.0 + a * a * k * k / 6.0;
        let m = p * p * (1.0 + kappa * kappa) * (-kappa * kappa).exp() / (k * k);
        k * k / (2.0 * PI * PI) * (2.0 / 3.0) * m * m * 2.0 * xi
    };
    (density * tail_integral(kappa_c, 6.0, integrand)).sqrt() * 6.0 * PI * a
}

/// Smallest `x ∈ [lo, hi]` with `tail(x) ≤ target` (bisection; `tail` decreasing).
fn smallest_cut(target: f64, lo: f64, hi: f64, tail: impl Fn(f64) -> f64) -> f64 {
    let (mut lo, mut hi) = (lo, hi);
    if tail(lo) <= target {
        return lo;
    }
    for _ in 0..44 {
        let mid = 0.5 * (lo + hi);
        if tail(mid) <= target {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

impl EwaldSplit {
    /// The split for `n_beads` beads of radii up to `a_max` in `cell`, with the wave-space
    /// method and the splitting parameter `ξ` that minimise the estimated cost of one product
    /// ([`EwaldSplit::with_method`] for each method, the cheaper kept). The cutoffs come from
    /// `tolerance` and the density `n_beads / V`: the estimated largest error of a product's
    /// velocities ([`Self::tolerance_reached`]) at most `tolerance` times `F_rms/(6πη a_max)`,
    /// `F_rms` the rms size of the forces (each sum's dropped terms estimated as random sums,
    /// their rms error times 2 for the largest).
    ///
    /// # Errors
    /// `tolerance` outside `[1e-15, 0.1]`, `a_max` or `viscosity` not finite and positive.
    pub fn new(
        cell: &Cell,
        n_beads: usize,
        a_max: f64,
        viscosity: f64,
        tolerance: f64,
    ) -> Result<Self> {
        Self::check(a_max, viscosity, tolerance)?;
        let direct = Self::best_xi(cell, n_beads, a_max, tolerance, WaveMethod::Direct);
        let spectral = Self::best_xi(cell, n_beads, a_max, tolerance, WaveMethod::Spectral);
        let (method, xi) = if spectral.0 < direct.0 {
            (WaveMethod::Spectral, spectral.1)
        } else {
            (WaveMethod::Direct, direct.1)
        };
        Ok(Self::with_xi_for(cell, xi, n_beads, a_max, viscosity, tolerance)?.using(method))
    }

    /// The split with a given wave-space `method` and the `ξ` that minimises its estimated cost
    /// per product (nanoseconds of wall time, measured with `benches/periodic.rs` on a 2-core
    /// AMD EPYC with AVX-512, both threads): real space 10 per candidate pair of the bins
    /// ([`PeriodicBins`]), direct wave sum 40 per bead and wave vector, spectral Ewald 14 per
    /// bead and window point (`w³`, spreading and interpolation) plus 5.5 per grid point and
    /// `log₂` of the grid size (six pruned 3D FFTs).
    ///
    /// # Errors
    /// As [`EwaldSplit::new`].
    pub fn with_method(
        cell: &Cell,
        n_beads: usize,
        a_max: f64,
        viscosity: f64,
        tolerance: f64,
        method: WaveMethod,
    ) -> Result<Self> {
        Self::check(a_max, viscosity, tolerance)?;
        let (_, xi) = Self::best_xi(cell, n_beads, a_max, tolerance, method);
        Ok(Self::with_xi_for(cell, xi, n_beads, a_max, viscosity, tolerance)?.using(method))
    }

    /// `(cost, ξ)` of the cheapest `ξ` on a geometric grid for `method` (see [`Self::with_method`]).
    fn best_xi(
        cell: &Cell,
        n_beads: usize,
        a_max: f64,
        tolerance: f64,
        method: WaveMethod,
    ) -> (f64, f64) {
        let length = cell.volume().cbrt();
        let n = n_beads.max(1) as f64;
        let mut best = (f64::INFINITY, 1.0 / length);
        for step in 0..=60 {
            // ξ L from 0.5 to about 230, and never so large that ξ a_max exceeds 4.
            let xi = 0.5 * 2f64.powf(step as f64 / 6.8) / length;
            if xi * a_max > 4.0 {
                break;
            }
            let (r_cut, k_cut) = Self::cutoffs(cell, xi, n_beads, a_max, tolerance);
            let (counts, reach) = periodic_bin_layout(cell, r_cut);
            let visited: f64 = (0..3)
                .map(|a| (2 * reach[a] + 1) as f64 / counts[a] as f64)
                .product();
            let real = 10.0 * n * n * visited.min(f64::MAX);
            let wave = match method {
                WaveMethod::Direct => {
                    let waves = cell.volume() * k_cut.powi(3) / (12.0 * PI * PI);
                    40.0 * n * waves
                }
                WaveMethod::Spectral => {
                    let (shape, width) =
                        crate::spectral::grid_shape(cell, k_cut, WINDOW_SHARE * tolerance);
                    let points = (shape[0] * shape[1] * shape[2]) as f64;
                    14.0 * n * (width as f64).powi(3) + 5.5 * points * points.log2()
                }
            };
            if real + wave < best.0 {
                best = (real + wave, xi);
            }
        }
        best
    }

    /// The split with a given `ξ` (1/length), cutoffs from `tolerance` as in [`EwaldSplit::new`]
    /// for one bead in the cell ([`Self::with_xi_for`] for the density of `N` beads).
    ///
    /// # Errors
    /// As [`EwaldSplit::new`], and `xi` not finite and positive.
    pub fn with_xi(
        cell: &Cell,
        xi: f64,
        a_max: f64,
        viscosity: f64,
        tolerance: f64,
    ) -> Result<Self> {
        Self::with_xi_for(cell, xi, 1, a_max, viscosity, tolerance)
    }

    /// The split with a given `ξ` (1/length) for `n_beads` beads, cutoffs from `tolerance` as
    /// in [`EwaldSplit::new`].
    ///
    /// # Errors
    /// As [`EwaldSplit::with_xi`].
    pub fn with_xi_for(
        cell: &Cell,
        xi: f64,
        n_beads: usize,
        a_max: f64,
        viscosity: f64,
        tolerance: f64,
    ) -> Result<Self> {
        Self::check(a_max, viscosity, tolerance)?;
        if !(xi.is_finite() && xi > 0.0) {
            return Err(FiberError::invalid(
                "ewald.xi",
                format!("must be finite and > 0, got {xi}"),
            ));
        }
        let (r_cut, k_cut) = Self::cutoffs(cell, xi, n_beads, a_max, tolerance);
        let density = n_beads.max(1) as f64 / cell.volume();
        let reached = MAX_OVER_RMS
            * real_tail(xi * r_cut, xi, a_max, density).hypot(wave_tail(
                k_cut / (2.0 * xi),
                xi,
                a_max,
                density,
            ));
        let volume = cell.volume();
        let waves = cell
            .half_waves_within(k_cut)
            .into_iter()
            .map(|(n, k)| {
                let k2 = k[0] * k[0] + k[1] * k[1] + k[2] * k[2];
                let q = k2 / (4.0 * xi * xi);
                let weight = 2.0 * (1.0 + q) * (-q).exp() / (viscosity * volume * k2);
                Wave { n, k, k2, weight }
            })
            .collect();
        Ok(EwaldSplit {
            cell: cell.clone(),
            xi,
            r_cut,
            k_cut,
            viscosity,
            a_max,
            tolerance,
            reached,
            waves,
            spectral: None,
            table: RealTable::new(
                xi,
                r_cut,
                a_max,
                viscosity,
                0.01 * tolerance / (6.0 * PI * viscosity * a_max),
            ),
        })
    }

    /// The same split with its products' wave-space sum computed by `method` (the dense
    /// matrix always uses the explicit wave vectors).
    pub fn using(mut self, method: WaveMethod) -> Self {
        self.spectral = match method {
            WaveMethod::Direct => None,
            WaveMethod::Spectral => Some(crate::spectral::SpectralGrid::new(
                &self.cell,
                self.xi,
                self.k_cut,
                self.viscosity,
                WINDOW_SHARE * self.tolerance,
            )),
        };
        self
    }

    /// The spectral grid's shape, `None` for the direct method.
    pub fn grid_shape(&self) -> Option<[usize; 3]> {
        self.spectral.as_ref().map(|g| g.shape())
    }

    /// The products' wave-space method.
    pub fn method(&self) -> WaveMethod {
        if self.spectral.is_some() {
            WaveMethod::Spectral
        } else {
            WaveMethod::Direct
        }
    }

    fn check(a_max: f64, viscosity: f64, tolerance: f64) -> Result<()> {
        check_positive("radii", &[a_max])?;
        check_positive("viscosity", &[viscosity])?;
        if !(tolerance.is_finite() && (MIN_TOLERANCE..=0.1).contains(&tolerance)) {
            return Err(FiberError::invalid(
                "ewald_tolerance",
                format!("must be in [{MIN_TOLERANCE:e}, 0.1], got {tolerance}"),
            ));
        }
        Ok(())
    }

    /// `(r_c, k_c)` whose rms tails are each at most `tolerance / (2√2)` (their sum in
    /// quadrature, times 2, at most `tolerance`).
    fn cutoffs(cell: &Cell, xi: f64, n_beads: usize, a_max: f64, tolerance: f64) -> (f64, f64) {
        let density = n_beads.max(1) as f64 / cell.volume();
        let target = tolerance / (MAX_OVER_RMS * std::f64::consts::SQRT_2);
        let x_c = smallest_cut(target, 0.5, 12.0, |x| real_tail(x, xi, a_max, density));
        let kappa_c = smallest_cut(target, 0.5, 12.0, |kappa| {
            wave_tail(kappa, xi, a_max, density)
        });
        (x_c / xi, 2.0 * xi * kappa_c)
    }

    /// The splitting parameter `ξ` (1/length).
    pub fn xi(&self) -> f64 {
        self.xi
    }
    /// The real-space cutoff `r_c` (length).
    pub fn r_cut(&self) -> f64 {
        self.r_cut
    }
    /// The wave-space cutoff `k_c` (1/length).
    pub fn k_cut(&self) -> f64 {
        self.k_cut
    }
    /// The tolerance asked for.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
    /// The estimated largest error of a product's velocities from the truncated sums, relative
    /// to `F_rms/(6πη a_max)` (`F_rms` the rms force) at the density the split was made for
    /// ([`Self::new`]); at most the requested tolerance. Spectral Ewald's window adds at most a
    /// tenth of the tolerance.
    pub fn tolerance_reached(&self) -> f64 {
        self.reached
    }
    /// Number of wave vectors kept (one of each `±k` pair).
    pub fn wave_count(&self) -> usize {
        self.waves.len()
    }
    /// The cell.
    pub fn cell(&self) -> &Cell {
        &self.cell
    }

    fn check_beads(&self, positions: &[f64], radii: &[f64]) -> Result<()> {
        crate::rpy::check_beads("positions", positions, "radii", radii)?;
        if let Some(k) = radii.iter().position(|&a| a > self.a_max * (1.0 + 1e-12)) {
            return Err(FiberError::invalid(
                "radii",
                format!(
                    "entry {k} is {}, larger than the split's largest radius {}",
                    radii[k], self.a_max
                ),
            ));
        }
        Ok(())
    }

    /// Calls `visit(j, v, f, g)` for every image of every source bead `j` within `r_c` of the
    /// target at `r` (radius `a`; `own`: its index among the sources when targets and sources
    /// are one set), with the separation `v = r − (r_j + 𝕃n)` and the real-space block
    /// `f I + g v vᵀ` of that image, in the bins' fixed order.
    fn for_each_image(
        &self,
        bins: &PeriodicBins,
        r: &[f64; 3],
        a: f64,
        source_radii: &[f64],
        own: Option<usize>,
        mut visit: impl FnMut(usize, [f64; 3], f64, f64),
    ) {
        let rc2 = self.r_cut * self.r_cut;
        bins.for_each_within(r, |j, v| {
            let r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            if r2 <= rc2 {
                let (f, g) = self.image_coefficients(r2, a, source_radii[j], own == Some(j));
                visit(j, v, f, g);
            }
        });
    }

    /// The real-space block `f I + g v vᵀ` of one image at separation `v` with `r2 = |v|²`, as
    /// `(f, g)` (`g` divided by `r2` already); `self_pair`: the bead's own image (its self term).
    fn image_coefficients(&self, r2: f64, ai: f64, aj: f64, self_pair: bool) -> (f64, f64) {
        if r2 == 0.0 {
            let s = if self_pair {
                real_space_self(ai, self.xi, self.viscosity)
            } else {
                // Two distinct beads at the same point: the RPY block of r → 0 (regime III).
                rpy_coefficients(0.0, ai, aj, self.viscosity).0
                    - wave_kernel(0.0, ai, aj, self.xi, self.viscosity).0
            };
            return (s, 0.0);
        }
        let (f, g) = real_space_coefficients(r2.sqrt(), ai, aj, self.xi, self.viscosity);
        (f, g / r2)
    }

    /// The dense periodic mobility `M^per` (3N × 3N, row-major), rows in parallel.
    ///
    /// # Errors
    /// Positions or radii invalid (lengths, finiteness, radii above the split's `a_max`).
    pub fn matrix(&self, positions: &[f64], radii: &[f64]) -> Result<Vec<f64>> {
        self.check_beads(positions, radii)?;
        self.dense((positions, radii), (positions, radii), true)
    }

    /// The dense block `M^per(targets, sources)` between two distinct bead sets (3N_T × 3N_S,
    /// row-major), rows in parallel: the off-diagonal block of [`Self::matrix`] of their union.
    ///
    /// # Errors
    /// Either set invalid (lengths, finiteness, radii above the split's `a_max`).
    pub fn matrix_rect(
        &self,
        target_positions: &[f64],
        target_radii: &[f64],
        source_positions: &[f64],
        source_radii: &[f64],
    ) -> Result<Vec<f64>> {
        self.check_beads(target_positions, target_radii)?;
        self.check_beads(source_positions, source_radii)?;
        self.dense(
            (target_positions, target_radii),
            (source_positions, source_radii),
            false,
        )
    }

    /// The dense block of [`Self::matrix`] / [`Self::matrix_rect`] (`same`: targets are the
    /// sources, each bead's own image is its self term).
    fn dense(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64]),
        same: bool,
    ) -> Result<Vec<f64>> {
        let (nt, ns) = (targets.1.len(), sources.1.len());
        let mut out =
            crate::rpy::dense_buffer_rect("the periodic mobility matrix", 3 * nt, 3 * ns)?;
        self.dense_into(targets, sources, same, &mut out);
        Ok(out)
    }

    /// [`Self::dense`] into `out` (row-major `3N_T × 3N_S`, overwritten): real space over the
    /// images pair by pair, wave space by matrix products. With `P_i(k) = 1 − a_i²k²/6`, the
    /// wave part of block `(i, j)`, component `(a, b)`, is
    /// `Σ_k w_k (δ_ab − k_a k_b/k²) P_i P_j (cos_i cos_j + sin_i sin_j)` (the phases of `k·r`),
    /// so each of the six components is `A_i diag(g_ab) B_jᵀ` with `A = P_i [cos | sin]` over
    /// the targets and `B` likewise over the sources: six products of `16 × 2K` by `2K × N_S`
    /// per block of sixteen target rows (faer, each sequential, the blocks in parallel: the
    /// same sums in the same order for any number of threads).
    fn dense_into(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64]),
        same: bool,
        out: &mut [f64],
    ) {
        use faer::linalg::matmul::matmul;
        use faer::{Accum, Mat, Par};
        const ROWS: usize = 16;
        let ((tp, ta), (sp, sa)) = (targets, sources);
        let (nt, ns) = (ta.len(), sa.len());
        if nt == 0 || ns == 0 {
            return;
        }
        let nk = self.waves.len();
        // cos(k·r), sin(k·r) for every wave and bead.
        let src_phases = self.phases(sp);
        let tgt_phases = if same { None } else { Some(self.phases(tp)) };
        let tgt_phases = tgt_phases.as_deref().unwrap_or(&src_phases);
        let form = |a: f64, w: usize| 1.0 - a * a * self.waves[w].k2 / 6.0;
        // B = P_j [cos | sin] over the sources (N_S × 2K).
        let b = Mat::<f64>::from_fn(ns, 2 * nk, |j, c| {
            let w = c % nk;
            let (cs, sn) = src_phases[w * ns + j];
            form(sa[j], w) * if c < nk { cs } else { sn }
        });
        // g_ab(k) = w_k (δ_ab − k_a k_b/k²) for (00, 01, 02, 11, 12, 22).
        const COMPONENTS: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];
        let g: Vec<[f64; 6]> = self
            .waves
            .iter()
            .map(|wave| {
                COMPONENTS.map(|(a, c)| {
                    let delta = if a == c { 1.0 } else { 0.0 };
                    wave.weight * (delta - wave.k[a] * wave.k[c] / wave.k2)
                })
            })
            .collect();
        let bins = PeriodicBins::new(&self.cell, sp, self.r_cut);
        out.par_chunks_mut(9 * ns * ROWS)
            .enumerate()
            .for_each(|(chunk, rows)| {
                let i0 = ROWS * chunk;
                let m = rows.len() / (9 * ns);
                // The wave part of these rows, one matrix per component (m × N_S).
                let waves: Vec<Mat<f64>> = (0..6)
                    .map(|comp| {
                        let a = Mat::<f64>::from_fn(m, 2 * nk, |r, c| {
                            let (i, w) = (i0 + r, c % nk);
                            let (cs, sn) = tgt_phases[w * nt + i];
                            g[w][comp] * form(ta[i], w) * if c < nk { cs } else { sn }
                        });
                        let mut prod = Mat::<f64>::zeros(m, ns);
                        if nk > 0 {
                            matmul(
                                prod.as_mut(),
                                Accum::Replace,
                                a.as_ref(),
                                b.transpose(),
                                1.0,
                                Par::Seq,
                            );
                        }
                        prod
                    })
                    .collect();
                for r in 0..m {
                    let i = i0 + r;
                    let ri = [tp[3 * i], tp[3 * i + 1], tp[3 * i + 2]];
                    let own = if same { Some(i) } else { None };
                    // Row i's blocks (m00, m01, m02, m11, m12, m22): real space over the images.
                    let mut blocks = vec![[0.0; 6]; ns];
                    self.for_each_image(&bins, &ri, ta[i], sa, own, |j, v, f, g| {
                        let m = &mut blocks[j];
                        m[0] += f + g * v[0] * v[0];
                        m[1] += g * v[0] * v[1];
                        m[2] += g * v[0] * v[2];
                        m[3] += f + g * v[1] * v[1];
                        m[4] += g * v[1] * v[2];
                        m[5] += f + g * v[2] * v[2];
                    });
                    let row = &mut rows[9 * ns * r..9 * ns * (r + 1)];
                    for (j, m) in blocks.iter_mut().enumerate() {
                        for (comp, v) in m.iter_mut().enumerate() {
                            *v += waves[comp][(r, j)];
                        }
                        let full = [m[0], m[1], m[2], m[1], m[3], m[4], m[2], m[4], m[5]];
                        for a in 0..3 {
                            for b in 0..3 {
                                row[a * 3 * ns + 3 * j + b] = full[3 * a + b];
                            }
                        }
                    }
                }
            });
    }

    /// `(cos, sin)(k·r_j)` for every wave (rows) and bead `j` (columns): `k·r = n·θ` with
    /// `θ = 2π 𝕃⁻¹ r` the bead's fractional coordinates times 2π, so each phase is the product
    /// of three one-dimensional ones `e^{i n_d θ_d}`, taken from per-bead tables of
    /// `e^{i m θ_d}`, `0 ≤ m ≤ max |n_d|` (a few dozen `sin_cos` per bead instead of one per
    /// wave vector). Deterministic for any number of threads.
    fn phases(&self, positions: &[f64]) -> Vec<(f64, f64)> {
        let n = positions.len() / 3;
        let mut out = vec![(0.0, 0.0); self.waves.len() * n];
        if n == 0 || self.waves.is_empty() {
            return out;
        }
        let inv = self.cell.inverse();
        let bound = |d: usize| self.waves.iter().map(|w| w.n[d].unsigned_abs()).max();
        let bounds = [0, 1, 2].map(|d| bound(d).unwrap_or(0) as usize);
        // tables[d][m * n + j] = e^{i m θ_d(j)}.
        let tables: Vec<Vec<(f64, f64)>> = (0..3)
            .map(|d| {
                let mut t = vec![(1.0, 0.0); (bounds[d] + 1) * n];
                t[n..].par_chunks_mut(n).enumerate().for_each(|(m, row)| {
                    let m = (m + 1) as f64;
                    for (j, p) in row.iter_mut().enumerate() {
                        let r = &positions[3 * j..3 * j + 3];
                        let s = inv[d][0] * r[0] + inv[d][1] * r[1] + inv[d][2] * r[2];
                        let (si, c) = (2.0 * PI * m * s).sin_cos();
                        *p = (c, si);
                    }
                });
                t
            })
            .collect();
        out.par_chunks_mut(n)
            .zip(&self.waves)
            .for_each(|(row, wave)| {
                let part = |d: usize| {
                    let m = wave.n[d];
                    let k = m.unsigned_abs() as usize;
                    (
                        &tables[d][k * n..(k + 1) * n],
                        if m < 0 { -1.0 } else { 1.0 },
                    )
                };
                let ((t0, s0), (t1, s1), (t2, s2)) = (part(0), part(1), part(2));
                for (j, p) in row.iter_mut().enumerate() {
                    let (c0, n0) = (t0[j].0, s0 * t0[j].1);
                    let (c1, n1) = (t1[j].0, s1 * t1[j].1);
                    let (c2, n2) = (t2[j].0, s2 * t2[j].1);
                    let (c01, s01) = (c0 * c1 - n0 * n1, c0 * n1 + n0 * c1);
                    *p = (c01 * c2 - s01 * n2, c01 * n2 + s01 * c2);
                }
            });
        out
    }

    /// `U = M^per(targets, sources) F`: velocities at target beads from forces on source beads
    /// (`same`: the targets are the sources, so each bead's own image is its self term).
    fn product(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        same: bool,
    ) -> (Vec<f64>, ProductTimings) {
        self.product_with(targets, sources, same, [None, None])
    }

    /// [`Self::product`] with the targets' and sources' wave phases where given (see
    /// [`Self::product_unchecked`]).
    fn product_with(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        same: bool,
        phases: [Option<&HeldPhases>; 2],
    ) -> (Vec<f64>, ProductTimings) {
        let mut times = ProductTimings::default();
        let mut out = match &self.spectral {
            Some(grid) => grid.product(targets, sources, &mut times),
            None => {
                let t = std::time::Instant::now();
                let u = self.direct_wave_product(targets, sources, same, phases);
                times.wave = t.elapsed().as_secs_f64();
                u
            }
        };
        let t = std::time::Instant::now();
        let real = self.real_product(targets, sources, same);
        times.real = t.elapsed().as_secs_f64();
        for (o, r) in out.iter_mut().zip(real) {
            *o += r;
        }
        (out, times)
    }

    /// The real-space part of [`Self::product`]: every source image within `r_c` of each
    /// target, found through the cell's bins ([`PeriodicBins::runs_within`]), the sources in the
    /// bins' order (structure of arrays), the targets in their bins' order (neighbours share
    /// the sources' runs in cache); far pairs through the table ([`RealTable`]) where the split
    /// has one, the others (and all without a table) through the exact kernel. With the
    /// kernels of the active SIMD path ([`crate::simd`]).
    fn real_product(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        same: bool,
    ) -> Vec<f64> {
        self.real_product_on(crate::simd::active(), targets, sources, same)
    }

    /// [`Self::real_product`] with the kernels of `isa` (panics if this CPU cannot run them).
    fn real_product_on(
        &self,
        isa: Isa,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        same: bool,
    ) -> Vec<f64> {
        crate::simd::assert_supported(isa);
        let (tp, ta) = targets;
        let (sp, sa, f) = sources;
        let bins = PeriodicBins::new(&self.cell, sp, self.r_cut);
        let order = bins.order();
        let sorted = bins.sorted_positions();
        let src = RealSources {
            x: sorted.iter().map(|p| p[0]).collect(),
            y: sorted.iter().map(|p| p[1]).collect(),
            z: sorted.iter().map(|p| p[2]).collect(),
            a: order.iter().map(|&j| sa[j]).collect(),
            f: order
                .iter()
                .map(|&j| [f[3 * j], f[3 * j + 1], f[3 * j + 2]])
                .collect(),
            order,
        };
        // Targets in the order of their bins; each target's sum is its own.
        let target_order: Vec<usize> = if same {
            order.to_vec()
        } else {
            PeriodicBins::new(&self.cell, tp, self.r_cut)
                .order()
                .to_vec()
        };
        const ROWS: usize = 16;
        let mut sorted_out = vec![0.0; tp.len()];
        sorted_out
            .par_chunks_mut(3 * ROWS)
            .enumerate()
            .for_each(|(chunk, u)| {
                let rows = &target_order[ROWS * chunk..(ROWS * chunk + u.len() / 3)];
                let mut runs = Vec::new();
                let job = RealRows {
                    split: self,
                    bins: &bins,
                    src: &src,
                    tp,
                    ta,
                    same,
                };
                match isa {
                    // SAFETY: the CPU supports the enabled features (`isa` is supported).
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx2 | Isa::Avx512 => unsafe { real_rows_avx2(&job, rows, &mut runs, u) },
                    _ => real_rows(&job, rows, &mut runs, u),
                }
            });
        let mut out = vec![0.0; tp.len()];
        for (k, &i) in target_order.iter().enumerate() {
            out[3 * i..3 * i + 3].copy_from_slice(&sorted_out[3 * k..3 * k + 3]);
        }
        out
    }

    /// The wave-space part of [`Self::product`] over the explicit wave vectors (the held
    /// phases used where given for `n` beads).
    fn direct_wave_product(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        same: bool,
        held: [Option<&HeldPhases>; 2],
    ) -> Vec<f64> {
        fn given(h: Option<&HeldPhases>, n: usize) -> Option<&[(f64, f64)]> {
            h.filter(|h| h.n == n).map(|h| &h.values[..])
        }
        let (tp, ta) = targets;
        let (sp, sa, f) = sources;
        let (nt, ns) = (ta.len(), sa.len());
        let computed_src = match given(held[1], ns) {
            Some(_) => None,
            None => Some(self.phases(sp)),
        };
        let src_phases = computed_src
            .as_deref()
            .or(given(held[1], ns))
            .unwrap_or(&[]);
        let computed_tgt = match (same, given(held[0], nt)) {
            (true, _) | (false, Some(_)) => None,
            (false, None) => Some(self.phases(tp)),
        };
        let tgt_phases = computed_tgt.as_deref().or(given(held[0], nt));
        // Structure factors per wave: Σ_j (1 − a_j²k²/6)(I − k̂k̂) f_j (cos, −sin)(k·r_j).
        let factors: Vec<[f64; 6]> = self
            .waves
            .par_iter()
            .enumerate()
            .map(|(w, wave)| {
                let mut s = [0.0; 6];
                for j in 0..ns {
                    let (c, si) = src_phases[w * ns + j];
                    let p = 1.0 - sa[j] * sa[j] * wave.k2 / 6.0;
                    for a in 0..3 {
                        s[a] += p * c * f[3 * j + a];
                        s[3 + a] += p * si * f[3 * j + a];
                    }
                }
                // Project both on the plane normal to k.
                let k = &wave.k;
                for half in [0, 3] {
                    let dot = (k[0] * s[half] + k[1] * s[half + 1] + k[2] * s[half + 2]) / wave.k2;
                    for a in 0..3 {
                        s[half + a] -= dot * k[a];
                    }
                }
                s
            })
            .collect();
        let phases = tgt_phases.unwrap_or(src_phases);
        let mut out = vec![0.0; 3 * nt];
        out.par_chunks_mut(3).enumerate().for_each(|(i, u)| {
            let mut acc = [0.0; 3];
            for (w, wave) in self.waves.iter().enumerate() {
                let (c, s) = phases[w * nt + i];
                let p = wave.weight * (1.0 - ta[i] * ta[i] * wave.k2 / 6.0);
                let sf = &factors[w];
                // Re[e^{ik·r_i} Σ_j e^{−ik·r_j} …] = cos_i C + sin_i S.
                for a in 0..3 {
                    acc[a] += p * (c * sf[a] + s * sf[3 + a]);
                }
            }
            u.copy_from_slice(&acc);
        });
        out
    }

    /// The symmetric product `U = M^per F` over one bead set.
    ///
    /// # Errors
    /// Positions, radii or forces invalid (lengths, finiteness).
    pub fn matvec(&self, positions: &[f64], radii: &[f64], forces: &[f64]) -> Result<Vec<f64>> {
        self.check_beads(positions, radii)?;
        check_forces(forces, radii.len())?;
        Ok(self
            .product((positions, radii), (positions, radii, forces), true)
            .0)
    }

    /// [`Self::matvec`] with the wall time of each part of the product (for benchmarks).
    ///
    /// # Errors
    /// As [`Self::matvec`].
    pub fn matvec_timed(
        &self,
        positions: &[f64],
        radii: &[f64],
        forces: &[f64],
    ) -> Result<(Vec<f64>, ProductTimings)> {
        self.check_beads(positions, radii)?;
        check_forces(forces, radii.len())?;
        Ok(self.product((positions, radii), (positions, radii, forces), true))
    }

    /// The rectangular product `U_t = M^per(targets, sources) F_s` between two distinct bead sets.
    ///
    /// # Errors
    /// Either set or the forces invalid.
    pub fn matvec_rect(
        &self,
        target_positions: &[f64],
        target_radii: &[f64],
        source_positions: &[f64],
        source_radii: &[f64],
        forces: &[f64],
    ) -> Result<Vec<f64>> {
        self.check_beads(target_positions, target_radii)?;
        self.check_beads(source_positions, source_radii)?;
        check_forces(forces, source_radii.len())?;
        Ok(self
            .product(
                (target_positions, target_radii),
                (source_positions, source_radii, forces),
                false,
            )
            .0)
    }

    /// The viscosity `η` of the split.
    pub fn viscosity(&self) -> f64 {
        self.viscosity
    }

    /// [`Self::matvec`] (`same`) or [`Self::matvec_rect`] without the checks, for callers
    /// that hold valid bead sets (radii at most `a_max`): the products of a scene in a cell.
    /// `phases` are the targets' and the sources' wave phases where the caller holds them
    /// ([`Self::held_phases`] of beads that do not move), computed here where `None`.
    pub(crate) fn product_unchecked(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        same: bool,
        phases: [Option<&HeldPhases>; 2],
    ) -> Vec<f64> {
        if targets.1.is_empty() {
            return Vec::new();
        }
        if sources.1.is_empty() {
            return vec![0.0; targets.0.len()];
        }
        self.product_with(targets, sources, same, phases).0
    }

    /// The wave phases of beads at `positions` (flat 3N) that do not move (a held obstacle),
    /// for [`Self::product_unchecked`]; `None` for the spectral method, which has none.
    pub(crate) fn held_phases(&self, positions: &[f64]) -> Option<HeldPhases> {
        match self.spectral {
            Some(_) => None,
            None => Some(HeldPhases {
                n: positions.len() / 3,
                values: self.phases(positions),
            }),
        }
    }

    /// [`Self::matrix`] (`same`) or [`Self::matrix_rect`] without the checks (see
    /// [`Self::product_unchecked`]; the caller has checked its memory budget).
    pub(crate) fn dense_unchecked(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64]),
        same: bool,
    ) -> Vec<f64> {
        let mut out = vec![0.0; 9 * targets.1.len() * sources.1.len()];
        self.dense_into(targets, sources, same, &mut out);
        out
    }
}

/// The wave phases `(cos, sin)(k·r_j)` of a bead set that does not move (a held obstacle), per
/// wave vector of one split and bead ([`EwaldSplit::held_phases`]): computed once instead of in
/// every product.
#[derive(Debug, Clone)]
pub(crate) struct HeldPhases {
    n: usize,
    values: Vec<(f64, f64)>,
}

/// The sources of the real-space sum in the bins' order ([`PeriodicBins::order`]): wrapped
/// positions, radii, forces, and each one's index among the sources.
struct RealSources<'a> {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    a: Vec<f64>,
    f: Vec<[f64; 3]>,
    order: &'a [usize],
}

/// Candidates per block of a run in the real-space sum ([`real_rows`]).
const REAL_BLOCK: usize = 64;

/// What one block of target rows of the real-space sum reads.
struct RealRows<'a> {
    split: &'a EwaldSplit,
    bins: &'a PeriodicBins,
    src: &'a RealSources<'a>,
    tp: &'a [f64],
    ta: &'a [f64],
    same: bool,
}

multiversion! {
    /// The real-space velocities of the targets `rows` into `out` (3 per row): for each, the
    /// source runs within reach ([`PeriodicBins::runs_within`], collected into `runs`), each
    /// candidate's separation, and for those within `r_c` the block from the table (far pairs)
    /// or the exact kernel; the sum in the runs' fixed order.
    fn real_rows / real_rows_avx2(job: &RealRows<'_>, rows: &[usize], runs: &mut Vec<(std::ops::Range<usize>, [f64; 3])>, out: &mut [f64]) -> () {
        let split = job.split;
        let src = job.src;
        let rc2 = split.r_cut * split.r_cut;
        let (k1, k2) = (split.xi * split.xi / 6.0, split.xi.powi(4) / 36.0);
        for (o, &i) in rows.iter().enumerate() {
            let ri = [job.tp[3 * i], job.tp[3 * i + 1], job.tp[3 * i + 2]];
            let (ai, ai2) = (job.ta[i], job.ta[i] * job.ta[i]);
            let own = if job.same { Some(i) } else { None };
            runs.clear();
            job.bins.runs_within(&ri, |range, q| runs.push((range, q)));
            let mut acc = [0.0; 3];
            let mut r2s = [0.0; REAL_BLOCK];
            for (range, q) in runs.iter() {
                let mut lo = range.start;
                while lo < range.end {
                // Blocks of a run: the distances first (a loop the compiler vectorises), then
                // the candidates within r_c, in order.
                let hi = (lo + REAL_BLOCK).min(range.end);
                let (xs, ys, zs) = (&src.x[lo..hi], &src.y[lo..hi], &src.z[lo..hi]);
                for (k, r2) in r2s[..hi - lo].iter_mut().enumerate() {
                    let v = [q[0] - xs[k], q[1] - ys[k], q[2] - zs[k]];
                    *r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                }
                for k in 0..hi - lo {
                    let r2 = r2s[k];
                    if r2 > rc2 {
                        continue;
                    }
                    let v = [q[0] - xs[k], q[1] - ys[k], q[2] - zs[k]];
                    let kk = lo + k;
                    let aj = src.a[kk];
                    let (fc, gc) = match &split.table {
                        Some(t) if r2 >= t.u0 && r2 >= (ai + aj) * (ai + aj) => {
                            let p = t.parts(r2);
                            let aj2 = aj * aj;
                            let c1 = k1 * (ai2 + aj2);
                            let c2 = k2 * ai2 * aj2;
                            (p[0] + c1 * p[1] - c2 * p[2], p[3] + c1 * p[4] - c2 * p[5])
                        }
                        _ => split.image_coefficients(r2, ai, aj, own == Some(src.order[kk])),
                    };
                    let fj = &src.f[kk];
                    let dot = gc * (v[0] * fj[0] + v[1] * fj[1] + v[2] * fj[2]);
                    for a in 0..3 {
                        acc[a] += fc * fj[a] + dot * v[a];
                    }
                }
                lo = hi;
                }
            }
            out[3 * o..3 * o + 3].copy_from_slice(&acc);
        }
    }
}

fn check_forces(forces: &[f64], n: usize) -> Result<()> {
    if forces.len() != 3 * n {
        return Err(FiberError::invalid(
            "forces",
            format!("must have length 3N = {}, got {}", 3 * n, forces.len()),
        ));
    }
    check_finite("forces", forces)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::testing::lcg;

    fn scene(n: usize, seed: u64) -> (Cell, Vec<f64>, Vec<f64>, Vec<f64>) {
        let cell = Cell::new([[9.0, 0.0, 0.0], [1.2, 8.0, 0.0], [0.5, -0.7, 10.0]]).expect("cell");
        let mut st = seed;
        let pos = (0..3 * n).map(|_| 12.0 * lcg(&mut st) - 2.0).collect();
        let radii = (0..n).map(|_| 0.1 + 0.4 * lcg(&mut st)).collect();
        let f = (0..3 * n).map(|_| 2.0 * lcg(&mut st) - 1.0).collect();
        (cell, pos, radii, f)
    }

    #[test]
    fn every_simd_path_of_the_real_space_sum_equals_the_portable_one() {
        let (cell, pos, radii, f) = scene(300, 3);
        let split = EwaldSplit::new(&cell, 300, 0.5, 1.0, 1e-6).expect("split");
        assert!(split.table.is_some());
        let portable =
            split.real_product_on(Isa::Portable, (&pos, &radii), (&pos, &radii, &f), true);
        let scale = portable.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for isa in Isa::available() {
            let u = split.real_product_on(isa, (&pos, &radii), (&pos, &radii, &f), true);
            let worst = u
                .iter()
                .zip(&portable)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(worst <= 1e-13 * scale, "{isa}: {worst:e} of {scale:e}");
        }
    }

    #[test]
    fn the_tabulated_far_pairs_are_within_a_hundredth_of_the_tolerance() {
        let (cell, pos, radii, f) = scene(300, 4);
        for tol in [1e-4, 1e-6, 1e-9] {
            let split = EwaldSplit::new(&cell, 300, 0.5, 1.0, tol).expect("split");
            assert!(split.table.is_some(), "tol {tol:e}: no table");
            let mut exact = split.clone();
            exact.table = None;
            let targets = (&pos[..], &radii[..]);
            let sources = (&pos[..], &radii[..], &f[..]);
            let u = split.real_product(targets, sources, true);
            let v = exact.real_product(targets, sources, true);
            let worst = u
                .iter()
                .zip(&v)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            // Per pair at most tol/100 of 1/(6πη a_max), |F| ≤ √3, some tens of far pairs.
            let bound = 0.01 * tol / (6.0 * PI * 0.5) * 3f64.sqrt() * 100.0;
            assert!(worst <= bound, "tol {tol:e}: {worst:e} > {bound:e}");
        }
    }

    #[test]
    fn the_separable_phases_are_those_of_k_dot_r() {
        let (cell, pos, radii, _) = scene(50, 5);
        let split =
            EwaldSplit::with_method(&cell, 50, 0.5, 1.0, 1e-8, WaveMethod::Direct).expect("split");
        let phases = split.phases(&pos);
        let n = radii.len();
        for (w, wave) in split.waves.iter().enumerate() {
            for j in 0..n {
                let r = &pos[3 * j..3 * j + 3];
                let kr = wave.k[0] * r[0] + wave.k[1] * r[1] + wave.k[2] * r[2];
                let (c, s) = phases[w * n + j];
                // |k·r| up to ~100 here: its own rounding is ~1e-14.
                assert!((c - kr.cos()).abs() <= 1e-12 && (s - kr.sin()).abs() <= 1e-12);
            }
        }
    }

    #[test]
    fn held_phases_give_the_same_products_bit_for_bit() {
        let (cell, pos, radii, f) = scene(80, 6);
        let split =
            EwaldSplit::with_method(&cell, 80, 0.5, 1.0, 1e-8, WaveMethod::Direct).expect("split");
        let (tp, ta) = (&pos[..60], &radii[..20]);
        let (sp, sa, sf) = (&pos[60..], &radii[20..], &f[60..]);
        let ht = split.held_phases(tp).expect("direct method");
        let hs = split.held_phases(sp).expect("direct method");
        let plain = split.product_unchecked((tp, ta), (sp, sa, sf), false, [None, None]);
        for held in [[Some(&ht), None], [None, Some(&hs)], [Some(&ht), Some(&hs)]] {
            let u = split.product_unchecked((tp, ta), (sp, sa, sf), false, held);
            assert_eq!(u, plain);
        }
        let spectral = split.clone().using(WaveMethod::Spectral);
        assert!(spectral.held_phases(tp).is_none());
    }
}
