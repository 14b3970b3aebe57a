//! A scene for the integrator: fibers, a fixed obstacle, contact law; the right-hand side
//! `dR/dt = M_eff(R) F'(R)`, its Jacobian `≈ M_eff K` (SPEC §4.4) and force breakdowns.
//!
//! Fiber beads of all fibers are numbered consecutively. With `planar`, the state holds only
//! `(x, y)` of each fiber bead (`z = 0`): exact when the obstacle is mirror-symmetric about the
//! fiber plane (SPEC §4.2); the constructor checks that symmetry.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::cell::Cell;
use crate::constraint::{ObstacleConstraint, ObstacleOptions};
pub use crate::contact::ContactOptions;
pub use crate::contact::Pair;
use crate::contact::{CellGrid, ContactBeads, PairSearch, PeriodicBins};
use crate::coplanar::{self, PlanarWork};
use crate::elastic::{
    add_bending_force, add_elastic_jacobian, add_stretching_force, bead_tangents, bending_energy,
    stretching_energy, BlockJacobian, FiberElasticity,
};
use crate::error::{
    all_finite, check_finite, check_memory, check_positive_scalar, FiberError, Result,
};
use crate::flow::FlowField;
use crate::mobility::{Beads, Mobility};
use crate::periodic::EwaldSplit;
use crate::rpy::{self, bead};
use crate::simd::{self, multiversion, Isa};
use crate::suspension::{self, ActionBlock, JacobianAction, JacobianBlocks, JacobianCoupling};
use crate::wall::Wall;

/// Fiber–obstacle pairs below which the flow's Jacobian blocks are summed on the calling thread.
const FLOW_PARALLEL_PAIRS: usize = 50_000;

/// One fiber of a scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiberSpec {
    /// Number of beads `N_F` (≥ 3).
    pub n_beads: usize,
    /// Radius and moduli.
    pub elasticity: FiberElasticity,
    /// External (gravity) force on each bead, e.g. `(0, −F^G/N_F, 0)`.
    pub bead_force: [f64; 3],
}

/// The default tolerance of a scene's Ewald sums in a cell ([`PeriodicOptions::tolerance`]):
/// tight enough that the mobility's truncation error (per block entry, relative to the largest
/// self mobility) stays far below the integrators' tolerances.
pub const DEFAULT_EWALD_TOLERANCE: f64 = 1e-10;

/// A periodic cell for a scene (SPEC §12): the cell and the tolerance of its Ewald sums.
#[derive(Clone, Debug, PartialEq)]
pub struct PeriodicOptions {
    /// The cell (lattice vectors in the scene's length unit).
    pub cell: Cell,
    /// Requested accuracy of the Ewald sums per block entry, relative to the largest bead's
    /// self mobility `1/(6πη a_max)`, in `[1e-15, 0.1]` ([`EwaldSplit::new`]).
    pub tolerance: f64,
}

/// Everything a [`System`] is built from.
#[derive(Clone, Debug)]
pub struct SystemConfig {
    /// The fibers, in bead-numbering order.
    pub fibers: Vec<FiberSpec>,
    /// Obstacle bead centres, flat `3 N_O` (empty for no obstacle).
    pub obstacle_positions: Vec<f64>,
    /// Obstacle bead radii, `N_O`.
    pub obstacle_radii: Vec<f64>,
    /// Fluid viscosity `η` (> 0).
    pub viscosity: f64,
    /// Contact law and which pairs feel it.
    pub contact: ContactOptions,
    /// State of `(x, y)` per fiber bead (exact for a mirror-symmetric obstacle, SPEC §4.2).
    pub planar: bool,
    /// The Jacobian reuses the dense `M_eff` of an earlier call while no fiber bead has moved
    /// farther than this since (length units; 0 recomputes every time). `M_eff` varies on the
    /// scale of a bead radius, and the Jacobian only steers Newton's iteration, so this never
    /// changes the accuracy of the solution (SPEC §4.4).
    pub mobility_reuse_distance: f64,
    /// Steady ambient flow (SPEC §11.1); `None` for a quiescent fluid.
    pub flow: Option<FlowField>,
    /// A plane no-slip wall (SPEC §11.2); `None` for unbounded fluid.
    pub wall: Option<Wall>,
    /// A periodic cell (SPEC §12): the scene is one unit of an infinite lattice; `None` for
    /// unbounded fluid. Refused with a wall or a flow that is not uniform.
    pub periodic: Option<PeriodicOptions>,
    /// How the obstacle constraint is solved: dense or iterative, near field (SPEC §11.3).
    pub obstacle: ObstacleOptions,
    /// How the Jacobian couples the fibers: dense, or blocks of touching fibers (SPEC §11.4,
    /// [`crate::suspension`]).
    pub jacobian: JacobianCoupling,
    /// With block coupling, each cluster's `M_eff` block is held by the obstacle beads within
    /// this many times the cluster's longest fiber length only
    /// ([`ObstacleConstraint::effective_mobility_local`]); `f64::INFINITY` for the whole
    /// obstacle (then a block is exactly the dense Jacobian's). `> 0`.
    pub block_obstacle_range: f64,
}

impl Default for SystemConfig {
    /// No fibers, no obstacle, `η = 1` ([`rpy::DEFAULT_VISCOSITY`]), [`ContactOptions::default`],
    /// 3D state, the Jacobian's `M_eff` recomputed at every call, no ambient flow, no wall,
    /// [`ObstacleOptions::default`], [`JacobianCoupling::default`], blocks held by the obstacle
    /// beads within half a fiber length.
    fn default() -> Self {
        SystemConfig {
            fibers: Vec::new(),
            obstacle_positions: Vec::new(),
            obstacle_radii: Vec::new(),
            viscosity: rpy::DEFAULT_VISCOSITY,
            contact: ContactOptions::default(),
            planar: false,
            mobility_reuse_distance: 0.0,
            flow: None,
            wall: None,
            periodic: None,
            obstacle: ObstacleOptions::default(),
            jacobian: JacobianCoupling::default(),
            block_obstacle_range: 0.5,
        }
    }
}

/// Per-bead force contributions (flat, 3 per fiber bead).
#[derive(Clone, Debug, Default)]
pub struct ForceBreakdown {
    /// Stretching force `F^S` (SPEC §2.1).
    pub stretching: Vec<f64>,
    /// Bending force `F^B` (SPEC §2.2).
    pub bending: Vec<f64>,
    /// External (gravity) force `F^G`.
    pub gravity: Vec<f64>,
    /// Steric repulsion `F^R` from obstacle and fiber beads (SPEC §3).
    pub repulsion: Vec<f64>,
    /// `F^R_i · τ̂_i`, the tangential (friction) part of the repulsion on each bead.
    pub repulsion_tangential: Vec<f64>,
}

/// Closest approach among the repelling pairs of a configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactReport {
    /// Number of pairs within the cutoff.
    pub n_pairs: usize,
    /// Smallest `r/σ` over all repelling pairs (infinity when none).
    pub min_distance_ratio: f64,
    /// The fiber bead of the closest pair and what it touches (`None` when no pair).
    pub closest: Option<(usize, Pair)>,
}

#[derive(Default)]
struct Workspace {
    positions: Vec<f64>,
    forces: Vec<f64>,
    velocities: Vec<f64>,
    fiber: Beads,
    obstacle: Beads,
    work: Vec<f64>,
    fiber_work: Vec<f64>,
    planar: PlanarWork,
}

/// The `M_eff` blocks of the last Jacobian, one per fiber cluster (one over all fibers for the
/// dense Jacobian): the cluster, its beads' positions when the block was computed, the block.
type MobilityCache = Vec<(Vec<usize>, Vec<f64>, Arc<faer::Mat<f64>>)>;

/// The fixed state of a simulation.
pub struct System {
    fibers: Vec<FiberSpec>,
    offsets: Vec<usize>,
    n_fiber: usize,
    fiber_radii: Vec<f64>,
    bead_forces: Vec<f64>,
    obstacle: ObstacleConstraint,
    contact: ContactOptions,
    /// The search for the pairs within the repulsion cutoff (grid, Verlet lists).
    pairs: PairSearch,
    mobility: Mobility,
    planar: bool,
    workspace: Mutex<Workspace>,
    mobility_reuse_distance: f64,
    mobility_cache: Mutex<MobilityCache>,
    jacobian: JacobianCoupling,
    block_obstacle_range: f64,
    flow: Option<FlowField>,
    /// `λ∞ = −M_OO⁻¹ ũ(R_O)` (flat 3N_O; zeros without a flow).
    lambda_inf: Vec<f64>,
    n_rhs: AtomicU64,
    n_jac: AtomicU64,
}

impl std::fmt::Debug for System {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("System")
            .field("n_fiber_beads", &self.n_fiber)
            .field("n_obstacle_beads", &self.obstacle.n())
            .field("planar", &self.planar)
            .finish()
    }
}

