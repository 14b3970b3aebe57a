//! Zero-velocity constraint of the obstacle beads (SPEC §4).
//!
//! The obstacle beads never move, so Lagrange multipliers `λ` on them are fixed by
//! `0 = M_OF F_F + M_OO (F_O + λ)`. Eliminating `λ` leaves the effective fiber mobility
//! (a Schur complement, symmetric positive definite)
//!
//! `U_F = (M_FF − M_FO M_OO⁻¹ M_OF) F_F ≡ M_eff F_F`,  `U_O = 0`,
//!
//! whatever forces act on the obstacle beads. `M_OO = L Lᵀ` is factorized once (faer Cholesky);
//! per call the product is applied matrix-free (`M_FF F − M_FO (M_OO⁻¹ (M_OF F))`), and the dense
//! `M_eff = M_FF − YᵀY` with `Y = L⁻¹ M_OF` is formed only for the Jacobian.
//!
//! A planar system on a single slice at `z = 0` in free space uses the exact in-plane reduction
//! ([`crate::coplanar`], [`ObstacleConstraint::enable_planar`]): the `xy` block of `M_OO`
//! (`2N_O` unknowns) and two-component products.
//!
//! Obstacles too large for a dense factorization (SPEC §11.3, [`ObstacleOptions`]) are solved
//! by block-preconditioned conjugate gradients ([`crate::iterative`]) with the matrix-free
//! product, and the fiber-induced response may come from the central rings only (a dense
//! near field), while the flow response `λ∞` always comes from the whole obstacle.

use faer::linalg::matmul::triangular::BlockStructure;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, Mat};
use std::ops::Range;
use std::sync::Mutex;

use crate::coplanar::{self, PlanarWork, PlaneBeads};
use crate::dense::DenseFactor;
pub use crate::dense::{dense_solver_bytes, INVERSE_MAX_DIM};
use crate::error::{check_memory, FiberError, Result};
use crate::iterative::{
    block_partition, conjugate_gradient, BlockJacobi, CgSettings, PRECONDITIONER_BLOCK_BEADS,
};
use crate::linalg::{factor_par, fixed_par};
use crate::mobility::{Beads, Mobility};
use crate::rpy::check_beads;

/// Central rings of the Jacobian's near-field `M_eff` in the iterative mode with
/// [`ConstraintRings::All`] (the Jacobian only steers Newton's iteration, SPEC §4.4).
///
/// Why the velocities themselves have no near-field default (SPEC §11.3, issue 12): the error
/// of a `K`-ring near field against the full dense solve (max over beads of
/// `|U_near − U_dense|/V⊥`) on Set I obstacles of 31 and 63 rings, quiescent and in a uniform
/// flow of `1 V⊥` along `−y` (`benches/bench_deep.py --rings-table`):
///
/// | Set I, flow | config. | K = 1 | 5 | 15 | 21 | 29 | 31 | 41 | 51 | 57 | 61 | all |
/// |---|---|---|---|---|---|---|---|---|---|---|---|---|
/// | 31 rings, quiescent or flow | release | 5.0e-3 | 3.9e-3 | 2.2e-3 | 1.3e-3 | 2.5e-4 | — | | | | | 0 |
/// | 31 rings, quiescent or flow | near (max) | 2.5e-1 | 1.2e-1 | 3.9e-2 | 1.9e-2 | 2.9e-3 | — | | | | | 7e-12 |
/// | 63 rings, quiescent or flow | release | 8.6e-3 | 7.6e-3 | 5.8e-3 | 4.9e-3 | 3.9e-3 | 3.6e-3 | 2.4e-3 | 1.3e-3 | 6.3e-4 | 2.1e-4 | 0 |
/// | 63 rings, quiescent or flow | near (max) | 2.6e-1 | 1.3e-1 | 5.8e-2 | 4.0e-2 | 2.5e-2 | 2.3e-2 | 1.3e-2 | 5.7e-3 | 2.6e-3 | 8.2e-4 | 0 |
///
/// ("near": the straight release fiber moved to surface gaps of 2a and a/2 above the obstacle,
/// centred and at the release offset; the flow rows equal the quiescent ones to 1e-11, since
/// `λ∞` is exact in both modes.) The error is an end effect of the truncated near field
/// (dropping only the two outermost rings costs 3e-3 at 31 rings, 8e-4 at 63), not the `1/r`
/// decay: no `K` short of the whole obstacle meets `1e-3 V⊥` at 31 rings, and at 63 rings the
/// smallest is 61 (of the odd K tried): the issue's rule for a default K ("the smallest with
/// error below 1e-3 V⊥ at 31 and 63 rings") gives the whole obstacle at both depths. So the
/// default ([`ConstraintRings::Auto`]) is exact, [`ConstraintRings::All`], with either solver,
/// and the near field is an approximation the caller asks for by its `K` (its error unmeasured
/// beyond 63 rings, where no dense reference fits).
///
/// The Jacobian needs no accuracy (SPEC §4.4): in the iterative mode its `M_eff` uses the
/// central `K` rings when they are given, else [`JACOBIAN_RINGS`].
pub const JACOBIAN_RINGS: usize = 15;

