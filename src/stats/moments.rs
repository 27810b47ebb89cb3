//! Weighted power sums up to fourth order, accumulated about a fixed shift (the first
//! sample) so that central moments do not cancel catastrophically. They merge by
//! adding (associative: a property test checks it), and give raw moments about zero
//! (what the flatness ⟨a⁴⟩/⟨a²⟩² of the paper uses) and central moments (skewness,
//! kurtosis; kurtosis here is the full fourth standardised moment, 3 for a Gaussian,
//! not the excess).

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PowerSums {
    pub shift: f64,
    pub w: f64,
    /// Σ w (x − shift)^k for k = 1..4.
    pub s: [f64; 4],
    shift_set: bool,
}

impl PowerSums {
    pub fn with_shift(shift: f64) -> Self {
        PowerSums {
            shift,
            shift_set: true,
            ..Default::default()
        }
    }

    #[inline]
    pub fn add(&mut self, x: f64, w: f64) {
        if !self.shift_set {
            self.shift = x;
            self.shift_set = true;
        }
        let d = x - self.shift;
        let d2 = d * d;
        self.w += w;
        self.s[0] += w * d;
        self.s[1] += w * d2;
        self.s[2] += w * d2 * d;
        self.s[3] += w * d2 * d2;
    }

    /// Combines two accumulators (re-expressed about `self`'s shift).
    pub fn merge(&mut self, o: &PowerSums) {
        if !o.shift_set || o.w == 0.0 {
            return;
        }
        if !self.shift_set {
            *self = *o;
            return;
        }
        // Moments of o about self.shift: (x − a) = (x − b) + δ, δ = b − a.
        let dl = o.shift - self.shift;
        let (w, s1, s2, s3, s4) = (o.w, o.s[0], o.s[1], o.s[2], o.s[3]);
        self.w += w;
        self.s[0] += s1 + w * dl;
        self.s[1] += s2 + 2.0 * dl * s1 + w * dl * dl;
        self.s[2] += s3 + 3.0 * dl * s2 + 3.0 * dl * dl * s1 + w * dl.powi(3);
        self.s[3] +=
            s4 + 4.0 * dl * s3 + 6.0 * dl * dl * s2 + 4.0 * dl.powi(3) * s1 + w * dl.powi(4);
    }

    pub fn mean(&self) -> f64 {
        self.shift + self.s[0] / self.w
    }

    /// Central moments μ2, μ3, μ4 (weights normalised).
    pub fn central(&self) -> (f64, f64, f64) {
        let m1 = self.s[0] / self.w;
        let m2 = self.s[1] / self.w;
        let m3 = self.s[2] / self.w;
        let m4 = self.s[3] / self.w;
        let c2 = m2 - m1 * m1;
        let c3 = m3 - 3.0 * m1 * m2 + 2.0 * m1.powi(3);
        let c4 = m4 - 4.0 * m1 * m3 + 6.0 * m1 * m1 * m2 - 3.0 * m1.powi(4);
        (c2, c3, c4)
    }

    pub fn variance(&self) -> f64 {
        self.central().0
    }

    pub fn skewness(&self) -> f64 {
        let (c2, c3, _) = self.central();
        c3 / c2.powf(1.5)
    }

    /// Fourth standardised central moment (3 for a Gaussian).
    pub fn kurtosis(&self) -> f64 {
        let (c2, _, c4) = self.central();
        c4 / (c2 * c2)
    }

    /// Raw moment ⟨x^k⟩ about zero, k = 1..4.
    pub fn raw(&self, k: usize) -> f64 {
        let a = self.shift;
        let m = |j: usize| if j == 0 { 1.0 } else { self.s[j - 1] / self.w };
        // ⟨x^k⟩ = Σ_j C(k, j) a^(k−j) ⟨(x − a)^j⟩
        let binom = [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0, 0.0],
            [1.0, 2.0, 1.0, 0.0, 0.0],
            [1.0, 3.0, 3.0, 1.0, 0.0],
            [1.0, 4.0, 6.0, 4.0, 1.0],
        ];
        (0..=k)
            .map(|j| binom[k][j] * a.powi((k - j) as i32) * m(j))
            .sum()
    }

    /// ⟨x⁴⟩/⟨x²⟩², moments about zero (the paper's flatness).
    pub fn flatness_about_zero(&self) -> f64 {
        let m2 = self.raw(2);
        self.raw(4) / (m2 * m2)
    }
}
