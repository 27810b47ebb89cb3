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

/// A two-scale mixture binned as the stage pools it (in units of the sample rms):
/// a share `w` of N(0, s²) in N(0, 1) — a core with sparse wide tails, as a shocked
/// flow's few particles in shocks give.
fn binned_mixture(w: f64, s: f64, n: usize, seed: u64) -> (Vec<f64>, Vec<f64>, f64) {
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let xs: Vec<f64> = (0..n)
        .map(|i| {
            let z: f64 = StandardNormal.sample(&mut rng);
            if (i as f64 + 0.5) / n as f64 <= w {
                s * z
            } else {
                z
            }
        })
        .collect();
    let rms = (xs.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
    let width = 0.05;
    let mut bins = std::collections::BTreeMap::<i64, f64>::new();
    for x in xs {
        *bins.entry((x / rms / width).floor() as i64).or_default() += 1.0;
    }
    let (c, k) = bins
        .into_iter()
        .map(|(b, k)| ((b as f64 + 0.5) * width, k))
        .unzip();
    (c, k, width)
}

#[test]
fn a_fit_whose_fourth_moment_lies_beyond_its_samples_is_not_a_number() {
    // Regression: `reproduce` printed La Porta-fit flatnesses of 6.29e38 ± 1.97e40.
    // A core with sparse wide tails (1% of N(0, 30²) in N(0, 1), 20 000 samples):
    // the fit's γ runs to ≈ 1.9 and all of its ⟨a⁴⟩ lies beyond the largest sample.
    let (c, k, w) = binned_mixture(0.01, 30.0, 20_000, 5);
    let j = sphturb::stats::laporta::fit_judged(&c, &k, w).expect("a fit");
    assert!(j.fit.flatness() > 1e6, "the runaway: {}", j.fit.flatness());
    assert!(j.beyond_data > 0.99, "{}", j.beyond_data);
    let why = j.unconstrained.as_deref().expect("not constrained");
    assert!(why.contains("beyond the largest sample"), "{why}");
    assert!(j.flatness().is_none());
    // La Porta samples of the paper's shape are constrained, and recovered.
    let truth = LaPorta {
        beta: 0.54,
        sigma: 0.51,
        gamma: 1.59,
    };
    let xs = sample(&truth, 200_000, 3);
    let rms = (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt();
    let mut bins = std::collections::BTreeMap::<i64, f64>::new();
    for x in &xs {
        *bins.entry((x / rms / 0.05).floor() as i64).or_default() += 1.0;
    }
    let (c, k): (Vec<f64>, Vec<f64>) = bins
        .into_iter()
        .map(|(b, k)| ((b as f64 + 0.5) * 0.05, k))
        .unzip();
    let j = sphturb::stats::laporta::fit_judged(&c, &k, 0.05).unwrap();
    assert!(j.unconstrained.is_none(), "{:?}", j.unconstrained);
    let f = j.flatness().expect("a constrained flatness");
    assert!(
        (f / truth.flatness() - 1.0).abs() < 0.25,
        "{f} vs {}",
        truth.flatness()
    );
}

#[test]
fn the_stage_reports_an_unconstrained_fit_as_null_with_its_reason() {
    use rand_distr::{Distribution, StandardNormal};
    use sphturb::pipeline::Stage;
    use sphturb::stats::acceleration::AccelerationStats;
    // Ten frames of the heavy-tailed mixture: the stage's whole-run fit and every
    // batch fit run away; none is printed as a number.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut st = AccelerationStats::new(1);
    for step in 0..10u64 {
        let xs: Vec<f64> = (0..3 * 6000)
            .map(|i| {
                let z: f64 = StandardNormal.sample(&mut rng);
                if i % 100 == 0 {
                    30.0 * z
                } else {
                    z
                }
            })
            .collect();
        st.consume(&three_components(step, &xs)).unwrap();
    }
    let r = st.report();
    assert!(r["flatness_fit"].is_null(), "{}", r["flatness_fit"]);
    let note = r["flatness_fit_note"].as_str().expect("the reason");
    assert!(note.contains("beyond the largest sample"), "{note}");
    assert!(r["flatness_fit_se"].is_null());
    assert_eq!(r["flatness_fit_batches_unconstrained"], 2);
    assert!(r["flatness_fit_se_note"]
        .as_str()
        .unwrap()
        .contains("0 batch fits constrained (2 not)"));
    // The sample flatness of the same data stays a number: the mixture's own
    // ⟨a⁴⟩/⟨a²⟩² = 3(0.99 + 0.01·30⁴)/(0.99 + 0.01·30²)² ≈ 242.
    let f = r["flatness"].as_f64().unwrap();
    assert!((f / 242.0 - 1.0).abs() < 0.3, "{f}");
    assert!(!r.to_string().contains("NaN"));
}
