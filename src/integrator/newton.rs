//! The Newton solves of the BDF steps: the slow-convergence refresh and step-control
//! constants, the co-rotation of reused Newton matrices, the GMRES refinement of large
//! single-precision solves and the linear solver diffsol calls ([`NewtonLu`]).

use super::*;

/// Newton iterations (over all attempts of one step) from which `J` counts as stale and is
/// re-evaluated before the next step, rather than after the Newton failure it would cause
/// (CVODE and diffsol wait for the failure, which also cuts the step). With a fresh `J` one or
/// two iterations converge; a third means the contacts or the shape have changed `K` since
/// `J` was evaluated (the mobility's own change slows Newton far less). Made only where it
/// pays ([`REFRESH_WORTH_RHS`]). Measured (docs/integrators.md): 2 refreshes too often, 4 and
/// 5 save fewer rhs evaluations than 3.
pub(super) const REFRESH_AFTER_ITERATIONS: usize = 3;

/// Proportional gain `k_P` of the step-size controller: the new step is
/// `h · safety · err^−(k_I + k_P)/k · err_prev^(k_P/k)` for an error estimate of order `k`
/// (diffsol's PI controller), instead of diffsol's pure integral default (`k_P = 0`,
/// `k_I = 0.5`). The classical PI gains (0.4, 0.3) damp the oscillating step sizes of the
/// contact phase. Measured on the paper-like run (0 → 60 T, rtol 1e-6): 8,358 → 8,098 rhs,
/// 268 → 224 Jacobians, 859 → 733 LUs, 0.63–0.66 → 0.60 s, and a largest deviation from an
/// rtol = 1e-9 run of 5.6e-5 L against 6.7e-5 L; neutral on the 16-fiber suspension
/// (0 → 8 T: 23.6/27.0 s against 28.8/26.8 s) and on 16 Fig. 6 runs (2.13 against 2.12 s a
/// run).
pub(super) const STEP_CONTROL_PROPORTIONAL: f64 = 0.4;

/// Integral gain `k_I` of the step-size controller ([`STEP_CONTROL_PROPORTIONAL`]).
pub(super) const STEP_CONTROL_INTEGRAL: f64 = 0.3;

/// A refresh after slow convergence ([`REFRESH_AFTER_ITERATIONS`]) is made only when
/// evaluating the Jacobian ([`StiffOde::jacobian_work`]) and forming and factorizing the
/// Newton matrix (`Σ 2m³/3 + 10 m²` over its blocks of order `m`) cost at most this many rhs
/// evaluations ([`StiffOde::rhs_work`]): about what it saves, an iteration in each of the next
/// steps and the failure it prevents (measured on the paper-like run: 2.9 rhs per refresh). Larger matrices (a dense Jacobian
/// of many fibers, the big clusters of a gathered suspension) wait for the failure, as CVODE.
pub(super) const REFRESH_WORTH_RHS: f64 = 3.0;

/// The frames of the co-rotated Newton solves (module documentation): the points' tangents
/// at the state of the last `J` evaluation and at the last rhs evaluation (the current Newton
/// iterate), and the state components per point (0: no co-rotation).
#[derive(Default)]
pub(super) struct CoRotation {
    pub(super) dim: usize,
    pub(super) reference: Vec<f64>,
    pub(super) current: Vec<f64>,
    /// Each point's rotation from `reference` to `current` ([`Self::refresh`]; `None` where
    /// there is none), computed once per frame change rather than at every solve.
    pub(super) rotations: Vec<Option<[[f64; 3]; 3]>>,
}

impl CoRotation {
    /// Recomputes [`Self::rotations`] after a frame changed.
    pub(super) fn refresh(&mut self) {
        self.rotations.clear();
        if self.ready() {
            let pairs = self
                .reference
                .chunks_exact(3)
                .zip(self.current.chunks_exact(3));
            self.rotations
                .extend(pairs.map(|(t0, t1)| smallest_rotation(t0, t1)));
        }
    }

    /// Applies `R` (or `Rᵀ` with `transpose`) point by point to `x` (`dim` components per
    /// point); nothing without both frames.
    pub(super) fn rotate(&self, x: &mut [f64], transpose: bool) {
        let d = self.dim;
        if !self.ready() || x.len() * 3 != d * self.current.len() {
            return;
        }
        for (i, xi) in x.chunks_exact_mut(d).enumerate() {
            self.rotate_point(i, xi, transpose);
        }
    }

