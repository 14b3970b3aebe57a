//! Periodic RPY mobility (SPEC §12.2): the split's kernels against their Fourier integrals, the
//! independence of the splitting parameter, symmetry and positive definiteness with overlapping
//! unequal beads, Hasimoto's constant, the large-cell limit, the cell's basis, the products.

use std::f64::consts::PI;

use fiberrs::cell::Cell;
use fiberrs::error::FiberError;
use fiberrs::periodic::{real_space_coefficients, wave_kernel, EwaldSplit, WaveMethod};
use fiberrs::rpy::rpy_coefficients;
use nalgebra::DMatrix;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Hasimoto's constant for a simple cubic array (Hasimoto 1959; to the digits of the
/// literature's Ewald sums).
const HASIMOTO_SC: f64 = 2.837_297_479_480_619_6;

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// `∫_0^K f` by composite Simpson with `n` (even) intervals.
fn simpson(k_max: f64, n: usize, f: impl Fn(f64) -> f64) -> f64 {
    let h = k_max / n as f64;
    let mut s = f(0.0) + f(k_max);
    for i in 1..n {
        s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(i as f64 * h);
    }
    s * h / 3.0
}

fn j0(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0 + x.powi(4) / 120.0
    } else {
        x.sin() / x
    }
}

/// `2 j1(x) / x` with `j1` the spherical Bessel function.
fn two_j1_over_x(x: f64) -> f64 {
    if x.abs() < 0.5 {
        // 2 Σ (−1)ⁿ x²ⁿ (2n+2)/(2n+3)!: the closed form cancels at small x.
        let (mut sum, mut term) = (0.0, 1.0 / 6.0);
        for n in 0..12 {
            let nf = n as f64;
            sum += term * (2.0 * nf + 2.0);
            term *= -x * x / ((2.0 * nf + 4.0) * (2.0 * nf + 5.0));
        }
        2.0 * sum
    } else {
        2.0 * (x.sin() / (x * x) - x.cos() / x) / x
    }
}

#[test]
fn the_wave_kernel_is_the_inverse_transform_of_the_smooth_part() {
    // W(r) = ∫ d³k/(2π)³ e^{ik·r} P_i P_j H (I − k̂k̂)/k² (η = 1): its trace is
    // (1/π²) ∫ P_iP_j H j0(kr) dk and its r̂r̂ component (1/2π²) ∫ P_iP_j H 2j1(kr)/(kr) dk.
    let (ai, aj, xi) = (0.7, 1.3, 1.1);
    let h = |k: f64| {
        let q = k * k / (4.0 * xi * xi);
        (1.0 - ai * ai * k * k / 6.0) * (1.0 - aj * aj * k * k / 6.0) * (1.0 + q) * (-q).exp()
    };
    // r across the switch between the series and the closed form (ξr = 1 at r = 0.909).
    for r in [0.0, 1e-9, 0.05, 0.3, 0.9, 0.909_090_9, 0.92, 1.7, 2.5, 4.0] {
        let (a, b) = wave_kernel(r, ai, aj, xi, 1.0);
        let trace = simpson(60.0, 20_000, |k| h(k) * j0(k * r)) / (PI * PI);
        let rr = simpson(60.0, 20_000, |k| h(k) * two_j1_over_x(k * r)) / (2.0 * PI * PI);
        let scale = trace.abs();
        assert!(
            (3.0 * a + b - trace).abs() < 1e-13 * scale,
            "r {r}: trace {} vs {trace}",
            3.0 * a + b
        );
        assert!(
            (a + b - rr).abs() < 1e-13 * scale,
            "r {r}: rr {} vs {rr}",
            a + b
        );
    }
}

