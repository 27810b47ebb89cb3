//! The ensemble's [`Link`] over MPI (feature `mpi`: rsmpi on Open MPI): one member
//! per rank, rank 0 the writer. `or_all` is an `MPI_Allreduce` with bitwise OR of
//! one byte after every step; `gather` sends the byte counts to rank 0
//! (`MPI_Gather`) and then the bytes (`MPI_Gatherv`), in rank order — the order
//! member 0 merges them in, so a run is the same whatever the network does;
//! `scatter` (a resume's member states) is the reverse, `MPI_Scatter` of the counts
//! then `MPI_Scatterv`.

use super::ensemble::Link;
use crate::drivers::domain_mpi::displacements;
use mpi::collective::SystemOperation;
use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;

/// The world communicator of an initialised MPI universe.
pub struct MpiLink {
    world: SimpleCommunicator,
}

impl MpiLink {
    pub fn new(world: SimpleCommunicator) -> Self {
        MpiLink { world }
    }
}

impl Link for MpiLink {
    fn rank(&self) -> usize {
        self.world.rank() as usize
    }

    fn size(&self) -> usize {
        self.world.size() as usize
    }

    fn or_all(&mut self, bits: u8) -> Result<u8, String> {
        let mut all = 0u8;
        self.world
            .all_reduce_into(&bits, &mut all, SystemOperation::bitwise_or());
        Ok(all)
    }

    fn gather(&mut self, mine: Vec<u8>) -> Result<Option<Vec<Vec<u8>>>, String> {
        let root = self.world.process_at_rank(0);
        let n = Count::try_from(mine.len()).map_err(|_| {
            format!(
                "a member's message of {} bytes exceeds MPI's count",
                mine.len()
            )
        })?;
        if self.world.rank() != 0 {
            root.gather_into(&n);
            root.gather_varcount_into(&mine[..]);
            return Ok(None);
        }
        let size = self.world.size() as usize;
        let mut counts = vec![0 as Count; size];
        root.gather_into_root(&n, &mut counts[..]);
        let displs = displacements(&counts);
        let total: usize = counts.iter().map(|&c| c as usize).sum();
        let mut buf = vec![0u8; total];
        {
            let mut part = PartitionMut::new(&mut buf[..], &counts[..], &displs[..]);
            root.gather_varcount_into_root(&mine[..], &mut part);
        }
        Ok(Some(
            counts
                .iter()
                .zip(&displs)
                .map(|(&c, &d)| buf[d as usize..(d + c) as usize].to_vec())
                .collect(),
        ))
    }

    fn scatter(&mut self, parts: Option<Vec<Vec<u8>>>) -> Result<Vec<u8>, String> {
        let root = self.world.process_at_rank(0);
        let mut n: Count = 0;
        if self.world.rank() != 0 {
            root.scatter_into(&mut n);
            let mut buf = vec![0u8; n as usize];
            root.scatter_varcount_into(&mut buf[..]);
            return Ok(buf);
        }
        let parts = parts.ok_or("process 0 scatters the parts")?;
        if parts.len() != self.world.size() as usize {
            return Err(format!(
                "{} parts for {} processes",
                parts.len(),
                self.world.size()
            ));
        }
        let counts = parts
            .iter()
            .map(|p| Count::try_from(p.len()))
            .collect::<Result<Vec<Count>, _>>()
            .map_err(|_| "a part exceeds MPI's count".to_string())?;
        let displs = displacements(&counts);
        let flat: Vec<u8> = parts.concat();
        root.scatter_into_root(&counts[..], &mut n);
        let mut buf = vec![0u8; n as usize];
        let part = mpi::datatype::Partition::new(&flat[..], &counts[..], &displs[..]);
        root.scatter_varcount_into_root(&part, &mut buf[..]);
        Ok(buf)
    }
}
