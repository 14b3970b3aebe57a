//! The `System` class of `fiberrs._core` (a scene for the integrator) and the observer that
//! calls the integrator's Python callbacks.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::ops::ControlFlow;

use super::convert::*;
use super::errors::*;
use crate::constraint::ObstacleOptions;
use crate::contact::{ContactOptions, Repulsion};
use crate::elastic::FiberElasticity;
use crate::integrator::{self, BdfOptions, Failure, Observer, Outcome, StepInfo};
use crate::suspension::JacobianCoupling;
use crate::system;
use crate::system::{FiberSpec, System, SystemConfig};

/// The Python side of [`integrator::integrate`]: calls the callbacks with the GIL held and
/// keeps the first exception (a callback's, or `KeyboardInterrupt` from a signal) to raise once
/// the integration has returned.
pub(super) struct PyObserver {
    on_frame: Py<PyAny>,
    on_step: Option<Py<PyAny>>,
    error: Option<PyErr>,
}

impl Observer for PyObserver {
    fn frame(&mut self, k: usize, t: f64, y: &[f64]) -> ControlFlow<()> {
        Python::attach(|py| {
            let arr = PyArray1::from_slice(py, y);
            match self
                .on_frame
                .call1(py, (k, t, arr))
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
                Some(f) => f.call1(py, (info.t, info.h.abs(), info.order)).map(|_| ()),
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

/// A scene for the integrator (see `fiberrs/_core.pyi` for the documentation).
#[pyclass(name = "System", module = "fiberrs._core", frozen)]
pub(super) struct PySystem {
    inner: System,
}

impl PySystem {
    fn read_positions(&self, positions: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let (p, _) = read_array(
            positions,
            "positions",
            &[Some(self.inner.n_fiber_beads()), Some(3)],
        )?;
        Ok(p)
    }
}

/// The `fiber_fiber_repulsion` argument of `System`, or its deprecated old name `fiber_fiber`
/// (a `DeprecationWarning`); both at once is an error.
pub(super) fn fiber_fiber_repulsion_arg(
    py: Python<'_>,
    new: Option<bool>,
    old: Option<bool>,
) -> PyResult<bool> {
    match (new, old) {
        (Some(_), Some(_)) => Err(invalid(
            "fiber_fiber",
            "give fiber_fiber_repulsion (fiber_fiber is its old name), not both",
        )),
        (None, Some(v)) => {
            let category = py.get_type::<pyo3::exceptions::PyDeprecationWarning>();
            PyErr::warn(
                py,
                &category,
                c"System(fiber_fiber=...) is deprecated; use fiber_fiber_repulsion=",
                1,
            )?;
            Ok(v)
        }
        (v, None) => Ok(v.unwrap_or(ContactOptions::default().fiber_fiber)),
    }
}

#[pymethods]
impl PySystem {
    #[new]
    #[pyo3(signature = (
        fiber_n_beads, fiber_radius, bending_modulus, stretching_modulus, bead_force,
        obstacle_positions = None, obstacle_radii = None, *,
        viscosity = SystemConfig::default().viscosity,
        repulsion_strength = Repulsion::default().strength,
        cutoff_factor = Repulsion::default().cutoff_factor,
        fiber_obstacle = ContactOptions::default().fiber_obstacle,
        fiber_fiber_repulsion = None,
        min_index_gap = ContactOptions::default().min_index_gap as i64,
        planar = Some(SystemConfig::default().planar),
        mobility_reuse_distance = SystemConfig::default().mobility_reuse_distance,
        flow = None,
        wall = None,
        cell = None,
        ewald_tolerance = crate::system::DEFAULT_EWALD_TOLERANCE,
        fiber_fiber = None,
        obstacle_solver = obstacle_solver_name(ObstacleOptions::default().solver),
        constraint_rings = None,
        obstacle_rings = None,
        obstacle_ring_obstacle = None,
        dense_memory_limit = None,
        solver_tolerance = ObstacleOptions::default().tolerance,
        solver_max_iterations = ObstacleOptions::default().max_iterations as i64,
        jacobian = JacobianCoupling::default().name()
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        fiber_n_beads: Vec<i64>,
        fiber_radius: &Bound<'_, PyAny>,
        bending_modulus: &Bound<'_, PyAny>,
        stretching_modulus: &Bound<'_, PyAny>,
        bead_force: &Bound<'_, PyAny>,
        obstacle_positions: Option<&Bound<'_, PyAny>>,
        obstacle_radii: Option<&Bound<'_, PyAny>>,
        viscosity: f64,
        repulsion_strength: f64,
        cutoff_factor: f64,
        fiber_obstacle: bool,
        fiber_fiber_repulsion: Option<bool>,
        min_index_gap: i64,
        planar: Option<bool>,
        mobility_reuse_distance: f64,
        flow: Option<&Bound<'_, PyAny>>,
        wall: Option<&Bound<'_, PyAny>>,
        cell: Option<&Bound<'_, PyAny>>,
        ewald_tolerance: f64,
        fiber_fiber: Option<bool>,
        obstacle_solver: &str,
        constraint_rings: Option<&Bound<'_, PyAny>>,
        obstacle_rings: Option<Vec<i64>>,
        obstacle_ring_obstacle: Option<Vec<i64>>,
        dense_memory_limit: Option<f64>,
        solver_tolerance: f64,
        solver_max_iterations: i64,
        jacobian: &str,
    ) -> PyResult<Self> {
        let jacobian = JacobianCoupling::from_name(jacobian).ok_or_else(|| {
            invalid(
                "jacobian",
                format!("must be 'auto', 'dense' or 'blocks', got {jacobian:?}"),
            )
        })?;
        let obstacle = obstacle_options(
            obstacle_solver,
            constraint_rings,
            obstacle_rings,
            obstacle_ring_obstacle,
            dense_memory_limit,
            solver_tolerance,
            solver_max_iterations,
        )?;
        let wall = wall.filter(|w| !w.is_none()).map(read_wall).transpose()?;
        let cell = cell
            .filter(|c| !c.is_none())
            .map(super::periodic::read_cell)
            .transpose()?;
        let fiber_fiber = fiber_fiber_repulsion_arg(py, fiber_fiber_repulsion, fiber_fiber)?;
        let flow = match flow {
            Some(f) if !f.is_none() => Some(read_flow(f)?),
            _ => None,
        };
        let nf = fiber_n_beads.len();
        let radius = float_list(fiber_radius, "fiber_radius", nf)?;
        let bend = float_list(bending_modulus, "bending_modulus", nf)?;
        let stretch = float_list(stretching_modulus, "stretching_modulus", nf)?;
        let (force, _) = read_array(bead_force, "bead_force", &[Some(nf), Some(3)])?;
        let mut fibers = Vec::with_capacity(nf);
        for k in 0..nf {
            if fiber_n_beads[k] < 3 {
                return Err(invalid(
                    format!("fiber_n_beads[{k}]"),
                    format!("must be >= 3, got {}", fiber_n_beads[k]),
                ));
            }
            fibers.push(FiberSpec {
                n_beads: fiber_n_beads[k] as usize,
                elasticity: FiberElasticity {
                    radius: radius[k],
                    bending_modulus: bend[k],
                    stretching_modulus: stretch[k],
                },
                bead_force: [force[3 * k], force[3 * k + 1], force[3 * k + 2]],
            });
        }
        let (op, or) = match (obstacle_positions, obstacle_radii) {
            (Some(p), Some(r)) => read_beads(p, r, "obstacle_positions", "obstacle_radii")?,
            (None, None) => (Vec::new(), Vec::new()),
            _ => {
                return Err(invalid(
                    "obstacle_positions/obstacle_radii",
                    "give both or neither",
                ))
            }
        };
        if min_index_gap < 1 {
            return Err(invalid(
                "min_index_gap",
                format!("must be >= 1, got {min_index_gap}"),
            ));
        }
        // `None`: planar when the obstacles, the flow and the wall are mirror-symmetric about
        // z = 0, decided here from the objects just parsed (the caller knows the fibers lie in
        // z = 0). A `given` flow is never taken as symmetric.
        let planar = planar.unwrap_or_else(|| {
            system::is_mirror_symmetric_in(&op, &or, cell.as_ref())
                && flow.as_ref().is_none_or(|f| f.mirror_symmetric())
                && wall.as_ref().is_none_or(|w| w.normal()[2] == 0.0)
        });
        let periodic = cell.map(|cell| system::PeriodicOptions {
            cell,
            tolerance: ewald_tolerance,
        });
        let cfg = SystemConfig {
            fibers,
            obstacle_positions: op,
            obstacle_radii: or,
            viscosity,
            contact: ContactOptions {
                repulsion: Repulsion {
                    strength: repulsion_strength,
                    cutoff_factor,
                },
                fiber_obstacle,
                fiber_fiber,
                min_index_gap: min_index_gap as usize,
            },
            planar,
            mobility_reuse_distance,
            flow,
            wall,
            periodic,
            obstacle,
            jacobian,
            block_obstacle_range: SystemConfig::default().block_obstacle_range,
        };
        let inner = py.detach(|| System::new(cfg))?;
        Ok(PySystem { inner })
    }

    /// `dy/dt` at state `y` (the signature scipy's `solve_ivp` calls).
    fn rhs<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        y: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let _ = t;
        let n = self.inner.n_dof();
        let mut out = vec![0.0; n];
        let fast = y
            .cast::<PyArray1<f64>>()
            .ok()
            .and_then(|arr| arr.readonly().as_slice().ok().map(<[f64]>::to_vec));
        let v = match fast {
            Some(v) => v,
            None => read_array(y, "y", &[Some(n)])?.0,
        };
        let inner = &self.inner;
        py.detach(|| inner.rhs(&v, &mut out))?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Jacobian `≈ M_eff K` at state `y`, `(n_dof, n_dof)`.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        y: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let _ = t;
        let n = self.inner.n_dof();
        let (v, _) = read_array(y, "y", &[Some(n)])?;
        let inner = &self.inner;
        let j = py.detach(|| inner.jacobian(&v))?;
        to_square(py, j, n)
    }

    /// The Jacobian of [`Self::jacobian`] as compressed sparse columns `(data, indices,
    /// indptr)` (scipy's `csc_matrix((data, indices, indptr), shape=(n_dof, n_dof))`): its
    /// diagonal blocks, one per cluster of touching fibers with `jacobian = "blocks"` (one
    /// over the whole state for `"dense"`), SPEC §11.4.
    #[allow(clippy::type_complexity)]
    fn jacobian_sparse<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        y: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i64>>,
    )> {
        let _ = t;
        let n = self.inner.n_dof();
        let (v, _) = read_array(y, "y", &[Some(n)])?;
        let inner = &self.inner;
        let (data, rows, ptr) = py.detach(|| inner.jacobian_blocks(&v).map(|j| j.to_csc()))?;
        let as_i64 = |v: Vec<usize>| v.into_iter().map(|x| x as i64).collect::<Vec<_>>();
        Ok((
            PyArray1::from_vec(py, data),
            PyArray1::from_vec(py, as_i64(rows)),
            PyArray1::from_vec(py, as_i64(ptr)),
        ))
    }

    /// How the Jacobian couples the fibers: `"dense"` or `"blocks"` (`"auto"` resolved).
    #[getter]
    fn jacobian_coupling(&self) -> &'static str {
        self.inner.jacobian_coupling().name()
    }

