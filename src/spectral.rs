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
//! partition: results are bit-identical for any number of threads. The transforms are pruned
//! (only lines that reach a kept mode go through the second and third axes), spreading runs
//! over slabs of planes with spill buffers summed in slab order, and the grid buffers are
//! pooled between products (see `docs/periodic.md`).

use std::f64::consts::PI;
use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::cell::Cell;

/// The window's shape parameter per grid point of width (`β = 2.30 w`, for a grid twice as fine).
const BETA_PER_POINT: f64 = 2.30;

/// Widest window, in grid points.
const MAX_WIDTH: usize = 16;

/// A bead's window on the grid: along each axis, the `w` grid indices (wrapped into the grid)
/// and the window's values there (separable: `w` values per axis, not `w³`).
#[derive(Clone, Copy)]
struct Stencil {
    index: [[usize; MAX_WIDTH]; 3],
    weight: [[f64; MAX_WIDTH]; 3],
}

/// One 1D window: its width, shape and, per grid mode, `1/ψ̂` (zero for modes not kept).
#[derive(Debug, Clone)]
struct Axis {
    /// Grid points along the axis.
    m: usize,
    /// Largest `|n|` kept.
    n_max: i64,
}

/// A spectral Ewald grid for one cell, split parameter and cutoff (see the module doc).
pub struct SpectralGrid {
    axes: [Axis; 3],
    width: usize,
    beta: f64,
    /// The diagonal weights `H/(ηVk²) / ψ̂²` with `k` and `k²`, per kept mode (others absent).
    modes: Vec<Mode>,
    lattice_inverse: [[f64; 3]; 3],
    plans: [Arc<dyn Fft<f64>>; 6],
    /// Grid buffers kept between products (fresh pages of the size of the grid cost more
    /// than the FFTs): each product takes four and gives them back.
    pool: std::sync::Mutex<Vec<Vec<Complex<f64>>>>,
}

