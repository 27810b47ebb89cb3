//! Analyses built on runs: many runs compared, or one run's results presented.
//!
//! * `study.rs` — `sphturb study`: a matrix of settings, each timed, with its accuracy;
//! * `reproduce.rs` — `sphturb reproduce`: the paper's scene set beside its numbers;
//! * `merge_runs.rs` — `sphturb merge`: finished runs of one scene merged as an ensemble;
//! * `report.rs` — `sphturb report DIR`: markdown, JSON table and figures of a run;
//! * `plots.rs` — the SVG figures (plotters).
//!
//! They drive runs through `drivers` and read their outputs; nothing below imports them.

pub mod merge_runs;
pub mod plots;
pub mod report;
pub mod reproduce;
pub mod study;