    /// The fiber clusters of the Jacobian at positions `(N_F, 3)`: lists of fiber indices
    /// (all fibers in one for `"dense"`; touching fibers grouped for `"blocks"`).
    fn jacobian_clusters(&self, positions: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<usize>>> {
        let p = self.read_positions(positions)?;
        Ok(self.inner.jacobian_clusters(&p)?)
    }

    /// Fibers in contact: bead pairs of two fibers within the repulsion cutoff
    /// `R_c = c (a_i + a_j)`. `(n_fibers, n_fibers)` bool (symmetric, `False` on the diagonal)
    /// for positions `(N_F, 3)`; `(n, n_fibers, n_fibers)` for frames `(n, N_F, 3)` (the frames
    /// in parallel, without the GIL).
    fn fiber_contacts_frames<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nb = self.inner.n_fiber_beads();
        let nf = self.inner.fiber_offsets().len() - 1;
        let ndim: usize = py
            .import("numpy")?
            .call_method1("ndim", (positions,))?
            .extract()?;
        let (p, n) = match ndim {
            2 => (self.read_positions(positions)?, None),
            3 => {
                let (p, dims) = read_array(positions, "positions", &[None, Some(nb), Some(3)])?;
                (p, Some(dims[0]))
            }
            _ => {
                return Err(invalid(
                    "positions",
                    format!("expected shape ({nb}, 3) or (n, {nb}, 3), got {ndim} dimensions"),
                ))
            }
        };
        let inner = &self.inner;
        let m = py.detach(|| inner.fiber_contacts_frames(&p))?;
        let arr = PyArray1::from_vec(py, m);
        Ok(match n {
            None => arr.reshape([nf, nf])?.into_any(),
            Some(k) => arr.reshape([k, nf, nf])?.into_any(),
        })
    }

