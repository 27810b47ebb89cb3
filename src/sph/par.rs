//! Deterministic parallel helpers.
//!
//! Work is always split into fixed chunks of [`CHUNK`] particles, independent of the
//! number of threads, and partial results are combined in chunk order, so every
//! reduction gives bit-identical results with 1, 2 or 64 threads.

use super::cells::CHUNK;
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

/// Calls `f(range)` for each fixed chunk of [`CHUNK`] indices of 0..n, in parallel:
/// one loop for all the per-particle arrays a pass prepares or finishes (each task
/// writes only its own range, through [`DisjointMut`]).
pub fn for_each_chunk<F>(n: usize, f: F)
where
    F: Fn(std::ops::Range<usize>) + Sync,
{
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .for_each(|c| f(c * CHUNK..((c + 1) * CHUNK).min(n)));
}

/// A mutable slice that parallel tasks write into at disjoint indices: each index
/// is written by one task only during a parallel region (chunks own their indices;
/// the half-list passes own theirs by phase, see `pairs.rs`).
pub struct DisjointMut<'a, T = f64> {
    ptr: *mut T,
    len: usize,
    _life: PhantomData<&'a mut [T]>,
}

// SAFETY: the only accesses are the unsafe methods below, whose callers guarantee
// that no two tasks touch the same index during a parallel region.
unsafe impl<T: Send> Sync for DisjointMut<'_, T> {}
unsafe impl<T: Send> Send for DisjointMut<'_, T> {}

/// The three components of a struct-of-arrays field as [`DisjointMut`]s.
pub fn disjoint3<T: Copy + std::ops::AddAssign>(a: &mut [Vec<T>; 3]) -> [DisjointMut<'_, T>; 3] {
    let [a0, a1, a2] = a;
    [
        DisjointMut::new(a0),
        DisjointMut::new(a1),
        DisjointMut::new(a2),
    ]
}

impl<'a, T: Copy + std::ops::AddAssign> DisjointMut<'a, T> {
    pub fn new(s: &'a mut [T]) -> Self {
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
    pub unsafe fn set(&self, i: usize, v: T) {
        debug_assert!(i < self.len);
        unsafe { *self.ptr.add(i) = v };
    }

    /// The address of index `i`, for vector access (`simd.rs`).
    ///
    /// # Safety
    /// As [`DisjointMut::set`], for every index accessed through the pointer, and
    /// i ≤ len.
    #[inline(always)]
    pub unsafe fn ptr_at(&self, i: usize) -> *mut T {
        debug_assert!(i <= self.len);
        unsafe { self.ptr.add(i) }
    }

    /// The indices `r` as a slice: the per-chunk loops that prepare or finish a
    /// pass then run over plain slices, which the compiler vectorises (writes
    /// through the raw pointer one index at a time it cannot).
    ///
    /// # Safety
    /// As [`DisjointMut::set`], for every index of `r`, for the slice's lifetime.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)] // the caller owns the range (see Safety)
    pub unsafe fn slice_mut(&self, r: std::ops::Range<usize>) -> &mut [T] {
        assert!(r.start <= r.end && r.end <= self.len);
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(r.start), r.len()) }
    }

    /// Adds `v` to the value at `i`.
    ///
    /// # Safety
    /// As [`DisjointMut::set`].
    #[inline(always)]
    pub unsafe fn add(&self, i: usize, v: T) {
        debug_assert!(i < self.len);
        unsafe { *self.ptr.add(i) += v };
    }
}
