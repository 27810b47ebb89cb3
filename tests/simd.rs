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

proptest! {
    /// The j-side read-modify-writes of the half-list passes with any lane mask
    /// (full blocks take plain loads and stores, others masked ones): the lanes of
    /// the mask change by exactly the scalar operation, every other index of the
    /// array keeps its value (another task may own it). Masked loads of any lane
    /// pattern read those lanes and zeros, also at the end of the slice.
    #[test]
    fn masked_updates_touch_only_their_lanes(
        v in prop::collection::vec(-1e3f64..1e3, 8..40),
        a in prop::collection::vec(-1e3f64..1e3, 8),
        b in prop::collection::vec(-1e3f64..1e3, 8),
        bits in any::<u8>(),
        s_frac in 0.0f64..1.0,
    ) {
        use sphturb::sph::par::DisjointMut;
        use sphturb::sph::simd::{fma64, Lanes};
        let s = ((v.len() - LANES) as f64 * s_frac) as usize;
        let blk = |x: &[f64]| F64x8::load(x, 0, LANES);
        let (x, y) = (blk(&a), blk(&b));
        let m = M8::from_bits(bits);
        let on = |t: usize| bits >> t & 1 == 1;
        prop_assert_eq!(m.count(), bits.count_ones());
        // SAFETY: s + 8 ≤ len.
        let loaded = unsafe { <F64x8 as Lanes>::load_masked(&v, s, m) }.to_array();
        for t in 0..LANES {
            prop_assert_eq!(loaded[t], if on(t) { v[s + t] } else { 0.0 });
        }
        for op in 0..3 {
            let mut w = v.clone();
            {
                let d = DisjointMut::new(&mut w);
                // SAFETY: this test owns every index; s + 8 ≤ len.
                unsafe {
                    match op {
                        0 => x.add_into(&d, s, m),
                        1 => x.sub_into(&d, s, m),
                        _ => x.add_product_into(y, &d, s, m),
                    }
                }
            }
            for (k, (&got, &old)) in w.iter().zip(&v).enumerate() {
                let lane = k.wrapping_sub(s);
                let want = if lane < LANES && on(lane) {
                    match op {
                        0 => old + a[lane],
                        1 => old - a[lane],
                        _ => fma64(a[lane], b[lane], old),
                    }
                } else {
                    old
                };
                prop_assert_eq!(got.to_bits(), want.to_bits(), "op {} index {}", op, k);
            }
        }
        // Lane arithmetic against the scalar definitions.
        let mw = x.min_where(m, y).to_array();
        let fma = x.mul_add(y, y).to_array();
        let neg = (-x).to_array();
        let mn = x.min(y).to_array();
        let rt = (x * x).sqrt().to_array();
        let rd = (x * F64x8::splat(0.5)).round_even().to_array();
        for t in 0..LANES {
            prop_assert_eq!(mw[t], if on(t) { a[t].min(b[t]) } else { a[t] });
            prop_assert_eq!(fma[t].to_bits(), fma64(a[t], b[t], b[t]).to_bits());
            prop_assert_eq!(neg[t].to_bits(), (-a[t]).to_bits());
            prop_assert_eq!(mn[t], a[t].min(b[t]));
            prop_assert_eq!(rt[t], (a[t] * a[t]).sqrt());
            prop_assert_eq!(rd[t], (a[t] * 0.5).round_ties_even());
        }
    }
}

proptest! {
    /// As `masked_updates_touch_only_their_lanes`, for the sixteen f32 lanes.
    #[test]
    fn f32_masked_updates_touch_only_their_lanes(
        v in prop::collection::vec(-1e3f32..1e3, 16..60),
        a in prop::collection::vec(-1e3f32..1e3, 16),
        b in prop::collection::vec(-1e3f32..1e3, 16),
        bits in any::<u16>(),
        s_frac in 0.0f64..1.0,
    ) {
        use sphturb::sph::par::DisjointMut;
        use sphturb::sph::simd::{fma32, Lanes};
        use sphturb::sph::simd32::{F32x16, LANES32};
        let s = ((v.len() - LANES32) as f64 * s_frac) as usize;
        let all = <F32x16 as Lanes>::mask(u16::MAX);
        // SAFETY: 16 values each.
        let (x, y) = unsafe { (F32x16::load_masked(&a, 0, all), F32x16::load_masked(&b, 0, all)) };
        let m = <F32x16 as Lanes>::mask(bits);
        let on = |t: usize| bits >> t & 1 == 1;
        // SAFETY: s + 16 ≤ len.
        let loaded = unsafe { F32x16::load_masked(&v, s, m) }.to_array();
        for t in 0..LANES32 {
            prop_assert_eq!(loaded[t], if on(t) { v[s + t] } else { 0.0 });
        }
        for op in 0..3 {
            let mut w = v.clone();
            {
                let d = DisjointMut::new(&mut w);
                // SAFETY: this test owns every index; s + 16 ≤ len.
                unsafe {
                    match op {
                        0 => x.add_into(&d, s, m),
                        1 => x.sub_into(&d, s, m),
                        _ => x.add_product_into(y, &d, s, m),
                    }
                }
            }
            for (k, (&got, &old)) in w.iter().zip(&v).enumerate() {
                let lane = k.wrapping_sub(s);
                let want = if lane < LANES32 && on(lane) {
                    match op {
                        0 => old + a[lane],
                        1 => old - a[lane],
                        _ => fma32(a[lane], b[lane], old),
                    }
                } else {
                    old
                };
                prop_assert_eq!(got.to_bits(), want.to_bits(), "op {} index {}", op, k);
            }
        }
        let mw = x.min_where(m, y).to_array();
        for t in 0..LANES32 {
            prop_assert_eq!(mw[t], if on(t) { a[t].min(b[t]) } else { a[t] });
        }
    }
}

