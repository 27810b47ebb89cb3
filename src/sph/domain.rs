//! Domain decomposition of the periodic box into slabs along z, the first part of
//! one run across R ranks (issue 16, item 2; docs/ensembles.md, "Not yet"): which
//! rank owns a particle, and which particles a rank must hold as ghosts so that every
//! pair sum of its own particles is complete.
//!
//! Slab r owns the particles with z in [b_r, b_{r+1}) (b_0 = 0, b_R = L). The cuts are
//! either uniform (b_r = rL/R) or balanced by particle count (the cuts at the
//! z-quantiles r/R of the current positions: Ma 10's density contrasts leave uniform
//! slabs unevenly loaded). A particle is a ghost of slab r when it is owned by another
//! slab and its periodic z-distance to slab r is below the halo width (the list radius
//! r_list = h + skin, so ghosts chosen at a rebuild stay sufficient until the next):
//! every partner within h of an owned particle is then either owned or a ghost.
//!
//! Invariants (tested in `tests/domain.rs`, against brute force): every particle has
//! exactly one owner; for every owned particle, its neighbours within the halo
//! width among owned and ghost particles are exactly its neighbours in the whole
//! box; a slab narrower than the halo is refused (its ghosts would have to come from
//! beyond the next slab, which the exchange does not do).

use crate::error::SceneError;

/// How a decomposed run's cuts follow its particles (`--balance[=BY]`): at every
/// migration the cuts move to the quantiles r/R of a weight summed over the owned
/// particles by height.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Balance {
    /// Slabs of equal height throughout.
    #[default]
    Off,
    /// Equal particle counts (weight 1).
    Count,
    /// Equal pair-pass cost: each particle weighted by ρ_i/ρ0, since the partners
    /// within h of a particle, and so its share of the density and force passes,
    /// grow as its density (a dense slab holds more pairs per particle).
    Cost,
}

impl Balance {
    /// `count` or `cost` (the command line's `--balance=BY`).
    pub fn parse(s: &str) -> Result<Balance, String> {
        match s {
            "count" => Ok(Balance::Count),
            "cost" => Ok(Balance::Cost),
            _ => Err(format!(
                "invalid value for `--balance`: {s}; expected `count` (equal particle counts) or `cost` (particles weighted by ρ/ρ0, the pair passes' cost)"
            )),
        }
    }

    pub fn is_on(self) -> bool {
        self != Balance::Off
    }

    /// A particle's weight in the balance: 1 by count, ρ/ρ0 by cost.
    pub fn weight(self, rho: f64, rho0: f64) -> f64 {
        match self {
            Balance::Cost => rho / rho0,
            Balance::Count | Balance::Off => 1.0,
        }
    }
}

/// Adds each (z, weight) to `bins`, equal bins of heights over [0, L) (the
/// histogram [`Slabs::balanced_from_histogram`] cuts).
pub fn add_to_height_histogram(l: f64, bins: &mut [f64], items: impl Iterator<Item = (f64, f64)>) {
    let n = bins.len();
    for (z, w) in items {
        let b = ((z / l * n as f64) as usize).min(n - 1);
        bins[b] += w;
    }
}

/// The slabs of one decomposition: R ranks, cuts b_0 = 0 < b_1 < … < b_R = L.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Slabs {
    l: f64,
    halo: f64,
    cuts: Vec<f64>,
}

/// Which particles one rank holds: its own, then its ghosts (indices into the
/// caller's arrays, increasing).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RankSet {
    pub owned: Vec<u32>,
    pub ghosts: Vec<u32>,
}

impl Slabs {
    /// R equal slabs of a box of side `l`, with ghosts within `halo` of each.
    pub fn uniform(l: f64, ranks: usize, halo: f64) -> Result<Slabs, SceneError> {
        check_ranks(ranks)?;
        let cuts = (0..=ranks).map(|r| l * r as f64 / ranks as f64).collect();
        Slabs::from_cuts(l, halo, cuts)
    }

    /// R slabs holding equal numbers of the particles at heights `z` (±1): the cuts
    /// halfway between the sorted heights at the quantiles r/R.
    pub fn balanced(l: f64, ranks: usize, halo: f64, z: &[f64]) -> Result<Slabs, SceneError> {
        check_ranks(ranks)?;
        if z.len() < ranks {
            return Err(SceneError::invalid(
                "ranks",
                ranks,
                &format!("at most the number of particles, {}", z.len()),
            ));
        }
        let mut sorted = z.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let mut cuts = vec![0.0];
        for r in 1..ranks {
            let k = r * n / ranks;
            cuts.push(0.5 * (sorted[k - 1] + sorted[k]));
        }
        cuts.push(l);
        Slabs::from_cuts(l, halo, cuts)
    }

