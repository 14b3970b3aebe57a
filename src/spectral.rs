//! Spectral Ewald for the wave-space sum of the periodic RPY mobility (SPEC §12.2): spread the
//! forces to a uniform grid of the cell, FFT, one diagonal multiply, inverse FFT, interpolate back.
//!
//! The window is the "exponential of semicircle" `ψ(t) = exp(β(√(1 − (2t/w)²) − 1))` of Barnett,
//! Magland & af Klinteberg (2019), `w` grid points wide along each lattice direction (separable in
//! fractional coordinates, so that any triclinic cell is a tensor product of three 1D windows), on
//! a grid twice as fine as the wave vectors kept (`M_a ≥ 2(2n_a + 1)`), with `w = ⌈log₁₀ 1/ε⌉ + 1`
//! and `β = 2.30 w`; its transform `ψ̂` is computed by quadrature and divided out twice (once for
//! spreading, once for interpolation) in the diagonal multiply. With `ρ₁` the spread forces,
//! `ρ₂` the spread `a_j² f_j` (the far-field form factors of the split, SPEC §12.2), packed as
//! one complex grid `ρ₁ + iρ₂`:
//!
//! `Û(n) = H(k)/(ηVk²) (I − k̂k̂) [ρ̂₁ − (k²/6) ρ̂₂] / ψ̂(n)²` for `0 < |k_n| ≤ k_c`, and the
//! inverse transform of `Û + i k² Û` gives both `Ψ₁` and `Ψ₂` at once; bead `i` gets
//! `Ψ₁(r_i) − (a_i²/6) Ψ₂(r_i)`. This is the direct sum over the same wave vectors up to the
//! window's error `ε`. Each 1D transform is one line of a fixed plan, lines in parallel in a fixed
//! partition: results are bit-identical for any number of threads.

use std::f64::consts::PI;
use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::cell::Cell;

/// The window's shape parameter per grid point of width (`β = 2.30 w`, for a grid twice as fine).
const BETA_PER_POINT: f64 = 2.30;

/// A bead's window on the grid: the first grid index along each axis and the window's values
/// from there.
type Stencil = ([i64; 3], [Vec<f64>; 3]);

/// One 1D window: its width, shape and, per grid mode, `1/ψ̂` (zero for modes not kept).
#[derive(Debug, Clone)]
struct Axis {
    /// Grid points along the axis.
    m: usize,
    /// Largest `|n|` kept.
    n_max: i64,
}

/// A spectral Ewald grid for one cell, split parameter and cutoff (see the module doc).
#[derive(Clone)]
pub struct SpectralGrid {
    axes: [Axis; 3],
    width: usize,
    beta: f64,
    /// The diagonal weights `H/(ηVk²) / ψ̂²` with `k` and `k²`, per kept mode (others absent).
    modes: Vec<Mode>,
    lattice_inverse: [[f64; 3]; 3],
    plans: [Arc<dyn Fft<f64>>; 6],
}

#[derive(Debug, Clone, Copy)]
struct Mode {
    /// Flat index in the transposed layout `[i1][i2][i0]`.
    index: usize,
    k: [f64; 3],
    k2: f64,
    weight: f64,
}

impl std::fmt::Debug for SpectralGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpectralGrid")
            .field("axes", &self.axes)
            .field("width", &self.width)
            .field("modes", &self.modes.len())
            .finish()
    }
}