impl System {
    /// Validates the configuration, factorizes the obstacle mobility and builds the grid.
    pub fn new(cfg: SystemConfig) -> Result<Self> {
        check_scalars(&cfg)?;
        let tables = FiberTables::new(&cfg.fibers, cfg.planar)?;
        let mobility = match &cfg.periodic {
            None => Mobility::new(cfg.viscosity, cfg.wall)?,
            Some(p) => {
                check_periodic_scene(&cfg, p, &tables.radii)?;
                let a_max = tables
                    .radii
                    .iter()
                    .chain(&cfg.obstacle_radii)
                    .cloned()
                    .fold(0.0, f64::max);
                let n = tables.radii.len() + cfg.obstacle_radii.len();
                Mobility::periodic(EwaldSplit::new(
                    &p.cell,
                    n,
                    a_max,
                    cfg.viscosity,
                    p.tolerance,
                )?)?
            }
        };
        let cell = mobility.cell().cloned();
        let mut obstacle = ObstacleConstraint::with_options(
            &cfg.obstacle_positions,
            &cfg.obstacle_radii,
            mobility.clone(),
            &cfg.obstacle,
        )?;
        if cfg.planar {
            obstacle.enable_planar()?;
        }
        let max_fiber_radius = tables.radii.iter().cloned().fold(0.0, f64::max);
        let max_obstacle_radius = cfg.obstacle_radii.iter().cloned().fold(0.0, f64::max);
        let pairs = PairSearch::new(
            cfg.contact,
            &cfg.obstacle_positions,
            max_fiber_radius,
            max_obstacle_radius,
            suspension::fiber_of_bead(&tables.offsets),
            cell.clone(),
        );
        if cfg.planar {
            match &cell {
                None => check_mirror_symmetric(
                    &cfg.obstacle_positions,
                    &cfg.obstacle_radii,
                    pairs.grid(),
                )?,
                Some(c) => {
                    check_mirror_symmetric_cell(&cfg.obstacle_positions, &cfg.obstacle_radii, c)?
                }
            }
            if let Some(w) = &cfg.wall {
                if w.normal()[2] != 0.0 {
                    return Err(FiberError::invalid(
                        "wall.normal",
                        format!(
                            "a planar system needs a wall mirror-symmetric about z = 0 (normal in \
                             the xy plane), got normal {:?}; use planar = false",
                            w.normal()
                        ),
                    ));
                }
            }
        }
        let lambda_inf = match &cfg.flow {
            None => vec![0.0; cfg.obstacle_positions.len()],
            Some(flow) => flow_multipliers(flow, &obstacle, cfg.planar)?,
        };
        let jacobian = cfg.jacobian.resolve(
            cfg.fibers.len(),
            tables.radii.len() * if cfg.planar { 2 } else { 3 },
        );
        Ok(System {
            fibers: cfg.fibers,
            offsets: tables.offsets,
            n_fiber: tables.radii.len(),
            fiber_radii: tables.radii,
            bead_forces: tables.bead_forces,
            obstacle,
            contact: cfg.contact,
            pairs,
            mobility,
            planar: cfg.planar,
            workspace: Mutex::new(Workspace::default()),
            mobility_reuse_distance: cfg.mobility_reuse_distance,
            mobility_cache: Mutex::new(Vec::new()),
            // In a cell the blocks are held by the whole obstacle (its images are everywhere).
            block_obstacle_range: if cell.is_some() {
                f64::INFINITY
            } else {
                cfg.block_obstacle_range
            },
            jacobian,
            flow: cfg.flow,
            lambda_inf,
            n_rhs: AtomicU64::new(0),
            n_jac: AtomicU64::new(0),
        })
    }

    /// Number of fiber beads over all fibers.
    pub fn n_fiber_beads(&self) -> usize {
        self.n_fiber
    }

    /// Number of obstacle beads.
    pub fn n_obstacle_beads(&self) -> usize {
        self.obstacle.n()
    }

    /// Components per fiber bead in the state (2 when planar, else 3).
    pub fn dof_per_bead(&self) -> usize {
        if self.planar {
            2
        } else {
            3
        }
    }

    /// Length of the state vector.
    pub fn n_dof(&self) -> usize {
        self.dof_per_bead() * self.n_fiber
    }

    /// The Ewald split of the scene's periodic cell, `None` outside a cell.
    pub fn periodic(&self) -> Option<&EwaldSplit> {
        self.mobility.split()
    }

    /// Whether the state is planar.
    pub fn planar(&self) -> bool {
        self.planar
    }

    /// Radius of every fiber bead.
    pub fn fiber_radii(&self) -> &[f64] {
        &self.fiber_radii
    }

    /// Index of the first bead of each fiber, and the total at the end.
    pub fn fiber_offsets(&self) -> &[usize] {
        &self.offsets
    }

    /// `r/(a_i + a_j)` below which two beads are past the maximum of the contact law
    /// ([`crate::contact::Repulsion::breach_ratio`]): a run whose beads get closer has failed.
    pub fn breach_ratio(&self) -> f64 {
        self.contact.repulsion.breach_ratio()
    }

    /// The obstacle constraint.
    pub fn obstacle(&self) -> &ObstacleConstraint {
        &self.obstacle
    }

    /// Counts of `rhs` and `jacobian` evaluations so far.
    pub fn counters(&self) -> (u64, u64) {
        (
            self.n_rhs.load(Ordering::Relaxed),
            self.n_jac.load(Ordering::Relaxed),
        )
    }

    /// Flat 3D positions from a state vector.
    pub fn positions_from_state(&self, y: &[f64], out: &mut Vec<f64>) -> Result<()> {
        if y.len() != self.n_dof() {
            return Err(FiberError::invalid(
                "y",
                format!(
                    "has length {}; expected {} (= {} fiber beads × {})",
                    y.len(),
                    self.n_dof(),
                    self.n_fiber,
                    self.dof_per_bead()
                ),
            ));
        }
        if let Some(k) = y.iter().position(|v| !v.is_finite()) {
            return Err(FiberError::NonFinite {
                what: "state y".into(),
                detail: format!(
                    " (entry {k} = {}, fiber bead {})",
                    y[k],
                    k / self.dof_per_bead()
                ),
            });
        }
        out.clear();
        if self.planar {
            for c in y.chunks_exact(2) {
                out.extend_from_slice(&[c[0], c[1], 0.0]);
            }
        } else {
            out.extend_from_slice(y);
        }
        Ok(())
    }

    /// The local unit tangent of every fiber bead at state `y` (SPEC §3.3's
    /// [`bead_tangents`], fiber by fiber), flat `3 N_F`, into `out`.
    ///
    /// The positions go through the rhs workspace (no allocation: the Rust integrator calls
    /// this after every rhs evaluation).
    pub fn bead_tangents(&self, y: &[f64], out: &mut Vec<f64>) -> Result<()> {
        self.with_workspace(|ws| {
            let pos = &mut ws.positions;
            self.positions_from_state(y, pos)?;
            out.clear();
            out.resize(pos.len(), 0.0);
            for w in self.offsets.windows(2) {
                let (a, b) = (3 * w[0], 3 * w[1]);
                bead_tangents(&pos[a..b], &mut out[a..b]);
            }
            Ok(())
        })
    }

    /// State vector from flat 3D positions (drops z when planar; z must then be 0).
    pub fn state_from_positions(&self, positions: &[f64]) -> Result<Vec<f64>> {
        self.check_positions(positions)?;
        if self.planar {
            if let Some(i) = (0..self.n_fiber).find(|&i| positions[3 * i + 2] != 0.0) {
                return Err(FiberError::invalid(
                    "positions",
                    format!(
                        "fiber bead {i} has z = {}; a planar system needs z = 0",
                        positions[3 * i + 2]
                    ),
                ));
            }
            Ok(positions
                .chunks_exact(3)
                .flat_map(|c| [c[0], c[1]])
                .collect())
        } else {
            Ok(positions.to_vec())
        }
    }

    /// Shape, finiteness and (above a wall) bead centres above it: the check of every public
    /// call that takes fiber positions.
    fn check_positions(&self, positions: &[f64]) -> Result<()> {
        self.check_shape(positions)?;
        if let Some(w) = self.mobility.wall() {
            w.heights("positions", positions)?;
        }
        Ok(())
    }

    /// Shape and finiteness only: for the contact report (which measures penetration of the
    /// wall too) and the Jacobian at the integrator's trial states.
    fn check_shape(&self, positions: &[f64]) -> Result<()> {
        if positions.len() != 3 * self.n_fiber {
            return Err(FiberError::invalid(
                "positions",
                format!(
                    "has {} coordinates; expected shape ({}, 3)",
                    positions.len(),
                    self.n_fiber
                ),
            ));
        }
        check_finite("positions", positions)
    }

