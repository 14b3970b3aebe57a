//! One mobility interface for free space and a wall (SPEC §1, §11.2): the matrix-free products
//! and the dense blocks of [`Mobility`] against the dense matrices of `rpy` and `wall`.

use fiberrs::mobility::Mobility;
use fiberrs::rpy::rpy_matrix;
use fiberrs::wall::{rpy_wall_matrix, Wall};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Sums of a few hundred terms of size O(1/a): round-off, relative to the largest entry.
const ROUND_OFF: f64 = 1e-12;

/// `n` polydisperse beads, some closer to the wall `z = 0` than their radius, some overlapping.
fn beads(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = SmallRng::seed_from_u64(seed);
    let radii: Vec<f64> = (0..n).map(|_| rng.random_range(0.05..0.2)).collect();
    let pos = (0..n)
        .flat_map(|_| {
            [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(0.02..1.0),
            ]
        })
        .collect();
    (pos, radii)
}

fn dense_times(m: &[f64], f: &[f64]) -> Vec<f64> {
    let dim = f.len();
    (0..dim)
        .map(|r| (0..dim).map(|c| m[r * dim + c] * f[c]).sum())
        .collect()
}

fn assert_close(got: &[f64], want: &[f64], what: &str) {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= ROUND_OFF * scale,
            "{what}: entry {k} is {g}, the dense matrix gives {w}"
        );
    }
}

/// Products and blocks of `n` beads against the dense matrix (`n ≥ 400` takes the parallel,
/// tiled paths of the products).
fn check(wall: Option<Wall>, seed: u64, n: usize) {
    let eta = 0.8;
    let mob = Mobility::new(eta, wall).unwrap();
    let (pos, rad) = beads(n, seed);
    let dense = match &wall {
        None => rpy_matrix(&pos, &rad, eta).unwrap(),
        Some(w) => rpy_wall_matrix(&pos, &rad, eta, w).unwrap(),
    };
    let mut rng = SmallRng::seed_from_u64(seed + 1);
    let f: Vec<f64> = (0..pos.len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let b = mob.beads("positions", &pos, &rad, &f).unwrap();
    let mut u = vec![0.0; pos.len()];
    mob.sym_matvec(&b, &mut u);
    assert_close(&u, &dense_times(&dense, &f), "sym_matvec");

    // Targets 0..3n/8, the rest sources: the off-diagonal block of the dense matrix.
    let (nt, dim) = (3 * n / 8, pos.len());
    let tgt = mob
        .beads("targets", &pos[..3 * nt], &rad[..nt], &vec![0.0; 3 * nt])
        .unwrap();
    let src = mob
        .beads("sources", &pos[3 * nt..], &rad[nt..], &f[3 * nt..])
        .unwrap();
    let mut ut = vec![0.0; 3 * nt];
    mob.rect_matvec(&tgt, &src, &mut ut);
    let want: Vec<f64> = (0..3 * nt)
        .map(|r| (3 * nt..dim).map(|c| dense[r * dim + c] * f[c]).sum())
        .collect();
    assert_close(&ut, &want, "rect_matvec");

    // Dense self block (3 components) and rectangular block, column-major.
    let mut selfb = vec![0.0; dim * dim];
    mob.fill_self_block(&pos, &rad, 3, &mut selfb);
    let transposed: Vec<f64> = (0..dim * dim)
        .map(|k| selfb[(k % dim) * dim + k / dim])
        .collect();
    assert_close(&transposed, &dense, "fill_self_block");
    let rows = 3 * nt;
    let cols = dim - rows;
    let mut rect = vec![0.0; rows * cols];
    mob.fill_block(
        &pos[..rows],
        &rad[..nt],
        3,
        &pos[rows..],
        &rad[nt..],
        3,
        &mut rect,
        rows,
    );
    for c in 0..cols {
        for r in 0..rows {
            let want = dense[r * dim + rows + c];
            assert!((rect[c * rows + r] - want).abs() <= ROUND_OFF * want.abs().max(1.0));
        }
    }
}

#[test]
fn free_space_products_and_blocks_match_the_dense_matrix() {
    check(None, 3, 40);
}

#[test]
fn wall_products_and_blocks_match_the_dense_rotne_prager_blake_matrix() {
    // Polydisperse beads (radii 0.05–0.2), overlapping, some closer to the wall than their
    // radius (heights from 0.02): the floor, and tilted walls below every bead.
    for n in [40, 400] {
        check(
            Some(Wall::new([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]).unwrap()),
            5,
            n,
        );
        check(
            Some(Wall::new([0.0, 0.0, -3.0], [0.3, -0.2, 1.0]).unwrap()),
            7,
            n,
        );
        // Steeply tilted, the wall plane within the bead cloud: beads below it are moved up.
        let wall = Wall::new([0.0, 0.0, 0.0], [-1.0, 2.0, 0.5]).unwrap();
        let (pos, rad) = beads(n, 11);
        let lifted = lift_above(&wall, &pos, &rad);
        let mob = Mobility::new(1.3, Some(wall)).unwrap();
        compare_with_dense(&mob, &wall, &lifted, &rad, 12);
    }
}

/// The beads moved along the wall normal so that each centre is at a height between 0.1 and
/// 1.1 of its radius (some below one radius, none below the wall).
fn lift_above(wall: &Wall, pos: &[f64], rad: &[f64]) -> Vec<f64> {
    let nv = wall.normal();
    let mut out = pos.to_vec();
    for (i, &a) in rad.iter().enumerate() {
        let r = [pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]];
        let target = a * (0.1 + (i % 11) as f64 / 10.0);
        let dh = target - wall.height(&r);
        for c in 0..3 {
            out[3 * i + c] += dh * nv[c];
        }
    }
    out
}

/// `sym_matvec` and `rect_matvec` against the dense matrix.
fn compare_with_dense(mob: &Mobility, wall: &Wall, pos: &[f64], rad: &[f64], seed: u64) {
    let dense = rpy_wall_matrix(pos, rad, mob.viscosity(), wall).unwrap();
    let mut rng = SmallRng::seed_from_u64(seed);
    let f: Vec<f64> = (0..pos.len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let b = mob.beads("positions", pos, rad, &f).unwrap();
    let mut u = vec![0.0; pos.len()];
    mob.sym_matvec(&b, &mut u);
    assert_close(&u, &dense_times(&dense, &f), "sym_matvec");
    let (nt, dim) = (rad.len() / 3, pos.len());
    let tgt = mob
        .beads("targets", &pos[..3 * nt], &rad[..nt], &vec![0.0; 3 * nt])
        .unwrap();
    let src = mob
        .beads("sources", &pos[3 * nt..], &rad[nt..], &f[3 * nt..])
        .unwrap();
    let mut ut = vec![0.0; 3 * nt];
    mob.rect_matvec(&tgt, &src, &mut ut);
    let want: Vec<f64> = (0..3 * nt)
        .map(|r| (3 * nt..dim).map(|c| dense[r * dim + c] * f[c]).sum())
        .collect();
    assert_close(&ut, &want, "rect_matvec");
}

#[test]
fn beads_below_the_wall_are_refused_naming_the_set() {
    let mob = Mobility::new(1.0, Some(Wall::new([0.0; 3], [0.0, 0.0, 1.0]).unwrap())).unwrap();
    let e = mob
        .beads("obstacle_positions", &[0.0, 0.0, -0.1], &[0.1], &[0.0; 3])
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("obstacle_positions: bead 0 is at height"),
        "{e}"
    );
}
