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

/// Binned negative log-likelihood at transformed parameters x = (ln β, ln σ,
/// logit(γ/2)).
fn neg_log_likelihood(x: &[f64; 3], centres: &[f64], counts: &[f64], width: f64) -> f64 {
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
}

/// The largest share of the fitted ⟨a⁴⟩ from beyond the data for which the fitted
/// flatness is reported: past it the flatness is mostly the fitted form's
/// extrapolation of tails no sample reached.
pub const MAX_FOURTH_MOMENT_BEYOND: f64 = 0.5;

/// The largest condition number of the likelihood's curvature (the observed
/// information in ln β, ln σ, logit(γ/2)) for which the fit is taken as determined.
pub const MAX_CONDITION: f64 = 1e10;

/// A fit judged by what its data constrain.
#[derive(Clone, Debug, PartialEq)]
pub struct Judged {
    pub fit: LaPorta,
    /// Share of the fitted ⟨a⁴⟩ from |a| beyond the largest observed bin.
    pub beyond_data: f64,
    /// Why the fitted flatness is not constrained by the data (None when it is).
    pub unconstrained: Option<String>,
}

impl Judged {
    /// The fitted flatness where the data constrain it.
    pub fn flatness(&self) -> Option<f64> {
        if self.unconstrained.is_some() {
            return None;
        }
        let f = self.fit.flatness();
        f.is_finite().then_some(f)
    }
}

/// [`fit`], then judged: the flatness is not constrained when more than
/// [`MAX_FOURTH_MOMENT_BEYOND`] of the fitted ⟨a⁴⟩ lies beyond the largest observed
/// |a|, or when the likelihood's curvature at the optimum is not positive definite
/// or is ill-conditioned (condition number > [`MAX_CONDITION`]: a direction of the
/// parameters the data do not fix, a singular covariance), or the flatness is not
/// finite.
pub fn fit_judged(centres: &[f64], counts: &[f64], width: f64) -> Option<Judged> {
    let fit = fit(centres, counts, width)?;
    let a_max = centres
        .iter()
        .zip(counts)
        .filter(|(_, &n)| n > 0.0)
        .map(|(c, _)| c.abs())
        .fold(0.0, f64::max)
        + 0.5 * width;
    let beyond_data = fit.fourth_moment_beyond(a_max);
    let unconstrained = if beyond_data > MAX_FOURTH_MOMENT_BEYOND {
        Some(format!(
            "{:.0}% of the fitted ⟨a⁴⟩ lies beyond the largest sample, ã = ±{a_max:.3} rms (limit {:.0}%): the fitted flatness extrapolates tails no sample reached",
            100.0 * beyond_data,
            100.0 * MAX_FOURTH_MOMENT_BEYOND
        ))
    } else if let Some(why) = curvature_defect(&fit, centres, counts, width) {
        Some(why)
    } else if !fit.flatness().is_finite() {
        Some("the fitted form's fourth moment does not converge".into())
    } else {
        None
    };
    Some(Judged {
        fit,
        beyond_data,
        unconstrained,
    })
}

