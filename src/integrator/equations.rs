//! The [`StiffOde`] as diffsol sees it: its operators (rhs, Jacobian, initial state), the
//! kept evaluation error and the evaluation counters.

use super::*;

/// A [`StiffOde`] as diffsol sees it. diffsol's operators cannot fail, so the first
/// evaluation error is kept in `error` and every later evaluation returns NaN, which makes the
/// current step fail fast; [`integrate`] reports the kept error.
pub(super) struct Equations<'s, S: StiffOde> {
    pub(super) system: &'s S,
    pub(super) y0: Vec<f64>,
    pub(super) ctx: FaerContext,
    pub(super) p: V,
    pub(super) error: RefCell<Option<FiberError>>,
    pub(super) n_rhs: Cell<usize>,
    pub(super) n_jac: Cell<usize>,
    pub(super) t_rhs: Cell<Duration>,
    pub(super) t_jac: Cell<Duration>,
}

impl<S: StiffOde> Equations<'_, S> {
    pub(super) fn failed(&self) -> bool {
        self.error.borrow().is_some()
    }

    pub(super) fn keep(&self, e: FiberError) {
        let mut slot = self.error.borrow_mut();
        if slot.is_none() {
            *slot = Some(e);
        }
    }

    /// Records the tangents at `y` as the co-rotation's `reference` (a `J` evaluation) or
    /// `current` frame (an rhs evaluation, i.e. a Newton iterate).
    pub(super) fn record_tangents(&self, y: &[f64], reference: bool) {
        CO_ROTATION.with(|c| {
            let c = &mut *c.borrow_mut();
            let frame = if reference {
                &mut c.reference
            } else {
                &mut c.current
            };
            match self.system.tangents(y, frame) {
                Some(d) => c.dim = d,
                None => {
                    c.dim = 0;
                    frame.clear();
                }
            }
            c.refresh();
        });
    }
}