#[test]
fn the_real_space_kernel_is_rpy_minus_the_wave_kernel_in_every_regime() {
    let xi = 1.3;
    let cases = [(0.5, 0.5), (0.3, 0.9), (1.0, 0.2)];
    for (ai, aj) in cases {
        for r in [0.05, 0.3, 0.69, 0.75, 1.0, 1.2, 1.6, 2.0, 3.0, 4.5] {
            let (f, g) = real_space_coefficients(r, ai, aj, xi, 1.7);
            let (rf, rg) = rpy_coefficients(r, ai, aj, 1.7);
            let (wa, wb) = wave_kernel(r, ai, aj, xi, 1.7);
            let scale = rf.abs() + rg.abs();
            assert!((f - (rf - wa)).abs() < 1e-14 * scale, "{ai} {aj} {r}");
            assert!((g - (rg - wb)).abs() < 1e-14 * scale, "{ai} {aj} {r}");
        }
    }
}

/// A triclinic cell and a polydisperse set with overlapping, nested and coincident-image pairs.
fn scene(seed: u64, n: usize) -> (Cell, Vec<f64>, Vec<f64>) {
    let cell = Cell::new([[3.0, 0.0, 0.0], [0.7, 3.5, 0.0], [0.4, -0.3, 4.0]]).expect("cell");
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut pos: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-4.0..4.0)).collect();
    let radii: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..0.6)).collect();
    // Overlapping (regime II) and nested (regime III) pairs.
    for a in 0..3 {
        pos[3 + a] = pos[a] + [0.3, 0.2, 0.1][a];
        pos[6 + a] = pos[a] + [0.02, 0.0, 0.01][a];
    }
    (cell, pos, radii)
}

#[test]
fn the_periodic_mobility_does_not_depend_on_the_splitting_parameter() {
    let (cell, pos, radii) = scene(1, 9);
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    let mut previous: Option<Vec<f64>> = None;
    for xi in [0.6, 1.1, 2.0] {
        let split = EwaldSplit::with_xi(&cell, xi, a_max, 1.0, 1e-15).expect("split");
        assert!(split.tolerance_reached() <= 1e-15);
        let m = split.matrix(&pos, &radii).expect("matrix");
        if let Some(p) = &previous {
            let rel = max_diff(&m, p) / max_abs(p);
            assert!(rel < 1e-12, "xi {xi}: relative difference {rel:e}");
        }
        previous = Some(m);
    }
}

#[test]
fn the_periodic_mobility_is_symmetric_positive_definite_with_overlapping_unequal_beads() {
    let (cell, pos, radii) = scene(2, 12);
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    let split = EwaldSplit::new(&cell, radii.len(), a_max, 1.0, 1e-13).expect("split");
    let m = split.matrix(&pos, &radii).expect("matrix");
    let dim = 3 * radii.len();
    let mat = DMatrix::from_row_slice(dim, dim, &m);
    let asym = max_diff(mat.as_slice(), mat.transpose().as_slice());
    assert!(asym <= 1e-14 * max_abs(&m), "asymmetry {asym:e}");
    let eig = mat.symmetric_eigen();
    let min = eig.eigenvalues.min();
    assert!(min > 0.0, "smallest eigenvalue {min:e}");
}

#[test]
fn one_bead_in_a_cubic_cell_has_hasimotos_mobility() {
    // 6πηa μ = 1 − 2.837297… a/L + (4π/3)(a/L)³ for RPY beads: the far-field form of RPY has no
    // other term (the ∇⁴ term of two equal beads vanishes away from the images).
    for (a, l) in [(0.05, 1.0), (0.1, 1.0), (0.3, 2.0)] {
        let cell = Cell::new([[l, 0.0, 0.0], [0.0, l, 0.0], [0.0, 0.0, l]]).expect("cell");
        let split = EwaldSplit::new(&cell, 1, a, 2.0, 1e-14).expect("split");
        let m = split.matrix(&[0.3, -0.2, 0.1], &[a]).expect("matrix");
        let mu = m[0] * 6.0 * PI * 2.0 * a;
        let x = a / l;
        let expected = 1.0 - HASIMOTO_SC * x + 4.0 * PI / 3.0 * x.powi(3);
        assert!((mu - expected).abs() < 1e-12, "a/L {x}: {mu} vs {expected}");
        assert!(m[1].abs() < 1e-14 && m[4] == m[0] || (m[4] - m[0]).abs() < 1e-14 * m[0]);
    }
}

