//! The vectorised matrix-free RPY products (AVX-512 where available, portable otherwise)
//! against a scalar reference built from `rpy_block`, on polydisperse configurations with many
//! overlapping, nested and coincident pairs; plus determinism across calls and thread counts.
//!
//! Throughput: `cargo bench --bench kernels` (benches/kernels.rs).

use fiberrs::rpy::{
    rect_matvec_soa, rpy_block, rpy_matvec, rpy_matvec_rect, self_mobility, sym_matvec_soa, BeadSoa,
};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Random beads in a cube of side `box_size`, radii in `[rmin, rmax)`. A few beads are placed
/// exactly on top of others (nested pairs at r = 0) and a few at exactly `r = a_i + a_j`.
fn config(
    rng: &mut SmallRng,
    n: usize,
    box_size: f64,
    rmin: f64,
    rmax: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut pos: Vec<f64> = (0..3 * n)
        .map(|_| rng.random_range(0.0..box_size))
        .collect();
    let radii: Vec<f64> = (0..n).map(|_| rng.random_range(rmin..rmax)).collect();
    for i in (3..n).step_by(7) {
        let j = rng.random_range(0..i);
        if i % 2 == 1 {
            // Coincident centres (regime III, or an equal-radius double bead).
            for c in 0..3 {
                pos[3 * i + c] = pos[3 * j + c];
            }
        } else {
            // Touching along x.
            pos[3 * i] = pos[3 * j] + radii[i] + radii[j];
            pos[3 * i + 1] = pos[3 * j + 1];
            pos[3 * i + 2] = pos[3 * j + 2];
        }
    }
    (pos, radii)
}

