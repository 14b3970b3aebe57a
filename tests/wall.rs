//! The Rotne–Prager–Blake wall mobility (SPEC §11.2), without Python: Swan & Brady's self
//! mobilities, symmetry and positive definiteness, the far-wall limit, rotation covariance and
//! the refusal of bad input; the matrix-free products (thread-count independence, symmetric
//! against rectangular, the validated entry points); the wall's contact law.

use std::f64::consts::PI;

use fiberrs::mobility::{rpy_wall_matvec, rpy_wall_matvec_rect, Beads, Mobility};
use fiberrs::rpy::rpy_matrix;
use fiberrs::wall::{self, rpy_wall_matrix, Wall};
use fiberrs::FiberError;
use nalgebra::{DMatrix, Matrix3, Rotation3, SymmetricEigen, Unit, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Relative accuracy of a formula evaluated in a few dozen floating-point operations.
const EXACT: f64 = 1e-13;

fn floor() -> Wall {
    Wall::new([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).unwrap()
}

fn block(m: &[f64], dim: usize, i: usize, j: usize) -> Matrix3<f64> {
    Matrix3::from_fn(|a, b| m[(3 * i + a) * dim + 3 * j + b])
}

/// Swan & Brady (2007): `6πηa M_∥ = 1 − 9z/16 + z³/8 − z⁵/16`, `6πηa M_⊥ = 1 − 9z/8 + z³/2 − z⁵/8`.
fn swan_brady(z: f64) -> (f64, f64) {
    (
        1.0 - 9.0 / 16.0 * z + z.powi(3) / 8.0 - z.powi(5) / 16.0,
        1.0 - 9.0 / 8.0 * z + z.powi(3) / 2.0 - z.powi(5) / 8.0,
    )
}

#[test]
fn self_mobility_matches_swan_brady() {
    let (a, eta) = (0.7, 1.3);
    for k in 0..=40 {
        // h/a from 1.05 to 100, log-spaced.
        let ratio = 1.05 * (100.0f64 / 1.05).powf(k as f64 / 40.0);
        let h = ratio * a;
        let m = rpy_wall_matrix(&[0.3, -2.0, h], &[a], eta, &floor()).unwrap();
        let (par, perp) = swan_brady(1.0 / ratio);
        let scale = 6.0 * PI * eta * a;
        for (d, want) in [(0, par), (4, par), (8, perp)] {
            let got = scale * m[d];
            assert!(
                ((got - want) / want).abs() < EXACT,
                "h/a = {ratio}: entry {d} is {got}, Swan & Brady give {want}"
            );
        }
        for d in [1, 2, 3, 5, 6, 7] {
            assert!(
                (scale * m[d]).abs() < EXACT,
                "h/a = {ratio}: off-diagonal {d} = {}",
                m[d]
            );
        }
    }
}

#[test]
fn damped_below_one_radius() {
    // A bead closer to the wall than its radius: M = B² M(h = a), B = h/a (SPEC §11.2).
    let a = 1.5;
    let (par, perp) = swan_brady(1.0);
    for frac in [0.9, 0.5, 1e-3] {
        let m = rpy_wall_matrix(&[0.0, 0.0, frac * a], &[a], 1.0, &floor()).unwrap();
        let scale = 6.0 * PI * a / (frac * frac);
        for (d, want) in [(0, par), (4, par), (8, perp)] {
            assert!(((scale * m[d] - want) / want).abs() < EXACT);
        }
    }
}

/// A random polydisperse configuration above the floor `z = 0`, with overlapping pairs and
/// beads closer to the wall than their radius.
fn random_configuration(rng: &mut SmallRng, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut pos = Vec::with_capacity(3 * n);
    let mut radii = Vec::with_capacity(n);
    for k in 0..n {
        let a = rng.random_range(0.3..2.0);
        let h = if k % 3 == 0 {
            rng.random_range(0.02..1.0) * a
        } else {
            rng.random_range(a..6.0)
        };
        if k % 4 == 1 {
            // Overlap the previous bead: centre within the sum of radii.
            let (x, y) = (pos[3 * (k - 1)], pos[3 * (k - 1) + 1]);
            let off = rng.random_range(0.0..1.0) * (a + radii[k - 1]);
            pos.extend([x + off, y, h]);
        } else {
            pos.extend([rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), h]);
        }
        radii.push(a);
    }
    (pos, radii)
}

#[test]
fn symmetric_positive_definite() {
    let mut rng = SmallRng::seed_from_u64(13);
    for trial in 0..20 {
        let n = 8 + 2 * trial;
        let (pos, radii) = random_configuration(&mut rng, n);
        let dim = 3 * n;
        let m = DMatrix::from_row_slice(
            dim,
            dim,
            &rpy_wall_matrix(&pos, &radii, 1.0, &floor()).unwrap(),
        );
        let norm = m.abs().max();
        let asym = (&m - m.transpose()).abs().max();
        assert!(asym <= EXACT * norm, "trial {trial}: asymmetry {asym}");
        let eig = SymmetricEigen::new(m.clone()).eigenvalues;
        let (lo, hi) = (eig.min(), eig.max());
        // Eigenvalues are resolved to ~ dim·ε·λ_max; the smallest must be clearly above that.
        assert!(
            lo > 100.0 * dim as f64 * f64::EPSILON * hi,
            "trial {trial}: smallest eigenvalue {lo} (largest {hi})"
        );
        assert!(m.cholesky().is_some(), "trial {trial}: Cholesky failed");
    }
}

#[test]
fn far_from_the_wall_tends_to_free_rpy() {
    let mut rng = SmallRng::seed_from_u64(7);
    let (pos0, radii) = {
        let (mut p, r) = random_configuration(&mut rng, 10);
        for k in 0..10 {
            p[3 * k + 2] = rng.random_range(-3.0..3.0);
        }
        (p, r)
    };
    let free = rpy_matrix(&pos0, &radii, 1.0).unwrap();
    let mut previous = f64::INFINITY;
    for h in [1e2, 1e4, 1e6] {
        let pos: Vec<f64> = pos0
            .iter()
            .enumerate()
            .map(|(k, &x)| if k % 3 == 2 { x + h } else { x })
            .collect();
        let m = rpy_wall_matrix(&pos, &radii, 1.0, &floor()).unwrap();
        // The correction of a block is that of an image at distance ≈ 2h: ~ 1/(8πη h)
        // against the free block's ≥ 1/(8πη r_max); its size relative to the matrix is O(r/h).
        let norm = free.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = m
            .iter()
            .zip(&free)
            .fold(0.0f64, |d, (a, b)| d.max((a - b).abs()));
        let span = 20.0; // box size of the configuration, in length units
        assert!(diff < span / h * norm, "h = {h}: |M - M_free| = {diff}");
        assert!(
            diff < previous / 10.0,
            "h = {h}: the correction does not decay"
        );
        previous = diff;
    }
}

#[test]
fn rotating_configuration_and_wall_rotates_the_matrix() {
    let mut rng = SmallRng::seed_from_u64(3);
    let n = 12;
    let (pos, radii) = random_configuration(&mut rng, n);
    let wall = Wall::new([0.4, -1.0, 0.0], [0.0, 0.0, 2.0]).unwrap();
    let shifted: Vec<f64> = pos
        .chunks(3)
        .flat_map(|p| [p[0] + 0.4, p[1] - 1.0, p[2]])
        .collect();
    let m = rpy_wall_matrix(&shifted, &radii, 1.0, &wall).unwrap();
    let dim = 3 * n;
    let norm = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for trial in 0..5 {
        let axis = Unit::new_normalize(Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ));
        let q = *Rotation3::from_axis_angle(&axis, rng.random_range(0.1..3.0)).matrix();
        let t = Vector3::new(1.0, 2.0, -3.0) * trial as f64;
        let rotated: Vec<f64> = shifted
            .chunks(3)
            .flat_map(|p| {
                let v: [f64; 3] = (q * Vector3::new(p[0], p[1], p[2]) + t).into();
                v
            })
            .collect();
        let wp: [f64; 3] = (q * Vector3::from(wall.point()) + t).into();
        let wn: [f64; 3] = (q * Vector3::from(wall.normal())).into();
        let rotated_wall = Wall::new(wp, wn).unwrap();
        let mr = rpy_wall_matrix(&rotated, &radii, 1.0, &rotated_wall).unwrap();
        for i in 0..n {
            for j in 0..n {
                let want = q * block(&m, dim, i, j) * q.transpose();
                let err = (block(&mr, dim, i, j) - want).abs().max();
                assert!(
                    err < EXACT * norm,
                    "trial {trial}: block ({i},{j}) off by {err}"
                );
            }
        }
    }
}

