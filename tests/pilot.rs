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
