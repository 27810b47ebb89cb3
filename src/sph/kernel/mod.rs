//! Smoothing kernels W(r, h) with compact support radius `h` (the paper's convention:
//! h = κΔx is the full support, W = 0 for r ≥ h).
//!
//! Every kernel is normalised in three dimensions, ∫ W d³r = 1, and exposes
//! `w(r)` and `dw_dr(r)` (≤ 0 on 0 < r < h). The hot loops are generic over the
//! [`Kernel`] trait, so the choice of kernel is made once per pass, not once per pair.
//!
//! Invariants (tested in `tests/kernel.rs`): unit integral by quadrature, `dw_dr`
//! equal to a finite difference of `w`, W(h) = 0 and W'(h) = 0.

mod lucy;
mod wendland;

pub use lucy::Lucy;
pub use wendland::{WendlandC2, WendlandC4};

use super::simd::Real;
use serde::{Deserialize, Serialize};

/// A radial SPH kernel with compact support `h`. Implementations evaluate their
/// polynomial at q = min(r/h, 1), where it vanishes, so the pair loops need no
/// branch on r < h (a mispredicted branch per pair cost 40% of the density pass).
/// Each is written once over [`Real`], so the scalar form the tests call and the
/// eight-lane form of the passes are the same code.
pub trait Kernel: Copy + Send + Sync {
    /// Support radius h.
    fn h(&self) -> f64;
    /// W(r) for a scalar or a block of distances; zero for r ≥ h.
    fn w_at<R: Real>(&self, r: R) -> R;
    /// W′(r)/r, finite at r → 0 (every kernel here has W′ ∝ r near the origin).
    fn dw_dr_over_r_at<R: Real>(&self, r: R) -> R;
    /// W(r); zero for r ≥ h.
    #[inline(always)]
    fn w(&self, r: f64) -> f64 {
        self.w_at(r)
    }
    /// dW/dr; zero for r ≥ h, ≤ 0 inside.
    #[inline(always)]
    fn dw_dr(&self, r: f64) -> f64 {
        r * self.dw_dr_over_r_at(r)
    }
    /// W′(r)/r.
    #[inline(always)]
    fn dw_dr_over_r(&self, r: f64) -> f64 {
        self.dw_dr_over_r_at(r)
    }
    /// The kernel times a constant c (value and derivative; the support is h
    /// still), so that a pass folds a factor such as the particle mass into the
    /// polynomial's coefficient instead of multiplying every pair by it. Not
    /// normalised unless c = 1.
    fn scaled(&self, c: f64) -> Self;
}

/// Which kernel a scene asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KernelKind {
    /// Lucy (1977), paper eq 13.
    Lucy,
    /// Wendland C2 (Wendland 1995; Dehnen & Aly 2012): no pairing instability.
    WendlandC2,
    /// Wendland C4.
    WendlandC4,
}

impl KernelKind {
    pub fn name(self) -> &'static str {
        match self {
            KernelKind::Lucy => "lucy",
            KernelKind::WendlandC2 => "wendland-c2",
            KernelKind::WendlandC4 => "wendland-c4",
        }
    }
}

/// Calls `$body` with `$k` bound to the concrete kernel selected by `$kind`, so
/// that generic passes are monomorphised per kernel.
#[macro_export]
macro_rules! with_kernel {
    ($kind:expr, $h:expr, |$k:ident| $body:expr) => {
        match $kind {
            $crate::sph::kernel::KernelKind::Lucy => {
                let $k = $crate::sph::kernel::Lucy::new($h);
                $body
            }
            $crate::sph::kernel::KernelKind::WendlandC2 => {
                let $k = $crate::sph::kernel::WendlandC2::new($h);
                $body
            }
            $crate::sph::kernel::KernelKind::WendlandC4 => {
                let $k = $crate::sph::kernel::WendlandC4::new($h);
                $body
            }
        }
    };
}
