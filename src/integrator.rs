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
//! iterations reached [`REFRESH_AFTER_ITERATIONS`] re-evaluates `J` before the next step: with
//! contacts sliding over the obstacle beads the contact stiffness changes within a few steps,
//! and waiting for the Newton failure costs the failed iterations and a cut step. Only where
//! the Jacobian and the Newton matrix cost at most [`REFRESH_WORTH_RHS`] rhs evaluations.
//!
//! **Step-size control.** diffsol's PI controller with the classical gains
//! ([`STEP_CONTROL_PROPORTIONAL`], [`STEP_CONTROL_INTEGRAL`]) rather than its pure integral
//! default.
//!
//! [`integrate`] runs between `t_start` and `t_end` without returning: frames at the requested
//! times come from the BDF interpolant (never by stepping to them) and go to an [`Observer`],
//! which also sees every accepted step and can stop the run. The scipy path (Python) stays the
//! reference; `fiberrs.Simulation(..., integrator="rust")` selects this one.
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

/// The Newton matrices are block-diagonal where the Jacobian is ([`BlockMat`]).
type M = BlockMat;
type V = FaerVec<f64>;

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
    /// [`REFRESH_AFTER_ITERATIONS`]). Default: a dense matrix–vector product, `2 n²`.
    fn rhs_work(&self) -> f64 {
        2.0 * (self.n_dof() as f64).powi(2)
    }
    /// An estimate of one Jacobian evaluation's work, in the units of [`Self::rhs_work`]
    /// (added to the Newton matrix's when a refresh is weighed, [`REFRESH_WORTH_RHS`]).
    /// Default: 0 (an analytic Jacobian as cheap as forming the Newton matrix).
    fn jacobian_work(&self) -> f64 {
        0.0
    }
    /// The last Jacobian's blocks with their stiffness at the state `y` (the current Newton
    /// iterate), for the Krylov solves of the large blocks ([`KRYLOV_TOLERANCE`]); `None`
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
    /// Preconditioned GMRES iterations of the Krylov solves ([`KRYLOV_TOLERANCE`]).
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

/// A [`StiffOde`] as diffsol sees it. diffsol's operators cannot fail, so the first
/// evaluation error is kept in `error` and every later evaluation returns NaN, which makes the
/// current step fail fast; [`integrate`] reports the kept error.
struct Equations<'s, S: StiffOde> {
    system: &'s S,
    y0: Vec<f64>,
    ctx: FaerContext,
    p: V,
    error: RefCell<Option<FiberError>>,
    n_rhs: Cell<usize>,
    n_jac: Cell<usize>,
    t_rhs: Cell<Duration>,
    t_jac: Cell<Duration>,
}

impl<S: StiffOde> Equations<'_, S> {
    fn failed(&self) -> bool {
        self.error.borrow().is_some()
    }

    fn keep(&self, e: FiberError) {
        let mut slot = self.error.borrow_mut();
        if slot.is_none() {
            *slot = Some(e);
        }
    }

    /// Records the tangents at `y` as the co-rotation's `reference` (a `J` evaluation) or
    /// `current` frame (an rhs evaluation, i.e. a Newton iterate).
    fn record_tangents(&self, y: &[f64], reference: bool) {
        CO_ROTATION.with(|c| {
            let c = &mut *c.borrow_mut();
            let frame = if reference {
                &mut c.reference
            } else {
                &mut c.current
            };
            match self.system.tangents(y, frame) {
                Some(d) => c.dim = d,
                None => {
                    c.dim = 0;
                    frame.clear();
                }
            }
            c.refresh();
        });
    }
}