impl Clone for SpectralGrid {
    fn clone(&self) -> Self {
        SpectralGrid {
            axes: self.axes.clone(),
            width: self.width,
            beta: self.beta,
            modes: self.modes.clone(),
            lattice_inverse: self.lattice_inverse,
            plans: self.plans.clone(),
            pool: std::sync::Mutex::new(Vec::new()),
        }
    }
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
            pool: std::sync::Mutex::new(Vec::new()),
        }
    }

    /// A zeroed buffer of the grid's size, from the pool if it has one.
    fn take(&self) -> Vec<Complex<f64>> {
        let [m0, m1, m2] = self.shape();
        let mut v = match self.pool.lock() {
            Ok(mut pool) => pool.pop().unwrap_or_default(),
            Err(_) => Vec::new(),
        };
        v.clear();
        v.resize(m0 * m1 * m2, Complex::new(0.0, 0.0));
        v
    }

    /// Returns buffers to the pool (at most four kept).
    fn give(&self, buffers: impl IntoIterator<Item = Vec<Complex<f64>>>) {
        if let Ok(mut pool) = self.pool.lock() {
            for b in buffers {
                if pool.len() < 4 {
                    pool.push(b);
                }
            }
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

    /// Per bead: the `w` grid indices and window values along each axis.
    fn stencil(&self, p: &[f64]) -> Stencil {
        let inv = &self.lattice_inverse;
        let w = self.width as f64;
        let mut st = Stencil {
            index: [[0; MAX_WIDTH]; 3],
            weight: [[0.0; MAX_WIDTH]; 3],
        };
        for (a, row) in inv.iter().enumerate() {
            let s = row[0] * p[0] + row[1] * p[1] + row[2] * p[2];
            let m = self.axes[a].m;
            let u = (s - s.floor()) * m as f64; // in [0, M)
                                                // Grid points g with |g − u| ≤ w/2: g from ceil(u − w/2).
            let g0 = (u - 0.5 * w).ceil();
            let first = wrap_index(g0 as i64, m);
            for q in 0..self.width {
                st.weight[a][q] = window(g0 + q as f64 - u, w, self.beta);
                let i = first + q;
                st.index[a][q] = if i >= m { i - m } else { i };
            }
        }
        st
    }

    /// The three spread grids `ρ₁ + iρ₂` (one per force component, layout `[i0][i1][i2]`).
    ///
    /// The planes `i0` are cut into at most 8 slabs at least `w` planes thick (a function of
    /// the grid only). Each slab spreads the beads whose window starts in it, in the order of
    /// their window's first grid point (cache reuse), into its own planes and, for the `w − 1`
    /// planes after it, into a spill buffer of its own; the spills are then added to the planes
    /// they stand for, in slab order. The sums' order does not depend on the number of threads.
    fn spread(&self, sp: &[f64], sa: &[f64], f: &[f64]) -> [Vec<Complex<f64>>; 3] {
        let [m0, m1, m2] = self.shape();
        let plane = m1 * m2;
        let w = self.width;
        let n = sa.len();
        let slabs = (m0 / w).clamp(1, 8);
        let bounds: Vec<usize> = (0..=slabs).map(|s| s * m0 / slabs).collect();
        let stencils: Vec<Stencil> = (0..n)
            .into_par_iter()
            .map(|j| self.stencil(&sp[3 * j..3 * j + 3]))
            .collect();
        // Beads by the slab of their window's first plane, in order.
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); slabs];
        for (j, st) in stencils.iter().enumerate() {
            let first = st.index[0][0];
            let s = bounds.partition_point(|&b| b <= first) - 1;
            members[s.min(slabs - 1)].push(j);
        }
        let key = |j: usize| tile_key(&stencils[j], j);
        members
            .par_iter_mut()
            .for_each(|m| m.sort_unstable_by_key(|&j| key(j)));
        let zero = Complex::new(0.0, 0.0);
        let mut grids = [self.take(), self.take(), self.take()];
        // Each slab's planes of the three grids.
        let mut parts: Vec<[&mut [Complex<f64>]; 3]> = Vec::with_capacity(slabs);
        {
            let [g0, g1, g2] = &mut grids;
            let (mut r0, mut r1, mut r2) = (&mut g0[..], &mut g1[..], &mut g2[..]);
            for s in 0..slabs {
                let len = (bounds[s + 1] - bounds[s]) * plane;
                let (a0, b0) = std::mem::take(&mut r0).split_at_mut(len);
                let (a1, b1) = std::mem::take(&mut r1).split_at_mut(len);
                let (a2, b2) = std::mem::take(&mut r2).split_at_mut(len);
                parts.push([a0, a1, a2]);
                (r0, r1, r2) = (b0, b1, b2);
            }
        }
        let spill_planes = if slabs > 1 { w - 1 } else { 0 };
        let spills: Vec<Vec<[Complex<f64>; 3]>> = parts
            .into_par_iter()
            .enumerate()
            .map(|(s, mut own)| {
                let first = bounds[s];
                let thick = bounds[s + 1] - first;
                let mut spill = vec![[zero; 3]; spill_planes * plane];
                for &j in &members[s] {
                    let st = &stencils[j];
                    let v =
                        [0, 1, 2].map(|c| Complex::new(f[3 * j + c], sa[j] * sa[j] * f[3 * j + c]));
                    for q0 in 0..w {
                        // The window's q0-th plane from the slab's first (it may wrap past m0).
                        let local = (st.index[0][q0] + m0 - first) % m0;
                        for q1 in 0..w {
                            let w01 = st.weight[0][q0] * st.weight[1][q1];
                            let vv = [v[0] * w01, v[1] * w01, v[2] * w01];
                            let row = st.index[1][q1] * m2;
                            if local < thick {
                                let base = local * plane + row;
                                for (c, g) in own.iter_mut().enumerate() {
                                    for q2 in 0..w {
                                        g[base + st.index[2][q2]] += vv[c] * st.weight[2][q2];
                                    }
                                }
                            } else {
                                let base = (local - thick) * plane + row;
                                for q2 in 0..w {
                                    let cell = &mut spill[base + st.index[2][q2]];
                                    let wt = st.weight[2][q2];
                                    cell[0] += vv[0] * wt;
                                    cell[1] += vv[1] * wt;
                                    cell[2] += vv[2] * wt;
                                }
                            }
                        }
                    }
                }
                spill
            })
            .collect();
        // Slab s spills into the planes after its last: at most w − 1 ≤ the next slab's.
        for (c, grid) in grids.iter_mut().enumerate() {
            grid.par_chunks_mut(plane)
                .enumerate()
                .for_each(|(i0, dst)| {
                    for (s, spill) in spills.iter().enumerate() {
                        let local = (i0 + m0 - bounds[s + 1]) % m0;
                        if local < spill_planes {
                            let src = &spill[local * plane..(local + 1) * plane];
                            for (d, x) in dst.iter_mut().zip(src) {
                                *d += x[c];
                            }
                        }
                    }
                });
        }
        grids
    }

    /// The wave-space velocities `Σ_{0<|k|≤k_c} …` at the targets from forces at the sources
    /// (module doc); `sources`/`targets` as flat positions and radii.
    pub fn product(
        &self,
        targets: (&[f64], &[f64]),
        sources: (&[f64], &[f64], &[f64]),
        times: &mut ProductTimings,
    ) -> Vec<f64> {
        let clock = std::time::Instant::now();
        let [m0, m1, m2] = self.shape();
        let (sp, sa, f) = sources;
        let mut grids = self.spread(sp, sa, f);
        times.spread = clock.elapsed().as_secs_f64();
        let mut spare = self.take();
        for g in &mut grids {
            self.forward(g, &mut spare);
        }
        // The diagonal multiply, in the transposed layout [i1][i2][i0]: all modes' values
        // first, then the grids cleared and the kept modes written (the inverse FFT's input).
        let conj_index = |idx: usize| {
            let i0 = idx % m0;
            let i2 = (idx / m0) % m2;
            let i1 = idx / (m0 * m2);
            let neg = |i: usize, m: usize| (m - i) % m;
            (neg(i1, m1) * m2 + neg(i2, m2)) * m0 + neg(i0, m0)
        };
        let values: Vec<[Complex<f64>; 3]> = self
            .modes
            .par_iter()
            .map(|mode| {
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
                [0, 1, 2].map(|c| {
                    let u = (s[c] - dot * k[c]) * mode.weight;
                    u + u * Complex::new(0.0, mode.k2)
                })
            })
            .collect();
        for g in &mut grids {
            g.par_chunks_mut(1 << 14)
                .for_each(|c| c.fill(Complex::new(0.0, 0.0)));
        }
        for (mode, v) in self.modes.iter().zip(&values) {
            for c in 0..3 {
                grids[c][mode.index] = v[c];
            }
        }
        for g in &mut grids {
            self.inverse(g, &mut spare);
        }
        let out_grids = grids;
        times.fft = clock.elapsed().as_secs_f64() - times.spread;
        // Interpolate: Ψ₁ − (a_i²/6) Ψ₂ at each target.
        let (tp, ta) = targets;
        let w = self.width;
        let nt = ta.len();
        let stencils: Vec<Stencil> = (0..nt)
            .into_par_iter()
            .map(|i| self.stencil(&tp[3 * i..3 * i + 3]))
            .collect();
        // Targets by their window's first grid point (cache reuse); each row on its own.
        let mut perm: Vec<usize> = (0..nt).collect();
        perm.par_sort_unstable_by_key(|&i| tile_key(&stencils[i], i));
        let values: Vec<[f64; 3]> = perm
            .par_iter()
            .map(|&i| {
                let st = &stencils[i];
                let mut acc = [Complex::new(0.0, 0.0); 3];
                for q0 in 0..w {
                    let plane = st.index[0][q0] * m1;
                    for q1 in 0..w {
                        let row = (plane + st.index[1][q1]) * m2;
                        let mut line = [Complex::new(0.0, 0.0); 3];
                        for q2 in 0..w {
                            let idx = row + st.index[2][q2];
                            let wt = st.weight[2][q2];
                            line[0] += out_grids[0][idx] * wt;
                            line[1] += out_grids[1][idx] * wt;
                            line[2] += out_grids[2][idx] * wt;
                        }
                        let wt = st.weight[0][q0] * st.weight[1][q1];
                        for c in 0..3 {
                            acc[c] += line[c] * wt;
                        }
                    }
                }
                let p = ta[i] * ta[i] / 6.0;
                [0, 1, 2].map(|c| acc[c].re - p * acc[c].im)
            })
            .collect();
        let mut out = vec![0.0; tp.len()];
        for (&i, v) in perm.iter().zip(&values) {
            out[3 * i..3 * i + 3].copy_from_slice(v);
        }
        self.give(out_grids);
        self.give([spare]);
        times.wave = clock.elapsed().as_secs_f64();
        times.interpolate = times.wave - times.spread - times.fft;
        out
    }

    /// The grid indices along `axis` of the modes kept (`|n| ≤ n_max`): two ranges.
    fn kept(&self, axis: usize) -> [std::ops::Range<usize>; 2] {
        let ax = &self.axes[axis];
        let n = (ax.n_max.max(0) as usize).min((ax.m - 1) / 2);
        [0..n + 1, ax.m - n..ax.m]
    }

    /// Forward 3D FFT: `[i0][i1][i2]` in, `[i1][i2][i0]` out, pruned: only the lines that
    /// reach a kept mode are transformed along axes 1 and 0 (the other outputs are not read).
    fn forward(&self, g: &mut Vec<Complex<f64>>, spare: &mut Vec<Complex<f64>>) {
        let [m0, m1, m2] = self.shape();
        let kept2 = self.kept(2);
        let kept1 = self.kept(1);
        // Axis 2 on every line, axis 1 on the lines of kept i2, plane by plane.
        let zero = Complex::new(0.0, 0.0);
        g.par_chunks_mut(m1 * m2).for_each_init(
            || vec![zero; m1 * m2],
            |t, plane| {
                lines(&self.plans[2], plane, m2);
                transpose_into(plane, t, m1, m2); // [i2][i1]
                for r in &kept2 {
                    lines(&self.plans[1], &mut t[r.start * m1..r.end * m1], m1);
                }
                transpose_into(t, plane, m2, m1);
            },
        );
        // [i0][i1 i2] → [i1 i2][i0], then axis 0 on the lines of kept (i1, i2).
        transpose_par_into(g, spare, m0, m1 * m2);
        std::mem::swap(g, spare);
        g.par_chunks_mut(m2 * m0)
            .enumerate()
            .filter(|(i1, _)| kept1.iter().any(|r| r.contains(i1)))
            .for_each(|(_, block)| {
                for r in &kept2 {
                    lines(&self.plans[0], &mut block[r.start * m0..r.end * m0], m0);
                }
            });
    }

    /// Inverse 3D FFT (unnormalized): `[i1][i2][i0]` in, nonzero only at kept modes;
    /// `[i0][i1][i2]` out. Pruned like [`Self::forward`]: zero lines are not transformed.
    fn inverse(&self, g: &mut Vec<Complex<f64>>, spare: &mut Vec<Complex<f64>>) {
        let [m0, m1, m2] = self.shape();
        let kept2 = self.kept(2);
        let kept1 = self.kept(1);
        g.par_chunks_mut(m2 * m0)
            .enumerate()
            .filter(|(i1, _)| kept1.iter().any(|r| r.contains(i1)))
            .for_each(|(_, block)| {
                for r in &kept2 {
                    lines(&self.plans[3], &mut block[r.start * m0..r.end * m0], m0);
                }
            });
        transpose_par_into(g, spare, m1 * m2, m0); // [i0][i1 i2]
        std::mem::swap(g, spare);
        let t = g;
        let zero = Complex::new(0.0, 0.0);
        t.par_chunks_mut(m1 * m2).for_each_init(
            || vec![zero; m1 * m2],
            |tt, plane| {
                // Axis 1 on the lines of kept i2 (the others are zero), then axis 2 on every line.
                transpose_into(plane, tt, m1, m2); // [i2][i1]
                for r in &kept2 {
                    lines(&self.plans[4], &mut tt[r.start * m1..r.end * m1], m1);
                }
                transpose_into(tt, plane, m2, m1);
                lines(&self.plans[5], plane, m2);
            },
        );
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

/// `rows × cols` row-major `src` → `cols × rows` row-major `dst` (serial, in blocks: for one
/// plane inside a parallel loop over planes).
fn transpose_into(src: &[Complex<f64>], dst: &mut [Complex<f64>], rows: usize, cols: usize) {
    const B: usize = 16;
    for r0 in (0..rows).step_by(B) {
        for c0 in (0..cols).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..(c0 + B).min(cols) {
                    dst[c * rows + r] = src[r * cols + c];
                }
            }
        }
    }
}

