//! The hydrodynamic mobility of a scene: free-space RPY (SPEC §1), RPY plus the
//! Rotne–Prager–Blake correction of one plane no-slip wall (SPEC §11.2), or the periodic RPY
//! mobility of a cell (SPEC §12.2, [`crate::periodic`]).
//!
//! Everything downstream (the obstacle factorization, `M_eff`, the right-hand side, the
//! Jacobian, the flow response) goes through one [`Mobility`], so a wall changes every product
//! at once. With a wall, the near-wall regularisation of SPEC §11.2 is
//!
//! `M = B M(h_eff) B`,  `h_eff,i = max(h_i, a_i)`,  `B_ii = min(1, h_i/a_i)`:
//!
//! a bead set is *prepared* once per configuration ([`Mobility::set_positions`]): its centres
//! are lifted along the normal to their effective heights (the [`BeadSoa`] then holds the lifted
//! centres), forces are multiplied by `B` on the way in ([`Mobility::set_forces`]) and
//! velocities by `B` on the way out. Free space is the special case `B = I`, no lift.
//!
//! In a cell every product, dense block and factorization is of `M^per` (Ewald sums over the
//! images, [`EwaldSplit`]), so held obstacles, `M_eff` and the flow's multipliers are those of
//! the periodic array (SPEC §12.3). Positions stay unwrapped.

use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};

use crate::cell::Cell;
use crate::error::{check_finite, check_positive_scalar, FiberError, Result};
use crate::flow::add_mobility_derivative;
use crate::periodic::{EwaldSplit, HeldPhases};
use crate::rpy::{
    self, bead, check_beads, rect_matvec_soa_on, rpy_block, self_mobility, sym_matvec_soa_on,
    BeadSoa,
};
use crate::simd::{self, Isa};
use crate::wall::{self, Wall};

/// Free-space, wall-bounded or periodic mobility of beads in a fluid of viscosity `η`.
#[derive(Clone, Debug)]
pub struct Mobility {
    viscosity: f64,
    wall: Option<Wall>,
    /// The Ewald split of a periodic cell (shared by the clones a scene hands around).
    periodic: Option<Arc<EwaldSplit>>,
    /// The vector kernels of the products.
    isa: Isa,
}

/// A bead set prepared for products with a [`Mobility`] (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct Beads {
    /// Centres (lifted to their effective heights above a wall), radii and the forces on the
    /// beads (multiplied by the damping above a wall).
    pub soa: BeadSoa,
    /// Damping `B_ii = min(1, h_i/a_i)` per bead; empty in free space.
    pub damping: Vec<f64>,
    /// Effective heights `max(h_i, a_i)` per bead; empty in free space.
    pub heights: Vec<f64>,
    /// In a cell, the wave phases of a bead set that no longer moves ([`Mobility::hold`]);
    /// cleared whenever the positions are set.
    held: Option<Arc<HeldPhases>>,
}

impl Beads {
    /// Number of beads.
    pub fn n(&self) -> usize {
        self.soa.n
    }
}

impl Mobility {
    /// A mobility of viscosity `viscosity` (finite, > 0), above `wall` if given, whose
    /// products use the kernels of [`simd::isa_from_env`] (an invalid `FIBERRS_ISA` is an
    /// error).
    pub fn new(viscosity: f64, wall: Option<Wall>) -> Result<Self> {
        Self::with_isa(viscosity, wall, simd::isa_from_env()?)
    }

    /// [`Self::new`] with the kernels of `isa`, which this CPU must run (else an error naming
    /// `isa`).
    pub fn with_isa(viscosity: f64, wall: Option<Wall>, isa: Isa) -> Result<Self> {
        check_positive_scalar("viscosity", viscosity)?;
        if !isa.supported() {
            return Err(FiberError::invalid(
                "isa",
                format!("this CPU cannot run the {isa} kernels"),
            ));
        }
        Ok(Mobility {
            viscosity,
            wall,
            periodic: None,
            isa,
        })
    }

