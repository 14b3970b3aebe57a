//! Set-up of a run: the checks of its arguments, the equations and the diffsol problem, and
//! the mapping of diffsol's failures.

use super::*;

pub(super) fn solver_failure(e: diffsol::DiffsolError) -> Failure {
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
pub(super) fn check_frames(t_start: f64, t_end: f64, frames: &[f64]) -> Result<()> {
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

/// The checks of [`integrate`]'s arguments: the options, the frame times and the initial
/// state (its length `n_dof`, finite).
pub(super) fn check_arguments<S: StiffOde>(
    system: &S,
    y0: &[f64],
    t_start: f64,
    t_end: f64,
    frames: &[f64],
    options: &BdfOptions,
) -> Result<()> {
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
    check_finite("y0", y0)
}

/// The [`Equations`] of a run of `system` from `y0`, nothing evaluated yet.
pub(super) fn equations<'s, S: StiffOde>(system: &'s S, y0: &[f64]) -> Equations<'s, S> {
    let ctx = FaerContext::default();
    Equations {
        system,
        y0: y0.to_vec(),
        p: V::zeros(0, ctx),
        ctx,
        error: RefCell::new(None),
        n_rhs: Cell::new(0),
        n_jac: Cell::new(0),
        t_rhs: Cell::new(Duration::ZERO),
        t_jac: Cell::new(Duration::ZERO),
    }
}

/// The diffsol problem of `ode` from `t_start` with the tolerances of `options`, no bound on
/// the number of steps and the step-size controller's gains.
pub(super) fn problem<'s, S: StiffOde>(
    ode: Equations<'s, S>,
    t_start: f64,
    options: &BdfOptions,
) -> std::result::Result<diffsol::OdeSolverProblem<Equations<'s, S>>, diffsol::DiffsolError> {
    let mut problem = OdeBuilder::<M>::new()
        .t0(t_start)
        .rtol(options.rtol)
        .atol([options.atol])
        .build_from_eqn(ode)?;
    problem.ode_options.max_number_timesteps = usize::MAX;
    problem.ode_options.pi_control_proportional = STEP_CONTROL_PROPORTIONAL;
    problem.ode_options.pi_control_integral = STEP_CONTROL_INTEGRAL;
    Ok(problem)
}
