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