    /// The periodic mobility of `split`'s cell (its viscosity), with the kernels of
    /// [`simd::isa_from_env`] for the parts that are not periodic sums.
    pub fn periodic(split: EwaldSplit) -> Result<Self> {
        let mut m = Self::new(split.viscosity(), None)?;
        m.periodic = Some(Arc::new(split));
        Ok(m)
    }

    /// The Ewald split of a periodic mobility, `None` in free space or above a wall.
    pub fn split(&self) -> Option<&EwaldSplit> {
        self.periodic.as_deref()
    }

    /// The periodic cell, if any.
    pub fn cell(&self) -> Option<&Cell> {
        self.periodic.as_deref().map(EwaldSplit::cell)
    }

    /// The separation `r_i − r_j` of two beads as the pair sums see it: the nearest image in a
    /// cell ([`Cell::minimum_image`]), the plain difference otherwise.
    pub fn separation(&self, ri: &[f64], rj: &[f64]) -> [f64; 3] {
        let d = [ri[0] - rj[0], ri[1] - rj[1], ri[2] - rj[2]];
        match self.cell() {
            Some(c) => c.minimum_image(&d),
            None => d,
        }
    }

    /// The vector kernels of the products.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Viscosity `η`.
    pub fn viscosity(&self) -> f64 {
        self.viscosity
    }

    /// The wall, if any.
    pub fn wall(&self) -> Option<&Wall> {
        self.wall.as_ref()
    }

    /// Prepares a bead set at `positions` (flat 3N) with `radii` (forces zero), reusing the
    /// allocations of `beads`. Above a wall, refuses a centre on or below it (naming `name`).
    pub fn set_positions(
        &self,
        name: &str,
        positions: &[f64],
        radii: &[f64],
        beads: &mut Beads,
    ) -> Result<()> {
        if let Some(w) = &self.wall {
            w.heights(name, positions)?;
        }
        self.set_positions_continued(positions, radii, beads);
        Ok(())
    }

    /// [`Self::set_positions`] without the check: a centre on or below the wall is lifted to
    /// its radius like any bead closer than its radius, with the damping `h/a` continued to
    /// `h ≤ 0` (zero at the wall, negative below: `B M B` stays symmetric positive
    /// semidefinite). For the integrator's trial states only, so that a Newton iterate that
    /// dips through the wall yields a velocity (pushing back, since the contact force does)
    /// instead of ending the run; recorded frames are checked (the breach test).
    pub fn set_positions_continued(&self, positions: &[f64], radii: &[f64], beads: &mut Beads) {
        beads.held = None;
        beads.damping.clear();
        beads.heights.clear();
        beads.soa.set_positions(positions, radii);
        let Some(w) = &self.wall else {
            return;
        };
        let nv = w.normal();
        // Lift in place in the SoA (no allocation on the integrator's hot path).
        for (i, &a) in radii.iter().enumerate() {
            let hi = w.height(&bead(positions, i));
            let lift = (a - hi).max(0.0);
            beads.soa.x[i] += lift * nv[0];
            beads.soa.y[i] += lift * nv[1];
            beads.soa.z[i] += lift * nv[2];
            beads.damping.push((hi / a).min(1.0));
            beads.heights.push(hi.max(a));
        }
    }

    /// Marks a prepared bead set as one that no longer moves (a held obstacle): in a cell its
    /// wave phases are computed here once, and every later product with it reuses them (its
    /// forces may still change). Setting its positions again clears them. Nothing to do in
    /// free space, above a wall or with the spectral method.
    pub fn hold(&self, beads: &mut Beads) {
        beads.held = self.periodic.as_ref().and_then(|split| {
            let (p, _, _) = soa_flat(&beads.soa, false);
            split.held_phases(&p).map(Arc::new)
        });
    }

    /// A prepared bead set (see [`Self::set_positions`]) with `forces` (flat 3N).
    pub fn beads(
        &self,
        name: &str,
        positions: &[f64],
        radii: &[f64],
        forces: &[f64],
    ) -> Result<Beads> {
        let mut b = Beads::default();
        self.set_positions(name, positions, radii, &mut b)?;
        self.set_forces(&mut b, forces);
        Ok(b)
    }

