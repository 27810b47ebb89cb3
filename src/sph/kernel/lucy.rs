//! Lucy kernel, paper eq 13 (L. Lucy, Astron. J. 82, 1013, 1977):
//! W(r, h) = 105/(16π h³) (1 + 3q)(1 − q)³ for q = r/h < 1, else 0;
//! dW/dr = −105/(16π h⁴) · 12 q (1 − q)².

use super::Kernel;
use crate::sph::simd::Real;
use std::f64::consts::PI;

#[derive(Clone, Copy, Debug)]
pub struct Lucy {
    h: f64,
    inv_h: f64,
    w0: f64,
    /// 12 w0 / h²: W′/r = −g (1 − q)².
    g: f64,
}

impl Lucy {
    pub fn new(h: f64) -> Self {
        let w0 = 105.0 / (16.0 * PI * h * h * h);
        Lucy {
            h,
            inv_h: 1.0 / h,
            w0,
            g: 12.0 * w0 / (h * h),
        }
    }
}

impl Kernel for Lucy {
    #[inline(always)]
    fn h(&self) -> f64 {
        self.h
    }
    fn scaled(&self, c: f64) -> Self {
        Lucy {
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
        let c = |x: f64| R::splat(x);
        // w0 (1 + 3q) a³, with 1 + 3q as one fused multiply–add.
        c(self.w0) * q.mul_add(c(3.0), c(1.0)) * (a * a * a)
    }
    #[inline(always)]
    fn dw_dr_over_r_at<R: Real>(&self, r: R) -> R {
        // q clamped to 1, where every polynomial here vanishes: W = W′ = 0 for r ≥ h
        // without a branch (the pair loops stay branch-free).
        let q = (r * R::splat(self.inv_h)).min(R::splat(1.0));
        let a = R::splat(1.0) - q;
        R::splat(-self.g) * a * a
    }
}
