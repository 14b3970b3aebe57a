//! Forces, force Jacobians, obstacle constraint and the assembled system (SPEC §2–§4, §8.1–§8.2).

mod common;

use std::f64::consts::PI;

use fiberrs::constraint::ObstacleConstraint;
use fiberrs::contact::Repulsion;
use fiberrs::elastic::{
    add_bending_force, add_elastic_jacobian, add_stretching_force, bending_energy,
    stretching_energy, BlockJacobian, FiberElasticity,
};
use fiberrs::mobility::Mobility;
use fiberrs::rpy::{rpy_coefficients, rpy_matrix};
use fiberrs::system::{ContactOptions, FiberSpec, System, SystemConfig};
use nalgebra::{DMatrix, DVector, Vector3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn elasticity() -> FiberElasticity {
    FiberElasticity {
        radius: 0.05,
        bending_modulus: 0.7,
        stretching_modulus: 4.0 * 0.7 / 0.0025,
    }
}

/// A wiggly 3D chain near rest length.
fn wiggly_chain(n: usize, rng: &mut SmallRng) -> Vec<f64> {
    let mut p = vec![0.0; 3 * n];
    for i in 1..n {
        let dir = Vector3::new(
            1.0,
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
        )
        .normalize();
        let l = 0.1 * rng.random_range(0.9..1.1);
        for c in 0..3 {
            p[3 * i + c] = p[3 * (i - 1) + c] + l * dir[c];
        }
    }
    p
}

fn elastic_energy(p: &[f64], e: &FiberElasticity) -> f64 {
    stretching_energy(p, e) + bending_energy(p, e)
}

fn elastic_force(p: &[f64], e: &FiberElasticity) -> Vec<f64> {
    let mut f = vec![0.0; p.len()];
    add_stretching_force(p, e, &mut f);
    add_bending_force(p, e, &mut f);
    f
}

#[test]
fn elastic_forces_are_minus_energy_gradient() {
    let mut rng = SmallRng::seed_from_u64(1);
    let e = elasticity();
    let p = wiggly_chain(9, &mut rng);
    let f = elastic_force(&p, &e);
    let h = 1e-6;
    let scale = f.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for k in 0..p.len() {
        let mut pp = p.clone();
        pp[k] += h;
        let mut pm = p.clone();
        pm[k] -= h;
        let fd = -(elastic_energy(&pp, &e) - elastic_energy(&pm, &e)) / (2.0 * h);
        assert!(
            (fd - f[k]).abs() < 1e-6 * scale,
            "component {k}: {fd} vs {}",
            f[k]
        );
    }
}

#[test]
fn elastic_forces_sum_and_torque_vanish_and_rest_state_is_free() {
    let mut rng = SmallRng::seed_from_u64(2);
    let e = elasticity();
    let p = wiggly_chain(15, &mut rng);
    let f = elastic_force(&p, &e);
    let scale = f.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut sum = Vector3::zeros();
    let mut torque = Vector3::zeros();
    for i in 0..15 {
        let r = Vector3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
        let fi = Vector3::new(f[3 * i], f[3 * i + 1], f[3 * i + 2]);
        sum += fi;
        torque += r.cross(&fi);
    }
    assert!(sum.norm() < 1e-12 * scale, "net force {sum}");
    assert!(torque.norm() < 1e-12 * scale, "net torque {torque}");
    let straight: Vec<f64> = (0..10).flat_map(|i| [0.1 * i as f64, 0.0, 0.0]).collect();
    assert!(elastic_force(&straight, &e).iter().all(|v| v.abs() < 1e-9));
}

#[test]
fn elastic_jacobian_matches_finite_differences_and_is_symmetric() {
    let mut rng = SmallRng::seed_from_u64(3);
    let e = elasticity();
    let n = 8;
    let p = wiggly_chain(n, &mut rng);
    let mut jac = BlockJacobian::new(n);
    add_elastic_jacobian(&p, &e, 0, &mut jac);
    let k = jac.to_dense();
    let dim = 3 * n;
    let h = 1e-6;
    let scale = k.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for c in 0..dim {
        let mut pp = p.clone();
        pp[c] += h;
        let mut pm = p.clone();
        pm[c] -= h;
        let fp = elastic_force(&pp, &e);
        let fm = elastic_force(&pm, &e);
        for r in 0..dim {
            let fd = (fp[r] - fm[r]) / (2.0 * h);
            assert!(
                (fd - k[r * dim + c]).abs() < 1e-6 * scale,
                "K[{r},{c}] = {} vs FD {fd}",
                k[r * dim + c]
            );
            assert!((k[r * dim + c] - k[c * dim + r]).abs() < 1e-9 * scale);
        }
    }
}

#[test]
fn repulsion_law_values_gradient_and_jacobian() {
    let rep = Repulsion {
        strength: 4.0,
        cutoff_factor: 1.1,
    };
    let (ai, aj) = (0.3, 0.5);
    let sigma = ai + aj;
    let at_contact = rep.force(&Vector3::new(sigma, 0.0, 0.0), ai, aj);
    assert!((at_contact.norm() - 4.0).abs() < 1e-12);
    assert_eq!(
        rep.force(&Vector3::new(1.1 * sigma, 0.0, 0.0), ai, aj)
            .norm(),
        0.0
    );
    assert_eq!(
        rep.force(&Vector3::new(2.0 * sigma, 0.0, 0.0), ai, aj)
            .norm(),
        0.0
    );
    // Peak at r = R_c/3, about 252 F_R.
    let peak = rep
        .force(&Vector3::new(1.1 * sigma / 3.0, 0.0, 0.0), ai, aj)
        .norm()
        / 4.0;
    assert!((peak - 252.0).abs() < 1.0, "peak {peak}");
    let d = Vector3::new(0.5, 0.3, -0.2) * 1.2; // |d| = 0.74 σ-units: inside the cutoff
    let h = 1e-7;
    let f = rep.force(&d, ai, aj);
    let jac = rep.jacobian(&d, ai, aj);
    for c in 0..3 {
        let mut dp = d;
        dp[c] += h;
        let mut dm = d;
        dm[c] -= h;
        let fd = -(rep.potential(&dp, ai, aj) - rep.potential(&dm, ai, aj)) / (2.0 * h);
        assert!((fd - f[c]).abs() < 1e-6 * f.norm());
        let dfd = (rep.force(&dp, ai, aj) - rep.force(&dm, ai, aj)) / (2.0 * h);
        for r in 0..3 {
            assert!(
                (dfd[r] - jac[(r, c)]).abs() < 1e-5 * jac.norm(),
                "J[{r},{c}]"
            );
        }
    }
}

#[test]
fn one_obstacle_bead_constraint_closed_form() {
    // SPEC §8.1.4, in units of F/(6πηa).
    let a = 1.0;
    for (ao, r, upar, uperp) in [
        (1.0, 2.2, 0.654369, 0.849560),
        (2.0, 3.3, 0.703582, 0.862653),
        (0.61, 1.73397, 0.671829, 0.848517),
    ] {
        let obs = ObstacleConstraint::new(&[r, 0.0, 0.0], &[ao], Mobility::new(1.0, None).unwrap())
            .unwrap();
        let m = obs.effective_mobility(&[0.0; 3], &[a], 3).unwrap();
        let s = 6.0 * PI * a;
        assert!(
            (m[(0, 0)] * s - upar).abs() < 2e-6,
            "U_par {} vs {upar}",
            m[(0, 0)] * s
        );
        assert!(
            (m[(1, 1)] * s - uperp).abs() < 2e-6,
            "U_perp {} vs {uperp}",
            m[(1, 1)] * s
        );
        let (f, g) = rpy_coefficients(r, a, ao, 1.0);
        let mu0 = 1.0 / s;
        assert!((m[(0, 0)] - (mu0 - 6.0 * PI * ao * (f + g).powi(2))).abs() < 1e-14);
    }
}

fn ring(n: usize, radius: f64, z: f64, center: [f64; 2]) -> Vec<f64> {
    (0..n)
        .flat_map(|k| {
            let t = 2.0 * PI * k as f64 / n as f64;
            [
                center[0] + radius * t.sin(),
                center[1] + radius * t.cos(),
                z,
            ]
        })
        .collect()
}

#[test]
fn schur_complement_equals_saddle_point_solve_and_obstacle_stays_still() {
    let mut rng = SmallRng::seed_from_u64(4);
    let no_per = 50;
    let ao = 0.0314;
    let mut opos = Vec::new();
    for m in -1i32..=1 {
        opos.extend(ring(no_per, 0.5, 3f64.sqrt() * ao * m as f64, [0.0, 0.0]));
    }
    let no = opos.len() / 3;
    let orad = vec![ao; no];
    let nf = 20;
    let a = 0.05;
    let fpos: Vec<f64> = (0..nf)
        .flat_map(|i| [-0.5 + 0.1 * i as f64, 0.62, 0.0])
        .collect();
    let frad = vec![a; nf];
    let ff: Vec<f64> = (0..3 * nf).map(|_| rng.random_range(-1.0..1.0)).collect();
    let obs = ObstacleConstraint::new(&opos, &orad, Mobility::new(1.0, None).unwrap()).unwrap();
    let meff = obs.effective_mobility(&fpos, &frad, 3).unwrap();
    let u_schur: Vec<f64> = (0..3 * nf)
        .map(|r| (0..3 * nf).map(|c| meff[(r, c)] * ff[c]).sum())
        .collect();
    // Full saddle-point solve: unknowns U (all beads) and λ (obstacle), with random F'_O.
    let mut all_p = fpos.clone();
    all_p.extend_from_slice(&opos);
    let mut all_r = frad.clone();
    all_r.extend_from_slice(&orad);
    let n = nf + no;
    let m = DMatrix::from_row_slice(3 * n, 3 * n, &rpy_matrix(&all_p, &all_r, 1.0).unwrap());
    for trial in 0..2 {
        let fo: Vec<f64> = (0..3 * no)
            .map(|_| {
                if trial == 0 {
                    0.0
                } else {
                    rng.random_range(-5.0..5.0)
                }
            })
            .collect();
        // λ from M_OO (F_O + λ) = −M_OF F_F.
        let moo = m.view((3 * nf, 3 * nf), (3 * no, 3 * no)).into_owned();
        let mof = m.view((3 * nf, 0), (3 * no, 3 * nf)).into_owned();
        let rhs =
            -(&mof * DVector::from_column_slice(&ff)) - &moo * DVector::from_column_slice(&fo);
        let lambda = moo.cholesky().unwrap().solve(&rhs);
        let mut ftot = ff.clone();
        ftot.extend(fo.iter().zip(lambda.iter()).map(|(a, b)| a + b));
        let u = &m * DVector::from_column_slice(&ftot);
        let uo_max = (3 * nf..3 * n).map(|k| u[k].abs()).fold(0.0, f64::max);
        let uf_scale = (0..3 * nf).map(|k| u[k].abs()).fold(0.0, f64::max);
        assert!(uo_max < 1e-12 * uf_scale, "obstacle moves: {uo_max}");
        for k in 0..3 * nf {
            assert!(
                (u[k] - u_schur[k]).abs() < 1e-12 * uf_scale,
                "U_F[{k}] {} vs {}",
                u[k],
                u_schur[k]
            );
        }
    }
}

fn test_system(planar: bool, with_obstacle: bool) -> (System, Vec<f64>) {
    let nf = 24;
    let a = 1.0 / (2.0 * nf as f64);
    let b = 1.0 / 150.0;
    let ao = 2.0 * a;
    let (opos, orad) = if with_obstacle {
        let mut p = Vec::new();
        for m in -1i32..=1 {
            p.extend(ring(40, 0.4, 3f64.sqrt() * ao * m as f64, [0.0, 0.0]));
        }
        let n = p.len() / 3;
        (p, vec![ao; n])
    } else {
        (Vec::new(), Vec::new())
    };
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
        obstacle_positions: opos,
        obstacle_radii: orad,
        viscosity: 1.0,
        contact: ContactOptions {
            repulsion: Repulsion {
                strength: 4.0,
                cutoff_factor: 1.1,
            },
            fiber_obstacle: true,
            fiber_fiber: true,
            min_index_gap: 2,
        },
        planar,
        mobility_reuse_distance: 0.0,
        flow: None,
        wall: None,
        ..SystemConfig::default()
    };
    let sys = System::new(cfg).unwrap();
    // A bent fiber resting on the top of the obstacle: several contacts within the cutoff.
    let pos: Vec<f64> = (0..nf)
        .flat_map(|i| {
            let s = (i as f64 - (nf as f64 - 1.0) / 2.0) * 2.0 * a * 0.99;
            let y = 0.4 + ao + a + 0.02 * a + 0.3 * s * s;
            [s, y, 0.0]
        })
        .collect();
    (sys, pos)
}

