//! Fixed-width blocks for the pair loops.
//!
//! A particle's candidates are contiguous index ranges (see `neighbours.rs`). Each
//! range is walked in blocks of [`LANES`] consecutive particles: a block is read
//! straight from the struct-of-arrays fields as one vector (`simd.rs`: a masked
//! load, so a block that runs past the end of its range or of the arrays reads
//! zeros there), the arithmetic runs over all lanes with a fixed trip count and no
//! branch, and the lanes past the end are masked out. Sums are kept per lane and
//! added in a fixed order at the end, independent of the number of threads.

use super::neighbours::min_image;
use super::simd::F64x8;
pub use super::simd::LANES;
use super::state::Vec3s;

/// Minimum-image displacements r_i − r_j from `xi` (splatted) to the particles of the
/// block [s, s + m) of `x`, and their squared lengths (lanes past m: displacement to
/// the origin, masked out by the caller).
#[inline(always)]
pub fn displacements(
    xi: &[F64x8; 3],
    x: &Vec3s,
    s: usize,
    m: usize,
    l: F64x8,
    half: F64x8,
) -> ([F64x8; 3], F64x8) {
    let d = [0, 1, 2].map(|c| min_image(xi[c] - F64x8::load(&x[c], s, m), l, half));
    (d, d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
}

/// Calls `f(s, m)` for consecutive blocks [s, s + m) covering [a, b), m ≤ LANES.
#[inline(always)]
pub fn for_blocks(a: u32, b: u32, mut f: impl FnMut(usize, usize)) {
    let (mut s, b) = (a as usize, b as usize);
    while s < b {
        let m = (b - s).min(LANES);
        f(s, m);
        s += m;
    }
}
