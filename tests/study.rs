//! The study runner on tiny matrices: the table's shape, finite errors with error
//! bars, the Taylor–Green error falling with resolution, reference-based errors, the
//! Pareto front, and refusals of bad study files.

use sphturb::analysis::study::{self, Measure};
use std::path::{Path, PathBuf};

mod common;

/// A study file in its own scratch directory (removed with it); dereferences to the
/// file's path.
struct StudyFile {
    _dir: common::Scratch,
    path: PathBuf,
}

impl std::ops::Deref for StudyFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

fn write_study(tag: &str, text: &str) -> StudyFile {
    let dir = common::Scratch::dir(&format!("study-{tag}"));
    let p = dir.join("study.toml");
    std::fs::write(&p, text).unwrap();
    StudyFile { _dir: dir, path: p }
}

fn configs() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .display()
        .to_string()
}

/// A study of `quick-16-ma10` at n³ with Δt = 0.05 to t = `end`: the measures (a TOML
/// list's items), the `[stream]` lines (batch 5 added) and one axis's lines.
fn quick_study(
    tag: &str,
    n: usize,
    end: f64,
    measures: &str,
    stream: &str,
    axis: &str,
) -> StudyFile {
    write_study(
        tag,
        &format!(
            r#"
name = "tiny-{tag}"
scene = "{}/quick-16-ma10.toml"
set = ["particles.n={n}", "time.fixed_dt=0.05", "time.dynamical_times=", "time.end={end}"]
measures = [{measures}]
[stream]
{stream}
batch = 5
[[axis]]
{axis}
"#,
            configs()
        ),
    )
}

#[test]
fn taylor_green_error_falls_with_resolution_and_the_table_has_every_setting() {
    let p = write_study(
        "tg",
        &format!(
            r#"
name = "tiny-resolution"
scene = "{}/taylor-green.toml"
set = ["time.end=1.0"]
measures = ["taylor-green", "taylor-green-total"]
[[axis]]
key = "particles.n"
values = [10, 14, 18]
"#,
            configs()
        ),
    );
    let (spec, base) = study::load(&p).unwrap();
    let r = study::run(&spec, &base, 2, |_| {}).unwrap();
    assert_eq!(r.settings.len(), 3);
    let mut viscous_err = Vec::new();
    for s in &r.settings {
        assert!(s.wall_s > 0.0 && s.particle_steps_per_s > 0.0);
        assert!(s.memory_bytes_estimate > 0.0);
        assert_eq!(s.errors.len(), 2);
        for (m, e) in &s.errors {
            let e = e.expect("Taylor–Green errors need no reference");
            assert!(e.value.is_finite() && e.se.unwrap().is_finite(), "{m:?}");
        }
        let (_, e) = s
            .errors
            .iter()
            .find(|(m, _)| *m == Measure::TaylorGreen)
            .unwrap();
        viscous_err.push(e.unwrap().value);
    }
    assert!(
        viscous_err.windows(2).all(|w| w[1] < w[0]),
        "viscous decay-rate error should fall with n: {viscous_err:?}"
    );
    // Definition: the viscous part is the total rate minus the inviscid twin's rate,
    // so it lies below the total (numerical dissipation is positive).
    for s in &r.settings {
        let get = |m| s.estimates.iter().find(|(mm, _)| *mm == m).unwrap().1.value;
        assert!(get(Measure::TaylorGreen) < get(Measure::TaylorGreenTotal));
    }
    let out = p.parent().unwrap().join("out");
    study::write(&r, &out).unwrap();
    let md = std::fs::read_to_string(out.join("study.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| n=")).count(), 3);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    assert_eq!(json["settings"].as_array().unwrap().len(), 3);
    assert!(std::fs::read_to_string(out.join("pareto.svg"))
        .unwrap()
        .contains("Pareto front"));
}

#[test]
fn statistical_measures_compare_with_the_reference_setting() {
    let p = quick_study(
        "stats",
        8,
        6.0,
        r#""flatness", "lnrho-skewness", "structure-online""#,
        "start = 2.0\nlags = \"1,2,4,8\"",
        r#"values = [{ "stream.history_depth" = 2, "stream.stride" = 1 }, { "stream.history_depth" = 8, "stream.stride" = 1 }]"#,
    );
    let (spec, base) = study::load(&p).unwrap();
    let r = study::run(&spec, &base, 1, |_| {}).unwrap();
    assert_eq!(r.reference, 1);
    let (a, b) = (&r.settings[0], &r.settings[1]);
    // The reference has no error; the other has finite errors with error bars.
    assert!(b.errors.iter().all(|(_, e)| e.is_none()));
    for (m, e) in &a.errors {
        let e = e.unwrap_or_else(|| panic!("{m:?} lacks an error"));
        assert!(e.value.is_finite() && e.se.unwrap().is_finite(), "{m:?}");
    }
    // Same frames, same seed: the flatness and skewness do not depend on the history
    // depth (error exactly 0); S_2 at lag 8 does (depth 2 serves it from fewer origins).
    let err = |m| {
        a.errors
            .iter()
            .find(|(mm, _)| *mm == m)
            .unwrap()
            .1
            .unwrap()
            .value
    };
    assert_eq!(err(Measure::Flatness), 0.0);
    assert_eq!(err(Measure::LnrhoSkewness), 0.0);
    assert!(err(Measure::StructureOnline) > 0.0);
}