/// Why the likelihood does not pin the fit down (None when its curvature at the
/// optimum is positive definite and well conditioned): the Hessian of the negative
/// log-likelihood by central differences in x = (ln β, ln σ, logit(γ/2)).
fn curvature_defect(fit: &LaPorta, centres: &[f64], counts: &[f64], width: f64) -> Option<String> {
    let x0 = [
        fit.beta.ln(),
        fit.sigma.ln(),
        ((fit.gamma / 2.0) / (1.0 - fit.gamma / 2.0)).ln(),
    ];
    let f = |x: &[f64; 3]| neg_log_likelihood(x, centres, counts, width);
    let h = 1e-3;
    let at = |d: [(usize, f64); 2]| {
        let mut x = x0;
        for (i, s) in d {
            x[i] += s * h;
        }
        f(&x)
    };
    let f0 = f(&x0);
    let mut hess = [[0.0; 3]; 3];
    for i in 0..3 {
        hess[i][i] =
            (at([(i, 1.0), (i, 1.0)]) - 2.0 * f0 + at([(i, -1.0), (i, -1.0)])) / (4.0 * h * h);
        for j in 0..i {
            let v =
                (at([(i, 1.0), (j, 1.0)]) - at([(i, 1.0), (j, -1.0)]) - at([(i, -1.0), (j, 1.0)])
                    + at([(i, -1.0), (j, -1.0)]))
                    / (4.0 * h * h);
            hess[i][j] = v;
            hess[j][i] = v;
        }
    }
    if hess.iter().flatten().any(|v| !v.is_finite()) {
        return Some("the likelihood's curvature is not finite at the optimum".into());
    }
    let Some(eig) = symmetric_eigenvalues_3(hess) else {
        return Some("the likelihood's curvature could not be diagonalised".into());
    };
    let (lo, hi) = (eig[0], eig[2]);
    if lo <= 0.0 {
        return Some(format!(
            "the likelihood's curvature is not positive definite at the optimum (eigenvalues {:.3e}, {:.3e}, {:.3e}): no covariance",
            eig[0], eig[1], eig[2]
        ));
    }
    (hi / lo > MAX_CONDITION).then(|| {
        format!(
            "the covariance is singular: the likelihood's curvature has condition number {:.1e} > {MAX_CONDITION:.0e} (a combination of β, σ, γ the data do not fix)",
            hi / lo
        )
    })
}

/// Eigenvalues of a symmetric 3×3 matrix, ascending (cyclic Jacobi rotations).
fn symmetric_eigenvalues_3(mut a: [[f64; 3]; 3]) -> Option<[f64; 3]> {
    for _ in 0..100 {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        let scale: f64 = (0..3).map(|i| a[i][i].powi(2)).sum::<f64>() + off;
        if off <= 1e-30 * scale {
            let mut d = [a[0][0], a[1][1], a[2][2]];
            d.sort_by(f64::total_cmp);
            return Some(d);
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with the rotation J in the (p, q) plane.
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
        }
    }
    None
}

/// Maximum-likelihood fit to binned counts: `centres[i]` with `counts[i]`, bins of
/// width `width` (the bin probability is taken as P(centre)·width).
pub fn fit(centres: &[f64], counts: &[f64], width: f64) -> Option<LaPorta> {
    let total: f64 = counts.iter().sum();
    if total <= 0.0 || centres.len() < 5 {
        return None;
    }
    let nll = |x: &[f64; 3]| neg_log_likelihood(x, centres, counts, width);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvalues_of_a_symmetric_matrix_against_its_invariants() {
        let a = [[4.0, 1.0, -2.0], [1.0, 2.0, 0.5], [-2.0, 0.5, 3.0]];
        let e = symmetric_eigenvalues_3(a).unwrap();
        let trace = 9.0;
        let det = 4.0 * (2.0 * 3.0 - 0.25) - 1.0 * (3.0 + 1.0) + (-2.0) * (0.5 + 4.0);
        assert!((e.iter().sum::<f64>() - trace).abs() < 1e-12);
        assert!((e.iter().product::<f64>() - det).abs() < 1e-10);
        assert!(e[0] <= e[1] && e[1] <= e[2]);
        // Each is a root of det(A − λI).
        for l in e {
            let m = |i: usize, j: usize| a[i][j] - if i == j { l } else { 0.0 };
            let d = m(0, 0) * (m(1, 1) * m(2, 2) - m(1, 2) * m(2, 1))
                - m(0, 1) * (m(1, 0) * m(2, 2) - m(1, 2) * m(2, 0))
                + m(0, 2) * (m(1, 0) * m(2, 1) - m(1, 1) * m(2, 0));
            assert!(d.abs() < 1e-9, "λ {l}: det {d}");
        }
    }
}
