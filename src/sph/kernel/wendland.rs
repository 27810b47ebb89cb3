//! Wendland kernels in 3D (H. Wendland, Adv. Comput. Math. 4, 389, 1995), with support h,
//! as recommended against the pairing instability by Dehnen & Aly (MNRAS 425, 1068, 2012):
//!
//! * C2: W = 21/(2π h³) (1 − q)⁴ (1 + 4q);           dW/dr = −21/(2π h⁴) · 20 q (1 − q)³
//! * C4: W = 495/(32π h³) (1 − q)⁶ (1 + 6q + 35q²/3); dW/dr = −495/(32π h⁴) · (56/3) q (1 + 5q)(1 − q)⁵

use super::Kernel;
use crate::sph::simd::Real;
use std::f64::consts::PI;

#[derive(Clone, Copy, Debug)]
pub struct WendlandC2 {
    h: f64,
    inv_h: f64,
    w0: f64,
    g: f64,
}

impl WendlandC2 {
    pub fn new(h: f64) -> Self {
        let w0 = 21.0 / (2.0 * PI * h * h * h);
        WendlandC2 {
            h,
            inv_h: 1.0 / h,
            w0,
            g: 20.0 * w0 / (h * h),
        }
    }
}

impl Kernel for WendlandC2 {
    #[inline(always)]
    fn h(&self) -> f64 {
        self.h
    }
    fn scaled(&self, c: f64) -> Self {
        WendlandC2 {
            w0: c * self.w0,
            g: c * self.g,
            ..*self
        }
    }
    #[inline(always)]
    fn w_at<R: Real>(&self, r: R) -> R {
        // q clamped to 1, where every polynomial here vanishes: W = W′ = 0 for r ≥ h
        // without a branch (the pair loops stay branch-free).
        let q = (r * R::splat(self.inv_h)).min(R::splat(1.0));
        let a = R::splat(1.0) - q;
        let a2 = a * a;
        let c = |x: f64| R::splat(x);
        c(self.w0) * a2 * a2 * (c(1.0) + c(4.0) * q)
    }
    #[inline(always)]
    fn dw_dr_over_r_at<R: Real>(&self, r: R) -> R {
        // q clamped to 1, where every polynomial here vanishes: W = W′ = 0 for r ≥ h
        // without a branch (the pair loops stay branch-free).
        let q = (r * R::splat(self.inv_h)).min(R::splat(1.0));
        let a = R::splat(1.0) - q;
        R::splat(-self.g) * a * a * a
    }
}

#[derive(Clone, Copy, Debug)]
pub struct WendlandC4 {
    h: f64,
    inv_h: f64,
    w0: f64,
    g: f64,
}

impl WendlandC4 {
    pub fn new(h: f64) -> Self {
        let w0 = 495.0 / (32.0 * PI * h * h * h);
        WendlandC4 {
            h,
            inv_h: 1.0 / h,
            w0,
            g: (56.0 / 3.0) * w0 / (h * h),
        }
    }
}

impl Kernel for WendlandC4 {
    #[inline(always)]
    fn h(&self) -> f64 {
        self.h
    }
    fn scaled(&self, c: f64) -> Self {
        WendlandC4 {
            w0: c * self.w0,
            g: c * self.g,
            ..*self
        }
    }
    #[inline(always)]
    fn w_at<R: Real>(&self, r: R) -> R {
        // q clamped to 1, where every polynomial here vanishes: W = W′ = 0 for r ≥ h
        // without a branch (the pair loops stay branch-free).
        let q = (r * R::splat(self.inv_h)).min(R::splat(1.0));
        let a = R::splat(1.0) - q;
        let a2 = a * a;
        let c = |x: f64| R::splat(x);
        c(self.w0) * a2 * a2 * a2 * (c(1.0) + c(6.0) * q + c(35.0 / 3.0) * q * q)
    }
    #[inline(always)]
    fn dw_dr_over_r_at<R: Real>(&self, r: R) -> R {
        // q clamped to 1, where every polynomial here vanishes: W = W′ = 0 for r ≥ h
        // without a branch (the pair loops stay branch-free).
        let q = (r * R::splat(self.inv_h)).min(R::splat(1.0));
        let a = R::splat(1.0) - q;
        let a2 = a * a;
        let c = |x: f64| R::splat(x);
        c(-self.g) * (c(1.0) + c(5.0) * q) * a2 * a2 * a
    }
}