    /// [`Self::rotate`] for the entries `group` of the state (`x[k]` is entry `group[k]`;
    /// the group holds whole points, their components consecutive, as a Jacobian block's).
    pub(super) fn rotate_group(&self, x: &mut [f64], group: &[usize], transpose: bool) {
        let d = self.dim;
        if !self.ready() || x.len() != group.len() {
            return;
        }
        for (xi, g) in x.chunks_exact_mut(d).zip(group.chunks_exact(d)) {
            let i = g[0] / d;
            if 3 * i + 3 <= self.current.len() {
                self.rotate_point(i, xi, transpose);
            }
        }
    }

    pub(super) fn ready(&self) -> bool {
        self.dim != 0 && self.reference.len() == self.current.len()
    }

    /// `R_i xi` (or `R_iᵀ xi`) for point `i`.
    pub(super) fn rotate_point(&self, i: usize, xi: &mut [f64], transpose: bool) {
        let d = self.dim;
        let Some(Some(r)) = self.rotations.get(i) else {
            return;
        };
        let m = |a: usize, b: usize| if transpose { r[b][a] } else { r[a][b] };
        match *xi {
            [x, y] => {
                xi[0] = m(0, 0) * x + m(0, 1) * y;
                xi[1] = m(1, 0) * x + m(1, 1) * y;
            }
            [x, y, z] => {
                xi[0] = m(0, 0) * x + m(0, 1) * y + m(0, 2) * z;
                xi[1] = m(1, 0) * x + m(1, 1) * y + m(1, 2) * z;
                xi[2] = m(2, 0) * x + m(2, 1) * y + m(2, 2) * z;
            }
            _ => {
                let mut v = [0.0; 3];
                v[..d].copy_from_slice(xi);
                for (a, out) in xi.iter_mut().enumerate() {
                    *out = (0..d).map(|b| m(a, b) * v[b]).sum();
                }
            }
        }
    }
}

/// The smallest rotation taking the unit vector `t0` to `t1` (Rodrigues: `I + [v]× +
/// [v]×² / (1 + c)` with `v = t0 × t1`, `c = t0 · t1`); `None` when either is not a unit
/// vector or they are opposite (no unique smallest rotation). For vectors in the x–y plane it
/// is a rotation about z, so its upper-left 2×2 block rotates planar states exactly.
pub(super) fn smallest_rotation(t0: &[f64], t1: &[f64]) -> Option<[[f64; 3]; 3]> {
    let dot = |a: &[f64], b: &[f64]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let unit = |a: &[f64]| (dot(a, a) - 1.0).abs() < 1e-6;
    let c = dot(t0, t1);
    if !(unit(t0) && unit(t1)) || 1.0 + c < 1e-9 {
        return None;
    }
    let v = [
        t0[1] * t1[2] - t0[2] * t1[1],
        t0[2] * t1[0] - t0[0] * t1[2],
        t0[0] * t1[1] - t0[1] * t1[0],
    ];
    let k = 1.0 / (1.0 + c);
    Some([
        [
            1.0 - k * (v[1] * v[1] + v[2] * v[2]),
            -v[2] + k * v[0] * v[1],
            v[1] + k * v[0] * v[2],
        ],
        [
            v[2] + k * v[0] * v[1],
            1.0 - k * (v[0] * v[0] + v[2] * v[2]),
            -v[0] + k * v[1] * v[2],
        ],
        [
            -v[1] + k * v[0] * v[2],
            v[0] + k * v[1] * v[2],
            1.0 - k * (v[0] * v[0] + v[1] * v[1]),
        ],
    ])
}

thread_local! {
    /// This thread's [`CoRotation`] (diffsol constructs the linear solver itself, so the
    /// frames reach it this way); [`integrate`] starts it fresh ([`ThreadState`]).
    pub(super) static CO_ROTATION: RefCell<CoRotation> = RefCell::new(CoRotation::default());
}

/// Smallest order of a Newton block that is large: its solves are carried by GMRES
/// ([`KRYLOV_TOLERANCE`]), and a Jacobian refresh there is weighed with half the double-precision
/// factorization work ([`newton_work`]): the single-precision threshold
/// ([`crate::linalg::SINGLE_PRECISION_MIN`]). The Krylov solves were measured on blocks from
/// this order (the clusters of a gathered suspension).
pub(super) const KRYLOV_MIN_ORDER: usize = crate::linalg::SINGLE_PRECISION_MIN;

