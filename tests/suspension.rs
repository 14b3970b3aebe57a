//! Several fibers (SPEC §11.4): the block Jacobian of touching-fiber clusters against the dense
//! one, the automatic choice, fiber contacts over frames, and the integrator with block LUs.

use std::f64::consts::PI;
use std::ops::ControlFlow;

use fiberrs::elastic::FiberElasticity;
use fiberrs::integrator::{integrate, BdfOptions, Observer, Outcome, StepInfo, StiffOde};
use fiberrs::suspension::{
    JacobianBlocks, JacobianCoupling, AUTO_BLOCKS_MIN_DOF, AUTO_BLOCKS_MIN_FIBERS,
};
use fiberrs::system::{FiberSpec, Pair, System, SystemConfig};

const N_BEADS: usize = 12;

fn radius() -> f64 {
    1.0 / (2.0 * N_BEADS as f64)
}

/// A straight horizontal fiber of `N_BEADS` touching beads with its first bead at `(x0, y0)`.
fn fiber_at(x0: f64, y0: f64) -> Vec<f64> {
    let a = radius();
    (0..N_BEADS)
        .flat_map(|i| [x0 + 2.0 * a * i as f64, y0, 0.0])
        .collect()
}

/// Four fibers above a ring obstacle (60 beads of radius `2a`, radius 0.4, centred at the
/// origin): fibers 0 and 1 stacked `2.05 a` apart (within the cutoff `2.2 a`: one cluster),
/// fibers 2 and 3 far from them and from each other.
fn scene(jacobian: JacobianCoupling, planar: bool) -> (System, Vec<f64>) {
    scene_with_range(jacobian, planar, f64::INFINITY)
}

fn scene_with_range(jacobian: JacobianCoupling, planar: bool, range: f64) -> (System, Vec<f64>) {
    let (cfg, pos) = scene_config(jacobian, planar, range);
    (System::new(cfg).unwrap(), pos)
}

fn scene_config(jacobian: JacobianCoupling, planar: bool, range: f64) -> (SystemConfig, Vec<f64>) {
    let a = radius();
    let b = 1.0 / 200.0;
    let ao = 2.0 * a;
    let opos: Vec<f64> = (0..60)
        .flat_map(|k| {
            let t = 2.0 * PI * k as f64 / 60.0;
            [0.4 * t.sin(), 0.4 * t.cos(), 0.0]
        })
        .collect();
    let fiber = FiberSpec {
        n_beads: N_BEADS,
        elasticity: FiberElasticity {
            radius: a,
            bending_modulus: b,
            stretching_modulus: 4.0 * b / (a * a),
        },
        bead_force: [0.0, -1.0 / N_BEADS as f64, 0.0],
    };
    let cfg = SystemConfig {
        fibers: vec![fiber; 4],
        obstacle_radii: vec![ao; 60],
        obstacle_positions: opos,
        planar,
        jacobian,
        block_obstacle_range: range,
        ..SystemConfig::default()
    };
    let mut pos = fiber_at(-0.45, 0.6);
    pos.extend(fiber_at(-0.45, 0.6 + 2.05 * a));
    pos.extend(fiber_at(1.5, 0.3));
    pos.extend(fiber_at(-2.5, 1.0));
    (cfg, pos)
}

