//! The stepping loop of a run: BDF steps towards stop times one `max_step` apart, the Jacobian
//! refresh after slow Newton convergence, the observer's view of each accepted step and the
//! frames due after it.

use super::*;

/// The times of a run: its interval and the frame times inside it.
pub(super) struct Span<'f> {
    /// Start of the run.
    pub(super) t_start: f64,
    /// End of the run.
    pub(super) t_end: f64,
    /// The frame times (increasing, inside `[t_start, t_end]`).
    pub(super) frames: &'f [f64],
}

impl Span<'_> {
    /// The stop time after `t`: one `max_step` ahead with a finite `max_step` (diffsol has no
    /// step bound; a stop time shortens the step that would pass it). A stop within roundoff
    /// of `t_end` is `t_end` itself, so the last one is never a zero-length step.
    fn stop_after(&self, t: f64, max_step: f64) -> f64 {
        let next = t + max_step;
        if next >= self.t_end - 1e-9 * max_step.min(self.t_end - self.t_start) {
            self.t_end
        } else {
            next
        }
    }
}

/// Steps `solver` from the start of `span` until every frame from `k` on is delivered, the
/// observer stops the run or a step fails (`run` records the outcome, the time reached and the
/// frames delivered).
pub(super) fn run<'a, S: StiffOde>(
    solver: &mut Solver<'a, '_, S>,
    system: &S,
    span: &Span<'_>,
    mut k: usize,
    options: &BdfOptions,
    observer: &mut impl Observer,
    run: &mut BdfRun,
) {
    let ode = solver.problem().eqn();
    let mut frame = V::zeros(ode.y0.len(), ode.ctx);
    let mut tstop = span.stop_after(span.t_start, options.max_step);
    let mut stop_set = solver.set_stop_time(tstop);
    let mut iterations_before = 0;
    let refresh_limit = REFRESH_WORTH_RHS * system.rhs_work();
    loop {
        if let Err(e) = stop_set {
            run.outcome = Outcome::Failed(setup::solver_failure(e));
            break;
        }
        let step = solver.step();
        if let Some(err) = solver.problem().eqn().error.borrow_mut().take() {
            run.outcome = Outcome::Failed(Failure::Evaluation(err));
            break;
        }
        let reason = match step {
            Ok(r) => r,
            Err(e) => {
                run.outcome = Outcome::Failed(setup::solver_failure(e));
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
        let at_end = matches!(reason, OdeSolverStopReason::TstopReached) && tstop >= span.t_end;
        let delivered = frames::deliver(
            solver,
            span.frames,
            &mut k,
            at_end,
            &mut frame,
            observer,
            run,
        );
        run.n_frames = k;
        if delivered.is_break() || k == span.frames.len() {
            break;
        }
        if matches!(reason, OdeSolverStopReason::TstopReached) {
            tstop = span.stop_after(t, options.max_step);
            stop_set = solver.set_stop_time(tstop);
        }
    }
}