#[test]
fn a_large_cell_tends_to_free_space_with_an_order_one_over_l_difference() {
    // Two beads at a fixed separation: (M^per − M^RPY) 6πη L → −2.837297 I + O(r²/L²).
    let (ai, aj) = (0.3, 0.45);
    let d = [0.8, 0.4, -0.3];
    for l in [20.0, 40.0] {
        let cell = Cell::new([[l, 0.0, 0.0], [0.0, l, 0.0], [0.0, 0.0, l]]).expect("cell");
        let split = EwaldSplit::new(&cell, 2, aj, 1.0, 1e-13).expect("split");
        let pos = [0.0, 0.0, 0.0, d[0], d[1], d[2]];
        let m = split.matrix(&pos, &[ai, aj]).expect("matrix");
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let (f, g) = rpy_coefficients(r, ai, aj, 1.0);
        for a in 0..3 {
            for b in 0..3 {
                let free = f * f64::from(u8::from(a == b)) + g * d[a] * d[b] / (r * r);
                let per = m[a * 6 + 3 + b];
                let scaled = (per - free) * 6.0 * PI * l;
                let expected = if a == b { -HASIMOTO_SC } else { 0.0 };
                assert!(
                    (scaled - expected).abs() < 20.0 * (r / l).powi(2),
                    "L {l} ({a},{b}): {scaled}"
                );
            }
        }
    }
}

#[test]
fn the_mobility_does_not_depend_on_the_basis_of_the_lattice_nor_on_lattice_shifts() {
    let (cell, pos, radii) = scene(3, 7);
    let l = [[3.0, 0.0, 0.0], [0.7, 3.5, 0.0], [0.4, -0.3, 4.0]];
    let other = Cell::new([
        l[0],
        [l[1][0] + l[0][0], l[1][1] + l[0][1], l[1][2] + l[0][2]],
        [l[2][0] - l[1][0], l[2][1] - l[1][1], l[2][2] - l[1][2]],
    ])
    .expect("cell");
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    let m1 = EwaldSplit::new(&cell, 7, a_max, 1.0, 1e-14)
        .expect("split")
        .matrix(&pos, &radii)
        .expect("m");
    let m2 = EwaldSplit::new(&other, 7, a_max, 1.0, 1e-14)
        .expect("split")
        .matrix(&pos, &radii)
        .expect("m");
    assert!(max_diff(&m1, &m2) < 1e-12 * max_abs(&m1));
    // A bead moved by a lattice vector: the same mobility.
    let mut shifted = pos.clone();
    for a in 0..3 {
        shifted[3 * 4 + a] += 2.0 * l[1][a] - l[2][a];
    }
    let split = EwaldSplit::new(&cell, 7, a_max, 1.0, 1e-14).expect("split");
    let m3 = split.matrix(&shifted, &radii).expect("m");
    assert!(max_diff(&m1, &m3) < 1e-12 * max_abs(&m1));
}

#[test]
fn the_products_equal_the_matrix_and_do_not_depend_on_the_thread_count() {
    let (cell, pos, radii) = scene(4, 10);
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    let split = EwaldSplit::new(&cell, 10, a_max, 1.3, 1e-13).expect("split");
    let m = split.matrix(&pos, &radii).expect("matrix");
    let mut rng = SmallRng::seed_from_u64(9);
    let f: Vec<f64> = (0..30).map(|_| rng.random_range(-1.0..1.0)).collect();
    let u = split.matvec(&pos, &radii, &f).expect("matvec");
    let dense: Vec<f64> = (0..30)
        .map(|i| (0..30).map(|j| m[30 * i + j] * f[j]).sum())
        .collect();
    assert!(max_diff(&u, &dense) < 1e-13 * max_abs(&dense));
    // The rectangular product: rows 0..4 from sources 4..10.
    let ur = split
        .matvec_rect(&pos[..12], &radii[..4], &pos[12..], &radii[4..], &f[12..])
        .expect("rect");
    let block: Vec<f64> = (0..12)
        .map(|i| (12..30).map(|j| m[30 * i + j] * f[j]).sum())
        .collect();
    assert!(max_diff(&ur, &block) < 1e-13 * max_abs(&block));
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .expect("pool")
    };
    let one = pool(1).install(|| split.matvec(&pos, &radii, &f).expect("matvec"));
    let three = pool(3).install(|| split.matvec(&pos, &radii, &f).expect("matvec"));
    assert_eq!(one, three);
    let m1 = pool(1).install(|| split.matrix(&pos, &radii).expect("m"));
    assert_eq!(m1, m);
}

