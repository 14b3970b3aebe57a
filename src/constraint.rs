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

use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::matmul::triangular::BlockStructure;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{dyn_stack::MemBuffer, dyn_stack::MemStack, Accum, Mat, Par};

use crate::error::{check_memory, FiberError, Result};
use crate::mobility::{Beads, Mobility};
use crate::rpy::check_beads;

/// Parallelism of the one-time factorization: a fixed number of tasks (the hardware thread
/// count, not the rayon pool size), so that the factor is bit-identical for any
/// `RAYON_NUM_THREADS`.
fn factorization_par() -> Par {
    let n = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    if n > 1 {
        Par::rayon(n)
    } else {
        Par::Seq
    }
}

/// Smallest accepted ratio of a squared Cholesky pivot to its diagonal entry.
const SINGULAR_PIVOT: f64 = 1e-10;

/// The fixed obstacle: bead positions and radii, and the Cholesky factor of `M_OO`.
#[derive(Clone, Debug)]
pub struct ObstacleConstraint {
    positions: Vec<f64>,
    radii: Vec<f64>,
    mobility: Mobility,
    /// The obstacle beads prepared for products (forces set per call on a copy).
    beads: Beads,
    /// Lower Cholesky factor `L` of `M_OO` (3N_O square).
    factor: Mat<f64>,
    /// `M_OO⁻¹` itself for small obstacles (≤ [`INVERSE_MAX_DIM`] unknowns): one dense product per
    /// call is faster than two dependent triangular solves.
    inverse: Option<Mat<f64>>,
}

/// Largest obstacle system (unknowns) for which `M_OO⁻¹` is formed explicitly.
pub const INVERSE_MAX_DIM: usize = 2048;

/// Bytes needed to factorize the obstacle mobility of `n_obstacle` beads.
pub fn factorization_bytes(n_obstacle: usize) -> u64 {
    let dim = 3 * n_obstacle as u64;
    // The matrix, factorized in place, plus faer's scratch (one column).
    dim * dim * 8 + dim * 64
}

impl ObstacleConstraint {
    /// Assembles `M_OO` (free space or above the wall of `mobility`) and factorizes it. Refuses
    /// (with the size needed) a matrix that would not fit in memory, a matrix that is not
    /// positive definite, and obstacle beads on or below the wall.
    pub fn new(positions: &[f64], radii: &[f64], mobility: Mobility) -> Result<Self> {
        check_beads("obstacle_positions", positions, "obstacle_radii", radii)?;
        let mut beads = Beads::default();
        mobility.set_positions("obstacle_positions", positions, radii, &mut beads)?;
        let n = radii.len();
        let dim = 3 * n;
        check_memory(
            &format!("factorizing the obstacle mobility of {n} beads ({dim}×{dim} doubles)"),
            factorization_bytes(n),
        )?;
        let mut m = Mat::<f64>::zeros(dim, dim);
        if n > 0 {
            let mut buf = vec![0.0; dim * dim];
            mobility.fill_self_block(positions, radii, 3, &mut buf);
            copy_col_major(&buf, &mut m);
            drop(buf);
            let diag: Vec<f64> = (0..dim).map(|i| m[(i, i)]).collect();
            let par = factorization_par();
            let mut mem = MemBuffer::new(cholesky_in_place_scratch::<f64>(
                dim,
                par,
                Default::default(),
            ));
            let stack = MemStack::new(&mut mem);
            match cholesky_in_place(
                m.as_mut(),
                Default::default(),
                par,
                stack,
                Default::default(),
            ) {
                Ok(_) => {}
                Err(LltError::NonPositivePivot { index }) => {
                    return Err(FiberError::NotPositiveDefinite {
                        pivot: index,
                        size: dim,
                    })
                }
            }
            // A pivot that lost almost all of its diagonal means a numerically singular M_OO
            // (coincident equal beads): refuse it rather than amplify round-off.
            if let Some(i) = (0..dim).find(|&i| m[(i, i)] * m[(i, i)] < SINGULAR_PIVOT * diag[i]) {
                return Err(FiberError::NotPositiveDefinite {
                    pivot: i,
                    size: dim,
                });
            }
            for j in 0..dim {
                for i in 0..j {
                    m[(i, j)] = 0.0;
                }
            }
        }
        Ok(ObstacleConstraint {
            positions: positions.to_vec(),
            radii: radii.to_vec(),
            mobility,
            beads,
            inverse: explicit_inverse(&m),
            factor: m,
        })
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

    /// Solves `M_OO x = b` in place (`b` of length 3N_O); `scratch` is reused.
    pub fn solve_with(&self, b: &mut [f64], scratch: &mut Vec<f64>) {
        let dim = b.len();
        match &self.inverse {
            Some(inv) if dim > 0 => {
                scratch.clear();
                scratch.resize(dim, 0.0);
                gemv(inv, b, scratch);
                b.copy_from_slice(scratch);
            }
            _ => self.solve_in_place(b),
        }
    }

    /// Solves `M_OO x = b` in place with the Cholesky factor (`b` of length 3N_O).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let dim = b.len();
        if dim == 0 {
            return;
        }
        let mut rhs = faer::MatMut::from_column_major_slice_mut(b, dim, 1);
        solve_lower_triangular_in_place(self.factor.as_ref(), rhs.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.factor.as_ref().transpose(), rhs.as_mut(), Par::Seq);
    }

