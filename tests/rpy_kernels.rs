//! Kernel correctness of the RPY mobility (SPEC §1, §8.1), without Python.

use std::f64::consts::PI;

use fiberrs::rpy::{rpy_coefficients, rpy_matrix, rpy_matvec, rpy_matvec_rect};
use nalgebra::{DMatrix, SymmetricEigen};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn scaled(r: f64, ai: f64, aj: f64) -> (f64, f64) {
    let (f, g) = rpy_coefficients(r, ai, aj, 1.0);
    (6.0 * PI * f, 6.0 * PI * g)
}

#[test]
fn reference_table_spec_1_3() {
    let table = [
        (4.0, 1.0, 1.0, 0.1953125, 0.1640625),
        (2.0, 1.0, 1.0, 0.4375, 0.1875),
        (1.0, 1.0, 1.0, 0.71875, 0.09375),
        (3.0, 1.0, 2.0, 0.2962963, 0.1111111),
        (2.0, 1.0, 2.0, 0.419921875, 0.052734375),
        (1.5, 1.0, 2.0, 0.4719328704, 0.0217013889),
        (0.5, 1.0, 2.0, 0.5, 0.0),
    ];
    for (r, ai, aj, f_ref, g_ref) in table {
        for (a, b) in [(ai, aj), (aj, ai)] {
            let (f, g) = scaled(r, a, b);
            assert!(
                (f - f_ref).abs() < 1e-7,
                "f({r},{a},{b}) = {f}, expected {f_ref}"
            );
            assert!(
                (g - g_ref).abs() < 1e-7,
                "g({r},{a},{b}) = {g}, expected {g_ref}"
            );
        }
    }
}

#[test]
fn continuity_at_both_regime_boundaries() {
    for (ai, aj) in [(1.0, 1.0), (1.0, 2.0), (0.3, 1.7), (2.5, 0.61)] {
        let (sum, diff): (f64, f64) = (ai + aj, (ai - aj).abs());
        let eps = 1e-9 * sum;
        // I/II: C0 and C1.
        let (fl, gl) = scaled(sum - eps, ai, aj);
        let (fr, gr) = scaled(sum + eps, ai, aj);
        assert!((fl - fr).abs() < 1e-7 && (gl - gr).abs() < 1e-7);
        let h = 1e-5 * sum;
        let dl = |r0: f64| {
            let (f1, g1) = scaled(r0 - h, ai, aj);
            let (f0, g0) = scaled(r0, ai, aj);
            ((f0 - f1) / h, (g0 - g1) / h)
        };
        let dr = |r0: f64| {
            let (f1, g1) = scaled(r0 + h, ai, aj);
            let (f0, g0) = scaled(r0, ai, aj);
            ((f1 - f0) / h, (g1 - g0) / h)
        };
        let (dfl, dgl) = dl(sum);
        let (dfr, dgr) = dr(sum);
        assert!(
            (dfl - dfr).abs() < 1e-3 * dfl.abs().max(1e-3),
            "f' jumps at a_i+a_j: {dfl} vs {dfr}"
        );
        assert!(
            (dgl - dgr).abs() < 1e-3 * dgl.abs().max(1e-3),
            "g' jumps at a_i+a_j: {dgl} vs {dgr}"
        );
        // II/III: C0, with g -> 0 and f -> 1/(6πη a_>).
        if diff > 0.0 {
            let (fl, gl) = scaled(diff - 1e-9, ai, aj);
            let (fr, gr) = scaled(diff + 1e-9, ai, aj);
            assert!((fl - fr).abs() < 1e-7, "f jumps at |a_i-a_j|");
            assert!(gl == 0.0 && gr.abs() < 1e-7);
            assert!((fl - 1.0 / ai.max(aj)).abs() < 1e-12);
        }
    }
}

#[test]
fn equal_radii_limit() {
    let a: f64 = 0.7;
    for k in 1..40 {
        let r = 2.0 * a * k as f64 / 40.0;
        let (f, g) = scaled(r, a, a);
        assert!((f - (1.0 - 9.0 * r / (32.0 * a)) / a).abs() < 1e-12);
        assert!((g - 3.0 * r / (32.0 * a) / a).abs() < 1e-12);
    }
    let r = 5.0 * a;
    let (f, g) = scaled(r, a, a);
    let c = 6.0 / 8.0 / r;
    assert!((f - c * (1.0 + 2.0 * a * a / (3.0 * r * r))).abs() < 1e-14);
    assert!((g - c * (1.0 - 2.0 * a * a / (r * r))).abs() < 1e-14);
}

fn random_config(rng: &mut SmallRng, n: usize, box_size: f64) -> (Vec<f64>, Vec<f64>) {
    let pos: Vec<f64> = (0..3 * n)
        .map(|_| rng.random_range(0.0..box_size))
        .collect();
    let radii: Vec<f64> = (0..n).map(|_| rng.random_range(0.2..1.5)).collect();
    (pos, radii)
}