proptest! {
    /// The owner sums (`Lanes::Acc`: on AVX2 each block's two halves folded into one
    /// register) against the scalar sums over all blocks and lanes: Σ x and Σ x·a,
    /// to the round-off of a sum in another order; and `none` is "no lane set".
    #[test]
    fn owner_accumulators_sum_every_lane_of_every_block(
        x in prop::collection::vec(-1e3f64..1e3, 8..80),
        a in prop::collection::vec(-1e3f64..1e3, 80),
        bits in any::<u8>(),
    ) {
        use sphturb::sph::simd::Lanes;
        let blocks = x.len() / LANES;
        let (mut s, mut p) = (F64x8::acc_zero(), F64x8::acc_zero());
        let (mut want_s, mut want_p, mut scale) = (0.0, 0.0, 0.0);
        for b in 0..blocks {
            let xb = F64x8::load(&x, b * LANES, LANES);
            let ab = F64x8::load(&a, b * LANES, LANES);
            s = xb.acc_add(s);
            p = xb.acc_mul_add(ab, p);
            for t in 0..LANES {
                let (xi, ai) = (x[b * LANES + t], a[b * LANES + t]);
                want_s += xi;
                want_p += xi * ai;
                scale += (xi * ai).abs() + xi.abs();
            }
        }
        prop_assert!((F64x8::acc_sum(s) - want_s).abs() <= 1e-13 * scale);
        prop_assert!((F64x8::acc_sum(p) - want_p).abs() <= 1e-13 * scale);
        prop_assert_eq!(<F64x8 as Lanes>::none(M8::from_bits(bits)), bits == 0);
        let m32 = <sphturb::sph::simd32::F32x16 as Lanes>::mask(bits as u16 * 257);
        prop_assert_eq!(<sphturb::sph::simd32::F32x16 as Lanes>::none(m32), bits == 0);
    }
}

proptest! {
    /// The pair passes skip a block whose lanes all have r² ≥ `skip_cut2(h)`; that
    /// is exact only if every such lane adds exactly zero: W and W′/r vanish there
    /// for every kernel, evaluated in f64 and in f32 as the passes evaluate them.
    #[test]
    fn pairs_beyond_the_skip_cut_add_exactly_zero(h in 1e-3f64..10.0, u in 0.0f64..1e-4, k in 0usize..3) {
        use sphturb::sph::density::skip_cut2;
        use sphturb::sph::kernel::{Lucy, WendlandC2, WendlandC4};
        let r2 = skip_cut2(h) * (1.0 + u);
        let ok = match k {
            0 => adds_nothing(Lucy::new(h), r2),
            1 => adds_nothing(WendlandC2::new(h), r2),
            _ => adds_nothing(WendlandC4::new(h), r2),
        };
        prop_assert!(ok, "h = {h}, r² = {r2}: a pair beyond the cut adds something");
    }
}

/// Whether W and W′/r vanish at r² in f64 and in f32 lanes.
fn adds_nothing<K: sphturb::sph::kernel::Kernel>(kern: K, r2: f64) -> bool {
    use sphturb::sph::simd32::F32x16;
    let r = F64x8::splat(r2).sqrt();
    let r32 = F32x16::splat(r2).sqrt();
    kern.w_at(r).to_array()[0] == 0.0
        && kern.dw_dr_over_r_at(r).to_array()[0] == 0.0
        && kern.w_at(r32).to_array()[0] == 0.0
        && kern.dw_dr_over_r_at(r32).to_array()[0] == 0.0
}