/// The operators' shared dimensions: `n_dof` states and outputs, no parameters.
macro_rules! impl_op {
    ($name:ident<$($lt:lifetime),*>, |$s:ident| $eqs:expr) => {
        impl<S: StiffOde> Op for $name<$($lt,)* S> {
            type T = f64;
            type V = V;
            type M = M;
            type C = FaerContext;
            fn context(&self) -> &FaerContext {
                let $s = self;
                &$eqs.ctx
            }
            fn nstates(&self) -> usize {
                let $s = self;
                $eqs.y0.len()
            }
            fn nout(&self) -> usize {
                self.nstates()
            }
            fn nparams(&self) -> usize {
                0
            }
        }
    };
}
impl_op!(Equations<'_>, |s| s);

/// The entries of a (single-batch) diffsol vector.
fn values(v: &V) -> &[f64] {
    v.inner().col_as_slice(0)
}

/// The right-hand side operator (and its Jacobian).
struct RhsOp<'a, 's, S: StiffOde> {
    ode: &'a Equations<'s, S>,
}

/// The initial state operator.
struct InitOp<'a, 's, S: StiffOde> {
    ode: &'a Equations<'s, S>,
}

impl_op!(RhsOp<'_, '_>, |s| s.ode);
impl_op!(InitOp<'_, '_>, |s| s.ode);

impl<S: StiffOde> NonLinearOp for RhsOp<'_, '_, S> {
    fn call_inplace(&self, x: &V, _t: f64, y: &mut V) {
        let ode = self.ode;
        ode.n_rhs.set(ode.n_rhs.get() + 1);
        let start = Instant::now();
        y.for_each_batch_host([x], |out, [x], _| {
            if ode.failed() {
                out.fill(f64::NAN);
            } else if let Err(e) = ode.system.rhs(x, out) {
                out.fill(f64::NAN);
                ode.keep(e);
            }
            ode.record_tangents(x, false);
            if KRYLOV.with(|k| k.borrow().active) {
                let action = if ode.failed() {
                    None
                } else {
                    ode.system.jacobian_action(x)
                };
                KRYLOV.with(|k| k.borrow_mut().action = action);
            }
        });
        ode.t_rhs.set(ode.t_rhs.get() + start.elapsed());
    }
}

impl<S: StiffOde> NonLinearOpJacobian for RhsOp<'_, '_, S> {
    /// `J v` with the Jacobian's blocks (not used by the BDF's Newton iterations, which
    /// factorize the matrix of [`Self::jacobian_inplace`]).
    fn jac_mul_inplace(&self, x: &V, _t: f64, v: &V, y: &mut V) {
        let ode = self.ode;
        y.for_each_batch_host([x, v], |out, [x, v], _| {
            match ode.system.jacobian_blocks(x) {
                Ok(j) => {
                    out.fill(0.0);
                    j.scatter(|r, c, jrc| out[r] += jrc * v[c]);
                }
                Err(e) => {
                    out.fill(f64::NAN);
                    ode.keep(e);
                }
            }
        });
    }

    /// The Jacobian's blocks, kept as blocks (no `n × n` matrix): the BDF forms `I − c J` from
    /// them block by block ([`BlockMat`]), and [`NewtonLu`] factorizes each block.
    fn jacobian_inplace(&self, x: &V, _t: f64, y: &mut M) {
        let ode = self.ode;
        ode.n_jac.set(ode.n_jac.get() + 1);
        let start = Instant::now();
        let n = ode.y0.len();
        ode.record_tangents(values(x), true);
        let j = if ode.failed() {
            Err(FiberError::invalid("y", "earlier evaluation failed"))
        } else {
            ode.system.jacobian_blocks(values(x)).and_then(|j| {
                let sizes_ok = j
                    .groups
                    .iter()
                    .zip(&j.values)
                    .all(|(g, v)| v.len() == g.len() * g.len());
                if j.n == n
                    && j.groups.len() == j.values.len()
                    && sizes_ok
                    && is_partition(n, &j.groups)
                {
                    Ok(j)
                } else {
                    Err(FiberError::invalid(
                        "jacobian_blocks",
                        "the blocks must partition the state, each with |group|² values",
                    ))
                }
            })
        };
        KRYLOV.with(|k| k.borrow_mut().pivot = j.as_ref().ok().and_then(diagonal_pivot));
        match j {
            Ok(j) => y.set_blocks(j.groups, j.values),
            Err(e) => {
                // A NaN Newton matrix (diagonal: no n × n storage) makes the step fail fast.
                y.set_diagonal(vec![f64::NAN; n]);
                if !ode.failed() {
                    ode.keep(e);
                }
            }
        }
        ode.t_jac.set(ode.t_jac.get() + start.elapsed());
    }
}

impl<S: StiffOde> ConstantOp for InitOp<'_, '_, S> {
    fn call_inplace(&self, _t: f64, y: &mut V) {
        y.for_each_batch_host([], |out, [], _| out.copy_from_slice(&self.ode.y0));
    }
}

impl<'a, 's, S: StiffOde> OdeEquationsRef<'a> for Equations<'s, S> {
    type Mass = ParameterisedOp<'a, UnitCallable<M>>;
    type Rhs = RhsOp<'a, 's, S>;
    type Root = ParameterisedOp<'a, UnitCallable<M>>;
    type Init = InitOp<'a, 's, S>;
    type Out = ParameterisedOp<'a, UnitCallable<M>>;
    type Reset = ParameterisedOp<'a, UnitCallable<M>>;
}

impl<'s, S: StiffOde> OdeEquations for Equations<'s, S> {
    fn rhs(&self) -> RhsOp<'_, 's, S> {
        RhsOp { ode: self }
    }
    fn mass(&self) -> Option<ParameterisedOp<'_, UnitCallable<M>>> {
        None
    }
    fn init(&self) -> InitOp<'_, 's, S> {
        InitOp { ode: self }
    }
    fn set_params(&mut self, p: &V) {
        self.p.copy_from(p);
    }
    fn get_params(&self, p: &mut V) {
        p.copy_from(&self.p);
    }
}

/// Newton iterations (over all attempts of one step) from which `J` counts as stale and is
/// re-evaluated before the next step, rather than after the Newton failure it would cause
/// (CVODE and diffsol wait for the failure, which also cuts the step). With a fresh `J` one or
/// two iterations converge; a third means the contacts or the shape have changed `K` since
/// `J` was evaluated (the mobility's own change slows Newton far less). Made only where it
/// pays ([`REFRESH_WORTH_RHS`]). Measured (docs/integrators.md): 2 refreshes too often, 4 and
/// 5 save fewer rhs evaluations than 3.
const REFRESH_AFTER_ITERATIONS: usize = 3;

/// Proportional gain `k_P` of the step-size controller: the new step is
/// `h · safety · err^−(k_I + k_P)/k · err_prev^(k_P/k)` for an error estimate of order `k`
/// (diffsol's PI controller), instead of diffsol's pure integral default (`k_P = 0`,
/// `k_I = 0.5`). The classical PI gains (0.4, 0.3) damp the oscillating step sizes of the
/// contact phase. Measured on the paper-like run (0 → 60 T, rtol 1e-6): 8,358 → 8,098 rhs,
/// 268 → 224 Jacobians, 859 → 733 LUs, 0.63–0.66 → 0.60 s, and a largest deviation from an
/// rtol = 1e-9 run of 5.6e-5 L against 6.7e-5 L; neutral on the 16-fiber suspension
/// (0 → 8 T: 23.6/27.0 s against 28.8/26.8 s) and on 16 Fig. 6 runs (2.13 against 2.12 s a
/// run).
const STEP_CONTROL_PROPORTIONAL: f64 = 0.4;

