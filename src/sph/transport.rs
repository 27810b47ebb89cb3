//! How the domains of a decomposed run (`decomposed.rs`) reach each other: the
//! [`Transport`] trait, and [`InProcess`], its implementation for R domains held by
//! one process (the messages are moved between mailboxes). The MPI implementation,
//! one domain per rank, lives at the crate's MPI edge (`drivers/domain_mpi.rs`,
//! feature `mpi`), so this layer stays free of MPI.
//!
//! Three operations, each collective (every process calls it at the same point of
//! the step, with the same arguments' shapes), each delivering in domain order, so
//! that whatever combines the values afterwards does so in the same order on every
//! process and for every R-process layout — the reason a decomposed run is the same
//! in one process and over MPI, bit for bit:
//! * `all_gather`: a few values of each domain to every process (Δt extremes,
//!   forcing sums, work, health, a rebuild flag);
//! * `exchange`: one message from every domain to every domain (ghost fields,
//!   migrating particles), empty messages allowed;
//! * `gather`: every domain's message to process 0 alone (the diagnostics' state);
//!   `gather_bytes` the same for bytes (a checkpoint's domain states), and
//!   `scatter_bytes` its reverse (a resume's).

use std::ops::Range;

/// The messages of one domain: `out[b]` to domain b, `inbox[a]` from domain a
/// (both of length R; buffers reused from exchange to exchange).
#[derive(Clone, Debug, Default)]
pub struct Mailbox {
    pub out: Vec<Vec<f64>>,
    pub inbox: Vec<Vec<f64>>,
}

impl Mailbox {
    pub fn new(ranks: usize) -> Mailbox {
        Mailbox {
            out: vec![Vec::new(); ranks],
            inbox: vec![Vec::new(); ranks],
        }
    }
}

/// The collective operations of a decomposed run (module header).
pub trait Transport {
    /// R, the domains of the run.
    fn domains(&self) -> usize;
    /// The domains this process holds, consecutive.
    fn held(&self) -> Range<usize>;
    /// `mine`: `per` values of each held domain, in order. `all` becomes `per` values
    /// of every domain, in domain order, on every process.
    fn all_gather(&mut self, mine: &[f64], per: usize, all: &mut Vec<f64>);
    /// Delivers every held domain's `out[b]` into domain b's `inbox[a]` (a the
    /// sender); `boxes` are the held domains' mailboxes, in order. Each `out` is
    /// left empty or holding a spent buffer (its contents are not kept).
    fn exchange(&mut self, boxes: &mut [Mailbox]);
    /// Every held domain's `mine` to process 0: `Some(one per domain, in domain
    /// order)` there, `None` elsewhere.
    fn gather(&mut self, mine: Vec<Vec<f64>>) -> Option<Vec<Vec<f64>>>;
    /// [`Self::gather`] of bytes.
    fn gather_bytes(&mut self, mine: Vec<Vec<u8>>) -> Option<Vec<Vec<u8>>>;
    /// From process 0's `parts` (one per domain, in domain order; `None` elsewhere),
    /// each held domain's part, in order.
    fn scatter_bytes(&mut self, parts: Option<Vec<Vec<u8>>>) -> Vec<Vec<u8>>;
}

/// All R domains in one process: messages move between mailboxes, nothing is sent.
#[derive(Clone, Copy, Debug)]
pub struct InProcess {
    pub ranks: usize,
}

impl Transport for InProcess {
    fn domains(&self) -> usize {
        self.ranks
    }

    fn held(&self) -> Range<usize> {
        0..self.ranks
    }

    fn all_gather(&mut self, mine: &[f64], per: usize, all: &mut Vec<f64>) {
        debug_assert_eq!(mine.len(), per * self.ranks);
        all.clear();
        all.extend_from_slice(mine);
    }

    fn exchange(&mut self, boxes: &mut [Mailbox]) {
        for a in 0..boxes.len() {
            for b in 0..boxes.len() {
                // The message moves into the inbox; the inbox's old buffer goes back
                // to the sender to be refilled (no allocation once they have grown).
                let msg = std::mem::take(&mut boxes[a].out[b]);
                boxes[a].out[b] = std::mem::replace(&mut boxes[b].inbox[a], msg);
            }
        }
    }

    fn gather(&mut self, mine: Vec<Vec<f64>>) -> Option<Vec<Vec<f64>>> {
        Some(mine)
    }

    fn gather_bytes(&mut self, mine: Vec<Vec<u8>>) -> Option<Vec<Vec<u8>>> {
        Some(mine)
    }

    fn scatter_bytes(&mut self, parts: Option<Vec<Vec<u8>>>) -> Vec<Vec<u8>> {
        let parts = parts.expect("one process holds every domain's part");
        assert_eq!(parts.len(), self.ranks, "one part per domain");
        parts
    }
}
