//! The Rust-native BDF integrator (`fiberrs::integrator`): accuracy against exact solutions,
//! frames by interpolation, the step bound, stops, failures and argument checks; and on a
//! fiber [`System`], self-convergence and the evaluation failures of the core.

use std::ops::ControlFlow;

use fiberrs::constraint::{ObstacleOptions, ObstacleSolver};
use fiberrs::elastic::FiberElasticity;
use fiberrs::integrator::{
    integrate, BdfOptions, BdfRun, Failure, Observer, Outcome, StepInfo, StiffOde,
};
use fiberrs::suspension::{ActionBlock, JacobianAction};
use fiberrs::system::{FiberSpec, System, SystemConfig};
use fiberrs::{FiberError, Result};

/// `dy/dt = −λ ∘ y`: stiff (rates 1 to 1e6 per unit time), exact solution `y0 e^{−λt}`.
struct Decay {
    rates: Vec<f64>,
    /// `f` fails with a non-finite error once `y[0]` falls below this.
    fail_below: f64,
}

impl StiffOde for Decay {
    fn n_dof(&self) -> usize {
        self.rates.len()
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        if y[0] < self.fail_below {
            return Err(FiberError::NonFinite {
                what: "injected".into(),
                detail: String::new(),
            });
        }
        for ((o, &v), &l) in out.iter_mut().zip(y).zip(&self.rates) {
            *o = -l * v;
        }
        Ok(())
    }
    fn jacobian_col_major(&self, _y: &[f64]) -> Result<Vec<f64>> {
        let n = self.rates.len();
        let mut j = vec![0.0; n * n];
        for (i, &l) in self.rates.iter().enumerate() {
            j[i * n + i] = -l;
        }
        Ok(j)
    }
}

/// `dy/dt = y²`, `y(0) = 1`: `y = 1/(1 − t)` blows up at `t = 1`.
struct BlowUp;

impl StiffOde for BlowUp {
    fn n_dof(&self) -> usize {
        1
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        out[0] = y[0] * y[0];
        Ok(())
    }
    fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>> {
        Ok(vec![2.0 * y[0]])
    }
}

/// A stiff rotor: `dp/dt = ω ẑ × p − k (|p| − 1) p̂` in the plane. Exact solution in polar
/// coordinates `r = 1 + (r₀ − 1) e^{−kt}`, `θ = θ₀ + ω t`. Its one stiff direction (radial,
/// rate `k`) turns with the point, and `f(R p) = R f(p)` for any rotation `R`, so a Jacobian
/// co-rotated from an earlier state is the exact one at the same radius. With `frames`, it
/// reports the point's tangent `ẑ × p̂` (co-rotated Newton solves); without, none.
struct Rotor {
    omega: f64,
    k: f64,
    frames: bool,
}

impl StiffOde for Rotor {
    fn n_dof(&self) -> usize {
        2
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        let r = y[0].hypot(y[1]);
        let s = self.k * (r - 1.0) / r;
        out[0] = -self.omega * y[1] - s * y[0];
        out[1] = self.omega * y[0] - s * y[1];
        Ok(())
    }
    fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>> {
        // ω [ẑ×] − k [(1 − 1/r) I + p̂ p̂ᵀ / r]
        let r = y[0].hypot(y[1]);
        let (ux, uy) = (y[0] / r, y[1] / r);
        let d = 1.0 - 1.0 / r;
        let j = |a: usize, b: usize| {
            let u = [ux, uy];
            let rot = [[0.0, -self.omega], [self.omega, 0.0]][a][b];
            rot - self.k * (if a == b { d } else { 0.0 } + u[a] * u[b] / r)
        };
        Ok(vec![j(0, 0), j(1, 0), j(0, 1), j(1, 1)])
    }
    fn tangents(&self, y: &[f64], out: &mut Vec<f64>) -> Option<usize> {
        if !self.frames {
            return None;
        }
        let r = y[0].hypot(y[1]);
        out.clear();
        out.extend_from_slice(&[-y[1] / r, y[0] / r, 0.0]);
        Some(2)
    }
}