#[test]
fn system_force_jacobian_matches_finite_differences_with_contacts() {
    let (sys, pos) = test_system(false, true);
    let report = sys.contact_report(&pos).unwrap();
    assert!(
        report.n_pairs > 0,
        "the test configuration must have contacts"
    );
    let k = sys.force_jacobian(&pos).unwrap().to_dense();
    let total = |p: &[f64]| {
        let b = sys.force_breakdown(p).unwrap();
        (0..p.len())
            .map(|i| b.stretching[i] + b.bending[i] + b.repulsion[i])
            .collect::<Vec<f64>>()
    };
    let dim = pos.len();
    let h = 1e-7;
    let scale = k.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for c in 0..dim {
        let mut pp = pos.clone();
        pp[c] += h;
        let mut pm = pos.clone();
        pm[c] -= h;
        let (fp, fm) = (total(&pp), total(&pm));
        for r in 0..dim {
            let fd = (fp[r] - fm[r]) / (2.0 * h);
            assert!(
                (fd - k[r * dim + c]).abs() < 1e-5 * scale,
                "K[{r},{c}] {} vs {fd}",
                k[r * dim + c]
            );
        }
    }
    // Forces are −∇Φ (gravity, elastic and repulsion together).
    let b = sys.force_breakdown(&pos).unwrap();
    for c in (0..dim).step_by(5) {
        let mut pp = pos.clone();
        pp[c] += 1e-6;
        let mut pm = pos.clone();
        pm[c] -= 1e-6;
        let fd = -(sys.energy(&pp).unwrap() - sys.energy(&pm).unwrap()) / 2e-6;
        let f = b.stretching[c] + b.bending[c] + b.repulsion[c] + b.gravity[c];
        assert!(
            (fd - f).abs() < 1e-5 * scale.sqrt().max(1.0),
            "component {c}: {fd} vs {f}"
        );
    }
}