/// Which solver holds the obstacle still (SPEC §4.2, §11.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObstacleSolver {
    /// [`Self::Dense`] when its factorization ([`dense_solver_bytes`]) fits in
    /// [`ObstacleOptions::dense_memory_limit`], else [`Self::Iterative`].
    Auto,
    /// Dense Cholesky factorization of the whole `M_OO` (memory `72 N_O²` bytes, twice that up
    /// to [`INVERSE_MAX_DIM`] unknowns where `M_OO⁻¹` is formed too; [`dense_solver_bytes`]).
    Dense,
    /// Block-preconditioned conjugate gradients with the matrix-free product (memory `O(N_O)`
    /// plus the preconditioner blocks, [`crate::iterative`]).
    Iterative,
}

/// Which obstacle beads give the fiber-induced response `λ_F` (SPEC §11.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConstraintRings {
    /// [`Self::All`] with either solver (exact; see [`JACOBIAN_RINGS`] for why no near field
    /// is the default).
    Auto,
    /// The whole obstacle (exact): the dense factor, or CG at every right-hand side
    /// warm-started from the previous solution.
    All,
    /// The `K` rings of each obstacle whose centroids are nearest to the plane `z = 0` (the
    /// fiber's release plane; ties go to the lower ring index), all obstacles' central rings
    /// in one dense Cholesky factor (so neighbouring obstacles of a lattice couple). An
    /// approximation: the far rings' response to the fiber is dropped, the flow response `λ∞`
    /// still comes from the whole obstacle.
    Central(usize),
}

/// How the obstacle constraint is solved ([`ObstacleConstraint::with_options`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ObstacleOptions {
    /// The solver; see [`ObstacleSolver`].
    pub solver: ObstacleSolver,
    /// The beads of the fiber-induced response; see [`ConstraintRings`].
    pub constraint_rings: ConstraintRings,
    /// Beads per ring, rings consecutive in bead order, summing to `N_O`; empty = one ring
    /// holding every bead.
    pub rings: Vec<usize>,
    /// Obstacle index of each ring (same length as `rings`); empty = every ring of obstacle 0.
    pub ring_obstacle: Vec<usize>,
    /// Memory budget (bytes) of the obstacle solver's dense parts: the whole factorization for
    /// [`ObstacleSolver::Dense`] (and what [`ObstacleSolver::Auto`] compares it with), the
    /// preconditioner blocks and the near-field factor for [`ObstacleSolver::Iterative`].
    pub dense_memory_limit: u64,
    /// Relative residual `‖b − M_OO x‖/‖b‖` of the conjugate-gradient solves. The rule: the
    /// relative error of `λ` is at most `κ(M_OO)` times this, and it must stay below the
    /// integrator's relative tolerance (1e-6…1e-8) with a margin; `κ` of Set I obstacles is
    /// 65–170 at 3–9 rings (`tests/deep.rs`) and grows slowly with depth, so the default
    /// 1e-11 keeps `λ` (and the fiber velocities) within 1e-8 relative for `κ ≤ 10³`.
    pub tolerance: f64,
    /// Most conjugate-gradient iterations per solve before
    /// [`FiberError::SolverNotConverged`].
    pub max_iterations: usize,
}

impl Default for ObstacleOptions {
    /// Auto solver and rings, one ring holding every bead of obstacle 0, a 4 GiB dense budget
    /// (a 13,000-bead dense factorization; the experiment's 28,000-bead obstacle needs 58 GB),
    /// CG to a relative residual of 1e-11 in at most 2,000 iterations.
    fn default() -> Self {
        ObstacleOptions {
            solver: ObstacleSolver::Auto,
            constraint_rings: ConstraintRings::Auto,
            rings: Vec::new(),
            ring_obstacle: Vec::new(),
            dense_memory_limit: 4 << 30,
            tolerance: 1e-11,
            max_iterations: 2000,
        }
    }
}

/// Counters of the conjugate-gradient solves of one constraint.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolverStats {
    /// Solves so far.
    pub solves: u64,
    /// Iterations over all solves.
    pub iterations: u64,
    /// Iterations of the last solve.
    pub last_iterations: usize,
    /// Relative residual of the last solve.
    pub last_residual: f64,
}

/// The resolved mode of a constraint ([`ObstacleConstraint::mode`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleMode {
    /// [`ObstacleSolver::Dense`] or [`ObstacleSolver::Iterative`].
    pub solver: ObstacleSolver,
    /// [`ConstraintRings::All`] or [`ConstraintRings::Central`]`(K)`.
    pub constraint_rings: ConstraintRings,
    /// Obstacle beads of the fiber-induced response `λ_F`.
    pub n_near: usize,
    /// Obstacle beads of the Jacobian's `M_eff`.
    pub n_jacobian: usize,
    /// Preconditioner blocks (0 with the dense solver).
    pub preconditioner_blocks: usize,
    /// Conjugate-gradient counters.
    pub stats: SolverStats,
}

