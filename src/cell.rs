//! A periodic cell (SPEC §12.1): three lattice vectors `L_1, L_2, L_3`, the columns of `𝕃`, any
//! triclinic shape, volume `V = |det 𝕃|`; reciprocal vectors `k_n = 2π 𝕃^{-T} n`. Positions in a
//! scene stay unwrapped; sums and pair searches use images `r + 𝕃n`.

use std::f64::consts::PI;

use crate::error::{check_finite, FiberError, Result};

/// A periodic cell: three lattice vectors, any triclinic shape (SPEC §12.1).
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// `𝕃` in row-major order with the lattice vectors as columns: `lattice[a][b] = (L_b)_a`.
    lattice: [[f64; 3]; 3],
    /// `𝕃⁻¹`: Cartesian → fractional coordinates.
    inverse: [[f64; 3]; 3],
    volume: f64,
}

/// `m v` for a 3 × 3 row-major matrix.
pub(crate) fn mat_vec(m: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// The Euclidean norm.
pub(crate) fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl Cell {
    /// A cell from its three lattice vectors `vectors[b] = L_b` (length units of the scene).
    ///
    /// # Errors
    /// [`FiberError::InvalidArgument`] naming `cell.vectors` when an entry is not finite or the
    /// vectors are (numerically) linearly dependent: `V ≤ 1e-12 |L_1||L_2||L_3|`.
    pub fn new(vectors: [[f64; 3]; 3]) -> Result<Cell> {
        check_finite("cell.vectors", vectors.as_flattened())?;
        let mut lattice = [[0.0; 3]; 3];
        for (b, v) in vectors.iter().enumerate() {
            for a in 0..3 {
                lattice[a][b] = v[a];
            }
        }
        let l = &lattice;
        let cof = |r0: usize, c0: usize, r1: usize, c1: usize| {
            l[r0][c0] * l[r1][c1] - l[r0][c1] * l[r1][c0]
        };
        let det = l[0][0] * cof(1, 1, 2, 2) - l[0][1] * cof(1, 0, 2, 2) + l[0][2] * cof(1, 0, 2, 1);
        let lengths: f64 = vectors.iter().map(norm).product();
        if det.is_nan() || det.abs() <= 1e-12 * lengths {
            return Err(FiberError::invalid(
                "cell.vectors",
                format!(
                    "the three lattice vectors must be linearly independent: volume {:.3e} for \
                     lengths whose product is {lengths:.3e}",
                    det.abs()
                ),
            ));
        }
        // The inverse by cofactors (adjugate / det).
        let mut inverse = [[0.0; 3]; 3];
        for (i, row) in inverse.iter_mut().enumerate() {
            for (j, entry) in row.iter_mut().enumerate() {
                let (r0, r1) = match j {
                    0 => (1, 2),
                    1 => (0, 2),
                    _ => (0, 1),
                };
                let (c0, c1) = match i {
                    0 => (1, 2),
                    1 => (0, 2),
                    _ => (0, 1),
                };
                let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
                *entry = sign * cof(r0, c0, r1, c1) / det;
            }
        }
        Ok(Cell {
            lattice,
            inverse,
            volume: det.abs(),
        })
    }

    /// The volume `V = |det 𝕃|`.
    pub fn volume(&self) -> f64 {
        self.volume
    }

    /// The lattice vectors' lengths `|L_1|, |L_2|, |L_3|`.
    pub fn lengths(&self) -> [f64; 3] {
        [0, 1, 2].map(|b| norm(&[self.lattice[0][b], self.lattice[1][b], self.lattice[2][b]]))
    }

    /// `𝕃` (the lattice vectors as columns), row-major.
    pub fn lattice(&self) -> [[f64; 3]; 3] {
        self.lattice
    }

    /// `𝕃⁻¹` (Cartesian → fractional coordinates), row-major.
    pub fn inverse(&self) -> [[f64; 3]; 3] {
        self.inverse
    }

    /// The cell's thickness across each lattice direction: the distance between the lattice
    /// planes spanned by the other two vectors, `h_a = V / |L_b × L_c| = 1 / |row a of 𝕃⁻¹|`.
    /// The shortest lattice vector is at least `min h_a` long.
    pub fn thicknesses(&self) -> [f64; 3] {
        [0, 1, 2].map(|a| 1.0 / norm(&self.inverse[a]))
    }

    /// Whether the lattice maps onto itself under the mirror `z → −z` (each mirrored lattice
    /// vector has integer lattice coordinates, to `1e-9`): then a scene mirror-symmetric about
    /// `z = 0` has a mirror-symmetric periodic mobility (the planar reduction, SPEC §4.2).
    pub fn is_mirror_symmetric_z(&self) -> bool {
        (0..3).all(|b| {
            let m = [self.lattice[0][b], self.lattice[1][b], -self.lattice[2][b]];
            mat_vec(&self.inverse, &m)
                .iter()
                .all(|x| (x - x.round()).abs() <= 1e-9)
        })
    }

    /// The lattice vector `𝕃 n` of integer coordinates `n`.
    pub fn lattice_point(&self, n: [i64; 3]) -> [f64; 3] {
        mat_vec(&self.lattice, &n.map(|v| v as f64))
    }

    /// The wave vector `2π 𝕃^{-T} n`.
    pub fn wave_vector(&self, n: [i64; 3]) -> [f64; 3] {
        let m = n.map(|v| v as f64);
        let inv = &self.inverse;
        [0, 1, 2].map(|a| 2.0 * PI * (inv[0][a] * m[0] + inv[1][a] * m[1] + inv[2][a] * m[2]))
    }

    /// `d` shifted by a lattice vector into the parallelepiped of fractional coordinates
    /// `[−½, ½)³` (not always the shortest image in a skewed cell: see [`Cell::minimum_image`]).
    pub fn wrap(&self, d: &[f64; 3]) -> [f64; 3] {
        let s = mat_vec(&self.inverse, d);
        let shift = s.map(|v| -(v + 0.5).floor());
        let back = mat_vec(&self.lattice, &shift);
        [d[0] + back[0], d[1] + back[1], d[2] + back[2]]
    }

    /// The shortest image `d + 𝕃n` of a separation `d` (the wrapped one and its 26 neighbours
    /// compared; exact for cells whose reduced basis is not extremely skewed).
    pub fn minimum_image(&self, d: &[f64; 3]) -> [f64; 3] {
        let w = self.wrap(d);
        let mut best = w;
        let mut best_r2 = f64::INFINITY;
        for a in -1..=1 {
            for b in -1..=1 {
                for c in -1..=1 {
                    let p = self.lattice_point([a, b, c]);
                    let v = [w[0] + p[0], w[1] + p[1], w[2] + p[2]];
                    let r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
                    if r2 < best_r2 {
                        best_r2 = r2;
                        best = v;
                    }
                }
            }
        }
        best
    }

    /// Half of the wave vectors with `0 < |k| ≤ k_cut` (one of each pair `±k`), fixed order,
    /// each with its integer coordinates `n` (`k = 2π 𝕃^{-T} n`).
    pub(crate) fn half_waves_within(&self, k_cut: f64) -> Vec<([i64; 3], [f64; 3])> {
        // n = 𝕃ᵀ k / 2π: |n_a| ≤ |L_a| k_cut / 2π.
        let bound = |b: usize| {
            let l = norm(&[self.lattice[0][b], self.lattice[1][b], self.lattice[2][b]]);
            (l * k_cut / (2.0 * PI)).ceil() as i64
        };
        let (b0, b1, b2) = (bound(0), bound(1), bound(2));
        let mut out = Vec::new();
        for n0 in 0..=b0 {
            for n1 in -b1..=b1 {
                for n2 in -b2..=b2 {
                    let upper = n0 > 0 || n1 > 0 || (n1 == 0 && n2 > 0);
                    if !upper {
                        continue;
                    }
                    let k = self.wave_vector([n0, n1, n2]);
                    if norm(&k) <= k_cut {
                        out.push(([n0, n1, n2], k));
                    }
                }
            }
        }
        out
    }
}
