//! A scene above a wall (SPEC §11.2): fiber–wall contact (force, potential, Jacobian against
//! finite differences), the constrained mobility with the wall, the planar reduction, and the
//! refusal of beads below the wall.

mod common;

use fiberrs::contact::Repulsion;
use fiberrs::elastic::FiberElasticity;
use fiberrs::system::{ContactOptions, FiberSpec, System, SystemConfig};
use fiberrs::wall::Wall;

const A: f64 = 0.05;

/// A 12-bead fiber lying along x just above a floor `y = −0.3` (normal +y), its middle beads
/// within the contact cutoff, bent slightly out of the plane unless `planar`, and a small
/// mirror-symmetric obstacle above it.
fn scene(planar: bool, wall: Wall) -> (System, Vec<f64>) {
    let n = 12;
    let pos: Vec<f64> = (0..n)
        .flat_map(|i| {
            let x = (i as f64 - 5.5) * 2.0 * A;
            let y = -0.3 + A * (1.02 + 0.4 * (x / 0.6).powi(2));
            let z = if planar { 0.0 } else { 0.01 * x };
            [x, y, z]
        })
        .collect();
    let cfg = SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: n,
            elasticity: FiberElasticity {
                radius: A,
                bending_modulus: 0.01,
                stretching_modulus: 4.0 * 0.01 / (A * A),
            },
            bead_force: [0.0, -1.0 / n as f64, 0.0],
        }],
        obstacle_positions: vec![0.0, 0.1, 0.04, 0.0, 0.1, -0.04],
        obstacle_radii: vec![0.04, 0.04],
        contact: ContactOptions {
            repulsion: Repulsion {
                strength: 4.0,
                cutoff_factor: 1.1,
            },
            ..ContactOptions::default()
        },
        planar,
        wall: Some(wall),
        ..SystemConfig::default()
    };
    (System::new(cfg).unwrap(), pos)
}

fn floor() -> Wall {
    Wall::new([0.0, -0.3, 0.0], [0.0, 1.0, 0.0]).unwrap()
}

use common::total_force;

#[test]
fn wall_contact_force_is_minus_the_gradient_and_its_jacobian_matches_finite_differences() {
    let (sys, pos) = scene(false, floor());
    let report = sys.contact_report(&pos).unwrap();
    assert!(report.n_pairs >= 4, "beads must touch the wall: {report:?}");
    // The wall pushes along +n only (no obstacle bead within reach of these beads).
    let b = sys.force_breakdown(&pos).unwrap();
    for i in 0..pos.len() / 3 {
        assert!(b.repulsion[3 * i + 1] >= 0.0);
        assert_eq!(b.repulsion[3 * i], 0.0);
    }
    // A bead touching the wall (h = a) is pushed with exactly F_R, as by a touching bead.
    let mut touch = pos.clone();
    let mid = 3 * 5;
    touch[mid + 1] = -0.3 + A;
    let f = sys.force_breakdown(&touch).unwrap().repulsion[mid + 1];
    assert!(
        (f - 4.0).abs() < 1e-12 * 4.0,
        "force at contact {f}, F_R = 4"
    );
    let k = sys.force_jacobian(&pos).unwrap().to_dense();
    let dim = pos.len();
    let scale = k.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // Central differences of a smooth force: error O(h²) relative to the Jacobian's scale.
    let h = 1e-7;
    for c in 0..dim {
        let (mut pp, mut pm) = (pos.clone(), pos.clone());
        pp[c] += h;
        pm[c] -= h;
        let (fp, fm) = (total_force(&sys, &pp), total_force(&sys, &pm));
        for r in 0..dim {
            let fd = (fp[r] - fm[r]) / (2.0 * h);
            assert!(
                (fd - k[r * dim + c]).abs() < 1e-5 * scale,
                "K[{r},{c}] = {} vs finite differences {fd}",
                k[r * dim + c]
            );
        }
    }
    let f = total_force(&sys, &pos);
    for c in 0..dim {
        let (mut pp, mut pm) = (pos.clone(), pos.clone());
        pp[c] += 1e-6;
        pm[c] -= 1e-6;
        let fd = -(sys.energy(&pp).unwrap() - sys.energy(&pm).unwrap()) / 2e-6;
        assert!(
            (fd - f[c]).abs() < 1e-5 * scale.sqrt().max(1.0),
            "component {c}: −dΦ/dr = {fd}, force {}",
            f[c]
        );
    }
}

#[test]
fn constrained_mobility_above_a_wall_is_symmetric_positive_definite_and_matches_rhs() {
    let (sys, pos) = scene(
        false,
        Wall::new([0.0, -0.3, 0.0], [0.1, 1.0, 0.05]).unwrap(),
    );
    common::assert_velocities_are_meff_times_force(&sys, &pos);
}

