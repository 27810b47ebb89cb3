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

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("sphturb-ensemble-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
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

#[test]
fn ensemble_refusals_name_the_option() {
    let root = tmp("refuse");
    let sc = scene(&root);
    let (code, _, err) = common::sphturb_json(&["stream", &sc, "--ensemble", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("`--ensemble`: 0"), "{err}");
    let out = root.join("dir").display().to_string();
    let (code, _, err) = common::sphturb_json(&["stream", &sc, "--ensemble", "2", "--out", &out]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("run directory"), "{err}");
    let (code, _, err) = common::sphturb_json(&["merge", &out]);
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.is_empty());
    let _ = std::fs::remove_dir_all(&root);
}