    fn fiber_slice<'a>(&self, positions: &'a [f64], k: usize) -> &'a [f64] {
        &positions[3 * self.offsets[k]..3 * self.offsets[k + 1]]
    }

    /// The bead sets of a contact search.
    fn contact_beads(&self) -> ContactBeads<'_> {
        ContactBeads {
            obstacle_positions: self.obstacle.positions(),
            obstacle_radii: self.obstacle.radii(),
            fiber_radii: &self.fiber_radii,
        }
    }

    /// Calls `visit(i, j_or_obstacle, d, a_i, a_j)` for every repelling pair, in a fixed order:
    /// fiber–obstacle pairs (`Pair::Obstacle`), fiber–fiber pairs (`Pair::Fiber(j)`, j > i),
    /// then fiber–wall pairs (`Pair::Wall`).
    ///
    /// Wall contact (SPEC §11.2, §3.1): a fiber bead of radius `a` at height `h` repels the wall
    /// like a bead pair with its mirror image, a bead of the same radius at separation
    /// `d = 2h n` (σ = 2a, so the cutoff is reached at `h = c a` and the breach ratio applies to
    /// `h/a`). The image moves with the bead, so the force is the pair force `F(d)` (along
    /// `+n`), its potential `φ(2h)/2` (`−∂_r[φ(2h)/2] = −φ'(2h) n = F`) and its Jacobian
    /// `∂F/∂r = J(d) ∂d/∂r = 2 J(d) n nᵀ`, with `J` the pair Jacobian of [`crate::contact`]
    /// (symmetric, zero for motions along the wall). Why this form: it is the pair law itself,
    /// so a bead touching the wall (`h = a`) is pushed with exactly `F_R`, as a bead touching
    /// another bead; the force vanishes smoothly at the cutoff (`C³`, good for BDF), and a
    /// fiber resting on a floor sits where it would sit on a bead of its own radius
    /// (`h/a ≈ 1.07`).
    fn for_each_contact(
        &self,
        positions: &[f64],
        mut visit: impl FnMut(usize, Pair, &Vector3<f64>, f64, f64),
    ) {
        let rep = &self.contact.repulsion;
        self.visit_pairs(positions, &mut visit);
        if let Some(w) = self.mobility.wall() {
            let n = Vector3::from(w.normal());
            for i in 0..self.n_fiber {
                let a = self.fiber_radii[i];
                // |h|: a trial state below the wall is still pushed back up (frames past the
                // breach are refused by the caller, see `contact_report`).
                let d = n * (2.0 * w.height(&bead(positions, i)).abs());
                let rc = rep.cutoff(a, a);
                if d.norm_squared() < rc * rc {
                    visit(i, Pair::Wall, &d, a, a);
                }
            }
        }
    }

    /// The fiber–obstacle and fiber–fiber pairs of [`Self::for_each_contact`] that repel
    /// ([`PairSearch::visit_pairs`]).
    fn visit_pairs(
        &self,
        positions: &[f64],
        visit: &mut impl FnMut(usize, Pair, &Vector3<f64>, f64, f64),
    ) {
        self.pairs
            .visit_pairs(&self.contact_beads(), positions, visit);
    }

    /// Adds the repulsion on every fiber bead to `out`.
    pub fn add_repulsion_force(&self, positions: &[f64], out: &mut [f64]) {
        let rep = self.contact.repulsion;
        self.for_each_contact(positions, |i, pair, d, ai, aj| {
            let f = rep.force(d, ai, aj);
            for c in 0..3 {
                out[3 * i + c] += f[c];
            }
            if let Pair::Fiber(j) = pair {
                for c in 0..3 {
                    out[3 * j + c] -= f[c];
                }
            }
        });
    }

    /// Number of repelling pairs, the closest approach `min r/σ` and the pair that has it.
    pub fn contact_report(&self, positions: &[f64]) -> Result<ContactReport> {
        self.check_shape(positions)?;
        let mut rep = ContactReport {
            n_pairs: 0,
            min_distance_ratio: f64::INFINITY,
            closest: None,
        };
        self.for_each_contact(positions, |i, pair, d, ai, aj| {
            rep.n_pairs += 1;
            let ratio = match (pair, self.mobility.wall()) {
                // Signed: h/a, negative for a bead through the wall.
                (Pair::Wall, Some(w)) => w.height(&bead(positions, i)) / ai,
                _ => d.norm() / (ai + aj),
            };
            if ratio < rep.min_distance_ratio || rep.closest.is_none() {
                rep.min_distance_ratio = ratio;
                rep.closest = Some((i, pair));
            }
        });
        Ok(rep)
    }

    /// Which fiber beads touch an obstacle (length `N_F`): bead `i` is in contact when it is
    /// closer than the repulsion cutoff `R_c = c (a_i + a_O)` to some obstacle bead (SPEC §3.1),
    /// i.e. exactly the beads an obstacle pushes on when fiber–obstacle repulsion is on (the
    /// same pairs as the force, the pair search's `scan_obstacle_pairs`). Geometric: the flag
    /// `ContactOptions::fiber_obstacle` does not change it.
    pub fn obstacle_contacts(&self, positions: &[f64]) -> Result<Vec<bool>> {
        self.check_positions(positions)?;
        let mut out = vec![false; self.n_fiber];
        self.mark_obstacle_contacts(positions, &mut out);
        Ok(out)
    }

    /// Checks `n` configurations stored back to back (a whole number of frames of `3 N_F`
    /// finite coordinates); returns the length of one frame, `3 N_F`.
    fn check_frames(&self, frames: &[f64]) -> Result<usize> {
        let m = 3 * self.n_fiber;
        if !frames.len().is_multiple_of(m) {
            return Err(FiberError::invalid(
                "positions",
                format!(
                    "has {} coordinates, not a whole number of frames of shape ({}, 3)",
                    frames.len(),
                    self.n_fiber
                ),
            ));
        }
        check_finite("positions", frames)?;
        Ok(m)
    }

    /// [`Self::obstacle_contacts`] of `n` configurations stored back to back (`frames` of length
    /// `3 N_F n`): `n N_F` flags, frame by frame. The frames run in parallel (rayon).
    pub fn obstacle_contacts_frames(&self, frames: &[f64]) -> Result<Vec<bool>> {
        let m = self.check_frames(frames)?;
        let mut out = vec![false; frames.len() / 3];
        out.par_chunks_mut(self.n_fiber)
            .zip(frames.par_chunks(m))
            .for_each(|(o, p)| self.mark_obstacle_contacts(p, o));
        Ok(out)
    }

    /// Sets `out[i]` for every fiber bead `i` within the cutoff of an obstacle bead.
    fn mark_obstacle_contacts(&self, positions: &[f64], out: &mut [bool]) {
        self.pairs.scan_obstacle_pairs(
            &self.contact_beads(),
            positions,
            0.0,
            |i, _, _, _, _, _| out[i] = true,
        );
    }

    /// Total force `F' = F^G + F^E + F^R` on the fiber beads, into `out` (length 3N_F).
    fn total_force(&self, positions: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(&self.bead_forces);
        for (k, f) in self.fibers.iter().enumerate() {
            let p = self.fiber_slice(positions, k);
            let o = &mut out[3 * self.offsets[k]..3 * self.offsets[k + 1]];
            add_stretching_force(p, &f.elasticity, o);
            add_bending_force(p, &f.elasticity, o);
        }
        self.add_repulsion_force(positions, out);
        if self.planar {
            for i in 0..self.n_fiber {
                out[3 * i + 2] = 0.0;
            }
        }
    }

    /// Every force contribution separately.
    pub fn force_breakdown(&self, positions: &[f64]) -> Result<ForceBreakdown> {
        self.check_positions(positions)?;
        let n3 = 3 * self.n_fiber;
        let mut b = ForceBreakdown {
            stretching: vec![0.0; n3],
            bending: vec![0.0; n3],
            gravity: self.bead_forces.clone(),
            repulsion: vec![0.0; n3],
            repulsion_tangential: vec![0.0; self.n_fiber],
        };
        let mut tangents = vec![0.0; n3];
        for (k, f) in self.fibers.iter().enumerate() {
            let p = self.fiber_slice(positions, k);
            let r = 3 * self.offsets[k]..3 * self.offsets[k + 1];
            add_stretching_force(p, &f.elasticity, &mut b.stretching[r.clone()]);
            add_bending_force(p, &f.elasticity, &mut b.bending[r.clone()]);
            bead_tangents(p, &mut tangents[r]);
        }
        self.add_repulsion_force(positions, &mut b.repulsion);
        for i in 0..self.n_fiber {
            b.repulsion_tangential[i] = (0..3)
                .map(|c| b.repulsion[3 * i + c] * tangents[3 * i + c])
                .sum();
        }
        Ok(b)
    }

    /// Total potential `Φ = E^S + E^B + Σφ − Σ F^G·r` (SPEC §4.3); it never increases in time.
    pub fn energy(&self, positions: &[f64]) -> Result<f64> {
        self.check_positions(positions)?;
        let mut e = 0.0;
        for (k, f) in self.fibers.iter().enumerate() {
            let p = self.fiber_slice(positions, k);
            e += stretching_energy(p, &f.elasticity) + bending_energy(p, &f.elasticity);
        }
        let rep = self.contact.repulsion;
        self.for_each_contact(positions, |_, pair, d, ai, aj| {
            let phi = rep.potential(d, ai, aj);
            e += if matches!(pair, Pair::Wall) {
                0.5 * phi
            } else {
                phi
            };
        });
        e -= positions
            .iter()
            .zip(&self.bead_forces)
            .map(|(r, f)| r * f)
            .sum::<f64>();
        Ok(e)
    }

    /// `U_F = M_eff F_F` for given fiber forces (flat 3N_F) at given positions, into `ws`; with
    /// `with_flow` and an ambient flow, `U_F = ũ(R_F) + M_FO λ∞ + M_eff F_F` (SPEC §11.1; the
    /// `M_FO λ∞` term rides on the product of the constraint correction).
    fn apply_mobility(
        &self,
        positions: &[f64],
        forces: &[f64],
        ws: &mut Workspace,
        with_flow: bool,
    ) -> Result<()> {
        let flow = self.flow.as_ref().filter(|_| with_flow);
        let n3 = 3 * self.n_fiber;
        ws.velocities.clear();
        ws.velocities.resize(n3, 0.0);
        let lambda_inf = flow.map(|_| &self.lambda_inf[..]);
        // The exact in-plane reduction (module `coplanar`) needs beads and forces in the plane
        // (a planar state has them; `mobility_product` may be given others) in free space.
        let in_plane = self.planar
            && self.mobility.wall().is_none()
            && self.mobility.cell().is_none()
            && positions.chunks_exact(3).all(|p| p[2] == 0.0)
            && forces.chunks_exact(3).all(|f| f[2] == 0.0);
        let plane_pairs = in_plane && self.n_fiber * self.n_fiber / 2 <= coplanar::SYM_MAX_PAIRS;
        let plane_obstacle = in_plane && (self.obstacle.n() == 0 || self.obstacle.planar_enabled());
        if in_plane {
            ws.planar.fiber.set(positions, &self.fiber_radii);
        }
        if !(plane_pairs && plane_obstacle) {
            self.mobility
                .set_positions_continued(positions, &self.fiber_radii, &mut ws.fiber);
            self.mobility.set_forces(&mut ws.fiber, forces);
        }
        if plane_pairs {
            let visc = self.mobility.viscosity();
            coplanar::sym_matvec(&mut ws.planar, forces, visc, &mut ws.velocities);
        } else {
            self.mobility.sym_matvec(&ws.fiber, &mut ws.velocities);
        }
        if plane_obstacle {
            self.obstacle.subtract_correction_planar(
                forces,
                &mut ws.velocities,
                &mut ws.planar,
                lambda_inf,
            );
        } else {
            self.obstacle.subtract_correction(
                &ws.fiber,
                &mut ws.velocities,
                &mut ws.work,
                &mut ws.obstacle,
                &mut ws.fiber_work,
                lambda_inf,
            )?;
        }
        if let Some(flow) = flow {
            self.add_faxen_velocity(flow, positions, &mut ws.velocities);
        }
        Ok(())
    }

    /// Adds `ũ(r_i)` of every fiber bead to `out` (flat 3N_F); nothing for a given flow.
    fn add_faxen_velocity(&self, flow: &FlowField, positions: &[f64], out: &mut [f64]) {
        if !flow.is_analytic() {
            return;
        }
        for (i, &a) in self.fiber_radii.iter().enumerate() {
            let u = flow.faxen_velocity(&positions[3 * i..3 * i + 3], a);
            for c in 0..3 {
                out[3 * i + c] += u[c];
            }
        }
    }

    fn with_workspace<T>(&self, f: impl FnOnce(&mut Workspace) -> T) -> T {
        match self.workspace.try_lock() {
            Ok(mut ws) => f(&mut ws),
            Err(_) => f(&mut Workspace::default()),
        }
    }

    /// Constrained fiber velocities `U_F = M_eff F'` (flat 3N_F) at a configuration; with an
    /// ambient flow `U_F = ũ(R_F) + M_FO λ∞ + M_eff F'` (`ũ` omitted for a given flow).
    pub fn velocities(&self, positions: &[f64]) -> Result<Vec<f64>> {
        self.check_positions(positions)?;
        self.with_workspace(|ws| {
            let mut forces = std::mem::take(&mut ws.forces);
            self.total_force(positions, &mut forces);
            let r = self.apply_mobility(positions, &forces, ws, true);
            ws.forces = forces;
            r.map(|_| ws.velocities.clone())
        })
    }

    /// `U_F = M_eff F` for arbitrary fiber forces `F` (flat 3N_F), without the ambient flow.
    pub fn mobility_product(&self, positions: &[f64], forces: &[f64]) -> Result<Vec<f64>> {
        self.check_positions(positions)?;
        if forces.len() != positions.len() {
            return Err(FiberError::invalid(
                "forces",
                format!("expected shape ({}, 3)", self.n_fiber),
            ));
        }
        check_finite("forces", forces)?;
        self.with_workspace(|ws| {
            self.apply_mobility(positions, forces, ws, false)?;
            Ok(ws.velocities.clone())
        })
    }

    /// Right-hand side `dy/dt` for the state `y`, into `out` (length n_dof).
    pub fn rhs(&self, y: &[f64], out: &mut [f64]) -> Result<()> {
        self.n_rhs.fetch_add(1, Ordering::Relaxed);
        self.with_workspace(|ws| {
            let mut pos = std::mem::take(&mut ws.positions);
            let mut forces = std::mem::take(&mut ws.forces);
            let mut r = self.positions_from_state(y, &mut pos);
            if r.is_ok() {
                self.total_force(&pos, &mut forces);
                r = self.apply_mobility(&pos, &forces, ws, true);
            }
            ws.positions = pos;
            ws.forces = forces;
            r?;
            let d = self.dof_per_bead();
            for i in 0..self.n_fiber {
                for c in 0..d {
                    out[d * i + c] = ws.velocities[3 * i + c];
                }
            }
            if all_finite(out) {
                return Ok(());
            }
            if let Some(k) = out.iter().position(|v| !v.is_finite()) {
                return Err(FiberError::NonFinite {
                    what: "fiber velocity".into(),
                    detail: format!(" (state entry {k}, fiber bead {})", k / d),
                });
            }
            Ok(())
        })
    }

    /// Force Jacobian `K = ∂F'/∂R` in block form (3×3 blocks over fiber beads).
    pub fn force_jacobian(&self, positions: &[f64]) -> Result<BlockJacobian> {
        self.check_shape(positions)?;
        let mut jac = BlockJacobian::new(self.n_fiber);
        for (k, f) in self.fibers.iter().enumerate() {
            add_elastic_jacobian(
                self.fiber_slice(positions, k),
                &f.elasticity,
                self.offsets[k],
                &mut jac,
            );
        }
        let rep = self.contact.repulsion;
        self.for_each_contact(positions, |i, pair, d, ai, aj| {
            let m = rep.jacobian(d, ai, aj);
            match pair {
                Pair::Obstacle => jac.add(i, i, &m),
                Pair::Fiber(j) => {
                    jac.add(i, i, &m);
                    jac.add(j, j, &m);
                    jac.add(i, j, &(-m));
                    jac.add(j, i, &(-m));
                }
                Pair::Wall => {
                    let n = Vector3::from(self.mobility.wall().map_or([0.0; 3], |w| w.normal()));
                    jac.add(i, i, &(m * (n * n.transpose()) * 2.0));
                }
            }
        });
        Ok(jac)
    }

    /// Dense effective mobility over the state components (column-major n_dof²).
    pub fn effective_mobility(&self, positions: &[f64]) -> Result<faer::Mat<f64>> {
        self.check_positions(positions)?;
        self.obstacle
            .effective_mobility(positions, &self.fiber_radii, self.dof_per_bead())
    }

    /// Jacobian `∂(dy/dt)/∂y ≈ M_eff K` (the ∂M/∂R term is neglected, SPEC §4.4), plus with an
    /// ambient flow the exact block-diagonal terms of [`Self::flow_jacobian_blocks`] (SPEC §11.1);
    /// row-major `n_dof × n_dof`.
    pub fn jacobian(&self, y: &[f64]) -> Result<Vec<f64>> {
        let jt = self.jacobian_col_major(y)?;
        let m = self.n_dof();
        let mut out = vec![0.0; m * m];
        for c in 0..m {
            for r in 0..m {
                out[r * m + c] = jt[c * m + r];
            }
        }
        Ok(out)
    }

    /// [`Self::jacobian`] in column-major order (`out[c * n_dof + r] = J[r][c]`), the layout
    /// of faer matrices (the Rust integrator's Newton matrix): [`Self::jacobian_blocks`]
    /// scattered into the dense matrix (zeros outside the blocks).
    pub fn jacobian_col_major(&self, y: &[f64]) -> Result<Vec<f64>> {
        Ok(self.jacobian_blocks(y)?.into_dense_col_major())
    }

    /// How this system's Jacobian couples the fibers ([`JacobianCoupling::Auto`] resolved).
    pub fn jacobian_coupling(&self) -> JacobianCoupling {
        self.jacobian
    }

    /// The pairs of fibers `(k, l)`, `k < l`, with a bead pair within the repulsion cutoff
    /// `R_c = c (a_i + a_j)` (SPEC §3.1), sorted, each once; geometric (whether fiber–fiber
    /// repulsion is on does not matter).
    pub fn touching_fibers(&self, positions: &[f64]) -> Result<Vec<(usize, usize)>> {
        self.check_positions(positions)?;
        Ok(self.touching_pairs(positions))
    }

    fn touching_pairs(&self, positions: &[f64]) -> Vec<(usize, usize)> {
        suspension::touching_fibers(
            positions,
            &self.fiber_radii,
            &self.offsets,
            self.contact.repulsion.cutoff_factor,
            self.mobility.cell(),
        )
    }

    /// [`Self::touching_fibers`] of `n` configurations stored back to back (`frames` of length
    /// `3 N_F n`), as `n` symmetric `n_fibers × n_fibers` flag matrices (row-major, frame by
    /// frame, `false` on the diagonal). The frames run in parallel (rayon).
    pub fn fiber_contacts_frames(&self, frames: &[f64]) -> Result<Vec<bool>> {
        let m = self.check_frames(frames)?;
        let nf = self.fibers.len();
        let mut out = vec![false; frames.len() / m * nf * nf];
        if nf > 1 {
            out.par_chunks_mut(nf * nf)
                .zip(frames.par_chunks(m))
                .for_each(|(o, p)| {
                    for (k, l) in self.touching_pairs(p) {
                        o[k * nf + l] = true;
                        o[l * nf + k] = true;
                    }
                });
        }
        Ok(out)
    }

    /// The fiber clusters of the Jacobian at `positions`: every fiber together for the dense
    /// coupling, the connected groups of touching fibers for blocks ([`crate::suspension`]).
    pub fn jacobian_clusters(&self, positions: &[f64]) -> Result<Vec<Vec<usize>>> {
        self.check_positions(positions)?;
        Ok(self.clusters_at(positions))
    }

    fn clusters_at(&self, positions: &[f64]) -> Vec<Vec<usize>> {
        let nf = self.fibers.len();
        match self.jacobian {
            JacobianCoupling::Blocks => suspension::clusters(nf, &self.touching_pairs(positions)),
            _ => vec![(0..nf).collect()],
        }
    }

    /// The block and local index of every fiber bead, for blocks of fiber beads `beads` that
    /// partition them (one per cluster, [`Self::cluster_beads`]).
    fn bead_places(&self, beads: &[Vec<usize>]) -> Vec<(usize, usize)> {
        let mut place = vec![(0usize, 0usize); self.n_fiber];
        for (c, b) in beads.iter().enumerate() {
            for (local, &i) in b.iter().enumerate() {
                place[i] = (c, local);
            }
        }
        place
    }

    /// The fiber beads of a cluster of fibers, increasing.
    fn cluster_beads(&self, cluster: &[usize]) -> Vec<usize> {
        cluster
            .iter()
            .flat_map(|&k| self.offsets[k]..self.offsets[k + 1])
            .collect()
    }

    /// The Jacobian `∂(dy/dt)/∂y ≈ M_eff K` (plus the flow's terms) by diagonal blocks, one per
    /// fiber cluster of [`Self::jacobian_clusters`]: a single block over the whole state for
    /// the dense coupling; for blocks, `M_eff[C, C] K[C, C]` per cluster `C`, where `K` is
    /// exactly block-diagonal and only the hydrodynamic coupling between clusters is left out
    /// (SPEC §11.4). `M_eff` blocks are reused while the clusters are unchanged and no bead has
    /// moved farther than the reuse distance.
    pub fn jacobian_blocks(&self, y: &[f64]) -> Result<JacobianBlocks> {
        self.n_jac.fetch_add(1, Ordering::Relaxed);
        let mut pos = Vec::new();
        self.positions_from_state(y, &mut pos)?;
        let d = self.dof_per_bead();
        let clusters = self.clusters_at(&pos);
        let beads: Vec<Vec<usize>> = clusters.iter().map(|c| self.cluster_beads(c)).collect();
        let mut cache = self
            .mobility_cache
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let mut old = std::mem::take(&mut *cache);
        for (cluster, b) in clusters.iter().zip(&beads) {
            let sub_pos: Vec<f64> = b.iter().flat_map(|&i| bead(&pos, i)).collect();
            let kept = old.iter().position(|(c, p0, _)| {
                self.mobility_reuse_distance > 0.0
                    && c == cluster
                    && p0
                        .iter()
                        .zip(&sub_pos)
                        .all(|(a, b)| (a - b).abs() <= self.mobility_reuse_distance)
            });
            // A reused block keeps the positions it was computed at: the reuse distance is
            // measured from there, not from the previous Jacobian's (else M_eff drifts).
            let (reference, block) = match kept {
                Some(k) => {
                    let (_, p0, m) = old.swap_remove(k);
                    (p0, m)
                }
                None => {
                    let sub_rad: Vec<f64> = b.iter().map(|&i| self.fiber_radii[i]).collect();
                    let m = match self.jacobian {
                        JacobianCoupling::Blocks => {
                            let length = cluster
                                .iter()
                                .map(|&k| {
                                    let f = &self.fibers[k];
                                    2.0 * f.elasticity.radius * f.n_beads as f64
                                })
                                .fold(0.0, f64::max);
                            self.obstacle.effective_mobility_local(
                                &sub_pos,
                                &sub_rad,
                                d,
                                self.block_obstacle_range * length,
                            )?
                        }
                        _ => self.obstacle.effective_mobility(&sub_pos, &sub_rad, d)?,
                    };
                    (sub_pos, Arc::new(m))
                }
            };
            cache.push((cluster.clone(), reference, block));
        }
        drop(old);
        let meff: Vec<&faer::Mat<f64>> = cache.iter().map(|(_, _, m)| &**m).collect();
        // Block and local index of every fiber bead.
        let place = self.bead_places(&beads);
        let mut values: Vec<Vec<f64>> = beads
            .iter()
            .map(|b| vec![0.0; (d * b.len()).pow(2)])
            .collect();
        // Column d*lj+b of block c of M_eff K is Σ_{i,a} K_ij[a][b] M_eff_c[:, d*li+a].
        let k = self.force_jacobian(&pos)?;
        for (i, j, blk) in k.blocks() {
            let ((ci, li), (cj, lj)) = (place[i], place[j]);
            if ci != cj {
                // Cannot happen: K couples beads within the cutoff, which share a cluster.
                continue;
            }
            let m = d * beads[ci].len();
            let jt = &mut values[ci];
            let src: [&[f64]; 3] =
                std::array::from_fn(|a| meff[ci].col_as_slice(d * li + a.min(d - 1)));
            for b in 0..d {
                let dst = &mut jt[(d * lj + b) * m..(d * lj + b + 1) * m];
                let k = [
                    blk[(0, b)],
                    blk[(1, b)],
                    if d == 3 { blk[(2, b)] } else { 0.0 },
                ];
                add_scaled_columns(dst, &src[..d], &k[..d]);
            }
        }
        drop(meff);
        drop(cache);
        if self.flow.is_some() {
            for (i, blk) in self.flow_jacobian_blocks(&pos)?.iter().enumerate() {
                let (c, l) = place[i];
                let m = d * beads[c].len();
                for a in 0..d {
                    for b in 0..d {
                        values[c][(d * l + b) * m + d * l + a] += blk[(a, b)];
                    }
                }
            }
        }
        if !values.iter().all(|v| all_finite(v)) {
            return Err(FiberError::NonFinite {
                what: "Jacobian".into(),
                detail: String::new(),
            });
        }
        let groups = beads
            .iter()
            .map(|b| {
                b.iter()
                    .flat_map(|&i| (0..d).map(move |c| d * i + c))
                    .collect()
            })
            .collect();
        Ok(JacobianBlocks {
            n: self.n_dof(),
            groups,
            values,
        })
    }
}

