//! Block-Jacobi preconditioner block size (`PRECONDITIONER_BLOCK_BEADS`) against the time of
//! one conjugate-gradient solve on Set I obstacles, as ratios to the smallest block measured
//! in the same run (moved from an ignored timing test of `tests/deep.rs`). No assertion.
//!
//! `cargo bench --bench preconditioner` (`FIBERRS_BENCH_QUICK=1`: 63 rings, three sizes).

use std::time::Instant;

use fiberrs::iterative::{block_partition, conjugate_gradient, BlockJacobi, CgSettings};
use fiberrs::mobility::Mobility;

#[path = "../tests/common/mod.rs"]
mod common;

/// Set I obstacle bead radius `a_O = 0.61 a`, `a = 1/150`.
const A_OBSTACLE: f64 = 0.61 / 150.0;

fn main() {
    let quick = std::env::var_os("FIBERRS_BENCH_QUICK").is_some();
    let mob = Mobility::new(1.0, None).expect("a mobility");
    let ring_counts: &[usize] = if quick { &[63] } else { &[63, 127] };
    let caps: &[usize] = if quick {
        &[50, 250, 750]
    } else {
        &[50, 150, 250, 500, 750, 1500]
    };
    for &n_rings in ring_counts {
        let r = 0.5 / 7.71;
        let obs = common::rings_obstacle(n_rings, 50, r, r, A_OBSTACLE);
        let rings: Vec<_> = (0..n_rings).map(|k| 50 * k..50 * k + 50).collect();
        let mut st = 1u64;
        let b: Vec<f64> = (0..obs.0.len())
            .map(|_| {
                st = st
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                2.0 * ((st >> 11) as f64 / (1u64 << 53) as f64) - 1.0
            })
            .collect();
        let mut base = None;
        for &cap in caps {
            let t0 = Instant::now();
            let blocks = block_partition(&rings, &vec![0; n_rings], cap);
            let pc = BlockJacobi::new(&mob, &obs.0, &obs.1, &blocks).expect("the blocks factorize");
            let t_factor = t0.elapsed().as_secs_f64();
            let mut beads = mob
                .beads("o", &obs.0, &obs.1, &vec![0.0; b.len()])
                .expect("obstacle beads");
            let mut x = vec![0.0; b.len()];
            let out = conjugate_gradient(
                "measure",
                &mob,
                &mut beads,
                &pc,
                &b,
                &mut x,
                CgSettings {
                    tolerance: 1e-10,
                    max_iterations: 5000,
                },
            )
            .expect("CG converges");
            let total = t0.elapsed().as_secs_f64();
            let base = *base.get_or_insert(total);
            println!(
                "rings {n_rings} N_O {} block {cap:5}: {:4} it, factor {t_factor:.2} s, total \
                 {total:.2} s (×{:.2} of block {})",
                obs.1.len(),
                out.iterations,
                total / base,
                caps[0]
            );
        }
    }
}
