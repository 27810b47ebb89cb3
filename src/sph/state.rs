//! Particle state as struct-of-arrays, kept sorted by neighbour cell.
//!
//! Every particle carries a permanent `id` (its index on the initial lattice). The
//! engine reorders the arrays whenever it rebuilds the neighbour list, so array
//! position `i` is *not* a particle identity: anything that leaves the engine is put
//! back in id order through [`Particles::gather_by_id`].
//!
//! Invariants: all arrays have length `n` except the optional effect arrays
//! (`acc_v`, `force`), which are empty when the scene switches the effect off;
//! positions `x` lie in [0, L); the list positions `x_list` equal `x` at every
//! neighbour rebuild and differ from it by a multiple of L per component otherwise.

/// Three components, one array each.
pub type Vec3s = [Vec<f64>; 3];

pub fn zeros3(n: usize) -> Vec3s {
    [vec![0.0; n], vec![0.0; n], vec![0.0; n]]
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Particles {
    pub n: usize,
    /// Particle mass m = ρ0 Δx³ (all equal).
    pub mass: f64,
    pub x: Vec3s,
    pub v: Vec3s,
    /// Pressure acceleration, eq 8.
    pub acc_p: Vec3s,
    /// Viscous acceleration, eq 9 (empty without viscosity).
    pub acc_v: Vec3s,
    /// Kida–Orszag force per unit mass, eq 10 (empty without forcing).
    pub force: Vec3s,
    /// Summation density, eq 6.
    pub rho: Vec<f64>,
    /// p/ρ², the per-particle factor of eq 8.
    pub p_over_rho2: Vec<f64>,
    /// 1/ρ, so the viscous pair loop multiplies instead of dividing.
    pub inv_rho: Vec<f64>,
    /// Squared distance to the nearest partner the particle owns in the half list,
    /// from the density pass (the minimum over all particles is the nearest pair).
    pub min_r2: Vec<f64>,
    /// f32 copies for the mixed-precision passes: work buffers, empty unless the
    /// scene asks for `precision = "mixed"`; not state (not checkpointed).
    #[serde(skip)]
    pub mirror: Mirror32,
    /// Artificial viscosity (`artificial_viscosity/`), all empty without it:
    /// α_i, carried across steps (and permuted with the particles);
    pub alpha: Vec<f64>,
    /// the local sound speed c(ρ_i) of the last force evaluation;
    pub sound: Vec<f64>,
    /// q_i = α_i/(4ρ_i), the particle-wise factor of the pair term (`monaghan1997.rs`);
    pub av_q: Vec<f64>,
    /// Σ_j m (W′/r) r_ij·v_ij of the pass, then ∇·v_i = −that/ρ_i (the summed
    /// estimate: allocated by tests and benchmarks only);
    pub div_v: Vec<f64>,
    /// ∇·v_i of the step before, from the change of ρ (Cullen–Dehnen's d(∇·v)/dt;
    /// permuted);
    pub div_v_prev: Vec<f64>,
    /// ρ_i of the force evaluation before (both switches' ∇·v from the change of
    /// ρ; permuted);
    pub rho_prev: Vec<f64>,
    /// Σ_j m (W′/r) v_ij × r_ij of the pass (Cullen–Dehnen only);
    pub curl: Vec3s,
    /// |∇×v_i|² from it (Cullen–Dehnen only; permuted: with `limiter_every` > 1
    /// the last sum's value is read on the steps between sums);
    pub curl2: Vec<f64>,
    /// Σ over the pairs i owns of s_ij v_ij·r_ij: the pair power of the term over m.
    pub av_power: Vec<f64>,
    /// Permanent particle id.
    pub id: Vec<u32>,
    /// Positions at the last neighbour-list rebuild (for the skin criterion).
    pub x_ref: Vec3s,
    /// Positions followed without wrapping since the last rebuild (x there, then
    /// x_ref + the drifts): what the pair passes read, so that a candidate range
    /// stays in the periodic image it was listed in (`neighbours::Image`) when a
    /// particle crosses the boundary between rebuilds.
    pub x_list: Vec3s,
}

impl Particles {
    pub fn new(n: usize, mass: f64, viscous: bool, forced: bool) -> Self {
        let opt = |on: bool| {
            if on {
                zeros3(n)
            } else {
                [vec![], vec![], vec![]]
            }
        };
        Particles {
            n,
            mass,
            x: zeros3(n),
            v: zeros3(n),
            acc_p: zeros3(n),
            acc_v: opt(viscous),
            force: opt(forced),
            rho: vec![0.0; n],
            p_over_rho2: vec![0.0; n],
            inv_rho: vec![0.0; n],
            min_r2: vec![0.0; n],
            mirror: Mirror32::default(),
            alpha: vec![],
            sound: vec![],
            av_q: vec![],
            div_v: vec![],
            div_v_prev: vec![],
            rho_prev: vec![],
            curl: [vec![], vec![], vec![]],
            curl2: vec![],
            av_power: vec![],
            id: (0..n as u32).collect(),
            x_ref: zeros3(n),
            x_list: zeros3(n),
        }
    }

    pub fn viscous(&self) -> bool {
        !self.acc_v[0].is_empty()
    }

    /// Every per-particle f64 array (the empty ones of switched-off effects too), in
    /// one fixed order.
    pub fn arrays(&self) -> Vec<&Vec<f64>> {
        let mut out: Vec<&Vec<f64>> = Vec::with_capacity(35);
        for a in [
            &self.x,
            &self.v,
            &self.acc_p,
            &self.acc_v,
            &self.force,
            &self.curl,
            &self.x_ref,
            &self.x_list,
        ] {
            out.extend(a.iter());
        }
        out.extend([
            &self.rho,
            &self.p_over_rho2,
            &self.inv_rho,
            &self.min_r2,
            &self.alpha,
            &self.sound,
            &self.av_q,
            &self.div_v,
            &self.div_v_prev,
            &self.rho_prev,
            &self.curl2,
            &self.av_power,
        ]);
        out
    }

    pub fn arrays_mut(&mut self) -> Vec<&mut Vec<f64>> {
        let mut out: Vec<&mut Vec<f64>> = Vec::with_capacity(35);
        for a in [
            &mut self.x,
            &mut self.v,
            &mut self.acc_p,
            &mut self.acc_v,
            &mut self.force,
            &mut self.curl,
            &mut self.x_ref,
            &mut self.x_list,
        ] {
            out.extend(a.iter_mut());
        }
        out.extend([
            &mut self.rho,
            &mut self.p_over_rho2,
            &mut self.inv_rho,
            &mut self.min_r2,
            &mut self.alpha,
            &mut self.sound,
            &mut self.av_q,
            &mut self.div_v,
            &mut self.div_v_prev,
            &mut self.rho_prev,
            &mut self.curl2,
            &mut self.av_power,
        ]);
        out
    }

    /// The particles `idx` of each source, in that order, with every per-particle
    /// array and id (a domain's owned and ghost particles, or every domain's owned
    /// ones gathered back; `sph/decomposed.rs`). The effect arrays are empty where the
    /// first source's are.
    pub fn concat(sources: &[(&Particles, &[u32])]) -> Particles {
        let first = sources.first().expect("at least one source").0;
        let n: usize = sources.iter().map(|(_, idx)| idx.len()).sum();
        let mut out = Particles {
            n,
            mass: first.mass,
            mirror: Mirror32::default(),
            id: Vec::with_capacity(n),
            ..Particles::new(0, first.mass, false, false)
        };
        let layout: Vec<bool> = first.arrays().iter().map(|a| a.is_empty()).collect();
        for (dst, &empty) in out.arrays_mut().into_iter().zip(&layout) {
            if !empty {
                dst.reserve(n);
            }
        }
        for (src, idx) in sources {
            let arrays = src.arrays();
            for ((dst, a), &empty) in out.arrays_mut().into_iter().zip(&arrays).zip(&layout) {
                if !empty {
                    dst.extend(idx.iter().map(|&i| a[i as usize]));
                }
            }
            out.id.extend(idx.iter().map(|&i| src.id[i as usize]));
        }
        out
    }

    /// Which of the per-particle arrays ([`Self::arrays`]) are allocated: the
    /// effects this state carries (meaningful for n > 0 only).
    pub fn layout(&self) -> Vec<bool> {
        self.arrays().iter().map(|a| !a.is_empty()).collect()
    }

    /// `n` particles of mass `mass` with the arrays of `layout` allocated, every
    /// value and id zero: a domain's particles before a migration fills them in
    /// (`sph/decomposed.rs`).
    pub fn with_layout(layout: &[bool], mass: f64, n: usize) -> Particles {
        let mut out = Particles {
            n,
            mass,
            mirror: Mirror32::default(),
            id: vec![0; n],
            ..Particles::new(0, mass, false, false)
        };
        for (dst, &on) in out.arrays_mut().into_iter().zip(layout) {
            if on {
                dst.resize(n, 0.0);
            }
        }
        out
    }

    pub fn forced(&self) -> bool {
        !self.force[0].is_empty()
    }

    /// Allocates the artificial viscosity's arrays, every α_i = `alpha0`; ∇×v and
    /// the previous ∇·v only when `curl` (Cullen–Dehnen), the previous ρ only when
    /// `rho_prev` (both switches). No switch sums ∇·v (`div_v` stays empty: the
    /// tests that compare the summed estimate allocate it themselves).
    pub fn enable_av(&mut self, alpha0: f64, curl: bool, rho_prev: bool) {
        let n = self.n;
        self.alpha = vec![alpha0; n];
        self.sound = vec![0.0; n];
        self.av_q = vec![0.0; n];
        self.av_power = vec![0.0; n];
        if curl {
            self.div_v_prev = vec![0.0; n];
            self.curl = zeros3(n);
            self.curl2 = vec![0.0; n];
        }
        if rho_prev {
            self.rho_prev = vec![0.0; n];
        }
    }

    /// Whether the artificial viscosity is on.
    pub fn av(&self) -> bool {
        !self.alpha.is_empty()
    }

    /// Whether the summed ∇·v has its array (tests and benchmarks only).
    pub fn av_gradients(&self) -> bool {
        !self.div_v.is_empty()
    }

    /// Whether it sums ∇×v too (Cullen–Dehnen).
    pub fn av_curl(&self) -> bool {
        !self.curl2.is_empty()
    }

    /// Whether the previous step's ρ is carried (Morris–Monaghan's ∇·v).
    pub fn av_rho_prev(&self) -> bool {
        !self.rho_prev.is_empty()
    }

    /// Applies the permutation `order` (new position k holds old particle `order[k]`)
    /// to the arrays that carry state across a neighbour rebuild: positions,
    /// velocities and ids, and the artificial viscosity's switch state (α, the
    /// previous ρ and ∇·v, the last |∇×v|²). Everything else is derived from them and
    /// recomputed by the engine right after a rebuild (density, p/ρ², 1/ρ, nearest
    /// partners, pair and forcing accelerations; the skin's reference positions are
    /// reset to x), so it is left stale rather than moved (measured: 7 arrays moved
    /// instead of 27).
    /// `scratch` (length n) avoids allocation.
    pub fn permute(&mut self, order: &[u32], scratch: &mut Vec<f64>, scratch_u: &mut Vec<u32>) {
        fn apply(a: &mut Vec<f64>, order: &[u32], scratch: &mut Vec<f64>) {
            scratch.clear();
            scratch.extend(order.iter().map(|&o| a[o as usize]));
            std::mem::swap(a, scratch);
        }
        for c in 0..3 {
            apply(&mut self.x[c], order, scratch);
            apply(&mut self.v[c], order, scratch);
        }
        // State of the artificial viscosity's switch (absent arrays stay empty).
        if self.av() {
            apply(&mut self.alpha, order, scratch);
        }
        if self.av_curl() {
            apply(&mut self.div_v_prev, order, scratch);
            // |∇×v|² is state when the limiter sums it every few steps only.
            apply(&mut self.curl2, order, scratch);
        }
        if self.av_rho_prev() {
            apply(&mut self.rho_prev, order, scratch);
        }
        scratch_u.clear();
        scratch_u.extend(order.iter().map(|&o| self.id[o as usize]));
        std::mem::swap(&mut self.id, scratch_u);
    }

    /// Bytes held by the per-particle arrays (capacities).
    pub fn memory_bytes(&self) -> usize {
        let f = |v: &Vec<f64>| 8 * v.capacity();
        let f3 = |v: &Vec3s| v.iter().map(f).sum::<usize>();
        f3(&self.x)
            + f3(&self.v)
            + f3(&self.acc_p)
            + f3(&self.acc_v)
            + f3(&self.force)
            + f3(&self.x_ref)
            + f3(&self.x_list)
            + f(&self.rho)
            + f(&self.p_over_rho2)
            + f(&self.inv_rho)
            + f(&self.min_r2)
            + f(&self.alpha)
            + f(&self.sound)
            + f(&self.av_q)
            + f(&self.div_v)
            + f(&self.div_v_prev)
            + f(&self.rho_prev)
            + f3(&self.curl)
            + f(&self.curl2)
            + f(&self.av_power)
            + 4 * self.id.capacity()
            + self.mirror.memory_bytes()
    }

    /// Copies a per-particle array into `out` in permanent-id order.
    pub fn gather_by_id(&self, field: &[f64], out: &mut [f64]) {
        for (i, &id) in self.id.iter().enumerate() {
            out[id as usize] = field[i];
        }
    }

    /// `out[id] += field[i]`: adds a field (array order) into one in id order.
    pub fn add_by_id(&self, field: &[f64], out: &mut [f64]) {
        for (i, &id) in self.id.iter().enumerate() {
            out[id as usize] += field[i];
        }
    }
}

/// `dst[k] = src[k]` rounded to f32 (a vectorised loop).
#[inline]
pub fn narrow(dst: &mut [f32], src: &[f64]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s as f32;
    }
}

