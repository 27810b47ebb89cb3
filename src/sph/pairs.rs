//! Each pair once: the traversal of the half neighbour list that the density and
//! force passes share, and its parallel schedule.
//!
//! A pair (i, j) is evaluated by its owner i (see `neighbours.rs`), which adds the
//! i-side term to its own per-lane sums and the j-side term (equal, for ρ; opposite,
//! for the antisymmetric pressure and viscous terms of eqs 8–9) straight into j's
//! output. An owner in cell (y, z) writes to cells of z-slab z … z + 2 and y-row
//! y − 2 … y + 2 (cyclically). So the cells are cut into blocks: an even number of
//! z-groups of at least two slabs, times a multiple of three of y-bands of at least
//! two rows (or one band). Two blocks whose z-groups have the same parity and whose
//! y-bands have the same index mod 3 never write to the same particle: they form one
//! of 2 × 3 *phases*, and the blocks are numbered phase by phase.
//!
//! Two blocks can write to the same particle only if their z-groups are adjacent (or
//! equal) and their y-bands within two of each other, cyclically: such blocks
//! *conflict*, and the later-numbered one waits for the earlier. The passes run this
//! dependency graph without barriers: each worker claims the next block in number
//! order, waits until the conflicting earlier blocks are done (in practice rarely:
//! the next phase's first blocks lie far from the current phase's last), runs it, and
//! releases its successors. So a particle receives the terms of the blocks that write
//! to it in block order, and within a block the owners run in index order: every
//! output receives its terms in one order whatever the thread count — the results
//! are bit-identical with 1 or 64 threads, and identical to running the phases one
//! after the other (measured, docs/performance.md: the barriers between phases left
//! a core idle 10–18% of the passes).
//!
//! Invariants: outputs are zeroed before the traversal; a particle is never its own
//! partner (self terms are added by the pass); the owners' j-side writes only touch
//! the lanes inside their blocks; the schedule blocks cover every particle exactly once;
//! blocks that touch a common particle are joined by a dependency (tested in
//! `tests/neighbours.rs`, with the disjointness of each phase). The traversal state
//! (counters, cursor) belongs to the list: a second traversal of the same list at the
//! same time runs sequentially, and a panic in one block's task releases the workers
//! waiting on it (also tested).

use super::neighbours::{Block, NeighbourList, CHUNK};
use super::schedule::PoisonOnPanic;
pub use super::schedule::Schedule;
use rayon::prelude::*;
use std::sync::atomic::Ordering;

/// Calls `f(i, blocks)` for every particle i with the candidate blocks of the
/// partners it owns, block by block, conflicting blocks in block order and the
/// others in parallel (see the module header).
///
/// A caller may write, during `f(i, …)`, to index i and to the indices inside
/// `blocks` of any per-particle output: that is exactly the access the dependencies
/// keep from running concurrently, and keep in one order.
pub fn for_each_owner<F>(nl: &NeighbourList, f: F)
where
    F: Fn(usize, &[Block]) + Sync,
{
    let s = &nl.schedule;
    let nb = s.block_count();
    let run = |b: usize| {
        for &(a, e) in s.runs(b) {
            for i in a as usize..e as usize {
                f(i, nl.chunks[i / CHUNK].of(i % CHUNK));
            }
        }
    };
    let workers = rayon::current_num_threads().min(nb);
    // The traversal state is the list's: another traversal of the same list
    // running at the same time (never in the engine) takes the sequential path.
    if workers <= 1
        || s.busy
            .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
    {
        // Block order satisfies every dependency.
        (0..nb).for_each(run);
        return;
    }
    for (p, &c) in s.pending.iter().zip(&s.preds) {
        p.store(c, Ordering::Relaxed);
    }
    s.cursor.store(0, Ordering::Relaxed);
    s.poisoned.store(false, Ordering::Relaxed);
    // Each worker claims blocks in number order. A claimed block waits only for
    // earlier blocks, all already claimed by running workers, so the earliest
    // unfinished block can always run: no deadlock, even if rayon runs several
    // workers one after the other on one thread.
    (0..workers).into_par_iter().for_each(|_| loop {
        let b = s.cursor.fetch_add(1, Ordering::Relaxed);
        if b >= nb {
            break;
        }
        let mut spins = 0u32;
        // Acquire: the writes of the blocks b waited for are visible.
        while s.pending[b].load(Ordering::Acquire) != 0 {
            if s.poisoned.load(Ordering::Relaxed) {
                return;
            }
            spins += 1;
            if spins < 1 << 12 {
                std::hint::spin_loop();
            } else {
                // The holder may be descheduled (other threads on the cores).
                std::thread::yield_now();
            }
        }
        let guard = PoisonOnPanic(&s.poisoned);
        run(b);
        drop(guard);
        for &t in s.successors(b) {
            // Release: b's writes happen before its successors start.
            s.pending[t as usize].fetch_sub(1, Ordering::AcqRel);
        }
    });
    s.busy.store(false, Ordering::Release);
}
