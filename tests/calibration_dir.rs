//! A run directory exists from a stream's start: killed during its calibration (the
//! Δt probe, the Mach pilot), `sphturb resume DIR` continues the recorded command,
//! reusing what finished, and gives the uninterrupted run's statistics bit for bit.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_sphturb");

/// A 16³ Mach-controlled scene with the Mach pilot: a probe (adaptive Δt), then the
/// pilot at 16³, then the run — three simulations before the first frame.
fn args(out: &str) -> Vec<&str> {
    vec![
        "stream",
        "configs/quick-16-ma1.toml",
        "--set",
        "time.dynamical_times=2",
        "--set",
        "eos.target_mach=1",
        "--set",
        "eos.mach_control_until=0.5",
        "--set",
        "eos.mach_pilot=true",
        "--lags",
        "1,2",
        "--every",
        "100000",
        "--threads",
        "1",
        "--quiet",
        "--out",
        out,
    ]
}

fn calibration(dir: &Path) -> serde_json::Value {
    std::fs::read_to_string(dir.join("calibration.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null)
}

#[test]
fn killed_during_the_calibration_resume_continues_it_bit_for_bit() {
    let base = common::Scratch::dir("calibration-dir");
    let (a, b) = (base.join("whole"), base.join("killed"));
    let (a_s, b_s) = (a.to_str().unwrap(), b.to_str().unwrap());
    let st = Command::new(BIN).args(args(a_s)).status().unwrap();
    assert!(st.success());
    assert!(
        !a.join("calibration.json").exists(),
        "removed once run.json is written"
    );
    // Killed once the probe has finished, before the run's first step.
    let mut child = Command::new(BIN)
        .args(args(b_s))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while calibration(&b)["dt_probe"].is_null() {
        assert!(t0.elapsed().as_secs() < 120, "the probe never finished");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let rec = calibration(&b);
    assert!(
        !b.join("run.json").exists(),
        "killed before the first step: make the pilot longer"
    );
    assert_eq!(rec["command"][1], "stream");
    // A new stream into it is refused by name; `resume` continues it.
    let o = Command::new(BIN).args(args(b_s)).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("stopped during its calibration"));
    let o = Command::new(BIN).args(["resume", b_s]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!b.join("calibration.json").exists());
    assert_eq!(common::dir_stats(&a), common::dir_stats(&b));
    let scene = |d: &Path| std::fs::read_to_string(d.join("scene.toml")).unwrap();
    assert_eq!(scene(&a), scene(&b));
}
