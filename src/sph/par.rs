//! Deterministic parallel helpers.
//!
//! Work is always split into fixed chunks of [`CHUNK`] particles, independent of the
//! number of threads, and partial results are combined in chunk order, so every
//! reduction gives bit-identical results with 1, 2 or 64 threads.

use super::neighbours::CHUNK;
use rayon::prelude::*;
use std::marker::PhantomData;

/// Sum of `f(i)` over `0..n`, split in fixed chunks and added in chunk order.
/// Allocates its partial sums: for diagnostics; the step loop uses [`det_sum_with`].
pub fn det_sum<const K: usize, F>(n: usize, f: F) -> [f64; K]
where
    F: Fn(usize) -> [f64; K] + Sync,
{
    det_sum_with(n, &mut Vec::new(), f)
}

/// [`det_sum`] with the per-chunk partial sums in a caller-held buffer, so that the
/// step loop does not allocate once the buffer has grown.
pub fn det_sum_with<const K: usize, F>(n: usize, partials: &mut Vec<[f64; K]>, f: F) -> [f64; K]
where
    F: Fn(usize) -> [f64; K] + Sync,
{
    let nchunks = n.div_ceil(CHUNK);
    partials.resize(nchunks, [0.0; K]);
    partials.par_iter_mut().enumerate().for_each(|(c, out)| {
        let mut s = [0.0; K];
        for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
            let v = f(i);
            for k in 0..K {
                s[k] += v[k];
            }
        }
        *out = s;
    });
    let mut s = [0.0; K];
    for p in partials.iter() {
        for k in 0..K {
            s[k] += p[k];
        }
    }
    s
}

/// A mutable slice that parallel chunks write into at disjoint indices.
pub struct DisjointMut<'a> {
    ptr: *mut f64,
    len: usize,
    _life: PhantomData<&'a mut [f64]>,
}

// SAFETY: the only write access is `set`, whose callers write each index from one
// task only (each chunk owns the indices `c*CHUNK .. (c+1)*CHUNK`).
unsafe impl Sync for DisjointMut<'_> {}
unsafe impl Send for DisjointMut<'_> {}

impl<'a> DisjointMut<'a> {
    pub fn new(s: &'a mut [f64]) -> Self {
        DisjointMut {
            ptr: s.as_mut_ptr(),
            len: s.len(),
            _life: PhantomData,
        }
    }

    /// Writes `v` at `i`.
    ///
    /// # Safety
    /// No other thread may read or write index `i` during the parallel region.
    #[inline(always)]
    pub unsafe fn set(&self, i: usize, v: f64) {
        debug_assert!(i < self.len);
        unsafe { *self.ptr.add(i) = v };
    }
}
