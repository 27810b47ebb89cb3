//! What built this binary: recorded in every run's header.

use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct BuildInfo {
    pub version: &'static str,
    pub git_revision: &'static str,
    pub rustc: &'static str,
    pub profile: &'static str,
    pub rustflags: &'static str,
    pub target: &'static str,
}

pub fn build_info() -> BuildInfo {
    BuildInfo {
        version: env!("CARGO_PKG_VERSION"),
        git_revision: env!("SPHTURB_GIT_REV"),
        rustc: env!("SPHTURB_RUSTC"),
        profile: env!("SPHTURB_PROFILE"),
        rustflags: env!("SPHTURB_RUSTFLAGS"),
        target: env!("SPHTURB_TARGET"),
    }
}
