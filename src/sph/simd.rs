//! Eight f64 lanes for the pair loops, and the `Real` trait that lets one
//! definition of a kernel or pair term serve both a scalar f64 (tests, diagnostics)
//! and a block of eight candidates (the passes).
//!
//! On a CPU with AVX-512 (the build compiles for the native CPU, `.cargo/config.toml`)
//! [`F64x8`] is one 512-bit register and a [`M8`] one mask register: loads past the
//! end of a range are masked (no padding copy, no fault), the j-side additions of the
//! half-list passes are masked read-modify-writes, and the arithmetic runs on full
//! 512-bit vectors (the compiler's auto-vectoriser, tuned for these CPUs, stops at
//! 256 bits; measured in docs/performance.md). On a CPU with AVX2 and FMA but not
//! AVX-512 an [`F64x8`] is two 256-bit registers and a [`M8`] their all-ones lanes
//! with the bits beside them: full blocks take plain loads and stores, partial ones
//! `vmaskmovpd` (no fault past the end, other indices untouched). The plain arrays
//! that were here before for these CPUs left the masked loads as a branch per lane
//! and the pair passes three times slower (32³ step 81.7 → 27.4 ms, `cargo bench
//! --bench engine -- av/step/paper_method`, 2026-12-18). Elsewhere both are plain
//! arrays whose loops the auto-vectoriser handles. Lane arithmetic is IEEE in both (no approximate square
//! roots or reciprocals); horizontal sums add the lanes in one fixed order per build,
//! so results do not depend on the thread count.

use std::ops::{Add, BitAnd, Div, Mul, Neg, Sub};

/// Lanes per block.
pub const LANES: usize = 8;

/// Arithmetic shared by f64 and [`F64x8`]: what kernels and pair terms need.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    type Mask: Copy;
    fn splat(x: f64) -> Self;
    /// The smallest positive normal number of the lane type (guards divisions by
    /// squared distances that may be zero); f64's unless the lane type is narrower.
    #[inline(always)]
    fn tiny() -> Self {
        Self::splat(f64::MIN_POSITIVE)
    }
    fn sqrt(self) -> Self;
    /// Rounded to the nearest integer, ties to even.
    fn round_even(self) -> Self;
    fn min(self, o: Self) -> Self;
    /// self · a + b, rounded once (a fused multiply–add) where the build's CPU has
    /// FMA, else rounded after the product and after the sum. One instruction
    /// instead of two, and half the latency, in the pair loops' chains.
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// Lanes where self < o.
    fn lt(self, o: Self) -> Self::Mask;
    /// Lanes where self > o.
    fn gt(self, o: Self) -> Self::Mask;
    /// a where the mask is set, else b.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
}

impl Real for f64 {
    type Mask = bool;
    #[inline(always)]
    fn splat(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn round_even(self) -> f64 {
        self.round_ties_even()
    }
    #[inline(always)]
    fn min(self, o: f64) -> f64 {
        f64::min(self, o)
    }
    #[inline(always)]
    fn mul_add(self, a: f64, b: f64) -> f64 {
        fma64(self, a, b)
    }
    #[inline(always)]
    fn lt(self, o: f64) -> bool {
        self < o
    }
    #[inline(always)]
    fn gt(self, o: f64) -> bool {
        self > o
    }
    #[inline(always)]
    fn select(m: bool, a: f64, b: f64) -> f64 {
        if m {
            a
        } else {
            b
        }
    }
}

/// self · a + b: fused where the CPU has FMA (one rounding), else two roundings
/// (a software fused multiply–add would cost more than the pass it sits in).
#[inline(always)]
pub fn fma64(x: f64, a: f64, b: f64) -> f64 {
    if cfg!(target_feature = "fma") {
        f64::mul_add(x, a, b)
    } else {
        x * a + b
    }
}

/// As [`fma64`], in f32.
#[inline(always)]
pub fn fma32(x: f32, a: f32, b: f32) -> f32 {
    if cfg!(target_feature = "fma") {
        f32::mul_add(x, a, b)
    } else {
        x * a + b
    }
}

/// A block type of the pair passes: [`F64x8`] (default) or `simd32::F32x16`
/// (`particles.precision = "mixed"`). Per-particle arrays hold `Elem`; masks come
/// from a block's lane bits; lane sums are returned in f64.
/// The element type of the per-particle arrays a block type reads (f64 or f32).
pub trait Scalar: Copy + Default + Send + Sync + std::ops::AddAssign + 'static {
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
}