    /// Sets the forces of a prepared bead set (flat 3N; multiplied by the damping above a wall).
    pub fn set_forces(&self, beads: &mut Beads, forces: &[f64]) {
        beads.soa.set_forces(forces);
        for (i, &b) in beads.damping.iter().enumerate() {
            beads.soa.fx[i] *= b;
            beads.soa.fy[i] *= b;
            beads.soa.fz[i] *= b;
        }
    }

    /// `out = M F` for one prepared bead set (self terms included; `out` of length 3N,
    /// overwritten). Bit-identical for any number of threads.
    pub fn sym_matvec(&self, src: &Beads, out: &mut [f64]) {
        if let Some(split) = &self.periodic {
            let (p, a, f) = soa_flat(&src.soa, true);
            let held = [None, src.held.as_deref()];
            out.copy_from_slice(&split.product_unchecked((&p, &a), (&p, &a, &f), true, held));
            return;
        }
        match &self.wall {
            None => sym_matvec_soa_on(self.isa, &src.soa, self.viscosity, out),
            Some(w) => {
                wall::rpb_sym_matvec_on(self.isa, w, &src.soa, &src.heights, self.viscosity, out);
                damp(&src.damping, out);
            }
        }
    }

    /// `out = M_TS F_S`: velocities of the targets `tgt` due to the forces on the sources `src`
    /// (distinct bead sets; `out` of length 3 N_T, overwritten).
    pub fn rect_matvec(&self, tgt: &Beads, src: &Beads, out: &mut [f64]) {
        if let Some(split) = &self.periodic {
            let (tp, ta, _) = soa_flat(&tgt.soa, false);
            let (sp, sa, f) = soa_flat(&src.soa, true);
            let held = [tgt.held.as_deref(), src.held.as_deref()];
            out.copy_from_slice(&split.product_unchecked((&tp, &ta), (&sp, &sa, &f), false, held));
            return;
        }
        match &self.wall {
            None => rect_matvec_soa_on(self.isa, &tgt.soa, &src.soa, self.viscosity, false, out),
            Some(w) => {
                wall::rpb_rect_matvec_on(
                    self.isa,
                    w,
                    &tgt.soa,
                    &tgt.heights,
                    &src.soa,
                    &src.heights,
                    self.viscosity,
                    out,
                );
                damp(&tgt.damping, out);
            }
        }
    }

    /// The 3×3 block `M_ij` between bead `i` (centre `ri`, radius `ai`) and a distinct bead `j`
    /// (`same` for the self block of bead `i`, then `rj` and `aj` are ignored). Positions are
    /// the actual centres (above a wall: checked by the caller, lifted here).
    pub fn block(
        &self,
        ri: &[f64; 3],
        ai: f64,
        rj: &[f64; 3],
        aj: f64,
        same: bool,
    ) -> Matrix3<f64> {
        if let Some(split) = &self.periodic {
            let m = if same {
                split.dense_unchecked((ri, &[ai]), (ri, &[ai]), true)
            } else {
                split.dense_unchecked((ri, &[ai]), (rj, &[aj]), false)
            };
            return Matrix3::from_row_slice(&m);
        }
        match &self.wall {
            None => {
                if same {
                    Matrix3::identity() * self_mobility(ai, self.viscosity)
                } else {
                    rpy_block(ri, rj, ai, aj, self.viscosity)
                }
            }
            Some(w) => {
                let nv = Vector3::from(w.normal());
                let (hi, hj) = (w.height(ri), if same { w.height(ri) } else { w.height(rj) });
                let (ei, ej) = (hi.max(ai), hj.max(aj));
                let si = Vector3::from(*ri) + nv * (ei - hi);
                let (sj, aj) = if same {
                    (si, ai)
                } else {
                    (Vector3::from(*rj) + nv * (ej - hj), aj)
                };
                let damping = (hi / ai).min(1.0) * (hj / aj).min(1.0);
                wall::rpb_block(&(si - sj), ei, ej, ai, aj, &nv, same, self.viscosity) * damping
            }
        }
    }