/// The exact in-plane reduction of a single slice (module [`crate::coplanar`]): the obstacle
/// beads in the plane and the factor of the `xy` block of `M_OO` (`2N_O` unknowns).
#[derive(Debug)]
struct PlanarObstacle {
    beads: PlaneBeads,
    factor: DenseFactor,
}

/// The dense near field: a subset of the obstacle beads and the factor of their `M_OO` block.
#[derive(Debug)]
struct NearField {
    /// Obstacle bead indices, ascending.
    indices: Vec<usize>,
    positions: Vec<f64>,
    radii: Vec<f64>,
    beads: Beads,
    factor: DenseFactor,
}

/// The conjugate-gradient parts of the iterative solver.
#[derive(Debug)]
struct IterativeSolver {
    precond: BlockJacobi,
    settings: CgSettings,
    /// The last fiber-induced solution (`w = M_OO⁻¹ M_OF F_F`), the next warm start.
    warm: Mutex<Vec<f64>>,
}

/// How `λ_F` is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FiberResponse {
    /// The whole obstacle's dense factor.
    Dense,
    /// CG on the whole obstacle at every call (warm-started).
    Iterative,
    /// The near-field factor.
    Near,
}

/// The fixed obstacle: bead positions and radii, and the solver of `M_OO x = b`.
#[derive(Debug)]
pub struct ObstacleConstraint {
    positions: Vec<f64>,
    radii: Vec<f64>,
    mobility: Mobility,
    /// The obstacle beads prepared for products (forces set per call on a copy).
    beads: Beads,
    /// The whole obstacle's dense factor (dense solver only).
    dense: Option<DenseFactor>,
    /// Conjugate gradients (iterative solver only).
    iterative: Option<IterativeSolver>,
    /// The central rings' factor (near-field `λ_F`, and the Jacobian in iterative mode).
    near: Option<NearField>,
    response: FiberResponse,
    constraint_rings: ConstraintRings,
    stats: Mutex<SolverStats>,
    /// The in-plane reduction, when a planar system turned it on ([`Self::enable_planar`]).
    planar: Option<PlanarObstacle>,
}

/// Bead ranges of the rings of `options` over `n` beads, and each ring's obstacle, validated.
fn resolve_rings(n: usize, options: &ObstacleOptions) -> Result<(Vec<Range<usize>>, Vec<usize>)> {
    let sizes = if options.rings.is_empty() {
        if n == 0 {
            Vec::new()
        } else {
            vec![n]
        }
    } else {
        options.rings.clone()
    };
    if let Some(k) = sizes.iter().position(|&s| s == 0) {
        return Err(FiberError::invalid(
            "obstacle_rings",
            format!("every ring needs >= 1 bead, got 0 at entry {k}"),
        ));
    }
    let total: usize = sizes.iter().sum();
    if total != n {
        return Err(FiberError::invalid(
            "obstacle_rings",
            format!(
                "beads per ring must sum to the number of obstacle beads N_O = {n}, got {total} \
                 over {} rings",
                sizes.len()
            ),
        ));
    }
    let owner = if options.ring_obstacle.is_empty() {
        vec![0; sizes.len()]
    } else {
        options.ring_obstacle.clone()
    };
    if owner.len() != sizes.len() {
        return Err(FiberError::invalid(
            "obstacle_ring_obstacle",
            format!(
                "needs one obstacle index per ring ({} rings), got {} entries",
                sizes.len(),
                owner.len()
            ),
        ));
    }
    let mut ranges = Vec::with_capacity(sizes.len());
    let mut s = 0;
    for len in sizes {
        ranges.push(s..s + len);
        s += len;
    }
    Ok((ranges, owner))
}

/// The beads of the `k` rings of each obstacle whose centroids are nearest to `z = 0` (ties:
/// lower ring index first), ascending.
fn central_beads(
    positions: &[f64],
    rings: &[Range<usize>],
    owner: &[usize],
    k: usize,
) -> Vec<usize> {
    let mut obstacles: Vec<usize> = owner.to_vec();
    obstacles.sort_unstable();
    obstacles.dedup();
    let mut chosen = Vec::new();
    for o in obstacles {
        let mut mine: Vec<(f64, usize)> = (0..rings.len())
            .filter(|&r| owner[r] == o)
            .map(|r| {
                let z: f64 = rings[r].clone().map(|i| positions[3 * i + 2]).sum::<f64>()
                    / rings[r].len() as f64;
                (z.abs(), r)
            })
            .collect();
        mine.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        chosen.extend(mine.iter().take(k).map(|&(_, r)| r));
    }
    chosen.sort_unstable();
    chosen.into_iter().flat_map(|r| rings[r].clone()).collect()
}

/// Refuses `needed` bytes of `what` above the budget `limit` (naming both) or above the
/// available memory.
fn check_budget(what: &str, needed: u64, limit: u64) -> Result<()> {
    const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
    if needed > limit {
        return Err(FiberError::TooLarge {
            what: format!(
                "{what} (over dense_memory_limit = {:.2} GiB: raise it, or choose another \
                 obstacle_solver or fewer constraint_rings)",
                limit as f64 / GIB
            ),
            needed_bytes: needed,
            needed_gib: needed as f64 / GIB,
            available_bytes: limit,
            available_gib: limit as f64 / GIB,
        });
    }
    check_memory(what, needed)
}