/// Records frames and step times; stops at frame `stop_at`.
#[derive(Default)]
struct Recorder {
    frames: Vec<(usize, f64, Vec<f64>)>,
    steps: Vec<StepInfo>,
    stop_at: Option<usize>,
}

impl Observer for Recorder {
    fn frame(&mut self, k: usize, t: f64, y: &[f64]) -> ControlFlow<()> {
        self.frames.push((k, t, y.to_vec()));
        if self.stop_at == Some(k) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
    fn step(&mut self, info: &StepInfo) -> ControlFlow<()> {
        self.steps.push(*info);
        ControlFlow::Continue(())
    }
}

fn options(rtol: f64, atol: f64) -> BdfOptions {
    BdfOptions {
        rtol,
        atol,
        max_step: f64::INFINITY,
    }
}

fn decay() -> Decay {
    Decay {
        rates: vec![1.0, 1e3, 1e6],
        fail_below: f64::NEG_INFINITY,
    }
}

fn run(
    ode: &impl StiffOde,
    y0: &[f64],
    t_end: f64,
    frames: &[f64],
    opts: &BdfOptions,
) -> (BdfRun, Recorder) {
    let mut rec = Recorder::default();
    let out = integrate(ode, y0, 0.0, t_end, frames, opts, &mut rec).unwrap();
    (out, rec)
}

/// Largest error of the recorded frames against `y0 e^{−λt}`, relative to the scale the
/// error control uses, `rtol |y0| + atol`.
fn decay_error(rec: &Recorder, ode: &Decay, y0: &[f64], opts: &BdfOptions) -> f64 {
    let mut worst = 0.0f64;
    for (_, t, y) in &rec.frames {
        for ((v, &l), &v0) in y.iter().zip(&ode.rates).zip(y0) {
            let exact = v0 * (-l * t).exp();
            worst = worst.max((v - exact).abs() / (opts.rtol * v0.abs() + opts.atol));
        }
    }
    worst
}

#[test]
fn stiff_decay_is_accurate_to_the_tolerance() {
    let ode = decay();
    let y0 = [1.0, 2.0, 3.0];
    let frames: Vec<f64> = (0..=20).map(|k| 0.25 * k as f64).collect();
    for rtol in [1e-4, 1e-6, 1e-8] {
        let opts = options(rtol, 1e-12);
        let (out, rec) = run(&ode, &y0, 5.0, &frames, &opts);
        assert_eq!(out.outcome, Outcome::Completed);
        assert_eq!(rec.frames.len(), frames.len());
        // The error per step is held to rtol |y| + atol; on a dissipative linear problem the
        // global error stays within a few of those (no growth mode amplifies it).
        let err = decay_error(&rec, &ode, &y0, &opts);
        assert!(err < 10.0, "rtol {rtol}: error {err} tolerances");
        // Stiffness handled implicitly: nowhere near 1e6 × 5 steps.
        assert!(out.stats.n_steps < 2000, "{} steps", out.stats.n_steps);
    }
}

#[test]
fn the_error_falls_with_the_tolerance() {
    let ode = decay();
    let y0 = [1.0, 2.0, 3.0];
    let frames = [1.0, 2.0, 4.0];
    let abs_error = |rtol: f64| {
        let opts = options(rtol, 1e-14);
        let (_, rec) = run(&ode, &y0, 4.0, &frames, &opts);
        decay_error(&rec, &ode, &y0, &opts) * rtol
    };
    let (coarse, fine) = (abs_error(1e-5), abs_error(1e-8));
    assert!(
        fine < coarse / 30.0,
        "error {coarse} at rtol 1e-5, {fine} at 1e-8"
    );
}

#[test]
fn frames_are_interpolated_and_do_not_change_the_steps() {
    let ode = decay();
    let y0 = [1.0, 2.0, 3.0];
    let opts = options(1e-6, 1e-10);
    let many: Vec<f64> = (0..=100).map(|k| 0.03 * k as f64).collect();
    let (a, ra) = run(&ode, &y0, 3.0, &many, &opts);
    let (b, rb) = run(&ode, &y0, 3.0, &[3.0], &opts);
    assert_eq!(a.stats.n_steps, b.stats.n_steps);
    assert_eq!(a.stats.n_rhs, b.stats.n_rhs);
    assert_eq!(ra.frames.last().unwrap().2, rb.frames[0].2);
    // Frame 0 at the start is the initial state itself; times are the requested ones.
    assert_eq!(ra.frames[0].2, y0.to_vec());
    for (k, (i, t, _)) in ra.frames.iter().enumerate() {
        assert_eq!((*i, *t), (k, many[k]));
    }
}

#[test]
fn steps_never_exceed_max_step() {
    let ode = decay();
    let y0 = [1.0, 2.0, 3.0];
    let opts = BdfOptions {
        max_step: 0.07,
        ..options(1e-6, 1e-10)
    };
    let (out, rec) = run(&ode, &y0, 2.0, &[0.5, 2.0], &opts);
    assert_eq!(out.outcome, Outcome::Completed);
    let mut t0 = 0.0;
    for s in &rec.steps {
        assert!(s.t - t0 <= 0.07 * (1.0 + 1e-9), "step {t0} -> {}", s.t);
        t0 = s.t;
    }
    assert_eq!(t0, 2.0);
    assert!(rec.steps.len() >= (2.0f64 / 0.07).ceil() as usize);
}

#[test]
fn an_observer_stops_the_run() {
    let ode = decay();
    let mut rec = Recorder {
        stop_at: Some(2),
        ..Recorder::default()
    };
    let frames = [0.0, 0.1, 0.2, 0.3];
    let out = integrate(
        &ode,
        &[1.0, 1.0, 1.0],
        0.0,
        1.0,
        &frames,
        &options(1e-6, 1e-10),
        &mut rec,
    )
    .unwrap();
    assert_eq!(out.outcome, Outcome::Stopped);
    assert_eq!(rec.frames.len(), 3);
    assert!(out.t >= 0.2 && out.t < 1.0);
}

#[test]
fn a_blow_up_is_a_solver_failure_at_its_time() {
    let (out, rec) = run(&BlowUp, &[1.0], 2.0, &[0.5, 0.9, 1.5], &options(1e-6, 1e-9));
    let Outcome::Failed(Failure::Solver { kind, message }) = &out.outcome else {
        panic!("expected a solver failure, got {:?}", out.outcome);
    };
    assert!(
        ["step_size", "newton", "error_test"].contains(kind),
        "{kind}: {message}"
    );
    assert_eq!(
        rec.frames.len(),
        2,
        "the frames before the singularity stand"
    );
    assert!((rec.frames[1].2[0] - 10.0).abs() < 1e-3 * 10.0);
    assert!(out.t > 0.9 && out.t < 1.0, "failed at t = {}", out.t);
}

#[test]
fn an_evaluation_error_ends_the_run_with_the_core_error() {
    // y0 = 1 decays as e^{-t}; the rhs fails once y < 0.5, i.e. after t = ln 2.
    let ode = Decay {
        rates: vec![1.0],
        fail_below: 0.5,
    };
    let (out, rec) = run(
        &ode,
        &[1.0],
        3.0,
        &[0.25, 0.5, 1.0, 2.0],
        &options(1e-6, 1e-10),
    );
    match &out.outcome {
        Outcome::Failed(Failure::Evaluation(FiberError::NonFinite { what, .. })) => {
            assert_eq!(what, "injected")
        }
        other => panic!("expected the injected error, got {other:?}"),
    }
    assert_eq!(rec.frames.len(), 2);
    assert!(out.t < 2f64.ln() + 0.1, "last good step at {}", out.t);
}

/// Options, `y0`, frame times, `t_end` and the parameter the error must name.
type BadCase = (BdfOptions, Vec<f64>, Vec<f64>, f64, &'static str);

#[test]
fn bad_arguments_name_the_parameter() {
    let ode = decay();
    let y0 = [1.0, 1.0, 1.0];
    let ok = options(1e-6, 1e-10);
    let cases: Vec<BadCase> = vec![
        (options(0.0, 1e-10), y0.to_vec(), vec![1.0], 1.0, "rtol"),
        (options(0.5, 1e-10), y0.to_vec(), vec![1.0], 1.0, "rtol"),
        (
            options(f64::NAN, 1e-10),
            y0.to_vec(),
            vec![1.0],
            1.0,
            "rtol",
        ),
        (options(1e-6, 0.0), y0.to_vec(), vec![1.0], 1.0, "atol"),
        (
            options(1e-6, f64::INFINITY),
            y0.to_vec(),
            vec![1.0],
            1.0,
            "atol",
        ),
        (
            BdfOptions {
                max_step: 0.0,
                ..ok
            },
            y0.to_vec(),
            vec![1.0],
            1.0,
            "max_step",
        ),
        (
            BdfOptions {
                max_step: f64::NAN,
                ..ok
            },
            y0.to_vec(),
            vec![1.0],
            1.0,
            "max_step",
        ),
        (ok, y0.to_vec(), vec![], 1.0, "frame_times"),
        (ok, y0.to_vec(), vec![0.5, 0.2], 1.0, "frame_times"),
        (ok, y0.to_vec(), vec![0.5, 2.0], 1.0, "frame_times"),
        (ok, y0.to_vec(), vec![0.5], 0.0, "t_end"),
        (ok, vec![1.0, 1.0], vec![0.5], 1.0, "y0"),
        (ok, vec![1.0, f64::NAN, 1.0], vec![0.5], 1.0, "y0"),
    ];
    for (opts, y, frames, t_end, name) in cases {
        let mut rec = Recorder::default();
        match integrate(&ode, &y, 0.0, t_end, &frames, &opts, &mut rec) {
            Err(FiberError::InvalidArgument { name: got, message }) => {
                assert_eq!(got, name, "{message}")
            }
            other => panic!("{name}: expected an InvalidArgument error, got {other:?}"),
        }
        assert!(rec.frames.is_empty());
    }
}

const A: f64 = 1.0 / (2.0 * 16.0);

fn fiber_config() -> SystemConfig {
    SystemConfig {
        fibers: vec![FiberSpec {
            n_beads: 16,
            elasticity: FiberElasticity {
                radius: A,
                bending_modulus: 1.0 / 50.0,
                stretching_modulus: 200.0,
            },
            bead_force: [0.0, -1.0 / 16.0, 0.0],
        }],
        obstacle_positions: vec![0.0, -0.3, 0.0, 0.1, -0.3, 0.0, -0.1, -0.3, 0.0],
        obstacle_radii: vec![0.05, 0.05, 0.05],
        ..SystemConfig::default()
    }
}

fn straight(n: usize) -> Vec<f64> {
    let x0 = -(n as f64 - 1.0) * A;
    (0..n)
        .flat_map(|i| [x0 + 2.0 * A * i as f64, 0.0, 0.02])
        .collect()
}

#[test]
fn a_settling_fiber_converges_with_the_tolerance() {
    let sys = System::new(fiber_config()).unwrap();
    let y0 = sys.state_from_positions(&straight(16)).unwrap();
    let frames = [0.5, 1.0, 2.0];
    let last = |rtol: f64| {
        let (rhs0, jac0) = sys.counters();
        let (out, rec) = run(&sys, &y0, 2.0, &frames, &options(rtol, 1e-3 * rtol));
        assert_eq!(out.outcome, Outcome::Completed);
        // The statistics count the system's own evaluations.
        let (rhs1, jac1) = sys.counters();
        assert_eq!(out.stats.n_rhs as u64, rhs1 - rhs0);
        assert_eq!(out.stats.n_jacobian as u64, jac1 - jac0);
        assert!(out.stats.n_jacobian > 0 && out.stats.n_lu >= out.stats.n_jacobian);
        rec.frames.last().unwrap().2.clone()
    };
    let reference = last(1e-10);
    let error = |rtol: f64| {
        last(rtol)
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let (e4, e7) = (error(1e-4), error(1e-7));
    // Lengths are O(1) (fiber length 1) and the settling is dissipative: the global error
    // stays within ten local tolerances, and falls at least thirtyfold over three decades of
    // rtol (it is proportional to rtol).
    assert!(
        e4 < 1e-3 && e7 < 1e-6,
        "errors {e4} (rtol 1e-4), {e7} (1e-7)"
    );
    assert!(e7 < e4 / 30.0);
}

#[test]
fn an_unconverged_obstacle_solve_is_an_evaluation_failure() {
    // 200 obstacle beads: two preconditioner blocks, so one iteration cannot be exact.
    let mut cfg = fiber_config();
    cfg.obstacle_positions = (0..200)
        .flat_map(|k| [-1.0 + 0.01 * k as f64, -0.3, 0.0])
        .collect();
    cfg.obstacle_radii = vec![0.005; 200];
    cfg.obstacle = ObstacleOptions {
        solver: ObstacleSolver::Iterative,
        max_iterations: 1,
        ..ObstacleOptions::default()
    };
    let sys = System::new(cfg).unwrap();
    let y0 = sys.state_from_positions(&straight(16)).unwrap();
    let (out, rec) = run(&sys, &y0, 1.0, &[0.0, 1.0], &options(1e-6, 1e-9));
    assert!(
        matches!(
            out.outcome,
            Outcome::Failed(Failure::Evaluation(FiberError::SolverNotConverged { .. }))
        ),
        "{:?}",
        out.outcome
    );
    assert_eq!(rec.frames.len(), 1, "frame 0 is the initial state");
}

/// The co-rotated Newton solves keep a reused Jacobian valid while the stiff direction turns:
/// on the rotor (`k = 1e4`, three turns) the run with frames needs fewer Jacobians and Newton
/// iterations than the one without, and both follow the exact solution to the tolerance.
#[test]
fn co_rotated_newton_solves_follow_a_turning_stiff_direction() {
    let opts = options(1e-6, 1e-9);
    let y0 = [1.01, 0.0];
    let t_end = 6.0 * std::f64::consts::PI;
    let frames: Vec<f64> = (0..=60).map(|k| t_end * k as f64 / 60.0).collect();
    let mut stats = Vec::new();
    for with_frames in [true, false] {
        let ode = Rotor {
            omega: 1.0,
            k: 1e4,
            frames: with_frames,
        };
        let (out, rec) = run(&ode, &y0, t_end, &frames, &opts);
        assert_eq!(out.outcome, Outcome::Completed);
        let mut worst = 0.0f64;
        for (_, t, y) in &rec.frames {
            let r = 1.0 + 0.01 * (-ode.k * t).exp();
            let exact = [r * t.cos(), r * t.sin()];
            for c in 0..2 {
                worst = worst.max((y[c] - exact[c]).abs());
            }
        }
        // Global error over three turns: a few hundred local tolerances (rtol |y| ≈ 1e-6).
        assert!(worst < 1e-3, "frames {with_frames}: error {worst:.2e}");
        stats.push(out.stats);
    }
    let (with, without) = (&stats[0], &stats[1]);
    eprintln!(
        "co-rotated: {} steps, {} Newton iterations, {} Jacobians, {} Newton failures; \
         plain: {} steps, {} iterations, {} Jacobians, {} failures",
        with.n_steps,
        with.n_newton_iterations,
        with.n_jacobian,
        with.n_newton_failures,
        without.n_steps,
        without.n_newton_iterations,
        without.n_jacobian,
        without.n_newton_failures
    );
    assert!(with.n_jacobian * 2 <= without.n_jacobian);
    assert!(with.n_newton_iterations < without.n_newton_iterations);
}

/// `dc/dt = 1`, `dy/dt = −k(c) (y − cos c)` with `k(c) = 1e4 (1 + 0.9 sin 3c)`: the stiffness
/// changes along the run, so a reused Jacobian goes stale without any rotation. `work` is its
/// [`StiffOde::rhs_work`]: large, a refresh after slow convergence pays; tiny, it never does.
struct VaryingStiffness {
    work: f64,
}

impl VaryingStiffness {
    fn k(c: f64) -> (f64, f64) {
        (1e4 * (1.0 + 0.9 * (3.0 * c).sin()), 2.7e4 * (3.0 * c).cos())
    }
}

impl StiffOde for VaryingStiffness {
    fn n_dof(&self) -> usize {
        2
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        let (k, _) = Self::k(y[0]);
        out[0] = 1.0;
        out[1] = -k * (y[1] - y[0].cos());
        Ok(())
    }
    fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>> {
        let (k, dk) = Self::k(y[0]);
        let d = y[1] - y[0].cos();
        Ok(vec![0.0, -dk * d - k * y[0].sin(), 0.0, -k])
    }
    fn rhs_work(&self) -> f64 {
        self.work
    }
}

/// Where a refresh pays, a step that needed three Newton iterations re-evaluates the Jacobian
/// before the next one: more Jacobians, fewer Newton failures and iterations than waiting for
/// the failure, and the same solution (y follows cos c to the tolerance once the transient
/// has decayed).
#[test]
fn slow_newton_convergence_refreshes_the_jacobian_where_it_pays() {
    let opts = options(1e-6, 1e-9);
    let frames: Vec<f64> = (0..=40).map(|k| 0.5 * k as f64).collect();
    let mut stats = Vec::new();
    for work in [1e9, 1e-9] {
        let (out, rec) = run(
            &VaryingStiffness { work },
            &[0.0, 1.0],
            20.0,
            &frames,
            &opts,
        );
        assert_eq!(out.outcome, Outcome::Completed);
        for (_, t, y) in rec.frames.iter().filter(|(_, t, _)| *t >= 1.0) {
            // The quasi-steady solution y = cos c + sin c / k(c) + O(1/k²).
            let (k, _) = VaryingStiffness::k(*t);
            let slow = t.cos() + t.sin() / k;
            assert!((y[1] - slow).abs() < 1e-4, "t = {t}: {} vs {slow}", y[1]);
        }
        stats.push(out.stats);
    }
    let (refresh, wait) = (&stats[0], &stats[1]);
    eprintln!(
        "refresh: {} steps, {} iterations, {} Jacobians, {} failures; \
         wait: {} steps, {} iterations, {} Jacobians, {} failures",
        refresh.n_steps,
        refresh.n_newton_iterations,
        refresh.n_jacobian,
        refresh.n_newton_failures,
        wait.n_steps,
        wait.n_newton_iterations,
        wait.n_jacobian,
        wait.n_newton_failures
    );
    assert!(refresh.n_jacobian > wait.n_jacobian);
    assert!(refresh.n_newton_failures < wait.n_newton_failures);
}

/// Runs the rotor again from inside each frame callback (on the same thread), then records.
struct Nesting {
    inner: Rotor,
    frames: Vec<Vec<f64>>,
}

impl Observer for Nesting {
    fn frame(&mut self, _k: usize, _t: f64, y: &[f64]) -> ControlFlow<()> {
        let mut rec = Recorder::default();
        let inner = integrate(
            &self.inner,
            &[1.02, 0.3],
            0.0,
            0.5,
            &[0.5],
            &options(1e-6, 1e-9),
            &mut rec,
        );
        assert_eq!(inner.map(|r| r.outcome), Ok(Outcome::Completed));
        self.frames.push(y.to_vec());
        ControlFlow::Continue(())
    }
    fn step(&mut self, _info: &StepInfo) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

/// A run started from an observer's callback leaves the outer run's solver state (its
/// co-rotation frames, the Newton matrix's work) as it was: the outer frames and statistics are
/// the same bits as without the nested runs.
#[test]
fn a_run_nested_in_a_callback_leaves_the_outer_run_unchanged() {
    let outer = Rotor {
        omega: 1.0,
        k: 1e4,
        frames: true,
    };
    let opts = options(1e-6, 1e-9);
    let frames: Vec<f64> = (0..=20).map(|k| 0.3 * k as f64).collect();
    let (plain, rec) = run(&outer, &[1.01, 0.0], 6.0, &frames, &opts);
    let mut nesting = Nesting {
        inner: Rotor {
            omega: -2.0,
            k: 3e3,
            frames: true,
        },
        frames: Vec::new(),
    };
    let nested = integrate(&outer, &[1.01, 0.0], 0.0, 6.0, &frames, &opts, &mut nesting).unwrap();
    let plain_frames: Vec<Vec<f64>> = rec.frames.into_iter().map(|(_, _, y)| y).collect();
    assert_eq!(nesting.frames, plain_frames);
    assert_eq!(nested.stats.n_steps, plain.stats.n_steps);
    assert_eq!(nested.stats.n_jacobian, plain.stats.n_jacobian);
    assert_eq!(
        nested.stats.n_newton_iterations,
        plain.stats.n_newton_iterations
    );
}

/// `dy/dt = −Q Λ Qᵀ y` with `Q = I − 2 v vᵀ` (a Householder reflection, `|v| = 1`, dense)
/// and rates from 1 to 1e6: a stiff linear system whose Newton matrix is dense, of order
/// `rates.len()`. Exact solution `Q e^{−Λ t} Qᵀ y0`.
struct ReflectedDecay {
    rates: Vec<f64>,
    v: Vec<f64>,
}

impl ReflectedDecay {
    fn new(n: usize) -> Self {
        let rates = (0..n)
            .map(|k| 10f64.powf(6.0 * k as f64 / (n - 1) as f64))
            .collect();
        let v: Vec<f64> = (0..n).map(|k| 1.0 + (k % 7) as f64).collect();
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        ReflectedDecay {
            rates,
            v: v.into_iter().map(|x| x / norm).collect(),
        }
    }

    /// `Q x` (`Q` is symmetric and its own inverse).
    fn reflect(&self, x: &mut [f64]) {
        let dot: f64 = x.iter().zip(&self.v).map(|(a, b)| a * b).sum();
        x.iter_mut()
            .zip(&self.v)
            .for_each(|(xi, vi)| *xi -= 2.0 * dot * vi);
    }

    fn exact(&self, y0: &[f64], t: f64) -> Vec<f64> {
        let mut y = y0.to_vec();
        self.reflect(&mut y);
        y.iter_mut()
            .zip(&self.rates)
            .for_each(|(yi, l)| *yi *= (-l * t).exp());
        self.reflect(&mut y);
        y
    }
}

impl StiffOde for ReflectedDecay {
    fn n_dof(&self) -> usize {
        self.rates.len()
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        out.copy_from_slice(y);
        self.reflect(out);
        out.iter_mut().zip(&self.rates).for_each(|(o, l)| *o *= -l);
        self.reflect(out);
        Ok(())
    }
    fn jacobian_col_major(&self, _y: &[f64]) -> Result<Vec<f64>> {
        // −(Λ − 2 v (Λv)ᵀ − 2 (Λv) vᵀ + 4 (vᵀΛv) v vᵀ)
        let n = self.rates.len();
        let lv: Vec<f64> = self.rates.iter().zip(&self.v).map(|(l, v)| l * v).collect();
        let vlv: f64 = lv.iter().zip(&self.v).map(|(a, b)| a * b).sum();
        let mut j = vec![0.0; n * n];
        for c in 0..n {
            for r in 0..n {
                let (vr, vc) = (self.v[r], self.v[c]);
                let mut q = -2.0 * vr * lv[c] - 2.0 * lv[r] * vc + 4.0 * vlv * vr * vc;
                if r == c {
                    q += self.rates[r];
                }
                j[c * n + r] = -q;
            }
        }
        Ok(j)
    }
}

/// Newton matrices of order 768 and 800 (from `SINGLE_PRECISION_MIN`, 768; both are also
/// Krylov blocks) are factorized in single precision: the run is as accurate as the tolerance
/// asks (the Newton iterations' residuals are double precision), with no Newton failure, as
/// with the double-precision factors of order 767 just below the threshold.
#[test]
fn single_precision_newton_factors_keep_the_run_accurate() {
    for n in [767usize, 768, 800] {
        let ode = ReflectedDecay::new(n);
        let y0: Vec<f64> = (0..n).map(|k| 1.0 + (k % 3) as f64).collect();
        let frames: Vec<f64> = (0..=10).map(|k| 0.5 * k as f64).collect();
        let opts = options(1e-6, 1e-10);
        let (out, rec) = run(&ode, &y0, 5.0, &frames, &opts);
        assert_eq!(out.outcome, Outcome::Completed, "n = {n}");
        let mut worst = 0.0f64;
        for (_, t, y) in &rec.frames {
            for ((v, e), v0) in y.iter().zip(ode.exact(&y0, *t)).zip(&y0) {
                worst = worst.max((v - e).abs() / (opts.rtol * v0.abs() + opts.atol));
            }
        }
        // As for the diagonal decay: within a few tolerances of the exact solution.
        assert!(worst < 10.0, "n = {n}: error {worst} tolerances");
        assert_eq!(out.stats.n_newton_failures, 0, "n = {n}");
    }
}

/// `dc/dt = 1`, `dy_i/dt = −k_i(c) (y_i − cos c)` for `i = 1 … 799`, with `k_i(c) = 1e4 (1 +
/// 0.9 sin(3c + i))`: [`VaryingStiffness`] as one Newton block of order 800, factorized in
/// single precision, where a refresh never pays (`rhs_work` tiny). With `action`, it gives
/// the Krylov solves `J ≈ M K(y)` with `M = −I` and `K(y) = diag(0, k_i(c))` at the current
/// iterate (the `∂k/∂c` column left out, as the suspension's action leaves out `∂M/∂R`).
struct ManyVaryingStiffnesses {
    action: bool,
}

impl ManyVaryingStiffnesses {
    const N: usize = 800;
    fn k(i: usize, c: f64) -> (f64, f64) {
        let phase = 3.0 * c + i as f64;
        (1e4 * (1.0 + 0.9 * phase.sin()), 2.7e4 * phase.cos())
    }
}

impl StiffOde for ManyVaryingStiffnesses {
    fn n_dof(&self) -> usize {
        Self::N
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        out[0] = 1.0;
        for i in 1..Self::N {
            out[i] = -Self::k(i, y[0]).0 * (y[i] - y[0].cos());
        }
        Ok(())
    }
    fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>> {
        let n = Self::N;
        let mut j = vec![0.0; n * n];
        for i in 1..n {
            let (k, dk) = Self::k(i, y[0]);
            j[i] = -dk * (y[i] - y[0].cos()) - k * y[0].sin();
            j[i * n + i] = -k;
        }
        Ok(j)
    }
    fn rhs_work(&self) -> f64 {
        1e-9
    }
    fn jacobian_action(&self, y: &[f64]) -> Option<JacobianAction> {
        if !self.action {
            return None;
        }
        let n = Self::N;
        let stiffness = (1..n)
            .map(|i| {
                let mut v = [0.0; 9];
                v[0] = Self::k(i, y[0]).0;
                (i, i, v)
            })
            .collect();
        Some(JacobianAction {
            blocks: vec![ActionBlock {
                mobility: std::sync::Arc::new(faer::Mat::from_fn(n, n, |r, c| {
                    if r == c {
                        -1.0
                    } else {
                        0.0
                    }
                })),
                stiffness,
                dim: 1,
            }],
        })
    }
}

/// The Krylov solves of a large Newton block follow the stiffness of the current iterate:
/// with the action, GMRES iterations are made, Newton fails less often and needs fewer
/// Jacobians than with the aged factors alone, and the solution is the same (y follows its
/// quasi-steady value to the tolerance).
#[test]
fn krylov_solves_of_a_large_block_follow_the_current_stiffness() {
    let opts = options(1e-6, 1e-9);
    let frames: Vec<f64> = (0..=20).map(|k| 0.25 * k as f64).collect();
    let n = ManyVaryingStiffnesses::N;
    let y0: Vec<f64> = (0..n).map(|i| if i == 0 { 0.0 } else { 1.0 }).collect();
    let mut stats = Vec::new();
    for action in [true, false] {
        let (out, rec) = run(&ManyVaryingStiffnesses { action }, &y0, 5.0, &frames, &opts);
        assert_eq!(out.outcome, Outcome::Completed);
        for (_, t, y) in rec.frames.iter().filter(|(_, t, _)| *t >= 1.0) {
            for (i, yi) in y.iter().enumerate().skip(1) {
                let (k, _) = ManyVaryingStiffnesses::k(i, *t);
                let slow = t.cos() + t.sin() / k;
                assert!((yi - slow).abs() < 1e-4, "t = {t}, i = {i}: {yi} vs {slow}");
            }
        }
        stats.push(out.stats);
    }
    let (with, without) = (&stats[0], &stats[1]);
    eprintln!("with the action: {with:?}\nwithout: {without:?}");
    assert!(with.n_krylov_iterations > 0);
    assert_eq!(without.n_krylov_iterations, 0);
    assert!(with.n_newton_failures < without.n_newton_failures);
    assert!(with.n_jacobian < without.n_jacobian);
}
