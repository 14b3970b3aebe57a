//! Unit tests of the Brownian integrator's parts: the Lanczos square root against the dense
//! symmetric root (and the obstacle correction against the dense `M_eff`), the Cholesky noise's
//! factor, the random finite differences against a finite-difference divergence of `M_eff`,
//! the θ = ½ step's stationary variance, and the refused inputs.

use super::*;
use crate::contact::{ContactOptions, Repulsion};
use crate::elastic::FiberElasticity;
use crate::system::{FiberSpec, SystemConfig};
use crate::wall::Wall;

fn fiber(n_beads: usize, radius: f64) -> FiberSpec {
    FiberSpec {
        n_beads,
        elasticity: FiberElasticity {
            radius,
            bending_modulus: 1.0,
            stretching_modulus: 100.0,
        },
        bead_force: [0.0, -1.0 / n_beads as f64, 0.0],
    }
}

/// A 5-bead fiber (radius 0.05) above a ring of 12 obstacle beads (radius 0.06), optionally
/// above a wall `y = −0.5`; planar or 3D.
fn scene(planar: bool, wall: bool) -> System {
    let mut obstacle_positions = Vec::new();
    let mut obstacle_radii = Vec::new();
    for k in 0..12 {
        let phi = 2.0 * std::f64::consts::PI * k as f64 / 12.0;
        obstacle_positions.extend([0.25 * phi.cos(), 0.25 * phi.sin(), 0.0]);
        obstacle_radii.push(0.06);
    }
    System::new(SystemConfig {
        fibers: vec![fiber(5, 0.05)],
        obstacle_positions,
        obstacle_radii,
        contact: ContactOptions {
            repulsion: Repulsion {
                strength: 4.0,
                cutoff_factor: 1.1,
            },
            fiber_obstacle: true,
            fiber_fiber: false,
            min_index_gap: 2,
        },
        planar,
        wall: wall.then(|| Wall::new([0.0, -0.5, 0.0], [0.0, 1.0, 0.0]).unwrap()),
        ..SystemConfig::default()
    })
    .unwrap()
}

/// Fiber positions just above the ring, slightly bent (z = 0).
fn positions() -> Vec<f64> {
    (0..5)
        .flat_map(|i| {
            let x = -0.2 + 0.1 * i as f64;
            [x, 0.36 + 0.02 * (x * 10.0).sin(), 0.0]
        })
        .collect()
}

