//! Steady ambient flows past the fixed obstacle (SPEC §11.1).
//!
//! A bead of radius `a` at `r` is carried with the Faxén velocity
//! `ũ(r) = u(r) + (a²/6) ∇²u(r)`; the obstacle holds still against it through the multipliers
//! `λ∞ = −M_OO⁻¹ ũ(R_O)` (one solve per run, by the scene), and the fibers move with
//! `U_F = ũ(R_F) + M_FO λ∞ + M_eff F'_F`. The exact Jacobian terms of the flow are
//! block-diagonal: `∇ũ(r_i) + ∂_{r_i}[Σ_o M(r_i, r_o) λ∞_o]` ([`mobility_derivative_applied`]).
//!
//! Every constructor validates its input and names the offending key as `flow.<key>`.

use nalgebra::{Matrix3, Vector3};

use crate::error::{FiberError, Result};
use crate::rpy::{rpy_coefficient_derivatives, rpy_coefficients};

/// `|trace G|` allowed, relative to `max |G_ab|` (round-off of a traceless matrix written in
/// decimals).
pub const TRACE_TOLERANCE: f64 = 1e-12;

/// Tolerance of the symmetry and orthogonality checks, relative to the flow's scale.
const SYMMETRY_TOLERANCE: f64 = 1e-12;

/// An ambient flow (velocities in length / time).
#[derive(Clone, Debug, PartialEq)]
pub enum FlowField {
    /// `u = U`.
    Uniform {
        /// `U`.
        velocity: [f64; 3],
    },
    /// `u = U₀ + G (r − r₀)` with `G[a][b] = ∂u_a/∂r_b`, traceless.
    Linear {
        /// `U₀`.
        velocity: [f64; 3],
        /// `G` (1 / time), row `a` = `∇u_a`.
        gradient: [[f64; 3]; 3],
        /// `r₀`.
        origin: [f64; 3],
    },
    /// Plane Poiseuille profile `u = U (1 − s²/h²) e_d`, `s = r·e_a − center` (unbounded).
    Poiseuille {
        /// `U`, the velocity at `s = 0`.
        max_velocity: f64,
        /// Unit vector `e_d` of the velocity.
        direction: [f64; 3],
        /// Unit vector `e_a` across the profile (orthogonal to `e_d`).
        across: [f64; 3],
        /// `s = 0` at `r·e_a = center`.
        center: f64,
        /// `h` > 0.
        half_width: f64,
    },
    /// A flow evaluated elsewhere (a Python callable): only its velocities at the obstacle beads
    /// (flat `3 N_O`) are known here. The core then adds `M_FO λ∞` and its derivative, not `u`
    /// at the fiber beads.
    Given {
        /// `u` at the obstacle bead centres (no Faxén correction).
        obstacle_velocity: Vec<f64>,
    },
}

fn finite3(name: &str, v: &[f64]) -> Result<[f64; 3]> {
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(FiberError::invalid(
            name,
            format!("must have 3 finite entries, got {v:?}"),
        ));
    }
    Ok([v[0], v[1], v[2]])
}

fn finite_scalar(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(FiberError::invalid(
            name,
            format!("must be finite, got {v}"),
        ))
    }
}

fn unit(name: &str, v: &[f64]) -> Result<[f64; 3]> {
    let v = finite3(name, v)?;
    let n = Vector3::from(v).norm();
    if n == 0.0 {
        return Err(FiberError::invalid(
            name,
            "must be a nonzero vector, got [0, 0, 0]",
        ));
    }
    Ok([v[0] / n, v[1] / n, v[2] / n])
}

