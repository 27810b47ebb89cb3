//! Batch means over time: a statistic evaluated on consecutive batches of frames;
//! the spread of the batch values gives its standard error,
//! SE = sd(batch values)/√(number of batches). Batches are long enough to be nearly
//! independent only if they span more than the correlation time: the batch length
//! is reported with the error.

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct BatchMeans {
    pub frames_per_batch: usize,
    values: Vec<f64>,
}

impl BatchMeans {
    pub fn new(frames_per_batch: usize) -> Self {
        BatchMeans {
            frames_per_batch: frames_per_batch.max(1),
            values: Vec::new(),
        }
    }

    pub fn push(&mut self, batch_value: f64) {
        if batch_value.is_finite() {
            self.values.push(batch_value);
        }
    }

    /// Appends another accumulator's batch values (`stats/merge.rs`).
    pub fn extend(&mut self, other: &BatchMeans) {
        self.values.extend_from_slice(&other.values);
    }

    /// The batch values, in order.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    pub fn batches(&self) -> usize {
        self.values.len()
    }

    /// Standard error of the mean of the batch values (None with fewer than 2).
    pub fn standard_error(&self) -> Option<f64> {
        let n = self.values.len();
        if n < 2 {
            return None;
        }
        let mean = self.values.iter().sum::<f64>() / n as f64;
        let var = self.values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        Some((var / n as f64).sqrt())
    }
}