/// Integral gain `k_I` of the step-size controller ([`STEP_CONTROL_PROPORTIONAL`]).
const STEP_CONTROL_INTEGRAL: f64 = 0.3;

/// A refresh after slow convergence ([`REFRESH_AFTER_ITERATIONS`]) is made only when
/// evaluating the Jacobian ([`StiffOde::jacobian_work`]) and forming and factorizing the
/// Newton matrix (`Σ 2m³/3 + 10 m²` over its blocks of order `m`) cost at most this many rhs
/// evaluations ([`StiffOde::rhs_work`]): about what it saves, an iteration in each of the next
/// steps and the failure it prevents (measured on the paper-like run: 2.9 rhs per refresh). Larger matrices (a dense Jacobian
/// of many fibers, the big clusters of a gathered suspension) wait for the failure, as CVODE.
const REFRESH_WORTH_RHS: f64 = 3.0;

/// The frames of the co-rotated Newton solves (module documentation): the points' tangents
/// at the state of the last `J` evaluation and at the last rhs evaluation (the current Newton
/// iterate), and the state components per point (0: no co-rotation).
#[derive(Default)]
struct CoRotation {
    dim: usize,
    reference: Vec<f64>,
    current: Vec<f64>,
    /// Each point's rotation from `reference` to `current` ([`Self::refresh`]; `None` where
    /// there is none), computed once per frame change rather than at every solve.
    rotations: Vec<Option<[[f64; 3]; 3]>>,
}

impl CoRotation {
    /// Recomputes [`Self::rotations`] after a frame changed.
    fn refresh(&mut self) {
        self.rotations.clear();
        if self.ready() {
            let pairs = self
                .reference
                .chunks_exact(3)
                .zip(self.current.chunks_exact(3));
            self.rotations
                .extend(pairs.map(|(t0, t1)| smallest_rotation(t0, t1)));
        }
    }

    /// Applies `R` (or `Rᵀ` with `transpose`) point by point to `x` (`dim` components per
    /// point); nothing without both frames.
    fn rotate(&self, x: &mut [f64], transpose: bool) {
        let d = self.dim;
        if !self.ready() || x.len() * 3 != d * self.current.len() {
            return;
        }
        for (i, xi) in x.chunks_exact_mut(d).enumerate() {
            self.rotate_point(i, xi, transpose);
        }
    }

    /// [`Self::rotate`] for the entries `group` of the state (`x[k]` is entry `group[k]`;
    /// the group holds whole points, their components consecutive, as a Jacobian block's).
    fn rotate_group(&self, x: &mut [f64], group: &[usize], transpose: bool) {
        let d = self.dim;
        if !self.ready() || x.len() != group.len() {
            return;
        }
        for (xi, g) in x.chunks_exact_mut(d).zip(group.chunks_exact(d)) {
            let i = g[0] / d;
            if 3 * i + 3 <= self.current.len() {
                self.rotate_point(i, xi, transpose);
            }
        }
    }

    fn ready(&self) -> bool {
        self.dim != 0 && self.reference.len() == self.current.len()
    }

    /// `R_i xi` (or `R_iᵀ xi`) for point `i`.
    fn rotate_point(&self, i: usize, xi: &mut [f64], transpose: bool) {
        let d = self.dim;
        let Some(Some(r)) = self.rotations.get(i) else {
            return;
        };
        let m = |a: usize, b: usize| if transpose { r[b][a] } else { r[a][b] };
        match *xi {
            [x, y] => {
                xi[0] = m(0, 0) * x + m(0, 1) * y;
                xi[1] = m(1, 0) * x + m(1, 1) * y;
            }
            [x, y, z] => {
                xi[0] = m(0, 0) * x + m(0, 1) * y + m(0, 2) * z;
                xi[1] = m(1, 0) * x + m(1, 1) * y + m(1, 2) * z;
                xi[2] = m(2, 0) * x + m(2, 1) * y + m(2, 2) * z;
            }
            _ => {
                let mut v = [0.0; 3];
                v[..d].copy_from_slice(xi);
                for (a, out) in xi.iter_mut().enumerate() {
                    *out = (0..d).map(|b| m(a, b) * v[b]).sum();
                }
            }
        }
    }
}

