//! `sphturb report`: the report's numbers are the final records' numbers, its figures
//! exist with labelled axes, and snapshots hold the engine's state in id order.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_sphturb");

/// A stream run in a scratch directory: (its guard, the run directory inside it).
fn run_dir(tag: &str, extra: &[&str]) -> (common::Scratch, PathBuf) {
    let base = common::Scratch::dir(&format!("report-{tag}"));
    let scene = base.join("scene.toml");
    std::fs::write(&scene, common::forced_fixed_dt(8, 240, 1)).unwrap();
    let out = base.join("run");
    let st = Command::new(BIN)
        .arg("stream")
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .args([
            "--stages",
            "global,structure,acceleration,density,spectrum",
            "--lags",
            "1,2,4,8",
            "--every",
            "40",
            "--quiet",
        ])
        .args(extra)
        .status()
        .unwrap();
    assert!(st.success());
    (base, out)
}

fn at<'a>(v: &'a serde_json::Value, path: &str) -> &'a serde_json::Value {
    path.split('.').fold(v, |v, k| &v[k])
}

fn final_reports(dir: &Path) -> std::collections::HashMap<String, serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("stats.jsonl")).unwrap();
    text.lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["record"] == "stats" && v["final"] == true)
        .map(|v| {
            (
                v["stage"].as_str().unwrap().to_string(),
                v["report"].clone(),
            )
        })
        .collect()
}

#[test]
fn report_numbers_equal_the_final_records_and_figures_are_labelled() {
    let (_base, dir) = run_dir("numbers", &[]);
    let finals = final_reports(&dir);
    assert_eq!(finals.len(), 5);
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/report.json")).unwrap())
            .unwrap();
    let rows = rep["rows"].as_array().unwrap();
    assert!(rows.len() >= 15, "{} rows", rows.len());
    let md = std::fs::read_to_string(dir.join("report/report.md")).unwrap();
    for row in rows {
        let stage = row["stage"].as_str().unwrap();
        let key = row["key"].as_str().unwrap();
        let expected = at(&finals[stage], key).as_f64().unwrap();
        assert_eq!(row["value"].as_f64().unwrap(), expected, "{stage}.{key}");
        // The markdown row shows the same number to 6 significant digits.
        let line = md
            .lines()
            .find(|l| l.contains(&format!("(`{key}`)")) && l.contains(stage))
            .unwrap_or_else(|| panic!("no markdown row for {stage}.{key}"));
        let shown: f64 = line.split('|').nth(2).unwrap().trim().parse().unwrap();
        let tol = 1e-5 * expected.abs().max(1e-300);
        assert!(
            (shown - expected).abs() <= tol,
            "{stage}.{key}: {shown} vs {expected}"
        );
    }
    assert!(md.contains("Status **completed** after 240 steps"));
    for (f, label) in [
        ("spectrum.svg", "E(k)"),
        ("density_pdf.svg", "ln(ρ/ρ0)"),
        ("acceleration_pdf.svg", "La Porta"),
        ("structure.svg", "ζ_4"),
        ("timeseries.svg", "Δt"),
    ] {
        let svg = std::fs::read_to_string(dir.join("report").join(f)).unwrap();
        assert!(svg.starts_with("<svg"), "{f}");
        assert!(svg.contains(label), "{f} lacks {label}");
        assert!(
            md.contains(&format!("]({f})")),
            "report.md does not show {f}"
        );
    }
    // `sphturb report` on the directory rewrites the same report.
    let before = std::fs::read_to_string(dir.join("report/report.json")).unwrap();
    let st = Command::new(BIN).arg("report").arg(&dir).output().unwrap();
    assert!(st.status.success());
    assert_eq!(
        before,
        std::fs::read_to_string(dir.join("report/report.json")).unwrap()
    );
}

fn read_npy_f64(p: &Path) -> (Vec<usize>, Vec<f64>) {
    let mut a = sphturb::io::npy::NpyArray::open(p).unwrap();
    let shape = a.shape.clone();
    let mut out = vec![0.0; shape.iter().product()];
    // One "frame" is everything after the first axis.
    let per = a.frame_len();
    for k in 0..out.len() / per {
        a.read_frame(k, &mut out[k * per..(k + 1) * per]).unwrap();
    }
    (shape, out)
}

/// The engine run directly on a run directory's scene for `steps` steps.
fn replay(dir: &Path, steps: usize) -> sphturb::sph::engine::Simulation {
    let text = std::fs::read_to_string(dir.join("scene.toml")).unwrap();
    let cfg = sphturb::scene::Scene::from_toml(&text, "scene.toml", &[])
        .unwrap()
        .resolve()
        .unwrap();
    let mut sim = sphturb::sph::engine::Simulation::new(&cfg);
    for _ in 0..steps {
        sim.step().unwrap();
    }
    sim
}