impl ObstacleConstraint {
    /// [`Self::with_options`] with [`ObstacleOptions::default`].
    pub fn new(positions: &[f64], radii: &[f64], mobility: Mobility) -> Result<Self> {
        Self::with_options(positions, radii, mobility, &ObstacleOptions::default())
    }

    /// Prepares the constraint of the obstacle beads at `positions` (flat 3N_O) with `radii`
    /// in `mobility` (free space or above a wall) with the solver and near field of `options`.
    /// Refuses bad options (naming them), beads on or below the wall, a mobility that is not
    /// positive definite, and, before allocating, dense parts that exceed
    /// `options.dense_memory_limit` or the available memory (with the numbers).
    pub fn with_options(
        positions: &[f64],
        radii: &[f64],
        mobility: Mobility,
        options: &ObstacleOptions,
    ) -> Result<Self> {
        check_beads("obstacle_positions", positions, "obstacle_radii", radii)?;
        if !(options.tolerance.is_finite() && options.tolerance > 0.0 && options.tolerance < 1.0) {
            return Err(FiberError::invalid(
                "solver_tolerance",
                format!("must be in (0, 1), got {}", options.tolerance),
            ));
        }
        if options.max_iterations < 1 {
            return Err(FiberError::invalid(
                "solver_max_iterations",
                "must be >= 1, got 0",
            ));
        }
        if options.dense_memory_limit == 0 {
            return Err(FiberError::invalid(
                "dense_memory_limit",
                "must be > 0 bytes, got 0",
            ));
        }
        if options.constraint_rings == ConstraintRings::Central(0) {
            return Err(FiberError::invalid(
                "constraint_rings",
                "must be \"auto\", \"all\" or an integer K >= 1, got 0",
            ));
        }
        let (rings, owner) = resolve_rings(radii.len(), options)?;
        let mut beads = Beads::default();
        mobility.set_positions("obstacle_positions", positions, radii, &mut beads)?;
        mobility.hold(&mut beads);
        let n = radii.len();
        let limit = options.dense_memory_limit;
        let solver = match options.solver {
            ObstacleSolver::Auto if dense_solver_bytes(n) <= limit => ObstacleSolver::Dense,
            ObstacleSolver::Auto => ObstacleSolver::Iterative,
            s => s,
        };
        let constraint_rings = match (options.constraint_rings, solver) {
            (ConstraintRings::Auto, _) => ConstraintRings::All,
            (r, _) => r,
        };
        let dense_mode = solver == ObstacleSolver::Dense;
        let near_k = match constraint_rings {
            ConstraintRings::Central(k) => Some(k),
            _ if dense_mode => None,
            _ => Some(JACOBIAN_RINGS),
        };
        let near_indices = near_k
            .map(|k| central_beads(positions, &rings, &owner, k))
            .filter(|idx| !(dense_mode && idx.len() == n));
        let near_bytes = near_indices
            .as_ref()
            .map_or(0, |idx| DenseFactor::bytes(idx.len()));
        let blocks = if dense_mode {
            Vec::new()
        } else {
            block_partition(&rings, &owner, PRECONDITIONER_BLOCK_BEADS)
        };
        if dense_mode {
            check_budget(
                &format!(
                    "the dense obstacle solver of {n} beads ({0}×{0} doubles{1})",
                    3 * n,
                    if near_bytes > 0 {
                        ", and the near-field factor"
                    } else {
                        ""
                    }
                ),
                dense_solver_bytes(n) + near_bytes,
                limit,
            )?;
        } else {
            check_budget(
                &format!(
                    "the iterative obstacle solver of {n} beads: {} preconditioner blocks and \
                     the near-field factor of {} beads (give obstacle_rings so that blocks and \
                     the near field are rings, or lower constraint_rings)",
                    blocks.len(),
                    near_indices.as_ref().map_or(0, Vec::len)
                ),
                BlockJacobi::bytes(blocks.iter().map(|b| b.len())) + near_bytes,
                limit,
            )?;
        }
        let par = fixed_par();
        let dense = if dense_mode {
            Some(DenseFactor::new(&mobility, positions, radii, par)?)
        } else {
            None
        };
        let iterative = if dense_mode {
            None
        } else {
            Some(IterativeSolver {
                precond: BlockJacobi::new(&mobility, positions, radii, &blocks)?,
                settings: CgSettings {
                    tolerance: options.tolerance,
                    max_iterations: options.max_iterations,
                },
                warm: Mutex::new(vec![0.0; 3 * n]),
            })
        };
        let near = match near_indices {
            None => None,
            Some(indices) => {
                let npos: Vec<f64> = indices
                    .iter()
                    .flat_map(|&i| positions[3 * i..3 * i + 3].iter().copied())
                    .collect();
                let nrad: Vec<f64> = indices.iter().map(|&i| radii[i]).collect();
                let mut nb = Beads::default();
                mobility.set_positions("obstacle_positions", &npos, &nrad, &mut nb)?;
                mobility.hold(&mut nb);
                let factor = DenseFactor::new(&mobility, &npos, &nrad, par)?;
                Some(NearField {
                    indices,
                    positions: npos,
                    radii: nrad,
                    beads: nb,
                    factor,
                })
            }
        };
        let response = match constraint_rings {
            ConstraintRings::Central(_) if near.is_some() => FiberResponse::Near,
            _ if dense_mode => FiberResponse::Dense,
            _ => FiberResponse::Iterative,
        };
        Ok(ObstacleConstraint {
            positions: positions.to_vec(),
            radii: radii.to_vec(),
            mobility,
            beads,
            dense,
            iterative,
            near,
            response,
            constraint_rings,
            stats: Mutex::new(SolverStats::default()),
            planar: None,
        })
    }