/// The smallest rotation taking the unit vector `t0` to `t1` (Rodrigues: `I + [v]× +
/// [v]×² / (1 + c)` with `v = t0 × t1`, `c = t0 · t1`); `None` when either is not a unit
/// vector or they are opposite (no unique smallest rotation). For vectors in the x–y plane it
/// is a rotation about z, so its upper-left 2×2 block rotates planar states exactly.
fn smallest_rotation(t0: &[f64], t1: &[f64]) -> Option<[[f64; 3]; 3]> {
    let dot = |a: &[f64], b: &[f64]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let unit = |a: &[f64]| (dot(a, a) - 1.0).abs() < 1e-6;
    let c = dot(t0, t1);
    if !(unit(t0) && unit(t1)) || 1.0 + c < 1e-9 {
        return None;
    }
    let v = [
        t0[1] * t1[2] - t0[2] * t1[1],
        t0[2] * t1[0] - t0[0] * t1[2],
        t0[0] * t1[1] - t0[1] * t1[0],
    ];
    let k = 1.0 / (1.0 + c);
    Some([
        [
            1.0 - k * (v[1] * v[1] + v[2] * v[2]),
            -v[2] + k * v[0] * v[1],
            v[1] + k * v[0] * v[2],
        ],
        [
            v[2] + k * v[0] * v[1],
            1.0 - k * (v[0] * v[0] + v[2] * v[2]),
            -v[0] + k * v[1] * v[2],
        ],
        [
            -v[1] + k * v[0] * v[2],
            v[0] + k * v[1] * v[2],
            1.0 - k * (v[0] * v[0] + v[1] * v[1]),
        ],
    ])
}

thread_local! {
    /// This thread's [`CoRotation`] (diffsol constructs the linear solver itself, so the
    /// frames reach it this way); [`integrate`] starts it fresh ([`ThreadState`]).
    static CO_ROTATION: RefCell<CoRotation> = RefCell::new(CoRotation::default());
}

/// Smallest order of a Newton block that is large: its solves are carried by GMRES
/// ([`KRYLOV_TOLERANCE`]), and a Jacobian refresh there is weighed with half the double-precision
/// factorization work ([`newton_work`]): the single-precision threshold
/// ([`crate::linalg::SINGLE_PRECISION_MIN`]). The Krylov solves were measured on blocks from
/// this order (the clusters of a gathered suspension).
const KRYLOV_MIN_ORDER: usize = crate::linalg::SINGLE_PRECISION_MIN;

/// Relative residual `‖b − A x‖ ≤ η ‖b‖` to which a large Newton block's solve is carried by
/// GMRES, `A = I − c M_eff K(y)` with the stiffness of the current Newton iterate `y`
/// ([`StiffOde::jacobian_action`]) and the factors of the last `I − c J` as the
/// (right) preconditioner. A reused `J` fails because its stiffness ages, not its mobility:
/// on a gathered 64-fiber suspension (t = 4 T, a cluster of 55 fibers, order 3,520,
/// `c = 0.0016`) a `J` 0.01 T old contracts Newton by 3.1 (it diverges), the same `M_eff` with
/// the current `K` by 0.18. GMRES is therefore needed only where the plain solve's residual
/// with the current `K` is large (a contact has changed), and a loose tolerance suffices.
/// Measured on that state, 0 → 0.2 T (`benches/bench_suspension.py` scene, Rust integrator,
/// 2 cores; wall time, GMRES iterations, Newton failures), against 29.3 s and 34 failures
/// with the plain solves:
///
/// | η | 0.02 | 0.05 | 0.1 | 0.2 | 0.3 | 0.5 | 0.7 | 0.9 |
/// |---|---|---|---|---|---|---|---|---|
/// | wall s | 26.1 | 24.1 | 20.6 | 18.6 | 17.7 | 15.3 | 18.3 | 23.5 |
/// | GMRES iterations | 1,325 | 1,043 | 874 | 610 | 488 | 308 | 253 | 159 |
/// | Newton failures | 4 | 5 | 2 | 3 | 2 | 1 | 5 | 11 |
const KRYLOV_TOLERANCE: f64 = 0.5;

/// Most GMRES iterations of one block solve; the best iterate is kept when the tolerance is
/// not met (the residual never exceeds that of the plain preconditioned solve).
const KRYLOV_MAX_ITERATIONS: usize = 10;

/// The Krylov solves' state ([`KRYLOV_TOLERANCE`]): whether the current factors have a
/// block large enough for them (single-precision, [`crate::linalg::SINGLE_PRECISION_MIN`],
/// where one LU costs what hundreds of products with the block cost), the action at the
/// current Newton iterate, the Newton matrix's `c`, recovered from a diagonal entry of `J`
/// (`pivot`: block, local index, value) and the same entry of `I − c J`, and the GMRES
/// iterations done.
#[derive(Default)]
struct Krylov {
    active: bool,
    action: Option<JacobianAction>,
    c: f64,
    pivot: Option<(usize, usize, f64)>,
    iterations: usize,
}

thread_local! {
    /// This thread's [`Krylov`] state (diffsol constructs the linear solver itself).
    static KRYLOV: RefCell<Krylov> = RefCell::new(Krylov::default());
}

/// The diagonal entry of largest magnitude of a block Jacobian: (block, local index, value).
fn diagonal_pivot(j: &JacobianBlocks) -> Option<(usize, usize, f64)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for (b, (g, v)) in j.groups.iter().zip(&j.values).enumerate() {
        let m = g.len();
        for l in 0..m {
            let x = v[l * m + l];
            if x.is_finite() && x != 0.0 && best.is_none_or(|(_, _, y)| x.abs() > y.abs()) {
                best = Some((b, l, x));
            }
        }
    }
    best
}

thread_local! {
    /// The work of forming and factorizing the current Newton matrix (see
    /// [`REFRESH_WORTH_RHS`]), set by [`NewtonLu`] at each factorization.
    static NEWTON_WORK: Cell<f64> = const { Cell::new(0.0) };
}

