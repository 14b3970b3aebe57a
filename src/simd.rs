//! The one place that chooses a SIMD path: CPU detection (once), the `FIBERRS_ISA` override,
//! the lane arithmetic the kernels are written in ([`Num`]: `f64` for the portable path, the
//! AVX2 and AVX-512 registers of [`x86`] for the hand-written ones) and the intrinsics the
//! kernels share.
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

/// Lane-wise arithmetic shared by the scalar (portable) and the vector kernels, so that a
/// formula is written once (the wall's coefficients, for one): `f64` (one lane, `a b + c`
/// unfused, as the portable path computes it) and, on x86_64, the registers [`x86::V4`] and
/// [`x86::V8`] (`a b + c` fused).
pub(crate) trait Num:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Neg<Output = Self>
{
    /// `a b + c`.
    fn fma(a: Self, b: Self, c: Self) -> Self;
    /// `x` in every lane of a value of this type (`self` is only the witness that this type's
    /// CPU features are available; its lanes are not read).
    fn splat(self, x: f64) -> Self;
}

impl Num for f64 {
    #[inline(always)]
    fn fma(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
    #[inline(always)]
    fn splat(self, x: f64) -> f64 {
        x
    }
}

/// Intrinsics helpers shared by the kernels of several modules, and the register types
/// [`x86::V4`] (AVX2 + FMA, 4 lanes) and [`x86::V8`] (AVX-512F, 8 lanes) the hand-written
/// kernels are generic over ([`x86::Lanes`]).
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use std::arch::x86_64::*;
    use std::ops::{Add, Mul, Neg, Sub};

    use super::Num;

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

    /// A register of f64 lanes and its lane mask: what the generic hand-written kernels need
    /// beyond [`Num`]. A value of an implementing type exists only where its CPU features are
    /// available: every constructor ([`Lanes::splat_new`], [`Lanes::load`]) is `unsafe` with
    /// that contract, so the safe methods on values may use the features.
    pub(crate) trait Lanes: Num {
        /// Number of f64 lanes.
        const LANES: usize;
        /// A lane mask.
        type Mask: Copy;
        /// `x` in every lane.
        ///
        /// # Safety
        /// The CPU features of this type are available.
        unsafe fn splat_new(x: f64) -> Self;
        /// Lanes `p[0 .. LANES]`.
        ///
        /// # Safety
        /// The CPU features of this type are available and `p` is valid for `LANES` reads.
        unsafe fn load(p: *const f64) -> Self;
        /// Stores the lanes at `p[0 .. LANES]`.
        ///
        /// # Safety
        /// `p` is valid for `LANES` writes.
        unsafe fn store(self, p: *mut f64);
        /// `1/√x` per lane (within a few ulp).
        fn inv_sqrt(self) -> Self;
        /// Lanes where `self ≤ other` (ordered, quiet).
        fn le(self, other: Self) -> Self::Mask;
        /// The lanes of `self` in `m`, zero elsewhere.
        fn keep(self, m: Self::Mask) -> Self;
        /// The sum of the lanes, in a fixed order.
        fn sum(self) -> f64;
        /// The mask whose lane `l` is bit `l` of `bits` (bits beyond `LANES` ignored).
        fn mask(self, bits: u8) -> Self::Mask;
        /// The bits of a mask (lane `l` in bit `l`).
        fn bits(m: Self::Mask) -> u8;
        /// `b` and not `a`, lane-wise.
        fn and_not(a: Self::Mask, b: Self::Mask) -> Self::Mask;
        /// `a` and `b`, lane-wise.
        fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    }

