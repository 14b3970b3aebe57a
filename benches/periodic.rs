//! The periodic RPY product (SPEC §12.2) at a set tolerance against the free-space product of
//! the same beads, measured in the same run, and its error against a tighter periodic product.
//! No assertion: a measurement.
//!
//! `cargo bench --bench periodic` (sizes 10³, 10⁴, 10⁵). Environment:
//! `FIBERRS_BENCH_SIZES=200,500,1000` the sizes; `FIBERRS_BENCH_TOL=1e-6` the tolerance;
//! `FIBERRS_BENCH_DENSITY=0.25` beads per unit volume; `FIBERRS_BENCH_FREE_MAX=100000` the
//! largest `N` whose free-space product is timed (above it, extrapolated as `N²`);
//! `FIBERRS_BENCH_REF_MAX=100000` the largest `N` whose error is measured (reference: the same
//! beads at tolerance `tol / 1000`, auto split).
//!
//! Beads: radii in [0.1, 0.5], uniform in a cubic cell, forces in [−1, 1).

use std::time::Instant;

use fiberrs::cell::Cell;
use fiberrs::periodic::EwaldSplit;
use fiberrs::rpy::rpy_matvec;

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Best wall time of `reps` calls (seconds) and the last result.
fn best<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut t_best = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let r = f();
        t_best = t_best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (t_best, out.expect("at least one call"))
}

fn main() {
    let sizes: Vec<usize> = std::env::var("FIBERRS_BENCH_SIZES")
        .unwrap_or_else(|_| "1000,10000,100000".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let tol: f64 = env_or("FIBERRS_BENCH_TOL", 1e-6);
    let density: f64 = env_or("FIBERRS_BENCH_DENSITY", 0.25);
    let free_max: usize = env_or("FIBERRS_BENCH_FREE_MAX", 100_000);
    let ref_max: usize = env_or("FIBERRS_BENCH_REF_MAX", 100_000);
    println!(
        "tolerance {tol:e}, {density} beads per unit volume, radii 0.1-0.5, SIMD path {}, {} threads",
        fiberrs::simd::active(),
        rayon::current_num_threads()
    );
    println!(
        "{:>8} {:>7} {:>9} {:>10} {:>9} {:>8} {:>9} {:>9}  split",
        "N", "cell", "set-up s", "periodic s", "free s", "per/free", "err/max|U|", "reached"
    );
    for &n in &sizes {
        let side = (n as f64 / density).cbrt();
        let mut st = 7 + n as u64;
        let pos: Vec<f64> = (0..3 * n).map(|_| side * lcg(&mut st)).collect();
        let radii: Vec<f64> = (0..n).map(|_| 0.1 + 0.4 * lcg(&mut st)).collect();
        let f: Vec<f64> = (0..3 * n).map(|_| 2.0 * lcg(&mut st) - 1.0).collect();
        let cell = Cell::new([[side, 0.0, 0.0], [0.0, side, 0.0], [0.0, 0.0, side]])
            .expect("a cubic cell");
        let reps = if n <= 2000 {
            20
        } else if n <= 20_000 {
            5
        } else if n <= 200_000 {
            2
        } else {
            1
        };
        let (free, free_note) = if n <= free_max {
            let (t, _) = best(if n > 20_000 { 1 } else { reps }, || {
                rpy_matvec(&pos, &radii, &f, 1.0).expect("free product")
            });
            (t, "")
        } else {
            (f64::NAN, "")
        };
        let t0 = Instant::now();
        let split = EwaldSplit::new(&cell, n, 0.5, 1.0, tol).expect("split");
        let setup = t0.elapsed().as_secs_f64();
        let (per, u) = best(reps, || split.matvec(&pos, &radii, &f).expect("product"));
        let err = if n <= ref_max {
            let reference = EwaldSplit::new(&cell, n, 0.5, 1.0, tol * 1e-3)
                .expect("reference split")
                .matvec(&pos, &radii, &f)
                .expect("reference product");
            let umax = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let e = u
                .iter()
                .zip(&reference)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            e / umax
        } else {
            f64::NAN
        };
        let timings = split.matvec_timed(&pos, &radii, &f).ok().map(|(_, t)| t);
        println!(
            "{n:>8} {side:>7.1} {setup:>9.3} {per:>10.4} {free:>9.4} {:>8.3} {err:>9.2e} {:>9.2e}  {:?} xi {:.3} r_c {:.2} k_c {:.2} grid {:?}{free_note}",
            per / free,
            split.tolerance_reached(),
            split.method(),
            split.xi(),
            split.r_cut(),
            split.k_cut(),
            split.grid_shape(),
        );
        if let Some(t) = timings {
            println!("         phases: {t}");
        }
    }
}