/// Relative residual `‖b − A x‖ ≤ η ‖b‖` to which a large Newton block's solve is carried by
/// GMRES, `A = I − c M_eff K(y)` with the stiffness of the current Newton iterate `y`
/// ([`StiffOde::jacobian_action`]) and the factors of the last `I − c J` as the
/// (right) preconditioner. A reused `J` fails because its stiffness ages, not its mobility:
/// on a gathered 64-fiber suspension (t = 4 T, a cluster of 55 fibers, order 3,520,
/// `c = 0.0016`) a `J` 0.01 T old contracts Newton by 3.1 (it diverges), the same `M_eff` with
/// the current `K` by 0.18. GMRES is therefore needed only where the plain solve's residual
/// with the current `K` is large (a contact has changed), and a loose tolerance suffices.
/// Measured on that state, 0 → 0.2 T (`benches/bench_suspension.py` scene, Rust integrator,
/// 2 cores; wall time, GMRES iterations, Newton failures), against 29.3 s and 34 failures
/// with the plain solves:
///
/// | η | 0.02 | 0.05 | 0.1 | 0.2 | 0.3 | 0.5 | 0.7 | 0.9 |
/// |---|---|---|---|---|---|---|---|---|
/// | wall s | 26.1 | 24.1 | 20.6 | 18.6 | 17.7 | 15.3 | 18.3 | 23.5 |
/// | GMRES iterations | 1,325 | 1,043 | 874 | 610 | 488 | 308 | 253 | 159 |
/// | Newton failures | 4 | 5 | 2 | 3 | 2 | 1 | 5 | 11 |
pub(super) const KRYLOV_TOLERANCE: f64 = 0.5;

/// Most GMRES iterations of one block solve; the best iterate is kept when the tolerance is
/// not met (the residual never exceeds that of the plain preconditioned solve).
pub(super) const KRYLOV_MAX_ITERATIONS: usize = 10;

/// The Krylov solves' state ([`KRYLOV_TOLERANCE`]): whether the current factors have a
/// block large enough for them (single-precision, [`crate::linalg::SINGLE_PRECISION_MIN`],
/// where one LU costs what hundreds of products with the block cost), the action at the
/// current Newton iterate, the Newton matrix's `c`, recovered from a diagonal entry of `J`
/// (`pivot`: block, local index, value) and the same entry of `I − c J`, and the GMRES
/// iterations done.
#[derive(Default)]
pub(super) struct Krylov {
    pub(super) active: bool,
    pub(super) action: Option<JacobianAction>,
    pub(super) c: f64,
    pub(super) pivot: Option<(usize, usize, f64)>,
    pub(super) iterations: usize,
}

thread_local! {
    /// This thread's [`Krylov`] state (diffsol constructs the linear solver itself).
    pub(super) static KRYLOV: RefCell<Krylov> = RefCell::new(Krylov::default());
}

/// The diagonal entry of largest magnitude of a block Jacobian: (block, local index, value).
pub(super) fn diagonal_pivot(j: &JacobianBlocks) -> Option<(usize, usize, f64)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for (b, (g, v)) in j.groups.iter().zip(&j.values).enumerate() {
        let m = g.len();
        for l in 0..m {
            let x = v[l * m + l];
            if x.is_finite() && x != 0.0 && best.is_none_or(|(_, _, y)| x.abs() > y.abs()) {
                best = Some((b, l, x));
            }
        }
    }
    best
}

thread_local! {
    /// The work of forming and factorizing the current Newton matrix (see
    /// [`REFRESH_WORTH_RHS`]), set by [`NewtonLu`] at each factorization.
    pub(super) static NEWTON_WORK: Cell<f64> = const { Cell::new(0.0) };
}

/// The work of forming `I − c J` (about 10 operations per entry: `M_eff K` with `K`'s few
/// blocks per column) and factorizing it (`2m³/3`, half of it from [`KRYLOV_MIN_ORDER`], where
/// the factors are single precision and about twice as fast), for the blocks' factors.
pub(super) fn newton_work<'a>(factors: impl Iterator<Item = &'a DenseLu>) -> f64 {
    factors
        .map(|lu| {
            let m = lu.n() as f64;
            let lu_work = 2.0 * m.powi(3) / 3.0;
            let lu_work = if lu.n() >= KRYLOV_MIN_ORDER {
                lu_work / 2.0
            } else {
                lu_work
            };
            lu_work + 10.0 * m * m
        })
        .sum()
}