    /// Implements the operators of a register type from its intrinsics.
    macro_rules! operators {
        ($t:ident, $add:ident, $sub:ident, $mul:ident, $xor:ident, $set1:ident) => {
            impl Add for $t {
                type Output = $t;
                #[inline(always)]
                fn add(self, o: $t) -> $t {
                    // SAFETY: a value of this type exists only where its features are
                    // available (trait `Lanes`).
                    $t(unsafe { $add(self.0, o.0) })
                }
            }
            impl Sub for $t {
                type Output = $t;
                #[inline(always)]
                fn sub(self, o: $t) -> $t {
                    // SAFETY: as in `add`.
                    $t(unsafe { $sub(self.0, o.0) })
                }
            }
            impl Mul for $t {
                type Output = $t;
                #[inline(always)]
                fn mul(self, o: $t) -> $t {
                    // SAFETY: as in `add`.
                    $t(unsafe { $mul(self.0, o.0) })
                }
            }
            impl Neg for $t {
                type Output = $t;
                #[inline(always)]
                fn neg(self) -> $t {
                    // SAFETY: as in `add`.
                    $t(unsafe { $xor(self.0, $set1(-0.0)) })
                }
            }
        };
    }

    /// Four f64 lanes in an AVX2 register (AVX2 + FMA available wherever a value exists).
    #[derive(Clone, Copy)]
    pub(crate) struct V4(__m256d);

    operators!(
        V4,
        _mm256_add_pd,
        _mm256_sub_pd,
        _mm256_mul_pd,
        _mm256_xor_pd,
        _mm256_set1_pd
    );

    impl Num for V4 {
        #[inline(always)]
        fn fma(a: V4, b: V4, c: V4) -> V4 {
            // SAFETY: a value of V4 exists only where AVX2 and FMA are available.
            V4(unsafe { _mm256_fmadd_pd(a.0, b.0, c.0) })
        }
        #[inline(always)]
        fn splat(self, x: f64) -> V4 {
            // SAFETY: as above.
            V4(unsafe { _mm256_set1_pd(x) })
        }
    }

    impl Lanes for V4 {
        const LANES: usize = 4;
        type Mask = __m256d;
        #[inline(always)]
        unsafe fn splat_new(x: f64) -> V4 {
            // SAFETY: AVX2 available (the caller's contract).
            V4(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> V4 {
            // SAFETY: AVX2 available and `p` valid for 4 reads (the caller's contract).
            V4(unsafe { _mm256_loadu_pd(p) })
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            // SAFETY: AVX2 available (a value exists); `p` valid for 4 writes (the contract).
            unsafe { _mm256_storeu_pd(p, self.0) }
        }
        /// `1/√x` as `vsqrtpd` then `vdivpd` (a correctly rounded square root, then a
        /// correctly rounded division: within 1 ulp; AVX2 has no f64 estimate). Both run on
        /// the divider, beside the pipes that take the rest of the kernels.
        #[inline(always)]
        fn inv_sqrt(self) -> V4 {
            // SAFETY: a value of V4 exists only where AVX2 and FMA are available.
            V4(unsafe { _mm256_div_pd(_mm256_set1_pd(1.0), _mm256_sqrt_pd(self.0)) })
        }
        #[inline(always)]
        fn le(self, o: V4) -> __m256d {
            // SAFETY: as above.
            unsafe { _mm256_cmp_pd::<_CMP_LE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn keep(self, m: __m256d) -> V4 {
            // SAFETY: as above.
            V4(unsafe { _mm256_and_pd(self.0, m) })
        }
        #[inline(always)]
        fn sum(self) -> f64 {
            // SAFETY: as above.
            unsafe {
                let lo = _mm256_castpd256_pd128(self.0);
                let hi = _mm256_extractf128_pd::<1>(self.0);
                let s = _mm_add_pd(lo, hi);
                _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)))
            }
        }
        #[inline(always)]
        fn mask(self, bits: u8) -> __m256d {
            // SAFETY: as above.
            unsafe {
                let lane = _mm256_set_epi64x(8, 4, 2, 1);
                let set = _mm256_and_si256(_mm256_set1_epi64x(i64::from(bits)), lane);
                _mm256_castsi256_pd(_mm256_cmpeq_epi64(set, lane))
            }
        }
        #[inline(always)]
        fn bits(m: __m256d) -> u8 {
            // SAFETY: a mask of V4 is only made from values of V4 (AVX2 available).
            unsafe { _mm256_movemask_pd(m) as u8 }
        }
        #[inline(always)]
        fn and_not(a: __m256d, b: __m256d) -> __m256d {
            // SAFETY: as above.
            unsafe { _mm256_andnot_pd(a, b) }
        }
        #[inline(always)]
        fn and(a: __m256d, b: __m256d) -> __m256d {
            // SAFETY: as above.
            unsafe { _mm256_and_pd(a, b) }
        }
    }

