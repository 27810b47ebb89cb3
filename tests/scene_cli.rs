//! Scenes and the command line: bad input gets a clear error naming the field,
//! the value and what is allowed, with a non-zero exit code; overrides work; the
//! default scene and every shipped scene validate.
#![allow(clippy::needless_range_loop)]

use sphturb::scene::Scene;
use std::process::Command;

fn err_of(toml: &str, sets: &[&str]) -> String {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    match Scene::from_toml(toml, "<test>", &sets).and_then(|s| s.resolve()) {
        Ok(_) => panic!("expected an error for {sets:?}"),
        Err(e) => e.to_string(),
    }
}

const GOOD: &str = r#"
[particles]
n = 16
[eos]
cs = 1.0
[viscosity]
model = "espanol-revenga"
nu = 1e-3
[time]
end = 1.0
"#;

#[test]
fn bad_values_name_field_value_and_allowed_range() {
    for (set, field, value) in [
        ("particles.n=6", "particles.n", "6"),
        ("particles.n=100000", "particles.n", "100000"),
        ("particles.kappa=0.5", "particles.kappa", "0.5"),
        ("particles.kappa=nan", "particles.kappa", "NaN"),
        ("viscosity.nu=-1e-3", "viscosity.nu", "-0.001"),
        ("eos.cs=0", "eos.cs", "0"),
        ("eos.cs=-2", "eos.cs", "-2"),
        ("eos.gamma=0", "eos.gamma", "0"),
        ("eos.gamma=inf", "eos.gamma", "inf"),
        ("time.end=-1", "time.end", "-1"),
        ("time.cfl=0", "time.cfl", "0"),
        ("time.skin=100", "time.skin", "100"),
        ("eos.pilot_n=3", "eos.pilot_n", "3"),
        (
            "eos.pilot_dynamical_times=2",
            "eos.pilot_dynamical_times",
            "2",
        ),
    ] {
        let e = err_of(GOOD, &[set]);
        assert!(
            e.contains(field) && e.contains(value),
            "{set}: message `{e}` must name {field} and {value}"
        );
        assert!(
            e.contains("allowed") || e.contains("must") || e.contains("need"),
            "{set}: `{e}` must say what is allowed"
        );
    }
}

#[test]
fn unknown_keys_and_malformed_files_are_rejected() {
    let e = err_of(GOOD, &["particles.nn=16"]);
    assert!(e.contains("nn"), "{e}");
    let e = err_of(GOOD, &["viscosity.model=magic"]);
    assert!(e.contains("magic"), "{e}");
    let e = err_of(GOOD, &["particles.precision=f16"]);
    assert!(
        e.contains("particles.precision") && e.contains("f16") && e.contains("mixed"),
        "{e}"
    );
    let e = err_of("[particles\nn = 3", &[]);
    assert!(e.contains("malformed"), "{e}");
    let e = err_of(GOOD, &["nokey"]);
    assert!(
        e.contains("nokey") && e.contains("section.key=value"),
        "{e}"
    );
    let e = err_of(GOOD, &["particles.n.x=3"]);
    assert!(e.contains("not a section"), "{e}");
    let e = err_of(GOOD, &["eos.target_mach=1"]);
    assert!(e.contains("exactly one"), "{e}");
}

#[test]
fn overrides_change_the_resolved_scene() {
    let s = Scene::from_toml(
        GOOD,
        "<test>",
        &[
            "particles.n=20".into(),
            "particles.kernel=wendland-c4".into(),
        ],
    )
    .unwrap()
    .resolve()
    .unwrap();
    assert_eq!(s.n, 20);
    assert!(s.effects.list().contains(&"kernel:wendland-c4".to_string()));
    // Removing a key with `key=`.
    let s = Scene::from_toml(
        GOOD,
        "<test>",
        &["viscosity.nu=".into(), "viscosity.model=none".into()],
    )
    .unwrap()
    .resolve()
    .unwrap();
    assert_eq!(s.nu, None);
    assert!(!s.effects.list().iter().any(|e| e.starts_with("viscosity")));
}

#[test]
fn default_and_shipped_scenes_validate() {
    Scene::load(None, &[]).unwrap().resolve().unwrap();
    let mut count = 0;
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs")).unwrap() {
        let path = entry.unwrap().path();
        let study = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("study-"));
        if study {
            // Study files: every setting of the matrix resolves.
            let (spec, base) = sphturb::analysis::study::load(&path).unwrap();
            let k = sphturb::analysis::study::validate(&spec, &base)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(k >= 2, "{}: {k} settings", path.display());
        } else if path.extension().is_some_and(|e| e == "toml") {
            let p = path.to_str().unwrap();
            let scene = Scene::load(Some(p), &[]).unwrap_or_else(|e| panic!("{p}: {e}"));
            scene.resolve().unwrap_or_else(|e| panic!("{p}: {e}"));
            count += 1;
        }
    }
    assert!(count >= 10, "expected the shipped scene set, found {count}");
}