thread_local! {
    /// Time in [`NewtonLu`]'s factorizations and solves on this thread (diffsol constructs the
    /// linear solver itself, so it cannot be handed a counter); [`integrate`] starts it fresh and
    /// reads it ([`ThreadState`]).
    pub(super) static LU_SECONDS: Cell<(Duration, Duration)> = const { Cell::new((Duration::ZERO, Duration::ZERO)) };
}

/// The Newton matrix's factorization: the partial-pivoting LU of [`DenseLu`] (LAPACK's
/// `getrf`, as in the scipy path), sequential. diffsol's own `FaerLU` pivots fully, which costs
/// about twice as much for the same solves. A matrix or block of order
/// [`crate::linalg::SINGLE_PRECISION_MIN`] or more (the clusters of a gathered suspension) is
/// factorized in single precision ([`DenseLu::factor_newton`]): the Newton iterations keep
/// their residuals in double precision, so this changes how fast they contract, and what a
/// step converges to only within the Newton tolerance (see the threshold's documentation for
/// why that stays above the one-fiber matrices).
///
/// With a block Jacobian ([`StiffOde::jacobian_blocks`] of more than one block) the Newton
/// matrix `I − c J` has the same blocks ([`BlockMat`], formed block by block by diffsol), and
/// each is factorized and solved on its own: no `n × n` array anywhere. The blocks are
/// factorized in parallel, and a block of order [`crate::linalg::PARALLEL_FACTOR_MIN`] or more
/// with faer's parallel LU (a fixed task count: the same bits for any thread count).
#[derive(Default)]
pub(super) struct NewtonLu {
    pub(super) matrix: Option<M>,
    pub(super) factors: Factors,
    pub(super) work: RefCell<Vec<f64>>,
    pub(super) gathered: RefCell<Vec<f64>>,
}

/// [`NewtonLu`]'s factors.
#[derive(Default)]
pub(super) enum Factors {
    /// Not factorized yet.
    #[default]
    None,
    /// One block over the whole state (the dense coupling).
    Whole(DenseLu),
    /// Each block's entries and factors.
    Blocks(Vec<(Vec<usize>, DenseLu)>),
    /// A diagonal matrix (a failed Jacobian evaluation: NaN).
    Diagonal(Vec<f64>),
}

impl NewtonLu {
    /// The Krylov refinement of `x` (the plain solve of `A x = b`) on every single-precision
    /// block ([`gmres_refine`] to [`KRYLOV_TOLERANCE`], preconditioned by the block's co-rotated
    /// factors); returns the
    /// GMRES iterations.
    pub(super) fn refine(
        &self,
        action: &JacobianAction,
        rotation: &CoRotation,
        c: f64,
        b: &[f64],
        x: &mut [f64],
    ) -> usize {
        let whole: Vec<usize>;
        let blocks: Vec<(&[usize], &DenseLu)> = match &self.factors {
            Factors::Whole(lu) => {
                whole = (0..lu.n()).collect();
                vec![(&whole[..], lu)]
            }
            Factors::Blocks(blocks) => blocks.iter().map(|(g, lu)| (&g[..], lu)).collect(),
            Factors::None | Factors::Diagonal(_) => return 0,
        };
        if blocks.len() != action.blocks.len() {
            return 0;
        }
        let mut iterations = 0;
        let mut kv = Vec::new();
        for ((g, lu), act) in blocks.into_iter().zip(&action.blocks) {
            if lu.n() < KRYLOV_MIN_ORDER || act.mobility.nrows() != g.len() {
                continue;
            }
            let bg: Vec<f64> = g.iter().map(|&i| b[i]).collect();
            let mut xg: Vec<f64> = g.iter().map(|&i| x[i]).collect();
            let mut work = vec![0.0; g.len()];
            iterations += gmres_refine(
                &bg,
                &mut xg,
                c,
                KRYLOV_TOLERANCE,
                KRYLOV_MAX_ITERATIONS,
                |v, out| act.apply(v, out, &mut kv),
                |z| {
                    rotation.rotate_group(z, g, true);
                    lu.solve_in_place(z, &mut work);
                    rotation.rotate_group(z, g, false);
                },
            );
            for (&i, &v) in g.iter().zip(&xg) {
                x[i] = v;
            }
        }
        iterations
    }
}