    /// Turns on the exact in-plane reduction (module [`crate::coplanar`]) where it applies: the
    /// dense solver over the whole obstacle, free space (no wall), every obstacle bead at
    /// `z = 0`. A planar system calls it; the products then use it for fiber beads at `z = 0`
    /// (the state of a planar system). Returns whether it is on. Fails only when the `xy`
    /// factor does not fit in memory.
    pub fn enable_planar(&mut self) -> Result<bool> {
        let coplanar = self.positions.chunks_exact(3).all(|p| p[2] == 0.0);
        if self.response != FiberResponse::Dense
            || self.dense.is_none()
            || self.mobility.wall().is_some()
            || self.mobility.cell().is_some()
            || !coplanar
            || self.n() == 0
        {
            return Ok(false);
        }
        let n = self.n();
        check_memory(
            "the in-plane obstacle factor",
            DenseFactor::bytes_components(n, 2),
        )?;
        let factor = DenseFactor::with_components(
            &self.mobility,
            &self.positions,
            &self.radii,
            2,
            fixed_par(),
        )?;
        self.planar = Some(PlanarObstacle {
            beads: PlaneBeads::new(&self.positions, &self.radii),
            factor,
        });
        Ok(true)
    }

    /// Whether the in-plane reduction is on ([`Self::enable_planar`]).
    pub fn planar_enabled(&self) -> bool {
        self.planar.is_some()
    }

    /// Whether the in-plane reduction applies to fiber beads at `fiber_positions` (flat 3N_F):
    /// it is on and every fiber bead is at `z = 0`.
    pub fn planar_applies(&self, fiber_positions: &[f64]) -> bool {
        self.planar.is_some() && fiber_positions.chunks_exact(3).all(|p| p[2] == 0.0)
    }

    /// [`Self::subtract_correction`] by the in-plane reduction (the caller checked
    /// [`Self::planar_applies`]): `u_F,xy −= M_FO,xy (M_OO,xy⁻¹ M_OF,xy F_F,xy − λ∞,xy)` for
    /// the fiber beads in `work.fiber` ([`PlaneBeads::set`]) with `forces` (flat 3N_F);
    /// `u_fiber` flat 3N_F, its `z` components untouched. Exact: between beads in one plane
    /// the `z` components decouple.
    pub fn subtract_correction_planar(
        &self,
        forces: &[f64],
        u_fiber: &mut [f64],
        work: &mut PlanarWork,
        lambda_inf: Option<&[f64]>,
    ) {
        let Some(p) = &self.planar else {
            return;
        };
        coplanar::forward(&p.beads, forces, self.mobility.viscosity(), work);
        work.interleave();
        let mut b = std::mem::take(&mut work.interleaved);
        p.factor.solve_with(&mut b, &mut work.scratch);
        work.interleaved = b;
        work.deinterleave();
        if let Some(l) = lambda_inf {
            coplanar::subtract_multipliers(work, l);
        }
        coplanar::backward(&p.beads, work, u_fiber);
    }

    /// Number of obstacle beads.
    pub fn n(&self) -> usize {
        self.radii.len()
    }

    /// Obstacle bead positions (flat).
    pub fn positions(&self) -> &[f64] {
        &self.positions
    }

    /// Obstacle bead radii.
    pub fn radii(&self) -> &[f64] {
        &self.radii
    }

    /// The mobility (free space or above a wall) the constraint was built with.
    pub fn mobility(&self) -> &Mobility {
        &self.mobility
    }

    /// The resolved solver, near field and CG counters.
    pub fn mode(&self) -> ObstacleMode {
        let near = self.near.as_ref().map_or(self.n(), |f| f.indices.len());
        ObstacleMode {
            solver: if self.dense.is_some() {
                ObstacleSolver::Dense
            } else {
                ObstacleSolver::Iterative
            },
            constraint_rings: self.constraint_rings,
            n_near: if self.response == FiberResponse::Near {
                near
            } else {
                self.n()
            },
            n_jacobian: near,
            preconditioner_blocks: self
                .iterative
                .as_ref()
                .map_or(0, |it| it.precond.n_blocks()),
            stats: *self.stats.lock().unwrap_or_else(|e| e.into_inner()),
        }
    }

