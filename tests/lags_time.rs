//! `stream --lags-time`: structure functions at lags in simulated time, binned by the
//! frames' actual time differences, so the Δt may stay adaptive (issue 14).

mod common;

fn stream(args: &[&str]) -> (Option<i32>, Vec<serde_json::Value>, String) {
    common::sphturb_json(&[&["stream"], args].concat())
}

fn record<'a>(lines: &'a [serde_json::Value], kind: &str) -> &'a serde_json::Value {
    lines
        .iter()
        .find(|l| l["record"] == kind)
        .unwrap_or_else(|| panic!("no {kind} record"))
}

fn final_structure(lines: &[serde_json::Value]) -> &serde_json::Value {
    &lines
        .iter()
        .find(|l| l["record"] == "stats" && l["final"] == true && l["stage"] == "structure")
        .expect("final structure report")["report"]
}

const SCENE: &str = "configs/quick-16-ma1.toml";

#[test]
fn with_a_fixed_step_lags_in_time_equal_lags_in_frames() {
    // Frames at t = k Δt: bins centred on whole multiples of Δt hold exactly the
    // frame lags, so every S_p is the frame-lag stage's.
    let common = [
        SCENE,
        "--set",
        "time.fixed_dt=0.05",
        "--set",
        "time.dynamical_times=0.25",
        "--stages",
        "structure",
        "--every",
        "100000",
    ];
    let (code, frames, err) = stream(&[&common[..], &["--lags", "1,2,4"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let (code, times, err) = stream(&[&common[..], &["--lags-time", "0.05,0.1,0.2"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let (a, b) = (final_structure(&frames), final_structure(&times));
    assert_eq!(b["lags_in"], "time");
    for k in 0..3 {
        assert_eq!(a["lags"][k]["samples"], b["lags"][k]["samples"], "lag {k}");
        for p in 0..6 {
            let (x, y) = (
                a["lags"][k]["S"][p].as_f64().unwrap(),
                b["lags"][k]["S"][p].as_f64().unwrap(),
            );
            assert!(
                (x / y - 1.0).abs() < 1e-12,
                "lag {k} p {}: {x} vs {y}",
                p + 1
            );
        }
    }
}

#[test]
fn adaptive_lags_in_time_agree_with_the_probed_fixed_step_within_errors() {
    // The same scene twice: lags in frames on the fixed Δt the probe picks, and lags
    // in time at those τ with the Δt left adaptive. Two realisations of one forced
    // flow (the step sequences differ), so S_2 agrees within the batch-means errors.
    // The lags span more than one adaptive step (≈ 0.1 here): a bin narrower than
    // the step is served only when one step happens to match it, and the adaptive
    // Δt depends on the flow, so such pairs select flow states (docs/streaming.md).
    let common = [
        SCENE,
        "--set",
        "time.dynamical_times=4",
        "--stages",
        "structure",
        "--every",
        "100000",
        "--start",
        "8",
    ];
    let (code, fixed, err) = stream(&[&common[..], &["--lags", "4,8,16"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let dt = record(&fixed, "header")["dt_probe"]["fixed_dt"]
        .as_f64()
        .expect("the frame lags run on a probed Δt");
    let taus = format!("{},{},{}", 4.0 * dt, 8.0 * dt, 16.0 * dt);
    let (code, adaptive, err) = stream(&[&common[..], &["--lags-time", &taus]].concat());
    assert_eq!(code, Some(0), "{err}");
    let head = record(&adaptive, "header");
    assert!(head["dt_probe"].is_null(), "lags in time need no probe");
    assert_eq!(head["lags_time"]["tolerance"], 0.1);
    let (f, a) = (final_structure(&fixed), final_structure(&adaptive));
    for k in 0..3 {
        let (lf, la) = (&f["lags"][k], &a["lags"][k]);
        let tau = la["tau"].as_f64().unwrap();
        let target = la["tau_target"].as_f64().unwrap();
        assert!(
            (tau / target - 1.0).abs() < 0.1,
            "bin {k}: mean τ {tau} for {target}"
        );
        let (sf, sa) = (lf["S"][1].as_f64().unwrap(), la["S"][1].as_f64().unwrap());
        let (ef, ea) = (
            lf["S_se"][1].as_f64().unwrap(),
            la["S_se"][1].as_f64().unwrap(),
        );
        let z = (sf - sa).abs() / (ef * ef + ea * ea).sqrt();
        assert!(
            z < 3.0,
            "lag {k}: S_2 {sf} ± {ef} (fixed) vs {sa} ± {ea} (adaptive), {z:.1}σ"
        );
    }
}

#[test]
fn lags_in_tau_eta_and_bad_lag_options() {
    let base = [
        SCENE,
        "--set",
        "time.dynamical_times=0.1",
        "--stages",
        "structure",
    ];
    // τ_η = (ν/ε0)^½ = (1e-4/0.01)^½ = 0.1: tau_eta:1,2 are bins at 0.1 and 0.2.
    let (code, lines, err) = stream(&[&base[..], &["--lags-time", "tau_eta:1,2"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let taus = &record(&lines, "header")["lags_time"]["taus"];
    for (k, want) in [0.1, 0.2].into_iter().enumerate() {
        let got = taus[k].as_f64().unwrap();
        assert!((got / want - 1.0).abs() < 1e-12, "bin {k}: {got}");
    }
    for (args, words) in [
        (
            vec!["--lags-time", "0.1,-2"],
            vec!["--lags-time", "-2", "> 0"],
        ),
        (
            vec!["--lags-time", "log:1:0.5:4"],
            vec!["--lags-time", "MIN < MAX"],
        ),
        (
            vec!["--lags-time", "0.1", "--lag-tolerance", "1.5"],
            vec!["--lag-tolerance", "1.5", "0 < TOL < 1"],
        ),
    ] {
        let (code, _, err) = stream(&[&base[..], &args[..]].concat());
        assert_eq!(code, Some(2), "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: `{w}` missing in {err}");
        }
    }
}

#[test]
fn a_report_with_an_unservable_bin_holds_no_nan() {
    // Regression: `--lags-time` with a bin below the adaptive Δt printed `NaN ± NaN`
    // for every ζ_p in report.md (ζ's errors were null for all time bins once one
    // bin went unserved) and NaN rows for that bin.
    let base = common::Scratch::dir("lags-time-unservable");
    let out = base.join("run");
    let out_s = out.to_str().unwrap();
    let (code, _, err) = stream(&[
        SCENE,
        "--set",
        "time.dynamical_times=2",
        "--stages",
        "global,structure",
        "--lags-time",
        "0.001,0.2,0.4,0.8",
        "--out",
        out_s,
        "--quiet",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args(["report", out_s])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    let json = std::fs::read_to_string(out.join("report/report.json")).unwrap();
    let stats = std::fs::read_to_string(out.join("stats.jsonl")).unwrap();
    for (what, text) in [
        ("report.md", &md),
        ("report.json", &json),
        ("stats", &stats),
    ] {
        assert!(!text.contains("NaN"), "{what} holds NaN");
    }
    assert!(md.contains("below the smallest frame spacing"), "{md}");
    // The served bins' ζ_p carry errors: a row "| — (bin 0.2 ± 10%) | … | z ± e |".
    let row = md
        .lines()
        .find(|l| l.starts_with("| — (bin 0.200000"))
        .unwrap_or_else(|| panic!("no row for bin 0.2 in {md}"));
    let cells: Vec<&str> = row
        .split('|')
        .map(str::trim)
        .filter(|c| !c.is_empty())
        .collect();
    assert_eq!(cells.len(), 10, "{row}");
    assert!(cells[4..].iter().all(|c| c.contains(" ± ")), "{row}");
}

#[test]
fn the_default_path_streams_an_adaptive_scene_at_the_runs_own_steps() {
    // A stream that names no lags bins them in time: no probe, the adaptive Δt of
    // `sphturb run`, step for step; frame lags fix Δt and say at start what it costs.
    // 8 T_D, the shipped scenes' length: the probe's quarter reaches the developed flow.
    let base = [SCENE, "--set", "time.dynamical_times=8"];
    let (code, run, err) = common::sphturb_json(&[&["run"], &base[..]].concat());
    assert_eq!(code, Some(0), "{err}");
    let (code, lines, err) = stream(&[&base[..], &["--every", "100000"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let head = record(&lines, "header");
    assert!(head["dt_probe"].is_null(), "no probe on the default path");
    assert!(head["lags_time"]["rule"]
        .as_str()
        .unwrap()
        .starts_with("no lags named"));
    let steps = |l: &[serde_json::Value]| record(l, "summary")["steps"].as_u64().unwrap();
    assert_eq!(steps(&lines), steps(&run));
    let s = final_structure(&lines);
    let spacing = s["bins_from_spacing"].as_f64().expect("bins set");
    let want = [4.0, 8.0, 16.0, 32.0, 64.0, 128.0];
    for (k, m) in want.iter().enumerate() {
        let lag = &s["lags"][k];
        let t = lag["tau_target"].as_f64().unwrap();
        assert!((t / (m * spacing) - 1.0).abs() < 1e-12, "bin {k}: {t}");
        // Served wherever the frames span the bin, otherwise null with the reason.
        let span = record(&lines, "summary")["t"].as_f64().unwrap();
        if 0.9 * t < 0.9 * span {
            assert!(lag["frame_pairs"].as_u64().unwrap() > 0, "bin {k} unserved");
        } else if lag["frame_pairs"] == 0 {
            assert!(lag["note"].as_str().unwrap().contains("span"), "{lag}");
        }
    }
    assert!(!err.contains("Δt fixed"), "{err}");
    // Frame lags: a probed fixed Δt, its cost said on stderr and in the header.
    let (code, fixed, err) = stream(&[&base[..], &["--lags", "1,2", "--every", "100000"]].concat());
    assert_eq!(code, Some(0), "{err}");
    let p = &record(&fixed, "header")["dt_probe"];
    let ratio = p["steps_ratio"].as_f64().unwrap();
    assert!(
        ratio >= 2.0,
        "half the smallest adaptive Δt: ≥ 2× the steps, got {ratio}"
    );
    assert!(err.contains("× the steps of the adaptive run"), "{err}");
    assert!(err.contains("Δt fixed at"), "{err}");
    // The estimate is the run's own ratio to within the probe's window (the Δt of its
    // second half against the whole run's mean).
    let measured = steps(&fixed) as f64 / steps(&run) as f64;
    assert!(
        (ratio / measured - 1.0).abs() < 0.35,
        "estimate {ratio} vs {measured}"
    );
}