impl FlowField {
    /// The kind's name: `"uniform"`, `"linear"`, `"poiseuille"` or `"given"`.
    pub fn kind_name(&self) -> &'static str {
        match self {
            FlowField::Uniform { .. } => "uniform",
            FlowField::Linear { .. } => "linear",
            FlowField::Poiseuille { .. } => "poiseuille",
            FlowField::Given { .. } => "given",
        }
    }

    /// Uniform flow; `velocity` of 3 finite entries.
    pub fn uniform(velocity: &[f64]) -> Result<Self> {
        Ok(FlowField::Uniform {
            velocity: finite3("flow.velocity", velocity)?,
        })
    }

    /// Linear flow; `gradient` row-major 3×3, finite and traceless
    /// (`|tr G| ≤ 1e-12 max |G_ab|`).
    pub fn linear(velocity: &[f64], gradient: &[f64], origin: &[f64]) -> Result<Self> {
        let velocity = finite3("flow.velocity", velocity)?;
        let origin = finite3("flow.origin", origin)?;
        if gradient.len() != 9 || gradient.iter().any(|x| !x.is_finite()) {
            return Err(FiberError::invalid(
                "flow.gradient",
                format!("must be a 3 x 3 matrix of finite entries, got {gradient:?}"),
            ));
        }
        let mut g = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                g[a][b] = gradient[3 * a + b];
            }
        }
        let scale = gradient.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let trace = g[0][0] + g[1][1] + g[2][2];
        if trace.abs() > TRACE_TOLERANCE * scale {
            return Err(FiberError::invalid(
                "flow.gradient",
                format!("an incompressible flow needs trace(G) = 0, got trace(G) = {trace}"),
            ));
        }
        Ok(FlowField::Linear {
            velocity,
            gradient: g,
            origin,
        })
    }

    /// Plane Poiseuille flow; `direction` and `across` nonzero and orthogonal (normalised here),
    /// `half_width` > 0.
    pub fn poiseuille(
        max_velocity: f64,
        direction: &[f64],
        across: &[f64],
        center: f64,
        half_width: f64,
    ) -> Result<Self> {
        let max_velocity = finite_scalar("flow.max_velocity", max_velocity)?;
        let center = finite_scalar("flow.center", center)?;
        crate::error::check_positive_scalar("flow.half_width", half_width)?;
        let direction = unit("flow.direction", direction)?;
        let across = unit("flow.across", across)?;
        let dot = Vector3::from(direction).dot(&Vector3::from(across));
        if dot.abs() > SYMMETRY_TOLERANCE {
            return Err(FiberError::invalid(
                "flow.across",
                format!(
                    "must be orthogonal to flow.direction, got direction . across = {dot} \
                     (unit vectors)"
                ),
            ));
        }
        Ok(FlowField::Poiseuille {
            max_velocity,
            direction,
            across,
            center,
            half_width,
        })
    }

    /// A flow known only at the obstacle beads: `obstacle_velocity` flat `3 N_O`, finite (its
    /// length is checked against the obstacle by the system).
    pub fn given(obstacle_velocity: Vec<f64>) -> Result<Self> {
        if !obstacle_velocity.len().is_multiple_of(3) {
            return Err(FiberError::invalid(
                "flow.obstacle_velocity",
                format!(
                    "expected shape (N_O, 3), got {} entries",
                    obstacle_velocity.len()
                ),
            ));
        }
        crate::error::check_finite("flow.obstacle_velocity", &obstacle_velocity)?;
        Ok(FlowField::Given { obstacle_velocity })
    }

    /// Whether the core evaluates this flow at any point (all kinds but [`FlowField::Given`]).
    pub fn is_analytic(&self) -> bool {
        !matches!(self, FlowField::Given { .. })
    }

    /// `u(r)` (zero for a given flow: evaluated elsewhere).
    pub fn velocity(&self, r: &[f64]) -> [f64; 3] {
        match self {
            FlowField::Uniform { velocity } => *velocity,
            FlowField::Linear {
                velocity,
                gradient,
                origin,
            } => {
                let d = [r[0] - origin[0], r[1] - origin[1], r[2] - origin[2]];
                let mut u = *velocity;
                for a in 0..3 {
                    u[a] += gradient[a][0] * d[0] + gradient[a][1] * d[1] + gradient[a][2] * d[2];
                }
                u
            }
            FlowField::Poiseuille {
                max_velocity,
                direction,
                across,
                center,
                half_width,
            } => {
                let s = r[0] * across[0] + r[1] * across[1] + r[2] * across[2] - center;
                let p = max_velocity * (1.0 - (s / half_width).powi(2));
                [p * direction[0], p * direction[1], p * direction[2]]
            }
            FlowField::Given { .. } => [0.0; 3],
        }
    }

    /// `∇²u`, constant for every kind: `−2U/h² e_d` for Poiseuille, else zero.
    pub fn laplacian(&self) -> [f64; 3] {
        match self {
            FlowField::Poiseuille {
                max_velocity,
                direction,
                half_width,
                ..
            } => {
                let c = -2.0 * max_velocity / (half_width * half_width);
                [c * direction[0], c * direction[1], c * direction[2]]
            }
            _ => [0.0; 3],
        }
    }

    /// Faxén velocity `ũ(r) = u(r) + (a²/6) ∇²u` of a bead of radius `a`.
    pub fn faxen_velocity(&self, r: &[f64], a: f64) -> [f64; 3] {
        let mut u = self.velocity(r);
        let lap = self.laplacian();
        let c = a * a / 6.0;
        for k in 0..3 {
            u[k] += c * lap[k];
        }
        u
    }

    /// `∇ũ(r) = ∇u(r)` (the Laplacian is constant), `[a][b] = ∂u_a/∂r_b`; zero for a given flow.
    pub fn gradient(&self, r: &[f64]) -> Matrix3<f64> {
        match self {
            FlowField::Uniform { .. } | FlowField::Given { .. } => Matrix3::zeros(),
            FlowField::Linear { gradient, .. } => Matrix3::from_fn(|a, b| gradient[a][b]),
            FlowField::Poiseuille {
                max_velocity,
                direction,
                across,
                center,
                half_width,
            } => {
                let s = r[0] * across[0] + r[1] * across[1] + r[2] * across[2] - center;
                let c = -2.0 * max_velocity * s / (half_width * half_width);
                Matrix3::from_fn(|a, b| c * direction[a] * across[b])
            }
        }
    }

    /// Whether the flow is symmetric under `z → −z` (`u_z` odd, `u_x`, `u_y` even), the condition
    /// of the exact planar reduction (SPEC §4.2): uniform with `U_z = 0`; linear with
    /// `G_xz = G_zx = G_yz = G_zy = 0` and `u_z = 0` at `z = 0`; Poiseuille with `e_d` and `e_a`
    /// in the xy plane; each within `1e-12` of the flow's scale. A given flow is known only at
    /// the obstacle beads: `false` (its owner decides).
    pub fn mirror_symmetric(&self) -> bool {
        let tol = SYMMETRY_TOLERANCE;
        match self {
            FlowField::Uniform { velocity } => {
                velocity[2].abs() <= tol * Vector3::from(*velocity).amax()
            }
            FlowField::Linear {
                velocity,
                gradient,
                origin,
            } => {
                let g = gradient;
                let gmax = g.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
                // u_z(x, y, 0) = uz0 + G_zx x + G_zy y must vanish for every x, y.
                let uz0 = velocity[2] - (0..3).map(|b| g[2][b] * origin[b]).sum::<f64>();
                let scale = Vector3::from(*velocity).amax() + gmax * Vector3::from(*origin).amax();
                [g[0][2], g[2][0], g[1][2], g[2][1]]
                    .iter()
                    .all(|v| v.abs() <= tol * gmax)
                    && uz0.abs() <= tol * scale
            }
            FlowField::Poiseuille {
                direction, across, ..
            } => direction[2].abs() <= tol && across[2].abs() <= tol,
            FlowField::Given { .. } => false,
        }
    }
}