    /// Runs CG on the whole obstacle (`x`: initial guess in, solution out) and records it.
    fn cg(&self, what: &str, b: &[f64], x: &mut [f64]) -> Result<()> {
        let Some(it) = &self.iterative else {
            return Err(FiberError::invalid(
                "obstacle_solver",
                "internal: conjugate gradients without an iterative solver",
            ));
        };
        let mut beads = self.beads.clone();
        let out = conjugate_gradient(
            what,
            &self.mobility,
            &mut beads,
            &it.precond,
            b,
            x,
            it.settings,
        )?;
        let mut s = self.stats.lock().unwrap_or_else(|e| e.into_inner());
        s.solves += 1;
        s.iterations += out.iterations as u64;
        s.last_iterations = out.iterations;
        s.last_residual = out.residual;
        Ok(())
    }

    /// `M_OO⁻¹ b` over the whole obstacle with the chosen solver (dense factor, or CG from
    /// zero to the tolerance).
    pub fn solve(&self, b: &[f64]) -> Result<Vec<f64>> {
        if b.len() != 3 * self.n() {
            return Err(FiberError::invalid(
                "b",
                format!("expected length 3 N_O = {}, got {}", 3 * self.n(), b.len()),
            ));
        }
        let mut x = b.to_vec();
        match &self.dense {
            Some(f) => f.solve_in_place(&mut x),
            None => {
                x.iter_mut().for_each(|v| *v = 0.0);
                self.cg("the obstacle solve M_OO x = b", b, &mut x)?;
            }
        }
        Ok(x)
    }

    /// Subtracts the obstacle correction from fiber velocities:
    /// `u_F −= M_FO M_OO⁻¹ M_OF F_F`. `fiber` holds fiber positions and forces; `work` is
    /// scratch (reused), `obstacle_work` a second SoA (reused) for the multipliers. With
    /// `lambda_inf` (the multipliers of an ambient flow, SPEC §11.1, flat 3N_O) the same
    /// product also adds `M_FO λ∞`: `u_F −= M_FO (M_OO⁻¹ M_OF F_F − λ∞)`. In the near-field
    /// mode `M_OO⁻¹ M_OF` is over the central rings only (SPEC §11.3) and `λ∞` over the whole
    /// obstacle. Fails when a conjugate-gradient solve does not converge.
    pub fn subtract_correction(
        &self,
        fiber: &Beads,
        u_fiber: &mut [f64],
        work: &mut Vec<f64>,
        obstacle_work: &mut Beads,
        fiber_work: &mut Vec<f64>,
        lambda_inf: Option<&[f64]>,
    ) -> Result<()> {
        let no = self.n();
        if no == 0 || fiber.n() == 0 {
            return Ok(());
        }
        let near = self
            .near
            .as_ref()
            .filter(|_| self.response == FiberResponse::Near);
        let template = match (near, lambda_inf) {
            (Some(f), None) => &f.beads,
            _ => &self.beads,
        };
        match near {
            Some(f) => {
                self.near_response(f, fiber, fiber_work)?;
                match lambda_inf {
                    None => std::mem::swap(work, fiber_work),
                    Some(l) => {
                        work.clear();
                        work.extend(l.iter().map(|v| -v));
                        for (k, &i) in f.indices.iter().enumerate() {
                            for c in 0..3 {
                                work[3 * i + c] += fiber_work[3 * k + c];
                            }
                        }
                    }
                }
            }
            None => {
                self.constraint_response(fiber, work, fiber_work)?;
                if let Some(l) = lambda_inf {
                    for (w, l) in work.iter_mut().zip(l) {
                        *w -= l;
                    }
                }
            }
        }
        // The near field is an ascending subset of the obstacle: equal sizes mean equal sets.
        if obstacle_work.n() != template.n() {
            *obstacle_work = template.clone();
        }
        self.mobility.set_forces(obstacle_work, work);
        fiber_work.resize(3 * fiber.n(), 0.0);
        // u_F −= M_FO w (the fiber set is only read for its positions and radii here).
        self.mobility.rect_matvec(fiber, obstacle_work, fiber_work);
        for (u, c) in u_fiber.iter_mut().zip(fiber_work.iter()) {
            *u -= c;
        }
        Ok(())
    }

    /// `w_near = M_nn⁻¹ M_nF F_F` over the near-field beads, into `out` (length 3 n_near).
    fn near_response(&self, f: &NearField, fiber: &Beads, out: &mut Vec<f64>) -> Result<()> {
        out.clear();
        out.resize(3 * f.indices.len(), 0.0);
        self.mobility.rect_matvec(&f.beads, fiber, out);
        let mut scratch = Vec::new();
        f.factor.solve_with(out, &mut scratch);
        Ok(())
    }

