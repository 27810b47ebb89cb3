//! `stream --ensemble K` and `sphturb merge`: a K = 2 ensemble's statistics equal
//! the merge of two single runs with the members' seeds, exactly; and the
//! refusals, each naming what is wrong.

mod common;

use serde_json::Value;
use std::path::Path;

const STAGES: &str = "global,structure,structure-unforced,acceleration,density,spectrum";

fn scene(dir: &Path) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("scene.toml");
    std::fs::write(&p, common::forced_fixed_dt(8, 90, 7)).unwrap();
    p.display().to_string()
}

fn finals(lines: &[Value]) -> Vec<(String, Value)> {
    common::final_reports(lines)
}

fn tmp(name: &str) -> common::Scratch {
    common::Scratch::unmade(&format!("ensemble-{name}"))
}

#[test]
fn a_two_member_ensemble_equals_the_merge_of_the_two_single_runs() {
    let root = tmp("exact");
    let sc = scene(&root);
    let common_args = [
        "--stages",
        STAGES,
        "--lags",
        "1,2,4",
        "--every",
        "30",
        "--batch",
        "5",
        "--spectrum-every",
        "10",
        "--threads",
        "2",
    ];
    let mut args = vec!["stream", sc.as_str(), "--ensemble", "2"];
    args.extend(common_args);
    let (code, ens, err) = common::sphturb_json(&args);
    assert_eq!(code, Some(0), "{err}");
    let head = &ens[0];
    let seeds: Vec<u64> = head["ensemble"]["seeds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap())
        .collect();
    assert_eq!(seeds.len(), 2);
    assert_eq!(seeds[0], 7, "member 0 keeps the scene's seed");
    assert_ne!(seeds[1], 7);
    // Intermediate reports are merged too, with the member count.
    assert!(ens
        .iter()
        .any(|l| l["record"] == "stats" && l["final"] == false && l["members"] == 2));
    let summary = ens.last().unwrap();
    assert_eq!(summary["status"], "completed");
    assert_eq!(summary["members"], 2);

    // The two members as single runs with run directories, then merged offline.
    let mut dirs = Vec::new();
    for (r, seed) in seeds.iter().enumerate() {
        let d = root.join(format!("member{r}"));
        let set = format!("seed={seed}");
        let ds = d.display().to_string();
        let mut a = vec![
            "stream",
            sc.as_str(),
            "--set",
            set.as_str(),
            "--out",
            ds.as_str(),
            "--quiet",
        ];
        a.extend(common_args);
        // One thread for one member: the results do not depend on it.
        if r == 1 {
            *a.last_mut().unwrap() = "1";
        }
        let (code, _, err) = common::sphturb_json(&a);
        assert_eq!(code, Some(0), "{err}");
        dirs.push(ds);
    }
    let (code, merged, err) = common::sphturb_json(&["merge", &dirs[0], &dirs[1]]);
    assert_eq!(code, Some(0), "{err}");
    let (a, b) = (finals(&ens), finals(&merged));
    assert_eq!(a.len(), 6);
    assert_eq!(a, b, "ensemble and offline merge differ");
    assert!(merged.iter().all(|l| l["members"] == 2));
    // Two members: twice the frames of one.
    let global = &a.iter().find(|(n, _)| n == "global").unwrap().1;
    assert_eq!(global["members"], 2);
    assert_eq!(global["frames"], 180);

    member_scatter_is_each_members_own_report(&a, &dirs);

    // The same seed twice is not an ensemble.
    let (code, _, err) = common::sphturb_json(&["merge", &dirs[0], &dirs[0]]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("already in the ensemble"), "{err}");
    // Another scene is not a member.
    let other = root.join("other");
    let os = other.display().to_string();
    let mut a = vec![
        "stream",
        sc.as_str(),
        "--set",
        "viscosity.nu=2e-3",
        "--set",
        "seed=99",
        "--out",
        os.as_str(),
        "--quiet",
    ];
    a.extend(common_args);
    assert_eq!(common::sphturb_json(&a).0, Some(0));
    let (code, _, err) = common::sphturb_json(&["merge", &dirs[0], &os]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("differ in more than the seed"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

/// Each run directory's final stage reports.
fn own_finals(dirs: &[String]) -> Vec<Vec<(String, Value)>> {
    dirs.iter()
        .map(|d| {
            let lines: Vec<Value> = common::dir_stats(Path::new(d))
                .iter()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            finals(&lines)
        })
        .collect()
}

/// The value at `ptr` in each run's final report of `stage`.
fn own_values(own: &[Vec<(String, Value)>], stage: &str, ptr: &str) -> Vec<Option<f64>> {
    own.iter()
        .map(|o| {
            let r = &o.iter().find(|(n, _)| n == stage).unwrap().1;
            r.pointer(ptr).and_then(Value::as_f64)
        })
        .collect()
}

/// The members' values a `member_scatter` measure lists.
fn listed_values(m: &Value) -> Vec<Option<f64>> {
    m["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(Value::as_f64)
        .collect()
}

/// The ensemble's `member_scatter` blocks against the members' own single runs: each
/// value is the member's final report at the pointer, and the mean, sd and se are
/// their definitions (member_scatter.rs).
fn member_scatter_is_each_members_own_report(ens: &[(String, Value)], dirs: &[String]) {
    let own = own_finals(dirs);
    let mut checked = 0;
    for (stage, rep) in ens {
        let Some(block) = rep.get("member_scatter") else {
            continue;
        };
        assert_eq!(block["members"], 2);
        for (name, m) in block["measures"].as_object().unwrap() {
            let ptr = m["pointer"].as_str().unwrap();
            let (want, got) = (own_values(&own, stage, ptr), listed_values(m));
            assert_eq!(got, want, "{stage} {name}: the members' own values");
            assert_eq!(
                m["merged"].as_f64(),
                rep.pointer(ptr).and_then(Value::as_f64)
            );
            if let [Some(x), Some(y)] = want[..] {
                let mean = (x + y) / 2.0;
                // Two values: sd = |x − y|/√2, se = sd/√2 = |x − y|/2.
                let sd = (x - y).abs() / 2f64.sqrt();
                let close = |a: &Value, b: f64| {
                    (a.as_f64().unwrap() - b).abs() <= 1e-12 * b.abs().max(1e-300)
                };
                assert!(
                    close(&m["mean"], mean),
                    "{stage} {name}: mean {} vs {mean}",
                    m["mean"]
                );
                assert!(
                    close(&m["sd"], sd),
                    "{stage} {name}: sd {} vs {sd}",
                    m["sd"]
                );
                assert!(close(&m["se"], (x - y).abs() / 2.0), "{stage} {name}: se");
                checked += 1;
            }
        }
    }
    // Headlines of global, acceleration, density and spectrum with values at both.
    assert!(checked >= 12, "only {checked} headline measures checked");
}

/// `merge --scatter`: runs whose Δt differs (as each run's Mach pilot makes it) are
/// refused as one pooled ensemble but compared side by side — each run's own final
/// headline values, their mean, min and max, no pooled value, each run's Δt listed —
/// and a run of another scene is refused there too.
#[test]
fn merge_scatter_compares_runs_of_other_dt_by_their_own_values() {
    let root = tmp("scatter");
    let sc = scene(&root);
    let run = |name: &str, sets: &[&str]| {
        let d = root.join(name).display().to_string();
        let mut a = vec!["stream", sc.as_str(), "--out", d.as_str(), "--quiet"];
        for s in sets {
            a.extend(["--set", s]);
        }
        a.extend([
            "--stages",
            "global,acceleration",
            "--lags",
            "1",
            "--every",
            "30",
            "--batch",
            "5",
        ]);
        let (code, _, err) = common::sphturb_json(&a);
        assert_eq!(code, Some(0), "{err}");
        d
    };
    let a = run("a", &["seed=11"]);
    let b = run("b", &["seed=12", "time.fixed_dt=0.004"]);
    let (code, _, err) = common::sphturb_json(&["merge", &a, &b]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--scatter"), "{err}");
    let (code, lines, err) = common::sphturb_json(&["merge", "--scatter", &a, &b]);
    assert_eq!(code, Some(0), "{err}");
    let own = own_finals(&[a.clone(), b.clone()]);
    assert_eq!(lines.len(), 2, "global and acceleration have headlines");
    for l in &lines {
        assert_eq!(l["mode"], "side-by-side");
        assert_eq!(l["seeds"], serde_json::json!([11, 12]));
        let stage = l["stage"].as_str().unwrap();
        let dts: Vec<f64> = l["report"]["calibration"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["fixed_dt"].as_f64().unwrap())
            .collect();
        assert_eq!(dts, [0.005, 0.004]);
        let measures = l["report"]["member_scatter"]["measures"]
            .as_object()
            .unwrap();
        let mut checked = 0;
        for (name, m) in measures {
            let ptr = m["pointer"].as_str().unwrap();
            let (want, got) = (own_values(&own, stage, ptr), listed_values(m));
            assert_eq!(got, want, "{stage} {name}: each run's own final value");
            assert_eq!(m["merged"], Value::Null, "{stage} {name}: nothing pooled");
            if let [Some(x), Some(y)] = want[..] {
                assert_eq!(m["min"].as_f64(), Some(x.min(y)));
                assert_eq!(m["max"].as_f64(), Some(x.max(y)));
                let mean = m["mean"].as_f64().unwrap();
                assert!((mean - (x + y) / 2.0).abs() <= 1e-12 * mean.abs().max(1e-300));
                checked += 1;
            }
        }
        assert!(
            checked >= 2,
            "{stage}: only {checked} measures with two values"
        );
    }
    let other = run("other", &["seed=13", "viscosity.nu=2e-3"]);
    let (code, _, err) = common::sphturb_json(&["merge", "--scatter", &a, &other]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not runs of one experiment"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn ensemble_refusals_name_the_option() {
    let root = tmp("refuse");
    let sc = scene(&root);
    let (code, _, err) = common::sphturb_json(&["stream", &sc, "--ensemble", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("`--ensemble`: 0"), "{err}");
    let out = root.join("dir").display().to_string();
    let (code, _, err) = common::sphturb_json(&[
        "stream",
        &sc,
        "--ensemble",
        "2",
        "--out",
        &out,
        "--snapshot-every",
        "10",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("`--snapshot-every`"), "{err}");
    let (code, _, err) = common::sphturb_json(&["merge", &out]);
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.is_empty());
    let _ = std::fs::remove_dir_all(&root);
}

fn ensemble_dir_cmd(scene: &str, out: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_sphturb"));
    c.args(["stream", scene, "--ensemble", "2", "--out"])
        .arg(out)
        .args([
            "--stages",
            "global,structure,acceleration,density,spectrum",
            "--lags",
            "1,2,4,8",
            "--every",
            "25",
            "--checkpoint-every",
            "40",
            "--quiet",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
    c
}

fn stats_lines(dir: &Path) -> (Vec<String>, Value) {
    let text = std::fs::read_to_string(dir.join("stats.jsonl")).unwrap();
    let stats = text
        .lines()
        .filter(|l| l.contains(r#""record":"stats""#))
        .map(String::from)
        .collect();
    let summary = text
        .lines()
        .rfind(|l| l.contains(r#""record":"summary""#))
        .map(|l| serde_json::from_str(l).unwrap())
        .unwrap_or(Value::Null);
    (stats, summary)
}

#[test]
fn an_ensemble_run_directory_holds_every_member_and_resumes_bit_for_bit() {
    let root = tmp("dir");
    std::fs::create_dir_all(&root).unwrap();
    let sc = root.join("scene.toml");
    std::fs::write(&sc, common::forced_fixed_dt(8, 300, 7)).unwrap();
    let sc = sc.display().to_string();
    // The uninterrupted reference.
    let reference = root.join("reference");
    let st = ensemble_dir_cmd(&sc, &reference).status().unwrap();
    assert!(st.success());
    let (stats, summary) = stats_lines(&reference);
    assert_eq!(summary["status"], "completed");
    assert_eq!(summary["members"], 2);
    // kill -9 after the first checkpoint, then resume.
    let out = root.join("run");
    let mut child = ensemble_dir_cmd(&sc, &out).spawn().unwrap();
    let t0 = std::time::Instant::now();
    while !out.join("checkpoint.bin").exists() {
        assert!(t0.elapsed().as_secs() < 60, "no checkpoint");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let (_, cut) = stats_lines(&out);
    assert!(
        cut.is_null(),
        "the run ended before it was killed: make it longer"
    );
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args(["resume", "--quiet", "--threads", "1"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (s, sum) = stats_lines(&out);
    assert_eq!(s.len(), stats.len(), "number of stats records");
    assert!(
        s == stats,
        "stats records differ from the uninterrupted ensemble's"
    );
    assert_eq!(sum["final_members"], summary["final_members"]);
    assert_eq!(sum["status"], "completed");
    let report = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(report.contains("Ensemble of 2 members"), "{report}");
    // The members' scatter of every headline in the final records, as report rows.
    for l in &s {
        let l: Value = serde_json::from_str(l).unwrap();
        if l["final"] != true {
            continue;
        }
        let stage = l["stage"].as_str().unwrap();
        let block = &l["report"]["member_scatter"];
        for name in block["measures"]
            .as_object()
            .into_iter()
            .flat_map(|m| m.keys())
        {
            let row = format!("| {stage} | `{name}` |");
            assert!(report.contains(&row), "no row {row} in\n{report}");
        }
    }
    assert!(report.contains("## Across the 2 members"), "{report}");
    // The finished directory merges as its two members.
    let ds = out.display().to_string();
    let (code, merged, err) = common::sphturb_json(&["merge", &ds]);
    assert_eq!(code, Some(0), "{err}");
    let last: Vec<(String, Value)> = s
        .iter()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|l| l["final"] == true)
        .map(|l| {
            (
                l["stage"].as_str().unwrap().to_string(),
                l["report"].clone(),
            )
        })
        .collect();
    assert_eq!(finals(&merged), last);
    assert_eq!(merged[0]["members"], 2);
    let _ = std::fs::remove_dir_all(&root);
}

/// A 8³ forced scene whose c_s is controlled to Ma = 1 over its first 0.6 T_D.
fn mach_scene(dir: &Path) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join("mach.toml");
    std::fs::write(&p, common::forced_mach_control(8, 120, 7)).unwrap();
    p.display().to_string()
}

/// c_s of a final diagnostics record, as v′/Ma.
fn cs_of(d: &Value) -> f64 {
    d["v_rms"].as_f64().unwrap() / d["mach"].as_f64().unwrap()
}

#[test]
fn ensemble_members_share_one_mach_control_and_an_ensemble_of_one_is_the_single_run() {
    let root = tmp("mach");
    let sc = mach_scene(&root);
    let base = [
        "--stages",
        "global,structure",
        "--lags",
        "1,2",
        "--every",
        "40",
        "--threads",
        "1",
    ];
    let run = |extra: &[&str]| {
        let mut a = vec!["stream", sc.as_str()];
        a.extend(extra);
        a.extend(base);
        let (code, lines, err) = common::sphturb_json(&a);
        assert_eq!(code, Some(0), "{err}");
        lines
    };
    let single = run(&[]);
    let one = run(&["--ensemble", "1"]);
    assert_eq!(
        finals(&single),
        finals(&one),
        "an ensemble of one is the single run"
    );
    let schedule = single[0]["mach_control"].clone();
    assert!(!schedule.is_null(), "the scene controls c_s");
    let two = run(&["--ensemble", "2"]);
    assert!(two[0]["ensemble"]["mach_control"]
        .as_str()
        .unwrap()
        .starts_with("shared"));
    let members = two.last().unwrap()["final_members"]
        .as_array()
        .unwrap()
        .clone();
    let (c0, c1) = (cs_of(&members[0]), cs_of(&members[1]));
    assert!((c0 / c1 - 1.0).abs() < 1e-12, "members' c_s {c0} and {c1}");
    // Member 1 alone would have frozen another c_s, and so would member 0.
    let seed1 = two[0]["ensemble"]["seeds"][1].as_u64().unwrap().to_string();
    let alone = run(&["--set", &format!("seed={seed1}")]);
    let (s0, s1) = (
        cs_of(&single.last().unwrap()["final"]),
        cs_of(&alone.last().unwrap()["final"]),
    );
    assert!(
        (s0 / s1 - 1.0).abs() > 1e-3,
        "the single runs' c_s {s0}, {s1} differ"
    );
    assert!(
        (c0 - s0).abs() > 1e-9 && (c0 - s1).abs() > 1e-9,
        "the shared c_s {c0} is neither run's own ({s0}, {s1})"
    );
    let _ = std::fs::remove_dir_all(&root);
}
