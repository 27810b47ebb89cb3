//! Target Mach number: the pilot run calibrates c_s = v′/Ma, so the run reaches the
//! target far more closely than with the dimensional v′ estimate.

mod common;
use sphturb::drivers::pilot::calibrate;
use sphturb::sph::diagnostics::Diagnostics;
use sphturb::sph::engine::Simulation;

fn reached(cfg: &sphturb::scene::Resolved) -> f64 {
    let mut sim = Simulation::new(cfg);
    common::run_until(&mut sim, cfg.t_end);
    Diagnostics::of(&sim).mach
}

#[test]
fn pilot_run_brings_the_reached_mach_number_to_the_target() {
    let toml = r#"
[particles]
n = 14
[eos]
target_mach = 5.0
[viscosity]
model = "espanol-revenga"
nu = 1e-4
[forcing]
model = "kida-orszag"
fr = 0.01
[time]
dynamical_times = 2.0
"#;
    let plain = common::resolved(toml, &[]);
    let with = common::resolved(toml, &["eos.pilot_dynamical_times=2.0"]);
    let piloted = calibrate(&with).unwrap();
    let p = piloted.pilot.as_ref().expect("pilot report");
    assert_eq!(p.n, 7);
    assert!((piloted.cs - p.v_rms_pilot / 5.0).abs() < 1e-15);
    let ma_plain = reached(&plain);
    let ma_pilot = reached(&piloted);
    eprintln!("target 5: reached {ma_plain:.2} with the estimate, {ma_pilot:.2} with the pilot");
    assert!(
        (ma_pilot / 5.0 - 1.0).abs() < 0.3,
        "pilot: reached Ma {ma_pilot}"
    );
    assert!(
        (ma_pilot - 5.0).abs() < (ma_plain - 5.0).abs(),
        "the pilot must help"
    );
    // A scene without the pilot option is left as it is.
    assert!(calibrate(&plain).unwrap().pilot.is_none());
}

/// The AV scene at 16³, fixed Δt 0.02, 8 T_D, the Mach control frozen at 3 T_D.
fn mach_scene(extra: &[&str]) -> sphturb::scene::Resolved {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/paper-32-ma10-av.toml"
    ))
    .unwrap();
    let mut sets = vec!["particles.n=16", "time.fixed_dt=0.02"];
    sets.extend_from_slice(extra);
    common::resolved(&text, &sets)
}

/// The time-weighted mean Ma = v′/c_s over the window after the Mach control's
/// freeze, to the end of the run.
fn window_mach(cfg: &sphturb::scene::Resolved) -> f64 {
    let mut sim = Simulation::new(cfg);
    let (mut sum, mut span) = (0.0, 0.0);
    while sim.t < cfg.t_end {
        sim.step().unwrap();
        if !sim.mach_control_active() {
            sum += Diagnostics::bulk(&sim).mach * sim.last_dt;
            span += sim.last_dt;
        }
    }
    sum / span
}

/// `eos.mach_pilot`: the window-mean Ma of one run misses its target by the window's
/// E_k swing (here +12%); the pilot at 8³ (`eos.pilot_n`; the default at 16³ is 16³
/// itself), with the same seed and Δt, sees the same swing, and the control aimed by
/// it brings the 16³ window within 5% of the target.
/// The report is what its definition says: the pilot scene's own window mean, and
/// the control target T²/Ma_p with c_s scaled alike (T_D and the control's times
/// unchanged).
#[test]
fn mach_pilot_brings_the_window_mean_mach_number_to_the_target() {
    use sphturb::drivers::pilot::mach_pilot;
    let plain = mach_scene(&[]);
    let with = mach_scene(&["eos.mach_pilot=true", "eos.pilot_n=8"]);
    let aimed = mach_pilot(&with, 0.0).unwrap();
    let r = aimed.mach_pilot.as_ref().expect("the Mach pilot's report");
    assert_eq!((r.n, r.target, r.fixed_dt), (8, 10.0, 0.02));
    // The pilot scene run on its own gives the report's window mean.
    let pilot_scene = mach_scene(&[
        "particles.n=8",
        "time.dynamical_times=",
        &format!("time.end={}", plain.t_end),
    ]);
    assert_eq!(window_mach(&pilot_scene), r.mach_window);
    assert_eq!(r.control_target, 100.0 / r.mach_window);
    let (mc0, mc1) = (plain.mach_control().unwrap(), aimed.mach_control().unwrap());
    assert_eq!(mc1.target, r.control_target);
    assert!((aimed.cs * r.control_target - plain.cs * 10.0).abs() < 1e-15);
    assert!((mc1.until - mc0.until).abs() < 1e-12 && (mc1.interval - mc0.interval).abs() < 1e-12);
    let (ma_plain, ma_aimed) = (window_mach(&plain), window_mach(&aimed));
    eprintln!(
        "window-mean Ma for 10: {ma_plain:.3} without the pilot, {ma_aimed:.3} with it (pilot {:.3})",
        r.mach_window
    );
    assert!(
        (ma_aimed / 10.0 - 1.0).abs() < 0.05,
        "with the pilot: {ma_aimed}"
    );
    assert!(
        (ma_aimed - 10.0).abs() < (ma_plain - 10.0).abs(),
        "the pilot must help"
    );
    // Without the option the scene is left as it is.
    assert!(mach_pilot(&plain, 0.0).unwrap().mach_pilot.is_none());
}

