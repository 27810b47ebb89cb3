//! External stochastic forcing. One file per published method.

pub mod kida_orszag;
