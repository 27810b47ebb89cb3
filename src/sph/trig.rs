//! sin and cos of a block of positions at once, for the Kida–Orszag forcing (eq 10
//! needs sin x_β and cos x_β of every particle every step).
//!
//! Written once over [`Real`], so a block of eight is one vector evaluation and the
//! scalar form is the same arithmetic lane by lane. Method: reduction by π/2 in two
//! parts (Cody–Waite: k = round(2x/π), r = (x − k P1) − k P1t, P1 the leading 33 bits
//! of π/2, so k P1 is exact), then the minimax kernels of fdlibm's `__kernel_sin`
//! and `__kernel_cos` on |r| ≤ π/4 (their published coefficients), and the
//! quadrant k mod 4 swaps and negates them.
//!
//! Invariants: for |x| ≤ 1e5 (positions lie in [0, 2π) up to a skin) the result is
//! within a few units in the last place of the correctly rounded value (tested
//! against the standard library in `tests/trig.rs`); no branch, no table.

// The coefficients are written with the digits fdlibm publishes (more than an f64
// holds), so that they can be checked against the source.
#![allow(clippy::excessive_precision)]

use super::simd::Real;
use std::f64::consts::FRAC_2_PI as TWO_OVER_PI;

const PIO2_1: f64 = 1.570_796_326_734_125_6; // first 33 bits of π/2
const PIO2_1T: f64 = 6.077_100_506_506_192_2e-11; // π/2 − PIO2_1

const S1: f64 = -1.666_666_666_666_663_2e-1;
const S2: f64 = 8.333_333_333_322_489_5e-3;
const S3: f64 = -1.984_126_982_985_795e-4;
const S4: f64 = 2.755_731_370_707_006_8e-6;
const S5: f64 = -2.505_076_025_340_686_3e-8;
const S6: f64 = 1.589_690_995_211_55e-10;

const C1: f64 = 4.166_666_666_666_660_2e-2;
const C2: f64 = -1.388_888_888_887_411e-3;
const C3: f64 = 2.480_158_728_947_673e-5;
const C4: f64 = -2.755_731_435_139_066_3e-7;
const C5: f64 = 2.087_572_321_298_175e-9;
const C6: f64 = -1.135_964_755_778_819_5e-11;

/// (sin x, cos x), for |x| ≤ 1e5.
#[inline(always)]
pub fn sin_cos<R: Real>(x: R) -> (R, R) {
    let c = R::splat;
    let k = (x * c(TWO_OVER_PI)).round_even();
    let r = (x - k * c(PIO2_1)) - k * c(PIO2_1T);
    let z = r * r;
    // sin r (fdlibm __kernel_sin, no tail).
    let rs = c(S2) + z * (c(S3) + z * (c(S4) + z * (c(S5) + z * c(S6))));
    let s = r + z * r * (c(S1) + z * rs);
    // cos r (fdlibm __kernel_cos, no tail): 1 − z/2 split so the rounding of w is
    // recovered.
    let rc = z * (c(C1) + z * (c(C2) + z * (c(C3) + z * (c(C4) + z * (c(C5) + z * c(C6))))));
    let hz = c(0.5) * z;
    let w = c(1.0) - hz;
    let co = w + (((c(1.0) - w) - hz) + z * rc);
    // Quadrant q = k mod 4 (k − 4 round((k − 1.5)/4) ∈ {0, 1, 2, 3}).
    let q = k - c(4.0) * ((k - c(1.5)) * c(0.25)).round_even();
    let odd = R::select(q.gt(c(1.5)), q - c(2.0), q).gt(c(0.5));
    let sin_neg = q.gt(c(1.5));
    let cos_neg = R::select(q.gt(c(2.5)), q - c(4.0), q).gt(c(0.5));
    let (sv, cv) = (R::select(odd, co, s), R::select(odd, s, co));
    (R::select(sin_neg, -sv, sv), R::select(cos_neg, -cv, cv))
}