/// `dst[k] = src[k]` widened to f64 (exact).
#[inline]
pub fn widen(dst: &mut [f64], src: &[f32]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s as f64;
    }
}

/// The f32 inputs and outputs of the mixed-precision pair passes (`simd32.rs`):
/// filled from the f64 state before a pass, widened back after it. Sized on first
/// use, so a scene in f64 holds none of it.
#[derive(Clone, Debug, Default)]
pub struct Mirror32 {
    pub x: [Vec<f32>; 3],
    pub v: [Vec<f32>; 3],
    pub p_over_rho2: Vec<f32>,
    pub inv_rho: Vec<f32>,
    pub rho: Vec<f32>,
    pub acc_p: [Vec<f32>; 3],
    pub acc_v: [Vec<f32>; 3],
}

impl Mirror32 {
    /// Sizes the density pass's buffers for `n` particles; a no-op once sized.
    pub fn size_for_density(&mut self, n: usize) {
        for a in self.x.iter_mut().chain([&mut self.rho]) {
            a.resize(n, 0.0);
        }
    }

    /// Sizes the force pass's buffers for `n` particles (those of the viscous term
    /// only when `viscous`); a no-op once sized.
    pub fn size_for_forces(&mut self, n: usize, viscous: bool) {
        let (x, v, ap, av) = (&mut self.x, &mut self.v, &mut self.acc_p, &mut self.acc_v);
        for c in 0..3 {
            x[c].resize(n, 0.0);
            ap[c].resize(n, 0.0);
            if viscous {
                v[c].resize(n, 0.0);
                av[c].resize(n, 0.0);
            }
        }
        self.p_over_rho2.resize(n, 0.0);
        if viscous {
            self.inv_rho.resize(n, 0.0);
        }
    }

    pub fn memory_bytes(&self) -> usize {
        let f = |v: &Vec<f32>| 4 * v.capacity();
        let f3 = |v: &[Vec<f32>; 3]| v.iter().map(f).sum::<usize>();
        f3(&self.x)
            + f3(&self.v)
            + f3(&self.acc_p)
            + f3(&self.acc_v)
            + f(&self.p_over_rho2)
            + f(&self.inv_rho)
            + f(&self.rho)
    }
}
