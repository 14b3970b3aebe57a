//! Internal elastic forces of a bead-spring fiber (SPEC §2, Marchetti et al. 2018).
//!
//! Bonds `t_k = r_k − r_{k−1}` with rest length `2a`:
//!
//! * stretching `E^S = S/(4a) Σ_k (ℓ_k − 2a)²`, force `F^S_i = τ_{i+1} − τ_i`,
//!   `τ_k = S/(2a) (ℓ_k − 2a) t̂_k` (SPEC §2.2);
//! * bending `E^B = B/(2a) Σ_k (1 − t̂_k·t̂_{k+1})`; each interior angle adds `−κ_B p_k` to bead
//!   k−1, `κ_B (p_k − q_k)` to bead k and `κ_B q_k` to bead k+1, with `κ_B = B/(2a)`,
//!   `p_k = (t̂_{k+1} − c_k t̂_k)/ℓ_k`, `q_k = (t̂_k − c_k t̂_{k+1})/ℓ_{k+1}` (SPEC §2.3).
//!
//! The force Jacobian `K = ∂F/∂R = −∇²E` (SPEC §2.4) is accumulated into a [`BlockJacobian`].
//! Functions take the positions of one fiber as a flat slice `[x0, y0, z0, …]`.

use nalgebra::{Matrix3, Vector3};

use crate::rpy::bead;

/// Elastic moduli and rest geometry of one fiber.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FiberElasticity {
    /// Bead radius `a`; the bond rest length is `2a`.
    pub radius: f64,
    /// Bending modulus `B = EI` (force × length²).
    pub bending_modulus: f64,
    /// Stretching modulus `S = πEa²` (force).
    pub stretching_modulus: f64,
}

impl FiberElasticity {
    /// Bending constant `k_B = B / (2a)` of each angle's energy `k_B (1 − cos θ)` (force × length).
    #[inline]
    fn bending_constant(&self) -> f64 {
        self.bending_modulus / (2.0 * self.radius)
    }

    /// Spring constant `k_S = S / (2a)` of each bond (force / length).
    #[inline]
    fn spring_constant(&self) -> f64 {
        self.stretching_modulus / (2.0 * self.radius)
    }
}

#[inline]
fn vec3(p: [f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], p[1], p[2])
}

#[inline]
fn add3(out: &mut [f64], i: usize, v: &Vector3<f64>) {
    out[3 * i] += v.x;
    out[3 * i + 1] += v.y;
    out[3 * i + 2] += v.z;
}

/// Bond vector `t_k = r_k − r_{k−1}` (k ≥ 1, 0-based bead indices).
#[inline]
fn bond(pos: &[f64], k: usize) -> Vector3<f64> {
    vec3(bead(pos, k)) - vec3(bead(pos, k - 1))
}

/// Geometry of the bending angle at bead `k` (bonds `u = t_k`, `v = t_{k+1}`), with the
/// bonds' reciprocal lengths (one division per bond: the bending force is in every rhs).
struct Angle {
    uh: Vector3<f64>,
    vh: Vector3<f64>,
    /// `1/|u|`.
    inv_lu: f64,
    /// `1/|v|`.
    inv_lv: f64,
    /// `c = û·v̂`.
    c: f64,
}

impl Angle {
    #[inline]
    fn at(pos: &[f64], k: usize) -> Self {
        let (u, v) = (bond(pos, k), bond(pos, k + 1));
        let (inv_lu, inv_lv) = (1.0 / u.norm(), 1.0 / v.norm());
        let (uh, vh) = (u * inv_lu, v * inv_lv);
        Angle {
            uh,
            vh,
            inv_lu,
            inv_lv,
            c: uh.dot(&vh),
        }
    }
}

/// Stretching energy `E^S`.
pub fn stretching_energy(pos: &[f64], e: &FiberElasticity) -> f64 {
    let n = pos.len() / 3;
    let rest = 2.0 * e.radius;
    (1..n)
        .map(|k| {
            let s = bond(pos, k).norm() - rest;
            s * s
        })
        .sum::<f64>()
        * e.stretching_modulus
        / (4.0 * e.radius)
}

/// Bending energy `E^B`.
pub fn bending_energy(pos: &[f64], e: &FiberElasticity) -> f64 {
    let n = pos.len() / 3;
    let kb = e.bending_constant();
    (1..n.saturating_sub(1))
        .map(|k| 1.0 - Angle::at(pos, k).c)
        .sum::<f64>()
        * kb
}

/// Adds the stretching force `F^S` of every bead to `out` (length 3n).
pub fn add_stretching_force(pos: &[f64], e: &FiberElasticity, out: &mut [f64]) {
    let n = pos.len() / 3;
    let rest = 2.0 * e.radius;
    let pref = e.spring_constant();
    for k in 1..n {
        let t = bond(pos, k);
        let l = t.norm();
        let tau = t * (pref * (l - rest) / l);
        add3(out, k - 1, &tau);
        add3(out, k, &(-tau));
    }
}

/// Adds the bending force `F^B` of every bead to `out` (length 3n).
pub fn add_bending_force(pos: &[f64], e: &FiberElasticity, out: &mut [f64]) {
    let n = pos.len() / 3;
    let kb = e.bending_constant();
    for k in 1..n.saturating_sub(1) {
        let Angle {
            uh,
            vh,
            inv_lu,
            inv_lv,
            c,
        } = Angle::at(pos, k);
        let p = (vh - uh * c) * (inv_lu * kb);
        let q = (uh - vh * c) * (inv_lv * kb);
        add3(out, k - 1, &(-p));
        add3(out, k, &(p - q));
        add3(out, k + 1, &q);
    }
}

