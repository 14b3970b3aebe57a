//! Helpers shared by the integration tests (each test crate uses a part of them).
#![allow(dead_code)]

use fiberrs::system::System;
use nalgebra::DMatrix;

/// The total force on the fiber beads at `positions`: stretching, bending, repulsion and
/// gravity of the force breakdown.
pub fn total_force(sys: &System, positions: &[f64]) -> Vec<f64> {
    let b = sys.force_breakdown(positions).expect("force breakdown");
    (0..positions.len())
        .map(|i| b.stretching[i] + b.bending[i] + b.repulsion[i] + b.gravity[i])
        .collect()
}

/// Largest `|v_i|`.
pub fn max_abs(v: &[f64]) -> f64 {
    v.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

/// The dense `M_eff` of `sys` at `positions` is what its velocities apply: `U = M_eff F` row
/// by row within `1e-11` of the largest velocity, with `F` the total force; and `M_eff` is
/// symmetric (to `1e-14` of its largest entry) and positive definite (Cholesky succeeds).
pub fn assert_velocities_are_meff_times_force(sys: &System, positions: &[f64]) {
    let meff = sys.effective_mobility(positions).expect("M_eff");
    let f = total_force(sys, positions);
    let u = sys.velocities(positions).expect("velocities");
    let scale = max_abs(&u);
    let n = positions.len();
    for r in 0..n {
        let exact: f64 = (0..n).map(|c| meff[(r, c)] * f[c]).sum();
        assert!((exact - u[r]).abs() < 1e-11 * scale, "row {r}");
    }
    let m = DMatrix::from_fn(n, n, |r, c| meff[(r, c)]);
    assert!((&m - m.transpose()).abs().max() < 1e-14 * m.abs().max());
    assert!(m.cholesky().is_some());
}

/// A Set I-like obstacle (SPEC §5.2–5.3): `n_rings` rings of `per_ring` beads of radius `a_o`
/// on an ellipse of semi-axes `(rx, ry)` (bead centres), rings at `z_m = √3 a_o m`,
/// `m = −(n−1)/2 …`, odd `|m|` rotated by half a bead; the beads per ring.
pub fn rings_obstacle(
    n_rings: usize,
    per_ring: usize,
    rx: f64,
    ry: f64,
    a_o: f64,
) -> (Vec<f64>, Vec<f64>, Vec<usize>) {
    let mut pos = Vec::new();
    for r in 0..n_rings {
        let m = r as f64 - (n_rings as f64 - 1.0) / 2.0;
        let delta = if (m.abs() as usize) % 2 == 1 {
            0.5
        } else {
            0.0
        };
        for k in 0..per_ring {
            let t = 2.0 * std::f64::consts::PI * (k as f64 + delta) / per_ring as f64;
            pos.extend([rx * t.sin(), ry * t.cos(), 3f64.sqrt() * a_o * m]);
        }
    }
    (pos, vec![a_o; n_rings * per_ring], vec![per_ring; n_rings])
}
