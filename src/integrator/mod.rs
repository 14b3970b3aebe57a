//! The Rust-native time integrator (SPEC §4.4): `dy/dt = M_eff(R) F'(R)` integrated with
//! diffsol's adaptive-order (1–5), variable-step BDF in its NDF form (Shampine & Reichelt, the
//! method of scipy's `BDF`), Newton iterations on `I − c J` with faer's dense partial-pivoting
//! LU (block by block when the Jacobian is block-diagonal, SPEC §11.4), the analytic Jacobian
//! `M_eff K` of [`System::jacobian_blocks`] (with its `M_eff` reuse), and CVODE's reuse rules: the Newton matrix is refactorized when `c = h/α` changed by
//! more than 30 % or after 20 steps, `J` itself is re-evaluated after 50 steps or when Newton
//! fails to converge.
//!
//! **Co-rotated Newton solves.** Between two evaluations of `J` the fibers turn, and `J`'s
//! stiff directions (stretching along each segment, bending across it) turn with them: a
//! reused `I − c J` then treats part of a stiff mode as a soft one, and Newton slows by a factor
//! that grows with the stiffness, not with the rotation alone. Each solve with a reused matrix
//! is therefore co-rotated, bead by bead: `x = R (I − c J_ref)⁻¹ Rᵀ b`, where `R_i` is the
//! smallest rotation taking bead `i`'s unit tangent at the state `J` was evaluated at to its
//! tangent at the current Newton iterate ([`StiffOde::tangents`]; identity where a tangent is
//! undefined). For a rigidly turning fiber in free space this is exactly the Newton matrix at
//! the new state; in general it is a better approximation of it. Only the Newton iteration's
//! convergence changes (the iteration still solves the same corrector equation to the same
//! test), never the accuracy of the steps.
//!
//! **Jacobian refresh on slow convergence.** Besides CVODE's rules, a step whose Newton
//! iterations reached `REFRESH_AFTER_ITERATIONS` re-evaluates `J` before the next step: with
//! contacts sliding over the obstacle beads the contact stiffness changes within a few steps,
//! and waiting for the Newton failure costs the failed iterations and a cut step. Only where
//! the Jacobian and the Newton matrix cost at most `REFRESH_WORTH_RHS` rhs evaluations.
//!
//! **Step-size control.** diffsol's PI controller with the classical gains
//! (`STEP_CONTROL_PROPORTIONAL`, `STEP_CONTROL_INTEGRAL`) rather than its pure integral
//! default.
//!
//! [`integrate`] runs between `t_start` and `t_end` without returning: frames at the requested
//! times come from the BDF interpolant (never by stepping to them) and go to an [`Observer`],
//! which also sees every accepted step and can stop the run. The scipy path (Python) stays the
//! reference; `fiberrs.Simulation(..., integrator="rust")` selects this one.
//!
//! The code: [`integrate`] (this file) checks its arguments and builds the problem
//! (`setup.rs`), steps (`step.rs`) and delivers the frames and the run's summary
//! (`frames.rs`); diffsol's view of the equations is in `equations.rs`, the Newton solves in
//! `newton.rs`.
//!
//! Failures are reported, not panicked: an rhs or Jacobian evaluation error (non-finite state,
//! iterative solve not converged, ...) is kept and ends the run as
//! [`Failure::Evaluation`] with the time of the last accepted step; the solver's own failures
//! (step size below `10 ε |t|`, repeated Newton or error-test failures) as [`Failure::Solver`].

use std::cell::{Cell, RefCell};
use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use diffsol::{
    ConstantOp, FaerContext, FaerVec, Matrix, NonLinearOp, NonLinearOpJacobian, OdeBuilder,
    OdeEquations, OdeEquationsRef, OdeSolverMethod, OdeSolverStopReason, Op, ParameterisedOp,
    UnitCallable, Vector,
};

use diffsol::error::OdeSolverError;
use diffsol::ode_solver::OdeSolverStatistics;
use diffsol::{LaError, LaLinearOp as LinearOp, MatrixCommon, VectorCommon};
use diffsol_la::LinearSolver;

use crate::block_matrix::{is_partition, BlockData, BlockMat};
use crate::error::{check_finite, FiberError, Result};
use crate::iterative::gmres_refine;
use crate::linalg::{DenseLu, Storage};
use crate::suspension::{JacobianAction, JacobianBlocks};
use crate::system::System;
use rayon::prelude::*;

mod equations;
mod frames;
mod newton;
mod setup;
mod step;

use equations::*;
use newton::*;