    /// `w = M_OO⁻¹ M_OF F_F` into `work` (length 3N_O), for fiber positions and forces in `fiber`:
    /// minus the total force `F'_O + λ_F` the obstacle beads exert on the fluid to stay still
    /// (SPEC §4.1). In the near-field mode, over the central rings (zero on the others). With
    /// the iterative solver and all rings, CG warm-started from the previous call's solution.
    /// `scratch` is reused.
    pub fn constraint_response(
        &self,
        fiber: &Beads,
        work: &mut Vec<f64>,
        scratch: &mut Vec<f64>,
    ) -> Result<()> {
        work.clear();
        work.resize(3 * self.n(), 0.0);
        if self.n() == 0 || fiber.n() == 0 {
            return Ok(());
        }
        match (self.response, &self.near, &self.dense) {
            (FiberResponse::Near, Some(f), _) => {
                self.near_response(f, fiber, scratch)?;
                for (k, &i) in f.indices.iter().enumerate() {
                    work[3 * i..3 * i + 3].copy_from_slice(&scratch[3 * k..3 * k + 3]);
                }
            }
            (FiberResponse::Dense, _, Some(d)) => {
                // v_O = M_OF F_F, then w = M_OO⁻¹ v_O.
                self.mobility.rect_matvec(&self.beads, fiber, work);
                d.solve_with(work, scratch);
            }
            _ => {
                let mut b = vec![0.0; work.len()];
                self.mobility.rect_matvec(&self.beads, fiber, &mut b);
                let warm = self.iterative.as_ref().map(|it| &it.warm);
                let mut guard = warm.map(|w| w.lock().unwrap_or_else(|e| e.into_inner()));
                if let Some(g) = guard.as_mut() {
                    work.copy_from_slice(g);
                }
                self.cg(
                    "the obstacle's response to the fiber (M_OO w = M_OF F_F)",
                    &b,
                    work,
                )?;
                if let Some(g) = guard.as_mut() {
                    g.copy_from_slice(work);
                }
            }
        }
        Ok(())
    }

    /// Multipliers `λ∞ = −M_OO⁻¹ ũ_O` that hold the whole obstacle still in an ambient flow of
    /// (Faxén) velocity `ũ_O` at its beads (flat 3N_O; SPEC §11.1), with the dense factor or
    /// CG (from zero; one solve per run).
    pub fn flow_multipliers(&self, u_obstacle: &[f64]) -> Result<Vec<f64>> {
        let mut x = match &self.dense {
            Some(d) => {
                let mut x = u_obstacle.to_vec();
                d.solve_in_place(&mut x);
                x
            }
            None => {
                let mut x = vec![0.0; u_obstacle.len()];
                self.cg(
                    "the obstacle flow response λ∞ (M_OO λ∞ = −ũ_O)",
                    u_obstacle,
                    &mut x,
                )?;
                x
            }
        };
        x.iter_mut().for_each(|v| *v = -*v);
        Ok(x)
    }