#[test]
fn resolved_slope_and_energy_drift_measures_read_the_stage_reports() {
    // 18³ is the smallest n with a resolved range (2 ≤ k ≤ n/6 = 3).
    let p = quick_study(
        "resolved",
        18,
        4.0,
        r#""spectrum-slope-resolved", "spectrum-slope-interpolated", "e-kin-drift", "noise""#,
        "start = 1.0\nlags = \"1\"",
        "key = \"stream.spectrum_every\"\nvalues = [2, 1]",
    );
    let (spec, base) = study::load(&p).unwrap();
    let r = study::run(&spec, &base, 1, |_| {}).unwrap();
    let get = |i: usize, m: Measure| {
        let s = &r.settings[i];
        let est = s.estimates.iter().find(|(mm, _)| *mm == m).unwrap().1;
        let err = s.errors.iter().find(|(mm, _)| *mm == m).unwrap().1;
        (est, err)
    };
    // The slopes are compared with the reference setting's: |α − α_ref|; the two
    // estimators give different slopes of the same frames.
    for m in [
        Measure::SpectrumSlopeResolved,
        Measure::SpectrumSlopeInterpolated,
    ] {
        let (a, ea) = get(0, m);
        let (b, eb) = get(1, m);
        assert!(
            a.value.is_finite() && b.value.is_finite() && a.value != b.value,
            "{m:?}"
        );
        assert!(eb.is_none());
        assert_eq!(ea.unwrap().value, (a.value - b.value).abs(), "{m:?}");
    }
    assert_ne!(
        get(0, Measure::SpectrumSlopeResolved).0.value,
        get(0, Measure::SpectrumSlopeInterpolated).0.value
    );
    // The drift and the noise need no reference: the error is |d| (and ⟨noise⟩), the
    // same in both settings, which share every frame and differ only in the spectrum's
    // cadence.
    for m in [Measure::EKinDrift, Measure::Noise] {
        let (d0, e0) = get(0, m);
        let (d1, e1) = get(1, m);
        assert_eq!(d0.value, d1.value, "{m:?}");
        assert!(d0.value.is_finite() && d0.value != 0.0, "{m:?}");
        assert_eq!(e0.unwrap().value, d0.value.abs(), "{m:?}");
        assert_eq!(e1.unwrap().value, d1.value.abs(), "{m:?}");
    }
    let (_, e) = get(0, Measure::EKinDrift);
    assert!(e.unwrap().se.is_some_and(f64::is_finite));
}

#[test]
fn pareto_front_keeps_only_undominated_settings() {
    let pts = [(1.0, 0.5), (2.0, 0.6), (3.0, 0.1), (0.5, 0.9), (4.0, 0.1)];
    assert_eq!(study::pareto_front(&pts), vec![3, 0, 2]);
}

#[test]
fn bad_study_files_are_refused_with_the_field() {
    let p = write_study(
        "bad",
        &format!(
            r#"
name = "bad"
scene = "{}/taylor-green.toml"
measures = ["taylor-green", "flatness"]
[[axis]]
key = "particles.n"
values = [10]
"#,
            configs()
        ),
    );
    let (spec, base) = study::load(&p).unwrap();
    let e = study::run(&spec, &base, 1, |_| {}).unwrap_err().to_string();
    assert!(e.contains("`measures`") && e.contains("on its own"), "{e}");
    let p = write_study("bad2", "name = \"x\"\nscene = \"a.toml\"\nmeasures = [\"speed\"]\n[[axis]]\nkey = \"a\"\nvalues = [1]\n");
    let e = study::load(&p).unwrap_err().to_string();
    assert!(e.contains("speed"), "{e}");
    let p = write_study(
        "bad3",
        &format!(
            "name = \"x\"\nscene = \"{}/taylor-green.toml\"\nmeasures = [\"taylor-green\"]\n[[axis]]\nkey = \"particles.kappa\"\nvalues = [9.0]\n",
            configs()
        ),
    );
    let (spec, base) = study::load(&p).unwrap();
    let e = study::run(&spec, &base, 1, |_| {}).unwrap_err().to_string();
    assert!(
        e.contains("kappa=9") && e.contains("particles.kappa"),
        "{e}"
    );
}

#[test]
fn dry_run_lists_every_setting_of_the_matrix_and_runs_nothing() {
    let out = common::Scratch::unmade("study-dry");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args([
            "study",
            &format!("{}/study-kernel.toml", configs()),
            "--dry-run",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    // 3 kernels × 4 values of κ, the last axis varying fastest.
    assert_eq!(text.lines().count(), 12, "{text}");
    assert!(text
        .lines()
        .next()
        .unwrap()
        .ends_with("kernel=lucy kappa=2.5"));
    assert!(text
        .lines()
        .last()
        .unwrap()
        .ends_with("kernel=wendland-c4 kappa=4.0"));
    assert!(!out.exists(), "a dry run writes nothing");
}
