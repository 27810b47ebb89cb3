//! The La Porta form: normalisation, flatness over all a, and the maximum-likelihood
//! fit recovering known parameters from samples drawn from it.

use rand::{Rng, SeedableRng};
use sphturb::stats::laporta::{fit, LaPorta};

#[test]
fn gaussian_limit_and_normalisation() {
    // γ → 0: (1 + |x|^γ) → 2, P → Gaussian of variance σ²: flatness 3.
    let p = LaPorta {
        beta: 0.5,
        sigma: 0.8,
        gamma: 1e-9,
    };
    assert!((p.flatness() - 3.0).abs() < 1e-6, "{}", p.flatness());
    assert!((p.variance() - 0.64).abs() < 1e-6);
    // ∫P = 1 on a plain linear grid too.
    let q = LaPorta {
        beta: 0.54,
        sigma: 0.51,
        gamma: 1.59,
    };
    let c = q.ln_norm();
    let (mut s, da) = (0.0, 1e-3);
    for i in -2_000_000..=2_000_000 {
        s += q.pdf_with(c, i as f64 * da) * da;
    }
    // The part beyond |a| = 2000 is missing from the linear sum.
    assert!(s > 0.999 && s <= 1.0 + 1e-9, "∫P over |a| ≤ 2000 = {s}");
}

fn sample(p: &LaPorta, n: usize, seed: u64) -> Vec<f64> {
    // Rejection from a Cauchy proposal g(a) = 1/(π s (1 + (a/s)²)).
    let s = p.variance().sqrt();
    let g = |a: f64| 1.0 / (std::f64::consts::PI * s * (1.0 + (a / s).powi(2)));
    let c = p.ln_norm();
    let pdf = |a: f64| p.pdf_with(c, a);
    let mut m: f64 = 0.0;
    for i in 0..20_000 {
        let a = (i as f64 * 1e-3).exp() - 1.0;
        m = m.max(pdf(a) / g(a));
    }
    let m = m * 1.05;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let uni = |r: &mut rand_chacha::ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let a = s * (std::f64::consts::PI * (uni(&mut rng) - 0.5)).tan();
        if uni(&mut rng) * m * g(a) < pdf(a) {
            out.push(a);
        }
    }
    out
}

#[test]
fn fit_recovers_parameters_and_flatness_from_samples() {
    let truth = LaPorta {
        beta: 0.54,
        sigma: 0.51,
        gamma: 1.59,
    };
    let xs = sample(&truth, 400_000, 1);
    let width = 0.02;
    let (lo, nb) = (-400.0, 40_000usize);
    let mut counts = vec![0.0; nb];
    for &a in &xs {
        let b = ((a - lo) / width).floor();
        if b >= 0.0 && (b as usize) < nb {
            counts[b as usize] += 1.0;
        }
    }
    let (centres, counts): (Vec<f64>, Vec<f64>) = counts
        .iter()
        .enumerate()
        .filter(|(_, &c)| c > 0.0)
        .map(|(i, &c)| (lo + (i as f64 + 0.5) * width, c))
        .unzip();
    let f = fit(&centres, &counts, width).expect("fit");
    eprintln!(
        "fit {f:?} (truth {truth:?}); flatness fit {} true {}",
        f.flatness(),
        truth.flatness()
    );
    assert!((f.gamma - truth.gamma).abs() < 0.05, "γ {}", f.gamma);
    assert!((f.beta / truth.beta - 1.0).abs() < 0.15, "β {}", f.beta);
    assert!((f.sigma / truth.sigma - 1.0).abs() < 0.1, "σ {}", f.sigma);
    assert!(
        (f.flatness() / truth.flatness() - 1.0).abs() < 0.25,
        "flatness {} vs {}",
        f.flatness(),
        truth.flatness()
    );
}

#[test]
fn acceleration_stage_pdf_and_fit_on_la_porta_samples() {
    use sphturb::pipeline::Stage;
    use sphturb::stats::acceleration::AccelerationStats;
    let truth = LaPorta {
        beta: 0.54,
        sigma: 0.51,
        gamma: 1.59,
    };
    let xs = sample(&truth, 3 * 100_000, 2);
    let mut st = AccelerationStats::new(1);
    for k in 0..10 {
        st.consume(&three_components(
            k as u64,
            &xs[k * 30_000..(k + 1) * 30_000],
        ))
        .unwrap();
    }
    let r = st.report();
    // The stage normalises by the rms, so σ is in rms units; β and γ do not change.
    let g = r["laporta"]["gamma"].as_f64().unwrap();
    let b = r["laporta"]["beta"].as_f64().unwrap();
    assert!((g - truth.gamma).abs() < 0.08, "γ {g}");
    assert!((b / truth.beta - 1.0).abs() < 0.2, "β {b}");
    let s_rms = truth.sigma / truth.variance().sqrt();
    let s = r["laporta"]["sigma"].as_f64().unwrap();
    assert!((s / s_rms - 1.0).abs() < 0.1, "σ {s} vs {s_rms}");
    // The PDF integrates to 1 and has unit variance.
    let (norm, var) = pdf_norm_and_variance(&r);
    assert!((norm - 1.0).abs() < 1e-12, "∫pdf = {norm}");
    assert!((var - 1.0).abs() < 0.02, "variance of ã = {var}");
    assert_eq!(r["outside_range"], 0);
    // Two fit batches of 5 frames: the fitted flatness has a standard error.
    let fse = r["flatness_fit_se"].as_f64().expect("fit error");
    assert!(fse.is_finite() && fse > 0.0);
}