#[test]
fn auto_picks_blocks_for_many_fibers_only() {
    let auto = JacobianCoupling::Auto;
    assert_eq!(
        auto.resolve(AUTO_BLOCKS_MIN_FIBERS, AUTO_BLOCKS_MIN_DOF),
        JacobianCoupling::Blocks
    );
    assert_eq!(
        auto.resolve(AUTO_BLOCKS_MIN_FIBERS - 1, 10 * AUTO_BLOCKS_MIN_DOF),
        JacobianCoupling::Dense
    );
    assert_eq!(
        auto.resolve(100, AUTO_BLOCKS_MIN_DOF - 1),
        JacobianCoupling::Dense
    );
    assert_eq!(
        JacobianCoupling::Dense.resolve(100, 1 << 20),
        JacobianCoupling::Dense
    );
    assert_eq!(
        JacobianCoupling::Blocks.resolve(1, 3),
        JacobianCoupling::Blocks
    );
    for c in [
        JacobianCoupling::Auto,
        JacobianCoupling::Dense,
        JacobianCoupling::Blocks,
    ] {
        assert_eq!(JacobianCoupling::from_name(c.name()), Some(c));
    }
    assert_eq!(JacobianCoupling::from_name("sparse"), None);
    // The 4 × 12-bead scene has 96 planar entries: auto stays dense.
    let (sys, _) = scene(JacobianCoupling::Auto, true);
    assert_eq!(sys.jacobian_coupling(), JacobianCoupling::Dense);
}

#[test]
fn block_jacobian_is_the_dense_one_inside_the_cluster_blocks() {
    for planar in [true, false] {
        let (dense, pos) = scene(JacobianCoupling::Dense, planar);
        let (blocks, _) = scene(JacobianCoupling::Blocks, planar);
        assert_eq!(
            blocks.jacobian_clusters(&pos).unwrap(),
            vec![vec![0, 1], vec![2], vec![3]]
        );
        assert_eq!(
            dense.jacobian_clusters(&pos).unwrap(),
            vec![vec![0, 1, 2, 3]]
        );
        let y = dense.state_from_positions(&pos).unwrap();
        let n = dense.n_dof();
        let jd = dense.jacobian_col_major(&y).unwrap();
        let jb = blocks.jacobian_blocks(&y).unwrap();
        assert_eq!(jb.groups.len(), 3);
        let scale = jd.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let mut inside = vec![false; n * n];
        jb.scatter(|r, c, v| {
            inside[c * n + r] = true;
            let d = jd[c * n + r];
            assert!(
                (v - d).abs() <= 1e-12 * scale,
                "J[{r}][{c}]: blocks {v} vs dense {d} (planar {planar})"
            );
        });
        // Left out: the hydrodynamic coupling between clusters, small but not zero.
        let outside = (0..n * n)
            .filter(|&k| !inside[k])
            .map(|k| jd[k].abs())
            .fold(0.0, f64::max);
        assert!(
            outside > 0.0 && outside < 0.05 * scale,
            "{outside} vs {scale}"
        );
        // The dense fill of the blocks is the block matrix itself.
        let full = blocks.jacobian_col_major(&y).unwrap();
        for k in 0..n * n {
            let expect = if inside[k] { jd[k] } else { 0.0 };
            assert!((full[k] - expect).abs() <= 1e-12 * scale);
        }
    }
}

#[test]
fn near_obstacle_blocks_approximate_the_held_mobility() {
    // Range 0.5 L: the stacked pair (0.1 L above the ring) keeps the ring's upper beads only;
    // fibers 2 and 3 (farther than 0.5 L from every ring bead) get their free mobility.
    let (exact, pos) = scene(JacobianCoupling::Blocks, true);
    let (local, _) = scene_with_range(JacobianCoupling::Blocks, true, 0.5);
    let y = exact.state_from_positions(&pos).unwrap();
    let je = exact.jacobian_blocks(&y).unwrap();
    let jl = local.jacobian_blocks(&y).unwrap();
    assert_eq!(je.groups, jl.groups);
    for (b, (ve, vl)) in je.values.iter().zip(&jl.values).enumerate() {
        let scale = ve.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let diff = ve
            .iter()
            .zip(vl)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // The far beads' share of the obstacle correction: a few per cent of the block.
        assert!(diff < 0.1 * scale, "block {b}: {diff} vs {scale}");
        assert!(diff > 0.0, "block {b} is unchanged");
    }
    let (bad, _) = scene_config(JacobianCoupling::Blocks, true, 0.0);
    let err = System::new(bad).unwrap_err().to_string();
    assert!(err.contains("block_obstacle_range"), "{err}");
}

