//! Ambient flow (SPEC §11.1): the derivative of the RPY block in every regime, the exact
//! Jacobian terms of each flow kind against finite differences, validation and planar refusal.

use std::f64::consts::PI;

use fiberrs::elastic::FiberElasticity;
use fiberrs::flow::{mobility_derivative_applied, FlowField};
use fiberrs::rpy::{rpy_block, rpy_coefficient_derivatives, rpy_coefficients};
use fiberrs::system::{FiberSpec, System, SystemConfig};
use nalgebra::Vector3;

/// Central differences with step `h` of a smooth function err by at most h² max|ϕ'''|/6
/// (truncation) plus ε max|ϕ|/h (round-off). With `h = 1e-5 r` on the RPY coefficients, whose
/// k-th derivative is about k! |ϕ|/r^k (powers of 1/r, and the overlap polynomials over r³), the
/// bound is about (1e-10 + 2e-11) |ϕ|/r; the tests allow 1e-8 |ϕ|/r (a margin of ~100 for the
/// constants).
const FD_STEP: f64 = 1e-5;
const FD_TOL: f64 = 1e-8;

/// `(r, a_i, a_j)` in regime I (far), II (overlap, unequal and equal radii) and III (nested).
const PAIRS: [(f64, f64, f64, &str); 7] = [
    (4.0, 1.0, 1.0, "I"),
    (0.7, 0.02, 0.06, "I"),
    (1.5, 1.0, 2.0, "II"),
    (2.6, 1.0, 2.0, "II"),
    (1.2, 1.0, 1.0, "II"),
    (0.05, 0.02, 0.06, "II"),
    (0.5, 1.0, 2.0, "III"),
];

#[test]
fn coefficient_derivatives_match_finite_differences_in_every_regime() {
    for &(r, ai, aj, regime) in &PAIRS {
        let eta = 1.3;
        let h = FD_STEP * r;
        let (fp, gp) = rpy_coefficient_derivatives(r, ai, aj, eta);
        let (f1, g1) = rpy_coefficients(r + h, ai, aj, eta);
        let (f0, g0) = rpy_coefficients(r - h, ai, aj, eta);
        let (f, g) = rpy_coefficients(r, ai, aj, eta);
        let scale = (f.abs() + g.abs()) / r;
        assert!(
            ((f1 - f0) / (2.0 * h) - fp).abs() <= FD_TOL * scale,
            "{regime} r={r}: f' = {fp}, FD {}",
            (f1 - f0) / (2.0 * h)
        );
        assert!(
            ((g1 - g0) / (2.0 * h) - gp).abs() <= FD_TOL * scale,
            "{regime} r={r}: g' = {gp}, FD {}",
            (g1 - g0) / (2.0 * h)
        );
    }
    // C¹ at contact (SPEC §1.2): both sides of r = a_i + a_j give the same derivative.
    for (ai, aj) in [(1.0, 1.0), (1.0, 2.0), (0.02, 0.06)] {
        let s: f64 = ai + aj;
        let (fo, go) = rpy_coefficient_derivatives(s * (1.0 + 1e-13), ai, aj, 1.0);
        let (fi, gi) = rpy_coefficient_derivatives(s, ai, aj, 1.0);
        let scale = fo.abs() + go.abs();
        assert!((fo - fi).abs() <= 1e-9 * scale && (go - gi).abs() <= 1e-9 * scale);
    }
}

#[test]
fn derivative_of_a_block_applied_to_a_vector_matches_finite_differences() {
    let lambda = Vector3::new(0.3, -1.1, 0.7);
    let dirs = [
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.3, -0.8, 0.52),
        Vector3::new(-0.1, 0.2, -0.97),
    ];
    for &(r, ai, aj, regime) in &PAIRS {
        for dir in &dirs {
            let d = dir.normalize() * r;
            let b = mobility_derivative_applied(&d, ai, aj, 0.8, &lambda);
            let h = FD_STEP * r;
            let u =
                |d: &Vector3<f64>| rpy_block(&[d[0], d[1], d[2]], &[0.0; 3], ai, aj, 0.8) * lambda;
            let (f, g) = rpy_coefficients(r, ai, aj, 0.8);
            let scale = (f.abs() + g.abs()) * lambda.norm() / r;
            for beta in 0..3 {
                let mut e = Vector3::zeros();
                e[beta] = h;
                let fd = (u(&(d + e)) - u(&(d - e))) / (2.0 * h);
                for alpha in 0..3 {
                    assert!(
                        (fd[alpha] - b[(alpha, beta)]).abs() <= FD_TOL * scale,
                        "{regime} r={r} [{alpha}][{beta}]: {} vs FD {}",
                        b[(alpha, beta)],
                        fd[alpha]
                    );
                }
            }
        }
    }
    assert_eq!(
        mobility_derivative_applied(&Vector3::zeros(), 1.0, 2.0, 1.0, &lambda),
        nalgebra::Matrix3::zeros()
    );
}

