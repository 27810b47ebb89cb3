// Records the git revision, compiler and flags for the run headers.
use std::process::Command;

fn out(cmd: &str, args: &[&str]) -> String {
    Command::new(cmd)
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".to_string())
}

fn main() {
    let mut rev = out("git", &["rev-parse", "--short=12", "HEAD"]);
    if rev != "unknown"
        && !out("git", &["status", "--porcelain", "--untracked-files=no"]).is_empty()
    {
        rev.push_str("-dirty");
    }
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    println!("cargo:rustc-env=SPHTURB_GIT_REV={rev}");
    println!(
        "cargo:rustc-env=SPHTURB_RUSTC={}",
        out(&rustc, &["--version"])
    );
    println!(
        "cargo:rustc-env=SPHTURB_PROFILE={}",
        std::env::var("PROFILE").unwrap_or_default()
    );
    let flags = std::env::var("CARGO_ENCODED_RUSTFLAGS")
        .unwrap_or_default()
        .replace('\u{1f}', " ");
    println!("cargo:rustc-env=SPHTURB_RUSTFLAGS={flags}");
    println!(
        "cargo:rustc-env=SPHTURB_TARGET={}",
        std::env::var("TARGET").unwrap_or_default()
    );
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/index");
    println!("cargo:rerun-if-changed=build.rs");
}