#[test]
fn snapshots_hold_the_state_in_id_order() {
    let (_base, dir) = run_dir("snap", &["--snapshot-every", "120"]);
    let snap = dir.join("snapshots/step_0000000240");
    let (shape, x) = read_npy_f64(&snap.join("x.npy"));
    assert_eq!(shape, vec![512, 3]);
    let (rs, rho) = read_npy_f64(&snap.join("rho.npy"));
    assert_eq!(rs, vec![512]);
    // Positions in the box, densities near ρ0, and the same final state as a
    // direct engine run of the scene in id order.
    let sim = replay(&dir, 240);
    let (xs, _) = sim.state_by_id();
    for i in 0..512 {
        for c in 0..3 {
            assert_eq!(x[3 * i + c], xs[c][i], "particle {i} component {c}");
        }
        assert!(rho[i] > 0.5 && rho[i] < 1.5);
    }
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(snap.join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["step"], 240);
    let vtk = std::fs::read(dir.join("snapshots/step_0000000120.vtk")).unwrap();
    assert!(vtk.starts_with(b"# vtk DataFile Version 3.0"));
    // Header, 512 points × 3 doubles, vertices, 2 vectors, 2 scalars.
    assert!(vtk.len() > 512 * 8 * (3 + 3 + 3 + 1) + 512 * 4 * 3);
}

#[test]
fn hdf5_snapshots_are_written_in_the_formats_asked_and_hold_the_state() {
    let (_base, dir) = run_dir(
        "h5",
        &["--snapshot-every", "120", "--snapshot-format", "hdf5"],
    );
    let mut names: Vec<String> = std::fs::read_dir(dir.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    names.sort();
    assert_eq!(names, ["step_0000000120.hdf5", "step_0000000240.hdf5"]);
    let sim = replay(&dir, 240);
    let (xs, vs) = sim.state_by_id();
    let f = sphturb::io::gadget_hdf5::open(&dir.join("snapshots/step_0000000240.hdf5")).unwrap();
    let x = sphturb::io::gadget_hdf5::read_vec3(&f, "PartType0/Coordinates").unwrap();
    let v = sphturb::io::gadget_hdf5::read_vec3(&f, "PartType0/Velocities").unwrap();
    for i in 0..512 {
        for c in 0..3 {
            assert_eq!(x[i][c], xs[c][i], "x of particle {i}, component {c}");
            assert_eq!(v[i][c], vs[c][i], "v of particle {i}, component {c}");
        }
    }
    assert_eq!(
        sphturb::io::gadget_hdf5::header_f64s(&f, "Time"),
        Some(vec![sim.t])
    );
}

#[test]
fn an_unknown_snapshot_format_is_refused_with_the_allowed_ones() {
    let base = common::Scratch::unmade("report-badfmt");
    let out = Command::new(BIN)
        .args(["stream", "--out"])
        .arg(&base)
        .args(["--snapshot-every", "10", "--snapshot-format", "npy,png"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("--snapshot-format") && e.contains("`png`") && e.contains("npy, vtk, hdf5"),
        "{e}"
    );
    assert!(!base.exists(), "nothing written on a refused option");
}

#[test]
fn the_headline_spectrum_slope_is_the_resolved_interpolated_one() {
    // Regression: the report's first "spectrum slope" was the M4′ deposit's over the
    // paper's range, which at Ma 10 lies inside the deposit's shot-noise bump (−0.75
    // where the resolved interpolated slope is −2.45). A 24³ spectrum report with
    // both: the headline is the interpolated slope over 2 ≤ k ≤ n/6 with its range and
    // error; the deposit's slopes follow as diagnostics.
    let spectrum = serde_json::json!({
        "slope": -0.75, "slope_se": 0.05, "slope_fit_k": [2.0, 10.7],
        "slope_resolved": -1.2, "slope_resolved_se": 0.04, "slope_resolved_fit_k": [2.0, 4.0],
        "E_shell_decreasing_to": 6,
        "interpolated": {
            "slope_resolved": -2.45, "slope_resolved_se": 0.02, "slope_resolved_fit_k": [2.0, 4.0],
            "E_shell_decreasing_to": 8,
        },
    });
    let rec = sphturb::analysis::report::RunRecords {
        header: None,
        diags: vec![],
        stats: [(
            "spectrum".to_string(),
            serde_json::json!({ "report": spectrum }),
        )]
        .into(),
        summary: None,
    };
    let rows = sphturb::analysis::report::rows(&rec);
    assert_eq!(rows[0].key, "interpolated.slope_resolved");
    assert_eq!(rows[0].value, -2.45);
    assert_eq!(rows[0].se, Some(0.02));
    assert_eq!(rows[0].name, "spectrum slope (k 2–4)");
    let deposit: Vec<_> = rows
        .iter()
        .filter(|r| !r.key.starts_with("interpolated."))
        .collect();
    assert_eq!(deposit.len(), 3);
    for r in deposit {
        assert!(r.name.starts_with("diagnostic:"), "{}", r.name);
    }
    let paper = rows.iter().find(|r| r.key == "slope").unwrap();
    assert_eq!(
        paper.name,
        "diagnostic: deposit slope, paper's range (k 2–10.7)"
    );
}