/// The work of forming `I − c J` (about 10 operations per entry: `M_eff K` with `K`'s few
/// blocks per column) and factorizing it (`2m³/3`, half of it from [`KRYLOV_MIN_ORDER`], where
/// the factors are single precision and about twice as fast), for the blocks' factors.
fn newton_work<'a>(factors: impl Iterator<Item = &'a DenseLu>) -> f64 {
    factors
        .map(|lu| {
            let m = lu.n() as f64;
            let lu_work = 2.0 * m.powi(3) / 3.0;
            let lu_work = if lu.n() >= KRYLOV_MIN_ORDER {
                lu_work / 2.0
            } else {
                lu_work
            };
            lu_work + 10.0 * m * m
        })
        .sum()
}

thread_local! {
    /// Time in [`NewtonLu`]'s factorizations and solves on this thread (diffsol constructs the
    /// linear solver itself, so it cannot be handed a counter); [`integrate`] starts it fresh and
    /// reads it ([`ThreadState`]).
    static LU_SECONDS: Cell<(Duration, Duration)> = const { Cell::new((Duration::ZERO, Duration::ZERO)) };
}

/// The Newton matrix's factorization: the partial-pivoting LU of [`DenseLu`] (LAPACK's
/// `getrf`, as in the scipy path), sequential. diffsol's own `FaerLU` pivots fully, which costs
/// about twice as much for the same solves. A matrix or block of order
/// [`crate::linalg::SINGLE_PRECISION_MIN`] or more (the clusters of a gathered suspension) is
/// factorized in single precision ([`DenseLu::factor_newton`]): the Newton iterations keep
/// their residuals in double precision, so this changes how fast they contract, and what a
/// step converges to only within the Newton tolerance (see the threshold's documentation for
/// why that stays above the one-fiber matrices).
///
/// With a block Jacobian ([`StiffOde::jacobian_blocks`] of more than one block) the Newton
/// matrix `I − c J` has the same blocks ([`BlockMat`], formed block by block by diffsol), and
/// each is factorized and solved on its own: no `n × n` array anywhere. The blocks are
/// factorized in parallel, and a block of order [`crate::linalg::PARALLEL_FACTOR_MIN`] or more
/// with faer's parallel LU (a fixed task count: the same bits for any thread count).
#[derive(Default)]
struct NewtonLu {
    matrix: Option<M>,
    factors: Factors,
    work: RefCell<Vec<f64>>,
    gathered: RefCell<Vec<f64>>,
}

/// [`NewtonLu`]'s factors.
#[derive(Default)]
enum Factors {
    /// Not factorized yet.
    #[default]
    None,
    /// One block over the whole state (the dense coupling).
    Whole(DenseLu),
    /// Each block's entries and factors.
    Blocks(Vec<(Vec<usize>, DenseLu)>),
    /// A diagonal matrix (a failed Jacobian evaluation: NaN).
    Diagonal(Vec<f64>),
}

impl NewtonLu {
    /// The Krylov refinement of `x` (the plain solve of `A x = b`) on every single-precision
    /// block ([`gmres_refine`] to [`KRYLOV_TOLERANCE`], preconditioned by the block's co-rotated
    /// factors); returns the
    /// GMRES iterations.
    fn refine(
        &self,
        action: &JacobianAction,
        rotation: &CoRotation,
        c: f64,
        b: &[f64],
        x: &mut [f64],
    ) -> usize {
        let whole: Vec<usize>;
        let blocks: Vec<(&[usize], &DenseLu)> = match &self.factors {
            Factors::Whole(lu) => {
                whole = (0..lu.n()).collect();
                vec![(&whole[..], lu)]
            }
            Factors::Blocks(blocks) => blocks.iter().map(|(g, lu)| (&g[..], lu)).collect(),
            Factors::None | Factors::Diagonal(_) => return 0,
        };
        if blocks.len() != action.blocks.len() {
            return 0;
        }
        let mut iterations = 0;
        let mut kv = Vec::new();
        for ((g, lu), act) in blocks.into_iter().zip(&action.blocks) {
            if lu.n() < KRYLOV_MIN_ORDER || act.mobility.nrows() != g.len() {
                continue;
            }
            let bg: Vec<f64> = g.iter().map(|&i| b[i]).collect();
            let mut xg: Vec<f64> = g.iter().map(|&i| x[i]).collect();
            let mut work = vec![0.0; g.len()];
            iterations += gmres_refine(
                &bg,
                &mut xg,
                c,
                KRYLOV_TOLERANCE,
                KRYLOV_MAX_ITERATIONS,
                |v, out| act.apply(v, out, &mut kv),
                |z| {
                    rotation.rotate_group(z, g, true);
                    lu.solve_in_place(z, &mut work);
                    rotation.rotate_group(z, g, false);
                },
            );
            for (&i, &v) in g.iter().zip(&xg) {
                x[i] = v;
            }
        }
        iterations
    }
}

