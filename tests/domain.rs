//! The slab decomposition of `sph/domain.rs` against brute force: one owner per
//! particle, and every neighbour of an owned particle within the halo width held by
//! its rank (owned or ghost), across the cuts and across the periodic boundary.

use proptest::prelude::*;
use sphturb::sph::domain::{add_to_height_histogram, Balance, Slabs};
use std::f64::consts::TAU;

fn min_image(d: f64) -> f64 {
    d - TAU * (d / TAU).round()
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|c| min_image(a[c] - b[c]).powi(2)).sum()
}

/// Brute force over all pairs: for every rank, each owned particle's neighbours
/// within `h` (minimum image in 3D) are among its rank's owned and ghost particles.
fn assert_halo_complete(x: &[[f64; 3]], slabs: &Slabs, h: f64) {
    let z: Vec<f64> = x.iter().map(|p| p[2]).collect();
    let sets = slabs.split(&z);
    let mut owners = vec![0usize; x.len()];
    for s in &sets {
        for &i in &s.owned {
            owners[i as usize] += 1;
        }
    }
    assert!(owners.iter().all(|&c| c == 1), "one owner per particle");
    for (r, s) in sets.iter().enumerate() {
        let mut held = vec![false; x.len()];
        for &i in s.owned.iter().chain(&s.ghosts) {
            held[i as usize] = true;
        }
        for &i in &s.owned {
            for (j, xj) in x.iter().enumerate() {
                if dist2(x[i as usize], *xj) < h * h {
                    assert!(held[j], "rank {r}: neighbour {j} of owned {i} is not held");
                }
            }
        }
        // No ghost is also owned by the same rank.
        assert!(s.ghosts.iter().all(|g| !s.owned.contains(g)));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn every_neighbour_of_an_owned_particle_is_owned_or_a_ghost(
        pts in prop::collection::vec((0.0..TAU, 0.0..TAU, 0.0..TAU), 20..300),
        ranks in 1usize..6,
        h_frac in 0.02f64..0.2,
        balanced in any::<bool>(),
        clump in 0.0f64..1.0,
    ) {
        // A clustered half (z squeezed towards π by `clump`) tests balanced cuts.
        let x: Vec<[f64; 3]> = pts
            .iter()
            .enumerate()
            .map(|(k, &(a, b, c))| {
                let z = if k % 2 == 0 { std::f64::consts::PI + (c - std::f64::consts::PI) * (1.0 - 0.9 * clump) } else { c };
                [a, b, z]
            })
            .collect();
        let h = h_frac * TAU;
        let z: Vec<f64> = x.iter().map(|p| p[2]).collect();
        let slabs = if balanced {
            Slabs::balanced(TAU, ranks, h, &z)
        } else {
            Slabs::uniform(TAU, ranks, h)
        };
        // Slabs narrower than the halo are refused, never split wrongly.
        match slabs {
            Ok(s) => {
                prop_assert!(s.cuts().windows(2).all(|c| c[1] - c[0] >= h));
                assert_halo_complete(&x, &s, h);
                if balanced {
                    let sets = s.split(&z);
                    for set in &sets {
                        let want = x.len() as f64 / ranks as f64;
                        prop_assert!((set.owned.len() as f64 - want).abs() <= 1.0 + 1e-9,
                            "balanced slabs hold n/R particles: {} for {}", set.owned.len(), want);
                    }
                }
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.contains("`ranks`") && msg.contains("halo"), "{}", msg);
            }
        }
    }
}

/// On the lattice the ghost count is the planes within the halo: uniform slabs of
/// four planes with a halo of two spacings hold two planes above and two below,
/// ghosts / owned = 2 halo R / L = 1.
#[test]
fn lattice_ghost_fraction_is_the_halo_planes() {
    let n = 16;
    let dx = TAU / n as f64;
    let x: Vec<[f64; 3]> = (0..n * n * n)
        .map(|k| {
            let (i, j, l) = (k % n, k / n % n, k / (n * n));
            [
                (i as f64 + 0.5) * dx,
                (j as f64 + 0.5) * dx,
                (l as f64 + 0.5) * dx,
            ]
        })
        .collect();
    let z: Vec<f64> = x.iter().map(|p| p[2]).collect();
    let slabs = Slabs::uniform(TAU, 4, 2.0 * dx).unwrap();
    let sets = slabs.split(&z);
    for f in Slabs::ghost_fractions(&sets) {
        assert_eq!(f, 1.0);
    }
    assert_halo_complete(&x, &slabs, 2.0 * dx);
}

