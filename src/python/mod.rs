//! Python bindings (`fiberrs._core`): conversion and validation of arrays ([`convert`]), the
//! exceptions and the mapping of core errors to them ([`errors`]), the `System` class
//! ([`system`]), the free functions ([`kernels`]) and the periodic mobility ([`periodic`]); GIL release around the numerical work. No
//! numerics here.

mod brownian;
mod convert;
mod errors;
mod kernels;
mod periodic;
mod system;

use pyo3::prelude::*;

use errors::*;
use kernels::*;
use periodic::{cell_geometry, PyPeriodicMobility};
use system::PySystem;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rpy_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(rpy_matvec, m)?)?;
    m.add_function(wrap_pyfunction!(rpy_matvec_rect, m)?)?;
    m.add_function(wrap_pyfunction!(rpy_coefficients, m)?)?;
    m.add_class::<PySystem>()?;
    m.add_class::<PyPeriodicMobility>()?;
    m.add_function(wrap_pyfunction!(cell_geometry, m)?)?;
    m.add_function(wrap_pyfunction!(flow_kinds, m)?)?;
    m.add_class::<PyLuFactor>()?;
    m.add_function(wrap_pyfunction!(lu_factor, m)?)?;
    m.add_function(wrap_pyfunction!(mirror_symmetric, m)?)?;
    m.add_function(wrap_pyfunction!(flow_mirror_symmetric, m)?)?;
    m.add_function(wrap_pyfunction!(defaults, m)?)?;
    m.add("FiberrsError", m.py().get_type::<FiberrsError>())?;
    for e in [
        &INVALID_ARGUMENT,
        &NON_FINITE,
        &SINGULAR_MOBILITY,
        &TOO_LARGE,
        &SOLVER_CONVERGENCE,
    ] {
        m.add(e.name, e.class(m.py())?)?;
    }
    m.add_function(wrap_pyfunction!(build_info, m)?)?;
    m.add_function(wrap_pyfunction!(isa, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