impl System {
    /// An estimate of one rhs evaluation's work, in floating-point operations at the speed of
    /// an LU factorization (the unit in which the Rust integrator weighs a Jacobian refresh,
    /// the `integrator` module). Measured on the 2-core development machine (AVX2, an LU at
    /// 14 GFLOP/s, 0.07 ns an operation): the symmetric fiber–fiber kernel about 60 per pair
    /// in 3D and 43 in the plane (3.0 ns a pair); the fiber–obstacle products 120 per pair in
    /// 3D (two kernel passes, 4 ns a pair) and 32 with the in-plane reduction (one pass, 1.6 ns
    /// a pair, and the transpose from the kept coefficients, 0.65 ns); the obstacle solve a
    /// dense product `2 (d N_O)²` with `d` = 3, or 2 in the plane.
    pub fn rhs_work(&self) -> f64 {
        let (f, o) = (self.n_fiber as f64, self.obstacle.n() as f64);
        let (fiber_pair, pair, d) = if self.planar && self.obstacle.planar_enabled() {
            (43.0, 32.0, 2.0)
        } else {
            (60.0, 120.0, 3.0)
        };
        fiber_pair * f * (f - 1.0) / 2.0 + pair * f * o + 2.0 * (d * o).powi(2)
    }

    /// The dense effective mobility over the whole state that the last
    /// [`Self::jacobian_blocks`] holds, when it is exactly [`Self::effective_mobility`] at
    /// `positions`: the dense coupling (one block of every fiber, not the local blocks of
    /// [`JacobianCoupling::Blocks`]), computed at these very positions (bit for bit). `None`
    /// otherwise. The stochastic step (the `brownian` module, a layer above this one) draws
    /// its noise from it instead of building the same matrix twice.
    pub fn cached_effective_mobility(&self, positions: &[f64]) -> Option<Arc<faer::Mat<f64>>> {
        if self.jacobian == JacobianCoupling::Blocks {
            return None;
        }
        let cache = self
            .mobility_cache
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        match cache.as_slice() {
            [(cluster, p0, m)]
                if cluster.len() == self.fibers.len()
                    && cluster.iter().enumerate().all(|(i, &k)| i == k)
                    && p0.len() == positions.len()
                    && p0
                        .iter()
                        .zip(positions)
                        .all(|(a, b)| a.to_bits() == b.to_bits()) =>
            {
                Some(Arc::clone(m))
            }
            _ => None,
        }
    }