#[test]
fn too_many_ranks_for_the_halo_are_refused_by_name() {
    let e = Slabs::uniform(TAU, 8, 1.0).unwrap_err().to_string();
    assert!(
        e.contains("`ranks`") && e.contains("8") && e.contains("halo"),
        "{e}"
    );
    let e = Slabs::uniform(TAU, 0, 0.1).unwrap_err().to_string();
    assert!(e.contains("at least 1"), "{e}");
}

proptest! {
    /// Cuts from a histogram of the heights: every slab holds N/R particles to within
    /// the fullest bin (the cut's resolution), the cuts increase, and the halo
    /// completeness holds for them as for any cuts.
    #[test]
    fn histogram_cuts_balance_to_one_bin(
        zs in proptest::collection::vec(0.0f64..1.0, 400..1200),
        ranks in 2usize..5,
        squeeze in 0.2f64..1.0,
    ) {
        // Clustered heights: a fraction of the box holds most particles.
        let z: Vec<f64> = zs.iter().map(|&u| (u * u * squeeze * TAU).min(TAU - 1e-9)).collect();
        let bins = 256;
        let mut counts = vec![0.0; bins];
        for &zi in &z {
            counts[((zi / TAU * bins as f64) as usize).min(bins - 1)] += 1.0;
        }
        let slabs = match Slabs::balanced_from_histogram(TAU, ranks, 0.01, &counts) {
            Ok(s) => s,
            // Refused (a slab narrower than the halo), by name.
            Err(e) => {
                prop_assert!(e.to_string().contains("`ranks`"), "{}", e);
                return Ok(());
            }
        };
        let fullest = counts.iter().cloned().fold(0.0, f64::max) as usize;
        let sets = slabs.split(&z);
        for s in &sets {
            let target = z.len() / ranks;
            prop_assert!(s.owned.len() + fullest + 1 >= target && s.owned.len() <= target + fullest + 1,
                "{} owned against {} (fullest bin {})", s.owned.len(), target, fullest);
        }
        prop_assert!(slabs.cuts().windows(2).all(|c| c[1] > c[0]));
    }
}

#[test]
fn histogram_cuts_narrower_than_the_halo_are_refused() {
    // Everything in one bin: the cuts would coincide.
    let mut counts = vec![0.0; 64];
    counts[10] = 1000.0;
    let e = Slabs::balanced_from_histogram(TAU, 3, 0.5, &counts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`ranks`"), "{e}");
}

#[test]
fn cost_balanced_cuts_split_the_density_weighted_particles_evenly() {
    // 3000 particles evenly spread in height; those in the upper half at ρ = 3ρ0.
    // By count the cut of two slabs is at L/2; by cost (weights ρ/ρ0) the upper
    // half weighs 3× the lower, so the cut sits where the weights above and below
    // are equal: 1500 + 3·(z − L/2)/(L/2)·1500 = 3·(1 − (z − L/2)/(L/2))·1500, i.e.
    // z = L/2 + L/6 = 2L/3.
    let n = 3000;
    let z: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) / n as f64 * TAU).collect();
    let rho: Vec<f64> = z
        .iter()
        .map(|&zi| if zi < TAU / 2.0 { 1.0 } else { 3.0 })
        .collect();
    let cut = |by: Balance| {
        let mut bins = vec![0.0; 600];
        add_to_height_histogram(
            TAU,
            &mut bins,
            z.iter().zip(&rho).map(|(&zi, &r)| (zi, by.weight(r, 1.0))),
        );
        Slabs::balanced_from_histogram(TAU, 2, 0.1, &bins)
            .unwrap()
            .cuts()[1]
    };
    let bin = TAU / 600.0;
    assert!(
        (cut(Balance::Count) - TAU / 2.0).abs() <= bin,
        "{}",
        cut(Balance::Count)
    );
    assert!(
        (cut(Balance::Cost) - 2.0 * TAU / 3.0).abs() <= bin,
        "{}",
        cut(Balance::Cost)
    );
    // `--balance=BY` names what it accepts.
    assert_eq!(Balance::parse("cost"), Ok(Balance::Cost));
    let e = Balance::parse("pairs").unwrap_err();
    assert!(
        e.contains("`--balance`") && e.contains("`count`") && e.contains("`cost`"),
        "{e}"
    );
}