    /// R slabs holding equal numbers of particles to within one bin, from a histogram
    /// `counts` of their heights over [0, L) in equal bins: each cut at the upper edge
    /// of the bin where the running count reaches r N / R. Refused like any cuts when
    /// a slab comes out narrower than the halo.
    pub fn balanced_from_histogram(
        l: f64,
        ranks: usize,
        halo: f64,
        counts: &[f64],
    ) -> Result<Slabs, SceneError> {
        check_ranks(ranks)?;
        let total: f64 = counts.iter().sum();
        let w = l / counts.len() as f64;
        let mut cuts = vec![0.0];
        let mut run = 0.0;
        let mut bins = counts.iter().enumerate();
        for r in 1..ranks {
            let target = total * r as f64 / ranks as f64;
            for (b, &c) in bins.by_ref() {
                run += c;
                if run >= target {
                    cuts.push((b + 1) as f64 * w);
                    break;
                }
            }
        }
        cuts.push(l);
        if cuts.len() != ranks + 1 || cuts.windows(2).any(|c| c[1] <= c[0]) {
            return Err(SceneError::invalid(
                "ranks",
                ranks,
                "slabs of positive height: fewer ranks than occupied bins",
            ));
        }
        Slabs::from_cuts(l, halo, cuts)
    }

    fn from_cuts(l: f64, halo: f64, cuts: Vec<f64>) -> Result<Slabs, SceneError> {
        if !(halo.is_finite() && halo >= 0.0) {
            return Err(SceneError::invalid("halo", halo, "a width ≥ 0"));
        }
        if let Some(w) = cuts.windows(2).map(|c| c[1] - c[0]).find(|&w| w < halo) {
            return Err(SceneError::invalid(
                "ranks",
                cuts.len() - 1,
                &format!(
                    "slabs at least as wide as the halo {halo:.4} (one is {w:.4}): fewer ranks (`mpirun -n`, `--domains`), \
                     or a finer resolution"
                ),
            ));
        }
        Ok(Slabs { l, halo, cuts })
    }

    pub fn ranks(&self) -> usize {
        self.cuts.len() - 1
    }

    /// The halo width.
    pub fn halo(&self) -> f64 {
        self.halo
    }

    /// The cuts b_0 = 0, …, b_R = L.
    pub fn cuts(&self) -> &[f64] {
        &self.cuts
    }

    /// The rank owning height `z` ∈ [0, L) (z = L, which round-off can give, is 0's).
    pub fn owner(&self, z: f64) -> usize {
        let z = if z >= self.l { z - self.l } else { z };
        // The first cut above z, minus one; the last slab takes z ≥ b_{R−1}.
        self.cuts[1..self.ranks()].partition_point(|&b| b <= z)
    }

    /// The periodic z-distance from height `z` to slab r (0 inside it).
    pub fn distance(&self, z: f64, r: usize) -> f64 {
        let (lo, hi) = (self.cuts[r], self.cuts[r + 1]);
        if (lo..hi).contains(&z) {
            return 0.0;
        }
        let below = (lo - z).rem_euclid(self.l);
        let above = (z - hi).rem_euclid(self.l);
        below.min(above)
    }

    /// Whether a particle at height `z` is a ghost of slab r: owned by another slab
    /// and within the halo of r.
    pub fn ghost_of(&self, z: f64, r: usize) -> bool {
        r != self.owner(z) && self.distance(z, r) < self.halo
    }

    /// Every rank's owned particles and ghosts, from the heights `z`.
    pub fn split(&self, z: &[f64]) -> Vec<RankSet> {
        let mut sets = vec![RankSet::default(); self.ranks()];
        for (i, &zi) in z.iter().enumerate() {
            sets[self.owner(zi)].owned.push(i as u32);
            for (r, set) in sets.iter_mut().enumerate() {
                if self.ghost_of(zi, r) {
                    set.ghosts.push(i as u32);
                }
            }
        }
        sets
    }

    /// The ghost fraction of each rank, ghosts / owned: the communication per step
    /// relative to the work (for uniform slabs of a uniform density, 2 halo R / L).
    pub fn ghost_fractions(sets: &[RankSet]) -> Vec<f64> {
        sets.iter()
            .map(|s| s.ghosts.len() as f64 / s.owned.len().max(1) as f64)
            .collect()
    }
}

fn check_ranks(ranks: usize) -> Result<(), SceneError> {
    if ranks == 0 {
        return Err(SceneError::invalid("ranks", ranks, "at least 1"));
    }
    Ok(())
}