    /// Velocities `M_TO F_O` of `targets` due to forces `forces` (flat 3N_O) on the obstacle
    /// beads, into `out` (length 3 targets.n, overwritten).
    pub fn velocities_from_obstacle(&self, targets: &Beads, forces: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|v| *v = 0.0);
        if self.n() == 0 || targets.n() == 0 {
            return;
        }
        let mut src = self.beads.clone();
        self.mobility.set_forces(&mut src, forces);
        self.mobility.rect_matvec(targets, &src, out);
    }

    /// Dense effective mobility `M_eff = M_FF − YᵀY`, `Y = L⁻¹ M_OF`, over `d` ∈ {2, 3}
    /// components per fiber bead; column-major `(d·N_F)²`. With a near field (the near-field
    /// or the iterative mode) `M_OO` and `M_OF` are over the near-field beads only, so the cost
    /// does not grow with the obstacle (SPEC §4.4: the Jacobian steers Newton's iteration, it
    /// does not change the solution).
    pub fn effective_mobility(
        &self,
        fiber_positions: &[f64],
        fiber_radii: &[f64],
        d: usize,
    ) -> Result<Mat<f64>> {
        if let Some(p) = self.planar.as_ref().filter(|_| d == 2) {
            if self.planar_applies(fiber_positions) {
                let (opos, orad) = (&self.positions[..], &self.radii[..]);
                return self.schur_mobility(
                    fiber_positions,
                    fiber_radii,
                    d,
                    (opos, orad, 2),
                    Some(&p.factor),
                );
            }
        }
        let (opos, orad, factor) = match (&self.near, &self.dense) {
            (Some(f), _) => (&f.positions[..], &f.radii[..], Some(&f.factor)),
            (None, Some(df)) => (&self.positions[..], &self.radii[..], Some(df)),
            (None, None) => (&self.positions[..], &self.radii[..], None),
        };
        self.schur_mobility(fiber_positions, fiber_radii, d, (opos, orad, 3), factor)
    }

    /// [`Self::effective_mobility`] with the fiber beads held only by the obstacle beads (of
    /// the near field, when there is one) within `range` (length units) of their bounding box:
    /// `M_FF − M_FO' M_O'O'⁻¹ M_O'F`,
    /// the exact effective mobility if the other obstacle beads were absent, with `M_O'O'`
    /// factorized here (the free mobility `M_FF` when no obstacle bead is in range). An
    /// approximation for the block Jacobian of a suspension (SPEC §11.4): the near obstacle
    /// beads make the stiff part of the contact dynamics, the far ones a weak `1/r` coupling.
    pub fn effective_mobility_local(
        &self,
        fiber_positions: &[f64],
        fiber_radii: &[f64],
        d: usize,
        range: f64,
    ) -> Result<Mat<f64>> {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in fiber_positions.chunks_exact(3) {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        // The beads `effective_mobility` would use (the near field when there is one).
        let (all_pos, all_rad) = match &self.near {
            Some(f) => (&f.positions[..], &f.radii[..]),
            None => (&self.positions[..], &self.radii[..]),
        };
        let near: Vec<usize> = (0..all_rad.len())
            .filter(|&j| {
                let p = &all_pos[3 * j..3 * j + 3];
                let d2: f64 = (0..3)
                    .map(|c| (lo[c] - p[c]).max(p[c] - hi[c]).max(0.0).powi(2))
                    .sum();
                d2 < range * range
            })
            .collect();
        if near.len() == all_rad.len() {
            return self.effective_mobility(fiber_positions, fiber_radii, d);
        }
        let opos: Vec<f64> = near
            .iter()
            .flat_map(|&j| all_pos[3 * j..3 * j + 3].to_vec())
            .collect();
        let orad: Vec<f64> = near.iter().map(|&j| all_rad[j]).collect();
        // In the plane the obstacle's z components decouple (module `coplanar`).
        let od = if d == 2 && self.planar_applies(fiber_positions) {
            2
        } else {
            3
        };
        let factor = if near.is_empty() {
            None
        } else {
            Some(DenseFactor::with_components(
                &self.mobility,
                &opos,
                &orad,
                od,
                factor_par(od * orad.len()),
            )?)
        };
        self.schur_mobility(
            fiber_positions,
            fiber_radii,
            d,
            (&opos, &orad, od),
            factor.as_ref(),
        )
    }

    /// `M_FF − YᵀY`, `Y = L⁻¹ M_OF` with `L` the Cholesky factor of the given obstacle beads'
    /// mobility (`M_FF` alone without a factor); `obstacle` is `(positions, radii, od)` with
    /// `od` components per obstacle bead (the factor's: 3, or 2 in the plane).
    fn schur_mobility(
        &self,
        fiber_positions: &[f64],
        fiber_radii: &[f64],
        d: usize,
        obstacle: (&[f64], &[f64], usize),
        factor: Option<&DenseFactor>,
    ) -> Result<Mat<f64>> {
        let (opos, orad, od) = obstacle;
        let nf = fiber_radii.len();
        let m = d * nf;
        let no = orad.len();
        check_memory(
            "the dense effective mobility for the Jacobian",
            ((m * m + od * no * m) * 8) as u64,
        )?;
        let mut meff = Mat::<f64>::zeros(m, m);
        // In the plane (`od = 2`: the in-plane reduction is on, so free space and every bead at
        // z = 0) the blocks come from the in-plane kernels' pair coefficients.
        let mut plane = (od == 2).then(|| {
            let mut work = PlanarWork::default();
            work.fiber.set(fiber_positions, fiber_radii);
            work
        });
        let visc = self.mobility.viscosity();
        {
            let mut buf = vec![0.0; m * m];
            match plane.as_mut() {
                Some(work) => {
                    let fiber = work.fiber.clone();
                    coplanar::fill_block(&fiber, visc, work, &mut buf, m);
                }
                None => self
                    .mobility
                    .fill_self_block(fiber_positions, fiber_radii, d, &mut buf),
            }
            copy_col_major(&buf, &mut meff);
        }
        if let (Some(factor), true) = (factor, no > 0 && nf > 0) {
            let rows = od * no;
            let mut buf = vec![0.0; rows * m];
            match plane.as_mut() {
                Some(work) => {
                    let obstacle = PlaneBeads::new(opos, orad);
                    coplanar::fill_block(&obstacle, visc, work, &mut buf, rows);
                }
                None => self.mobility.fill_block(
                    opos,
                    orad,
                    od,
                    fiber_positions,
                    fiber_radii,
                    d,
                    &mut buf,
                    rows,
                ),
            }
            let mut y = Mat::<f64>::zeros(rows, m);
            copy_col_major(&buf, &mut y);
            let par = factor_par(rows.max(m));
            solve_lower_triangular_in_place(factor.factor(), y.as_mut(), par);
            // M_eff −= YᵀY on the lower triangle only (a symmetric rank-k update), then mirror.
            faer::linalg::matmul::triangular::matmul(
                meff.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                y.transpose(),
                BlockStructure::Rectangular,
                y.as_ref(),
                BlockStructure::Rectangular,
                -1.0,
                par,
            );
            for j in 0..m {
                for i in 0..j {
                    meff[(i, j)] = meff[(j, i)];
                }
            }
        }
        Ok(meff)
    }
}

fn copy_col_major(buf: &[f64], m: &mut Mat<f64>) {
    let rows = m.nrows();
    for j in 0..m.ncols() {
        for i in 0..rows {
            m[(i, j)] = buf[j * rows + i];
        }
    }
}
