//! The periodic mobility of `fiberrs._core` (SPEC §12): the cell's check, the `PeriodicMobility`
//! class (an Ewald split kept for repeated products) and the cell of the top-level functions.

use numpy::PyArray2;
use pyo3::prelude::*;

use super::convert::*;
use super::errors::*;
use crate::cell::Cell;
use crate::periodic::{EwaldSplit, WaveMethod, DEFAULT_TOLERANCE};
use crate::{rpy, simd};

/// A cell from its `(3, 3)` lattice vectors (one per row); errors name `cell.vectors`.
pub(super) fn read_cell(obj: &Bound<'_, PyAny>) -> PyResult<Cell> {
    let (v, _) = read_array(obj, "cell.vectors", &[Some(3), Some(3)])?;
    Ok(Cell::new([
        [v[0], v[1], v[2]],
        [v[3], v[4], v[5]],
        [v[6], v[7], v[8]],
    ])?)
}

/// The wave-space method from its name (`None`: chosen by cost).
fn read_method(method: Option<&str>) -> PyResult<Option<WaveMethod>> {
    match method {
        None => Ok(None),
        Some("direct") => Ok(Some(WaveMethod::Direct)),
        Some("spectral") => Ok(Some(WaveMethod::Spectral)),
        Some(other) => Err(invalid(
            "method",
            format!("must be None, 'direct' or 'spectral', got {other:?}"),
        )),
    }
}

/// The volume and the lattice vectors' lengths of a cell `(3, 3)` (rows the vectors), checked:
/// finite, linearly independent.
#[pyfunction]
pub(super) fn cell_geometry(vectors: &Bound<'_, PyAny>) -> PyResult<(f64, [f64; 3])> {
    let cell = read_cell(vectors)?;
    Ok((cell.volume(), cell.lengths()))
}

/// The Ewald split of the periodic RPY mobility for one cell, kept for repeated products.
#[pyclass(name = "PeriodicMobility", module = "fiberrs._core", frozen)]
pub(super) struct PyPeriodicMobility {
    split: EwaldSplit,
}

/// The split of `cell` for `n_beads` beads of radii up to `max_radius`, method and `ξ` chosen
/// by cost unless `method` is given.
fn build_split(
    cell: &Cell,
    n_beads: usize,
    max_radius: f64,
    viscosity: f64,
    tolerance: f64,
    method: Option<WaveMethod>,
) -> crate::Result<EwaldSplit> {
    match method {
        None => EwaldSplit::new(cell, n_beads, max_radius, viscosity, tolerance),
        Some(m) => EwaldSplit::with_method(cell, n_beads, max_radius, viscosity, tolerance, m),
    }
}

impl PyPeriodicMobility {
    /// Wraps a split (a scene's, [`crate::system::System::periodic`]).
    pub(super) fn from_split(split: EwaldSplit) -> Self {
        PyPeriodicMobility { split }
    }
}

#[pymethods]
impl PyPeriodicMobility {
    #[new]
    #[pyo3(signature = (cell, n_beads, max_radius, viscosity = rpy::DEFAULT_VISCOSITY, tolerance = DEFAULT_TOLERANCE, method = None))]
    fn new(
        py: Python<'_>,
        cell: &Bound<'_, PyAny>,
        n_beads: usize,
        max_radius: f64,
        viscosity: f64,
        tolerance: f64,
        method: Option<&str>,
    ) -> PyResult<Self> {
        simd::isa_from_env()?;
        let cell = read_cell(cell)?;
        let method = read_method(method)?;
        let split =
            py.detach(|| build_split(&cell, n_beads, max_radius, viscosity, tolerance, method))?;
        Ok(PyPeriodicMobility { split })
    }

