//! Shared helpers for the integration tests.
#![allow(clippy::needless_range_loop)]
#![allow(dead_code)]

use sphturb::scene::{Resolved, Scene};
use sphturb::sph::engine::Simulation;
use std::process::Command;

/// A test's scratch directory `$TMPDIR/sphturb-TAG-<pid>`, removed when the guard
/// drops — unless the test is failing (panicking), when it stays for a post-mortem and
/// its path is printed. Dereferences to its path.
pub struct Scratch(std::path::PathBuf);

impl Scratch {
    /// A fresh, empty directory (an older one of the same name is removed first).
    pub fn dir(tag: &str) -> Scratch {
        let s = Scratch::unmade(tag);
        std::fs::create_dir_all(&s.0).unwrap();
        s
    }

    /// The path, with nothing there yet: for commands that must create it themselves
    /// (`stream --out DIR`).
    pub fn unmade(tag: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("sphturb-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        Scratch(d)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept for a look: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

/// A scene from TOML text plus overrides; panics on error (tests only).
pub fn resolved(toml: &str, sets: &[&str]) -> Resolved {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Scene::from_toml(toml, "<test>", &sets)
        .and_then(|s| s.resolve())
        .unwrap_or_else(|e| panic!("test scene: {e}"))
}

/// An unforced, inviscid scene at `n`³ with c_s = `cs`.
pub fn base(n: usize, cs: f64, init: &str) -> String {
    format!(
        r#"
name = "test"
[particles]
n = {n}
[eos]
cs = {cs}
[init]
kind = "{init}"
[time]
end = 1.0
"#
    )
}

pub fn run_until(sim: &mut Simulation, t_end: f64) {
    while sim.t < t_end {
        sim.step().unwrap_or_else(|e| panic!("{e}"));
    }
}

/// A forced, viscous scene at `n`³: target Ma = 1, ν = 1e-3, F_R = 0.01, t_end = 100.
pub fn forced(n: usize) -> String {
    format!(
        r#"
[particles]
n = {n}
[eos]
target_mach = 1.0
[viscosity]
model = "espanol-revenga"
nu = 1e-3
[forcing]
model = "kida-orszag"
fr = 0.01
[time]
end = 100.0
"#
    )
}

/// A forced, viscous scene at `n`³ with a fixed Δt = 0.005 (the structure stage needs
/// one), c_s = 5, stopping after `steps` steps.
/// `forced_fixed_dt` with c_s controlled to Ma = 1 over its first 0.6 T_D (intervals
/// of 0.1 T_D, memory 0.2 T_D) instead of a fixed c_s.
pub fn forced_mach_control(n: usize, steps: u64, seed: u64) -> String {
    forced_fixed_dt(n, steps, seed).replace(
        "cs = 5.0",
        "target_mach = 1.0\nmach_control_until = 0.6\nmach_control_interval = 0.1\nmach_control_memory = 0.2",
    )
}

pub fn forced_fixed_dt(n: usize, steps: u64, seed: u64) -> String {
    format!(
        r#"
seed = {seed}
[particles]
n = {n}
[eos]
cs = 5.0
[viscosity]
model = "espanol-revenga"
nu = 1e-3
[forcing]
model = "kida-orszag"
fr = 0.05
fc = 0.01
[time]
end = 1000.0
fixed_dt = 0.005
max_steps = {steps}
"#
    )
}

/// Runs the `sphturb` binary with `args`: exit code, stdout as JSON lines, stderr.
pub fn sphturb_json(args: &[&str]) -> (Option<i32>, Vec<serde_json::Value>, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args(args)
        .output()
        .unwrap();
    let lines = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (
        o.status.code(),
        lines,
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// Stream options with every stage (lags 1,2,4,8, batches of 5, depth 4, inline).
pub fn every_stage_options() -> sphturb::drivers::stream::StreamOptions {
    sphturb::drivers::stream::StreamOptions {
        stages: [
            "global",
            "structure",
            "structure-unforced",
            "acceleration",
            "density",
            "spectrum",
        ]
        .map(String::from)
        .to_vec(),
        lags: vec![1, 2, 4, 8],
        stride: 1,
        every: 10,
        every_time: None,
        every_wall: None,
        mode: sphturb::pipeline::Mode::Inline,
        threads: 1,
        batch: 5,
        start: 0.0,
        start_auto: false,
        spectrum_every: 3,
        spectrum_grid: None,
        spectrum_fit: None,
        history_depth: Some(4),
        lags_time: None,
        ensemble: None,
    }
}

/// The final `stats` records of a JSON-lines output: (stage, report), in order.
pub fn final_reports(lines: &[serde_json::Value]) -> Vec<(String, serde_json::Value)> {
    lines
        .iter()
        .filter(|l| l["record"] == "stats" && l["final"] == true)
        .map(|l| {
            (
                l["stage"].as_str().unwrap().to_string(),
                l["report"].clone(),
            )
        })
        .collect()
}

/// `mpirun -n N --oversubscribe sphturb ARGS`: (exit code, the JSON lines of stdout,
/// stderr). Needs Open MPI's `mpirun` (the `mpi` feature's tests).
pub fn mpirun(n: usize, args: &[&str]) -> (Option<i32>, Vec<serde_json::Value>, String) {
    let mut c = Command::new("mpirun");
    c.args(["-n", &n.to_string(), "--oversubscribe"]);
    // Open MPI refuses root without this (CI runs as root).
    c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1");
    let o = c
        .arg(env!("CARGO_BIN_EXE_sphturb"))
        .args(args)
        .output()
        .expect("mpirun (openmpi-bin) is needed for the mpi feature's tests");
    let lines = String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    (
        o.status.code(),
        lines,
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// A forced, viscous 16³ scene with the switch-controlled artificial viscosity,
/// started from a Taylor–Green field so that particles cross a decomposition's cuts
/// within a few dozen steps (adaptive Δt).
pub fn decomposition_scene() -> String {
    forced(16)
        .replace("target_mach = 1.0", "cs = 3.0")
        .replace("fr = 0.01", "fr = 0.05")
        + r#"
[init]
kind = "taylor-green"
amplitude = 1.0
[artificial_viscosity]
switch = "cullen-dehnen"
alpha_min = 0.0
alpha_max = 1.0
beta = 2.0
"#
}

/// `forced_mach_control` at 16³ with the Cullen–Dehnen artificial viscosity, 200
/// fixed steps: a split stream's checkpoint then carries the Mach control, the
/// switch's α and the balanced cuts.
pub fn split_resume_scene() -> String {
    forced_mach_control(16, 200, 3)
        + r#"
[artificial_viscosity]
switch = "cullen-dehnen"
alpha_min = 0.0
alpha_max = 1.0
beta = 2.0
"#
}

/// A scratch directory `sphturb-TAG-<pid>` holding `split_resume_scene` as
/// scene.toml: (the directory, the scene file's path).
pub fn split_resume_dir(tag: &str) -> (Scratch, String) {
    let dir = Scratch::dir(tag);
    let sc = dir.join("scene.toml");
    std::fs::write(&sc, split_resume_scene()).unwrap();
    let sc = sc.display().to_string();
    (dir, sc)
}

/// `stream SCENE --out OUT` arguments for a split run's checkpoint tests: every
/// stage, a checkpoint every 40 steps, a snapshot (every format) every 30, balanced
/// slabs, one thread.
pub fn split_dir_args<'a>(scene: &'a str, out: &'a str) -> Vec<&'a str> {
    vec![
        "stream",
        scene,
        "--out",
        out,
        "--balance",
        "--stages",
        "global,structure,acceleration,density,spectrum",
        "--lags",
        "1,2,4,8",
        "--every",
        "20",
        "--checkpoint-every",
        "40",
        "--snapshot-every",
        "30",
        "--snapshot-format",
        "npy,vtk,hdf5",
        "--quiet",
        "--threads",
        "1",
    ]
}

/// The `stats` records of a run directory's stats file, as written.
pub fn dir_stats(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("stats.jsonl"))
        .unwrap()
        .lines()
        .filter(|l| l.contains(r#""record":"stats""#))
        .map(String::from)
        .collect()
}

/// Every file under a run directory's `snapshots/`, (relative path, bytes), sorted.
pub fn dir_snapshots(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    fn walk(base: &std::path::Path, at: &std::path::Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(at).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, &dir.join("snapshots"), &mut out);
    out.sort();
    out
}

/// Spawns `cmd` and returns once `dir` holds its first checkpoint.
pub fn until_checkpoint(cmd: &mut Command, dir: &std::path::Path) -> std::process::Child {
    let child = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while !dir.join("checkpoint.bin").exists() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child
}

/// The amplitude of the sin x_`axis` mode of v_`comp`: Σ v sin x / Σ sin² x.
pub fn sin_mode_amplitude(sim: &Simulation, comp: usize, axis: usize) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..sim.p.n {
        let s = sim.p.x[axis][i].sin();
        num += sim.p.v[comp][i] * s;
        den += s * s;
    }
    num / den
}
