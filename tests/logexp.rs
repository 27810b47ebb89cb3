//! The α switches' vectorisable ln and exp (`sph/logexp.rs`) against the standard
//! library, on their ranges and at their edges, and the switches' batch forms against
//! the scalar definitions they replace in the engine.

use proptest::prelude::*;
use sphturb::sph::artificial_viscosity::{cullen_dehnen2010, morris_monaghan1997};
use sphturb::sph::artificial_viscosity::{AvParams, Switch};
use sphturb::sph::logexp::{
    exp_neg, exp_neg_in_range, ln_from_u, ln_in_range, ratio_u, EXP_Y_MAX, LN_U_MAX,
};

/// |a − b| in units of the last place of b.
fn ulps(a: f64, b: f64) -> f64 {
    if a == b {
        return 0.0;
    }
    let ulp = f64::from_bits(b.abs().to_bits() + 1) - b.abs();
    (a - b).abs() / ulp
}

proptest! {
    /// ln x by the series (u from a = x, b = 1, so that both sides take the log of
    /// the same number) within 4 ulp of the standard library's `ln`.
    #[test]
    fn ln_series_matches_the_standard_library(x in 7.0f64 / 9.0..=9.0 / 7.0) {
        let u = ratio_u(x, 1.0);
        prop_assert!(ln_in_range(u));
        let (fast, libm) = (ln_from_u(u), x.ln());
        prop_assert!(ulps(fast, libm) <= 4.0, "x {x}: {fast} against {libm}");
    }

    /// e^{−y} by the series within 2 ulp of the standard library on [0, 1/16].
    #[test]
    fn exp_series_matches_the_standard_library(y in 0.0f64..=EXP_Y_MAX) {
        prop_assert!(exp_neg_in_range(y));
        let (fast, libm) = (exp_neg(y), (-y).exp());
        prop_assert!(ulps(fast, libm) <= 2.0, "y {y}: {fast} against {libm}");
    }

    /// The batch ∇·v of Morris–Monaghan and Cullen–Dehnen equals the scalar
    /// definition −ln(ρ/ρ_prev)/Δt: within a few ulp of the logarithm inside the
    /// series' range (the definition's own ρ/ρ_prev rounding, ≤ ½ ulp of 1 in the
    /// logarithm, is in the tolerance), exactly outside it.
    #[test]
    fn batch_divergence_is_the_definition(
        pairs in proptest::collection::vec((0.2f64..5.0, 0.5f64..2.0), 1..600),
        dt in 1e-4f64..0.1,
    ) {
        let rho_prev: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        let rho: Vec<f64> = pairs.iter().map(|p| p.0 * p.1).collect();
        let mut out = vec![0.0; rho.len()];
        morris_monaghan1997::divergences_from_density(&rho, &rho_prev, dt, &mut out);
        for i in 0..rho.len() {
            let exact = morris_monaghan1997::divergence_from_density(rho[i], rho_prev[i], dt);
            if ln_in_range(ratio_u(rho[i], rho_prev[i])) {
                let tol = (2.3e-16 + 1e-15 * (exact * dt).abs()) / dt;
                prop_assert!((out[i] - exact).abs() <= tol, "{i}: {} against {exact}", out[i]);
            } else {
                prop_assert_eq!(out[i], exact, "{} outside the series' range", i);
            }
        }
    }
}

#[test]
fn ranges_end_where_the_series_stop_being_accurate() {
    assert!(ln_in_range(LN_U_MAX) && ln_in_range(-LN_U_MAX) && ln_in_range(0.0));
    assert!(!ln_in_range(LN_U_MAX * (1.0 + 1e-15)) && !ln_in_range(f64::NAN));
    assert!(exp_neg_in_range(0.0) && exp_neg_in_range(EXP_Y_MAX));
    assert!(!exp_neg_in_range(-1e-300) && !exp_neg_in_range(EXP_Y_MAX * (1.0 + 1e-15)));
    assert!(!exp_neg_in_range(f64::NAN));
    // At the range's ends the series still hold their accuracy.
    for x in [7.0 / 9.0, 9.0 / 7.0, 1.0] {
        assert!(ulps(ln_from_u(ratio_u(x, 1.0)), x.ln()) <= 4.0, "x {x}");
    }
    assert!(ulps(exp_neg(EXP_Y_MAX), (-EXP_Y_MAX).exp()) <= 2.0);
    assert_eq!(ln_from_u(0.0), 0.0);
    assert_eq!(exp_neg(0.0), 1.0);
}

/// Cullen–Dehnen's batch decay factors e^{−Δt/τ} against `exp`, with sound speeds
/// that put some exponents beyond the series' range (taken by `exp`, exactly).
#[test]
fn batch_decay_is_the_exponential() {
    let av = AvParams {
        switch: Switch::CullenDehnen,
        alpha: 1.0,
        alpha_min: 0.0,
        alpha_max: 2.0,
        beta: 2.0,
        decay: 0.2,
        limiter_every: 1,
        h: 0.6,
    };
    let dt = 0.02;
    // Δt/τ = Δt C c/h: c = 0.1 … 30 gives 6.7e-4 … 0.2.
    let c: Vec<f64> = (0..700)
        .map(|i| 0.1 + 30.0 * (i as f64 / 699.0).powi(3))
        .collect();
    let mut out = vec![0.0; c.len()];
    cullen_dehnen2010::decays(&av, &c, dt, &mut out);
    let mut beyond = 0;
    for i in 0..c.len() {
        let y = cullen_dehnen2010::decay_exponent(&av, c[i], dt);
        if exp_neg_in_range(y) {
            assert!(ulps(out[i], (-y).exp()) <= 2.0, "c {}: {}", c[i], out[i]);
        } else {
            beyond += 1;
            assert_eq!(out[i], (-y).exp(), "c {}", c[i]);
        }
        // The engine's step with it is the scalar step to those ulp.
        let inputs = cullen_dehnen2010::Inputs {
            alpha: 1.5,
            div_v: 0.1,
            ddiv_dt: 0.0,
            curl2: 0.0,
            c: c[i],
        };
        let (a, b) = (
            cullen_dehnen2010::step_with_decay(&av, inputs, out[i]),
            cullen_dehnen2010::step(&av, inputs, dt),
        );
        assert!(ulps(a, b) <= 4.0, "c {}: {a} against {b}", c[i]);
    }
    assert!(beyond > 0 && beyond < c.len(), "both paths taken: {beyond}");
}