impl Scalar for f64 {
    #[inline(always)]
    fn from_f64(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}

impl Scalar for f32 {
    /// Rounded to nearest.
    #[inline(always)]
    fn from_f64(x: f64) -> f32 {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
}

pub trait Lanes: Real<Mask: BitAnd<Output = <Self as Real>::Mask>> + Send + Sync {
    type Elem: Scalar;
    /// Lanes per block.
    const N: usize;
    fn zero() -> Self;
    /// The mask of the set bits (bit t: lane t; bits ≥ N ignored).
    fn mask(bits: u16) -> Self::Mask;
    #[inline(always)]
    fn elem(x: f64) -> Self::Elem {
        Self::Elem::from_f64(x)
    }
    #[inline(always)]
    fn to_f64(x: Self::Elem) -> f64 {
        x.to_f64()
    }
    /// Lanes `src[s + t]` for the lanes t of `m`, the others zero, unchecked.
    ///
    /// # Safety
    /// `s + t < src.len()` for every lane t of `m`.
    unsafe fn load_masked(src: &[Self::Elem], s: usize, m: Self::Mask) -> Self;
    /// Adds lane t to `dst[s + t]` for the lanes t of `m`.
    ///
    /// # Safety
    /// The caller owns those indices of `dst` (`DisjointMut`), and they are in bounds.
    unsafe fn add_into(
        self,
        dst: &super::par::DisjointMut<'_, Self::Elem>,
        s: usize,
        m: Self::Mask,
    );
    /// Subtracts lane t from `dst[s + t]` for the lanes t of `m` (the j-side of an
    /// antisymmetric pair term: one subtraction, not a negation and an addition).
    ///
    /// # Safety
    /// As for [`Lanes::add_into`].
    unsafe fn sub_into(
        self,
        dst: &super::par::DisjointMut<'_, Self::Elem>,
        s: usize,
        m: Self::Mask,
    );
    /// `dst[s + t] += self_t · a_t` for the lanes t of `m`, with one rounding
    /// where the CPU has FMA ([`Real::mul_add`]): the j-side update of a pair term
    /// c r_ij without forming c r_ij.
    ///
    /// # Safety
    /// As for [`Lanes::add_into`].
    unsafe fn add_product_into(
        self,
        a: Self,
        dst: &super::par::DisjointMut<'_, Self::Elem>,
        s: usize,
        m: Self::Mask,
    );
    /// min(self, o) in the lanes of `m` (self where o is NaN), self elsewhere: one
    /// masked minimum.
    fn min_where(self, m: Self::Mask, o: Self) -> Self;
    /// Lane sum in f64, in a fixed order.
    fn sum(self) -> f64;
    fn min_lane(self) -> f64;
    /// Whether no lane of `m` is set.
    fn none(m: Self::Mask) -> bool;
    /// An owner's running sum over its blocks, in as few registers as the build
    /// allows: where a block is two registers (AVX2) each block's two halves are
    /// added into one four-lane register, elsewhere the accumulator is a block.
    /// The pair loops hold up to seven such sums (the Cullen–Dehnen force pass held
    /// eleven, as blocks 22 of the 16 ymm registers, and spilled: docs/performance.md).
    type Acc: Copy;
    fn acc_zero() -> Self::Acc;
    /// acc + self, every lane.
    #[must_use]
    fn acc_add(self, acc: Self::Acc) -> Self::Acc;
    /// acc + self · a, every lane, by fused multiply–adds where the CPU has FMA.
    #[must_use]
    fn acc_mul_add(self, a: Self, acc: Self::Acc) -> Self::Acc;
    /// The accumulator's lanes summed in f64, in a fixed order.
    fn acc_sum(acc: Self::Acc) -> f64;
}

macro_rules! lanes_f64x8 {
    () => {
        impl super::Lanes for F64x8 {
            type Elem = f64;
            const N: usize = LANES;
            #[inline(always)]
            fn zero() -> F64x8 {
                F64x8::zero()
            }
            #[inline(always)]
            fn mask(bits: u16) -> M8 {
                M8::from_bits(bits as u8)
            }
            #[inline(always)]
            unsafe fn load_masked(src: &[f64], s: usize, m: M8) -> F64x8 {
                unsafe { F64x8::load_masked(src, s, m) }
            }
            #[inline(always)]
            unsafe fn add_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
                unsafe { F64x8::add_into(self, dst, s, m) }
            }
            #[inline(always)]
            unsafe fn sub_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
                unsafe { F64x8::sub_into(self, dst, s, m) }
            }
            #[inline(always)]
            unsafe fn add_product_into(
                self,
                a: F64x8,
                dst: &DisjointMut<'_, f64>,
                s: usize,
                m: M8,
            ) {
                unsafe { F64x8::add_product_into(self, a, dst, s, m) }
            }
            #[inline(always)]
            fn min_where(self, m: M8, o: F64x8) -> F64x8 {
                F64x8::min_where(self, m, o)
            }
            #[inline(always)]
            fn sum(self) -> f64 {
                F64x8::sum(self)
            }
            #[inline(always)]
            fn min_lane(self) -> f64 {
                F64x8::min_lane(self)
            }
            #[inline(always)]
            fn none(m: M8) -> bool {
                m.count() == 0
            }
            type Acc = Acc;
            #[inline(always)]
            fn acc_zero() -> Acc {
                acc_zero()
            }
            #[inline(always)]
            fn acc_add(self, acc: Acc) -> Acc {
                acc_add(self, acc)
            }
            #[inline(always)]
            fn acc_mul_add(self, a: F64x8, acc: Acc) -> Acc {
                acc_mul_add(self, a, acc)
            }
            #[inline(always)]
            fn acc_sum(acc: Acc) -> f64 {
                acc_sum(acc)
            }
        }
    };
}

