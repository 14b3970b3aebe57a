//! Throughput of the vector kernels on every SIMD path this CPU runs, as ratios to the
//! portable path measured in the same run (the ISAs alternate batch by batch, so a change in
//! the machine's load affects all of them alike). No assertion: a measurement.
//!
//! `cargo bench --bench kernels` (`FIBERRS_BENCH_QUICK=1` for one small size of each,
//! `FIBERRS_BENCH_N=4000,8000` for other sizes; `RAYON_NUM_THREADS` sets the threads). Pairs per CPU second (all threads) are printed beside
//! the wall-clock rates: on a shared machine they show the kernels' own speed.

use std::time::Instant;

use fiberrs::mobility::Mobility;
use fiberrs::rpy::{fill_block_on, rect_matvec_soa_on, sym_matvec_soa_on, BeadSoa};
use fiberrs::simd::Isa;
use fiberrs::wall::{rpb_block, wall_correction, Wall};
use nalgebra::Vector3;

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

/// CPU seconds used so far by this process, all threads (`utime + stime` of
/// `/proc/self/stat`, in ticks of 1/100 s, Linux's `USER_HZ`), if readable.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |k: usize| fields.get(k)?.parse::<f64>().ok();
    Some((ticks(11)? + ticks(12)?) / 100.0)
}

/// Seconds per call of one product: the best wall time and the best CPU time (all threads),
/// over the batches.
#[derive(Clone, Copy)]
struct Timing {
    wall: f64,
    cpu: f64,
}

