//! The decomposed run's [`Transport`] over MPI (feature `mpi`: rsmpi on Open MPI):
//! one domain per rank, on a communicator of its own (a duplicate of the world's,
//! so the ensemble link's messages never meet these).
//!
//! * `all_gather`: `MPI_Allgather` of each rank's values, in rank order;
//! * `exchange`: the R message lengths by `MPI_Alltoall`, then the messages by
//!   `MPI_Alltoallv` (empty ones included — at the slabs' R a rank talks to its
//!   two neighbours only, but one collective keeps the step's order fixed and the
//!   code short; a neighbour-only exchange is the change to make at large R,
//!   docs/ensembles.md);
//! * `gather`, `gather_bytes`: the lengths to rank 0 (`MPI_Gather`), then the
//!   values (`MPI_Gatherv`); `scatter_bytes` the reverse (`MPI_Scatter` of the
//!   lengths, then `MPI_Scatterv`).
//!
//! Message sizes are counted in f64 values; MPI counts them in `i32`, so one message
//! holds at most 2³¹ − 1 values (16 GiB), far beyond a rank's share at 512³.

use crate::sph::transport::{Mailbox, Transport};
use mpi::datatype::{Partition, PartitionMut};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;
use std::ops::Range;

/// Where each part starts in the concatenation of parts of `counts` elements.
pub fn displacements(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0 as Count, |acc, &c| {
            let d = *acc;
            *acc += c;
            Some(d)
        })
        .collect()
}

fn count(n: usize) -> Count {
    Count::try_from(n).expect("a message of more than 2³¹ − 1 values (MPI's count)")
}

/// One domain per rank of `comm`.
pub struct MpiTransport {
    comm: SimpleCommunicator,
    send: Vec<f64>,
    recv: Vec<f64>,
}

impl MpiTransport {
    /// Over a duplicate of `comm`.
    pub fn new(comm: &SimpleCommunicator) -> MpiTransport {
        MpiTransport {
            comm: comm.duplicate(),
            send: Vec::new(),
            recv: Vec::new(),
        }
    }
}

impl Transport for MpiTransport {
    fn domains(&self) -> usize {
        self.comm.size() as usize
    }

    fn held(&self) -> Range<usize> {
        let r = self.comm.rank() as usize;
        r..r + 1
    }

    fn all_gather(&mut self, mine: &[f64], per: usize, all: &mut Vec<f64>) {
        assert_eq!(mine.len(), per, "one domain per rank");
        all.resize(per * self.domains(), 0.0);
        self.comm.all_gather_into(mine, &mut all[..]);
    }

    fn exchange(&mut self, boxes: &mut [Mailbox]) {
        let [b] = boxes else {
            panic!("one domain per rank")
        };
        let size = self.domains();
        let send_counts: Vec<Count> = b.out.iter().map(|m| count(m.len())).collect();
        let mut recv_counts = vec![0 as Count; size];
        self.comm
            .all_to_all_into(&send_counts[..], &mut recv_counts[..]);
        self.send.clear();
        for m in &b.out {
            self.send.extend_from_slice(m);
        }
        let total: usize = recv_counts.iter().map(|&c| c as usize).sum();
        self.recv.resize(total, 0.0);
        let (sd, rd) = (displacements(&send_counts), displacements(&recv_counts));
        {
            let s = Partition::new(&self.send[..], &send_counts[..], &sd[..]);
            let mut r = PartitionMut::new(&mut self.recv[..], &recv_counts[..], &rd[..]);
            self.comm.all_to_all_varcount_into(&s, &mut r);
        }
        for (a, inbox) in b.inbox.iter_mut().enumerate() {
            let (d, c) = (rd[a] as usize, recv_counts[a] as usize);
            inbox.clear();
            inbox.extend_from_slice(&self.recv[d..d + c]);
        }
    }

    fn gather(&mut self, mine: Vec<Vec<f64>>) -> Option<Vec<Vec<f64>>> {
        let [mine] = &mine[..] else {
            panic!("one domain per rank")
        };
        gather_parts(&self.comm, mine)
    }

    fn gather_bytes(&mut self, mine: Vec<Vec<u8>>) -> Option<Vec<Vec<u8>>> {
        let [mine] = &mine[..] else {
            panic!("one domain per rank")
        };
        gather_parts(&self.comm, mine)
    }

    fn scatter_bytes(&mut self, parts: Option<Vec<Vec<u8>>>) -> Vec<Vec<u8>> {
        let root = self.comm.process_at_rank(0);
        let mut n: Count = 0;
        if self.comm.rank() != 0 {
            root.scatter_into(&mut n);
            let mut buf = vec![0u8; n as usize];
            root.scatter_varcount_into(&mut buf[..]);
            return vec![buf];
        }
        let parts = parts.expect("rank 0 scatters the parts");
        assert_eq!(parts.len(), self.domains(), "one part per rank");
        let counts: Vec<Count> = parts.iter().map(|p| count(p.len())).collect();
        let displs = displacements(&counts);
        let flat: Vec<u8> = parts.concat();
        root.scatter_into_root(&counts[..], &mut n);
        let mut buf = vec![0u8; n as usize];
        let part = Partition::new(&flat[..], &counts[..], &displs[..]);
        root.scatter_varcount_into_root(&part, &mut buf[..]);
        vec![buf]
    }
}

/// Every rank's `mine` to rank 0 (`Some(one per rank)` there): the lengths by
/// `MPI_Gather`, then the values by `MPI_Gatherv`.
fn gather_parts<V: Equivalence + Copy + Default>(
    comm: &SimpleCommunicator,
    mine: &[V],
) -> Option<Vec<Vec<V>>> {
    let root = comm.process_at_rank(0);
    let n = count(mine.len());
    if comm.rank() != 0 {
        root.gather_into(&n);
        root.gather_varcount_into(mine);
        return None;
    }
    let mut counts = vec![0 as Count; comm.size() as usize];
    root.gather_into_root(&n, &mut counts[..]);
    let displs = displacements(&counts);
    let total: usize = counts.iter().map(|&c| c as usize).sum();
    let mut buf = vec![V::default(); total];
    {
        let mut part = PartitionMut::new(&mut buf[..], &counts[..], &displs[..]);
        root.gather_varcount_into_root(mine, &mut part);
    }
    Some(
        counts
            .iter()
            .zip(&displs)
            .map(|(&c, &d)| buf[d as usize..(d + c) as usize].to_vec())
            .collect(),
    )
}
