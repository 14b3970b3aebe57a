//! Frame output and the run's summary: the frames due after an accepted step (from the
//! BDF interpolant), the frame at the start, and the statistics of the finished run.

use super::*;

pub(super) fn finish<S: StiffOde>(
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

/// The frame at `t_start`, if `frames` begins there: the initial state itself. `Break` when
/// the observer stopped the run; else `Continue` with the index of the next frame due.
pub(super) fn initial_frame(
    frames: &[f64],
    t_start: f64,
    y0: &[f64],
    observer: &mut impl Observer,
    run: &mut BdfRun,
) -> ControlFlow<(), usize> {
    if frames[0] != t_start {
        return ControlFlow::Continue(0);
    }
    if observer.frame(0, t_start, y0).is_break() {
        run.outcome = Outcome::Stopped;
        return ControlFlow::Break(());
    }
    run.n_frames = 1;
    ControlFlow::Continue(1)
}

/// Delivers the frames due after the accepted step to `t` (`frames[k] ≤ t`, or all that are
/// left when the step reached `t_end`, `at_end`) from the BDF interpolant (the state itself at
/// `t`), advancing `k`. `Break` when the observer stopped the run or the interpolation failed
/// (`run.outcome` says which).
pub(super) fn deliver<'a, S: StiffOde>(
    solver: &Solver<'a, '_, S>,
    frames: &[f64],
    k: &mut usize,
    at_end: bool,
    frame: &mut V,
    observer: &mut impl Observer,
    run: &mut BdfRun,
) -> ControlFlow<()> {
    let t = solver.state().t;
    while *k < frames.len() && (frames[*k] <= t || at_end) {
        let tf = frames[*k].min(t);
        let y = if tf == t {
            solver.state().y
        } else {
            if let Err(e) = solver.interpolate_inplace(tf, frame) {
                run.outcome = Outcome::Failed(setup::solver_failure(e));
                return ControlFlow::Break(());
            }
            &*frame
        };
        if observer.frame(*k, frames[*k], values(y)).is_break() {
            run.outcome = Outcome::Stopped;
            return ControlFlow::Break(());
        }
        *k += 1;
    }
    ControlFlow::Continue(())
}