/// The next size `≥ n` whose only prime factors are 2, 3 and 5 (fast FFTs).
fn smooth_size(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for p in [2, 3, 5] {
            while r.is_multiple_of(p) {
                r /= p;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

/// `ψ(t)` for `|t| ≤ w/2` (grid units).
fn window(t: f64, width: f64, beta: f64) -> f64 {
    let z = 2.0 * t / width;
    let s = 1.0 - z * z;
    if s <= 0.0 {
        0.0
    } else {
        (beta * (s.sqrt() - 1.0)).exp()
    }
}

/// `ψ̂(ν) = ∫ ψ(t) cos(2πνt) dt` (grid units), by Gauss–Legendre quadrature on each half.
fn window_hat(nu: f64, width: f64, beta: f64, nodes: &[(f64, f64)]) -> f64 {
    let half = 0.5 * width;
    // ∫_{-w/2}^{w/2} = 2 ∫_0^{w/2} (even integrand); nodes on [0, 1] map to t = half · x.
    2.0 * half
        * nodes
            .iter()
            .map(|&(x, wgt)| {
                let t = half * x;
                wgt * window(t, width, beta) * (2.0 * PI * nu * t).cos()
            })
            .sum::<f64>()
}

/// Gauss–Legendre nodes and weights on `[0, 1]` (Newton iteration on `P_n`).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 0.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let kf = k as f64;
                let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        out.push((0.5 * (x + 1.0), 0.5 * w));
    }
    out
}

/// The grid shape and window width that [`SpectralGrid::new`] uses for the wave vectors within
/// `k_cut` of `cell` at window error `tolerance`.
pub fn grid_shape(cell: &Cell, k_cut: f64, tolerance: f64) -> ([usize; 3], usize) {
    let width = window_width(tolerance);
    let lengths = cell.lengths();
    let shape = [0, 1, 2].map(|a| {
        let n_max = (lengths[a] * k_cut / (2.0 * PI)).ceil() as usize;
        smooth_size((2 * (2 * n_max + 1)).max(2 * width))
    });
    (shape, width)
}

/// `w = ⌈log₁₀ 1/ε⌉ + 1` grid points, between 4 and 16.
fn window_width(tolerance: f64) -> usize {
    ((1.0 / tolerance).log10().ceil() as usize + 1).clamp(4, 16)
}

impl SpectralGrid {
    /// The grid for the wave vectors `0 < |k| ≤ k_cut` of `cell`, split parameter `ξ`, viscosity
    /// `η` and window error `tolerance`.
    pub fn new(cell: &Cell, xi: f64, k_cut: f64, viscosity: f64, tolerance: f64) -> Self {
        let (shape, width) = grid_shape(cell, k_cut, tolerance);
        let beta = BETA_PER_POINT * width as f64;
        let lengths = cell.lengths();
        let axes = [0, 1, 2].map(|a| Axis {
            m: shape[a],
            n_max: (lengths[a] * k_cut / (2.0 * PI)).ceil() as i64,
        });
        let nodes = gauss_legendre(2 * width + 24);
        let inv_hat = [0, 1, 2].map(|a| {
            let ax = &axes[a];
            (0..ax.m)
                .map(|idx| {
                    let n = signed(idx, ax.m);
                    if n.abs() > ax.n_max {
                        0.0
                    } else {
                        1.0 / window_hat(n as f64 / ax.m as f64, width as f64, beta, &nodes)
                    }
                })
                .collect::<Vec<f64>>()
        });
        let volume = cell.volume();
        let (m0, m1, m2) = (axes[0].m, axes[1].m, axes[2].m);
        let mut modes = Vec::new();
        for i1 in 0..m1 {
            for i2 in 0..m2 {
                for i0 in 0..m0 {
                    let n = [signed(i0, m0), signed(i1, m1), signed(i2, m2)];
                    if n == [0, 0, 0] || (0..3).any(|a| n[a].abs() > axes[a].n_max) {
                        continue;
                    }
                    let k = cell.wave_vector(n);
                    let k2 = k[0] * k[0] + k[1] * k[1] + k[2] * k[2];
                    if k2 > k_cut * k_cut {
                        continue;
                    }
                    let q = k2 / (4.0 * xi * xi);
                    let h = inv_hat[0][i0] * inv_hat[1][i1] * inv_hat[2][i2];
                    let weight = (1.0 + q) * (-q).exp() / (viscosity * volume * k2) * h * h;
                    modes.push(Mode {
                        index: (i1 * m2 + i2) * m0 + i0,
                        k,
                        k2,
                        weight,
                    });
                }
            }
        }
        let mut planner = FftPlanner::new();
        let plans = [
            planner.plan_fft_forward(m0),
            planner.plan_fft_forward(m1),
            planner.plan_fft_forward(m2),
            planner.plan_fft_inverse(m0),
            planner.plan_fft_inverse(m1),
            planner.plan_fft_inverse(m2),
        ];
        SpectralGrid {
            axes,
            width,
            beta,
            modes,
            lattice_inverse: cell.inverse(),
            plans,
        }
    }

    /// Grid points per lattice direction.
    pub fn shape(&self) -> [usize; 3] {
        [self.axes[0].m, self.axes[1].m, self.axes[2].m]
    }

    /// The window's width in grid points.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Per bead: the first grid index and the `w` window values along each axis.
    fn stencil(&self, p: &[f64]) -> Stencil {
        let inv = &self.lattice_inverse;
        let s = [0, 1, 2].map(|a| inv[a][0] * p[0] + inv[a][1] * p[1] + inv[a][2] * p[2]);
        let w = self.width as f64;
        let mut start = [0i64; 3];
        let vals = [0, 1, 2].map(|a| {
            let m = self.axes[a].m as f64;
            let u = (s[a] - s[a].floor()) * m; // in [0, M)
                                               // Grid points g with |g − u| ≤ w/2: g from ceil(u − w/2).
            let g0 = (u - 0.5 * w).ceil();
            start[a] = g0 as i64;
            (0..self.width)
                .map(|q| window(g0 + q as f64 - u, w, self.beta))
                .collect::<Vec<f64>>()
        });
        (start, vals)
    }

    /// Calls `visit(index, weight)` for each grid point of a bead's window (flat index in the
    /// layout `[i0][i1][i2]`, indices wrapped into the grid), in a fixed order.
    fn for_each_point(&self, stencil: &Stencil, mut visit: impl FnMut(usize, f64)) {
        let [m0, m1, m2] = self.shape();
        let (start, vals) = stencil;
        for (q0, w0) in vals[0].iter().enumerate() {
            let i0 = wrap_index(start[0] + q0 as i64, m0);
            for (q1, w1) in vals[1].iter().enumerate() {
                let i1 = wrap_index(start[1] + q1 as i64, m1);
                let row = (i0 * m1 + i1) * m2;
                let w01 = w0 * w1;
                for (q2, w2) in vals[2].iter().enumerate() {
                    visit(row + wrap_index(start[2] + q2 as i64, m2), w01 * w2);
                }
            }
        }
    }

    /// The wave-space velocities `Σ_{0<|k|≤k_c} …` at the targets from forces at the sources
    /// (module doc); `sources`/`targets` as flat positions and radii.
    pub fn product(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
    ) -> Vec<f64> {
        let [m0, m1, m2] = self.shape();
        let len = m0 * m1 * m2;
        let (sp, sa, f) = sources;
        // Spread: ρ₁ + iρ₂ per component, [i0][i1][i2]. Beads in a fixed order: each
        // component's grid is filled on its own thread.
        let stencils: Vec<_> = (0..sa.len())
            .into_par_iter()
            .map(|j| self.stencil(&sp[3 * j..3 * j + 3]))
            .collect();
        let mut grids: Vec<Vec<Complex<f64>>> = (0..3)
            .into_par_iter()
            .map(|c| {
                let mut g = vec![Complex::new(0.0, 0.0); len];
                for (j, stencil) in stencils.iter().enumerate() {
                    let v = Complex::new(f[3 * j + c], sa[j] * sa[j] * f[3 * j + c]);
                    self.for_each_point(stencil, |idx, w| g[idx] += v * w);
                }
                g
            })
            .collect();
        for g in &mut grids {
            self.forward(g);
        }
        // The diagonal multiply, in the transposed layout [i1][i2][i0].
        let mut out_grids: Vec<Vec<Complex<f64>>> = vec![vec![Complex::new(0.0, 0.0); len]; 3];
        let conj_index = |idx: usize| {
            let i0 = idx % m0;
            let i2 = (idx / m0) % m2;
            let i1 = idx / (m0 * m2);
            let neg = |i: usize, m: usize| (m - i) % m;
            (neg(i1, m1) * m2 + neg(i2, m2)) * m0 + neg(i0, m0)
        };
        for mode in &self.modes {
            let jdx = conj_index(mode.index);
            let mut s = [Complex::new(0.0, 0.0); 3];
            for (c, sc) in s.iter_mut().enumerate() {
                let r = grids[c][mode.index];
                let rc = grids[c][jdx].conj();
                let rho1 = (r + rc) * 0.5;
                let rho2 = (r - rc) * Complex::new(0.0, -0.5);
                *sc = rho1 - rho2 * (mode.k2 / 6.0);
            }
            let k = &mode.k;
            let dot = (s[0] * k[0] + s[1] * k[1] + s[2] * k[2]) / mode.k2;
            for c in 0..3 {
                let u = (s[c] - dot * k[c]) * mode.weight;
                out_grids[c][mode.index] = u + u * Complex::new(0.0, mode.k2);
            }
        }
        for g in &mut out_grids {
            self.inverse(g);
        }
        // Interpolate: Ψ₁ − (a_i²/6) Ψ₂ at each target.
        let (tp, ta) = targets;
        let mut out = vec![0.0; tp.len()];
        out.par_chunks_mut(3).enumerate().for_each(|(i, u)| {
            let stencil = self.stencil(&tp[3 * i..3 * i + 3]);
            let mut acc = [Complex::new(0.0, 0.0); 3];
            self.for_each_point(&stencil, |idx, w| {
                for c in 0..3 {
                    acc[c] += out_grids[c][idx] * w;
                }
            });
            let p = ta[i] * ta[i] / 6.0;
            for c in 0..3 {
                u[c] = acc[c].re - p * acc[c].im;
            }
        });
        out
    }

    /// Forward 3D FFT: `[i0][i1][i2]` in, `[i1][i2][i0]` out.
    fn forward(&self, g: &mut Vec<Complex<f64>>) {
        let [m0, m1, m2] = self.shape();
        // Axes 2 and 1 plane by plane.
        g.par_chunks_mut(m1 * m2).for_each(|plane| {
            lines(&self.plans[2], plane, m2);
            let mut t = transpose(plane, m1, m2); // [i2][i1]
            lines(&self.plans[1], &mut t, m1);
            let back = transpose(&t, m2, m1);
            plane.copy_from_slice(&back);
        });
        // [i0][i1 i2] → [i1 i2][i0], then axis 0.
        let mut t = transpose(g, m0, m1 * m2);
        lines(&self.plans[0], &mut t, m0);
        *g = t;
    }

    /// Inverse 3D FFT (unnormalized): `[i1][i2][i0]` in, `[i0][i1][i2]` out.
    fn inverse(&self, g: &mut Vec<Complex<f64>>) {
        let [m0, m1, m2] = self.shape();
        lines(&self.plans[3], g, m0);
        let mut t = transpose(g, m1 * m2, m0); // [i0][i1 i2]
        t.par_chunks_mut(m1 * m2).for_each(|plane| {
            lines(&self.plans[5], plane, m2);
            let mut tt = transpose(plane, m1, m2);
            lines(&self.plans[4], &mut tt, m1);
            let back = transpose(&tt, m2, m1);
            plane.copy_from_slice(&back);
        });
        *g = t;
    }
}

/// All contiguous lines of length `n` of `data` through `plan`, in parallel chunks of lines.
fn lines(plan: &Arc<dyn Fft<f64>>, data: &mut [Complex<f64>], n: usize) {
    let per_task = (4096 / n).max(1) * n;
    data.par_chunks_mut(per_task).for_each(|chunk| {
        let mut scratch = vec![Complex::new(0.0, 0.0); plan.get_inplace_scratch_len()];
        plan.process_with_scratch(chunk, &mut scratch);
    });
}

/// `rows × cols` row-major → `cols × rows` row-major.
fn transpose(data: &[Complex<f64>], rows: usize, cols: usize) -> Vec<Complex<f64>> {
    let mut out = vec![Complex::new(0.0, 0.0); data.len()];
    out.par_chunks_mut(rows).enumerate().for_each(|(c, col)| {
        for (r, v) in col.iter_mut().enumerate() {
            *v = data[r * cols + c];
        }
    });
    out
}

fn signed(idx: usize, m: usize) -> i64 {
    if idx < m.div_ceil(2) {
        idx as i64
    } else {
        idx as i64 - m as i64
    }
}

fn wrap_index(i: i64, m: usize) -> usize {
    i.rem_euclid(m as i64) as usize
}
