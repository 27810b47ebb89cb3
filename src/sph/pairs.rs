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

use super::neighbours::{Block, NeighbourList, CHUNK, REACH, SPAN};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};

/// The blocks of the half-list passes, phase by phase. Each block is a list of
/// index runs (one per z-slab of its z-group: the cells of its y-band in that
/// slab, contiguous in the cell-sorted order), and the dependencies between
/// conflicting blocks (see the module header).
#[derive(Debug, Default)]
pub struct Schedule {
    /// z-groups (even, or 1) and y-bands (a multiple of 3, or 1).
    zgroups: usize,
    ybands: usize,
    /// `runs[block_off[b] .. block_off[b + 1]]` are block b's runs.
    runs: Vec<(u32, u32)>,
    block_off: Vec<usize>,
    /// `phase_off[p] .. phase_off[p + 1]` are phase p's blocks.
    phase_off: Vec<usize>,
    /// `succ[succ_off[b] .. succ_off[b + 1]]`: the later blocks that conflict with b.
    succ: Vec<u32>,
    succ_off: Vec<usize>,
    /// Per block, the number of earlier blocks it conflicts with.
    preds: Vec<u32>,
    /// Traversal state: earlier conflicting blocks not yet done, and the next block
    /// to claim (reset by each traversal).
    pending: Vec<AtomicU32>,
    cursor: AtomicUsize,
    /// Held by the traversal that owns `pending` and `cursor`; a concurrent
    /// traversal of the same list runs its blocks one after the other instead.
    busy: AtomicBool,
    /// Set when a block's task panicked: the workers waiting on it stop waiting,
    /// so that the panic reaches the caller instead of a hang.
    poisoned: AtomicBool,
}

/// Sets the flag if dropped while unwinding (a block's task panicked).
struct PoisonOnPanic<'a>(&'a AtomicBool);

impl Drop for PoisonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, Ordering::Relaxed);
        }
    }
}

impl Clone for Schedule {
    fn clone(&self) -> Schedule {
        Schedule {
            zgroups: self.zgroups,
            ybands: self.ybands,
            runs: self.runs.clone(),
            block_off: self.block_off.clone(),
            phase_off: self.phase_off.clone(),
            succ: self.succ.clone(),
            succ_off: self.succ_off.clone(),
            preds: self.preds.clone(),
            pending: self.preds.iter().map(|_| AtomicU32::new(0)).collect(),
            cursor: AtomicUsize::new(0),
            busy: AtomicBool::new(false),
            poisoned: AtomicBool::new(false),
        }
    }
}

/// The blocks' (z-group, y-band) coordinates in block-number order: phase by
/// phase (z-group parity, then y-band index mod 3), then z-group, then y-band.
fn block_coords(zg: usize, yb: usize) -> Vec<(usize, usize)> {
    let ycolours = yb.min(3);
    let mut out = Vec::with_capacity(zg * yb);
    for zc in 0..2.min(zg) {
        for yc in 0..ycolours {
            for gz in (zc..zg).step_by(2) {
                for by in (yc..yb).step_by(ycolours) {
                    out.push((gz, by));
                }
            }
        }
    }
    out
}

/// Cyclic distance between indices a and b of a ring of `n`.
fn ring_distance(a: usize, b: usize, n: usize) -> usize {
    let d = a.abs_diff(b);
    d.min(n - d)
}

