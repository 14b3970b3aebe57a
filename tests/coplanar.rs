//! The exact in-plane reduction of the obstacle correction for one slice (SPEC §4.2, module
//! `coplanar`): the same velocities and effective mobility as the 3D products, in every RPY
//! regime, at any length scale, for any number of threads; and off where it does not apply.

mod common;

use std::f64::consts::PI;

use fiberrs::constraint::{ObstacleConstraint, ObstacleOptions, ObstacleSolver};
use fiberrs::coplanar::{self, PlanarWork, PlaneBeads};
use fiberrs::elastic::FiberElasticity;
use fiberrs::mobility::Mobility;
use fiberrs::rpy::rpy_matvec;
use fiberrs::system::{FiberSpec, System, SystemConfig};
use fiberrs::wall::Wall;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// `n` beads of radius `a` on a circle of radius `radius` in the plane `z = z`.
fn ring(n: usize, radius: f64, z: f64) -> Vec<f64> {
    (0..n)
        .flat_map(|k| {
            let t = 2.0 * PI * k as f64 / n as f64;
            [radius * t.cos(), radius * t.sin(), z]
        })
        .collect()
}

/// Fiber beads in the plane `z = 0` around the ring of radius `radius`, some of them overlapping
/// obstacle beads (regimes II and III of the RPY blocks, and a bead at an obstacle bead's
/// centre), with radii from `a/3` to `2a`; in-plane forces.
fn fiber_near_ring(
    nf: usize,
    radius: f64,
    a: f64,
    rng: &mut SmallRng,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut pos = Vec::new();
    for i in 0..nf {
        let t = rng.random_range(0.0..2.0 * PI);
        let r = match i % 4 {
            0 => radius + rng.random_range(-0.5 * a..0.5 * a),
            _ => radius + rng.random_range(a..10.0 * a),
        };
        pos.extend([r * t.cos(), r * t.sin(), 0.0]);
    }
    // One bead exactly at an obstacle bead's centre (r = 0 with unequal radii: regime III).
    pos[0] = radius;
    pos[1] = 0.0;
    let radii: Vec<f64> = (0..nf)
        .map(|_| rng.random_range(a / 3.0..2.0 * a))
        .collect();
    let forces: Vec<f64> = (0..nf)
        .flat_map(|_| {
            [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                0.0,
            ]
        })
        .collect();
    (pos, radii, forces)
}

/// A single slice of `no` touching beads of radius `a_o` at `z = 0` in a fluid of viscosity
/// `eta`, with the in-plane reduction on; its mobility and ring radius.
fn slice(no: usize, a_o: f64, eta: f64) -> (ObstacleConstraint, Mobility, f64) {
    let radius = no as f64 * 2.0 * a_o / (2.0 * PI);
    let mobility = Mobility::new(eta, None).unwrap();
    let mut obs =
        ObstacleConstraint::new(&ring(no, radius, 0.0), &vec![a_o; no], mobility.clone()).unwrap();
    assert!(obs.enable_planar().unwrap(), "a single slice at z = 0");
    (obs, mobility, radius)
}

/// `u −= M_FO (M_OO⁻¹ M_OF F − λ∞)` by the 3D products.
fn correction_3d(
    obs: &ObstacleConstraint,
    mobility: &Mobility,
    pos: &[f64],
    radii: &[f64],
    forces: &[f64],
    lambda: Option<&[f64]>,
) -> Vec<f64> {
    let fiber = mobility.beads("fiber", pos, radii, forces).unwrap();
    let mut u = vec![0.0; pos.len()];
    let (mut work, mut ow, mut fw) = (Vec::new(), Default::default(), Vec::new());
    obs.subtract_correction(&fiber, &mut u, &mut work, &mut ow, &mut fw, lambda)
        .unwrap();
    u
}

/// The same by the in-plane reduction.
fn correction_planar(
    obs: &ObstacleConstraint,
    pos: &[f64],
    radii: &[f64],
    forces: &[f64],
    lambda: Option<&[f64]>,
) -> Vec<f64> {
    assert!(obs.planar_applies(pos));
    let mut u = vec![0.0; pos.len()];
    let mut work = PlanarWork::default();
    work.fiber.set(pos, radii);
    obs.subtract_correction_planar(forces, &mut u, &mut work, lambda);
    u
}

