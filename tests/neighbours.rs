//! The cell ranges against brute force on random periodic configurations, including
//! boxes with few cells per side (where a naive stencil would list a pair twice).
#![allow(clippy::needless_range_loop)]

use proptest::prelude::*;
use sphturb::sph::neighbours::{brute_force_neighbours, NeighbourList};
use sphturb::sph::state::Particles;

fn listed(nl: &NeighbourList, p: &Particles, r: f64) -> Vec<Vec<u32>> {
    // Neighbours of each particle by permanent id, sorted.
    let mut out = vec![Vec::new(); p.n];
    for i in 0..p.n {
        let mut v: Vec<u32> = nl
            .neighbours_within(p, i, r)
            .iter()
            .map(|&j| p.id[j as usize])
            .collect();
        let before = v.len();
        v.sort_unstable();
        v.dedup();
        assert_eq!(
            v.len(),
            before,
            "particle {} sees a neighbour twice",
            p.id[i]
        );
        out[p.id[i] as usize] = v;
    }
    out
}

fn compare(n: usize, l: f64, radius: f64, seed: u64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut p = Particles::new(n, 1.0, false, false);
    for c in 0..3 {
        for i in 0..n {
            p.x[c][i] = (rng.next_u64() as f64 / u64::MAX as f64) * l * 0.999_999;
        }
    }
    let original = p.x.clone();
    let reference = brute_force_neighbours(&original, l, radius);
    // h = radius, skin = 0: list radius exactly `radius`.
    let mut nl = NeighbourList::new(n, l, radius, 0.0);
    nl.rebuild(&mut p);
    assert_eq!(
        listed(&nl, &p, radius),
        reference,
        "n={n} l={l} r={radius} seed={seed}"
    );
    // Sorting only permutes: positions by id are unchanged.
    for c in 0..3 {
        for i in 0..n {
            assert_eq!(p.x[c][i], original[c][p.id[i] as usize]);
        }
    }
}

#[test]
fn cell_list_equals_brute_force_many_cells() {
    for seed in 0..3 {
        compare(3000, std::f64::consts::TAU, 0.9, seed);
    }
}

#[test]
fn cell_list_equals_brute_force_few_cells_per_side() {
    // L / (r/2) below 5: the 5³ stencil wraps onto itself and must be deduplicated.
    for (r, seed) in [(1.3, 1), (2.0, 2), (3.1, 3), (0.7, 4)] {
        compare(600, std::f64::consts::TAU, r, seed);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn cell_list_matches_brute_force(n in 2usize..400, r_frac in 0.02f64..0.49, seed in 0u64..1000) {
        let l = std::f64::consts::TAU;
        compare(n, l, r_frac * l, seed);
    }
}