/// The owner sums of the builds whose block is one register (AVX-512) or an array
/// (no AVX2): the block itself.
#[allow(unused_macros)]
macro_rules! block_accumulator {
    () => {
        pub type Acc = F64x8;
        #[inline(always)]
        fn acc_zero() -> Acc {
            F64x8::zero()
        }
        #[inline(always)]
        fn acc_add(x: F64x8, acc: Acc) -> Acc {
            acc + x
        }
        #[inline(always)]
        fn acc_mul_add(x: F64x8, a: F64x8, acc: Acc) -> Acc {
            x.mul_add(a, acc)
        }
        #[inline(always)]
        fn acc_sum(acc: Acc) -> f64 {
            acc.sum()
        }
    };
}

pub use imp::{F64x8, M8};

#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
mod imp {
    use super::super::par::DisjointMut;
    use super::*;
    use std::arch::x86_64::*;

    /// Eight f64 lanes in one AVX-512 register.
    #[derive(Clone, Copy)]
    pub struct F64x8(__m512d);

    /// A lane mask (bit t for lane t).
    #[derive(Clone, Copy)]
    pub struct M8(__mmask8);

    impl M8 {
        /// The first `m` lanes.
        #[inline(always)]
        pub fn first(m: usize) -> M8 {
            M8(((1u32 << m) - 1) as u8)
        }
        /// The lanes of the set bits (bit t: lane t).
        #[inline(always)]
        pub fn from_bits(bits: u8) -> M8 {
            M8(bits)
        }
        #[inline(always)]
        pub fn count(self) -> u32 {
            self.0.count_ones()
        }
    }

    impl BitAnd for M8 {
        type Output = M8;
        #[inline(always)]
        fn bitand(self, o: M8) -> M8 {
            M8(self.0 & o.0)
        }
    }

