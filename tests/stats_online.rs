//! Online statistics against known answers and against offline computations from
//! their definitions.
#![allow(clippy::needless_range_loop)]

mod common;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use sphturb::pipeline::{Frame, Mode, Pipeline, Stage};
use sphturb::sph::engine::Simulation;
use sphturb::stats::acceleration::AccelerationStats;
use sphturb::stats::density::DensityStats;
use sphturb::stats::moments::PowerSums;
use sphturb::stats::structure::StructureFunctions;

fn frame(step: u64, dt: f64, v: [Vec<f64>; 3]) -> Frame {
    Frame {
        step,
        t: step as f64 * dt,
        dt,
        cs: 1.0,
        rho0: 1.0,
        v,
        ..Frame::default()
    }
}

#[test]
fn brownian_velocities_give_s2_proportional_to_tau_and_zeta_p_half() {
    // Independent Brownian motions per particle and component: increments of
    // variance σ²τ, so S_2 = σ²τ, S_4 = 3σ⁴τ², ζ_p = p/2.
    let (n, steps, dt, sigma) = (2000, 400, 0.01f64, 0.7f64);
    let lags = vec![1, 2, 4, 8, 16];
    let mut sf = StructureFunctions::new(lags.clone(), None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let z = Normal::new(0.0, sigma * dt.sqrt()).unwrap();
    let mut v = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    for s in 0..steps {
        for c in 0..3 {
            for x in v[c].iter_mut() {
                *x += z.sample(&mut rng);
            }
        }
        sf.consume(&frame(s, dt, v.clone())).unwrap();
    }
    let rep = sf.report();
    for (i, &lag) in lags.iter().enumerate() {
        let tau = lag as f64 * dt;
        let s2 = sf.s(i, 2);
        let s4 = sf.s(i, 4);
        let expect = sigma * sigma * tau;
        assert!(
            (s2 / expect - 1.0).abs() < 0.03,
            "lag {lag}: S2 {s2} vs {expect}"
        );
        assert!(
            (s4 / (3.0 * expect * expect) - 1.0).abs() < 0.06,
            "lag {lag}: S4 {s4}"
        );
        let z4 = rep["zeta"][3]["zeta"][i].as_f64().unwrap();
        assert!((z4 - 2.0).abs() < 0.08, "lag {lag}: ζ4 = {z4}");
        let z6 = rep["zeta"][5]["zeta"][i].as_f64().unwrap();
        assert!((z6 - 3.0).abs() < 0.2, "lag {lag}: ζ6 = {z6}");
    }
}

#[test]
fn ornstein_uhlenbeck_gives_the_exact_s2() {
    // Stationary OU, variance σ², time T: S2(τ) = 2σ²(1 − e^{−τ/T}).
    let (n, steps, dt, sigma, tt) = (2000, 300, 0.05f64, 1.3f64, 0.5f64);
    let lags = vec![1, 3, 10, 30];
    let mut sf = StructureFunctions::new(lags.clone(), None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let g = Normal::new(0.0, 1.0).unwrap();
    let f = (-dt / tt).exp();
    let mut v = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    for c in 0..3 {
        for x in v[c].iter_mut() {
            *x = sigma * g.sample(&mut rng);
        }
    }
    for s in 0..steps {
        for c in 0..3 {
            for x in v[c].iter_mut() {
                *x = f * *x + sigma * (1.0 - f * f).sqrt() * g.sample(&mut rng);
            }
        }
        sf.consume(&frame(s, dt, v.clone())).unwrap();
    }
    for (i, &lag) in lags.iter().enumerate() {
        let tau = lag as f64 * dt;
        let expect = 2.0 * sigma * sigma * (1.0 - (-tau / tt).exp());
        let s2 = sf.s(i, 2);
        assert!(
            (s2 / expect - 1.0).abs() < 0.03,
            "lag {lag}: S2 {s2} vs {expect}"
        );
        let s4 = sf.s(i, 4);
        assert!(
            (s4 / (3.0 * s2 * s2) - 1.0).abs() < 0.06,
            "lag {lag}: S4/3S2² = {}",
            s4 / (3.0 * s2 * s2)
        );
    }
}

#[test]
fn gaussian_accelerations_have_flatness_3() {
    let (n, frames) = (5000, 40);
    let mut st = AccelerationStats::new(5);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let g = [
        Normal::new(0.0, 1.0).unwrap(),
        Normal::new(0.0, 3.0).unwrap(),
        Normal::new(0.0, 0.2).unwrap(),
    ];
    for s in 0..frames {
        let mut f = frame(s, 0.1, [vec![], vec![], vec![]]);
        f.a = [0, 1, 2].map(|c| (0..n).map(|_| g[c].sample(&mut rng)).collect());
        st.consume(&f).unwrap();
    }
    let r = st.report();
    let fl = r["flatness"].as_f64().unwrap();
    let se = r["flatness_se"].as_f64().unwrap();
    assert!((fl - 3.0).abs() < 4.0 * se + 0.01, "flatness {fl} ± {se}");
    assert!(se < 0.05, "standard error {se}");
}

#[test]
fn lognormal_densities_recover_sigma_and_the_per_volume_mean() {
    // Per-mass samples s ~ N(+σ²/2, σ²): per volume (weights 1/ρ) the mean is −σ²/2.
    let (n, frames, sigma) = (20000, 10, 0.4f64);
    let mut st = DensityStats::default();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let g: Normal<f64> = Normal::new(0.5 * sigma * sigma, sigma).unwrap();
    for s in 0..frames {
        let mut f = frame(s, 0.1, [vec![], vec![], vec![]]);
        f.rho = (0..n).map(|_| g.sample(&mut rng).exp()).collect();
        st.consume(&f).unwrap();
    }
    let m = st.ln_rho_per_mass();
    let vl = st.ln_rho_per_volume();
    let s2 = sigma * sigma;
    assert!(
        (m.variance() / s2 - 1.0).abs() < 0.02,
        "per-mass σ² {}",
        m.variance()
    );
    assert!(
        (vl.variance() / s2 - 1.0).abs() < 0.02,
        "per-volume σ² {}",
        vl.variance()
    );
    assert!(
        (m.mean() - s2 / 2.0).abs() < 0.01,
        "per-mass mean {}",
        m.mean()
    );
    assert!(
        (vl.mean() + s2 / 2.0).abs() < 0.01,
        "per-volume mean {}",
        vl.mean()
    );
    assert!(m.skewness().abs() < 0.05 && (m.kurtosis() - 3.0).abs() < 0.1);
    // The per-volume PDF of s integrates to 1 and has mean −σ²/2.
    let r = st.report();
    let w = r["pdf_per_volume"]["bin_width"].as_f64().unwrap();
    let xs: Vec<f64> = r["pdf_per_volume"]["s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let ps: Vec<f64> = r["pdf_per_volume"]["density"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let norm: f64 = ps.iter().sum::<f64>() * w;
    let mean: f64 = xs.iter().zip(&ps).map(|(x, p)| x * p * w).sum();
    assert!((norm - 1.0).abs() < 1e-12, "∫pdf = {norm}");
    assert!((mean + s2 / 2.0).abs() < 0.01, "pdf mean {mean}");
    assert!((r["lognormal"]["sigma"].as_f64().unwrap() - sigma).abs() < 0.01);
    // Batch-means errors exist (10 frames, batches of 2) and cover the variance.
    let mut st2 = DensityStats::with_batch(2);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for s in 0..frames {
        let mut f = frame(s, 0.1, [vec![], vec![], vec![]]);
        f.rho = (0..n).map(|_| g.sample(&mut rng).exp()).collect();
        st2.consume(&f).unwrap();
    }
    let r = st2.report();
    let se = r["ln_rho_se"]["per_mass"]["variance"].as_f64().unwrap();
    assert!(
        (st2.ln_rho_per_mass().variance() - s2).abs() < 5.0 * se,
        "σ² ± {se}"
    );
}

/// A small real run (12³, 200 steps), trajectories kept in the test only.
fn recorded_frames() -> Vec<Frame> {
    let cfg = common::resolved(&common::forced(12), &["time.fixed_dt=0.05"]);
    let mut sim = Simulation::new(&cfg);
    let needs = sphturb::pipeline::Needs {
        velocity: true,
        acceleration: true,
        forcing: true,
        density: true,
        position: false,
        globals: true,
    };
    (0..200)
        .map(|_| {
            sim.step().unwrap();
            Frame::from_sim(&sim, needs)
        })
        .collect()
}

#[test]
fn online_stages_equal_offline_definitions_on_a_real_run() {
    let frames = recorded_frames();
    let lags = vec![1, 5, 20];
    let mut sf = StructureFunctions::new(lags.clone(), None).unwrap();
    let mut acc = AccelerationStats::new(10);
    let mut den = DensityStats::default();
    for f in &frames {
        sf.consume(f).unwrap();
        acc.consume(f).unwrap();
        den.consume(f).unwrap();
    }
    let n = frames[0].v[0].len();
    // S_p offline: every particle, every time origin, every component.
    for (i, &lag) in lags.iter().enumerate() {
        for p in [1, 2, 4, 6] {
            let (mut sum, mut cnt) = (0.0, 0.0);
            for t in lag..frames.len() {
                for c in 0..3 {
                    for k in 0..n {
                        sum += (frames[t].v[c][k] - frames[t - lag].v[c][k])
                            .abs()
                            .powi(p as i32);
                        cnt += 1.0;
                    }
                }
            }
            let off = sum / cnt;
            let on = sf.s(i, p);
            assert!(
                (on - off).abs() <= 1e-10 * off.abs(),
                "S_{p}({lag}): online {on}, offline {off}"
            );
        }
    }
    // Flatness offline: (1/3) Σ_c ⟨a_c⁴⟩/⟨a_c²⟩² over all frames and particles.
    let mut fl = 0.0;
    for c in 0..3 {
        let (mut m2, mut m4, mut k) = (0.0, 0.0, 0.0);
        for f in &frames {
            for &a in &f.a[c] {
                m2 += a * a;
                m4 += a.powi(4);
                k += 1.0;
            }
        }
        fl += (m4 / k) / (m2 / k).powi(2) / 3.0;
    }
    assert!(
        (acc.flatness() - fl).abs() < 1e-9 * fl,
        "flatness online {} offline {fl}",
        acc.flatness()
    );
    // ln ρ skewness per mass offline.
    let s: Vec<f64> = frames
        .iter()
        .flat_map(|f| f.rho.iter().map(|r| r.ln()))
        .collect();
    let mean = s.iter().sum::<f64>() / s.len() as f64;
    let c2 = s.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / s.len() as f64;
    let c3 = s.iter().map(|x| (x - mean).powi(3)).sum::<f64>() / s.len() as f64;
    let sk = c3 / c2.powf(1.5);
    let on = den.ln_rho_per_mass().skewness();
    assert!(
        (on - sk).abs() < 1e-8 * sk.abs().max(1e-3),
        "skewness online {on} offline {sk}"
    );
}

#[test]
fn threaded_and_inline_pipelines_give_identical_reports() {
    let frames = recorded_frames();
    let make = || -> Vec<Box<dyn Stage>> {
        vec![
            Box::new(StructureFunctions::new(vec![1, 4, 16], None).unwrap()),
            Box::new(AccelerationStats::new(10)),
            Box::new(DensityStats::default()),
        ]
    };
    let mut a = Pipeline::new(make(), Mode::Inline);
    let mut b = Pipeline::new(make(), Mode::Threaded { capacity: 2 });
    for f in &frames {
        a.push(f.clone()).unwrap();
        b.push(f.clone()).unwrap();
    }
    let ra = a.finish().unwrap();
    let rb = b.finish().unwrap();
    assert_eq!(ra.len(), 3);
    for ((na, va), (nb, vb)) in ra.iter().zip(&rb) {
        assert_eq!(na, nb);
        assert_eq!(va, vb, "stage {na} differs between inline and threaded");
    }
}

#[test]
fn structure_functions_refuse_a_varying_time_step() {
    let mut sf = StructureFunctions::new(vec![1], None).unwrap();
    let v = [vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]];
    sf.consume(&frame(0, 0.1, v.clone())).unwrap();
    let mut f = frame(1, 0.1, v);
    f.dt = 0.2;
    let e = sf.consume(&f).unwrap_err();
    assert!(e.contains("fixed_dt"), "{e}");
}

proptest! {
    #[test]
    fn power_sums_merge_is_associative(xs in proptest::collection::vec(-50.0f64..50.0, 3..60), cut1 in 0usize..60, cut2 in 0usize..60) {
        let n = xs.len();
        let (c1, c2) = (cut1.min(n), cut2.min(n));
        let (lo, hi) = (c1.min(c2), c1.max(c2));
        let acc = |s: &[f64]| { let mut p = PowerSums::default(); for &x in s { p.add(x, 1.0); } p };
        let (a, b, c) = (acc(&xs[..lo]), acc(&xs[lo..hi]), acc(&xs[hi..]));
        let mut left = a; left.merge(&b); left.merge(&c);
        let mut bc = b; bc.merge(&c);
        let mut right = a; right.merge(&bc);
        let whole = acc(&xs);
        for (u, v) in [(left, whole), (right, whole)] {
            prop_assert!((u.mean() - v.mean()).abs() < 1e-9 * (1.0 + v.mean().abs()));
            prop_assert!((u.variance() - v.variance()).abs() < 1e-7 * (1.0 + v.variance()));
            prop_assert!((u.raw(4) - v.raw(4)).abs() < 1e-7 * (1.0 + v.raw(4)));
        }
    }
}

#[test]
fn global_stage_averages_equal_offline_means_and_measure_the_injection() {
    use sphturb::stats::global::GlobalStats;
    let frames = recorded_frames();
    let mut g = GlobalStats::new(std::f64::consts::TAU, Some(1e-3), Some(0.01), 10, 20);
    for f in &frames {
        g.consume(f).unwrap();
    }
    let r = g.report();
    let ek: f64 = frames
        .iter()
        .map(|f| f.globals.as_ref().unwrap().e_kin)
        .sum::<f64>()
        / frames.len() as f64;
    let on = r["e_kin"]["mean"].as_f64().unwrap();
    assert!(
        (on - ek).abs() < 1e-12 * ek,
        "E_k mean online {on} offline {ek}"
    );
    // The injection rate measured from the forcing's work is F_C + F_R on average;
    // over 120 frames from rest its sampling error is large, so only the order is tested.
    let inj = r["eps_injected"]["mean"].as_f64().unwrap();
    assert!(inj > 0.002 && inj < 0.05, "measured injection rate {inj}");
    assert!(r["re_lambda"].as_f64().is_some() && r["t_dyn"].as_f64().is_some());
    // The energy balance between the first and the last frame, from the cumulative
    // budget the frames carry, and the E_k drift from an offline least-squares fit.
    let d0 = frames[0].globals.as_ref().unwrap();
    let d1 = frames.last().unwrap().globals.as_ref().unwrap();
    let b = &r["energy_balance"];
    let inj = d1.injected - d0.injected;
    assert_eq!(b["injected"].as_f64().unwrap(), inj);
    let de = d1.e_total - d0.e_total;
    let visc = d1.viscous_dissipated - d0.viscous_dissipated;
    assert_eq!(b["numerical"].as_f64().unwrap(), inj - visc - 0.0 - de);
    assert_eq!(b["dissipated_over_injected"].as_f64().unwrap(), visc / inj);
    let (t, e): (Vec<f64>, Vec<f64>) = frames
        .iter()
        .map(|f| (f.t, f.globals.as_ref().unwrap().e_kin))
        .unzip();
    let nf = t.len() as f64;
    let (mt, me) = (t.iter().sum::<f64>() / nf, e.iter().sum::<f64>() / nf);
    let slope = t
        .iter()
        .zip(&e)
        .map(|(a, b)| (a - mt) * (b - me))
        .sum::<f64>()
        / t.iter().map(|a| (a - mt).powi(2)).sum::<f64>();
    let drift = slope * (t[t.len() - 1] - t[0]) / me;
    let on = r["e_kin_drift"].as_f64().unwrap();
    assert!(
        (on - drift).abs() < 1e-9 * drift.abs(),
        "drift {on} vs {drift}"
    );
    // From rest the flow spins up: E_k grows over the window.
    assert!(drift > 0.1, "{drift}");
}

/// `e_kin_drift_last_4_t_dyn` against its definition, computed here from the frames:
/// the least-squares slope of the E_k batch means (10 frames each) over the batches
/// within 4 T_D = 4 L/(2⟨v′⟩) of the last, times their span (plus one batch) over
/// their mean. E_k is flat to t = 10 and rises linearly after it, so the last 4 T_D
/// see only the ramp: D = rate × span / ⟨E_k⟩ there, and not the whole window's drift.
#[test]
fn global_stage_drift_over_the_last_4_dynamical_times_follows_its_definition() {
    use sphturb::stats::global::GlobalStats;
    let mut frames = recorded_frames();
    for (k, f) in frames.iter_mut().enumerate() {
        f.t = 0.25 * k as f64;
        let d = f.globals.as_mut().unwrap();
        d.e_kin = 1.0 + 0.02 * (f.t - 10.0).max(0.0);
        d.v_rms = 1.0;
    }
    let l = std::f64::consts::TAU;
    let mut g = GlobalStats::new(l, Some(1e-3), Some(0.01), 10, 20);
    for f in &frames {
        g.consume(f).unwrap();
    }
    let r = g.report();
    let span = 4.0 * l / 2.0;
    let batch = |x: &dyn Fn(&Frame) -> f64| -> Vec<f64> {
        frames
            .chunks_exact(10)
            .map(|c| c.iter().map(x).sum::<f64>() / 10.0)
            .collect()
    };
    let (tb, eb) = (
        batch(&|f| f.t),
        batch(&|f| f.globals.as_ref().unwrap().e_kin),
    );
    let last = tb[tb.len() - 1];
    let (t, e): (Vec<f64>, Vec<f64>) = tb
        .iter()
        .zip(&eb)
        .filter(|(t, _)| **t > last - span)
        .map(|(t, e)| (*t, *e))
        .unzip();
    assert!(
        t[0] > 10.0,
        "the stretch starts at {} (after the kink)",
        t[0]
    );
    let m = e.iter().sum::<f64>() / e.len() as f64;
    let expected = 0.02 * (t[t.len() - 1] - t[0] + 2.5) / m;
    let tail = &r["e_kin_drift_last_4_t_dyn"];
    assert_eq!(tail["batches"].as_u64().unwrap() as usize, t.len());
    assert_eq!(tail["t_from"].as_f64().unwrap(), t[0]);
    let on = tail["drift"].as_f64().unwrap();
    assert!((on - expected).abs() < 1e-12, "{on} vs {expected}");
    let whole = r["e_kin_drift"].as_f64().unwrap();
    assert!(
        (whole - on).abs() > 0.05,
        "whole window {whole}, last 4 T_D {on}"
    );
    // A window shorter than 4 T_D has no such drift.
    let mut short = GlobalStats::new(l, Some(1e-3), Some(0.01), 10, 20);
    for f in &frames[..40] {
        short.consume(f).unwrap();
    }
    assert!(short.report()["e_kin_drift_last_4_t_dyn"].is_null());
}

/// The window's close-pair ratio is the mean of the frames that carry one (the
/// noise-sampled frames), and a frame without close pairs adds nothing to it.
#[test]
fn global_stage_close_pair_ratio_is_the_mean_over_the_frames_that_carry_it() {
    use sphturb::stats::global::GlobalStats;
    let mut frames = recorded_frames();
    let mut carried = Vec::new();
    for (k, f) in frames.iter_mut().enumerate() {
        let d = f.globals.as_mut().unwrap();
        d.close_pair_ratio = (k % 3 == 0).then_some(0.004 + 1e-4 * (k % 7) as f64);
        if let Some(x) = d.close_pair_ratio {
            carried.push(x);
        }
    }
    assert!(carried.len() >= 8 && carried.len() < frames.len());
    let mut g = GlobalStats::new(std::f64::consts::TAU, Some(1e-3), Some(0.01), 8, 20);
    for f in &frames {
        g.consume(f).unwrap();
    }
    let expected = carried.iter().sum::<f64>() / carried.len() as f64;
    let got = g.report()["close_pair_ratio"]["mean"].as_f64().unwrap();
    assert!((got - expected).abs() < 1e-15, "{got} vs {expected}");
    // No frame with close pairs: no mean, not a zero.
    let mut none = GlobalStats::new(std::f64::consts::TAU, Some(1e-3), Some(0.01), 8, 20);
    for f in frames.iter_mut() {
        f.globals.as_mut().unwrap().close_pair_ratio = None;
        none.consume(f).unwrap();
    }
    assert!(none.report()["close_pair_ratio"]["mean"].is_null());
}

#[test]
fn unforced_structure_functions_remove_the_forcing_random_walk() {
    // v driven only by the force (v += F Δt): v − ∫F dt is constant, so S_p = 0,
    // while S_p of v itself is the random walk's.
    let (n, steps, dt) = (500, 50, 0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let g = Normal::new(0.0, 1.0).unwrap();
    let mut plain = StructureFunctions::new(vec![1, 4], None).unwrap();
    let mut unforced = StructureFunctions::unforced(vec![1, 4], None).unwrap();
    let mut v = [vec![0.3; n], vec![0.0; n], vec![-0.2; n]];
    for s in 0..steps {
        let force: [Vec<f64>; 3] = [0, 1, 2].map(|_| (0..n).map(|_| g.sample(&mut rng)).collect());
        for c in 0..3 {
            for i in 0..n {
                v[c][i] += force[c][i] * dt;
            }
        }
        let mut f = frame(s, dt, v.clone());
        f.force = force;
        plain.consume(&f).unwrap();
        unforced.consume(&f).unwrap();
    }
    assert!(plain.s(0, 2) > 0.005, "S2 of v = {}", plain.s(0, 2));
    assert!(
        unforced.s(0, 2) < 1e-28 && unforced.s(1, 2) < 1e-28,
        "S2 of v − ∫F dt = {}",
        unforced.s(1, 2)
    );
    assert_eq!(unforced.name(), "structure-unforced");
}

#[test]
fn layered_history_serves_long_lags_from_fewer_origins_exactly() {
    // Depth 4: lags 1–4 exact from every origin; lag 6 → level 1 (stride 2, origins at
    // even frames), lag 13 → level 2 (rounded to 12, origins at multiples of 4), lag 30 →
    // level 3 (rounded to 32, origins at multiples of 8).
    let (n, steps, dt) = (40, 120, 0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let g = Normal::new(0.0, 1.0).unwrap();
    let mut sf = StructureFunctions::with_depth(vec![1, 3, 6, 13, 30], None, 4).unwrap();
    let mut frames = Vec::new();
    let mut v = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    for s in 0..steps {
        for c in 0..3 {
            for x in v[c].iter_mut() {
                *x += g.sample(&mut rng);
            }
        }
        let f = frame(s, dt, v.clone());
        sf.consume(&f).unwrap();
        frames.push(f);
    }
    assert_eq!(sf.lags(), &[1, 3, 6, 12, 32]);
    let rep = sf.report();
    for (i, (&lag, stride)) in sf.lags().iter().zip([1usize, 1, 2, 4, 8]).enumerate() {
        assert_eq!(rep["lags"][i]["origin_every_frames"], stride);
        let (mut sum, mut cnt) = (0.0, 0.0);
        for t in (lag..frames.len()).filter(|t| t % stride == 0) {
            for c in 0..3 {
                for k in 0..n {
                    sum += (frames[t].v[c][k] - frames[t - lag].v[c][k]).powi(2);
                    cnt += 1.0;
                }
            }
        }
        let off = sum / cnt;
        assert!(
            (sf.s(i, 2) - off).abs() < 1e-12 * off,
            "lag {lag}: {} vs {off}",
            sf.s(i, 2)
        );
    }
    // Four levels of five slots instead of 33 flat frames.
    assert_eq!(sf.history_bytes(n), 4 * 5 * 24 * n);
}

#[test]
fn automatic_history_depth_keeps_64_cubed_with_lags_to_1000_within_1_gib() {
    use sphturb::drivers::stream::{history_depth, parse_lags, HISTORY_BUDGET};
    let lags = parse_lags("log:1:1000:20").unwrap();
    let n = 64 * 64 * 64;
    let d = history_depth(&lags, n, None);
    let sf = StructureFunctions::with_depth(lags.clone(), None, d).unwrap();
    assert!(
        sf.history_bytes(n) <= HISTORY_BUDGET,
        "{} bytes",
        sf.history_bytes(n)
    );
    assert_eq!(d, 16);
    // Small runs keep the exact default depth; a given depth is used as given.
    assert_eq!(history_depth(&lags, 16 * 16 * 16, None), 64);
    assert_eq!(history_depth(&lags, n, Some(8)), 8);
}

/// `--start auto`: E_k steady within 5% between windows *and* dissipation within 20%
/// of the mean injection ε0 M over the window (forced runs); unforced runs need E_k
/// alone.
#[test]
fn stationarity_detector_needs_steady_energy_and_a_balanced_budget() {
    use sphturb::stats::stationarity::StationarityDetector;
    // 10-frame windows (one frame per unit time), E_k constant, injection 1 per unit time.
    let run = |rate: Option<f64>, diss_per_time: f64| {
        let mut d = StationarityDetector::new(10);
        (0..100).find_map(|k| {
            let t = k as f64;
            d.push(t, 0.5, rate, diss_per_time * t)
        })
    };
    // Balanced: the first window spans t = 0–9, the second 9–19 and fires (the first
    // has no predecessor).
    assert_eq!(run(Some(1.0), 0.95), Some(19.0));
    // Energy piling up (dissipation at half the injection), or dissipating more than
    // is injected: never.
    assert_eq!(run(Some(1.0), 0.5), None);
    assert_eq!(run(Some(1.0), 1.3), None);
    // Unforced: the budget test is skipped.
    assert_eq!(run(None, 0.0), Some(19.0));
    // Drifting E_k (10% per window), balanced budget: never.
    let mut d = StationarityDetector::new(10);
    let fired = (0..100).find_map(|k| {
        let t = k as f64;
        d.push(t, 1.0 + 0.01 * t, Some(1.0), t)
    });
    assert_eq!(fired, None);
}

/// The large-scale measures over the window: frames at every LARGE_SCALE_EVERY-th step
/// carry `residual_beyond_k3` of the engine state at that step, at every
/// LARGE_SCALE_K6_EVERY-th `residual_beyond_k6` too (and no others do), and the global
/// stage's means are the means of those samples.
#[test]
fn global_stage_averages_the_large_scale_residual_of_its_sampled_frames() {
    use sphturb::pipeline::{Needs, LARGE_SCALE_EVERY, LARGE_SCALE_K6_EVERY};
    use sphturb::sph::large_scale_fit::residual_share;
    use sphturb::stats::global::GlobalStats;
    // 13³ = 2197 particles: enough for the 925 functions of |k| ≤ 6 (N ≥ 2p).
    let steps = 2 * LARGE_SCALE_K6_EVERY + 3;
    let cfg = common::resolved(&common::forced_fixed_dt(13, steps, 3), &[]);
    let mut sim = Simulation::new(&cfg);
    let mut g = GlobalStats::new(cfg.l, cfg.nu, Some(0.06), 10, 20);
    let needs = Needs {
        globals: true,
        ..Needs::default()
    };
    let (mut k3, mut k6) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        sim.step().unwrap();
        let f = Frame::from_sim(&sim, needs);
        let d = f.globals.as_ref().unwrap();
        let (c3, c6) = (d.residual_beyond_k3, d.residual_beyond_k6);
        if sim.step.is_multiple_of(LARGE_SCALE_EVERY) {
            let r = residual_share(&sim.p.x, &sim.p.v, cfg.l, 3).unwrap();
            assert_eq!(c3, Some(r), "step {}", sim.step);
            assert!(r > 0.0 && r < 1.0, "a share: {r}");
            k3.push(r);
        } else {
            assert_eq!(c3, None, "step {}", sim.step);
        }
        if sim.step.is_multiple_of(LARGE_SCALE_K6_EVERY) {
            let r = residual_share(&sim.p.x, &sim.p.v, cfg.l, 6).unwrap();
            assert_eq!(c6, Some(r), "step {}", sim.step);
            // More modes explain more: the |k| ≤ 6 residual is below the |k| ≤ 3 one.
            assert!(r > 0.0 && r < c3.unwrap(), "{r} vs {c3:?}");
            k6.push(r);
        } else {
            assert_eq!(c6, None, "step {}", sim.step);
        }
        g.consume(&f).unwrap();
    }
    assert_eq!((k3.len(), k6.len()), (8, 2));
    let r = g.report();
    for (key, offline) in [("residual_beyond_k3", &k3), ("residual_beyond_k6", &k6)] {
        let mean = r[key]["mean"].as_f64().unwrap();
        let want = offline.iter().sum::<f64>() / offline.len() as f64;
        assert!(
            (mean - want).abs() < 1e-15,
            "{key}: online {mean} offline {want}"
        );
    }
}