#[test]
fn bad_cells_tolerances_and_beads_are_refused_by_name() {
    let flat = Cell::new([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]]);
    assert!(
        matches!(flat, Err(FiberError::InvalidArgument { ref name, .. }) if name == "cell.vectors")
    );
    let nan = Cell::new([[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    assert!(
        matches!(nan, Err(FiberError::InvalidArgument { ref name, .. }) if name == "cell.vectors")
    );
    let cell = Cell::new([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).expect("cell");
    for tol in [0.0, 1e-16, 0.5, f64::NAN] {
        let e = EwaldSplit::new(&cell, 1, 0.1, 1.0, tol);
        assert!(
            matches!(e, Err(FiberError::InvalidArgument { ref name, .. }) if name == "ewald_tolerance")
        );
    }
    let split = EwaldSplit::new(&cell, 2, 0.1, 1.0, 1e-8).expect("split");
    let too_big = split.matrix(&[0.0; 6], &[0.1, 0.2]);
    assert!(
        matches!(too_big, Err(FiberError::InvalidArgument { ref name, .. }) if name == "radii")
    );
    let short = split.matvec(&[0.0; 6], &[0.1, 0.1], &[1.0; 5]);
    assert!(matches!(short, Err(FiberError::InvalidArgument { ref name, .. }) if name == "forces"));
}

#[test]
fn spectral_ewald_products_equal_the_direct_sum_to_the_tolerance() {
    for (seed, n, tol) in [(5, 40, 1e-12), (6, 200, 1e-8), (7, 60, 1e-5)] {
        let cell = Cell::new([[6.0, 0.0, 0.0], [1.5, 5.0, 0.0], [0.0, 0.8, 7.0]]).expect("cell");
        let mut rng = SmallRng::seed_from_u64(seed);
        let pos: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-3.0..9.0)).collect();
        let radii: Vec<f64> = (0..n).map(|_| rng.random_range(0.1..0.5)).collect();
        let f: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let split =
            EwaldSplit::with_method(&cell, n, 0.5, 1.0, tol, WaveMethod::Spectral).expect("split");
        let spectral = split.clone();
        let split = split.using(WaveMethod::Direct);
        let direct = split.matvec(&pos, &radii, &f).expect("direct");
        let u = spectral.matvec(&pos, &radii, &f).expect("spectral");
        // The window's error is a tenth of the tolerance, relative to the forces' size times the
        // largest self mobility.
        let scale = max_abs(&f) / (6.0 * PI * 0.5);
        let err = max_diff(&u, &direct) / scale;
        assert!(err < tol, "N {n}, tol {tol:e}: error {err:e}");
        let pool = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .expect("pool")
        };
        let one = pool(1).install(|| spectral.matvec(&pos, &radii, &f).expect("spectral"));
        assert_eq!(one, u);
    }
}

#[test]
fn the_rectangular_dense_block_is_the_off_diagonal_block_of_the_union() {
    let (cell, p, a) = scene(17, 14);
    let split = EwaldSplit::new(&cell, 14, 0.6, 1.0, 1e-12).unwrap();
    let full = split.matrix(&p, &a).unwrap();
    let (nt, ns) = (5, 9);
    let rect = split
        .matrix_rect(&p[..3 * nt], &a[..nt], &p[3 * nt..], &a[nt..])
        .unwrap();
    let n = nt + ns;
    let mut worst: f64 = 0.0;
    for r in 0..3 * nt {
        for c in 0..3 * ns {
            worst = worst.max((rect[r * 3 * ns + c] - full[r * 3 * n + 3 * nt + c]).abs());
        }
    }
    assert!(worst <= 1e-14 * max_abs(&full), "worst {worst:e}");
}
