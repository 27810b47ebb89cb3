//! Checkpoint and exact resume: engine state, stage states, the whole `stream --out`
//! run through SIGINT and kill -9, torn-line recovery, and every refusal.

mod common;

use common::resolved;
use sphturb::drivers::stream::{build_stages, StreamOptions};
use sphturb::io::checkpoint;
use sphturb::pipeline::{Frame, Needs};
use sphturb::sph::engine::Simulation;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_sphturb");

fn scene_text(steps: u64, seed: u64) -> String {
    common::forced_fixed_dt(8, steps, seed)
}

fn bits(v: &[Vec<f64>; 3]) -> Vec<u64> {
    v.iter()
        .flat_map(|c| c.iter().map(|x| x.to_bits()))
        .collect()
}

/// Without the AV and with each switch, whose state (α, and the previous ∇·v or ρ
/// the switch compares with, and Cullen–Dehnen's last |∇×v|² when its limiter sums
/// every 7 steps: saved between sums) travels in the saved engine.
#[test]
fn engine_restored_mid_run_continues_bit_for_bit() {
    for (switch, every) in [
        (None, None),
        (Some("morris-monaghan"), None),
        (Some("cullen-dehnen"), None),
        (
            Some("cullen-dehnen"),
            Some("artificial_viscosity.limiter_every=7"),
        ),
    ] {
        let set = switch.map(|s| format!("artificial_viscosity.switch={s}"));
        let mut sets = vec!["time.max_steps="];
        sets.extend(set.as_deref());
        sets.extend(every);
        let cfg = resolved(&scene_text(0, 3), &sets);
        let mut a = Simulation::new(&cfg);
        for _ in 0..60 {
            a.step().unwrap();
        }
        let saved = a.save();
        let mut b = Simulation::restore(&cfg, &saved).unwrap();
        for _ in 0..60 {
            a.step().unwrap();
            b.step().unwrap();
        }
        let (xa, va) = a.state_by_id();
        let (xb, vb) = b.state_by_id();
        assert_eq!(bits(&xa), bits(&xb), "{switch:?}");
        assert_eq!(bits(&va), bits(&vb), "{switch:?}");
        assert_eq!(a.budget, b.budget);
        assert_eq!((a.t.to_bits(), a.step), (b.t.to_bits(), b.step));
        assert_eq!(a.nl.rebuilds, b.nl.rebuilds);
        assert_eq!(a.p.alpha.len(), switch.map_or(0, |_| a.p.n));
        assert_eq!(a.p.alpha, b.p.alpha, "{switch:?}");
        // Both switches carry the previous ρ (their ∇·v), Cullen–Dehnen the previous
        // ∇·v too; the constant α neither.
        let switched = matches!(switch, Some("morris-monaghan" | "cullen-dehnen"));
        assert_eq!(a.p.rho_prev.len(), if switched { a.p.n } else { 0 });
        assert_eq!(a.p.rho_prev, b.p.rho_prev, "{switch:?}");
        assert_eq!(a.p.div_v_prev, b.p.div_v_prev, "{switch:?}");
        assert_eq!(a.p.curl2, b.p.curl2, "{switch:?} {every:?}");
    }
}

#[test]
fn restore_refuses_state_of_another_size() {
    let small = resolved(&scene_text(0, 3), &[]);
    let big = resolved(&scene_text(0, 3), &["particles.n=9"]);
    let saved = Simulation::new(&small).save();
    let e = Simulation::restore(&big, &saved).expect_err("refused");
    assert!(e.contains("512 particles saved, 729 in the scene"), "{e}");
}

fn opts() -> StreamOptions {
    common::every_stage_options()
}

#[test]
fn every_stage_saved_and_restored_reports_as_if_never_stopped() {
    let cfg = resolved(&scene_text(0, 5), &[]);
    let o = opts();
    let mut sim = Simulation::new(&cfg);
    let mut full = build_stages(&cfg, &o).unwrap();
    let mut first = build_stages(&cfg, &o).unwrap();
    let needs = full
        .iter()
        .fold(Needs::default(), |a, s| a.union(s.needs()));
    let mut frames = Vec::new();
    for _ in 0..50 {
        sim.step().unwrap();
        frames.push(Frame::from_sim(&sim, needs));
    }
    for f in &frames[..23] {
        for s in first.iter_mut() {
            s.consume(f).unwrap();
        }
    }
    let mut second = build_stages(&cfg, &o).unwrap();
    let saved: Vec<(String, Vec<u8>)> = first
        .iter()
        .map(|s| (s.name().to_string(), s.save()))
        .collect();
    sphturb::pipeline::restore_stages(&mut second, &saved).unwrap();
    for f in &frames {
        for s in full.iter_mut() {
            s.consume(f).unwrap();
        }
    }
    for f in &frames[23..] {
        for s in second.iter_mut() {
            s.consume(f).unwrap();
        }
    }
    for (a, b) in full.iter().zip(&second) {
        assert_eq!(a.report(), b.report(), "stage {}", a.name());
    }
}

