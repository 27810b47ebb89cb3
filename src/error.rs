//! Library error types.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum SceneError {
    #[error("cannot read scene file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("malformed scene {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("bad override `{arg}`: {message}")]
    Override { arg: String, message: String },
    #[error("invalid value for `{field}`: {value}; {allowed}")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
}

impl SceneError {
    pub fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        SceneError::Invalid {
            field: field.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
}

/// Why a run stopped before its end time.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("run became unstable at step {step}, t = {time:.6}: {what}")]
pub struct Unstable {
    pub step: u64,
    pub time: f64,
    pub what: String,
}
