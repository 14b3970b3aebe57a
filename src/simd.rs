//! The one place that chooses a SIMD path: CPU detection (once), the `FIBERRS_ISA` override,
//! the arithmetic of each compiled version and the intrinsics the kernels share.
//!
//! Every vector kernel of the crate (free-space RPY, the wall correction, the in-plane
//! reduction, the packed symmetric product, the LU substitution, the system's column scaling)
//! dispatches on an [`Isa`].
//! The kernels' public entry points use [`active`]; their `*_on` twins take the [`Isa`]
//! explicitly, so that one process (a test) can run every path its CPU supports and compare
//! them with [`Isa::Portable`].
//!
//! `FIBERRS_ISA=portable|avx2|avx512` (read once, at the first use) selects a path below the
//! best one the CPU has, e.g. to run the portable path on a machine with AVX-512. A value that
//! is not one of these names, or names a path this CPU cannot run, is an error
//! ([`isa_from_env`]), reported by every fallible entry point that builds a scene or a
//! mobility (and by the Python bindings as `InvalidArgumentError`); it is never clamped.

use std::sync::OnceLock;

use crate::error::{FiberError, Result};

/// A compiled version of the vector kernels.
///
/// A value other than [`Isa::Portable`] may only reach a kernel when the CPU supports it
/// ([`Isa::supported`]); the `*_on` entry points check it.
/// Ordered by the features they need (each needs those of the ones before).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// Plain Rust, any CPU (what the compiler makes of it for the target's base features).
    Portable,
    /// x86_64 with AVX2 and FMA.
    Avx2,
    /// x86_64 with AVX-512F (and AVX2 and FMA).
    Avx512,
}

impl Isa {
    /// Every version, from the most portable.
    pub const ALL: [Isa; 3] = [Isa::Portable, Isa::Avx2, Isa::Avx512];

    /// The name `FIBERRS_ISA` and `fiberrs._core.isa()` use: `portable`, `avx2`, `avx512`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// The version named `name` (as [`Isa::name`] writes it), if any.
    pub fn from_name(name: &str) -> Option<Isa> {
        Isa::ALL.into_iter().find(|isa| isa.name() == name)
    }

    /// Whether this CPU runs this version.
    pub fn supported(self) -> bool {
        self <= detected()
    }

    /// The versions this CPU runs, from the most portable ([`Isa::Portable`] always).
    pub fn available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|isa| isa.supported()).collect()
    }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The best version this CPU runs (detected once).
pub fn detected() -> Isa {
    static DETECTED: OnceLock<Isa> = OnceLock::new();
    *DETECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 =
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
            if avx2 && std::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if avx2 {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    })
}

/// The version named by `value` (a `FIBERRS_ISA` value), if this CPU runs it; else the error
/// naming `FIBERRS_ISA`, the value and the values this machine allows.
pub fn parse_isa(value: &str) -> Result<Isa> {
    let allowed = || {
        Isa::available()
            .iter()
            .map(|isa| isa.name())
            .collect::<Vec<_>>()
            .join(", ")
    };
    match Isa::from_name(value.trim()) {
        Some(isa) if isa.supported() => Ok(isa),
        Some(isa) => Err(FiberError::invalid(
            "FIBERRS_ISA",
            format!(
                "this CPU cannot run {isa:?}; this machine allows {}, got {value:?}",
                allowed()
            ),
        )),
        None => Err(FiberError::invalid(
            "FIBERRS_ISA",
            format!(
                "must be one of portable, avx2, avx512 (this machine allows {}), got {value:?}",
                allowed()
            ),
        )),
    }
}

/// The version the kernels use: `FIBERRS_ISA` if set (read once), else [`detected`]. An
/// invalid value is an error ([`parse_isa`]), the same at every call.
pub fn isa_from_env() -> Result<Isa> {
    static FROM_ENV: OnceLock<Result<Isa>> = OnceLock::new();
    FROM_ENV
        .get_or_init(|| match std::env::var("FIBERRS_ISA") {
            Ok(value) if value.is_empty() => Ok(detected()),
            Ok(value) => parse_isa(&value),
            Err(std::env::VarError::NotPresent) => Ok(detected()),
            Err(std::env::VarError::NotUnicode(value)) => Err(FiberError::invalid(
                "FIBERRS_ISA",
                format!("must be one of portable, avx2, avx512, got the non-UTF-8 value {value:?}"),
            )),
        })
        .clone()
}