#[test]
fn planar_reduction_is_exact_for_a_symmetric_obstacle() {
    let (sys3, pos) = test_system(false, true);
    let (sys2, _) = test_system(true, true);
    let u3 = sys3.velocities(&pos).unwrap();
    let y2 = sys2.state_from_positions(&pos).unwrap();
    let mut u2 = vec![0.0; y2.len()];
    sys2.rhs(&y2, &mut u2).unwrap();
    let scale = u3.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for i in 0..pos.len() / 3 {
        assert!(u3[3 * i + 2].abs() < 1e-12 * scale, "out-of-plane velocity");
        assert!((u3[3 * i] - u2[2 * i]).abs() < 1e-12 * scale);
        assert!((u3[3 * i + 1] - u2[2 * i + 1]).abs() < 1e-12 * scale);
    }
    // Jacobian: planar block equals the xy sub-block of the 3D one.
    let j3 = sys3.jacobian(&pos).unwrap();
    let j2 = sys2.jacobian(&y2).unwrap();
    let (n3, n2) = (pos.len(), y2.len());
    let js = j3.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for r in 0..n2 {
        for c in 0..n2 {
            let (r3, c3) = (3 * (r / 2) + r % 2, 3 * (c / 2) + c % 2);
            assert!((j2[r * n2 + c] - j3[r3 * n3 + c3]).abs() < 1e-11 * js);
        }
    }
}