    /// The splitting parameter `ξ` (1/length).
    #[getter]
    fn xi(&self) -> f64 {
        self.split.xi()
    }
    /// The real-space cutoff (length).
    #[getter]
    fn r_cut(&self) -> f64 {
        self.split.r_cut()
    }
    /// The wave-space cutoff (1/length).
    #[getter]
    fn k_cut(&self) -> f64 {
        self.split.k_cut()
    }
    /// `"direct"` or `"spectral"`: how the products' wave-space sum is computed.
    #[getter]
    fn method(&self) -> &'static str {
        match self.split.method() {
            WaveMethod::Direct => "direct",
            WaveMethod::Spectral => "spectral",
        }
    }
    /// The tolerance asked for.
    #[getter]
    fn tolerance(&self) -> f64 {
        self.split.tolerance()
    }
    /// The estimated largest block-entry error of the truncated sums, relative to
    /// `1/(6πη a_max)`.
    #[getter]
    fn tolerance_reached(&self) -> f64 {
        self.split.tolerance_reached()
    }
    /// The number of explicit wave vectors (one of each `±k`).
    #[getter]
    fn wave_count(&self) -> usize {
        self.split.wave_count()
    }
    /// The spectral grid's shape, `None` for the direct method.
    #[getter]
    fn grid_shape(&self) -> Option<[usize; 3]> {
        self.split.grid_shape()
    }

    /// The dense periodic mobility `(3N, 3N)`.
    fn matrix<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        radii: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (p, r) = read_beads(positions, radii, "positions", "radii")?;
        let m = py.detach(|| self.split.matrix(&p, &r))?;
        to_square(py, m, 3 * r.len())
    }

    /// The product `U = M^per F`, `(N, 3)`.
    fn matvec<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        radii: &Bound<'py, PyAny>,
        forces: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (p, r) = read_beads(positions, radii, "positions", "radii")?;
        let (f, _) = read_array(forces, "forces", &[Some(r.len()), Some(3)])?;
        let u = py.detach(|| self.split.matvec(&p, &r, &f))?;
        to_n3(py, u)
    }

    /// The rectangular product `U_T = M^per_TS F_S`, `(N_T, 3)`.
    fn matvec_rect<'py>(
        &self,
        py: Python<'py>,
        targets: &Bound<'py, PyAny>,
        target_radii: &Bound<'py, PyAny>,
        sources: &Bound<'py, PyAny>,
        source_radii: &Bound<'py, PyAny>,
        forces: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (t, tr) = read_beads(targets, target_radii, "targets", "target_radii")?;
        let (s, sr) = read_beads(sources, source_radii, "sources", "source_radii")?;
        let (f, _) = read_array(forces, "forces", &[Some(sr.len()), Some(3)])?;
        let u = py.detach(|| self.split.matvec_rect(&t, &tr, &s, &sr, &f))?;
        to_n3(py, u)
    }

    fn __repr__(&self) -> String {
        format!(
            "PeriodicMobility(method={:?}, xi={:.6}, r_cut={:.6}, k_cut={:.6}, tolerance={:e})",
            self.method(),
            self.xi(),
            self.r_cut(),
            self.k_cut(),
            self.tolerance()
        )
    }
}

/// The split the top-level functions use for a `cell` argument: sized for the beads given.
pub(super) fn split_for(
    cell: &Bound<'_, PyAny>,
    radii: &[&[f64]],
    viscosity: f64,
    tolerance: f64,
) -> PyResult<EwaldSplit> {
    let cell = read_cell(cell)?;
    let n: usize = radii.iter().map(|r| r.len()).sum();
    let a_max = radii
        .iter()
        .flat_map(|r| r.iter())
        .fold(0.0_f64, |m, &a| m.max(a));
    // An empty bead set: any positive radius gives a valid (unused) split.
    let a_max = if a_max > 0.0 { a_max } else { 1.0 };
    Ok(build_split(&cell, n, a_max, viscosity, tolerance, None)?)
}

/// `wall` and `cell` together are refused (SPEC §12.3: a wall in a cell is a later step).
pub(super) fn refuse_wall_with_cell(
    wall: Option<&Bound<'_, PyAny>>,
    cell: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    if wall.is_some_and(|w| !w.is_none()) && cell.is_some_and(|c| !c.is_none()) {
        return Err(invalid(
            "cell",
            "a wall together with a periodic cell is not supported; give one of wall, cell",
        ));
    }
    Ok(())
}