    /// Subtracts the obstacle correction from fiber velocities:
    /// `u_F −= M_FO M_OO⁻¹ M_OF F_F`. `fiber` holds fiber positions and forces; `work` is
    /// scratch of length 3N_O (reused), `obstacle_work` a second SoA (reused) for the multipliers.
    /// With `lambda_inf` (the multipliers of an ambient flow, SPEC §11.1, flat 3N_O) the same
    /// product also adds `M_FO λ∞`: `u_F −= M_FO (M_OO⁻¹ M_OF F_F − λ∞)`.
    pub fn subtract_correction(
        &self,
        fiber: &Beads,
        u_fiber: &mut [f64],
        work: &mut Vec<f64>,
        obstacle_work: &mut Beads,
        fiber_work: &mut Vec<f64>,
        lambda_inf: Option<&[f64]>,
    ) {
        let no = self.n();
        if no == 0 || fiber.n() == 0 {
            return;
        }
        self.constraint_response(fiber, work, fiber_work);
        if let Some(l) = lambda_inf {
            for (w, l) in work.iter_mut().zip(l) {
                *w -= l;
            }
        }
        if obstacle_work.n() != no {
            *obstacle_work = self.beads.clone();
        }
        self.mobility.set_forces(obstacle_work, work);
        fiber_work.resize(3 * fiber.n(), 0.0);
        // u_F −= M_FO w (the fiber set is only read for its positions and radii here).
        self.mobility.rect_matvec(fiber, obstacle_work, fiber_work);
        for (u, c) in u_fiber.iter_mut().zip(fiber_work.iter()) {
            *u -= c;
        }
    }

    /// `w = M_OO⁻¹ M_OF F_F` into `work` (length 3N_O), for fiber positions and forces in `fiber`:
    /// minus the total force `F'_O + λ_F` the obstacle beads exert on the fluid to stay still
    /// (SPEC §4.1). `scratch` is reused.
    pub fn constraint_response(&self, fiber: &Beads, work: &mut Vec<f64>, scratch: &mut Vec<f64>) {
        if self.n() == 0 || fiber.n() == 0 {
            work.clear();
            work.resize(3 * self.n(), 0.0);
            return;
        }
        // v_O = M_OF F_F (overwrites every entry)
        work.resize(3 * self.n(), 0.0);
        self.mobility.rect_matvec(&self.beads, fiber, work);
        // w = M_OO⁻¹ v_O: the (negated) obstacle force that keeps U_O = 0.
        self.solve_with(work, scratch);
    }