const FIBER_RADIUS: f64 = 0.02;

/// Four obstacle beads of radii 0.06, 0.03, 0.06, 0.02 (the last one overlapping the third, as
/// neighbouring beads of a real obstacle do) and a 7-bead fiber whose beads sit at every
/// distance regime from them: nested in the first (III), overlapping the second and fourth (II),
/// far from the rest (I).
fn scene(flow: Option<FlowField>, planar: bool) -> (System, Vec<f64>) {
    let obstacle_positions = vec![
        0.0, 0.0, 0.0, //
        0.3, 0.0, 0.0, //
        0.0, 0.4, 0.0, //
        0.07, 0.4, 0.0,
    ];
    let obstacle_radii = vec![0.06, 0.03, 0.06, 0.02];
    let sys = System::new(SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 7,
            elasticity: FiberElasticity {
                radius: FIBER_RADIUS,
                bending_modulus: 1.0,
                stretching_modulus: 100.0,
            },
            bead_force: [0.0, -0.1, 0.0],
        }],
        obstacle_positions,
        obstacle_radii,
        flow,
        planar,
        ..SystemConfig::default()
    })
    .unwrap();
    let z = if planar { 0.0 } else { 1.0 };
    let positions = vec![
        0.011,
        0.013,
        0.007 * z, // r ≈ 0.019 < 0.04 from bead 0: III
        0.27,
        0.031,
        0.004 * z, // r ≈ 0.043 from bead 1 (|Δ| = 0.01 < r ≤ 0.05): II
        0.15,
        0.2,
        0.05 * z, // far from all
        0.1,
        0.41,
        -0.006 * z, // r ≈ 0.032 from bead 3 (0 < r ≤ 0.04): II
        0.5,
        0.5,
        0.1 * z, // far
        -0.2,
        0.1,
        0.0, // far
        0.0,
        0.0,
        0.2 * z, // far (above bead 0)
    ];
    (sys, positions)
}

fn flows() -> Vec<(&'static str, FlowField)> {
    vec![
        ("uniform", FlowField::uniform(&[0.4, -0.3, 0.2]).unwrap()),
        (
            "linear",
            FlowField::linear(
                &[0.1, 0.2, -0.1],
                &[0.2, 0.5, -0.3, -0.4, 0.1, 0.6, 0.7, -0.2, -0.3],
                &[0.05, -0.1, 0.02],
            )
            .unwrap(),
        ),
        (
            "poiseuille",
            FlowField::poiseuille(1.5, &[1.0, 0.2, 0.1], &[-0.2, 1.0, 0.0], 0.1, 0.3).unwrap(),
        ),
        (
            "given",
            FlowField::given(vec![
                0.3, 0.1, 0.0, -0.2, 0.4, 0.1, 0.0, 0.5, -0.3, 0.2, 0.2, 0.2,
            ])
            .unwrap(),
        ),
    ]
}