    /// An estimate of one Jacobian evaluation's work in the units of [`Self::rhs_work`]: the
    /// product `M_eff K` over the blocks of the last Jacobian, `10 d m²` for a block of order
    /// `m` (`K` has about five `d × d` blocks per block column: the bending stencil and the
    /// contacts); the `M_eff` blocks themselves are rebuilt only when the fibers have moved, so
    /// they do not count. 0 before the first Jacobian.
    pub fn jacobian_work(&self) -> f64 {
        let d = self.dof_per_bead() as f64;
        let cache = self
            .mobility_cache
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        cache
            .iter()
            .map(|(_, _, m)| 10.0 * d * (m.nrows() as f64).powi(2))
            .sum()
    }

    /// [`JacobianAction`] at the state `y`: the `M_eff` blocks of the last
    /// [`Self::jacobian_blocks`] with the force Jacobian `K` evaluated at `y`, restricted to
    /// each block (a contact formed since then between two blocks is left out, as the blocks
    /// leave out the coupling between clusters). `None` before any Jacobian, and with an
    /// ambient flow (whose Jacobian terms are not part of the action).
    pub fn jacobian_action(&self, y: &[f64]) -> Result<Option<JacobianAction>> {
        if self.flow.is_some() {
            return Ok(None);
        }
        let cache = self
            .mobility_cache
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if cache.is_empty() {
            return Ok(None);
        }
        let mut pos = Vec::new();
        self.positions_from_state(y, &mut pos)?;
        let d = self.dof_per_bead();
        let beads: Vec<Vec<usize>> = cache
            .iter()
            .map(|(cluster, _, _)| self.cluster_beads(cluster))
            .collect();
        let place = self.bead_places(&beads);
        let mut stiffness: Vec<Vec<(usize, usize, [f64; 9])>> = vec![Vec::new(); cache.len()];
        for (i, j, blk) in self.force_jacobian(&pos)?.blocks() {
            let ((ci, li), (cj, lj)) = (place[i], place[j]);
            if ci == cj {
                let mut v = [0.0; 9];
                for a in 0..3 {
                    for b in 0..3 {
                        v[a * 3 + b] = blk[(a, b)];
                    }
                }
                stiffness[ci].push((li, lj, v));
            }
        }
        Ok(Some(JacobianAction {
            blocks: cache
                .iter()
                .zip(stiffness)
                .map(|((_, _, m), k)| ActionBlock {
                    mobility: Arc::clone(m),
                    stiffness: k,
                    dim: d,
                })
                .collect(),
        }))
    }
}