    /// Multipliers `λ∞ = −M_OO⁻¹ ũ_O` that hold the obstacle still in an ambient flow of
    /// (Faxén) velocity `ũ_O` at its beads (flat 3N_O; SPEC §11.1), with the Cholesky factor.
    pub fn flow_multipliers(&self, u_obstacle: &[f64]) -> Vec<f64> {
        let mut x = u_obstacle.to_vec();
        self.solve_in_place(&mut x);
        x.iter_mut().for_each(|v| *v = -*v);
        x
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
    /// components per fiber bead; column-major `(d·N_F)²`.
    pub fn effective_mobility(
        &self,
        fiber_positions: &[f64],
        fiber_radii: &[f64],
        d: usize,
    ) -> Result<Mat<f64>> {
        let nf = fiber_radii.len();
        let m = d * nf;
        let no = self.n();
        check_memory(
            "the dense effective mobility for the Jacobian",
            ((m * m + 3 * no * m) * 8) as u64,
        )?;
        let mut meff = Mat::<f64>::zeros(m, m);
        {
            let mut buf = vec![0.0; m * m];
            self.mobility
                .fill_self_block(fiber_positions, fiber_radii, d, &mut buf);
            copy_col_major(&buf, &mut meff);
        }
        if no > 0 && nf > 0 {
            let rows = 3 * no;
            let mut buf = vec![0.0; rows * m];
            self.mobility.fill_block(
                &self.positions,
                &self.radii,
                3,
                fiber_positions,
                fiber_radii,
                d,
                &mut buf,
                rows,
            );
            let mut y = Mat::<f64>::zeros(rows, m);
            copy_col_major(&buf, &mut y);
            solve_lower_triangular_in_place(self.factor.as_ref(), y.as_mut(), Par::Seq);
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
                Par::Seq,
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

/// `out = A x` for a column-major square `A` (column axpys: contiguous, vectorizable; four
/// columns per pass so that `out` is loaded and stored once per four).
#[inline(always)]
fn gemv_body(a: &Mat<f64>, x: &[f64], out: &mut [f64]) {
    let n = x.len();
    let mut j = 0;
    while j + 4 <= n {
        let (c0, c1, c2, c3) = (
            a.col_as_slice(j),
            a.col_as_slice(j + 1),
            a.col_as_slice(j + 2),
            a.col_as_slice(j + 3),
        );
        let (x0, x1, x2, x3) = (x[j], x[j + 1], x[j + 2], x[j + 3]);
        let m = out.len();
        let (c0, c1, c2, c3) = (&c0[..m], &c1[..m], &c2[..m], &c3[..m]);
        for i in 0..m {
            out[i] += c0[i] * x0 + c1[i] * x1 + c2[i] * x2 + c3[i] * x3;
        }
        j += 4;
    }
    while j < n {
        let c = a.col_as_slice(j);
        for (o, v) in out.iter_mut().zip(c) {
            *o += v * x[j];
        }
        j += 1;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn gemv_avx512(a: &Mat<f64>, x: &[f64], out: &mut [f64]) {
    gemv_body(a, x, out)
}

fn gemv(a: &Mat<f64>, x: &[f64], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the enabled features (checked at run time).
        unsafe { gemv_avx512(a, x, out) };
        return;
    }
    gemv_body(a, x, out)
}

/// `M_OO⁻¹ = L⁻ᵀ L⁻¹` from the lower Cholesky factor, for small systems (else `None`).
fn explicit_inverse(factor: &Mat<f64>) -> Option<Mat<f64>> {
    let dim = factor.nrows();
    if dim == 0 || dim > INVERSE_MAX_DIM {
        return None;
    }
    let mut inv = Mat::<f64>::identity(dim, dim);
    solve_lower_triangular_in_place(factor.as_ref(), inv.as_mut(), Par::Seq);
    solve_upper_triangular_in_place(factor.as_ref().transpose(), inv.as_mut(), Par::Seq);
    // Exactly symmetric, so that the product does not depend on which triangle is used.
    for j in 0..dim {
        for i in 0..j {
            let v = 0.5 * (inv[(i, j)] + inv[(j, i)]);
            inv[(i, j)] = v;
            inv[(j, i)] = v;
        }
    }
    Some(inv)
}

fn copy_col_major(buf: &[f64], m: &mut Mat<f64>) {
    let rows = m.nrows();
    for j in 0..m.ncols() {
        for i in 0..rows {
            m[(i, j)] = buf[j * rows + i];
        }
    }
}
