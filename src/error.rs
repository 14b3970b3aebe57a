//! Errors of the numerical core. Every fallible entry point returns [`FiberError`]; the Python
//! bindings map each variant to its own exception class (`fiberrs._core.InvalidArgumentError`,
//! `NonFiniteError`, `SingularMobilityError` — all `ValueError`s —, `TooLargeError`, a
//! `MemoryError`, and `SolverConvergenceError`, a `RuntimeError`), all subclasses of `fiberrs.FiberrsError`.

use thiserror::Error;

/// What can go wrong in the core. Messages name the offending parameter and the allowed range.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FiberError {
    /// An argument has the wrong shape, a non-finite entry or a value out of range.
    #[error("{name}: {message}")]
    InvalidArgument {
        /// The argument (e.g. `fibers[0].radius`).
        name: String,
        /// The rule it breaks and the value given.
        message: String,
    },

    /// The obstacle mobility could not be Cholesky-factorized.
    #[error(
        "obstacle mobility M_OO is not positive definite (pivot {pivot} of {size}); \
         obstacle beads are probably coincident or nested: check obstacle_positions/obstacle_radii"
    )]
    NotPositiveDefinite {
        /// Index of the failing pivot.
        pivot: usize,
        /// Order of the matrix.
        size: usize,
    },

    /// A dense matrix would not fit in memory.
    #[error(
        "{what} needs {needed_bytes} bytes ({needed_gib:.2} GiB) but only {available_bytes} bytes \
         ({available_gib:.2} GiB) are available; reduce the number of beads"
    )]
    TooLarge {
        /// What would be allocated.
        what: String,
        /// Bytes it needs.
        needed_bytes: u64,
        /// The same in GiB.
        needed_gib: f64,
        /// Bytes available (`MemAvailable`).
        available_bytes: u64,
        /// The same in GiB.
        available_gib: f64,
    },

    /// An iterative solve stopped before reaching its tolerance (the result is discarded, never
    /// returned as a velocity).
    #[error(
        "{what} did not converge: relative residual {residual:.3e} after {iterations} \
         iterations, tolerance {tolerance:.3e}; raise solver_max_iterations or \
         solver_tolerance, or use obstacle_solver = \"dense\" if it fits"
    )]
    SolverNotConverged {
        /// The solve (e.g. `the obstacle flow response λ∞`).
        what: String,
        /// Iterations taken.
        iterations: usize,
        /// Relative residual `‖b − M x‖/‖b‖` reached.
        residual: f64,
        /// Relative residual asked for.
        tolerance: f64,
    },

    /// A state vector or a computed quantity is not finite.
    #[error("{what} is not finite{detail}")]
    NonFinite {
        /// The quantity (e.g. `state y`, `fiber velocity`).
        what: String,
        /// Where: entry and bead (may be empty).
        detail: String,
    },
}

impl FiberError {
    /// Shorthand for [`FiberError::InvalidArgument`].
    pub fn invalid(name: impl Into<String>, message: impl Into<String>) -> Self {
        FiberError::InvalidArgument {
            name: name.into(),
            message: message.into(),
        }
    }
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, FiberError>;

/// Checks that every entry of `values` is finite.
pub fn check_finite(name: &str, values: &[f64]) -> Result<()> {
    if all_finite(values) {
        return Ok(());
    }
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(FiberError::invalid(
            name,
            format!("entry {k} is {}; all entries must be finite", values[k]),
        )),
    }
}

/// Whether every entry of `values` is finite: one branch-free pass (vectorized), for the
/// checks on the integrator's hot path; the offending entry is then found by a second pass.
pub fn all_finite(values: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    // An entry is infinite or NaN when its exponent bits are all ones.
    !values.chunks(8).any(|c| {
        c.iter()
            .fold(false, |bad, v| bad | (v.to_bits() & EXPONENT == EXPONENT))
    })
}

/// Checks that every entry of `values` is finite and strictly positive.
pub fn check_positive(name: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        None => Ok(()),
        Some(k) => Err(FiberError::invalid(
            name,
            format!("entry {k} is {}; must be finite and > 0", values[k]),
        )),
    }
}

/// Checks a scalar parameter is finite and strictly positive.
pub fn check_positive_scalar(name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(FiberError::invalid(
            name,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// Memory available for new allocations, in bytes (Linux `MemAvailable`; `None` elsewhere).
pub fn available_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Allocations below this size are not checked (no system call on hot paths).
const UNCHECKED_BYTES: u64 = 64 << 20;

/// Refuses an allocation of `needed_bytes` for `what` when it exceeds 80% of available memory.
pub fn check_memory(what: &str, needed_bytes: u64) -> Result<()> {
    const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
    if needed_bytes < UNCHECKED_BYTES {
        return Ok(());
    }
    if let Some(avail) = available_memory_bytes() {
        if (needed_bytes as f64) > 0.8 * avail as f64 {
            return Err(FiberError::TooLarge {
                what: what.to_string(),
                needed_bytes,
                needed_gib: needed_bytes as f64 / GIB,
                available_bytes: avail,
                available_gib: avail as f64 / GIB,
            });
        }
    }
    Ok(())
}