#[test]
fn fiber_contacts_over_frames_are_the_touching_pairs() {
    let (sys, pos) = scene(JacobianCoupling::Blocks, true);
    assert_eq!(sys.touching_fibers(&pos).unwrap(), vec![(0, 1)]);
    // Second frame: fiber 1 moved away, fiber 3 onto fiber 2.
    let a = radius();
    let mut apart = pos.clone();
    for i in N_BEADS..2 * N_BEADS {
        apart[3 * i + 1] += 1.0;
    }
    for i in 3 * N_BEADS..4 * N_BEADS {
        apart[3 * i] = pos[3 * (i - N_BEADS)];
        apart[3 * i + 1] = pos[3 * (i - N_BEADS) + 1] + 2.1 * a;
    }
    let mut frames = pos.clone();
    frames.extend(&apart);
    let flags = sys.fiber_contacts_frames(&frames).unwrap();
    assert_eq!(flags.len(), 2 * 16);
    let on = |f: usize| -> Vec<(usize, usize)> {
        (0..16)
            .filter(|&k| flags[16 * f + k])
            .map(|k| (k / 4, k % 4))
            .collect()
    };
    assert_eq!(on(0), vec![(0, 1), (1, 0)]);
    assert_eq!(on(1), vec![(2, 3), (3, 2)]);
    assert!(sys.fiber_contacts_frames(&frames[1..]).is_err());
    // The closest pair of the first frame is the stacked fibers' (r/σ = 1.025).
    let report = sys.contact_report(&pos).unwrap();
    let (i, pair) = report.closest.unwrap();
    let Pair::Fiber(j) = pair else {
        panic!("closest pair {pair:?}")
    };
    assert!(i < N_BEADS && (N_BEADS..2 * N_BEADS).contains(&j));
    assert!((report.min_distance_ratio - 1.025).abs() < 1e-9);
}

struct Last(Vec<f64>);

impl Observer for Last {
    fn frame(&mut self, _k: usize, _t: f64, y: &[f64]) -> ControlFlow<()> {
        self.0 = y.to_vec();
        ControlFlow::Continue(())
    }
    fn step(&mut self, _info: &StepInfo) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

#[test]
fn block_newton_gives_the_dense_trajectory_to_the_tolerance() {
    // The stacked pair settles in contact onto the obstacle; the others fall free. The
    // Jacobian only steers Newton, so the two runs differ by the integration error alone:
    // both are within a few rtol-scaled local errors of each other (bound 100 rtol L).
    let rtol = 1e-7;
    let opts = BdfOptions {
        rtol,
        atol: 1e-9,
        max_step: f64::INFINITY,
    };
    let mut ends = Vec::new();
    for coupling in [JacobianCoupling::Dense, JacobianCoupling::Blocks] {
        let (sys, pos) = scene(coupling, true);
        let y0 = sys.state_from_positions(&pos).unwrap();
        let mut last = Last(Vec::new());
        let run = integrate(&sys, &y0, 0.0, 1.5, &[1.5], &opts, &mut last).unwrap();
        assert_eq!(run.outcome, Outcome::Completed);
        ends.push(last.0);
    }
    let diff = ends[0]
        .iter()
        .zip(&ends[1])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(diff < 100.0 * rtol, "max |dense - blocks| = {diff}");
}

/// The system with a Jacobian refresh after slow convergence that always pays (so that the
/// refresh decisions do not depend on the block sizes), its block Jacobian handed to the
/// integrator as blocks or, with `whole`, as one dense block (zeros outside the clusters):
/// the same Newton matrix, formed and factorized whole, and the same co-rotated solves.
struct AlwaysRefreshed<'a> {
    sys: &'a System,
    whole: bool,
}