    /// Eight f64 lanes in an AVX-512 register (AVX-512F, AVX2 and FMA available wherever a
    /// value exists).
    #[derive(Clone, Copy)]
    pub(crate) struct V8(__m512d);

    /// `a ^ b` bitwise by the integer xor (`_mm512_xor_pd` needs AVX-512DQ, this only
    /// AVX-512F).
    ///
    /// # Safety
    /// AVX-512F available.
    #[inline(always)]
    unsafe fn xor_512(a: __m512d, b: __m512d) -> __m512d {
        // SAFETY: AVX-512F available (the caller's contract).
        unsafe {
            _mm512_castsi512_pd(_mm512_xor_si512(
                _mm512_castpd_si512(a),
                _mm512_castpd_si512(b),
            ))
        }
    }

    operators!(
        V8,
        _mm512_add_pd,
        _mm512_sub_pd,
        _mm512_mul_pd,
        xor_512,
        _mm512_set1_pd
    );

    impl Num for V8 {
        #[inline(always)]
        fn fma(a: V8, b: V8, c: V8) -> V8 {
            // SAFETY: a value of V8 exists only where AVX-512F (and FMA) is available.
            V8(unsafe { _mm512_fmadd_pd(a.0, b.0, c.0) })
        }
        #[inline(always)]
        fn splat(self, x: f64) -> V8 {
            // SAFETY: as above.
            V8(unsafe { _mm512_set1_pd(x) })
        }
    }

    impl Lanes for V8 {
        const LANES: usize = 8;
        type Mask = __mmask8;
        #[inline(always)]
        unsafe fn splat_new(x: f64) -> V8 {
            // SAFETY: AVX-512F available (the caller's contract).
            V8(unsafe { _mm512_set1_pd(x) })
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> V8 {
            // SAFETY: AVX-512F available and `p` valid for 8 reads (the caller's contract).
            V8(unsafe { _mm512_loadu_pd(p) })
        }
        #[inline(always)]
        unsafe fn store(self, p: *mut f64) {
            // SAFETY: AVX-512F available (a value exists); `p` valid for 8 writes.
            unsafe { _mm512_storeu_pd(p, self.0) }
        }
        /// `1/√x` by [`inv_sqrt_512`].
        #[inline(always)]
        fn inv_sqrt(self) -> V8 {
            // SAFETY: a value of V8 exists only where AVX-512F, AVX2 and FMA are available.
            V8(unsafe { inv_sqrt_512(self.0) })
        }
        #[inline(always)]
        fn le(self, o: V8) -> __mmask8 {
            // SAFETY: as above.
            unsafe { _mm512_cmp_pd_mask::<_CMP_LE_OQ>(self.0, o.0) }
        }
        #[inline(always)]
        fn keep(self, m: __mmask8) -> V8 {
            // SAFETY: as above.
            V8(unsafe { _mm512_maskz_mov_pd(m, self.0) })
        }
        #[inline(always)]
        fn sum(self) -> f64 {
            // SAFETY: as above.
            unsafe { _mm512_reduce_add_pd(self.0) }
        }
        #[inline(always)]
        fn mask(self, bits: u8) -> __mmask8 {
            bits
        }
        #[inline(always)]
        fn bits(m: __mmask8) -> u8 {
            m
        }
        #[inline(always)]
        fn and_not(a: __mmask8, b: __mmask8) -> __mmask8 {
            !a & b
        }
        #[inline(always)]
        fn and(a: __mmask8, b: __mmask8) -> __mmask8 {
            a & b
        }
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
