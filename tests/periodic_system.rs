//! Scenes in a periodic cell (SPEC §12.3): held obstacles, gravity, a mean flow and contacts
//! through the images; the checks of the cell, the flow and the obstacle's images; agreement of
//! the dense `M_eff` with the products, of the planar state with the 3D one, and the limits
//! (a large cell tends to free space like `1/L`; a held bead feels Hasimoto's drag; a fiber in
//! a growing finite lattice tends to the fiber in the cell).

mod common;

use fiberrs::cell::Cell;
use fiberrs::contact::Repulsion;
use fiberrs::elastic::FiberElasticity;
use fiberrs::error::FiberError;
use fiberrs::flow::FlowField;
use fiberrs::system::{ContactOptions, FiberSpec, PeriodicOptions, System, SystemConfig};
use fiberrs::wall::Wall;

use common::{assert_velocities_are_meff_times_force, max_abs, rings_obstacle};

const A: f64 = 0.05;

fn fiber(n: usize) -> FiberSpec {
    FiberSpec {
        n_beads: n,
        elasticity: FiberElasticity {
            radius: A,
            bending_modulus: 0.01,
            stretching_modulus: 4.0 * 0.01 / (A * A),
        },
        bead_force: [0.0, -1.0 / n as f64, 0.0],
    }
}

/// A fiber of `n` beads along x centred at `c`, bent a little (out of the plane unless `planar`).
fn fiber_positions(n: usize, c: [f64; 3], planar: bool) -> Vec<f64> {
    (0..n)
        .flat_map(|i| {
            let x = (i as f64 - (n as f64 - 1.0) / 2.0) * 2.0 * A;
            let z = if planar { 0.0 } else { 0.02 * x + 0.01 };
            [c[0] + x, c[1] + 0.3 * x * x, c[2] + z]
        })
        .collect()
}

/// A small post at the origin: 3 rings of 12 beads of radius 0.03 on a circle of radius 0.12.
fn post() -> (Vec<f64>, Vec<f64>) {
    let (p, r, _) = rings_obstacle(3, 12, 0.12, 0.12, 0.03);
    (p, r)
}

fn config(cell: Option<Cell>, planar: bool, tolerance: f64) -> SystemConfig {
    let (op, or) = post();
    SystemConfig {
        fibers: vec![fiber(8)],
        obstacle_positions: op,
        obstacle_radii: or,
        contact: ContactOptions {
            repulsion: Repulsion {
                strength: 4.0,
                cutoff_factor: 1.1,
            },
            ..ContactOptions::default()
        },
        planar,
        periodic: cell.map(|cell| PeriodicOptions { cell, tolerance }),
        ..SystemConfig::default()
    }
}

fn skewed() -> Cell {
    Cell::new([[1.0, 0.0, 0.0], [0.1, 1.0, 0.0], [0.0, 0.0, 0.6]]).unwrap()
}

fn add(p: &[f64], t: [f64; 3]) -> Vec<f64> {
    p.iter().enumerate().map(|(k, v)| v + t[k % 3]).collect()
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    max_abs(&d) / max_abs(b)
}

#[test]
fn a_fiber_touching_an_image_of_the_post_moves_as_one_touching_the_post() {
    let cell = skewed();
    let sys = System::new(config(Some(cell.clone()), false, 1e-12)).unwrap();
    // Resting on the post from above (y > 0), then the same fiber one lattice vector away,
    // touching the post's image there.
    let home = fiber_positions(8, [0.0, 0.175, 0.0], false);
    let shift = [1.0 * 1.0 + 0.1 * 1.0 + 0.0, 1.0, -0.6]; // L_1 + L_2 − L_3
    let away = add(&home, shift);
    let (rh, ra) = (
        sys.contact_report(&home).unwrap(),
        sys.contact_report(&away).unwrap(),
    );
    assert!(rh.n_pairs > 0, "the fiber touches the post");
    assert_eq!(rh.n_pairs, ra.n_pairs);
    assert!((rh.min_distance_ratio - ra.min_distance_ratio).abs() < 1e-12);
    let (uh, ua) = (
        sys.velocities(&home).unwrap(),
        sys.velocities(&away).unwrap(),
    );
    assert!(rel_diff(&ua, &uh) < 1e-11, "{:e}", rel_diff(&ua, &uh));
    let b = sys.force_breakdown(&away).unwrap();
    assert!(max_abs(&b.repulsion) > 0.0);
}

#[test]
fn the_dense_effective_mobility_is_what_the_products_apply_in_a_cell() {
    let sys = System::new(config(Some(skewed()), false, 1e-14)).unwrap();
    let pos = fiber_positions(8, [0.3, 0.12 + 0.03 + 1.05 * A, 0.1], false);
    assert_velocities_are_meff_times_force(&sys, &pos);
}