use common::max_abs;

/// Largest in-plane difference relative to the largest in-plane entry, and the largest `z`
/// entry of the in-plane result (which must stay untouched, 0).
fn compare(u3: &[f64], u2: &[f64]) -> (f64, f64) {
    let scale = max_abs(u3);
    let mut diff: f64 = 0.0;
    let mut z: f64 = 0.0;
    for (p, q) in u3.chunks_exact(3).zip(u2.chunks_exact(3)) {
        diff = diff.max((p[0] - q[0]).abs()).max((p[1] - q[1]).abs());
        z = z.max(q[2].abs());
    }
    (diff / scale, z)
}

#[test]
fn in_plane_correction_equals_the_3d_products_in_every_regime() {
    let mut rng = SmallRng::seed_from_u64(11);
    // 101 obstacle beads (tiles of 64 and 37: remainders of the four- and eight-wide loops),
    // 13 fiber beads.
    for &(no, nf) in &[(101usize, 13usize), (100, 64), (7, 3)] {
        let a_o = 0.0314;
        let (obs, mobility, radius) = slice(no, a_o, 1.3);
        let (pos, radii, forces) = fiber_near_ring(nf, radius, a_o, &mut rng);
        let u3 = correction_3d(&obs, &mobility, &pos, &radii, &forces, None);
        let u2 = correction_planar(&obs, &pos, &radii, &forces, None);
        let (diff, z) = compare(&u3, &u2);
        // Both are the same sums in a different order: rounding, amplified by M_OO⁻¹'s
        // condition (about 1e3 for touching beads).
        assert!(
            diff < 1e-12,
            "N_O {no}, N_F {nf}: relative difference {diff:e}"
        );
        assert_eq!(z, 0.0, "z components must be left alone");
        // With the multipliers of an ambient flow (their z components do not reach the plane).
        let lambda: Vec<f64> = (0..3 * no).map(|_| rng.random_range(-1.0..1.0)).collect();
        let u3 = correction_3d(&obs, &mobility, &pos, &radii, &forces, Some(&lambda));
        let u2 = correction_planar(&obs, &pos, &radii, &forces, Some(&lambda));
        let (diff, _) = compare(&u3, &u2);
        assert!(
            diff < 1e-12,
            "with λ∞, N_O {no}: relative difference {diff:e}"
        );
    }
}

#[test]
fn in_plane_correction_holds_at_any_length_scale() {
    // r² far below and far above single precision's normal range, and (1e±80) beyond the
    // range where the AVX2 fiber–obstacle kernel inverts two pairs' r² with one division (it
    // takes one division each there; checked: forcing the paired inversion fails here).
    let mut rng = SmallRng::seed_from_u64(12);
    for &scale in &[1e-80, 1e-20, 1.0, 1e20, 1e80] {
        let (no, nf) = (50, 9);
        let a_o = 0.05 * scale;
        let (obs, mobility, radius) = slice(no, a_o, 1.0);
        let (pos, radii, forces) = fiber_near_ring(nf, radius, a_o, &mut rng);
        let u3 = correction_3d(&obs, &mobility, &pos, &radii, &forces, None);
        let u2 = correction_planar(&obs, &pos, &radii, &forces, None);
        assert!(u2.iter().all(|v| v.is_finite()));
        let (diff, _) = compare(&u3, &u2);
        assert!(
            diff < 1e-12,
            "length scale {scale:e}: relative difference {diff:e}"
        );
    }
}

