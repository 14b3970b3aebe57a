//! The integrator's dense LU (`linalg.rs`).

use fiberrs::linalg::DenseLu;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Largest entry-wise difference between a solution and the exact one.
fn max_error(got: &[f64], exact: &[f64]) -> f64 {
    got.iter()
        .zip(exact)
        .map(|(g, e)| (g - e).abs())
        .fold(0.0, f64::max)
}

#[test]
fn lu_solves_random_systems_including_ones_that_need_pivoting() {
    let mut rng = SmallRng::seed_from_u64(9);
    for &n in &[1usize, 2, 5, 64, 130] {
        let mut a: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        if n > 1 {
            a[0] = 0.0; // a zero leading pivot forces a row exchange
        }
        let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b = product(&a, &x, n);
        let lu = DenseLu::factor(&a, n).unwrap();
        let got = lu.solve(&b).unwrap();
        let err = max_error(&got, &x);
        assert!(err < 1e-9, "n = {n}: error {err}");
    }
}

#[test]
fn lu_rejects_bad_input() {
    assert!(DenseLu::factor(&[1.0, 2.0, 3.0], 2).is_err());
    assert!(DenseLu::factor(&[1.0, f64::NAN, 0.0, 1.0], 2).is_err());
    let lu = DenseLu::factor(&[2.0, 0.0, 0.0, 4.0], 2).unwrap();
    assert!(lu.solve(&[1.0]).is_err());
    assert_eq!(lu.solve(&[2.0, 4.0]).unwrap(), vec![1.0, 1.0]);
}

/// Runs `f` in a rayon pool of `threads` threads.
fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// Whether two vectors are the same bits.
fn same_bits(p: &[f64], q: &[f64]) -> bool {
    p.iter().zip(q).all(|(a, b)| a.to_bits() == b.to_bits())
}

/// `A x` for the row-major `n × n` matrix `a`.
fn product(a: &[f64], x: &[f64], n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
        .collect()
}

/// A random diagonally dominant-ish system of order `n` and its exact solution.
fn system(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut a: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    for i in 0..n {
        a[i * n + i] += 4.0;
    }
    let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let b = product(&a, &x, n);
    (a, x, b)
}

/// From `PARALLEL_FACTOR_MIN` (384) the LU runs in parallel with a fixed task count: it must
/// solve as accurately as the sequential one, and give the same bits whatever the size of the
/// rayon pool it runs in (1 thread or 3), as every result of the core does.
#[test]
fn parallel_lu_is_accurate_and_bit_identical_for_any_pool_size() {
    let n = 700;
    let (a, x, b) = system(n, 11);
    let solve_in = |threads: usize| {
        in_pool(threads, || {
            DenseLu::factor(&a, n).unwrap().solve(&b).unwrap()
        })
    };
    let one = solve_in(1);
    let three = solve_in(3);
    assert!(
        same_bits(&one, &three),
        "the parallel LU's solution depends on the pool size"
    );
    let err = max_error(&one, &x);
    assert!(err < 1e-10, "error {err}");
}

/// The Newton matrix's factorization (`DenseLu::factor_newton`) is double precision below
/// `SINGLE_PRECISION_MIN` (768) and single precision from it. Single-precision factors solve
/// to at most about `n ε₃₂ κ` (ε₃₂ = 6e-8; this system's off-diagonal entries are scaled by
/// `1/√n`, so its eigenvalues lie within about 0.6 of 4 and `κ < 2`): a Newton iteration's
/// correction, not its residual, so that suffices. The solution is the same bits for any pool
/// size, and it is refined to double precision by a few iterations of `x += A⁻¹ (b − A x)`
/// (what the Newton iterations do with their double-precision residuals).
#[test]
fn newton_factorization_is_single_precision_for_large_matrices_and_refines_to_double() {
    use faer::Mat;
    for (n, single) in [(128usize, false), (767, false), (768, true)] {
        let (mut a, x, _) = system(n, 5);
        let scale = 1.0 / (n as f64).sqrt();
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    a[i * n + j] *= scale;
                }
            }
        }
        let b = product(&a, &x, n);
        let mat = Mat::<f64>::from_fn(n, n, |i, j| a[i * n + j]);
        let solve_in = |threads: usize| {
            in_pool(threads, || {
                let lu = DenseLu::factor_newton(mat.as_ref(), None);
                (lu.is_single(), lu.solve(&b).unwrap())
            })
        };
        let (is_single, one) = solve_in(1);
        let (_, three) = solve_in(3);
        assert_eq!(is_single, single, "n = {n}");
        assert!(
            same_bits(&one, &three),
            "n = {n}: the solution depends on the pool size"
        );
        let err = max_error(&one, &x);
        let bound = if single { 1e-4 } else { 1e-10 };
        assert!(err < bound, "n = {n}: error {err}");
        if single {
            assert!(err > 1e-12, "n = {n}: error {err} is not single precision");
            let lu = DenseLu::factor_newton(mat.as_ref(), None);
            let mut xk = one.clone();
            for _ in 0..4 {
                let ax = product(&a, &xk, n);
                let r: Vec<f64> = b.iter().zip(&ax).map(|(bi, axi)| bi - axi).collect();
                let d = lu.solve(&r).unwrap();
                xk.iter_mut().zip(&d).for_each(|(v, dv)| *v += dv);
            }
            let refined = max_error(&xk, &x);
            assert!(refined < 1e-12, "n = {n}: refined error {refined}");
        }
    }
}