    /// Adds `∂/∂r_i [M_ij λ]` (`out[α][β] = ∂(M_ij λ)_α/∂r_iβ`, source `j` fixed) for target
    /// centre `ri` (radius `ai`), source centre `rj` (radius `aj`), `d = r_i − r_j`: exact in
    /// free space ([`add_mobility_derivative`]); in a cell, that of the nearest image alone
    /// (`d` the nearest image's separation; the other images' smooth part is left out, as it
    /// only steers Newton's iteration, SPEC §4.4); above a wall by central differences of
    /// [`Self::block`] with steps `1e-6 (|d| + a_i)` (the Jacobian steers Newton's iteration and
    /// never changes the solution, SPEC §4.4).
    #[allow(clippy::too_many_arguments)]
    pub fn add_derivative_applied(
        &self,
        ri: &[f64],
        ai: f64,
        rj: &[f64],
        aj: f64,
        d: [f64; 3],
        lambda: [f64; 3],
        out: &mut [[f64; 3]; 3],
    ) {
        if self.wall.is_none() {
            let d = match self.cell() {
                Some(c) => c.minimum_image(&d),
                None => d,
            };
            add_mobility_derivative(d, ai, aj, self.viscosity, lambda, out);
            return;
        }
        let l = Vector3::from(lambda);
        let rj = [rj[0], rj[1], rj[2]];
        let step = 1e-6 * (Vector3::from(d).norm() + ai);
        for b in 0..3 {
            let (mut rp, mut rm) = ([ri[0], ri[1], ri[2]], [ri[0], ri[1], ri[2]]);
            rp[b] += step;
            rm[b] -= step;
            let du = (self.block(&rp, ai, &rj, aj, false) - self.block(&rm, ai, &rj, aj, false))
                * l
                / (2.0 * step);
            for a in 0..3 {
                out[a][b] += du[a];
            }
        }
    }

    /// Dense block `M_TS` (rows: `dt` components of each target, columns: `ds` components of
    /// each source; `dt`, `ds` ∈ {2, 3}), column-major into `out` with leading dimension `ld`.
    /// Targets and sources are distinct bead sets, already checked against the wall.
    #[allow(clippy::too_many_arguments)]
    pub fn fill_block(
        &self,
        targets: &[f64],
        target_radii: &[f64],
        dt: usize,
        sources: &[f64],
        source_radii: &[f64],
        ds: usize,
        out: &mut [f64],
        ld: usize,
    ) {
        if let Some(split) = &self.periodic {
            let m = split.dense_unchecked((targets, target_radii), (sources, source_radii), false);
            copy_components(&m, target_radii.len(), dt, source_radii.len(), ds, out, ld);
            return;
        }
        if self.wall.is_none() {
            rpy::fill_block_on(
                self.isa,
                targets,
                target_radii,
                dt,
                sources,
                source_radii,
                ds,
                self.viscosity,
                out,
                ld,
            );
            return;
        }
        let block =
            |ri: &[f64; 3], ai: f64, rj: &[f64; 3], aj: f64| self.block(ri, ai, rj, aj, false);
        rpy::fill_block_by(
            targets,
            target_radii,
            dt,
            sources,
            source_radii,
            ds,
            out,
            ld,
            block,
        );
    }

    /// Dense symmetric self block of one bead set with `d` ∈ {2, 3} components per bead,
    /// column-major `(d·n)×(d·n)`; beads already checked against the wall.
    pub fn fill_self_block(&self, positions: &[f64], radii: &[f64], d: usize, out: &mut [f64]) {
        if let Some(split) = &self.periodic {
            let n = radii.len();
            let m = split.dense_unchecked((positions, radii), (positions, radii), true);
            copy_components(&m, n, d, n, d, out, d * n);
            return;
        }
        if self.wall.is_none() {
            rpy::fill_self_block(positions, radii, d, self.viscosity, out);
            return;
        }
        rpy::fill_self_block_by(positions, radii, d, out, |ri, ai, rj, aj, same| {
            self.block(ri, ai, rj, aj, same)
        });
    }
}