    impl F64x8 {
        #[inline(always)]
        pub fn zero() -> F64x8 {
            // SAFETY: avx512f is enabled for this build (cfg above).
            F64x8(unsafe { _mm512_setzero_pd() })
        }
        /// Lanes `src[s .. s + m]`, the others zero. Panics unless s + m ≤ len.
        #[inline(always)]
        pub fn load(src: &[f64], s: usize, m: usize) -> F64x8 {
            assert!(s + m <= src.len() && m <= LANES);
            // SAFETY: the masked load reads only lanes t < m, i.e. src[s .. s + m],
            // in bounds by the assert; masked-off lanes never fault.
            F64x8(unsafe { _mm512_maskz_loadu_pd(M8::first(m).0, src.as_ptr().add(s)) })
        }
        /// Lanes `src[s + t]` for the lanes t of `m`, the others zero, without a
        /// bounds check.
        ///
        /// # Safety
        /// `s + t < src.len()` for every lane t of `m`.
        #[inline(always)]
        pub unsafe fn load_masked(src: &[f64], s: usize, m: M8) -> F64x8 {
            // SAFETY: the masked load reads only the lanes of m, in bounds by the
            // caller's guarantee; masked-off lanes never fault.
            F64x8(unsafe { _mm512_maskz_loadu_pd(m.0, src.as_ptr().add(s)) })
        }
        /// Lane sum, in the hardware reduction's fixed order.
        #[inline(always)]
        pub fn sum(self) -> f64 {
            // SAFETY: avx512f is enabled for this build.
            unsafe { _mm512_reduce_add_pd(self.0) }
        }
        /// Smallest lane.
        #[inline(always)]
        pub fn min_lane(self) -> f64 {
            // SAFETY: avx512f is enabled for this build.
            unsafe { _mm512_reduce_min_pd(self.0) }
        }
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f64; LANES] {
            let mut out = [0.0; LANES];
            // SAFETY: `out` holds LANES values.
            unsafe { _mm512_storeu_pd(out.as_mut_ptr(), self.0) };
            out
        }
        /// Adds lane t to `dst[s + t]` for the lanes of `m` (masked
        /// read-modify-write: the other indices are not touched).
        ///
        /// # Safety
        /// The caller owns the indices of `m` in `dst` (see `DisjointMut`), and
        /// they are in bounds.
        #[inline(always)]
        pub unsafe fn add_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
            // SAFETY: as the caller guarantees.
            unsafe { update(dst, s, m, |old| _mm512_add_pd(old, self.0)) }
        }
        /// min(o, self) in the lanes of `m` (self where o is NaN), self elsewhere.
        #[inline(always)]
        pub fn min_where(self, m: M8, o: F64x8) -> F64x8 {
            // vminpd returns its second operand when either is NaN.
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe { _mm512_mask_min_pd(self.0, m.0, o.0, self.0) })
        }
        /// Subtracts lane t from `dst[s + t]` for the lanes of `m`.
        ///
        /// # Safety
        /// As for [`F64x8::add_into`].
        #[inline(always)]
        pub unsafe fn sub_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
            // SAFETY: as the caller guarantees.
            unsafe { update(dst, s, m, |old| _mm512_sub_pd(old, self.0)) }
        }
        /// `dst[s + t] += self_t · a_t` for the lanes of `m` (one rounding).
        ///
        /// # Safety
        /// As for [`F64x8::add_into`].
        #[inline(always)]
        pub unsafe fn add_product_into(
            self,
            a: F64x8,
            dst: &DisjointMut<'_, f64>,
            s: usize,
            m: M8,
        ) {
            // SAFETY: as the caller guarantees.
            unsafe { update(dst, s, m, |old| _mm512_fmadd_pd(self.0, a.0, old)) }
        }
    }

    /// The masked read-modify-write of the j-side updates: the lanes of `m` at
    /// `dst[s..]` replaced by `f(old)` (the other indices not touched).
    ///
    /// # Safety
    /// As for [`F64x8::add_into`].
    #[inline(always)]
    unsafe fn update(
        dst: &DisjointMut<'_, f64>,
        s: usize,
        m: M8,
        f: impl FnOnce(__m512d) -> __m512d,
    ) {
        unsafe {
            let p = dst.ptr_at(s);
            let old = _mm512_maskz_loadu_pd(m.0, p);
            _mm512_mask_storeu_pd(p, m.0, f(old));
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for F64x8 {
                type Output = F64x8;
                #[inline(always)]
                fn $f(self, o: F64x8) -> F64x8 {
                    // SAFETY: avx512f is enabled for this build.
                    F64x8(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    binop!(Add, add, _mm512_add_pd);
    binop!(Sub, sub, _mm512_sub_pd);
    binop!(Mul, mul, _mm512_mul_pd);
    binop!(Div, div, _mm512_div_pd);

    impl Neg for F64x8 {
        type Output = F64x8;
        #[inline(always)]
        fn neg(self) -> F64x8 {
            // The sign bit flipped (a true negation, as in the portable build; not
            // 0 − x, which differs at x = +0): the compiler then folds a + (−b)
            // into one subtraction.
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe {
                _mm512_castsi512_pd(_mm512_xor_si512(
                    _mm512_castpd_si512(self.0),
                    _mm512_set1_epi64(i64::MIN),
                ))
            })
        }
    }

    lanes_f64x8!();
    block_accumulator!();

    impl Real for F64x8 {
        type Mask = M8;
        #[inline(always)]
        fn splat(x: f64) -> F64x8 {
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe { _mm512_set1_pd(x) })
        }
        #[inline(always)]
        fn sqrt(self) -> F64x8 {
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe { _mm512_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn round_even(self) -> F64x8 {
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe {
                _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(self.0)
            })
        }
        #[inline(always)]
        fn min(self, o: F64x8) -> F64x8 {
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe { _mm512_min_pd(self.0, o.0) })
        }
        #[inline(always)]
        fn mul_add(self, a: F64x8, b: F64x8) -> F64x8 {
            // SAFETY: avx512f is enabled for this build (it implies FMA).
            F64x8(unsafe { _mm512_fmadd_pd(self.0, a.0, b.0) })
        }
        #[inline(always)]
        fn lt(self, o: F64x8) -> M8 {
            // SAFETY: avx512f is enabled for this build.
            M8(unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn gt(self, o: F64x8) -> M8 {
            // SAFETY: avx512f is enabled for this build.
            M8(unsafe { _mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn select(m: M8, a: F64x8, b: F64x8) -> F64x8 {
            // SAFETY: avx512f is enabled for this build.
            F64x8(unsafe { _mm512_mask_blend_pd(m.0, b.0, a.0) })
        }
    }
}

#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma",
    not(target_feature = "avx512f")
))]
mod imp {
    use super::super::par::DisjointMut;
    use super::*;
    use std::arch::x86_64::*;

    /// Eight f64 lanes in two AVX2 registers (lanes 0–3, 4–7).
    #[derive(Clone, Copy)]
    pub struct F64x8(__m256d, __m256d);

    /// A lane mask: all-ones lanes in two AVX2 registers, and the bits (bit t for
    /// lane t), which choose the plain load and store of a full block.
    #[derive(Clone, Copy)]
    pub struct M8(__m256d, __m256d, u8);

    impl M8 {
        /// The first `m` lanes.
        #[inline(always)]
        pub fn first(m: usize) -> M8 {
            M8::from_bits(((1u32 << m) - 1) as u8)
        }
        /// The lanes of the set bits (bit t: lane t).
        #[inline(always)]
        pub fn from_bits(bits: u8) -> M8 {
            // SAFETY: avx2 is enabled for this build (cfg above).
            unsafe {
                let b = _mm256_set1_epi64x(bits as i64);
                let lo = _mm256_setr_epi64x(1, 2, 4, 8);
                let hi = _mm256_setr_epi64x(16, 32, 64, 128);
                let m =
                    |w: __m256i| _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_and_si256(b, w), w));
                M8(m(lo), m(hi), bits)
            }
        }
        /// A mask from all-ones lanes (a comparison's result).
        #[inline(always)]
        fn from_lanes(lo: __m256d, hi: __m256d) -> M8 {
            // SAFETY: avx2 is enabled for this build.
            let bits = unsafe { _mm256_movemask_pd(lo) | _mm256_movemask_pd(hi) << 4 };
            M8(lo, hi, bits as u8)
        }
        #[inline(always)]
        pub fn count(self) -> u32 {
            self.2.count_ones()
        }
        #[inline(always)]
        fn full(self) -> bool {
            self.2 == u8::MAX
        }
        #[inline(always)]
        fn int(self) -> (__m256i, __m256i) {
            // SAFETY: avx2 is enabled for this build.
            unsafe { (_mm256_castpd_si256(self.0), _mm256_castpd_si256(self.1)) }
        }
    }

    impl BitAnd for M8 {
        type Output = M8;
        #[inline(always)]
        fn bitand(self, o: M8) -> M8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                M8(
                    _mm256_and_pd(self.0, o.0),
                    _mm256_and_pd(self.1, o.1),
                    self.2 & o.2,
                )
            }
        }
    }

    impl F64x8 {
        #[inline(always)]
        pub fn zero() -> F64x8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F64x8(_mm256_setzero_pd(), _mm256_setzero_pd()) }
        }
        /// Lanes `src[s .. s + m]`, the others zero. Panics unless s + m ≤ len.
        #[inline(always)]
        pub fn load(src: &[f64], s: usize, m: usize) -> F64x8 {
            assert!(s + m <= src.len() && m <= LANES);
            // SAFETY: reads only lanes t < m, in bounds by the assert.
            unsafe { F64x8::load_masked(src, s, M8::first(m)) }
        }
        /// Lanes `src[s + t]` for the lanes t of `m`, the others zero, without a
        /// bounds check.
        ///
        /// # Safety
        /// `s + t < src.len()` for every lane t of `m`.
        #[inline(always)]
        pub unsafe fn load_masked(src: &[f64], s: usize, m: M8) -> F64x8 {
            // SAFETY: a full mask reads s..s + 8, in bounds by the caller's
            // guarantee; otherwise vmaskmovpd reads only the lanes of m (masked-off
            // lanes never fault) and zeroes the others.
            unsafe {
                let p = src.as_ptr().add(s);
                if m.full() {
                    F64x8(_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4)))
                } else {
                    let (lo, hi) = m.int();
                    F64x8(_mm256_maskload_pd(p, lo), _mm256_maskload_pd(p.add(4), hi))
                }
            }
        }
        /// Lane sum in a fixed order: ((0+4)+(2+6)) + ((1+5)+(3+7)).
        #[inline(always)]
        pub fn sum(self) -> f64 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                let a = _mm256_add_pd(self.0, self.1);
                let b = _mm_add_pd(_mm256_castpd256_pd128(a), _mm256_extractf128_pd::<1>(a));
                _mm_cvtsd_f64(_mm_add_sd(b, _mm_unpackhi_pd(b, b)))
            }
        }
        /// Smallest lane.
        #[inline(always)]
        pub fn min_lane(self) -> f64 {
            self.to_array().iter().fold(f64::INFINITY, |a, &b| a.min(b))
        }
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f64; LANES] {
            let mut out = [0.0; LANES];
            // SAFETY: `out` holds LANES values.
            unsafe {
                _mm256_storeu_pd(out.as_mut_ptr(), self.0);
                _mm256_storeu_pd(out.as_mut_ptr().add(4), self.1);
            }
            out
        }
        /// Adds lane t to `dst[s + t]` for the lanes of `m` (the other indices are
        /// not touched).
        ///
        /// # Safety
        /// The caller owns the indices of `m` in `dst` (see `DisjointMut`), and
        /// they are in bounds.
        #[inline(always)]
        pub unsafe fn add_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
            // SAFETY: as the caller guarantees.
            unsafe {
                update(dst, s, m, |o, h| {
                    _mm256_add_pd(o, if h { self.1 } else { self.0 })
                })
            }
        }
        /// min(o, self) in the lanes of `m` (self where o is NaN), self elsewhere.
        #[inline(always)]
        pub fn min_where(self, m: M8, o: F64x8) -> F64x8 {
            // vminpd returns its second operand when either is NaN.
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                F64x8(
                    _mm256_blendv_pd(self.0, _mm256_min_pd(o.0, self.0), m.0),
                    _mm256_blendv_pd(self.1, _mm256_min_pd(o.1, self.1), m.1),
                )
            }
        }
        /// Subtracts lane t from `dst[s + t]` for the lanes of `m`.
        ///
        /// # Safety
        /// As for [`F64x8::add_into`].
        #[inline(always)]
        pub unsafe fn sub_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
            // SAFETY: as the caller guarantees.
            unsafe {
                update(dst, s, m, |o, h| {
                    _mm256_sub_pd(o, if h { self.1 } else { self.0 })
                })
            }
        }
        /// `dst[s + t] += self_t · a_t` for the lanes of `m` (one rounding).
        ///
        /// # Safety
        /// As for [`F64x8::add_into`].
        #[inline(always)]
        pub unsafe fn add_product_into(
            self,
            a: F64x8,
            dst: &DisjointMut<'_, f64>,
            s: usize,
            m: M8,
        ) {
            // SAFETY: as the caller guarantees.
            unsafe {
                update(dst, s, m, |o, h| {
                    if h {
                        _mm256_fmadd_pd(self.1, a.1, o)
                    } else {
                        _mm256_fmadd_pd(self.0, a.0, o)
                    }
                })
            }
        }
    }

    /// The read-modify-write of the j-side updates: the lanes of `m` at `dst[s..]`
    /// replaced by `f(old, half)` (`half`: lanes 4–7), the other indices not
    /// touched — plain loads and stores for a full block, vmaskmovpd otherwise.
    ///
    /// # Safety
    /// As for [`F64x8::add_into`].
    #[inline(always)]
    unsafe fn update(
        dst: &DisjointMut<'_, f64>,
        s: usize,
        m: M8,
        f: impl Fn(__m256d, bool) -> __m256d,
    ) {
        unsafe {
            let p = dst.ptr_at(s);
            if m.full() {
                let (a, b) = (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4)));
                _mm256_storeu_pd(p, f(a, false));
                _mm256_storeu_pd(p.add(4), f(b, true));
            } else {
                let (lo, hi) = m.int();
                let (a, b) = (_mm256_maskload_pd(p, lo), _mm256_maskload_pd(p.add(4), hi));
                _mm256_maskstore_pd(p, lo, f(a, false));
                _mm256_maskstore_pd(p.add(4), hi, f(b, true));
            }
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for F64x8 {
                type Output = F64x8;
                #[inline(always)]
                fn $f(self, o: F64x8) -> F64x8 {
                    // SAFETY: avx2 is enabled for this build.
                    unsafe { F64x8($intr(self.0, o.0), $intr(self.1, o.1)) }
                }
            }
        };
    }
    binop!(Add, add, _mm256_add_pd);
    binop!(Sub, sub, _mm256_sub_pd);
    binop!(Mul, mul, _mm256_mul_pd);
    binop!(Div, div, _mm256_div_pd);

    impl Neg for F64x8 {
        type Output = F64x8;
        #[inline(always)]
        fn neg(self) -> F64x8 {
            // The sign bit flipped (a true negation, as in the other builds).
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                let sign = _mm256_set1_pd(-0.0);
                F64x8(_mm256_xor_pd(self.0, sign), _mm256_xor_pd(self.1, sign))
            }
        }
    }

    lanes_f64x8!();

    /// Four f64 lanes in one AVX2 register: an owner sum (`Lanes::Acc`).
    #[derive(Clone, Copy)]
    pub struct Acc(__m256d);

    #[inline(always)]
    fn acc_zero() -> Acc {
        // SAFETY: avx2 is enabled for this build.
        unsafe { Acc(_mm256_setzero_pd()) }
    }
    /// (acc + lanes 0–3) + lanes 4–7.
    #[inline(always)]
    fn acc_add(x: F64x8, acc: Acc) -> Acc {
        // SAFETY: avx2 is enabled for this build.
        unsafe { Acc(_mm256_add_pd(_mm256_add_pd(acc.0, x.0), x.1)) }
    }
    /// acc + x a over lanes 0–3, then over lanes 4–7: two fused multiply–adds.
    #[inline(always)]
    fn acc_mul_add(x: F64x8, a: F64x8, acc: Acc) -> Acc {
        // SAFETY: avx2 and fma are enabled for this build.
        unsafe { Acc(_mm256_fmadd_pd(x.1, a.1, _mm256_fmadd_pd(x.0, a.0, acc.0))) }
    }
    /// (0 + 2) + (1 + 3).
    #[inline(always)]
    fn acc_sum(acc: Acc) -> f64 {
        // SAFETY: avx2 is enabled for this build.
        unsafe {
            let b = _mm_add_pd(
                _mm256_castpd256_pd128(acc.0),
                _mm256_extractf128_pd::<1>(acc.0),
            );
            _mm_cvtsd_f64(_mm_add_sd(b, _mm_unpackhi_pd(b, b)))
        }
    }

    impl Real for F64x8 {
        type Mask = M8;
        #[inline(always)]
        fn splat(x: f64) -> F64x8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F64x8(_mm256_set1_pd(x), _mm256_set1_pd(x)) }
        }
        #[inline(always)]
        fn sqrt(self) -> F64x8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F64x8(_mm256_sqrt_pd(self.0), _mm256_sqrt_pd(self.1)) }
        }
        #[inline(always)]
        fn round_even(self) -> F64x8 {
            const R: i32 = _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC;
            // SAFETY: avx2 is enabled for this build.
            unsafe { F64x8(_mm256_round_pd::<R>(self.0), _mm256_round_pd::<R>(self.1)) }
        }
        #[inline(always)]
        fn min(self, o: F64x8) -> F64x8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F64x8(_mm256_min_pd(self.0, o.0), _mm256_min_pd(self.1, o.1)) }
        }
        #[inline(always)]
        fn mul_add(self, a: F64x8, b: F64x8) -> F64x8 {
            // SAFETY: fma is enabled for this build (cfg above).
            unsafe {
                F64x8(
                    _mm256_fmadd_pd(self.0, a.0, b.0),
                    _mm256_fmadd_pd(self.1, a.1, b.1),
                )
            }
        }
        #[inline(always)]
        fn lt(self, o: F64x8) -> M8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                M8::from_lanes(
                    _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(self.1, o.1),
                )
            }
        }
        #[inline(always)]
        fn gt(self, o: F64x8) -> M8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                M8::from_lanes(
                    _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0),
                    _mm256_cmp_pd::<_CMP_GT_OQ>(self.1, o.1),
                )
            }
        }
        #[inline(always)]
        fn select(m: M8, a: F64x8, b: F64x8) -> F64x8 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                F64x8(
                    _mm256_blendv_pd(b.0, a.0, m.0),
                    _mm256_blendv_pd(b.1, a.1, m.1),
                )
            }
        }
    }
}

