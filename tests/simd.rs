//! The eight-lane block arithmetic of the pair loops (`sph/simd.rs`) against the
//! scalar definitions: masked loads (zeros past the range, no read past the slice),
//! lane sums, comparisons, masks and selects.

use proptest::prelude::*;
use sphturb::sph::simd::{F64x8, Real, LANES, M8};

proptest! {
    #[test]
    fn masked_blocks_match_scalar_lanes(v in prop::collection::vec(-1e3f64..1e3, 1..40), s_frac in 0.0f64..1.0) {
        let s = ((v.len() - 1) as f64 * s_frac) as usize;
        let m = (v.len() - s).min(LANES);
        let block = F64x8::load(&v, s, m);
        let a = block.to_array();
        for t in 0..LANES {
            // Lanes past the range read as zero (no read past the slice).
            prop_assert_eq!(a[t], if t < m { v[s + t] } else { 0.0 });
        }
        let want: f64 = v[s..s + m].iter().sum();
        prop_assert!((block.sum() - want).abs() <= 1e-12 * v[s..s + m].iter().map(|x| x.abs()).sum::<f64>());
        let pos = block.gt(F64x8::splat(0.0)) & M8::first(m);
        prop_assert_eq!(pos.count() as usize, v[s..s + m].iter().filter(|&&x| x > 0.0).count());
        let sel = F64x8::select(pos, block, F64x8::splat(-7.0)).to_array();
        for t in 0..LANES {
            let want = if t < m && v[s + t] > 0.0 { v[s + t] } else { -7.0 };
            prop_assert_eq!(sel[t], want);
        }
    }
}

proptest! {
    /// The sixteen-lane f32 blocks of the mixed-precision passes: masked loads read
    /// only the block's lanes, sums are formed in f64, selects pick per lane.
    #[test]
    fn f32_blocks_match_scalar_lanes(v in prop::collection::vec(-1e3f32..1e3, 1..60), s_frac in 0.0f64..1.0) {
        use sphturb::sph::simd::Lanes;
        use sphturb::sph::simd32::{F32x16, LANES32};
        let s = ((v.len() - 1) as f64 * s_frac) as usize;
        let m = (v.len() - s).min(LANES32);
        let valid = <F32x16 as Lanes>::mask(((1u32 << m) - 1) as u16);
        // SAFETY: lanes t < m read v[s + t], in bounds.
        let block = unsafe { <F32x16 as Lanes>::load_masked(&v, s, valid) };
        let a = block.to_array();
        for t in 0..LANES32 {
            prop_assert_eq!(a[t], if t < m { v[s + t] } else { 0.0 });
        }
        let want: f64 = v[s..s + m].iter().map(|&x| x as f64).sum();
        prop_assert!((Lanes::sum(block) - want).abs() <= 1e-12 * v[s..s + m].iter().map(|x| x.abs() as f64).sum::<f64>());
        let pos = block.gt(F32x16::splat(0.0)) & valid;
        let sel = F32x16::select(pos, block, F32x16::splat(-7.0)).to_array();
        for t in 0..LANES32 {
            let want = if t < m && v[s + t] > 0.0 { v[s + t] } else { -7.0 };
            prop_assert_eq!(sel[t], want);
        }
    }
}
