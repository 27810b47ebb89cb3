//! Validation against known answers: the decay of the 2D Taylor–Green vortex
//! (kinetic energy ∝ e^{−4νt}, an exact Navier–Stokes solution) and the speed of a
//! small acoustic wave (the EOS sound speed c_s).
#![allow(clippy::needless_range_loop)]

mod common;
use sphturb::sph::engine::Simulation;

/// Decay rate of the Taylor–Green mode's energy, 2 × the fitted decay rate of its
/// amplitude A(t) = Σ v·u_TG(x) / Σ |u_TG(x)|² over t ∈ [0.1, 2].
///
/// Settings: U = 0.1, c_s = 1 (Ma = 0.1), d = 1 so that p(ρ0) = 0: the paper's
/// d = −1 adds a background pressure 2c_s²/7 whose zeroth-order SPH error swamps
/// the viscous decay of a weak vortex (measured: a rate of 0.031 instead of 0.08).
fn tg_decay_rate(n: usize, nu: Option<f64>) -> f64 {
    let mut sets = vec!["init.amplitude=0.1".to_string(), "eos.d=1.0".to_string()];
    if let Some(nu) = nu {
        sets.push("viscosity.model=espanol-revenga".into());
        sets.push(format!("viscosity.nu={nu}"));
    }
    let sets: Vec<&str> = sets.iter().map(|s| s.as_str()).collect();
    let cfg = common::resolved(&common::base(n, 1.0, "taylor-green"), &sets);
    let mut sim = Simulation::new(&cfg);
    let amp = sphturb::analysis::study::taylor_green_amplitude;
    let (mut st, mut sy, mut stt, mut sty, mut k) = (0.0, 0.0, 0.0, 0.0, 0.0);
    while sim.t < 2.0 {
        sim.step().unwrap();
        if sim.t >= 0.1 {
            let y = amp(&sim).ln();
            st += sim.t;
            sy += y;
            stt += sim.t * sim.t;
            sty += sim.t * y;
            k += 1.0;
        }
    }
    -2.0 * (k * sty - st * sy) / (k * stt - st * st)
}

#[test]
fn taylor_green_decay_rate_matches_4nu_and_improves_with_resolution() {
    let nu = 0.02;
    let exact = 4.0 * nu;
    let mut errors = Vec::new();
    for n in [16, 24] {
        let total = tg_decay_rate(n, Some(nu));
        // The method's own decay of the inviscid vortex (numerical dissipation).
        let numerical = tg_decay_rate(n, None);
        let viscous = total - numerical;
        let err = (viscous - exact).abs() / exact;
        eprintln!(
            "Taylor–Green {n}³: total {total:.5}, inviscid {numerical:.5}, viscous part {viscous:.5}, exact {exact}, error {err:.4}"
        );
        assert!(
            (total - exact).abs() / exact < 0.10,
            "{n}³: total decay rate {total} vs {exact}"
        );
        assert!(err < 0.06, "{n}³: viscous decay rate {viscous} vs {exact}");
        assert!(
            numerical > 0.0 && numerical < 0.01,
            "{n}³: inviscid decay rate {numerical}"
        );
        errors.push(err);
    }
    assert!(
        errors[1] < errors[0],
        "error must shrink with resolution: {errors:?}"
    );
}

/// Effective sound speed from the first zero of the standing wave's amplitude.
fn acoustic_speed(n: usize, cs: f64) -> f64 {
    // d = 1: no background pressure (see the Taylor–Green test).
    let cfg = common::resolved(
        &common::base(n, cs, "acoustic"),
        &["init.amplitude=1e-3", "eos.d=1.0"],
    );
    let mut sim = Simulation::new(&cfg);
    // Amplitude of the sin x mode of v_x: a(t) = Σ v_x sin x / Σ sin² x = A c cos(c t).
    let amp = |sim: &Simulation| common::sin_mode_amplitude(sim, 0, 0);
    let mut prev = (sim.t, amp(&sim));
    loop {
        sim.step().unwrap();
        let cur = (sim.t, amp(&sim));
        if cur.1 <= 0.0 {
            // Linear interpolation of the zero crossing, at t = π/(2c).
            let tz = prev.0 + (cur.0 - prev.0) * prev.1 / (prev.1 - cur.1);
            return std::f64::consts::PI / (2.0 * tz);
        }
        prev = cur;
        assert!(sim.t < 10.0 / cs, "no zero crossing");
    }
}

#[test]
fn acoustic_wave_travels_at_the_eos_sound_speed() {
    let cs = 1.0;
    let c16 = acoustic_speed(16, cs);
    let c24 = acoustic_speed(24, cs);
    eprintln!("acoustic speed: 16³ {c16:.5}, 24³ {c24:.5}, c_s {cs}");
    assert!((c16 - cs).abs() / cs < 0.06, "16³: c = {c16}");
    assert!((c24 - cs).abs() / cs < 0.025, "24³: c = {c24}");
    assert!(
        (c24 - cs).abs() < (c16 - cs).abs(),
        "error must shrink with resolution"
    );
}
