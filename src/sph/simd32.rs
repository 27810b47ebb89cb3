//! Sixteen f32 lanes for the mixed-precision pair passes (`particles.precision =
//! "mixed"`): the same block arithmetic as [`super::simd::F64x8`] at twice the lanes
//! per register, for scenes that trade the pair arithmetic's round-off (about 1e-7
//! relative instead of 1e-16) for fewer blocks per particle (measured in docs/performance.md).
//!
//! On a CPU with AVX-512 [`F32x16`] is one 512-bit register and [`M16`] one mask
//! register; with AVX2 and FMA two 256-bit registers and their lane masks (as
//! `F64x8`, see `simd.rs`); elsewhere plain arrays. Lane arithmetic is IEEE single precision (no
//! approximate square roots); lane sums are formed in f64, in one fixed order per
//! build, so results do not depend on the thread count.

use super::par::DisjointMut;
#[cfg(not(all(
    target_arch = "x86_64",
    any(
        target_feature = "avx512f",
        all(target_feature = "avx2", target_feature = "fma")
    )
)))]
use super::simd::fma32;
use super::simd::{Lanes, Real};
use std::ops::{Add, BitAnd, Div, Mul, Neg, Sub};

/// The owner sums of every F32x16 build (`Lanes::Acc`): the block itself — mixed
/// precision keeps its sixteen lanes.
macro_rules! block_owner_sums {
    () => {
        type Acc = F32x16;
        #[inline(always)]
        fn acc_zero() -> F32x16 {
            <F32x16 as Lanes>::zero()
        }
        #[inline(always)]
        fn acc_add(self, acc: F32x16) -> F32x16 {
            acc + self
        }
        #[inline(always)]
        fn acc_mul_add(self, a: F32x16, acc: F32x16) -> F32x16 {
            <F32x16 as Real>::mul_add(self, a, acc)
        }
        #[inline(always)]
        fn acc_sum(acc: F32x16) -> f64 {
            <F32x16 as Lanes>::sum(acc)
        }
    };
}

/// Lanes per f32 block.
pub const LANES32: usize = 16;

pub use imp::{F32x16, M16};

#[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
mod imp {
    use super::*;
    use std::arch::x86_64::*;

    /// Sixteen f32 lanes in one AVX-512 register.
    #[derive(Clone, Copy)]
    pub struct F32x16(__m512);

    /// A lane mask (bit t for lane t).
    #[derive(Clone, Copy)]
    pub struct M16(__mmask16);

    impl M16 {
        #[inline(always)]
        pub fn from_bits(bits: u16) -> M16 {
            M16(bits)
        }
    }

    impl BitAnd for M16 {
        type Output = M16;
        #[inline(always)]
        fn bitand(self, o: M16) -> M16 {
            M16(self.0 & o.0)
        }
    }