impl LinearSolver<M> for NewtonLu {
    fn set_linearisation<C: LinearOp<V = V, T = f64, M = M, C = FaerContext>>(&mut self, op: &C) {
        let Some(matrix) = self.matrix.as_mut() else {
            return;
        };
        let start = Instant::now();
        op.matrix_inplace(matrix);
        let previous = std::mem::take(&mut self.factors);
        self.factors = match matrix.data() {
            BlockData::Blocks { groups, values } if groups.len() == 1 => {
                let n = groups[0].len();
                let a = faer::MatRef::from_column_major_slice(&values[0], n, n);
                // The previous factors' storage takes the new matrix (no allocation per LU).
                let storage = match previous {
                    Factors::Whole(lu) => Some(lu.into_storage()),
                    _ => None,
                };
                Factors::Whole(DenseLu::factor_newton(a, storage))
            }
            // The blocks in parallel (each block's factors do not depend on the others, nor
            // on the thread count: the order of the result is the blocks' order).
            BlockData::Blocks { groups, values } => {
                // Each block's previous factors' storage takes its new matrix.
                let mut storage: Vec<Option<Storage>> = match previous {
                    Factors::Blocks(old) if old.len() == groups.len() => old
                        .into_iter()
                        .map(|(_, lu)| Some(lu.into_storage()))
                        .collect(),
                    _ => Vec::new(),
                };
                storage.resize_with(groups.len(), || None);
                Factors::Blocks(
                    groups
                        .par_iter()
                        .zip(values.par_iter())
                        .zip(storage.into_par_iter())
                        .map(|((g, v), st)| {
                            let m = g.len();
                            let sub = faer::MatRef::from_column_major_slice(v, m, m);
                            (g.clone(), DenseLu::factor_newton(sub, st))
                        })
                        .collect(),
                )
            }
            BlockData::Diagonal(d) => Factors::Diagonal(d.clone()),
            BlockData::Dense(a) => Factors::Whole(DenseLu::factor_newton(a.inner().as_ref(), None)),
        };
        // The Krylov solves: on where a block is large (KRYLOV_MIN_ORDER), with the `c` of
        // this matrix, from the pivot entry of `J` and of `I − c J`.
        let large = match &self.factors {
            Factors::Whole(lu) => lu.n() >= KRYLOV_MIN_ORDER,
            Factors::Blocks(blocks) => blocks.iter().any(|(_, lu)| lu.n() >= KRYLOV_MIN_ORDER),
            Factors::None | Factors::Diagonal(_) => false,
        };
        KRYLOV.with(|k| {
            let k = &mut *k.borrow_mut();
            let c = match (k.pivot, matrix.data()) {
                (Some((b, l, j)), BlockData::Blocks { groups, values }) if b < groups.len() => {
                    let m = groups[b].len();
                    values[b].get(l * m + l).map(|a| (1.0 - a) / j)
                }
                _ => None,
            };
            k.active = large && c.is_some_and(|c| c.is_finite() && c > 0.0);
            k.c = c.unwrap_or(0.0);
            if !k.active {
                k.action = None;
            }
        });
        let work = match &self.factors {
            Factors::Whole(lu) => newton_work(std::iter::once(lu)),
            Factors::Blocks(blocks) => newton_work(blocks.iter().map(|(_, lu)| lu)),
            Factors::None | Factors::Diagonal(_) => 0.0,
        };
        NEWTON_WORK.with(|c| c.set(work));
        let spent = start.elapsed();
        LU_SECONDS.with(|c| {
            let (lu, solve) = c.get();
            c.set((lu + spent, solve));
        });
    }

    fn set_sparsity<C: LinearOp<V = V, T = f64, M = M, C = FaerContext>>(&mut self, op: &C) {
        self.matrix = Some(M::new_from_sparsity(
            op.nrows(),
            op.ncols(),
            op.sparsity(),
            *op.context(),
        ));
        self.factors = Factors::None;
    }