/// The Newton matrices are block-diagonal where the Jacobian is ([`BlockMat`]).
type M = BlockMat;
type V = FaerVec<f64>;
/// diffsol's BDF solver on the [`Equations`] of a run, with the [`NewtonLu`] linear solver.
type Solver<'a, 's, S> = diffsol::Bdf<'a, Equations<'s, S>, NewtonLu>;

/// An autonomous stiff ODE `dy/dt = f(y)` with its Jacobian, as [`integrate`] needs it.
/// [`System`] is one; tests use small analytic ones.
pub trait StiffOde {
    /// Length of the state.
    fn n_dof(&self) -> usize;
    /// `f(y)` into `out` (length `n_dof`).
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()>;
    /// `∂f/∂y` at `y`, column-major (`J[r][c]` at `c * n_dof + r`).
    fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>>;
    /// `∂f/∂y` by diagonal blocks (zero outside them), whose groups must partition the state
    /// (anything else is an evaluation error); the Newton matrix is then formed and
    /// factorized block by block, with no `n × n` array. By default one block:
    /// [`Self::jacobian_col_major`].
    fn jacobian_blocks(&self, y: &[f64]) -> Result<JacobianBlocks> {
        let n = self.n_dof();
        Ok(JacobianBlocks {
            n,
            groups: vec![(0..n).collect()],
            values: vec![self.jacobian_col_major(y)?],
        })
    }
    /// The unit tangent of every point the state describes, 3 entries per point, into `out`,
    /// and the number of state components per point (2 for a planar state, 3 in 3D); `None`
    /// (the default) when the state has no such frames, and then the Newton solves are not
    /// co-rotated (see the module documentation).
    fn tangents(&self, _y: &[f64], _out: &mut Vec<f64>) -> Option<usize> {
        None
    }
    /// An estimate of one rhs evaluation's work in floating-point operations, the unit of a
    /// Newton matrix's `2m³/3` (it decides whether a Jacobian refresh pays, see
    /// `REFRESH_AFTER_ITERATIONS`). Default: a dense matrix–vector product, `2 n²`.
    fn rhs_work(&self) -> f64 {
        2.0 * (self.n_dof() as f64).powi(2)
    }
    /// An estimate of one Jacobian evaluation's work, in the units of [`Self::rhs_work`]
    /// (added to the Newton matrix's when a refresh is weighed, `REFRESH_WORTH_RHS`).
    /// Default: 0 (an analytic Jacobian as cheap as forming the Newton matrix).
    fn jacobian_work(&self) -> f64 {
        0.0
    }
    /// The last Jacobian's blocks with their stiffness at the state `y` (the current Newton
    /// iterate), for the Krylov solves of the large blocks (`KRYLOV_TOLERANCE`); `None`
    /// (the default) when there is no such split of `J`, and then every solve is a plain
    /// one with the factors.
    fn jacobian_action(&self, _y: &[f64]) -> Option<JacobianAction> {
        None
    }
}

impl StiffOde for System {
    fn n_dof(&self) -> usize {
        System::n_dof(self)
    }
    fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        System::rhs(self, y, out)
    }
    fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>> {
        System::jacobian_col_major(self, y)
    }
    fn jacobian_blocks(&self, y: &[f64]) -> Result<JacobianBlocks> {
        System::jacobian_blocks(self, y)
    }
    /// Each fiber bead's local tangent ([`crate::elastic::bead_tangents`], fiber by fiber).
    fn tangents(&self, y: &[f64], out: &mut Vec<f64>) -> Option<usize> {
        System::bead_tangents(self, y, out).ok()?;
        Some(self.dof_per_bead())
    }
    /// [`System::rhs_work`].
    fn rhs_work(&self) -> f64 {
        System::rhs_work(self)
    }
    /// [`System::jacobian_work`].
    fn jacobian_work(&self) -> f64 {
        System::jacobian_work(self)
    }
    /// `M_eff` of the last Jacobian with `K` at `y` ([`System::jacobian_action`]).
    fn jacobian_action(&self, y: &[f64]) -> Option<JacobianAction> {
        System::jacobian_action(self, y).ok().flatten()
    }
}

/// Tolerances and limits of one integration (the defaults live in Python's parameter model:
/// `fiberrs.params.RTOL_P`, `ATOL_P`, `MAX_STEP_P`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BdfOptions {
    /// Relative tolerance, in `[1e-13, 0.1]`.
    pub rtol: f64,
    /// Absolute tolerance (state units, i.e. length), `> 0`.
    pub atol: f64,
    /// Largest step (time units), `> 0`; `f64::INFINITY` for no limit.
    pub max_step: f64,
}