impl System {
    /// The ambient flow, if any.
    pub fn flow(&self) -> Option<&FlowField> {
        self.flow.as_ref()
    }

    /// `λ∞ = −M_OO⁻¹ ũ(R_O)`, the forces the obstacle beads exert on the fluid to hold still in
    /// the ambient flow (flat 3N_O; zeros without a flow; SPEC §11.1).
    pub fn lambda_inf(&self) -> &[f64] {
        &self.lambda_inf
    }

    /// The flow part of the fiber velocities, `ũ(R_F) + M_FO λ∞` (flat 3N_F; `ũ` omitted for a
    /// given flow), zero without a flow.
    pub fn flow_velocity(&self, positions: &[f64]) -> Result<Vec<f64>> {
        self.check_positions(positions)?;
        let mut out = vec![0.0; positions.len()];
        if let Some(flow) = &self.flow {
            let mut fiber = Beads::default();
            self.mobility
                .set_positions("positions", positions, &self.fiber_radii, &mut fiber)?;
            self.obstacle
                .velocities_from_obstacle(&fiber, &self.lambda_inf, &mut out);
            self.add_faxen_velocity(flow, positions, &mut out);
        }
        Ok(out)
    }

    /// The exact Jacobian blocks of [`Self::flow_velocity`] (SPEC §11.1), one 3×3 block per
    /// fiber bead, `B_i = ∇ũ(r_i) + Σ_o ∂_{r_i}[M(r_i, r_o; a_i, a_o) λ∞_o]` (`[α][β] =
    /// ∂U_α/∂r_β`; all RPY regimes); empty without a flow. Beads in parallel.
    pub fn flow_jacobian_blocks(&self, positions: &[f64]) -> Result<Vec<Matrix3<f64>>> {
        self.check_positions(positions)?;
        let Some(flow) = &self.flow else {
            return Ok(Vec::new());
        };
        let (opos, orad) = (self.obstacle.positions(), self.obstacle.radii());
        let lam = &self.lambda_inf;
        let block = |i: usize| {
            let p = &positions[3 * i..3 * i + 3];
            let ai = self.fiber_radii[i];
            let mut b = [[0.0; 3]; 3];
            for (o, &ao) in orad.iter().enumerate() {
                let d = self.mobility.separation(p, &opos[3 * o..3 * o + 3]);
                let l = [lam[3 * o], lam[3 * o + 1], lam[3 * o + 2]];
                self.mobility.add_derivative_applied(
                    p,
                    ai,
                    &opos[3 * o..3 * o + 3],
                    ao,
                    d,
                    l,
                    &mut b,
                );
            }
            flow.gradient(p) + Matrix3::from_fn(|a, c| b[a][c])
        };
        // Parallel only where the pair count pays for waking the pool.
        Ok(if self.n_fiber * orad.len() < FLOW_PARALLEL_PAIRS {
            (0..self.n_fiber).map(block).collect()
        } else {
            (0..self.n_fiber).into_par_iter().map(block).collect()
        })
    }

    /// Fluid velocity at point probes (flat `3M`; radius 0 in the RPY blocks, SPEC §11.1):
    /// `u(p) + Σ_o M(p, r_o; 0, a_o) λ∞_o` (`u` omitted for a given flow), and with `positions`
    /// (a fiber configuration, flat 3N_F) also the fiber's disturbance
    /// `Σ_F M(p, r_F; 0, a_F) F'_F − Σ_o M(p, r_o; 0, a_o) w_o` with `w = M_OO⁻¹ M_OF F'_F`
    /// (`−w = F'_O + λ_F`, the obstacle's reaction, SPEC §4.1). Probes in parallel.
    pub fn flow_at(&self, points: &[f64], positions: Option<&[f64]>) -> Result<Vec<f64>> {
        if !points.len().is_multiple_of(3) {
            return Err(FiberError::invalid(
                "points",
                format!("expected shape (M, 3), got {} coordinates", points.len()),
            ));
        }
        check_finite("points", points)?;
        let m = points.len() / 3;
        let mut probes = Beads::default();
        self.mobility
            .set_positions("points", points, &vec![0.0; m], &mut probes)?;
        let mut out = vec![0.0; points.len()];
        let mut obstacle_forces = self.lambda_inf.clone();
        if let Some(p) = positions {
            self.check_positions(p)?;
            let mut forces = Vec::new();
            self.total_force(p, &mut forces);
            let fiber = self
                .mobility
                .beads("positions", p, &self.fiber_radii, &forces)?;
            let (mut w, mut scratch) = (Vec::new(), Vec::new());
            self.obstacle
                .constraint_response(&fiber, &mut w, &mut scratch)?;
            for (f, w) in obstacle_forces.iter_mut().zip(&w) {
                *f -= w;
            }
            self.mobility.rect_matvec(&probes, &fiber, &mut out);
        }
        if self.obstacle.n() > 0 && (self.flow.is_some() || positions.is_some()) {
            let mut v = vec![0.0; points.len()];
            self.obstacle
                .velocities_from_obstacle(&probes, &obstacle_forces, &mut v);
            out.iter_mut().zip(&v).for_each(|(o, v)| *o += v);
        }
        if let Some(flow) = self.flow.as_ref().filter(|f| f.is_analytic()) {
            out.par_chunks_mut(3)
                .zip(points.par_chunks(3))
                .for_each(|(o, p)| {
                    let u = flow.velocity(p);
                    for c in 0..3 {
                        o[c] += u[c];
                    }
                });
        }
        Ok(out)
    }
}

/// `dst += Σ_a k_a src_a` over `d ≤ 3` columns of equal length (one pass over `dst`; a zero
/// coefficient adds nothing, as in a sparse product): the column update of `M_eff K`.
fn add_scaled_columns(dst: &mut [f64], src: &[&[f64]], k: &[f64]) {
    add_scaled_columns_on(simd::active(), dst, src, k);
}

/// [`add_scaled_columns`] with the kernels of `isa`.
fn add_scaled_columns_on(isa: Isa, dst: &mut [f64], src: &[&[f64]], k: &[f64]) {
    simd::assert_supported(isa);
    match isa {
        // SAFETY: the CPU supports the enabled features (`isa` is supported).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 | Isa::Avx512 => unsafe { scaled_columns_avx2(dst, src, k) },
        _ => scaled_columns(dst, src, k),
    }
}

multiversion! {
    /// Body of [`add_scaled_columns`].
    fn scaled_columns / scaled_columns_avx2(dst: &mut [f64], src: &[&[f64]], k: &[f64]) -> () {
        let m = dst.len();
        match (src, k) {
            ([s0, s1], [k0, k1]) => {
                let (s0, s1) = (&s0[..m], &s1[..m]);
                for i in 0..m {
                    dst[i] += s0[i] * k0 + s1[i] * k1;
                }
            }
            ([s0, s1, s2], [k0, k1, k2]) => {
                let (s0, s1, s2) = (&s0[..m], &s1[..m], &s2[..m]);
                for i in 0..m {
                    dst[i] += s0[i] * k0 + s1[i] * k1 + s2[i] * k2;
                }
            }
            _ => {
                for (s, &c) in src.iter().zip(k) {
                    for (v, &x) in dst.iter_mut().zip(s.iter()) {
                        *v += x * c;
                    }
                }
            }
        }
    }
}

/// `λ∞ = −M_OO⁻¹ ũ(R_O)` of a flow past the obstacle (obstacle beads with their own radius in
/// the Faxén term; the given velocities for a given flow), after checking that the flow fits
/// the obstacle and, for a planar system, that it is mirror-symmetric about `z = 0`.
fn flow_multipliers(
    flow: &FlowField,
    obstacle: &ObstacleConstraint,
    planar: bool,
) -> Result<Vec<f64>> {
    if planar && !flow.mirror_symmetric() {
        return Err(FiberError::invalid(
            "flow",
            "a planar system needs a flow mirror-symmetric about z = 0 (u_z = 0 in the plane \
             z = 0, G_xz = G_zx = G_yz = G_zy = 0, a Poiseuille direction and across in the xy \
             plane; the core cannot check a given flow); use planar = false or a symmetric flow",
        ));
    }
    let (pos, rad) = (obstacle.positions(), obstacle.radii());
    let u: Vec<f64> = match flow {
        FlowField::Given { obstacle_velocity } => {
            if obstacle_velocity.len() != pos.len() {
                return Err(FiberError::invalid(
                    "flow.obstacle_velocity",
                    format!(
                        "expected shape ({}, 3), one velocity per obstacle bead, got {} rows",
                        rad.len(),
                        obstacle_velocity.len() / 3
                    ),
                ));
            }
            obstacle_velocity.clone()
        }
        _ => (0..rad.len())
            .flat_map(|o| flow.faxen_velocity(&pos[3 * o..3 * o + 3], rad[o]))
            .collect(),
    };
    obstacle.flow_multipliers(&u)
}