#[test]
fn planar_reduction_is_exact_for_a_wall_normal_in_the_plane() {
    let (sys3, _) = scene(false, floor());
    let (sys2, pos) = scene(true, floor());
    let u3 = sys3.velocities(&pos).unwrap();
    let y2 = sys2.state_from_positions(&pos).unwrap();
    let mut u2 = vec![0.0; y2.len()];
    sys2.rhs(&y2, &mut u2).unwrap();
    let scale = u3.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..pos.len() / 3 {
        assert!(u3[3 * i + 2].abs() < 1e-12 * scale, "out-of-plane velocity");
        assert!((u3[3 * i] - u2[2 * i]).abs() < 1e-12 * scale);
        assert!((u3[3 * i + 1] - u2[2 * i + 1]).abs() < 1e-12 * scale);
    }
}

#[test]
fn bad_wall_scenes_are_refused_naming_the_field() {
    let cfg = |wall: Wall, planar: bool, obstacle_y: f64| SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 3,
            elasticity: FiberElasticity {
                radius: A,
                bending_modulus: 1.0,
                stretching_modulus: 400.0,
            },
            bead_force: [0.0; 3],
        }],
        obstacle_positions: vec![0.0, obstacle_y, 0.0],
        obstacle_radii: vec![0.05],
        planar,
        wall: Some(wall),
        ..SystemConfig::default()
    };
    let e = System::new(cfg(floor(), false, -0.4))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("obstacle_positions: bead 0 is at height"),
        "{e}"
    );
    let tilted = Wall::new([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]).unwrap();
    let e = System::new(cfg(tilted, true, 0.2)).unwrap_err().to_string();
    assert!(e.starts_with("wall.normal: a planar system needs"), "{e}");
    // Fiber positions below the wall: refused by public calls; the contact report measures
    // them (signed h/a) so the integrator can report the penetration.
    let sys = System::new(cfg(floor(), false, 0.2)).unwrap();
    let below = [0.0, -0.31, 0.0, 0.1, -0.2, 0.0, 0.2, -0.2, 0.0];
    let e = sys.velocities(&below).unwrap_err().to_string();
    assert!(e.starts_with("positions: bead 0 is at height"), "{e}");
    let r = sys.contact_report(&below).unwrap();
    assert!(r.min_distance_ratio < 0.0, "{r:?}");
}

#[test]
fn flow_jacobian_blocks_above_a_wall_match_finite_differences() {
    use fiberrs::flow::FlowField;
    // Shear along a tilted wall through the origin: u = γ̇ (n·r) t, zero on the wall.
    let wall = Wall::new([0.0, 0.0, 0.0], [0.2, 1.0, 0.1]).unwrap();
    let n = wall.normal();
    let t = {
        let v = [1.0, -n[0] / n[1], 0.0];
        let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
        [v[0] / s, v[1] / s, 0.0]
    };
    let rate = 2.0;
    let g: Vec<f64> = (0..9).map(|k| rate * t[k / 3] * n[k % 3]).collect();
    let flow = FlowField::linear(&[0.0; 3], &g, &[0.0; 3]).unwrap();
    let cfg = SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 5,
            elasticity: FiberElasticity {
                radius: A,
                bending_modulus: 0.01,
                stretching_modulus: 4.0,
            },
            bead_force: [0.0; 3],
        }],
        obstacle_positions: vec![0.0, 0.3, 0.0, 0.1, 0.35, 0.02, -0.1, 0.04, 0.0],
        obstacle_radii: vec![0.05, 0.04, 0.03],
        flow: Some(flow),
        wall: Some(wall),
        ..SystemConfig::default()
    };
    let sys = System::new(cfg).unwrap();
    // Beads near the wall (two closer than their radius) and near the obstacle beads.
    let pos = vec![
        -0.2, 0.08, 0.0, -0.1, 0.05, 0.01, 0.0, 0.2, 0.0, 0.12, 0.26, 0.0, 0.2, 0.045, -0.01,
    ];
    let blocks = sys.flow_jacobian_blocks(&pos).unwrap();
    let u0 = sys.flow_velocity(&pos).unwrap();
    let scale = u0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    // Central differences with a step 1e-5 of the smallest length (0.04): truncation and
    // round-off stay below 1e-6 of the velocity scale over that length (the wall's own
    // derivative is itself a central difference with steps 1e-6 |d|).
    let (len, h) = (0.04, 1e-5 * 0.04);
    for (j, blk) in blocks.iter().enumerate() {
        for beta in 0..3 {
            let (mut pp, mut pm) = (pos.clone(), pos.clone());
            pp[3 * j + beta] += h;
            pm[3 * j + beta] -= h;
            let (up, um) = (
                sys.flow_velocity(&pp).unwrap(),
                sys.flow_velocity(&pm).unwrap(),
            );
            for i in 0..5 {
                for alpha in 0..3 {
                    let fd = (up[3 * i + alpha] - um[3 * i + alpha]) / (2.0 * h);
                    let exact = if i == j { blk[(alpha, beta)] } else { 0.0 };
                    assert!(
                        (fd - exact).abs() <= 1e-6 * scale / len,
                        "bead {i} comp {alpha} / bead {j} comp {beta}: {exact} vs FD {fd}"
                    );
                }
            }
        }
    }
}