#[test]
fn flow_jacobian_blocks_match_finite_differences_for_every_flow_kind() {
    for (name, flow) in flows() {
        let (sys, pos) = scene(Some(flow), false);
        let blocks = sys.flow_jacobian_blocks(&pos).unwrap();
        let u0 = sys.flow_velocity(&pos).unwrap();
        let scale = u0.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for (j, blk) in blocks.iter().enumerate() {
            for beta in 0..3 {
                // Step relative to the distance scale of the nearest pair (r ≥ 0.019).
                let h = FD_STEP * 0.019;
                let mut p = pos.clone();
                p[3 * j + beta] += h;
                let up = sys.flow_velocity(&p).unwrap();
                p[3 * j + beta] -= 2.0 * h;
                let um = sys.flow_velocity(&p).unwrap();
                for i in 0..7 {
                    for alpha in 0..3 {
                        let fd = (up[3 * i + alpha] - um[3 * i + alpha]) / (2.0 * h);
                        let exact = if i == j { blk[(alpha, beta)] } else { 0.0 };
                        assert!(
                            (fd - exact).abs() <= FD_TOL * scale / 0.019,
                            "{name}: bead {i} component {alpha} / bead {j} component {beta}: \
                             {exact} vs FD {fd}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn jacobian_adds_exactly_the_flow_blocks_and_rhs_the_flow_velocity() {
    for planar in [false, true] {
        let (quiet, pos) = scene(None, planar);
        let y = quiet.state_from_positions(&pos).unwrap();
        let n = quiet.n_dof();
        let d = quiet.dof_per_bead();
        let mut r0 = vec![0.0; n];
        quiet.rhs(&y, &mut r0).unwrap();
        let j0 = quiet.jacobian(&y).unwrap();
        let symmetric = flows()
            .into_iter()
            .filter(|(_, f)| !planar || f.mirror_symmetric());
        let planar_flow = FlowField::linear(
            &[0.3, 0.0, 0.0],
            &[0.2, 0.5, 0.0, -0.4, -0.2, 0.0, 0.0, 0.0, 0.0],
            &[0.0, 0.1, 0.0],
        )
        .unwrap();
        let extra = planar.then_some(("planar linear", planar_flow));
        for (name, flow) in symmetric.chain(extra) {
            let (sys, _) = scene(Some(flow), planar);
            let mut r = vec![0.0; n];
            sys.rhs(&y, &mut r).unwrap();
            let uf = sys.flow_velocity(&pos).unwrap();
            let j = sys.jacobian(&y).unwrap();
            let blocks = sys.flow_jacobian_blocks(&pos).unwrap();
            let scale = r0.iter().chain(&uf).map(|v| v.abs()).fold(0.0, f64::max);
            for i in 0..7 {
                for a in 0..d {
                    // Same products in another order: round-off only.
                    let k = d * i + a;
                    assert!(
                        (r[k] - r0[k] - uf[3 * i + a]).abs() <= 1e-13 * scale,
                        "{name} planar={planar}: rhs entry {k}"
                    );
                }
            }
            for row in 0..n {
                for col in 0..n {
                    let (i, a, jb, b) = (row / d, row % d, col / d, col % d);
                    let add = if i == jb { blocks[i][(a, b)] } else { 0.0 };
                    assert_eq!(
                        j[row * n + col],
                        j0[row * n + col] + add,
                        "{name} planar={planar}: J[{row}][{col}]"
                    );
                }
            }
        }
    }
}

#[test]
fn zero_flow_leaves_the_quiescent_rhs_bit_identical() {
    let (quiet, pos) = scene(None, false);
    let (still, _) = scene(Some(FlowField::uniform(&[0.0; 3]).unwrap()), false);
    let y = quiet.state_from_positions(&pos).unwrap();
    let (mut a, mut b) = (vec![0.0; y.len()], vec![0.0; y.len()]);
    quiet.rhs(&y, &mut a).unwrap();
    still.rhs(&y, &mut b).unwrap();
    assert_eq!(a, b);
    assert!(still.lambda_inf().iter().all(|&v| v == 0.0));
    assert!(quiet.lambda_inf().iter().all(|&v| v == 0.0) && quiet.lambda_inf().len() == 12);
}

#[test]
fn one_obstacle_bead_holds_against_a_uniform_flow_with_stokes_drag() {
    let u = [0.7, -0.2, 0.4];
    let a = 0.3;
    let eta = 2.0;
    let sys = System::new(SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 3,
            elasticity: FiberElasticity {
                radius: 0.01,
                bending_modulus: 1.0,
                stretching_modulus: 1.0,
            },
            bead_force: [0.0; 3],
        }],
        obstacle_positions: vec![0.1, 0.2, 0.3],
        obstacle_radii: vec![a],
        viscosity: eta,
        flow: Some(FlowField::uniform(&u).unwrap()),
        ..SystemConfig::default()
    })
    .unwrap();
    for (l, uc) in sys.lambda_inf().iter().zip(u) {
        let exact = -6.0 * PI * eta * a * uc;
        assert!((l - exact).abs() <= 1e-14 * exact.abs());
    }
}

#[test]
fn bad_flows_are_refused_with_the_key_named() {
    let err = |r: fiberrs::Result<FlowField>| r.unwrap_err().to_string();
    let e = err(FlowField::uniform(&[1.0, f64::NAN, 0.0]));
    assert!(
        e.starts_with("flow.velocity: must have 3 finite entries"),
        "{e}"
    );
    let e = err(FlowField::linear(
        &[0.0; 3],
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0 + 1e-9],
        &[0.0; 3],
    ));
    assert!(
        e.starts_with("flow.gradient: an incompressible flow needs trace(G) = 0"),
        "{e}"
    );
    // Round-off of a traceless matrix is accepted.
    assert!(FlowField::linear(
        &[0.0; 3],
        &[0.1, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0, -0.30000000000000004],
        &[0.0; 3]
    )
    .is_ok());
    let e = err(FlowField::linear(&[0.0; 3], &[0.0; 8], &[0.0; 3]));
    assert!(e.starts_with("flow.gradient:"), "{e}");
    let e = err(FlowField::linear(
        &[0.0; 3],
        &[0.0; 9],
        &[0.0, f64::INFINITY, 0.0],
    ));
    assert!(e.starts_with("flow.origin:"), "{e}");
    let e = err(FlowField::poiseuille(
        1.0,
        &[1.0, 0.0, 0.0],
        &[0.0, 1.0, 0.0],
        0.0,
        0.0,
    ));
    assert!(
        e.starts_with("flow.half_width: must be finite and > 0"),
        "{e}"
    );
    let e = err(FlowField::poiseuille(
        1.0,
        &[0.0; 3],
        &[0.0, 1.0, 0.0],
        0.0,
        1.0,
    ));
    assert!(
        e.starts_with("flow.direction: must be a nonzero vector"),
        "{e}"
    );
    let e = err(FlowField::poiseuille(
        1.0,
        &[1.0, 0.0, 0.0],
        &[1.0, 1.0, 0.0],
        0.0,
        1.0,
    ));
    assert!(e.starts_with("flow.across: must be orthogonal"), "{e}");
    let e = err(FlowField::poiseuille(
        f64::NAN,
        &[1.0, 0.0, 0.0],
        &[0.0, 1.0, 0.0],
        0.0,
        1.0,
    ));
    assert!(e.starts_with("flow.max_velocity:"), "{e}");
    let e = err(FlowField::given(vec![0.0; 4]));
    assert!(e.starts_with("flow.obstacle_velocity:"), "{e}");
    // A given flow must have one velocity per obstacle bead.
    let e = System::new(SystemConfig {
        flow: Some(FlowField::given(vec![0.0; 9]).unwrap()),
        ..scene_config()
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("flow.obstacle_velocity: expected shape (4, 3)"),
        "{e}"
    );
}

fn scene_config() -> SystemConfig {
    SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 5,
            elasticity: FiberElasticity {
                radius: FIBER_RADIUS,
                bending_modulus: 1.0,
                stretching_modulus: 100.0,
            },
            bead_force: [0.0, -0.1, 0.0],
        }],
        obstacle_positions: vec![0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.4, 0.0, 0.07, 0.4, 0.0],
        obstacle_radii: vec![0.06, 0.03, 0.06, 0.02],
        ..SystemConfig::default()
    }
}