#[test]
fn the_planar_state_equals_the_3d_state_in_a_mirror_symmetric_cell() {
    let cell = skewed();
    assert!(cell.is_mirror_symmetric_z());
    let planar = System::new(config(Some(cell.clone()), true, 1e-13)).unwrap();
    let full = System::new(config(Some(cell), false, 1e-13)).unwrap();
    assert!(planar.planar());
    let pos = fiber_positions(8, [0.9, 0.12 + 0.03 + 1.05 * A, 0.0], true);
    let (up, uf) = (
        planar.velocities(&pos).unwrap(),
        full.velocities(&pos).unwrap(),
    );
    assert!(rel_diff(&up, &uf) < 1e-11, "{:e}", rel_diff(&up, &uf));
    let uz: Vec<f64> = uf.chunks(3).map(|u| u[2]).collect();
    assert!(max_abs(&uz) < 1e-11 * max_abs(&uf));
}

#[test]
fn a_large_cell_tends_to_free_space_like_one_over_l() {
    let pos = fiber_positions(8, [0.0, 0.12 + 0.03 + 1.3 * A, 0.0], false);
    let free = System::new(config(None, false, 1e-12)).unwrap();
    let u0 = free.velocities(&pos).unwrap();
    let diffs: Vec<f64> = [4.0, 8.0, 16.0]
        .iter()
        .map(|&l| {
            let cell = Cell::new([[l, 0.0, 0.0], [0.0, l, 0.0], [0.0, 0.0, l]]).unwrap();
            let sys = System::new(config(Some(cell), false, 1e-12)).unwrap();
            rel_diff(&sys.velocities(&pos).unwrap(), &u0)
        })
        .collect();
    // O(1/L): each doubling halves the difference (to within the O(1/L³) terms).
    for w in diffs.windows(2) {
        let ratio = w[1] / w[0];
        assert!((0.4..0.6).contains(&ratio), "{diffs:?}");
    }
}

#[test]
fn a_held_bead_in_a_cubic_cell_with_a_mean_flow_feels_hasimotos_drag() {
    let (a, l) = (0.1, 1.0);
    let u = [0.3, -0.2, 0.1];
    let cell = Cell::new([[l, 0.0, 0.0], [0.0, l, 0.0], [0.0, 0.0, l]]).unwrap();
    let cfg = SystemConfig {
        fibers: vec![fiber(4)],
        obstacle_positions: vec![0.0, 0.0, 0.0],
        obstacle_radii: vec![a],
        flow: Some(FlowField::uniform(&u).unwrap()),
        periodic: Some(PeriodicOptions {
            cell,
            tolerance: 1e-14,
        }),
        ..SystemConfig::default()
    };
    let sys = System::new(cfg).unwrap();
    // 6πηa μ_per = 1 − 2.837297 a/L + (4π/3)(a/L)³ for one RPY bead (tests/periodic.rs).
    let x = a / l;
    let mu = (1.0 - 2.837_297_479_480_619_6 * x + 4.0 * std::f64::consts::PI / 3.0 * x.powi(3))
        / (6.0 * std::f64::consts::PI * a);
    for (c, uc) in u.iter().enumerate() {
        let expected = -uc / mu;
        let got = sys.lambda_inf()[c];
        assert!(
            (got - expected).abs() < 1e-10 * expected.abs(),
            "{c}: {got} {expected}"
        );
    }
}