#[test]
fn in_plane_correction_does_not_depend_on_the_number_of_threads() {
    // 1,000 × 250 pairs: above the parallel threshold.
    let mut rng = SmallRng::seed_from_u64(13);
    let (no, nf) = (1000, 250);
    let a_o = 0.01;
    let (obs, _, radius) = slice(no, a_o, 1.0);
    let (pos, radii, forces) = fiber_near_ring(nf, radius, a_o, &mut rng);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| correction_planar(&obs, &pos, &radii, &forces, None))
    };
    let (u1, u3) = (run(1), run(3));
    assert!(u1.iter().zip(&u3).all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn in_plane_reduction_is_off_where_it_does_not_apply() {
    let (no, a_o) = (40, 0.03);
    let radius = no as f64 * 2.0 * a_o / (2.0 * PI);
    let free = Mobility::new(1.0, None).unwrap();
    // Rings off the plane (a deep obstacle).
    let mut deep = ring(no, radius, 0.0);
    deep.extend(ring(no, radius, 2.0 * a_o));
    let mut obs = ObstacleConstraint::new(&deep, &vec![a_o; 2 * no], free.clone()).unwrap();
    assert!(!obs.enable_planar().unwrap());
    // Above a wall.
    let wall = Wall::new([0.0, -radius - 1.0, 0.0], [0.0, 1.0, 0.0]).unwrap();
    let walled = Mobility::new(1.0, Some(wall)).unwrap();
    let opos = ring(no, radius, 0.0);
    let mut obs = ObstacleConstraint::new(&opos, &vec![a_o; no], walled).unwrap();
    assert!(!obs.enable_planar().unwrap());
    // The iterative solver.
    let options = ObstacleOptions {
        solver: ObstacleSolver::Iterative,
        ..ObstacleOptions::default()
    };
    let mut obs =
        ObstacleConstraint::with_options(&opos, &vec![a_o; no], free.clone(), &options).unwrap();
    assert!(!obs.enable_planar().unwrap());
    // On, but not for fiber beads out of the plane.
    let mut obs = ObstacleConstraint::new(&opos, &vec![a_o; no], free).unwrap();
    assert!(obs.enable_planar().unwrap());
    assert!(obs.planar_applies(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]));
    assert!(!obs.planar_applies(&[0.0, 0.0, 0.0, 1.0, 0.0, 1e-9]));
}

/// A fiber of 24 beads bent over a single slice of 60 beads, in a planar or a 3D system.
fn slice_system(planar: bool) -> (System, Vec<f64>) {
    let nf = 24;
    let a = 1.0 / (2.0 * nf as f64);
    let a_o = 0.9 * a;
    let radius = 60.0 * 2.0 * a_o / (2.0 * PI);
    let b = 1.0 / 150.0;
    let cfg = SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: nf,
            elasticity: FiberElasticity {
                radius: a,
                bending_modulus: b,
                stretching_modulus: 4.0 * b / (a * a),
            },
            bead_force: [0.0, -1.0 / nf as f64, 0.0],
        }],
        obstacle_positions: ring(60, radius, 0.0),
        obstacle_radii: vec![a_o; 60],
        planar,
        mobility_reuse_distance: 0.0,
        ..SystemConfig::default()
    };
    let sys = System::new(cfg).unwrap();
    // Resting on the top of the obstacle, within the repulsion cutoff of several beads.
    let pos: Vec<f64> = (0..nf)
        .flat_map(|i| {
            let s = (i as f64 - (nf as f64 - 1.0) / 2.0) * 2.0 * a * 0.99;
            [s, radius + a_o + 0.75 * a - 0.8 * s * s, 0.0]
        })
        .collect();
    (sys, pos)
}

#[test]
fn planar_system_on_a_slice_matches_the_3d_system() {
    let (sys3, pos) = slice_system(false);
    let (sys2, _) = slice_system(true);
    assert!(sys2.contact_report(&pos).unwrap().n_pairs > 0);
    let u3 = sys3.velocities(&pos).unwrap();
    let y2 = sys2.state_from_positions(&pos).unwrap();
    let mut u2 = vec![0.0; y2.len()];
    sys2.rhs(&y2, &mut u2).unwrap();
    let scale = max_abs(&u3);
    for i in 0..pos.len() / 3 {
        assert!((u3[3 * i] - u2[2 * i]).abs() < 1e-12 * scale);
        assert!((u3[3 * i + 1] - u2[2 * i + 1]).abs() < 1e-12 * scale);
    }
    // The Jacobian M_eff K: the planar one is the xy block of the 3D one.
    let j3 = sys3.jacobian(&pos).unwrap();
    let j2 = sys2.jacobian(&y2).unwrap();
    let (n3, n2) = (pos.len(), y2.len());
    let js = max_abs(&j3);
    for r in 0..n2 {
        for c in 0..n2 {
            let (r3, c3) = (3 * (r / 2) + r % 2, 3 * (c / 2) + c % 2);
            assert!((j2[r * n2 + c] - j3[r3 * n3 + c3]).abs() < 1e-11 * js);
        }
    }
    // The dense effective mobility over the state (2 components) against the 3D one.
    let m3 = sys3.effective_mobility(&pos).unwrap();
    let m2 = sys2.effective_mobility(&pos).unwrap();
    let ms = (0..n3).map(|k| m3[(k, k)].abs()).fold(0.0, f64::max);
    for r in 0..n2 {
        for c in 0..n2 {
            let (r3, c3) = (3 * (r / 2) + r % 2, 3 * (c / 2) + c % 2);
            assert!((m2[(r, c)] - m3[(r3, c3)]).abs() < 1e-12 * ms);
        }
    }
}