fn invalid_name(e: FiberError) -> (String, String) {
    match e {
        FiberError::InvalidArgument { name, message } => (name, message),
        other => panic!("expected InvalidArgument, got {other:?}"),
    }
}

#[test]
fn bad_input_names_its_field() {
    for normal in [
        [0.0, 0.0, 0.0],
        [0.0, f64::NAN, 1.0],
        [f64::INFINITY, 0.0, 1.0],
    ] {
        let (name, _) = invalid_name(Wall::new([0.0; 3], normal).unwrap_err());
        assert_eq!(name, "wall.normal");
    }
    let (name, _) = invalid_name(Wall::new([0.0, f64::NAN, 0.0], [0.0, 0.0, 1.0]).unwrap_err());
    assert_eq!(name, "wall.point");
    for z in [0.0, -0.5] {
        let pos = [0.0, 0.0, 2.0, 1.0, 1.0, z];
        let e = rpy_wall_matrix(&pos, &[1.0, 1.0], 1.0, &floor()).unwrap_err();
        let (name, message) = invalid_name(e);
        assert_eq!(name, "positions");
        assert!(message.contains("bead 1"), "{message}");
    }
    // A tilted wall: the height is measured along its normal.
    let tilted = Wall::new([0.0; 3], [1.0, 0.0, 0.0]).unwrap();
    let e = rpy_wall_matrix(&[-0.1, 0.0, 5.0], &[1.0], 1.0, &tilted).unwrap_err();
    assert_eq!(invalid_name(e).0, "positions");
    let e = rpy_wall_matrix(&[0.0, 0.0, 5.0], &[1.0], 0.0, &floor()).unwrap_err();
    assert_eq!(invalid_name(e).0, "viscosity");
}

