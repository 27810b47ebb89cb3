//! Merging accumulators across independent realisations (ensemble members,
//! `docs/ensembles.md`).
//!
//! Every report of a stage is a function of sums over frames and particles
//! (power sums, histogram counts, structure-function sums) and of the batch values
//! behind its standard errors. Sums merge by adding, so the ensemble's estimate is
//! the one a single stage would give from every member's frames. Batch values merge
//! by concatenation: the members are independent, so their batches are independent
//! samples of the same batch statistic, and the batch-means error
//! SE = sd(batch values)/√(batches) of K members with B batches each is
//! sd/√(K B) — the single member's error over √K (tested on synthetic frames).
//!
//! A merge checks that the two accumulators were built alike (same lags, bins,
//! batch lengths) and refuses otherwise, naming what differs.

use super::batch::BatchMeans;
use super::moments::PowerSums;

/// An accumulator that folds in another of the same kind.
pub trait Merge {
    fn merge(&mut self, other: &Self) -> Result<(), String>;
}

impl Merge for f64 {
    fn merge(&mut self, o: &f64) -> Result<(), String> {
        *self += o;
        Ok(())
    }
}

impl Merge for u64 {
    fn merge(&mut self, o: &u64) -> Result<(), String> {
        *self += o;
        Ok(())
    }
}

impl Merge for PowerSums {
    fn merge(&mut self, o: &PowerSums) -> Result<(), String> {
        PowerSums::merge(self, o);
        Ok(())
    }
}

impl Merge for BatchMeans {
    fn merge(&mut self, o: &BatchMeans) -> Result<(), String> {
        same(
            "frames per batch",
            &self.frames_per_batch,
            &o.frames_per_batch,
        )?;
        self.extend(o);
        Ok(())
    }
}

impl<T: Merge, const N: usize> Merge for [T; N] {
    fn merge(&mut self, o: &[T; N]) -> Result<(), String> {
        self.iter_mut().zip(o).try_for_each(|(a, b)| a.merge(b))
    }
}

/// Element by element; an empty vector (a member that has not sized it yet, e.g.
/// before its first frame) takes the other's.
impl<T: Merge + Clone> Merge for Vec<T> {
    fn merge(&mut self, o: &Vec<T>) -> Result<(), String> {
        if o.is_empty() {
            return Ok(());
        }
        if self.is_empty() {
            self.clone_from(o);
            return Ok(());
        }
        same("length", &self.len(), &o.len())?;
        self.iter_mut().zip(o).try_for_each(|(a, b)| a.merge(b))
    }
}

/// Refuses to merge accumulators built differently.
pub fn same<T: PartialEq + std::fmt::Debug>(what: &str, a: &T, b: &T) -> Result<(), String> {
    if a == b {
        Ok(())
    } else {
        Err(format!(
            "the members differ in {what} ({a:?} against {b:?}): only stages built with the same options merge"
        ))
    }
}

/// A value every member must agree on, adopted where this member has none yet.
pub fn agree<T: PartialEq + std::fmt::Debug + Clone>(
    what: &str,
    a: &mut Option<T>,
    b: &Option<T>,
) -> Result<(), String> {
    match (a.as_ref(), b) {
        (_, None) => Ok(()),
        (None, Some(v)) => {
            *a = Some(v.clone());
            Ok(())
        }
        (Some(x), Some(y)) => same(what, x, y),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_add_elementwise_and_an_empty_one_adopts() {
        let mut a: Vec<u64> = vec![];
        a.merge(&vec![1, 2]).unwrap();
        a.merge(&vec![10, 20]).unwrap();
        assert_eq!(a, vec![11, 22]);
        assert!(a.merge(&vec![1, 2, 3]).unwrap_err().contains("length"));
    }

    #[test]
    fn batch_values_concatenate_and_the_error_shrinks_with_their_number() {
        let mut a = BatchMeans::new(3);
        let mut b = BatchMeans::new(3);
        for (i, v) in [1.0, 2.0, 3.0, 4.0].iter().enumerate() {
            a.push(*v);
            b.push(*v + 0.5 * (i % 2) as f64);
        }
        let mut m = a.clone();
        m.merge(&b).unwrap();
        assert_eq!(m.batches(), 8);
        // The definition: sd of the 8 values / √8.
        let vals = [1.0, 2.0, 3.0, 4.0, 1.0, 2.5, 3.0, 4.5];
        let mean = vals.iter().sum::<f64>() / 8.0;
        let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 7.0;
        assert!((m.standard_error().unwrap() - (var / 8.0).sqrt()).abs() < 1e-15);
        assert!(m
            .merge(&BatchMeans::new(4))
            .unwrap_err()
            .contains("frames per batch"));
    }

    #[test]
    fn agree_adopts_and_refuses() {
        let mut a = None;
        agree("Δt", &mut a, &Some(0.5)).unwrap();
        assert_eq!(a, Some(0.5));
        agree("Δt", &mut a, &None).unwrap();
        assert!(agree("Δt", &mut a, &Some(0.25)).unwrap_err().contains("Δt"));
    }
}