impl LinearSolver<M> for NewtonLu {
    fn set_linearisation<C: LinearOp<V = V, T = f64, M = M, C = FaerContext>>(&mut self, op: &C) {
        let Some(matrix) = self.matrix.as_mut() else {
            return;
        };
        let start = Instant::now();
        op.matrix_inplace(matrix);
        let previous = std::mem::take(&mut self.factors);
        self.factors = match matrix.data() {
            BlockData::Blocks { groups, values } if groups.len() == 1 => {
                let n = groups[0].len();
                let a = faer::MatRef::from_column_major_slice(&values[0], n, n);
                // The previous factors' storage takes the new matrix (no allocation per LU).
                let storage = match previous {
                    Factors::Whole(lu) => Some(lu.into_storage()),
                    _ => None,
                };
                Factors::Whole(DenseLu::factor_newton(a, storage))
            }
            // The blocks in parallel (each block's factors do not depend on the others, nor
            // on the thread count: the order of the result is the blocks' order).
            BlockData::Blocks { groups, values } => {
                // Each block's previous factors' storage takes its new matrix.
                let mut storage: Vec<Option<Storage>> = match previous {
                    Factors::Blocks(old) if old.len() == groups.len() => old
                        .into_iter()
                        .map(|(_, lu)| Some(lu.into_storage()))
                        .collect(),
                    _ => Vec::new(),
                };
                storage.resize_with(groups.len(), || None);
                Factors::Blocks(
                    groups
                        .par_iter()
                        .zip(values.par_iter())
                        .zip(storage.into_par_iter())
                        .map(|((g, v), st)| {
                            let m = g.len();
                            let sub = faer::MatRef::from_column_major_slice(v, m, m);
                            (g.clone(), DenseLu::factor_newton(sub, st))
                        })
                        .collect(),
                )
            }
            BlockData::Diagonal(d) => Factors::Diagonal(d.clone()),
            BlockData::Dense(a) => Factors::Whole(DenseLu::factor_newton(a.inner().as_ref(), None)),
        };
        // The Krylov solves: on where a block is large (KRYLOV_MIN_ORDER), with the `c` of
        // this matrix, from the pivot entry of `J` and of `I − c J`.
        let large = match &self.factors {
            Factors::Whole(lu) => lu.n() >= KRYLOV_MIN_ORDER,
            Factors::Blocks(blocks) => blocks.iter().any(|(_, lu)| lu.n() >= KRYLOV_MIN_ORDER),
            Factors::None | Factors::Diagonal(_) => false,
        };
        KRYLOV.with(|k| {
            let k = &mut *k.borrow_mut();
            let c = match (k.pivot, matrix.data()) {
                (Some((b, l, j)), BlockData::Blocks { groups, values }) if b < groups.len() => {
                    let m = groups[b].len();
                    values[b].get(l * m + l).map(|a| (1.0 - a) / j)
                }
                _ => None,
            };
            k.active = large && c.is_some_and(|c| c.is_finite() && c > 0.0);
            k.c = c.unwrap_or(0.0);
            if !k.active {
                k.action = None;
            }
        });
        let work = match &self.factors {
            Factors::Whole(lu) => newton_work(std::iter::once(lu)),
            Factors::Blocks(blocks) => newton_work(blocks.iter().map(|(_, lu)| lu)),
            Factors::None | Factors::Diagonal(_) => 0.0,
        };
        NEWTON_WORK.with(|c| c.set(work));
        let spent = start.elapsed();
        LU_SECONDS.with(|c| {
            let (lu, solve) = c.get();
            c.set((lu + spent, solve));
        });
    }

    fn set_sparsity<C: LinearOp<V = V, T = f64, M = M, C = FaerContext>>(&mut self, op: &C) {
        self.matrix = Some(M::new_from_sparsity(
            op.nrows(),
            op.ncols(),
            op.sparsity(),
            *op.context(),
        ));
        self.factors = Factors::None;
    }

    fn solve_in_place(&self, b: &mut V) -> std::result::Result<(), LaError> {
        let start = Instant::now();
        // The right-hand side as given, for the Krylov refinement of the large blocks.
        let (action, c) = KRYLOV.with(|k| {
            let k = &mut *k.borrow_mut();
            let action = if k.active { k.action.take() } else { None };
            (action, k.c)
        });
        let original = action.as_ref().map(|_| values(b).to_vec());
        // x = R (I − c J_ref)⁻¹ Rᵀ b (the co-rotated solve, module documentation).
        CO_ROTATION.with(|c| {
            let c = c.borrow();
            b.for_each_batch_host([], |x, [], _| c.rotate(x, true));
        });
        let mut work = self.work.borrow_mut();
        match &self.factors {
            Factors::None => {
                return Err(LaError::Other("the Newton matrix is not factorized".into()));
            }
            Factors::Whole(lu) => {
                work.resize(lu.n(), 0.0);
                b.for_each_batch_host([], |x, [], _| lu.solve_in_place(x, &mut work));
            }
            Factors::Blocks(blocks) => {
                let mut buf = self.gathered.borrow_mut();
                b.for_each_batch_host([], |x, [], _| {
                    for (g, lu) in blocks {
                        buf.clear();
                        buf.extend(g.iter().map(|&i| x[i]));
                        work.resize(lu.n(), 0.0);
                        lu.solve_in_place(&mut buf, &mut work);
                        for (&i, &v) in g.iter().zip(buf.iter()) {
                            x[i] = v;
                        }
                    }
                });
            }
            Factors::Diagonal(d) => {
                b.for_each_batch_host([], |x, [], _| {
                    x.iter_mut().zip(d).for_each(|(xi, di)| *xi /= di);
                });
            }
        }
        CO_ROTATION.with(|c| {
            let c = c.borrow();
            b.for_each_batch_host([], |x, [], _| c.rotate(x, false));
        });
        if let (Some(action), Some(original)) = (action, original) {
            // The thread-local states are taken out while the products run in parallel (a
            // job rayon runs on this thread meanwhile may be another integration).
            let rotation = CO_ROTATION.with(|c| std::mem::take(&mut *c.borrow_mut()));
            let mut iterations = 0;
            b.for_each_batch_host([], |x, [], _| {
                iterations += self.refine(&action, &rotation, c, &original, x);
            });
            CO_ROTATION.with(|c| *c.borrow_mut() = rotation);
            KRYLOV.with(|k| {
                let k = &mut *k.borrow_mut();
                k.action = Some(action);
                k.iterations += iterations;
            });
        }
        let spent = start.elapsed();
        LU_SECONDS.with(|c| {
            let (lu, solve) = c.get();
            c.set((lu, solve + spent));
        });
        Ok(())
    }