impl BdfOptions {
    /// Checks the options: every violation names the option and its range.
    pub fn check(&self) -> Result<()> {
        if !(self.rtol.is_finite() && (1e-13..=0.1).contains(&self.rtol)) {
            return Err(FiberError::invalid(
                "rtol",
                format!("must be in [1e-13, 0.1], got {}", self.rtol),
            ));
        }
        if !(self.atol.is_finite() && self.atol > 0.0) {
            return Err(FiberError::invalid(
                "atol",
                format!("must be finite and > 0, got {}", self.atol),
            ));
        }
        if self.max_step.is_nan() || self.max_step <= 0.0 {
            return Err(FiberError::invalid(
                "max_step",
                format!("must be > 0 (inf for no limit), got {}", self.max_step),
            ));
        }
        Ok(())
    }
}

/// One accepted step, as an [`Observer`] sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    /// Time reached.
    pub t: f64,
    /// Size of the next step (time units).
    pub h: f64,
    /// BDF order of the next step (1–5).
    pub order: usize,
    /// Accepted steps so far.
    pub n_steps: usize,
}

/// Receives the frames and the steps of [`integrate`]; `ControlFlow::Break` stops the run
/// (reported as [`Outcome::Stopped`]).
pub trait Observer {
    /// Frame `k` at time `t` with state `y`.
    fn frame(&mut self, k: usize, t: f64, y: &[f64]) -> ControlFlow<()>;
    /// After every accepted step.
    fn step(&mut self, info: &StepInfo) -> ControlFlow<()>;
}

/// Why a run ended before its last frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Failure {
    /// The right-hand side or the Jacobian could not be evaluated (the core's error).
    Evaluation(FiberError),
    /// The BDF solver gave up.
    Solver {
        /// `"step_size"` (step below the minimum), `"newton"` (repeated Newton convergence
        /// failures), `"error_test"` (repeated error-test failures) or `"other"`.
        kind: &'static str,
        /// The solver's message.
        message: String,
    },
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Every frame was delivered.
    Completed,
    /// The observer stopped the run.
    Stopped,
    /// A failure (the frames delivered before it stand).
    Failed(Failure),
}

/// Work done by one integration. `seconds_*` are wall-clock times measured around the rhs and
/// Jacobian evaluations; the rest of `seconds_total` is the LU factorizations, the Newton
/// solves, interpolation and the integrator's bookkeeping.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BdfStats {
    /// Accepted steps.
    pub n_steps: usize,
    /// Right-hand side evaluations (the initial-step estimate included).
    pub n_rhs: usize,
    /// Jacobian evaluations.
    pub n_jacobian: usize,
    /// LU factorizations of the Newton matrix (CVODE's `nsetups`).
    pub n_lu: usize,
    /// Newton iterations.
    pub n_newton_iterations: usize,
    /// Newton convergence failures.
    pub n_newton_failures: usize,
    /// Rejected steps (local error test).
    pub n_error_test_failures: usize,
    /// Preconditioned GMRES iterations of the Krylov solves (`KRYLOV_TOLERANCE`).
    pub n_krylov_iterations: usize,
    /// Seconds in rhs evaluations.
    pub seconds_rhs: f64,
    /// Seconds in Jacobian evaluations.
    pub seconds_jacobian: f64,
    /// Seconds forming and factorizing the Newton matrix `I − c J` (Jacobian evaluations that
    /// happen there excluded).
    pub seconds_lu: f64,
    /// Seconds in the Newton solves with the factors.
    pub seconds_solve: f64,
    /// Seconds of the whole integration.
    pub seconds_total: f64,
}

/// The result of [`integrate`].
#[derive(Clone, Debug, PartialEq)]
pub struct BdfRun {
    /// How it ended.
    pub outcome: Outcome,
    /// Time of the last accepted step (the failure's time for a failed run).
    pub t: f64,
    /// Frames delivered.
    pub n_frames: usize,
    /// Solver statistics.
    pub stats: BdfStats,
}