    impl F32x16 {
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f32; LANES32] {
            let mut out = [0.0; LANES32];
            // SAFETY: `out` holds LANES32 values.
            unsafe { _mm512_storeu_ps(out.as_mut_ptr(), self.0) };
            out
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for F32x16 {
                type Output = F32x16;
                #[inline(always)]
                fn $f(self, o: F32x16) -> F32x16 {
                    // SAFETY: avx512f is enabled for this build.
                    F32x16(unsafe { $intr(self.0, o.0) })
                }
            }
        };
    }
    binop!(Add, add, _mm512_add_ps);
    binop!(Sub, sub, _mm512_sub_ps);
    binop!(Mul, mul, _mm512_mul_ps);
    binop!(Div, div, _mm512_div_ps);

    impl Neg for F32x16 {
        type Output = F32x16;
        #[inline(always)]
        fn neg(self) -> F32x16 {
            // The sign bit flipped (see `simd.rs`: a + (−b) folds into a − b).
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe {
                _mm512_castsi512_ps(_mm512_xor_si512(
                    _mm512_castps_si512(self.0),
                    _mm512_set1_epi32(i32::MIN),
                ))
            })
        }
    }

    impl Real for F32x16 {
        type Mask = M16;
        #[inline(always)]
        fn splat(x: f64) -> F32x16 {
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe { _mm512_set1_ps(x as f32) })
        }
        #[inline(always)]
        fn tiny() -> F32x16 {
            F32x16::splat(f32::MIN_POSITIVE as f64)
        }
        #[inline(always)]
        fn sqrt(self) -> F32x16 {
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe { _mm512_sqrt_ps(self.0) })
        }
        #[inline(always)]
        fn round_even(self) -> F32x16 {
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe {
                _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(self.0)
            })
        }
        #[inline(always)]
        fn min(self, o: F32x16) -> F32x16 {
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe { _mm512_min_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn mul_add(self, a: F32x16, b: F32x16) -> F32x16 {
            // SAFETY: avx512f is enabled for this build (it implies FMA).
            F32x16(unsafe { _mm512_fmadd_ps(self.0, a.0, b.0) })
        }
        #[inline(always)]
        fn lt(self, o: F32x16) -> M16 {
            // SAFETY: avx512f is enabled for this build.
            M16(unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn gt(self, o: F32x16) -> M16 {
            // SAFETY: avx512f is enabled for this build.
            M16(unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, o.0) })
        }
        #[inline(always)]
        fn select(m: M16, a: F32x16, b: F32x16) -> F32x16 {
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe { _mm512_mask_blend_ps(m.0, b.0, a.0) })
        }
    }

    impl Lanes for F32x16 {
        #[inline(always)]
        fn none(m: M16) -> bool {
            m.0 == 0
        }
        block_owner_sums!();
        type Elem = f32;
        const N: usize = LANES32;
        #[inline(always)]
        fn zero() -> F32x16 {
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe { _mm512_setzero_ps() })
        }
        #[inline(always)]
        fn mask(bits: u16) -> M16 {
            M16(bits)
        }
        #[inline(always)]
        unsafe fn load_masked(src: &[f32], s: usize, m: M16) -> F32x16 {
            // SAFETY: the masked load reads only the lanes of m, in bounds by the
            // caller's guarantee; masked-off lanes never fault.
            F32x16(unsafe { _mm512_maskz_loadu_ps(m.0, src.as_ptr().add(s)) })
        }
        #[inline(always)]
        unsafe fn add_into(self, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            // SAFETY: as the caller guarantees.
            unsafe { update(dst, s, m, |old| _mm512_add_ps(old, self.0)) }
        }
        #[inline(always)]
        fn min_where(self, m: M16, o: F32x16) -> F32x16 {
            // vminps returns its second operand when either is NaN.
            // SAFETY: avx512f is enabled for this build.
            F32x16(unsafe { _mm512_mask_min_ps(self.0, m.0, o.0, self.0) })
        }
        #[inline(always)]
        unsafe fn sub_into(self, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            // SAFETY: as the caller guarantees.
            unsafe { update(dst, s, m, |old| _mm512_sub_ps(old, self.0)) }
        }
        #[inline(always)]
        unsafe fn add_product_into(self, a: F32x16, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            // SAFETY: as the caller guarantees.
            unsafe { update(dst, s, m, |old| _mm512_fmadd_ps(self.0, a.0, old)) }
        }
        #[inline(always)]
        fn sum(self) -> f64 {
            // Two halves widened to f64 and added there, in a fixed order.
            // SAFETY: avx512f is enabled for this build.
            unsafe {
                let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(self.0));
                let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(
                    _mm512_castps_pd(self.0),
                )));
                _mm512_reduce_add_pd(_mm512_add_pd(lo, hi))
            }
        }
        #[inline(always)]
        fn min_lane(self) -> f64 {
            // SAFETY: avx512f is enabled for this build.
            unsafe { _mm512_reduce_min_ps(self.0) as f64 }
        }
    }

    /// The masked read-modify-write of the j-side updates: the lanes of `m` at
    /// `dst[s..]` replaced by `f(old)` (the other indices not touched).
    ///
    /// # Safety
    /// The caller owns those indices of `dst` (`DisjointMut`), and they are in bounds.
    #[inline(always)]
    unsafe fn update(
        dst: &DisjointMut<'_, f32>,
        s: usize,
        m: M16,
        f: impl FnOnce(__m512) -> __m512,
    ) {
        unsafe {
            let p = dst.ptr_at(s);
            let old = _mm512_maskz_loadu_ps(m.0, p);
            _mm512_mask_storeu_ps(p, m.0, f(old));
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
    use super::*;
    use std::arch::x86_64::*;

    /// Sixteen f32 lanes in two AVX2 registers (lanes 0–7, 8–15).
    #[derive(Clone, Copy)]
    pub struct F32x16(__m256, __m256);

    /// A lane mask: all-ones lanes in two AVX2 registers, and the bits (bit t for
    /// lane t), which choose the plain load and store of a full block.
    #[derive(Clone, Copy)]
    pub struct M16(__m256, __m256, u16);

    impl M16 {
        #[inline(always)]
        pub fn from_bits(bits: u16) -> M16 {
            // SAFETY: avx2 is enabled for this build (cfg above).
            unsafe {
                let b = _mm256_set1_epi32(bits as i32);
                let m =
                    |w: __m256i| _mm256_castsi256_ps(_mm256_cmpeq_epi32(_mm256_and_si256(b, w), w));
                M16(
                    m(_mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128)),
                    m(_mm256_setr_epi32(
                        1 << 8,
                        1 << 9,
                        1 << 10,
                        1 << 11,
                        1 << 12,
                        1 << 13,
                        1 << 14,
                        1 << 15,
                    )),
                    bits,
                )
            }
        }
        #[inline(always)]
        fn from_lanes(lo: __m256, hi: __m256) -> M16 {
            // SAFETY: avx2 is enabled for this build.
            let bits = unsafe { _mm256_movemask_ps(lo) | _mm256_movemask_ps(hi) << 8 };
            M16(lo, hi, bits as u16)
        }
        #[inline(always)]
        fn full(self) -> bool {
            self.2 == u16::MAX
        }
        #[inline(always)]
        fn int(self) -> (__m256i, __m256i) {
            // SAFETY: avx2 is enabled for this build.
            unsafe { (_mm256_castps_si256(self.0), _mm256_castps_si256(self.1)) }
        }
    }

    impl BitAnd for M16 {
        type Output = M16;
        #[inline(always)]
        fn bitand(self, o: M16) -> M16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                M16(
                    _mm256_and_ps(self.0, o.0),
                    _mm256_and_ps(self.1, o.1),
                    self.2 & o.2,
                )
            }
        }
    }

    impl F32x16 {
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f32; LANES32] {
            let mut out = [0.0; LANES32];
            // SAFETY: `out` holds LANES32 values.
            unsafe {
                _mm256_storeu_ps(out.as_mut_ptr(), self.0);
                _mm256_storeu_ps(out.as_mut_ptr().add(8), self.1);
            }
            out
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $intr:ident) => {
            impl $tr for F32x16 {
                type Output = F32x16;
                #[inline(always)]
                fn $f(self, o: F32x16) -> F32x16 {
                    // SAFETY: avx2 is enabled for this build.
                    unsafe { F32x16($intr(self.0, o.0), $intr(self.1, o.1)) }
                }
            }
        };
    }
    binop!(Add, add, _mm256_add_ps);
    binop!(Sub, sub, _mm256_sub_ps);
    binop!(Mul, mul, _mm256_mul_ps);
    binop!(Div, div, _mm256_div_ps);

    impl Neg for F32x16 {
        type Output = F32x16;
        #[inline(always)]
        fn neg(self) -> F32x16 {
            // The sign bit flipped (see `simd.rs`).
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                let sign = _mm256_set1_ps(-0.0);
                F32x16(_mm256_xor_ps(self.0, sign), _mm256_xor_ps(self.1, sign))
            }
        }
    }

    impl Real for F32x16 {
        type Mask = M16;
        #[inline(always)]
        fn splat(x: f64) -> F32x16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F32x16(_mm256_set1_ps(x as f32), _mm256_set1_ps(x as f32)) }
        }
        #[inline(always)]
        fn tiny() -> F32x16 {
            F32x16::splat(f32::MIN_POSITIVE as f64)
        }
        #[inline(always)]
        fn sqrt(self) -> F32x16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F32x16(_mm256_sqrt_ps(self.0), _mm256_sqrt_ps(self.1)) }
        }
        #[inline(always)]
        fn round_even(self) -> F32x16 {
            const R: i32 = _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC;
            // SAFETY: avx2 is enabled for this build.
            unsafe { F32x16(_mm256_round_ps::<R>(self.0), _mm256_round_ps::<R>(self.1)) }
        }
        #[inline(always)]
        fn min(self, o: F32x16) -> F32x16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F32x16(_mm256_min_ps(self.0, o.0), _mm256_min_ps(self.1, o.1)) }
        }
        #[inline(always)]
        fn mul_add(self, a: F32x16, b: F32x16) -> F32x16 {
            // SAFETY: fma is enabled for this build (cfg above).
            unsafe {
                F32x16(
                    _mm256_fmadd_ps(self.0, a.0, b.0),
                    _mm256_fmadd_ps(self.1, a.1, b.1),
                )
            }
        }
        #[inline(always)]
        fn lt(self, o: F32x16) -> M16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                M16::from_lanes(
                    _mm256_cmp_ps::<_CMP_LT_OQ>(self.0, o.0),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(self.1, o.1),
                )
            }
        }
        #[inline(always)]
        fn gt(self, o: F32x16) -> M16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                M16::from_lanes(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(self.0, o.0),
                    _mm256_cmp_ps::<_CMP_GT_OQ>(self.1, o.1),
                )
            }
        }
        #[inline(always)]
        fn select(m: M16, a: F32x16, b: F32x16) -> F32x16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                F32x16(
                    _mm256_blendv_ps(b.0, a.0, m.0),
                    _mm256_blendv_ps(b.1, a.1, m.1),
                )
            }
        }
    }

    impl Lanes for F32x16 {
        #[inline(always)]
        fn none(m: M16) -> bool {
            m.2 == 0
        }
        block_owner_sums!();
        type Elem = f32;
        const N: usize = LANES32;
        #[inline(always)]
        fn zero() -> F32x16 {
            // SAFETY: avx2 is enabled for this build.
            unsafe { F32x16(_mm256_setzero_ps(), _mm256_setzero_ps()) }
        }
        #[inline(always)]
        fn mask(bits: u16) -> M16 {
            M16::from_bits(bits)
        }
        #[inline(always)]
        unsafe fn load_masked(src: &[f32], s: usize, m: M16) -> F32x16 {
            // SAFETY: a full mask reads s..s + 16, in bounds by the caller's
            // guarantee; otherwise vmaskmovps reads only the lanes of m (masked-off
            // lanes never fault) and zeroes the others.
            unsafe {
                let p = src.as_ptr().add(s);
                if m.full() {
                    F32x16(_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)))
                } else {
                    let (lo, hi) = m.int();
                    F32x16(_mm256_maskload_ps(p, lo), _mm256_maskload_ps(p.add(8), hi))
                }
            }
        }
        #[inline(always)]
        unsafe fn add_into(self, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            // SAFETY: as the caller guarantees.
            unsafe {
                update(dst, s, m, |o, h| {
                    _mm256_add_ps(o, if h { self.1 } else { self.0 })
                })
            }
        }
        #[inline(always)]
        fn min_where(self, m: M16, o: F32x16) -> F32x16 {
            // vminps returns its second operand when either is NaN.
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                F32x16(
                    _mm256_blendv_ps(self.0, _mm256_min_ps(o.0, self.0), m.0),
                    _mm256_blendv_ps(self.1, _mm256_min_ps(o.1, self.1), m.1),
                )
            }
        }
        #[inline(always)]
        unsafe fn sub_into(self, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            // SAFETY: as the caller guarantees.
            unsafe {
                update(dst, s, m, |o, h| {
                    _mm256_sub_ps(o, if h { self.1 } else { self.0 })
                })
            }
        }
        #[inline(always)]
        unsafe fn add_product_into(self, a: F32x16, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            // SAFETY: as the caller guarantees.
            unsafe {
                update(dst, s, m, |o, h| {
                    if h {
                        _mm256_fmadd_ps(self.1, a.1, o)
                    } else {
                        _mm256_fmadd_ps(self.0, a.0, o)
                    }
                })
            }
        }
        #[inline(always)]
        fn sum(self) -> f64 {
            // The four quarters widened to f64 and added there, in a fixed order.
            // SAFETY: avx2 is enabled for this build.
            unsafe {
                let w = |x: __m128| _mm256_cvtps_pd(x);
                let a = _mm256_add_pd(
                    _mm256_add_pd(
                        w(_mm256_castps256_ps128(self.0)),
                        w(_mm256_extractf128_ps::<1>(self.0)),
                    ),
                    _mm256_add_pd(
                        w(_mm256_castps256_ps128(self.1)),
                        w(_mm256_extractf128_ps::<1>(self.1)),
                    ),
                );
                let b = _mm_add_pd(_mm256_castpd256_pd128(a), _mm256_extractf128_pd::<1>(a));
                _mm_cvtsd_f64(_mm_add_sd(b, _mm_unpackhi_pd(b, b)))
            }
        }
        #[inline(always)]
        fn min_lane(self) -> f64 {
            self.to_array().iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64
        }
    }

    /// The read-modify-write of the j-side updates: the lanes of `m` at `dst[s..]`
    /// replaced by `f(old, half)` (`half`: lanes 8–15), the other indices not
    /// touched — plain loads and stores for a full block, vmaskmovps otherwise.
    ///
    /// # Safety
    /// The caller owns those indices of `dst` (`DisjointMut`), and they are in bounds.
    #[inline(always)]
    unsafe fn update(
        dst: &DisjointMut<'_, f32>,
        s: usize,
        m: M16,
        f: impl Fn(__m256, bool) -> __m256,
    ) {
        unsafe {
            let p = dst.ptr_at(s);
            if m.full() {
                let (a, b) = (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)));
                _mm256_storeu_ps(p, f(a, false));
                _mm256_storeu_ps(p.add(8), f(b, true));
            } else {
                let (lo, hi) = m.int();
                let (a, b) = (_mm256_maskload_ps(p, lo), _mm256_maskload_ps(p.add(8), hi));
                _mm256_maskstore_ps(p, lo, f(a, false));
                _mm256_maskstore_ps(p.add(8), hi, f(b, true));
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
    use super::*;

    /// Sixteen f32 lanes as an array (the auto-vectoriser maps the lane loops).
    #[derive(Clone, Copy)]
    pub struct F32x16([f32; LANES32]);

    /// A lane mask.
    #[derive(Clone, Copy)]
    pub struct M16([bool; LANES32]);

    impl M16 {
        #[inline(always)]
        pub fn from_bits(bits: u16) -> M16 {
            M16(std::array::from_fn(|t| bits >> t & 1 == 1))
        }
    }

    impl BitAnd for M16 {
        type Output = M16;
        #[inline(always)]
        fn bitand(self, o: M16) -> M16 {
            M16(std::array::from_fn(|t| self.0[t] & o.0[t]))
        }
    }

    impl F32x16 {
        /// The lanes as an array.
        #[inline(always)]
        pub fn to_array(self) -> [f32; LANES32] {
            self.0
        }
    }

    macro_rules! binop {
        ($tr:ident, $f:ident, $op:tt) => {
            impl $tr for F32x16 {
                type Output = F32x16;
                #[inline(always)]
                fn $f(self, o: F32x16) -> F32x16 {
                    F32x16(std::array::from_fn(|t| self.0[t] $op o.0[t]))
                }
            }
        };
    }
    binop!(Add, add, +);
    binop!(Sub, sub, -);
    binop!(Mul, mul, *);
    binop!(Div, div, /);

    impl Neg for F32x16 {
        type Output = F32x16;
        #[inline(always)]
        fn neg(self) -> F32x16 {
            F32x16(self.0.map(|x| -x))
        }
    }

    impl Real for F32x16 {
        type Mask = M16;
        #[inline(always)]
        fn splat(x: f64) -> F32x16 {
            F32x16([x as f32; LANES32])
        }
        #[inline(always)]
        fn tiny() -> F32x16 {
            F32x16([f32::MIN_POSITIVE; LANES32])
        }
        #[inline(always)]
        fn sqrt(self) -> F32x16 {
            F32x16(self.0.map(f32::sqrt))
        }
        #[inline(always)]
        fn round_even(self) -> F32x16 {
            F32x16(self.0.map(f32::round_ties_even))
        }
        #[inline(always)]
        fn min(self, o: F32x16) -> F32x16 {
            F32x16(std::array::from_fn(|t| self.0[t].min(o.0[t])))
        }
        #[inline(always)]
        fn mul_add(self, a: F32x16, b: F32x16) -> F32x16 {
            F32x16(std::array::from_fn(|t| fma32(self.0[t], a.0[t], b.0[t])))
        }
        #[inline(always)]
        fn lt(self, o: F32x16) -> M16 {
            M16(std::array::from_fn(|t| self.0[t] < o.0[t]))
        }
        #[inline(always)]
        fn gt(self, o: F32x16) -> M16 {
            M16(std::array::from_fn(|t| self.0[t] > o.0[t]))
        }
        #[inline(always)]
        fn select(m: M16, a: F32x16, b: F32x16) -> F32x16 {
            F32x16(std::array::from_fn(
                |t| if m.0[t] { a.0[t] } else { b.0[t] },
            ))
        }
    }

    impl Lanes for F32x16 {
        #[inline(always)]
        fn none(m: M16) -> bool {
            !m.0.iter().any(|&b| b)
        }
        block_owner_sums!();
        type Elem = f32;
        const N: usize = LANES32;
        #[inline(always)]
        fn zero() -> F32x16 {
            F32x16([0.0; LANES32])
        }
        #[inline(always)]
        fn mask(bits: u16) -> M16 {
            M16::from_bits(bits)
        }
        #[inline(always)]
        unsafe fn load_masked(src: &[f32], s: usize, m: M16) -> F32x16 {
            F32x16(std::array::from_fn(|t| {
                if m.0[t] {
                    // SAFETY: in bounds by the caller's guarantee.
                    unsafe { *src.get_unchecked(s + t) }
                } else {
                    0.0
                }
            }))
        }
        #[inline(always)]
        unsafe fn add_into(self, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            for t in 0..LANES32 {
                if m.0[t] {
                    unsafe { dst.add(s + t, self.0[t]) };
                }
            }
        }
        #[inline(always)]
        fn min_where(self, m: M16, o: F32x16) -> F32x16 {
            F32x16(std::array::from_fn(|t| {
                if m.0[t] && o.0[t] < self.0[t] {
                    o.0[t]
                } else {
                    self.0[t]
                }
            }))
        }
        #[inline(always)]
        unsafe fn sub_into(self, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            for t in 0..LANES32 {
                if m.0[t] {
                    // SAFETY: the caller owns index s + t, in bounds.
                    unsafe { *dst.ptr_at(s + t) -= self.0[t] };
                }
            }
        }
        #[inline(always)]
        unsafe fn add_product_into(self, a: F32x16, dst: &DisjointMut<'_, f32>, s: usize, m: M16) {
            for t in 0..LANES32 {
                if m.0[t] {
                    // SAFETY: the caller owns index s + t, in bounds.
                    unsafe {
                        let p = dst.ptr_at(s + t);
                        *p = fma32(self.0[t], a.0[t], *p);
                    }
                }
            }
        }
        #[inline(always)]
        fn sum(self) -> f64 {
            self.0.iter().map(|&x| x as f64).sum()
        }
        #[inline(always)]
        fn min_lane(self) -> f64 {
            self.0.iter().fold(f32::INFINITY, |a, &b| a.min(b)) as f64
        }
    }
}