    fn solve_transpose_in_place(&self, _b: &mut V) -> std::result::Result<(), LaError> {
        Err(LaError::Other(
            "transposed solves (adjoint sensitivities) are not used".into(),
        ))
    }
}

/// This thread's integrator state ([`LU_SECONDS`], [`NEWTON_WORK`], [`CO_ROTATION`]): a run
/// starts it fresh and, when it ends, gives back what was there before, so that a run started
/// from an observer's callback on the same thread leaves the outer run's state as it was.
struct ThreadState {
    lu_seconds: (Duration, Duration),
    newton_work: f64,
    co_rotation: CoRotation,
    krylov: Krylov,
}

impl ThreadState {
    /// Takes the current state (to be restored on drop) and starts a fresh one.
    fn enter() -> Self {
        ThreadState {
            lu_seconds: LU_SECONDS.with(|c| c.replace((Duration::ZERO, Duration::ZERO))),
            newton_work: NEWTON_WORK.with(|c| c.replace(0.0)),
            co_rotation: CO_ROTATION.with(|c| std::mem::take(&mut *c.borrow_mut())),
            krylov: KRYLOV.with(|k| std::mem::take(&mut *k.borrow_mut())),
        }
    }
}

impl Drop for ThreadState {
    fn drop(&mut self) {
        LU_SECONDS.with(|c| c.set(self.lu_seconds));
        NEWTON_WORK.with(|c| c.set(self.newton_work));
        CO_ROTATION.with(|c| *c.borrow_mut() = std::mem::take(&mut self.co_rotation));
        KRYLOV.with(|k| *k.borrow_mut() = std::mem::take(&mut self.krylov));
    }
}

fn solver_failure(e: diffsol::DiffsolError) -> Failure {
    let message = e.to_string();
    let kind = match &e {
        diffsol::DiffsolError::OdeSolverError(o) => match o {
            OdeSolverError::StepSizeTooSmall { .. } => "step_size",
            OdeSolverError::TooManyNonlinearSolverFailures { .. } => "newton",
            OdeSolverError::TooManyErrorTestFailures { .. } => "error_test",
            _ => "other",
        },
        _ => "other",
    };
    Failure::Solver { kind, message }
}