#[test]
fn rhs_equals_dense_effective_mobility_times_force() {
    let (sys, pos) = test_system(false, true);
    common::assert_velocities_are_meff_times_force(&sys, &pos);
}

#[test]
fn bad_configurations_are_errors() {
    let coincident =
        ObstacleConstraint::new(&[0.0; 6], &[1.0, 1.0], Mobility::new(1.0, None).unwrap());
    assert!(
        coincident.is_err(),
        "coincident equal obstacle beads make M_OO singular"
    );
    let (sys, pos) = test_system(true, true);
    let mut y = sys.state_from_positions(&pos).unwrap();
    y[3] = f64::NAN;
    let mut out = vec![0.0; y.len()];
    let e = sys.rhs(&y, &mut out).unwrap_err();
    assert!(e.to_string().contains("state y"), "{e}");
    assert!(sys.rhs(&y[1..], &mut out).is_err());
    let mut asym = Vec::new();
    asym.extend(ring(30, 0.4, 0.0, [0.0, 0.0]));
    asym.extend(ring(30, 0.4, 0.05, [0.0, 0.0]));
    let cfg = SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 5,
            elasticity: FiberElasticity {
                radius: 0.1,
                bending_modulus: 1.0,
                stretching_modulus: 400.0,
            },
            bead_force: [0.0, -0.2, 0.0],
        }],
        obstacle_positions: asym,
        obstacle_radii: vec![0.04; 60],
        viscosity: 1.0,
        contact: ContactOptions {
            repulsion: Repulsion {
                strength: 4.0,
                cutoff_factor: 1.1,
            },
            fiber_obstacle: true,
            fiber_fiber: true,
            min_index_gap: 2,
        },
        planar: true,
        mobility_reuse_distance: 0.0,
        flow: None,
        wall: None,
        ..SystemConfig::default()
    };
    let e = System::new(cfg).unwrap_err();
    assert!(e.to_string().contains("planar"), "{e}");
}

