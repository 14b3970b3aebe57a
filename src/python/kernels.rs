//! The free functions of `fiberrs._core`: RPY matrices and products, the LU factor of scipy's
//! BDF, symmetry checks, the core's defaults, build information and the active SIMD path.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::convert::*;
use super::errors::*;
use super::periodic::{refuse_wall_with_cell, split_for};
use crate::linalg::DenseLu;
use crate::periodic::DEFAULT_TOLERANCE;
use crate::system::SystemConfig;
use crate::wall::{self};
use crate::{mobility, rpy, simd, system};

/// Dense RPY mobility matrix `(3N, 3N)` for beads at `positions (N, 3)` with `radii (N,)`; with
/// `wall` (a dict, see [`read_wall`]) the Rotne–Prager–Blake mobility above that wall; with
/// `cell` (`(3, 3)`, the lattice vectors as rows) the periodic mobility (SPEC §12.2) to
/// `tolerance`.
#[pyfunction]
#[pyo3(signature = (positions, radii, viscosity = rpy::DEFAULT_VISCOSITY, wall = None, cell = None, tolerance = DEFAULT_TOLERANCE))]
pub(super) fn rpy_matrix<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    radii: &Bound<'py, PyAny>,
    viscosity: f64,
    wall: Option<&Bound<'py, PyAny>>,
    cell: Option<&Bound<'py, PyAny>>,
    tolerance: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    // The SIMD path first: an invalid FIBERRS_ISA is refused, never replaced.
    simd::isa_from_env()?;
    refuse_wall_with_cell(wall, cell)?;
    let (p, r) = read_beads(positions, radii, "positions", "radii")?;
    let n = r.len();
    if let Some(cell) = cell.filter(|c| !c.is_none()) {
        let split = split_for(cell, &[&r], viscosity, tolerance)?;
        let m = py.detach(|| split.matrix(&p, &r))?;
        return to_square(py, m, 3 * n);
    }
    let wall = wall.filter(|w| !w.is_none()).map(read_wall).transpose()?;
    let m = py.detach(|| match &wall {
        None => rpy::rpy_matrix(&p, &r, viscosity),
        Some(w) => wall::rpy_wall_matrix(&p, &r, viscosity, w),
    })?;
    to_square(py, m, 3 * n)
}

/// Matrix-free product `U = M F`, `(N, 3)`; with `wall` (a dict, see [`read_wall`]) the
/// Rotne–Prager–Blake product above that wall; with `cell` the periodic product.
#[pyfunction]
#[pyo3(signature = (positions, radii, forces, viscosity = rpy::DEFAULT_VISCOSITY, wall = None, cell = None, tolerance = DEFAULT_TOLERANCE))]
#[allow(clippy::too_many_arguments)]
pub(super) fn rpy_matvec<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    radii: &Bound<'py, PyAny>,
    forces: &Bound<'py, PyAny>,
    viscosity: f64,
    wall: Option<&Bound<'py, PyAny>>,
    cell: Option<&Bound<'py, PyAny>>,
    tolerance: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    // The SIMD path first: an invalid FIBERRS_ISA is refused, never replaced.
    simd::isa_from_env()?;
    refuse_wall_with_cell(wall, cell)?;
    let (p, r) = read_beads(positions, radii, "positions", "radii")?;
    let (f, _) = read_array(forces, "forces", &[Some(r.len()), Some(3)])?;
    if let Some(cell) = cell.filter(|c| !c.is_none()) {
        let split = split_for(cell, &[&r], viscosity, tolerance)?;
        let u = py.detach(|| split.matvec(&p, &r, &f))?;
        return to_n3(py, u);
    }
    let wall = wall.filter(|w| !w.is_none()).map(read_wall).transpose()?;
    let u = py.detach(|| match &wall {
        None => rpy::rpy_matvec(&p, &r, &f, viscosity),
        Some(w) => mobility::rpy_wall_matvec(&p, &r, &f, viscosity, w),
    })?;
    to_n3(py, u)
}