/// A fiber's velocity at the centre of a growing finite cubic lattice of held spheres in free
/// space tends to a limit (the held spheres screen the disturbance, Brinkman-like), and the
/// velocity in a periodic cell of `M³` spheres (one fiber per cell) tends to the same limit as
/// `M` grows. With one sphere per cell the fiber's images are as many as the spheres and change
/// the answer at O(1) (the k = 0 mode of a concentrated suspension): the cell must hold many
/// posts per fiber for the isolated-fiber limit.
#[test]
fn a_growing_finite_lattice_and_a_growing_periodic_supercell_agree() {
    let (a_post, n_fib) = (0.2, 5);
    let pos = fiber_positions(n_fib, [0.0, 0.0, 0.0], false);
    let base = |op: Vec<f64>, cell: Option<Cell>| SystemConfig {
        fibers: vec![fiber(n_fib)],
        obstacle_radii: vec![a_post; op.len() / 3],
        obstacle_positions: op,
        periodic: cell.map(|cell| PeriodicOptions {
            cell,
            tolerance: 1e-10,
        }),
        ..SystemConfig::default()
    };
    // Spheres at the half-integer points of [−m−1, m+1)³.
    let lattice = |m: i64| {
        let mut op = Vec::new();
        for i in -m - 1..=m {
            for j in -m - 1..=m {
                for k in -m - 1..=m {
                    op.extend([i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5]);
                }
            }
        }
        op
    };
    let velocity = |cfg: SystemConfig| System::new(cfg).unwrap().velocities(&pos).unwrap();
    let finite: Vec<Vec<f64>> = (0..4).map(|m| velocity(base(lattice(m), None))).collect();
    let limit = &finite[3];
    // The finite lattices converge (geometrically): successive differences shrink.
    let steps: Vec<f64> = finite.windows(2).map(|w| rel_diff(&w[0], &w[1])).collect();
    assert!(
        steps[1] < 0.3 * steps[0] && steps[2] < 0.5 * steps[1],
        "{steps:?}"
    );
    // Supercells of M = 2 and 4 spheres a side: M³ spheres, one fiber.
    let cell_diffs: Vec<f64> = [1_i64, 2]
        .iter()
        .map(|&h| {
            let l = 2.0 * h as f64;
            let cell = Cell::new([[l, 0.0, 0.0], [0.0, l, 0.0], [0.0, 0.0, l]]).unwrap();
            rel_diff(&velocity(base(lattice(h - 1), Some(cell))), limit)
        })
        .collect();
    // One sphere per cell (side 1, the sphere at its centre): the fiber's images change the
    // velocity at O(1).
    let unit = Cell::new([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).unwrap();
    let one = rel_diff(&velocity(base(vec![0.5, 0.5, 0.5], Some(unit))), limit);
    eprintln!(
        "finite-lattice steps {steps:?}; against the largest lattice: one sphere per cell \
         {one:.4}, supercells of 2³ and 4³ spheres {cell_diffs:?}"
    );
    assert!(one > 0.1, "{one}");
    // The images' k = 0 effect falls like 1/M³ (8× per doubling), down to the largest finite
    // lattice's own distance from its limit (about its last step).
    assert!(
        cell_diffs[1] < 0.25 * cell_diffs[0] + 2.0 * steps[2],
        "{cell_diffs:?}"
    );
}

fn invalid_name(r: Result<System, FiberError>) -> String {
    match r {
        Err(FiberError::InvalidArgument { name, .. }) => name,
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn scenes_a_cell_cannot_hold_are_refused_by_name() {
    let mut cfg = config(Some(skewed()), false, 1e-10);
    cfg.wall = Some(Wall::new([0.0, -0.5, 0.0], [0.0, 1.0, 0.0]).unwrap());
    assert_eq!(invalid_name(System::new(cfg)), "cell");
    let mut cfg = config(Some(skewed()), false, 1e-10);
    cfg.flow = Some(
        FlowField::linear(
            &[0.0; 3],
            &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            &[0.0; 3],
        )
        .unwrap(),
    );
    assert_eq!(invalid_name(System::new(cfg)), "flow");
    // Thinner than twice the fiber–fiber cutoff 2 × 1.1 × 2a = 0.22.
    let thin = Cell::new([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.2]]).unwrap();
    assert_eq!(
        invalid_name(System::new(config(Some(thin), false, 1e-10))),
        "cell"
    );
    // The post (diameter 0.3) overlaps its image across L_1 = 0.28.
    let narrow = Cell::new([[0.28, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.6]]).unwrap();
    let msg = format!(
        "{:?}",
        System::new(config(Some(narrow), false, 1e-10)).err()
    );
    assert!(msg.contains("overlaps its own image"), "{msg}");
    // A planar state needs a lattice mirror-symmetric about z = 0.
    let tilted = Cell::new([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.13, 0.0, 0.6]]).unwrap();
    assert_eq!(
        invalid_name(System::new(config(Some(tilted), true, 1e-10))),
        "planar"
    );
    // A tolerance outside [1e-15, 0.1].
    let r = System::new(config(Some(skewed()), false, 0.5));
    assert_eq!(invalid_name(r), "ewald_tolerance");
}

#[test]
fn a_post_through_the_whole_depth_of_the_cell_is_accepted() {
    // 4 rings at z spacing √3 a_o in a cell exactly 4 rings deep: the post continues into its
    // images along L_3 (an infinitely deep post), and not across L_1 or L_2.
    let a_o = 0.03;
    let (op, or, _) = rings_obstacle(4, 12, 0.12, 0.12, a_o);
    let depth = 4.0 * 3f64.sqrt() * a_o;
    let cell = Cell::new([
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, depth.max(0.25)],
    ])
    .unwrap();
    let mut cfg = config(Some(cell), false, 1e-10);
    cfg.obstacle_positions = op;
    cfg.obstacle_radii = or;
    let sys = System::new(cfg).unwrap();
    let pos = fiber_positions(8, [0.0, 0.12 + 0.03 + 1.05 * A, 0.0], false);
    assert!(sys.velocities(&pos).unwrap().iter().all(|v| v.is_finite()));
}