/// The operators' shared dimensions: `n_dof` states and outputs, no parameters.
macro_rules! impl_op {
    ($name:ident<$($lt:lifetime),*>, |$s:ident| $eqs:expr) => {
        impl<S: StiffOde> Op for $name<$($lt,)* S> {
            type T = f64;
            type V = V;
            type M = M;
            type C = FaerContext;
            fn context(&self) -> &FaerContext {
                let $s = self;
                &$eqs.ctx
            }
            fn nstates(&self) -> usize {
                let $s = self;
                $eqs.y0.len()
            }
            fn nout(&self) -> usize {
                self.nstates()
            }
            fn nparams(&self) -> usize {
                0
            }
        }
    };
}
impl_op!(Equations<'_>, |s| s);

/// The entries of a (single-batch) diffsol vector.
pub(super) fn values(v: &V) -> &[f64] {
    v.inner().col_as_slice(0)
}

/// The right-hand side operator (and its Jacobian).
pub(super) struct RhsOp<'a, 's, S: StiffOde> {
    pub(super) ode: &'a Equations<'s, S>,
}

/// The initial state operator.
pub(super) struct InitOp<'a, 's, S: StiffOde> {
    pub(super) ode: &'a Equations<'s, S>,
}

impl_op!(RhsOp<'_, '_>, |s| s.ode);
impl_op!(InitOp<'_, '_>, |s| s.ode);

impl<S: StiffOde> NonLinearOp for RhsOp<'_, '_, S> {
    fn call_inplace(&self, x: &V, _t: f64, y: &mut V) {
        let ode = self.ode;
        ode.n_rhs.set(ode.n_rhs.get() + 1);
        let start = Instant::now();
        y.for_each_batch_host([x], |out, [x], _| {
            if ode.failed() {
                out.fill(f64::NAN);
            } else if let Err(e) = ode.system.rhs(x, out) {
                out.fill(f64::NAN);
                ode.keep(e);
            }
            ode.record_tangents(x, false);
            if KRYLOV.with(|k| k.borrow().active) {
                let action = if ode.failed() {
                    None
                } else {
                    ode.system.jacobian_action(x)
                };
                KRYLOV.with(|k| k.borrow_mut().action = action);
            }
        });
        ode.t_rhs.set(ode.t_rhs.get() + start.elapsed());
    }
}

impl<S: StiffOde> NonLinearOpJacobian for RhsOp<'_, '_, S> {
    /// `J v` with the Jacobian's blocks (not used by the BDF's Newton iterations, which
    /// factorize the matrix of [`Self::jacobian_inplace`]).
    fn jac_mul_inplace(&self, x: &V, _t: f64, v: &V, y: &mut V) {
        let ode = self.ode;
        y.for_each_batch_host([x, v], |out, [x, v], _| {
            match ode.system.jacobian_blocks(x) {
                Ok(j) => {
                    out.fill(0.0);
                    j.scatter(|r, c, jrc| out[r] += jrc * v[c]);
                }
                Err(e) => {
                    out.fill(f64::NAN);
                    ode.keep(e);
                }
            }
        });
    }

    /// The Jacobian's blocks, kept as blocks (no `n × n` matrix): the BDF forms `I − c J` from
    /// them block by block ([`BlockMat`]), and [`NewtonLu`] factorizes each block.
    fn jacobian_inplace(&self, x: &V, _t: f64, y: &mut M) {
        let ode = self.ode;
        ode.n_jac.set(ode.n_jac.get() + 1);
        let start = Instant::now();
        let n = ode.y0.len();
        ode.record_tangents(values(x), true);
        let j = if ode.failed() {
            Err(FiberError::invalid("y", "earlier evaluation failed"))
        } else {
            ode.system.jacobian_blocks(values(x)).and_then(|j| {
                let sizes_ok = j
                    .groups
                    .iter()
                    .zip(&j.values)
                    .all(|(g, v)| v.len() == g.len() * g.len());
                if j.n == n
                    && j.groups.len() == j.values.len()
                    && sizes_ok
                    && is_partition(n, &j.groups)
                {
                    Ok(j)
                } else {
                    Err(FiberError::invalid(
                        "jacobian_blocks",
                        "the blocks must partition the state, each with |group|² values",
                    ))
                }
            })
        };
        KRYLOV.with(|k| k.borrow_mut().pivot = j.as_ref().ok().and_then(diagonal_pivot));
        match j {
            Ok(j) => y.set_blocks(j.groups, j.values),
            Err(e) => {
                // A NaN Newton matrix (diagonal: no n × n storage) makes the step fail fast.
                y.set_diagonal(vec![f64::NAN; n]);
                if !ode.failed() {
                    ode.keep(e);
                }
            }
        }
        ode.t_jac.set(ode.t_jac.get() + start.elapsed());
    }
}

impl<S: StiffOde> ConstantOp for InitOp<'_, '_, S> {
    fn call_inplace(&self, _t: f64, y: &mut V) {
        y.for_each_batch_host([], |out, [], _| out.copy_from_slice(&self.ode.y0));
    }
}

impl<'a, 's, S: StiffOde> OdeEquationsRef<'a> for Equations<'s, S> {
    type Mass = ParameterisedOp<'a, UnitCallable<M>>;
    type Rhs = RhsOp<'a, 's, S>;
    type Root = ParameterisedOp<'a, UnitCallable<M>>;
    type Init = InitOp<'a, 's, S>;
    type Out = ParameterisedOp<'a, UnitCallable<M>>;
    type Reset = ParameterisedOp<'a, UnitCallable<M>>;
}

impl<'s, S: StiffOde> OdeEquations for Equations<'s, S> {
    fn rhs(&self) -> RhsOp<'_, 's, S> {
        RhsOp { ode: self }
    }
    fn mass(&self) -> Option<ParameterisedOp<'_, UnitCallable<M>>> {
        None
    }
    fn init(&self) -> InitOp<'_, 's, S> {
        InitOp { ode: self }
    }
    fn set_params(&mut self, p: &V) {
        self.p.copy_from(p);
    }
    fn get_params(&self, p: &mut V) {
        p.copy_from(&self.p);
    }
}