fn normals(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha12Rng::seed_from_u64(seed);
    (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
}

/// The dense mobility of all beads (fiber first), column-major.
fn dense_all(sys: &System, pos: &[f64]) -> DMatrix<f64> {
    let obstacle = sys.obstacle();
    let all: Vec<f64> = pos.iter().chain(obstacle.positions()).cloned().collect();
    let radii: Vec<f64> = sys
        .fiber_radii()
        .iter()
        .chain(obstacle.radii())
        .cloned()
        .collect();
    let n = 3 * radii.len();
    let mut buf = vec![0.0; n * n];
    obstacle
        .mobility()
        .fill_self_block(&all, &radii, 3, &mut buf);
    DMatrix::from_column_slice(n, n, &buf)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

#[test]
fn lanczos_square_root_matches_the_dense_symmetric_root() {
    for wall in [false, true] {
        let sys = scene(false, wall);
        let pos = positions();
        let m = dense_all(&sys, &pos);
        let n = m.nrows();
        let z = normals(n, 7);
        let eig = SymmetricEigen::new(m.clone());
        let root = &eig.eigenvectors
            * DMatrix::from_diagonal(&eig.eigenvalues.map(|l| l.max(0.0).sqrt()))
            * eig.eigenvectors.transpose();
        let exact = &root * nalgebra::DVector::from_column_slice(&z);
        let apply = |x: &[f64], out: &mut [f64]| {
            let y = &m * nalgebra::DVector::from_column_slice(x);
            out.copy_from_slice(y.as_slice());
            Ok(())
        };
        for tol in [1e-4, 1e-8] {
            let (y, iterations, error) = lanczos_sqrt(apply, &z, tol, 300).unwrap();
            let diff: Vec<f64> = y.iter().zip(exact.iter()).map(|(a, b)| a - b).collect();
            let rel = nalgebra::DVector::from_vec(diff).norm() / exact.norm();
            assert!(error <= tol, "wall {wall} tol {tol}: estimate {error}");
            // The relative change bounds the error within a small factor (Ando et al.).
            assert!(
                rel <= 10.0 * tol,
                "wall {wall} tol {tol}: error {rel:e} after {iterations} iterations"
            );
            assert!(iterations < n, "{iterations} iterations of {n}");
        }
    }
}

#[test]
fn lanczos_noise_with_held_obstacle_is_the_schur_complement_of_the_dense_draw() {
    // w = M^{1/2} z over all beads (dense), then w_F − M_FO M_OO⁻¹ w_O (dense): the Lanczos
    // route with the scene's obstacle solve must give the same vector, for 3D and planar.
    for planar in [false, true] {
        let sys = scene(planar, false);
        let pos = positions();
        let m = dense_all(&sys, &pos);
        let n = m.nrows();
        let nf3 = 3 * sys.n_fiber_beads();
        let z = normals(n, 11);
        let eig = SymmetricEigen::new(m.clone());
        let root = &eig.eigenvectors
            * DMatrix::from_diagonal(&eig.eigenvalues.map(|l| l.max(0.0).sqrt()))
            * eig.eigenvectors.transpose();
        let w = &root * nalgebra::DVector::from_column_slice(&z);
        let m_fo = m.view((0, nf3), (nf3, n - nf3)).into_owned();
        let m_oo = m.view((nf3, nf3), (n - nf3, n - nf3)).into_owned();
        let w_o = w.rows(nf3, n - nf3).into_owned();
        let x = m_oo.cholesky().unwrap().solve(&w_o);
        let expect3 = w.rows(0, nf3).into_owned() - m_fo * x;
        let expect: Vec<f64> = if planar {
            expect3
                .as_slice()
                .chunks_exact(3)
                .flat_map(|c| [c[0], c[1]])
                .collect()
        } else {
            expect3.as_slice().to_vec()
        };
        let draw = noise_lanczos(&sys, &pos, &z, 1e-10, 300).unwrap();
        let diff: Vec<f64> = draw.noise.iter().zip(&expect).map(|(a, b)| a - b).collect();
        assert!(
            max_abs(&diff) <= 1e-7 * max_abs(&expect),
            "planar {planar}: {:e} of {:e}",
            max_abs(&diff),
            max_abs(&expect)
        );
    }
}

#[test]
fn cholesky_noise_is_the_factor_of_m_eff() {
    // Columns of the map z -> noise are L e_j: L Lᵀ must be M_eff.
    for planar in [false, true] {
        let sys = scene(planar, true);
        let pos = positions();
        let meff = sys.effective_mobility(&pos).unwrap();
        let n = meff.nrows();
        let mut l = DMatrix::<f64>::zeros(n, n);
        for j in 0..n {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let col = noise_cholesky(&sys, &pos, &e).unwrap();
            for i in 0..n {
                l[(i, j)] = col[i];
            }
        }
        let llt = &l * l.transpose();
        let scale = (0..n).fold(0.0f64, |s, i| s.max(meff[(i, i)]));
        for i in 0..n {
            for j in 0..n {
                assert!((llt[(i, j)] - meff[(i, j)]).abs() <= 1e-12 * scale);
            }
        }
    }
}

#[test]
fn the_jacobians_m_eff_is_the_noises_bit_for_bit() {
    // The step draws the Cholesky noise from the M_eff its Jacobian built at the same state:
    // it must be the matrix built afresh, and a moved state must not reuse it.
    for planar in [false, true] {
        let sys = scene(planar, true);
        let pos = positions();
        let y = sys.state_from_positions(&pos).unwrap();
        assert!(sys.cached_effective_mobility(&pos).is_none());
        sys.jacobian_col_major(&y).unwrap();
        let cached = sys.cached_effective_mobility(&pos).unwrap();
        let fresh = sys.effective_mobility(&pos).unwrap();
        assert_eq!(
            (cached.nrows(), cached.ncols()),
            (fresh.nrows(), fresh.ncols())
        );
        for j in 0..fresh.ncols() {
            for i in 0..fresh.nrows() {
                assert_eq!(cached[(i, j)].to_bits(), fresh[(i, j)].to_bits());
            }
        }
        let mut moved = pos.clone();
        moved[0] += 1e-9;
        assert!(sys.cached_effective_mobility(&moved).is_none());
    }
}

#[test]
fn random_finite_differences_give_the_divergence_of_m_eff() {
    // Σ_j RFD(e_j) is Σ_j ∂_j M_eff[:, j] to O(δ²); against central differences of the dense
    // M_eff with a step of 1e-5 a (truncation ~1e-10 relative, round-off ~1e-11/1e-5).
    for (planar, wall) in [(false, false), (false, true), (true, false), (true, true)] {
        let sys = scene(planar, wall);
        let pos = positions();
        let y = sys.state_from_positions(&pos).unwrap();
        let n = y.len();
        let mut rfd = vec![0.0; n];
        for j in 0..n {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let col = rfd_divergence(&sys, &y, &e, 1e-4).unwrap();
            for i in 0..n {
                rfd[i] += col[i];
            }
        }
        let h = 1e-5 * 0.05;
        let mut fd = vec![0.0; n];
        let mut p = Vec::new();
        for j in 0..n {
            let (mut yp, mut ym) = (y.clone(), y.clone());
            yp[j] += h;
            ym[j] -= h;
            sys.positions_from_state(&yp, &mut p).unwrap();
            let mp = sys.effective_mobility(&p).unwrap();
            sys.positions_from_state(&ym, &mut p).unwrap();
            let mm = sys.effective_mobility(&p).unwrap();
            for i in 0..n {
                fd[i] += (mp[(i, j)] - mm[(i, j)]) / (2.0 * h);
            }
        }
        let scale = max_abs(&fd);
        let diff: Vec<f64> = rfd.iter().zip(&fd).map(|(a, b)| a - b).collect();
        assert!(scale > 0.0, "planar {planar} wall {wall}: zero divergence");
        assert!(
            max_abs(&diff) <= 1e-5 * scale,
            "planar {planar} wall {wall}: {:e} of {:e}",
            max_abs(&diff),
            scale
        );
    }
}

#[test]
fn theta_half_keeps_the_stationary_variance_of_a_stiff_mode() {
    // x_{n+1} = x_n + (−hλ x_n + sqrt(2 D h) W)/(1 + θ hλ): for θ = ½ the stationary variance
    // is D/λ for every hλ (module docs), for θ = 1 it is D/λ/(1 + hλ/2).
    for (theta, hl) in [(0.5, 0.1), (0.5, 10.0), (0.5, 1000.0), (1.0, 10.0)] {
        let (d, lambda): (f64, f64) = (1.0, 1.0);
        let h = hl / lambda;
        let g = 1.0 / (1.0 + theta * h * lambda);
        let a = 1.0 - h * lambda * g;
        let b2 = 2.0 * d * h * g * g;
        let var = b2 / (1.0 - a * a);
        let expect = if theta == 0.5 {
            d / lambda
        } else {
            d / lambda / (1.0 + 0.5 * h * lambda)
        };
        assert!((var - expect).abs() <= 1e-12 * expect, "θ {theta} hλ {hl}");
    }
}

#[test]
fn bad_options_are_named() {
    let sys = scene(false, false);
    let ok = BrownianOptions {
        kt: 1e-3,
        dt: 1e-3,
        ..BrownianOptions::default()
    };
    for (opts, name) in [
        (BrownianOptions { kt: -1.0, ..ok }, "kT"),
        (BrownianOptions { kt: 0.0, ..ok }, "kT"),
        (BrownianOptions { dt: 0.0, ..ok }, "dt"),
        (BrownianOptions { dt: f64::NAN, ..ok }, "dt"),
        (BrownianOptions { theta: 0.2, ..ok }, "theta"),
        (
            BrownianOptions {
                rfd_delta: 1.0,
                ..ok
            },
            "rfd_delta",
        ),
    ] {
        match Brownian::new(&sys, opts, 0) {
            Err(FiberError::InvalidArgument { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn an_unstable_step_is_named_and_the_stream_resumes_exactly() {
    let sys = scene(false, false);
    let y0 = sys.state_from_positions(&positions()).unwrap();
    let opts = BrownianOptions {
        kt: 1e-2,
        dt: 1e-4,
        seed: 3,
        ..BrownianOptions::default()
    };
    // A huge step far from the obstacle (its contact would hold the beads): refused, naming
    // dt, the state left as it was.
    let far: Vec<f64> = y0
        .iter()
        .enumerate()
        .map(|(i, v)| if i % 3 == 1 { v + 1.0 } else { *v })
        .collect();
    let mut bm = Brownian::new(&sys, BrownianOptions { dt: 10.0, ..opts }, 0).unwrap();
    let mut y = far.clone();
    match bm.step(&mut y, 0.0, 10.0) {
        Err(FiberError::InvalidArgument { name, .. }) => assert_eq!(name, "dt"),
        other => panic!("{other:?}"),
    }
    assert_eq!(y, far, "a refused step leaves the state");
    // Four steps in one go, or two, then two more from the saved stream state.
    let mut a = Brownian::new(&sys, opts, 0).unwrap();
    let mut ya = y0.clone();
    for k in 0..4 {
        a.step(&mut ya, k as f64 * 1e-4, 1e-4).unwrap();
    }
    let mut b = Brownian::new(&sys, opts, 0).unwrap();
    let mut yb = y0.clone();
    for k in 0..2 {
        b.step(&mut yb, k as f64 * 1e-4, 1e-4).unwrap();
    }
    let state = b.rng_state();
    let mut c = Brownian::new(&sys, opts, state.word_pos).unwrap();
    for k in 2..4 {
        c.step(&mut yb, k as f64 * 1e-4, 1e-4).unwrap();
    }
    assert_eq!(ya, yb);
    assert_ne!(ya, y0);
}