#[test]
fn in_plane_symmetric_product_equals_the_3d_one_in_every_regime() {
    let mut rng = SmallRng::seed_from_u64(14);
    for &scale in &[1e-20, 1.0, 1e20] {
        for &n in &[1usize, 2, 5, 37, 64] {
            let a = 0.05 * scale;
            // A chain of touching or overlapping beads (regime II), some far ones (regime I),
            // radii from a/3 to 2a (regime III where a small bead sits inside a large one),
            // and two beads at the same centre.
            let mut pos = Vec::new();
            for i in 0..n {
                let jitter = rng.random_range(-0.3..0.3) * a;
                let far = if i % 7 == 3 { 10.0 * a } else { 0.0 };
                pos.extend([
                    1.9 * a * i as f64 + jitter + far,
                    rng.random_range(-a..a),
                    0.0,
                ]);
            }
            if n > 2 {
                pos[3] = pos[0];
                pos[4] = pos[1];
            }
            let radii: Vec<f64> = (0..n).map(|_| rng.random_range(a / 3.0..2.0 * a)).collect();
            let forces: Vec<f64> = (0..n)
                .flat_map(|_| {
                    [
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        0.0,
                    ]
                })
                .collect();
            let u3 = rpy_matvec(&pos, &radii, &forces, 0.7).unwrap();
            let mut u2 = vec![f64::NAN; 3 * n];
            let mut work = PlanarWork::default();
            work.fiber = PlaneBeads::new(&pos, &radii);
            coplanar::sym_matvec(&mut work, &forces, 0.7, &mut u2);
            let (diff, z) = compare(&u3, &u2);
            assert!(
                diff < 1e-13,
                "n {n}, scale {scale:e}: relative difference {diff:e}"
            );
            assert_eq!(z, 0.0);
        }
    }
}

#[test]
fn in_plane_dense_blocks_equal_the_3d_blocks_in_every_regime() {
    // The blocks of the Jacobian's effective mobility: obstacle × fiber (101 obstacle beads,
    // tiles of 64 and 37) and fiber × fiber (a bead paired with itself at r = 0: the self
    // mobility), against the 3D blocks' xy components. The fiber beads overlap obstacle beads
    // and each other (regimes II and III).
    let mut rng = SmallRng::seed_from_u64(15);
    let a_o = 0.0314;
    let (obs, _, radius) = slice(101, a_o, 1.3);
    let (opos, orad) = (obs.positions().to_vec(), obs.radii().to_vec());
    let (fpos, frad, _) = fiber_near_ring(13, radius, a_o, &mut rng);
    let visc = 0.7;
    for (tpos, trad) in [(&opos, &orad), (&fpos, &frad)] {
        let (nt, nf) = (trad.len(), frad.len());
        let mut work = PlanarWork::default();
        work.fiber.set(&fpos, &frad);
        let mut planar = vec![f64::NAN; 2 * nt * 2 * nf];
        coplanar::fill_block(
            &PlaneBeads::new(tpos, trad),
            visc,
            &mut work,
            &mut planar,
            2 * nt,
        );
        let mut full = vec![0.0; 3 * nt * 3 * nf];
        fiberrs::rpy::fill_block(tpos, trad, 3, &fpos, &frad, 3, visc, &mut full, 3 * nt);
        let scale = max_abs(&full);
        for i in 0..nf {
            for j in 0..nt {
                for (a, b) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let p = planar[(2 * i + b) * 2 * nt + 2 * j + a];
                    let q = full[(3 * i + b) * 3 * nt + 3 * j + a];
                    assert!(
                        (p - q).abs() <= 1e-14 * scale,
                        "targets {nt}, pair ({j}, {i}), entry ({a}, {b}): {p:e} against {q:e}"
                    );
                }
            }
        }
    }
}