impl Schedule {
    /// The block layout for `nc` cells across (y and z); `fill` sets the runs.
    pub fn new(nc: usize) -> Schedule {
        let (zgroups, ybands) = if nc < SPAN {
            // Rows wrap onto themselves: every particle may write anywhere.
            (1, 1)
        } else {
            let z = 2 * (nc / (2 * REACH));
            let y = if nc >= 3 * REACH {
                3 * (nc / (3 * REACH))
            } else {
                1
            };
            (z, y)
        };
        let blocks = zgroups * ybands;
        // Blocks conflict when their z-groups are within one and their y-bands
        // within two of each other (cyclically): group g's owners write to its slabs
        // and the next two, and group g + 2 starts at least two slabs past g's end;
        // band b's owners write two rows either side, and bands b ± 3 lie at least
        // two rows further (bands and groups of at least two rows or slabs).
        let coords = block_coords(zgroups, ybands);
        let conflict = |a: (usize, usize), b: (usize, usize)| {
            ring_distance(a.0, b.0, zgroups) <= 1 && ring_distance(a.1, b.1, ybands) <= 2
        };
        let mut succ = Vec::new();
        let mut succ_off = vec![0];
        let mut preds = vec![0u32; blocks];
        for (a, &ca) in coords.iter().enumerate() {
            for (b, &cb) in coords.iter().enumerate().skip(a + 1) {
                if conflict(ca, cb) {
                    succ.push(b as u32);
                    preds[b] += 1;
                }
            }
            succ_off.push(succ.len());
        }
        Schedule {
            zgroups,
            ybands,
            runs: Vec::with_capacity(blocks * nc.div_ceil(zgroups.max(1))),
            block_off: Vec::with_capacity(blocks + 1),
            phase_off: Vec::with_capacity(7),
            succ,
            succ_off,
            pending: preds.iter().map(|_| AtomicU32::new(0)).collect(),
            preds,
            cursor: AtomicUsize::new(0),
            busy: AtomicBool::new(false),
            poisoned: AtomicBool::new(false),
        }
    }

    /// Sets the runs from the cell starts (`cell_start[c]`, cells numbered
    /// (z · nc + y) · ncx + x).
    pub fn fill(&mut self, nc: usize, ncx: usize, cell_start: &[u32]) {
        self.runs.clear();
        self.block_off.clear();
        self.phase_off.clear();
        if self.zgroups == 1 && self.ybands == 1 {
            self.runs.push((0, cell_start[nc * nc * ncx]));
            self.block_off.extend([0, 1]);
            self.phase_off.extend([0, 1]);
            return;
        }
        let (zg, yb) = (self.zgroups, self.ybands);
        let ycolours = yb.min(3);
        let bound = |k: usize, parts: usize| k * nc / parts;
        self.block_off.push(0);
        self.phase_off.push(0);
        for zc in 0..2 {
            for yc in 0..ycolours {
                // The same order as `block_coords`, which the dependencies follow.
                for gz in (zc..zg).step_by(2) {
                    for by in (yc..yb).step_by(ycolours) {
                        let (y0, y1) = (bound(by, yb), bound(by + 1, yb));
                        for z in bound(gz, zg)..bound(gz + 1, zg) {
                            let a = cell_start[(z * nc + y0) * ncx];
                            let b = cell_start[(z * nc + y1) * ncx];
                            if b > a {
                                self.runs.push((a, b));
                            }
                        }
                        self.block_off.push(self.runs.len());
                    }
                }
                self.phase_off.push(self.block_off.len() - 1);
            }
        }
        debug_assert_eq!(self.block_count(), self.preds.len());
    }

    /// The later blocks that conflict with block `b` (they wait for it).
    pub fn successors(&self, b: usize) -> &[u32] {
        &self.succ[self.succ_off[b]..self.succ_off[b + 1]]
    }

    /// Number of phases (run one after the other).
    pub fn phases(&self) -> usize {
        self.phase_off.len().saturating_sub(1)
    }

    /// The blocks of phase `p` (run in parallel).
    pub fn blocks(&self, p: usize) -> std::ops::Range<usize> {
        self.phase_off[p]..self.phase_off[p + 1]
    }

    /// The index runs of block `b`.
    pub fn runs(&self, b: usize) -> &[(u32, u32)] {
        &self.runs[self.block_off[b]..self.block_off[b + 1]]
    }

    /// Total number of blocks.
    pub fn block_count(&self) -> usize {
        self.block_off.len().saturating_sub(1)
    }

    pub fn memory_bytes(&self) -> usize {
        8 * self.runs.capacity()
            + 8 * (self.block_off.capacity() + self.phase_off.capacity())
            + 4 * (self.succ.capacity() + self.preds.capacity() + self.pending.capacity())
            + 8 * self.succ_off.capacity()
    }
}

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