fn write_scene(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn tmp(name: &str) -> common::Scratch {
    common::Scratch::unmade(&format!("ckpt-{name}"))
}

const STREAM_ARGS: [&str; 12] = [
    "--stages",
    "global,structure,acceleration,density,spectrum",
    "--lags",
    "1,2,4,8,16",
    "--every",
    "25",
    "--checkpoint-every",
    "40",
    "--snapshot-every",
    "100",
    "--snapshot-format",
    "npy,vtk,hdf5",
];

fn stream_cmd(scene: &Path, out: &Path, threads: &str) -> Command {
    let mut c = Command::new(BIN);
    c.arg("stream")
        .arg(scene)
        .arg("--out")
        .arg(out)
        .args(STREAM_ARGS)
        .args(["--threads", threads, "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn resume(dir: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .arg("resume")
        .arg(dir)
        .args(["--threads", "1", "--quiet"])
        .args(extra)
        .output()
        .unwrap()
}

/// The `stats` records of a run directory, and its summary's final diagnostics.
fn results(dir: &Path) -> (Vec<String>, serde_json::Value) {
    let text = std::fs::read_to_string(dir.join("stats.jsonl")).unwrap();
    let stats: Vec<String> = text
        .lines()
        .filter(|l| l.contains(r#""record":"stats""#))
        .map(String::from)
        .collect();
    let summary: serde_json::Value = text
        .lines()
        .rfind(|l| l.contains(r#""record":"summary""#))
        .map(|l| serde_json::from_str(l).unwrap())
        .expect("a summary");
    (stats, summary)
}

/// The snapshot files of a run directory: (name, bytes), sorted by name.
fn snapshots(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let root = dir.join("snapshots");
    for e in std::fs::read_dir(&root).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if p.is_dir() {
            for f in ["x.npy", "v.npy", "a.npy", "rho.npy"] {
                out.push((format!("{name}/{f}"), std::fs::read(p.join(f)).unwrap()));
            }
        } else {
            out.push((name, std::fs::read(&p).unwrap()));
        }
    }
    out.sort();
    out
}

/// The uninterrupted reference of `steps` steps.
/// (its scratch directory's guard, the scene file, the stats lines, the summary).
fn reference(steps: u64, tag: &str) -> (common::Scratch, PathBuf, Vec<String>, serde_json::Value) {
    let base = tmp(&format!("ref-{tag}"));
    let scene = write_scene(&base, "scene.toml", &scene_text(steps, 7));
    let out = base.join("run");
    let st = stream_cmd(&scene, &out, "2").status().unwrap();
    assert!(st.success());
    let (s, sum) = results(&out);
    assert_eq!(sum["status"], "completed");
    (base, scene, s, sum)
}

/// Sends SIGINT (a graceful stop: checkpoint, then exit 130).
fn sigint(child: &std::process::Child) {
    let st = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

/// Starts a run and returns once its first checkpoint exists.
fn start_until_checkpoint(scene: &Path, out: &Path) -> std::process::Child {
    let child = stream_cmd(scene, out, "2").spawn().unwrap();
    let t0 = Instant::now();
    while !out.join("checkpoint.bin").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(2));
    }
    child
}

fn assert_same(dir: &Path, stats: &[String], summary: &serde_json::Value) {
    let (s, sum) = results(dir);
    assert_eq!(s.len(), stats.len(), "number of stats records");
    for (a, b) in s.iter().zip(stats) {
        assert_eq!(a, b);
    }
    assert_eq!(sum["status"], "completed");
    assert_eq!(sum["final"], summary["final"]);
    assert_eq!(sum["steps"], summary["steps"]);
}

#[test]
fn kill_9_mid_run_then_resume_equals_uninterrupted() {
    let (_reference, scene, stats, summary) = reference(1200, "kill9");
    let base = tmp("kill9");
    let out = base.join("run");
    let mut child = start_until_checkpoint(&scene, &out);
    // Kill just after a snapshot (step 100) and usually before the next checkpoint
    // (step 120), so the resume must delete that snapshot and write it again.
    let t0 = Instant::now();
    while !out.join("snapshots/step_0000000100.vtk").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no snapshot");
        std::thread::sleep(Duration::from_millis(1));
    }
    // SIGKILL: no handler runs, whatever was being written is cut off.
    child.kill().unwrap();
    child.wait().unwrap();
    let text = std::fs::read_to_string(out.join("stats.jsonl")).unwrap();
    assert!(
        !text.contains(r#""record":"summary""#),
        "the run ended before it was killed: make it longer"
    );
    let r = resume(&out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_same(&out, &stats, &summary);
    // Snapshots: those after the checkpoint were deleted and written again, so the
    // set and every byte equal the uninterrupted run's.
    let reference_dir = scene.parent().unwrap().join("run");
    let (a, b) = (snapshots(&out), snapshots(&reference_dir));
    assert_eq!(
        a.len(),
        6 * 12,
        "12 snapshots of 4 .npy files, a .vtk and an .hdf5 (resume keeps the formats)"
    );
    assert!(a == b, "snapshots differ from the uninterrupted run's");
}

#[test]
fn sigint_checkpoints_then_resume_equals_uninterrupted_and_torn_line_is_dropped() {
    let (_reference, scene, stats, summary) = reference(600, "sigint");
    let base = tmp("sigint");
    let out = base.join("run");
    let child = start_until_checkpoint(&scene, &out);
    sigint(&child);
    let o = child.wait_with_output().unwrap();
    let text = std::fs::read_to_string(out.join("stats.jsonl")).unwrap();
    if text.contains(r#""status":"completed""#) {
        panic!("the run ended before the signal: make it longer");
    }
    assert_eq!(
        o.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains(r#""status":"interrupted""#));
    // A torn last line, as a crash in the middle of a write leaves it.
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(out.join("stats.jsonl"))
        .unwrap();
    use std::io::Write;
    f.write_all(br#"{"record":"stats","stage":"glo"#).unwrap();
    drop(f);
    let r = resume(&out, &[]);
    let err = String::from_utf8_lossy(&r.stderr).to_string();
    assert!(r.status.success(), "{err}");
    // The resume says what it dropped (a notice record; on stderr unless --quiet).
    let text = std::fs::read_to_string(out.join("stats.jsonl")).unwrap();
    let notice = text
        .lines()
        .find(|l| l.contains("resumed from the checkpoint"))
        .expect("a resume notice");
    assert!(notice.contains("and a torn last line"), "{notice}");
    assert_same(&out, &stats, &summary);
    // The finished run refuses a second resume.
    let again = resume(&out, &[]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("has finished"));
}

/// Runs until the first checkpoint, then stops the run with SIGINT (a resumable
/// directory for the refusal tests): (the scratch directory's guard, the run directory).
fn interrupted(tag: &str, seed: u64) -> (common::Scratch, PathBuf) {
    let base = tmp(tag);
    let scene = write_scene(&base, "scene.toml", &scene_text(100_000, seed));
    let out = base.join("run");
    let child = start_until_checkpoint(&scene, &out);
    sigint(&child);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130));
    (base, out)
}

fn refused(dir: &Path, extra: &[&str]) -> String {
    let r = resume(dir, extra);
    assert_eq!(r.status.code(), Some(2), "resume should be refused");
    String::from_utf8_lossy(&r.stderr).to_string()
}

#[test]
fn truncated_corrupt_foreign_and_incompatible_checkpoints_are_refused() {
    let (_a_dir, a) = interrupted("refuse-a", 11);
    let ck = a.join("checkpoint.bin");
    let good = std::fs::read(&ck).unwrap();

    // Truncated, with no intact previous checkpoint.
    let prev = checkpoint::previous_path(&ck);
    let prev_bytes = std::fs::read(&prev).ok();
    let _ = std::fs::remove_file(&prev);
    std::fs::write(&ck, &good[..good.len() / 2]).unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("is truncated"), "{e}");

    // Corrupt: one flipped bit in the payload.
    let mut bad = good.clone();
    let k = bad.len() - 100;
    bad[k] ^= 0x10;
    std::fs::write(&ck, &bad).unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("checksum mismatch"), "{e}");

    // With the previous checkpoint intact the refusal names the way out.
    if let Some(p) = &prev_bytes {
        std::fs::write(&prev, p).unwrap();
        let e = refused(&a, &[]);
        assert!(e.contains("--previous"), "{e}");
    }

    // Another file altogether.
    std::fs::write(&ck, b"not a checkpoint at all").unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("not an sphturb checkpoint"), "{e}");

    // Another format version (the bytes after the magic).
    let mut other = good.clone();
    other[8..12].copy_from_slice(&99u32.to_le_bytes());
    std::fs::write(&ck, &other).unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("format 99"), "{e}");

    // Another program version, with a valid checksum.
    let (mut h, p) = checkpoint::decode(&ck, &good).unwrap();
    h.program = "sphturb 0.0.1".into();
    std::fs::write(&ck, checkpoint::encode(&h, &p)).unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("written by sphturb 0.0.1"), "{e}");

    // Another build of the same version: refused unless asked.
    let (mut h, p) = checkpoint::decode(&ck, &good).unwrap();
    h.git_revision = "0123456789ab".into();
    std::fs::write(&ck, checkpoint::encode(&h, &p)).unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("--allow-build-change"), "{e}");

    // A checkpoint of another run (another seed) copied in.
    let (_b_dir, b) = interrupted("refuse-b", 12);
    std::fs::copy(b.join("checkpoint.bin"), &ck).unwrap();
    let e = refused(&a, &[]);
    assert!(e.contains("belongs to another run"), "{e}");

    // The good one still resumes.
    std::fs::write(&ck, &good).unwrap();
    let out = Command::new(BIN)
        .arg("resume")
        .arg(&a)
        .args(["--quiet"])
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    // It would run for a long time: stop it once it is clearly running.
    std::thread::sleep(Duration::from_millis(300));
    sigint(&out);
    let o = out.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130));
}

