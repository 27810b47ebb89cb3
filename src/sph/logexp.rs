//! ln x near 1 and e^{−y} for small y ≥ 0, in a form the compiler vectorises: the
//! arguments the α switches of the artificial viscosity meet every step.
//!
//! The switches read ∇·v_i = −ln(ρ_i^{n+1}/ρ_i^n)/Δt, whose ratio lies within a few
//! per cent of 1 (a step moves particles by a small fraction of h), and the
//! Cullen–Dehnen decay e^{−Δt/τ_i} with Δt/τ_i = Δt C c_i/h ~ 10⁻³. The standard
//! library's `ln` and `exp` are calls that keep the per-particle loops scalar
//! (Cullen–Dehnen's update took 0.8 ms of a 28 ms step at 32³, 0.3 ms with these,
//! docs/performance.md); these are polynomials that the
//! loops evaluate eight particles at a time, each valid on a stated range, and the
//! callers hand the (rare) arguments outside it to the standard library.
//!
//! * ln(a/b) = 2 atanh u = 2 Σ_{k≥0} u^{2k+1}/(2k+1), u = (a − b)/(a + b), for
//!   |u| ≤ [`LN_U_MAX`] = 1/8 (a/b ∈ [7/9, 9/7]). The terms through u¹⁹ are kept; the
//!   first dropped one is below 2⁻⁵³ of the sum. a − b is exact there (Sterbenz), so
//!   u carries one rounding and the result a few ulp of the Horner sum.
//! * e^{−y} = Σ_{k≥0} (−y)^k/k! for 0 ≤ y ≤ [`EXP_Y_MAX`] = 1/16, through y¹⁰ (the
//!   first dropped term is below 2⁻⁵³).
//!
//! Invariants (tested in `tests/logexp.rs` against the standard library): within
//! a few ulp of `f64::ln` / `f64::exp` on their ranges; [`ln_in_range`] and
//! [`exp_neg_in_range`] say exactly where that holds.

use super::simd::fma64;

/// The largest |u| = |a − b|/(a + b) for which [`ln_from_u`] is accurate.
pub const LN_U_MAX: f64 = 0.125;

/// The largest y for which [`exp_neg`] is accurate.
pub const EXP_Y_MAX: f64 = 0.0625;

/// u = (a − b)/(a + b), the argument of ln(a/b) = 2 atanh u ([`ln_from_u`]). For a
/// and b within a factor of two of each other a − b is exact (Sterbenz), so u carries
/// one rounding: more accurate than forming a/b first.
#[inline(always)]
pub fn ratio_u(a: f64, b: f64) -> f64 {
    (a - b) / (a + b)
}

/// Whether [`ln_from_u`] is accurate at u (|u| ≤ [`LN_U_MAX`]; false for NaN).
#[inline(always)]
pub fn ln_in_range(u: f64) -> bool {
    u.abs() <= LN_U_MAX
}

/// ln x = 2 atanh u for u = (x − 1)/(x + 1) in range ([`ln_in_range`]); with u from
/// [`ratio_u`], ln(a/b). No branch, no call.
#[inline(always)]
pub fn ln_from_u(u: f64) -> f64 {
    let u2 = u * u;
    // 1 + u²/3 + u⁴/5 + … + u¹⁸/19, by Horner.
    let mut s = LN_COEF[9];
    for &c in LN_COEF[..9].iter().rev() {
        s = fma64(s, u2, c);
    }
    2.0 * u * s
}

/// 1/(2k + 1), k = 0..=9: the atanh series' coefficients.
const LN_COEF: [f64; 10] = {
    let mut c = [0.0; 10];
    let mut k = 0;
    while k < 10 {
        c[k] = 1.0 / (2 * k + 1) as f64;
        k += 1;
    }
    c
};

/// (−1)^k/k!, k = 0..=10: the exponential series' coefficients of e^{−y}.
const EXP_COEF: [f64; 11] = {
    let mut c = [1.0; 11];
    let mut k = 1;
    while k < 11 {
        c[k] = -c[k - 1] / k as f64;
        k += 1;
    }
    c
};

/// Whether [`exp_neg`] is accurate at y (0 ≤ y ≤ 1/16; false for NaN).
#[inline(always)]
pub fn exp_neg_in_range(y: f64) -> bool {
    (0.0..=EXP_Y_MAX).contains(&y)
}

/// e^{−y} for small y ≥ 0 ([`exp_neg_in_range`]); no branch, no call.
#[inline(always)]
pub fn exp_neg(y: f64) -> f64 {
    // Σ_{k=0}^{10} (−1)^k y^k/k!, by Horner.
    let mut s = EXP_COEF[10];
    for &c in EXP_COEF[..10].iter().rev() {
        s = fma64(s, y, c);
    }
    s
}