fn forces(rng: &mut SmallRng, n: usize) -> Vec<f64> {
    (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// `M_TS F_S` by explicit 3×3 blocks; `same` adds the self term and skips i = j.
fn reference(
    tp: &[f64],
    tr: &[f64],
    sp: &[f64],
    sr: &[f64],
    f: &[f64],
    visc: f64,
    same: bool,
) -> Vec<f64> {
    let nt = tr.len();
    let ns = sr.len();
    let mut u = vec![0.0; 3 * nt];
    for i in 0..nt {
        let ri = [tp[3 * i], tp[3 * i + 1], tp[3 * i + 2]];
        for j in 0..ns {
            if same && i == j {
                let mu = self_mobility(tr[i], visc);
                for c in 0..3 {
                    u[3 * i + c] += mu * f[3 * j + c];
                }
                continue;
            }
            let rj = [sp[3 * j], sp[3 * j + 1], sp[3 * j + 2]];
            let m = rpy_block(&ri, &rj, tr[i], sr[j], visc);
            for a in 0..3 {
                for b in 0..3 {
                    u[3 * i + a] += m[(a, b)] * f[3 * j + b];
                }
            }
        }
    }
    u
}

/// Max |u − v| / max |v|.
fn rel_err(u: &[f64], v: &[f64]) -> f64 {
    let scale = v.iter().map(|x| x.abs()).fold(0.0, f64::max).max(1e-300);
    u.iter()
        .zip(v)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
        / scale
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn in_pool<T: Send>(k: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(k)
        .build()
        .unwrap()
        .install(f)
}

const SIZES: [usize; 17] = [
    1, 2, 3, 5, 7, 8, 9, 15, 16, 17, 31, 63, 65, 127, 333, 641, 1203,
];

#[test]
fn symmetric_product_matches_scalar_reference() {
    let mut rng = SmallRng::seed_from_u64(2024);
    let mut worst: f64 = 0.0;
    for &n in &SIZES {
        for (k, &(density, rmin, rmax)) in [
            (1.0, 0.2, 1.5),         // dense: most pairs overlap
            (0.3, 0.05, 2.0),        // strongly polydisperse: many nested pairs
            (3.0, 0.5, 0.5 + 1e-12), // monodisperse, dilute
        ]
        .iter()
        .enumerate()
        {
            let side = density * (n as f64).cbrt() * 2.0;
            let (p, r) = config(&mut rng, n, side, rmin, rmax);
            let f = forces(&mut rng, n);
            let visc = 0.7 + k as f64 * 0.3;
            let u = rpy_matvec(&p, &r, &f, visc).unwrap();
            let v = reference(&p, &r, &p, &r, &f, visc, true);
            let e = rel_err(&u, &v);
            worst = worst.max(e);
            assert!(e < 1e-12, "n={n} case {k}: relative error {e:e}");
        }
    }
    eprintln!("symmetric product: max relative error {worst:e}");
}

#[test]
fn rectangular_products_match_scalar_reference() {
    let mut rng = SmallRng::seed_from_u64(99);
    let mut worst: f64 = 0.0;
    // (targets, sources): tiny, odd, the simulation's obstacle<-fiber shapes, and one above the
    // parallel threshold.
    for &(nt, ns) in &[
        (1, 1),
        (1, 3),
        (3, 2),
        (5, 9),
        (17, 13),
        (100, 75),
        (318, 100),
        (1500, 318),
    ] {
        let side = ((nt + ns) as f64).cbrt() * 1.5;
        let (tp, tr) = config(&mut rng, nt, side, 0.1, 1.2);
        let (sp, sr) = config(&mut rng, ns, side, 0.1, 1.2);
        let f = forces(&mut rng, ns);
        let u = rpy_matvec_rect(&tp, &tr, &sp, &sr, &f, 1.3).unwrap();
        let v = reference(&tp, &tr, &sp, &sr, &f, 1.3, false);
        let e = rel_err(&u, &v);
        worst = worst.max(e);
        assert!(e < 1e-12, "rect {nt}x{ns}: relative error {e:e}");
    }
    // Same set (self term added, self pair skipped).
    for &n in &[1usize, 2, 3, 9, 64, 700] {
        let (p, r) = config(&mut rng, n, (n as f64).cbrt() * 1.5, 0.1, 1.2);
        let f = forces(&mut rng, n);
        let s = BeadSoa::new(&p, &r, &f);
        let mut u = vec![0.0; 3 * n];
        rect_matvec_soa(&s, &s, 0.9, true, &mut u);
        let v = reference(&p, &r, &p, &r, &f, 0.9, true);
        let e = rel_err(&u, &v);
        worst = worst.max(e);
        assert!(e < 1e-12, "rect same set n={n}: relative error {e:e}");
    }
    eprintln!("rectangular products: max relative error {worst:e}");
}

#[test]
fn soa_entry_points_reuse_buffers_correctly() {
    // The simulation reuses BeadSoa values across sizes (set_positions / set_forces).
    let mut rng = SmallRng::seed_from_u64(3);
    let mut s = BeadSoa::default();
    for &n in &[40usize, 7, 130, 1, 66] {
        let (p, r) = config(&mut rng, n, 4.0, 0.1, 0.9);
        let f = forces(&mut rng, n);
        s.set_positions(&p, &r);
        s.set_forces(&f);
        let mut u = vec![f64::NAN; 3 * n];
        sym_matvec_soa(&s, 1.0, &mut u);
        let v = reference(&p, &r, &p, &r, &f, 1.0, true);
        assert!(rel_err(&u, &v) < 1e-12, "n={n}");
    }
}

#[test]
fn products_are_deterministic_across_calls_and_thread_counts() {
    let mut rng = SmallRng::seed_from_u64(17);
    // Below and above the parallel threshold (n²/2 = 200 000 pairs ⇔ n ≈ 632).
    for &n in &[5usize, 300, 633, 1500, 2501] {
        let (p, r) = config(&mut rng, n, (n as f64).cbrt() * 2.0, 0.2, 1.5);
        let f = forces(&mut rng, n);
        let first = bits(&rpy_matvec(&p, &r, &f, 1.0).unwrap());
        assert_eq!(first, bits(&rpy_matvec(&p, &r, &f, 1.0).unwrap()), "n={n}");
        for k in [1, 2, 3] {
            let u = in_pool(k, || rpy_matvec(&p, &r, &f, 1.0).unwrap());
            assert_eq!(first, bits(&u), "n={n}, {k} threads");
        }
    }
    for &(nt, ns) in &[(100usize, 75usize), (1500, 318), (318, 1500)] {
        let (tp, tr) = config(&mut rng, nt, 6.0, 0.1, 0.5);
        let (sp, sr) = config(&mut rng, ns, 6.0, 0.1, 0.5);
        let f = forces(&mut rng, ns);
        let go = || rpy_matvec_rect(&tp, &tr, &sp, &sr, &f, 1.0).unwrap();
        let first = bits(&go());
        assert_eq!(first, bits(&go()));
        for k in [1, 2, 3] {
            assert_eq!(first, bits(&in_pool(k, go)), "rect {nt}x{ns}, {k} threads");
        }
    }
}