/// Checks the scalar parameters of a configuration (viscosity, contact law, reuse distance)
/// and that it has at least one fiber.
fn check_scalars(cfg: &SystemConfig) -> Result<()> {
    if cfg.fibers.is_empty() {
        return Err(FiberError::invalid(
            "fibers",
            "at least one fiber is required",
        ));
    }
    check_positive_scalar("viscosity", cfg.viscosity)?;
    let rep = cfg.contact.repulsion;
    if !(rep.strength.is_finite() && rep.strength >= 0.0) {
        return Err(FiberError::invalid(
            "repulsion_strength",
            format!("must be finite and >= 0, got {}", rep.strength),
        ));
    }
    if !(rep.cutoff_factor.is_finite() && rep.cutoff_factor > 1.0 && rep.cutoff_factor <= 3.0) {
        return Err(FiberError::invalid(
            "cutoff_factor",
            format!("must be in (1, 3], got {}", rep.cutoff_factor),
        ));
    }
    let reuse = cfg.mobility_reuse_distance;
    if !(reuse.is_finite() && reuse >= 0.0) {
        return Err(FiberError::invalid(
            "mobility_reuse_distance",
            format!("must be finite and >= 0, got {reuse}"),
        ));
    }
    if cfg.contact.min_index_gap < 1 {
        return Err(FiberError::invalid("min_index_gap", "must be >= 1, got 0"));
    }
    let range = cfg.block_obstacle_range;
    if range.is_nan() || range <= 0.0 {
        return Err(FiberError::invalid(
            "block_obstacle_range",
            format!("must be > 0 (inf for the whole obstacle), got {range}"),
        ));
    }
    Ok(())
}

/// Per-bead tables of all fibers, concatenated: first bead of each fiber (and the total),
/// radii, external forces.
struct FiberTables {
    offsets: Vec<usize>,
    radii: Vec<f64>,
    bead_forces: Vec<f64>,
}

impl FiberTables {
    /// Validates each fiber (and the memory the state needs) and builds the tables.
    fn new(fibers: &[FiberSpec], planar: bool) -> Result<Self> {
        let total = fibers
            .iter()
            .try_fold(0usize, |acc, f| acc.checked_add(f.n_beads));
        let Some(total) = total.filter(|&t| t.checked_mul(1024).is_some()) else {
            return Err(FiberError::invalid(
                "fiber_n_beads",
                "too many fiber beads: the total overflows the address space",
            ));
        };
        // Per-bead buffers (positions, forces, velocities, SoA copies, Jacobian band): ~400 B.
        check_memory(
            &format!("the state of {total} fiber beads"),
            (total as u64) * 400,
        )?;
        let mut t = FiberTables {
            offsets: Vec::with_capacity(fibers.len() + 1),
            radii: Vec::new(),
            bead_forces: Vec::new(),
        };
        t.offsets.push(0);
        for (k, f) in fibers.iter().enumerate() {
            check_fiber(k, f, planar)?;
            t.radii
                .extend(std::iter::repeat_n(f.elasticity.radius, f.n_beads));
            for _ in 0..f.n_beads {
                t.bead_forces.extend_from_slice(&f.bead_force);
            }
            t.offsets.push(t.offsets[k] + f.n_beads);
        }
        Ok(t)
    }
}

/// Checks fiber `k`: at least 3 beads, positive radius and moduli, a finite force (with no z
/// component in a planar system).
fn check_fiber(k: usize, f: &FiberSpec, planar: bool) -> Result<()> {
    if f.n_beads < 3 {
        return Err(FiberError::invalid(
            format!("fibers[{k}].n_beads"),
            format!("must be >= 3, got {}", f.n_beads),
        ));
    }
    let e = &f.elasticity;
    check_positive_scalar(&format!("fibers[{k}].radius"), e.radius)?;
    check_positive_scalar(&format!("fibers[{k}].bending_modulus"), e.bending_modulus)?;
    check_positive_scalar(
        &format!("fibers[{k}].stretching_modulus"),
        e.stretching_modulus,
    )?;
    check_finite(&format!("fibers[{k}].bead_force"), &f.bead_force)?;
    if planar && f.bead_force[2] != 0.0 {
        return Err(FiberError::invalid(
            format!("fibers[{k}].bead_force"),
            "must have a zero z component in a planar system",
        ));
    }
    Ok(())
}

/// Checks a scene for a periodic cell (SPEC §12.3): no wall, a uniform flow at most, a cell at
/// least twice the largest contact cutoff thick, an obstacle that does not overlap its own
/// images (but for the directions it spans, as a post through the whole period does), and, for
/// a planar state, a lattice mirror-symmetric about `z = 0`.
fn check_periodic_scene(
    cfg: &SystemConfig,
    p: &PeriodicOptions,
    fiber_radii: &[f64],
) -> Result<()> {
    let cell = &p.cell;
    if cfg.wall.is_some() {
        return Err(FiberError::invalid(
            "cell",
            "a wall together with a periodic cell is not supported (a later step); give one or \
             the other",
        ));
    }
    match &cfg.flow {
        None | Some(FlowField::Uniform { .. }) => {}
        Some(f) => {
            return Err(FiberError::invalid(
                "flow",
                format!(
                    "a periodic cell takes a uniform flow only (the mean, superficial velocity \
                     through the array); a {} flow is not periodic (shear would need \
                     Lees–Edwards conditions)",
                    f.kind_name()
                ),
            ))
        }
    }
    let rep = &cfg.contact.repulsion;
    let a_f = fiber_radii.iter().cloned().fold(0.0, f64::max);
    let a_o = cfg.obstacle_radii.iter().cloned().fold(0.0, f64::max);
    let mut cutoff = rep.cutoff(a_f, a_f);
    if !cfg.obstacle_radii.is_empty() {
        cutoff = cutoff.max(rep.cutoff(a_f, a_o));
    }
    let h = cell.thicknesses();
    let h_min = h.iter().cloned().fold(f64::INFINITY, f64::min);
    if h_min < 2.0 * cutoff {
        let a = (0..3).find(|&a| h[a] == h_min).unwrap_or(0);
        return Err(FiberError::invalid(
            "cell",
            format!(
                "is {h_min:.6} thick across L_{} (thicknesses {:.6}, {:.6}, {:.6}); it must be at \
                 least twice the largest contact cutoff, 2 × {cutoff:.6} = {:.6}, so that a bead \
                 meets at most one image of another",
                a + 1,
                h[0],
                h[1],
                h[2],
                2.0 * cutoff
            ),
        ));
    }
    if cfg.planar && !cell.is_mirror_symmetric_z() {
        return Err(FiberError::invalid(
            "planar",
            "a planar system needs a cell mirror-symmetric about z = 0 (the lattice maps onto \
             itself under z → −z, e.g. L_1, L_2 in the xy plane and L_3 along z); use \
             planar = false",
        ));
    }
    check_obstacle_images(cell, &cfg.obstacle_positions, &cfg.obstacle_radii)
}

