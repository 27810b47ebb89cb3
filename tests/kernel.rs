//! Kernels: unit integral (quadrature), W′ equal to a finite difference of W,
//! compact support, for every kernel.
#![allow(clippy::needless_range_loop)]

use sphturb::sph::kernel::{Kernel, Lucy, WendlandC2, WendlandC4};
use std::f64::consts::PI;

fn integral<K: Kernel>(k: &K) -> f64 {
    // Composite Simpson on [0, h] of 4π r² W(r).
    let m = 20_000;
    let h = k.h();
    let dr = h / m as f64;
    let f = |r: f64| 4.0 * PI * r * r * k.w(r);
    let mut s = f(0.0) + f(h);
    for i in 1..m {
        s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(i as f64 * dr);
    }
    s * dr / 3.0
}

fn check<K: Kernel>(k: K, name: &str) {
    let h = k.h();
    let i = integral(&k);
    assert!((i - 1.0).abs() < 1e-10, "{name}: ∫W = {i}");
    for q in [0.05, 0.2, 1.0 / 3.0, 0.5, 0.7, 0.9, 0.99] {
        let r = q * h;
        let e = 1e-6 * h;
        let fd = (k.w(r + e) - k.w(r - e)) / (2.0 * e);
        let an = k.dw_dr(r);
        assert!(
            (fd - an).abs() <= 1e-6 * an.abs().max(1e-3 * k.w(0.0) / h),
            "{name}: W′({q}h) = {an}, finite difference {fd}"
        );
        assert!(an < 0.0, "{name}: W′ must be negative inside the support");
        assert!((k.dw_dr_over_r(r) * r - an).abs() <= 1e-12 * an.abs());
    }
    for r in [h, 1.0001 * h, 2.0 * h] {
        assert_eq!(k.w(r), 0.0, "{name}: W({r}) must vanish");
        assert_eq!(k.dw_dr(r), 0.0, "{name}: W′({r}) must vanish");
    }
}

#[test]
fn lucy_normalised_and_gradient_consistent() {
    check(Lucy::new(1.0), "lucy h=1");
    check(Lucy::new(0.37), "lucy h=0.37");
    // Paper eq 13: w0 = 105/(16π h³) at the origin.
    assert!((Lucy::new(2.0).w(0.0) - 105.0 / (16.0 * PI * 8.0)).abs() < 1e-15);
}

#[test]
fn wendland_c2_normalised_and_gradient_consistent() {
    check(WendlandC2::new(1.0), "wendland-c2");
    check(WendlandC2::new(0.37), "wendland-c2 h=0.37");
}

#[test]
fn wendland_c4_normalised_and_gradient_consistent() {
    check(WendlandC4::new(1.0), "wendland-c4");
    check(WendlandC4::new(0.37), "wendland-c4 h=0.37");
}