#[test]
fn previous_checkpoint_resumes_when_the_latest_is_corrupt() {
    let (_reference, scene, stats, summary) = reference(400, "prev");
    let base = tmp("prev");
    let out = base.join("run");
    let child = start_until_checkpoint(&scene, &out);
    // Let a second checkpoint rotate the first into checkpoint.prev.bin.
    let prev = checkpoint::previous_path(&out.join("checkpoint.bin"));
    let t0 = Instant::now();
    while !prev.exists() {
        assert!(t0.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(2));
    }
    Command::new("kill")
        .args(["-KILL", &child.id().to_string()])
        .status()
        .unwrap();
    child.wait_with_output().unwrap();
    let ck = out.join("checkpoint.bin");
    let mut bytes = std::fs::read(&ck).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 1;
    std::fs::write(&ck, &bytes).unwrap();
    let e = refused(&out, &[]);
    assert!(e.contains("--previous"), "{e}");
    let r = resume(&out, &["--previous"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_same(&out, &stats, &summary);
}

#[test]
fn a_non_empty_directory_is_not_overwritten() {
    let base = tmp("nonempty");
    let scene = write_scene(&base, "scene.toml", &scene_text(10, 1));
    // `base` holds the scene file: not empty, not a run directory.
    let o = Command::new(BIN)
        .arg("stream")
        .arg(&scene)
        .arg("--out")
        .arg(&base)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is not empty"));
    let o = Command::new(BIN)
        .arg("stream")
        .arg(&scene)
        .arg("--out")
        .arg(&base)
        .arg("--force")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an sphturb run directory"));
    assert!(scene.exists());
}

/// Regression: a reproduce run could not be resumed. Floats of its run.json (the
/// pilot's t_end, 15.804711728933233) came back 1 ulp off — serde_json's default float
/// parser is not correctly rounded — so the resumed run's fingerprint differed from the
/// checkpoint's and the resume was refused as "another run"; a pilot's c_s read the
/// same way would have changed the continuation. Fixed by serde_json's
/// `float_roundtrip`.
#[test]
fn resume_accepts_options_with_full_precision_floats() {
    let base = tmp("floats");
    let scene = write_scene(&base, "scene.toml", &scene_text(100_000, 5));
    let out = base.join("run");
    let mut c = stream_cmd(&scene, &out, "2");
    // 15.804711728933233 is one that the default parser reads 1 ulp off.
    c.args([
        "--start",
        "15.804711728933233",
        "--every-time",
        "0.0123456789012345",
    ]);
    let child = c.spawn().unwrap();
    let t0 = Instant::now();
    while !out.join("checkpoint.bin").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(2));
    }
    sigint(&child);
    assert_eq!(child.wait_with_output().unwrap().status.code(), Some(130));
    let r = Command::new(BIN)
        .arg("resume")
        .arg(&out)
        .arg("--quiet")
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // It resumed (it would run for long): stop it again, cleanly.
    std::thread::sleep(Duration::from_millis(500));
    sigint(&r);
    let o = r.wait_with_output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