/// The positions, radii and (with `forces`) forces of a bead set, flat (`3N`, `N`, `3N`).
fn soa_flat(soa: &BeadSoa, forces: bool) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = soa.n;
    let mut p = Vec::with_capacity(3 * n);
    let mut f = Vec::with_capacity(if forces { 3 * n } else { 0 });
    for i in 0..n {
        p.extend_from_slice(&[soa.x[i], soa.y[i], soa.z[i]]);
        if forces {
            f.extend_from_slice(&[soa.fx[i], soa.fy[i], soa.fz[i]]);
        }
    }
    (p, soa.a[..n].to_vec(), f)
}

/// Copies the `dt × ds` leading components of each 3×3 block of a row-major `3N_T × 3N_S`
/// matrix `m` into `out`, column-major with leading dimension `ld`.
fn copy_components(
    m: &[f64],
    nt: usize,
    dt: usize,
    ns: usize,
    ds: usize,
    out: &mut [f64],
    ld: usize,
) {
    for j in 0..ns {
        for b in 0..ds {
            let col = &mut out[(ds * j + b) * ld..];
            for i in 0..nt {
                for a in 0..dt {
                    col[dt * i + a] = m[(3 * i + a) * 3 * ns + 3 * j + b];
                }
            }
        }
    }
}

/// `out_i ← B_ii out_i` (nothing for an empty damping, i.e. free space).
fn damp(damping: &[f64], out: &mut [f64]) {
    for (i, &b) in damping.iter().enumerate() {
        out[3 * i] *= b;
        out[3 * i + 1] *= b;
        out[3 * i + 2] *= b;
    }
}

/// `forces` must be finite with the shape `(n, 3)` of the bead set `of`.
fn check_forces(forces: &[f64], n: usize, of: &str) -> Result<()> {
    if forces.len() != 3 * n {
        return Err(FiberError::invalid(
            "forces",
            format!(
                "has {} entries; expected shape ({n}, 3) like {of}",
                forces.len()
            ),
        ));
    }
    check_finite("forces", forces)
}

/// Matrix-free Rotne–Prager–Blake product `U = M F` above `wall` for one bead set (flat
/// `positions` 3N, `radii` N, `forces` 3N; self terms included), through
/// [`Mobility::sym_matvec`]: equal, to round-off, to [`wall::rpy_wall_matrix`] times `F`, and
/// bit-identical for any number of threads. Errors: the checks of [`rpy::rpy_matvec`],
/// and a bead centre on or below the wall (naming `positions`).
pub fn rpy_wall_matvec(
    positions: &[f64],
    radii: &[f64],
    forces: &[f64],
    viscosity: f64,
    wall: &Wall,
) -> Result<Vec<f64>> {
    check_beads("positions", positions, "radii", radii)?;
    check_forces(forces, radii.len(), "positions")?;
    let mobility = Mobility::new(viscosity, Some(*wall))?;
    let beads = mobility.beads("positions", positions, radii, forces)?;
    let mut out = vec![0.0; positions.len()];
    mobility.sym_matvec(&beads, &mut out);
    Ok(out)
}

/// Matrix-free rectangular Rotne–Prager–Blake product above `wall`: velocities of `targets`
/// due to `forces` on distinct `sources` (`M_TS F_S`, the off-diagonal block of the bead set
/// targets ∪ sources), through [`Mobility::rect_matvec`]. Errors: the checks of
/// [`rpy::rpy_matvec_rect`], and a bead centre on or below the wall (naming `targets`
/// or `sources`).
pub fn rpy_wall_matvec_rect(
    targets: &[f64],
    target_radii: &[f64],
    sources: &[f64],
    source_radii: &[f64],
    forces: &[f64],
    viscosity: f64,
    wall: &Wall,
) -> Result<Vec<f64>> {
    check_beads("targets", targets, "target_radii", target_radii)?;
    check_beads("sources", sources, "source_radii", source_radii)?;
    check_forces(forces, source_radii.len(), "sources")?;
    let mobility = Mobility::new(viscosity, Some(*wall))?;
    let tgt = mobility.beads("targets", targets, target_radii, &vec![0.0; targets.len()])?;
    let src = mobility.beads("sources", sources, source_radii, forces)?;
    let mut out = vec![0.0; targets.len()];
    mobility.rect_matvec(&tgt, &src, &mut out);
    Ok(out)
}