    fn solve_in_place(&self, b: &mut V) -> std::result::Result<(), LaError> {
        let start = Instant::now();
        // The right-hand side as given, for the Krylov refinement of the large blocks.
        let (action, c) = KRYLOV.with(|k| {
            let k = &mut *k.borrow_mut();
            let action = if k.active { k.action.take() } else { None };
            (action, k.c)
        });
        let original = action.as_ref().map(|_| values(b).to_vec());
        // x = R (I − c J_ref)⁻¹ Rᵀ b (the co-rotated solve, module documentation).
        CO_ROTATION.with(|c| {
            let c = c.borrow();
            b.for_each_batch_host([], |x, [], _| c.rotate(x, true));
        });
        let mut work = self.work.borrow_mut();
        match &self.factors {
            Factors::None => {
                return Err(LaError::Other("the Newton matrix is not factorized".into()));
            }
            Factors::Whole(lu) => {
                work.resize(lu.n(), 0.0);
                b.for_each_batch_host([], |x, [], _| lu.solve_in_place(x, &mut work));
            }
            Factors::Blocks(blocks) => {
                let mut buf = self.gathered.borrow_mut();
                b.for_each_batch_host([], |x, [], _| {
                    for (g, lu) in blocks {
                        buf.clear();
                        buf.extend(g.iter().map(|&i| x[i]));
                        work.resize(lu.n(), 0.0);
                        lu.solve_in_place(&mut buf, &mut work);
                        for (&i, &v) in g.iter().zip(buf.iter()) {
                            x[i] = v;
                        }
                    }
                });
            }
            Factors::Diagonal(d) => {
                b.for_each_batch_host([], |x, [], _| {
                    x.iter_mut().zip(d).for_each(|(xi, di)| *xi /= di);
                });
            }
        }
        CO_ROTATION.with(|c| {
            let c = c.borrow();
            b.for_each_batch_host([], |x, [], _| c.rotate(x, false));
        });
        if let (Some(action), Some(original)) = (action, original) {
            // The thread-local states are taken out while the products run in parallel (a
            // job rayon runs on this thread meanwhile may be another integration).
            let rotation = CO_ROTATION.with(|c| std::mem::take(&mut *c.borrow_mut()));
            let mut iterations = 0;
            b.for_each_batch_host([], |x, [], _| {
                iterations += self.refine(&action, &rotation, c, &original, x);
            });
            CO_ROTATION.with(|c| *c.borrow_mut() = rotation);
            KRYLOV.with(|k| {
                let k = &mut *k.borrow_mut();
                k.action = Some(action);
                k.iterations += iterations;
            });
        }
        let spent = start.elapsed();
        LU_SECONDS.with(|c| {
            let (lu, solve) = c.get();
            c.set((lu, solve + spent));
        });
        Ok(())
    }

    fn solve_transpose_in_place(&self, _b: &mut V) -> std::result::Result<(), LaError> {
        Err(LaError::Other(
            "transposed solves (adjoint sensitivities) are not used".into(),
        ))
    }
}

/// This thread's integrator state ([`LU_SECONDS`], [`NEWTON_WORK`], [`CO_ROTATION`]): a run
/// starts it fresh and, when it ends, gives back what was there before, so that a run started
/// from an observer's callback on the same thread leaves the outer run's state as it was.
pub(super) struct ThreadState {
    pub(super) lu_seconds: (Duration, Duration),
    pub(super) newton_work: f64,
    pub(super) co_rotation: CoRotation,
    pub(super) krylov: Krylov,
}

impl ThreadState {
    /// Takes the current state (to be restored on drop) and starts a fresh one.
    pub(super) fn enter() -> Self {
        ThreadState {
            lu_seconds: LU_SECONDS.with(|c| c.replace((Duration::ZERO, Duration::ZERO))),
            newton_work: NEWTON_WORK.with(|c| c.replace(0.0)),
            co_rotation: CO_ROTATION.with(|c| std::mem::take(&mut *c.borrow_mut())),
            krylov: KRYLOV.with(|k| std::mem::take(&mut *k.borrow_mut())),
        }
    }
}

impl Drop for ThreadState {
    fn drop(&mut self) {
        LU_SECONDS.with(|c| c.set(self.lu_seconds));
        NEWTON_WORK.with(|c| c.set(self.newton_work));
        CO_ROTATION.with(|c| *c.borrow_mut() = std::mem::take(&mut self.co_rotation));
        KRYLOV.with(|k| *k.borrow_mut() = std::mem::take(&mut self.krylov));
    }
}