impl StiffOde for AlwaysRefreshed<'_> {
    fn n_dof(&self) -> usize {
        self.sys.n_dof()
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> fiberrs::Result<()> {
        self.sys.rhs(y, out)
    }
    fn jacobian_col_major(&self, y: &[f64]) -> fiberrs::Result<Vec<f64>> {
        self.sys.jacobian_col_major(y)
    }
    fn jacobian_blocks(&self, y: &[f64]) -> fiberrs::Result<JacobianBlocks> {
        if self.whole {
            let n = self.n_dof();
            Ok(JacobianBlocks {
                n,
                groups: vec![(0..n).collect()],
                values: vec![self.sys.jacobian_col_major(y)?],
            })
        } else {
            self.sys.jacobian_blocks(y)
        }
    }
    fn tangents(&self, y: &[f64], out: &mut Vec<f64>) -> Option<usize> {
        StiffOde::tangents(self.sys, y, out)
    }
    fn rhs_work(&self) -> f64 {
        f64::INFINITY
    }
}

#[test]
fn block_newton_solves_the_dense_newton_system_of_the_blocks() {
    // Same system, same (block-diagonal) Jacobian: factorized block by block, or as one
    // dense matrix. The Newton iterates then agree to round-off, and so do the trajectories.
    let rtol = 1e-7;
    let opts = BdfOptions {
        rtol,
        atol: 1e-9,
        max_step: f64::INFINITY,
    };
    let (sys, pos) = scene(JacobianCoupling::Blocks, true);
    assert_eq!(sys.jacobian_clusters(&pos).unwrap().len(), 3);
    let y0 = sys.state_from_positions(&pos).unwrap();
    let mut block = Last(Vec::new());
    let blocks = AlwaysRefreshed {
        sys: &sys,
        whole: false,
    };
    let rb = integrate(&blocks, &y0, 0.0, 1.5, &[1.5], &opts, &mut block).unwrap();
    let mut dense = Last(Vec::new());
    let whole = AlwaysRefreshed {
        sys: &sys,
        whole: true,
    };
    let rd = integrate(&whole, &y0, 0.0, 1.5, &[1.5], &opts, &mut dense).unwrap();
    assert_eq!(rb.outcome, Outcome::Completed);
    assert_eq!(rd.outcome, Outcome::Completed);
    let diff = block
        .0
        .iter()
        .zip(&dense.0)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "steps {} vs {}, LUs {} vs {}, max diff {diff:e}",
        rb.stats.n_steps, rd.stats.n_steps, rb.stats.n_lu, rd.stats.n_lu
    );
    assert!(
        diff < 1e-3 * rtol,
        "max |blocks - dense of blocks| = {diff}"
    );
}

/// The Jacobian's `M_eff` is reused while every bead stays within the reuse distance of the
/// positions it was computed at, and recomputed once one leaves it, however small each step in
/// between. (Regression: the reference positions moved with every reuse, so `M_eff` was never
/// refreshed while the Jacobian was evaluated often enough; the paper-like run took 53,844 BDF
/// steps instead of 3,212.)
#[test]
fn reused_mobility_is_measured_from_where_it_was_computed() {
    for jacobian in [JacobianCoupling::Dense, JacobianCoupling::Blocks] {
        let (mut cfg, y0) = scene_config(jacobian, false, f64::INFINITY);
        let r = 0.01;
        cfg.mobility_reuse_distance = r;
        let cached = System::new(cfg.clone()).unwrap();
        let fresh_at = |y: &[f64]| {
            let mut c = cfg.clone();
            c.mobility_reuse_distance = 0.0;
            System::new(c).unwrap().jacobian_col_major(y).unwrap()
        };
        let shifted =
            |dx: f64| -> Vec<f64> { y0.chunks(3).flat_map(|p| [p[0] + dx, p[1], p[2]]).collect() };
        assert_eq!(cached.jacobian_col_major(&y0).unwrap(), fresh_at(&y0));
        let y1 = shifted(0.6 * r); // within r of y0: M_eff(y0) reused
        assert_ne!(cached.jacobian_col_major(&y1).unwrap(), fresh_at(&y1));
        let y2 = shifted(1.2 * r); // 0.6 r from y1 but 1.2 r from y0: recomputed
        assert_eq!(cached.jacobian_col_major(&y2).unwrap(), fresh_at(&y2));
    }
}