    /// Constrained fiber velocities `(N_F, 3)` at fiber positions `(N_F, 3)`.
    fn velocities<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.read_positions(positions)?;
        let inner = &self.inner;
        let u = py.detach(|| inner.velocities(&p))?;
        to_n3(py, u)
    }

    /// `M_eff F` for arbitrary forces on the fiber beads.
    fn mobility_product<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
        forces: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.read_positions(positions)?;
        let (f, _) = read_array(
            forces,
            "forces",
            &[Some(self.inner.n_fiber_beads()), Some(3)],
        )?;
        let inner = &self.inner;
        let u = py.detach(|| inner.mobility_product(&p, &f))?;
        to_n3(py, u)
    }

    /// Dense effective mobility over the state components, `(n_dof, n_dof)`.
    fn effective_mobility<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.read_positions(positions)?;
        let inner = &self.inner;
        let m = py.detach(|| inner.effective_mobility(&p))?;
        let n = m.nrows();
        let mut out = vec![0.0; n * n];
        for r in 0..n {
            for c in 0..n {
                out[r * n + c] = m[(r, c)];
            }
        }
        to_square(py, out, n)
    }

    /// Force Jacobian `K = ∂F'/∂R`, dense `(3N_F, 3N_F)`.
    fn force_jacobian<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.read_positions(positions)?;
        let k = self.inner.force_jacobian(&p)?;
        to_square(py, k.to_dense(), 3 * self.inner.n_fiber_beads())
    }

    /// Force breakdown: dict of `(N_F, 3)` arrays `stretching`, `bending`, `elastic`, `gravity`,
    /// `repulsion`, `total`, and `(N_F,)` `repulsion_tangential`.
    fn forces<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let p = self.read_positions(positions)?;
        let b: system::ForceBreakdown = self.inner.force_breakdown(&p)?;
        let elastic: Vec<f64> = b
            .stretching
            .iter()
            .zip(&b.bending)
            .map(|(a, c)| a + c)
            .collect();
        let total: Vec<f64> = (0..elastic.len())
            .map(|i| elastic[i] + b.gravity[i] + b.repulsion[i])
            .collect();
        let d = PyDict::new(py);
        d.set_item("stretching", to_n3(py, b.stretching)?)?;
        d.set_item("bending", to_n3(py, b.bending)?)?;
        d.set_item("elastic", to_n3(py, elastic)?)?;
        d.set_item("gravity", to_n3(py, b.gravity)?)?;
        d.set_item("repulsion", to_n3(py, b.repulsion)?)?;
        d.set_item("total", to_n3(py, total)?)?;
        d.set_item(
            "repulsion_tangential",
            PyArray1::from_vec(py, b.repulsion_tangential),
        )?;
        Ok(d)
    }

    /// Total potential `Φ` (elastic + repulsion + gravity).
    fn energy(&self, positions: &Bound<'_, PyAny>) -> PyResult<f64> {
        let p = self.read_positions(positions)?;
        Ok(self.inner.energy(&p)?)
    }

    /// `(n_pairs, min r/σ)` over the repelling pairs.
    fn contact_report(&self, positions: &Bound<'_, PyAny>) -> PyResult<(usize, f64)> {
        let p = self.read_positions(positions)?;
        let r = self.inner.contact_report(&p)?;
        Ok((r.n_pairs, r.min_distance_ratio))
    }

    /// The closest repelling pair, or `None` when no pair is within the cutoff: a dict with
    /// `ratio` (`r/σ`; `h/a` for the wall), `kind` (`"obstacle"`, `"fiber"` or `"wall"`),
    /// `bead` and `fiber` (the fiber bead, global index, and its fiber) and for `"fiber"` also
    /// `other_bead` and `other_fiber`.
    fn closest_contact<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let p = self.read_positions(positions)?;
        let r = self.inner.contact_report(&p)?;
        let Some((i, pair)) = r.closest else {
            return Ok(None);
        };
        let offsets = self.inner.fiber_offsets();
        let fiber_of = |b: usize| offsets.partition_point(|&o| o <= b).saturating_sub(1);
        let d = PyDict::new(py);
        d.set_item("ratio", r.min_distance_ratio)?;
        d.set_item("bead", i)?;
        d.set_item("fiber", fiber_of(i))?;
        let kind = match pair {
            system::Pair::Obstacle => "obstacle",
            system::Pair::Wall => "wall",
            system::Pair::Fiber(j) => {
                d.set_item("other_bead", j)?;
                d.set_item("other_fiber", fiber_of(j))?;
                "fiber"
            }
        };
        d.set_item("kind", kind)?;
        Ok(Some(d))
    }

    /// Fiber beads within the repulsion cutoff `R_c = c (a_i + a_O)` of an obstacle bead:
    /// `(N_F,)` bool for positions `(N_F, 3)`, `(n, N_F)` for frames `(n, N_F, 3)` (the frames
    /// in parallel, without the GIL).
    fn obstacle_contacts<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nf = self.inner.n_fiber_beads();
        let ndim: usize = py
            .import("numpy")?
            .call_method1("ndim", (positions,))?
            .extract()?;
        match ndim {
            2 => {
                let p = self.read_positions(positions)?;
                let m = self.inner.obstacle_contacts(&p)?;
                Ok(PyArray1::from_vec(py, m).into_any())
            }
            3 => {
                let (p, dims) = read_array(positions, "positions", &[None, Some(nf), Some(3)])?;
                let inner = &self.inner;
                let m = py.detach(|| inner.obstacle_contacts_frames(&p))?;
                Ok(PyArray1::from_vec(py, m).reshape([dims[0], nf])?.into_any())
            }
            _ => Err(invalid(
                "positions",
                format!("expected shape ({nf}, 3) or (n, {nf}, 3), got {ndim} dimensions"),
            )),
        }
    }

    /// Fluid velocity `(M, 3)` at point probes `(M, 3)`: the ambient flow and the obstacle's
    /// response to it, plus the fiber's disturbance for `positions` `(N_F, 3)` if given.
    #[pyo3(signature = (points, positions = None))]
    fn flow_at<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
        positions: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (pts, _) = read_array(points, "points", &[None, Some(3)])?;
        let pos = match positions {
            Some(p) if !p.is_none() => Some(self.read_positions(p)?),
            _ => None,
        };
        let inner = &self.inner;
        let u = py.detach(|| inner.flow_at(&pts, pos.as_deref()))?;
        to_n3(py, u)
    }

    /// State vector `(n_dof,)` from fiber positions `(N_F, 3)`.
    fn state_from_positions<'py>(
        &self,
        py: Python<'py>,
        positions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = self.read_positions(positions)?;
        Ok(PyArray1::from_vec(py, self.inner.state_from_positions(&p)?))
    }

    /// Fiber positions `(N_F, 3)` from a state vector.
    fn positions_from_state<'py>(
        &self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (v, _) = read_array(y, "y", &[Some(self.inner.n_dof())])?;
        let mut out = Vec::new();
        self.inner.positions_from_state(&v, &mut out)?;
        to_n3(py, out)
    }

    #[getter]
    fn n_dof(&self) -> usize {
        self.inner.n_dof()
    }
    #[getter]
    fn n_fiber_beads(&self) -> usize {
        self.inner.n_fiber_beads()
    }
    #[getter]
    fn n_obstacle_beads(&self) -> usize {
        self.inner.n_obstacle_beads()
    }
    #[getter]
    fn planar(&self) -> bool {
        self.inner.planar()
    }
    /// The Ewald split of the periodic cell (a `PeriodicMobility`), `None` outside a cell.
    #[getter]
    fn periodic(&self) -> Option<super::periodic::PyPeriodicMobility> {
        self.inner
            .periodic()
            .map(|split| super::periodic::PyPeriodicMobility::from_split(split.clone()))
    }
    #[getter]
    fn fiber_offsets(&self) -> Vec<usize> {
        self.inner.fiber_offsets().to_vec()
    }
    #[getter]
    fn fiber_radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.fiber_radii())
    }
    #[getter]
    fn obstacle_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        to_n3(py, self.inner.obstacle().positions().to_vec())
    }
    #[getter]
    fn obstacle_radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.obstacle().radii())
    }
    /// `λ∞` `(N_O, 3)`: the forces the obstacle beads exert on the fluid to hold still in the
    /// ambient flow (zeros without a flow).
    #[getter]
    fn lambda_inf<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        to_n3(py, self.inner.lambda_inf().to_vec())
    }
    /// `r/(a_i + a_j)` at the maximum of the contact law, `R_c/(3σ)`: closer pairs have breached it.
    #[getter]
    fn breach_ratio(&self) -> f64 {
        self.inner.breach_ratio()
    }
    /// Integrates from state `y0` at `t_start` to `t_end` with the Rust BDF integrator
    /// ([`integrator::integrate`]), the GIL released between callbacks. `on_frame(k, t, y)` gets
    /// each frame (a true return value stops the run); `on_step(t, h, order)` each accepted
    /// step; signals are checked after every step (a `KeyboardInterrupt` stops the run and is
    /// raised here, as is any exception of a callback). Returns the outcome as a dict (see
    /// `fiberrs/_core.pyi`).
    #[pyo3(signature = (y0, t_start, t_end, frame_times, *, rtol, atol, max_step, on_frame, on_step=None))]
    #[allow(clippy::too_many_arguments)]
    fn integrate_bdf<'py>(
        &self,
        py: Python<'py>,
        y0: &Bound<'py, PyAny>,
        t_start: f64,
        t_end: f64,
        frame_times: &Bound<'py, PyAny>,
        rtol: f64,
        atol: f64,
        max_step: f64,
        on_frame: Py<PyAny>,
        on_step: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.inner.n_dof();
        let (y, _) = read_array(y0, "y0", &[Some(n)])?;
        let (frames, _) = read_array(frame_times, "frame_times", &[None])?;
        let options = BdfOptions {
            rtol,
            atol,
            max_step,
        };
        let mut observer = PyObserver {
            on_frame,
            on_step,
            error: None,
        };
        let inner = &self.inner;
        let run = py.detach(|| {
            integrator::integrate(inner, &y, t_start, t_end, &frames, &options, &mut observer)
        })?;
        if let Some(err) = observer.error {
            return Err(err);
        }
        let d = PyDict::new(py);
        let (status, kind, message, error): (&str, Option<&str>, String, Option<PyErr>) =
            match run.outcome {
                Outcome::Completed => ("completed", None, String::new(), None),
                Outcome::Stopped => ("stopped", None, String::new(), None),
                Outcome::Failed(Failure::Evaluation(e)) => {
                    ("failed", Some("evaluation"), e.to_string(), Some(e.into()))
                }
                Outcome::Failed(Failure::Solver { kind, message }) => {
                    ("failed", Some(kind), message, None)
                }
            };
        d.set_item("status", status)?;
        d.set_item("failure", kind)?;
        d.set_item("message", message)?;
        d.set_item("error", error.map(|e| e.into_value(py)))?;
        d.set_item("time", run.t)?;
        d.set_item("n_frames", run.n_frames)?;
        let s = run.stats;
        for (key, count) in [
            ("n_steps", s.n_steps),
            ("n_rhs", s.n_rhs),
            ("n_jacobian", s.n_jacobian),
            ("n_lu", s.n_lu),
            ("n_newton_iterations", s.n_newton_iterations),
            ("n_newton_failures", s.n_newton_failures),
            ("n_error_test_failures", s.n_error_test_failures),
            ("n_krylov_iterations", s.n_krylov_iterations),
        ] {
            d.set_item(key, count)?;
        }
        for (key, seconds) in [
            ("seconds_rhs", s.seconds_rhs),
            ("seconds_jacobian", s.seconds_jacobian),
            ("seconds_lu", s.seconds_lu),
            ("seconds_solve", s.seconds_solve),
            ("seconds_total", s.seconds_total),
        ] {
            d.set_item(key, seconds)?;
        }
        Ok(d)
    }
    /// Integrates from state `y0` at `t_start` through `frame_times` with the stochastic
    /// integrator ([`crate::brownian::integrate`], SPEC §13), the GIL released between
    /// callbacks: `on_frame(k, t, y, word_pos)` (a true return value stops the run),
    /// `on_step(t, h, order)`. Returns the outcome as a dict (see `fiberrs/_core.pyi`).
    #[pyo3(signature = (y0, t_start, frame_times, *, kT, dt, seed, word_pos=0, noise="auto",
        lanczos_tolerance=crate::brownian::BrownianOptions::default().lanczos_tolerance,
        theta=crate::brownian::BrownianOptions::default().theta, drift=true, on_frame,
        on_step=None))]
    #[allow(clippy::too_many_arguments, non_snake_case)]
    fn integrate_brownian<'py>(
        &self,
        py: Python<'py>,
        y0: &Bound<'py, PyAny>,
        t_start: f64,
        frame_times: &Bound<'py, PyAny>,
        kT: f64,
        dt: f64,
        seed: u64,
        word_pos: u128,
        noise: &str,
        lanczos_tolerance: f64,
        theta: f64,
        drift: bool,
        on_frame: Py<PyAny>,
        on_step: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let options =
            super::brownian::options(kT, dt, seed, noise, lanczos_tolerance, theta, drift)?;
        super::brownian::integrate(
            py,
            &self.inner,
            y0,
            t_start,
            frame_times,
            options,
            word_pos,
            on_frame,
            on_step,
        )
    }
    /// `n` draws at state `y` of the Brownian noise `M_eff^{1/2} W` (`what="noise"`) or of the
    /// random-finite-difference divergence of `M_eff` (`what="divergence"`), `(n, n_dof)`.
    #[pyo3(signature = (y, n, *, what="noise", seed=0, noise="auto",
        lanczos_tolerance=crate::brownian::BrownianOptions::default().lanczos_tolerance))]
    #[allow(clippy::too_many_arguments)]
    fn brownian_samples<'py>(
        &self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
        n: usize,
        what: &str,
        seed: u64,
        noise: &str,
        lanczos_tolerance: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let options =
            super::brownian::options(1.0, 1.0, seed, noise, lanczos_tolerance, 0.5, true)?;
        super::brownian::samples(py, &self.inner, y, n, what, options)
    }
    /// `(n_rhs, n_jacobian)` evaluations so far.
    #[getter]
    fn counters(&self) -> (u64, u64) {
        self.inner.counters()
    }
    /// The obstacle solver as resolved (see `fiberrs/_core.pyi`).
    #[getter]
    fn obstacle_mode<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.inner.obstacle().mode();
        let d = PyDict::new(py);
        d.set_item("solver", obstacle_solver_name(m.solver))?;
        set_constraint_rings(&d, m.constraint_rings)?;
        d.set_item("n_near", m.n_near)?;
        d.set_item("n_jacobian", m.n_jacobian)?;
        d.set_item("preconditioner_blocks", m.preconditioner_blocks)?;
        d.set_item("cg_solves", m.stats.solves)?;
        d.set_item("cg_iterations", m.stats.iterations)?;
        d.set_item("last_cg_iterations", m.stats.last_iterations)?;
        d.set_item("last_cg_residual", m.stats.last_residual)?;
        Ok(d)
    }

    /// Returns the system itself: `Result.system` was a method and is now a property, so the
    /// old spelling `result.system()` keeps working (deprecated).
    fn __call__(slf: Bound<'_, Self>) -> PyResult<Bound<'_, Self>> {
        let py = slf.py();
        let category = py.get_type::<pyo3::exceptions::PyDeprecationWarning>();
        PyErr::warn(
            py,
            &category,
            c"Result.system is a property: write result.system, not result.system()",
            1,
        )?;
        Ok(slf)
    }

    fn __repr__(&self) -> String {
        format!(
            "System(n_fiber_beads={}, n_obstacle_beads={}, planar={})",
            self.inner.n_fiber_beads(),
            self.inner.n_obstacle_beads(),
            self.inner.planar()
        )
    }
}