/// `rows × cols` row-major `data` → `cols × rows` row-major `out`, in parallel over blocks of
/// output rows.
fn transpose_par_into(data: &[Complex<f64>], out: &mut [Complex<f64>], rows: usize, cols: usize) {
    const B: usize = 8;
    out.par_chunks_mut(B * rows)
        .enumerate()
        .for_each(|(cb, block)| {
            let c0 = cb * B;
            let nc = block.len() / rows;
            for r in 0..rows {
                let src = &data[r * cols + c0..r * cols + c0 + nc];
                for (k, v) in src.iter().enumerate() {
                    block[k * rows + r] = *v;
                }
            }
        });
}

/// The order of beads on the grid: by tiles of 4³ grid points of their window's first point,
/// then that point, then the bead's index (consecutive beads share most of their windows).
fn tile_key(st: &Stencil, j: usize) -> ([usize; 3], [usize; 3], usize) {
    let first = [st.index[0][0], st.index[1][0], st.index[2][0]];
    (first.map(|i| i / 4), first, j)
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

/// Wall time (seconds) of each part of one product (`EwaldSplit::matvec_timed`): the
/// real-space sum (binning included), and the wave-space sum, split for spectral Ewald into
/// spreading, the FFTs with the diagonal multiply, and interpolation (`wave` is their sum).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProductTimings {
    /// Real space, binning included.
    pub real: f64,
    /// Wave space in all.
    pub wave: f64,
    /// Spectral Ewald: spreading to the grid.
    pub spread: f64,
    /// Spectral Ewald: forward FFTs, diagonal multiply, inverse FFTs.
    pub fft: f64,
    /// Spectral Ewald: interpolation back to the targets.
    pub interpolate: f64,
}

impl std::fmt::Display for ProductTimings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "real {:.4} s, wave {:.4} s (spread {:.4}, fft {:.4}, interpolate {:.4})",
            self.real, self.wave, self.spread, self.fft, self.interpolate
        )
    }
}
