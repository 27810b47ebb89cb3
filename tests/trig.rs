//! The forcing's block sin/cos (`sph/trig.rs`) against the standard library, scalar
//! and eight lanes at a time, over positions in and somewhat beyond the box.

use sphturb::sph::simd::{F64x8, LANES};
use sphturb::sph::trig::sin_cos;

/// Largest |ours − std| over the points, in units of 2⁻⁵³ (half an ulp of 1).
fn worst(points: &[f64]) -> f64 {
    let mut e: f64 = 0.0;
    for &x in points {
        let (s, c) = sin_cos(x);
        e = e.max((s - x.sin()).abs()).max((c - x.cos()).abs());
    }
    e / f64::EPSILON * 2.0
}

#[test]
fn sin_cos_matches_the_standard_library_to_a_few_ulp() {
    // Dense over [−1, 2π + 1] (positions, with a skin's excursion), plus the
    // quadrant boundaries and a few larger arguments.
    let mut pts: Vec<f64> = (0..200_001)
        .map(|i| -1.0 + (2.0 * std::f64::consts::PI + 2.0) * i as f64 / 200_000.0)
        .collect();
    for k in -8..=8 {
        let b = k as f64 * std::f64::consts::FRAC_PI_4;
        pts.extend([b, b.next_up(), b.next_down(), b + 1e-9, b - 1e-9]);
    }
    pts.extend([0.0, -0.0, 1e-300, 123.456, -987.654, 3.0e4, 9.9e4]);
    let e = worst(&pts);
    if std::env::var_os("SPHTURB_PRINT_ERRORS").is_some() {
        println!("worst error {e} half-ulps of 1 over {} points", pts.len());
    }
    assert!(e <= 4.0, "worst error {e} half-ulps of 1");
    // sin² + cos² = 1 and exact values where they are exact.
    assert_eq!(sin_cos(0.0f64), (0.0, 1.0));
    // The block evaluation is the scalar one lane by lane.
    for chunk in pts.chunks(LANES) {
        let m = chunk.len();
        let (s, c) = sin_cos(F64x8::load(chunk, 0, m));
        let (s, c) = (s.to_array(), c.to_array());
        for t in 0..m {
            let (ws, wc) = sin_cos(chunk[t]);
            assert_eq!(
                (s[t].to_bits(), c[t].to_bits()),
                (ws.to_bits(), wc.to_bits()),
                "x = {}",
                chunk[t]
            );
        }
    }
}