/// The JSON records of a run's stdout, one per line.
fn json_lines(o: &std::process::Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect()
}

fn sphturb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cli_errors_exit_non_zero_with_a_message() {
    let o = sphturb(&["check", "--set", "viscosity.nu=-1"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("viscosity.nu") && err.contains("-1"), "{err}");
    let o = sphturb(&["run", "/nonexistent/scene.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/nonexistent/scene.toml"), "{err}");
    // Regression: the OS error was printed twice (the message names its source, and
    // the error chain appended it again).
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}

#[test]
fn check_prints_what_the_scene_implies() {
    let o = sphturb(&["check"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "Δx",
        "92 on the lattice",
        "c_s",
        "effects",
        "Δt (initial)",
        "memory",
    ] {
        assert!(
            out.contains(needle),
            "check output lacks `{needle}`:\n{out}"
        );
    }
}

#[test]
fn run_prints_header_diagnostics_and_summary_as_json_lines() {
    let o = sphturb(&[
        "run",
        "--set",
        "particles.n=8",
        "--set",
        "time.dynamical_times=",
        "--set",
        "time.end=2.0",
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines = json_lines(&o);
    assert_eq!(lines[0]["record"], "header");
    assert_eq!(lines.last().unwrap()["record"], "summary");
    assert_eq!(lines.last().unwrap()["status"], "completed");
    assert!(lines.iter().filter(|l| l["record"] == "diag").count() >= 3);
    assert!(lines[0]["effects"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e == "forcing:kida-orszag-solenoidal"));
    let fin = &lines.last().unwrap()["final"];
    assert!(fin["t"].as_f64().unwrap() >= 2.0);
}

/// Runs sphturb, reads a few bytes of its output and closes the pipe, like `| head`.
fn exits_cleanly_on_closed_pipe(args: &[&str]) {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut buf = [0u8; 256];
    out.read_exact(&mut buf).unwrap();
    drop(out);
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "exit status {status:?} after the reader closed the pipe"
    );
}

#[test]
fn a_closed_pipe_is_not_an_error() {
    exits_cleanly_on_closed_pipe(&[
        "run",
        "--set",
        "particles.n=8",
        "--set",
        "output.every_steps=1",
        "--threads",
        "1",
    ]);
}

#[test]
fn stream_writes_stage_reports_and_fixes_an_adaptive_dt_by_a_probe() {
    // An adaptive scene with the structure stage at lags in frames: Δt fixed by the
    // probe (it was refused before `dt_probe.rs`), recorded in the header and used by
    // the run (without `--lags` the lags are in time and Δt stays adaptive:
    // tests/lags_time.rs).
    let o = sphturb(&[
        "stream",
        "--set",
        "particles.n=8",
        "--set",
        "time.dynamical_times=",
        "--set",
        "time.end=2.0",
        "--lags",
        "1,2,4,8,16,32",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let probe = &lines[0]["dt_probe"];
    let dt = probe["fixed_dt"]
        .as_f64()
        .expect("the header records the probe");
    assert_eq!(dt, 0.5 * probe["min_adaptive_dt"].as_f64().unwrap());
    assert_eq!(probe["probe_until"].as_f64(), Some(0.5));
    assert!(probe["override"]
        .as_str()
        .unwrap()
        .contains("time.fixed_dt="));
    let summary = lines.last().unwrap();
    assert_eq!(summary["final"]["dt"].as_f64(), Some(dt));
    assert_eq!(summary["final"]["dt_limiter"], "fixed");
    // The cost of each statistic: one entry per stage, its seconds in `consume` and
    // µs per particle per frame = busy_s · 1e6 / (frames · N).
    let frames = summary["frames"].as_f64().unwrap();
    let cost = summary["stage_cost"].as_array().unwrap();
    let names: Vec<&str> = cost.iter().map(|c| c["stage"].as_str().unwrap()).collect();
    assert_eq!(names, ["global", "structure", "acceleration", "density"]);
    for c in cost {
        let busy = c["busy_s"].as_f64().unwrap();
        let per = c["us_per_particle_frame"].as_f64().unwrap();
        assert!(
            busy >= 0.0 && (per - busy * 1e6 / (frames * 512.0)).abs() <= 1e-12 * per.max(1e-300)
        );
    }
    assert!(summary["frame_build_s"].as_f64().unwrap() > 0.0);
    let o = sphturb(&[
        "stream",
        "--set",
        "particles.n=8",
        "--set",
        "time.dynamical_times=",
        "--set",
        "time.end=3.0",
        "--set",
        "time.fixed_dt=0.1",
        "--lags",
        "log:1:8:4",
        "--every",
        "10",
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines = json_lines(&o);
    assert_eq!(lines[0]["record"], "header");
    assert_eq!(lines[0]["lags_frames"], serde_json::json!([1, 2, 4, 8]));
    let finals: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l["record"] == "stats" && l["final"] == true)
        .collect();
    let names: Vec<&str> = finals
        .iter()
        .map(|l| l["stage"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["global", "structure", "acceleration", "density"]);
    assert!(finals[1]["report"]["lags"][0]["S"][1].as_f64().unwrap() > 0.0);
    assert!(finals[0]["report"]["e_kin"]["mean"].as_f64().unwrap() > 0.0);
    let summary = lines.last().unwrap();
    assert_eq!(summary["record"], "summary");
    assert_eq!(summary["frames"], 30);
    let o = sphturb(&["stream", "--lags", "0,2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lags"));
}

#[test]
fn stream_lags_in_tau_eta_auto_start_and_time_interval() {
    // τ_η = (ν/ε0)^½ = (1e-4/0.01)^½ = 0.1; Δt = 0.05: 0.5, 1, 2 τ_η → 1, 2, 4 frames.
    // The default set-up without the Mach control (the window opens only after c_s is
    // frozen, 3 T_D in the embedded default), with a constant-parameter switch below.
    let o = sphturb(&[
        "stream",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/default-paper.toml"),
        "--set",
        "particles.n=8",
        "--set",
        "viscosity.nu=1e-4",
        "--set",
        "time.dynamical_times=",
        "--set",
        "time.end=30.0",
        "--set",
        "time.fixed_dt=0.05",
        // The detector also asks for a balanced energy budget, which the paper's
        // method never reaches (its energy piles up as particle noise).
        "--set",
        "artificial_viscosity.switch=cullen-dehnen",
        "--lags-tau-eta",
        "0.5,1,2",
        "--start",
        "auto",
        "--batch",
        "4",
        "--every-time",
        "2.0",
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines[0]["lags_frames"], serde_json::json!([1, 2, 4]));
    let summary = lines.last().unwrap();
    let started = summary["statistics_started_at"]
        .as_f64()
        .expect("the detector fired");
    assert!(lines.iter().any(|l| l["record"] == "notice"));
    // Live reports (not final) come at least 2 time units apart, all after the start.
    let ts: Vec<f64> = lines
        .iter()
        .filter(|l| l["record"] == "stats" && l["final"] == false && l["stage"] == "global")
        .map(|l| l["t"].as_f64().unwrap())
        .collect();
    assert!(!ts.is_empty());
    assert!(ts.iter().all(|&t| t >= started));
    assert!(ts.windows(2).all(|w| w[1] - w[0] >= 2.0 - 1e-9), "{ts:?}");
    let o = sphturb(&[
        "stream",
        "--lags-tau-eta",
        "1",
        "--set",
        "time.fixed_dt=0.1",
        "--set",
        "viscosity.model=none",
        "--set",
        "viscosity.nu=",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs viscosity"));
}

#[test]
fn stream_into_a_closed_pipe_is_not_an_error() {
    exits_cleanly_on_closed_pipe(&[
        "stream",
        "--set",
        "particles.n=8",
        "--set",
        "time.fixed_dt=0.05",
        "--set",
        "time.dynamical_times=",
        "--set",
        "time.end=50",
        "--every",
        "1",
        "--threads",
        "1",
    ]);
}

/// Every shipped scene streams with the default stages, adaptive Δt or not (the
/// structure stages get a fixed Δt from the probe, `dt_probe.rs`, recorded in the
/// header): a few steps each, exit 0, every line JSON, the summary completed.
#[test]
fn every_shipped_scene_streams_with_the_default_stages() {
    let mut scenes = 0;
    let mut probed = 0;
    let mut names: Vec<_> = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .filter(|p| {
            !p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("study-")
        })
        .collect();
    names.sort();
    for path in names {
        let p = path.display().to_string();
        let o = sphturb(&[
            "stream",
            &p,
            "--set",
            "time.dynamical_times=",
            "--set",
            "time.end=1.0",
            "--set",
            "time.max_steps=4",
            "--lags",
            "1,2",
            "--threads",
            "2",
        ]);
        assert!(
            o.status.success(),
            "{p}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{p}: {e}: {l}")))
            .collect();
        let head = &lines[0];
        assert_eq!(head["record"], "header", "{p}");
        if !head["dt_probe"].is_null() {
            probed += 1;
            let dt = head["dt_probe"]["fixed_dt"].as_f64().unwrap();
            assert!(dt > 0.0 && dt.is_finite(), "{p}: {dt}");
            assert_eq!(head["scene"]["time"]["fixed_dt"].as_f64(), Some(dt), "{p}");
        }
        let summary = lines.last().unwrap();
        assert_eq!(summary["record"], "summary", "{p}");
        assert_eq!(summary["status"], "completed", "{p}");
        scenes += 1;
    }
    assert!(scenes >= 25, "{scenes} scenes");
    assert!(probed >= 20, "adaptive scenes probed: {probed}");
}
