//! Obstacles past dense memory (SPEC §11.3, issue 12): conjugate gradients against the dense
//! Cholesky solve, warm starts, the near-field constraint, memory refusals and option checks.

mod common;

use faer::{Mat, Side};
use fiberrs::constraint::{
    dense_solver_bytes, ConstraintRings, ObstacleConstraint, ObstacleOptions, ObstacleSolver,
};
use fiberrs::elastic::FiberElasticity;
use fiberrs::error::FiberError;
use fiberrs::flow::FlowField;
use fiberrs::iterative::{block_partition, conjugate_gradient, BlockJacobi, CgSettings};
use fiberrs::mobility::Mobility;
use fiberrs::system::{FiberSpec, System, SystemConfig};
use fiberrs::wall::Wall;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Fiber bead radius of Set I, `a = 1/(2 N_F)` with `N_F = 75` (units of `L`).
const A_FIBER: f64 = 1.0 / 150.0;
/// Set I obstacle bead radius `a_O = 0.61 a`.
const A_OBSTACLE: f64 = 0.61 * A_FIBER;

use common::rings_obstacle;

/// The Set I obstacle of `n_rings` rings: a circle of bead-centre width `1/ξ`, `ξ = 7.71`,
/// 50 beads per ring (`Δs/C = 0.02`).
fn set1(n_rings: usize) -> (Vec<f64>, Vec<f64>, Vec<usize>) {
    let r = 0.5 / 7.71;
    rings_obstacle(n_rings, 50, r, r, A_OBSTACLE)
}

fn options(
    solver: ObstacleSolver,
    rings: ConstraintRings,
    ring_sizes: &[usize],
) -> ObstacleOptions {
    ObstacleOptions {
        solver,
        constraint_rings: rings,
        rings: ring_sizes.to_vec(),
        ..ObstacleOptions::default()
    }
}

fn free() -> Mobility {
    Mobility::new(1.0, None).unwrap()
}

/// The dense `M_OO` of a bead set (column-major).
fn dense_matrix(mob: &Mobility, pos: &[f64], rad: &[f64]) -> Mat<f64> {
    let dim = 3 * rad.len();
    let mut buf = vec![0.0; dim * dim];
    mob.fill_self_block(pos, rad, 3, &mut buf);
    Mat::from_fn(dim, dim, |i, j| buf[j * dim + i])
}

fn matvec(m: &Mat<f64>, x: &[f64]) -> Vec<f64> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * x[j]).sum())
        .collect()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    norm(&d) / norm(b)
}