#[cfg(not(all(
    target_arch = "x86_64",
    any(
        target_feature = "avx512f",
        all(target_feature = "avx2", target_feature = "fma")
    )
)))]
mod imp {
    use super::super::par::DisjointMut;
    use super::*;

    /// Eight f64 lanes as an array (the auto-vectoriser maps the lane loops).
    #[derive(Clone, Copy)]
    pub struct F64x8([f64; LANES]);

    /// A lane mask.
    #[derive(Clone, Copy)]
    pub struct M8([bool; LANES]);

    impl M8 {
        /// The first `m` lanes.
        #[inline(always)]
        pub fn first(m: usize) -> M8 {
            M8(std::array::from_fn(|t| t < m))
        }
        /// The lanes of the set bits (bit t: lane t).
        #[inline(always)]
        pub fn from_bits(bits: u8) -> M8 {
            M8(std::array::from_fn(|t| bits >> t & 1 == 1))
        }
        #[inline(always)]
        pub fn count(self) -> u32 {
            self.0.iter().map(|&b| b as u32).sum()
        }
        /// Whether every lane is set: the lanes of a full block are the contiguous
        /// indices s..s + 8, loaded and stored without a branch per lane.
        #[inline(always)]
        pub fn full(self) -> bool {
            self.0 == [true; LANES]
        }
    }

