//! Viscous accelerations. One file per published method.

pub mod espanol_revenga;
