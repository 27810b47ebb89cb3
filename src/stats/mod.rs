//! Online statistics stages, one file per stage, and their shared accumulators.

pub mod acceleration;
pub mod batch;
pub mod density;
pub mod global;
pub mod laporta;
pub mod merge;
pub mod moments;
pub mod spectrum;
pub mod stationarity;
pub mod structure;
pub mod structure_time;