    impl BitAnd for M8 {
        type Output = M8;
        #[inline(always)]
        fn bitand(self, o: M8) -> M8 {
            M8(std::array::from_fn(|t| self.0[t] & o.0[t]))
        }
    }

    impl F64x8 {
        #[inline(always)]
        pub fn zero() -> F64x8 {
            F64x8([0.0; LANES])
        }
        /// Lanes `src[s .. s + m]`, the others zero. Panics unless s + m ≤ len.
        #[inline(always)]
        pub fn load(src: &[f64], s: usize, m: usize) -> F64x8 {
            if m == LANES {
                F64x8(src[s..s + LANES].try_into().expect("LANES values"))
            } else {
                let mut out = [0.0; LANES];
                out[..m].copy_from_slice(&src[s..s + m]);
                F64x8(out)
            }
        }
        /// Lanes `src[s + t]` for the lanes t of `m`, the others zero, without a
        /// bounds check.
        ///
        /// # Safety
        /// `s + t < src.len()` for every lane t of `m`.
        #[inline(always)]
        pub unsafe fn load_masked(src: &[f64], s: usize, m: M8) -> F64x8 {
            F64x8(std::array::from_fn(|t| {
                if m.0[t] {
                    // SAFETY: in bounds by the caller's guarantee.
                    unsafe { *src.get_unchecked(s + t) }
                } else {
                    0.0
                }
            }))
        }
        /// Lane sum, lanes in order.
        #[inline(always)]
        pub fn sum(self) -> f64 {
            self.0.iter().sum()
        }
        /// Smallest lane.
        #[inline(always)]
        pub fn min_lane(self) -> f64 {
            self.0.iter().fold(f64::INFINITY, |a, &b| a.min(b))
        }
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f64; LANES] {
            self.0
        }
        /// Adds lane t to `dst[s + t]` for the lanes of `m` (the other indices are
        /// not touched).
        ///
        /// # Safety
        /// The caller owns the indices of `m` in `dst` (see `DisjointMut`), and
        /// they are in bounds.
        #[inline(always)]
        pub unsafe fn add_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
            if m.full() {
                // SAFETY: the caller owns s..s + 8, in bounds. The same additions as
                // the lane loop below, without its branches.
                let d = unsafe { dst.slice_mut(s..s + LANES) };
                for (d, &x) in d.iter_mut().zip(&self.0) {
                    *d += x;
                }
                return;
            }
            for t in 0..LANES {
                if m.0[t] {
                    unsafe { dst.add(s + t, self.0[t]) };
                }
            }
        }
        /// min(o, self) in the lanes of `m` (self where o is NaN), self elsewhere.
        #[inline(always)]
        pub fn min_where(self, m: M8, o: F64x8) -> F64x8 {
            F64x8(std::array::from_fn(|t| {
                if m.0[t] && o.0[t] < self.0[t] {
                    o.0[t]
                } else {
                    self.0[t]
                }
            }))
        }
        /// Subtracts lane t from `dst[s + t]` for the lanes of `m`.
        ///
        /// # Safety
        /// As for [`F64x8::add_into`].
        #[inline(always)]
        pub unsafe fn sub_into(self, dst: &DisjointMut<'_, f64>, s: usize, m: M8) {
            if m.full() {
                // SAFETY: as in `add_into`.
                let d = unsafe { dst.slice_mut(s..s + LANES) };
                for (d, &x) in d.iter_mut().zip(&self.0) {
                    *d -= x;
                }
                return;
            }
            for t in 0..LANES {
                if m.0[t] {
                    // SAFETY: the caller owns index s + t, in bounds.
                    unsafe { *dst.ptr_at(s + t) -= self.0[t] };
                }
            }
        }
        /// `dst[s + t] += self_t · a_t` for the lanes of `m`.
        ///
        /// # Safety
        /// As for [`F64x8::add_into`].
        #[inline(always)]
        pub unsafe fn add_product_into(
            self,
            a: F64x8,
            dst: &DisjointMut<'_, f64>,
            s: usize,
            m: M8,
        ) {
            if m.full() {
                // SAFETY: as in `add_into`.
                let d = unsafe { dst.slice_mut(s..s + LANES) };
                for (t, d) in d.iter_mut().enumerate() {
                    *d = super::fma64(self.0[t], a.0[t], *d);
                }
                return;
            }
            for t in 0..LANES {
                if m.0[t] {
                    // SAFETY: the caller owns index s + t, in bounds.
                    unsafe {
                        let p = dst.ptr_at(s + t);
                        *p = super::fma64(self.0[t], a.0[t], *p);
                    }
                }
            }
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $op:tt) => {
            impl $tr for F64x8 {
                type Output = F64x8;
                #[inline(always)]
                fn $f(self, o: F64x8) -> F64x8 {
                    F64x8(std::array::from_fn(|t| self.0[t] $op o.0[t]))
                }
            }
        };
    }
    binop!(Add, add, +);
    binop!(Sub, sub, -);
    binop!(Mul, mul, *);
    binop!(Div, div, /);

    impl Neg for F64x8 {
        type Output = F64x8;
        #[inline(always)]
        fn neg(self) -> F64x8 {
            F64x8(self.0.map(|x| -x))
        }
    }

    lanes_f64x8!();
    block_accumulator!();

    impl Real for F64x8 {
        type Mask = M8;
        #[inline(always)]
        fn splat(x: f64) -> F64x8 {
            F64x8([x; LANES])
        }
        #[inline(always)]
        fn sqrt(self) -> F64x8 {
            F64x8(self.0.map(f64::sqrt))
        }
        #[inline(always)]
        fn round_even(self) -> F64x8 {
            F64x8(self.0.map(f64::round_ties_even))
        }
        #[inline(always)]
        fn min(self, o: F64x8) -> F64x8 {
            F64x8(std::array::from_fn(|t| self.0[t].min(o.0[t])))
        }
        #[inline(always)]
        fn mul_add(self, a: F64x8, b: F64x8) -> F64x8 {
            F64x8(std::array::from_fn(|t| {
                super::fma64(self.0[t], a.0[t], b.0[t])
            }))
        }
        #[inline(always)]
        fn lt(self, o: F64x8) -> M8 {
            M8(std::array::from_fn(|t| self.0[t] < o.0[t]))
        }
        #[inline(always)]
        fn gt(self, o: F64x8) -> M8 {
            M8(std::array::from_fn(|t| self.0[t] > o.0[t]))
        }
        #[inline(always)]
        fn select(m: M8, a: F64x8, b: F64x8) -> F64x8 {
            F64x8(std::array::from_fn(
                |t| if m.0[t] { a.0[t] } else { b.0[t] },
            ))
        }
    }
}