/// The best mean wall and CPU times per call of each `(isa, run)` over `batches` rounds, the
/// ISAs alternating within each round; each batch repeats its run for at least `min_batch`
/// seconds (CPU time is counted in 10 ms ticks). On a loaded machine the CPU time shows what
/// the kernels cost when they run, the wall time what a user waits.
fn best_times(batches: usize, min_batch: f64, runs: &mut [Run<'_>]) -> Vec<Timing> {
    let reps: Vec<usize> = runs
        .iter_mut()
        .map(|(_, run)| {
            let t = Instant::now();
            run();
            (min_batch / t.elapsed().as_secs_f64().max(1e-9)).ceil() as usize
        })
        .collect();
    let mut best = vec![
        Timing {
            wall: f64::INFINITY,
            cpu: f64::INFINITY,
        };
        runs.len()
    ];
    for _ in 0..batches {
        for (k, (_, run)) in runs.iter_mut().enumerate() {
            let c = cpu_seconds();
            let t = Instant::now();
            for _ in 0..reps[k] {
                run();
            }
            let n = reps[k] as f64;
            best[k].wall = best[k].wall.min(t.elapsed().as_secs_f64() / n);
            let cpu = c.zip(cpu_seconds()).map_or(f64::NAN, |(a, b)| (b - a) / n);
            best[k].cpu = best[k].cpu.min(cpu);
        }
    }
    best
}

/// Prints, per ISA, one product's wall time per call, pairs/s (`pairs` ordered pairs per
/// call), pairs per CPU second, GFLOP per CPU second (`evaluated` pair evaluations per call
/// times [`flops`]) and the wall-time ratio to the portable path.
fn report(what: &str, pairs: f64, evaluated: f64, runs: &[Run<'_>], times: &[Timing]) {
    let base = times[0].wall;
    let fl = flops(what);
    let row: Vec<String> = runs
        .iter()
        .zip(times)
        .map(|((isa, _), t)| {
            let gflops = if fl.is_nan() {
                String::new()
            } else {
                format!(", {:.1} GFLOP/s", evaluated * fl / t.cpu / 1e9)
            };
            format!(
                "{isa} {:.3} ms {:.2e} pairs/s (CPU: {:.2e} pairs/s{gflops}) ×{:.2}",
                t.wall * 1e3,
                pairs / t.wall,
                pairs / t.cpu,
                base / t.wall
            )
        })
        .collect();
    println!("{what:24} {}", row.join(" | "));
}

/// Flops per pair evaluation of the hand-written kernels, counted from their source (FMA = 2
/// flops; a compare, a mask, a negation, a square root and a division 1 each; AVX2's `1/√` is a
/// square root and a division, AVX-512's refined estimate 11 flops, not counted beyond those
/// 2): free symmetric 59 (separation 3, radii sums 2, `r²` 5, near test 2, `1/√` 2,
/// coefficients 9, the two velocities 18 each), free rectangular 41; the fused wall pass,
/// symmetric 179 (image term: separation and `1/√` 11, coefficients 64, `T G` 24, `P Tᵀ F`
/// 25; free term 55, its tangential separation shared), rectangular 136.
const FLOPS: [(&str, f64); 4] = [
    ("free sym", 59.0),
    ("free rect", 41.0),
    ("wall sym", 179.0),
    ("wall rect", 136.0),
];

/// Flops per evaluated pair of product `what` (see [`FLOPS`]).
fn flops(what: &str) -> f64 {
    FLOPS
        .iter()
        .find(|(k, _)| what.starts_with(k))
        .map_or(f64::NAN, |&(_, f)| f)
}

fn main() {
    let quick = std::env::var_os("FIBERRS_BENCH_QUICK").is_some();
    let isas = Isa::available();
    let threads = rayon::current_num_threads();
    println!(
        "ratios: time of the portable path / time of each path, same run (ISAs here: {}; {threads} threads)",
        isas.iter().map(|i| i.name()).collect::<Vec<_>>().join(", ")
    );
    println!(
        "pairs/s: ordered pairs (N² for a symmetric product, each unordered pair evaluated once;          N_T N_S for a rectangular one); GFLOP/s from the flops per evaluated pair of FLOPS"
    );
    let mut st = 1u64;
    // FIBERRS_BENCH_N=4000,8000 replaces the sizes.
    let sizes: Vec<usize> = match std::env::var("FIBERRS_BENCH_N") {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) if quick => vec![500],
        Err(_) => vec![1000, 10_000, 20_000],
    };
    let wall = Wall::new([0.0; 3], [0.0, 0.0, 1.0]).expect("a wall");
    for &n in &sizes {
        // Free space: a cube at number density 1/8 (about 2 near pairs per bead).
        let (p, r, f) = beads(n, (n as f64).cbrt() * 2.0, &mut st);
        let soa = BeadSoa::new(&p, &r, &f);
        let min_batch = if quick { 0.05 } else { 0.5 };
        let batches = if quick { 3 } else { 4 };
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
        let free = best_times(batches, min_batch, &mut runs);
        report(
            &format!("free sym   N={n}"),
            (n * n) as f64,
            (n * n) as f64 / 2.0,
            &runs,
            &free,
        );
        drop(runs);
        // Rectangular: the first half (targets) against the second half (sources).
        let h = n / 2;
        let tgt = BeadSoa::new(&p[..3 * h], &r[..h], &vec![0.0; 3 * h]);
        let src = BeadSoa::new(&p[3 * h..], &r[h..], &f[3 * h..]);
        let pairs = (h * (n - h)) as f64;
        let mut runs: Vec<Run<'_>> = isas
            .iter()
            .zip(outs.iter_mut())
            .map(|(&isa, out)| {
                let (tgt, src) = (&tgt, &src);
                let run: Box<dyn FnMut()> = Box::new(move || {
                    rect_matvec_soa_on(isa, tgt, src, 1.0, false, &mut out[..3 * h])
                });
                (isa, run)
            })
            .collect();
        let rect = best_times(batches, min_batch, &mut runs);
        report(
            &format!("free rect  {h}x{}", n - h),
            pairs,
            pairs,
            &runs,
            &rect,
        );
        drop(runs);
        // The dense block of the first half (targets) against the second half, 3×3 per pair,
        // below 2×10⁴ beads (the block of 10⁴ × 10⁴ beads is 7 GB).
        if n <= 4000 {
            let ld = 3 * h;
            let mut blocks: Vec<Vec<f64>> =
                isas.iter().map(|_| vec![0.0; ld * 3 * (n - h)]).collect();
            let mut runs: Vec<Run<'_>> = isas
                .iter()
                .zip(blocks.iter_mut())
                .map(|(&isa, out)| {
                    let (tp, tr, sp, sr) = (&p[..3 * h], &r[..h], &p[3 * h..], &r[h..]);
                    let run: Box<dyn FnMut()> =
                        Box::new(move || fill_block_on(isa, tp, tr, 3, sp, sr, 3, 1.0, out, ld));
                    (isa, run)
                })
                .collect();
            let fill = best_times(batches, min_batch, &mut runs);
            report(
                &format!("dense fill {h}x{}", n - h),
                pairs,
                pairs,
                &runs,
                &fill,
            );
        }
        // Above a wall: the same beads lifted to z ≥ 2 (a tenth of them then moved below their
        // radius), through the mobility (fused on the vector paths).
        let mut pw = p.clone();
        for i in 0..n {
            if i % 10 == 3 {
                pw[3 * i + 2] = 0.5 * r[i];
            }
        }
        let mobilities: Vec<Mobility> = isas
            .iter()
            .map(|&isa| Mobility::with_isa(1.0, Some(wall), isa).expect("a mobility"))
            .collect();
        let prepared = mobilities[0]
            .beads("positions", &pw, &r, &f)
            .expect("beads above the wall");
        let targets = mobilities[0]
            .beads("targets", &pw[..3 * h], &r[..h], &vec![0.0; 3 * h])
            .expect("beads above the wall");
        let sources = mobilities[0]
            .beads("sources", &pw[3 * h..], &r[h..], &f[3 * h..])
            .expect("beads above the wall");
        let mut runs: Vec<Run<'_>> = mobilities
            .iter()
            .zip(outs.iter_mut())
            .map(|(m, out)| {
                let prepared = &prepared;
                let run: Box<dyn FnMut()> = Box::new(move || m.sym_matvec(prepared, out));
                (m.isa(), run)
            })
            .collect();
        let wall_sym = best_times(batches, min_batch, &mut runs);
        report(
            &format!("wall sym   N={n}"),
            (n * n) as f64,
            (n * n) as f64 / 2.0,
            &runs,
            &wall_sym,
        );
        drop(runs);
        let mut runs: Vec<Run<'_>> = mobilities
            .iter()
            .zip(outs.iter_mut())
            .map(|(m, out)| {
                let (t, s) = (&targets, &sources);
                let run: Box<dyn FnMut()> =
                    Box::new(move || m.rect_matvec(t, s, &mut out[..3 * h]));
                (m.isa(), run)
            })
            .collect();
        let wall_rect = best_times(batches, min_batch, &mut runs);
        report(
            &format!("wall rect  {h}x{}", n - h),
            pairs,
            pairs,
            &runs,
            &wall_rect,
        );
        // The wall's dense 3×3 blocks (scalar on every path): one evaluation of free and image
        // terms (`rpb_block`) against the free block plus the term-by-term transcription of
        // SPEC §11.2 (`rpy_block` + `wall_correction`), the first half against the second.
        if n <= 4000 {
            let nv = Vector3::new(0.0, 0.0, 1.0);
            let lifted: Vec<[f64; 3]> = (0..n)
                .map(|i| [pw[3 * i], pw[3 * i + 1], pw[3 * i + 2].max(r[i])])
                .collect();
            let sum_blocks = |fused: bool| {
                let mut acc = 0.0;
                for j in h..n {
                    for i in 0..h {
                        let (si, sj) = (Vector3::from(lifted[i]), Vector3::from(lifted[j]));
                        let (hi, hj) = (si.z, sj.z);
                        let m = if fused {
                            rpb_block(&(si - sj), hi, hj, r[i], r[j], &nv, false, 1.0)
                        } else {
                            fiberrs::rpy::rpy_block(&lifted[i], &lifted[j], r[i], r[j], 1.0)
                                + wall_correction(&(si - sj), hi, hj, r[i], r[j], &nv, 1.0)
                        };
                        acc += m.trace();
                    }
                }
                std::hint::black_box(acc);
            };
            let mut runs: Vec<Run<'_>> = vec![
                (Isa::Portable, Box::new(|| sum_blocks(false))),
                (Isa::Portable, Box::new(|| sum_blocks(true))),
            ];
            let t = best_times(batches, min_batch, &mut runs);
            println!(
                "{:24} two evaluations {:.3} ms, one (rpb_block) {:.3} ms: ×{:.2} ({:.2e} blocks/s)",
                format!("wall blocks {h}x{}", n - h),
                t[0].wall * 1e3,
                t[1].wall * 1e3,
                t[0].wall / t[1].wall,
                pairs / t[1].wall
            );
        }
        let ratios = |what: &str, wall: &[Timing], free: &[Timing]| {
            let row: Vec<String> = isas
                .iter()
                .zip(wall.iter().zip(free))
                .map(|(isa, (w, f))| {
                    format!("{isa} {:.2} (CPU {:.2})", w.wall / f.wall, w.cpu / f.cpu)
                })
                .collect();
            println!("{what:24} {}", row.join(" | "));
        };
        ratios(&format!("wall/free sym  N={n}"), &wall_sym, &free);
        ratios(&format!("wall/free rect N={n}"), &wall_rect, &rect);
    }
}