#[test]
fn planar_systems_refuse_flows_that_are_not_mirror_symmetric() {
    let ok = [
        FlowField::uniform(&[1.0, -2.0, 0.0]).unwrap(),
        FlowField::linear(
            &[0.0, 1.0, 0.5],
            &[0.0, 1.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0],
            &[0.0, 0.0, 0.5],
        )
        .unwrap(),
        FlowField::poiseuille(1.0, &[1.0, 1.0, 0.0], &[1.0, -1.0, 0.0], 0.2, 1.0).unwrap(),
    ];
    let bad = [
        FlowField::uniform(&[1.0, 0.0, 0.1]).unwrap(),
        // u_z = 0.5 at z = 0 (no origin offset).
        FlowField::linear(
            &[0.0, 1.0, 0.5],
            &[1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0],
            &[0.0; 3],
        )
        .unwrap(),
        // Shear with velocity along x varying along z.
        FlowField::linear(
            &[0.0; 3],
            &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            &[0.0; 3],
        )
        .unwrap(),
        FlowField::linear(
            &[0.0; 3],
            &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            &[0.0; 3],
        )
        .unwrap(),
        FlowField::poiseuille(1.0, &[1.0, 0.0, 0.0], &[0.0, 0.0, 1.0], 0.0, 1.0).unwrap(),
        FlowField::poiseuille(1.0, &[0.0, 0.0, 1.0], &[0.0, 1.0, 0.0], 0.0, 1.0).unwrap(),
        FlowField::given(vec![0.0; 12]).unwrap(),
    ];
    for f in ok {
        assert!(f.mirror_symmetric(), "{f:?}");
        let cfg = SystemConfig {
            flow: Some(f),
            planar: true,
            ..scene_config()
        };
        System::new(cfg).unwrap();
    }
    for f in bad {
        assert!(!f.mirror_symmetric(), "{f:?}");
        let cfg = SystemConfig {
            flow: Some(f.clone()),
            planar: true,
            ..scene_config()
        };
        let e = System::new(cfg).unwrap_err().to_string();
        assert!(e.starts_with("flow: a planar system needs"), "{f:?}: {e}");
        let cfg = SystemConfig {
            flow: Some(f),
            ..scene_config()
        };
        System::new(cfg).unwrap();
    }
}