/// The version the kernels' default entry points use: [`isa_from_env`]. Where that is an error
/// (which every scene and mobility constructor reports first), [`Isa::Portable`].
#[inline]
pub fn active() -> Isa {
    static ACTIVE: OnceLock<Isa> = OnceLock::new();
    *ACTIVE.get_or_init(|| isa_from_env().unwrap_or(Isa::Portable))
}

/// Panics unless this CPU runs `isa` (the guard of the `*_on` entry points, which would
/// otherwise execute instructions the CPU lacks).
#[inline]
#[track_caller]
pub(crate) fn assert_supported(isa: Isa) {
    assert!(isa.supported(), "this CPU cannot run the {isa} kernels");
}

/// Arithmetic of one compiled version of a generic kernel: `1/√x` per lane group and `a b + c`.
pub(crate) trait Arith {
    /// `1/√x` per lane.
    ///
    /// # Safety
    /// The CPU features the implementation names are available.
    unsafe fn inv_sqrt(x: &[f64; 8]) -> [f64; 8];
    /// `a b + c` (fused where the implementation says so).
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

/// Any CPU: `1/√x` by a square root and a division, `a b + c` unfused (a fused multiply-add
/// without hardware FMA would be a slow library call).
pub(crate) struct Plain;

impl Arith for Plain {
    #[inline(always)]
    unsafe fn inv_sqrt(x: &[f64; 8]) -> [f64; 8] {
        x.map(|v| 1.0 / v.sqrt())
    }
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// AVX2 + FMA: `1/√x` as [`Plain`] (`vsqrtpd`, `vdivpd`), `a b + c` fused.
#[cfg(target_arch = "x86_64")]
pub(crate) struct Fused;

#[cfg(target_arch = "x86_64")]
impl Arith for Fused {
    #[inline(always)]
    unsafe fn inv_sqrt(x: &[f64; 8]) -> [f64; 8] {
        x.map(|v| 1.0 / v.sqrt())
    }
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// AVX-512F: `1/√x` by [`x86::inv_sqrt_512`] (the `vrsqrt14pd` estimate refined to a few ulp);
/// `a b + c` fused.
#[cfg(target_arch = "x86_64")]
pub(crate) struct Rsqrt14;

#[cfg(target_arch = "x86_64")]
impl Arith for Rsqrt14 {
    /// # Safety
    /// AVX-512F available.
    #[inline(always)]
    unsafe fn inv_sqrt(x: &[f64; 8]) -> [f64; 8] {
        use std::arch::x86_64::*;
        let mut out = [0.0; 8];
        // SAFETY: AVX-512F (with AVX2 and FMA, which every AVX-512F CPU has) is available
        // (the caller's contract); both arrays hold 8 f64.
        unsafe {
            let y = x86::inv_sqrt_512(_mm512_loadu_pd(x.as_ptr()));
            _mm512_storeu_pd(out.as_mut_ptr(), y);
        }
        out
    }
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// Intrinsics helpers shared by the kernels of several modules.
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use std::arch::x86_64::*;