/// Rectangular product `U_T = M_TS F_S`: velocities of `targets` due to `forces` on `sources`;
/// with `wall` (a dict, see [`read_wall`]) above that wall; with `cell` the periodic product.
#[pyfunction]
#[pyo3(signature = (targets, target_radii, sources, source_radii, forces, viscosity = rpy::DEFAULT_VISCOSITY, wall = None, cell = None, tolerance = DEFAULT_TOLERANCE))]
#[allow(clippy::too_many_arguments)]
pub(super) fn rpy_matvec_rect<'py>(
    py: Python<'py>,
    targets: &Bound<'py, PyAny>,
    target_radii: &Bound<'py, PyAny>,
    sources: &Bound<'py, PyAny>,
    source_radii: &Bound<'py, PyAny>,
    forces: &Bound<'py, PyAny>,
    viscosity: f64,
    wall: Option<&Bound<'py, PyAny>>,
    cell: Option<&Bound<'py, PyAny>>,
    tolerance: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    // The SIMD path first: an invalid FIBERRS_ISA is refused, never replaced.
    simd::isa_from_env()?;
    refuse_wall_with_cell(wall, cell)?;
    let (t, tr) = read_beads(targets, target_radii, "targets", "target_radii")?;
    let (s, sr) = read_beads(sources, source_radii, "sources", "source_radii")?;
    let (f, _) = read_array(forces, "forces", &[Some(sr.len()), Some(3)])?;
    if let Some(cell) = cell.filter(|c| !c.is_none()) {
        let split = split_for(cell, &[&tr, &sr], viscosity, tolerance)?;
        let u = py.detach(|| split.matvec_rect(&t, &tr, &s, &sr, &f))?;
        return to_n3(py, u);
    }
    let wall = wall.filter(|w| !w.is_none()).map(read_wall).transpose()?;
    let u = py.detach(|| match &wall {
        None => rpy::rpy_matvec_rect(&t, &tr, &s, &sr, &f, viscosity),
        Some(w) => mobility::rpy_wall_matvec_rect(&t, &tr, &s, &sr, &f, viscosity, w),
    })?;
    to_n3(py, u)
}

/// Scalar RPY coefficients `(f, g)` of the block `f I + g r̂r̂` for two distinct beads.
#[pyfunction]
#[pyo3(signature = (r, ai, aj, viscosity = rpy::DEFAULT_VISCOSITY))]
pub(super) fn rpy_coefficients(r: f64, ai: f64, aj: f64, viscosity: f64) -> PyResult<(f64, f64)> {
    for (name, v) in [("ai", ai), ("aj", aj), ("viscosity", viscosity)] {
        crate::error::check_positive_scalar(name, v)?;
    }
    if !(r.is_finite() && r >= 0.0) {
        return Err(invalid("r", format!("must be finite and >= 0, got {r}")));
    }
    Ok(rpy::rpy_coefficients(r, ai, aj, viscosity))
}

/// The core's flow dicts: each kind (`uniform`, `linear`, `poiseuille`, `given`) with its keys
/// besides `kind`, in order (the one definition of them; `fiberrs.flow` builds its dicts from it).
#[pyfunction]
pub(super) fn flow_kinds(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for kind in FLOW_KINDS {
        let keys = flow_keys(kind).unwrap_or(&[]);
        d.set_item(kind, pyo3::types::PyTuple::new(py, keys)?)?;
    }
    Ok(d)
}

/// Whether a flow dict describes a flow mirror-symmetric about `z = 0` (the exact planar
/// reduction, SPEC §4.2); `False` for a `given` flow (only known at the obstacle beads).
#[pyfunction]
pub(super) fn flow_mirror_symmetric(flow: &Bound<'_, PyAny>) -> PyResult<bool> {
    Ok(read_flow(flow)?.mirror_symmetric())
}

/// LU factor of `I − c J` for scipy's BDF (see `linalg.rs`).
#[pyclass(name = "LuFactor", module = "fiberrs._core", frozen)]
pub(super) struct PyLuFactor {
    inner: DenseLu,
}

#[pymethods]
impl PyLuFactor {
    /// Solves `A x = b` for the factorized `A`.
    fn solve<'py>(
        &self,
        py: Python<'py>,
        b: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = self.inner.n();
        let fast = b
            .cast::<PyArray1<f64>>()
            .ok()
            .and_then(|arr| arr.readonly().as_slice().ok().map(<[f64]>::to_vec));
        let v = match fast {
            Some(v) => v,
            None => read_array(b, "b", &[Some(n)])?.0,
        };
        Ok(PyArray1::from_vec(py, self.inner.solve(&v)?))
    }
}