/// A hairpin: the fiber of [`test_system`] folded back on itself, its two legs `2.1 a` apart
/// (within the fiber–fiber cutoff `2.2 a`) and the lower leg within the cutoff of the obstacle.
fn hairpin(nf: usize) -> Vec<f64> {
    let a = 1.0 / (2.0 * nf as f64);
    let ao = 2.0 * a;
    let half = nf / 2;
    let y0 = 0.4 + ao + a + 0.02 * a;
    (0..nf)
        .flat_map(|i| {
            let (k, y) = if i < half {
                (i as f64, y0)
            } else {
                ((nf - 1 - i) as f64, y0 + 2.1 * a)
            };
            [(k - half as f64 / 2.0) * 2.0 * a * 0.99, y, 0.0]
        })
        .collect()
}

/// The repulsion on every fiber bead by a plain double loop over all pairs (SPEC §3.2).
fn brute_force_repulsion(sys: &System, rep: &Repulsion, gap: usize, pos: &[f64]) -> Vec<f64> {
    let n = pos.len() / 3;
    let a = sys.fiber_radii();
    let opos = sys.obstacle().positions();
    let orad = sys.obstacle().radii();
    let at = |p: &[f64], i: usize| Vector3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    let mut out = vec![0.0; 3 * n];
    for i in 0..n {
        for (j, &aj) in orad.iter().enumerate() {
            let f = rep.force(&(at(pos, i) - at(opos, j)), a[i], aj);
            (0..3).for_each(|c| out[3 * i + c] += f[c]);
        }
        for j in i + gap..n {
            let f = rep.force(&(at(pos, i) - at(pos, j)), a[i], a[j]);
            (0..3).for_each(|c| {
                out[3 * i + c] += f[c];
                out[3 * j + c] -= f[c];
            });
        }
    }
    out
}

#[test]
fn contact_search_is_exact_whatever_the_verlet_lists_history() {
    // One system is evaluated along a sequence of states (small steps, which keep its Verlet
    // lists, and large jumps, which rebuild them); at each state its repulsion must be bitwise
    // that of a system evaluated there first, and equal that of a plain double loop.
    let (sys, _) = test_system(false, true);
    let rep = Repulsion {
        strength: 4.0,
        cutoff_factor: 1.1,
    };
    let p0 = hairpin(24);
    let a = sys.fiber_radii()[0];
    let mut rng = SmallRng::seed_from_u64(7);
    let mut p = p0.clone();
    let (mut with_pairs, mut fiber_pairs) = (0, 0);
    for step in 0..200 {
        // Mostly small moves from the current state, sometimes a return to the start or a jump.
        let scale = [1e-3, 0.02, 0.1, 0.3, 1.5][rng.random_range(0..5)] * a;
        if step % 17 == 0 {
            p.clone_from(&p0);
        }
        for v in p.iter_mut() {
            *v += scale * rng.random_range(-1.0..1.0);
        }
        let mut kept = vec![0.0; p.len()];
        sys.add_repulsion_force(&p, &mut kept);
        let (fresh, _) = test_system(false, true);
        let mut first = vec![0.0; p.len()];
        fresh.add_repulsion_force(&p, &mut first);
        assert_eq!(
            kept, first,
            "step {step}: the forces depend on the lists' history"
        );
        let plain = brute_force_repulsion(&sys, &rep, 2, &p);
        let norm = plain.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for (x, y) in kept.iter().zip(&plain) {
            assert!((x - y).abs() <= 1e-13 * norm, "step {step}: {x} vs {y}");
        }
        let report = sys.contact_report(&p).unwrap();
        with_pairs += usize::from(report.n_pairs > 0);
        fiber_pairs += usize::from(matches!(
            report.closest,
            Some((_, fiberrs::system::Pair::Fiber(_)))
        ));
    }
    // The sequence must exercise contacts, fiber–fiber ones among them.
    assert!(with_pairs > 100, "{with_pairs} states with contacts");
    assert!(fiber_pairs > 0, "no state had a fiber–fiber pair closest");
}