/// Integrates `system` (a [`System`], or any [`StiffOde`]) from state `y0` at `t_start` to `t_end`, delivering the state at each of
/// `frames` (increasing, inside `[t_start, t_end]`) to `observer`.
///
/// Bad arguments are an `Err`; everything that happens during the run (a failure, a stop by the
/// observer) is in the returned [`BdfRun`].
pub fn integrate<S: StiffOde>(
    system: &S,
    y0: &[f64],
    t_start: f64,
    t_end: f64,
    frames: &[f64],
    options: &BdfOptions,
    observer: &mut impl Observer,
) -> Result<BdfRun> {
    setup::check_arguments(system, y0, t_start, t_end, frames, options)?;
    let start = Instant::now();
    let _outer = ThreadState::enter();
    let ode = setup::equations(system, y0);
    let mut run = BdfRun {
        outcome: Outcome::Completed,
        t: t_start,
        n_frames: 0,
        stats: BdfStats::default(),
    };
    // A frame at the start is the initial state itself.
    let k = match frames::initial_frame(frames, t_start, y0, observer, &mut run) {
        ControlFlow::Continue(k) if k < frames.len() => k,
        _ => return Ok(frames::finish(run, &ode, None, start)),
    };
    let problem = match setup::problem(ode, t_start, options) {
        Ok(p) => p,
        Err(e) => {
            // build_from_eqn consumed the equations: nothing was evaluated yet.
            run.outcome = Outcome::Failed(setup::solver_failure(e));
            run.stats.seconds_total = start.elapsed().as_secs_f64();
            return Ok(run);
        }
    };
    let ode = &problem.eqn;
    let mut solver = match problem.bdf::<NewtonLu>() {
        Ok(s) => s,
        Err(e) => {
            let failure = match ode.error.borrow_mut().take() {
                Some(err) => Failure::Evaluation(err),
                None => setup::solver_failure(e),
            };
            run.outcome = Outcome::Failed(failure);
            return Ok(frames::finish(run, ode, None, start));
        }
    };
    let span = step::Span {
        t_start,
        t_end,
        frames,
    };
    step::run(&mut solver, system, &span, k, options, observer, &mut run);
    let stats = solver.get_statistics().clone();
    drop(solver);
    Ok(frames::finish(run, ode, Some(stats), start))
}

#[cfg(test)]
mod tests {
    use super::{smallest_rotation, CoRotation};

    fn apply(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| (0..3).map(|b| r[a][b] * v[b]).sum())
    }

    /// The smallest rotation takes `t0` to `t1`, is orthogonal with determinant 1, leaves
    /// `t0 × t1` fixed, and is refused for opposite or non-unit vectors.
    #[test]
    fn smallest_rotation_takes_one_tangent_to_the_other() {
        let n = |v: [f64; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / l)
        };
        let t0 = n([1.0, 2.0, -0.5]);
        let t1 = n([-0.3, 1.0, 0.8]);
        let r = smallest_rotation(&t0, &t1).expect("a rotation");
        let moved = apply(&r, t0);
        for c in 0..3 {
            assert!((moved[c] - t1[c]).abs() < 1e-14);
        }
        for a in 0..3 {
            for b in 0..3 {
                let rrt: f64 = (0..3).map(|k| r[a][k] * r[b][k]).sum();
                assert!((rrt - f64::from(u8::from(a == b))).abs() < 1e-14);
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        assert!((det - 1.0).abs() < 1e-14);
        let axis = [
            t0[1] * t1[2] - t0[2] * t1[1],
            t0[2] * t1[0] - t0[0] * t1[2],
            t0[0] * t1[1] - t0[1] * t1[0],
        ];
        let fixed = apply(&r, axis);
        for c in 0..3 {
            assert!((fixed[c] - axis[c]).abs() < 1e-14);
        }
        assert!(smallest_rotation(&t0, &t0.map(|x| -x)).is_none());
        assert!(smallest_rotation(&[2.0, 0.0, 0.0], &t1).is_none());
    }

    /// In the plane the rotation is about z: `R` on 2-component points turns them by the angle
    /// between the tangents, `Rᵀ` turns them back, and a point with no frame is left alone.
    #[test]
    fn planar_points_are_rotated_by_the_tangent_angle() {
        let (a, b) = (0.3f64, 1.1f64);
        let mut c = CoRotation {
            dim: 2,
            reference: vec![a.cos(), a.sin(), 0.0, 1.0, 0.0, 0.0],
            current: vec![b.cos(), b.sin(), 0.0, 0.0, 0.0, 0.0],
            rotations: Vec::new(),
        };
        c.refresh();
        let x0 = [1.0, 0.5, -2.0, 3.0];
        let mut x = x0;
        c.rotate(&mut x, false);
        let (co, si) = ((b - a).cos(), (b - a).sin());
        assert!((x[0] - (co * x0[0] - si * x0[1])).abs() < 1e-14);
        assert!((x[1] - (si * x0[0] + co * x0[1])).abs() < 1e-14);
        assert_eq!(&x[2..], &x0[2..]);
        c.rotate(&mut x, true);
        for k in 0..4 {
            assert!((x[k] - x0[k]).abs() < 1e-14);
        }
    }
}