/// `∂/∂r_i [M(r_i − r_j; a_i, a_j) λ]` for a fixed vector `λ`, `[α][β] = ∂(M λ)_α/∂r_β`
/// (SPEC §11.1), for a pair at separation `d = r_i − r_j` in any RPY regime (SPEC §1.1): with
/// `M = f I + g r̂r̂`,
/// `f' r̂_β λ_α + g' r̂_β r̂_α (r̂·λ) + (g/r) [(δ_αβ − r̂_α r̂_β)(r̂·λ) + r̂_α (λ_β − r̂_β (r̂·λ))]`.
/// Zero at `d = 0` (coincident centres: regime III, or a kink of equal radii).
pub fn mobility_derivative_applied(
    d: &Vector3<f64>,
    ai: f64,
    aj: f64,
    viscosity: f64,
    lambda: &Vector3<f64>,
) -> Matrix3<f64> {
    let mut out = [[0.0; 3]; 3];
    add_mobility_derivative(
        [d[0], d[1], d[2]],
        ai,
        aj,
        viscosity,
        [lambda[0], lambda[1], lambda[2]],
        &mut out,
    );
    Matrix3::from_fn(|a, b| out[a][b])
}

/// Adds [`mobility_derivative_applied`] to `out` (`out[α][β]`), in the expanded form
/// `(f' λ_α + (g' − 2g/r)(r̂·λ) r̂_α) r̂_β + (g/r) r̂_α λ_β + (g/r)(r̂·λ) δ_αβ`.
#[inline]
pub fn add_mobility_derivative(
    d: [f64; 3],
    ai: f64,
    aj: f64,
    viscosity: f64,
    lambda: [f64; 3],
    out: &mut [[f64; 3]; 3],
) {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    if r2 == 0.0 {
        return;
    }
    let s = ai + aj;
    let inv = 1.0 / r2.sqrt();
    let (g, fp, gp) = if r2 > s * s {
        // Regime I inline (the common case): c = 1/(8πη r), q = (a_i² + a_j²)/r².
        let c = inv * (1.0 / (8.0 * std::f64::consts::PI * viscosity));
        let q = (ai * ai + aj * aj) * inv * inv;
        (
            c * (1.0 - q),
            -c * inv * (1.0 + q),
            -c * inv * (1.0 - 3.0 * q),
        )
    } else {
        let r = r2.sqrt();
        let (_, g) = rpy_coefficients(r, ai, aj, viscosity);
        let (fp, gp) = rpy_coefficient_derivatives(r, ai, aj, viscosity);
        (g, fp, gp)
    };
    let e = [d[0] * inv, d[1] * inv, d[2] * inv];
    let el = e[0] * lambda[0] + e[1] * lambda[1] + e[2] * lambda[2];
    let gr = g * inv;
    let ee = (gp - 2.0 * gr) * el;
    for a in 0..3 {
        let v = fp * lambda[a] + ee * e[a];
        let w = gr * e[a];
        for b in 0..3 {
            out[a][b] += v * e[b] + w * lambda[b];
        }
        out[a][a] += gr * el;
    }
}