/// Regression: statistics started from rest (a first frame with accelerations
/// 10⁶ times smaller than later ones) once sent almost every later sample outside
/// the histogram, whose range was fixed by the first frame's rms; the range now
/// grows by exact pairwise merging, and the PDF keeps every sample.
#[test]
fn acceleration_pdf_keeps_every_sample_when_the_first_frame_is_at_rest() {
    use sphturb::pipeline::{Frame, Stage};
    use sphturb::stats::acceleration::AccelerationStats;
    let truth = LaPorta {
        beta: 0.54,
        sigma: 0.51,
        gamma: 1.59,
    };
    let xs = sample(&truth, 3 * 60_000, 5);
    let mut st = AccelerationStats::new(1);
    let tiny: Vec<f64> = xs[..1000].iter().map(|x| x * 1e-6).collect();
    st.consume(&Frame {
        a: [tiny.clone(), tiny.clone(), tiny],
        ..Default::default()
    })
    .unwrap();
    for k in 0..6 {
        st.consume(&three_components(
            k as u64 + 1,
            &xs[k * 30_000..(k + 1) * 30_000],
        ))
        .unwrap();
    }
    let r = st.report();
    assert_eq!(r["outside_range"], 0);
    let (_, var) = pdf_norm_and_variance(&r);
    // Unit variance of ã within the binning error (bins of 0.02 × 2^k first-frame rms).
    assert!((var - 1.0).abs() < 0.03, "variance of ã = {var}");
    let g = r["laporta"]["gamma"].as_f64().unwrap();
    assert!((g - truth.gamma).abs() < 0.1, "γ {g}");
}

/// ∫ PDF dã and ∫ ã² PDF dã of an acceleration report's pooled PDF.
fn pdf_norm_and_variance(r: &serde_json::Value) -> (f64, f64) {
    let col = |k: &str| -> Vec<f64> {
        r["pdf"][k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (a, p) = (col("a_over_rms"), col("density"));
    let w = r["pdf"]["bin_width"].as_f64().unwrap();
    let norm = p.iter().sum::<f64>() * w;
    let var = a.iter().zip(&p).map(|(a, p)| a * a * p * w).sum();
    (norm, var)
}

#[test]
fn share_of_the_fourth_moment_beyond_the_data() {
    // Nearly a unit Gaussian (β → 0: P ∝ exp(−a²/σ²), so σ = √2): nothing of ⟨a⁴⟩
    // beyond 12, everything beyond 0.
    let g = LaPorta {
        beta: 1e-6,
        sigma: std::f64::consts::SQRT_2,
        gamma: 0.5,
    };
    assert!(g.fourth_moment_beyond(12.0) < 1e-12);
    assert!((g.fourth_moment_beyond(1e-12) - 1.0).abs() < 1e-9);
    // The share of a unit Gaussian's ⟨a⁴⟩ beyond |a| = 2, by direct quadrature.
    let gauss_beyond = |c: f64| {
        let (mut inside, mut all) = (0.0, 0.0);
        let du = 1e-4;
        for i in 0..200_000 {
            let a = (i as f64 + 0.5) * du;
            let w = a.powi(4) * (-0.5 * a * a).exp();
            all += w;
            if a < c {
                inside += w;
            }
        }
        1.0 - inside / all
    };
    let beyond = g.fourth_moment_beyond(2.0);
    assert!(
        (beyond - gauss_beyond(2.0)).abs() < 0.02,
        "{beyond} vs {}",
        gauss_beyond(2.0)
    );
    // Heavier tails (γ → 2) put more of ⟨a⁴⟩ beyond the same cut.
    let heavy = LaPorta {
        beta: 0.5,
        sigma: 0.5,
        gamma: 1.8,
    };
    assert!(heavy.fourth_moment_beyond(10.0) > g.fourth_moment_beyond(10.0));
}

/// A frame whose three acceleration components are the thirds of `chunk`.
fn three_components(step: u64, chunk: &[f64]) -> sphturb::pipeline::Frame {
    let third = chunk.len() / 3;
    sphturb::pipeline::Frame {
        step,
        a: [
            chunk[..third].to_vec(),
            chunk[third..2 * third].to_vec(),
            chunk[2 * third..].to_vec(),
        ],
        ..Default::default()
    }
}
