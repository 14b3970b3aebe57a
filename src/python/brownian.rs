//! The bindings of the Brownian integrator ([`crate::brownian`], SPEC §13): the run with its
//! frame and step callbacks, and single draws of the noise and of the drift (for the checks).
//! No numerics here.

use numpy::{PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::ops::ControlFlow;

use super::convert::read_array;
use super::errors::invalid;
use crate::brownian::{self, Brownian, BrownianObserver, BrownianOptions, NoiseMethod, RngState};
use crate::integrator::{Failure, Outcome, StepInfo};
use crate::system::System;

/// The noise method of a name (`"auto"`, `"cholesky"`, `"lanczos"`).
pub(super) fn noise_method(name: &str) -> PyResult<NoiseMethod> {
    match name {
        "auto" => Ok(NoiseMethod::Auto),
        "cholesky" => Ok(NoiseMethod::Cholesky),
        "lanczos" => Ok(NoiseMethod::Lanczos),
        _ => Err(invalid(
            "noise",
            format!("must be 'auto', 'cholesky' or 'lanczos', got {name:?}"),
        )),
    }
}

fn noise_name(m: NoiseMethod) -> &'static str {
    match m {
        NoiseMethod::Auto => "auto",
        NoiseMethod::Cholesky => "cholesky",
        NoiseMethod::Lanczos => "lanczos",
    }
}

/// The options of a run from the keyword arguments (checked by the core).
#[allow(clippy::too_many_arguments)]
pub(super) fn options(
    kt: f64,
    dt: f64,
    seed: u64,
    noise: &str,
    lanczos_tolerance: f64,
    theta: f64,
    drift: bool,
) -> PyResult<BrownianOptions> {
    Ok(BrownianOptions {
        kt,
        dt,
        seed,
        noise: noise_method(noise)?,
        lanczos_tolerance,
        theta,
        drift,
        ..BrownianOptions::default()
    })
}

/// Calls `on_frame(k, t, y, word_pos)` and `on_step(t, h, order)` with the GIL held, keeping the
/// first exception (a callback's, or `KeyboardInterrupt` from a signal).
struct PyBrownianObserver {
    on_frame: Py<PyAny>,
    on_step: Option<Py<PyAny>>,
    error: Option<PyErr>,
}

impl BrownianObserver for PyBrownianObserver {
    fn frame(&mut self, k: usize, t: f64, y: &[f64], rng: RngState) -> ControlFlow<()> {
        Python::attach(|py| {
            let arr = numpy::PyArray1::from_slice(py, y);
            match self
                .on_frame
                .call1(py, (k, t, arr, rng.word_pos))
                .and_then(|v| v.is_truthy(py))
            {
                Ok(false) => ControlFlow::Continue(()),
                Ok(true) => ControlFlow::Break(()),
                Err(e) => {
                    self.error = Some(e);
                    ControlFlow::Break(())
                }
            }
        })
    }

    fn step(&mut self, info: &StepInfo) -> ControlFlow<()> {
        Python::attach(|py| {
            let r = py.check_signals().and_then(|()| match &self.on_step {
                Some(f) => f.call1(py, (info.t, info.h, info.order)).map(|_| ()),
                None => Ok(()),
            });
            match r {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    self.error = Some(e);
                    ControlFlow::Break(())
                }
            }
        })
    }
}

/// `System.integrate_brownian` (see `fiberrs/_core.pyi`).
#[allow(clippy::too_many_arguments)]
pub(super) fn integrate<'py>(
    py: Python<'py>,
    system: &System,
    y0: &Bound<'py, PyAny>,
    t_start: f64,
    frame_times: &Bound<'py, PyAny>,
    options: BrownianOptions,
    word_pos: u128,
    on_frame: Py<PyAny>,
    on_step: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (y, _) = read_array(y0, "y0", &[Some(system.n_dof())])?;
    let (frames, _) = read_array(frame_times, "frame_times", &[None])?;
    let mut observer = PyBrownianObserver {
        on_frame,
        on_step,
        error: None,
    };
    let run = py.detach(|| {
        brownian::integrate(
            system,
            &y,
            t_start,
            &frames,
            &options,
            word_pos,
            &mut observer,
        )
    })?;
    if let Some(err) = observer.error {
        return Err(err);
    }
    let d = PyDict::new(py);
    let (status, message, error): (&str, String, Option<PyErr>) = match run.outcome {
        Outcome::Completed => ("completed", String::new(), None),
        Outcome::Stopped => ("stopped", String::new(), None),
        Outcome::Failed(Failure::Evaluation(e)) => ("failed", e.to_string(), Some(e.into())),
        Outcome::Failed(Failure::Solver { message, .. }) => ("failed", message, None),
    };
    d.set_item("status", status)?;
    d.set_item("message", message)?;
    d.set_item("error", error.map(|e| e.into_value(py)))?;
    d.set_item("time", run.t)?;
    d.set_item("n_frames", run.n_frames)?;
    d.set_item("word_pos", run.rng.word_pos)?;
    d.set_item("noise", noise_name(run.noise))?;
    let s = run.stats;
    d.set_item("n_steps", s.n_steps)?;
    d.set_item("n_rhs", s.n_rhs)?;
    d.set_item("n_lanczos_iterations", s.n_lanczos_iterations)?;
    d.set_item("lanczos_error", s.lanczos_error)?;
    for (key, seconds) in [
        ("seconds_rhs", s.seconds_rhs),
        ("seconds_drift", s.seconds_drift),
        ("seconds_noise", s.seconds_noise),
        ("seconds_jacobian", s.seconds_jacobian),
        ("seconds_solve", s.seconds_solve),
        ("seconds_total", s.seconds_total),
    ] {
        d.set_item(key, seconds)?;
    }
    Ok(d)
}

/// `System.brownian_samples` (see `fiberrs/_core.pyi`): `n` draws of the noise
/// `M_eff^{1/2} W` (`what = "noise"`) or of the RFD divergence (`what = "divergence"`) at one
/// state, `(n, n_dof)`.
pub(super) fn samples<'py>(
    py: Python<'py>,
    system: &System,
    y: &Bound<'py, PyAny>,
    n: usize,
    what: &str,
    options: BrownianOptions,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = system.n_dof();
    let (y, _) = read_array(y, "y", &[Some(m)])?;
    if !matches!(what, "noise" | "divergence") {
        return Err(invalid(
            "what",
            format!("must be 'noise' or 'divergence', got {what:?}"),
        ));
    }
    let out = py.detach(|| -> crate::Result<Vec<f64>> {
        let mut bm = Brownian::new(system, options, 0)?;
        let mut out = Vec::with_capacity(n * m);
        for _ in 0..n {
            if what == "noise" {
                out.extend(bm.draw_noise(&y)?.noise);
            } else {
                out.extend(bm.draw_divergence(&y)?);
            }
        }
        Ok(out)
    })?;
    numpy::PyArray1::from_vec(py, out).reshape([n, m])
}