/// Polydisperse beads above a tilted wall (some below one radius) and random forces, prepared
/// for products.
fn prepared(n: usize, seed: u64) -> (Mobility, Beads, Vec<f64>) {
    let wall = Wall::new([0.5, -0.5, -1.0], [0.2, 0.4, 1.0]).unwrap();
    let mut rng = SmallRng::seed_from_u64(seed);
    let (pos0, radii) = random_configuration(&mut rng, n);
    // Measure the heights of random_configuration (made for the floor) along the tilted normal.
    let nv = wall.normal();
    let mut pos = pos0.clone();
    for i in 0..n {
        let r = [pos0[3 * i], pos0[3 * i + 1], pos0[3 * i + 2]];
        let dh = pos0[3 * i + 2] - wall.height(&r);
        for c in 0..3 {
            pos[3 * i + c] += dh * nv[c];
        }
    }
    let f: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mob = Mobility::new(0.7, Some(wall)).unwrap();
    let beads = mob.beads("positions", &pos, &radii, &f).unwrap();
    (mob, beads, f)
}

#[test]
fn wall_products_are_bit_identical_for_any_thread_count() {
    // n = 700: above the parallel threshold of both wall products (50 000 pairs).
    let (mob, beads, _) = prepared(700, 21);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut u = vec![0.0; 3 * beads.n()];
            mob.sym_matvec(&beads, &mut u);
            let mut v = vec![0.0; 3 * beads.n()];
            wall::add_wall_rect_matvec(
                mob.wall().unwrap(),
                &beads.soa,
                &beads.heights,
                &beads.soa,
                &beads.heights,
                mob.viscosity(),
                &mut v,
            );
            (u, v)
        })
    };
    let (u1, v1) = run(1);
    for threads in [2, 3] {
        let (u, v) = run(threads);
        assert!(
            u.iter().zip(&u1).all(|(a, b)| a.to_bits() == b.to_bits()),
            "sym_matvec differs between 1 and {threads} threads"
        );
        assert!(
            v.iter().zip(&v1).all(|(a, b)| a.to_bits() == b.to_bits()),
            "rect wall product differs between 1 and {threads} threads"
        );
    }
}

