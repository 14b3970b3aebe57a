//! Throughput of the vector kernels on every SIMD path this CPU runs, as ratios to the
//! portable path measured in the same run (the ISAs alternate batch by batch, so a change in
//! the machine's load affects all of them alike). No assertion: a measurement.
//!
//! `cargo bench --bench kernels` (`FIBERRS_BENCH_QUICK=1` for one small size of each).

use std::time::Instant;

use fiberrs::mobility::Mobility;
use fiberrs::rpy::{rect_matvec_soa_on, sym_matvec_soa_on, BeadSoa};
use fiberrs::simd::Isa;
use fiberrs::wall::Wall;

/// Deterministic pseudo-random numbers in [0, 1).
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// `n` polydisperse beads (radii 0.2–1.5) in a cube of side `side`, above `z = 2` (so that a
/// wall at `z = 0` sees them all above it), and forces in [−½, ½).
fn beads(n: usize, side: f64, st: &mut u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let pos = (0..3 * n)
        .map(|k| side * lcg(st) + if k % 3 == 2 { 2.0 } else { 0.0 })
        .collect();
    let radii = (0..n).map(|_| 0.2 + 1.3 * lcg(st)).collect();
    let forces = (0..3 * n).map(|_| lcg(st) - 0.5).collect();
    (pos, radii, forces)
}

/// One path's product, named by its ISA.
type Run<'a> = (Isa, Box<dyn FnMut() + 'a>);

/// The best mean time per call of each `(isa, run)` over `batches` rounds of `reps` calls,
/// the ISAs alternating within each round.
fn best_times(batches: usize, reps: usize, runs: &mut [Run<'_>]) -> Vec<f64> {
    let mut best = vec![f64::INFINITY; runs.len()];
    for _ in 0..batches {
        for (k, (_, run)) in runs.iter_mut().enumerate() {
            let t = Instant::now();
            for _ in 0..reps {
                run();
            }
            best[k] = best[k].min(t.elapsed().as_secs_f64() / reps as f64);
        }
    }
    best
}

fn report(what: &str, pairs: f64, runs: &[Run<'_>], times: &[f64]) {
    let base = times[0];
    let row: Vec<String> = runs
        .iter()
        .zip(times)
        .map(|((isa, _), t)| {
            format!(
                "{isa} {:.3} ms ({:.2e} pairs/s, ×{:.2})",
                t * 1e3,
                pairs / t,
                base / t
            )
        })
        .collect();
    println!("{what:28} {}", row.join("  "));
}

fn main() {
    let quick = std::env::var_os("FIBERRS_BENCH_QUICK").is_some();
    let isas = Isa::available();
    println!(
        "ratios: time of the portable path / time of each path, same run (ISAs here: {})",
        isas.iter().map(|i| i.name()).collect::<Vec<_>>().join(", ")
    );
    let mut st = 1u64;
    let sizes: &[usize] = if quick { &[500] } else { &[1000, 4000, 10_000] };
    for &n in sizes {
        let (p, r, f) = beads(n, (n as f64).cbrt() * 2.0, &mut st);
        let soa = BeadSoa::new(&p, &r, &f);
        let reps = (3e8 / (n * n) as f64).ceil() as usize;
        let mut outs: Vec<Vec<f64>> = isas.iter().map(|_| vec![0.0; 3 * n]).collect();
        let mut runs: Vec<Run<'_>> = isas
            .iter()
            .zip(outs.iter_mut())
            .map(|(&isa, out)| {
                let soa = &soa;
                let run: Box<dyn FnMut()> = Box::new(move || sym_matvec_soa_on(isa, soa, 1.0, out));
                (isa, run)
            })
            .collect();
        let times = best_times(if quick { 3 } else { 10 }, reps, &mut runs);
        report(&format!("free sym   N={n}"), (n * n) as f64, &runs, &times);
    }
    let rects: &[(usize, usize)] = if quick {
        &[(100, 75)]
    } else {
        &[(100, 75), (1500, 318), (318, 1500)]
    };
    for &(nt, ns) in rects {
        let (tp, tr, _) = beads(nt, 6.0, &mut st);
        let (sp, sr, sf) = beads(ns, 6.0, &mut st);
        let tgt = BeadSoa::new(&tp, &tr, &vec![0.0; 3 * nt]);
        let src = BeadSoa::new(&sp, &sr, &sf);
        let reps = (1e7 / (nt * ns) as f64).ceil() as usize;
        let mut outs: Vec<Vec<f64>> = isas.iter().map(|_| vec![0.0; 3 * nt]).collect();
        let mut runs: Vec<Run<'_>> = isas
            .iter()
            .zip(outs.iter_mut())
            .map(|(&isa, out)| {
                let (tgt, src) = (&tgt, &src);
                let run: Box<dyn FnMut()> =
                    Box::new(move || rect_matvec_soa_on(isa, tgt, src, 1.0, false, out));
                (isa, run)
            })
            .collect();
        let times = best_times(if quick { 3 } else { 10 }, reps, &mut runs);
        report(
            &format!("free rect  {nt}x{ns}"),
            (nt * ns) as f64,
            &runs,
            &times,
        );
    }
    let wall = Wall::new([0.0; 3], [0.0, 0.0, 1.0]).expect("a wall");
    let wall_sizes: &[usize] = if quick { &[300] } else { &[1000, 4000] };
    for &n in wall_sizes {
        let (p, r, f) = beads(n, (n as f64).sqrt() * 3.0, &mut st);
        let mobilities: Vec<Mobility> = isas
            .iter()
            .map(|&isa| Mobility::with_isa(1.0, Some(wall), isa).expect("a mobility"))
            .collect();
        let prepared = mobilities[0]
            .beads("positions", &p, &r, &f)
            .expect("beads above the wall");
        let reps = (1e8 / (n * n) as f64).ceil() as usize;
        let mut outs: Vec<Vec<f64>> = isas.iter().map(|_| vec![0.0; 3 * n]).collect();
        let mut runs: Vec<Run<'_>> = mobilities
            .iter()
            .zip(outs.iter_mut())
            .map(|(m, out)| {
                let prepared = &prepared;
                let run: Box<dyn FnMut()> = Box::new(move || m.sym_matvec(prepared, out));
                (m.isa(), run)
            })
            .collect();
        let times = best_times(if quick { 3 } else { 8 }, reps, &mut runs);
        report(&format!("wall sym   N={n}"), (n * n) as f64, &runs, &times);
    }
}