#[test]
fn symmetric_positive_definite_on_overlapping_polydisperse_configurations() {
    let mut rng = SmallRng::seed_from_u64(7);
    for trial in 0..40 {
        let n = 4 + trial % 20;
        // Dense packing: most pairs overlap, many are nested.
        let (pos, radii) = random_config(&mut rng, n, 1.0 + trial as f64 * 0.1);
        let m = rpy_matrix(&pos, &radii, 1.0).unwrap();
        let dim = 3 * n;
        let mat = DMatrix::from_row_slice(dim, dim, &m);
        assert!(
            (&mat - mat.transpose()).abs().max() < 1e-14,
            "not symmetric"
        );
        let eig = SymmetricEigen::new(mat).eigenvalues;
        let min = eig.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(min > 0.0, "trial {trial}: min eigenvalue {min}");
    }
}

#[test]
fn matvec_equals_dense_product() {
    let mut rng = SmallRng::seed_from_u64(11);
    for &n in &[1usize, 2, 7, 8, 9, 33, 300, 700] {
        let (pos, radii) = random_config(&mut rng, n, (n as f64).cbrt() * 2.0);
        let f: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let m = rpy_matrix(&pos, &radii, 0.8).unwrap();
        let u = rpy_matvec(&pos, &radii, &f, 0.8).unwrap();
        let dim = 3 * n;
        let scale = u.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for r in 0..dim {
            let exact: f64 = (0..dim).map(|c| m[r * dim + c] * f[c]).sum();
            assert!(
                (exact - u[r]).abs() <= 1e-12 * scale.max(1.0),
                "n={n} row {r}: {exact} vs {}",
                u[r]
            );
        }
    }
}

#[test]
fn rectangular_product_equals_dense_block() {
    let mut rng = SmallRng::seed_from_u64(5);
    let (tp, tr) = random_config(&mut rng, 37, 3.0);
    let (sp, sr) = random_config(&mut rng, 53, 3.0);
    let f: Vec<f64> = (0..3 * 53).map(|_| rng.random_range(-1.0..1.0)).collect();
    let u = rpy_matvec_rect(&tp, &tr, &sp, &sr, &f, 1.0).unwrap();
    let mut all_p = tp.clone();
    all_p.extend_from_slice(&sp);
    let mut all_r = tr.clone();
    all_r.extend_from_slice(&sr);
    let m = rpy_matrix(&all_p, &all_r, 1.0).unwrap();
    let dim = 3 * 90;
    for r in 0..3 * 37 {
        let exact: f64 = (0..3 * 53).map(|c| m[r * dim + 3 * 37 + c] * f[c]).sum();
        assert!((exact - u[r]).abs() < 1e-12, "row {r}");
    }
}

#[test]
fn single_and_two_sphere_closed_forms() {
    let a = 0.5;
    let u = rpy_matvec(&[0.0; 3], &[a], &[1.0, -2.0, 0.5], 2.0).unwrap();
    let mu = 1.0 / (6.0 * PI * 2.0 * a);
    assert!((u[0] - mu).abs() < 1e-15 && (u[1] + 2.0 * mu).abs() < 1e-15);
    // Equal forces F on two equal spheres, in units of F/(6πηa) (SPEC §8.1).
    let mu0 = 1.0 / (6.0 * PI * a);
    for (r, side, inline) in [(2.0 * a, 1.4375, 1.625), (4.0 * a, 1.1953125, 1.359375)] {
        let pos = [0.0, 0.0, 0.0, r, 0.0, 0.0];
        let perp = rpy_matvec(&pos, &[a, a], &[0.0, 1.0, 0.0, 0.0, 1.0, 0.0], 1.0).unwrap();
        let par = rpy_matvec(&pos, &[a, a], &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0], 1.0).unwrap();
        assert!(
            (perp[1] / mu0 - side).abs() < 1e-12,
            "side by side at r={r}: {}",
            perp[1] / mu0
        );
        assert!(
            (par[0] / mu0 - inline).abs() < 1e-12,
            "in line at r={r}: {}",
            par[0] / mu0
        );
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    assert!(rpy_matrix(&[0.0; 5], &[1.0, 1.0], 1.0).is_err());
    assert!(rpy_matrix(&[0.0; 6], &[1.0, -1.0], 1.0).is_err());
    assert!(rpy_matrix(&[0.0, f64::NAN, 0.0], &[1.0], 1.0).is_err());
    assert!(rpy_matvec(&[0.0; 3], &[1.0], &[0.0; 3], 0.0).is_err());
    assert!(rpy_matvec(&[0.0; 3], &[1.0], &[0.0; 6], 1.0).is_err());
    assert!(rpy_matvec(&[0.0; 3], &[1.0], &[f64::INFINITY, 0.0, 0.0], 1.0).is_err());
    let e = rpy_matvec(&[0.0; 6], &[1.0, 0.0], &[0.0; 6], 1.0).unwrap_err();
    assert!(e.to_string().contains("radii"), "{e}");
}