/// Checks the frame times: non-empty, strictly increasing, inside `[t_start, t_end]`.
fn check_frames(t_start: f64, t_end: f64, frames: &[f64]) -> Result<()> {
    if !(t_start.is_finite() && t_end.is_finite() && t_end > t_start) {
        return Err(FiberError::invalid(
            "t_end",
            format!("must be finite and > t_start = {t_start}, got {t_end}"),
        ));
    }
    check_finite("frame_times", frames)?;
    if frames.is_empty() || frames.windows(2).any(|w| w[1] <= w[0]) {
        return Err(FiberError::invalid(
            "frame_times",
            "must be a non-empty increasing array",
        ));
    }
    if frames[0] < t_start || frames[frames.len() - 1] > t_end {
        return Err(FiberError::invalid(
            "frame_times",
            format!("must lie in [{t_start}, {t_end}]"),
        ));
    }
    Ok(())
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
    options.check()?;
    check_frames(t_start, t_end, frames)?;
    if y0.len() != system.n_dof() {
        return Err(FiberError::invalid(
            "y0",
            format!(
                "has {} entries; expected n_dof = {}",
                y0.len(),
                system.n_dof()
            ),
        ));
    }
    check_finite("y0", y0)?;
    let start = Instant::now();
    let _outer = ThreadState::enter();
    let ctx = FaerContext::default();
    let ode = Equations {
        system,
        y0: y0.to_vec(),
        p: V::zeros(0, ctx),
        ctx,
        error: RefCell::new(None),
        n_rhs: Cell::new(0),
        n_jac: Cell::new(0),
        t_rhs: Cell::new(Duration::ZERO),
        t_jac: Cell::new(Duration::ZERO),
    };
    let mut run = BdfRun {
        outcome: Outcome::Completed,
        t: t_start,
        n_frames: 0,
        stats: BdfStats::default(),
    };
    let mut k = 0;
    // A frame at the start is the initial state itself.
    if frames[0] == t_start {
        if observer.frame(0, t_start, y0).is_break() {
            run.outcome = Outcome::Stopped;
            return Ok(finish(run, &ode, None, start));
        }
        k = 1;
        run.n_frames = 1;
    }
    if k == frames.len() {
        return Ok(finish(run, &ode, None, start));
    }
    let mut problem = match OdeBuilder::<M>::new()
        .t0(t_start)
        .rtol(options.rtol)
        .atol([options.atol])
        .build_from_eqn(ode)
    {
        Ok(p) => p,
        Err(e) => {
            // build_from_eqn consumed the equations: nothing was evaluated yet.
            run.outcome = Outcome::Failed(solver_failure(e));
            run.stats.seconds_total = start.elapsed().as_secs_f64();
            return Ok(run);
        }
    };
    problem.ode_options.max_number_timesteps = usize::MAX;
    problem.ode_options.pi_control_proportional = STEP_CONTROL_PROPORTIONAL;
    problem.ode_options.pi_control_integral = STEP_CONTROL_INTEGRAL;
    let problem = problem;
    let ode = &problem.eqn;
    let mut solver = match problem.bdf::<NewtonLu>() {
        Ok(s) => s,
        Err(e) => {
            let failure = match ode.error.borrow_mut().take() {
                Some(err) => Failure::Evaluation(err),
                None => solver_failure(e),
            };
            run.outcome = Outcome::Failed(failure);
            return Ok(finish(run, ode, None, start));
        }
    };
    let mut frame = V::zeros(y0.len(), ode.ctx);
    // With a finite max_step, each stop time is one max_step ahead (diffsol has no step
    // bound; a stop time shortens the step that would pass it). A stop within roundoff of
    // t_end is t_end itself, so the last one is never a zero-length step.
    let stop_at = |t: f64| -> f64 {
        let next = t + options.max_step;
        if next >= t_end - 1e-9 * options.max_step.min(t_end - t_start) {
            t_end
        } else {
            next
        }
    };
    let mut tstop = stop_at(t_start);
    let mut stop_set = solver.set_stop_time(tstop);
    let mut iterations_before = 0;
    let refresh_limit = REFRESH_WORTH_RHS * system.rhs_work();
    loop {
        if let Err(e) = stop_set {
            run.outcome = Outcome::Failed(solver_failure(e));
            break;
        }
        let step = solver.step();
        if let Some(err) = ode.error.borrow_mut().take() {
            run.outcome = Outcome::Failed(Failure::Evaluation(err));
            break;
        }
        let reason = match step {
            Ok(r) => r,
            Err(e) => {
                run.outcome = Outcome::Failed(solver_failure(e));
                break;
            }
        };
        let (t, h) = {
            let st = solver.state();
            (st.t, st.h)
        };
        // A step that needed REFRESH_AFTER_ITERATIONS Newton iterations had a stale J: where
        // that pays, it is re-evaluated now, at the accepted state (diffsol's checkpoint
        // refreshes J and the Newton matrix; the returned copy of the state is not needed).
        let iterations = solver
            .get_statistics()
            .number_of_nonlinear_solver_iterations;
        if iterations - iterations_before >= REFRESH_AFTER_ITERATIONS
            && NEWTON_WORK.with(Cell::get) + system.jacobian_work() <= refresh_limit
        {
            let _ = solver.checkpoint();
        }
        iterations_before = solver
            .get_statistics()
            .number_of_nonlinear_solver_iterations;
        run.t = t;
        let info = StepInfo {
            t,
            h,
            order: solver.order(),
            n_steps: solver.get_statistics().number_of_steps,
        };
        if observer.step(&info).is_break() {
            run.outcome = Outcome::Stopped;
            break;
        }
        let at_end = matches!(reason, OdeSolverStopReason::TstopReached) && tstop >= t_end;
        let mut stopped = false;
        while k < frames.len() && (frames[k] <= t || at_end) {
            let tf = frames[k].min(t);
            let y = if tf == t {
                solver.state().y
            } else {
                if let Err(e) = solver.interpolate_inplace(tf, &mut frame) {
                    run.outcome = Outcome::Failed(solver_failure(e));
                    stopped = true;
                    break;
                }
                &frame
            };
            if observer.frame(k, frames[k], values(y)).is_break() {
                run.outcome = Outcome::Stopped;
                stopped = true;
                break;
            }
            k += 1;
        }
        run.n_frames = k;
        if stopped || k == frames.len() {
            break;
        }
        if matches!(reason, OdeSolverStopReason::TstopReached) {
            tstop = stop_at(t);
            stop_set = solver.set_stop_time(tstop);
        }
    }
    let stats = solver.get_statistics().clone();
    drop(solver);
    Ok(finish(run, ode, Some(stats), start))
}

fn finish<S: StiffOde>(
    mut run: BdfRun,
    ode: &Equations<'_, S>,
    solver: Option<OdeSolverStatistics>,
    start: Instant,
) -> BdfRun {
    let s = &mut run.stats;
    if let Some(st) = solver {
        s.n_steps = st.number_of_steps;
        s.n_lu = st.number_of_linear_solver_setups;
        s.n_newton_iterations = st.number_of_nonlinear_solver_iterations;
        s.n_newton_failures = st.number_of_nonlinear_solver_fails;
        s.n_error_test_failures = st.number_of_error_test_failures;
    }
    s.n_rhs = ode.n_rhs.get();
    s.n_jacobian = ode.n_jac.get();
    s.n_krylov_iterations = KRYLOV.with(|k| k.borrow().iterations);
    s.seconds_rhs = ode.t_rhs.get().as_secs_f64();
    s.seconds_jacobian = ode.t_jac.get().as_secs_f64();
    let (lu, solve) = LU_SECONDS.with(Cell::get);
    // The Jacobian evaluations diffsol asks for happen while it forms the Newton matrix.
    s.seconds_lu = (lu.as_secs_f64() - s.seconds_jacobian).max(0.0);
    s.seconds_solve = solve.as_secs_f64();
    s.seconds_total = start.elapsed().as_secs_f64();
    run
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