#[test]
fn cg_matches_the_dense_cholesky_solve_on_random_right_hand_sides() {
    let mut rng = SmallRng::seed_from_u64(12);
    // Shapes: Set I rings; an ellipse with unequal radii; a wide thin ring set; one above a wall.
    type Case = (&'static str, Vec<f64>, Vec<f64>, Vec<usize>, Mobility);
    let mut cases: Vec<Case> = Vec::new();
    let (p, r, s) = set1(5);
    cases.push(("set I, 5 rings", p, r, s, free()));
    let (p, mut r, s) = rings_obstacle(4, 40, 0.12, 0.06, 0.006);
    for a in r.iter_mut() {
        *a *= rng.random_range(0.6..1.0);
    }
    cases.push(("ellipse, 4 rings, radii 0.6–1 a_O", p, r, s, free()));
    let (p, r, s) = rings_obstacle(9, 24, 0.05, 0.05, 0.006);
    cases.push(("small circle, 9 rings", p, r, s, free()));
    let (mut p, r, s) = set1(3);
    for c in p.chunks_mut(3) {
        c[2] += 0.05; // the wall at z = 0, obstacle above it
    }
    let wall = Wall::new([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).unwrap();
    cases.push((
        "set I, 3 rings, above a wall",
        p,
        r,
        s,
        Mobility::new(1.0, Some(wall)).unwrap(),
    ));
    for (name, pos, rad, rings, mob) in cases {
        let dense = ObstacleConstraint::with_options(
            &pos,
            &rad,
            mob.clone(),
            &options(ObstacleSolver::Dense, ConstraintRings::All, &rings),
        )
        .unwrap();
        let it_opts = options(ObstacleSolver::Iterative, ConstraintRings::All, &rings);
        let it = ObstacleConstraint::with_options(&pos, &rad, mob.clone(), &it_opts).unwrap();
        let m = dense_matrix(&mob, &pos, &rad);
        let eig = m.self_adjoint_eigenvalues(Side::Lower).unwrap();
        let kappa = eig[eig.len() - 1] / eig[0];
        println!("{name}: κ(M_OO) = {kappa:.1}");
        for _ in 0..3 {
            let b: Vec<f64> = (0..pos.len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let xd = dense.solve(&b).unwrap();
            let xi = it.solve(&b).unwrap();
            // CG's claim, checked with the independent dense matrix.
            let res: Vec<f64> = matvec(&m, &xi).iter().zip(&b).map(|(u, v)| u - v).collect();
            let rr = norm(&res) / norm(&b);
            assert!(rr <= it_opts.tolerance, "{name}: residual {rr:e}");
            // ‖δx‖/‖x‖ ≤ κ ‖r‖/‖b‖ (plus the dense solve's own round-off, κ ε).
            let bound = kappa * (it_opts.tolerance + 1e-14);
            let e = rel_diff(&xi, &xd);
            assert!(
                e <= bound,
                "{name}: error {e:e} > κ tol = {bound:e} (κ = {kappa:.1})"
            );
        }
    }
}

#[test]
fn block_partition_groups_consecutive_rings_of_one_obstacle_up_to_the_cap() {
    let rings: Vec<std::ops::Range<usize>> = vec![0..50, 50..100, 100..150, 150..200, 200..230];
    let owner = [0, 0, 0, 1, 1];
    assert_eq!(
        block_partition(&rings, &owner, 100),
        vec![0..100, 100..150, 150..230]
    );
    // A ring larger than the cap is cut into pieces.
    assert_eq!(
        block_partition(std::slice::from_ref(&(0..250)), &[0], 100),
        vec![0..100, 100..200, 200..250]
    );
}

/// A straight fiber of `n` Set I beads along x at height `y`, in the plane `z = 0`.
fn fiber(n: usize, y: f64) -> (FiberSpec, Vec<f64>) {
    let spec = FiberSpec {
        n_beads: n,
        elasticity: FiberElasticity {
            radius: A_FIBER,
            bending_modulus: 1.0 / 200.0,
            stretching_modulus: 200.0,
        },
        bead_force: [0.0, -1.0 / n as f64, 0.0],
    };
    let x0 = -(n as f64 - 1.0) * A_FIBER;
    let pos = (0..n)
        .flat_map(|i| [x0 + 2.0 * A_FIBER * i as f64, y, 0.0])
        .collect();
    (spec, pos)
}

/// A gently bent fiber just above the Set I obstacle (closest gap about one bead diameter).
fn fiber_near(n: usize) -> (FiberSpec, Vec<f64>) {
    let (spec, mut pos) = fiber(n, 0.5 / 7.71 + A_OBSTACLE + 3.0 * A_FIBER);
    for c in pos.chunks_mut(3) {
        c[1] += 4.0 * c[0] * c[0];
    }
    (spec, pos)
}

fn system(
    obstacle: &(Vec<f64>, Vec<f64>, Vec<usize>),
    spec: FiberSpec,
    opts: ObstacleOptions,
    flow: Option<FlowField>,
) -> System {
    System::new(SystemConfig {
        fibers: vec![spec],
        obstacle_positions: obstacle.0.clone(),
        obstacle_radii: obstacle.1.clone(),
        obstacle: ObstacleOptions {
            rings: obstacle.2.clone(),
            ..opts
        },
        flow,
        ..SystemConfig::default()
    })
    .unwrap()
}

#[test]
fn warm_start_converges_in_fewer_iterations() {
    let obs = set1(5);
    let (spec, pos) = fiber_near(25);
    let opts = options(ObstacleSolver::Iterative, ConstraintRings::All, &[]);
    let warm = system(&obs, spec, opts.clone(), None);
    warm.velocities(&pos).unwrap();
    let cold_iterations = warm.obstacle().mode().stats.last_iterations;
    // A nearby configuration (every bead moved by 1e-3 a): the last solution is a good guess.
    let moved: Vec<f64> = pos
        .iter()
        .enumerate()
        .map(|(k, v)| v + 1e-3 * A_FIBER * ((k % 7) as f64 / 7.0 - 0.5))
        .collect();
    warm.velocities(&moved).unwrap();
    let warm_iterations = warm.obstacle().mode().stats.last_iterations;
    let fresh = system(&obs, spec, opts, None);
    fresh.velocities(&moved).unwrap();
    let fresh_iterations = fresh.obstacle().mode().stats.last_iterations;
    assert!(
        warm_iterations < fresh_iterations && fresh_iterations > 0,
        "warm {warm_iterations}, from zero {fresh_iterations} (first solve {cold_iterations})"
    );
    assert_eq!(warm.obstacle().mode().stats.solves, 2);
}

#[test]
fn iterative_and_dense_fiber_velocities_agree_on_a_15_ring_obstacle() {
    let obs = set1(15);
    let (spec, pos) = fiber_near(31);
    let flow = FlowField::uniform(&[0.0, -0.3, 0.0]).unwrap();
    for flow in [None, Some(flow)] {
        let dense = system(
            &obs,
            spec,
            options(ObstacleSolver::Dense, ConstraintRings::All, &[]),
            flow.clone(),
        );
        let it = system(
            &obs,
            spec,
            options(ObstacleSolver::Iterative, ConstraintRings::All, &[]),
            flow.clone(),
        );
        let mode = it.obstacle().mode();
        assert_eq!(mode.solver, ObstacleSolver::Iterative);
        assert!(mode.preconditioner_blocks >= 2, "{mode:?}");
        let (ud, ui) = (
            dense.velocities(&pos).unwrap(),
            it.velocities(&pos).unwrap(),
        );
        assert!(it.obstacle().mode().stats.last_iterations > 1);
        // CG stops at a relative residual of 1e-11 (the default), so `λ` is good to
        // κ(M_OO)·1e-11 relative (κ = 65–170 on the obstacles of `cg_matches_…`, < 10³ here),
        // and `U_F` — the free velocity minus a correction no larger than it — to the same:
        // below the 1e-8.
        let e = rel_diff(&ui, &ud);
        assert!(
            e < 1e-8,
            "flow {}: relative difference {e:e}",
            flow.is_some()
        );
    }
}

#[test]
fn near_field_effective_mobility_is_ordered_and_exact_with_every_ring() {
    // Constraining more beads can only lower the mobility: for nested near fields
    // K₁ ⊂ K₂ ⊂ all, M_eff(K₁) − M_eff(K₂) and M_eff(K₂) − M_eff(all) are positive
    // semidefinite (Schur complements of one SPD matrix over nested index sets). So the
    // near-field error in the energy norm, Fᵀ(M_eff(K) − M_eff)F = Fᵀ(U_K − U), is ≥ 0 and
    // decreases with K, and vanishes when K covers the obstacle.
    let obs = set1(7);
    let (spec, pos) = fiber_near(15);
    let d = 3 * 15;
    let mut previous: Option<Mat<f64>> = None;
    let exact = system(
        &obs,
        spec,
        options(ObstacleSolver::Dense, ConstraintRings::All, &[]),
        None,
    )
    .effective_mobility(&pos)
    .unwrap();
    let scale = (0..d).map(|i| exact[(i, i)]).fold(0.0, f64::max);
    let mut energy_errors = Vec::new();
    let f: Vec<f64> = (0..d)
        .map(|i| if i % 3 == 1 { -1.0 } else { 0.1 })
        .collect();
    for k in [1, 3, 5, 7] {
        let sys = system(
            &obs,
            spec,
            options(ObstacleSolver::Dense, ConstraintRings::Central(k), &[]),
            None,
        );
        assert_eq!(sys.obstacle().mode().n_near, 50 * k, "K = {k}");
        let mk = sys.effective_mobility(&pos).unwrap();
        let diff = Mat::from_fn(d, d, |i, j| mk[(i, j)] - exact[(i, j)]);
        let low = diff.self_adjoint_eigenvalues(Side::Lower).unwrap()[0];
        assert!(
            low >= -1e-12 * scale,
            "K = {k}: M_K − M_all has eigenvalue {low:e}"
        );
        if let Some(p) = &previous {
            let dd = Mat::from_fn(d, d, |i, j| p[(i, j)] - mk[(i, j)]);
            let low = dd.self_adjoint_eigenvalues(Side::Lower).unwrap()[0];
            assert!(
                low >= -1e-12 * scale,
                "K = {k}: M_(K−2) − M_K has eigenvalue {low:e}"
            );
        }
        // The velocity error from the rhs itself, in the energy norm.
        let fu: f64 = {
            let u = sys.mobility_product(&pos, &f).unwrap();
            let ue = system(
                &obs,
                spec,
                options(ObstacleSolver::Dense, ConstraintRings::All, &[]),
                None,
            )
            .mobility_product(&pos, &f)
            .unwrap();
            f.iter()
                .zip(u.iter().zip(&ue))
                .map(|(f, (a, b))| f * (a - b))
                .sum()
        };
        energy_errors.push(fu);
        previous = Some(mk);
    }
    assert!(
        energy_errors.iter().all(|&e| e >= -1e-13),
        "{energy_errors:?}"
    );
    assert!(
        energy_errors.windows(2).all(|w| w[1] <= w[0] + 1e-13),
        "{energy_errors:?}"
    );
    assert!(
        energy_errors[3].abs() < 1e-12,
        "K = all rings: {energy_errors:?}"
    );
    assert!(
        energy_errors[0] > 1e3 * energy_errors[3].abs(),
        "{energy_errors:?}"
    );
}

#[test]
fn memory_refusal_comes_before_allocation_and_auto_falls_back_to_iterative() {
    let obs = set1(31);
    let n = obs.1.len();
    let dense_bytes = dense_solver_bytes(n);
    // A budget below the dense factorization but above the iterative parts.
    let limit = dense_bytes - 1;
    let tight = |solver| ObstacleOptions {
        dense_memory_limit: limit,
        ..options(solver, ConstraintRings::Auto, &obs.2)
    };
    let e = ObstacleConstraint::with_options(&obs.0, &obs.1, free(), &tight(ObstacleSolver::Dense))
        .unwrap_err();
    match &e {
        FiberError::TooLarge {
            needed_bytes,
            available_bytes,
            ..
        } => {
            assert_eq!(*needed_bytes, dense_bytes);
            assert_eq!(*available_bytes, limit);
        }
        e => panic!("{e}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains(&dense_bytes.to_string()) && msg.contains("dense_memory_limit"),
        "{msg}"
    );
    // Refused before the 4650² factorization: the error carries the sizes above, and the
    // memory refusal happens in `with_options` before any allocation (no wall-clock bound,
    // which a loaded machine would break).
    let auto = ObstacleConstraint::with_options(
        &obs.0,
        &obs.1,
        free(),
        &ObstacleOptions {
            constraint_rings: ConstraintRings::Central(3),
            ..tight(ObstacleSolver::Auto)
        },
    )
    .unwrap();
    let mode = auto.mode();
    assert_eq!(mode.solver, ObstacleSolver::Iterative);
    assert_eq!(mode.constraint_rings, ConstraintRings::Central(3));
    assert_eq!(mode.n_near, 150);
    assert!(mode.preconditioner_blocks >= 2);
    // The iterative parts refused too when even they do not fit.
    let e = ObstacleConstraint::with_options(
        &obs.0,
        &obs.1,
        free(),
        &ObstacleOptions {
            dense_memory_limit: 1 << 20,
            ..tight(ObstacleSolver::Iterative)
        },
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            FiberError::TooLarge {
                available_bytes: 1048576,
                ..
            }
        ) && e.to_string().contains("preconditioner"),
        "{e}"
    );
    // And with ample memory auto stays dense and exact.
    let dense = ObstacleConstraint::with_options(
        &obs.0,
        &obs.1,
        free(),
        &options(ObstacleSolver::Auto, ConstraintRings::Auto, &obs.2),
    );
    let mode = dense.unwrap().mode();
    assert_eq!(
        (mode.solver, mode.constraint_rings),
        (ObstacleSolver::Dense, ConstraintRings::All)
    );
}

#[test]
fn bad_obstacle_options_are_named() {
    let obs = set1(3);
    let base = options(ObstacleSolver::Iterative, ConstraintRings::All, &obs.2);
    let cases: Vec<(ObstacleOptions, &str)> = vec![
        (
            ObstacleOptions {
                tolerance: 0.0,
                ..base.clone()
            },
            "solver_tolerance",
        ),
        (
            ObstacleOptions {
                tolerance: f64::NAN,
                ..base.clone()
            },
            "solver_tolerance",
        ),
        (
            ObstacleOptions {
                tolerance: 1.5,
                ..base.clone()
            },
            "solver_tolerance",
        ),
        (
            ObstacleOptions {
                max_iterations: 0,
                ..base.clone()
            },
            "solver_max_iterations",
        ),
        (
            ObstacleOptions {
                dense_memory_limit: 0,
                ..base.clone()
            },
            "dense_memory_limit",
        ),
        (
            ObstacleOptions {
                constraint_rings: ConstraintRings::Central(0),
                ..base.clone()
            },
            "constraint_rings",
        ),
        (
            ObstacleOptions {
                rings: vec![50, 50, 49],
                ..base.clone()
            },
            "obstacle_rings",
        ),
        (
            ObstacleOptions {
                rings: vec![150, 0],
                ..base.clone()
            },
            "obstacle_rings",
        ),
        (
            ObstacleOptions {
                ring_obstacle: vec![0, 1],
                ..base.clone()
            },
            "obstacle_ring_obstacle",
        ),
    ];
    for (o, name) in cases {
        let e = ObstacleConstraint::with_options(&obs.0, &obs.1, free(), &o).unwrap_err();
        assert!(
            matches!(&e, FiberError::InvalidArgument { name: n, .. } if n == name),
            "{name}: {e}"
        );
    }
}

#[test]
fn a_solve_that_does_not_converge_is_a_named_failure_with_its_residual() {
    let obs = set1(5);
    let (spec, pos) = fiber_near(15);
    let opts = ObstacleOptions {
        max_iterations: 1,
        ..options(ObstacleSolver::Iterative, ConstraintRings::All, &[])
    };
    let sys = system(&obs, spec, opts.clone(), None);
    let e = sys.velocities(&pos).unwrap_err();
    match &e {
        FiberError::SolverNotConverged {
            iterations,
            residual,
            tolerance,
            what,
        } => {
            assert_eq!(*iterations, 1);
            assert!(*residual > *tolerance && residual.is_finite(), "{e}");
            assert!(what.contains("fiber"), "{what}");
        }
        e => panic!("{e}"),
    }
    assert!(e.to_string().contains("did not converge"), "{e}");
    // The flow response at construction fails the same way (no system is built).
    let flow = FlowField::uniform(&[0.0, -1.0, 0.0]).unwrap();
    let r = System::new(SystemConfig {
        fibers: vec![spec],
        obstacle_positions: obs.0.clone(),
        obstacle_radii: obs.1.clone(),
        obstacle: opts,
        flow: Some(flow),
        ..SystemConfig::default()
    });
    assert!(
        matches!(r, Err(FiberError::SolverNotConverged { .. })),
        "{r:?}"
    );
}

#[test]
fn cg_is_bit_identical_for_any_thread_count() {
    let obs = set1(9);
    let mob = free();
    let blocks = block_partition(
        &(0..9).map(|r| 50 * r..50 * r + 50).collect::<Vec<_>>(),
        &[0; 9],
        100,
    );
    let mut rng = SmallRng::seed_from_u64(5);
    let b: Vec<f64> = (0..obs.0.len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let solve = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let pc = BlockJacobi::new(&mob, &obs.0, &obs.1, &blocks).unwrap();
            let mut beads = mob
                .beads("o", &obs.0, &obs.1, &vec![0.0; obs.0.len()])
                .unwrap();
            let mut x = vec![0.0; b.len()];
            let out = conjugate_gradient(
                "test",
                &mob,
                &mut beads,
                &pc,
                &b,
                &mut x,
                CgSettings {
                    tolerance: 1e-10,
                    max_iterations: 500,
                },
            )
            .unwrap();
            (x, out)
        })
    };
    let (x1, o1) = solve(1);
    let (x3, o3) = solve(3);
    assert_eq!(o1, o3);
    assert!(x1.iter().zip(&x3).all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn central_rings_of_each_obstacle_are_chosen_and_lattices_couple() {
    // Two 5-ring posts side by side: K = 3 takes the 3 middle rings of each.
    let one = set1(5);
    let mut pos = one.0.clone();
    pos.extend(one.0.chunks(3).flat_map(|c| [c[0] + 0.3, c[1], c[2]]));
    let rad = [one.1.clone(), one.1.clone()].concat();
    let opts = ObstacleOptions {
        rings: vec![50; 10],
        ring_obstacle: vec![0, 0, 0, 0, 0, 1, 1, 1, 1, 1],
        ..options(ObstacleSolver::Dense, ConstraintRings::Central(3), &[])
    };
    let c = ObstacleConstraint::with_options(&pos, &rad, free(), &opts).unwrap();
    assert_eq!(c.mode().n_near, 300);
    // Central rings: |z| ≤ √3 a_O, and every response is zero on the outer rings.
    let (spec, fpos) = fiber_near(9);
    let fb = free()
        .beads("positions", &fpos, &[A_FIBER; 9], &vec![0.1; 27])
        .unwrap();
    let (mut w, mut s) = (Vec::new(), Vec::new());
    c.constraint_response(&fb, &mut w, &mut s).unwrap();
    let _ = spec;
    for (i, p) in pos.chunks(3).enumerate() {
        let central = p[2].abs() <= 3f64.sqrt() * A_OBSTACLE * 1.0001;
        let nonzero = w[3 * i..3 * i + 3].iter().any(|&v| v != 0.0);
        assert_eq!(central, nonzero, "bead {i} at z = {}", p[2]);
    }
}