/// The window-mean Ma of a K-member ensemble of `cfg` as `stream --ensemble K` runs it:
/// the members' seeds in lock step, one Mach control fed their mean v′², and the
/// members' mean Ma time-weighted over the window after the freeze.
fn ensemble_window_mach(cfg: &sphturb::scene::Resolved, k: usize) -> f64 {
    let mut sims: Vec<Simulation> = sphturb::drivers::stream::member_scenes(cfg, k)
        .iter()
        .map(Simulation::new)
        .collect();
    sims.iter_mut().for_each(|s| s.shared_mach = true);
    let (mut sum, mut span) = (0.0, 0.0);
    while sims[0].t < cfg.t_end {
        let mut v2 = vec![];
        for s in sims.iter_mut() {
            s.step().unwrap();
            v2.extend(s.mach_v2());
        }
        if v2.len() == k {
            let mean = v2.iter().sum::<f64>() / k as f64;
            sims.iter_mut().for_each(|s| s.apply_shared_mach(mean));
        }
        if !sims[0].mach_control_active() {
            let ma: f64 = sims.iter().map(|s| Diagnostics::bulk(s).mach).sum();
            sum += ma / k as f64 * sims[0].last_dt;
            span += sims[0].last_dt;
        }
    }
    sum / span
}

/// An ensemble's Mach pilot (`stream --ensemble K` with `eos.mach_pilot`): K pilots
/// with the members' seeds and one shared control, as the ensemble runs; its window
/// mean is the pilot ensemble's (its definition above, to round-off), its control
/// target T²/Ma_p, and one member is the single run's pilot.
#[test]
fn an_ensembles_mach_pilot_aims_the_members_mean() {
    use sphturb::drivers::pilot::{mach_pilot, mach_pilot_ensemble};
    let k = 2;
    // Half the scene's 8 T_D: the window after the control's freeze at 3 T_D is 1 T_D,
    // enough for identities (the physics is the single pilot's test above).
    let short = "time.dynamical_times=4";
    let plain = mach_scene(&[short]);
    let with = mach_scene(&[short, "eos.mach_pilot=true", "eos.pilot_n=8"]);
    let aimed = mach_pilot_ensemble(&with, 0.0, k).unwrap();
    let r = aimed.mach_pilot.as_ref().expect("the Mach pilot's report");
    assert_eq!((r.n, r.members), (8, k));
    let pilot_scene = mach_scene(&[
        "particles.n=8",
        "time.dynamical_times=",
        &format!("time.end={}", plain.t_end),
    ]);
    let want = ensemble_window_mach(&pilot_scene, k);
    assert!(
        (r.mach_window - want).abs() < 1e-12 * want,
        "{} vs {want}",
        r.mach_window
    );
    // Not the first member's own window: the control and the mean are the members'.
    assert!((r.mach_window - window_mach(&pilot_scene)).abs() > 1e-6);
    assert_eq!(r.control_target, 100.0 / r.mach_window);
    assert!((aimed.cs * r.control_target - plain.cs * 10.0).abs() < 1e-15);
    let one = mach_pilot_ensemble(&with, 0.0, 1).unwrap();
    assert_eq!(one.mach_pilot.as_ref().unwrap().members, 1);
    assert_eq!(one.mach_pilot, mach_pilot(&with, 0.0).unwrap().mach_pilot);
}