/// Sparse block storage of a force Jacobian over the fiber beads of a scene: a band of
/// half-width two bead blocks (elastic couplings, fiber–obstacle contacts) plus a list of
/// off-band blocks (contacts between distant fiber beads).
#[derive(Clone, Debug)]
pub struct BlockJacobian {
    n: usize,
    band: Vec<Matrix3<f64>>,
    /// Off-band blocks `(row bead, column bead, block)`.
    pub extra: Vec<(usize, usize, Matrix3<f64>)>,
}

impl BlockJacobian {
    /// Half-width of the band, in beads.
    pub const HALF_WIDTH: usize = 2;

    /// Zero Jacobian over `n` beads.
    pub fn new(n: usize) -> Self {
        BlockJacobian {
            n,
            band: vec![Matrix3::zeros(); n * (2 * Self::HALF_WIDTH + 1)],
            extra: Vec::new(),
        }
    }

    /// Number of beads.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Adds `m` to block `(i, j)`.
    pub fn add(&mut self, i: usize, j: usize, m: &Matrix3<f64>) {
        let h = Self::HALF_WIDTH;
        if i.abs_diff(j) <= h {
            self.band[i * (2 * h + 1) + (j + h - i)] += m;
        } else {
            self.extra.push((i, j, *m));
        }
    }

    /// Iterates over every stored block `(i, j, block)` (band then extra).
    pub fn blocks(&self) -> impl Iterator<Item = (usize, usize, &Matrix3<f64>)> {
        let h = Self::HALF_WIDTH;
        let w = 2 * h + 1;
        self.band
            .iter()
            .enumerate()
            .filter_map(move |(idx, m)| {
                let i = idx / w;
                let j = (i + idx % w).checked_sub(h)?;
                (j < self.n).then_some((i, j, m))
            })
            .chain(self.extra.iter().map(|(i, j, m)| (*i, *j, m)))
    }

    /// Dense row-major `(3n)×(3n)` copy.
    pub fn to_dense(&self) -> Vec<f64> {
        let dim = 3 * self.n;
        let mut out = vec![0.0; dim * dim];
        for (i, j, m) in self.blocks() {
            for a in 0..3 {
                for b in 0..3 {
                    out[(3 * i + a) * dim + 3 * j + b] += m[(a, b)];
                }
            }
        }
        out
    }
}

/// Adds `K_S + K_B = −∇²(E^S + E^B)` of one fiber whose first bead has global index `offset`.
pub fn add_elastic_jacobian(
    pos: &[f64],
    e: &FiberElasticity,
    offset: usize,
    jac: &mut BlockJacobian,
) {
    let n = pos.len() / 3;
    let id = Matrix3::<f64>::identity();
    let rest = 2.0 * e.radius;
    let pref = e.spring_constant();
    for k in 1..n {
        let t = bond(pos, k);
        let l = t.norm();
        let th = t / l;
        let tt = th * th.transpose();
        let h = (tt + (id - tt) * (1.0 - rest / l)) * pref;
        let (a, b) = (offset + k - 1, offset + k);
        jac.add(a, a, &(-h));
        jac.add(b, b, &(-h));
        jac.add(a, b, &h);
        jac.add(b, a, &h);
    }
    let kb = e.bending_constant();
    for k in 1..n.saturating_sub(1) {
        let Angle {
            uh,
            vh,
            inv_lu,
            inv_lv,
            c,
        } = Angle::at(pos, k);
        let uu = uh * uh.transpose();
        let vv = vh * vh.transpose();
        let uv = uh * vh.transpose();
        let vu = vh * uh.transpose();
        let am = -(vu + uv + (id - uu * 3.0) * c) * (inv_lu * inv_lu);
        let cm = -(uv + vu + (id - vv * 3.0) * c) * (inv_lv * inv_lv);
        let dm = (id - uu - vv + uv * c) * (inv_lu * inv_lv);
        let dt = dm.transpose();
        let (p, m, q) = (offset + k - 1, offset + k, offset + k + 1);
        jac.add(p, p, &(am * kb));
        jac.add(p, m, &((-am + dm) * kb));
        jac.add(p, q, &(-dm * kb));
        jac.add(m, p, &((-am + dt) * kb));
        jac.add(m, m, &((am - dm - dt + cm) * kb));
        jac.add(m, q, &((dm - cm) * kb));
        jac.add(q, p, &(-dt * kb));
        jac.add(q, m, &((dt - cm) * kb));
        jac.add(q, q, &(cm * kb));
    }
}

/// Local unit tangent of every bead, `(r_{i+1} − r_{i−1})/|·|`, one-sided at the ends
/// (SPEC §3.3), into `out` (length 3n).
pub fn bead_tangents(pos: &[f64], out: &mut [f64]) {
    let n = pos.len() / 3;
    for i in 0..n {
        let lo = i.saturating_sub(1);
        let hi = (i + 1).min(n - 1);
        let t = vec3(bead(pos, hi)) - vec3(bead(pos, lo));
        let l = t.norm();
        let t = if l > 0.0 { t / l } else { Vector3::zeros() };
        out[3 * i] = t.x;
        out[3 * i + 1] = t.y;
        out[3 * i + 2] = t.z;
    }
}
