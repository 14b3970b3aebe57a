//! The exceptions of `fiberrs._core` and the one mapping of [`FiberError`] to them.

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

use crate::error::FiberError;

create_exception!(
    fiberrs._core,
    FiberrsError,
    PyException,
    "Base class of every exception fiberrs raises on purpose (re-exported as fiberrs.FiberrsError)."
);

/// An exception class of `fiberrs._core` deriving from [`FiberrsError`] and a built-in
/// exception (so `except ValueError` / `except MemoryError` written before it keep working).
/// `create_exception!` takes one base; a class with two is made by calling `type`.
pub(super) struct DomainError {
    /// The class name in `fiberrs._core`.
    pub(super) name: &'static str,
    builtin: fn(Python<'_>) -> Bound<'_, PyType>,
    doc: &'static str,
    class: PyOnceLock<Py<PyType>>,
}

impl DomainError {
    const fn new(
        name: &'static str,
        builtin: fn(Python<'_>) -> Bound<'_, PyType>,
        doc: &'static str,
    ) -> Self {
        DomainError {
            name,
            builtin,
            doc,
            class: PyOnceLock::new(),
        }
    }

    /// The class, created on first use.
    pub(super) fn class<'py>(&self, py: Python<'py>) -> PyResult<&Bound<'py, PyType>> {
        self.class
            .get_or_try_init(py, || {
                let bases = PyTuple::new(py, [py.get_type::<FiberrsError>(), (self.builtin)(py)])?;
                let ns = PyDict::new(py);
                ns.set_item("__module__", "fiberrs._core")?;
                ns.set_item("__doc__", self.doc)?;
                let ty = py
                    .import("builtins")?
                    .getattr("type")?
                    .call1((self.name, bases, ns))?;
                Ok::<_, PyErr>(ty.cast_into::<PyType>()?.unbind())
            })
            .map(|t| t.bind(py))
    }

    /// An instance with `message`, or the error of creating the class.
    fn err(&self, message: String) -> PyErr {
        Python::attach(|py| match self.class(py) {
            Ok(ty) => PyErr::from_type(ty.clone(), message),
            Err(e) => e,
        })
    }
}

pub(super) static INVALID_ARGUMENT: DomainError = DomainError::new(
    "InvalidArgumentError",
    |py| py.get_type::<PyValueError>(),
    "An argument of the core has the wrong shape, a non-finite entry or a value out of range; \
     the message names it and the allowed range (a ValueError).",
);
pub(super) static NON_FINITE: DomainError = DomainError::new(
    "NonFiniteError",
    |py| py.get_type::<PyValueError>(),
    "A state vector or a computed velocity/Jacobian is not finite (a ValueError).",
);
pub(super) static SINGULAR_MOBILITY: DomainError = DomainError::new(
    "SingularMobilityError",
    |py| py.get_type::<PyValueError>(),
    "The obstacle mobility M_OO is not symmetric positive definite: obstacle beads are \
     coincident or nested (a ValueError).",
);
pub(super) static TOO_LARGE: DomainError = DomainError::new(
    "TooLargeError",
    |py| py.get_type::<PyMemoryError>(),
    "A dense matrix or the state would not fit in the available memory (a MemoryError).",
);

pub(super) static SOLVER_CONVERGENCE: DomainError = DomainError::new(
    "SolverConvergenceError",
    |py| py.get_type::<PyRuntimeError>(),
    "An iterative obstacle solve (conjugate gradients) stopped before its tolerance; the \
     message gives the iterations and the residual reached (a RuntimeError).",
);

impl From<FiberError> for PyErr {
    /// The one mapping of core errors to Python exceptions.
    fn from(e: FiberError) -> PyErr {
        let class = match e {
            FiberError::InvalidArgument { .. } => &INVALID_ARGUMENT,
            FiberError::NonFinite { .. } => &NON_FINITE,
            FiberError::NotPositiveDefinite { .. } => &SINGULAR_MOBILITY,
            FiberError::TooLarge { .. } => &TOO_LARGE,
            FiberError::SolverNotConverged { .. } => &SOLVER_CONVERGENCE,
        };
        class.err(e.to_string())
    }
}

/// [`FiberError::InvalidArgument`] as a Python exception (`name: message`).
pub(super) fn invalid(name: impl Into<String>, message: impl Into<String>) -> PyErr {
    FiberError::invalid(name, message).into()
}
