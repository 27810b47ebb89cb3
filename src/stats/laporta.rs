//! The stretched-exponential acceleration PDF of La Porta et al. (Nature 409, 1017,
//! 2001), used by the paper (Sec. IV C) to estimate the flatness:
//!
//! P(a) = C exp(−a² / ((1 + |aβ/σ|^γ) σ²)),  β > 0, σ > 0, 0 < γ < 2,
//!
//! with C from normalisation over all a. The tails decay like exp(−|a|^(2−γ)), so
//! γ ≥ 2 cannot be normalised and the fourth moment depends strongly on how far it is
//! integrated: every integral here runs over all a, on a logarithmic grid
//! a = e^u, u ∈ [−40, 700], in log space so that nothing overflows. The fit is by
//! maximum likelihood on binned counts (Nelder–Mead on ln β, ln σ, logit(γ/2)).

/// ln of the unnormalised density at |a| (a ≥ 0).
fn ln_shape(a: f64, beta: f64, sigma: f64, gamma: f64) -> f64 {
    if a == 0.0 {
        return 0.0;
    }
    let la = a.ln();
    let z = gamma * (la + beta.ln() - sigma.ln());
    let ln1p = if z > 40.0 { z } else { z.exp().ln_1p() };
    -(2.0 * la - ln1p - 2.0 * sigma.ln()).exp()
}

/// ∫_{−∞}^{∞} a^k P̃(a) da for even k, P̃ unnormalised (trapezoid in u = ln|a|).
fn moment(k: i32, beta: f64, sigma: f64, gamma: f64) -> f64 {
    moment_to(k, beta, sigma, gamma, f64::INFINITY)
}

/// ∫_{|a| < a_max} a^k P̃(a) da (the same grid, cut at ln a_max).
fn moment_to(k: i32, beta: f64, sigma: f64, gamma: f64, a_max: f64) -> f64 {
    let (u0, du) = (-40.0f64, 0.01f64);
    let u1 = a_max.ln().clamp(u0, 700.0);
    let m = ((u1 - u0) / du) as usize;
    let mut s = 0.0;
    for i in 0..=m {
        let u = u0 + i as f64 * du;
        let a = u.exp();
        let l = ln_shape(a, beta, sigma, gamma) + (k as f64 + 1.0) * u;
        let w = if i == 0 || i == m { 0.5 } else { 1.0 };
        if l > -745.0 {
            s += w * l.exp();
        } else if u > 0.0 && l < -800.0 {
            break;
        }
    }
    2.0 * s * du
}

/// Parameters of the La Porta form.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LaPorta {
    pub beta: f64,
    pub sigma: f64,
    pub gamma: f64,
}

impl LaPorta {
    /// ln C, the normalisation.
    pub fn ln_norm(&self) -> f64 {
        -moment(0, self.beta, self.sigma, self.gamma).ln()
    }

    /// The normalised density (computes the normalisation; see `pdf_with`).
    pub fn pdf(&self, a: f64) -> f64 {
        self.pdf_with(self.ln_norm(), a)
    }

    /// The density with a precomputed `ln_norm`.
    pub fn pdf_with(&self, ln_norm: f64, a: f64) -> f64 {
        (ln_norm + ln_shape(a.abs(), self.beta, self.sigma, self.gamma)).exp()
    }

    /// ⟨a⁴⟩/⟨a²⟩² of the fitted form, integrated over all a.
    pub fn flatness(&self) -> f64 {
        let m0 = moment(0, self.beta, self.sigma, self.gamma);
        let m2 = moment(2, self.beta, self.sigma, self.gamma) / m0;
        let m4 = moment(4, self.beta, self.sigma, self.gamma) / m0;
        m4 / (m2 * m2)
    }

    /// The share of the fitted form's ⟨a⁴⟩ that comes from |a| > `a_max` (e.g. the
    /// largest |a| observed): near 1, the fitted flatness is an extrapolation of the
    /// tails beyond the data rather than a property of them.
    pub fn fourth_moment_beyond(&self, a_max: f64) -> f64 {
        let all = moment(4, self.beta, self.sigma, self.gamma);
        let inside = moment_to(4, self.beta, self.sigma, self.gamma, a_max);
        ((all - inside) / all).clamp(0.0, 1.0)
    }

    /// Variance ⟨a²⟩ of the normalised form.
    pub fn variance(&self) -> f64 {
        moment(2, self.beta, self.sigma, self.gamma) / moment(0, self.beta, self.sigma, self.gamma)
    }
}

fn to_params(x: &[f64; 3]) -> LaPorta {
    LaPorta {
        beta: x[0].exp(),
        sigma: x[1].exp(),
        gamma: 2.0 / (1.0 + (-x[2]).exp()),
    }
}

/// Maximum-likelihood fit to binned counts: `centres[i]` with `counts[i]`, bins of
/// width `width` (the bin probability is taken as P(centre)·width).
pub fn fit(centres: &[f64], counts: &[f64], width: f64) -> Option<LaPorta> {
    let total: f64 = counts.iter().sum();
    if total <= 0.0 || centres.len() < 5 {
        return None;
    }
    let nll = |x: &[f64; 3]| -> f64 {
        let p = to_params(x);
        let ln_c = p.ln_norm();
        if !ln_c.is_finite() {
            return f64::INFINITY;
        }
        let mut l = 0.0;
        for (&a, &n) in centres.iter().zip(counts) {
            if n > 0.0 {
                l += n * (ln_c + ln_shape(a.abs(), p.beta, p.sigma, p.gamma) + width.ln());
            }
        }
        -l
    };
    // Nelder–Mead.
    let start = [0.5f64.ln(), 0.5f64.ln(), 1.0];
    let mut simplex: Vec<([f64; 3], f64)> = (0..4)
        .map(|i| {
            let mut x = start;
            if i > 0 {
                x[i - 1] += 0.5;
            }
            (x, nll(&x))
        })
        .collect();
    for _ in 0..600 {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        if (simplex[3].1 - simplex[0].1).abs() < 1e-9 * (1.0 + simplex[0].1.abs()) {
            break;
        }
        let mut c = [0.0; 3];
        for (x, _) in &simplex[..3] {
            for k in 0..3 {
                c[k] += x[k] / 3.0;
            }
        }
        let worst = simplex[3];
        let pt = |t: f64| -> [f64; 3] {
            let mut x = [0.0; 3];
            for k in 0..3 {
                x[k] = c[k] + t * (worst.0[k] - c[k]);
            }
            x
        };
        let xr = pt(-1.0);
        let fr = nll(&xr);
        if fr < simplex[0].1 {
            let xe = pt(-2.0);
            let fe = nll(&xe);
            simplex[3] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[2].1 {
            simplex[3] = (xr, fr);
        } else {
            let xc = pt(0.5);
            let fc = nll(&xc);
            if fc < worst.1 {
                simplex[3] = (xc, fc);
            } else {
                let best = simplex[0].0;
                for s in simplex.iter_mut().skip(1) {
                    for k in 0..3 {
                        s.0[k] = best[k] + 0.5 * (s.0[k] - best[k]);
                    }
                    s.1 = nll(&s.0);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let p = to_params(&simplex[0].0);
    (p.beta.is_finite() && p.sigma.is_finite() && p.gamma > 0.0 && p.gamma < 2.0).then_some(p)
}