    /// `1/√x` per lane: the 14-bit estimate `y₀ = vrsqrt14pd(x)` (relative error < 2⁻¹⁴), then
    /// with `e = 1 − x y₀²`, `y₀ (1 + e/2 + 3e²/8 + 5e³/16)` (truncation `35e⁴/128 < 1e-16`: a
    /// few ulp). The free-space and the wall AVX-512 kernels' reciprocal square root.
    #[inline]
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(crate) fn inv_sqrt_512(x: __m512d) -> __m512d {
        let y0 = _mm512_rsqrt14_pd(x);
        let e = _mm512_fnmadd_pd(x, _mm512_mul_pd(y0, y0), _mm512_set1_pd(1.0));
        let poly = _mm512_fmadd_pd(
            _mm512_fmadd_pd(e, _mm512_set1_pd(5.0 / 16.0), _mm512_set1_pd(3.0 / 8.0)),
            e,
            _mm512_set1_pd(0.5),
        );
        _mm512_fmadd_pd(_mm512_mul_pd(y0, e), poly, y0)
    }
}

/// Defines a portable kernel `fn $name` (inlined into its callers) and, on x86_64, its AVX2 +
/// FMA compilation `fn $avx` (the same body compiled with those features; calling it is
/// `unsafe` where the CPU lacks them).
macro_rules! multiversion {
    ($(#[$m:meta])* fn $name:ident / $avx:ident ( $($arg:ident : $ty:ty),* ) -> $ret:ty $body:block) => {
        $(#[$m])*
        #[inline(always)]
        fn $name($($arg: $ty),*) -> $ret $body

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        #[allow(clippy::too_many_arguments)]
        fn $avx($($arg: $ty),*) -> $ret {
            $name($($arg),*)
        }
    };
}
pub(crate) use multiversion;

/// Helpers of the kernel tests: configurations in every RPY regime and the comparison bound.
#[cfg(test)]
pub(crate) mod testing {
    /// Deterministic pseudo-random numbers in [0, 1).
    pub(crate) fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// `n` polydisperse beads (radii 0.05–1.55) in a cube dense enough that most pairs overlap
    /// or nest, plus pairs placed on purpose in each regime: far (`r > a_i + a_j`),
    /// overlapping (`|a_i − a_j| < r ≤ a_i + a_j`), one inside the other (`r ≤ |a_i − a_j|`)
    /// and coincident centres. Returns flat 3n positions and n radii.
    pub(crate) fn regimes(n: usize, spread: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let mut st = seed;
        let side = (n as f64).cbrt() * spread;
        let mut pos: Vec<f64> = (0..3 * n).map(|_| side * lcg(&mut st)).collect();
        let radii: Vec<f64> = (0..n).map(|_| 0.05 + 1.5 * lcg(&mut st)).collect();
        for i in (3..n).step_by(4) {
            let j = i - 3;
            let (ai, aj) = (radii[i], radii[j]);
            // 0: coincident, 1: nested, 2: overlapping, 3: far.
            let r = match (i / 4) % 4 {
                0 => 0.0,
                1 => 0.5 * (ai - aj).abs(),
                2 => (ai - aj).abs() + 0.5 * (ai + aj - (ai - aj).abs()),
                _ => 1.5 * (ai + aj),
            };
            let dir = [lcg(&mut st) - 0.5, lcg(&mut st) - 0.5, lcg(&mut st) - 0.5];
            let norm = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2])
                .sqrt()
                .max(1e-12);
            for c in 0..3 {
                pos[3 * i + c] = pos[3 * j + c] + r * dir[c] / norm;
            }
        }
        (pos, radii)
    }

    /// Asserts `|u − reference| ≤ ulps · ε · scale` entry by entry, with `scale` the largest
    /// `|reference|` (the vector kernels sum the same terms in another order, and AVX-512's
    /// `1/r` is within a few ulp of the division: each entry is a sum of O(n) terms each no
    /// larger than `scale`).
    pub(crate) fn assert_close(what: &str, u: &[f64], reference: &[f64], ulps: f64) {
        assert_eq!(u.len(), reference.len(), "{what}: lengths");
        let scale = reference.iter().map(|v| v.abs()).fold(1e-300, f64::max);
        let bound = ulps * f64::EPSILON * scale;
        for (r, (a, b)) in u.iter().zip(reference).enumerate() {
            assert!(
                (a - b).abs() <= bound,
                "{what}, entry {r}: {a} vs {b} (|Δ| = {:e} > {bound:e} = {ulps} ulp of {scale:e})",
                (a - b).abs()
            );
        }
    }

    /// Runs `f` on rayon pools of 1, 2 and 4 threads and asserts the results bit-identical.
    pub(crate) fn same_on_any_threads(what: &str, f: impl Fn() -> Vec<f64> + Sync) -> Vec<f64> {
        let runs: Vec<Vec<f64>> = [1, 2, 4]
            .into_iter()
            .map(|t| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .expect("a rayon pool")
                    .install(&f)
            })
            .collect();
        for (k, run) in runs.iter().enumerate().skip(1) {
            assert!(
                run.iter()
                    .zip(&runs[0])
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{what}: {} threads differ from 1",
                [1, 2, 4][k]
            );
        }
        runs.into_iter().next().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_values_name_the_variable() {
        for isa in Isa::ALL {
            assert_eq!(Isa::from_name(isa.name()), Some(isa));
        }
        assert!(Isa::available().contains(&Isa::Portable));
        assert_eq!(parse_isa("portable"), Ok(Isa::Portable));
        let err = parse_isa("sse9").unwrap_err().to_string();
        assert!(
            err.starts_with("FIBERRS_ISA: must be one of portable, avx2, avx512")
                && err.contains("\"sse9\"")
                && err.contains("this machine allows portable"),
            "{err}"
        );
        for isa in Isa::ALL {
            assert_eq!(parse_isa(isa.name()).is_ok(), isa.supported());
        }
    }
}