/// Whether obstacle beads at `positions (N, 3)` with `radii (N,)` are mirror-symmetric about
/// `z = 0` (the exact planar reduction applies, SPEC §4.2).
#[pyfunction]
pub(super) fn mirror_symmetric(
    positions: &Bound<'_, PyAny>,
    radii: &Bound<'_, PyAny>,
) -> PyResult<bool> {
    let (p, r) = read_beads(positions, radii, "positions", "radii")?;
    Ok(system::is_mirror_symmetric(&p, &r))
}

/// Partial-pivoting LU of a square matrix `a`.
#[pyfunction]
pub(super) fn lu_factor(a: &Bound<'_, PyAny>) -> PyResult<PyLuFactor> {
    // The SIMD path first: an invalid FIBERRS_ISA is refused, never replaced.
    simd::isa_from_env()?;
    let fast = a.cast::<PyArray2<f64>>().ok().and_then(|arr| {
        let ro = arr.readonly();
        let dims = ro.shape().to_vec();
        ro.as_slice().ok().map(|s| (s.to_vec(), dims))
    });
    let (v, dims) = match fast {
        Some(x) => x,
        None => read_array(a, "a", &[None, None])?,
    };
    if dims[0] != dims[1] {
        return Err(invalid("a", format!("must be square, got shape {dims:?}")));
    }
    Ok(PyLuFactor {
        inner: DenseLu::factor(&v, dims[0])?,
    })
}

/// The defaults of the core's parameters, as plain Python values (the one source of the
/// Python parameter model's defaults): `viscosity`, `repulsion_strength`, `cutoff_factor`,
/// `fiber_obstacle`, `fiber_fiber_repulsion`, `min_index_gap`, `planar`,
/// `mobility_reuse_distance` (see [`SystemConfig::default`]), and the obstacle solver's
/// `obstacle_solver`, `constraint_rings`, `dense_memory_limit` (GiB), `solver_tolerance`,
/// `solver_max_iterations` (see [`ObstacleOptions::default`]), `ewald_tolerance` (a scene's in a
/// periodic cell) and `ewald_tolerance_min` (the smallest allowed).
#[pyfunction]
pub(super) fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let cfg = SystemConfig::default();
    let c = cfg.contact;
    let d = PyDict::new(py);
    d.set_item("viscosity", cfg.viscosity)?;
    d.set_item("repulsion_strength", c.repulsion.strength)?;
    d.set_item("cutoff_factor", c.repulsion.cutoff_factor)?;
    d.set_item("fiber_obstacle", c.fiber_obstacle)?;
    d.set_item("fiber_fiber_repulsion", c.fiber_fiber)?;
    d.set_item("min_index_gap", c.min_index_gap)?;
    d.set_item("planar", cfg.planar)?;
    d.set_item("mobility_reuse_distance", cfg.mobility_reuse_distance)?;
    let o = &cfg.obstacle;
    d.set_item("obstacle_solver", obstacle_solver_name(o.solver))?;
    set_constraint_rings(&d, o.constraint_rings)?;
    d.set_item(
        "dense_memory_limit",
        o.dense_memory_limit as f64 / (1u64 << 30) as f64,
    )?;
    d.set_item("solver_tolerance", o.tolerance)?;
    d.set_item("solver_max_iterations", o.max_iterations)?;
    d.set_item("jacobian", cfg.jacobian.name())?;
    d.set_item("ewald_tolerance", crate::system::DEFAULT_EWALD_TOLERANCE)?;
    d.set_item("ewald_tolerance_min", crate::periodic::MIN_TOLERANCE)?;
    let b = crate::brownian::BrownianOptions::default();
    d.set_item("lanczos_tolerance", b.lanczos_tolerance)?;
    Ok(d)
}

/// Provenance of this build: `commit` (the git commit the extension was compiled from, or
/// `"unknown"` when it was built outside a git checkout, e.g. from an sdist) and `dirty`
/// (tracked files differed from that commit at build time; `False` when unknown).
#[pyfunction]
pub(super) fn build_info(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("commit", env!("FIBERRS_GIT_COMMIT"))?;
    d.set_item("dirty", env!("FIBERRS_GIT_DIRTY") == "true")?;
    Ok(d)
}

/// The name of the SIMD path the kernels use (`"portable"`, `"avx2"` or `"avx512"`): the best
/// this CPU runs, or the one `FIBERRS_ISA` selects. An invalid `FIBERRS_ISA` raises
/// `InvalidArgumentError` naming it, the value and the values this machine allows.
#[pyfunction]
pub(super) fn isa() -> PyResult<&'static str> {
    Ok(simd::isa_from_env()?.name())
}