#[test]
fn symmetric_wall_product_equals_the_rectangular_one_on_the_same_set() {
    // Each unordered pair once, applied to both beads (ΔM_ji = ΔM_ijᵀ), against every ordered
    // pair evaluated directly: equal to the round-off of sums of n terms.
    for (n, seed) in [(1, 1), (7, 2), (40, 3), (700, 4)] {
        let (mob, beads, _) = prepared(n, seed);
        let w = mob.wall().unwrap();
        let (mut sym, mut rect) = (vec![0.0; 3 * n], vec![0.0; 3 * n]);
        wall::add_wall_sym_matvec(w, &beads.soa, &beads.heights, 0.7, &mut sym);
        wall::add_wall_rect_matvec(
            w,
            &beads.soa,
            &beads.heights,
            &beads.soa,
            &beads.heights,
            0.7,
            &mut rect,
        );
        let scale = rect.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for k in 0..3 * n {
            assert!(
                (sym[k] - rect[k]).abs() <= 1e-13 * scale,
                "n = {n}, entry {k}: {} vs {}",
                sym[k],
                rect[k]
            );
        }
    }
}

#[test]
fn wall_matvec_functions_validate_and_match_the_matrix() {
    let (pos, radii) = random_configuration(&mut SmallRng::seed_from_u64(5), 30);
    let f: Vec<f64> = (0..90).map(|k| ((k * 7) % 11) as f64 - 5.0).collect();
    let m = rpy_wall_matrix(&pos, &radii, 1.0, &floor()).unwrap();
    let u = rpy_wall_matvec(&pos, &radii, &f, 1.0, &floor()).unwrap();
    let scale = u.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for r in 0..90 {
        let want: f64 = (0..90).map(|c| m[r * 90 + c] * f[c]).sum();
        assert!((u[r] - want).abs() <= 1e-13 * scale * 10.0, "row {r}");
    }
    let ur = rpy_wall_matvec_rect(
        &pos[..30],
        &radii[..10],
        &pos[30..],
        &radii[10..],
        &f[30..],
        1.0,
        &floor(),
    )
    .unwrap();
    for r in 0..30 {
        let want: f64 = (30..90).map(|c| m[r * 90 + c] * f[c]).sum();
        assert!((ur[r] - want).abs() <= 1e-12 * scale, "rect row {r}");
    }
    let below = [0.0, 0.0, 1.0, 0.0, 0.0, -0.2];
    let e = rpy_wall_matvec(&below, &[0.1, 0.1], &[0.0; 6], 1.0, &floor()).unwrap_err();
    assert_eq!(invalid_name(e).0, "positions");
    let e = rpy_wall_matvec_rect(
        &below,
        &[0.1, 0.1],
        &[0.0, 0.0, 1.0],
        &[0.1],
        &[0.0; 3],
        1.0,
        &floor(),
    )
    .unwrap_err();
    assert_eq!(invalid_name(e).0, "targets");
    let e = rpy_wall_matvec_rect(
        &[0.0, 0.0, 1.0],
        &[0.1],
        &below,
        &[0.1, 0.1],
        &[0.0; 6],
        1.0,
        &floor(),
    )
    .unwrap_err();
    assert_eq!(invalid_name(e).0, "sources");
    let e = rpy_wall_matvec(&pos, &radii, &f[..3], 1.0, &floor()).unwrap_err();
    assert_eq!(invalid_name(e).0, "forces");
    let mut bad = f.clone();
    bad[4] = f64::NAN;
    let e = rpy_wall_matvec(&pos, &radii, &bad, 1.0, &floor()).unwrap_err();
    assert_eq!(invalid_name(e).0, "forces");
    let e = rpy_wall_matvec(&pos, &radii, &f, -1.0, &floor()).unwrap_err();
    assert_eq!(invalid_name(e).0, "viscosity");
}