/// Refuses an obstacle that overlaps one of its own images (two beads closer than the sum of
/// their radii, one shifted by a lattice vector), except along `L_3` when the obstacle spans
/// it: where its beads, wrapped, leave no gap wider than a bead diameter across the period (a
/// post through the whole depth of the cell, SPEC §12.1, continues into its image by design).
/// Across `L_1` and `L_2` posts that touch their neighbours would close the array: refused.
fn check_obstacle_images(cell: &Cell, positions: &[f64], radii: &[f64]) -> Result<()> {
    let n = radii.len();
    if n == 0 {
        return Ok(());
    }
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    let inv = cell.inverse();
    let h = cell.thicknesses();
    let frac: Vec<[f64; 3]> = positions
        .chunks_exact(3)
        .map(|p| crate::cell::mat_vec(&inv, &[p[0], p[1], p[2]]))
        .collect();
    // Direction a is spanned when the largest gap between consecutive wrapped fractional
    // coordinates (the wrap-around gap included) is at most a bead diameter.
    let spans: [bool; 3] = [0, 1, 2].map(|a| {
        if a != 2 {
            return false;
        }
        let mut s: Vec<f64> = frac.iter().map(|f| f[a] - f[a].floor()).collect();
        s.sort_unstable_by(f64::total_cmp);
        let mut gap = s[0] + 1.0 - s[n - 1];
        for w in s.windows(2) {
            gap = gap.max(w[1] - w[0]);
        }
        gap * h[a] <= 2.0 * a_max * (1.0 + 1e-9)
    });
    let bins = PeriodicBins::new(cell, positions, 2.0 * a_max);
    for i in 0..n {
        let p = [positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]];
        let mut clash = None;
        bins.for_each_within(&p, |j, v| {
            let r = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if clash.is_some() || r >= (radii[i] + radii[j]) * (1.0 - 1e-9) {
                return;
            }
            let q = &positions[3 * j..3 * j + 3];
            let t = [p[0] - q[0] - v[0], p[1] - q[1] - v[1], p[2] - q[2] - v[2]];
            let img = crate::cell::mat_vec(&inv, &t).map(|x| x.round() as i64);
            if (0..3).any(|a| img[a] != 0 && !spans[a]) {
                clash = Some((j, img, r));
            }
        });
        if let Some((j, img, r)) = clash {
            return Err(FiberError::invalid(
                "cell",
                format!(
                    "the obstacle overlaps its own image: bead {i} and bead {j} shifted by the \
                     lattice vector {img:?} are {r:.6} apart, less than their radii's sum {:.6}; \
                     enlarge the cell or shrink the obstacle",
                    radii[i] + radii[j]
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that the obstacle is mirror-symmetric about `z = 0` in a cell: every bead has a bead
/// of its radius at the mirrored centre or at an image of it (to `1e-9` of its radius).
fn check_mirror_symmetric_cell(positions: &[f64], radii: &[f64], cell: &Cell) -> Result<()> {
    let a_max = radii.iter().cloned().fold(0.0, f64::max);
    if radii.is_empty() {
        return Ok(());
    }
    let bins = PeriodicBins::new(cell, positions, a_max);
    for i in 0..radii.len() {
        let m = [
            positions[3 * i],
            positions[3 * i + 1],
            -positions[3 * i + 2],
        ];
        let tol = 1e-9 * radii[i];
        let mut found = false;
        bins.for_each_within(&m, |j, v| {
            found |= v[0] * v[0] + v[1] * v[1] + v[2] * v[2] <= tol * tol
                && (radii[j] - radii[i]).abs() <= tol;
        });
        if !found {
            return Err(FiberError::invalid(
                "planar",
                format!(
                    "the obstacle is not mirror-symmetric about z = 0 in the cell (bead {i} at \
                     z = {} has no mirror image, nor has any image of it); use planar = false or \
                     a symmetric obstacle",
                    positions[3 * i + 2]
                ),
            ));
        }
    }
    Ok(())
}

/// The first obstacle bead with no mirror image about `z = 0` (a bead of the same radius at
/// the mirrored centre, both within `1e-9` of its radius), or `None` when the set is
/// mirror-symmetric (the condition of the exact planar reduction, SPEC §4.2).
fn mirror_asymmetric_bead(positions: &[f64], radii: &[f64], grid: &CellGrid) -> Option<usize> {
    (0..radii.len()).find(|&i| {
        let p = [
            positions[3 * i],
            positions[3 * i + 1],
            -positions[3 * i + 2],
        ];
        let tol = 1e-9 * radii[i];
        let mut found = false;
        grid.for_each_near(&p, |j| {
            let d2 = (0..3)
                .map(|c| (positions[3 * j + c] - p[c]).powi(2))
                .sum::<f64>();
            found |= d2 <= tol * tol && (radii[j] - radii[i]).abs() <= tol;
        });
        !found
    })
}

/// Whether the bead set (flat `3 N` positions, `N` radii > 0) is mirror-symmetric about
/// `z = 0`, so that a fiber in that plane stays in it and the planar state is exact.
pub fn is_mirror_symmetric(positions: &[f64], radii: &[f64]) -> bool {
    let cell = radii.iter().cloned().fold(0.0, f64::max);
    let grid = CellGrid::new(positions, if cell > 0.0 { cell } else { 1.0 });
    mirror_asymmetric_bead(positions, radii, &grid).is_none()
}

/// [`is_mirror_symmetric`] in free space; in a cell, every bead has a mirror image about
/// `z = 0` among the beads or their images, and the lattice itself is mirror-symmetric
/// ([`Cell::is_mirror_symmetric_z`]).
pub fn is_mirror_symmetric_in(positions: &[f64], radii: &[f64], cell: Option<&Cell>) -> bool {
    match cell {
        None => is_mirror_symmetric(positions, radii),
        Some(c) => {
            c.is_mirror_symmetric_z() && check_mirror_symmetric_cell(positions, radii, c).is_ok()
        }
    }
}

/// Checks that the obstacle bead set is mirror-symmetric about `z = 0` (needed for the exact
/// planar reduction).
fn check_mirror_symmetric(positions: &[f64], radii: &[f64], grid: &CellGrid) -> Result<()> {
    match mirror_asymmetric_bead(positions, radii, grid) {
        None => Ok(()),
        Some(i) => Err(FiberError::invalid(
            "planar",
            format!(
                "the obstacle is not mirror-symmetric about z = 0 (bead {i} at z = {} has no mirror image); \
                 use planar = false or a symmetric obstacle (odd n_rings centred on the fiber plane)",
                positions[3 * i + 2]
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::contact::Repulsion;

    /// The column update of every version this CPU runs equals the portable one bit for bit
    /// (no fused operations in either).
    #[test]
    fn scaled_columns_kernels_agree_with_the_portable_one() {
        let mut st = 17u64;
        for m in [1usize, 3, 8, 33, 200] {
            let cols: Vec<Vec<f64>> = (0..3)
                .map(|_| {
                    (0..m)
                        .map(|_| crate::simd::testing::lcg(&mut st) - 0.5)
                        .collect()
                })
                .collect();
            for d in 1..=3 {
                let src: Vec<&[f64]> = cols[..d].iter().map(|c| &c[..]).collect();
                let k = [0.3, -1.7, 2.5];
                let mut reference = vec![1.0; m];
                add_scaled_columns_on(Isa::Portable, &mut reference, &src, &k[..d]);
                for isa in Isa::available() {
                    let mut out = vec![1.0; m];
                    add_scaled_columns_on(isa, &mut out, &src, &k[..d]);
                    assert!(
                        out.iter()
                            .zip(&reference)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{isa} m={m} d={d}"
                    );
                }
            }
        }
    }

    /// Two fibers (radii 0.02 and 0.035, 7 and 5 beads) and 30 obstacle beads of radii in
    /// [0.02, 0.06] on a ring of radius 0.3, with repulsion pairs `fiber_obstacle`.
    fn ring_system(fiber_obstacle: bool) -> System {
        let fiber = |n_beads: usize, radius: f64| FiberSpec {
            n_beads,
            elasticity: FiberElasticity {
                radius,
                bending_modulus: 1.0,
                stretching_modulus: 100.0,
            },
            bead_force: [0.0, -1.0 / n_beads as f64, 0.0],
        };
        let n_o = 30;
        let mut obstacle_positions = Vec::new();
        let mut obstacle_radii = Vec::new();
        for k in 0..n_o {
            let phi = 2.0 * std::f64::consts::PI * k as f64 / n_o as f64;
            obstacle_positions.extend([0.3 * phi.cos(), 0.3 * phi.sin(), 0.0]);
            obstacle_radii.push(0.02 + 0.04 * ((k * 7) % 11) as f64 / 10.0);
        }
        System::new(SystemConfig {
            fibers: vec![fiber(7, 0.02), fiber(5, 0.035)],
            obstacle_positions,
            obstacle_radii,
            contact: ContactOptions {
                repulsion: Repulsion {
                    strength: 4.0,
                    cutoff_factor: 1.1,
                },
                fiber_obstacle,
                fiber_fiber: false,
                min_index_gap: 2,
            },
            ..SystemConfig::default()
        })
        .unwrap()
    }

    /// Bead `i` within `R_c = c (a_i + a_O)` of some obstacle bead, over all pairs.
    fn brute_force_contacts(sys: &System, positions: &[f64]) -> Vec<bool> {
        let (opos, orad) = (sys.obstacle.positions(), sys.obstacle.radii());
        (0..sys.n_fiber)
            .map(|i| {
                (0..orad.len()).any(|j| {
                    let r2: f64 = (0..3)
                        .map(|c| (positions[3 * i + c] - opos[3 * j + c]).powi(2))
                        .sum();
                    r2 < (1.1 * (sys.fiber_radii[i] + orad[j])).powi(2)
                })
            })
            .collect()
    }

    /// Random frames of 12 beads in a band around the obstacle ring (radius 0.3 ± 0.12): some
    /// beads touch, some do not.
    fn random_frames(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = SmallRng::seed_from_u64(seed);
        (0..12 * n)
            .flat_map(|_| {
                let phi = rng.random_range(0.0..2.0 * std::f64::consts::PI);
                let rho = 0.3 + rng.random_range(-0.12..0.12);
                [
                    rho * phi.cos(),
                    rho * phi.sin(),
                    rng.random_range(-0.08..0.08),
                ]
            })
            .collect()
    }

    #[test]
    fn obstacle_contacts_are_the_beads_within_the_cutoff_and_those_the_obstacle_pushes() {
        let sys = ring_system(true);
        let frames = random_frames(40, 3);
        let batch = sys.obstacle_contacts_frames(&frames).unwrap();
        let (mut touching, mut free) = (0, 0);
        for (k, p) in frames.chunks(36).enumerate() {
            let mask = sys.obstacle_contacts(p).unwrap();
            assert_eq!(mask, brute_force_contacts(&sys, p), "frame {k}");
            assert_eq!(
                &batch[12 * k..12 * k + 12],
                &mask[..],
                "frame {k} of the batch"
            );
            let push = sys.force_breakdown(p).unwrap().repulsion;
            for (i, &m) in mask.iter().enumerate() {
                assert_eq!(
                    m,
                    push[3 * i..3 * i + 3].iter().any(|&f| f != 0.0),
                    "bead {i}"
                );
            }
            touching += mask.iter().filter(|&&m| m).count();
            free += mask.iter().filter(|&&m| !m).count();
        }
        assert!(
            touching > 20 && free > 20,
            "{touching} touching, {free} free beads"
        );
        // Geometric: the same beads touch with fiber-obstacle repulsion switched off.
        let off = ring_system(false);
        assert_eq!(off.obstacle_contacts_frames(&frames).unwrap(), batch);
        assert!(off.obstacle_contacts_frames(&[]).unwrap().is_empty());
    }

    #[test]
    fn obstacle_contacts_reject_bad_positions() {
        let sys = ring_system(true);
        let mut frames = random_frames(2, 4);
        let e = sys.obstacle_contacts(&frames).unwrap_err().to_string();
        assert!(e.contains("positions") && e.contains("(12, 3)"), "{e}");
        let e = sys.obstacle_contacts_frames(&frames[..35]).unwrap_err();
        assert!(e.to_string().contains("whole number of frames"), "{e}");
        frames[40] = f64::NAN;
        let e = sys.obstacle_contacts_frames(&frames).unwrap_err();
        assert!(e.to_string().contains("positions"), "{e}");
    }
}