/// What the Mach pilot needs is refused by name: the control it aims, a fixed Δt (at
/// run time), no second pilot, no initial-state file.
/// The Mach pilot's default resolution: n/2, but no coarser than 16³ (n itself below
/// 32³); `eos.pilot_n` overrides it. The c_s pilot keeps n/2 (at least 2κ + 1).
#[test]
fn mach_pilot_resolution_is_half_the_run_but_at_least_16() {
    for (n, want) in [(8, 8), (16, 16), (24, 16), (32, 16), (48, 24), (64, 32)] {
        let cfg = mach_scene(&["eos.mach_pilot=true", &format!("particles.n={n}")]);
        assert_eq!(cfg.mach_pilot_n(), want, "n = {n}");
        assert_eq!(cfg.pilot_n(), (n / 2).max(7), "n = {n}");
    }
    let set = mach_scene(&["eos.mach_pilot=true", "eos.pilot_n=12"]);
    assert_eq!(set.mach_pilot_n(), 12);
}

#[test]
fn mach_pilot_refuses_what_it_cannot_aim() {
    use sphturb::scene::Scene;
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/paper-32-ma10-av.toml"
    ))
    .unwrap();
    let refused = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Scene::from_toml(&text, "<test>", &sets)
            .and_then(|s| s.resolve())
            .expect_err("refused")
            .to_string()
    };
    let e = refused(&["eos.mach_pilot=true", "eos.mach_control_until="]);
    assert!(
        e.contains("eos.mach_pilot") && e.contains("mach_control_until"),
        "{e}"
    );
    let e = refused(&["eos.mach_pilot=true", "eos.pilot_dynamical_times=1"]);
    assert!(
        e.contains("eos.mach_pilot") && e.contains("pilot_dynamical_times"),
        "{e}"
    );
    let adaptive = mach_scene(&["eos.mach_pilot=true", "time.fixed_dt="]);
    let e = sphturb::drivers::pilot::mach_pilot(&adaptive, 0.0)
        .expect_err("refused")
        .to_string();
    assert!(e.contains("eos.mach_pilot needs a fixed Δt"), "{e}");
}

/// A run directory keeps the Mach pilot's result: `run.json` holds it and a resume
/// re-resolves the scene with it applied (the header's c_s, bit for bit) instead of
/// running the pilot again.
#[test]
fn a_run_directory_keeps_the_mach_pilot() {
    use sphturb::drivers::{longrun, rundir::RunDir};
    let dir = common::Scratch::unmade("machpilot");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-32-ma10-av.toml");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_sphturb"))
        .args(["stream", scene, "--out"])
        .arg(&dir)
        .args([
            "--stages",
            "global",
            "--lags",
            "1",
            "--quiet",
            "--threads",
            "1",
        ])
        .args(["--set", "particles.n=10", "--set", "time.fixed_dt=0.03"])
        .args([
            "--set",
            "time.dynamical_times=2",
            "--set",
            "eos.mach_control_until=1",
        ])
        .args(["--set", "eos.mach_pilot=true", "--set", "eos.pilot_n=8"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    let stats = std::fs::read_to_string(dir.join("stats.jsonl")).unwrap();
    let header: serde_json::Value = serde_json::from_str(stats.lines().next().unwrap()).unwrap();
    let saved = &header["mach_pilot"];
    assert_eq!(saved["n"], 8, "{header}");
    assert_eq!(&run["spec"]["mach_pilot"], saved, "{run}");
    let (cfg, spec, _) = longrun::resolve(&RunDir::open(&dir).unwrap()).unwrap();
    let p = cfg.mach_pilot.as_ref().expect("applied on resolve");
    assert_eq!(Some(p), spec.mach_pilot.as_ref());
    assert_eq!(serde_json::to_value(p).unwrap(), *saved);
    assert_eq!(cfg.cs, header["cs"].as_f64().unwrap());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The pilot's window is the stream's: from the freeze, or from `--start T` when later.
#[test]
fn mach_pilot_window_starts_at_the_statistics_start() {
    use sphturb::drivers::pilot::mach_pilot;
    let cfg = mach_scene(&[
        "particles.n=10",
        "time.fixed_dt=0.03",
        "time.dynamical_times=2",
        "eos.mach_control_until=1",
        "eos.mach_pilot=true",
        "eos.pilot_n=8",
    ]);
    let until = cfg.mach_control().unwrap().until;
    let from_freeze = mach_pilot(&cfg, 0.0).unwrap().mach_pilot.unwrap();
    let w = from_freeze.window;
    assert!(
        w[0] >= until - 0.03 && w[0] < until,
        "{w:?} against the freeze at {until}"
    );
    let later = 0.5 * (until + cfg.t_end);
    let from_start = mach_pilot(&cfg, later).unwrap().mach_pilot.unwrap();
    let w2 = from_start.window;
    assert!(
        w2[0] >= later && w2[0] < later + 0.03,
        "{w2:?} from {later}"
    );
    assert_eq!(w2[1], w[1]);
    assert_ne!(from_start.mach_window, from_freeze.mach_window);
}
