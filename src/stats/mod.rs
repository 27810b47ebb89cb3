//! Online statistics stages, one file per stage, their shared accumulators, the
//! spectrum's second estimator (`sph_interpolation`: normalised SPH interpolation) and
//! the synthetic field its estimators are checked against (`synthetic_field`).

pub mod acceleration;
pub mod batch;
pub mod density;
pub mod global;
pub mod laporta;
pub mod member_scatter;
pub mod merge;
pub mod moments;
pub mod spectrum;
pub mod sph_interpolation;
pub mod stationarity;
pub mod structure;
pub mod structure_time;
pub mod synthetic_field;
